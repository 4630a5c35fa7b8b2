"""Queue front R(t) (comparison.calibrate.queue) against known fronts and the shock law."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate.queue import (FrontRecord, compare_front_speeds, fit_start, front_window, law_front,
                                        midway_threshold, queue_front)


def _shells(front_shells, *, n_shells=20, r0=0.5, dr=0.6, rho_in=2.5, rho_out=0.1, holes=()):
    """Half-annuli with density rho_in in shells 1..k(t) and rho_out beyond (n = rho * area)."""
    rows = []
    for i, k in enumerate(front_shells):
        for s in range(0, n_shells + 1):
            r = r0 if s == 0 else r0 + (s - 1) * dr
            area = np.pi * r0 ** 2 / 2 if s == 0 else np.pi * (r + dr / 2) * dr
            rho = rho_in if (1 <= s <= k and s not in holes) else rho_out
            rows.append({"t": float(i), "shell": s, "r": r, "n": rho * area, "area": area})
    return pd.DataFrame(rows)


def test_queue_front_recovers_a_known_front():
    k = [0, 1, 3, 5, 8, 12]
    fr = queue_front(_shells(k), rho_threshold=1.3)
    expected = [0.5 if kk == 0 else 0.5 + kk * 0.6 for kk in k]
    np.testing.assert_allclose(fr["R"].to_numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(fr["t"].to_numpy(), np.arange(len(k)))


def test_queue_front_gap_bridging_and_threshold_function():
    sh = _shells([10], holes=(4,))
    assert queue_front(sh, rho_threshold=1.3)["R"].iloc[0] == pytest.approx(0.5 + 3 * 0.6)
    assert queue_front(sh, rho_threshold=1.3, max_gap=1)["R"].iloc[0] == pytest.approx(0.5 + 10 * 0.6)
    # midway threshold ~ rho_max/2 far out: rho_in = 2.5 queued, 0.1 free, with rho_max = 2.6
    thr = midway_threshold(1.5, 1.0, v0=1.3, rho_max=2.6)
    assert 1.3 <= float(thr(20.0)) < 1.4
    assert float(thr(0.01)) == pytest.approx(1.3)  # below r_crit: rho_max / 2
    assert queue_front(sh, rho_threshold=thr, max_gap=1)["R"].iloc[0] == pytest.approx(0.5 + 10 * 0.6)
    # a sparse first shell (a shell-model exit shell holding one particle) is bridged too
    sh1 = _shells([6], holes=(1,))
    assert queue_front(sh1, rho_threshold=1.3)["R"].iloc[0] == pytest.approx(0.5)
    assert queue_front(sh1, rho_threshold=1.3, max_gap=1)["R"].iloc[0] == pytest.approx(0.5 + 6 * 0.6)


def test_queue_front_bad_input():
    with pytest.raises(ValueError, match="missing column"):
        queue_front(pd.DataFrame({"t": [0.0]}), rho_threshold=1.0)
    with pytest.raises(ValueError, match="max_gap"):
        queue_front(_shells([1]), rho_threshold=1.0, max_gap=-1)
    with pytest.raises(ValueError, match="never reaches"):
        front_window(pd.DataFrame({"t": [0.0, 1.0], "R": [0.5, 0.5]}), R_lo=2.0, R_hi=5.0)


def test_shell_model_deterministic_limit_follows_the_shock_law():
    """xi = 1 (coordination noise off): eq. min's flux (1 - rho_d) rho_u A is consistent with
    q = rho (1 - rho) (docs/shell_model.md), so a queue fed above the exit's capacity must grow as
    the shock law with the run's own outflow. Tolerances: R is resolved to one shell (dr = 1), so
    the curve may differ from the law by ~1 dr; over a growth of ~30 dr the fitted slope then
    carries ~1/30 of discretisation error: |ratio - 1| < 0.05."""
    from continuum import shell_model as sm

    q_in = 4.0
    run = sm.run(r0_over_dr=3.0, steps=3000, seed=0, variant="paper", coordination_noise=False, q_in=q_in,
                 n_shells=150, burn_in=0, record_occupancy=True)
    q_out = float(run.outflow[500:].mean())
    assert q_out < 0.9 * q_in  # fed above capacity
    fr = queue_front(run.occupancy_frame(), rho_threshold=midway_threshold(q_in, q_out, v0=1.0, rho_max=1.0))
    t1, t2 = front_window(fr, R_lo=13.0, R_hi=130.0)
    assert fr["R"].max() > 40.0
    c = compare_front_speeds([FrontRecord(fr, q_in, q_out)], window=(t1, t2), v0=1.0, rho_max=1.0, n_boot=99, seed=1)
    assert abs(c["ratio"] - 1.0) < 0.05
    sel = fr[(fr["t"] >= t1) & (fr["t"] <= t2)]
    R1 = fit_start(sel, t1=t1, Q_in=q_in, Q_out=q_out, v0=1.0, rho_max=1.0)
    law = law_front(sel["t"].to_numpy(), t1=t1, R1=R1, Q_in=q_in, Q_out=q_out, v0=1.0, rho_max=1.0)
    assert np.max(np.abs(sel["R"].to_numpy() - law)) <= 2.0
    # and a law with a wrong outflow (capacity 2 r0 q_max instead of the measured one) is rejected
    wrong = compare_front_speeds([FrontRecord(fr, q_in, 1.5)], window=(t1, t2), v0=1.0, rho_max=1.0, n_boot=99, seed=1)
    assert wrong["ratio"] < 0.9 and wrong["verdict"] == "differs"


def test_front_speed_interval_bootstraps_whole_runs():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 200.0, 1.0)
    recs = []
    for _ in range(10):
        R = law_front(t, t1=0.0, R1=3.0, Q_in=2.0, Q_out=1.0, v0=1.0, rho_max=1.0) + rng.normal(0, 0.2, t.size)
        recs.append(FrontRecord(pd.DataFrame({"t": t, "R": R}), 2.0, 1.0))
    c = compare_front_speeds(recs, window=(0.0, 199.0), v0=1.0, rho_max=1.0, n_boot=199, seed=0)
    assert c["method"].startswith("bootstrap over 10 runs")
    assert c["ratio_lo"] <= 1.0 <= c["ratio_hi"]
    assert c["ratio_hi"] - c["ratio_lo"] < 0.1
    assert c["verdict"] == "consistent"


def test_few_runs_use_a_t_interval_that_covers():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 100.0, 1.0)
    recs = [FrontRecord(pd.DataFrame({"t": t, "R": law_front(t, t1=0.0, R1=3.0, Q_in=2.0, Q_out=1.0, v0=1.0,
                                                             rho_max=1.0) * rng.normal(1.0, 0.05)}), 2.0, 1.0)
            for _ in range(3)]
    c = compare_front_speeds(recs, window=(0.0, 99.0), v0=1.0, rho_max=1.0, seed=0)
    assert c["method"].startswith("Student t over 3")
    assert c["ratio_lo"] < c["ratio"] < c["ratio_hi"]


def test_queue_density_on_the_jammed_branch_is_one():
    from continuum.analytic import rho_stationary

    from comparison.calibrate.queue import queue_density

    r0, dr, Q, v0, rho_max = 0.5, 0.6, 1.4, 1.3, 2.6
    rows, fronts = [], []
    for i, k in enumerate([4, 6, 8, 10]):
        for s in range(1, 16):
            r = r0 + (s - 1) * dr
            area = np.pi * (r + dr / 2) * dr
            rho = rho_stationary(r + dr / 2, Q, "jammed", v0=v0, rho_max=rho_max) if s <= k else 0.05
            rows.append({"t": float(i), "shell": s, "r": r, "n": rho * area, "area": area})
        fronts.append({"t": float(i), "R": r0 + k * dr})
    sh, fr = pd.DataFrame(rows), pd.DataFrame(fronts)
    d = queue_density(sh, fr, t1=0.0, t2=3.0, Q_out=Q, v0=v0, rho_max=rho_max, dr=dr)
    assert d["ratio"] == pytest.approx(1.0, abs=1e-12)
    # a queue 10 % sparser is reported as such; the shell at the front is left out
    sh2 = sh.assign(n=np.where(sh["n"] / sh["area"] > 1.0, 0.9 * sh["n"], sh["n"]))
    assert queue_density(sh2, fr, t1=0.0, t2=3.0, Q_out=Q, v0=v0, rho_max=rho_max, dr=dr)["ratio"] == \
        pytest.approx(0.9, abs=1e-12)


@pytest.mark.slow
def test_crowd_queue_front_follows_the_shock_law_within_25_percent(tmp_path):
    """The study's crowd part at quick scale (the draining room's calibration, then the fed crowd,
    3 seeds): measured 1.03-1.05 (docs/calibration.md §7); the claim tested is the cross-validation's
    equivalence margin [0.8, 1.25] for the crowd against the law (whole interval), and for the shell
    model with the crowd's fitted p against the law and against the crowd (point estimates)."""
    from comparison.calibrate.part_crowd import crowd_part
    from comparison.studies.calibration import SCALES

    files = []
    _, summ, _ = crowd_part(tmp_path, SCALES["quick"], 2024, files)
    q = summ["queue"]
    assert 0.8 <= q["crowd_vs_law"]["ratio_lo"] and q["crowd_vs_law"]["ratio_hi"] <= 1.25
    assert 0.8 <= q["model_vs_law"]["ratio"] <= 1.25
    assert 0.8 <= q["model_vs_crowd"]["ratio"] <= 1.25
    assert 1.5 <= q["Q_in"] / q["Q_out"] <= 2.2  # fed 1.5-2x above the door's capacity, as designed
    for f in ("calibration_queue.png", "calibration_queue.csv", "calibration_crowd_profile.png"):
        assert f in files and (tmp_path / f).exists()
