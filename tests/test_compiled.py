"""fddflight.compiled: a compiled part is used only if built from the source beside it."""

from __future__ import annotations

import hashlib
import sys
import types

import pytest

import fddflight.fdd
import fddflight.plant
from fddflight.compiled import built_from_source
from fddflight.fdd import iir
from fddflight.plant import _loop


@pytest.mark.parametrize(
    "package, name, getter, attr",
    [
        (fddflight.plant, "_cloop", _loop.compiled_loop, "fly"),
        (fddflight.fdd, "_iir", iir.compiled_filter, "first_order_rows"),
    ],
)
def test_a_stale_build_is_refused_with_a_warning(monkeypatch, package, name, getter, attr):
    stale = types.ModuleType(f"{package.__name__}.{name}")
    stale.SOURCE_SHA256 = "0" * 64
    setattr(stale, attr, lambda *a: pytest.fail("a stale build ran"))
    stale.__file__ = f"/somewhere/{name}.so"
    monkeypatch.setitem(sys.modules, stale.__name__, stale)
    monkeypatch.setattr(package, name, stale, raising=False)
    with pytest.warns(RuntimeWarning, match=f"built from another {name}.pyx"):
        assert getter.__wrapped__() is None


def test_a_build_of_the_source_beside_it_or_without_it_is_used(tmp_path):
    source = tmp_path / "_x.pyx"
    source.write_text("def f(): pass\n")
    built = types.SimpleNamespace(
        SOURCE_SHA256=hashlib.sha256(source.read_bytes()).hexdigest(), __file__="_x.so"
    )
    assert built_from_source(built, source, "the reference")
    assert built_from_source(built, tmp_path / "not_installed.pyx", "the reference")
    source.write_text("def f(): return 1\n")
    with pytest.warns(RuntimeWarning, match="the reference runs instead"):
        assert not built_from_source(built, source, "the reference")
