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
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats as sstats

from comparison.columns import PARTICLE, RUN, TIME
from comparison.studies._tasks import cores, map_tasks
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table

__all__ = ["SCALES", "FITTED", "task_seed", "run_tasks", "evacuation_table", "seed_summary",
           "minimum_verdict", "intermittency", "ExperimentSetup", "experiment_setup",
           "flow_of", "n_of_t", "gap_frames", "compare_with_experiment", "fit_objective",
           "reproduce"]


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

    Lapses are taken within each run and pooled; :func:`comparison.stats.tail_exponent` fits the
    power-law tail (t_min by KS); bursts are passages between lapses > ``t_clog`` per run
    (censored first/last bursts dropped, :func:`comparison.avalanches.avalanches_by_run`) with
    the geometric fit :func:`comparison.stats.exponential_gof` (needs >= 2 bursts).

    Returns a dict: ``lapses`` (array), ``tail`` (TailExponent or None if too few lapses),
    ``sizes`` (array of burst sizes), ``bursts`` (GeometricFit or None), ``row`` (scalars for the
    table: n_lapses, mean/median/max lapse, alpha and interval, verdict, n_bursts, mean size and
    interval, gof p).
    """
    from comparison.avalanches import avalanches_by_run, time_lapses
    from comparison.stats import exponential_gof, tail_exponent

    ss = np.random.SeedSequence(int(seed)) if not isinstance(seed, np.random.SeedSequence) else seed
    s_tail, s_gof = ss.spawn(2)
    lapses = np.concatenate([time_lapses(g[TIME].to_numpy()) for _, g in events.groupby(RUN) if len(g) >= 2]
                            or [np.zeros(0)])
    row: dict = {"n_lapses": int(lapses.size), "lapse_mean_s": float(lapses.mean()) if lapses.size else float("nan"),
                 "lapse_median_s": float(np.median(lapses)) if lapses.size else float("nan"),
                 "lapse_max_s": float(lapses.max()) if lapses.size else float("nan")}
    tail = None
    if np.count_nonzero(lapses > 0) >= 2 * min_tail:
        tail = tail_exponent(lapses, min_tail=min_tail, n_bootstrap=n_bootstrap, n_gof=n_gof, seed=s_tail)
        lo_a, hi_a = tail.ci_bootstrap if tail.ci_bootstrap is not None else tail.ci
        row.update(alpha=tail.alpha, alpha_lo=lo_a, alpha_hi=hi_a, t_min_s=tail.t_min, n_tail=tail.n_tail,
                   p_flowing=tail.p_flowing, tail_gof_p=tail.gof_p_value, verdict=tail.verdict)
    else:
        row.update(alpha=float("nan"), alpha_lo=float("nan"), alpha_hi=float("nan"), t_min_s=float("nan"),
                   n_tail=0, p_flowing=float("nan"), tail_gof_p=float("nan"), verdict="too few lapses")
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

Segment = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class ExperimentSetup:
    """A recorded bottleneck experiment as a simulation scene.

    name : key of :data:`comparison.experiments.DATASETS`; width_m : bottleneck width.
    walls : wall segments (m); geometry_xml : the JuPedSim geometry file when there is one.
    measure_line : the measurement line of the data (PedPy's user guide); the same line and the
        same crossing rule (:func:`comparison.experiments.crossing_times`) are applied to the
        simulated trajectories. exit_line : where the model removes people (the end of the
        bottleneck, downstream of the measurement line).
    ids, start_xy (N, 2), entry_t (N,) : each person where and when the recording first sees
        them. entry_nn (N,) : distance to the nearest recorded person in that frame (m). fps : frame rate of the recording (the simulation records at the same rate).
    exp_times : measured crossing times (s) of ``measure_line``; duration : simulated time (s).
    """

    name: str
    width_m: float
    walls: tuple[Segment, ...]
    geometry_xml: str | None
    measure_line: Segment
    exit_line: Segment
    ids: np.ndarray
    start_xy: np.ndarray
    entry_t: np.ndarray
    entry_nn: np.ndarray
    fps: float
    exp_times: np.ndarray
    duration: float


def _wuppertal_walls() -> tuple[Segment, ...]:
    """Wuppertal 2018 entrance (data README): corridor x in [-2.8, 2.8] ending at y = 0, bottleneck
    x in [-0.25, 0.25] from y = 0 to -1.1. The back wall at y = 7 m lies behind the last person
    (y <= 6.1 m at frame 0)."""
    w, b, L, back = 2.8, 0.25, 1.1, 7.0
    return (((-w, back), (w, back)), ((-w, 0.0), (-w, back)), ((w, 0.0), (w, back)),
            ((-w, 0.0), (-b, 0.0)), ((b, 0.0), (w, 0.0)),
            ((-b, 0.0), (-b, -L)), ((b, 0.0), (b, -L)))


def _seg_dist(p: np.ndarray, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points p (N, 2) to segment ab and the unit vector from the nearest point to p."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    s = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    d = p - (a + s[:, None] * ab)
    n = np.linalg.norm(d, axis=1)
    return n, d / np.maximum(n, 1e-12)[:, None]


def push_from_walls(xy: np.ndarray, walls: Sequence[Segment], clearance: float) -> np.ndarray:
    """Move points that lie closer than ``clearance`` to a wall away from it (a few sweeps).

    Recorded head positions come within a few cm of the walls (the AO_300 side entrances); a
    body of radius r there would start inside the wall.
    """
    p = np.array(xy, float, copy=True)
    for _ in range(5):
        moved = False
        for a, b in walls:
            d, n = _seg_dist(p, a, b)
            close = d < clearance
            if close.any():
                p[close] += (clearance - d[close])[:, None] * n[close]
                moved = True
        if not moved:
            break
    return p


def experiment_setup(name: str, *, clearance: float = 0.25, tail_s: float = 20.0,
                     open_sides: bool = True, side_shift: float = 3.0) -> ExperimentSetup:
    """Build the scene of a shipped experiment (``wuppertal2018_040_c_56_h-``,
    ``wuppertal2018_030_c_56_h0`` or ``ao_300``).

    Start positions are the first recorded positions, pushed to ``clearance`` (m) from the walls;
    the simulated time is the recording's length plus ``tail_s``. AO_300 (``open_sides``): the
    waiting area is wider than the camera's view (:func:`_xml_walls`), and the people who walk
    in through its sides after frame 0 (173 of 348, first seen within 0.4 m of a side edge)
    enter ``side_shift`` metres further out and ``side_shift / v0`` earlier, so that they reach
    the edge of the view about when the camera first saw them. Placed at the edge itself they
    would land on the simulated crowd (whose positions differ from the recorded ones); the model
    now holds such an entry back until its spot is free (100-108 of them wait, up to ~40 s), so
    the shift keeps the recorded arrival schedule instead. (Before entries waited and walls
    stopped tunnelling, the overlap forces lost 1-16 people per run through walls.)
    """
    from comparison.experiments import DATASETS, crossing_times, data_path, load_trajectories

    if name not in DATASETS:
        raise ValueError(f"name: {name!r} unknown; allowed: {', '.join(DATASETS)}")
    ds = DATASETS[name]
    tr = load_trajectories(data_path(name))
    fps = float(tr.attrs["fps"])
    first = tr.groupby(PARTICLE, sort=True).first()
    if name.startswith("wuppertal"):
        walls, xml = _wuppertal_walls(), None
        exit_line = ((-0.25, -1.1), (0.25, -1.1))
    else:
        xml = str(data_path(name).with_name("ao_300_geo.xml"))
        walls = _xml_walls(Path(xml), open_sides=open_sides)
        exit_line = ((-0.60, 0.53), (2.40, 0.53))
    xy = first[["x", "y"]].to_numpy(float).copy()
    t_in = first[TIME].to_numpy(float).copy()
    if not name.startswith("wuppertal") and open_sides and side_shift > 0:
        # side entrants start side_shift further out, side_shift / v0 earlier (see _xml_walls)
        late = t_in > 0
        left, right = late & (xy[:, 0] < -2.25 + 0.4), late & (xy[:, 0] > 4.0 - 0.4)
        xy[left, 0] -= side_shift
        xy[right, 0] += side_shift
        t_in = np.where(left | right, np.maximum(t_in - side_shift / EXP_DESIRED_SPEED, 0.0), t_in)
    xy = push_from_walls(xy, walls, clearance)
    entry_nn = _entry_gaps(tr, first)
    exp_t = crossing_times(tr, ds.line)[TIME].to_numpy(float)
    return ExperimentSetup(name=name, width_m=ds.width_m, walls=tuple(walls), geometry_xml=xml,
                           measure_line=ds.line, exit_line=exit_line, ids=first.index.to_numpy(np.int64),
                           start_xy=xy, entry_t=t_in, entry_nn=entry_nn, fps=fps,
                           exp_times=exp_t,
                           duration=float(tr[TIME].max()) + tail_s)


def _entry_gaps(tr: pd.DataFrame, first: pd.DataFrame) -> np.ndarray:
    """Distance of each person, in the frame the recording first sees them, to the nearest other
    recorded person (inf if alone)."""
    from scipy.spatial import cKDTree

    out = np.full(len(first), np.inf)
    pos = {f: g for f, g in tr[tr["frame"].isin(set(first["frame"]))].groupby("frame")}
    ids = first.index.to_numpy()
    for f, idx in pd.Series(np.arange(len(first)), index=first["frame"].to_numpy()).groupby(level=0):
        g = pos[f]
        if len(g) < 2:
            continue
        tree = cKDTree(g[["x", "y"]].to_numpy(float))
        d, j = tree.query(first.loc[ids[idx.to_numpy()], ["x", "y"]].to_numpy(float), k=2)
        out[idx.to_numpy()] = d[:, 1]
    return out


def _xml_walls(path: Path, *, open_sides: bool = True, extend: float = 4.0) -> tuple[Segment, ...]:
    """Wall segments of the AO_300 geometry XML (:func:`discrete.geometry.read_geometry_xml`).

    With ``open_sides`` the waiting area (below the bottleneck) is ``extend`` metres wider on each
    side than the file's polygon (x in [-2.25, 4.0]): those sides are the edges of the camera's
    view, not walls; 200 of the 348 people walk in through them (first seen at x < -2.0 or
    x > 3.7). Kept as walls, the entrants would appear pressed against the crowd at a wall and wait
    there for a free spot (the model no longer lets anybody through a wall; before that fix it lost
    8-13 per run).
    """
    from discrete import geometry

    w = geometry.read_geometry_xml(path).walls
    keep = []
    for x1, y1, x2, y2 in w:
        side = abs(x1 - x2) < 1e-9 and max(y1, y2) <= -0.53 + 1e-9 and abs(x1 - (-2.25) if x1 < 0 else x1 - 4.0) < 1e-9
        if open_sides and side:
            continue
        if open_sides and abs(y1 + 8.5) < 1e-9 and abs(y2 + 8.5) < 1e-9:  # back wall, widened
            x1, x2 = min(x1, x2) - extend, max(x1, x2) + extend
        if open_sides and abs(y1 + 0.53) < 1e-9 and abs(y2 + 0.53) < 1e-9:  # front wall of the waiting area
            lo, hi = min(x1, x2), max(x1, x2)
            lo = lo - extend if lo <= -2.25 + 1e-9 else lo
            hi = hi + extend if hi >= 4.0 - 1e-9 else hi
            x1, x2 = lo, hi
        keep.append(((float(x1), float(y1)), (float(x2), float(y2))))
    if open_sides:  # the wider waiting area's own side walls
        keep += [((-2.25 - extend, -8.5), (-2.25 - extend, -0.53)), ((4.0 + extend, -8.5), (4.0 + extend, -0.53))]
    return tuple(keep)


#: Body diameters (m) for the experiments' rooms. The paper's 0.5-0.7 m do not fit the recorded
#: crowds (median nearest-neighbour distance at frame 0: 0.42-0.44 m; 5 % quantile 0.29-0.31 m)
#: and cannot pass the 0.5 m Wuppertal bottleneck at all (the model refuses a door narrower than
#: every body); 0.30-0.40 m keeps most recorded neighbours apart at the start.
EXP_DIAMETERS = (0.30, 0.40)
#: Desired speed (m/s) in the experiments' rooms: Weidmann's (1993) mean free walking speed.
EXP_DESIRED_SPEED = 1.34


def experiment_task(setup: ExperimentSetup, *, seed: int, params: dict | None = None) -> dict:
    """Keywords of :func:`discrete.social_force.run` (plus ``_sample_fps``) for one run of ``setup``.

    ``params`` override the model's parameters (A, B, tau, desired_speed, ...).
    """
    kw = dict(n_pedestrians=None, door_width=None, desired_speed=EXP_DESIRED_SPEED, duration=setup.duration,
              seed=int(seed), starts=np.column_stack([setup.entry_t, setup.start_xy]),
              walls=[list(w) for w in setup.walls], door=setup.exit_line, outward=_outward(setup),
              shells=False, diameter_min=EXP_DIAMETERS[0], diameter_max=EXP_DIAMETERS[1],
              _sample_fps=setup.fps)
    params = dict(params or {})
    dmin, dmax = params.pop("diameter_min", EXP_DIAMETERS[0]), params.pop("diameter_max", EXP_DIAMETERS[1])
    kw.pop("diameter_min"), kw.pop("diameter_max")
    kw["radii"] = experiment_radii(setup, seed=seed, diameters=(dmin, dmax))
    kw.update(params)
    return kw


def experiment_radii(setup: ExperimentSetup, *, seed: int, diameters=EXP_DIAMETERS) -> np.ndarray:
    """Body radii: uniform in ``diameters``/2, but never larger than half the distance to the
    nearest recorded person at entry minus 5 mm (and at least 0.1 m), so that nobody starts
    deeply overlapping a neighbour (an overlap of several cm starts with a body force of
    several kN that the model turns into speeds of tens of m/s and wall crossings)."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(99,)))
    r = 0.5 * rng.uniform(diameters[0], diameters[1], setup.ids.size)
    return np.clip(np.minimum(r, 0.5 * setup.entry_nn - 0.005), 0.1, None)


def _outward(setup: ExperimentSetup) -> tuple[float, float]:
    """Direction of passage: from the mean start position towards the exit line."""
    (x1, y1), (x2, y2) = setup.exit_line
    t = np.array([x2 - x1, y2 - y1])
    nrm = np.array([-t[1], t[0]]) / np.hypot(*t)
    c = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
    return tuple(float(v) for v in (nrm if np.dot(c - setup.start_xy.mean(axis=0), nrm) > 0 else -nrm))


def measured_passages(result: dict, setup: ExperimentSetup) -> np.ndarray:
    """Simulated crossing times of the data's measurement line, by the data's rule
    (:func:`comparison.experiments.crossing_times` on trajectories sampled at the data's fps)."""
    from comparison.experiments import crossing_times

    tr = result["trajectories"].sort_values([PARTICLE, TIME], kind="stable").reset_index(drop=True)
    tr["frame"] = np.rint(tr[TIME].to_numpy() * setup.fps).astype(np.int64)
    return crossing_times(tr, setup.measure_line)[TIME].to_numpy(float)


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

#: Experiments the fit uses (one per room).
FIT_EXPERIMENTS = ("wuppertal2018_040_c_56_h-", "ao_300")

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
    from comparison.avalanches import t_clog_scan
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
                 f"({int(hi['n_tail'])} lapses in the tail, t_min = {hi['t_min_s']:.2g} s): {hi['verdict']}")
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

Time lapses between consecutive exits (pooled over seeds, within runs), power-law tail by the
continuous MLE with t_min chosen by KS (`comparison.stats.tail_exponent`); alpha <= 2 means a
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
data's rule (`comparison.experiments.crossing_times` on trajectories sampled at the recording's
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
