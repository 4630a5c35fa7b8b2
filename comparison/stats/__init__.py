"""Statistics of escape records: pure functions over arrays and DataFrames.

- :mod:`comparison.stats.avalanches`: avalanches, stops and time lapses in an outflow record or
  a list of exit times.
- :mod:`comparison.stats.inference`: the tests, each returning a documented result object
  (geometric fit and goodness of fit, likelihood ratios against heavy tails, two-sample
  comparison, power-law tail of time lapses, serial correlation). Its public names are
  re-exported here, so ``from comparison.stats import two_sample`` works.
- :mod:`comparison.stats.arrests`: the arrest-time tail p(t) ~ t^-alpha fitted on arrests only
  (lapses >= t_clog), with t_min by KS re-chosen in a bootstrap, the CSN goodness of fit, likelihood
  ratios and the verdict clogged / flowing / undecided (:func:`arrest_tail`, re-exported here).
- :mod:`comparison.stats.laws`: the discretised alternative laws (power law, lognormal,
  stretched exponential) and their likelihoods.
- ``_kernels``, ``_checks``: compiled kernels and argument checks (private).
"""
from comparison.stats.arrests import ArrestTail, arrest_tail  # noqa: F401
from comparison.stats.inference import (  # noqa: F401
    ALTERNATIVES,
    MIN_SIZES,
    GeometricFit,
    LikelihoodRatio,
    SerialCorrelation,
    TailExponent,
    TwoSample,
    exponential_gof,
    exponential_vs,
    serial_correlation,
    tail_exponent,
    two_sample,
)

__all__ = [
    "ArrestTail", "arrest_tail",
    "ALTERNATIVES", "MIN_SIZES",
    "GeometricFit", "exponential_gof",
    "LikelihoodRatio", "exponential_vs",
    "TwoSample", "two_sample",
    "TailExponent", "tail_exponent",
    "SerialCorrelation", "serial_correlation",
]
