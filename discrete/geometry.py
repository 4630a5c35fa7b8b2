"""Walls as line segments, an exit line, and readers for rooms of the social-force model.

A :class:`Geometry` is what :mod:`discrete.social_force` needs: straight wall segments
``walls[m] = (x1, y1, x2, y2)`` in metres, the exit line ``door = ((x1, y1), (x2, y2))`` with the
direction ``outward`` in which people pass it, and optionally the accessible region ``domain``
(a polygon, used for shell areas and for placing people) and a ``spawn`` polygon (where random
starting positions are drawn; default = ``domain``).

Sources:

- :func:`default_room`: the set-up of Helbing, Farkas & Vicsek (Nature 407, 487, 2000): a square
  room (15 m x 15 m by default) with a door in the middle of one wall and free space behind it.
- :func:`read_geometry_xml`: the JuPedSim/JPSreport geometry format (``<geometry><rooms><room>
  <subroom><polygon><vertex px= py=/>``), e.g. ``comparison/data/pedestrian_bottleneck/ao_300_geo.xml``;
  ``<obstacle>`` polygons become walls, ``<transition>``/``<crossing>`` lines are returned as
  door candidates.
- :func:`from_segments`: walls given directly.

Walls are thin (a segment has no inside); a leak is a person's centre crossing a segment, which
the model counts (``diagnostics["wall_crossings"]``).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["points_in_polygon", "Geometry", "XmlGeometry", "default_room", "from_segments", "read_geometry_xml", "segments_from_xml",
           "polygon_segments", "polygon_area", "separate_bodies"]

# Limits on geometry size, so a bad file is refused before any allocation.
MAX_SEGMENTS = 100_000
MAX_EXTENT_M = 10_000.0


def points_in_polygon(px, py, poly) -> np.ndarray:
    """Which points (px, py) lie inside ``poly`` ((m, 2), closed implicitly): the even-odd rule,
    vectorised over the points (a horizontal edge is never crossed, so it is skipped)."""
    poly = np.asarray(poly, dtype=float)
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    inside = np.zeros(np.shape(px), dtype=bool)
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    for ax, ay, bx, by in zip(x0, y0, x1, y1):
        if ay == by:
            continue
        cond = (ay > py) != (by > py)
        xc = ax + (py - ay) * (bx - ax) / (by - ay)
        inside ^= cond & (px < xc)
    return inside


def polygon_segments(vertices: Sequence[Sequence[float]], *, closed: bool = True) -> np.ndarray:
    """Segments (M, 4) of a polyline; ``closed`` adds the closing edge if the last vertex differs."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 2:
        raise ValueError(f"polygon: expected at least 2 vertices (x, y), got shape {v.shape}")
    if closed and len(v) > 2 and not np.allclose(v[0], v[-1]):
        v = np.vstack([v, v[:1]])
    seg = np.hstack([v[:-1], v[1:]])
    keep = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 1e-12  # drop repeated vertices
    return seg[keep]


def polygon_area(vertices: Sequence[Sequence[float]]) -> float:
    """Unsigned area (shoelace) of a simple polygon."""
    v = np.asarray(vertices, dtype=float)
    x, y = v[:, 0], v[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


@dataclass(frozen=True)
class Geometry:
    """Walls, exit line and regions of a room (SI units, metres).

    Attributes
    ----------
    walls : float array (M, 4), rows ``(x1, y1, x2, y2)``.
    door : ``((x1, y1), (x2, y2))``, the exit line; a person whose centre crosses it between
        its ends (moving along ``outward``) has left.
    outward : unit vector normal to the door, pointing downstream (the direction of passage).
    domain : polygon (list of (x, y)) of the accessible region upstream, or None.
    spawn : polygon where random starting positions are drawn, or None (= ``domain``).
    """

    walls: np.ndarray
    door: tuple[tuple[float, float], tuple[float, float]]
    outward: tuple[float, float]
    domain: list[tuple[float, float]] | None = None
    spawn: list[tuple[float, float]] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(np.asarray(self.walls, dtype=float).reshape(-1, 4))
        if len(w) > MAX_SEGMENTS:
            raise ValueError(f"walls: {len(w)} segments; allowed: at most {MAX_SEGMENTS}")
        if not np.all(np.isfinite(w)) or (len(w) and np.abs(w).max() > MAX_EXTENT_M):
            raise ValueError(f"walls: coordinates must be finite and within +-{MAX_EXTENT_M:g} m")
        object.__setattr__(self, "walls", w)
        (x1, y1), (x2, y2) = self.door
        if not all(math.isfinite(float(c)) for c in (x1, y1, x2, y2)):
            raise ValueError(f"door: coordinates must be finite, got {self.door!r}")
        if math.hypot(x2 - x1, y2 - y1) <= 1e-9:
            raise ValueError(f"door: the two ends coincide ({self.door!r}); allowed: a segment of length > 0")
        n = np.asarray(self.outward, dtype=float)
        tang = np.array([x2 - x1, y2 - y1]) / math.hypot(x2 - x1, y2 - y1)
        if not np.all(np.isfinite(n)) or np.hypot(*n) < 1e-12:
            raise ValueError(f"outward: expected a non-zero vector, got {self.outward!r}")
        # keep only the component normal to the door: passage is measured along the normal
        n = n - np.dot(n, tang) * tang
        if np.hypot(*n) < 1e-9:
            raise ValueError(f"outward: {self.outward!r} is parallel to the door; allowed: a direction across it")
        n = n / np.hypot(*n)
        object.__setattr__(self, "outward", (float(n[0]), float(n[1])))
        object.__setattr__(self, "door", ((float(x1), float(y1)), (float(x2), float(y2))))

    @property
    def door_width(self) -> float:
        (x1, y1), (x2, y2) = self.door
        return math.hypot(x2 - x1, y2 - y1)

    @property
    def door_center(self) -> tuple[float, float]:
        (x1, y1), (x2, y2) = self.door
        return (0.5 * (x1 + x2), 0.5 * (y1 + y2))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of walls, door and regions."""
        pts = [self.walls[:, :2], self.walls[:, 2:], np.asarray(self.door)]
        for poly in (self.domain, self.spawn):
            if poly:
                pts.append(np.asarray(poly, dtype=float))
        p = np.vstack([q for q in pts if len(q)])
        return (float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max()))


def default_room(*, width: float = 15.0, depth: float = 15.0, door_width: float = 1.0,
                 corridor_length: float = 0.0) -> Geometry:
    """Helbing 2000's room: ``depth`` (x) by ``width`` (y) metres, a door of ``door_width`` in the
    middle of the wall x = depth, free space behind it (or, with ``corridor_length`` > 0, a
    corridor of the door's width and that length, open at its far end).

    The door line is the wall line x = depth between y = (width -+ door_width)/2; people move in +x.
    """
    for name, v, lo in (("width", width, 1.0), ("depth", depth, 1.0), ("door_width", door_width, 0.0)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > lo):
            raise ValueError(f"{name}: {v!r} is out of range; allowed: a number > {lo:g} m")
    if door_width >= width:
        raise ValueError(f"door_width: {door_width!r} must be smaller than the wall width {width!r}")
    if not (math.isfinite(corridor_length) and 0.0 <= corridor_length <= 100.0):
        raise ValueError(f"corridor_length: {corridor_length!r} is out of range; allowed: a number in [0, 100] m")
    L, W, h = float(depth), float(width), 0.5 * float(door_width)
    y0, y1 = W / 2 - h, W / 2 + h
    # one polyline from the door's lower jamb round the room to its upper jamb: room corners are
    # shared vertices (their force is counted once per the vertex rule of the kernel)
    room = [(L, y0), (L, 0.0), (0.0, 0.0), (0.0, W), (L, W), (L, y1)]
    walls = [polygon_segments(room, closed=False)]
    if corridor_length > 0:
        walls.append(polygon_segments([(L, y0), (L + corridor_length, y0)], closed=False))
        walls.append(polygon_segments([(L, y1), (L + corridor_length, y1)], closed=False))
    domain = [(0.0, 0.0), (L, 0.0), (L, W), (0.0, W)]
    return Geometry(walls=np.vstack(walls), door=((L, y0), (L, y1)), outward=(1.0, 0.0), domain=domain,
                    spawn=domain, name=f"room {L:g} m x {W:g} m, door {door_width:g} m")


def from_segments(walls: Sequence[Sequence[float]], *, door, outward, domain=None, spawn=None,
                  name: str = "") -> Geometry:
    """A :class:`Geometry` from wall segments ``[(x1, y1, x2, y2), ...]`` and an exit line."""
    w = np.asarray(walls, dtype=float)
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError(f"walls: expected rows (x1, y1, x2, y2), got an array of shape {w.shape}")
    return Geometry(walls=w, door=tuple(map(tuple, door)), outward=tuple(outward), domain=domain, spawn=spawn,
                    name=name)


@dataclass(frozen=True)
class XmlGeometry:
    """Contents of a JuPedSim/JPSreport geometry file.

    ``polygons`` are the subroom/obstacle polylines (wall outlines, as written), ``walls`` their
    segments, ``doors`` the transition/crossing lines, ``unit`` the file's unit (coordinates are
    converted to metres), ``subrooms`` the closed subroom outlines (accessible regions).
    """

    polygons: list[np.ndarray]
    walls: np.ndarray
    doors: list[tuple[tuple[float, float], tuple[float, float]]] = field(default_factory=list)
    subrooms: list[list[tuple[float, float]]] = field(default_factory=list)
    unit: str = "m"

    def geometry(self, *, door, outward, spawn=None) -> Geometry:
        """A :class:`Geometry` with these walls, the given exit line and the first subroom as domain."""
        domain = self.subrooms[0] if len(self.subrooms) == 1 else None
        return Geometry(walls=self.walls, door=tuple(map(tuple, door)), outward=tuple(outward), domain=domain,
                        spawn=spawn if spawn is not None else domain)


def _vertices(elem, scale: float, where: str) -> np.ndarray:
    pts = []
    for k, v in enumerate(elem.iter("vertex")):
        try:
            pts.append((float(v.attrib["px"]) * scale, float(v.attrib["py"]) * scale))
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{where}: vertex {k} needs numeric px and py attributes ({exc})") from None
    a = np.asarray(pts, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: non-finite vertex coordinates")
    return a


def read_geometry_xml(path: str | Path) -> XmlGeometry:
    """Read a JuPedSim/JPSreport geometry XML (format 0.8: rooms/subrooms/polygons, obstacles,
    transitions, crossings). Units ``m`` or ``cm`` (converted to metres)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise ValueError(f"{p}: no such geometry file") from None
    except ET.ParseError as exc:
        raise ValueError(f"{p}: not a valid XML file: {exc}") from None
    if root.tag != "geometry":
        raise ValueError(f"{p}: root element is <{root.tag}>; expected <geometry>")
    unit = root.attrib.get("unit", "m").strip().lower()
    scale = {"m": 1.0, "cm": 0.01, "mm": 0.001}.get(unit)
    if scale is None:
        raise ValueError(f"{p}: unit {unit!r}; allowed: 'm', 'cm' or 'mm'")
    polygons: list[np.ndarray] = []
    subrooms: list[list[tuple[float, float]]] = []
    for si, sub in enumerate(root.iter("subroom")):
        outline: list[np.ndarray] = []
        for pi, poly in enumerate(sub.findall("polygon")):
            v = _vertices(poly, scale, f"{p}: subroom {si} polygon {pi}")
            if len(v) >= 2:
                polygons.append(v)
                outline.append(v)
        for oi, obs in enumerate(sub.iter("obstacle")):
            for pi, poly in enumerate(obs.findall("polygon")):
                v = _vertices(poly, scale, f"{p}: subroom {si} obstacle {oi} polygon {pi}")
                if len(v) >= 2:
                    polygons.append(v)
        if len(outline) == 1 and len(outline[0]) >= 4 and np.allclose(outline[0][0], outline[0][-1]):
            subrooms.append([tuple(map(float, q)) for q in outline[0][:-1]])
    doors = []
    for tag in ("transition", "crossing"):
        for di, d in enumerate(root.iter(tag)):
            v = _vertices(d, scale, f"{p}: {tag} {di}")
            if len(v) == 2:
                doors.append(((float(v[0, 0]), float(v[0, 1])), (float(v[1, 0]), float(v[1, 1]))))
    if not polygons:
        raise ValueError(f"{p}: no <polygon> with vertices found")
    # a polygon is written as its vertex chain; closed outlines repeat the first vertex
    walls = np.vstack([polygon_segments(v, closed=False) for v in polygons])
    if len(walls) > MAX_SEGMENTS:
        raise ValueError(f"{p}: {len(walls)} wall segments; allowed: at most {MAX_SEGMENTS}")
    return XmlGeometry(polygons=polygons, walls=walls, doors=doors, subrooms=subrooms, unit=unit)


def segments_from_xml(path: str | Path) -> np.ndarray:
    """Wall segments (M, 2, 2) = ((x1, y1), (x2, y2)) of a JuPedSim/JPSreport geometry XML, metres."""
    return read_geometry_xml(path).walls.reshape(-1, 2, 2).copy()


def _nearest_on_segments(p: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points p (N, 2) to the nearest wall segment and the unit vector from that
    nearest point to p."""
    best = np.full(len(p), np.inf)
    nrm = np.zeros((len(p), 2))
    for x1, y1, x2, y2 in walls:
        a = np.array([x1, y1])
        ab = np.array([x2 - x1, y2 - y1])
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = p - (a + t[:, None] * ab)
        n = np.hypot(d[:, 0], d[:, 1])
        closer = n < best
        best[closer] = n[closer]
        nrm[closer] = d[closer] / np.maximum(n[closer], 1e-12)[:, None]
    return best, nrm


def separate_bodies(xy, radii, walls, *, gap: float = 0.0, tol: float = 1e-4, max_sweeps: int = 2000,
                    pairs: bool = True) -> np.ndarray:
    """Positions (N, 2) moved apart until no two discs (``radii``) overlap and none overlaps a wall
    segment (``walls`` (M, 4)), each within ``tol`` (m), with ``gap`` (m) of room to spare.

    Why: recorded head positions of a dense crowd stand closer than two bodies of published width
    (the frame-0 nearest neighbours of the Wuppertal runs are 0.11-0.44 m apart); placed as
    recorded, overlaps of up to 0.15 m start with body forces of ~20 kN. Each sweep moves every
    overlapping pair apart along its centre line by half the overlap each (Jacobi, halved again
    for stability), then pushes discs off walls along the normal from the nearest wall point (a
    centre never changes its side of a wall). The displacements are the smallest that resolve
    the contacts locally; ``pairs=False`` only moves discs off the walls. Raises ValueError if
    ``max_sweeps`` do not resolve them (too many bodies for the room)."""
    from scipy.spatial import cKDTree

    p = np.array(xy, float, copy=True).reshape(-1, 2)
    r = np.asarray(radii, float).reshape(-1)
    w = np.asarray(walls, float).reshape(-1, 4)
    if len(p) != len(r):
        raise ValueError(f"radii: {len(r)} values for {len(p)} positions")
    if len(p) == 0:
        return p
    reach = 2 * float(r.max()) + gap
    for _ in range(int(max_sweeps)):
        worst = 0.0
        if pairs and len(p) > 1:
            pp = cKDTree(p).query_pairs(reach, output_type="ndarray")
            if len(pp):
                i, j = pp[:, 0], pp[:, 1]
                d = p[i] - p[j]
                dist = np.hypot(d[:, 0], d[:, 1])
                ov = r[i] + r[j] + gap - dist
                hit = ov > tol
                if hit.any():
                    i, j, d, dist, ov = i[hit], j[hit], d[hit], dist[hit], ov[hit]
                    # coincident centres: a fixed direction
                    n = np.where(dist[:, None] > 1e-12, d / np.maximum(dist, 1e-12)[:, None], np.array([1.0, 0.0]))
                    mv = 0.25 * (ov + tol)[:, None] * n
                    dp = np.zeros_like(p)
                    np.add.at(dp, i, mv)
                    np.add.at(dp, j, -mv)
                    p += dp
                    worst = max(worst, float(ov.max()))
        if len(w):
            dw, nw = _nearest_on_segments(p, w)
            ovw = r + gap - dw
            hit = ovw > tol
            if hit.any():
                p[hit] += (ovw[hit] + tol)[:, None] * nw[hit]
                worst = max(worst, float(ovw.max()))
        if worst <= tol:
            return p
    raise ValueError(f"starts: {len(p)} bodies could not be separated in {max_sweeps} sweeps (largest overlap "
                     f"{worst:.3g} m); allowed: fewer or smaller bodies for the room")
