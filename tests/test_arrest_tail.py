"""The arrest-time tail estimator (comparison.stats.arrests): exact against brute force and against
the `powerlaw` package, its intervals calibrated on synthetic records built by another route.

Synthetic records: a flowing body of exponential lapses (mean 0.2, ten times as many as the
arrests, so P(body lapse >= t_clog = 2) = e^-10) interleaved with arrests drawn by the inverse CDF
written out here, t = t_clog (1 - U)^(-1 / (alpha - 1)) -- not numpy's pareto, not the estimator's
sorted spacings. Seeds are fixed (spawned per case), so every check is deterministic; the tolerances
say why the seeds are not cherry-picked.
"""
from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy import stats

from comparison.stats import arrests as ar
from comparison.stats import _kernels as K

T_CLOG = 2.0


def synthetic_lapses(rng: np.random.Generator, alpha: float, n_arrests: int, *, body_ratio: int = 10,
                     body_mean: float = 0.2) -> np.ndarray:
    """Lapses of a record: exponential flowing lapses and inverse-CDF power-law arrests above t_clog."""
    u = rng.random(n_arrests)
    arrests = T_CLOG * (1.0 - u) ** (-1.0 / (alpha - 1.0))
    body = rng.exponential(body_mean, body_ratio * n_arrests)
    return rng.permutation(np.concatenate([body, arrests]))


def stream(*key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(2026, spawn_key=key))


# ---------------------------------------------------------------- the scan is exact

def brute_force_scan(x: np.ndarray, min_tail: int):
    """Every distinct value as t_min: alpha by the closed form, D by scipy's one-sample KS test
    against the fitted power law (the textbook O(n^2) CSN scan)."""
    out = []
    for t0 in np.unique(x):
        tail = x[x >= t0]
        if tail.size < min_tail:
            break
        s = np.log(tail / t0).sum()
        if s <= 0:
            continue
        a = 1 + tail.size / s
        d = stats.kstest(tail, lambda t, a=a, t0=t0: 1 - (t / t0) ** (1 - a)).statistic
        out.append((t0, a, d))
    return out


@pytest.mark.parametrize("case", range(12))
def test_scan_equals_brute_force(case):
    rng = stream(1, case)
    n = int(rng.integers(20, 150))
    x = np.r_[T_CLOG + rng.exponential(0.5, n), T_CLOG * (1 - rng.random(n)) ** (-1 / rng.uniform(0.5, 2.0))]
    if case % 3 == 0:
        x = np.round(x, 1)  # ties: an ECDF with jumps of several values
    x = x[x >= T_CLOG]
    ref = brute_force_scan(x, 5)
    j = int(np.argmin([d for _, _, d in ref]))  # first minimum: the smallest t_min wins a tie
    res = ar.arrest_tail(x, t_clog=T_CLOG, min_tail=5, n_bootstrap=0, compare=False, t_clog_values=(),
                         t_min_grid=0)
    assert res.t_min == ref[j][0]
    assert res.alpha == pytest.approx(ref[j][1], rel=1e-12)
    assert res.ks == pytest.approx(ref[j][2], rel=1e-9)
    # every candidate's D, not only the winner's (no pruning)
    sd = ar._Sorted(x)
    cand = K.tail_candidates(sd.counts, sd.N, 5, 0, 0)
    al, ds = K.tail_scan_block(sd.logv, sd.N, sd.W, cand, np.inf, False)
    fin = np.isfinite(al)
    assert np.allclose(ds[fin], [d for _, _, d in ref], rtol=1e-9, atol=1e-15)


def test_pruned_scan_keeps_the_winner_and_bounds_the_losers():
    rng = stream(2)
    x = np.r_[T_CLOG + rng.exponential(1.0, 3000), T_CLOG * (1 - rng.random(3000)) ** (-1 / 1.2)]
    sd = ar._Sorted(x)
    cand = K.tail_candidates(sd.counts, sd.N, 10, 0, 0)
    al, exact = K.tail_scan_block(sd.logv, sd.N, sd.W, cand, np.inf, False)
    _, pruned = K.tail_scan_block(sd.logv, sd.N, sd.W, cand, np.inf, True)
    j = int(np.argmin(exact))
    assert pruned[j] == exact[j] and int(np.argmin(pruned)) == j
    # a pruned candidate's value is a lower bound of its D that already exceeds the winner's
    assert np.all(pruned <= exact * (1 + 1e-12) + 1e-15)
    assert np.all((pruned == exact) | (pruned > exact[j]))


def test_thinned_candidates_for_large_tails():
    """Above T_MIN_GRID tail values the candidates are thinned to relative steps of 1/grid in tail
    size; below it every arrest is one. Against every candidate: alpha within 0.1 SE."""
    rng = stream(3)
    x = synthetic_lapses(rng, 2.2, 20000)
    x = x[x >= T_CLOG]
    sd = ar._Sorted(x)
    grid = 1024
    cand = K.tail_candidates(sd.counts, sd.N, 10, grid, 0)
    m = sd.N[cand]
    small = m <= grid
    assert np.array_equal(cand[small], np.flatnonzero((sd.N[:-1] <= grid) & (sd.N[:-1] >= 10)))
    steps = -np.diff(m)
    assert np.all(steps[:-1][m[1:-1] > grid] * grid <= m[:-2][m[1:-1] > grid] + grid)
    full = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=0, compare=False, t_clog_values=(), t_min_grid=0)
    thin = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=0, compare=False, t_clog_values=(), t_min_grid=grid)
    assert abs(thin.alpha - full.alpha) < 0.1 * full.se
    assert thin.ks >= full.ks and thin.ks - full.ks < 0.1 / math.sqrt(full.n_tail)


# ---------------------------------------------------------------- against the powerlaw package

@pytest.mark.parametrize("case", range(3))
def test_matches_the_powerlaw_package(case):
    powerlaw = pytest.importorskip("powerlaw")
    rng = stream(4, case)
    alpha = (1.8, 2.4, 2.2)[case]
    x = synthetic_lapses(rng, alpha, 400, body_mean=0.5)
    if case == 2:  # contamination just above t_clog: the KS rule moves t_min above it
        x = np.r_[x, T_CLOG + rng.exponential(1.0, 150)]
    res = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=0, t_clog_values=(), t_min_grid=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # powerlaw's KS distance compares the CDFs at the data points only (the ECDF's right limits),
        # not the supremum that scipy's kstest and ours take, so its own scan may pick another t_min:
        # the t_min choice is checked against scipy above; here powerlaw fits at ours
        fit = powerlaw.Fit(x[x >= T_CLOG], discrete=False, xmin=res.t_min, verbose=False)
        assert fit.n_tail == res.n_tail
        assert fit.power_law.alpha == pytest.approx(res.alpha, rel=1e-10)
        for alt in ("truncated_power_law", "exponential", "lognormal"):
            r_pl, p_pl = fit.distribution_compare("power_law", alt)
            z_pl, _ = fit.distribution_compare("power_law", alt, normalized_ratio=True)
            ours = res.comparison(alt)
            if alt == "lognormal" and (ours.at_bound or caught):
                continue  # powerlaw underflows there (checked with mpmath below)
            # its MLEs are numerical: R to 1e-3 log-likelihood units
            assert ours.log_likelihood_ratio == pytest.approx(r_pl, abs=1e-3)
            assert ours.normalized_ratio == pytest.approx(z_pl, abs=0.02)
            if alt == "truncated_power_law":  # nested on the boundary: our chi-bar p is half
                if ours.log_likelihood_ratio == 0.0:  # lambda = 0: the mass of chi-bar at 0
                    assert ours.p_value == 1.0 and abs(r_pl) < 1e-3
                else:
                    assert ours.p_value == pytest.approx(p_pl / 2, rel=0.02, abs=1e-4)
            else:
                assert ours.p_value == pytest.approx(p_pl, rel=0.02, abs=1e-4)


def test_lognormal_likelihood_in_high_precision():
    """The power-law limit of the truncated lognormal (mu -> -inf) underflows in double precision
    (powerlaw 2.0 warns there and overstates the lognormal by ~0.8 log units on such data); ours is
    stable: its log-likelihood equals a 50-digit mpmath evaluation, and its MLE is at least as good
    as the power law it contains in the limit (R <= 0 up to 1e-9)."""
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.dps = 50
    for case, (alpha, contaminate) in enumerate(((1.8, False), (2.2, True))):
        rng = stream(5, case)
        x = synthetic_lapses(rng, alpha, 300)
        if contaminate:
            x = np.r_[x, T_CLOG + rng.lognormal(0.0, 0.5, 200)]
        res = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=0, t_clog_values=())
        c = res.comparison("lognormal")
        tail = x[x >= res.t_min]
        mu, sig = c.params["mu"], c.params["sigma"]
        if abs(mu) > 1e6:
            continue  # the limit itself: no finite reference point
        z0 = mpmath.ncdf((mpmath.mpf(mu) - mpmath.log(res.t_min)) / sig)
        ll = sum(-mpmath.log(t) - mpmath.log(sig) - mpmath.log(mpmath.sqrt(2 * mpmath.pi))
                 - (mpmath.log(t) - mu) ** 2 / (2 * sig * sig) - mpmath.log(z0) for t in tail)
        ll_pl = float(np.sum(np.log((res.alpha - 1) / res.t_min) - res.alpha * np.log(tail / res.t_min)))
        assert ll_pl - float(ll) == pytest.approx(c.log_likelihood_ratio, abs=1e-7)
        assert c.log_likelihood_ratio <= 1e-9


def test_sorted_power_law_draws():
    """The kernels' synthetic tails (drawn already sorted, one log per value) are power-law samples:
    ascending, >= t_min, and KS-consistent with the law (p > 0.001 for each of 5 seeds: 0.5 % false
    failure)."""
    from numba import njit

    @njit
    def draw(seed, m, lt, beta):
        np.random.seed(seed)
        return K._sorted_power_law_logs(m, lt, beta)

    for seed in range(5):
        x = np.exp(draw(seed, 20000, math.log(T_CLOG), 1.2))
        assert np.all(np.diff(x) >= 0) and x[0] >= T_CLOG
        assert stats.kstest(x, lambda t: 1 - (t / T_CLOG) ** -1.2).pvalue > 1e-3


def test_log_expint_against_mpmath():
    mpmath = pytest.importorskip("mpmath")
    for a in (-3.0, 0.5, 1.0, 1.001, 1.5, 2.0, 3.0, 10.0):
        for z in (1e-12, 1e-4, 0.3, 3.0, 100.0, 1e3):
            ref = float(mpmath.log(mpmath.expint(a, z)))
            assert ar.log_expint(a, z) == pytest.approx(ref, rel=1e-10, abs=1e-12)
    assert ar.log_expint(2.5, 0.0) == pytest.approx(-math.log(1.5))
    assert ar.log_expint(1.0, 0.0) == math.inf


def test_alternatives_recognised():
    """Lognormal and exponential arrests are told apart from a power law (Vuong p < 0.01 with the
    right sign); a power law with an exponential cut-off is the nested alternative."""
    rng = stream(6)
    lognormal = T_CLOG + rng.lognormal(1.0, 0.6, 2000)
    res = ar.arrest_tail(lognormal, t_clog=T_CLOG, t_min=T_CLOG, n_bootstrap=0, t_clog_values=())
    c = res.comparison("lognormal")
    assert c.favoured() == "lognormal" and c.p_value < 0.01 and not c.at_bound
    expo = T_CLOG + rng.exponential(3.0, 2000)
    res = ar.arrest_tail(expo, t_clog=T_CLOG, t_min=T_CLOG, n_bootstrap=0, t_clog_values=())
    assert res.comparison("exponential").favoured() == "exponential"
    assert res.comparison("exponential").params["lambda"] == pytest.approx(1 / 3.0, rel=0.1)
    # t^-1.5 e^(-t / 30) by rejection from the power law (accept with e^(-(t - 2) / 30))
    pl = T_CLOG * (1 - rng.random(40000)) ** (-1 / 0.5)
    cut = pl[rng.random(pl.size) < np.exp(-(pl - T_CLOG) / 30.0)][:3000]
    res = ar.arrest_tail(cut, t_clog=T_CLOG, t_min=T_CLOG, n_bootstrap=0, t_clog_values=())
    c = res.comparison("truncated_power_law")
    assert c.nested and c.favoured() == "truncated_power_law"
    assert c.params["lambda"] == pytest.approx(1 / 30.0, rel=0.25)
    assert c.params["alpha"] == pytest.approx(1.5, abs=0.15)


# ---------------------------------------------------------------- intervals and verdicts

def _study(alphas, replicates, n_arrests, n_bootstrap=200, **synth):
    rows = {}
    for alpha in alphas:
        cover = decided = wrong = 0
        for i in range(replicates):
            rng = stream(7, int(round(alpha * 10)), i)
            res = ar.arrest_tail(synthetic_lapses(rng, alpha, n_arrests, **synth), t_clog=T_CLOG,
                                 n_bootstrap=n_bootstrap, seed=i, compare=False, t_clog_values=())
            cover += res.ci[0] <= alpha <= res.ci[1]
            if res.verdict != "undecided":
                decided += 1
                wrong += res.verdict != ("clogged" if alpha <= 2 else "flowing")
        rows[alpha] = (cover, decided, wrong)
        print(f"alpha {alpha}: interval covers in {cover}/{replicates}, decided {decided}, wrong verdicts {wrong}")
    return rows


def test_interval_coverage_and_verdicts_small():
    """10 replicates of 300 arrests at alpha = 1.6 and 2.6: at nominal 95 % coverage, <= 7 of 10
    covering has probability 1.2 %; the verdict is never wrong when it is given."""
    for alpha, (cover, decided, wrong) in _study((1.6, 2.6), 10, 300).items():
        assert cover >= 8 and wrong == 0 and decided >= 8, alpha


@pytest.mark.slow
def test_interval_coverage_and_verdicts_slow():
    """Issue 26's goal: alpha = 1.6, 1.8, 2.2, 2.6, 50 replicates of 300 arrests under a flowing
    body of 3000 short lapses each: coverage >= 90 % (45 of 50) and no wrong verdict."""
    for alpha, (cover, decided, wrong) in _study((1.6, 1.8, 2.2, 2.6), 50, 300).items():
        assert cover >= 45 and wrong == 0, alpha
    # the hard case, measured (docs/statistics.md): a flowing body of mean 0.5 puts ~18 % of the
    # lapses >= t_clog just above it; the verdict must still never be wrong
    print("flowing body of mean 0.5:")
    for alpha, (cover, decided, wrong) in _study((1.6, 1.8, 2.2, 2.6), 50, 300, body_mean=0.5).items():
        assert wrong == 0, alpha


def test_bootstrap_replicate_is_the_fit_on_a_resample():
    """A bootstrap replicate is the whole fit, t_min re-chosen, on a resample of the arrests: the
    replicate's counts redrawn with its seed (the kernel's own draw), expanded and refitted."""
    from numba import njit

    @njit
    def counts_of(seed, pos2idx, u):
        np.random.seed(seed)
        return K._resample_counts(pos2idx, pos2idx.size, pos2idx.size, u)

    x = synthetic_lapses(stream(8), 2.0, 300, body_mean=0.6)
    res = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=1, seed=5, compare=False, t_clog_values=())
    seed = ar._seeds(np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0]), 1)[0]
    sd = ar._Sorted(x[x >= T_CLOG])
    resample = np.repeat(sd.v, counts_of(seed, sd.pos2idx, sd.v.size))
    assert resample.size == sd.n
    refit = ar.arrest_tail(resample, t_clog=T_CLOG, n_bootstrap=0, compare=False, t_clog_values=())
    assert res.ci == pytest.approx((refit.alpha, refit.alpha), rel=1e-12)
    assert refit.t_min != res.t_min or refit.n_tail != res.n_tail  # a different tail was chosen


def test_verdict_comes_from_the_bootstrap_interval():
    res = ar.arrest_tail(synthetic_lapses(stream(9), 1.6, 400), t_clog=T_CLOG, n_bootstrap=100, seed=1,
                         compare=False, t_clog_values=())
    assert res.ci_kind == "bootstrap" and res.ci_bootstrap == res.ci and res.verdict == "clogged"
    assert res.ci[1] <= 2 and res.p_flowing < 1e-6
    exact = ar.arrest_tail(synthetic_lapses(stream(9), 1.6, 400), t_clog=T_CLOG, n_bootstrap=0,
                           compare=False, t_clog_values=())
    assert exact.ci_kind == "exact" and exact.ci == exact.ci_exact and exact.ci_bootstrap is None
    assert ar.verdict_of((1.8, 2.0)) == (True, "clogged")
    assert ar.verdict_of((2.0, 2.5)) == (None, "undecided")
    assert ar.verdict_of((2.01, 2.5)) == (False, "flowing")


def test_fit_ignores_the_flowing_lapses():
    """Only lapses >= t_clog enter: rescaling every flowing lapse changes nothing."""
    rng = stream(10)
    x = synthetic_lapses(rng, 2.2, 300)
    a = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=20, seed=3, compare=False, t_clog_values=())
    y = np.where(x < T_CLOG, x * 0.37, x)
    b = ar.arrest_tail(y, t_clog=T_CLOG, n_bootstrap=20, seed=3, compare=False, t_clog_values=())
    assert (a.alpha, a.ci, a.t_min, a.n_arrests) == (b.alpha, b.ci, b.t_min, b.n_arrests)
    assert a.t_min >= T_CLOG and a.n_arrests == int(np.count_nonzero(x >= T_CLOG))


def test_t_clog_sensitivity_rows():
    x = synthetic_lapses(stream(11), 1.8, 400)
    res = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=50, seed=2, compare=False)
    assert [s.t_clog for s in res.sensitivity] == [T_CLOG * f for f in ar.T_CLOG_FACTORS]
    main = next(s for s in res.sensitivity if s.t_clog == T_CLOG)
    assert (main.alpha, main.ci, main.verdict) == (res.alpha, res.ci, res.verdict)
    for s in res.sensitivity:
        assert s.n_arrests == int(np.count_nonzero(x >= s.t_clog)) and s.t_min >= s.t_clog
        assert s.ci[0] < 1.8 + 0.4 and s.ci[1] > 1.8 - 0.4  # a power law above every threshold
    few = ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=0, compare=False, t_clog_values=(T_CLOG, 1e4))
    assert few.sensitivity[-1].verdict == "too few arrests" and math.isnan(few.sensitivity[-1].alpha)


# ---------------------------------------------------------------- goodness of fit

def test_gof_size_and_power():
    """CSN p on power-law arrests (t_min re-chosen): rejection rate at 5 % over 60 records within
    3 binomial SDs (0.05 +- 0.084). Lognormal arrests are rejected as one power law above t_clog
    (with t_min re-chosen the KS rule may retreat into the far tail, where a lognormal is locally a
    steep power law: CSN's test then has little power, a known limit)."""
    r = 60
    rej = sum(ar.arrest_tail(synthetic_lapses(stream(12, i), 2.2, 200), t_clog=T_CLOG, n_bootstrap=0, n_gof=99,
                             seed=i, compare=False, t_clog_values=()).gof_p_value <= 0.05 for i in range(r))
    assert rej / r <= 0.05 + 3 * math.sqrt(0.0475 / r), rej
    x = T_CLOG * np.exp(stream(13).normal(0.8, 0.5, 2000))
    res = ar.arrest_tail(x[x >= T_CLOG], t_clog=T_CLOG, t_min=T_CLOG, n_bootstrap=0, n_gof=99, seed=1,
                         compare=False, t_clog_values=())
    assert res.gof_p_value <= 0.02


def test_gof_with_t_min_given():
    x = synthetic_lapses(stream(14), 2.2, 300)
    res = ar.arrest_tail(x, t_clog=T_CLOG, t_min=T_CLOG, n_bootstrap=20, n_gof=49, seed=1, compare=False,
                         t_clog_values=())
    assert not res.t_min_chosen and res.t_min == T_CLOG and 0 < res.gof_p_value <= 1
    assert res.ks == pytest.approx(stats.kstest(x[x >= T_CLOG], lambda t: 1 - (t / T_CLOG) ** (1 - res.alpha))
                                   .statistic, rel=1e-9)


# ---------------------------------------------------------------- the result, progress, input

def test_result_object_and_determinism():
    from numba import get_num_threads, set_num_threads

    x = synthetic_lapses(stream(15), 2.0, 300)
    kw = dict(t_clog=T_CLOG, n_bootstrap=40, n_gof=19, seed=7)
    a = ar.arrest_tail(x, **kw)
    with pytest.raises(Exception):
        a.alpha = 3.0  # type: ignore[misc]
    d = json.loads(json.dumps(a.to_dict()))
    assert d["verdict"] == a.verdict and len(d["comparisons"]) == 3 and len(d["sensitivity"]) == 4
    assert {"alternative", "favoured", "p_value"} <= set(d["comparisons"][0])
    n = get_num_threads()
    try:
        set_num_threads(1)
        b = ar.arrest_tail(x, **kw)
    finally:
        set_num_threads(n)
    assert a == b  # same seed, same result on one thread or many
    t = np.array([a.t_min / 2, a.t_min, 4 * a.t_min])
    f = a.ccdf(t)
    assert np.isnan(f[0]) and f[1] == pytest.approx(a.n_tail / a.n)
    assert f[2] == pytest.approx(a.n_tail / a.n * 4.0 ** (1 - a.alpha))


def test_threaded_and_serial_replicates_agree(monkeypatch):
    """The bootstrap and the goodness of fit give the same numbers whether their replicates run on the
    threaded kernels (large jobs) or the serial ones (small jobs, which never compile the threaded
    ones): every replicate draws from its own seed."""
    from numba import get_num_threads

    if get_num_threads() < 2:
        pytest.skip("one numba thread: the threaded kernels are never chosen")
    x = synthetic_lapses(stream(16), 2.2, 400)
    kw = dict(t_clog=T_CLOG, n_bootstrap=60, n_gof=39, seed=11)
    serial = ar.arrest_tail(x, **kw)
    calls = []
    for name in ("tail_bootstrap_rows", "tail_gof_rows"):
        real = getattr(ar, name)
        monkeypatch.setattr(ar, name, lambda *a, _r=real, _n=name: calls.append(_n) or _r(*a))
    monkeypatch.setattr(ar, "_THREADED_S", 0.0)  # every chunk after the first goes threaded
    monkeypatch.setattr(ar, "_CHUNK_S", 1e-7)  # one replicate per chunk
    threaded = ar.arrest_tail(x, **kw)
    assert {"tail_bootstrap_rows", "tail_gof_rows"} <= set(calls)
    assert threaded == serial
    # and the kernels themselves, row by row
    sd = np.sort(np.unique(x[x >= T_CLOG]))
    pos = np.arange(sd.size, dtype=np.int64)
    seeds = np.arange(1, 33, dtype=np.int64) * 7919
    lv = np.log(sd)
    a = K.tail_bootstrap_rows(lv, pos, seeds, 10, 0, -1, -1)
    b = K.tail_bootstrap_serial(lv, pos, seeds, 10, 0, -1, -1)
    assert np.array_equal(a, b, equal_nan=True) and np.isfinite(a).sum() > 20
    k = sd.size // 3
    g1 = K.tail_gof_rows(lv[:k], pos[:k], sd.size, sd.size - k, float(lv[k]), 1.2, seeds, 10, 0, True, k)
    g2 = K.tail_gof_serial(lv[:k], pos[:k], sd.size, sd.size - k, float(lv[k]), 1.2, seeds, 10, 0, True, k)
    assert np.array_equal(g1, g2) and np.isfinite(g1).all()


def test_progress_reaches_one_and_interrupt_propagates():
    seen = []
    x = synthetic_lapses(stream(16), 2.0, 300)
    ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=30, n_gof=10, seed=1, progress=lambda f, m="": seen.append(f))
    assert seen[-1] == 1.0 and all(0 <= f <= 1 for f in seen) and seen == sorted(seen)

    def stop(f, m=""):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ar.arrest_tail(x, t_clog=T_CLOG, n_bootstrap=30, seed=1, progress=stop)


@pytest.mark.parametrize("kw, match", [
    (dict(t_clog=0.0), "t_clog"),
    (dict(t_clog=-1.0), "t_clog"),
    (dict(t_clog=float("nan")), "t_clog"),
    (dict(t_clog=T_CLOG, t_min=1.0), "t_min must be >= t_clog"),
    (dict(t_clog=1e6), "arrest"),
    (dict(t_clog=T_CLOG, min_tail=1), "min_tail"),
    (dict(t_clog=T_CLOG, n_bootstrap=-1), "n_bootstrap"),
    (dict(t_clog=T_CLOG, n_gof=1.5), "n_gof"),
    (dict(t_clog=T_CLOG, confidence_level=1.0), "confidence_level"),
    (dict(t_clog=T_CLOG, t_clog_values=(1.0, -2.0)), "t_clog_values"),
    (dict(t_clog=T_CLOG, seed=-1), "seed"),
    (dict(t_clog=T_CLOG, t_min_grid=-1), "t_min_grid"),
])
def test_bad_input(kw, match):
    x = synthetic_lapses(stream(17), 2.0, 50)
    with pytest.raises(ValueError, match=match):
        ar.arrest_tail(x, **kw)


def test_bad_lapses():
    with pytest.raises(ValueError, match=">= 0"):
        ar.arrest_tail([1.0, -2.0, 3.0], t_clog=1.0)
    with pytest.raises(ValueError, match="finite"):
        ar.arrest_tail([1.0, np.nan], t_clog=1.0)
    with pytest.raises(ValueError, match="not all equal|undefined"):
        ar.arrest_tail(np.full(20, 3.0), t_clog=1.0)
