"""The kill tests' hook of compaction: ``FDDFLIGHT_COMPACT_KILL_AT=<step>:<n>``.

Shared by the trace and the record compaction (``compact``, ``compact_records``), so one
variable drives a kill at any step of either (tests/test_compact*.py).
"""

from __future__ import annotations

import os
import signal

#: ``<step>:<n>`` kills this process with SIGKILL the n-th time it reaches ``step``
KILL_ENV = "FDDFLIGHT_COMPACT_KILL_AT"

_KILL_COUNTS: dict[str, int] = {}
#: a process killed with this one (a background compaction's campaign)
_ALSO: list[int] = []


def also_kill(pid: int) -> None:
    """Make a kill point SIGKILL ``pid`` first: a compaction running in a process of its
    own for a campaign dies as the campaign would, with it."""
    _ALSO[:] = [pid]


def counts() -> dict[str, int]:
    """The steps reached so far, by step: handed to a compaction's process and back, so
    that ``<step>:<n>`` counts over the whole campaign, whichever process reaches it."""
    return dict(_KILL_COUNTS)


def set_counts(reached: dict[str, int]) -> None:
    _KILL_COUNTS.clear()
    _KILL_COUNTS.update(reached)


def kill_point(step: str) -> None:
    """SIGKILL this process at the step :data:`KILL_ENV` names; a no-op unless it is set."""
    spec = os.environ.get(KILL_ENV)
    if not spec:
        return
    want, _, n = spec.partition(":")
    if want != step:
        return
    count = _KILL_COUNTS.get(step, 0) + 1
    _KILL_COUNTS[step] = count
    if count >= int(n or 1):
        for pid in _ALSO:
            os.kill(pid, signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)
