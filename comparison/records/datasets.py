"""Escape events from real pedestrian bottleneck experiments.

Trajectory files (PeTrack / JPSreport text: ``id frame x y z``, ``#`` comments, the frame rate in
a ``framerate`` header line) are read into a DataFrame; the passage of each person through a
measurement line gives one escape event, as PedPy's ``compute_crossing_frames`` defines it: a
movement from frame ``f-1`` to frame ``f`` that crosses the line counts at frame ``f``; a
movement that ends on the line does not cross it, one that starts on it does. Only the first
passage of each person counts (as in PedPy's ``compute_n_t``).

The shipped data (``comparison/data/pedestrian_bottleneck/``, see its README for sources,
licence and the experiment DOIs to cite) are registered in :data:`DATASETS` with the
measurement lines of PedPy's user guide, and the shells in front of each bottleneck (the
entrance of the bottleneck is the exit of the paper's half-annuli; the waiting area is the
domain that cuts them). Escape events, shell occupancies and transitions come from the shared
extraction :mod:`discrete.extraction`, the same code the simulators use.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, RUN, TIME
from discrete.extraction import ShellGeometry, exit_crossings, shell_occupancies, shell_transitions

__all__ = ["Dataset", "DATASETS", "data_path", "load_trajectories", "crossing_times", "flow_summary",
           "escape_events", "shell_geometry", "shells", "transitions"]


@dataclass(frozen=True)
class Dataset:
    """A shipped experiment: file, measurement line (two points, metres), bottleneck width, a
    description, and the shells' exit: the centre and inward direction of the bottleneck
    entrance and the waiting area (polygon, metres) that bounds the shells."""

    file: str
    line: tuple[tuple[float, float], tuple[float, float]]
    width_m: float
    description: str
    exit_center: tuple[float, float] = (0.0, 0.0)
    inward: tuple[float, float] = (0.0, -1.0)
    domain: tuple[tuple[float, float], ...] | None = None


DATASETS: dict[str, Dataset] = {
    "wuppertal2018_040_c_56_h-": Dataset(
        "wuppertal2018_040_c_56_h-.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)",
        (0.0, 0.0), (0.0, -1.0), ((-2.8, 0.0), (2.8, 0.0), (2.8, 7.0), (-2.8, 7.0))),
    "wuppertal2018_030_c_56_h0": Dataset(
        "wuppertal2018_030_c_56_h0.txt", ((0.4, 0.0), (-0.4, 0.0)), 0.5,
        "Wuppertal 2018 entrance experiment, 0.5 m bottleneck (doi:10.34735/ped.2018.1)",
        (0.0, 0.0), (0.0, -1.0), ((-2.8, 0.0), (2.8, 0.0), (2.8, 7.0), (-2.8, 7.0))),
    "ao_300": Dataset(
        "ao_300_traj.txt", ((-0.60, 0.0), (2.40, 0.0)), 3.0,
        "2009 AO_300 wide bottleneck, 3.0 m (Liao et al., doi:10.1016/j.trpro.2014.09.005)",
        (0.9, -0.53), (0.0, 1.0), ((-2.25, -8.5), (4.0, -8.5), (4.0, -0.53), (-2.25, -0.53))),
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


def crossing_times(traj: pd.DataFrame, line: tuple[tuple[float, float], tuple[float, float]]) -> pd.DataFrame:
    """First passage of each person through ``line``: columns ``particle``, ``frame``, ``t``
    (:func:`discrete.extraction.exit_crossings`, PedPy's crossing rule)."""
    return exit_crossings(traj, line)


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


def _dataset(name: str) -> Dataset:
    ds = DATASETS.get(name)
    if ds is None:
        raise ValueError(f"dataset {name!r}: unknown; allowed: one of {', '.join(DATASETS)}")
    return ds


def shell_geometry(name: str, *, dr: float, n_shells: int, particle_radius: float = 0.0) -> ShellGeometry:
    """Shells of thickness ``dr`` (m) in front of the bottleneck of a shipped experiment:
    r0 = half its width, centred on its entrance, cut by the waiting area; ``particle_radius`` > 0:
    areas on the region body centres reach (the calibration uses half the measured body size)."""
    ds = _dataset(name)
    return ShellGeometry(center=ds.exit_center, inward=ds.inward, r0=ds.width_m / 2, dr=dr,
                         n_shells=n_shells, domain=ds.domain, particle_radius=particle_radius)


def shells(name: str, *, dr: float, n_shells: int, dt_sample: float | None = None) -> pd.DataFrame:
    """Shell occupancies of a shipped experiment (``t`` s, ``r`` m, ``area`` m^2)."""
    return shell_occupancies(load_trajectories(data_path(name)), shell_geometry(name, dr=dr, n_shells=n_shells),
                             dt_sample=dt_sample)


def transitions(name: str, *, dr: float, n_shells: int, dt_sample: float | None = None,
                run: int | None = None) -> pd.DataFrame:
    """Shell transitions of a shipped experiment (densities in 1/m^2), every ``dt_sample`` s;
    with ``run`` given, a ``run`` column is added (for bootstraps over runs)."""
    traj = load_trajectories(data_path(name))
    geo = shell_geometry(name, dr=dr, n_shells=n_shells)
    tr = shell_transitions(traj, geo, events=None, dt_sample=dt_sample)
    if run is not None:
        tr.insert(0, RUN, int(run))
    return tr
