"""The compiled parts' one rule: a build is used only if it was built from the source
beside it.

``setup.py`` builds each Cython module with the SHA-256 of its ``.pyx`` as
``SOURCE_SHA256``. An edited source without a rebuild (an editable install) would
otherwise run old code silently; such a build is refused with one warning, and the
caller runs its reference instead (the same bits, slower): the plant's Python loop
(:func:`fddflight.plant._loop.compiled_loop`), scipy's ``lfilter``
(:func:`fddflight.fdd.iir.compiled_filter`).
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path
from types import ModuleType

__all__ = ["built_from_source"]


def built_from_source(module: ModuleType, source: Path, instead: str) -> bool:
    """Whether ``module`` was built from ``source`` (True where the source is not
    installed beside it); else warn, naming what runs ``instead``, and return False."""
    if not source.exists():
        return True
    if hashlib.sha256(source.read_bytes()).hexdigest() == module.SOURCE_SHA256:
        return True
    warnings.warn(
        f"{module.__file__}: built from another {source.name}: {instead} runs instead "
        "(rebuild: pip install -e .)",
        RuntimeWarning,
        stacklevel=3,
    )
    return False
