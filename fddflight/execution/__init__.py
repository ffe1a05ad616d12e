"""fddflight.execution: runs flown in parallel into a store, for every stage.

- :mod:`~fddflight.execution.expand`: ``expand(scenario) -> list[RunSpec]`` with stable
  run ids and seeds derived from (scenario seed, run id), ``make_run`` for one point;
- :mod:`~fddflight.execution.context`: the local workers' start method and their
  forkserver (``campaign_context``, ``PRELOAD``), on the standard library alone;
- :mod:`~fddflight.execution.executor`: ``execute(tasks, fn, jobs=, scheduler=)`` on a
  local process pool (forkserver) or a Dask cluster, bounded, crash-tolerant;
- :mod:`~fddflight.execution.worker`: ``execute_run`` (one run: detector, simulate,
  trace, summary, record), the worker body of every stage;
- :mod:`~fddflight.execution.batch`: ``run_batch`` (a list of runs into a store
  folder, resumable) for the stages that simulate after the campaign;
- :mod:`~fddflight.execution.fake`: a deterministic fake plant for tests and benchmarks.

Submodules are imported on demand (``fddflight --help`` stays fast).
"""
