"""Compiled kernels of the stochastic shell model (eqs. ``min`` and ``eleven``).

Shell units throughout: dr = dt = v0 = rho_max = 1, so a cell's capacity is its area.
Cell 0 is the exit half-disc (area A0 = pi r0^2/2, eq. ``eleven``); cell j >= 1 is the shell of
inner radius r0 + (j-1) dr and area f pi r dr. Interface j (j = 1..n) carries the flux from cell
j to cell j-1, computed from the start-of-step state (one random factor per interface, so the
xi+ of the receiving cell equals the xi- of the sending one and particles are conserved).

A tabulated law (``p_table``, :func:`p_lookup`) has its own kernels (``*_tab``), so the closed
form's kernels carry no lookup code.

There is one compiled kernel per (variant, coordination_noise) pair (``run_paper_noise``,
``run_paper_xi1``, ``run_particles``; the paper body is inlined with ``noise`` a constant), so an
effect that is off has no code in the loop (no p evaluation, no binomial draws). Inflow off is
a branch that skips the inflow entirely (q_in is never read).

Runs advance in chunks of steps (``t_begin .. t_end``): the state that must survive a chunk
boundary (occupancies, the total, the Kahan-compensated diagnostics) lives in arrays the caller
keeps, so a run gives bit-identical results whatever the chunk size.

Random numbers: numba's own generator, whose state is per thread and persists between calls;
:func:`seed_numba` seeds it once per run before the first chunk, on the thread that runs all
chunks of that run, so a run depends only on its own seed, also when several runs execute at
once on ensemble threads (the run kernels are ``nogil``).

Transition record (``*_tr`` kernels, ``rec_tr`` a compile-time constant): one row per drawn
binomial, for the calibration of p(rho, r); the kernels without it have no recording code.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from continuum.kernels import _kahan

# Inversion is O(n p); above this mean numba's BTPE-based np.random.binomial is cheaper.
_INVERSION_MAX_MEAN = 20.0
# 1/k for the inversion's recursion (a multiply instead of a division per step); k beyond the
# table (possible only far in the tail, P < 1e-20 at mean <= 20) falls back to the division.
_INV_K_SIZE = 128
_INV_K = 1.0 / np.arange(1, _INV_K_SIZE + 1, dtype=np.float64)

INFLOW_FREE_SPACE = 0
INFLOW_EQ_MIN = 1
P_SENDING = 0
P_RECEIVING = 1


@njit(inline="always")
def _record(i, out, jin, count, outflow, inflow, occupancy, record_occupancy):
    outflow[i] = out
    inflow[i] = jin
    if record_occupancy:
        for j in range(count.size):
            occupancy[i, j] = count[j]


@njit(cache=True)
def seed_numba(seed: int) -> None:
    """Seed numba's generator (the per-thread state used by ``np.random`` in njit code)."""
    np.random.seed(seed)


@njit(cache=True)
def binomial(n: int, p: float) -> int:
    """Draw k ~ Binomial(n, p) cheaply: no draw for p in {0, 1}, inversion for small n*min(p, 1-p)."""
    if n <= 0 or p <= 0.0:
        return 0
    if p >= 1.0:
        return n
    flip = p > 0.5
    pp = 1.0 - p if flip else p
    if n * pp > _INVERSION_MAX_MEAN:
        k = np.random.binomial(n, pp)
    else:
        # Sequential inversion of the CDF, P(k+1)/P(k) = (n-k)/(k+1) * pp/(1-pp).
        qq = 1.0 - pp
        s = pp / qq
        a = (n + 1) * s
        prob = qq ** n
        u = np.random.random()
        k = 0
        while u > prob and k < n:
            u -= prob
            k += 1
            prob *= (a * _INV_K[k - 1] if k <= _INV_K_SIZE else a / k) - s
    return n - k if flip else k


@njit(cache=True)
def p_unobstructed(fill: float, radius: float, beta: float, limit_term: float) -> float:
    """p(rho, r) of the paper: p = X/(1+X), X = (r/dr)(rho_max/rho - 1)^beta + eps(gamma - dr/r).

    ``fill`` is rho/rho_max, ``limit_term`` is eps(gamma - dr/r) (precomputed per cell).
    Returns 1 for fill <= 0 (X = inf), X/(1+X) with X = limit_term for fill >= 1, and 0 where
    X <= 0 (the paper's "otherwise p := 0"). Never NaN or outside [0, 1].
    """
    if fill <= 0.0:
        return 1.0
    if fill >= 1.0:
        x = limit_term
    else:
        d = 1.0 / fill - 1.0
        # the paper's beta = 3 without a pow call (the kernel's second most expensive operation)
        x = radius * (d * d * d if beta == 3.0 else d ** beta) + limit_term
    if not (x > 0.0):
        return 0.0
    if x == math.inf:
        return 1.0
    return x / (1.0 + x)


@njit(cache=True)
def p_from_count(n: float, capacity: float, radius: float, beta: float, limit_term: float) -> float:
    """:func:`p_unobstructed` at rho/rho_max = n/capacity, written with one division:
    rho_max/rho - 1 = (capacity - n)/n (cheaper, and exact where n is close to capacity)."""
    if n <= 0.0:
        return 1.0
    if n >= capacity:
        x = limit_term
    else:
        d = (capacity - n) / n
        x = radius * (d * d * d if beta == 3.0 else d ** beta) + limit_term
    if not (x > 0.0):
        return 0.0
    if x == math.inf:
        return 1.0
    return x / (1.0 + x)


@njit(cache=True, inline="always")
def p_lookup(tab, cell: int, fill: float) -> float:
    """p of a tabulated law (``p_table``). Row ``cell`` of ``tab`` holds p at fill = i/(m-1),
    i = 0..m-1 (uniform in rho/rho_max) at that cell's radius, padded with one linearly
    extrapolated value at each end (row length m + 2). Four-point cubic (Lagrange) interpolation
    in fill, limited to the two bracketing values (so a monotone table stays monotone and a step
    does not ring); clamped to the table's ends (fill <= 0: p(0), fill >= 1: the jam limit).
    Cubic, not linear: 257 points reach 1e-6 of the paper's closed form, and a small table
    stays in cache (linear needs ~4097 points, ~4x slower per lookup, measured). The table is
    float32 (half the cache; its rounding, 6e-8, is far below the interpolation's 4e-7)."""
    m1 = tab.shape[1] - 3
    x = fill * m1
    if x <= 0.0:
        return tab[cell, 1]
    if x >= m1:
        return tab[cell, m1 + 1]
    i = int(x)
    w = x - i
    y0 = tab[cell, i]
    y1 = tab[cell, i + 1]
    y2 = tab[cell, i + 2]
    y3 = tab[cell, i + 3]
    wm1 = w - 1.0
    wm2 = w - 2.0
    wp1 = w + 1.0
    p = (-w * wm1 * wm2 * y0 + 3.0 * wp1 * wm1 * wm2 * y1 - 3.0 * wp1 * w * wm2 * y2 + wp1 * w * wm1 * y3) * (1.0 / 6.0)
    # limited to the bracketing values (min/max: no branches)
    return max(min(y1, y2), min(max(y1, y2), p))


@njit(cache=True)
def p_lookup_array(tab, cell, fill):
    """:func:`p_lookup` over flat arrays ``cell`` (int) and ``fill`` (tests)."""
    out = np.empty(fill.size)
    for i in range(fill.size):
        out[i] = p_lookup(tab, cell[i], fill[i])
    return out


@njit(cache=True)
def _binomial_n(n_sending: float, stochastic: bool) -> int:
    """Trials of the binomial xi = k/N: max(1, round(N)), or floor + Bernoulli(frac)."""
    if stochastic:
        fl = math.floor(n_sending)
        m = int(fl)
        if np.random.random() < n_sending - fl:
            m += 1
    else:
        m = int(math.floor(n_sending + 0.5))
    return m if m > 1 else 1


# Carried state of a chunked run (float64[8], read at the start of a chunk, written at its end):
# the total particle number and the (value, Kahan compensator) pairs of the diagnostics.
S_TOTAL, S_MAX_BAL, S_CUM_BAL, S_C_BAL, S_IN, S_C_IN, S_OUT, S_C_OUT = range(8)


@njit(inline="always")
def _save_state(state, total, max_bal, cum_bal, c_bal, tot_in, c_in, tot_out, c_out):
    """Write the carried totals (and their Kahan compensators) back for the next chunk."""
    state[S_TOTAL] = total
    state[S_MAX_BAL] = max_bal
    state[S_CUM_BAL] = cum_bal
    state[S_C_BAL] = c_bal
    state[S_IN] = tot_in
    state[S_C_IN] = c_in
    state[S_OUT] = tot_out
    state[S_C_OUT] = c_out


STATE_SIZE = 8


@njit(inline="always")
def _paper_body(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                p_which, stochastic_n, noise, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                record_occupancy, state, rec_tr, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, use_tab, tab):
    """Steps t_begin .. t_end-1 of eq. ``min`` / ``eleven`` with continuous occupancies (variant
    ``"paper"``), in place; returns the number of transition rows written.

    Inlined into the compiled kernels with ``noise`` (binomial xi on/off) and ``rec_tr`` (record
    the binomial observations) compile-time constants, so each kernel holds only its own branches.

    count : float64[n+1] occupancies N (modified). outflow/inflow : float64[steps] per recorded
    step (index t - burn_in). occupancy : float64[steps, n+1] if record_occupancy. state :
    float64[STATE_SIZE] carried across chunks (total; max |balance| per step; cumulative
    balance, total in, total out with their Kahan compensators). The generator is seeded once
    by the caller before the first chunk (numba's state is per thread and persists).
    tr_* : per drawn binomial (0 < p < 1 at an interface whose sending cell is not empty and
    whose receiving cell is not full), the step t, sending shell j, trials m, successes k, and
    the start-of-step occupancies N_j and N_{j-1}.
    use_tab (compile-time constant) : p from the tabulated law ``tab`` (:func:`p_lookup`, one row
    per cell) instead of the closed form.
    """
    n = count.shape[0]
    flux = np.zeros(n + 1)
    inv_area = 1.0 / area  # a multiply per interface instead of a division
    total = state[S_TOTAL]
    max_bal = state[S_MAX_BAL]
    cum_bal = state[S_CUM_BAL]
    c_bal = state[S_C_BAL]
    tot_in = state[S_IN]
    c_in = state[S_C_IN]
    tot_out = state[S_OUT]
    c_out = state[S_C_OUT]
    n_tr = 0
    for t in range(t_begin, t_end):
        # Interface fluxes J_j from cell j to j-1: xi q(j-1) min[N_j, A_{j-1} rho_max].
        for j in range(1, n):
            nj = count[j]
            if nj <= 0.0:
                flux[j] = 0.0
                continue
            free = 1.0 - count[j - 1] * inv_area[j - 1]
            if free <= 0.0:
                flux[j] = 0.0
                continue
            cand = nj if nj < area[j - 1] else area[j - 1]
            if noise:
                if use_tab:
                    if p_which == 0:
                        p = p_lookup(tab, j, nj * inv_area[j])
                    else:
                        p = p_lookup(tab, j - 1, count[j - 1] * inv_area[j - 1])
                elif p_which == 0:
                    p = p_from_count(nj, area[j], radius[j], beta, limit_term[j])
                else:
                    p = p_from_count(count[j - 1], area[j - 1], radius[j - 1], beta, limit_term[j - 1])
                if p <= 0.0:
                    flux[j] = 0.0
                    continue
                if p < 1.0:
                    m = _binomial_n(nj, stochastic_n)
                    k = binomial(m, p)
                    if rec_tr and t >= burn_in:
                        tr_t[n_tr] = t
                        tr_shell[n_tr] = j
                        tr_m[n_tr] = m
                        tr_k[n_tr] = k
                        tr_nj[n_tr] = nj
                        tr_ni[n_tr] = count[j - 1]
                        n_tr += 1
                    if k == 0:
                        flux[j] = 0.0
                        continue
                    cand *= k / m
            cand *= free
            room = area[j - 1] - count[j - 1]
            flux[j] = cand if cand < room else room
        # Exit (eq. eleven): 2 r0 rho0 v0 dt = (4 dr / (pi r0)) N0, capped at N0.
        out = exit_frac * count[0]
        # Inflow into the outermost cell (deterministic).
        jin = 0.0
        if has_inflow:
            last = n - 1
            room = area[last] - count[last]
            if room < 0.0:
                room = 0.0
            if inflow_rule == 0:
                jin = q_in if q_in < room else room
            else:
                jin = (room / area[last]) * (q_in if q_in < area[last] else area[last])
        for j in range(1, n - 1):
            count[j] += flux[j + 1] - flux[j]
        if n > 1:
            count[0] += flux[1]
            count[n - 1] -= flux[n - 1]
        count[0] -= out
        count[n - 1] += jin
        new_total = 0.0
        for j in range(n):
            new_total += count[j]
        bal = jin - out - (new_total - total)
        total = new_total
        ab = abs(bal)
        if ab > max_bal:
            max_bal = ab
        # compensated (Kahan) sums, so the long-run totals are exact to ~1 ulp
        cum_bal, c_bal = _kahan(cum_bal, c_bal, bal)
        tot_in, c_in = _kahan(tot_in, c_in, jin)
        tot_out, c_out = _kahan(tot_out, c_out, out)
        if t >= burn_in:
            _record(t - burn_in, out, jin, count, outflow, inflow, occupancy, record_occupancy)
    _save_state(state, total, max_bal, cum_bal, c_bal, tot_in, c_in, tot_out, c_out)
    return n_tr


@njit(cache=True, nogil=True)
def run_paper_noise(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                    p_which, stochastic_n, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                    record_occupancy, state):
    """Variant ``paper`` with coordination noise (binomial xi), no transition record."""
    z = np.zeros(0, dtype=np.int64)
    zf = np.zeros(0)
    return _paper_body(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                       p_which, stochastic_n, True, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, False, z, z, z, z, zf, zf, False, np.zeros((1, 1)))


@njit(cache=True, nogil=True)
def run_paper_noise_tr(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                       p_which, stochastic_n, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni):
    """Variant ``paper`` with coordination noise, recording every drawn binomial (tr_* arrays)."""
    return _paper_body(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                       p_which, stochastic_n, True, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, True, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, False,
                       np.zeros((1, 1)))


@njit(cache=True, nogil=True)
def run_paper_noise_tab(count, area, radius, tab, exit_frac, q_in, has_inflow, inflow_rule,
                        p_which, stochastic_n, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                        record_occupancy, state):
    """Variant ``paper`` with coordination noise and p from a tabulated law ``tab`` (one row per cell)."""
    z = np.zeros(0, dtype=np.int64)
    zf = np.zeros(0)
    return _paper_body(count, area, radius, zf, 0.0, exit_frac, q_in, has_inflow, inflow_rule,
                       p_which, stochastic_n, True, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, False, z, z, z, z, zf, zf, True, tab)


@njit(cache=True, nogil=True)
def run_paper_noise_tab_tr(count, area, radius, tab, exit_frac, q_in, has_inflow, inflow_rule,
                           p_which, stochastic_n, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                           record_occupancy, state, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni):
    """As :func:`run_paper_noise_tab`, recording every drawn binomial."""
    zf = np.zeros(0)
    return _paper_body(count, area, radius, zf, 0.0, exit_frac, q_in, has_inflow, inflow_rule,
                       p_which, stochastic_n, True, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, True, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, True, tab)


@njit(cache=True, nogil=True)
def run_paper_xi1(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                  t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state):
    """Variant ``paper``, deterministic limit xi = 1 (no p, no generator, no draws)."""
    z = np.zeros(0, dtype=np.int64)
    zf = np.zeros(0)
    return _paper_body(count, area, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                       0, False, False, t_begin, t_end, burn_in, outflow, inflow, occupancy,
                       record_occupancy, state, False, z, z, z, z, zf, zf, False, np.zeros((1, 1)))


@njit(inline="always")
def _particles_body(count, capacity, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                    p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                    rec_tr, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, use_tab, tab, tab_off):
    """Steps t_begin .. t_end-1 of the integer-occupancy variant (``"particles"``), in place.

    count : int64[n+1] (modified), capacity : int64[n+1] integer shell capacities. Each of the
    min(N_j, C_{j-1}) candidates moves with probability p * (free fraction of j-1); the draw is
    clipped to the free slots of j-1 at the start of the step, which keeps 0 <= N <= C exactly.
    Each particle in the exit half-disc leaves with probability exit_frac = min(1, 4 dr/(pi r0)).
    Inflow: m = stochastic rounding of q_in candidates; ``free_space`` rule moves min(m, free)
    of them, ``eq_min`` each of min(m, C) with probability (free fraction), clipped to free.
    state, tr_* and the return value as in :func:`_paper_body` (here a transition row is a draw
    Binomial(m, p q) with 0 < p q < 1).
    """
    n = count.shape[0]
    flux = np.zeros(n + 1, dtype=np.int64)
    total = int(state[S_TOTAL])
    max_bal = state[S_MAX_BAL]
    cum_bal = state[S_CUM_BAL]
    c_bal = state[S_C_BAL]
    tot_in = state[S_IN]
    c_in = state[S_C_IN]
    tot_out = state[S_OUT]
    c_out = state[S_C_OUT]
    n_tr = 0
    q_floor = math.floor(q_in)
    q_frac = q_in - q_floor
    for t in range(t_begin, t_end):
        for j in range(1, n):
            nj = count[j]
            room = capacity[j - 1] - count[j - 1]
            if nj <= 0 or room <= 0:
                flux[j] = 0
                continue
            cand = nj if nj < capacity[j - 1] else capacity[j - 1]
            if use_tab:
                # integer occupancies: p of the tabulated law at every n/C of a cell, precomputed
                if p_which == 0:
                    p = tab[tab_off[j] + nj]
                else:
                    p = tab[tab_off[j - 1] + count[j - 1]]
            elif p_which == 0:
                p = p_from_count(float(nj), float(capacity[j]), radius[j], beta, limit_term[j])
            else:
                p = p_from_count(float(count[j - 1]), float(capacity[j - 1]), radius[j - 1], beta, limit_term[j - 1])
            pq = p * (room / capacity[j - 1])
            k = binomial(cand, pq)
            if rec_tr and t >= burn_in and pq > 0.0 and pq < 1.0:
                tr_t[n_tr] = t
                tr_shell[n_tr] = j
                tr_m[n_tr] = cand
                tr_k[n_tr] = k
                tr_nj[n_tr] = nj
                tr_ni[n_tr] = count[j - 1]
                n_tr += 1
            flux[j] = k if k < room else room
        out = binomial(count[0], exit_frac)
        jin = 0
        if has_inflow:
            last = n - 1
            m = int(q_floor)
            if q_frac > 0.0 and np.random.random() < q_frac:
                m += 1
            room = capacity[last] - count[last]
            if room < 0:
                room = 0
            if inflow_rule == 0:
                jin = m if m < room else room
            else:
                mm = m if m < capacity[last] else capacity[last]
                k = binomial(mm, room / capacity[last])
                jin = k if k < room else room
        for j in range(1, n - 1):
            count[j] += flux[j + 1] - flux[j]
        if n > 1:
            count[0] += flux[1]
            count[n - 1] -= flux[n - 1]
        count[0] -= out
        count[n - 1] += jin
        new_total = 0
        for j in range(n):
            new_total += count[j]
        bal = float(jin - out - (new_total - total))
        total = new_total
        ab = abs(bal)
        if ab > max_bal:
            max_bal = ab
        # compensated (Kahan) sums, so the long-run totals are exact to ~1 ulp
        cum_bal, c_bal = _kahan(cum_bal, c_bal, bal)
        tot_in, c_in = _kahan(tot_in, c_in, jin)
        tot_out, c_out = _kahan(tot_out, c_out, out)
        if t >= burn_in:
            _record(t - burn_in, out, jin, count, outflow, inflow, occupancy, record_occupancy)
    _save_state(state, total, max_bal, cum_bal, c_bal, tot_in, c_in, tot_out, c_out)
    return n_tr


@njit(cache=True, nogil=True)
def run_particles(count, capacity, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                  p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state):
    """Integer-occupancy variant (``"particles"``), no transition record; see :func:`_particles_body`."""
    z = np.zeros(0, dtype=np.int64)
    zf = np.zeros(0)
    return _particles_body(count, capacity, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                           p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                           False, z, z, z, z, zf, zf, False, zf, z)


@njit(cache=True, nogil=True)
def run_particles_tr(count, capacity, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                     p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                     tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni):
    """Integer-occupancy variant recording every drawn binomial; see :func:`_particles_body`."""
    return _particles_body(count, capacity, radius, limit_term, beta, exit_frac, q_in, has_inflow, inflow_rule,
                           p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                           True, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, False, np.zeros(0), np.zeros(0, dtype=np.int64))


@njit(cache=True, nogil=True)
def run_particles_tab(count, capacity, radius, tab, tab_off, exit_frac, q_in, has_inflow, inflow_rule,
                      p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state):
    """Integer-occupancy variant with p from a tabulated law: ``tab[tab_off[j] + n]`` is p of cell j
    at occupancy n = 0..C_j (:meth:`continuum.shell_model.PTable.per_count`), one load per lookup."""
    z = np.zeros(0, dtype=np.int64)
    zf = np.zeros(0)
    return _particles_body(count, capacity, radius, zf, 0.0, exit_frac, q_in, has_inflow, inflow_rule,
                           p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                           False, z, z, z, z, zf, zf, True, tab, tab_off)


@njit(cache=True, nogil=True)
def run_particles_tab_tr(count, capacity, radius, tab, tab_off, exit_frac, q_in, has_inflow, inflow_rule,
                         p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                         tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni):
    """As :func:`run_particles_tab`, recording every drawn binomial."""
    zf = np.zeros(0)
    return _particles_body(count, capacity, radius, zf, 0.0, exit_frac, q_in, has_inflow, inflow_rule,
                           p_which, t_begin, t_end, burn_in, outflow, inflow, occupancy, record_occupancy, state,
                           True, tr_t, tr_shell, tr_m, tr_k, tr_nj, tr_ni, True, tab, tab_off)


@njit(cache=True)
def binomial_many(n: int, p: float, size: int, seed: int) -> np.ndarray:
    """``size`` draws of :func:`binomial` (n, p) after seeding with ``seed`` (tests, benchmarks)."""
    np.random.seed(seed)
    out = np.empty(size, dtype=np.int64)
    for i in range(size):
        out[i] = binomial(n, p)
    return out


@njit(cache=True)
def p_unobstructed_array(fill, radius, beta, gamma, epsilon):
    """:func:`p_unobstructed` over flat arrays ``fill`` (rho/rho_max) and ``radius`` (r/dr)."""
    out = np.empty(fill.size)
    for i in range(fill.size):
        out[i] = p_unobstructed(fill[i], radius[i], beta, epsilon * (gamma - 1.0 / radius[i]))
    return out


# ---------------------------------------------------------------------------------------------
# the shell model on a record's own cells (issue 23): integer occupancies, K substeps per
# recorded step, exits at a given fraction per substep, arrivals over time with a backlog
# ---------------------------------------------------------------------------------------------

#: Carried state of :func:`run_cells` (float64[6]): total, arrivals due (the backlog), delivered,
#: exited, max |balance| over substeps, the summed balance.
C_TOTAL, C_DUE, C_IN, C_OUT, C_MAX_BAL, C_CUM_BAL = range(6)
CELLS_STATE_SIZE = 6


@njit(inline="always")
def _originals_among(o: int, n: int, k: int) -> int:
    """How many of ``k`` particles drawn without replacement from a cell of ``n`` hold ``o``
    of the particles that were there at the start of the recorded step (hypergeometric, drawn
    sequentially: O(k))."""
    h = 0
    for i in range(k):
        if np.random.random() * (n - i) < (o - h):
            h += 1
    return h


@njit(cache=True, nogil=True)
def run_cells(count, capacity, tab, tab_off, exit_frac, lam, arrivals, t_begin, t_end, outflow, delivered,
              occupancy, record_occupancy, state, rec_tr, tr_n, tr_moved, tr_inner):
    """Recorded steps t_begin .. t_end-1 of eq. ``min`` on given cells (integer occupancies), in place.

    count, capacity : int64[n]; cell 0 is the exit cell. tab[tab_off[j] + N] : p of cell j at
    occupancy N (0..capacity[j]). Each recorded step has floor(lam) substeps, one more with
    probability frac(lam), so a recorded step holds lam substeps on average (the model's free speed
    in units of the record's: v0 = lam dr / dt). Per substep, from the state at its start: at
    interface j (cell j into j-1) min(N_j, C_{j-1}) candidates move with probability
    p_j(N_j) (C_{j-1} - N_{j-1}) / C_{j-1}, clipped to the free slots; each particle in cell 0
    leaves with probability ``exit_frac`` (the exit rate per substep); arrivals[t] particles are due
    at the outermost cell in step t, spread evenly over its substeps, each substep delivering
    min(due, free slots) (undelivered ones wait: the backlog ``state[C_DUE]``).

    With ``rec_tr`` each recorded step writes the record's transitions: tr_n[t, j] = N_j at its start,
    tr_moved[t, j] = how many of those are in a lower cell (or out) at its end (movers are drawn from
    a cell's current particles at random, :func:`_originals_among`), tr_inner[t, j] = N_{j-1} at its start.
    """
    n = count.shape[0]
    flux = np.zeros(n, dtype=np.int64)
    orig = np.zeros(n, dtype=np.int64)
    k_floor = int(math.floor(lam))
    k_frac = lam - k_floor
    total = int(state[C_TOTAL])
    due = int(state[C_DUE])
    tot_in = state[C_IN]
    tot_out = state[C_OUT]
    max_bal = state[C_MAX_BAL]
    cum_bal = state[C_CUM_BAL]
    last = n - 1
    for t in range(t_begin, t_end):
        ksub = k_floor
        if k_frac > 0.0 and np.random.random() < k_frac:
            ksub += 1
        a = arrivals[t]
        if rec_tr:
            for j in range(n):
                orig[j] = count[j]
                tr_n[t, j] = count[j]
                tr_inner[t, j] = count[j - 1] if j > 0 else 0
        out_t = 0
        in_t = 0
        for i in range(ksub):
            due += (a * (i + 1)) // ksub - (a * i) // ksub
            for j in range(1, n):
                nj = count[j]
                room = capacity[j - 1] - count[j - 1]
                if nj <= 0 or room <= 0:
                    flux[j] = 0
                    continue
                cand = nj if nj < capacity[j - 1] else capacity[j - 1]
                pq = tab[tab_off[j] + nj] * (room / capacity[j - 1])
                k = binomial(cand, pq)
                flux[j] = k if k < room else room
            out = binomial(count[0], exit_frac)
            room = capacity[last] - count[last]
            d = due if due < room else room
            if d < 0:
                d = 0
            if rec_tr:
                for j in range(1, n):
                    if flux[j] > 0 and orig[j] > 0:
                        orig[j] -= _originals_among(orig[j], count[j], flux[j])
                if out > 0 and orig[0] > 0:
                    orig[0] -= _originals_among(orig[0], count[0], out)
            for j in range(1, n):
                count[j] -= flux[j]
                count[j - 1] += flux[j]
            count[0] -= out
            count[last] += d
            due -= d
            new_total = 0
            for j in range(n):
                new_total += count[j]
            bal = float(d - out - (new_total - total))
            total = new_total
            if abs(bal) > max_bal:
                max_bal = abs(bal)
            cum_bal += bal
            out_t += out
            in_t += d
        tot_in += in_t
        tot_out += out_t
        outflow[t] = out_t
        delivered[t] = in_t
        if record_occupancy:
            for j in range(n):
                occupancy[t, j] = count[j]
        if rec_tr:
            for j in range(n):
                tr_moved[t, j] = tr_n[t, j] - orig[j]
    state[C_TOTAL] = total
    state[C_DUE] = due
    state[C_IN] = tot_in
    state[C_OUT] = tot_out
    state[C_MAX_BAL] = max_bal
    state[C_CUM_BAL] = cum_bal
