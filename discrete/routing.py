"""Desired directions from a geodesic distance field over the walkable area (fast marching).

A person's desired direction e_i in the social-force model (Helbing, Farkas & Vicsek 2000, the
e_i^0 of the driving term m_i (v0 e_i^0 - v_i)/tau) is "towards the exit". Aiming at a point of the
exit line is wrong wherever the line is not in sight: beside the entrance of the 1.1 m long
Wuppertal bottleneck the straight line to its far end runs through the door jamb. Here e_i is the
negative gradient of the travel distance T(x) to the exit line over the walkable area, the
eikonal equation |grad T| = 1 with T = 0 on the exit line, solved by fast marching on a square
grid (Sethian 1996; ``scikit-fmm``):

- walkable = grid cells whose centre is at least ``clearance`` from every wall segment (the walls
  dilated by a body radius: the configuration space of a disc's centre), reachable from the exit
  line, upstream of it (and inside ``walkable`` if a polygon is given);
- the exit: T = 0 on the line between its ends (the zero level set of phi = -s, s the signed
  distance downstream of the line, in the cells just past the line within its ends);
- cells that are not walkable (next to walls, where people in contact stand) get T of the nearest
  walkable cell plus the distance to it, so their direction steps off the wall and along the route;
- e = -grad T / |grad T| by central differences, stored per grid node; the kernel interpolates it
  bilinearly (:func:`discrete._social_force_kernels.route_direction`).

Functions take plain arrays (walls (M, 4), the exit line, the outward normal), so any replay can
call them. Errors: first order in the grid spacing (tested against analytic fields: a straight
corridor, an L-shaped room, a door in a wall).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from discrete.geometry import points_in_polygon

__all__ = ["RouteField", "geodesic_field", "wall_distance", "MAX_CELLS"]

#: Largest route grid (cells); a bigger room gets a coarser grid.
MAX_CELLS = 4_000_000


@dataclass(frozen=True)
class RouteField:
    """Travel distance T (m) to the exit and desired directions on a grid.

    x0, y0 : centre of node (0, 0) (m); h : spacing (m); T : (ny, nx) distances (inf where
    unreachable); direction : (ny, nx, 2) unit vectors -grad T (0 where undefined); walkable :
    (ny, nx) bool, the reachable cells at least ``clearance`` from every wall.
    """

    x0: float
    y0: float
    h: float
    clearance: float
    T: np.ndarray
    direction: np.ndarray
    walkable: np.ndarray

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates (X, Y), each (ny, nx)."""
        ny, nx = self.T.shape
        return np.meshgrid(self.x0 + self.h * np.arange(nx), self.y0 + self.h * np.arange(ny))

    def distance_at(self, xy: np.ndarray) -> np.ndarray:
        """T bilinearly interpolated at points (N, 2) (inf next to unreachable nodes)."""
        return _bilinear(self.T, self.x0, self.y0, self.h, np.asarray(xy, float).reshape(-1, 2))

    def direction_at(self, xy: np.ndarray) -> np.ndarray:
        """Unit desired directions (N, 2) at points, as the kernel computes them (0 where undefined)."""
        p = np.asarray(xy, float).reshape(-1, 2)
        d = np.stack([_bilinear(self.direction[..., k], self.x0, self.y0, self.h, p) for k in (0, 1)], axis=1)
        n = np.hypot(d[:, 0], d[:, 1])
        ok = n > 1e-3
        d[ok] /= n[ok, None]
        d[~ok] = 0.0
        return d


def _bilinear(grid: np.ndarray, x0: float, y0: float, h: float, p: np.ndarray) -> np.ndarray:
    ny, nx = grid.shape
    fx = np.clip((p[:, 0] - x0) / h, 0.0, nx - 1.000001)
    fy = np.clip((p[:, 1] - y0) / h, 0.0, ny - 1.000001)
    i, j = fx.astype(int), fy.astype(int)
    a, b = fx - i, fy - j
    return ((1 - a) * (1 - b) * grid[j, i] + a * (1 - b) * grid[j, i + 1] + (1 - a) * b * grid[j + 1, i]
            + a * b * grid[j + 1, i + 1])


def wall_distance(px: np.ndarray, py: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance of points (any shape) to the nearest wall segment (rows x1, y1, x2, y2); inf without walls."""
    d = np.full(np.shape(px), np.inf)
    for x1, y1, x2, y2 in np.asarray(walls, float).reshape(-1, 4):
        ex, ey = x2 - x1, y2 - y1
        L2 = ex * ex + ey * ey
        t = np.clip(((px - x1) * ex + (py - y1) * ey) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(np.shape(px))
        d = np.minimum(d, np.hypot(px - x1 - t * ex, py - y1 - t * ey))
    return d


_inside = points_in_polygon  # discrete.geometry's even-odd rule


def _derivative(T: np.ndarray, ok: np.ndarray, h: float, axis: int) -> np.ndarray:
    """dT/dx along ``axis`` on the cells ``ok``: central where both neighbours are ``ok``, one-sided
    where one is, 0 where none is."""
    Tm, Tp = np.roll(T, 1, axis=axis), np.roll(T, -1, axis=axis)
    om, op = np.roll(ok, 1, axis=axis), np.roll(ok, -1, axis=axis)
    edge = [slice(None)] * 2
    edge[axis] = 0
    om[tuple(edge)] = False
    edge[axis] = -1
    op[tuple(edge)] = False
    with np.errstate(invalid="ignore"):
        d = np.where(om & op, (Tp - Tm) / (2 * h), np.where(op, (Tp - T) / h, np.where(om, (T - Tm) / h, 0.0)))
    return np.where(ok, d, 0.0)


def geodesic_field(walls, door, outward, *, clearance: float, spacing: float = 0.05, bounds=None,
                   walkable=None, margin: float = 1.0) -> RouteField:
    """Fast-marching travel distance to the exit line ``door`` = ((x1, y1), (x2, y2)) over the
    region at least ``clearance`` (m) from every wall segment ``walls`` (M, 4), on a grid of
    ``spacing`` (m) covering ``bounds`` = (xmin, ymin, xmax, ymax) (default: walls and door) plus
    ``margin``; ``walkable`` an optional polygon the region is clipped to. ``outward``: unit normal
    of the door pointing downstream. Returns a :class:`RouteField`.

    Raises ValueError (naming the argument) when the exit line has no walkable cell next to it
    (the clearance closes the door: lower it or the spacing)."""
    import skfmm
    from scipy import ndimage

    w = np.asarray(walls, float).reshape(-1, 4)
    (dx1, dy1), (dx2, dy2) = np.asarray(door, float)
    nx_, ny_ = (float(v) for v in outward)
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"route_spacing: {spacing!r}; allowed: a number > 0 m")
    if not (math.isfinite(clearance) and clearance >= 0):
        raise ValueError(f"route_clearance: {clearance!r}; allowed: a number >= 0 m")
    if bounds is None:
        pts = np.vstack([w[:, :2], w[:, 2:], [[dx1, dy1], [dx2, dy2]]]) if len(w) else np.array([[dx1, dy1], [dx2, dy2]])
        bounds = (*pts.min(axis=0), *pts.max(axis=0))
    xlo, ylo, xhi, yhi = (float(b) for b in bounds)
    xlo, ylo, xhi, yhi = xlo - margin, ylo - margin, xhi + margin, yhi + margin
    h = float(spacing)
    while ((xhi - xlo) / h + 1) * ((yhi - ylo) / h + 1) > MAX_CELLS:
        h *= 2.0
    nx, ny = int(math.ceil((xhi - xlo) / h)) + 1, int(math.ceil((yhi - ylo) / h)) + 1
    X, Y = np.meshgrid(xlo + h * np.arange(nx), ylo + h * np.arange(ny))
    L = math.hypot(dx2 - dx1, dy2 - dy1)
    ux, uy = (dx2 - dx1) / L, (dy2 - dy1) / L
    cx, cy = 0.5 * (dx1 + dx2), 0.5 * (dy1 + dy2)
    s = (X - cx) * nx_ + (Y - cy) * ny_  # signed distance downstream of the door line
    lat = (X - cx) * ux + (Y - cy) * uy
    free = wall_distance(X, Y, w) >= clearance
    if walkable is not None:
        free &= _inside(X, Y, walkable) | (s > 0)
    # the exit: the first cells past the line within its ends; everything else downstream is not walkable
    target = (s > 0) & (s <= 1.5 * h) & (np.abs(lat) <= 0.5 * L)
    free &= (s <= 0) | target
    if not np.any(free & target):
        raise ValueError(f"route_clearance: {clearance:.3g} m closes the exit line (width {L:.3g} m) on a "
                         f"{h:.3g} m grid; allowed: below half the door width minus a grid cell")
    # zero level set on the line within its ends only (a node exactly on the line's extension is not the exit)
    phi = np.where(np.abs(lat) <= 0.5 * L, -s, np.maximum(-s, 1e-6 * h))
    phi = np.ma.MaskedArray(phi, mask=~free)
    T = skfmm.distance(phi, dx=h, order=1)
    reach = ~np.ma.getmaskarray(T) & free
    T = np.where(reach, np.ma.getdata(T), np.inf)
    T[target & reach] = 0.0  # past the line: already out
    if not np.any(reach & (s <= 0)):
        raise ValueError("walls: no walkable cell upstream of the exit line reaches it")
    # -grad T on the reachable cells: central differences, one-sided where a neighbour is not
    # reachable (a narrow passage is only a few cells wide: an extrapolated neighbour would tilt it)
    gx = _derivative(T, reach, h, axis=1)
    gy = _derivative(T, reach, h, axis=0)
    g = np.hypot(gx, gy)
    ok = reach & (g > 1e-9)
    direction = np.zeros((ny, nx, 2))
    direction[ok, 0] = -gx[ok] / g[ok]
    direction[ok, 1] = -gy[ok] / g[ok]
    # cells next to walls (and unreachable ones) take the direction of the nearest reachable cell
    # (along the route; the wall forces push a body in contact off the wall), T its T plus the distance
    dist, (iy, ix) = ndimage.distance_transform_edt(~ok, sampling=h, return_indices=True)
    direction = direction[iy, ix]
    Te = np.where(reach, T, T[iy, ix] + dist)
    # downstream of the line: straight on
    down = s > 0
    direction[down, 0], direction[down, 1] = nx_, ny_
    return RouteField(x0=xlo, y0=ylo, h=h, clearance=float(clearance), T=Te, direction=np.ascontiguousarray(direction),
                      walkable=reach & (s <= 0))
