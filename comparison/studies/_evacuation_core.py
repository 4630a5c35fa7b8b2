"""Runs, rooms and flows of the evacuation study, shared by the study and its parameter fit.

The data functions of :mod:`comparison.studies.evacuation` (runs on worker processes, the
evacuation table and its verdicts, the experiments' rooms as simulation scenes, measured
passages and flows, the fit objective). They live here so that
:mod:`comparison.studies._evacuation_fit` can use them without importing the study (which
dispatches to the fit's command line): no import circle. The study re-exports every name, so
``comparison.studies.evacuation.<name>`` is unchanged.
"""

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats as sstats

from comparison.columns import PARTICLE, RUN, TIME
from comparison.runs.tasks import map_tasks
from comparison.pipeline.progress import Progress


__all__ = ['EVAC_COLUMNS', 'EXP_DESIRED_SPEED', 'EXP_DIAMETERS', 'ExperimentSetup', 'FINISHED_FRACTION', 'FIT_EXPERIMENTS', 'MinimumVerdict', 'Segment', '_one_run', '_paired_rise', '_plain', '_trajectory_keys', 'compare_with_experiment', 'evacuation_table', 'experiment_radii', 'experiment_setup', 'experiment_task', 'fit_objective', 'flow_censored', 'flow_of', 'gap_frames', 'intermittency', 'measured_passages', 'minimum_verdict', 'n_of_t', 'push_from_walls', 'run_tasks', 'seed_summary', 'task_seed']

#: Experiments the fit uses (one per room).
FIT_EXPERIMENTS = ("wuppertal2018_040_c_56_h-", "ao_300")


# --------------------------------------------------------------------------------------------
# Runs on worker processes
# --------------------------------------------------------------------------------------------

def task_seed(seed: int, *key: int) -> int:
    """Integer seed of the run with spawn key ``key`` under ``seed`` (63-bit)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))
    return int(ss.generate_state(1, np.uint64)[0] >> 1)


def _one_run(task: dict) -> dict:
    """Run :func:`discrete.social_force.run` and reduce the result to picklable arrays.

    ``task`` holds the model's keywords plus the private ``_sample_fps``: record trajectories
    at that rate (the experiment's frame rate) and return them.
    """
    from discrete import social_force as sf

    kw = dict(task)
    fps = kw.pop("_sample_fps", None)
    if fps is not None:
        kw.update(_trajectory_keys(fps))
    t0 = time.perf_counter()
    res = sf.run(**kw)
    wall = time.perf_counter() - t0
    ev = pd.DataFrame(res.events)
    out = dict(particle=ev[PARTICLE].to_numpy(np.int64), t=ev[TIME].to_numpy(float), wall_s=wall,
               diagnostics=_plain(getattr(res, "diagnostics", {}) or {}),
               params=_plain(getattr(res, "params", {}) or {}))
    if fps is not None:
        out["trajectories"] = pd.DataFrame(res.trajectories)[[PARTICLE, TIME, "x", "y"]].copy()
    return out


def _trajectory_keys(fps: float) -> dict:
    """Model keywords that switch on trajectory recording every 1/fps seconds."""
    return {"trajectories": True, "sample_dt": 1.0 / float(fps)}


def _plain(d: dict) -> dict:
    """The JSON-friendly scalars of a dict (diagnostics, params)."""
    out = {}
    for k, v in dict(d).items():
        if isinstance(v, (bool, str, type(None))):
            out[k] = v
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[k] = v.item() if hasattr(v, "item") else v
    return out


def run_tasks(tasks: Sequence[dict], *, workers: int | None = None, progress: Progress | None = None,
              label: str = "social-force runs", runner: Callable[[dict], dict] | None = None) -> list[dict]:
    """Run ``tasks`` (keyword dicts for :func:`discrete.social_force.run`) on ``workers`` processes.

    Returns the reduced results in task order (``particle``, ``t``: exit events; ``wall_s``;
    ``diagnostics``; ``params``; ``trajectories`` when asked for). ``workers=1`` runs in this
    process; ``runner`` replaces the worker function (tests). Ctrl-C cancels pending runs.
    """
    return map_tasks(runner or _one_run, tasks, workers=workers, progress=progress, label=label,
                     start_method="spawn")


# --------------------------------------------------------------------------------------------
# 1. Faster is slower
# --------------------------------------------------------------------------------------------

#: Columns of :func:`evacuation_table`.
EVAC_COLUMNS = ("v0", "member", "seed", "n", "n_exited", "evac_time_s", "censored", "flow_per_s",
                "mean_lapse_s", "wall_s")


def evacuation_table(results: Sequence[dict], keys: Sequence[dict], *, n: int, duration: float) -> pd.DataFrame:
    """One row per run: columns :data:`EVAC_COLUMNS`.

    ``evac_time_s`` is the time of the last exit when all ``n`` left (``censored`` False), else
    ``duration`` (a lower bound, ``censored`` True). ``flow_per_s`` = (N-1)/(t_last - t_first)
    over the exits (as in the experiments), ``mean_lapse_s`` the mean time between passages.
    """
    rows = []
    for res, key in zip(results, keys):
        t = np.sort(np.asarray(res["t"], float))
        done = t.size >= n
        flow = (t.size - 1) / (t[-1] - t[0]) if t.size >= 2 and t[-1] > t[0] else float("nan")
        rows.append({"v0": float(key["v0"]), "member": int(key["member"]), "seed": int(key["seed"]),
                     "n": int(n), "n_exited": int(t.size),
                     "evac_time_s": float(t[-1]) if done else float(duration), "censored": not done,
                     "flow_per_s": float(flow),
                     "mean_lapse_s": float(np.diff(t).mean()) if t.size >= 2 else float("nan"),
                     "wall_s": float(res["wall_s"])})
    return pd.DataFrame(rows, columns=list(EVAC_COLUMNS))


def seed_summary(table: pd.DataFrame, *, level: float = 0.95, value: str = "evac_time_s",
                 by: str = "v0") -> pd.DataFrame:
    """Mean over seeds with a Student-t interval: columns ``by``, ``members``, ``mean``, ``sd``,
    ``ci_lo``, ``ci_hi``, ``censored`` (runs that did not finish), ``flow_mean``, ``flow_sd``.

    With one member the interval is NaN (no spread to estimate).
    """
    rows = []
    for v, g in table.groupby(by, sort=True):
        x = g[value].to_numpy(float)
        m, k = float(x.mean()), x.size
        sd = float(x.std(ddof=1)) if k > 1 else float("nan")
        h = float(sstats.t.ppf(0.5 + level / 2, k - 1) * sd / math.sqrt(k)) if k > 1 else float("nan")
        f = g["flow_per_s"].to_numpy(float)
        rows.append({by: v, "members": k, "mean": m, "sd": sd, "ci_lo": m - h, "ci_hi": m + h,
                     "censored": int(g["censored"].sum()) if "censored" in g else 0,
                     "flow_mean": float(np.nanmean(f)),
                     "flow_sd": float(np.nanstd(f, ddof=1)) if k > 1 else float("nan")})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class MinimumVerdict:
    """Where the mean evacuation time T(v0) is smallest, and whether that is an interior minimum.

    v0_star : grid speed with the smallest mean T; t_star, t_star_ci : its mean and t-interval.
    interior : v0_star is neither end of the grid **and** T rises significantly towards both
        ends: when every speed has the same members (the same seeds, so the same crowds) the
        paired t-intervals of T(end) - T(v0_star) lie above 0, otherwise the interval at v0_star
        lies below the intervals at both ends.
    rises_at_high : the same test towards the largest v0 alone.
    boot_interior : fraction of bootstrap resamples (seeds resampled within each v0) whose
        argmin is interior; boot_v0_range : 2.5 % and 97.5 % quantiles of the resampled argmin.
    ratio_high : T(v_max) / T(v0_star).
    """

    v0_star: float
    t_star: float
    t_star_ci: tuple[float, float]
    interior: bool
    rises_at_high: bool
    boot_interior: float
    boot_v0_range: tuple[float, float]
    ratio_high: float
    text: str


def minimum_verdict(table: pd.DataFrame, *, level: float = 0.95, n_boot: int = 2000, seed=0) -> MinimumVerdict:
    """Verdict on the faster-is-slower minimum from :func:`evacuation_table` rows (>= 3 speeds)."""
    s = seed_summary(table, level=level)
    if len(s) < 3:
        raise ValueError(f"table: need at least 3 desired speeds for a minimum, got {len(s)}")
    v = s["v0"].to_numpy(float)
    m = s["mean"].to_numpy(float)
    lo, hi = s["ci_lo"].to_numpy(float), s["ci_hi"].to_numpy(float)
    j = int(np.argmin(m))
    have_ci = np.all(np.isfinite(lo))
    paired = _paired_rise(table, v, j, level)
    if paired is not None:  # same crowds at every speed: paired differences T(end) - T(v0*)
        (dl, dl_lo, dl_hi), (dh, dh_lo, dh_hi) = paired
        sep_low, sep_high = bool(j > 0 and dl_lo > 0), bool(j < v.size - 1 and dh_lo > 0)
    else:
        sep_low = bool(have_ci and j > 0 and hi[j] < lo[0])
        sep_high = bool(have_ci and j < v.size - 1 and hi[j] < lo[-1])
    interior = 0 < j < v.size - 1 and sep_low and sep_high
    rng = np.random.default_rng(seed)
    groups = [g["evac_time_s"].to_numpy(float) for _, g in table.groupby("v0", sort=True)]
    arg = np.empty(n_boot, dtype=np.int64)
    for b in range(n_boot):  # seeds resampled within each speed
        arg[b] = int(np.argmin([rng.choice(x, x.size).mean() for x in groups]))
    boot_int = float(np.mean((arg > 0) & (arg < v.size - 1)))
    qv = (float(v[int(np.quantile(arg, 0.025, method="lower"))]),
          float(v[int(np.quantile(arg, 0.975, method="higher"))]))
    ratio = float(m[-1] / m[j])
    rise = ""
    if paired is not None:
        rise = (f"; paired rises over the same crowds ({level:.0%} t-intervals): T({v[0]:g}) - T({v[j]:g}) = "
                f"{dl:.1f} s [{dl_lo:.1f}, {dl_hi:.1f}], T({v[-1]:g}) - T({v[j]:g}) = {dh:.1f} s [{dh_lo:.1f}, {dh_hi:.1f}]")
    if interior:
        text = (f"interior minimum: T = {m[j]:.1f} s [{lo[j]:.1f}, {hi[j]:.1f}] at v0 = {v[j]:g} m/s, "
                f"below T({v[0]:g}) = {m[0]:.1f} s [{lo[0]:.1f}, {hi[0]:.1f}] and T({v[-1]:g}) = "
                f"{m[-1]:.1f} s [{lo[-1]:.1f}, {hi[-1]:.1f}]{rise} "
                f"(bootstrap argmin in [{qv[0]:g}, {qv[1]:g}] m/s, interior in {boot_int:.0%})")
    else:
        why = ("the smallest mean is at an end of the grid" if j in (0, v.size - 1)
               else "a rise towards an end is within the seed scatter" if (have_ci or paired is not None)
               else "one seed per speed gives no interval")
        text = (f"no established interior minimum ({why}): smallest mean T = {m[j]:.1f} s at v0 = {v[j]:g} m/s; "
                f"T({v[0]:g}) = {m[0]:.1f} s, T({v[-1]:g}) = {m[-1]:.1f} s{rise} "
                f"(bootstrap argmin interior in {boot_int:.0%})")
    return MinimumVerdict(v0_star=float(v[j]), t_star=float(m[j]), t_star_ci=(float(lo[j]), float(hi[j])),
                          interior=bool(interior), rises_at_high=sep_high, boot_interior=boot_int,
                          boot_v0_range=qv, ratio_high=ratio, text=text)


def _paired_rise(table: pd.DataFrame, v: np.ndarray, j: int, level: float):
    """Paired t-intervals of T(v_first) - T(v_j) and T(v_last) - T(v_j) over the members, when
    every speed has the same members (same seeds, so the same crowd) and at least 2; else None."""
    piv = table.pivot_table(index="member", columns="v0", values="evac_time_s")
    if piv.isna().any().any() or len(piv) < 2 or not (piv.index.size == table.groupby("v0").size()).all():
        return None
    out = []
    for end in (v[0], v[-1]):
        d = (piv[end] - piv[v[j]]).to_numpy(float)
        k = d.size
        h = float(sstats.t.ppf(0.5 + level / 2, k - 1) * d.std(ddof=1) / math.sqrt(k))
        out.append((float(d.mean()), float(d.mean() - h), float(d.mean() + h)))
    return tuple(out)


def intermittency(events: pd.DataFrame, *, t_clog: float, n_bootstrap: int = 0, n_gof: int = 0,
                  n_resamples: int = 499, seed=0, min_tail: int = 10) -> dict:
    """Time lapses and bursts of the runs in ``events`` (columns ``run``, ``particle``, ``t``).

    Lapses are taken within each run and pooled; :func:`comparison.stats.arrests.arrest_tail` fits the
    power-law tail of the arrests (lapses >= ``t_clog``; t_min >= t_clog by KS); bursts are passages
    between lapses > ``t_clog`` per run
    (censored first/last bursts dropped, :func:`comparison.stats.avalanches.avalanches_by_run`) with
    the geometric fit :func:`comparison.stats.exponential_gof` (needs >= 2 bursts).

    Returns a dict: ``lapses`` (array), ``tail`` (ArrestTail or None if too few arrests),
    ``sizes`` (array of burst sizes), ``bursts`` (GeometricFit or None), ``row`` (scalars for the
    table: n_lapses, mean/median/max lapse, alpha and interval, verdict, n_bursts, mean size and
    interval, gof p).
    """
    from comparison.stats.avalanches import avalanches_by_run, time_lapses
    from comparison.stats import arrest_tail, exponential_gof

    ss = np.random.SeedSequence(int(seed)) if not isinstance(seed, np.random.SeedSequence) else seed
    s_tail, s_gof = ss.spawn(2)
    lapses = np.concatenate([time_lapses(g[TIME].to_numpy()) for _, g in events.groupby(RUN) if len(g) >= 2]
                            or [np.zeros(0)])
    row: dict = {"n_lapses": int(lapses.size), "lapse_mean_s": float(lapses.mean()) if lapses.size else float("nan"),
                 "lapse_median_s": float(np.median(lapses)) if lapses.size else float("nan"),
                 "lapse_max_s": float(lapses.max()) if lapses.size else float("nan")}
    tail = None
    n_arrests = int(np.count_nonzero(lapses >= t_clog))
    if n_arrests >= min_tail:
        tail = arrest_tail(lapses, t_clog=t_clog, min_tail=min_tail, n_bootstrap=n_bootstrap, n_gof=n_gof,
                           seed=s_tail, t_clog_values=())
        row.update(alpha=tail.alpha, alpha_lo=tail.ci[0], alpha_hi=tail.ci[1], t_min_s=tail.t_min, n_tail=tail.n_tail,
                   n_arrests=n_arrests, p_flowing=tail.p_flowing, tail_gof_p=tail.gof_p_value, verdict=tail.verdict)
    else:
        row.update(alpha=float("nan"), alpha_lo=float("nan"), alpha_hi=float("nan"), t_min_s=float("nan"),
                   n_tail=0, n_arrests=n_arrests, p_flowing=float("nan"), tail_gof_p=float("nan"),
                   verdict=f"too few arrests ({n_arrests} lapses >= t_clog)")
    av = avalanches_by_run(events, t_clog=t_clog)
    sizes = av["size"].to_numpy(np.int64) if len(av) else np.zeros(0, np.int64)
    fit = None
    row.update(t_clog_s=float(t_clog), n_bursts=int(sizes.size))
    if sizes.size >= 2:
        fit = exponential_gof(sizes, n_resamples=n_resamples, seed=s_gof)
        row.update(burst_mean=fit.mean, burst_lo=fit.ci[0], burst_hi=fit.ci[1], burst_gof_p=fit.p_value)
    else:
        row.update(burst_mean=float("nan"), burst_lo=float("nan"), burst_hi=float("nan"),
                   burst_gof_p=float("nan"))
    return {"lapses": lapses, "tail": tail, "sizes": sizes, "bursts": fit, "row": row}


# --------------------------------------------------------------------------------------------
# 2. The experiments' own rooms
# --------------------------------------------------------------------------------------------

# The rooms as replay scenes live one layer down (comparison.records.replay), where the crowd adapter's
# replay scenes use them too; re-exported here under their old names.
from comparison.records.replay import (EXP_DESIRED_SPEED, EXP_DIAMETERS, ExperimentSetup, Segment,  # noqa: E402,F401
                                       experiment_radii, experiment_setup, experiment_task, measured_passages,
                                       push_from_walls)


def flow_of(times) -> float:
    """Flow J = (N-1)/(t_last - t_first) of passage times (the data README's definition)."""
    t = np.sort(np.asarray(times, float))
    return float((t.size - 1) / (t[-1] - t[0])) if t.size >= 2 and t[-1] > t[0] else float("nan")


#: A run counts as finished when at most this fraction of the people has not passed (a person
#: pushed through a wall, or one stuck at a wall, is not a clog of the bottleneck).
FINISHED_FRACTION = 0.97


def flow_censored(times, *, n: int, t_end: float, finished: float = FINISHED_FRACTION) -> float:
    """Flow that a clog cannot hide: (N_pass - 1)/(t_last - t_first) when the run finished (at
    least ``finished * n`` of the ``n`` people passed), else (N_pass - 1)/(t_end - t_first) (the
    run ended at ``t_end`` with people still waiting to pass).

    Equal to :func:`flow_of` for a run that finished; a run that clogged for good after a few
    passages gets the low flow it had over the whole run, not the flow of the few.
    """
    t = np.sort(np.asarray(times, float))
    if t.size < 2:
        return 0.0
    last = t[-1] if t.size >= math.ceil(finished * n - 1e-9) else max(float(t_end), t[-1])
    return float((t.size - 1) / (last - t[0])) if last > t[0] else float("nan")


def n_of_t(times, grid) -> np.ndarray:
    """Cumulative passages N(t) on ``grid`` (passages at t' <= t)."""
    return np.searchsorted(np.sort(np.asarray(times, float)), np.asarray(grid, float), side="right")


def gap_frames(times, fps: float) -> np.ndarray:
    """Time gaps between consecutive passages in whole frames (passage times lie on frames)."""
    f = np.rint(np.sort(np.asarray(times, float)) * fps).astype(np.int64)
    return np.diff(f)


def compare_with_experiment(sim_runs: Sequence[np.ndarray], exp_times, *, fps: float, width: float,
                            seed=0, n_resamples: int = 1999, level: float = 0.95) -> dict:
    """Simulated passages (one array per run) against the measured ones.

    Returns scalars: ``J_exp``, ``J_sim`` (mean over runs), ``J_sim_sd``, ``Js_exp``, ``Js_sim``
    (specific flows J / width, 1/(m s)), ``flow_rel_err`` = J_sim / J_exp - 1, ``J_half_exp``,
    ``J_half_sim`` (the flow over the first half of each record's passages: the bottleneck's
    capacity while the crowd in front of it is dense, before the supply runs out), ``n_exp``,
    ``n_sim`` (mean passages), the time-gap comparison of :func:`comparison.stats.two_sample`
    on gaps in frames (runs pooled, zero gaps kept: ``s_min=0``): ``gap_ratio`` = mean gap sim /
    exp with ``gap_ratio_lo/hi``, ``gap_mean_p`` (geometric LRT), ``gap_shape_p`` (Cramer-von
    Mises permutation p), and ``nt_max_dev`` = max over t of |N_sim(t) - N_exp(t)| (first run).
    """
    from comparison.stats import two_sample

    exp_t = np.sort(np.asarray(exp_times, float))
    flows = np.array([flow_of(t) for t in sim_runs])
    j_exp = flow_of(exp_t)
    gs = np.concatenate([gap_frames(t, fps) for t in sim_runs if len(t) >= 2] or [np.zeros(0, np.int64)])
    ge = gap_frames(exp_t, fps)
    row = {"n_exp": int(exp_t.size), "n_sim": float(np.mean([len(t) for t in sim_runs])),
           "J_exp": j_exp, "J_sim": float(np.nanmean(flows)),
           "J_sim_sd": float(np.nanstd(flows, ddof=1)) if flows.size > 1 else float("nan"),
           "Js_exp": j_exp / width, "Js_sim": float(np.nanmean(flows)) / width,
           "flow_rel_err": float(np.nanmean(flows)) / j_exp - 1.0,
           "J_half_exp": flow_of(exp_t[: exp_t.size // 2]),
           "J_half_sim": float(np.nanmean([flow_of(np.sort(np.asarray(t, float))[: len(t) // 2]) for t in sim_runs]))}
    if gs.size >= 2 and ge.size >= 2:
        ts = two_sample(gs, ge, s_min=0, seed=seed, n_resamples=n_resamples, confidence_level=level)
        row.update(gap_ratio=ts.ratio, gap_ratio_lo=ts.ratio_ci[0], gap_ratio_hi=ts.ratio_ci[1],
                   gap_mean_p=ts.p_value, gap_shape_p=ts.shape_p_value)
    else:
        row.update(gap_ratio=float("nan"), gap_ratio_lo=float("nan"), gap_ratio_hi=float("nan"),
                   gap_mean_p=float("nan"), gap_shape_p=float("nan"))
    if len(sim_runs) and len(sim_runs[0]):
        grid = np.union1d(exp_t, np.sort(np.asarray(sim_runs[0], float)))
        row["nt_max_dev"] = int(np.max(np.abs(n_of_t(sim_runs[0], grid) - n_of_t(exp_t, grid))))
    else:
        row["nt_max_dev"] = int(exp_t.size)
    return row


def fit_objective(flows_sim: dict[str, float], flows_exp: dict[str, float]) -> float:
    """Sum over experiments of the squared relative flow error ((J_sim - J_exp) / J_exp)^2."""
    return float(sum(((flows_sim[k] - flows_exp[k]) / flows_exp[k]) ** 2 for k in flows_exp))
