"""Vibrated silo (issue 17): spontaneous unclogging, the arrest-time tail exponent alpha and the
clogging transition as Zuriguel et al. define it.

The container of :mod:`discrete.hopper` moves as a kinematic body, y(t) = A sin(2 pi f t) (effect
``vibration``), with the unclogging protocol **off**: every arrest ends by itself. Units d = g = 1,
time sqrt(d/g); Gamma = A (2 pi f)^2 / g.

- :func:`arrest_data` -- for frictionless and frictional disks, over orifice widths D and values of
  Gamma: exit times -> lapses -> a clog threshold chosen from the data
  (:func:`comparison.stats.avalanches.choose_t_clog`) -> arrests (lapses above it), avalanche sizes
  and flow times (first to last exit of a burst).
- :func:`alpha_table` -- the power-law tail of the lapse distribution, p(t) ~ t^-alpha
  (:func:`comparison.stats.tail_exponent`, lower cut t_min chosen by KS, with the sensitivity to
  fixed cuts at the chosen t_clog and twice it). Zuriguel et al., Sci. Rep. 4, 7324 (2014):
  alpha <= 2 (diverging mean arrest) is a clogged state, alpha > 2 an intermittent flow; Lozano et
  al., PRL 109, 068001 (2012): alpha grows with the vibration intensity and the outlet.
- :func:`critical_width` -- D_c(Gamma) where alpha(D) crosses 2 (linear interpolation between the
  scanned widths) with an interval from where the confidence limits cross 2.
- :func:`distribution_tests` -- avalanche sizes (geometric law, ``comparison.stats.exponential_gof``)
  and flow times (exponential, parametric-bootstrap KS by ``scipy.stats.goodness_of_fit``).
- :func:`flow_data` -- W(D) of free-flowing widths under vibration against the unvibrated Beverloo
  fit (Janda et al., EPL 87, 24002 (2009): vibration hardly changes the flow rate).
- :func:`reproduce` -- the report section "Vibrated silo" (figures, CSV tables, Markdown).

Runs are independent tasks on worker processes with seeds spawned per (group, case, replicate)
(:func:`comparison.studies.hopper.task_seed`), so results do not depend on the number of workers.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table
from comparison.studies import hopper as hs

__all__ = ["SCALES", "VIB_EFFECTS", "amplitude", "run_cached", "arrest_tasks", "case_task_index", "arrest_runs", "arrest_data",
           "reference_keys", "reference_tasks", "reference_runs", "reference_data", "distribution_tests", "flow_data",
           "reproduce"]

#: Effects of the vibrated runs: no unclogging protocol, so an arrest can end only spontaneously.
VIB_EFFECTS = ("polydispersity", "restitution", "reinjection", "vibration")
FRICTION_VIB_EFFECTS = VIB_EFFECTS + ("friction",)
#: Unvibrated reference of the flow-rate comparison.
STATIC_EFFECTS = ("polydispersity", "restitution", "reinjection")

SCALES: dict[str, dict[str, Any]] = {
    # the shape and the verdicts at a cost of ~10 CPU s: one short run per case, the unvibrated reference beside it
    "quick": dict(
        keys=dict(width=10.0, fill_height=12.0, t_clog=2.0), frequency=1.0, gammas=[1.5, 2.0], friction=0.5,
        D={0.0: [1.8, 2.3], 0.5: [2.8, 3.6]}, replicates=1, duration=65.0, transient=5.0,
        reference_replicates=2, reference_duration=45.0,
        flow_keys=dict(width=15.0, fill_height=12.0), flow_D=[3.0, 4.0], flow_replicates=1, flow_duration=25.0,
        min_tail=10, n_resamples=99, n_gof=0,
    ),
    # the numbers (issue 26): arrests only, Gamma = 1.5 and 2, widths around alpha = 2 on arrests, runs long
    # enough for ~200 arrests per width where that is affordable (~1 CPU s per 100 time units: 24 cases x 6 x
    # 2000 units + the unvibrated reference ~ 45 CPU-minutes)
    "full": dict(
        keys=dict(width=10.0, fill_height=12.0, t_clog=2.0), frequency=1.0, gammas=[1.5, 2.0], friction=0.5,
        D={0.0: [1.6, 1.8, 2.0, 2.3, 2.6], 0.5: [2.8, 3.2, 3.6, 4.0]},
        # narrower widths to bracket D_c from below, in tiers run one after the other after the grid above, so
        # every case already measured keeps its seed; the second tier: a clogged width below every judged one
        # (mu = 0: 1.4 d at Gamma = 2 is undecided; mu = 0.5: alpha > 2 already at 2 d); the third: mu = 0.5 at
        # 1.6 d is still undecided on its ended arrests (stopped 95-98 % of the time, alpha 2.1-2.2 at t_min ~ 9-22)
        D_added=[{0.0: [1.4], 0.5: [2.0, 2.4]}, {0.0: [1.2], 0.5: [1.6]}, {0.5: [1.2]}], replicates=6,
        # mu = 0, Gamma = 1.5: alpha < 2 up to 2 d (undecided), and 2.3 and 2.6 d had 19 and 12 arrests, too few to
        # fit: runs added (after every case's first six, their seeds unchanged) to judge the widths above 2 d
        # mu = 0.5 at 1.2 d (just above the largest grain, 1.1 d): undecided at both Gamma with 73 and 152 arrests
        replicates_added={(0.0, 1.5, 2.0): 6, (0.0, 1.5, 2.3): 18, (0.0, 1.5, 2.6): 18, (0.5, 1.5, 1.2): 18,
                          (0.5, 2.0, 1.2): 18},
        duration=2005.0, transient=5.0, reference_replicates=12, reference_duration=205.0,
        flow_keys=dict(width=15.0, fill_height=12.0), flow_D=[3.0, 4.0, 5.0, 6.0], flow_replicates=2,
        flow_duration=105.0, min_tail=20, n_resamples=499, n_gof=200,
    ),
}


def amplitude(gamma: float, frequency: float) -> float:
    """Amplitude A (d) of a vibration of reduced acceleration ``gamma`` = A (2 pi f)^2 / g at ``frequency``."""
    return float(gamma) / (2.0 * math.pi * float(frequency)) ** 2


def _vib_case(D: float, gamma: float, mu: float, cfg: dict) -> dict:
    case = dict(cfg["keys"], orifice_width=float(D), effects=FRICTION_VIB_EFFECTS if mu > 0 else VIB_EFFECTS,
                vibration_amplitude=amplitude(gamma, cfg["frequency"]), vibration_frequency=float(cfg["frequency"]))
    if mu > 0:
        case["friction"] = float(mu)
    return case


def _grid(cfg: dict, grid: dict) -> list[tuple[float, float, float]]:
    return [(mu, g, float(D)) for mu, Ds in grid.items() if mu == 0.0 or mu == cfg["friction"]
            for g in cfg["gammas"] for D in Ds]


def _tiers(cfg: dict) -> list[dict]:
    """``cfg['D_added']`` as a list of grids (friction -> widths) in run order; one grid is one tier."""
    added = cfg.get("D_added") or []
    return [added] if isinstance(added, dict) else list(added)


def _case_keys(cfg: dict) -> list[tuple[float, float, float]]:
    """(friction, Gamma, D) of every vibrated case in run order, which fixes each case's seed
    (:func:`comparison.studies.hopper._tasks`: the case's index): the grid ``cfg['D']``, then the
    widths ``cfg['D_added']`` (optional; one grid or a list of grids, the tiers) added to a measured
    grid, each tier after every case before it so a case already run keeps its index, seed and
    cached run. Tables are sorted by (friction, Gamma, D)."""
    keys = _grid(cfg, cfg["D"])
    for tier in _tiers(cfg):
        keys += _grid(cfg, tier)
    if len(set(keys)) != len(keys):
        raise ValueError("D_added: a width already in D (or twice); every (friction, D) once")
    return keys


def _task_key(task: dict) -> str:
    import hashlib
    import json

    return hashlib.sha256(json.dumps(task, sort_keys=True, default=repr).encode()).hexdigest()[:24]


def run_cached(tasks: list[dict], *, replicates: int, workers: int | None = None, progress: Progress | None = None,
               label: str = "vibrated silo", cache: Path | None = None, chunk: int = 3) -> list[dict]:
    """:func:`comparison.studies.hopper.run_tasks` over ``tasks`` (ordered case by case,
    ``replicates`` each), run replicate by replicate (every case's first run, then every case's
    second, ...) so a stopped run leaves every case with the same number of runs.

    ``cache`` (a directory, optional): each finished run is stored there as one pickle named by
    the hash of its keywords (written atomically), and a run already there is not run again --
    a long measurement can be stopped and resumed with the same numbers (the seeds are in the
    keywords). Returns the results in task order.
    """
    import os
    import pickle

    progress = progress or silent()
    n = len(tasks)
    R = max(int(replicates), 1)
    order = sorted(range(n), key=lambda i: (i % R, i // R))
    out: list[dict | None] = [None] * n
    if cache is not None:
        cache = Path(cache)
        cache.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            f = cache / f"{_task_key(tasks[i])}.pkl"
            if f.exists():
                with open(f, "rb") as fh:
                    out[i] = pickle.load(fh)
    todo = [i for i in order if out[i] is None]
    if cache is None:
        res = hs.run_tasks([tasks[i] for i in todo], workers=workers, progress=progress, label=label)
        for i, r in zip(todo, res):
            out[i] = r
        return out  # type: ignore[return-value]
    done0 = n - len(todo)
    for j in range(0, len(todo), chunk):
        part = todo[j:j + chunk]
        res = hs.run_tasks([tasks[i] for i in part], workers=workers, label=label)
        for i, r in zip(part, res):
            out[i] = r
            f = cache / f"{_task_key(tasks[i])}.pkl"
            tmp = f.with_suffix(".tmp")
            with open(tmp, "wb") as fh:
                pickle.dump(r, fh)
            os.replace(tmp, f)
        progress((done0 + j + len(part)) / n, f"{label}: {done0 + j + len(part)}/{n} runs")
    return out  # type: ignore[return-value]


def _added_runs(cfg: dict, keys: Sequence[tuple]) -> list[tuple[int, int]]:
    """(case index, runs added) of ``cfg['replicates_added']`` ((friction, Gamma, D) -> runs), in case order."""
    added = cfg.get("replicates_added") or {}
    unknown = set(added) - set(keys)
    if unknown:
        raise ValueError(f"replicates_added: {sorted(unknown)} not a case of the scale")
    return [(c, int(added[k])) for c, k in enumerate(keys) if int(added.get(k, 0)) > 0]


def case_task_index(cfg: dict, n_cases: int) -> list[list[int]]:
    """Per case (run order), the indices of its runs in :func:`arrest_tasks`' list: its
    ``cfg['replicates']`` runs in the case-by-case block, then the runs ``cfg['replicates_added']``
    gives it, appended after that block."""
    R = int(cfg["replicates"])
    idx = [list(range(c * R, (c + 1) * R)) for c in range(n_cases)]
    j = n_cases * R
    for c, n in _added_runs(cfg, _case_keys(cfg)):
        idx[c] += list(range(j, j + n))
        j += n
    return idx


def arrest_tasks(*, seed: int, cfg: dict, group: int = 31) -> tuple[list, list[dict]]:
    """``(keys, tasks)`` of :func:`arrest_runs`: the case keys in run order and their run keywords.

    Every case's ``cfg['replicates']`` runs, case by case; then, for the cases in
    ``cfg['replicates_added']`` (optional), their added runs: replicates R, R + 1, ... of the same
    case, seeded by the same (group, case, replicate) stream, so no run already made changes seed
    (:func:`case_task_index` says which tasks belong to which case)."""
    keys = _case_keys(cfg)
    cases = [_vib_case(D, g, mu, cfg) for mu, g, D in keys]
    R = int(cfg["replicates"])
    tasks = hs._tasks(seed, group, cases, R, cfg["duration"], cfg["transient"])
    for c, n in _added_runs(cfg, keys):
        # the seeds of replicates R .. R + n - 1 of case c: the last n runs of case c run R + n times
        tasks += hs._tasks(seed, group, cases[:c + 1], R + n, cfg["duration"], cfg["transient"])[-n:]
    return keys, tasks


def arrest_runs(*, seed: int, cfg: dict, workers: int | None = None, progress: Progress | None = None,
                group: int = 31, cache: Path | None = None) -> tuple[list, list[dict], list[dict]]:
    """Run every (friction, Gamma, D) case of ``cfg`` ``cfg['replicates']`` times: ``(keys, tasks,
    results)`` (results as :func:`comparison.studies.hopper.run_tasks` returns them, case by case;
    ``cache``: see :func:`run_cached`)."""
    keys, tasks = arrest_tasks(seed=seed, cfg=cfg, group=group)
    res = run_cached(tasks, replicates=cfg["replicates"], workers=workers, progress=progress, label="vibrated silo",
                     cache=cache)
    return keys, tasks, res


def reference_keys(cfg: dict) -> list[tuple[float, float]]:
    """(friction, D) of every vibrated case: the unvibrated reference does not depend on Gamma.
    Run order (hence seeds): the grid ``cfg['D']`` sorted, then each tier of ``cfg['D_added']`` sorted."""
    keys = sorted({(mu, D) for mu, _, D in _grid(cfg, cfg["D"])})
    for tier in _tiers(cfg):
        keys += sorted({(mu, D) for mu, _, D in _grid(cfg, tier)} - set(keys))
    return keys


def reference_tasks(*, seed: int, cfg: dict, group: int = 33) -> tuple[list, list[dict]]:
    """``(keys, tasks)`` of :func:`reference_runs`: the (friction, D) keys in run order and their run keywords."""
    keys = reference_keys(cfg)
    cases = [dict(_vib_case(D, 0.0, mu, cfg), vibration_amplitude=0.0) for mu, D in keys]
    return keys, hs._tasks(seed, group, cases, int(cfg["reference_replicates"]), cfg["reference_duration"],
                           cfg["transient"])


def reference_runs(*, seed: int, cfg: dict, workers: int | None = None, progress: Progress | None = None,
                   group: int = 33, cache: Path | None = None) -> tuple[list, list[dict], list[dict]]:
    """The same silo with ``vibration_amplitude = 0`` (bit for bit the unvibrated silo, tested),
    ``cfg['reference_replicates']`` runs of ``cfg['reference_duration']`` per (friction, D):
    ``(keys, tasks, results)``. Its arrests that end by themselves are the transient stops a
    vibrated arrest must outlast to count as one that only vibration breaks."""
    keys, tasks = reference_tasks(seed=seed, cfg=cfg, group=group)
    R = int(cfg["reference_replicates"])
    res = run_cached(tasks, replicates=R, workers=workers, progress=progress, label="unvibrated reference",
                     cache=cache)
    return keys, tasks, res


def arrest_data(*, seed: int, cfg: dict, workers: int | None = None, progress: Progress | None = None,
                group: int = 31, runs=None, ref_lapses: dict | None = None):
    """Run (or take ``runs`` = :func:`arrest_runs`' output) every case and split its exits at its clog
    threshold (:func:`comparison.analysis.vibrated.case_t_clog`: the silo's stop threshold, raised
    to just above the longest stop the unvibrated silo ended by itself, ``ref_lapses`` (friction,
    D) -> the reference's ended lapses).

    Returns ``(cases, lapses, sizes)``: ``cases`` one row per case (``friction``, ``gamma``, ``D``,
    ``runs``, ``exits``, ``W`` (exits per time unit after the transient), the threshold's
    ``t_clog``, ``t_data``, ``t_data_method``, ``clear_gap``, ``t_floor``, ``t_perm``, ``rule``,
    ``ref_over_floor``, ``ref_over_data``, ``ref_over``, ``n_between``; ``n_arrests`` (lapses >= t_clog), ``n_open``
    (runs that ended inside an arrest, whose censored last lapse is not in the tail), ``open_max``
    (longest of those), ``stopped_fraction`` (time in arrests and open arrests / observed time),
    ``spontaneous`` (the model's clogs that ended by themselves), ``wall_s``, ``cpu_s``, the
    resolution columns); ``lapses`` (friction, gamma, D) -> pooled ended lapses; ``sizes`` rows
    (``friction``, ``gamma``, ``D``, ``size``, ``flow_time``) of the uncensored avalanches.
    """
    from comparison.analysis.vibrated import case_t_clog, split_runs
    from comparison.stats.avalanches import avalanche_sizes

    keys, tasks, res = runs if runs is not None else arrest_runs(seed=seed, cfg=cfg, workers=workers,
                                                                progress=progress, group=group)
    index = case_task_index(cfg, len(keys))
    if sum(map(len, index)) != len(tasks):
        raise ValueError(f"runs: {len(tasks)} tasks, the scale gives {sum(map(len, index))}")
    tr = float(cfg["transient"])
    rows, lapses, sizes = [], {}, []
    for c, key in enumerate(keys):
        mu, g, D = key
        runs_c = [(np.sort(res[i]["exit_times"]), tasks[i]["duration"], res[i]) for i in index[c]]
        lap, op = split_runs([(t, te) for t, te, _ in runs_c], t_start=tr)
        lapses[key] = lap
        span = sum(te - tr for _, te, _ in runs_c)
        th = case_t_clog(lap, None if ref_lapses is None else ref_lapses.get((mu, D)),
                         default=float(cfg["keys"]["t_clog"]), floor=float(cfg["keys"]["t_clog"]))
        tc = th["t_clog"]
        opn = op[op >= tc]
        spont = 0
        for t, te, r in runs_c:
            cl = r["clogs"]
            spont += int((cl["method"] == "spontaneous").sum()) if len(cl) else 0
            t = t[t >= tr]
            if t.size >= 2:
                av = avalanche_sizes(event_times=t, t_clog=tc, t_start=tr, t_end=te)
                sizes.append(pd.DataFrame({"friction": mu, "gamma": g, "D": D, "size": av["size"].to_numpy(),
                                           "flow_time": av["duration"].to_numpy()}))
        n_ex = int(sum(np.count_nonzero(t >= tr) for t, _, _ in runs_c))
        stopped = float(lap[lap >= tc].sum() + opn.sum())
        rows.append(dict(friction=mu, gamma=g, D=D, runs=len(runs_c), exits=n_ex, W=float(n_ex / span), **th,
                         n_arrests=int(np.count_nonzero(lap >= tc)), n_open=int(opn.size),
                         open_max=float(opn.max()) if opn.size else 0.0,
                         stopped_fraction=min(1.0, stopped / span), spontaneous=spont,
                         wall_s=float(sum(r["wall_s"] for _, _, r in runs_c)),
                         cpu_s=float(sum(r.get("cpu_s", math.nan) for _, _, r in runs_c)),
                         **_resolution([r for _, _, r in runs_c])))
    sz = pd.concat(sizes, ignore_index=True) if sizes else pd.DataFrame(
        columns=["friction", "gamma", "D", "size", "flow_time"])
    return pd.DataFrame(rows), lapses, sz


def reference_data(*, seed: int, cfg: dict, workers: int | None = None, progress: Progress | None = None,
                   runs=None, cache: Path | None = None):
    """The unvibrated reference (:func:`reference_runs`) reduced by
    :func:`comparison.analysis.vibrated.reference_table`: ``(table, lapses)``."""
    from comparison.analysis.vibrated import reference_table

    keys, tasks, res = runs if runs is not None else reference_runs(seed=seed, cfg=cfg, workers=workers,
                                                                    progress=progress, cache=cache)
    R = len(tasks) // max(len(keys), 1)
    ref = {key: [(np.asarray(r["exit_times"], float), kw["duration"])
                 for kw, r in zip(tasks[c * R:(c + 1) * R], res[c * R:(c + 1) * R])] for c, key in enumerate(keys)}
    tab, lap = reference_table(ref, t_start=float(cfg["transient"]), t_stop=float(cfg["keys"]["t_clog"]))
    # the table's rows are sorted by (friction, D), the runs are in run order (added widths last)
    cpu = {key: float(sum(r.get("cpu_s", math.nan) for r in res[c * R:(c + 1) * R])) for c, key in enumerate(keys)}
    tab["cpu_s"] = [cpu[(mu, D)] for mu, D in zip(tab.friction, tab.D)]
    return tab, lap


def _resolution(results: Sequence[dict]) -> dict:
    """Whether a case's runs were physically resolved, by the same rule as a stored run
    (:func:`comparison.models.hopper.unresolved`): ``max_penetration`` (d, max over runs),
    ``n_outside`` (summed), ``resolved``."""
    from comparison.models.hopper import MAX_PENETRATION

    pen = max((float(r["diagnostics"].get("max_penetration", 0.0)) for r in results), default=0.0)
    out = int(sum(int(r["diagnostics"].get("n_outside", 0)) for r in results))
    return dict(max_penetration=pen, n_outside=out, resolved=bool(pen <= MAX_PENETRATION and out == 0))


def distribution_tests(sizes: pd.DataFrame, *, n_resamples: int = 199, seed: int = 0, min_n: int = 10,
                       order: Sequence[tuple] | None = None) -> pd.DataFrame:
    """Exponential laws of the avalanche sizes and flow times of each (friction, gamma, D).

    ``order`` (optional): the (friction, gamma, D) keys in run order (:func:`arrest_runs`' keys);
    the j-th case of it with avalanches takes the j-th Monte Carlo seed, so widths added after a
    measured grid leave its cases' p-values as they were (default: sorted order). Rows come sorted.

    Sizes: geometric law, parametric-bootstrap KS (``exponential_gof``, refit each replicate). Flow
    times (> 0): exponential with loc 0, KS by ``scipy.stats.goodness_of_fit`` (refit, Monte Carlo).
    Columns: ``friction``, ``gamma``, ``D``, ``n_avalanches``, ``mean_size``, ``size_p``,
    ``n_flow``, ``mean_flow_time``, ``flow_time_p``, ``verdict_size``, ``verdict_flow`` ('exponential'
    if p > 0.05, 'not exponential', or 'too few').
    """
    from scipy import stats as sst

    from comparison.stats import exponential_gof

    rows = []
    groups = dict(iter(sizes.groupby(["friction", "gamma", "D"], sort=True)))
    keys = list(groups) if order is None else [tuple(k) for k in order if tuple(k) in groups]
    for j, (mu, g, D) in enumerate(keys):
        grp = groups[(mu, g, D)]
        s = grp["size"].to_numpy(np.int64)
        ft = grp["flow_time"].to_numpy(float)
        ft = ft[ft > 0]
        row = dict(friction=mu, gamma=g, D=D, n_avalanches=int(s.size), mean_size=float(s.mean()) if s.size else math.nan,
                   size_p=math.nan, n_flow=int(ft.size), mean_flow_time=float(ft.mean()) if ft.size else math.nan,
                   flow_time_p=math.nan)
        if s.size >= min_n and np.ptp(s) > 0:
            row["size_p"] = exponential_gof(s, n_resamples=n_resamples,
                                            seed=np.random.SeedSequence(seed, spawn_key=(j, 0))).p_value
        if ft.size >= min_n:
            r = sst.goodness_of_fit(sst.expon, ft, known_params={"loc": 0.0}, statistic="ks",
                                    n_mc_samples=n_resamples, rng=np.random.default_rng([seed, j, 1]))
            row["flow_time_p"] = float(r.pvalue)
        for k, col in (("verdict_size", "size_p"), ("verdict_flow", "flow_time_p")):
            p = row[col]
            row[k] = "too few" if not math.isfinite(p) else ("exponential" if p > 0.05 else "not exponential")
        rows.append(row)
    out = pd.DataFrame(rows)
    return _by_case(out) if len(out) else out


def flow_data(*, seed: int, cfg: dict, workers: int | None = None, progress: Progress | None = None,
              group: int = 32, cache: Path | None = None):
    """W at the free-flowing widths ``cfg['flow_D']``, unvibrated and at every Gamma (frictionless).

    Returns ``(table, fit)``: ``table`` rows (``gamma`` (0 = unvibrated), ``D``, ``W``, ``W_se`` from
    block means, ``W_beverloo`` (the unvibrated fit with a = 3/2), ``ratio`` W / W_beverloo,
    ``ratio_se``, ``z`` = (W - W_unvibrated) / combined SE); ``fit``: the unvibrated
    :class:`~comparison.studies.hopper.BeverlooFit` (a = 3/2; needs >= 3 widths, else None).
    """
    base = dict(cfg["flow_keys"], t_clog=float(cfg["keys"]["t_clog"]))
    cases, labels = [], []
    for g in [0.0] + list(cfg["gammas"]):
        for D in cfg["flow_D"]:
            c = dict(base, orifice_width=float(D), effects=STATIC_EFFECTS if g == 0 else VIB_EFFECTS)
            if g > 0:
                c.update(vibration_amplitude=amplitude(g, cfg["frequency"]), vibration_frequency=float(cfg["frequency"]))
            cases.append(c)
            labels.append((g, float(D)))
    R = cfg["flow_replicates"]
    tasks = hs._tasks(seed, group, cases, R, cfg["flow_duration"], cfg["transient"])
    res = run_cached(tasks, replicates=R, workers=workers, progress=progress, label="vibrated W(D)", cache=cache)
    rows = []
    for c, (g, D) in enumerate(labels):
        b = np.concatenate([hs.block_rates(r["exit_times"], t_start=cfg["transient"], t_end=kw["duration"])
                            for kw, r in zip(tasks[c * R:(c + 1) * R], res[c * R:(c + 1) * R])])
        rows.append(dict(gamma=g, D=D, W=float(b.mean()), W_se=hs.block_se(b)))
    tab = pd.DataFrame(rows)
    st = tab[tab.gamma == 0]
    fit = hs.beverloo_fit(st.D, st.W, st.W_se, a_fixed=1.5) if len(st) >= 3 else None
    ref = st.set_index("D")
    tab["W_beverloo"] = fit(tab.D) if fit is not None else math.nan
    base_w = tab.D.map(ref.W)
    base_se = tab.D.map(ref.W_se)
    denom = tab.W_beverloo if fit is not None else base_w
    tab["ratio"] = tab.W / denom
    tab["ratio_se"] = tab.W_se / denom
    tab["z"] = np.where(tab.gamma > 0, (tab.W - base_w) / np.sqrt(tab.W_se ** 2 + base_se ** 2), 0.0)
    return tab, fit


def _censored(runs, cfg: dict, tails: pd.DataFrame, *, seed: int, n_bootstrap: int) -> pd.DataFrame:
    """Per case, :func:`comparison.analysis.vibrated.censored_alpha` at the tail fit's t_min:
    ``alpha_censored``, ``n_open_tail`` (open arrests >= t_min) and ``ci_lo_censored`` /
    ``ci_hi_censored`` (95 % bootstrap of the runs: each replicate redraws whole runs, so an open
    arrest stays with its run; t_min held at the fit's). A sensitivity beside the verdict, not one."""
    from comparison.analysis.vibrated import censored_alpha, split_runs

    keys, tasks, res = runs
    t_min = {(r.friction, r.gamma, r.D): r.t_min for r in tails.itertuples()}
    tr = float(cfg["transient"])
    rows = []
    for j, (key, ix) in enumerate(zip(keys, case_task_index(cfg, len(keys)))):
        per_run = [split_runs([(res[i]["exit_times"], tasks[i]["duration"])], t_start=tr) for i in ix]
        tm = float(t_min.get(key, math.nan))
        a, _, n_o = censored_alpha(np.concatenate([e for e, _ in per_run]), np.concatenate([o for _, o in per_run]), tm)
        lo = hi = math.nan
        if math.isfinite(a) and n_bootstrap > 0:
            # a stream of its own per case (run order), apart from the tail fit's bootstrap streams
            rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(j, 7)))
            reps = []
            for _ in range(int(n_bootstrap)):
                pick = rng.integers(0, len(per_run), len(per_run))
                reps.append(censored_alpha(np.concatenate([per_run[k][0] for k in pick]),
                                           np.concatenate([per_run[k][1] for k in pick]), tm)[0])
            reps = np.asarray(reps, float)
            reps = reps[np.isfinite(reps)]
            if reps.size:
                lo, hi = (float(v) for v in np.quantile(reps, [0.025, 0.975]))
        rows.append(dict(friction=key[0], gamma=key[1], D=key[2], alpha_censored=a, ci_lo_censored=lo,
                         ci_hi_censored=hi, n_open_tail=n_o))
    return pd.DataFrame(rows)


def _by_case(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` sorted by (friction, gamma, D), rows of one case in their order."""
    return df.sort_values(["friction", "gamma", "D"], kind="stable", ignore_index=True)


def _ccdf_rows(lapses: np.ndarray, t_stop: float, **labels) -> pd.DataFrame:
    """P(T >= t | T >= t_stop) of the stops >= t_stop (one row per distinct stop length)."""
    x = np.sort(np.asarray(lapses, float))
    x = x[x >= t_stop]
    if x.size == 0:
        return pd.DataFrame(columns=["lapse", "ccdf", *labels])
    v, idx = np.unique(x, return_index=True)
    return pd.DataFrame(dict(lapse=v, ccdf=1.0 - idx / x.size, **labels))


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2017, progress: Progress | None = None,
              workers: int | None = None, cache: Path | None = None) -> ReportSection:
    """Write the vibrated-silo figures and CSV tables; return the report section "Vibrated silo"
    with its claims. ``cache``: a directory of finished runs (:func:`run_cached`), to resume a
    stopped full-scale measurement with the same numbers."""
    from comparison.analysis.vibrated import THRESHOLD_KEYS, critical_width, tail_table
    from comparison.reports.vibrated import vibrated_claims, vibrated_markdown
    from figures.vibrated import draw_vibrated

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: one of {', '.join(map(repr, SCALES))}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    ref, ref_lapses = reference_data(seed=seed, cfg=cfg, workers=workers, progress=progress.sub(0.0, 0.1), cache=cache)
    runs = arrest_runs(seed=seed, cfg=cfg, workers=workers, progress=progress.sub(0.1, 0.8), cache=cache)
    cases, lapses, sizes = arrest_data(seed=seed, cfg=cfg, runs=runs, ref_lapses=ref_lapses)
    flow, fit = flow_data(seed=seed, cfg=cfg, workers=workers, progress=progress.sub(0.8, 0.9), cache=cache)
    thresholds = {(r["friction"], r["gamma"], r["D"]): {k: r[k] for k in THRESHOLD_KEYS}
                  for r in cases.to_dict("records")}
    tails = tail_table(cases, lapses, thresholds, min_tail=cfg["min_tail"], n_bootstrap=cfg["n_resamples"],
                       n_gof=cfg.get("n_gof", 0), seed=seed, progress=progress.sub(0.9, 0.98))
    tails = tails.merge(cases[["friction", "gamma", "D", "runs", "W", "n_open", "stopped_fraction", "spontaneous"]],
                        on=["friction", "gamma", "D"])
    tails = tails.merge(_censored(runs, cfg, tails, seed=seed, n_bootstrap=cfg["n_resamples"]),
                        on=["friction", "gamma", "D"])
    # the cases ran (and their bootstrap seeds were spawned) in run order, widths added last; tables by width
    cases, tails, sizes = (_by_case(df) for df in (cases, tails, sizes))
    dc = critical_width(tails)
    dist = distribution_tests(sizes, n_resamples=cfg["n_resamples"], seed=seed, order=runs[0])
    t_stop = float(cfg["keys"]["t_clog"])
    ccdf = pd.concat([_ccdf_rows(lapses[k], t_stop, friction=k[0], gamma=k[1], D=k[2]) for k in sorted(lapses)]
                     + [_ccdf_rows(v, t_stop, friction=k[0], gamma=0.0, D=k[1]) for k, v in ref_lapses.items()],
                     ignore_index=True)
    files = []
    for name, df in (("vibrated_cases.csv", cases), ("vibrated_reference.csv", ref), ("vibrated_alpha.csv", tails),
                     ("vibrated_critical_width.csv", dc), ("vibrated_distributions.csv", dist),
                     ("vibrated_flow.csv", flow), ("vibrated_stop_ccdf.csv", ccdf), ("vibrated_avalanches.csv", sizes)):
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_vibrated(ccdf, tails, dc, ref, cases, flow, out / "vibrated.png", min_arrests=200 if scale == "full" else None)
    files.append("vibrated.png")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    progress(1.0, "vibrated silo done")
    sim_cpu = float(cases.cpu_s.sum() + ref.cpu_s.sum())
    md, summary = vibrated_markdown(cfg=cfg, scale=scale, seed=seed, wall=wall, sim_cpu=sim_cpu, cases=cases, ref=ref,
                                    tails=tails, dc=dc, dist=dist, flow=flow, fit=fit,
                                    silo=hs._silo_txt(cfg["keys"]), flow_silo=hs._silo_txt(cfg["flow_keys"]),
                                    amplitude=amplitude)
    claims = vibrated_claims(tails=tails, dc=dc, ref=ref, cases=cases, scale=scale, seed=seed)
    return ReportSection(title="Vibrated silo (spontaneous unclogging)", markdown=md, key="vibrated",
                         summary=summary, files=files, claims=claims)
