"""Compiled (numba) kernels of the social-force model (Helbing, Farkas & Vicsek, Nature 407, 487, 2000).

One kernel (``advance``) is compiled per effect mask by :func:`kernels`: the
flags are closure constants, so an effect that is off is removed from the machine code (not
multiplied by zero). Each variant is cached on disk (numba keys the cache on the closure values).

Layout of the float parameter vector ``par`` (indices ``P_*``) and of ``diag`` (``D_*``) is fixed
here and used by :mod:`discrete.social_force`. Agent status: 0 waiting to enter, 1 in the room,
2 passed the exit line (still simulated until ``removal`` metres downstream), 3 removed.

Entries (:func:`admit_entries`, at the start of every step): a person due at t > 0 whose disc
would overlap anybody present (d < r_i + r_j + entry_gap) is held back and retried every step;
the start configuration (t_enter = 0) is placed as given. Walls: a step that would carry a
centre across a wall segment is undone (the person stays put, its velocity component normal to
that wall is removed) and counted, so walls cannot be tunnelled.

Integration (per step, dt from :func:`advance`'s stiffness control):

    v_{n+1} = v0 e + (v_n - v0 e) phi + (F_n / m) tau (1 - phi),   phi = exp(-dt / tau)
    x_{n+1} = x_n + dt v_{n+1}

i.e. the linear driving term m (v0 e - v)/tau is integrated exactly (free walking has no step
error) and the contact forces F_n with semi-implicit (symplectic) Euler; fluctuations are the
exact Ornstein-Uhlenbeck increment of a white-noise force of strength ``noise`` (N s^1/2).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["kernels", "build_cells", "admit_entries", "seed_numba_rng", "body_extent", "N_PAR", "N_DIAG", "N_TURN"]

WAITING, ACTIVE, EXITED, REMOVED = 0, 1, 2, 3

# par indices
P_TAU, P_A, P_B, P_K, P_KAPPA, P_CUTOFF, P_DTMAX, P_SAFETY, P_MAXDISP, P_NOISE, P_REMOVAL, P_LOOK = range(12)
P_CX, P_CY, P_UX, P_UY, P_NX, P_NY, P_HALFW, P_GX0, P_GY0, P_GH, P_DTFIX = range(12, 23)
P_ENTRY_GAP, P_RMAX = 23, 24
P_AW, P_BW = 25, 26  # wall repulsion strength and range (the paper: = A, B)
P_LAMBDA = 27  # anisotropy lambda of the psychological force (Helbing & Molnar 1995); 1 = isotropic
P_DT_ELLIPSE = 28  # look-ahead time Delta t of the elliptical specification II (Johansson et al. 2007)
P_RX0, P_RY0, P_RH = 29, 30, 31  # route grid (geodesic): centre of node (0, 0) and spacing
P_TURN_F, P_TURN_TAU = 32, 33  # turning: squeeze of a full turn (N), relaxation time of the torso (s)
P_TURN_SOCIAL = 34  # turning: 1 = the psychological repulsion sees the ellipses, 0 = the shoulders' discs
N_PAR = 35
# columns of the turning state T (n, 9): half depth a_i (m), turn angle theta_i (rad), facing f_i,
# the lateral contact pushes towards +e_perp and -e_perp (N) at this step, the turn target, and the
# two pushes averaged over the last turn_tau (a body wedged between two jambs touches them by turns)
T_HALF_DEPTH, T_ANGLE, T_FX, T_FY, T_SQ_POS, T_SQ_NEG, T_TARGET, T_PUSH_POS, T_PUSH_NEG = range(9)
N_TURN = 9
#: Largest turn of the torso against the walking direction (rad): sideways.
TURN_MAX = 0.5 * math.pi
# diag indices
(D_OVL_PAIR, D_OVL_WALL, D_VMAX, D_FMAX, D_DTMIN, D_DTMAX, D_DTSUM, D_STEPS, D_CROSS, D_LIM_STIFF,
 D_LIM_DISP, D_LIM_MAX, D_NONFINITE, D_AGENT_STEPS, D_PERSON_SECONDS,
 D_DELAYED, D_DELAY_SUM, D_DELAY_MAX, D_T_1KN, D_PT_1KN, D_LOADMAX, D_PT_TURNED, D_TURN_MAX) = range(23)
N_DIAG = 23
#: Force (N) whose exceedance time the diagnostics report (D_T_1KN: time with anybody above it,
#: D_PT_1KN: person-seconds above it).
F_REPORT = 1000.0


@njit(cache=True)
def seed_numba_rng(seed):
    """Seed numba's own generator (used by the fluctuation force) in this thread."""
    np.random.seed(seed)


@njit(cache=True)
def build_cells(pos, status, x0, y0, h, ncx, ncy, cell_start, cell_items, cell_fill, active):
    """Counting-sort cell list of the agents with status 1 or 2; returns their number.

    Agents outside the grid are clamped into the border cells: clamping never separates two
    agents closer than ``h`` by more than one cell, so the neighbour stencil stays complete.
    """
    n = pos.shape[0]
    ncell = ncx * ncy
    for c in range(ncell + 1):
        cell_start[c] = 0
    n_act = 0
    for i in range(n):
        s = status[i]
        if s == 1 or s == 2:
            fx = (pos[i, 0] - x0) / h
            fy = (pos[i, 1] - y0) / h
            cx = 0
            if fx >= ncx:
                cx = ncx - 1
            elif fx >= 0.0:
                cx = int(fx)
            cy = 0
            if fy >= ncy:
                cy = ncy - 1
            elif fy >= 0.0:
                cy = int(fy)
            c = cx + ncx * cy
            cell_fill[i] = c  # cell of agent i (reused below as a cursor array)
            cell_start[c + 1] += 1
            active[n_act] = i
            n_act += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    # cursor per cell: reuse the tail of cell_items? keep a separate pass with a running count
    for a in range(n_act):
        i = active[a]
        c = cell_fill[i]
        cell_items[cell_start[c]] = i
        cell_start[c] += 1
    # cell_start now holds the end of each cell: shift back to starts
    for c in range(ncell, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0
    return n_act


@njit(cache=True, inline="always")
def _seg_param(px, py, ax, ay, bx, by):
    ex = bx - ax
    ey = by - ay
    t = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    return t


@njit(cache=True, inline="always")
def _cross(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _step_crosses(p1x, p1y, p2x, p2y, q1x, q1y, q2x, q2y):
    """Whether a step p1 -> p2 that starts strictly on one side of the wall segment q1q2 ends on
    it or beyond, through the segment (its ends included): the steps that are undone."""
    d1 = _cross(q1x, q1y, q2x, q2y, p1x, p1y)
    d2 = _cross(q1x, q1y, q2x, q2y, p2x, p2y)
    if not ((d1 > 0.0 and d2 <= 0.0) or (d1 < 0.0 and d2 >= 0.0)):
        return False
    d3 = _cross(p1x, p1y, p2x, p2y, q1x, q1y)
    d4 = _cross(p1x, p1y, p2x, p2y, q2x, q2y)
    return (d3 >= 0.0 and d4 <= 0.0) or (d3 <= 0.0 and d4 >= 0.0)


@njit(cache=True)
def admit_entries(pos, rad, status, t_enter, wait_order, wait_ptr, held, entered, t_in, par, ig,
                  cell_start, cell_items, cell_fill, active, diag, t):
    """Let in the people due at time t whose spot is free.

    wait_order: everybody by entry time; wait_ptr[0]: the next one not yet due; held[:wait_ptr[1]]:
    people due but held back (in order of entry time). A person due at t_enter > 0 enters only if
    its disc is free of everybody present (status 1 or 2) and of those let in before it in this
    call: d >= r_i + r_j + entry_gap; else it stays held (status 0) and is retried at the next
    call. The start configuration (t_enter <= 0) is placed as given (overlaps included). t_in:
    actual entry times. Returns the number still held."""
    n_wait = wait_order.shape[0]
    ptr = wait_ptr[0]
    nh = wait_ptr[1]
    while ptr < n_wait and t_enter[wait_order[ptr]] <= t:
        i = wait_order[ptr]
        if t_enter[i] <= 0.0:
            status[i] = 1
            t_in[i] = t
        else:
            held[nh] = i
            nh += 1
        ptr += 1
    wait_ptr[0] = ptr
    if nh == 0:
        wait_ptr[1] = 0
        return 0
    gap = par[P_ENTRY_GAP]
    h = par[P_GH]
    x0 = par[P_GX0]
    y0 = par[P_GY0]
    ncx = ig[0]
    ncy = ig[1]
    # people present at their current positions; candidates use the same clamped cells
    build_cells(pos, status, x0, y0, h, ncx, ncy, cell_start, cell_items, cell_fill, active)
    keep = 0
    n_in = 0
    for q in range(nh):
        i = held[q]
        xi = pos[i, 0]
        yi = pos[i, 1]
        ri = rad[i]
        free = True
        for a in range(n_in):
            j = entered[a]
            dx = xi - pos[j, 0]
            dy = yi - pos[j, 1]
            rr = ri + rad[j] + gap
            if dx * dx + dy * dy < rr * rr:
                free = False
                break
        if free:
            reach = int((ri + par[P_RMAX] + gap) / h) + 1
            fx = (xi - x0) / h
            fy = (yi - y0) / h
            gx = 0
            if fx >= ncx:
                gx = ncx - 1
            elif fx >= 0.0:
                gx = int(fx)
            gy = 0
            if fy >= ncy:
                gy = ncy - 1
            elif fy >= 0.0:
                gy = int(fy)
            for cy in range(max(gy - reach, 0), min(gy + reach + 1, ncy)):
                for cx in range(max(gx - reach, 0), min(gx + reach + 1, ncx)):
                    c = cx + ncx * cy
                    for p in range(cell_start[c], cell_start[c + 1]):
                        j = cell_items[p]
                        dx = xi - pos[j, 0]
                        dy = yi - pos[j, 1]
                        rr = ri + rad[j] + gap
                        if dx * dx + dy * dy < rr * rr:
                            free = False
                            break
                    if not free:
                        break
                if not free:
                    break
        if free:
            status[i] = 1
            t_in[i] = t
            entered[n_in] = i
            n_in += 1
            delay = t - t_enter[i]
            if delay > 1e-9:
                diag[D_DELAYED] += 1.0
                diag[D_DELAY_SUM] += delay
                if delay > diag[D_DELAY_MAX]:
                    diag[D_DELAY_MAX] = delay
        else:
            held[keep] = i
            keep += 1
    wait_ptr[1] = keep
    return keep


@njit(cache=True)
def place_rsa(cand, radii, poly, walls, clearance, cx, cy, nx, ny, x0, y0, h, ncx, ncy, out):
    """Random sequential adsorption: accept candidate points (in order) inside the polygon,
    upstream of the door, r + clearance from every wall and not overlapping accepted bodies;
    body k gets radius radii[k]. Returns the number placed."""
    n = radii.shape[0]
    head = np.full(ncx * ncy, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    placed = 0
    nv = poly.shape[0]
    M = walls.shape[0]
    for c in range(cand.shape[0]):
        if placed == n:
            break
        px = cand[c, 0]
        py = cand[c, 1]
        r = radii[placed]
        if (px - cx) * nx + (py - cy) * ny > -r:
            continue
        inside = False
        for a in range(nv):
            ax = poly[a, 0]
            ay = poly[a, 1]
            bx = poly[(a + 1) % nv, 0]
            by = poly[(a + 1) % nv, 1]
            if (ay > py) != (by > py):
                if px < ax + (py - ay) * (bx - ax) / (by - ay):
                    inside = not inside
        if not inside:
            continue
        ok = True
        lim = r + clearance
        for s in range(M):
            t = _seg_param(px, py, walls[s, 0], walls[s, 1], walls[s, 2], walls[s, 3])
            qx = walls[s, 0] + t * (walls[s, 2] - walls[s, 0]) - px
            qy = walls[s, 1] + t * (walls[s, 3] - walls[s, 1]) - py
            if qx * qx + qy * qy < lim * lim:
                ok = False
                break
        if not ok:
            continue
        gx = min(max(int((px - x0) / h), 0), ncx - 1)
        gy = min(max(int((py - y0) / h), 0), ncy - 1)
        for ix in range(max(gx - 1, 0), min(gx + 2, ncx)):
            for iy in range(max(gy - 1, 0), min(gy + 2, ncy)):
                j = head[ix + ncx * iy]
                while j >= 0:
                    dx = out[j, 0] - px
                    dy = out[j, 1] - py
                    rr = r + radii[j]
                    if dx * dx + dy * dy < rr * rr:
                        ok = False
                        break
                    j = nxt[j]
                if not ok:
                    break
            if not ok:
                break
        if not ok:
            continue
        out[placed, 0] = px
        out[placed, 1] = py
        cell = gx + ncx * gy
        nxt[placed] = head[cell]
        head[cell] = placed
        placed += 1
    return placed


_CACHE: dict = {}


def kernels(repulsion: bool, body_force: bool, friction: bool, walls: bool, fluctuations: bool,
            anisotropy: bool = False, elliptical: bool = False, geodesic: bool = False, turning: bool = False):
    """``advance`` compiled for one effect mask (flags are compile-time constants); with
    ``max_steps = 0`` it only evaluates the forces at the current state. ``anisotropy``,
    ``elliptical``, ``geodesic`` and ``turning`` off are the isotropic circular kernel aiming at the
    exit line, code path for code path."""
    key = (bool(repulsion), bool(body_force), bool(friction), bool(walls), bool(fluctuations), bool(anisotropy),
           bool(elliptical), bool(geodesic), bool(turning))
    if key not in _CACHE:
        _CACHE[key] = _make(*key)
    return _CACHE[key]


@njit(cache=True, inline="always")
def body_extent(a, b, fx, fy, nx, ny):
    """Extent of a body along the unit direction n: the support function of the ellipse with
    half-axis a along its facing f and b across it,

        rho(n) = sqrt(a^2 (n . f)^2 + b^2 (n . f_perp)^2),   f_perp = (-f_y, f_x),

    i.e. the largest x . n over the ellipse centred at 0 (a flat wall with normal n touches it at
    distance rho(n)); a = b is the disc of radius b."""
    c = nx * fx + ny * fy
    s = ny * fx - nx * fy
    return math.sqrt(a * a * c * c + b * b * s * s)


@njit(cache=True, inline="always")
def _forces(REP, BODY, FRIC, WALLS, ANISO, ELLIPT, TURN, pos, vel, rad, status, walls, vert_of, vstart, vseg, par, ig,
           cell_start, cell_items, cell_fill, active, F, K, G, dmin, diag, E, T):
    """Interaction forces F (pairs + walls) on the agents in the room, their stiffness sums
    K = sum of d|f_n|/dd (N/m) and overlap sums G = sum of g (m), and the distance to the
    nearest wall dmin. Returns the number of agents in the room.

    ANISO: the psychological force of j on i is weighted by w(phi_ij) = lambda + (1 - lambda)
    (1 + cos phi_ij)/2, phi_ij the angle between i's desired direction E[i] and the direction
    from i to j (Helbing & Molnar, PRE 51, 4282, 1995): people react less to those behind them.
    Body force and friction (contact) stay symmetric; walls stay isotropic.

    ELLIPT: the psychological force is the elliptical specification II of Johansson, Helbing &
    Shukla (Adv. Complex Syst. 10, 271, 2007): with d = x_i - x_j and y = (v_j - v_i) Delta t,
    2 b = sqrt((|d| + |d - y|)^2 - |y|^2) (the semi-minor axis of the ellipse through x_i with foci
    x_j and x_j + y), and f_ij = A exp((r_ij - b)/B) grad_d b, grad_d b = (|d| + |d - y|)/(4 b)
    (d/|d| + (d - y)/|d - y|). b = |d| at y = 0 (the circular force); f_ji = -f_ij before the
    anisotropy weight. The body force and friction stay on the centre distance. E[:, 2] gets the
    velocity coupling |df/dv| ~ (e/B) |grad b| Delta t of each person (a damping, for the step control). The cut-off is on
    |d|: b < |d| for people closing in, so a long look-ahead needs a longer ``cutoff``.

    TURN: bodies are ellipses, half-breadth r_i across the facing f_i = T[i, T_FX:T_FY+1] and
    half-depth a_i = T[i, T_HALF_DEPTH] along it; in every pair and wall term the radius sum r_i + r_j
    (r_i) becomes rho_i(n_ij) + rho_j(n_ij) (rho_i(n_iW)) of :func:`body_extent`. For a flat wall this
    is the exact penetration; for two ellipses the separating-axis gap along the centre line (an
    upper bound of the true overlap at oblique angles: contact a little early, never late). The
    psychological repulsion A exp(. / B) uses the same extents if par[P_TURN_SOCIAL] = 1, else the
    discs of the shoulders r_i + r_j (a private sphere, not a body: only contacts see the shape). The
    contact forces k g n are also summed by the side they push from, relative to i's desired
    direction e_i = E[i]: T[i, T_SQ_POS] = sum max(0, k g n . e_perp), T[i, T_SQ_NEG] = sum
    max(0, -k g n . e_perp) (the lateral squeeze that turns the torso, :func:`_turn_target`)."""
    A = par[P_A]
    B = par[P_B]
    Aw = par[P_AW]
    Bw = par[P_BW]
    kk = par[P_K]
    kap = par[P_KAPPA]
    lam = par[P_LAMBDA]
    dte = par[P_DT_ELLIPSE]
    cut = par[P_CUTOFF]
    cut2 = cut * cut
    soc = par[P_TURN_SOCIAL] > 0.5  # turning: the repulsion sees the ellipses too (else the shoulders' discs)
    ncx = ig[0]
    ncy = ig[1]
    n_act = build_cells(pos, status, par[P_GX0], par[P_GY0], par[P_GH], ncx, ncy,
                        cell_start, cell_items, cell_fill, active)
    for a in range(n_act):
        i = active[a]
        F[i, 0] = 0.0
        F[i, 1] = 0.0
        K[i] = 0.0
        G[i] = 0.0
        dmin[i] = np.inf
        if ELLIPT:
            E[i, 2] = 0.0
        if TURN:
            T[i, T_SQ_POS] = 0.0
            T[i, T_SQ_NEG] = 0.0
    ovl_p = diag[D_OVL_PAIR]
    if REP or BODY or FRIC:
        for cy in range(ncy):
            for cx in range(ncx):
                c = cx + ncx * cy
                s0 = cell_start[c]
                s1 = cell_start[c + 1]
                for p in range(s0, s1):
                    i = cell_items[p]
                    xi = pos[i, 0]
                    yi = pos[i, 1]
                    ri = rad[i]
                    vxi = vel[i, 0]
                    vyi = vel[i, 1]
                    fxi = 0.0
                    fyi = 0.0
                    ki = 0.0
                    gi = 0.0
                    # half stencil: rest of own cell, then 4 forward neighbour cells
                    for nb in range(5):
                        if nb == 0:
                            q0 = p + 1
                            q1 = s1
                        else:
                            if nb == 1:
                                ox = 1
                                oy = 0
                            elif nb == 2:
                                ox = -1
                                oy = 1
                            elif nb == 3:
                                ox = 0
                                oy = 1
                            else:
                                ox = 1
                                oy = 1
                            nx_ = cx + ox
                            ny_ = cy + oy
                            if nx_ < 0 or nx_ >= ncx or ny_ >= ncy:
                                continue
                            c2 = nx_ + ncx * ny_
                            q0 = cell_start[c2]
                            q1 = cell_start[c2 + 1]
                        for q in range(q0, q1):
                            j = cell_items[q]
                            dx = xi - pos[j, 0]
                            dy = yi - pos[j, 1]
                            d2 = dx * dx + dy * dy
                            if d2 >= cut2:
                                continue
                            if d2 > 1e-24:
                                d = math.sqrt(d2)
                                nxx = dx / d
                                nyy = dy / d
                            else:  # coincident centres: any fixed direction keeps the force finite
                                d = 0.0
                                nxx = 1.0
                                nyy = 0.0
                            if TURN:  # the ellipses' extents along the centre line
                                rsum = (body_extent(T[i, T_HALF_DEPTH], ri, T[i, T_FX], T[i, T_FY], nxx, nyy)
                                        + body_extent(T[j, T_HALF_DEPTH], rad[j], T[j, T_FX], T[j, T_FY], nxx, nyy))
                                rs = rsum if soc else ri + rad[j]
                            else:
                                rsum = ri + rad[j]
                                rs = rsum
                            gap = rsum - d
                            gs = rs - d  # the repulsion's gap (= gap unless it keeps the discs)
                            fn = 0.0
                            st = 0.0
                            rep_i = 0.0
                            rep_j = 0.0
                            gbx = nxx
                            gby = nyy
                            gmag = 1.0
                            if REP:
                                if ELLIPT:
                                    yx = (vel[j, 0] - vxi) * dte
                                    yy = (vel[j, 1] - vyi) * dte
                                    ex_ = dx - yx
                                    ey_ = dy - yy
                                    de = math.sqrt(ex_ * ex_ + ey_ * ey_)
                                    sd = d + de
                                    b2 = 0.25 * (sd * sd - (yx * yx + yy * yy))
                                    bb = math.sqrt(b2) if b2 > 0.0 else 0.0
                                    if bb > 1e-9 * (sd + 1e-12) and de > 1e-12 and d > 1e-12:
                                        c4 = sd / (4.0 * bb)
                                        gbx = c4 * (nxx + ex_ / de)
                                        gby = c4 * (nyy + ey_ / de)
                                        gmag = math.sqrt(gbx * gbx + gby * gby)
                                    # else (x_i on the segment from x_j to x_j + y, or coincident):
                                    # grad b has no direction; the centre line keeps it finite
                                    e = A * math.exp((rs - bb) / B)
                                else:
                                    e = A * math.exp(gs / B)
                                if ANISO:
                                    # cos phi: i looks towards j along -n, j looks towards i along +n
                                    rep_i = e * (lam + (1.0 - lam) * 0.5 * (1.0 - (nxx * E[i, 0] + nyy * E[i, 1])))
                                    rep_j = e * (lam + (1.0 - lam) * 0.5 * (1.0 + (nxx * E[j, 0] + nyy * E[j, 1])))
                                elif ELLIPT:
                                    rep_i = e
                                    rep_j = e
                                else:
                                    fn += e
                                    st += e / B
                            if gap > 0.0:
                                if gap > ovl_p:
                                    ovl_p = gap
                                # overlap sums: the friction's step limit and the contact load k sum g
                                gi += gap
                                G[j] += gap
                                if TURN:
                                    # the contact push k g n on i (and -k g n on j), by the side it comes from
                                    li = kk * gap * (nyy * E[i, 0] - nxx * E[i, 1])
                                    lj = -kk * gap * (nyy * E[j, 0] - nxx * E[j, 1])
                                    if li > 0.0:
                                        T[i, T_SQ_POS] += li
                                    else:
                                        T[i, T_SQ_NEG] -= li
                                    if lj > 0.0:
                                        T[j, T_SQ_POS] += lj
                                    else:
                                        T[j, T_SQ_NEG] -= lj
                                if BODY:
                                    fn += kk * gap
                                    st += kk
                                if FRIC:
                                    tx = -nyy
                                    ty = nxx
                                    dvt = (vel[j, 0] - vxi) * tx + (vel[j, 1] - vyi) * ty
                                    ft = kap * gap * dvt
                                    fxi += ft * tx
                                    fyi += ft * ty
                                    F[j, 0] -= ft * tx
                                    F[j, 1] -= ft * ty
                            if ELLIPT:
                                fxi += fn * nxx + rep_i * gbx
                                fyi += fn * nyy + rep_i * gby
                                F[j, 0] -= fn * nxx + rep_j * gbx
                                F[j, 1] -= fn * nyy + rep_j * gby
                                ki += st + rep_i * gmag / B
                                K[j] += st + rep_j * gmag / B
                                # the force depends on the velocities through y: a damping of about
                                # |df/dv| <= (e/B) |grad b| dt for the step control
                                E[i, 2] += rep_i * gmag * dte / B
                                E[j, 2] += rep_j * gmag * dte / B
                            elif ANISO:
                                fxi += (fn + rep_i) * nxx
                                fyi += (fn + rep_i) * nyy
                                F[j, 0] -= (fn + rep_j) * nxx
                                F[j, 1] -= (fn + rep_j) * nyy
                                ki += st + rep_i / B
                                K[j] += st + rep_j / B
                            else:
                                fxi += fn * nxx
                                fyi += fn * nyy
                                F[j, 0] -= fn * nxx
                                F[j, 1] -= fn * nyy
                                ki += st
                                K[j] += st
                    F[i, 0] += fxi
                    F[i, 1] += fyi
                    K[i] += ki
                    G[i] += gi
    diag[D_OVL_PAIR] = ovl_p
    if WALLS:
        M = walls.shape[0]
        ovl_w = diag[D_OVL_WALL]
        for a in range(n_act):
            i = active[a]
            xi = pos[i, 0]
            yi = pos[i, 1]
            ri = rad[i]
            dm = np.inf
            fxi = 0.0
            fyi = 0.0
            ki = 0.0
            gi = 0.0
            for s in range(M):
                ax = walls[s, 0]
                ay = walls[s, 1]
                bx = walls[s, 2]
                by = walls[s, 3]
                t = _seg_param(xi, yi, ax, ay, bx, by)
                qx = ax + t * (bx - ax)
                qy = ay + t * (by - ay)
                dx = xi - qx
                dy = yi - qy
                d2 = dx * dx + dy * dy
                if d2 < dm:
                    dm = d2
                if d2 >= cut2:
                    continue
                if t <= 0.0 or t >= 1.0:
                    # vertex contact: a vertex shared by several segments is one contact, and it
                    # is only a contact if it is the nearest point of every segment meeting there
                    # (else a neighbouring segment carries the contact in its interior)
                    v = vert_of[s, 0] if t <= 0.0 else vert_of[s, 1]
                    skip = False
                    for qq in range(vstart[v], vstart[v + 1]):
                        s2 = vseg[qq]
                        if s2 == s:
                            continue
                        t2 = _seg_param(xi, yi, walls[s2, 0], walls[s2, 1], walls[s2, 2], walls[s2, 3])
                        at_v = (t2 <= 0.0) if vert_of[s2, 0] == v else (t2 >= 1.0)
                        if (not at_v) or s2 < s:
                            skip = True
                            break
                    if skip:
                        continue
                if d2 > 1e-24:
                    d = math.sqrt(d2)
                    nxx = dx / d
                    nyy = dy / d
                else:
                    d = 0.0
                    nxx = -(by - ay)
                    nyy = bx - ax
                    ln = math.sqrt(nxx * nxx + nyy * nyy)
                    nxx /= ln
                    nyy /= ln
                if TURN:  # exact for a flat wall: the ellipse reaches rho(n) towards it
                    gap = body_extent(T[i, T_HALF_DEPTH], ri, T[i, T_FX], T[i, T_FY], nxx, nyy) - d
                    gs = gap if soc else ri - d
                else:
                    gap = ri - d
                    gs = gap
                fn = 0.0
                st = 0.0
                if REP:
                    e = Aw * math.exp(gs / Bw)
                    fn += e
                    st += e / Bw
                if gap > 0.0:
                    if gap > ovl_w:
                        ovl_w = gap
                    gi += gap
                    if TURN:
                        li = kk * gap * (nyy * E[i, 0] - nxx * E[i, 1])
                        if li > 0.0:
                            T[i, T_SQ_POS] += li
                        else:
                            T[i, T_SQ_NEG] -= li
                    if BODY:
                        fn += kk * gap
                        st += kk
                    if FRIC:
                        # the paper's sign: -kappa g (v_i . t_iW) t_iW (JuPedSim 1.4 has +)
                        tx = -nyy
                        ty = nxx
                        vt = vel[i, 0] * tx + vel[i, 1] * ty
                        fxi -= kap * gap * vt * tx
                        fyi -= kap * gap * vt * ty
                fxi += fn * nxx
                fyi += fn * nyy
                ki += st
            F[i, 0] += fxi
            F[i, 1] += fyi
            K[i] += ki
            G[i] += gi
            dmin[i] = math.sqrt(dm)
        diag[D_OVL_WALL] = ovl_w
    return n_act


@njit(cache=True, inline="always")
def route_direction(x, y, route, x0, y0, h):
    """Bilinear interpolation of the route grid's unit directions ``route`` (ny, nx, 2) at (x, y)
    (clamped to the grid), renormalised; (0, 0) where the field has no direction (|e| < 1e-3)."""
    ny = route.shape[0]
    nx = route.shape[1]
    fx = (x - x0) / h
    fy = (y - y0) / h
    if fx < 0.0:
        fx = 0.0
    elif fx > nx - 1.000001:
        fx = nx - 1.000001
    if fy < 0.0:
        fy = 0.0
    elif fy > ny - 1.000001:
        fy = ny - 1.000001
    i = int(fx)
    j = int(fy)
    a = fx - i
    b = fy - j
    w00 = (1.0 - a) * (1.0 - b)
    w10 = a * (1.0 - b)
    w01 = (1.0 - a) * b
    w11 = a * b
    ex = w00 * route[j, i, 0] + w10 * route[j, i + 1, 0] + w01 * route[j + 1, i, 0] + w11 * route[j + 1, i + 1, 0]
    ey = w00 * route[j, i, 1] + w10 * route[j, i + 1, 1] + w01 * route[j + 1, i, 1] + w11 * route[j + 1, i + 1, 1]
    nn = math.sqrt(ex * ex + ey * ey)
    if nn > 1e-3:
        return ex / nn, ey / nn
    return 0.0, 0.0


@njit(cache=True, inline="always")
def _desired(GEO, i, pos, rad, status, par, route):
    """Desired direction e_i: straight on once past the line; before it, with GEO the route field's
    direction (:mod:`discrete.routing`: -grad of the geodesic distance to the exit line; where the
    field has none, the rule below), else towards the door (nearest point of the door shrunk by the
    body radius, ``door_lookahead`` metres beyond the line)."""
    cx = par[P_CX]
    cy = par[P_CY]
    ux = par[P_UX]
    uy = par[P_UY]
    nx = par[P_NX]
    ny = par[P_NY]
    x = pos[i, 0]
    y = pos[i, 1]
    rx = x - cx
    ry = y - cy
    if status[i] == 2 or rx * nx + ry * ny >= 0.0:
        return nx, ny
    if GEO:
        gx, gy = route_direction(x, y, route, par[P_RX0], par[P_RY0], par[P_RH])
        if gx != 0.0 or gy != 0.0:
            return gx, gy
    l = rx * ux + ry * uy
    lim = par[P_HALFW] - rad[i]
    if lim < 0.0:
        lim = 0.0
    if l > lim:
        l = lim
    elif l < -lim:
        l = -lim
    look = par[P_LOOK]
    dx = cx + l * ux + look * nx - x
    dy = cy + l * uy + look * ny - y
    dd = math.sqrt(dx * dx + dy * dy)
    if dd > 1e-9:
        return dx / dd, dy / dd
    return nx, ny


@njit(cache=True, inline="always")
def _turn_target(i, T, f_turn):
    """Turn target of person i from its lateral squeeze S_i = min(P+_i, P-_i), the smaller of the
    lateral contact pushes from its two sides averaged over the last tau_turn (T_PUSH_POS,
    T_PUSH_NEG: dP/dt = (p(t) - P)/tau_turn; a push from one side moves a body, pushes from both
    squeeze it, and a body wedged between two jambs touches them by turns):

        theta*_i = s_i (pi/2) min(1, S_i / F_turn),

    F_turn = ``turn_force`` (N). The sign s_i keeps the current turn; a body facing straight
    (theta_i = 0) turns the shoulder on the side pushing harder back (s_i = +1, counter-clockwise,
    when the push from the +e_perp side, P-, is the larger)."""
    sp = T[i, T_PUSH_POS]
    sn = T[i, T_PUSH_NEG]
    sq = sp if sp < sn else sn
    m = sq / f_turn
    if m > 1.0:
        m = 1.0
    th = T[i, T_ANGLE]
    if th > 1e-6:
        sg = 1.0
    elif th < -1e-6:
        sg = -1.0
    else:
        sg = 1.0 if sn >= sp else -1.0
    return sg * TURN_MAX * m


def _make(REP, BODY, FRIC, WALLS, NOISE, ANISO, ELLIPT, GEO, TURN):
    @njit(cache=True)
    def advance(pos, vel, rad, mass, v0, status, t_enter, wait_order, wait_ptr, held, entered, t_in, exit_t,
                walls, vert_of, vstart, vseg, par, ig,
                cell_start, cell_items, cell_fill, active, F, K, G, dmin, diag,
                t, t_stop, max_steps, E, route, T):
        """Advance from t towards t_stop by at most max_steps steps; returns the new time.

        Step size (stiffness control, docs/social_force.md): per agent omega_i^2 = 2 K_i / m_i and
        gamma_i = 2 kappa G_i / m_i + 1/tau (+ the elliptical force's velocity coupling
        E_i2 / m_i); semi-implicit Euler on x'' + gamma x' + omega^2 x = 0
        is stable for dt < h = 4 / (gamma + sqrt(gamma^2 + 4 omega^2)); dt = min(dt_max,
        safety * h over the worst agent, max_disp / v_max, time to the next stop or entry).
        A fixed step (par[P_DTFIX] > 0) replaces the control (for accuracy studies). ``route``:
        the desired directions of the route grid (GEO; :func:`_desired`).
        TURN (``T``: :data:`N_TURN` columns per person): the torso's turn angle theta_i against the
        desired direction e_i relaxes towards its target (:func:`_turn_target`) with the time
        tau_turn, exactly over a step, theta <- theta* + (theta - theta*) exp(-dt / tau_turn); the
        facing is f_i = R(theta_i) e_i. A turning body's surface moves at up to (r_i - a_i)
        |theta* - theta| / tau_turn, which the displacement limit counts with the speeds.
        Entries: :func:`admit_entries` at the start of every step. A step that would carry a
        centre across a wall segment is undone (position kept, normal velocity removed)."""
        tau = par[P_TAU]
        kap = par[P_KAPPA]
        dt_max = par[P_DTMAX]
        safety = par[P_SAFETY]
        maxdisp = par[P_MAXDISP]
        dtfix = par[P_DTFIX]
        noise = par[P_NOISE]
        removal = par[P_REMOVAL]
        cx = par[P_CX]
        cy = par[P_CY]
        ux = par[P_UX]
        uy = par[P_UY]
        nx = par[P_NX]
        ny = par[P_NY]
        halfw = par[P_HALFW]
        f_turn = par[P_TURN_F]
        tau_turn = par[P_TURN_TAU]
        M = walls.shape[0]
        n_wait = wait_order.shape[0]
        steps = 0
        forces_only = max_steps <= 0  # F, K, G, dmin at the current state, no step
        while t < t_stop and (steps < max_steps or forces_only):
            admit_entries(pos, rad, status, t_enter, wait_order, wait_ptr, held, entered, t_in, par, ig,
                          cell_start, cell_items, cell_fill, active, diag, t)
            ptr = wait_ptr[0]
            t_next_entry = t_enter[wait_order[ptr]] if ptr < n_wait else np.inf
            if ANISO or TURN:
                # desired directions of everybody in the room (or just past the line) before the forces
                for i in range(pos.shape[0]):
                    if status[i] == 1 or status[i] == 2:
                        E[i, 0], E[i, 1] = _desired(GEO, i, pos, rad, status, par, route)
                        if TURN:  # the facing: the desired direction turned by theta_i
                            cth = math.cos(T[i, T_ANGLE])
                            sth = math.sin(T[i, T_ANGLE])
                            T[i, T_FX] = cth * E[i, 0] - sth * E[i, 1]
                            T[i, T_FY] = sth * E[i, 0] + cth * E[i, 1]
            n_act = _forces(REP, BODY, FRIC, WALLS, ANISO, ELLIPT, TURN, pos, vel, rad, status, walls, vert_of, vstart,
                            vseg, par, ig, cell_start, cell_items, cell_fill, active, F, K, G, dmin, diag, E, T)
            if forces_only:
                return t
            if n_act == 0:
                # empty room: jump to the next entry (or the stop)
                t = t_next_entry if t_next_entry < t_stop else t_stop
                continue
            w2max = 0.0
            gmax = 0.0
            vmax = 0.0
            fmax = diag[D_FMAX]
            gsum_max = 0.0
            n_1kn = 0
            vturn = 0.0
            for a in range(n_act):
                i = active[a]
                if TURN:
                    tgt = _turn_target(i, T, f_turn)
                    T[i, T_TARGET] = tgt
                    vs = (rad[i] - T[i, T_HALF_DEPTH]) * abs(tgt - T[i, T_ANGLE]) / tau_turn
                    if vs > vturn:
                        vturn = vs
                im = 1.0 / mass[i]
                w2 = 2.0 * K[i] * im
                if w2 > w2max:
                    w2max = w2
                if FRIC or ELLIPT:
                    gm = 0.0
                    if FRIC:
                        gm += 2.0 * kap * G[i] * im
                    if ELLIPT:
                        gm += E[i, 2] * im
                    if gm > gmax:
                        gmax = gm
                sp = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1]
                if sp > vmax:
                    vmax = sp
                f2 = F[i, 0] * F[i, 0] + F[i, 1] * F[i, 1]
                if f2 > fmax:
                    fmax = f2
                if f2 > F_REPORT * F_REPORT:
                    n_1kn += 1
                if G[i] > gsum_max:
                    gsum_max = G[i]
            diag[D_FMAX] = fmax
            if BODY and par[P_K] * gsum_max > diag[D_LOADMAX]:
                diag[D_LOADMAX] = par[P_K] * gsum_max
            vmax = math.sqrt(vmax)
            if vmax > diag[D_VMAX]:
                diag[D_VMAX] = vmax
            if dtfix > 0.0:
                dt = dtfix
            else:
                gam = gmax + 1.0 / tau
                h = 4.0 / (gam + math.sqrt(gam * gam + 4.0 * w2max))
                dt = dt_max
                which = D_LIM_MAX
                if safety * h < dt:
                    dt = safety * h
                    which = D_LIM_STIFF
                if TURN:
                    if (vmax + vturn) * dt > maxdisp:
                        dt = maxdisp / (vmax + vturn)
                        which = D_LIM_DISP
                elif vmax * dt > maxdisp:
                    dt = maxdisp / vmax
                    which = D_LIM_DISP
                diag[which] += 1.0
            # land exactly on the stop / next entry (no sliver step left behind by round-off)
            t_lim = t_stop if t_stop < t_next_entry else t_next_entry
            snap = False
            if t + dt >= t_lim - 1e-9 * (1.0 + abs(t_lim)):
                dt = t_lim - t
                snap = True
            if dt <= 0.0:
                t = t_stop if t_next_entry >= t_stop else t_next_entry
                continue
            phi = math.exp(-dt / tau)
            c1 = tau * (1.0 - phi)
            sig = 0.0
            if NOISE:
                sig = noise * math.sqrt(0.5 * tau * (1.0 - phi * phi))
            phi_t = 1.0
            n_turned = 0
            if TURN:
                phi_t = math.exp(-dt / tau_turn)
            for a in range(n_act):
                i = active[a]
                x = pos[i, 0]
                y = pos[i, 1]
                rx = x - cx
                ry = y - cy
                s_old = rx * nx + ry * ny
                st = status[i]
                ex, ey = _desired(GEO, i, pos, rad, status, par, route)
                im = 1.0 / mass[i]
                wx = v0[i] * ex
                wy = v0[i] * ey
                vx = wx + (vel[i, 0] - wx) * phi + F[i, 0] * im * c1
                vy = wy + (vel[i, 1] - wy) * phi + F[i, 1] * im * c1
                if NOISE:
                    vx += sig * im * np.random.standard_normal()
                    vy += sig * im * np.random.standard_normal()
                xn = x + dt * vx
                yn = y + dt * vy
                if not (math.isfinite(xn) and math.isfinite(yn)):
                    diag[D_NONFINITE] += 1.0
                if WALLS:
                    mv = math.sqrt((xn - x) ** 2 + (yn - y) ** 2)
                    if mv >= dmin[i] - 1e-12:  # only a step that reaches the nearest wall can cross one
                        hit = False
                        for s in range(M):
                            if _step_crosses(x, y, xn, yn, walls[s, 0], walls[s, 1], walls[s, 2], walls[s, 3]):
                                # undo the step: stay on the side it came from, without the
                                # velocity component normal to this wall
                                diag[D_CROSS] += 1.0
                                hit = True
                                sx = walls[s, 2] - walls[s, 0]
                                sy = walls[s, 3] - walls[s, 1]
                                vn = (vx * sy - vy * sx) / (sx * sx + sy * sy)
                                vx -= vn * sy
                                vy += vn * sx
                        if hit:
                            xn = x
                            yn = y
                vel[i, 0] = vx
                vel[i, 1] = vy
                pos[i, 0] = xn
                pos[i, 1] = yn
                s_new = (xn - cx) * nx + (yn - cy) * ny
                if st == 1 and s_old < 0.0 and s_new >= 0.0:
                    frac = -s_old / (s_new - s_old)
                    lat = (x + frac * (xn - x) - cx) * ux + (y + frac * (yn - y) - cy) * uy
                    if abs(lat) <= halfw + 1e-9:
                        exit_t[i] = t + frac * dt
                        status[i] = 2
                        st = 2
                if st == 2 and s_new > removal:
                    status[i] = 3
                if TURN:
                    tgt = T[i, T_TARGET]
                    th = tgt + (T[i, T_ANGLE] - tgt) * phi_t
                    T[i, T_ANGLE] = th
                    # this step's pushes into their averages over the last tau_turn
                    T[i, T_PUSH_POS] = T[i, T_SQ_POS] + (T[i, T_PUSH_POS] - T[i, T_SQ_POS]) * phi_t
                    T[i, T_PUSH_NEG] = T[i, T_SQ_NEG] + (T[i, T_PUSH_NEG] - T[i, T_SQ_NEG]) * phi_t
                    if abs(th) > 0.25 * math.pi:
                        n_turned += 1
                    if abs(th) > diag[D_TURN_MAX]:
                        diag[D_TURN_MAX] = abs(th)
            if TURN:
                diag[D_PT_TURNED] += n_turned * dt
            if snap:
                t = t_lim
            else:
                t += dt
            steps += 1
            diag[D_STEPS] += 1.0
            diag[D_AGENT_STEPS] += n_act
            diag[D_PERSON_SECONDS] += n_act * dt
            diag[D_DTSUM] += dt
            if n_1kn > 0:
                diag[D_T_1KN] += dt
                diag[D_PT_1KN] += n_1kn * dt
            if dt < diag[D_DTMIN]:
                diag[D_DTMIN] = dt
            if dt > diag[D_DTMAX]:
                diag[D_DTMAX] = dt
        return t

    return advance
