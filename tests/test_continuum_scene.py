"""Scene adapter: SCHEMA validation, run on tiny grids, tables, effects, cross-field checks."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import continuum as C
from comparison import models
from comparison.pipeline.progress import silent
from comparison.pipeline.scene import SceneError, apply_overrides, load_toml, validate
import comparison.models.continuum as SC

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def _cfg(name, *sets):
    raw = apply_overrides(load_toml(SCENES / f"{name}.toml"), list(sets))
    return validate(raw, {"continuum": SC.SCHEMA})


def test_registered():
    assert models.adapter("continuum") is SC
    assert "continuum" in models.schemas()


def test_fig1a_scene_matches_caption_reading():
    cfg = _cfg("fig1a")
    b = SC.build(cfg)
    # lengths in units of r_crit(Q_in): Q_in = pi/4 gives r_crit = 1; r0 = 2 r_crit, r_in = 12 r_crit
    assert C.r_crit(b["Q_in"]) == pytest.approx(1.0, rel=1e-15)
    assert b["grid"].r0 == 2.0 and b["grid"].r_in == 12.0
    assert isinstance(b["exit"], C.FreeExit)
    # inflow density rho_-(12, Q_in) = 0.0213 (the lead's reading of the caption)
    assert float(C.rho_stationary(12.0, b["Q_in"], "free")) == pytest.approx(0.0213, abs=5e-5)


def test_fig1a_literal_caption_reading():
    cfg = _cfg("fig1a", 'flow.given="rho_in"')
    b = SC.build(cfg)
    assert isinstance(b["inlet"], C.InflowDensity) and b["inlet"].rho_in == 0.01
    # rho = 0.01 at r = 12 carries Q = 0.1188 pi, so r0 = 2 is 4.2 r_crit(Q_in)
    assert b["Q_in"] == pytest.approx(0.1188 * np.pi, rel=1e-12)
    assert 2.0 / C.r_crit(b["Q_in"]) == pytest.approx(4.21, abs=0.01)


def test_fig1b_scene_matches_caption():
    cfg = _cfg("fig1b")
    b = SC.build(cfg)
    assert b["Q_out"] == pytest.approx(2 * 0.5 * 0.25, rel=1e-15)
    # rho(2.8) = 0.1 means r_crit(Q_in) = 2.8 * 0.09 * 4 = 1.008: the caption's 2.8 r_crit within 1 %
    assert C.r_crit(b["Q_in"]) == pytest.approx(1.008, rel=1e-12)
    assert b["grid"].r0 / C.r_crit(b["Q_in"]) == pytest.approx(0.5, rel=0.01)


def test_run_fig1a_tiny():
    cfg = _cfg("fig1a", "grid.n_cells=40")
    res = SC.run(cfg, seed=1, progress=silent())
    prof = res.tables["profile"]
    assert list(prof.columns) == ["t", "r", "rho"]
    assert sorted(prof["t"].unique()) == [0.0, 2.0, 4.0, 6.0, 8.0, 40.0]
    s = res.summary
    assert s["residual"] < 1e-12  # the last output time is converged
    assert abs(s["mass_balance"]) < 1e-13
    # first order with dr = 0.25: L1 ~ 0.4 dr * |d rho_-/dr| ~ 1e-3 (numerics §2.3 scaling)
    assert 1e-5 < s["L1_error_free"] < 5e-3
    st = res.tables["stationary"]
    assert list(st.columns) == ["r", "rho_free", "rho_jammed"]


def test_run_fig1b_tiny_has_shock_table():
    cfg = _cfg("fig1b", "grid.n_cells=60", "output.n_shock_times=9")
    res = SC.run(cfg, seed=1, progress=silent())
    sh = res.tables["shock"]
    assert list(sh.columns) == ["t", "R_numerical", "R_theory", "error_over_dr"]
    assert len(sh) == 9
    assert res.summary["shock_error_max_over_dr"] <= 1.0  # numerics §2.4: O(dr), <= 1 dr
    assert res.summary["R_final_theory"] == pytest.approx(2.24110, abs=1e-5)


def test_effects_change_code_paths():
    base = _cfg("fig1a", "grid.n_cells=30", "output.t_end=1.0", "output.profile_times=[0.0, 1.0]")
    b = SC.build(base)
    assert b["grid"].geometry == "polar" and isinstance(b["inlet"], C.InflowRate)
    planar = _cfg("fig1a", "grid.n_cells=30", 'effects=["inflow"]', "flow.Q_in=0.1", "output.t_end=1.0",
                  "output.profile_times=[0.0, 1.0]")
    assert SC.build(planar)["grid"].geometry == "planar"
    res = SC.run(planar, seed=0, progress=silent())
    assert abs(res.summary["mass_balance"]) < 1e-13
    closed = _cfg("fig1a", "grid.n_cells=30", 'effects=["geometric_source"]', "output.t_end=1.0",
                  "output.profile_times=[0.0, 1.0]")
    res = SC.run(closed, seed=0, progress=silent())
    assert res.summary["inflow"] == 0.0
    cap = _cfg("fig1a", "grid.n_cells=30", 'effects=["geometric_source", "inflow", "capacity_exit"]',
               "exit.Q_out=0.3", "output.t_end=5.0", "output.profile_times=[0.0, 5.0]")
    res = SC.run(cap, seed=0, progress=silent())
    assert res.summary["flux_out"] <= 0.3


def test_weidmann_and_muscl_scene():
    cfg = _cfg("fig1a", "grid.n_cells=30", 'fundamental.relation="weidmann"', "flow.Q_in=5.0",
               'solver.scheme="muscl"', "solver.rk=3", "output.t_end=2.0", "output.profile_times=[2.0]",
               "initial.hump_amplitude=0.5")
    res = SC.run(cfg, seed=0, progress=silent())
    rho = res.tables["profile"]["rho"].to_numpy()
    assert np.all((rho >= 0) & (rho <= 5.4))


@pytest.mark.parametrize("sets, key", [
    (["grid.n_cells=2"], "grid.n_cells"),
    (["geometry.r_in=1.0"], "geometry.r_in"),
    (['flow.given="rho_in"', "flow.rho_in=2.0"], "flow.rho_in"),
    (['flow.given="inflow"'], "flow.given"),
    (["flow.Q_in=100.0"], "flow.Q_in"),
    (['solver.scheme="muscl"', "solver.cfl=0.8"], "solver.cfl"),
    (['initial.profile="step"'], "initial.step_R0"),
    (["initial.hump_centre=30.0"], "initial.hump_centre"),
    (["output.profile_times=[0.0, 100.0]"], "output.profile_times"),
    (["grid.stretch=5.0"], "grid.stretch"),
    (['solver.scheme="weno"'], "solver.scheme"),
    (['effects=["magic"]'], "effects"),
])
def test_bad_scenes(sets, key):
    with pytest.raises(SceneError, match=key):
        _cfg("fig1a", *sets)


def test_step_needs_existing_rho_plus():
    # Q_out above pi r0 q_max: r_crit(Q_out) > r0, rho_+ undefined at the exit
    with pytest.raises(SceneError, match="exit.Q_out"):
        _cfg("fig1b", "exit.Q_out=0.5")


def test_jammed_inflow_density_sends_its_demand():
    # a ghost state above rho_c sends D(rho_in) = q_max (Godunov boundary flux), not q(rho_in):
    # the scene's Q_in must be the flow the inlet really supplies when not throttled
    cfg = _cfg("fig1a", 'flow.given="rho_in"', "flow.rho_in=0.8", "grid.n_cells=40", "output.t_end=1.0",
               "output.profile_times=[1.0]", 'initial.profile="uniform"', "initial.rho=0.0")
    b = SC.build(cfg)
    assert b["Q_in"] == pytest.approx(np.pi * 12.0 * 0.25, rel=1e-14)  # w(r_in) q_max
    res = SC.run(cfg, seed=0, progress=silent())
    # empty domain: the first inflow face flux is the full demand w(r_in) q_max
    h = res.tables["history"]
    assert h["flux_in"].iloc[-1] == pytest.approx(b["Q_in"], rel=1e-12)
    assert res.summary["rho_in"] == 0.8
