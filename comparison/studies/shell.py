"""Fig. 2 of the paper from the stochastic shell model, and what its accuracy costs.

Data functions (DataFrames with documented columns; drawing is in :mod:`figures.fig2` and
:mod:`figures.accuracy_shell`, the analyses of the runs in :mod:`comparison.analysis.shell`, the
section's text in :mod:`comparison.reports.shell`):

- :func:`avalanche_data` -- Fig. 2a: avalanche sizes at r0 = 5 dr pooled over seeds, the geometric
  (discrete exponential) fit of :func:`comparison.stats.exponential_gof`.
- :func:`regime_data` -- Fig. 2b/2c: std/mean of the outflow and the fraction of stopped steps
  versus r0/dr, one row per (variant, n_shells, r0/dr, member).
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

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, section_start
from continuum import shell_model as sm
from comparison.analysis.shell import (CONV_STATS, R0_FIG2A, R_CRIT_QIN, TAIL_S_MIN, batch_means_ci, batch_statistics,
                                       converged_depths, integrated_autocorr_time, leak_check, likelihood_ratio_table,
                                       outflow_avalanches, summarize_convergence, summarize_regimes)
from comparison.reports.shell import shell_section

__all__ = ["SCALES", "avalanche_data", "regime_data", "free_flow_fluctuations", "ci_versus_steps", "continuum_limit",
           "godunov_transient", "depth_convergence", "reproduce"]

# Depths of the convergence study: n_shells, None = the open-system default
# (continuum.shell_model.default_n_shells, ~320 shells for Fig. 2); the last one is the limit the
# others are compared with.
SCALES = {
    "quick": dict(
        aval_members=4, aval_steps=40_000, n_resamples=499,
        r0_grid=[1.5, 2.0, 2.5, 2.6, 2.75, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0, 10.0],
        # depth 640 and 1e5 steps are the full scale's; the limit here is the open system. Depth 120 (as
        # costly as the open system) only where 60 is not yet converged (issue 28's budget: -22 CPU-s)
        members=3, steps=15_000, depths=[30, 60, 120, None], depths_adaptive_from=120, depths_particles=[30, None],
        ci_steps=[1_000, 3_000, 10_000, 30_000], ci_members=3,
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
            s = outflow_avalanches(res.outflow, threshold)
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
            s = outflow_avalanches(res.outflow, sm.STOP_THRESHOLD)
            if s.size >= 2:
                fit = exponential_gof(s, n_resamples=0)
                cg, ma = 0.5 * (fit.ci[1] - fit.ci[0]), fit.mean
            else:
                cg, ma = math.nan, math.nan
            ca = batch_means_ci(s, n_batches=20)[1] if s.size >= 40 else math.nan
            rows.append(dict(steps=int(n), member=i, wall_s=wall, mean_outflow=mean, ci_outflow=half,
                             naive_ci_outflow=1.96 * res.outflow.std() / math.sqrt(n),
                             tau_int=integrated_autocorr_time(res.outflow, max_lag=min(2000, int(n) // 4)),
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


_BATCH_COLUMNS = ["depth", "r0_over_dr", "n_shells", "member", "batch", *CONV_STATS, "tau_int"]


def depth_convergence(*, seed: int, r0_grid, depths, members: int, steps: int, variant: str = "paper",
                      n_batches: int = 20, workers: int | None = None, adaptive_from: int | None = None,
                      limit: str = "open",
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

    ``adaptive_from`` (an int): the depths >= it are run, shallow to deep and after all the others,
    only at the r0/dr where the next shallower depth is not yet within its CI of ``limit`` in every
    statistic (:func:`comparison.analysis.shell.summarize_convergence`, its Bonferroni factor over the
    whole grid). Each (r0, member) keeps its seed at every depth, so a point that is run gives the
    same numbers as with the full grid; a point that is skipped is taken as converged from there on,
    which is what :func:`~comparison.analysis.shell.converged_depths` reads from it.
    """
    progress = progress or silent()
    workers = sm.default_workers() if workers is None else workers
    rows, cost, runs = [], [], []
    depths = list(depths)
    fixed = [d for d in depths if adaptive_from is None or d is None or d < adaptive_from]
    deep = sorted(d for d in depths if d not in fixed)
    if deep and limit not in ["open" if d is None else str(int(d)) for d in fixed]:
        raise ValueError(f"limit: {limit!r} must be one of the depths below adaptive_from={adaptive_from}")
    pending = list(r0_grid)
    for a, d in enumerate(fixed + deep):
        label = "open" if d is None else str(int(d))
        if d in deep:
            # the next shallower depth's verdict per r0 decides whether this one is needed
            prev = max(x for x in fixed + deep[:deep.index(d)] if x is not None)
            summ = summarize_convergence(pd.DataFrame(rows, columns=_BATCH_COLUMNS), pd.DataFrame(cost), limit=limit)
            at = summ[summ.depth == str(int(prev))]
            ok = at[[c + "_ok" for c in CONV_STATS]].all(axis=1)
            pending = [r0 for r0 in pending if not bool(ok[at.r0_over_dr == r0].all())]
            if not pending:
                continue
        t0 = time.perf_counter()
        updates = 0
        nrun = 0
        for r0, i, res in sm.ensemble_runs(r0_over_dr=pending if d in deep else r0_grid, members=members, seed=seed,
                                           steps=steps, variant=variant, n_shells=d, workers=workers):
            n = res.params["n_shells"]
            updates += (n + 1) * (steps + res.params["burn_in"])
            nrun += 1
            b = batch_statistics(res.outflow, n_batches)
            tau = integrated_autocorr_time(res.outflow, max_lag=min(5000, steps // 4))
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
    batches = pd.DataFrame(rows, columns=_BATCH_COLUMNS)
    cost, runs = pd.DataFrame(cost), pd.DataFrame(runs)
    if deep:  # the tables in the order of ``depths``, as without adaptive_from
        rank = {("open" if d is None else str(int(d))): k for k, d in enumerate(depths)}
        batches, cost, runs = (t.iloc[t.depth.map(rank).argsort(kind="stable")].reset_index(drop=True)
                               for t in (batches, cost, runs))
    return batches, cost, runs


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


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006,
              progress: Progress | None = None) -> ReportSection:
    """Write Fig. 2 (a, b, c), the accuracy-versus-cost figure and their CSV tables; return the section."""
    from figures.accuracy_shell import draw_accuracy_shell
    from figures.fig2 import draw_fig2
    from figures.fig2_convergence import draw_fig2_convergence

    cfg, progress, out = section_start(out_dir, scale=scale, scales=SCALES, progress=progress)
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
                                              steps=cfg["steps"], adaptive_from=cfg.get("depths_adaptive_from"),
                                              limit=limit, progress=progress.sub(0.15, 0.65))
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

    return shell_section(cfg=cfg, ci_summ=ci_summ, conv=conv, conv_depth=conv_depth, conv_summ=conv_summ,
                         conv_summ_q=conv_summ_q, cost=cost, files=files, fit_tab=fit_tab, fits=fits, fits30=fits30,
                         fluct=fluct, leak=leak, limit=limit, lrt=lrt, scale=scale, seed=seed, sizes=sizes, summ=summ,
                         t_start=t_start, tails=tails, trans=trans)
