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
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.records.loaders import FORMATS, KINDS, UNITS, load_record, read_walkable_area

__all__ = ["parse_numbers", "passage_direction", "grain_units", "calibrate_trajectories", "add_arguments",
           "own_data_given", "calibrate_from_args"]

#: analysis constants of the pedestrian pipeline (as ``calibrate_experiment``): body size looked for
#: within R_NEAR of the exit, free speed within EXIT_WINDOW past it (metres, or diameters for grains)
R_NEAR = 2.0
EXIT_WINDOW = 1.0


# ---------------------------------------------------------------------------------------------
# exit line, direction, units
# ---------------------------------------------------------------------------------------------

def parse_numbers(text, n: int, name: str) -> tuple[float, ...]:
    """``n`` finite comma-separated numbers, e.g. ``"0.4,0,-0.4,0"``."""
    parts = str(text).replace(" ", "").split(",")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: {text!r}; allowed: {n} finite numbers separated by commas")
    return vals


def passage_direction(pos: pd.DataFrame, ev: pd.DataFrame, line) -> tuple[float, float]:
    """Unit normal of ``line`` pointing the way the crossers went: the sign of the mean
    displacement (first to last position) of the people who cross it (as the shipped experiments,
    :func:`comparison.calibrate.pipeline.crossing_direction`)."""
    from comparison.calibrate.pipeline import crossing_direction

    nx, ny = crossing_direction(pos, ev, line)
    return nx + 0.0, ny + 0.0  # + 0.0: no negative zero


def grain_units(pos: pd.DataFrame, *, center, inward, r0: float, r_extent: float, domain=None):
    """Units of a grain record in diameters: dr = 1 (the diameter), rho_max = the pile's bulk
    packing from Voronoi cells 3 diameters from the walls (the edges of ``domain``) and from free
    edges (:func:`comparison.calibrate.measure.rho_max_bulk_voronoi`, as for the hopper; if no
    frame has enough such cells, the densest time-averaged shell,
    :func:`comparison.calibrate.measure.rho_max_static_pile`, and the method says so), v0 = the
    median speed within one diameter past the exit line, dt = 1 / v0."""
    from comparison.calibrate.measure import measure_units, rho_max_bulk_voronoi, rho_max_static_pile
    from comparison.calibrate.pipeline import draining_geometry
    from discrete.extraction import shell_occupancies

    probe = draining_geometry(center=center, inward=inward, r0=r0, dr=1.0, r_extent=r_extent, domain=domain)
    shells = shell_occupancies(pos, probe)
    try:
        bulk = rho_max_bulk_voronoi(pos, domain=domain)
        rho_max, how = bulk.value, f"bulk packing of the pile: {bulk.method}"
    except ValueError as exc:
        rho_max, shell_at = rho_max_static_pile(shells)
        how = f"packing of the pile: densest time-averaged shell ({shell_at}); no Voronoi bulk ({exc})"
    u = measure_units(pos, shells, center=center, inward=inward, r_near=R_NEAR, exit_window=EXIT_WINDOW, dr=1.0,
                      rho_max=rho_max)
    method = dict(u.method, dr="1 grain diameter (lengths in diameters)", rho_max=how)
    return dataclasses.replace(u, method=method)


def _polygon_domain(poly):
    """A shapely polygon as the vertex list ShellGeometry takes (exterior ring, no repeated end)."""
    return tuple(map(tuple, np.asarray(poly.exterior.coords)[:-1].tolist()))


def calibrate_trajectories(path: str | Path, *, exit_line, fmt: str = "auto", fps: float | None = None,
                           unit: str | None = None, kind: str = "pedestrians", diameter: float | None = None,
                           walkable_area: str | Path | None = None, inward=None, exit_width: float | None = None,
                           seed: int = 0, members: int = 100, n_bootstrap: int = 200, sensitivity: bool = True,
                           observation: str = "gap", law: str = "auto", progress=None):
    """Calibrate p(rho, r) from a trajectory file and cross-validate the shell model.

    ``exit_line`` = (x1, y1, x2, y2), ``inward`` = (x, y) (direction of passage; default: the way
    the crossers went, :func:`passage_direction`) and ``exit_width`` (default: the line's length;
    r0 = half of it) in the file's length unit. Everything is checked (file, line, area) before
    the calibration starts. Returns a :class:`comparison.calibrate.pipeline.Calibration` whose
    ``extra["own_data"]`` records the input.
    """
    import shapely

    from comparison.calibrate.pipeline import calibrate_positions, crowd_extent
    from comparison.records.datasets import crossing_times

    x1, y1, x2, y2 = (float(v) for v in exit_line)
    if (x1, y1) == (x2, y2):
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: the two end points must differ")
    if inward is not None:
        ix, iy = (float(v) for v in inward)
        if not (math.isfinite(ix) and math.isfinite(iy)) or math.hypot(ix, iy) == 0:
            raise ValueError(f"--inward {inward!r}: allowed: a non-zero direction X,Y")
        if abs(ix * (y2 - y1) - iy * (x2 - x1)) <= 1e-12 * math.hypot(ix, iy) * math.hypot(x2 - x1, y2 - y1):
            raise ValueError(f"--inward {ix:g},{iy:g}: is parallel to the exit line; allowed: a direction across it")
    if exit_width is not None and not (math.isfinite(float(exit_width)) and float(exit_width) > 0):
        raise ValueError(f"--exit-width: {exit_width!r}; allowed: a number > 0 (the file's length unit)")
    rec = load_record(path, fmt=fmt, fps=fps, unit=unit, kind=kind, diameter=diameter)
    pos, s = rec.positions, rec.scale
    wa, wa_src = rec.walkable_area, rec.walkable_source
    if walkable_area is not None:
        wa, wa_src = read_walkable_area(walkable_area, scale=s), str(walkable_area)
    line = ((x1 * s, y1 * s), (x2 * s, y2 * s)) if s != 1.0 else ((x1, y1), (x2, y2))
    lu = "diameters" if rec.length == "d" else "m"
    xmin, xmax = float(pos["x"].min()), float(pos["x"].max())
    ymin, ymax = float(pos["y"].min()), float(pos["y"].max())
    seg = shapely.LineString(line)
    if not shapely.box(xmin, ymin, xmax, ymax).intersects(seg):
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: lies outside the data's extent x in "
                         f"[{xmin / s:.4g}, {xmax / s:.4g}], y in [{ymin / s:.4g}, {ymax / s:.4g}] (file units)")
    if wa is not None and not wa.intersects(shapely.box(xmin, ymin, xmax, ymax)):
        b = [v / s for v in wa.bounds]
        raise ValueError(f"--walkable-area {wa_src}: does not overlap the data (area x in [{b[0]:.4g}, {b[2]:.4g}], "
                         f"y in [{b[1]:.4g}, {b[3]:.4g}]; data x in [{xmin / s:.4g}, {xmax / s:.4g}], y in "
                         f"[{ymin / s:.4g}, {ymax / s:.4g}], file units): another unit?")
    ev = crossing_times(pos, line)
    n_people = int(pos["particle"].nunique())
    if len(ev) == 0:
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: nobody of the {n_people} people crosses it "
                         f"(data extent x in [{xmin / s:.4g}, {xmax / s:.4g}], y in [{ymin / s:.4g}, {ymax / s:.4g}])")
    if len(ev) < 2:
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: only {len(ev)} person crosses it; "
                         "the calibration needs at least 2 passages")
    if inward is None:
        inward_v = passage_direction(pos, ev, line)
    else:
        n = math.hypot(ix, iy)
        inward_v = (ix / n, iy / n)
    center = (0.5 * (line[0][0] + line[1][0]), 0.5 * (line[0][1] + line[1][1]))
    width = (float(exit_width) * s) if exit_width is not None else math.hypot(line[1][0] - line[0][0],
                                                                              line[1][1] - line[0][1])
    r0 = width / 2
    domain = _polygon_domain(wa) if wa is not None else None
    units = None
    if kind == "grains":
        units = grain_units(pos, center=center, inward=inward_v, r0=r0,
                            r_extent=crowd_extent(pos, center=center, inward=inward_v), domain=domain)
    cal = calibrate_positions(f"trajectories:{rec.path.name}", pos, ev, center=center, inward=inward_v, r0=r0,
                              seed=seed, members=members, n_bootstrap=n_bootstrap, sensitivity=sensitivity,
                              observation=observation, progress=progress, r_near=R_NEAR, exit_window=EXIT_WINDOW,
                              units=units, domain=domain, law=law)
    if wa is not None and len(wa.interiors):
        cal.caveats.append(f"the walkable area has {len(wa.interiors)} hole(s) (obstacles); the shells are bounded "
                           "by its outline only")
    cal.extra["own_data"] = {
        "file": str(rec.path), "format": rec.format, "fps": rec.fps, "unit": rec.unit, "kind": kind,
        "diameter": diameter, "length_unit": lu, "exit_line": [x1, y1, x2, y2], "exit_width": width / s,
        "inward": list(inward_v), "inward_from": "given" if inward is not None else "mean displacement of the crossers",
        "walkable_area": wa_src, "people": n_people, "frames": int(pos["frame"].nunique()),
        "passages": int(len(ev)),
    }
    return cal


# ---------------------------------------------------------------------------------------------
# the command-line hook (comparison.commands.calibrate)
# ---------------------------------------------------------------------------------------------

def add_arguments(c) -> None:
    """The ``--trajectories`` options of ``egress calibrate``."""
    g = c.add_argument_group("your own trajectories (docs/own-data.md)")
    g.add_argument("--trajectories", default=None, metavar="FILE",
                   help="a trajectory file: PeTrack/PedPy text, CSV (id,frame,x,y or id,t,x,y), JuPedSim SQLite "
                        "or data-archive HDF5")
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
                   help="WKT polygon, JuPedSim/JPSreport geometry XML or JuPedSim SQLite: bounds the shells "
                        "(default: the trajectory file's own, if it has one)")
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
    line = parse_numbers(args.exit_line, 4, "--exit-line")
    inward = parse_numbers(args.inward, 2, "--inward") if args.inward is not None else None
    return calibrate_trajectories(args.trajectories, exit_line=line, fmt=args.traj_format, fps=args.fps,
                                  unit=args.unit, kind=args.kind, diameter=args.diameter,
                                  walkable_area=args.walkable_area, inward=inward, exit_width=args.exit_width,
                                  seed=args.seed, members=args.members or 100, n_bootstrap=args.bootstrap,
                                  sensitivity=args.sensitivity, observation=getattr(args, "observation", None) or "gap",
                                  law=getattr(args, "law", None) or "auto", progress=progress)
