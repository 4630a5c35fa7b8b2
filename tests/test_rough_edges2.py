"""Rough edges II (issue 25): data safety of the store, scenes and output paths; what a new user sees.

Each test fails on the code the issue was filed against.
"""
from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparison.commands import main as cli
from comparison.pipeline import store
from comparison.commands.options import check_out_dir
from comparison.pipeline.scene import SceneError, apply_overrides, load_toml


def _table(n=20):
    return pd.DataFrame({"i": np.arange(n), "x": np.linspace(0.0, 1.0, n)})


def _write(out):
    return store.write_run(out, config={"model": "m"}, seed=1, summary={"s": 1}, tables={"a": _table()})


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _host() -> str:
    # written out here, not taken from the store: the name a temporary of this host carries
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40]


# --- the store removes only its own temporaries of dead writers ------------------------------------

def test_a_users_hidden_tmp_files_survive_a_write(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    mine = {".notes.tmp": b"my notes", ".a.parquet.x1.tmp": b"not the store's name",
            f".a.parquet.egress-otherhost-{_dead_pid()}-abc.tmp": b"another host's writer"}
    for name, data in mine.items():
        (out / name).write_bytes(data)
    _write(out)
    for name, data in mine.items():
        assert (out / name).read_bytes() == data


def test_through_a_symlinked_out_nothing_of_the_users_is_removed(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / ".notes.tmp").write_text("keep")
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    _write(link)
    assert (real / ".notes.tmp").read_text() == "keep"
    assert (real / "run.json").is_file()


def test_a_dead_writers_temporary_is_removed_and_a_live_ones_kept(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    dead = out / f".a.parquet.egress-{_host()}-{_dead_pid()}-k1x2y3.tmp"
    dead.write_bytes(b"half")
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = out / f".b.parquet.egress-{_host()}-{sleeper.pid}-z9.tmp"
        live.write_bytes(b"being written")
        _write(out)
        assert not dead.exists()
        assert live.read_bytes() == b"being written"
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_symlink_named_like_a_temporary_is_not_followed(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    (out / f".a.parquet.egress-{_host()}-{_dead_pid()}-q.tmp").symlink_to(target)
    _write(out)
    assert target.read_text() == "keep"


def test_a_temporary_being_written_survives_another_write_into_the_same_directory(tmp_path):
    # two sweeps into one --out: one writer's temporary must not vanish under it
    out = tmp_path / "r"
    with store.atomic_path(out / "c.parquet") as tmp:
        tmp.write_bytes(b"first writer")
        _write(out)  # the second writer starts while the first is mid-write
    assert (out / "c.parquet").read_bytes() == b"first writer"


def test_the_store_names_its_temporaries_with_host_and_pid(tmp_path):
    with store.atomic_path(tmp_path / "t.json") as tmp:
        assert tmp.name.startswith(f".t.json.egress-{_host()}-{os.getpid()}-") and tmp.name.endswith(".tmp")
        tmp.write_text("{}")


def test_a_run_json_nested_too_deeply_is_a_store_error(tmp_path):
    (tmp_path / "run.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(store.StoreError, match="run.json: not a run record"):
        store.read_record(tmp_path)


# --- scenes nested deeply: one line, exit 2 --------------------------------------------------------

@pytest.mark.parametrize("value", ["[" * 1000 + "]" * 1000, "{a=" * 1000 + "1" + "}" * 1000, "[" * 200_000],
                         ids=["arrays", "inline_tables", "unclosed_200000"])
def test_a_scene_nested_1000_deep_is_one_line(tmp_path, capsys, value):
    scene = tmp_path / "deep.toml"
    scene.write_text(f'model = "shell"\n[shell]\nr0_over_dr = {value}\n')
    with pytest.raises(SceneError, match="nested too deeply"):
        load_toml(scene)
    assert cli.main(["validate", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "deep.toml: arrays or inline tables nested too deeply" in err


def test_a_set_value_nested_1000_deep_is_one_line():
    with pytest.raises(SceneError, match="--set value .*nested too deeply"):
        apply_overrides({}, ["shell.r0_over_dr=" + "[" * 1000 + "]" * 1000])


# --- output paths ----------------------------------------------------------------------------------

def test_out_with_dotdot_leaves_no_stray_directories(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = check_out_dir("a/x/../../b")
    assert out == tmp_path / "b"
    _write(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_out_with_dotdot_through_a_symlink_goes_where_the_kernel_goes(tmp_path, monkeypatch):
    (tmp_path / "far" / "deep").mkdir(parents=True)
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "link").symlink_to(tmp_path / "far" / "deep")
    monkeypatch.chdir(tmp_path / "here")
    assert check_out_dir("link/../b") == tmp_path / "far" / "b"


def test_reproduces_staging_directory_is_ignored_by_git():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if subprocess.run(["git", "-C", root, "rev-parse"], capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    probe = subprocess.run(["git", "-C", root, "check-ignore", "-q", ".egress-out.staging-k2j3/summary.json"])
    assert probe.returncode == 0


# --- outputs written as one set ------------------------------------------------------------------------

def _set(out, files, command="avalanches"):
    def writer(text):
        return lambda p: p.write_text(text)
    return store.write_set(out, {n: writer(t) for n, t in files.items()}, command=command)


def test_an_interrupted_write_phase_leaves_the_previous_set_whole(tmp_path):
    out = tmp_path / "o"
    _set(out, {"a.json": "old a", "report.md": "old report", "fig.png": "old fig"})

    def boom(path):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.write_set(out, {"a.json": lambda p: p.write_text("new a"), "report.md": boom}, command="avalanches")
    assert {p.name: p.read_text() for p in out.iterdir() if p.name != store.MANIFEST} == \
        {"a.json": "old a", "report.md": "old report", "fig.png": "old fig"}
    assert sorted(store.read_manifest(out)["files"]) == ["a.json", "fig.png", "report.md"]
    assert not [p for p in out.iterdir() if p.name.startswith(".egress-set-")]


def test_a_rerun_with_other_options_leaves_no_file_of_the_previous_set(tmp_path):
    out = tmp_path / "o"
    _set(out, {"a.json": "times", "lapse_ccdf.png": "times only", "report.md": "r1"})
    (out / "notes.txt").write_text("mine")
    _set(out, {"a.json": "sizes", "report.md": "r2"})
    assert sorted(p.name for p in out.iterdir()) == sorted([store.MANIFEST, "a.json", "notes.txt", "report.md"])
    assert (out / "notes.txt").read_text() == "mine"


def test_ctrl_c_during_the_commit_is_held_until_the_set_is_in_place(tmp_path):
    import signal

    out = tmp_path / "o"
    _set(out, {"a.txt": "old", "b.txt": "old"})

    def interrupt_then_write(path):
        path.write_text("new")

    with pytest.raises(KeyboardInterrupt):
        with store.deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)  # arrives inside the commit
            store.write_set(out, {"a.txt": interrupt_then_write, "b.txt": interrupt_then_write}, command="x")
    assert (out / "a.txt").read_text() == "new" and (out / "b.txt").read_text() == "new"


def test_calibrate_writes_its_outputs_as_one_set(tmp_path, monkeypatch):
    from comparison.commands import calibrate as cmd

    out = tmp_path / "cal"
    _set(out, {"calibration.json": "{}", "report.md": "old", "crossval.csv": "old"}, command="calibrate")

    def half(cal, stage):
        (stage / "calibration.json").write_text('{"new": 1}')
        raise KeyboardInterrupt  # Ctrl-C while the figures are drawn

    monkeypatch.setattr(cmd, "_write_files", half)
    with pytest.raises(KeyboardInterrupt):
        cmd.write_outputs(object(), out)
    assert (out / "calibration.json").read_text() == "{}" and (out / "report.md").read_text() == "old"


# --- --out into a directory that is not the command's own ------------------------------------------------

def test_out_into_an_unrelated_non_empty_directory_is_refused(tmp_path, capsys):
    (tmp_path / "sizes.txt").write_text("\n".join(str(k) for k in [1, 2, 3, 1, 4, 2, 5, 1, 1, 2] * 3) + "\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.md").write_text("my own report")
    assert cli.main(["avalanches", str(tmp_path / "sizes.txt"), "--sizes", "--out", str(mine), "--resamples", "0",
                     "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "not empty and not an earlier output of 'egress avalanches'" in err and "report.md" in err
    assert (mine / "report.md").read_text() == "my own report"
    # a new directory, then the same one again: the command's own output is replaced
    fresh = tmp_path / "fresh"
    for _ in range(2):
        assert cli.main(["avalanches", str(tmp_path / "sizes.txt"), "--sizes", "--out", str(fresh),
                         "--resamples", "0", "--quiet"]) == 0
    assert store.read_manifest(fresh)["command"] == "avalanches"
    # another command's output is not this one's
    assert cli.main(["run", "fig1a", "--out", str(fresh), "--quiet"]) == 2
    assert "it is the output of 'egress avalanches'" in capsys.readouterr().err


# --- egress avalanches: numbers from files, units, wording ------------------------------------------------

def _bursty(seed=5, n_bursts=60):
    rng = np.random.default_rng(seed)
    t, cur = [], 0.0
    for _ in range(n_bursts):
        for _ in range(rng.geometric(1 / 8)):
            cur += rng.exponential(0.3)
            t.append(cur)
        cur += 3.0 * (1.0 + rng.pareto(1.0))
    return np.asarray(t)


FAST = ["--resamples", "49", "--bootstrap", "10", "--quiet"]


def test_an_avalanche_size_of_1e30_is_refused_with_a_line(tmp_path, capsys):
    (tmp_path / "s.txt").write_text("\n".join(["3", "1", "2", "1e30"] * 10) + "\n")
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("error")  # not a RuntimeWarning and a dropped value
        assert cli.main(["avalanches", str(tmp_path / "s.txt"), "--sizes", "--out", str(tmp_path / "o"), *FAST]) == 2
    err = capsys.readouterr().err
    assert "avalanche size 1e+30 in row 4 is out of range" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_run_id_of_1e20_is_refused_not_wrapped(tmp_path, capsys):
    t = _bursty()
    runs = np.where(np.arange(t.size) < t.size // 2, 1e20, 1.0)
    (tmp_path / "ev.csv").write_text("run,t\n" + "\n".join(f"{r:.17g},{x:.17g}" for r, x in zip(runs, t)) + "\n")
    assert cli.main(["avalanches", str(tmp_path / "ev.csv"), "--column", "t", "--out", str(tmp_path / "o"), *FAST]) == 2
    assert "column 'run': 1e+20 in row 1" in capsys.readouterr().err


def test_a_hopper_runs_events_are_in_sqrt_d_over_g_by_default(tmp_path, capsys):
    t = _bursty()
    store.write_run(tmp_path / "run", config={"model": "hopper"}, seed=0, summary={},
                    tables={"events": pd.DataFrame({"run": 0, "particle": np.arange(t.size), "t": t})})
    assert cli.main(["avalanches", str(tmp_path / "run"), "--out", str(tmp_path / "o"), *FAST]) == 0
    report = (tmp_path / "o" / "report.md").read_text()
    assert "sqrt(d/g)" in report and " s)" not in report and " s," not in report
    assert cli.main(["avalanches", str(tmp_path / "run" / "events.parquet"), "--column", "t", "--out",
                     str(tmp_path / "o2"), *FAST]) == 0
    assert "sqrt(d/g)" in (tmp_path / "o2" / "report.md").read_text()


def test_the_report_gives_the_verdicts_reason_and_no_none(tmp_path):
    t = _bursty()
    (tmp_path / "ev.csv").write_text("t\n" + "\n".join(f"{x:.17g}" for x in t) + "\n")
    assert cli.main(["avalanches", str(tmp_path / "ev.csv"), "--column", "t", "--t-clog", "20", "--out",
                     str(tmp_path / "o"), *FAST]) == 0
    report = (tmp_path / "o" / "report.md").read_text()
    assert "p of 'flowing'" not in report  # a p-value of another test beside the interval's verdict
    assert "None" not in report and "nan" not in report
    verdict = json.loads((tmp_path / "o" / "avalanches.json").read_text())["tail"]["verdict"]
    reason = {"undecided": "contains 2", "flowing": "lies above 2", "clogged": "at or below 2",
              "no tail fit": "are needed. No verdict"}[verdict]  # t_clog = 20: too few arrests for a tail
    assert reason in report


# --- egress export -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_crowd_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "sf"
    assert cli.main(["run", "evacuation", "--out", str(run), "--quiet", "--set", "crowd.n_pedestrians=6",
                     "--set", "crowd.room_width=3", "--set", "crowd.room_depth=3", "--set", "crowd.duration=6",
                     "--set", "output.trajectories=true", "--set", "output.shells=false"]) == 0
    return run


@pytest.mark.parametrize("inside", ["events.parquet", "run.json", "sub/x.txt", "trajectories.txt"])
def test_export_into_the_run_itself_is_refused(small_crowd_run, inside, capsys):
    before = {p.name: p.read_bytes() for p in small_crowd_run.iterdir()}
    assert cli.main(["export", str(small_crowd_run), "--out", str(small_crowd_run / inside)]) == 2
    assert "inside the run directory" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in small_crowd_run.iterdir()} == before
    assert store.verify_run(small_crowd_run) == []


def test_export_does_not_overwrite_a_users_file(small_crowd_run, tmp_path, capsys):
    (tmp_path / "notes.wkt").write_text("my polygon")
    assert cli.main(["export", str(small_crowd_run), "--out", str(tmp_path / "notes.txt")]) == 2
    assert "notes.wkt exist(s)" in capsys.readouterr().err and (tmp_path / "notes.wkt").read_text() == "my polygon"
    # an earlier export of the same name is replaced
    for _ in range(2):
        assert cli.main(["export", str(small_crowd_run), "--out", str(tmp_path / "r.txt")]) == 0


@pytest.mark.parametrize("fmt, name", [("jupedsim", "r.sqlite"), ("xyz", "r.xyz"), ("lammps", "r.dump")])
def test_export_in_any_format_does_not_overwrite_a_users_file(small_crowd_run, tmp_path, capsys, fmt, name):
    mine = tmp_path / name
    mine.write_text("my own file")
    assert cli.main(["export", str(small_crowd_run), "--format", fmt, "--out", str(mine)]) == 2
    assert f"{name} exist(s)" in capsys.readouterr().err and mine.read_text() == "my own file"
    # another program's file of the same format is not ours either
    other = tmp_path / "other" / name
    other.parent.mkdir()
    assert cli.main(["export", str(small_crowd_run), "--format", fmt, "--out", str(tmp_path / "x" / name)]) == 0
    body = (tmp_path / "x" / name).read_bytes()
    foreign = body.replace(b"generator=egress", b"generator=ase ") if fmt == "xyz" else body
    other.write_bytes(foreign)
    if fmt == "jupedsim":
        import sqlite3

        with sqlite3.connect(other) as con:
            con.execute("DELETE FROM metadata WHERE key = 'generator'")
        con.close()
    before = other.read_bytes()
    assert cli.main(["export", str(small_crowd_run), "--format", fmt, "--out", str(other)]) == 2
    capsys.readouterr()
    assert other.read_bytes() == before
    # an earlier export of the format is replaced (a LAMMPS dump carries no mark: never)
    assert cli.main(["export", str(small_crowd_run), "--format", fmt, "--out", str(tmp_path / "x" / name)]) == (
        2 if fmt == "lammps" else 0)
    assert (tmp_path / "x" / name).read_bytes() == body


@pytest.mark.parametrize("key, value, match", [
    ("room_width", [1, 2], "crowd.room_width: expected a number"),
    ("n_pedestrians", -3, "crowd.n_pedestrians: -3 is out of range"),
    ("door_width", "wide", "crowd.door_width: expected a number"),
])
def test_a_damaged_run_json_config_is_one_line_at_export(small_crowd_run, tmp_path, capsys, key, value, match):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(small_crowd_run, run)
    rec = json.loads((run / "run.json").read_text())
    rec["config"]["crowd"][key] = value
    (run / "run.json").write_text(json.dumps(rec))
    assert cli.main(["export", str(run), "--out", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert match in err and "run.json: config" in err and err.count("\n") == 1
    assert not (tmp_path / "x.txt").exists()


@pytest.mark.parametrize("scene", ["evacuation", "hopper", "fig2", "fig1a", "ao_300", "hopper_vibrated", "channel"])
def test_every_stored_configuration_passes_the_read_back_check(scene):
    from comparison import models
    from comparison.pipeline.scene import check_stored
    from comparison.runs.runner import load_scene

    check_stored(json.loads(json.dumps(store._clean(load_scene(scene)))), models.schemas())


# --- numbers read from trajectory files, checked as the options they stand for ----------------------------------

def _walkers_table(n=4, fps=10.0, frames=30):
    rows = []
    for i in range(n):
        for f in range(frames):
            rows.append((i + 1, f, -0.3 + 0.2 * i, -3.0 + f / fps))
    return rows


def _petrack_text(rows, fps="10"):
    return f"# framerate: {fps}\n# id frame x/m y/m z/m\n" + "".join(f"{i} {f} {x:.4f} {y:.4f} 1.7\n" for i, f, x, y in rows)


def _hdf5(path, rows, *, fps=10.0, wkt="POLYGON ((-2 -5, 2 -5, 2 5, -2 5, -2 -5))", frame_offset=0):
    h5py = pytest.importorskip("h5py")
    arr = np.array([(i, f + frame_offset, x, y) for i, f, x, y in rows],
                   dtype=[("id", "i8"), ("frame", "i8"), ("x", "f8"), ("y", "f8")])
    with h5py.File(path, "w") as fh:
        ds = fh.create_dataset("trajectory", data=arr)
        ds.attrs["fps"] = fps
        if wkt is not None:
            fh.attrs["wkt_geometry"] = wkt
    return path


@pytest.mark.parametrize("fps", ["1e9", "0", "nan", "-5"])
def test_a_petrack_framerate_header_is_checked_like_fps(tmp_path, fps):
    from comparison.records.loaders import load_record

    (tmp_path / "t.txt").write_text(_petrack_text(_walkers_table(), fps=fps))
    with pytest.raises(ValueError, match=r"framerate header .*allowed: a frame rate in \(0, 10000\]"):
        load_record(tmp_path / "t.txt")


@pytest.mark.parametrize("fps", [0.0, float("nan"), 1e9])
def test_an_hdf5_frame_rate_is_checked_like_fps(tmp_path, fps):
    from comparison.records.loaders import load_record

    _hdf5(tmp_path / "a.h5", _walkers_table(), fps=fps)
    with pytest.raises(ValueError, match=r"frame rate .*allowed: a frame rate in \(0, 10000\]"):
        load_record(tmp_path / "a.h5")


def test_hdf5_frames_near_2_to_62_are_refused(tmp_path):
    from comparison.records.loaders import load_record

    _hdf5(tmp_path / "a.h5", _walkers_table(), frame_offset=2 ** 62)
    with pytest.raises(ValueError, match=r"column 'frame': .* is out of range"):
        load_record(tmp_path / "a.h5")


def test_an_invalid_wkt_geometry_in_hdf5_is_an_error_not_dropped(tmp_path):
    from comparison.records.loaders import load_record

    _hdf5(tmp_path / "a.h5", _walkers_table(), wkt="POLYGON ((0 0, 1 1, 0 1, 1 0, 0 0")  # unclosed, bow-tie
    with pytest.raises(ValueError, match="wkt_geometry is not a valid walkable area"):
        load_record(tmp_path / "a.h5")
    _hdf5(tmp_path / "b.h5", _walkers_table(), wkt=None)  # none stored: the shells are not bounded
    assert load_record(tmp_path / "b.h5").walkable_area is None


def test_a_csv_id_of_1e20_is_refused_not_wrapped(tmp_path):
    from comparison.records.loaders import load_record

    rows = _walkers_table()
    text = "id,frame,x,y\n" + "".join(f"{'1e20' if i == 1 else i},{f},{x},{y}\n" for i, f, x, y in rows)
    (tmp_path / "a.csv").write_text(text)
    with pytest.raises(ValueError, match=r"column 'id': 1e20 in data row 1 is out of range"):
        load_record(tmp_path / "a.csv", fps=10.0, unit="m")


def test_jupedsim_frame_rate_0_is_one_line(tmp_path):
    import sqlite3

    jps = pytest.importorskip("jupedsim")
    import shapely

    from comparison.records.loaders import load_record

    db = tmp_path / "r.sqlite"
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=shapely.box(0, 0, 4, 4), dt=0.05,
                         trajectory_writer=jps.SqliteTrajectoryWriter(output_file=db, every_nth_frame=2,
                                                                     commit_every_nth_write=1))
    exit_id = sim.add_exit_stage(shapely.box(3.5, 1.5, 4, 2.5))
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    for p in [(1, 1), (1, 3), (2, 2)]:
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(journey_id=journey, stage_id=exit_id, position=p,
                                                                 radius=0.2))
    for _ in range(40):
        sim.iterate()
    del sim
    with sqlite3.connect(db) as con:
        con.execute("UPDATE metadata SET value = '0' WHERE key = 'fps'")
    with pytest.raises(ValueError, match=r"frame rate .*allowed: a frame rate in \(0, 10000\]"):
        load_record(db)


# --- shells that run through walls when no walkable area is given -----------------------------------------------

def _record_in(tmp_path, inside, name):
    """People walking towards an exit line y = 0, x in [-0.5, 0.5], from random points of ``inside``."""
    from comparison.records.record import from_file

    rng = np.random.default_rng(2)
    rows = []
    for i in range(60):
        while True:
            x, y = rng.uniform(-4, 4), rng.uniform(0.05, 4)
            if inside(x, y):
                break
        for f in range(40):
            yy = y - 0.12 * f
            xx = x * max(0.0, yy / y) if y > 0 else x
            rows.append((i + 1, f, xx, yy))
    (tmp_path / name).write_text(_petrack_text(rows))
    return from_file(tmp_path / name, ((-0.5, 0.0), (0.5, 0.0)))


def test_a_warning_names_the_shells_that_cross_walls_without_a_walkable_area(tmp_path):
    from comparison.calibrate.own_data import shells_beyond_walls

    corridor = _record_in(tmp_path, lambda x, y: abs(x) < 1.0, "corridor.txt")  # a 2 m corridor, shells to ~4 m
    msg = shells_beyond_walls(corridor)
    assert msg is not None and "no --walkable-area given" in msg and "give --walkable-area" in msg
    open_room = _record_in(tmp_path, lambda x, y: x * x + y * y < 16, "halfdisc.txt")  # fills its half-disc
    assert shells_beyond_walls(open_room) is None


# --- what a subcommand's help says -------------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["calibrate", "avalanches", "export", "sweep"])
def test_subcommand_help_describes_writes_and_shows_examples(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    usage, _, rest = text.partition("\n\n")
    description = rest.split("\n\n")[0]
    assert len(description.split()) >= 15, "a description of what the command does"
    assert "writes" in text and "examples:" in text
    examples = text.split("examples:")[1].strip().splitlines()
    assert sum(ln.strip().startswith(f"egress {command}") for ln in examples) >= 2
    if command == "calibrate":
        assert "(SCENE | --data NAME | --trajectories FILE" in usage


# --- egress run evacuation: head counts that say what they count ---------------------------------------------------

def test_the_evacuation_summary_counts_add_up_under_names_that_say_what_they_count(tmp_path, capsys):
    from comparison.models.social_force import PEOPLE_COUNTS

    assert cli.main(["run", "evacuation", "--out", str(tmp_path / "e"), "--quiet", "--set", "crowd.n_pedestrians=8",
                     "--set", "crowd.room_width=3", "--set", "crowd.room_depth=3", "--set", "crowd.duration=20"]) == 0
    s = json.loads(capsys.readouterr().out)["summary"]
    for unclear in ("n_present", "n_waiting", "n_removed"):
        assert unclear not in s
    assert set(PEOPLE_COUNTS) <= set(s)
    assert s["n_evacuated"] + s["n_in_room_at_end"] + s["n_not_entered_at_end"] == s["n_pedestrians"] == 8
    assert s["n_removed_past_exit"] + s["n_walking_past_exit_at_end"] == s["n_evacuated"]
    doc = (Path(__file__).resolve().parents[1] / "docs" / "social_force.md").read_text()
    for key in PEOPLE_COUNTS:
        assert f"`{key}`" in doc, f"{key} is not documented"


def test_a_closed_stdout_is_left_quietly_not_reported_as_an_io_error():
    # `egress describe | head -1`: the reader goes away; no "egress: error: [Errno 32] Broken pipe"
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    p = subprocess.Popen([sys.executable, "-c", "import sys; from comparison.commands.main import console; "
                          "sys.argv = ['egress', 'describe']; sys.exit(console())"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 1 and "error" not in err, err


def test_an_interrupted_earlier_output_is_still_the_commands_own(tmp_path):
    # Ctrl-C after the tables, before run.json: the rerun may write there; a directory of notes may not
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "events.parquet").write_bytes(b"PAR1")
    assert check_out_dir(str(tmp_path / "r"), command="run") == tmp_path / "r"
    (tmp_path / "n").mkdir()
    (tmp_path / "n" / "notes.txt").write_text("x")
    with pytest.raises(SceneError, match="not empty and not an earlier output of 'egress run'"):
        check_out_dir(str(tmp_path / "n"), command="run")
    # one file named like the command's tables does not make a directory of notes the command's own
    (tmp_path / "n" / "profile.parquet").write_text("my table")
    with pytest.raises(SceneError, match="not empty and not an earlier output of 'egress run'"):
        check_out_dir(str(tmp_path / "n"), command="run")
    # only the store's own leftovers: as good as empty
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / f".a.parquet.egress-{_host()}-{_dead_pid()}-k.tmp").write_bytes(b"")
    assert check_out_dir(str(tmp_path / "e"), command="calibrate") == tmp_path / "e"


def test_egress_run_leaves_a_users_table_of_the_same_name_alone(tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    (d / "notes.txt").write_text("my notes")
    (d / "profile.parquet").write_text("my table")  # fig1a writes a table of this name
    assert cli.main(["run", "fig1a", "--out", str(d), "--quiet"]) == 2
    assert "profile.parquet" in capsys.readouterr().err
    assert sorted(p.name for p in d.iterdir()) == ["notes.txt", "profile.parquet"]
    assert (d / "profile.parquet").read_text() == "my table"


@pytest.mark.parametrize("command, record", [("reproduce", "summary.json"), ("run", "run.json"),
                                             ("avalanches", "avalanches.json"), ("calibrate", "calibration.json")])
def test_a_users_file_named_like_a_commands_record_is_not_its_output(tmp_path, command, record):
    # a user's report.md (reproduce writes one) or their own summary.json/run.json is theirs
    d = tmp_path / "d"
    d.mkdir()
    (d / "report.md").write_text("my report")
    with pytest.raises(SceneError, match=f"not an earlier output of 'egress {command}'"):
        check_out_dir(str(d), command=command)
    (d / record).write_text(json.dumps({"my": "numbers"}))
    with pytest.raises(SceneError, match=f"not an earlier output of 'egress {command}'"):
        check_out_dir(str(d), command=command)
    # egress's own record (the keys it writes) is recognised
    own = {"egress_version": "x", "key": "k", "config": {}, "studies": {}, "schema_version": 1, "source": "s",
           "mode": "times"}
    (d / record).write_text(json.dumps(own))
    assert check_out_dir(str(d), command=command) == d


def test_an_interrupted_reproduce_move_is_still_its_own_output(tmp_path):
    # the move of the staged files stopped before summary.json: figures and tables only
    d = tmp_path / "d"
    d.mkdir()
    for name in ("fig2.png", "fig2.csv", "accuracy_orders_continuum.csv", "peers.json"):
        (d / name).write_text("x")
    assert check_out_dir(str(d), command="reproduce") == d
