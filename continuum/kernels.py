"""Compiled (numba) finite-volume kernels for eq. ``cont`` in area-weighted form.

Conserved variable: the particle number A_i rho_i of cell i. Update (flux form, exactly
conservative):

    A_i d rho_i/dt = F_{i+1/2} - F_{i-1/2},   F_{i-1/2} = w_{i-1/2} min(D(rho_up), S(rho_down)),

where face j = i-1/2 lies between cell j (upstream, larger r) and cell j-1 (downstream), w is
the face width (f pi r in the hopper) and D, S are demand and supply of the fundamental diagram
(the Godunov flux for a concave flux, i.e. the cell transmission model). F is the *overall*
flow towards the exit through the face. The planar kernels (geometric source off) drop w and
use A_i = dr_i: separate compiled specialisations (``godunov_steps_planar``;
``muscl_stage_planar``, the MUSCL stage body called with ``planar`` a constant, driven
by ``rk_steps_muscl_planar``), not widths set to 1 and no geometry branch inside a cell loop.

No function here is inlined at numba level (``inline="always"``): numba copies the inlined IR
into every caller and types it again, which made these kernels compile in ~41 s; LLVM inlines the
small helpers itself at -O3. Without it they compile in ~25 s (issue 28), with the same results bit
for bit and first-order Godunov ~3x faster (``benchmarks/continuum.py --planar``), second order
unchanged (``--second-order``).

Second order: the solver steps MUSCL and wb2 with the fused, pipelined block kernels
``rk_steps_muscl_fused``, ``rk_steps_muscl_planar_fused``, ``rk_steps_wb2_fused`` (vectorised
cell loops, RK stages interleaved block by block, ~3x faster); the single-pass stage kernels
(``rk_steps_muscl``, ``rk_steps_muscl_planar``, ``rk_steps_wb2``) stay as the reference they are
tested against (bit-identical results).

Fundamental diagram arguments (see :mod:`continuum.fundamental`): ``kind`` (0 Greenshields
closed form, 1 tabulated), ``fp`` = [v0, rho_max, rho_c, q_max, 1/h_free, 1/h_jam,
v0/rho_max], ``tab`` (2, M) tables of q on the two branches.

Boundary codes: inlet 0 = ghost density ``rho_in`` entering through its demand only,
F_in = w_in min(D(rho_in), S(rho_{N-1})); inlet 1 = closed (no inflow computed).
Exit 0 = free exit F_0 = w_0 D(rho_0) (particles leave into uncongested space);
1 = zero-gradient ghost F_0 = w_0 q(rho_0); 2 = capacity F_0 = min(w_0 D(rho_0), Q_out);
3 = closed F_0 = 0.

Every multi-step kernel returns (int F_in dt, int F_out dt) over its steps, Kahan-summed, so the
controller can report the particle balance M(t) - M(0) - int (F_in - F_out) dt.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import uint64 as _u

INLET_DENSITY, INLET_CLOSED = 0, 1
EXIT_FREE, EXIT_ZERO_GRADIENT, EXIT_CAPACITY, EXIT_CLOSED = 0, 1, 2, 3
LIMITERS = {"minmod": 0, "mc": 1, "vanleer": 2}


# --- fundamental diagram -------------------------------------------------------------------
@njit(cache=True)
def _interp(tab, b, x):
    m = tab.shape[1] - 1
    k = int(x)
    if k >= m:
        return tab[b, m]
    s = x - k
    return tab[b, k] + s * (tab[b, k + 1] - tab[b, k])


@njit(cache=True)
def flux_q(rho, kind, fp, tab):
    """q(rho) = rho V(rho)."""
    if kind == 0:
        return fp[6] * rho * (fp[1] - rho)
    if rho <= fp[2]:
        return _interp(tab, 0, rho * fp[4])
    if rho >= fp[1]:  # exactly 0 at rho_max (the table index may round below its end)
        return 0.0
    return _interp(tab, 1, (rho - fp[2]) * fp[5])


@njit(cache=True)
def demand(rho, kind, fp, tab):
    """D(rho) = q(min(rho, rho_c))."""
    if kind == 0:
        r = min(rho, fp[2])
        return fp[6] * r * (fp[1] - r)
    if rho >= fp[2]:
        return fp[3]
    return _interp(tab, 0, rho * fp[4])


@njit(cache=True)
def supply(rho, kind, fp, tab):
    """S(rho) = q(max(rho, rho_c))."""
    if kind == 0:
        r = max(rho, fp[2])
        return fp[6] * r * (fp[1] - r)
    if rho <= fp[2]:
        return fp[3]
    if rho >= fp[1]:
        return 0.0
    return _interp(tab, 1, (rho - fp[2]) * fp[5])


@njit(cache=True)
def _exit_flux(rho0, D0, w0, exit_kind, q_cap, kind, fp, tab):
    if exit_kind == 0:
        return w0 * D0
    if exit_kind == 1:
        return w0 * flux_q(rho0, kind, fp, tab)
    if exit_kind == 2:
        return min(w0 * D0, q_cap)
    return 0.0


@njit(cache=True)
def _kahan(acc, comp, x):
    """One step of compensated (Kahan) summation: returns the new (sum, compensation)."""
    y = x - comp
    t = acc + y
    return t, (t - acc) - y


# --- first-order Godunov: fused multi-step kernels -----------------------------------------
@njit(cache=True)
def godunov_steps(rho, w, inv_A, dt, n_steps, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """n_steps forward-Euler Godunov steps in place (area-weighted). Returns (int F_in dt, int F_out dt)."""
    n = rho.size
    acc_in = 0.0
    c_in = 0.0
    acc_out = 0.0
    c_out = 0.0
    D_in = demand(rho_in, kind, fp, tab)
    for _ in range(n_steps):
        r0 = rho[0]
        f_prev = _exit_flux(r0, demand(r0, kind, fp, tab), w[0], exit_kind, q_cap, kind, fp, tab)
        f_exit = f_prev
        s_prev = supply(r0, kind, fp, tab)
        for i in range(1, n):
            ri = rho[i]
            f = w[i] * min(demand(ri, kind, fp, tab), s_prev)
            s_prev = supply(ri, kind, fp, tab)
            rho[i - 1] += dt * inv_A[i - 1] * (f - f_prev)
            f_prev = f
        f_in = w[n] * min(D_in, s_prev) if inlet_kind == 0 else 0.0
        rho[n - 1] += dt * inv_A[n - 1] * (f_in - f_prev)
        # Kahan sums of the boundary transfers (round-off stays ~eps after 1e6 steps)
        acc_in, c_in = _kahan(acc_in, c_in, dt * f_in)
        acc_out, c_out = _kahan(acc_out, c_out, dt * f_exit)
    return acc_in, acc_out


@njit(cache=True)
def godunov_steps_planar(rho, inv_dx, dt, n_steps, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """Planar 1D LWR Godunov steps (no width factors). Returns (int F_in dt, int F_out dt) per unit width."""
    n = rho.size
    acc_in = 0.0
    c_in = 0.0
    acc_out = 0.0
    c_out = 0.0
    D_in = demand(rho_in, kind, fp, tab)
    for _ in range(n_steps):
        r0 = rho[0]
        f_prev = _exit_flux(r0, demand(r0, kind, fp, tab), 1.0, exit_kind, q_cap, kind, fp, tab)
        f_exit = f_prev
        s_prev = supply(r0, kind, fp, tab)
        for i in range(1, n):
            ri = rho[i]
            f = min(demand(ri, kind, fp, tab), s_prev)
            s_prev = supply(ri, kind, fp, tab)
            rho[i - 1] += dt * inv_dx[i - 1] * (f - f_prev)
            f_prev = f
        f_in = min(D_in, s_prev) if inlet_kind == 0 else 0.0
        rho[n - 1] += dt * inv_dx[n - 1] * (f_in - f_prev)
        acc_in, c_in = _kahan(acc_in, c_in, dt * f_in)
        acc_out, c_out = _kahan(acc_out, c_out, dt * f_exit)
    return acc_in, acc_out


# --- face fluxes (used by the residual, WB and MUSCL) ---------------------------------------
@njit(cache=True)
def godunov_fluxes(rho, F, w, planar, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """Face fluxes F[0..N] of the first-order scheme (w ignored if planar)."""
    n = rho.size
    w0 = 1.0 if planar else w[0]
    F[0] = _exit_flux(rho[0], demand(rho[0], kind, fp, tab), w0, exit_kind, q_cap, kind, fp, tab)
    for j in range(1, n):
        g = min(demand(rho[j], kind, fp, tab), supply(rho[j - 1], kind, fp, tab))
        F[j] = g if planar else w[j] * g
    if inlet_kind == 0:
        g = min(demand(rho_in, kind, fp, tab), supply(rho[n - 1], kind, fp, tab))
        F[n] = g if planar else w[n] * g
    else:
        F[n] = 0.0


@njit(cache=True)
def wb_fluxes(rho, F, w, ratio_lo, ratio_hi, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """Well-balanced face fluxes (hydrostatic-reconstruction analogue, numerics §1.2c).

    Each cell state moves from its centre to the face along its stationary curve
    w q(rho) = w_c,i q(rho_i) on its own branch (rho_i <= rho_c: free); with no root it is
    clipped to rho_c. Demand and supply of the moved state need only its q:
    D = min(q_max, q_i wc_i/w_face) on the free branch, q_max on the jammed one; S the mirror.
    ratio_lo[i] = wc_i / w_{i-1/2}, ratio_hi[i] = wc_i / w_{i+1/2}.
    """
    n = rho.size
    rc = fp[2]
    qm = fp[3]
    r0 = rho[0]
    q0 = flux_q(r0, kind, fp, tab)
    qf0 = min(qm, q0 * ratio_lo[0])
    d0 = qf0 if r0 <= rc else qm
    if exit_kind == 1:
        F[0] = w[0] * qf0
    else:
        F[0] = _exit_flux(r0, d0, w[0], exit_kind, q_cap, kind, fp, tab)
    ri = r0
    qi = q0
    for j in range(1, n):
        # supply of cell j-1 moved to its upper face j
        s_dn = min(qm, qi * ratio_hi[j - 1]) if ri >= rc else qm
        ri = rho[j]
        qi = flux_q(ri, kind, fp, tab)
        d_up = min(qm, qi * ratio_lo[j]) if ri <= rc else qm
        F[j] = w[j] * min(d_up, s_dn)
    if inlet_kind == 0:
        s_dn = min(qm, qi * ratio_hi[n - 1]) if ri >= rc else qm
        F[n] = w[n] * min(demand(rho_in, kind, fp, tab), s_dn)
    else:
        F[n] = 0.0


@njit(cache=True)
def _minmod2(a, b):
    if a * b <= 0.0:
        return 0.0
    return a if abs(a) < abs(b) else b


@njit(cache=True)
def _limited(a, b, cm, cp, cs, limiter):
    """Half-cell increment delta = s dr/2 of a limited slope s, clipped to min(|a|, |b|).

    a, b: differences to the downstream/upstream neighbour; cm = (dr/2)/hm, cp = (dr/2)/hp,
    cs = (dr/2)/(hm + hp) with hm, hp the centre distances (precomputed: no divisions here).
    minmod(a cm, b cp); MC minmod(2 a cm, (a + b) cs, 2 b cp); van Leer 2 (a cm)(b cp)/(a cm + b cp).
    """
    if a * b <= 0.0:
        return 0.0
    x = a * cm
    y = b * cp
    if limiter == 0:
        d = _minmod2(x, y)
    elif limiter == 1:
        d = _minmod2(_minmod2(2.0 * x, (a + b) * cs), 2.0 * y)
    else:
        d = 2.0 * x * y / (x + y)
    lim = min(abs(a), abs(b))
    if abs(d) > lim:
        d = lim if d > 0 else -lim
    return d


@njit(cache=True)
def muscl_fluxes(rho, F, delta, w, planar, cm, cp, cs, limiter, kind, fp, tab,
                 inlet_kind, rho_in, exit_kind, q_cap):
    """Second-order MUSCL face fluxes: limited linear reconstruction, Godunov flux at the faces.

    Slopes use centre distances (non-uniform grids, see :func:`_limited`); the half-cell
    increment delta_i is clipped to |delta_i| <= min(|a|, |b|) (a, b the neighbour differences)
    so face values stay between neighbour values, hence in [0, rho_max]. The exit and inlet
    cells are first order (delta = 0). The time stepper uses the fused :func:`muscl_stage`.
    """
    n = rho.size
    delta[0] = 0.0
    delta[n - 1] = 0.0
    for i in range(1, n - 1):
        delta[i] = _limited(rho[i] - rho[i - 1], rho[i + 1] - rho[i], cm[i], cp[i], cs[i], limiter)
    w0 = 1.0 if planar else w[0]
    F[0] = _exit_flux(rho[0], demand(rho[0], kind, fp, tab), w0, exit_kind, q_cap, kind, fp, tab)
    for j in range(1, n):
        up = rho[j] - delta[j]
        dn = rho[j - 1] + delta[j - 1]
        g = min(demand(up, kind, fp, tab), supply(dn, kind, fp, tab))
        F[j] = g if planar else w[j] * g
    if inlet_kind == 0:
        g = min(demand(rho_in, kind, fp, tab), supply(rho[n - 1], kind, fp, tab))
        F[n] = g if planar else w[n] * g
    else:
        F[n] = 0.0


@njit(cache=True)
def wb_steps(rho, F, w, inv_A, ratio_lo, ratio_hi, dt, n_steps, kind, fp, tab,
             inlet_kind, rho_in, exit_kind, q_cap):
    """n_steps forward-Euler steps of the well-balanced first-order scheme."""
    n = rho.size
    acc_in = 0.0
    c_in = 0.0
    acc_out = 0.0
    c_out = 0.0
    for _ in range(n_steps):
        wb_fluxes(rho, F, w, ratio_lo, ratio_hi, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)
        for i in range(n):
            rho[i] += dt * inv_A[i] * (F[i + 1] - F[i])
        acc_in, c_in = _kahan(acc_in, c_in, dt * F[n])
        acc_out, c_out = _kahan(acc_out, c_out, dt * F[0])
    return acc_in, acc_out


@njit(cache=True)
def _muscl_stage_impl(src, dst, u0, a0, a1, dt, w, inv_A, planar, cm, cp, cs, limiter, kind, fp, tab,
                inlet_kind, rho_in, exit_kind, q_cap):
    """One fused SSP-RK stage of MUSCL: dst = a0 u0 + a1 (src + dt L(src)) in a single pass.

    Called by :func:`muscl_stage` (planar = False) and :func:`muscl_stage_planar` (planar =
    True) with a constant ``planar``, which LLVM folds once it has inlined the call.

    Same reconstruction and fluxes as :func:`muscl_fluxes` (first-order exit and inlet cells).
    ``dst`` must not alias ``src``; ``u0`` may alias ``dst``. Returns (F_in, F_exit).
    """
    n = src.size
    r_prev = src[0]
    w0 = 1.0 if planar else w[0]
    f_prev = _exit_flux(r_prev, demand(r_prev, kind, fp, tab), w0, exit_kind, q_cap, kind, fp, tab)
    f_exit = f_prev
    d_prev = 0.0
    for j in range(1, n):
        rj = src[j]
        dj = 0.0
        if j < n - 1:
            dj = _limited(rj - r_prev, src[j + 1] - rj, cm[j], cp[j], cs[j], limiter)
        g = min(demand(rj - dj, kind, fp, tab), supply(r_prev + d_prev, kind, fp, tab))
        f = g if planar else w[j] * g
        dst[j - 1] = a0 * u0[j - 1] + a1 * (r_prev + dt * inv_A[j - 1] * (f - f_prev))
        f_prev = f
        d_prev = dj
        r_prev = rj
    if inlet_kind == 0:
        g = min(demand(rho_in, kind, fp, tab), supply(r_prev, kind, fp, tab))
        f_in = g if planar else w[n] * g
    else:
        f_in = 0.0
    dst[n - 1] = a0 * u0[n - 1] + a1 * (r_prev + dt * inv_A[n - 1] * (f_in - f_prev))
    return f_in, f_exit


@njit(cache=True)
def muscl_stage(src, dst, u0, a0, a1, dt, w, inv_A, cm, cp, cs, limiter, kind, fp, tab,
                inlet_kind, rho_in, exit_kind, q_cap):
    """Area-weighted MUSCL stage (polar or channel: face widths w). Returns (F_in, F_exit)."""
    return _muscl_stage_impl(src, dst, u0, a0, a1, dt, w, inv_A, False, cm, cp, cs, limiter, kind, fp, tab,
                             inlet_kind, rho_in, exit_kind, q_cap)


@njit(cache=True)
def muscl_stage_planar(src, dst, u0, a0, a1, dt, inv_dx, cm, cp, cs, limiter, kind, fp, tab,
                       inlet_kind, rho_in, exit_kind, q_cap):
    """Planar MUSCL stage (geometric source off: no width factors). Returns (F_in, F_exit) per width."""
    return _muscl_stage_impl(src, dst, u0, a0, a1, dt, inv_dx, inv_dx, True, cm, cp, cs, limiter, kind, fp,
                             tab, inlet_kind, rho_in, exit_kind, q_cap)


@njit(cache=True)
def wb2_stage(src, dst, u0, a0, a1, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter, kind, fp, tab,
              inlet_kind, rho_in, exit_kind, q_cap):
    """One SSP-RK stage of the second-order well-balanced scheme ("wb2").

    Reconstructs the equilibrium variable K_i = wc_i q(rho_i) (constant in a stationary state,
    eq. C) with a limited slope, on the branch of each cell (slope 0 where a neighbour is on the
    other branch, and |delta K| <= K_i so face values stay >= 0). A face state has
    q = K_face / w_face on its cell's branch (clipped to q_max), whose demand and supply need
    only q: free branch D = min(q_max, q), S = q_max; jammed D = q_max, S = min(q_max, q).
    A face flux w min(D, S) is computed with w distributed, from w q_max and the K face values
    (w (K / w) = K only to round-off; no division per face). Stationary states rho_+- at cell
    centres are exact (all slopes vanish). Exit and inlet cells are first order (the wb scheme
    there). ``inv_w`` is unused (kept in the signature). Returns (F_in, F_exit).
    """
    n = src.size
    rc = fp[2]
    qm = fp[3]
    r_prev = src[0]
    k_prev = wc[0] * flux_q(r_prev, kind, fp, tab)
    free_prev = r_prev <= rc
    wqm0 = w[0] * qm
    # exit: zero gradient w_0 min(q_max, K_0 / w_0); free and capacity the same on the free
    # branch and w_0 q_max on the jammed one (capacity: at most Q_out); closed 0
    f_prev = min(wqm0, k_prev) if (exit_kind == 1 or free_prev) else wqm0
    if exit_kind == 2:
        f_prev = min(f_prev, q_cap)
    elif exit_kind == 3:
        f_prev = 0.0
    f_exit = f_prev
    d_prev = 0.0
    k_next = wc[1] * flux_q(src[1], kind, fp, tab) if n > 1 else 0.0
    for j in range(1, n):
        rj = src[j]
        kj = k_next
        free_j = rj <= rc
        dj = 0.0
        if j < n - 1:
            r_nx = src[j + 1]
            k_next = wc[j + 1] * flux_q(r_nx, kind, fp, tab)
            if free_j == free_prev and free_j == (r_nx <= rc):
                dj = _limited(kj - k_prev, k_next - kj, cm[j], cp[j], cs[j], limiter)
                if abs(dj) > kj:
                    dj = kj if dj > 0 else -kj
        wqm = w[j] * qm
        d_up = min(wqm, kj - dj) if free_j else wqm
        s_dn = wqm if free_prev else min(wqm, k_prev + d_prev)
        f = min(d_up, s_dn)
        dst[j - 1] = a0 * u0[j - 1] + a1 * (r_prev + dt * inv_A[j - 1] * (f - f_prev))
        f_prev = f
        d_prev = dj
        r_prev = rj
        k_prev = kj
        free_prev = free_j
    if inlet_kind == 0:
        wqm = w[n] * qm
        s_dn = wqm if free_prev else min(wqm, k_prev)
        f_in = min(w[n] * demand(rho_in, kind, fp, tab), s_dn)
    else:
        f_in = 0.0
    dst[n - 1] = a0 * u0[n - 1] + a1 * (r_prev + dt * inv_A[n - 1] * (f_in - f_prev))
    return f_in, f_exit


@njit(cache=True)
def _stage(stage, src, dst, u0, a0, a1, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter, kind, fp, tab,
           inlet_kind, rho_in, exit_kind, q_cap):
    """One stage of kind 0 (area-weighted MUSCL), 1 (planar MUSCL) or 2 (wb2): the choice is made
    once per stage; each cell loop is its own compiled specialisation without a geometry branch.
    (Not inlined at numba level: inlining the stage bodies into every RK call site multiplied the
    compile time by ~5.)"""
    if stage == 2:
        return wb2_stage(src, dst, u0, a0, a1, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter, kind, fp, tab,
                         inlet_kind, rho_in, exit_kind, q_cap)
    if stage == 1:
        return muscl_stage_planar(src, dst, u0, a0, a1, dt, inv_A, cm, cp, cs, limiter, kind, fp, tab,
                                  inlet_kind, rho_in, exit_kind, q_cap)
    return muscl_stage(src, dst, u0, a0, a1, dt, w, inv_A, cm, cp, cs, limiter, kind, fp, tab,
                       inlet_kind, rho_in, exit_kind, q_cap)


@njit(cache=True)
def _rk_impl(stage, rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
             kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """n_steps of SSP-RK2/RK3 (Shu-Osher form) with fused stages of kind ``stage`` (see
    :func:`_stage`; fixed by the three wrappers below, no geometry branch inside a cell loop).
    Boundary transfers use the RK weights (RK2: 1/2, 1/2; RK3: 1/6, 1/6, 2/3), so the particle balance is exact up to round-off. Returns (int F_in dt, int F_out dt)."""
    acc_in = 0.0
    c_in = 0.0
    acc_out = 0.0
    c_out = 0.0
    for _ in range(n_steps):
        a1, b1 = _stage(stage, rho, u1, rho, 0.0, 1.0, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter,
                        kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)
        if rk == 2:
            a2, b2 = _stage(stage, u1, rho, rho, 0.5, 0.5, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter,
                            kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)
            fin = 0.5 * (a1 + a2)
            fout = 0.5 * (b1 + b2)
        else:
            a2, b2 = _stage(stage, u1, u2, rho, 0.75, 0.25, dt, w, inv_w, wc, inv_A, cm, cp, cs, limiter,
                            kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)
            a3, b3 = _stage(stage, u2, rho, rho, 1.0 / 3.0, 2.0 / 3.0, dt, w, inv_w, wc, inv_A, cm, cp, cs,
                            limiter, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)
            fin = (a1 + a2) / 6.0 + (2.0 / 3.0) * a3
            fout = (b1 + b2) / 6.0 + (2.0 / 3.0) * b3
        acc_in, c_in = _kahan(acc_in, c_in, dt * fin)
        acc_out, c_out = _kahan(acc_out, c_out, dt * fout)
    return acc_in, acc_out


@njit(cache=True)
def rk_steps_muscl(rho, u1, u2, w, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                   kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """SSP-RK MUSCL steps, area-weighted (polar or channel). Returns (int F_in dt, int F_out dt)."""
    return _rk_impl(0, rho, u1, u2, w, w, w, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                    kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)


@njit(cache=True)
def rk_steps_muscl_planar(rho, u1, u2, inv_dx, cm, cp, cs, limiter, rk, dt, n_steps,
                          kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """SSP-RK MUSCL steps, planar (geometric source off; no width arrays at all)."""
    return _rk_impl(1, rho, u1, u2, inv_dx, inv_dx, inv_dx, inv_dx, cm, cp, cs, limiter, rk, dt, n_steps,
                    kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)


@njit(cache=True)
def rk_steps_wb2(rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                 kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap):
    """SSP-RK steps of the second-order well-balanced scheme (area-weighted)."""
    return _rk_impl(2, rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                    kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap)


def numpy_godunov_step(rho: np.ndarray, w: np.ndarray, inv_A: np.ndarray, dt: float, rho_in: float,
                       v0: float = 1.0, rho_max: float = 1.0) -> None:
    """Baseline for the benchmark: one vectorised-numpy Greenshields Godunov step, free exit."""
    rc = 0.5 * rho_max
    c = v0 / rho_max
    dmin = np.minimum(rho, rc)
    smax = np.maximum(rho, rc)
    D = c * dmin * (rho_max - dmin)
    S = c * smax * (rho_max - smax)
    F = np.empty(rho.size + 1)
    F[0] = w[0] * D[0]
    F[1:-1] = w[1:-1] * np.minimum(D[1:], S[:-1])
    din = min(rho_in, rc)
    F[-1] = w[-1] * min(c * din * (rho_max - din), S[-1])
    rho += dt * inv_A * (F[1:] - F[:-1])


# --- fused, pipelined second-order kernels (MUSCL and wb2, SSP-RK2/RK3) ---------------------
# The stage kernels above are the reference (one sequential pass per stage, scalars carried from
# face to face, diagram parameters re-read from ``fp`` in every cell: LLVM can neither vectorise
# nor keep them in registers). Here a stage is cut into blocks of ``FUSED_BLOCK`` cells; per block
# three branch-free loops (limited slopes, face fluxes, update; wb2: :func:`_wb2_block`) over small
# buffers, each SIMD-vectorised by LLVM, with the slope and flux of the block's first face carried from the
# previous block (nothing recomputed). The RK stages are pipelined block by block (stage s runs one
# block behind stage s - 1), so one sweep of the grid per time step reads rho and the coefficient
# arrays once while they are in cache, instead of once per stage. Arithmetic is that of the
# reference operation for operation, so the results are bit-identical (tests/test_continuum_fused.py)
# up to the sign of a zero and to slopes below ~1e-154, where the reference's minmod product
# underflows to 0 (and returns slope 0) but the branch-free min of magnitudes does not.

#: Cells per block. Per block and stage a handful of reference-count updates and boundary checks
#: are paid, so blocks must not be too small (measured: 2048 ~15 % faster than 512); two
#: stages' blocks of the ~7 arrays touched (~230 kB at 2048) still fit in L2.
FUSED_BLOCK = 2048

# Update modes of a stage (``mode``): 0: dst = a1 X (a0 = 0), 1: dst = a0 dst + a1 X (u0 is dst),
# 2: dst = a0 u0 + a1 X, X = src + dt/A (F_{i+1/2} - F_{i-1/2}). Separate loops because LLVM's
# runtime alias check fails (scalar fallback) when u0 and dst are the same array. Mode 0 drops the
# reference's 0 * u0 term: x + 0 * u0 == x for finite u0 (up to the sign of a zero).


@njit(cache=True)
def _fused_slopes(lim, src, dbuf, b0, kd, cm, cp, cs):
    """dbuf[k] = limited half-cell increment of cell b0 + k, k in [1, kd) (MUSCL): branch-free form
    of :func:`_limited` (sign(a) min(|limited slope|, |a|, |b|), 0 unless a b > 0) with ``lim`` a
    compile-time constant. (wb2 has its own loops, :func:`_wb2_slopes`.)"""
    for k in range(1, kd):
        i = _u(b0 + k)
        im = _u(b0 + k - 1)
        ip = _u(b0 + k + 1)
        a = src[i] - src[im]
        b = src[ip] - src[i]
        ok = a * b > 0.0
        x = a * cm[i]
        y = b * cp[i]
        if lim == 1:
            mag = min(min(abs(2.0 * x), abs((a + b) * cs[i])), abs(2.0 * y))
        elif lim == 0:
            mag = min(abs(x), abs(y))
        else:
            den = x + y if ok else 1.0  # van Leer; no division by 0 where the slope is unused
            mag = abs(2.0 * x * y / den)
        mag = min(mag, min(abs(a), abs(b)))
        dbuf[_u(k)] = math.copysign(mag, a) if ok else 0.0


@njit(cache=True)
def _wb2_delta(lim, a, b, cmi, cpi, csi, kj):
    """Limited increment of K (as :func:`_fused_slopes`, clipped to K_i): on magnitudes, which
    is the same arithmetic where a b > 0 (the only case where it is used). The clip to K_i only
    acts where a neighbour's K < 0 (min(|a|, |b|) <= K_i otherwise); kept as in the reference."""
    ok = a * b > 0.0
    aa = abs(a)
    ab = abs(b)
    x = aa * cmi
    y = ab * cpi
    if lim == 1:
        mag = min(min(2.0 * x, (aa + ab) * csi), 2.0 * y)
    elif lim == 0:
        mag = min(x, y)
    else:
        den = x + y if ok else 1.0  # van Leer; no division by 0 where the slope is unused
        mag = 2.0 * x * y / den
    mag = min(min(mag, min(aa, ab)), kj)
    return math.copysign(mag, a) if ok else 0.0


@njit(cache=True)
def _wb2_slopes(lim, path, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc):
    """wb2 slopes of cells i = b0 + k, k in [1, kd), stored as what the faces need.

    path 0 (block on the free branch): fbuf[k] = F_{i-1/2} = min(w q_max, K_i - delta_i)
    directly (the supply is q_max; wqm = w q_max). path 1 (jammed): dbuf[k] = K_i + delta_i and
    the flux of the face downstream of it, fbuf[k + 1] = F_{i+1/2} = min(w q_max, K_i + delta_i)
    (the demand is q_max; no face loop: ~5 % on jammed blocks). path 2 (mixed):
    dbuf[k] = K_i - delta_i on the free branch (+inf on the jammed one), kbuf[k] = K_i + delta_i
    on the jammed branch (+inf on the free one) in place of K_i, and the differences come from
    fbuf[k] = K_i - K_{i-1}, set to 0 across a branch switch: then a b > 0 fails exactly where
    :func:`wb2_stage` finds cells i - 1, i, i + 1 on different branches."""
    inf = math.inf
    for k in range(1, kd):
        i = _u(b0 + k)
        kj = kbuf[_u(k)]
        if path == 2:
            a = fbuf[_u(k)]
            b = fbuf[_u(k + 1)]
        else:
            a = kj - kbuf[_u(k - 1)]
            b = kbuf[_u(k + 1)] - kj
        d = _wb2_delta(lim, a, b, cm[i], cp[i], cs[i], kj)
        if path == 0:
            fbuf[_u(k)] = min(wqm[i], kj - d)
        elif path == 1:
            v = kj + d
            dbuf[_u(k)] = v
            fbuf[_u(k + 1)] = min(wqm[_u(b0 + k + 1)], v)
        else:
            free = src[i] <= rc
            dbuf[_u(k)] = kj - d if free else inf
            kbuf[_u(k)] = inf if free else kj + d


@njit(cache=True)
def _wb2_block(src, dst, u0, mode, a0, a1, dt, b0, m, d_c, f_c, w, wqm, wc, dt_A,
               cm, cp, cs, limiter, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap,
               kbuf, dbuf, fbuf):
    """wb2 block of :func:`_fused_block_impl` (same arguments and returns, but wqm = w q_max in
    place of inv_w and dt_A = dt inv_A: the reference's products precomputed once per call; the
    arithmetic of :func:`wb2_stage` operation for operation). Carry d_c = downstream face value
    K + delta of cell b0 on the jammed branch (+inf on the free one). A face flux is
    min(w q_max, value_up, value_dn) (as in the reference, w distributed over
    w min(q_max, value / w): no 1/w stream and two products less per face, ~6 %); value = +inf
    gives exactly w q_max, so no face loop has a branch or a masked load (the old loop's conditional loads were masked AVX loads). Blocks
    whose cells [b0, b0 + m + 1] are all on one branch (all but the few blocks holding a branch
    switch) take a path without branch masks; on the free branch the supply is q_max, so the
    slope loop writes the face flux itself (no face loop). Measured (1e4 cells, MC, RK2): ~1.45x
    the old single masked path on the free branch, ~1.3x jammed, ~1.1x with a switch at every cell.

    A compiled function of its own, not inlined at numba level: inlined through the three inline
    levels, its five slope-loop specialisations tripled the compile time (numba deep-copies the
    inlined IR at every level); as a call (no measurable cost per block) the wb2 driver compiles
    in 22 s instead of the former 33 s, the MUSCL driver in 19 s instead of 35 s (CPU, loaded
    machine: the MUSCL drivers no longer carry wb2's inlined loops)."""
    n = src.size
    c6 = fp[6]
    rm = fp[1]
    rc = fp[2]
    qm = fp[3]
    inf = math.inf
    # K_i = wc_i q(rho_i): kbuf[k] = K_{b0+k}, k < kk; nfree = free cells among them
    kk = min(m + 2, n - b0)
    nfree = 0
    if kind == 0:
        for k in range(kk):
            i = _u(b0 + k)
            r = src[i]
            kbuf[_u(k)] = wc[i] * (c6 * r * (rm - r))
            nfree += r <= rc
    else:
        for k in range(kk):
            i = _u(b0 + k)
            r = src[i]
            kbuf[_u(k)] = wc[i] * flux_q(r, kind, fp, tab)
            nfree += r <= rc
    path = 0 if nfree == kk else (1 if nfree == 0 else 2)
    if b0 == 0:
        r0 = src[0]
        k0 = kbuf[0]
        # the reference's exit flux w_0 min(q_max, K_0 / w_0) (zero gradient; free and capacity on the
        # free branch, w_0 q_max on the jammed one) with w_0 distributed as at the faces
        f0 = min(wqm[0], k0) if (exit_kind == 1 or r0 <= rc) else wqm[0]
        if exit_kind == 2:
            f0 = min(f0, q_cap)
        elif exit_kind == 3:
            f0 = 0.0
        f_c = f0
        d_c = inf if r0 <= rc else k0 + 0.0
    f_first = f_c
    kd = min(m + 1, n - 1 - b0)  # slopes of interior cells 1 <= i <= n - 2
    kf = min(m + 1, n - b0)      # faces F_{b0+k-1/2}, interior faces 1 <= j <= n - 1
    # MC (the default) has branch-specialised loops; minmod and van Leer always take the general
    # path (same results: the paths differ only in what they skip; fewer loops to compile)
    if path == 0 and limiter == 1:
        _wb2_slopes(1, 0, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc)
    elif path == 1 and limiter == 1:
        _wb2_slopes(1, 1, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc)
    else:
        path = 2
        for k in range(1, kd + 1):
            i = _u(b0 + k)
            dk = kbuf[_u(k)] - kbuf[_u(k - 1)]  # loads outside the select: no masked loads
            fbuf[_u(k)] = dk if (src[i] <= rc) == (src[_u(b0 + k - 1)] <= rc) else 0.0
        if limiter == 1:
            _wb2_slopes(1, 2, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc)
        elif limiter == 0:
            _wb2_slopes(0, 2, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc)
        else:
            _wb2_slopes(2, 2, src, kbuf, dbuf, fbuf, b0, kd, wqm, cm, cp, cs, rc)
    # first-order cells (slope 0) up to b0 + m (the next block's carry)
    for k in range(max(kd, 1), kf):
        i = _u(b0 + k)
        kj = kbuf[_u(k)]
        if path == 0:
            fbuf[_u(k)] = min(wqm[i], kj - 0.0)
        elif path == 1:
            dbuf[_u(k)] = kj + 0.0
            fbuf[_u(k + 1)] = min(wqm[_u(b0 + k + 1)], kj + 0.0)  # fbuf[kf]: unused or the inlet's
        else:
            free = src[i] <= rc
            dbuf[_u(k)] = kj - 0.0 if free else inf
            kbuf[_u(k)] = inf if free else kj + 0.0
    if path == 1:
        if kf > 1:
            fbuf[1] = min(wqm[_u(b0 + 1)], d_c)
        d_next = dbuf[m] if m < kf else 0.0
    elif path == 2:
        kbuf[0] = d_c
        for k in range(1, kf):
            j = _u(b0 + k)
            fbuf[_u(k)] = min(wqm[j], min(dbuf[_u(k)], kbuf[_u(k - 1)]))
        d_next = kbuf[m] if m < kf else 0.0
    else:
        d_next = inf
    fbuf[0] = f_c
    if b0 + m == n:
        f_in = 0.0
        if inlet_kind == 0:
            rl = src[n - 1]
            s_dn = wqm[n] if rl <= rc else min(wqm[n], wc[n - 1] * flux_q(rl, kind, fp, tab))
            f_in = min(w[n] * demand(rho_in, kind, fp, tab), s_dn)
        fbuf[m] = f_in
    # update; mode 0 is stage 1 (a0 = 0, a1 = 1): dst = X, which is 0 u0 + 1 X up to the sign of a zero
    if mode == 0:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = src[i] + dt_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)])
    elif mode == 1:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = a0 * dst[i] + a1 * (src[i] + dt_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)]))
    else:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = a0 * u0[i] + a1 * (src[i] + dt_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)]))
    return d_next, f_first, fbuf[m]


@njit(cache=True)
def _fused_block_impl(geo, src, dst, u0, mode, a0, a1, dt, b0, m, d_c, f_c, w, wqm, wc, inv_A,
                      cm, cp, cs, limiter, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap,
                      kbuf, dbuf, fbuf):
    """Cells [b0, b0 + m) of one SSP-RK stage; geo 0 = area-weighted MUSCL, 1 = planar MUSCL,
    2 = wb2 (a compile-time constant in the three drivers below).

    Carries: d_c = slope increment of cell b0, f_c = F_{b0-1/2} (both ignored for b0 = 0, where
    the exit flux is computed). Returns (slope increment of cell b0 + m, F_{b0-1/2},
    F_{b0+m-1/2}); the last block's F is the inlet flux. Same arithmetic as
    :func:`_muscl_stage_impl` and :func:`wb2_stage` (wb2: wqm = w q_max); reads
    src[b0 .. b0 + m + 1] only.
    Indices in the cell loops are cast to unsigned (``_u``): a signed index gets numba's
    negative-index wraparound, which LLVM cannot always prove away, and then does not vectorise
    (~6x slower loops). wb2 (geo 2) is :func:`_wb2_block` (its carry d_c is a face value, not a
    slope).
    """
    if geo == 2:
        return _wb2_block(src, dst, u0, mode, a0, a1, dt, b0, m, d_c, f_c, w, wqm, wc, inv_A,
                          cm, cp, cs, limiter, kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap,
                          kbuf, dbuf, fbuf)
    n = src.size
    c6 = fp[6]
    rm = fp[1]
    rc = fp[2]
    planar = geo == 1
    if b0 == 0:
        r0 = src[0]
        w0 = 1.0 if planar else w[0]
        f_c = _exit_flux(r0, demand(r0, kind, fp, tab), w0, exit_kind, q_cap, kind, fp, tab)
        d_c = 0.0
    f_first = f_c
    dbuf[0] = d_c
    fbuf[0] = f_c
    # slopes dbuf[k] = delta_{b0+k}, k = 1 .. m; interior cells 1 <= i <= n - 2 only
    kd = min(m + 1, n - 1 - b0)
    if limiter == 1:
        _fused_slopes(1, src, dbuf, b0, kd, cm, cp, cs)
    elif limiter == 0:
        _fused_slopes(0, src, dbuf, b0, kd, cm, cp, cs)
    else:
        _fused_slopes(2, src, dbuf, b0, kd, cm, cp, cs)
    for k in range(max(kd, 1), m + 1):
        dbuf[_u(k)] = 0.0
    # face fluxes fbuf[k] = F_{b0+k-1/2}, interior faces 1 <= j <= n - 1
    kf = min(m + 1, n - b0)
    if kind == 0:
        for k in range(1, kf):
            j = _u(b0 + k)
            jm = _u(b0 + k - 1)
            up = min(src[j] - dbuf[_u(k)], rc)
            dn = max(src[jm] + dbuf[_u(k - 1)], rc)
            g = min(c6 * up * (rm - up), c6 * dn * (rm - dn))
            fbuf[_u(k)] = g if planar else w[j] * g
    else:
        for k in range(1, kf):
            j = _u(b0 + k)
            jm = _u(b0 + k - 1)
            g = min(demand(src[j] - dbuf[_u(k)], kind, fp, tab), supply(src[jm] + dbuf[_u(k - 1)], kind, fp, tab))
            fbuf[_u(k)] = g if planar else w[j] * g
    if b0 + m == n:
        f_in = 0.0
        if inlet_kind == 0:
            rl = src[n - 1]
            g = min(demand(rho_in, kind, fp, tab), supply(rl, kind, fp, tab))
            f_in = g if planar else w[n] * g
        fbuf[m] = f_in
    # update
    if mode == 0:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = a1 * (src[i] + dt * inv_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)]))
    elif mode == 1:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = a0 * dst[i] + a1 * (src[i] + dt * inv_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)]))
    else:
        for k in range(m):
            i = _u(b0 + k)
            dst[i] = a0 * u0[i] + a1 * (src[i] + dt * inv_A[i] * (fbuf[_u(k + 1)] - fbuf[_u(k)]))
    return dbuf[m], f_first, fbuf[m]


@njit(cache=True)
def _rk_fused_impl(geo, rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                   kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf):
    """n_steps of SSP-RK2/RK3 (Shu-Osher form), stages pipelined block by block.

    geo: 0 area-weighted MUSCL (polar, channel), 1 planar MUSCL (w, inv_w, wc unused), 2 wb2 (inv_w
    unused: the faces use w q_max, computed here once per call).
    Sweep t runs stage 1 on block t, stage 2 on block t - 1 (and stage 3 on block t - 2): a block
    of stage s reads its source over [b0, b0 + B + 1], which stage s - 1 (one block ahead) has
    finished earlier in the same sweep if B >= 2, and overwrites only old values that no stage
    needs any more (a later block never reads below its b0: the carries stand in). kbuf, dbuf, fbuf:
    (rk, B + 2) work arrays (one row per stage), B = FUSED_BLOCK >= 2. Boundary transfers use the
    RK weights as :func:`_rk_impl`. Returns (int F_in dt, int F_out dt). rho, u1, u2 must be
    distinct arrays.
    """
    n = rho.size
    B = dbuf.shape[1] - 2
    if B < 2:
        raise ValueError("fused kernels: blocks of at least 2 cells (work arrays of shape (rk, B + 2))")
    nb = (n + B - 1) // B
    acc_in = 0.0
    c_in = 0.0
    acc_out = 0.0
    c_out = 0.0
    if rk == 2:
        a0s = (0.0, 0.5, 0.0)
        a1s = (1.0, 0.5, 0.0)
    else:
        a0s = (0.0, 0.75, 1.0 / 3.0)
        a1s = (1.0, 0.25, 2.0 / 3.0)
    d_c = np.zeros(3)
    f_c = np.zeros(3)
    # wb2 updates with dt / A_i precomputed (the same product as the reference's dt * inv_A[i]):
    # one multiplication less per cell and stage, measured ~5 % (MUSCL: unchanged)
    dt_A = dt * inv_A if geo == 2 else inv_A
    # wb2 face fluxes min(w q_max, K face values) (w distributed, as in wb2_stage): w q_max once per call
    wqm = w * fp[3] if geo == 2 else inv_A
    f_out = np.zeros(3)
    f_in = np.zeros(3)
    for _ in range(n_steps):
        for t in range(nb + rk - 1):
            for s in range(rk):
                blk = t - s
                if blk < 0 or blk >= nb:
                    continue
                b0 = blk * B
                m = min(B, n - b0)
                if s == 0:
                    src, dst, u0, mode = rho, u1, rho, 0
                elif s == rk - 1:
                    src, dst, u0, mode = (u1 if rk == 2 else u2), rho, rho, 1
                else:
                    src, dst, u0, mode = u1, u2, rho, 2
                d_new, f_lo, f_hi = _fused_block_impl(geo, src, dst, u0, mode, a0s[s], a1s[s], dt, b0, m,
                                                 d_c[s], f_c[s], w, wqm, wc, dt_A, cm, cp, cs, limiter,
                                                 kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap,
                                                 kbuf[s], dbuf[s], fbuf[s])
                if blk == 0:
                    f_out[s] = f_lo
                if blk == nb - 1:
                    f_in[s] = f_hi
                d_c[s] = d_new
                f_c[s] = f_hi
        if rk == 2:
            fin = 0.5 * (f_in[0] + f_in[1])
            fout = 0.5 * (f_out[0] + f_out[1])
        else:
            fin = (f_in[0] + f_in[1]) / 6.0 + (2.0 / 3.0) * f_in[2]
            fout = (f_out[0] + f_out[1]) / 6.0 + (2.0 / 3.0) * f_out[2]
        acc_in, c_in = _kahan(acc_in, c_in, dt * fin)
        acc_out, c_out = _kahan(acc_out, c_out, dt * fout)
    return acc_in, acc_out


# One compiled driver per specialisation; the block body is left for LLVM to inline at its single
# call site (measured: the same speed as numba-level inlining, which compiled far slower).
@njit(cache=True)
def rk_steps_muscl_fused(rho, u1, u2, w, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                         kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf):
    """Fused SSP-RK MUSCL steps, area-weighted (polar or channel); same results as :func:`rk_steps_muscl`."""
    return _rk_fused_impl(0, rho, u1, u2, w, w, w, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                          kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf)


@njit(cache=True)
def rk_steps_muscl_planar_fused(rho, u1, u2, inv_dx, cm, cp, cs, limiter, rk, dt, n_steps,
                                kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf):
    """Fused SSP-RK MUSCL steps, planar (no width arrays); same results as :func:`rk_steps_muscl_planar`."""
    return _rk_fused_impl(1, rho, u1, u2, inv_dx, inv_dx, inv_dx, inv_dx, cm, cp, cs, limiter, rk, dt, n_steps,
                          kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf)


@njit(cache=True)
def rk_steps_wb2_fused(rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                       kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf):
    """Fused SSP-RK steps of the second-order well-balanced scheme; same results as :func:`rk_steps_wb2`."""
    return _rk_fused_impl(2, rho, u1, u2, w, inv_w, wc, inv_A, cm, cp, cs, limiter, rk, dt, n_steps,
                          kind, fp, tab, inlet_kind, rho_in, exit_kind, q_cap, kbuf, dbuf, fbuf)
