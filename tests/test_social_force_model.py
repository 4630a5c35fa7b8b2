"""Social-force model (discrete.social_force): analytic single-agent and pair checks, invariants."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import social_force as sf

A, B, K, KAPPA = 2000.0, 0.08, 1.2e5, 2.4e5


def test_default_room_runs_and_conserves_people():
    res = sf.run(n_pedestrians=40, door_width=1.0, desired_speed=1.0, duration=20.0, seed=3)
    d = res.diagnostics
    assert d["n_evacuated"] + d["n_present"] + d["n_waiting"] == 40
    assert d["n_evacuated"] == len(res.exit_times) == len(res.events)
    assert res.events["particle"].is_unique
    assert np.all(np.diff(res.exit_times) >= 0)
    assert d["wall_crossings"] == 0
    assert d["n_evacuated"] >= 5  # people near the door get out within 20 s
    assert np.isfinite(d["max_force_N"])


def test_same_seed_same_exit_times():
    a = sf.run(n_pedestrians=30, duration=15.0, seed=11, shells=False)
    b = sf.run(n_pedestrians=30, duration=15.0, seed=11, shells=False)
    c = sf.run(n_pedestrians=30, duration=15.0, seed=12, shells=False)
    np.testing.assert_array_equal(a.exit_times, b.exit_times)
    assert not np.array_equal(a.final[["x", "y"]].to_numpy(), c.final[["x", "y"]].to_numpy())


def test_pair_force_matches_the_paper_formula():
    # two people overlapping by 5 cm, sliding past each other at 1 m/s
    r = np.array([0.3, 0.3])
    d = 0.55
    pos = np.array([[0.0, 0.0], [d, 0.0]])
    vel = np.array([[0.0, 0.0], [0.0, 1.0]])
    F = sf.interaction_forces(pos, vel, r)
    g = 0.6 - d
    fn = A * math.exp(g / B) + K * g
    # n_12 = (x1 - x2)/d = (-1, 0); t_12 = (0, -1); dv^t_21 = (v2 - v1).t = -1
    expected_1 = np.array([-fn, KAPPA * g * (-1.0) * (-1.0)])
    np.testing.assert_allclose(F[0], expected_1, rtol=1e-12)
    np.testing.assert_allclose(F[1], -expected_1, rtol=1e-12)


def test_wall_friction_has_the_papers_sign():
    # an agent sliding along a wall at 1 m/s with 2 cm overlap is slowed, not pushed (JuPedSim 1.4 bug)
    walls = [((-5.0, 0.0), (5.0, 0.0))]
    F = sf.interaction_forces([[0.0, 0.28]], [[1.0, 0.0]], [0.3], walls=walls)
    g = 0.02
    np.testing.assert_allclose(F[0, 0], -KAPPA * g * 1.0, rtol=1e-12)
    np.testing.assert_allclose(F[0, 1], A * math.exp(g / B) + K * g, rtol=1e-12)


def test_wall_repulsion_has_its_own_strength_and_range():
    # A_wall, B_wall replace A, B in the wall term only (JuPedSim's obstacle_scale); pairs keep A, B
    walls = [((-5.0, 0.0), (5.0, 0.0))]
    Aw, Bw = 150.0, 0.011
    F = sf.interaction_forces([[0.0, 0.35]], [[0.0, 0.0]], [0.3], walls=walls, A_wall=Aw, B_wall=Bw)
    np.testing.assert_allclose(F[0, 1], Aw * math.exp(-0.05 / Bw), rtol=1e-12)
    F0 = sf.interaction_forces([[0.0, 0.35]], [[0.0, 0.0]], [0.3], walls=walls)
    np.testing.assert_allclose(F0[0, 1], A * math.exp(-0.05 / B), rtol=1e-12)
    pos, r = np.array([[0.0, 3.0], [0.7, 3.0]]), np.array([0.3, 0.3])
    Fp = sf.interaction_forces(pos, np.zeros((2, 2)), r, walls=walls, A_wall=Aw, B_wall=Bw)
    np.testing.assert_allclose(-Fp[0, 0], A * math.exp(-0.1 / B), rtol=1e-9)


def test_free_acceleration_is_exponential_relaxation():
    # a lone person far from walls with every effect on accelerates as v0 (1 - exp(-t/tau))
    walls = [((-100.0, -100.0), (-99.0, -100.0))]
    tau, v0 = 0.5, 1.3
    res = sf.run(n_pedestrians=None, door_width=None, desired_speed=v0, duration=2.0, seed=0,
                 walls=walls, door=((30.0, -1.0), (30.0, 1.0)), outward=(1.0, 0.0),
                 starts=[[0.0, 0.0, 0.0]], radii=[0.3], shells=False, trajectories=True, sample_dt=0.1,
                 removal_distance=1.0, door_lookahead=0.0)
    tr = res.trajectories
    t = tr["t"].to_numpy()
    x = tr["x"].to_numpy()
    exact = v0 * (t - tau * (1 - np.exp(-t / tau)))
    # the velocity is integrated exactly; x_{n+1} = x_n + dt v_{n+1} is first order: error <= v0 dt
    dt = res.diagnostics["dt_max_s"]
    assert np.max(np.abs(x - exact)) <= v0 * dt
    assert np.max(np.abs(x - exact)) > 0  # the check sees the step error, it is not vacuous


def test_progress_is_called_between_chunks_and_can_interrupt():
    seen = []
    sf.run(n_pedestrians=20, duration=5.0, seed=0, shells=False, progress=lambda f, m="": seen.append(f))
    assert len(seen) >= 5 and all(0.0 <= f <= 1.0 for f in seen) and seen == sorted(seen)

    def stop(f, m=""):
        if f > 0.1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sf.run(n_pedestrians=20, duration=5.0, seed=0, shells=False, progress=stop)


def test_trajectories_sampled_on_a_frame_grid_and_include_people_past_the_line():
    res = sf.run(n_pedestrians=30, duration=12.0, seed=2, shells=False, trajectories=True, sample_dt=0.04)
    tr = res.trajectories
    np.testing.assert_allclose(tr["t"], tr["frame"] * 0.04, atol=1e-9)
    # every evacuee has a sample past the exit line x = 15 (PedPy's compute_n_t needs one)
    out = tr[tr["x"] > 15.0]["particle"].unique()
    assert set(res.events["particle"]) <= set(out)
    # and the first such sample is within one frame of the exit event
    first_out = tr[tr["x"] > 15.0].groupby("particle")["t"].min()
    ev = res.events.set_index("particle")["t"]
    lag = first_out.loc[ev.index] - ev
    assert (lag >= 0).all() and (lag <= 0.04 + 1e-9).all()


def test_fluctuations_are_seeded():
    kw = dict(n_pedestrians=30, duration=8.0, seed=21, shells=False,
              effects=["repulsion", "body_force", "friction", "walls", "fluctuations"], noise=200.0)
    a, b = sf.run(**kw), sf.run(**kw)
    np.testing.assert_array_equal(a.final[["x", "y"]].to_numpy(), b.final[["x", "y"]].to_numpy())
    c = sf.run(**{**kw, "effects": ["repulsion", "body_force", "friction", "walls"]})
    assert not np.array_equal(a.final[["x", "y"]].to_numpy(), c.final[["x", "y"]].to_numpy())
