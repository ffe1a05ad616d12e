"""Worst case over the continuous envelope (paper section 5.4, Table 2).

For every parameter vector eta (the scenario's nominal one and every tuned one in
``results/<name>/tuning/*.json``) three global searches run over the continuous
envelope Pi (the varying axes of ``scenario.envelope``) and the finite sets:

=========  ===========================  =========================================
criterion  runs searched                 objective at one point
=========  ===========================  =========================================
``J_f``    fault-free: U x D             maximise ``max_t theta``
``J_d``    fault runs: F x D             minimise ``max theta`` on [t_f, t_f + t_d]
``C_DT``   fault runs: F x D             maximise the detection time with
                                         ``J_th = (1 + eps) J_f(Pi_N)``
=========  ===========================  =========================================

Design (see ``docs/worstcase.md``):

- One DE member is one simulation: the envelope axes are continuous variables, the
  maneuver (fault-free) or fault (fault runs) and the disturbance are integer
  variables of the same differential evolution (``scipy.optimize.differential_evolution``
  with ``integrality``, ``updating="deferred"``, ``vectorized=True``: a whole
  generation is one parallel batch of simulations).
- Population: ``popsize x (number of varying envelope axes)`` members (at least 5);
  the integer variables do not enlarge it. ``maxiter`` generations, scipy's default
  convergence test (``tol=0.01``), no polish.
- Initial population: half the best points already known for this eta and criterion
  (the campaign's grid runs from the main store: no new simulation; and the points of
  the searches run before in the same call), half a seeded Latin hypercube shared by
  every search of the same run set. The grid runs being in the archive, the values over
  Pi are never better than the grid's.
- ``refine``: a bounded parallel compass search on the continuous axes from the best
  point found (discrete choice fixed): 2 x axes poll points per step, step halved when
  no poll improves, at most :data:`REFINE_STEPS` steps.
- Every evaluated point is a RunSpec whose id and seed derive from its inputs exactly
  as the campaign's (``fddflight.execution.expand``): a point equal to a grid run *is*
  that grid run (read from the main store), any other is simulated once into
  ``results/<name>/worstcase/`` (records + traces) and reused by every later search,
  every eta and every rerun (a search resumes at no cost).
- Every eta is evaluated on every trace, and the values of Table 2 are the extremes
  over *all* points known (grid and every search), so the search for one eta profits
  from the points of the others.
- ``C_DT`` is not searched for an eta whose grid C_DT is already infinite (a miss on
  the grid is the worst possible), and its search stops at the first miss found.

Outputs in ``results/<name>/worstcase/``: ``table2.md``, ``table2.csv``,
``points.parquet``, ``etas/<label>.json``, ``summary.json`` and the store
(``manifest.json``, ``runs/``, ``traces/``).
"""

from fddflight.worstcase.algorithm import SearchLog, WorstCaseResult, worst_case
from fddflight.worstcase.archive import Archive, Point, energy
from fddflight.worstcase.backend import (
    Backend,
    Measured,
    StoreBackend,
    point_metrics,
)
from fddflight.worstcase.errors import WorstCaseError
from fddflight.worstcase.output import (
    POINT_COLUMNS,
    points_table,
    table2_csv,
    table2_markdown,
    write_outputs,
)
from fddflight.worstcase.space import CRITERIA, DECIMALS, WORSTCASE_DIR, Space
from fddflight.worstcase.stage import run_stage, run_worstcase, scenario_of_store

__all__ = [
    "CRITERIA",
    "DECIMALS",
    "POINT_COLUMNS",
    "WORSTCASE_DIR",
    "Archive",
    "Backend",
    "Measured",
    "Point",
    "SearchLog",
    "Space",
    "StoreBackend",
    "WorstCaseError",
    "WorstCaseResult",
    "energy",
    "point_metrics",
    "points_table",
    "run_stage",
    "run_worstcase",
    "scenario_of_store",
    "table2_csv",
    "table2_markdown",
    "worst_case",
    "write_outputs",
]
