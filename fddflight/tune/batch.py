"""A ``run_batch(runs, store_dir) -> records`` on the campaign's machinery.

``C_LF`` simulates new fault amplitudes. The tuning takes any callable
``run_batch(runs, store_dir) -> records`` (see :data:`fddflight.tune.clf.RunBatch`):
the campaign's ``StageContext.run_batch`` when the stage context offers one, else
:class:`CampaignRunBatch` here, which wraps :func:`fddflight.execution.batch.run_batch`
(the campaign executor and worker body: traces and records stored exactly like the
campaign's, finished runs skipped, ``error`` runs retried) with a persistent
pool of worker processes (:func:`fddflight.execution.batch.campaign_pool`), so the many
small batches of a bisection do not each start worker processes and load the aircraft
again.

``C_LF`` reads only ``J_d``, the window ``[t_f, t_f + t_d]``: with ``t_d_s`` given each
run ends at the window's last row (:mod:`fddflight.execution.stop`, a rule without
detectors; ``early_stop=False`` flies every run to its end).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["CampaignRunBatch", "executor_run_batch"]


class CampaignRunBatch:
    """``run_batch(runs, store_dir)`` on :func:`fddflight.execution.batch.run_batch`.

    Parameters
    ----------
    jobs, scheduler, quiet
        As for ``fddflight campaign run`` (local processes by default).
    simulate : callable, optional
        The campaign's plant hook (default ``fddflight.plant.sim.simulate``).
    t_d_s : float, optional
        Detectability window for the records' summary metrics.
    fdd_config : FDDConfig, optional
        Detector flown online (its columns logged); None flies without one (the
        tuning only reads ``u`` and ``y``).
    early_stop : bool
        With ``t_d_s``: end each run at the last row of its detectability window.

    Use as a context manager, or call :meth:`close`, to end the worker processes.
    """

    def __init__(
        self,
        *,
        jobs: int | None = None,
        scheduler: str | None = None,
        quiet: bool = True,
        simulate: Callable[..., Any] | None = None,
        t_d_s: float | None = None,
        fdd_config: Any = None,
        early_stop: bool = True,
    ) -> None:
        from fddflight.execution.batch import BatchStats
        from fddflight.execution.stop import StopRule

        self.jobs = jobs
        self.scheduler = scheduler
        self.quiet = quiet
        self.simulate = simulate
        self.t_d_s = t_d_s
        self.fdd_config = fdd_config
        self.stop = StopRule.of(t_d_s) if early_stop and t_d_s is not None else None
        self.stats = BatchStats()
        self._pool: Any = None

    def __call__(self, runs: Sequence[Any], store_dir: Path | str) -> list[dict[str, Any]]:
        from fddflight.execution.batch import campaign_pool, run_batch

        if self._pool is None and self.scheduler is None:
            self._pool = campaign_pool(self.jobs)
        return run_batch(
            list(runs),
            self.fdd_config,
            store_dir,
            self.jobs,
            self.scheduler,
            self.quiet,
            t_d_s=self.t_d_s,
            simulate=self.simulate,
            desc="C_LF",
            stats=self.stats,
            pool=self._pool,
            stop=self.stop,
        )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self) -> CampaignRunBatch:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def executor_run_batch(**kwargs: Any) -> CampaignRunBatch:
    """A :class:`CampaignRunBatch` (keyword arguments as its constructor's)."""
    return CampaignRunBatch(**kwargs)
