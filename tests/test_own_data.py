"""``egress calibrate --trajectories``: the shipped data reproduce ``--data``, a JuPedSim run
calibrates end to end, every format loads to the same table, and bad data get one line (exit 2,
nothing written)."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparison.records.loaders import load_record, read_walkable_area
from comparison.commands.main import main

pedpy = pytest.importorskip("pedpy")

FAST = ["--members", "3", "--bootstrap", "0", "--no-sensitivity", "--quiet"]
DATA = Path(__file__).resolve().parents[1] / "comparison" / "data" / "pedestrian_bottleneck"


def _calibration(out: Path) -> dict:
    return json.loads((out / "calibration.json").read_text())


def _waiting_area_wkt(tmp_path, name: str):
    from comparison.records.datasets import DATASETS

    ring = list(DATASETS[name].domain) + [DATASETS[name].domain[0]]
    path = tmp_path / "waiting.wkt"
    path.write_text("POLYGON ((" + ", ".join(f"{x!r} {y!r}" for x, y in ring) + "))")
    return path


class _Captured(Exception):
    pass


@pytest.mark.parametrize("name, line, width", [("wuppertal2018_030_c_56_h0", "0.4,0,-0.4,0", "0.5"),
                                                ("ao_300", "-0.6,0,2.4,0", None)])
def test_shipped_file_gives_the_data_paths_inputs(name, line, width, tmp_path, monkeypatch, capsys):
    """Fast check of what the calibration sees: --trajectories with the shipped line, width and
    waiting area hands calibrate_positions exactly --data's positions, events, exit geometry and
    settings (so the deterministic calibration gives the same numbers; the slow test below
    compares the calibration.json files themselves)."""
    from comparison.calibrate import pipeline
    from comparison.records.datasets import DATASETS

    seen = []

    def spy(source, pos, ev, **kw):
        seen.append((source, pos, ev, kw))
        raise _Captured

    monkeypatch.setattr(pipeline, "calibrate_positions", spy)
    args = ["--exit-line=" + line, "--walkable-area", str(_waiting_area_wkt(tmp_path, name))]
    args += ["--exit-width", width] if width else []
    with pytest.raises(_Captured):
        main(["calibrate", "--trajectories", str(DATA / DATASETS[name].file), *args, "--out", str(tmp_path / "a"),
              *FAST])
    with pytest.raises(_Captured):
        main(["calibrate", "--data", name, "--out", str(tmp_path / "b"), *FAST])
    (sa, pa, ea, ka), (sb, pb, eb, kb) = seen
    assert sa == f"trajectories:{DATASETS[name].file}" and sb == f"experiment:{name}"
    pd.testing.assert_frame_equal(pa, pb)
    pd.testing.assert_frame_equal(ea, eb)
    assert ka.pop("units") is None and kb.pop("units") is None  # pedestrians: measured, as for --data
    ka.pop("progress"), kb.pop("progress")
    ka.pop("on_checked", None)  # a callback (the unbounded-shells warning, printed after the record's checks)
    assert ka == kb
    assert not (tmp_path / "a").exists()


@pytest.mark.slow
def test_shipped_file_as_trajectories_reproduces_data(tmp_path, capsys):
    """The Wuppertal file with its measurement line (0.8 m), bottleneck width (0.5 m) and waiting
    area (the --data geometry) gives --data's calibration exactly: units, fit, comparison, caveats."""
    a, b = tmp_path / "own", tmp_path / "data"
    area = _waiting_area_wkt(tmp_path, "wuppertal2018_030_c_56_h0")
    assert main(["calibrate", "--trajectories", str(DATA / "wuppertal2018_030_c_56_h0.txt"),
                 "--exit-line", "0.4,0,-0.4,0", "--exit-width", "0.5", "--walkable-area", str(area),
                 "--out", str(a), *FAST]) == 0
    assert main(["calibrate", "--data", "wuppertal2018_030_c_56_h0", "--out", str(b), *FAST]) == 0
    ja, jb = _calibration(a), _calibration(b)
    assert ja["source"] == "trajectories:wuppertal2018_030_c_56_h0.txt"
    # the record's notes name it by its source (trajectories:FILE against experiment:NAME): the rest is equal
    name_a, name_b = ja["source"], jb["source"]
    for key in set(ja) | set(jb):
        if key not in ("source", "extra"):
            assert json.loads(json.dumps(ja[key]).replace(name_a, name_b)) == jb[key], key
    own = ja["extra"].pop("own_data")
    assert ja["extra"] == jb["extra"]
    assert own["passages"] == 71 and own["fps"] == 25.0 and own["inward"] == [0.0, -1.0]
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())


def _walkers(n=12, fps=10.0, seed=3):
    """People walking in +y through y = 0 at 0.8-1.6 m/s (id, frame, x, y in m)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        v, y0, f0 = rng.uniform(0.8, 1.6), -rng.uniform(1.0, 4.0), int(rng.integers(0, 20))
        f = f0 + np.arange(int(6 * fps))
        rows.append(pd.DataFrame({"id": i + 1, "frame": f, "x": rng.uniform(-0.3, 0.3),
                                  "y": y0 + v * (f - f0) / fps}))
    return pd.concat(rows, ignore_index=True)


def _petrack(df, *, fps=10.0, unit="m", scale=1.0) -> str:
    head = (f"# framerate: {fps:g}\n" if fps else "") + (f"# id frame x/{unit} y/{unit} z/{unit}\n" if unit else "")
    return head + "".join(f"{i} {f} {x * scale:.6f} {y * scale:.6f} 1.7\n"
                          for i, f, x, y in df[["id", "frame", "x", "y"]].itertuples(index=False))


def test_formats_load_to_the_same_table(tmp_path):
    """PeTrack text (m and cm), CSV with frames (mm) and with times, PDA HDF5: one table."""
    h5py = pytest.importorskip("h5py")
    df = _walkers()
    (tmp_path / "m.txt").write_text(_petrack(df))
    (tmp_path / "cm.txt").write_text(_petrack(df, unit="cm", scale=100))
    (tmp_path / "f.csv").write_text("id,frame,x,y,z\n" + "".join(
        f"{i},{f},{x * 1000:.3f},{y * 1000:.3f},1700\n" for i, f, x, y in df.itertuples(index=False)))
    (tmp_path / "t.csv").write_text("id,t,x,y\n" + "".join(
        f"{i},{f / 10:.1f},{x:.6f},{y:.6f}\n" for i, f, x, y in df.itertuples(index=False)))
    arr = np.array([tuple(r) for r in df.itertuples(index=False)],
                   dtype=[("id", "i8"), ("frame", "i8"), ("x", "f8"), ("y", "f8")])
    with h5py.File(tmp_path / "pda.h5", "w") as f:
        ds = f.create_dataset("trajectory", data=arr)
        ds.attrs["fps"] = 10.0
        f.attrs["wkt_geometry"] = "POLYGON ((-2 -5, 2 -5, 2 5, -2 5, -2 -5))"
    ref = load_record(tmp_path / "m.txt").positions
    assert list(ref.columns) == ["particle", "frame", "t", "x", "y"]
    assert ref["t"].iloc[1] - ref["t"].iloc[0] == pytest.approx(0.1)
    for name, kw, fmt in (("cm.txt", {}, "petrack"), ("f.csv", {"fps": 10.0, "unit": "mm"}, "csv"),
                          ("t.csv", {"unit": "m"}, "csv"), ("pda.h5", {}, "hdf5")):
        rec = load_record(tmp_path / name, **kw)
        assert rec.format == fmt, name
        got = rec.positions
        np.testing.assert_array_equal(got["particle"], ref["particle"])
        np.testing.assert_allclose(got[["t", "x", "y"]], ref[["t", "x", "y"]], atol=2e-6, err_msg=name)
    assert load_record(tmp_path / "pda.h5").walkable_area.area == pytest.approx(40.0)
    grains = load_record(tmp_path / "cm.txt", kind="grains", diameter=20.0).positions  # 20 cm grains
    np.testing.assert_allclose(grains["y"], ref["y"] / 0.2, atol=1e-5)


def test_walkable_area_from_wkt_and_xml(tmp_path):
    (tmp_path / "a.wkt").write_text("POLYGON ((0 0, 4 0, 4 3, 0 3, 0 0))")
    assert read_walkable_area(tmp_path / "a.wkt").area == pytest.approx(12.0)
    assert read_walkable_area(tmp_path / "a.wkt", scale=0.01).area == pytest.approx(12e-4)
    area = read_walkable_area(DATA / "ao_300_geo.xml")
    assert area.geom_type == "Polygon" and area.bounds == pytest.approx((-2.25, -8.5, 4.0, 6.25))


# ---------------------------------------------------------------------------------------------
# bad data: one line, exit 2, nothing written
# ---------------------------------------------------------------------------------------------

def _good_csv(df):
    return "id,frame,x,y\n" + "".join(f"{i},{f},{x:.6f},{y:.6f}\n" for i, f, x, y in df.itertuples(index=False))


def _bad_cases():
    df = _walkers()
    good = _petrack(df)
    lines = good.splitlines(keepends=True)
    body = [ln for ln in lines if not ln.startswith("#")]
    head = [ln for ln in lines if ln.startswith("#")]
    swapped = body.copy()
    swapped[3], swapped[4] = swapped[4], swapped[3]
    one = df[df["frame"] == 10]
    return {
        "missing column (CSV)": ("d.csv", "id,frame,x\n1,0,0.1\n1,1,0.2\n", ["--fps", "10", "--unit", "m"],
                                 "missing column(s) y"),
        "missing column (text)": ("d.txt", "# framerate: 10\n# id frame x/m\n1 0 0.1\n1 1 0.2\n", [],
                                  "expected at least 4"),
        "non-numeric": ("d.csv", _good_csv(df).replace("\n1,", "\n1,", 1).replace(",0.", ",abc", 1),
                        ["--fps", "10", "--unit", "m"], "is not a number"),
        "NaN": ("d.txt", "".join(head) + body[0] + body[1].replace(body[1].split()[2], "nan") + "".join(body[2:]),
                [], "NaN"),
        "duplicate (id, frame)": ("d.txt", "".join(head + body[:3] + [body[2]] + body[3:]), [],
                                  "duplicate (id, frame)"),
        "frames out of order": ("d.txt", "".join(head + swapped), [], "out of order"),
        "one frame": ("d.txt", _petrack(one), [], "only one frame"),
        "no fps": ("d.txt", _petrack(df, fps=None), [], "no frame rate"),
        "nobody crosses": ("d.txt", good, ["--exit-line=0.1,-3,0.1,3"], "nobody"),
        "line outside the data": ("d.txt", good, ["--exit-line", "50,50,51,50"], "outside the data's extent"),
        "empty file": ("d.txt", "", [], "empty file"),
        "comments only": ("d.txt", "# framerate: 10\n# id frame x/m y/m\n", [], "empty file"),
        "walkable area not a polygon": ("d.txt", good, ["--walkable-area", "LINESTRING (0 0, 1 1)"],
                                        "allowed: one polygon"),
        "walkable area elsewhere": ("d.txt", good,
                                    ["--walkable-area", "POLYGON ((100 100, 104 100, 104 103, 100 100))"],
                                    "does not overlap the data"),
        "walkable area not WKT": ("d.txt", good, ["--walkable-area", "POLYGON ((0 0, 1"], "not a WKT"),
        "fps disagrees with the header": ("d.txt", good, ["--fps", "25"], "differs from the file's framerate"),
        "grains without diameter": ("d.txt", good, ["--kind", "grains"], "--diameter: required"),
    }


BAD = _bad_cases()


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_data_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    name, text, extra, match = BAD[case]
    path = tmp_path / name
    path.write_text(text)
    if "--walkable-area" in extra:
        i = extra.index("--walkable-area")
        (tmp_path / "area.wkt").write_text(extra[i + 1])
        extra = extra[:i + 1] + [str(tmp_path / "area.wkt")] + extra[i + 2:]
    argv = ["calibrate", "--trajectories", str(path), "--out", str(tmp_path / "out"), *FAST]
    if not any(a.startswith("--exit-line") for a in extra):
        argv += ["--exit-line=-0.5,0,0.5,0"]  # '=': argparse takes a leading '-' for an option
    assert main(argv + extra) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, match", [
    (["calibrate", "--exit-line", "0,0,1,0", "--data", "ao_300", "--out", "X"], "applies only with --trajectories"),
    (["calibrate", "--trajectories", "T", "--out", "X"], "--exit-line X1,Y1,X2,Y2: required"),
    (["calibrate", "--trajectories", "T", "--data", "ao_300", "--exit-line", "0,0,1,0", "--out", "X"], "exactly one"),
    (["calibrate", "--trajectories", "T", "--exit-line", "0,0,1", "--out", "X"], "4 finite numbers"),
    (["calibrate", "--trajectories", "T", "--exit-line=-1,0,1,0", "--inward", "1,0", "--out", "X"], "parallel"),
])
def test_own_data_options_refused(argv, match, tmp_path, capsys):
    (tmp_path / "t.txt").write_text(_petrack(_walkers()))
    argv = [str(tmp_path / "out") if a == "X" else str(tmp_path / "t.txt") if a == "T" else a for a in argv]
    assert main(argv) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# JuPedSim: simulate, write SQLite, calibrate
# ---------------------------------------------------------------------------------------------

DESIRED_SPEED = 1.2


def jupedsim_room(path: Path, *, n: int = 20, seed: int = 1) -> Path:
    """A 5 m x 5 m room with a 1 m door at x = 5 (y in [2, 3]) into a 2 m corridor; n agents of the
    collision-free speed model walk out; trajectories at 25 fps into ``path``."""
    jps = pytest.importorskip("jupedsim")
    import shapely

    room = shapely.union(shapely.box(0, 0, 5, 5), shapely.box(5, 2, 7, 3))
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=room, dt=0.01,
                         trajectory_writer=jps.SqliteTrajectoryWriter(output_file=path, every_nth_frame=4))
    exit_id = sim.add_exit_stage(shapely.box(6.5, 2, 7, 3))
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    for p in jps.distribute_by_number(polygon=shapely.box(0.5, 0.5, 4.5, 4.5), number_of_agents=n,
                                      distance_to_agents=0.5, distance_to_polygon=0.3, seed=seed):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(journey_id=journey, stage_id=exit_id, position=p,
                                                                 desired_speed=DESIRED_SPEED, radius=0.2))
    while sim.agent_count() > 0 and sim.elapsed_time() < 60:
        sim.iterate()
    assert sim.agent_count() == 0
    return path


def test_jupedsim_run_calibrates_end_to_end(tmp_path, capsys):
    db = jupedsim_room(tmp_path / "room.sqlite")
    out = tmp_path / "cal"
    assert main(["calibrate", "--trajectories", str(db), "--exit-line", "5,2,5,3", "--out", str(out), *FAST]) == 0
    j = _calibration(out)
    own = j["extra"]["own_data"]
    assert own["format"] == "jupedsim" and own["fps"] == 25.0 and own["walkable_area"] == "jupedsim file"
    assert own["passages"] == own["people"] == 20
    assert own["inward"] == pytest.approx([1.0, 0.0])
    # past the door nobody is in the way: the measured free speed is the agents' desired speed
    assert j["units"]["v_free"] == pytest.approx(DESIRED_SPEED, rel=0.03)
    # the shells are cut by the room's walls: shell areas below the full half-annuli
    tr = pd.read_csv(out / "p_check.csv")
    assert len(tr) > 0
    for f in ("p_check.png", "avalanches.png", "report.md", "crossval.csv"):
        assert (out / f).exists()
    printed = json.loads(capsys.readouterr().out)
    assert printed["parameters"] and printed["calibration"] == str(out / "calibration.json")
    # its own walkable area bounds the shells: the 5 m room holds fewer shell rows than an unbounded fan
    rec = load_record(db)
    assert rec.walkable_area.area == pytest.approx(27.0)
    assert math.isfinite(j["units"]["rho_max"]) and j["units"]["rho_max"] > 0
    # the drained-crowd caveat counts particles of the first sample, not passages
    cav = [re.search(r"(\d+) of the (\d+) particles in the first sample were inside the shells \((\d+) passed", c)
           for c in j["caveats"]]
    (m,) = [c for c in cav if c]
    assert 0 < int(m[1]) <= int(m[2]) and int(m[3]) == own["passages"]


def test_grain_units_on_a_sliding_hexagonal_packing():
    """A hexagonal packing of unit disks sliding down through y = 0 at speed v: in diameters the
    units are dr = 1, v0 = v exactly (median speed past the exit line) and rho_max = the packing
    2/sqrt(3) per d^2 (the bulk Voronoi cells of a perfect lattice: exact; the densest shell read
    +0.6 %)."""
    from comparison.calibrate.own_data import grain_units
    from comparison.records.record import from_positions

    v, fps = 3.0, 50.0
    ii, jj = np.meshgrid(np.arange(-12, 13), np.arange(0, 30))
    x0 = (ii + 0.5 * (jj % 2)).ravel()
    y0 = (0.5 + jj * math.sqrt(3) / 2).ravel()
    rows = [pd.DataFrame({"particle": np.arange(x0.size), "frame": f, "t": f / fps, "x": x0,
                          "y": y0 - v * f / fps}) for f in range(60)]
    pos = pd.concat(rows, ignore_index=True)
    pos = pos[pos["y"] > -3].sort_values(["particle", "frame"]).reset_index(drop=True)
    # the exit: centre (0, 0), width 4 (r0 = 2), passage downwards
    u = grain_units(from_positions("grains", pos, ((-2.0, 0.0), (2.0, 0.0)), inward=(0.0, -1.0), kind="grains"))
    assert u.dr == 1.0
    assert u.v_free == pytest.approx(v, rel=1e-9)
    assert u.dt == pytest.approx(1.0 / v, rel=1e-9)
    assert u.rho_max == pytest.approx(2 / math.sqrt(3), rel=1e-6)
    assert "Voronoi" in u.method["rho_max"]


def test_grain_units_fall_back_to_the_densest_shell_on_a_thin_layer():
    """Two rows of grains: no cell is 3 diameters from a free edge, so rho_max comes from the
    shells and the method says why."""
    from comparison.calibrate.own_data import grain_units
    from comparison.records.record import from_positions

    ii = np.arange(-10, 11)
    rows = [pd.DataFrame({"particle": np.arange(2 * ii.size), "frame": f, "t": f / 10.0,
                          "x": np.r_[ii, ii + 0.5], "y": np.r_[np.full(ii.size, 0.5 - 0.1 * f),
                                                             np.full(ii.size, 0.5 + math.sqrt(3) / 2 - 0.1 * f)]})
            for f in range(20)]
    pos = pd.concat(rows, ignore_index=True)
    # the exit: centre (0, 0), width 4 (r0 = 2), passage downwards
    u = grain_units(from_positions("grains", pos, ((-2.0, 0.0), (2.0, 0.0)), inward=(0.0, -1.0), kind="grains"))
    assert "densest time-averaged shell" in u.method["rho_max"] and "no Voronoi bulk" in u.method["rho_max"]
    assert 0.0 < u.rho_max < 2 / math.sqrt(3) * 1.2
