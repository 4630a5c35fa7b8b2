"""Hopper adapter and scenes: validation before work, `egress run`, tables written."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from comparison import models
from comparison.models import hopper as adapter
from comparison.runs.runner import load_scene, run_scene
from comparison.pipeline.scene import SceneError


def test_builtin_scenes_validate():
    for name in ("hopper", "hopper_clog"):
        cfg = load_scene(name)
        assert cfg["model"] == "hopper"
        assert adapter.estimate_output_bytes(cfg) > 0


def test_run_scene_writes_tables(tmp_path):
    cfg = load_scene("hopper", ["hopper.duration=4", "hopper.n_particles=200", "hopper.width=16",
                                "sampling.transient=1", "sampling.n_shells=5"])
    run_scene(cfg, tmp_path / "out", seed=1)
    out = tmp_path / "out"
    for t in ("events", "clogs", "shells", "transitions"):
        assert (out / f"{t}.parquet").exists(), t
    summary = json.loads((out / "run.json").read_text())["summary"]
    assert summary["balance"] == 0 and summary["n_exits"] > 0
    ev = pd.read_parquet(out / "events.parquet")
    assert len(ev) == summary["n_exits"]


@pytest.mark.parametrize("override, needle", [
    (["hopper.orifice_width=0.5"], "hopper.orifice_width"),
    (["solver.dt=0.5"], "solver.dt"),
    (["hopper.friction=0.5"], "friction"),              # effect not listed
    (["hopper.n_particles=2000", "hopper.height=30"], "n_particles"),  # does not fit
    (["hopper.width=6"], "width"),                      # width < D + 1
    (["solver.spatial_index='grid'"], "spatial_index"),
])
def test_bad_scene_refused(override, needle):
    with pytest.raises(SceneError, match=needle):
        load_scene("hopper", override)


def test_registered():
    assert "hopper" in models.MODELS and models.adapter("hopper") is adapter


def test_clog_scene_runs_and_estimate_bounds_the_output(tmp_path):
    cfg = load_scene("hopper_clog", ["hopper.duration=25", "hopper.n_particles=150", "hopper.width=12"])
    run_scene(cfg, tmp_path / "c", seed=3)  # a seed whose run clogs within 25 units (the plumbing is tested)
    summary = json.loads((tmp_path / "c" / "run.json").read_text())["summary"]
    assert summary["balance"] == 0 and summary["n_outside"] == 0
    clogs = pd.read_parquet(tmp_path / "c" / "clogs.parquet")
    assert list(clogs.columns) == ["start", "duration", "attempts", "method", "removed"]
    assert len(clogs) == summary["n_clogs"] >= 1
    written = sum(p.stat().st_size for p in (tmp_path / "c").glob("*.parquet"))
    assert written <= adapter.estimate_output_bytes(cfg)


def test_effect_keys_need_their_effect():
    cfg = load_scene("hopper", ["effects=['friction', 'reinjection']", "hopper.friction=0.3"])
    assert cfg["hopper"]["friction"] == 0.3
    with pytest.raises(SceneError, match="hopper.friction: applies only with the effect 'friction'"):
        load_scene("hopper", ["hopper.friction=0.3"])
