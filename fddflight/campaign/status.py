"""What a results folder holds: ``fddflight campaign status``.

:func:`campaign_status` refreshes ``runs.parquet`` from the records (unless a campaign
holds the folder's lock right now), counts the runs and lists the folder's etas as the
evidence layer finds them (:func:`fddflight.evidence.discover_etas`: the order of
Table 1, Table 2 and the report).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from fddflight.evidence.etas import discover_etas
from fddflight.evidence.summary import METRIC_TYPES
from fddflight.store import Store, StoreError

__all__ = ["CampaignStatus", "campaign_status"]


@dataclass(frozen=True)
class CampaignStatus:
    """The counts of a results folder and the last campaign's stages."""

    dir: str
    status: Any  # fddflight.store.StoreStatus
    manifest: dict[str, Any]
    rebuilt: bool  # runs.parquet rebuilt now (False: a campaign is writing the folder)
    etas: tuple[str, ...] = ()  # the folder's etas (evidence.discover_etas), in order

    @property
    def complete(self) -> bool:
        return bool(self.status.complete)

    def as_dict(self) -> dict[str, Any]:
        st, last = self.status, self.manifest.get("last_campaign") or {}
        return {
            "dir": self.dir,
            "name": st.name,
            "scenario_hash": st.scenario_hash,
            "expected": st.expected,
            "done": st.done,
            "counts": st.counts,
            "missing": st.missing,
            "invalid": st.invalid,
            "damaged": [b.describe() for b in st.bad],
            "complete": st.complete,
            "failed": st.failed_ids,
            "runs_parquet_rebuilt": self.rebuilt,
            "created": self.manifest.get("created"),
            "updated": self.manifest.get("updated"),
            "stages": last.get("stages"),
            "etas": list(self.etas),
        }

    def format(self) -> str:
        st, last = self.status, self.manifest.get("last_campaign") or {}
        counts = ", ".join(f"{k} {v}" for k, v in st.counts.items())
        expected = "?" if st.expected is None else str(st.expected)
        missing = "?" if st.missing is None else str(st.missing)
        lines = [
            f"{self.dir}: scenario {st.name} (store key {st.scenario_hash[:12]})",
            f"  runs: {expected} expected, {st.done} done ({counts}), {missing} missing",
        ]
        if st.bad:
            lines.append(
                f"  {len(st.bad)} damaged run(s) (counted as missing; `fddflight campaign run` "
                "re-simulates them):"
            )
            lines += [f"    {b.describe()}" for b in st.bad[:20]]
            if len(st.bad) > 20:
                lines.append(f"    ... {len(st.bad) - 20} more: fddflight campaign verify DIR")
        if st.failed_ids:
            lines.append(f"  not ok ({st.done - st.counts.get('ok', 0)}):")
            lines += [f"    {f}" for f in st.failed_ids[:20]]
        if last.get("stages"):
            lines.append("  stages: " + "; ".join(f"{k} {v}" for k, v in last["stages"].items()))
        if len(self.etas) > 1:
            lines.append("  etas: " + ", ".join(self.etas))
        if st.complete:
            lines.append("  complete: yes")
        elif not self.rebuilt:
            lines.append("  complete: no (a campaign is writing this folder right now)")
        else:
            lines.append("  complete: no (rerun `fddflight campaign run` to finish it)")
        return "\n".join(lines)


def campaign_status(root: str | os.PathLike[str]) -> CampaignStatus:
    """Open, refresh and count a results folder (``StoreError`` when it is not one)."""
    store = Store.open(root)
    rebuilt = True
    try:
        with store.locked():
            store.clean_temp()
            store.consolidate(types=METRIC_TYPES)
    except StoreError:
        rebuilt = False  # a campaign is writing it right now: count, do not rewrite
    try:
        etas = tuple(e.label for e in discover_etas(store.root, store.scenario()))
    except StoreError:
        etas = ()  # a manifest without a valid scenario: counts only
    return CampaignStatus(str(store.root), store.status(), dict(store.manifest), rebuilt, etas)
