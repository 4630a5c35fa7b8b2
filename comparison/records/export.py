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

A stored run (``egress run`` with ``output.trajectories = true``) is exported by
:func:`export_run` (``egress export RUN_DIR --format pedpy --out FILE``): the trajectories in the
text format at the run's exact frame rate 1/``output.sample_dt`` on its own frame numbers, and the
walkable area (the room, plus the region past the door that people walk through before they are
removed) as WKT (``STEM.wkt``, STEM = FILE without its suffix) and as a JuPedSim/JPSreport
geometry XML (``STEM_geo.xml``), so ``pedpy.load_trajectory_from_txt`` and
``pedpy.WalkableArea(wkt)`` read them unchanged.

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
           "frame_rate_of", "exact_rate", "run_frames", "run_walkable_area", "write_wkt", "write_geometry_xml",
           "write_jupedsim_sqlite", "write_extxyz", "write_lammps_dump", "FORMATS", "export_run", "record_frames",
           "export_record", "EXPORT_MARK", "is_earlier_export"]

#: Columns of a simulated trajectory table.
TRAJECTORY_COLUMNS = (PARTICLE, TIME, "x", "y")
#: Columns PedPy's ``TrajectoryData`` expects (``pedpy.column_identifier``: ID_COL, FRAME_COL, X_COL, Y_COL).
PEDPY_COLUMNS = ("id", "frame", "x", "y")

_GRID_TOL = 1e-6  # frames: sample times further than this from a frame need resample=True

#: how a file says that egress wrote it, so ``egress export`` replaces only its own earlier files:
#: PeTrack text begins with ``# description: egress ...``, a JuPedSim SQLite file has the metadata row
#: ``generator = egress``, an extended XYZ frame's comment line ``generator=egress``. A LAMMPS dump has
#: no place for such a mark (every line is an ``ITEM:`` or its data), so none is ever taken for ours.
EXPORT_MARK = "egress"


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
    return exact_rate(1.0 / dt.min())


def exact_rate(rate: float, rel: float = 1e-9) -> float:
    """``rate`` without the round-off of accumulated sample times: the nearest whole number of
    frames per second, or of seconds per frame, if within ``rel`` (25.000000000004974 -> 25)."""
    r = float(rate)
    for cand in (round(r), 1.0 / round(1.0 / r) if r < 1 else None):
        if cand and abs(r - cand) <= rel * r:
            return float(cand)
    return r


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
    ``pedpy.load_trajectory_from_txt`` and :func:`comparison.records.datasets.load_trajectories` parse.
    ``z`` is the constant height column of PeTrack files. Returns ``path``.
    """
    frames = to_frames(trajectories, frame_rate=frame_rate, resample=resample)
    return _write_frames(frames, path, z=z, description=description)


def _write_frames(frames: pd.DataFrame, path, *, z: float, description: str) -> Path:
    from comparison.pipeline.store import atomic_path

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
        fh.write(f"# description: {description}\n# framerate: {fr:.17g}\n# id frame x/m y/m z/m\n")
        lines = [f"{int(i)} {int(k)} {px:.6f} {py:.6f} {zf:.4f}\n"
                 for (i, k), (px, py) in zip(body, xy)]
        fh.writelines(lines)
    return path


# ---------------------------------------------------------------------------------------------
# a stored run -> PedPy / JuPedSim files (egress export)
# ---------------------------------------------------------------------------------------------

#: margin (m) of the walkable area around the region past the door (people walk there until removed)
AREA_MARGIN = 0.05


def _read(run_dir):
    from comparison.pipeline.store import StoreError, read_run

    try:
        return read_run(run_dir)
    except StoreError as exc:
        raise ValueError(f"{run_dir}: {exc}") from None


def run_frames(record: dict, tables: dict, *, run_dir="run") -> pd.DataFrame:
    """The ``trajectories`` table of a stored run on its own frame grid: ``id, frame, x, y`` with
    ``attrs["frame_rate"]`` = 1 / ``output.sample_dt`` (exact), checked against the stored times."""
    cfg = record.get("config", {})
    if "trajectories" not in tables:
        model = cfg.get("model", "?")
        hint = ("rerun it with --set output.trajectories=true" if model == "social_force" else
                f"the {model} model stores no positions (only events and shells)")
        raise ValueError(f"{run_dir}: the run has no trajectories table; {hint}")
    tr = _check_table(tables["trajectories"])
    dt = (cfg.get("output") or {}).get("sample_dt")
    fr = exact_rate(1.0 / float(dt)) if dt else frame_rate_of(tr)
    if "frame" in tr.columns:
        t = tr[TIME].to_numpy(float)
        frames = tr["frame"].to_numpy(np.int64)
        # a replay samples at its recording's rate, not at output.sample_dt: the frames say which
        late = t > 0
        cands = [fr] + ([exact_rate(float(np.median(frames[late] / t[late])))] if late.any() else [])
        offs = [np.abs(t * c - frames).max() for c in cands]
        k = int(np.argmin(offs))
        if offs[k] > 1e-6 * max(1.0, float(frames.max())):
            raise ValueError(f"{run_dir}: sample times are off the frame grid of {fr:g}/s by up to "
                             f"{offs[0]:.3g} frames; the run's output.sample_dt does not match its frames")
        fr = cands[k]
        out = pd.DataFrame({"id": tr[PARTICLE].to_numpy(np.int64), "frame": frames,
                            "x": tr["x"].to_numpy(float), "y": tr["y"].to_numpy(float)})
        for extra in ("radius",):
            if extra in tr.columns:
                out[extra] = tr[extra].to_numpy(float)
        out = out.sort_values(["id", "frame"], kind="stable").reset_index(drop=True)
        if out.duplicated(["id", "frame"]).any():
            raise ValueError(f"{run_dir}: a person has two samples in one frame")
        out.attrs["frame_rate"] = fr
        return out
    return to_frames(tr, frame_rate=fr)


def run_walkable_area(record: dict, frames: pd.DataFrame):
    """Walkable area (shapely Polygon) of a stored crowd run: its room (the default room's floor, the
    closed subrooms of its geometry XML, or a replay's recorded walkable area) joined with the hull of the positions outside the room
    and the door (the region people cross before they are removed), ``AREA_MARGIN`` around it; a
    run with bare wall segments: the hull of all positions plus the margin. Every position lies
    inside (checked)."""
    import shapely

    from discrete import geometry as geo

    cfg = record.get("config", {})
    c, g = cfg.get("crowd", {}), cfg.get("geometry", {}) or {}
    base, door = None, None
    replayed = cfg.get("record") or {}  # egress replay: the recorded room it ran in, and its opening
    if replayed.get("walkable_area"):
        base = shapely.from_wkt(replayed["walkable_area"])
        if replayed.get("exit_opening"):
            x1, y1, x2, y2 = map(float, replayed["exit_opening"])
            door = ((x1, y1), (x2, y2))
    elif g.get("geometry_xml"):
        try:
            xg = geo.read_geometry_xml(g["geometry_xml"])
            if xg.subrooms:
                base = shapely.union_all([shapely.Polygon(r) for r in xg.subrooms])
        except ValueError:
            base = None  # the XML is not where the run found it: fall back to the hull
    elif not g.get("walls") and c:
        room = geo.default_room(width=float(c["room_width"]), depth=float(c["room_depth"]),
                                door_width=float(c["door_width"]), corridor_length=float(c.get("corridor_length", 0)))
        base = shapely.Polygon(room.domain)
        door = room.door
        if float(c.get("corridor_length", 0)) > 0:
            (x0, y0), (_, y1) = room.door
            base = shapely.union(base, shapely.box(x0, min(y0, y1), x0 + float(c["corridor_length"]), max(y0, y1)))
    if door is None and g.get("door"):
        x1, y1, x2, y2 = map(float, g["door"])
        door = ((x1, y1), (x2, y2))
    xy = frames[["x", "y"]].to_numpy(float)
    if base is None:
        area = shapely.MultiPoint(xy).convex_hull.buffer(AREA_MARGIN, join_style="mitre")
    else:
        inside = shapely.contains_xy(base, xy[:, 0], xy[:, 1])
        pts = xy[~inside]
        if door is not None:
            pts = np.vstack([pts, np.asarray(door, float)])
        area = base
        if len(pts):
            area = shapely.union(base, shapely.MultiPoint(pts).convex_hull.buffer(AREA_MARGIN, join_style="mitre"))
        if area.geom_type != "Polygon":  # the outside region does not touch the room: one hull for all
            area = shapely.union(base, shapely.MultiPoint(xy).convex_hull.buffer(AREA_MARGIN))
    area = shapely.make_valid(area)
    if area.geom_type != "Polygon" or not shapely.contains_xy(area, xy[:, 0], xy[:, 1]).all():
        area = shapely.union(area, shapely.MultiPoint(xy).convex_hull.buffer(AREA_MARGIN)).convex_hull
    return area


def write_wkt(polygon, path) -> Path:
    """The polygon as one WKT line (full precision), atomically."""
    import shapely

    from comparison.pipeline.store import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(shapely.to_wkt(polygon, rounding_precision=-1) + "\n")
    return path


def write_geometry_xml(polygon, path, *, caption: str = "egress run") -> Path:
    """The polygon as a JuPedSim/JPSreport geometry XML (format 0.8, metres): one room with one
    subroom whose closed outline is the polygon's exterior, its holes as obstacles; readable by
    :func:`discrete.geometry.read_geometry_xml`. Atomic."""
    from xml.sax.saxutils import quoteattr

    from comparison.pipeline.store import atomic_path

    def ring(coords, indent):
        return "".join(f'{indent}<vertex px="{x!r}" py="{y!r}"/>\n' for x, y in coords)

    obstacles = "".join(f'        <obstacle id="{k}" caption="obstacle" closed="1">\n'
                        f'          <polygon caption="obstacle">\n{ring(h.coords, " " * 12)}          </polygon>\n'
                        f"        </obstacle>\n" for k, h in enumerate(polygon.interiors))
    text = ('<?xml version="1.0" encoding="UTF-8" standalone="yes"?>\n'
            f'<geometry version="0.8" caption={quoteattr(caption)} unit="m">\n  <rooms>\n'
            '    <room id="0" caption="walkable area">\n      <subroom id="0" closed="1" class="subroom">\n'
            f'        <polygon caption="wall">\n{ring(polygon.exterior.coords, " " * 10)}        </polygon>\n'
            f"{obstacles}      </subroom>\n    </room>\n  </rooms>\n</geometry>\n")
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def _frames_from_zero(frames: pd.DataFrame) -> pd.DataFrame:
    f = frames.copy()
    f["frame"] = f["frame"] - int(f["frame"].min())
    f.attrs.update(frames.attrs)
    return f


def _orientations(frames: pd.DataFrame) -> np.ndarray:
    """Unit direction of each row's displacement to the person's next frame (from the previous one
    at their last frame); (0, 0) when they did not move or have one frame only."""
    pid = frames["id"].to_numpy()
    xy = frames[["x", "y"]].to_numpy(float)
    same = pid[1:] == pid[:-1]
    step = np.where(same[:, None], xy[1:] - xy[:-1], 0.0)
    nxt, prv = np.zeros_like(xy), np.zeros_like(xy)
    nxt[:-1], prv[1:] = step, step
    d = np.where(np.r_[same, False][:, None], nxt, prv)
    n = np.hypot(d[:, 0], d[:, 1])
    return d / np.where(n > 0, n, 1.0)[:, None]


def write_jupedsim_sqlite(frames: pd.DataFrame, path, *, walkable_area=None) -> Path:
    """JuPedSim's SQLite trajectory file (schema version 2, as ``jupedsim.SqliteTrajectoryWriter``
    writes it): ``trajectory_data(frame, id, pos_x, pos_y, ori_x, ori_y)``, ``metadata`` (version,
    fps, xmin/xmax/ymin/ymax), ``geometry(hash, wkt)`` (the walkable area, else the positions'
    hull) and ``frame_data(frame, geometry_hash)`` for every frame from 0; frames renumbered to
    start at 0. Read by ``pedpy.load_trajectory_from_jupedsim_sqlite`` and
    ``jupedsim.recording.Recording`` (the visualiser's reader). Atomic."""
    import hashlib
    import sqlite3

    import shapely

    from comparison.pipeline.store import atomic_path

    f = _frames_from_zero(frames)
    fr = float(f.attrs["frame_rate"])
    xy = f[["x", "y"]].to_numpy(float)
    area = walkable_area if walkable_area is not None else shapely.MultiPoint(xy).convex_hull.buffer(AREA_MARGIN)
    wkt = shapely.to_wkt(area, rounding_precision=-1)
    ghash = int.from_bytes(hashlib.sha256(wkt.encode()).digest()[:8], "big", signed=True)
    ori = _orientations(f)
    xmin, ymin, xmax, ymax = shapely.bounds(shapely.union(area, shapely.MultiPoint(xy)))
    path = Path(path)
    with atomic_path(path) as tmp:
        con = sqlite3.connect(tmp)
        try:
            con.executescript(
                "CREATE TABLE trajectory_data (frame INTEGER NOT NULL, id INTEGER NOT NULL, pos_x REAL NOT NULL, "
                "pos_y REAL NOT NULL, ori_x REAL NOT NULL, ori_y REAL NOT NULL);"
                "CREATE TABLE metadata(key TEXT NOT NULL UNIQUE PRIMARY KEY, value TEXT NOT NULL);"
                "CREATE TABLE geometry(hash INTEGER NOT NULL, wkt TEXT NOT NULL);"
                "CREATE UNIQUE INDEX geometry_hash on geometry(hash);"
                "CREATE TABLE frame_data(frame INTEGER NOT NULL, geometry_hash INTEGER NOT NULL);")
            con.executemany("INSERT INTO metadata VALUES (?, ?)",
                            [("version", "2"), ("generator", EXPORT_MARK), ("fps", repr(fr)),
                             ("xmin", repr(float(xmin))), ("xmax", repr(float(xmax))),
                             ("ymin", repr(float(ymin))), ("ymax", repr(float(ymax)))])
            con.execute("INSERT INTO geometry VALUES (?, ?)", (ghash, wkt))
            con.executemany("INSERT INTO frame_data VALUES (?, ?)",
                            ((k, ghash) for k in range(int(f["frame"].max()) + 1)))
            order = np.lexsort((f["id"].to_numpy(), f["frame"].to_numpy()))
            rows = zip(f["frame"].to_numpy()[order].tolist(), f["id"].to_numpy()[order].tolist(),
                       xy[order, 0].tolist(), xy[order, 1].tolist(), ori[order, 0].tolist(), ori[order, 1].tolist())
            con.executemany("INSERT INTO trajectory_data VALUES (?, ?, ?, ?, ?, ?)", rows)
            con.execute("CREATE INDEX frame_id_idx ON trajectory_data(frame, id)")
            con.commit()
        finally:
            con.close()
    return path


def _box(frames: pd.DataFrame, margin: float = 1.0) -> tuple[float, float, float, float]:
    x, y = frames["x"].to_numpy(float), frames["y"].to_numpy(float)
    r = float(frames["radius"].max()) if "radius" in frames.columns else 0.0
    return (float(x.min()) - r - margin, float(x.max()) + r + margin, float(y.min()) - r - margin,
            float(y.max()) + r + margin)


def _frame_groups(frames: pd.DataFrame):
    f = frames.sort_values(["frame", "id"], kind="stable")
    k = f["frame"].to_numpy()
    cuts = np.flatnonzero(np.r_[True, k[1:] != k[:-1], True])
    for a, b in zip(cuts[:-1], cuts[1:]):
        yield int(k[a]), f.iloc[a:b]


def _write_particles(fh, g: pd.DataFrame, has_r: bool, *, tag: str) -> None:
    """One line per particle: ``id<tag> x y 0.0 [radius]``, floats as repr (exact round trip)."""
    cols = [g["id"].tolist(), g["x"].astype(float).tolist(), g["y"].astype(float).tolist()]
    if has_r:
        cols.append(g["radius"].astype(float).tolist())
        fh.writelines(f"{i}{tag} {px!r} {py!r} 0.0 {r!r}\n" for i, px, py, r in zip(*cols))
    else:
        fh.writelines(f"{i}{tag} {px!r} {py!r} 0.0\n" for i, px, py in zip(*cols))


def write_extxyz(frames: pd.DataFrame, path, *, unit: str = "m") -> Path:
    """Extended XYZ (OVITO, ASE): per frame the particle count, a comment line with ``Lattice``
    (the positions' box), ``Properties=id:I:1:pos:R:3[:radius:R:1]``, ``Time`` (s, or the
    record's time unit) and ``pbc="F F F"``, then one line per particle (z = 0). Atomic."""
    from comparison.pipeline.store import atomic_path

    fr = float(frames.attrs["frame_rate"])
    x0, x1, y0, y1 = _box(frames)
    has_r = "radius" in frames.columns
    props = "id:I:1:pos:R:3" + (":radius:R:1" if has_r else "")
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w") as fh:
        for k, g in _frame_groups(frames):
            fh.write(f"{len(g)}\n")
            fh.write(f'Lattice="{x1 - x0!r} 0.0 0.0 0.0 {y1 - y0!r} 0.0 0.0 0.0 1.0" Origin="{x0!r} {y0!r} -0.5" '
                     f'Properties={props} Time={k / fr!r} frame={k} unit={unit} pbc="F F F" '
                     f'generator={EXPORT_MARK}\n')
            _write_particles(fh, g, has_r, tag="")
    return path


def write_lammps_dump(frames: pd.DataFrame, path) -> Path:
    """A LAMMPS text dump (``dump custom``; OVITO reads it): per frame ``ITEM: TIMESTEP`` (the frame
    number), ``ITEM: NUMBER OF ATOMS``, ``ITEM: BOX BOUNDS ff ff ff`` (the positions' box, z in
    [-0.5, 0.5]) and ``ITEM: ATOMS id type x y z [radius]`` (type 1). Atomic."""
    from comparison.pipeline.store import atomic_path

    x0, x1, y0, y1 = _box(frames)
    has_r = "radius" in frames.columns
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w") as fh:
        for k, g in _frame_groups(frames):
            fh.write(f"ITEM: TIMESTEP\n{k}\nITEM: NUMBER OF ATOMS\n{len(g)}\n"
                     f"ITEM: BOX BOUNDS ff ff ff\n{x0!r} {x1!r}\n{y0!r} {y1!r}\n-0.5 0.5\n"
                     f"ITEM: ATOMS id type x y z{' radius' if has_r else ''}\n")
            _write_particles(fh, g, has_r, tag=" 1")
    return path


def is_earlier_export(path, fmt: str) -> bool:
    """Does ``path`` carry the mark (:data:`EXPORT_MARK`) of a file of format ``fmt`` that egress
    wrote? (A LAMMPS dump never does.) Unreadable or foreign files: False."""
    import sqlite3

    path = Path(path)
    try:
        if fmt == "pedpy":
            with path.open(encoding="utf-8", errors="replace") as fh:
                return fh.readline().startswith(f"# description: {EXPORT_MARK} ")
        if fmt == "xyz":
            with path.open(encoding="utf-8", errors="replace") as fh:
                fh.readline()
                return f" generator={EXPORT_MARK}" in fh.readline()
        if fmt == "jupedsim":
            with path.open("rb") as fh:
                if fh.read(16) != b"SQLite format 3\x00":
                    return False
            con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            try:
                row = con.execute("SELECT value FROM metadata WHERE key = 'generator'").fetchone()
            finally:
                con.close()
            return row is not None and row[0] == EXPORT_MARK
    except (OSError, UnicodeError, sqlite3.Error):
        return False
    return False


#: export format -> what ``egress export`` writes (the trajectory file is ``--out``)
FORMATS = {"pedpy": "PeTrack text (id frame x y z, exact frame rate) + the walkable area as WKT (STEM.wkt) and "
                    "JuPedSim geometry XML (STEM_geo.xml)",
           "jupedsim": "JuPedSim SQLite (trajectories + walkable area; jupedsim's visualiser and PedPy open it)",
           "xyz": "extended XYZ, one block per frame (OVITO, ASE)",
           "lammps": "LAMMPS text dump, one block per frame (OVITO)"}


def export_run(run_dir, out, *, fmt: str = "pedpy") -> dict[str, Path]:
    """Write a stored run's positions for PedPy, JuPedSim or OVITO (:data:`FORMATS`): ``pedpy``:
    ``out`` (PeTrack text, exact frame rate), ``out`` with suffix ``.wkt`` and ``<stem>_geo.xml``
    (the walkable area); ``jupedsim``: one SQLite file with the walkable area; ``xyz`` / ``lammps``:
    one file, every frame. Everything is read and checked before the first file is written.
    Returns {"trajectories", ["wkt", "xml"]} -> path."""
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r}; allowed: one of {', '.join(FORMATS)}")
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out {out}: is a directory; give a file name such as {out / 'run.txt'}")
    if fmt == "pedpy" and out.suffix.lower() in (".wkt", ".xml"):
        raise ValueError(f"--out {out}: the trajectory file; its walkable area is written beside it")
    record, tables = _read(run_dir)
    frames = run_frames(record, tables, run_dir=run_dir)
    name = (record.get("config") or {}).get("name") or (record.get("config") or {}).get("model", "run")
    if fmt == "xyz":
        return {"trajectories": write_extxyz(frames, out)}
    if fmt == "lammps":
        return {"trajectories": write_lammps_dump(frames, out)}
    area = run_walkable_area(record, frames)
    if fmt == "jupedsim":
        return {"trajectories": write_jupedsim_sqlite(frames, out, walkable_area=area)}
    paths = {"trajectories": out, "wkt": out.with_suffix(".wkt"), "xml": out.with_name(out.stem + "_geo.xml")}
    desc = " ".join(f"egress run {name}, seed {record.get('seed')}, key {str(record.get('key', ''))[:12]}".split())
    _write_frames(frames, paths["trajectories"], z=0.0, description=desc)
    write_wkt(area, paths["wkt"])
    write_geometry_xml(area, paths["xml"], caption=f"egress run {name}")
    return paths


def record_frames(record) -> pd.DataFrame:
    """A :class:`comparison.records.record.Record`'s positions as frames (``id, frame, x, y`` [+
    ``radius``], ``attrs["frame_rate"]`` = its fps); a record without positions is refused."""
    if record.positions is None:
        raise ValueError(f"{record.source}: the record has no positions (a hopper run stores only events and "
                         "shells); nothing to export")
    pos = record.positions
    fps = record.units.fps
    if fps is None or "frame" not in pos.columns:
        return to_frames(pos, frame_rate=fps)
    out = pd.DataFrame({"id": pos[PARTICLE].to_numpy(np.int64), "frame": pos["frame"].to_numpy(np.int64),
                        "x": pos["x"].to_numpy(float), "y": pos["y"].to_numpy(float)})
    if "radius" in pos.columns:
        out["radius"] = pos["radius"].to_numpy(float)
    out = out.sort_values(["id", "frame"], kind="stable").reset_index(drop=True)
    out.attrs["frame_rate"] = float(fps)
    return out


def export_record(record, out, *, fmt: str = "pedpy") -> dict[str, Path]:
    """Write a Record's positions (and walkable area) in one of :data:`FORMATS`, as
    :func:`export_run` does for a stored run; lengths in the record's unit (m, or grain
    diameters)."""
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r}; allowed: one of {', '.join(FORMATS)}")
    frames = record_frames(record)
    out = Path(out)
    if fmt == "xyz":
        return {"trajectories": write_extxyz(frames, out, unit=record.units.length)}
    if fmt == "lammps":
        return {"trajectories": write_lammps_dump(frames, out)}
    area = record.geometry.walkable_area
    if fmt == "jupedsim":
        return {"trajectories": write_jupedsim_sqlite(frames, out, walkable_area=area)}
    paths = {"trajectories": out}
    _write_frames(frames, out, z=0.0, description=" ".join(str(record.source).split()))
    if area is not None:
        paths.update(wkt=write_wkt(area, out.with_suffix(".wkt")),
                     xml=write_geometry_xml(area, out.with_name(out.stem + "_geo.xml"), caption=str(record.source)))
    return paths
