"""Finite-volume grids: faces, centres, face widths and cell areas.

Orientation: the coordinate r (or x) is the *distance upstream from the exit*. Cell 0 touches the
exit face ``faces[0] = r0``; the inlet face is ``faces[-1] = r_in``; particles move towards
decreasing r. Cell i = [faces[i], faces[i+1]].

Geometries:

- ``"polar"``: half-annulus hopper of opening factor f, face width w(r) = f pi r, cell area
  A_i = f pi (r_{i+1/2}^2 - r_{i-1/2}^2) / 2 = f pi r_i dr_i (eq. ``cont`` in area-weighted form).
- ``"channel"``: a given width w(x) > 0 at the faces (the paper's closing section,
  d rho/dt + d(rho V)/dx = -(rho V / w) dw/dx, with x measured against the flow);
  A_i = dx_i (w_{i-1/2} + w_{i+1/2}) / 2 (exact for piecewise-linear w; polar is the case w = f pi r).
- ``"planar"``: no width at all (geometric source off); A_i = dx_i and the solver takes a
  kernel path without width factors. Flows are then per unit width.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from continuum.validate import check_number

__all__ = ["Grid", "polar_faces"]

GEOMETRIES = ("polar", "channel", "planar")


def polar_faces(r0: float, r_in: float, n_cells: int, *, stretch: float = 1.0) -> np.ndarray:
    """Faces r0 = r_{-1/2} < ... < r_{N-1/2} = r_in; uniform (stretch = 1) or geometric.

    stretch : ratio dr_{i+1}/dr_i of successive cell sizes, in [0.5, 2]; > 1 puts fine cells at
        the exit. The ratio largest/smallest cell is stretch**(n_cells-1).
    """
    r0, r_in = float(r0), float(r_in)
    if not (np.isfinite(r0) and r0 >= 0):
        raise ValueError(f"r0 must be a finite number in [0, inf), got {r0!r}")
    if not (np.isfinite(r_in) and r_in > r0):
        raise ValueError(f"r_in must be a finite number in (r0={r0:g}, inf), got {r_in!r}")
    if not isinstance(n_cells, (int, np.integer)) or not 1 <= n_cells <= 50_000_000:
        raise ValueError(f"n_cells must be an integer in [1, 50000000], got {n_cells!r}")
    stretch = float(stretch)
    if not (np.isfinite(stretch) and 0.5 <= stretch <= 2.0):
        raise ValueError(f"stretch must be a number in [0.5, 2], got {stretch!r}")
    if stretch == 1.0:
        faces = np.linspace(r0, r_in, n_cells + 1)
    else:
        k = np.arange(n_cells + 1, dtype=float)
        # cumulative geometric sizes, normalised so the last face is exactly r_in
        s = np.expm1(k * np.log(stretch)) / np.expm1(n_cells * np.log(stretch))
        faces = r0 + (r_in - r0) * s
    faces[0], faces[-1] = r0, r_in
    if np.any(np.diff(faces) <= 0):
        raise ValueError("stretch too strong for n_cells: cells of zero size (reduce stretch or n_cells)")
    return faces


@dataclass(frozen=True)
class Grid:
    """A 1D finite-volume grid with face widths and cell areas (see module docstring).

    Attributes
    ----------
    geometry : "polar", "channel" or "planar".
    faces : (N+1,) increasing face coordinates (distance upstream from the exit).
    centres : (N,) midpoints r_i.
    dr : (N,) cell sizes.
    widths : (N+1,) face widths w_{i-1/2} (ones for "planar"; not used by the planar kernels).
    areas : (N,) cell areas A_i (dr for "planar").
    f : opening factor (polar only; 1 otherwise).
    """

    geometry: str
    faces: np.ndarray
    widths: np.ndarray
    areas: np.ndarray = field(init=False)
    f: float = 1.0

    def __post_init__(self):
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {GEOMETRIES}, got {self.geometry!r}")
        faces = np.ascontiguousarray(self.faces, dtype=float)
        widths = np.ascontiguousarray(self.widths, dtype=float)
        if faces.ndim != 1 or faces.size < 2:
            raise ValueError("faces must be a 1D array of at least 2 face coordinates")
        if not np.all(np.isfinite(faces)) or np.any(np.diff(faces) <= 0):
            raise ValueError("faces must be finite and strictly increasing")
        if widths.shape != faces.shape:
            raise ValueError(f"widths must have the shape of faces {faces.shape}, got {widths.shape}")
        if not np.all(np.isfinite(widths)) or np.any(widths < 0):
            raise ValueError("widths must be finite and >= 0")
        dr = np.diff(faces)
        areas = dr if self.geometry == "planar" else 0.5 * dr * (widths[:-1] + widths[1:])
        if np.any(areas <= 0):
            raise ValueError("cell areas must be > 0 (a width is zero on both faces of a cell)")
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "widths", widths)
        object.__setattr__(self, "areas", np.ascontiguousarray(areas))

    @property
    def n_cells(self) -> int:
        return self.faces.size - 1

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.faces[:-1] + self.faces[1:])

    @property
    def dr(self) -> np.ndarray:
        return np.diff(self.faces)

    @property
    def centre_widths(self) -> np.ndarray:
        """Width at the cell centre, A_i / dr_i (f pi r_i for polar)."""
        return self.areas / self.dr

    @property
    def r0(self) -> float:
        return float(self.faces[0])

    @property
    def r_in(self) -> float:
        return float(self.faces[-1])

    # --- constructors -------------------------------------------------------------------------
    @classmethod
    def polar(cls, r0: float, r_in: float, n_cells: int, *, f: float = 1.0, stretch: float = 1.0) -> "Grid":
        """Half-annulus grid on [r0, r_in] (uniform or geometrically stretched), w = f pi r."""
        f = check_number("f", f, lo=0.0, hi=1.0, lo_open=True)
        faces = polar_faces(r0, r_in, n_cells, stretch=stretch)
        return cls("polar", faces, f * np.pi * faces, f=f)

    @classmethod
    def polar_from_faces(cls, faces, *, f: float = 1.0) -> "Grid":
        """Polar grid on user faces (strictly increasing, faces[0] >= 0)."""
        faces = np.asarray(faces, dtype=float)
        if faces.size and faces[0] < 0:
            raise ValueError(f"faces[0] (the exit radius r0) must be >= 0, got {faces[0]!r}")
        return cls("polar", faces, float(f) * np.pi * faces, f=float(f))

    @classmethod
    def channel(cls, faces, width: Callable[[np.ndarray], np.ndarray] | np.ndarray) -> "Grid":
        """Channel of width w(x) (callable or array at the faces), x = distance from the exit."""
        faces = np.asarray(faces, dtype=float)
        w = width(faces) if callable(width) else width
        return cls("channel", faces, np.asarray(w, dtype=float))

    @classmethod
    def planar(cls, r0: float, r_in: float, n_cells: int, *, stretch: float = 1.0) -> "Grid":
        """Planar 1D LWR grid on [r0, r_in] (no widths: the geometric source is off)."""
        faces = polar_faces(r0, r_in, n_cells, stretch=stretch)
        return cls("planar", faces, np.ones_like(faces))

    def mass(self, rho: np.ndarray) -> float:
        """Particle number N = sum_i A_i rho_i (math.fsum for round-off accuracy)."""
        import math
        return math.fsum(self.areas * np.asarray(rho, dtype=float))

    def max_dt(self, wave_speed: float) -> float:
        """Area-aware limit min_i A_i / (c max(w_{i-1/2}, w_{i+1/2})) (numerics §1.4), CFL = 1.

        Keeps 0 <= rho <= rho_max for the first-order and well-balanced schemes at CFL <= 1
        (MUSCL: CFL <= 1/2). Planar: min dr / c.
        """
        if self.geometry == "planar":
            return float(np.min(self.dr) / wave_speed)
        wmax = np.maximum(self.widths[:-1], self.widths[1:])
        return float(np.min(self.areas / (wave_speed * wmax)))
