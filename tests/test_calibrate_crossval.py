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
    assert j["schema_version"] == 1 and set(j["parameters"]) == {"beta", "gamma", "epsilon"}
    # the measured units are physical: a body 0.25-0.6 m, a walking speed 0.3-2 m/s
    assert 0.25 < c.units.dr < 0.6 and 0.3 < c.units.v_free < 2.0
    assert c.fit.n_obs > 500
    q = set(c.comparison.table["quantity"])
    assert {"avalanche mean size", "stopped fraction", "evacuation time (steps)"} <= q
    assert set(c.comparison.table["verdict"]) <= {"consistent", "differs", "inconclusive"}
    import json
    json.dumps(j, allow_nan=False, default=str)
