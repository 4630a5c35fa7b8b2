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

import time
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from comparison.columns import RUN, TIME
from comparison.runs.tasks import cores
from comparison.pipeline.progress import Progress
from comparison.pipeline.report import ReportSection, section_start

from comparison.analysis.evacuation import (CONTROL_DEFAULTS, ROOM_DOOR, accuracy_table, evacuation_table, events_of,
                                            experiment_comparison, intermittency, minimum_verdict, seed_summary)
from comparison.reports.evacuation import evacuation_markdown
from comparison.studies._evacuation_core import (FIT_EXPERIMENTS, _one_run, experiment_setup, experiment_task,
                                                 run_tasks, task_seed)

__all__ = ["SCALES", "FITTED", "PAPER", "FIT_RESULT", "room_task", "fis_tasks", "accuracy_tasks", "experiment_tasks",
           "reproduce", "main"]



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


# --------------------------------------------------------------------------------------------
# The report section
# --------------------------------------------------------------------------------------------

def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Report section "Evacuation (social force)": figures, CSV tables and Markdown."""
    from comparison.stats.avalanches import t_clog_scan
    from figures.evacuation import (draw_accuracy, draw_experiments, draw_faster_is_slower,
                                    draw_intermittency)

    cfg, progress, out = section_start(out_dir, scale=scale, scales=SCALES, progress=progress)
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

    md, summary = evacuation_markdown(paper_params=PAPER, fitted_params=FITTED, fitted_command=FITTED_COMMAND,
                                      fit_result=FIT_RESULT, control_defaults=CONTROL_DEFAULTS, room_door=ROOM_DOOR,
                                      t_clog_s=T_CLOG, fit_experiments=FIT_EXPERIMENTS, n_cores=cores(), cfg=cfg,
                                      summ=summ, mv=mv, inter=inter, scan=scan, exp_table=exp_table, acc=acc,
                                      runs=runs, sim_wall=sim_wall, scale=scale, n_room=n_room)
    files = ["evacuation_faster_is_slower.png", "evacuation_faster_is_slower.csv",
             "evacuation_faster_is_slower_runs.csv", "evacuation_intermittency.png", "evacuation_intermittency.csv",
             "evacuation_tclog_scan.csv", "evacuation_experiments.png", "evacuation_experiments.csv",
             "evacuation_experiments_nt.csv", "evacuation_accuracy.png", "evacuation_accuracy.csv"]
    return ReportSection(title="Evacuation (social force)", markdown=md, key="evacuation", summary=summary,
                         files=files)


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
