"""Escape events from real pedestrian bottleneck experiments.

Trajectory files (PeTrack / JPSreport text: ``id frame x y z``, ``#`` comments, the frame rate in
a ``framerate`` header line) are read into a DataFrame; the passage of each person through a
measurement line gives one escape event, as PedPy's ``compute_crossing_frames`` defines it: a
movement from frame ``f-1`` to frame ``f`` that crosses the line counts at frame ``f``; a
movement that ends on the line does not cross it, one that starts on it does. Only the first
passage of each person counts (as in PedPy's ``compute_n_t``).

The shipped data (``comparison/data/pedestrian_bottleneck/``, see its README for sources,
licence and the experiment DOIs to cite) are registered in :data:`DATASETS` with the
measurement lines of PedPy's user guide.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, RUN, TIME

__all__ = ["Dataset", "DATASETS", "data_path", "load_trajectories", "crossing_times", "flow_summary",
           "escape_events"]


@dataclass(frozen=True)
class Dataset:
    """A shipped experiment: file, measurement line (two points, metres) and a description."""

    file: str
    line: tuple[tuple[float, float], tuple[float, float]]
    width_m: float
    description: str


DATASETS: dict[str, Dataset] = {
    "wuppertal2018_040_c_56_h-": Dataset(
        "wuppertal2018_040_c_56_h-.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)"),
    "wuppertal2018_030_c_56_h0": Dataset(
        "wuppertal2018_030_c_56_h0.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)"),
    "ao_300": Dataset(
        "ao_300_traj.txt", ((-0.60, 0.0), (2.40, 0.0)), 3.0,
        "2009 AO_300 wide bottleneck, 3.0 m (Liao et al., doi:10.1016/j.trpro.2014.09.005)"),
}


def data_path(name: str) -> Path:
    """Path of a shipped trajectory file."""
    if name not in DATASETS:
        raise ValueError(f"dataset {name!r}: unknown; allowed: one of {', '.join(DATASETS)}")
    return Path(str(resources.files("comparison") / "data" / "pedestrian_bottleneck" / DATASETS[name].file))


_FPS = re.compile(r"framerate:?\s*([0-9.]+)", re.IGNORECASE)


def load_trajectories(path: str | Path, *, fps: float | None = None) -> pd.DataFrame:
    """Read a trajectory file: columns ``particle``, ``frame``, ``t`` (s), ``x``, ``y`` (m).

    ``fps`` defaults to the ``framerate`` header; a file without one needs ``fps``.
    """
    path = Path(path)
    header_fps = None
    with path.open() as fh:
        for line in fh:
            if not line.startswith("#"):
                if line.strip():
                    break
                continue
            m = _FPS.search(line)
            if m:
                header_fps = float(m.group(1))
    fps = fps if fps is not None else header_fps
    if fps is None or not fps > 0:
        raise ValueError(f"fps: {path} has no framerate header; give fps > 0")
    raw = np.loadtxt(path, comments="#", usecols=(0, 1, 2, 3))
    df = pd.DataFrame({PARTICLE: raw[:, 0].astype(np.int64), "frame": raw[:, 1].astype(np.int64),
                       "x": raw[:, 2], "y": raw[:, 3]})
    df = df.sort_values([PARTICLE, "frame"], kind="stable").reset_index(drop=True)
    df.insert(2, TIME, df["frame"] / fps)
    df.attrs["fps"] = fps
    return df


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def crossing_times(traj: pd.DataFrame, line: tuple[tuple[float, float], tuple[float, float]]) -> pd.DataFrame:
    """First passage of each person through ``line``: columns ``particle``, ``frame``, ``t``.

    Vectorised over all movements; sorted by time.
    """
    (x1, y1), (x2, y2) = line
    if (x1, y1) == (x2, y2):
        raise ValueError("line: the two end points must differ")
    same = traj[PARTICLE].to_numpy()[1:] == traj[PARTICLE].to_numpy()[:-1]
    consecutive = same & (np.diff(traj["frame"].to_numpy()) > 0)
    xs, ys = traj["x"].to_numpy(), traj["y"].to_numpy()
    px, py, qx, qy = xs[:-1], ys[:-1], xs[1:], ys[1:]
    dx, dy = x2 - x1, y2 - y1
    s_start = _cross(dx, dy, px - x1, py - y1)   # side of the movement's start
    s_end = _cross(dx, dy, qx - x1, qy - y1)     # side of its end
    mx, my = qx - px, qy - py
    a_side = _cross(mx, my, x1 - px, y1 - py)    # sides of the line's end points w.r.t. the movement
    b_side = _cross(mx, my, x2 - px, y2 - py)
    crossed = consecutive & (s_end != 0) & (s_start * s_end <= 0) & (a_side * b_side <= 0)
    idx = np.flatnonzero(crossed) + 1  # the crossing counts at the movement's end frame
    ev = traj.iloc[idx][[PARTICLE, "frame", TIME]]
    ev = ev.groupby(PARTICLE, sort=False).head(1)
    return ev.sort_values([TIME, PARTICLE], kind="stable").reset_index(drop=True)


def escape_events(name: str, *, run: int = 0) -> pd.DataFrame:
    """Escape events of a shipped experiment: columns ``run``, ``particle``, ``t`` (s)."""
    ds = DATASETS.get(name)
    if ds is None:
        raise ValueError(f"dataset {name!r}: unknown; allowed: one of {', '.join(DATASETS)}")
    ev = crossing_times(load_trajectories(data_path(name)), ds.line)
    ev.insert(0, RUN, run)
    return ev[[RUN, PARTICLE, TIME]]


def flow_summary(event_times: np.ndarray) -> dict[str, float]:
    """Crossings, flow J = (N-1)/(t_last - t_first) and median/max time gap of passage times."""
    t = np.sort(np.asarray(event_times, dtype=float))
    if t.size < 2:
        raise ValueError(f"event_times: need at least 2 passages, got {t.size}")
    gaps = np.diff(t)
    return {"n": int(t.size), "flow": float((t.size - 1) / (t[-1] - t[0])),
            "gap_median": float(np.median(gaps)), "gap_max": float(gaps.max())}
