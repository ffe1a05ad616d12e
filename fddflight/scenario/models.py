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

import math
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

__all__ = [
    "ENVELOPE_AXES",
    "PHYSICAL_BOUNDS",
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
]

#: the four envelope axes, in the order used everywhere (sampling, tables, maps)
ENVELOPE_AXES: tuple[str, ...] = ("altitude_ft", "cas_kt", "mass_t", "cg_mac")

#: sanity bounds of each axis for any aircraft; each aircraft's own physical limits
#: (``aircraft/<name>/limits.yaml``) are checked by :class:`Scenario`: altitude in ft,
#: calibrated airspeed in kt, mass in t, CG in % MAC
PHYSICAL_BOUNDS: dict[str, tuple[float, float]] = {
    "altitude_ft": (-1000.0, 100000.0),
    "cas_kt": (10.0, 1000.0),
    "mass_t": (0.1, 1000.0),
    "cg_mac": (-100.0, 200.0),
}

#: ids of maneuvers, disturbances, faults and the scenario name
IDENTIFIER_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*$"


class LocatedError(ValueError):
    """A cross-field validation error that knows its field path.

    Parameters
    ----------
    loc : tuple of str or int
        Field path inside the scenario, e.g. ``("faults", 0, "maneuver")``.
    message : str
        What is wrong, one line.
    """

    def __init__(self, loc: tuple[str | int, ...], message: str) -> None:
        self.loc = tuple(loc)
        self.message = message
        super().__init__(f"{format_loc(self.loc)}: {message}")


def format_loc(loc: tuple[str | int, ...]) -> str:
    """Render a field path as ``a.b[2].c``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _no_bool(value: Any) -> Any:
    # pydantic's lax mode turns true/false into 1/0; a YAML `yes` where a number
    # belongs is a typo, not a number
    if isinstance(value, bool):
        raise ValueError("Input should be a number, not a boolean")
    return value


#: a float that refuses booleans (numeric strings such as YAML's ``1e3`` still parse)
Float = Annotated[float, BeforeValidator(_no_bool)]
#: an int that refuses booleans
Int = Annotated[int, BeforeValidator(_no_bool)]
Identifier = Annotated[str, Field(pattern=IDENTIFIER_PATTERN, min_length=1, max_length=64)]


class _Frozen(BaseModel):
    """Base: unknown keys refused, immutable, hashable (also with mapping fields)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def __hash__(self) -> int:  # dict-valued fields would break the default hash
        return hash((type(self).__name__, self.model_dump_json()))


def _nonzero(value: float) -> float:
    if value == 0:
        raise ValueError("Input should not be zero")
    return value


#: a float that must not be zero (signed sizes: deltas, amplitudes)
NonZeroFloat = Annotated[Float, AfterValidator(_nonzero)]


def _check_range(value: tuple[float, float]) -> tuple[float, float]:
    lo, hi = value
    if lo > hi:
        raise ValueError(f"range lower end {lo:g} is above its upper end {hi:g}")
    return value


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


# --------------------------------------------------------------------------- sampling


class CornersSampling(_Frozen):
    """The paper's grid: the 2^4 = 16 corners of the envelope.

    Parameters
    ----------
    include_reference : bool
        Also fly the reference point (appended after the corners).
    """

    plan: Literal["corners"] = "corners"
    include_reference: bool = Field(False, description="append the reference point")


class FactorialSampling(_Frozen):
    """Full factorial grid with evenly spaced levels from ``lo`` to ``hi``.

    Parameters
    ----------
    levels : int or mapping
        Levels per axis (>= 2), either one number for all axes or
        ``{axis: levels}`` naming all four axes.
    """

    plan: Literal["factorial"] = "factorial"
    levels: (
        Annotated[Int, Field(ge=2, le=101)]
        | dict[
            Literal["altitude_ft", "cas_kt", "mass_t", "cg_mac"],
            Annotated[Int, Field(ge=2, le=101)],
        ]
    ) = Field(description="levels per axis: one int for all, or {axis: int} for all four axes")

    @field_validator("levels")
    @classmethod
    def _all_axes(cls, value: Any) -> Any:
        if isinstance(value, Mapping):
            missing = [ax for ax in ENVELOPE_AXES if ax not in value]
            if missing:
                raise ValueError(f"levels missing for axis {', '.join(missing)}")
            return {ax: value[ax] for ax in ENVELOPE_AXES}
        return value

    def levels_of(self, axis: str) -> int:
        """Number of levels on ``axis``."""
        if isinstance(self.levels, Mapping):
            return int(self.levels[axis])
        return int(self.levels)


class LatinHypercubeSampling(_Frozen):
    """Latin hypercube over the envelope, drawn with the scenario seed.

    Parameters
    ----------
    n : int
        Number of points (>= 1): each axis is cut into ``n`` equal strata and
        every stratum holds exactly one point.
    """

    plan: Literal["lhs"] = "lhs"
    n: Annotated[Int, Field(ge=1, le=1_000_000)] = Field(description="number of points")


Sampling = Annotated[
    Union[CornersSampling, FactorialSampling, LatinHypercubeSampling],  # noqa: UP007
    Field(discriminator="plan"),
]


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


# --------------------------------------------------------------------------- maneuvers (U)


_StartS = Annotated[Float, Field(ge=0.0, description="start time [s]")]


class _Maneuver(_Frozen):
    id: Identifier = Field(description="unique maneuver id")


class Level(_Maneuver):
    """Trimmed level flight with the autopilot holding altitude, heading and speed."""

    kind: Literal["level"] = "level"
    start_s: _StartS = 0.0


class Turn(_Maneuver):
    """Coordinated autopilot turn.

    Parameters
    ----------
    bank_deg : float
        Bank angle magnitude (0, 45] [deg].
    direction : {"left", "right"}
        Turn direction.
    start_s : float
        Roll-in start [s].
    duration_s : float or None
        Time from ``start_s`` to the roll-out [s]; ``None`` holds the bank to the end.
    roll_rate_dps : float
        Roll-in and roll-out rate [deg/s].
    """

    kind: Literal["turn"] = "turn"
    bank_deg: Float = Field(gt=0.0, le=45.0, description="bank angle magnitude [deg]")
    direction: Literal["left", "right"] = Field(description="turn direction")
    start_s: _StartS
    duration_s: Float | None = Field(
        None, gt=0.0, description="time to roll-out [s]; null holds the bank to the end"
    )
    roll_rate_dps: Float = Field(5.0, gt=0.0, le=30.0, description="roll rate [deg/s]")

    @property
    def signed_bank_deg(self) -> float:
        """Bank angle with sign, positive right wing down."""
        return self.bank_deg if self.direction == "right" else -self.bank_deg


class _Doublet(_Maneuver):
    """A piloted doublet superimposed on the autopilot output: +a, then -a.

    Parameters
    ----------
    half_period_s : float
        Duration of each half of the doublet [s].
    start_s : float
        Start time [s].
    rise_s : float
        Time each edge takes (a pilot's input has a finite rate; 0 gives steps).
    """

    half_period_s: Float = Field(gt=0.0, le=30.0, description="half period [s]")
    start_s: _StartS
    rise_s: Float = Field(0.3, ge=0.0, le=5.0, description="duration of each edge [s]")


class PitchDoublet(_Doublet):
    """Piloted elevator doublet (see :class:`_Doublet` for the timing fields).

    Parameters
    ----------
    amplitude_deg : float
        Elevator amplitude [deg], nonzero, first half positive (trailing edge down)
        when positive.
    """

    kind: Literal["pitch_doublet"] = "pitch_doublet"
    amplitude_deg: NonZeroFloat = Field(ge=-10.0, le=10.0, description="elevator amplitude [deg]")


class RollDoublet(_Doublet):
    """Piloted aileron doublet (see :class:`_Doublet` for the timing fields).

    Parameters
    ----------
    amplitude_deg : float
        Aileron amplitude [deg], nonzero.
    """

    kind: Literal["roll_doublet"] = "roll_doublet"
    amplitude_deg: NonZeroFloat = Field(ge=-20.0, le=20.0, description="aileron amplitude [deg]")


class AltitudeChange(_Maneuver):
    """Autopilot climb or descent to a new altitude.

    Parameters
    ----------
    delta_ft : float
        Altitude change [ft], nonzero (positive climbs).
    vertical_speed_fpm : float
        Target vertical speed magnitude [ft/min].
    start_s : float
        Start time [s].
    """

    kind: Literal["altitude_change"] = "altitude_change"
    delta_ft: NonZeroFloat = Field(ge=-10000.0, le=10000.0, description="altitude change [ft]")
    vertical_speed_fpm: Float = Field(1500.0, gt=0.0, le=6000.0, description="[ft/min]")
    start_s: _StartS


class HeadingChange(_Maneuver):
    """Autopilot heading change (a turn that ends on a new heading).

    Parameters
    ----------
    delta_deg : float
        Heading change [deg] in [-180, 180], nonzero (positive turns right).
    max_bank_deg : float
        Bank angle limit (0, 45] [deg].
    start_s : float
        Start time [s].
    """

    kind: Literal["heading_change"] = "heading_change"
    delta_deg: NonZeroFloat = Field(ge=-180.0, le=180.0, description="heading change [deg]")
    max_bank_deg: Float = Field(25.0, gt=0.0, le=45.0, description="bank limit [deg]")
    start_s: _StartS


class SpeedChange(_Maneuver):
    """Autothrottle speed change at constant altitude.

    Parameters
    ----------
    delta_kt : float
        Calibrated airspeed change [kt], nonzero.
    start_s : float
        Start time [s].
    """

    kind: Literal["speed_change"] = "speed_change"
    delta_kt: NonZeroFloat = Field(ge=-100.0, le=100.0, description="CAS change [kt]")
    start_s: _StartS


Maneuver = Annotated[
    Union[  # noqa: UP007
        Level, Turn, PitchDoublet, RollDoublet, AltitudeChange, HeadingChange, SpeedChange
    ],
    Field(discriminator="kind"),
]


# --------------------------------------------------------------------------- disturbances (D)


class Turbulence(_Frozen):
    """JSBSim turbulence.

    Parameters
    ----------
    model : {"milspec", "tustin"}
        JSBSim ``atmosphere/turb-type`` 3 (Milspec Dryden) or 4 (Tustin).
    severity : int
        ``atmosphere/turbulence/milspec/severity``: MIL-F-8785C
        probability-of-exceedance index 0..7 (0 off, 3 light, 4 moderate,
        6 severe). Above 2000 ft it alone sets the intensity.
    windspeed_20ft_kt : float
        Wind speed at 20 ft above ground [kt] (JSBSim takes ft/s: the plant
        converts); sets the intensity below 1000 ft. JSBSim's reference values:
        light 15 kt, moderate 30 kt, severe 45 kt.
    """

    model: Literal["milspec", "tustin"] = Field("milspec", description="JSBSim turbulence model")
    severity: Int = Field(ge=0, le=7, description="probability-of-exceedance index 0..7")
    windspeed_20ft_kt: Float = Field(ge=0.0, le=150.0, description="wind at 20 ft AGL [kt]")


class Gust(_Frozen):
    """A discrete ``1 - cos`` gust.

    Velocity ``amplitude_fps / 2 * (1 - cos(2 pi (t - start_s) / duration_s))``
    for ``start_s <= t <= start_s + duration_s``, zero otherwise.

    Parameters
    ----------
    start_s : float
        Start time [s].
    duration_s : float
        Gust length in time [s].
    amplitude_fps : float
        Peak gust velocity [ft/s].
    axis : {"vertical", "lateral", "longitudinal"}
        Direction of the gust velocity in the local frame: vertical positive up,
        lateral positive from the left (blowing towards the right of the initial
        heading), longitudinal positive head-on (against the initial heading).
    shape : {"one_minus_cosine"}
        Gust shape.
    """

    start_s: _StartS
    duration_s: Float = Field(gt=0.0, le=600.0, description="gust duration [s]")
    amplitude_fps: Float = Field(ge=-200.0, le=200.0, description="peak gust velocity [ft/s]")
    axis: Literal["vertical", "lateral", "longitudinal"] = "vertical"
    shape: Literal["one_minus_cosine"] = "one_minus_cosine"


class Disturbance(_Frozen):
    """One member of the disturbance set D.

    Parameters
    ----------
    id : str
        Unique id.
    turbulence : Turbulence or None
        Continuous turbulence, or none.
    gust : Gust or None
        A discrete gust, or none.
    sensor_noise_deg : float
        Standard deviation of white noise on the rod position measurement y [deg].
    """

    id: Identifier = Field(description="unique disturbance id")
    turbulence: Turbulence | None = None
    gust: Gust | None = None
    sensor_noise_deg: Float = Field(0.0, ge=0.0, le=5.0, description="noise std on y [deg]")


# --------------------------------------------------------------------------- faults (F)


class _Fault(_Frozen):
    #: name of the field holding the fault's amplitude (None: no amplitude)
    amplitude_field: ClassVar[str | None] = None

    id: Identifier = Field(description="unique fault id")
    onset_s: Float = Field(ge=0.0, description="fault onset time t_f [s]")
    maneuver: Identifier = Field(description="id of the maneuver flown with this fault")
    disturbances: tuple[Identifier, ...] | None = Field(
        None, min_length=1, description="ids of the disturbances flown with it; null: all"
    )

    @property
    def amplitude(self) -> float | None:
        """The fault's scalar size (signed, as configured); None for a jam."""
        if self.amplitude_field is None:
            return None
        return float(getattr(self, self.amplitude_field))

    def with_amplitude(self, value: float) -> _Fault:
        """A validated copy with amplitude magnitude ``value``, keeping the sign.

        Parameters
        ----------
        value : float
            New amplitude magnitude, > 0 (the C_LF bisection variable).

        Returns
        -------
        Fault
            The copy; range checks of the fault class apply.

        Raises
        ------
        ValueError
            For a jam (no amplitude), a non-positive ``value`` or one out of range.
        """
        if self.amplitude_field is None:
            raise ValueError(f"fault {self.id!r} ({self.kind}) has no amplitude")  # type: ignore[attr-defined]
        if not value > 0 or not math.isfinite(value):
            raise ValueError(f"amplitude magnitude must be positive and finite, got {value!r}")
        signed = math.copysign(float(value), getattr(self, self.amplitude_field))
        return type(self).model_validate({**self.model_dump(), self.amplitude_field: signed})


class Jam(_Fault):
    """The rod freezes at its position at fault onset."""

    kind: Literal["jam"] = "jam"


class Bias(_Fault):
    """A constant offset added to the actuator command from onset.

    Parameters
    ----------
    amplitude_deg : float
        Bias [deg], nonzero.
    """

    amplitude_field: ClassVar[str | None] = "amplitude_deg"
    kind: Literal["bias"] = "bias"
    amplitude_deg: NonZeroFloat = Field(ge=-30.0, le=30.0, description="bias [deg]")


class Runaway(_Fault):
    """A ramp added to the command from onset (hardover at the position limit).

    Parameters
    ----------
    rate_dps : float
        Ramp rate [deg/s], nonzero.
    """

    amplitude_field: ClassVar[str | None] = "rate_dps"
    kind: Literal["runaway"] = "runaway"
    rate_dps: NonZeroFloat = Field(ge=-100.0, le=100.0, description="runaway rate [deg/s]")


class Oscillation(_Fault):
    """A sinusoid added to the command from onset.

    Parameters
    ----------
    amplitude_deg : float
        Sine amplitude [deg], > 0.
    frequency_hz : float
        Frequency [Hz], > 0.
    """

    amplitude_field: ClassVar[str | None] = "amplitude_deg"
    kind: Literal["oscillation"] = "oscillation"
    amplitude_deg: Float = Field(gt=0.0, le=30.0, description="amplitude [deg]")
    frequency_hz: Float = Field(gt=0.0, le=50.0, description="frequency [Hz]")


class LossOfEffectiveness(_Fault):
    """The rod answers only ``1 - fraction`` of command changes from onset.

    From onset the rod tracks ``x_onset + (1 - fraction) (u - x_onset)`` (see
    :mod:`fddflight.plant.faults`); ``fraction = 1`` leaves it at ``x_onset``.

    Parameters
    ----------
    fraction : float
        Fraction of the response lost, in (0, 1].
    """

    amplitude_field: ClassVar[str | None] = "fraction"
    kind: Literal["loss_of_effectiveness"] = "loss_of_effectiveness"
    fraction: Float = Field(gt=0.0, le=1.0, description="fraction of the response lost")


Fault = Annotated[
    Union[Jam, Bias, Runaway, Oscillation, LossOfEffectiveness],  # noqa: UP007
    Field(discriminator="kind"),
]


# --------------------------------------------------------------------------- FDD structure


class FirstOrderResidual(_Frozen):
    """Paper eq. 26 for the actuator model ``y = k0/(s + k0) (u + f)``.

    Parameters
    ----------
    a_1ps : float
        Residual filter pole a [1/s] (R_f = a/(s + a)).
    k0_1ps : float
        Linear actuator gain k0 [1/s] (15.7: time constant 63 ms).
    """

    kind: Literal["actuator_first_order"] = "actuator_first_order"
    a_1ps: Float = Field(10.0, gt=0.0, le=1000.0, description="filter pole a [1/s]")
    k0_1ps: Float = Field(15.7, gt=0.0, le=1000.0, description="actuator gain k0 [1/s]")


class TransferFunctionResidual(_Frozen):
    """A general residual ``r = Y(s) y + U(s) u`` from continuous transfer functions.

    Coefficients are in descending powers of s; each must be proper.

    Parameters
    ----------
    y_num, y_den, u_num, u_den : tuple of float
        Numerator and denominator of the y and u channels.
    method : str
        Discretisation method (scipy ``cont2discrete``).
    """

    kind: Literal["transfer_function"] = "transfer_function"
    y_num: tuple[Float, ...] = Field(min_length=1, description="y-channel numerator")
    y_den: tuple[Float, ...] = Field(min_length=1, description="y-channel denominator")
    u_num: tuple[Float, ...] = Field(min_length=1, description="u-channel numerator")
    u_den: tuple[Float, ...] = Field(min_length=1, description="u-channel denominator")
    method: Literal["zoh", "foh", "bilinear", "impulse"] = "zoh"

    @model_validator(mode="after")
    def _proper(self) -> TransferFunctionResidual:
        for ch in ("y", "u"):
            num, den = getattr(self, f"{ch}_num"), getattr(self, f"{ch}_den")
            if den[0] == 0:
                raise LocatedError((f"{ch}_den",), "leading coefficient must not be zero")
            if len(_strip(num)) > len(den):
                raise LocatedError((f"{ch}_num",), "transfer function must be proper")
        return self


def _strip(coeffs: tuple[float, ...]) -> tuple[float, ...]:
    i = 0
    while i < len(coeffs) - 1 and coeffs[i] == 0:
        i += 1
    return coeffs[i:]


Residual = Annotated[
    Union[FirstOrderResidual, TransferFunctionResidual],  # noqa: UP007
    Field(discriminator="kind"),
]


class NarendraParams(_Frozen):
    """Narendra evaluation filter, paper eq. 8.

    ``theta(t) = alpha |r(t)| + beta int_0^t exp(-gamma (t - tau)) |r(tau)| dtau``

    Parameters
    ----------
    alpha : float
        Instantaneous weight [-], >= 0.
    beta : float
        Weight of the fading-memory integral [1/s], >= 0.
    gamma_1ps : float
        Forgetting factor gamma [1/s], >= 0.
    """

    alpha: Float = Field(ge=0.0, description="instantaneous weight [-]")
    beta: Float = Field(ge=0.0, description="integral weight [1/s]")
    gamma_1ps: Float = Field(ge=0.0, description="forgetting factor [1/s]")

    @model_validator(mode="after")
    def _not_zero(self) -> NarendraParams:
        if self.alpha == 0 and self.beta == 0:
            raise LocatedError(("alpha",), "alpha and beta are both zero: theta would be 0")
        return self


class FDDConfig(_Frozen):
    """The FDD structure and its parameters eta.

    Parameters
    ----------
    residual : FirstOrderResidual or TransferFunctionResidual
        Residual generator (``kind`` selects).
    evaluation : NarendraParams
        Residual evaluation filter.
    threshold : float or None
        Fixed threshold J_th [deg]; None derives ``(1 + eps) J_f`` from the
        fault-free runs.
    """

    residual: Residual
    evaluation: NarendraParams
    threshold: Float | None = Field(None, gt=0.0, description="fixed J_th; null: (1+eps) J_f")


class Requirements(_Frozen):
    """Certification requirements.

    Parameters
    ----------
    t_d_s : float
        Detectability window t_d after fault onset [s] (J_d, eq. 11).
    eps : float
        Threshold margin in [0, 1): ``(1+eps) J_f <= J_th <= (1-eps) J_d``.
    detection_time_s : float
        Required worst-case detection time C_DT [s].
    """

    t_d_s: Float = Field(gt=0.0, le=600.0, description="detectability window [s]")
    eps: Float = Field(0.05, ge=0.0, lt=1.0, description="threshold margin [-]")
    detection_time_s: Float = Field(gt=0.0, le=600.0, description="required C_DT [s]")


# --------------------------------------------------------------------------- tuning / worst case

TUNABLE_PARAMETERS: tuple[str, ...] = ("alpha", "beta", "gamma", "a")

_ParamRange = tuple[Annotated[Float, Field(ge=0.0)], Annotated[Float, Field(ge=0.0)]]


class TuningOptions(_Frozen):
    """Tuning problems (17)-(20), solved by differential evolution.

    Parameters
    ----------
    parameters : mapping
        ``{name: (lo, hi)}`` searched or ``{name: value}`` fixed, for names in
        alpha, beta, gamma (gamma_1ps) and a (a_1ps); names left out keep their
        ``fdd`` value.
    problems : tuple of str
        Which problems to solve: ``min_crb`` (17), ``min_cdt`` (18), ``min_clf``
        (19), ``weighted`` (20).
    weights : tuple of float
        ``(nu1, nu2)`` of the weighted problem ``nu1 C_DT + nu2 C_LF``.
    popsize, maxiter, tol, polish, workers
        scipy ``differential_evolution`` options (workers -1: all cores).
    clf_fault : str or None
        Id of the amplitude fault class whose amplitude C_LF bisects.
    clf_bracket : tuple of float or None
        ``(lo, hi)`` amplitude magnitudes bracketing C_LF, in the fault's unit.
    clf_rel_tol : float
        Relative tolerance of the bisection.
    """

    parameters: dict[
        Literal["alpha", "beta", "gamma", "a"], _ParamRange | Annotated[Float, Field(ge=0.0)]
    ] = Field(min_length=1, description="{name: [lo, hi]} searched or {name: value} fixed")
    problems: tuple[Literal["min_crb", "min_cdt", "min_clf", "weighted"], ...] = Field(
        ("min_crb",), min_length=1, description="problems (17)-(20) to solve"
    )
    weights: tuple[Annotated[Float, Field(ge=0.0)], Annotated[Float, Field(ge=0.0)]] = Field(
        (1.0, 1.0), description="(nu1, nu2) of the weighted problem"
    )
    popsize: Int = Field(15, ge=1, le=1000)
    maxiter: Int = Field(100, ge=1, le=100000)
    tol: Float = Field(1e-6, gt=0.0, lt=1.0)
    polish: bool = True
    workers: Int = Field(1, ge=-1, description="parallel evaluations; -1: all cores")
    clf_fault: Identifier | None = Field(None, description="fault id whose amplitude C_LF bisects")
    clf_bracket: tuple[Annotated[Float, Field(gt=0.0)], Annotated[Float, Field(gt=0.0)]] | None = (
        Field(None, description="(lo, hi) amplitude magnitude bracket")
    )
    clf_rel_tol: Float = Field(0.02, gt=0.0, lt=1.0, description="bisection relative tolerance")

    @field_validator("parameters")
    @classmethod
    def _ranges(cls, value: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in TUNABLE_PARAMETERS:
            if name not in value:
                continue
            v = value[name]
            if isinstance(v, tuple):
                _check_range(v)
            if name == "a" and min(v if isinstance(v, tuple) else (v,)) <= 0:
                raise ValueError("a must be positive")
            out[name] = v
        if not any(isinstance(v, tuple) and v[0] < v[1] for v in out.values()):
            raise ValueError("no free parameter: give at least one (lo, hi) range with lo < hi")
        return out

    @field_validator("problems")
    @classmethod
    def _unique_problems(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(value)) != len(value):
            raise ValueError("duplicate problem")
        return value

    @field_validator("workers")
    @classmethod
    def _workers(cls, value: int) -> int:
        if value == 0:
            raise ValueError("workers must be >= 1, or -1 for all cores")
        return value

    @model_validator(mode="after")
    def _clf(self) -> TuningOptions:
        if self.weights == (0.0, 0.0):
            raise LocatedError(("weights",), "weights must not both be zero")
        if self.clf_bracket is not None and self.clf_bracket[0] >= self.clf_bracket[1]:
            raise LocatedError(("clf_bracket",), "lower end must be below the upper end")
        needs = [p for p in self.problems if p in ("min_clf", "weighted")]
        if needs and self.clf_fault is None:
            raise LocatedError(("clf_fault",), f"required by problem {needs[0]!r}")
        if self.clf_fault is not None and self.clf_bracket is None:
            raise LocatedError(("clf_bracket",), "required when clf_fault is set")
        return self


class WorstCaseOptions(_Frozen):
    """Global worst-case search over the continuous envelope (new simulations).

    Parameters
    ----------
    maxiter : int
        Differential evolution generations.
    popsize : int
        Population size multiplier.
    refine : bool
        Refine the best point with a local search.
    """

    maxiter: Int = Field(20, ge=1, le=10000)
    popsize: Int = Field(8, ge=1, le=1000)
    refine: bool = True


# --------------------------------------------------------------------------- scenario


Stage = Literal["simulate", "tune", "worstcase", "report"]
STAGES: tuple[str, ...] = ("simulate", "tune", "worstcase", "report")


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
        return self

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
        """The sampled grid Pi_N (see :func:`fddflight.scenario.sample_points`)."""
        from .sampling import sample_points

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


def _by_id(items: tuple[Any, ...], id: str) -> Any:  # noqa: A002
    for item in items:
        if item.id == id:
            return item
    raise KeyError(id)
