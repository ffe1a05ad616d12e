"""The closed-loop plant: the patched JSBSim 737, control law, actuator, faults.

:func:`model_fingerprint` identifies the plant's behaviour (its code, the project's
aircraft data and the jsbsim version) so that stored results of another plant are
never mixed with new ones.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_AIRCRAFT_DIR = _PACKAGE_DIR.parents[1] / "aircraft"


@lru_cache(maxsize=1)
def model_fingerprint() -> str:
    """sha256 of the plant's source files, ``aircraft/`` data and the jsbsim version.

    Examples
    --------
    >>> len(model_fingerprint())
    64
    """
    from importlib.metadata import version

    digest = hashlib.sha256(f"jsbsim {version('jsbsim')}\n".encode())
    files = sorted(_PACKAGE_DIR.glob("*.py")) + sorted(
        p for p in _AIRCRAFT_DIR.rglob("*") if p.is_file() and p.suffix in {".yaml", ".xml"}
    )
    for path in files:
        rel = path.name if path.parent == _PACKAGE_DIR else path.relative_to(_AIRCRAFT_DIR)
        digest.update(f"{rel}\n".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()
