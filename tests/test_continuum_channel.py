"""Channel geometry (width-varying form of the paper's closing section) and the general shock law.

d rho/dt + d(rho V)/dx = -(rho V / w) dw/dx: the stationary states are w(x) q(rho) = Q0 on each
branch (closed form for any width law: rho = q^{-1}(Q0 / w(x))), and the shock equation holds
with f pi R -> w(R) and the diagram's numerical branches.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import continuum as C
import comparison.models.continuum as SC
from comparison.pipeline.progress import silent
from comparison.pipeline.scene import SceneError, apply_overrides, load_toml, validate

SCENES = Path(__file__).resolve().parents[1] / "scenes"
GS = C.greenshields()
WD = C.weidmann()


def _cfg(name, *sets):
    raw = apply_overrides(load_toml(SCENES / f"{name}.toml"), list(sets))
    return validate(raw, {"continuum": SC.SCHEMA})


def _linear(we, wi, x0, x1):
    return lambda x: we + (wi - we) * (np.asarray(x, dtype=float) - x0) / (x1 - x0)


def _expo(we, wi, x0, x1):
    return lambda x: we * (wi / we) ** ((np.asarray(x, dtype=float) - x0) / (x1 - x0))


# --- stationary profiles: w(x) q(rho) = Q0 ---------------------------------------------------
@pytest.mark.parametrize("fd", [GS, WD], ids=["greenshields", "weidmann"])
def test_wb_channel_steady_state_is_closed_form_free_branch(fd):
    # linear taper: the centre width A_i/dx_i equals w(x_i) exactly, so the well-balanced steady
    # state must be rho_i = q^{-1}(Q0 / w(x_i)) to round-off, and w_i q(rho_i) = Q0 in every cell.
    w = _linear(1.0, 4.0, 0.0, 10.0)
    g = C.Grid.channel(np.linspace(0.0, 10.0, 201), w)
    Q0 = 0.8 * 1.0 * fd.q_max  # 80 % of the door capacity: free flow everywhere
    sol = C.solve(g, fd, np.zeros(200), [60.0 / fd.v0], inlet=C.InflowRate(Q0), exit=C.FreeExit(),
                  scheme=C.Scheme("wb"))
    exact = C.stationary_width_profile(g.centres, Q0, "free", fd, w)
    # Greenshields: closed form in the kernels, round-off. Weidmann: the kernels use a q table whose
    # interpolation error is <= 4e-8 q_max (measured max 3.5e-8, continuum.fundamental); it shifts
    # K = w q by <= w 4e-8 q_max and rho by that over q'(rho) (bounded away from 0 in free flow).
    if fd is GS:
        tol_rho, tol_K = 1e-13, 1e-13
    else:
        e_tab = 4e-8 * fd.q_max
        dq = (fd.q(exact + 1e-6) - fd.q(exact - 1e-6)) / 2e-6
        tol_rho, tol_K = e_tab / np.min(dq), e_tab * np.max(g.widths) / Q0
    assert np.max(np.abs(sol.rho - exact)) < tol_rho
    K = g.centre_widths * fd.q(sol.rho)
    assert np.max(np.abs(K / Q0 - 1)) < tol_K
    assert sol.diagnostics.residual < 1e-12 * fd.rho_max * fd.v0


def test_godunov_channel_steady_state_first_order_against_cell_averages():
    # the first-order discrete steady state sits on the face values (numerics 1.2b): L1 error
    # O(dx), so halving dx halves it; 1.8..2.2 allows the next-order term at these N.
    w = _expo(1.0, 5.0, 0.0, 10.0)
    errs = []
    for n in (100, 200, 400):
        g = C.Grid.channel(np.linspace(0.0, 10.0, n + 1), w)
        Q0 = 0.9 * GS.q_max
        sol = C.solve(g, GS, np.zeros(n), [40.0], inlet=C.InflowRate(Q0), exit=C.FreeExit())
        x, wq = np.polynomial.legendre.leggauss(8)
        a, b = g.faces[:-1, None], g.faces[1:, None]
        r = 0.5 * (a + b) + 0.5 * (b - a) * x
        ex = np.sum(wq * w(r) * C.stationary_width_profile(r, Q0, "free", GS, w), 1) / np.sum(wq * w(r), 1)
        errs.append(np.sum(np.abs(sol.rho - ex) * g.dr) / 10.0)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 1.8) & (ratios < 2.2)), ratios


def test_wb_exponential_channel_is_second_order_against_the_continuum_profile():
    # exponential taper: the scheme's centre width is the trapezoid mean (w_lo + w_hi)/2 =
    # w(x_i) (1 + (ln k dx)^2/8 + ...), so the steady state misses q^{-1}(Q0/w(x_i)) by O(dx^2):
    # error ratio 4 when dx halves (3.6..4.4 allows the O(dx^4) term).
    w = _expo(1.0, 6.0, 0.0, 10.0)
    errs = []
    for n in (50, 100, 200):
        g = C.Grid.channel(np.linspace(0.0, 10.0, n + 1), w)
        Q0 = 0.9 * GS.q_max
        sol = C.solve(g, GS, np.zeros(n), [40.0], inlet=C.InflowRate(Q0), exit=C.FreeExit(), scheme=C.Scheme("wb"))
        errs.append(np.max(np.abs(sol.rho - C.stationary_width_profile(g.centres, Q0, "free", GS, w))))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.6) & (ratios < 4.4)), (errs, ratios)


@pytest.mark.parametrize("scheme", ["wb", "wb2"])
def test_channel_queue_fills_to_jammed_branch_and_throttles_inflow(scheme):
    # inflow above the door capacity: the queue reaches the inlet and the stationary state is the
    # jammed branch w(x) q(rho) = Q_out everywhere; the inflow is throttled to Q_out.
    w = _linear(1.0, 3.0, 0.0, 4.0)
    g = C.Grid.channel(np.linspace(0.0, 4.0, 81), w)
    Q_out = 1.0 * GS.q_max
    sol = C.solve(g, GS, np.zeros(80), [200.0], inlet=C.InflowRate(0.6), exit=C.CapacityExit(Q_out),
                  scheme=C.Scheme(scheme))
    exact = C.stationary_width_profile(g.centres, Q_out, "jammed", GS, w)
    assert np.all(sol.rho >= GS.rho_c)
    assert np.max(np.abs(sol.rho - exact)) < 1e-12  # well balanced: exact at centres (round-off)
    assert sol.diagnostics.flux_in == pytest.approx(Q_out, rel=1e-12)
    assert abs(sol.diagnostics.mass_balance) < 1e-12


# --- exact conservation on the channel ---------------------------------------------------------
@pytest.mark.parametrize("scheme", ["godunov", "muscl", "wb", "wb2"])
def test_channel_particle_balance_to_round_off(scheme):
    w = _expo(0.5, 7.0, 0.0, 6.0)
    g = C.Grid.channel(C.polar_faces(0.0, 6.0, 150, stretch=1.01), w)
    x = g.centres
    rho0 = np.clip(0.3 + 0.6 * np.sin(2.0 * x) ** 2, 0, 1)
    sol = C.solve(g, GS, rho0, [5.0, 30.0], inlet=C.InflowDensity(0.4), exit=C.CapacityExit(0.1),
                  scheme=C.Scheme(scheme))
    d = sol.diagnostics
    # M(t) - M(0) - int (F_in - F_out) dt: round-off only (about steps * eps relative)
    assert abs(d.mass_balance) < 1e-12, d.mass_balance
    assert np.all(np.isfinite(sol.rho)) and sol.rho.min() >= 0 and sol.rho.max() <= 1


@settings(max_examples=25, deadline=None)
@given(we=st.floats(0.05, 10), ratio=st.floats(0.1, 10), n=st.integers(3, 120),
       law=st.sampled_from(["linear", "exponential"]), scheme=st.sampled_from(["godunov", "muscl", "wb", "wb2"]),
       rho_in=st.floats(0, 1), q_cap=st.floats(0, 2), seed=st.integers(0, 2**32 - 1))
def test_random_channels_invariants(we, ratio, n, law, scheme, rho_in, q_cap, seed):
    wi = we * ratio
    w = (_linear if law == "linear" else _expo)(we, wi, 0.0, 3.0)
    g = C.Grid.channel(np.linspace(0.0, 3.0, n + 1), w)
    rho0 = np.random.default_rng(seed).choice([0.0, 1.0, 0.5, 0.25, 0.9], n)
    sol = C.solve(g, GS, rho0, [2.0], inlet=C.InflowDensity(rho_in), exit=C.CapacityExit(q_cap),
                  scheme=C.Scheme(scheme))
    assert np.all(np.isfinite(sol.rho))
    assert sol.rho.min() >= 0.0 and sol.rho.max() <= 1.0  # exact bounds: area-aware dt (numerics 1.4)
    # ~100 steps of N cell updates, each rounding at ~1e-16 relative to the largest of M0, M,
    # inflow, outflow (the balance's scale): a few 1e-15 expected, 1e-13 leaves a factor ~30
    assert abs(sol.diagnostics.mass_balance) < 1e-13


# --- the general shock law ---------------------------------------------------------------------
def test_general_shock_law_equals_greenshields_closed_form():
    t = np.linspace(0.0, 8.0, 33)
    Q_in, Q_out = 0.252 * np.pi, 0.25
    a = C.shock_position(t, 1.2, Q_in, Q_out)
    b = C.shock_position_general(t, 1.2, Q_in, Q_out, fd=GS)
    # both integrate the same ODE with DOP853 at rtol 1e-10..1e-12: agreement ~1e-10 relative
    assert np.max(np.abs(a - b)) < 1e-9
    assert a[-1] == pytest.approx(2.24110, abs=1e-5)  # RK4 with 2e5 steps (numerics 2.4)
    f = 0.6
    a = C.shock_position(t, 4.0, 1.2, 0.3, f=f)  # r_crit(1.2) = 2.55 at f = 0.6
    b = C.shock_position_general(t, 4.0, 1.2, 0.3, fd=GS, f=f)
    assert np.max(np.abs(a - b)) < 1e-9


def test_general_shock_law_planar_is_rankine_hugoniot():
    # constant width: dR/dt = -(q_in - q_out)/(rho_- - rho_+) is a constant shock speed; for
    # Greenshields it equals -v0 (1 - (rho_- + rho_+)/rho_max) (riemann_planar)
    rm, rp = 0.1, float(GS.rho_of_q(0.2, "jammed"))
    qin = float(GS.q(rm))
    R = C.shock_position_general([0.0, 3.0], 5.0, qin, 0.2, fd=GS, width=lambda x: np.ones_like(x))
    assert R[1] - 5.0 == pytest.approx(-3.0 * (1 - rm - rp), rel=1e-9)


def test_general_shock_law_bad_input():
    with pytest.raises(ValueError, match="R0"):
        C.shock_position_general([1.0], 0.1, 2.0, 0.1, fd=GS)  # Q_in/w(R0) > q_max
    with pytest.raises(ValueError, match="width"):
        C.shock_position_general([1.0], 1.0, 0.1, 0.1, fd=GS, width=3.0)
    with pytest.raises(ValueError, match="Q_out"):
        C.shock_position_general([1.0], 1.0, 0.1, -1.0, fd=GS)
    with pytest.raises(ValueError, match="fd must be"):
        C.shock_position_general([1.0], 1.0, 0.1, 0.1, fd="weidmann")
    with pytest.raises(ValueError, match="branch"):
        C.stationary_width_profile([1.0], 0.1, "queue", GS)


@pytest.mark.parametrize("scheme", ["godunov", "muscl"])
def test_weidmann_polar_shock_follows_the_general_law(scheme):
    # Fig. 1b set-up with the Weidmann diagram: a queue behind a capacity exit. The shock position
    # error is O(dr), not an order (numerics 2.4: 0..0.18 dr for Greenshields); assert <= 1 dr.
    fd = WD
    r0, r_in, n, R0 = 0.5, 4.0, 350, 2.0
    g = C.Grid.polar(r0, r_in, n)
    Q_out = 2 * r0 * fd.q_max
    Q_in = 0.3 * np.pi * r_in * fd.q_max  # r_crit(Q_in) = 1.2 < R0
    free = fd.rho_stationary(g.centres, Q_in, "free")
    free = np.where(np.isnan(free), fd.rho_c, free)
    jam = fd.rho_stationary(g.centres, Q_out, "jammed")
    rho0 = np.where(g.faces[1:] <= R0, jam, free)
    t = np.linspace(0.0, 6.0, 7)
    sol = C.solve(g, fd, rho0, t, inlet=C.InflowRate(Q_in), exit=C.CapacityExit(Q_out), scheme=C.Scheme(scheme))
    R_th = C.shock_position_general(t, R0, Q_in, Q_out, fd=fd)
    assert R_th[-1] - R0 > 10 * g.dr[0]  # the shock really moves (some 35 cells)
    R_num = [SC.shock_location(g, sol.profiles.loc[sol.profiles.t == tk, "rho"].to_numpy(), free, jam) for tk in t]
    err = np.abs(np.array(R_num) - R_th) / g.dr[0]
    assert np.max(err) <= 1.0, err


# --- scene level -------------------------------------------------------------------------------
def test_channel_scene_runs_and_follows_the_shock_law():
    cfg = _cfg("channel", "grid.n_cells=200")
    b = SC.build(cfg)
    assert b["grid"].geometry == "channel"
    assert b["grid"].widths[0] == pytest.approx(1.2) and b["grid"].widths[-1] == pytest.approx(8.0)
    assert b["Q_out"] == pytest.approx(1.2 * WD.q_max, rel=1e-12)  # door capacity w_exit q_max
    res = SC.run(cfg, seed=0, progress=silent())
    sh = res.tables["shock"]
    assert np.all(np.isfinite(sh["R_theory"]))
    assert sh["R_theory"].iloc[-1] - 5.0 > 5.0  # the queue front moves > 5 m upstream
    assert res.summary["shock_error_max_over_dr"] <= 1.0  # O(dr) position error (numerics 2.4)
    assert abs(res.summary["mass_balance"]) < 1e-12
    assert set(res.tables["profile"].columns) == {"t", "r", "rho"}


def test_channel_scene_free_flow_matches_closed_form():
    cfg = _cfg("channel", "grid.n_cells=100", 'effects=["geometric_source", "inflow"]', "flow.Q_in=1.0",
               'initial.profile="uniform"', "initial.rho=0.0", 'solver.scheme="wb"', "output.t_end=120.0",
               "output.profile_times=[120.0]", 'geometry.width_law="linear"')
    res = SC.run(cfg, seed=0, progress=silent())
    w = SC.width_function(cfg)
    prof = res.tables["profile"]
    exact = C.stationary_width_profile(prof["r"].to_numpy(), 1.0, "free", WD, w)
    # wb keeps w_i q_table(rho_i) = Q0 exactly; the q table is off by <= 4e-8 q_max, i.e. rho by
    # <= 4e-8 q_max / q'(rho) ~ 1e-7 here (q' >= 0.5 on this free branch)
    assert np.max(np.abs(prof["rho"].to_numpy() - exact)) < 1e-6
    assert res.summary["L1_error_free"] < 1e-3  # against exact width-weighted cell averages: O(dx^2)


def test_channel_scene_planar_when_geometric_source_off():
    cfg = _cfg("channel", "grid.n_cells=50", 'effects=["inflow", "capacity_exit"]', "flow.Q_in=1.0")
    b = SC.build(cfg)
    assert b["grid"].geometry == "planar" and b["Q_out"] == pytest.approx(WD.q_max)


@pytest.mark.parametrize("sets,key", [
    (('geometry.w_exit=', ), "geometry.w_exit"),
    (("geometry.w_in=-1.0",), "geometry.w_in"),
    (('geometry.kind="cone"',), "geometry.kind"),
    (('geometry.width_law="cubic"',), "geometry.width_law"),
    (("exit.Q_out=5.0",), "exit.Q_out"),
])
def test_channel_scene_bad_input(sets, key):
    raw = load_toml(SCENES / "channel.toml")
    if sets[0] == "geometry.w_exit=":
        del raw["geometry"]["w_exit"]
    else:
        raw = apply_overrides(raw, list(sets))
    with pytest.raises((SceneError, ValueError), match=key.replace(".", r"\.")):
        validate(raw, {"continuum": SC.SCHEMA})


def test_channel_scene_exponential_width_law():
    # R0 = 10 m: with this taper the free branch w q = 3 persons/s exists only for x > 7.5 m
    cfg = _cfg("channel", "grid.n_cells=40", 'geometry.width_law="exponential"', "initial.step_R0=10.0")
    g = SC.build(cfg)["grid"]
    s = (g.faces - 0.0) / 20.0
    # w = w_exit (w_in / w_exit)^s: constant relative taper (dw/dx)/w = ln(8/1.2)/20
    assert np.allclose(g.widths, 1.2 * (8.0 / 1.2) ** s, rtol=1e-14, atol=0)
    assert np.allclose(np.diff(np.log(g.widths)) / np.diff(g.faces), np.log(8.0 / 1.2) / 20.0, rtol=1e-10)
    res = SC.run(cfg, seed=0, progress=silent())
    assert abs(res.summary["mass_balance"]) < 1e-12
    assert res.summary["shock_error_max_over_dr"] <= 1.0
