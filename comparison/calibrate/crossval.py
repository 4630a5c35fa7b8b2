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

from comparison.calibrate.fit import PFit, _gap_factor, time_blocks
from comparison.columns import ORIFICE_TIME, TIME

__all__ = ["passage_times", "predicted_P", "binned_p", "density_profiles", "outflow_steps", "flowing_runs", "stopped_runs",
           "compare_outflows", "verdict_ratio",
           "verdict_difference", "shell_with_fit", "quasi_stationary_window",
           "quasi_stationary_profiles", "RATIO_MARGIN", "DIFF_MARGIN", "Comparison",
           # issue 14 §3: held-out cross-validation and diagnostics
           "OUTFLOW_GOAL", "PaperLaw", "fit_law_any", "select_law_any", "law_loglik_rows", "all_identified",
           "fold_labels", "ObservationTest", "observation_test", "ExitRuleTest", "exit_samples", "exit_rule_test",
           "exit_rule_from_samples", "GapCapacityTest", "gap_capacity_test", "markov_diagnostic", "Part", "CrossRecord", "split_in_time",
           "HELDOUT_COLUMNS", "CrossValidation", "crossvalidate", "Diagnostics", "diagnose"]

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


def passage_times(events: pd.DataFrame) -> np.ndarray:
    """Exit times counted at the exit line: the hopper's orifice-line crossings (``t_orifice``) where
    the events carry them, else ``t`` (a crowd's and a real record's passages are at the line)."""
    if ORIFICE_TIME in events.columns:
        t = events[ORIFICE_TIME].to_numpy(float)
        return np.where(np.isfinite(t), t, events[TIME].to_numpy(float))
    return events[TIME].to_numpy(float)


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
                   burn_in: int | None = 0, variant: str = "particles", record_occupancy: bool = False,
                   p_table=None):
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
        if p_table is not None:  # another law than the paper's, tabulated (comparison.calibrate.laws)
            kw["p_table"] = p_table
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


# ---------------------------------------------------------------------------------------------
# issue 14 §3: held-out cross-validation and the diagnostics of the shell model's assumptions
# ---------------------------------------------------------------------------------------------
#
# Laws come from comparison.calibrate.laws (fit_law / select_law / markov_test) when that module
# is there; otherwise the paper's law through fit_p (:class:`PaperLaw`), so this machinery works
# with either. A "law" here is any object with ``.law``, ``.observation``, ``.parameters``,
# ``.identified`` and ``.P(transitions, dr=, rho_max=)``.

#: The goal's tolerance on the held-out mean outflow (issue 14: "within 5 %").
OUTFLOW_GOAL = 0.05


def _laws_module():
    try:
        from comparison.calibrate import laws
    except ImportError:
        return None
    return laws if hasattr(laws, "fit_law") else None


class PaperLaw:
    """The paper's p(rho, r) fitted by :func:`comparison.calibrate.fit.fit_p`, in the interface of
    ``comparison.calibrate.laws.LawFit`` that the cross-validation uses (a stand-in for when the
    laws module is absent; also what ``law="paper"`` means without it)."""

    law = "paper"

    def __init__(self, fit: PFit):
        self.fit = fit
        self.observation = fit.observation
        self.parameters = dict(fit.mle)
        self.identified = dict(fit.identified)
        self.ci = dict(fit.ci)
        self.n_rows = int(fit.n_obs)

    def p(self, rho_over_rho_max, r_over_dr):
        from comparison.calibrate.fit import p_model

        return p_model(rho_over_rho_max, r_over_dr, **self.fit.mle)

    def P(self, transitions: pd.DataFrame, *, dr: float, rho_max: float) -> np.ndarray:
        from comparison.calibrate.fit import p_model

        p = p_model(transitions["density"].to_numpy(float) / rho_max, transitions["r"].to_numpy(float) / dr,
                    **self.fit.mle)
        if self.observation == "gap":
            p = p * _gap_factor(transitions, transitions["n"].to_numpy(float), rho_max)
        return p

    def to_dict(self) -> dict:
        return {"law": "paper", **self.fit.to_dict()}


def fit_law_any(name: str, transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap",
                seed=None):
    """``laws.fit_law`` when the laws module exists, else the paper's law via fit_p (other names:
    ValueError naming the laws available)."""
    laws = _laws_module()
    if laws is not None:
        return laws.fit_law(name, transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed)
    if name != "paper":
        raise ValueError(f"law: {name!r}; allowed without comparison.calibrate.laws: 'paper'")
    return PaperLaw(fit_p_quiet(transitions, dr=dr, rho_max=rho_max, observation=observation))


def fit_p_quiet(transitions, *, dr, rho_max, observation):
    from comparison.calibrate.fit import fit_p

    return fit_p(transitions, dr=dr, rho_max=rho_max, observation=observation)


def select_law_any(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap", seed=None,
                   n_folds: int = 5):
    """(law to use, reason, selection dict or None): ``laws.select_law``'s selected law, or its best
    held-out law when none has all parameters identified (the reason says so); ``"paper"``
    without the laws module."""
    laws = _laws_module()
    if laws is None:
        return "paper", "comparison.calibrate.laws not available: the paper's law", None
    sel = laws.select_law(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed, n_folds=n_folds)
    used = sel.law or sel.best_heldout
    return used, sel.reason, sel


def law_loglik_rows(law, transitions: pd.DataFrame, *, dr: float, rho_max: float) -> np.ndarray:
    """Binomial log-likelihood (with constants) of every row: moved of n with the law's P under
    its observation model. NaN where the law gives no P (rows a fit does not use: n = 0, shell 0);
    P is clipped to [1e-12, 1 - 1e-12] so a move the law calls impossible costs ~ -27.6, not -inf."""
    n = transitions["n"].to_numpy(float)
    k = transitions["moved"].to_numpy(float)
    P = np.asarray(law.P(transitions, dr=dr, rho_max=rho_max), float)
    out = np.full(P.shape, np.nan)
    ok = np.isfinite(P)
    out[ok] = stats.binom.logpmf(k[ok], n[ok], np.clip(P[ok], 1e-12, 1 - 1e-12))
    return out


def all_identified(law) -> bool:
    """Whether every parameter of a fitted law is identified (closed, narrow interval)."""
    return bool(law.identified) and all(bool(v) for v in law.identified.values())


_time_blocks = time_blocks


def fold_labels(transitions: pd.DataFrame, n_folds: int = 5) -> np.ndarray:
    """Fold of every row: whole runs (``run`` column with >= 2 runs), else ``n_folds`` contiguous
    time blocks (never rows of one sample time in two folds)."""
    if "run" in transitions.columns and transitions["run"].nunique() >= 2:
        return pd.factorize(transitions["run"])[0]
    return _time_blocks(transitions["t"].to_numpy(float), n_folds)


# --- (b) the observation model ---------------------------------------------------------------

@dataclass
class ObservationTest:
    """Held-out comparison of the two observation models (``gap``: P = p q_inner m; ``direct``:
    P = p) for one law. ``heldout`` {observation: log-likelihood per held-out row}, ``difference``
    gap - direct per row with its 95 % interval (bootstrap over fold x time blocks),
    ``dispersion`` {observation: Pearson chi2/df of the held-out rows} (1 for binomial rows),
    ``preferred`` the observation with the higher held-out log-likelihood when the interval
    excludes 0 (else ``"neither"``), ``n_rows`` held-out rows, ``n_folds``."""

    law: str
    heldout: dict
    difference: float
    difference_ci: tuple
    dispersion: dict
    preferred: str
    n_rows: int
    n_folds: int
    impossible: dict = field(default_factory=dict)
    fit_dispersion: dict = field(default_factory=dict)

    def text(self) -> str:
        lo, hi = self.difference_ci
        return (f"held-out log-likelihood per row gap {self.heldout['gap']:.4f}, direct {self.heldout['direct']:.4f} "
                f"(gap - direct {self.difference:+.4f} [{lo:+.4f}, {hi:+.4f}]); fit dispersion gap "
                f"{self.fit_dispersion.get('gap', math.nan):.2f}, direct {self.fit_dispersion.get('direct', math.nan):.2f}; "
                f"held-out grouped chi2/bin gap {self.dispersion['gap']:.3g}, direct {self.dispersion['direct']:.3g}; "
                f"moves the gap model calls impossible: {self.impossible.get('gap', math.nan):.1%} of rows; "
                f"preferred: {self.preferred}")

    def to_dict(self) -> dict:
        return {"law": self.law, "heldout_loglik_per_row": self.heldout, "difference": self.difference,
                "difference_ci": list(self.difference_ci), "dispersion": self.dispersion,
                "preferred": self.preferred, "n_rows": self.n_rows, "n_folds": self.n_folds,
                "impossible": self.impossible, "fit_dispersion": self.fit_dispersion}


def observation_test(transitions: pd.DataFrame, *, dr: float, rho_max: float, law: str = "paper",
                     n_folds: int = 5, n_blocks: int = 4, seed=None, n_resamples: int = 999) -> ObservationTest:
    """Fit ``law`` under each observation model on all folds but one (:func:`fold_labels`), score
    the held-out fold's rows, repeat for every fold. Rows with n = 0 carry no information and are
    dropped. The difference's interval resamples (fold, time block) groups of held-out rows."""
    tr = transitions[(transitions["n"] > 0) & (transitions["shell"] >= 1)].reset_index(drop=True)
    if len(tr) < 10:
        raise ValueError(f"transitions: {len(tr)} rows with n > 0; need at least 10 for held-out scoring")
    folds = fold_labels(tr, n_folds)
    if np.unique(folds).size < 2:
        raise ValueError("transitions: a single sample time or run; cannot hold anything out")
    ll = {o: np.full(len(tr), np.nan) for o in OBS}
    PP = {o: np.full(len(tr), np.nan) for o in OBS}
    fdisp = {o: [] for o in OBS}
    for k in np.unique(folds):
        test = folds == k
        train, held = tr[~test], tr[test]
        for o in OBS:
            if law == "paper":  # held-out scoring needs the MLE only (no profile intervals)
                from comparison.calibrate.fit import fit_p

                f = PaperLaw(fit_p(train, dr=dr, rho_max=rho_max, observation=o, profile=False))
            else:
                f = fit_law_any(law, train, dr=dr, rho_max=rho_max, observation=o, seed=seed)
            ll[o][test] = law_loglik_rows(f, held, dr=dr, rho_max=rho_max)
            PP[o][test] = f.P(held, dr=dr, rho_max=rho_max)
            fd = getattr(f, "dispersion", None)
            fd = getattr(getattr(f, "fit", None), "dispersion", math.nan) if fd is None else fd
            fdisp[o].append(float(fd))
    d = ll["gap"] - ll["direct"]
    blocks = _time_blocks(tr["t"].to_numpy(float), max(1, n_blocks * np.unique(folds).size))
    grp = pd.DataFrame({"g": folds * 10_000 + blocks, "d": d}).groupby("g")["d"].agg(["sum", "count"])
    s, c = grp["sum"].to_numpy(), grp["count"].to_numpy()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, s.size, (n_resamples, s.size))
    boots = s[idx].sum(axis=1) / c[idx].sum(axis=1)
    lo, hi = (float(x) for x in np.quantile(boots, [0.025, 0.975]))
    diff = float(d.mean())
    pref = "gap" if lo > 0 else ("direct" if hi < 0 else "neither")
    n, k = tr["n"].to_numpy(float), tr["moved"].to_numpy(float)
    return ObservationTest(law=law, heldout={o: float(np.mean(ll[o])) for o in OBS}, difference=diff,
                           difference_ci=(lo, hi), dispersion={o: grouped_dispersion(n, k, PP[o]) for o in OBS},
                           preferred=pref, n_rows=int(len(tr)), n_folds=int(np.unique(folds).size),
                           impossible={o: float(np.mean((k > 0) & (PP[o] < 1e-6))) for o in OBS},
                           fit_dispersion={o: float(np.nanmean(fdisp[o])) for o in OBS})


def grouped_dispersion(n: np.ndarray, k: np.ndarray, P: np.ndarray, n_bins: int = 20) -> float:
    """Pearson chi2 per bin of rows pooled in ``n_bins`` quantile bins of P (see
    :class:`ObservationTest`); ~1 when the rows are binomial with these P."""
    P = np.clip(np.asarray(P, float), 1e-9, 1 - 1e-9)
    edges = np.unique(np.quantile(P, np.linspace(0, 1, n_bins + 1)))
    b = np.clip(np.searchsorted(edges, P, side="right") - 1, 0, max(edges.size - 2, 0))
    K = np.bincount(b, k)
    E = np.bincount(b, n * P)
    V = np.bincount(b, n * P * (1 - P))
    ok = V > 0
    return float(np.sum((K[ok] - E[ok]) ** 2 / V[ok]) / max(ok.sum(), 1))


OBS = ("gap", "direct")


# --- (c) the exit rule, eq. eleven -----------------------------------------------------------

@dataclass
class ExitRuleTest:
    """The exit half-disc's measured outflow against eq. ``eleven`` (exits per step =
    (4 dr/(pi r0)) N0, capped at N0: :func:`continuum.shell_model.exit_fraction`).

    ``kappa_eleven`` eq. eleven's fraction per step; ``kappa`` the measured one, sum of exits /
    sum of N0 over the samples (the binomial MLE of exits ~ Bin(N0, kappa)) with ``kappa_ci``;
    ``ratio`` = kappa / kappa_eleven with ``ratio_ci`` and ``verdict`` (:func:`verdict_ratio`);
    ``slope``, ``slope_ci``, ``intercept``: least squares exits = intercept + slope N0 (eq. eleven:
    intercept 0, slope kappa_eleven; a slope well below kappa with a positive intercept means the
    exits do not scale with the exit shell's occupancy); ``dispersion`` = sum (e - kappa N0)^2 /
    sum kappa (1 - kappa) N0 (1 for binomial exits; kappa >= 1 uses the Poisson variance);
    ``exits_from_empty`` the fraction of exits in samples whose exit shell was empty (particles
    crossing the half-disc within one step); ``n_samples``. Intervals: bootstrap over contiguous
    blocks of samples."""

    kappa_eleven: float
    kappa: float
    kappa_ci: tuple
    ratio: float
    ratio_ci: tuple
    slope: float
    slope_ci: tuple
    intercept: float
    dispersion: float
    exits_from_empty: float
    n_samples: int
    verdict: str

    def text(self) -> str:
        return (f"exits per step / N0 = {self.kappa:.3g} [{self.kappa_ci[0]:.3g}, {self.kappa_ci[1]:.3g}] against eq. "
                f"eleven's {self.kappa_eleven:.3g} (ratio {self.ratio:.3g} [{self.ratio_ci[0]:.3g}, "
                f"{self.ratio_ci[1]:.3g}], {self.verdict}); slope {self.slope:.3g} [{self.slope_ci[0]:.3g}, "
                f"{self.slope_ci[1]:.3g}] + intercept {self.intercept:.3g}; dispersion {self.dispersion:.2f}; "
                f"{self.exits_from_empty:.0%} of exits from an empty exit shell")

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        for k in ("kappa_ci", "ratio_ci", "slope_ci"):
            d[k] = list(d[k])
        return d


def exit_samples(occupancy: pd.DataFrame, exit_times: np.ndarray, *, dt: float) -> pd.DataFrame:
    """Per sample of the exit shell (``occupancy``: rows of shell 0 or a ``shell`` column; columns
    ``t``, ``n``): its occupancy ``n0`` and the exits in [t, t + dt). Columns ``t, n0, exits``."""
    occ = occupancy
    if "shell" in occ.columns:
        occ = occ[occ["shell"] == 0]
    occ = occ.sort_values("t")
    t = occ["t"].to_numpy(float)
    if t.size < 2:
        raise ValueError(f"occupancy: {t.size} samples of the exit shell; need at least 2")
    if not dt > 0:
        raise ValueError(f"dt: {dt!r}; allowed: > 0")
    e = np.sort(np.asarray(exit_times, float))
    exits = np.searchsorted(e, t + dt * (1 - 1e-9)) - np.searchsorted(e, t)
    return pd.DataFrame({"t": t, "n0": occ["n"].to_numpy(float), "exits": exits.astype(float)})


def exit_rule_test(occupancy: pd.DataFrame, exit_times: np.ndarray, *, dt: float, r0_over_dr: float,
                   n_blocks: int = 20, seed=None, n_resamples: int = 999) -> ExitRuleTest:
    """Regress the measured exits per step on the exit shell's occupancy (:func:`exit_samples`)
    and compare with eq. ``eleven`` (:class:`ExitRuleTest`). ``dt`` must be the shell step (the
    interval the exits are counted over), ``r0_over_dr`` the exit half-width in shell units."""
    return exit_rule_from_samples(exit_samples(occupancy, exit_times, dt=dt), r0_over_dr=r0_over_dr,
                                  n_blocks=n_blocks, seed=seed, n_resamples=n_resamples)


def exit_rule_from_samples(s: pd.DataFrame, *, r0_over_dr: float, n_blocks: int = 20, seed=None,
                           n_resamples: int = 999) -> ExitRuleTest:
    """:func:`exit_rule_test` on ready samples (columns ``n0``, ``exits``, in time order; several
    runs' samples may be concatenated: the blocks are contiguous rows)."""
    from continuum.shell_model import exit_fraction

    if not (math.isfinite(r0_over_dr) and r0_over_dr > 0):
        raise ValueError(f"r0_over_dr: {r0_over_dr!r}; allowed: a finite number > 0")
    n0, e = s["n0"].to_numpy(float), s["exits"].to_numpy(float)
    if n0.sum() <= 0:
        raise ValueError("occupancy: the exit shell is never occupied; eq. eleven cannot be tested")
    ke = exit_fraction(r0_over_dr)

    def est(n, x):
        k = x.sum() / n.sum() if n.sum() > 0 else math.nan
        if n.size >= 3 and np.ptp(n) > 0:
            b, a = np.polyfit(n, x, 1)
        else:
            b, a = math.nan, math.nan
        return k, b, a

    k, b, a = est(n0, e)
    blocks = np.array_split(np.arange(n0.size), max(2, min(n_blocks, n0.size // 3)))
    rng = np.random.default_rng(seed)
    ks, bs = [], []
    for _ in range(n_resamples):
        idx = np.concatenate([blocks[i] for i in rng.integers(0, len(blocks), len(blocks))])
        kk, bb, _ = est(n0[idx], e[idx])
        ks.append(kk)
        bs.append(bb)
    ks, bs = np.asarray(ks), np.asarray(bs)
    q = lambda x: tuple(float(v) for v in np.quantile(x[np.isfinite(x)], [0.025, 0.975])) \
        if np.isfinite(x).sum() > 10 else (math.nan, math.nan)  # noqa: E731
    kci, bci = q(ks), q(bs)
    var = n0 * (k * (1 - k) if k < 1 else k)
    disp = float(((e - k * n0) ** 2).sum() / var.sum()) if var.sum() > 0 else math.nan
    rci = (kci[0] / ke, kci[1] / ke)
    empty = float(e[n0 == 0].sum() / e.sum()) if e.sum() > 0 else math.nan
    return ExitRuleTest(kappa_eleven=ke, kappa=float(k), kappa_ci=kci, ratio=float(k / ke), ratio_ci=rci,
                        slope=float(b), slope_ci=bci, intercept=float(a), dispersion=disp, exits_from_empty=empty,
                        n_samples=int(n0.size), verdict=verdict_ratio(*rci))


# --- (d) eq. min's free fraction, shell by shell over the recorded depth ---------------------

@dataclass
class GapCapacityTest:
    """Do the moves fit under eq. ``min``'s limit, in every shell?

    Under the gap observation model a shell's moving fraction is P = p q_inner m <= q_inner m
    (p <= 1: the receiving shell's free fraction 1 - rho_inner/rho_max and the merging limit cap
    it whatever the law). Per shell j >= 1 of the record (issue 23: the violation is not "next to
    the exit", it grows into the bulk, so every recorded shell is tested): ratio_j = observed moves
    / sum n q_inner m, with a bootstrap interval over time blocks (``per_shell``: columns ``shell, r,
    ratio, lo, hi, moved, allowed, rows``). ``ratio``/``ratio_ci``: pooled over the shells; ``worst``
    the shell with the largest ratio; ``fails`` the shells whose interval lies above 1 (no law
    p <= 1 can produce their flow: the free-fraction factor, not p, is what fails there);
    ``verdict`` "fails" when any shell fails."""

    ratio: float
    ratio_ci: tuple
    moved: int
    allowed: float
    n_rows: int
    shells: tuple
    verdict: str
    per_shell: pd.DataFrame = field(default_factory=pd.DataFrame)
    worst: int | None = None
    fails: tuple = ()

    def text(self) -> str:
        if self.per_shell.empty:
            return f"moves / eq. min's maximum (p = 1) = {self.ratio:.3g}"
        ps = self.per_shell.set_index("shell")
        first = int(ps.index.min())
        w = ps.loc[self.worst] if self.worst is not None else None
        txt = (f"moves / eq. min's maximum at p = 1: shell {first} {ps.loc[first, 'ratio']:.3g} "
               f"[{ps.loc[first, 'lo']:.3g}, {ps.loc[first, 'hi']:.3g}]")
        if w is not None and self.worst != first:
            txt += f", largest at shell {self.worst} {w['ratio']:.3g} [{w['lo']:.3g}, {w['hi']:.3g}]"
        if self.fails:
            txt += (f"; above 1 in {len(self.fails)} of {len(ps)} shells ({_span(self.fails)}): no law p <= 1 "
                    "reaches the observed flow there")
        else:
            txt += f"; at most 1 in every shell ({len(ps)} shells)"
        return txt

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "per_shell"}
        d["ratio_ci"] = list(d["ratio_ci"])
        d["shells"] = list(d["shells"])
        d["fails"] = list(d["fails"])
        d["per_shell"] = self.per_shell.to_dict("records")
        return d


def _span(shells) -> str:
    """'1-4, 7' for a sorted sequence of shells."""
    out, run = [], []
    for k in sorted(shells):
        if run and k == run[-1] + 1:
            run.append(k)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
        run = [k]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
    return "shells " + ", ".join(out)


def gap_capacity_test(transitions: pd.DataFrame, *, rho_max: float, shells=None, n_blocks: int = 20, seed=None,
                      n_resamples: int = 999) -> GapCapacityTest:
    """:class:`GapCapacityTest` on a transitions table (needs ``density_inner`` and ``n_inner``), for
    every recorded shell >= 1 (``shells`` None) or the given ones."""
    if not (math.isfinite(rho_max) and rho_max > 0):
        raise ValueError(f"rho_max: {rho_max!r}; allowed: a finite number > 0")
    allp = transitions[(transitions["n"] > 0) & (transitions["shell"] >= 1)]
    if shells is None:
        shells = tuple(int(x) for x in np.unique(allp["shell"]))
    tr = allp[allp["shell"].isin(list(shells))]
    if len(tr) < 2:
        raise ValueError(f"transitions: {len(tr)} rows with n > 0 in shells {tuple(shells)}; need at least 2")
    # the receiving shell's area from the whole table (as the fit does), then the rows wanted
    cap_all = _gap_factor(allp, allp["n"].to_numpy(float), rho_max)
    sel = allp["shell"].isin(list(shells)).to_numpy()
    cap = cap_all[sel] * allp["n"].to_numpy(float)[sel]
    k = allp["moved"].to_numpy(float)[sel]
    t = allp["t"].to_numpy(float)[sel]
    sh = allp["shell"].to_numpy()[sel]
    r = allp["r"].to_numpy(float)[sel]
    b = _time_blocks(t, n_blocks)
    rng = np.random.default_rng(seed)
    nb = int(b.max()) + 1
    idx = rng.integers(0, nb, (n_resamples, nb))
    rows, fails = [], []
    for j in np.unique(sh):
        m = sh == j
        Kb = np.bincount(b[m], k[m], minlength=nb)
        Cb = np.bincount(b[m], cap[m], minlength=nb)
        boots = Kb[idx].sum(axis=1) / np.maximum(Cb[idx].sum(axis=1), 1e-300)
        lo, hi = (float(x) for x in np.quantile(boots, [0.025, 0.975]))
        ratio = float(k[m].sum() / max(cap[m].sum(), 1e-300))
        rows.append({"shell": int(j), "r": float(r[m][0]), "ratio": ratio, "lo": lo, "hi": hi,
                     "moved": int(k[m].sum()), "allowed": float(cap[m].sum()), "rows": int(m.sum())})
        if lo > 1.0:
            fails.append(int(j))
    per = pd.DataFrame(rows)
    K, C = np.bincount(b, k, minlength=nb), np.bincount(b, cap, minlength=nb)
    boots = K[idx].sum(axis=1) / np.maximum(C[idx].sum(axis=1), 1e-300)
    lo, hi = (float(x) for x in np.quantile(boots, [0.025, 0.975]))
    worst = int(per.loc[per["ratio"].idxmax(), "shell"]) if len(per) else None
    return GapCapacityTest(ratio=float(k.sum() / cap.sum()), ratio_ci=(lo, hi), moved=int(k.sum()),
                           allowed=float(cap.sum()), n_rows=int(sel.sum()), shells=tuple(int(x) for x in shells),
                           verdict="fails" if fails else "holds", per_shell=per, worst=worst, fails=tuple(fails))


# --- (a) the Markov assumption ---------------------------------------------------------------

def markov_diagnostic(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap",
                      law: str = "paper") -> dict:
    """``laws.markov_test`` as a plain dict (``statistic, df, p_value, effect, effect_ci, n_rows``
    and ``text``); ``{"available": False}`` without the laws module."""
    laws = _laws_module()
    if laws is None or not hasattr(laws, "markov_test"):
        return {"available": False, "text": "Markov test not available (comparison.calibrate.laws missing)"}
    m = laws.markov_test(transitions, dr=dr, rho_max=rho_max, observation=observation, law=law)
    d = m.to_dict() if hasattr(m, "to_dict") else dict(m.__dict__)
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}
    d["available"] = True

    def num(x):
        return math.nan if x is None else float(x)

    ci = [num(v) for v in (d.get("odds_ratio_ci") or (None, None))]
    hi = "open" if not math.isfinite(ci[1]) else f"{ci[1]:.3g}"
    d.setdefault("text", f"LR {num(d.get('statistic')):.3g} on {d.get('df')} df, p = {num(d.get('p_value')):.2g} "
                 f"(over-dispersion-corrected p = {num(d.get('p_value_quasi')):.2g}); odds ratio of a move after "
                 f"an interval in which the exit passed someone {num(d.get('odds_ratio')):.3g} [{ci[0]:.3g}, {hi}]")
    return d


# --- held-out cross-validation ---------------------------------------------------------------

@dataclass
class Part:
    """One fold of a record: the rows fitted when it is held in, and what it is validated on when
    held out. ``transitions`` (the extraction's columns), ``exit_times`` (data units),
    ``shells`` (t, shell, r, n, area: the density profile and the exit shell), ``t_start``,
    ``t_end`` (the outflow window), ``initial_occupancy`` (draining records: the shells at
    ``t_start``, float[n_shells + 1]; None for a fed record)."""

    label: str
    transitions: pd.DataFrame
    exit_times: np.ndarray
    shells: pd.DataFrame
    t_start: float
    t_end: float
    initial_occupancy: np.ndarray | None = None


@dataclass
class CrossRecord:
    """A discrete record prepared for held-out cross-validation.

    ``kind``: ``"fed"`` (a silo kept full: the shell model is fed above its exit's capacity at the
    open-system depth, its outflow is a prediction) or ``"draining"`` (the shell model drains the held-out part's
    initial occupancies, no inflow). ``dr, dt, rho_max``: the units (dt = the shell step = the
    transitions' sampling interval); ``r0`` exit half-width (data units); ``n_shells`` the
    recorded shells; ``parts`` the folds (>= 2): whole runs, or contiguous time blocks of one run.
    """

    name: str
    kind: str
    dr: float
    dt: float
    rho_max: float
    r0: float
    n_shells: int
    parts: list
    f: float = 1.0
    notes: list = field(default_factory=list)

    def __post_init__(self):
        if self.kind not in ("fed", "draining"):
            raise ValueError(f"kind: {self.kind!r}; allowed: 'fed', 'draining'")
        if len(self.parts) < 2:
            raise ValueError(f"parts: {len(self.parts)}; need at least 2 (fit on some, validate on others)")
        for k in ("dr", "dt", "rho_max", "r0"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: {v!r}; allowed: a finite number > 0")


def split_in_time(transitions: pd.DataFrame, exit_times: np.ndarray, shells: pd.DataFrame, *, n_parts: int = 2,
                  t_start: float | None = None, t_end: float | None = None,
                  initial_occupancy=None) -> list[Part]:
    """``n_parts`` contiguous time blocks of one run, split at quantiles of its exit times
    (equal numbers of exits per block), each with its own initial occupancy (``initial_occupancy``
    callable t -> float[n_shells + 1], for draining records; None: fed)."""
    e = np.sort(np.asarray(exit_times, float))
    t0 = float(transitions["t"].min()) if t_start is None else float(t_start)
    t1 = float(e.max()) if t_end is None else float(t_end)
    e = e[(e >= t0) & (e <= t1)]
    if e.size < 2 * n_parts:
        raise ValueError(f"exit_times: {e.size} exits in [{t0:g}, {t1:g}]; need >= {2 * n_parts} to split")
    cuts = [t0] + [float(np.quantile(e, i / n_parts)) for i in range(1, n_parts)] + [t1 + 1e-9]
    # snap the cuts to sample times so no transition straddles two parts
    ts = np.unique(transitions["t"].to_numpy(float))
    cuts = [cuts[0]] + [float(ts[min(np.searchsorted(ts, c), ts.size - 1)]) for c in cuts[1:-1]] + [cuts[-1]]
    parts = []
    for i in range(n_parts):
        a, b = cuts[i], cuts[i + 1]
        tr = transitions[(transitions["t"] >= a) & (transitions["t"] < b)]
        sh = shells[(shells["t"] >= a) & (shells["t"] < b)]
        x0 = initial_occupancy(a) if initial_occupancy is not None else None
        parts.append(Part(label=f"t in [{a:.4g}, {b:.4g})", transitions=tr, exit_times=e[(e >= a) & (e < b)],
                          shells=sh, t_start=a, t_end=b, initial_occupancy=x0))
    return parts


def _shell_runs(law, rec: CrossRecord, part: Part, *, steps: int, members: int, seed: int):
    """Shell-model runs with ``law`` for a held-out part (None and the reason when the shell model
    cannot run this law)."""
    import inspect

    from continuum import shell_model as sm

    r0_over_dr = rec.r0 / rec.dr
    kw = dict(r0_over_dr=r0_over_dr, steps=steps, variant="particles", f=rec.f, record_occupancy=True)
    if getattr(law, "law", "paper") == "paper":
        prm = law.parameters
        kw.update(beta=min(prm["beta"], 100.0), gamma=min(prm["gamma"], 1e6), epsilon=min(prm["epsilon"], 1e6))
    elif hasattr(law, "p_table") and "p_table" in inspect.signature(sm.run).parameters:
        kw["p_table"] = law.p_table()
    else:
        return None, f"the shell model cannot run law {law.law!r} (no p_table in continuum.shell_model.run)"
    if rec.kind == "fed":
        # a silo kept full = supply above the exit's capacity (2 r0 rho_max v0 dt, eq. eleven) at the
        # shell model's open-system depth, so the inlet never limits the flow (docs/shell_model.md):
        # the outflow is then the exit's own prediction under the law (the recorded shells are
        # compared where both have them)
        q_cap = sm.exit_fraction(r0_over_dr) * math.pi * r0_over_dr ** 2 / 2.0
        kw.update(q_in=float(q_cap), inflow=True, n_shells=None, burn_in=None)
    else:
        geo = sm.shell_geometry(r0_over_dr, rec.n_shells, rec.f)
        cap = geo["capacity"].to_numpy().astype(float)
        x0 = np.minimum(np.round(np.asarray(part.initial_occupancy, float) / (rec.rho_max * rec.dr ** 2)), cap)
        kw.update(q_in=0.0, inflow=False, initial_occupancy=x0, burn_in=0, n_shells=rec.n_shells)
    runs = [sm.run(seed=np.random.SeedSequence(seed, spawn_key=(i,)), **kw) for i in range(members)]
    return runs, ""


def _profile_difference(part: Part, runs, rec: CrossRecord, *, seed, steps: int | None = None,
                        n_resamples: int = 499, n_blocks: int = 10):
    """Signed mean over shells >= 1 of (model - discrete) time-averaged density / rho_max (the model
    over its first ``steps`` steps, all if None), its block-bootstrap interval, the mean |difference|,
    and the mean discrete and model densities."""
    sh = part.shells[part.shells["shell"] >= 1]
    if sh.empty:
        return math.nan, (math.nan, math.nan), math.nan, math.nan, math.nan
    area_m = runs[0].geometry["area"].to_numpy()
    shells = np.array(sorted(set(sh["shell"].unique()) & set(range(1, area_m.size))), dtype=np.int64)
    if shells.size == 0:
        return math.nan, (math.nan, math.nan), math.nan, math.nan, math.nan
    sh = sh[sh["shell"].isin(shells)]
    ts = np.unique(sh["t"].to_numpy())
    nb = max(1, min(n_blocks, ts.size))
    blk = (np.searchsorted(ts, sh["t"].to_numpy()) * nb) // ts.size
    col = np.searchsorted(shells, sh["shell"].to_numpy())
    N = np.zeros((nb, shells.size))
    A = np.zeros((nb, shells.size))
    np.add.at(N, (blk, col), sh["n"].to_numpy(float))
    np.add.at(A, (blk, col), sh["area"].to_numpy(float))
    run_means = np.array([np.asarray(r.occupancy, float)[:steps].mean(axis=0)[shells] / area_m[shells] for r in runs])

    def disc_of(bs):
        with np.errstate(invalid="ignore", divide="ignore"):
            return N[bs].sum(axis=0) / A[bs].sum(axis=0) / rec.rho_max

    d_hat = disc_of(np.arange(nb))
    model = run_means.mean(axis=0)
    diff = model - d_hat
    rng = np.random.default_rng(seed)
    boots = [np.nanmean(run_means[rng.integers(0, len(runs), len(runs))].mean(axis=0)
                        - disc_of(rng.integers(0, nb, nb))) for _ in range(n_resamples)]
    lo, hi = np.nanquantile(boots, [0.025, 0.975])
    return (float(np.nanmean(diff)), (float(lo), float(hi)), float(np.nanmean(np.abs(diff))),
            float(np.nanmean(d_hat)), float(np.nanmean(model)))


#: Columns of :attr:`CrossValidation.table` (one row per record, law, held-out part and quantity).
HELDOUT_COLUMNS = ("record", "law", "law_name", "fold", "quantity", "discrete", "model", "effect", "effect_lo",
                   "effect_hi", "effect_kind", "verdict", "identified", "n_discrete", "n_model")


@dataclass
class CrossValidation:
    """Held-out cross-validation of one record (:func:`crossvalidate`). ``table``
    (:data:`HELDOUT_COLUMNS`; ``law`` is the role, ``"selected"`` or ``"paper"``, ``law_name``
    the law that role had in that fold; ``identified`` whether all its parameters were),
    ``fits`` (fold, role) -> law, ``selection`` per fold the selected law and the reason,
    ``notes`` (what could not be run and why)."""

    record: str
    table: pd.DataFrame
    fits: dict
    selection: list
    notes: list

    def goal(self) -> dict:
        """Issue 14's goal for this record: the selected law identified in every fold, held-out mean
        outflow within :data:`OUTFLOW_GOAL` in every fold (point estimate, and the interval inside
        +-5 %), avalanche and lapse verdicts."""
        t = self.table[self.table["law"] == "selected"]
        out = t[t["quantity"] == "mean outflow per step"]
        rel = out["effect"].abs()
        return {"record": self.record, "identified": bool(t["identified"].all()) if len(t) else False,
                "laws": sorted(set(t["law_name"])),
                "outflow_rel_max": float(rel.max()) if len(rel) else math.nan,
                "outflow_within_5pct": bool(len(rel) and (rel <= OUTFLOW_GOAL).all()),
                "outflow_ci_within_5pct": bool(len(out) and ((out["effect_lo"] >= -OUTFLOW_GOAL)
                                                             & (out["effect_hi"] <= OUTFLOW_GOAL)).all()),
                "avalanche": sorted(set(t[t["quantity"] == "avalanche mean size"]["verdict"])),
                "lapse": sorted(set(t[t["quantity"] == "lapse length (steps)"]["verdict"]))}


def crossvalidate(rec: CrossRecord, *, laws=("selected", "paper"), observation: str = "gap", members: int = 4,
                  min_steps: int = 400, seed: int = 0, n_resamples: int = 499,
                  max_folds: int | None = None, n_select_folds: int = 5) -> CrossValidation:
    """Fit on all parts but one, validate on the held-out part, for every part and law role.

    For each held-out part: the law (``"selected"``: :func:`select_law_any` on the training rows,
    ``"paper"``: the paper's law) is fitted on the other parts' transitions; the shell model runs
    with it (:func:`_shell_runs`: a fed record with a supply above the exit's capacity at the
    open-system depth, a draining one from the part's initial occupancy) for the part's number of
    steps (at least ``min_steps`` for a fed record); its outflow, converted to real particles (one shell-model particle = rho_max dr^2
    particles: the model's cells hold area/dr^2), is compared with the part's exits per step by
    :func:`compare_outflows` (mean outflow, avalanche mean, lapse, std/mean, stopped fraction),
    and the time-averaged density profile by its signed mean difference over the shells.
    ``max_folds``: hold out only the first that many parts (the quick scale: one direction);
    ``n_select_folds``: the law selection's folds within the training rows."""
    rows, fits, sel, notes = [], {}, [], list(rec.notes)
    scale = rec.rho_max * rec.dr ** 2
    for i, part in enumerate(rec.parts):
        if max_folds is not None and i >= max_folds:
            break
        train = pd.concat([p.transitions.assign(run=j) for j, p in enumerate(rec.parts) if j != i],
                          ignore_index=True)
        obs = outflow_steps(part.exit_times, dt=rec.dt, t_start=part.t_start, t_end=part.t_end)
        name, why, chosen = select_law_any(train, dr=rec.dr, rho_max=rec.rho_max, observation=observation,
                                           seed=seed, n_folds=n_select_folds)
        sel.append({"fold": i, "law": name, "selected": None if chosen is None else chosen.law, "reason": why})
        for role in laws:
            law_name = name if role == "selected" else "paper"
            try:
                if chosen is not None and law_name in getattr(chosen, "fits", {}):
                    law = chosen.fits[law_name]
                else:
                    law = fit_law_any(law_name, train, dr=rec.dr, rho_max=rec.rho_max, observation=observation,
                                      seed=seed)
            except ValueError as exc:
                notes.append(f"fold {i}, {role} ({law_name}): not fitted: {exc}")
                continue
            fits[(i, role)] = law
            steps = obs.size if rec.kind == "draining" else max(obs.size, min_steps)
            if rec.kind == "draining":
                steps = int(4 * obs.size + 50)
            runs, why_not = _shell_runs(law, rec, part, steps=steps, members=members, seed=seed + 7919 * i)
            if runs is None:
                notes.append(f"fold {i}, {role} ({law_name}): {why_not}")
                continue
            model = []
            for r in runs:
                x = np.asarray(r.outflow, float)
                if rec.kind == "draining":
                    x = x[:obs.size]
                model.append(x * scale)
            comp = compare_outflows([obs], model, seed=seed + i, n_resamples=n_resamples)
            ident = all_identified(law)
            for r in comp.table.to_dict("records"):
                rows.append({"record": rec.name, "law": role, "law_name": law_name, "fold": i,
                             **{k: r[k] for k in ("quantity", "discrete", "model", "effect", "effect_lo",
                                                  "effect_hi", "effect_kind", "verdict", "n_discrete",
                                                  "n_model")}, "identified": ident})
            d, (lo, hi), mad, dd, mm = _profile_difference(part, runs, rec, seed=seed + i,
                                                           steps=obs.size if rec.kind == "draining" else None)
            rows.append({"record": rec.name, "law": role, "law_name": law_name, "fold": i,
                         "quantity": "density profile (rho/rho_max)", "discrete": dd, "model": mm, "effect": d,
                         "effect_lo": lo, "effect_hi": hi,
                         "effect_kind": f"mean over shells of model - discrete (mean |diff| {mad:.3f})",
                         "verdict": verdict_difference(lo, hi), "n_discrete": int(part.shells["t"].nunique()),
                         "n_model": len(runs), "identified": ident})
    table = pd.DataFrame(rows, columns=list(HELDOUT_COLUMNS))
    return CrossValidation(record=rec.name, table=table, fits=fits, selection=sel, notes=notes)


@dataclass
class Diagnostics:
    """Why a shell model does or does not match one record: ``markov`` (:func:`markov_diagnostic`),
    ``observation`` (:class:`ObservationTest`), ``exit_rule`` (:class:`ExitRuleTest`),
    ``gap_capacity`` (:class:`GapCapacityTest`), each None with the reason in ``notes`` when it
    could not be computed."""

    record: str
    markov: dict | None
    observation: ObservationTest | None
    exit_rule: ExitRuleTest | None
    notes: list
    gap_capacity: GapCapacityTest | None = None

    def to_dict(self) -> dict:
        return {"record": self.record, "markov": self.markov,
                "gap_capacity": None if self.gap_capacity is None else self.gap_capacity.to_dict(),
                "observation": None if self.observation is None else self.observation.to_dict(),
                "exit_rule": None if self.exit_rule is None else self.exit_rule.to_dict(), "notes": self.notes}


def diagnose(rec: CrossRecord, *, law: str = "paper", observation: str = "gap", seed: int = 0) -> Diagnostics:
    """The three assumption tests on a record's pooled parts (the observation test's folds are the
    parts)."""
    tr = pd.concat([p.transitions.assign(run=j) for j, p in enumerate(rec.parts)], ignore_index=True)
    notes, mk, ot, er = [], None, None, None
    try:
        mk = markov_diagnostic(tr, dr=rec.dr, rho_max=rec.rho_max, observation=observation, law=law)
    except (ValueError, RuntimeError, TypeError, ArithmeticError) as exc:
        notes.append(f"Markov test: {exc}")
    try:
        ot = observation_test(tr, dr=rec.dr, rho_max=rec.rho_max, law=law, seed=seed)
    except ValueError as exc:
        notes.append(f"observation test: {exc}")
    try:
        # per part (separate runs share time stamps), concatenated in time order
        samples = [exit_samples(p.shells, p.exit_times, dt=rec.dt) for p in rec.parts if p.shells["t"].nunique() >= 2]
        if not samples:
            raise ValueError("no part has two samples of the exit shell")
        er = exit_rule_from_samples(pd.concat(samples, ignore_index=True), r0_over_dr=rec.r0 / rec.dr, seed=seed)
    except ValueError as exc:
        notes.append(f"exit rule: {exc}")
    gc = None
    try:
        gc = gap_capacity_test(tr, rho_max=rec.rho_max, seed=seed)
    except ValueError as exc:
        notes.append(f"free-fraction test: {exc}")
    return Diagnostics(record=rec.name, markov=mk, observation=ot, exit_rule=er, notes=notes, gap_capacity=gc)
