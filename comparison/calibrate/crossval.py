"""Cross-validation: the shell model run with the fitted p(rho, r) against the discrete record.

The shell model (``continuum.shell_model``, eqs. ``min``, ``eleven``) is run in shell units with
the fitted beta, gamma, epsilon, the same geometry (r0/Delta r, f, the recorded number of
shells) and the same feeding (a draining crowd: the measured initial shell occupancies and no
inflow; a fed hopper: inflow Q_in Delta t), one step = Delta t. The discrete record is put on the
same clock: its exits binned into steps of Delta t give an outflow series like the shell model's.

Compared (each with an effect size and an interval, never a bare p-value):

- avalanche sizes (maximal runs of steps with outflow > 0, censored first/last dropped) with
  :func:`comparison.stats.two_sample`: ratio of means model/discrete and its bootstrap interval;
- the time lapses between exits: lengths of the maximal runs of steps without an exit
  (:func:`stopped_runs`), ratio of means model/discrete with two_sample's interval;
- the outflow's std/mean and the stopped fraction (Fig. 2b/c): model minus discrete with a
  bootstrap interval over the discrete record's time blocks (model runs are long, their error
  is included by resampling the model replicates);
- the mean outflow per step;
- p itself: observed moved/n in density x radius bins (Wilson intervals) against the fitted P.

Verdict words: ``"consistent"`` when the 95 % interval of the difference (or of log of the ratio)
contains 0 *and* lies within the equivalence margin (ratio in [0.8, 1.25], difference in
[-0.1, 0.1]); ``"differs"`` when it excludes 0; ``"inconclusive"`` otherwise (too few data to
tell: "not significant" is not "agrees").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from comparison.calibrate.fit import PFit, _gap_factor

__all__ = ["predicted_P", "binned_p", "density_profiles", "outflow_steps", "flowing_runs", "stopped_runs",
           "compare_outflows", "verdict_ratio",
           "verdict_difference", "shell_with_fit", "quasi_stationary_window",
           "quasi_stationary_profiles", "RATIO_MARGIN", "DIFF_MARGIN", "Comparison"]

RATIO_MARGIN = (0.8, 1.25)
DIFF_MARGIN = 0.1


def predicted_P(transitions: pd.DataFrame, fit: PFit) -> np.ndarray:
    """Per row, the fitted probability of a move under the fit's observation model."""
    p = fit.p(transitions["density"].to_numpy(float), transitions["r"].to_numpy(float))
    if fit.observation == "gap":
        p = p * _gap_factor(transitions, transitions["n"].to_numpy(float), fit.rho_max)
    return p


def binned_p(transitions: pd.DataFrame, fit: PFit, *, n_density_bins: int = 10, n_r_bands: int = 3) -> pd.DataFrame:
    """Observed moved/n against the fitted P in bins of density/rho_max and radius bands.

    Columns: ``r_band`` (label), ``fill_lo``, ``fill_hi``, ``fill`` (n-weighted mean density/rho_max),
    ``n``, ``moved``, ``p_obs``, ``p_lo``, ``p_hi`` (Wilson 95 %), ``p_fit`` (n-weighted mean fitted P),
    ``z`` ((moved - sum n P)/sqrt(sum n P (1-P)); binomial scale, no dispersion correction).
    """
    tr = transitions[(transitions["shell"] >= 1) & (transitions["n"] >= 1)]
    fill = np.minimum(tr["density"].to_numpy(float) / fit.rho_max, 1.0)
    P = predicted_P(tr, fit)
    r = tr["r"].to_numpy(float)
    edges_r = np.unique(np.quantile(r, np.linspace(0, 1, n_r_bands + 1)))
    band = np.clip(np.searchsorted(edges_r, r, side="right") - 1, 0, max(edges_r.size - 2, 0))
    fb = np.minimum((fill * n_density_bins).astype(int), n_density_bins - 1)
    n = tr["n"].to_numpy(float)
    k = tr["moved"].to_numpy(float)
    df = pd.DataFrame({"band": band, "fb": fb, "n": n, "moved": k, "nf": n * fill, "nP": n * P,
                       "nPQ": n * P * (1 - P)})
    g = df.groupby(["band", "fb"]).sum().reset_index()
    z = stats.norm.ppf(0.975)
    ph = g["moved"] / g["n"]
    den = 1 + z * z / g["n"]
    centre = (ph + z * z / (2 * g["n"])) / den
    half = z * np.sqrt(ph * (1 - ph) / g["n"] + z * z / (4 * g["n"] ** 2)) / den
    labels = [f"{edges_r[b] / fit.dr:.3g}-{edges_r[min(b + 1, edges_r.size - 1)] / fit.dr:.3g}" for b in g["band"]]
    return pd.DataFrame({
        "r_band": labels, "fill_lo": g["fb"] / n_density_bins, "fill_hi": (g["fb"] + 1) / n_density_bins,
        "fill": g["nf"] / g["n"], "n": g["n"].astype(int), "moved": g["moved"].astype(int), "p_obs": ph,
        "p_lo": centre - half, "p_hi": centre + half, "p_fit": g["nP"] / g["n"],
        "z": (g["moved"] - g["nP"]) / np.sqrt(np.maximum(g["nPQ"], 1e-300)),
    })


def outflow_steps(exit_times: np.ndarray, *, dt: float, t_start: float, t_end: float) -> np.ndarray:
    """Exits per step of length ``dt`` over [t_start, t_end) (the discrete record on the shell clock)."""
    if not dt > 0 or not t_end > t_start:
        raise ValueError(f"outflow_steps: need dt > 0 and t_end > t_start, got dt={dt}, [{t_start}, {t_end})")
    nsteps = max(1, int(math.floor((t_end - t_start) / dt)))
    t = np.asarray(exit_times, float)
    t = t[(t >= t_start) & (t < t_start + nsteps * dt)]
    return np.bincount(((t - t_start) / dt).astype(np.int64), minlength=nsteps).astype(float)[:nsteps]


def flowing_runs(outflow: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Sizes of the maximal runs of steps with outflow > threshold, censored ends dropped."""
    from continuum.shell_model import flowing_runs as fr

    return fr(np.asarray(outflow, float), threshold)


def stopped_runs(outflow: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Lengths (in steps) of the maximal runs of steps with outflow <= threshold, censored ends
    dropped: the time lapses between exits on the shell model's clock (a lapse shorter than one
    step is not resolved)."""
    x = np.asarray(outflow, float)
    return flowing_runs((x <= threshold).astype(float), 0.5)


def verdict_ratio(lo: float, hi: float) -> str:
    """Verdict for a ratio interval (see module docstring)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "inconclusive"
    if hi < 1.0 or lo > 1.0:
        return "differs"
    if RATIO_MARGIN[0] <= lo and hi <= RATIO_MARGIN[1]:
        return "consistent"
    return "inconclusive"


def verdict_difference(lo: float, hi: float, margin: float = DIFF_MARGIN) -> str:
    """Verdict for a difference interval (see module docstring)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "inconclusive"
    if hi < 0.0 or lo > 0.0:
        return "differs"
    if -margin <= lo and hi <= margin:
        return "consistent"
    return "inconclusive"


@dataclass
class Comparison:
    """Outcome of :func:`compare_outflows`: ``table`` (one row per quantity, columns ``quantity,
    discrete, model, effect, effect_lo, effect_hi, effect_kind, verdict, n_discrete, n_model``)
    and the avalanche sizes of both sides."""

    table: pd.DataFrame
    sizes_discrete: np.ndarray
    sizes_model: np.ndarray
    extra: dict = field(default_factory=dict)


def _stat_rows(series: Sequence[np.ndarray]):
    out = []
    for x in series:
        x = np.asarray(x, float)
        m = x.mean() if x.size else math.nan
        out.append((m, x.std() / m if m > 0 else math.nan, float(np.mean(x <= 0.5)) if x.size else math.nan))
    return np.array(out)


def _blocks(x: np.ndarray, n_blocks: int) -> list[np.ndarray]:
    n_blocks = max(1, min(n_blocks, x.size // 5 or 1))
    return [b for b in np.array_split(x, n_blocks) if b.size]


def compare_outflows(discrete: Sequence[np.ndarray], model: Sequence[np.ndarray], *, seed=None,
                     n_resamples: int = 999, n_blocks: int = 10) -> Comparison:
    """Compare outflow series (exits per step) of the discrete record and of shell-model runs.

    ``discrete`` and ``model`` are lists of series (one per run). Intervals: two_sample's bootstrap
    for the avalanche-mean ratio; for std/mean, stopped fraction and mean outflow a bootstrap that
    resamples blocks (``n_blocks`` contiguous blocks per discrete run; whole model runs).
    """
    from comparison.stats import two_sample

    rng = np.random.default_rng(seed)
    d_sizes = np.concatenate([flowing_runs(x) for x in discrete]) if discrete else np.zeros(0)
    m_sizes = np.concatenate([flowing_runs(x) for x in model]) if model else np.zeros(0)
    rows = []
    # avalanche sizes
    if d_sizes.size >= 2 and m_sizes.size >= 2:
        ts = two_sample(np.round(m_sizes).astype(int), np.round(d_sizes).astype(int), seed=rng.integers(2**32),
                        n_resamples=n_resamples, s_min=1)
        lo, hi = ts.ratio_ci
        rows.append({"quantity": "avalanche mean size", "discrete": ts.mean_b, "model": ts.mean_a,
                     "effect": ts.ratio, "effect_lo": lo, "effect_hi": hi, "effect_kind": "ratio model/discrete",
                     "verdict": verdict_ratio(lo, hi), "p_value": ts.p_value,
                     "n_discrete": int(d_sizes.size), "n_model": int(m_sizes.size)})
    else:
        rows.append({"quantity": "avalanche mean size", "discrete": float(d_sizes.mean()) if d_sizes.size else math.nan,
                     "model": float(m_sizes.mean()) if m_sizes.size else math.nan, "effect": math.nan,
                     "effect_lo": math.nan, "effect_hi": math.nan, "effect_kind": "ratio model/discrete",
                     "verdict": "inconclusive", "p_value": math.nan,
                     "n_discrete": int(d_sizes.size), "n_model": int(m_sizes.size)})
    # time lapses between exits: stopped runs (steps), ratio of means with its interval
    d_lap = np.concatenate([stopped_runs(x) for x in discrete]) if discrete else np.zeros(0)
    m_lap = np.concatenate([stopped_runs(x) for x in model]) if model else np.zeros(0)
    row = {"quantity": "lapse length (steps)", "effect_kind": "ratio model/discrete",
           "n_discrete": int(d_lap.size), "n_model": int(m_lap.size)}
    if d_lap.size >= 2 and m_lap.size >= 2:
        ts = two_sample(np.round(m_lap).astype(int), np.round(d_lap).astype(int), seed=rng.integers(2**32),
                        n_resamples=n_resamples, s_min=1)
        lo, hi = ts.ratio_ci
        row.update(discrete=ts.mean_b, model=ts.mean_a, effect=ts.ratio, effect_lo=lo, effect_hi=hi,
                   verdict=verdict_ratio(lo, hi), p_value=ts.p_value)
    else:
        row.update(discrete=float(d_lap.mean()) if d_lap.size else math.nan,
                   model=float(m_lap.mean()) if m_lap.size else math.nan, effect=math.nan, effect_lo=math.nan,
                   effect_hi=math.nan, verdict="inconclusive", p_value=math.nan)
    rows.append(row)
    # std/mean, stopped fraction, mean outflow: pooled over runs; block bootstrap
    d_blocks = [b for x in discrete for b in _blocks(np.asarray(x, float), n_blocks)]
    m_runs = [np.asarray(x, float) for x in model]

    def pooled(parts):
        x = np.concatenate(parts)
        m = x.mean()
        return np.array([m, x.std() / m if m > 0 else math.nan, np.mean(x <= 0.5)])

    d_hat, m_hat = pooled(d_blocks), pooled(m_runs)
    boots = []
    for _ in range(n_resamples):
        db = [d_blocks[i] for i in rng.integers(0, len(d_blocks), len(d_blocks))]
        mb = [m_runs[i] for i in rng.integers(0, len(m_runs), len(m_runs))]
        boots.append(pooled(mb) - pooled(db))
    boots = np.array(boots)
    names = ("mean outflow per step", "outflow std/mean", "stopped fraction")
    for j, name in enumerate(names):
        diff = m_hat[j] - d_hat[j]
        b = boots[:, j][np.isfinite(boots[:, j])]
        lo, hi = (np.quantile(b, [0.025, 0.975]) if b.size > 10 else (math.nan, math.nan))
        if j == 0:
            # mean outflow: relative difference, margin 10 % of the discrete mean
            scale = d_hat[0] if d_hat[0] > 0 else math.nan
            kind, margin = "relative difference (model - discrete)/discrete", DIFF_MARGIN
            diff, lo, hi = diff / scale, lo / scale, hi / scale
        elif j == 1:
            kind, margin = "difference model - discrete", DIFF_MARGIN
        else:
            kind, margin = "difference model - discrete", 0.05
        rows.append({"quantity": name, "discrete": d_hat[j], "model": m_hat[j], "effect": diff,
                     "effect_lo": float(lo), "effect_hi": float(hi), "effect_kind": kind,
                     "verdict": verdict_difference(float(lo), float(hi), margin), "p_value": math.nan,
                     "n_discrete": int(sum(x.size for x in discrete)), "n_model": int(sum(x.size for x in model))})
    return Comparison(table=pd.DataFrame(rows), sizes_discrete=d_sizes, sizes_model=m_sizes)


def shell_with_fit(fit: PFit, *, r0_over_dr: float, n_shells: int | None, steps: int, members: int, seed: int,
                   f: float = 1.0, q_in: float = 0.0, initial_occupancy: np.ndarray | None = None,
                   burn_in: int | None = 0, variant: str = "particles", record_occupancy: bool = False):
    """Shell-model runs with the fitted p (MLE values; unidentified ones at their MLE too, flagged by
    the caller). ``q_in`` = 0 means no inflow (a draining crowd from ``initial_occupancy``).
    Returns the list of :class:`continuum.shell_model.ShellRun`. ``initial_occupancy`` is clipped to
    the cells' capacities (the fraction clipped is in ``runs[0].params['clipped']``). ``n_shells`` or
    ``burn_in`` None: the shell model's defaults (the open-system depth, docs/shell_model.md: "the
    same geometry" of a fed silo)."""
    from continuum import shell_model as sm

    x0 = None
    clipped = 0.0
    if initial_occupancy is not None:
        geo = sm.shell_geometry(r0_over_dr, n_shells, f)
        cap = geo["capacity"].to_numpy().astype(float) if variant == "particles" else geo["area"].to_numpy()
        raw = np.asarray(initial_occupancy, float)
        x0 = np.minimum(np.round(raw) if variant == "particles" else raw, cap)
        clipped = float((raw.sum() - x0.sum()) / max(raw.sum(), 1.0))
    mle = fit.mle
    runs = []
    for i in range(members):
        ss = np.random.SeedSequence(seed, spawn_key=(i,))
        kw = dict(r0_over_dr=r0_over_dr, steps=steps, seed=ss, variant=variant, beta=min(mle["beta"], 100.0),
                  gamma=min(mle["gamma"], 1e6), epsilon=min(mle["epsilon"], 1e6), q_in=max(q_in, 0.0),
                  n_shells=n_shells, burn_in=burn_in, f=f, inflow=q_in > 0, record_occupancy=record_occupancy)
        if x0 is not None:
            kw["initial_occupancy"] = x0
        res = sm.run(**kw)
        res.params["clipped"] = clipped
        runs.append(res)
    return runs


def density_profiles(shells: pd.DataFrame, run, *, rho_max: float, dr: float, q_per_step: float,
                     f: float = 1.0) -> pd.DataFrame:
    """Time-averaged density per shell: the discrete record, the shell model run with the fitted p
    (``run`` recorded with ``record_occupancy=True``) and the continuum's rho_-(r, Q) and rho_+(r, Q)
    (eq. ``dens``, :func:`continuum.analytic.rho_stationary`) at Q = the flow per step, in shell
    units (v0 = dr/dt = 1, rho_max = 1). Columns ``shell, r_over_dr, discrete, shell_model, rho_minus,
    rho_plus`` (densities / rho_max); shells present in both records only."""
    from continuum.analytic import rho_stationary

    s = shells[shells["shell"] >= 1]
    g = s.groupby("shell").agg(n=("n", "sum"), area=("area", "sum"), r=("r", "first"))
    disc = (g["n"] / g["area"]) / rho_max
    occ = run.occupancy.mean(axis=0)
    area = run.geometry["area"].to_numpy()
    model = pd.Series(occ / area, index=run.geometry["shell"].to_numpy())
    shells_both = [k for k in disc.index if k in model.index]
    r = g.loc[shells_both, "r"].to_numpy() / dr
    return pd.DataFrame({"shell": shells_both, "r_over_dr": r, "discrete": disc.loc[shells_both].to_numpy(),
                         "shell_model": model.loc[shells_both].to_numpy(),
                         "rho_minus": rho_stationary(r, q_per_step, "free", f=f),
                         "rho_plus": rho_stationary(r, q_per_step, "jammed", f=f)})


def quasi_stationary_window(exit_times: np.ndarray, *, lo: float = 0.2, hi: float = 0.8) -> tuple[float, float, float]:
    """The quasi-stationary part of a draining record: from the exit of the ``lo`` quantile of the
    people to that of the ``hi`` quantile (the first exits leave before the queue behind them has
    formed, the last ones drain a dissolving queue). Returns (t_a, t_b, Q) with Q the exits per
    unit time in between (the flow the stationary branches rho_+-(r, Q) are taken at)."""
    t = np.sort(np.asarray(exit_times, float))
    if t.size < 5:
        raise ValueError(f"exit_times: {t.size} exits; need at least 5 for a quasi-stationary window")
    ia, ib = int(math.floor(lo * (t.size - 1))), int(math.ceil(hi * (t.size - 1)))
    ta, tb = float(t[ia]), float(t[ib])
    if not tb > ta:
        raise ValueError("exit_times: the quasi-stationary window is empty (all exits at one time)")
    return ta, tb, float((ib - ia) / (tb - ta))


def quasi_stationary_profiles(shells: pd.DataFrame, exit_times: np.ndarray, runs, *, dr: float, dt: float,
                              rho_max: float, v0: float, t_shift: float = 0.0, f: float = 1.0,
                              lo: float = 0.2, hi: float = 0.8) -> tuple[pd.DataFrame, dict]:
    """Time-averaged density profiles of a draining record over its quasi-stationary window
    (:func:`quasi_stationary_window`), next to the shell model's runs with the fitted p over
    theirs and the continuum's rho_-(r, Q), rho_+(r, Q) (eq. ``dens``) in the measured units.

    ``shells`` (t, shell, r, n, area) and ``exit_times`` of the discrete record, in data units
    (r and dr in m, t in s, rho_max in 1/m^2, v0 the free speed); ``runs`` shell-model runs with
    ``record_occupancy=True`` (shell units, one step = ``dt``), started at data time ``t_shift``.
    Each record gets its own window and Q (discrete: exits per second; model: outflow per step / dt).
    The continuum's branches are evaluated at the discrete Q with v0 and rho_max as measured,
    r = the shell's mid radius. Columns ``shell, r_over_dr, discrete, shell_model, rho_minus,
    rho_plus`` (densities / rho_max; the shell model's as occupancy / capacity-area, rho_max = 1
    per dr^2 in its units) plus ``rho_minus_model``, ``rho_plus_model`` at the model's Q. The dict:
    windows, flows, mean |differences| (``mad_*``, NaN shells below r_crit left out), the number
    of shells closer to rho_+ than to rho_- (``jam_shells_*``) and the outermost of them."""
    from continuum.analytic import rho_stationary

    ta, tb, Q = quasi_stationary_window(exit_times, lo=lo, hi=hi)
    s = shells[(shells["shell"] >= 1) & (shells["t"] >= ta) & (shells["t"] <= tb)]
    g = s.groupby("shell").agg(n=("n", "sum"), area=("area", "sum"), r=("r", "first"))
    disc = (g["n"] / g["area"]) / rho_max
    occ_sum, cnt, q_model = None, 0, []
    for run in runs:
        out = np.asarray(run.outflow, float)
        cum = np.cumsum(out)
        if cum[-1] <= 0:
            continue
        a = int(np.searchsorted(cum, lo * cum[-1]))
        b = int(np.searchsorted(cum, hi * cum[-1])) + 1
        if b <= a + 1:
            continue
        block = run.occupancy[a:b]
        occ_sum = block.sum(axis=0) if occ_sum is None else occ_sum + block.sum(axis=0)
        cnt += block.shape[0]
        q_model.append(out[a:b].mean())
    if occ_sum is None:
        raise ValueError("runs: no shell-model run drained anything; no quasi-stationary window")
    area = runs[0].geometry["area"].to_numpy()
    model = pd.Series((occ_sum / cnt) / area, index=runs[0].geometry["shell"].to_numpy())
    both = [k for k in disc.index if k in model.index]
    r_mid = g.loc[both, "r"].to_numpy() + 0.5 * dr
    Qm = float(np.mean(q_model)) / dt
    prof = pd.DataFrame({
        "shell": both, "r_over_dr": r_mid / dr, "discrete": disc.loc[both].to_numpy(),
        "shell_model": model.loc[both].to_numpy(),
        "rho_minus": rho_stationary(r_mid, Q, "free", v0=v0, rho_max=rho_max, f=f) / rho_max,
        "rho_plus": rho_stationary(r_mid, Q, "jammed", v0=v0, rho_max=rho_max, f=f) / rho_max,
        "rho_minus_model": rho_stationary(r_mid, Qm, "free", v0=v0, rho_max=rho_max, f=f) / rho_max,
        "rho_plus_model": rho_stationary(r_mid, Qm, "jammed", v0=v0, rho_max=rho_max, f=f) / rho_max,
    })

    def mad(a, b):
        d = np.abs(prof[a].to_numpy() - prof[b].to_numpy())
        d = d[np.isfinite(d)]
        return float(d.mean()) if d.size else math.nan

    info = {"window_discrete": [ta, tb], "Q_discrete": Q, "Q_model": Qm, "model_steps_averaged": int(cnt),
            "mad_discrete_rho_plus": mad("discrete", "rho_plus"),
            "mad_discrete_rho_minus": mad("discrete", "rho_minus"),
            "mad_model_rho_plus": mad("shell_model", "rho_plus_model"),
            "mad_model_rho_minus": mad("shell_model", "rho_minus_model"),
            "mad_discrete_model": mad("discrete", "shell_model"), "shells": int(len(prof))}
    for who, col, sfx in (("discrete", "discrete", ""), ("model", "shell_model", "_model")):
        x = prof[col].to_numpy()
        dp, dm = np.abs(x - prof["rho_plus" + sfx].to_numpy()), np.abs(x - prof["rho_minus" + sfx].to_numpy())
        ok = np.isfinite(dp) & np.isfinite(dm)
        jam = ok & (dp < dm)
        # the shells closer to the jammed branch than to the free one, and how far out they reach
        info[f"jam_shells_{who}"] = int(jam.sum())
        info[f"jam_extent_r_over_dr_{who}"] = float(prof["r_over_dr"].to_numpy()[jam].max()) if jam.any() else math.nan
        info[f"mad_{who}_nearer_branch"] = float(np.minimum(dp, dm)[ok].mean()) if ok.any() else math.nan
        info[f"mad_{who}_rho_plus_in_jam"] = float(dp[jam].mean()) if jam.any() else math.nan
    return prof, info
