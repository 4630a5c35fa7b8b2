"""Granular flow from escape events: block flow rates, the Beverloo law, clogging statistics.

Analyses of hopper records (units d = g = 1, time sqrt(d/g)); the hopper section
(:mod:`comparison.studies.hopper`) runs the simulations and hands these their events:

- :func:`block_rates` / :func:`block_se` -- flow rates in blocks of :data:`BLOCK` time units
  (longer than the flow's correlation time) and the standard error of their mean;
- :func:`beverloo_fit` -- the 2D Beverloo law W = C (D - k d)^a with the exponent a free
  (a = 3/2 expected: Beverloo et al. 1961; Mankoc et al., Granular Matter 9, 407 (2007)), errors
  from the block means and a bootstrap over blocks;
- :func:`run_avalanches` / :func:`avalanche_table` / :func:`mean_size_fit` / :func:`clogging_width`
  -- avalanche sizes between clogs, ln<s> against D^2 (Thomas & Durian, PRL 114, 178001 (2015): no
  sharp critical D) and where <s> reaches :data:`S_STAR`;
- :func:`choose_case_t_clog` / :func:`t_clog_sensitivity` / :func:`t_clog_table` -- the clog
  threshold chosen from the data and what other thresholds change;
- :func:`lapse_table` / :func:`ccdf_table` -- the tail of the time lapses between exits (Zuriguel et al., Sci. Rep. 4,
  7324 (2014): alpha <= 2 = clogging);
- :func:`acceptable_settings` -- the solver settings within the accuracy tolerances;
- :func:`w_ratio_table` / :func:`beverloo_difference` / :func:`clogging_width_table` -- two engines
  (pymunk and LAMMPS) against each other on the same scenes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence
import numpy as np
import pandas as pd
from scipy import optimize
from scipy import stats as sstats


#: Block length (time units sqrt(d/g)) of the flow-rate block means.
BLOCK = 5.0


#: Mean avalanche size that defines the clogging width D* (with and without friction).
S_STAR = 10.0


def block_rates(exit_times, *, t_start: float, t_end: float, block: float = BLOCK) -> np.ndarray:
    """Flow rates (exits per time unit) in consecutive blocks of length ``block`` in [t_start, t_end)."""
    t = np.asarray(exit_times, float)
    nb = int(math.floor((t_end - t_start) / block + 1e-9))
    if nb < 1:
        raise ValueError(f"t_end - t_start = {t_end - t_start:g} is shorter than one block ({block:g})")
    edges = t_start + block * np.arange(nb + 1)
    return np.histogram(t, bins=edges)[0] / block


def block_se(b: np.ndarray) -> float:
    """Standard error of the mean of block rates: sd / sqrt(n_blocks), the sd floored at half an exit
    per block (the counts' resolution), so equal block counts or a single block give no zero error."""
    b = np.asarray(b, float)
    sd = float(b.std(ddof=1)) if b.size > 1 else 0.0
    return max(sd, 0.5 / BLOCK) / math.sqrt(b.size)


@dataclass(frozen=True)
class BeverlooFit:
    """2D Beverloo law W = C (D - k)^a (lengths in d, W in grains per sqrt(d/g)) fitted by weighted
    nonlinear least squares.

    C, k, a : estimates; se : their standard errors from the covariance (scaled by sqrt(chi2/dof)
    when that exceeds 1, i.e. when the law misfits beyond the statistical errors); ci : 95 %
    percentile bootstrap intervals (blocks resampled within each D, refit), ``None`` without
    bootstrap; chi2, dof, p_value : goodness of fit with the block-mean errors; rms : rms residual;
    a_fixed : the exponent held fixed (``None`` if free); n_boot : bootstrap refits that converged.
    """

    C: float
    k: float
    a: float
    se: dict
    ci: dict | None
    chi2: float
    dof: int
    p_value: float
    rms: float
    a_fixed: float | None
    n_boot: int

    def __call__(self, D) -> np.ndarray:
        return self.C * np.clip(np.asarray(D, float) - self.k, 0.0, None) ** self.a


def _fit_once(D, W, sig, a_fixed, p0):
    if a_fixed is None:
        f = lambda x, C, k, a: C * np.clip(x - k, 1e-9, None) ** a  # noqa: E731
        lo, hi = [0.0, -5.0, 0.3], [np.inf, float(D.min()) - 1e-3, 4.0]
        start = p0
    else:
        f = lambda x, C, k: C * np.clip(x - k, 1e-9, None) ** a_fixed  # noqa: E731
        lo, hi = [0.0, -5.0], [np.inf, float(D.min()) - 1e-3]
        start = p0[:2]
    popt, pcov = optimize.curve_fit(f, D, W, p0=start, sigma=sig, absolute_sigma=True, bounds=(lo, hi),
                                    maxfev=20000)
    return popt, pcov, f


def beverloo_fit(D, W, W_se, *, a_fixed: float | None = None, blocks: Sequence[np.ndarray] | None = None,
                 n_boot: int = 0, seed=None) -> BeverlooFit:
    """Fit W = C (D - k)^a to flow rates ``W`` (+- ``W_se``) at orifice widths ``D``.

    ``blocks`` (one array of block rates per D, as from :func:`block_rates`) enable a bootstrap of
    ``n_boot`` refits, each from block means resampled with replacement within every D.
    """
    D = np.asarray(D, float)
    W = np.asarray(W, float)
    sig = np.asarray(W_se, float)
    npar = 3 if a_fixed is None else 2
    if D.size != W.size or D.size != sig.size or D.size < npar + 1:
        raise ValueError(f"D, W, W_se: need equal lengths >= {npar + 1}, got {D.size}, {W.size}, {sig.size}")
    if np.any(~np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError("W_se: every standard error must be finite and > 0")
    # start: a = 3/2, linear fit of W^(2/3) against D
    slope, icpt = np.polyfit(D, np.clip(W, 1e-12, None) ** (2 / 3), 1)
    p0 = [max(slope, 1e-3) ** 1.5, float(np.clip(-icpt / slope, -4.0, D.min() - 0.1)), 1.5]
    popt, pcov, f = _fit_once(D, W, sig, a_fixed, p0)
    res = W - f(D, *popt)
    chi2 = float(np.sum((res / sig) ** 2))
    dof = D.size - npar
    scale = math.sqrt(max(chi2 / dof, 1.0))
    perr = np.sqrt(np.diag(pcov)) * scale
    names = ["C", "k", "a"][:npar]
    ci = None
    nb_ok = 0
    if blocks is not None and n_boot > 0:
        rng = np.random.default_rng(seed)
        boots = []
        for _ in range(n_boot):
            Wb = np.array([rng.choice(b, b.size).mean() for b in blocks])
            try:
                pb_, _, _ = _fit_once(D, Wb, sig, a_fixed, popt if npar == 3 else list(popt) + [a_fixed])
                boots.append(pb_)
            except (RuntimeError, ValueError):
                continue
        if boots:
            arr = np.array(boots)
            nb_ok = len(arr)
            ci = {nm: (float(np.quantile(arr[:, j], 0.025)), float(np.quantile(arr[:, j], 0.975)))
                  for j, nm in enumerate(names)}
    a = float(popt[2]) if npar == 3 else float(a_fixed)
    return BeverlooFit(C=float(popt[0]), k=float(popt[1]), a=a, se=dict(zip(names, map(float, perr))), ci=ci,
                       chi2=chi2, dof=dof, p_value=float(sstats.chi2.sf(chi2, dof)),
                       rms=float(np.sqrt(np.mean(res ** 2))), a_fixed=a_fixed, n_boot=nb_ok)


def flow_summary_table(runs: pd.DataFrame, blocks: dict) -> pd.DataFrame:
    """Per group: W (mean of all block rates), W_se (sd of block means / sqrt(n_blocks), the sd floored
    at half an exit per block), runs, blocks."""
    rows = []
    for key, g in runs.groupby("group", sort=False):
        b = blocks[key]
        rows.append(dict(group=key, W=float(b.mean()), W_se=block_se(b),
                         replicate_sd=float(g.W.std(ddof=1)) if len(g) > 1 else math.nan,
                         runs=len(g), blocks=int(b.size), exits=int(g.exits.sum()),
                         wall_s=float(g.wall_s.sum())))
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class MeanSizeFit:
    """ln<s> = b + c D^2 (Thomas & Durian 2015, 2D) by weighted least squares.

    b, c : intercept and slope; se_b, se_c, cov_bc : their (co)variance from the errors of
    ln<s> (scaled by sqrt(chi2/dof) when that exceeds 1); ci_c : 95 % interval of c (t with dof
    degrees of freedom if scaled, else normal); chi2, dof, p_value : goodness of the straight line
    in D^2 (dof 0: no test); n_points.
    """

    b: float
    c: float
    se_b: float
    se_c: float
    cov_bc: float
    ci_c: tuple[float, float]
    chi2: float
    dof: int
    p_value: float
    n_points: int

    def __call__(self, D) -> np.ndarray:
        return np.exp(self.b + self.c * np.asarray(D, float) ** 2)


def mean_size_fit(D, mean_size, se_log) -> MeanSizeFit:
    """Weighted straight-line fit of ln<s> against D^2; ``se_log`` = standard error of ln<s>
    (for n avalanches of standard deviation sd: sd / (<s> sqrt(n)))."""
    D = np.asarray(D, float)
    y = np.log(np.asarray(mean_size, float))
    s = np.asarray(se_log, float)
    if D.size < 2 or D.size != y.size or D.size != s.size:
        raise ValueError(f"D, mean_size, se_log: need equal lengths >= 2, got {D.size}, {y.size}, {s.size}")
    if np.any(~np.isfinite(s)) or np.any(s <= 0) or np.any(~np.isfinite(y)):
        raise ValueError("mean_size must be > 0 and se_log finite and > 0")
    X = np.column_stack([np.ones_like(D), D ** 2])
    w = 1.0 / s ** 2
    A = X.T @ (X * w[:, None])
    cov = np.linalg.inv(A)
    beta = cov @ (X.T @ (w * y))
    res = y - X @ beta
    chi2 = float(np.sum(w * res ** 2))
    dof = D.size - 2
    scaled = dof > 0 and chi2 / dof > 1
    if scaled:
        cov = cov * chi2 / dof
    se_c = math.sqrt(cov[1, 1])
    q = sstats.t.ppf(0.975, dof) if scaled else sstats.norm.ppf(0.975)
    return MeanSizeFit(b=float(beta[0]), c=float(beta[1]), se_b=math.sqrt(cov[0, 0]), se_c=se_c,
                       cov_bc=float(cov[0, 1]), ci_c=(float(beta[1] - q * se_c), float(beta[1] + q * se_c)),
                       chi2=chi2, dof=dof, p_value=float(sstats.chi2.sf(chi2, dof)) if dof > 0 else math.nan,
                       n_points=int(D.size))


def clogging_width(fit: MeanSizeFit, s_star: float = S_STAR, *, n_draws: int = 4000, seed=0):
    """Width D* where the fitted <s>(D) reaches ``s_star``: sqrt((ln s* - b)/c).

    Returns ``(D*, (lo, hi))`` with a 95 % interval from normal draws of (b, c) with the fit's
    covariance; NaN when c <= 0 (no growth of <s> with D)."""
    if not fit.c > 0:
        return math.nan, (math.nan, math.nan)
    d0 = math.sqrt(max((math.log(s_star) - fit.b) / fit.c, 0.0))
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal([fit.b, fit.c], [[fit.se_b ** 2, fit.cov_bc], [fit.cov_bc, fit.se_c ** 2]],
                                    n_draws)
    ok = draws[:, 1] > 0
    v = (math.log(s_star) - draws[ok, 0]) / draws[ok, 1]
    dd = np.sqrt(np.clip(v, 0.0, None))
    return d0, (float(np.quantile(dd, 0.025)), float(np.quantile(dd, 0.975)))


def run_avalanches(exit_times: np.ndarray, *, t_clog: float, t_start: float, t_end: float) -> np.ndarray:
    """Uncensored avalanche sizes of one run (exits between two lapses > t_clog)."""
    from comparison.stats.avalanches import avalanche_sizes

    if exit_times.size < 2:
        return np.zeros(0, np.int64)
    av = avalanche_sizes(event_times=exit_times, t_clog=t_clog, t_start=t_start, t_end=t_end)
    return av["size"].to_numpy(np.int64)


def avalanche_table(sizes: pd.DataFrame) -> pd.DataFrame:
    """Per (friction, D): avalanches, <s> with its standard error and se of ln<s>.

    ``sizes`` has columns ``friction``, ``D``, ``run``, ``size``. Output columns: ``friction``,
    ``D``, ``n_avalanches``, ``mean_size``, ``sd_size``, ``se_mean``, ``se_log``, ``max_size``.
    """
    rows = []
    for (mu, D), g in sizes.groupby(["friction", "D"], sort=True):
        s = g["size"].to_numpy(float)
        n = s.size
        m = float(s.mean()) if n else math.nan
        sd = float(s.std(ddof=1)) if n > 1 else math.nan
        rows.append(dict(friction=mu, D=D, n_avalanches=n, mean_size=m, sd_size=sd,
                         se_mean=sd / math.sqrt(n) if n > 1 else math.nan,
                         se_log=sd / (m * math.sqrt(n)) if n > 1 and m > 0 else math.nan,
                         max_size=int(s.max()) if n else 0))
    return pd.DataFrame(rows)


def lapse_table(lapses: dict, *, t_clog: dict | None = None, min_tail: int = 20, n_bootstrap: int = 0,
                seed=None) -> pd.DataFrame:
    """Power-law tail of the arrests among the exit time lapses per case
    (``comparison.stats.arrests.arrest_tail``: lapses >= t_clog only, t_min >= t_clog by KS).

    ``lapses``: name -> 1-D array; ``t_clog``: name -> clog threshold (a case not in it takes
    ``choose_t_clog`` of its own lapses). Columns: ``case``, ``n`` (positive lapses), ``t_clog``,
    ``n_arrests``, ``t_min``, ``n_tail``, ``alpha``, ``ci_lo``, ``ci_hi`` (bootstrap if
    ``n_bootstrap``, else exact), ``p_flowing``, ``verdict``, ``mean_lapse``, ``max_lapse``.
    """
    from comparison.stats.arrests import arrest_tail
    from comparison.stats.avalanches import choose_t_clog

    rows = []
    for j, (name, x) in enumerate(lapses.items()):
        x = np.asarray(x, float)
        tc = (t_clog or {}).get(name)
        base = dict(case=name, n=int((x > 0).sum()), mean_lapse=float(x.mean()) if x.size else math.nan,
                    max_lapse=float(x.max()) if x.size else math.nan)
        try:
            tc = float(tc) if tc is not None and math.isfinite(tc) else choose_t_clog(x).t_clog
            te = arrest_tail(x, t_clog=tc, min_tail=min_tail, n_bootstrap=n_bootstrap, compare=False,
                             t_clog_values=(), seed=np.random.SeedSequence(0 if seed is None else seed, spawn_key=(j,)))
            rows.append(dict(base, t_clog=tc, n_arrests=te.n_arrests, t_min=te.t_min, n_tail=te.n_tail,
                             alpha=te.alpha, ci_lo=te.ci[0], ci_hi=te.ci[1], p_flowing=te.p_flowing,
                             verdict=te.verdict))
        except ValueError as e:
            rows.append(dict(base, t_clog=tc if tc is not None else math.nan,
                             n_arrests=int((x >= tc).sum()) if tc is not None else 0, t_min=math.nan, n_tail=0,
                             alpha=math.nan, ci_lo=math.nan, ci_hi=math.nan, p_flowing=math.nan,
                             verdict=f"no fit ({e})"))
    return pd.DataFrame(rows)


def choose_case_t_clog(runs: Sequence[tuple]):
    """Data-chosen clog threshold of one case: :func:`comparison.stats.avalanches.choose_t_clog` on the
    pooled lapses of its runs (``runs``: (exit times after the transient, protocol t_clog, t_end)),
    capped at the protocol's own stop detector (lapses above it are lengthened by the kicks). Returns
    a :class:`~comparison.stats.avalanches.TClogChoice`, or None when fewer than 10 positive lapses
    exist (then the protocol's t_clog is used)."""
    from comparison.stats.avalanches import choose_t_clog

    lap = np.concatenate([np.diff(t) for t, _, _ in runs]) if runs else np.zeros(0)
    if np.count_nonzero(lap > 0) < 10:
        return None
    return choose_t_clog(lap, t_max=float(runs[0][1]))


#: Columns of the t_clog choice table of :func:`clogging_data`.
T_CLOG_CHOICE_COLUMNS = ("friction", "D", "t_clog", "method", "clear_gap", "gap_lo", "gap_hi", "valley_ratio",
                         "quantile", "n_lapses", "n_above", "protocol_t_clog", "capped")


def t_clog_choice_row(key, ch, protocol: float) -> dict:
    mu, D = key
    if ch is None:
        return dict(friction=mu, D=D, t_clog=protocol, method="protocol (too few lapses)", clear_gap=False,
                    gap_lo=math.nan, gap_hi=math.nan, valley_ratio=math.nan, quantile=math.nan, n_lapses=0,
                    n_above=0, protocol_t_clog=protocol, capped=False)
    return dict(friction=mu, D=D, t_clog=ch.t_clog, method=ch.method, clear_gap=ch.clear_gap, gap_lo=ch.gap[0],
                gap_hi=ch.gap[1], valley_ratio=ch.valley_ratio, quantile=ch.quantile, n_lapses=ch.n_lapses,
                n_above=ch.n_above, protocol_t_clog=protocol, capped=ch.capped)


#: Factors of the data-chosen t_clog in the sensitivity columns beside every avalanche result.
T_CLOG_FACTORS = (0.5, 2.0)


def t_clog_sensitivity(times: dict, choices: pd.DataFrame, *, t_start: float,
                       factors: Sequence[float] = T_CLOG_FACTORS) -> pd.DataFrame:
    """Mean avalanche size of every case at the chosen t_clog, at ``factors`` x it, and at the
    protocol's t_clog. Columns: ``friction``, ``D``, ``rule`` ('chosen', 'x0.5', 'x2', 'protocol'),
    ``t_clog``, ``n_avalanches``, ``mean_size``."""
    rows = []
    for c in choices.itertuples():
        runs = times[(c.friction, c.D)]
        rules = [("chosen", c.t_clog)] + [(f"x{f:g}", c.t_clog * f) for f in factors] + \
                [("protocol", c.protocol_t_clog)]
        for rule, tc in rules:
            sz = np.concatenate([run_avalanches(t, t_clog=float(tc), t_start=t_start, t_end=t_end)
                                 for t, _, t_end in runs])
            rows.append(dict(friction=c.friction, D=c.D, rule=rule, t_clog=float(tc), n_avalanches=int(sz.size),
                             mean_size=float(sz.mean()) if sz.size else math.nan))
    return pd.DataFrame(rows, columns=["friction", "D", "rule", "t_clog", "n_avalanches", "mean_size"])


def with_sensitivity(avt: pd.DataFrame, sens: pd.DataFrame) -> pd.DataFrame:
    """The avalanche table with its t_clog sensitivity beside it: ``t_clog`` (chosen) and
    ``mean_size_<rule>`` for every other rule of :func:`t_clog_sensitivity`."""
    wide = sens.pivot_table(index=["friction", "D"], columns="rule", values="mean_size", aggfunc="first")
    tc = sens[sens.rule == "chosen"].set_index(["friction", "D"]).t_clog.rename("t_clog")
    wide = wide.drop(columns=["chosen"], errors="ignore")
    wide.columns = [f"mean_size_{c}" for c in wide.columns]
    out = avt.set_index(["friction", "D"]).join(tc).join(wide).reset_index()
    return out


def t_clog_table(runs: Sequence[tuple], t_clog_values, *, t_start: float) -> pd.DataFrame:
    """Avalanche statistics of the same runs split at other clog thresholds (the choice of t_clog
    changes them; Laurson et al. 2009). ``runs``: (exit_times, model t_clog, t_end) per run.

    Columns: ``t_clog``, ``n_avalanches`` (uncensored), ``mean_size``, ``model_t_clog``.
    """
    rows = []
    for tc in t_clog_values:
        s = np.concatenate([run_avalanches(t, t_clog=float(tc), t_start=t_start, t_end=t_end)
                            for t, _, t_end in runs]) if runs else np.zeros(0)
        rows.append(dict(t_clog=float(tc), n_avalanches=int(s.size), mean_size=float(s.mean()) if s.size else math.nan,
                         model_t_clog=float(runs[0][1]) if runs else math.nan))
    return pd.DataFrame(rows)


def size_histogram(case: str, s: np.ndarray, fit) -> pd.DataFrame:
    k = np.arange(1, int(s.max()) + 1)
    counts = np.bincount(s, minlength=int(s.max()) + 1)[1:]
    lo, hi = fit.pmf_band(k)
    return pd.DataFrame({"case": case, "size": k, "count": counts, "expected": fit.n * fit.pmf(k),
                         "band_lo": fit.n * lo, "band_hi": fit.n * hi})


def ccdf_table(case: str, x: np.ndarray, n_points: int = 200) -> pd.DataFrame:
    x = np.sort(x[x > 0])
    if x.size == 0:
        return pd.DataFrame({"case": [], "lapse": [], "ccdf": []})
    idx = np.unique(np.geomspace(1, x.size, min(n_points, x.size)).astype(int) - 1)
    return pd.DataFrame({"case": case, "lapse": x[idx], "ccdf": 1.0 - idx / x.size})


def saturation(df: pd.DataFrame, col: str) -> float:
    """Smallest value of ``col`` from which every W agrees with the largest-``col`` W within 2 combined
    standard errors (NaN if none but the last)."""
    d = df.sort_values(col)
    ref = d.iloc[-1]
    ok = (d.W - ref.W).abs() <= 2 * np.sqrt(d.W_se ** 2 + ref.W_se ** 2)
    ok = ok.to_numpy()
    for i in range(len(d)):
        if ok[i:].all():
            return float(d[col].iloc[i])
    return math.nan


#: Accuracy targets of the recommendation, relative to the fine reference: a setting is *shown
#: accurate* when |error| + 2 standard errors <= W_TOL for W (and <= S_TOL for <s> if measured),
#: i.e. the data exclude errors larger than the target; noise alone never makes a setting pass.
#: The largest contact penetration must also stay below P_TOL (a tenth of a diameter).
W_TOL = 0.05


S_TOL = 0.25


P_TOL = 0.1


def acceptable_settings(acc: pd.DataFrame) -> pd.Series:
    """Which rows of :func:`accuracy_data` are shown accurate (:data:`W_TOL`, :data:`S_TOL`, :data:`P_TOL`)."""
    ok = acc.W_rel_err.abs() + 2 * acc.W_rel_err_se <= W_TOL
    if "diag_max_penetration" in acc.columns:
        ok &= acc.diag_max_penetration.fillna(0.0) <= P_TOL
    if "s_rel_err" in acc.columns:
        ok &= (acc.s_rel_err.abs() + 2 * acc.s_rel_err_se <= S_TOL) | acc.s_rel_err.isna()
    return ok


#: Bulk number density of the settled pile (d^-2, notes/granular.md: packing fraction ~0.84); a
#: nominal fill height H of a silo of width L means N = round(N_BULK L H) disks.
N_BULK = 1.07


def n_for_fill(width: float, fill_height: float) -> int:
    """Disks that fill a flat silo of ``width`` to the nominal height ``fill_height`` (N_BULK L H)."""
    return int(round(N_BULK * float(width) * float(fill_height)))


#: The agreement goal of issue 16: |W_lammps / W_pymunk - 1| <= W_AGREE at every D >= D_AGREE.
W_AGREE = 0.05
D_AGREE = 4.0


def beverloo_difference(fits: dict, a: str = "pymunk", b: str = "lammps") -> pd.DataFrame:
    """Parameters of both engines' fits and their difference b - a with a 95 % normal interval.

    Columns: ``fit``, ``parameter``, ``<a>``, ``<a>_se``, ``<b>``, ``<b>_se``, ``diff``, ``diff_lo``, ``diff_hi``."""
    rows = []
    for i, name in enumerate(("free a", "a = 3/2")):
        fa, fb = fits[a][i], fits[b][i]
        for p in ("C", "k", "a"):
            if p == "a" and fa.a_fixed is not None:
                continue
            va, vb = getattr(fa, p), getattr(fb, p)
            sa, sb = fa.se.get(p, 0.0), fb.se.get(p, 0.0)
            h = 1.96 * math.hypot(sa, sb)
            rows.append({"fit": name, "parameter": p, a: va, f"{a}_se": sa, b: vb, f"{b}_se": sb,
                         "diff": vb - va, "diff_lo": vb - va - h, "diff_hi": vb - va + h})
    return pd.DataFrame(rows)


def clogging_width_table(avalanches: pd.DataFrame, *, seed: int = 0) -> pd.DataFrame:
    """Per engine: ln<s> = b + c D^2 (:func:`comparison.analysis.granular.mean_size_fit`) and the width D*
    where <s> = S_STAR (:func:`~comparison.analysis.granular.clogging_width`). Columns ``engine``, ``b``,
    ``c``, ``se_c``, ``D_star``, ``D_star_lo``, ``D_star_hi``, ``p_value``."""
    rows = []
    for e, a in avalanches.groupby("engine", sort=False):
        a = a[np.isfinite(a.se_log) & (a.se_log > 0)]
        if len(a) < 2:
            rows.append(dict(engine=e, b=math.nan, c=math.nan, se_c=math.nan, D_star=math.nan, D_star_lo=math.nan,
                             D_star_hi=math.nan, p_value=math.nan))
            continue
        f = mean_size_fit(a.D, a.mean_size, a.se_log)
        d, (lo, hi) = clogging_width(f, seed=seed)
        rows.append(dict(engine=e, b=f.b, c=f.c, se_c=f.se_c, D_star=d, D_star_lo=lo, D_star_hi=hi,
                         p_value=f.p_value))
    return pd.DataFrame(rows)


def w_ratio_table(flow: pd.DataFrame, a: str = "pymunk", b: str = "lammps") -> pd.DataFrame:
    """Per D: both W, the relative difference W_b / W_a - 1 with a 95 % interval (delta method from the
    block standard errors) and whether it meets the issue's 5 % goal."""
    pa = flow[flow.engine == a].set_index("D")
    pb = flow[flow.engine == b].set_index("D")
    D = sorted(set(pa.index) & set(pb.index))
    rows = []
    for d in D:
        wa, sa, wb, sb = pa.W[d], pa.W_se[d], pb.W[d], pb.W_se[d]
        r = wb / wa - 1.0
        se = (wb / wa) * math.hypot(sa / wa, sb / wb)
        rows.append({"D": d, f"W_{a}": wa, f"W_{a}_se": sa, f"W_{b}": wb, f"W_{b}_se": sb, "rel_diff": r,
                     "rel_lo": r - 1.96 * se, "rel_hi": r + 1.96 * se,
                     "within_5pct": bool(abs(r) <= W_AGREE) if d >= D_AGREE else None})
    return pd.DataFrame(rows)
