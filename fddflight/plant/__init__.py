"""The closed-loop plant: a patched JSBSim aircraft, control law, actuator, faults.

:func:`model_fingerprint` identifies the plant's behaviour (its code, one aircraft's
data folder and the jsbsim version) so that stored results of another plant are
never mixed with new ones.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


@lru_cache(maxsize=16)
def model_fingerprint(aircraft: str) -> str:
    """sha256 of the plant's source files, the aircraft's data folder and the jsbsim
    version (another aircraft's folder does not change it).

    Examples
    --------
    >>> len(model_fingerprint("fdd737"))
    64
    """
    from importlib.metadata import version

    from fddflight.scenario.aircraft import aircraft_dir

    folder = aircraft_dir(aircraft)
    digest = hashlib.sha256(f"jsbsim {version('jsbsim')}\naircraft {aircraft}\n".encode())
    files = (
        sorted(_PACKAGE_DIR.glob("*.py"))
        + sorted(_PACKAGE_DIR.glob("*.pyx"))
        + sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix in {".yaml", ".xml"})
    )
    for path in files:
        rel = path.name if path.parent == _PACKAGE_DIR else path.relative_to(folder)
        digest.update(f"{rel}\n".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()
