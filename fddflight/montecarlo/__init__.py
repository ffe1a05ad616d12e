"""Statistical verification by Monte Carlo over turbulence, gusts and sensor noise.

- :mod:`~fddflight.montecarlo.expand`: the scenario's ``montecarlo`` section into
  draws (RunSpecs with stable ids and seeds);
- :mod:`~fddflight.montecarlo.stage`: the ``montecarlo`` stage and command (fly the
  draws, evaluate every eta on the stored traces, write the estimates);
- :mod:`~fddflight.montecarlo.estimates`: estimates with bounds from the draws table
  (built on :mod:`fddflight.stats`);
- :mod:`~fddflight.montecarlo.plots`: the report's figures (data, then drawing);
- :mod:`~fddflight.montecarlo.check`: the ``fddflight check`` verdicts of the
  Monte Carlo requirements;
- :mod:`~fddflight.montecarlo._evidence`: the one adapter to stored traces and
  detector metrics.
"""
