"""This process's share of the machine, for work that must only use what is left over.

:func:`idle_priority` for CPU time, :func:`prefer_oom_kill` for memory: what
:mod:`fddflight.worstcase.ahead` runs beside the tuning uses both, so that it never
takes a core or the memory the tuning's own processes need.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["idle_priority", "prefer_oom_kill"]


def idle_priority() -> str:
    """Run this process (and the processes it starts) only on CPU time nothing else wants.

    ``SCHED_IDLE`` where the OS has it (Linux): a normal process that wakes up takes the
    core at once. Else nice 19, which still leaves a normal process a share to wait for.
    Returns which one was set (``"idle"``, ``"nice"`` or ``"none"``).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # type: ignore[attr-defined]
        return "idle"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(19)
        return "nice"
    except OSError:
        return "none"


def prefer_oom_kill() -> None:
    """Make this process (and those it starts) the kernel's first choice when memory
    runs out (Linux ``oom_score_adj`` 1000; nothing elsewhere)."""
    with contextlib.suppress(OSError):
        with open("/proc/self/oom_score_adj", "w") as f:
            f.write("1000")
