"""Closed forms of the paper (eqs. C, dens, the shock equation) and the planar Riemann solution."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import continuum as C


def test_q_max_r_crit_q_out():
    assert C.q_max() == 0.25
    assert C.q_max(v0=2.0, rho_max=3.0) == pytest.approx(1.5, rel=1e-15)
    # r_crit(Q0) = Q0 / (f pi q_max): Q0 = pi/4 gives 1 in the unit system
    assert C.r_crit(np.pi / 4) == pytest.approx(1.0, rel=1e-15)
    assert C.r_crit(np.pi / 4, f=0.5) == pytest.approx(2.0, rel=1e-15)
    # Q_out = min(Q_in, 2 r0 q_max, f pi r0 q_max); f = 1: 2 r0 q_max < pi r0 q_max
    assert C.q_out(10.0, 0.5) == pytest.approx(0.25, rel=1e-15)
    assert C.q_out(0.1, 0.5) == 0.1
    # f small enough that the funnel's own cross-section limits: f pi < 2
    assert C.q_out(10.0, 1.0, f=0.5) == pytest.approx(0.5 * np.pi * 0.25, rel=1e-15)


def test_rho_stationary_solves_eq_C_on_both_branches():
    Q0 = 0.7
    r = np.linspace(C.r_crit(Q0), 50.0, 1001)
    for branch in ("free", "jammed"):
        rho = C.rho_stationary(r, Q0, branch)
        # eq. C: f pi r rho V(rho) = Q0; closed form, so only round-off (a few 1e-16 relative,
        # amplified near r_crit where the square root is steep: 1e-13 leaves room for that)
        assert np.allclose(np.pi * r * rho * (1 - rho), Q0, rtol=1e-12, atol=0)
    lo = C.rho_stationary(r, Q0, "free")
    hi = C.rho_stationary(r, Q0, "jammed")
    assert np.all(lo <= 0.5) and np.all(hi >= 0.5)
    # at r_crit both branches meet at rho_max/2
    assert lo[0] == pytest.approx(0.5, abs=1e-7) and hi[0] == pytest.approx(0.5, abs=1e-7)


def test_rho_stationary_nan_below_r_crit_without_warnings():
    Q0 = np.pi / 4
    r = np.array([0.0, 0.5, 0.999, 1.0, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rho = C.rho_stationary(r, Q0, "free")
    assert np.isnan(rho[:3]).all()
    assert np.isfinite(rho[3:]).all()
    assert rho[4] == pytest.approx(0.5 * (1 - np.sqrt(0.5)), rel=1e-15)


def test_rho_stationary_units():
    # v0, rho_max scale: rho_+-(r) = rho_max/2 (1 +- sqrt(1 - r_crit/r)), r_crit uses q_max = v0 rho_max / 4
    v0, rm, f, Q0 = 1.34, 5.4, 0.7, 3.0
    rc = C.r_crit(Q0, v0=v0, rho_max=rm, f=f)
    r = 3.0 * rc
    rho = C.rho_stationary(r, Q0, "jammed", v0=v0, rho_max=rm, f=f)
    assert f * np.pi * r * rho * v0 * (1 - rho / rm) == pytest.approx(Q0, rel=1e-13)


def _rk4_shock(R0, Q_in, Q_out, t_end, n):
    """Independent fixed-step RK4 integration of the shock equation (f = v0 = rho_max = 1)."""
    def rhs(R):
        rm = 0.5 * (1 - np.sqrt(1 - C.r_crit(Q_in) / R))
        rp = 0.5 * (1 + np.sqrt(1 - C.r_crit(Q_out) / R))
        return -(Q_in - Q_out) / (np.pi * R * (rm - rp))
    h = t_end / n
    R = R0
    for _ in range(n):
        k1 = rhs(R)
        k2 = rhs(R + 0.5 * h * k1)
        k3 = rhs(R + 0.5 * h * k2)
        k4 = rhs(R + h * k3)
        R += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    return R


def test_shock_position_fig1b_against_independent_rk4_and_notes():
    Q_in = np.pi * 2.8 * 0.1 * 0.9
    Q_out = 0.25
    t = np.array([0.0, 2.0, 8.0, 4.0])
    R = C.shock_position(t, 1.2, Q_in, Q_out)
    assert R[0] == 1.2
    # RK4 with 4000 steps has error ~ h^4 |R''''| ~ 1e-12 here; DOP853 runs at rtol 1e-12
    assert R[2] == pytest.approx(_rk4_shock(1.2, Q_in, Q_out, 8.0, 4000), abs=1e-9)
    assert R[3] == pytest.approx(_rk4_shock(1.2, Q_in, Q_out, 4.0, 4000), abs=1e-9)
    # numerics.md §2.4 [measured]: RK4 (2e5 steps) gives R(8) = 2.24110 (5 decimals printed)
    assert R[2] == pytest.approx(2.24110, abs=6e-6)
    # the queue grows: R increases with t
    assert R[1] < R[3] < R[2]


def test_shock_position_error_when_shock_reaches_no_stationary_radius():
    # Q_in < Q_out: the jam dissolves and the shock moves towards the exit, reaching
    # r_crit(Q_out) = 1.2 / (pi / 4) = 1.528 in finite time
    with pytest.raises(ValueError, match="reaches"):
        C.shock_position([0.0, 100.0], 1.6, 0.2, 1.2)
    with pytest.raises(ValueError, match="R0"):
        C.shock_position([1.0], 0.5, np.pi / 4, 0.25)


def test_riemann_planar_shock_and_fan():
    r = np.linspace(0, 10, 1001)
    # upstream 0.1, downstream 0.3: shock at speed -v0 (1 - 0.4) = -0.6 in r
    rho = C.riemann_planar(r, 2.0, 0.1, 0.3, 5.0)
    assert np.all(rho[r > 5 - 1.2 + 1e-9] == 0.1) and np.all(rho[r < 5 - 1.2 - 1e-9] == 0.3)
    # jam upstream, vacuum downstream: fan between r_c - v0 t and r_c + v0 t, linear
    rho = C.riemann_planar(r, 2.0, 1.0, 0.0, 5.0)
    assert rho[np.searchsorted(r, 5.0)] == pytest.approx(0.5, abs=1e-12)
    assert np.all(rho[r >= 7.0] == 1.0) and np.all(rho[r <= 3.0] == 0.0)


@pytest.mark.parametrize("call, name", [
    (lambda: C.q_max(v0=0.0), "v0"),
    (lambda: C.q_max(rho_max=-1.0), "rho_max"),
    (lambda: C.r_crit(-1.0), "Q0"),
    (lambda: C.r_crit(1.0, f=1.5), "f"),
    (lambda: C.q_out(1.0, 0.0), "r0"),
    (lambda: C.q_out(float("nan"), 1.0), "Q_in"),
    (lambda: C.rho_stationary(1.0, 0.1, "middle"), "branch"),
    (lambda: C.shock_position([-1.0], 2.0, 1.0, 0.5), "t"),
])
def test_bad_input_names_parameter(call, name):
    with pytest.raises(ValueError, match=name):
        call()
