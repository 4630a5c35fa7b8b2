"""Trajectory files into checked position tables: the loaders of ``egress calibrate --trajectories``
(and of any command that reads a user's record; ``docs/own-data.md``).

Formats (``--format``, default ``auto``: by content):

- ``petrack``: PeTrack / PedPy / JPSreport text, ``id frame x y [z ...]`` per line, ``#`` comments,
  ``# framerate: 25`` and the unit (``x/m``, ``x/cm``) in the header; read by
  ``pedpy.load_trajectory_from_txt``;
- ``csv``: a header line ``id,frame,x,y`` (needs ``--fps``) or ``id,t,x,y`` (times in s); ``z`` and
  other columns are ignored (``particle`` is accepted for ``id``, ``time`` for ``t``);
- ``jupedsim``: JuPedSim's SQLite trajectory output (``pedpy.load_trajectory_from_jupedsim_sqlite``;
  its walkable area, ``pedpy.load_walkable_area_from_jupedsim_sqlite``, bounds the shells unless
  ``--walkable-area`` is given);
- ``hdf5``: the pedestrian-dynamics data archive's HDF5 (``pedpy.load_trajectory_from_ped_data_archive_hdf5``,
  and its ``wkt_geometry`` walkable area when present);
- the simulators' outputs PedPy reads (issue 27), all in metres: ``vadere`` (``postvis.traj``,
  event-driven, resampled by PedPy at ``--fps``, which it needs; the walkable area from the one
  ``*.scenario`` beside it, as a Vadere output directory holds it), ``pathfinder-csv`` (a header and a
  unit line; x, y must say ``m``), ``pathfinder-json``, ``crowdit`` (``pedID,time,posX,posY``, also as
  ``*.gz``; the walkable area from the one ``*.floor`` beside it), ``viswalk`` (``$VISION``, ``;``).
  The time-stamped ones (all but Vadere) get PedPy's frame rate round(1 / mean time step), a
  whole number: times that are not every 1/n s are refused (frame / fps would drift from them),
  and so is a frame rate outside (0, 10000] (steps longer than 2 s give 0).

Every check runs before any analysis and fails with one line naming the file or option (a
``ValueError``; the CLI prints it and exits with status 2, nothing written). Lengths are
converted to metres (``--unit``; ``--kind grains``: to grain diameters, ``--diameter`` in the
file's unit), times are ``frame / fps`` seconds.
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

__all__ = ["FORMATS", "LOADERS", "Loaded", "Format", "UNITS", "KINDS", "OwnRecord", "detect_format", "load_record",
           "read_walkable_area", "walkable_area_from_wkt"]

#: metres per file unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
KINDS = ("pedestrians", "grains")

_SQLITE_MAGIC = b"SQLite format 3\x00"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_FPS = re.compile(r"framerate:?\s*([^\s,;]+)", re.IGNORECASE)  # any token: "nan" is refused, not missed


@dataclass(frozen=True)
class OwnRecord:
    """A loaded and checked trajectory record.

    ``positions``: columns ``particle, frame, t, x, y`` sorted by particle then frame (t in s; x, y
    in metres, or in grain diameters for ``kind = "grains"``); ``fps`` (None for a CSV with times);
    ``format``; ``unit`` (the file's length unit); ``scale`` (analysis lengths per file unit);
    ``walkable_area`` (a shapely Polygon in analysis lengths, or None) and where it came from.
    """

    positions: pd.DataFrame
    fps: float | None
    format: str
    unit: str
    scale: float
    length: str
    walkable_area: object | None
    walkable_source: str | None
    path: Path


def _err(path, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------

def detect_format(path: str | Path) -> str:
    """A format of :data:`LOADERS` from a file's content: magic bytes (``jupedsim``, ``hdf5``), a
    simulator's header (:func:`_sniff_text`), else the first data line (a comma or a non-numeric
    first field means a CSV with a header, else ``petrack``)."""
    p = Path(path)
    if not p.is_file():
        raise _err(p, "no such file")
    if p.stat().st_size == 0:
        raise _err(p, "empty file")
    with p.open("rb") as fh:
        head = fh.read(16)
    for name, spec in LOADERS.items():
        if spec.magic is not None and head.startswith(spec.magic):
            return name
    sniffed = _sniff_text(p)
    if sniffed is not None:
        return sniffed
    first = _first_data_line(p)
    if first is None:
        raise _err(p, "empty file (no data line, only comments or blank lines)")
    tok = first.replace(",", " ").split()
    if "," in first or (tok and not _is_number(tok[0])):
        return "csv"
    return "petrack"


def _first_data_line(p: Path) -> str | None:
    try:
        with p.open(encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                s = line.strip()
                if s and not s.startswith("#"):
                    return s
    except OSError as exc:
        raise _err(p, f"cannot read ({exc})") from None
    return None


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _header(p: Path) -> tuple[float | None, str | None]:
    """Frame rate and unit from the ``#`` header of a PeTrack text file."""
    fps, unit = None, None
    with p.open(encoding="utf-8-sig", errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                if line.strip():
                    break
                continue
            low = line.lower()
            m = _FPS.search(line)
            if m and fps is None:
                try:
                    fps = float(m.group(1))
                except ValueError:
                    raise _err(p, f"framerate header {line.strip()!r} is not a number") from None
            if "x/mm" in low:
                unit = "mm"
            elif "x/cm" in low or "in cm" in low:
                unit = "cm"
            elif "x/m" in low or "in m" in low:
                unit = "m"
    return fps, unit


def _diagnose_text(p: Path) -> str | None:
    """The first malformed line of a whitespace text file (called when PedPy could not read it)."""
    names = ("id", "frame", "x", "y")
    with p.open(encoding="utf-8-sig", errors="replace") as fh:
        for k, line in enumerate(fh, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            f = s.split()
            if len(f) < 4:
                return f"line {k}: {len(f)} column(s); expected at least 4: id frame x y [z]"
            for j, name in enumerate(names):
                if not _is_number(f[j]):
                    return f"line {k}: column {name!r} = {f[j]!r} is not a number"
                if j < 2 and float(f[j]) != math.floor(float(f[j])):
                    return f"line {k}: column {name!r} = {f[j]!r} is not a whole number"
                if j < 2 and abs(float(f[j])) > (ID_MAX, FRAME_MAX)[j]:
                    return (f"line {k}: column {name!r} = {f[j]!r} is out of range; allowed: whole numbers of at "
                            f"most {(ID_MAX, FRAME_MAX)[j]:.3g} in size")
    return None


def _frame_table(p: Path, df: pd.DataFrame, *, time_col: str = "frame") -> pd.DataFrame:
    """Check an ``id, frame|t, x, y`` table (file order) before any work."""
    if df.empty:
        raise _err(p, "no data rows")
    _check_whole_range(p, "id", df["id"].to_numpy(dtype=float), ID_MAX)
    if time_col == "frame":
        _check_whole_range(p, "frame", df["frame"].to_numpy(dtype=float), FRAME_MAX)
    for c in ("x", "y", time_col):
        v = df[c].to_numpy(dtype=float)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise _err(p, f"column {c!r}: {int(bad.sum())} value(s) are NaN or infinite (first: id "
                          f"{df['id'].iloc[i]}, row {i + 1} of the data); remove or fill them")
        far = np.abs(v) > (COORD_MAX if c in ("x", "y") else TIME_MAX)
        if far.any():
            i = int(np.flatnonzero(far)[0])
            limit = f"{COORD_MAX:.0e}" if c in ("x", "y") else f"{TIME_MAX:.0e} s"
            raise _err(p, f"column {c!r}: {v[i]:g} (id {df['id'].iloc[i]}, row {i + 1} of the data) is out of "
                          f"range; allowed: |{c}| <= {limit}")
    dup = df.duplicated(["id", time_col])
    if dup.any():
        r = df.loc[dup].iloc[0]
        raise _err(p, f"duplicate (id, {time_col}) = ({r['id']}, {r[time_col]}): a person has two positions at "
                      "one time")
    step = df.groupby("id", sort=False)[time_col].diff()
    back = step < 0
    if back.any():
        i = int(np.flatnonzero(back.to_numpy())[0])
        pid = df["id"].iloc[i]
        prev = df[time_col].iloc[:i][df["id"].iloc[:i] == pid].iloc[-1]
        what = "frames" if time_col == "frame" else "times"
        raise _err(p, f"{what} out of order: person {pid} goes from {time_col} {prev} to {df[time_col].iloc[i]} "
                      "(each person's rows must be in time order)")
    if df[time_col].nunique() < 2:
        what = "frame" if time_col == "frame" else "time"
        raise _err(p, f"only one {what} ({df[time_col].iloc[0]}); need at least two to see anybody move")
    return df


def _from_frames(p: Path, df: pd.DataFrame, fps: float) -> pd.DataFrame:
    """``particle, frame, t, x, y`` sorted like :func:`comparison.records.datasets.load_trajectories`."""
    out = pd.DataFrame({"particle": df["id"].to_numpy(np.int64), "frame": df["frame"].to_numpy(np.int64),
                        "x": df["x"].to_numpy(float), "y": df["y"].to_numpy(float)})
    out = out.sort_values(["particle", "frame"], kind="stable").reset_index(drop=True)
    out.insert(2, "t", out["frame"] / fps)
    return out


#: the frame rates a record may have, from --fps or from the file (the same rule for both)
FPS_MAX = 1e4
#: largest |frame number| (its time frame / fps keeps sub-microsecond steps at FPS_MAX) and |id|
#: (ids are stored as 64-bit integers; beyond 2**53 a float id is no longer exact and splits people)
FRAME_MAX = 1e9
ID_MAX = 2.0 ** 53
#: largest |x|, |y| (as read: m or the file's unit) and |t| (s): geo-referenced metres (UTM northings
#: ~ 1e7) and Unix times (~ 2e9 s) pass; a stray 1e300 broke the Voronoi densities (qhull) long after
#: the file was read
COORD_MAX = 1e9
TIME_MAX = 1e12


def _check_fps(fps) -> float | None:
    if fps is None:
        return None
    f = float(fps)
    if not (math.isfinite(f) and 0 < f <= FPS_MAX):
        raise ValueError(f"--fps: {fps!r}; allowed: a frame rate in (0, 10000] frames per second")
    return f


def _check_file_fps(p: Path, fps, where: str) -> float:
    """A frame rate read from a file, checked as --fps is."""
    try:
        f = float(fps)
    except (TypeError, ValueError):
        f = math.nan
    if not (math.isfinite(f) and 0 < f <= FPS_MAX):
        raise _err(p, f"{where} {fps!r}; allowed: a frame rate in (0, 10000] frames per second (as for --fps)")
    return f


def _check_whole_range(p: Path, name: str, v: np.ndarray, limit: float, text=None) -> None:
    big = np.abs(v) > limit
    if big.any():
        i = int(np.flatnonzero(big)[0])
        shown = text.iloc[i] if text is not None else f"{v[i]:g}"
        raise _err(p, f"column {name!r}: {shown} in data row {i + 1} is out of range; allowed: whole numbers of at "
                      f"most {limit:.3g} in size")


def _load_petrack(p: Path, fps: float | None, unit: str | None) -> tuple[pd.DataFrame, float, str]:
    import pedpy

    h_fps, h_unit = _header(p)
    if fps is not None and h_fps is not None and fps != h_fps:
        raise ValueError(f"--fps {fps:g}: differs from the file's framerate header ({h_fps:g}); leave --fps out")
    if fps is None and h_fps is None:
        raise _err(p, "no frame rate: the header has no '# framerate: F' line; give --fps F")
    if h_fps is not None:
        h_fps = _check_file_fps(p, h_fps, "framerate header")
    if unit is not None and h_unit is not None and unit != h_unit:
        raise ValueError(f"--unit {unit}: differs from the file's header unit ({h_unit}); leave --unit out")
    unit = unit or h_unit
    if unit is None:
        raise _err(p, "the unit of x, y is not in the header (e.g. '# id frame x/m y/m'); give --unit m|cm|mm")
    # PedPy converts cm to m itself and knows no mm: read mm as m and scale below
    pedpy_unit = None if h_unit in ("m", "cm") else (pedpy.TrajectoryUnit.CENTIMETER if unit == "cm"
                                                       else pedpy.TrajectoryUnit.METER)
    try:
        with warnings.catch_warnings():  # pandas' cast warning on a huge id: the error below names the line
            warnings.simplefilter("ignore", RuntimeWarning)
            traj = pedpy.load_trajectory_from_txt(trajectory_file=p, default_frame_rate=None if h_fps else fps,
                                                  default_unit=pedpy_unit)
    except Exception as exc:  # PedPy's own errors (PedPyValueError, parser errors): find the bad line
        bad = _diagnose_text(p)
        raise _err(p, bad or f"PedPy could not read it as PeTrack text: {' '.join(str(exc).split())}") from None
    df = traj.data[["id", "frame", "x", "y"]]
    factor = 0.001 if unit == "mm" else 1.0  # PedPy gives metres for m and cm
    if factor != 1.0:
        df = df.assign(x=df["x"] * factor, y=df["y"] * factor)
    return df, float(traj.frame_rate), unit


_ID_NAMES = ("id", "particle")
_T_NAMES = ("t", "time")


def _load_csv(p: Path, fps: float | None, unit: str | None) -> tuple[pd.DataFrame, float | None, str, str]:
    try:
        raw = pd.read_csv(p, comment="#", skipinitialspace=True, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise _err(p, "empty file") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise _err(p, f"not a readable CSV file: {' '.join(str(exc).split())}") from None
    cols = {c.strip().lower(): c for c in raw.columns}
    idc = next((cols[n] for n in _ID_NAMES if n in cols), None)
    frc = cols.get("frame")
    tc = next((cols[n] for n in _T_NAMES if n in cols), None)
    missing = [n for n, c in (("id", idc), ("x", cols.get("x")), ("y", cols.get("y"))) if c is None]
    if frc is None and tc is None:
        missing.append("frame or t")
    if missing:
        raise _err(p, f"missing column(s) {', '.join(missing)}; the header must name id, frame (or t), x, y "
                      f"(found: {', '.join(map(str, raw.columns))})")
    time_col = "frame" if frc is not None else "t"
    if time_col == "t" and fps is not None:
        raise ValueError(f"--fps: {p} gives times (column {tc!r}); --fps applies to frame numbers only")
    if time_col == "frame" and fps is None:
        raise _err(p, "no frame rate: the file gives frame numbers; give --fps F")
    if unit is None:
        raise _err(p, "a CSV file does not state its length unit; give --unit m|cm|mm")
    src = {"id": idc, "x": cols["x"], "y": cols["y"], time_col: frc if time_col == "frame" else tc}
    df = pd.DataFrame(index=raw.index)
    for name, c in src.items():
        text = raw[c].astype(str).str.strip()
        num = pd.to_numeric(text, errors="coerce")
        bad = num.isna() & ~text.str.lower().isin(("nan", "", "inf", "-inf"))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise _err(p, f"column {name!r}: {text.iloc[i]!r} in data row {i + 1} is not a number")
        if name in ("id", "frame"):
            if num.isna().any():
                i = int(np.flatnonzero(num.isna().to_numpy())[0])
                raise _err(p, f"column {name!r}: missing or NaN in data row {i + 1}")
            v = num.to_numpy(float)
            frac = v != np.floor(v)
            if frac.any():
                i = int(np.flatnonzero(frac)[0])
                raise _err(p, f"column {name!r}: {text.iloc[i]!r} in data row {i + 1} is not a whole number")
            # before the cast: 1e20 would wrap to another id (one person split in two)
            _check_whole_range(p, name, v, ID_MAX if name == "id" else FRAME_MAX, text)
            num = num.astype(np.int64)
        df[name] = num
    return df, fps, unit, time_col


def _load_pedpy_binary(p: Path, fmt: str, fps: float | None, unit: str | None):
    import pedpy

    if unit not in (None, "m"):
        raise ValueError(f"--unit {unit}: {fmt} files are in metres; leave --unit out")
    load = (pedpy.load_trajectory_from_jupedsim_sqlite if fmt == "jupedsim"
            else pedpy.load_trajectory_from_ped_data_archive_hdf5)
    try:
        traj = load(trajectory_file=p)
    except Exception as exc:
        raise _err(p, f"PedPy could not read it as {fmt}: {' '.join(str(exc).split())}") from None
    file_fps = _check_file_fps(p, traj.frame_rate, "frame rate")
    if fps is not None and fps != file_fps:
        raise ValueError(f"--fps {fps:g}: differs from the file's frame rate ({file_fps:g}); "
                         "leave --fps out")
    wa = None
    stored = True
    if fmt == "hdf5":
        import h5py

        with h5py.File(p, "r") as fh:
            stored = "wkt_geometry" in fh.attrs
    if stored:
        wl = (pedpy.load_walkable_area_from_jupedsim_sqlite if fmt == "jupedsim"
              else pedpy.load_walkable_area_from_ped_data_archive_hdf5)
        try:
            wa = wl(trajectory_file=p).polygon
        except Exception as exc:
            if fmt == "hdf5":  # the file states a walkable area and it is not one: never drop it silently
                msg = " ".join(str(exc).split())[:160]
                raise _err(p, f"its wkt_geometry is not a valid walkable area ({msg}); fix it or remove the "
                              "attribute (then give --walkable-area)") from None
            wa = None  # a JuPedSim file without geometry rows: the shells are not bounded
    return traj.data[["id", "frame", "x", "y"]].reset_index(drop=True), file_fps, wa


@dataclass(frozen=True)
class Loaded:
    """What a format's loader read, before the common checks: ``table`` with columns ``id``,
    ``frame`` (or ``t`` in s, ``time_col``), ``x``, ``y`` in file order; its ``fps`` (None with
    times), length ``unit``; ``metres``: the lengths are already metres (PedPy converted them);
    the file's own ``walkable_area`` (shapely, metres) or None, and where it came from
    (``walkable_source``; None: the trajectory file itself)."""

    table: pd.DataFrame
    fps: float | None
    unit: str
    time_col: str = "frame"
    metres: bool = False
    walkable_area: object | None = None
    walkable_source: str | None = None


@dataclass(frozen=True)
class Format:
    """A trajectory format: ``load(path, fps, unit) -> Loaded`` (raises one ``ValueError`` line),
    the leading bytes that identify it (``magic``; None: a text format, told apart by content) and
    whether a file states its length unit (``states_unit(path)``; grains need none)."""

    load: Callable[[Path, float | None, str | None], Loaded]
    states_unit: Callable[[Path], bool]
    magic: bytes | None = None


def _petrack(p: Path, fps, unit) -> Loaded:
    df, fps, unit = _load_petrack(p, fps, unit)
    return Loaded(df, fps, unit, metres=True)


def _csv(p: Path, fps, unit) -> Loaded:
    df, fps, unit, time_col = _load_csv(p, fps, unit)
    return Loaded(df, fps, unit, time_col=time_col)


def _jupedsim(p: Path, fps, unit) -> Loaded:
    df, fps, wa = _load_pedpy_binary(p, "jupedsim", fps, unit)
    return Loaded(df, fps, "m", metres=True, walkable_area=wa)


def _hdf5(p: Path, fps, unit) -> Loaded:
    df, fps, wa = _load_pedpy_binary(p, "hdf5", fps, unit)
    return Loaded(df, fps, "m", metres=True, walkable_area=wa)


# ---------------------------------------------------------------------------------------------
# the simulators' formats PedPy reads (issue 27): Vadere, Pathfinder CSV/JSON, crowd:it, Viswalk
# ---------------------------------------------------------------------------------------------

#: largest share of a person's steps off the frame grid PedPy's whole frame rate puts them on
#: (rounding 1 / step to a whole number makes 0-frame or 2-frame steps; below this the clock is
#: off by less than 0.5 %)
CLOCK_TOLERANCE = 0.005
_GZIP_MAGIC = b"\x1f\x8b"


def _pedpy_error(p: Path, what: str, exc: Exception) -> ValueError:
    msg = " ".join(str(exc).split())
    return _err(p, f"PedPy could not read it as {what}: {msg[:300]}")


def _metres_only(fmt: str, unit: str | None) -> None:
    if unit not in (None, "m"):
        raise ValueError(f"--unit {unit}: PedPy reads {fmt} files in metres; leave --unit out")


def _check_clock(p: Path, fmt: str, df: pd.DataFrame, fps: float) -> None:
    """The times of a time-stamped format on PedPy's frames: PedPy takes fps = round(1 / mean
    step) (a whole number) and frame = round(t fps); a step that is not 1/n s puts two positions on
    one frame or skips frames, and the times frame / fps drift from the file's."""
    fps = _check_file_fps(p, fps, f"frame rate (PedPy's round(1 / mean time step) of the {fmt} times)")
    d = df.sort_values(["id", "frame"], kind="stable").groupby("id", sort=False)["frame"].diff().dropna()
    steps = d.to_numpy(np.int64)
    if steps.size == 0:
        return
    if (steps == 0).any():
        i = int(np.flatnonzero(steps == 0)[0])
        raise _err(p, f"two positions of person {df.loc[d.index[i], 'id']} fall on one frame at PedPy's "
                      f"{fps:g} fps (its whole-number frame rate of these times): the time step is not 1/n s; "
                      "allowed: times every 1/n s (n whole, e.g. 0.1 s or 0.25 s)")
    vals, counts = np.unique(steps, return_counts=True)
    m = int(vals[np.argmax(counts)])
    off = float(np.mean((steps != m) & (steps < 3 * m)))
    if off > CLOCK_TOLERANCE:
        raise _err(p, f"the times are not on PedPy's frames of 1/{fps:g} s ({off:.1%} of a person's steps are "
                      f"not {m} frame(s): PedPy rounds the frame rate 1 / mean step to a whole number); allowed: "
                      "times every 1/n s (n whole, e.g. 0.1 s or 0.25 s)")


def _sibling_area(p: Path, pattern: str, fmt: str):
    """The walkable area of the one geometry file ``pattern`` beside ``p`` (a Vadere output
    directory holds its scenario, a crowd:it project its floor); (None, None) if there is none or
    more than one."""
    found = sorted(q for q in p.parent.glob(pattern) if q.is_file())
    if len(found) != 1:
        return None, None
    return read_walkable_area(found[0]), f"{found[0]} (the {fmt} geometry beside the trajectories)"


def _vadere(p: Path, fps, unit) -> Loaded:
    """Vadere's ``postvis.traj`` (``pedestrianId simTime startX startY ...``, space separated,
    event-driven times): resampled by PedPy at ``--fps`` (required)."""
    import pedpy

    _metres_only("Vadere", unit)
    if fps is None:
        raise _err(p, "no frame rate: Vadere writes event-driven times; give --fps F to sample the trajectories "
                      "at F frames per second (PedPy interpolates)")
    try:
        traj = pedpy.load_trajectory_from_vadere(trajectory_file=p, frame_rate=float(fps))
    except Exception as exc:  # PedPy's LoadTrajectoryError, parser errors
        raise _pedpy_error(p, "Vadere trajectories", exc) from None
    wa, src = _sibling_area(p, "*.scenario", "Vadere")
    return Loaded(traj.data[["id", "frame", "x", "y"]].reset_index(drop=True), float(fps), "m", metres=True,
                  walkable_area=wa, walkable_source=src)


def _pathfinder_units(p: Path) -> None:
    """Pathfinder CSV's second line gives the columns' units; PedPy reads x, y as metres."""
    import csv

    with p.open(encoding="utf-8-sig", errors="replace", newline="") as fh:
        rows = [r for _, r in zip(range(2), csv.reader(fh))]
    if len(rows) < 2:
        return
    head, units = [c.strip() for c in rows[0]], [c.strip() for c in rows[1]]
    for col in ("x", "y"):
        if col in head and head.index(col) < len(units):
            u = units[head.index(col)]
            if u and not _is_number(u) and u != "m":
                raise _err(p, f"the unit line gives {col} in {u!r}; PedPy reads Pathfinder CSV in metres "
                              "(export the trajectories in m)")


def _timed(p: Path, what: str, load, fps, unit) -> Loaded:
    """A time-stamped format read by PedPy (its frame rate from the times, checked)."""
    _metres_only(what, unit)
    try:
        traj = load(trajectory_file=p)
    except Exception as exc:
        raise _pedpy_error(p, what, exc) from None
    df = traj.data[["id", "frame", "x", "y"]].reset_index(drop=True)
    _check_clock(p, what, df, float(traj.frame_rate))
    f = float(traj.frame_rate)
    if fps is not None and fps != f:
        raise ValueError(f"--fps {fps:g}: differs from the frame rate of the file's times ({f:g}); leave --fps out")
    return Loaded(df, f, "m", metres=True)


def _pathfinder_csv(p: Path, fps, unit) -> Loaded:
    import pedpy

    _pathfinder_units(p)
    return _timed(p, "Pathfinder CSV", pedpy.load_trajectory_from_pathfinder_csv, fps, unit)


def _pathfinder_json(p: Path, fps, unit) -> Loaded:
    import pedpy

    return _timed(p, "Pathfinder JSON", pedpy.load_trajectory_from_pathfinder_json, fps, unit)


def _crowdit(p: Path, fps, unit) -> Loaded:
    """crowd:it CSV (``pedID,time,posX,posY``, also gzip-compressed as ``*.gz``); its floor
    geometry (``*.floor`` beside it) as the walkable area."""
    import pedpy

    got = _timed(p, "crowd:it CSV", pedpy.load_trajectory_from_crowdit, fps, unit)
    wa, src = _sibling_area(p, "*.floor", "crowd:it")
    return Loaded(got.table, got.fps, "m", metres=True, walkable_area=wa, walkable_source=src)


def _viswalk(p: Path, fps, unit) -> Loaded:
    import pedpy

    return _timed(p, "Viswalk", pedpy.load_trajectory_from_viswalk, fps, unit)


def _sniff_text(p: Path) -> str | None:
    """A simulator's text format by its header: Viswalk's ``$VISION``, Pathfinder's JSON object or
    CSV unit line, Vadere's ``pedestrianId simTime`` columns, crowd:it's ``pedID, posX, posY``."""
    import csv
    import gzip

    with p.open("rb") as fh:
        gz = fh.read(2) == _GZIP_MAGIC
    opener = gzip.open if gz else open
    lines = []
    try:
        with opener(p, "rt", encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                if line.strip():
                    lines.append(line.strip())
                if len(lines) >= 40:
                    break
    except (OSError, EOFError) as exc:
        raise _err(p, f"cannot read ({exc})") from None
    if not lines:
        return None
    found = None
    if lines[0].startswith(("{", "[")):
        found = "pathfinder-json"
    elif lines[0].startswith("$VISION") or any(ln.startswith("$PEDESTRIAN") for ln in lines):
        found = "viswalk"
    else:
        data = [ln for ln in lines if not ln.startswith("#")]
        if data and "pedestrianId" in data[0] and "simTime" in data[0]:
            found = "vadere"
        elif data:
            head = {c.strip() for c in next(csv.reader([data[0]]))}
            if {"pedID", "posX", "posY"} <= head:
                found = "crowdit"
            elif {"id", "t", "x", "y"} <= head and len(data) > 1:
                row = next(csv.reader([data[1]]))
                cols = [c.strip() for c in next(csv.reader([data[0]]))]
                t = row[cols.index("t")].strip() if cols.index("t") < len(row) else ""
                if not _is_number(t):  # the unit line ("s", "", "m", ...)
                    found = "pathfinder-csv"
    if gz and found != "crowdit":
        raise _err(p, "gzip-compressed: egress reads compressed crowd:it files only; decompress it first")
    if gz and p.suffix.lower() != ".gz":
        raise _err(p, "gzip-compressed but not named *.gz (PedPy decompresses by the name); rename it")
    return found


#: format name -> :class:`Format`. A new format: its loader function and one entry here.
LOADERS: dict[str, Format] = {
    "petrack": Format(_petrack, states_unit=lambda p: _header(p)[1] is not None),
    "csv": Format(_csv, states_unit=lambda p: False),
    "jupedsim": Format(_jupedsim, states_unit=lambda p: True, magic=_SQLITE_MAGIC),
    "hdf5": Format(_hdf5, states_unit=lambda p: True, magic=_HDF5_MAGIC),
    "vadere": Format(_vadere, states_unit=lambda p: True),
    "pathfinder-csv": Format(_pathfinder_csv, states_unit=lambda p: True),
    "pathfinder-json": Format(_pathfinder_json, states_unit=lambda p: True),
    "crowdit": Format(_crowdit, states_unit=lambda p: True),
    "viswalk": Format(_viswalk, states_unit=lambda p: True),
}
FORMATS = ("auto", *LOADERS)


def _check_unit(unit) -> str | None:
    if unit is None:
        return None
    if unit not in UNITS:
        raise ValueError(f"--unit: {unit!r}; allowed: one of {', '.join(UNITS)}")
    return unit


def _check_diameter(kind: str, diameter) -> float | None:
    if kind not in KINDS:
        raise ValueError(f"--kind: {kind!r}; allowed: one of {', '.join(KINDS)}")
    if kind == "pedestrians":
        if diameter is not None:
            raise ValueError("--diameter: applies only with --kind grains")
        return None
    if diameter is None:
        raise ValueError("--diameter: required with --kind grains (the grain diameter, in the file's length unit)")
    d = float(diameter)
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"--diameter: {diameter!r}; allowed: a number > 0 (the file's length unit)")
    return d


def load_record(path: str | Path, *, fmt: str = "auto", fps: float | None = None, unit: str | None = None,
                kind: str = "pedestrians", diameter: float | None = None) -> OwnRecord:
    """Read and check a trajectory file (module docstring): one ``ValueError`` line on bad data.

    Pedestrians: lengths in metres. Grains: lengths in diameters (``diameter`` in the file's unit;
    the unit need not be known)."""
    p = Path(path)
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r}; allowed: one of {', '.join(FORMATS)}")
    fps = _check_fps(fps)
    unit = _check_unit(unit)
    diameter = _check_diameter(kind, diameter)
    detected = detect_format(p)
    if fmt == "auto":
        fmt = detected
    elif fmt != detected and (LOADERS[fmt].magic is not None or LOADERS[detected].magic is not None):
        raise _err(p, f"--format {fmt}: the file's content is {detected}")
    # grains: lengths are divided by the diameter, so an unstated unit does not matter (read as "m")
    unknown_unit = kind == "grains" and unit is None and not LOADERS[fmt].states_unit(p)
    if unknown_unit:
        unit = "m"
    got = LOADERS[fmt].load(p, fps, unit)
    df, fps, unit, time_col, wa = got.table, got.fps, got.unit, got.time_col, got.walkable_area
    df = _frame_table(p, df, time_col=time_col)
    if wa is not None and _far_vertex(wa) is not None:
        raise _err(p, f"its walkable area's vertex {_far_vertex(wa)} is out of range; allowed: |x|, |y| <= "
                      f"{COORD_MAX:.0e} (as for the trajectories)")
    if time_col == "frame":
        pos = _from_frames(p, df, fps)
    else:
        # times given: frame = rank of the time among all times (the crossing rule needs the order)
        t = df["t"].to_numpy(float)
        frame = np.unique(t, return_inverse=True)[1].astype(np.int64)
        pos = pd.DataFrame({"particle": df["id"].to_numpy(np.int64), "frame": frame, "t": t,
                            "x": df["x"].to_numpy(float), "y": df["y"].to_numpy(float)})
        pos = pos.sort_values(["particle", "frame"], kind="stable").reset_index(drop=True)
    if not got.metres and UNITS[unit] != 1.0:
        pos["x"] = pos["x"] * UNITS[unit]
        pos["y"] = pos["y"] * UNITS[unit]
    # now in metres (PedPy converts cm; PeTrack mm is scaled in _load_petrack, CSV here)
    if kind == "grains":
        d_m = diameter * UNITS[unit]
        pos["x"] = pos["x"] / d_m
        pos["y"] = pos["y"] / d_m
        scale = 1.0 / diameter  # file unit -> diameters
        if wa is not None:
            import shapely.affinity

            wa = shapely.affinity.scale(wa, xfact=1 / d_m, yfact=1 / d_m, origin=(0.0, 0.0))
    else:
        scale = UNITS[unit]
    pos.attrs["fps"] = fps
    return OwnRecord(positions=pos, fps=fps, format=fmt, unit="file unit" if unknown_unit else unit, scale=scale,
                     length="d" if kind == "grains" else "m", walkable_area=wa,
                     walkable_source=(got.walkable_source or f"{fmt} file") if wa is not None else None, path=p)


def _xml_root(p: Path) -> str | None:
    import xml.etree.ElementTree as ET

    try:
        for _, elem in ET.iterparse(p, events=("start",)):
            return elem.tag
    except ET.ParseError:
        return None
    return None


#: margin (m) by which a Vadere scenario's area grows when its obstacles touch the bounding box
#: (PedPy refuses them at 0; its user guide uses 1e-3)
VADERE_MARGIN = 1e-3


def _vadere_area(p: Path):
    """The walkable area of a Vadere scenario file (JSON: ``scenario.topography``), by PedPy."""
    import json

    import pedpy

    try:
        data = json.loads(p.read_text(encoding="utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"--walkable-area {p}: not a JSON file ({exc})") from None
    if not (isinstance(data, dict) and isinstance(data.get("scenario"), dict)
            and "topography" in data["scenario"]):
        raise ValueError(f"--walkable-area {p}: a JSON file without scenario.topography; allowed: a Vadere "
                         "scenario file")
    try:
        try:
            return pedpy.load_walkable_area_from_vadere_scenario(p).polygon
        except Exception as exc:
            if "touch the bound" not in str(exc):
                raise
            # obstacles on the bounding box: PedPy's user guide reads its demo scenario with a 1 mm margin
            return pedpy.load_walkable_area_from_vadere_scenario(p, margin=VADERE_MARGIN).polygon
    except Exception as exc:
        raise ValueError(f"--walkable-area {p}: PedPy could not read it as a Vadere scenario "
                         f"({' '.join(str(exc).split())[:200]})") from None


def read_walkable_area(path: str | Path, *, scale: float = 1.0):
    """The walkable area of a WKT file (``POLYGON (...)``), a JuPedSim/JPSreport geometry XML (the
    union of its closed subrooms), a JuPedSim SQLite file, a Vadere scenario (JSON) or a crowd:it
    floor (XML; its walls become holes in their bounding box), as a shapely Polygon scaled by
    ``scale`` (file unit -> analysis length). Anything but one valid polygon of positive area is
    refused."""
    import shapely
    import shapely.affinity

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--walkable-area {p}: no such file")
    if p.stat().st_size == 0:
        raise ValueError(f"--walkable-area {p}: empty file")
    with p.open("rb") as fh:
        head = fh.read(16)
    xml_scale = 1.0
    if head.startswith(_SQLITE_MAGIC):
        import pedpy

        try:
            geom = pedpy.load_walkable_area_from_jupedsim_sqlite(trajectory_file=p).polygon
        except Exception as exc:
            raise ValueError(f"--walkable-area {p}: no walkable area in this SQLite file ({exc})") from None
    else:
        text = p.read_text(encoding="utf-8-sig", errors="replace").strip()
        if text.startswith("{"):
            geom = _vadere_area(p)
        elif text.startswith("<") and _xml_root(p) == "floor":
            import pedpy

            try:
                geom = pedpy.load_walkable_area_from_crowdit(geometry_file=p).polygon
            except Exception as exc:
                raise ValueError(f"--walkable-area {p}: PedPy could not read it as a crowd:it floor "
                                 f"({' '.join(str(exc).split())[:200]})") from None
        elif text.startswith("<"):
            from discrete.geometry import read_geometry_xml

            try:
                g = read_geometry_xml(p)
            except ValueError as exc:
                raise ValueError(f"--walkable-area {exc}") from None
            if not g.subrooms:
                raise ValueError(f"--walkable-area {p}: no closed subroom polygon in this geometry XML")
            geom = shapely.union_all([shapely.Polygon(s) for s in g.subrooms])
            # read_geometry_xml already converted to metres; the caller's scale is per file unit
            xml_scale = 1.0 / UNITS.get(g.unit, 1.0)
        else:
            try:
                geom = shapely.from_wkt(text)
            except Exception as exc:
                msg = " ".join(str(exc).split())[:120]
                raise ValueError(f"--walkable-area {p}: not a WKT geometry ({msg})") from None
    return _checked_polygon(geom, str(p), scale * xml_scale)


def _checked_polygon(geom, label: str, f: float):
    """One valid polygon of positive area, scaled by ``f`` (else one line naming ``label``)."""
    import shapely
    import shapely.affinity

    if geom is None or geom.geom_type != "Polygon":
        kind = "nothing" if geom is None else geom.geom_type
        raise ValueError(f"--walkable-area {label}: is a {kind}; allowed: one polygon (WKT POLYGON or the closed "
                         "subrooms of a geometry XML)")
    if not geom.is_valid or geom.area <= 0:
        raise ValueError(f"--walkable-area {label}: the polygon is invalid or has no area "
                         f"({shapely.is_valid_reason(geom)})")
    far = _far_vertex(geom)
    if far is not None:
        raise ValueError(f"--walkable-area {label}: vertex {far} is out of range; allowed: |x|, |y| <= "
                         f"{COORD_MAX:.0e} (as for the trajectories)")
    return shapely.affinity.scale(geom, xfact=f, yfact=f, origin=(0.0, 0.0)) if f != 1.0 else geom


def _far_vertex(geom) -> str | None:
    """The first vertex of ``geom`` beyond :data:`COORD_MAX` (its area overflows to inf and the
    measured rho_max to NaN), as text, else None."""
    import shapely

    xy = shapely.get_coordinates(geom)
    far = ~(np.abs(xy) <= COORD_MAX).all(axis=1)
    return f"({xy[far][0][0]:g}, {xy[far][0][1]:g})" if far.any() else None


def walkable_area_from_wkt(text: str, *, scale: float = 1.0):
    """A walkable area given as WKT text on the command line (``POLYGON ((...))``), checked as
    :func:`read_walkable_area` checks a file's, scaled by ``scale``."""
    import shapely

    shown = text if len(text) <= 40 else text[:37] + "..."
    try:
        geom = shapely.from_wkt(text)
    except Exception as exc:
        msg = " ".join(str(exc).split())[:120]
        raise ValueError(f"--walkable-area {shown!r}: not a WKT geometry and no such file ({msg})") from None
    return _checked_polygon(geom, repr(shown), scale)
