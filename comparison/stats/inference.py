"""Statistics of avalanche sizes and time lapses (paper Fig. 2a: "exponentially distributed
avalanche sizes"; Zuriguel et al. 2014: power-law tail of time lapses, clogging when the mean
lapse diverges).

Modelled on :mod:`scipy.stats`: each function validates its input (``ValueError`` naming the
argument and the allowed range), computes, and returns a frozen dataclass documented below.

* :func:`exponential_gof` -- geometric (discrete exponential) MLE with an exact confidence
  interval for the mean size and a parametric-bootstrap KS goodness-of-fit test that refits the
  parameter in every replicate (Lilliefors / Clauset-Shalizi-Newman style).
* :func:`exponential_vs` -- likelihood-ratio (Vuong) test of the geometric law against a discrete
  power law, a discretised lognormal, or (nested) a discretised stretched exponential.
* :func:`two_sample` -- model vs simulation: geometric LRT on the mean size, a permutation
  calibrated Cramer-von Mises test of equal distributions, and a CI for the ratio of mean sizes.
* :func:`tail_exponent` -- continuous power-law (Pareto) tail exponent of time lapses (Hill /
  Clauset MLE, t_min given or chosen by KS minimisation) and the clogging verdict alpha <= 2.

Sizes are integers on {s_min, s_min+1, ...}; values below ``s_min`` are left out of the fit
(Clauset convention for fitting a tail) and counted in ``n_below``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import special, stats

from . import laws
from ._checks import as_1d_finite, as_count, as_probability, as_rng, as_sizes
from ._kernels import _tail_scan_one, cvm_from_codes, ks_geometric_rows, tail_fixed_one

__all__ = [
    "GeometricFit", "exponential_gof",
    "LikelihoodRatio", "exponential_vs",
    "TwoSample", "two_sample",
    "TailExponent", "tail_exponent",
    "SerialCorrelation", "serial_correlation",
]

#: Fewest sizes (at or above s_min) accepted by the fits and tests.
MIN_SIZES = 2
#: From this many sizes on, the fits work on the distinct sizes and their counts and the geometric
#: bootstrap draws counts (the same statistics; O(distinct sizes) instead of O(n log n) per replicate).
COUNTS_ROUTE_MIN = 20_000


def _tail_sizes(sizes, s_min, name: str = "sizes", min_len: int = MIN_SIZES):
    s = as_sizes(sizes, name, min_len=1)
    if s_min is None:
        s_min = 1
    if isinstance(s_min, bool) or not isinstance(s_min, (int, np.integer)) or s_min < 0:
        raise ValueError(f"s_min must be an integer >= 0 (smallest size in the fitted law), got {s_min!r}")
    s_min = int(s_min)
    keep = s >= s_min
    tail = s[keep]
    if tail.size < min_len:
        raise ValueError(f"{name} needs at least {min_len} values >= s_min={s_min}, got {tail.size}")
    return tail, s_min, int((~keep).sum())


# --------------------------------------------------------------------------------------------
# Geometric fit and goodness of fit
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GeometricFit:
    """Geometric (discrete exponential) law fitted to avalanche sizes.

    The law: P(s) = p (1-p)**(s - s_min), s = s_min, s_min+1, ...; equivalently
    n(s) ∝ exp(-s/lam) with 1 - p = exp(-1/lam) (paper Fig. 2a: a straight line of slope
    -1/lam in a log-linear plot).

    Attributes
    ----------
    n : sizes used (those >= s_min); n_below : sizes left out (< s_min).
    s_min : smallest size of the law.
    p : MLE of the geometric parameter, 1 / (mean - s_min + 1).
    p_ci : exact (Clopper-Pearson-type, from the negative binomial of the sum) CI for p.
    mean : MLE of the mean size = sample mean.
    ci : CI for the mean size, the image of ``p_ci`` (exact, slightly conservative).
    se_mean : Fisher-information standard error of the mean, sqrt(1-p) / (p sqrt(n)).
    se_p : Fisher-information standard error of p, p sqrt(1-p) / sqrt(n).
    lam : decay length of n(s) ∝ exp(-s/lam), -1/log(1-p) (0 when p = 1).
    lam_ci : CI for lam (image of ``p_ci``).
    statistic : KS distance sup_s |F_n(s) - F(s)| of the data to the fitted law.
    p_value : parametric-bootstrap p-value of the KS statistic with p refitted in every
        replicate; NaN when ``n_resamples == 0``.
    n_resamples : bootstrap replicates; confidence_level : level of the intervals.
    """

    n: int
    s_min: int
    p: float
    p_ci: tuple[float, float]
    mean: float
    ci: tuple[float, float]
    se_mean: float
    se_p: float
    lam: float
    lam_ci: tuple[float, float]
    statistic: float
    p_value: float
    n_resamples: int
    confidence_level: float
    n_below: int = 0

    def pmf(self, s) -> np.ndarray:
        """Fitted probability of an avalanche of size ``s`` (0 below s_min or off the integers)."""
        return _geom_pmf(np.asarray(s, dtype=float), self.p, self.s_min)

    def sf(self, s) -> np.ndarray:
        """P(S >= s) of the fitted law (the survival function, handy for a rank plot)."""
        s = np.asarray(s, dtype=float)
        k = np.ceil(s) - self.s_min
        return np.where(k <= 0, 1.0, (1.0 - self.p) ** np.maximum(k, 0))

    def pmf_band(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper pmf at ``s`` over all p in ``p_ci``.

        The band is the image of the parameter interval, so it covers the true pmf at every s at
        once whenever ``p_ci`` covers p (simultaneous, at least ``confidence_level``).
        Multiply by ``n`` (and a bin width) to draw it on a histogram of counts.
        """
        s = np.asarray(s, dtype=float)
        lo_p, hi_p = self.p_ci
        f_lo, f_hi = _geom_pmf(s, lo_p, self.s_min), _geom_pmf(s, hi_p, self.s_min)
        # p (1-p)**k is unimodal in p with its maximum at p = 1/(k+1).
        k = np.maximum(s - self.s_min, 0.0)
        p_star = np.clip(1.0 / (k + 1.0), lo_p, hi_p)
        f_star = _geom_pmf(s, p_star, self.s_min)
        return np.minimum(f_lo, f_hi), np.maximum(np.maximum(f_lo, f_hi), f_star)

    def expected_counts(self, edges) -> np.ndarray:
        """Expected number of the ``n`` avalanches with ``edges[i] <= s < edges[i+1]``."""
        e = np.asarray(edges, dtype=float)
        if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
            raise ValueError("edges must be a 1-D increasing array of at least 2 bin edges")
        return self.n * (self.sf(e[:-1]) - self.sf(e[1:]))


def _geom_pmf(s: np.ndarray, p, s_min: int) -> np.ndarray:
    k = s - s_min
    ok = (k >= 0) & (np.floor(s) == s)
    with np.errstate(invalid="ignore"):
        val = p * (1.0 - p) ** np.where(ok, k, 0.0)
    return np.where(ok, val, 0.0)


def _geom_p_ci(n: int, total_excess: int, alpha: float) -> tuple[float, float]:
    """Exact CI for p from T = sum(s - s_min) ~ NegBinom(n, p): P(T <= t) = I_p(n, t + 1)."""
    lo = float(stats.beta.ppf(alpha / 2, n, total_excess + 1))
    hi = 1.0 if total_excess == 0 else float(stats.beta.ppf(1 - alpha / 2, n, total_excess))
    return lo, hi


def _geom_mean(p: float, s_min: int) -> float:
    return s_min + (1.0 - p) / p


def _decay_length(p: float) -> float:
    return 0.0 if p >= 1.0 else float(-1.0 / np.log1p(-p))


def _ks_geom_refit(s_min: int):
    def statistic(x, axis=-1):
        x = np.moveaxis(np.asarray(x), axis, -1)
        shape = x.shape[:-1]
        rows = np.sort(x.reshape(-1, x.shape[-1]).astype(np.int64), axis=-1)
        q = 1.0 - 1.0 / (rows.mean(axis=-1) - s_min + 1.0)  # refit p in every row
        return ks_geometric_rows(rows, q, s_min).reshape(shape)
    return statistic


def _ks_geometric_counts(counts: np.ndarray, s_min: int) -> np.ndarray:
    """KS distance of samples given as counts over s_min, s_min + 1, ... (rows) to the geometric law
    refitted to each row: max over the integers k of |F_n(k) - F(k)|. F_n and F are both step
    functions on the integers, so this is the supremum that the sorted-sample kernel takes."""
    counts = np.atleast_2d(counts).astype(np.float64)
    n = counts.sum(axis=1, keepdims=True)
    k = np.arange(counts.shape[1], dtype=np.float64)  # value - s_min
    mean_excess = (counts @ k)[:, None] / n
    q = 1.0 - 1.0 / (mean_excess + 1.0)
    f = 1.0 - q ** (k + 1.0)
    return np.abs(np.cumsum(counts, axis=1) / n - f).max(axis=1)


def _geometric_gof_counts(s: np.ndarray, s_min: int, p: float, d_obs: float, n_resamples: int,
                          rng: np.random.Generator) -> float:
    """Parametric-bootstrap p of the KS statistic with p refitted, the samples drawn as counts: a
    geometric law is memoryless, so the count at s_min + j is Binomial(values left, p) -- a chain of
    binomials over the support, O(support) per replicate instead of n draws and a sort."""
    count_ge = 0
    batch = max(1, min(n_resamples, 4096))
    done = 0
    while done < n_resamples:
        m = min(batch, n_resamples - done)
        left = np.full(m, s.size, dtype=np.int64)
        cols = []
        while left.any():
            c = rng.binomial(left, p)
            cols.append(c)
            left -= c
        counts = np.stack(cols, axis=1)
        count_ge += int(np.sum(_ks_geometric_counts(counts, s_min) >= d_obs * (1 - 1e-12)))
        done += m
    return (1 + count_ge) / (n_resamples + 1)


def exponential_gof(sizes, *, n_resamples: int = 999, seed=None, s_min: int | None = None,
                    confidence_level: float = 0.95) -> GeometricFit:
    """Fit a geometric law to avalanche sizes and test the fit.

    Parameters
    ----------
    sizes : 1-D integer-valued sizes >= 0 (e.g. ``avalanche_sizes(...)["size"]``); at least
        :data:`MIN_SIZES` of them >= s_min.
    n_resamples : parametric-bootstrap replicates for the p-value (>= 0; 0 skips the test).
    seed : None, int >= 0, SeedSequence or Generator for the bootstrap.
    s_min : smallest size of the law (integer >= 0); default 1, the smallest avalanche (one
        particle or one step). Sizes below it are left out.
    confidence_level : level of ``p_ci``, ``ci`` and ``lam_ci`` in (0, 1).

    Returns
    -------
    GeometricFit

    Notes
    -----
    A plain KS p-value with a fitted parameter is too large (Lilliefors). Here the null
    distribution of the KS statistic is simulated from the fitted law with p refitted in every
    replicate (``scipy.stats.monte_carlo_test``), which gives a test of the right size.
    """
    n_resamples = as_count(n_resamples, "n_resamples", lo=0)
    level = as_probability(confidence_level, "confidence_level")
    s, s_min, n_below = _tail_sizes(sizes, s_min)
    rng = as_rng(seed)
    n = s.size
    p = 1.0 / (s.mean() - s_min + 1.0)
    total = int((s - s_min).sum())
    p_ci = _geom_p_ci(n, total, 1 - level)
    statistic = _ks_geom_refit(s_min)
    d_obs = float(statistic(s))
    if n_resamples > 0 and n >= COUNTS_ROUTE_MIN:
        p_value = _geometric_gof_counts(s, s_min, p, d_obs, n_resamples, rng)
    elif n_resamples > 0:
        def rvs(size):
            return rng.geometric(p, size=size) + (s_min - 1)
        res = stats.monte_carlo_test(s, rvs, statistic, vectorized=True, n_resamples=n_resamples,
                                     alternative="greater", batch=max(1, min(n_resamples, 2_000_000 // n)))
        p_value = float(res.pvalue)
    else:
        p_value = float("nan")
    return GeometricFit(
        n=n, s_min=s_min, p=float(p), p_ci=p_ci, mean=float(s.mean()),
        ci=(_geom_mean(p_ci[1], s_min), _geom_mean(p_ci[0], s_min)),
        se_mean=float(np.sqrt(1 - p) / (p * np.sqrt(n))), se_p=float(p * np.sqrt(1 - p) / np.sqrt(n)),
        lam=_decay_length(p), lam_ci=(_decay_length(p_ci[1]), _decay_length(p_ci[0])),
        statistic=d_obs, p_value=p_value, n_resamples=n_resamples, confidence_level=level,
        n_below=n_below,
    )


# --------------------------------------------------------------------------------------------
# Exponential vs heavy-tailed alternatives
# --------------------------------------------------------------------------------------------

ALTERNATIVES = ("power_law", "lognormal", "stretched_exponential")


@dataclass(frozen=True)
class LikelihoodRatio:
    """Likelihood-ratio comparison of the geometric law with an alternative.

    Attributes
    ----------
    alternative : ``"power_law"``, ``"lognormal"`` or ``"stretched_exponential"``.
    log_likelihood_ratio : R = sum_i [l_exp(s_i) - l_alt(s_i)] at the two MLEs; positive favours
        the exponential (geometric) law.
    normalized_ratio : R / (sqrt(n) sigma), sigma the standard deviation of the pointwise
        differences (Vuong's z; 0 if sigma = 0).
    p_value : non-nested alternatives: two-sided Vuong p = erfc(|R| / sqrt(2 n sigma^2)), small
        means the sign of R is significant. Stretched exponential (nested, it contains the
        exponential at beta = 1): p of the LR test of H0 "exponential", from 2|R| ~ chi^2_1
        (free beta), or the chi-bar mixture 0.5 chi^2_0 + 0.5 chi^2_1 when beta is restricted to
        the stretched side beta <= 1 (H0 then lies on the boundary; Self & Liang 1987).
    nested : whether the nested test was used.
    n : sizes used; s_min : smallest size.
    exponential_params : {"p": ...}; alternative_params : MLE of the alternative
        (power law {"alpha"}, lognormal {"mu", "sigma"}, stretched {"lam", "beta"}).
    """

    alternative: str
    log_likelihood_ratio: float
    normalized_ratio: float
    p_value: float
    nested: bool
    n: int
    s_min: int
    exponential_params: dict = field(default_factory=dict)
    alternative_params: dict = field(default_factory=dict)

    def favoured(self, alpha: float = 0.05) -> str:
        """``"exponential"``, the alternative's name, or ``"inconclusive"`` at level ``alpha``.

        For the nested test the exponential can only be retained ("inconclusive") or rejected.
        """
        alpha = as_probability(alpha, "alpha")
        if self.p_value >= alpha:
            return "inconclusive"
        if self.nested:
            return self.alternative
        return "exponential" if self.log_likelihood_ratio > 0 else self.alternative


def exponential_vs(sizes, alternative: Literal["power_law", "lognormal", "stretched_exponential"] = "power_law",
                   *, s_min: int | None = None,
                   stretched_beta: Literal["free", "stretched"] = "free") -> LikelihoodRatio:
    """Compare the geometric law with a heavy-tailed alternative by a likelihood ratio.

    Parameters
    ----------
    sizes : integer-valued avalanche sizes; at least 2 distinct values >= s_min.
    alternative : ``"power_law"`` (P ∝ s**-alpha, normalised by the Hurwitz zeta
        zeta(alpha, s_min); needs s_min >= 1), ``"lognormal"`` or ``"stretched_exponential"``
        (Weibull); the last two discretised by cdf differences over [s - 1/2, s + 1/2] and
        normalised over s >= s_min.
    s_min : smallest size (integer >= 0, default 1; >= 1 for the power law).
    stretched_beta : stretched exponential only. ``"free"`` (default) fits beta > 0 (two-sided
        test, chi^2_1); ``"stretched"`` restricts beta <= 1 (heavier tails only, chi-bar p).

    Returns
    -------
    LikelihoodRatio

    Notes
    -----
    The discretisation makes the Weibull with beta = 1 *exactly* the geometric law with
    1 - p = exp(-1/lam), so the nested test compares like with like. The power law and lognormal
    are not nested: Vuong's test (Clauset, Shalizi & Newman 2009, Eq. C.6).
    """
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    if stretched_beta not in ("free", "stretched"):
        raise ValueError(f"stretched_beta must be 'free' or 'stretched', got {stretched_beta!r}")
    s, s_min, _ = _tail_sizes(sizes, s_min)
    if np.unique(s).size < 2:
        raise ValueError(f"sizes >= s_min={s_min} must take at least 2 distinct values to fit "
                         f"{alternative} (all equal {s[0]})")
    if alternative == "power_law" and s_min < 1:
        raise ValueError(f"s_min must be >= 1 for alternative='power_law', got {s_min}")
    n = s.size
    w = None
    if n >= COUNTS_ROUTE_MIN:  # many sizes, few distinct values: fit on the distinct values, weighted
        s, w = np.unique(s, return_counts=True)
        w = w.astype(np.float64)
    exp_params, l_exp = laws.fit_geometric(s, s_min, weights=w)
    nested = alternative == "stretched_exponential"
    if alternative == "power_law":
        alt_params, l_alt = laws.fit_power_law(s, s_min, weights=w)
    elif alternative == "lognormal":
        alt_params, l_alt = laws.fit_lognormal(s, s_min, weights=w)
    else:
        alt_params, l_alt = laws.fit_weibull(s, s_min, beta_max=1.0 if stretched_beta == "stretched" else None,
                                             weights=w)
    d = l_exp - l_alt
    if w is None:
        r = float(d.sum())
        sigma = float(d.std())
    else:
        r = float(d @ w)
        sigma = float(np.sqrt(((d - r / n) ** 2) @ w / n))
    z = r / (np.sqrt(n) * sigma) if sigma > 0 else 0.0
    if nested:
        g = max(-2.0 * r, 0.0)  # the alternative contains the exponential: R <= 0 up to rounding
        if stretched_beta == "free":
            p_value = float(stats.chi2.sf(g, 1))
        else:
            p_value = 1.0 if g <= 0 else float(0.5 * stats.chi2.sf(g, 1))
    else:
        p_value = float(special.erfc(abs(z) / np.sqrt(2.0))) if sigma > 0 else 1.0
    return LikelihoodRatio(alternative=alternative, log_likelihood_ratio=r, normalized_ratio=float(z),
                           p_value=p_value, nested=nested, n=n, s_min=s_min,
                           exponential_params={k: float(v) for k, v in exp_params.items()},
                           alternative_params={k: float(v) for k, v in alt_params.items()})


# --------------------------------------------------------------------------------------------
# Two-sample comparison (model vs simulation)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TwoSample:
    """Comparison of two samples of avalanche sizes (e.g. shell model vs discrete simulation).

    Attributes
    ----------
    statistic : geometric likelihood-ratio statistic G = 2 [l(p_a) + l(p_b) - l(p_pooled)].
    p_value : P(chi^2_1 >= G), test of equal mean sizes under geometric laws.
    shape_statistic : two-sample Cramer-von Mises statistic (ties handled exactly).
    shape_p_value : its permutation p-value (``n_resamples`` random permutations of the pooled
        sample, Phipson-Smyth (1 + #{T* >= T}) / (R + 1)); tests equality of the whole
        distributions and keeps its size with heavy ties, where interpolated tables do not.
    mean_a, mean_b : mean sizes; ratio : mean_a / mean_b.
    ratio_ci : CI for mean_a / mean_b (delta method on the log ratio, sample variances, so it
        does not assume the geometric law).
    n_a, n_b : sample sizes; s_min; n_resamples; confidence_level.
    """

    statistic: float
    p_value: float
    shape_statistic: float
    shape_p_value: float
    mean_a: float
    mean_b: float
    ratio: float
    ratio_ci: tuple[float, float]
    n_a: int
    n_b: int
    s_min: int
    n_resamples: int
    confidence_level: float

    def agrees_within(self, margin: float) -> bool:
        """True if ``ratio_ci`` lies inside [1/margin, margin] (equivalence, margin > 1).

        With ``confidence_level=0.90`` this is the two one-sided tests (TOST) at level 5 %.
        """
        try:
            m = float(margin)
        except (TypeError, ValueError):
            raise ValueError(f"margin must be a number > 1, got {margin!r}") from None
        if not np.isfinite(m) or m <= 1:
            raise ValueError(f"margin must be a finite number > 1, got {margin!r}")
        return bool(1 / m <= self.ratio_ci[0] and self.ratio_ci[1] <= m)


def _geom_loglik_total(n: int, excess: float, p: float) -> float:
    return float(n * np.log(p) + special.xlog1py(excess, -p))


def two_sample(a, b, *, seed=None, n_resamples: int = 9999, s_min: int | None = None,
               confidence_level: float = 0.95) -> TwoSample:
    """Compare two samples of avalanche sizes.

    Parameters
    ----------
    a, b : integer-valued sizes (at least :data:`MIN_SIZES` each >= s_min).
    seed : None, int >= 0, SeedSequence or Generator for the permutations.
    n_resamples : random permutations for ``shape_p_value`` (>= 1).
    s_min : smallest size (default 1); sizes below it are left out of both samples.
    confidence_level : level of ``ratio_ci`` in (0, 1).

    Returns
    -------
    TwoSample

    Notes
    -----
    "Not significant" is not agreement: to claim that model and simulation agree, require
    ``ratio_ci`` to lie inside a stated equivalence margin (e.g. [0.8, 1.25]).
    """
    n_resamples = as_count(n_resamples, "n_resamples", lo=1)
    level = as_probability(confidence_level, "confidence_level")
    sa, s_min, _ = _tail_sizes(a, s_min, "a")
    sb, _, _ = _tail_sizes(b, s_min, "b")
    rng = as_rng(seed)
    na, nb = sa.size, sb.size
    ea, eb = float((sa - s_min).sum()), float((sb - s_min).sum())
    pa, pb = na / (na + ea), nb / (nb + eb)
    p0 = (na + nb) / (na + nb + ea + eb)
    g = 2.0 * (_geom_loglik_total(na, ea, pa) + _geom_loglik_total(nb, eb, pb)
               - _geom_loglik_total(na + nb, ea + eb, p0))
    g = max(g, 0.0)
    p_value = float(stats.chi2.sf(g, 1))

    # Shape: permute codes of the pooled values; b is the complement of a in every permutation.
    pooled = np.concatenate((sa, sb))
    uniq, codes = np.unique(pooled, return_inverse=True)
    codes = codes.astype(np.int64)
    total_counts = np.bincount(codes, minlength=uniq.size).astype(np.int64)
    t_obs = float(cvm_from_codes(codes[None, :na], uniq.size, total_counts)[0])
    batch = max(1, min(n_resamples, 4_000_000 // pooled.size))
    count_ge = 0
    done = 0
    while done < n_resamples:
        m = min(batch, n_resamples - done)
        perm = rng.permuted(np.broadcast_to(codes, (m, codes.size)), axis=1)
        t_perm = cvm_from_codes(np.ascontiguousarray(perm[:, :na]), uniq.size, total_counts)
        # relative tolerance: equal statistics from different permutations must count as ">=".
        count_ge += int(np.sum(t_perm >= t_obs * (1 - 1e-12) - 1e-15))
        done += m
    shape_p = (1 + count_ge) / (n_resamples + 1)

    ma, mb = float(sa.mean()), float(sb.mean())
    ratio = ma / mb if mb > 0 else float("inf")
    va = sa.var(ddof=1) if na > 1 else 0.0
    vb = sb.var(ddof=1) if nb > 1 else 0.0
    if ma > 0 and mb > 0:
        se_log = float(np.sqrt(va / (na * ma**2) + vb / (nb * mb**2)))
        zq = float(stats.norm.ppf(0.5 + level / 2))
        ratio_ci = (ratio * float(np.exp(-zq * se_log)), ratio * float(np.exp(zq * se_log)))
    else:
        ratio_ci = (float("nan"), float("nan"))
    return TwoSample(statistic=float(g), p_value=p_value, shape_statistic=t_obs, shape_p_value=float(shape_p),
                     mean_a=ma, mean_b=mb, ratio=float(ratio), ratio_ci=ratio_ci, n_a=na, n_b=nb,
                     s_min=s_min, n_resamples=n_resamples, confidence_level=level)


# --------------------------------------------------------------------------------------------
# Power-law tail of time lapses
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TailExponent:
    """Power-law tail P(t) ∝ t**-alpha (t >= t_min) of the time-lapse distribution.

    Attributes
    ----------
    alpha : continuous MLE (Hill / Clauset Eq. 3.1) 1 + m / sum(log(t_i / t_min)) over the
        m = ``n_tail`` lapses >= t_min.
    se : asymptotic standard error (alpha - 1) / sqrt(m) (Clauset Eq. 3.2).
    ci : exact CI given t_min: 2 (alpha - 1) sum(log(t/t_min)) ~ chi^2_{2m}.
    ci_bootstrap : percentile bootstrap CI (resampling all lapses and, if t_min was chosen by KS,
        choosing it again in every replicate); ``None`` when ``n_bootstrap == 0``.
    t_min : lower end of the tail; t_min_chosen : whether it was chosen by KS minimisation.
    n_tail : lapses >= t_min; n : positive lapses given.
    ks : KS distance between the tail and the fitted Pareto law.
    p_flowing : p-value of H0 "alpha > 2" (finite mean lapse, flowing) against alpha <= 2
        (diverging mean lapse = clogging, Zuriguel et al. 2014), exact from the chi^2 law at
        alpha = 2; small values support clogging.
    clogged : True if the CI (bootstrap CI if computed, else ``ci``) lies at or below 2, False if
        it lies above 2, None if it straddles 2; verdict : "clogged" / "flowing" / "undecided".
    confidence_level : level of the intervals.
    gof_p_value : Clauset et al. (2009, Sec. 4.1) semiparametric-bootstrap p-value of the
        power-law tail: KS distances of ``n_gof`` synthetic data sets (body resampled below
        t_min, Pareto tail above, same expected tail fraction), each refitted the same way
        (t_min re-chosen if it was chosen); small values reject the power law. NaN if
        ``n_gof == 0``.
    n_gof : replicates used for ``gof_p_value``.
    """

    alpha: float
    se: float
    ci: tuple[float, float]
    ci_bootstrap: tuple[float, float] | None
    t_min: float
    t_min_chosen: bool
    n_tail: int
    n: int
    ks: float
    p_flowing: float
    clogged: bool | None
    verdict: str
    confidence_level: float
    gof_p_value: float = float("nan")
    n_gof: int = 0


def _pareto_fit_given(x_tail: np.ndarray, t_min: float) -> float:
    s = float(np.log(x_tail / t_min).sum())
    return 1.0 + x_tail.size / s if s > 0 else float("inf")


def _choose_t_min(x_sorted: np.ndarray, min_tail: int):
    """KS choice of t_min over every distinct value of ``x_sorted`` (``comparison.stats.arrests``'
    O(n log n) scan, every value a candidate): (t_min, alpha, D)."""
    v, c = np.unique(x_sorted, return_counts=True)
    k, alpha, d, _ = _tail_scan_one(np.log(v), c.astype(np.int64), min_tail, 0, 0, v.size)
    if k < 0 or not np.isfinite(alpha):
        raise ValueError(f"lapses: no t_min candidate leaves at least min_tail={min_tail} distinct "
                         "positive lapses in the tail")
    return float(v[k]), float(alpha), float(d)


def _ks_given(tail_sorted: np.ndarray, t0: float) -> float:
    """KS distance of a tail (all >= t0) to the power law fitted with t_min = t0."""
    v, c = np.unique(tail_sorted, return_counts=True)
    lv = np.concatenate(([np.log(t0)], np.log(v)))
    cc = np.concatenate(([0], c)).astype(np.int64)
    _, d = tail_fixed_one(lv, cc)
    return float(d)


def tail_exponent(lapses, *, t_min: float | None = None, min_tail: int = 10, n_bootstrap: int = 0,
                  seed=None, confidence_level: float = 0.95, n_gof: int = 0) -> TailExponent:
    """Power-law tail exponent of *all* positive time lapses and the clogging criterion alpha <= 2.

    Superseded by :func:`comparison.stats.arrests.arrest_tail`, which fits the arrests only
    (lapses >= t_clog): a tail fitted to every lapse can sit in the flowing body (issue 26). Kept,
    with the same numbers, until its callers have moved to ``arrest_tail``.

    Parameters
    ----------
    lapses : 1-D finite lapses >= 0 (e.g. :func:`comparison.stats.avalanches.time_lapses`); zeros
        (simultaneous exits) never enter the tail since t_min > 0.
    t_min : lower end of the power-law tail (> 0). ``None``: chosen among the observed lapses by
        minimising the KS distance (Clauset, Shalizi & Newman 2009, Sec. 3.3).
    min_tail : fewest lapses in the tail (>= 2), a bound on the candidates for t_min and a
        requirement when t_min is given.
    n_bootstrap : bootstrap replicates for ``ci_bootstrap`` (>= 0; 0 skips it).
    seed : None, int >= 0, SeedSequence or Generator for the bootstrap and the GOF test.
    confidence_level : level of the intervals, in (0, 1).
    n_gof : replicates of the power-law goodness-of-fit test (>= 0; 0 skips it; Clauset et al.
        use 2500 for p to +-0.01).

    Returns
    -------
    TailExponent
    """
    x = as_1d_finite(lapses, "lapses", min_len=1).astype(np.float64)
    if np.any(x < 0):
        raise ValueError(f"lapses must be >= 0, got minimum {x.min()}")
    min_tail = as_count(min_tail, "min_tail", lo=2)
    n_bootstrap = as_count(n_bootstrap, "n_bootstrap", lo=0)
    n_gof = as_count(n_gof, "n_gof", lo=0)
    level = as_probability(confidence_level, "confidence_level")
    pos = np.sort(x[x > 0])
    chosen = t_min is None
    if chosen:
        t0, alpha, ks = _choose_t_min(pos, min_tail)
    else:
        try:
            t0 = float(t_min)
        except (TypeError, ValueError):
            raise ValueError(f"t_min must be a number in (0, inf), got {t_min!r}") from None
        if not np.isfinite(t0) or t0 <= 0:
            raise ValueError(f"t_min must be in (0, inf), got {t_min!r}")
    tail = pos[pos >= t0]
    m = tail.size
    if m < min_tail:
        raise ValueError(f"lapses: only {m} values >= t_min={t0:g}; need at least min_tail={min_tail}")
    sum_log = float(np.log(tail / t0).sum())
    if sum_log <= 0:
        raise ValueError(f"lapses: all tail values equal t_min={t0:g}; the exponent is undefined")
    alpha = 1.0 + m / sum_log
    if not chosen:
        ks = _ks_given(tail, t0)
    a_lvl = 1 - level
    ci = (1.0 + float(stats.chi2.ppf(a_lvl / 2, 2 * m)) / (2 * sum_log),
          1.0 + float(stats.chi2.ppf(1 - a_lvl / 2, 2 * m)) / (2 * sum_log))
    # H0 alpha > 2 rejected when sum_log is large: at alpha = 2, 2 * sum_log ~ chi^2_{2m}.
    p_flowing = float(stats.chi2.sf(2.0 * sum_log, 2 * m))
    ci_boot = None
    rng = as_rng(seed)
    if n_bootstrap > 0:
        boots = np.empty(n_bootstrap)
        for b in range(n_bootstrap):
            xb = np.sort(rng.choice(pos, size=pos.size, replace=True))
            try:
                if chosen:
                    _, boots[b], _ = _choose_t_min(xb, min_tail)
                else:
                    tb = xb[xb >= t0]
                    boots[b] = _pareto_fit_given(tb, t0) if tb.size >= 2 else np.nan
            except ValueError:
                boots[b] = np.nan
        boots = boots[np.isfinite(boots)]
        if boots.size:
            ci_boot = (float(np.quantile(boots, a_lvl / 2)), float(np.quantile(boots, 1 - a_lvl / 2)))
    gof_p = float("nan")
    if n_gof > 0:
        gof_p = _pareto_gof(pos, t0, alpha, ks, chosen=chosen, min_tail=min_tail, n_gof=n_gof, rng=rng)
    lo, hi = ci_boot if ci_boot is not None else ci
    clogged = True if hi <= 2.0 else (False if lo > 2.0 else None)
    verdict = {True: "clogged", False: "flowing", None: "undecided"}[clogged]
    return TailExponent(alpha=float(alpha), se=float((alpha - 1) / np.sqrt(m)), ci=ci, ci_bootstrap=ci_boot,
                        t_min=t0, t_min_chosen=chosen, n_tail=int(m), n=int(pos.size), ks=float(ks),
                        p_flowing=p_flowing, clogged=clogged, verdict=verdict, confidence_level=level,
                        gof_p_value=gof_p, n_gof=n_gof)


def _pareto_gof(pos: np.ndarray, t0: float, alpha: float, ks: float, *, chosen: bool, min_tail: int,
                n_gof: int, rng: np.random.Generator) -> float:
    """Clauset et al. semiparametric bootstrap: p = (1 + #{D* >= D}) / (n_gof + 1)."""
    body = pos[pos < t0]
    n = pos.size
    n_tail = n - body.size
    count = 0
    for _ in range(n_gof):
        m = int(rng.binomial(n, n_tail / n)) if chosen else n_tail
        tail = t0 * rng.random(m) ** (-1.0 / (alpha - 1.0))
        xb = np.sort(np.concatenate((rng.choice(body, n - m), tail))) if chosen and body.size else np.sort(tail)
        try:
            if chosen:
                _, _, d = _choose_t_min(xb, min_tail)
            else:
                d = _ks_given(xb, t0) if xb.size else np.inf
        except ValueError:
            d = np.inf  # a degenerate replicate counts as D* >= D: conservative
        count += d >= ks * (1 - 1e-12)
    return (1 + count) / (n_gof + 1)


# --------------------------------------------------------------------------------------------
# Independence of consecutive avalanches
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SerialCorrelation:
    """Lag-``lag`` Spearman correlation of consecutive avalanche sizes.

    The geometric law assumes independent avalanches; fill-height or pressure effects would show
    up as a serial correlation. Attributes: ``rho`` (Spearman coefficient between s_i and
    s_{i+lag}), ``p_value`` (two-sided, from ``n_resamples`` random permutations of the sequence,
    which destroy the order but keep the ties), ``n`` (pairs), ``lag``, ``n_resamples``.
    """

    rho: float
    p_value: float
    n: int
    lag: int
    n_resamples: int


def _spearman_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    rx = stats.rankdata(x, axis=-1)
    ry = stats.rankdata(y, axis=-1)
    rx = rx - rx.mean(axis=-1, keepdims=True)
    ry = ry - ry.mean(axis=-1, keepdims=True)
    den = np.sqrt((rx**2).sum(axis=-1) * (ry**2).sum(axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (rx * ry).sum(axis=-1) / den, 0.0)


def serial_correlation(sizes, *, lag: int = 1, n_resamples: int = 9999, seed=None) -> SerialCorrelation:
    """Test consecutive avalanche sizes (in time order) for serial dependence.

    Parameters
    ----------
    sizes : 1-D finite sizes in time order (at least ``lag + 3`` values).
    lag : lag >= 1 between the compared avalanches.
    n_resamples : random permutations (>= 1).
    seed : None, int >= 0, SeedSequence or Generator.
    """
    lag = as_count(lag, "lag", lo=1)
    n_resamples = as_count(n_resamples, "n_resamples", lo=1)
    s = as_1d_finite(sizes, "sizes", min_len=lag + 3).astype(np.float64)
    rng = as_rng(seed)
    rho = float(_spearman_rows(s[:-lag], s[lag:]))
    count = 0
    batch = max(1, min(n_resamples, 2_000_000 // s.size))
    done = 0
    while done < n_resamples:
        m = min(batch, n_resamples - done)
        perm = rng.permuted(np.broadcast_to(s, (m, s.size)), axis=1)
        r = _spearman_rows(perm[:, :-lag], perm[:, lag:])
        count += int(np.sum(np.abs(r) >= abs(rho) * (1 - 1e-12) - 1e-15))
        done += m
    return SerialCorrelation(rho=rho, p_value=(1 + count) / (n_resamples + 1), n=s.size - lag, lag=lag,
                             n_resamples=n_resamples)
