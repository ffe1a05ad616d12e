"""The software versions a store's manifest and a tuning's JSON record, and their clock."""

from __future__ import annotations

import datetime as _dt
import platform
import sys
from importlib import metadata as _md

__all__ = ["software_versions", "utc_now"]


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _version(dist: str) -> str | None:
    try:
        return _md.version(dist)
    except _md.PackageNotFoundError:
        return None


def software_versions() -> dict[str, str | None]:
    """fddflight, jsbsim, python and the store libraries' versions (no jsbsim import)."""
    from fddflight import __version__

    return {
        "fddflight": __version__,
        "jsbsim": _version("jsbsim"),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "pyarrow": _version("pyarrow"),
        "platform": f"{sys.platform}-{platform.machine()}",
    }
