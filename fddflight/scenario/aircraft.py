"""Where aircraft folders live, and the physical limits a scenario is checked against.

An aircraft is a folder ``<name>/`` holding its data (see docs/aircraft.md): the
JSBSim model it patches, mass data, configuration, actuator and hinge-moment data,
control-law gains and ``limits.yaml``. Folders are looked up in the directories of
``$FDDFLIGHT_AIRCRAFT_PATH`` (``os.pathsep``-separated, first match wins), then in the
project's ``aircraft/``. This module reads only ``limits.yaml``: scenario validation
needs the limits; the plant reads the rest.

Examples
--------
>>> limits = load_limits("fdd737")
>>> limits.cas_kt
(150.0, 340.0)
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .base import FastSafeLoader

__all__ = [
    "AIRCRAFT_PATH_ENV",
    "PROJECT_AIRCRAFT_DIR",
    "AircraftLimits",
    "AircraftNotFoundError",
    "aircraft_dir",
    "known_aircraft",
    "load_limits",
]

#: environment variable naming extra aircraft directories
AIRCRAFT_PATH_ENV = "FDDFLIGHT_AIRCRAFT_PATH"
#: the project's own aircraft folders
PROJECT_AIRCRAFT_DIR = Path(__file__).resolve().parents[2] / "aircraft"
#: unit of each axis, for messages
AXIS_UNITS = {"altitude_ft": "ft", "cas_kt": "kt", "mass_t": "t", "cg_mac": "% MAC"}


class AircraftNotFoundError(ValueError):
    """No aircraft folder of that name; the message lists the known ones."""


class AircraftLimitsError(ValueError):
    """A malformed ``limits.yaml``; ``str()`` is ``FILE: key: message``."""


def aircraft_search_path() -> tuple[Path, ...]:
    """``$FDDFLIGHT_AIRCRAFT_PATH`` entries, then the project's ``aircraft/``."""
    extra = [Path(p) for p in os.environ.get(AIRCRAFT_PATH_ENV, "").split(os.pathsep) if p]
    return (*extra, PROJECT_AIRCRAFT_DIR)


def known_aircraft() -> list[str]:
    """Names of every aircraft folder on the search path (those with a patch.yaml)."""
    names = set()
    for root in aircraft_search_path():
        if root.is_dir():
            names.update(p.parent.name for p in root.glob("*/patch.yaml"))
    return sorted(names)


def aircraft_dir(name: str) -> Path:
    """The folder of aircraft ``name`` (first match on the search path).

    Raises
    ------
    AircraftNotFoundError
        Naming the searched directories and the known aircraft.
    """
    if name and "/" not in name and name not in (".", ".."):
        for root in aircraft_search_path():
            if (root / name / "patch.yaml").is_file():
                return root / name
    known = ", ".join(known_aircraft()) or "none"
    raise AircraftNotFoundError(
        f"unknown aircraft {name!r}: no folder {name}/ with a patch.yaml in "
        f"{', '.join(str(p) for p in aircraft_search_path())} (known: {known})"
    )


class AircraftLimits(BaseModel):
    """Physical limits of one aircraft: ``(lo, hi)`` per envelope axis.

    Scenario validation refuses an envelope or reference outside them, naming the
    aircraft and the limit.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="aircraft folder name")
    altitude_ft: tuple[float, float] = Field(description="pressure altitude [ft]")
    cas_kt: tuple[float, float] = Field(description="calibrated airspeed [kt]")
    mass_t: tuple[float, float] = Field(description="mass [t]")
    cg_mac: tuple[float, float] = Field(description="centre of gravity [% MAC]")

    @field_validator("altitude_ft", "cas_kt", "mass_t", "cg_mac")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not value[0] < value[1]:
            raise ValueError(f"lower limit {value[0]:g} is not below the upper {value[1]:g}")
        return value

    def violation(self, axis: str, value: float) -> str | None:
        """``"390 is above the fdd737's 340 kt"``, or None when ``value`` is inside."""
        lo, hi = getattr(self, axis)
        unit = AXIS_UNITS[axis]
        if value < lo:
            return f"{value:g} is below the {self.name}'s {lo:g} {unit}"
        if value > hi:
            return f"{value:g} is above the {self.name}'s {hi:g} {unit}"
        return None


def read_mapping(
    path: Path, error: type[Exception], expected: str, raw: bytes | None = None
) -> dict:
    """The YAML mapping of an aircraft data file (``raw``: its bytes, when already
    read), or ``error`` with one line naming the file: unreadable, not YAML, or not
    ``expected`` (a mapping). The one reader of every file of ``aircraft/<name>/``."""
    try:
        text = path.read_bytes() if raw is None else raw
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.load(text, Loader=FastSafeLoader)  # noqa: S506 - the safe constructor
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: expected {expected}")
    return data


@lru_cache(maxsize=32)
def _load_limits(path: Path, name: str) -> AircraftLimits:
    data = read_mapping(path, AircraftLimitsError, "a mapping of axis: [lo, hi]")
    try:
        return AircraftLimits(name=name, **data)
    except (ValidationError, TypeError) as exc:
        if isinstance(exc, ValidationError):
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            raise AircraftLimitsError(f"{path}: {where}: {err['msg']}") from None
        raise AircraftLimitsError(f"{path}: {exc}") from None


def load_limits(name: str) -> AircraftLimits:
    """The physical limits of aircraft ``name`` (its ``limits.yaml``)."""
    return _load_limits(aircraft_dir(name) / "limits.yaml", name)


def widest_limits(names: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
    """The union of the limits of ``names`` (default: every aircraft on the search path)
    per envelope axis: what a schema for any of them accepts. An aircraft whose limits
    do not load is left out (``fddflight aircraft check`` names its error)."""
    out: dict[str, tuple[float, float]] = {}
    for name in known_aircraft() if names is None else names:
        try:
            lim = load_limits(name)
        except (AircraftLimitsError, AircraftNotFoundError):
            continue
        for axis in AXIS_UNITS:
            lo, hi = getattr(lim, axis)
            old = out.get(axis, (lo, hi))
            out[axis] = (min(old[0], lo), max(old[1], hi))
    return out
