"""The arrest-time tail: p(t) ~ t^-alpha of the lapses between passages that are arrests.

Zuriguel et al., Sci. Rep. 4, 7324 (2014): in a silo, a flock or a crowd the time lapses between
consecutive passages have a power-law tail; when alpha <= 2 the mean lapse diverges and the
system is *clogged*, when alpha > 2 it flows intermittently. The tail describes arrests, so it is
fitted on arrests only: lapses ``>= t_clog``, the clog threshold, never on the flowing lapses
below it. Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009) (CSN) give the rest:

1. t_min >= t_clog chosen by the KS rule: among the observed arrests, the lower cut whose tail
   is closest (Kolmogorov-Smirnov) to its fitted power law (CSN Sec. 3.3); alpha is the
   continuous MLE above it, alpha = 1 + n_tail / sum(log(t / t_min)) (CSN Eq. 3.1).
2. alpha's interval: a bootstrap of the arrests that re-chooses t_min in every replicate (the
   interval the verdict uses), beside the exact chi^2 interval given t_min.
3. Goodness of fit: CSN's semiparametric bootstrap p (Sec. 4.1): synthetic arrests (the body
   below t_min resampled, a power-law tail above it), t_min re-chosen in each, their KS
   distances against the data's. Small p (CSN: <= 0.1) rules the power law out.
4. Likelihood ratios on the tail (CSN Sec. 5, Vuong): against a lognormal and an exponential
   (not nested: normalised R and Vuong's two-sided p) and a truncated power law
   t^-alpha e^(-lambda t) (nested, lambda >= 0 on the boundary: chi-bar p). R > 0 favours the
   power law.
5. The verdict from the bootstrap interval: "clogged" if it lies at or below 2, "flowing" if above
   2, "undecided" if it holds 2.
6. t_clog's sensitivity: the fit (1, 2, 5) repeated at other thresholds (:data:`T_CLOG_FACTORS`).

Cost: after one sort, the MLE of every candidate t_min is O(1) from cumulative sums of logs and
its KS distance comes from a branch and bound over the sorted arrests (``_kernels.tail_ks``), so a
fit is O(n log n); a bootstrap replicate redraws counts on the sorted values (no sort) and
synthetic tails are drawn already sorted. Compiled work runs in chunks of well under a second, so
Ctrl-C (KeyboardInterrupt) is honoured within a second; ``progress(fraction, message)`` is called
after every chunk.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from scipy import integrate, optimize, special, stats

from ._checks import as_1d_finite, as_count, as_positive_float, as_probability, as_rng
from ._kernels import (tail_bootstrap_rows, tail_bootstrap_serial, tail_candidates, tail_fixed_one, tail_gof_rows,
                       tail_gof_serial, tail_scan_block,
                       tail_suffix_sums)

__all__ = ["MIN_TAIL", "T_MIN_GRID", "T_CLOG_FACTORS", "ALTERNATIVES", "TAIL_ROW_COLUMNS", "TailComparison",
           "ThresholdFit", "ArrestTail", "arrest_tail", "compare_tail", "no_fit_row", "verdict_of", "log_expint"]

#: fewest arrests in the fitted tail (a bound on the candidates for t_min)
MIN_TAIL = 10
#: every observed arrest is a candidate t_min while its tail holds at most this many values; above,
#: one candidate per relative change 1/T_MIN_GRID of the tail size (0: every arrest, always)
T_MIN_GRID = 4096
#: thresholds of the sensitivity table, relative to t_clog
T_CLOG_FACTORS = (0.5, 1.0, 2.0, 4.0)
#: most bootstrap replicates of a sensitivity row other than t_clog's own (by default)
SENSITIVITY_BOOTSTRAP = 100
#: alternatives of the likelihood-ratio tests
ALTERNATIVES = ("lognormal", "truncated_power_law", "exponential")
#: seconds of compiled work per call between two checks for Ctrl-C and two progress reports
_CHUNK_S = 0.25
#: remaining work (s of one core) above which the bootstrap and goodness-of-fit replicates go to the
#: threaded kernels (:func:`_in_chunks`)
_THREADED_S = 20.0

Progress = Callable[[float, str], None]


# --------------------------------------------------------------------------------------------
# Result objects
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TailComparison:
    """Likelihood ratio of the power-law tail against an alternative on the same tail (t >= t_min).

    Attributes
    ----------
    alternative : ``"lognormal"``, ``"truncated_power_law"`` or ``"exponential"`` (each truncated
        to t >= t_min and normalised there).
    log_likelihood_ratio : R = sum_i [l_pl(t_i) - l_alt(t_i)] at the two MLEs; R > 0 favours the
        power law.
    normalized_ratio : R / (sqrt(n) sigma), sigma the SD of the pointwise differences (Vuong's z).
    p_value : not nested: Vuong's two-sided p = erfc(|z| / sqrt 2) for the sign of R. Truncated
        power law (nested: lambda = 0 is the power law, on the boundary lambda >= 0): the chi-bar
        p = 0.5 P(chi^2_1 >= 2|R|) of H0 "pure power law" (Self & Liang 1987; the ``powerlaw``
        package quotes P(chi^2_1 >= 2|R|), twice this).
    nested : whether the nested test was used.
    params : MLE of the alternative (lognormal ``mu``, ``sigma`` of log t; truncated power law
        ``alpha``, ``lambda``; exponential ``lambda``).
    at_bound : True if a parameter of the alternative sits on its search box (e.g. a lognormal
        run off towards the power law): that fit is not identified, only bounded.
    n : tail values compared.
    """

    alternative: str
    log_likelihood_ratio: float
    normalized_ratio: float
    p_value: float
    nested: bool
    params: dict = field(default_factory=dict)
    at_bound: bool = False
    n: int = 0

    def favoured(self, level: float = 0.05) -> str:
        """``"power_law"``, the alternative's name, or ``"inconclusive"`` at significance ``level``.

        Nested: the power law can only be kept ("inconclusive") or rejected for the alternative.
        """
        level = as_probability(level, "level")
        if not (self.p_value < level):
            return "inconclusive"
        if self.nested:
            return self.alternative
        return "power_law" if self.log_likelihood_ratio > 0 else self.alternative


@dataclass(frozen=True)
class ThresholdFit:
    """The fit repeated at one clog threshold (a row of :attr:`ArrestTail.sensitivity`).

    ``t_clog``; ``n_arrests`` (lapses >= t_clog); ``t_min``, ``n_tail``, ``alpha``, ``ci`` (the
    verdict's interval, bootstrap unless ``ci_kind`` says "exact"), ``verdict``; NaN / "too few
    arrests" when fewer than ``min_tail`` arrests remain; ``n_bootstrap`` replicates behind ``ci``.
    """

    t_clog: float
    n_arrests: int
    t_min: float
    n_tail: int
    alpha: float
    ci: tuple[float, float]
    ci_kind: str
    verdict: str
    n_bootstrap: int = 0


@dataclass(frozen=True)
class ArrestTail:
    """Power-law tail of the arrest times, fitted on arrests only (see the module docstring).

    Attributes
    ----------
    alpha : MLE of the exponent above ``t_min``; se : (alpha - 1) / sqrt(n_tail) (CSN Eq. 3.2).
    ci : the interval the verdict uses: the bootstrap percentile interval (t_min re-chosen in
        every replicate) when ``n_bootstrap > 0``, else ``ci_exact``; ci_kind : "bootstrap" or
        "exact".
    ci_exact : exact interval given t_min, from 2 (alpha - 1) sum(log(t / t_min)) ~ chi^2_{2 n_tail}.
    t_clog : the clog threshold; arrests are the lapses >= t_clog.
    t_min : lower end of the tail (>= t_clog); t_min_chosen : chosen by the KS rule (else given).
    n : positive lapses given; n_arrests : lapses >= t_clog; n_tail : arrests >= t_min.
    ks : KS distance between the tail and the fitted power law.
    p_flowing : exact p of H0 "alpha >= 2" (finite mean lapse) given t_min; small supports clogging.
    gof_p_value : CSN goodness-of-fit p (NaN when ``n_gof == 0``); n_gof : its replicates.
    clogged : True if ``ci`` lies at or below 2, False if above 2, None if it holds 2;
        verdict : "clogged" / "flowing" / "undecided" (Zuriguel et al. 2014).
    comparisons : one :class:`TailComparison` per alternative (empty if not asked for).
    sensitivity : one :class:`ThresholdFit` per threshold of ``t_clog_values`` (ascending).
    n_bootstrap : replicates asked for; n_bootstrap_fitted : those with a tail of >= min_tail values.
    min_tail : fewest values of a tail; t_min_grid : the candidate rule (:data:`T_MIN_GRID`).
    confidence_level : level of the intervals.
    """

    alpha: float
    se: float
    ci: tuple[float, float]
    ci_kind: str
    ci_exact: tuple[float, float]
    t_clog: float
    t_min: float
    t_min_chosen: bool
    n: int
    n_arrests: int
    n_tail: int
    ks: float
    p_flowing: float
    gof_p_value: float
    n_gof: int
    clogged: bool | None
    verdict: str
    comparisons: tuple[TailComparison, ...] = ()
    sensitivity: tuple[ThresholdFit, ...] = ()
    n_bootstrap: int = 0
    n_bootstrap_fitted: int = 0
    min_tail: int = MIN_TAIL
    t_min_grid: int = T_MIN_GRID
    confidence_level: float = 0.95

    @property
    def ci_bootstrap(self) -> tuple[float, float] | None:
        """The bootstrap interval, or None if none was computed."""
        return self.ci if self.ci_kind == "bootstrap" else None

    def comparison(self, alternative: str) -> TailComparison | None:
        """The likelihood-ratio test against ``alternative`` (None if not computed)."""
        return next((c for c in self.comparisons if c.alternative == alternative), None)

    def ccdf(self, t) -> np.ndarray:
        """Fitted P(T >= t) among all ``n`` positive lapses, for t >= t_min (NaN below): the
        power-law tail drawn over a rank plot of every lapse."""
        t = np.asarray(t, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = (self.n_tail / self.n) * (t / self.t_min) ** (1.0 - self.alpha)
        return np.where(t >= self.t_min, f, np.nan)

    def row(self) -> dict:
        """The fit as one flat table row (columns :data:`TAIL_ROW_COLUMNS`)."""
        r = dict(t_clog=self.t_clog, n_lapses=self.n, n_arrests=self.n_arrests, t_min=self.t_min,
                 n_tail=self.n_tail, alpha=self.alpha, ci_lo=self.ci[0], ci_hi=self.ci[1], ci_kind=self.ci_kind,
                 ci_exact_lo=self.ci_exact[0], ci_exact_hi=self.ci_exact[1], ks=self.ks,
                 gof_p=self.gof_p_value, p_flowing=self.p_flowing, verdict=self.verdict)
        for alt in ALTERNATIVES:
            c = self.comparison(alt)
            r[f"R_{alt}"] = c.log_likelihood_ratio if c else math.nan
            r[f"p_{alt}"] = c.p_value if c else math.nan
        return r

    def to_dict(self) -> dict:
        """Plain JSON-ready fields (tuples as lists, comparisons and sensitivity as lists of dicts)."""
        d = asdict(self)
        d["comparisons"] = [dict(asdict(c), favoured=c.favoured()) for c in self.comparisons]
        d["sensitivity"] = [asdict(s) for s in self.sensitivity]
        for k, v in list(d.items()):
            if isinstance(v, tuple):
                d[k] = list(v)
        for s in d["sensitivity"]:
            s["ci"] = list(s["ci"])
        return d


#: Columns of :meth:`ArrestTail.row` / :func:`no_fit_row`: ``t_clog``, ``n_lapses`` (positive
#: lapses), ``n_arrests`` (>= t_clog), ``t_min``, ``n_tail``, ``alpha``, ``ci_lo``/``ci_hi`` (the
#: verdict's interval, ``ci_kind`` "bootstrap" or "exact"), ``ci_exact_lo``/``ci_exact_hi``, ``ks``,
#: ``gof_p`` (CSN, NaN if not computed), ``p_flowing``, ``verdict``, and per alternative ``R_<alt>``
#: (R > 0 favours the power law) and ``p_<alt>``.
TAIL_ROW_COLUMNS = ("t_clog", "n_lapses", "n_arrests", "t_min", "n_tail", "alpha", "ci_lo", "ci_hi", "ci_kind",
                    "ci_exact_lo", "ci_exact_hi", "ks", "gof_p", "p_flowing", "verdict",
                    *(f"{k}_{a}" for a in ALTERNATIVES for k in ("R", "p")))


def no_fit_row(lapses, t_clog: float, verdict: str) -> dict:
    """A :data:`TAIL_ROW_COLUMNS` row for a record without a tail fit (NaN numbers, ``verdict``)."""
    x = np.asarray(lapses, dtype=float)
    r = {c: math.nan for c in TAIL_ROW_COLUMNS}
    r.update(t_clog=float(t_clog), n_lapses=int(np.count_nonzero(x > 0)), n_arrests=int(np.count_nonzero(x >= t_clog)),
             n_tail=0, ci_kind="none", verdict=verdict)
    return r


def verdict_of(ci: tuple[float, float]) -> tuple[bool | None, str]:
    """(clogged, verdict) from an interval of alpha: clogged when it lies at or below 2."""
    lo, hi = ci
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None, "undecided"
    clogged = True if hi <= 2.0 else (False if lo > 2.0 else None)
    return clogged, {True: "clogged", False: "flowing", None: "undecided"}[clogged]


# --------------------------------------------------------------------------------------------
# The sorted arrests
# --------------------------------------------------------------------------------------------

class _Sorted:
    """Distinct sorted values of a sample with their counts, the logs and the map from a position
    in the sorted sample to its distinct value (bootstrap replicates draw positions)."""

    def __init__(self, x: np.ndarray):
        self.v, self.counts = np.unique(x, return_counts=True)
        self.counts = self.counts.astype(np.int64)
        self.logv = np.log(self.v)
        self.n = int(x.size)
        self.pos2idx = np.repeat(np.arange(self.v.size, dtype=np.int64), self.counts)
        self.N, self.W = tail_suffix_sums(self.logv, self.counts)


def _timed_rows(total: int, per_row_s: float, threads: int | None = None) -> int:
    """Replicates per compiled call of ~_CHUNK_S on ``threads`` (default: numba's) threads, given the
    time of one replicate on one thread."""
    from numba import get_num_threads

    threads = get_num_threads() if threads is None else threads
    return int(max(1, min(total, 256, math.floor(_CHUNK_S * threads / max(per_row_s, 1e-6)))))


def _scan(sd: _Sorted, min_tail: int, grid: int) -> tuple[int, float, float]:
    """KS choice of t_min on the data: (k, alpha, D), scanned in blocks of candidates (each block
    a compiled call of at most ~_CHUNK_S seconds, so Ctrl-C is seen between blocks)."""
    cand = tail_candidates(sd.counts, sd.N, min_tail, grid, 0)
    if cand.size == 0:
        return -1, math.nan, math.inf
    # first pass: ~256 spread candidates give a small D to prune the full pass against
    coarse = cand[:: max(1, cand.size // 256)]
    best_k, best_a, best_d = -1, math.nan, math.inf
    for part in (coarse, cand):
        j, block = 0, 64
        while j < part.size:
            blk = part[j:j + block]
            t0 = time.perf_counter()
            al, ds = tail_scan_block(sd.logv, sd.N, sd.W, blk, best_d, True)
            dt = time.perf_counter() - t0
            i = int(np.argmin(ds))  # first minimum: the smallest t_min wins a tie
            if ds[i] < best_d or (ds[i] == best_d and blk[i] < best_k):
                best_k, best_a, best_d = int(blk[i]), float(al[i]), float(ds[i])
            j += blk.size
            block = int(min(max(16, block * _CHUNK_S / max(dt, 1e-6) / 2), 1 << 20))
    return best_k, best_a, best_d


def _fit_given(sd: _Sorted, t_min: float) -> tuple[float, float, int]:
    """alpha, KS and n_tail with t_min fixed (t_min need not be an observed value)."""
    k = int(np.searchsorted(sd.v, t_min, side="left"))
    m = int(sd.N[k])
    if m == 0:
        return math.nan, math.inf, 0
    logv = np.concatenate(([math.log(t_min)], sd.logv[k:]))
    counts = np.concatenate(([0], sd.counts[k:])).astype(np.int64)
    al, ds = tail_fixed_one(logv, counts)
    return float(al), float(ds), m


# --------------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------------

def _seed_sequence(seed) -> np.random.SeedSequence:
    """None / int >= 0 / SeedSequence / Generator -> a SeedSequence to spawn streams from."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(int(seed.integers(0, 2**63)))
    as_rng(seed)  # validates
    return np.random.SeedSequence(None if seed is None else int(seed))


def _as_lapses(lapses) -> np.ndarray:
    x = as_1d_finite(lapses, "lapses", min_len=1).astype(np.float64, copy=False)
    if np.any(x < 0):
        raise ValueError(f"lapses must be >= 0, got minimum {x.min()}")
    return x


def arrest_tail(lapses, *, t_clog: float, t_min: float | None = None, min_tail: int = MIN_TAIL,
                n_bootstrap: int = 200, n_gof: int = 0, compare: bool = True,
                t_clog_values=None, n_bootstrap_sensitivity: int | None = None, seed=None,
                confidence_level: float = 0.95,
                t_min_grid: int = T_MIN_GRID, progress: Progress | None = None) -> ArrestTail:
    """Fit the power-law tail of the arrests among ``lapses`` and decide clogged / flowing.

    Parameters
    ----------
    lapses : 1-D finite lapses >= 0 between consecutive passages (all of them: the arrests are
        taken from them here); zeros (simultaneous passages) are never arrests.
    t_clog : the clog threshold (> 0, the lapses' unit): arrests are the lapses >= t_clog.
    t_min : lower end of the tail, >= t_clog; ``None`` (default): chosen among the arrests by the
        KS rule, and chosen again in every bootstrap and goodness-of-fit replicate.
    min_tail : fewest arrests in the tail (>= 2); fewer arrests than this is a ``ValueError``.
    n_bootstrap : replicates of the bootstrap interval (>= 0; 0: the exact interval given t_min
        is the verdict's).
    n_gof : replicates of the CSN goodness-of-fit p (>= 0; 0 skips it; CSN: 2500 for p +- 0.01).
    compare : likelihood-ratio tests against :data:`ALTERNATIVES` on the tail.
    t_clog_values : thresholds of the sensitivity table (each > 0); default
        ``t_clog * T_CLOG_FACTORS``; ``()`` skips it. Each row is the same fit (bootstrap
        included, no goodness of fit or comparisons).
    n_bootstrap_sensitivity : bootstrap replicates of each other row of that table (>= 0); default
        ``min(n_bootstrap, 100)`` (a check of the threshold, at a third of the main interval's cost
        or less for a long record).
    seed : None, int >= 0, SeedSequence or Generator; the bootstrap, the goodness of fit and each
        sensitivity row draw from their own spawned stream.
    confidence_level : level of the intervals, in (0, 1).
    t_min_grid : candidate rule (:data:`T_MIN_GRID`; 0: every arrest is a candidate).
    progress : optional ``progress(fraction, message)``, called between chunks of work.

    Returns
    -------
    ArrestTail

    Raises
    ------
    ValueError : bad arguments, or fewer than ``min_tail`` arrests (or no t_min candidate).
    """
    x = _as_lapses(lapses)
    tc = as_positive_float(t_clog, "t_clog")
    min_tail = as_count(min_tail, "min_tail", lo=2)
    n_bootstrap = as_count(n_bootstrap, "n_bootstrap", lo=0)
    n_gof = as_count(n_gof, "n_gof", lo=0)
    n_sens = (min(n_bootstrap, SENSITIVITY_BOOTSTRAP) if n_bootstrap_sensitivity is None else
              as_count(n_bootstrap_sensitivity, "n_bootstrap_sensitivity", lo=0))
    grid = as_count(t_min_grid, "t_min_grid", lo=0)
    level = as_probability(confidence_level, "confidence_level")
    if t_min is not None:
        t_min = as_positive_float(t_min, "t_min")
        if t_min < tc:
            raise ValueError(f"t_min must be >= t_clog={tc:g} (the tail is made of arrests), got {t_min:g}")
    if t_clog_values is None:
        t_clog_values = tuple(tc * f for f in T_CLOG_FACTORS)
    tcv = as_1d_finite(np.asarray(t_clog_values, dtype=float), "t_clog_values") if len(t_clog_values) else np.zeros(0)
    if np.any(tcv <= 0):
        raise ValueError(f"t_clog_values must all be > 0, got minimum {tcv.min():g}")
    ss = _seed_sequence(seed)
    s_boot, s_gof, *s_sens = ss.spawn(2 + tcv.size)
    report = progress or (lambda f, m="": None)
    extra = [v for v in np.sort(tcv) if v != tc]
    # work units for the progress fraction: bootstrap and gof replicates, sensitivity rows
    units = n_bootstrap + n_gof + len(extra) * max(n_sens, 1)
    done = [0]

    def tick(k: int, msg: str):
        done[0] += k
        report(min(1.0, done[0] / max(units, 1)), msg)

    main = _fit(x, tc, t_min, min_tail, n_bootstrap, n_gof, level, grid, s_boot, s_gof, tick)
    comparisons = ()
    if compare:
        tail = main["tail"]
        comparisons = tuple(compare_tail(tail, main["t_min"], main["alpha"], alt) for alt in ALTERNATIVES)
    sens = []
    for v, sq in zip(np.sort(tcv), s_sens):
        if v == tc:
            sens.append(ThresholdFit(t_clog=tc, n_arrests=main["n_arrests"], t_min=main["t_min"],
                                     n_tail=main["n_tail"], alpha=main["alpha"], ci=main["ci"],
                                     ci_kind=main["ci_kind"], verdict=main["verdict"], n_bootstrap=n_bootstrap))
            continue
        tm = t_min if (t_min is not None and t_min >= v) else None
        try:
            r = _fit(x, float(v), tm, min_tail, n_sens, 0, level, grid, sq, None, tick)
            sens.append(ThresholdFit(t_clog=float(v), n_arrests=r["n_arrests"], t_min=r["t_min"], n_tail=r["n_tail"],
                                     alpha=r["alpha"], ci=r["ci"], ci_kind=r["ci_kind"], verdict=r["verdict"],
                                     n_bootstrap=n_sens))
        except ValueError:
            tick(max(n_sens, 1), "sensitivity")
            sens.append(ThresholdFit(t_clog=float(v), n_arrests=int(np.count_nonzero(x >= v)), t_min=math.nan,
                                     n_tail=0, alpha=math.nan, ci=(math.nan, math.nan), ci_kind="none",
                                     verdict="too few arrests", n_bootstrap=0))
    report(1.0, "arrest tail fitted")
    return ArrestTail(alpha=main["alpha"], se=main["se"], ci=main["ci"], ci_kind=main["ci_kind"],
                      ci_exact=main["ci_exact"], t_clog=tc, t_min=main["t_min"], t_min_chosen=t_min is None,
                      n=int(np.count_nonzero(x > 0)), n_arrests=main["n_arrests"], n_tail=main["n_tail"],
                      ks=main["ks"], p_flowing=main["p_flowing"], gof_p_value=main["gof_p"], n_gof=n_gof,
                      clogged=main["clogged"], verdict=main["verdict"], comparisons=comparisons,
                      sensitivity=tuple(sens), n_bootstrap=n_bootstrap, n_bootstrap_fitted=main["n_boot_ok"],
                      min_tail=min_tail, t_min_grid=grid, confidence_level=level)


def _fit(x, tc, t_min, min_tail, n_bootstrap, n_gof, level, grid, s_boot, s_gof, tick) -> dict:
    arrests = x[x >= tc]
    if arrests.size < min_tail:
        raise ValueError(f"lapses: {arrests.size} arrest(s) (lapses >= t_clog={tc:g}); need at least "
                         f"min_tail={min_tail}")
    sd = _Sorted(arrests)
    if t_min is None:
        t0 = time.perf_counter()
        k, alpha, ks = _scan(sd, min_tail, grid)
        scan_s = time.perf_counter() - t0
        if k < 0 or not math.isfinite(alpha):
            raise ValueError(f"lapses: no t_min >= t_clog={tc:g} leaves at least min_tail={min_tail} arrests "
                             "that are not all equal")
        t0v, m = float(sd.v[k]), int(sd.N[k])
    else:
        t0 = time.perf_counter()
        alpha, ks, m = _fit_given(sd, t_min)
        scan_s = time.perf_counter() - t0
        t0v, k = float(t_min), int(np.searchsorted(sd.v, t_min, side="left"))
        if m < min_tail:
            raise ValueError(f"lapses: {m} arrest(s) >= t_min={t_min:g}; need at least min_tail={min_tail}")
        if not math.isfinite(alpha):
            raise ValueError(f"lapses: every arrest >= t_min={t_min:g} equals it; the exponent is undefined")
    tail = arrests[arrests >= t0v]
    sum_log = float(np.log(tail / t0v).sum())
    a_lvl = 1.0 - level
    ci_exact = (1.0 + float(stats.chi2.ppf(a_lvl / 2, 2 * m)) / (2 * sum_log),
                1.0 + float(stats.chi2.ppf(1 - a_lvl / 2, 2 * m)) / (2 * sum_log))
    # at alpha = 2, 2 sum(log(t/t_min)) ~ chi^2_{2m}; large sums mean heavy tails (alpha <= 2)
    p_flowing = float(stats.chi2.sf(2.0 * sum_log, 2 * m))
    boots = _bootstrap(sd, t0v if t_min is not None else None, min_tail, grid, n_bootstrap,
                       np.random.default_rng(s_boot), scan_s + sd.n * 2e-8, tick, k_hint=k if t_min is None else -1)
    ok = boots[np.isfinite(boots)]
    if n_bootstrap > 0 and ok.size:
        ci = (float(np.quantile(ok, a_lvl / 2)), float(np.quantile(ok, 1 - a_lvl / 2)))
        kind = "bootstrap"
    else:
        ci, kind = ci_exact, "exact"
    gof_p = math.nan
    if n_gof > 0:
        gof_p = _gof(sd, k, t0v, alpha, ks, chosen=t_min is None, min_tail=min_tail, grid=grid, n_gof=n_gof,
                     rng=np.random.default_rng(s_gof), per_row_s=scan_s + sd.n * 3e-8, tick=tick)
    clogged, verdict = verdict_of(ci)
    return dict(alpha=float(alpha), se=float((alpha - 1) / math.sqrt(m)), ci=ci, ci_kind=kind, ci_exact=ci_exact,
                t_min=t0v, n_arrests=int(arrests.size), n_tail=m, ks=float(ks), p_flowing=p_flowing, gof_p=gof_p,
                clogged=clogged, verdict=verdict, n_boot_ok=int(ok.size), tail=tail)


def _seeds(rng: np.random.Generator, k: int) -> np.ndarray:
    """One 32-bit seed per replicate for the kernels' per-thread generators."""
    return rng.integers(0, 2**32, size=k, dtype=np.uint64).astype(np.int64)


def _in_chunks(total: int, per_row_s: float, run, tick, msg: str) -> np.ndarray:
    """``run(i0, i1, threaded)`` over replicate ranges sized so that each compiled call takes ~_CHUNK_S.

    The first chunk runs on one thread; the rest go to the threaded kernel only when the remaining
    work, timed on that chunk, exceeds :data:`_THREADED_S` of one core: a small job (every one of the
    main job's) never compiles the threaded kernels nor starts their thread pool, nor competes with
    the job's own worker processes for the cores. Every replicate draws from its own seed, so the
    split changes no number (tests/test_arrest_tail.py)."""
    from numba import get_num_threads

    out = []
    rows = _timed_rows(total, per_row_s, 1)
    b = 0
    threaded = False
    while b < total:
        r = min(rows, total - b)
        t0 = time.perf_counter()
        out.append(run(b, b + r, threaded))
        b += r
        threads = get_num_threads() if threaded else 1
        per_row = (time.perf_counter() - t0) / r * threads  # one thread's time per replicate
        threaded = threaded or (get_num_threads() > 1 and per_row * (total - b) > _THREADED_S)
        rows = _timed_rows(total, per_row, get_num_threads() if threaded else 1)
        tick(r, msg)
    return np.concatenate(out) if out else np.zeros(0)


def _bootstrap(sd: _Sorted, t_fixed: float | None, min_tail: int, grid: int, n_boot: int,
               rng: np.random.Generator, per_row_s: float, tick, k_hint: int = -1) -> np.ndarray:
    """alpha of ``n_boot`` resamples of the arrests (NaN where a resample has no tail); t_min
    re-chosen in each unless ``t_fixed``."""
    if n_boot == 0:
        return np.zeros(0)
    seeds = _seeds(rng, n_boot)
    logv, pos2idx, k = sd.logv, sd.pos2idx, -1
    if t_fixed is not None:
        k = int(np.searchsorted(sd.v, t_fixed, side="left"))
        if k == sd.v.size or sd.v[k] != t_fixed:  # t_min is no observation: a value of count 0
            logv = np.insert(sd.logv, k, math.log(t_fixed))
            pos2idx = pos2idx + (pos2idx >= k)

    def run(i0, i1, threaded):
        kernel = tail_bootstrap_rows if threaded else tail_bootstrap_serial
        return kernel(logv, pos2idx, seeds[i0:i1], min_tail, grid, k, k_hint)

    return _in_chunks(n_boot, per_row_s, run, tick, "bootstrap of alpha (t_min re-chosen)" if k < 0 else "bootstrap")


def _gof(sd: _Sorted, k: int, t_min: float, alpha: float, ks: float, *, chosen: bool, min_tail: int, grid: int,
         n_gof: int, rng: np.random.Generator, per_row_s: float, tick) -> float:
    """CSN semiparametric bootstrap: p = (1 + #{D* >= D}) / (n_gof + 1)."""
    seeds = _seeds(rng, n_gof)
    k_body = int(np.searchsorted(sd.v, t_min, side="left"))
    n_body = int(sd.n - sd.N[k_body])
    logv_body = np.ascontiguousarray(sd.logv[:k_body])
    pos_body = np.ascontiguousarray(sd.pos2idx[:n_body])

    def run(i0, i1, threaded):
        kernel = tail_gof_rows if threaded else tail_gof_serial
        return kernel(logv_body, pos_body, sd.n, sd.n - n_body, math.log(t_min), alpha - 1.0, seeds[i0:i1],
                      min_tail, grid, chosen, k_body)

    d = _in_chunks(n_gof, per_row_s, run, tick, "goodness of fit (CSN bootstrap)")
    # a replicate without a tail counts as D* >= D: conservative
    return (1 + int(np.sum(~(d < ks * (1 - 1e-12))))) / (n_gof + 1)


# --------------------------------------------------------------------------------------------
# Likelihood ratios on the tail
# --------------------------------------------------------------------------------------------

def log_expint(alpha: float, z: float) -> float:
    """log E_alpha(z) = log int_1^inf x^-alpha e^(-z x) dx for real alpha, z >= 0 (inf if divergent).

    With x = e^s: E_alpha(z) = e^-z int_0^inf exp(-z (e^s - 1) - (alpha - 1) s) ds, an integrand
    that is smooth on the s scale: exponential in s up to s_c = log(1 + 1/z), then cut off
    super-exponentially. Adaptive quadrature on [0, s_c] and [s_c, s_end] (the integrand is below
    e^-745 beyond s_end). E_alpha(0) = 1 / (alpha - 1) for alpha > 1.
    """
    if z < 0 or not math.isfinite(z):
        return math.inf
    if z == 0.0:
        return -math.log(alpha - 1.0) if alpha > 1.0 else math.inf
    b = alpha - 1.0

    def f(s):
        return math.exp(-z * math.expm1(s) - b * s)

    s_c = math.log1p(1.0 / z)
    s_end = math.log1p(800.0 / z) + 1.0
    lo, _ = integrate.quad(f, 0.0, s_c, epsabs=0.0, epsrel=1e-12, limit=200)
    hi, _ = integrate.quad(f, s_c, s_end, epsabs=0.0, epsrel=1e-12, limit=200)
    return -z + math.log(lo + hi)


def _loglik_pl(t, t_min, alpha):
    return math.log((alpha - 1.0) / t_min) - alpha * np.log(t / t_min)


def _profile_min(f, inner: tuple[float, float], outer: tuple[float, float]):
    """Minimum of f(x, y) over a box by nested bounded Brent searches (f convex in x for fixed y,
    and its profile min_x f unimodal in y): (x, y, f)."""
    memo = {}

    def prof(y):
        r = optimize.minimize_scalar(lambda x: f(x, y), bounds=inner, method="bounded",
                                     options={"xatol": 1e-11, "maxiter": 500})
        memo[y] = float(r.x)
        return float(r.fun)

    r = optimize.minimize_scalar(prof, bounds=outer, method="bounded", options={"xatol": 1e-9, "maxiter": 500})
    y = float(r.x)
    x = memo[y] if y in memo else (prof(y), memo[y])[1]
    return x, y, float(f(x, y))


def _log_trunc_normal_norm(e1: float, e2: float) -> float:
    """A = log int_0^inf exp(e1 w - e2 w^2) dw for e2 > 0, stable for e1 << 0 (the power-law
    limit, A -> -log(-e1)) through the scaled complementary error function."""
    s = math.sqrt(e2)
    x = -e1 / (2.0 * s)
    base = 0.5 * math.log(math.pi / (4.0 * e2))
    if x > 0:
        return base + math.log(special.erfcx(x))
    return base + x * x + math.log(special.erfc(x))


def _fit_lognormal(t: np.ndarray, t_min: float):
    """MLE of the lognormal truncated to t >= t_min. In w = log(t / t_min) it is a normal truncated
    to w >= 0, an exponential family with natural parameters (e1, e2) = (mu_w / s^2, 1 / (2 s^2)):
    the likelihood is concave in them, and e2 -> 0 is the power law (rate -e1). Searched with e2
    on a log scale over [1e-16, 1e8] / w_scale^2; at the lower end the lognormal has become the
    power law (``at_bound``)."""
    w = np.log(t / t_min)
    n, s1, s2 = t.size, float(w.sum()), float((w * w).sum())
    scale = max(float(w.mean()), 1e-12)

    def nll(e1, log_e2):  # per value, without the Jacobian sum(log t) (the same in both laws)
        e2 = math.exp(log_e2)
        v = -e1 * s1 / n + e2 * s2 / n + _log_trunc_normal_norm(e1, e2)
        return v if math.isfinite(v) else 1e300

    outer = (math.log(1e-16 / scale**2), math.log(1e8 / scale**2))
    inner = (-1e4 / scale, 1e4 / scale)
    e1, le2, _ = _profile_min(nll, inner, outer)
    e2 = math.exp(le2)
    at = le2 <= outer[0] + 1e-6 * abs(outer[0]) or le2 >= outer[1] - 1e-6 * abs(outer[1]) or \
        e1 <= inner[0] * (1 - 1e-9) or e1 >= inner[1] * (1 - 1e-9)
    sig2 = 1.0 / (2.0 * e2)
    mu = math.log(t_min) + e1 * sig2
    ll = e1 * w - e2 * w * w - _log_trunc_normal_norm(e1, e2) - np.log(t)
    return {"mu": float(mu), "sigma": float(math.sqrt(sig2))}, ll, bool(at)


def _fit_truncated_power_law(t: np.ndarray, t_min: float, alpha_pl: float):
    """MLE of p(t) = t^-a e^(-lambda t) / Z on t >= t_min, an exponential family in (log t, t):
    concave in (a, lambda), lambda >= 0, lambda = 0 the power law. Profile search with
    Lambda = lambda t_min on a log scale over [1e-14, 1e3]; never worse than the nested power law."""
    n = t.size
    a1 = float(np.log(t / t_min).sum()) / n
    b1 = float((t / t_min).sum()) / n

    def nll(a, log_lam):  # per value, without the constant log t_min
        lam = math.exp(log_lam)
        v = a * a1 + lam * b1 + log_expint(a, lam)
        return v if math.isfinite(v) else 1e300

    outer = (math.log(1e-14), math.log(1e3))
    a, llam, f = _profile_min(nll, (-10.0, 20.0), outer)
    lam = math.exp(llam)
    f_pl = alpha_pl * a1 - math.log(alpha_pl - 1.0)
    if not f < f_pl:
        a, lam = alpha_pl, 0.0
    at = lam >= 1e3 * (1 - 1e-6) or a <= -10.0 + 1e-6 or a >= 20.0 - 1e-6
    ll = -a * np.log(t / t_min) - lam * t / t_min - math.log(t_min) - log_expint(a, lam)
    return {"alpha": float(a), "lambda": float(lam / t_min)}, ll, bool(at)


def compare_tail(tail, t_min: float, alpha: float, alternative: str) -> TailComparison:
    """Likelihood ratio of the power law (exponent ``alpha`` above ``t_min``) against
    ``alternative`` (one of :data:`ALTERNATIVES`) on the tail values ``tail`` (all >= t_min).

    Continuous laws truncated to t >= t_min: lognormal (mu, sigma of log t), truncated power law
    t^-a e^(-lambda t) (nested, lambda >= 0), exponential e^(-lambda (t - t_min)).
    """
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    t = np.asarray(tail, dtype=float)
    t_min = as_positive_float(t_min, "t_min")
    if t.size < 2 or np.any(t < t_min):
        raise ValueError(f"tail must hold at least 2 values, all >= t_min={t_min:g}")
    ll_pl = _loglik_pl(t, t_min, alpha)
    nested = alternative == "truncated_power_law"
    if alternative == "lognormal":
        params, ll_alt, at = _fit_lognormal(t, t_min)
    elif alternative == "truncated_power_law":
        params, ll_alt, at = _fit_truncated_power_law(t, t_min, alpha)
    else:
        excess = float(t.mean() - t_min)
        lam = 1.0 / excess if excess > 0 else math.inf
        params, at = {"lambda": lam}, not math.isfinite(lam)
        ll_alt = math.log(lam) - lam * (t - t_min) if math.isfinite(lam) else np.full(t.size, -np.inf)
    d = ll_pl - ll_alt
    if nested and params["lambda"] == 0.0:
        d = np.zeros_like(d)  # the alternative is the power law itself: only rounding would remain
    n = t.size
    r = float(d.sum())
    sigma = float(d.std())
    z = r / (math.sqrt(n) * sigma) if sigma > 0 else 0.0
    if nested:
        g = max(-2.0 * r, 0.0)  # the alternative contains the power law: R <= 0 up to rounding
        p = 1.0 if g <= 0 else float(0.5 * stats.chi2.sf(g, 1))
    else:
        p = float(special.erfc(abs(z) / math.sqrt(2.0))) if sigma > 0 else 1.0
    return TailComparison(alternative=alternative, log_likelihood_ratio=r, normalized_ratio=float(z), p_value=p,
                          nested=nested, params=params, at_bound=bool(at), n=int(n))
