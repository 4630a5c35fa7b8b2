"""Crowd side of the calibration: quasi-stationary profiles against rho_+-(r, Q), and
``egress calibrate`` on a crowd scene with several replicates (pooled fit, bootstrap over rooms)."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate.crossval import quasi_stationary_profiles, quasi_stationary_window
from continuum.analytic import rho_stationary


def test_quasi_stationary_window_flow():
    t = np.arange(0.0, 100.0, 0.5)  # 2 exits per second
    ta, tb, Q = quasi_stationary_window(t)
    assert Q == pytest.approx(2.0)
    assert ta == pytest.approx(0.2 * 99.5, abs=0.5) and tb == pytest.approx(0.8 * 99.5, abs=0.5)
    with pytest.raises(ValueError, match="at least 5"):
        quasi_stationary_window(t[:3])


def _fake(branch, *, Q=1.5, v0=1.3, rho_max=2.5, dr=0.6, r0=0.5, n_shells=10):
    """A record sitting exactly on one branch rho_+-(r_mid, Q) (its exits at rate Q) and a shell
    model 'run' whose occupancy sits on the same branch at its own Q (shell units: capacity 1/dr^2)."""
    from continuum import shell_model as sm

    r_in = r0 + dr * np.arange(n_shells)
    r_mid = r_in + dr / 2
    area = np.pi * r_mid * dr
    rho = rho_stationary(r_mid, Q, branch, v0=v0, rho_max=rho_max)
    times = np.arange(0.0, 40.0, 0.5)
    rows = [{"t": t, "shell": k + 1, "r": r_in[k], "n": rho[k] * area[k], "area": area[k]}
            for t in times for k in range(n_shells)]
    exits = np.arange(0.0, 40.0, 1.0 / Q)
    dt = dr / v0
    geo = sm.shell_geometry(r0 / dr, n_shells)
    g_area = geo["area"].to_numpy()
    occ_rho = np.concatenate(([0.5], rho / rho_max))
    steps = 200
    run = SimpleNamespace(outflow=np.full(steps, Q * dt), occupancy=np.tile(occ_rho * g_area, (steps, 1)),
                          geometry=geo)
    return pd.DataFrame(rows), exits, [run], dict(dr=dr, dt=dt, rho_max=rho_max, v0=v0)


@pytest.mark.parametrize("branch", ["jammed", "free"])
def test_profiles_on_a_branch_match_it(branch):
    shells, exits, runs, u = _fake(branch)
    prof, info = quasi_stationary_profiles(shells, exits, runs, **u)
    assert info["Q_discrete"] == pytest.approx(1.5, rel=0.02)
    assert info["Q_model"] == pytest.approx(1.5, rel=1e-9)
    on, off = ("rho_plus", "rho_minus") if branch == "jammed" else ("rho_minus", "rho_plus")
    # exits at exactly Q in the window: the record's branch is evaluated at Q within 2 %
    assert info[f"mad_discrete_{on}"] < 0.01
    assert info[f"mad_discrete_{off}"] > 0.3
    assert info["mad_model_" + on] < 0.01
    assert info["mad_discrete_model"] < 0.01
    assert info["jam_shells_discrete"] == (10 if branch == "jammed" else 0)


@pytest.fixture(scope="module")
def three_rooms(tmp_path_factory):
    from comparison.calibrate.scenes import calibrate_scene

    out = tmp_path_factory.mktemp("cal3")
    cal = calibrate_scene("evacuation", out, replicates=3, workers=1, scheduler=None, seed=5,
                          overrides=["crowd.n_pedestrians=40", "crowd.room_width=6", "crowd.room_depth=6",
                                     "crowd.desired_speed=1.5", "crowd.duration=120"],
                          members=3, n_bootstrap=30)
    return out, cal


def test_crowd_replicates_pool_rows_and_bootstrap_rooms(three_rooms):
    out, cal = three_rooms
    tr = cal.transitions
    assert sorted(tr["run"].unique()) == [0, 1, 2]
    assert cal.extra["replicates"] == 3
    assert cal.extra["transitions"] == sum(cal.extra["transitions_per_room"]) == len(tr)
    assert min(cal.extra["transitions_per_room"]) > 0
    assert cal.fit.bootstrap["cluster"] == "run" and cal.fit.bootstrap["n_clusters"] == 3
    # one fit over every room: it sees all rows (less the exit half-disc / n = 0 rows it drops)
    assert cal.fit.n_obs == int(((tr["shell"] >= 1) & (tr["n"] >= 1)).sum())
    assert cal.extra["passages"] == 120  # 3 rooms x 40 people, all out
    q = cal.comparison.table.set_index("quantity")
    assert q.loc["evacuation time (steps)", "n_discrete"] == 3
    # every room's exits are in the outflow comparison
    assert q.loc["mean outflow per step", "discrete"] > 0
    assert (out / "sweep").exists()


def test_crowd_replicates_cli_writes_outputs(tmp_path, capsys):
    from comparison.commands.main import main

    out = tmp_path / "cal"
    rc = main(["calibrate", "evacuation", "--out", str(out), "--replicates", "2", "--members", "2", "--bootstrap",
               "0", "--quiet", "--set", "crowd.n_pedestrians=25", "--set", "crowd.room_width=5", "--set",
               "crowd.room_depth=5", "--set", "crowd.desired_speed=1.5", "--set", "crowd.duration=90"])
    assert rc == 0, capsys.readouterr().err
    j = json.loads((out / "calibration.json").read_text())
    assert j["extra"]["replicates"] == 2 and j["shell_model"]["rooms"] == 2
    assert (out / "report.md").exists()


def test_crowd_door_of_the_default_room_matches_its_geometry():
    from comparison.records.record import crowd_geometry
    from discrete.geometry import default_room

    geo = crowd_geometry({"crowd": {"room_width": 20.0, "room_depth": 12.0, "door_width": 1.0}})
    c, inward, r0 = geo.center, geo.inward, geo.r0
    g = default_room(width=20.0, depth=12.0, door_width=1.0)
    (x1, y1), (x2, y2) = g.door
    assert c == pytest.approx((0.5 * (x1 + x2), 0.5 * (y1 + y2)))
    assert inward == pytest.approx(g.outward) and r0 == pytest.approx(0.5)
