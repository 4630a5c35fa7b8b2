"""The ``shell`` scene: schema, effects, CLI overrides, tables."""
from __future__ import annotations


import numpy as np
import pandas as pd
import pytest

from comparison.runs.runner import load_scene, run_scene
from comparison.pipeline.progress import silent
from comparison.pipeline.scene import SceneError
from comparison.models.shell import SCHEMA, run
from continuum import shell_model as sm


def test_fig2_scene_validates_with_api_key_names():
    cfg = load_scene("scenes/fig2.toml", ["shell.r0_over_dr=3", "shell.steps=2000"])
    assert cfg["model"] == "shell" and cfg["shell"]["r0_over_dr"] == 3.0
    assert cfg["effects"] == ["coordination_noise", "inflow"]
    # every [shell] key except stop_threshold is a keyword of continuum.shell_model.run
    import inspect
    params = inspect.signature(sm.run).parameters
    assert set(SCHEMA.sections["shell"]) - {"stop_threshold"} <= set(params)


@pytest.mark.parametrize("override,key", [
    ("shell.r0_over_dr=0", "shell.r0_over_dr"), ("shell.variant=foo", "shell.variant"),
    ("shell.steps=0", "shell.steps"), ("shell.bogus=1", "shell.bogus"),
])
def test_bad_scene_values_name_the_key(override, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        load_scene("scenes/fig2.toml", [override])


def test_particles_without_noise_is_refused_before_work():
    with pytest.raises(SceneError, match="coordination_noise"):
        load_scene("scenes/fig2.toml", ["shell.variant=particles", 'effects=["inflow"]'])


def test_run_matches_library_and_summary():
    cfg = load_scene("scenes/fig2.toml", ["shell.steps=5000", "shell.record_occupancy=true", "shell.n_shells=10"])
    res = run(cfg, seed=17, progress=silent())
    direct = sm.run(r0_over_dr=5.0, steps=5000, n_shells=10, seed=17)
    np.testing.assert_array_equal(res.tables["outflow"]["outflow"].to_numpy(), direct.outflow)
    assert list(res.tables["outflow"].columns) == ["step", "outflow", "inflow"]
    assert res.tables["outflow"]["step"].iloc[0] == direct.params["burn_in"]
    occ = res.tables["occupancy"]
    assert list(occ.columns) == ["t", "shell", "r", "n", "area"] and len(occ) == 5000 * 11
    s = res.summary
    assert s["mean_outflow"] == pytest.approx(direct.mean_outflow)
    assert s["stopped_fraction"] == pytest.approx(np.mean(direct.outflow <= 0.5))
    assert s["n_avalanches"] > 0 and s["balance_max"] < 1e-9


def test_effects_off_take_other_paths():
    cfg = load_scene("scenes/fig2.toml", ["shell.steps=500", "effects=[]", "shell.initial=jammed"])
    a = run(cfg, seed=1, progress=silent())
    b = run(cfg, seed=2, progress=silent())
    # no noise: seed-independent; no inflow: nothing enters
    np.testing.assert_array_equal(a.tables["outflow"]["outflow"], b.tables["outflow"]["outflow"])
    assert a.summary["total_in"] == 0.0


def test_cli_run_writes_tables(tmp_path):
    cfg = load_scene("scenes/fig2.toml", ["shell.steps=1000"])
    run_scene(cfg, tmp_path / "out", seed=3, progress=silent())
    df = pd.read_parquet(tmp_path / "out" / "outflow.parquet")
    assert len(df) == 1000 and (tmp_path / "out" / "run.json").exists()
