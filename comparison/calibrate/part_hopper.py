"""Calibration study, part 3: the hopper (pymunk silo), its fit, cross-validation, regimes and profile.

Called by :func:`comparison.studies.calibration.reproduce`; returns (markdown, summary, widths).

- The D = 6 record is sampled at the measured Delta t = dr / v0 (a pilot run measures it,
  :func:`comparison.calibrate.pipeline.hopper_records_at_measured_dt`); the same trajectory sampled at
  0.8 and 1.2 Delta t gives the sensitivity table's dt rows (re-extracted transitions, refitted).
- Regimes (the paper's Fig. 2b/c as a function of D/Delta r): short hopper runs over a scan of
  orifices in a small silo (:data:`SCAN`), p(rho, r) fitted on the transitions pooled over the scan
  (small orifices put dense shells at small r, where gamma acts), the shell model with that p at
  r0/Delta r = D/(2 Delta r) (:func:`shell_regimes`), both side by side per D
  (:func:`hopper_regimes`) with the threshold D/Delta r = 2/gamma-hat (:func:`clogging_threshold`).
- The cross-validation's avalanche-mean ratio: its interval width for prefixes of one scan record
  (:func:`ratio_widths_vs_time`), next to the beta/gamma/epsilon widths.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from comparison.calibrate.crossval import passage_times
from comparison.calibrate import PARAMS, fit_p
from comparison.pipeline.report import markdown_table
from comparison.calibrate.part_common import widths_vs_time
from comparison.calibrate.part_common import (comp_md as _comp_md, fit_md as _fit_md, summ as _summ,
                                              write_cal as _write_cal)

__all__ = ["hopper_part", "hopper_record", "SCAN", "SCAN_KEYS", "clogging_threshold", "shell_regimes",
           "hopper_outflow", "hopper_regimes", "hopper_side", "NO_KICK_EFFECTS", "scan_tasks", "jam_coverage",
           "ratio_widths_vs_time", "threshold_verdict", "REGIME_COLUMNS"]

#: The orifice scan per scale: widths D (d) with kicks and without (``D_nokick``; the wide orifices
#: carry the low-density rows that pin beta in the pooled fit), run length, replicates per D,
#: shell-model runs per D.
_D_QUICK = [1.5, 2.0, 2.5, 3.0, 4.0, 6.0]
_D_FULL = [1.5, 1.75, 2.0, 2.25, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0]
SCAN = {
    "quick": dict(D=_D_QUICK, D_nokick=_D_QUICK, duration=120.0, replicates=1, members=4, steps=1500,
                  fractions=(0.125, 0.25, 0.5, 1.0)),
    "full": dict(D=_D_FULL, D_nokick=_D_FULL, duration=600.0, replicates=2, members=10, steps=4000,
                 fractions=(0.0625, 0.125, 0.25, 0.5, 1.0)),
}
#: The scan's silo: the clogging study's small silo (width 10-15 d, filled ~16 d, t_clog = 2), kept
#: full by re-injection; a clog is broken by the model's kicks (docs/hopper.md), 12 recorded shells.
SCAN_KEYS = dict(width=15.0, n_particles=257, t_clog=2.0, n_shells=12)

#: Effects of the scan without the unclogging kicks: a clog stays (the paper's "no outflow").
NO_KICK_EFFECTS = ("polydispersity", "restitution", "reinjection")

#: Columns of :func:`hopper_regimes` (one row per D and shell-model fit).
REGIME_COLUMNS = ("D_over_dr", "r0_over_dr", "hopper_time", "hopper_clogs", "hopper_clog_stopped_fraction",
                  "hopper_stopped_fraction", "hopper_mean_outflow", "hopper_relative_std", "hopper_avalanches",
                  "fit", "shell_stopped_fraction", "shell_mean_outflow", "shell_relative_std",
                  "stopped_difference", "stopped_lo", "stopped_hi", "stopped_verdict", "outflow_rel_difference",
                  "outflow_lo", "outflow_hi", "outflow_verdict")


def hopper_record(D: float, cfg: dict, seed: int) -> dict:
    """One hopper run of the calibration silo (``cfg``'s ``hop_*`` keys) as a calibration record."""
    from comparison.calibrate.pipeline import hopper_record_run

    return hopper_record_run(dict(orifice_width=D, duration=cfg["hop_duration"], seed=seed, n_particles=cfg["hop_n"],
                                  width=cfg["hop_width"]))


# ---------------------------------------------------------------------------------------------
# regimes: threshold, shell model, hopper side by side
# ---------------------------------------------------------------------------------------------

def clogging_threshold(fit, *, dr: float = 1.0) -> dict:
    """The shell model's complete-clogging width for a fit: p(rho_max, r0) = 0 for r0/dr < 1/gamma
    (text after the paper's p(rho, r)), i.e. D/dr = 2 r0/dr < 2/gamma.

    Returns ``D_over_dr`` = 2/gamma-hat (MLE), ``lo``/``hi`` from the 95 % profile interval of gamma
    (2/gamma_hi, 2/gamma_lo; an open upper end of gamma gives lo = 0, an open lower end hi = None),
    ``identified`` (gamma's), ``at_bound`` (gamma-hat at the family's lower bound dr/r_min, where the
    threshold is the smallest scanned r0, set by the data range and not measured) and ``text``.
    """
    g = float(fit.mle["gamma"])
    ci = fit.ci.get("gamma") if fit.ci else None
    g_lo, g_hi = (ci if ci is not None else (None, None))
    lo = 0.0 if g_hi is None else 2.0 / g_hi
    hi = None if g_lo is None else 2.0 / g_lo
    bound = dr / fit.r_min if getattr(fit, "r_min", None) else math.nan
    # within 10 % of the bound, as fit_p's notes flag it (its profile there is conditional on the bound)
    at_bound = bool(math.isfinite(bound) and g <= bound * 1.1)
    D = 2.0 / g if g > 0 else math.inf
    iv = f"[{lo:.3g}, {'open' if hi is None else f'{hi:.3g}'}]"
    if at_bound:
        text = (f"2/gamma = {D:.3g} {iv}: gamma-hat within 10 % of the family's bound dr/r_min = {bound:.3g} (the "
                f"threshold can be at most 2 r_min/dr = {2 * fit.r_min / dr:.3g}, the smallest width in the data; "
                "the interval is conditional on the bound): set by the data's range, not measured")
    elif fit.identified.get("gamma"):
        text = f"2/gamma = {D:.3g} {iv}"
    else:
        text = f"not pinned down: 2/gamma = {D:.3g} (MLE), 95 % {iv}"
    return {"D_over_dr": D, "lo": lo, "hi": hi, "r0_over_dr": D / 2.0, "identified": bool(fit.identified.get("gamma")),
            "at_bound": at_bound, "gamma_bound": bound, "text": text}


def threshold_verdict(threshold: dict, D_stopped: float) -> tuple[str, str]:
    """Does the hopper clog where 1/gamma-hat says? ``threshold`` from :func:`clogging_threshold`,
    ``D_stopped`` the widest scanned D/dr that stays stopped (NaN: none). Returns (word, text), word
    ``"not identified"`` (gamma not pinned down or on its bound), ``"no clogging width"``,
    ``"differs"`` (D_stopped outside the threshold's 95 % interval) or ``"consistent"`` (inside)."""
    t = threshold
    if not t["identified"] or t["at_bound"]:
        return "not identified", f"does not pin gamma down ({t['text']})"
    hi = math.inf if t["hi"] is None else t["hi"]
    iv = f"2/gamma = {t['D_over_dr']:.3g} [{t['lo']:.3g}, {hi:.3g}]"
    if not math.isfinite(D_stopped):
        return "no clogging width", f"pins {iv}, but no scanned width stays stopped: nothing to compare"
    if D_stopped > hi:
        return "differs", (f"pins {iv}: the shell model would flow at every width above {hi:.3g}, but the hopper "
                           f"stays stopped up to D/dr = {D_stopped:g}, so it clogs where 1/gamma-hat says it should "
                           "not (**differs**)")
    if D_stopped < t["lo"]:
        return "differs", (f"pins {iv}, above the widest width that stays stopped ({D_stopped:g}): the hopper "
                           "flows where 1/gamma-hat says it should clog (**differs**)")
    return "consistent", f"pins {iv}, which contains the widest width that stays stopped ({D_stopped:g}): consistent"


def _as_fit(params) -> object:
    """A PFit or a mapping {beta, gamma, epsilon} as the object shell_with_fit reads (``.mle``)."""
    if hasattr(params, "mle"):
        return params
    return SimpleNamespace(mle={k: float(params[k]) for k in PARAMS})


def shell_regimes(params, r0_over_dr: Sequence[float], *, q_in: float, steps: int, members: int, seed: int,
                  variant: str = "particles", f: float = 1.0) -> tuple[pd.DataFrame, dict]:
    """The shell model (open-system depth and burn-in, inflow ``q_in`` per step) with p(rho, r) of
    ``params`` (a PFit or {beta, gamma, epsilon}) at every r0/dr: one row per r0 with
    ``r0_over_dr, stopped_fraction, mean_outflow, relative_std`` (members averaged; Fig. 2b/c) and
    the runs' outflow series per r0 (for the comparison with a discrete record)."""
    from comparison.calibrate.crossval import shell_with_fit

    fit = _as_fit(params)
    rows, series = [], {}
    for r0 in r0_over_dr:
        runs = shell_with_fit(fit, r0_over_dr=float(r0), n_shells=None, steps=int(steps), members=int(members),
                              seed=int(seed), f=f, q_in=float(q_in), burn_in=None, variant=variant)
        series[float(r0)] = [r.outflow for r in runs]
        rows.append({"r0_over_dr": float(r0), "stopped_fraction": float(np.mean([r.stopped_fraction() for r in runs])),
                     "mean_outflow": float(np.mean([r.mean_outflow for r in runs])),
                     "relative_std": float(np.nanmean([r.relative_std for r in runs]))
                     if any(r.flowed for r in runs) else math.nan,
                     "n_shells": int(runs[0].params["n_shells"])})
    return pd.DataFrame(rows), series


def hopper_outflow(record: dict, *, dt: float) -> np.ndarray:
    """The record's exits per step of ``dt`` after its transient (the shell model's clock)."""
    from comparison.calibrate.crossval import outflow_steps

    p = record["params"]
    return outflow_steps(passage_times(record["events"]), dt=dt, t_start=float(p["transient"]),
                         t_end=float(p["duration"]))


def _hopper_side(records: Sequence[dict], *, dt: float, dr: float = 1.0):
    """Per orifice width (records of one D pooled): the hopper's columns of :data:`REGIME_COLUMNS` and
    its outflow series on the shell clock."""
    from comparison.calibrate.crossval import flowing_runs

    by_D: dict[float, list[dict]] = {}
    for r in records:
        by_D.setdefault(float(r["params"]["orifice_width"]), []).append(r)
    for D in sorted(by_D):
        recs = by_D[D]
        obs = [hopper_outflow(r, dt=dt) for r in recs]
        x = np.concatenate(obs)
        spans = [float(r["params"]["duration"] - r["params"]["transient"]) for r in recs]
        clog_stop = float(np.average([r["diagnostics"]["stopped_fraction"] for r in recs], weights=spans))
        # clogs that start after the transient (the window of every other column)
        n_clogs = sum(int(np.count_nonzero(r["clogs"]["start"].to_numpy(float) >= float(r["params"]["transient"])))
                      for r in recs)
        yield ({"D_over_dr": D / dr, "r0_over_dr": D / (2 * dr), "hopper_time": float(sum(spans)),
                "hopper_clogs": int(n_clogs), "hopper_clog_stopped_fraction": clog_stop,
                "hopper_stopped_fraction": float(np.mean(x <= 0.5)), "hopper_mean_outflow": float(x.mean()),
                "hopper_relative_std": float(x.std() / x.mean()) if x.mean() > 0 else math.nan,
                "hopper_avalanches": int(sum(flowing_runs(o).size for o in obs))}, obs)


def hopper_side(records: Sequence[dict], *, dt: float, dr: float = 1.0) -> pd.DataFrame:
    """The hopper's columns of :data:`REGIME_COLUMNS` (``D_over_dr`` ... ``hopper_avalanches``), one
    row per orifice width (e.g. for runs without the unclogging kicks)."""
    return pd.DataFrame([h for h, _ in _hopper_side(records, dt=dt, dr=dr)])


def hopper_regimes(records: Sequence[dict], fits: Mapping[str, tuple], *, dt: float, q_in: float, steps: int,
                   members: int, seed: int, dr: float = 1.0) -> pd.DataFrame:
    """Hopper runs over orifice widths next to the shell model with fitted p (columns :data:`REGIME_COLUMNS`).

    ``records``: hopper records (several per D are pooled); ``fits``: name -> (fit or parameters,
    shell-model variant). Hopper side: clogs starting after the transient (no exit for t_clog,
    broken by the kicks) and the
    time fraction they stopped the flow (protocol-dependent), and on the shell model's clock (exits
    per step of ``dt``) the stopped fraction (steps without exit, Fig. 2c), mean outflow and
    std/mean (Fig. 2b). Shell side: the same at r0/dr = D/(2 dr); differences with block-bootstrap
    intervals and verdicts from :func:`comparison.calibrate.crossval.compare_outflows`.
    """
    from comparison.calibrate.crossval import compare_outflows

    rows = []
    for hop, obs in _hopper_side(records, dt=dt, dr=dr):
        D = hop["D_over_dr"] * dr
        for name, (params, variant) in fits.items():
            reg, series = shell_regimes(params, [D / (2 * dr)], q_in=q_in, steps=steps, members=members, seed=seed,
                                        variant=variant)
            comp = compare_outflows(obs, series[D / (2 * dr)], seed=seed, n_resamples=499).table.set_index("quantity")
            st, mo = comp.loc["stopped fraction"], comp.loc["mean outflow per step"]
            rows.append({**hop, "fit": name, "shell_stopped_fraction": float(reg["stopped_fraction"].iloc[0]),
                         "shell_mean_outflow": float(reg["mean_outflow"].iloc[0]),
                         "shell_relative_std": float(reg["relative_std"].iloc[0]),
                         "stopped_difference": float(st["effect"]), "stopped_lo": float(st["effect_lo"]),
                         "stopped_hi": float(st["effect_hi"]), "stopped_verdict": st["verdict"],
                         "outflow_rel_difference": float(mo["effect"]), "outflow_lo": float(mo["effect_lo"]),
                         "outflow_hi": float(mo["effect_hi"]), "outflow_verdict": mo["verdict"]})
    return pd.DataFrame(rows, columns=list(REGIME_COLUMNS))


def jam_coverage(transitions: pd.DataFrame, *, rho_max: float, dr: float = 1.0, fill: float = 0.9,
                 r_max: float = 2.0) -> pd.DataFrame:
    """Where the data see the jam limit (gamma acts only there): per orifice (column ``run`` -> D via
    ``D_over_dr`` if present), the share of particle-trials (sum n) in shells >= 1 with density >=
    ``fill`` rho_max, overall and at r <= ``r_max`` dr, and the moved fraction there."""
    tr = transitions[transitions["shell"] >= 1]
    dense = tr["density"] >= fill * rho_max
    near = tr["r"] <= r_max * dr
    key = "D_over_dr" if "D_over_dr" in tr.columns else "run"
    rows = []
    for k, g in tr.groupby(key):
        d, nr = dense.loc[g.index], near.loc[g.index]
        n = g["n"].to_numpy(float)
        sel = (d & nr).to_numpy()
        rows.append({key: k, "trials": int(n.sum()), "dense_share": float(n[d.to_numpy()].sum() / n.sum()),
                     "dense_near_share": float(n[sel].sum() / n.sum()),
                     "dense_near_trials": int(n[sel].sum()),
                     "moved_fraction_dense_near": float(g["moved"].to_numpy(float)[sel].sum() / n[sel].sum())
                     if n[sel].sum() > 0 else math.nan})
    return pd.DataFrame(rows)


def scan_tasks(seed: int, D_list: Sequence[float], *, duration: float, replicates: int, dt_s: float,
               check_every: int, keys: Mapping | None = None, group: int = 1) -> list[dict]:
    """Hopper keyword dicts of the orifice scan: seeds spawned per (D index, replicate)
    (the hopper study's task seeds: spawned SeedSequence streams keyed (group, i)), transitions sampled
    every ``dt_s``."""
    def task_seed(seed, group, i):
        return int(np.random.SeedSequence(int(seed), spawn_key=(int(group), int(i))).generate_state(1, np.uint64)[0] >> 1)

    base = dict(SCAN_KEYS, **(keys or {}))
    return [dict(base, orifice_width=float(D), duration=float(duration), dt_s=float(dt_s), check_every=int(check_every),
                 seed=task_seed(seed, group, i * 1000 + r)) for i, D in enumerate(D_list) for r in range(replicates)]


# ---------------------------------------------------------------------------------------------
# accuracy vs cost: the avalanche-mean ratio's interval width against simulated time
# ---------------------------------------------------------------------------------------------

def ratio_widths_vs_time(source: str, record: dict, *, dt: float, rho_max: float, fractions, members: int,
                         steps: int, seed: int, wall_per_time: float, observation: str = "gap",
                         dr: float = 1.0) -> pd.DataFrame:
    """The cross-validation's avalanche-mean ratio (shell model with the prefix's fit against the
    prefix's exits) and the relative width (hi - lo)/ratio of its 95 % interval, for the first
    ``fractions`` of one hopper record (columns as :func:`comparison.studies.calibration.widths_vs_time`
    with ``parameter = "avalanche_ratio"``, ``mle`` = the ratio, plus ``lo``, ``hi``, ``n_discrete``).

    Per prefix: fit_p (``observation``, MLE only) on the transitions with t <= cut, the shell model
    with that p at r0/dr = D/(2 dr), inflow W dt (W of the prefix), ``members`` x ``steps`` steps
    (fixed, so the width measures the discrete record's length), compared by
    :func:`comparison.calibrate.crossval.compare_outflows`.
    """
    from comparison.calibrate.crossval import compare_outflows, outflow_steps, shell_with_fit

    p = record["params"]
    D = float(p["orifice_width"])
    tr, ev = record["transitions"], passage_times(record["events"])
    # the prefixes of widths_vs_time: fractions of the sampled span
    t0, t_end = float(tr["t"].min()), float(tr["t"].max())
    rows = []
    for fr in fractions:
        cut = t0 + fr * (t_end - t0)
        sub = tr[tr["t"] <= cut]
        obs = outflow_steps(ev, dt=dt, t_start=t0, t_end=cut)
        W = float(np.count_nonzero((ev >= t0) & (ev < cut)) / (cut - t0))
        try:
            fit = fit_p(sub, dr=dr, rho_max=rho_max, observation=observation, profile=False)
        except ValueError:
            continue
        runs = shell_with_fit(fit, r0_over_dr=D / (2 * dr), n_shells=None, steps=steps, members=members, seed=seed,
                              f=float(p.get("f", 1.0)), q_in=W * dt, burn_in=None)
        row = compare_outflows([obs], [r.outflow for r in runs], seed=seed, n_resamples=499).table.iloc[0]
        ratio, lo, hi = float(row["effect"]), float(row["effect_lo"]), float(row["effect_hi"])
        w = (hi - lo) / ratio if math.isfinite(ratio) and ratio > 0 and math.isfinite(hi - lo) else math.nan
        rows.append({"source": source, "T": float(cut - t0), "wall_s": float(cut - t0) * wall_per_time,
                     "parameter": "avalanche_ratio", "mle": ratio, "rel_width": w, "identified": math.isfinite(w),
                     "n_obs": int(len(sub)), "lo": lo, "hi": hi, "n_discrete": int(row["n_discrete"])})
    return pd.DataFrame(rows)


def _scan_cfg(cfg: dict) -> dict:
    if "hop_scan" in cfg:
        return cfg["hop_scan"]
    from comparison.calibrate.part_common import SCALES

    return SCAN["full" if cfg == SCALES.get("full") else "quick"]


def _fmt_iv(lo, hi) -> str:
    return f"[{lo:.3g}, {'open' if hi is None else f'{hi:.3g}'}]"


# ---------------------------------------------------------------------------------------------
# the section
# ---------------------------------------------------------------------------------------------

def hopper_part(out: Path, cfg: dict, seed: int, files: list[str], progress):
    from comparison.calibrate.pipeline import calibrate_hopper, hopper_records_at_measured_dt, hopper_runs, \
        hopper_sensitivity

    scan = _scan_cfg(cfg)
    t_wall0 = time.perf_counter()
    try:
        rec, dt_recs, dt_info = hopper_records_at_measured_dt(
            dict(orifice_width=6.0, duration=cfg["hop_duration"], seed=seed, n_particles=cfg["hop_n"],
                 width=cfg["hop_width"]))
    except ImportError as exc:  # pragma: no cover - the discrete model is optional at import time
        return f"**Hopper.** not available ({exc}).\n", {"available": False}, None
    progress(0.4, "calibration: hopper fit at the measured dt")
    cal = calibrate_hopper([rec], seed=seed, members=cfg["shell_members"], n_bootstrap=cfg["n_boot"],
                           dt_records={f: [r] for f, r in dt_recs.items()})
    _write_cal(out, "hopper", cal, files)
    dt = cal.units.dt
    # the direct observation model on the same transitions, and its sensitivity (gap model: at bounds)
    fd = fit_p(cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max, observation="direct")
    sens_d = hopper_sensitivity(cal.transitions, cal.units, dt_s=dt, observation="direct",
                                dt_records={f: [r] for f, r in dt_recs.items()})
    sens_d.to_csv(out / "calibration_hopper_sensitivity_direct.csv", index=False)
    files.append("calibration_hopper_sensitivity_direct.csv")
    direct_md = markdown_table(pd.DataFrame([{"parameter": k, "direct model (P = p)": fd.describe(k)} for k in PARAMS]))

    # time-averaged density profile: hopper, shell model with the fit, continuum rho_-/rho_+
    from comparison.calibrate.crossval import density_profiles, shell_with_fit
    from figures.calibration import draw_profiles, draw_regimes

    q_step = rec["flow_rate"] * dt
    prof_run = shell_with_fit(cal.fit, r0_over_dr=3.0, n_shells=None, steps=2000, members=1, seed=seed, f=1.0,
                              q_in=q_step, burn_in=None, record_occupancy=True)[0]
    prof = density_profiles(rec["shells"], prof_run, rho_max=cal.units.rho_max, dr=cal.units.dr, q_per_step=q_step)
    prof.to_csv(out / "calibration_hopper_profile.csv", index=False)
    draw_profiles(prof, out / "calibration_hopper_profile.png", title="hopper D = 6: time-averaged density")
    files += ["calibration_hopper_profile.csv", "calibration_hopper_profile.png"]
    mad_model = float(np.mean(np.abs(prof["shell_model"] - prof["discrete"])))
    below = prof["r_over_dr"] <= 12

    # regimes over D/dr ------------------------------------------------------------------------
    progress(0.45, "calibration: hopper orifice scan")
    tasks = scan_tasks(seed, scan["D"], duration=scan["duration"], replicates=scan["replicates"], dt_s=dt,
                       check_every=int(rec["params"]["check_every"]))
    # the same widths without the kicks (a clog stays): the hopper side of the paper's "no outflow"
    tasks_nk = scan_tasks(seed, scan.get("D_nokick", scan["D"]), duration=scan["duration"], replicates=scan["replicates"], dt_s=dt,
                          check_every=int(rec["params"]["check_every"]), group=2,
                          keys={"effects": list(NO_KICK_EFFECTS)})
    t_scan0 = time.perf_counter()
    both = hopper_runs(tasks + tasks_nk)
    recs, recs_nk = both[:len(tasks)], both[len(tasks):]
    scan_wall = time.perf_counter() - t_scan0
    progress(0.55, "calibration: hopper pooled fit")

    def pool(rs):
        return pd.concat([r["transitions"].assign(run=i, D_over_dr=float(r["params"]["orifice_width"]))
                          for i, r in enumerate(rs)], ignore_index=True)

    pooled, pooled_nk = pool(recs), pool(recs_nk)
    rho_max = cal.units.rho_max  # the pile's packing, measured in the D = 6 calibration silo
    fits, fits_nk = {}, {}
    for obs in ("gap", "direct"):
        fits[obs] = fit_p(pooled, dr=cal.units.dr, rho_max=rho_max, observation=obs, n_bootstrap=cfg["n_boot"],
                          seed=seed)
        fits_nk[obs] = fit_p(pooled_nk, dr=cal.units.dr, rho_max=rho_max, observation=obs)
    thr = {k: clogging_threshold(f, dr=cal.units.dr) for k, f in fits.items()}
    thr_nk = {k: clogging_threshold(f, dr=cal.units.dr) for k, f in fits_nk.items()}
    # the paper's whole gamma range (p := 0 where X <= 0), which fit_p's bound gamma >= dr/r_min excludes
    from comparison.calibrate.threshold import gamma_profile

    gprof = {name: gamma_profile(tr, dr=cal.units.dr, rho_max=rho_max, observation="direct")
             for name, tr in (("kicks", pooled), ("no kicks", pooled_nk))}
    pd.concat([gp.profile.assign(scan=name) for name, gp in gprof.items()], ignore_index=True).to_csv(
        out / "calibration_hopper_gamma_profile.csv", index=False)
    files.append("calibration_hopper_gamma_profile.csv")
    cover = jam_coverage(pooled, rho_max=rho_max, dr=cal.units.dr)
    cover_nk = jam_coverage(pooled_nk, rho_max=rho_max, dr=cal.units.dr)
    side_nk = hopper_side(recs_nk, dt=dt, dr=cal.units.dr)
    # feeding of the shell model: a full silo, inflow = the largest orifice's outflow per step
    W_max = max(r["flow_rate"] for r in recs)
    q_full = W_max * dt
    reg = hopper_regimes(recs, {"gap": (fits["gap"], "particles"), "direct": (fits["direct"], "paper")}, dt=dt,
                         q_in=q_full, steps=scan["steps"], members=scan["members"], seed=seed, dr=cal.units.dr)
    reg = reg.merge(side_nk[["D_over_dr", "hopper_clogs", "hopper_stopped_fraction", "hopper_mean_outflow"]]
                    .rename(columns=lambda c: c if c == "D_over_dr" else "nokick_" + c.removeprefix("hopper_")),
                    on="D_over_dr", how="left")
    reg.to_csv(out / "calibration_hopper_regimes.csv", index=False)
    thr_rows = [{"scan": scan_name, "fit": k, **{kk: v for kk, v in t.items() if kk != "text"}, "text": t["text"]}
                for scan_name, tt in (("kicks", thr), ("no kicks", thr_nk)) for k, t in tt.items()]
    pd.DataFrame(thr_rows).to_csv(out / "calibration_hopper_threshold.csv", index=False)
    pd.concat([cover.assign(scan="kicks"), cover_nk.assign(scan="no kicks")], ignore_index=True).to_csv(
        out / "calibration_hopper_jam_coverage.csv", index=False)
    draw_regimes(reg, out / "calibration_hopper_regimes.png",
                 thresholds={f"2/gamma ({k} fit)": (t["D_over_dr"], t["lo"], t["hi"]) for k, t in thr.items()},
                 title=f"hopper orifice scan vs shell model with pooled fitted p (dt = {dt:g})")
    files += ["calibration_hopper_regimes.csv", "calibration_hopper_threshold.csv",
              "calibration_hopper_jam_coverage.csv", "calibration_hopper_regimes.png"]

    # accuracy vs cost: widths for prefixes of the scan record with the most avalanches ---------
    progress(0.62, "calibration: hopper interval widths vs T")
    hop_rows = reg.drop_duplicates("D_over_dr")
    counts = {float(r["params"]["orifice_width"]): int(hop_rows.set_index("D_over_dr").loc[
        float(r["params"]["orifice_width"]) / cal.units.dr, "hopper_avalanches"]) for r in recs}
    i_best = max(range(len(recs)), key=lambda i: (counts[float(recs[i]["params"]["orifice_width"])], -i))
    r_best = recs[i_best]
    D_best = float(r_best["params"]["orifice_width"])
    wpt = r_best["wall_s"] / r_best["params"]["duration"]
    src = f"hopper D={D_best:g}"
    w_par = widths_vs_time(src, r_best["transitions"], dr=cal.units.dr, rho_max=rho_max, fractions=scan["fractions"],
                           wall_per_time=wpt, observation="direct")
    # half the members, twice the steps: the same model sample for half the open-system burn-ins
    w_ratio = ratio_widths_vs_time(src, r_best, dt=dt, rho_max=rho_max, fractions=scan["fractions"],
                                   members=max(1, scan["members"] // 2), steps=2 * scan["steps"], seed=seed,
                                   wall_per_time=wpt)
    widths = widths_vs_time("hopper D=6", cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max,
                            fractions=(0.125, 0.25, 0.5, 1.0), wall_per_time=rec["wall_s"] / rec["params"]["duration"],
                            observation="direct")
    widths = pd.concat([widths, w_par, w_ratio.drop(columns=["lo", "hi", "n_discrete"])], ignore_index=True)
    w_ratio.to_csv(out / "calibration_hopper_ratio_widths.csv", index=False)
    files.append("calibration_hopper_ratio_widths.csv")
    ok = w_ratio.dropna(subset=["rel_width"])
    ratio_slope = float(np.polyfit(np.log(ok["T"]), np.log(ok["rel_width"]), 1)[0]) if len(ok) >= 3 else math.nan

    # report -------------------------------------------------------------------------------------
    g = cal.fit
    md = (f"**Hopper (D = 6 d, {cfg['hop_n']} disks, {cfg['hop_duration']:g} time units).** Units: "
          f"dr = 1 d (mean diameter), rho_max = {cal.units.rho_max:.3g} /d^2 (pile packing), v0 = W/(D rho_0) = "
          f"{cal.units.v_free:.3g}. Delta t = dr/v0 is measured: a {dt_info['pilot_duration']:g}-time-unit pilot "
          f"gives dr/v0 = {dt_info['dt_pilot']:.3g}, so the transitions are sampled every dt_s = {dt:g} (whole "
          f"read-outs of {cal.extra['readout']:g}); the run itself measures dr/v0 = {cal.extra['dt_measured']:.3g} "
          f"({'within' if cal.extra['dt_matches_measured'] else 'outside'} 10 % of the step). Over-dispersion "
          f"chi2/df = {g.dispersion:.2f} (particles move together; the profile intervals are too narrow by about "
          "its square root, the bootstrap over time blocks is the interval to quote).\n\n" + _fit_md(cal)
          + "\nA gap-model fit at p = 1 (beta at its lower bound, eps large) means the disks move into shells "
          "faster than eq. min's free fraction 1 - rho_inner/rho_max allows: the pile dilates as it flows, so the "
          "packing density is not a hard capacity. The direct model (P = p, the receiving shell's state absorbed "
          f"into p; dispersion {fd.dispersion:.2f}) on the same rows:\n\n" + direct_md
          + "\nCross-validation (shell model with the gap-model p, open-system depth, inflow W dt):\n\n" + _comp_md(cal)
          + "\nSensitivity (+-20 %; the dt rows refit the same trajectory's transitions re-extracted at "
          f"{', '.join(f'{f:g}' for f in dt_info['factors'])} x dt, same seed, identical exits), gap model:\n\n"
          + markdown_table(cal.sensitivity) + "\nand the direct model:\n\n" + markdown_table(sens_d)
          + f"\nTime-averaged density (shells 1-{int(prof['shell'].max())}, rho/rho_max): mean |shell model - hopper| = "
          f"{mad_model:.3f}; the hopper's pile sits at {prof.loc[below, 'discrete'].mean():.2f} for r <= 12 dr, the fitted "
          f"shell model at {prof.loc[below, 'shell_model'].mean():.2f}, the continuum's jammed branch rho_+(r, Q = W dt = "
          f"{q_step:.2f}) at {np.nanmean(prof.loc[below, 'rho_plus']):.2f} and its free branch at "
          f"{np.nanmean(prof.loc[below, 'rho_minus']):.2f} (NaN inside r_crit).\n\n![profile](calibration_hopper_profile.png)\n"
          + "\nCaveats: " + "; ".join(cal.caveats) + ".\n\n"
          "![p check](calibration_hopper_p.png) ![avalanches](calibration_hopper_avalanches.png)\n")
    md += _regime_md(reg, fits, thr, cover, scan, dt, q_full, scan_wall, len(recs), fits_nk, thr_nk, cover_nk)
    md += _extended_md(reg, gprof)
    md += (f"\n**Avalanche-mean ratio against run length** ({src}, the scan record with the most steps-of-dt "
           "avalanches; per prefix: gap fit, shell model with it, ratio model/discrete and its 95 % interval):\n\n"
           + markdown_table(w_ratio[["T", "wall_s", "mle", "lo", "hi", "rel_width", "n_discrete"]])
           + f"\nLog-log slope of the ratio's relative width against T: {ratio_slope:.2f} (sqrt(T): -0.5); the "
           "beta/gamma/epsilon widths of the same prefixes are in the accuracy-versus-cost table below.\n")
    summary = {**_summ(cal), "profile_mad": mad_model, "direct": {k: fd.describe(k) for k in PARAMS},
               "dt": {"pilot": dt_info["dt_pilot"], "dt_s": dt, "measured_in_run": cal.extra["dt_measured"],
                      "matches": cal.extra["dt_matches_measured"]},
               "sensitivity_direct": sens_d.replace({np.nan: None}).to_dict("records"),
               "regimes": reg.replace({np.nan: None}).to_dict("records"),
               "pooled_fit": {k: {p_: f.describe(p_) for p_ in PARAMS} | {"dispersion": f.dispersion}
                              for k, f in fits.items()},
               "threshold": {k: {kk: v for kk, v in t.items()} for k, t in thr.items()},
               "threshold_no_kicks": {k: {kk: v for kk, v in t.items()} for k, t in thr_nk.items()},
               "pooled_fit_no_kicks": {k: {p_: f.describe(p_) for p_ in PARAMS} for k, f in fits_nk.items()},
               "threshold_extended": {name: {"gamma_hat": gp.gamma_hat, "gamma_ci": list(gp.ci),
                                             "D_threshold": list(gp.D_threshold), "identified": gp.identified,
                                             "text": gp.text(), "verdict": _extended_verdict(reg, gp)[0]}
                                      for name, gp in gprof.items()},
               "ratio_width_slope": ratio_slope, "ratio_width_source": src, "wall_s": time.perf_counter() - t_wall0}
    return md, summary, widths


def _as_threshold(gp) -> dict:
    """A :class:`comparison.calibrate.threshold.GammaProfile` as :func:`threshold_verdict`'s input."""
    D, lo, hi = gp.D_threshold
    return {"D_over_dr": D, "lo": 0.0 if lo is None else lo, "hi": hi, "identified": gp.identified,
            "at_bound": False, "text": gp.text()}


def _stopped_widths(reg: pd.DataFrame) -> pd.Series:
    """The scanned D/dr at which the hopper without kicks is stopped for at least half the run."""
    hop = reg.drop_duplicates("D_over_dr")
    return hop[hop["nokick_stopped_fraction"] >= 0.5]["D_over_dr"]


def _widest_stopped(reg: pd.DataFrame) -> float:
    """The widest of :func:`_stopped_widths` (NaN: none), the width a threshold is judged against."""
    stuck = _stopped_widths(reg)
    return float(stuck.max()) if len(stuck) else math.nan


def _extended_verdict(reg: pd.DataFrame, gp) -> tuple[str, str]:
    """:func:`threshold_verdict` for the whole-range profile; when gamma is not identified, the
    data can still exclude every threshold above ``gp.D_excluded_above`` (jammed shells next to the
    orifice that pass particles), which "differs" from a hopper that stays stopped wider than that."""
    D_stuck = _widest_stopped(reg)
    word, text = threshold_verdict(_as_threshold(gp), D_stuck)
    if word == "not identified" and gp.D_excluded_above is not None and D_stuck > gp.D_excluded_above:
        return "differs", (f"every threshold above D/dr = {gp.D_excluded_above:.3g} is impossible (a jammed shell "
                           "inside it passes particles), but the hopper stays stopped up to D/dr = "
                           f"{D_stuck:g}: its clogs are not the paper's jam limit p(rho_max, r0) = 0 (**differs**)")
    return word, text


def _extended_md(reg: pd.DataFrame, gprof: Mapping) -> str:
    parts = []
    for name, gp in gprof.items():
        word, text = _extended_verdict(reg, gp)
        below = gp.gamma_hat < gp.bounded_gamma_min
        bound = f" (below fit_p's bound {gp.bounded_gamma_min:.3g})" if below else ""
        excl = ("" if gp.D_excluded_above is None else
                f", thresholds above D/dr = {gp.D_excluded_above:.3g} impossible")
        parts.append(f"{name}: {gp.text()}{bound}{excl}; {text if word != 'not identified' else 'not identified'}")
    return ("\n**The paper's whole gamma range.** fit_p keeps gamma >= dr/r_min (p > 0 on every row), so it cannot "
            "put the threshold above the smallest scanned width. `comparison.calibrate.threshold.gamma_profile` "
            "fixes gamma on a grid over [0.01, 100] with the paper's p := 0 where X <= 0 (a jammed group with a "
            "move makes that gamma impossible), maximises over beta and eps (direct observation) and takes the "
            "95 % profile interval (`calibration_hopper_gamma_profile.csv`; jammed = density >= rho_max, the D = 6 "
            "pile's packing, so a larger rho_max would jam fewer shells). Against the widest width that stays "
            "stopped without kicks: " + "; ".join(parts) + ".\n")


def _regime_md(reg, fits, thr, cover, scan, dt, q_full, scan_wall, n_runs, fits_nk, thr_nk, cover_nk) -> str:
    hop = reg.drop_duplicates("D_over_dr")
    clogging = hop[hop["hopper_clogs"] > 0]["D_over_dr"]
    D_clog = float(clogging.max()) if len(clogging) else math.nan
    stuck = _stopped_widths(reg)
    show = reg[["D_over_dr", "fit", "hopper_clogs", "hopper_clog_stopped_fraction", "hopper_stopped_fraction",
                "nokick_stopped_fraction", "shell_stopped_fraction", "stopped_difference", "stopped_lo", "stopped_hi",
                "stopped_verdict", "hopper_mean_outflow", "shell_mean_outflow", "outflow_rel_difference",
                "outflow_verdict", "hopper_relative_std", "shell_relative_std"]]
    fit_tab = markdown_table(pd.DataFrame(
        [{"scan": name, "observation": k, **{p: f.describe(p) for p in PARAMS}, "chi2/df": f.dispersion,
          "2/gamma (D/dr)": tt[k]["text"]}
         for name, ff, tt in (("kicks", fits, thr), ("no kicks", fits_nk, thr_nk)) for k, f in ff.items()]))
    words = []
    for k, t in thr.items():
        sh = reg[reg["fit"] == k]
        full = sh[sh["shell_stopped_fraction"] >= 0.99]["D_over_dr"]
        d = sh["stopped_difference"].abs()
        words.append(f"with the {k} fit the shell model stops completely (stopped fraction >= 0.99) at "
                     f"{'D/dr = ' + ', '.join(f'{x:g}' for x in full) if len(full) else 'none of the scanned widths'}, "
                     f"its stopped fraction differs from the hopper's by {d.min():.2f}-{d.max():.2f} "
                     f"({int((sh['stopped_verdict'] == 'differs').sum())} of {len(sh)} widths 'differs')")
    D_stuck = _widest_stopped(reg)
    judged = []
    for name, tt in (("kicks", thr), ("no kicks", thr_nk)):
        for k, t in tt.items():
            word, text = threshold_verdict(t, D_stuck)
            if word != "not identified":
                judged.append(f"the {name} {k} fit {text}")
    if judged:
        verdict = "; ".join(judged)
    else:
        verdict = ("**gamma is not identified** by either pooled scan, so 'does the hopper clog where 1/gamma-hat "
                   "says?' has no quantitative answer from these data")
    near_max = float(pd.concat([cover["dense_near_share"], cover_nk["dense_near_share"]]).max())
    n_bound = sum(t["at_bound"] for t in list(thr.values()) + list(thr_nk.values()))

    def falls(y) -> bool:  # non-increasing in D within 0.02
        return bool(np.all(np.diff(np.asarray(y, float)) <= 0.02))

    shell_falls = all(falls(reg[reg["fit"] == k].sort_values("D_over_dr")["shell_stopped_fraction"]) for k in thr)
    trend = ("Both fall with D (intermittent at small D, free at large D): the fitted shell model has the hopper's "
             "trend but not its numbers." if falls(hop["hopper_stopped_fraction"]) and shell_falls else
             "The stopped fractions do not both fall monotonically with D.")
    return ("\n**Regimes over D/dr (Fig. 2b/c) from the hopper.** "
            f"{n_runs} runs of {scan['duration']:g} time units ({scan['replicates']} per D) in a {SCAN_KEYS['width']:g} d "
            f"silo with {SCAN_KEYS['n_particles']} disks (re-injection, t_clog = {SCAN_KEYS['t_clog']:g}, the model's "
            f"kicks break clogs), and the same widths without the kicks (a clog stays: the paper's 'no outflow'); "
            f"transitions sampled every dt = {dt:g} ({scan_wall:.0f} s wall for both scans on the pool). p(rho, r) "
            "fitted on the transitions pooled over each scan (rho_max of the D = 6 pile; intervals 95 % profile):\n\n"
            + fit_tab
            + "\nThe shell model with each pooled fit of the scan with kicks (gap fit: `particles` variant; direct "
            "fit: `paper` variant, whose p is the moving fraction itself) at r0/dr = D/(2 dr), open-system depth, "
            f"inflow {q_full:.2f} per step (the largest orifice's outflow: a full silo, as the paper's Fig. 2 feeds "
            f"Q_in above capacity), {scan['members']} x {scan['steps']} steps. Stopped fraction = steps of dt without "
            "an exit (Fig. 2c), for the hopper with kicks, without kicks (`nokick_`) and the shell model; the clog "
            "columns count the hopper's clogs after the transient (no exit for t_clog) and the time they stopped the "
            "flow (set by t_clog and the kicks); differences shell - hopper (with kicks) with block-bootstrap 95 % "
            "intervals:\n\n" + markdown_table(show)
            + "\nWhere the data see the jam limit (gamma acts only at rho ~ rho_max): particle-trials in shells with "
            "rho >= 0.9 rho_max within 2 dr of the orifice, per D (kicks; no kicks):\n\n"
            + markdown_table(pd.concat([cover.assign(scan="kicks"), cover_nk.assign(scan="no kicks")],
                                       ignore_index=True))
            + f"\n**Verdict.** The hopper with kicks clogs up to D/dr = {D_clog:g} (clogs after the transient); "
            f"without kicks it stays stopped for at least half the run at D/dr = "
            f"{', '.join(f'{x:g}' for x in stuck) or 'none'}. Its stopped fraction falls from "
            f"{hop['hopper_stopped_fraction'].iloc[0]:.2f} at D/dr = {hop['D_over_dr'].iloc[0]:g} to "
            f"{hop['hopper_stopped_fraction'].iloc[-1]:.2f} at {hop['D_over_dr'].iloc[-1]:g}; "
            + "; ".join(words) + ". " + trend + " Thresholds D/dr = 2/gamma-hat: "
            + "; ".join(f"{name} {k} fit {t['text']}" for name, tt in (("kicks", thr), ("no kicks", thr_nk))
                        for k, t in tt.items())
            + ". Does the hopper clog where 1/gamma-hat says? " + verdict + ". Why gamma is hard to see: complete "
            "clogging in the paper's sense is p(rho_max, r0) = 0, and the hopper's innermost shells rarely reach the "
            f"jam density (at most {near_max:.3f} of the trials at rho >= 0.9 rho_max within 2 dr: an arch is a line "
            "of disks over the orifice, not a packed shell), so its clogs are fitted by beta (small p at moderate "
            "density and small r), not by gamma; and fit_p's family bounds gamma below by dr/r_min (p > 0 on every "
            f"row; {n_bound} of the 4 pooled fits put gamma-hat on that bound), so a threshold above the smallest "
            "scanned D cannot be expressed. Identifying gamma needs (i) a fit that admits rows with p = 0 "
            "(gamma < dr/r_min with p := 0 where X <= 0, as the paper writes it: the whole-range profile below), "
            "(ii) orifices on both sides of the "
            "threshold whose innermost shells reach rho_max (a denser, e.g. frictional, pile or shells thinner than "
            "a diameter at the orifice) and (iii) runs without the kicks long enough that the no-outflow widths "
            "are stopped for good.\n\n![regimes](calibration_hopper_regimes.png)\n")
