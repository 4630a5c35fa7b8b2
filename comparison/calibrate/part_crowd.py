"""Calibration study, part 4: the social-force crowd (a draining room) through the same extraction,
plus (issue 10, crowd and experiment side):

- the queue front R(t) of a crowd fed above its door's capacity against the shock law and the
  shell model with the crowd's fitted p fed the same inflow (:mod:`comparison.calibrate.queue`);
- quasi-stationary density profiles of a draining record against rho_+-(r, Q) and the shell
  model (:func:`draining_profiles`, also used for the real experiment in part 2);
- the avalanche-mean ratio's interval width against simulated time (:func:`avalanche_widths`).

Called by :func:`comparison.studies.calibration.reproduce`; :func:`crowd_part` returns
(markdown, summary, widths).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.pipeline.report import markdown_table
from comparison.calibrate.part_common import SCALES, widths_vs_time
from comparison.calibrate.part_common import (comp_md as _comp_md, fit_md as _fit_md, summ as _summ,
                                              write_cal as _write_cal)

__all__ = ["crowd_part", "QUEUE", "queue_starts", "queue_part", "draining_profiles", "avalanche_widths"]

#: The fed-queue scene: a room ``depth`` x ``width`` (m), a 1 m door in the middle of the wall
#: x = depth, people entering at ``x_entry`` (the far side) at ``rate`` per second for ``t_in`` s,
#: desired speed ``v0``. The crowd's 1 m door passes ~1.5 /s at v0 = 2 m/s (the draining room's
#: quasi-stationary flow), so 2.8 /s is ~1.9x its capacity; the front then reaches ~8 m by the end
#: of the inflow, inside the half-width 10 m (where the queue stops being a half-disc) and 4 m
#: before the inlet. ``runs`` seeds of the crowd, ``members`` shell-model runs.
QUEUE = {"quick": dict(depth=12.0, width=20.0, x_entry=0.6, rate=2.8, t_in=150.0, v0=2.0, runs=3, members=10),
         "full": dict(depth=12.0, width=20.0, x_entry=0.6, rate=2.8, t_in=150.0, v0=2.0, runs=8, members=40)}


#: Moving mean of the shell counts before the threshold (s): 1.5 s, ~5 crowd samples, ~6 model steps
#: (a shell of ~2 people flickers below the threshold as single people step through).
SMOOTH_S = 1.5
#: Fixed thresholds (fractions of rho_max) of the robustness check of the front speed.
THRESHOLD_FRACTIONS = (0.35, 0.65)


def queue_starts(*, rate: float, t_in: float, width: float, x_entry: float, rng: np.random.Generator,
                 margin: float = 1.0) -> np.ndarray:
    """Entries (t_enter, x, y) for :func:`discrete.social_force.run`'s ``starts``: one every 1/rate
    s (a steady inflow Q_in = rate) at x = x_entry, y uniform in [margin, width - margin]. The
    model holds an entry back until its spot is free (the actual entry times are in
    ``final.t_entered``, which gives the measured Q_in)."""
    n = int(math.floor(rate * t_in))
    t = np.arange(n) / rate
    return np.column_stack([t, np.full(n, x_entry), rng.uniform(margin, width - margin, n)])


def _queue_crowd_runs(q: dict, *, dr: float, seed: int):
    from discrete import social_force as sf

    out = []
    for i, ss in enumerate(np.random.SeedSequence(seed).spawn(q["runs"])):
        rng = np.random.default_rng(ss)
        st = queue_starts(rate=q["rate"], t_in=q["t_in"], width=q["width"], x_entry=q["x_entry"], rng=rng)
        t0 = time.perf_counter()
        res = sf.run(n_pedestrians=None, starts=st, desired_speed=q["v0"], duration=q["t_in"] + 10.0,
                     seed=int(rng.integers(2**62)), room_width=q["width"], room_depth=q["depth"], door_width=1.0,
                     shell_dr=dr, stop_when_empty=False)
        out.append({"res": res, "wall": time.perf_counter() - t0})
    return out


def _rate_in(times: np.ndarray, t1: float, t2: float) -> float:
    t = np.asarray(times, float)
    t = t[np.isfinite(t)]
    return float(np.sum((t >= t1) & (t < t2)) / (t2 - t1))


def queue_part(out: Path, cfg_scale: str, seed: int, cal, files: list[str]) -> tuple[str, dict]:
    """The queue front of the crowd fed above capacity, the shell model with the crowd's fitted p
    fed the same inflow, and the shock law (see the module docstring). Writes
    ``calibration_queue.csv`` (the three comparisons), ``calibration_queue_front.csv`` (R(t)
    curves) and ``calibration_queue.png``."""
    from comparison.calibrate.crossval import shell_with_fit, verdict_ratio
    from comparison.calibrate.queue import (FrontRecord, compare_front_speeds, fit_start, front_window, law_front,
                                            midway_threshold, queue_density, queue_front)
    from figures.calibration_queue import draw_queue_front

    q = QUEUE[cfg_scale]
    u = cal.units
    r0 = 0.5
    v0, rho_max = u.v_free, u.rho_max
    R_lo, R_hi = r0 + 3 * u.dr, min(0.5 * q["width"], q["depth"]) - 2 * u.dr
    t0 = time.perf_counter()
    crowd = _queue_crowd_runs(q, dr=u.dr, seed=seed)
    wall_crowd = time.perf_counter() - t0
    # 1. the crowd: fronts with a provisional window (whole inflow) for the flows, then the window
    fronts, flows = [], []
    for c in crowd:
        res = c["res"]
        t_ent = res.final["t_entered"].to_numpy(float)
        Qin = _rate_in(t_ent, 10.0, q["t_in"])
        Qout = _rate_in(res.events["t"].to_numpy(), 10.0, q["t_in"])
        dt_sh = float(np.median(np.diff(np.unique(res.shells["t"]))))
        fr = queue_front(res.shells, rho_threshold=midway_threshold(Qin, Qout, v0=v0, rho_max=rho_max), max_gap=1,
                         smooth=max(1, int(round(SMOOTH_S / dt_sh))))
        fronts.append(fr)
        flows.append((Qin, Qout))
    wins = [front_window(fr, R_lo=R_lo, R_hi=R_hi, t_max=q["t_in"]) for fr in fronts]
    win = (max(w[0] for w in wins), min(w[1] for w in wins))
    recs = []
    for fr, c in zip(fronts, crowd):
        res = c["res"]
        Qin = _rate_in(res.final["t_entered"].to_numpy(float), win[0], win[1])
        Qout = _rate_in(res.events["t"].to_numpy(), win[0], win[1])
        recs.append(FrontRecord(fr, Qin, Qout))
    cmp_crowd = compare_front_speeds(recs, window=win, v0=v0, rho_max=rho_max, seed=seed)
    # why the speeds differ: the queue's density against rho_+(r, Q_out) (the law's jam density)
    dens = [queue_density(c["res"].shells, r.front, t1=win[0], t2=win[1], Q_out=r.Q_out, v0=v0, rho_max=rho_max,
                          dr=u.dr) for c, r in zip(crowd, recs)]
    dens_crowd = float(np.mean([d["ratio"] for d in dens]))
    # how much the threshold choice matters: fixed fractions of rho_max instead of the midway rule
    thr_rows = []
    for frac in THRESHOLD_FRACTIONS:
        alt = []
        for c, r in zip(crowd, recs):
            sh = c["res"].shells
            dt_sh = float(np.median(np.diff(np.unique(sh["t"]))))
            alt.append(FrontRecord(queue_front(sh, rho_threshold=frac * rho_max, max_gap=1,
                                               smooth=max(1, int(round(SMOOTH_S / dt_sh)))), r.Q_in, r.Q_out))
        try:
            ca = compare_front_speeds(alt, window=win, v0=v0, rho_max=rho_max, seed=seed)
            thr_rows.append({"threshold": f"{frac:g} rho_max", "ratio": ca["ratio"], "lo": ca["ratio_lo"],
                             "hi": ca["ratio_hi"]})
        except ValueError:
            thr_rows.append({"threshold": f"{frac:g} rho_max", "ratio": math.nan, "lo": math.nan, "hi": math.nan})
    # 2. the shell model with the crowd's fitted p, the same geometry (r0/dr, room depth) and inflow
    dt = u.dt
    q_in_step = float(np.mean([r.Q_in for r in recs])) * dt
    n_shells = int(math.ceil((q["depth"] - r0) / u.dr))
    steps = int(math.ceil((q["t_in"] + 10.0) / dt))
    t0 = time.perf_counter()
    runs = shell_with_fit(cal.fit, r0_over_dr=r0 / u.dr, n_shells=n_shells, steps=steps, members=q["members"],
                          seed=seed, q_in=q_in_step, burn_in=0, record_occupancy=True)
    wall_model = time.perf_counter() - t0
    m_recs, m_dens, model_ok = [], [], True
    # the shell model in physical units: v0 = dr/dt (= the measured free speed), rho_max = 1/dr^2
    v0_m, rho_m = u.dr / dt, 1.0 / u.dr ** 2
    for run in runs:
        occ = run.occupancy_frame()
        occ = occ.assign(t=occ["t"] * dt, r=occ["r"] * u.dr, area=occ["area"] * u.dr ** 2)
        k1, k2 = int(win[0] / dt), int(win[1] / dt)
        Qout_m = float(run.outflow[k1:k2].mean()) / dt
        Qin_m = float(run.inflow[k1:k2].mean()) / dt
        fr = queue_front(occ, rho_threshold=midway_threshold(Qin_m, Qout_m, v0=v0_m, rho_max=rho_m), max_gap=1,
                         smooth=max(1, int(round(SMOOTH_S / dt))))
        m_recs.append(FrontRecord(fr, Qin_m, Qout_m))
        m_dens.append(queue_density(occ, fr, t1=win[0], t2=win[1], Q_out=Qout_m, v0=v0_m, rho_max=rho_m,
                                    dr=u.dr)["ratio"])
        sel = fr[(fr["t"] >= win[0]) & (fr["t"] <= win[1])]
        if sel.empty or sel["R"].max() < R_lo:
            model_ok = False  # no queue formed in this run
    rows = [{"quantity": "queue front speed dR/dt: crowd vs shock law", "discrete": cmp_crowd["slope"],
             "model": cmp_crowd["slope_law"], "effect": cmp_crowd["ratio"], "effect_lo": cmp_crowd["ratio_lo"],
             "effect_hi": cmp_crowd["ratio_hi"], "effect_kind": "ratio crowd/law", "verdict": cmp_crowd["verdict"],
             "n_discrete": len(recs), "n_model": 0}]
    summary = {"window_s": list(win), "R_lo_m": R_lo, "R_hi_m": R_hi, "Q_in": cmp_crowd["Q_in"],
               "Q_out": cmp_crowd["Q_out"], "crowd_vs_law": {k: cmp_crowd[k] for k in
                                                             ("slope", "slope_law", "ratio", "ratio_lo", "ratio_hi",
                                                              "verdict", "method")},
               "queue_density_over_rho_plus_crowd": dens_crowd,
               "queue_density_over_rho_plus_model": float(np.nanmean(m_dens)) if m_dens else math.nan,
               "threshold_sensitivity": thr_rows,
               "wall_crowd_s": wall_crowd, "wall_model_s": wall_model, "runs": len(recs), "members": len(runs),
               "shell_model": {"r0_over_dr": r0 / u.dr, "n_shells": n_shells, "q_in_per_step": q_in_step,
                               "dt": dt}}
    if model_ok:
        cmp_model = compare_front_speeds(m_recs, window=win, v0=v0_m, rho_max=rho_m, seed=seed)
        rows.append({"quantity": "queue front speed dR/dt: shell model vs shock law", "discrete": cmp_model["slope"],
                     "model": cmp_model["slope_law"], "effect": cmp_model["ratio"], "effect_lo": cmp_model["ratio_lo"],
                     "effect_hi": cmp_model["ratio_hi"], "effect_kind": "ratio model/law",
                     "verdict": cmp_model["verdict"], "n_discrete": 0, "n_model": len(m_recs)})
        rng = np.random.default_rng(seed)
        bc, bm = np.array(cmp_crowd["slopes"]), np.array(cmp_model["slopes"])
        boots = [bm[rng.integers(0, bm.size, bm.size)].mean() / bc[rng.integers(0, bc.size, bc.size)].mean()
                 for _ in range(999)]
        lo, hi = np.quantile(boots, [0.025, 0.975])
        rows.append({"quantity": "queue front speed dR/dt: shell model vs crowd", "discrete": cmp_crowd["slope"],
                     "model": cmp_model["slope"], "effect": cmp_model["slope"] / cmp_crowd["slope"],
                     "effect_lo": float(lo), "effect_hi": float(hi), "effect_kind": "ratio model/crowd",
                     "verdict": verdict_ratio(float(lo), float(hi)), "n_discrete": len(recs), "n_model": len(m_recs)})
        summary["model_vs_law"] = {k: cmp_model[k] for k in ("slope", "slope_law", "ratio", "ratio_lo", "ratio_hi",
                                                             "verdict", "Q_in", "Q_out")}
        summary["model_vs_crowd"] = {"ratio": rows[-1]["effect"], "lo": float(lo), "hi": float(hi),
                                     "verdict": rows[-1]["verdict"]}
    table = pd.DataFrame(rows)
    table.to_csv(out / "calibration_queue.csv", index=False)
    # curves for the figure: every crowd run, every model run, the law through the crowd's mean front
    cur = [fr.assign(source="crowd", run=i) for i, fr in enumerate(fronts)]
    cur += [r.front.assign(source="shell model", run=i) for i, r in enumerate(m_recs)]
    mean = pd.concat(fronts).groupby("t")["R"].mean().reset_index()
    sel = mean[(mean["t"] >= win[0]) & (mean["t"] <= win[1])]
    R1 = fit_start(sel, t1=win[0], Q_in=cmp_crowd["Q_in"], Q_out=cmp_crowd["Q_out"], v0=v0, rho_max=rho_max)
    tl = np.linspace(win[0], q["t_in"] + 10.0, 200)
    cur.append(pd.DataFrame({"t": tl, "R": law_front(tl, t1=win[0], R1=R1, Q_in=cmp_crowd["Q_in"],
                                                     Q_out=cmp_crowd["Q_out"], v0=v0, rho_max=rho_max),
                             "source": "shock law", "run": 0}))
    curves = pd.concat(cur, ignore_index=True)[["source", "run", "t", "R"]]
    curves.to_csv(out / "calibration_queue_front.csv", index=False)
    draw_queue_front(curves, out / "calibration_queue.png", window=win,
                     title=f"crowd fed at {q['rate']:g}/s through a 1 m door: queue front")
    files += ["calibration_queue.csv", "calibration_queue_front.csv", "calibration_queue.png"]
    md = (f"**Queue front against the shock law.** The crowd (v0 = {q['v0']:g} m/s, room {q['depth']:g} m deep x "
          f"{q['width']:g} m wide, 1 m door) is fed at the far wall at {q['rate']:g} /s for {q['t_in']:g} s "
          f"({q['runs']} seeds; measured Q_in = {cmp_crowd['Q_in']:.3g} /s, door outflow Q_out = "
          f"{cmp_crowd['Q_out']:.3g} /s in the window, so Q_in/Q_out = {cmp_crowd['Q_in'] / cmp_crowd['Q_out']:.2f}). "
          "R(t) = the outer edge of the contiguous run of shells (dr as measured) from the door whose density "
          "is at least midway between rho_-(r, Q_in) and rho_+(r, Q_out) (about rho_max/2: closer to the jam than "
          f"to the free flow; one sparse shell bridged, the counts first averaged over {SMOOTH_S:g} s). "
          f"Window: from R = {R_lo:.2f} m (the jam has formed) to R = {R_hi:.2f} m (2 dr before the room's half-width) "
          f"or the end of the inflow: [{win[0]:.1f}, {win[1]:.1f}] s. dR/dt = least-squares slope over the window; "
          "the law's dR/dt = the same fit to the shock law's R(t) at the same times, started at the R(t1) that "
          f"fits the data best, with each run's Q_in, Q_out and the measured units (v0 = {v0:.3g} m/s, rho_max = "
          f"{rho_max:.3g} /m^2). The shell model runs with the crowd's fitted p, r0/dr = {r0 / u.dr:.3g}, "
          f"{n_shells} shells (the room depth), q_in = Q_in dt = {q_in_step:.3g} per step ({len(runs)} runs), "
          f"its law with its own outflow. Intervals: crowd {cmp_crowd['method']}"
          + (f", shell model {cmp_model['method']}" if model_ok else "") + ".\n\n"
          + markdown_table(table[["quantity", "discrete", "model", "effect", "effect_lo", "effect_hi", "effect_kind",
                                  "verdict"]])
          + ("" if model_ok else "\nThe shell model's queue does not reach the window (no comparison).\n")
          + f"\nThe queue's density inside the front (shells wholly behind it, less one) over rho_+(r, Q_out) of "
          f"the law: crowd {dens_crowd:.3f}, shell model {summary['queue_density_over_rho_plus_model']:.3f} "
          f"(the law's speed is inversely proportional to rho_+ - rho_-, so the crowd's queue density alone would "
          f"put its front {100 * (1 / dens_crowd - 1):+.0f} % off the law; it is "
          f"{100 * (cmp_crowd['ratio'] - 1):+.0f} %). "
          "Threshold robustness, crowd/law ratio with fixed thresholds instead of the midway rule: "
          + ", ".join(f"{r['threshold']}: {r['ratio']:.3f} [{r['lo']:.3f}, {r['hi']:.3f}]" for r in thr_rows)
          + f"; the spread {_spread(thr_rows, cmp_crowd['ratio']):.3f} is the systematic error of the front's "
          "definition, to be read next to the statistical interval.\n"
          + "\n![queue front](calibration_queue.png)\n")
    return md, summary


def _spread(rows: list, ratio: float) -> float:
    vals = [r["ratio"] for r in rows if math.isfinite(r["ratio"])]
    return float(max(abs(v - ratio) for v in vals)) if vals else math.nan


def draining_profiles(cal, pos: pd.DataFrame, ev: pd.DataFrame, *, center, inward, r0: float, members: int,
                      seed: int):
    """Quasi-stationary density profiles of a draining record (crowd or experiment) with the
    shells of :func:`comparison.calibrate.pipeline.calibrate_positions` (same thickness, extent
    and first sample, full half-annuli as in its fit), the shell model with the fitted p draining
    the same initial occupancies (``record_occupancy``), and rho_+-(r, Q)
    (:func:`comparison.calibrate.crossval.quasi_stationary_profiles`). Returns (profile, info)."""
    from comparison.calibrate.crossval import quasi_stationary_profiles, shell_with_fit
    from comparison.calibrate.pipeline import crowd_extent, draining_geometry, sampling
    from discrete.extraction import shell_occupancies

    u = cal.units
    geo = draining_geometry(center=center, inward=inward, r0=r0, dr=u.dr,
                            r_extent=crowd_extent(pos, center=center, inward=inward))
    n_sh = geo.n_shells
    times, dt_eff = sampling(pos, u.dt)
    sh = shell_occupancies(pos[pos["t"].isin(times)], geo)
    x0 = sh[sh["t"] == times[0]].sort_values("shell")["n"].to_numpy(float)
    steps = int(4 * (ev["t"].max() - times[0]) / dt_eff + 50)
    runs = shell_with_fit(cal.fit, r0_over_dr=r0 / u.dr, n_shells=n_sh, steps=steps, members=members, seed=seed,
                          initial_occupancy=x0, record_occupancy=True)
    prof, info = quasi_stationary_profiles(sh, ev["t"].to_numpy(), runs, dr=u.dr, dt=dt_eff, rho_max=u.rho_max,
                                           v0=u.v_free)
    info["dt_step"] = dt_eff
    return prof, info


def profile_md(tag: str, prof: pd.DataFrame, info: dict, label: str) -> str:
    """Report paragraph for a quasi-stationary profile (numbers from ``info``)."""
    return (f"**{label}: time-averaged density profile.** Quasi-stationary window = between the exits of the "
            f"20 % and the 80 % quantile of the people (the first exits leave before the queue has formed behind "
            f"them, the last ones drain a dissolving queue): [{info['window_discrete'][0]:.1f}, "
            f"{info['window_discrete'][1]:.1f}] s, Q = {info['Q_discrete']:.3g} /s; the shell model's own window "
            f"(20-80 % of its outflow), Q = {info['Q_model']:.3g} /s. Mean |difference| in units of rho_max over "
            f"{info['shells']} shells: record vs rho_+(r, Q) {info['mad_discrete_rho_plus']:.3f}, vs rho_-(r, Q) "
            f"{info['mad_discrete_rho_minus']:.3f}, vs the nearer branch shell by shell "
            f"{info['mad_discrete_nearer_branch']:.3f}; the record is closer to the jammed branch in "
            f"{info['jam_shells_discrete']} shell(s) out to r = {info['jam_extent_r_over_dr_discrete']:.3g} dr "
            f"(mean |record - rho_+| there {info['mad_discrete_rho_plus_in_jam']:.3f}), to the free one beyond. "
            f"Shell model vs its rho_+ {info['mad_model_rho_plus']:.3f}, vs rho_- {info['mad_model_rho_minus']:.3f}, "
            f"closer to rho_+ in {info['jam_shells_model']} shell(s) (mean |model - rho_+| there "
            f"{info['mad_model_rho_plus_in_jam']:.3f}); record vs shell model {info['mad_discrete_model']:.3f}. "
            + _branch_words(info)
            + f" Files `calibration_{tag}_profile.csv/png`.\n\n![profile](calibration_{tag}_profile.png)\n")


def _branch_words(info: dict) -> str:
    k, n = info["jam_shells_discrete"], info["shells"]
    if k == 0:
        return "The record is nowhere closer to the jammed branch than to the free one."
    if k == n:
        return "The record is closer to the jammed branch in every shell."
    return ("So the jammed branch applies near the exit and the free one further out: a draining room's time "
            "mean is a receding queue, not one stationary state.")


def write_profile(out: Path, tag: str, prof: pd.DataFrame, info: dict, title: str, files: list[str]) -> None:
    from figures.calibration_queue import draw_qs_profiles

    prof.to_csv(out / f"calibration_{tag}_profile.csv", index=False)
    draw_qs_profiles(prof, out / f"calibration_{tag}_profile.png", title=title)
    files += [f"calibration_{tag}_profile.csv", f"calibration_{tag}_profile.png"]


def avalanche_widths(source: str, exit_times: np.ndarray, runs_outflow, *, dt: float, t_start: float,
                     fractions=(0.25, 0.5, 1.0), wall_per_time: float, seed: int = 0) -> pd.DataFrame:
    """The cross-validation's avalanche-mean ratio (model/discrete, :func:`comparison.stats.two_sample`)
    and the relative width of its 95 % interval when only the first fraction of the discrete record
    (and of each model run, the same number of steps) is used. Rows in the format of
    :func:`comparison.studies.calibration.widths_vs_time` with ``parameter = "avalanche_ratio"``."""
    from comparison.calibrate.crossval import compare_outflows, outflow_steps

    t_end = float(np.max(exit_times)) + dt
    obs = outflow_steps(exit_times, dt=dt, t_start=t_start, t_end=t_end)
    rows = []
    for fr in fractions:
        k = max(2, int(round(fr * obs.size)))
        comp = compare_outflows([obs[:k]], [np.asarray(x, float)[:k] for x in runs_outflow], seed=seed, n_resamples=499)
        r = comp.table.iloc[0]
        ok = np.isfinite(r["effect_lo"]) and np.isfinite(r["effect_hi"]) and r["effect"] > 0
        rows.append({"source": source, "T": float(k * dt), "wall_s": float(k * dt * wall_per_time),
                     "parameter": "avalanche_ratio", "mle": float(r["effect"]),
                     "rel_width": float((r["effect_hi"] - r["effect_lo"]) / r["effect"]) if ok else math.nan,
                     "identified": bool(ok), "n_obs": int(r["n_discrete"])})
    return pd.DataFrame(rows)


def crowd_part(out: Path, cfg: dict, seed: int, files: list[str], scale: str | None = None,
               records: list | None = None):
    """Part 4 (module docstring); returns (markdown, summary, widths). ``records``: a list to which
    the draining room is appended as a :class:`comparison.records.record.Record` (for the
    leave-one-room-out transfer)."""
    from comparison.calibrate.crossval import shell_with_fit
    from comparison.calibrate.pipeline import calibrate_positions

    try:
        from discrete import social_force as sf
    except ImportError as exc:  # pragma: no cover
        return f"**Crowd.** not available ({exc}).\n", {"available": False}, None
    # the queue scene's settings are keyed by the study's scale name
    if scale is None:
        scale = next((k for k, v in SCALES.items() if v == cfg), "quick")
    s_queue, s_prof = (int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(2))
    t0 = time.perf_counter()
    room = cfg["crowd_room"]
    res = sf.run(n_pedestrians=cfg["crowd_n"], door_width=1.0, desired_speed=2.0, duration=300.0, seed=seed,
                 trajectories=True, room_width=room, room_depth=room)
    wall = time.perf_counter() - t0
    (x1, y1), (x2, y2) = res.params["door"]
    center = (0.5 * (x1 + x2), 0.5 * (y1 + y2))
    inward = tuple(res.params["outward"])
    cal = calibrate_positions("crowd", res.trajectories, res.events, center=center, inward=inward,
                              r0=0.5, seed=seed, members=cfg["exp_members"], n_bootstrap=cfg["n_boot"])
    _write_cal(out, "crowd", cal, files)
    if records is not None:
        # the draining room as a Record, for the leave-one-room-out transfer
        from comparison.records.record import from_positions

        records.append(from_positions("crowd", res.trajectories, res.params["door"], inward=inward, exit_width=1.0,
                                      events=res.events[["particle", "t"]]))
    md = (f"**Crowd (social force, {cfg['crowd_n']} people, {room:g} m room, 1 m door, v0 = 2 m/s).** Units "
          f"measured from its trajectories like the experiment's: dr = {cal.units.dr:.3g} m, v0 = "
          f"{cal.units.v_free:.3g} m/s, dt = {cal.units.dt:.3g} s, rho_max = {cal.units.rho_max:.3g} /m^2. "
          f"Over-dispersion chi2/df = {cal.fit.dispersion:.2f}.\n\n" + _fit_md(cal)
          + "\nCross-validation:\n\n" + _comp_md(cal) + "\nSensitivity (+-20 %):\n\n" + markdown_table(cal.sensitivity)
          + "\nCaveats: " + "; ".join(cal.caveats) + ".\n\n"
          "![p check](calibration_crowd_p.png) ![avalanches](calibration_crowd_avalanches.png)\n")
    summary = _summ(cal)
    t_end = float(res.events["t"].max()) if len(res.events) else 1.0
    widths = widths_vs_time("crowd", cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max,
                            fractions=(0.25, 0.5, 1.0), wall_per_time=wall / max(t_end, 1e-9))
    # time-averaged density profile of the draining room (quasi-stationary window)
    prof, info = draining_profiles(cal, res.trajectories, res.events, center=center, inward=inward, r0=0.5,
                                   members=cfg["shell_members"] * 2, seed=s_prof)
    write_profile(out, "crowd", prof, info,
                  f"crowd (draining room): time-averaged density, rho_max = {cal.units.rho_max:.3g} /m^2", files)
    md += "\n" + profile_md("crowd", prof, info, "Crowd")
    summary["profile"] = info
    # the avalanche-mean ratio's interval width against simulated time (same prefixes as beta's)
    times = np.sort(res.trajectories["t"].unique())
    from discrete.extraction import sample_times

    st = sample_times(times, cal.units.dt)
    dt_eff = float(np.median(np.diff(st)))
    x_runs = shell_with_fit(cal.fit, r0_over_dr=0.5 / cal.units.dr, n_shells=cal.shell["n_shells"],
                            steps=int(4 * (t_end - st[0]) / dt_eff + 50), members=cfg["exp_members"], seed=seed,
                            initial_occupancy=_first_occupancy(res.trajectories, st[0], center, inward, cal))
    aw = avalanche_widths("crowd", res.events["t"].to_numpy(), [r.outflow for r in x_runs], dt=dt_eff,
                          t_start=float(st[0]),
                          wall_per_time=wall / max(t_end, 1e-9), seed=s_prof)
    widths = pd.concat([widths, aw], ignore_index=True)
    aw_ok = aw.dropna(subset=["rel_width"])
    slope = float(np.polyfit(np.log(aw_ok["T"]), np.log(aw_ok["rel_width"]), 1)[0]) if len(aw_ok) >= 2 else math.nan
    summary["avalanche_ratio_width_slope"] = slope
    md += ("\n**Avalanche-mean ratio against simulated time.** The ratio model/crowd and its 95 % interval "
           "(two_sample bootstrap) from the first 25 / 50 / 100 % of the draining room's exits (the model runs "
           "truncated to the same number of steps):\n\n"
           + markdown_table(aw[["T", "mle", "rel_width", "n_obs"]].rename(columns={"mle": "ratio",
                                                                                  "n_obs": "crowd avalanches"}))
           + f"\nLog-log slope of the relative width against T: {slope:.2f} (the sqrt(T) law is -0.5; "
           "the discrete side's avalanche count limits it: the model side has many runs).\n")
    # the queue front of a crowd fed above capacity
    try:
        q_md, q_sum = queue_part(out, scale, s_queue, cal, files)
    except ValueError as exc:
        q_md, q_sum = f"**Queue front.** not measured: {exc}.\n", {"error": str(exc)}
    md += "\n" + q_md
    summary["queue"] = q_sum
    return md, summary, widths


def _first_occupancy(pos: pd.DataFrame, t0: float, center, inward, cal) -> np.ndarray:
    """Shell occupancies at the first sample with the calibration's shells (its initial state)."""
    from discrete.extraction import ShellGeometry, shell_occupancies

    geo = ShellGeometry(center=center, inward=inward, r0=0.5, dr=cal.units.dr, n_shells=int(cal.shell["n_shells"]))
    occ = shell_occupancies(pos[pos["t"] == t0], geo)
    return occ.sort_values("shell")["n"].to_numpy(float)
