"""Granular hopper (pymunk): Beverloo flow rate, clogging statistics, accuracy versus cost.

Validation of the discrete hopper (:mod:`discrete.hopper`, units d = g = 1, time sqrt(d/g))
against published laws, never against itself. This section runs the simulations; the analyses
of their events are :mod:`comparison.analysis.granular` and its text :mod:`comparison.reports.hopper`:

- :func:`flow_rate_data` / :func:`beverloo_fit` -- flow rate W(D) over D = 3...10 d fitted by the
  2D Beverloo law W = C (D - k d)^a with the exponent a free (a = 3/2 expected: Beverloo et al.
  1961; Mankoc et al., Granular Matter 9, 407 (2007)). Errors from block means of each run's
  exit record (blocks of :data:`BLOCK` time units, longer than the flow's correlation time) and a
  bootstrap over those blocks.
- :func:`silo_size_data` -- W against silo width L and fill height H at one D (Mankoc et al.: W
  stops depending on L for L > 2.5 D and on H above ~1.2 L).
- :func:`clogging_data` / :func:`avalanche_table` / :func:`mean_size_fit` -- avalanche sizes
  (exits between clogs) at the clogging widths, the exponential law (`comparison.stats`), ln<s>
  against D^2 (Thomas & Durian, PRL 114, 178001 (2015): no sharp critical D), the tail of the
  time lapses between exits (Zuriguel et al., Sci. Rep. 4, 7324 (2014): alpha <= 2 = clogging), and
  the same with friction mu (:func:`clogging_width`: where <s> reaches :data:`S_STAR`).
- :func:`accuracy_data` -- W and <s> against time step, iterations and collision slop relative to
  a fine reference, with wall time.
- :func:`reproduce` -- the report section (figures, CSV tables, Markdown).

Runs are independent tasks on ``workers`` processes; run i of a group gets the integer seed
:func:`task_seed` ``(seed, group, i)`` from a spawned SeedSequence, so results do not depend on the
number of workers.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from comparison.runs.tasks import map_tasks
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, section_start
from comparison.analysis.granular import (BLOCK, S_STAR, T_CLOG_CHOICE_COLUMNS, avalanche_table, beverloo_fit,
                                          block_rates, block_se, ccdf_table, choose_case_t_clog, clogging_width,
                                          flow_summary_table, lapse_table, mean_size_fit, n_for_fill, run_avalanches,
                                          size_histogram, t_clog_choice_row, t_clog_sensitivity, t_clog_table,
                                          with_sensitivity)
from comparison.reports.hopper import hopper_markdown, silo_text

# the vibrated section reads these under their old names (issue 26 moves it to the new homes)
_ccdf, _silo_txt = ccdf_table, silo_text

__all__ = ["SCALES", "task_seed", "run_tasks", "validate_tasks", "flow_rate_data", "silo_size_data", "clogging_data",
           "accuracy_data", "scale_work", "reproduce"]

# --------------------------------------------------------------------------------------------
# Running many hopper runs
# --------------------------------------------------------------------------------------------

def task_seed(seed: int, group: int, i: int) -> int:
    """Integer seed of run ``i`` of task group ``group`` (a spawned SeedSequence stream)."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(int(group), int(i))).generate_state(1, np.uint64)[0] >> 1)


def _one_run(kwargs: dict) -> dict:
    """Worker: one :func:`discrete.hopper.run`, reduced to what the study needs (picklable)."""
    from discrete import hopper

    t0, c0 = time.perf_counter(), time.process_time()
    res = hopper.run(**kwargs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    params = dict(getattr(res, "params", {}) or {})
    diag = getattr(res, "diagnostics", {}) or {}
    if not isinstance(diag, dict):
        diag = {k: getattr(diag, k) for k in dir(diag) if not k.startswith("_")}
    diag = {k: float(v) for k, v in diag.items() if isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, bool)}
    return dict(exit_times=np.asarray(res.exit_times, float), clogs=pd.DataFrame(res.clogs).copy(),
                params={k: v for k, v in params.items() if isinstance(v, (int, float, str, bool, type(None)))},
                diagnostics=diag, wall_s=wall, cpu_s=cpu)


def run_tasks(tasks: Sequence[dict], *, workers: int | None = None, progress: Progress | None = None,
              label: str = "hopper runs", runner: Callable[[dict], dict] | None = None) -> list[dict]:
    """Run ``tasks`` (keyword dicts for :func:`discrete.hopper.run`) on ``workers`` processes.

    Returns the reduced results in task order (``exit_times``, ``clogs``, ``params``,
    ``diagnostics``, ``wall_s``, ``cpu_s``: the run's CPU seconds, less sensitive to a shared machine's load). ``workers=1`` runs in this process; ``runner`` replaces the
    worker function (tests). Ctrl-C cancels the pending runs.
    """
    if runner is None:
        validate_tasks(tasks)
    # fork: cheap workers and no __main__ guard needed in scripts (the children run only pymunk/numpy)
    return map_tasks(runner or _one_run, tasks, workers=workers, progress=progress, label=label,
                     start_method="fork")


# --------------------------------------------------------------------------------------------
# Flow rate and the Beverloo law
# --------------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------------
# Clogging: avalanches, ln<s> against D^2, time lapses
# --------------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------------
# Data: one function per part of the study
# --------------------------------------------------------------------------------------------

#: Keys every study run sets: the study needs no shell tables.
STUDY_KEYS = dict(record_shells=False)


def _tasks(seed: int, group: int, cases: Sequence[dict], replicates: int, duration: float,
           transient: float | None = None) -> list[dict]:
    """Run keyword dicts for :func:`discrete.hopper.run`: every case ``replicates`` times (ordered case by
    case), seeds spawned per (group, case, replicate). A case may give ``fill_height`` instead of
    ``n_particles`` (see :func:`n_for_fill`)."""
    out = []
    for c, case in enumerate(cases):
        case = dict(STUDY_KEYS, **case)
        if "fill_height" in case:
            case["n_particles"] = n_for_fill(case.get("width", 40.0), case.pop("fill_height"))
        if transient is not None:
            case.setdefault("transient", float(transient))
        for r in range(replicates):
            out.append(dict(case, duration=float(duration), seed=task_seed(seed, group, c * 10_000 + r)))
    return out


def validate_tasks(tasks: Sequence[dict]) -> None:
    """Check every run's arguments with the model's own validation before any run starts
    (:class:`discrete.hopper.HopperError` names the key and the allowed range)."""
    from discrete import hopper

    for kw in tasks:
        kw = dict(kw)
        hopper.validate_params(kw.pop("orifice_width"), kw.pop("duration"), kw.pop("seed"),
                               kw.pop("effects", None), kw)


def _flow_runs(tasks: list[dict], results: list[dict], *, transient: float, group_of) -> tuple[pd.DataFrame, dict]:
    """One row per run (``group``, ``W`` of the run, ``exits``, ``wall_s``, diagnostics) and the pooled
    block rates per group."""
    rows, blocks = [], {}
    for kw, res in zip(tasks, results):
        g = group_of(kw)
        t = res["exit_times"]
        b = block_rates(t, t_start=transient, t_end=kw["duration"])
        blocks.setdefault(g, []).append(b)
        res["lapses"] = np.diff(np.sort(t[t >= transient]))
        rows.append(dict(group=g, seed=kw["seed"], W=float(b.mean()), exits=int(b.sum() * BLOCK),
                         clogs=int(len(res["clogs"])), wall_s=res["wall_s"],
                         **{f"diag_{k}": v for k, v in res["diagnostics"].items()}))
    return pd.DataFrame(rows), {g: np.concatenate(v) for g, v in blocks.items()}


def flow_rate_data(*, seed: int, D_list, replicates: int, duration: float, transient: float,
                   keys: dict | None = None, workers: int | None = None, progress: Progress | None = None,
                   group: int = 1):
    """W(D): ``replicates`` runs per D of ``duration`` time units, the first ``transient`` discarded.

    Returns ``(runs, summary, blocks, lapses)``: ``runs`` one row per run (``D``, ``seed``, ``W``, ``exits``,
    ``clogs``, ``wall_s``, ``diag_*``); ``summary`` one row per D (``D``, ``W``, ``W_se`` from the block
    means, ``replicate_sd``, ``runs``, ``blocks``, ``exits``, ``wall_s``); ``blocks`` D -> block rates;
    ``lapses`` D -> pooled time lapses between consecutive exits after the transient.
    """
    cases = [dict(keys or {}, orifice_width=float(D)) for D in D_list]
    tasks = _tasks(seed, group, cases, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="W(D)")
    runs, blocks = _flow_runs(tasks, res, transient=transient, group_of=lambda kw: kw["orifice_width"])
    summ = flow_summary_table(runs, blocks).rename(columns={"group": "D"})
    lapses: dict = {}
    for kw, r in zip(tasks, res):
        lapses.setdefault(kw["orifice_width"], []).append(r["lapses"])
    return runs.rename(columns={"group": "D"}), summ, blocks, {D: np.concatenate(v) for D, v in lapses.items()}


def silo_size_data(*, seed: int, D: float, widths, heights, base_width: float, base_height: float,
                   replicates: int, duration: float, transient: float, keys: dict | None = None,
                   workers: int | None = None, progress: Progress | None = None, group: int = 2) -> pd.DataFrame:
    """W at one D against silo width (nominal fill height ``base_height``) and fill height (width
    ``base_width``); N from :func:`n_for_fill`.

    Columns: ``vary`` ('width'/'height'), ``width``, ``fill_height``, ``n_particles``, ``L_over_D``,
    ``H_over_L``, ``W``, ``W_se``, ``runs``, ``exits``, ``wall_s``.
    """
    geo = [("width", float(L), float(base_height)) for L in widths] + \
          [("height", float(base_width), float(H)) for H in heights]
    cases = [dict(keys or {}, orifice_width=float(D), width=L, fill_height=H) for _, L, H in geo]
    tasks = _tasks(seed, group, cases, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="silo size")
    for i, kw in enumerate(tasks):
        kw["_case"] = i // replicates
    runs, blocks = _flow_runs(tasks, res, transient=transient, group_of=lambda kw: kw["_case"])
    summ = flow_summary_table(runs, blocks)
    summ.insert(0, "vary", [geo[g][0] for g in summ.group])
    summ.insert(1, "width", [geo[g][1] for g in summ.group])
    summ.insert(2, "fill_height", [geo[g][2] for g in summ.group])
    summ.insert(3, "n_particles", [n_for_fill(geo[g][1], geo[g][2]) for g in summ.group])
    summ.insert(4, "L_over_D", summ.width / D)
    summ.insert(5, "H_over_L", summ.fill_height / summ.width)
    return summ.drop(columns=["group", "replicate_sd", "blocks"])


def clogging_data(*, seed: int, cases: Sequence[dict], replicates: int, duration: float, transient: float,
                  keys: dict | None = None, workers: int | None = None, progress: Progress | None = None,
                  group: int = 3):
    """Avalanches and time lapses for each case (dict with ``orifice_width`` and optionally ``friction``).

    Avalanches are split at the **data-chosen** t_clog of each case (:func:`choose_case_t_clog`: the
    gap in the pooled lapse distribution, capped at the protocol's t_clog), not at the protocol's stop
    detector. Returns ``(sizes, lapses, runs, times, choices)``: ``sizes`` (``friction``, ``D``,
    ``run``, ``size``: uncensored avalanches), ``lapses`` dict (friction, D) -> pooled lapses between
    consecutive exits after the transient, ``runs`` one row per run (``friction``, ``D``, ``seed``,
    ``exits``, ``avalanches``, ``clogs``, ``t_clog`` (the protocol's), ``stopped_time``,
    ``mean_attempts``, ``wall_s``), ``times`` (friction, D) -> list of (exit times after the
    transient, protocol t_clog, t_end) per run, ``choices`` one row per case
    (:data:`T_CLOG_CHOICE_COLUMNS`).
    """
    full = [dict(keys or {}, **c) for c in cases]
    tasks = _tasks(seed, group, full, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="clogging")
    meta, lapses, times = [], {}, {}
    for j, (kw, r) in enumerate(zip(tasks, res)):
        mu = float(kw.get("friction", 0.0)) if "friction" in (kw.get("effects") or ()) else 0.0
        D = float(kw["orifice_width"])
        t = np.sort(r["exit_times"])
        t = t[t >= transient]
        t_clog = float(r["params"].get("t_clog", kw.get("t_clog", math.nan)))
        lapses.setdefault((mu, D), []).append(np.diff(t))
        times.setdefault((mu, D), []).append((t, t_clog, kw["duration"]))
        meta.append((j, kw, r, mu, D, t, t_clog))
    choice = {k: choose_case_t_clog(v) for k, v in times.items()}
    chosen = {k: (c.t_clog if c is not None else times[k][0][1]) for k, c in choice.items()}
    rows, sizes = [], []
    for j, kw, r, mu, D, t, t_clog in meta:
        s = run_avalanches(t, t_clog=chosen[(mu, D)], t_start=transient, t_end=kw["duration"])
        sizes.append(pd.DataFrame({"friction": mu, "D": D, "run": j, "size": s}))
        cl = r["clogs"]
        rows.append(dict(friction=mu, D=D, seed=kw["seed"], exits=int(t.size), avalanches=int(s.size),
                         clogs=int(len(cl)), t_clog=t_clog,
                         stopped_time=float(cl["duration"].sum()) if len(cl) and "duration" in cl else 0.0,
                         mean_attempts=float(cl["attempts"].mean()) if len(cl) and "attempts" in cl else math.nan,
                         wall_s=r["wall_s"]))
    choices = pd.DataFrame([t_clog_choice_row(k, choice[k], times[k][0][1]) for k in times],
                           columns=list(T_CLOG_CHOICE_COLUMNS))
    return (pd.concat(sizes, ignore_index=True), {k: np.concatenate(v) for k, v in lapses.items()},
            pd.DataFrame(rows), times, choices)


#: Solver knobs of the accuracy study and the scene keys they set.
KNOBS = ("dt", "iterations", "collision_slop")


def accuracy_data(*, seed: int, reference: dict, default: dict, variations: dict, D_flow: float,
                  D_clog: float, replicates_flow: int, replicates_clog: int, duration_flow: float,
                  duration_clog: float, transient: float, keys: dict | None = None, clog_keys: dict | None = None,
                  workers: int | None = None, progress: Progress | None = None, group: int = 4) -> pd.DataFrame:
    """W at ``D_flow`` and <s> at ``D_clog`` for the reference, the default and one-knob variations.

    ``reference``/``default``: solver settings (keys of :data:`KNOBS`); ``variations``: knob -> values
    (each run with the other knobs at the default). Columns: ``setting`` ('reference', 'default',
    'dt=...'), ``dt``, ``iterations``, ``collision_slop``, ``W``, ``W_se``, ``W_rel_err``,
    ``W_rel_err_se``, ``mean_size``, ``se_mean``, ``n_avalanches`` (split at one t_clog chosen from the
    reference's lapses, ``t_clog``; ``mean_size_protocol`` at the protocol's), ``s_rel_err``, ``s_rel_err_se``,
    ``wall_per_time``, ``cpu_per_time`` (wall and CPU seconds per simulated time unit, flow runs),
    ``cost_ratio`` (CPU time per time unit relative to the default),
    plus diagnostics averaged over the flow runs (``diag_*``).
    """
    settings = [("reference", dict(reference)), ("default", dict(default))]
    for knob, vals in variations.items():
        for v in vals:
            s = dict(default, **{knob: v})
            if s != default and s != reference:
                settings.append((f"{knob}={v:g}", s))
    from discrete.hopper import HopperError

    fcases = [dict(keys or {}, orifice_width=float(D_flow), effects=ACC_FLOW_EFFECTS, **s) for _, s in settings]
    ccases = [dict(clog_keys or keys or {}, orifice_width=float(D_clog), effects=FLOW_EFFECTS, **s)
              for _, s in settings]
    ft = _tasks(seed, group, fcases, replicates_flow, duration_flow, transient)
    ct, refused = [], {}
    if replicates_clog > 0:
        ct = _tasks(seed, group + 100, ccases, replicates_clog, duration_clog, transient)
        for c in range(len(settings)):  # a setting the model refuses here (dt vs kick speed) is skipped
            try:
                validate_tasks(ct[c * replicates_clog:c * replicates_clog + 1])
            except HopperError as e:
                refused[c] = str(e).split(";")[0]
    keep = [kw for i, kw in enumerate(ct) if i // replicates_clog not in refused]
    progress = progress or silent()
    res = run_tasks(ft + keep, workers=workers, progress=progress, label="accuracy")
    fres, kres = res[:len(ft)], iter(res[len(ft):])
    cres = [None if i // replicates_clog in refused else next(kres) for i in range(len(ct))]
    rows = []
    tc_common = math.nan
    if ct and 0 not in refused:
        # one data-chosen t_clog for every setting (from the reference's lapses), so <s> differs only by the solver
        ref_runs = []
        for kw, r in zip(ct[:replicates_clog], cres[:replicates_clog]):
            t = np.sort(r["exit_times"])
            ref_runs.append((t[t >= transient], float(r["params"].get("t_clog", kw.get("t_clog", math.nan))),
                             kw["duration"]))
        ch = choose_case_t_clog(ref_runs)
        tc_common = ch.t_clog if ch is not None else ref_runs[0][1]
    for c, (name, s) in enumerate(settings):
        sl = slice(c * replicates_flow, (c + 1) * replicates_flow)  # tasks are ordered case by case
        fr = list(zip(ft[sl], fres[sl]))
        b = np.concatenate([block_rates(r["exit_times"], t_start=transient, t_end=kw["duration"]) for kw, r in fr])
        row = dict(setting=name, **{k: s[k] for k in KNOBS}, W=float(b.mean()),
                   W_se=block_se(b),
                   wall_per_time=float(np.mean([r["wall_s"] / kw["duration"] for kw, r in fr])),
                   cpu_per_time=float(np.mean([r.get("cpu_s", r["wall_s"]) / kw["duration"] for kw, r in fr])))
        diags = pd.DataFrame([r["diagnostics"] for _, r in fr])
        for k in diags.columns:
            row[f"diag_{k}"] = float(diags[k].max() if "max" in k else diags[k].mean())
        if ct and c in refused:
            row.update(n_avalanches=0, mean_size=math.nan, se_mean=math.nan, clog_note=f"refused: {refused[c]}")
        elif ct:
            cr = list(zip(ct[c * replicates_clog:(c + 1) * replicates_clog], cres[c * replicates_clog:(c + 1) * replicates_clog]))
            ss, sp = [], []
            for kw, r in cr:
                t = np.sort(r["exit_times"])
                t = t[t >= transient]
                tc = float(r["params"].get("t_clog", kw.get("t_clog", math.nan)))
                use = tc_common if math.isfinite(tc_common) else tc
                ss.append(run_avalanches(t, t_clog=use, t_start=transient, t_end=kw["duration"]))
                sp.append(run_avalanches(t, t_clog=tc, t_start=transient, t_end=kw["duration"]))
            ss = np.concatenate(ss) if ss else np.zeros(0)
            sp = np.concatenate(sp) if sp else np.zeros(0)
            row.update(n_avalanches=int(ss.size), mean_size=float(ss.mean()) if ss.size else math.nan,
                       se_mean=float(ss.std(ddof=1) / math.sqrt(ss.size)) if ss.size > 1 else math.nan,
                       t_clog=use, mean_size_protocol=float(sp.mean()) if sp.size else math.nan)
        rows.append(row)
    df = pd.DataFrame(rows)
    ref = df.iloc[0]
    df["W_rel_err"] = df.W / ref.W - 1.0
    df["W_rel_err_se"] = np.sqrt((df.W_se / ref.W) ** 2 + (df.W * ref.W_se / ref.W ** 2) ** 2)
    df.loc[0, "W_rel_err_se"] = float(ref.W_se / ref.W)
    if ct:
        df["s_rel_err"] = df.mean_size / ref.mean_size - 1.0
        df["s_rel_err_se"] = np.sqrt((df.se_mean / ref.mean_size) ** 2
                                     + (df.mean_size * ref.se_mean / ref.mean_size ** 2) ** 2)
    dflt = df.loc[df.setting == "default", "cpu_per_time"].iloc[0]
    df["cost_ratio"] = df.cpu_per_time / dflt
    return df


# --------------------------------------------------------------------------------------------
# Scales and the report section
# --------------------------------------------------------------------------------------------

#: Solver settings: the model's starting defaults and the fine reference of the accuracy study.
DEFAULT_SOLVER = dict(dt=0.01, iterations=10, collision_slop=0.01)
REFERENCE_SOLVER = dict(dt=0.0025, iterations=40, collision_slop=0.0025)
#: The quick scale's cheaper reference (about 6x the default's cost instead of 15x).
QUICK_REFERENCE_SOLVER = dict(dt=0.0025, iterations=20, collision_slop=0.0025)

#: Effects of the runs: the model's defaults (polydisperse, restitution 0.5, re-injection,
#: unclogging), + friction for the friction cases; the accuracy study's flow runs (D = 5, no clogs)
#: leave unclogging off, whose escalating kicks would forbid dt = 0.02 (tunnelling bound).
FLOW_EFFECTS = ("polydispersity", "restitution", "reinjection", "unclogging")
FRICTION_EFFECTS = FLOW_EFFECTS + ("friction",)
ACC_FLOW_EFFECTS = ("polydispersity", "restitution", "reinjection")

SCALES: dict[str, dict[str, Any]] = {
    "quick": dict(
        # (durations cut to issue 28's budget: 22 time units of flow per W(D) run, 18 per silo size;
        # six widths over the same range, the full scale has all eight)
        D_list=[3.0, 4.0, 5.0, 6.0, 8.0, 10.0], replicates=2, duration=32.0, transient=10.0,
        flow_keys=dict(width=25.0, fill_height=30.0),
        silo_D=5.0, widths=[10.0, 15.0, 25.0], heights=[10.0, 20.0, 30.0], silo_base_width=25.0,
        silo_base_height=30.0, silo_replicates=1, silo_duration=28.0, n_boot=200,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        clog_D=[1.5, 1.75, 2.0, 2.25], clog_main_D=1.75, clog_replicates=2, clog_duration=400.0,
        friction=0.5, friction_D=[2.0, 2.5, 3.0], friction_duration=240.0, friction_replicates=2,
        flow_lapse_D=3.0, t_clog_scan=[0.5, 1.0, 2.0, 3.0, 5.0],
        n_resamples=199,
        acc_keys=dict(width=15.0, fill_height=16.0), acc_reference=QUICK_REFERENCE_SOLVER,
        acc_variations=dict(dt=[0.02, 0.005], iterations=[5, 20], collision_slop=[0.05, 0.0025]),
        acc_D_flow=5.0, acc_D_clog=1.75, acc_replicates_flow=2, acc_replicates_clog=0,
        acc_duration_flow=40.0, acc_duration_clog=200.0,
    ),
    "full": dict(
        D_list=[3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0], replicates=6, duration=210.0, transient=10.0,
        flow_keys=dict(width=25.0, fill_height=30.0),
        silo_D=5.0, widths=[8.0, 10.0, 12.5, 15.0, 20.0, 25.0, 40.0], heights=[5.0, 10.0, 20.0, 30.0, 50.0],
        silo_base_width=25.0, silo_base_height=30.0, silo_replicates=3, silo_duration=110.0, n_boot=999,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        clog_D=[1.5, 1.75, 2.0, 2.25, 2.5], clog_main_D=1.75, clog_replicates=8, clog_duration=2000.0,
        friction=0.5, friction_D=[2.0, 2.5, 3.0, 3.5, 4.0], friction_duration=2000.0, friction_replicates=4,
        flow_lapse_D=3.0, t_clog_scan=[0.5, 1.0, 2.0, 3.0, 5.0],
        n_resamples=999,
        acc_keys=dict(width=15.0, fill_height=16.0), acc_reference=REFERENCE_SOLVER,
        acc_variations=dict(dt=[0.02, 0.005], iterations=[5, 20], collision_slop=[0.05, 0.02, 0.005]),
        acc_D_flow=5.0, acc_D_clog=1.75, acc_replicates_flow=4, acc_replicates_clog=4,
        acc_duration_flow=110.0, acc_duration_clog=1000.0,
    ),
}


def scale_work(cfg: dict) -> dict:
    """Particle-steps (N x duration / dt summed over the runs) of each part of a scale, without running;
    with the CPU time measured at one scale it estimates the others' (iterations not weighted)."""
    def n_of(keys):
        return n_for_fill(keys["width"], keys["fill_height"])
    dt0 = DEFAULT_SOLVER["dt"]
    flow = len(cfg["D_list"]) * cfg["replicates"] * cfg["duration"] * n_of(cfg["flow_keys"]) / dt0
    flow += sum(cfg["silo_replicates"] * cfg["silo_duration"] * n_for_fill(L, H) / dt0
                for L, H in [(L, cfg["silo_base_height"]) for L in cfg["widths"]]
                + [(cfg["silo_base_width"], H) for H in cfg["heights"]])
    nc = n_of(cfg["clog_keys"])
    clog = (len(cfg["clog_D"]) * cfg["clog_replicates"] * cfg["clog_duration"]
            + len(cfg["friction_D"]) * cfg["friction_replicates"] * cfg["friction_duration"]) * nc / dt0
    dts = [cfg["acc_reference"]["dt"], dt0] + [v if k == "dt" else dt0 for k, vals in cfg["acc_variations"].items()
                                               for v in vals]
    acc = sum(cfg["acc_replicates_flow"] * cfg["acc_duration_flow"] * n_of(cfg["acc_keys"]) / d
              + cfg["acc_replicates_clog"] * cfg["acc_duration_clog"] * nc / d for d in dts)
    return {"flow": flow, "clogging": clog, "accuracy": acc}


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Write the hopper figures and CSV tables; return the report section "Granular hopper (pymunk)"."""
    from comparison.stats import exponential_gof, exponential_vs
    from figures.hopper import draw_accuracy, draw_beverloo, draw_clogging

    cfg, progress, out = section_start(out_dir, scale=scale, scales=SCALES, progress=progress)
    files: list[str] = []
    walls: dict[str, float] = {}
    cpus: dict[str, float] = {}
    t_all = time.perf_counter()

    def cpu_now() -> float:
        # CPU seconds of this process and its joined worker processes: on a shared machine the wall
        # time grows with the load, the CPU time much less
        c = os.times()
        return c.user + c.system + c.children_user + c.children_system

    cpu0 = cpu_now()

    # 1. W(D) and the Beverloo fit ------------------------------------------------------------
    t0 = time.perf_counter()
    runs, wsum, blocks, flow_lapses = flow_rate_data(seed=seed, D_list=cfg["D_list"], replicates=cfg["replicates"],
                                        duration=cfg["duration"], transient=cfg["transient"],
                                        keys=cfg["flow_keys"], workers=workers, progress=progress.sub(0.0, 0.3))
    bl = [blocks[D] for D in wsum.D]
    fit = beverloo_fit(wsum.D, wsum.W, wsum.W_se, blocks=bl, n_boot=cfg["n_boot"],
                       seed=np.random.SeedSequence(seed, spawn_key=(11,)))
    fit32 = beverloo_fit(wsum.D, wsum.W, wsum.W_se, a_fixed=1.5, blocks=bl, n_boot=cfg["n_boot"],
                         seed=np.random.SeedSequence(seed, spawn_key=(12,)))
    wsum = wsum.assign(fit_free=fit(wsum.D), fit_a32=fit32(wsum.D))
    silo = silo_size_data(seed=seed, D=cfg["silo_D"], widths=cfg["widths"], heights=cfg["heights"],
                          base_width=cfg["silo_base_width"], base_height=cfg["silo_base_height"],
                          replicates=cfg["silo_replicates"], duration=cfg["silo_duration"],
                          transient=cfg["transient"], keys={k: v for k, v in cfg["flow_keys"].items()
                                                            if k not in ("width", "fill_height")},
                          workers=workers, progress=progress.sub(0.3, 0.4))
    walls["flow"] = time.perf_counter() - t0
    cpus["flow"] = cpu_now() - cpu0 - sum(cpus.values())
    fit_tab = pd.DataFrame([dict(fit="free a" if f.a_fixed is None else "a = 3/2", parameter=p,
                                 estimate=getattr(f, p), se=f.se.get(p, 0.0),
                                 ci_lo=f.ci[p][0] if f.ci and p in f.ci else math.nan,
                                 ci_hi=f.ci[p][1] if f.ci and p in f.ci else math.nan,
                                 chi2=f.chi2, dof=f.dof, p_value=f.p_value, rms=f.rms)
                            for f in (fit, fit32) for p in ("C", "k", "a")])
    for name, df in (("hopper_flow_runs.csv", runs), ("hopper_beverloo.csv", wsum),
                     ("hopper_beverloo_fit.csv", fit_tab), ("hopper_silo_size.csv", silo)):
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_beverloo(wsum, fit, fit32, out / "hopper_beverloo.png")
    files.append("hopper_beverloo.png")

    # 2. clogging ------------------------------------------------------------------------------
    t0 = time.perf_counter()
    mu = float(cfg["friction"])
    ccases = [dict(orifice_width=float(D), effects=FLOW_EFFECTS) for D in cfg["clog_D"]]
    fcases = [dict(orifice_width=float(D), friction=mu, effects=FRICTION_EFFECTS) for D in cfg["friction_D"]]
    sizes, lapses, crun, ctimes, choices = clogging_data(seed=seed, cases=ccases, replicates=cfg["clog_replicates"],
                                        duration=cfg["clog_duration"], transient=cfg["transient"],
                                        keys=cfg["clog_keys"], workers=workers, progress=progress.sub(0.4, 0.65))
    fsizes, flapses, frun, ftimes, fchoices = clogging_data(seed=seed, cases=fcases,
                                          replicates=cfg["friction_replicates"], duration=cfg["friction_duration"],
                                          transient=cfg["transient"], keys=cfg["clog_keys"], workers=workers,
                                          progress=progress.sub(0.65, 0.8), group=5)
    walls["clogging"] = time.perf_counter() - t0
    cpus["clogging"] = cpu_now() - cpu0 - sum(cpus.values())
    sizes = pd.concat([sizes, fsizes], ignore_index=True)
    crun = pd.concat([crun, frun], ignore_index=True)
    lapses.update(flapses)
    ctimes = {**ctimes, **ftimes}
    choices = pd.concat([choices, fchoices], ignore_index=True)
    sens = t_clog_sensitivity(ctimes, choices, t_start=cfg["transient"])
    avt = with_sensitivity(avalanche_table(sizes), sens)
    # the same sizes split at the protocol's stop detector, for the sensitivity of the D* fits
    psizes = pd.concat([pd.DataFrame({"friction": k[0], "D": k[1], "run": i, "size": run_avalanches(
        t, t_clog=tc, t_start=cfg["transient"], t_end=te)}) for k, v in ctimes.items() for i, (t, tc, te) in enumerate(v)],
        ignore_index=True)
    avt_p = avalanche_table(psizes)
    mean_fits_p = {}
    for m, g in avt_p.groupby("friction"):
        g = g[(g.n_avalanches >= 5) & np.isfinite(g.se_log) & (g.se_log > 0)]
        if len(g) >= 2:
            mean_fits_p[m] = mean_size_fit(g.D, g.mean_size, g.se_log)
    mean_fits = {}
    for m, g in avt.groupby("friction"):
        g = g[(g.n_avalanches >= 5) & np.isfinite(g.se_log) & (g.se_log > 0)]
        if len(g) >= 2:
            mean_fits[m] = mean_size_fit(g.D, g.mean_size, g.se_log)
    dstar = {m: clogging_width(f, S_STAR) for m, f in mean_fits.items()}
    # exponential law at the main clogging D (frictionless), full range and tail s >= 3
    main = sizes[(sizes.friction == 0.0) & (sizes.D == cfg["clog_main_D"])]["size"].to_numpy()
    main_p = psizes[(psizes.friction == 0.0) & (psizes.D == cfg["clog_main_D"])]["size"].to_numpy()
    ch_main = choices[(choices.friction == 0.0) & (choices.D == cfg["clog_main_D"])]
    tc_main = float(ch_main.t_clog.iloc[0]) if len(ch_main) else math.nan
    tc_prot = float(ch_main.protocol_t_clog.iloc[0]) if len(ch_main) else math.nan
    gof_rows, lrt_rows, hist = [], [], []
    for s_min, rule, arr in ((1, "chosen", main), (3, "chosen", main), (1, "protocol", main_p)):
        try:
            g = exponential_gof(arr, s_min=s_min, n_resamples=cfg["n_resamples"],
                                seed=np.random.SeedSequence(seed, spawn_key=(21, s_min)))
        except ValueError:
            continue
        gof_rows.append(dict(D=cfg["clog_main_D"], t_clog_rule=rule,
                             t_clog=tc_main if rule == "chosen" else tc_prot, s_min=s_min, n=g.n, mean=g.mean,
                             ci_lo=g.ci[0], ci_hi=g.ci[1], lam=g.lam, ks=g.statistic, p_value=g.p_value))
        if rule == "protocol":
            continue
        if s_min == 1:
            hist.append(size_histogram(f"D = {cfg['clog_main_D']:g}, mu = 0", main, g))
        for alt in ("power_law", "lognormal", "stretched_exponential"):
            try:
                r = exponential_vs(main, alt, s_min=s_min)
            except ValueError:
                continue
            lrt_rows.append(dict(D=cfg["clog_main_D"], s_min=s_min, n=r.n, alternative=alt,
                                 log_likelihood_ratio=r.log_likelihood_ratio, p_value=r.p_value,
                                 favoured=r.favoured()))
    gof = pd.DataFrame(gof_rows)
    lrt = pd.DataFrame(lrt_rows)
    # exponential fits of the other D's for the histogram panel (one more case)
    lap_cases = {f"D = {cfg['clog_main_D']:g}, mu = 0": lapses.get((0.0, float(cfg["clog_main_D"])), np.zeros(0)),
                 f"D = {cfg['flow_lapse_D']:g}, mu = 0 (flowing, W(D) runs)": flow_lapses.get(float(cfg["flow_lapse_D"]),
                                                                                         np.zeros(0))}
    if cfg["friction_D"]:
        lap_cases[f"D = {cfg['friction_D'][0]:g}, mu = {mu:g}"] = lapses.get((mu, float(cfg["friction_D"][0])),
                                                                             np.zeros(0))
    lap = lapse_table(lap_cases, min_tail=20, t_clog={next(iter(lap_cases)): tc_main})
    ccdf = pd.concat([ccdf_table(k, v) for k, v in lap_cases.items()], ignore_index=True)
    hist = pd.concat(hist, ignore_index=True) if hist else pd.DataFrame(
        columns=["case", "size", "count", "expected", "band_lo", "band_hi"])
    scan_vals = sorted(set(cfg["t_clog_scan"]) | ({tc_main} if math.isfinite(tc_main) else set()))
    tcl = t_clog_table(ctimes.get((0.0, float(cfg["clog_main_D"])), []), scan_vals, t_start=cfg["transient"])
    tcl = tcl.assign(chosen=np.isclose(tcl.t_clog, tc_main))
    dstar_p = {m: clogging_width(f, S_STAR) for m, f in mean_fits_p.items()}
    mf_tab = pd.DataFrame([dict(t_clog_rule=rule, friction=m, b=f.b, c=f.c, se_c=f.se_c, ci_c_lo=f.ci_c[0],
                                ci_c_hi=f.ci_c[1], chi2=f.chi2, dof=f.dof, p_value=f.p_value, D_star=ds[m][0],
                                D_star_lo=ds[m][1][0], D_star_hi=ds[m][1][1])
                           for rule, fits, ds in (("chosen", mean_fits, dstar), ("protocol", mean_fits_p, dstar_p))
                           for m, f in fits.items()])
    for name, df in (("hopper_clog_runs.csv", crun), ("hopper_avalanches.csv", sizes),
                     ("hopper_mean_size.csv", avt), ("hopper_mean_size_fit.csv", mf_tab),
                     ("hopper_exponential_gof.csv", gof), ("hopper_exponential_lrt.csv", lrt),
                     ("hopper_size_hist.csv", hist), ("hopper_lapse_tail.csv", lap), ("hopper_lapse_ccdf.csv", ccdf),
                     ("hopper_t_clog_scan.csv", tcl), ("hopper_t_clog_choice.csv", choices),
                     ("hopper_t_clog_sensitivity.csv", sens)):
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_clogging(hist, avt, mean_fits, ccdf, lap, out / "hopper_clogging.png", s_star=S_STAR)
    files.append("hopper_clogging.png")

    # 3. accuracy versus cost ------------------------------------------------------------------
    t0 = time.perf_counter()
    acc = accuracy_data(seed=seed, reference=cfg["acc_reference"], default=DEFAULT_SOLVER,
                        variations=cfg["acc_variations"], D_flow=cfg["acc_D_flow"], D_clog=cfg["acc_D_clog"],
                        replicates_flow=cfg["acc_replicates_flow"], replicates_clog=cfg["acc_replicates_clog"],
                        duration_flow=cfg["acc_duration_flow"], duration_clog=cfg["acc_duration_clog"],
                        transient=cfg["transient"], keys=cfg["acc_keys"], clog_keys=cfg["clog_keys"],
                        workers=workers, progress=progress.sub(0.8, 0.98))
    walls["accuracy"] = time.perf_counter() - t0
    cpus["accuracy"] = cpu_now() - cpu0 - sum(cpus.values())
    acc.to_csv(out / "hopper_accuracy.csv", index=False)
    draw_accuracy(acc, out / "hopper_accuracy.png")
    files += ["hopper_accuracy.csv", "hopper_accuracy.png"]
    wall = time.perf_counter() - t_all
    walls["cpu_s"] = cpu_now() - cpu0
    progress(1.0, "hopper study done")

    walls.update({f"cpu_{k}_s": v for k, v in cpus.items()})
    other = "full" if scale != "full" else "quick"
    other_scale = (other, (scale_work(cfg), scale_work(SCALES[other])) if other in SCALES else None)
    md, summary = hopper_markdown(cfg=cfg, scale=scale, other_scale=other_scale, seed=seed, wall=wall, walls=walls,
                                  wsum=wsum, fit=fit, fit32=fit32, fit_tab=fit_tab, silo=silo, avt=avt,
                                  mean_fits=mean_fits, dstar=dstar, gof=gof, lrt=lrt, lap=lap, crun=crun, acc=acc,
                                  mu=mu, runs=runs, tcl=tcl, choices=choices, dstar_p=dstar_p)
    return ReportSection(title="Granular hopper (pymunk)", markdown=md, key="hopper", summary=summary, files=files)


