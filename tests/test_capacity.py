"""The crowd's capacity (issue 18): record measures, bodies from the data, replay scenes."""
from __future__ import annotations

import numpy as np
import pytest

from comparison.records import replay as rp
from comparison.commands import main as cli
from comparison.runs.runner import load_scene
from comparison.pipeline.scene import SceneError
from comparison.pipeline.store import read_run


def test_capacity_of_a_steady_record_is_its_rate():
    assert rp.capacity(np.arange(200) * 0.25) == pytest.approx(4.0)
    # a slow start and a slow tail do not enter the 20-80 % window
    t = np.r_[np.arange(15) * 2.0, 30 + np.arange(70) * 0.5, 66 + np.arange(15) * 3.0]
    assert rp.capacity(t) == pytest.approx(2.0)
    assert np.isnan(rp.capacity([1.0, 2.0]))


def test_nt_distance_counts_person_seconds_over_the_record():
    e = np.arange(1.0, 11.0)
    assert rp.nt_distance(e, e) == 0.0
    # one person late by 5 s out of a 10 s record: 5 s of a difference of one, over 10 s
    s = e.copy()
    s[4] += 5.0
    assert rp.nt_distance(s, e, dt=0.001) == pytest.approx(5.0 / 10.0, abs=2e-3)
    # nobody passes: the mean of N_exp(t)
    assert rp.nt_distance([], e, dt=0.001) == pytest.approx(np.mean(np.searchsorted(e, np.arange(0, 10.001, 0.001),
                                                                                    side="right")), rel=1e-6)


def test_record_metrics_of_the_measured_record_against_itself():
    m = rp.record_metrics(np.arange(50.0), np.arange(50.0), n_people=50)
    assert m["cap_err"] == 0.0 and m["nt_mad"] == 0.0 and m["nt_rel"] == 0.0


def test_bodies_from_the_data_pass_the_door_and_are_ordered():
    from comparison.studies.capacity import body_diameters

    lo, hi = body_diameters("wuppertal2018_040_c_56_h-")
    # the 5 % / 25 % nearest-neighbour distances near the line (measured 0.243 / 0.293 m)
    assert 0.15 < lo < hi < 0.5
    assert (lo, hi) == pytest.approx((0.243, 0.293), abs=0.002)


def test_replay_scene_refuses_an_unknown_experiment():
    with pytest.raises(SceneError, match="crowd.replay"):
        load_scene("evacuation", ["crowd.replay='nowhere'"])


def test_replay_scene_writes_the_passages_of_the_data_line(tmp_path):
    out = tmp_path / "w"
    assert cli.main(["run", "wuppertal_040", "--out", str(out), "--quiet", "--seed", "3"]) == 0
    rec, tables = read_run(out)
    s = rec["summary"]
    setup = rp.experiment_setup("wuppertal2018_040_c_56_h-")
    assert s["replay"] == "wuppertal_040"
    assert s["replay_capacity_exp"] == pytest.approx(rp.capacity(setup.exp_times))
    ev = tables["events"]
    assert list(ev.columns) == ["run", "particle", "t"] and ev["t"].is_monotonic_increasing
    # the recording's 75 all passed; the replay loses those who never cross the line (an independent count)
    assert s["replay_n_sim"] == len(ev) == ev["particle"].nunique()
    assert s["replay_n_missing"] == 75 - len(set(ev["particle"]) & set(range(75)))


@pytest.mark.parametrize("key, value", [("crowd.n_pedestrians", "5"), ("crowd.door_width", "0.8"),
                                        ("crowd.room_width", "20"), ("crowd.room_depth", "20"),
                                        ("crowd.corridor_length", "2"), ("crowd.diameter_min", "0.3"),
                                        ("crowd.duration", "30"), ("geometry.geometry_xml", "'x.xml'"),
                                        ("output.sample_dt", "0.5"), ("crowd.bodies", "'uniform'")])
def test_replay_scenes_refuse_every_key_they_replace(tmp_path, capsys, key, value):
    # issue 27: `egress run ao_300 --set crowd.n_pedestrians=5` simulated 348 people and recorded 5
    out = tmp_path / "r"
    assert cli.main(["run", "ao_300", "--out", str(out), "--quiet", "--set", f"{key}={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"egress: error: {key}: a replay scene")
    assert not out.exists()


def test_a_replay_reports_its_lost_people_and_physical_bounds(tmp_path):
    out = tmp_path / "w"
    assert cli.main(["run", "wuppertal_040", "--out", str(out), "--quiet", "--seed", "101"]) == 0
    s = read_run(out)[0]["summary"]
    for k in ("replay_n_missing", "max_overlap_pair_m", "max_force_N", "max_contact_load_N", "time_above_1kN_s",
              "person_time_above_1kN_s"):
        assert k in s
    # issue 27: seed 101 started with a 0.155 m overlap and 20.4 kN; the separated start keeps a normal
    # replay inside the physical bounds (measured 0.022 m, 3.1 kN)
    assert s["max_overlap_pair_m"] <= 0.05 and s["max_force_N"] <= 5000.0
    assert s["time_above_1kN_s"] <= s["t_end_s"] and s["person_time_above_1kN_s"] >= s["time_above_1kN_s"]


def test_the_geodesic_route_frees_the_people_stuck_at_the_jambs():
    # issue 27: with the issue-18 crowd (nearest-neighbour bodies, the stored issue-18 set) aiming at the
    # exit line, seed 101 left 4 of 75 standing at the jamb corners and the front wall; the same
    # crowd walking along the geodesic passes whole
    from comparison.studies._evacuation_core import _one_run

    old = {"A": 826.0, "B": 0.1842, "A_wall": 262.6, "B_wall": 0.01401, "desired_speed": 1.456, "tau": 0.3926,
           "kappa": 103200.0, "lambda_aniso": 0.3219, "diameter_min": 0.225, "diameter_max": 0.277}
    setup = rp.experiment_setup("wuppertal2018_040_c_56_h-")
    n = {}
    for geodesic in (False, True):
        kw = rp.experiment_task(setup, seed=101, params=old)
        kw["effects"] = ["repulsion", "body_force", "friction", "walls", "anisotropy"] + (["geodesic"] if geodesic else [])
        r = _one_run(kw)
        n[geodesic] = rp.passages(r["trajectories"], setup)["particle"].nunique()
    assert n[False] == 71 and n[True] == 75
