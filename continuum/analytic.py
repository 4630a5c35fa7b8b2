"""Closed-form results of the paper for the linear relation (eq. ``velocity``).

Units: v0, rho_max and the opening factor f are parameters (defaults 1). All flows Q are
*overall* flows through a half-annulus cross-section f pi r (eq. ``C``).

- :func:`q_max` -- maximum flow per unit width, v0 rho_max / 4.
- :func:`r_crit` -- r_crit(Q0) = Q0 / (f pi q_max).
- :func:`q_out` -- Q_out = min(Q_in, 2 r0 q_max, f pi r0 q_max).
- :func:`rho_stationary` -- eq. ``dens``, rho_+-(r, Q0).
- :func:`shock_position` -- R(t) from the shock equation (Greenshields, polar: closed-form rho_+-).
- :func:`stationary_width_profile` -- w(x) q(rho) = Q0 on one branch, any diagram and width.
- :func:`shock_position_general` -- the shock equation for any diagram and any width w(x).
- :func:`stationary_cell_averages` -- exact area-weighted cell averages of rho_+-.
- :func:`riemann_planar` -- exact planar LWR Riemann solution (geometric source off).
"""
from __future__ import annotations

import numpy as np

from continuum.validate import check_number, check_positive

__all__ = ["q_max", "r_crit", "q_out", "rho_stationary", "shock_position",
           "stationary_cell_averages", "riemann_planar", "stationary_width_profile",
           "shock_position_general"]


def _f(f: float) -> float:
    """The opening factor f of the hopper (f = 1: half circle)."""
    return check_number("f", f, lo=0.0, hi=1.0, lo_open=True)


def q_max(v0: float = 1.0, rho_max: float = 1.0) -> float:
    """Maximum flow per unit width, q_max = v0 rho_max / 4 (below eq. ``dens``)."""
    return 0.25 * check_positive("v0", v0) * check_positive("rho_max", rho_max)


def r_crit(Q0: float, *, v0: float = 1.0, rho_max: float = 1.0, f: float = 1.0) -> float:
    """r_crit(Q0) = Q0 / (f pi q_max): smallest radius with a stationary state (eq. ``dens``)."""
    Q0 = float(Q0)
    if not np.isfinite(Q0) or Q0 < 0:
        raise ValueError(f"Q0 must be a finite number in [0, inf), got {Q0!r}")
    return Q0 / (_f(f) * np.pi * q_max(v0, rho_max))


def q_out(Q_in: float, r0: float, *, v0: float = 1.0, rho_max: float = 1.0, f: float = 1.0) -> float:
    """Overall outflow Q_out = min(Q_in, 2 r0 q_max, f pi r0 q_max) (paper, after eq. ``dens``)."""
    Q_in = float(Q_in)
    if not np.isfinite(Q_in) or Q_in < 0:
        raise ValueError(f"Q_in must be a finite number in [0, inf), got {Q_in!r}")
    r0 = check_positive("r0", r0)
    qm = q_max(v0, rho_max)
    return min(Q_in, 2.0 * r0 * qm, _f(f) * np.pi * r0 * qm)


def rho_stationary(r, Q0: float, branch: str, *, v0: float = 1.0, rho_max: float = 1.0,
                   f: float = 1.0) -> np.ndarray:
    """Stationary density rho_+-(r, Q0) of eq. ``dens``, vectorised over r.

    branch : "free" (rho_-, <= rho_max/2) or "jammed" (rho_+, >= rho_max/2).
    Returns NaN where no stationary state exists (r < r_crit(Q0)), without warnings.
    """
    if branch not in ("free", "jammed"):
        raise ValueError(f"branch must be one of 'free', 'jammed', got {branch!r}")
    rc = r_crit(Q0, v0=v0, rho_max=rho_max, f=f)
    r = np.asarray(r, dtype=float)
    ok = r >= rc
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.where(ok & (r > 0), 1.0 - rc / np.where(r > 0, r, 1.0), 0.0))
    if Q0 == 0:  # rc = 0: rho_- = 0 and rho_+ = rho_max everywhere, also at r = 0
        ok = np.ones_like(r, dtype=bool)
        disc = np.ones_like(r)
    sgn = -1.0 if branch == "free" else 1.0
    out = 0.5 * rho_max * (1.0 + sgn * disc)
    return np.where(ok, out, np.nan)


def stationary_cell_averages(faces, Q0: float, branch: str, *, v0: float = 1.0, rho_max: float = 1.0,
                             f: float = 1.0, order: int = 8) -> np.ndarray:
    """Exact area-weighted averages of rho_+- over polar cells [faces[i], faces[i+1]].

    Gauss-Legendre quadrature of int r rho(r) dr / int r dr with ``order`` nodes per cell
    (rho_+- is analytic for r > r_crit; 8 nodes give round-off accuracy for cells not touching
    r_crit). Cells below r_crit are NaN.
    """
    faces = np.asarray(faces, dtype=float)
    x, w = np.polynomial.legendre.leggauss(order)
    a, b = faces[:-1, None], faces[1:, None]
    r = 0.5 * (a + b) + 0.5 * (b - a) * x[None, :]
    rho = rho_stationary(r, Q0, branch, v0=v0, rho_max=rho_max, f=f)
    num = np.sum(w * r * rho, axis=1)
    den = np.sum(w * r, axis=1)
    return num / den


def shock_position(t, R0: float, Q_in: float, Q_out: float, *, v0: float = 1.0, rho_max: float = 1.0,
                   f: float = 1.0, rtol: float = 1e-12) -> np.ndarray:
    """Shock position R(t) from the shock equation

        dR/dt = -(Q_in - Q_out) / (f pi R [rho_-(R, Q_in) - rho_+(R, Q_out)]),  R(0) = R0,

    integrated with scipy's DOP853 (rtol=1e-12, atol=1e-14 R0), evaluated at the times ``t``
    (array, t >= 0, any order) with the dense output. Raises ValueError if R0, or R(t) for some
    requested t, lies below max(r_crit(Q_in), r_crit(Q_out)) where rho_- or rho_+ does not exist.
    """
    t = np.asarray(t, dtype=float)
    if t.size and (not np.all(np.isfinite(t)) or np.min(t) < 0):
        raise ValueError("t must be finite times in [0, inf)")
    R0 = check_positive("R0", R0)
    rc_in = r_crit(Q_in, v0=v0, rho_max=rho_max, f=f)
    rc_out = r_crit(Q_out, v0=v0, rho_max=rho_max, f=f)
    r_lim = max(rc_in, rc_out)
    if R0 < r_lim:
        raise ValueError(f"R0 = {R0:g} is below max(r_crit(Q_in), r_crit(Q_out)) = {r_lim:g}: "
                         "rho_- or rho_+ does not exist there")
    if Q_in == Q_out:
        return np.full(t.shape, R0)

    def rhs(_t, y):
        R = y[0]
        rm = rho_stationary(R, Q_in, "free", v0=v0, rho_max=rho_max, f=f)
        rp = rho_stationary(R, Q_out, "jammed", v0=v0, rho_max=rho_max, f=f)
        return [-(Q_in - Q_out) / (f * np.pi * R * (rm - rp))]

    # rho_+- have a square-root singularity at r_lim: stop just above it (relative 1e-8)
    r_stop = r_lim * (1.0 + 1e-8)

    def hit(_t, y):
        return y[0] - r_stop

    hit.terminal = True
    t_end = float(np.max(t)) if t.size else 0.0
    if t_end == 0.0:
        return np.full(t.shape, R0)
    from scipy.integrate import solve_ivp  # loaded when a shock is integrated

    sol = solve_ivp(rhs, (0.0, t_end), [R0], method="DOP853", rtol=rtol, atol=1e-14 * R0,
                    dense_output=True, events=hit)
    if sol.status == 1:
        t_hit = float(sol.t_events[0][0])
        raise ValueError(f"the shock reaches r = {r_lim:g} (below which rho_- or rho_+ does not exist) "
                         f"at t = {t_hit:g} < max(t) = {t_end:g}")
    if not sol.success and sol.y[0, -1] < 1.01 * r_lim:
        raise ValueError(f"the shock reaches r = {r_lim:g} (below which rho_- or rho_+ does not exist) "
                         f"near t = {sol.t[-1]:g} < max(t) = {t_end:g}")
    if not sol.success:
        raise RuntimeError(f"shock_position: integration failed: {sol.message}")
    return sol.sol(t.ravel())[0].reshape(t.shape)


def riemann_planar(r, t: float, rho_up: float, rho_down: float, r_c: float, *, v0: float = 1.0,
                   rho_max: float = 1.0) -> np.ndarray:
    """Exact planar LWR solution (Greenshields) of a Riemann problem at r = r_c.

    Particles move towards smaller r: ``rho_up`` is the state for r > r_c (upstream),
    ``rho_down`` for r < r_c. In x = -r this is rho_t + q(rho)_x = 0 with left state rho_up:
    a shock of speed dR/dt = -v0 (1 - (rho_up + rho_down)/rho_max) if rho_up < rho_down,
    else a rarefaction fan rho = rho_max (1 + xi/v0) / 2 with xi = (r - r_c)/t.
    """
    r = np.asarray(r, dtype=float)
    if t <= 0:
        return np.where(r > r_c, rho_up, rho_down)
    xi = (r - r_c) / t  # = -x/t
    if rho_up < rho_down:
        s = -v0 * (1.0 - (rho_up + rho_down) / rho_max)
        return np.where(xi > s, rho_up, rho_down)
    # Characteristic speed in r of state rho: dr/dt = -v0 (1 - 2 rho/rho_max).
    c_up = -v0 * (1.0 - 2.0 * rho_up / rho_max)
    c_down = -v0 * (1.0 - 2.0 * rho_down / rho_max)
    fan = 0.5 * rho_max * (1.0 + xi / v0)
    return np.where(xi >= c_up, rho_up, np.where(xi <= c_down, rho_down, fan))


def _check_fd(fd) -> None:
    from continuum.fundamental import FundamentalDiagram
    if not isinstance(fd, FundamentalDiagram):
        raise ValueError(f"fd must be a continuum.fundamental.FundamentalDiagram (greenshields(), weidmann(), "
                         f"from_callable(V)), got {type(fd).__name__}")


def _width_fn(width, f: float):
    if width is None:
        f = _f(f)
        return lambda x: f * np.pi * np.asarray(x, dtype=float)
    if not callable(width):
        raise ValueError(f"width must be None (polar, w = f pi r) or a callable w(x) > 0, got {width!r}")
    return width


def stationary_width_profile(x, Q0: float, branch: str, fd, width=None, *, f: float = 1.0) -> np.ndarray:
    """Stationary profile of the width-varying form (eq. ``C`` generalised): w(x) q(rho) = Q0.

    fd : a :class:`continuum.fundamental.FundamentalDiagram` (its exact q, inverted numerically on
        the branch "free" (rho <= rho_c) or "jammed" (rho >= rho_c)).
    width : callable w(x) > 0, or None for the hopper w = f pi r (then this is eq. ``dens`` for
        Greenshields). NaN where Q0 / w(x) > q_max (no stationary state there).
    """
    Q0 = float(Q0)
    if not np.isfinite(Q0) or Q0 < 0:
        raise ValueError(f"Q0 must be a finite number in [0, inf), got {Q0!r}")
    _check_fd(fd)
    if branch not in ("free", "jammed"):
        raise ValueError(f"branch must be one of 'free', 'jammed', got {branch!r}")
    w = np.asarray(_width_fn(width, f)(np.asarray(x, dtype=float)), dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        target = np.where(w > 0, Q0 / np.where(w > 0, w, 1.0), np.inf)
    return fd.rho_of_q(target, branch)


def shock_position_general(t, R0: float, Q_in: float, Q_out: float, *, fd, width=None, f: float = 1.0,
                           rtol: float = 1e-10) -> np.ndarray:
    """Shock position R(t) for any velocity-density relation and any width w(x):

        dR/dt = -(Q_in - Q_out) / (w(R) [rho_-(R, Q_in) - rho_+(R, Q_out)]),  R(0) = R0,

    (the paper's shock equation with f pi R -> w(R); Rankine-Hugoniot for the overall flows)
    where rho_-(R, Q_in) and rho_+(R, Q_out) are the stationary branches w(R) q(rho) = Q of the
    diagram ``fd``, found numerically (:meth:`FundamentalDiagram.rho_of_q`, bisection to round-off).
    width=None is the hopper w = f pi r; for Greenshields this is :func:`shock_position`.
    Integrated with DOP853 (rtol, atol = 1e-14 R0). ValueError if R0 or R(t) leaves the range
    where both branches exist (Q / w(R) <= q_max).
    """
    t = np.asarray(t, dtype=float)
    if t.size and (not np.all(np.isfinite(t)) or np.min(t) < 0):
        raise ValueError("t must be finite times in [0, inf)")
    R0 = check_positive("R0", R0)
    for name, Q in (("Q_in", Q_in), ("Q_out", Q_out)):
        if not np.isfinite(float(Q)) or float(Q) < 0:
            raise ValueError(f"{name} must be a finite number in [0, inf), got {Q!r}")
    Q_in, Q_out = float(Q_in), float(Q_out)
    _check_fd(fd)
    wf = _width_fn(width, f)

    def branches(R):
        w = float(np.asarray(wf(np.array([R])), dtype=float)[0])
        return w, float(fd.rho_of_q(Q_in / w, "free")), float(fd.rho_of_q(Q_out / w, "jammed"))

    w0, rm0, rp0 = branches(R0)
    if not (np.isfinite(rm0) and np.isfinite(rp0)):
        raise ValueError(f"R0 = {R0:g}: rho_-(R0, Q_in) or rho_+(R0, Q_out) does not exist there "
                         f"(needs max(Q_in, Q_out) / w(R0) <= q_max = {fd.q_max:g})")
    t_end = float(np.max(t)) if t.size else 0.0
    if Q_in == Q_out or t_end == 0.0:
        return np.full(t.shape, R0)

    def rhs(_t, y):
        w, rm, rp = branches(y[0])
        return [-(Q_in - Q_out) / (w * (rm - rp))]

    # where a branch stops existing both meet rho_c and dR/dt diverges: stop there
    def gap(_t, y):
        w, rm, rp = branches(y[0])
        return (rp - rm) if np.isfinite(rm) and np.isfinite(rp) else -1.0

    gap.terminal = True
    from scipy.integrate import solve_ivp  # loaded when a shock is integrated

    sol = solve_ivp(rhs, (0.0, t_end), [R0], method="DOP853", rtol=rtol, atol=1e-14 * R0,
                    dense_output=True, events=gap)
    if sol.status == 1 or not sol.success:
        t_hit = float(sol.t[-1])
        raise ValueError(f"the shock reaches a radius without both stationary branches near t = {t_hit:g} "
                         f"< max(t) = {t_end:g}")
    return sol.sol(t.ravel())[0].reshape(t.shape)
