"""comparison.calibrate.laws: the escape laws behind one interface, model selection, Markov test."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import special, stats

from comparison.calibrate import fit_p
from comparison.calibrate import laws as L
from comparison.calibrate.synthetic import binomial_transitions

TRUE = {"beta": 3.0, "gamma": 0.4, "epsilon": 0.01}


@pytest.fixture(scope="module")
def paper_rows():
    # the paper's law, integer counts, 8 runs (folds = runs)
    return binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=10, rho_range=(0.3, 1.0), seed=3, n_runs=8)


def _logistic_rows(n_rows, *, a, c, beta, a_jam, seed, n_runs=1, gap=False):
    """Rows drawn from the logistic law (optionally through a gap factor s in (0.3, 1))."""
    df = binomial_transitions(n_rows, **TRUE, r0=3.0, n_shells=8, rho_range=(0.3, 1.0), seed=seed, n_runs=n_runs)
    rng = np.random.default_rng(seed + 100)
    fill = df["density"].to_numpy()
    r = df["r"].to_numpy()
    with np.errstate(divide="ignore"):
        lu = np.log(np.maximum(1 - fill, 0)) - np.log(fill)
    eta = np.where(fill >= 1, a_jam + c * np.log(r), a + c * np.log(r) + beta * lu)
    P = special.expit(eta)
    if gap:
        # receiving shell density -> q_inner = 1 - rho_inner; area_inner large enough that m = 1
        rho_in = rng.choice(np.linspace(0.0, 0.7, 8), len(df))
        df["density_inner"] = rho_in
        df["area_inner"] = 1e6
        P = P * (1 - rho_in)
    df["moved"] = rng.binomial(df["n"].to_numpy(), P)
    return df


def test_paper_law_wraps_fit_p(paper_rows):
    lf = L.fit_law("paper", paper_rows, dr=1.0, rho_max=1.0, observation="direct")
    pf = fit_p(paper_rows, dr=1.0, rho_max=1.0, observation="direct")
    assert lf.law == "paper" and lf.n_params == 3 and lf.detail is not None
    for k in TRUE:
        assert lf.parameters[k] == pytest.approx(pf.mle[k], rel=1e-9)
    assert lf.loglik == pytest.approx(pf.log_likelihood, rel=1e-12)
    assert lf.aic == pytest.approx(6 - 2 * pf.log_likelihood)
    # p and P per row, and the held-out likelihood of the same rows = the fitted one
    assert np.allclose(lf.p(paper_rows["density"], paper_rows["r"]),
                       L.LAWS["paper"].p_of(lf, paper_rows["density"].to_numpy(), paper_rows["r"].to_numpy()))
    assert lf.loglik_rows(paper_rows, dr=1.0, rho_max=1.0) == pytest.approx(lf.loglik, rel=1e-9)
    json.dumps(lf.to_dict())


def test_compiled_eta_likelihood_matches_numpy(paper_rows):
    from comparison.calibrate.fit import prepare

    df = _logistic_rows(5000, a=0.5, c=0.7, beta=2.0, a_jam=-3.0, seed=21, gap=True)
    for obs, data in (("direct", paper_rows), ("gap", df)):
        d = prepare(data, dr=1.0, rho_max=1.0, observation=obs)
        eta = np.random.default_rng(1).normal(0.0, 4.0, d.K.size)
        ll, dl = L._ll_eta(eta, d, d.K, d.N)
        ll0, dl0 = L._ll_eta_numpy(eta, d, d.K, d.N)
        assert ll == pytest.approx(ll0, rel=1e-12)
        np.testing.assert_allclose(dl, dl0, rtol=1e-10, atol=1e-10 * np.abs(dl0).max())


def test_logistic_round_trip_and_gradient_under_gap():
    truth = {"a": 0.5, "c": 0.7, "beta": 2.0, "a_jam": -3.0}
    df = _logistic_rows(20_000, **truth, seed=11, gap=True)
    lf = L.fit_law("logistic", df, dr=1.0, rho_max=1.0, observation="gap")
    assert set(lf.parameters) == set(truth)
    for k, v in truth.items():
        lo, hi = lf.ci[k]
        assert lf.identified[k], (k, lf.ci[k])
        assert lo < v < hi, (k, lf.ci[k], lf.parameters[k])
    # the analytic gradient of the grouped likelihood is its derivative
    from comparison.calibrate.fit import prepare

    d = prepare(df, dr=1.0, rho_max=1.0, observation="gap")
    law = L.LAWS["logistic"]
    fg, scale = law._objective(d, d.K, d.N)
    th = np.array([0.3, 0.9, 1.5, -2.0])
    _, g = fg(th)
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-6
        fd = (fg(th + h)[0] - fg(th - h)[0]) / 2e-6
        assert fd == pytest.approx(g[i], rel=1e-5, abs=1e-9)


def test_paper_form_lrt_nested_in_logistic():
    # eps = 0 paper law = logistic with a = 0, c = 1: the LR test of the paper's form must not reject
    # data drawn from it (chi2_2), and must reject data with a != 0
    null = _logistic_rows(30_000, a=0.0, c=1.0, beta=2.5, a_jam=-4.0, seed=12)
    alt = _logistic_rows(30_000, a=-0.6, c=1.0, beta=2.5, a_jam=-4.0, seed=13)
    t0 = L.fit_law("logistic", null, dr=1.0, rho_max=1.0, observation="direct").tests["paper_form_lrt"]
    t1 = L.fit_law("logistic", alt, dr=1.0, rho_max=1.0, observation="direct").tests["paper_form_lrt"]
    assert t0["df"] == 2 and t0["p_value"] > 0.001
    assert t1["p_value"] < 1e-6
    # under H0 the logistic's (a, c) = (0, 1) fit is the paper's law with eps -> 0: same beta
    pf = fit_p(null[null["density"] < 1.0], dr=1.0, rho_max=1.0, observation="direct", profile=False)
    assert t0["beta_H0"] == pytest.approx(pf.mle["beta"], rel=0.02)


def test_table_is_monotone_and_isotonic_under_direct(paper_rows):
    lf = L.fit_law("table", paper_rows, dr=1.0, rho_max=1.0, observation="direct")
    sp = lf.spec
    for vals in sp["values"]:
        v = np.asarray(vals)
        assert np.all(np.diff(v) <= 1e-12), v  # non-increasing in density (jam cell last)
    # direct: a block's value is its K/N (weighted isotonic regression), and p lies in every interval
    for k, v in lf.parameters.items():
        lo, hi = lf.ci[k]
        assert (lo is None or lo <= v + 1e-12) and v <= hi + 1e-12
    # the table's cells track the true law (the paper's p averaged over each cell)
    fill = paper_rows["density"].to_numpy()
    r = paper_rows["r"].to_numpy()
    P = lf.p(fill, r)
    true = L.fit_law("paper", paper_rows, dr=1.0, rho_max=1.0, observation="direct").p(fill, r)
    assert np.average(np.abs(P - true), weights=paper_rows["n"]) < 0.05
    assert lf.n_params == sp["n_blocks"] <= len(lf.parameters)


def test_table_gap_constrained_mle_is_block_root():
    # one block under gap: the value solves sum K/p = sum (N-K) s/(1-p s)
    K = np.array([3.0, 5.0, 0.0])
    N = np.array([10.0, 8.0, 4.0])
    s = np.array([0.5, 0.9, 0.7])
    p = L._block_mle(K, N, s)
    assert K.sum() / p == pytest.approx(np.sum((N - K) * s / (1 - p * s)), rel=1e-9)
    # PAVA pools violators: increasing raw values become one block with the pooled MLE
    cells = [(np.array([2.0]), np.array([10.0]), np.array([1.0])), (np.array([6.0]), np.array([10.0]), np.array([1.0]))]
    val, bid, _ = L._pava_decreasing(cells)
    assert val[0] == val[1] == pytest.approx(0.4) and bid[0] == bid[1]


def test_select_law_uses_runs_as_folds_and_prefers_the_true_law(paper_rows):
    sel = L.select_law(paper_rows, dr=1.0, rho_max=1.0, observation="direct", n_folds=4)
    assert sel.folds["kind"] == "run" and sel.folds["n_folds"] == 4
    assert set(sel.laws) == set(L.LAW_NAMES)
    for name, v in sel.laws.items():
        lo, hi = v["heldout_ci"]
        assert lo < v["heldout_loglik_per_row"] < hi
        assert v["aic"] == pytest.approx(sel.fits[name].aic)
    # the data's own law is best held out (the table is a coarse approximation of it)
    h = {n: v["heldout_loglik_per_row"] for n, v in sel.laws.items()}
    assert h["paper"] > h["table"]
    assert sel.law in (None, *L.LAW_NAMES) and sel.used in L.LAW_NAMES
    if sel.law is not None:
        assert sel.fits[sel.law].all_identified
    json.dumps(sel.to_dict())


def test_select_law_says_when_no_law_is_identified():
    # one shell, a narrow density range: no law pins all its parameters down
    df = binomial_transitions(3000, **TRUE, r0=4.0, n_shells=1, rho_range=(0.97, 1.0), seed=6)
    sel = L.select_law(df, dr=1.0, rho_max=1.0, observation="direct", laws=("paper",), n_folds=3)
    assert sel.folds["kind"] == "time_block"
    assert sel.law is None and "no law has all its parameters identified" in sel.reason
    assert sel.used == "paper"


def test_paper_corner_in_words():
    # everyone moves unless the receiving shell is full: under gap, p = 1 explains the moves
    rng = np.random.default_rng(5)
    df = binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=6, rho_range=(0.3, 1.0), seed=5)
    rho_in = rng.uniform(0.0, 0.9, len(df))
    df["density_inner"] = rho_in
    df["area_inner"] = 1e6
    df["moved"] = rng.binomial(df["n"].to_numpy(), 1 - rho_in)
    lf = L.fit_law("paper", df, dr=1.0, rho_max=1.0, observation="gap")
    assert lf.corner is not None and "p ≡ 1" in lf.corner
    # the moves are exactly what p = 1 allows: at the bound, but the observation model is not rejected
    b = lf.bound
    assert b["saturated_share"] > 0.99 and b["ratio_to_bound"] == pytest.approx(1.0, abs=0.03)
    assert not b["rejected"] and not lf.all_identified


def _beyond_the_bound(seed=5, boost=3.0):
    """Rows whose moves exceed eq. min's free fraction (a silo's: P = min(1, boost (1 - rho_inner)))."""
    rng = np.random.default_rng(seed)
    df = binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=6, rho_range=(0.3, 1.0), seed=seed)
    rho_in = rng.uniform(0.7, 0.98, len(df))
    df["density_inner"] = rho_in
    df["area_inner"] = 1e6
    df["moved"] = rng.binomial(df["n"].to_numpy(), np.minimum(1.0, boost * (1 - rho_in)))
    return df


def test_a_law_at_the_bound_p_one_is_not_identified_and_rejects_the_observation_model():
    # issue 23: the data need p > 1 under gap; every law sits at p = 1 and the table used to count its
    # cells at 1 as identified (closed side), so it was "selected" and the report said "Calibrated"
    df = _beyond_the_bound()
    tab = L.fit_law("table", df, dr=1.0, rho_max=1.0, observation="gap")
    at_one = [k for k, v in tab.parameters.items() if v >= 1 - 1e-6]
    assert at_one and not any(tab.identified[k] for k in at_one)
    b = tab.bound
    assert b["rejected"] and b["ratio_ci"][0] > 1.5 and "rejected" in b["text"]
    assert L.fit_law("paper", df, dr=1.0, rho_max=1.0, observation="gap").bound["rejected"]
    sel = L.select_law(df, dr=1.0, rho_max=1.0, observation="gap", n_folds=3)
    assert sel.law is None or not sel.fits[sel.law].bound.get("rejected")


def test_markov_test_calibrated_and_powerful():
    # exit activity as a coin per interval; rows whose previous interval had an exit move with odds x effect
    rng = np.random.default_rng(7)
    T, shells, n = 3000, 4, 10
    exit_active = rng.random(T) < 0.5
    t = np.repeat(np.arange(T, dtype=float), shells)
    j = np.tile(np.arange(1, shells + 1), T)
    fill = rng.choice(np.linspace(0.3, 0.95, 12), t.size)
    p = L.LAWS["paper"].p_of(_paper_fit(), fill, 2.0 + j)
    lagged = np.concatenate([[False], exit_active[:-1]])[t.astype(int)]
    ex = pd.DataFrame({"t": np.arange(T, dtype=float), "shell": 0, "r": 1.0, "n": 3, "moved": 2 * exit_active,
                       "density": 0.5})
    rows = []
    for effect in (1.0, 2.0):
        odds = p / (1 - p) * np.where(lagged, effect, 1.0)
        moved = np.random.default_rng(int(10 * effect)).binomial(n, odds / (1 + odds))
        sh = pd.DataFrame({"t": t, "shell": j, "r": 2.0 + j, "n": n, "moved": moved, "density": fill})
        rows.append(pd.concat([ex, sh], ignore_index=True))
    m0 = L.markov_test(rows[0], dr=1.0, rho_max=1.0, observation="direct", law="paper")
    m1 = L.markov_test(rows[1], dr=1.0, rho_max=1.0, observation="direct", law="paper")
    assert m0.df == 1 and m0.p_value > 0.001 and 0.8 < m0.odds_ratio < 1.25
    assert m1.p_value < 1e-6
    lo, hi = m1.odds_ratio_ci
    se = (math.log(hi) - math.log(lo)) / (2 * 1.96)
    assert abs(math.log(m1.odds_ratio) - math.log(2.0)) < 3 * se  # within 3 standard errors of the truth
    assert m1.n_rows == shells * (T - 1)  # the first interval has no previous one
    json.dumps(m1.to_dict())
    # a constant indicator is not testable, and says so
    const = rows[0].assign(moved=np.where(rows[0]["shell"] == 0, 1, rows[0]["moved"]))
    mc = L.markov_test(const, dr=1.0, rho_max=1.0, observation="direct", law="logistic")
    assert math.isnan(mc.p_value) and "not testable" in mc.note


def _paper_fit():
    return L.LawFit(law="paper", observation="direct", parameters=dict(TRUE), ci={}, identified={}, loglik=0.0,
                    n_rows=0, n_params=3, aic=0.0)


def test_lagged_indicator_inner_and_exit():
    tr = pd.DataFrame({"t": [0, 0, 0, 1, 1, 1], "shell": [0, 1, 2, 0, 1, 2], "moved": [1, 0, 2, 0, 1, 1],
                       "n": [2, 2, 2, 2, 2, 2]})
    z = L.lagged_indicator(tr, "exit")
    assert np.isnan(z[:3]).all() and list(z[3:]) == [1.0, 1.0, 1.0]
    zi = L.lagged_indicator(tr, "inner")
    assert math.isnan(zi[3]) and list(zi[4:]) == [1.0, 0.0]  # shell 1 after exit moved; shell 2 after shell 1 did not
    with pytest.raises(ValueError, match="lag"):
        L.lagged_indicator(tr, "nope")


def test_p_table_of_a_law_matches_its_p():
    lf = L.LawFit(law="logistic", observation="direct", parameters={"a": 0.2, "c": 0.8, "beta": 2.0, "a_jam": -3.0},
                  ci={}, identified={}, loglik=0.0, n_rows=0, n_params=4, aic=0.0)
    rr = np.array([2.0, 3.0, 7.5])
    pt = lf.p_table(None, rr)
    # below the last two grid intervals (the logistic's jam term a_jam is a separate value at rho_max,
    # so p jumps there; the kernel's 4-point cubic reaches across the last 2/256 of fill)
    fill = np.linspace(0.0, 1.0 - 2.0 / 256, 997)
    got = pt.at(fill[:, None], rr[None, :])
    want = lf.p(fill[:, None], rr[None, :])
    assert np.abs(got - want).max() < 1e-4
    assert np.allclose(pt.at(1.0, rr), lf.p(1.0, rr))  # the jam limit exactly


@pytest.mark.parametrize("call, match", [
    (lambda df: L.fit_law("nope", df, dr=1.0, rho_max=1.0), "law: 'nope'"),
    (lambda df: L.fit_law("paper", df, dr=1.0, rho_max=1.0, observation="x"), "observation"),
    (lambda df: L.select_law(df, dr=1.0, rho_max=1.0, n_folds=1), "n_folds"),
    (lambda df: L.markov_test(df, dr=1.0, rho_max=1.0, law="table"), "parametric"),
])
def test_bad_arguments(call, match, paper_rows):
    with pytest.raises(ValueError, match=match):
        call(paper_rows)


def test_heldout_interval_is_a_t_interval_over_folds(paper_rows):
    sel = L.select_law(paper_rows, dr=1.0, rho_max=1.0, observation="direct", laws=("logistic",), n_folds=8)
    v = sel.laws["logistic"]
    per = np.array(v["heldout_folds"])
    w = np.array(sel.folds["rows"], float)
    w /= w.sum()
    se = math.sqrt(np.sum(w ** 2 * (per - v["heldout_loglik_per_row"]) ** 2) * 8 / 7)
    assert v["heldout_ci"][1] - v["heldout_ci"][0] == pytest.approx(2 * stats.t.ppf(0.975, 7) * se, rel=1e-9)
