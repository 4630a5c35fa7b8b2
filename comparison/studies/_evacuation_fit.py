"""Fit of the social-force parameters to the experiments' flows (issue 9), three stages.

The question: one parameter set with which the model passes as many people per second as the
real crowds did, in both rooms (Wuppertal 2018, 0.5 m; AO_300, 3 m). The objective is
:func:`comparison.analysis.evacuation.fit_objective`: the sum over :data:`FIT_EXPERIMENTS` of the
squared relative error of the clog-aware flow :func:`~comparison.analysis.evacuation.flow_censored`,
mean over seeds. Runs are noisy (a clog or not), so the search is a design with few seeds, then
more seeds for the best points, then fresh seeds for the choice:

1. **design**: a Latin hypercube of ``n_design`` points over :data:`FIT_RANGES` (log scale for
   the strengths and ranges), ``design_members`` seeds per point and experiment;
2. **refine**: the ``top`` best points again with ``refine_members`` new seeds; the minimiser of
   the refined objective, rounded to two significant digits, is the fitted set;
3. **validate**: the rounded set with ``validate_members`` further seeds, on the fitted
   experiments and on the out-of-sample run :data:`HOLDOUT` (not used in stages 1-2).

The design also answers the capacity question (:func:`capacity_tradeoff`): the first-half flow
of AO_300 (before the late entrants, whose arrival schedule caps the whole-run flow) against the
Wuppertal flow over all design points.

Run it: ``python -m comparison.studies.evacuation fit --out DIR`` (about 6 min on 2 cores).
Tables (CSV in DIR): ``fit_design.csv``, ``fit_refine.csv`` (one row per run: the parameters,
``point``, ``experiment``, ``member``, ``n_out``, ``J`` = clog-aware flow (1/s), ``J_exp``,
``J_half`` = flow of the first half of the passages (1/s)), ``fit_validate.csv``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pandas as pd

from comparison.pipeline.progress import Progress, silent
from comparison.analysis.evacuation import flow_censored, flow_of
from comparison.studies import _evacuation_core as ev

__all__ = ["FIT_RANGES", "FIT_STAGES", "HOLDOUT", "FitSearch", "design", "evaluate", "point_table",
           "round_params", "capacity_tradeoff", "fit_search", "main"]

#: Parameters searched and their ranges (low, high, scale). A_wall / B_wall are the wall term's own
#: strength and range (JuPedSim's ``obstacle_scale``; the paper uses A, B for walls too): the 0.5 m
#: bottleneck's jambs repel with the wall term, and with A_wall = A = 2000 N the Wuppertal crowd
#: clogs (paper parameters: -45 %).
FIT_RANGES: dict[str, tuple[float, float, str]] = {
    "A": (300.0, 5000.0, "log"), "B": (0.02, 0.3, "log"),
    "A_wall": (30.0, 3000.0, "log"), "B_wall": (0.01, 0.1, "log"),
    "desired_speed": (0.6, 1.8, "lin"), "tau": (0.3, 1.0, "lin"), "kappa": (0.0, 2.4e5, "lin"),
}
#: Stage sizes of the stored fit (:data:`comparison.studies.evacuation.FITTED`).
FIT_STAGES = dict(n_design=360, design_members=2, top=30, refine_members=8, validate_members=16)
#: The out-of-sample experiment of the validation stage.
HOLDOUT = "wuppertal2018_030_c_56_h0"
#: Measured first-half flow of AO_300 is compared within this tolerance (the issue's 15 %).
TOLERANCE = 0.15


def design(n: int, seed: int, ranges: dict[str, tuple[float, float, str]] | None = None) -> list[dict[str, float]]:
    """``n`` points of a Latin hypercube over ``ranges`` (default :data:`FIT_RANGES`; each
    (low, high, "log"|"lin")), scipy.stats.qmc, seeded."""
    from scipy.stats import qmc

    ranges = FIT_RANGES if ranges is None else ranges
    u = qmc.LatinHypercube(d=len(ranges), seed=np.random.default_rng(seed)).random(int(n))
    pts = []
    for row in u:
        c = {}
        for (k, (lo, hi, sc)), x in zip(ranges.items(), row):
            c[k] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))) if sc == "log" \
                else float(lo + x * (hi - lo))
        pts.append(c)
    return pts


def evaluate(points: Sequence[dict], members: int, *, seed: int, group: int, experiments: Sequence[str],
             setups: dict | None = None, workers: int | None = None,
             progress: Progress | None = None) -> pd.DataFrame:
    """Run every point in every experiment's room with ``members`` seeds; one row per run.

    Member i has seed ``task_seed(seed, group, j, i)`` for experiment j under every point
    (common random numbers: the same body sizes everywhere). Columns: the parameters, ``point``,
    ``experiment``, ``member``, ``n_out`` (passages), ``J`` (clog-aware flow, 1/s), ``J_exp``,
    ``J_half`` (flow of the first half of the passages, 1/s), ``wall_crossings``.
    """
    setups = setups or {n: ev.experiment_setup(n) for n in experiments}
    tasks, keys = [], []
    for pi, p in enumerate(points):
        for j, name in enumerate(experiments):
            for i in range(int(members)):
                tasks.append(ev.experiment_task(setups[name], seed=ev.task_seed(seed, group, j, i), params=p))
                keys.append((pi, name, i))
    res = ev.run_tasks(tasks, workers=workers, progress=progress, label="fit runs")
    rows = []
    for (pi, name, i), r in zip(keys, res):
        s = setups[name]
        x = np.sort(ev.measured_passages(r, s))
        j_half = flow_of(x[: x.size // 2])  # as compare_with_experiment's J_half
        rows.append(dict(points[pi], point=pi, experiment=name, member=i, n_out=int(x.size),
                         J=flow_censored(x, n=s.ids.size, t_end=s.duration), J_exp=flow_of(s.exp_times),
                         J_half=float(j_half), wall_crossings=int(r["diagnostics"].get("wall_crossings", 0))))
    return pd.DataFrame(rows)


def point_table(runs: pd.DataFrame, experiments: Sequence[str]) -> pd.DataFrame:
    """Per point: the parameters, per experiment ``err:<name>`` (seed-mean J / J_exp - 1) and
    ``half:<name>`` (seed-mean J_half), ``objective`` (sum of squared ``err`` over
    ``experiments``) and ``max_abs_err``; sorted by objective."""
    keys = [k for k in FIT_RANGES if k in runs]
    g = runs.groupby(["point", "experiment"]).agg(J=("J", "mean"), J_exp=("J_exp", "first"),
                                                  J_half=("J_half", "mean")).reset_index()
    g["err"] = g["J"] / g["J_exp"] - 1.0
    err = g.pivot(index="point", columns="experiment", values="err").add_prefix("err:")
    half = g.pivot(index="point", columns="experiment", values="J_half").add_prefix("half:")
    t = runs.groupby("point")[keys].first().join(err).join(half)
    cols = [f"err:{n}" for n in experiments]
    t["objective"] = (t[cols] ** 2).sum(axis=1)
    t["max_abs_err"] = t[cols].abs().max(axis=1)
    return t.sort_values("objective").reset_index()


def round_params(p: dict, digits: int = 2) -> dict[str, float]:
    """Round every value to ``digits`` significant digits (0 stays 0)."""
    return {k: (0.0 if v == 0 else float(f"{v:.{digits}g}")) for k, v in p.items()}


def capacity_tradeoff(points: pd.DataFrame, *, narrow: str, wide: str, wide_half_exp: float,
                      tol: float = TOLERANCE) -> dict:
    """Over the design points: can the model match the narrow room's flow and the wide room's
    capacity (its first-half flow) at once? Returns the counts and extremes on each side."""
    ok_n = points[points[f"err:{narrow}"].abs() < tol]
    cap_err = points[f"half:{wide}"] / wide_half_exp - 1.0
    ok_w = points[cap_err.abs() < tol]
    return {"points": int(len(points)), "narrow_within": int(len(ok_n)),
            "wide_half_min_given_narrow": float(ok_n[f"half:{wide}"].min()) if len(ok_n) else math.nan,
            "wide_half_exp": float(wide_half_exp), "wide_capacity_within": int(len(ok_w)),
            "narrow_best_err_given_wide": float(ok_w[f"err:{narrow}"].abs().min()) if len(ok_w) else math.nan,
            "desired_speed_max_given_wide": float(ok_w["desired_speed"].max()) if len(ok_w) else math.nan,
            "both": int(((points[f"err:{narrow}"].abs() < tol) & (cap_err.abs() < tol)).sum())}


@dataclass
class FitSearch:
    """Result of :func:`fit_search`: ``best`` (rounded parameters), the tables of the three
    stages (runs) and their per-point summaries, ``validation`` (per experiment: J mean, its
    standard error, J_exp, rel_err, rel_err_se, n_out min) and ``capacity`` (:func:`capacity_tradeoff`)."""
    best: dict
    design_runs: pd.DataFrame
    refine_runs: pd.DataFrame
    validate_runs: pd.DataFrame
    design_points: pd.DataFrame
    refine_points: pd.DataFrame
    validation: dict
    capacity: dict


def fit_search(*, seed: int = 2006, n_design: int = FIT_STAGES["n_design"],
               design_members: int = FIT_STAGES["design_members"], top: int = FIT_STAGES["top"],
               refine_members: int = FIT_STAGES["refine_members"],
               validate_members: int = FIT_STAGES["validate_members"],
               experiments: Sequence[str] = ev.FIT_EXPERIMENTS, holdout: str | None = HOLDOUT,
               workers: int | None = None, progress: Progress | None = None) -> FitSearch:
    """The three stages of the module docstring. Seeds: stage k uses ``task_seed(seed, 20 + k, ...)``."""
    for name, v, lo in (("n_design", n_design, 1), ("design_members", design_members, 1), ("top", top, 1),
                        ("refine_members", refine_members, 1), ("validate_members", validate_members, 1)):
        if int(v) != v or v < lo:
            raise ValueError(f"{name}: {v!r}; allowed: an integer >= {lo}")
    progress = progress or silent()
    names = list(experiments) + ([holdout] if holdout and holdout not in experiments else [])
    setups = {n: ev.experiment_setup(n) for n in names}
    pts = design(n_design, seed)
    d_runs = evaluate(pts, design_members, seed=seed, group=21, experiments=experiments, setups=setups,
                      workers=workers, progress=progress.sub(0.0, 0.6))
    d_pts = point_table(d_runs, experiments)
    chosen = [pts[int(i)] for i in d_pts["point"].head(int(top))]
    r_runs = evaluate(chosen, refine_members, seed=seed, group=22, experiments=experiments, setups=setups,
                      workers=workers, progress=progress.sub(0.6, 0.95))
    r_pts = point_table(r_runs, experiments)
    best = round_params({k: float(r_pts.iloc[0][k]) for k in FIT_RANGES})
    v_runs = evaluate([best], validate_members, seed=seed, group=23, experiments=names, setups=setups,
                      workers=workers, progress=progress.sub(0.95, 1.0))
    val = {}
    for name in names:
        g = v_runs[v_runs["experiment"] == name]
        J, Je = g["J"].to_numpy(float), float(g["J_exp"].iloc[0])
        se = float(J.std(ddof=1) / math.sqrt(J.size)) if J.size > 1 else math.nan
        val[name] = {"J": float(J.mean()), "J_se": se, "J_exp": Je, "rel_err": float(J.mean() / Je - 1.0),
                     "rel_err_se": se / Je, "n_out_min": int(g["n_out"].min()), "n": int(setups[name].ids.size),
                     "J_half": float(g["J_half"].mean()), "in_fit": name in experiments}
    wide = "ao_300" if "ao_300" in experiments else experiments[-1]
    narrow = next(n for n in experiments if n != wide)
    t_exp = np.sort(setups[wide].exp_times)
    half_exp = flow_of(t_exp[: t_exp.size // 2])
    cap = capacity_tradeoff(d_pts, narrow=narrow, wide=wide, wide_half_exp=float(half_exp))
    return FitSearch(best=best, design_runs=d_runs, refine_runs=r_runs, validate_runs=v_runs, design_points=d_pts,
                     refine_points=r_pts, validation=val, capacity=cap)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m comparison.studies.evacuation fit [--seed S] [--out DIR] [--n-design N] ...``:
    run :func:`fit_search`, write its tables to DIR and print the fitted set, the validation and
    the capacity trade-off (the stored result is :data:`comparison.studies.evacuation.FITTED`)."""
    import argparse
    import json
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m comparison.studies.evacuation fit")
    ap.add_argument("--seed", type=int, default=2006)
    ap.add_argument("--out", default=None, help="directory for the CSV tables")
    for k, v in FIT_STAGES.items():
        ap.add_argument("--" + k.replace("_", "-"), type=int, default=v)
    a = ap.parse_args(argv)
    from comparison.pipeline.progress import Progress as P

    fs = fit_search(seed=a.seed, n_design=a.n_design, design_members=a.design_members, top=a.top,
                    refine_members=a.refine_members, validate_members=a.validate_members, progress=P("fit"))
    if a.out:
        from comparison.pipeline.store import atomic_path

        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, df in (("fit_design", fs.design_runs), ("fit_refine", fs.refine_runs),
                         ("fit_validate", fs.validate_runs), ("fit_design_points", fs.design_points),
                         ("fit_refine_points", fs.refine_points)):
            with atomic_path(out / f"{name}.csv") as tmp:
                df.to_csv(tmp, index=False)
    pd.set_option("display.width", 200)
    print(fs.refine_points.head(10).round(4).to_string(index=False))
    print("best (rounded):", json.dumps(fs.best))
    print("validation:", json.dumps(fs.validation, indent=1))
    print("capacity:", json.dumps(fs.capacity, indent=1))
    return 0
