"""The ``report`` stage of ``fddflight campaign run``: writes ``results/<name>/report.html``.

Composed in :data:`fddflight.pipeline.STAGES` as
``fddflight.report.stage:run_stage``; it runs after the simulation (and the tuning
and worst-case stages when the scenario lists them) and reads only the store.
"""

from __future__ import annotations

from typing import Any


def run_stage(ctx: Any) -> str:
    """Build the report of ``ctx.store``; return a one-line summary for the campaign."""
    from fddflight.report.html import build_report

    out = build_report(ctx.store.root, quiet=bool(getattr(ctx, "quiet", False)))
    if out.excluded:  # the campaign exits non-zero (runner.STAGE_EXCLUDED)
        return f"{out.summary()}; EXCLUDED {len(out.excluded)} run(s) from the criteria"
    return out.summary()
