"""Social-force evacuation simulator (Helbing, Farkas & Vicsek, Nature 407, 487, 2000).

Equation of motion of pedestrian i (mass m_i, radius r_i, desired speed v0_i, direction e_i):

    m_i dv_i/dt = m_i (v0_i e_i - v_i)/tau + sum_j f_ij + sum_W f_iW [+ xi_i]

    f_ij = {A exp[(r_ij - d_ij)/B] + k g(r_ij - d_ij)} n_ij + kappa g(r_ij - d_ij) Dv^t_ji t_ij
    f_iW = {A_w exp[(r_i - d_iW)/B_w] + k g(r_i - d_iW)} n_iW - kappa g(r_i - d_iW) (v_i . t_iW) t_iW

with r_ij = r_i + r_j, d_ij = |x_i - x_j|, n_ij = (x_i - x_j)/d_ij, t_ij = (-n2, n1),
Dv^t_ji = (v_j - v_i) . t_ij, g(x) = max(x, 0); d_iW, n_iW from the nearest point of each wall
segment (a vertex shared by segments is one contact); A_w = A, B_w = B as in the paper unless
``A_wall`` / ``B_wall`` are given (JuPedSim's ``obstacle_scale``; the fit of the experiments' flows
uses them). xi_i is an optional white-noise force of
strength ``noise`` (N s^1/2). Defaults are the paper's: m = 80 kg, tau = 0.5 s, A = 2000 N,
B = 0.08 m, k = 1.2e5 kg/s^2, kappa = 2.4e5 kg/(m s), diameters uniform in [0.5, 0.7] m.

Effects (``effects=``): ``repulsion`` (the A exp term), ``body_force`` (k g), ``friction``
(kappa g, pairs and walls), ``walls`` (every wall force), ``fluctuations`` (xi), ``anisotropy``
(the A exp term of j on i times w(phi_ij) = lambda + (1 - lambda)(1 + cos phi_ij)/2, phi_ij the
angle between i's desired direction and the direction to j: Helbing & Molnar, PRE 51, 4282, 1995;
``lambda_aniso`` = 1 is the isotropic force), ``elliptical`` (the A exp term on the semi-minor
axis b of an ellipse stretched along the relative velocity, A exp[(r_ij - b_ij)/B] grad b_ij,
2 b_ij = sqrt((d_ij + |d_ij - y_ij|)^2 - |y_ij|^2), y_ij = (v_j - v_i) ``dt_ellipse``: the
elliptical specification II of Johansson, Helbing & Shukla, Adv. Complex Syst. 10, 271, 2007;
b = d at dt_ellipse = 0), ``geodesic`` (the desired direction from the route field,
:mod:`discrete.routing`), ``turning`` (bodies that turn, below). Each mask runs its own compiled kernel
(:mod:`discrete._social_force_kernels`); an effect that is off is not computed.

Turning (effect ``turning``): each body is an ellipse, its shoulder breadth 2 r_i across its facing
f_i and its depth 2 a_i = ``depth_ratio`` 2 r_i along it; in every pair and wall term r_i + r_j
(r_i) becomes rho_i(n_ij) + rho_j(n_ij) (rho_i(n_iW)), rho(n) = sqrt(a^2 (n.f)^2 + r^2 (n.f_perp)^2)
(the support function of the ellipse). f_i is the desired direction e_i turned by theta_i, which
relaxes (time ``turn_tau``) towards theta*_i = +-(pi/2) min(1, S_i / ``turn_force``), S_i the
smaller of the lateral contact pushes k g (n . e_perp) from i's two sides: a person squeezed from
both sides turns its shoulders (up to sideways, width 2 a_i across e_i), and back when free.

Time step: adaptive, from the stiffness of the current contacts (docs/social_force.md): dt =
min(dt_max, dt_safety * 4/(gamma + sqrt(gamma^2 + 4 omega^2)), max_displacement / v_max), with
omega^2 = max_i 2 K_i/m_i (K_i = sum of the normal-force stiffnesses on i) and gamma = max_i
2 kappa G_i/m_i + 1/tau (G_i = sum of overlaps on i; with ``elliptical`` plus its velocity coupling):
the stability limit of semi-implicit Euler
for a damped oscillator, with the Gershgorin bound for a crowd of contacts.

Exit: a person whose centre crosses the door line between its ends has left (an event, time
interpolated inside the step); they are simulated on (desired direction straight out) until
``removal_distance`` past the line, then removed.

Entries (``starts``): a person due at t_enter > 0 whose disc would overlap anybody present
(d < r_i + r_j + ``entry_gap``) waits, and is retried every step until the spot is free (actual
entry times in ``final.t_entered``; delays in the diagnostics); the start configuration
(t_enter = 0) is placed as given. Walls: a step that would carry a centre across a wall segment is
undone (the person stays where it was, without its velocity component normal to that wall), so
walls cannot be tunnelled; such steps are counted (``wall_crossings``).

Tables (columns in :mod:`comparison.columns`, docs/tables.md): ``events`` (run, particle, t),
``shells`` (t, shell, r, n, area) and ``transitions`` through :mod:`discrete.extraction`
(densities in 1/m^2), ``trajectories`` (particle, frame, t, x, y) on request.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from comparison.columns import ESCAPE_EVENT_COLUMNS, PARTICLE, RUN, TIME
from continuum.validate import check_number
from discrete import _social_force_kernels as _k
from discrete import geometry as geo

__all__ = ["EFFECTS", "DEFAULT_EFFECTS", "DEFAULTS", "SocialForceResult", "run", "interaction_forces",
           "TRAJECTORY_COLUMNS", "N_MAX", "BODIES", "SHOULDER_BREADTH", "shoulder_diameters", "route_field"]

# the effects and keys (discrete.social_force_params: no pandas, no kernels), re-exported
from discrete.social_force_params import (DEFAULT_EFFECTS, DEFAULTS, DURATION_MAX, EFFECTS, N_MAX,  # noqa: E402
                                          TRAJECTORY_COLUMNS)

#: Body-size rules (``bodies=``): "uniform" diameters uniform in [diameter_min, diameter_max] (the
#: paper's 0.5-0.7 m); "shoulders" the published shoulder breadths (:data:`SHOULDER_BREADTH`).
BODIES = ("uniform", "shoulders")
#: Bideltoid shoulder breadth (m) of British adults aged 19-65: (mean, SD) of men and of women, the
#: 5th percentile of women and 95th of men (Pheasant & Haslegrave, Bodyspace, 3rd ed., 2006)
#: [unverified: recalled; the same source's biacromial row, men 400 / women 355 mm median, is
#: confirmed on its public copy, and ANSUR II 2012 gives US Army men a 509 mm median bideltoid
#: breadth]. A body disc of that diameter is the person's width, the dimension a bottleneck admits.
SHOULDER_BREADTH = {"men": (0.465, 0.028), "women": (0.395, 0.024), "p05_women": 0.355, "p95_men": 0.510}


def shoulder_diameters(n: int, rng: np.random.Generator, *, max_diameter: float | None = None) -> np.ndarray:
    """Body diameters (m) of ``n`` people from the published shoulder breadths
    (:data:`SHOULDER_BREADTH`): men and women half each (drawn per person), normal within each,
    truncated to [5th percentile of women, 95th of men] and to ``max_diameter`` (the exit width: a
    disc cannot turn its shoulders to pass, a person can) by redrawing. Reads no recording."""
    sb = SHOULDER_BREADTH
    hi = sb["p95_men"] if max_diameter is None else min(sb["p95_men"], float(max_diameter))
    lo = sb["p05_women"]
    if hi <= lo:
        raise ValueError(f"door_width: {hi:.3g} m admits no published shoulder breadth (>= {lo} m); "
                         "allowed: a wider exit or bodies = 'uniform'")
    out = np.empty(int(n))
    todo = np.arange(int(n))
    while todo.size:
        men = rng.random(todo.size) < 0.5
        mu = np.where(men, sb["men"][0], sb["women"][0])
        sd = np.where(men, sb["men"][1], sb["women"][1])
        d = mu + sd * rng.standard_normal(todo.size)
        ok = (d >= lo) & (d <= hi)
        out[todo[ok]] = d[ok]
        todo = todo[~ok]
    return out


_ROUTES: dict = {}


def route_field(walls: np.ndarray, door, outward, *, clearance: float, spacing: float, bounds):
    """:func:`discrete.routing.geodesic_field`, cached per process on its inputs (a study replays one
    room many times)."""
    from discrete import routing

    w = np.ascontiguousarray(walls, float)
    key = (w.tobytes(), tuple(map(tuple, np.asarray(door, float))), tuple(map(float, outward)), round(float(clearance), 9),
           round(float(spacing), 9), tuple(round(float(b), 9) for b in bounds))
    if key not in _ROUTES:
        if len(_ROUTES) > 32:
            _ROUTES.clear()
        _ROUTES[key] = routing.geodesic_field(w, door, outward, clearance=clearance, spacing=spacing, bounds=bounds,
                                              margin=0.0)
    return _ROUTES[key]


@dataclass
class SocialForceResult:
    """Result of :func:`run`.

    exit_times : sorted exit times (s) of those who left. events : DataFrame[run, particle, t].
    shells, transitions : tables of :mod:`discrete.extraction` (None with ``shells=False``).
    trajectories : DataFrame[particle, frame, t, x, y] (``trajectories=True``) or None; frame =
    round(t / sample_dt). params : every parameter used. diagnostics : max overlaps (m), max
    speed (m/s), max interaction force (N), time-step statistics, counts (evacuated + present +
    waiting = N; waiting includes entries held back for space), delayed entries and their
    delays, wall crossings (steps undone at a wall; 0 in a well-resolved run), wall and kernel
    times. final : DataFrame[particle, status, x, y, vx, vy, r, t_entered] at the end
    (t_entered: actual entry time, NaN if still waiting).
    """

    exit_times: np.ndarray
    events: pd.DataFrame
    shells: pd.DataFrame | None
    transitions: pd.DataFrame | None
    params: dict
    trajectories: pd.DataFrame | None
    diagnostics: dict
    final: pd.DataFrame = field(repr=False, default=None)


def _num(name, value, lo=None, hi=None, lo_open=False, integer=False):
    return check_number(name, value, lo=lo, hi=hi, lo_open=lo_open, integer=integer)


def _segments(walls, name="walls") -> np.ndarray:
    try:
        w = np.asarray(walls, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected segments ((x1, y1), (x2, y2)) or rows (x1, y1, x2, y2)") from None
    if w.size == 0:
        return np.zeros((0, 4))
    if w.ndim == 3 and w.shape[1:] == (2, 2):
        w = w.reshape(-1, 4)
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError(f"{name}: expected segments ((x1, y1), (x2, y2)) or rows (x1, y1, x2, y2), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{name}: coordinates must be finite")
    keep = np.hypot(w[:, 2] - w[:, 0], w[:, 3] - w[:, 1]) > 1e-12
    return np.ascontiguousarray(w[keep])


def _vertex_table(walls: np.ndarray):
    """Vertex ids of segment ends (equal coordinates within 1e-9 m = one vertex) and, per vertex,
    the segments that end there (CSR)."""
    m = len(walls)
    if m == 0:
        return np.zeros((0, 2), np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64)
    ends = np.vstack([walls[:, :2], walls[:, 2:]])
    key = np.round(ends / 1e-9).astype(np.int64)
    _, vid = np.unique(key, axis=0, return_inverse=True)
    vid = vid.ravel()
    vert_of = np.ascontiguousarray(np.stack([vid[:m], vid[m:]], axis=1).astype(np.int64))
    seg_ids = np.concatenate([np.arange(m), np.arange(m)])
    order = np.argsort(vid, kind="stable")
    nv = int(vid.max()) + 1
    vstart = np.zeros(nv + 1, np.int64)
    np.add.at(vstart, vid + 1, 1)
    vstart = np.cumsum(vstart)
    return vert_of, vstart.astype(np.int64), seg_ids[order].astype(np.int64)


def _effects(effects) -> tuple[bool, ...]:
    if isinstance(effects, str) or not all(isinstance(e, str) for e in effects):
        raise ValueError(f"effects: expected a list of names from {list(EFFECTS)}, got {effects!r}")
    for e in effects:
        if e not in EFFECTS:
            raise ValueError(f"effects: {e!r} is unknown; allowed: {', '.join(EFFECTS)}")
    return tuple(e in effects for e in EFFECTS)


def _dist_to_walls(xy: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance of points (N, 2) to the nearest wall segment."""
    d = np.full(len(xy), np.inf)
    for x1, y1, x2, y2 in walls:
        ex, ey = x2 - x1, y2 - y1
        t = np.clip(((xy[:, 0] - x1) * ex + (xy[:, 1] - y1) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        d = np.minimum(d, np.hypot(xy[:, 0] - x1 - t * ex, xy[:, 1] - y1 - t * ey))
    return d


_points_in_polygon = geo.points_in_polygon


def random_positions(geometry: geo.Geometry, radii: np.ndarray, rng: np.random.Generator, *,
                     wall_clearance: float = 0.05) -> np.ndarray:
    """Non-overlapping random starting positions in ``geometry.spawn`` (random sequential
    adsorption, compiled), each body ``wall_clearance`` from every wall and upstream of the door."""
    poly = geometry.spawn or geometry.domain
    if poly is None:
        raise ValueError("starts: no spawn region; give a spawn/domain polygon or explicit starts")
    poly = np.ascontiguousarray(poly, dtype=float)
    n = len(radii)
    area = geo.polygon_area(poly)
    fill = float(np.sum(np.pi * radii ** 2)) / max(area, 1e-300)
    if fill > 0.5:
        raise ValueError(f"n_pedestrians: {n} bodies cover {fill:.0%} of the {area:.1f} m^2 room; "
                         "allowed: at most 50 % (a bigger room or fewer people)")
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    h = 2 * float(radii.max())
    ncx = max(1, int((hi[0] - lo[0]) / h) + 1)
    ncy = max(1, int((hi[1] - lo[1]) / h) + 1)
    out = np.zeros((n, 2))
    cx, cy = geometry.door_center
    nx, ny = geometry.outward
    placed = 0
    for _attempt in range(50):
        cand = lo + rng.random((max(20 * n, 1000), 2)) * (hi - lo)
        # a further attempt replays the bodies placed so far, then tries fresh candidates
        placed = _k.place_rsa(np.vstack([out[:placed], cand]) if placed else cand, radii, poly, geometry.walls,
                              wall_clearance, cx, cy, nx, ny, lo[0], lo[1], h, ncx, ncy, out)
        if placed == n:
            return out
    raise ValueError(f"n_pedestrians: could place only {placed} of {n} bodies without overlap; "
                     "allowed: fewer people or a bigger room")


def _build_geometry(kw: dict, door_width: float) -> geo.Geometry:
    walls, door, xml = kw.pop("walls"), kw.pop("door"), kw.pop("geometry_xml")
    outward, domain, spawn = kw.pop("outward"), kw.pop("domain"), kw.pop("spawn")
    if isinstance(walls, geo.Geometry):
        return walls
    if walls is None and xml is None:
        if door is not None:
            raise ValueError("door: a door needs walls or geometry_xml (the default room has its own door)")
        return geo.default_room(width=kw["room_width"], depth=kw["room_depth"], door_width=door_width,
                                corridor_length=kw["corridor_length"])
    segs = _segments(walls) if walls is not None else np.zeros((0, 4))
    if xml is not None:
        xg = geo.read_geometry_xml(xml)
        segs = np.vstack([segs, xg.walls])
        if domain is None and len(xg.subrooms) == 1:
            domain = xg.subrooms[0]
        if door is None and len(xg.doors) == 1:
            door = xg.doors[0]
    if door is None:
        raise ValueError("door: required with walls/geometry_xml; expected ((x1, y1), (x2, y2)), the exit line")
    d = np.asarray(door, float)
    if d.shape != (2, 2) or not np.all(np.isfinite(d)):
        raise ValueError(f"door: expected ((x1, y1), (x2, y2)) with finite numbers, got {door!r}")
    if outward is None:
        ref = kw.get("_start_centroid")
        if ref is None and (spawn or domain):
            ref = np.asarray(spawn or domain, float).mean(axis=0)
        if ref is None:
            raise ValueError("outward: required (the direction of passage through the door) when neither "
                             "starts nor a spawn/domain polygon tell where the crowd is")
        tang = d[1] - d[0]
        nrm = np.array([-tang[1], tang[0]])
        outward = nrm if np.dot(d.mean(axis=0) - ref, nrm) > 0 else -nrm
    return geo.Geometry(walls=segs, door=tuple(map(tuple, d)), outward=tuple(outward), domain=domain,
                        spawn=spawn, name="walls" if xml is None else str(xml))


def run(*, n_pedestrians: int | None = 200, door_width: float | None = None, desired_speed: float = 1.0,
        duration: float = 300.0, seed: int = 0, effects: Sequence[str] = DEFAULT_EFFECTS,
        walls=None, door=None, outward=None, geometry_xml: str | Path | None = None,
        domain=None, spawn=None, starts=None, radii=None, bodies: str = "uniform", shells: bool = True,
        n_shells: int | None = None,
        trajectories: bool = False, stop_when_empty: bool = True,
        progress: Callable[[float, str], None] | None = None, **scene_keys) -> SocialForceResult:
    """Simulate an evacuation with the social-force model (module docstring: equations, step).

    Parameters
    ----------
    n_pedestrians : people (random non-overlapping starts in the room), or None with ``starts``.
    door_width : door of the default room (m; None = 1 m); with ``walls``/``geometry_xml`` the
        length of ``door`` is the width (pass None or the same value).
    desired_speed : v0 (m/s) of everybody. duration : simulated time limit (s). seed : int.
    effects : subset of :data:`EFFECTS`.
    walls : wall segments ((x1, y1), (x2, y2)) / rows (x1, y1, x2, y2), or a
        :class:`discrete.geometry.Geometry`; None = the default room (``room_width`` x
        ``room_depth``, door in the middle of the wall x = room_depth). geometry_xml : a
        JuPedSim/JPSreport geometry file whose walls are added. door : the exit line; outward :
        direction of passage (default: away from the crowd). domain / spawn : polygons of the
        accessible region (shell areas) / of random starts.
    starts : array (N, 3) of (t_enter, x, y): each person appears there at that time (velocity
        0); one due at t_enter > 0 waits until its disc is ``entry_gap`` clear of everybody
        present. radii : (N,) body radii (m); without them ``bodies`` (:data:`BODIES`) draws them:
        "uniform" in [diameter_min, diameter_max]/2, "shoulders" the published shoulder breadths
        (:func:`shoulder_diameters`, at most the door width).
    shells, n_shells : record shells/transitions (:mod:`discrete.extraction`) every ``shell_dt``.
    trajectories : record (particle, frame, t, x, y) every ``sample_dt`` (people in the room and
        those past the exit line not yet removed).
    stop_when_empty : end when nobody is waiting or in the room (at the next sample time).
    progress : ``progress(fraction, message)`` between chunks.
    scene_keys : the parameters of :data:`DEFAULTS` (mass, tau, A, B, A_wall, B_wall, k, kappa, diameter_min,
        diameter_max, noise, cutoff, dt_max, dt_safety, max_displacement, dt_fixed,
        removal_distance, door_lookahead, room_width, room_depth, corridor_length,
        wall_clearance, entry_gap, shell_dr, shell_dt, sample_dt).

    Every argument is checked before any work; a bad one raises ValueError naming it and the
    allowed range.
    """
    t_wall0 = time.perf_counter()
    unknown = [k for k in scene_keys if k not in DEFAULTS]
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown keyword; allowed: {', '.join(DEFAULTS)}")
    p: dict[str, Any] = {}
    for name, (default, lo, hi, lo_open, _doc) in DEFAULTS.items():
        v = scene_keys.get(name, default)
        p[name] = None if v is None else _num(name, v, lo, hi, lo_open)
    mask = _effects(effects)
    REP, BODY, FRIC, WALLS, NOISE, ANISO, ELLIPT, GEO, TURN = mask
    if bodies not in BODIES:
        raise ValueError(f"bodies: {bodies!r}; allowed: {', '.join(BODIES)}")
    v0 = _num("desired_speed", desired_speed, 0.0, 20.0)
    duration = _num("duration", duration, 0.0, DURATION_MAX, lo_open=True)
    seed = _num("seed", seed, 0, 2**63 - 1, integer=True)
    n_shells = None if n_shells is None else _num("n_shells", n_shells, 1, 10_000, integer=True)
    for name, flag in (("shells", shells), ("trajectories", trajectories), ("stop_when_empty", stop_when_empty)):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"{name}: expected True or False, got {flag!r}")
    if p["diameter_min"] > p["diameter_max"]:
        raise ValueError(f"diameter_min: {p['diameter_min']} > diameter_max {p['diameter_max']}; allowed: min <= max")

    # people: explicit starts or a count
    if starts is not None:
        st = np.asarray(starts, dtype=float)
        if st.ndim != 2 or st.shape[1] != 3 or len(st) == 0 or not np.all(np.isfinite(st)):
            raise ValueError(f"starts: expected a finite array (N, 3) of (t_enter, x, y) with N >= 1, got shape {st.shape}")
        if n_pedestrians is not None and int(n_pedestrians) != len(st):
            raise ValueError(f"n_pedestrians: {n_pedestrians} but starts has {len(st)} rows; allowed: None or {len(st)}")
        n = len(st)
        if st[:, 0].min() < 0:
            raise ValueError("starts: entry times must be >= 0 s (people entering after duration never enter)")
    else:
        if n_pedestrians is None:
            raise ValueError("n_pedestrians: required without starts; allowed: an integer in [1, %d]" % N_MAX)
        st = None
    n = _num("n_pedestrians", n if st is not None else n_pedestrians, 1, N_MAX, integer=True)
    if n > N_MAX:
        raise ValueError(f"n_pedestrians: {n} is out of range; allowed: an integer in [1, {N_MAX}]")
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    if radii is not None:
        rad = np.asarray(radii, dtype=float).reshape(-1)
        if rad.shape != (n,) or not np.all(np.isfinite(rad)) or rad.min() <= 0.05 or rad.max() > 1.0:
            raise ValueError(f"radii: expected {n} finite radii in (0.05, 1] m, got shape {rad.shape}")
    elif bodies == "uniform":
        rad = 0.5 * rng.uniform(p["diameter_min"], p["diameter_max"], n)
    else:
        rad = None  # after the geometry (the door width bounds them)

    # geometry
    gkw = dict(walls=walls, door=door, geometry_xml=geometry_xml, outward=outward, domain=domain, spawn=spawn,
               room_width=p["room_width"], room_depth=p["room_depth"], corridor_length=p["corridor_length"])
    if st is not None:
        gkw["_start_centroid"] = st[:, 1:].mean(axis=0)
    if walls is None and geometry_xml is None:
        door_width = _num("door_width", 1.0 if door_width is None else door_width, 0.0, p["room_width"],
                          lo_open=True)
    G = _build_geometry(gkw, door_width if door_width is not None else 1.0)
    if walls is not None or geometry_xml is not None:
        if door_width is not None and abs(float(door_width) - G.door_width) > 1e-6:
            raise ValueError(f"door_width: {door_width} differs from the door's length {G.door_width:.6g} m; "
                             "pass None or the same width")
    door_w = G.door_width
    if rad is None:
        rad = 0.5 * shoulder_diameters(n, rng, max_diameter=door_w)
    if TURN:  # a turned body passes a door as wide as its depth
        if door_w < 2 * p["depth_ratio"] * rad.min():
            raise ValueError(f"door_width: {door_w:.3g} m is narrower than every turned body (smallest depth "
                             f"{2 * p['depth_ratio'] * rad.min():.3g} m); allowed: at least the smallest depth")
    elif door_w < 2 * rad.min():
        raise ValueError(f"door_width: {door_w:.3g} m is narrower than every body (smallest diameter "
                         f"{2 * rad.min():.3g} m); allowed: at least the smallest diameter")
    if p["cutoff"] < 2 * rad.max():
        raise ValueError(f"cutoff: {p['cutoff']} m is shorter than the largest contact distance "
                         f"{2 * rad.max():.3g} m; allowed: >= 2 r_max")
    (dx1, dy1), (dx2, dy2) = G.door
    cxd, cyd = G.door_center
    uxd, uyd = (dx2 - dx1) / door_w, (dy2 - dy1) / door_w
    nxd, nyd = G.outward

    if st is not None:
        xy = st[:, 1:].copy()
        t_enter = st[:, 0].copy()
        s = (xy[:, 0] - cxd) * nxd + (xy[:, 1] - cyd) * nyd
        if np.any(s >= 0):
            raise ValueError(f"starts: {int((s >= 0).sum())} start positions lie on or past the exit line; "
                             "allowed: upstream of the door")
    else:
        xy = random_positions(G, rad, rng, wall_clearance=p["wall_clearance"])
        t_enter = np.zeros(n)
    if p["shell_dt"] is None:
        p["shell_dt"] = p["shell_dr"] / v0 if v0 > 0 else 1.0

    # cell grid over everything (walls, door, starts) plus the removal zone
    bx = [*G.bounds()]
    pts = np.vstack([xy, np.asarray(G.door) + np.array([nxd, nyd]) * (p["removal_distance"] + 1.0)])
    x_lo, y_lo = min(bx[0], pts[:, 0].min()) - 1.0, min(bx[1], pts[:, 1].min()) - 1.0
    x_hi, y_hi = max(bx[2], pts[:, 0].max()) + 1.0, max(bx[3], pts[:, 1].max()) + 1.0
    h = float(p["cutoff"])
    ncx, ncy = int((x_hi - x_lo) / h) + 1, int((y_hi - y_lo) / h) + 1
    while ncx * ncy > 4_000_000:  # a huge, sparse room: coarser cells keep the grid small
        h *= 2.0
        ncx, ncy = int((x_hi - x_lo) / h) + 1, int((y_hi - y_lo) / h) + 1

    # shells
    rec = None
    if shells:
        from discrete.extraction import ShellGeometry, ShellRecorder

        if n_shells is None:
            corners = (G.domain if G.domain is not None else
                       [(x_lo, y_lo), (x_lo, y_hi), (x_hi, y_lo), (x_hi, y_hi)])
            reach = max(math.hypot(x - cxd, y - cyd) for x, y in corners)
            n_shells = int(min(1000, max(1, math.ceil((reach - door_w / 2) / p["shell_dr"]))))
        # areas on the region body centres reach: the walls thickened by the mean body radius (issue 14)
        sgeo = ShellGeometry(center=(cxd, cyd), inward=(nxd, nyd), r0=door_w / 2, dr=p["shell_dr"],
                             n_shells=int(n_shells), domain=G.domain, walls=G.walls if len(G.walls) else None,
                             particle_radius=float(np.mean(rad)) if len(G.walls) else 0.0)
        rec = ShellRecorder(sgeo)

    # state
    pos = np.ascontiguousarray(xy, dtype=np.float64)
    vel = np.zeros((n, 2))
    mass = np.full(n, p["mass"])
    v0a = np.full(n, v0)
    status = np.zeros(n, np.int8)
    exit_t = np.full(n, np.nan)
    wait_order = np.argsort(t_enter, kind="stable").astype(np.int64)
    wait_ptr = np.zeros(2, np.int64)  # next not yet due, number held back for space
    held = np.zeros(n, np.int64)
    entered = np.zeros(n, np.int64)
    t_in = np.full(n, np.nan)
    vert_of, vstart, vseg = _vertex_table(G.walls)
    par = np.zeros(_k.N_PAR)
    par[[_k.P_TAU, _k.P_A, _k.P_B, _k.P_K, _k.P_KAPPA, _k.P_CUTOFF, _k.P_DTMAX, _k.P_SAFETY, _k.P_MAXDISP,
         _k.P_NOISE, _k.P_REMOVAL, _k.P_LOOK]] = [
        p["tau"], p["A"], p["B"], p["k"], p["kappa"], p["cutoff"], p["dt_max"], p["dt_safety"],
        p["max_displacement"], p["noise"], p["removal_distance"], p["door_lookahead"]]
    par[[_k.P_CX, _k.P_CY, _k.P_UX, _k.P_UY, _k.P_NX, _k.P_NY, _k.P_HALFW, _k.P_GX0, _k.P_GY0, _k.P_GH]] = [
        cxd, cyd, uxd, uyd, nxd, nyd, door_w / 2, x_lo, y_lo, h]
    par[_k.P_DTFIX] = p["dt_fixed"] or 0.0
    par[_k.P_ENTRY_GAP], par[_k.P_RMAX] = p["entry_gap"], float(rad.max())
    par[_k.P_AW] = p["A"] if p["A_wall"] is None else p["A_wall"]
    par[_k.P_BW] = p["B"] if p["B_wall"] is None else p["B_wall"]
    par[_k.P_LAMBDA] = p["lambda_aniso"]
    par[_k.P_DT_ELLIPSE] = p["dt_ellipse"]
    E = np.zeros((n, 3))  # desired directions (anisotropy, turning), velocity coupling (elliptical)
    route = np.zeros((1, 1, 2))
    T = np.zeros((n, _k.N_TURN))  # turning: half depths, turn angles, facings, squeezes
    if TURN:
        T[:, _k.T_HALF_DEPTH] = p["depth_ratio"] * rad
        par[_k.P_TURN_F], par[_k.P_TURN_TAU] = p["turn_force"], p["turn_tau"]
        par[_k.P_TURN_SOCIAL] = 1.0 if p["turn_social"] > 0.5 else 0.0
    if GEO:
        rh = p["route_spacing"]
        clear = p["route_clearance"]
        if clear is None:  # a body radius, on the grid (stable across seeds), the door kept open
            clear = min(math.floor(float(np.median(rad)) / rh) * rh, door_w / 2 - 1.5 * rh)
        if clear < 0:
            raise ValueError(f"route_spacing: {rh} m is too coarse for the {door_w:.3g} m door; allowed: "
                             f"below {door_w / 3:.3g} m")
        rf = route_field(G.walls, G.door, G.outward, clearance=clear, spacing=rh, bounds=(x_lo, y_lo, x_hi, y_hi))
        route = rf.direction
        par[[_k.P_RX0, _k.P_RY0, _k.P_RH]] = [rf.x0, rf.y0, rf.h]
        p["route_clearance"] = float(clear)
    ig = np.array([ncx, ncy], np.int64)
    cell_start = np.zeros(ncx * ncy + 1, np.int64)
    cell_items = np.zeros(n, np.int64)
    cell_fill = np.zeros(n, np.int64)
    active = np.zeros(n, np.int64)
    F = np.zeros((n, 2))
    K = np.zeros(n)
    Gs = np.zeros(n)
    dmin = np.full(n, np.inf)
    diag = np.zeros(_k.N_DIAG)
    diag[_k.D_DTMIN] = np.inf
    advance_k = _k.kernels(*mask)
    if NOISE:
        _k.seed_numba_rng(int(np.random.SeedSequence(seed, spawn_key=(1,)).generate_state(1)[0]))

    params = dict(p, n_pedestrians=n, door_width=door_w, desired_speed=v0, duration=duration, seed=seed,
                  effects=[e for e, on in zip(EFFECTS, mask) if on], n_walls=len(G.walls), geometry=G.name,
                  door=G.door, outward=G.outward, n_shells=n_shells, cell_size=h, grid=(ncx, ncy),
                  explicit_starts=st is not None)

    # sample clocks: shells every shell_dt, trajectories every sample_dt
    traj_parts: list[tuple] = []
    sdt, tdt = p["shell_dt"], p["sample_dt"]
    k_sh, k_tr = 0, 0

    t_last_shell = -1.0

    def record(t_now: float) -> None:
        """Samples due at t_now (shells every shell_dt, trajectories every sample_dt)."""
        nonlocal k_sh, k_tr, t_last_shell
        # people due at t_now (with a free spot) are in the room at this sample (the kernel would
        # let them in next)
        _k.admit_entries(pos, rad, status, t_enter, wait_order, wait_ptr, held, entered, t_in, par, ig,
                         cell_start, cell_items, cell_fill, active, diag, t_now)
        if rec is not None and abs(t_now - k_sh * sdt) < 1e-9:
            inside = np.flatnonzero(status == 1)
            ex = np.flatnonzero((exit_t > t_last_shell) & (exit_t <= t_now))
            rec.add(t_now, inside, pos[inside], ex)
            t_last_shell = t_now
            k_sh += 1
        if trajectories and abs(t_now - k_tr * tdt) < 1e-9:
            idx = np.flatnonzero((status == 1) | (status == 2))
            traj_parts.append((idx, np.full(idx.size, k_tr, np.int64), np.full(idx.size, t_now), pos[idx, 0].copy(),
                               pos[idx, 1].copy()))
            k_tr += 1

    t = 0.0
    t_loop0 = time.perf_counter()
    record(0.0)
    t_final = duration  # becomes the next sample time once the room is empty
    max_steps = max(20, int(150_000 / n))  # ~0.1-0.2 s of wall time per chunk: Ctrl-C and progress
    kernel_s = 0.0
    progress = progress or (lambda f, m="": None)
    budget = p["step_budget"]
    exhausted = False
    while t < t_final:
        next_sh = k_sh * sdt if rec is not None else np.inf
        next_tr = k_tr * tdt if trajectories else np.inf
        # chunks of at most 1/200 of the run (and max_steps steps) for progress and Ctrl-C
        t_stop = min(t_final, next_sh, next_tr)
        t_chunk = t + max(duration / 200.0, 0.05)
        if t_chunk < t_stop - 1e-6:  # never a chunk end a hair before a sample time
            t_stop = t_chunk
        if t_stop <= t + 1e-12:  # clocks are integer multiples; guard against round-off
            t_stop = min(t_final, t + min(sdt, tdt))
        k0 = time.perf_counter()
        t = advance_k(pos, vel, rad, mass, v0a, status, t_enter, wait_order, wait_ptr, held, entered, t_in, exit_t,
                      G.walls, vert_of, vstart, vseg, par, ig, cell_start, cell_items, cell_fill, active,
                      F, K, Gs, dmin, diag, t, t_stop, max_steps, E, route, T)
        kernel_s += time.perf_counter() - k0
        if diag[_k.D_NONFINITE] > 0:
            raise FloatingPointError(f"social force: non-finite positions at t = {t:.4g} s (a blow-up; "
                                     f"max overlap {max(diag[0], diag[1]):.3g} m); reduce dt_safety/dt_max")
        if t >= t_stop - 1e-12:
            t = t_stop
            record(t)
        # between chunks (<= max_steps steps, ~0.1-0.2 s of wall time): Ctrl-C lands here
        progress(t / duration, f"t = {t:.1f} s, {int(np.isfinite(exit_t).sum())}/{n} out")
        if budget is not None and diag[_k.D_STEPS] >= budget:
            exhausted = True
            break
        nobody_due = wait_ptr[0] >= n and wait_ptr[1] == 0  # none to enter, none held back
        if stop_when_empty and t_final == duration and nobody_due and not np.any(status == 1):
            # nobody left to simulate: run on to the next sample of each clock (so the last
            # evacuee's sample past the line and the last exits are recorded), then stop
            t_final = min(duration, max(k_sh * sdt if rec is not None else t, k_tr * tdt if trajectories else t))
            if t_final <= t:
                break
    t_done = time.perf_counter()
    wall, loop = t_done - t_wall0, t_done - t_loop0

    left = np.isfinite(exit_t)
    ids = np.flatnonzero(left)
    order = np.argsort(exit_t[ids], kind="stable")
    ids = ids[order]
    events = pd.DataFrame({RUN: np.zeros(ids.size, np.int64), PARTICLE: ids.astype(np.int64),
                           TIME: exit_t[ids]}, columns=list(ESCAPE_EVENT_COLUMNS))
    traj = None
    if trajectories:
        if traj_parts:
            cols = [np.concatenate(c) for c in zip(*traj_parts)]
        else:
            cols = [np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)]
        traj = pd.DataFrame(dict(zip(TRAJECTORY_COLUMNS, cols)), columns=list(TRAJECTORY_COLUMNS))
        traj[PARTICLE] = traj[PARTICLE].astype(np.int64)
    steps = int(diag[_k.D_STEPS])
    n_present = int(np.sum(status == 1))
    n_wait = int(np.sum(status == 0))
    diagnostics = {
        "max_overlap_pair_m": float(diag[_k.D_OVL_PAIR]), "max_overlap_wall_m": float(diag[_k.D_OVL_WALL]),
        "max_speed_mps": float(diag[_k.D_VMAX]), "max_force_N": float(math.sqrt(diag[_k.D_FMAX])),
        # the contact load k sum(g) on one person (the compression of its body; body_force on)
        "max_contact_load_N": float(diag[_k.D_LOADMAX]),
        # time with anybody's interaction force above 1 kN, and person-seconds above it
        "time_above_1kN_s": float(diag[_k.D_T_1KN]), "person_time_above_1kN_s": float(diag[_k.D_PT_1KN]),
        "steps": steps, "dt_min_s": float(diag[_k.D_DTMIN]) if steps else float("nan"),
        "dt_max_s": float(diag[_k.D_DTMAX]) if steps else float("nan"),
        "dt_mean_s": float(diag[_k.D_DTSUM] / steps) if steps else float("nan"),
        "steps_limited_by_stiffness": int(diag[_k.D_LIM_STIFF]),
        "steps_limited_by_displacement": int(diag[_k.D_LIM_DISP]),
        "steps_at_dt_max": int(diag[_k.D_LIM_MAX]),
        "wall_crossings": int(diag[_k.D_CROSS]), "step_budget_exhausted": bool(exhausted),
        "entries_delayed": int(diag[_k.D_DELAYED]), "entry_delay_total_s": float(diag[_k.D_DELAY_SUM]),
        "entry_delay_max_s": float(diag[_k.D_DELAY_MAX]), "entries_held_at_end": int(wait_ptr[1]),
        "n_evacuated": int(left.sum()), "n_present": n_present, "n_waiting": n_wait,
        "n_removed": int(np.sum(status == 3)), "t_end_s": float(t),
        "wall_time_s": wall, "setup_time_s": wall - loop, "kernel_time_s": kernel_s,
        # share of the time loop (not the set-up) spent outside the compiled kernel
        "outside_kernel_fraction": float(1.0 - kernel_s / loop) if loop > 0 else float("nan"),
        "agent_steps": int(diag[_k.D_AGENT_STEPS]), "person_seconds": float(diag[_k.D_PERSON_SECONDS]),
    }
    if TURN:  # largest turn of anybody, and person-seconds turned more than 45 degrees
        diagnostics["turn_max_deg"] = float(np.degrees(diag[_k.D_TURN_MAX]))
        diagnostics["person_time_turned_s"] = float(diag[_k.D_PT_TURNED])
    final = pd.DataFrame({PARTICLE: np.arange(n), "status": status.astype(np.int64), "x": pos[:, 0], "y": pos[:, 1],
                          "vx": vel[:, 0], "vy": vel[:, 1], "r": rad, "t_entered": t_in})
    if TURN:  # the torso's turn angle at the end (degrees, against the desired direction)
        final["turn_deg"] = np.degrees(T[:, _k.T_ANGLE])
    return SocialForceResult(exit_times=exit_t[ids].copy(), events=events,
                             shells=rec.shells() if rec is not None else None,
                             transitions=rec.transitions() if rec is not None else None,
                             params=params, trajectories=traj, diagnostics=diagnostics, final=final)


def interaction_forces(pos, vel, radii, *, walls=None, effects: Sequence[str] = DEFAULT_EFFECTS, A: float = 2000.0,
                       B: float = 0.08, k: float = 1.2e5, kappa: float = 2.4e5, cutoff: float = 2.0,
                       A_wall: float | None = None, B_wall: float | None = None, lambda_aniso: float = 1.0,
                       dt_ellipse: float = 0.5, door=None, depth_ratio: float = 0.6, turn=None) -> np.ndarray:
    """Interaction forces (N, 2) in newtons (pairs and walls, not the driving term) on people at
    ``pos`` with velocities ``vel``, from the compiled kernel of the effect mask (for tests).
    With ``anisotropy`` or ``turning`` the desired directions point at ``door`` ((x1, y1), (x2, y2);
    default a door far along +x); with ``turning`` the bodies are ellipses of half depth
    ``depth_ratio`` r facing the desired direction turned by ``turn`` (rad, per person; default 0)."""
    pos = np.ascontiguousarray(pos, dtype=float).reshape(-1, 2)
    n = len(pos)
    vel = np.ascontiguousarray(vel, dtype=float).reshape(n, 2)
    rad = np.ascontiguousarray(radii, dtype=float).reshape(n)
    w = _segments(walls) if walls is not None else np.zeros((0, 4))
    mask = _effects(effects)
    advance_k = _k.kernels(*mask)
    vert_of, vstart, vseg = _vertex_table(w)
    pts = np.vstack([pos, w[:, :2], w[:, 2:]]) if len(w) else pos
    x_lo, y_lo = pts.min(axis=0) - 1.0
    x_hi, y_hi = pts.max(axis=0) + 1.0
    ncx, ncy = int((x_hi - x_lo) / cutoff) + 1, int((y_hi - y_lo) / cutoff) + 1
    par = np.zeros(_k.N_PAR)
    par[[_k.P_A, _k.P_B, _k.P_K, _k.P_KAPPA, _k.P_CUTOFF, _k.P_GX0, _k.P_GY0, _k.P_GH]] = [A, B, k, kappa, cutoff,
                                                                                           x_lo, y_lo, cutoff]
    par[_k.P_TAU] = 1.0
    par[_k.P_AW] = A if A_wall is None else A_wall
    par[_k.P_BW] = B if B_wall is None else B_wall
    par[_k.P_LAMBDA] = lambda_aniso
    par[_k.P_DT_ELLIPSE] = dt_ellipse
    par[_k.P_TURN_SOCIAL] = 1.0
    (d1x, d1y), (d2x, d2y) = door if door is not None else ((1e6, -1.0), (1e6, 1.0))
    dl = math.hypot(d2x - d1x, d2y - d1y)
    ux, uy = (d2x - d1x) / dl, (d2y - d1y) / dl
    ctr = pos.mean(axis=0)
    nx, ny = uy, -ux
    if (0.5 * (d1x + d2x) - ctr[0]) * nx + (0.5 * (d1y + d2y) - ctr[1]) * ny < 0:
        nx, ny = -nx, -ny
    par[[_k.P_CX, _k.P_CY, _k.P_UX, _k.P_UY, _k.P_NX, _k.P_NY, _k.P_HALFW]] = [
        0.5 * (d1x + d2x), 0.5 * (d1y + d2y), ux, uy, nx, ny, 0.5 * dl]
    F = np.zeros((n, 2))
    one = np.ones(n)
    T = np.zeros((n, _k.N_TURN))
    T[:, _k.T_HALF_DEPTH] = depth_ratio * rad
    if turn is not None:
        T[:, _k.T_ANGLE] = np.broadcast_to(np.asarray(turn, float), (n,))
    advance_k(pos, vel, rad, one, one, np.ones(n, np.int8), np.zeros(n), np.zeros(0, np.int64), np.zeros(2, np.int64),
              np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n), np.full(n, np.nan), w, vert_of, vstart, vseg,
              par, np.array([ncx, ncy], np.int64),
              np.zeros(ncx * ncy + 1, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64),
              F, np.zeros(n), np.zeros(n), np.full(n, np.inf), np.zeros(_k.N_DIAG), 0.0, 1.0, 0, np.zeros((n, 3)),
              np.zeros((1, 1, 2)), T)
    return F
