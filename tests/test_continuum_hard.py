"""Hard cases that must stay stable (numerics.md §3) and randomised invariants (hypothesis)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import continuum as C
from continuum import kernels as K

FD = C.greenshields()
SCHEMES = [C.Scheme("godunov"), C.Scheme("muscl"), C.Scheme("wb"), C.Scheme("wb2")]


def _ok(sol, rho_max=1.0, balance=1e-12):
    rho = sol.rho
    assert np.all(np.isfinite(rho))
    assert rho.min() >= 0.0 and rho.max() <= rho_max
    assert abs(sol.diagnostics.mass_balance) < balance


@pytest.mark.parametrize("scheme", SCHEMES)
def test_r_crit_above_exit_forms_queue_at_capacity(scheme):
    """§3.1: r ∈ [0.5, 12], rho_in = 0.05, r_crit(Q_in) = 2.28 > r0: no free stationary state."""
    g = C.Grid.polar(0.5, 12.0, 230)
    Q_in = np.pi * 12 * 0.05 * 0.95
    assert C.r_crit(Q_in) > 0.5
    cap = np.pi * 0.5 * 0.25  # free exit passes at most w0 q_max
    sol = C.solve(g, FD, np.full(230, 0.05), [0.0, 30.0], inlet=C.InflowDensity(0.05), exit=C.FreeExit(),
                  scheme=scheme)
    _ok(sol)
    # a queue: jammed densities behind the exit; the exit flux is at capacity once the exit
    # cell is congested (D = q_max exactly, so to round-off)
    assert sol.rho[:5].min() > 0.5
    assert sol.diagnostics.flux_out == pytest.approx(cap, rel=1e-12)
    # capacity exit with Q_out = 2 r0 q_max: exit flux -> Q_out exactly
    sol = C.solve(g, FD, np.full(230, 0.05), [30.0], inlet=C.InflowDensity(0.05), exit=C.CapacityExit(0.25),
                  scheme=scheme)
    _ok(sol)
    assert sol.diagnostics.flux_out == pytest.approx(0.25, rel=1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_full_jam_stays_exactly_rho_max_and_vacuum_stays_zero(scheme):
    g = C.Grid.polar(1.0, 12.0, 110)
    sol = C.solve(g, FD, np.ones(110), [5.0], inlet=C.InflowDensity(1.0), exit=C.ClosedExit(), scheme=scheme)
    assert np.all(sol.rho == 1.0)
    sol = C.solve(g, FD, np.zeros(110), [5.0], inlet=C.ClosedInlet(), exit=C.FreeExit(), scheme=scheme)
    assert np.all(sol.rho == 0.0)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("n", [550, 1100])
def test_gap_propagates_upstream_at_v0(scheme, n):
    """§3.2: full jam, exit opened at t = 0: gaps move upstream at +v0 (characteristic speed of
    the flux at rho_max). Assert the bracket level(0.99) <= r0 + v0 t <= level(1 - 1e-6)
    (first-order diffusion spreads the front by ~0.2 at t = 5; a point tolerance of 0.1 fails)."""
    g = C.Grid.polar(1.0, 12.0, n)
    sol = C.solve(g, FD, np.ones(n), [5.0], inlet=C.ClosedInlet(), exit=C.FreeExit(), scheme=scheme)
    _ok(sol)
    r, rho = g.centres, sol.rho

    def level(x):
        return r[np.nonzero(rho < x)[0][-1]]

    assert level(0.99) <= 1.0 + 5.0 <= level(1 - 1e-6)
    # and the front is sharp on the scale of the domain: within +-0.5 of r0 + v0 t
    assert level(0.99) > 5.5 and level(1 - 1e-6) < 6.5


def test_shock_reaching_the_exit():
    """Planar step whose shock moves to the exit (s = -0.6); afterwards the upstream state fills
    the domain (free exit passes its demand)."""
    g = C.Grid.planar(0.0, 2.0, 400)
    r = g.centres
    rho0 = np.where(r > 1.0, 0.1, 0.3)
    t = [1.0, 5.0]
    sol = C.solve(g, FD, rho0, t, inlet=C.InflowDensity(0.1), exit=C.FreeExit())
    _ok(sol)
    p = sol.profiles
    ex = C.riemann_planar(r, 1.0, 0.1, 0.3, 1.0)
    # before it reaches r = 0 (t = 1.67): L1 ~ dr * jump * (a few cells)
    assert np.sum(np.abs(p.loc[p["t"] == 1.0, "rho"].to_numpy() - ex) * g.dr) < 5 * g.dr[0] * 0.2
    assert np.allclose(sol.rho, 0.1, atol=1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_long_run_queue_reaches_inlet_and_throttles_inflow(scheme):
    """§3.5 and §3.7: Fig. 1b set-up run to t = 2000 (~4e5 steps at N = 100 for muscl): the queue
    spills back to the inlet, the inflow is throttled to Q_out, the balance stays at round-off."""
    n = 200
    g = C.Grid.polar(0.5, 2.8, n)
    Q_in = np.pi * 2.8 * 0.09
    sol = C.solve(g, FD, np.full(n, 0.1), [2000.0], inlet=C.InflowDensity(0.1), exit=C.CapacityExit(0.25),
                  scheme=scheme)
    d = sol.diagnostics
    assert d.steps > 1.5e5
    # the brief asks for 1e-12 after very long runs; Kahan-summed boundary transfers give ~1e-14
    _ok(sol, balance=1e-12)
    assert d.flux_in == pytest.approx(0.25, rel=1e-10)  # throttled: not Q_in = 0.79
    assert d.flux_in < 0.5 * Q_in
    # the whole domain is on rho_+(r, Q_out) up to the scheme's O(dr) steady-state error
    ex = C.rho_stationary(g.centres, 0.25, "jammed")
    err = np.max(np.abs(sol.rho - ex))
    # godunov/muscl: the discrete steady state is rho_+ at shifted points, an O(dr) error
    # (slope of rho_+ near r0 is ~0.6, dr = 0.0115: <= 1 dr); wb, wb2: exact at centres
    tol = 1e-13 if scheme.name in ("wb", "wb2") else g.dr[0]
    assert err < tol


@pytest.mark.parametrize("scheme", SCHEMES)
def test_coarse_grid_three_cells(scheme):
    g = C.Grid.polar(2.0, 12.0, 3)
    sol = C.solve(g, FD, np.array([0.0, 1.0, 0.5]), [2000.0], inlet=C.InflowRate(np.pi / 4), exit=C.FreeExit(),
                  scheme=scheme)
    _ok(sol)
    # steady: the exact flux Q_in passes every face
    assert sol.diagnostics.flux_out == pytest.approx(np.pi / 4, rel=1e-12)


def test_fine_grid_1e5_cells():
    n = 100_000
    g = C.Grid.polar(2.0, 12.0, n)
    rho0 = C.rho_stationary(g.centres, np.pi / 4, "free")
    sol = C.solve(g, FD, rho0, [0.02], inlet=C.InflowRate(np.pi / 4), exit=C.FreeExit(), scheme=C.Scheme("wb"))
    assert sol.diagnostics.steps > 100
    # numerics §3.6: WB keeps the exact steady state to 2.5e-16 after 2000 steps at N = 1e5
    assert np.max(np.abs(sol.rho - rho0)) < 1e-15
    sol = C.solve(g, FD, rho0, [0.02], inlet=C.InflowRate(np.pi / 4), exit=C.FreeExit())
    _ok(sol)
    # godunov relaxes towards its own steady state, staying O(dr) = 1e-4 close to rho_-
    assert np.max(np.abs(sol.rho - rho0)) < 1e-3


@pytest.mark.parametrize("stretch", [1.002, 1.01, 0.995])
def test_stretched_grids(stretch):
    n = 400
    g = C.Grid.polar(2.0, 12.0, n, stretch=stretch)
    rin = float(C.rho_stationary(12.0, np.pi / 4, "free"))
    sol = C.solve(g, FD, np.full(n, rin), [60.0], inlet=C.InflowRate(np.pi / 4), exit=C.FreeExit())
    _ok(sol)
    ex = C.stationary_cell_averages(g.faces, np.pi / 4, "free")
    L1 = np.sum(np.abs(sol.rho - ex) * g.dr) / 10
    # first order in the largest cell: the uniform N = 400 error is 1.6e-4 (dr = 0.025); the
    # largest cell here is at most 0.1, so 4x that error bounds it
    assert L1 < 4 * 1.6e-4
    wb = C.solve(g, FD, C.rho_stationary(g.centres, np.pi / 4, "free"), [20.0], inlet=C.InflowRate(np.pi / 4),
                 exit=C.FreeExit(), scheme=C.Scheme("wb"))
    assert np.max(np.abs(wb.rho - C.rho_stationary(g.centres, np.pi / 4, "free"))) < 1e-14


@pytest.mark.parametrize("scheme", [C.Scheme("godunov", cfl=1.0), C.Scheme("wb", cfl=1.0),
                                    C.Scheme("muscl", cfl=0.5), C.Scheme("muscl", cfl=0.5, rk=3),
                                    C.Scheme("wb2", cfl=0.5), C.Scheme("wb2", cfl=0.5, rk=3)])
@pytest.mark.parametrize("n", [23, 230])
def test_cfl_at_limit_fills_to_rho_max_without_overshoot(scheme, n):
    """§3.9: exit closed, domain filling to rho_max at the CFL limit of the area-aware step."""
    g = C.Grid.polar(0.5, 12.0, n)
    sol = C.solve(g, FD, np.full(n, 0.3), [60.0], inlet=C.InflowDensity(0.5), exit=C.ClosedExit(), scheme=scheme)
    _ok(sol)
    assert sol.rho.max() == 1.0 or sol.rho.max() > 0.999  # it does fill up


def test_planar_time_step_overshoots_rho_max():
    """Why the area-aware step: with dt = dr/v0 the same filling run exceeds rho_max
    (numerics §1.4 measured 1.00584 at N = 23). The test fails if the limit were not needed."""
    n = 23
    g = C.Grid.polar(0.5, 12.0, n)
    rho = np.full(n, 0.3)
    dt = float(np.min(g.dr))
    assert dt > C.time_step(g, FD, C.Scheme("godunov", cfl=1.0))
    overshoot = 0.0
    for _ in range(400):
        K.godunov_steps(rho, g.widths, 1 / g.areas, dt, 1, FD.kind, FD.params, FD.table,
                        K.INLET_DENSITY, 0.5, K.EXIT_CLOSED, 0.0)
        overshoot = max(overshoot, rho.max())
    assert overshoot > 1.0 + 1e-4


# --- randomised invariants ----------------------------------------------------------------
@st.composite
def _case(draw):
    n = draw(st.integers(3, 40))
    geometry = draw(st.sampled_from(["polar", "planar", "channel"]))
    stretch = draw(st.floats(0.9, 1.1))
    r0 = draw(st.floats(0.0, 3.0))
    L = draw(st.floats(0.1, 20.0))
    dens = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))
    rho0 = np.array(draw(st.lists(dens, min_size=n, max_size=n)))
    name = draw(st.sampled_from(["godunov", "muscl", "wb", "wb2"]))
    cfl_frac = draw(st.sampled_from([1.0, 0.5, draw(st.floats(0.05, 1.0))]))
    scheme = C.Scheme(name, limiter=draw(st.sampled_from(["minmod", "mc", "vanleer"])),
                      rk=draw(st.sampled_from([2, 3])), cfl=cfl_frac * C.solver.CFL_LIMIT[name])
    inlet = draw(st.sampled_from([C.ClosedInlet(), C.InflowDensity(draw(dens))]))
    exit_ = draw(st.sampled_from([C.FreeExit(), C.ZeroGradientExit(), C.ClosedExit(),
                                  C.CapacityExit(draw(st.floats(0.0, 2.0)))]))
    weid = draw(st.booleans())
    return n, geometry, stretch, r0, L, rho0, scheme, inlet, exit_, weid


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_case())
def test_random_invariants(case):
    """Any grid, data, scheme, boundaries, CFL within its range: finite, 0 <= rho <= rho_max,
    particle balance at round-off."""
    n, geometry, stretch, r0, L, rho0, scheme, inlet, exit_, weid = case
    if geometry == "planar":
        g = C.Grid.planar(r0, r0 + L, n, stretch=stretch)
    elif geometry == "polar":
        g = C.Grid.polar(r0, r0 + L, n, stretch=stretch)
    else:
        faces = C.polar_faces(r0, r0 + L, n, stretch=stretch)
        g = C.Grid.channel(faces, 0.5 + np.abs(np.sin(faces)))
    fd = C.weidmann() if weid else FD
    rho0 = rho0 * fd.rho_max
    if isinstance(inlet, C.InflowDensity):
        inlet = C.InflowDensity(inlet.rho_in * fd.rho_max)
    dt = C.time_step(g, fd, scheme)
    sol = C.solve(g, fd, rho0, [dt * 37.5], inlet=inlet, exit=exit_, scheme=scheme)
    rho = sol.rho
    assert np.all(np.isfinite(rho))
    assert rho.min() >= 0.0 and rho.max() <= fd.rho_max
    # relative to max(M0, M, inflow, outflow): each step adds ~N eps rounding; 38 steps
    assert abs(sol.diagnostics.mass_balance) < 1e-13


@pytest.mark.parametrize("scheme", [C.Scheme("godunov"), C.Scheme("wb2")])
def test_polar_queue_dissolves_shock_reaches_exit(scheme):
    """Inflow below the exit capacity: the queue on rho_+(r, Q_out) dissolves, the shock moves to
    the exit as the shock equation says, reaches it, and free flow rho_-(r, Q_in) remains."""
    from comparison.models.continuum import shock_location
    Q_in, Q_out, R0 = 0.15, 0.25, 2.0
    n = 400
    g = C.Grid.polar(0.5, 2.8, n)
    r = g.centres
    free = C.rho_stationary(r, Q_in, "free")
    jam = C.rho_stationary(r, Q_out, "jammed")
    rho0 = np.where(r < R0, jam, free)
    t = np.linspace(0.0, 3.0, 7)
    R_th = C.shock_position(t, R0, Q_in, Q_out)
    assert R_th[-1] < R_th[0]  # moves towards the exit
    sol = C.solve(g, FD, rho0, list(t) + [60.0], inlet=C.InflowRate(Q_in), exit=C.CapacityExit(Q_out),
                  scheme=scheme)
    _ok(sol)
    p = sol.profiles
    for tk, Rk in zip(t, R_th):
        if Rk > 0.6:  # the law holds while the shock is inside the domain
            Rn = shock_location(g, p.loc[p["t"] == tk, "rho"].to_numpy(), free, jam)
            assert abs(Rn - Rk) <= g.dr[0]  # numerics §2.4: O(dr), <= 1 dr
    # the time the law puts the shock at r0; well before t = 60 the exit passes Q_in only
    with pytest.raises(ValueError):
        C.shock_position([60.0], R0, Q_in, Q_out)  # the shock has left the region where rho_+- exist
    assert sol.diagnostics.flux_out == pytest.approx(Q_in, rel=1e-10)
    assert sol.rho.max() < 0.5
