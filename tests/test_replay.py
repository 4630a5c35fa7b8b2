"""``egress replay`` (issue 27 item 2): any record's room, entries and passages through one path
(:mod:`comparison.records.replay_any`), the shipped replay scenes as instances of it, the
command's outputs, refusals and reproducibility, and rooms the crowd was never fitted to.

Synthetic records are written here as files (PeTrack text, WKT) from closed-form walks, not by
the code under test; the shipped setups are pinned by fingerprints taken from the code before
the conversion (main 881a673)."""
from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

from comparison.commands.main import main
from comparison.records.record import from_positions
from comparison.records.replay_any import (Room, line_passages, move_into_area, open_exit, replay_inputs,
                                           room_from_area, to_record_clock)

pytest.importorskip("pedpy")

DEMO = Path(__file__).resolve().parent / "data" / "pedpy_demo"

# a waiting area x in [-2, 2], y in [-6, 0] with a 1 m wide, 2 m long corridor beyond y = 0
ROOM_WKT = "POLYGON ((-2 -6, 2 -6, 2 0, 0.5 0, 0.5 2, -0.5 2, -0.5 0, -2 0, -2 -6))"
LINE = ((-0.5, 0.0), (0.5, 0.0))


def _length(walls) -> float:
    return sum(math.dist(a, b) for a, b in walls)


# ---------------------------------------------------------------------------------------------
# the room of a walkable area
# ---------------------------------------------------------------------------------------------

def test_opening_where_the_line_lies_on_the_area_edge():
    """The Wuppertal waiting area (x in [-2.8, 2.8], y in [0, 7]) with its measurement line on the
    front edge: the edge opens exactly between the line's ends, every other edge stays."""
    area = shapely.Polygon([(-2.8, 0), (2.8, 0), (2.8, 7), (-2.8, 7)])
    line = ((0.4, 0.0), (-0.4, 0.0))
    room = room_from_area(area, line, (0.0, -1.0))
    assert _length(room.walls) == pytest.approx(2 * (5.6 + 7.0) - 0.8, abs=1e-12)
    front = sorted(sorted((a[0], b[0])) for a, b in room.walls if a[1] == 0 and b[1] == 0)
    np.testing.assert_allclose(front, [[-2.8, -0.4], [0.4, 2.8]], rtol=0, atol=1e-12)
    assert room.door == room.measure_line == line and room.width_m == pytest.approx(0.8)


def test_a_line_wider_than_the_door_opens_the_door_only():
    """The whole Wuppertal room (corridor and the 0.5 m bottleneck, data README) with PedPy's 0.8 m
    measurement line across the bottleneck's entrance: the model's exit is the line's part inside
    the room (the 0.5 m entrance), the front wall beside it stays whole; the passages are still
    counted on the whole line."""
    area = shapely.Polygon([(-2.8, 0), (-0.25, 0), (-0.25, -1.1), (0.25, -1.1), (0.25, 0), (2.8, 0), (2.8, 7),
                            (-2.8, 7)])
    line = ((0.4, 0.0), (-0.4, 0.0))
    room = room_from_area(area, line, (0.0, -1.0))
    np.testing.assert_allclose(room.door, ((0.25, 0.0), (-0.25, 0.0)), atol=1e-6)
    assert room.measure_line == line and room.width_m == pytest.approx(0.5, abs=1e-6)
    assert _length(room.walls) == pytest.approx(area.length, abs=1e-9)  # nothing opened: the door is open already


def test_walls_across_the_way_out_open_within_the_depth_side_walls_stay():
    """A corridor beyond the line: its side walls stay; its end wall 0.3 m past the line is
    opened (nobody could walk the removal distance), one 2 m past stays."""
    for end, opened in ((0.3, True), (2.0, False)):
        area = shapely.Polygon([(-2, -6), (2, -6), (2, 0), (0.5, 0), (0.5, end), (-0.5, end), (-0.5, 0), (-2, 0)])
        walls = open_exit([((float(a), float(b)), (float(c), float(d))) for a, b, c, d in
                           np.c_[area.exterior.coords[:-1], area.exterior.coords[1:]]], LINE, (0.0, 1.0), depth=1.0)
        ends = [w for w in walls if w[0][1] == end and w[1][1] == end]
        sides = [w for w in walls if abs(w[0][0]) == 0.5 and w[0][0] == w[1][0]]
        assert (len(ends) == 0) == opened
        assert _length(sides) == pytest.approx(2 * end)


def test_exit_line_outside_the_area_refused():
    with pytest.raises(ValueError, match="lies outside the walkable area"):
        room_from_area(shapely.from_wkt(ROOM_WKT), ((5.0, 5.0), (6.0, 5.0)), (0.0, 1.0))


# ---------------------------------------------------------------------------------------------
# entries, passages, clock: synthetic records
# ---------------------------------------------------------------------------------------------

def _walks(n=30, fps=10.0, frame0=0, seed=2):
    """People walking straight at 1 m/s from (x0, y0) in the waiting area to (x0 / 5, 0) and on to
    y = 1.5, entering at frame0 + k (half at the first frame): particle, frame, t, x, y."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        x0, y0 = rng.uniform(-1.6, 1.6), rng.uniform(-5.5, -1.0)
        f_in = frame0 + (0 if i < n // 2 else int(rng.integers(1, 60)))
        goal = np.array([x0 / 5, 0.0])
        d = np.array([x0, y0]) - goal
        L1 = float(np.hypot(*d))
        s = np.arange(0, L1 + 1.5 + 0.1, 1.0 / fps)  # path length walked at 1 m/s
        pts = np.where(s[:, None] <= L1, np.array([x0, y0]) - (s[:, None] / L1) * d,
                       goal + np.c_[np.zeros_like(s), s - L1])
        f = f_in + np.arange(len(s))
        rows.append(pd.DataFrame({"particle": i + 1, "frame": f, "t": f / fps, "x": pts[:, 0], "y": pts[:, 1]}))
    return pd.concat(rows, ignore_index=True)


def _record(pos, fps=10.0):
    from comparison.records.record import RecordUnits

    return from_positions("test", pos, LINE, units=RecordUnits(fps=fps), walkable_area=shapely.from_wkt(ROOM_WKT))


def _room():
    return room_from_area(shapely.from_wkt(ROOM_WKT), LINE, (0.0, 1.0))


def test_entries_and_passages_on_the_records_clock():
    """Frames from 100 at 10 fps: the replay's clock starts at the first frame (t0 = 10 s), each
    person enters at its first frame minus t0 where first seen (0.25 m off the walls), the
    measured passages are the first crossings minus t0, and simulated rows map back to the
    record's ids and frames."""
    pos = _walks(frame0=100)
    rec = _record(pos)
    inp = replay_inputs(rec, _room())
    s = inp.setup
    first = pos.groupby("particle").first()
    assert inp.t0 == 10.0 and inp.frame0 == 100 and not inp.notes
    np.testing.assert_array_equal(s["ids"], first.index.to_numpy())
    np.testing.assert_allclose(s["entry_t"], first["t"] - 10.0, atol=1e-12)
    inner = first[(first.x.abs() < 1.75) & (first.y < -0.25) & (first.y > -5.75)]
    np.testing.assert_allclose(s["start_xy"][np.isin(s["ids"], inner.index)], inner[["x", "y"]], atol=1e-12)
    # crossing y = 0: the first frame with y > 0 (no walk ends on the line)
    exp = pos[pos.y > 0].groupby("particle")["t"].min().sort_values().to_numpy() - 10.0
    np.testing.assert_allclose(np.sort(s["exp_times"]), exp, atol=1e-9)
    assert s["duration"] == pytest.approx(pos.t.max() - 10.0 + 20.0)
    sim = pd.DataFrame({"particle": [0, 4], "t": [1.0, 2.5]})
    back = to_record_clock(sim, inp)
    assert back["particle"].tolist() == [s["ids"][0], s["ids"][4]]
    assert back["frame"].tolist() == [110, 125] and back["t"].tolist() == [11.0, 12.5]


def test_people_beyond_the_line_left_out_counterflow_refused_recrossers_kept():
    pos = _walks()
    extra = []
    # 101: stands beyond the line for the whole record (had passed before): left out
    extra.append(pd.DataFrame({"particle": 101, "frame": np.arange(50), "x": 0.0, "y": 1.0}))
    # 102: crosses forward, back, forward: kept, its first passage is measured
    y = np.r_[np.linspace(-2, 0.2, 23), np.linspace(0.1, -0.3, 5), np.linspace(-0.2, 1.0, 13)]
    extra.append(pd.DataFrame({"particle": 102, "frame": np.arange(len(y)), "x": 0.1, "y": y}))
    p2 = pd.concat([pos] + [e.assign(t=e.frame / 10.0) for e in extra], ignore_index=True)
    inp = replay_inputs(_record(p2), _room())
    assert inp.counts["left_out"] == 1 and 101 not in inp.setup["ids"] and 102 in inp.setup["ids"]
    assert inp.counts["recrossing"] == 1 and len(inp.notes) == 2
    cr = line_passages(p2[p2.particle == 102], LINE, (0.0, 1.0))
    assert cr["forward"].tolist() == [True, False, True]
    # 103 comes from beyond the line and walks against the flow: the whole record is refused
    back = pd.DataFrame({"particle": 103, "frame": np.arange(30), "x": 0.0, "y": np.linspace(1.5, -1.5, 30)})
    p3 = pd.concat([pos, back.assign(t=back.frame / 10.0)], ignore_index=True)
    with pytest.raises(ValueError, match=r"1 of 31 people come from beyond the exit line .*person 103"):
        replay_inputs(_record(p3), _room())


def test_entries_outside_the_area():
    area = shapely.from_wkt(ROOM_WKT)
    xy = np.array([[0.0, -3.0], [2.1, -3.0], [-2.0, -6.2]])
    moved, n = move_into_area(xy, np.array([1, 2, 3]), area)
    assert n == 2 and shapely.covers(area, shapely.points(moved)).all()
    np.testing.assert_allclose(moved[1], [2.0 - 1e-3, -3.0], atol=1e-9)
    with pytest.raises(ValueError, match=r"1 of 2 people .*person 9 at \(3\.000, -3\.000\), 1 m outside"):
        move_into_area(np.array([[0.0, -3.0], [3.0, -3.0]]), np.array([8, 9]), area)


# ---------------------------------------------------------------------------------------------
# the shipped replay scenes are instances of the one path
# ---------------------------------------------------------------------------------------------

#: fingerprints of the shipped setups (ids, starts, entry times and gaps, measured passages,
#: walls, lines, fps, duration) as the code before the conversion built them (main 881a673)
SHIPPED = {"wuppertal2018_040_c_56_h-": "9bf4fed901982c47", "wuppertal2018_030_c_56_h0": "7cc759d2b9b580f9",
           "ao_300": "c4abbcc7d9f82f05"}


def _fingerprint(s) -> str:
    h = hashlib.sha256()
    for k in ("ids", "start_xy", "entry_t", "entry_nn", "exp_times"):
        h.update(np.ascontiguousarray(getattr(s, k), dtype=float).tobytes())
    h.update(repr((s.walls, s.measure_line, s.exit_line, s.fps, s.duration, s.width_m)).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_setups_unchanged(name):
    from comparison.records.replay import experiment_setup

    assert _fingerprint(experiment_setup(name)) == SHIPPED[name]


# ---------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------

def _petrack(pos, path, fps=10.0):
    path.write_text(f"# framerate: {fps:g}\n# id frame x/m y/m z/m\n" + "".join(
        f"{i} {f} {x:.5f} {y:.5f} 1.7\n" for i, f, x, y in pos[["particle", "frame", "x", "y"]].itertuples(index=False)))


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """One record replayed twice with the same seed (the reproducibility check) and once with another."""
    d = tmp_path_factory.mktemp("replay")
    _petrack(_walks(frame0=100), d / "walks.txt")
    (d / "room.wkt").write_text(ROOM_WKT)
    outs = {}
    for key, seed in (("a", 5), ("b", 5), ("c", 6)):
        argv = ["replay", str(d / "walks.txt"), "--exit-line=-0.5,0,0.5,0", "--walkable-area", str(d / "room.wkt"),
                "--out", str(d / key), "--seed", str(seed), "--quiet"]
        assert main(argv) == 0
        outs[key] = d / key
    return d, outs


def test_replay_writes_the_set(replayed, capsys):
    from comparison.pipeline.store import read_manifest, read_run
    from comparison.records.replay import record_metrics

    d, outs = replayed
    out = outs["a"]
    assert sorted(p.name for p in out.iterdir()) == sorted([".egress-output.json", "run.json", "events.parquet",
                                                           "measured_events.parquet", "replay.png"])
    assert read_manifest(out)["command"] == "replay"
    record, tables = read_run(out)
    s = record["summary"]
    shipped_keys = {f"replay_{k}" for k in record_metrics([1.0] * 6, [1.0] * 6, n_people=6)}
    assert shipped_keys <= set(s) and {"max_overlap_pair_m", "max_force_N"} <= set(s)
    assert s["replay_people"] == 30 and s["replay_n_exp"] == 30 and s["replay"] == "trajectories:walks.txt"
    ev = tables["events"]
    assert list(ev.columns) == ["run", "particle", "frame", "t"]
    assert set(ev["particle"]) <= set(range(1, 31)) and ev["particle"].is_unique
    assert (ev["frame"] >= 100).all() and np.allclose(ev["t"], ev["frame"] / 10.0, rtol=0, atol=1e-12)
    assert len(ev) == s["replay_n_sim"]
    me = tables["measured_events"]
    pos = _walks(frame0=100)
    exp = pos[pos.y > 0].groupby("particle")["t"].min()
    np.testing.assert_allclose(me.set_index("particle")["t"].sort_index(), exp.sort_index(), atol=1e-9)
    assert record["config"]["record"]["exit_line"] == [-0.5, 0.0, 0.5, 0.0]
    assert record["config"]["record"]["walkable_area_from"] == str(d / "room.wkt")


def test_same_seed_same_passages(replayed):
    from comparison.pipeline.store import read_run

    _, outs = replayed
    a, b, c = (read_run(outs[k])[1]["events"] for k in "abc")
    pd.testing.assert_frame_equal(a, b)
    assert not a.equals(c)


def _bad_inputs(tmp):
    pos = _walks()
    _petrack(pos, tmp / "walks.txt")
    (tmp / "walks.csv").write_text("id,frame,x,y\n" + "".join(
        f"{i},{f},{x},{y}\n" for i, f, x, y in pos[["particle", "frame", "x", "y"]].itertuples(index=False)))
    back = pd.DataFrame({"particle": 99, "frame": np.arange(30), "x": 0.0, "y": np.linspace(1.5, -1.5, 30)})
    _petrack(pd.concat([pos, back], ignore_index=True), tmp / "counter.txt")
    (tmp / "room.wkt").write_text(ROOM_WKT)
    holes = shapely.Polygon(shapely.from_wkt(ROOM_WKT).exterior.coords,
                            [[(-1.9, -5.9), (1.9, -5.9), (1.9, -0.5), (-1.9, -0.5)]])
    (tmp / "pillar.wkt").write_text(shapely.to_wkt(holes))
    line = "--exit-line=-0.5,0,0.5,0"
    area = ["--walkable-area", str(tmp / "room.wkt")]
    return {
        "no walkable area": ([str(tmp / "walks.txt"), line], "--walkable-area: required"),
        "exit line outside the area": ([str(tmp / "walks.txt"), "--exit-line=-0.5,1,0.5,1", "--walkable-area",
                                        "POLYGON ((-2 -6, 2 -6, 2 0, -2 0, -2 -6))"],
                                       "outside the walkable area"),
        "entries inside an obstacle": ([str(tmp / "walks.txt"), line, "--walkable-area", str(tmp / "pillar.wkt")],
                                       r"first seen outside it \(in a wall, an obstacle"),
        "area missing the people": ([str(tmp / "walks.txt"), line, "--walkable-area",
                                     "POLYGON ((10 -6, 14 -6, 14 0, 10 0, 10 -6))"], "does not overlap|outside"),
        "not WKT": ([str(tmp / "walks.txt"), line, "--walkable-area", "POLYGON ((0 0, 1"], "not a WKT geometry"),
        "counterflow": ([str(tmp / "counter.txt"), line, *area], "against the direction of passage"),
        "csv without unit": ([str(tmp / "walks.csv"), line, *area, "--fps", "10"], "--unit"),
        "replayed key": ([str(tmp / "walks.txt"), line, *area, "--set", "crowd.n_pedestrians=5"],
                         "crowd.n_pedestrians: egress replay does not take it"),
        "engine key": ([str(tmp / "walks.txt"), line, *area, "--set", "crowd.engine='jupedsim-sfm'"], "use --engine"),
        "bad value": ([str(tmp / "walks.txt"), line, *area, "--set", "forces.tau=-1"], "forces.tau"),
        "nobody crosses": ([str(tmp / "walks.txt"), "--exit-line", "0,-0.5,0,-0.1", *area], "nobody"),
    }


BAD = ["no walkable area", "exit line outside the area", "entries inside an obstacle", "area missing the people",
       "not WKT", "counterflow", "csv without unit", "replayed key", "engine key", "bad value", "nobody crosses"]


@pytest.mark.parametrize("case", BAD)
def test_bad_input_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    argv, match = _bad_inputs(tmp_path)[case]
    assert main(["replay", *argv, "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("egress: error: ") and "\n" not in err and "Traceback" not in err, err
    assert re.search(match, err), err
    assert not (tmp_path / "out").exists()


def test_ctrl_c_exit_130_nothing_written(tmp_path, monkeypatch, capsys):
    from comparison.models import social_force as sf_model

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sf_model, "run", interrupted)
    _petrack(_walks(), tmp_path / "w.txt")
    argv = ["replay", str(tmp_path / "w.txt"), "--exit-line=-0.5,0,0.5,0", "--walkable-area", ROOM_WKT,
            "--out", str(tmp_path / "out"), "--quiet"]
    assert main(argv) == 130
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# a room the crowd was never fitted to: PedPy's Vadere demo
# ---------------------------------------------------------------------------------------------

def test_vadere_demo_replayed_in_its_own_scenario(tmp_path, capsys):
    """PedPy's Vadere bottleneck (20 people, a 1 m gap; tests/data/pedpy_demo): its scenario
    beside the trajectories is the room; everybody the record passes passes in the replay, on
    the record's clock (Vadere's first event at 0.4 s)."""
    from comparison.pipeline.store import read_run

    traj = DEMO / "vadere_bottleneck" / "postvis.traj"
    assert main(["replay", str(traj), "--fps", "10", "--exit-line", "3.5,3,4.5,3", "--out", str(tmp_path / "v"),
                 "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    record, tables = read_run(tmp_path / "v")
    s = record["summary"]
    assert s["replay_people"] == 20 and s["replay_n_exp"] == 20 and s["replay_n_sim"] == 20
    assert record["config"]["record"]["walkable_area_from"].endswith("bottleneck.scenario (the Vadere geometry "
                                                                   "beside the trajectories)")
    assert s["replay_t0_s"] == pytest.approx(0.4) and tables["events"]["t"].min() > 0.4
    assert s["wall_crossings"] == 0 and printed["people"] == 20


@pytest.mark.parametrize("engine", ["jupedsim-sfm", "jupedsim-cfsm"])
def test_jupedsim_engines_replay_the_same_record(engine, tmp_path, capsys):
    """--engine runs a JuPedSim model at its defaults on the same room, entries and line."""
    pytest.importorskip("jupedsim")
    from comparison.pipeline.store import read_run

    _petrack(_walks(n=12), tmp_path / "w.txt")
    assert main(["replay", str(tmp_path / "w.txt"), "--exit-line=-0.5,0,0.5,0", "--walkable-area", ROOM_WKT,
                 "--out", str(tmp_path / "o"), "--engine", engine, "--quiet", "--seed", "3"]) == 0
    record, tables = read_run(tmp_path / "o")
    s = record["summary"]
    assert s["engine"] == engine and record["config"]["crowd"]["engine"] == engine
    assert s["replay_n_exp"] == 12 and 0 < s["replay_n_sim"] <= 12 and len(tables["events"]) == s["replay_n_sim"]
