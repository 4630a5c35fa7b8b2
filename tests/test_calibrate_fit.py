"""fit_p: binomial ML of the paper's p(rho, r); round trips against known parameters, hard cases."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import PFit, fit_p, p_model
from comparison.calibrate.fit import _loglik, _loglik_numpy, prepare
from comparison.calibrate.synthetic import binomial_transitions
from continuum.shell_model import p_unobstructed

TRUE = {"beta": 3.0, "gamma": 0.4, "epsilon": 0.01}


@pytest.fixture(scope="module")
def synthetic():
    # integer counts (a particle model): few distinct (density, r) groups, exact aggregation
    return binomial_transitions(40_000, **TRUE, r0=3.0, n_shells=10, rho_range=(0.8, 1.0), seed=3, n_runs=8)


@pytest.fixture(scope="module")
def fitted(synthetic):
    return fit_p(synthetic, dr=1.0, rho_max=1.0, n_bootstrap=20, seed=1)


def test_p_model_equals_shell_model_p():
    rho = np.linspace(0.0, 1.2, 61)
    r = np.array([2.0, 2.5, 3.0, 5.0, 40.0])
    a = p_model(rho[:, None], r[None, :], **TRUE)
    b = p_unobstructed(rho[:, None], r[None, :], **TRUE)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_compiled_likelihood_matches_numpy(synthetic):
    d = prepare(synthetic, dr=1.0, rho_max=1.0)
    for th in ([1.0, -4.0, -1.0], [0.1, 0.0, 2.0], [-2.0, -15.0, -15.0]):
        ll, g = _loglik(np.array(th), d)
        ll0, g0 = _loglik_numpy(np.array(th), d)
        assert ll == pytest.approx(ll0, rel=1e-12)
        np.testing.assert_allclose(g, g0, rtol=1e-9, atol=1e-9 * np.abs(g0).max())


def test_gradient_is_the_derivative(synthetic):
    d = prepare(synthetic, dr=1.0, rho_max=1.0)
    th = np.array([1.0, -4.0, -1.0])
    _, g = _loglik(th, d)
    for i in range(3):
        h = np.zeros(3)
        h[i] = 1e-6
        fd = (_loglik(th + h, d)[0] - _loglik(th - h, d)[0]) / 2e-6
        assert fd == pytest.approx(g[i], rel=1e-5, abs=1e-3)


def test_round_trip_synthetic(fitted):
    f = fitted
    assert isinstance(f, PFit)
    for name, v in TRUE.items():
        lo, hi = f.ci[name]
        assert f.identified[name]
        assert lo < v < hi, (name, f.ci[name])
        # the estimate lies inside its own interval, and the Wald SE is of the interval's size
        assert lo < f.mle[name] < hi
        assert 0.25 < (hi - lo) / (2 * 1.96 * f.se[name]) < 4
    assert f.beta == f.mle["beta"] and f.aggregation == "exact"
    # binomial data: Pearson chi2/df near 1 (sd of chi2/df ~ sqrt(2/df))
    assert abs(f.dispersion - 1.0) < 0.1
    assert f.convergence["n_agree"] >= 2 and f.convergence["grad_norm"] < 1e-6
    assert f.n_obs == 40_000 and f.n_moved == int(f.n_moved)
    # bootstrap over the 8 runs: an interval around the estimate
    assert f.bootstrap["cluster"] == "run" and f.bootstrap["n_clusters"] == 8
    for name in TRUE:
        lo, hi = f.ci_bootstrap[name]
        assert lo <= f.mle[name] <= hi


def test_log_likelihood_includes_binomial_constant(synthetic, fitted):
    from scipy import stats
    p = p_model(synthetic["density"], synthetic["r"], **fitted.mle)
    ll = stats.binom.logpmf(synthetic["moved"], synthetic["n"], p).sum()
    assert fitted.log_likelihood == pytest.approx(ll, rel=1e-9)


def test_to_dict_is_json(fitted):
    import json
    d = json.loads(json.dumps(fitted.to_dict()))
    assert set(d["ci"]) == {"beta", "gamma", "epsilon"} and d["n_obs"] == fitted.n_obs


def test_binned_aggregation_agrees_with_exact():
    df = binomial_transitions(30_000, **TRUE, r0=3.0, n_shells=5, rho_range=(0.5, 1.0), seed=4,
                              integer_counts=False)
    ex = fit_p(df, dr=1.0, rho_max=1.0, profile=False, max_groups=10**7)
    bi = fit_p(df, dr=1.0, rho_max=1.0, profile=False, max_groups=1000)
    assert ex.aggregation == "exact" and bi.aggregation == "binned" and bi.n_groups < ex.n_groups / 5
    for name in TRUE:
        assert abs(bi.mle[name] - ex.mle[name]) < 0.1 * ex.se[name]


def test_units_scale_out():
    # the same data in metres (dr = 0.4 m, rho_max = 1/dr^2): the same dimensionless fit
    df = binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=6, rho_range=(0.5, 1.0), seed=5)
    a = fit_p(df, dr=1.0, rho_max=1.0, profile=False)
    dm = df.assign(r=df["r"] * 0.4, density=df["density"] / 0.16)
    b = fit_p(dm, dr=0.4, rho_max=1 / 0.16, profile=False)
    for name in TRUE:
        assert b.mle[name] == pytest.approx(a.mle[name], rel=1e-6)


def test_single_shell_gamma_epsilon_unidentified():
    # one radius: only eps (gamma - dr/r) is seen, so gamma and eps trade off along a ridge
    df = binomial_transitions(20_000, **TRUE, r0=4.0, n_shells=1, rho_range=(0.6, 1.0), seed=6)
    f = fit_p(df, dr=1.0, rho_max=1.0)
    assert f.identified["beta"] and f.beta is not None
    assert not f.identified["gamma"] and f.gamma is None
    assert "unidentified" in f.describe("gamma") or "not pinned" in f.describe("gamma")
    # the identified combination eps (gamma - dr/r) is still recovered
    c_hat = f.mle["epsilon"] * (f.mle["gamma"] - 1 / 4.0)
    assert c_hat == pytest.approx(0.01 * (0.4 - 0.25), rel=0.3)


def test_low_density_only_leaves_gamma_unidentified():
    # statistics notes §3: gamma and eps are seen only near rho_max
    df = binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=10, rho_range=(0.3, 0.8), seed=7)
    f = fit_p(df, dr=1.0, rho_max=1.0)
    assert f.identified["beta"] and abs(f.beta - 3) < 0.2
    assert not f.identified["gamma"]


def _base():
    return pd.DataFrame({"t": [0.0, 1.0, 2.0], "shell": [1, 2, 3], "r": [3.0, 4.0, 5.0], "n": [5, 6, 7],
                         "moved": [1, 3, 7], "density": [0.9, 0.8, 0.3]})


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.iloc[0:0], "empty"),
    (lambda d: d.assign(moved=[6, 3, 7]), "moved outside"),
    (lambda d: d.assign(moved=[-1, 3, 7]), "moved outside"),
    (lambda d: d.assign(density=[0.0, 0.8, 0.3]), "density <= 0"),
    (lambda d: d.assign(moved=d["n"]), "every particle moved"),
    (lambda d: d.assign(moved=0), "no particle moved"),
    (lambda d: d.drop(columns="density"), "missing columns"),
    (lambda d: d.assign(n=[0, 0, 0], moved=[0, 0, 0]), "no rows with n >= 1"),
    (lambda d: d.assign(r=[np.nan, 4.0, 5.0]), "non-finite"),
    (lambda d: d.assign(n=[5.5, 6, 7]), "integers"),
])
def test_degenerate_tables_raise_clear_errors(mutate, match):
    with pytest.raises(ValueError, match=match):
        fit_p(mutate(_base()), dr=1.0, rho_max=1.0)


@pytest.mark.parametrize("kw, match", [
    (dict(dr=0.0, rho_max=1.0), "dr"), (dict(dr=1.0, rho_max=-1.0), "rho_max"),
    (dict(dr=1.0, rho_max=float("nan")), "rho_max"),
    (dict(dr=1.0, rho_max=1.0, observation="x"), "observation"),
    (dict(dr=1.0, rho_max=1.0, n_bootstrap=-1), "n_bootstrap"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        fit_p(_base(), **kw)


def test_rows_with_n_zero_and_exit_cell_are_dropped_and_counted():
    df = binomial_transitions(5_000, **TRUE, r0=3.0, n_shells=5, rho_range=(0.5, 1.0), seed=8)
    extra = pd.DataFrame({"run": 0, "t": [0.0, 0.0], "shell": [0, 2], "r": [3.0, 4.0], "n": [4, 0],
                          "moved": [4, 0], "density": [0.5, 0.0], "area": [1.0, 1.0]})
    f = fit_p(pd.concat([df, extra]), dr=1.0, rho_max=1.0, profile=False)
    g = fit_p(df, dr=1.0, rho_max=1.0, profile=False)
    assert f.n_dropped["n_zero"] == 1 and f.n_dropped["exit_cell"] == 1
    assert f.mle == g.mle


def test_density_above_rho_max_clipped_or_refused():
    df = binomial_transitions(5_000, **TRUE, r0=3.0, n_shells=5, rho_range=(0.5, 1.0), seed=9)
    over = df.assign(density=np.where(df.index < 10, 1.2, df["density"]))
    with pytest.raises(ValueError, match="density > rho_max"):
        fit_p(over, dr=1.0, rho_max=1.0, above_rho_max="error")
    f = fit_p(over, dr=1.0, rho_max=1.0, profile=False)
    assert f.n_dropped["above_rho_max"] == 10 and all(math.isfinite(v) for v in f.mle.values())


def test_nearly_all_moving_gives_finite_boundary_not_nan():
    # p ~ 1 almost everywhere (low densities, one non-move): finite estimates, flagged unidentified
    df = binomial_transitions(2_000, **TRUE, r0=3.0, n_shells=5, rho_range=(0.01, 0.05), seed=10)
    df.loc[0, "moved"] = df.loc[0, "n"] - 1 if df.loc[0, "n"] > 0 else 0
    f = fit_p(df, dr=1.0, rho_max=1.0)
    assert all(math.isfinite(v) for v in f.mle.values()) and math.isfinite(f.log_likelihood)
    assert not all(f.identified.values())


def test_gap_observation_model_round_trip():
    # moves drawn with P = p * (1 - rho_inner/rho_max): the gap model recovers p, direct does not
    rng = np.random.default_rng(11)
    df = binomial_transitions(25_000, **TRUE, r0=3.0, n_shells=10, rho_range=(0.5, 1.0), seed=11)
    rho_in = rng.uniform(0.0, 0.9, len(df))
    area_in = np.pi * np.maximum(df["r"] - 1.0, 1.0)
    n_in = np.round(rho_in * area_in)
    rho_in = n_in / area_in
    # eq. min: P = p q_inner min(1, rho_max A_inner / n)
    P = p_model(df["density"], df["r"], **TRUE) * (1 - rho_in) * np.minimum(1.0, area_in / df["n"])
    df = df.assign(moved=rng.binomial(df["n"], P), density_inner=rho_in, n_inner=n_in.astype(int),
                   area_inner=area_in)
    g = fit_p(df, dr=1.0, rho_max=1.0, observation="gap")
    d = fit_p(df, dr=1.0, rho_max=1.0, observation="direct", profile=False)
    assert g.identified["beta"]
    for name, v in TRUE.items():
        lo, hi = g.ci[name]
        assert (lo is None or lo < v) and (hi is None or v < hi), (name, g.ci[name])
    assert abs(d.mle["beta"] - 3.0) > 3 * g.se["beta"]


def test_shell_model_round_trip():
    from continuum import shell_model as sm

    res = sm.run(r0_over_dr=3.0, steps=1500, seed=12, record_transitions=True, n_shells=12, initial="jammed",
                 burn_in=100)
    tr = res.transitions_frame()
    f = fit_p(tr, dr=1.0, rho_max=1.0)
    for name, v in TRUE.items():
        assert f.ci[name] is not None
        lo, hi = f.ci[name]
        assert (lo is None or lo < v) and (hi is None or v < hi), (name, f.ci[name])
    assert f.identified["beta"]
    assert 0.8 < f.dispersion < 1.25


def test_note_when_gamma_sits_at_its_bound():
    # replicate 5 of the slow coverage test: gamma-hat lands on dr/r_min = 1/3 and the eps interval
    # misses the truth; the result must say that its intervals are conditional on the bound
    from continuum import shell_model as sm

    res = sm.run(r0_over_dr=3.0, steps=2000, seed=2005, record_transitions=True, n_shells=12, initial="jammed",
                 burn_in=100)
    f = fit_p(res.transitions_frame(), dr=1.0, rho_max=1.0, profile=False)
    assert f.mle["gamma"] < 1 / 3 * 1.1
    assert f.notes and "gamma" in f.notes[0] and "bootstrap" in f.notes[0]
