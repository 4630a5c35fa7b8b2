"""Depth of the shell model: the inlet-leak law and the open-system default (issue 7)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from continuum import shell_model as sm

EPS, GAMMA = 0.01, 0.4


def test_inlet_leak_is_p_of_a_packed_shell_times_the_area_below():
    R = np.array([3.0, 10.0, 34.0, 124.0, 324.0])
    # independent route: the model's own p at rho = rho_max, times A(R - dr) = pi (R - 1)
    expect = sm.p_unobstructed(np.ones_like(R), R) * math.pi * (R - 1)
    assert np.allclose(sm.inlet_leak(R), expect, rtol=1e-12)
    # linear in R for R >> dr/gamma: slope eps gamma pi / (1 + eps gamma) to 1 %
    slope = np.diff(sm.inlet_leak(np.array([200.0, 400.0])))[0] / 200.0
    assert slope == pytest.approx(EPS * GAMMA * math.pi / (1 + EPS * GAMMA), rel=0.01)
    assert sm.inlet_leak(2.0) == 0.0  # gamma - dr/R < 0: a packed shell there never leaks


@pytest.mark.parametrize("r0,q_in", [(5.0, 4.0), (3.0, 4.0), (8.0, 2.0), (5.0, 0.2)])
def test_open_depth_is_the_smallest_whose_inlet_leak_reaches_the_inflow(r0, q_in):
    n = sm.open_system_n_shells(r0, q_in=q_in)
    base = max(30, math.ceil(2 * r0))
    if n > base:
        assert sm.inlet_leak(r0 + n - 1) >= q_in > sm.inlet_leak(r0 + n - 2)
    else:
        assert sm.inlet_leak(r0 + base - 1) >= q_in
    assert sm.default_n_shells(r0, q_in=q_in) == n


def test_open_depth_defaults():
    assert sm.default_n_shells(5.0) == 320            # Fig. 2: R = 324 dr
    assert sm.default_n_shells(5.0, inflow=False) == 30  # a draining room has no inlet jam
    # the exit caps the throughput at 2 r0 rho_max v0: a huge inflow does not need an infinite depth
    assert sm.default_n_shells(4.0, q_in=1e9) == sm.open_system_n_shells(4.0, q_in=8.0)
    n = sm.default_n_shells(5.0)
    assert sm.default_burn_in(n, 5.0) == 2 * n + sm.OPEN_SYSTEM_BURN_IN
    assert sm.default_burn_in(30, 5.0) == 8156          # shallow: the receding-queue rule, unchanged
    res = sm.run(r0_over_dr=5.0, steps=10, seed=0)
    assert res.params["n_shells"] == 320 and res.params["burn_in"] == 2 * 320 + sm.OPEN_SYSTEM_BURN_IN


@pytest.mark.slow
def test_depth_convergence_to_the_open_limit():
    # ~1-2 min. r0 = 4 and 5 (where 30 shells are inlet-limited): the default depth agrees with a
    # system twice as deep within the combined batch-means CI of the mean outflow and the stopped
    # fraction; 30 shells are off by many CIs (the inlet-leak law). 3 seeds x 4e4 steps.
    from comparison.analysis.shell import summarize_convergence
    from comparison.studies import shell as st

    batches, cost, runs = st.depth_convergence(seed=4, r0_grid=[4.0, 5.0], depths=[30, None, 640], members=3,
                                               steps=40_000)
    summ = summarize_convergence(batches, cost, limit="640").set_index(["depth", "r0_over_dr"])
    for r0 in (4.0, 5.0):
        o, d, s = summ.loc[("open", r0)], summ.loc[("640", r0)], summ.loc[("30", r0)]
        for col in ("mean_outflow", "stopped_fraction"):
            tol = math.hypot(o[col + "_ci"], d[col + "_ci"])
            # 1.5 x the combined 95 % CI: two statistics x two r0 tested at once
            assert abs(o[col] - d[col]) <= 1.5 * tol, (r0, col, o[col], d[col], tol)
        assert abs(s.mean_outflow - d.mean_outflow) > 5 * math.hypot(s.mean_outflow_ci, d.mean_outflow_ci)
        # and the shallow value is the inlet leak (R = r0 + 29)
        assert s.mean_outflow == pytest.approx(sm.inlet_leak(r0 + 29), rel=0.06)
    # batch means valid in the limit: batches of 2000 steps >> tau_int
    assert (summ.loc["open"].tau_int < 2000 / 10).all()


def test_adaptive_depths_run_only_where_the_shallower_depth_has_not_converged():
    # r0 = 2: no outflow at any depth (within at 30 shells); r0 = 5: 30 shells are inlet-limited
    # (the leak law: 0.4 against ~1.6 per step), so only there is 40 needed. The points run must be
    # the full grid's own numbers (same seeds), and the converged-depth table the same.
    from comparison.analysis.shell import converged_depths, summarize_convergence
    from comparison.studies import shell as st

    kw = dict(seed=3, r0_grid=[2.0, 5.0], depths=[30, 40, None], members=2, steps=3000, workers=1)
    full = st.depth_convergence(**kw)
    adap = st.depth_convergence(**kw, adaptive_from=40, limit="open")
    fb, ab = full[0], adap[0]
    assert sorted(set(zip(ab.depth, ab.r0_over_dr))) == [("30", 2.0), ("30", 5.0), ("40", 5.0), ("open", 2.0),
                                                         ("open", 5.0)]
    assert list(dict.fromkeys(ab.depth)) == ["30", "40", "open"]  # the tables keep the order of depths
    keep = fb[~((fb.depth == "40") & (fb.r0_over_dr == 2.0))].reset_index(drop=True)
    assert keep.equals(ab)
    assert adap[1].set_index("depth").runs.to_dict() == {"30": 4, "40": 2, "open": 4}
    order = ["30", "40", "open"]
    cf = converged_depths(summarize_convergence(fb, full[1], limit="open"), order)
    ca = converged_depths(summarize_convergence(ab, adap[1], limit="open"), order)
    assert cf.equals(ca) and ca.set_index("r0_over_dr").mean_outflow[2.0] == 30.0
    with pytest.raises(ValueError, match="limit"):
        st.depth_convergence(**dict(kw, depths=[30, 40]), adaptive_from=40, limit="open")
