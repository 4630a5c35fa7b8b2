"""Export of simulated pedestrian trajectories to PedPy and to the PeTrack / JuPedSim text format.

Our trajectory tables have columns ``particle`` (int), ``t`` (s), ``x``, ``y`` (m), one row per
person and sample time (:mod:`comparison.columns`). PedPy (``pedpy.TrajectoryData``) wants
``id``, ``frame``, ``x``, ``y`` with a fixed frame rate; the whitespace text format that PedPy
(``pedpy.load_trajectory_from_txt``), JPSreport and JuPedSim read is one line ``id frame x y z``
per person and frame, ``#`` comment lines, the frame rate in a ``# framerate: <fps>`` header and
the unit in a ``x/m`` header.

Sample times must lie on a frame grid ``frame = t * frame_rate`` (within 1e-6 frame), which is
what a simulation that records every ``1/frame_rate`` seconds produces. Other samples (an
adaptive step, a different rate) are linearly interpolated per person onto the frames inside
each person's recorded time span with ``resample=True``; nothing is extrapolated, so a person
never appears before their first or after their last sample.

PedPy counts a passage through a measurement line at the first frame whose position lies beyond
the line (``compute_n_t``); a person removed *at* the exit line is only seen crossing it if the
trajectory holds a sample past the line; :mod:`discrete.social_force` keeps
people for ``removal_distance`` past the exit line, so their trajectories hold such samples.
PedPy 1.5.1 also drops a crossing that happens in a person's *last* recorded frame (its movement
table has no row for it); a run that stops right after the last exit (``stop_when_empty``) can
therefore lose the last passage in PedPy: record a little past the end.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, TIME, require_columns

__all__ = ["TRAJECTORY_COLUMNS", "PEDPY_COLUMNS", "to_frames", "to_trajectory_data", "write_txt",
           "frame_rate_of"]

#: Columns of a simulated trajectory table.
TRAJECTORY_COLUMNS = (PARTICLE, TIME, "x", "y")
#: Columns PedPy's ``TrajectoryData`` expects (``pedpy.column_identifier``: ID_COL, FRAME_COL, X_COL, Y_COL).
PEDPY_COLUMNS = ("id", "frame", "x", "y")

_GRID_TOL = 1e-6  # frames: sample times further than this from a frame need resample=True


def _check_rate(frame_rate) -> float:
    try:
        fr = float(frame_rate)
    except (TypeError, ValueError):
        raise ValueError(f"frame_rate must be a number in (0, 1e4] frames per second, got {frame_rate!r}") from None
    if not np.isfinite(fr) or not 0 < fr <= 1e4:
        raise ValueError(f"frame_rate must be in (0, 1e4] frames per second, got {frame_rate!r}")
    return fr


def _check_table(trajectories) -> pd.DataFrame:
    if not isinstance(trajectories, pd.DataFrame):
        raise ValueError(f"trajectories must be a pandas DataFrame with columns {list(TRAJECTORY_COLUMNS)}")
    require_columns(trajectories, TRAJECTORY_COLUMNS, "trajectories")
    if trajectories.empty:
        raise ValueError("trajectories: the table is empty; nothing to export")
    vals = trajectories[[TIME, "x", "y"]].to_numpy(dtype=float)
    if not np.all(np.isfinite(vals)):
        raise ValueError("trajectories: t, x and y must be finite")
    return trajectories


def frame_rate_of(trajectories: pd.DataFrame) -> float:
    """Frame rate implied by the smallest spacing of one person's consecutive samples (1/s)."""
    df = _check_table(trajectories).sort_values([PARTICLE, TIME], kind="stable")
    same = df[PARTICLE].to_numpy()[1:] == df[PARTICLE].to_numpy()[:-1]
    dt = np.diff(df[TIME].to_numpy(dtype=float))[same]
    dt = dt[dt > 1e-9]  # round-off between equal sample times
    if dt.size == 0:
        raise ValueError("trajectories: nobody has two sample times; give frame_rate")
    return float(1.0 / dt.min())


def to_frames(trajectories: pd.DataFrame, *, frame_rate: float | None = None,
              resample: bool = False) -> pd.DataFrame:
    """Trajectories on the frame grid: columns ``id``, ``frame`` (int64), ``x``, ``y`` (m).

    Parameters
    ----------
    trajectories : DataFrame with columns ``particle``, ``t`` (s), ``x``, ``y`` (m).
    frame_rate : frames per second; default :func:`frame_rate_of` (the sample spacing).
    resample : if False (default) every sample time must be a frame time (else a ValueError
        names the worst sample); if True each person's samples are linearly interpolated onto
        the frames in ``[t_first, t_last]`` of that person.

    Rows are sorted by ``id`` then ``frame``; one row per person and frame (a duplicate is an
    error).
    """
    df = _check_table(trajectories)
    fr = frame_rate_of(df) if frame_rate is None else _check_rate(frame_rate)
    df = df.sort_values([PARTICLE, TIME], kind="stable")
    pid = df[PARTICLE].to_numpy(dtype=np.int64)
    t = df[TIME].to_numpy(dtype=float)
    x, y = df["x"].to_numpy(dtype=float), df["y"].to_numpy(dtype=float)
    f = t * fr
    if not resample:
        off = np.abs(f - np.rint(f))
        if off.max() > _GRID_TOL:
            i = int(np.argmax(off))
            raise ValueError(f"trajectories: sample t={t[i]!r} s is {off[i]:.3g} frames off the grid of "
                             f"frame_rate={fr:g}/s; pass resample=True or the recording rate")
        out = pd.DataFrame({"id": pid, "frame": np.rint(f).astype(np.int64), "x": x, "y": y})
    else:
        parts = []
        starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1]])
        ends = np.r_[starts[1:], pid.size]
        for a, b in zip(starts, ends):  # one np.interp per person: O(samples)
            fa = f[a:b]
            frames = np.arange(np.ceil(fa[0] - _GRID_TOL), np.floor(fa[-1] + _GRID_TOL) + 1)
            if frames.size == 0:
                continue
            parts.append(pd.DataFrame({"id": pid[a], "frame": frames.astype(np.int64),
                                       "x": np.interp(frames, fa, x[a:b]), "y": np.interp(frames, fa, y[a:b])}))
        if not parts:
            raise ValueError(f"trajectories: no person spans a frame of frame_rate={fr:g}/s")
        out = pd.concat(parts, ignore_index=True)
    dup = out.duplicated(["id", "frame"])
    if dup.any():
        r = out.loc[dup].iloc[0]
        raise ValueError(f"trajectories: person {int(r['id'])} has two samples in frame {int(r['frame'])}; "
                         f"frame_rate={fr:g}/s is coarser than the sampling (pass resample=True)")
    out = out.sort_values(["id", "frame"], kind="stable").reset_index(drop=True)
    out.attrs["frame_rate"] = fr
    return out


def to_trajectory_data(trajectories: pd.DataFrame, *, frame_rate: float | None = None,
                       resample: bool = False):
    """A ``pedpy.TrajectoryData`` of the trajectories (see :func:`to_frames` for the arguments).

    Needs PedPy (``pip install pedpy``; tested with 1.5.1).
    """
    try:
        import pedpy
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_trajectory_data needs PedPy: pip install pedpy") from exc
    frames = to_frames(trajectories, frame_rate=frame_rate, resample=resample)
    return pedpy.TrajectoryData(data=frames[list(PEDPY_COLUMNS)].copy(), frame_rate=frames.attrs["frame_rate"])


def write_txt(trajectories: pd.DataFrame, path: str | Path, *, frame_rate: float | None = None,
              resample: bool = False, z: float = 0.0, description: str = "egress social-force run") -> Path:
    """Write the PeTrack / JuPedSim text format ``id frame x y z`` (metres), atomically.

    The header holds ``# framerate: <fps>`` and the unit line ``# id frame x/m y/m z/m``, which
    ``pedpy.load_trajectory_from_txt`` and :func:`comparison.experiments.load_trajectories` parse.
    ``z`` is the constant height column of PeTrack files. Returns ``path``.
    """
    from comparison.pipeline.store import atomic_path

    frames = to_frames(trajectories, frame_rate=frame_rate, resample=resample)
    fr = frames.attrs["frame_rate"]
    if "\n" in description:
        raise ValueError("description: one line only (it becomes a '#' header line)")
    try:
        zf = float(z)
    except (TypeError, ValueError):
        raise ValueError(f"z must be a finite number (m), got {z!r}") from None
    if not np.isfinite(zf):
        raise ValueError(f"z must be a finite number (m), got {z!r}")
    body = np.column_stack([frames["id"].to_numpy(), frames["frame"].to_numpy()])
    xy = frames[["x", "y"]].to_numpy()
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w") as fh:
        fh.write(f"# description: {description}\n# framerate: {fr:.10g}\n# id frame x/m y/m z/m\n")
        lines = [f"{int(i)} {int(k)} {px:.6f} {py:.6f} {zf:.4f}\n"
                 for (i, k), (px, py) in zip(body, xy)]
        fh.writelines(lines)
    return path
