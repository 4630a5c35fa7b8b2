"""Switched particle/gap solver (continuum.gap), the mean-field shell model (continuum.mean_field) and the
paper's gap-propagation statements (issue 19). Long checks are ``@pytest.mark.slow``."""
from __future__ import annotations

import math

import numpy as np
import pytest

import continuum as C
from continuum import gap as G
from continuum import mean_field as MF
from continuum import shell_model as S
from continuum.grid import Grid


def _ok(sol, rho_max=1.0):
    assert np.all(np.isfinite(sol.rho)) and np.all(np.isfinite(sol.rho_exit))
    assert sol.rho.min() >= 0.0 and sol.rho.max() <= rho_max
    assert sol.rho_exit.min() >= 0.0 and sol.rho_exit.max() <= rho_max
    # balance relative to max(M0, M, in, out): the round-off of ~1e3 steps of sums
    assert sol.mass_balance < 1e-12


# --- the mean-field shell model ------------------------------------------------------------------
def test_mean_field_with_p_one_is_the_shell_models_deterministic_limit_bit_for_bit():
    a = S.run(r0_over_dr=5.0, steps=1500, seed=1, coordination_noise=False, n_shells=40, burn_in=50)
    b = MF.run(r0_over_dr=5.0, steps=1500, p=lambda f, r: np.ones_like(f * r), n_shells=40, burn_in=50)
    assert np.array_equal(a.outflow, b.outflow)
    assert np.array_equal(a.final_occupancy, b.final_occupancy)


def test_mean_field_table_of_the_paper_law_matches_its_closed_form():
    # the callable path tabulates p on 1025 fills per shell; linear interpolation of the paper's p
    # (second derivative <~ 3 r fill^-4 near fill = 1) errs by <~ 1e-4 relative on these grids
    kw = dict(r0_over_dr=4.0, steps=3000, n_shells=60, burn_in=0, q_in=4.0)
    a = MF.run(**kw)
    b = MF.run(p=S.p_unobstructed, **kw)
    assert b.mean_outflow == pytest.approx(a.mean_outflow, rel=2e-3)
    assert a.balance_max < 1e-9


def test_mean_field_bad_input():
    with pytest.raises(ValueError, match="r0_over_dr"):
        MF.run(r0_over_dr=-1.0, steps=10)
    with pytest.raises(ValueError, match="p:"):
        MF.run(r0_over_dr=4.0, steps=10, n_shells=5, burn_in=0, p=lambda f, r: 2.0 + 0 * f * r)
    with pytest.raises(ValueError, match="initial"):
        MF.run(r0_over_dr=4.0, steps=10, initial="full")


# --- the switched solver: hard cases ---------------------------------------------------------------
def test_rho_max_everywhere_closed_is_exactly_still_and_all_gap():
    g = Grid.polar(3.0, 23.0, 20)
    sol = G.solve_switched(g, np.ones(20), [5.0, 10.0], step=1.0, exit="closed")
    assert np.all(sol.rho == 1.0)
    assert np.all(sol.regime[:, 1:] == 1)  # every interior face: eq. min's second term binds
    assert sol.history["outflow"].iloc[-1] == 0.0


@pytest.mark.parametrize("particle", G.PARTICLE_FLUXES)
def test_rho_max_everywhere_with_the_exit_open_dissolves_only_through_gaps(particle):
    g = Grid.polar(4.0, 24.0, 20)
    sol = G.solve_switched(g, np.ones(20), np.linspace(10, 400, 40), step=1.0, particle=particle, exit="eleven",
                           rho_exit0=1.0)
    _ok(sol)
    assert sol.history["outflow"].iloc[-1] > 0
    assert sol.gap_face_share > 0.5  # the packed queue switches to gap propagation


def test_switching_at_every_cell():
    # alternate packed and half-empty cells: every face whose sending cell is packed is a gap face
    n = 30
    g = Grid.polar(5.0, 35.0, n)
    rho0 = np.where(np.arange(n) % 2 == 0, 1.0, 0.3)
    sol = G.solve_switched(g, rho0, [0.0, 20.0], step=1.0, particle="mean_field", Q_in=2.0)
    s = G.switching_fraction(g, 1.0)[:n]
    expect = (rho0 > s).astype(np.int8)
    expect[0] = rho0[0] > (math.pi * 10.0 ** 2 / 8) / (1.0 * g.widths[0])  # exit half-disc, s_0 = A0/(l w0)
    assert np.array_equal(sol.regime[0], expect)
    assert expect[1:].sum() == (n - 1) // 2 + 0  # every second interior face
    _ok(sol)


@pytest.mark.parametrize("r0_over_step", [1.0, 0.5, 1e-3])
@pytest.mark.parametrize("exit", ["eleven", "free"])
def test_r_towards_dr(r0_over_step, exit):
    step = 1.0
    g = Grid.polar(r0_over_step * step, r0_over_step * step + 10.0, 40)
    sol = G.solve_switched(g, np.full(40, 0.95), np.linspace(1, 50, 10), step=step, particle="mean_field",
                           Q_in=0.5, exit=exit)
    _ok(sol)


@pytest.mark.parametrize("seed", range(6))
def test_random_states_geometries_and_laws_stay_in_bounds_and_conserve(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 60))
    if seed % 3 == 0:
        g = Grid.polar(rng.uniform(0.5, 6.0), rng.uniform(8.0, 30.0), n)
    elif seed % 3 == 1:
        x = np.linspace(0.0, rng.uniform(5, 20), n + 1)
        g = Grid.channel(x, 1.0 + rng.uniform(0.0, 1.0) * x)  # converging towards the exit
    else:
        x = np.linspace(0.0, 10.0, n + 1)
        g = Grid.channel(x, 5.0 - 0.3 * x)  # widening towards the exit: never gap
    a, b = rng.uniform(0.0, 1.0, 2)
    law = G.GapLaw(p=lambda f, r: np.clip(a + b * (1 - f) * np.tanh(r), 0.0, 1.0)) if seed % 2 else G.GapLaw()
    rho0 = rng.choice([0.0, 1.0, 0.5, 0.99], n) * rng.uniform(0.9, 1.0, n)
    sol = G.solve_switched(g, rho0, np.linspace(0, 30, 7), step=rng.uniform(0.1, 3.0),
                           particle=["lwr", "mean_field"][seed % 2], law=law, Q_in=float(rng.uniform(0, 3)),
                           exit=["eleven", "free", "closed"][seed % 3], rho_exit0=float(rng.uniform(0, 1)))
    _ok(sol)


def test_without_switching_the_lwr_flux_is_the_existing_godunov_solver():
    # densities well below s_j rho_max (step small): no face switches, the scheme is eq. cont's
    # first-order Godunov with the same time step, to the last bit
    g = Grid.polar(2.0, 12.0, 80)
    rho0 = 0.8 * np.exp(-((g.centres - 7.0) / 1.5) ** 2)
    t = [1.0, 4.0]
    a = G.solve_switched(g, rho0, t, step=0.01, particle="lwr", Q_in=None, exit="free")
    b = C.solve(g, C.greenshields(), rho0, t, inlet=C.ClosedInlet(), exit=C.FreeExit(), scheme=C.Scheme("godunov"))
    assert a.regime.sum() == 0
    assert np.max(np.abs(a.rho[-1] - b.rho)) == 0.0


def test_gap_speed_in_a_packed_queue_on_a_fine_grid():
    # packed polar queue, closed exit, a small gap at r ~ 20 step: the gap content w rho-hat moves with
    # v0 p(rho_max, r/step) s(r) (the flux v0 p s w rho-hat over w), s = 1 - step/r; the centroid of the
    # gap content moves exactly with the content-weighted speed. Tolerance: the speed varies by < 1 %
    # over the gap's spread (a few step) at r ~ 20-25 step.
    step = 1.0
    g = Grid.polar(2.0, 60.0, 58 * 8)
    rho0 = np.ones(g.n_cells)
    sel = np.abs(g.centres - 20.0) < 0.5
    rho0[sel] = 0.998  # small: p(rho, r) ~ X + r (rho-hat/rho)^3 would speed a deeper gap up (2 %: +1 %)
    T = 1500.0
    sol = G.solve_switched(g, rho0, [0.0, T], step=step, exit="closed")
    Gc = g.areas * (1.0 - sol.rho)
    R = (Gc * g.centres).sum(axis=1) / Gc.sum(axis=1)
    v = (R[1] - R[0]) / T
    rr = np.linspace(R[0], R[1], 200)
    law = G.GapLaw()
    v_pred = 1.0 / np.mean(1.0 / (law(np.ones_like(rr), rr / step) * (1 - step / rr)))
    assert v == pytest.approx(v_pred, rel=0.01)
    # the paper's V-hat = v0 eps (gamma - dr/r) differs from it by the factor s and p = X/(1+X) ~ X
    assert v == pytest.approx(float(np.mean(G.gap_speed_queue(rr))), rel=0.06)


def test_switched_at_h_equal_step_is_the_mean_field_shell_model():
    # the mean-field shell model is the switched solver's discretisation at h = step (dt = dr/v0, areas at
    # the inner radius): the particles out of a draining jam agree to < 1 % (measured 0.05-0.3 %)
    from comparison.studies.gap import convergence_table
    t = convergence_table([6, 12], refine=(1,))
    assert np.all(np.abs(t["rel_diff_h1"]) < 0.01)


def test_callable_law_matches_the_closed_form():
    g = Grid.polar(4.0, 40.0, 36)
    rho0 = np.ones(36)
    kw = dict(step=1.0, particle="mean_field", Q_in=1.0, exit="eleven")
    a = G.solve_switched(g, rho0, [300.0], **kw)
    b = G.solve_switched(g, rho0, [300.0], law=G.GapLaw(p=S.p_unobstructed), **kw)
    assert b.history["outflow"].iloc[-1] == pytest.approx(a.history["outflow"].iloc[-1], rel=2e-3)


def test_progress_between_chunks(monkeypatch):
    monkeypatch.setattr(G, "CHUNK_CELL_UPDATES", 200)
    calls = []
    g = Grid.polar(3.0, 13.0, 10)
    G.solve_switched(g, np.full(10, 0.5), [500.0], step=1.0, progress=lambda f, m: calls.append(f))
    assert len(calls) > 5 and calls == sorted(calls) and calls[-1] == 1.0

    def stop(f, m):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        G.solve_switched(g, np.full(10, 0.5), [50.0], step=1.0, progress=stop)


def test_bad_input_names_the_field():
    g = Grid.polar(3.0, 13.0, 10)
    rho = np.full(10, 0.5)
    for kw, field in [(dict(step=0.0), "step"), (dict(step=1.0, exit="open"), "exit"),
                      (dict(step=1.0, particle="x"), "particle"), (dict(step=1.0, cfl=1.5), "cfl"),
                      (dict(step=1.0, Q_in=-1.0), "Q_in"), (dict(step=1.0, rho_exit0=2.0), "rho_exit0"),
                      (dict(step=1.0, particle="mean_field", fd=C.weidmann()), "particle"),
                      (dict(step=1.0, law=G.GapLaw(p=lambda f, r: 1.5 + 0 * f * r)), "p:")]:
        with pytest.raises(ValueError, match=field):
            G.solve_switched(g, rho, [1.0], **kw)
    with pytest.raises(ValueError, match="rho0"):
        G.solve_switched(g, np.full(10, 1.5), [1.0], step=1.0)
    with pytest.raises(ValueError, match="r0"):
        G.solve_switched(Grid.polar(0.0, 10.0, 10), rho, [1.0], step=1.0)
    for times in ([], [-1.0, 2.0], [1.0, math.nan]):  # one check shared with continuum.solver.solve
        with pytest.raises(ValueError, match=r"times: .*\[0, inf\)"):
            G.solve_switched(g, rho, times, step=1.0)
        with pytest.raises(ValueError, match=r"times: .*\[0, inf\)"):
            C.solve(g, C.greenshields(), rho, times)


# --- the paper's width-varying switching condition on the channel scene ---------------------------------
def test_channel_scene_switching_condition():
    from comparison.studies.gap import channel_check
    # the default step (0.43 m): the queue (<= 0.88 rho_max) stays below the threshold (0.97 rho_max
    # there); no face switches and the solver is the existing Godunov run (closed inlet: bit for bit)
    a = channel_check()
    # (closed inlet: equal but for cells emptier than TINY rho_max = 1e-200, which stop sending)
    assert a["disagree"] == 0 and a["gap_faces"] == 0 and a["max_diff_godunov_closed"] < 1e-150
    assert a["max_fill"] < a["threshold_fill_there"]
    # a step long enough to switch: the regime map is the paper's w rho > [w + dx dw/dx] rho_max everywhere
    b = channel_check(2.5)
    assert b["gap_faces"] > 0 and b["disagree"] == 0
    assert b["mass_balance"] < 1e-12


# --- reversals of the front ---------------------------------------------------------------------------
def test_front_reversals_counts_turning_points_with_hysteresis():
    from comparison.analysis.fronts import front_reversals, reversal_stats
    t = np.arange(400.0)
    R = 5 + 3 * np.sin(2 * np.pi * t / 100)  # 4 periods: 8 turning points, 7 swings between them
    out = front_reversals(t, R, hysteresis=1.0)
    assert out["reversals"] == 8
    assert np.allclose(out["amplitudes"], 6.0, atol=0.01)
    assert front_reversals(t, R, hysteresis=7.0)["reversals"] == 0  # swings smaller than the hysteresis
    noisy = R + np.random.default_rng(0).uniform(-0.3, 0.3, t.size)
    assert front_reversals(t, noisy, hysteresis=1.0)["reversals"] == 8
    st = reversal_stats([__import__("pandas").DataFrame({"t": t, "R": R})] * 3, hysteresis=1.0, n_boot=99)
    assert st["rate"] == pytest.approx(8 / 399) and st["rate_lo"] <= st["rate"] <= st["rate_hi"]


# --- long checks against the paper -----------------------------------------------------------------------
@pytest.mark.slow
def test_gap_speed_in_the_stochastic_shell_model_against_v_hat():
    from comparison.studies.gap import gap_speed
    tab, _ = gap_speed(members=32, steps=12_000, seed=7)
    # the noise does not change the gap's mean speed: the ensemble is within ~3 % of the mean-field model
    assert np.all(np.abs(tab["V_stochastic"] / tab["V_mean_field"] - 1) < 0.06)
    # far from the exit the paper's V-hat holds to a few %, (measured 0.98 at r = 20-28 dr); close to it the
    # shell model's gap is faster (1.2x at 3-4 dr: it moves at p(rho_max, r + dr), one shell ahead)
    far = tab.iloc[-1]
    assert abs(far["ratio"] - 1) < 0.05
    assert tab.iloc[0]["ratio"] > 1.05


@pytest.mark.slow
def test_fig2_regimes_noise_against_mean_field():
    from comparison.studies.gap import regime_comparison
    tab, _ = regime_comparison(members=6, steps=8000, seed=3)
    t = tab.set_index(["regime", "model"])
    for m in ("stochastic", "mean-field shell", "switched mean_field"):
        assert t.loc[("free", m), "mean_outflow"] == pytest.approx(4.0, rel=1e-3)
        assert t.loc[("jammed", m), "mean_outflow"] == 0.0
    # intermittent: the noise lowers the outflow well below the mean-field value (measured 0.93 vs 1.68)
    assert t.loc[("intermittent", "stochastic"), "hi"] < 0.8 * t.loc[("intermittent", "mean-field shell"), "mean_outflow"]
    # the switched solver at h = step is the mean-field model's continuum counterpart: within 5 %
    assert t.loc[("intermittent", "switched mean_field"), "mean_outflow"] == pytest.approx(
        t.loc[("intermittent", "mean-field shell"), "mean_outflow"], rel=0.05)


def test_front_from_counts_is_the_queue_modules_front():
    from comparison.calibrate.queue import queue_front
    from comparison.studies.gap import front_from_counts
    res = S.run(r0_over_dr=4.0, steps=400, seed=2, n_shells=40, burn_in=3000, record_occupancy=True)
    occ = res.occupancy_frame()
    a = queue_front(occ, rho_threshold=0.5, max_gap=1, smooth=3)
    g = res.geometry
    b = front_from_counts(np.unique(occ["t"]), res.occupancy[:, 1:], g["area"].to_numpy()[1:], g["r"].to_numpy()[1:],
                          threshold=0.5, max_gap=1, smooth=3)
    assert np.array_equal(a["R"].to_numpy(), b["R"].to_numpy()) and np.array_equal(a["t"], b["t"])
    assert a["R"].nunique() > 2  # the front moves in this record


def test_inlined_paper_law_is_the_shell_models():
    from continuum import _gap_kernels as K
    fill = np.concatenate(([0.0, 1e-12, 0.5, 0.9, 0.999999, 1.0, 1.2], np.linspace(0, 1, 57)))
    radius = np.array([0.5, 1.0, 2.0, 2.5, 3.0, 7.0, 40.0, 1e9])
    tab = K.paper_p_table(fill, radius, 3.0, 0.4, 0.01)
    ref = S.p_unobstructed(fill[None, :], radius[:, None])
    assert np.array_equal(tab, ref)
    tab2 = K.paper_p_table(fill, radius, 2.2, 0.3, 0.05)
    assert np.array_equal(tab2, S.p_unobstructed(fill[None, :], radius[:, None], beta=2.2, gamma=0.3, epsilon=0.05))


def test_solution_tables():
    from comparison.calibrate.queue import queue_front
    g = Grid.polar(4.0, 24.0, 20)
    sol = G.solve_switched(g, np.ones(20), [0.0, 100.0, 200.0], step=1.0, exit="eleven", rho_exit0=1.0)
    p = sol.profiles()
    assert list(p.columns) == ["t", "r", "rho", "regime"] and len(p) == 60
    occ = sol.occupancy_frame()
    assert set(occ.columns) == {"t", "shell", "r", "n", "area"}
    # n / area is the density; the packed queue's front starts at the inlet and recedes (gaps come in)
    assert np.allclose(occ[occ["shell"] >= 1]["n"] / occ[occ["shell"] >= 1]["area"], sol.rho.ravel())
    R = queue_front(occ, rho_threshold=0.5)["R"].to_numpy()
    assert R[0] == pytest.approx(24.0) and R[-1] <= R[0]
