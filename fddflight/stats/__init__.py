"""Statistics for Monte Carlo verification: plain functions on numpy arrays.

Pure numpy/scipy, no other part of fddflight imported. Seeds are an int or a
``numpy.random.Generator``; the same seed gives the same numbers.

- :mod:`~fddflight.stats.binomial`: exact Clopper-Pearson and Poisson bounds, false
  alarms per flight hour;
- :mod:`~fddflight.stats.extremes`: Gumbel / GEV fits of block maxima with goodness
  of fit, extrapolated exceedance of a threshold;
- :mod:`~fddflight.stats.quantiles`: detection-time quantiles with bootstrap
  intervals, missed detection within t_d.
"""

from fddflight.stats.binomial import clopper_pearson, poisson_rate_bounds, proportion, rate_per_hour
from fddflight.stats.extremes import block_maxima, exceedance, fit_maxima, tail_summary
from fddflight.stats.quantiles import missed_detection, quantile_upper_bound, time_quantiles

__all__ = [
    "block_maxima",
    "clopper_pearson",
    "exceedance",
    "fit_maxima",
    "missed_detection",
    "poisson_rate_bounds",
    "proportion",
    "quantile_upper_bound",
    "rate_per_hour",
    "tail_summary",
    "time_quantiles",
]
