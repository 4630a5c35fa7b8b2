"""Evacuation with the social-force model (Helbing, Farkas & Vicsek, Nature 407, 487, 2000).

Report section "Evacuation (social force)". Data functions return DataFrames with documented
columns; drawing is in :mod:`figures.evacuation`; simulations go through
:func:`discrete.social_force.run` on ``workers`` processes (:func:`run_tasks`), every run with
its own integer seed from a spawned :class:`numpy.random.SeedSequence` (:func:`task_seed`), so
the numbers do not depend on the number of workers.

1. Faster is slower (:func:`faster_is_slower`, :func:`minimum_verdict`): evacuation time of 200
   people through a 1 m door against the desired speed v0; is the minimum interior, at which v0?
   Intermittency at high v0 (:func:`intermittency`): time lapses between passages, their
   power-law tail exponent alpha (alpha <= 2: clogging, Zuriguel et al., Sci. Rep. 4, 7324, 2014)
   and burst sizes (passages between lapses > t_clog) with the geometric fit.
2. The experiments' own rooms (:func:`experiment_setup`, :func:`experiment_runs`,
   :func:`compare_with_experiment`): the Wuppertal 2018 0.5 m bottleneck and the AO_300 3 m
   bottleneck, each person entering where and when the recording first sees them; N(t), flow,
   specific flow, time-gap distributions (:func:`comparison.stats.two_sample`); the paper's
   parameters against one fitted set (:mod:`comparison.studies._evacuation_fit`, stored in
   :data:`FITTED`).
3. Accuracy versus cost (:func:`accuracy_vs_cost`): evacuation time and flow against the
   time-step control and the neighbour cut-off, with wall time.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, RUN, TIME
from comparison.runs.tasks import cores
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table

__all__ = ["SCALES", "FITTED", "task_seed", "run_tasks", "evacuation_table", "seed_summary",
           "minimum_verdict", "intermittency", "ExperimentSetup", "experiment_setup",
           "flow_of", "n_of_t", "gap_frames", "compare_with_experiment", "fit_objective",
           "reproduce"]


from comparison.studies._evacuation_core import (  # noqa: F401  (re-exported)
    EVAC_COLUMNS,
    EXP_DESIRED_SPEED,
    EXP_DIAMETERS,
    ExperimentSetup,
    FINISHED_FRACTION,
    FIT_EXPERIMENTS,
    MinimumVerdict,
    Segment,
    _one_run,
    _paired_rise,
    _plain,
    _trajectory_keys,
    compare_with_experiment,
    evacuation_table,
    experiment_radii,
    experiment_setup,
    experiment_task,
    fit_objective,
    flow_censored,
    flow_of,
    gap_frames,
    intermittency,
    measured_passages,
    minimum_verdict,
    n_of_t,
    push_from_walls,
    run_tasks,
    seed_summary,
    task_seed,
)



# --------------------------------------------------------------------------------------------
# Parameter sets, scales, task lists
# --------------------------------------------------------------------------------------------

#: The paper's parameters (the model's defaults; diameters of :data:`EXP_DIAMETERS` in the
#: experiments' rooms, see there).
PAPER = {"A": 2000.0, "B": 0.08, "tau": 0.5}

#: The fitted parameter set of :mod:`comparison.studies._evacuation_fit` (a Latin-hypercube design
#: over A, B, A_wall, B_wall, desired_speed, tau, kappa with few seeds, the best points again with
#: more seeds, the minimiser of :func:`fit_objective` rounded to two digits, validated on fresh
#: seeds and on an out-of-sample run). Produced by :data:`FITTED_COMMAND`; :data:`FIT_RESULT` is
#: what it printed.
FITTED = {"A": 1000.0, "B": 0.055, "A_wall": 450.0, "B_wall": 0.018, "desired_speed": 1.0, "tau": 0.33, "kappa": 840.0}
FITTED_COMMAND = "python -m comparison.studies.evacuation fit --out DIR"
FIT_RESULT = {
    "stages": {"n_design": 360, "design_members": 2, "top": 30, "refine_members": 8, "validate_members": 16},
    "ranges": {"A": [300.0, 5000.0], "B": [0.02, 0.3], "A_wall": [30.0, 3000.0], "B_wall": [0.01, 0.1], "desired_speed": [0.6, 1.8], "tau": [0.3, 1.0], "kappa": [0.0, 240000.0]},
    "validation": {
        "wuppertal2018_040_c_56_h-": {"J": 1.1856, "J_se": 0.0259, "J_exp": 1.1476, "rel_err": 0.033, "rel_err_se": 0.0226, "n_out_min": 73, "n": 75, "J_half": 1.6985, "in_fit": True},
        "ao_300": {"J": 7.2765, "J_se": 0.0017, "J_exp": 6.6892, "rel_err": 0.0878, "rel_err_se": 0.0003, "n_out_min": 348, "n": 348, "J_half": 14.4549, "in_fit": True},
        "wuppertal2018_030_c_56_h0": {"J": 1.2363, "J_se": 0.0193, "J_exp": 1.1232, "rel_err": 0.1006, "rel_err_se": 0.0172, "n_out_min": 73, "n": 75, "J_half": 1.7944, "in_fit": False},
    },
    "capacity": {"points": 360, "narrow_within": 35, "wide_half_min_given_narrow": 13.5355, "wide_half_exp": 7.6889, "wide_capacity_within": 46, "narrow_best_err_given_wide": 0.4185, "desired_speed_max_given_wide": 1.315, "both": 0},
}


#: Experiments compared in the report (the second Wuppertal run is out of sample for the fit).
COMPARE_EXPERIMENTS = ("wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0", "ao_300")

ROOM_N = 200
ROOM_DOOR = 1.0
T_CLOG = 2.0  # s: a lapse longer than twice the mean lapse at v0 = 1 m/s (J ~ 1/s) is a clog
T_CLOG_SCAN = (1.0, 2.0, 3.0, 5.0)

SCALES = {
    # smoke: the tests' end-to-end check (a small crowd), not a reproduction
    "smoke": dict(room_n=25, fis_speeds=(1.0, 2.0, 5.0), fis_members=2, fis_duration=120.0,
                  exp_members=1, experiments=("wuppertal2018_040_c_56_h-",), acc_v0=2.0, acc_members=2,
                  acc=(("dt_safety", (0.5, 0.25)), ("cutoff", (1.0, 2.0))), n_boot=200, n_resamples=49,
                  tail_boot=0),
    "quick": dict(fis_speeds=(0.6, 1.0, 2.0, 3.0, 5.0), fis_members=4, fis_duration=600.0,
                  exp_members=2, acc_v0=2.0, acc_members=2,
                  acc=(("dt_safety", (1.0, 0.5, 0.25)), ("cutoff", (1.0, 2.0, 3.0))),
                  n_boot=2000, n_resamples=499, tail_boot=0),
    "full": dict(fis_speeds=(0.6, 0.8, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0), fis_members=8,
                 fis_duration=900.0, exp_members=6, acc_v0=2.0, acc_members=6,
                 acc=(("dt_safety", (1.0, 0.5, 0.25, 0.125)), ("dt_max", (0.05, 0.02, 0.01, 0.005)),
                      ("cutoff", (0.8, 1.0, 1.5, 2.0, 3.0, 4.0))),
                 n_boot=5000, n_resamples=999, tail_boot=500),
}

#: Model defaults of the controls in the accuracy study (the study says whether they hold).
def _model_defaults() -> dict:
    from discrete.social_force import DEFAULTS

    return {k: float(DEFAULTS[k][0]) for k in ("dt_safety", "dt_max", "cutoff")}


CONTROL_DEFAULTS = _model_defaults()


def room_task(*, v0: float, seed: int, duration: float, n: int = ROOM_N, **keys) -> dict:
    """Keywords for one run of the paper's set-up: ``n`` = 200 people, a 1 m door, the default room."""
    return dict(n_pedestrians=int(n), door_width=ROOM_DOOR, desired_speed=float(v0), duration=float(duration),
                seed=int(seed), shells=False, **keys)


def _label(params: dict) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in params.items())


def _safe_run(task: dict) -> dict:
    """:func:`_one_run`, but a numerical blow-up (FloatingPointError) becomes ``failed=True``
    (the accuracy study records which settings blow up instead of aborting)."""
    try:
        return _one_run(task)
    except FloatingPointError as exc:
        return dict(particle=np.zeros(0, np.int64), t=np.zeros(0), wall_s=float("nan"), diagnostics={},
                    params={}, failed=True, error=str(exc))


def _dedupe(tasks: Sequence[dict]) -> tuple[list[dict], list[int]]:
    """Unique tasks and, per task, the index of its unique copy (tasks with array values are
    never merged)."""
    uniq: list[dict] = []
    seen: dict = {}
    where = []
    for t in tasks:
        key = None
        if all(isinstance(v, (int, float, str, bool, type(None))) for v in t.values()):
            key = tuple(sorted((k, float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                               for k, v in t.items()))
        if key is not None and key in seen:
            where.append(seen[key])
            continue
        if key is not None:
            seen[key] = len(uniq)
        where.append(len(uniq))
        uniq.append(t)
    return uniq, where


def lone_stop_distance(v0: float, *, radius: float, door_width: float = ROOM_DOOR, A: float = 2000.0,
                       B: float = 0.08, mass: float = 80.0, tau: float = 0.5) -> float:
    """Where a lone person at rest on the door's axis cannot move on: the largest distance (m)
    before the door line at which the jambs' repulsion (the wall term of
    :func:`discrete.social_force.interaction_forces`) outweighs the driving force m v0 / tau, or
    NaN if it never does (the person walks through). Only the repulsion acts at rest
    (no friction, no overlap on the axis for a body narrower than the door)."""
    from discrete import social_force as sf

    h = door_width / 2
    walls = [((0.0, -50.0), (0.0, -h)), ((0.0, h), (0.0, 50.0))]  # the door wall, x = 0
    x = -np.linspace(0.0, 1.5, 301)[::-1]
    pos = np.column_stack([x, np.zeros_like(x)])
    F = np.array([sf.interaction_forces(p[None, :], np.zeros((1, 2)), [radius], walls=walls, A=A, B=B)[0, 0]
                  for p in pos])
    stuck = x[F + mass * v0 / tau < 0.0]
    return float(-stuck.min()) if stuck.size else float("nan")


def fis_tasks(speeds: Sequence[float], members: int, *, seed: int, duration: float, group: int = 0,
              n: int = ROOM_N, **keys) -> tuple[list[dict], list[dict]]:
    """Faster-is-slower tasks: member i at every speed uses seed ``task_seed(seed, group, i)`` (the
    same initial crowd at every v0: common random numbers make the differences sharper)."""
    tasks, meta = [], []
    for v in speeds:
        for i in range(members):
            s = task_seed(seed, group, i)
            tasks.append(room_task(v0=v, seed=s, duration=duration, n=n, **keys))
            meta.append({"v0": float(v), "member": i, "seed": s})
    return tasks, meta


def events_of(results: Sequence[dict], meta: Sequence[dict], *, where: Callable[[dict], bool]) -> pd.DataFrame:
    """Escape events (``run``, ``particle``, ``t``) of the selected runs, ``run`` = member."""
    parts = [pd.DataFrame({RUN: m["member"], PARTICLE: r["particle"], TIME: r["t"]})
             for r, m in zip(results, meta) if where(m)]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({RUN: [], PARTICLE: [], TIME: []})


def accuracy_tasks(controls, members: int, *, v0: float, seed: int, duration: float,
                   group: int = 1, n: int = ROOM_N) -> tuple[list[dict], list[dict]]:
    """One run per (control value, member); member i has the same seed for every setting."""
    tasks, meta = [], []
    for ctrl, values in controls:
        for val in values:
            for i in range(members):
                s = task_seed(seed, group, i)
                # the model's default is left implicit, so the defaults of all controls are one run
                keys = {} if CONTROL_DEFAULTS.get(ctrl) == float(val) else {ctrl: float(val)}
                tasks.append(room_task(v0=v0, seed=s, duration=duration, n=n, **keys))
                meta.append({"control": ctrl, "value": float(val), "member": i, "seed": s})
    return tasks, meta


#: Columns of :func:`accuracy_table`.
ACC_COLUMNS = ("control", "value", "default", "members", "failed", "evac_time_s", "flow_per_s", "evac_err",
               "evac_err_se", "flow_err", "flow_err_se", "wall_s", "wall_ratio", "steps", "dt_mean_s")


def accuracy_table(results: Sequence[dict], meta: Sequence[dict], *, n: int, duration: float) -> pd.DataFrame:
    """Accuracy versus cost: per (control, value) the mean evacuation time and flow, their paired
    relative differences (same seeds) from the most accurate setting of that control (smallest
    ``dt_safety``/``dt_max``, largest ``cutoff``) with standard errors over seeds, the mean wall
    time per run and its ratio to the model's default setting. Columns :data:`ACC_COLUMNS`."""
    rows = []
    df = pd.DataFrame([dict(m, T=(np.max(r["t"]) if len(r["t"]) >= n else np.nan), J=flow_of(r["t"]),
                            wall=r["wall_s"], failed=bool(r.get("failed", False)),
                            steps=r["diagnostics"].get("steps", np.nan), dt=r["diagnostics"].get("dt_mean_s", np.nan))
                       for r, m in zip(results, meta)])
    for ctrl, g in df.groupby("control", sort=False):
        ref_val = g["value"].max() if ctrl == "cutoff" else g["value"].min()
        ref = g[g["value"] == ref_val].set_index("member")
        wall_def = g[g["value"] == CONTROL_DEFAULTS.get(ctrl, np.nan)]["wall"].mean()
        for val, h in g.groupby("value", sort=True):
            h = h.set_index("member")
            eT = (h["T"] / ref["T"] - 1.0).dropna()
            eJ = (h["J"] / ref["J"] - 1.0).dropna()
            k = len(h)
            rows.append({"control": ctrl, "value": float(val), "default": bool(val == CONTROL_DEFAULTS.get(ctrl)),
                         "members": k, "failed": int(h["T"].isna().sum()),  # blew up or did not finish
                         "evac_time_s": float(h["T"].mean()), "flow_per_s": float(h["J"].mean()),
                         "evac_err": float(eT.mean()) if eT.size else float("nan"),
                         "evac_err_se": float(eT.std(ddof=1) / math.sqrt(eT.size)) if eT.size > 1 else float("nan"),
                         "flow_err": float(eJ.mean()) if eJ.size else float("nan"),
                         "flow_err_se": float(eJ.std(ddof=1) / math.sqrt(eJ.size)) if eJ.size > 1 else float("nan"),
                         "wall_s": float(h["wall"].mean()), "wall_ratio": float(h["wall"].mean() / wall_def),
                         "steps": float(h["steps"].mean()), "dt_mean_s": float(h["dt"].mean())})
    return pd.DataFrame(rows, columns=list(ACC_COLUMNS))


def experiment_tasks(setups: dict, param_sets: dict[str, dict], members: int, *, seed: int,
                     group: int = 2) -> tuple[list[dict], list[dict]]:
    """Tasks for every (parameter set, experiment, member); member i has the same seed (the same
    body sizes) under every parameter set."""
    tasks, meta = [], []
    for label, params in param_sets.items():
        for j, (name, setup) in enumerate(setups.items()):
            for i in range(members):
                s = task_seed(seed, group, j, i)
                tasks.append(experiment_task(setup, seed=s, params=params))
                meta.append({"source": label, "experiment": name, "member": i, "seed": s})
    return tasks, meta


def experiment_comparison(results: Sequence[dict], meta: Sequence[dict], setups: dict, *, seed: int,
                          n_resamples: int) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Per (parameter set, experiment): :func:`compare_with_experiment` plus the clog-aware flow.

    Returns ``(table, nt, gaps)``: table columns ``source``, ``experiment``, ``width_m``,
    ``J_censored`` (mean :func:`flow_censored`), ``flow_censored_err`` and the keys of
    :func:`compare_with_experiment`, ``wall_crossings`` (summed over runs), ``wall_s``; ``nt``
    (``experiment``, ``source``, ``member``, ``t``, ``N``) and ``gaps`` (``experiment``,
    ``source``, ``gap_s``) for :func:`figures.evacuation.draw_experiments`, the measured
    record under source ``measured``.
    """
    rows, nt, gaps = [], [], []
    for name, setup in setups.items():
        t = np.sort(setup.exp_times)
        nt.append(pd.DataFrame({"experiment": name, "source": "measured", "member": 0, "t": t,
                                "N": np.arange(1, t.size + 1)}))
        gaps.append(pd.DataFrame({"experiment": name, "source": "measured", "gap_s": np.diff(t)}))
    keys = list(dict.fromkeys((m["source"], m["experiment"]) for m in meta))
    for c, (src, name) in enumerate(keys):
        setup = setups[name]
        sel = [(r, m) for r, m in zip(results, meta) if m["source"] == src and m["experiment"] == name]
        runs = [measured_passages(r, setup) for r, _ in sel]
        row = {"source": src, "experiment": name, "width_m": setup.width_m}
        jc = np.array([flow_censored(x, n=setup.ids.size, t_end=setup.duration) for x in runs])
        row["J_censored"] = float(jc.mean())
        row.update(compare_with_experiment(runs, setup.exp_times, fps=setup.fps, width=setup.width_m,
                                           seed=np.random.SeedSequence(seed, spawn_key=(3, c)),
                                           n_resamples=n_resamples))
        row["flow_censored_err"] = row["J_censored"] / row["J_exp"] - 1.0
        row["wall_crossings"] = int(sum(r["diagnostics"].get("wall_crossings", 0) for r, _ in sel))
        row["wall_s"] = float(np.mean([r["wall_s"] for r, _ in sel]))
        rows.append(row)
        for (r, m), x in zip(sel, runs):
            x = np.sort(x)
            nt.append(pd.DataFrame({"experiment": name, "source": src, "member": m["member"], "t": x,
                                    "N": np.arange(1, x.size + 1)}))
            gaps.append(pd.DataFrame({"experiment": name, "source": src, "gap_s": np.diff(x)}))
    return pd.DataFrame(rows), pd.concat(nt, ignore_index=True), pd.concat(gaps, ignore_index=True)


# --------------------------------------------------------------------------------------------
# The report section
# --------------------------------------------------------------------------------------------

def _fmt_ci(m, lo, hi, f=".2f") -> str:
    return f"{m:{f}} [{lo:{f}}, {hi:{f}}]"


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Report section "Evacuation (social force)": figures, CSV tables and Markdown."""
    from comparison.stats.avalanches import t_clog_scan
    from figures.evacuation import (draw_accuracy, draw_experiments, draw_faster_is_slower,
                                    draw_intermittency)

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: {', '.join(SCALES)}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    t0 = time.perf_counter()

    # every run of the section in one pool, longest first (load balance on 2 cores)
    n_room = cfg.get("room_n", ROOM_N)
    fis_t, fis_m = fis_tasks(cfg["fis_speeds"], cfg["fis_members"], seed=seed, duration=cfg["fis_duration"],
                             n=n_room)
    acc_t, acc_m = accuracy_tasks(cfg["acc"], cfg["acc_members"], v0=cfg["acc_v0"], seed=seed,
                                  duration=cfg["fis_duration"], n=n_room)
    setups = {n: experiment_setup(n) for n in cfg.get("experiments", COMPARE_EXPERIMENTS)}
    sets = {"paper": dict(PAPER), "fitted": dict(FITTED)}
    exp_t, exp_m = experiment_tasks(setups, sets, cfg["exp_members"], seed=seed)
    tasks = fis_t + acc_t + exp_t
    uniq, where = _dedupe(tasks)  # the accuracy study's default settings are one run per seed
    cost = [t.get("desired_speed", 1.0) ** 2 * (1.0 / t.get("dt_safety", 0.5)) if "starts" not in t else 1.0
            for t in uniq]
    order = np.argsort(cost)[::-1]
    res_sorted = run_tasks([uniq[i] for i in order], workers=workers, progress=progress.sub(0.0, 0.85),
                           label="evacuation runs", runner=_safe_run)
    res_u: list[dict] = [None] * len(uniq)  # type: ignore[list-item]
    for k, i in enumerate(order):
        res_u[i] = res_sorted[k]
    res = [res_u[w] for w in where]
    fis_r, acc_r, exp_r = res[:len(fis_t)], res[len(fis_t):len(fis_t) + len(acc_t)], res[len(fis_t) + len(acc_t):]
    sim_wall = time.perf_counter() - t0
    progress(0.86, "evacuation: analysis")

    # 1. faster is slower
    runs = evacuation_table(fis_r, fis_m, n=n_room, duration=cfg["fis_duration"])
    summ = seed_summary(runs)
    mv = minimum_verdict(runs, n_boot=cfg["n_boot"], seed=np.random.SeedSequence(seed, spawn_key=(10,)))
    runs.to_csv(out / "evacuation_faster_is_slower_runs.csv", index=False)
    summ.to_csv(out / "evacuation_faster_is_slower.csv", index=False)
    draw_faster_is_slower(summ, runs, out / "evacuation_faster_is_slower.png", v0_star=mv.v0_star)
    v_hi, v_lo = max(cfg["fis_speeds"]), 1.0
    inter, lapses, tails, sizes, bursts = [], {}, {}, {}, {}
    for j, v in enumerate(cfg["fis_speeds"]):
        evs = events_of(fis_r, fis_m, where=lambda m, v=v: m["v0"] == v)
        it = intermittency(evs, t_clog=T_CLOG, n_bootstrap=cfg["tail_boot"], n_resamples=cfg["n_resamples"],
                           seed=np.random.SeedSequence(seed, spawn_key=(11, j)))
        inter.append(dict(v0=v, **it["row"]))
        if v in (v_lo, v_hi):
            key = f"v0 = {v:g} m/s"
            lapses[key], tails[key], sizes[key], bursts[key] = it["lapses"], it["tail"], it["sizes"], it["bursts"]
    inter = pd.DataFrame(inter)
    inter.to_csv(out / "evacuation_intermittency.csv", index=False)
    draw_intermittency(lapses, tails, sizes, bursts, out / "evacuation_intermittency.png", t_clog=T_CLOG)
    hi_ev = events_of(fis_r, fis_m, where=lambda m: m["v0"] == v_hi)
    scan = pd.concat([t_clog_scan(g[TIME].to_numpy(), t_clog_values=T_CLOG_SCAN).assign(member=r)
                      for r, g in hi_ev.groupby(RUN)], ignore_index=True)
    scan = scan.groupby("t_clog", as_index=False).agg(n_avalanches=("n_avalanches", "sum"),
                                                      mean_size=("mean_size", "mean"),
                                                      clogged_fraction=("clogged_fraction", "mean"))
    scan.to_csv(out / "evacuation_tclog_scan.csv", index=False)

    # 2. experiments
    exp_table, nt, gaps = experiment_comparison(exp_r, exp_m, setups, seed=seed, n_resamples=cfg["n_resamples"])
    exp_table.to_csv(out / "evacuation_experiments.csv", index=False)
    nt.to_csv(out / "evacuation_experiments_nt.csv", index=False)
    draw_experiments(nt, gaps, out / "evacuation_experiments.png")

    # 3. accuracy versus cost
    acc = accuracy_table(acc_r, acc_m, n=n_room, duration=cfg["fis_duration"])
    acc.to_csv(out / "evacuation_accuracy.csv", index=False)
    draw_accuracy(acc, out / "evacuation_accuracy.png")
    progress(1.0, "evacuation done")

    md, summary = _markdown(cfg=cfg, summ=summ, mv=mv, inter=inter, scan=scan, exp_table=exp_table, acc=acc,
                            runs=runs, sim_wall=sim_wall, scale=scale, n_room=n_room)
    files = ["evacuation_faster_is_slower.png", "evacuation_faster_is_slower.csv",
             "evacuation_faster_is_slower_runs.csv", "evacuation_intermittency.png", "evacuation_intermittency.csv",
             "evacuation_tclog_scan.csv", "evacuation_experiments.png", "evacuation_experiments.csv",
             "evacuation_experiments_nt.csv", "evacuation_accuracy.png", "evacuation_accuracy.csv"]
    return ReportSection(title="Evacuation (social force)", markdown=md, key="evacuation", summary=summary,
                         files=files)


#: Accuracy target of the cost study: a setting is good enough when the seed-mean evacuation time
#: and flow differ from the most accurate setting by at most this fraction.
ACC_TOL = 0.05


def recommend(acc: pd.DataFrame, *, tol: float = ACC_TOL) -> pd.DataFrame:
    """Per control: the cheapest setting within ``tol`` of the most accurate one (|evac_err| and
    |flow_err| <= tol, no failed run), whether the model's default is itself within ``tol``, and
    the resolution of the comparison (twice the largest standard error over seeds: differences
    below it are seed noise, and a ``tol`` below it cannot be certified)."""
    rows = []
    for ctrl, g in acc.groupby("control", sort=False):
        ok = g[(g["evac_err"].abs() <= tol) & (g["flow_err"].abs() <= tol) & (g["failed"] == 0)]
        best = ok.loc[ok["wall_s"].idxmin()] if len(ok) else None
        d = g[g["default"]]
        se = np.nanmax(np.r_[g["evac_err_se"].to_numpy(float), g["flow_err_se"].to_numpy(float), np.nan])
        rows.append({"control": ctrl, "default": CONTROL_DEFAULTS.get(ctrl),
                     "default_ok": bool(len(d) and d.index[0] in ok.index),
                     "resolution": float(2 * se) if np.isfinite(se) else float("nan"),
                     "cheapest_ok": float(best["value"]) if best is not None else float("nan"),
                     "cheapest_ok_wall_ratio": float(best["wall_ratio"]) if best is not None else float("nan")})
    return pd.DataFrame(rows)


def _markdown(*, cfg, summ, mv, inter, scan, exp_table, acc, runs, sim_wall, scale, n_room) -> tuple[str, dict]:
    hi = inter.loc[inter["v0"].idxmax()]
    lo_row = inter[inter["v0"] == 1.0]
    lo = lo_row.iloc[0] if len(lo_row) else inter.iloc[0]
    fis_cols = ["v0", "members", "mean", "ci_lo", "ci_hi", "censored", "flow_mean", "flow_sd"]
    it_cols = ["v0", "n_lapses", "lapse_mean_s", "lapse_max_s", "alpha", "alpha_lo", "alpha_hi", "n_tail",
               "verdict", "n_bursts", "burst_mean", "burst_lo", "burst_hi", "burst_gof_p"]
    ex_cols = ["source", "experiment", "n_exp", "n_sim", "J_exp", "J_sim", "J_censored", "flow_censored_err",
               "Js_exp", "Js_sim", "J_half_exp", "J_half_sim", "gap_ratio", "gap_ratio_lo", "gap_ratio_hi", "gap_shape_p", "nt_max_dev",
               "wall_crossings"]
    acc_cols = ["control", "value", "default", "members", "failed", "evac_time_s", "flow_per_s", "evac_err",
                "evac_err_se", "flow_err", "flow_err_se", "wall_s", "wall_ratio", "dt_mean_s"]
    rec = recommend(acc)
    paper = exp_table[exp_table["source"] == "paper"]
    fitted = exp_table[exp_table["source"] == "fitted"]
    fit_in = fitted[fitted["experiment"].isin(FIT_EXPERIMENTS)]
    within = bool(len(fit_in) and (fit_in["flow_censored_err"].abs() <= 0.15).all())

    ao = exp_table[(exp_table["experiment"] == "ao_300") & (exp_table["source"] == "fitted")]
    half_ao = f"{ao['J_half_sim'].iloc[0]:.1f}/s" if len(ao) else "n/a"
    half_ao_exp = f"{ao['J_half_exp'].iloc[0]:.1f}/s" if len(ao) else "n/a"

    st = FIT_RESULT["stages"]
    fit_txt = (f"(1) a Latin-hypercube design of {st['n_design']} points over "
               + ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in FIT_RESULT["ranges"].items())
               + f" ({st['design_members']} seeds per point and room), (2) the best {st['top']} again with "
               f"{st['refine_members']} fresh seeds, (3) the best of those rounded to two digits")
    val_txt = "; ".join(f"{k}{'' if v['in_fit'] else ' (out of sample)'}: {v['J']:.2f}/s vs {v['J_exp']:.2f}/s "
                        f"({100 * v['rel_err']:+.1f} % +- {100 * v['rel_err_se']:.2g} %)"
                        for k, v in FIT_RESULT["validation"].items())
    cap = FIT_RESULT["capacity"]
    wu = exp_table[(exp_table["experiment"] == FIT_EXPERIMENTS[0]) & (exp_table["source"] == "fitted")]
    js_narrow = float(wu["J_half_sim"].iloc[0] / wu["width_m"].iloc[0]) if len(wu) else float("nan")
    js_wide = float(ao["J_half_sim"].iloc[0] / ao["width_m"].iloc[0]) if len(ao) else float("nan")
    js_narrow_exp = float(wu["J_half_exp"].iloc[0] / wu["width_m"].iloc[0]) if len(wu) else float("nan")
    js_wide_exp = float(ao["J_half_exp"].iloc[0] / ao["width_m"].iloc[0]) if len(ao) else float("nan")
    wu_half_txt = ""
    if len(wu) and wu["J_half_sim"].iloc[0] > 1.15 * wu["J_half_exp"].iloc[0]:
        wu_half_txt = (f"In Wuppertal, too, the simulated first half passes faster than the measured one "
                       f"({wu['J_half_sim'].iloc[0]:.2f}/s against {wu['J_half_exp'].iloc[0]:.2f}/s); the whole-run "
                       "flow agrees because the simulated outflow slows down later (short clogs).")

    cens = runs[runs["censored"]]
    stuck_txt = ""
    if len(cens):
        v_c = float(cens["v0"].min())
        left = cens[cens["v0"] == v_c]
        rad = np.linspace(0.25, 0.35, 41)  # the default diameters 0.5-0.7 m
        dist = np.array([lone_stop_distance(v_c, radius=r) for r in rad])
        if np.isfinite(dist).any():
            r_star = float(rad[np.isfinite(dist)].min())
            stuck_txt = (
                f" At v0 = {v_c:g} m/s, {len(left)} of {int((runs['v0'] == v_c).sum())} runs end with "
                f"{int((left['n'] - left['n_exited']).max())} or fewer people still inside at {cfg['fis_duration']:g} s: "
                f"a lone person of radius >= {r_star:.3f} m stops {np.nanmax(dist):.2f} m before the door "
                f"line, where the jambs' repulsion (paper A, B) outweighs the driving force m v0/tau = "
                f"{80 * v_c / 0.5:.0f} N (`lone_stop_distance`); in the crowd the people behind pushed the "
                "others through. A property of the paper's parameters at low v0, not a numerical failure.")

    cut_ok = rec[rec["control"] == "cutoff"]
    cut_txt = ""
    if len(cut_ok) and np.isfinite(cut_ok["cheapest_ok"].iloc[0]) and \
            cut_ok["cheapest_ok"].iloc[0] < CONTROL_DEFAULTS["cutoff"]:
        c = float(cut_ok["cheapest_ok"].iloc[0])
        jump = PAPER["A"] * math.exp(-(c - 0.6) / PAPER["B"])  # r_ij = 0.6 m, the mean pair
        cut_txt = (f"The cut-off default stays {CONTROL_DEFAULTS['cutoff']:g} m although {c:g} m passes: at "
                   f"{c:g} m the pair force of two mean bodies jumps by {jump:.2g} N at the cut-off "
                   f"({100 * jump / (80 * 1.0 / 0.5):.0f} % of the driving force m v0/tau at 1 m/s), an error "
                   f"this table cannot resolve; at {CONTROL_DEFAULTS['cutoff']:g} m the jump is "
                   f"{PAPER['A'] * math.exp(-(CONTROL_DEFAULTS['cutoff'] - 0.6) / PAPER['B']):.1g} N.")

    def flows(df):
        return "; ".join(f"{r.experiment}: {r.J_censored:.2f}/s vs {r.J_exp:.2f}/s measured "
                         f"({100 * r.flow_censored_err:+.0f} %)" for r in df.itertuples())

    alpha_txt = (f"alpha = {hi['alpha']:.2f} [{hi['alpha_lo']:.2f}, {hi['alpha_hi']:.2f}] "
                 f"({int(hi['n_tail'])} arrests in the tail, t_min = {hi['t_min_s']:.2g} s): {hi['verdict']}")
    rec_txt = "; ".join(
        f"`{r.control}`: default {r.default:g} {'is' if r.default_ok else 'is NOT'} within {ACC_TOL:.0%} of the "
        f"finest setting; cheapest setting within it: {r.cheapest_ok:g} (wall-time ratio to the default "
        f"{r.cheapest_ok_wall_ratio:.2f}); resolution of the comparison +-{100 * r.resolution:.1f} % "
        f"(2 SE over seeds){' - coarser than the tolerance, so this is indicative only' if r.resolution > ACC_TOL else ''}"
        for r in rec.itertuples())
    md = f"""
Social-force model of Helbing, Farkas & Vicsek (Nature 407, 487, 2000), `discrete/social_force.py`,
paper parameters unless stated (m = 80 kg, tau = 0.5 s, A = 2000 N, B = 0.08 m, k = 1.2e5 kg/s²,
kappa = 2.4e5 kg/(m s)). Scale `{scale}`; simulations took {sim_wall:.0f} s of wall time on
{cores()} worker processes (shared machine). Seeds: spawned `SeedSequence` streams per run; the
same crowd (positions, body sizes) at every desired speed and every numerical setting.

### Faster is slower

{n_room} people, random starts in the default 15 m x 15 m room, a {ROOM_DOOR:g} m door; evacuation
time = last exit (runs that did not finish within {cfg['fis_duration']:g} s count as that time,
a lower bound, column `censored`); {cfg['fis_members']} seeds per speed, Student-t 95 % intervals.

**Verdict:** {mv.text}. T(v_max)/T(v0*) = {mv.ratio_high:.2f}.{stuck_txt}

{markdown_table(summ[fis_cols])}
![faster is slower](evacuation_faster_is_slower.png)

### Intermittent outflow at high desired speed

Time lapses between consecutive exits (pooled over seeds, within runs), power-law tail of the
arrests (lapses >= t_clog = {T_CLOG:g} s) by the continuous MLE, t_min >= t_clog chosen by KS and
re-chosen in every bootstrap replicate (`comparison.stats.arrest_tail`); alpha <= 2 means a
diverging mean lapse, i.e. clogging (Zuriguel et al., Sci. Rep. 4, 7324, 2014). Bursts = exits
between lapses > t_clog = {T_CLOG:g} s (censored first/last burst of a run dropped), geometric fit
with a parametric-bootstrap KS p-value (`comparison.stats.exponential_gof`).

**At v0 = {hi['v0']:g} m/s:** {alpha_txt}; mean lapse {hi['lapse_mean_s']:.2f} s, longest
{hi['lapse_max_s']:.1f} s; {int(hi['n_bursts'])} bursts, mean size {hi['burst_mean']:.1f}
[{hi['burst_lo']:.1f}, {hi['burst_hi']:.1f}], geometric-law KS p = {hi['burst_gof_p']:.2g}.
At v0 = {lo['v0']:g} m/s: alpha = {lo['alpha']:.2f} [{lo['alpha_lo']:.2f}, {lo['alpha_hi']:.2f}] ({lo['verdict']}),
longest lapse {lo['lapse_max_s']:.1f} s.

{markdown_table(inter[it_cols])}
Sensitivity of the bursts at v0 = {hi['v0']:g} m/s to t_clog (sum over seeds of the bursts,
mean of the per-run mean sizes and clogged time fractions):

{markdown_table(scan)}
![intermittency](evacuation_intermittency.png)

### The experiments' own rooms

Each recorded person enters the simulation where and when the recording first sees them (all 75 at
frame 0 in Wuppertal 2018; 148 of 348 at frame 0 in AO_300, the others later), desired speed
{EXP_DESIRED_SPEED} m/s (Weidmann's mean free walking speed) towards the nearest point of the exit
line (the end of the bottleneck); passages are counted at the data's measurement line with the
data's rule (`comparison.records.datasets.crossing_times` on trajectories sampled at the recording's
frame rate). Body diameters uniform in [{EXP_DIAMETERS[0]}, {EXP_DIAMETERS[1]}] m, clipped so that nobody
starts overlapping a recorded neighbour: the paper's 0.5-0.7 m do not fit the recorded crowds
(median nearest-neighbour distance 0.42-0.44 m at frame 0) and cannot pass the 0.5 m bottleneck at
all (the model refuses such a door). AO_300: the waiting area is 4 m wider on both sides than the
geometry file (its sides are the camera's view, 200 people walk in through them), and side
entrants start 3 m further out, 3 m / v0 earlier (placed at the view's edge they would land on the
simulated crowd and, as the model holds an entry back until its spot is free, wait there for up to
~40 s, distorting the arrival schedule). Wuppertal: the geometry of
the data README, a back wall at y = 7 m.

Flow `J_censored` = (N-1)/(t_last - t_first), with t_last = the end of the run if someone never
passed (a clog cannot hide behind the flow of the few who passed); `J_sim` is the plain
(N-1)/(t_last - t_first) of the passages; specific flow `Js` = J / width. Time gaps are compared in
whole frames with `comparison.stats.two_sample` (runs pooled): `gap_ratio` = mean simulated gap /
mean measured gap with its 95 % interval, `gap_shape_p` the Cramér-von Mises permutation p-value
of equal distributions; `nt_max_dev` = max_t |N_sim(t) - N_exp(t)| of the first seed.

**Paper parameters:** {flows(paper)}.

**Fitted set** ({_label(FITTED)}). How: `{FITTED_COMMAND}`
(`comparison/studies/_evacuation_fit.py`) minimises the sum over {', '.join(FIT_EXPERIMENTS)} of the
squared relative error of `J_censored` (runs count as finished when >= {FINISHED_FRACTION:.0%} passed),
mean over seeds, in three stages: {fit_txt}. A_wall and B_wall are the wall term's own strength and
range (JuPedSim's `obstacle_scale`; the paper uses A and B for walls too). **Validation** with
{FIT_RESULT['stages']['validate_members']} fresh seeds: {val_txt}. Re-checked here with {cfg['exp_members']} seeds:
{flows(fitted)}. **Within 15 % in both fitted experiments: {'yes' if within else 'no'}** (at this
scale's seeds; the validation above is the tighter check).

**What the fit does not match: the capacity of the 3 m bottleneck.** With the fitted set the
simulated AO_300 crowd first passes at {half_ao} (flow over the first half of the passages) against
{half_ao_exp} measured and then waits for the late entrants, whose arrival schedule sets the
whole-run flow; so the whole-run flow of AO_300 tests the arrival schedule more than the model.
{wu_half_txt}
Over the {cap['points']} design points, the {cap['narrow_within']} that pass the Wuppertal flow within
15 % all have an AO_300 first-half flow of at least {cap['wide_half_min_given_narrow']:.1f}/s
({cap['wide_half_min_given_narrow'] / cap['wide_half_exp']:.1f}x the measured
{cap['wide_half_exp']:.1f}/s); the {cap['wide_capacity_within']} whose AO_300 first-half flow is within
15 % of the measured one all have v0 <= {cap['desired_speed_max_given_wide']:.2f} m/s, and the
best of them misses the Wuppertal flow by {100 * cap['narrow_best_err_given_wide']:.0f} %; {cap['both']} points do
both{': no point of the design gives the capacities of both rooms' if cap['both'] == 0 else ''}. First-half specific
flows (J_half / width): measured {js_narrow_exp:.1f} /(m s) at 0.5 m and {js_wide_exp:.1f} /(m s) at 3 m,
simulated with the fitted set {js_narrow:.1f} and {js_wide:.1f} /(m s).

The set fitted to the whole measured N(t) instead, with bodies from the data and the anisotropy,
is in the section "The crowd's capacity" (issue 18): it meets capacity within 10 % and N(t) within
5 % in all three rooms, each predicted by a fit that did not see it.

{markdown_table(exp_table[ex_cols])}
![experiments](evacuation_experiments.png)

### Accuracy versus cost

{n_room} people, v0 = {cfg['acc_v0']:g} m/s, {cfg['acc_members']} seeds (the same crowds for every
setting); `evac_err`, `flow_err` = seed-mean of the paired relative differences from the most
accurate setting of the control (smallest `dt_safety` / `dt_max`, largest `cutoff`), with standard
errors; wall time per run (loaded machine: compare ratios, `wall_ratio` = against the default).
Single runs are chaotic, so a difference within about 2 standard errors is seed noise, not step
error.

**Recommendation:** {rec_txt}. {cut_txt}

{markdown_table(acc[acc_cols])}
![accuracy versus cost](evacuation_accuracy.png)
"""
    summary = {
        "faster_is_slower": {"v0_star": mv.v0_star, "t_star_s": mv.t_star, "t_star_ci": list(mv.t_star_ci),
                             "interior": mv.interior, "ratio_high": mv.ratio_high,
                             "boot_interior": mv.boot_interior},
        "high_speed": {"v0": float(hi["v0"]), "alpha": float(hi["alpha"]),
                       "alpha_ci": [float(hi["alpha_lo"]), float(hi["alpha_hi"])], "verdict": str(hi["verdict"]),
                       "n_bursts": int(hi["n_bursts"]), "burst_mean": float(hi["burst_mean"])},
        "experiments": {f"{r.source}/{r.experiment}": {"J_exp": float(r.J_exp), "J_censored": float(r.J_censored),
                                                       "rel_err": float(r.flow_censored_err)}
                        for r in exp_table.itertuples()},
        "fitted": dict(FITTED), "fitted_within_15pct": within,
        "fit_validation": FIT_RESULT["validation"], "fit_capacity": FIT_RESULT["capacity"],
        "accuracy": rec.to_dict("records"),
        "sim_wall_s": sim_wall,
    }
    return md, summary


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m comparison.studies.evacuation fit [options]``: the parameter fit of
    :mod:`comparison.studies._evacuation_fit` (``fit --help`` lists the options)."""
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "fit":
        print("usage: python -m comparison.studies.evacuation fit [--seed S] [--out DIR] [--n-design N] ...")
        return 2
    from comparison.studies._evacuation_fit import main as fit_main

    return fit_main(argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
