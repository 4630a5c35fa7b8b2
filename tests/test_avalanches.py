"""Avalanche splitting and time lapses: hand-made records with known answers, censoring, and a
round trip through the geometric law (constant stopping probability per step)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comparison.stats.avalanches import (EVENT_COLUMNS, OUTFLOW_COLUMNS, avalanche_sizes, stopped_fraction,
                                   time_lapses)


# ---------------------------------------------------------------- outflow records

def test_outflow_known_split_flag():
    q = [1, 2, 0, 0, 3, 0, 1, 1]
    df = avalanche_sizes(q, censored="flag")
    assert tuple(df.columns) == OUTFLOW_COLUMNS
    assert df["size"].tolist() == [3, 3, 2]
    assert df["steps"].tolist() == [2, 1, 2]
    assert df["start"].tolist() == [0, 4, 6]
    assert df["stop"].tolist() == [2, 5, 8]
    # the first starts at step 0 (record began while flowing), the last runs into the end
    assert df["censored"].tolist() == [True, False, True]


def test_outflow_drop_censored_and_steps_count():
    q = [1, 2, 0, 0, 3, 0, 1, 1]
    df = avalanche_sizes(q)
    assert df["size"].tolist() == [3] and df["start"].tolist() == [4]
    assert not df["censored"].any()
    df = avalanche_sizes([0, 2, 5, 0, 1, 0], count="steps")
    assert df["size"].tolist() == [2, 1] and df["particles"].tolist() == [7, 1]


def test_outflow_bounded_by_stops_is_not_censored():
    df = avalanche_sizes([0, 2, 0, 0, 3, 0, 1, 1, 0], censored="flag")
    assert df["size"].tolist() == [2, 3, 2]
    assert not df["censored"].any()


def test_outflow_threshold_and_continuous():
    # threshold 0.5: steps with 0.2 and 0.5 are stops and their outflow belongs to no avalanche
    q = np.array([0.2, 1.5, 0.7, 0.5, 2.25, 0.2, 0.0])
    df = avalanche_sizes(q, threshold=0.5)
    assert df["size"].tolist() == pytest.approx([2.2, 2.25], abs=1e-12)
    assert df["steps"].tolist() == [2, 1]
    assert stopped_fraction(q, threshold=0.5) == pytest.approx(4 / 7)


def test_outflow_no_avalanche_and_all_flowing():
    df = avalanche_sizes([0, 0, 0], censored="flag")
    assert len(df) == 0 and tuple(df.columns) == OUTFLOW_COLUMNS
    df = avalanche_sizes([1, 1, 1], censored="flag")
    assert df["size"].tolist() == [3] and df["censored"].tolist() == [True]
    assert len(avalanche_sizes([1, 1, 1])) == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=1, max_size=60), st.integers(0, 2))
def test_outflow_conservation(q, threshold):
    """Every particle leaves either in an avalanche or in a stop step; runs are maximal."""
    q = np.asarray(q)
    df = avalanche_sizes(q, threshold=threshold, censored="flag")
    in_stops = q[q <= threshold].sum()
    assert df["particles"].sum() + in_stops == q.sum()
    assert df["steps"].sum() == np.sum(q > threshold)
    # consecutive avalanches are separated by at least one stop step
    assert np.all(df["start"].to_numpy()[1:] > df["stop"].to_numpy()[:-1])


def test_geometric_round_trip_constant_stop_probability():
    """A stop with probability c in each step, independently, gives avalanche durations that are
    geometric with p = c (Tang et al.'s constant jamming probability), mean 1/c."""
    rng = np.random.default_rng(np.random.SeedSequence(11))
    c = 0.1
    q = (rng.random(200_000) > c).astype(int)
    df = avalanche_sizes(q, count="steps")
    n = len(df)
    se = np.sqrt(1 - c) / c / np.sqrt(n)  # SD of a geometric / sqrt(n)
    assert abs(df["size"].mean() - 1 / c) < 4 * se  # 4 SE: false failure ~6e-5


# ---------------------------------------------------------------- event records

def test_events_known_split():
    t = [9.5, 0, 0.1, 0.2, 5, 5.1, 9, 20]  # unsorted on purpose
    df = avalanche_sizes(event_times=t, t_clog=1.0, censored="flag")
    assert tuple(df.columns) == EVENT_COLUMNS
    assert df["size"].tolist() == [3, 2, 2, 1]
    assert df["start"].tolist() == [0, 5, 9, 20]
    assert df["stop"].tolist() == [0.2, 5.1, 9.5, 20]
    assert df["first_event"].tolist() == [0, 3, 5, 7]
    assert df["clog_before"].iloc[1:].tolist() == pytest.approx([4.8, 3.9, 10.5])
    assert np.isnan(df["clog_before"].iloc[0])
    assert df["censored"].tolist() == [True, False, False, True]
    assert avalanche_sizes(event_times=t, t_clog=1.0)["size"].tolist() == [2, 2]


def test_events_lapse_equal_to_t_clog_is_not_a_clog():
    df = avalanche_sizes(event_times=[0.0, 1.0, 2.0, 3.5], t_clog=1.0, censored="flag")
    assert df["size"].tolist() == [3, 1]


def test_events_observation_window_uncensors():
    t = [2.0, 2.1, 5.0, 5.1]
    df = avalanche_sizes(event_times=t, t_clog=1.0, t_start=0.0, t_end=7.0)
    assert df["size"].tolist() == [2, 2]
    # a window ending within t_clog of the last exit leaves it censored
    df = avalanche_sizes(event_times=t, t_clog=1.0, t_start=0.0, t_end=5.5)
    assert df["size"].tolist() == [2]


def test_time_lapses_sorted_with_ties():
    assert time_lapses([3.0, 1.0, 1.0, 2.5]).tolist() == [0.0, 1.5, 0.5]


# ---------------------------------------------------------------- validation

@pytest.mark.parametrize("kwargs, match", [
    (dict(), "exactly one"),
    (dict(outflow=[1, 2], event_times=[1, 2]), "exactly one"),
    (dict(outflow=[1, -1]), "outflow must be >= 0"),
    (dict(outflow=[1, np.nan]), "finite"),
    (dict(outflow=[[1, 2]]), "1-D"),
    (dict(outflow=[1, 2], threshold=-1), "threshold"),
    (dict(outflow=[1, 2], censored="keep"), "censored"),
    (dict(outflow=[1, 2], count="grains"), "count"),
    (dict(outflow=[1, 2], t_clog=1.0), "t_clog"),
    (dict(event_times=[1, 2]), "t_clog is required"),
    (dict(event_times=[1, 2], t_clog=0), "t_clog"),
    (dict(event_times=[1, 2], t_clog=1, threshold=1), "threshold applies"),
    (dict(event_times=[1, 2], t_clog=1, t_start=5), "t_start"),
    (dict(event_times=[], t_clog=1), "at least 1"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        avalanche_sizes(**kwargs)


def test_time_lapses_needs_two_events():
    with pytest.raises(ValueError, match="event_times needs at least 2"):
        time_lapses([1.0])


# ---------------------------------------------------------------- threshold sensitivity

def test_poisson_exits_give_geometric_bursts():
    """Exits as a Poisson process of rate 1: each lapse is a clog with probability
    c = exp(-t_clog), independently, so burst sizes are geometric with mean exp(t_clog)
    (Nicolas & Touloupas 2018: exponential bursts are what a Poisson process predicts)."""
    from comparison.stats.avalanches import t_clog_scan
    rng = np.random.default_rng(np.random.SeedSequence(12))
    t = np.cumsum(rng.exponential(1.0, size=200_000))
    scan = t_clog_scan(t, t_clog_values=[0.5, 1.0, 2.0])
    for row in scan.itertuples():
        c = np.exp(-row.t_clog)
        se = np.sqrt(1 - c) / c / np.sqrt(row.n_avalanches)
        assert abs(row.mean_size - 1 / c) < 4 * se, row
        # fraction of time in lapses > t_c: E[X; X > t_c] / E[X] = (1 + t_c) exp(-t_c)
        assert row.clogged_fraction == pytest.approx((1 + row.t_clog) * c, abs=0.01)
    assert scan["n_censored"].tolist() == [2, 2, 2]
    assert tuple(scan.columns) == ("t_clog", "n_avalanches", "n_censored", "mean_size", "n_clogs",
                                   "clogged_fraction")


def test_t_clog_scan_bad_values():
    from comparison.stats.avalanches import t_clog_scan
    with pytest.raises(ValueError, match="t_clog_values"):
        t_clog_scan([0.0, 1.0, 2.0], t_clog_values=[1.0, 0.0])


def test_outflow_variation_closed_form():
    from comparison.stats.avalanches import outflow_variation
    # outflow 0 or 2 with equal frequency: mean 1, SD 1
    assert outflow_variation([0, 2, 0, 2]) == pytest.approx(1.0)
    assert outflow_variation([3, 3, 3]) == 0.0
    assert np.isnan(outflow_variation([0, 0]))
    # Bernoulli(a) outflow: CV = sqrt((1 - a) / a)
    rng = np.random.default_rng(13)
    a = 0.2
    q = (rng.random(100_000) < a).astype(float)
    assert outflow_variation(q) == pytest.approx(np.sqrt((1 - a) / a), rel=0.02)  # SE ~0.6 %


def test_avalanches_by_run_splits_each_run_alone():
    from comparison.stats.avalanches import avalanches_by_run
    events = pd.DataFrame({"run": [1, 1, 1, 1, 0, 0, 0, 0, 0],
                           "particle": range(9),
                           "t": [0.0, 0.1, 5.0, 9.0, 0.0, 3.0, 3.2, 3.3, 8.0]})
    df = avalanches_by_run(events, t_clog=1.0, censored="flag")
    assert df.columns[0] == "run"
    assert df["run"].tolist() == [0, 0, 0, 1, 1, 1]
    assert df["size"].tolist() == [1, 3, 1, 2, 1, 1]
    assert df["censored"].tolist() == [True, False, True, True, False, True]
    kept = avalanches_by_run(events, t_clog=1.0)
    assert kept["size"].tolist() == [3, 1]
    with pytest.raises(ValueError, match="missing columns"):
        avalanches_by_run(events.drop(columns="run"), t_clog=1.0)


# ---------------------------------------------------------------- t_clog from the data

def _mixture(seed, n_flow=5000, flow_mean=0.2, arrests=None):
    rng = np.random.default_rng(seed)
    flow = rng.exponential(flow_mean, n_flow)
    return flow, arrests(rng)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_choose_t_clog_finds_the_gap_of_a_known_mixture(seed):
    from comparison.stats.avalanches import choose_t_clog
    # flowing lapses exponential, mean 0.2 (largest of 5000 ~ 0.2 ln 5000 = 1.7); 100 arrests
    # log-uniform in [3, 100]: every threshold in (max flow, min arrest) is right, and the chosen one
    # must lie in that empty interval and give exactly the 100 arrests as clogs
    flow, arr = _mixture(seed, arrests=lambda r: 10 ** r.uniform(np.log10(3.0), 2.0, 100))
    ch = choose_t_clog(np.r_[flow, arr])
    assert ch.method == "gap" and ch.clear_gap
    assert flow.max() < ch.t_clog < arr.min()
    assert ch.n_above == 100 and ch.gap == (flow.max(), arr.min())
    assert ch.valley_ratio < 0.5 and ch.quantile == pytest.approx(5000 / 5100)
    assert all(0 <= lv <= 1 for lv, _ in ch.quantiles)


def test_choose_t_clog_caps_at_the_protocols_detector():
    from comparison.stats.avalanches import choose_t_clog
    flow, arr = _mixture(4, arrests=lambda r: 5.0 + r.exponential(3.0, 300))
    ch = choose_t_clog(np.r_[flow, arr])
    assert flow.max() < ch.t_clog < 5.0 and ch.n_above == 300 and not ch.capped
    capped = choose_t_clog(np.r_[flow, arr], t_max=1.0)
    assert capped.t_clog == 1.0 and capped.capped and capped.t_max == 1.0


def test_choose_t_clog_flags_a_record_without_gap():
    from comparison.stats.avalanches import choose_t_clog
    # a pure exponential (Poisson) flow has no second mode: the fallback is the largest lapse n
    # exponential lapses of the flowing mean give, mean * ln n (from the median, mean = median/ln 2)
    x = np.random.default_rng(5).exponential(0.2, 5000)
    ch = choose_t_clog(x)
    assert ch.method == "poisson_bound" and not ch.clear_gap and np.isnan(ch.valley_ratio)
    assert ch.t_clog == pytest.approx(np.median(x) / np.log(2) * np.log(x.size))
    assert ch.t_clog == pytest.approx(0.2 * np.log(5000), rel=0.05)  # median SE ~2 % at n = 5000
    assert ch.n_above <= 5  # P(one lapse > mean ln n) ~ 1/n each: ~1 expected


def test_choose_t_clog_splits_a_power_law_arrest_tail_from_the_flow():
    from comparison.stats.avalanches import avalanche_sizes, choose_t_clog
    # arrests with a Pareto tail (alpha = 1.8, from 3) after flowing bursts of geometric size (mean
    # 20): the chosen threshold recovers the bursts exactly (the flowing lapses stay below 2.2)
    rng = np.random.default_rng(6)
    n_av = 300
    sizes = rng.geometric(1 / 20, n_av)
    gaps = 3.0 * (1 - rng.random(n_av)) ** (-1 / 0.8)
    lap = []
    for s, g in zip(sizes, gaps):
        lap.extend(np.minimum(rng.exponential(0.2, s - 1), 2.2))
        lap.append(g)
    t = np.cumsum(np.r_[0.0, lap])
    ch = choose_t_clog(np.diff(t))
    assert ch.clear_gap and 2.2 <= ch.t_clog < 3.0
    av = avalanche_sizes(event_times=t, t_clog=ch.t_clog, t_start=-10.0)
    assert av["size"].tolist() == sizes[:len(av)].tolist()


def test_choose_t_clog_bad_input():
    from comparison.stats.avalanches import choose_t_clog
    with pytest.raises(ValueError, match="at least 10"):
        choose_t_clog([0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="lapses must be >= 0"):
        choose_t_clog(-np.ones(20))
    with pytest.raises(ValueError, match="bandwidth"):
        choose_t_clog(np.ones(20), bandwidth=2.0)
    with pytest.raises(ValueError, match="max_valley_ratio"):
        choose_t_clog(np.ones(20), max_valley_ratio=1.5)
    with pytest.raises(ValueError, match="t_max"):
        choose_t_clog(np.arange(1, 30.0), t_max=0.0)


def test_outflow_avalanches_match_a_step_by_step_split():
    """The shell model's batch statistics split thousands of short outflow records through the
    arrays behind avalanche_sizes (no table per record): the same sizes as a plain step-by-step loop
    that adds up each flowing run and drops the ones touching either end."""
    from comparison.analysis.shell import outflow_avalanches

    def by_loop(q, th):
        sizes, run, started_at_0, i = [], None, False, 0
        for i, x in enumerate(q):
            if x > th:
                if run is None:
                    run, started_at_0 = 0.0, i == 0
                run += float(x)
            elif run is not None:
                if not started_at_0:
                    sizes.append(run)
                run = None
        # a run still open at the end is censored
        return np.rint(np.array(sizes, float)).astype(np.int64)

    rng = np.random.default_rng(12)
    for trial in range(200):
        # binary fractions: every sum exact, so both routes round the same
        q = rng.choice([0.0, 0.25, 0.75, 1.25, 3.0], size=int(rng.integers(1, 200)), p=[.3, .1, .2, .2, .2])
        if trial % 4 == 0:
            q = np.rint(q).astype(np.int64)
        th = (0.0, 0.5)[trial % 2]
        assert np.array_equal(outflow_avalanches(q, th), by_loop(q, th)), trial
    with pytest.raises(ValueError, match="outflow must be >= 0"):
        outflow_avalanches(np.array([1.0, -1.0]), 0.5)
    with pytest.raises(ValueError, match="threshold"):
        outflow_avalanches(np.array([1.0, 2.0]), -1.0)
