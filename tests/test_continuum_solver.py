"""Finite-volume solver against closed forms: stationary rho_-, the shock law, planar Riemann
solutions, observed orders, conservation, and bad input."""
from __future__ import annotations

import numpy as np
import pytest

import continuum as C
from continuum import kernels as K

FD = C.greenshields()
Q_1A = np.pi / 4  # r_crit(Q_in) = 1


def _fig1a(n, scheme, t_end=60.0, stretch=1.0):
    g = C.Grid.polar(2.0, 12.0, n, stretch=stretch)
    rho_in = float(C.rho_stationary(12.0, Q_1A, "free"))
    sol = C.solve(g, FD, np.full(n, rho_in), [t_end], inlet=C.InflowRate(Q_1A), exit=C.FreeExit(), scheme=scheme)
    ex = C.stationary_cell_averages(g.faces, Q_1A, "free")
    L1 = np.sum(np.abs(sol.rho - ex) * g.dr) / 10.0
    return g, sol, L1


def _order(ns, errs):
    return -np.polyfit(np.log(ns), np.log(errs), 1)[0]


@pytest.mark.parametrize("scheme, lo, hi", [
    (C.Scheme("godunov"), 0.9, 1.1),
    (C.Scheme("muscl", limiter="mc"), 1.8, 2.3),
    (C.Scheme("muscl", limiter="minmod", rk=3), 1.8, 2.3),
    (C.Scheme("wb"), 1.8, 2.2),  # exact at centres, so vs cell averages the midpoint-rule O(dr^2)
    (C.Scheme("wb2"), 1.8, 2.2),
])
def test_fig1a_converges_to_rho_minus_with_expected_order(scheme, lo, hi):
    ns = [50, 100, 200]
    errs = []
    for n in ns:
        g, sol, L1 = _fig1a(n, scheme)
        d = sol.diagnostics
        # converged: t = 60 is ~5 transits; residual at round-off (1e-13 of the O(1) rates)
        assert d.residual < 1e-12
        # discrete steady state carries the exact flux Q_in through the exit (numerics §1.2b)
        assert d.flux_out == pytest.approx(Q_1A, rel=1e-12)
        assert abs(d.mass_balance) < 1e-13
        errs.append(L1)
    p = _order(ns, errs)
    assert lo <= p <= hi, (errs, p)


@pytest.mark.parametrize("scheme", [C.Scheme("wb"), C.Scheme("wb2"), C.Scheme("wb2", limiter="vanleer", rk=3)])
def test_wb_keeps_exact_stationary_state_at_centres(scheme):
    for stretch in (1.0, 1.01):  # 1.01^399 = 53: dr ratio of numerics §3.8
        g = C.Grid.polar(2.0, 12.0, 400, stretch=stretch)
        rho0 = C.rho_stationary(g.centres, Q_1A, "free")
        sol = C.solve(g, FD, rho0, [5.0], inlet=C.InflowRate(Q_1A), exit=C.FreeExit(), scheme=scheme)
        # well-balanced: rho_- at centres is the discrete steady state, drift only round-off
        # (numerics §1.2c measured <= 8.5e-15 on stretched grids)
        assert np.max(np.abs(sol.rho - rho0)) < 2e-14
    # also on the jammed branch behind a capacity exit
    g = C.Grid.polar(0.5, 2.8, 200)
    rho0 = C.rho_stationary(g.centres, 0.25, "jammed")
    sol = C.solve(g, FD, rho0, [5.0], inlet=C.InflowDensity(0.9), exit=C.CapacityExit(0.25), scheme=scheme)
    assert np.max(np.abs(sol.rho - rho0)) < 2e-14


@pytest.mark.parametrize("scheme", [C.Scheme("wb"), C.Scheme("wb2")])
def test_wb_converges_from_uniform_data_to_exact_rho_minus(scheme):
    g = C.Grid.polar(2.0, 12.0, 100)
    rho_in = float(C.rho_stationary(12.0, Q_1A, "free"))
    sol = C.solve(g, FD, np.full(100, rho_in), [60.0], inlet=C.InflowRate(Q_1A), exit=C.FreeExit(), scheme=scheme)
    # the limit of the transient is the exact stationary state, to round-off
    assert np.max(np.abs(sol.rho - C.rho_stationary(g.centres, Q_1A, "free"))) < 1e-13


def test_godunov_does_not_keep_rho_minus_at_centres():
    # the non-well-balanced scheme drifts to its shifted discrete steady state: an O(dr) change
    g = C.Grid.polar(2.0, 12.0, 100)
    rho0 = C.rho_stationary(g.centres, Q_1A, "free")
    sol = C.solve(g, FD, rho0, [40.0], inlet=C.InflowRate(Q_1A), exit=C.FreeExit(), scheme=C.Scheme("godunov"))
    assert np.max(np.abs(sol.rho - rho0)) > 1e-4


@pytest.mark.parametrize("scheme", [C.Scheme("godunov"), C.Scheme("muscl"), C.Scheme("wb"), C.Scheme("wb2")])
def test_fig1b_shock_follows_the_shock_equation(scheme):
    from comparison.models.continuum import shock_location
    Q_in = np.pi * 2.8 * 0.09
    Q_out = 0.25
    t = np.linspace(0, 8, 17)
    R_th = C.shock_position(t, 1.2, Q_in, Q_out)
    for n in (200, 800):
        g = C.Grid.polar(0.5, 2.8, n)
        r = g.centres
        free = C.rho_stationary(r, Q_in, "free")
        jam = C.rho_stationary(r, Q_out, "jammed")
        rho0 = np.where(r < 1.2, jam, free)
        sol = C.solve(g, FD, rho0, t, inlet=C.InflowDensity(0.1), exit=C.CapacityExit(Q_out), scheme=scheme)
        prof = sol.profiles
        R = np.array([shock_location(g, prof.loc[prof["t"] == tk, "rho"].to_numpy(), free, jam) for tk in t])
        dr = g.dr[0]
        # numerics §2.4: the error is O(dr), not monotone in N; assert <= 1 dr (cell-centre initial
        # data already put the t = 0 shock up to dr/2 off R0)
        assert np.max(np.abs(R - R_th)) <= 1.0 * dr
        d = sol.diagnostics
        assert abs(d.mass_balance) < 1e-12
        assert sol.rho.max() <= 1.0 and sol.rho.min() >= 0.0
        # rho_+(R) at the shock is the maximum (numerics §2.4: 0.963 at R(8) = 2.241)
        assert sol.rho.max() == pytest.approx(float(C.rho_stationary(R_th[-1], Q_out, "jammed")), abs=0.01)


def _planar_riemann_L1(n, rho_up, rho_down, scheme, t=0.5, L=2.0):
    # zero-gradient exit: the exit flux is q(rho_down), as in the infinite-domain solution
    # (a free exit would start a rarefaction at the exit when rho_down > rho_c)
    g = C.Grid.planar(0.0, L, n)
    r = g.centres
    rho0 = np.where(r > 0.5 * L, rho_up, rho_down)
    sol = C.solve(g, FD, rho0, [t], inlet=C.InflowDensity(rho_up), exit=C.ZeroGradientExit(), scheme=scheme)
    ex = C.riemann_planar(r, t, rho_up, rho_down, 0.5 * L)
    return np.sum(np.abs(sol.rho - ex) * g.dr), sol


# numerics §1.1 [measured, prototype g1]: L1 at N = 200/800/3200
NOTES_RIEMANN = {
    (1.0, 0.0): (1.0e-2, 3.4e-3, 1.1e-3),   # transonic rarefaction
    (0.2, 1.0): (8.2e-4, 2.0e-4, 5.1e-5),   # moving shock, |s| = 0.2
    (0.3, 0.1): (3.3e-3, 1.2e-3, 4.2e-4),   # free-flow rarefaction
}


@pytest.mark.parametrize("states", list(NOTES_RIEMANN))
@pytest.mark.parametrize("name", ["godunov", "muscl"])
def test_planar_riemann_problems(states, name):
    """Geometric source off: exact LWR Riemann solutions on [0, 2] at t = 0.5."""
    rho_up, rho_down = states
    errs = []
    for n in (200, 800, 3200):
        L1, sol = _planar_riemann_L1(n, rho_up, rho_down, C.Scheme(name))
        assert abs(sol.diagnostics.mass_balance) < 1e-13
        errs.append(L1)
    assert errs[0] > errs[1] > errs[2]
    ref = np.array(NOTES_RIEMANN[states])
    if name == "godunov":
        # the same scheme as the prototype: within +-50 % (the notes do not state the exact
        # shock states; |s| = 0.2 is matched by (0.2, 1.0), the free fan by (0.3, 0.1))
        assert np.all((0.5 * ref < errs) & (errs < 1.5 * ref)), errs
    else:
        # second order in smooth parts: at least as accurate as first order at N = 3200
        assert errs[2] < ref[2], errs


def test_planar_transonic_fan_is_entropy_solution():
    # jam upstream, vacuum downstream: the exact solution is 1/2 at the initial jump for all t
    L1, sol = _planar_riemann_L1(2000, 1.0, 0.0, C.Scheme("godunov"))
    g = sol.grid
    k = np.searchsorted(g.centres, 1.0)
    assert sol.rho[k - 1: k + 1].mean() == pytest.approx(0.5, abs=0.01)


def test_effect_off_paths_are_distinct_kernels():
    """geometric_source off uses the planar kernel: a constant state is then stationary."""
    g = C.Grid.planar(2.0, 12.0, 50)
    sol = C.solve(g, FD, np.full(50, 0.3), [10.0], inlet=C.InflowDensity(0.3), exit=C.FreeExit())
    assert np.max(np.abs(sol.rho - 0.3)) < 1e-15
    # the polar grid with the same constant data is not stationary (merging term)
    gp = C.Grid.polar(2.0, 12.0, 50)
    solp = C.solve(gp, FD, np.full(50, 0.3), [10.0], inlet=C.InflowDensity(0.3), exit=C.FreeExit())
    assert np.max(np.abs(solp.rho - 0.3)) > 1e-3
    # closed inlet: no inflow at all
    sol = C.solve(g, FD, np.full(50, 0.3), [10.0], inlet=C.ClosedInlet(), exit=C.FreeExit())
    assert sol.diagnostics.inflow == 0.0 and sol.diagnostics.flux_in == 0.0


def test_channel_width_form():
    """Channel of linearly growing width is the polar case with w = f pi r: identical results."""
    faces = np.linspace(2.0, 12.0, 101)
    gc = C.Grid.channel(faces, lambda x: np.pi * x)
    gp = C.Grid.polar(2.0, 12.0, 100)
    rho0 = np.linspace(0.1, 0.4, 100)
    a = C.solve(gc, FD, rho0, [3.0], inlet=C.InflowDensity(0.05), exit=C.FreeExit())
    b = C.solve(gp, FD, rho0, [3.0], inlet=C.InflowDensity(0.05), exit=C.FreeExit())
    assert np.allclose(a.rho, b.rho, atol=1e-13)
    # a channel narrowing towards the exit (w = 1 + x): stationary flux w q = const, wb exact
    gn = C.Grid.channel(faces, lambda x: 1.0 + x)
    Q = 0.5 * 3.0 * 0.25
    rho0 = FD.rho_of_q(Q / gn.centre_widths, "free")
    sol = C.solve(gn, FD, rho0, [5.0], inlet=C.InflowRate(Q), exit=C.FreeExit(), scheme=C.Scheme("wb"))
    assert np.max(np.abs(sol.rho - rho0)) < 1e-14


def test_weidmann_run_converges_to_numeric_rho_minus():
    fd = C.weidmann()
    r0, r_in = 2.0, 12.0
    Q = 0.5 * np.pi * r0 * fd.q_max  # r_crit = r0 / 2
    g = C.Grid.polar(r0, r_in, 200)
    rho_in = float(fd.rho_stationary(r_in, Q, "free"))
    sol = C.solve(g, fd, np.full(200, rho_in), [40.0], inlet=C.InflowRate(Q), exit=C.FreeExit(), scheme=C.Scheme("wb"))
    ex = fd.rho_stationary(g.centres, Q, "free")
    # wb: exact up to the flux-table interpolation (1e-7 q_max, see fundamental.py) divided by
    # q'(rho) >= ~0.3 on this part of the free branch
    assert np.max(np.abs(sol.rho - ex)) < 1e-6 * fd.rho_max
    assert sol.diagnostics.flux_out == pytest.approx(Q, rel=1e-7)


def test_outputs_and_diagnostics_layout():
    g = C.Grid.polar(1.0, 3.0, 20)
    sol = C.solve(g, FD, np.full(20, 0.2), [0.0, 0.5, 1.0, 1.0], inlet=C.InflowDensity(0.1), exit=C.FreeExit())
    assert list(sol.profiles.columns) == ["t", "r", "rho"]
    assert sorted(sol.profiles["t"].unique()) == [0.0, 0.5, 1.0]
    assert len(sol.profiles) == 60
    h = sol.diagnostics.history
    assert list(h.columns) == ["t", "mass", "inflow", "outflow", "flux_in", "flux_out", "mass_balance"]
    d = sol.diagnostics
    assert d.steps == int(np.ceil(1.0 / d.dt - 1e-9))
    assert d.mass_final == pytest.approx(d.mass_initial + d.inflow - d.outflow, rel=1e-14)


@pytest.mark.parametrize("call, name", [
    (lambda: C.Grid.polar(2.0, 1.0, 10), "r_in"),
    (lambda: C.Grid.polar(1.0, 2.0, 0), "n_cells"),
    (lambda: C.Grid.polar(1.0, 2.0, 10, stretch=3.0), "stretch"),
    (lambda: C.Grid.polar(1.0, 2.0, 10, f=0.0), "f"),
    (lambda: C.Scheme("upwind"), "scheme"),
    (lambda: C.Scheme("muscl", cfl=0.8), "cfl"),
    (lambda: C.Scheme("godunov", cfl=1.5), "cfl"),
    (lambda: C.Scheme("muscl", limiter="superbee"), "limiter"),
    (lambda: C.Scheme("muscl", rk=4), "rk"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(4, 0.1), [1.0]), "rho0"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 1.2), [1.0]), "rho0"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 0.1), [-1.0]), "times"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 0.1), [1.0], inlet=C.InflowDensity(2.0)), "rho_in"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 0.1), [1.0], inlet=C.InflowRate(10.0)), "Q_in"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 0.1), [1.0], exit=C.CapacityExit(-1.0)), "Q_out"),
    (lambda: C.solve(C.Grid.polar(1, 2, 5), FD, np.full(5, 0.1), [1e9], max_steps=1000), "max_steps"),
])
def test_bad_input(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_time_step_is_area_aware():
    g = C.Grid.polar(0.1, 1.0, 9)
    dt = C.time_step(g, FD, C.Scheme("godunov", cfl=1.0))
    wmax = np.maximum(g.widths[:-1], g.widths[1:])
    assert dt == pytest.approx(np.min(g.areas / wmax), rel=1e-13)
    # smaller than the planar limit dr / v0 (the inflow face is wider than the cell centre)
    assert dt < np.min(g.dr)


def test_kernel_fluxes_match_numpy_baseline():
    g = C.Grid.polar(1.0, 3.0, 64)
    rng = np.random.default_rng(1)
    rho = rng.uniform(0, 1, 64)
    a = rho.copy()
    b = rho.copy()
    dt = C.time_step(g, FD, C.Scheme())
    K.godunov_steps(a, g.widths, 1 / g.areas, dt, 1, FD.kind, FD.params, FD.table, 0, 0.3, 0, 0.0)
    K.numpy_godunov_step(b, g.widths, 1 / g.areas, dt, 0.3)
    assert np.allclose(a, b, atol=1e-15)


@pytest.mark.parametrize("scheme", [C.Scheme("godunov"), C.Scheme("muscl", limiter="mc")])
def test_chunked_calls_give_identical_profiles(monkeypatch, scheme):
    """Long spans between output times run as bounded compiled calls (Ctrl-C, progress); the
    state is only rho, so the profile is bit-identical whatever the chunk size."""
    from continuum import solver as S

    _, whole, _ = _fig1a(80, scheme, t_end=5.0)
    calls = []
    monkeypatch.setattr(S, "CHUNK_CELL_UPDATES", 80 * 3)  # 3 steps per call
    g = C.Grid.polar(2.0, 12.0, 80)
    rho_in = float(C.rho_stationary(12.0, Q_1A, "free"))
    chunked = C.solve(g, FD, np.full(80, rho_in), [5.0], inlet=C.InflowRate(Q_1A), exit=C.FreeExit(),
                      scheme=scheme, progress=lambda f, m: calls.append(f))
    assert np.array_equal(whole.rho, chunked.rho)
    assert whole.diagnostics.steps == chunked.diagnostics.steps
    assert len(calls) > 10 and all(0 <= f <= 1 for f in calls) and calls == sorted(calls)
