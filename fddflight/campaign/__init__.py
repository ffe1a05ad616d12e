"""fddflight.campaign: the campaign stage, a scenario file in, a results folder out.

- :mod:`~fddflight.campaign.runner`: ``run_campaign`` (load, store, expand, resume,
  execute, consolidate, later stages).

The machinery it runs on (expansion into runs, the executor, the worker body, batches
of new runs, the fake plant) is :mod:`fddflight.execution`, shared with tune and
worst case. Submodules are imported on demand (``fddflight --help`` stays fast).
"""
