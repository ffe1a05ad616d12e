"""Progress of a long stage, readable on a terminal and in a log.

One helper for every stage that counts work (simulations, tuning evaluations,
C_LF bisection levels, worst-case generations, report figures). On a terminal it
is a tqdm bar; off a terminal (a CI log, a redirected stderr) it writes one plain
line every ``interval_s`` seconds (default 10 s, or ``FDDFLIGHT_PROGRESS_INTERVAL_S``)::

    turn: 312/624 done, 2 failed, 21.3 runs/s, ETA 0:00:15

and, if it wrote any such line, one closing line with the total and the wall
time, so a short task stays silent and a long one shows start to end. Only the
standard library and tqdm: every layer may use it.

Examples
--------
>>> import io
>>> out = io.StringIO()
>>> t = iter(range(0, 100, 5))
>>> with Progress(4, "runs", stream=out, interval_s=10, clock=lambda: float(next(t))) as p:
...     for _ in range(4):
...         p.update(failed=0)
>>> print(out.getvalue(), end="")
runs: 2/4 done, 0 failed, 0.2 runs/s, ETA 0:00:10
runs: 4/4 done, 0 failed, 0.2 runs/s, ETA 0:00:00
runs: finished 4/4, 0 failed, in 0:00:25
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from typing import IO, Any

__all__ = ["DEFAULT_INTERVAL_S", "INTERVAL_ENV", "Progress", "format_duration"]

#: seconds between two log lines off a terminal
DEFAULT_INTERVAL_S = 10.0
#: environment variable overriding it (seconds, >= 0; 0: a line per update)
INTERVAL_ENV = "FDDFLIGHT_PROGRESS_INTERVAL_S"


def format_duration(seconds: float) -> str:
    """``h:mm:ss`` (``?`` for an unknown or infinite duration).

    >>> format_duration(3725.4), format_duration(math.inf)
    ('1:02:05', '?')
    """
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _interval_from_env(stream: IO[str]) -> float:
    text = os.environ.get(INTERVAL_ENV)
    if text is None or not text.strip():
        return DEFAULT_INTERVAL_S
    try:
        value = float(text)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError
    except ValueError:
        print(
            f"fddflight: warning: {INTERVAL_ENV}={text!r} is not a number of seconds >= 0; "
            f"using {DEFAULT_INTERVAL_S:g}",
            file=stream,
        )
        return DEFAULT_INTERVAL_S
    return value


class Progress:
    """Count finished work items; show a bar on a terminal, log lines elsewhere.

    Parameters
    ----------
    total : int or None
        Number of items expected (None: unknown; no ETA).
    desc : str
        What is counted, the start of every line (a campaign name, ``"C_LF"``, ...).
    unit : str
        Name of one item, plural ``unit + "s"`` in rates.
    quiet : bool
        Show nothing.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    interval_s : float, optional
        Seconds between log lines off a terminal (default from
        ``FDDFLIGHT_PROGRESS_INTERVAL_S``, else 10); 0 writes one per update.
    tty : bool, optional
        Force the terminal (bar) or log mode; default ``stream.isatty()``.
    clock : callable, optional
        Monotonic time in seconds (tests inject one).

    Notes
    -----
    Use as a context manager, or call :meth:`close` at the end.
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        *,
        unit: str = "run",
        quiet: bool = False,
        stream: IO[str] | None = None,
        interval_s: float | None = None,
        tty: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total = None if total is None else int(total)
        self.desc = desc
        self.unit = unit
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.done = 0
        self.failed = 0
        self.lines = 0  # log lines written
        self._t0 = clock()
        self._last = self._t0
        self._closed = False
        self._bar: Any = None
        if quiet:
            self.mode = "quiet"
            return
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.mode = "bar" if tty else "log"
        self.interval_s = _interval_from_env(self.stream) if interval_s is None else interval_s
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                desc=desc,
                unit=unit,
                file=self.stream,
                dynamic_ncols=True,
                smoothing=0.05,
            )

    # ------------------------------------------------------------------ counting

    def update(self, n: int = 1, *, failed: int | None = None, postfix: str | None = None) -> None:
        """``n`` more items finished; ``failed`` is the running total of failed ones.

        ``postfix`` is extra text for the bar (e.g. ``ok=12``); log lines carry the
        counts.
        """
        self.done += n
        if failed is not None:
            self.failed = int(failed)
        if self._bar is not None:
            self._bar.set_postfix_str(postfix or f"failed={self.failed}", refresh=False)
            self._bar.update(n)
        elif self.mode == "log":
            now = self.clock()
            if now - self._last >= self.interval_s:
                self._last = now
                self._write(self.line(now))

    def rate(self, now: float | None = None) -> float:
        """Items per second since the start."""
        elapsed = (self.clock() if now is None else now) - self._t0
        return self.done / elapsed if elapsed > 0 else 0.0

    def eta_s(self, now: float | None = None) -> float:
        """Seconds left at the current rate (inf when unknown)."""
        rate = self.rate(now)
        if self.total is None or rate <= 0:
            return math.inf
        return max(self.total - self.done, 0) / rate

    def line(self, now: float | None = None) -> str:
        """The log line: counts, failed, rate and ETA."""
        now = self.clock() if now is None else now
        count = f"{self.done}/{self.total}" if self.total is not None else f"{self.done}"
        text = f"{self.desc}: {count} done, {self.failed} failed, "
        text += f"{self.rate(now):.3g} {self.unit}s/s"
        if self.total is not None:
            text += f", ETA {format_duration(self.eta_s(now))}"
        return text

    def _write(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
        self.lines += 1

    # ------------------------------------------------------------------ end

    def close(self) -> None:
        """Close the bar, or write the closing log line (when any line was written)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.mode == "log" and self.lines:
            count = f"{self.done}/{self.total}" if self.total is not None else f"{self.done}"
            wall = format_duration(self.clock() - self._t0)
            self._write(f"{self.desc}: finished {count}, {self.failed} failed, in {wall}")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
