"""Statistics of escape records: pure functions over arrays and DataFrames.

- :mod:`comparison.stats.avalanches`: avalanches, stops and time lapses in an outflow record or
  a list of exit times (also importable as :mod:`comparison.stats.avalanches`).
- :mod:`comparison.stats.inference`: the tests, each returning a documented result object
  (geometric fit and goodness of fit, likelihood ratios against heavy tails, two-sample
  comparison, power-law tail of time lapses, serial correlation). Its public names are
  re-exported here, so ``from comparison.stats import two_sample`` works.
- :mod:`comparison.stats.laws`: the discretised alternative laws (power law, lognormal,
  stretched exponential) and their likelihoods.
- ``_kernels``, ``_checks``: compiled kernels and argument checks (private).
"""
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
    "ALTERNATIVES", "MIN_SIZES",
    "GeometricFit", "exponential_gof",
    "LikelihoodRatio", "exponential_vs",
    "TwoSample", "two_sample",
    "TailExponent", "tail_exponent",
    "SerialCorrelation", "serial_correlation",
]
