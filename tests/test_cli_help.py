"""Every ``--help`` is plain text, and every command example in it is valid.

Examples are the indented lines of a help text that start with ``fddflight ``
(with ``\\`` continuations); each must parse with the real parser, and a ``sim run`` example
must also resolve against its scenario (point, maneuver, disturbance and fault ids),
which is what a user copying it needs.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

import pytest

from fddflight.cli import build_parser, plain
from fddflight.cli.sim import resolve_run

ROOT = Path(__file__).resolve().parents[1]


def _parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    out = []

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        out.append((name, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, p in action.choices.items():
                    walk(f"{name} {sub}".strip(), p)

    walk("", build_parser())
    return out


PARSERS = _parsers()


def _examples(text: str) -> list[list[str]]:
    lines, out, cur = text.splitlines(), [], ""
    for line in lines:
        s = line.strip()
        if not cur and not (line[:1].isspace() and s.startswith("fddflight ")):
            continue  # an example is an indented command line
        cur += " " + s.rstrip("\\").strip()
        if not s.endswith("\\"):
            out.append(shlex.split(cur)[1:])
            cur = ""
    return out


def test_the_commands_are_all_there() -> None:
    names = {n for n, _ in PARSERS}
    assert {"sim run", "campaign run", "tune", "export", "scenario schema"} <= names


@pytest.mark.parametrize(("name", "parser"), PARSERS, ids=[n or "top" for n, _ in PARSERS])
def test_help_is_plain_text(name: str, parser: argparse.ArgumentParser) -> None:
    text = parser.format_help()
    for markup in ("``", ":func:", ":class:", ":data:", ":meth:"):
        assert markup not in text, f"fddflight {name} --help shows {markup!r}"


def test_top_level_help_says_what_it_is() -> None:
    text = build_parser().format_help()
    assert "fault detector" in text and "COMMAND --help" in text


def test_every_help_example_is_valid(monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    found = 0
    for name, parser in PARSERS:
        for argv in _examples(parser.format_help()):
            found += 1
            args = build_parser().parse_args(argv)  # SystemExit on a bad option
            if argv[:2] == ["sim", "run"]:
                scenario, run = resolve_run(args)  # UserError on an unknown id
                assert run.fault is not None and run.fault.id == args.fault, name
    assert found >= 1


def test_a_wrong_fault_id_is_caught(monkeypatch) -> None:
    """The check above can fail: the example that named a fault that does not exist."""
    from fddflight.cli import UserError

    monkeypatch.chdir(ROOT)
    argv = ["sim", "run", "scenarios/turn.yaml", "--fault", "jam_before_left_turn"]
    with pytest.raises(UserError, match="unknown id 'jam_before_left_turn'"):
        resolve_run(build_parser().parse_args(argv))


def test_plain_removes_markup() -> None:
    assert plain("``a`` and :class:`~x.Y` and :func:`f`") == "a and x.Y and f"


@pytest.mark.parametrize(
    "argv",
    [
        ["campaign", "run", str(ROOT / "scenarios" / "turn.yaml"), "--out", "{out}"],
        ["tune", "{out}"],
        ["worstcase", "{out}"],
        ["montecarlo", "{out}"],
    ],
    ids=lambda argv: argv[0],
)
@pytest.mark.parametrize("value", ["{not json", "[1]", "5"])
def test_a_malformed_fake_plant_variable_is_one_line_naming_it(
    argv, value, tmp_path, capsys, monkeypatch
):
    # every command that flies runs reads it the one way (cli.fake_plant), before any file
    from fddflight.cli import main

    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", value)
    out = tmp_path / "results"
    assert main([a.format(out=out) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "FDDFLIGHT_FAKE_PLANT: " in err, err
    assert not out.exists()
