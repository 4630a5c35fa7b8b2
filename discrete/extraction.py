"""Escape events, shell occupancies and shell transitions from particle positions.

One implementation, shared by every source of trajectories: the pymunk hopper
(:mod:`discrete.hopper`), the social-force crowd (:mod:`discrete.social_force`) and the real
experiments (:mod:`comparison.records.datasets`). It takes positions by particle id at sample times
and returns the tables the comparison layer consumes (columns in :mod:`comparison.columns`,
documented in ``docs/tables.md``).

Shells (the paper's subdivision of the bulk in front of the exit, Helbing et al. 2006, text
before eq. ``min``): around the exit centre c, with ``inward`` the unit vector of the flow
through the exit (from the bulk to the outside), a point p is *upstream* if (p - c)·inward <= 0.
Upstream points with r = |p - c| < r0 are in shell 0 (the exit half-disc of eq. ``eleven``);
r0 + (k-1) dr <= r < r0 + k dr is shell k = 1..n_shells (half-annuli of thickness dr).
Downstream points have passed the exit line and belong to no shell.

Shell areas are the areas of the half-disc / half-annuli, or, with a ``domain`` polygon (the
container: silo, hopper wedge, room), of their intersection with it, so that
``density = n / area`` is a number density where walls cut the shells (the paper's
A(r) = f pi r dr for a hopper of opening f). With ``particle_radius`` = a > 0 the areas are those a
particle *centre* can reach (the accessible area): the container minus every wall (the domain's
edges except the exit opening, or the given ``walls``) thickened by a, cut by the shell
(:func:`accessible_region`; issue 14: near a hopper's orifice only 74-95 % of the container area
is reachable, so a static packing read 0.87 of its bulk density there). With ``density =
"voronoi"`` a shell's area at each sample is the sum of its particles' Voronoi cells clipped by
the walls (:func:`voronoi_cell_areas`, equal to PedPy's individual Voronoi polygons): the one
definition that reads a static packing's bulk density within 1.2 % in every shell next to a flat
wall (counts per fixed area carry the lattice's counting noise, 5-8 % in a shell one diameter
thick); ``docs/tables.md`` compares the candidates. :meth:`ShellRecorder.bulk` measures the
packing's bulk density from interior cells (rho_max, :func:`interior_cells`).

Transitions (for fitting p(rho, r), :mod:`comparison.calibrate`): for consecutive samples
t_a < t_b and every shell j, ``n`` particles were in shell j at t_a and ``moved`` of them were,
at t_b, in a shell further in (index < j), downstream of the exit line, or had exited in
(t_a, t_b] (an exit event; a re-injected hopper disk is caught by its event). A particle absent
at t_b without an exit event (it left the recorded area upstream, or the record ended for it)
is censored: it is counted in neither ``n`` nor ``moved`` (see :attr:`ShellRecorder.n_censored`).
``density`` and ``density_inner`` are taken at t_a (with Voronoi areas: the cells at t_a).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from comparison.columns import (AREA, COUNT, DENSITY_INNER, DT, MOVED, COUNT_INNER, PARTICLE, RADIUS,
                                SHELL, SHELL_DENSITY, SHELL_OCCUPANCY_COLUMNS, TIME, TRANSITION_COLUMNS)
from discrete.geometry import points_in_polygon

__all__ = [
    "DOWNSTREAM",
    "DENSITIES",
    "ShellGeometry",
    "ShellRecorder",
    "accessible_region",
    "half_annulus",
    "voronoi_cell_areas",
    "interior_cells",
    "bulk_frame_density",
    "shell_occupancies",
    "shell_transitions",
    "exit_crossings",
    "line_crossings",
    "sample_times",
]

#: Shell index of a point that has passed the exit line.
DOWNSTREAM = -1

#: Shell area definitions of :class:`ShellGeometry` (``density``).
DENSITIES = ("area", "voronoi")


def _finite(name: str, v, *, positive: bool = False) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a finite number, got {v!r}") from None
    if not math.isfinite(x) or (positive and x <= 0):
        raise ValueError(f"{name}: expected a finite number{' > 0' if positive else ''}, got {v!r}")
    return x


_points_in_polygon = points_in_polygon  # discrete.geometry's, one even-odd rule


def _segments(walls, name: str = "walls") -> np.ndarray:
    """Wall segments as an (M, 4) array of (x1, y1, x2, y2); accepts (M, 4) or (M, 2, 2)."""
    w = np.asarray(walls, dtype=float)
    if w.size == 0:
        return np.zeros((0, 4))
    if w.ndim == 3 and w.shape[1:] == (2, 2):
        w = w.reshape(-1, 4)
    if w.ndim != 2 or w.shape[1] != 4 or not np.all(np.isfinite(w)):
        raise ValueError(f"{name}: expected finite segments (x1, y1, x2, y2) or ((x1, y1), (x2, y2)), got shape {w.shape}")
    return w


def half_annulus(center, inward, r_in: float, r_out: float, *, n_arc: int = 512):
    """The upstream half-annulus r_in <= |p - c| < r_out, (p - c).inward <= 0, as a shapely polygon
    whose area is exact to ~1e-6: the ``n_arc`` arc vertices sit at radius R sqrt(theta / sin theta),
    theta = pi / n_arc, so every fan triangle has the area of its circular sector."""
    import shapely

    ux, uy = inward
    base = math.atan2(uy, ux) + math.pi / 2
    th = math.pi / n_arc
    # arc vertices on half steps; the two ends on the exit line at the true radius (their half
    # triangles are off by theta^2 / 24 relative, 2e-6 at n_arc = 512)
    phi = np.concatenate(([base], base + th * (np.arange(n_arc) + 0.5), [base + math.pi]))
    rad = np.concatenate(([1.0], np.full(n_arc, math.sqrt(th / math.sin(th))), [1.0]))
    cx, cy = center

    def arc(r):
        return np.column_stack([cx + r * rad * np.cos(phi), cy + r * rad * np.sin(phi)])

    outer = arc(r_out)
    if r_in <= 0:
        ring = np.vstack([outer, [[cx, cy]]])
    else:
        ring = np.vstack([outer, arc(r_in)[::-1]])
    return shapely.Polygon(ring)


def accessible_region(domain=None, *, clearance: float = 0.0, walls=None, exit=None, bounds=None):
    """The region particle centres can reach, as a shapely geometry: the container polygon
    ``domain`` (or ``bounds``, a shapely geometry, when there is no domain) minus every wall
    thickened by ``clearance`` (a particle's radius plus any wall half-thickness).

    ``walls`` (M, 4) or (M, 2, 2) segments; None = the domain's edges except the exit opening
    ``exit = (center, inward, r0)`` (the segment c +- r0 t, t perpendicular to inward), so that
    centres may reach the exit line itself. Walls keep round caps: a wall end (an orifice edge)
    keeps centres a clearance away in every direction, as a disk touching it would.
    """
    import shapely

    clearance = _finite("clearance", clearance)
    if clearance < 0:
        raise ValueError(f"clearance: expected a number >= 0, got {clearance!r}")
    if domain is not None:
        region = shapely.Polygon(np.asarray(domain, dtype=float))
        if not region.is_valid:
            region = region.buffer(0)
    elif bounds is not None:
        region = bounds
    else:
        raise ValueError("domain: needed (or bounds) to build an accessible region")
    if clearance == 0:
        return region
    if walls is None:
        if domain is None:
            return region
        lines = shapely.LinearRing(np.asarray(domain, dtype=float))
        if exit is not None:
            (cx, cy), (ux, uy), r0 = exit
            tx, ty = -uy, ux
            opening = shapely.LineString([(cx - r0 * tx, cy - r0 * ty), (cx + r0 * tx, cy + r0 * ty)])
            scale = max(1.0, float(np.abs(np.asarray(domain)).max()))
            lines = lines.difference(opening.buffer(1e-9 * scale, cap_style="flat"))
    else:
        w = _segments(walls)
        lines = shapely.MultiLineString([[(a, b), (c, d)] for a, b, c, d in w])
    if lines.is_empty:
        return region
    return region.difference(lines.buffer(clearance, quad_segs=64))


def voronoi_cell_areas(xy, region=None, *, return_open: bool = False):
    """Voronoi cell area of every point, cells clipped by ``region`` (a shapely geometry: the
    container, as PedPy's Voronoi density clips by the walkable area), or unclipped (cells on the
    convex hull then close at far ghost points and are huge: not for use without a region).
    ``return_open``: also return the mask of the points whose unclipped cell is open (it shares a
    ridge with a ghost point: the packing's free boundary).

    Vectorised over the ridges (fan triangles from each point); only cells that may cross the
    region's boundary are clipped with shapely."""
    import shapely
    from scipy.spatial import Voronoi

    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(pts)
    if n == 0:
        return (np.zeros(0), np.zeros(0, bool)) if return_open else np.zeros(0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, span = 0.5 * (lo + hi), float(max(hi - lo)) + 1.0
    ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    ghosts = mid + 10.0 * span * np.column_stack([np.cos(ang), np.sin(ang)])
    vor = Voronoi(np.vstack([pts, ghosts]))
    rp = vor.ridge_points
    if return_open:
        ghost_ridge = (rp >= n).any(axis=1)
        open_cell = np.zeros(n, dtype=bool)
        open_cell[rp[ghost_ridge][rp[ghost_ridge] < n]] = True
    rv = np.asarray(vor.ridge_vertices, dtype=np.int64)
    ok = (rv >= 0).all(axis=1)
    rp, rv = rp[ok], rv[ok]
    v1, v2 = vor.vertices[rv[:, 0]], vor.vertices[rv[:, 1]]
    areas = np.zeros(n)
    if region is not None:
        vin = shapely.contains_xy(region, vor.vertices[:, 0], vor.vertices[:, 1])
        out_ridge = ~(vin[rv[:, 0]] & vin[rv[:, 1]])
        outside = np.zeros(n, dtype=bool)
    for side in (0, 1):
        i = rp[:, side]
        real = i < n
        i = i[real]
        p = pts[i]
        a1, a2 = v1[real] - p, v2[real] - p
        areas += np.bincount(i, weights=0.5 * np.abs(a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]), minlength=n)
        if region is not None:
            outside[i[out_ridge[real]]] = True
    if region is None:
        return (areas, open_cell) if return_open else areas
    # a convex cell lies inside the region unless one of its vertices is outside or it holds a
    # vertex of the region's boundary (a straight boundary edge cannot cross it otherwise); the
    # cell holding a location is its nearest point's
    from scipy.spatial import cKDTree

    bverts = shapely.get_coordinates(region.boundary)
    if bverts.size:
        _, near = cKDTree(pts).query(bverts, k=1)
        outside[near] = True
    clip = np.flatnonzero(outside)
    if clip.size:
        polys = []
        for i in clip:
            v = vor.vertices[vor.regions[vor.point_region[i]]]
            d = v - pts[i]
            polys.append(v[np.argsort(np.arctan2(d[:, 1], d[:, 0]))])
        idx = np.repeat(np.arange(clip.size), [len(q) for q in polys])
        cells = shapely.polygons(shapely.linearrings(np.vstack(polys), indices=idx))
        areas[clip] = shapely.area(shapely.intersection(cells, region))
    return (areas, open_cell) if return_open else areas


def interior_cells(xy, *, walls=None, margin: float, edge_factor: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Voronoi cells of a packing away from its boundaries: (mask, areas) for the points at least
    ``margin`` from every wall (``walls``: segments, or a shapely geometry) and from every *edge*
    point (a free surface or the crowd's border: an open cell, or one larger than ``edge_factor``
    times the median). Such cells lie inside the packing, so they need no clipping (the areas are the
    unclipped cells; the mask selects the interior)."""
    import shapely
    from scipy.spatial import cKDTree

    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    margin = _finite("margin", margin, positive=True)
    areas, open_cell = voronoi_cell_areas(pts, return_open=True)
    if pts.shape[0] < 4:
        return np.zeros(pts.shape[0], bool), areas
    ok = np.ones(pts.shape[0], dtype=bool)
    if walls is not None:
        geom = walls if hasattr(walls, "geom_type") else shapely.MultiLineString(
            [[(a, b), (c, d)] for a, b, c, d in _segments(walls)])
        if not geom.is_empty:
            ok &= shapely.distance(shapely.points(pts), geom) >= margin
    # open cells are the free boundary whatever the median says (in a thin pile most cells are open,
    # the median is a ghost-closed cell and the size rule alone marks nothing)
    edge = open_cell | ~(areas <= edge_factor * np.median(areas))
    if edge.any():
        dist, _ = cKDTree(pts[edge]).query(pts, k=1)
        ok &= dist >= margin
    return ok, areas


def bulk_frame_density(xy, *, walls=None, margin: float, edge_factor: float = 2.0) -> tuple[int, float]:
    """(cells, their total area) of the interior Voronoi cells of one frame (:func:`interior_cells`):
    the packing's bulk, ``margin`` away from every wall and free edge, where no wall layer sits."""
    mask, areas = interior_cells(xy, walls=walls, margin=margin, edge_factor=edge_factor)
    return int(mask.sum()), float(areas[mask].sum())


@dataclass(frozen=True)
class ShellGeometry:
    """Half-annular shells around an exit (see the module docstring).

    center : (x, y) of the exit centre (the middle of the exit line).
    inward : direction of the flow through the exit (normalised here), e.g. (0, -1) for a silo
        draining downwards.
    r0 : exit half-width (the radius of shell 0), > 0.
    dr : shell thickness (the paper's Delta r), > 0.
    n_shells : number of shells besides shell 0, >= 1.
    domain : optional polygon [(x, y), ...] of the container (walls' centre lines, waiting area);
        areas become the area of each shell inside it (computed once by quadrature on
        ``area_samples`` x ``area_samples`` points per shell; exact areas without a domain).
    particle_radius : distance particle centres keep from a wall (a disk's radius, plus a wall's
        half-thickness); 0 (default) = the container areas above, bit for bit. > 0: every area is
        the *accessible* area, the shell cut by :func:`accessible_region` (computed once, shapely,
        exact to ~1e-6), so ``density = n / area`` counts the area centres can reach.
    walls : segments (M, 4) or (M, 2, 2) that centres keep ``particle_radius`` from; None = the
        domain's edges except the exit opening (the segment c +- r0 across the exit).
    density : ``"area"`` (default): a shell's area is the fixed (container or accessible) area
        above; ``"voronoi"``: at every sample, the sum of the Voronoi cells of the particles in
        the shell, clipped by :attr:`cell_region` (the area the disks cover: the accessible region
        dilated by ``particle_radius``, inside the domain), and the fixed area for an empty shell
        (issue 14: the only definition that reads a static packing's bulk density within 1.2 %
        in every shell against a flat wall; ``docs/tables.md``).
    """

    center: tuple[float, float]
    inward: tuple[float, float]
    r0: float
    dr: float
    n_shells: int
    domain: tuple[tuple[float, float], ...] | None = None
    area_samples: int = 200
    particle_radius: float = 0.0
    walls: tuple[tuple[float, float, float, float], ...] | None = None
    density: str = "area"
    _areas: np.ndarray = field(init=False, repr=False, compare=False)
    _accessible: object = field(init=False, repr=False, compare=False, default=None)
    _cell_region: object = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self):
        cx = _finite("center[0]", self.center[0])
        cy = _finite("center[1]", self.center[1])
        ux = _finite("inward[0]", self.inward[0])
        uy = _finite("inward[1]", self.inward[1])
        norm = math.hypot(ux, uy)
        if norm == 0:
            raise ValueError("inward: expected a non-zero direction, got (0, 0)")
        object.__setattr__(self, "center", (cx, cy))
        object.__setattr__(self, "inward", (ux / norm, uy / norm))
        object.__setattr__(self, "r0", _finite("r0", self.r0, positive=True))
        object.__setattr__(self, "dr", _finite("dr", self.dr, positive=True))
        if isinstance(self.n_shells, bool) or not isinstance(self.n_shells, (int, np.integer)) or not 1 <= self.n_shells <= 100_000:
            raise ValueError(f"n_shells: expected an integer in [1, 100000], got {self.n_shells!r}")
        object.__setattr__(self, "n_shells", int(self.n_shells))
        if not isinstance(self.area_samples, (int, np.integer)) or not 10 <= self.area_samples <= 10_000:
            raise ValueError(f"area_samples: expected an integer in [10, 10000], got {self.area_samples!r}")
        if self.domain is not None:
            poly = np.asarray(self.domain, dtype=float)
            if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not np.all(np.isfinite(poly)):
                raise ValueError(f"domain: expected a polygon of at least 3 finite (x, y) points, got shape {poly.shape}")
            object.__setattr__(self, "domain", tuple(map(tuple, poly.tolist())))
        a = _finite("particle_radius", self.particle_radius)
        if not 0.0 <= a < 1e4:
            raise ValueError(f"particle_radius: expected a number in [0, 1e4), got {self.particle_radius!r}")
        object.__setattr__(self, "particle_radius", a)
        if self.walls is not None:
            object.__setattr__(self, "walls", tuple(map(tuple, _segments(self.walls).tolist())))
        if a > 0:
            outer = half_annulus(self.center, self.inward, 0.0, float(self.edges[-1]) * (1 + 1e-9))
            reg = accessible_region(self.domain, clearance=a, walls=self.walls, bounds=outer,
                                    exit=(self.center, self.inward, self.r0))
            object.__setattr__(self, "_accessible", reg)
            object.__setattr__(self, "_areas", self._accessible_areas(reg))
        else:
            object.__setattr__(self, "_areas", self._compute_areas())
        if self.density not in DENSITIES:
            raise ValueError(f"density: {self.density!r}; allowed: one of {', '.join(DENSITIES)}")
        if self.density == "voronoi":
            object.__setattr__(self, "_cell_region", self._make_cell_region())

    @property
    def edges(self) -> np.ndarray:
        """Outer radii of shells 0..n_shells: r0, r0 + dr, ..., r0 + n_shells dr."""
        return self.r0 + self.dr * np.arange(self.n_shells + 1, dtype=float)

    @property
    def radii(self) -> np.ndarray:
        """The ``r`` column: r0 for shell 0, the inner radius r0 + (k-1) dr for shell k >= 1."""
        return np.concatenate(([self.r0], self.edges[:-1]))

    @property
    def areas(self) -> np.ndarray:
        """Area of every shell (inside ``domain`` if given)."""
        return self._areas.copy()

    def _make_cell_region(self):
        import shapely

        # cells reach as far as the disks: a little beyond the outermost shell, never downstream
        bound = half_annulus(self.center, self.inward, 0.0, float(self.edges[-1]) + 3.0 * self.dr)
        region = bound if self.domain is None else shapely.intersection(bound, shapely.Polygon(self.domain).buffer(0))
        if self._accessible is not None:
            region = shapely.intersection(region, self._accessible.buffer(self.particle_radius, quad_segs=32))
        shapely.prepare(region)
        return region

    @property
    def cell_region(self):
        """Where Voronoi cells are clipped (``density="voronoi"``), a shapely geometry, else None."""
        return self._cell_region

    @property
    def accessible(self):
        """The accessible region (shapely geometry) when ``particle_radius`` > 0, else None."""
        return self._accessible

    @property
    def wall_lines(self):
        """The walls as a shapely geometry (the given ``walls``, or the domain's edges without the
        exit opening; None without either)."""
        import shapely

        if self.walls is not None:
            return shapely.MultiLineString([[(a, b), (c, d)] for a, b, c, d in self.walls])
        if self.domain is None:
            return None
        (cx, cy), (ux, uy) = self.center, self.inward
        opening = shapely.LineString([(cx + self.r0 * uy, cy - self.r0 * ux), (cx - self.r0 * uy, cy + self.r0 * ux)])
        scale = max(1.0, float(np.abs(np.asarray(self.domain)).max()))
        return shapely.LinearRing(np.asarray(self.domain)).difference(opening.buffer(1e-9 * scale, cap_style="flat"))

    def _accessible_areas(self, region) -> np.ndarray:
        import shapely

        inner = np.concatenate(([0.0], self.edges[:-1]))
        rings = [half_annulus(self.center, self.inward, float(a), float(b)) for a, b in zip(inner, self.edges)]
        return np.asarray(shapely.area(shapely.intersection(np.asarray(rings, dtype=object), region)), dtype=float)

    def _compute_areas(self) -> np.ndarray:
        inner = np.concatenate(([0.0], self.edges[:-1]))
        outer = self.edges
        exact = 0.5 * math.pi * (outer ** 2 - inner ** 2)
        if self.domain is None:
            return exact
        # Midpoint quadrature in (r^2, theta): equal-area cells, so the inside fraction is the area fraction.
        m = self.area_samples
        frac = (np.arange(m) + 0.5) / m
        ux, uy = self.inward
        base = math.atan2(uy, ux)  # the half-plane (p - c).u <= 0 is theta in [base + pi/2, base + 3 pi/2]
        theta = base + math.pi / 2 + math.pi * frac
        poly = np.asarray(self.domain)
        out = np.empty_like(exact)
        for k in range(exact.size):
            r = np.sqrt(inner[k] ** 2 + frac * (outer[k] ** 2 - inner[k] ** 2))
            rr, tt = np.meshgrid(r, theta, indexing="ij")
            px = self.center[0] + rr * np.cos(tt)
            py = self.center[1] + rr * np.sin(tt)
            out[k] = exact[k] * _points_in_polygon(px.ravel(), py.ravel(), poly).mean()
        return out

    def classify(self, xy: np.ndarray) -> np.ndarray:
        """Shell index of each point: 0..n_shells, :data:`DOWNSTREAM` (-1) past the exit line,
        ``n_shells + 1`` beyond the outermost shell."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        dx = xy[:, 0] - self.center[0]
        dy = xy[:, 1] - self.center[1]
        along = dx * self.inward[0] + dy * self.inward[1]
        r = np.hypot(dx, dy)
        k = np.where(r < self.r0, 0, 1 + np.floor((r - self.r0) / self.dr))
        k = np.minimum(k, self.n_shells + 1).astype(np.int64)
        k[along > 0] = DOWNSTREAM
        return k


def _as_ids(ids, name: str = "ids") -> np.ndarray:
    a = np.asarray(ids)
    if a.ndim != 1 or not (np.issubdtype(a.dtype, np.integer) or a.size == 0):
        raise ValueError(f"{name}: expected a 1-D array of integer particle ids, got dtype {a.dtype}, shape {a.shape}")
    return a.astype(np.int64, copy=False)


class ShellRecorder:
    """Streaming extraction: call :meth:`add` once per sample time, in increasing time.

    Memory grows with samples x shells (not with particles), so it runs inside a long
    simulation loop. :meth:`shells` and :meth:`transitions` return the tables.
    """

    def __init__(self, geometry: ShellGeometry, *, bulk_every: int = 0, bulk_margin: float = 3.0,
                 bulk_min_cells: int = 20):
        """``bulk_every`` > 0: every that many samples, the bulk density of the packing from its
        interior Voronoi cells (:func:`bulk_frame_density`, ``bulk_margin`` from every wall of the
        domain, the exit opening included, and from free edges; frames with fewer than
        ``bulk_min_cells`` such cells are skipped): :meth:`bulk`, the rho_max measurement of
        :func:`comparison.calibrate.measure.rho_max_bulk_voronoi`. 0 = off (costs nothing)."""
        if isinstance(bulk_every, bool) or not isinstance(bulk_every, (int, np.integer)) or bulk_every < 0:
            raise ValueError(f"bulk_every: expected an integer >= 0, got {bulk_every!r}")
        self.bulk_every = int(bulk_every)
        self.bulk_margin = _finite("bulk_margin", bulk_margin, positive=True)
        self.bulk_min_cells = int(bulk_min_cells)
        self._bulk: list[tuple[float, int, float]] = []
        self._bulk_walls = None
        self._bulk_poly = None
        if self.bulk_every:
            import shapely

            if geometry.domain is not None:
                self._bulk_walls = shapely.LinearRing(np.asarray(geometry.domain))
                self._bulk_poly = shapely.Polygon(np.asarray(geometry.domain))
                shapely.prepare(self._bulk_poly)
            elif geometry.walls is not None:
                self._bulk_walls = geometry.wall_lines
        self.geometry = geometry
        self._areas = geometry.areas
        self._radii = geometry.radii
        nsh = geometry.n_shells + 1
        self._nsh = nsh
        self._t: list[float] = []
        self._counts: list[np.ndarray] = []
        self._sample_areas: list[np.ndarray] = []  # per-sample areas (density = "voronoi")
        self._voronoi = geometry.density == "voronoi"
        self._tr_t: list[float] = []
        self._tr_dt: list[float] = []
        self._tr_n: list[np.ndarray] = []
        self._tr_moved: list[np.ndarray] = []
        self._tr_inner: list[np.ndarray] = []
        self._tr_area: list[np.ndarray] = []
        self._prev_areas: np.ndarray | None = None
        self._prev_t: float | None = None
        self._prev_ids: np.ndarray | None = None  # sorted ids of particles in shells 0..n_shells
        self._prev_shell: np.ndarray | None = None
        self._prev_counts: np.ndarray | None = None
        #: particles in a shell at one sample, absent at the next without an exit event
        self.n_censored = 0

    def add(self, t: float, ids, xy, exited=None) -> None:
        """Record the sample at time ``t``: particle ``ids`` at positions ``xy`` (N, 2); ``exited``
        are the ids that left through the exit since the previous sample (events)."""
        t = _finite("t", t)
        if self._prev_t is not None and not t > self._prev_t:
            raise ValueError(f"t: samples must come in increasing time; got {t} after {self._prev_t}")
        ids = _as_ids(ids)
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (ids.size, 2):
            raise ValueError(f"xy: expected shape ({ids.size}, 2) to match ids, got {xy.shape}")
        shell = self.geometry.classify(xy)
        in_shells = (shell >= 0) & (shell < self._nsh)
        counts = np.bincount(shell[in_shells], minlength=self._nsh).astype(np.int64)
        self._t.append(t)
        self._counts.append(counts)
        areas = self._voronoi_areas(xy, shell, counts) if self._voronoi else self._areas
        if self.bulk_every and (len(self._t) - 1) % self.bulk_every == 0:
            pts = xy[shell >= 0]
            if self._bulk_poly is not None:
                import shapely

                pts = pts[shapely.contains_xy(self._bulk_poly, pts[:, 0], pts[:, 1])]
            if len(pts) >= 4:
                nc, area = bulk_frame_density(pts, walls=self._bulk_walls, margin=self.bulk_margin)
                if nc >= self.bulk_min_cells:
                    self._bulk.append((t, nc, area))
        if self._voronoi:
            self._sample_areas.append(areas)
        if self._prev_t is not None and self._prev_ids.size:
            order = np.argsort(ids, kind="stable")
            sid, sshell = ids[order], shell[order]
            pos = np.searchsorted(sid, self._prev_ids)
            pos_c = np.minimum(pos, max(sid.size - 1, 0))
            present = (pos < sid.size) & (sid[pos_c] == self._prev_ids) if sid.size else np.zeros(self._prev_ids.size, bool)
            now = np.where(present, sshell[pos_c] if sid.size else 0, self._nsh + 1)
            gone = np.zeros(self._prev_ids.size, dtype=bool)
            if exited is not None:
                ex = _as_ids(exited, "exited")
                if ex.size:
                    gone = np.isin(self._prev_ids, ex)
            moved = gone | (present & (now < self._prev_shell))
            valid = present | gone
            self.n_censored += int((~valid).sum())
            n = np.bincount(self._prev_shell[valid], minlength=self._nsh)
            mv = np.bincount(self._prev_shell[moved], minlength=self._nsh)
            self._tr_t.append(self._prev_t)
            self._tr_dt.append(t - self._prev_t)
            self._tr_n.append(n)
            self._tr_moved.append(mv)
            self._tr_inner.append(self._prev_counts)
            self._tr_area.append(self._prev_areas)
        keep = in_shells
        order = np.argsort(ids[keep], kind="stable")
        self._prev_ids = ids[keep][order]
        self._prev_shell = shell[keep][order]
        self._prev_counts = counts
        self._prev_areas = areas
        self._prev_t = t

    def _voronoi_areas(self, xy: np.ndarray, shell: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """Per-shell sums of the clipped Voronoi cells of the shells' particles (the fixed area
        where a shell is empty). Tessellated: the upstream particles within 3 dr of the outermost
        shell (their neighbours bound every shell particle's cell)."""
        g = self.geometry
        r = np.hypot(xy[:, 0] - g.center[0], xy[:, 1] - g.center[1])
        sel = (shell >= 0) & (r < g.edges[-1] + 3.0 * g.dr)
        a = voronoi_cell_areas(xy[sel], g.cell_region)
        k = shell[sel]
        ins = k < self._nsh
        summed = np.bincount(k[ins], weights=a[ins], minlength=self._nsh)
        return np.where((counts > 0) & (summed > 0), summed, self._areas)

    def bulk(self) -> pd.DataFrame:
        """The bulk measurements (``bulk_every`` > 0): one row per measured sample, columns ``t``,
        ``cells`` (interior Voronoi cells), ``area`` (their total area), ``density`` = cells / area."""
        b = np.asarray(self._bulk, dtype=float).reshape(-1, 3)
        return pd.DataFrame({TIME: b[:, 0], "cells": b[:, 1].astype(np.int64), AREA: b[:, 2],
                             "density": b[:, 1] / np.where(b[:, 2] > 0, b[:, 2], np.nan)})

    def bulk_summary(self) -> dict:
        """Scalars of :meth:`bulk` for a diagnostics dict: ``rho_bulk`` (mean of the measured
        samples' densities), ``rho_bulk_sd`` (their standard deviation), ``rho_bulk_frames``,
        ``rho_bulk_cells`` (interior cells summed over them); NaN / 0 when nothing was measured."""
        b = self.bulk()
        rho = b["density"].to_numpy(float)
        return {"rho_bulk": float(rho.mean()) if rho.size else math.nan,
                "rho_bulk_sd": float(rho.std(ddof=1)) if rho.size > 1 else math.nan,
                "rho_bulk_frames": int(rho.size), "rho_bulk_cells": int(b["cells"].sum())}

    def shells(self) -> pd.DataFrame:
        """Occupancies: one row per sample and shell, columns ``t, shell, r, n, area``."""
        ns = len(self._t)
        return pd.DataFrame({
            TIME: np.repeat(np.asarray(self._t, dtype=float), self._nsh),
            SHELL: np.tile(np.arange(self._nsh, dtype=np.int64), ns),
            RADIUS: np.tile(self._radii, ns),
            COUNT: (np.concatenate(self._counts) if ns else np.zeros(0, np.int64)),
            AREA: (np.concatenate(self._sample_areas) if self._voronoi and ns else np.tile(self._areas, ns)),
        }, columns=list(SHELL_OCCUPANCY_COLUMNS))

    def transitions(self) -> pd.DataFrame:
        """Transitions: one row per sample interval and shell with ``n >= 1``; columns
        :data:`comparison.columns.TRANSITION_COLUMNS` (see ``docs/tables.md``)."""
        m = len(self._tr_t)
        if m == 0:
            return pd.DataFrame({c: pd.Series(dtype=float if c not in (SHELL, COUNT, MOVED, COUNT_INNER) else np.int64)
                                 for c in TRANSITION_COLUMNS})
        n = np.concatenate(self._tr_n)
        moved = np.concatenate(self._tr_moved)
        # receiving shell j-1 at the start of the interval; nothing beyond the exit line
        inner = np.concatenate([np.concatenate(([0], c[:-1])) for c in self._tr_inner])
        if self._voronoi:
            area = np.concatenate(self._tr_area)
            area_inner = np.concatenate([np.concatenate(([np.inf], a[:-1])) for a in self._tr_area])
        else:
            area = np.tile(self._areas, m)
            area_inner = np.tile(np.concatenate(([np.inf], self._areas[:-1])), m)
        with np.errstate(divide="ignore", invalid="ignore"):  # rows of shells with no area are dropped below
            density, density_inner = n / area, inner / area_inner
        df = pd.DataFrame({
            TIME: np.repeat(np.asarray(self._tr_t, dtype=float), self._nsh),
            DT: np.repeat(np.asarray(self._tr_dt, dtype=float), self._nsh),
            SHELL: np.tile(np.arange(self._nsh, dtype=np.int64), m),
            RADIUS: np.tile(self._radii, m),
            AREA: area,
            COUNT: n.astype(np.int64),
            MOVED: moved.astype(np.int64),
            SHELL_DENSITY: density,
            COUNT_INNER: inner.astype(np.int64),
            DENSITY_INNER: density_inner,
        }, columns=list(TRANSITION_COLUMNS))
        return df[df[COUNT] >= 1].reset_index(drop=True)


def sample_times(times: Iterable[float], dt_sample: float | None = None) -> np.ndarray:
    """The sample times to use from a record's time stamps: all of them, or a subsequence
    spaced by at least ``dt_sample`` (greedy from the first)."""
    t = np.unique(np.asarray(list(times) if not isinstance(times, np.ndarray) else times, dtype=float))
    if dt_sample is None or t.size == 0:
        return t
    dt_sample = _finite("dt_sample", dt_sample, positive=True)
    keep = [0]
    for i in range(1, t.size):
        if t[i] - t[keep[-1]] >= dt_sample * (1 - 1e-9):
            keep.append(i)
    return t[np.asarray(keep)]


def _check_positions(positions: pd.DataFrame) -> None:
    missing = [c for c in (TIME, PARTICLE, "x", "y") if c not in positions.columns]
    if missing:
        raise ValueError(f"positions: missing columns {missing}; expected at least ['t', 'particle', 'x', 'y']")


def _record(positions: pd.DataFrame, geometry: ShellGeometry, events: pd.DataFrame | None,
            dt_sample: float | None) -> ShellRecorder:
    _check_positions(positions)
    times = sample_times(positions[TIME].to_numpy(), dt_sample)
    pos = positions[positions[TIME].isin(times)].sort_values(TIME, kind="stable")
    ev_t = ev_id = None
    if events is not None:
        for c in (PARTICLE, TIME):
            if c not in events.columns:
                raise ValueError(f"events: missing column {c!r}; expected at least ['particle', 't']")
        ev = events.sort_values(TIME, kind="stable")
        ev_t, ev_id = ev[TIME].to_numpy(float), ev[PARTICLE].to_numpy(np.int64)
    rec = ShellRecorder(geometry)
    t_all = pos[TIME].to_numpy()
    bounds = np.searchsorted(t_all, times, side="left")
    bounds = np.append(bounds, t_all.size)
    ids_all = pos[PARTICLE].to_numpy(np.int64)
    xy_all = pos[["x", "y"]].to_numpy(float)
    prev = -np.inf
    for i, t in enumerate(times):
        sl = slice(bounds[i], bounds[i + 1])
        exited = None
        if ev_t is not None:
            a, b = np.searchsorted(ev_t, [prev, t], side="right")
            exited = ev_id[a:b]
        rec.add(t, ids_all[sl], xy_all[sl], exited)
        prev = t
    return rec


def shell_occupancies(positions: pd.DataFrame, geometry: ShellGeometry, *,
                      dt_sample: float | None = None) -> pd.DataFrame:
    """Shell occupancies of a positions table (columns ``t, particle, x, y``) at its sample times
    (or every ``dt_sample``); columns ``t, shell, r, n, area``."""
    return _record(positions, geometry, None, dt_sample).shells()


def shell_transitions(positions: pd.DataFrame, geometry: ShellGeometry, *, events: pd.DataFrame | None = None,
                      dt_sample: float | None = None) -> pd.DataFrame:
    """Shell transitions of a positions table between consecutive sample times (see the module
    docstring); ``events`` (columns ``particle, t``) mark exits between samples."""
    return _record(positions, geometry, events, dt_sample).transitions()


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def line_crossings(positions: pd.DataFrame, line: Sequence[Sequence[float]]) -> pd.DataFrame:
    """Every passage of each particle through the segment ``line`` = ((x1, y1), (x2, y2)), by
    PedPy's rule (:func:`exit_crossings`): columns ``particle, frame, t`` and ``side`` (+1 if the
    movement ends left of the line's direction (x2 - x1, y2 - y1), -1 right), in particle then
    frame order."""
    (x1, y1), (x2, y2) = line
    if (x1, y1) == (x2, y2):
        raise ValueError("line: the two end points must differ")
    traj = positions.sort_values([PARTICLE, "frame"], kind="stable")
    pid = traj[PARTICLE].to_numpy()
    same = pid[1:] == pid[:-1]
    consecutive = same & (np.diff(traj["frame"].to_numpy()) > 0)
    xs, ys = traj["x"].to_numpy(), traj["y"].to_numpy()
    px, py, qx, qy = xs[:-1], ys[:-1], xs[1:], ys[1:]
    dx, dy = x2 - x1, y2 - y1
    s_start = _cross(dx, dy, px - x1, py - y1)   # side of the movement's start
    s_end = _cross(dx, dy, qx - x1, qy - y1)     # side of its end
    mx, my = qx - px, qy - py
    a_side = _cross(mx, my, x1 - px, y1 - py)    # sides of the line's end points w.r.t. the movement
    b_side = _cross(mx, my, x2 - px, y2 - py)
    crossed = consecutive & (s_end != 0) & (s_start * s_end <= 0) & (a_side * b_side <= 0)
    idx = np.flatnonzero(crossed) + 1  # the crossing counts at the movement's end frame
    ev = traj.iloc[idx][[PARTICLE, "frame", TIME]].copy()
    ev["side"] = np.sign(s_end[idx - 1]).astype(np.int8)
    return ev.reset_index(drop=True)


def exit_crossings(positions: pd.DataFrame, line: Sequence[Sequence[float]]) -> pd.DataFrame:
    """First passage of each particle through the segment ``line`` = ((x1, y1), (x2, y2)).

    ``positions`` has columns ``particle, frame, t, x, y``. As PedPy's crossing frames define it,
    a movement from frame f-1 to frame f that crosses the line counts at frame f; a movement that
    ends on the line does not cross it, one that starts on it does. Only the first passage of each
    particle counts (as PedPy's ``compute_n_t``). Returns ``particle, frame, t`` sorted by time.
    """
    ev = line_crossings(positions, line).drop(columns="side")
    ev = ev.groupby(PARTICLE, sort=False).head(1)
    return ev.sort_values([TIME, PARTICLE], kind="stable").reset_index(drop=True)
