"""Cross-validation helpers, unit measurements and the experiment pipeline of comparison.calibrate."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate.crossval import (compare_outflows, outflow_steps, stopped_runs, verdict_difference,
                                           verdict_ratio)
from comparison.calibrate.measure import body_size, free_speed, rho_max_from_shells, rho_max_static_pile


def test_verdicts_need_the_margin_not_only_a_non_rejection():
    assert verdict_ratio(0.9, 1.1) == "consistent"
    assert verdict_ratio(0.5, 2.0) == "inconclusive"      # not significant, but not agreement either
    assert verdict_ratio(1.1, 1.3) == "differs"
    assert verdict_difference(-0.05, 0.05) == "consistent"
    assert verdict_difference(-0.3, 0.2) == "inconclusive"
    assert verdict_difference(0.01, 0.02) == "differs"
    assert verdict_ratio(math.nan, 1.0) == "inconclusive"


def test_outflow_steps_bins_exits():
    x = outflow_steps(np.array([0.1, 0.2, 1.5, 3.99, 4.0]), dt=1.0, t_start=0.0, t_end=4.0)
    np.testing.assert_array_equal(x, [2, 1, 0, 1])
    with pytest.raises(ValueError, match="dt > 0"):
        outflow_steps(np.zeros(1), dt=0.0, t_start=0, t_end=1)


def test_compare_outflows_same_process_is_not_different():
    rng = np.random.default_rng(0)
    a = [rng.binomial(2, 0.4, 3000).astype(float)]
    b = [rng.binomial(2, 0.4, 3000).astype(float) for _ in range(3)]
    c = compare_outflows(a, b, seed=1, n_resamples=299)
    t = c.table.set_index("quantity")
    assert set(t["verdict"]) <= {"consistent", "inconclusive"}
    lo, hi = t.loc["avalanche mean size", ["effect_lo", "effect_hi"]]
    assert lo < 1.0 < hi
    # a clearly different process is detected with the right sign
    d = compare_outflows(a, [rng.binomial(2, 0.8, 3000).astype(float)], seed=1, n_resamples=299)
    td = d.table.set_index("quantity")
    assert td.loc["avalanche mean size", "verdict"] == "differs" and td.loc["avalanche mean size", "effect"] > 1
    assert td.loc["stopped fraction", "verdict"] == "differs" and td.loc["stopped fraction", "effect"] < 0
    # lapses: P(stop) = 0.36 vs 0.04 per step, mean lapse 1/(1 - q) = 1.5625 vs 1.0417 steps
    lap = td.loc["lapse length (steps)"]
    assert lap["verdict"] == "differs" and lap["effect"] == pytest.approx(1.0417 / 1.5625, rel=0.1)


def test_stopped_runs_are_the_lapses_with_censored_ends_dropped():
    x = np.array([1, 0, 0, 1, 0, 1, 1, 0, 0, 0], float)
    np.testing.assert_array_equal(stopped_runs(x), [2, 1])
    np.testing.assert_array_equal(stopped_runs(np.array([0, 0, 2, 0, 1], float)), [1])


def _lattice(d=0.5, n=12, t=0.0):
    # hexagonal packing with spacing d upstream of an exit at the origin (inward = +y)
    pts = [(i * d + (j % 2) * d / 2 - n * d / 2, -(j * d * math.sqrt(3) / 2) - 0.1) for i in range(n) for j in range(n)]
    xy = np.array(pts)
    return pd.DataFrame({"t": t, "particle": np.arange(len(xy)), "x": xy[:, 0], "y": xy[:, 1]})


def test_body_size_of_a_hexagonal_packing_is_its_spacing():
    pos = pd.concat([_lattice(t=0.0), _lattice(t=1.0)], ignore_index=True)
    d, n = body_size(pos, center=(0.0, 0.0), inward=(0.0, 1.0), r_near=2.0)
    assert d == pytest.approx(0.5, rel=1e-9) and n > 20


def test_free_speed_of_uniform_motion():
    t = np.arange(0, 5, 0.1)
    pos = pd.DataFrame({"t": np.tile(t, 3), "particle": np.repeat([0, 1, 2], t.size),
                        "x": np.repeat([0.0, 0.3, -0.3], t.size), "y": np.tile(-1.0 + 1.3 * t, 3)})
    v, n = free_speed(pos, center=(0.0, 0.0), inward=(0.0, 1.0), exit_window=1.0)
    assert v == pytest.approx(1.3, rel=1e-9) and n >= 5
    with pytest.raises(ValueError, match="exit_window"):
        free_speed(pos, center=(0.0, 0.0), inward=(0.0, 1.0), exit_window=1e-6)


def test_rho_max_measurements():
    sh = pd.DataFrame({"t": [0, 0, 0, 1, 1, 1], "shell": [0, 1, 2, 0, 1, 2], "r": [1, 1, 2, 1, 1, 2],
                       "n": [9, 4, 6, 9, 6, 2], "area": [1.0, 5.0, 5.0, 1.0, 5.0, 5.0]})
    # shells >= 1: time-averaged densities 1.0 and 0.8 -> the pile packing is 1.0 (shell 1)
    assert rho_max_static_pile(sh) == (pytest.approx(1.0), 1)
    v, n = rho_max_from_shells(sh, percentile=100.0)
    assert v == pytest.approx(1.2) and n == 4
    with pytest.raises(ValueError, match="percentile"):
        rho_max_from_shells(sh, percentile=10.0)


def test_experiment_pipeline_end_to_end():
    from comparison.calibrate.pipeline import calibrate_experiment

    c = calibrate_experiment("wuppertal2018_040_c_56_h-", seed=0, members=5, n_bootstrap=0, sensitivity=False)
    j = c.to_json()
    # issue 14: ``parameters`` are the law the shell model ran with (``law``), and so is ``fit`` (issue 25);
    # the paper's stay in ``fit_paper``
    assert j["schema_version"] == 1 and j["law"] in ("paper", "logistic", "table") and j["parameters"]
    assert j["fit"]["law"] == j["law"] and set(j["fit"]["parameters"]) == set(j["parameters"])
    assert {"beta", "gamma", "epsilon"} <= set(j["fit_paper"]["mle"])
    # the measured units are physical: a body 0.25-0.6 m, a walking speed 0.3-2 m/s
    assert 0.25 < c.units.dr < 0.6 and 0.3 < c.units.v_free < 2.0
    assert c.fit.n_obs > 500
    q = set(c.comparison.table["quantity"])
    assert {"avalanche mean size", "stopped fraction", "evacuation time (steps)"} <= q
    assert set(c.comparison.table["verdict"]) <= {"consistent", "differs", "inconclusive"}
    import json
    json.dumps(j, allow_nan=False, default=str)


# ---------------------------------------------------------------------------------------------
# issue 14 §3: the diagnostics of the shell model's assumptions, on synthetic records where the
# assumption holds and where it is violated (each test can fail)
# ---------------------------------------------------------------------------------------------

def _exit_record(kappa_true, *, n_samples=3000, seed=0, saturate=None):
    rng = np.random.default_rng(seed)
    n0 = rng.integers(0, 13, n_samples).astype(float)
    if saturate is None:
        e = rng.binomial(n0.astype(int), kappa_true).astype(float)
    else:  # exits at a fixed rate whenever someone is there: no dependence on N0
        e = np.where(n0 > 0, rng.poisson(saturate, n_samples), 0).astype(float)
    return pd.DataFrame({"n0": n0, "exits": e})


def test_exit_rule_holds_for_binomial_exits_at_eq_eleven():
    from comparison.calibrate.crossval import exit_rule_from_samples
    from continuum.shell_model import exit_fraction

    r0 = 3.0
    k = exit_fraction(r0)  # 4/(3 pi) = 0.424
    res = exit_rule_from_samples(_exit_record(k, seed=1), r0_over_dr=r0, seed=2, n_resamples=299)
    assert res.kappa_eleven == pytest.approx(4 / (3 * math.pi))
    assert res.verdict == "consistent"
    assert res.ratio_ci[0] < 1.0 < res.ratio_ci[1]
    assert res.slope_ci[0] < k < res.slope_ci[1]
    assert abs(res.intercept) < 0.1
    assert 0.8 < res.dispersion < 1.2  # binomial exits


def test_exit_rule_flags_a_wrong_rate_and_exits_that_ignore_the_occupancy():
    from comparison.calibrate.crossval import exit_rule_from_samples
    from continuum.shell_model import exit_fraction

    r0 = 3.0
    k = exit_fraction(r0)
    slow = exit_rule_from_samples(_exit_record(0.6 * k, seed=3), r0_over_dr=r0, seed=4, n_resamples=299)
    assert slow.verdict == "differs" and slow.ratio_ci[1] < 0.7
    flat = exit_rule_from_samples(_exit_record(k, seed=5, saturate=2.5), r0_over_dr=r0, seed=6, n_resamples=299)
    # mean rate near eq. eleven's, but the slope on N0 is ~0: the form of eq. eleven fails
    assert flat.slope_ci[1] < 0.5 * k


def test_exit_rule_test_counts_exits_per_sample_and_checks_input():
    from comparison.calibrate.crossval import exit_rule_test, exit_samples

    occ = pd.DataFrame({"t": [0.0, 1.0, 2.0, 3.0], "shell": 0, "n": [2, 3, 0, 4]})
    s = exit_samples(occ, np.array([0.1, 0.5, 1.0, 1.99, 3.2]), dt=1.0)
    np.testing.assert_array_equal(s["exits"], [2, 2, 0, 1])
    with pytest.raises(ValueError, match="r0_over_dr"):
        exit_rule_test(occ, np.zeros(1), dt=1.0, r0_over_dr=0.0)
    with pytest.raises(ValueError, match="never occupied"):
        exit_rule_test(occ.assign(n=0), np.zeros(1), dt=1.0, r0_over_dr=2.0)


def _gap_rows(mode: str, *, n_rows=3000, seed=0, boost=1.0):
    """Transitions with receiving shells: P = p q_inner m (mode 'gap') or P = p ('direct'),
    p the paper's law (beta = 2) times ``boost`` (clipped to 1: boost 1e6 makes p = 1)."""
    rng = np.random.default_rng(seed)
    shell = rng.integers(1, 9, n_rows)
    r = 3.0 + shell - 1.0
    area = np.pi * r
    area_in = np.where(shell == 1, np.pi * 9 / 2, np.pi * (r - 1.0))
    n = np.maximum(1, np.round(rng.uniform(0.3, 0.95, n_rows) * area)).astype(int)
    n_in = np.round(rng.uniform(0.05, 0.95, n_rows) * area_in).astype(int)
    rho, rho_in = n / area, n_in / area_in
    from comparison.calibrate.fit import p_model

    p = np.minimum(p_model(np.minimum(rho, 1.0), r, beta=2.0, gamma=0.4, epsilon=0.01) * boost, 1.0)
    if mode == "gap":
        P = p * np.clip(1 - rho_in, 0.5 / area_in, 1) * np.minimum(1.0, area_in / n)
    else:
        P = p
    moved = rng.binomial(n, P)
    t = np.sort(rng.uniform(0, 1000, n_rows)).round(0)
    return pd.DataFrame({"t": t, "shell": shell, "r": r, "area": area, "n": n, "moved": moved, "density": rho,
                         "n_inner": n_in, "density_inner": rho_in})


@pytest.mark.parametrize("truth", ["gap", "direct"])
def test_observation_test_prefers_the_model_that_made_the_rows(truth):
    from comparison.calibrate.crossval import observation_test

    res = observation_test(_gap_rows(truth, seed=11, n_rows=1500), dr=1.0, rho_max=1.0, law="paper", n_folds=2,
                           seed=1, n_resamples=199)
    assert res.preferred == truth, res.text()
    assert res.n_folds == 2 and res.n_rows > 1400
    lo, hi = res.difference_ci
    assert (lo > 0) if truth == "gap" else (hi < 0)


def test_gap_capacity_holds_when_p_is_at_most_one_and_fails_when_moves_exceed_it():
    from comparison.calibrate.crossval import gap_capacity_test

    ok = gap_capacity_test(_gap_rows("gap", seed=12, boost=1e6), rho_max=1.0, seed=1, n_resamples=299)
    # p -> 1 saturates P at q_inner m: the ratio is ~1 and the test holds
    assert ok.verdict == "holds" and ok.ratio == pytest.approx(1.0, abs=0.05)
    bad = gap_capacity_test(_gap_rows("direct", seed=13, boost=1e6), rho_max=1.0, seed=1, n_resamples=299)
    assert bad.verdict == "fails" and bad.ratio_ci[0] > 1.5  # everyone moves whatever the free fraction
    with pytest.raises(ValueError, match="rho_max"):
        gap_capacity_test(_gap_rows("gap"), rho_max=0.0)


def test_gap_capacity_is_tested_shell_by_shell_over_the_whole_depth():
    # issue 23: in a silo the moves exceed eq. min's free fraction more deeply in the bulk than next to
    # the exit; a test of shell 1 alone ("next to the orifice") said "holds"
    from comparison.calibrate.crossval import gap_capacity_test

    df = _gap_rows("gap", seed=21, boost=1e6, n_rows=6000)
    rng = np.random.default_rng(3)
    deep = df["shell"].to_numpy() >= 5
    s = np.clip(1 - df["density_inner"], 0.5 / (np.pi * (df["r"] - 1.0)), 1) * np.minimum(
        1.0, np.pi * (df["r"] - 1.0) / df["n"])
    df.loc[deep, "moved"] = rng.binomial(df["n"].to_numpy()[deep], np.minimum(1.0, 4.0 * s.to_numpy()[deep]))
    shell1 = gap_capacity_test(df, rho_max=1.0, shells=(1,), seed=1, n_resamples=299)
    assert shell1.verdict == "holds"  # what the old default (shell 1 only) reported
    res = gap_capacity_test(df, rho_max=1.0, seed=1, n_resamples=299)
    assert res.verdict == "fails" and set(res.fails) == {5, 6, 7, 8}
    ps = res.per_shell.set_index("shell")
    assert list(ps.index) == list(range(1, 9))
    assert (ps.loc[[1, 2, 3, 4], "hi"] >= 0.9).all() and (ps.loc[[1, 2, 3, 4], "lo"] <= 1.05).all()
    assert (ps.loc[[5, 6, 7, 8], "lo"] > 1.5).all() and res.worst >= 5
    assert "shells 5-8" in res.text()


def _shell_record(seed, *, steps=800, r0=4.0, n_shells=10, beta=3.0, gamma=2.0, epsilon=0.3):
    """Two runs of the shell model (particles variant, paper's p, fed above the exit's capacity at
    the open-system depth, as crossvalidate feeds a fed record) above the clogging threshold
    2/gamma = 5 (a flowing exit)."""
    from comparison.calibrate.crossval import Part
    from continuum import shell_model as sm

    parts = []
    for k in range(2):
        q_cap = sm.exit_fraction(r0) * math.pi * r0 ** 2 / 2.0
        res = sm.run(r0_over_dr=r0, steps=steps, seed=np.random.SeedSequence(seed, spawn_key=(k,)),
                     variant="particles", beta=beta, gamma=gamma, epsilon=epsilon, q_in=q_cap,
                     record_transitions=True, record_occupancy=True)
        burn = int(res.params["burn_in"])
        tr = res.transitions_frame()
        tr = tr[tr["shell"] <= n_shells]
        tr = tr.assign(t=tr["t"] - burn)
        exits = np.repeat(np.arange(steps) + 0.5, np.asarray(res.outflow).astype(int))
        occ = res.occupancy_frame()
        occ = occ.assign(t=occ["t"] - occ["t"].min())  # the recorded steps, on the transitions' clock
        occ = occ[occ["shell"] <= n_shells]
        parts.append(Part(label=f"seed {k}", transitions=tr, exit_times=exits, shells=occ, t_start=0.0,
                          t_end=float(steps)))
    return parts


@pytest.mark.slow
def test_crossvalidate_passes_a_record_of_the_shell_model_itself():
    from comparison.calibrate.crossval import CrossRecord, crossvalidate

    rec = CrossRecord(name="shell model", kind="fed", dr=1.0, dt=1.0, rho_max=1.0, r0=4.0, n_shells=10,
                      parts=_shell_record(5))
    cv = crossvalidate(rec, laws=("paper",), members=3, min_steps=800, seed=1, n_resamples=199)
    t = cv.table.set_index(["fold", "quantity"])
    for fold in (0, 1):
        # the goal's 5 % plus the fit's own error: gamma and eps trade off along the jam limit
        # (fold 0 refits beta 3.49, gamma 0.72, eps 0.89 for 3, 2, 0.3 and gives -3.9 %)
        rel = t.loc[(fold, "mean outflow per step"), "effect"]
        assert abs(rel) < 0.06, cv.table
        assert abs(t.loc[(fold, "density profile (rho/rho_max)"), "effect"]) < 0.03
        assert t.loc[(fold, "lapse length (steps)"), "verdict"] != "differs"
    # a held-out part from another process (the paper's p, which clogs at r0 = 4 < 2/gamma = 5)
    # validated with the fit of the steady one: the outflow must be called different
    other = _shell_record(6, beta=3.0, gamma=0.4, epsilon=0.01)
    mixed = CrossRecord(name="mixed", kind="fed", dr=1.0, dt=1.0, rho_max=1.0, r0=4.0, n_shells=10,
                        parts=[other[0], rec.parts[1]])
    tb = crossvalidate(mixed, laws=("paper",), members=3, min_steps=800, seed=1, n_resamples=199, max_folds=1).table
    row = tb[tb["quantity"] == "mean outflow per step"].iloc[0]
    assert row["verdict"] == "differs" and abs(row["effect"]) > 0.3, tb


def test_cross_record_checks_its_input():
    from comparison.calibrate.crossval import CrossRecord

    with pytest.raises(ValueError, match="kind"):
        CrossRecord(name="x", kind="open", dr=1, dt=1, rho_max=1, r0=1, n_shells=3, parts=[1, 2])
    with pytest.raises(ValueError, match="parts"):
        CrossRecord(name="x", kind="fed", dr=1, dt=1, rho_max=1, r0=1, n_shells=3, parts=[1])
    with pytest.raises(ValueError, match="rho_max"):
        CrossRecord(name="x", kind="fed", dr=1, dt=1, rho_max=-1, r0=1, n_shells=3, parts=[1, 2])


def test_split_in_time_gives_disjoint_blocks_with_equal_exits():
    from comparison.calibrate.crossval import split_in_time

    t = np.repeat(np.arange(100.0), 3)
    tr = pd.DataFrame({"t": t, "shell": np.tile([1, 2, 3], 100), "n": 1, "moved": 0})
    sh = pd.DataFrame({"t": t, "shell": np.tile([0, 1, 2], 100), "n": 1, "area": 1.0, "r": 1.0})
    exits = np.concatenate([np.linspace(0.5, 20, 30), np.linspace(60, 99, 30)])  # a burst, a pause, a burst
    parts = split_in_time(tr, exits, sh, n_parts=2, initial_occupancy=lambda a: np.full(3, a))
    a, b = parts
    assert a.exit_times.size == b.exit_times.size == 30
    assert a.transitions["t"].max() < b.transitions["t"].min()  # no sample time in two parts
    assert len(a.transitions) + len(b.transitions) == len(tr)
    assert b.initial_occupancy[0] == b.t_start
    with pytest.raises(ValueError, match="exits"):
        split_in_time(tr, exits[:3], sh, n_parts=2)


def test_goal_reads_the_selected_law_only():
    from comparison.calibrate.crossval import HELDOUT_COLUMNS, CrossValidation

    def row(law, q, eff, lo, hi, verdict, ident=True):
        return dict(zip(HELDOUT_COLUMNS, ("r", law, "table" if law == "selected" else "paper", 0, q, 1.0, 1.0, eff,
                                          lo, hi, "", verdict, ident, 10, 10)))

    t = pd.DataFrame([row("selected", "mean outflow per step", 0.03, -0.01, 0.07, "consistent"),
                      row("selected", "avalanche mean size", 1.0, 0.9, 1.1, "consistent"),
                      row("paper", "mean outflow per step", -0.5, -0.6, -0.4, "differs", False)])
    g = CrossValidation(record="r", table=t, fits={}, selection=[], notes=[]).goal()
    assert g["identified"] and g["outflow_within_5pct"] and not g["outflow_ci_within_5pct"]
    assert g["outflow_rel_max"] == pytest.approx(0.03) and g["avalanche"] == ["consistent"]
    t.loc[0, "effect"] = -0.06
    assert not CrossValidation(record="r", table=t, fits={}, selection=[], notes=[]).goal()["outflow_within_5pct"]
