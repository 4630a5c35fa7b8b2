"""Shell-model ensembles on several threads, and the exactness of the cheap binomial draw."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from continuum import _shell_kernels as K
from continuum import shell_model as sm


# ---------------------------------------------------------------------------------------------
# ensembles: bit-identical for any number of workers, and equal to single runs
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", ["paper", "particles"])
def test_ensemble_workers_bit_identical_to_single_runs(variant):
    kw = dict(r0_over_dr=[2.7, 4.0, 5.0], members=3, seed=21, steps=3000, burn_in=300, variant=variant)
    one = list(sm.ensemble_runs(workers=1, **kw))
    two = list(sm.ensemble_runs(workers=2, **kw))
    assert [(r, i) for r, i, _ in one] == [(r, i) for r, i, _ in two] == \
        [(r, i) for r in (2.7, 4.0, 5.0) for i in range(3)]
    for (r0, i, a), (_, _, b) in zip(one, two):
        np.testing.assert_array_equal(a.outflow, b.outflow)
        np.testing.assert_array_equal(a.final_occupancy, b.final_occupancy)
        alone = sm.run(r0_over_dr=r0, steps=3000, burn_in=300, variant=variant, seed=sm.member_seed(21, r0, i))
        np.testing.assert_array_equal(a.outflow, alone.outflow)
    # and the members are different streams (a test that could not fail otherwise)
    assert not np.array_equal(one[3][2].outflow, one[4][2].outflow)


def test_run_ensemble_table_independent_of_workers():
    kw = dict(r0_over_dr=[3.0, 5.0], members=4, seed=3, steps=2000, burn_in=200)
    a = sm.run_ensemble(workers=1, **kw)
    b = sm.run_ensemble(workers=2, **kw)
    assert a.equals(b)
    # many interleavings: more workers than cores must not change anything either
    c = sm.run_ensemble(workers=5, **kw)
    assert a.equals(c)


def test_ensemble_refuses_bad_input_before_work():
    with pytest.raises(ValueError, match="workers"):
        sm.run_ensemble(r0_over_dr=5.0, members=2, seed=1, steps=10, workers=0)
    with pytest.raises(ValueError, match="r0_over_dr"):
        sm.ensemble_runs(r0_over_dr=[5.0, -1.0], members=2, seed=1, steps=10)  # at the call, not on iteration
    with pytest.raises(ValueError, match="r0_over_dr"):
        sm.ensemble_runs(r0_over_dr=[], members=2, seed=1, steps=10)
    with pytest.raises(ValueError, match="n_shell"):
        sm.ensemble_runs(r0_over_dr=5.0, members=2, seed=1, steps=10, n_shell=3)  # misspelt keyword
    with pytest.raises(ValueError, match="members"):
        sm.ensemble_runs(r0_over_dr=5.0, members=0, seed=1, steps=10)


# ---------------------------------------------------------------------------------------------
# the binomial draw: exact distribution in every branch
# ---------------------------------------------------------------------------------------------

def _chi2_pvalue(k: np.ndarray, n: int, p: float) -> float:
    """Chi-square goodness of fit of draws k against Binomial(n, p), cells merged to expected >= 5."""
    m = k.size
    lo, hi = stats.binom.ppf(1e-9, n, p), stats.binom.ppf(1 - 1e-9, n, p)
    support = np.arange(int(lo), int(hi) + 1)
    expected = m * stats.binom.pmf(support, n, p)
    expected[0] += m * stats.binom.cdf(support[0] - 1, n, p)
    expected[-1] += m * stats.binom.sf(support[-1], n, p)
    observed = np.bincount(np.clip(k - support[0], 0, support.size - 1), minlength=support.size).astype(float)
    # merge adjacent cells until each expects >= 5 (the chi-square approximation's usual condition)
    obs_m, exp_m, o, e = [], [], 0.0, 0.0
    for oi, ei in zip(observed, expected):
        o += oi
        e += ei
        if e >= 5:
            obs_m.append(o)
            exp_m.append(e)
            o = e = 0.0
    if e > 0:
        obs_m[-1] += o
        exp_m[-1] += e
    obs_m, exp_m = np.array(obs_m), np.array(exp_m)
    if obs_m.size < 2:
        return 1.0
    return float(stats.chisquare(obs_m, exp_m * obs_m.sum() / exp_m.sum()).pvalue)


# (n, p) covering: inversion with small N p (the jam's case, N ~ 1000, p ~ eps gamma), the p > 1/2
# flip, the BTPE branch of numba (N min(p, 1-p) > 20), tiny N, and a Bernoulli.
CASES = [(1, 0.3), (3, 0.9), (16, 0.0037), (960, 0.0039), (50, 0.3), (50, 0.7), (1000, 0.4), (10**6, 0.3),
         (40, 0.5)]


@pytest.mark.parametrize("n,p", CASES)
def test_binomial_chi_square_against_scipy(n, p):
    k = K.binomial_many(n, p, 50_000, 777)
    assert k.min() >= 0 and k.max() <= n
    # One test per case at level 1e-4: with 9 cases the chance of a false alarm is < 0.1 %, while
    # a wrong distribution (e.g. mean off by 2 % at n p = 4, or a normal approximation at N p ~ 4)
    # is rejected (test_binomial_chi_square_can_fail).
    assert _chi2_pvalue(k, n, p) > 1e-4


def test_binomial_chi_square_can_fail():
    # The test statistic above must detect a modest error: draws at p, tested against 1.03 p.
    k = K.binomial_many(960, 0.0039, 50_000, 777)
    assert _chi2_pvalue(k, 960, 0.0039 * 1.03) < 1e-4
    # and a normal approximation rounded to integers (what the cheap route must not do) at N p ~ 3.7
    rng = np.random.default_rng(1)
    approx = np.clip(np.rint(rng.normal(960 * 0.0039, math.sqrt(960 * 0.0039 * 0.9961), 50_000)), 0, 960)
    assert _chi2_pvalue(approx.astype(np.int64), 960, 0.0039) < 1e-4


def test_kernel_p_from_count_matches_public_p():
    # The kernel evaluates p from (N, A) with one division; it must agree with p(rho/rho_max, r).
    rng = np.random.default_rng(0)
    area = rng.uniform(0.5, 3000, 2000)
    n = area * np.concatenate([rng.uniform(0, 1, 1500), [0.0] * 100, [1.0] * 100, 1 - 10.0 ** -rng.uniform(3, 15, 300)])
    r = rng.uniform(0.5, 1000, 2000)
    lim = 0.01 * (0.4 - 1 / r)
    got = np.array([K.p_from_count(a, b, c, 3.0, d) for a, b, c, d in zip(n, area, r, lim)])
    want = sm.p_unobstructed(n / area, r)
    # the two differ only by the rounding of rho/rho_max (a few ulp, amplified by beta = 3 and by
    # X/(1+X)); 1e-12 relative is far below any physical effect, far above round-off
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)
