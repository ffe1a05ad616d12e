"""fddflight.evidence: one path from stored traces to every verdict.

- :mod:`~fddflight.evidence.detector`: the online detector of a scenario's FDD config;
- :mod:`~fddflight.evidence.summary`: the per-run metrics of ``runs.parquet``.
"""
