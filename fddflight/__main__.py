"""``python -m fddflight`` and the ``fddflight`` script: the command line.

A Ctrl-C can come before :func:`fddflight.cli.main` is in charge, while the command
line's own modules are still being imported (seen on a CI machine 0.2 s after start,
inside ``enum``). :func:`run` therefore notes a Ctrl-C from its first line on, with a
handler set through ``_signal`` (the C module: ``signal`` itself imports ``enum``),
and ``main`` ends such a run in its one line and exit 130.

Guarded: worker processes import this module too, and must not take over SIGINT.
"""

import sys


class PendingInterrupt:
    """SIGINT handler until ``main`` takes over: note the Ctrl-C, raise nothing."""

    def __init__(self) -> None:
        self.caught = False

    def __call__(self, signum: int, frame: object) -> None:
        self.caught = True


def run() -> int:
    """Run the command line, Ctrl-C safe from the first import on."""
    import _signal

    if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
        try:
            _signal.signal(_signal.SIGINT, PendingInterrupt())
        except ValueError:  # not the main thread: leave SIGINT alone
            pass
    from fddflight.cli import main

    return main()


if __name__ == "__main__":
    sys.exit(run())
