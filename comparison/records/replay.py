"""The shipped experiments' rooms as simulation scenes: replay a recorded bottleneck run.

A replay puts every recorded person where and when the recording first sees them, in the
experiment's own walls, and measures the simulated passages on the data's measurement line by
the data's crossing rule, so simulated and measured N(t) are the same quantity (issue 18). Used
by the evacuation study, its fits, the capacity study and the replay scenes
(``scenes/wuppertal_040.toml``, ``wuppertal_030.toml``, ``ao_300.toml``; social-force key
``crowd.replay``).

Units: metres, seconds. ``ExperimentSetup`` documents its fields.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, TIME

__all__ = ["Segment", "ExperimentSetup", "EXP_DIAMETERS", "EXP_DESIRED_SPEED", "REPLAYS", "experiment_setup",
           "experiment_task", "experiment_radii", "measured_passages", "passages", "push_from_walls", "entry_gaps", "capacity",
           "nt_distance", "record_metrics", "CAP_Q", "NT_DT", "CROWD_EFFECTS", "crowd_radii", "crowd_starts",
           "crowd_task", "segment_rows"]

from comparison.records.replay_names import REPLAYS  # noqa: E402  (replay scene name -> shipped experiment)


Segment = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class ExperimentSetup:
    """A recorded bottleneck experiment as a simulation scene.

    name : key of :data:`comparison.records.datasets.DATASETS`; width_m : bottleneck width.
    walls : wall segments (m); geometry_xml : the JuPedSim geometry file when there is one.
    measure_line : the measurement line of the data (PedPy's user guide); the same line and the
        same crossing rule (:func:`comparison.records.datasets.crossing_times`) are applied to the
        simulated trajectories. exit_line : where the model removes people (the end of the
        bottleneck, downstream of the measurement line).
    ids, start_xy (N, 2), entry_t (N,) : each person where and when the recording first sees
        them. entry_nn (N,) : distance to the nearest recorded person in that frame (m). fps : frame rate of the recording (the simulation records at the same rate).
    exp_times : measured crossing times (s) of ``measure_line``; duration : simulated time (s).
    exp_passers : indices (into ``ids``) of the people who crossed ``measure_line`` in the recording.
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
    exp_passers: np.ndarray | None = None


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
    from comparison.records.datasets import DATASETS, crossing_times, data_path, load_trajectories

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
    entry_nn = entry_gaps(tr, first)
    cr = crossing_times(tr, ds.line)
    exp_t = cr[TIME].to_numpy(float)
    passers = np.flatnonzero(np.isin(first.index.to_numpy(), cr[PARTICLE].to_numpy()))
    return ExperimentSetup(name=name, width_m=ds.width_m, walls=tuple(walls), geometry_xml=xml,
                           measure_line=ds.line, exit_line=exit_line, ids=first.index.to_numpy(np.int64),
                           start_xy=xy, entry_t=t_in, entry_nn=entry_nn, fps=fps,
                           exp_times=exp_t, exp_passers=passers,
                           duration=float(tr[TIME].max()) + tail_s)


def entry_gaps(tr: pd.DataFrame, first: pd.DataFrame) -> np.ndarray:
    """Distance of each person, in the frame the recording first sees them (``first``: each person's
    first row, indexed by particle), to the nearest other recorded person in ``tr`` (inf if alone)."""
    from scipy.spatial import cKDTree

    out = np.full(len(first), np.inf)
    pos = {f: g for f, g in tr[tr["frame"].isin(set(first["frame"]))].groupby("frame")}
    ids = first.index.to_numpy()
    for f, idx in pd.Series(np.arange(len(first)), index=first["frame"].to_numpy()).groupby(level=0):
        g = pos[f]
        if len(g) < 2:
            continue
        tree = cKDTree(g[["x", "y"]].to_numpy(float))
        d, _ = tree.query(first.loc[ids[idx.to_numpy()], ["x", "y"]].to_numpy(float), k=2)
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


def passages(trajectories: pd.DataFrame, setup: ExperimentSetup) -> pd.DataFrame:
    """Crossings of the data's measurement line by simulated ``trajectories`` (particle, t, x, y,
    sampled at the data's fps), by the data's rule (:func:`comparison.records.datasets.crossing_times`):
    columns ``particle``, ``frame``, ``t``, sorted by time."""
    from comparison.records.datasets import crossing_times

    tr = trajectories.sort_values([PARTICLE, TIME], kind="stable").reset_index(drop=True)
    tr["frame"] = np.rint(tr[TIME].to_numpy() * setup.fps).astype(np.int64)
    return crossing_times(tr, setup.measure_line).sort_values(TIME, kind="stable").reset_index(drop=True)


def measured_passages(result: dict, setup: ExperimentSetup) -> np.ndarray:
    """Simulated crossing times of the data's measurement line (:func:`passages` of
    ``result["trajectories"]``)."""
    return passages(result["trajectories"], setup)[TIME].to_numpy(float)


# --------------------------------------------------------------------------------------------
# Measures of a simulated passage record against the measured one (issue 18)
# --------------------------------------------------------------------------------------------

#: Passage quantiles between which the capacity is measured.
CAP_Q = (0.2, 0.8)
#: Time grid step of the N(t) distance (s).
NT_DT = 0.1


def capacity(times, q: tuple[float, float] = CAP_Q) -> float:
    """Flow (1/s) between the ``q[0]`` and ``q[1]`` passages: (n_hi - n_lo)/(t_hi - t_lo), with
    n = round(q N) - 1 the passage index (NaN for fewer than 5 passages)."""
    t = np.sort(np.asarray(times, float))
    if t.size < 5:
        return float("nan")
    lo, hi = (max(0, int(round(x * t.size)) - 1) for x in q)
    return float((hi - lo) / (t[hi] - t[lo])) if t[hi] > t[lo] else float("nan")


def nt_distance(sim, exp, *, dt: float = NT_DT) -> float:
    """Mean over t of |N_sim(t) - N_exp(t)| (persons), t on a ``dt`` grid from 0 to the later of
    the two records' last passage (a run that passes fewer people counts its shortfall to the end)."""
    s, e = np.sort(np.asarray(sim, float)), np.sort(np.asarray(exp, float))
    t_end = max(s[-1] if s.size else 0.0, e[-1] if e.size else 0.0)
    grid = np.arange(0.0, t_end + dt, dt)
    ns = np.searchsorted(s, grid, side="right")
    ne = np.searchsorted(e, grid, side="right")
    return float(np.mean(np.abs(ns - ne)))


def record_metrics(sim, exp, *, n_people: int, sim_ids=None, exp_ids=None) -> dict:
    """Measures of one simulated record against the measured one (see the module docstring).
    With the passers' ids of both records (``sim_ids``, ``exp_ids``, the same numbering),
    ``n_missing`` counts the people who passed in the recording and not in the simulation."""
    c_s, c_e = capacity(sim), capacity(exp)
    if len(sim) < 5 <= n_people:
        c_s = 0.0  # a crowd that clogged (fewer than five passages) has no capacity, not an unknown one
    mad = nt_distance(sim, exp)
    out = dict(n_sim=int(len(sim)), n_exp=int(len(exp)), capacity_sim=c_s, capacity_exp=c_e,
               cap_err=c_s / c_e - 1.0 if c_e > 0 else float("nan"), nt_mad=mad, nt_rel=mad / n_people)
    if sim_ids is not None and exp_ids is not None:
        out["n_missing"] = int(np.sum(~np.isin(np.asarray(exp_ids), np.asarray(sim_ids))))
    return out


# --------------------------------------------------------------------------------------------
# The crowd of issue 27: published bodies, separated starts, geodesic routes
# --------------------------------------------------------------------------------------------

#: Effects of the crowd's replays: the paper's forces, the anisotropy (Helbing & Molnar 1995) and
#: the geodesic desired direction (:mod:`discrete.routing`).
CROWD_EFFECTS = ("repulsion", "body_force", "friction", "walls", "anisotropy", "geodesic")
#: Gap (m) left between bodies and walls when a start configuration is separated.
START_GAP = 0.002


def segment_rows(walls) -> np.ndarray:
    """Wall segments ``((x1, y1), (x2, y2))`` (or rows) as a float array (M, 4)."""
    return np.asarray(walls, float).reshape(-1, 4)


def crowd_radii(n: int, *, seed: int, exit_width: float) -> np.ndarray:
    """Body radii (m) of ``n`` people: the published shoulder breadths
    (:func:`discrete.social_force.shoulder_diameters`), at most ``exit_width``, drawn from the
    run's seed. Reads no recording, so a held-out room lends nothing to its own prediction."""
    from discrete.social_force import shoulder_diameters

    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(99,)))
    return 0.5 * shoulder_diameters(int(n), rng, max_diameter=float(exit_width))


def crowd_starts(entry_t, start_xy, radii, walls, *, gap: float = START_GAP) -> np.ndarray:
    """Start positions (N, 2): the people present at t = 0 moved apart until no two bodies and no
    body and wall overlap (:func:`discrete.geometry.separate_bodies`: recorded heads stand closer
    than two published bodies); the later entrants moved off the walls only (each waits until its
    spot is free when it is due)."""
    from discrete.geometry import separate_bodies

    t = np.asarray(entry_t, float)
    xy = np.array(start_xy, float, copy=True)
    r = np.asarray(radii, float)
    w = segment_rows(walls)
    first = t <= 0
    if first.any():
        xy[first] = separate_bodies(xy[first], r[first], w, gap=gap)
    late = np.flatnonzero(~first)
    if late.size:
        xy[late] = separate_bodies(xy[late], r[late], w, gap=gap, pairs=False)
    return xy


def crowd_task(setup: ExperimentSetup, *, seed: int, params: dict | None = None,
               effects=CROWD_EFFECTS) -> dict:
    """Keywords of :func:`discrete.social_force.run` (plus ``_sample_fps``) for one run of the
    issue-27 crowd in ``setup``: published shoulder breadths (:func:`crowd_radii`), starts separated
    (:func:`crowd_starts`), ``effects`` (default :data:`CROWD_EFFECTS`). ``params`` set the
    model's parameters (A, B, tau, desired_speed, ...)."""
    (x1, y1), (x2, y2) = setup.exit_line
    rad = crowd_radii(setup.ids.size, seed=seed, exit_width=float(np.hypot(x2 - x1, y2 - y1)))
    xy = crowd_starts(setup.entry_t, setup.start_xy, rad, setup.walls)
    kw = dict(n_pedestrians=None, door_width=None, desired_speed=EXP_DESIRED_SPEED, duration=setup.duration,
              seed=int(seed), starts=np.column_stack([setup.entry_t, xy]), radii=rad,
              walls=segment_rows(setup.walls), door=setup.exit_line, outward=_outward(setup), shells=False,
              effects=list(effects), _sample_fps=setup.fps)
    p = dict(params or {})
    if "effects" in p:
        kw["effects"] = list(p.pop("effects"))
    kw.update(p)
    return kw
