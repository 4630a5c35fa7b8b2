"""Shell-model output analysed: avalanches of an outflow series, the regimes (free flow, jammed,
no outflow) and their boundaries, batch-means intervals and autocorrelation times, the depth
convergence of the stochastic shell model (eqs. ``min``, ``eleven``) and the inlet-leak check, the
likelihood-ratio table of the avalanche laws. The shell section (:mod:`comparison.studies.shell`)
runs the model and hands these its outflow tables."""
from __future__ import annotations

import math
import numpy as np
import pandas as pd
from scipy import stats as sstats
from continuum import shell_model as sm

#: Fig. 2a's exit radius r0/dr, the tail cut of the avalanche fits, the paper's inflow Q_in (particles
#: per step) and r_crit(Q_in)/dr = Q_in/(pi q_max) with q_max = 1/4
R0_FIG2A = 5.0
TAIL_S_MIN = 5
Q_IN = 4.0
R_CRIT_QIN = 4.0 * Q_IN / math.pi  # r_crit(Q_in)/dr = Q_in/(pi q_max) with q_max = 1/4


def outflow_avalanches(outflow: np.ndarray, threshold: float) -> np.ndarray:
    """Avalanche sizes (particles between stops, censored ends dropped), rounded to whole particles.

    For the ``paper`` variant the outflow is continuous; every flowing step carries > 0.5
    particles, so a rounded avalanche has >= 1 particle.
    """
    from comparison.stats.avalanches import avalanche_particles

    # avalanche_sizes' checks and numbers without its table (this runs for every batch of every run)
    return np.rint(avalanche_particles(outflow, threshold=threshold).astype(float)).astype(np.int64)


def summarize_regimes(df: pd.DataFrame, *, q_in: float = Q_IN, free_tol: float = 0.05) -> pd.DataFrame:
    """Mean and standard error over members of ``relative_std`` and ``stopped_fraction``.

    Columns: ``variant``, ``default_depth``, ``r0_over_dr``, ``n_shells``, ``members``,
    ``mean_outflow``, ``relative_std``, ``relative_std_se``, ``stopped_fraction``,
    ``stopped_fraction_se``, ``members_flowing`` (runs with a non-zero mean outflow; relative_std
    is averaged over them), ``members_free`` (runs whose mean outflow is ``q_in`` within
    ``free_tol`` relative: the stationary free flow carries the inflow) and ``members_jammed``
    (flowing runs below that: a jam throttles the outflow).
    """
    def se(x):
        x = x.dropna()
        return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else math.nan

    d = df.assign(_free=(df.mean_outflow - q_in).abs() <= free_tol * q_in)
    d = d.assign(_jam=d.relative_std.notna() & ~d._free)
    if "depth" not in d:
        d = d.assign(depth=np.where(d.default_depth, "open", d.n_shells.astype(str)))
    g = d.groupby(["variant", "default_depth", "depth", "r0_over_dr"], sort=True)
    out = g.agg(n_shells=("n_shells", "max"), members=("member", "size"), mean_outflow=("mean_outflow", "mean"),
                relative_std=("relative_std", "mean"), relative_std_se=("relative_std", se),
                stopped_fraction=("stopped_fraction", "mean"), stopped_fraction_se=("stopped_fraction", se),
                members_flowing=("relative_std", lambda x: int(x.notna().sum())),
                members_free=("_free", "sum"), members_jammed=("_jam", "sum"))
    out = out.reset_index()
    out["default_depth"] = out["default_depth"].astype(bool)
    return out


def batch_means_ci(x: np.ndarray, *, n_batches: int = 20, level: float = 0.95) -> tuple[float, float]:
    """Mean and CI half-width by non-overlapping batch means (respects autocorrelation when the
    batch length exceeds the correlation time): t_{b-1} sd(batch means) / sqrt(b)."""
    x = np.asarray(x, float)
    m = x.size // n_batches
    if m < 1:
        raise ValueError(f"x: needs at least n_batches={n_batches} values, got {x.size}")
    b = x[: m * n_batches].reshape(n_batches, m).mean(axis=1)
    half = sstats.t.ppf(0.5 + level / 2, n_batches - 1) * b.std(ddof=1) / math.sqrt(n_batches)
    return float(b.mean()), float(half)


def integrated_autocorr_time(x: np.ndarray, max_lag: int = 2000) -> float:
    """tau_int = 1 + 2 sum rho(k), summed until the first negative autocorrelation (Geyer-style cut)."""
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    if not x.var() > 0:
        return math.nan  # a constant record (clogged, or exactly steady) has no correlation time
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:max_lag] / (x.var() * n)
    cut = np.argmax(acf[1:] < 0) + 1 if np.any(acf[1:] < 0) else max_lag
    return float(1 + 2 * acf[1:cut].sum())


CONV_STATS = ("mean_outflow", "relative_std", "stopped_fraction", "mean_avalanche")


def batch_statistics(outflow: np.ndarray, n_batches: int, threshold: float = sm.STOP_THRESHOLD) -> np.ndarray:
    """The Fig. 2 statistics of each of ``n_batches`` consecutive batches of one run: float[n_batches, 4]
    (mean outflow, std/mean, stopped fraction, mean avalanche size; NaN where undefined)."""
    m = outflow.size // n_batches
    out = np.full((n_batches, 4), math.nan)
    for b in range(n_batches):
        x = outflow[b * m:(b + 1) * m]
        mu = x.mean()
        out[b, 0] = mu
        out[b, 1] = x.std() / mu if x.sum() >= threshold and mu > 0 else math.nan
        out[b, 2] = np.mean(x <= threshold)
        sz = outflow_avalanches(x, threshold)
        out[b, 3] = sz.mean() if sz.size else math.nan
    return out


def summarize_convergence(batches: pd.DataFrame, cost: pd.DataFrame, *, limit: str,
                          level: float = 0.95) -> pd.DataFrame:
    """Per (depth, r0/dr): each statistic of :data:`CONV_STATS` (mean over all batches of all
    members) with its CI half-width ``<stat>_ci`` (t quantile x sd of the batch values / sqrt(number),
    valid when a batch is much longer than ``tau_int``), ``<stat>_ok`` (within ``tolerance_factor`` x
    the combined CI sqrt(ci^2 + ci_limit^2) of the ``limit`` depth's value at the same r0; the factor
    makes the comparisons at one depth family-wise ``level``, Bonferroni over r0 x statistics), ``tau_int`` (mean over
    members), ``batch_steps``-free cost columns ``shell_updates_per_run`` and ``wall_s`` (per run)."""
    def agg(x):
        x = x.dropna()
        if len(x) < 2:
            return pd.Series({"v": x.mean() if len(x) else math.nan, "ci": math.nan})
        return pd.Series({"v": x.mean(), "ci": sstats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1)
                          / math.sqrt(len(x))})

    g = batches.groupby(["depth", "r0_over_dr"], sort=False)
    out = g.agg(n_shells=("n_shells", "max"), members=("member", "nunique"), tau_int=("tau_int", "mean"))
    for st_ in CONV_STATS:
        a = g[st_].apply(agg).unstack()
        out[st_] = a["v"]
        out[st_ + "_ci"] = a["ci"]
    out = out.reset_index()
    lim = out[out.depth == limit].set_index("r0_over_dr")
    # family-wise 95 % per depth: Bonferroni over the r0 x statistics compared at that depth (with
    # 15 r0 x 4 statistics, plain 95 % intervals would flag ~3 converged points per depth by chance)
    k = max(1, out.r0_over_dr.nunique() * len(CONV_STATS))
    factor = float(sstats.norm.ppf(1 - (1 - level) / (2 * k)) / sstats.norm.ppf(0.5 + level / 2))
    out["tolerance_factor"] = factor
    for st_ in CONV_STATS:
        ref, refci = out.r0_over_dr.map(lim[st_]), out.r0_over_dr.map(lim[st_ + "_ci"])
        both_nan = out[st_].isna() & ref.isna()
        tol = factor * np.sqrt(out[st_ + "_ci"].fillna(0) ** 2 + refci.fillna(0) ** 2)
        out[st_ + "_ok"] = both_nan | ((out[st_] - ref).abs() <= tol)
    c = cost.set_index("depth")
    out["shell_updates_per_run"] = out.depth.map(c.shell_updates / c.runs)
    out["wall_s"] = out.depth.map(c.wall_s)
    return out


def converged_depths(summ: pd.DataFrame, depth_order) -> pd.DataFrame:
    """Per r0/dr and statistic, the smallest depth from which on (in ``depth_order``, shallow to
    deep) every depth is within its CI of the limit (``<stat>_ok``); columns ``r0_over_dr`` and one
    per statistic (the n_shells simulated there; NaN if only the limit itself qualifies)."""
    rows = []
    for r0, d in summ.groupby("r0_over_dr", sort=True):
        d = d.set_index("depth").loc[[x for x in depth_order if x in set(d.depth)]]
        row = {"r0_over_dr": r0}
        for st_ in CONV_STATS:
            ok = d[st_ + "_ok"].to_numpy()
            first = len(ok)
            for k in range(len(ok) - 1, -1, -1):
                if ok[k]:
                    first = k
                else:
                    break
            row[st_] = float(d.n_shells.iloc[first]) if first < len(ok) - 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def leak_check(conv_summ: pd.DataFrame, *, limit: str) -> pd.DataFrame:
    """The inlet-leak law against the measured mean outflow, per (r0/dr, depth).

    Columns ``r0_over_dr``, ``n_shells``, ``R`` (inner radius of the outermost shell, r0 + n - 1),
    ``inlet_leak`` (:func:`continuum.shell_model.inlet_leak`), ``mean_outflow`` and
    ``mean_outflow_ci`` (measured), ``limit_outflow`` (the limit depth's mean outflow), ``leak_limited``
    (the limit is jammed and inlet_leak < 0.8 limit_outflow: a packed inlet jam is then the bottleneck
    and the law should be the outflow), ``crossover`` (0.8 limit_outflow <= inlet_leak < limit_outflow:
    the inlet jam is not packed all the time, the outflow lies between the two), ``ratio``
    (measured / inlet_leak).
    """
    lim = conv_summ[conv_summ.depth == limit].set_index("r0_over_dr").mean_outflow
    d = conv_summ[["r0_over_dr", "depth", "n_shells", "mean_outflow", "mean_outflow_ci"]].copy()
    d["R"] = d.r0_over_dr + d.n_shells - 1
    d["inlet_leak"] = sm.inlet_leak(d.R.to_numpy())
    d["limit_outflow"] = d.r0_over_dr.map(lim)
    # clearly inlet-limited: the limit is a jam (below Q_in) and the leak well below its outflow
    d["leak_limited"] = (d.inlet_leak < 0.8 * d.limit_outflow) & (d.limit_outflow < 0.95 * Q_IN)
    d["crossover"] = (d.inlet_leak >= 0.8 * d.limit_outflow) & (d.inlet_leak < d.limit_outflow) & \
        (d.limit_outflow < 0.95 * Q_IN)
    d["ratio"] = d.mean_outflow / d.inlet_leak
    return d.sort_values(["r0_over_dr", "n_shells"]).reset_index(drop=True)


def regime_boundaries(summ: pd.DataFrame, variant: str) -> dict:
    """Where the regimes of one variant (default depth) lie on the r0/dr grid, from the data.

    Returns ``none_max`` (largest r0/dr with no outflow in any run), ``free_min`` (smallest r0/dr
    from which on every run at every larger grid point is free flow, ``members_free == members``),
    ``jammed`` (r0/dr with every flowing run jammed) and ``mixed`` (r0/dr with free and jammed runs);
    NaN / empty where a regime does not occur.
    """
    p = summ[(summ.variant == variant) & summ.default_depth].sort_values("r0_over_dr")
    none = p[p.members_flowing == 0]
    free_min = math.nan
    for r, m, f in zip(p.r0_over_dr[::-1], p.members[::-1], p.members_free[::-1]):
        if f == m:
            free_min = float(r)
        else:
            break
    below = p[(p.members_flowing > 0) & ~(p.r0_over_dr >= free_min)]
    return dict(none_max=float(none.r0_over_dr.max()) if len(none) else math.nan, free_min=free_min,
                jammed=[float(r) for r in below[below.members_free == 0].r0_over_dr],
                mixed=[float(r) for r in below[below.members_free > 0].r0_over_dr])


def likelihood_ratio_table(sizes: pd.DataFrame, s_mins=(1, TAIL_S_MIN)) -> pd.DataFrame:
    """Geometric law against power law, lognormal and stretched exponential (Vuong / nested LR tests).

    One row per (variant, s_min, alternative): ``variant``, ``s_min``, ``n``, ``alternative``,
    ``log_likelihood_ratio`` (> 0 favours the exponential), ``normalized_ratio``, ``p_value``,
    ``favoured`` (:meth:`comparison.stats.LikelihoodRatio.favoured` at 5 %), ``alternative_params``,
    ``stretched_beta`` (the stretched exponential's fitted beta: < 1 a heavier tail than the
    exponential, > 1 a lighter one; NaN for the other laws).
    """
    from comparison.stats import ALTERNATIVES, exponential_vs

    rows = []
    for v, d in sizes.groupby("variant", sort=False):
        s = d["size"].to_numpy()
        for s_min in s_mins:
            for alt in ALTERNATIVES:
                r = exponential_vs(s, alt, s_min=int(s_min))
                rows.append(dict(variant=v, s_min=int(s_min), n=r.n, alternative=alt,
                                 log_likelihood_ratio=r.log_likelihood_ratio, normalized_ratio=r.normalized_ratio,
                                 p_value=r.p_value, favoured=r.favoured(),
                                 alternative_params=", ".join(f"{k}={x:.3g}" for k, x in r.alternative_params.items()),
                                 stretched_beta=r.alternative_params.get("beta", math.nan) if alt == "stretched_exponential"
                                 else math.nan))
    return pd.DataFrame(rows)
