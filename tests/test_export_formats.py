"""``egress export --format jupedsim|xyz|lammps``: every file parsed back gives the run's positions.

JuPedSim's SQLite is read by PedPy and by ``jupedsim.recording.Recording`` (the reader JuPedSim's
visualiser uses); the XYZ and LAMMPS dumps by a parser written here from the formats' definitions
(extended XYZ: count line, key=value comment line, one line per particle; LAMMPS ``dump custom``:
ITEM blocks), and by OVITO when it is installed.
"""
from __future__ import annotations

import math
import shlex

import numpy as np
import pandas as pd
import pytest

from comparison.commands.main import main
from comparison.pipeline.store import read_run, write_run
from comparison.records.export import export_record, run_frames
from comparison.records.record import from_positions

FPS = 25.0


@pytest.fixture(scope="module")
def frames(crowd_run):
    record, tables = read_run(crowd_run)
    return run_frames(record, tables)


def _export(run, fmt, path):
    assert main(["export", str(run), "--format", fmt, "--out", str(path)]) == 0
    return path


def _parse_extxyz(path):
    """(frame, comment dict, rows) per block of an extended XYZ file."""
    lines = path.read_text().splitlines()
    i, out = 0, []
    while i < len(lines):
        n = int(lines[i])
        meta = dict(kv.split("=", 1) for kv in shlex.split(lines[i + 1]))
        rows = np.array([[float(v) for v in ln.split()] for ln in lines[i + 2:i + 2 + n]])
        out.append((meta, rows))
        i += 2 + n
    return out


def _parse_lammps(path):
    """(timestep, box, column names, rows) per block of a LAMMPS text dump."""
    lines = path.read_text().splitlines()
    i, out = 0, []
    while i < len(lines):
        assert lines[i] == "ITEM: TIMESTEP"
        step, n = int(lines[i + 1]), int(lines[i + 3])
        assert lines[i + 4].startswith("ITEM: BOX BOUNDS")
        box = [tuple(map(float, lines[i + 5 + k].split())) for k in range(3)]
        cols = lines[i + 8].split()[2:]
        rows = np.array([[float(v) for v in ln.split()] for ln in lines[i + 9:i + 9 + n]])
        out.append((step, box, cols, rows))
        i += 9 + n
    return out


def test_jupedsim_sqlite_opens_in_pedpy_and_jupedsim(crowd_run, frames, tmp_path):
    pedpy = pytest.importorskip("pedpy")
    recording = pytest.importorskip("jupedsim.recording")
    path = _export(crowd_run, "jupedsim", tmp_path / "sf.sqlite")
    traj = pedpy.load_trajectory_from_jupedsim_sqlite(trajectory_file=path)
    assert traj.frame_rate == FPS
    got = traj.data.sort_values(["id", "frame"]).reset_index(drop=True)
    f0 = int(frames["frame"].min())
    np.testing.assert_array_equal(got["frame"].to_numpy(), frames["frame"].to_numpy() - f0)
    np.testing.assert_array_equal(got["id"].to_numpy(), frames["id"].to_numpy())
    np.testing.assert_array_equal(got[["x", "y"]].to_numpy(), frames[["x", "y"]].to_numpy())
    area = pedpy.load_walkable_area_from_jupedsim_sqlite(trajectory_file=path)
    assert pedpy.is_trajectory_valid(traj_data=traj, walkable_area=area)
    rec = recording.Recording(str(path))
    assert rec.fps == FPS and rec.num_frames == int(frames["frame"].max()) - f0 + 1
    k = rec.num_frames // 2
    agents = rec.frame(k).agents
    ref = frames[frames["frame"] == k + f0].sort_values("id")
    assert [a.id for a in agents] == ref["id"].tolist()
    assert [a.position for a in agents] == list(zip(ref["x"], ref["y"]))
    # orientations are unit vectors of the walking direction (or zero when standing)
    norms = [math.hypot(*a.orientation) for a in agents]
    assert all(abs(n - 1) < 1e-12 or n == 0 for n in norms)
    assert rec.geometry().equals(area.polygon)


@pytest.mark.parametrize("fmt", ["xyz", "lammps"])
def test_particle_dumps_parse_back(crowd_run, frames, tmp_path, fmt):
    path = _export(crowd_run, fmt, tmp_path / f"sf.{fmt}")
    blocks = _parse_extxyz(path) if fmt == "xyz" else _parse_lammps(path)
    ks = sorted(frames["frame"].unique())
    assert len(blocks) == len(ks)
    for k, block in zip(ks, blocks):
        ref = frames[frames["frame"] == k].sort_values("id")
        rows = block[1] if fmt == "xyz" else block[3]
        np.testing.assert_array_equal(rows[:, 0], ref["id"].to_numpy())
        xy = rows[:, 1:3] if fmt == "xyz" else rows[:, 2:4]
        np.testing.assert_array_equal(xy, ref[["x", "y"]].to_numpy())  # repr: exact round trip
        if fmt == "xyz":
            meta = block[0]
            assert float(meta["Time"]) == pytest.approx(k / FPS) and meta["Properties"] == "id:I:1:pos:R:3"
            lx, ly = float(meta["Lattice"].split()[0]), float(meta["Lattice"].split()[4])
            ox, oy = map(float, meta["Origin"].split()[:2])
        else:
            (x0, x1), (y0, y1), _ = block[1]
            ox, oy, lx, ly = x0, y0, x1 - x0, y1 - y0
            assert block[0] == k and block[2] == ["id", "type", "x", "y", "z"]
        assert (xy[:, 0] > ox).all() and (xy[:, 0] < ox + lx).all() and (xy[:, 1] > oy).all()
        assert (xy[:, 1] < oy + ly).all()


def _grains():
    """A hexagonal packing of disks of radius 0.5 sliding down through y = 0 (lengths in d)."""
    ii, jj = np.meshgrid(np.arange(-4, 5), np.arange(0, 6))
    x0 = (ii + 0.5 * (jj % 2)).ravel()
    y0 = (0.5 + jj * math.sqrt(3) / 2).ravel()
    pos = pd.concat([pd.DataFrame({"particle": np.arange(x0.size), "frame": f, "t": f / 10.0, "x": x0,
                                   "y": y0 - 0.3 * f, "radius": 0.5}) for f in range(12)], ignore_index=True)
    pos = pos.sort_values(["particle", "frame"]).reset_index(drop=True)
    from comparison.records.record import RecordUnits

    return from_positions("grains", pos, ((-2.0, 0.0), (2.0, 0.0)), inward=(0.0, -1.0), kind="grains",
                          units=RecordUnits(length="d", fps=10.0))


@pytest.mark.parametrize("fmt", ["xyz", "lammps"])
def test_a_grain_record_keeps_its_radii(tmp_path, fmt):
    rec = _grains()
    path = export_record(rec, tmp_path / f"g.{fmt}", fmt=fmt)["trajectories"]
    blocks = _parse_extxyz(path) if fmt == "xyz" else _parse_lammps(path)
    assert len(blocks) == 12
    rows = blocks[3][1] if fmt == "xyz" else blocks[3][3]
    assert np.all(rows[:, -1] == 0.5) and rows.shape[0] == rec.positions["particle"].nunique()
    if fmt == "xyz":
        assert blocks[0][0]["Properties"] == "id:I:1:pos:R:3:radius:R:1" and blocks[0][0]["unit"] == "d"


def test_ovito_opens_the_dumps(crowd_run, frames, tmp_path):
    io = pytest.importorskip("ovito.io")
    for fmt in ("xyz", "lammps"):
        path = _export(crowd_run, fmt, tmp_path / f"sf.{fmt}")
        pipe = io.import_file(str(path))
        assert pipe.source.num_frames == frames["frame"].nunique()
        k = sorted(frames["frame"].unique())[5]
        data = pipe.compute(5)
        ref = frames[frames["frame"] == k].sort_values("id")
        np.testing.assert_allclose(np.asarray(data.particles["Position"])[:, :2], ref[["x", "y"]].to_numpy())


def test_a_replay_run_exports_at_its_recording_rate(tmp_path):
    """A replay samples at its recording's frame rate (25/s), not at output.sample_dt (0.1 s):
    the frames say which (a Wuppertal replay was refused, 'off the frame grid of 10/s')."""
    t = np.arange(0, 50) / 25.0
    traj = pd.DataFrame({"particle": np.repeat([1, 2], t.size), "frame": np.tile(np.arange(t.size), 2),
                         "t": np.tile(t, 2), "x": np.r_[np.zeros(t.size), np.ones(t.size)],
                         "y": np.tile(-t, 2)})
    from comparison.pipeline.store import _clean
    from comparison.runs.runner import load_scene

    cfg = _clean(load_scene("evacuation"))  # complete, as egress stores it (export checks that)
    cfg["name"], cfg["output"]["sample_dt"] = "wuppertal_040", 0.1
    cfg["geometry"]["door"] = [-0.25, -1.1, 0.25, -1.1]
    run = tmp_path / "run"
    write_run(run, config=cfg, seed=1, summary={}, tables={"trajectories": traj, "events": traj.iloc[:0]})
    assert main(["export", str(run), "--format", "pedpy", "--out", str(tmp_path / "r.txt")]) == 0
    assert "# framerate: 25" in (tmp_path / "r.txt").read_text().splitlines()
