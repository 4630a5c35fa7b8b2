"""Boundary conditions, scheme choice and the controller :func:`solve` (PyClaw-like split).

- state: a density array on a :class:`continuum.grid.Grid`;
- boundary conditions: :class:`InflowDensity`, :class:`InflowRate`, :class:`ClosedInlet`;
  :class:`FreeExit`, :class:`ZeroGradientExit`, :class:`CapacityExit`, :class:`ClosedExit`;
- scheme: :class:`Scheme` ("godunov", "muscl", "wb", "wb2");
- controller: :func:`solve` advances to output times with compiled multi-step kernels
  (:mod:`continuum.kernels`) and returns the profiles and a :class:`Diagnostics` record.

The time step is fixed: dt = CFL * min_i A_i / (c max(w_{i-1/2}, w_{i+1/2})) (numerics §1.4, the
area-aware limit; c = wave-speed bound of the fundamental diagram, v0 for Greenshields), times
(1 - 1e-14) so that 0 <= rho <= rho_max also holds in floating point. With it the schemes keep
0 <= rho <= rho_max by construction (godunov, wb: CFL <= 1; muscl, wb2: CFL <= 1/2).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pandas as pd

from continuum import kernels as K
from continuum.fundamental import FundamentalDiagram
from continuum.grid import Grid

__all__ = [
    "InflowDensity", "InflowRate", "ClosedInlet",
    "FreeExit", "ZeroGradientExit", "CapacityExit", "ClosedExit",
    "Scheme", "Diagnostics", "Solution", "solve", "time_step", "residual", "warmup",
    "SCHEMES", "CFL_LIMIT",
]

SCHEMES = ("godunov", "muscl", "wb", "wb2")
CFL_LIMIT = {"godunov": 1.0, "wb": 1.0, "muscl": 0.5, "wb2": 0.5}
CFL_DEFAULT = {"godunov": 0.9, "wb": 0.9, "muscl": 0.45, "wb2": 0.45}


# --- boundary conditions -------------------------------------------------------------------
@dataclass(frozen=True)
class InflowDensity:
    """Fixed inflow density rho_in at the inlet face r_in (ghost cell entering through its demand)."""
    rho_in: float


@dataclass(frozen=True)
class InflowRate:
    """Inflow given as an overall flow Q_in: rho_in = rho_-(r_in, Q_in) (free branch of w q = Q_in)."""
    Q_in: float


@dataclass(frozen=True)
class ClosedInlet:
    """No inflow (the inlet face flux is not computed)."""


@dataclass(frozen=True)
class FreeExit:
    """Free ("floating") exit: F_0 = w_0 D(rho_0); particles leave into uncongested space."""


@dataclass(frozen=True)
class ZeroGradientExit:
    """Zero-gradient ghost cell: F_0 = w_0 q(rho_0) (under-discharges if rho_0 > rho_c)."""


@dataclass(frozen=True)
class CapacityExit:
    """Capacity-limited exit: F_0 = min(w_0 D(rho_0), Q_out) (overall flow; per width if planar)."""
    Q_out: float


@dataclass(frozen=True)
class ClosedExit:
    """Closed exit: F_0 = 0."""


Inlet = InflowDensity | InflowRate | ClosedInlet
Exit = FreeExit | ZeroGradientExit | CapacityExit | ClosedExit


@dataclass(frozen=True)
class Scheme:
    """Numerical scheme.

    name : "godunov" (first-order demand/supply Godunov), "muscl" (second-order MUSCL + SSP-RK),
        "wb" (first-order well-balanced, exact stationary states rho_+- at cell centres),
        "wb2" (second-order well-balanced: MUSCL on the equilibrium variable w q(rho) + SSP-RK).
    limiter : "minmod", "mc" or "vanleer" (muscl, wb2).
    rk : 2 or 3 (SSP Runge-Kutta order; muscl, wb2).
    cfl : in (0, 1] for godunov/wb, (0, 0.5] for muscl/wb2; None = 0.9 / 0.45.
    """
    name: str = "godunov"
    limiter: str = "mc"
    rk: int = 2
    cfl: float | None = None

    def __post_init__(self):
        if self.name not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {self.name!r}")
        if self.limiter not in K.LIMITERS:
            raise ValueError(f"limiter must be one of {tuple(K.LIMITERS)}, got {self.limiter!r}")
        if self.rk not in (2, 3):
            raise ValueError(f"rk must be 2 or 3, got {self.rk!r}")
        if self.cfl is not None:
            lim = CFL_LIMIT[self.name]
            c = float(self.cfl)
            if not (np.isfinite(c) and 0 < c <= lim):
                raise ValueError(f"cfl must be a number in (0, {lim:g}] for scheme {self.name!r}, got {self.cfl!r}")

    @property
    def cfl_value(self) -> float:
        return CFL_DEFAULT[self.name] if self.cfl is None else float(self.cfl)


@dataclass
class Diagnostics:
    """What a run did.

    steps, dt : number of time steps and the (fixed) step; wall_time : seconds in the kernels
    and controller; mass_initial / mass_final : N = sum A_i rho_i; inflow / outflow :
    accumulated int F_in dt and int F_out dt; mass_balance : (M(t) - M(0) - (inflow - outflow))
    relative to max(M(0), M(t), inflow, outflow); residual : max_i |d rho_i/dt| at the end;
    flux_in / flux_out : boundary fluxes at the end; history : DataFrame per output time with
    columns t, mass, inflow, outflow, flux_in, flux_out, mass_balance.
    """
    steps: int
    dt: float
    wall_time: float
    mass_initial: float
    mass_final: float
    inflow: float
    outflow: float
    mass_balance: float
    residual: float
    flux_in: float
    flux_out: float
    history: pd.DataFrame = field(repr=False)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "history"}


@dataclass
class Solution:
    """profiles: DataFrame with columns t, r (cell centre), rho; rho: final densities."""
    profiles: pd.DataFrame
    diagnostics: Diagnostics
    rho: np.ndarray
    grid: Grid


# --- set-up helpers ------------------------------------------------------------------------
def time_step(grid: Grid, fd: FundamentalDiagram, scheme: Scheme) -> float:
    """The fixed step dt = CFL * area-aware limit * (1 - 1e-14)."""
    return scheme.cfl_value * grid.max_dt(fd.wave_speed) * (1.0 - 1e-14)


def _inlet_args(grid: Grid, fd: FundamentalDiagram, inlet) -> tuple[int, float]:
    if isinstance(inlet, ClosedInlet):
        return K.INLET_CLOSED, 0.0
    if isinstance(inlet, InflowDensity):
        r = float(inlet.rho_in)
        if not (np.isfinite(r) and 0 <= r <= fd.rho_max):
            raise ValueError(f"rho_in must be a number in [0, rho_max={fd.rho_max:g}], got {inlet.rho_in!r}")
        return K.INLET_DENSITY, r
    if isinstance(inlet, InflowRate):
        Q = float(inlet.Q_in)
        w_in = 1.0 if grid.geometry == "planar" else float(grid.widths[-1])
        cap = w_in * fd.q_max
        if not (np.isfinite(Q) and 0 <= Q <= cap):
            raise ValueError(f"Q_in must be a number in [0, {cap:g}] (capacity w(r_in) q_max at the inlet), "
                             f"got {inlet.Q_in!r}")
        return K.INLET_DENSITY, float(fd.rho_of_q(Q / w_in, "free"))
    raise ValueError(f"inlet must be InflowDensity, InflowRate or ClosedInlet, got {inlet!r}")


def _exit_args(exit) -> tuple[int, float]:
    if isinstance(exit, FreeExit):
        return K.EXIT_FREE, 0.0
    if isinstance(exit, ZeroGradientExit):
        return K.EXIT_ZERO_GRADIENT, 0.0
    if isinstance(exit, ClosedExit):
        return K.EXIT_CLOSED, 0.0
    if isinstance(exit, CapacityExit):
        q = float(exit.Q_out)
        if not (np.isfinite(q) and q >= 0):
            raise ValueError(f"Q_out must be a number in [0, inf), got {exit.Q_out!r}")
        return K.EXIT_CAPACITY, q
    raise ValueError(f"exit must be FreeExit, ZeroGradientExit, CapacityExit or ClosedExit, got {exit!r}")


#: True: the second-order schemes (muscl, wb2) step with the single-pass reference stage kernels
#: (``K.rk_steps_muscl``, ``K.rk_steps_wb2``, ...) instead of the fused, pipelined block kernels
#: (``K.rk_steps_*_fused``). Same results bit for bit (tests/test_continuum_fused.py); kept for
#: that test and for the benchmark's old-versus-new line. Not for normal use.
_REFERENCE_KERNELS = False


class _Stepper:
    """Binds grid, diagram, boundaries and scheme to the compiled kernels.

    reference : use the reference second-order kernels (default: ``_REFERENCE_KERNELS``).
    """

    def __init__(self, grid: Grid, fd: FundamentalDiagram, inlet, exit, scheme: Scheme,
                 reference: bool | None = None):
        self.grid, self.fd, self.scheme = grid, fd, scheme
        self.reference = _REFERENCE_KERNELS if reference is None else bool(reference)
        self.inlet_kind, self.rho_in = _inlet_args(grid, fd, inlet)
        self.exit_kind, self.q_cap = _exit_args(exit)
        n = grid.n_cells
        self.planar = grid.geometry == "planar"
        self.w = grid.widths
        self.inv_A = 1.0 / grid.areas
        self.F = np.zeros(n + 1)
        # wb on a planar grid is plain Godunov and wb2 plain MUSCL (stationary states are constants)
        self.name = scheme.name
        if self.planar and self.name in ("wb", "wb2"):
            self.name = {"wb": "godunov", "wb2": "muscl"}[self.name]
        wc = grid.centre_widths
        wl = grid.widths[:-1]
        if self.name == "wb":
            # a zero-width face (r0 = 0) carries no flux; a huge finite ratio avoids 0 * inf
            # (denormal widths overflow the ratio: clip to 1e300 so that 0 * ratio stays 0, not NaN)
            with np.errstate(over="ignore"):
                self.ratio_lo = np.minimum(np.where(wl > 0, wc / np.where(wl > 0, wl, 1.0), 1e300), 1e300)
                self.ratio_hi = np.ascontiguousarray(np.minimum(wc / grid.widths[1:], 1e300))
        if self.name in ("muscl", "wb2"):
            c = grid.centres
            self.delta = np.zeros(n)
            self.u1 = np.zeros(n)
            self.u2 = np.zeros(n)
            self.half_dr = 0.5 * grid.dr
            self.hm = np.ones(n)
            self.hp = np.ones(n)
            if n > 1:
                self.hm[1:] = np.diff(c)
                self.hp[:-1] = np.diff(c)
            self.limiter = K.LIMITERS[scheme.limiter]
            # limiter coefficients (dr/2)/hm, (dr/2)/hp, (dr/2)/(hm + hp): no divisions in the kernels
            self.cm = self.half_dr / self.hm
            self.cp = self.half_dr / self.hp
            self.cs = self.half_dr / (self.hm + self.hp)
            self.wc = np.ascontiguousarray(wc)
            w = grid.widths
            with np.errstate(over="ignore"):  # a denormal face width (hypothesis draws r0 ~ 1e-310) overflows
                self.inv_w = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 0.0)
            # fused kernels: per-stage block buffers (K, slopes, fluxes), reused by every step
            nb = (scheme.rk, max(K.FUSED_BLOCK, 2) + 2)
            self.kbuf, self.dbuf, self.fbuf = np.zeros(nb), np.zeros(nb), np.zeros(nb)

    def _fd(self):
        return self.fd.kind, self.fd.params, self.fd.table

    def advance(self, rho: np.ndarray, dt: float, n_steps: int) -> tuple[float, float]:
        kind, fp, tab = self._fd()
        ik, rin, ek, qc = self.inlet_kind, self.rho_in, self.exit_kind, self.q_cap
        if n_steps <= 0:
            return 0.0, 0.0
        if self.name == "godunov":
            if self.planar:
                return K.godunov_steps_planar(rho, self.inv_A, dt, n_steps, kind, fp, tab, ik, rin, ek, qc)
            return K.godunov_steps(rho, self.w, self.inv_A, dt, n_steps, kind, fp, tab, ik, rin, ek, qc)
        if self.name == "wb":
            return K.wb_steps(rho, self.F, self.w, self.inv_A, self.ratio_lo, self.ratio_hi, dt, n_steps,
                              kind, fp, tab, ik, rin, ek, qc)
        rk = self.scheme.rk
        if self.reference:
            if self.name == "wb2":
                return K.rk_steps_wb2(rho, self.u1, self.u2, self.w, self.inv_w, self.wc, self.inv_A, self.cm,
                                      self.cp, self.cs, self.limiter, rk, dt, n_steps, kind, fp, tab, ik, rin, ek, qc)
            if self.planar:
                return K.rk_steps_muscl_planar(rho, self.u1, self.u2, self.inv_A, self.cm, self.cp, self.cs,
                                               self.limiter, rk, dt, n_steps, kind, fp, tab, ik, rin, ek, qc)
            return K.rk_steps_muscl(rho, self.u1, self.u2, self.w, self.inv_A, self.cm, self.cp, self.cs,
                                    self.limiter, rk, dt, n_steps, kind, fp, tab, ik, rin, ek, qc)
        bufs = (self.kbuf, self.dbuf, self.fbuf)
        if self.name == "wb2":
            return K.rk_steps_wb2_fused(rho, self.u1, self.u2, self.w, self.inv_w, self.wc, self.inv_A, self.cm,
                                        self.cp, self.cs, self.limiter, rk, dt, n_steps, kind, fp, tab,
                                        ik, rin, ek, qc, *bufs)
        if self.planar:
            return K.rk_steps_muscl_planar_fused(rho, self.u1, self.u2, self.inv_A, self.cm, self.cp, self.cs,
                                                 self.limiter, rk, dt, n_steps, kind, fp, tab, ik, rin, ek, qc,
                                                 *bufs)
        return K.rk_steps_muscl_fused(rho, self.u1, self.u2, self.w, self.inv_A, self.cm, self.cp, self.cs,
                                      self.limiter, rk, dt, n_steps, kind, fp, tab, ik, rin, ek, qc, *bufs)

    def rate(self, rho: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(d rho/dt per cell, F_in, F_out) of the scheme's spatial operator at state rho."""
        kind, fp, tab = self._fd()
        ik, rin, ek, qc = self.inlet_kind, self.rho_in, self.exit_kind, self.q_cap
        rho = np.ascontiguousarray(rho, dtype=float)
        if self.name == "wb2":
            dst = np.empty_like(rho)
            fin, fout = K.wb2_stage(rho, dst, rho, 0.0, 1.0, 1.0, self.w, self.inv_w, self.wc, self.inv_A,
                                    self.cm, self.cp, self.cs, self.limiter, kind, fp, tab, ik, rin, ek, qc)
            return dst - rho, float(fin), float(fout)
        F = np.empty(self.grid.n_cells + 1)
        if self.name == "godunov":
            K.godunov_fluxes(rho, F, self.w, self.planar, kind, fp, tab, ik, rin, ek, qc)
        elif self.name == "wb":
            K.wb_fluxes(rho, F, self.w, self.ratio_lo, self.ratio_hi, kind, fp, tab, ik, rin, ek, qc)
        else:
            K.muscl_fluxes(rho, F, np.zeros(rho.size), self.w, self.planar, self.cm, self.cp, self.cs,
                           self.limiter, kind, fp, tab, ik, rin, ek, qc)
        return (F[1:] - F[:-1]) * self.inv_A, float(F[-1]), float(F[0])


def residual(grid: Grid, fd: FundamentalDiagram, rho: np.ndarray, *, inlet, exit,
             scheme: Scheme = Scheme()) -> float:
    """max_i |d rho_i / dt| of the scheme's spatial operator (0 at a discrete steady state)."""
    st = _Stepper(grid, fd, inlet, exit, scheme)
    return float(np.max(np.abs(st.rate(rho)[0])))


def _check_rho0(grid: Grid, fd: FundamentalDiagram, rho0) -> np.ndarray:
    rho = np.array(rho0, dtype=float, copy=True).ravel()
    if rho.size != grid.n_cells:
        raise ValueError(f"rho0 must have one value per cell ({grid.n_cells}), got {rho.size}")
    if not np.all(np.isfinite(rho)) or np.any(rho < 0) or np.any(rho > fd.rho_max):
        raise ValueError(f"rho0 must be finite densities in [0, rho_max={fd.rho_max:g}]")
    return rho


def _check_times(times) -> np.ndarray:
    t = np.unique(np.asarray(times, dtype=float).ravel())
    if t.size == 0 or not np.all(np.isfinite(t)) or t[0] < 0:
        raise ValueError("times: expected a non-empty list of finite output times in [0, inf)")
    return t


def _split_span(span: float, dt: float) -> tuple[int, float]:
    """(whole steps of dt in span, remainder); a span a rounding error short of k steps counts k."""
    n_full = int(math.floor(span / dt * (1 + 1e-15)))
    n_full = min(n_full, math.ceil(span / dt))
    return n_full, span - n_full * dt


#: Cell-updates per compiled call: ~0.2 s for Godunov, ~0.4 s for MUSCL RK2 (benchmarks/continuum.py).
CHUNK_CELL_UPDATES = 100_000_000


def solve(grid: Grid, fd: FundamentalDiagram, rho0, times: Sequence[float], *, inlet=ClosedInlet(),
          exit=FreeExit(), scheme: Scheme = Scheme(), progress=None, max_steps: int = 2_000_000_000) -> Solution:
    """Advance eq. ``cont`` (or its width-varying / planar form, by ``grid.geometry``) from rho0.

    Parameters
    ----------
    grid, fd : grid and fundamental diagram.
    rho0 : (N,) initial densities in [0, rho_max].
    times : output times (>= 0; sorted, duplicates dropped); the run ends at max(times).
    inlet, exit : boundary conditions (see module docstring).
    scheme : :class:`Scheme`.
    progress : optional ``progress(fraction, message)``.
    max_steps : ValueError before any work if the run would need more steps.

    Returns
    -------
    :class:`Solution` with ``profiles`` (columns t, r, rho: one row per cell and output time)
    and ``diagnostics``.
    """
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be a continuum.grid.Grid, got {type(grid).__name__}")
    if not isinstance(fd, FundamentalDiagram):
        raise ValueError(f"fd must be a continuum.fundamental.FundamentalDiagram, got {type(fd).__name__}")
    if not isinstance(scheme, Scheme):
        raise ValueError(f"scheme must be a continuum.solver.Scheme, got {type(scheme).__name__}")
    rho = _check_rho0(grid, fd, rho0)
    t_out = _check_times(times)
    st = _Stepper(grid, fd, inlet, exit, scheme)
    dt = time_step(grid, fd, scheme)
    n_est = math.ceil(t_out[-1] / dt)
    if n_est > max_steps:
        raise ValueError(f"max_steps: the run needs about {n_est} steps (dt = {dt:.3g}), more than "
                         f"max_steps = {max_steps}; use a coarser grid or a shorter time")
    chunk = max(1, CHUNK_CELL_UPDATES // grid.centres.size)
    t0 = time.perf_counter()
    m0 = grid.mass(rho)
    acc_in, acc_out = [0.0], [0.0]
    steps = 0
    t = 0.0
    profiles, hist = [], []
    r = grid.centres

    def record(tk: float):
        _, f_in, f_out = st.rate(rho)
        m = grid.mass(rho)
        fin, fout = math.fsum(acc_in), math.fsum(acc_out)
        scale = max(m0, m, fin, fout, 1e-300)
        hist.append((tk, m, fin, fout, f_in, f_out, (m - m0 - (fin - fout)) / scale))
        profiles.append(pd.DataFrame({"t": np.full(r.size, tk), "r": r, "rho": rho.copy()}))

    for k, tk in enumerate(t_out):
        span = tk - t
        if span > 0:
            n_full, rem = _split_span(span, dt)
            # bounded compiled calls (~CHUNK_CELL_UPDATES each), so Ctrl-C and progress are
            # honoured within about a second however long the span between output times is
            done = 0
            while done < n_full:
                n = min(n_full - done, chunk)
                a, b = st.advance(rho, dt, n)
                acc_in.append(a)
                acc_out.append(b)
                done += n
                if progress is not None and done < n_full:
                    progress((k + done / n_full) / t_out.size, f"t = {t + done * dt:g}")
            steps += n_full
            if rem > 1e-13 * max(span, dt):
                a, b = st.advance(rho, rem, 1)
                acc_in.append(a)
                acc_out.append(b)
                steps += 1
            t = float(tk)
        record(float(tk))
        if progress is not None:
            progress((k + 1) / t_out.size, f"t = {tk:g}")
    wall = time.perf_counter() - t0
    L, f_in, f_out = st.rate(rho)
    res = float(np.max(np.abs(L)))
    history = pd.DataFrame(hist, columns=["t", "mass", "inflow", "outflow", "flux_in", "flux_out", "mass_balance"])
    last = history.iloc[-1]
    diag = Diagnostics(steps=steps, dt=dt, wall_time=wall, mass_initial=m0, mass_final=float(last["mass"]),
                       inflow=float(last["inflow"]), outflow=float(last["outflow"]),
                       mass_balance=float(last["mass_balance"]), residual=res,
                       flux_in=f_in, flux_out=f_out, history=history)
    return Solution(pd.concat(profiles, ignore_index=True), diag, rho, grid)


def warmup(*, reverse: bool = False) -> None:
    """Compile every kernel path once (tiny grid), so timings exclude numba compilation. ``reverse``:
    the same calls in the opposite order (a second process compiling beside one that goes forward
    meets it in the middle: :mod:`comparison.commands.precompile`)."""
    from continuum.fundamental import greenshields, weidmann
    calls = [(fd, geom, sc) for fd in (greenshields(), weidmann()) for geom in ("polar", "planar")
             for sc in (Scheme("godunov"), Scheme("wb"), Scheme("muscl", rk=2), Scheme("muscl", rk=3),
                        Scheme("wb2", rk=2), Scheme("wb2", rk=3))]
    for fd, geom, sc in reversed(calls) if reverse else calls:
        g = Grid.polar(1.0, 2.0, 8) if geom == "polar" else Grid.planar(1.0, 2.0, 8)
        solve(g, fd, np.full(8, 0.1 * fd.rho_max), [0.01], inlet=InflowDensity(0.1 * fd.rho_max), exit=FreeExit(),
              scheme=sc)
