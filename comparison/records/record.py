"""The Record: one observed bottleneck flow, whatever produced it (docs/records.md).

A :class:`Record` holds what was observed (positions and/or escape events, or a discrete model's
own shell tables), where (:class:`Geometry`: the exit line, the shells' centre, the direction of
passage, the exit width, the walkable area) and in which units (:class:`RecordUnits`), with its
source. It is built once, by an adapter -- :func:`from_dataset` (a shipped experiment),
:func:`from_file` (a user's trajectory file, :mod:`comparison.records.loaders`),
:func:`from_positions` (any position table with an exit line), :func:`from_crowd_run` (a stored
``social_force`` run, either engine), :func:`from_hopper_run` (a stored ``hopper`` run) -- and the
analyses (calibration, avalanches, replays, studies) read its geometry instead of deriving their
own.

The geometry is derived here and nowhere else:

- the shells' centre is the midpoint of the exit line (:func:`line_center`);
- the direction of passage ("inward" in :class:`discrete.extraction.ShellGeometry`'s words: the
  direction of the flow through the exit) is the unit normal of the exit line pointing the way
  the people who cross it went: the sign of their mean displacement, first to last position
  (:func:`passage_direction`), unless the source states it (a scene's ``outward``, a silo's
  downward flow, ``--inward``);
- the exit width is the exit line's length unless stated (a dataset's bottleneck width,
  ``--exit-width``); r0 = width / 2, the radius of shell 0 (eq. ``eleven``'s exit half-disc);
- the shells reach the crowd's extent upstream (:func:`crowd_extent`: the 99th percentile of the
  upstream distances from the centre) and are cut by the walkable area (:meth:`Geometry.shells`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE

__all__ = ["Point", "Line", "Geometry", "RecordUnits", "Record", "line_center", "line_normal", "passage_direction",
           "crowd_extent", "CROWD_DENSITY", "EXTENT_QUANTILE", "polygon_domain", "exit_geometry", "shell_geometry",
           "from_positions", "from_dataset", "from_file", "from_loaded", "from_crowd_run", "crowd_geometry", "from_hopper_run",
           "hopper_geometry"]

Point = tuple[float, float]
Line = tuple[Point, Point]

#: shell densities of crowds and real data (issue 14, docs/tables.md): counts on the area centres
#: reach (with a walkable area: its edges thickened by a particle radius dr / 2, a body's centre
#: keeps half the measured body size from a wall). Not Voronoi cells: a crowd leaves the corners
#: beside a bottleneck empty and their cells give that space to the front people (Wuppertal 040,
#: shell 0: 2.2 /m^2 from cells against 11 /m^2 counted)
CROWD_DENSITY = "area"
#: the shells' reach: this quantile of the upstream distances of all positions from the centre
EXTENT_QUANTILE = 0.99


# ---------------------------------------------------------------------------------------------
# the geometry function set
# ---------------------------------------------------------------------------------------------

def line_center(line: Line) -> Point:
    """Midpoint of ``line`` ((x1, y1), (x2, y2)): the shells' centre."""
    (x1, y1), (x2, y2) = line
    return 0.5 * (x1 + x2), 0.5 * (y1 + y2)


def line_normal(line: Line) -> Point:
    """Unit normal (-(y2 - y1), x2 - x1) / length of ``line``; its sign is chosen by the caller."""
    (x1, y1), (x2, y2) = line
    nx, ny = -(y2 - y1), x2 - x1
    norm = math.hypot(nx, ny)
    if norm == 0:
        raise ValueError(f"exit line {line!r}: the two end points must differ")
    return nx / norm, ny / norm


def passage_direction(positions: pd.DataFrame, events: pd.DataFrame, line: Line) -> Point:
    """Unit normal of ``line`` pointing the way the crossers went: the sign of the mean
    displacement (first to last position) of the particles in ``events``; no negative zero."""
    nx, ny = line_normal(line)
    g = positions[positions[PARTICLE].isin(events[PARTICLE])].groupby(PARTICLE)
    disp = (g[["x", "y"]].last() - g[["x", "y"]].first()).mean()
    s = 1.0 if disp["x"] * nx + disp["y"] * ny > 0 else -1.0
    return s * nx + 0.0, s * ny + 0.0


def crowd_extent(positions: pd.DataFrame, *, center: Point, inward: Point, q: float = EXTENT_QUANTILE) -> float:
    """How far the crowd reaches upstream of the exit: the ``q`` quantile of the distances from
    ``center`` of the positions with (p - center) . inward <= 0."""
    dx = positions["x"].to_numpy() - center[0]
    dy = positions["y"].to_numpy() - center[1]
    up = dx * inward[0] + dy * inward[1] <= 0
    return float(np.quantile(np.hypot(dx, dy)[up], q))


def polygon_domain(polygon) -> tuple[Point, ...] | None:
    """A shapely polygon's exterior as the vertex tuple :class:`discrete.extraction.ShellGeometry`
    takes (no repeated end point); None stays None."""
    if polygon is None:
        return None
    return tuple(map(tuple, np.asarray(polygon.exterior.coords)[:-1].tolist()))


def shell_geometry(center: Point, inward: Point, r0: float, dr: float, *, r_extent: float | None = None,
                   n_shells: int | None = None, domain=None, density: str = CROWD_DENSITY,
                   particle_radius: float | None = None):
    """Half-annular shells of thickness ``dr`` around an exit (:class:`discrete.extraction.ShellGeometry`)
    out to ``r_extent`` (``ceil((r_extent - r0) / dr)`` shells, at least 1) or ``n_shells``; cut by
    the walkable area ``domain`` (vertices) if given, on the area centres reach: ``particle_radius``
    from its edges (default dr / 2 with a domain, 0 without)."""
    from discrete.extraction import ShellGeometry

    if (r_extent is None) == (n_shells is None):
        raise ValueError("shells: give exactly one of r_extent and n_shells")
    if n_shells is None:
        n_shells = max(1, int(math.ceil((r_extent - r0) / dr)))
    if particle_radius is None:
        particle_radius = dr / 2 if domain is not None else 0.0
    return ShellGeometry(center=center, inward=inward, r0=r0, dr=dr, n_shells=n_shells, domain=domain,
                         particle_radius=particle_radius, density=density)


@dataclass(frozen=True)
class Geometry:
    """Where a record was observed, in the record's length unit (:class:`RecordUnits`).

    exit_line : ((x1, y1), (x2, y2)), the line whose first crossing is a particle's escape event.
    center : the shells' centre (:func:`line_center` of the exit line).
    inward : unit direction of passage through the exit line (ShellGeometry's ``inward``).
    exit_width : width of the exit; ``r0`` = exit_width / 2 is the radius of shell 0.
    domain : the walkable area's outline as vertices [(x, y), ...] (bounds the shells), or None.
    walkable_area : the walkable area as given (a shapely Polygon, holes included), or None.
    method : how each field was obtained (``center``, ``inward``, ``exit_width``, ``walkable_area``).
    """

    exit_line: Line
    center: Point
    inward: Point
    exit_width: float
    domain: tuple[Point, ...] | None = None
    walkable_area: Any = field(default=None, compare=False)
    method: Mapping[str, str] = field(default_factory=dict, compare=False)
    #: radius of shell 0: half the exit width (set from it; a field, so reading it is not a call)
    r0: float = field(init=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "r0", self.exit_width / 2)

    def extent(self, positions: pd.DataFrame) -> float:
        """:func:`crowd_extent` of ``positions`` around this exit."""
        return crowd_extent(positions, center=self.center, inward=self.inward)

    def shells(self, dr: float, *, r_extent: float | None = None, n_shells: int | None = None,
               density: str = CROWD_DENSITY, particle_radius: float | None = None, use_domain: bool = True):
        """This exit's shells (:func:`shell_geometry`), cut by the walkable area unless ``use_domain``
        is False."""
        return shell_geometry(self.center, self.inward, self.r0, dr, r_extent=r_extent, n_shells=n_shells,
                              domain=self.domain if use_domain else None, density=density,
                              particle_radius=particle_radius)

    def to_dict(self) -> dict:
        """Plain JSON-able fields (the walkable area as WKT)."""
        wkt = None
        if self.walkable_area is not None:
            import shapely

            wkt = shapely.to_wkt(self.walkable_area, rounding_precision=-1)
        return {"exit_line": [list(self.exit_line[0]), list(self.exit_line[1])], "center": list(self.center),
                "inward": list(self.inward), "exit_width": self.exit_width, "r0": self.r0,
                "domain": None if self.domain is None else [list(p) for p in self.domain],
                "walkable_area": wkt, "method": dict(self.method)}


def exit_geometry(line: Line, *, inward: Point, exit_width: float | None = None, walkable_area=None,
                  domain=None, method: Mapping[str, str] | None = None) -> Geometry:
    """A :class:`Geometry` from an exit line and a direction of passage: centre = the line's
    midpoint, width = the line's length unless given, domain = the walkable area's outline unless
    given."""
    line = ((float(line[0][0]), float(line[0][1])), (float(line[1][0]), float(line[1][1])))
    width = float(exit_width) if exit_width is not None else math.hypot(line[1][0] - line[0][0],
                                                                       line[1][1] - line[0][1])
    if domain is None:
        domain = polygon_domain(walkable_area)
    how = {"center": "midpoint of the exit line",
           "exit_width": "given" if exit_width is not None else "length of the exit line"}
    how.update(method or {})
    return Geometry(exit_line=line, center=line_center(line), inward=(float(inward[0]), float(inward[1])),
                    exit_width=width, domain=domain, walkable_area=walkable_area, method=how)


# ---------------------------------------------------------------------------------------------
# the record
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RecordUnits:
    """The record's units, each with how it is known (``method``).

    length : analysis length unit of positions and geometry: ``"m"``, or ``"d"`` (grain diameters).
    fps : frames per second of the positions (None: times given directly).
    file_unit : the source's length unit (``"m"``, ``"cm"``, ``"mm"``, ``"file unit"``), or None.
    scale : analysis lengths per file unit.
    dr, v0, rho_max : the shell thickness Delta r, the free speed v0 and the maximum density, when
        the source fixes them (a hopper's disk diameter d = 1, its pile's bulk density); else None
        (measured from the record by :mod:`comparison.calibrate.measure`).
    """

    length: str = "m"
    fps: float | None = None
    file_unit: str | None = None
    scale: float = 1.0
    dr: float | None = None
    v0: float | None = None
    rho_max: float | None = None
    method: Mapping[str, str] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict:
        return {"length": self.length, "fps": self.fps, "file_unit": self.file_unit, "scale": self.scale,
                "dr": self.dr, "v0": self.v0, "rho_max": self.rho_max, "method": dict(self.method)}


@dataclass(frozen=True)
class Record:
    """One observed bottleneck flow (docs/records.md).

    source : ``experiment:NAME``, ``trajectories:FILE``, ``scene:NAME``, ``replay:NAME`` ...
    kind : ``"pedestrians"`` or ``"grains"``.
    geometry : :class:`Geometry`; units : :class:`RecordUnits`.
    events : escape events, columns ``particle``, ``t`` (+ ``frame`` for position records, ``run``
        for pooled runs): each particle's first crossing of the exit line, in time order.
    positions : columns ``particle, frame, t, x, y`` sorted by particle then frame, or None (a
        hopper stores none).
    shells, transitions : a discrete model's own shell tables (docs/tables.md), or None.
    provenance : where it came from (file, format, scene configuration, seed, summary ...).
    """

    source: str
    kind: str
    geometry: Geometry
    units: RecordUnits
    events: pd.DataFrame
    positions: pd.DataFrame | None = None
    shells: pd.DataFrame | None = None
    transitions: pd.DataFrame | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)
    #: particles seen in the positions (or escaped, without positions); set at construction
    n_particles: int = field(init=False, compare=False)

    def __post_init__(self) -> None:
        tab = self.positions if self.positions is not None else self.events
        object.__setattr__(self, "n_particles", int(tab[PARTICLE].nunique()))

    def extent(self) -> float:
        """How far the crowd reaches upstream (:func:`crowd_extent`); needs positions."""
        if self.positions is None:
            raise ValueError(f"{self.source}: no positions, so no crowd extent")
        return self.geometry.extent(self.positions)

    def with_geometry(self, **changes) -> "Record":
        """The same record with geometry fields replaced (e.g. ``domain=None``)."""
        return replace(self, geometry=replace(self.geometry, **changes))


# ---------------------------------------------------------------------------------------------
# adapters: every source becomes a Record here
# ---------------------------------------------------------------------------------------------

def _crossings(positions: pd.DataFrame, line: Line) -> pd.DataFrame:
    from discrete.extraction import exit_crossings

    return exit_crossings(positions, line)


def from_positions(source: str, positions: pd.DataFrame, exit_line: Line, *, inward: Point | None = None,
                   exit_width: float | None = None, walkable_area=None, domain=None, kind: str = "pedestrians",
                   units: RecordUnits | None = None, events: pd.DataFrame | None = None,
                   provenance: Mapping[str, Any] | None = None, method: Mapping[str, str] | None = None) -> Record:
    """A Record from a position table and its exit line: events = first crossings of the line
    (PedPy's rule, :func:`discrete.extraction.exit_crossings`) unless given; ``inward`` = the way
    the crossers went (:func:`passage_direction`) unless given (normalised)."""
    if events is None:
        events = _crossings(positions, exit_line)
    how = dict(method or {})
    if inward is None:
        if len(events) == 0:
            raise ValueError(f"{source}: nobody crosses the exit line, so the direction of passage is unknown")
        inward = passage_direction(positions, events, exit_line)
        how.setdefault("inward", "mean displacement of the crossers")
    else:
        n = math.hypot(float(inward[0]), float(inward[1]))
        inward = (float(inward[0]) / n, float(inward[1]) / n)
        how.setdefault("inward", "given")
    geo = exit_geometry(exit_line, inward=inward, exit_width=exit_width, walkable_area=walkable_area, domain=domain,
                        method=how)
    return Record(source=source, kind=kind, geometry=geo, units=units or RecordUnits(), events=events,
                  positions=positions, provenance=dict(provenance or {}))


def from_dataset(name: str) -> Record:
    """A shipped experiment (:data:`comparison.records.datasets.DATASETS`): its trajectories, the
    measurement line of PedPy's user guide as the exit line, the bottleneck width, the waiting
    area as the walkable area."""
    import shapely

    from comparison.records.datasets import data_path, dataset, load_trajectories

    ds = dataset(name)
    pos = load_trajectories(data_path(name))
    fps = float(pos.attrs["fps"])
    units = RecordUnits(length="m", fps=fps, file_unit="m", scale=1.0,
                        method={"fps": "framerate header of the file", "length": "metres (the file's header)"})
    area = shapely.Polygon(ds.domain) if ds.domain is not None else None
    return from_positions(f"experiment:{name}", pos, ds.line, exit_width=ds.width_m, walkable_area=area,
                          domain=ds.domain, units=units,
                          provenance={"dataset": name, "file": ds.file, "description": ds.description},
                          method={"exit_width": "the bottleneck's width (dataset)",
                                  "walkable_area": "the waiting area (dataset)"})


def from_file(path: str | Path, exit_line: Line, *, fmt: str = "auto", fps: float | None = None,
              unit: str | None = None, kind: str = "pedestrians", diameter: float | None = None,
              walkable_area: str | Path | None = None, inward: Point | None = None,
              exit_width: float | None = None) -> Record:
    """A user's trajectory file (:func:`comparison.records.loaders.load_record`: every format and
    check). ``exit_line`` ((x1, y1), (x2, y2)), ``inward`` and ``exit_width`` are in the file's
    length unit; the walkable area is the file's own unless ``walkable_area`` names one. Refused
    with one line: an exit line outside the data, a walkable area that misses the data, an exit
    line nobody crosses."""
    from comparison.records.loaders import load_record

    rec = load_record(path, fmt=fmt, fps=fps, unit=unit, kind=kind, diameter=diameter)
    return from_loaded(rec, exit_line, fps=fps, kind=kind, walkable_area=walkable_area, inward=inward,
                       exit_width=exit_width)


def from_loaded(rec, exit_line: Line, *, fps: float | None = None, kind: str = "pedestrians",
                walkable_area: str | Path | None = None, inward: Point | None = None,
                exit_width: float | None = None) -> Record:
    """:func:`from_file` after the file is read: ``rec`` is what
    :func:`comparison.records.loaders.load_record` returned (positions in analysis units, the file's
    scale, walkable area and frame rate); the same checks and the same Record."""
    import shapely

    from comparison.records.loaders import read_walkable_area

    pos, s = rec.positions, rec.scale
    wa, wa_src = rec.walkable_area, rec.walkable_source
    if walkable_area is not None:
        wa, wa_src = read_walkable_area(walkable_area, scale=s), str(walkable_area)
    (x1, y1), (x2, y2) = exit_line
    line = ((x1 * s, y1 * s), (x2 * s, y2 * s)) if s != 1.0 else ((x1, y1), (x2, y2))
    xmin, xmax = float(pos["x"].min()), float(pos["x"].max())
    ymin, ymax = float(pos["y"].min()), float(pos["y"].max())
    flag = f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}"
    extent = (f"x in [{xmin / s:.4g}, {xmax / s:.4g}], y in [{ymin / s:.4g}, {ymax / s:.4g}]")
    if not shapely.box(xmin, ymin, xmax, ymax).intersects(shapely.LineString(line)):
        raise ValueError(f"{flag}: lies outside the data's extent {extent} (file units)")
    if wa is not None and not wa.intersects(shapely.box(xmin, ymin, xmax, ymax)):
        b = [v / s for v in wa.bounds]
        raise ValueError(f"--walkable-area {wa_src}: does not overlap the data (area x in [{b[0]:.4g}, {b[2]:.4g}], "
                         f"y in [{b[1]:.4g}, {b[3]:.4g}]; data {extent}, file units): another unit?")
    events = _crossings(pos, line)
    if len(events) == 0:
        raise ValueError(f"{flag}: nobody of the {int(pos[PARTICLE].nunique())} people crosses it "
                         f"(data extent {extent})")
    units = RecordUnits(length="d" if rec.length == "d" else "m", fps=rec.fps, file_unit=rec.unit, scale=s,
                        dr=1.0 if kind == "grains" else None,
                        method={"fps": "the file" if fps is None else "given (--fps)",
                                "length": "grain diameters (--diameter)" if kind == "grains" else "metres"})
    return from_positions(f"trajectories:{rec.path.name}", pos, line, inward=inward, events=events,
                          exit_width=None if exit_width is None else float(exit_width) * s, walkable_area=wa,
                          kind=kind, units=units,
                          provenance={"file": str(rec.path), "format": rec.format, "walkable_area": wa_src},
                          method={"walkable_area": wa_src or "none"})


def crowd_geometry(config: Mapping) -> Geometry:
    """Exit of a ``social_force`` scene: its ``geometry.door`` as the exit line, the direction of
    passage ``geometry.outward`` (default: the door's normal (-(y2 - y1), x2 - x1)); without a
    door the default room (:func:`discrete.geometry.default_room`: the door in the middle of the
    wall x = room_depth, y from 0 to room_width, passage towards +x). No walkable area (the
    shells of a scene's crowd are full half-annuli)."""
    c, g = config["crowd"], config.get("geometry", {}) or {}
    if g.get("door"):
        x1, y1, x2, y2 = map(float, g["door"])
        if g.get("outward"):
            ox, oy = map(float, g["outward"])
        else:
            ox, oy = -(y2 - y1), x2 - x1
        n = math.hypot(ox, oy)
        how = "the scene's geometry.outward" if g.get("outward") else "the door's normal"
        return exit_geometry(((x1, y1), (x2, y2)), inward=(ox / n, oy / n), method={"inward": how})
    x, w, dw = float(c["room_depth"]), float(c["room_width"]), float(c["door_width"])
    return Geometry(exit_line=((x, 0.5 * w - 0.5 * dw), (x, 0.5 * w + 0.5 * dw)), center=(x, 0.5 * w),
                    inward=(1.0, 0.0), exit_width=dw,
                    method={"center": "the default room's door centre", "inward": "the default room (+x)",
                            "exit_width": "crowd.door_width"})


def from_crowd_run(config: Mapping, tables: Mapping[str, pd.DataFrame], *, summary: Mapping | None = None,
                   seed: int | None = None) -> Record:
    """A stored ``social_force`` run (either engine) with its trajectories: the scene's door as the
    exit line and its direction of passage; events = the run's own (its removal rule)."""
    if "trajectories" not in tables:
        raise ValueError("the run has no trajectories table; rerun it with --set output.trajectories=true")
    sample_dt = (config.get("output") or {}).get("sample_dt")
    units = RecordUnits(length="m", fps=(1.0 / float(sample_dt)) if sample_dt else None, file_unit="m",
                        method={"fps": "1 / output.sample_dt" if sample_dt else "times given"})
    name = config.get("name") or config.get("model", "social_force")
    return Record(source=f"scene:{name}", kind="pedestrians", geometry=crowd_geometry(config), units=units,
                  events=tables["events"], positions=tables["trajectories"],
                  provenance={"config": dict(config), "summary": dict(summary or {}), "seed": seed})


def hopper_geometry(config: Mapping, *, domain=None) -> Geometry:
    """A ``hopper`` scene's exit: the orifice of width D centred at the origin, the flow downwards
    (0, -1) (:mod:`discrete.hopper`); ``domain``: the silo's outline (``_Hopper.domain()``), which
    the model's own shells are cut by, when the caller has it."""
    h = config["hopper"]
    D = float(h["orifice_width"])
    line = ((-D / 2, 0.0), (D / 2, 0.0))
    how = {"inward": "the silo drains downwards (construction)",
           "walkable_area": "the silo's walls" if domain is not None else "none (the model's own shells are cut by "
                                                                        "the silo's walls)"}
    return exit_geometry(line, inward=(0.0, -1.0), domain=None if domain is None else tuple(map(tuple, domain)),
                         method=how)


def from_hopper_run(config: Mapping, tables: Mapping[str, pd.DataFrame], *, summary: Mapping | None = None,
                    seed: int | None = None, domain=None) -> Record:
    """A stored ``hopper`` run: its escape events and its own shell tables (no positions); dr = the
    disks' mean diameter d = 1 (construction), rho_max = the pile's bulk density when measured."""
    summary = dict(summary or {})
    rho = summary.get("rho_bulk")
    units = RecordUnits(length="d", dr=float(config["sampling"]["dr"]),
                        rho_max=float(rho) if rho is not None and math.isfinite(float(rho)) else None,
                        method={"dr": "shell thickness = mean disk diameter (construction)",
                                "rho_max": "bulk density of the pile: interior Voronoi cells >= 3 d from every wall"
                                           if rho is not None else "not measured (record_shells off)"})
    name = config.get("name") or "hopper"
    return Record(source=f"scene:{name}", kind="grains", geometry=hopper_geometry(config, domain=domain), units=units,
                  events=tables["events"], shells=tables.get("shells"), transitions=tables.get("transitions"),
                  provenance={"config": dict(config), "summary": summary, "seed": seed})
