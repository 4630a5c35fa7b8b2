"""Rough edges a new user hit (issue 15 §4): each is a behaviour that can regress."""
from __future__ import annotations

import argparse
import json
import os
import stat

import numpy as np
import pandas as pd
import pytest

from comparison.commands import main as cli, reproduce
from comparison.runs.runner import builtin_scenes, check_resolved, load_scene
from comparison.pipeline.scene import NAME_MAX, SceneError, UnresolvedRunError
from comparison.pipeline.store import write_json


# --- files follow the umask -------------------------------------------------------------------

@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o027, 0o640)])
def test_atomic_files_follow_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == mode


# --- scene metadata is bounded ----------------------------------------------------------------

def test_a_huge_name_is_refused_before_any_work():
    with pytest.raises(SceneError, match=rf"name: {NAME_MAX + 1} characters; allowed: a string of at most {NAME_MAX}"):
        load_scene("fig2", [f'name="{"x" * (NAME_MAX + 1)}"'])


# --- one rule for keys of effects that are off ------------------------------------------------

@pytest.mark.parametrize("scene, key, effect", [
    ("evacuation", "forces.kappa=100", "friction"),   # friction is on by default: turn it off below
    ("hopper", "hopper.friction=0.3", "friction"),
])
def test_keys_of_an_effect_that_is_off_are_refused_for_every_model(scene, key, effect):
    effects = {"evacuation": 'effects=["repulsion","body_force","walls"]', "hopper": None}[scene]
    sets = [key] + ([effects] if effects else [])
    with pytest.raises(SceneError, match=rf"{key.split('=')[0]}: applies only with the effect '{effect}'"):
        load_scene(scene, sets)


def test_validate_lists_keys_of_effects_that_are_off_apart(capsys):
    assert cli.main(["validate", "hopper"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert "friction" not in shown["hopper"]
    assert shown["inactive_keys"]["hopper.friction"] == "effect 'friction' is off"


# --- describe and scenes ----------------------------------------------------------------------

@pytest.mark.parametrize("name, model", [("evacuation", "social_force"), ("fig2", "shell"), ("hopper_clog", "hopper")])
def test_describe_accepts_scene_names(capsys, name, model):
    # a scene name describes exactly its model: the same text as the model's name, and not every model's
    assert cli.main(["describe", model]) == 0
    by_model = capsys.readouterr().out
    assert cli.main(["describe", name]) == 0
    assert capsys.readouterr().out == by_model
    assert cli.main(["describe"]) == 0
    assert len(capsys.readouterr().out) > len(by_model)


def test_scenes_show_model_and_description(capsys):
    assert cli.main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(builtin_scenes())
    fig2 = next(ln for ln in lines if ln.startswith("fig2 "))
    assert "shell" in fig2 and "Fig. 2" in fig2


def _actions(parser: argparse.ArgumentParser, path: str = "egress"):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _actions(sp, f"{path} {name}")
        elif not isinstance(a, argparse._HelpAction):
            yield path, a


def test_every_argument_has_help_text():
    missing = [f"{path} {a.option_strings or a.dest}" for path, a in _actions(cli._parser()) if not a.help]
    assert not missing, missing


# --- messages that contradict themselves ----------------------------------------------------

def test_refused_dt_limit_is_printed_below_the_refused_value():
    from discrete.hopper import _floor_sig

    assert _floor_sig(0.017849) == "0.0178" and float(_floor_sig(0.0178)) <= 0.0178
    assert _floor_sig(0.0179999) == "0.0179"
    assert _floor_sig(2.0) == "2.00"


# --- calibrate validates every run before the first -------------------------------------------

@pytest.mark.parametrize("sets, match", [
    (["hopper.duration=-1"], "hopper.duration"),
    (["sampling.transient=30"], "pilot run"),
    (["hopper.duration=5"], "sampling.transient"),
])
def test_calibrate_refuses_before_any_work(tmp_path, capsys, sets, match):
    out = tmp_path / "cal"
    argv = ["calibrate", "hopper", "--out", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    assert cli.main(argv) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_transient_not_shorter_than_the_run_is_refused():
    with pytest.raises(SceneError, match="sampling.transient: 70 is not shorter than hopper.duration"):
        load_scene("hopper", ["sampling.transient=70"])


# --- a run that is not resolved fails loudly --------------------------------------------------

@pytest.mark.parametrize("model, summary, match", [
    ("hopper", {"n_outside": 10563, "max_speed": 208.0, "max_penetration": 0.05}, "n_outside = 10563"),
    ("hopper", {"n_outside": 0, "max_speed": 3.0, "max_penetration": 0.3}, "max_penetration = 0.3 d"),
    ("social_force", {"wall_crossings": 2500, "max_speed_mps": 9.0}, "wall_crossings = 2500"),
])
def test_unresolved_runs_are_refused(model, summary, match):
    cfg = {"model": model, "name": "t"}
    with pytest.raises(UnresolvedRunError, match=match):
        check_resolved(cfg, summary)


@pytest.mark.parametrize("model, summary", [
    ("hopper", {"n_outside": 0, "max_speed": 3.0, "max_penetration": 0.07}),
    ("social_force", {"wall_crossings": 0, "max_speed_mps": 2.0}),
])
def test_resolved_runs_pass(model, summary):
    check_resolved({"model": model}, summary)


def test_an_unresolved_hopper_run_exits_3_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "h"
    rc = cli.main(["run", "hopper", "--out", str(out), "--quiet", "--set", "hopper.restitution=1.0",
                   "--set", "solver.iterations=1", "--set", "hopper.duration=15"])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "not physically resolved" in err
    assert not (out / "run.json").exists()


# --- progress shares follow the studies' cost ------------------------------------------------

def test_progress_shares_are_proportional_to_cost():
    names = list(reproduce.STUDIES)
    shares = reproduce._progress_shares(names, "quick")
    assert shares[0][0] == 0.0 and shares[-1][1] == 1.0
    assert all(a[1] == pytest.approx(b[0]) for a, b in zip(shares, shares[1:]))
    cost = reproduce.STUDY_COST_S["quick"]
    w = {n: hi - lo for n, (lo, hi) in zip(names, shares)}
    assert w["hopper"] / w["continuum"] == pytest.approx(cost["hopper"] / cost["continuum"])


# --- figures ---------------------------------------------------------------------------------

def test_intermittency_fit_is_drawn_only_where_the_data_can_show_it(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from comparison.stats import exponential_gof
    from figures import evacuation as fe

    rng = np.random.default_rng(1)
    sizes = rng.geometric(0.2, 200)
    fit = exponential_gof(sizes, n_resamples=9, seed=1)
    captured = {}
    monkeypatch.setattr(fe, "_save", lambda fig, path: captured.setdefault("fig", fig) and path)
    fe.draw_intermittency({"x": rng.exponential(1.0, 300)}, {}, {"x": sizes}, {"x": fit}, tmp_path / "f.png", t_clog=2.0)
    b = captured["fig"].axes[1]
    assert b.get_ylim()[0] >= 0.5 / sizes.size * 0.999
    for line in b.get_lines():
        y = np.asarray(line.get_ydata(), float)
        if y.size:
            assert y.min() >= 0.5 / sizes.size * 0.999
    plt.close(captured["fig"])


def test_did_not_finish_marker_is_drawn_above_the_mean(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from figures import evacuation as fe

    captured = {}
    monkeypatch.setattr(fe, "_save", lambda fig, path: captured.setdefault("fig", fig) and path)
    summary = pd.DataFrame(dict(v0=[0.6, 1.0], mean=[600.0, 200.0], ci_lo=[600.0, 190.0], ci_hi=[600.0, 210.0],
                                flow_mean=[0.3, 1.0], flow_sd=[0.0, 0.1]))
    runs = pd.DataFrame(dict(v0=[0.6, 0.6, 1.0, 1.0], evac_time_s=[600.0, 600.0, 195.0, 205.0],
                             censored=[True, True, False, False]))
    fe.draw_faster_is_slower(summary, runs, tmp_path / "f.png")
    a = captured["fig"].axes[0]
    dnf = [ln for ln in a.get_lines() if ln.get_label().startswith("run did not finish")]
    mean_z = max(c.get_zorder() for c in a.containers[0].get_children()) if a.containers else 2
    assert dnf and dnf[0].get_zorder() > mean_z
    plt.close(captured["fig"])


def test_a_narrow_valid_hopper_runs_without_numpy_warnings(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # e.g. 0/0 on shells of zero accessible area
        rc = cli.main(["run", "hopper", "--out", str(tmp_path / "n"), "--quiet", "--set", "hopper.width=4",
                       "--set", "hopper.orifice_width=1.5", "--set", "hopper.n_particles=30",
                       "--set", "hopper.duration=15", "--set", "sampling.transient=5"])
    assert rc == 0


def test_unresolved_hint_names_the_engines_own_setting():
    lam = {"model": "hopper", "hopper": {"engine": "lammps"}}
    with pytest.raises(UnresolvedRunError, match="overlap_target"):
        check_resolved(lam, {"n_outside": 0, "max_penetration": 0.2})
