"""Command-line entry point: ``fddflight <group> <command>``.

Each command group lives in its own module exposing ``register(subparsers)``; the
module imports its heavy dependencies inside the handler so ``fddflight --help``
stays fast. A handler returns the process exit code.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from fddflight import __version__

#: command modules, in the order they appear in ``--help``
COMMAND_MODULES = (
    "scenario",
    "sim",
    "campaign",
    "tune",
    "worstcase",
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fddflight", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"fddflight {__version__}")
    subparsers = parser.add_subparsers(dest="group", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"fddflight.cli.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except UserError as exc:
        print(f"fddflight: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fddflight: interrupted; finished work is kept, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
