"""The collector pause around compaction (``store._collector``)."""

from __future__ import annotations

import gc

import pytest

from fddflight.store._collector import collector_paused


@pytest.mark.parametrize("enabled_before", [True, False])
def test_the_collector_is_off_inside_and_as_it_was_after(enabled_before):
    was = gc.isenabled()
    (gc.enable if enabled_before else gc.disable)()
    try:
        with collector_paused():
            assert not gc.isenabled()
        assert gc.isenabled() is enabled_before
        with pytest.raises(KeyError), collector_paused():  # an error inside restores it too
            raise KeyError("boom")
        assert gc.isenabled() is enabled_before
    finally:
        (gc.enable if was else gc.disable)()


def test_compaction_runs_with_the_collector_paused(tmp_path, monkeypatch):
    """compact() parses every footer with the collector off (a third of its time)."""
    import fddflight.store.compact as compact_module

    seen = []
    real = compact_module._compact_traces

    def spy(*args, **kwargs):
        seen.append(gc.isenabled())
        return real(*args, **kwargs)

    monkeypatch.setattr(compact_module, "_compact_traces", spy)
    was = gc.isenabled()
    gc.enable()
    try:
        compact_module.compact(tmp_path)
        assert seen == [False] and gc.isenabled()
    finally:
        (gc.enable if was else gc.disable)()
