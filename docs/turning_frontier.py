"""Does the effect ``turning`` move the frontier between the 0.5 m and the 3 m rooms?
(docs/social_force.md, "Bodies that turn: the frontier measured")

    python3 docs/turning_frontier.py compare --out DIR [--seeds 3]   # the joint set, turning off / on
    python3 docs/turning_frontier.py deadlocks --out DIR             # the goal check's two deadlocks
    python3 docs/turning_frontier.py scan --out DIR [--n 80]         # one Latin hypercube, three forms
    python3 docs/turning_frontier.py local --out DIR [--form turning --top 2 --n 15]  # around the best
    python3 docs/turning_frontier.py confirm --out DIR [--top 4]     # the best points on 3 fresh seeds
    python3 docs/turning_frontier.py widths --out DIR                # specific flow at 1.0 / 1.6 / 2.4 m

Every replay is ``comparison.studies.capacity.room_task`` (published shoulder breadths, separated
starts, geodesic routes), on the goal check's fresh seeds (``task_seed(2006, GOAL_GROUP, room,
member)``, common to every set); ``compare`` runs each replay 60 s past the scene's end as
``capacity.goal_runs`` does (``n_never``: recorded passers who never passed). Forms: ``disc`` (today),
``turning`` (ellipses, the repulsion on the ellipses), ``turning_disc_social`` (ellipses for the
contacts only: ``turn_social = 0``), and without the turn (``turn_force`` = 1e6: ellipses facing the
walking direction) to tell the shape from the turn. One heavy process (``--workers 1``).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.studies import capacity as C
from comparison.studies._evacuation_core import task_seed
from comparison.studies._evacuation_fit import design

ROOT_SEED = 2006
TURNING = list(C.EFFECTS) + ["turning"]
#: The forms compared at the joint set: name -> the keys added to it.
FORMS = {
    "disc": {},
    "turning": {"effects": TURNING},
    "turning_disc_social": {"effects": TURNING, "turn_social": 0.0},
    "ellipse_no_turn": {"effects": TURNING, "turn_force": 1e6},
    "ellipse_no_turn_disc_social": {"effects": TURNING, "turn_force": 1e6, "turn_social": 0.0},
}
#: The scan: the circular fit's box (capacity.FIT_RANGES) and the turn's threshold.
SCAN_RANGES = C.TURNING_RANGES
#: The goal check's symmetric deadlocks of the joint set (room, seed): two people never pass.
DEADLOCKS = (("wuppertal2018_040_c_56_h-", 1388516137960241361), ("wuppertal2018_030_c_56_h0", 9064434030688380093))
SCAN_FORMS = {"disc": {}, "turning": {"effects": TURNING},
              "turning_disc_social": {"effects": TURNING, "turn_social": 0.0}}


def _seed(j: int, i: int) -> int:
    return task_seed(ROOT_SEED, C.GOAL_GROUP, j, i)


def _runs(sets: dict[str, dict], members: int, *, extra_s: float, workers: int, first_member: int = 0) -> pd.DataFrame:
    """Every set in every room on ``members`` seeds; one row per run (capacity._record's measures,
    ``n_never`` with ``extra_s`` > 0, the turn's diagnostics)."""
    from comparison.runs.tasks import map_tasks

    tasks, keys = [], []
    for name, p in sets.items():
        for j, room in enumerate(C.ROOMS):
            for i in range(first_member, first_member + members):
                kw = C.room_task(room, p, seed=_seed(j, i))
                kw["duration"] = float(kw["duration"]) + extra_s
                tasks.append(kw)
                keys.append((name, room, i))
    res = map_tasks(C._run, tasks, workers=workers, label="turning runs")
    rows = []
    for (name, room, i), out in zip(keys, res):
        s = C._setup(room)
        times, ids = np.asarray(out["times"], float), np.asarray(out["ids"])
        span = times <= s.duration
        rec = C._record(room, dict(out, times=times[span], ids=ids[span]))
        d = out["diagnostics"]
        rows.append(dict({k: v for k, v in sets[name].items() if k != "effects"}, set=name, room=room, member=i,
                         seed=_seed(C.ROOMS.index(room), i), **rec,
                         n_never=int(np.sum(~np.isin(s.exp_passers, ids))),
                         turn_max_deg=d.get("turn_max_deg", 0.0), person_time_turned_s=d.get("person_time_turned_s", 0.0),
                         steps=d.get("steps")))
    return pd.DataFrame(rows)


def summary(runs: pd.DataFrame) -> pd.DataFrame:
    """Per set and room: capacity error (mean, range over seeds), mean |dN|/N, lost at the scene's
    end (n_missing, mean and max), never passed (max), largest overlap and force."""
    g = runs.groupby(["set", "room"], sort=False)
    return g.agg(cap_err=("cap_err", "mean"), cap_lo=("cap_err", "min"), cap_hi=("cap_err", "max"),
                 nt_rel=("nt_rel", "mean"), lost_mean=("n_missing", "mean"), lost_max=("n_missing", "max"),
                 never_max=("n_never", "max"), overlap_m=("max_overlap_pair_m", "max"), force_N=("max_force_N", "max"),
                 turned_s=("person_time_turned_s", "mean"), members=("member", "count")).reset_index()


def frontier(scan: pd.DataFrame, *, goal: float = 0.10, bounds: bool = False) -> pd.DataFrame:
    """Per form: points; within ``goal`` at AO_300 and the best Wuppertal error (mean of the two
    rooms) among them; within ``goal`` at both Wuppertal rooms (mean) and the best AO_300 error among
    them; the best minimax point (the smallest worst |capacity error| over the three rooms). Only
    resolved points (no wall crossing, step budget kept); with ``bounds`` only those whose every run
    also keeps issue 27's physical bounds (pair overlap <= 0.05 m, force <= 5 kN)."""
    rows = []
    for form, g in scan.groupby("form", sort=False):
        w = g.pivot_table(index="point", columns="room", values="cap_err")
        ok = g.groupby("point").wall_crossings.sum() == 0
        if bounds:
            ok &= g.groupby("point").apply(lambda x: bool((x.max_overlap_pair_m <= C.MAX_OVERLAP_M).all()
                                                          and (x.max_force_N <= C.MAX_FORCE_N).all()))
        w = w[ok.reindex(w.index).fillna(False)]
        ao, w40, w30 = w["ao_300"], w["wuppertal2018_040_c_56_h-"], w["wuppertal2018_030_c_56_h0"]
        wm = 0.5 * (w40 + w30)
        ao_ok, w_ok = ao.abs() <= goal, wm.abs() <= goal
        worst = pd.concat([ao.abs(), w40.abs(), w30.abs()], axis=1).max(axis=1)
        if worst.empty:
            rows.append(dict(form=form, points=0))
            continue
        best = worst.idxmin()
        rows.append(dict(form=form, points=int(len(w)), ao_within=int(ao_ok.sum()),
                         best_w_given_ao=float(wm[ao_ok].loc[wm[ao_ok].abs().idxmin()]) if ao_ok.any() else np.nan,
                         w_within=int(w_ok.sum()),
                         best_ao_given_w=float(ao[w_ok].loc[ao[w_ok].abs().idxmin()]) if w_ok.any() else np.nan,
                         minimax_point=int(best), minimax_worst=float(worst[best]), minimax_ao=float(ao[best]),
                         minimax_w040=float(w40[best]), minimax_w030=float(w30[best]),
                         all_within=int((worst <= goal).sum())))
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("step", choices=("compare", "deadlocks", "scan", "local", "confirm", "widths"))
    ap.add_argument("--form", default="turning", choices=tuple(SCAN_FORMS))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--n", type=int, default=80)
    ap.add_argument("--top", type=int, default=4)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 30)
    if a.step == "compare":
        sets = {k: dict(C.FITTED["joint"], **v) for k, v in FORMS.items()}
        runs = _runs(sets, a.seeds, extra_s=C.GOAL_EXTRA_S, workers=a.workers)
        runs.to_csv(a.out / "turning_compare_runs.csv", index=False)
        s = summary(runs)
        s.to_csv(a.out / "turning_compare.csv", index=False)
        print(s.round(4).to_string(index=False))
    elif a.step == "scan":
        pts = design(a.n, 2027, SCAN_RANGES)
        frames = []
        for form, extra in SCAN_FORMS.items():
            sets = {f"{form}:{k}": dict(p, **extra) for k, p in enumerate(pts)}
            r = _runs(sets, 1, extra_s=0.0, workers=a.workers)
            r["form"] = form
            r["point"] = r["set"].str.split(":").str[1].astype(int)
            frames.append(r)
            pd.concat(frames).to_csv(a.out / "turning_scan.csv", index=False)
        f = pd.concat([frontier(pd.concat(frames)).assign(bounds=False),
                       frontier(pd.concat(frames), bounds=True).assign(bounds=True)])
        f.to_csv(a.out / "turning_frontier.csv", index=False)
        print(f.round(4).to_string(index=False))
    elif a.step == "deadlocks":
        # the goal check's two symmetric deadlocks of the joint set (docs/social_force.md), +60 s
        rows = []
        for room, sd in DEADLOCKS:
            s = C._setup(room)
            for name in ("disc", "turning", "turning_disc_social"):
                kw = C.room_task(room, dict(C.FITTED["joint"], **FORMS[name]), seed=sd)
                kw["duration"] = float(kw["duration"]) + C.GOAL_EXTRA_S
                out = C._run(kw)
                d = out["diagnostics"]
                rows.append(dict(room=room, seed=sd, set=name, n_never=int(np.sum(~np.isin(s.exp_passers, out["ids"]))),
                                 n_left=int(d["n_present"] + d["n_waiting"]), last_passage_s=float(np.max(out["times"]))))
        t = pd.DataFrame(rows)
        t.to_csv(a.out / "turning_deadlocks.csv", index=False)
        print(t.to_string(index=False))
    elif a.step == "local":
        # a local Latin hypercube (capacity._local_box: +-25 %) around each of the form's best
        # minimax points of the scan, 2 seeds a point
        scan = pd.read_csv(a.out / "turning_scan.csv")
        frames = [pd.read_csv(a.out / "turning_local.csv")] if (a.out / "turning_local.csv").exists() else []
        g = scan[scan.form == a.form]
        worst = g.pivot_table(index="point", columns="room", values="cap_err").abs().max(axis=1).nsmallest(a.top)
        sets = {}
        for rank, k in enumerate(worst.index):
            centre = {key: float(g[g.point == k][key].iloc[0]) for key in SCAN_RANGES}
            for m, q in enumerate(design(a.n, 3000 + rank, C._local_box(centre, 0.25, SCAN_RANGES))):
                sets[f"{a.form}:{1000 * (rank + 1) + m}"] = dict(q, **SCAN_FORMS[a.form])
        r = _runs(sets, 2, extra_s=0.0, workers=a.workers)
        r["form"] = a.form
        r["point"] = r["set"].str.split(":").str[1].astype(int)
        frames.append(r)
        pd.concat(frames).to_csv(a.out / "turning_local.csv", index=False)
        m = r.groupby(["form", "point", "room"], as_index=False).agg(
            cap_err=("cap_err", "mean"), wall_crossings=("wall_crossings", "sum"),
            max_overlap_pair_m=("max_overlap_pair_m", "max"), max_force_N=("max_force_N", "max"))
        print(pd.concat([frontier(m), frontier(m, bounds=True)]).round(4).T.to_string())
    elif a.step == "confirm":
        # the best minimax points of the scan (1 seed) and the local scans (2 seeds) on 3 fresh seeds
        # of the same rooms (members 2..): their errors free of the selection on the seeds they won on
        parts = [pd.read_csv(a.out / "turning_scan.csv")]
        if (a.out / "turning_local.csv").exists():
            parts.append(pd.read_csv(a.out / "turning_local.csv"))
        scan = pd.concat(parts)
        sets = {}
        for form, g in scan.groupby("form", sort=False):
            m = g.groupby(["point", "room"]).cap_err.mean().unstack()
            for k in m.abs().max(axis=1).nsmallest(a.top).index:
                row = g[g.point == k].iloc[0]
                sets[f"{form}:{k}"] = dict({key: float(row[key]) for key in SCAN_RANGES}, **SCAN_FORMS[form])
        runs = _runs(sets, a.seeds, extra_s=0.0, workers=a.workers, first_member=2)
        runs.to_csv(a.out / "turning_confirm_runs.csv", index=False)
        s = summary(runs)
        s.to_csv(a.out / "turning_confirm.csv", index=False)
        print(s.round(4).to_string(index=False))
        (a.out / "turning_confirm_points.json").write_text(json.dumps(sets, indent=1, default=list))
    else:
        # the joint set in each form, and each form's best confirmed point (smallest worst |capacity
        # error| over the rooms on the fresh seeds)
        sets = {f"joint:{k}": dict(C.FITTED["joint"], **FORMS[k]) for k in ("disc", "turning", "turning_disc_social")}
        if (a.out / "turning_confirm.csv").exists():
            conf = pd.read_csv(a.out / "turning_confirm.csv")
            pts = json.loads((a.out / "turning_confirm_points.json").read_text())
            # among the points whose largest force stays near the bound (<= 6 kN: no turning point kept 5 kN)
            g = conf.assign(w=conf.cap_err.abs()).groupby("set")
            worst = g.w.max()[g.force_N.max() <= 6000.0]
            for form in SCAN_FORMS:
                cand = worst[worst.index.str.startswith(form + ":")]
                if len(cand):
                    sets[f"best:{cand.idxmin()}"] = pts[cand.idxmin()]
        rows = []
        for name, p in sets.items():
            w = C.specific_flow_scan(p, (1.0, 1.6, 2.4), members=2, n=200, seed=ROOT_SEED, workers=a.workers)
            w["set"] = name
            rows.append(w)
            v = C.specific_flow_verdict(w)
            print(name, {k: (round(x, 3) if isinstance(x, float) else x) for k, x in v.items()}, flush=True)
        pd.concat(rows).to_csv(a.out / "turning_widths.csv", index=False)


if __name__ == "__main__":
    main()
