"""The shipped real pedestrian bottleneck experiments: their files, measurement lines and rooms.

Trajectory files (PeTrack / JPSreport text: ``id frame x y z``, ``#`` comments, the frame rate in
a ``framerate`` header line) are read into a DataFrame; the passage of each person through a
measurement line gives one escape event, as PedPy's ``compute_crossing_frames`` defines it: a
movement from frame ``f-1`` to frame ``f`` that crosses the line counts at frame ``f``; a
movement that ends on the line does not cross it, one that starts on it does. Only the first
passage of each person counts (as in PedPy's ``compute_n_t``).

The shipped data (``comparison/data/pedestrian_bottleneck/``, see its README for sources,
licence and the experiment DOIs to cite) are registered in :data:`DATASETS` with the
measurement lines of PedPy's user guide, the bottleneck widths and the waiting areas (the
domain that cuts the shells). :func:`comparison.records.record.from_dataset` makes one a
Record (its geometry, escape events and units); shell occupancies and transitions come from the
shared extraction :mod:`discrete.extraction`, the same code the simulators use.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, TIME
from discrete.extraction import exit_crossings

__all__ = ["Dataset", "DATASETS", "dataset", "data_path", "load_trajectories", "crossing_times", "flow_summary"]


@dataclass(frozen=True)
class Dataset:
    """A shipped experiment: file, measurement line (two points, metres; the exit line of its
    Record), bottleneck width, a description and the waiting area (polygon, metres) that bounds
    the shells."""

    file: str
    line: tuple[tuple[float, float], tuple[float, float]]
    width_m: float
    description: str
    domain: tuple[tuple[float, float], ...] | None = None


DATASETS: dict[str, Dataset] = {
    "wuppertal2018_040_c_56_h-": Dataset(
        "wuppertal2018_040_c_56_h-.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)",
        ((-2.8, 0.0), (2.8, 0.0), (2.8, 7.0), (-2.8, 7.0))),
    "wuppertal2018_030_c_56_h0": Dataset(
        "wuppertal2018_030_c_56_h0.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)",
        ((-2.8, 0.0), (2.8, 0.0), (2.8, 7.0), (-2.8, 7.0))),
    "ao_300": Dataset(
        "ao_300_traj.txt", ((-0.60, 0.0), (2.40, 0.0)), 3.0,
        "2009 AO_300 wide bottleneck, 3.0 m (Liao et al., doi:10.1016/j.trpro.2014.09.005)",
        ((-2.25, -8.5), (4.0, -8.5), (4.0, -0.53), (-2.25, -0.53))),
}


def data_path(name: str) -> Path:
    """Path of a shipped trajectory file."""
    return Path(str(resources.files("comparison") / "data" / "pedestrian_bottleneck" / dataset(name).file))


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


def crossing_times(traj: pd.DataFrame, line: tuple[tuple[float, float], tuple[float, float]]) -> pd.DataFrame:
    """First passage of each person through ``line``: columns ``particle``, ``frame``, ``t``
    (:func:`discrete.extraction.exit_crossings`, PedPy's crossing rule)."""
    return exit_crossings(traj, line)


def flow_summary(event_times: np.ndarray) -> dict[str, float]:
    """Crossings, flow J = (N-1)/(t_last - t_first) and median/max time gap of passage times."""
    t = np.sort(np.asarray(event_times, dtype=float))
    if t.size < 2:
        raise ValueError(f"event_times: need at least 2 passages, got {t.size}")
    gaps = np.diff(t)
    return {"n": int(t.size), "flow": float((t.size - 1) / (t[-1] - t[0])),
            "gap_median": float(np.median(gaps)), "gap_max": float(gaps.max())}


def dataset(name: str) -> Dataset:
    """The registered :class:`Dataset` of a shipped experiment (one line naming the allowed names)."""
    ds = DATASETS.get(name)
    if ds is None:
        raise ValueError(f"dataset {name!r}: unknown; allowed: one of {', '.join(DATASETS)}")
    return ds
