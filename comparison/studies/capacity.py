"""The crowd's capacity (issue 18): one social-force set against the whole measured N(t).

The earlier fit (issue 9, :mod:`comparison.studies._evacuation_fit`) matched the whole-run flow,
which the late entrants' arrival schedule sets at AO_300: its crowd passed the 3 m bottleneck at
1.9x the measured capacity. Here the objective is the record itself, in all three shipped rooms
replayed with their measured entry times and positions (:mod:`comparison.records.replay`):

- ``nt_mad``: the mean over time of |N_sim(t) - N_exp(t)| (persons) on a 0.1 s grid from 0 to the
  later of the two last passages; ``nt_rel`` = nt_mad / people in the room;
- ``capacity``: flow between the 20 % and the 80 % passage, (n80 - n20)/(t80 - t20) (1/s),
  ``cap_err`` = capacity_sim / capacity_exp - 1;
- the time-gap distribution (mean-gap ratio, in the evacuation study's comparison).

Objective of a room: cap_err^2 + nt_rel^2 (seed means); of a fit: the sum over its rooms.

Model forms (:data:`FORMS`): "circular", Helbing-Farkas-Vicsek 2000 with the wall term's own
A_wall, B_wall (as in issue 9), plus the anisotropy of Helbing & Molnar (1995), w(phi) = lambda +
(1 - lambda)(1 + cos phi)/2 (effect ``anisotropy``, ``lambda_aniso``); "elliptical", the same with
the elliptical specification II of Johansson, Helbing & Shukla (2007) (effect ``elliptical``,
``dt_ellipse``); "turning", the circular form with bodies that turn (effect ``turning``, the
repulsion on the shoulders' discs, ``turn_social`` = 0; ``turn_force`` fitted, the depth ratio
fixed; docs/social_force.md, "Bodies that turn: the frontier measured": not fitted yet). Body diameters come from the data, not the fit: uniform between the 5 % and 25 %
quantiles of the nearest-neighbour distance of the people within 2 m of the measurement line
(:func:`body_diameters`), the contact distance of the densest pairs, pooled over the runs of one
participant series (:func:`series_bodies`: per run, that distance also measures how hard the
crowd pressed); the 0.5 m Wuppertal door admits them.

The fit (:func:`fit_search`; ``python3 -m comparison.studies.capacity fit --out DIR [--form F]``):
a Latin hypercube over the form's ranges (global), a second hypercube in a box of +-25 % (log
scale for strengths and ranges) around the best global points (local), then the best points of
each objective again with more seeds (refine; :func:`ranking_noise` reports the paired seed noise
of each gap it ranks), for the joint fit (all three rooms) and for each leave-one-room-out fit
(two rooms, predicting the third). :data:`FITTED` and :data:`FITTED_ELLIPTICAL` hold the stored
results, ``comparison/data/capacity/design.csv`` their designs (:func:`load_design`, the frontier);
the quick report replays the fits and the reference sets (:data:`REFERENCES`) on fresh seeds.

Specific flow against width (:func:`specific_flow_scan`): the fitted crowd in straight
bottlenecks of 0.8-3.0 m (a 2 m corridor behind a door in a 10 m x 8 m room), capacity / width,
against the published range (Seyfried et al. 2009; Liao et al. 2014) and the three measured rooms.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table
from comparison.studies._evacuation_core import task_seed
from comparison.studies._evacuation_fit import design as _design
from comparison.records.replay import (CROWD_EFFECTS, REPLAYS, capacity, crowd_radii, crowd_task, experiment_setup,
                                      measured_passages,
                              nt_distance, record_metrics)

__all__ = ["ROOMS", "FIT_RANGES", "ELLIPTICAL_RANGES", "TURNING_RANGES", "FORMS", "FITTED", "FITTED_ELLIPTICAL", "PEER_REFERENCES",
           "peer_evaluate", "PAPER", "ISSUE9", "JOHANSSON2007", "REFERENCES", "REFERENCE_DT", "capacity", "nt_distance",
           "record_metrics", "body_diameters", "series_bodies", "on_bounds", "ship", "FITS", "specific_flow_verdict", "SERIES", "evaluate", "point_table", "ranking_noise", "tied_predictions", "fit_search", "design_summary", "load_design", "frontier_table", "body_sensitivity", "elasticity", "specific_flow_scan",
           "step_accuracy", "goal_runs", "goal_claims", "GOAL_GROUP", "STALL_S", "reproduce", "main"]

#: The three shipped rooms (replay names -> datasets).
ROOMS: tuple[str, ...] = tuple(REPLAYS.values())
#: Effects of every run here: the paper's, the anisotropy and the geodesic route (issue 27).
EFFECTS = CROWD_EFFECTS

#: Parameters searched and their ranges (low, high, scale). Bodies are fixed by measurement (the
#: published shoulder breadths), k by the paper. Probes at Wuppertal 040 with 0.43 m bodies
#: (seed 101): sliding friction clogs the 0.5 m door (kappa 2e4: 32 of 75 pass; kappa 0: 53), so
#: kappa's range stops at 5e4; v0 up to 1.9 m/s and contact repulsion down to 10 N keep the pushing
#: crowds the 0.5 m door needs inside the box.
FIT_RANGES: dict[str, tuple[float, float, str]] = {
    "A": (30.0, 2000.0, "log"), "B": (0.03, 0.4, "log"),
    "A_wall": (10.0, 1000.0, "log"), "B_wall": (0.005, 0.05, "log"),
    "desired_speed": (1.1, 1.9, "lin"), "tau": (0.2, 0.8, "lin"), "kappa": (0.0, 5e4, "lin"),
    "lambda_aniso": (0.0, 1.0, "lin"),
}
#: The elliptical form's search (effect ``elliptical``, Johansson et al. 2007): its soft, long-ranged
#: repulsion (A in N at contact), the look-ahead Delta t, and the circular fit's other keys.
ELLIPTICAL_RANGES: dict[str, tuple[float, float, str]] = {
    "A": (2.0, 500.0, "log"), "B": (0.1, 1.2, "log"),
    "A_wall": (2.0, 1000.0, "log"), "B_wall": (0.01, 0.5, "log"),
    "desired_speed": (0.6, 1.8, "lin"), "tau": (0.3, 1.0, "lin"), "kappa": (0.0, 2.4e5, "lin"),
    "lambda_aniso": (0.0, 1.0, "lin"), "dt_ellipse": (0.0, 2.0, "lin"),
}
#: The turning form's search (effect ``turning``): the circular box and the squeeze of a full turn
#: (docs/social_force.md, "Bodies that turn: the frontier measured": its best points turn at 26-29 N).
TURNING_RANGES: dict[str, tuple[float, float, str]] = dict(FIT_RANGES, turn_force=(5.0, 500.0, "log"))
#: The forms a fit can search: name -> (ranges, effects, fixed keys).
FORMS: dict[str, tuple[dict, tuple[str, ...], dict]] = {
    "circular": (FIT_RANGES, EFFECTS, {}),
    "elliptical": (ELLIPTICAL_RANGES, EFFECTS + ("elliptical",), {"cutoff": 3.0}),
    "turning": (TURNING_RANGES, EFFECTS + ("turning",), {"turn_social": 0.0}),
}
_ALL_KEYS = tuple(dict.fromkeys([*FIT_RANGES, *ELLIPTICAL_RANGES, *TURNING_RANGES]))
#: Helbing, Farkas & Vicsek (2000), with the bodies of the data and Weidmann's v0 (their 0.5-0.7 m
#: bodies cannot pass the 0.5 m door) and isotropic (lambda = 1).
PAPER = {"A": 2000.0, "B": 0.08, "k": 1.2e5, "kappa": 2.4e5, "tau": 0.5, "desired_speed": 1.34, "lambda_aniso": 1.0}
#: The whole-run-flow fit of issue 9 (comparison.studies.evacuation.FITTED), isotropic.
ISSUE9 = {"A": 1000.0, "B": 0.055, "A_wall": 450.0, "B_wall": 0.018, "desired_speed": 1.0, "tau": 0.33,
          "kappa": 840.0, "lambda_aniso": 1.0}
_ELL_EFFECTS = list(EFFECTS + ("elliptical",))
#: [Issue 18, superseded: fitted with the nearest-neighbour bodies (0.23-0.34 m) and the exit-line aim;
#: not refitted with the published bodies and geodesic routes, so the report no longer replays it.]
#: Stored result of ``python3 -m comparison.studies.capacity fit --form elliptical --out DIR`` (seed
#: 2018, 64 global + 16 local points, 3 candidates per fit with 12 refine seeds, 8 validation seeds;
#: bodies per participant series): each leave-one-out fit chose among its own candidates only.
FITTED_ELLIPTICAL: dict[str, dict] = {
    "joint": {"A": 117.5, "B": 0.5956, "A_wall": 18.66, "B_wall": 0.05343, "desired_speed": 1.705, "tau": 0.7826, "kappa": 218800.0, "lambda_aniso": 0.489, "dt_ellipse": 1.1, "cutoff": 3.0, "effects": _ELL_EFFECTS},
    "loo:wuppertal2018_040_c_56_h-": {"A": 117.5, "B": 0.5956, "A_wall": 18.66, "B_wall": 0.05343, "desired_speed": 1.705, "tau": 0.7826, "kappa": 218800.0, "lambda_aniso": 0.489, "dt_ellipse": 1.1, "cutoff": 3.0, "effects": _ELL_EFFECTS},
    "loo:wuppertal2018_030_c_56_h0": {"A": 83.78, "B": 0.316, "A_wall": 73.17, "B_wall": 0.05448, "desired_speed": 1.345, "tau": 0.9154, "kappa": 94840.0, "lambda_aniso": 0.07568, "dt_ellipse": 1.553, "cutoff": 3.0, "effects": _ELL_EFFECTS},
    "loo:ao_300": {"A": 314.4, "B": 0.1941, "A_wall": 138.3, "B_wall": 0.4533, "desired_speed": 1.551, "tau": 0.4495, "kappa": 142600.0, "lambda_aniso": 0.2278, "dt_ellipse": 0.6898, "cutoff": 3.0, "effects": _ELL_EFFECTS},
}
#: Johansson, Helbing & Shukla (Adv. Complex Syst. 10, 271, 2007), elliptical specification II fitted
#: to video tracks: A = 0.11 m/s^2, B = 0.84 m, lambda = 0.16 [unverified: recalled, and two of the
#: three agree with the one public implementation found; the paper could not be read here], with
#: the look-ahead Delta t = 0.5 s and tau = 0.5 s [assumed]. Their force per mass is
#: A exp(-b/B); ours is A exp((r_ij - b)/B) in newtons, so A = m A_J exp(-r_ij/B) at r_ij = 0.35 m
#: (the data's bodies). They fitted no contact forces: the paper's k, kappa keep bodies apart.
JOHANSSON2007 = {"A": round(80.0 * 0.11 * math.exp(-0.35 / 0.84), 3), "B": 0.84, "tau": 0.5, "desired_speed": 1.34,
                 "lambda_aniso": 0.16, "dt_ellipse": 0.5, "k": 1.2e5, "kappa": 2.4e5, "cutoff": 3.0,
                 "effects": EFFECTS + ("elliptical",)}
#: Reference sets replayed next to the fits: name -> parameters.
REFERENCES: dict[str, dict] = {"paper": PAPER, "johansson2007": JOHANSSON2007, "issue9": ISSUE9}
#: Stored result of ``python3 -m comparison.studies.capacity fit --out DIR --workers 2`` (seed 2018, the
#: defaults of :func:`fit_search`: 40 global + 4 local points per own centre, 3 candidates per fit,
#: refine seeds grown 6 -> 12 while tied at 3 SE, 6 validation seeds; published shoulder breadths,
#: separated starts, geodesic routes; about 30 min on 2 shared cores, 2026-12-25;
#: docs/social_force.md, "The crowd with human bodies"): "joint" fitted on all three rooms,
#: "loo:<room>" on the other two, each choosing among its own candidates with its own seeds.
#: No set meets the goal: the 0.5 m door passes 30-40 % too few, the 3 m bottleneck 20-60 % too many.
FITTED: dict[str, dict] = {
    "joint": {"A": 534.5, "B": 0.09247, "A_wall": 10.19, "B_wall": 0.03289, "desired_speed": 1.57, "tau": 0.4216, "kappa": 47500.0, "lambda_aniso": 0.1781},
    "loo:wuppertal2018_040_c_56_h-": {"A": 533.1, "B": 0.1228, "A_wall": 12.19, "B_wall": 0.02641, "desired_speed": 1.707, "tau": 0.3749, "kappa": 38760.0, "lambda_aniso": 0.1701},
    "loo:wuppertal2018_030_c_56_h0": {"A": 502.0, "B": 0.09964, "A_wall": 10.63, "B_wall": 0.03309, "desired_speed": 1.593, "tau": 0.3824, "kappa": 46090.0, "lambda_aniso": 0.05515},
    "loo:ao_300": {"A": 318.6, "B": 0.1771, "A_wall": 30.57, "B_wall": 0.03823, "desired_speed": 1.202, "tau": 0.47, "kappa": 19310.0, "lambda_aniso": 0.8056},
}


SCALES = {
    # quick: the fits' own validation is the shipped one (comparison/data/capacity); fresh seeds
    # here check issue 27's goals (goal_members seeds per room: the joint set everywhere, each
    # leave-one-out set in its held-out room); no reference sets (``sets``: every room, ``members``)
    # quick (the main job's budget, issue 28): no step-accuracy and body-size replays (full scale has them)
    "quick": dict(members=1, goal_members=5, widths=(1.0, 1.6, 2.4), width_members=2, width_n=120, acc_members=0,
                  acc_rooms=("wuppertal2018_040_c_56_h-",), body_members=0, sets=(), peer_rooms=()),
    "full": dict(members=8, goal_members=8, widths=(0.8, 1.0, 1.6, 2.4, 3.0), width_members=3, width_n=200,
                 acc_members=3, acc_rooms=ROOMS, body_members=6, sets=tuple(REFERENCES), peer_rooms=ROOMS),
}


# --------------------------------------------------------------------------------------------
# The record's measures
# --------------------------------------------------------------------------------------------

#: Participant series of the rooms: the runs of one series share their people, so they share one
#: body range (pooled over the series' runs). Per run, the nearest-neighbour distance also measures
#: how hard that run's crowd pressed (Wuppertal 030 h0 packs 10 % closer than 040 h-).
SERIES: dict[str, str] = {"wuppertal2018_040_c_56_h-": "wuppertal2018", "wuppertal2018_030_c_56_h0": "wuppertal2018",
                          "ao_300": "ao_2009"}


@functools.lru_cache(maxsize=None)
def _nn_distances(name: str, reach: float) -> np.ndarray:
    # cached: the series bodies and each run's own bodies read the same recordings
    from scipy.spatial import cKDTree

    from comparison.records.datasets import DATASETS, data_path, load_trajectories

    tr = load_trajectories(data_path(name))
    (x1, y1), (x2, y2) = DATASETS[name].line
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    parts = []
    for _, g in tr.groupby("frame"):
        if len(g) < 5:
            continue
        xy = g[["x", "y"]].to_numpy(float)
        d, _ = cKDTree(xy).query(xy, k=2)
        parts.append(d[np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) < reach, 1])
    d = np.concatenate(parts)
    d.setflags(write=False)
    return d


def body_diameters(name: str | Sequence[str], *, q: tuple[float, float] = (0.05, 0.25),
                   reach: float = 2.0) -> tuple[float, float]:
    """Body diameter range (m) from the recording(s) ``name``: the ``q`` quantiles of the
    nearest-neighbour distance of the people within ``reach`` metres of the measurement line's
    centre (every frame with at least 5 people; several runs pooled): the contact distance of the
    densest pairs."""
    names = [name] if isinstance(name, str) else list(name)
    d = np.concatenate([_nn_distances(n, reach) for n in names])
    lo, hi = np.quantile(d, q)
    return float(round(lo, 3)), float(round(hi, 3))


def series_bodies(name: str) -> tuple[float, float]:
    """The body range of room ``name``: :func:`body_diameters` pooled over its series' runs."""
    return body_diameters([r for r in ROOMS if SERIES.get(r, r) == SERIES.get(name, name)])


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------

def _run(task: dict) -> dict:
    """One replay on a worker: the passages of the measurement line (or, with ``_straight``, the
    exits of a straight bottleneck)."""
    from comparison.studies._evacuation_core import _one_run

    from comparison.records.replay import passages

    kw = dict(task)
    name = kw.pop("_room", None)
    r = _one_run(kw)
    if name is None:
        return dict(times=np.sort(r["t"]), ids=r["particle"], diagnostics=r["diagnostics"])
    cr = passages(r["trajectories"], _setup(name))
    return dict(times=cr["t"].to_numpy(float), ids=cr["particle"].to_numpy(np.int64), diagnostics=r["diagnostics"])


_SETUPS: dict = {}


def _setup(name: str):
    if name not in _SETUPS:
        _SETUPS[name] = experiment_setup(name)
    return _SETUPS[name]


_BODIES: dict = {}


def _bodies(name: str) -> tuple[float, float]:
    if name not in _BODIES:
        _BODIES[name] = series_bodies(name)
    return _BODIES[name]


#: Step budget of a replay (about 90 s at 0.3 ms steps): a set whose contacts are so stiff that the
#: step control needs more is unresolved (not ranked), and its run stops instead of costing minutes.
STEP_BUDGET = 300_000


def room_task(name: str, params: dict, *, seed: int, body_scale: float = 1.0) -> dict:
    """Keywords of one replay of room ``name`` with model ``params`` (:func:`crowd_task`: the
    published shoulder breadths, times ``body_scale``; starts separated; geodesic routes; the
    step budget :data:`STEP_BUDGET`)."""
    p = dict({k: v for k, v in params.items() if k != "effects"})
    p.setdefault("step_budget", STEP_BUDGET)
    kw = crowd_task(_setup(name), seed=seed, params=p, effects=params.get("effects", EFFECTS))
    if body_scale != 1.0:
        s = _setup(name)
        rad = kw["radii"] * float(body_scale)
        from comparison.records.replay import crowd_starts

        kw["radii"] = rad
        kw["starts"] = np.column_stack([s.entry_t, crowd_starts(s.entry_t, s.start_xy, rad, s.walls)])
    kw["_room"] = name
    return kw


def evaluate(points: Sequence[dict], members: int, *, seed: int, group: int, rooms: Sequence[str] = ROOMS,
             workers: int | None = None, progress: Progress | None = None, first_member: int = 0) -> pd.DataFrame:
    """Every point in every room with members ``first_member`` .. ``members - 1`` (common random
    numbers: member i of room j has the same seed under every point); one row per run with the
    parameters, ``point``, ``room``, ``member`` and the measures of :func:`record_metrics`,
    ``wall_crossings``."""
    from comparison.runs.tasks import map_tasks

    tasks, keys = [], []
    for pi, p in enumerate(points):
        for j, name in enumerate(rooms):
            for i in range(int(first_member), int(members)):
                tasks.append(room_task(name, p, seed=task_seed(seed, group, j, i)))
                keys.append((pi, name, i))
    res = map_tasks(_run, tasks, workers=workers, progress=progress, label="capacity runs")
    rows = [dict({k: v for k, v in points[pi].items() if k != "effects"}, point=pi, room=name, member=i,
                 **_record(name, r)) for (pi, name, i), r in zip(keys, res)]
    return pd.DataFrame(rows)


#: The physical bounds of a normal replay (issue 27): largest pair overlap (m), largest net force on
#: a person (N; the crowd pressures that bend steel barriers are ~4.5 kN/m).
MAX_OVERLAP_M, MAX_FORCE_N = 0.05, 5000.0
#: Physical diagnostics of a run kept in the run tables (docs/social_force.md, "contact forces").
PHYSICAL = ("max_overlap_pair_m", "max_force_N", "max_contact_load_N", "time_above_1kN_s")


def _record(name: str, result: dict) -> dict:
    """The measures of one replay of room ``name`` (:func:`record_metrics`, with ``n_missing``:
    people who passed in the recording but not in the run), its wall crossings and its
    physical diagnostics (:data:`PHYSICAL`)."""
    s = _setup(name)
    d = result["diagnostics"]
    m = record_metrics(result["times"], s.exp_times, n_people=int(s.ids.size), sim_ids=result.get("ids"),
                       exp_ids=s.exp_passers)
    # a run that exhausted its step budget is unresolved like one that crossed a wall (not ranked)
    unres = int(d.get("wall_crossings", 0)) + int(bool(d.get("step_budget_exhausted", False)))
    return dict(m, wall_crossings=unres, step_budget_exhausted=bool(d.get("step_budget_exhausted", False)),
                **{k: float(d.get(k, float("nan"))) for k in PHYSICAL})


def point_table(runs: pd.DataFrame, rooms: Sequence[str]) -> pd.DataFrame:
    """Per point: the parameters; per room ``cap_err:<room>``, ``nt_rel:<room>`` (seed means) and
    ``obj:<room>`` = cap_err^2 + nt_rel^2 (of the seed means); ``objective`` = the sum over ``rooms``
    and its seed standard error ``objective_se`` (from the per-seed objectives); sorted by it.
    A point with a run that crossed a wall (``wall_crossings`` > 0: unresolved) is not a result
    and is left out."""
    if "wall_crossings" in runs:
        bad = runs.groupby("point").wall_crossings.sum()
        runs = runs[runs.point.isin(bad.index[bad == 0])]
        if runs.empty:
            raise ValueError("runs: every point has a run that crossed a wall (unresolved); nothing to rank")
    keys = [k for k in _ALL_KEYS if k in runs]
    g = runs.groupby(["point", "room"]).agg(cap_err=("cap_err", "mean"), nt_rel=("nt_rel", "mean"),
                                            capacity_sim=("capacity_sim", "mean")).reset_index()
    g["obj"] = g["cap_err"] ** 2 + g["nt_rel"] ** 2
    t = runs.groupby("point")[keys].first()
    for col in ("cap_err", "nt_rel", "obj", "capacity_sim"):
        t = t.join(g.pivot(index="point", columns="room", values=col).add_prefix(f"{col}:"))
    t["objective"] = t[[f"obj:{r}" for r in rooms]].sum(axis=1)
    t["objective_se"] = _per_seed_objective(runs, rooms).apply(
        lambda x: float(np.std(x.dropna(), ddof=1) / math.sqrt(x.count())) if x.count() > 1 else float("nan"), axis=1)
    # the physical bounds of issue 27 in the ranked rooms: a point within them ranks before any outside
    r = runs[runs.room.isin(rooms)]
    if {"max_overlap_pair_m", "max_force_N"} <= set(r):
        ok = ((r.max_overlap_pair_m <= MAX_OVERLAP_M) & (r.max_force_N <= MAX_FORCE_N)).groupby(r.point).all()
        t["within_bounds"] = ok.reindex(t.index).fillna(False).astype(bool)
    else:
        t["within_bounds"] = True
    return t.assign(_o=~t.within_bounds).sort_values(["_o", "objective"], kind="stable").drop(columns="_o").reset_index()


def _per_seed_objective(runs: pd.DataFrame, rooms: Sequence[str]) -> pd.DataFrame:
    """point x member table of the per-seed objective sum over ``rooms`` of cap_err^2 + nt_rel^2."""
    r = runs[runs.room.isin(rooms)]
    return r.assign(o=r.cap_err ** 2 + r.nt_rel ** 2).groupby(["point", "member"]).o.sum().unstack()


def _paired_gaps(runs: pd.DataFrame, rooms: Sequence[str]) -> tuple[pd.DataFrame, list[tuple[int, float, float]]]:
    """:func:`point_table` and, per candidate after the best, its paired per-seed gap to the best
    (point, mean, SE): the same seeds under every point, so the difference cancels their noise."""
    tab = point_table(runs, rooms)
    per = _per_seed_objective(runs, rooms)
    b = tab.point.iloc[0]
    out = []
    for pi in tab.point.iloc[1:]:
        d = (per.loc[pi] - per.loc[b]).dropna()
        out.append((int(pi), float(d.mean()), float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")))
    return tab, out


def ranking_noise(runs: pd.DataFrame, rooms: Sequence[str], *, z: float = 2.0) -> dict:
    """Is the ranking of :func:`point_table` resolved by the seeds? Per candidate, the paired
    (same seeds: common random numbers) difference of its per-seed objective from the best's, its
    mean and standard error. Returns the best objective and its SE, the runner-up's gap and its
    paired SE, and ``n_tied``: candidates whose gap is within ``z`` paired SEs of 0 (not
    separated from the best by these seeds), ``members`` the seeds per candidate."""
    tab, pg = _paired_gaps(runs, rooms)
    gaps, ses = np.array([g for _, g, _ in pg]), np.array([e for _, _, e in pg])
    return dict(best_objective=float(tab.objective.iloc[0]), best_se=float(tab.objective_se.iloc[0]),
                gap_to_runner_up=float(gaps[0]) if len(gaps) else float("nan"),
                gap_se=float(ses[0]) if len(ses) else float("nan"),
                n_candidates=int(len(tab)), n_tied=int(np.sum(gaps <= z * ses)),
                members=int(runs[runs.room.isin(rooms)].member.nunique()))


def tied_predictions(runs: pd.DataFrame, *, z: float = 2.0, candidates: dict[str, Sequence[int]] | None = None,
                     members: dict[str, int] | None = None) -> pd.DataFrame:
    """For each leave-one-room-out fit of a refine table: every candidate the seeds cannot separate
    from the chosen one on the fitted rooms (paired gap <= ``z`` SE, as :func:`ranking_noise`),
    and its prediction of the held-out room (seed mean and SE of ``cap_err``, mean ``nt_rel``).
    ``candidates``: ``{"loo:<room>": points}`` the fit chose among (default every point);
    ``members``: ``{"loo:<room>": m}`` the members it ranked (default all).
    Rows ``held_out``, ``point``, ``chosen``, ``cap_err``, ``cap_err_se``, ``nt_rel``, ``members``."""
    rows = []
    for r in ROOMS:
        rooms = tuple(x for x in ROOMS if x != r)
        if not set(rooms) <= set(runs.room):
            continue
        sub = runs if candidates is None else runs[runs.point.isin(candidates[f"loo:{r}"])]
        if members is not None:
            sub = sub[sub.member < members[f"loo:{r}"]]
        tab, pg = _paired_gaps(sub, rooms)
        b = int(tab.point.iloc[0])
        for pi in [b] + [q for q, g, e in pg if g <= z * e]:
            h = sub[(sub.point == pi) & (sub.room == r)]
            rows.append(dict(held_out=r, point=int(pi), chosen=bool(pi == b), cap_err=float(h.cap_err.mean()),
                             cap_err_se=float(h.cap_err.std(ddof=1) / math.sqrt(len(h))),
                             nt_rel=float(h.nt_rel.mean()), members=int(len(h))))
    return pd.DataFrame(rows)


def _remeasure(runs: pd.DataFrame) -> pd.DataFrame:
    """A stored run table with the current rule of :func:`comparison.records.replay.record_metrics` for
    clogged records (fewer than five passages: capacity 0, cap_err -1)."""
    t = runs.copy()
    clog = t["n_sim"] < 5
    t.loc[clog, "capacity_sim"] = 0.0
    t.loc[clog, "cap_err"] = -1.0
    return t


def _local_box(p: dict, frac: float = 0.25, ranges: dict | None = None) -> dict[str, tuple[float, float, str]]:
    box = {}
    for k, (lo, hi, sc) in (FIT_RANGES if ranges is None else ranges).items():
        if sc == "log":
            a, b = p[k] / (1 + frac), p[k] * (1 + frac)
        else:
            w = frac * (hi - lo)
            a, b = p[k] - w / 2, p[k] + w / 2
        box[k] = (max(lo, a), min(hi, b), sc)
    return box


def on_bounds(params: dict, ranges: dict | None = None, *, frac: float = 0.05) -> list[str]:
    """The parameters of ``params`` within ``frac`` of their box's width (log width for log-scaled
    keys) from a bound of ``ranges`` (default :data:`FIT_RANGES`): such a value is not identified
    by the fit, whatever its ranking says."""
    out = []
    for k, (lo, hi, sc) in (FIT_RANGES if ranges is None else ranges).items():
        if k not in params:
            continue
        v = float(params[k])
        if sc == "log":
            x = (math.log(max(v, 1e-300)) - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            x = (v - lo) / (hi - lo)
        if x <= frac or x >= 1 - frac:
            out.append(k)
    return out


def _round(p: dict, digits: int = 4) -> dict:
    # 4 digits: the capacity moves by several per cent between a design point and its 2-digit rounding
    return {k: (0.0 if v == 0 else float(f"{v:.{digits}g}")) for k, v in p.items()}


def _write_stage(path: Path, table: pd.DataFrame, stored: Path | None) -> None:
    """A stage's runs so far, written atomically; the previously stored runs of points not asked
    for again are kept (a resumed fit never loses runs)."""
    from comparison.pipeline.store import atomic_path

    t = table
    if stored is not None and stored.exists() and stored == path:
        old = pd.read_csv(stored)
        cols = [c for c in old.columns if c not in ("point",)]
        t = pd.concat([table, old], ignore_index=True).drop_duplicates(
            subset=[c for c in cols if c in table.columns and c in ("room", "member", *_ALL_KEYS)], keep="first")
    with atomic_path(path) as tmp:
        t.to_csv(tmp, index=False)


#: The fits: name -> the rooms it sees (joint: all three; "loo:<room>": the other two).
FITS: dict[str, tuple[str, ...]] = {"joint": ROOMS, **{f"loo:{r}": tuple(x for x in ROOMS if x != r) for r in ROOMS}}


def _key(p: dict, keys: Sequence[str]) -> tuple:
    # np.round as for the stored rows (Python's round differs in the last bit)
    return tuple(np.round(np.array([p[k] for k in keys], float), 12))


def fit_search(*, seed: int = 2018, n_global: int = 40, n_local: int = 4, top_local: int = 2,
               global_members: int = 1, top: int = 3, refine_members: int = 6, max_refine_members: int = 12,
               z_resolve: float = 3.0, validate_members: int = 6, workers: int | None = None,
               progress: Progress | None = None, resume: Path | None = None, form: str = "circular",
               checkpoint: Path | None = None, chunk: int = 16) -> dict:
    """Global + local design, refine, validate, for the joint and each leave-one-room-out fit
    (:data:`FITS`) of the model ``form`` (:data:`FORMS`).

    Nothing a leave-one-out fit chooses depends on its held-out room (issue 26): the global
    design is one Latin hypercube for all; each fit's local design is ``n_local`` points around
    each of its own ``top_local`` best global points (ranked on its own rooms), drawn from a seed
    of the fit and the centre's rank alone; its refine candidates are its own ``top`` best design
    points; its seeds are added (``refine_members`` doubling up to ``max_refine_members``) while
    a runner-up is within ``z_resolve`` paired SE of its best on its own rooms, and it ranks only
    the members it asked for. A run is a function of (point, room, member) (common random
    numbers), so a point shared by several fits runs once. Bodies come from the published
    shoulder breadths (no recording is read). Returns ``{"tables": {name: DataFrame},
    "fits": {name: params}, "validation": DataFrame, "noise": DataFrame, "candidates": {name:
    points}, "members": {name: refine members}, "ties": DataFrame}``. ``checkpoint``: a directory
    where each stage's run table is written (atomically) after every ``chunk`` points, so an
    interrupted fit resumes from there (``resume``).
    """
    progress = progress or silent()
    if form not in FORMS:
        raise ValueError(f"form: {form!r}; allowed: {', '.join(FORMS)}")
    ranges, effects, fixed = FORMS[form]
    keys = list(ranges)

    def with_form(points):
        return [dict(p, **fixed, effects=list(effects)) for p in points]

    def stage(name, points, members, group, prog, known: pd.DataFrame | None = None):
        # resume: a run is a pure function of (point, member, room, seed, group) (common random
        # numbers: the seeds do not depend on the point), so the stored runs of the points asked for
        # again are reused, point by point; a point stored with fewer seeds gets only its missing
        # members; identical points (two fits' local designs) run once
        have: dict = {}
        f = None if resume is None else Path(resume) / f"capacity_fit_{name}.csv"
        stored = [_remeasure(pd.read_csv(f))] if f is not None and f.exists() else []
        if known is not None and len(known):  # this fit's own runs of the stage so far
            stored.insert(0, known)
        if stored:
            t = pd.concat(stored, ignore_index=True)
            t = t.drop_duplicates(subset=["room", "member", *keys])
            for _, g in t.groupby([t[k].round(12) for k in keys]):  # a point is its parameters
                g = g[g.member < int(members)]
                m = int(g.member.max()) + 1 if len(g) else 0
                if m and len(g) == m * len(ROOMS) and set(g.member) == set(range(m)):
                    have[tuple(np.round(g[keys].iloc[0].to_numpy(float), 12))] = (g, m)
        parts, todo, first_of = [], {}, {}
        for i, p in enumerate(points):
            k = _key(p, keys)
            g, m = have.get(k, (None, 0))
            if g is not None:
                parts.append(g.assign(point=i))
            if m < int(members):
                if k in first_of:  # the same point asked for twice: copied below
                    continue
                first_of[k] = i
                todo.setdefault(m, []).append(i)
        for m, idx in todo.items():
            for c0 in range(0, len(idx), int(chunk)):
                sl = idx[c0:c0 + int(chunk)]
                new = evaluate([points[i] for i in sl], members, seed=seed, group=group, workers=workers,
                               progress=prog, first_member=m)
                parts.append(new.assign(point=[sl[q] for q in new.point]))
                if checkpoint is not None:
                    _write_stage(Path(checkpoint) / f"capacity_fit_{name}.csv", pd.concat(parts, ignore_index=True),
                                 f)
        out = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
        for i, p in enumerate(points):  # duplicates get the runs of their first occurrence
            j = first_of.get(_key(p, keys))
            if j is not None and j != i and not (out.point == i).any():
                out = pd.concat([out, out[out.point == j].assign(point=i)], ignore_index=True)
        return out.sort_values(["point", "room", "member"]).reset_index(drop=True)

    pts = with_form(_design(n_global, seed, ranges))
    glob = stage("global", pts, global_members, 1, progress.sub(0.0, 0.35))
    # local: per fit, around its own best global points, seeded by the fit and the centre's rank
    loc_pts, loc_owner = [], []
    for fi, (fname, rooms) in enumerate(FITS.items()):
        for rank, pi in enumerate(point_table(glob, rooms).point.iloc[:top_local]):
            block = with_form(_design(n_local, task_seed(seed, 1000, fi, rank),
                                      _local_box(pts[int(pi)], ranges=ranges)))
            loc_pts += block
            loc_owner += [fname] * len(block)
    loc = stage("local", loc_pts, global_members, 2, progress.sub(0.35, 0.6))
    allp = pts + loc_pts
    both = pd.concat([glob, loc.assign(point=loc.point + len(pts))], ignore_index=True)
    eligible = {f: set(range(len(pts))) | {len(pts) + q for q, o in enumerate(loc_owner) if o == f} for f in FITS}
    own_cand: dict[str, list[int]] = {}
    for fname, rooms in FITS.items():
        tab = point_table(both[both.point.isin(eligible[fname])], rooms)
        own_cand[fname] = [int(pi) for pi in tab.point.iloc[:top]]
    cand = list(dict.fromkeys(pi for f in FITS for pi in own_cand[f]))
    # refine: each fit's candidates with seeds added until its best is resolved on its own rooms
    members = {f: int(refine_members) for f in FITS}
    ref = pd.DataFrame()
    prog_r = progress.sub(0.6, 0.9)
    while True:
        need = max(members.values())
        ref = stage("refine", [allp[i] for i in cand], need, 3, prog_r, known=ref)
        ref["point"] = [cand[i] for i in ref.point]
        grow = []
        for fname, rooms in FITS.items():
            sub = ref[ref.point.isin(own_cand[fname]) & (ref.member < members[fname])]
            rn = ranking_noise(sub, rooms, z=z_resolve)
            if rn["n_tied"] > 0 and members[fname] < max_refine_members:
                grow.append(fname)
        if not grow:
            break
        for fname in grow:
            members[fname] = min(2 * members[fname], int(max_refine_members))
    fits, noise = {}, []
    for name, rooms in FITS.items():
        sub = ref[ref.point.isin(own_cand[name]) & (ref.member < members[name])]
        best = point_table(sub, rooms).iloc[0]
        fits[name] = _round({k: float(best[k]) for k in ranges})
        if form != "circular" or fixed:
            fits[name].update(fixed)
        fits[name]["effects"] = list(effects)
        noise.append(dict(fit=name, point=int(best.point), **ranking_noise(sub, rooms, z=z_resolve)))
    ties = tied_predictions(ref, candidates=own_cand, members=members, z=z_resolve)
    sets = {**fits, **{k: dict(v, effects=list(v.get("effects", effects))) for k, v in REFERENCES.items()}}
    val = evaluate(list(sets.values()), validate_members, seed=seed, group=4, workers=workers,
                   progress=progress.sub(0.9, 1.0))
    val["set"] = [list(sets)[i] for i in val.point]
    return {"tables": {"global": glob, "local": loc, "refine": ref}, "fits": fits, "validation": val,
            "noise": pd.DataFrame(noise), "candidates": own_cand, "members": members, "ties": ties}


# --------------------------------------------------------------------------------------------
# What the forms can reach: the design's frontier
# --------------------------------------------------------------------------------------------

#: Shipped design summaries of the stored fits (``comparison/data/capacity/design.csv``).
DESIGN_FILE = "design.csv"


def design_summary(tables: dict[str, pd.DataFrame], *, form: str) -> pd.DataFrame:
    """One row per design point and room of a fit's run tables (``{"global": ..., "local": ...,
    "refine": ...}``): ``form``, ``stage``, ``point``, ``room``, ``members``, seed means of
    ``cap_err``, ``nt_rel``, ``capacity_sim`` and the point's parameters. Refined points keep
    their refine row (more seeds) in place of the design row."""
    parts = []
    n_glob = int(tables["global"].point.max()) + 1 if len(tables.get("global", [])) else 0
    for stage, t in tables.items():
        if stage not in ("global", "local", "refine") or t is None or not len(t):
            continue
        t = t.copy()
        if stage == "local":
            t["point"] = t["point"] + n_glob
        keys = [k for k in _ALL_KEYS if k in t]
        agg = dict(members=("member", "count"), cap_err=("cap_err", "mean"), nt_rel=("nt_rel", "mean"),
                   capacity_sim=("capacity_sim", "mean"))
        if "wall_crossings" in t:
            agg["wall_crossings"] = ("wall_crossings", "sum")
        g = t.groupby(["point", "room"]).agg(**agg)
        g = g.join(t.groupby("point")[keys].first(), on="point").reset_index()
        parts.append(g.assign(stage=stage, form=form))
    d = pd.concat(parts, ignore_index=True)
    rank = d["stage"].map({"refine": 0, "local": 1, "global": 1})
    d = d.assign(_r=rank).sort_values(["point", "room", "_r"]).drop_duplicates(["point", "room"]).drop(columns="_r")
    return d.reset_index(drop=True)


def _resolved(design: pd.DataFrame) -> pd.DataFrame:
    """The design points none of whose runs crossed a wall (all of them if the column is absent)."""
    if "wall_crossings" not in design:
        return design
    bad = design.groupby(["form", "point"]).wall_crossings.transform("sum") > 0
    return design[~bad]


def load_design(file: str = DESIGN_FILE) -> pd.DataFrame | None:
    """A shipped table of the stored fits (``comparison/data/capacity/``: ``design.csv`` by default,
    ``validation.csv``, ``noise.csv``, ``ties.csv``); None if the file is absent."""
    from importlib import resources

    f = resources.files("comparison") / "data" / "capacity" / file
    return pd.read_csv(str(f)) if f.is_file() else None


def frontier_table(design: pd.DataFrame, *, cap_goal: float = 0.10) -> pd.DataFrame:
    """Per form and room: the design points with |cap_err| <= ``cap_goal``, and the smallest N(t)
    error among them (``best_nt_rel``); ``best_cap_err`` the smallest |capacity error| of all."""
    rows = []
    design = _resolved(design)
    for (form, room), g in design.groupby(["form", "room"]):
        ok = g[g.cap_err.abs() <= cap_goal]
        rows.append(dict(form=form, room=room, points=len(g), within_cap_goal=len(ok),
                         best_nt_rel=float(ok.nt_rel.min()) if len(ok) else float("nan"),
                         best_cap_err=float(g.cap_err.abs().min())))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# The step's accuracy
# --------------------------------------------------------------------------------------------

#: The converged reference step (s): a pair released from overlap separates within 0.1 % of the
#: converged ODE solution at this fixed step, 7 % too fast under the default control (issue 18).
REFERENCE_DT = 5e-4


def step_accuracy(params: dict, *, members: int, seed: int, rooms: Sequence[str] = ROOMS,
                  workers: int | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """The same replays (same seeds) under the default step control and at the fixed reference
    step :data:`REFERENCE_DT`: per room and member the capacity under each, and the mean
    |N_default(t) - N_reference(t)| (persons) between the two simulated records."""
    from comparison.runs.tasks import map_tasks

    tasks, keys = [], []
    for j, name in enumerate(rooms):
        for i in range(members):
            sd = task_seed(seed, 6, j, i)
            for ctl, extra in (("default", {}), ("reference", {"dt_fixed": REFERENCE_DT})):
                tasks.append(room_task(name, dict(params, **extra), seed=sd))
                keys.append((name, i, ctl))
    res = map_tasks(_run, tasks, workers=workers, progress=progress, label="step accuracy")
    by = {k: r for k, r in zip(keys, res)}
    rows = []
    for name in rooms:
        for i in range(members):
            a, b = by[(name, i, "default")], by[(name, i, "reference")]
            rows.append(dict(room=name, member=i, capacity_default=capacity(a["times"]),
                             capacity_reference=capacity(b["times"]),
                             nt_mad_between=nt_distance(a["times"], b["times"]),
                             n_default=len(a["times"]), n_reference=len(b["times"]),
                             steps_default=a["diagnostics"].get("steps"), steps_reference=b["diagnostics"].get("steps"),
                             wall_default=a["diagnostics"].get("wall_time_s"),
                             wall_reference=b["diagnostics"].get("wall_time_s")))
    return pd.DataFrame(rows)


def body_sensitivity(params: dict, *, room: str, scales: Sequence[float] = (0.9, 1.0, 1.1), members: int,
                     seed: int, workers: int | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """Capacity of ``room`` replayed with the data's body diameters times each of ``scales`` (same
    seeds under every scale): rows ``scale``, ``member``, ``capacity_sim``, ``cap_err``. The
    slope of ln capacity against ln scale is the model's body-size elasticity at that door."""
    from comparison.runs.tasks import map_tasks

    tasks, keys = [], []
    for i in range(int(members)):
        sd = task_seed(seed, 9, 0, i)
        for sc in scales:
            tasks.append(room_task(room, params, seed=sd, body_scale=float(sc)))
            keys.append((float(sc), i))
    res = map_tasks(_run, tasks, workers=workers, progress=progress, label="body sizes")
    rows = []
    for (sc, i), r in zip(keys, res):
        m = _record(room, r)
        rows.append(dict(scale=sc, member=i, capacity_sim=m["capacity_sim"], cap_err=m["cap_err"], nt_rel=m["nt_rel"],
                         wall_crossings=m["wall_crossings"]))
    return pd.DataFrame(rows)


def elasticity(table: pd.DataFrame) -> tuple[float, float]:
    """Slope of ln(capacity) against ln(scale) of :func:`body_sensitivity` (seed means), and its
    standard error from the per-seed slopes; clogged (capacity 0) and unresolved runs (a wall
    crossing) are left out."""
    t = table[(table.capacity_sim > 0) & (table.get("wall_crossings", 0) == 0)]
    per = []
    for _, g in t.groupby("member"):
        if g.scale.nunique() >= 2:
            per.append(np.polyfit(np.log(g.scale), np.log(g.capacity_sim), 1)[0])
    m = t.groupby("scale").capacity_sim.mean()
    slope = float(np.polyfit(np.log(m.index.to_numpy(float)), np.log(m.to_numpy(float)), 1)[0])
    se = float(np.std(per, ddof=1) / math.sqrt(len(per))) if len(per) > 1 else float("nan")
    return slope, se


# --------------------------------------------------------------------------------------------
# Specific flow against width
# --------------------------------------------------------------------------------------------

#: Published specific flow of straight bottlenecks (1/(m s)): Seyfried et al., Transp. Sci. 43,
#: 395 (2009) and Liao et al., Transp. Res. Procedia 2, 26 (2014) give flow about linear in width
#: at a nearly constant specific flow; the issue's range. The shipped rooms measure 2.2-2.3.
PUBLISHED_SPECIFIC_FLOW = (1.6, 2.0)
#: Issue 27's goal for straight bottlenecks of :data:`GOAL_WIDTHS` m: specific flow inside this band
#: (the published range widened to the shipped rooms' own 2.24-2.39) and flat in width
#: (:data:`FLAT_SPREAD`: (max - min) / mean of the widths' specific flows at most this).
GOAL_SPECIFIC_FLOW = (1.6, 2.4)
GOAL_WIDTHS = (1.0, 1.6, 2.4)
FLAT_SPREAD = 0.15


def specific_flow_verdict(widths: pd.DataFrame) -> dict:
    """Seed means per width of :func:`specific_flow_scan`, how many lie in
    :data:`GOAL_SPECIFIC_FLOW`, the relative spread (max - min)/mean and the verdict (all inside
    and spread <= :data:`FLAT_SPREAD`)."""
    m = widths.groupby("width_m").specific_flow.mean()
    lo, hi = GOAL_SPECIFIC_FLOW
    inside = int(((m >= lo) & (m <= hi)).sum())
    spread = float((m.max() - m.min()) / m.mean()) if len(m) else float("nan")
    return dict(means={float(k): float(v) for k, v in m.items()}, inside=inside, widths=int(len(m)), spread=spread,
                goal=bool(inside == len(m) and spread <= FLAT_SPREAD))


def straight_task(width: float, params: dict, *, n: int, seed: int) -> dict:
    """A straight bottleneck: door of ``width`` m with a 2 m corridor in a 10 m x 8 m room, ``n``
    people at random starts, the published shoulder breadths (the crowd of the replays)."""
    p = {k: v for k, v in params.items() if k != "effects"}
    rad = crowd_radii(int(n), seed=int(seed), exit_width=float(width))
    return dict(n_pedestrians=int(n), door_width=float(width), duration=400.0, seed=int(seed), shells=False,
                room_width=8.0, room_depth=10.0, corridor_length=2.0, radii=rad,
                effects=list(params.get("effects", EFFECTS)), **p)


def specific_flow_scan(params: dict, widths: Sequence[float], *, members: int, n: int, seed: int,
                       workers: int | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """Capacity and specific flow (capacity / width) per width and member."""
    from comparison.runs.tasks import map_tasks

    tasks, keys = [], []
    for j, w in enumerate(widths):
        for i in range(members):
            tasks.append(straight_task(w, params, n=n, seed=task_seed(seed, 5, j, i)))
            keys.append((w, i, task_seed(seed, 5, j, i)))
    res = map_tasks(_run, tasks, workers=workers, progress=progress, label="bottleneck widths")
    rows = []
    for (w, i, sd), r in zip(keys, res):
        c = capacity(r["times"])
        rows.append(dict(width_m=w, member=i, seed=int(sd), n_out=len(r["times"]), capacity=c, specific_flow=c / w))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------

#: The reference simulator a user would pick instead (issue 16's engines): label -> (engine, effects).
PEER_REFERENCES: dict[str, tuple[str, tuple[str, ...]]] = {
    "jupedsim-cfsm": ("jupedsim-cfsm", ("repulsion", "body_force", "walls")),
}


def _peer_run(task: dict) -> dict:
    from comparison.studies.peers import _crowd_run

    kw = dict(task)
    name = kw.pop("_room")
    r = _crowd_run(kw)
    return dict(times=np.sort(measured_passages(r, _setup(name))), diagnostics=r["diagnostics"])


def peer_evaluate(members: int, *, seed: int, rooms: Sequence[str] = ROOMS, workers: int | None = None,
                  progress: Progress | None = None) -> pd.DataFrame:
    """The peer engines of :data:`PEER_REFERENCES` at their own defaults in every room (the data's
    bodies and entries, v0 = 1.34 m/s as the paper set): rows as :func:`evaluate` with ``set`` =
    the engine label. Empty if the optional engines are not installed."""
    from comparison.runs.tasks import map_tasks
    from comparison.studies.peers import engine_available

    labels = [lab for lab, (eng, _) in PEER_REFERENCES.items() if not engine_available(eng)]
    tasks, keys = [], []
    for lab in labels:
        eng, eff = PEER_REFERENCES[lab]
        for j, name in enumerate(rooms):
            for i in range(int(members)):
                kw = room_task(name, {"desired_speed": 1.34, "effects": list(eff)}, seed=task_seed(seed, 7, j, i))
                kw.pop("step_budget", None)  # our step control's budget: JuPedSim steps at its fixed dt
                kw["engine"] = eng
                tasks.append(kw)
                keys.append((lab, name, i))
    if not tasks:
        return pd.DataFrame()
    res = map_tasks(_peer_run, tasks, workers=workers, progress=progress, label="peer capacity runs")
    rows = [dict(set=lab, point=-1, room=name, member=i, **_record(name, r),
                 engine_error=str(r["diagnostics"].get("engine_error", ""))[:120]) for (lab, name, i), r in zip(keys, res)]
    return pd.DataFrame(rows)


def _summarise(val: pd.DataFrame) -> pd.DataFrame:
    """Per set and room: seed means, and the per-seed spread next to them (issue 26): ``cap_err_sd``
    (SD over seeds), ``seeds_out_10`` / ``seeds_out_15`` (seeds with |cap_err| above 10 % / 15 %),
    ``n_missing_max`` (most recorded passers a seed lost), the physical maxima over seeds.
    ``within_goal``: |mean cap_err| <= 10 %, mean nt_rel <= 5 %, no wall crossing; ``issue27_goal``
    adds no seed outside 15 %, nobody lost, pair overlap <= 0.05 m and no force above 5 kN."""
    v = val.assign(_o10=val.cap_err.abs() > 0.10, _o15=val.cap_err.abs() > 0.15)
    agg = dict(capacity_sim=("capacity_sim", "mean"), capacity_sd=("capacity_sim", "std"),
               capacity_exp=("capacity_exp", "first"), cap_err=("cap_err", "mean"), cap_err_sd=("cap_err", "std"),
               seeds_out_10=("_o10", "sum"), seeds_out_15=("_o15", "sum"),
               nt_mad=("nt_mad", "mean"), nt_rel=("nt_rel", "mean"),
               n_sim=("n_sim", "mean"), n_exp=("n_exp", "first"),
               members=("member", "count"), wall_crossings=("wall_crossings", "sum"))
    for col, name in (("n_missing", "n_missing_max"), ("max_overlap_pair_m", "max_overlap_pair_m"),
                      ("max_force_N", "max_force_N"), ("max_contact_load_N", "max_contact_load_N"),
                      ("time_above_1kN_s", "time_above_1kN_s")):
        if col in v:
            agg[name] = (col, "max")
    g = v.groupby(["set", "room"]).agg(**agg).reset_index()
    g["cap_err_se"] = g.cap_err_sd / np.sqrt(g.members)
    # an unresolved run (a wall crossing) is not a result: such a set cannot meet the goal
    g["within_goal"] = (g.cap_err.abs() <= 0.10) & (g.nt_rel <= 0.05) & (g.wall_crossings == 0)
    if {"n_missing_max", "max_overlap_pair_m", "max_force_N"} <= set(g):
        g["issue27_goal"] = (g.within_goal & (g.seeds_out_15 == 0) & (g.n_missing_max == 0)
                             & (g.max_overlap_pair_m <= MAX_OVERLAP_M) & (g.max_force_N <= MAX_FORCE_N))
    return g


# --------------------------------------------------------------------------------------------
# Issue 27's goals, measured per run on fresh seeds
# --------------------------------------------------------------------------------------------

#: Seed group of the goal check (fresh seeds: the fit used groups 1-4, the report 5-7 and 9).
GOAL_GROUP = 8
#: A replay is stalled when people are left in the room and nobody passed the line in its last
#: this many seconds (they did not pass late: they stand, for good within the run).
STALL_S = 10.0
#: The goal check runs each replay this much longer than the replay scene (the recording's length
#: + 20 s) and measures everything but ``n_never`` on the scene's own span: ``n_never`` counts
#: the recorded passers who did not pass even then (stuck, not late).
GOAL_EXTRA_S = 60.0


def goal_runs(members: int, *, seed: int, fits: dict | None = None, extra_s: float = GOAL_EXTRA_S,
              workers: int | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """Issue 27's goals on ``members`` fresh seeds per room: the joint set (the replay scenes'
    set, role ``replay``) in every room and each leave-one-room-out set in the room it did not see
    (role ``held out``), on the same seeds (common random numbers). One row per run: ``role``,
    ``set``, ``room``, ``member``, ``seed``, the measures of :func:`_record` (``n_missing``:
    people who passed in the recording and not in the replay; the physical maxima), and
    ``n_left`` (people still in the room or waiting at the end), ``idle_end_s`` (time from the
    last passage to the end) and ``stalled`` (people left and no passage in the last
    :data:`STALL_S` s). Each run goes on ``extra_s`` seconds past the replay scene's duration:
    the measures are those of the scene's span (passages up to its end), ``n_never``, ``n_left``,
    ``stalled`` and the physical maxima those of the whole run."""
    from comparison.runs.tasks import map_tasks

    fits = FITTED if fits is None else fits
    tasks, keys = [], []
    for j, r in enumerate(ROOMS):
        for i in range(int(members)):
            sd = task_seed(seed, GOAL_GROUP, j, i)
            for role, name in (("replay", "joint"), ("held out", f"loo:{r}")):
                kw = room_task(r, fits[name], seed=sd)
                kw["duration"] = float(kw["duration"]) + float(extra_s)
                tasks.append(kw)
                keys.append((role, name, r, i, sd))
    res = map_tasks(_run, tasks, workers=workers, progress=progress, label="goal runs")
    rows = []
    for (role, name, r, i, sd), out in zip(keys, res):
        d = out["diagnostics"]
        s = _setup(r)
        t_end = float(d.get("t_end_s", float("nan")))
        times, ids = np.asarray(out["times"], float), out.get("ids")
        last = float(np.max(times)) if len(times) else 0.0
        left = int(d.get("n_present", 0)) + int(d.get("n_waiting", 0))
        span = times <= s.duration
        scene = dict(out, times=times[span], ids=None if ids is None else np.asarray(ids)[span])
        never = int(np.sum(~np.isin(s.exp_passers, np.asarray(ids)))) if ids is not None else -1
        rows.append(dict(role=role, set=name, room=r, member=i, seed=int(sd), **_record(r, scene), n_never=never,
                         n_left=left, idle_end_s=t_end - last, stalled=bool(left > 0 and t_end - last >= STALL_S)))
    return pd.DataFrame(rows)


def _short(room: str) -> str:
    return {"wuppertal2018_040_c_56_h-": "w040", "wuppertal2018_030_c_56_h0": "w030"}.get(room, room)


def _t_interval(x: np.ndarray, level: float = 0.95) -> tuple[float, float] | None:
    from scipy import stats

    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return None
    h = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean() - h), float(x.mean() + h)


def _spread(x) -> dict:
    x = np.asarray(x, float)
    return dict(sd=float(x.std(ddof=1)) if x.size > 1 else None, min=float(x.min()), max=float(x.max()), n=int(x.size))


def goal_claims(goal: pd.DataFrame, widths: pd.DataFrame | None, *, scale: str,
                ties: pd.DataFrame | None = None, width_n: int | None = None) -> list:
    """The headline claims of issue 27's goals (:class:`comparison.pipeline.claims.Claim`) from
    :func:`goal_runs` (and :func:`specific_flow_scan` of the joint set, the stored ``ties``):
    per room the recorded passers the replay lost, the largest pair overlap and force over every
    replay, per held-out room the capacity error (t interval over the seeds, per-seed spread,
    seeds outside 15 %) and the N(t) error; per width the specific flow and its flatness; per
    held-out room the predictions of every candidate the fit's seeds could not separate."""
    from comparison.pipeline.claims import Claim

    cmd = f"egress reproduce --only capacity --scale {scale}"
    out = []
    rep = goal[goal.role == "replay"]
    for r in ROOMS:
        g = rep[rep.room == r]
        if not len(g):
            continue
        lost = g.n_missing.to_numpy(float)
        n_exp = int(g.n_exp.iloc[0])
        st = int(g.stalled.sum())
        never = g.n_never.to_numpy(int) if "n_never" in g else None
        out.append(Claim(
            id=f"capacity.replay_lost_{_short(r)}",
            text=f"{r}: recorded passers (of {n_exp}) that one replay of the joint set lost, the worst of "
                 f"{len(g)} fresh seeds {{value}} (per seed {', '.join(str(int(v)) for v in lost)}; goal 0"
                 + ("" if never is None else f"; still not passed {GOAL_EXTRA_S:g} s later: "
                    + ", ".join(str(v) for v in never)) + f"; {st} of {len(g)} runs stalled, people left and no "
                 f"passage in their last {STALL_S:g} s)",
            value=int(lost.max()), method="fresh seeds (capacity.goal_runs)",
            seeds=g.seed.tolist(), verdict="met" if lost.max() == 0 else "not met", command=cmd, scale=scale))
    if len(rep):
        per = rep.groupby("room", sort=False)
        for col, lim, unit, key, what in (("max_overlap_pair_m", MAX_OVERLAP_M, "m", "max_overlap", "pair overlap"),
                                          ("max_force_N", MAX_FORCE_N, "N", "max_force", "force on a person")):
            v = rep[col].to_numpy(float)
            out.append(Claim(
                id=f"capacity.replay_{key}",
                text=f"largest {what} in any of {len(rep)} replays of the joint set (every room, fresh seeds) "
                     f"{{value}} (per room: " + ", ".join(f"{_short(r)} {x.max():.3g}" for r, x in per[col])
                     + f" {unit}; goal <= {lim:g} {unit})",
                value=float(v.max()), unit=unit, spread=_spread(v), method="largest over the runs' steps",
                seeds=rep.seed.tolist(), verdict="met" if v.max() <= lim else "not met", command=cmd, scale=scale))
    held = goal[goal.role == "held out"]
    for r in ROOMS:
        g = held[held.room == r]
        if not len(g):
            continue
        ce, nt = 100 * g.cap_err.to_numpy(float), 100 * g.nt_rel.to_numpy(float)
        o15 = int(np.sum(np.abs(ce) > 15))
        ok = abs(ce.mean()) <= 10 and o15 == 0
        out.append(Claim(
            id=f"capacity.held_out_cap_err_{_short(r)}",
            text=f"{r} held out (the fit on the other two rooms): capacity error {{value}} {{interval}}, {o15} of "
                 f"{len(g)} seeds outside ±15 % (goal: mean within ±10 %, no seed outside ±15 %)",
            value=float(ce.mean()), unit="%", interval=_t_interval(ce), spread=_spread(ce),
            method="t interval over fresh seeds", seeds=g.seed.tolist(), verdict="met" if ok else "not met",
            command=cmd, scale=scale))
        out.append(Claim(
            id=f"capacity.held_out_nt_{_short(r)}",
            text=f"{r} held out: mean |N_sim(t) - N_exp(t)| / people {{value}} {{interval}} (goal < 5 %)",
            value=float(nt.mean()), unit="%", interval=_t_interval(nt), spread=_spread(nt),
            method="t interval over fresh seeds", seeds=g.seed.tolist(),
            verdict="met" if nt.mean() < 5 else "not met", command=cmd, scale=scale))
    if widths is not None and len(widths):
        lo, hi = GOAL_SPECIFIC_FLOW
        v = specific_flow_verdict(widths)
        for w, g in widths.groupby("width_m"):
            x = g.specific_flow.to_numpy(float)
            m = float(x.mean())
            out.append(Claim(
                id=f"capacity.specific_flow_{str(float(w)).replace('.', '_')}",
                text=f"specific flow of the joint set in a straight {w:g} m bottleneck"
                     + (f" ({width_n} people)" if width_n else "") + " "
                     f"{{value}} (goal {lo:g}-{hi:g})",
                value=m, unit="/(m s)", spread=_spread(x) if len(x) > 1 else None,
                interval=_t_interval(x), method="t interval over seeds" if len(x) > 1 else "one seed",
                seeds=g.seed.tolist() if "seed" in g else [], verdict="inside" if lo <= m <= hi else "outside",
                command=cmd, scale=scale))
        out.append(Claim(
            id="capacity.specific_flow_flat",
            text=f"specific flow's spread over the widths {', '.join(f'{w:g}' for w in v['means'])} m, "
                 f"(max - min) / mean {{value}} ({v['inside']} of {v['widths']} widths inside {lo:g}-{hi:g}; goal: "
                 f"all inside and spread <= {FLAT_SPREAD:.0%})",
            value=100 * v["spread"], unit="%", method="seed means per width", verdict="met" if v["goal"] else "not met",
            command=cmd, scale=scale))
    if ties is not None and len(ties):
        fit_cmd = "python3 -m comparison.studies.capacity fit --out DIR --workers 2"
        for r, g in ties.groupby("held_out", sort=False):
            ce = 100 * g.cap_err.to_numpy(float)
            ch = g[g.chosen]
            out.append(Claim(
                id=f"capacity.held_out_ties_{_short(r)}",
                text=f"{r} held out: the chosen set's capacity error {{value}}; the {len(g)} candidates the fit's "
                     f"{int(g.members.max())} seeds could not separate within 3 paired SE predict {ce.min():.1f} % "
                     f"to {ce.max():.1f} % (the prediction's spread the fit leaves)",
                value=float(100 * ch.cap_err.iloc[0]) if len(ch) else None, unit="%",
                method="every tied candidate's seed mean (ties.csv)",
                seeds=[2018], command=fit_cmd, scale=scale,
                reason=None if len(ch) else "no chosen candidate in ties.csv"))
    return out


def _stored_fit_markdown() -> list[str]:
    """The stored fits' own validation (fresh seeds), ranking noise and the held-out predictions
    of the candidates the seeds cannot separate (``comparison/data/capacity/``)."""
    val, noise, ties = load_design("validation.csv"), load_design("noise.csv"), load_design("ties.csv")
    if val is None:
        return []
    v = val[val.set.isin(["joint", *[f"loo:{r}" for r in ROOMS], *REFERENCES])].copy()
    held = v.set.str.startswith("loo:") & (v.set == "loo:" + v.room)
    keep = ~v.set.str.startswith("loo:") | held
    v = v[keep].assign(set=np.where(held[keep], "held out", v.set[keep]))
    v = v.drop_duplicates(["form", "set", "room"])
    v = v[~((v.form == "elliptical") & v.set.isin(list(REFERENCES)))]  # the references do not depend on the form
    cols = [c for c in ["form", "set", "room", "capacity_sim", "capacity_exp", "cap_err", "cap_err_se", "cap_err_sd",
                        "seeds_out_10", "seeds_out_15", "nt_rel", "n_missing_max", "max_overlap_pair_m", "max_force_N",
                        "within_goal", "issue27_goal"] if c in v]
    out = ["", f"**The stored fits' validation** ({int(v.members.max())} fresh seeds per set and room; "
           "`held out` = the fit that did not see that room; per seed: `cap_err_sd`, the seeds outside 10 % and "
           "15 %, the most recorded passers one seed lost; the largest overlap and force over the seeds; "
           "`issue27_goal` = every goal of issue 27 in that room):", "",
           markdown_table(v[cols], ".3g")]
    if noise is not None:
        out += ["", "Ranking noise of the refine stage (paired seeds; `n_tied` = candidates within 3 SE of the "
                    "chosen one after the seeds were grown; each fit ranks only the seeds it asked for):", "",
                markdown_table(noise[["form", "fit", "best_objective", "best_se", "gap_to_runner_up", "gap_se",
                                      "n_candidates", "n_tied", "members"]], ".3g")]
    if ties is not None:
        rng = ties.groupby(["form", "held_out"]).agg(candidates=("point", "count"),
                                                     cap_err_lo=("cap_err", "min"), cap_err_hi=("cap_err", "max"),
                                                     nt_rel_hi=("nt_rel", "max")).reset_index()
        out += ["", "Held-out predictions of every candidate the seeds cannot separate from the chosen one on "
                    "the fitted rooms (the prediction's spread that the design leaves):", "",
                markdown_table(rng, ".3g")]
    return out


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Report section "The crowd's capacity": the stored fits and the reference sets replayed in the
    three rooms on fresh seeds, leave-one-room-out predictions, specific flow against width, the
    stored fits' validation, ties and frontier (``comparison/data/capacity/``)."""
    from figures.capacity import draw_capacity, draw_frontier, draw_room_frontier, draw_specific_flow

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: {', '.join(SCALES)}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    t0 = time.perf_counter()
    # issue 27's goals on fresh seeds: the joint set (the replay scenes') in every room, each
    # leave-one-out set in its held-out room, per run
    goal = goal_runs(cfg["goal_members"], seed=seed, workers=workers, progress=progress.sub(0.0, 0.45))
    goal.to_csv(out / "capacity_goal_runs.csv", index=False)
    # the reference sets in every room (full scale)
    sets = {k: v for k, v in REFERENCES.items() if k in cfg["sets"]}
    val = goal.drop(columns=["role", "seed", "n_never", "n_left", "idle_end_s", "stalled"])
    if sets:
        pts = list(sets.values())
        runs = evaluate(pts, cfg["members"], seed=seed, group=7, workers=workers, progress=progress.sub(0.45, 0.65))
        val = pd.concat([val, runs.assign(set=[list(sets)[i] for i in runs.point])], ignore_index=True)
    # JuPedSim (23 s for the three rooms): full scale; the quick peers section runs it at Wuppertal 040
    peers = peer_evaluate(1, seed=seed, rooms=cfg["peer_rooms"], workers=workers, progress=progress.sub(0.65, 0.7)) \
        if cfg["peer_rooms"] else pd.DataFrame()
    if len(peers):
        val = pd.concat([val, peers], ignore_index=True)
    summ = _summarise(val)
    best = FITTED["joint"]
    widths = specific_flow_scan(best, cfg["widths"], members=cfg["width_members"], n=cfg["width_n"], seed=seed,
                                workers=workers, progress=progress.sub(0.7, 0.88)).assign(form="circular joint")
    verdict = specific_flow_verdict(widths)
    extra_files = []
    el, el_se = float("nan"), float("nan")
    acc = pd.DataFrame()
    if cfg["acc_members"]:
        acc = step_accuracy(best, members=cfg["acc_members"], seed=seed, rooms=cfg["acc_rooms"], workers=workers,
                            progress=progress.sub(0.88, 0.96))
        acc.to_csv(out / "capacity_step_accuracy.csv", index=False)
        extra_files.append("capacity_step_accuracy.csv")
    if cfg["body_members"]:
        body = body_sensitivity(best, room=ROOMS[0], members=cfg["body_members"], seed=seed, workers=workers,
                                progress=progress.sub(0.96, 0.99))
        body.to_csv(out / "capacity_body_sizes.csv", index=False)
        extra_files.append("capacity_body_sizes.csv")
        el, el_se = elasticity(body)
    val.to_csv(out / "capacity_runs.csv", index=False)
    summ.to_csv(out / "capacity.csv", index=False)
    widths.to_csv(out / "capacity_widths.csv", index=False)
    measured = pd.DataFrame([dict(room=r, width_m=_setup(r).width_m, capacity=capacity(_setup(r).exp_times))
                             for r in ROOMS])
    draw_capacity(summ, out / "capacity.png")
    draw_specific_flow(widths, measured, out / "capacity_specific_flow.png", band=GOAL_SPECIFIC_FLOW,
                       band_label="goal (published 1.6-2.0, the rooms' 2.2-2.4)")
    # the frontier of the stored design, with this run's held-out predictions and references
    design = load_design()
    marks, front = [], None
    for r in ROOMS:
        for s_, lab in ((f"loo:{r}", "held-out fit"), ("joint", "joint fit"), ("paper", "Helbing 2000"),
                        ("johansson2007", "Johansson 2007"), ("jupedsim-cfsm", "JuPedSim CFSM")):
            row = summ[(summ.set == s_) & (summ.room == r)]
            if len(row):
                marks.append(dict(label=lab, room=r, cap_err=float(row.cap_err.iloc[0]), nt_rel=float(row.nt_rel.iloc[0])))
    files = []
    if design is not None:
        draw_frontier(_resolved(design), pd.DataFrame(marks), out / "capacity_frontier.png")
        front = frontier_table(design)
        front.to_csv(out / "capacity_frontier.csv", index=False)
        narrow = tuple(r for r in ROOMS if r != "ao_300")
        jm = summ[summ.set == "joint"].set_index("room").cap_err
        rm = [dict(label="joint fit (this run)", narrow=float(jm.reindex(list(narrow)).mean()), wide=float(jm.get("ao_300")))] \
            if len(jm) == len(ROOMS) else []
        draw_room_frontier(_resolved(design[design.form == "circular"]), out / "capacity_room_frontier.png",
                           narrow=narrow, wide="ao_300", marks=pd.DataFrame(rm) if rm else None)
        files += ["capacity_frontier.png", "capacity_frontier.csv", "capacity_room_frontier.png"]
    progress(1.0, "capacity done")
    wall = time.perf_counter() - t0

    # predictions: each loo fit on its held-out room, next to the joint fit there
    pred = []
    for r in ROOMS:
        for s in (f"loo:{r}", "joint", *REFERENCES, *PEER_REFERENCES):
            row = summ[(summ.set == s) & (summ.room == r)]
            if len(row):
                x = row.iloc[0]
                pred.append(dict(room=r, set=s, capacity_sim=float(x.capacity_sim), capacity_exp=float(x.capacity_exp),
                                 cap_err=float(x.cap_err), cap_err_sd=float(x.cap_err_sd),
                                 seeds_out_15=int(x.seeds_out_15), nt_rel=float(x.nt_rel),
                                 n_missing_max=int(x.get("n_missing_max", 0)),
                                 max_overlap_pair_m=float(x.get("max_overlap_pair_m", float("nan"))),
                                 max_force_N=float(x.get("max_force_N", float("nan"))), goal=bool(x.within_goal)))
    pred = pd.DataFrame(pred)
    wsum = widths.groupby(["form", "width_m"], sort=False).agg(
        specific_flow=("specific_flow", "mean"), specific_flow_sd=("specific_flow", "std"),
        capacity=("capacity", "mean"), members=("member", "count")).reset_index()
    lo, hi = GOAL_SPECIFIC_FLOW
    sd_note = (f"{cfg['goal_members']} fresh seeds per room for the joint and the held-out sets"
               + (f", {cfg['members']} for the reference sets" if sets else "") + " (cap_err_sd: per-seed SD)")
    gt = goal.assign(cap_err=100 * goal.cap_err, nt_rel=100 * goal.nt_rel)[
        ["room", "role", "member", "n_exp", "n_sim", "n_missing", "n_never", "n_left", "stalled", "max_overlap_pair_m",
         "max_force_N", "time_above_1kN_s", "cap_err", "nt_rel"]].rename(
        columns={"cap_err": "cap_err_%", "nt_rel": "nt_rel_%", "n_missing": "lost", "max_overlap_pair_m": "overlap_m",
                 "max_force_N": "force_N", "time_above_1kN_s": "above_1kN_s"})
    claims = goal_claims(goal, widths, scale=scale, ties=load_design("ties.csv"), width_n=cfg["width_n"])
    md = "\n".join([
        "Objective: the whole measured N(t) (mean |ΔN(t)| / people) and the capacity (flow between the 20 % and "
        "80 % passages), in the three rooms replayed with their entry times and positions. Bodies: the published "
        "adult shoulder breadths (mean 0.43 m; no rule reads a room's recording), the people present at the start "
        "moved apart until no two bodies overlap, desired directions along the geodesic to the exit line. Goal "
        "(issue 27): capacity within 10 % and mean |ΔN| below 5 % from a set not fitted to that room, no seed "
        "outside 15 %, nobody who passed in the recording lost, pair overlaps <= 0.05 m, no force above 5 kN. "
        f"{sd_note} ({scale} scale, {wall:.0f} s).", "",
        f"**Issue 27's goals per run** ({cfg['goal_members']} fresh seeds per room; `replay`: the joint set, the "
        "replay scenes' set; `held out`: the fit on the other two rooms; `lost`: people who passed in the recording "
        "and not in the replay (the scene's span: the recording's length + 20 s); each run then goes on "
        f"{GOAL_EXTRA_S:g} s: `n_never`: recorded passers who had not passed even then, `n_left`: in the room or "
        f"waiting at its end; `stalled`: people left and no passage in its last {STALL_S:g} s; the largest pair "
        "overlap and force over the whole run's steps; the seconds with a force above 1 kN):", "", markdown_table(gt, ".3g"), "",
        "Per set and room (seed means):", "",
        markdown_table(pred[["room", "set", "capacity_sim", "capacity_exp", "cap_err", "cap_err_sd", "seeds_out_15",
                             "nt_rel", "n_missing_max", "max_overlap_pair_m", "max_force_N", "goal"]], ".3g"), "",
        "Parameters within 5 % of a bound of the search box (not identified by the fit, whatever its ranking): "
        + "; ".join(f"{k}: {', '.join(on_bounds(v)) or 'none'}" for k, v in FITTED.items()) + ".", "",
        f"Specific flow of the joint fit in straight bottlenecks (a 2 m corridor behind a door in a 10 m x 8 m "
        f"room, {cfg['width_n']} people, the same bodies) against the goal {lo:g}-{hi:g} /(m s), flat in width "
        f"(spread <= {FLAT_SPREAD:.0%}): {verdict['inside']} of {verdict['widths']} widths inside, spread "
        f"{verdict['spread']:.0%}: **{'met' if verdict['goal'] else 'not met'}**.", "",
        markdown_table(wsum, ".3g"), "",
        *(["The step's accuracy (same seeds, default control against the fixed "
           f"{REFERENCE_DT:g} s step): capacity "
           + ", ".join(f"{r.room}: {r.capacity_default:.3g} vs {r.capacity_reference:.3g} /s" for r in acc.itertuples())
           + f"; mean |N_default(t) - N_reference(t)| = {acc.nt_mad_between.mean():.2f} persons (the "
           f"measured-vs-simulated distance is {summ[summ.set == 'joint'].nt_mad.mean():.2f}).", ""] if len(acc) else
          ["The step's accuracy and the body-size elasticity: `--scale full`.", ""]),
        *([f"**Body size at the 0.5 m door.** The joint set's capacity at {ROOMS[0]} against the bodies' scale "
           f"(0.9-1.1, same seeds): elasticity d ln C / d ln d = {el:.2f} ± {el_se:.2f}.", ""]
          if cfg["body_members"] else []),
        "![capacity](capacity.png)", "", "![specific flow](capacity_specific_flow.png)",
    ] + _stored_fit_markdown() + ([] if front is None else [
        "", "What the circular form reaches on the stored design (docs/social_force.md, \"capacity\"): per room the "
        "smallest N(t) error among the design points whose capacity is within 10 %, and one crowd in the narrow "
        "and the wide bottleneck:", "",
        markdown_table(front, ".3g"), "", "![frontier](capacity_frontier.png)", "",
        "![room frontier](capacity_room_frontier.png)"]))
    summary = {"fitted": FITTED, "on_bounds": {k: on_bounds(v) for k, v in FITTED.items()},
               "predictions": pred.to_dict("records"),
               "frontier": None if front is None else front.to_dict("records"), "specific_flow": wsum.to_dict("records"),
               "specific_flow_verdict": verdict, "step_accuracy": acc.to_dict("records") if len(acc) else [],
               "body_elasticity": {"slope": el, "se": el_se}, "goal_runs": goal.to_dict("records"), "wall_s": wall}
    return ReportSection(title="The crowd's capacity (social force, three rooms)", markdown=md, key="capacity",
                         summary=summary, claims=claims,
                         files=["capacity.png", "capacity_specific_flow.png", "capacity.csv", *files,
                                "capacity_runs.csv", "capacity_goal_runs.csv", "capacity_widths.csv", *extra_files])


def ship(fit_dir: Path, to: Path | None = None, *, form: str = "circular") -> int:
    """Write ``design.csv``, ``validation.csv``, ``noise.csv`` and ``ties.csv`` (each with a ``form``
    column) of the shipped fit from the output directory of ``fit`` (atomically)."""
    from importlib import resources

    from comparison.pipeline.store import atomic_path

    fit_dir = Path(fit_dir)
    need = [fit_dir / f"capacity_fit_{n}.csv" for n in ("global", "local", "refine", "validate", "noise")]
    need.append(fit_dir / "ties.csv")
    missing = [str(f) for f in need if not f.exists()]
    if missing:
        print(f"--fit: {missing[0]} is missing; allowed: the --out directory of a finished fit", file=sys.stderr)
        return 2
    to = Path(to) if to is not None else Path(str(resources.files("comparison") / "data" / "capacity"))
    tables = {n: pd.read_csv(fit_dir / f"capacity_fit_{n}.csv") for n in ("global", "local", "refine")}
    out = {"design.csv": design_summary(tables, form=form),
           "validation.csv": _summarise(pd.read_csv(fit_dir / "capacity_fit_validate.csv")).assign(form=form),
           "noise.csv": pd.read_csv(fit_dir / "capacity_fit_noise.csv").assign(form=form),
           "ties.csv": pd.read_csv(fit_dir / "ties.csv").assign(form=form)}
    for name, t in out.items():
        with atomic_path(to / name) as tmp:
            t.to_csv(tmp, index=False, float_format="%.6g")
    print(f"wrote {', '.join(out)} to {to}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python3 -m comparison.studies.capacity fit --out DIR [--form F] [--seed N] [--workers W]
    [--small] [--n-global N] [--n-local N] [--top N] [--refine-members N] [--validate-members N]
    [--resume]``: writes the stages' run tables, the validation, ranking noise, the design summary
    (``design.csv``) and the held-out predictions of tied candidates (``ties.csv``)."""
    ap = argparse.ArgumentParser(prog="python3 -m comparison.studies.capacity")
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fit", help="global + local design, refine, validate; joint and leave-one-room-out")
    f.add_argument("--out", required=True, help="output directory for the CSV tables and fit.json")
    f.add_argument("--seed", type=int, default=2018, help="root seed (default 2018)")
    f.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    f.add_argument("--small", action="store_true", help="a tiny design (a smoke test, not a fit)")
    f.add_argument("--n-global", type=int, default=None, help="global design points (default 40)")
    f.add_argument("--n-local", type=int, default=None, help="local points per centre of each fit (default 4)")
    f.add_argument("--top", type=int, default=None, help="refine candidates per fit (default 3)")
    f.add_argument("--refine-members", type=int, default=None, help="first refine seeds (default 6)")
    f.add_argument("--max-refine-members", type=int, default=None,
                   help="refine seeds are doubled up to this while a runner-up is within 3 paired SE (default 12)")
    f.add_argument("--validate-members", type=int, default=None, help="validation seeds (default 6)")
    f.add_argument("--form", choices=tuple(FORMS), default="circular",
                   help="the force searched: circular (today's) or elliptical (Johansson et al. 2007)")
    f.add_argument("--resume", action="store_true",
                   help="reuse the runs already in --out (same seed; point by point, a point stored with "
                        "fewer seeds gets only the missing ones)")
    sh = sub.add_parser("ship", help="write the shipped tables (comparison/data/capacity) from a fit's --out")
    sh.add_argument("--fit", required=True, help="the --out directory of a finished fit")
    sh.add_argument("--to", default=None, help="target directory (default: the package's comparison/data/capacity)")
    sh.add_argument("--form", choices=tuple(FORMS), default="circular")
    a = ap.parse_args(argv)
    if a.cmd == "ship":
        return ship(Path(a.fit), Path(a.to) if a.to else None, form=a.form)
    kw = dict(n_global=12, n_local=3, top_local=1, global_members=1, top=2, refine_members=2, max_refine_members=2,
              validate_members=2) if a.small else {}
    for k in ("n_global", "n_local", "top", "refine_members", "max_refine_members", "validate_members"):
        if getattr(a, k) is not None:
            if getattr(a, k) < 1:  # before anything is written
                f.error(f"--{k.replace('_', '-')}: {getattr(a, k)}; allowed: an integer >= 1")
            kw[k] = getattr(a, k)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with Progress("capacity fit") as prog:
        res = fit_search(seed=a.seed, workers=a.workers, progress=prog, resume=out if a.resume else None,
                         form=a.form, checkpoint=out, **kw)
    for name, t in res["tables"].items():
        t.to_csv(out / f"capacity_fit_{name}.csv", index=False)
    res["validation"].to_csv(out / "capacity_fit_validate.csv", index=False)
    res["noise"].to_csv(out / "capacity_fit_noise.csv", index=False)
    summ = _summarise(res["validation"])
    summ.to_csv(out / "capacity_fit_summary.csv", index=False)
    design_summary(res["tables"], form=a.form).to_csv(out / "design.csv", index=False)
    res["ties"].to_csv(out / "ties.csv", index=False)
    from comparison.pipeline.store import write_json

    write_json(out / "fit.json", {"fits": res["fits"], "candidates": res["candidates"], "members": res["members"],
                                  "noise": res["noise"].to_dict("records"), "summary": summ.to_dict("records")})
    print(json.dumps(res["fits"], indent=2))
    print(summ.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
