"""Compiled inner loops of :mod:`comparison.stats` (numba, cached).

Every kernel works on values that are already sorted ascending.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["ks_geometric_rows", "tail_suffix_sums", "tail_ks", "tail_candidates", "tail_scan_block",
           "tail_scan_rows", "tail_scan_ragged", "tail_fixed_one", "tail_fixed_ragged", "tail_bootstrap_rows",
           "tail_bootstrap_serial", "tail_gof_rows", "tail_gof_serial",
           "cvm_from_codes"]


@njit(cache=True, inline="always")
def _I0():
    """0 as a plain int64. A constant argument to another compiled function is typed as a literal
    and compiles a specialisation of its own (three of ``tail_ks``, two of ``_scan_pass`` ...);
    passing ``_I0()`` (or ``_I0() - 1``) keeps every callee at one specialisation."""
    return np.int64(0)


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


# --------------------------------------------------------------------------------------------
# Power-law tail: the t_min scan of Clauset, Shalizi & Newman (2009, Sec. 3.3)
# --------------------------------------------------------------------------------------------
# The data are distinct sorted values v_0 < ... < v_{u-1} (logs ``logv``) with counts c_i >= 0
# (ties and bootstrap resamples are counts; a zero count is no observation). N_i = sum_{l >= i} c_l
# (N_u = 0) and W_i = sum_{l >= i} c_l log v_l make the MLE of every candidate t_min = v_k O(1):
# alpha_k = 1 + N_k / (W_k - N_k log v_k). The KS distance of candidate k is
#   D_k = max_{i >= k} max(N_i / m - S_i, S_i - N_{i+1} / m),   S_i = (v_i / v_k)**(1 - alpha_k),
# m = N_k (N_i / m: empirical P(T >= v_i); N_{i+1} / m: P(T > v_i); S_i the model's survival).
# Because N and S both fall with i, on an index range [a, b] every term is bounded by the range's
# ends, max(N_a / m - S_b, S_a - N_{b+1} / m): a branch and bound over bisected ranges finds D_k
# exactly while visiting only the ranges whose bound exceeds the largest term found so far (about
# sqrt(m) evaluations for a tail that follows the law), and stops as soon as D_k exceeds the best
# D of the candidates before it (that candidate cannot win).

_LEAF = 16  # ranges this short are evaluated point by point
_STACK = 160  # > 2 log2(2**63): one pending sibling per bisection level


@njit(cache=True)
def tail_suffix_sums(logv: np.ndarray, counts: np.ndarray):
    """(N, W): suffix counts (int64, length u + 1, N[u] = 0) and suffix sums of count * log v."""
    u = logv.size
    N = np.zeros(u + 1, dtype=np.int64)
    W = np.zeros(u + 1)
    for i in range(u - 1, -1, -1):
        N[i] = N[i + 1] + counts[i]
        W[i] = W[i + 1] + counts[i] * logv[i]
    return N, W


@njit(cache=True)
def tail_ks(logv: np.ndarray, N: np.ndarray, k: int, beta: float, threshold: float, hint: int):
    """KS distance D_k of candidate ``k`` (tail size N[k], exponent alpha = 1 + beta) and the index
    where it is attained.

    Exact (up to rounding) unless it exceeds ``threshold``: then some value > threshold is returned
    as soon as one is found (the candidate loses to one with D <= threshold); ``np.inf`` disables
    that. ``hint`` (an index, e.g. the previous candidate's maximiser; -1 for none) is evaluated
    first: neighbouring candidates deviate most at nearly the same place, so the search starts
    with a near-maximal value and prunes almost everything else.
    """
    u = logv.size
    inv_m = 1.0 / N[k]
    lk = logv[k]
    best = 0.0
    arg = k
    if hint >= k and hint < u:
        s = np.exp(-beta * (logv[hint] - lk))
        best = max(N[hint] * inv_m - s, s - N[hint + 1] * inv_m)
        arg = hint
        if best > threshold:
            return best, arg
    st_a = np.empty(_STACK, dtype=np.int64)
    st_b = np.empty(_STACK, dtype=np.int64)
    st_sa = np.empty(_STACK)
    st_sb = np.empty(_STACK)
    sp = 0
    st_a[0], st_b[0], st_sa[0], st_sb[0] = k, u - 1, 1.0, np.exp(-beta * (logv[u - 1] - lk))
    sp = 1
    while sp > 0:
        sp -= 1
        a, b, sa, sb = st_a[sp], st_b[sp], st_sa[sp], st_sb[sp]
        ub = max(N[a] * inv_m - sb, sa - N[b + 1] * inv_m)
        if ub <= best:
            continue
        if b - a < _LEAF:
            for i in range(a, b + 1):
                s = np.exp(-beta * (logv[i] - lk))
                e = max(N[i] * inv_m - s, s - N[i + 1] * inv_m)
                if e > best:
                    best = e
                    arg = i
            if best > threshold:
                return best, arg
            continue
        mid = (a + b) // 2
        sm = np.exp(-beta * (logv[mid] - lk))
        sm1 = np.exp(-beta * (logv[mid + 1] - lk))
        e0 = max(N[mid] * inv_m - sm, sm - N[mid + 1] * inv_m)
        e1 = max(N[mid + 1] * inv_m - sm1, sm1 - N[mid + 2] * inv_m)
        if e0 > best or e1 > best:
            if e0 >= e1:
                best, arg = e0, mid
            else:
                best, arg = e1, mid + 1
            if best > threshold:
                return best, arg
        ub_l = max(N[a] * inv_m - sm, sa - N[mid + 1] * inv_m)
        ub_r = max(N[mid + 1] * inv_m - sb, sm1 - N[b + 1] * inv_m)
        # push the weaker child first so that the stronger one is searched next
        if ub_l >= ub_r:
            if ub_r > best:
                st_a[sp], st_b[sp], st_sa[sp], st_sb[sp] = mid + 1, b, sm1, sb
                sp += 1
            if ub_l > best:
                st_a[sp], st_b[sp], st_sa[sp], st_sb[sp] = a, mid, sa, sm
                sp += 1
        else:
            if ub_l > best:
                st_a[sp], st_b[sp], st_sa[sp], st_sb[sp] = a, mid, sa, sm
                sp += 1
            if ub_r > best:
                st_a[sp], st_b[sp], st_sa[sp], st_sb[sp] = mid + 1, b, sm1, sb
                sp += 1
    return best, arg


@njit(cache=True)
def tail_candidates(counts: np.ndarray, N: np.ndarray, min_tail: int, grid: int, k_lo: int) -> np.ndarray:
    """Indices k >= ``k_lo`` of the candidate t_min values, ascending.

    A candidate is an observed value (count > 0) with at least ``min_tail`` values at or above it.
    Every such value is a candidate while its tail holds at most ``grid`` values; above that they are
    thinned to one per relative change 1 / ``grid`` of the tail size (``grid`` = 0: no thinning).
    """
    u = counts.size
    out = np.empty(u, dtype=np.int64)
    c = 0
    last = -1
    for k in range(k_lo, u):
        if counts[k] == 0:
            continue
        m = N[k]
        if m < min_tail:
            break
        if grid > 0 and last > grid and (last - m) * grid < last:
            continue
        out[c] = k
        c += 1
        last = m
    return out[:c]


@njit(cache=True)
def tail_scan_block(logv: np.ndarray, N: np.ndarray, W: np.ndarray, cand: np.ndarray, best_d: float,
                    prune: bool):
    """Alpha and D of the candidates ``cand`` (one block of a scan).

    Returns (alpha, D) arrays. With ``prune`` a candidate's D is exact only if it is <= the running
    best (``best_d`` on entry, then the block's own minimum); a pruned one is some value above it.
    alpha is inf (and D inf) where every tail value equals t_min.
    """
    nc = cand.size
    alphas = np.empty(nc)
    ds = np.empty(nc)
    hint = -1
    for j in range(nc):
        k = cand[j]
        m = N[k]
        s = W[k] - m * logv[k]
        if s <= 0.0:
            alphas[j] = np.inf
            ds[j] = np.inf
            continue
        beta = m / s
        alphas[j] = 1.0 + beta
        d, hint = tail_ks(logv, N, k, beta, best_d if prune else np.inf, hint)
        ds[j] = d
        if d < best_d:
            best_d = d
    return alphas, ds


@njit(cache=True)
def _scan_pass(logv, N, W, cand, k_hi, step, best_k, best_a, best_d):
    """Every ``step``-th candidate below ``k_hi`` against the running best (k, alpha, D)."""
    hint = -1
    for j in range(0, cand.size, step):
        k = cand[j]
        if k >= k_hi:
            break
        m = N[k]
        s = W[k] - m * logv[k]
        if s <= 0.0:
            continue
        beta = m / s
        d, hint = tail_ks(logv, N, k, beta, best_d, hint)
        # the smallest t_min wins a tie, as np.argmin over all candidates would
        if d < best_d or (d == best_d and k < best_k):
            best_k, best_a, best_d = k, 1.0 + beta, d
    return best_k, best_a, best_d


@njit(cache=True)
def _tail_scan_one(logv, counts, min_tail, grid, k_lo, k_hi, k_hint=-1):
    """Best candidate in [k_lo, k_hi) of one data set: (k, alpha, D, m); k = -1 if none.

    A first pass over the candidate nearest ``k_hint`` (e.g. the choice on the data a resample was
    drawn from) and ~256 evenly spread candidates finds a small D; with it as the threshold the
    full pass abandons every worse candidate at its first large deviation. The result is the same
    as evaluating every candidate in full.
    """
    N, W = tail_suffix_sums(logv, counts)
    cand = tail_candidates(counts, N, min_tail, grid, k_lo)
    best_k, best_a, best_d = -1, np.nan, np.inf
    if k_hint >= 0 and cand.size > 0:
        j = min(np.searchsorted(cand, k_hint), cand.size - 1)
        best_k, best_a, best_d = _scan_pass(logv, N, W, cand[j:j + 1], k_hi, _I0() + 1, best_k, best_a, best_d)
    best_k, best_a, best_d = _scan_pass(logv, N, W, cand, k_hi, max(1, cand.size // 256), best_k, best_a, best_d)
    best_k, best_a, best_d = _scan_pass(logv, N, W, cand, k_hi, _I0() + 1, best_k, best_a, best_d)
    return best_k, best_a, best_d, (N[best_k] if best_k >= 0 else 0)


@njit(parallel=True, cache=True)
def tail_scan_rows(logv: np.ndarray, counts: np.ndarray, min_tail: int, grid: int, k_lo: np.ndarray,
                   k_hi: np.ndarray):
    """The KS-chosen t_min of every row of ``counts`` (rows: resamples of the same values ``logv``).

    Row r searches candidates k_lo[r] <= k < k_hi[r]. Returns (k, alpha, D, n_tail) arrays; k = -1
    where no candidate exists. Rows are independent, so the result does not depend on the threads.
    """
    r = counts.shape[0]
    ks = np.empty(r, dtype=np.int64)
    al = np.empty(r)
    ds = np.empty(r)
    ms = np.empty(r, dtype=np.int64)
    for i in prange(r):
        ks[i], al[i], ds[i], ms[i] = _tail_scan_one(logv, counts[i], min_tail, grid, k_lo[i], k_hi[i])
    return ks, al, ds, ms


@njit(parallel=True, cache=True)
def tail_scan_ragged(logv: np.ndarray, counts: np.ndarray, offsets: np.ndarray, min_tail: int, grid: int):
    """As :func:`tail_scan_rows` for data sets of different values: set r is
    ``logv[offsets[r]:offsets[r + 1]]`` with its counts; all candidates searched. Returns (alpha, D,
    n_tail) arrays (alpha NaN where none)."""
    r = offsets.size - 1
    al = np.empty(r)
    ds = np.empty(r)
    ms = np.empty(r, dtype=np.int64)
    for i in prange(r):
        lo, hi = offsets[i], offsets[i + 1]
        _, al[i], ds[i], ms[i] = _tail_scan_one(logv[lo:hi], counts[lo:hi], min_tail, grid, _I0(), hi - lo)
    return al, ds, ms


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


@njit(cache=True)
def tail_fixed_one(lv: np.ndarray, c: np.ndarray):
    """alpha and exact KS distance of one data set whose t_min is fixed at its first value ``lv[0]``
    (count ``c[0]`` may be 0: a t_min that is not an observation); (NaN, inf) where the tail is empty
    or all equal to t_min. The row body of :func:`tail_fixed_ragged`, and the serial call for a
    single set (a parallel kernel over one set would only cost its compilation)."""
    N, W = tail_suffix_sums(lv, c)
    m = N[0]
    s = W[0] - m * lv[0]
    if m == 0 or s <= 0.0:
        return np.nan, np.inf
    beta = m / s
    d, _ = tail_ks(lv, N, _I0(), beta, np.inf, _I0() - 1)
    return 1.0 + beta, d


@njit(parallel=True, cache=True)
def tail_fixed_ragged(logv: np.ndarray, counts: np.ndarray, offsets: np.ndarray):
    """alpha and exact KS distance of data sets whose t_min is fixed at their first value.

    Set r is ``logv[offsets[r]:offsets[r + 1]]`` with its counts (:func:`tail_fixed_one` per set).
    Returns (alpha, D); NaN / inf where the tail is empty or all equal to t_min.
    """
    r = offsets.size - 1
    al = np.empty(r)
    ds = np.empty(r)
    for i in prange(r):
        lo, hi = offsets[i], offsets[i + 1]
        al[i], ds[i] = tail_fixed_one(logv[lo:hi], counts[lo:hi])
    return al, ds


# --------------------------------------------------------------------------------------------
# Bootstrap and goodness-of-fit replicates, drawn inside the kernels
# --------------------------------------------------------------------------------------------
# Each replicate r seeds the generator of the thread that runs it with seeds[r] (numba keeps one
# Mersenne-Twister state per thread; np.random.seed inside a parallel loop seeds the current
# thread's), then draws its data: replicate r's numbers depend on seeds[r] only, never on the
# threads. The seeds come from a spawned SeedSequence.


@njit(cache=True)
def _resample_counts(pos2idx: np.ndarray, n_pos: int, n_draw: int, u: int) -> np.ndarray:
    """Counts over u distinct values of ``n_draw`` draws with replacement from the first ``n_pos``
    positions of a sorted sample (``pos2idx``: position -> distinct value)."""
    counts = np.zeros(u, dtype=np.int64)
    buf = np.empty(4096, dtype=np.int64)
    distinct = u == n_pos  # no ties: position = value index, one random access fewer per draw
    done = 0
    while done < n_draw:
        b = min(4096, n_draw - done)
        # floor(U n_pos), U a 53-bit uniform: uniform on 0..n_pos-1 to within n_pos / 2**53. Drawn
        # block-wise, so that the scatter below has independent iterations whose cache misses overlap
        # (drawing and scattering one by one is ~7x slower)
        for j in range(b):
            buf[j] = int(np.random.random() * n_pos)
        if distinct:
            for j in range(b):
                counts[buf[j]] += 1
        else:
            for j in range(b):
                counts[pos2idx[buf[j]]] += 1
        done += b
    return counts


@njit(cache=True)
def _bootstrap_one(logv, pos2idx, seed, min_tail, grid, k_fixed, k_hint):
    """alpha of one bootstrap resample drawn from ``seed`` (the row body of :func:`tail_bootstrap_rows`)."""
    u = logv.size
    n = pos2idx.size
    np.random.seed(seed)
    counts = _resample_counts(pos2idx, n, n, u)
    if k_fixed >= 0:
        N, W = tail_suffix_sums(logv, counts)
        m = N[k_fixed]
        s = W[k_fixed] - m * logv[k_fixed]
        return 1.0 + m / s if m >= min_tail and s > 0.0 else np.nan
    k, a, _, _ = _tail_scan_one(logv, counts, min_tail, grid, _I0(), u, k_hint)
    return a if k >= 0 else np.nan


@njit(parallel=True, cache=True)
def tail_bootstrap_rows(logv: np.ndarray, pos2idx: np.ndarray, seeds: np.ndarray, min_tail: int, grid: int,
                        k_fixed: int, k_hint: int):
    """alpha of bootstrap resamples of a sample (distinct sorted ``logv``, ``pos2idx`` of its n values).

    ``k_fixed`` >= 0: t_min fixed at value ``k_fixed`` (alpha in closed form); -1: t_min re-chosen by
    the KS scan in every resample (``k_hint``: the sample's own choice, tried first). NaN where a
    resample has fewer than ``min_tail`` values in the tail. Threads over resamples; the same numbers
    as :func:`tail_bootstrap_serial` (each resample draws from its own seed).
    """
    r = seeds.size
    al = np.empty(r)
    for i in prange(r):
        al[i] = _bootstrap_one(logv, pos2idx, seeds[i], min_tail, grid, k_fixed, k_hint)
    return al


@njit(cache=True)
def tail_bootstrap_serial(logv: np.ndarray, pos2idx: np.ndarray, seeds: np.ndarray, min_tail: int, grid: int,
                          k_fixed: int, k_hint: int):
    """:func:`tail_bootstrap_rows` on one thread: for small jobs, whose run is shorter than the
    threaded kernel's compilation (~5 s of one core, paid once per install)."""
    r = seeds.size
    al = np.empty(r)
    for i in range(r):
        al[i] = _bootstrap_one(logv, pos2idx, seeds[i], min_tail, grid, k_fixed, k_hint)
    return al


@njit(cache=True)
def _sorted_power_law_logs(m: int, log_t_min: float, beta: float) -> np.ndarray:
    """log of ``m`` power-law values t_min U^(-1/beta), ascending, drawn already sorted (O(m), no
    sort): the uniform order statistics from the top down, U_(m) = V_m^(1/m) and
    U_(k) = U_(k+1) V_k^(1/k) for independent uniforms V (the largest uniform gives the smallest
    value), one logarithm per value."""
    out = np.empty(m)
    log_u = 0.0
    for k in range(m, 0, -1):
        log_u += np.log(1.0 - np.random.random()) / k  # 1 - random() is in (0, 1]: no log(0)
        out[m - k] = log_t_min - log_u / beta
    return out


@njit(cache=True)
def _gof_one(logv_body, pos2idx_body, n, n_tail, log_t_min, beta, seed, min_tail, grid, chosen, k_hint):
    """KS distance of one synthetic data set drawn from ``seed`` (the row body of :func:`tail_gof_rows`)."""
    ub = logv_body.size
    n_body = pos2idx_body.size
    np.random.seed(seed)
    if chosen and n_body > 0:
        m = np.random.binomial(n, n_tail / n)
        body = _resample_counts(pos2idx_body, n_body, n - m, ub)
        tail = _sorted_power_law_logs(m, log_t_min, beta)
        lv = np.empty(ub + m)
        c = np.empty(ub + m, dtype=np.int64)
        # element loops, not slice assignments: numba compiles a shape-mismatch error message for
        # each of those (~2.5 s of compilation for this kernel)
        for j in range(ub):
            lv[j] = logv_body[j]
            c[j] = body[j]
        for j in range(m):
            lv[ub + j] = tail[j]
            c[ub + j] = 1
        k, _, d, _ = _tail_scan_one(lv, c, min_tail, grid, _I0(), lv.size, k_hint)
        return d if k >= 0 else np.inf
    m = n_tail
    lv = np.empty(m + 1)
    c = np.ones(m + 1, dtype=np.int64)
    lv[0] = log_t_min  # t_min itself, no observation: the fixed lower end
    c[0] = 0
    tail = _sorted_power_law_logs(m, log_t_min, beta)
    for j in range(m):
        lv[1 + j] = tail[j]
    N, W = tail_suffix_sums(lv, c)
    s = W[0] - N[0] * lv[0]
    if N[0] < 2 or s <= 0.0:
        return np.inf
    d, _ = tail_ks(lv, N, _I0(), N[0] / s, np.inf, _I0() - 1)
    return d


@njit(parallel=True, cache=True)
def tail_gof_rows(logv_body: np.ndarray, pos2idx_body: np.ndarray, n: int, n_tail: int, log_t_min: float,
                  beta: float, seeds: np.ndarray, min_tail: int, grid: int, chosen: bool, k_hint: int):
    """KS distances of Clauset-Shalizi-Newman synthetic data sets (Sec. 4.1).

    Each set has ``n`` values: with probability n_tail / n a power law (exponent 1 + beta) above
    t_min, else a draw from the body (the values below t_min: distinct ``logv_body``, ``pos2idx_body``
    over its n - n_tail values); ``chosen``: t_min re-chosen by the KS scan, else fixed (the set is the
    tail alone, n_tail values). Returns D* (inf where a set has no tail).
    Threads over sets; the same numbers as :func:`tail_gof_serial`.
    """
    r = seeds.size
    out = np.empty(r)
    for i in prange(r):
        out[i] = _gof_one(logv_body, pos2idx_body, n, n_tail, log_t_min, beta, seeds[i], min_tail, grid, chosen,
                          k_hint)
    return out


@njit(cache=True)
def tail_gof_serial(logv_body: np.ndarray, pos2idx_body: np.ndarray, n: int, n_tail: int, log_t_min: float,
                    beta: float, seeds: np.ndarray, min_tail: int, grid: int, chosen: bool, k_hint: int):
    """:func:`tail_gof_rows` on one thread (small jobs: see :func:`tail_bootstrap_serial`)."""
    r = seeds.size
    out = np.empty(r)
    for i in range(r):
        out[i] = _gof_one(logv_body, pos2idx_body, n, n_tail, log_t_min, beta, seeds[i], min_tail, grid, chosen,
                          k_hint)
    return out
