"""The worst-case stage's error."""

from __future__ import annotations

from fddflight.evidence import EvidenceError

__all__ = ["WorstCaseError"]


class WorstCaseError(EvidenceError):
    """The worst-case search cannot run (no campaign results, bad eta file, ...)."""
