"""The scenario models' building blocks: frozen base, checked number types, located errors,
the YAML loader."""

from __future__ import annotations

from typing import Annotated, Any

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
)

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


#: the four envelope axes, in the order used everywhere (sampling, tables, maps)
ENVELOPE_AXES: tuple[str, ...] = ("altitude_ft", "cas_kt", "mass_t", "cg_mac")


#: libyaml's parser under PyYAML's safe constructor and resolver when PyYAML was built
#: with it: the same objects as ``yaml.SafeLoader``, about ten times faster (a worker's
#: first run spent 47 ms reading its aircraft's YAML files with the Python scanner)
FastSafeLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
