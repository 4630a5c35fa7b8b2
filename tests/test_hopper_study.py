"""Hopper study helpers against synthetic data with known answers, and a tiny end-to-end smoke run."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.analysis import granular as ga
from comparison.studies import hopper as st


def _synthetic_blocks(rng, D, C=1.2, k=0.8, a=1.5, n_blocks=40, rel=0.04):
    """Block rates around the exact law: Gaussian, relative sd ``rel`` per block."""
    W = C * (D - k) ** a
    return [w * (1 + rel * rng.standard_normal(n_blocks)) for w in W]


def test_beverloo_fit_recovers_parameters_within_intervals():
    D = np.arange(3.0, 11.0)
    hits = {"C": 0, "k": 0, "a": 0}
    trials = 40
    for t in range(trials):
        rng = np.random.default_rng(100 + t)
        blocks = _synthetic_blocks(rng, D)
        W = np.array([b.mean() for b in blocks])
        se = np.array([b.std(ddof=1) / math.sqrt(b.size) for b in blocks])
        fit = ga.beverloo_fit(D, W, se)
        for name, true in (("C", 1.2), ("k", 0.8), ("a", 1.5)):
            est = getattr(fit, name)
            hits[name] += abs(est - true) <= 1.96 * fit.se[name]
    # nominal 95 % coverage; 40 trials: Binomial(40, 0.95) >= 33 with probability > 0.99
    for name, h in hits.items():
        assert h >= 33, (name, h)


def test_beverloo_fit_bootstrap_and_fixed_exponent():
    rng = np.random.default_rng(7)
    D = np.arange(3.0, 11.0)
    blocks = _synthetic_blocks(rng, D, C=1.0, k=1.0, a=1.5, rel=0.02)
    W = np.array([b.mean() for b in blocks])
    se = np.array([b.std(ddof=1) / math.sqrt(b.size) for b in blocks])
    fit = ga.beverloo_fit(D, W, se, blocks=blocks, n_boot=200, seed=1)
    assert fit.n_boot >= 190
    for name, true in (("C", 1.0), ("k", 1.0), ("a", 1.5)):
        lo, hi = fit.ci[name]
        assert lo <= true <= hi, (name, lo, hi)
        assert hi - lo < 0.2 * abs(true) + 0.2
    fixed = ga.beverloo_fit(D, W, se, a_fixed=1.5)
    assert fixed.a == 1.5 and abs(fixed.k - 1.0) < 0.1 and fixed.dof == D.size - 2
    assert fixed.p_value > 0.001


def test_beverloo_fit_flags_a_wrong_law():
    # data from a = 2 law: a fit with a fixed at 3/2 must misfit (small p) and the free fit find ~2
    rng = np.random.default_rng(3)
    D = np.arange(3.0, 11.0)
    blocks = _synthetic_blocks(rng, D, C=0.5, k=0.5, a=2.0, rel=0.01)
    W = np.array([b.mean() for b in blocks])
    se = np.array([b.std(ddof=1) / math.sqrt(b.size) for b in blocks])
    assert ga.beverloo_fit(D, W, se, a_fixed=1.5).p_value < 1e-3
    free = ga.beverloo_fit(D, W, se)
    assert abs(free.a - 2.0) < 4 * free.se["a"] and free.se["a"] < 0.1


def test_beverloo_fit_rejects_bad_input():
    with pytest.raises(ValueError, match="W_se"):
        ga.beverloo_fit([3, 4, 5, 6], [1, 2, 3, 4], [0.1, 0.0, 0.1, 0.1])
    with pytest.raises(ValueError, match="lengths"):
        ga.beverloo_fit([3, 4, 5], [1, 2, 3], [0.1, 0.1, 0.1])


def test_block_rates():
    t = np.arange(0.05, 20.0, 0.1)  # 10 exits per time unit
    r = ga.block_rates(t, t_start=0.0, t_end=20.0, block=5.0)
    assert r.shape == (4,) and np.allclose(r, 10.0)
    with pytest.raises(ValueError, match="block"):
        ga.block_rates(t, t_start=0.0, t_end=2.0, block=5.0)


def _geometric_sizes(rng, mean, n):
    return rng.geometric(1.0 / mean, size=n)


def test_mean_size_fit_recovers_slope_in_D_squared():
    # <s> = exp(b + c D^2) with b = -1, c = 0.9; geometric sizes, 2000 avalanches per D
    b, c = -1.0, 0.9
    Ds = np.array([1.5, 1.75, 2.0, 2.25, 2.5])
    hits = 0
    trials = 30
    for t in range(trials):
        rng = np.random.default_rng(50 + t)
        rows = [pd.DataFrame({"friction": 0.0, "D": D, "run": 0,
                              "size": _geometric_sizes(rng, math.exp(b + c * D * D), 2000)}) for D in Ds]
        tab = ga.avalanche_table(pd.concat(rows))
        fit = ga.mean_size_fit(tab.D, tab.mean_size, tab.se_log)
        hits += fit.ci_c[0] <= c <= fit.ci_c[1]
    assert hits >= 25  # 95 % nominal; Binomial(30, .95) >= 25 with probability > 0.98
    # a sharp divergence at D_c = 2.7 (<s> ~ (D_c - D)^-3) is not a straight line in D^2
    rng = np.random.default_rng(9)
    Dd = np.array([1.5, 1.8, 2.1, 2.4, 2.55, 2.6])
    rows = [pd.DataFrame({"friction": 0.0, "D": D, "run": 0,
                          "size": _geometric_sizes(rng, min(2.0 * (2.7 - D) ** -3.0, 5e4), 3000)}) for D in Dd]
    tab = ga.avalanche_table(pd.concat(rows))
    assert ga.mean_size_fit(tab.D, tab.mean_size, tab.se_log).p_value < 1e-3


def test_clogging_width_and_shift():
    f0 = ga.MeanSizeFit(b=-1.0, c=1.0, se_b=0.05, se_c=0.02, cov_bc=0.0, ci_c=(0.96, 1.04), chi2=1.0, dof=3,
                        p_value=0.8, n_points=5)
    d, (lo, hi) = ga.clogging_width(f0, s_star=math.exp(3.0))
    assert d == pytest.approx(2.0)
    assert lo < 2.0 < hi and hi - lo < 0.1
    flat = ga.MeanSizeFit(b=1.0, c=-0.1, se_b=0.1, se_c=0.1, cov_bc=0.0, ci_c=(-0.3, 0.1), chi2=1.0, dof=3,
                          p_value=0.8, n_points=5)
    assert math.isnan(ga.clogging_width(flat)[0])


def test_task_seed_independent_streams():
    a = {st.task_seed(1, g, i) for g in range(3) for i in range(50)}
    assert len(a) == 150
    assert st.task_seed(1, 0, 0) == st.task_seed(1, 0, 0) != st.task_seed(2, 0, 0)


def test_lapse_table_separates_heavy_and_light_tails():
    rng = np.random.default_rng(4)
    heavy = (1.0 - rng.random(3000)) ** (-1.0 / 0.6)  # Pareto alpha = 1.6 < 2: clogging
    light = rng.exponential(0.1, 3000)
    # arrests only: lapses >= t_clog (given for "heavy"; "light" takes choose_t_clog's, above which an
    # exponential flow leaves too few lapses for any tail)
    tab = ga.lapse_table({"heavy": heavy, "light": light}, t_clog={"heavy": 1.0}, min_tail=50)
    h = tab.set_index("case")
    assert h.loc["heavy", "verdict"] == "clogged" and h.loc["heavy", "n_arrests"] == 3000
    assert abs(h.loc["heavy", "alpha"] - 1.6) < 0.15
    assert np.isnan(h.loc["light", "alpha"]) and h.loc["light", "verdict"].startswith("no fit")
    assert h.loc["light", "n_arrests"] < 50


TINY = dict(
    D_list=[3.0, 4.0, 5.0, 6.0], replicates=1, duration=15.0, transient=5.0,
    flow_keys=dict(width=15.0, fill_height=8.0),
    silo_D=5.0, widths=[8.0, 15.0], heights=[4.0], silo_base_width=15.0, silo_base_height=8.0,
    silo_replicates=1, silo_duration=10.0, n_boot=20,
    clog_keys=dict(width=6.0, fill_height=6.0, t_clog=2.0),
    clog_D=[1.5, 2.0], clog_main_D=1.5, clog_replicates=1, clog_duration=35.0,
    friction=0.5, friction_D=[2.0, 3.0], friction_duration=25.0, friction_replicates=1,
    flow_lapse_D=3.0, t_clog_scan=[1.0, 2.0, 5.0], n_resamples=19,
    acc_keys=dict(width=12.0, fill_height=6.0), acc_reference=dict(dt=0.005, iterations=15, collision_slop=0.005),
    acc_variations=dict(dt=[0.02]), acc_D_flow=5.0, acc_D_clog=1.5, acc_replicates_flow=1,
    acc_replicates_clog=0, acc_duration_flow=10.0, acc_duration_clog=20.0,
)


def test_reproduce_tiny_scale(tmp_path, monkeypatch):
    monkeypatch.setitem(st.SCALES, "tiny", TINY)
    sec = st.reproduce(tmp_path, scale="tiny", seed=3, workers=2)
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    for f in ("hopper_beverloo.png", "hopper_clogging.png", "hopper_accuracy.png", "hopper_beverloo.csv"):
        assert f in sec.files
    w = pd.read_csv(tmp_path / "hopper_beverloo.csv").set_index("D")
    # W grows with D, and lies within a factor 2 of the notes' measured table (3.8 at D=3, 14.6 at D=6)
    assert w.W.is_monotonic_increasing
    assert 1.9 < w.loc[3.0, "W"] < 7.6 and 7.3 < w.loc[6.0, "W"] < 29
    runs = pd.read_csv(tmp_path / "hopper_flow_runs.csv")
    assert (runs.diag_balance == 0).all() and (runs.diag_n_outside == 0).all()
    acc = pd.read_csv(tmp_path / "hopper_accuracy.csv")
    assert list(acc.setting) == ["reference", "default", "dt=0.02"]
    assert acc.W_rel_err.iloc[0] == 0.0
    assert "Granular hopper" in sec.title and "a = " in sec.markdown
    # avalanches are split at a data-chosen t_clog, at most the protocol's, with the sensitivity beside them
    ch = pd.read_csv(tmp_path / "hopper_t_clog_choice.csv")
    assert len(ch) == 4 and (ch.t_clog <= ch.protocol_t_clog + 1e-12).all()
    ms = pd.read_csv(tmp_path / "hopper_mean_size.csv")
    assert {"t_clog", "mean_size_x0.5", "mean_size_x2", "mean_size_protocol"} <= set(ms.columns)
    sens = pd.read_csv(tmp_path / "hopper_t_clog_sensitivity.csv")
    assert set(sens.rule) == {"chosen", "x0.5", "x2", "protocol"}
    assert "t_clog from the data" in sec.markdown
    assert sec.summary["part_wall_time_s"]["cpu_s"] > 0 and sec.summary["expected_full_cpu_hours"] > 0


def test_reproduce_rejects_unknown_scale(tmp_path):
    with pytest.raises(ValueError, match="scale"):
        st.reproduce(tmp_path, scale="huge", seed=1)


def test_bad_run_arguments_refused_before_any_run():
    from discrete.hopper import HopperError

    tasks = st._tasks(0, 1, [dict(orifice_width=5.0, width=25.0, fill_height=10.0),
                             dict(orifice_width=5.0, width=25.0, fill_height=10.0, dt=0.5)], 1, 10.0)
    with pytest.raises(HopperError, match="dt"):
        st.run_tasks(tasks, workers=1)
    assert tasks[0]["n_particles"] == ga.n_for_fill(25.0, 10.0) == 268


def test_noise_never_makes_a_setting_accurate():
    acc = pd.DataFrame({"setting": ["reference", "default", "noisy", "biased"],
                        "W_rel_err": [0.0, 0.01, 0.0, 0.08], "W_rel_err_se": [0.005, 0.005, 0.05, 0.005]})
    ok = ga.acceptable_settings(acc).tolist()
    assert ok == [True, True, False, False]


def test_scale_work_full_exceeds_quick():
    q, f = st.scale_work(st.SCALES["quick"]), st.scale_work(st.SCALES["full"])
    assert set(q) == {"flow", "clogging", "accuracy"}
    assert all(f[k] > 5 * q[k] for k in q)


@pytest.mark.slow
def test_exponential_avalanches_at_the_clogging_width():
    # ~1000 avalanches at D = 1.75 d (full-scale clogging silo): 8 runs x 1250 time units, ~4 CPU min.
    # Literature (Zuriguel 2005, Janda 2008, Clement's 2D hopper): exponential avalanche sizes.
    from comparison.stats import exponential_gof, exponential_vs

    cfg = st.SCALES["full"]
    sizes, lapses, runs, _, choices = st.clogging_data(seed=7, cases=[dict(orifice_width=1.75, effects=st.FLOW_EFFECTS)],
                                              replicates=8, duration=1260.0, transient=cfg["transient"],
                                              keys=cfg["clog_keys"], workers=2)
    s = sizes["size"].to_numpy()
    print("\nt_clog chosen:", choices.to_dict("records"))
    fit = exponential_gof(s, n_resamples=499, seed=1)
    print(f"\nD = 1.75: {fit.n} avalanches, <s> = {fit.mean:.3f} {fit.ci}, KS {fit.statistic:.4f}, p = {fit.p_value:.3f}")
    assert fit.n >= 1000
    assert fit.p_value > 0.01
    for alt in ("power_law", "lognormal"):
        r = exponential_vs(s, alt)
        print(alt, r.log_likelihood_ratio, r.p_value, r.favoured())
        assert r.favoured() in ("exponential", "inconclusive")
    assert exponential_vs(s, "power_law").favoured() == "exponential"
    te = ga.lapse_table({"D=1.75": lapses[(0.0, 1.75)]}, min_tail=20).iloc[0]
    print("lapse tail", te.to_dict())


@pytest.mark.slow
def test_beverloo_exponent_three_halves():
    # D = 3...10, 2 runs x 90 time units each (~3 CPU min): the free exponent must be 3/2 within
    # 3 standard errors, k within the notes' range for frictionless disks.
    runs, summ, blocks, _ = st.flow_rate_data(seed=11, D_list=[3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0],
                                              replicates=2, duration=100.0, transient=10.0,
                                              keys=dict(width=25.0, fill_height=30.0), workers=2)
    fit = ga.beverloo_fit(summ.D, summ.W, summ.W_se)
    print(f"\nC = {fit.C:.3f} +- {fit.se['C']:.3f}, k = {fit.k:.3f} +- {fit.se['k']:.3f}, "
          f"a = {fit.a:.3f} +- {fit.se['a']:.3f}, chi2/dof = {fit.chi2:.1f}/{fit.dof}")
    assert abs(fit.a - 1.5) < 3 * fit.se["a"]
    assert 0.3 < fit.k < 1.5


def test_same_seed_same_numbers_on_one_or_two_workers():
    kw = dict(seed=5, D_list=[3.0, 4.0], replicates=1, duration=10.0, transient=5.0,
              keys=dict(width=10.0, fill_height=6.0))
    _, a, _, la = st.flow_rate_data(workers=1, **kw)
    _, b, _, lb = st.flow_rate_data(workers=2, **kw)
    pd.testing.assert_frame_equal(a.drop(columns=["wall_s"]), b.drop(columns=["wall_s"]))
    assert all(np.array_equal(la[D], lb[D]) for D in la)


def test_deep_overlaps_are_not_accurate():
    acc = pd.DataFrame({"setting": ["reference", "coarse"], "W_rel_err": [0.0, 0.0],
                        "W_rel_err_se": [0.005, 0.005], "diag_max_penetration": [0.01, 0.2]})
    assert ga.acceptable_settings(acc).tolist() == [True, False]
