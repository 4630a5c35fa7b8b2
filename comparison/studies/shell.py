"""Fig. 2 of the paper from the stochastic shell model, and what its accuracy costs.

Data functions (DataFrames with documented columns; drawing is in :mod:`figures.fig2` and
:mod:`figures.accuracy_shell`):

- :func:`avalanche_data` -- Fig. 2a: avalanche sizes at r0 = 5 dr pooled over seeds, the geometric
  (discrete exponential) fit of :func:`comparison.stats.exponential_gof`.
- :func:`likelihood_ratio_table` -- Fig. 2a: the geometric law against power law, lognormal and
  stretched exponential (likelihood-ratio tests of :func:`comparison.stats.exponential_vs`).
- :func:`regime_data` -- Fig. 2b/2c: std/mean of the outflow and the fraction of stopped steps
  versus r0/dr, one row per (variant, n_shells, r0/dr, member); :func:`summarize_regimes` and
  :func:`regime_boundaries` (no outflow / jammed / free flow, located on the grid from the data).
- :func:`free_flow_fluctuations` -- fill fraction of the first shell in free flow, both variants
  (why the integer variant still jams above r_crit(Q_in)).
- :func:`ci_versus_steps` -- batch-means confidence intervals of the mean outflow and the exact
  geometric CI of the mean avalanche size versus simulated steps and wall time.
- :func:`continuum_limit` -- deterministic limit xi = 1: L1 error against rho_-(r, Q_in) versus dr
  and wall time.
- :func:`godunov_transient` -- deterministic limit xi = 1 against the continuum Godunov solver while
  the domain fills (behind the front and at the front, versus dr).
- :func:`reproduce` -- the report section (figures, CSV tables, Markdown).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as sstats

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table
from continuum import shell_model as sm

__all__ = ["SCALES", "avalanche_data", "likelihood_ratio_table", "regime_data", "summarize_regimes",
           "regime_boundaries", "free_flow_fluctuations", "batch_means_ci", "ci_versus_steps", "continuum_limit",
           "godunov_transient", "reproduce"]

R0_FIG2A = 5.0
TAIL_S_MIN = 5
Q_IN = 4.0
R_CRIT_QIN = 4.0 * Q_IN / math.pi  # r_crit(Q_in)/dr = Q_in/(pi q_max) with q_max = 1/4

# Depths of the convergence study: n_shells, None = the open-system default
# (continuum.shell_model.default_n_shells, ~320 shells for Fig. 2); the last one is the limit the
# others are compared with.
SCALES = {
    "quick": dict(
        aval_members=4, aval_steps=40_000, n_resamples=499,
        r0_grid=[1.5, 2.0, 2.5, 2.6, 2.75, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0, 10.0],
        members=3, steps=15_000, depths=[30, 60, 120, None, 640], depths_particles=[30, None],
        ci_steps=[1_000, 3_000, 10_000, 30_000, 100_000], ci_members=3,
        dr_list=[0.2, 0.1, 0.05, 0.025, 0.0125],
    ),
    "full": dict(
        aval_members=20, aval_steps=200_000, n_resamples=999,
        r0_grid=[1.0, 1.5, 2.0, 2.25, 2.4, 2.5, 2.55, 2.6, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75,
                 5.0, 5.25, 5.5, 6.0, 6.5, 7.0, 8.0, 9.0, 10.0, 12.0, 15.0],
        members=6, steps=100_000, depths=[30, 60, 120, 240, None, 960], depths_particles=[30, 120, None],
        ci_steps=[1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000], ci_members=6,
        dr_list=[0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625, 0.003125],
    ),
}


def _sizes(outflow: np.ndarray, threshold: float) -> np.ndarray:
    """Avalanche sizes (particles between stops, censored ends dropped), rounded to whole particles.

    For the ``paper`` variant the outflow is continuous; every flowing step carries > 0.5
    particles, so a rounded avalanche has >= 1 particle.
    """
    from comparison.stats.avalanches import avalanche_sizes

    av = avalanche_sizes(outflow, threshold=threshold)
    return np.rint(av["particles"].to_numpy(dtype=float)).astype(np.int64)


def avalanche_data(*, seed: int, members: int, steps: int, r0_over_dr: float = R0_FIG2A,
                   variants=("paper", "particles"), n_resamples: int = 499,
                   threshold: float = sm.STOP_THRESHOLD, progress: Progress | None = None,
                   workers: int | None = None, **kwargs):
    """Fig. 2a data: pooled avalanche sizes of ``members`` runs per variant and their geometric fit.

    Member i is ``run(seed=member_seed(seed, r0_over_dr, i))``; ``workers`` threads (default: all
    cores, :func:`continuum.shell_model.default_workers`) share the runs.

    Returns ``(sizes, fits)``: ``sizes`` a DataFrame with columns ``variant``, ``member``,
    ``size`` (int, particles in one avalanche), and ``fits`` a dict variant -> GeometricFit.
    """
    from comparison.stats import exponential_gof

    progress = progress or silent()
    rows = []
    fits = {}
    for a, v in enumerate(variants):
        pooled = []
        # members on all cores (results do not depend on the number of workers)
        for _, i, res in sm.ensemble_runs(r0_over_dr=r0_over_dr, members=members, seed=seed, steps=steps,
                                          variant=v, workers=workers, **kwargs):
            s = _sizes(res.outflow, threshold)
            pooled.append(s)
            rows.append(pd.DataFrame({"variant": v, "member": i, "size": s}))
            progress((a * members + i + 1) / (len(variants) * members), f"Fig. 2a {v} member {i}")
        fits[v] = exponential_gof(np.concatenate(pooled), n_resamples=n_resamples,
                                  seed=np.random.SeedSequence(seed, spawn_key=(7, a)))
    return pd.concat(rows, ignore_index=True), fits


def regime_data(*, seed: int, r0_grid, members: int, steps: int, variants=("paper", "particles"),
                n_shells_list=(None,), progress: Progress | None = None, **kwargs) -> pd.DataFrame:
    """Fig. 2b/2c data: one row per run, columns ``variant``, ``default_depth`` (bool: n_shells was
    left to :func:`continuum.shell_model.default_n_shells`), ``n_shells`` (the number simulated), then
    :data:`continuum.shell_model.ENSEMBLE_COLUMNS`. ``kwargs`` go to
    :func:`continuum.shell_model.run_ensemble` (e.g. ``workers``; default all cores)."""
    progress = progress or silent()
    parts = []
    combos = [(v, n) for v in variants for n in n_shells_list]
    for c, (v, n) in enumerate(combos):
        df = sm.run_ensemble(r0_over_dr=r0_grid, members=members, seed=seed, steps=steps, variant=v,
                             n_shells=n, progress=progress.sub(c / len(combos), (c + 1) / len(combos)), **kwargs)
        # the depth actually simulated (default_n_shells(r0) when n is None)
        df.insert(0, "n_shells", [sm.default_n_shells(r) if n is None else int(n) for r in df.r0_over_dr])
        df.insert(0, "default_depth", n is None)
        df.insert(0, "variant", v)
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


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


def _integrated_autocorr_time(x: np.ndarray, max_lag: int = 2000) -> float:
    """tau_int = 1 + 2 sum rho(k), summed until the first negative autocorrelation (Geyer-style cut)."""
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    if not x.var() > 0:
        return math.nan  # a constant record (clogged, or exactly steady) has no correlation time
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:max_lag] / (x.var() * n)
    cut = np.argmax(acf[1:] < 0) + 1 if np.any(acf[1:] < 0) else max_lag
    return float(1 + 2 * acf[1:cut].sum())


def ci_versus_steps(*, seed: int, steps_list, members: int, r0_over_dr: float = R0_FIG2A,
                    variant: str = "paper", progress: Progress | None = None) -> pd.DataFrame:
    """CI half-widths versus simulated steps: one row per (steps, member).

    Columns: ``steps``, ``member``, ``wall_s`` (run time incl. burn-in, compiled), ``mean_outflow``,
    ``ci_outflow`` (batch means, 20 batches, 95 %), ``naive_ci_outflow`` (1.96 sd/sqrt(steps),
    ignores autocorrelation), ``tau_int`` (integrated autocorrelation time, steps),
    ``n_avalanches``, ``mean_avalanche``, ``ci_avalanche`` (batch means over the avalanche sequence,
    20 batches, 95 %), ``ci_avalanche_geom`` (half-width of the exact geometric 95 % CI, which assumes
    independent geometric sizes).
    """
    from comparison.stats import exponential_gof

    progress = progress or silent()
    sm.run(r0_over_dr=r0_over_dr, steps=10, burn_in=10, seed=0, variant=variant)  # compile outside timing
    rows = []
    total = len(steps_list) * members
    for a, n in enumerate(steps_list):
        for i in range(members):
            t0 = time.perf_counter()
            res = sm.run(r0_over_dr=r0_over_dr, steps=int(n), seed=sm.member_seed(seed, r0_over_dr, i),
                         variant=variant)
            wall = time.perf_counter() - t0
            mean, half = batch_means_ci(res.outflow)
            s = _sizes(res.outflow, sm.STOP_THRESHOLD)
            if s.size >= 2:
                fit = exponential_gof(s, n_resamples=0)
                cg, ma = 0.5 * (fit.ci[1] - fit.ci[0]), fit.mean
            else:
                cg, ma = math.nan, math.nan
            ca = batch_means_ci(s, n_batches=20)[1] if s.size >= 40 else math.nan
            rows.append(dict(steps=int(n), member=i, wall_s=wall, mean_outflow=mean, ci_outflow=half,
                             naive_ci_outflow=1.96 * res.outflow.std() / math.sqrt(n),
                             tau_int=_integrated_autocorr_time(res.outflow, max_lag=min(2000, int(n) // 4)),
                             n_avalanches=int(s.size), mean_avalanche=ma, ci_avalanche=ca, ci_avalanche_geom=cg))
            progress((a * members + i + 1) / total, f"CI vs steps {n}")
    return pd.DataFrame(rows)


def continuum_limit(dr_list, *, r0: float = 2.0, r_in: float = 12.0, r_crit: float = 1.0,
                    transits: int = 6, repeats: int = 5) -> pd.DataFrame:
    """Deterministic limit xi = 1 against the continuum stationary profile rho_-(r, Q_in) (eq. ``dens``).

    Fixed physical geometry (r0, r_in in units where v0 = rho_max = f = 1, Q_in = pi r_crit / 4);
    shell units r0/dr, n_shells = (r_in - r0)/dr, q_in = Q_in/dr particles per step (rho_max = 1/dr^2).
    Columns: ``dr``, ``n_shells``, ``steps``, ``l1`` (sum over shells |rho_k - rho_-(r_k)| dr),
    ``linf``, ``outflow_error`` (|Q_out - Q_in| / Q_in at the end), ``wall_s`` (best of ``repeats``
    runs after a warm-up run at the same size, so neither compilation nor a cold cache is timed),
    ``shell_updates_per_s``.
    """
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats: must be an integer >= 1, got {repeats!r}")
    from continuum.analytic import rho_stationary

    Q = math.pi * r_crit / 4.0
    sm.run(r0_over_dr=10, n_shells=5, steps=2, burn_in=2, seed=0, coordination_noise=False)  # compile
    rows = []
    for h in dr_list:
        n = int(round((r_in - r0) / h))
        steps = transits * n
        walls = []
        for _ in range(repeats + 1):  # the first is the warm-up
            t0 = time.perf_counter()
            res = sm.run(r0_over_dr=r0 / h, n_shells=n, q_in=Q / h, steps=1, burn_in=steps, seed=0,
                         coordination_noise=False, initial="empty")
            walls.append(time.perf_counter() - t0)
        wall = min(walls[1:])
        g = res.geometry
        rho = res.final_occupancy[1:] / g["area"].to_numpy()[1:]
        err = np.abs(rho - rho_stationary(g["r"].to_numpy()[1:] * h, Q, "free"))
        rows.append(dict(dr=h, n_shells=n, steps=steps + 1, l1=float(err.sum() * h), linf=float(err.max()),
                         outflow_error=abs(res.outflow[-1] * h - Q) / Q, wall_s=wall,
                         shell_updates_per_s=(n + 1) * (steps + 1) / wall))
    return pd.DataFrame(rows)


def godunov_transient(dr_list, *, r0: float = 2.0, r_in: float = 12.0, q_total: float = math.pi / 4,
                      t_end: float = 6.0) -> pd.DataFrame:
    """Deterministic limit xi = 1 against the continuum Godunov solver during filling (same problem).

    Both start empty with inflow ``q_total`` (particles per unit time, v0 = rho_max = f = 1) and a free
    exit; compared at ``t_end`` on the same cells. Columns: ``dr``, ``l1_behind_front`` (sum over
    cells with r > r_in - t_end + 2 of |rho_shell - rho_godunov| dr), ``l1_front`` (the same over
    the front region r_in - t_end - 0.5 < r < r_in - t_end + 0.6), ``l1_total``, ``l1_norm`` (of the
    Godunov solution), ``front_shell`` (leading edge of the shell solution) and ``front_exact``
    (r_in - v0 t_end, the edge of the rarefaction fan).
    """
    from continuum.fundamental import greenshields
    from continuum.grid import Grid
    from continuum.solver import FreeExit, InflowRate, Scheme, solve

    rows = []
    for h in dr_list:
        n = int(round((r_in - r0) / h))
        steps = int(round(t_end / h))
        res = sm.run(r0_over_dr=r0 / h, n_shells=n, q_in=q_total / h, steps=1, burn_in=steps - 1, seed=0,
                     coordination_noise=False)
        a = res.final_occupancy[1:] / res.geometry["area"].to_numpy()[1:]
        grid = Grid.polar(r0, r_in, n)
        b = solve(grid, greenshields(), np.zeros(n), [t_end], inlet=InflowRate(q_total), exit=FreeExit(),
                  scheme=Scheme("godunov")).rho
        r = grid.centres
        d = np.abs(a - b) * h
        edge = r_in - t_end
        rows.append(dict(dr=h, l1_behind_front=float(d[r > edge + 2].sum()),
                         l1_front=float(d[(r > edge - 0.5) & (r < edge + 0.6)].sum()), l1_total=float(d.sum()),
                         l1_norm=float(np.sum(b) * h), front_shell=float(r[np.argmax(a > 0)] - h / 2),
                         front_exact=edge))
    return pd.DataFrame(rows)


CONV_STATS = ("mean_outflow", "relative_std", "stopped_fraction", "mean_avalanche")


def _batch_statistics(outflow: np.ndarray, n_batches: int, threshold: float = sm.STOP_THRESHOLD) -> np.ndarray:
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
        sz = _sizes(x, threshold)
        out[b, 3] = sz.mean() if sz.size else math.nan
    return out


def depth_convergence(*, seed: int, r0_grid, depths, members: int, steps: int, variant: str = "paper",
                      n_batches: int = 20, workers: int | None = None,
                      progress: Progress | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fig. 2 statistics versus system depth (the accuracy-versus-cost study of issue 7).

    For every depth in ``depths`` (an int, or ``None`` = the open-system default
    :func:`continuum.shell_model.default_n_shells`) and every r0/dr, ``members`` runs of ``steps``
    recorded steps (default burn-in of that depth). Returns ``(batches, cost)``: ``batches`` one row
    per (depth_label, r0_over_dr, n_shells, member, batch) with the statistics :data:`CONV_STATS` of
    that batch and ``tau_int`` (of the whole run); ``cost`` one row per depth_label with ``runs``,
    ``shell_updates`` (cells x all steps, burn-in included) and ``wall_s`` (ensemble wall time x
    workers / runs: the single-core time of one run, measured on a shared machine); ``runs`` one row
    per run in the format of :func:`regime_data` (plus ``depth`` and ``tau_int``), the Fig. 2b/c data.
    """
    progress = progress or silent()
    workers = sm.default_workers() if workers is None else workers
    rows, cost, runs = [], [], []
    for a, d in enumerate(depths):
        label = "open" if d is None else str(int(d))
        t0 = time.perf_counter()
        updates = 0
        nrun = 0
        for r0, i, res in sm.ensemble_runs(r0_over_dr=r0_grid, members=members, seed=seed, steps=steps,
                                           variant=variant, n_shells=d, workers=workers):
            n = res.params["n_shells"]
            updates += (n + 1) * (steps + res.params["burn_in"])
            nrun += 1
            b = _batch_statistics(res.outflow, n_batches)
            tau = _integrated_autocorr_time(res.outflow, max_lag=min(5000, steps // 4))
            for k in range(n_batches):
                rows.append((label, r0, n, i, k, *b[k], tau))
            sizes = sm.flowing_runs(res.outflow)
            runs.append(dict(variant=variant, default_depth=d is None, depth=label, n_shells=n, r0_over_dr=r0,
                             member=i, mean_outflow=res.mean_outflow, std_outflow=float(res.outflow.std()),
                             relative_std=res.relative_std, stopped_fraction=res.stopped_fraction(),
                             n_avalanches=int(sizes.size), mean_avalanche=float(sizes.mean()) if sizes.size
                             else math.nan, balance_max=res.balance_max, steps=steps, tau_int=tau))
        wall = time.perf_counter() - t0
        cost.append(dict(depth=label, runs=nrun, shell_updates=updates,
                         wall_s=wall * min(workers, nrun) / nrun))
        progress((a + 1) / len(depths), f"depth convergence {label}")
    batches = pd.DataFrame(rows, columns=["depth", "r0_over_dr", "n_shells", "member", "batch", *CONV_STATS,
                                          "tau_int"])
    return batches, pd.DataFrame(cost), pd.DataFrame(runs)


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


def _ranges(x: pd.Series, fmt: str) -> str:
    lo, hi = float(x.min()), float(x.max())
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{lo:{fmt}}-{hi:{fmt}}"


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


def _regime_text(summ: pd.DataFrame, variant: str, label: str) -> str:
    """The regimes of one variant as measured (default depth), every number from ``summ``."""
    p = summ[(summ.variant == variant) & summ.default_depth].sort_values("r0_over_dr")
    b = regime_boundaries(summ, variant)
    parts = []
    if math.isfinite(b["none_max"]):
        parts.append(f"no outflow in any run for r0/dr <= {b['none_max']:g}")
    inter = p[p.r0_over_dr.isin(b["jammed"] + b["mixed"])]
    if len(inter):
        jam = p[p.r0_over_dr.isin(b["jammed"])]
        txt = (f"jammed/intermittent for {inter.r0_over_dr.min():g} <= r0/dr <= {inter.r0_over_dr.max():g} "
               f"(mean outflow {_ranges(inter.mean_outflow, '.2f')} of Q_in = {Q_IN:g}, std/mean "
               f"{_ranges(inter.relative_std, '.2f')}, stopped fraction {_ranges(inter.stopped_fraction, '.2f')}")
        if b["mixed"]:
            mx = p[p.r0_over_dr.isin(b["mixed"])]
            txt += "; " + ", ".join(f"{int(j)} of {int(m)} runs jammed at {r:g}"
                                    for r, j, m in zip(mx.r0_over_dr, mx.members_jammed, mx.members))
        elif len(jam):
            txt += "; every run jammed"
        parts.append(txt + ")")
    if math.isfinite(b["free_min"]):
        f = p[p.r0_over_dr >= b["free_min"]]
        parts.append(f"free flow carrying Q_in in every run for r0/dr >= {b['free_min']:g} (std/mean "
                     f"{_ranges(f.relative_std, '.3f')}, stopped fraction {_ranges(f.stopped_fraction, '.3f')})")
    else:
        parts.append("no grid point where every run carries Q_in")
    n = _ranges(p.n_shells.astype(float), ".0f")
    return f"{label}, {n} shells: " + "; ".join(parts) + "."


def free_flow_fluctuations(*, r0_over_dr: float = 7.0, steps: int = 5000, seed: int = 1) -> pd.DataFrame:
    """Fill fraction N/capacity of the first shell in stationary free flow, both variants.

    Columns ``variant``, ``r0_over_dr``, ``fill_mean``, ``fill_std``, ``fill_max`` (over the recorded
    steps, one run): how far noise pushes the shell next to the exit towards rho_max, where the
    bistable jam (p -> p(rho_max)) takes over.
    """
    rows = []
    for v in ("paper", "particles"):
        r = sm.run(r0_over_dr=r0_over_dr, variant=v, steps=steps, seed=seed, record_occupancy=True)
        cap = r.geometry["area" if v == "paper" else "capacity"].to_numpy()[1]
        fill = r.occupancy[:, 1] / cap
        rows.append(dict(variant=v, r0_over_dr=r0_over_dr, fill_mean=float(fill.mean()),
                         fill_std=float(fill.std()), fill_max=float(fill.max())))
    return pd.DataFrame(rows)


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


_LABEL = {"paper": "paper", "particles": "integer"}


def _verdict(p_value: float) -> str:
    return "not rejected" if p_value > 0.05 else "rejected"


def _alt_name(alternative: str, beta: float) -> str:
    if alternative != "stretched_exponential" or not math.isfinite(beta):
        return alternative.replace("_", " ")
    return f"stretched exponential (beta {beta:.2f}, {'heavier' if beta < 1 else 'lighter'} tail)"


def _lrt_sentence(lrt: pd.DataFrame, variant: str, s_min: int) -> str:
    d = lrt[(lrt.variant == variant) & (lrt.s_min == s_min)]
    alt = [_alt_name(a, b) for a, f, b in zip(d.alternative, d.favoured, d.stretched_beta) if f == a]
    exp = [a.replace("_", " ") for a, f in zip(d.alternative, d.favoured) if f == "exponential"]
    inc = [a.replace("_", " ") for a, f in zip(d.alternative, d.favoured) if f == "inconclusive"]
    out = []
    if alt:
        out.append(f"{', '.join(alt)} favoured over the exponential")
    if exp:
        out.append(f"the exponential favoured over {', '.join(exp)}")
    if inc:
        out.append(f"inconclusive against {', '.join(inc)}")
    return "; ".join(out)


def _claim_text(fits: dict, tails: dict, lrt: pd.DataFrame, fmt_p) -> str:
    """What the tests say about the paper's "exponentially distributed avalanche sizes"."""
    ok, bad = [], []
    for v, d in (("full range", fits), (f"s >= {TAIL_S_MIN}", tails)):
        for var, f in d.items():
            l = lrt[(lrt.variant == var) & (lrt.s_min == f.s_min)]
            favoured_alt = [_alt_name(a, b) for a, x, b in zip(l.alternative, l.favoured, l.stretched_beta) if x == a]
            name = f"{_LABEL.get(var, var)} variant, {v}"
            if f.p_value > 0.05 and not favoured_alt:
                ok.append(name)
            else:
                why = []
                if f.p_value <= 0.05:
                    why.append(f"KS p {fmt_p(f.p_value)}")
                if favoured_alt:
                    why.append(", ".join(favoured_alt) + " preferred")
                bad.append(f"{name} ({'; '.join(why)})")
    txt = "**The paper's claim of exponentially distributed avalanche sizes** "
    if ok and not bad:
        return txt + "holds in every case tested here: " + "; ".join(ok) + "."
    if not ok:
        return (txt + "is not reproduced: the exponential (geometric) law is rejected by the KS test or "
                "beaten by another law in every case: " + "; ".join(bad) + ".")
    return (txt + "holds only in part. The exponential is consistent with the data (KS not rejected, no "
            "alternative preferred) for: " + "; ".join(ok) + ". It is not for: " + "; ".join(bad) +
            "." + (" So an exponential describes at most the tail of the distribution (of the variants "
                   "listed), not the whole of it." if all("full range" not in o for o in ok) else "") +
            " A straight line in log-linear axes, the paper's evidence, does not distinguish these cases.")


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006,
              progress: Progress | None = None) -> ReportSection:
    """Write Fig. 2 (a, b, c), the accuracy-versus-cost figure and their CSV tables; return the section."""
    from figures.accuracy_shell import draw_accuracy_shell
    from figures.fig2 import draw_fig2, format_p_value
    from figures.fig2_convergence import draw_fig2_convergence

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: one of {', '.join(map(repr, SCALES))}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    files: list[str] = []

    # Fig. 2a in the open-system limit (default depth), and at 30 shells as the finite-size comparison
    sizes, fits = avalanche_data(seed=seed, members=cfg["aval_members"], steps=cfg["aval_steps"],
                                 n_resamples=cfg["n_resamples"], progress=progress.sub(0.0, 0.12))
    sizes30, fits30 = avalanche_data(seed=seed, members=cfg["aval_members"], steps=cfg["aval_steps"],
                                     n_resamples=cfg["n_resamples"], variants=("paper",), n_shells=30,
                                     progress=progress.sub(0.12, 0.15))
    # depth convergence for every r0 of Fig. 2b/c; its runs at the default depth are Fig. 2b/c
    depths = cfg["depths"]
    labels = ["open" if d is None else str(int(d)) for d in depths]
    order = sorted(labels, key=lambda x: sm.default_n_shells(R0_FIG2A) if x == "open" else int(x))
    limit = order[-1]
    batches, cost, runs_p = depth_convergence(seed=seed, r0_grid=cfg["r0_grid"], depths=depths, members=cfg["members"],
                                              steps=cfg["steps"], progress=progress.sub(0.15, 0.65))
    conv_summ = summarize_convergence(batches, cost, limit=limit)
    conv_depth = converged_depths(conv_summ, order)
    batches_q, cost_q, runs_q = depth_convergence(seed=seed, r0_grid=cfg["r0_grid"], depths=cfg["depths_particles"],
                                                  members=cfg["members"], steps=cfg["steps"], variant="particles",
                                                  progress=progress.sub(0.65, 0.8))
    conv_summ_q = summarize_convergence(batches_q, cost_q, limit="open")
    reg = pd.concat([runs_p[runs_p.depth.isin(["open", "30", "60"])], runs_q], ignore_index=True)
    summ = summarize_regimes(reg)
    leak = leak_check(conv_summ, limit=limit)
    ci = ci_versus_steps(seed=seed, steps_list=cfg["ci_steps"], members=cfg["ci_members"],
                         progress=progress.sub(0.8, 0.95))
    conv = continuum_limit(cfg["dr_list"])
    trans = godunov_transient(cfg["dr_list"][:4])
    progress(0.97, "figures")

    # tables
    fig2a_rows = []
    for v, fit in fits.items():
        s = sizes.loc[sizes.variant == v, "size"].to_numpy()
        k = np.arange(1, s.max() + 1)
        counts = np.bincount(s, minlength=s.max() + 1)[1:]
        lo, hi = fit.pmf_band(k)
        fig2a_rows.append(pd.DataFrame({"variant": v, "size": k, "count": counts, "expected": fit.n * fit.pmf(k),
                                        "band_lo": fit.n * lo, "band_hi": fit.n * hi}))
    fig2a = pd.concat(fig2a_rows, ignore_index=True)
    from comparison.stats import exponential_gof

    # the tail s >= 5 separately: experiments fit the tail (fewer small avalanches than the law)
    tails = {v: exponential_gof(sizes.loc[sizes.variant == v, "size"].to_numpy(), s_min=TAIL_S_MIN,
                                n_resamples=cfg["n_resamples"], seed=np.random.SeedSequence(seed, spawn_key=(8, a)))
             for a, v in enumerate(fits)}
    s30 = sizes30["size"].to_numpy()
    fits30 = {"paper, 30 shells": fits30["paper"],
              "paper, 30 shells (tail)": exponential_gof(s30, s_min=TAIL_S_MIN, n_resamples=cfg["n_resamples"],
                                                          seed=np.random.SeedSequence(seed, spawn_key=(9, 0)))}
    fit_tab = pd.DataFrame([dict(variant=v, depth="open" if d is not fits30 else "30", s_min=f.s_min, n=f.n,
                                 mean=f.mean, ci_lo=f.ci[0], ci_hi=f.ci[1], lam=f.lam, ks=f.statistic,
                                 p_value=f.p_value)
                            for d in (fits, tails, fits30) for v, f in d.items()])
    fit_tab["variant"] = fit_tab.variant.str.replace(", 30 shells (tail)", "").str.replace(", 30 shells", "")
    lrt = likelihood_ratio_table(sizes)
    fluct = free_flow_fluctuations()
    ci_summ = ci.groupby("steps").agg(wall_s=("wall_s", "mean"), ci_outflow=("ci_outflow", "mean"),
                                      naive_ci_outflow=("naive_ci_outflow", "mean"),
                                      spread_of_means=("mean_outflow", "std"), tau_int=("tau_int", "mean"),
                                      n_avalanches=("n_avalanches", "mean"),
                                      ci_avalanche=("ci_avalanche", "mean"),
                                      ci_avalanche_geom=("ci_avalanche_geom", "mean")).reset_index()
    for name, df in [("fig2a_sizes.csv", fig2a), ("fig2a_fit.csv", fit_tab), ("fig2a_lrt.csv", lrt),
                     ("shell_free_flow_fluctuations.csv", fluct), ("fig2bc_runs.csv", reg),
                     ("fig2bc.csv", summ), ("shell_ci_vs_steps_runs.csv", ci), ("shell_ci_vs_steps.csv", ci_summ),
                     ("shell_continuum_limit.csv", conv), ("shell_godunov_transient.csv", trans),
                     ("fig2_depth_convergence.csv", conv_summ), ("fig2_depth_convergence_particles.csv", conv_summ_q),
                     ("fig2_converged_depth.csv", conv_depth), ("fig2_depth_cost.csv", cost),
                     ("fig2_inlet_leak.csv", leak)]:
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_fig2(fig2a, fits, summ, out / "fig2.png", r0_fig2a=R0_FIG2A, r_crit_qin=R_CRIT_QIN, tail_fits=tails,
              n_resamples=cfg["n_resamples"])
    draw_accuracy_shell(ci, conv, out / "accuracy_shell.png")
    nn = np.unique(np.geomspace(30, conv_summ.n_shells.max(), 60).astype(int))
    draw_fig2_convergence(conv_summ, out / "fig2_convergence.png",
                          leak=pd.DataFrame({"n_shells": nn, "inlet_leak": sm.inlet_leak(R0_FIG2A + nn - 1.0)}))
    files += ["fig2.png", "accuracy_shell.png", "fig2_convergence.png"]
    for name, df in [("fig2_depth_convergence_batches.csv", batches)]:
        df.to_csv(out / name, index=False)
        files.append(name)

    fp, fq = fits["paper"], fits["particles"]
    tp, tq = tails["paper"], tails["particles"]

    def fmt_p(x):
        return format_p_value(x, cfg["n_resamples"])

    # convergence order from the last two resolutions
    order = float(np.log(conv.l1.iloc[-2] / conv.l1.iloc[-1]) / np.log(conv.dr.iloc[-2] / conv.dr.iloc[-1]))
    # measured cost scaling: wall ~ dr^-a, least squares over all dr and over the two finest
    cost_all = -float(np.polyfit(np.log(conv.dr), np.log(conv.wall_s), 1)[0])
    cost_fine = -float(np.log(conv.wall_s.iloc[-1] / conv.wall_s.iloc[-2]) / np.log(conv.dr.iloc[-1] / conv.dr.iloc[-2]))
    work = -float(np.polyfit(np.log(conv.dr), np.log(conv.n_shells * conv.steps), 1)[0])
    s_open = summ[(summ.variant == "paper") & summ.default_depth].set_index("r0_over_dr")
    s30 = summ[(summ.variant == "paper") & (summ.depth == "30")].set_index("r0_over_dr")
    n_default = _ranges(s_open.n_shells.astype(float), ".0f")
    # the largest avalanche against the fitted law: expected number of avalanches at least that large
    big = {v: int(sizes.loc[sizes.variant == v, "size"].max()) for v in fits}
    big_expected = {v: float(f.n * f.sf(big[v])) for v, f in fits.items()}
    bp, bq = regime_boundaries(summ, "paper"), regime_boundaries(summ, "particles")
    fl = fluct.set_index("variant")

    def where_free(b):
        return f"r0/dr >= {b['free_min']:g}" if math.isfinite(b["free_min"]) else "nowhere on the grid"

    def jam_max(b):
        return max(b["jammed"] + b["mixed"]) if b["jammed"] or b["mixed"] else math.nan

    if math.isfinite(bp["free_min"]) and math.isfinite(bq["free_min"]) and bq["free_min"] > bp["free_min"]:
        shift = (f"So the integer variant still jams at r0/dr = {jam_max(bq):g}, {jam_max(bq) - R_CRIT_QIN:.2f} dr above "
                 f"r_crit(Q_in), and flows freely only from {bq['free_min']:g} on this grid (paper variant: jams up "
                 f"to {jam_max(bp):g}, free from {bp['free_min']:g}). ")
    else:
        shift = (f"Free flow in every run: paper variant {where_free(bp)}, integer variant {where_free(bq)}. ")
    q_free = summ[(summ.variant == "particles") & summ.default_depth & (summ.r0_over_dr >= bq["free_min"])]
    if len(q_free) and q_free.stopped_fraction.min() > 0:
        q_free_txt = (f"The integer variant's free flow has stopped fraction {_ranges(q_free.stopped_fraction, '.3f')} "
                      f"(the exit's Binomial count is sometimes 0) and std/mean {_ranges(q_free.relative_std, '.2f')}, "
                      f"so \"no stopped step\" cannot mark its free flow; the mean outflow does.")
    else:
        q_free_txt = ""
    wall = time.perf_counter() - t_start
    # convergence: the intermittent range, where depth matters
    inter_r0 = [r for r in sorted(conv_summ.r0_over_dr.unique()) if 1 / 0.4 < r < R_CRIT_QIN]
    cs = conv_summ.assign(all_ok=conv_summ[[c + "_ok" for c in CONV_STATS]].all(axis=1))
    show = cs[cs.r0_over_dr.isin(inter_r0)].sort_values(["r0_over_dr", "n_shells"])
    conv_tab = show[["r0_over_dr", "depth", "n_shells", "mean_outflow", "mean_outflow_ci", "relative_std",
                     "stopped_fraction", "mean_avalanche", "mean_avalanche_ci", "tau_int", "all_ok", "wall_s"]]
    open_rows = cs[cs.depth == "open"]
    open_ok = open_rows[[c + "_ok" for c in CONV_STATS]].all(axis=1)
    not_ok = open_rows[~open_ok.to_numpy()]
    need = conv_depth[conv_depth.r0_over_dr.isin(inter_r0)]
    need_max = np.nanmax(need[list(CONV_STATS)].to_numpy()) if need[list(CONV_STATS)].notna().any().any() else math.nan
    tau_open = open_rows[open_rows.r0_over_dr.isin(inter_r0)].tau_int
    batch_len = cfg["steps"] // 20
    lk = leak[leak.leak_limited]
    lx = leak[leak.crossover]
    q_open = conv_summ_q[conv_summ_q.depth == "open"].set_index("r0_over_dr")
    q_30 = conv_summ_q[conv_summ_q.depth == "30"].set_index("r0_over_dr")
    q_diff = [r for r in q_open.index if abs(q_open.mean_outflow[r] - q_30.mean_outflow[r]) >
              2 * math.hypot(q_open.mean_outflow_ci[r], q_30.mean_outflow_ci[r])]
    f30 = fits30["paper, 30 shells"]
    t30 = fits30["paper, 30 shells (tail)"]
    md = f"""
Stochastic shell model (eqs. `min`, `eleven`) with the paper's parameters beta = 3, gamma = 2/5,
epsilon = 0.01, Q_in = 4/dt, shell units dr = dt = v0 = rho_max = 1; p from the sending shell, binomial
N = max(1, round(N)), inflow min(Q_in dt, free space), start empty. **Depth: the open-system limit**
({n_default} shells, `continuum.shell_model.default_n_shells`: the smallest depth whose packed inlet
jam leaks at least Q_in, so the inlet can never be the bottleneck), unless stated; 30 and 60 shells
are kept as the finite-size comparison (choices and reasons: `docs/shell_model.md`). A step is
*stopped* when its outflow is <= 0.5 particles (exactly zero for the integer `particles` variant); an
avalanche is the number of particles between two stopped steps (censored ends dropped). Scale
`{scale}`, seed {seed}, {wall:.0f} s.

![Fig. 2 depth convergence](fig2_convergence.png)

**Depth convergence (issue 7).** {cfg['members']} runs x {cfg['steps']} recorded steps per r0 and depth
(default burn-in of each depth), paper variant, for every r0 of Fig. 2b/c; each statistic with a 95 %
batch-means CI (20 batches per run, batch length {batch_len} steps against tau_int below); a depth is
*within* when every statistic lies within {conv_summ.tolerance_factor.iloc[0]:.2f} x the combined CI of the
deepest system ({limit} shells; the factor makes the {conv_summ.r0_over_dr.nunique() * len(CONV_STATS)} comparisons
at one depth family-wise 95 %, Bonferroni).
Cost per run (single core, shared machine; `fig2_depth_cost.csv`):
{", ".join(f"{r.depth}: {r.wall_s:.2f} s ({r.shell_updates / r.runs:.2g} shell-updates)" for r in cost.itertuples())}.
Intermittent range (full table for every r0: `fig2_depth_convergence.csv`):

{markdown_table(conv_tab)}
Depth from which each statistic stays within its CI of the limit (NaN: only the limit itself;
`fig2_converged_depth.csv`):

{markdown_table(conv_depth)}
{"At the open-system default depth every statistic is within its CI of the limit for every r0." if not len(not_ok) else
 "At the open-system default depth some statistic is outside its tolerance of the limit at r0/dr = " +
 ", ".join(f"{r:g}" for r in not_ok.r0_over_dr) + " (see the table)."}
The deepest depth any statistic needed in the intermittent range is {need_max:.0f} shells. Outside it
(no outflow below 2.5, free flow above r_crit) nothing depends on depth. The integer variant (depths
{", ".join(str(d) if d else "open" for d in cfg['depths_particles'])}): the mean outflow at 30 shells
differs from the open system by more than 2 combined CIs at r0/dr = {", ".join(f"{r:g}" for r in q_diff) or "none"}
(`fig2_depth_convergence_particles.csv`).

*Why a shallow system is not the open one: the inlet-leak law.* With the free-space inflow a queue that
reaches the inlet packs the outermost shell (inner radius R = r0 + n - 1) to exactly rho_max, which no
interior shell reaches (an interior shell is filled by xi q min(N, A): only the fraction q of its free
space per step). A packed shell passes at most p(rho_max, R) A(R - dr) particles per step into the shell
below, p(rho_max, R) = X/(1+X), X = eps (gamma - dr/R): linear in R, ~ eps gamma pi R = 0.0126 R. Where
that is below what the exit would pass with a queue behind it, the jam front recedes from the exit by
gap propagation and ends up packed against the inlet, and the outflow of the whole system *is* the
inlet leak. Measured (`fig2_inlet_leak.csv`, every (r0, depth) where the limit is jammed and the leak is
below 0.8 of its outflow): measured / predicted = {_ranges(lk.ratio, '.3f') if len(lk) else 'n/a'} over
{len(lk)} (r0, depth) pairs (r0/dr = {", ".join(f"{r:g}" for r in sorted(lk.r0_over_dr.unique()))}; depths
{", ".join(str(int(n)) for n in sorted(lk.n_shells.unique()))}). Near the crossover (leak between 0.8 and 1 times the limit's
outflow: {", ".join(f"r0 = {a:g}, {int(b)} shells: {c:.2f} measured, {d:.2f} leak, {e:.2f} limit" for a, b, c, d, e in
zip(lx.r0_over_dr, lx.n_shells, lx.mean_outflow, lx.inlet_leak, lx.limit_outflow)) or "none"}) the packed inlet is
intermittent and the outflow lies between the leak and the limit.
Once the leak exceeds the exit-limited throughput (e.g. r0 = 5: {s_open.loc[R0_FIG2A, 'mean_outflow']:.2f} per step,
reached near {(s_open.loc[R0_FIG2A, 'mean_outflow'] / 0.01257):.0f} dr) the inlet stops mattering: that is the
convergence seen above. Since no throughput exceeds Q_in, the depth with leak >= Q_in (R >= {R0_FIG2A + sm.default_n_shells(R0_FIG2A) - 1:g} dr) is
open for every r0, which is the default. (The literal eq. `min` inflow, `inflow_rule = "eq_min"`, is not
an open boundary: it matched the limit at r0 = 5 with 30 shells by coincidence but not with 60
shells, docs/shell_model.md.)

*Autocorrelation in the limit.* tau_int of the outflow at the default depth, intermittent range:
{_ranges(tau_open, '.0f')} steps (`fig2_depth_convergence.csv`, column tau_int), against batches of
{batch_len} steps ({batch_len / max(tau_open.max(), 1):.0f} tau_int or more), so the batch-means intervals
remain valid; the deep queue does not lengthen the correlation time of the exit flow beyond that
(at 30 shells where the queue detached, r0 = 5: {cs[(cs.depth == '30') & (cs.r0_over_dr == R0_FIG2A)].tau_int.iloc[0]:.0f} steps).

![Fig. 2](fig2.png)

**Fig. 2a** (r0 = 5 dr, open-system depth, {cfg['aval_members']} runs x {cfg['aval_steps']} steps per variant):
geometric (discrete exponential) fits with exact 95 % bands; the rows with depth 30 are the finite-size
comparison (paper variant, 30 shells).

{markdown_table(fit_tab)}
Full range (s >= 1): the geometric law is {_verdict(fp.p_value)} for the paper variant
(parametric-bootstrap KS with refit, p {fmt_p(fp.p_value)}, {fp.n} avalanches, mean {fp.mean:.2f}
particles, KS distance {fp.statistic:.4f}) and {_verdict(fq.p_value)} for the integer variant
(p {fmt_p(fq.p_value)}, {fq.n} avalanches, mean {fq.mean:.2f}, KS distance {fq.statistic:.4f}).
Tail s >= {TAIL_S_MIN} (refitted on the tail, as experiments do): {_verdict(tp.p_value)} for the paper
variant ({tp.n} avalanches, mean {tp.mean:.2f}, p {fmt_p(tp.p_value)}) and {_verdict(tq.p_value)} for the
integer variant ({tq.n} avalanches, mean {tq.mean:.2f}, p {fmt_p(tq.p_value)}). The largest avalanche is
{big['paper']} particles (paper variant; the full-range fit expects {big_expected['paper']:.2g} avalanches
that large or larger) and {big['particles']} (integer variant; expected {big_expected['particles']:.2g}).
Finite-size comparison, 30 shells (the jam packed at the inlet): mean {f30.mean:.2f}, KS p {fmt_p(f30.p_value)}
(full range), tail s >= {TAIL_S_MIN} p {fmt_p(t30.p_value)} ({t30.n} avalanches): the shallow system's
avalanches are {f30.mean / fp.mean:.2g} times the size of the open system's, so the verdicts below are
those of the open system.

Likelihood-ratio tests of the exponential against other laws (`comparison.stats.exponential_vs`;
Vuong's test for the non-nested power law and lognormal, the nested LR test for the stretched
exponential, whose beta = 1 is the geometric law; R > 0 favours the exponential; verdict at 5 %;
`fig2a_lrt.csv`):

{markdown_table(lrt)}
Paper variant, full range: {_lrt_sentence(lrt, 'paper', 1)}. Paper variant, s >= {TAIL_S_MIN}:
{_lrt_sentence(lrt, 'paper', TAIL_S_MIN)}. Integer variant, full range: {_lrt_sentence(lrt, 'particles', 1)}.
Integer variant, s >= {TAIL_S_MIN}: {_lrt_sentence(lrt, 'particles', TAIL_S_MIN)}.

{_claim_text(fits, tails, lrt, fmt_p)}

**Fig. 2b/2c** (the runs of the depth study: {cfg['members']} seeds x {cfg['steps']} steps per point; error
bars: standard error over seeds; a run is *free flow* when its mean outflow is Q_in within 5 %, *jammed*
when it flows but less; dashed: 30 and 60 shells, paper variant).
{_regime_text(summ, 'paper', 'Paper variant')} {_regime_text(summ, 'particles', 'Integer variant')}
The expected boundaries are 1/gamma = 2.5 (p(rho_max, r0) = 0 at the exit interface: the clogged
state is absorbing, tested) and r_crit(Q_in) = 16/pi dr = {R_CRIT_QIN:.2f} dr, above which a stationary
free flow carrying Q_in exists (for Q_in = 4 the paper's "large outlets"). Above r_crit(Q_in) the jam
is bistable (started from a full jam, r0 = 6 and 8 stay jammed, docs/shell_model.md): noise can start
a jam that never clears, so where free flow begins depends on the noise and the run length.
{shift}The reason is the noise, not the mean flux: in stationary free flow at r0 = {fl.loc['paper', 'r0_over_dr']:g} dr the
first shell's fill fraction N/capacity is {fl.loc['paper', 'fill_mean']:.3f} +- {fl.loc['paper', 'fill_std']:.3f}
(max {fl.loc['paper', 'fill_max']:.2f}) in the paper variant and {fl.loc['particles', 'fill_mean']:.3f} +-
{fl.loc['particles', 'fill_std']:.3f} (max {fl.loc['particles', 'fill_max']:.2f}) in the integer variant
(`shell_free_flow_fluctuations.csv`). In the paper variant only the coordination draw is random
(J = q min(N, A) k/N, k ~ Binomial(N, p), p close to 1 in free flow, so Var J ~ q^2 N p (1 - p) is
small); in the integer variant every particle also draws whether it finds a free slot
(Binomial(m, p q), Var ~ m p q (1 - p q)), on integer counts of a few particles, and the exit
releases Binomial numbers. These fluctuations fill the first shell now and then, p drops to
p(rho_max) and the bistable jam takes over; the further above r_crit(Q_in), the rarer (times to the
first jam: docs/shell_model.md). {q_free_txt}

In the open system the intermittent range is exit-controlled throughout: at r0 = 5 dr the mean outflow
is {s_open.loc[R0_FIG2A, 'mean_outflow']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'mean_outflow']:.2f}), the stopped fraction
{s_open.loc[R0_FIG2A, 'stopped_fraction']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'stopped_fraction']:.2f}), std/mean
{s_open.loc[R0_FIG2A, 'relative_std']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'relative_std']:.2f}). The paper does not
give its system depth; its three regimes and boundaries (2.5 and 16/pi) are reproduced, the numbers are
those of the open system.

*The same geometry for the hopper and the crowd* (docs/shell_model.md): a silo with a free surface and
re-injection corresponds to the open-system depth (its discharge does not depend on the fill height,
and a shell model cut at the fill height H would be limited by its packed inlet wherever
inlet_leak(H) is below the exit's throughput, H < ~{(s_open.loc[R0_FIG2A, 'mean_outflow'] / 0.01257):.0f} d at r0 = 5 d); a room
emptied without inflow corresponds to its physical depth, n_shells = (R_room - r0)/dr, with the inflow
effect off and the measured initial occupancy.

![accuracy versus cost](accuracy_shell.png)

**What accuracy costs (run length).** Left: 95 % CI half-width of the mean outflow at r0 = 5 dr, open-system depth, by batch means
(20 batches, valid once a batch is much longer than the integrated autocorrelation time
tau_int ~ {ci_summ.tau_int.iloc[-1]:.0f} steps), with the naive iid interval for comparison (too small by
sqrt(tau_int)), and the CI of the mean avalanche size (batch means over consecutive avalanches, and
the exact geometric interval, which assumes independent geometric sizes); all fall as steps^(-1/2)
once batches are long, so one more digit costs 100 times the steps. Middle: the same against wall
time per run (open-system depth, its burn-in of ~1.1e4 steps included, compiled kernel). Right: deterministic limit
(xi = 1) against the continuum rho_-(r, Q_in) at fixed geometry r0 = 2, inlet 12, r_crit = 1: L1 error
versus dr and wall time (best of 5 after a warm-up run), observed order {order:.2f} (first-order monotone
flux (1 - rho_d) rho_u). The work (shells x steps) grows as dr^-{work:.2f}; the measured wall time as
dr^-{cost_all:.2f} (least squares over dr = {conv.dr.max():g} ... {conv.dr.min():g}, {conv.wall_s.iloc[0] * 1e3:.2f} to
{conv.wall_s.iloc[-1] * 1e3:.2f} ms per run) and as dr^-{cost_fine:.2f} between the two finest: at coarse dr the
fixed cost per run (Python set-up, geometry table) is a large part of the time, so the cost approaches
the work's dr^-2 only at fine dr ({conv.shell_updates_per_s.iloc[0]:.1e} to {conv.shell_updates_per_s.iloc[-1]:.1e}
shell-updates/s). The L-infinity error does not converge
({conv.linf.iloc[-1]:.4f} for every dr, at the first shell): eq. `eleven` lets the half-disc leave at
2 r0 rho0 v0 (no (1 - rho) factor), so its stationary density is Q_in/(2 r0 v0), not rho_-(r0), and the
first shell adjusts to it; a one-cell boundary layer, O(dr) in L1.

**The deterministic limit in a transient** (`shell_godunov_transient.csv`): the same geometry filled
from empty (Q = pi/4, t = 6) against the continuum Godunov solver on the same cells. Behind the front
the difference falls like dr ({trans.l1_behind_front.iloc[0]:.1e} to {trans.l1_behind_front.iloc[-1]:.1e}); at the
front it does not ({trans.l1_front.iloc[0]:.1e} to {trans.l1_front.iloc[-1]:.1e}, against an L1 norm of
{trans.l1_norm.iloc[-1]:.2f}): the entropy solution is a rarefaction fan into vacuum, but with dt = dr/v0 a
shell in front of an empty shell passes all its particles on in one step, so the shell model moves
a jump at exactly v0 (leading edge at {trans.front_shell.iloc[-1]:.3f}, fan edge {trans.front_exact.iloc[-1]:.3f}).
The paper's discretisation reproduces the continuum's stationary states and smooth parts, not its
fans into empty space (docs/shell_model.md).

{markdown_table(ci_summ)}
{markdown_table(conv)}
{markdown_table(trans)}
"""
    summary = {
        "fig2a_paper_mean": fp.mean, "fig2a_paper_ci": list(fp.ci), "fig2a_paper_p_value": fp.p_value,
        "fig2a_paper_n": fp.n, "fig2a_particles_mean": fits["particles"].mean,
        "fig2a_particles_p_value": fits["particles"].p_value,
        "fig2a_paper_tail_mean": tails["paper"].mean, "fig2a_paper_tail_p_value": tails["paper"].p_value,
        "fig2a_particles_tail_p_value": tails["particles"].p_value,
        "fig2a_lrt_favoured": {f"{v}_s{s}_{a}": f for v, s, a, f in
                               zip(lrt.variant, lrt.s_min, lrt.alternative, lrt.favoured)},
        "free_flow_from_r0_over_dr_paper": bp["free_min"], "free_flow_from_r0_over_dr_particles": bq["free_min"],
        "continuum_limit_wall_exponent": cost_all,
        "clog_threshold_r0_over_dr": 2.5, "r_crit_qin_over_dr": R_CRIT_QIN,
        "continuum_limit_order": order, "continuum_limit_l1_finest": float(conv.l1.iloc[-1]),
        "godunov_transient_l1_front_finest": float(trans.l1_front.iloc[-1]),
        "godunov_transient_l1_behind_front_finest": float(trans.l1_behind_front.iloc[-1]),
        "mean_outflow_r0_5_30_shells": float(s30.loc[5.0, "mean_outflow"]),
        "mean_outflow_r0_5_open": float(s_open.loc[5.0, "mean_outflow"]),
        "stopped_fraction_r0_5_open": float(s_open.loc[5.0, "stopped_fraction"]),
        "relative_std_r0_5_open": float(s_open.loc[5.0, "relative_std"]),
        "open_depth_all_within_ci": bool(len(not_ok) == 0),
        "converged_depth_max_intermittent": float(need_max),
        "tau_int_open_max": float(tau_open.max()) if len(tau_open) else math.nan,
        "inlet_leak_ratio_range": [float(lk.ratio.min()), float(lk.ratio.max())] if len(lk) else [],
        "inlet_leak_pairs": int(len(lk)),
        "wall_time_s": wall,
    }
    return ReportSection(title="Stochastic shell model: Fig. 2 and its cost", markdown=md, key="shell",
                         summary=summary, files=files)
