"""Cross-field check of the continuum scene (SCHEMA.check) through the command line, and the
summary keys L1_error_free / Linf_error_free.

Rule under test: a key that only applies under another geometry.kind, fundamental.relation or
solver.scheme is refused when the scene sets it (defaults never trigger it); keys of the switches
flow.given, initial.profile and of the effects may stay, but are range-checked whenever set.
A refused scene: exit status 2, one line on stderr naming the key, nothing written.
"""
from __future__ import annotations

from pathlib import Path

import pytest

import comparison.models.continuum as SC
from comparison.commands import main as cli
from comparison.runs import runner
from comparison.pipeline.progress import silent
from comparison.pipeline.scene import apply_overrides, load_toml, validate

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def _run(tmp_path, scene, *sets):
    out = tmp_path / "out"
    argv = ["run", str(SCENES / f"{scene}.toml"), "--out", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    return cli.main(argv), out


@pytest.mark.parametrize("scene, sets, key, when", [
    # out of range whatever the profile (the reviewer's case: profile = "hump")
    ("fig1a", ["initial.step_R0=100"], "initial.step_R0", "(geometry.r0=2, geometry.r_in=12)"),
    ("fig1a", ["initial.step_R0=2.0"], "initial.step_R0", "(geometry.r0=2, geometry.r_in=12)"),
    ("channel", ['initial.profile="uniform"', "initial.step_R0=25.0"], "initial.step_R0", "geometry.r_in=20"),
    ("fig1a", ['initial.profile="step"'], "initial.step_R0", "required for initial.profile = 'step'"),
    ("fig1a", ['flow.given="rho_in"', "flow.Q_in=100.0"], "flow.Q_in", "must be in [0, "),
    # keys of another mode, set explicitly
    ("fig1a", ["geometry.w_exit=1"], "geometry.w_exit", "geometry.kind = 'channel'"),
    ("fig1a", ["geometry.w_in=3.0"], "geometry.w_in", "geometry.kind = 'channel'"),
    ("fig1a", ['geometry.width_law="exponential"'], "geometry.width_law", "geometry.kind = 'channel'"),
    ("channel", ["geometry.f=0.5"], "geometry.f", "geometry.kind = 'polar'"),
    ("channel", ['geometry.kind="polar"'], "geometry.w_exit", "geometry.kind = 'channel'"),
    ("fig1a", ["fundamental.gamma=2.0"], "fundamental.gamma", "fundamental.relation = 'weidmann'"),
    ("fig1a", ["solver.rk=3"], "solver.rk", "solver.scheme = 'muscl' or 'wb2'"),
    ("fig1b", ['solver.scheme="wb"', 'solver.limiter="minmod"'], "solver.limiter",
     "solver.scheme = 'muscl' or 'wb2'"),
])
def test_refused_with_key_and_nothing_written(tmp_path, capsys, scene, sets, key, when):
    rc, out = _run(tmp_path, scene, *sets)
    err = capsys.readouterr().err
    assert rc == 2
    assert key in err and when in err, err
    assert len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not out.exists()


@pytest.mark.parametrize("scene, sets", [
    ("fig1a", []),                                  # f = 1.0 written explicitly equals the default
    ("channel", []),                                # width keys with kind = channel; f left at default
    ("fig1a", ["solver.scheme=\"muscl\"", "solver.rk=3", 'solver.limiter="minmod"']),
    ("fig1a", ['fundamental.relation="weidmann"', "fundamental.gamma=2.0", "flow.Q_in=5.0"]),
    # switches keep the alternatives' keys (in range): step_R0 with a hump, rho_in with given = Q_in
    ("fig1a", ["initial.step_R0=5.0"]),
    ("channel", ['initial.profile="uniform"']),
    # the effects are switches too: widths stay when the geometric source is off
    ("channel", ['effects=["inflow", "capacity_exit"]', "flow.Q_in=1.0"]),
])
def test_accepted(capsys, scene, sets):
    argv = ["validate", str(SCENES / f"{scene}.toml")]
    for s in sets:
        argv += ["--set", s]
    rc = cli.main(argv)
    assert rc == 0, capsys.readouterr().err


def _summary(name, *sets, drop=()):
    raw = apply_overrides(load_toml(SCENES / f"{name}.toml"), list(sets))
    for sec, key in drop:
        del raw[sec][key]
    cfg = validate(raw, {"continuum": SC.SCHEMA})
    return SC.run(cfg, seed=0, progress=silent()).summary


def test_free_error_keys_always_present():
    # channel.toml: the free branch w(x) q = 3 persons/s does not exist below x = 3.7 m > r0 = 0
    s = _summary("channel", "grid.n_cells=40", "output.n_shock_times=5")
    assert s["L1_error_free"] is None and s["Linf_error_free"] is None
    # fig1b: r0 = 0.5 < r_crit(Q_in) = 1.008
    s = _summary("fig1b", "grid.n_cells=40", "output.n_shock_times=5")
    assert s["L1_error_free"] is None and s["Linf_error_free"] is None
    # closed inlet and neither flow.Q_in nor flow.rho_in: no reference state (r0 = 2 would be above
    # r_crit of the scene's Q_in, so only the missing Q_in makes these None)
    s = _summary("fig1a", "grid.n_cells=40", 'effects=["geometric_source"]', 'initial.profile="uniform"',
                 "initial.rho=0.1", "output.t_end=1.0", "output.profile_times=[1.0]",
                 drop=[("flow", "Q_in"), ("flow", "rho_in")])
    assert s["Q_in"] is None
    assert s["L1_error_free"] is None and s["Linf_error_free"] is None
    # fig1a: r0 = 2 r_crit(Q_in), converged first-order state on dr = 0.25: L1 ~ 1e-3 (as in
    # test_continuum_scene), and the max error exceeds the mean one
    s = _summary("fig1a", "grid.n_cells=40")
    assert 1e-5 < s["L1_error_free"] < 5e-3
    assert s["L1_error_free"] <= s["Linf_error_free"] < 5e-2


def test_default_valued_key_of_another_mode_is_refused_when_written(tmp_path, capsys):
    """The check sees which keys the scene wrote, so a key written with its default value in the
    wrong mode is refused too, and the same key left out is not."""
    from comparison.commands import main as cli

    out = tmp_path / "o"
    code = cli.main(["run", "channel", "--out", str(out), "--quiet", "--set", "geometry.f=1.0"])
    assert code == 2 and "geometry.f applies only when geometry.kind" in capsys.readouterr().err
    assert not out.exists()
    runner.load_scene("channel")  # f not written: accepted
