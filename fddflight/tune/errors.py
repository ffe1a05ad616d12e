"""The tuning stage's error: settings or traces it cannot work with."""

from __future__ import annotations

from fddflight.evidence.traces import EvidenceError

__all__ = ["TuneError"]


class TuneError(EvidenceError):
    """Traces or settings the tuning cannot work with; ``str()`` is one line."""
