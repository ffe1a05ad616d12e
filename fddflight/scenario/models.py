"""Typed, frozen scenario models.

Every model forbids unknown keys and is immutable; sequences are tuples. Units are
in the field names (``_ft``, ``_kt``, ``_t``, ``_deg``, ``_s``, ``_dps``, ``_1ps``,
``_fps``, ``_fpm``, ``_hz``) and repeated in each field's description.

Cross-field rules that need the whole scenario (unique ids, fault -> maneuver
references, times inside the simulation, reference inside the envelope) are
checked by :class:`Scenario`; they raise :class:`LocatedError` so the loader can
report the exact field path.
"""

from __future__ import annotations

import functools
from typing import Annotated, Any, Literal

from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from .base import (
    ENVELOPE_AXES,
    Float,
    Identifier,
    Int,
    LocatedError,
    _check_range,
    _Frozen,
)
from .fddspec import (
    TUNABLE_PARAMETERS,
    FDDConfig,
    FirstOrderResidual,
    NarendraParams,
    Requirements,
    Residual,
    TransferFunctionResidual,
    TuningOptions,
    WorstCaseOptions,
)
from .montecarlo import MonteCarloGrid, MonteCarloGust, MonteCarloOptions, check_montecarlo
from .plans import CornersSampling, FactorialSampling, LatinHypercubeSampling, Sampling
from .sets import (
    AltitudeChange,
    Bias,
    Disturbance,
    Fault,
    Gust,
    HeadingChange,
    Jam,
    Level,
    LossOfEffectiveness,
    Maneuver,
    Oscillation,
    PitchDoublet,
    RollDoublet,
    Runaway,
    SpeedChange,
    Turbulence,
    Turn,
)

__all__ = [
    "ENVELOPE_AXES",
    "PHYSICAL_BOUNDS",
    "STAGES",
    "TUNABLE_PARAMETERS",
    "AltitudeChange",
    "Bias",
    "CornersSampling",
    "Disturbance",
    "Envelope",
    "EnvelopePoint",
    "FDDConfig",
    "FactorialSampling",
    "Fault",
    "FirstOrderResidual",
    "Gust",
    "HeadingChange",
    "HealthLimits",
    "Jam",
    "LatinHypercubeSampling",
    "Level",
    "LocatedError",
    "LossOfEffectiveness",
    "Maneuver",
    "MonteCarloGrid",
    "MonteCarloGust",
    "MonteCarloOptions",
    "NarendraParams",
    "Oscillation",
    "PitchDoublet",
    "Requirements",
    "Residual",
    "RollDoublet",
    "Runaway",
    "Sampling",
    "Scenario",
    "SimOptions",
    "SpeedChange",
    "TransferFunctionResidual",
    "Turbulence",
    "Turn",
    "TuningOptions",
    "WorstCaseOptions",
    "sample_points",
]


#: sanity bounds of each axis for any aircraft; each aircraft's own physical limits
#: (``aircraft/<name>/limits.yaml``) are checked by :class:`Scenario`: altitude in ft,
#: calibrated airspeed in kt, mass in t, CG in % MAC
PHYSICAL_BOUNDS: dict[str, tuple[float, float]] = {
    "altitude_ft": (-1000.0, 100000.0),
    "cas_kt": (10.0, 1000.0),
    "mass_t": (0.1, 1000.0),
    "cg_mac": (-100.0, 200.0),
}


# --------------------------------------------------------------------------- envelope


def _axis_float(axis: str) -> Any:
    lo, hi = PHYSICAL_BOUNDS[axis]
    return Annotated[Float, Field(ge=lo, le=hi)]


_AltitudeFt = _axis_float("altitude_ft")
_CasKt = _axis_float("cas_kt")
_MassT = _axis_float("mass_t")
_CgMac = _axis_float("cg_mac")


class EnvelopePoint(_Frozen):
    """One flight condition: the vector pi of the paper.

    Parameters
    ----------
    altitude_ft : float
        Pressure altitude in ft.
    cas_kt : float
        Calibrated airspeed in kt.
    mass_t : float
        Aircraft mass in metric tonnes.
    cg_mac : float
        Centre of gravity in % of the mean aerodynamic chord.

    The aircraft's physical limits are checked where the aircraft is known
    (:class:`Scenario`, ``aircraft/<name>/limits.yaml``).
    """

    altitude_ft: _AltitudeFt = Field(description="pressure altitude [ft]")
    cas_kt: _CasKt = Field(description="calibrated airspeed [kt]")
    mass_t: _MassT = Field(description="aircraft mass [t]")
    cg_mac: _CgMac = Field(description="centre of gravity [% MAC]")

    def as_dict(self) -> dict[str, float]:
        """The point as ``{axis: value}`` in :data:`ENVELOPE_AXES` order."""
        return {axis: float(getattr(self, axis)) for axis in ENVELOPE_AXES}


class Envelope(_Frozen):
    """The flight envelope Pi: a ``(lo, hi)`` range per axis, ``lo <= hi``.

    A range with ``lo == hi`` fixes that axis. Both ends must lie inside
    :data:`PHYSICAL_BOUNDS`.

    Parameters
    ----------
    altitude_ft, cas_kt, mass_t, cg_mac : tuple of float
        ``(lo, hi)`` in ft, kt, t and % MAC.
    """

    altitude_ft: tuple[_AltitudeFt, _AltitudeFt] = Field(
        description="pressure altitude range (lo, hi) [ft]"
    )
    cas_kt: tuple[_CasKt, _CasKt] = Field(description="calibrated airspeed range (lo, hi) [kt]")
    mass_t: tuple[_MassT, _MassT] = Field(description="mass range (lo, hi) [t]")
    cg_mac: tuple[_CgMac, _CgMac] = Field(description="centre of gravity range (lo, hi) [% MAC]")

    @field_validator("altitude_ft", "cas_kt", "mass_t", "cg_mac")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        return _check_range(value)

    def range(self, axis: str) -> tuple[float, float]:
        """The ``(lo, hi)`` range of one axis of :data:`ENVELOPE_AXES`."""
        if axis not in ENVELOPE_AXES:
            raise KeyError(axis)
        lo, hi = getattr(self, axis)
        return float(lo), float(hi)

    def contains(self, point: EnvelopePoint) -> bool:
        """Whether ``point`` lies inside the envelope (ends included)."""
        return all(lo <= getattr(point, ax) <= hi for ax, (lo, hi) in self._ranges())

    def center(self) -> EnvelopePoint:
        """The centre of the envelope."""
        return EnvelopePoint(**{ax: (lo + hi) / 2 for ax, (lo, hi) in self._ranges()})

    def _ranges(self) -> list[tuple[str, tuple[float, float]]]:
        return [(ax, self.range(ax)) for ax in ENVELOPE_AXES]


# --------------------------------------------------------------------------- simulation


class HealthLimits(_Frozen):
    """Limits that end a diverged run (status ``diverged`` with the reason).

    Parameters
    ----------
    min_altitude_agl_ft : float
        Lowest altitude above ground [ft].
    max_alpha_deg : float
        Largest absolute angle of attack [deg].
    min_nz_g, max_nz_g : float
        Normal load factor band [g]; must contain 1 g.
    max_rate_dps : float
        Largest absolute body rate p, q or r [deg/s].
    """

    min_altitude_agl_ft: Float = Field(500.0, ge=0.0, le=40000.0, description="[ft]")
    max_alpha_deg: Float = Field(18.0, gt=0.0, le=90.0, description="[deg]")
    min_nz_g: Float = Field(-0.5, ge=-10.0, lt=1.0, description="[g]")
    max_nz_g: Float = Field(2.5, gt=1.0, le=10.0, description="[g]")
    max_rate_dps: Float = Field(40.0, gt=0.0, le=720.0, description="[deg/s]")


class SimOptions(_Frozen):
    """Simulation options.

    Parameters
    ----------
    dt_s : float
        Fixed time step [s] (default 1/120).
    duration_s : float
        Simulated time per run [s].
    health : HealthLimits
        Divergence limits.
    """

    dt_s: Float = Field(1.0 / 120.0, gt=0.0, le=0.1, description="fixed time step [s]")
    duration_s: Float = Field(60.0, gt=0.0, le=3600.0, description="simulated time per run [s]")
    health: HealthLimits = Field(default_factory=HealthLimits, description="divergence limits")

    @model_validator(mode="after")
    def _steps(self) -> SimOptions:
        if self.dt_s >= self.duration_s:
            raise LocatedError(("dt_s",), "must be smaller than duration_s")
        return self

    @property
    def n_steps(self) -> int:
        """Number of steps ``round(duration_s / dt_s)``."""
        return int(round(self.duration_s / self.dt_s))


# --------------------------------------------------------------------------- scenario


Stage = Literal["simulate", "tune", "worstcase", "montecarlo", "report"]
STAGES: tuple[str, ...] = ("simulate", "tune", "worstcase", "montecarlo", "report")


class Scenario(_Frozen):
    """A validated scenario: what is flown and what is required of the detector.

    See ``scenarios/turn.yaml`` for a commented example of every field.
    """

    name: Identifier = Field(description="scenario name (results/<name>/)")
    description: str = Field("", description="free text")
    seed: Int = Field(ge=0, le=2**63 - 1, description="master seed (LHS, derived run seeds)")
    aircraft: Identifier = Field(
        description="aircraft folder name (aircraft/<name>/ or $FDDFLIGHT_AIRCRAFT_PATH)"
    )
    reference: EnvelopePoint = Field(description="reference flight condition (trim point of k0)")
    envelope: Envelope
    sampling: Sampling
    sim: SimOptions = Field(default_factory=SimOptions)
    maneuvers: tuple[Maneuver, ...] = Field(min_length=1, description="maneuver set U")
    disturbances: tuple[Disturbance, ...] = Field(min_length=1, description="disturbance set D")
    faults: tuple[Fault, ...] = Field((), description="fault set F")
    fdd: FDDConfig
    requirements: Requirements
    tuning: TuningOptions | None = None
    worstcase: WorstCaseOptions | None = Field(None, description="null: defaults")
    montecarlo: MonteCarloOptions | None = Field(None, description="statistical verification")
    stages: tuple[Stage, ...] = Field(("simulate",), min_length=1, description="stages to run")

    @model_validator(mode="after")
    def _cross(self) -> Scenario:
        from .aircraft import load_limits

        try:
            limits = load_limits(self.aircraft)
        except ValueError as exc:
            raise LocatedError(("aircraft",), str(exc)) from None
        for axis in ENVELOPE_AXES:
            for i, v in enumerate(getattr(self.envelope, axis)):
                if (msg := limits.violation(axis, v)) is not None:
                    raise LocatedError(("envelope", axis, i), msg)
            if (msg := limits.violation(axis, getattr(self.reference, axis))) is not None:
                raise LocatedError(("reference", axis), msg)
        for axis in ENVELOPE_AXES:
            lo, hi = self.envelope.range(axis)
            v = getattr(self.reference, axis)
            if not lo <= v <= hi:
                raise LocatedError(
                    ("reference", axis), f"{v:g} is outside the envelope range [{lo:g}, {hi:g}]"
                )
        for section in ("maneuvers", "disturbances", "faults"):
            seen: dict[str, int] = {}
            for i, item in enumerate(getattr(self, section)):
                if item.id in seen:
                    raise LocatedError(
                        (section, i, "id"),
                        f"duplicate id {item.id!r} (also {section}[{seen[item.id]}])",
                    )
                seen[item.id] = i
        dur = self.sim.duration_s
        for i, m in enumerate(self.maneuvers):
            if m.start_s >= dur:
                raise LocatedError(
                    ("maneuvers", i, "start_s"),
                    f"{m.start_s:g} s is not inside sim.duration_s = {dur:g} s",
                )
        for i, d in enumerate(self.disturbances):
            if d.gust is not None and d.gust.start_s >= dur:
                raise LocatedError(
                    ("disturbances", i, "gust", "start_s"),
                    f"{d.gust.start_s:g} s is not inside sim.duration_s = {dur:g} s",
                )
        maneuvers = {m.id for m in self.maneuvers}
        disturbances = {d.id for d in self.disturbances}
        t_d = self.requirements.t_d_s
        for i, f in enumerate(self.faults):
            if f.onset_s >= dur:
                raise LocatedError(
                    ("faults", i, "onset_s"),
                    f"{f.onset_s:g} s is not inside sim.duration_s = {dur:g} s",
                )
            if f.onset_s + t_d > dur:
                raise LocatedError(
                    ("faults", i, "onset_s"),
                    f"onset {f.onset_s:g} s + requirements.t_d_s {t_d:g} s runs past "
                    f"sim.duration_s = {dur:g} s",
                )
            if f.maneuver not in maneuvers:
                raise LocatedError(
                    ("faults", i, "maneuver"),
                    f"unknown maneuver {f.maneuver!r}; known: {', '.join(sorted(maneuvers))}",
                )
            for j, d in enumerate(f.disturbances or ()):
                if d not in disturbances:
                    raise LocatedError(
                        ("faults", i, "disturbances", j),
                        f"unknown disturbance {d!r}; known: {', '.join(sorted(disturbances))}",
                    )
            if f.disturbances is not None and len(set(f.disturbances)) != len(f.disturbances):
                raise LocatedError(("faults", i, "disturbances"), "duplicate disturbance id")
        if len(set(self.stages)) != len(self.stages):
            raise LocatedError(("stages",), "duplicate stage")
        if "tune" in self.stages:
            if self.tuning is None:
                raise LocatedError(("tuning",), "required when stages include 'tune'")
            if not self.faults:
                raise LocatedError(("faults",), "at least one fault is required to tune")
        if self.tuning is not None:
            self._check_tuning(self.tuning)
        if "montecarlo" in self.stages and self.montecarlo is None:
            raise LocatedError(("montecarlo",), "required when stages include 'montecarlo'")
        if self.montecarlo is not None:
            check_montecarlo(self, self.montecarlo)
        return self

    def mc_maneuvers(self) -> tuple[Maneuver, ...]:
        """The maneuvers the Monte Carlo stage flies fault-free (``montecarlo.maneuvers``)."""
        mc = self.montecarlo
        if mc is None or mc.maneuvers is None:
            return self.maneuvers
        return tuple(m for m in self.maneuvers if m.id in mc.maneuvers)

    def mc_faults(self) -> tuple[Fault, ...]:
        """The faults the Monte Carlo stage flies (``montecarlo.faults``)."""
        mc = self.montecarlo
        if mc is None or mc.faults is None:
            return self.faults
        return tuple(f for f in self.faults if f.id in mc.faults)

    def mc_disturbances(self, fault: Fault | None = None) -> tuple[Disturbance, ...]:
        """The disturbances of the Monte Carlo stage (of ``fault``, when given)."""
        mc = self.montecarlo
        pool = self.disturbances if fault is None else self.fault_disturbances(fault)
        if mc is None or mc.disturbances is None:
            return pool
        return tuple(d for d in pool if d.id in mc.disturbances)

    def _check_tuning(self, tuning: TuningOptions) -> None:
        if "a" in tuning.parameters and self.fdd.residual.kind != "actuator_first_order":
            raise LocatedError(
                ("tuning", "parameters", "a"), "'a' is only tunable with actuator_first_order"
            )
        if tuning.clf_fault is not None:
            faults = {f.id: f for f in self.faults}
            fault = faults.get(tuning.clf_fault)
            if fault is None:
                raise LocatedError(
                    ("tuning", "clf_fault"),
                    f"unknown fault {tuning.clf_fault!r}; known: {', '.join(sorted(faults))}",
                )
            if fault.amplitude is None:
                raise LocatedError(
                    ("tuning", "clf_fault"), f"fault {fault.id!r} ({fault.kind}) has no amplitude"
                )
            if fault.kind == "loss_of_effectiveness" and tuning.clf_bracket is not None:
                if tuning.clf_bracket[1] > 1:
                    raise LocatedError(
                        ("tuning", "clf_bracket"), "a loss-of-effectiveness fraction is at most 1"
                    )

    # ---------------------------------------------------------------- helpers

    def maneuver(self, id: str) -> Maneuver:  # noqa: A002
        """The maneuver with this id (KeyError if none)."""
        return _by_id(self.maneuvers, id)

    def disturbance(self, id: str) -> Disturbance:  # noqa: A002
        """The disturbance with this id (KeyError if none)."""
        return _by_id(self.disturbances, id)

    def fault(self, id: str) -> Fault:  # noqa: A002
        """The fault with this id (KeyError if none)."""
        return _by_id(self.faults, id)

    def fault_disturbances(self, fault: Fault) -> tuple[Disturbance, ...]:
        """The disturbances a fault is flown with (all when ``fault.disturbances`` is None)."""
        if fault.disturbances is None:
            return self.disturbances
        return tuple(self.disturbance(d) for d in fault.disturbances)

    def points(self) -> tuple[EnvelopePoint, ...]:
        """The sampled grid Pi_N (see :func:`sample_points`), drawn once per scenario."""
        return sample_points(self.envelope, self.sampling, self.seed, reference=self.reference)

    def run_counts(self) -> dict[str, int]:
        """Number of simulation-stage runs.

        Fault-free: points x maneuvers x disturbances. Fault runs: for each fault,
        points x its disturbances (flown with its one maneuver).

        Returns
        -------
        dict
            ``points, maneuvers, disturbances, faults, fault_free_runs,
            fault_runs, runs``.
        """
        n = len(self.points())
        free = n * len(self.maneuvers) * len(self.disturbances)
        faulty = n * sum(len(self.fault_disturbances(f)) for f in self.faults)
        return {
            "points": n,
            "maneuvers": len(self.maneuvers),
            "disturbances": len(self.disturbances),
            "faults": len(self.faults),
            "fault_free_runs": free,
            "fault_runs": faulty,
            "runs": free + faulty,
        }

    @property
    def worstcase_options(self) -> WorstCaseOptions:
        """``worstcase`` or its defaults."""
        return self.worstcase if self.worstcase is not None else WorstCaseOptions()


@functools.lru_cache(maxsize=64)
def sample_points(
    envelope: Envelope,
    sampling: CornersSampling | FactorialSampling | LatinHypercubeSampling,
    seed: int,
    reference: EnvelopePoint | None = None,
) -> tuple[EnvelopePoint, ...]:
    """Sample the envelope; the same inputs always give the same points in the same order.

    The arrays come from :mod:`fddflight.scenario.sampling` (plain functions); the
    result is cached, so a scenario's grid is drawn once.

    Parameters
    ----------
    envelope : Envelope
        The ranges.
    sampling : CornersSampling, FactorialSampling or LatinHypercubeSampling
        The plan. ``corners``: the 2^4 corners, ``itertools.product`` order over
        :data:`ENVELOPE_AXES` with ``lo`` before ``hi`` (the first axis varies
        slowest). ``factorial``: evenly spaced levels, same order. ``lhs``: a
        Latin hypercube drawn from ``numpy.random.default_rng(seed)``.
    seed : int
        Scenario seed (used by ``lhs`` only).
    reference : EnvelopePoint, optional
        Appended when ``corners.include_reference`` is set; default: the
        envelope's centre.

    Returns
    -------
    tuple of EnvelopePoint
        Duplicates (from an axis with ``lo == hi``) are dropped, first kept.
    """
    from . import sampling as plans

    ranges = [envelope.range(ax) for ax in ENVELOPE_AXES]
    if isinstance(sampling, CornersSampling):
        rows = plans.corners(ranges)
        if sampling.include_reference:
            ref = reference if reference is not None else envelope.center()
            rows.append(tuple(ref.as_dict()[ax] for ax in ENVELOPE_AXES))
    elif isinstance(sampling, FactorialSampling):
        rows = plans.factorial(ranges, [sampling.levels_of(ax) for ax in ENVELOPE_AXES])
    elif isinstance(sampling, LatinHypercubeSampling):
        rows = plans.latin_hypercube(ranges, sampling.n, seed)
    else:  # pragma: no cover - the union is closed
        raise TypeError(f"unknown sampling plan {sampling!r}")
    return tuple(
        EnvelopePoint(**dict(zip(ENVELOPE_AXES, row, strict=True)))
        for row in plans.unique_rows(rows)
    )


def _by_id(items: tuple[Any, ...], id: str) -> Any:  # noqa: A002
    for item in items:
        if item.id == id:
            return item
    raise KeyError(id)
