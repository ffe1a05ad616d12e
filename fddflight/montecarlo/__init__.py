"""Statistical verification by Monte Carlo over turbulence, gusts and sensor noise.

- :mod:`~fddflight.montecarlo.expand`: the scenario's ``montecarlo`` section into
  draws (RunSpecs with stable ids and seeds);
- :mod:`~fddflight.montecarlo.stage`: the ``montecarlo`` stage and command (fly the
  draws, evaluate every eta on the stored traces, write the estimates);
- :mod:`~fddflight.montecarlo.estimates`: estimates with bounds from the draws table
  (built on :mod:`fddflight.stats`);
- the report's section and figures (:mod:`fddflight.report.montecarlo`,
  :mod:`fddflight.report.montecarlo_plots`) and the ``fddflight check`` verdicts
  (:mod:`fddflight.report.montecarlo_check`) read the stage's files, so the stages
  stay independent peers;
- :mod:`~fddflight.montecarlo._evidence`: the one adapter to stored traces and
  detector metrics.
"""
