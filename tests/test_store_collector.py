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


def test_a_stages_compaction_runs_with_the_collector_paused(tmp_path, monkeypatch):
    """Store.compact (a stage's own, in the foreground) parses every footer with the
    collector off; compact() itself, which a background compaction runs while the next
    stage goes on, leaves it alone (the pause would be the whole process's)."""
    import fddflight.store.compact as compact_module
    from fddflight.store import Store

    seen = []
    real = compact_module._compact_traces

    def spy(*args, **kwargs):
        seen.append(gc.isenabled())
        return real(*args, **kwargs)

    monkeypatch.setattr(compact_module, "_compact_traces", spy)
    store = Store.open_for(tmp_path / "s", name="s", scenario={}, scenario_hash="h")
    was = gc.isenabled()
    gc.enable()
    try:
        store.compact()
        compact_module.compact(store.root)
        assert seen == [False, True] and gc.isenabled()
    finally:
        (gc.enable if was else gc.disable)()
