"""Folder names of a results folder that more than one stage reads.

The stage that writes a folder and the report and check that read it name it here,
once (see ``docs/store.md``).
"""

__all__ = ["MONTECARLO_DIR"]

#: the Monte Carlo stage's store and estimates, ``results/<name>/montecarlo/``
MONTECARLO_DIR = "montecarlo"
