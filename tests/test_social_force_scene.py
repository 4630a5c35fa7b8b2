"""Social-force geometry (default room, JuPedSim XML) and the scene adapter / egress run."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparison import models
from comparison.columns import ESCAPE_EVENT_COLUMNS, SHELL_OCCUPANCY_COLUMNS, TRANSITION_COLUMNS
from comparison.runs.runner import load_scene, run_scene
from comparison.pipeline.scene import SceneError
from discrete import geometry as geo
from discrete import social_force as sf

AO = Path(__file__).resolve().parents[1] / "comparison" / "data" / "pedestrian_bottleneck" / "ao_300_geo.xml"


def test_read_ao300_geometry_xml():
    g = geo.read_geometry_xml(AO)
    assert g.unit == "m"
    assert g.walls.shape == (12, 4)  # 13 vertices, the last repeats the first
    assert len(g.subrooms) == 1 and len(g.subrooms[0]) == 12
    # the bottleneck: x in [-0.60, 2.40] (3.0 m), y in [-0.53, 0.53] (data README)
    xs = sorted({round(v, 2) for v in g.walls[:, [0, 2]].ravel()})
    assert xs == [-2.25, -0.6, 2.4, 4.0]
    assert geo.polygon_area(g.subrooms[0]) == pytest.approx(6.25 * 14.75 - (1.65 + 1.6) * 1.06, rel=1e-9)
    seg = geo.segments_from_xml(AO)
    assert seg.shape == (12, 2, 2)


def test_bad_geometry_xml(tmp_path):
    p = tmp_path / "g.xml"
    p.write_text("<geometry unit='ft'><rooms/></geometry>")
    with pytest.raises(ValueError, match="unit"):
        geo.read_geometry_xml(p)
    p.write_text("<notgeometry/>")
    with pytest.raises(ValueError, match="geometry"):
        geo.read_geometry_xml(p)
    with pytest.raises(ValueError, match="no such"):
        geo.read_geometry_xml(tmp_path / "missing.xml")


def test_run_in_the_ao300_room_with_late_entries():
    # 30 people in the waiting area, half of them entering later, through the 3 m bottleneck
    rng = np.random.default_rng(0)
    xy = np.column_stack([np.linspace(-1.8, 3.5, 6).repeat(5), np.tile(np.linspace(-7.5, -3.5, 5), 6)])
    t_enter = np.where(np.arange(30) % 2 == 0, 0.0, rng.uniform(0, 3, 30))
    res = sf.run(n_pedestrians=None, door_width=None, geometry_xml=AO, door=((-0.60, 0.53), (2.40, 0.53)),
                 starts=np.column_stack([t_enter, xy]), desired_speed=1.3, duration=25.0, seed=1,
                 trajectories=True, sample_dt=1 / 16)
    d = res.diagnostics
    assert res.params["outward"] == pytest.approx((0.0, 1.0))
    assert d["wall_crossings"] == 0
    assert d["n_evacuated"] == 30  # a 3 m bottleneck passes 30 people within 25 s
    assert d["n_evacuated"] + d["n_present"] + d["n_waiting"] == 30
    # the shells use the room polygon as domain: no shell area exceeds its half-annulus
    sh = res.shells
    assert (sh["area"] <= np.pi * (sh["r"] + 0.6) ** 2).all()
    # each person is first seen where and when they entered: at the entry time, or later if the
    # spot was taken (the crowd walks over the late entrants' spots)
    t_in = res.final["t_entered"].to_numpy()
    assert np.all(t_in >= t_enter - 1e-12)
    assert np.all(t_in[t_enter == 0.0] == 0.0)
    delayed = t_in > t_enter + 1e-9
    assert d["entries_delayed"] == delayed.sum() > 0
    assert d["entry_delay_total_s"] == pytest.approx(np.sum(t_in - t_enter)[()], abs=1e-9)
    first = res.trajectories.sort_values("t").groupby("particle").first()
    np.testing.assert_allclose(first["t"].to_numpy(), np.ceil(t_in * 16 - 1e-9) / 16, atol=1e-9)
    np.testing.assert_allclose(first[["x", "y"]].to_numpy()[t_enter == 0.0], xy[t_enter == 0.0])


def test_custom_walls_need_a_door():
    with pytest.raises(ValueError, match="door"):
        sf.run(n_pedestrians=None, walls=[((0, 0), (1, 0))], starts=[[0, 0.5, 0.5]], duration=1.0, seed=0)


def test_scene_runs_and_writes_the_tables(tmp_path):
    cfg = load_scene("scenes/evacuation.toml", ["crowd.n_pedestrians=30", "crowd.duration=10",
                                                 "output.trajectories=true"])
    run_scene(cfg, tmp_path / "out", seed=1)
    out = tmp_path / "out"
    ev = pd.read_parquet(out / "events.parquet")
    assert list(ev.columns) == list(ESCAPE_EVENT_COLUMNS)
    assert list(pd.read_parquet(out / "shells.parquet").columns) == list(SHELL_OCCUPANCY_COLUMNS)
    assert list(pd.read_parquet(out / "transitions.parquet").columns) == list(TRANSITION_COLUMNS)
    tr = pd.read_parquet(out / "trajectories.parquet")
    assert list(tr.columns) == list(sf.TRAJECTORY_COLUMNS)
    summary = json.loads((out / "run.json").read_text())["summary"]
    assert summary["n_evacuated"] == len(ev)
    assert summary["wall_crossings"] == 0
    # the same scene through the Python API gives the same exit times
    direct = sf.run(**models.adapter("social_force").run_kwargs(cfg, 1))
    np.testing.assert_allclose(ev["t"].to_numpy(), direct.exit_times)


@pytest.mark.parametrize("override, match", [
    ("crowd.door_width=0.4", "door_width"),
    ("crowd.diameter_min=0.9", "diameter_min"),
    ("geometry.walls=[0, 0, 1]", "geometry.walls"),
    ("geometry.walls=[0, 0, 1, 0]", "geometry.door"),
    ("forces.cutoff=0.3", "cutoff"),
    ("output.sample_dt=0.5", "sample_dt"),
    ("crowd.n_pedestrians=0", "n_pedestrians"),
    ("numerics.dt_safety=3", "dt_safety"),
])
def test_scene_refuses_bad_keys(override, match):
    with pytest.raises(SceneError, match=match):
        load_scene("scenes/evacuation.toml", [override])


def test_output_estimate_and_guard():
    ad = models.adapter("social_force")
    cfg = load_scene("scenes/evacuation.toml")
    small = ad.estimate_output_bytes(cfg)
    assert 0 < small < 1e8
    with pytest.raises(SceneError, match="GB"):
        load_scene("scenes/evacuation.toml", ["output.trajectories=true", "output.sample_dt=0.001",
                                              "crowd.n_pedestrians=20000", "crowd.room_width=300",
                                              "crowd.room_depth=300", "crowd.duration=1000"])
