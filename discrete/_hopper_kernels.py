"""Compiled (numba) per-read-out scans of the hopper loop: one pass over the disks instead of a
dozen small numpy calls (each ~5 us, which at N = 500 would be comparable to the stepping)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["scan", "overlaps", "free_slots"]


@njit(cache=True)
def scan(pos, vel, prev, present, half_width, height, r0, tan_a, exit_y, tol, gone_out, back_out, dt_check,
         dt_step, gravity, t_now, line_t, line_out):
    """Invariants and exits of one read-out.

    Returns (max squared speed over all rows, disks whose centre crossed a wall since ``prev``,
    number of exits written to ``gone_out``, with the time since each crossed ``exit_y`` in
    ``back_out`` and the time it crossed the orifice line y = 0 in ``line_out``).

    Orifice line: ``line_t[i]`` (per slot, NaN while the disk is above the line) holds the time of
    slot i's last downward crossing of y = 0 (linear between the read-outs, which is where the
    disk's centre passes the orifice: the event an experiment counts); an upward crossing clears it.
    A disk that exits without a recorded crossing (below the line from the start) reports the
    exit-depth time. A wall crossing is: |x| beyond the side walls or y above the lid; below a slanted
    hopper wall; or a centre that went below y = 0 with the crossing point (linear between the
    read-outs) outside the orifice edges |x| <= r0 (here the segments' ends).

    Exit time: below the orifice a disk falls freely, and Chipmunk's step (positions with the old
    velocity, y += v dt, then v += -g dt) puts the positions exactly on the parabola
    y(t - tau) = y - (vy + g dt/2) tau - g tau^2 / 2, so tau solves that quadratic (exact for free
    fall between read-outs, the smaller root). If a collision below the orifice made it inconsistent
    (no real root), tau comes from linear interpolation between the previous and the current
    read-out. tau is clipped to [0, dt_check].
    Rows with ``present`` False (reservoir) keep finite stale values; they count for the speed only.
    """
    n = pos.shape[0]
    vmax2 = 0.0
    bad = 0
    k = 0
    for i in range(n):
        v2 = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1]
        if not (v2 <= vmax2):  # also catches NaN
            vmax2 = v2
        if not present[i]:
            continue
        x = pos[i, 0]
        y = pos[i, 1]
        ax = abs(x)
        out = ax > half_width + tol or y > height + tol
        if tan_a > 0.0 and y >= 0.0 and ax > r0 and y < (ax - r0) * tan_a - tol:
            out = True
        y0 = prev[i, 1]
        if y0 >= 0.0 and y < 0.0:
            xc = prev[i, 0] + (x - prev[i, 0]) * y0 / (y0 - y)
            if abs(xc) > r0 + tol:
                out = True
            line_t[i] = t_now - dt_check * (-y) / (y0 - y)
        elif y0 < 0.0 and y >= 0.0:
            line_t[i] = math.nan
        if out:
            bad += 1
        if y < exit_y:
            gone_out[k] = i
            below = exit_y - y                       # > 0
            v = -(vel[i, 1] + 0.5 * gravity * dt_step)  # downward speed on the step parabola
            disc = v * v - 2.0 * gravity * below
            if v > 0.0 and disc >= 0.0:
                tau = below / (0.5 * (v + math.sqrt(disc)))  # = (v - sqrt(disc)) / g, no cancellation
            elif y0 > y:
                tau = dt_check * below / (y0 - y)
            else:
                tau = 0.0
            back_out[k] = min(max(tau, 0.0), dt_check)
            line_out[k] = line_t[i] if line_t[i] == line_t[i] else t_now - back_out[k]
            line_t[i] = math.nan
            k += 1
    return vmax2, bad, k


@njit(cache=True)
def _slot(sorted_ids, sorter, key):
    j = np.searchsorted(sorted_ids, key)
    if j < sorted_ids.size and sorted_ids[j] == key:
        return sorter[j]
    return -1


@njit(cache=True)
def overlaps(pos, present, radii, pair_ids, sorted_ids, sorter, seg_a, seg_b, wall_radius):
    """Largest disk-disk overlap over the arbiters' body-id pairs ``pair_ids`` (mapped to slots by
    binary search in ``sorted_ids``; the static body maps to none) and the largest disk-wall overlap
    over all present disks and segments, from positions."""
    dd = 0.0
    for j in range(pair_ids.shape[0]):
        a = _slot(sorted_ids, sorter, pair_ids[j, 0])
        b = _slot(sorted_ids, sorter, pair_ids[j, 1])
        if a < 0 or b < 0 or not present[a] or not present[b]:
            continue
        d = math.hypot(pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1])
        o = radii[a] + radii[b] - d
        if o > dd:
            dd = o
    dw = 0.0
    m = seg_a.shape[0]
    for i in range(pos.shape[0]):
        if not present[i]:
            continue
        for s in range(m):
            ex = seg_b[s, 0] - seg_a[s, 0]
            ey = seg_b[s, 1] - seg_a[s, 1]
            u = ((pos[i, 0] - seg_a[s, 0]) * ex + (pos[i, 1] - seg_a[s, 1]) * ey) / (ex * ex + ey * ey)
            u = min(1.0, max(0.0, u))
            d = math.hypot(pos[i, 0] - seg_a[s, 0] - u * ex, pos[i, 1] - seg_a[s, 1] - u * ey)
            o = radii[i] + wall_radius - d
            if o > dw:
                dw = o
    return dd, dw


@njit(cache=True)
def free_slots(pos, present, x0, y0, pitch, n_rows, n_cols, reach, blocked):
    """Mark in ``blocked`` (n_rows * n_cols, row-major) the injection slots of the regular grid
    x0 + c pitch, y0 - r pitch that have a present disk centre closer than ``reach`` (< pitch, so
    only the 2 x 2 slots around a disk can be hit)."""
    blocked[:] = False
    y_lo = y0 - (n_rows - 1) * pitch - reach
    r2 = reach * reach
    for i in range(pos.shape[0]):
        if not present[i] or pos[i, 1] <= y_lo:
            continue
        x = pos[i, 0]
        y = pos[i, 1]
        c0 = int(math.floor((x - x0) / pitch))
        q0 = int(math.floor((y0 - y) / pitch))
        for c in range(c0, c0 + 2):
            if c < 0 or c >= n_cols:
                continue
            for q in range(q0, q0 + 2):
                if q < 0 or q >= n_rows:
                    continue
                dx = x - (x0 + c * pitch)
                dy = y - (y0 - q * pitch)
                if dx * dx + dy * dy < r2:
                    blocked[q * n_cols + c] = True


def warm_up() -> None:
    """Compile (or load from the cache) both kernels with the loop's argument types."""
    z2 = np.zeros((1, 2))
    pres = np.ones(1, dtype=np.bool_)
    scan(z2, z2, z2, pres, 1.0, 1.0, 0.5, 0.0, -1.0, 0.05, np.zeros(1, dtype=np.intp), np.zeros(1), 0.05, 0.01, 1.0,
         0.0, np.full(1, np.nan), np.zeros(1))
    free_slots(z2, pres, 0.0, 1.0, 1.15, 1, 1, 1.12, np.zeros(1, dtype=np.bool_))
    ids = np.zeros(1, dtype=np.uintp)
    overlaps(z2, pres, np.ones(1), np.zeros((0, 2), dtype=np.uintp), ids, np.zeros(1, dtype=np.intp),
             np.zeros((1, 2)), np.ones((1, 2)), 0.05)
