"""The capacity fit's tools (issue 18): ranking noise, the design frontier, body sizes per series,
the body-size elasticity, the reference sets."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.studies import capacity as C
from figures.capacity import pareto_front

ROOMS = ("r1", "r2")


def _runs(obj_by_point: dict[int, np.ndarray]) -> pd.DataFrame:
    """Runs whose per-seed objective over the two rooms is obj (split as cap_err^2 in room r1)."""
    rows = []
    for pi, obj in obj_by_point.items():
        for m, o in enumerate(obj):
            rows.append(dict(point=pi, room="r1", member=m, cap_err=math.sqrt(o), nt_rel=0.0, capacity_sim=1.0,
                             A=float(pi), B=0.1))
            rows.append(dict(point=pi, room="r2", member=m, cap_err=0.0, nt_rel=0.0, capacity_sim=1.0,
                             A=float(pi), B=0.1))
    return pd.DataFrame(rows)


def test_ranking_noise_separates_a_consistent_gap_and_ties_a_noisy_one():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.01, 0.03, 16)
    # point 1 is worse by exactly 0.01 on every seed (paired SE 0): separated;
    # point 2 is worse by 0.0005 +- 0.004 (paired SE 0.001): tied at 2 SE
    runs = _runs({0: base, 1: base + 0.01, 2: base + 0.0005 + 0.004 * (-1.0) ** np.arange(16)})
    r = C.ranking_noise(runs, ROOMS)
    assert r["members"] == 16 and r["n_candidates"] == 3
    tab = C.point_table(runs, ROOMS)
    assert list(tab.point) == [0, 2, 1]
    assert r["best_objective"] == pytest.approx(np.mean(np.sqrt(base)) ** 2, rel=1e-9)
    assert r["gap_to_runner_up"] == pytest.approx(0.0005, rel=1e-9)
    assert r["gap_se"] == pytest.approx(0.004 * math.sqrt(16 / 15) / 4, rel=1e-9)
    assert r["n_tied"] == 1


def test_ranking_noise_of_identical_points_is_a_tie():
    base = np.linspace(0.01, 0.02, 8)
    r = C.ranking_noise(_runs({0: base, 1: base.copy()}), ROOMS)
    assert r["n_tied"] == 1 and r["gap_to_runner_up"] == pytest.approx(0.0, abs=1e-9)


def test_pareto_front_keeps_the_undominated_points():
    x = np.array([0.1, 0.2, 0.05, 0.3, 0.15])
    y = np.array([0.05, 0.01, 0.2, 0.005, 0.04])
    f = pareto_front(x, y)
    assert list(f) == [2, 0, 4, 1, 3]
    x2 = np.array([0.1, 0.2])
    assert list(pareto_front(x2, np.array([0.1, 0.2]))) == [0]  # the second is dominated


def test_design_summary_offsets_local_points_and_prefers_refined_rows():
    g = _runs({0: np.array([0.04]), 1: np.array([0.09])})
    loc = _runs({0: np.array([0.01])})
    ref = _runs({1: np.array([0.04, 0.04, 0.04])})
    d = C.design_summary({"global": g, "local": loc, "refine": ref}, form="circular")
    assert sorted(d.point.unique()) == [0, 1, 2]
    row = d[(d.point == 1) & (d.room == "r1")].iloc[0]
    assert row.stage == "refine" and row.members == 3 and row.cap_err == pytest.approx(0.2)
    assert d[(d.point == 2) & (d.room == "r1")].cap_err.iloc[0] == pytest.approx(0.1)
    f = C.frontier_table(d.assign(nt_rel=[0.03, 0.0, 0.02, 0.0, 0.01, 0.0]))
    r1 = f[f.room == "r1"].iloc[0]
    # |cap_err| 0.2, 0.2, 0.1: one point within 10 %, whose N(t) error is the best_nt_rel
    assert r1.points == 3 and r1.within_cap_goal == 1


def test_elasticity_of_a_power_law_is_its_exponent():
    rows = [dict(scale=s, member=m, capacity_sim=2.0 * s ** -1.5 * (1 + 0.01 * m)) for s in (0.9, 1.0, 1.1)
            for m in range(4)]
    slope, se = C.elasticity(pd.DataFrame(rows))
    assert slope == pytest.approx(-1.5, abs=1e-9) and se == pytest.approx(0.0, abs=1e-9)


def test_one_series_has_one_body_range():
    w40, w30 = "wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0"
    pooled = C.series_bodies(w40)
    assert C.series_bodies(w30) == pooled
    a, b = C.body_diameters(w40), C.body_diameters(w30)
    # the pooled quantiles lie between the two runs' own (measured 0.215-0.265, 0.225-0.277, 0.243-0.293 m)
    assert b[0] <= pooled[0] <= a[0] and b[1] <= pooled[1] <= a[1]
    assert C.series_bodies("ao_300") == C.body_diameters("ao_300")


def test_johansson_reference_converts_their_acceleration_to_our_newtons():
    p = C.JOHANSSON2007
    assert p["A"] == pytest.approx(80 * 0.11 * math.exp(-0.35 / 0.84), rel=1e-3)
    assert "elliptical" in p["effects"] and "anisotropy" in p["effects"]
    assert set(C.REFERENCES) == {"paper", "johansson2007", "issue9"}


def test_fit_search_refuses_an_unknown_form():
    with pytest.raises(ValueError, match="form"):
        C.fit_search(form="square", n_global=1)
