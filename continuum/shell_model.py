"""Stochastic shell model of a bottleneck (Helbing et al., PRL 97, 168001 (2006), eqs. ``min``, ``eleven``).

The particle bulk in front of an exit of half-width r0 is cut into half-annular shells of
thickness dr. Per time step dt = dr/v0 the flux from the shell at r to the one at r - dr is
(eq. ``min``, written for particle numbers N = rho A)::

    J = xi * q(r - dr) * min[N(r), A(r - dr) rho_max],     q = 1 - rho/rho_max,

subtracted from one shell and added to the other, with one random factor xi per interface,
xi = k/N, k ~ Binomial(N, p(rho, r)) and::

    p(rho, r) = X / (1 + X),  X = (r/dr) (rho_max/rho - 1)^beta + eps (gamma - dr/r),  p := 0 if X <= 0.

The exit half-disc (area A0 = pi r0^2/2) loses (4 dr/(pi r0)) N0 per step (eq. ``eleven``).

Units: shell units dr = dt = v0 = rho_max = 1 (the paper's Fig. 2 uses rho_max = 1/dr^2, i.e. a
full shell of radius r holds f pi r/dr particles). ``q_in`` is particles per step (Q_in dt).

Cell layout (``occupancy`` columns, :mod:`comparison.columns`): cell 0 is the exit half-disc,
cell k >= 1 the shell of inner radius r_k = r0 + (k-1) dr, area A_k = f pi r_k dr. With f < 1 the
exit cell keeps A0 = pi r0^2/2, so A(r0)/A0 = 2 f dr/r0 in eq. ``eleven``.

Choices the paper leaves open (see ``docs/shell_model.md``): p uses the sending shell's density
and radius (``p_shell="sending"``; ``"receiving"`` selectable); the binomial's N is
max(1, round(N_sending)) (``binomial_n="round"``; ``"stochastic"`` = floor + Bernoulli(frac));
the exit fraction 4 dr/(pi r0) is capped at 1 (it exceeds 1 for r0 < 4 dr/pi); inflow into the
outermost shell is min(Q_in dt, free space) (``inflow_rule="free_space"``) or the literal eq.
``min`` form q(r_last) min(Q_in dt, A rho_max) (``"eq_min"``); runs start empty (``initial``), as the
jam is bistable above r_crit(Q_in) (a full jam at r0 = 6 dr never clears). The default depth is the
open system (:func:`open_system_n_shells`: the packed inlet jam's leak :func:`inlet_leak` reaches
Q_in, 320 shells for Fig. 2), so the inlet never throttles the queue (issue 7).

Runs advance in chunks (``chunk_steps``), call ``progress`` between them (Ctrl-C is honoured there)
and give bit-identical results for any chunk size; ``record_transitions`` keeps the binomial
observations (:meth:`ShellRun.transitions_frame`) for the calibration of p(rho, r).
"""
from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
import pandas as pd

from continuum import _shell_kernels as _k
from continuum.validate import check_number

__all__ = [
    "VARIANTS",
    "STOP_THRESHOLD",
    "ShellRun",
    "shell_geometry",
    "p_unobstructed",
    "exit_fraction",
    "default_n_shells",
    "inlet_leak",
    "open_system_n_shells",
    "default_burn_in",
    "numba_seed",
    "run",
    "run_ensemble",
    "flowing_runs",
    "ENSEMBLE_COLUMNS",
    "TRANSITION_COLUMNS",
    "default_chunk_steps",
    "PTable",
]

# the choices and limits of the model's arguments (continuum.shell_limits: no numba, for the scene schema)
from continuum.shell_limits import (BINOMIAL_N, INFLOW_RULES, INITIAL, N_SHELLS_MAX, P_SHELLS,  # noqa: E402
                                    R0_MAX, STEPS_MAX, STOP_THRESHOLD, VARIANTS)

# Columns of ShellRun.transitions_frame(), the same as discrete.extraction's shell transitions.
TRANSITION_COLUMNS = ("t", "dt", "shell", "r", "area", "n", "moved", "density", "n_inner", "density_inner")

# Work per compiled call (cells x steps): ~0.04-0.2 s at the measured 2e7-1e8 shell-updates/s (~1 s on
# the 2-core VM at load 15, measured: SIGINT to exit 130 in 2.8 s with 1e7), so
# progress is shown and Ctrl-C honoured within about a second.
CHUNK_WORK = 4_000_000
# Transition rows buffered per chunk (memory of the record: 40 bytes per row).
CHUNK_TRANSITION_ROWS = 2_000_000



def _check_number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
                  integer: bool = False) -> float | int:
    """Validate one scalar argument; ValueError names it and the allowed range."""
    return check_number(name, value, lo=lo, hi=hi, lo_open=lo_open, integer=integer)


def _check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ValueError(f"{name}: {value!r}; allowed: one of {', '.join(map(repr, choices))}")
    return value


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def exit_fraction(r0_over_dr: float) -> float:
    """Fraction of the exit half-disc's particles leaving per step, min(1, 4 dr/(pi r0)) (eq. ``eleven``).

    2 r0 rho0 v0 dt = (4 dr/(pi r0)) N0; it exceeds N0 for r0 < 4 dr/pi, hence the cap.
    """
    return min(1.0, 4.0 / (math.pi * r0_over_dr))


def shell_geometry(r0_over_dr: float, n_shells: int, f: float = 1.0) -> pd.DataFrame:
    """Cells of the model in shell units: columns ``shell``, ``r``, ``area``, ``capacity``.

    ``shell`` 0 is the exit half-disc (r = r0, area pi r0^2/2); shell k >= 1 has inner radius
    r0 + (k-1) dr and area f pi r dr (the paper's A(r)). ``capacity`` is the integer capacity of
    the ``particles`` variant, max(1, floor(area rho_max)) (at least one slot so every cell can pass
    particles on).
    """
    r0 = float(r0_over_dr)
    k = np.arange(n_shells + 1)
    r = np.where(k == 0, r0, r0 + (k - 1.0))
    area = np.where(k == 0, math.pi * r0 * r0 / 2.0, f * math.pi * r)
    cap = np.maximum(1, np.floor(area * (1.0 + 1e-12))).astype(np.int64)
    return pd.DataFrame({"shell": k, "r": r, "area": area, "capacity": cap})


def p_unobstructed(rho_over_rho_max: float | np.ndarray, r_over_dr: float | np.ndarray, *,
                   beta: float = 3.0, gamma: float = 0.4, epsilon: float = 0.01) -> np.ndarray:
    """p(rho, r), the probability of a particle not to be obstructed (the paper's p, Fig. 2 model).

    p = X/(1+X), X = (r/dr)(rho_max/rho - 1)^beta + eps(gamma - dr/r), p := 0 where X <= 0;
    rho -> 0 gives p = 1, rho >= rho_max gives X = eps(gamma - dr/r). Vectorised, never NaN.
    """
    fill = np.asarray(rho_over_rho_max, dtype=float)
    rr = np.asarray(r_over_dr, dtype=float)
    fill, rr = np.broadcast_arrays(fill, rr)
    out = _k.p_unobstructed_array(np.ascontiguousarray(fill).ravel(), np.ascontiguousarray(rr).ravel(),
                                  float(beta), float(gamma), float(epsilon)).reshape(fill.shape)
    return out if out.ndim else out[()]


@dataclass(frozen=True)
class PTable:
    """An escape law p(rho, r) tabulated for :func:`run` (``p_table=``): any law, not only the paper's.

    fill : float[m], rho/rho_max, uniform on [0, 1] (fill[0] = 0, fill[-1] = 1, m >= 2): the kernel
        finds the interval in O(1). The last value is the jam limit (rho >= rho_max).
    r : float[k], r/dr, strictly increasing, > 0 (k >= 1).
    values : float[m, k] in [0, 1], p at (fill[i], r[j]).
    label : free text (e.g. the law's name), kept in ``ShellRun.params``.

    Lookup (:meth:`per_cell`, :meth:`at`, the compiled :func:`continuum._shell_kernels.p_lookup`):
    each cell's row is interpolated linearly in r at the cell's radius (clamped to the r range;
    exact when ``r`` holds the model's radii), then p is a four-point cubic in fill limited to the
    bracketing values (monotone tables stay monotone); the ``particles`` variant uses that lookup
    precomputed at every integer occupancy (:meth:`per_count`). Tabulating the paper's law on 257 x (the
    shells' radii) reproduces its closed form to < 1e-6 (tests/test_shell_ptable.py).
    """

    fill: np.ndarray
    r: np.ndarray
    values: np.ndarray
    label: str = "table"

    def __post_init__(self):
        fill = np.asarray(self.fill, float)
        r = np.atleast_1d(np.asarray(self.r, float))
        v = np.asarray(self.values, float)
        if fill.ndim != 1 or fill.size < 2 or fill[0] != 0.0 or fill[-1] != 1.0 or not np.allclose(
                np.diff(fill), 1.0 / (fill.size - 1), rtol=1e-9, atol=1e-12):
            raise ValueError("p_table.fill: expected a uniform grid from 0 to 1 with >= 2 points "
                             "(numpy.linspace(0, 1, m))")
        if r.ndim != 1 or r.size < 1 or not np.all(np.isfinite(r)) or np.any(r <= 0) or np.any(np.diff(r) <= 0):
            raise ValueError("p_table.r: expected strictly increasing finite radii r/dr > 0")
        if v.shape != (fill.size, r.size) or not np.all(np.isfinite(v)) or np.any(v < 0) or np.any(v > 1):
            raise ValueError(f"p_table.values: expected shape {(fill.size, r.size)} with values in [0, 1], "
                             f"got shape {v.shape}")
        object.__setattr__(self, "fill", fill)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "values", v)

    def per_cell(self, radius: np.ndarray) -> np.ndarray:
        """float32[len(radius), m + 2]: p along the fill grid at each radius (linear in r, clamped),
        padded with one linearly extrapolated value at each end (the kernel's cubic in fill)."""
        rad = np.asarray(radius, float)
        if self.r.size == 1:
            rows = np.repeat(self.values[:, :1].T, rad.size, axis=0)
        else:
            j = np.clip(np.searchsorted(self.r, rad, side="right") - 1, 0, self.r.size - 2)
            w = np.clip((rad - self.r[j]) / (self.r[j + 1] - self.r[j]), 0.0, 1.0)
            rows = (self.values[:, j] * (1.0 - w) + self.values[:, j + 1] * w).T
        # one linearly extrapolated value at each end for the kernel's 4-point cubic
        if rows.shape[1] >= 2:
            first = 2 * rows[:, :1] - rows[:, 1:2]
            last = 2 * rows[:, -1:] - rows[:, -2:-1]
        else:
            first = last = rows
        # float32: half the cache footprint in the kernel; rounding 6e-8 << the cubic's 4e-7
        return np.ascontiguousarray(np.hstack([first, rows, last]), dtype=np.float32)

    def per_count(self, radius: np.ndarray, capacity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``particles`` variant's table: p at every occupancy n = 0..C_j of every cell (the
        lookup :meth:`at` at n/C_j, rounded to float32), flat with offsets: (float32[sum(C+1)],
        int64[cells]); p of cell j at n is ``flat[off[j] + n]``."""
        cap = np.asarray(capacity, np.int64)
        off = np.concatenate(([0], np.cumsum(cap + 1)[:-1])).astype(np.int64)
        cell = np.repeat(np.arange(cap.size), cap + 1)
        n = np.arange(int((cap + 1).sum())) - off[cell]
        rows = self.per_cell(radius)
        flat = _k.p_lookup_array(rows, cell.astype(np.int64), n / cap[cell].astype(float))
        return np.ascontiguousarray(flat, dtype=np.float32), off  # float32: half the cache, rounding 6e-8

    def at(self, rho_over_rho_max, r_over_dr) -> np.ndarray:
        """p looked up as the kernel does (numpy; broadcasting)."""
        fill, rr = np.broadcast_arrays(np.asarray(rho_over_rho_max, float), np.asarray(r_over_dr, float))
        ur, inv = np.unique(rr.ravel(), return_inverse=True)
        rows = self.per_cell(ur)
        out = _k.p_lookup_array(rows, inv.astype(np.int64), np.ascontiguousarray(fill.ravel()))
        return out.reshape(fill.shape)

    def summary(self) -> dict:
        return {"label": self.label, "n_fill": int(self.fill.size), "r_min": float(self.r[0]),
                "r_max": float(self.r[-1]), "n_r": int(self.r.size)}


def _table_defaults(r0, n_shells, burn_in, q_in, f, inflow, p_table: PTable):
    """Default depth and burn-in with a tabulated law: the rules of :func:`open_system_n_shells` and
    :func:`default_burn_in` with the jam-limit p(rho_max, r) and X = p/(1-p) from the table."""
    r0 = _check_number("r0_over_dr", r0, 0.0, R0_MAX, lo_open=True)
    base = max(30, int(math.ceil(2 * r0)))
    qq = min(q_in, exit_fraction(r0) * math.pi * r0 ** 2 / 2.0) if isinstance(q_in, (int, float)) else q_in
    n = np.arange(1, N_SHELLS_OPEN_MAX + 1)
    R = r0 + n - 1.0
    p_jam = p_table.at(np.ones(R.size), R)
    open_n = None
    if inflow and qq > 0:
        leak = p_jam * f * math.pi * np.maximum(R - 1.0, 0.0)
        hit = np.flatnonzero(leak >= qq)
        open_n = max(base, int(n[hit[0]])) if hit.size else max(base, N_SHELLS_OPEN_MAX)
    if n_shells is None:
        n_shells = open_n if open_n is not None else base
    if burn_in is None and isinstance(n_shells, (int, np.integer)):
        if open_n is not None and n_shells >= open_n:
            burn_in = int(2 * n_shells + OPEN_SYSTEM_BURN_IN)
        else:
            pl = float(p_table.at(1.0, r0 + n_shells - 1.0))
            v_gap = max(pl / (1.0 - pl) if pl < 1.0 else 1.0, 1e-3)
            burn_in = int(2 * n_shells + math.ceil(n_shells / v_gap))
    return n_shells, burn_in


def inlet_leak(r_last: float | np.ndarray, *, f: float = 1.0, gamma: float = 0.4,
               epsilon: float = 0.01) -> np.ndarray:
    """Mean outflow of a packed jam in the outermost shell, p(rho_max, R) A(R - dr) (particles per dt).

    With ``inflow_rule="free_space"`` a queue that reaches the inlet packs the outermost shell
    (inner radius R) to exactly rho_max, and it can pass at most this many particles per step
    into the (nearly empty) shell below: p(rho_max, R) = X/(1+X) with X = eps (gamma - dr/R),
    A(R - dr) = f pi (R - dr) dr. Linear in R for R >> dr/gamma (~ eps gamma f pi R). Where the
    queue has detached from the exit this is the whole outflow of the system (measured,
    ``tests/test_shell_model.py``); 0 where X <= 0.
    """
    R = np.asarray(r_last, dtype=float)
    x = np.maximum(epsilon * (gamma - 1.0 / R), 0.0)
    out = x / (1.0 + x) * f * math.pi * (R - 1.0)
    return out if out.ndim else float(out)


# Cap of the open-system depth (only reached for eps gamma far below the paper's 0.004).
N_SHELLS_OPEN_MAX = 10_000


def open_system_n_shells(r0_over_dr: float, *, q_in: float = 4.0, f: float = 1.0, gamma: float = 0.4,
                         epsilon: float = 0.01) -> int:
    """Smallest depth whose inlet jam leaks at least the inflow: inlet_leak(r0 + n - 1) >= q_in.

    Every stationary throughput is at most min(Q_in, 2 r0 rho_max v0) (the inflow, and the exit's
    capacity in eq. ``eleven``; the smaller is used), so at this depth a jam packed against the
    inlet can never be the bottleneck: the queue behind the exit behaves as in an unbounded
    domain (the open system) and the exit alone sets the outflow statistics. Fig. 2's
    parameters (Q_in = 4, eps = 0.01, gamma = 0.4): R = 324 dr, 320 shells at r0 = 5 dr. The
    convergence study (``comparison.studies.shell.depth_convergence``) checks it against deeper
    systems for every r0 of Fig. 2b/c. At least max(30, 2 r0/dr); ``N_SHELLS_OPEN_MAX`` if the
    leak never reaches q_in below that (eps gamma ~ 0), where no depth makes the inlet open.
    """
    base = max(30, int(math.ceil(2 * r0_over_dr)))
    # the exit passes at most exit_fraction * A0 rho_max per step (2 r0 rho_max v0, eq. eleven)
    q_in = min(q_in, exit_fraction(r0_over_dr) * math.pi * r0_over_dr ** 2 / 2.0)
    if q_in <= 0.0:
        return base
    if inlet_leak(r0_over_dr + N_SHELLS_OPEN_MAX - 1.0, f=f, gamma=gamma, epsilon=epsilon) < q_in:
        return max(base, N_SHELLS_OPEN_MAX)
    lo, hi = 1, N_SHELLS_OPEN_MAX  # leak increasing in n: bisection for the smallest n
    while lo < hi:
        mid = (lo + hi) // 2
        if inlet_leak(r0_over_dr + mid - 1.0, f=f, gamma=gamma, epsilon=epsilon) >= q_in:
            hi = mid
        else:
            lo = mid + 1
    return max(base, lo)


def default_n_shells(r0_over_dr: float, *, q_in: float = 4.0, f: float = 1.0, gamma: float = 0.4,
                     epsilon: float = 0.01, inflow: bool = True) -> int:
    """Default number of shells: the open-system depth :func:`open_system_n_shells` (issue 7).

    The paper does not give the depth of its system. A shallow system is not the paper's
    situation: where the queue detaches from the exit (3.5 <~ r0/dr < r_crit(Q_in)/dr) the jam
    ends up packed against the inlet and the outflow is its leak :func:`inlet_leak`, linear in
    the inlet radius (30 shells: 0.38 instead of the open system's 1.6 at r0 = 5). At the
    open-system depth the statistics no longer depend on depth (measured for every r0 of
    Fig. 2b/c, docs/shell_model.md). Without inflow there is no inlet jam: max(30, 2 r0/dr).
    """
    if not inflow:
        return max(30, int(math.ceil(2 * r0_over_dr)))
    return open_system_n_shells(r0_over_dr, q_in=q_in, f=f, gamma=gamma, epsilon=epsilon)


# Burn-in at the open-system depth: block means of the outflow from an empty start (8 seeds,
# 320 shells, 2000-step blocks) are stationary after ~2000 steps at r0 = 3 and 5 dr and ~6000 at
# 4.5 dr (docs/shell_model.md); 1e4 leaves a margin.
OPEN_SYSTEM_BURN_IN = 10_000


def default_burn_in(n_shells: int, r0_over_dr: float, *, epsilon: float = 0.01, gamma: float = 0.4,
                    q_in: float = 4.0, f: float = 1.0, inflow: bool = True) -> int:
    """Default steps discarded before recording.

    At or beyond the open-system depth (:func:`open_system_n_shells`): 2 n_shells (filling at v0)
    + ``OPEN_SYSTEM_BURN_IN``; the queue grows from the exit and the exit statistics are
    stationary once it is a few thousand steps old (measured).

    Shallower: 2 n_shells + n_shells / v_gap, v_gap = eps (gamma - dr/r) the speed (shells per
    step) at which gaps propagate upstream through a jam (the paper's V-hat at rho_max), taken at
    the outermost shell and floored at 1e-3. There a queue formed at the exit recedes at about
    this speed until it is packed against the inlet, so n_shells / v_gap is the time to the
    stationary (finite-size) state. Measured for n_shells = 30, r0/dr = 3..5: block means of the
    outflow are stationary after ~6000 steps; this rule gives 8160.
    """
    if inflow and n_shells >= open_system_n_shells(r0_over_dr, q_in=q_in, f=f, gamma=gamma, epsilon=epsilon):
        return int(2 * n_shells + OPEN_SYSTEM_BURN_IN)
    r_last = r0_over_dr + n_shells - 1.0
    v_gap = max(epsilon * (gamma - 1.0 / r_last), 1e-3)
    return int(2 * n_shells + math.ceil(n_shells / v_gap))


def default_chunk_steps(n_cells: int, record_transitions: bool = False) -> int:
    """Steps per compiled call: CHUNK_WORK / cells (at least 1), and with ``record_transitions`` at
    most CHUNK_TRANSITION_ROWS / cells, so one chunk takes ~0.04-0.2 s and its buffers stay small."""
    steps = max(1, CHUNK_WORK // max(1, n_cells))
    if record_transitions:
        steps = min(steps, max(1, CHUNK_TRANSITION_ROWS // max(1, n_cells)))
    return int(steps)


def numba_seed(seed: int | np.random.SeedSequence) -> int:
    """The 32-bit integer that seeds numba's generator for one run, derived via SeedSequence."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return int(ss.generate_state(1, np.uint32)[0])


def flowing_runs(outflow: np.ndarray, threshold: float = STOP_THRESHOLD) -> np.ndarray:
    """Sizes (total outflow) of the maximal runs of steps with outflow > ``threshold``.

    A quick summary helper (the avalanche analysis proper is :mod:`comparison.stats.avalanches`). Runs
    touching the first or last recorded step are censored and dropped.
    """
    x = np.asarray(outflow, dtype=float)
    flowing = x > threshold
    if x.size == 0:
        return np.zeros(0)
    edges = np.diff(np.concatenate(([0], flowing.view(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    keep = (starts > 0) & (ends < x.size)
    cs = np.concatenate(([0.0], np.cumsum(x)))
    return (cs[ends] - cs[starts])[keep]


@dataclass
class ShellRun:
    """Result of one run of the shell model.

    outflow : float64[steps], particles leaving the exit per dt, one per recorded step.
    inflow : float64[steps], particles entering the outermost shell per dt.
    occupancy : float64[steps, n_shells+1] (cell 0 = exit half-disc) or None.
    final_occupancy : occupancies after the last step.
    geometry : :func:`shell_geometry` table.
    params : every parameter of the run, resolved (JSON-serialisable).
    balance_max : max over all steps (burn-in included) of |inflow - outflow - change of total|.
    balance_total : the same balance summed over all steps.
    transitions : with ``record_transitions``, the drawn binomials as arrays (t, shell, m, k,
        N_sending, N_receiving); see :meth:`transitions_frame`.
    """

    outflow: np.ndarray
    inflow: np.ndarray
    occupancy: np.ndarray | None
    final_occupancy: np.ndarray
    geometry: pd.DataFrame
    params: dict
    balance_max: float
    balance_total: float
    total_in: float
    total_out: float
    initial_total: float
    transitions: tuple | None = None

    @property
    def mean_outflow(self) -> float:
        """Mean particles per step leaving through the exit."""
        return float(self.outflow.mean()) if self.outflow.size else math.nan

    @property
    def flowed(self) -> bool:
        """Whether anything left: at least half a particle in the whole record (else "no outflow")."""
        return bool(self.outflow.sum() >= STOP_THRESHOLD)

    @property
    def relative_std(self) -> float:
        """std/mean of the outflow (Fig. 2b); NaN for no outflow (:attr:`flowed` False), where the
        ratio of the draining half-disc's geometric tail (eq. ``eleven``) would be meaningless."""
        m = self.mean_outflow
        return float(self.outflow.std() / m) if self.flowed and m > 0 else math.nan

    def stopped_fraction(self, threshold: float = STOP_THRESHOLD) -> float:
        """Fraction of recorded steps with stopped outflow, outflow <= threshold (Fig. 2c)."""
        return float(np.mean(self.outflow <= threshold)) if self.outflow.size else math.nan

    def transitions_frame(self) -> pd.DataFrame:
        """The binomial observations of the run, columns :data:`TRANSITION_COLUMNS`.

        One row per recorded step and interface j >= 1 (sending shell j, receiving cell j-1) at
        which a binomial was drawn: ``t`` the step (number of steps done before it, counted from
        the start of the burn-in, so the state the draw used is the occupancy at ``t``), ``dt`` = 1,
        ``shell`` = j, ``r`` = r_j/dr (inner radius), ``area`` = A_j, ``n`` = trials m, ``moved`` =
        successes k, ``density`` = N_j/A_j (rho/rho_max), ``n_inner`` = N_{j-1},
        ``density_inner`` = N_{j-1}/A_{j-1} (j = 1: the exit half-disc).

        ``paper`` variant: k ~ Binomial(m, p(rho_j, r_j)), m = max(1, round(N_j)) (or the
        stochastic rounding), so moved/n estimates p_unobstructed; the particles that actually
        move are q_{j-1} min(N_j, A_{j-1}) k/m. ``particles`` variant: k ~ Binomial(m, p q_{j-1})
        with m = min(N_j, C_{j-1}) candidates and q_{j-1} = 1 - N_{j-1}/C_{j-1} (k clipped to the free
        slots afterwards), so moved/n estimates p times the receiving free fraction.

        Rows exist only where a draw happened: not where the sending cell is empty or the
        receiving cell full (no flux, nothing to observe), not where the success probability is
        0 (X <= 0: a full shell with r < dr/gamma, the clogged exit interface, where k = 0 is
        certain) or 1 (rho -> 0: k = m is certain), and not in burn-in steps.
        """
        if self.transitions is None:
            raise ValueError("record_transitions: the run did not record transitions; rerun with "
                             "record_transitions=True")
        t, shell, m, k, nj, ni = self.transitions
        area = self.geometry["area"].to_numpy()
        r = self.geometry["r"].to_numpy()
        return pd.DataFrame({
            "t": t.astype(float), "dt": np.ones(t.size), "shell": shell, "r": r[shell], "area": area[shell],
            "n": m, "moved": k, "density": nj / area[shell], "n_inner": ni, "density_inner": ni / area[shell - 1],
        }, columns=list(TRANSITION_COLUMNS))

    def occupancy_frame(self) -> pd.DataFrame:
        """Occupancies as a long table with :data:`comparison.columns.SHELL_OCCUPANCY_COLUMNS`.

        ``t`` is the number of steps done (dt = 1), counted from the start of the burn-in: the
        occupancy after recorded step i (the step whose outflow is ``outflow[i]``) has
        t = burn_in + i + 1.
        """
        if self.occupancy is None:
            raise ValueError("record_occupancy: the run did not record occupancies; rerun with record_occupancy=True")
        steps, ncell = self.occupancy.shape
        burn = self.params["burn_in"]
        g = self.geometry
        return pd.DataFrame({
            "t": np.repeat(np.arange(burn + 1, burn + steps + 1, dtype=float), ncell),
            "shell": np.tile(g["shell"].to_numpy(), steps),
            "r": np.tile(g["r"].to_numpy(), steps),
            "n": self.occupancy.ravel(),
            "area": np.tile(g["area"].to_numpy(), steps),
        })


def _resolve(r0_over_dr, steps, variant, beta, gamma, epsilon, q_in, n_shells, burn_in, f, p_shell,
             binomial_n, inflow_rule, initial, coordination_noise, inflow, record_occupancy,
             record_transitions=False) -> dict:
    """Validate every argument before any work; returns the resolved parameter dict."""
    r0 = _check_number("r0_over_dr", r0_over_dr, 0.0, R0_MAX, lo_open=True)
    steps = _check_number("steps", steps, 1, STEPS_MAX, integer=True)
    variant = _check_choice("variant", variant, VARIANTS)
    beta = _check_number("beta", beta, 0.0, 100.0)
    gamma = _check_number("gamma", gamma, 0.0, 1.0e6)
    epsilon = _check_number("epsilon", epsilon, 0.0, 1.0e6)
    q_in = _check_number("q_in", q_in, 0.0, 1.0e12)
    f = _check_number("f", f, 0.0, 1.0, lo_open=True)
    p_shell = _check_choice("p_shell", p_shell, P_SHELLS)
    binomial_n = _check_choice("binomial_n", binomial_n, BINOMIAL_N)
    inflow_rule = _check_choice("inflow_rule", inflow_rule, INFLOW_RULES)
    initial = _check_choice("initial", initial, INITIAL)
    coordination_noise = _check_bool("coordination_noise", coordination_noise)
    inflow = _check_bool("inflow", inflow)
    record_occupancy = _check_bool("record_occupancy", record_occupancy)
    record_transitions = _check_bool("record_transitions", record_transitions)
    if n_shells is None:
        n_shells = default_n_shells(r0, q_in=q_in, f=f, gamma=gamma, epsilon=epsilon, inflow=inflow)
    n_shells = _check_number("n_shells", n_shells, 1, N_SHELLS_MAX, integer=True)
    if burn_in is None:
        burn_in = default_burn_in(n_shells, r0, epsilon=epsilon, gamma=gamma, q_in=q_in, f=f, inflow=inflow)
    burn_in = _check_number("burn_in", burn_in, 0, STEPS_MAX, integer=True)
    if variant == "particles" and not coordination_noise:
        raise ValueError("coordination_noise: False (the deterministic limit xi = 1) needs variant='paper'; "
                         "the 'particles' variant is stochastic by construction")
    if record_occupancy and steps * (n_shells + 1) > 5e8:
        raise ValueError(f"record_occupancy: steps * (n_shells + 1) = {steps * (n_shells + 1):.3g} values; "
                         "allowed: at most 5e8 (4 GB); record fewer steps")
    if record_transitions and steps * n_shells > 2e8:
        raise ValueError(f"record_transitions: up to steps * n_shells = {steps * n_shells:.3g} rows; "
                         "allowed: at most 2e8 (~10 GB); record fewer steps")
    return dict(r0_over_dr=r0, steps=steps, variant=variant, beta=beta, gamma=gamma, epsilon=epsilon,
                q_in=q_in, n_shells=n_shells, burn_in=burn_in, f=f, p_shell=p_shell, binomial_n=binomial_n,
                inflow_rule=inflow_rule, initial=initial, coordination_noise=coordination_noise,
                inflow=inflow, record_occupancy=record_occupancy, record_transitions=record_transitions)


def run(*, r0_over_dr: float, steps: int, seed: int | np.random.SeedSequence, variant: str = "paper",
        beta: float = 3.0, gamma: float = 0.4, epsilon: float = 0.01, q_in: float = 4.0,
        n_shells: int | None = None, burn_in: int | None = None, f: float = 1.0,
        p_shell: str = "sending", binomial_n: str = "round", inflow_rule: str = "free_space",
        initial: str = "empty", coordination_noise: bool = True, inflow: bool = True,
        record_occupancy: bool = False, initial_occupancy: np.ndarray | None = None,
        record_transitions: bool = False, chunk_steps: int | None = None, progress=None,
        p_table: PTable | None = None) -> ShellRun:
    """Run the stochastic shell model (eqs. ``min``, ``eleven``) for ``burn_in + steps`` steps.

    Parameters (shell units dr = dt = v0 = rho_max = 1; paper defaults for Fig. 2)
    ----------
    r0_over_dr : exit half-width r0/dr, in (0, 1e4].
    steps : recorded steps (after the burn-in), >= 1.
    seed : int >= 0 or a ``numpy.random.SeedSequence`` (e.g. a spawned ensemble member).
    variant : ``"paper"`` (continuous occupancies, eq. ``min`` literally) or ``"particles"``
        (integer occupancies, each candidate moves with probability p * free fraction).
    beta, gamma, epsilon : the fit parameters of p(rho, r) (paper: 3, 2/5, 0.01).
    q_in : inflow Q_in dt, particles per step into the outermost shell (paper: 4).
    n_shells : number of shells besides the exit half-disc; default :func:`default_n_shells`.
    burn_in : steps run before recording; default :func:`default_burn_in`.
    f : opening-angle factor of A(r) = f pi r dr, in (0, 1].
    p_shell : whose density and radius enter p, ``"sending"`` (default) or ``"receiving"``.
    binomial_n : N of the binomial, ``"round"`` = max(1, round(N_sending)) or ``"stochastic"``.
    inflow_rule : ``"free_space"`` (min(Q_in dt, free space)) or ``"eq_min"`` (q(r_last) min(Q_in dt, A)).
    initial : ``"jammed"`` (every cell full: the queue has formed) or ``"empty"``.
    coordination_noise : effect; False is the deterministic limit xi = 1 (no draws; ``paper`` only).
    inflow : effect; False means no inflow at all (a draining queue).
    record_occupancy : keep the occupancy of every cell after every recorded step.
    initial_occupancy : optional float[n_shells+1] start state (overrides ``initial``); must lie in
        [0, capacity] (integer-valued for ``particles``).
    record_transitions : keep one binomial observation per drawn interface and recorded step
        (:meth:`ShellRun.transitions_frame`); off has no recording code in the compiled loop.
    chunk_steps : steps per compiled call (default :func:`default_chunk_steps`, ~0.04-0.2 s); the
        result does not depend on it (bit-identical), only how often ``progress`` is called and
        how soon Ctrl-C (KeyboardInterrupt, raised between chunks) stops the run.
    progress : optional ``progress(fraction, message)`` called after every chunk.
    p_table : optional :class:`PTable`, any escape law tabulated on (rho/rho_max, r/dr); p is then
        looked up in the compiled kernel (``*_tab`` kernels) instead of the closed form, and
        ``beta, gamma, epsilon`` are not used for p; the default depth and burn-in use the table's
        jam limit p(rho_max, r) (:func:`_table_defaults`). Needs coordination noise.
    """
    if p_table is not None:
        if not isinstance(p_table, PTable):
            raise ValueError(f"p_table: expected a continuum.shell_model.PTable, got {type(p_table).__name__}")
        if coordination_noise is False:
            raise ValueError("p_table: the deterministic limit (coordination_noise=False) does not use p; "
                             "give p_table only with coordination noise")
        n_shells, burn_in = _table_defaults(r0_over_dr, n_shells, burn_in, q_in, f, inflow, p_table)
    prm = _resolve(r0_over_dr, steps, variant, beta, gamma, epsilon, q_in, n_shells, burn_in, f, p_shell,
                   binomial_n, inflow_rule, initial, coordination_noise, inflow, record_occupancy,
                   record_transitions)
    if chunk_steps is not None:
        chunk_steps = _check_number("chunk_steps", chunk_steps, 1, STEPS_MAX, integer=True)
    if not isinstance(seed, np.random.SeedSequence):
        seed = _check_number("seed", seed, 0, 2**63 - 1, integer=True)
        prm["seed"] = seed
    else:
        prm["seed"] = {"entropy": str(seed.entropy), "spawn_key": list(seed.spawn_key)}
    nseed = numba_seed(seed)
    geo = shell_geometry(prm["r0_over_dr"], prm["n_shells"], prm["f"])
    ncell = prm["n_shells"] + 1
    particles = prm["variant"] == "particles"
    cap = geo["capacity"].to_numpy() if particles else geo["area"].to_numpy()
    if initial_occupancy is not None:
        x0 = np.asarray(initial_occupancy, dtype=float)
        if x0.shape != (ncell,) or not np.all(np.isfinite(x0)) or np.any(x0 < 0) or np.any(x0 > cap * (1 + 1e-12)):
            raise ValueError(f"initial_occupancy: expected {ncell} finite values in [0, capacity] "
                             f"(capacity per cell from shell_geometry), got shape {x0.shape}")
        if particles and not np.all(x0 == np.round(x0)):
            raise ValueError("initial_occupancy: the 'particles' variant needs integer occupancies")
        prm["initial"] = "given"
    else:
        x0 = cap.astype(float) if prm["initial"] == "jammed" else np.zeros(ncell)

    radius = geo["r"].to_numpy()
    limit = prm["epsilon"] * (prm["gamma"] - 1.0 / radius)
    tab = None
    if p_table is not None:
        if particles:
            tab, tab_off = p_table.per_count(radius, geo["capacity"].to_numpy())
        else:
            tab = p_table.per_cell(radius)
        prm["p_table"] = p_table.summary()
    efrac = exit_fraction(prm["r0_over_dr"])
    nsteps = prm["steps"]
    burn = prm["burn_in"]
    outflow = np.zeros(nsteps)
    inflow_arr = np.zeros(nsteps)
    occ = np.zeros((nsteps, ncell)) if prm["record_occupancy"] else np.zeros((1, ncell))
    rule = _k.INFLOW_FREE_SPACE if prm["inflow_rule"] == "free_space" else _k.INFLOW_EQ_MIN
    which = _k.P_SENDING if prm["p_shell"] == "sending" else _k.P_RECEIVING
    noise = prm["coordination_noise"]
    rec_tr = prm["record_transitions"] and noise
    total_steps = burn + nsteps
    chunk = default_chunk_steps(ncell, prm["record_transitions"]) if chunk_steps is None else chunk_steps
    # carried across chunks: total, max |balance|, and the Kahan pairs of balance, in, out
    state = np.zeros(_k.STATE_SIZE)
    state[_k.S_TOTAL] = float(x0.sum())
    if particles:
        count = np.round(x0).astype(np.int64)
        capi = cap.astype(np.int64)
    else:
        count = x0.copy()
        area = geo["area"].to_numpy()
    if noise:
        # numba's generator is per thread and persists between calls: seeded once, here, on the
        # thread that runs every chunk of this run
        _k.seed_numba(nseed)
    tr_parts: list[tuple[np.ndarray, ...]] = []
    if rec_tr:
        cap_rows = chunk * max(ncell - 1, 1)
        bufs = (np.zeros(cap_rows, np.int64), np.zeros(cap_rows, np.int64), np.zeros(cap_rows, np.int64),
                np.zeros(cap_rows, np.int64), np.zeros(cap_rows), np.zeros(cap_rows))
    t0 = 0
    while t0 < total_steps:
        t1 = min(total_steps, t0 + chunk)
        if tab is not None and particles:
            if rec_tr:
                nt = _k.run_particles_tab_tr(count, capi, radius, tab, tab_off, efrac, prm["q_in"], prm["inflow"], rule, which,
                                             t0, t1, burn, outflow, inflow_arr, occ, prm["record_occupancy"], state,
                                             *bufs)
            else:
                _k.run_particles_tab(count, capi, radius, tab, tab_off, efrac, prm["q_in"], prm["inflow"], rule, which, t0, t1,
                                     burn, outflow, inflow_arr, occ, prm["record_occupancy"], state)
        elif tab is not None:
            if rec_tr:
                nt = _k.run_paper_noise_tab_tr(count, area, radius, tab, efrac, prm["q_in"], prm["inflow"], rule,
                                               which, prm["binomial_n"] == "stochastic", t0, t1, burn, outflow,
                                               inflow_arr, occ, prm["record_occupancy"], state, *bufs)
            else:
                _k.run_paper_noise_tab(count, area, radius, tab, efrac, prm["q_in"], prm["inflow"], rule, which,
                                       prm["binomial_n"] == "stochastic", t0, t1, burn, outflow, inflow_arr, occ,
                                       prm["record_occupancy"], state)
        elif particles:
            if rec_tr:
                nt = _k.run_particles_tr(count, capi, radius, limit, prm["beta"], efrac, prm["q_in"], prm["inflow"],
                                         rule, which, t0, t1, burn, outflow, inflow_arr, occ,
                                         prm["record_occupancy"], state, *bufs)
            else:
                _k.run_particles(count, capi, radius, limit, prm["beta"], efrac, prm["q_in"], prm["inflow"], rule,
                                 which, t0, t1, burn, outflow, inflow_arr, occ, prm["record_occupancy"], state)
        elif noise:
            if rec_tr:
                nt = _k.run_paper_noise_tr(count, area, radius, limit, prm["beta"], efrac, prm["q_in"],
                                           prm["inflow"], rule, which, prm["binomial_n"] == "stochastic", t0, t1,
                                           burn, outflow, inflow_arr, occ, prm["record_occupancy"], state, *bufs)
            else:
                _k.run_paper_noise(count, area, radius, limit, prm["beta"], efrac, prm["q_in"], prm["inflow"],
                                   rule, which, prm["binomial_n"] == "stochastic", t0, t1, burn, outflow,
                                   inflow_arr, occ, prm["record_occupancy"], state)
        else:
            _k.run_paper_xi1(count, area, radius, limit, prm["beta"], efrac, prm["q_in"], prm["inflow"], rule,
                             t0, t1, burn, outflow, inflow_arr, occ, prm["record_occupancy"], state)
        if rec_tr and nt:
            tr_parts.append(tuple(b[:nt].copy() for b in bufs))
        t0 = t1
        if progress is not None:
            progress(t0 / total_steps, f"shell model r0/dr={prm['r0_over_dr']:g}: step {t0} of {total_steps}")
    final = count.astype(float) if particles else count
    transitions = None
    if prm["record_transitions"]:
        if tr_parts:
            transitions = tuple(np.concatenate(c) for c in zip(*tr_parts))
        else:
            transitions = (np.zeros(0, np.int64),) * 4 + (np.zeros(0),) * 2
    return ShellRun(outflow=outflow, inflow=inflow_arr, occupancy=occ if prm["record_occupancy"] else None,
                    final_occupancy=final, geometry=geo, params=prm, balance_max=float(state[_k.S_MAX_BAL]),
                    balance_total=float(state[_k.S_CUM_BAL]), total_in=float(state[_k.S_IN]),
                    total_out=float(state[_k.S_OUT]), initial_total=float(x0.sum()), transitions=transitions)


ENSEMBLE_COLUMNS = ("r0_over_dr", "member", "mean_outflow", "std_outflow", "relative_std", "stopped_fraction",
                    "n_avalanches", "mean_avalanche", "balance_max", "steps")


def member_seed(root: int, r0_over_dr: float, member: int) -> np.random.SeedSequence:
    """Seed of ensemble member ``member`` at ``r0_over_dr``: SeedSequence(root, spawn_key=(round(1000 r0/dr), member)).

    Keyed by the value of r0/dr (to 1e-3) and the member index, so a member's stream does not
    depend on which other members or outlet sizes run, nor in which order.
    """
    return np.random.SeedSequence(root, spawn_key=(int(round(1000 * float(r0_over_dr))), int(member)))


__all__.append("member_seed")


def default_workers() -> int:
    """Worker threads for ensembles: the cores this process may use (``os.sched_getaffinity``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _check_ensemble(r0_over_dr, members, seed, steps, workers, kwargs) -> tuple[list[float], int, int, int]:
    """Validate an ensemble's arguments (all of them, before any work); returns (r0s, members, seed, workers)."""
    r0s = [r0_over_dr] if np.isscalar(r0_over_dr) else list(r0_over_dr)
    if not r0s:
        raise ValueError("r0_over_dr: expected at least one value in (0, 1e4], got an empty sequence")
    members = _check_number("members", members, 1, 1_000_000, integer=True)
    seed = _check_number("seed", seed, 0, 2**63 - 1, integer=True)
    workers = default_workers() if workers is None else _check_number("workers", workers, 1, 1024, integer=True)
    unknown = set(kwargs) - set(_RUN_KEYS)
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: not an argument of continuum.shell_model.run; allowed: "
                         f"{', '.join(_RUN_KEYS)}")
    pt = kwargs.get("p_table")
    if pt is not None and not isinstance(pt, PTable):
        raise ValueError(f"p_table: expected a continuum.shell_model.PTable, got {type(pt).__name__}")
    for r0 in r0s:
        # every outlet with the shared arguments, so a bad combination fails before any run
        if pt is not None:
            continue  # validated by run() (the table's defaults depend on r0)
        _resolve(r0, steps, kwargs.get("variant", "paper"), kwargs.get("beta", 3.0), kwargs.get("gamma", 0.4),
                 kwargs.get("epsilon", 0.01), kwargs.get("q_in", 4.0), kwargs.get("n_shells"), kwargs.get("burn_in"),
                 kwargs.get("f", 1.0), kwargs.get("p_shell", "sending"), kwargs.get("binomial_n", "round"),
                 kwargs.get("inflow_rule", "free_space"), kwargs.get("initial", "empty"),
                 kwargs.get("coordination_noise", True), kwargs.get("inflow", True),
                 kwargs.get("record_occupancy", False), kwargs.get("record_transitions", False))
        if kwargs.get("chunk_steps") is not None:
            _check_number("chunk_steps", kwargs["chunk_steps"], 1, STEPS_MAX, integer=True)
    return [float(r) for r in r0s], members, seed, workers


_RUN_KEYS = ("variant", "beta", "gamma", "epsilon", "q_in", "n_shells", "burn_in", "f", "p_shell", "binomial_n",
             "inflow_rule", "initial", "coordination_noise", "inflow", "record_occupancy", "initial_occupancy",
             "record_transitions", "chunk_steps", "p_table")


def ensemble_runs(*, r0_over_dr: float | Iterable[float], members: int, seed: int, steps: int,
                  workers: int | None = None, progress=None, **kwargs) -> Iterator[tuple[float, int, ShellRun]]:
    """Run ``members`` seeds at each r0/dr on ``workers`` threads; yields ``(r0_over_dr, member, ShellRun)``
    in the order r0 (as given), then member.

    Member i at r0/dr uses :func:`member_seed` ``(seed, r0/dr, i)``. The compiled kernels release the
    GIL and numba's generator is per thread, seeded at the start of each kernel call, so a member's
    result is bit-identical to ``run(seed=member_seed(seed, r0, i), ...)`` for any ``workers`` (tested).
    ``workers`` defaults to :func:`default_workers`; 1 runs in the calling thread. Every argument is
    validated before the first run.
    """
    r0s, members, seed, workers = _check_ensemble(r0_over_dr, members, seed, steps, workers, kwargs)
    return _ensemble_iter(r0s, members, seed, steps, workers, progress, kwargs)


class _Cancelled(Exception):
    """Raised inside a worker's run when the ensemble was abandoned (Ctrl-C or the consumer stopped)."""


def _ensemble_iter(r0s, members, seed, steps, workers, progress, kwargs):
    """The generator of :func:`ensemble_runs` (separate, so validation happens at the call)."""
    tasks = [(r0, i) for r0 in r0s for i in range(members)]
    total = len(tasks)

    cancel = threading.Event()

    def between_chunks(fraction, message):
        # worker threads cannot receive KeyboardInterrupt; the main thread sets ``cancel`` and
        # every running member stops at its next chunk boundary
        if cancel.is_set():
            raise _Cancelled

    def one(task):
        r0, i = task
        return r0, i, run(r0_over_dr=r0, steps=steps, seed=member_seed(seed, r0, i), progress=between_chunks,
                          **kwargs)

    if workers == 1 or total == 1:
        results: Iterable = map(one, tasks)
        pool = None
    else:
        pool = ThreadPoolExecutor(max_workers=min(workers, total), thread_name_prefix="shell-ensemble")
        results = pool.map(one, tasks)
    try:
        for c, (r0, i, res) in enumerate(results):
            if progress is not None:
                progress((c + 1) / total, f"shell ensemble r0/dr={r0:g} member {i}")
            yield r0, i, res
    finally:
        if pool is not None:
            cancel.set()
            pool.shutdown(wait=True, cancel_futures=True)


def run_ensemble(*, r0_over_dr: float | Iterable[float], members: int, seed: int, steps: int,
                 progress=None, threshold: float = STOP_THRESHOLD, workers: int | None = None,
                 **kwargs) -> pd.DataFrame:
    """Run ``members`` seeds at each r0/dr; one row per run (columns :data:`ENSEMBLE_COLUMNS`).

    Member i at r0/dr uses :func:`member_seed` ``(seed, r0/dr, i)``; ``kwargs`` go to :func:`run`
    (same for every member); ``workers`` threads share the runs (:func:`ensemble_runs`; results do
    not depend on it). Columns: ``mean_outflow`` and ``std_outflow`` (particles per dt),
    ``relative_std`` (std/mean, NaN if no outflow), ``stopped_fraction`` (outflow <= threshold),
    ``n_avalanches`` and ``mean_avalanche`` (uncensored flowing runs, :func:`flowing_runs`),
    ``balance_max`` (max per-step particle balance), ``steps``.
    """
    _check_number("threshold", threshold, 0.0, 1e12)
    kwargs.pop("record_occupancy", None)
    rows = []
    for r0, i, res in ensemble_runs(r0_over_dr=r0_over_dr, members=members, seed=seed, steps=steps,
                                    workers=workers, progress=progress, **kwargs):
        sizes = flowing_runs(res.outflow, threshold)
        rows.append((r0, i, res.mean_outflow, float(res.outflow.std()), res.relative_std,
                     res.stopped_fraction(threshold), int(sizes.size),
                     float(sizes.mean()) if sizes.size else math.nan, res.balance_max, res.params["steps"]))
    return pd.DataFrame(rows, columns=list(ENSEMBLE_COLUMNS))


__all__ += ["ensemble_runs", "default_workers"]


# ---------------------------------------------------------------------------------------------
# the shell model on a record's own cells (issue 23)
# ---------------------------------------------------------------------------------------------

@dataclass
class CellsRun:
    """Result of :func:`run_cells` (one recorded step = the record's sampling interval dt).

    outflow : int64[steps], particles leaving cell 0 per recorded step (summed over its substeps).
    delivered : int64[steps], arrivals put into the outermost cell per recorded step.
    occupancy : int64[steps, n_cells] (after each recorded step) or None.
    backlog : arrivals still waiting at the end (the outermost cell was full).
    transitions : with ``record_transitions``, int64[steps, n_cells] arrays (n, moved, n_inner) of the
        record's kind (:meth:`transitions_frame`).
    params : the resolved arguments (JSON-serialisable); balance_max : max |balance| over substeps.
    """

    outflow: np.ndarray
    delivered: np.ndarray
    occupancy: np.ndarray | None
    final_occupancy: np.ndarray
    backlog: int
    capacity: np.ndarray
    params: dict
    balance_max: float
    transitions: tuple | None = None

    def transitions_frame(self, *, radius=None, area=None) -> pd.DataFrame:
        """The recorded steps as a transitions table (columns :data:`TRANSITION_COLUMNS`; ``t`` = recorded
        step, ``dt`` = 1), one row per step and cell j >= 0 with n >= 1: ``n`` particles in cell j at the
        step's start, ``moved`` of them in a lower cell (or out) at its end, ``n_inner`` in cell j - 1 at
        the start. ``radius``/``area`` per cell (default: index and capacity), densities n / area."""
        if self.transitions is None:
            raise ValueError("record_transitions: the run did not record transitions; rerun with record_transitions=True")
        tn, tm, ti = self.transitions
        steps, nc = tn.shape
        rad = np.arange(nc, dtype=float) if radius is None else np.asarray(radius, float)
        ar = self.capacity.astype(float) if area is None else np.asarray(area, float)
        ar_in = np.concatenate(([np.inf], ar[:-1]))
        df = pd.DataFrame({"t": np.repeat(np.arange(steps, dtype=float), nc), "dt": 1.0,
                           "shell": np.tile(np.arange(nc), steps), "r": np.tile(rad, steps), "area": np.tile(ar, steps),
                           "n": tn.ravel(), "moved": tm.ravel(), "density": tn.ravel() / np.tile(ar, steps),
                           "n_inner": ti.ravel(), "density_inner": ti.ravel() / np.tile(ar_in, steps)},
                          columns=list(TRANSITION_COLUMNS))
        return df[df["n"] >= 1].reset_index(drop=True)


def run_cells(*, capacity, p_table, exit_fraction_per_substep: float, substeps: float, steps: int,
              seed: int | np.random.SeedSequence, initial_occupancy=None, arrivals=None,
              record_occupancy: bool = True, record_transitions: bool = False, chunk_steps: int | None = None,
              progress=None) -> CellsRun:
    """The shell model (eq. ``min``, ``particles`` variant) on given cells, ``substeps`` substeps per
    recorded step, the exit cell emptied at a given rate, arrivals over time (issue 23).

    Unlike :func:`run`, whose cells are the paper's half-annuli in shell units and whose step is the
    recorded step, this runs a record's own cells: ``capacity`` int[n_cells] (cell 0 the exit cell; a
    record's measured capacities rho_max x area), ``p_table`` a sequence of arrays, one per cell, p at
    occupancy N = 0..capacity[j] (any law; cell 0's is not used). One recorded step (the record's
    sampling interval dt) holds ``substeps`` = lam >= 1 substeps on average (floor(lam), plus one with
    probability frac(lam)): the model's free speed is v0 = lam dr / dt, and lam = 1 is the paper's
    dt = dr / v0. ``exit_fraction_per_substep`` in [0, 1]: each particle in cell 0 leaves per substep
    with this probability (eq. ``eleven`` at a physical exit rate: 2 r0 v_exit (dt / lam) / A0).
    ``arrivals`` int[steps] (default none): particles reaching the outermost cell in each recorded step
    (a record's measured inflow through its outermost shell), spread over the step's substeps; what
    does not fit waits (:attr:`CellsRun.backlog`). ``initial_occupancy`` int[n_cells] in
    [0, capacity] (default empty). ``record_transitions``: the record-like transitions of every
    recorded step (:meth:`CellsRun.transitions_frame`).
    """
    cap = np.asarray(capacity)
    if cap.ndim != 1 or cap.size < 2 or not np.issubdtype(cap.dtype, np.number) or not np.all(np.isfinite(cap)) \
            or np.any(cap != np.round(cap)) or np.any(cap < 1):
        raise ValueError(f"capacity: expected >= 2 integers >= 1 (one per cell, cell 0 the exit cell), got {cap!r}")
    cap = cap.astype(np.int64)
    nc = cap.size
    if len(p_table) != nc:
        raise ValueError(f"p_table: {len(p_table)} arrays; expected one per cell ({nc})")
    tabs = []
    for j, (tj, cj) in enumerate(zip(p_table, cap)):
        tj = np.asarray(tj, float)
        if tj.shape != (cj + 1,) or not np.all(np.isfinite(tj)) or np.any(tj < 0) or np.any(tj > 1):
            what = f"shape {tj.shape}" if tj.shape != (cj + 1,) else \
                f"{int((~np.isfinite(tj)).sum())} not finite, range [{np.nanmin(tj) if np.isfinite(tj).any() else np.nan:.3g}, " \
                f"{np.nanmax(tj) if np.isfinite(tj).any() else np.nan:.3g}]"
            raise ValueError(f"p_table[{j}]: expected {cj + 1} probabilities in [0, 1] (occupancy 0..capacity), "
                             f"got {what}")
        tabs.append(tj)
    tab = np.concatenate(tabs)
    tab_off = np.concatenate(([0], np.cumsum(cap + 1)[:-1])).astype(np.int64)
    ef = _check_number("exit_fraction_per_substep", exit_fraction_per_substep, 0.0, 1.0)
    lam = _check_number("substeps", substeps, 1.0, 1.0e4)
    steps = _check_number("steps", steps, 1, STEPS_MAX, integer=True)
    record_occupancy = _check_bool("record_occupancy", record_occupancy)
    record_transitions = _check_bool("record_transitions", record_transitions)
    if initial_occupancy is None:
        x0 = np.zeros(nc, np.int64)
    else:
        x0 = np.asarray(initial_occupancy, float)
        if x0.shape != (nc,) or not np.all(np.isfinite(x0)) or np.any(x0 != np.round(x0)) or np.any(x0 < 0) \
                or np.any(x0 > cap):
            raise ValueError(f"initial_occupancy: expected {nc} integers in [0, capacity], got {x0!r}")
        x0 = x0.astype(np.int64)
    if arrivals is None:
        arr = np.zeros(steps, np.int64)
    else:
        arr = np.asarray(arrivals, float)
        if arr.shape != (steps,) or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)) or np.any(arr < 0):
            raise ValueError(f"arrivals: expected {steps} integers >= 0 (one per recorded step), got shape {arr.shape}")
        arr = arr.astype(np.int64)
    if record_occupancy and steps * nc > 5e8:
        raise ValueError(f"record_occupancy: steps * cells = {steps * nc:.3g} values; allowed: at most 5e8")
    if chunk_steps is None:
        chunk_steps = max(1, int(CHUNK_WORK // max(1.0, nc * lam)))
    chunk_steps = _check_number("chunk_steps", chunk_steps, 1, STEPS_MAX, integer=True)
    if isinstance(seed, np.random.SeedSequence):
        seed_rec = {"entropy": str(seed.entropy), "spawn_key": list(seed.spawn_key)}
    else:
        seed = _check_number("seed", seed, 0, 2**63 - 1, integer=True)
        seed_rec = seed
    _k.seed_numba(numba_seed(seed))
    count = x0.copy()
    outflow = np.zeros(steps, np.int64)
    delivered = np.zeros(steps, np.int64)
    occ = np.zeros((steps, nc), np.int64) if record_occupancy else np.zeros((1, nc), np.int64)
    shp = (steps, nc) if record_transitions else (1, nc)
    tr = (np.zeros(shp, np.int64), np.zeros(shp, np.int64), np.zeros(shp, np.int64))
    state = np.zeros(_k.CELLS_STATE_SIZE)
    state[_k.C_TOTAL] = float(count.sum())
    t0 = 0
    while t0 < steps:
        t1 = min(steps, t0 + chunk_steps)
        _k.run_cells(count, cap, tab, tab_off, ef, lam, arr, t0, t1, outflow, delivered, occ, record_occupancy,
                     state, record_transitions, *tr)
        t0 = t1
        if progress is not None:
            progress(t0 / steps, f"shell model on {nc} cells: step {t0} of {steps}")
    prm = dict(n_cells=int(nc), substeps=lam, exit_fraction_per_substep=ef, steps=steps, seed=seed_rec,
               arrivals=int(arr.sum()), initial_total=int(x0.sum()))
    return CellsRun(outflow=outflow, delivered=delivered, occupancy=occ if record_occupancy else None,
                    final_occupancy=count.copy(), backlog=int(state[_k.C_DUE]), capacity=cap, params=prm,
                    balance_max=float(state[_k.C_MAX_BAL]), transitions=tr if record_transitions else None)
