"""Compiled inner loops of :mod:`comparison.stats` (numba, cached).

Every kernel works on rows that are already sorted ascending.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ks_geometric_rows", "pareto_scan", "cvm_from_codes"]


@njit(cache=True)
def ks_geometric_rows(xs: np.ndarray, q: np.ndarray, s_min: int) -> np.ndarray:
    """KS distance sup_k |F_n(k) - F(k)| of each sorted integer row of ``xs`` to a geometric law.

    F(k) = 1 - q_i**(k - s_min + 1) for k >= s_min (q_i = 1 - p_i per row). F_n is a step function
    jumping at the data, F at every integer: between two data values F_n is flat and F rises, so
    the supremum is attained at a data value x (right limit, F_n(x) vs F(x)) or just below one
    (left limit, F_n(x-1) vs F(x-1)); ties are handled by using the last / first of a run.
    """
    nrow, n = xs.shape
    out = np.empty(nrow)
    for r in range(nrow):
        qq = q[r]
        d = 0.0
        for i in range(n):
            x = xs[r, i]
            if i == 0 or xs[r, i - 1] != x:  # first of a tie run: left limit at x - 1
                k = x - 1 - s_min + 1
                f_left = 1.0 - qq ** k if k > 0 else 0.0
                e = abs(i / n - f_left)
                if e > d:
                    d = e
            if i == n - 1 or xs[r, i + 1] != x:  # last of a tie run: right limit at x
                k = x - s_min + 1
                f = 1.0 - qq ** k if k > 0 else 0.0
                e = abs((i + 1) / n - f)
                if e > d:
                    d = e
        out[r] = d
    return out


@njit(cache=True)
def pareto_scan(x: np.ndarray, min_tail: int):
    """Clauset-Shalizi-Newman scan over t_min candidates for a continuous power-law tail.

    ``x`` is sorted ascending and positive. For every distinct value x[k] with at least
    ``min_tail`` values >= x[k], fit alpha = 1 + m / sum(log(x_j / x[k])) over the m tail values
    and compute the KS distance between the tail ECDF and the Pareto CDF 1 - (x/t_min)**(1-alpha).
    Returns (candidate indices, alpha, ks) arrays (ks = inf where alpha is undefined).
    """
    n = x.size
    logx = np.log(x)
    suffix = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):
        suffix[i] = suffix[i + 1] + logx[i]
    idx = np.empty(n, dtype=np.int64)
    alphas = np.empty(n)
    kss = np.empty(n)
    c = 0
    for k in range(n):
        if k > 0 and x[k] == x[k - 1]:
            continue
        m = n - k
        if m < min_tail:
            break
        s = suffix[k] - m * logx[k]
        idx[c] = k
        if s <= 0.0:
            alphas[c] = np.inf
            kss[c] = np.inf
            c += 1
            continue
        a = 1.0 + m / s
        d = 0.0
        for j in range(k, n):
            f = 1.0 - np.exp((1.0 - a) * (logx[j] - logx[k]))
            # ECDF right limit (j-k+1)/m after the last of ties, left limit (j-k)/m before the first.
            if j == n - 1 or x[j + 1] != x[j]:
                e = abs((j - k + 1) / m - f)
                if e > d:
                    d = e
            if j == k or x[j - 1] != x[j]:
                e = abs((j - k) / m - f)
                if e > d:
                    d = e
        alphas[c] = a
        kss[c] = d
        c += 1
    return idx[:c], alphas[:c], kss[:c]


@njit(cache=True)
def cvm_from_codes(codes_a: np.ndarray, n_codes: int, total_counts: np.ndarray) -> np.ndarray:
    """Two-sample Cramer-von Mises statistic for permuted samples given as codes of pooled values.

    ``codes_a`` (rows x n_a): for each resample the pooled-unique-value index of every member of
    sample a; sample b is the rest of the pool, whose value counts are ``total_counts`` minus
    those of a. T = (n_a n_b / N**2) * sum over pooled observations (F_a - F_b)**2, evaluated at
    each distinct value weighted by its multiplicity (ties handled exactly).
    """
    nrow, na = codes_a.shape
    big_n = 0
    for j in range(n_codes):
        big_n += total_counts[j]
    nb = big_n - na
    out = np.empty(nrow)
    cnt = np.zeros(n_codes, dtype=np.int64)
    for r in range(nrow):
        cnt[:] = 0
        for i in range(na):
            cnt[codes_a[r, i]] += 1
        ca = 0
        ct = 0
        acc = 0.0
        for j in range(n_codes):
            ca += cnt[j]
            ct += total_counts[j]
            diff = ca / na - (ct - ca) / nb
            acc += total_counts[j] * diff * diff
        out[r] = acc * na * nb / (big_n * big_n)
    return out
