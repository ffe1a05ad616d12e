"""Sampling plans of the envelope: the paper's corners, a full factorial, a Latin
hypercube (drawn by :func:`fddflight.scenario.models.sample_points`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal, Union

from pydantic import Field, field_validator

from .base import ENVELOPE_AXES, Int, _Frozen

__all__ = ["CornersSampling", "FactorialSampling", "LatinHypercubeSampling", "Sampling"]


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
