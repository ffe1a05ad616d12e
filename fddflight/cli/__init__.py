"""Command-line entry point: ``fddflight <group> <command>``.

Each command group lives in its own module exposing ``register(subparsers)``; the
module imports its heavy dependencies inside the handler so ``fddflight --help``
stays fast. A handler returns the process exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from fddflight import __version__

#: command modules, in the order they appear in ``--help``
COMMAND_MODULES = (
    "scenario",
    "aircraft",
    "sim",
    "campaign",
    "tune",
    "worstcase",
    "report",
    "check",
)


class UserError(Exception):
    """An error caused by the user's input; printed as one line, exit code 2."""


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
    parser = argparse.ArgumentParser(prog="fddflight", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"fddflight {__version__}")
    subparsers = parser.add_subparsers(dest="group", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"fddflight.cli.{name}")
        except ModuleNotFoundError as exc:  # a stage not built yet
            if exc.name != f"fddflight.cli.{name}":
                raise
            continue
        module.register(subparsers)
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
