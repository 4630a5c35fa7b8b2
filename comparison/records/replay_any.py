"""Replay any recorded bottleneck flow (issue 27): a Record's room, entries and measured passages
as the inputs of a crowd replay.

``egress replay FILE`` and the three shipped replay scenes go through these functions: the room
(:class:`Room`: walls, the model's exit line, the measurement line, the direction of passage) is
built from a walkable area (:func:`room_from_area`) or given by a shipped experiment; the people
(:func:`replay_inputs`) enter where and when the record first shows them, on the record's own
clock shifted to start at 0 (:class:`ReplayInputs` keeps the shift, so simulated passages go back
to the record's clock, frame / fps); the measured passages are the record's escape events (the
first crossing of the exit line, PedPy's rule). Everything here reads plain arrays, DataFrames
and a :class:`comparison.records.record.Record` and returns the same.

Rules, each checked before any simulation and refused with one line (a ``ValueError``):

- the exit line must touch the walkable area;
- an entry (a first position) further than :data:`ENTRY_TOLERANCE` outside the walkable area (in
  a wall, an obstacle or beyond the area's edge) is refused; a closer one is moved onto the area,
  and every entry is then moved :data:`CLEARANCE` off the walls (:func:`push_from_walls`);
- people first seen beyond the exit line (on its downstream side) who cross it are walking against
  the direction of passage: the record is refused (the replay simulates one direction); those who
  never cross it are left out (they had passed before the recording began, or walk elsewhere);
- people who cross the line more than once are kept: their first passage is the measured one
  (PedPy's ``compute_n_t``) and the replay counts how many did (``n_recrossing``);
- people entering from any side of the room upstream of the line enter there (a later entrant
  waits until its spot is free, :func:`discrete.social_force.run`).

Walls from a walkable area (:func:`room_from_area`): the edges of its outline and of its holes,
opened where the people leave: the part of each edge inside the box that the exit line's part in
the area (:func:`exit_opening`, the model's exit) sweeps :data:`OPEN_DEPTH` downstream, if the
edge runs more along the line than across it (the edge the line lies on, a wall across the way
out just behind it); walls along the way out stay. The whole exit line measures the passages.

Units: metres, seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, TIME
from comparison.records.replay import entry_gaps, push_from_walls  # one entry-gap rule and one wall push for both replay paths

__all__ = ["Segment", "Room", "ReplayInputs", "OPEN_DEPTH", "ENTRY_TOLERANCE", "CLEARANCE", "TAIL_S",
           "area_walls", "open_exit", "exit_opening", "room_from_area", "first_sightings", "entry_gaps", "push_from_walls",
           "move_into_area", "line_passages", "replay_inputs", "to_record_clock"]

Segment = tuple[tuple[float, float], tuple[float, float]]

#: depth (m) behind the exit line within which walls across the way out are opened: the model
#: removes a person 0.5 m past its exit line (``numerics.removal_distance``), plus a body
OPEN_DEPTH = 1.0
#: first positions at most this far (m) outside the walkable area are moved onto it (a head
#: tracked over a wall's edge); further out they are refused
ENTRY_TOLERANCE = 0.25
#: distance (m) the entries are moved off the walls (a body radius; the shipped replays')
CLEARANCE = 0.25
#: simulated time after the record's last frame (s)
TAIL_S = 20.0
#: collinearity tolerance (m) of a wall and the exit line
_TOL = 1e-3


@dataclass(frozen=True)
class Room:
    """The room of a replay (metres).

    walls : wall segments. door : the model's exit line (a person is removed 0.5 m past it).
    measure_line : the line whose first crossings are the passages (the record's exit line).
    outward : unit direction of passage. width_m : the exit's width. geometry_xml : a JuPedSim
    geometry file the walls came from, or None. area : the walkable area (shapely) the entries
    are checked against, or None (a shipped room whose walls are given). method : how it was built.
    """

    walls: tuple[Segment, ...]
    door: Segment
    measure_line: Segment
    outward: tuple[float, float]
    width_m: float
    geometry_xml: str | None = None
    area: Any = field(default=None, compare=False)
    method: str = ""


@dataclass(frozen=True)
class ReplayInputs:
    """What a replay needs of a record, on the replay's clock (record time - ``t0``).

    setup : the fields of :class:`comparison.records.replay.ExperimentSetup` (name, width_m, walls,
        geometry_xml, measure_line, exit_line, ids, start_xy, entry_t, entry_nn, fps, exp_times,
        duration). passers : indices (into ``setup["ids"]``) of the people who pass in the record.
    t0, frame0 : the record's first time and frame (the replay's 0). notes : what was left out or
    moved, one sentence each. counts : people in the record, replayed, left out, moved onto the
    area, crossing more than once.
    """

    setup: dict
    passers: np.ndarray
    t0: float
    frame0: int
    notes: tuple[str, ...] = ()
    counts: Mapping[str, int] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# walls
# ---------------------------------------------------------------------------------------------

def area_walls(area) -> list[Segment]:
    """The edges of a shapely polygon's outline and holes as wall segments."""
    from discrete.geometry import polygon_segments

    out: list[Segment] = []
    for ring in (area.exterior, *area.interiors):
        for x1, y1, x2, y2 in polygon_segments(np.asarray(ring.coords)):
            out.append(((float(x1), float(y1)), (float(x2), float(y2))))
    return out


def _frame(line: Segment, outward) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    (x1, y1), (x2, y2) = line
    c = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
    u = np.array([x2 - x1, y2 - y1], float)
    half = float(np.hypot(*u)) / 2
    return c, u / (2 * half), np.asarray(outward, float), half


def open_exit(walls: Sequence[Segment], line: Segment, outward, *, depth: float = OPEN_DEPTH,
              tol: float = _TOL) -> list[Segment]:
    """``walls`` with the way out opened: the part of each wall inside the box that ``line``
    sweeps ``depth`` downstream (along ``outward``; from ``tol`` upstream) is cut out if the wall
    runs more along the line than across it (the edge the line lies on, a wall across the way out
    behind it). Walls along the way out (the sides of a bottleneck) stay whole."""
    c, u, n, half = _frame(line, outward)
    lo = np.array([-half, -tol])
    hi = np.array([half, depth])
    out: list[Segment] = []
    for a, b in walls:
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        d = pb - pa
        length = float(np.hypot(*d))
        if length == 0:
            continue
        if abs(d @ n) > abs(d @ u):  # across the line: along the way out, a side wall
            out.append((tuple(map(float, pa)), tuple(map(float, pb))))
            continue
        # the wall in the line's frame (a along the line, s downstream); clip [0, 1] to the box
        qa = np.array([(pa - c) @ u, (pa - c) @ n])
        dq = np.array([d @ u, d @ n])
        t0, t1 = 0.0, 1.0
        for k in range(2):
            if abs(dq[k]) < 1e-15:
                if qa[k] < lo[k] or qa[k] > hi[k]:
                    t0, t1 = 1.0, 0.0
                continue
            ta, tb = (lo[k] - qa[k]) / dq[k], (hi[k] - qa[k]) / dq[k]
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 >= t1:  # outside the box
            out.append((tuple(map(float, pa)), tuple(map(float, pb))))
            continue
        for s0, s1 in ((0.0, t0), (t1, 1.0)):
            if (s1 - s0) * length > 1e-9:
                out.append((tuple(map(float, pa + s0 * d)), tuple(map(float, pa + s1 * d))))
    return out


def exit_opening(area, line: Segment) -> Segment:
    """The part of ``line`` where the people leave the walkable area: the stretch where the area
    lies on both sides of the line (from the first to the last such point), else, a line drawn
    on the area's edge, the stretch on the edge. A measurement line drawn wider than the door
    (Wuppertal: 0.8 m in front of a 0.5 m bottleneck) reaches along the front wall; its part
    inside the room is the opening. Refused if the line does not meet the area along a stretch."""
    import shapely

    (x1, y1), (x2, y2) = line
    seg = shapely.LineString(line)
    length = math.dist(*line)
    u = np.array([x2 - x1, y2 - y1]) / length

    def span(geom) -> tuple[float, float]:
        pts = np.asarray(shapely.get_coordinates(geom), float)
        if geom.is_empty or len(pts) == 0:
            return 0.0, 0.0
        a = (pts - np.array([x1, y1])) @ u
        return float(np.clip(a.min(), 0, length)), float(np.clip(a.max(), 0, length))

    eps = 1e-7
    a_lo, a_hi = span(area.buffer(-eps).intersection(seg))  # inside, off the edges
    if a_hi - a_lo >= _TOL:
        a_lo, a_hi = max(0.0, a_lo - eps), min(length, a_hi + eps)
    else:
        a_lo, a_hi = span(area.buffer(eps).intersection(seg))  # along the edge
    if a_hi - a_lo < _TOL:
        b = area.bounds
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: lies outside the walkable area "
                         f"(x in [{b[0]:.4g}, {b[2]:.4g}], y in [{b[1]:.4g}, {b[3]:.4g}])")
    if a_lo <= 2 * eps and a_hi >= length - 2 * eps:
        return line
    p_lo, p_hi = np.array([x1, y1]) + a_lo * u, np.array([x1, y1]) + a_hi * u
    return (float(p_lo[0]), float(p_lo[1])), (float(p_hi[0]), float(p_hi[1]))


def room_from_area(area, exit_line: Segment, outward, *, depth: float = OPEN_DEPTH, source: str = "") -> Room:
    """The room of a walkable area (a shapely Polygon, holes = obstacles): its edges as walls,
    opened at the exit (:func:`open_exit`) along the part of the exit line inside the area
    (:func:`exit_opening`), which is the model's exit (people aim at it and are removed past
    it); the whole exit line is the measurement line (the record's passages are its crossings)."""
    line = ((float(exit_line[0][0]), float(exit_line[0][1])), (float(exit_line[1][0]), float(exit_line[1][1])))
    door = exit_opening(area, line)
    walls = open_exit(area_walls(area), door, outward, depth=depth)
    clipped = "" if door == line else f", the exit line's part inside the area ({math.dist(*door):.3g} m) its exit"
    return Room(walls=tuple(walls), door=door, measure_line=line, outward=tuple(map(float, outward)),
                width_m=float(math.dist(*door)), area=area,
                method=f"the walkable area's edges{' (' + source + ')' if source else ''}, opened {depth:g} m behind "
                       f"the exit line{clipped}")


# ---------------------------------------------------------------------------------------------
# entries
# ---------------------------------------------------------------------------------------------

def first_sightings(positions: pd.DataFrame) -> pd.DataFrame:
    """Each person's first row (``frame, t, x, y``), indexed by particle in ascending order."""
    return positions.groupby(PARTICLE, sort=True).first()


def move_into_area(xy: np.ndarray, ids: np.ndarray, area, *, tolerance: float = ENTRY_TOLERANCE,
                   what: str = "the walkable area") -> tuple[np.ndarray, int]:
    """Entries outside ``area`` by at most ``tolerance`` moved onto it (its nearest point, 1 mm
    inside); any further out refused with one line. Returns (positions, number moved)."""
    import shapely
    from shapely.ops import nearest_points

    pts = shapely.points(xy[:, 0], xy[:, 1])
    inside = shapely.covers(area, pts)
    if inside.all():
        return xy, 0
    out = np.flatnonzero(~inside)
    dist = shapely.distance(area, pts[out])
    far = out[dist > tolerance]
    if far.size:
        k = int(far[0])
        dk = float(shapely.distance(area, pts[k]))
        raise ValueError(f"{what}: {far.size} of {len(xy)} people are first seen outside it (in a wall, an obstacle "
                         f"or beyond its edge), more than {tolerance:g} m (first: person {int(ids[k])} at "
                         f"({xy[k, 0]:.3f}, {xy[k, 1]:.3f}), {dk:.3g} m outside); allowed: an area that holds every "
                         "entry (another --walkable-area, or the file's unit?)")
    inner = area.buffer(-_TOL)
    moved = np.array(xy, float, copy=True)
    for k in out:
        q = shapely.ops.nearest_points(inner if not inner.is_empty else area, pts[k])[0]
        moved[k] = (q.x, q.y)
    return moved, int(out.size)


def line_passages(positions: pd.DataFrame, line: Segment, outward) -> pd.DataFrame:
    """Every crossing of ``line`` (PedPy's rule, :func:`discrete.extraction.line_crossings`) with
    ``forward`` = True when it goes along ``outward``."""
    from discrete.extraction import line_crossings

    cr = line_crossings(positions, line)
    (x1, y1), (x2, y2) = line
    left = np.array([-(y2 - y1), x2 - x1])  # the side s_end > 0 of the crossing rule
    cr["forward"] = (cr["side"].to_numpy() > 0) == (left @ np.asarray(outward, float) > 0)
    return cr.drop(columns="side")


def replay_inputs(record, room: Room, *, clearance: float = CLEARANCE, tail_s: float = TAIL_S,
                  adjust: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
                  name: str | None = None) -> ReplayInputs:
    """The people, passages and clock of a replay of ``record`` (a
    :class:`comparison.records.record.Record` with positions and an fps) in ``room``; the rules of
    the module docstring. ``adjust(xy, t)`` may move the entries before they are pushed off the
    walls (a shipped room's open sides); ``name`` names the setup (default: the record's source)."""
    pos = record.positions
    if pos is None:
        raise ValueError(f"{record.source}: no positions; a replay needs each person's first position")
    fps = record.units.fps
    if fps is None:
        raise ValueError(f"{record.source}: the file gives times, not frames; a replay samples the crowd at the "
                         "record's frame rate: give a file with frames (and --fps)")
    t0 = float(pos[TIME].min())
    frame0 = int(pos["frame"].min())
    first = first_sightings(pos)
    ids = first.index.to_numpy(np.int64)
    line, n = room.measure_line, np.asarray(room.outward, float)
    c = np.array([(line[0][0] + line[1][0]) / 2, (line[0][1] + line[1][1]) / 2])
    cr = line_passages(pos, line, n)
    by = cr.groupby(PARTICLE, sort=False)
    s0 = pd.Series((first[["x", "y"]].to_numpy(float) - c) @ n, index=ids)
    beyond = s0.to_numpy() >= 0  # first seen on the line's downstream side
    # walking against the flow: first seen downstream, then crossing the segment (a head that leans
    # over a jamb and crosses back, first seen upstream, is a tracking detail: kept)
    crossing = by["forward"].first()
    against = crossing[~crossing.to_numpy() & (s0.reindex(crossing.index).to_numpy() >= 0)]
    if len(against):
        pid = int(against.index[0])
        t_bad = float(cr.loc[cr[PARTICLE] == pid, TIME].iloc[0])
        raise ValueError(f"{record.source}: {len(against)} of {len(ids)} people come from beyond the exit line and "
                         f"cross it against the direction of passage (first: person {pid} at t = {t_bad:.4g} s): a "
                         "replay walks everybody one way; allowed: a record whose people all cross it the same way "
                         "(cut a bidirectional record to one direction, or move the exit line)")
    beyond &= ~np.isin(ids, crossing.index.to_numpy())  # left out: beyond the line and never crossing it
    notes: list[str] = []
    counts = {"people": int(len(ids))}
    if beyond.any():
        notes.append(f"{int(beyond.sum())} of {len(ids)} people are first seen beyond the exit line and never cross "
                     "it: left out (they had passed before the recording began, or walk elsewhere)")
    keep = ~beyond
    if not keep.any():
        raise ValueError(f"{record.source}: nobody is first seen before the exit line; allowed: a record whose "
                         "people walk up to the line and through it")
    first, ids = first[keep], ids[keep]
    n_cross = by.size()
    recross = int((n_cross.reindex(ids).fillna(0) > 1).sum())
    if recross:
        notes.append(f"{recross} people cross the exit line more than once: their first passage is the measured one "
                     "(PedPy's rule); the replay passes each once")
    xy = first[["x", "y"]].to_numpy(float).copy()
    t_in = first[TIME].to_numpy(float) - t0
    moved = 0
    if room.area is not None:
        xy, moved = move_into_area(xy, ids, room.area, what=f"--walkable-area ({record.geometry.method.get('walkable_area', 'the record')})")
        if moved:
            notes.append(f"{moved} entries up to {ENTRY_TOLERANCE:g} m outside the walkable area moved onto it")
    if adjust is not None:
        xy, t_in = adjust(xy, t_in)
    xy = push_from_walls(xy, room.walls, clearance)
    events = record.events
    passers = np.flatnonzero(np.isin(ids, events[PARTICLE].to_numpy()))
    exp_t = events.loc[events[PARTICLE].isin(ids), TIME].to_numpy(float) - t0
    setup = dict(name=name or record.source, width_m=float(room.width_m), walls=tuple(room.walls),
                 geometry_xml=room.geometry_xml, measure_line=room.measure_line, exit_line=room.door, ids=ids,
                 start_xy=xy, entry_t=t_in, entry_nn=entry_gaps(pos, first), fps=float(fps), exp_times=exp_t,
                 duration=float(pos[TIME].max()) - t0 + tail_s)
    counts.update(replayed=int(len(ids)), left_out=int(beyond.sum()), moved_onto_area=moved, recrossing=recross,
                  passing_in_record=int(len(passers)))
    return ReplayInputs(setup=setup, passers=passers, t0=t0, frame0=frame0, notes=tuple(notes), counts=counts)


def to_record_clock(table: pd.DataFrame, inputs: ReplayInputs) -> pd.DataFrame:
    """A simulated table (``particle`` = index into the replayed people, ``t`` on the replay's
    clock) on the record's: ``particle`` = the record's person id, ``frame`` = the record's frame
    (replay frame + frame0), ``t`` = frame / fps."""
    fps = inputs.setup["fps"]
    out = table.copy()
    frame = np.rint(out[TIME].to_numpy(float) * fps).astype(np.int64) + inputs.frame0
    out[PARTICLE] = inputs.setup["ids"][out[PARTICLE].to_numpy(np.int64)]
    if "frame" in out.columns:
        out["frame"] = frame
    else:
        out.insert(out.columns.get_loc(TIME), "frame", frame)
    out[TIME] = frame / fps
    return out
