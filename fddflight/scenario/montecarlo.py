"""The ``montecarlo`` section: independent draws of the disturbances per point
(issue 14; the stage is :mod:`fddflight.montecarlo`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Field, field_validator

from .base import Float, Identifier, Int, LocatedError, _check_range, _Frozen
from .plans import LatinHypercubeSampling

__all__ = ["MonteCarloGrid", "MonteCarloGust", "MonteCarloOptions", "check_montecarlo"]


class MonteCarloGrid(_Frozen):
    """Monte Carlo draws at the scenario's own grid points (``sampling``)."""

    plan: Literal["grid"] = "grid"


MonteCarloPoints = Annotated[
    Union[MonteCarloGrid, LatinHypercubeSampling],  # noqa: UP007
    Field(discriminator="plan"),
]


_GustStart = tuple[Annotated[Float, Field(ge=0.0)], Annotated[Float, Field(ge=0.0)]]
_GustDuration = tuple[Annotated[Float, Field(gt=0.0, le=600.0)], Annotated[Float, Field(gt=0.0)]]
_GustAmplitude = tuple[
    Annotated[Float, Field(ge=-200.0, le=200.0)], Annotated[Float, Field(ge=-200.0, le=200.0)]
]


class MonteCarloGust(_Frozen):
    """Ranges of the discrete gust, drawn per draw for every disturbance that has a gust.

    A range left out keeps the disturbance's own value.

    Parameters
    ----------
    start_s : tuple of float or None
        ``(lo, hi)`` gust start [s].
    duration_s : tuple of float or None
        ``(lo, hi)`` gust length [s].
    amplitude_fps : tuple of float or None
        ``(lo, hi)`` signed peak gust velocity [ft/s].
    """

    start_s: _GustStart | None = Field(None, description="(lo, hi) gust start [s]")
    duration_s: _GustDuration | None = Field(None, description="(lo, hi) gust length [s]")
    amplitude_fps: _GustAmplitude | None = Field(
        None, description="(lo, hi) peak gust velocity [ft/s]"
    )

    @field_validator("start_s", "duration_s", "amplitude_fps")
    @classmethod
    def _ordered(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        return None if value is None else _check_range(value)


class MonteCarloOptions(_Frozen):
    """Statistical verification: independent draws of the disturbances per point.

    Every draw gets its own run seed (so its own JSBSim turbulence and sensor noise)
    and, where the disturbance has a gust, a gust drawn from ``gust``. The seed of a
    draw is a hash of the scenario seed, the point, the case (maneuver or fault, and
    disturbance) and the draw index: adding draws keeps the earlier ones.

    Parameters
    ----------
    draws : int
        Draws per point and case.
    points : MonteCarloGrid or LatinHypercubeSampling
        ``{plan: grid}`` (the scenario's grid) or ``{plan: lhs, n: N}`` (a Latin
        hypercube over the envelope, seeded from the scenario seed).
    confidence : float
        Confidence level of every bound.
    maneuvers, faults, disturbances : tuple of str or None
        Ids flown (fault-free: maneuvers x disturbances; faults: each fault with its
        disturbances among these); None: all of the scenario's.
    gust : MonteCarloGust or None
        Gust ranges; None keeps each disturbance's gust as it is (only turbulence and
        noise vary).
    bootstrap_resamples : int
        Resamples of the detection-time quantile intervals.
    """

    draws: Int = Field(ge=1, le=100_000, description="draws per point and case")
    points: MonteCarloPoints = Field(default_factory=MonteCarloGrid)
    confidence: Float = Field(0.95, ge=0.5, lt=1.0, description="confidence of the bounds")
    maneuvers: tuple[Identifier, ...] | None = Field(None, description="null: all")
    faults: tuple[Identifier, ...] | None = Field(None, description="null: all")
    disturbances: tuple[Identifier, ...] | None = Field(None, min_length=1, description="null: all")
    gust: MonteCarloGust | None = None
    bootstrap_resamples: Int = Field(2000, ge=100, le=1_000_000)


def check_montecarlo(scenario: Any, mc: MonteCarloOptions) -> None:
    """Cross-field rules of ``scenario.montecarlo`` (known ids, gust inside the run)."""
    known = {
        "maneuvers": {m.id for m in scenario.maneuvers},
        "faults": {f.id for f in scenario.faults},
        "disturbances": {d.id for d in scenario.disturbances},
    }
    for section, ids in known.items():
        chosen = getattr(mc, section)
        for j, item in enumerate(chosen or ()):
            if item not in ids:
                raise LocatedError(
                    ("montecarlo", section, j),
                    f"unknown {section[:-1]} {item!r}; known: {', '.join(sorted(ids))}",
                )
        if chosen is not None and len(set(chosen)) != len(chosen):
            raise LocatedError(("montecarlo", section), f"duplicate {section[:-1]} id")
    if mc.gust is not None and mc.gust.start_s is not None:
        if mc.gust.start_s[1] >= scenario.sim.duration_s:
            raise LocatedError(
                ("montecarlo", "gust", "start_s"),
                f"{mc.gust.start_s[1]:g} s is not inside sim.duration_s = "
                f"{scenario.sim.duration_s:g} s",
            )
    if not scenario.mc_maneuvers() and not scenario.mc_faults():
        raise LocatedError(("montecarlo",), "selects no maneuver and no fault to fly")
