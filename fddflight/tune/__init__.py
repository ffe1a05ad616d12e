"""Tuning: the paper's problems (17)-(20) by differential evolution on stored traces.

Entry points
------------
:func:`run_tuning`
    Everything on a finished store: load, solve, ``C_LF``, Pareto, write ``tuning/``.
:class:`ParameterSpace`, :data:`PROBLEMS`, :func:`energy`, :func:`non_dominated`
    The free parameters, the problems and their penalised energies (plain functions).
:class:`GridEvaluator`
    Exact grid criteria for many ``eta``, fast.
:func:`solve`, :class:`EvalPool`, :class:`Archive`
    One problem by ``scipy.optimize.differential_evolution``.
:class:`ClfSearch`
    ``C_LF`` by bisection on a fixed dyadic amplitude tree, cached in ``clf/``.

Traces are loaded and criteria computed by :mod:`fddflight.evidence`. File formats:
``docs/tuning.md``.
"""

from fddflight.tune.clf import ClfResult, ClfSearch, Node, clf_runs
from fddflight.tune.errors import TuneError
from fddflight.tune.fast import GridEvaluator, GridMetrics
from fddflight.tune.optimize import Archive, EvalPool, Solution, solve
from fddflight.tune.problems import PROBLEMS, ParameterSpace, Problem, energy, non_dominated
from fddflight.tune.run import TuningReport, run_tuning

__all__ = [
    "PROBLEMS",
    "Archive",
    "ClfResult",
    "ClfSearch",
    "EvalPool",
    "GridEvaluator",
    "GridMetrics",
    "Node",
    "ParameterSpace",
    "Problem",
    "Solution",
    "TuneError",
    "TuningReport",
    "clf_runs",
    "energy",
    "non_dominated",
    "run_tuning",
    "solve",
]
