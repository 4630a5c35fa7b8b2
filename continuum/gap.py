"""Switched continuum solver: particle propagation and gap propagation (Helbing et al. 2006).

The paper's continuum has two regimes. Where the receiving shell has room for what the sending
one holds, particles propagate (eq. ``cont`` with eq. ``velocity``, V(rho) = -v0 (1 - rho/rho_max)).
Where the second terms of eq. ``min`` bind (a shell cannot take all the next one sends), the
gap density rho-hat = rho_max - rho obeys

    d rho-hat/dt + d(rho-hat V-hat)/dr = -rho-hat V-hat / r,     V-hat = v0 xi-bar,   (gap equation)

gaps moving upstream (V-hat > 0; in a queue V-hat = v0 eps (gamma - dr/r)). The width-varying form
replaces 1/r by (dw/dx)/w and switches to gap propagation where "w rho > [w + dx dw/dx] rho_max".

Discretisation (finite volumes on :class:`continuum.grid.Grid`, area-weighted, exactly
conservative; kernels :mod:`continuum._gap_kernels`): the flux through face j between the sending
cell u and the receiving cell d is

    gap regime, rho_u > s_j rho_max:   F_j = v0 p_j s_j w_j rho-hat_d     (upwind for gaps, eq. gap)
    particle regime otherwise:         F_j = w_j min(D(rho_u), S(rho_d))  ("lwr", eq. cont)
                                        or v0 p_j w_j rho_u (1 - rho_d/rho_max)  ("mean_field")

where s_j = 1 - step (dw/dr)/w at face j (polar: 1 - step/r_j, the ratio A(r - dr)/A(r) of eq.
``min``) and p_j = p(rho_u/rho_max, r_eff/step) with r_eff = w/(dw/dr) (the paper's
p(rho, w/(dw/dx)); polar: r). In area-weighted form the gap equation is d(w rho-hat)/dt =
-d(w rho-hat V-hat)/dr, i.e. the particle flux towards the exit equals the gap flux upstream,
which is why one flux array serves both regimes and the balance is exact.

``step`` is the paper's Delta r (eq. ``min``) / Delta x ("the mean free path or a fit parameter"):
a physical length of the model, independent of the grid spacing, so the switched PDE has a
grid limit. See ``docs/gap_regime.md`` for the decisions (which p, the switch, the exit).

Exits: ``"eleven"`` -- the paper's exit half-disc of eq. ``eleven`` (area A0 = pi b^2/8 for a door of
width b = 2 r0, emptied at b v0 rho_0 capped at A0 v0/step; its inflow uses s_0 = A0/(step w_0));
``"free"`` -- particles leave into uncongested space through the face r0 (rho_d = 0, never gap);
``"closed"``. Inlet: an overall inflow ``Q_in`` entering as min(Q_in, v0 w_in rho-hat_last)
(the shell model's "free_space" rule), or closed (``Q_in=None``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from continuum import _gap_kernels as K
from continuum.validate import check_number
from continuum.fundamental import FundamentalDiagram, greenshields
from continuum.grid import Grid
from continuum.solver import _check_times, _split_span

__all__ = ["GapLaw", "GapSolution", "solve_switched", "switching_fraction", "effective_radius",
           "gap_speed_queue", "warmup", "PARTICLE_FLUXES", "EXITS"]

PARTICLE_FLUXES = ("lwr", "mean_field")
EXITS = ("eleven", "free", "closed")
#: Cell-updates per compiled call (~0.1-0.5 s), so progress and Ctrl-C are honoured about once a second.
CHUNK_CELL_UPDATES = 20_000_000


@dataclass(frozen=True)
class GapLaw:
    """xi-bar = p(rho/rho_max, r/step), the mean of the paper's xi (the unobstructed probability).

    p : None for the paper's law (``continuum.shell_model.p_unobstructed`` with beta, gamma,
        epsilon; closed form in the kernel), or any vectorised callable
        ``p(rho_over_rho_max, r_over_dr) -> [0, 1]`` (e.g. a calibrated law), tabulated per face
        on ``n_table`` equidistant fills in [0, 1] with linear interpolation.
    """
    p: Callable | None = None
    beta: float = 3.0
    gamma: float = 0.4
    epsilon: float = 0.01
    n_table: int = 1025

    def __post_init__(self):
        check_number("beta", self.beta, lo=0.0, hi=100.0)
        check_number("gamma", self.gamma, lo=0.0, hi=1e6)
        check_number("epsilon", self.epsilon, lo=0.0, hi=1e6)
        check_number("n_table", self.n_table, lo=17, hi=1_000_001, integer=True)
        if self.p is not None and not callable(self.p):
            raise ValueError(f"p: expected None or a callable p(rho_over_rho_max, r_over_dr), got {self.p!r}")

    def __call__(self, fill, r_over_dr) -> np.ndarray:
        """p at fills and radii (numpy, broadcast)."""
        if self.p is None:
            from continuum.shell_model import p_unobstructed
            return p_unobstructed(fill, r_over_dr, beta=self.beta, gamma=self.gamma, epsilon=self.epsilon)
        return np.asarray(self.p(fill, r_over_dr), float)


def effective_radius(grid: Grid) -> np.ndarray:
    """r_eff = w/(dw/dr) at the faces (the paper's w/(dw/dx); polar: r). inf where dw/dr <= 0."""
    if grid.geometry == "polar":
        return grid.faces.copy()
    if grid.geometry == "planar":
        return np.full(grid.faces.size, np.inf)
    dw = np.gradient(grid.widths, grid.faces)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(dw > 0, grid.widths / np.where(dw > 0, dw, 1.0), np.inf)
    return r


def switching_fraction(grid: Grid, step: float) -> np.ndarray:
    """s_j = 1 - step (dw/dr)/w at faces 0..N (polar: 1 - step/r_j), clipped to >= 0.

    Gap propagation at face j when rho_u > s_j rho_max, i.e. rho-hat_u < rho_max step (dw/dr)/w:
    the paper's "w rho > [w + dx dw/dx] rho_max" with x along the flow (dw/dx = -dw/dr). As printed,
    the paper's rho-hat < -rho_max dx dw/dx lacks the 1/w (its two statements agree only for w = 1);
    the inequality w rho > [w + dx dw/dx] rho_max it is derived from is used here.
    """
    step = check_number("step", step, lo=0.0, lo_open=True)
    r = effective_radius(grid)
    with np.errstate(divide="ignore"):
        s = 1.0 - step / r
    return np.maximum(s, 0.0)


def gap_speed_queue(r_over_dr, *, v0: float = 1.0, gamma: float = 0.4, epsilon: float = 0.01) -> np.ndarray:
    """The paper's gap speed in a queue, V-hat = v0 eps (gamma - dr/r) (negative values: 0, clogged)."""
    r = np.asarray(r_over_dr, float)
    return np.maximum(v0 * epsilon * (gamma - 1.0 / r), 0.0)


@dataclass
class GapSolution:
    """Result of :func:`solve_switched`.

    times : (T,) output times. rho : (T, N) densities. rho_exit : (T,) exit half-disc density
    (0 without ``exit="eleven"``). regime : (T, N) int8, 1 where face i (the downstream face of cell i)
    is in the gap regime. history : DataFrame per output time, columns t, mass, inflow, outflow
    (accumulated int F dt), flux_in, flux_out, mass_balance ((M - M0 - (in - out)) / scale),
    gap_fraction (share of faces in the gap regime), rho_exit. dt, steps, wall_time; gap_face_share:
    share of all face evaluations of the run that were in the gap regime; params: the resolved set-up.
    """
    times: np.ndarray
    rho: np.ndarray
    rho_exit: np.ndarray
    regime: np.ndarray
    history: pd.DataFrame
    grid: Grid
    dt: float
    steps: int
    wall_time: float
    gap_face_share: float
    params: dict = field(default_factory=dict)

    @property
    def mass_balance(self) -> float:
        return float(self.history["mass_balance"].abs().max())

    def profiles(self) -> pd.DataFrame:
        """Long table: columns t, r (cell centre), rho, regime (gap regime at the cell's exit-side face)."""
        T, N = self.rho.shape
        return pd.DataFrame({"t": np.repeat(self.times, N), "r": np.tile(self.grid.centres, T),
                             "rho": self.rho.ravel(), "regime": self.regime.ravel()})

    def occupancy_frame(self) -> pd.DataFrame:
        """Shell-table form (t, shell, r, n, area; docs/tables.md) for ``comparison.calibrate.queue``:
        shell k >= 1 is cell k-1 (r = its inner face), n = A rho; shell 0 the exit half-disc."""
        T, N = self.rho.shape
        g = self.grid
        a0 = self.params.get("A0", 0.0)
        area = np.concatenate(([a0 if a0 > 0 else np.nan], g.areas))
        r = np.concatenate(([g.r0], g.faces[:-1]))
        n = np.column_stack([self.rho_exit * (a0 if a0 > 0 else 0.0), self.rho * g.areas])
        return pd.DataFrame({"t": np.repeat(self.times, N + 1), "shell": np.tile(np.arange(N + 1), T),
                             "r": np.tile(r, T), "n": n.ravel(), "area": np.tile(area, T)})


class _ExactSum:
    """Running sum kept as Shewchuk's non-overlapping partials (what math.fsum does internally), so a
    sum read after every output costs O(partials), not O(terms so far)."""

    def __init__(self):
        self.partials: list[float] = []

    def add(self, x: float) -> None:
        i = 0
        for y in self.partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                self.partials[i] = lo
                i += 1
            x = hi
        self.partials[i:] = [x]

    def value(self) -> float:
        return math.fsum(self.partials)


class _Setup:
    """Everything the kernels need, validated before any work."""

    def __init__(self, grid, fd, rho0, step, particle, law, Q_in, exit, rho_exit0, cfl):
        if not isinstance(grid, Grid):
            raise ValueError(f"grid: expected a continuum.grid.Grid, got {type(grid).__name__}")
        fd = greenshields() if fd is None else fd
        if not isinstance(fd, FundamentalDiagram):
            raise ValueError(f"fd: expected a continuum.fundamental.FundamentalDiagram, got {type(fd).__name__}")
        if particle not in PARTICLE_FLUXES:
            raise ValueError(f"particle: {particle!r}; allowed: one of {PARTICLE_FLUXES}")
        if particle == "mean_field" and fd.name != "greenshields":
            raise ValueError("particle: 'mean_field' is eq. min's product flux v0 p rho (1 - rho_d/rho_max), "
                             f"i.e. Greenshields; fd must be greenshields(), got {fd.name!r}")
        if exit not in EXITS:
            raise ValueError(f"exit: {exit!r}; allowed: one of {EXITS}")
        if not isinstance(law, GapLaw):
            raise ValueError(f"law: expected a continuum.gap.GapLaw, got {type(law).__name__}")
        self.step = check_number("step", step, lo=0.0, lo_open=True)
        self.cfl = check_number("cfl", cfl, lo=0.0, hi=1.0, lo_open=True)
        rho = np.array(rho0, dtype=float, copy=True).ravel()
        if rho.size != grid.n_cells:
            raise ValueError(f"rho0: expected one value per cell ({grid.n_cells}), got {rho.size}")
        if not np.all(np.isfinite(rho)) or np.any(rho < 0) or np.any(rho > fd.rho_max):
            raise ValueError(f"rho0: expected finite densities in [0, rho_max={fd.rho_max:g}]")
        self.rho_exit0 = check_number("rho_exit0", rho_exit0, lo=0.0, hi=fd.rho_max)
        if Q_in is None:
            self.inlet_kind, self.q_in = K.INLET_CLOSED, 0.0
        else:
            self.inlet_kind, self.q_in = K.INLET_RATE, check_number("Q_in", Q_in, lo=0.0, hi=1e12)
        if grid.geometry == "polar" and grid.r0 <= 0 and exit != "closed":
            raise ValueError(f"grid: r0 must be > 0 for exit {exit!r} (the exit width 2 r0), got {grid.r0!r}")
        self.grid, self.fd, self.rho0 = grid, fd, rho
        self.particle, self.law, self.exit = particle, law, exit
        n = grid.n_cells
        w = grid.widths
        s = switching_fraction(grid, self.step)
        door = 2.0 * grid.r0 if grid.geometry == "polar" else float(w[0])
        self.A0 = math.pi * door * door / 8.0 if exit == "eleven" else 0.0
        if exit == "eleven":
            if not self.A0 > 0:
                raise ValueError("exit: 'eleven' needs a door of positive width (w_0 > 0)")
            s[0] = self.A0 / (self.step * w[0]) if w[0] > 0 else 1e300
        elif exit == "free":
            s[0] = 1e300
        self.s = np.ascontiguousarray(s[:n])
        self.w = np.ascontiguousarray(w)
        self.w_in = float(w[n]) if grid.geometry != "planar" else 1.0
        self.inv_A = 1.0 / grid.areas
        self.inv_A0 = 1.0 / self.A0 if self.A0 > 0 else 0.0
        v0 = fd.v0
        self.out_coef = v0 * min(door, self.A0 / self.step) if exit == "eleven" else 0.0
        # p per face: the paper's closed form, or a table of the user's law
        rad = np.minimum(effective_radius(grid)[:n] / self.step, 1e12)
        self.prad = np.ascontiguousarray(rad)
        with np.errstate(divide="ignore"):
            self.plim = np.ascontiguousarray(law.epsilon * (law.gamma - 1.0 / rad))
        if law.p is None:
            self.p_kind, self.ptab = K.P_PAPER, np.zeros((1, 2))
        else:
            fill = np.linspace(0.0, 1.0, law.n_table)
            try:
                tab = np.asarray(law.p(fill[None, :], rad[:, None]), dtype=float)
                tab = np.broadcast_to(tab, (n, fill.size)).copy()
            except Exception as exc:  # a law that does not broadcast
                raise ValueError(f"p: the law must accept numpy arrays p(rho_over_rho_max, r_over_dr) ({exc})")
            if not np.all(np.isfinite(tab)) or np.any(tab < 0) or np.any(tab > 1):
                raise ValueError("p: the law must return finite values in [0, 1] for fills in [0, 1] and the "
                                 "grid's radii r/step")
            self.p_kind, self.ptab = K.P_TABLE, np.ascontiguousarray(tab)
        self.pw = np.empty(n)
        self.particle_kind = K.PARTICLE_LWR if particle == "lwr" else K.PARTICLE_MEAN_FIELD
        self.exit_kind = {"free": K.EXIT_FREE, "eleven": K.EXIT_ELEVEN, "closed": K.EXIT_CLOSED}[exit]
        # positivity and rho <= rho_max (docs/gap_regime.md): every outflow of a cell is <= c w rho,
        # every inflow <= c w rho-hat, the half-disc empties at most A0 v0 / step
        c = max(fd.wave_speed, v0)
        dts = [grid.max_dt(c)]
        if exit == "eleven":
            dts += [self.step / v0, self.A0 / (c * w[0])]
        self.dt = self.cfl * min(dts) * (1.0 - 1e-14)

    def advance(self, rho, ex, dt, n_steps):
        kern = K.switched_steps_lwr if self.particle_kind == K.PARTICLE_LWR else K.switched_steps_mean_field
        return kern(rho, ex, self.pw, self.w, self.s, self.inv_A, self.inv_A0, self.p_kind, self.prad, self.plim,
                    self.law.beta, self.ptab, self.fd.kind, self.fd.params, self.fd.table, self.exit_kind,
                    self.out_coef, self.inlet_kind, self.q_in, self.w_in, dt, n_steps)

    def fluxes(self, rho, ex):
        n = rho.size
        F = np.empty(n + 1)
        reg = np.empty(n, dtype=np.int8)
        out = K.switched_fluxes(rho, ex, F, reg, np.empty(n), self.w, self.s, self.p_kind, self.prad, self.plim,
                                self.law.beta, self.ptab, self.particle_kind, self.fd.kind, self.fd.params,
                                self.fd.table, self.exit_kind, self.out_coef, self.inlet_kind, self.q_in,
                                self.w_in)
        return F, reg, float(out)


def solve_switched(grid: Grid, rho0, times: Sequence[float], *, step: float, fd: FundamentalDiagram | None = None,
                   particle: str = "lwr", law: GapLaw = GapLaw(), Q_in: float | None = None, exit: str = "eleven",
                   rho_exit0: float = 0.0, cfl: float = 0.9, progress=None,
                   max_steps: int = 2_000_000_000) -> GapSolution:
    """Advance the switched particle/gap equations (eq. ``cont`` / gap equation, eq. ``min``'s switch).

    Parameters
    ----------
    grid : polar (eq. ``cont``), channel (width-varying form) or planar grid.
    rho0 : (N,) initial densities in [0, rho_max].
    times : output times (sorted, duplicates dropped); the run ends at max(times).
    step : the paper's Delta r / Delta x (> 0), in the grid's length unit.
    fd : fundamental diagram of the particle regime ("lwr"); default Greenshields v0 = rho_max = 1.
    particle : "lwr" (eq. ``cont``, xi = 1, Godunov flux) or "mean_field" (eq. ``min``'s first terms
        with xi = p, Greenshields only).
    law : :class:`GapLaw`, xi-bar = p(rho/rho_max, r_eff/step).
    Q_in : overall inflow (particles per unit time) at the inlet face, or None (closed inlet).
    exit : "eleven" (half-disc of eq. ``eleven``), "free" or "closed".
    rho_exit0 : initial density of the exit half-disc (exit = "eleven").
    cfl : fraction in (0, 1] of the positivity-preserving step (module docstring).
    progress : optional ``progress(fraction, message)``, called between compiled chunks.

    Returns
    -------
    :class:`GapSolution` (0 <= rho <= rho_max by construction; mass balance to round-off).
    """
    st = _Setup(grid, fd, rho0, step, particle, law, Q_in, exit, rho_exit0, cfl)
    t_out = _check_times(times)
    dt = st.dt
    need = int(math.ceil(t_out[-1] / dt)) + t_out.size
    if need > max_steps:
        raise ValueError(f"max_steps: the run needs about {need} steps (dt = {dt:.3g}); allowed: at most {max_steps}")
    rho = st.rho0
    ex = np.array([st.rho_exit0 if exit == "eleven" else 0.0])
    A0 = st.A0

    def mass():
        return math.fsum(np.concatenate((grid.areas * rho, [A0 * ex[0]])))

    m0 = mass()
    acc_in, acc_out = _ExactSum(), _ExactSum()
    n_gap_total, n_face_total = 0, 0
    T, N = t_out.size, grid.n_cells
    rho_rec = np.empty((T, N))
    ex_rec = np.empty(T)
    reg_rec = np.empty((T, N), dtype=np.int8)
    hist = []
    t = 0.0
    steps = 0
    chunk = max(1, CHUNK_CELL_UPDATES // max(N, 1))
    t0 = time.perf_counter()
    for k, tk in enumerate(t_out):
        span = tk - t
        if span > 0:
            n_full, rem = _split_span(span, dt)
            done = 0
            while done < n_full:
                n = min(n_full - done, chunk)
                a, b, g = st.advance(rho, ex, dt, n)
                acc_in.add(a)
                acc_out.add(b)
                n_gap_total += g
                done += n
                if progress is not None and done < n_full:
                    progress((k + done / n_full) / T, f"switched solver t = {t + done * dt:g}")
            steps += n_full
            n_face_total += n_full * N
            if rem > 1e-13 * max(span, dt):
                a, b, g = st.advance(rho, ex, rem, 1)
                acc_in.add(a)
                acc_out.add(b)
                n_gap_total += g
                steps += 1
                n_face_total += N
            t = float(tk)
        F, reg, out = st.fluxes(rho, ex)
        m = mass()
        fin, fout = acc_in.value(), acc_out.value()
        scale = max(m0, m, fin, fout, 1e-300)
        hist.append((float(tk), m, fin, fout, float(F[-1]), out, (m - m0 - (fin - fout)) / scale,
                     float(reg.mean()), float(ex[0])))
        rho_rec[k] = rho
        ex_rec[k] = ex[0]
        reg_rec[k] = reg
        if progress is not None:
            progress((k + 1) / T, f"switched solver t = {tk:g}")
    wall = time.perf_counter() - t0
    history = pd.DataFrame(hist, columns=["t", "mass", "inflow", "outflow", "flux_in", "flux_out", "mass_balance",
                                          "gap_fraction", "rho_exit"])
    params = dict(step=st.step, particle=particle, exit=exit, Q_in=Q_in, cfl=st.cfl, A0=A0,
                  law="paper" if law.p is None else "callable", beta=law.beta, gamma=law.gamma,
                  epsilon=law.epsilon, v0=st.fd.v0, rho_max=st.fd.rho_max, fd=st.fd.name)
    return GapSolution(times=t_out, rho=rho_rec, rho_exit=ex_rec, regime=reg_rec, history=history, grid=grid,
                       dt=dt, steps=steps, wall_time=wall,
                       gap_face_share=n_gap_total / n_face_total if n_face_total else 0.0, params=params)


def warmup() -> None:
    """Compile the kernels once (tiny grid), so timings exclude numba compilation."""
    g = Grid.polar(3.0, 8.0, 5)
    for particle in PARTICLE_FLUXES:
        for law in (GapLaw(), GapLaw(p=lambda f, r: np.ones_like(f * r))):
            solve_switched(g, np.full(5, 0.9), [0.5], step=1.0, particle=particle, law=law, Q_in=0.1)
