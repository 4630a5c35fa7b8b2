"""Rough edges II (issue 25), the audit's leftovers: export's output path, numbers read from trajectory
and walkable-area files beyond any sane range, and the walls warning's shells.

Each test fails on the code before the audit.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from comparison.commands import main as cli


@pytest.fixture(scope="module")
def crowd_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "sf"
    assert cli.main(["run", "evacuation", "--out", str(run), "--quiet", "--set", "crowd.n_pedestrians=6",
                     "--set", "crowd.room_width=3", "--set", "crowd.room_depth=3", "--set", "crowd.duration=6",
                     "--set", "output.trajectories=true", "--set", "output.shells=false"]) == 0
    return run


# --- egress export --out: the rules of the other commands' --out ------------------------------------------------

def test_export_out_with_dotdot_leaves_no_stray_directories(crowd_run, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["export", str(crowd_run), "--out", "a/x/../../b.txt"]) == 0
    assert (tmp_path / "b.txt").is_file() and not (tmp_path / "a").exists()  # before: an empty a/x was left
    assert json.loads(capsys.readouterr().out)["trajectories"] == str(tmp_path / "b.txt")


@pytest.mark.parametrize("out, match", [
    ("f.txt/x.txt", "cannot be created (.*f.txt is not a directory)"),  # before: exit 1, "[Errno 17] File exists"
    ("f.txt/q/x.txt", "cannot be created (.*f.txt is not a directory)"),
    ("", "--out: empty; expected a file path"),
])
def test_export_out_that_cannot_be_created_is_one_line(crowd_run, tmp_path, monkeypatch, capsys, out, match):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "f.txt").write_text("mine")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert cli.main(["export", str(crowd_run), "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and __import__("re").search(match, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before and (tmp_path / "f.txt").read_text() == "mine"


def test_export_help_names_the_area_files_it_writes(capsys):
    # --out run.txt writes run.wkt and run_geo.xml (before, the help said FILE.wkt: run.txt.wkt)
    with pytest.raises(SystemExit):
        cli.main(["export", "--help"])
    text = capsys.readouterr().out
    assert "FILE.wkt" not in text and "run.wkt" in text and "run_geo.xml" in text


# --- numbers in trajectory and walkable-area files beyond any sane range ----------------------------------------

def _rows(n=60, frames=40, seed=2):
    """People walking to an exit line y = 0, x in [-0.5, 0.5], from random points of a 4 m half-disc."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        while True:
            x, y = rng.uniform(-4, 4), rng.uniform(0.05, 4)
            if x * x + y * y < 16:
                break
        for f in range(frames):
            yy = y - 0.12 * f
            rows.append([i + 1, f, x * max(0.0, yy / y), yy])
    return rows


def _petrack(path, rows):
    path.write_text("# framerate: 10\n# id frame x/m y/m z/m\n"
                    + "".join(f"{i} {f} {x!r} {y!r} 1.7\n" for i, f, x, y in rows))
    return path


@pytest.mark.parametrize("value", [1e300, -1e12])
def test_a_coordinate_beyond_1e9_is_refused_with_a_line(tmp_path, value):
    from comparison.records.loaders import load_record

    rows = _rows(n=4, frames=30)
    rows[5][2] = value
    with pytest.raises(ValueError, match=r"column 'x': .* \(id 1, row 6 of the data\) is out of range; allowed: "
                                         r"\|x\| <= 1e\+09"):
        load_record(_petrack(tmp_path / "t.txt", rows))
    rows[5][2] = 5e6  # geo-referenced metres (a UTM northing) are fine
    assert load_record(_petrack(tmp_path / "u.txt", rows)).positions["x"].abs().max() == 5e6


def test_a_csv_time_of_1e300_is_refused(tmp_path):
    from comparison.records.loaders import load_record

    text = "id,t,x,y\n" + "".join(f"{i},{'1e300' if (i, f) == (2, 3) else f / 10},{x},{y}\n"
                                  for i, f, x, y in _rows(n=4, frames=30))
    (tmp_path / "a.csv").write_text(text)
    with pytest.raises(ValueError, match=r"column 't': 1e\+300 .* is out of range; allowed: \|t\| <= 1e\+12 s"):
        load_record(tmp_path / "a.csv", unit="m")


def test_calibrate_on_a_file_with_a_position_at_1e300_is_one_line(tmp_path, capsys):
    # before: a QhullError traceback from the Voronoi densities (after the walls check had spun for hours)
    rows = _rows()
    rows[100][2] = 1e300
    f = _petrack(tmp_path / "t.txt", rows)
    assert cli.main(["calibrate", "--trajectories", str(f), "--exit-line=-0.5,0,0.5,0", "--out", str(tmp_path / "o"),
                     "--members", "2", "--bootstrap", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "column 'x': 1e+300" in err and "out of range" in err
    assert not (tmp_path / "o").exists()


def test_a_walkable_area_beyond_1e9_is_refused_with_a_line(tmp_path):
    from comparison.records.loaders import read_walkable_area, walkable_area_from_wkt

    # before: accepted; its area overflowed to inf and calibrate ended in "measure_units: non-positive scale
    # (... rho_max=nan)"
    (tmp_path / "a.wkt").write_text("POLYGON ((0 0, 1e308 0, 1e308 1e308, 0 1, 0 0))")
    with pytest.raises(ValueError, match=r"--walkable-area .*a.wkt: vertex \(1e\+308, 0\) is out of range; allowed"):
        read_walkable_area(tmp_path / "a.wkt")
    with pytest.raises(ValueError, match="out of range"):
        walkable_area_from_wkt("POLYGON ((0 0, 2e9 0, 2e9 1, 0 1, 0 0))")
    assert walkable_area_from_wkt("POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0))").area == 16


def test_an_hdf5_walkable_area_beyond_1e9_is_refused(tmp_path):
    h5py = pytest.importorskip("h5py")
    from comparison.records.loaders import load_record

    rows = _rows(n=4, frames=30)
    arr = np.array([tuple(r) for r in rows], dtype=[("id", "i8"), ("frame", "i8"), ("x", "f8"), ("y", "f8")])
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        fh.create_dataset("trajectory", data=arr).attrs["fps"] = 10.0
        fh.attrs["wkt_geometry"] = "POLYGON ((-5 -5, 1e300 -5, 1e300 5, -5 5, -5 -5))"
    with pytest.raises(ValueError, match=r"its walkable area's vertex \(1e\+300, -?5\) is out of range"):
        load_record(tmp_path / "a.h5")


# --- the walls warning looks at the shells the calibration builds ------------------------------------------------

def test_a_stray_far_position_neither_adds_shells_nor_stretches_the_hull(tmp_path):
    from comparison.calibrate.own_data import shells_beyond_walls
    from comparison.records.record import from_file

    line = ((-0.5, 0.0), (0.5, 0.0))
    rows = _rows()
    assert shells_beyond_walls(from_file(_petrack(tmp_path / "a.txt", rows), line)) is None  # fills its half-disc
    # one bad row 200 m upstream: before, one shell per dr out to it was tested (hours at 1e6 m) and all
    # but the first few were named as cut by walls
    rows[0][2:] = [0.0, 200.0]
    assert shells_beyond_walls(from_file(_petrack(tmp_path / "b.txt", rows), line)) is None


# --- a sweep's bad grid value names --vary, the option it came from -----------------------------------------------

def test_a_vary_value_nested_too_deeply_names_vary(tmp_path, capsys):
    deep = "[" * 2000 + "1" + "]" * 2000
    assert cli.main(["sweep", "fig2", "--out", str(tmp_path / "sw"), "--vary", f"shell.r0_over_dr=1,{deep}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--vary value" in err and "--set" not in err  # before: "--set value '[[[..."
    assert not (tmp_path / "sw").exists()


# --- run.json read back by export: every key there, and a replay's record section known ----------------------------

def _damaged(run, tmp_path, mutate):
    import shutil

    d = tmp_path / "run"
    shutil.copytree(run, d)
    rec = json.loads((d / "run.json").read_text())
    mutate(rec["config"])
    (d / "run.json").write_text(json.dumps(rec))
    return d


@pytest.mark.parametrize("mutate, match", [
    (lambda c: c["crowd"].pop("room_width"), "config: crowd.room_width missing"),  # before: KeyError traceback
    (lambda c: c["crowd"].pop("door_width"), "config: crowd.door_width missing"),
    (lambda c: c.pop("crowd"), r"config: \[crowd\] is missing"),  # before: exported with a made-up area
    (lambda c: c["output"].pop("sample_dt"), "config: output.sample_dt missing"),
])
def test_a_run_json_config_missing_a_key_is_one_line_at_export(crowd_run, tmp_path, capsys, mutate, match):
    import re

    d = _damaged(crowd_run, tmp_path, mutate)
    assert cli.main(["export", str(d), "--out", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err) and "run.json" in err, err
    assert not (tmp_path / "x.txt").exists()


@pytest.fixture(scope="module")
def replay_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    rng = np.random.default_rng(4)
    rows = []
    for i in range(8):  # walking up through an opening at y = 0 of a 4 m x 6 m room
        x0, y0 = rng.uniform(-1.5, 1.5), rng.uniform(-5.5, -1.0)
        for f in range(60):
            y = y0 + 0.1 * f
            rows.append([i + 1, f, x0 * max(0.0, -y / -y0) if y < 0 else 0.0, y])
            if y > 1.5:
                break
    _petrack(d / "w.txt", rows)
    room = "POLYGON ((-2 -6, 2 -6, 2 0, 0.5 0, 0.5 2, -0.5 2, -0.5 0, -2 0, -2 -6))"
    assert cli.main(["replay", str(d / "w.txt"), "--exit-line=-0.5,0,0.5,0", "--walkable-area", room,
                     "--out", str(d / "rp"), "--quiet", "--set", "output.trajectories=true"]) == 0
    return d / "rp", room


def test_a_replay_run_is_exported_in_its_recorded_room(replay_run, tmp_path, capsys):
    import shapely

    run, room = replay_run
    # before: "config.record: unknown key for model 'social_force'" -- egress refused its own record
    assert cli.main(["export", str(run), "--out", str(tmp_path / "r.txt")]) == 0
    area = shapely.from_wkt((tmp_path / "r.wkt").read_text())
    assert area.buffer(1e-9).contains(shapely.from_wkt(room).intersection(shapely.box(-2, -6, 2, 0)))
    capsys.readouterr()
    d = _damaged(run, tmp_path, lambda c: c["record"].__setitem__("walkable_area", "POLYGON ((0 0, 1 1, 0 1, 1 0, 0 0))"))
    assert cli.main(["export", str(d), "--out", str(tmp_path / "y.txt")]) == 2
    assert "config.record.walkable_area" in capsys.readouterr().err and not (tmp_path / "y.txt").exists()


# --- egress avalanches --unit: a label the report can print ---------------------------------------------------------

@pytest.mark.parametrize("unit", ["", "  ", "s\nx", "x" * 200])
def test_an_avalanche_unit_label_that_breaks_the_report_is_refused(tmp_path, capsys, unit):
    t = np.cumsum(np.random.default_rng(0).exponential(1.0, 300))
    np.savetxt(tmp_path / "t.txt", t)
    # before: accepted; "" printed "(mean 1 , max 6.6 )", a newline split the report's sentences
    assert cli.main(["avalanches", str(tmp_path / "t.txt"), "--unit", unit, "--out", str(tmp_path / "o"),
                     "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--unit" in err and "allowed: a label of 1 to 24 printable" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("col, value, line, name", [(0, "1e20", 3, "id"), (1, "1e20", 6, "frame")])
def test_a_petrack_id_or_frame_of_1e20_names_its_line_without_a_warning(tmp_path, col, value, line, name):
    import warnings

    from comparison.records.loaders import load_record

    rows = [[str(r[0]), str(r[1]), f"{r[2]:.3f}", f"{r[3]:.3f}"] for r in _rows(n=4, frames=30)]
    rows[line - 3][col] = value
    (tmp_path / "t.txt").write_text("# framerate: 10\n# id frame x/m y/m z/m\n" + "".join(" ".join(r) + " 1.7\n"
                                                                                        for r in rows))
    # before: pandas' RuntimeWarning on stderr, then "PedPy could not read it ... cannot safely convert"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=rf"line {line}: column '{name}' = '1e20' is out of range"):
            load_record(tmp_path / "t.txt")


@pytest.mark.parametrize("args, match", [
    (["--exit-width", "1e300"], "--exit-width: an exit 1e+300 wide puts the whole crowd in the exit half-disc"),
    (["--exit-width", "20"], "--exit-width: an exit 20 wide puts the whole crowd in the exit half-disc"),
    (["--exit-line=-10,0,10,0"], "--exit-line -10,0,10,0 (its length): an exit 20 wide puts the whole crowd"),
    # the option's coordinates as the file's (before: an overflow RuntimeWarning, then a ZeroDivisionError)
    (["--exit-line=-1e300,0,1e300,0"], "--exit-line: '-1e300,0,1e300,0'; allowed: 4 numbers of at most 1e+09"),
])
def test_an_exit_wider_than_the_crowd_is_one_line(tmp_path, capsys, args, match):
    # before: 1e300 ended in a ZeroDivisionError traceback; 20 in "transitions: no rows with n >= 1 outside ..."
    f = _petrack(tmp_path / "t.txt", _rows())
    line = [] if args[0].startswith("--exit-line") else ["--exit-line=-0.5,0,0.5,0"]
    assert cli.main(["calibrate", "--trajectories", str(f), *line, *args, "--out", str(tmp_path / "o"),
                     "--members", "2", "--bootstrap", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", [["avalanches"], ["replay"]])
def test_an_exit_line_beyond_1e9_is_refused_by_every_command(tmp_path, capsys, command):
    f = _petrack(tmp_path / "t.txt", _rows(n=4, frames=30))
    assert cli.main([*command, str(f), "--exit-line=0,0,1e300,0", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "--exit-line: '0,0,1e300,0'; allowed: 4 numbers of at most 1e+09" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("where, value", [(-1, 1e300), (None, 1e17)])
def test_an_exit_time_beyond_1e12_is_refused_with_a_line(tmp_path, capsys, where, value):
    t = np.cumsum(np.random.default_rng(0).exponential(1.0, 300))
    if where is None:
        t = t + value  # an absolute clock: the lapses round to multiples of 16
    else:
        t[where] = value  # before: accepted, the figures overflowed
    np.savetxt(tmp_path / "t.txt", t, fmt="%.17g")
    assert cli.main(["avalanches", str(tmp_path / "t.txt"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is out of range; allowed: |t| <= 1e+12" in err
    assert not (tmp_path / "o").exists()


# --- egress calibrate: options of one source refused with another ---------------------------------------------------

@pytest.mark.parametrize("source, extra, flag", [
    (["--data", "ao_300"], ["--set", "hopper.width=5"], "--set"),  # before: accepted and ignored
    (["--data", "ao_300"], ["--replicates", "3"], "--replicates"),
    (["--data", "ao_300"], ["--workers", "2"], "--workers"),
    (["--data", "ao_300"], ["--sampling-dt", "scene"], "--sampling-dt"),
    (["--trajectories", "t.txt", "--exit-line=-0.5,0,0.5,0"], ["--scheduler", "local"], "--scheduler"),
    (["hopper"], ["--no-sensitivity"], "--no-sensitivity"),
])
def test_an_option_of_another_source_is_refused(tmp_path, monkeypatch, capsys, source, extra, flag):
    monkeypatch.chdir(tmp_path)
    _petrack(tmp_path / "t.txt", _rows())
    assert cli.main(["calibrate", *source, *extra, "--out", "o", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"error: {flag}: applies only with" in err, err
    assert not (tmp_path / "o").exists()
