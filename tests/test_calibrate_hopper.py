"""Hopper side of the calibration (issue 10): Delta t = measured dr/v0 with a real re-extraction for
the sensitivity's dt rows, the regimes over D/dr next to the shell model, the threshold 2/gamma."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate.pipeline import (calibrate_hopper, hopper_dt_measured, hopper_records_at_measured_dt,
                                           hopper_sampling_interval)
from comparison.calibrate.part_hopper import (REGIME_COLUMNS, clogging_threshold, hopper_outflow,
                                                    hopper_regimes, jam_coverage, shell_regimes)

PAPER = {"beta": 3.0, "gamma": 0.4, "epsilon": 0.01}


def _fit(gamma, ci, *, identified=True, r_min=3.0):
    return SimpleNamespace(mle={"beta": 3.0, "gamma": gamma, "epsilon": 0.01}, ci={"gamma": ci},
                           identified={"gamma": identified}, r_min=r_min)


def test_threshold_is_two_over_gamma_with_the_profile_interval():
    t = clogging_threshold(_fit(0.4, (0.32, 0.5)), dr=1.0)
    # D/dr = 2 r0/dr and r0/dr = 1/gamma (the paper: complete clogging for r0/dr < 1/gamma)
    assert t["D_over_dr"] == pytest.approx(5.0)
    assert t["r0_over_dr"] == pytest.approx(2.5)
    assert (t["lo"], t["hi"]) == pytest.approx((4.0, 6.25))
    assert t["identified"] and not t["at_bound"]
    # gamma open above: the threshold's lower end is 0; open below: no upper end
    assert clogging_threshold(_fit(50.0, (40.0, None), identified=False))["lo"] == 0.0
    assert clogging_threshold(_fit(0.4, (None, 0.5), identified=False))["hi"] is None
    # gamma on the family's bound dr/r_min: the threshold is the smallest r0 of the data, flagged
    b = clogging_threshold(_fit(1.0 / 0.75, (1.0 / 0.75, 1.34), r_min=0.75))
    assert b["at_bound"] and b["D_over_dr"] == pytest.approx(1.5)


def test_shell_model_with_known_gamma_stops_below_one_over_gamma_only():
    # paper parameters, Q_in = 4 per step: no outflow for r0/dr < 1/gamma = 2.5, flow above
    reg, series = shell_regimes(PAPER, [1.5, 2.0, 4.0, 6.0], q_in=4.0, steps=400, members=2, seed=3)
    sf = dict(zip(reg["r0_over_dr"], reg["stopped_fraction"]))
    assert sf[1.5] == 1.0 and sf[2.0] == 1.0
    assert sf[4.0] < 0.9 and sf[6.0] < 0.5
    assert reg.loc[reg["r0_over_dr"] == 6.0, "mean_outflow"].iloc[0] > 1.0
    assert len(series[2.0]) == 2 and series[2.0][0].size == 400


def _fake_record(D, exit_times, *, transient=0.0, duration=10.0, clog_starts=()):
    return {"params": {"orifice_width": D, "transient": transient, "duration": duration, "f": 1.0},
            "events": pd.DataFrame({"run": 0, "particle": np.arange(len(exit_times)), "t": exit_times}),
            "clogs": pd.DataFrame({"start": list(clog_starts), "duration": [1.0] * len(clog_starts)}),
            "diagnostics": {"stopped_fraction": 0.25}}


def test_hopper_regimes_measures_the_hopper_on_the_shell_clock():
    # one exit per unit step except in [4, 7): 3 of 10 steps stopped; a clog before the transient is not counted
    ex = np.array([0.5, 1.5, 2.5, 3.5, 7.5, 8.5, 9.5])
    rec = _fake_record(5.0, ex, clog_starts=(-1.0, 3.6))
    assert hopper_outflow(rec, dt=1.0).tolist() == [1, 1, 1, 1, 0, 0, 0, 1, 1, 1]
    reg = hopper_regimes([rec], {"paper": (PAPER, "paper")}, dt=1.0, q_in=4.0, steps=300, members=2, seed=1)
    assert list(reg.columns) == list(REGIME_COLUMNS)
    row = reg.iloc[0]
    assert row["hopper_stopped_fraction"] == pytest.approx(0.3)
    assert row["hopper_mean_outflow"] == pytest.approx(0.7)
    assert row["hopper_clogs"] == 1 and row["hopper_clog_stopped_fraction"] == 0.25
    assert row["r0_over_dr"] == 2.5 and row["fit"] == "paper"
    assert row["stopped_lo"] <= row["stopped_difference"] <= row["stopped_hi"]


def test_jam_coverage_counts_dense_trials_near_the_exit():
    tr = pd.DataFrame({"shell": [0, 1, 1, 2, 5], "r": [1.0, 1.0, 1.0, 2.0, 5.0], "n": [3, 4, 2, 6, 8],
                       "moved": [3, 1, 2, 3, 8], "density": [1.0, 1.0, 0.5, 0.95, 1.0], "D_over_dr": 2.0})
    c = jam_coverage(tr, rho_max=1.0, fill=0.9, r_max=2.0).iloc[0]
    assert c["trials"] == 20 and c["dense_near_trials"] == 10          # shells 1 (n=4) and 2 (n=6)
    assert c["dense_share"] == pytest.approx(18 / 20)
    assert c["moved_fraction_dense_near"] == pytest.approx(4 / 10)


def test_sampling_interval_rounds_to_whole_read_outs():
    assert hopper_sampling_interval(0.413, dt=0.01, check_every=2) == pytest.approx(0.42)
    assert hopper_sampling_interval(0.413, dt=0.01, check_every=5) == pytest.approx(0.40)
    assert hopper_sampling_interval(0.001, dt=0.01, check_every=5) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="dt_target"):
        hopper_sampling_interval(math.nan, dt=0.01, check_every=5)


def test_dt_measured_is_dr_over_w_per_d_rho0():
    sh = pd.DataFrame({"shell": [0, 0, 1], "n": [3, 5, 9], "area": [4.0, 4.0, 9.0]})
    dt, rho0 = hopper_dt_measured(sh, flow_rate=2.0, orifice_width=4.0, dr=1.0)
    assert rho0 == pytest.approx(1.0) and dt == pytest.approx(2.0)   # v0 = W/(D rho0) = 0.5


@pytest.fixture(scope="module")
def small_hopper():
    kw = dict(orifice_width=4.0, duration=18.0, seed=7, n_particles=150, width=10.0, transient=4.0, n_shells=6)
    return hopper_records_at_measured_dt(kw, pilot_duration=10.0, workers=1)


def test_records_are_sampled_at_the_measured_dt_and_reextracted(small_hopper):
    main, others, info = small_hopper
    dt_s = info["dt_s"]
    assert dt_s == pytest.approx(hopper_sampling_interval(info["dt_pilot"], dt=0.01, check_every=2))
    assert main["transitions"]["dt"].median() == pytest.approx(dt_s, abs=1e-9)
    assert sorted(others) == pytest.approx([0.8, 1.2], abs=0.03)   # +-20 % to whole read-outs of 0.02
    for fac, rec in others.items():
        # the same trajectory (identical exits), counted over another interval
        np.testing.assert_array_equal(rec["events"]["t"].to_numpy(), main["events"]["t"].to_numpy())
        # the factor keys are rounded to 3 decimals: fac * dt_s is the interval to 5e-4 dt_s
        assert rec["transitions"]["dt"].median() == pytest.approx(fac * dt_s, abs=5e-4 * dt_s + 1e-9)
        assert abs(rec["transitions"]["dt"].median() - dt_s) > 0.05
        assert len(rec["transitions"]) != len(main["transitions"])


def test_calibrate_hopper_dt_rows_are_refits_of_reextracted_transitions(small_hopper):
    main, others, info = small_hopper
    cal = calibrate_hopper([main], seed=0, members=1, n_bootstrap=0, steps=200, observation="direct",
                           dt_records={f: [r] for f, r in others.items()})
    sens = cal.sensitivity.set_index("change")
    dt_rows = sens[sens.index.str.startswith("dt x")]
    assert len(dt_rows) == 2
    assert sorted(dt_rows["dt"]) == pytest.approx(sorted(r["params"]["dt_s"] for r in others.values()))
    # different data, so different likelihoods (a relabel would repeat the measured row)
    assert not np.isclose(dt_rows["log_likelihood"], sens.loc["measured", "log_likelihood"]).any()
    assert cal.units.dt == pytest.approx(info["dt_s"]) and cal.shell["dt"] == pytest.approx(info["dt_s"])
    bare = calibrate_hopper([main], seed=0, members=1, n_bootstrap=0, steps=200, observation="direct")
    assert not bare.sensitivity["change"].str.startswith("dt").any()
    assert any("dt was not varied" in c for c in bare.caveats)


def test_draw_regimes_writes_a_png(tmp_path):
    from figures.calibration import draw_regimes

    rec = _fake_record(3.0, np.arange(0.5, 10.0, 1.0))
    reg = hopper_regimes([rec], {"paper": (PAPER, "paper")}, dt=1.0, q_in=4.0, steps=100, members=1, seed=0)
    draw_regimes(reg, tmp_path / "r.png", thresholds={"2/gamma": (5.0, 4.0, None)}, title="t")
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_threshold_from_pooled_shell_model_transitions_covers_the_truth():
    """Pooled over r0 = 3 and 4 dr (jammed start), the shell model's own draws with gamma = 0.4 give a
    threshold interval for D/dr that contains 2/gamma = 5."""
    from comparison.calibrate import fit_p
    from continuum import shell_model as sm

    parts = []
    for i, r0 in enumerate((3.0, 4.0)):
        res = sm.run(r0_over_dr=r0, steps=3000, seed=np.random.SeedSequence(11, spawn_key=(i,)), n_shells=12,
                     initial="jammed", burn_in=100, record_transitions=True, **PAPER)
        parts.append(res.transitions_frame().assign(run=i))
    f = fit_p(pd.concat(parts, ignore_index=True), dr=1.0, rho_max=1.0)
    t = clogging_threshold(f)
    assert t["lo"] <= 5.0 and (t["hi"] is None or 5.0 <= t["hi"])


def test_threshold_verdict_compares_the_widest_stopped_width_with_the_interval():
    from comparison.calibrate.part_hopper import threshold_verdict

    t = clogging_threshold(_fit(0.4, (0.32, 0.5)))                  # 2/gamma = 5 [4, 6.25]
    assert threshold_verdict(t, 5.5)[0] == "consistent"
    assert threshold_verdict(t, 7.0)[0] == "differs"                  # clogs above the interval
    assert threshold_verdict(t, 2.0)[0] == "differs"                  # flows where it should clog
    assert threshold_verdict(t, math.nan)[0] == "no clogging width"
    assert threshold_verdict(clogging_threshold(_fit(50.0, (40.0, None), identified=False)), 2.0)[0] == "not identified"


def test_hopper_side_pools_the_records_of_one_width():
    from comparison.calibrate.part_hopper import hopper_side

    a = _fake_record(2.0, np.array([0.5, 1.5]), duration=4.0)        # steps: 1, 1, 0, 0
    b = _fake_record(2.0, np.array([0.5, 1.5, 2.5, 3.5]), duration=4.0)
    c = _fake_record(3.0, np.array([0.5]), duration=2.0)
    side = hopper_side([a, b, c], dt=1.0).set_index("D_over_dr")
    assert side.loc[2.0, "hopper_stopped_fraction"] == pytest.approx(2 / 8)
    assert side.loc[2.0, "hopper_time"] == 8.0 and side.loc[3.0, "hopper_mean_outflow"] == pytest.approx(0.5)


@pytest.mark.slow
def test_hopper_part_quick_scale_end_to_end(tmp_path):
    """The study's hopper part at quick scale (~1 min): sampled at the measured dt, dt rows
    re-extracted, the regime scan. Clogging known from the hopper study (granular notes, Zuriguel):
    the narrowest orifice stops most of the time, D = 6 d never; the fitted shell model has that trend."""
    from comparison.studies import calibration as c
    from comparison.calibrate.part_hopper import hopper_part

    files: list[str] = []
    md, summ, widths = hopper_part(tmp_path, c.SCALES["quick"], 2006, files, lambda f, m: None)
    for f in ("calibration_hopper_regimes.csv", "calibration_hopper_regimes.png", "calibration_hopper_threshold.csv",
              "calibration_hopper_ratio_widths.csv", "calibration_hopper_sensitivity_direct.csv"):
        assert f in files and (tmp_path / f).exists()
    assert abs(summ["dt"]["dt_s"] - summ["dt"]["pilot"]) <= 0.01 + 1e-9      # whole read-outs of 0.02
    sens = pd.DataFrame(summ["sensitivity_direct"]).set_index("change")
    assert sorted(sens.loc[sens.index.str.startswith("dt x"), "dt"] / summ["dt"]["dt_s"]) == pytest.approx([0.8, 1.2],
                                                                                                       abs=0.03)
    reg = pd.DataFrame(summ["regimes"])
    hop = reg.drop_duplicates("D_over_dr").set_index("D_over_dr")
    assert hop.loc[1.5, "hopper_stopped_fraction"] > 0.5 and hop.loc[6.0, "hopper_stopped_fraction"] < 0.05
    assert hop.loc[1.5, "nokick_stopped_fraction"] >= hop.loc[1.5, "hopper_stopped_fraction"] - 0.05
    for fit in ("gap", "direct"):
        sh = reg[reg["fit"] == fit].set_index("D_over_dr")["shell_stopped_fraction"]
        assert sh.loc[1.5] > sh.loc[6.0] + 0.5
    assert set(summ["threshold"]) == {"gap", "direct"}
    ratio = widths[widths["parameter"] == "avalanche_ratio"]
    assert len(ratio) == 4 and ratio["rel_width"].iloc[-1] < ratio["rel_width"].iloc[0]


@pytest.fixture(scope="module")
def flowing_d6():
    from discrete import hopper

    return hopper.run(orifice_width=6.0, duration=40.0, seed=3, n_particles=600, width=30.0, check_every=2,
                      dt_s=0.4, n_shells=6)


def test_exits_are_counted_at_the_orifice_line_and_follow_eq_eleven(flowing_d6):
    # issue 23: counted at the exit depth (1.5 d below the orifice, ~one sampling step later, with a
    # jitter), exits per step did not grow with the exit half-disc's occupancy ("slope ~ 0: the orifice
    # passes a fixed number per step"); counted where the disks cross the orifice they do, at eq.
    # eleven's rate 4 dr / (pi r0) = 0.42
    from comparison.calibrate.crossval import passage_times
    from comparison.calibrate.crossval import exit_rule_test
    from comparison.columns import ORIFICE_TIME

    r = flowing_d6
    ev = r.events
    lag = ev["t"] - ev[ORIFICE_TIME]
    assert ev[ORIFICE_TIME].notna().all() and (lag >= 0).all()
    assert 0.2 < lag.mean() < 0.8  # the free fall through 1.5 d
    sh = r.shells[r.shells["t"] >= 10.0]
    at_line = exit_rule_test(sh, passage_times(ev), dt=0.4, r0_over_dr=3.0, seed=1, n_resamples=299)
    at_depth = exit_rule_test(sh, ev["t"].to_numpy(), dt=0.4, r0_over_dr=3.0, seed=1, n_resamples=299)
    assert at_line.slope_ci[0] <= at_line.kappa_eleven <= at_line.slope_ci[1], at_line.text()
    assert at_line.slope_ci[0] > 0.1
    assert not (at_depth.slope_ci[0] <= at_depth.kappa_eleven <= at_depth.slope_ci[1])
