"""Outside records (issue 23, goal 2): a corridor with an exit, a bottleneck record that starts with a
walk-up, a JuPedSim SQLite file and a partially drained grain record are compared on the right window
(from the first passage to the last) with the record's own inflow (arrivals through the outermost cell),
an evacuation time only where the record drains; no "Calibrated" headline beside an unidentified law.
Bad input (a window without a passage, an inflow that cannot be measured, units whose model step exceeds
the sampling interval) is refused by name: one line, exit 2, nothing written (through the CLI)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import transfer as tf
from comparison.calibrate.cells import check_step, from_positions_record
from comparison.commands.main import main

pytest.importorskip("pedpy")

FAST = ["--members", "3", "--bootstrap", "0", "--no-sensitivity", "--quiet"]
DEMO = Path(__file__).resolve().parent / "data" / "pedpy_demo"


def _petrack(df: pd.DataFrame, fps: float) -> str:
    return f"# framerate: {fps:g}\n# id frame x/m y/m\n" + "".join(
        f"{i} {f} {x:.5f} {y:.5f}\n" for i, f, x, y in df[["id", "frame", "x", "y"]].itertuples(index=False))


def corridor(tmp_path: Path, *, duration=60.0, every=0.9, fps=10.0, seed=1) -> tuple[Path, Path]:
    """A 2 m wide corridor (x in [-1, 1]) from y = -14 to y = 2, people entering at y = -14 every ``every`` s
    until the end and walking in +y at 1.1-1.4 m/s through the exit line y = 0: at the start one person is
    in the corridor, none near the exit, and it never drains. Returns (trajectory file, walkable area)."""
    rng = np.random.default_rng(seed)
    rows = []
    n = int(duration / every)
    for i in range(n):
        t0 = i * every
        v = rng.uniform(1.1, 1.4)
        x = rng.uniform(-0.6, 0.6)
        f = np.arange(math.ceil(t0 * fps), int(duration * fps) + 1)
        y = -14.0 + v * (f / fps - t0)
        keep = y <= 2.0
        rows.append(pd.DataFrame({"id": i + 1, "frame": f[keep], "x": x + 0.05 * np.sin(f[keep] / 7.0 + i),
                                  "y": y[keep]}))
    df = pd.concat(rows, ignore_index=True).sort_values(["id", "frame"])
    path = tmp_path / "corridor.txt"
    path.write_text(_petrack(df, fps))
    area = tmp_path / "corridor.wkt"
    area.write_text("POLYGON ((-1 -14.5, 1 -14.5, 1 2.5, -1 2.5, -1 -14.5))")
    return path, area


def _cells_record(path, line, **kw):
    from comparison.records.record import from_file

    rec = from_file(path, line, **kw)
    return rec, from_positions_record(rec, name=Path(path).name)


def _window_checks(cr):
    """The window starts at the last sample before the first passage and holds every passage after it;
    the first interval of the observed series has a passage; the model is fed the record's arrivals."""
    ts = np.unique(cr.shells["t"].to_numpy(float))
    first = float(np.min(cr.passages[cr.passages > ts[0]]))
    assert cr.window[0] < first <= cr.window[0] + cr.dt * 1.0001
    obs = cr.observed()
    assert obs[0] >= 1 and obs.sum() == np.sum((cr.passages > cr.window[0]) & (cr.passages <= cr.window[1]))
    x0, arr, neg = cr.boundary()
    # conservation over the window: start content + arrivals - passages = end content (+ upstream leavers)
    sh = cr.shells[(cr.shells["t"] >= cr.window[0] - 1e-9) & (cr.shells["t"] <= cr.window[1] + 1e-9)]
    tot = sh[sh["shell"] < cr.n_cells].groupby("t")["n"].sum().sort_index().to_numpy(float)
    assert tot[0] == x0.sum()
    assert x0.sum() + arr.sum() - obs.sum() >= tot[-1] - 1e-9
    return obs, arr


def test_corridor_is_fed_by_its_arrivals_not_drained_from_its_first_frame(tmp_path):
    """The PedPy corridor case (issue 23: 1 person inside the shells at the start): the model gets the
    record's arrivals, so its mean outflow follows the record's (the old comparison drained the first
    frame's occupants with no inflow: about -100 %); the corridor never drains, so no evacuation time."""
    path, area = corridor(tmp_path)
    rec, cr = _cells_record(path, ((-1.0, 0.0), (1.0, 0.0)), walkable_area=area)
    assert not cr.drains
    obs, arr = _window_checks(cr)
    x0, _, _ = cr.boundary()
    # the corridor holds a queue of walkers at the first passage, but most passages arrive later
    assert x0.sum() < 0.4 * obs.sum() and arr.sum() >= obs.sum() - x0.sum()
    rp = tf.record_prediction([cr], members=6, seed=1, n_resamples=99)
    t = rp.prediction.table.set_index("quantity")
    assert "evacuation time (steps)" not in t.index
    assert abs(t.loc["mean outflow per step", "effect"]) < 0.15, t.loc["mean outflow per step"].to_dict()
    per_s = t.loc["mean outflow per s"]
    assert per_s["discrete"] == pytest.approx(obs.mean() / cr.dt)
    # the old comparison: the first frame's occupants drained with no inflow pass (almost) nobody
    from comparison.calibrate.cells import occupancy_at

    first = occupancy_at(cr.shells, float(cr.shells["t"].min()), n_cells=cr.n_cells)
    assert first.sum() <= 1
    runs, _ = tf.simulate(cr.cells(), rp.fit.p, lam=float(rp.fit.parameters["lam"]), steps=obs.size, members=2,
                          seed=0, initial_occupancy=first)
    assert np.mean([r.outflow.sum() for r in runs]) <= 1


def test_bottleneck_with_a_walk_up_is_compared_from_the_first_passage():
    """PedPy's Vadere demo (tests/data/pedpy_demo): 20 people walk 2-6 m to a 1 m gap; the window starts
    at the first passage, so the walk-up's empty intervals are not counted as stopped outflow, and the
    record drains, so its evacuation time is compared (the model run on past the window)."""
    rec, cr = _cells_record(DEMO / "vadere_bottleneck" / "postvis.traj", ((3.5, 3.0), (4.5, 3.0)), fps=10.0)
    ts = np.unique(cr.shells["t"].to_numpy(float))
    walk_up = int(np.sum(ts < cr.passages.min() - cr.dt))
    assert walk_up >= 3  # intervals before anybody reaches the gap: outside the window
    obs, _ = _window_checks(cr)
    assert cr.drains
    rp = tf.record_prediction([cr], members=8, seed=2, n_resamples=99)
    t = rp.prediction.table.set_index("quantity")
    ev = t.loc["evacuation time (steps)"]
    assert ev["discrete"] <= obs.size and math.isfinite(ev["model"])
    # 8 model runs cannot reach p < 0.05 in the rank test: never 'differs', whatever the times
    assert ev["verdict"] == "inconclusive"
    # the stopped fraction is over the window only: far below the record's share of empty intervals
    assert t.loc["stopped fraction", "discrete"] == pytest.approx(float(np.mean(obs == 0)))


def test_calibrated_headline_names_an_unidentified_law_beside_it(tmp_path, capsys):
    """The walk-up record through `egress calibrate --trajectories`: whatever the headline says of the
    chosen specification, the measured-units law printed below it is named as not a calibration when
    it is not (report.md, calibration.json and stdout share the sentence)."""
    out = tmp_path / "v"
    assert main(["calibrate", "--trajectories", str(DEMO / "vadere_bottleneck" / "postvis.traj"), "--fps", "10",
                 "--exit-line", "3.5,3,4.5,3", "--out", str(out), *FAST]) == 0
    printed = json.loads(capsys.readouterr().out)
    j = json.loads((out / "calibration.json").read_text())
    report = (out / "report.md").read_text()
    assert_no_calibrated_beside_an_unidentified_law(printed, j, report)
    # this record's measured-units law (the paper's) is not identified while the chosen specification is:
    # the case the headline must name (the check above was vacuous when it read a key the json lacks)
    assert printed["calibrated"] and not j["laws"][j["law"]]["all_identified"]
    rows = {r["quantity"]: r for r in j["record_prediction"]["comparison"]}
    assert "evacuation time (steps)" in rows and "mean outflow per s" in rows


def assert_no_calibrated_beside_an_unidentified_law(printed: dict, j: dict, report: str) -> None:
    """stdout, calibration.json and report.md of one `egress calibrate`: the same status sentence; when it
    says "Calibrated" while the measured-units law printed below it (``j["law"]``) has a parameter not
    identified, the sentence names that law as not a calibration, and so does that law's own line in
    report.md; "Calibrated" starts no other line of report.md."""
    status = printed["status"]
    assert j["calibration_status"] == status and j["calibrated"] == printed["calibrated"]
    assert report.splitlines()[2] == status
    assert printed["calibrated"] == status.startswith("Calibrated")
    if not printed["calibrated"]:
        assert status.startswith("**Not a calibration")
    law = j["law"]
    law_ok = bool(j["laws"][law]["all_identified"]) and all(p["identified"] for p in j["parameters"].values())
    own = [ln for ln in report.splitlines() if ln.startswith(f"The measured-units law ({law},")]
    assert len(own) == 1, own
    if not law_ok:
        assert "**Not a calibration" in own[0], own[0]
        if printed["calibrated"]:
            assert f"The {law} law at the measured units, reported below for comparison, is not a calibration" in status
    assert [i for i, ln in enumerate(report.splitlines()) if ln.startswith("Calibrated")] in ([], [2])


def _jupedsim_room(path: Path, *, n: int = 16, seed: int = 1) -> Path:
    """A 5 m x 5 m room with a 1 m door at x = 5 (y in [2, 3]) into a 2 m corridor; n agents of the
    collision-free speed model walk out; trajectories at 25 fps into ``path`` (as tests/test_own_data.py)."""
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
                                                                 desired_speed=1.2, radius=0.2))
    while sim.agent_count() > 0 and sim.elapsed_time() < 60:
        sim.iterate()
    return path


def test_jupedsim_sqlite_drains_and_is_compared_on_its_window(tmp_path):
    db = _jupedsim_room(tmp_path / "room.sqlite")
    rec, cr = _cells_record(db, ((5.0, 2.0), (5.0, 3.0)))
    assert rec.provenance["format"] == "jupedsim"
    obs, _ = _window_checks(cr)
    assert obs.sum() == 16 and cr.drains
    rp = tf.record_prediction([cr], members=4, seed=3, n_resamples=99)
    t = rp.prediction.table.set_index("quantity")
    assert "evacuation time (steps)" in t.index and t.loc["mean outflow per step", "n_discrete"] >= 1


def test_partially_drained_grain_record_gets_no_evacuation_time():
    """A silo without re-injection stopped while most grains are still inside (issue 23: 300 of 500):
    it does not drain, so no evacuation time is compared; the window ends at its last passage."""
    from comparison.calibrate.cells import from_hopper
    from comparison.calibrate.pipeline import hopper_record_run

    run = hopper_record_run(dict(orifice_width=5.0, duration=12.0, transient=2.0, seed=4, n_particles=300,
                                 width=16.0, effects=("polydispersity", "restitution"), dt_s=0.5, check_every=2))
    cr = from_hopper(run, name="draining silo", group="D=5")
    ts = np.unique(cr.shells["t"].to_numpy(float))
    inside = cr.shells[cr.shells["t"] == ts[-1]]["n"].sum()
    assert len(run["events"]) < 0.6 * 300 and inside > 0.3 * 300
    assert not cr.drains
    obs, _ = _window_checks(cr)
    assert cr.window[1] <= ts[-1] and obs[-1] >= 0
    fit = tf.fit_pooled([cr], law="free", free_units=("lam",), profile=False)
    pr = tf.predict(cr, fit, members=2, seed=0, n_resamples=49)
    assert "evacuation time (steps)" not in set(pr.table["quantity"])


# ---------------------------------------------------------------------------------------------
# evacuation time: not censored at the observed time; the rank test
# ---------------------------------------------------------------------------------------------

def test_evacuation_steps_and_rank_verdict():
    c = np.array([9, 7, 5, 3, 2, 2, 1, 0, 0], float)
    assert tf.evacuation_steps(c, level=0.0) == 8.0
    assert tf.evacuation_steps(c, level=2.0, after=2) == 5.0
    assert tf.evacuation_steps(c[:6], level=0.0) == math.inf
    assert tf.evacuation_verdict(10.0, np.arange(3.0))[1] == "inconclusive"  # 3 runs cannot reject
    assert tf.evacuation_verdict(100.0, np.arange(60.0))[1] == "differs"
    assert tf.evacuation_verdict(30.0, np.arange(60.0))[1] == "consistent"
    assert tf.evacuation_verdict(100.0, np.full(60, math.inf))[1] == "differs"  # no run done by then
    assert tf.evacuation_verdict(math.nan, np.arange(60.0))[1] == "inconclusive"


# ---------------------------------------------------------------------------------------------
# bad input: one line naming it, exit 2, nothing written
# ---------------------------------------------------------------------------------------------

def test_model_step_beyond_the_sampling_interval_is_refused_by_name():
    check_step("r", dt=0.4, dr=1.0, v_exit=2.6)  # dr / v_exit = 0.385 <= dt
    check_step("r", dt=0.4, dr=1.0, v_exit=2.35)  # 0.426: within the 10 % tolerance
    with pytest.raises(ValueError, match=r"^units: r: the model's step dr / v_exit = .* exceeds the sampling interval"):
        check_step("r", dt=0.25, dr=1.0, v_exit=2.5)


def test_hopper_record_sampled_faster_than_its_model_step_is_refused():
    from comparison.calibrate.cells import from_hopper
    from comparison.calibrate.pipeline import hopper_record_run

    run = hopper_record_run(dict(orifice_width=5.0, duration=10.0, transient=2.0, seed=5, n_particles=200,
                                 width=14.0, dt_s=0.1, check_every=2))
    with pytest.raises(ValueError, match=r"^units: fast: the model's step"):
        from_hopper(run, name="fast", group="D=5")


HOPPER_SMALL = ["--set", "hopper.n_particles=300", "--set", "hopper.width=16", "--set", "hopper.duration=14"]


@pytest.mark.parametrize("before", ["none", "previous set"])
def test_hopper_scene_sampled_faster_than_its_model_step_one_line_exit_2_nothing_written(before, tmp_path, capsys):
    """`egress calibrate hopper --sampling-dt scene`: the scene's dt_s = 0.25 is shorter than the model's step
    dr / v_exit (~0.4) the run measures, which is known only after the run. One line naming the units,
    exit 2, and --out as it was: no calibration set, and not the refused configuration's cached runs
    either (before: DIR/sweep/ with the run stayed behind); a previous set in --out is left untouched."""
    from comparison.pipeline.store import write_set

    out = tmp_path / "out"
    snapshot = {}
    if before == "previous set":
        write_set(out, {"calibration.json": lambda p: p.write_text('{"old": 1}'),
                        "report.md": lambda p: p.write_text("# old\n")}, command="calibrate")
        (out / "sweep" / "runs" / "k0").mkdir(parents=True)
        (out / "sweep" / "runs" / "k0" / "run.json").write_text("{}")
        (out / "sweep" / "sweep.parquet").write_bytes(b"old index")
        snapshot = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    rc = main(["calibrate", "hopper", "--sampling-dt", "scene", "--out", str(out), "--members", "2", "--bootstrap",
               "0", "--quiet", *HOPPER_SMALL])
    err = [e for e in capsys.readouterr().err.strip().splitlines() if not e.startswith("WARNING")]
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0], err
    assert err[0].startswith("egress: error: units: hopper:D=6 run 0: the model's step dr / v_exit") and \
        "exceeds the sampling interval dt = 0.25" in err[0], err
    if before == "none":
        assert not out.exists(), sorted(str(p) for p in out.rglob("*"))
    else:
        assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot
        assert sorted(p.relative_to(out) for p in out.rglob("*") if p.is_dir()) == \
            [Path("sweep"), Path("sweep/runs"), Path("sweep/runs/k0")]


def _block(tmp_path, *, frames: int, t_cross: float, fps=10.0, rows=6, spacing=0.5, v=1.0):
    """A block of walkers (3 abreast, ``rows`` rows ``spacing`` m apart) moving in +y at ``v`` m/s; the
    front row crosses the exit line y = 0 at ``t_cross``, the rows behind it later than the record's end."""
    f = np.arange(frames)
    out = []
    for k in range(rows):
        for j, x in enumerate((-0.5, 0.0, 0.5)):
            out.append(pd.DataFrame({"id": 3 * k + j + 1, "frame": f, "x": x + 0.01 * k,
                                     "y": v * (f / fps - t_cross) - spacing * k}))
    path = tmp_path / "block.txt"
    path.write_text(_petrack(pd.concat(out, ignore_index=True), fps))
    return path


def test_the_unbounded_shells_warning_comes_once_the_record_passed_its_checks(tmp_path, capsys):
    """A record without a walkable area that passes the checks on its own cells gets the warning about
    shells beyond the walls (here before the fit refuses rows in which everybody moves: a block walking
    freely is no calibration data); a refused record gets its one line only (above)."""
    path = _block(tmp_path, frames=90, t_cross=1.0, rows=12)
    rc = main(["calibrate", "--trajectories", str(path), "--exit-line=-1,0,1,0", "--out", str(tmp_path / "o"), *FAST])
    err = [e for e in capsys.readouterr().err.strip().splitlines() if not e.startswith("WARNING")]
    assert rc == 2 and len(err) == 2, err
    assert err[0].startswith("egress: warning: no --walkable-area given") and "every particle moved" in err[1], err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case, match", [("short", "inflow: "), ("at the start", "window: ")])
def test_bad_records_one_line_exit_2_nothing_written(case, match, tmp_path, capsys):
    """An inflow that cannot be measured (the record spans fewer than 3 sampling intervals of dr / v_exit)
    and a window without a passage (the passages come after the last sample) are named before any fit;
    exit 2; no output."""
    if case == "short":  # 1 s of record, dr / v_exit = 0.5 s: two samples
        path = _block(tmp_path, frames=10, t_cross=0.25)
    else:  # the front row crosses after the last sample (2.5 s) of a 2.9 s record
        path = _block(tmp_path, frames=30, t_cross=2.65)
    out = tmp_path / "out"
    rc = main(["calibrate", "--trajectories", str(path), "--exit-line=-1,0,1,0", "--out", str(out), *FAST])
    err = capsys.readouterr().err.strip().splitlines()
    # only libraries' log lines are left out: egress's own warning about the unbounded shells (this file has
    # no walkable area) waits until the record has passed its checks (it used to come first, a second line)
    err = [e for e in err if not e.startswith("WARNING")]
    assert rc == 2 and len(err) == 1 and match in err[0] and "Traceback" not in err[0], err
    assert not out.exists()
