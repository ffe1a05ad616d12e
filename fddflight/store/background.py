"""A compaction beside the next stage, in a process of its own: :class:`BackgroundCompaction`.

The campaign compacts a stage's search stores while the next stage runs (it reads and
writes only its own store, ``campaign.runner.STAGE_STORES``). In a thread of the
campaign's process the two fought for the GIL: a compaction's reads and hashes release
it for a moment and wait up to the switch interval to get it back from a stage drawing
figures or reading traces, so each slowed the other (the turn's worst-case store, 5852
runs, beside the report: 27 s of compaction and 29 s of report, against 10 s and 12 s
alone). A process of its own shares only the cores.

The child sees the parent's environment as it is at the start (so the kill tests' hook
:data:`~fddflight.store._killpoint.KILL_ENV` acts there), ignores Ctrl-C, and exits when
the campaign's process dies, however it dies: a compaction is kill-safe at every step
(:mod:`fddflight.store.compact`), and none outlives its campaign to race a rerun's.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from fddflight.store import _killpoint
from fddflight.store._atomic import pid_alive

__all__ = ["BackgroundCompaction", "CompactionLost", "exit_with_campaign"]

#: how often a helper process (the compaction, the fly-ahead, a local pool's worker)
#: looks whether the campaign's process is still alive
PARENT_POLL_S = 0.2


class CompactionLost(RuntimeError):
    """The compaction's process ended without a result (killed, crashed)."""


def exit_with_campaign(pid: int, ppid: int | None = None, code: int = 1) -> None:
    """Exit with ``code`` once the campaign's process ``pid`` is gone (a zombie counts as
    gone), or this process's parent changed (with spawn the parent is the campaign; a
    forkserver lives on while a child it forked does, so there the pid test is the one
    that acts). Every helper process of a campaign watches it so: the compaction, the
    worst case flown ahead, the local pool's workers."""
    while pid_alive(pid) and (ppid is None or os.getppid() == ppid):
        time.sleep(PARENT_POLL_S)
    os._exit(code)


def _child(
    conn: Any,
    root: str,
    folders: tuple[str, ...],
    env: dict[str, str],
    pid: int,
    reached: dict[str, int],
) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the campaign decides
    os.environ.clear()
    os.environ.update(env)
    threading.Thread(target=exit_with_campaign, args=(pid, os.getppid()), daemon=True).start()
    # a kill test's SIGKILL is one of the whole campaign, counted over the whole campaign
    _killpoint.also_kill(pid)
    _killpoint.set_counts(reached)
    from fddflight.store._collector import collector_paused
    from fddflight.store.compact import compact_stores

    try:
        # the process is the compaction's alone: no collection walks its parsed footers
        # (thousands of small objects a run, none in a cycle; a third of its time)
        with collector_paused():
            message: tuple[str, Any, dict] = ("ok", compact_stores(Path(root), folders), {})
    except BaseException as exc:  # noqa: BLE001 - raised again by wait() in the parent
        message = ("error", exc, {})
    message[2].update(_killpoint.counts())
    try:
        conn.send(message)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:  # does not pickle
        text = str(message[1]).strip().splitlines()
        lost = RuntimeError(f"{type(message[1]).__name__}: {text[0] if text else exc}")
        conn.send(("error", lost, message[2]))
    conn.close()


class BackgroundCompaction:
    """:func:`~fddflight.store.compact.compact_stores` of ``root``'s ``folders`` in a
    process of ``context``'s own, while the caller goes on; :meth:`wait` for its result.

    A kill at any moment is one during a compaction: the next compaction or
    :meth:`Store.open_for` finishes or rolls it back. :meth:`wait` raises what the
    compaction raised (an ``OSError`` keeps its errno, so a full disk is still one), or
    :class:`CompactionLost` when its process died without a result.
    """

    def __init__(
        self,
        root: Path | str,
        folders: Iterable[str],
        *,
        context: mp.context.BaseContext,
    ) -> None:
        self.folders = tuple(folders)
        self._outcome: tuple[str, Any] | None = None
        # the executor's (``execution.context.campaign_context``: forkserver with the workers'
        # preload, never a plain fork of a process with threads): were the compaction the
        # first to start the forkserver with another, a later preload would be lost
        self._conn, child_conn = context.Pipe(duplex=False)
        # a daemon: an interrupted campaign ends it on its way out, as it does mid-compaction
        self._proc = context.Process(
            target=_child,
            args=(
                child_conn,
                str(root),
                self.folders,
                dict(os.environ),
                os.getpid(),
                _killpoint.counts(),
            ),
            name="fddflight-compaction",
            daemon=True,
        )
        try:
            self._proc.start()
        except BaseException:  # no process (too many open files, no memory): no pipe left
            self._conn.close()
            child_conn.close()
            raise
        child_conn.close()

    def wait(self) -> Any:
        """Wait for the compaction; its result (a ``CompactResult``), or what it raised
        (the same again on a later call). Ctrl-C while waiting kills the compaction (it
        is kill-safe) and is raised at once."""
        if self._outcome is None:
            try:
                kind, value, reached = self._conn.recv()
                _killpoint.set_counts(reached)
                self._outcome = (kind, value)
            except EOFError:
                self._proc.join()
                self._outcome = (
                    "error",
                    CompactionLost(
                        f"the compaction of {', '.join(self.folders)} ended without a result "
                        f"(exit code {self._proc.exitcode}); its per-run files are kept"
                    ),
                )
            except Exception as exc:  # noqa: BLE001 - e.g. a result that does not unpickle
                self._outcome = ("error", exc)
            except BaseException:  # Ctrl-C: the child ignores it, so it is ended here
                self._proc.kill()
                self._proc.join()
                raise
            finally:
                self._conn.close()
            self._proc.join()
        kind, value = self._outcome
        if kind == "error":
            raise value
        return value
