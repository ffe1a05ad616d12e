"""The package's imports flow one way (parsed with ``ast``, lazy imports included).

The layering, top to bottom (a module may import its own package and any package of a
lower layer, never one of its own layer or a higher one):

    6  cli (and ``__main__``)             the command line, thin
    5  pipeline                           composes the stages in order
    4  campaign, tune, worstcase, report, montecarlo   the stages, independent peers
    3  execution                          runs flown in parallel into a store
    2  evidence                           stored traces -> criteria, etas, tables
    1  plant, fdd, store, stats, progress independent peers
    0  scenario, compiled                 the validated configuration; the compiled
                                          parts' stale-build rule

``fdd`` is pure numpy/scipy and never imports jsbsim; only ``plant`` does. No module
imports another package's private module (``fddflight.store._atomic``). A package not
listed here fails the test until it is given its layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "fddflight"

LAYERS: dict[str, int] = {
    "__main__": 7,
    "cli": 6,
    "pipeline": 5,
    "campaign": 4,
    "tune": 4,
    "worstcase": 4,
    "report": 4,
    "montecarlo": 4,
    "execution": 3,
    "evidence": 2,
    "plant": 1,
    "fdd": 1,
    "store": 1,
    "stats": 1,
    "progress": 1,
    "scenario": 0,
    "compiled": 0,
}


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if ".venv" not in p.parts)


def _package_of(path: Path) -> str | None:
    rel = path.relative_to(PKG)
    if rel.parts == ("__init__.py",):
        return None
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, dotted name)`` of every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(PKG.parent).with_suffix("")
    here = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    if rel.name == "__init__":
        here = list(rel.parts[:-1])
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if a.name != "*"]
    return out


def _violations() -> list[str]:
    bad: list[str] = []
    for path in _modules():
        pkg = _package_of(path)
        where = path.relative_to(PKG.parent)
        if pkg is not None and pkg not in LAYERS:
            bad.append(f"{where}: package {pkg!r} has no layer in tests/test_layering.py")
            continue
        for line, name in _imports(path):
            parts = name.split(".")
            if parts[0] == "jsbsim" and pkg != "plant":
                bad.append(f"{where}:{line}: imports jsbsim (only fddflight.plant may)")
            if parts[0] != "fddflight" or len(parts) < 2:
                continue
            target = parts[1]
            if target == "__version__" or pkg is None:
                continue
            if target not in LAYERS:
                continue  # a name imported from fddflight itself (e.g. __version__)
            if target != pkg and LAYERS[target] >= LAYERS[pkg]:
                bad.append(
                    f"{where}:{line}: {pkg} (layer {LAYERS[pkg]}) imports {name} "
                    f"({target}, layer {LAYERS[target]})"
                )
            if target != pkg and any(p.startswith("_") and p != "__init__" for p in parts[2:]):
                bad.append(f"{where}:{line}: imports the private {name}")
    return bad


def test_imports_flow_one_way():
    bad = _violations()
    assert not bad, "\n".join(bad)


def test_the_package_root_imports_nothing_of_the_package():
    names = [n for _, n in _imports(PKG / "__init__.py") if n.startswith("fddflight")]
    assert names == []


def test_no_stage_is_loaded_by_an_import_string():
    """Stages are composed by imports (``fddflight.pipeline``), not by strings."""
    hits = [
        f"{p.relative_to(PKG.parent)}: {line.strip()}"
        for p in _modules()
        for line in p.read_text().splitlines()
        if "import_module(" in line and _package_of(p) not in ("cli",)
    ]
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("from fddflight.tune.run import run_tuning\n", "evidence (layer 2) imports"),
        ("import jsbsim\n", "imports jsbsim"),
        ("from fddflight.store._atomic import atomic_write_with\n", "private"),
    ],
)
def test_the_checker_sees_a_bad_import(tmp_path, monkeypatch, source, message):
    """The checker itself: a planted bad import in a copy of a layer is reported."""
    fake = tmp_path / "fddflight"
    (fake / "evidence").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "evidence" / "bad.py").write_text(source)
    monkeypatch.setattr(__import__(__name__), "PKG", fake, raising=False)
    globals()["PKG"] = fake
    try:
        bad = _violations()
    finally:
        globals()["PKG"] = Path(__file__).resolve().parents[1] / "fddflight"
    assert any(message in b for b in bad), bad


def test_no_module_is_over_600_lines():
    """Files under about 600 lines: a longer one mixes concepts (split it by concept)."""
    long = {
        str(p.relative_to(PKG.parent)): n
        for p in _modules()
        if (n := len(p.read_text().splitlines())) > 600
    }
    assert not long, long
