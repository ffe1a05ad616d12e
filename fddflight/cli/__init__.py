"""Command-line entry point: ``fddflight <group> <command>``.

Each command group lives in its own module exposing ``register(subparsers)``; the
module imports its heavy dependencies inside the handler so ``fddflight --help``
stays fast. A handler returns the process exit code.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from fddflight import __version__

#: command modules, in the order they appear in ``--help``
COMMAND_MODULES = (
    "scenario",
    "aircraft",
    "sim",
    "campaign",
    "tune",
    "worstcase",
    "montecarlo",
    "report",
    "plot",
    "check",
    "export",
)


class UserError(Exception):
    """An error caused by the user's input; printed as one line, exit code 2."""


#: what ``fddflight --help`` says above the command list (plain text, no markup)
DESCRIPTION = (
    "Simulate, tune and verify a fault detector over a flight envelope: JSBSim "
    "closed-loop campaigns (see README.md). 'fddflight COMMAND --help' for each command."
)

_RST_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """A docstring as help text: RST roles and double backquotes removed.

    ``:func:`x``` and ````x```` become ``x``.

    Examples
    --------
    >>> plain("Writes ``DIR/report.html``; see :func:`~fddflight.report.build`.")
    'Writes DIR/report.html; see fddflight.report.build.'
    """
    text = _RST_ROLE.sub(lambda m: m.group(1), text)
    return text.replace("``", "")


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1 (worker counts, DE sizes)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def fake_plant() -> Any:
    """The fake plant ``$FDDFLIGHT_FAKE_PLANT`` asks for (``execution.fake.from_env``), or
    None; a malformed value is the command's one-line error naming the variable."""
    from fddflight.execution.fake import from_env

    try:
        return from_env()
    except (ValueError, TypeError) as exc:
        raise UserError(f"FDDFLIGHT_FAKE_PLANT: {exc}") from None


def compacted_after(stage: str, root: object) -> int:
    """Compact the search store a stage run on its own flew into, as the campaign does
    after the stage (called once its results are written and shown); 0, or 1 when the
    compaction failed. A store in use by another command is left alone, in one line; a
    failure is one line too (the stage's results stand, its per-run files are kept and a
    later compaction moves them); a full disk raises (exit 3)."""
    from fddflight.campaign.runner import compact_stage_store
    from fddflight.execution.executor import one_line
    from fddflight.store import as_disk_full

    try:
        note = compact_stage_store(root, stage)
    except Exception as exc:  # noqa: BLE001 - the stage is done; the compaction is reported
        full = as_disk_full(exc)
        if full is not None:
            raise full from None
        print(f"fddflight {stage}: its store was not compacted ({one_line(exc)})", file=sys.stderr)
        return 1
    if note is not None:
        print(f"fddflight {stage}: {note}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fddflight", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"fddflight {__version__}")
    subparsers = parser.add_subparsers(dest="group", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"fddflight.cli.{name}").register(subparsers)
    return parser


#: exit code of a command stopped by a full disk, a quota, a read-only filesystem or a
#: failed write-back (``store.integrity.WritebackFailed``)
EXIT_DISK = 3
#: errno values of :data:`EXIT_DISK` (ENOSPC, EDQUOT, EROFS)
_DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})


def _forget_caught_interrupt() -> None:
    """Let a caught Ctrl-C end in exit status 130, not in death by SIGINT.

    CPython 3.11 notes a KeyboardInterrupt that escapes code run by ``exec()`` of a
    string (a dataclass being built while a module is imported, say) as *unhandled*,
    even once it is caught further up, and then ends the process with SIGINT after
    the normal clean-up (measured: 2 of 36 Ctrl-Cs during start-up). The note is a C
    global: clear it where it exists, do nothing where it does not.
    """
    try:
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (ImportError, ValueError, AttributeError, OSError):  # pragma: no cover
        pass


def disk_message(exc: OSError) -> str:
    """One line for a full-disk error: its own text when it is the store's ``DiskFull``."""
    if getattr(exc, "stop_execution", False):
        return str(exc)
    where = Path(exc.filename).parent if exc.filename else Path(".")
    return f"{where}: {exc.strerror}; finished work is kept: free space and rerun to resume"


def _in_import(frame: FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


class InterruptOutsideImports:
    """SIGINT handler: raise KeyboardInterrupt, but never in the middle of an import.

    Not every library survives an exception raised while one of its modules is being
    imported (measured here: a Cython module's init swallowed it, so the Ctrl-C was
    lost and the campaign ran on; a pydantic model under construction turned it into
    another error, with a traceback). A Ctrl-C that lands inside an import is sent
    again to this process every ``retry_s`` until it lands outside one.
    """

    def __init__(self, retry_s: float = 0.02):
        self.retry_s = retry_s
        self._retrying = False
        self.active = True  # False once main() is over: no more resends

    def _again(self) -> None:
        self._retrying = False
        # Resend while main() runs, whichever handler is in place now: a block that
        # holds Ctrl-C for itself (execution's ``sigint_deferred``) raises it when done.
        # Checking for this handler instead lost the Ctrl-C (seen: 5 of 21 at 0.1 s).
        if self.active:
            os.kill(os.getpid(), signal.SIGINT)

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if frame is not None and _in_import(frame):
            if not self._retrying:
                self._retrying = True
                timer = threading.Timer(self.retry_s, self._again)
                timer.daemon = True
                timer.start()
            return
        raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run one command; the exit code (0 ok, 1 not all ok, 2 bad input, 3 disk, 130 Ctrl-C).

    Whatever goes wrong in the environment ends in one line on stderr, also with
    ``--quiet``: a full disk, a read-only filesystem or a failed write-back (exit 3),
    Ctrl-C (exit 130, also
    during imports: :class:`InterruptOutsideImports`).
    """
    current = signal.getsignal(signal.SIGINT)
    early = getattr(current, "caught", None)  # fddflight.__main__.PendingInterrupt
    installed = threading.current_thread() is threading.main_thread() and (
        current is signal.default_int_handler or early is not None
    )
    handler = InterruptOutsideImports()
    if installed:
        signal.signal(signal.SIGINT, handler)
    try:
        # read after the hand-over: a Ctrl-C noted during the imports ends the run here
        return _main(argv, interrupted=early is not None and bool(current.caught))
    finally:
        handler.active = False
        if installed:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _main(argv: list[str] | None, interrupted: bool = False) -> int:
    try:
        if interrupted:
            raise KeyboardInterrupt
        parser = build_parser()
        args = parser.parse_args(argv)
        code = int(args.handler(args) or 0)
    except UserError as exc:
        print(f"fddflight: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fddflight: interrupted; finished work is kept, rerun to resume", file=sys.stderr)
        code = 130
    except OSError as exc:
        # a disk that refuses writes: no space, a quota, read-only, a failed write-back
        if exc.errno not in _DISK_ERRNOS and not getattr(exc, "stop_execution", False):
            raise
        print(f"fddflight: error: {disk_message(exc)}", file=sys.stderr)
        return EXIT_DISK
    except Exception as exc:
        # an object store lost mid-command (fddflight.store.errors.ObjectStoreError, whose
        # module is loaded once one is raised; not imported here: it would slow start-up)
        # or local workers that cannot start (fddflight.execution._pool.ExecutorError)
        lost = [
            getattr(sys.modules.get(module), name, None)
            for module, name in (
                ("fddflight.store.errors", "ObjectStoreError"),
                ("fddflight.execution._pool", "ExecutorError"),
            )
        ]
        if not isinstance(exc, tuple(t for t in lost if t is not None)):
            raise
        print(f"fddflight: error: {exc}", file=sys.stderr)
        return 2
    if code == 130:
        _forget_caught_interrupt()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
