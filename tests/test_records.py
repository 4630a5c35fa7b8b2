"""The Record (comparison/records/record.py): its geometry is the one the old derivations gave.

The old derivations are written out here as they stood before the Record (main 788bbe8), each by
its own route: the calibration's (``calibrate/pipeline.experiment_record``: centre = midpoint of
the measurement line, direction = the sign of the crossers' mean displacement), the shipped
datasets' (``experiments.shell_geometry``: a stated entrance centre and direction), the
own-data path's (``own_data.calibrate_trajectories``), the replay's (``replay._outward``: from the
mean start position towards the door) and the crowd scene's (``calibrate/command._crowd_door``).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.records.datasets import DATASETS, data_path, load_trajectories
from comparison.records.record import (Geometry, crowd_extent, crowd_geometry, from_dataset, from_file,
                                       from_positions, line_center, passage_direction)
from discrete.extraction import ShellGeometry, exit_crossings

# the datasets' stated shell exits before the Record (experiments.Dataset.exit_center / .inward)
OLD_DATASET_EXIT = {"wuppertal2018_040_c_56_h-": ((0.0, 0.0), (0.0, -1.0)),
                    "wuppertal2018_030_c_56_h0": ((0.0, 0.0), (0.0, -1.0)),
                    "ao_300": ((0.9, -0.53), (0.0, 1.0))}


@pytest.fixture(scope="module", params=list(DATASETS))
def room(request):
    name = request.param
    return name, from_dataset(name)


def _old_direction(pos, line):
    """Mean displacement of everybody who crosses ``line``, by per-person numpy loops (not groupby)."""
    (x1, y1), (x2, y2) = line
    crossers = set(exit_crossings(pos, line)["particle"])
    d = []
    for pid, g in pos.groupby("particle"):
        if pid in crossers:
            xy = g.sort_values("frame")[["x", "y"]].to_numpy()
            d.append(xy[-1] - xy[0])
    disp = np.mean(d, axis=0)
    n = np.array([-(y2 - y1), x2 - x1]) / math.hypot(x2 - x1, y2 - y1)
    return tuple(n if disp @ n > 0 else -n)


def test_dataset_record_matches_the_calibration_derivation(room):
    name, rec = room
    ds = DATASETS[name]
    (x1, y1), (x2, y2) = ds.line
    g = rec.geometry
    assert g.center == (0.5 * (x1 + x2), 0.5 * (y1 + y2))
    assert g.inward == pytest.approx(_old_direction(rec.positions, ds.line), abs=1e-15)
    assert g.r0 == ds.width_m / 2 and g.domain == ds.domain
    assert rec.events[["particle", "frame", "t"]].equals(
        exit_crossings(load_trajectories(data_path(name)), ds.line)[["particle", "frame", "t"]])
    assert rec.units.fps == load_trajectories(data_path(name)).attrs["fps"]


def test_dataset_record_against_the_old_dataset_exit(room):
    """The datasets' stated exits agree with the Record on both Wuppertal rooms; AO_300's stated
    the bottleneck entrance (y = -0.53), 0.53 m before the measurement line that the calibration
    (and now everything) centres the shells on. The direction agrees everywhere."""
    name, rec = room
    c_old, in_old = OLD_DATASET_EXIT[name]
    assert rec.geometry.inward == pytest.approx(in_old, abs=1e-15)
    offset = math.dist(c_old, rec.geometry.center)
    assert offset == (pytest.approx(0.53, abs=1e-12) if name == "ao_300" else 0.0)


def test_dataset_shells_equal_the_old_draining_shells(room):
    """Record.geometry.shells against ShellGeometry built with the old draining_geometry's arguments."""
    name, rec = room
    ds = DATASETS[name]
    (x1, y1), (x2, y2) = ds.line
    center, inward = (0.5 * (x1 + x2), 0.5 * (y1 + y2)), _old_direction(rec.positions, ds.line)
    r_ext = float(np.quantile(np.hypot(rec.positions["x"] - center[0], rec.positions["y"] - center[1])[
        (rec.positions["x"] - center[0]) * inward[0] + (rec.positions["y"] - center[1]) * inward[1] <= 0], 0.99))
    dr = 0.5
    old = ShellGeometry(center=center, inward=inward, r0=ds.width_m / 2, dr=dr,
                        n_shells=max(1, int(math.ceil((r_ext - ds.width_m / 2) / dr))), domain=ds.domain,
                        particle_radius=dr / 2, density="area")
    assert rec.extent() == pytest.approx(r_ext, rel=1e-15)
    new = rec.geometry.shells(dr, r_extent=rec.extent())
    assert new.n_shells == old.n_shells
    np.testing.assert_array_equal(new.areas, old.areas)


def test_replay_door_points_the_same_way(room):
    """The replay's door direction (from the mean start position towards the door, replay._outward)
    is the Record's direction of passage in every room."""
    from comparison.records.replay import experiment_setup

    name, rec = room
    setup = experiment_setup(name)
    (x1, y1), (x2, y2) = setup.exit_line
    t = np.array([x2 - x1, y2 - y1])
    nrm = np.array([-t[1], t[0]]) / np.hypot(*t)
    c = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
    outward = nrm if np.dot(c - setup.start_xy.mean(axis=0), nrm) > 0 else -nrm
    assert tuple(outward) == pytest.approx(rec.geometry.inward, abs=1e-15)
    assert setup.measure_line == rec.geometry.exit_line


def test_the_shipped_file_as_a_users_file_gives_the_dataset_record(room):
    name, rec = room
    ds = DATASETS[name]
    own = from_file(data_path(name), ds.line, exit_width=ds.width_m,
                    walkable_area=None)
    assert own.geometry.center == rec.geometry.center and own.geometry.inward == rec.geometry.inward
    assert own.geometry.r0 == rec.geometry.r0
    assert own.events["t"].tolist() == rec.events["t"].tolist()


def test_passage_direction_has_no_negative_zero():
    pos = pd.DataFrame({"particle": [1, 1], "frame": [0, 1], "t": [0.0, 0.1], "x": [0.0, 0.0], "y": [1.0, -1.0]})
    ev = exit_crossings(pos, ((0.4, 0.0), (-0.4, 0.0)))
    nx, ny = passage_direction(pos, ev, ((0.4, 0.0), (-0.4, 0.0)))
    assert (nx, ny) == (0.0, -1.0) and math.copysign(1.0, nx) == 1.0


def test_crowd_scene_geometry_as_the_old_door_rule():
    # a door given with an outward direction, and the default room
    g = crowd_geometry({"crowd": {}, "geometry": {"door": [2.0, 1.0, 2.0, 3.0], "outward": [3.0, 0.0]}})
    assert g.center == (2.0, 2.0) and g.inward == (1.0, 0.0) and g.r0 == 0.5 * math.hypot(0.0, 2.0)
    g = crowd_geometry({"crowd": {}, "geometry": {"door": [0.0, 0.0, 1.0, 0.0]}})
    assert g.inward == (-0.0, 1.0) and g.center == (0.5, 0.0)
    g = crowd_geometry({"crowd": {"room_width": 15.0, "room_depth": 15.0, "door_width": 1.0}})
    assert (g.center, g.inward, g.r0) == ((15.0, 7.5), (1.0, 0.0), 0.5)


def test_geometry_shells_need_one_reach():
    g = Geometry(exit_line=((-1.0, 0.0), (1.0, 0.0)), center=(0.0, 0.0), inward=(0.0, -1.0), exit_width=2.0)
    with pytest.raises(ValueError, match="exactly one"):
        g.shells(0.5)
    assert g.shells(0.5, r_extent=3.0).n_shells == 4 and g.shells(0.5, n_shells=7).n_shells == 7


def test_from_positions_refuses_a_line_nobody_crosses():
    pos = pd.DataFrame({"particle": [1, 1], "frame": [0, 1], "t": [0.0, 0.1], "x": [0.0, 0.0], "y": [1.0, 2.0]})
    with pytest.raises(ValueError, match="nobody crosses"):
        from_positions("x", pos, ((-1.0, 0.0), (1.0, 0.0)))


def test_crowd_extent_is_the_upstream_quantile():
    # 100 points upstream at distances 1..100, 50 downstream far away: the 99th percentile of 1..100
    up = pd.DataFrame({"x": np.zeros(100), "y": np.arange(1.0, 101.0)})
    down = pd.DataFrame({"x": np.zeros(50), "y": -np.full(50, 1000.0)})
    pos = pd.concat([up, down], ignore_index=True)
    assert crowd_extent(pos, center=(0.0, 0.0), inward=(0.0, -1.0)) == pytest.approx(np.quantile(np.arange(1, 101), 0.99))
    assert line_center(((0.0, 0.0), (2.0, 4.0))) == (1.0, 2.0)


def test_hopper_record_geometry_is_the_hoppers(tmp_path):
    """A stored hopper run as a Record: the exit the hopper's own shell recorder uses
    (discrete/hopper.py: centre (0, 0), flow (0, -1), r0 = D / 2, the silo's outline), shell for
    shell the same areas, and the calibration's r0 = D / 2 (calibrate_hopper)."""
    from comparison.pipeline.store import read_run
    from comparison.records.record import from_hopper_run
    from comparison.runs.runner import load_scene, run_scene
    from discrete import hopper
    from discrete.hopper import R_MEAN, WALL_RADIUS

    cfg = load_scene("hopper", ["hopper.duration=12", "hopper.n_particles=300", "hopper.width=16",
                                "hopper.orifice_width=4", "sampling.n_shells=6"])
    run_scene(cfg, tmp_path / "run", seed=3)
    record, tables = read_run(tmp_path / "run")
    keys = {k: v for sec in ("hopper", "solver", "sampling", "clogging") for k, v in cfg[sec].items()}
    keys = {k: v for k, v in keys.items() if k in hopper.DEFAULTS}  # the pymunk engine's keys
    _, hop, _ = hopper.build(cfg["hopper"]["orifice_width"], **keys)
    rec = from_hopper_run(record["config"], tables, summary=record["summary"], domain=hop.domain())
    old = ShellGeometry(center=(0.0, 0.0), inward=(0.0, -1.0), r0=hop.r0, dr=1.0, n_shells=6, domain=hop.domain(),
                        particle_radius=R_MEAN + WALL_RADIUS, density="voronoi")
    new = rec.geometry.shells(1.0, n_shells=6, particle_radius=R_MEAN + WALL_RADIUS, density="voronoi")
    assert (new.center, new.inward, new.r0) == (old.center, old.inward, old.r0) == ((0.0, 0.0), (0.0, -1.0), 2.0)
    np.testing.assert_array_equal(new.areas, old.areas)
    assert rec.geometry.r0 == cfg["hopper"]["orifice_width"] / 2
    assert rec.events.equals(tables["events"]) and rec.shells.equals(tables["shells"])
    assert rec.units.dr == 1.0 and rec.units.rho_max == record["summary"].get("rho_bulk")
