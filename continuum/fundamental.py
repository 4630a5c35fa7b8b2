"""Velocity-density relations V(rho), their flux q(rho) = rho V(rho), demand and supply.

Sign convention: ``V`` is the *speed towards the exit* (>= 0). The paper's radial velocity is
v = -V (eq. ``velocity``: v = -v0 (1 - rho/rho_max) <= 0).

Three kinds:

- :func:`greenshields` -- the paper's eq. ``velocity``; the kernels use a closed-form path.
- :func:`weidmann` -- the pedestrian fundamental diagram in Kladek form,
  V = v0 (1 - exp(-gamma (1/rho - 1/rho_max))) (Weidmann 1993; v0 = 1.34 m/s,
  gamma = 1.913 m^-2, rho_max = 5.4 m^-2; values as quoted in the pedestrian literature).
- :func:`from_callable` -- any user V(rho), validated (finite, V >= 0, V(rho_max) = 0, flux
  unimodal).

Non-Greenshields relations are tabulated for the compiled kernels: q on a uniform grid of each
branch ([0, rho_c] and [rho_c, rho_max], ``n_table`` nodes each) with linear interpolation. This
keeps demand non-decreasing and supply non-increasing (so the Godunov flux stays monotone) and is
exact at rho = 0, rho_c, rho_max; the interpolation error is <= max|q''| h^2 / 8 (h = branch
length / (n_table - 1)); for Weidmann with the default 4097 nodes the measured maximum is
3.5e-8 q_max (just above rho_c, where the jammed-branch nodes are coarser), so use 4e-8 q_max as
the bound (more nodes: error ~ n_table^-2).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from continuum.validate import check_positive

__all__ = [
    "FundamentalDiagram",
    "greenshields",
    "weidmann",
    "from_callable",
    "KIND_GREENSHIELDS",
    "KIND_TABULATED",
]

KIND_GREENSHIELDS = 0
KIND_TABULATED = 1


@dataclass(frozen=True)
class FundamentalDiagram:
    """A velocity-density relation and everything the solver needs from it.

    Attributes
    ----------
    name : "greenshields", "weidmann" or "callable".
    v0 : free speed V(0).
    rho_max : jam density, V(rho_max) = 0.
    rho_c : capacity density (argmax of q); rho_max/2 for Greenshields.
    q_max : capacity flow q(rho_c) per unit width.
    wave_speed : bound c on max(D(rho)/rho, S(rho)/(rho_max - rho)); the time-step limit uses it
        (it equals v0 for Greenshields and Weidmann).
    kind : KIND_GREENSHIELDS (closed form in the kernels) or KIND_TABULATED.
    params : float64 array passed to the kernels:
        [v0, rho_max, rho_c, q_max, 1/h_free, 1/h_jam, v0/rho_max].
    table : float64 array (2, n_table): q on the free and jammed branch nodes (kernel tables).
    """

    name: str
    v0: float
    rho_max: float
    rho_c: float
    q_max: float
    wave_speed: float
    kind: int
    params: np.ndarray = field(repr=False)
    table: np.ndarray = field(repr=False)
    _V: Callable[[np.ndarray], np.ndarray] = field(repr=False)

    # --- pointwise functions (numpy, vectorised) ---------------------------------------------
    def V(self, rho) -> np.ndarray:
        """Speed towards the exit, V(rho) >= 0 (eq. ``velocity`` up to the sign)."""
        return self._V(np.asarray(rho, dtype=float))

    def q(self, rho) -> np.ndarray:
        """Flow per unit width q(rho) = rho V(rho)."""
        rho = np.asarray(rho, dtype=float)
        return rho * self._V(rho)

    def demand(self, rho) -> np.ndarray:
        """Sending flow D(rho) = q(min(rho, rho_c))."""
        return self.q(np.minimum(np.asarray(rho, dtype=float), self.rho_c))

    def supply(self, rho) -> np.ndarray:
        """Receiving flow S(rho) = q(max(rho, rho_c))."""
        return self.q(np.maximum(np.asarray(rho, dtype=float), self.rho_c))

    def rho_of_q(self, q, branch: str) -> np.ndarray:
        """Inverse of q on one branch ("free": rho <= rho_c, "jammed": rho >= rho_c).

        NaN where q > q_max (no root); q < 0 is an error of the caller (also NaN).
        Greenshields: closed form; otherwise a vectorised bisection to machine precision.
        """
        if branch not in ("free", "jammed"):
            raise ValueError(f"branch must be one of 'free', 'jammed', got {branch!r}")
        q = np.asarray(q, dtype=float)
        ok = (q >= 0) & (q <= self.q_max * (1 + 1e-15))
        qq = np.where(ok, np.minimum(q, self.q_max), 0.0)
        if self.kind == KIND_GREENSHIELDS:
            disc = np.sqrt(np.maximum(1.0 - qq / self.q_max, 0.0))
            sgn = -1.0 if branch == "free" else 1.0
            rho = 0.5 * self.rho_max * (1.0 + sgn * disc)
        else:
            if branch == "free":
                lo = np.zeros_like(qq)
                hi = np.full_like(qq, self.rho_c)
                increasing = True
            else:
                lo = np.full_like(qq, self.rho_c)
                hi = np.full_like(qq, self.rho_max)
                increasing = False
            for _ in range(80):  # interval halves each time: 80 halvings reach round-off
                mid = 0.5 * (lo + hi)
                above = self.q(mid) > qq
                go_lo = above if increasing else ~above
                hi = np.where(go_lo, mid, hi)
                lo = np.where(go_lo, lo, mid)
            rho = 0.5 * (lo + hi)
        return np.where(ok, rho, np.nan)

    def rho_stationary(self, r, Q0: float, branch: str, *, f: float = 1.0) -> np.ndarray:
        """Stationary profile rho_+-(r) of eq. ``C``: f pi r q(rho) = Q0, on one branch.

        NaN where r < r_crit(Q0) = Q0 / (f pi q_max) (no stationary state); no warnings.
        For Greenshields this is eq. ``dens``.
        """
        r = np.asarray(r, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            target = np.where(r > 0, Q0 / (f * np.pi * np.where(r > 0, r, 1.0)), np.inf)
        return self.rho_of_q(target, branch)


def _tables(q: Callable, rho_c: float, rho_max: float, n_table: int) -> tuple[np.ndarray, np.ndarray]:
    free = np.linspace(0.0, rho_c, n_table)
    jam = np.linspace(rho_c, rho_max, n_table)
    table = np.empty((2, n_table))
    table[0] = q(free)
    table[1] = q(jam)
    table[0, 0] = 0.0
    table[1, -1] = 0.0
    return table, np.array([(n_table - 1) / rho_c, (n_table - 1) / (rho_max - rho_c)])


def greenshields(v0: float = 1.0, rho_max: float = 1.0) -> FundamentalDiagram:
    """Linear relation V = v0 (1 - rho/rho_max) (eq. ``velocity``); q_max = v0 rho_max / 4."""
    v0 = check_positive("v0", v0)
    rho_max = check_positive("rho_max", rho_max)

    def V(rho):
        return v0 * (1.0 - rho / rho_max)

    rho_c = 0.5 * rho_max
    q_max = 0.25 * v0 * rho_max
    params = np.array([v0, rho_max, rho_c, q_max, 0.0, 0.0, v0 / rho_max])
    return FundamentalDiagram("greenshields", v0, rho_max, rho_c, q_max, v0, KIND_GREENSHIELDS,
                              params, np.zeros((2, 2)), V)


def _tabulated(name: str, V: Callable, v0: float, rho_max: float, n_table: int) -> FundamentalDiagram:
    def q(rho):
        return rho * V(rho)

    from scipy import optimize  # here, not at import: validating a scene should not load scipy

    res = optimize.minimize_scalar(lambda x: -float(q(np.array([x]))[0]), bounds=(0.0, rho_max),
                                   method="bounded", options={"xatol": 1e-13 * rho_max})
    rho_c = float(res.x)
    q_max = float(q(np.array([rho_c]))[0])
    table, inv_h = _tables(q, rho_c, rho_max, n_table)
    table[0, -1] = q_max
    table[1, 0] = q_max
    # Wave-speed bound for positivity (D/rho) and rho <= rho_max (S/(rho_max - rho)).
    x = np.linspace(0.0, rho_max, 20001)[1:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        c1 = np.max(np.minimum(q(x), q_max) / x)
        c2 = np.max(np.where(x > rho_c, q(x), q_max) / (rho_max - x))
    c = float(max(v0, c1, c2)) * (1 + 1e-9)
    params = np.array([v0, rho_max, rho_c, q_max, inv_h[0], inv_h[1], v0 / rho_max])
    return FundamentalDiagram(name, v0, rho_max, rho_c, q_max, c, KIND_TABULATED, params, table, V)


def weidmann(v0: float = 1.34, gamma: float = 1.913, rho_max: float = 5.4, *,
             n_table: int = 4097) -> FundamentalDiagram:
    """Weidmann (1993) pedestrian relation V = v0 (1 - exp(-gamma (1/rho - 1/rho_max))).

    Defaults v0 = 1.34 m/s, gamma = 1.913 m^-2, rho_max = 5.4 m^-2. V(0) = v0 (limit).
    """
    v0 = check_positive("v0", v0)
    gamma = check_positive("gamma", gamma)
    rho_max = check_positive("rho_max", rho_max)
    _check_table(n_table)

    def V(rho):
        rho = np.asarray(rho, dtype=float)
        safe = np.where(rho > 0, rho, 1.0)
        out = v0 * (1.0 - np.exp(-gamma * (1.0 / safe - 1.0 / rho_max)))
        return np.where(rho > 0, np.maximum(out, 0.0), v0)

    return _tabulated("weidmann", V, v0, rho_max, n_table)


def _check_table(n_table: int) -> None:
    if not isinstance(n_table, (int, np.integer)) or not 17 <= n_table <= 1_000_001:
        raise ValueError(f"n_table must be an integer in [17, 1000001], got {n_table!r}")


def from_callable(V: Callable, *, rho_max: float = 1.0, n_table: int = 4097) -> FundamentalDiagram:
    """A user relation V(rho) (speed towards the exit) on [0, rho_max], validated.

    Requirements (ValueError otherwise): V finite and >= 0 on [0, rho_max], V(0) > 0,
    V(rho_max) = 0 (to 1e-12 V(0)), and q = rho V unimodal (non-decreasing then non-increasing
    on a 20001-point sample, up to 1e-12 q_max round-off).
    """
    rho_max = check_positive("rho_max", rho_max)
    _check_table(n_table)
    if not callable(V):
        raise ValueError(f"V must be a callable V(rho), got {V!r}")

    def Vv(rho):
        rho = np.asarray(rho, dtype=float)
        try:
            out = np.asarray(V(rho), dtype=float)
            if out.shape != rho.shape:
                out = np.broadcast_to(out, rho.shape).astype(float)
        except Exception:  # scalar-only callables
            out = np.vectorize(lambda x: float(V(float(x))))(rho)
        return out

    x = np.linspace(0.0, rho_max, 20001)
    with np.errstate(all="ignore"):
        vx = Vv(x)
    if not np.all(np.isfinite(vx)):
        raise ValueError("V must be finite on [0, rho_max]")
    if np.any(vx < 0):
        raise ValueError("V must be >= 0 on [0, rho_max] (speed towards the exit)")
    v0 = float(vx[0])
    if v0 <= 0:
        raise ValueError(f"V(0) must be > 0, got {v0!r}")
    if abs(vx[-1]) > 1e-12 * v0:
        raise ValueError(f"V(rho_max) must be 0 (to 1e-12 V(0)), got {vx[-1]!r}")
    qx = x * vx
    k = int(np.argmax(qx))
    tol = 1e-12 * qx[k]
    if np.any(np.diff(qx[: k + 1]) < -tol) or np.any(np.diff(qx[k:]) > tol):
        raise ValueError("flux q = rho V(rho) must be unimodal on [0, rho_max]")
    return _tabulated("callable", Vv, v0, rho_max, n_table)
