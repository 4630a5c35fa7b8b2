"""Statistics of avalanche sizes and time lapses, against closed forms, published/independent
implementations, and calibrated rejection rates.

Tolerances: a recovered parameter must lie within 4 standard errors of the truth (two-sided
false-failure probability 6e-5 per check). A rejection rate measured over R replicates at nominal
5 % must lie within 3 binomial SDs, 0.05 +- 3 sqrt(0.0475 / R) (false failure ~0.3 %), which
still fails for a test of size 0 or 10 % once R >= 200. Seeds are fixed, so these runs are
deterministic; the tolerances say why the fixed seeds are not cherry-picked.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import optimize, special, stats

from comparison import stats as cs
from comparison.stats._kernels import ks_geometric_rows, tail_candidates, tail_scan_block, tail_suffix_sums
from comparison.stats.laws import loglik_geometric, loglik_weibull


def streams(root: int, n: int):
    """Independent generators, member i independent of n (spawned SeedSequences)."""
    return [np.random.default_rng(np.random.SeedSequence(root, spawn_key=(i,))) for i in range(n)]


def rate_bounds(r: int, level: float = 0.05) -> tuple[float, float]:
    sd = math.sqrt(level * (1 - level) / r)
    return level - 3 * sd, level + 3 * sd


def discrete_weibull(rng, k: float, scale: float, size: int) -> np.ndarray:
    """Weibull variates rounded to integers, kept if >= 1: exactly the discretised Weibull
    (cdf differences over [s - 1/2, s + 1/2], normalised over s >= 1) that exponential_vs fits."""
    out = np.empty(0, dtype=int)
    while out.size < size:
        x = np.rint(scale * rng.weibull(k, size=2 * size)).astype(int)
        out = np.r_[out, x[x >= 1]]
    return out[:size]


# ================================================================ geometric fit

def test_geometric_mle_closed_form_matches_numerical_maximum():
    rng = np.random.default_rng(1)
    s = rng.geometric(0.2, size=400) + 2  # support {3, 4, ...}
    fit = cs.exponential_gof(s, s_min=3, n_resamples=0)
    assert fit.p == pytest.approx(1 / (s.mean() - 3 + 1), rel=1e-14)
    # independent: scipy's geom log-pmf maximised numerically (loc shifts the support to s_min)
    res = optimize.minimize_scalar(lambda p: -stats.geom.logpmf(s, p, loc=2).sum(),
                                   bounds=(1e-6, 1 - 1e-6), method="bounded", options={"xatol": 1e-12})
    assert fit.p == pytest.approx(res.x, rel=1e-6)
    assert fit.mean == pytest.approx(s.mean())
    assert fit.lam == pytest.approx(-1 / np.log(1 - fit.p))


def test_fisher_standard_errors_match_numerical_curvature():
    rng = np.random.default_rng(2)
    s = rng.geometric(0.05, size=300)
    fit = cs.exponential_gof(s, n_resamples=0)
    p, n = fit.p, fit.n
    h = 1e-5 * p
    ll = lambda q: loglik_geometric(s, 1, q).sum()  # noqa: E731
    # observed information at the MLE equals the expected n / (p^2 (1-p)) for the geometric law
    info = -(ll(p + h) - 2 * ll(p) + ll(p - h)) / h**2
    assert fit.se_p == pytest.approx(1 / np.sqrt(info), rel=1e-4)
    assert fit.se_p == pytest.approx(p * np.sqrt(1 - p) / np.sqrt(n), rel=1e-12)
    # delta method: d mean / dp = -1/p^2
    assert fit.se_mean == pytest.approx(fit.se_p / p**2, rel=1e-12)


def test_exact_ci_endpoints_solve_negative_binomial_tails():
    s = np.array([1, 1, 2, 3, 5, 8, 1, 2])
    fit = cs.exponential_gof(s, n_resamples=0, confidence_level=0.9)
    n, t = s.size, int((s - 1).sum())
    lo, hi = fit.p_ci
    # P(T <= t; p_lo) = 0.05 and P(T >= t; p_hi) = 0.05, T ~ NegBinom(n, p) failures
    assert stats.nbinom.cdf(t, n, lo) == pytest.approx(0.05, rel=1e-8)
    assert stats.nbinom.sf(t - 1, n, hi) == pytest.approx(0.05, rel=1e-8)
    assert fit.ci == pytest.approx((1 + (1 - hi) / hi, 1 + (1 - lo) / lo))
    assert fit.ci[0] < fit.mean < fit.ci[1]


def test_ci_coverage():
    """The exact interval is conservative: coverage >= 95 % minus 3 binomial SDs, and not wildly
    over (<= 98.5 %; an interval twice too wide would cover ~99.99 %)."""
    r, hits = 1000, 0
    for rng in streams(3, r):
        fit = cs.exponential_gof(rng.geometric(1 / 8, size=40), n_resamples=0)
        hits += fit.ci[0] <= 8 <= fit.ci[1]
    assert 0.95 - 3 * math.sqrt(0.0475 / r) <= hits / r <= 0.985


def test_geometric_round_trip():
    rng = np.random.default_rng(4)
    true_mean = 30.0
    fit = cs.exponential_gof(rng.geometric(1 / true_mean, size=2000), n_resamples=0)
    assert abs(fit.mean - true_mean) < 4 * fit.se_mean
    assert abs(fit.lam - (-1 / np.log(1 - 1 / true_mean))) < 4 * fit.se_mean  # dlam/dmean ~ 1


def test_pmf_band_and_counts():
    rng = np.random.default_rng(5)
    fit = cs.exponential_gof(rng.geometric(0.1, size=200), n_resamples=0)
    s = np.arange(1, 400)
    assert fit.pmf(s).sum() == pytest.approx(1 - (1 - fit.p) ** 399, rel=1e-12)
    assert fit.pmf([0, 1.5]).tolist() == [0.0, 0.0]
    lo, hi = fit.pmf_band(s)
    assert np.all(lo <= fit.pmf(s) + 1e-15) and np.all(fit.pmf(s) <= hi + 1e-15)
    # the band is the pmf's range over p in p_ci: brute force over a fine grid of p
    grid = np.linspace(*fit.p_ci, 2001)[:, None]
    vals = grid * (1 - grid) ** (s - 1)
    assert np.allclose(lo, vals.min(axis=0), rtol=1e-12)
    assert np.allclose(hi, vals.max(axis=0), rtol=1e-5)
    edges = np.array([1, 5, 10, 40, 10_000])
    assert fit.expected_counts(edges).sum() == pytest.approx(fit.n * (1 - fit.sf(10_000)))
    assert fit.expected_counts([1, 2])[0] == pytest.approx(fit.n * fit.p)


def test_ks_kernel_matches_brute_force():
    rng = np.random.default_rng(6)
    rows = np.sort(rng.geometric(0.3, size=(50, 25)) + 1, axis=1)  # s_min = 2, many ties
    q = rng.uniform(0.5, 0.8, size=50)
    got = ks_geometric_rows(rows, q, 2)
    k = np.arange(0, rows.max() + 3)
    for r in range(50):
        ecdf = np.searchsorted(rows[r], k, side="right") / rows.shape[1]
        cdf = np.where(k >= 2, 1 - q[r] ** (k - 1), 0.0)
        assert got[r] == pytest.approx(np.abs(ecdf - cdf).max(), abs=1e-14)


def _gof_rejections(r, n, sampler, root, n_resamples=99):
    rej = 0
    for i, rng in enumerate(streams(root, r)):
        res = cs.exponential_gof(sampler(rng, n), n_resamples=n_resamples,
                                 seed=np.random.SeedSequence(root + 1, spawn_key=(i,)))
        rej += res.p_value <= 0.05
    return rej / r


@pytest.mark.parametrize("mean", [1.5, 30.0])
def test_gof_size_fast(mean):
    """Null geometric (n=100; mean 1.5: heavy ties, two-thirds of the sizes are 1): the refitting
    bootstrap holds its 5 % size (a bootstrap without the refit would be conservative,
    Lilliefors); the bounds fail both ways."""
    r = 300
    rate = _gof_rejections(r, 100, lambda g, n: g.geometric(1 / mean, size=n), 10 + int(mean))
    lo, hi = rate_bounds(r)
    assert lo <= rate <= hi, rate


def test_gof_power_fast():
    """Discretised Weibull k=0.7 (heavier tail), n=300: notes measured power 1.00; require >= 0.8
    over 30 replicates (P(<= 24/30 rejections) < 1e-3 if the power is 0.97)."""
    rate = _gof_rejections(30, 300, lambda g, n: discrete_weibull(g, 0.7, 25.0, n), 20)
    assert rate >= 0.8, rate


@pytest.mark.slow
def test_gof_size_and_power_slow():
    r = 1000
    size = _gof_rejections(r, 100, lambda g, n: g.geometric(1 / 30, size=n), 30, n_resamples=199)
    lo, hi = rate_bounds(r)
    assert lo <= size <= hi, size
    power = _gof_rejections(200, 100, lambda g, n: discrete_weibull(g, 0.7, 25.0, n), 40, n_resamples=199)
    # notes: 0.94 at n = 100 (R = 100); 0.85 is ~4 binomial SDs below
    assert power >= 0.85, power
    print(f"GOF size {size:.3f} (R={r}, n=100); power vs Weibull k=0.7 {power:.3f} (R=200, n=100)")


# ================================================================ likelihood ratios

def test_weibull_beta_one_is_the_geometric_law():
    s = np.arange(2, 60)
    p = 0.13
    lam = -1 / np.log(1 - p)
    assert np.allclose(loglik_weibull(s, 2, lam, 1.0), loglik_geometric(s, 2, p), atol=1e-12)


def _zeta_direct(a: float, s_min: int) -> float:
    """Hurwitz zeta by a direct sum to 10^4 plus the Euler-Maclaurin tail (independent of scipy;
    the next Euler-Maclaurin term is ~1e-16 at a >= 1.5)."""
    big_n = 10**4
    k = np.arange(s_min, big_n, dtype=float)
    return k.__pow__(-a).sum() + big_n ** (1 - a) / (a - 1) + 0.5 * big_n ** (-a) + a / 12 * big_n ** (-a - 1)


def test_hand_computed_lr_vs_power_law():
    s = np.array([1, 1, 2, 4])
    # geometric: mean 2, p = 1/2, l = sum log(2^-s) = -8 log 2
    l_exp = -8 * np.log(2)
    # power law: maximise -a sum(log s) - 4 log zeta(a) on a grid, zeta summed directly
    grid = np.linspace(1.5, 3.5, 2001)
    ll = np.array([-a * np.log(s).sum() - 4 * np.log(_zeta_direct(a, 1)) for a in grid])
    a_hat = grid[ll.argmax()]
    res = cs.exponential_vs(s, "power_law")
    assert res.alternative_params["alpha"] == pytest.approx(a_hat, abs=2e-3)  # grid step 1e-3
    assert res.log_likelihood_ratio == pytest.approx(l_exp - ll.max(), abs=1e-6)
    d = -s * np.log(2) - (-a_hat * np.log(s) - np.log(_zeta_direct(a_hat, 1)))
    z = d.sum() / (np.sqrt(4) * d.std())
    assert res.normalized_ratio == pytest.approx(z, rel=1e-3)
    assert res.p_value == pytest.approx(special.erfc(abs(z) / np.sqrt(2)), rel=1e-3)


def test_power_law_round_trip():
    rng = np.random.default_rng(7)
    alpha = 2.2
    s = stats.zipf.rvs(alpha, size=3000, random_state=rng)
    res = cs.exponential_vs(s, "power_law")
    a_hat = res.alternative_params["alpha"]
    # Fisher information per observation: d^2/da^2 log zeta(a, 1), by finite differences
    h = 1e-4
    lz = lambda a: np.log(special.zeta(a, 1))  # noqa: E731
    info = (lz(a_hat + h) - 2 * lz(a_hat) + lz(a_hat - h)) / h**2
    se = 1 / np.sqrt(s.size * info)
    assert abs(a_hat - alpha) < 4 * se
    assert res.favoured() == "power_law"


def test_lognormal_round_trip():
    rng = np.random.default_rng(8)
    mu, sigma = 3.0, 0.8
    s = np.rint(rng.lognormal(mu, sigma, size=3000)).astype(int)  # rounding = cdf differences
    s = s[s >= 1]
    res = cs.exponential_vs(s, "lognormal")
    p = res.alternative_params
    # continuous-lognormal SEs; rounding to integers at mean ~27 adds little information loss
    assert abs(p["mu"] - mu) < 4 * sigma / np.sqrt(s.size)
    assert abs(p["sigma"] - sigma) < 4 * sigma / np.sqrt(2 * s.size)
    assert res.favoured() == "lognormal"


def test_against_powerlaw_package():
    powerlaw = pytest.importorskip("powerlaw")
    rng = np.random.default_rng(9)
    s = rng.geometric(1 / 30, size=500)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = powerlaw.Fit(s, discrete=True, xmin=1, verbose=False)
        for alt in ("power_law", "lognormal"):
            r_pl, p_pl = fit.distribution_compare("exponential", alt, normalized_ratio=True)
            mine = cs.exponential_vs(s, alt)
            # same likelihoods up to powerlaw's own optimiser tolerance
            assert mine.normalized_ratio == pytest.approx(r_pl, rel=2e-3)
        assert fit.power_law.alpha == pytest.approx(cs.exponential_vs(s, "power_law").alternative_params["alpha"],
                                                    abs=1e-3)


def test_vuong_recognises_geometric_and_power_law_data():
    """Notes: geometric data (mean 30) recognised >= 99 % for n >= 30; power-law data (2.2)
    96 % at n = 300. Require all 20 geometric and >= 16/20 power-law samples right."""
    geo = [cs.exponential_vs(g.geometric(1 / 30, size=300), "power_law").favoured() for g in streams(12, 20)]
    assert geo.count("exponential") == 20
    pl = [cs.exponential_vs(stats.zipf.rvs(2.2, size=300, random_state=g), "power_law").favoured()
          for g in streams(13, 20)]
    assert pl.count("power_law") >= 16


def test_nested_stretched_exponential():
    rng = np.random.default_rng(14)
    heavy = discrete_weibull(rng, 0.5, 20.0, 500)
    res = cs.exponential_vs(heavy, "stretched_exponential")
    assert res.nested and res.log_likelihood_ratio < 0 and res.p_value < 1e-6
    assert res.alternative_params["beta"] == pytest.approx(0.5, abs=0.1)  # SE ~0.02 at n = 500
    assert res.favoured() == "stretched_exponential"
    # restricted to beta <= 1: on heavy data the same fit, half the p-value
    res_r = cs.exponential_vs(heavy, "stretched_exponential", stretched_beta="stretched")
    assert res_r.p_value == pytest.approx(res.p_value / 2, rel=1e-3)


def test_nested_size_fast():
    """The nested LR test of geometric data holds ~5 % (chi^2_1 with beta interior)."""
    r = 300
    rej = sum(cs.exponential_vs(g.geometric(1 / 20, size=200), "stretched_exponential").p_value <= 0.05
              for g in streams(15, r))
    lo, hi = rate_bounds(r)
    assert lo <= rej / r <= hi, rej / r


@pytest.mark.slow
def test_nested_and_vuong_size_slow():
    r = 2000
    lo, hi = rate_bounds(r)
    nested = np.mean([cs.exponential_vs(g.geometric(1 / 20, size=200), "stretched_exponential").p_value <= 0.05
                      for g in streams(16, r)])
    restricted = np.mean([cs.exponential_vs(g.geometric(1 / 20, size=200), "stretched_exponential",
                                            stretched_beta="stretched").p_value <= 0.05
                          for g in streams(16, r)])
    print(f"nested size: free beta {nested:.4f}, beta<=1 chi-bar {restricted:.4f} (R={r}, n=200)")
    assert lo <= nested <= hi
    assert lo <= restricted <= hi


# ================================================================ two samples

def test_two_sample_lrt_hand_computed():
    a = np.array([1, 1, 2, 4])      # excess 4, n 4 -> p = 1/2
    b = np.array([1, 3, 3, 5, 8])   # excess 15, n 5 -> p = 1/4
    res = cs.two_sample(a, b, n_resamples=99, seed=0)
    l_sep = 4 * np.log(0.5) + 4 * np.log(0.5) + 5 * np.log(0.25) + 15 * np.log(0.75)
    p0 = 9 / 28
    l_pool = 9 * np.log(p0) + 19 * np.log(1 - p0)
    assert res.statistic == pytest.approx(2 * (l_sep - l_pool), rel=1e-12)
    assert res.p_value == pytest.approx(stats.chi2.sf(2 * (l_sep - l_pool), 1), rel=1e-12)
    assert res.ratio == pytest.approx(2 / 4)


def test_cvm_statistic_matches_scipy_without_ties():
    rng = np.random.default_rng(17)
    a = rng.geometric(1e-7, size=40)
    b = rng.geometric(1e-7, size=55)
    assert np.unique(np.r_[a, b]).size == 95  # no ties at this mean
    res = cs.two_sample(a, b, n_resamples=99, seed=1)
    assert res.shape_statistic == pytest.approx(stats.cramervonmises_2samp(a, b).statistic, rel=1e-10)


def _two_sample_rates(r, n, mean_a, mean_b, root, n_resamples=199):
    lrt = shape = cover = 0
    for i, g in enumerate(streams(root, r)):
        res = cs.two_sample(g.geometric(1 / mean_a, size=n), g.geometric(1 / mean_b, size=n),
                            n_resamples=n_resamples, seed=np.random.SeedSequence(root + 1, spawn_key=(i,)))
        lrt += res.p_value <= 0.05
        shape += res.shape_p_value <= 0.05
        cover += res.ratio_ci[0] <= mean_a / mean_b <= res.ratio_ci[1]
    return lrt / r, shape / r, cover / r


def test_two_sample_size_with_heavy_ties_fast():
    """Mean 1.5 (two-thirds of sizes are 1): notes measured anderson_ksamp at 0.106 here; the
    permutation CvM must hold 5 %; the LRT too; ratio_ci covers ~95 %."""
    r = 400
    lrt, shape, cover = _two_sample_rates(r, 100, 1.5, 1.5, 18)
    lo, hi = rate_bounds(r)
    assert lo <= lrt <= hi, lrt
    assert lo <= shape <= hi, shape
    assert 1 - hi <= cover <= 1 - lo, cover


def test_two_sample_power_fast():
    """+50 % mean (20 vs 30), n = 300: both tests reject nearly always (LRT power ~1)."""
    lrt, shape, _ = _two_sample_rates(20, 300, 20, 30, 19)
    assert lrt >= 0.9 and shape >= 0.8, (lrt, shape)


@pytest.mark.slow
def test_two_sample_size_and_power_slow():
    r = 1000
    lo, hi = rate_bounds(r)
    for mean in (1.5, 2.0, 30.0):
        lrt, shape, cover = _two_sample_rates(r, 100, mean, mean, 20 + int(mean))
        print(f"two-sample null, mean {mean}: LRT {lrt:.3f}, CvM-perm {shape:.3f}, ratio-CI coverage {cover:.3f}")
        assert lo <= lrt <= hi and lo <= shape <= hi and 1 - hi <= cover <= 1 - lo
    lrt, shape, cover = _two_sample_rates(500, 300, 30, 36, 60)
    print(f"two-sample 30 vs 36, n=300: LRT power {lrt:.3f}, CvM power {shape:.3f}, coverage {cover:.3f}")
    # notes (R = 1000): LRT 0.62, CvM 0.52 at n = 300; allow ~4 binomial SDs (0.022 each)
    assert abs(lrt - 0.62) < 0.09 and abs(shape - 0.52) < 0.09


# ================================================================ tail exponent

def test_hill_closed_form_given_t_min():
    x = np.array([0.0, 0.5, 1.0, 2.0, 4.0, 8.0])
    res = cs.tail_exponent(x, t_min=1.0, min_tail=4)
    s = np.log([1.0, 2.0, 4.0, 8.0]).sum()
    assert res.alpha == pytest.approx(1 + 4 / s)
    assert res.n_tail == 4 and res.n == 5  # the zero lapse is not a positive lapse
    assert res.se == pytest.approx((res.alpha - 1) / 2)
    assert res.ci == pytest.approx((1 + stats.chi2.ppf(0.025, 8) / (2 * s), 1 + stats.chi2.ppf(0.975, 8) / (2 * s)))


def test_pareto_round_trip_and_verdicts():
    rng = np.random.default_rng(21)
    for alpha, verdict in ((2.6, "flowing"), (1.6, "clogged")):
        x = 0.5 * (1 + rng.pareto(alpha - 1, size=3000))  # pdf ~ t^-alpha above 0.5
        res = cs.tail_exponent(x, t_min=0.5)
        assert abs(res.alpha - alpha) < 4 * res.se
        assert res.verdict == verdict
        assert (res.p_flowing < 1e-6) == (verdict == "clogged")


def test_t_min_chosen_by_ks_on_a_mixture():
    """Uniform body on (0, 1) and a Pareto tail alpha = 2.5 above t = 1: KS picks t_min ~ 1."""
    rng = np.random.default_rng(22)
    x = np.r_[rng.uniform(0, 1, 1500), 1 + rng.pareto(1.5, size=1500)]
    res = cs.tail_exponent(x)
    assert res.t_min_chosen and 0.8 <= res.t_min <= 1.5
    assert abs(res.alpha - 2.5) < 4 * res.se + 0.05  # + 0.05: t_min estimation error
    # KS of the chosen tail matches scipy's one-sample KS against the fitted Pareto law
    tail = np.sort(x[x >= res.t_min])
    d = stats.kstest(tail, lambda t: 1 - (t / res.t_min) ** (1 - res.alpha)).statistic
    assert res.ks == pytest.approx(d, rel=1e-9)


def test_tail_ci_coverage_and_p_flowing_size():
    """Exact chi^2 CI (given t_min) covers 95 %; at alpha = 2, p_flowing <= 0.05 in 5 %."""
    r = 1000
    cover = rej = 0
    for g in streams(23, r):
        x = 1 + g.pareto(1.0, size=50)  # alpha = 2 exactly: the clogging boundary
        res = cs.tail_exponent(x, t_min=1.0)
        cover += res.ci[0] <= 2.0 <= res.ci[1]
        rej += res.p_flowing <= 0.05
    lo, hi = rate_bounds(r)
    assert 1 - hi <= cover / r <= 1 - lo
    assert lo <= rej / r <= hi


def test_tail_bootstrap_ci():
    rng = np.random.default_rng(24)
    x = 1 + rng.pareto(1.5, size=400)
    res = cs.tail_exponent(x, n_bootstrap=100, seed=1)
    lo, hi = res.ci_bootstrap
    assert lo < res.alpha < hi
    # bootstrap width ~ the exact conditional width, within a factor 2 (t_min re-chosen adds spread)
    assert 0.5 < (hi - lo) / (res.ci[1] - res.ci[0]) < 2.5


def test_tail_scan_picks_exact_candidates():
    x = np.sort(np.array([1.0, 2.0, 2.0, 3.0, 5.0, 9.0]))
    v, c = np.unique(x, return_counts=True)
    N, W = tail_suffix_sums(np.log(v), c.astype(np.int64))
    cand = tail_candidates(c.astype(np.int64), N, 3, 0, 0)
    assert cand.tolist() == [0, 1, 2]  # distinct values leaving >= 3 in the tail
    alphas, _ = tail_scan_block(np.log(v), N, W, cand, np.inf, False)
    assert alphas[1] == pytest.approx(1 + 5 / np.log(x[1:] / 2.0).sum())


# ================================================================ validation

@pytest.mark.parametrize("call, match", [
    (lambda: cs.exponential_gof([]), "at least 1"),
    (lambda: cs.exponential_gof([1]), "at least 2 values >= s_min"),
    (lambda: cs.exponential_gof([1, -2, 3]), ">= 0"),
    (lambda: cs.exponential_gof([1, np.nan]), "finite"),
    (lambda: cs.exponential_gof([1.5, 2]), "integer-valued"),
    (lambda: cs.exponential_gof([1, 2], s_min=-1), "s_min"),
    (lambda: cs.exponential_gof([1, 2], n_resamples=-1), "n_resamples"),
    (lambda: cs.exponential_gof([1, 2], confidence_level=1.0), "confidence_level"),
    (lambda: cs.exponential_gof([1, 2], seed=-3), "seed"),
    (lambda: cs.exponential_vs([1, 2, 3], "gamma"), "alternative"),
    (lambda: cs.exponential_vs([2, 2, 2], "lognormal"), "2 distinct"),
    (lambda: cs.exponential_vs([0, 1, 2], "power_law", s_min=0), "s_min must be >= 1"),
    (lambda: cs.two_sample([1, 2], [1]), "b needs at least 2"),
    (lambda: cs.two_sample([1, 2], [1, 2], n_resamples=0), "n_resamples"),
    (lambda: cs.tail_exponent([1.0, 2.0], t_min=0), "t_min"),
    (lambda: cs.tail_exponent([1.0, 2.0, 3.0], t_min=1.0), "min_tail"),
    (lambda: cs.tail_exponent([-1.0, 2.0]), ">= 0"),
])
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_result_objects_are_frozen():
    fit = cs.exponential_gof([1, 2, 3, 1], n_resamples=9, seed=0)
    with pytest.raises(Exception):
        fit.p = 0.5  # type: ignore[misc]


# ================================================================ equivalence, serial correlation

def test_agrees_within():
    rng = np.random.default_rng(30)
    res = cs.two_sample(rng.geometric(1 / 10, 3000), rng.geometric(1 / 10, 3000), n_resamples=9, seed=0,
                        confidence_level=0.90)
    assert res.agrees_within(1.25)  # CI half-width ~ 4 % at n = 3000
    assert not res.agrees_within(1.0001)
    with pytest.raises(ValueError, match="margin"):
        res.agrees_within(0.8)


def test_serial_correlation_size_and_detection():
    r = 300
    rej = sum(cs.serial_correlation(g.geometric(0.1, size=100), n_resamples=199, seed=i).p_value <= 0.05
              for i, g in enumerate(streams(31, r)))
    lo, hi = rate_bounds(r)
    assert lo <= rej / r <= hi, rej / r
    # AR(1)-like dependence: the next size is the previous plus a fresh geometric half the time
    rng = np.random.default_rng(32)
    s = [1]
    for _ in range(299):
        s.append(int(rng.geometric(0.2)) + (s[-1] if rng.random() < 0.5 else 0))
    res = cs.serial_correlation(np.minimum(s, 200), seed=0)
    assert res.rho > 0.2 and res.p_value < 0.01


# ================================================================ power-law GOF of the lapse tail

def test_pareto_gof_size_fast():
    """Pareto data with t_min given: the refitting bootstrap p-value rejects ~5 %."""
    r = 200
    rej = sum(cs.tail_exponent(1 + g.pareto(1.5, size=200), t_min=1.0, n_gof=99, seed=i).gof_p_value <= 0.05
              for i, g in enumerate(streams(40, r)))
    lo, hi = rate_bounds(r)
    assert lo <= rej / r <= hi, rej / r


def test_pareto_gof_rejects_exponential_lapses():
    """Exponential lapses (Poisson exits, no clogging) are no power law above t_min = 0.1."""
    rng = np.random.default_rng(41)
    res = cs.tail_exponent(rng.exponential(1.0, size=500), t_min=0.1, n_gof=99, seed=0)
    assert res.gof_p_value <= 0.02
    assert np.isnan(cs.tail_exponent(rng.exponential(1.0, size=50), t_min=0.1).gof_p_value)


@pytest.mark.slow
def test_pareto_gof_size_with_chosen_t_min_slow():
    """Uniform body + Pareto tail, t_min re-chosen in every replicate (Clauset Sec. 4.1)."""
    r = 200
    rej = 0
    for i, g in enumerate(streams(42, r)):
        x = np.r_[g.uniform(0, 1, 150), 1 + g.pareto(1.5, size=150)]
        rej += cs.tail_exponent(x, n_gof=99, seed=i).gof_p_value <= 0.05
    print(f"power-law GOF size, t_min chosen: {rej / r:.3f} (R={r}, n=300)")
    lo, hi = rate_bounds(r)
    assert lo <= rej / r <= hi


# ================================================================ counts route of long records

def test_counts_route_ks_equals_the_sorted_kernel():
    """The geometric KS distance from counts equals the sorted-sample kernel's (both the supremum
    over the integers) on random samples with ties, any s_min."""
    from comparison.stats.inference import _ks_geometric_counts

    rng = np.random.default_rng(50)
    for _ in range(100):
        n, p, s_min = int(rng.integers(2, 300)), rng.uniform(0.02, 0.9), int(rng.integers(0, 3))
        s = rng.geometric(p, n) + s_min - 1
        q = 1 - 1 / (s.mean() - s_min + 1)
        a = ks_geometric_rows(np.sort(s)[None, :].astype(np.int64), np.array([q]), s_min)[0]
        assert _ks_geometric_counts(np.bincount(s - s_min), s_min)[0] == pytest.approx(a, abs=1e-12)


def test_counts_route_size_and_same_fits():
    """At >= COUNTS_ROUTE_MIN sizes the bootstrap draws counts (a binomial chain): its rejection
    rate under the null is 5 % within 3 binomial SDs; the likelihood ratios on distinct sizes with
    weights equal those on the expanded sample."""
    from comparison.stats import inference as inf

    r = 200
    n = inf.COUNTS_ROUTE_MIN
    rej = sum(cs.exponential_gof(g.geometric(0.1, n), n_resamples=199, seed=i).p_value <= 0.05
              for i, g in enumerate(streams(51, r)))
    lo, hi = rate_bounds(r)
    assert lo <= rej / r <= hi, rej / r
    s = np.random.default_rng(52).geometric(0.08, n + 5)
    for alt in cs.ALTERNATIVES:
        big = cs.exponential_vs(s, alt)
        small = cs.exponential_vs(s[: n - 1], alt)  # below the threshold: the per-value route
        ref = cs.exponential_vs(np.r_[s[: n - 1], s[n - 1:]], alt)
        assert big.log_likelihood_ratio == pytest.approx(ref.log_likelihood_ratio, rel=1e-9)
        assert small.n == n - 1
        for k, v in big.alternative_params.items():
            assert v == pytest.approx(ref.alternative_params[k], rel=1e-5)
