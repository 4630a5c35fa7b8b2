"""Discrete size laws on {s_min, s_min+1, ...}: per-observation log-likelihoods and MLE fits.

Used by :func:`comparison.stats.exponential_vs`. Each ``fit_*`` returns ``(params, loglik_i)``
with ``loglik_i`` the per-observation log-likelihood at the MLE (the Vuong test needs them).
``weights`` (optional, one per value of ``s``): ``s`` are distinct values observed ``weights``
times -- the same fit as on the expanded sample, at the cost of the distinct values.

* geometric  P(s) = p (1-p)**(s - s_min)                       (closed-form MLE)
* power law  P(s) = s**-alpha / zeta(alpha, s_min)               (Hurwitz zeta normalisation)
* lognormal  P(s) = [F(s+1/2) - F(s-1/2)] / [1 - F(s_min-1/2)]   (continuity-corrected cdf differences)
* Weibull    same discretisation, sf(x) = exp(-(x/lam)**beta); beta = 1 *is* the geometric law
  with 1-p = exp(-1/lam), so the stretched exponential contains the exponential (nested).
"""
from __future__ import annotations

import numpy as np
from scipy import optimize, special

__all__ = ["fit_geometric", "fit_power_law", "fit_lognormal", "fit_weibull",
           "loglik_geometric", "loglik_power_law", "loglik_lognormal", "loglik_weibull"]


def _log1mexp(d: np.ndarray) -> np.ndarray:
    """log(1 - exp(d)) for d <= 0, accurate near 0 and for large |d|."""
    d = np.asarray(d, dtype=float)
    # np.where evaluates both branches; log(0) = -inf at d = 0 is the right answer, not a warning.
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > -0.693, np.log(-np.expm1(d)), np.log1p(-np.exp(d)))


def loglik_geometric(s: np.ndarray, s_min: int, p: float) -> np.ndarray:
    k = s - s_min
    return np.log(p) + special.xlog1py(k, -p)


def _wsum(x: np.ndarray, w: np.ndarray | None) -> float:
    return float(x.sum() if w is None else x @ w)


def _wmean(x: np.ndarray, w: np.ndarray | None) -> float:
    return float(x.mean() if w is None else (x @ w) / w.sum())


def fit_geometric(s: np.ndarray, s_min: int, weights: np.ndarray | None = None):
    p = 1.0 / (_wmean(s, weights) - s_min + 1.0)
    return {"p": p}, loglik_geometric(s, s_min, p)


def loglik_power_law(s: np.ndarray, s_min: int, alpha: float) -> np.ndarray:
    return -alpha * np.log(s) - np.log(special.zeta(alpha, s_min))


def fit_power_law(s: np.ndarray, s_min: int, weights: np.ndarray | None = None):
    if s_min < 1:
        raise ValueError(f"s_min must be >= 1 for a power law (s**-alpha needs s > 0), got {s_min}")
    sum_log = _wsum(np.log(s), weights)
    n = s.size if weights is None else float(weights.sum())

    # -loglik is convex in alpha (log zeta is a log-sum-exp in alpha).
    def nll(a):
        return a * sum_log + n * np.log(special.zeta(a, s_min))

    res = optimize.minimize_scalar(nll, bounds=(1.0 + 1e-6, 30.0), method="bounded",
                                   options={"xatol": 1e-10})
    a = float(res.x)
    return {"alpha": a}, loglik_power_law(s, s_min, a)


def _log_interval_prob(log_lo_cdf, log_hi_cdf, log_lo_sf, log_hi_sf, upper):
    """log[F(b) - F(a)] computed from the cdf side (lower tail) or the sf side (upper tail)."""
    via_cdf = log_hi_cdf + _log1mexp(np.minimum(log_lo_cdf - log_hi_cdf, 0.0))
    via_sf = log_lo_sf + _log1mexp(np.minimum(log_hi_sf - log_lo_sf, 0.0))
    return np.where(upper, via_sf, via_cdf)


def loglik_lognormal(s: np.ndarray, s_min: int, mu: float, sigma: float) -> np.ndarray:
    def z(x):
        with np.errstate(divide="ignore"):
            return (np.log(np.maximum(x, 0.0)) - mu) / sigma

    za, zb = z(s - 0.5), z(s + 0.5)
    lp = _log_interval_prob(special.log_ndtr(za), special.log_ndtr(zb),
                            special.log_ndtr(-za), special.log_ndtr(-zb), za > 0)
    return lp - special.log_ndtr(-z(np.float64(s_min) - 0.5))


def fit_lognormal(s: np.ndarray, s_min: int, weights: np.ndarray | None = None):
    ls = np.log(s.astype(float))
    m = _wmean(ls, weights)
    x0 = np.array([m, np.log(max(np.sqrt(_wmean((ls - m) ** 2, weights)), 0.1))])

    def nll(th):
        v = -_wsum(loglik_lognormal(s, s_min, th[0], np.exp(th[1])), weights)
        return v if np.isfinite(v) else 1e300

    res = optimize.minimize(nll, x0, method="Nelder-Mead",
                            options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 4000})
    mu, sigma = float(res.x[0]), float(np.exp(res.x[1]))
    return {"mu": mu, "sigma": sigma}, loglik_lognormal(s, s_min, mu, sigma)


def loglik_weibull(s: np.ndarray, s_min: int, lam: float, beta: float) -> np.ndarray:
    ua = (np.maximum(s - 0.5, 0.0) / lam) ** beta
    ub = ((s + 0.5) / lam) ** beta
    u0 = (max(s_min - 0.5, 0.0) / lam) ** beta
    return -ua + _log1mexp(-(ub - ua)) + u0


def fit_weibull(s: np.ndarray, s_min: int, *, beta_max: float | None = None, weights: np.ndarray | None = None):
    """MLE of the discretised Weibull, started at beta = 1 (the fitted geometric law)."""
    p = 1.0 / (_wmean(s, weights) - s_min + 1.0)
    lam0 = -1.0 / np.log1p(-p) if p < 1 else 1e-3
    x0 = np.array([np.log(lam0), 0.0])
    ub = np.log(beta_max) if beta_max is not None else 4.0

    def nll(th):
        v = -_wsum(loglik_weibull(s, s_min, np.exp(th[0]), np.exp(th[1])), weights)
        return v if np.isfinite(v) else 1e300

    res = optimize.minimize(nll, x0, method="Nelder-Mead",
                            bounds=[(x0[0] - 20, x0[0] + 20), (-5.0, ub)],
                            options={"xatol": 1e-9, "fatol": 1e-11, "maxiter": 4000})
    th = res.x if res.fun <= nll(x0) else x0  # never worse than the nested exponential
    lam, beta = float(np.exp(th[0])), float(np.exp(th[1]))
    return {"lam": lam, "beta": beta}, loglik_weibull(s, s_min, lam, beta)
