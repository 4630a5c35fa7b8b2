"""Calibration of the shell model against discrete runs and real trajectories (issue 10).

- :mod:`comparison.calibrate.fit`: binomial maximum-likelihood fit of the paper's p(rho, r)
  (:func:`fit_p`, result :class:`PFit`), profile and bootstrap intervals, over-dispersion.
- :mod:`comparison.calibrate.synthetic`: transitions drawn from a known p(rho, r) (round trips).
- :mod:`comparison.calibrate.measure`: Delta r, Delta t and rho_max of a discrete model, measured.
- :mod:`comparison.calibrate.crossval`: the shell model with the fitted p against the discrete runs.
"""
from comparison.calibrate.fit import OBSERVATIONS, PARAMS, REQUIRED_COLUMNS, PFit, fit_p, p_model  # noqa: F401

__all__ = ["fit_p", "PFit", "p_model", "PARAMS", "REQUIRED_COLUMNS", "OBSERVATIONS"]
