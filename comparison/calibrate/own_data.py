"""Bring your own trajectories: calibrate a record the suite did not ship.

``egress calibrate --trajectories FILE --exit-line X1,Y1,X2,Y2 --out DIR`` (``docs/own-data.md``)
reads a trajectory file (:mod:`comparison.records.loaders`: formats and checks), finds who crosses
the exit line and runs the same pipeline as ``egress calibrate --data NAME``
(:func:`comparison.calibrate.pipeline.calibrate_positions`), so a shipped file given as
``--trajectories`` with its line gives the same numbers as ``--data``.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from comparison.records.loaders import FORMATS, KINDS, UNITS

__all__ = ["parse_numbers", "grain_units", "calibrate_trajectories", "add_arguments", "own_data_given",
           "calibrate_from_args"]

#: analysis constants of the pedestrian pipeline (as ``calibrate_experiment``): body size looked for
#: within R_NEAR of the exit, free speed within EXIT_WINDOW past it (metres, or diameters for grains)
R_NEAR = 2.0
EXIT_WINDOW = 1.0


# ---------------------------------------------------------------------------------------------
# exit line, direction, units
# ---------------------------------------------------------------------------------------------

def parse_numbers(text, n: int, name: str, *, limit: float | None = None) -> tuple[float, ...]:
    """``n`` finite comma-separated numbers, e.g. ``"0.4,0,-0.4,0"``, each at most ``limit`` in size
    if given (an exit line's coordinates: :data:`comparison.records.loaders.COORD_MAX`, as the file's)."""
    parts = str(text).replace(" ", "").split(",")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: {text!r}; allowed: {n} finite numbers separated by commas")
    if limit is not None and any(abs(v) > limit for v in vals):
        raise ValueError(f"{name}: {text!r}; allowed: {n} numbers of at most {limit:.0e} in size (as the file's "
                         "coordinates)")
    return vals


def parse_exit_line(text) -> tuple[float, float, float, float]:
    """``--exit-line X1,Y1,X2,Y2``: four numbers within the coordinates a trajectory file may have."""
    from comparison.records.loaders import COORD_MAX

    return parse_numbers(text, 4, "--exit-line", limit=COORD_MAX)


def grain_units(record):
    """Units of a grain :class:`comparison.records.record.Record` in diameters: dr = 1 (the
    diameter), rho_max = the pile's bulk packing from Voronoi cells 3 diameters from the walls
    (the edges of its walkable area) and from free edges
    (:func:`comparison.calibrate.measure.rho_max_bulk_voronoi`, as for the hopper; if no frame has
    enough such cells, the densest time-averaged shell,
    :func:`comparison.calibrate.measure.rho_max_static_pile`, and the method says so), v0 = the
    median speed within one diameter past the exit line, dt = 1 / v0."""
    from comparison.calibrate.measure import measure_units, rho_max_bulk_voronoi, rho_max_static_pile
    from discrete.extraction import shell_occupancies

    pos, geo = record.positions, record.geometry
    shells = shell_occupancies(pos, geo.shells(1.0, r_extent=record.extent()))
    try:
        bulk = rho_max_bulk_voronoi(pos, domain=geo.domain)
        rho_max, how = bulk.value, f"bulk packing of the pile: {bulk.method}"
    except ValueError as exc:
        rho_max, shell_at = rho_max_static_pile(shells)
        how = f"packing of the pile: densest time-averaged shell ({shell_at}); no Voronoi bulk ({exc})"
    u = measure_units(pos, shells, center=geo.center, inward=geo.inward, r_near=R_NEAR, exit_window=EXIT_WINDOW,
                      dr=1.0, rho_max=rho_max)
    method = dict(u.method, dr="1 grain diameter (lengths in diameters)", rho_max=how)
    return dataclasses.replace(u, method=method)


def calibrate_trajectories(path: str | Path, *, exit_line, fmt: str = "auto", fps: float | None = None,
                           unit: str | None = None, kind: str = "pedestrians", diameter: float | None = None,
                           walkable_area: str | Path | None = None, inward=None, exit_width: float | None = None,
                           seed: int = 0, members: int = 100, n_bootstrap: int = 200, sensitivity: bool = True,
                           observation: str = "gap", law: str = "auto", progress=None):
    """Calibrate p(rho, r) from a trajectory file and cross-validate the shell model.

    ``exit_line`` = (x1, y1, x2, y2), ``inward`` = (x, y) (direction of passage; default: the way
    the crossers went, :func:`comparison.records.record.passage_direction`) and ``exit_width``
    (default: the line's length; r0 = half of it) in the file's length unit. Everything is checked
    (file, line, area) before the calibration starts; the file becomes a Record
    (:func:`comparison.records.record.from_file`) whose geometry the calibration uses. Returns a
    :class:`comparison.calibrate.pipeline.Calibration` whose ``extra["own_data"]`` records the input.
    """
    from comparison.calibrate.pipeline import calibrate_crowd_record
    from comparison.records.loaders import load_record
    from comparison.records.record import from_loaded

    x1, y1, x2, y2 = (float(v) for v in exit_line)
    if (x1, y1) == (x2, y2):
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: the two end points must differ")
    if inward is not None:
        ix, iy = (float(v) for v in inward)
        if not (math.isfinite(ix) and math.isfinite(iy)) or math.hypot(ix, iy) == 0:
            raise ValueError(f"--inward {inward!r}: allowed: a non-zero direction X,Y")
        if abs(ix * (y2 - y1) - iy * (x2 - x1)) <= 1e-12 * math.hypot(ix, iy) * math.hypot(x2 - x1, y2 - y1):
            raise ValueError(f"--inward {ix:g},{iy:g}: is parallel to the exit line; allowed: a direction across it")
        inward = (ix, iy)
    if exit_width is not None and not (math.isfinite(float(exit_width)) and float(exit_width) > 0):
        raise ValueError(f"--exit-width: {exit_width!r}; allowed: a number > 0 (the file's length unit)")
    # read, then the record (comparison.records.record.from_file in two steps: the path passes each module once)
    rec = from_loaded(load_record(path, fmt=fmt, fps=fps, unit=unit, kind=kind, diameter=diameter),
                      ((x1, y1), (x2, y2)), fps=fps, kind=kind, walkable_area=walkable_area, inward=inward,
                      exit_width=exit_width)
    if len(rec.events) < 2:
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: only {len(rec.events)} person crosses it; "
                         "the calibration needs at least 2 passages")
    r_ext, s = rec.extent(), rec.units.scale
    if not rec.geometry.r0 < r_ext:
        # the exit half-disc would hold the whole crowd: no shell outside it to fit (or a 1e300-wide one's
        # ZeroDivisionError deep in the polygon code)
        flag = "--exit-width" if exit_width is not None else f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g} (its length)"
        raise ValueError(f"{flag}: an exit {2 * rec.geometry.r0 / s:.4g} wide puts the whole crowd in the exit "
                         f"half-disc (r0 = {rec.geometry.r0 / s:.4g}; 99 % of the upstream positions lie within "
                         f"{r_ext / s:.4g} of its centre); allowed: an exit narrower than {2 * r_ext / s:.4g} "
                         "(the file's length unit)")
    unbounded = shells_beyond_walls(rec) if rec.geometry.walkable_area is None else None

    def warn():
        # said once the record passed its checks (a refused record gets its one line only), before the
        # calibration's minutes, and kept in the report's caveats
        if unbounded:
            print(f"egress: warning: {unbounded}", file=sys.stderr)

    units = grain_units(rec) if kind == "grains" else None
    cal = calibrate_crowd_record(rec, seed=seed, members=members, n_bootstrap=n_bootstrap, sensitivity=sensitivity,
                                 observation=observation, progress=progress, r_near=R_NEAR, exit_window=EXIT_WINDOW,
                                 units=units, law=law, on_checked=warn)
    geo, u, pos = rec.geometry, rec.units, rec.positions
    wa = geo.walkable_area
    if unbounded:
        cal.caveats.append(unbounded)
    if wa is not None and len(wa.interiors):
        cal.caveats.append(f"the walkable area has {len(wa.interiors)} hole(s) (obstacles); the shells are bounded "
                           "by its outline only")
    cal.extra["own_data"] = {
        "file": rec.provenance["file"], "format": rec.provenance["format"], "fps": u.fps, "unit": u.file_unit,
        "kind": kind, "diameter": diameter, "length_unit": "diameters" if u.length == "d" else "m",
        "exit_line": [x1, y1, x2, y2], "exit_width": geo.exit_width / u.scale,
        "inward": list(geo.inward), "inward_from": "given" if inward is not None else "mean displacement of the crossers",
        "walkable_area": rec.provenance["walkable_area"], "people": rec.n_particles, "frames": int(pos["frame"].nunique()),
        "passages": int(len(rec.events)),
    }
    return cal


#: a shell counts as cut by walls when less than this share of its half-annulus lies where anybody walked
OCCUPIED_MIN = 0.8


def shells_beyond_walls(rec, *, dr: float | None = None) -> str | None:
    """Without a walkable area the shells are whole half-annuli; where walls cut them, part of a
    shell's area holds nobody and its density comes out too low. Returns a warning naming the
    shells the calibration builds (out to the crowd's extent, :meth:`Record.extent`) of which less
    than :data:`OCCUPIED_MIN` lies within the convex hull (grown by dr / 2) of the positions up to
    that extent, else None. A stray far position (one bad row at 1e6 m) neither adds shells (one
    per dr out to it: hours of polygon work) nor stretches the hull over the walls."""
    import shapely

    geo, pos = rec.geometry, rec.positions
    dr = float(dr or rec.units.dr or (1.0 if rec.units.length == "d" else 0.5))
    c = np.asarray(geo.center, float)
    n = np.asarray(geo.inward, float) / np.hypot(*geo.inward)
    xy = pos[["x", "y"]].to_numpy(float)
    up = xy[(xy - c) @ n < 0]
    if len(up) < 3:
        return None
    r = np.hypot(*(up - c).T)
    r_ext = max(float(rec.extent()), geo.r0 + dr)  # the shells calibrate_crowd_record builds
    up, r = up[r <= r_ext], r[r <= r_ext]
    if len(up) < 3:
        return None
    occupied = shapely.MultiPoint(up).convex_hull.buffer(dr / 2)
    # the upstream half-plane as a large box on the far side of the exit line
    t = np.array([-n[1], n[0]])
    big = 4.0 * float(r.max()) + geo.r0 + dr
    half = shapely.Polygon([c + big * t, c + big * t - big * n, c - big * t - big * n, c - big * t])
    low = []
    k, r_out = 1, geo.r0 + dr
    while r_out <= r_ext:
        ring = shapely.Point(c).buffer(r_out, 256).difference(shapely.Point(c).buffer(r_out - dr, 256)).intersection(half)
        frac = ring.intersection(occupied).area / ring.area
        if frac < OCCUPIED_MIN:
            low.append((k, frac))
        k, r_out = k + 1, r_out + dr
    if not low:
        return None
    ks = [k for k, _ in low]
    span = f"{ks[0]}" if len(ks) == 1 else f"{ks[0]}-{ks[-1]}" if ks == list(range(ks[0], ks[-1] + 1)) else \
        ", ".join(map(str, ks))
    fr = [f for _, f in low]
    return (f"no --walkable-area given and shell(s) {span} of {k - 1} (dr = {dr:g} {rec.units.length}) reach beyond "
            f"where anybody walked: only {100 * min(fr):.0f}-{100 * max(fr):.0f} % of their half-annuli lie within "
            f"the positions (walls?), so their densities come out too low; give --walkable-area FILE (WKT or "
            f"geometry XML)")


# ---------------------------------------------------------------------------------------------
# the command-line hook (comparison.commands.calibrate)
# ---------------------------------------------------------------------------------------------

def add_arguments(c) -> None:
    """The ``--trajectories`` options of ``egress calibrate``."""
    g = c.add_argument_group("your own trajectories (docs/own-data.md)")
    g.add_argument("--trajectories", default=None, metavar="FILE",
                   help="a trajectory file: PeTrack/PedPy text, CSV (id,frame,x,y or id,t,x,y), JuPedSim SQLite, "
                        "data-archive HDF5, Vadere, Pathfinder CSV/JSON, crowd:it or Viswalk")
    g.add_argument("--exit-line", default=None, metavar="X1,Y1,X2,Y2",
                   help="the exit (measurement) line, in the file's length unit (write --exit-line=-1,0,1,0 "
                        "when X1 is negative)")
    g.add_argument("--exit-width", type=float, default=None, metavar="W",
                   help="width of the exit (default: the exit line's length); r0 = W/2")
    g.add_argument("--inward", default=None, metavar="X,Y",
                   help="direction of passage through the exit line (default: the way the people who cross "
                        "it went, from the crowd's side to the far side)")
    g.add_argument("--fps", type=float, default=None, help="frame rate, when the file has none (frames per s)")
    g.add_argument("--unit", choices=tuple(UNITS), default=None,
                   help="length unit of the file, when it does not say (JuPedSim/HDF5: m)")
    g.add_argument("--walkable-area", default=None, metavar="FILE",
                   help="WKT polygon, JuPedSim/JPSreport geometry XML, JuPedSim SQLite, Vadere scenario or "
                        "crowd:it floor: bounds the shells (default: the trajectory file's own, if it has one)")
    g.add_argument("--kind", choices=KINDS, default="pedestrians",
                   help="pedestrians (lengths in m) or grains (lengths in diameters, needs --diameter)")
    g.add_argument("--diameter", type=float, default=None, metavar="D",
                   help="grain diameter in the file's length unit (--kind grains)")
    g.add_argument("--format", choices=FORMATS, default="auto", dest="traj_format",
                   help="file format (default auto: by content)")


_OWN_OPTIONS = ("exit_line", "exit_width", "inward", "fps", "unit", "walkable_area", "diameter")


def own_data_given(args) -> bool:
    """True with ``--trajectories``; without it, any of its options is refused (one line)."""
    if getattr(args, "trajectories", None) is not None:
        return True
    given = [o for o in _OWN_OPTIONS if getattr(args, o, None) is not None]
    if getattr(args, "kind", "pedestrians") != "pedestrians":
        given.append("kind")
    if getattr(args, "traj_format", "auto") != "auto":
        given.append("format")
    if given:
        raise ValueError(f"--{given[0].replace('_', '-')}: applies only with --trajectories FILE")
    return False


def calibrate_from_args(args, progress=None):
    """``egress calibrate --trajectories``: check the options, then :func:`calibrate_trajectories`."""
    if args.exit_line is None:
        raise ValueError("--exit-line X1,Y1,X2,Y2: required with --trajectories")
    line = parse_exit_line(args.exit_line)
    inward = parse_numbers(args.inward, 2, "--inward") if args.inward is not None else None
    return calibrate_trajectories(args.trajectories, exit_line=line, fmt=args.traj_format, fps=args.fps,
                                  unit=args.unit, kind=args.kind, diameter=args.diameter,
                                  walkable_area=args.walkable_area, inward=inward, exit_width=args.exit_width,
                                  seed=args.seed, members=args.members or 100, n_bootstrap=args.bootstrap,
                                  sensitivity=args.sensitivity, observation=getattr(args, "observation", None) or "gap",
                                  law=getattr(args, "law", None) or "auto", progress=progress)
