"""Every trajectory format PedPy 1.5 reads (issue 27): Vadere, Pathfinder CSV and JSON, crowd:it,
Viswalk beside PeTrack text, CSV, JuPedSim SQLite and HDF5. Each test writes a small file in the
format's documented layout (PedPy's loader docstrings and its user guide's demo files), not with
egress's own writers, from one set of walkers whose positions are known in closed form, and checks
the loaded table against them: detection by content, frame rate and units read from the file and
checked like ``--fps`` / ``--unit``, walkable areas from the formats' own geometry files."""
from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pandas as pd
import pytest
import shapely

from comparison.commands.main import main
from comparison.records.loaders import FORMATS, detect_format, load_record, read_walkable_area

pytest.importorskip("pedpy")

FPS = 4.0  # the walkers' clock: positions every 0.25 s (a whole frame rate, as PedPy's time formats need)


def _walkers(n=6, fps=FPS, seed=5):
    """People walking in +y through y = 0 at 0.8-1.4 m/s from y0 in [-4, -1] m, entering at whole
    seconds: (id, t, x, y)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        v, y0, t0, x = rng.uniform(0.8, 1.4), -rng.uniform(1.0, 4.0), float(rng.integers(0, 4)), rng.uniform(-1, 1)
        t = t0 + np.arange(int(8 * fps)) / fps
        rows.append(pd.DataFrame({"id": i + 1, "t": t, "x": x, "y": y0 + v * (t - t0)}))
    return pd.concat(rows, ignore_index=True)


def _check_table(rec, df, *, fps=FPS, atol=1e-6):
    """The loaded positions are the walkers: same people, times frame / fps, positions."""
    got = rec.positions.sort_values(["particle", "t"]).reset_index(drop=True)
    ref = df.sort_values(["id", "t"]).reset_index(drop=True)
    assert rec.fps == fps and list(got.columns) == ["particle", "frame", "t", "x", "y"]
    np.testing.assert_array_equal(got["particle"], ref["id"])
    np.testing.assert_allclose(got["t"], got["frame"] / fps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[["t", "x", "y"]], ref[["t", "x", "y"]], rtol=0, atol=atol)


# ---------------------------------------------------------------------------------------------
# writers of the documented layouts
# ---------------------------------------------------------------------------------------------

def write_pathfinder_csv(path, df, *, x_unit="m"):
    """Pathfinder's CSV export: a quoted header, a unit line, comma-separated rows (PedPy's demo
    ``pathfinder.csv``)."""
    lines = ['"t","id","name","active","x","y","z","v","location"',
             f'"s","","","","{x_unit}","{x_unit}","m","m/s",""']
    lines += [f'{t:.6f},{i},"{i:05d}",1,{x:.6f},{y:.6f},0.000000,1.0,"Room00"' for i, t, x, y in
              df[["id", "t", "x", "y"]].itertuples(index=False)]
    path.write_text("\n".join(lines) + "\n")


def write_pathfinder_json(path, df):
    """Pathfinder's JSON export: agent id -> time (s, as a string) -> {name, position {x, y, z}}."""
    obj = {}
    for i, t, x, y in df[["id", "t", "x", "y"]].itertuples(index=False):
        obj.setdefault(str(i - 1), {})[f"{t:.2f}"] = {"name": f"{i:05d}", "isActive": True,
                                                       "position": {"x": x, "y": y, "z": 0.0}}
    path.write_text(json.dumps(obj, indent=1))
    return {k: int(k) for k in obj}


def write_crowdit(path, df, *, compress=False):
    """crowd:it's trajectory CSV: ``time,pedID,posX,posY`` (PedPy's demo ``crowdit.csv.gz``)."""
    text = "time,pedID,posX,posY\n" + "".join(f"{t:.2f},{i},{x:.6f},{y:.6f}\n" for i, t, x, y in
                                              df[["id", "t", "x", "y"]].itertuples(index=False))
    if compress:
        with gzip.open(path, "wt") as fh:
            fh.write(text)
    else:
        path.write_text(text)


def write_viswalk(path, df):
    """Viswalk's pedestrian record (``*.pp``): ``$VISION``, ``*`` comment lines, a
    ``$PEDESTRIAN:NO;SIMSEC;COORDCENTX;COORDCENTY`` header, ``;``-separated rows."""
    head = ["$VISION", "* File: test.inpx", "* Comment:", "* Date: 01/01/2026 00:00:00", "*",
            "* Table: Pedestrians In Network", "*", "* NO: No, Number (Unique pedestrian number)",
            "* SIMSEC: SimSec, Simulation second (Simulation time [s]) [s]", "* COORDCENTX: CoordCentX",
            "* COORDCENTY: CoordCentY", "*", "$PEDESTRIAN:NO;SIMSEC;COORDCENTX;COORDCENTY"]
    rows = [f"{i};{t:.2f};{x:.6f};{y:.6f}" for i, t, x, y in df[["id", "t", "x", "y"]].itertuples(index=False)]
    path.write_text("\n".join(head + rows) + "\n")


def write_vadere(path, df, *, step=0.37):
    """Vadere's ``postvis.traj``: an ``#IDXCOL`` comment, then ``pedestrianId simTime endTime-PID1
    startX-PID1 startY-PID1 endX-PID1 endY-PID1 targetId-PID2``: one row per step from (startX,
    startY) at simTime to (endX, endY) at endTime, event-driven (here every ``step`` s)."""
    lines = ["#IDXCOL=2,DATACOL=6,SEP=' '",
             "pedestrianId simTime endTime-PID1 startX-PID1 startY-PID1 endX-PID1 endY-PID1 targetId-PID2"]
    for i, g in df.groupby("id"):
        t0, t1 = float(g["t"].min()), float(g["t"].max())
        x, y0 = float(g["x"].iloc[0]), float(g["y"].iloc[0])
        v = (float(g["y"].iloc[-1]) - y0) / (t1 - t0)
        ts = [float(t) for t in np.append(np.arange(t0, t1, step), t1)]
        for a, b in zip(ts[:-1], ts[1:]):
            lines.append(f"{i} {a!r} {b!r} {x!r} {y0 + v * (a - t0)!r} {x!r} {y0 + v * (b - t0)!r} 1")
        lines.append(f"{i} {ts[-1]!r} {ts[-1] + step!r} {x!r} {y0 + v * (ts[-1] - t0)!r} {x!r} "
                     f"{y0 + v * (ts[-1] - t0)!r} 1")
    path.write_text("\n".join(lines) + "\n")


def write_vadere_scenario(path, *, width=6.0, height=12.0, box=0.5, obstacles=((-1.0, 0.5, 1.5, 0.5),)):
    """A Vadere scenario (JSON): bounds with a bounding box of ``box`` m and rectangular obstacles
    (x, y, width, height) in the scenario's frame (origin at the bounds' corner)."""
    obj = {"name": "t", "scenario": {"topography": {
        "attributes": {"bounds": {"x": -3.0, "y": -6.0, "width": width, "height": height}, "boundingBoxWidth": box},
        "obstacles": [{"id": k + 1, "shape": {"type": "RECTANGLE", "x": x, "y": y, "width": w, "height": h}}
                      for k, (x, y, w, h) in enumerate(obstacles)]}}}
    path.write_text(json.dumps(obj))


def write_crowdit_floor(path, walls):
    """A crowd:it floor (XML): ``<floor><layer><wall closed="true"><point x= y=/>...``."""
    body = "".join(f'    <wall closed="true" id="w{k}">\n' + "".join(f'      <point x="{x}" y="{y}"/>\n' for x, y in w)
                   + "    </wall>\n" for k, w in enumerate(walls))
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<floor xmlFormat="0.11.7">\n  <layer id="l0">\n'
                    f"{body}  </layer>\n</floor>\n")


# ---------------------------------------------------------------------------------------------
# one test per format
# ---------------------------------------------------------------------------------------------

def test_every_pedpy_format_is_registered():
    assert set(FORMATS) == {"auto", "petrack", "csv", "jupedsim", "hdf5", "vadere", "pathfinder-csv",
                            "pathfinder-json", "crowdit", "viswalk"}


def test_pathfinder_csv(tmp_path):
    df = _walkers()
    write_pathfinder_csv(tmp_path / "p.csv", df)
    assert detect_format(tmp_path / "p.csv") == "pathfinder-csv"
    rec = load_record(tmp_path / "p.csv")
    assert rec.format == "pathfinder-csv" and rec.unit == "m" and rec.walkable_area is None
    _check_table(rec, df)


def test_pathfinder_csv_in_feet_refused(tmp_path):
    write_pathfinder_csv(tmp_path / "p.csv", _walkers(), x_unit="ft")
    with pytest.raises(ValueError, match="unit line gives x in 'ft'"):
        load_record(tmp_path / "p.csv")


def test_pathfinder_json(tmp_path):
    df = _walkers()
    write_pathfinder_json(tmp_path / "p.json", df)
    assert detect_format(tmp_path / "p.json") == "pathfinder-json"
    rec = load_record(tmp_path / "p.json")
    assert rec.format == "pathfinder-json"
    ref = df.assign(id=df["id"] - 1)  # the JSON's keys are the agent ids
    _check_table(rec, ref)


@pytest.mark.parametrize("compress", [False, True])
def test_crowdit_with_its_floor(tmp_path, compress):
    df = _walkers()
    name = "c.csv.gz" if compress else "c.csv"
    write_crowdit(tmp_path / name, df, compress=compress)
    assert detect_format(tmp_path / name) == "crowdit"
    assert load_record(tmp_path / name).walkable_area is None  # no floor beside it yet
    # crowd:it walls are solid polygons: a room x in [-4, 4], y in [-6, 6] of 0.2 m slabs with a
    # 1 m door in the top wall, and a pillar; PedPy makes them holes in their bounding box (+ 1 mm)
    slabs = [(-4, -6, -3.8, 6), (3.8, -6, 4, 6), (-3.8, -6, 3.8, -5.8), (-3.8, 5.8, -0.5, 6), (0.5, 5.8, 3.8, 6),
             (2, 2, 3, 3)]
    write_crowdit_floor(tmp_path / "c.floor", [[(a, b), (c, b), (c, d), (a, d)] for a, b, c, d in slabs])
    rec = load_record(tmp_path / name)
    _check_table(rec, df)
    assert rec.walkable_source.startswith(str(tmp_path / "c.floor"))
    wa = rec.walkable_area
    solid = sum((c - a) * (d - b) for a, b, c, d in slabs)  # 7.64 m^2 of walls, 1 m^2 of pillar
    assert wa.geom_type == "Polygon" and wa.is_valid
    assert wa.area == pytest.approx(8.002 * 12.002 - solid, abs=1e-6)
    assert wa.contains(shapely.Point(0, 0)) and not wa.contains(shapely.Point(2.5, 2.5))
    assert read_walkable_area(tmp_path / "c.floor").equals(wa)


def test_viswalk(tmp_path):
    df = _walkers()
    write_viswalk(tmp_path / "v.pp", df)
    assert detect_format(tmp_path / "v.pp") == "viswalk"
    _check_table(load_record(tmp_path / "v.pp"), df)


def test_vadere_resampled_at_fps_with_its_scenario(tmp_path):
    """Event-driven Vadere steps every 0.37 s, resampled by PedPy at --fps 4: on straight walks
    the interpolation is exact, so the positions are the walkers' at t = frame / 4 (each walk cut
    to the whole frames inside its first and last event)."""
    df = _walkers()
    write_vadere(tmp_path / "postvis.traj", df)
    assert detect_format(tmp_path / "postvis.traj") == "vadere"
    with pytest.raises(ValueError, match="give --fps F"):
        load_record(tmp_path / "postvis.traj")
    rec = load_record(tmp_path / "postvis.traj", fps=4.0)
    assert rec.format == "vadere" and rec.walkable_area is None
    got = rec.positions
    for i, g in got.groupby("particle"):
        w = df[df["id"] == i]
        v = (w["y"].iloc[-1] - w["y"].iloc[0]) / (w["t"].iloc[-1] - w["t"].iloc[0])
        np.testing.assert_allclose(g["y"], w["y"].iloc[0] + v * (g["t"] - w["t"].iloc[0]), atol=1e-9)
        np.testing.assert_allclose(g["x"], w["x"].iloc[0], atol=1e-12)
        assert g["t"].iloc[0] == pytest.approx(w["t"].iloc[0]) and g["t"].iloc[-1] >= w["t"].iloc[-1] - 1e-9
    np.testing.assert_allclose(got["t"], got["frame"] / 4.0, atol=1e-12)
    # the scenario beside it (a Vadere output directory holds its copy) is the walkable area:
    # 6 x 12 m bounds less a 0.5 m bounding box, one 1.5 x 0.5 m obstacle
    write_vadere_scenario(tmp_path / "room.scenario")
    rec = load_record(tmp_path / "postvis.traj", fps=4.0)
    assert rec.walkable_area.area == pytest.approx(5.0 * 11.0 - 0.75)
    assert rec.walkable_area.bounds == pytest.approx((-2.5, -5.5, 2.5, 5.5))
    # obstacles touching the bounding box: read with PedPy's 1 mm margin (its user guide's)
    write_vadere_scenario(tmp_path / "room.scenario", obstacles=((0.5, 2.0, 2.0, 1.0),))
    assert read_walkable_area(tmp_path / "room.scenario").area == pytest.approx(5.002 * 11.002 - 2.0 + 1e-3, abs=1e-3)


# ---------------------------------------------------------------------------------------------
# clocks and units read from the files, checked like --fps and --unit
# ---------------------------------------------------------------------------------------------

def test_time_step_that_is_not_one_over_n_seconds_refused(tmp_path):
    """PedPy gives time-stamped formats the frame rate round(1 / mean step), a whole number: with
    0.3 s steps that is 3 fps, and frame / fps drifts 10 % from the file's times. Refused."""
    write_crowdit(tmp_path / "c.csv", _walkers(fps=1 / 0.3))
    with pytest.raises(ValueError, match="1/n s"):
        load_record(tmp_path / "c.csv")
    write_crowdit(tmp_path / "slow.csv", _walkers(fps=1 / 0.36))  # 2.78 -> 3 fps: frames skipped
    with pytest.raises(ValueError, match="not on PedPy's frames"):
        load_record(tmp_path / "slow.csv")


def test_frame_rate_below_one_refused(tmp_path):
    """Steps of 4 s: PedPy's round(1 / 4) = 0 fps, refused like --fps 0 (not a division by zero)."""
    df = _walkers()
    write_viswalk(tmp_path / "v.pp", df.assign(t=df["t"] * 16))
    with pytest.raises(ValueError, match=r"frame rate \(PedPy.s round.* 0.0; allowed: a frame rate in \(0, 10000\]"):
        load_record(tmp_path / "v.pp")


@pytest.mark.parametrize("kw, match", [({"fps": 10.0}, "differs from the frame rate of the file's times"),
                                       ({"unit": "cm"}, "PedPy reads Pathfinder CSV files in metres")])
def test_fps_and_unit_against_the_file(tmp_path, kw, match):
    write_pathfinder_csv(tmp_path / "p.csv", _walkers())
    with pytest.raises(ValueError, match=match):
        load_record(tmp_path / "p.csv", **kw)


def test_forced_format(tmp_path):
    """--format forces a reader; a CSV of Pathfinder's columns read as plain csv (id, t, x, y with
    the unit line) fails on the unit line, with one line."""
    write_pathfinder_csv(tmp_path / "p.csv", _walkers())
    assert load_record(tmp_path / "p.csv", fmt="pathfinder-csv").format == "pathfinder-csv"
    with pytest.raises(ValueError, match="column 'id': missing or NaN in data row 1"):
        load_record(tmp_path / "p.csv", fmt="csv", unit="m")


@pytest.mark.parametrize("fmt", ["vadere", "pathfinder-csv", "pathfinder-json", "crowdit", "viswalk"])
def test_calibrate_refuses_a_broken_file_with_one_line(fmt, tmp_path, capsys):
    """A truncated file in each format: one line, exit 2, nothing written (PedPy's error, named)."""
    path = tmp_path / "broken.txt"
    path.write_text({"vadere": "pedestrianId simTime\n1 0.0\n", "pathfinder-csv": '"t","id","x","y"\n"s","","m","m"\n',
                     "pathfinder-json": '{"0": {"0.0": ', "crowdit": "time,pedID,posX,posY\n",
                     "viswalk": "$VISION\n$PEDESTRIAN:NO;SIMSEC\n1;0.0\n"}[fmt])
    argv = ["calibrate", "--trajectories", str(path), "--exit-line=-1,0,1,0", "--format", fmt,
            "--out", str(tmp_path / "out"), "--quiet"] + (["--fps", "4"] if fmt == "vadere" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("egress: error: ") and "\n" not in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_calibrate_trajectories_reads_a_viswalk_record(tmp_path, monkeypatch):
    """``calibrate --trajectories`` hands the calibration the Viswalk walkers' positions and their
    crossings of y = 0 (the pipeline itself is tested elsewhere; stopped at its door)."""
    from comparison.calibrate import pipeline

    class Stop(Exception):
        pass

    seen = {}

    def spy(source, pos, ev, **kw):
        seen.update(source=source, pos=pos, ev=ev)
        raise Stop

    monkeypatch.setattr(pipeline, "calibrate_positions", spy)
    df = _walkers()
    write_viswalk(tmp_path / "v.pp", df)
    with pytest.raises(Stop):
        main(["calibrate", "--trajectories", str(tmp_path / "v.pp"), "--exit-line=-2,0,2,0",
              "--out", str(tmp_path / "o"), "--quiet"])
    assert seen["source"] == "trajectories:v.pp"
    # each walker's first position with y > 0 (none starts on the line)
    first = df[df["y"] > 0].groupby("id")["t"].min()
    np.testing.assert_allclose(seen["ev"].set_index("particle")["t"].sort_index(), first.sort_index(), atol=1e-9)
    assert math.isclose(seen["pos"]["t"].diff().dropna().abs().replace(0, np.nan).min(), 0.25)


def test_avalanches_from_trajectories_equal_avalanches_from_their_crossing_times(tmp_path, capsys):
    """``egress avalanches FILE --exit-line ...`` on a crowd:it file gives the same statistics as
    the same passage times written as a one-column file (the crossing times computed here from
    the walkers' closed form: the first frame at or past y = 0)."""
    rng = np.random.default_rng(11)
    n = 90
    # bursts of passages separated by long lapses: exit times on a 0.25 s grid
    gaps = np.where(rng.random(n) < 0.15, rng.uniform(3.0, 8.0, n), rng.exponential(0.5, n))
    t_pass = np.round(np.cumsum(gaps) * FPS) / FPS
    rows = []
    for i, tp in enumerate(t_pass):
        t = tp + np.arange(-8, 8) / FPS  # y = 1.0 (t - tp) + 0.1: crosses y = 0 between tp - 0.25 and tp
        rows.append(pd.DataFrame({"id": i + 1, "t": t, "x": 0.0, "y": (t - tp) + 0.1}))
    df = pd.concat(rows, ignore_index=True)
    df = df[df["t"] >= 0]
    write_crowdit(tmp_path / "c.csv", df)
    first = df[df["y"] > 0].groupby("id")["t"].min().sort_values()
    (tmp_path / "times.txt").write_text("\n".join(f"{v!r}" for v in first) + "\n")
    common = ["--seed", "3", "--resamples", "49", "--bootstrap", "19", "--quiet"]
    assert main(["avalanches", str(tmp_path / "c.csv"), "--exit-line=-1,0,1,0", "--out", str(tmp_path / "a"),
                 *common]) == 0
    assert main(["avalanches", str(tmp_path / "times.txt"), "--out", str(tmp_path / "b"), *common]) == 0
    capsys.readouterr()
    ja = json.loads((tmp_path / "a" / "avalanches.json").read_text())
    jb = json.loads((tmp_path / "b" / "avalanches.json").read_text())
    assert ja.pop("source") == "c.csv" and jb.pop("source") == "times.txt"
    assert ja == jb and ja["n_events"] == n


@pytest.mark.parametrize("extra, match", [(["--sizes"], "--sizes: not with --exit-line"),
                                          (["--format", "viswalk"], "--format: applies only with --exit-line"),
                                          (["--exit-line", "0,0,0,0"], "end points must differ")])
def test_avalanches_trajectory_options_refused(extra, match, tmp_path, capsys):
    write_viswalk(tmp_path / "v.pp", _walkers())
    argv = ["avalanches", str(tmp_path / "v.pp"), "--out", str(tmp_path / "o"), "--quiet", *extra]
    if "--exit-line" not in extra and "--format" not in extra:
        argv += ["--exit-line=-1,0,1,0"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err, err
    assert not (tmp_path / "o").exists()


def test_pedpy_demo_files_load():
    """PedPy's own demo files (tests/data/pedpy_demo, MIT): its Vadere bottleneck with the scenario
    beside it (read with PedPy's 1 mm margin) and its crowd:it building with its floor."""
    from pathlib import Path

    demo = Path(__file__).resolve().parent / "data" / "pedpy_demo"
    v = load_record(demo / "vadere_bottleneck" / "postvis.traj", fps=10.0)
    assert v.format == "vadere" and v.positions["particle"].nunique() == 20
    assert v.walkable_area.bounds == pytest.approx((0.499, 0.499, 7.501, 9.501)) and len(v.walkable_area.interiors) == 2
    c = load_record(demo / "crowdit" / "crowdit.csv.gz")
    assert c.format == "crowdit" and c.fps == 2.0 and c.positions["particle"].nunique() == 20
    assert c.walkable_source.startswith(str(demo / "crowdit" / "crowdit.floor"))
    assert c.walkable_area.is_valid and len(c.walkable_area.interiors) > 10
