"""Analysis helpers of the evacuation study on synthetic data with known answers, and a smoke
test of the study end to end."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.records.replay import _seg_dist, experiment_setup, push_from_walls
from comparison.analysis import evacuation as an
from comparison.studies import evacuation as ev


def _table(means: dict[float, float], members=4, sd=1.0, seed=0):
    rng = np.random.default_rng(seed)
    res, keys = [], []
    for v, m in means.items():
        for i in range(members):
            T = m + sd * rng.standard_normal()
            res.append({"t": np.linspace(1.0, T, 50), "wall_s": 0.1})
            keys.append({"v0": v, "member": i, "seed": i})
    return an.evacuation_table(res, keys, n=50, duration=500.0)


def test_evacuation_table_columns_and_censoring():
    res = [{"t": np.array([3.0, 1.0, 2.0]), "wall_s": 0.5}, {"t": np.array([1.0, 4.0]), "wall_s": 0.5}]
    keys = [{"v0": 1.0, "member": 0, "seed": 9}, {"v0": 1.0, "member": 1, "seed": 10}]
    t = an.evacuation_table(res, keys, n=3, duration=100.0)
    assert list(t.columns) == list(an.EVAC_COLUMNS)
    assert t["evac_time_s"].tolist() == [3.0, 100.0]       # second run: only 2 of 3 left
    assert t["censored"].tolist() == [False, True]
    assert t["flow_per_s"].tolist() == pytest.approx([1.0, 1 / 3])


def test_minimum_verdict_finds_an_interior_minimum():
    t = _table({0.6: 60, 1.0: 45, 1.5: 40, 2.5: 48, 5.0: 70}, members=4, sd=1.0)
    mv = an.minimum_verdict(t, seed=1)
    assert mv.v0_star == 1.5
    assert mv.interior and mv.rises_at_high
    assert mv.boot_interior == 1.0
    assert mv.ratio_high == pytest.approx(70 / 40, rel=0.05)
    assert "interior minimum" in mv.text


def test_minimum_verdict_refuses_a_monotone_or_noisy_curve():
    mono = an.minimum_verdict(_table({0.6: 80, 1.0: 60, 2.0: 50, 5.0: 40}), seed=1)
    assert mono.v0_star == 5.0 and not mono.interior
    noisy = an.minimum_verdict(_table({0.6: 50, 1.0: 49, 2.0: 48.5, 5.0: 50}, sd=5.0), seed=1)
    assert not noisy.interior  # a dip smaller than the seed scatter is no minimum
    with pytest.raises(ValueError, match="at least 3"):
        an.minimum_verdict(_table({1.0: 50, 2.0: 40}))


def _events(lapse_sampler, runs=3, n=400, seed=0):
    rng = np.random.default_rng(seed)
    parts = []
    for r in range(runs):
        t = np.cumsum(lapse_sampler(rng, n))
        parts.append(pd.DataFrame({"run": r, "particle": np.arange(n), "t": t}))
    return pd.concat(parts, ignore_index=True)


def test_intermittency_separates_pareto_clogging_from_exponential_flow():
    clog = _events(lambda rng, n: 0.2 * (rng.pareto(0.6, n) + 1.0))   # alpha = 1.6 <= 2
    flow = _events(lambda rng, n: rng.exponential(0.5, n))             # light tail
    a = an.intermittency(clog, t_clog=1.0, seed=3)
    b = an.intermittency(flow, t_clog=1.0, seed=3)
    assert a["row"]["verdict"] == "clogged"
    assert a["row"]["alpha"] == pytest.approx(1.6, abs=0.25)
    assert b["row"]["alpha"] > 2.5 and b["row"]["verdict"] == "flowing"
    assert a["row"]["n_lapses"] == 3 * 399


def test_intermittency_burst_sizes_match_a_designed_geometric_law():
    rng = np.random.default_rng(5)
    parts = []
    for r in range(4):  # bursts of geometric size (mean 5) separated by 3 s clogs, 0.1 s inside
        sizes = rng.geometric(0.2, 120)
        lap = np.concatenate([np.r_[3.0, np.full(s - 1, 0.1)] for s in sizes])
        t = np.cumsum(lap)
        parts.append(pd.DataFrame({"run": r, "particle": np.arange(t.size), "t": t}))
    out = an.intermittency(pd.concat(parts, ignore_index=True), t_clog=1.0, n_resamples=99, seed=2)
    assert out["row"]["n_bursts"] == 4 * 118       # first and last of each run are censored
    assert out["row"]["burst_lo"] < 5.0 < out["row"]["burst_hi"]
    assert out["row"]["burst_mean"] == pytest.approx(5.0, rel=0.15)


def test_compare_with_experiment_identity_and_half_rate():
    fps = 25.0
    rng = np.random.default_rng(1)
    exp_t = np.cumsum(np.rint(rng.exponential(0.8, 300) * fps) + 1) / fps
    same = an.compare_with_experiment([exp_t], exp_t, fps=fps, width=0.5, n_resamples=99)
    assert same["flow_rel_err"] == pytest.approx(0.0, abs=1e-12)
    assert same["gap_ratio"] == pytest.approx(1.0) and same["nt_max_dev"] == 0
    assert same["Js_exp"] == pytest.approx(same["J_exp"] / 0.5)
    slow = an.compare_with_experiment([2 * exp_t], exp_t, fps=fps, width=0.5, n_resamples=99)
    assert slow["flow_rel_err"] == pytest.approx(-0.5, abs=1e-9)
    assert slow["gap_ratio"] == pytest.approx(2.0, rel=1e-9)
    assert slow["gap_ratio_lo"] > 1.5 and slow["gap_mean_p"] < 1e-6


def test_flow_gaps_and_n_of_t():
    t = np.array([0.4, 0.0, 0.08, 1.0])
    assert an.flow_of(t) == pytest.approx(3.0)
    assert an.gap_frames(t, 25.0).tolist() == [2, 8, 15]
    assert an.n_of_t(t, [-1, 0.0, 0.5, 2]).tolist() == [0, 1, 3, 4]
    assert an.fit_objective({"a": 1.1, "b": 0.8}, {"a": 1.0, "b": 1.0}) == pytest.approx(0.01 + 0.04)


def test_push_from_walls_keeps_the_clearance():
    walls = [((0.0, 0.0), (4.0, 0.0)), ((0.0, 0.0), (0.0, 4.0))]
    p = np.array([[1.0, 0.05], [0.02, 2.0], [0.1, 0.1], [2.0, 2.0]])
    q = push_from_walls(p, walls, 0.3)
    for a, b in walls:
        d, _ = _seg_dist(q, a, b)
        assert np.all(d >= 0.3 - 1e-9)
    assert np.allclose(q[3], [2.0, 2.0])      # far from walls: unchanged
    assert np.allclose(q[0], [1.0, 0.3])


def test_seeds_are_spawned_streams():
    a = [ev.task_seed(7, 0, i) for i in range(5)]
    assert len(set(a)) == 5 and a == [ev.task_seed(7, 0, i) for i in range(5)]
    assert ev.task_seed(7, 1, 0) not in a


@pytest.mark.parametrize("name,width,fps", [("wuppertal2018_040_c_56_h-", 0.5, 25.0)])
def test_experiment_setup_from_the_recording(name, width, fps):
    s = experiment_setup(name)
    assert s.width_m == width and s.fps == fps
    assert s.ids.size == 75 and np.all(s.entry_t == 0.0)
    assert s.exp_times.size == 75
    for a, b in s.walls:
        d, _ = _seg_dist(s.start_xy, a, b)
        assert d.min() >= 0.25 - 1e-9


def test_study_smoke_end_to_end(tmp_path):
    """A small crowd through every part of the section: files, tables and the verdict keys."""
    sec = ev.reproduce(tmp_path, scale="smoke", seed=3, workers=1)
    assert sec.key == "evacuation" and sec.title == "Evacuation (social force)"
    for f in sec.files:
        assert (tmp_path / f).is_file(), f
    runs = pd.read_csv(tmp_path / "evacuation_faster_is_slower_runs.csv")
    assert len(runs) == 3 * 2 and set(runs["v0"]) == {1.0, 2.0, 5.0}
    assert (runs["n_exited"] <= 25).all()
    exp = pd.read_csv(tmp_path / "evacuation_experiments.csv")
    assert set(exp["source"]) == {"paper", "fitted"}
    assert (exp["J_exp"] - 1.148).abs().max() < 0.01     # the data README's flow
    assert sec.summary["faster_is_slower"]["v0_star"] in (1.0, 2.0, 5.0)
    assert "Verdict" in sec.markdown


def test_minimum_verdict_pairs_the_same_crowds():
    """A crowd effect (+-20 s per member) larger than the rise (5 s): only the paired test over the
    same members sees the minimum; with the members shuffled per speed it is not established."""
    rng = np.random.default_rng(4)
    offs = np.array([-20.0, -5.0, 10.0, 20.0])
    res, keys = [], []
    for v, m in {0.6: 55.0, 1.5: 50.0, 5.0: 55.0}.items():
        for i, o in enumerate(offs):
            T = 100 + m + o + 0.5 * rng.standard_normal()
            res.append({"t": np.linspace(1.0, T, 50), "wall_s": 0.1})
            keys.append({"v0": v, "member": i, "seed": i})
    t = an.evacuation_table(res, keys, n=50, duration=500.0)
    mv = an.minimum_verdict(t, seed=0)
    assert mv.v0_star == 1.5 and mv.interior and "paired rises" in mv.text
    t2 = t.copy()
    t2.loc[t2["v0"] == 5.0, "member"] = t2.loc[t2["v0"] == 5.0, "member"].to_numpy()[::-1] + 10
    assert not an.minimum_verdict(t2, seed=0).interior


def test_accuracy_table_and_recommendation():
    """Known errors: dt_safety 1.0 is 10 % off the finest (0.25), 0.5 is 1 % off; the cheapest
    setting within 5 % is the default 0.5; a failed (blown-up) run disqualifies a setting."""
    res, meta = [], []
    err = {1.0: 0.10, 0.5: 0.01, 0.25: 0.0}
    wall = {1.0: 1.0, 0.5: 2.0, 0.25: 4.0}
    for val in (1.0, 0.5, 0.25):
        for i, base in enumerate((100.0, 120.0, 90.0)):
            T = base * (1 + err[val])
            res.append({"t": np.linspace(0.0, T, 20), "wall_s": wall[val],
                        "diagnostics": {"steps": 10, "dt_mean_s": 0.01}})
            meta.append({"control": "dt_safety", "value": val, "member": i, "seed": i})
    acc = an.accuracy_table(res, meta, n=20, duration=500.0)
    assert list(acc.columns) == list(an.ACC_COLUMNS)
    row = acc.set_index("value")
    assert row.loc[1.0, "evac_err"] == pytest.approx(0.10)
    assert row.loc[1.0, "flow_err"] == pytest.approx(1 / 1.1 - 1)
    assert row.loc[0.5, "wall_ratio"] == pytest.approx(1.0) and row.loc[0.25, "wall_ratio"] == pytest.approx(2.0)
    rec = an.recommend(acc).iloc[0]
    assert rec["cheapest_ok"] == 0.5 and rec["default_ok"]
    assert rec["resolution"] == pytest.approx(0.0, abs=1e-9)   # identical relative errors per seed
    res[3]["failed"] = True                                       # one 0.5 run blew up
    res[3]["t"] = np.zeros(0)
    rec2 = an.recommend(an.accuracy_table(res, meta, n=20, duration=500.0)).iloc[0]
    assert rec2["cheapest_ok"] == 0.25 and not rec2["default_ok"]


def test_dedupe_merges_identical_scalar_tasks_only():
    a = ev.room_task(v0=2.0, seed=5, duration=100.0, dt_safety=0.5)
    b = ev.room_task(v0=2.0, seed=5, duration=100.0, cutoff=2.0)
    c = ev.room_task(v0=2.0, seed=5, duration=100, dt_safety=0.5)   # int duration: the same run
    arr = {"starts": np.zeros((2, 3)), "seed": 1}
    uniq, where = ev._dedupe([a, b, c, arr, dict(arr)])
    assert len(uniq) == 4 and where == [0, 1, 0, 2, 3]


@pytest.mark.slow
def test_faster_is_slower_has_an_interior_minimum():
    """Helbing et al. 2000: 200 people through a 1 m door leave fastest at a moderate desired
    speed. Four crowds at 1, 2 and 5 m/s (about 40 CPU s): T(2 m/s) is below T(1) and T(5) by more
    than the paired 95 % intervals."""
    tasks, meta = ev.fis_tasks((1.0, 2.0, 5.0), 4, seed=2006, duration=600.0)
    res = ev.run_tasks(tasks, workers=2)
    runs = an.evacuation_table(res, meta, n=200, duration=600.0)
    assert not runs["censored"].any()
    mv = an.minimum_verdict(runs, seed=0)
    assert mv.v0_star == 2.0 and mv.interior, mv.text
    assert mv.ratio_high > 1.15


def test_lone_stop_distance_balances_the_jambs_against_the_driving_force():
    # on the axis of a door of half-width h the two jamb vertices push back with
    # 2 A exp((r - d)/B) x/d, d = sqrt(x^2 + h^2); the person stops where that equals m v0/tau
    r, h, A, B, drive = 0.35, 0.5, 2000.0, 0.08, 80.0 * 0.6 / 0.5
    x = an.lone_stop_distance(0.6, radius=r)
    assert 0.0 < x < 1.5

    def back(x):
        d = math.hypot(x, h)
        return 2 * A * math.exp((r - d) / B) * x / d

    # the largest x with back(x) > drive, to the 5 mm grid of the scan
    assert back(x) >= drive and back(x + 0.0051) < drive
    assert math.isnan(an.lone_stop_distance(2.0, radius=r))  # a faster person walks through
    assert math.isnan(an.lone_stop_distance(0.6, radius=0.25))  # so does a slimmer one
