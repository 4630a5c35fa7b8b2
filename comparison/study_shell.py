"""Fig. 2 of the paper from the stochastic shell model, and what its accuracy costs.

Data functions (DataFrames with documented columns; drawing is in :mod:`figures.fig2` and
:mod:`figures.accuracy_shell`):

- :func:`avalanche_data` -- Fig. 2a: avalanche sizes at r0 = 5 dr pooled over seeds, the geometric
  (discrete exponential) fit of :func:`comparison.stats.exponential_gof`.
- :func:`regime_data` -- Fig. 2b/2c: std/mean of the outflow and the fraction of stopped steps
  versus r0/dr, one row per (variant, n_shells, r0/dr, member).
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

from comparison.progress import Progress, silent
from comparison.report import ReportSection, markdown_table
from continuum import shell_model as sm

__all__ = ["SCALES", "avalanche_data", "regime_data", "summarize_regimes", "batch_means_ci",
           "ci_versus_steps", "continuum_limit", "godunov_transient", "reproduce"]

R0_FIG2A = 5.0
TAIL_S_MIN = 5
Q_IN = 4.0
R_CRIT_QIN = 4.0 * Q_IN / math.pi  # r_crit(Q_in)/dr = Q_in/(pi q_max) with q_max = 1/4

SCALES = {
    "quick": dict(
        aval_members=4, aval_steps=40_000, n_resamples=499,
        r0_grid=[1.0, 1.5, 2.0, 2.25, 2.5, 2.6, 2.75, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0, 10.0, 12.0],
        members=8, steps=20_000, n_shells_alt=60,
        ci_steps=[1_000, 3_000, 10_000, 30_000, 100_000, 300_000], ci_members=4,
        dr_list=[0.2, 0.1, 0.05, 0.025, 0.0125],
    ),
    "full": dict(
        aval_members=20, aval_steps=200_000, n_resamples=999,
        r0_grid=[1.0, 1.5, 2.0, 2.25, 2.4, 2.5, 2.55, 2.6, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75,
                 5.0, 5.25, 5.5, 6.0, 6.5, 7.0, 8.0, 9.0, 10.0, 12.0, 15.0],
        members=10, steps=200_000, n_shells_alt=60,
        ci_steps=[1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000], ci_members=8,
        dr_list=[0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625, 0.003125],
    ),
}


def _sizes(outflow: np.ndarray, threshold: float) -> np.ndarray:
    """Avalanche sizes (particles between stops, censored ends dropped), rounded to whole particles.

    For the ``paper`` variant the outflow is continuous; every flowing step carries > 0.5
    particles, so a rounded avalanche has >= 1 particle.
    """
    from comparison.avalanches import avalanche_sizes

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
    """Fig. 2b/2c data: one row per run, columns ``variant``, ``n_shells`` (0 = default), then
    :data:`continuum.shell_model.ENSEMBLE_COLUMNS`. ``kwargs`` go to
    :func:`continuum.shell_model.run_ensemble` (e.g. ``workers``; default all cores)."""
    progress = progress or silent()
    parts = []
    combos = [(v, n) for v in variants for n in n_shells_list]
    for c, (v, n) in enumerate(combos):
        df = sm.run_ensemble(r0_over_dr=r0_grid, members=members, seed=seed, steps=steps, variant=v,
                             n_shells=n, progress=progress.sub(c / len(combos), (c + 1) / len(combos)), **kwargs)
        df.insert(0, "n_shells", 0 if n is None else int(n))
        df.insert(0, "variant", v)
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def summarize_regimes(df: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard error over members of ``relative_std`` and ``stopped_fraction``.

    Columns: ``variant``, ``n_shells``, ``r0_over_dr``, ``members``, ``mean_outflow``,
    ``relative_std``, ``relative_std_se``, ``stopped_fraction``, ``stopped_fraction_se``,
    ``members_flowing`` (runs with a non-zero mean outflow; relative_std is averaged over them).
    """
    def se(x):
        x = x.dropna()
        return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else math.nan

    g = df.groupby(["variant", "n_shells", "r0_over_dr"], sort=True)
    out = g.agg(members=("member", "size"), mean_outflow=("mean_outflow", "mean"),
                relative_std=("relative_std", "mean"), relative_std_se=("relative_std", se),
                stopped_fraction=("stopped_fraction", "mean"), stopped_fraction_se=("stopped_fraction", se),
                members_flowing=("relative_std", lambda x: int(x.notna().sum())))
    return out.reset_index()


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
                    transits: int = 6) -> pd.DataFrame:
    """Deterministic limit xi = 1 against the continuum stationary profile rho_-(r, Q_in) (eq. ``dens``).

    Fixed physical geometry (r0, r_in in units where v0 = rho_max = f = 1, Q_in = pi r_crit / 4);
    shell units r0/dr, n_shells = (r_in - r0)/dr, q_in = Q_in/dr particles per step (rho_max = 1/dr^2).
    Columns: ``dr``, ``n_shells``, ``steps``, ``l1`` (sum over shells |rho_k - rho_-(r_k)| dr),
    ``linf``, ``outflow_error`` (|Q_out - Q_in| / Q_in at the end), ``wall_s``, ``shell_updates_per_s``.
    """
    from continuum.analytic import rho_stationary

    Q = math.pi * r_crit / 4.0
    sm.run(r0_over_dr=10, n_shells=5, steps=2, burn_in=2, seed=0, coordination_noise=False)  # compile
    rows = []
    for h in dr_list:
        n = int(round((r_in - r0) / h))
        steps = transits * n
        t0 = time.perf_counter()
        res = sm.run(r0_over_dr=r0 / h, n_shells=n, q_in=Q / h, steps=1, burn_in=steps, seed=0,
                     coordination_noise=False, initial="empty")
        wall = time.perf_counter() - t0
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


def _regime_text(summ: pd.DataFrame) -> str:
    """The three regimes as measured (paper variant, default depth), boundaries located on the grid."""
    p = summ[(summ.variant == "paper") & (summ.n_shells == 0)].sort_values("r0_over_dr")
    none = p[p.members_flowing == 0]
    smooth = p[p.stopped_fraction == 0.0]
    # the smooth regime: from the smallest r0 after which no run had a stopped step
    r_s = math.inf
    for r in p.r0_over_dr[::-1]:
        if r in set(smooth.r0_over_dr):
            r_s = r
        else:
            break
    inter = p[(p.members_flowing > 0) & (p.r0_over_dr < r_s)]
    parts = []
    if len(none):
        parts.append(f"no outflow in any run for r0/dr <= {none.r0_over_dr.max():g}")
    if len(inter):
        parts.append(f"intermittent for {inter.r0_over_dr.min():g} <= r0/dr <= {inter.r0_over_dr.max():g} "
                     f"(std/mean {inter.relative_std.min():.2f}-{inter.relative_std.max():.2f}, stopped fraction "
                     f"{inter.stopped_fraction.min():.2f}-{inter.stopped_fraction.max():.2f})")
    if math.isfinite(r_s):
        sm_ = p[p.r0_over_dr >= r_s]
        parts.append(f"smooth for r0/dr >= {r_s:g} (no stopped step in any run, std/mean "
                     f"{sm_.relative_std.min():.3f}-{sm_.relative_std.max():.3f})")
    return "Paper variant, 30 shells: " + "; ".join(parts) + "."


def _tail_verdict(t) -> str:
    if t.p_value > 0.05:
        return "The exponential tail of Fig. 2a comes out; the small avalanches deviate from it."
    return (f"With {t.n} tail avalanches even the paper variant's tail is distinguishable from a geometric "
            f"law (KS distance {t.statistic:.4f}), although it is a straight line in the plot to the eye.")


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006,
              progress: Progress | None = None) -> ReportSection:
    """Write Fig. 2 (a, b, c), the accuracy-versus-cost figure and their CSV tables; return the section."""
    from figures.accuracy_shell import draw_accuracy_shell
    from figures.fig2 import draw_fig2

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: one of {', '.join(map(repr, SCALES))}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    files: list[str] = []

    sizes, fits = avalanche_data(seed=seed, members=cfg["aval_members"], steps=cfg["aval_steps"],
                                 n_resamples=cfg["n_resamples"], progress=progress.sub(0.0, 0.15))
    reg = regime_data(seed=seed, r0_grid=cfg["r0_grid"], members=cfg["members"], steps=cfg["steps"],
                      progress=progress.sub(0.15, 0.55))
    reg_alt = regime_data(seed=seed, r0_grid=cfg["r0_grid"], members=cfg["members"], steps=cfg["steps"],
                          variants=("paper",), n_shells_list=(cfg["n_shells_alt"],), progress=progress.sub(0.55, 0.75))
    reg = pd.concat([reg, reg_alt], ignore_index=True)
    summ = summarize_regimes(reg)
    ci = ci_versus_steps(seed=seed, steps_list=cfg["ci_steps"], members=cfg["ci_members"],
                         progress=progress.sub(0.75, 0.95))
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
    fit_tab = pd.DataFrame([dict(variant=v, s_min=f.s_min, n=f.n, mean=f.mean, ci_lo=f.ci[0], ci_hi=f.ci[1],
                                 lam=f.lam, ks=f.statistic, p_value=f.p_value)
                            for d in (fits, tails) for v, f in d.items()])
    ci_summ = ci.groupby("steps").agg(wall_s=("wall_s", "mean"), ci_outflow=("ci_outflow", "mean"),
                                      naive_ci_outflow=("naive_ci_outflow", "mean"),
                                      spread_of_means=("mean_outflow", "std"), tau_int=("tau_int", "mean"),
                                      n_avalanches=("n_avalanches", "mean"),
                                      ci_avalanche=("ci_avalanche", "mean"),
                                      ci_avalanche_geom=("ci_avalanche_geom", "mean")).reset_index()
    for name, df in [("fig2a_sizes.csv", fig2a), ("fig2a_fit.csv", fit_tab), ("fig2bc_runs.csv", reg),
                     ("fig2bc.csv", summ), ("shell_ci_vs_steps_runs.csv", ci), ("shell_ci_vs_steps.csv", ci_summ),
                     ("shell_continuum_limit.csv", conv), ("shell_godunov_transient.csv", trans)]:
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_fig2(fig2a, fits, summ, out / "fig2.png", r0_fig2a=R0_FIG2A, r_crit_qin=R_CRIT_QIN, tail_fits=tails)
    draw_accuracy_shell(ci, conv, out / "accuracy_shell.png")
    files += ["fig2.png", "accuracy_shell.png"]

    fp = fits["paper"]
    # convergence order from the last two resolutions
    order = float(np.log(conv.l1.iloc[-2] / conv.l1.iloc[-1]) / np.log(conv.dr.iloc[-2] / conv.dr.iloc[-1]))
    s30 = summ[(summ.variant == "paper") & (summ.n_shells == 0)].set_index("r0_over_dr")
    s60 = summ[(summ.variant == "paper") & (summ.n_shells == cfg["n_shells_alt"])].set_index("r0_over_dr")
    wall = time.perf_counter() - t_start
    md = f"""
Stochastic shell model (eqs. `min`, `eleven`) with the paper's parameters beta = 3, gamma = 2/5,
epsilon = 0.01, Q_in = 4/dt, shell units dr = dt = v0 = rho_max = 1; p from the sending shell, binomial
N = max(1, round(N)), inflow min(Q_in dt, free space), start empty, 30 shells unless stated
(choices and reasons: `docs/shell_model.md`). A step is *stopped* when its outflow is <= 0.5
particles (exactly zero for the integer `particles` variant); an avalanche is the number of
particles between two stopped steps (censored ends dropped). Scale `{scale}`, seed {seed},
{wall:.0f} s.

![Fig. 2](fig2.png)

**Fig. 2a** (r0 = 5 dr, {cfg['aval_members']} runs x {cfg['aval_steps']} steps per variant): geometric
(discrete exponential) fits with exact 95 % bands.

{markdown_table(fit_tab)}
The geometric law is {'not rejected' if fp.p_value > 0.05 else 'rejected'} for the paper variant
(parametric-bootstrap KS with refit, p = {fp.p_value:.3f}, {fp.n} avalanches, mean {fp.mean:.2f}
particles) and {'not rejected' if fits['particles'].p_value > 0.05 else 'rejected'} for the integer
variant (p = {fits['particles'].p_value:.3f}, KS distance {fits['particles'].statistic:.4f}; with
{fits['particles'].n} avalanches the test sees deviations far below what the plot shows). The paper
variant's distribution is not one straight line: a steep part for s <~ 5 and a slower exponential
tail. Fitted on the tail s >= {TAIL_S_MIN} (experiments fit the tail too), the geometric law is
{'not rejected' if tails['paper'].p_value > 0.05 else 'rejected'} for the paper variant (mean
{tails['paper'].mean:.2f}, KS p = {tails['paper'].p_value:.3f}) and
{'not rejected' if tails['particles'].p_value > 0.05 else 'rejected'} for the integer variant (KS p =
{tails['particles'].p_value:.3f}). {_tail_verdict(tails['paper'])}
The integer variant is close to one straight line over the whole range. At r0 = 5 dr the queue has detached from
the exit (below), so these avalanches are released by the jam at the inlet.

**Fig. 2b/2c** ({cfg['members']} seeds x {cfg['steps']} steps per point; error bars: standard error over
seeds). {_regime_text(summ)}
The expected boundaries are 1/gamma = 2.5 (p(rho_max, r0) = 0 at the exit interface: the clogged
state is absorbing, tested) and r_crit(Q_in) = 16/pi dr = {R_CRIT_QIN:.2f} dr, above which a stationary
free flow carrying Q_in exists (for Q_in = 4 the paper's "large outlets"). Just above r_crit(Q_in) the
noise can still start a jam that never clears (the jam is bistable: started from a full jam, r0 = 6
and 8 stay jammed, docs/shell_model.md), so where the smooth regime begins depends on the run length.

*What does not match a naive reading:* inside the intermittent range the queue does not stay at the
exit for r0/dr >~ 3.5. Gaps run upstream through the jam (speed eps(gamma - dr/r)), the jam front
recedes, and the jam ends up at the inlet, where the full outermost shell leaks
p(rho_max, R) A(R - dr) particles per step (tested: agrees within 6 %). The outflow statistics there
depend on the depth of the system: at r0 = 5 dr the mean outflow is {s30.loc[5.0, 'mean_outflow']:.2f}
with 30 shells and {s60.loc[5.0, 'mean_outflow']:.2f} with {cfg['n_shells_alt']} shells, the stopped fraction
{s30.loc[5.0, 'stopped_fraction']:.2f} vs {s60.loc[5.0, 'stopped_fraction']:.2f} (dashed curves). The paper
does not give its system depth, so Fig. 2b/c are reproduced qualitatively (three regimes, boundaries
at 2.5 and 16/pi), not as numbers.

![accuracy versus cost](accuracy_shell.png)

**What accuracy costs.** Left: 95 % CI half-width of the mean outflow at r0 = 5 dr by batch means
(20 batches, valid once a batch is much longer than the integrated autocorrelation time
tau_int ~ {ci_summ.tau_int.iloc[-1]:.0f} steps), with the naive iid interval for comparison (too small by
sqrt(tau_int)), and the CI of the mean avalanche size (batch means over consecutive avalanches, and
the exact geometric interval, which assumes independent geometric sizes); all fall as steps^(-1/2)
once batches are long, so one more digit costs 100 times the steps. Middle: the same against wall
time per run (burn-in of ~8000 steps included, compiled kernel). Right: deterministic limit
(xi = 1) against the continuum rho_-(r, Q_in) at fixed geometry r0 = 2, inlet 12, r_crit = 1: L1 error
versus dr and wall time, observed order {order:.2f} (first-order monotone flux (1 - rho_d) rho_u); the
cost grows as dr^-2 (shells x steps). The L-infinity error does not converge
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
        "clog_threshold_r0_over_dr": 2.5, "r_crit_qin_over_dr": R_CRIT_QIN,
        "continuum_limit_order": order, "continuum_limit_l1_finest": float(conv.l1.iloc[-1]),
        "godunov_transient_l1_front_finest": float(trans.l1_front.iloc[-1]),
        "godunov_transient_l1_behind_front_finest": float(trans.l1_behind_front.iloc[-1]),
        "mean_outflow_r0_5_30_shells": float(s30.loc[5.0, "mean_outflow"]),
        "mean_outflow_r0_5_alt_shells": float(s60.loc[5.0, "mean_outflow"]),
        "wall_time_s": wall,
    }
    return ReportSection(title="Stochastic shell model: Fig. 2 and its cost", markdown=md, key="shell",
                         summary=summary, files=files)
