"""Velocity-density relations: Greenshields, Weidmann, user callables; numeric rho_+-."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

import continuum as C
from continuum import kernels as K


def test_greenshields_demand_supply():
    fd = C.greenshields(v0=2.0, rho_max=4.0)
    assert fd.rho_c == 2.0 and fd.q_max == 2.0 and fd.wave_speed == 2.0
    rho = np.linspace(0, 4, 9)
    q = 2.0 * rho * (1 - rho / 4)
    assert np.allclose(fd.q(rho), q, atol=1e-15)
    assert np.allclose(fd.demand(rho), np.where(rho <= 2, q, 2.0), atol=1e-15)
    assert np.allclose(fd.supply(rho), np.where(rho >= 2, q, 2.0), atol=1e-15)
    # compiled path agrees with numpy (same closed form)
    for x in rho:
        assert K.demand(x, fd.kind, fd.params, fd.table) == pytest.approx(float(fd.demand(x)), abs=1e-15)
        assert K.supply(x, fd.kind, fd.params, fd.table) == pytest.approx(float(fd.supply(x)), abs=1e-15)
    # exactly zero at the jam density (no negative supply from round-off)
    assert K.supply(4.0, fd.kind, fd.params, fd.table) == 0.0


def test_weidmann_properties():
    fd = C.weidmann()
    assert fd.V(0.0) == pytest.approx(1.34, rel=1e-15)
    assert fd.V(5.4) == 0.0
    # independent capacity density: root of q'(rho) = 0 (brentq on a central difference)
    dq = lambda x: (fd.q(x + 1e-7) - fd.q(x - 1e-7)) / 2e-7
    rc = optimize.brentq(lambda x: float(dq(x)), 0.5, 5.0, xtol=1e-12)
    # minimize_scalar locates a flat maximum to ~sqrt(eps) relative in x: 1e-6 is safe
    assert fd.rho_c == pytest.approx(rc, rel=1e-6)
    assert fd.q_max == pytest.approx(float(fd.q(rc)), rel=1e-12)
    # Weidmann's capacity is about 1.2 persons/(m s) near 1.75 persons/m^2 (literature: 1.22 at 1.75)
    assert 1.1 < fd.q_max < 1.35 and 1.5 < fd.rho_c < 2.0
    # wave-speed bound equals v0 (|q'(rho_max)| = v0 gamma / rho_max = 0.47 < v0)
    assert fd.wave_speed == pytest.approx(1.34, rel=1e-6)


def test_tabulated_kernel_flux_matches_exact_q():
    fd = C.weidmann()
    rho = np.linspace(0, fd.rho_max, 10007)
    got = np.array([K.flux_q(x, fd.kind, fd.params, fd.table) for x in rho])
    # linear interpolation error <= max|q''| h^2 / 8; h = 1.9/4096 and |q''| < 3 here -> < 1e-7
    assert np.max(np.abs(got - fd.q(rho))) < 1e-7 * fd.q_max
    dem = np.array([K.demand(x, fd.kind, fd.params, fd.table) for x in rho])
    sup = np.array([K.supply(x, fd.kind, fd.params, fd.table) for x in rho])
    assert np.all(np.diff(dem) >= 0) and np.all(np.diff(sup) <= 0)  # monotone: Godunov flux stays monotone
    assert dem[-1] == fd.q_max and sup[0] == fd.q_max and sup[-1] == 0.0 and dem[0] == 0.0


def test_numeric_stationary_matches_greenshields_closed_form():
    fd = C.from_callable(lambda rho: 1.0 - rho, rho_max=1.0)
    assert fd.kind == C.fundamental.KIND_TABULATED
    assert fd.rho_c == pytest.approx(0.5, abs=1e-6)
    assert fd.q_max == pytest.approx(0.25, rel=1e-12)
    r = np.linspace(0.9, 30, 300)
    Q0 = np.pi / 4
    for branch in ("free", "jammed"):
        num = fd.rho_stationary(r, Q0, branch)
        ex = C.rho_stationary(r, Q0, branch)
        ok = np.isfinite(ex)
        assert np.array_equal(ok, np.isfinite(num))
        # bisection to round-off in rho; near r_crit the branches meet with infinite slope
        # dq/drho -> 0, where a q error of 1e-16 moves rho by ~1e-8: 1e-7 covers that
        assert np.allclose(num[ok], ex[ok], atol=1e-7)
        far = r > 1.5
        assert np.allclose(num[far], ex[far], atol=1e-12)


def test_weidmann_stationary_solves_eq_C():
    fd = C.weidmann()
    Q0 = 10.0
    r = np.linspace(Q0 / (np.pi * fd.q_max) * 1.01, 40, 200)
    for branch in ("free", "jammed"):
        rho = fd.rho_stationary(r, Q0, branch)
        assert np.allclose(np.pi * r * fd.q(rho), Q0, rtol=1e-12)
    assert np.isnan(fd.rho_stationary(0.5 * Q0 / (np.pi * fd.q_max), Q0, "free"))


@pytest.mark.parametrize("V, msg", [
    (lambda r: 1.0 - 0.5 * r, "V\\(rho_max\\)"),
    (lambda r: np.where(r < 0.5, 1.0, -1.0), ">= 0"),
    (lambda r: 1.0 / (r - 0.5), "finite"),
    # q = rho (1 - rho) (1 + 0.9 sin(12 rho)) has several local maxima
    (lambda r: (1.0 - r) * (1 + 0.9 * np.sin(12 * r)), "unimodal"),
    (lambda r: 0.0 * r, "V\\(0\\)"),
])
def test_from_callable_rejects(V, msg):
    with pytest.raises(ValueError, match=msg):
        C.from_callable(V, rho_max=1.0)


@pytest.mark.parametrize("call, name", [
    (lambda: C.greenshields(v0=-1), "v0"),
    (lambda: C.greenshields(rho_max=0), "rho_max"),
    (lambda: C.weidmann(gamma=0), "gamma"),
    (lambda: C.weidmann(n_table=3), "n_table"),
    (lambda: C.greenshields().rho_of_q(0.1, "other"), "branch"),
])
def test_bad_parameters(call, name):
    with pytest.raises(ValueError, match=name):
        call()
