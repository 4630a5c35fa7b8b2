"""Social-force hard cases and invariants: corners, overlaps, high speed, narrow doors, big N,
effects off, the stability limit of the step, fluctuations, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import social_force as sf

A, B, K, KAPPA = 2000.0, 0.08, 1.2e5, 2.4e5


def _single_wall_force(d: float, r: float = 0.3) -> float:
    g = r - d
    return A * math.exp(g / B) + K * max(g, 0.0)


# -- wall corners: a vertex shared by two segments is one contact --------------------------------

SQUARE = [((-1.0, -1.0), (0.0, -1.0)), ((0.0, -1.0), (0.0, 0.0)), ((0.0, 0.0), (-1.0, 0.0)),
          ((-1.0, 0.0), (-1.0, -1.0))]  # a square pillar [-1, 0]^2 (convex corners)


def test_convex_corner_force_is_counted_once():
    # on the diagonal off the corner (0, 0): both adjacent segments have the vertex as nearest point
    p = np.array([0.2, 0.2])
    d = float(np.hypot(*p))
    F = sf.interaction_forces([p], [[0.0, 0.0]], [0.3], walls=SQUARE)
    expected = _single_wall_force(d) * p / d
    np.testing.assert_allclose(F[0], expected, rtol=1e-12)


def test_beside_a_convex_corner_only_the_facing_wall_pushes():
    # (0.2, -0.3): nearest point (0, -0.3) inside the right side; the vertices (0, 0) and (0, -1) of
    # the top and bottom sides must not add. The far left side (x = -1, 1.2 m away, inside the
    # cut-off) adds its own A exp((r - 1.2)/B) = 0.026 N: the test resolves it.
    F = sf.interaction_forces([[0.2, -0.3]], [[0.0, 0.0]], [0.3], walls=SQUARE)
    expected_x = _single_wall_force(0.2) + _single_wall_force(1.2)
    np.testing.assert_allclose(F[0], [expected_x, 0.0], rtol=1e-12, atol=1e-9)
    # counting the top vertex too would add A exp((0.3 - 0.36)/B) = 945 N
    assert abs(F[0, 0] - expected_x) < 1e-6


def test_concave_room_corner_feels_both_walls():
    room = [((0.0, 0.0), (5.0, 0.0)), ((0.0, 0.0), (0.0, 5.0))]
    F = sf.interaction_forces([[0.25, 0.4]], [[0.0, 0.0]], [0.3], walls=room)
    np.testing.assert_allclose(F[0], [_single_wall_force(0.25), _single_wall_force(0.4)], rtol=1e-12)


def test_free_segment_end_is_a_point_contact():
    F = sf.interaction_forces([[0.0, 1.25]], [[0.0, 0.0]], [0.3], walls=[((0.0, 0.0), (0.0, 1.0))])
    np.testing.assert_allclose(F[0], [0.0, _single_wall_force(0.25)], rtol=1e-12)


# -- effects off -------------------------------------------------------------------------------

def test_effect_off_removes_its_term():
    # a pair overlapping by 5 cm and sliding at 1 m/s; each mask = the 4 default effects minus one
    pos = [[0.0, 0.0], [0.55, 0.0]]
    vel = [[0.0, 0.0], [0.0, 1.0]]
    r = [0.3, 0.3]
    g = 0.05
    rep, body, fric = A * math.exp(g / B), K * g, KAPPA * g
    cases = {"repulsion": [-(body), fric], "body_force": [-(rep), fric], "friction": [-(rep + body), 0.0]}
    for off, expected in cases.items():
        eff = [e for e in sf.DEFAULT_EFFECTS if e != off]
        F = sf.interaction_forces(pos, vel, r, effects=eff)
        np.testing.assert_allclose(F[0], expected, rtol=1e-12, atol=1e-9, err_msg=off)
    # walls off: a wall in contact does nothing; on, it pushes
    args = ([[0.0, 0.2]], [[0.0, 0.0]], [0.3])
    wall = [((-1.0, 0.0), (1.0, 0.0))]
    assert np.all(sf.interaction_forces(*args, walls=wall, effects=["repulsion", "body_force", "friction"]) == 0.0)
    np.testing.assert_allclose(sf.interaction_forces(*args, walls=wall)[0], [0.0, _single_wall_force(0.2)], rtol=1e-12)


def test_far_apart_people_walk_freely_with_repulsion_off():
    # two people 10 m apart with only the contact forces: each relaxes to v0 with time constant tau
    walls = [((-50.0, -50.0), (-49.0, -50.0))]
    res = sf.run(n_pedestrians=None, door_width=None, desired_speed=1.0, duration=1.5, seed=0,
                 effects=["body_force", "friction", "walls"], walls=walls, door=((40.0, -20.0), (40.0, 20.0)),
                 outward=(1.0, 0.0), starts=[[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]], radii=[0.3, 0.3],
                 shells=False, door_lookahead=0.0)
    v = res.final[["vx", "vy"]].to_numpy()
    speed = np.hypot(v[:, 0], v[:, 1])
    np.testing.assert_allclose(speed, 1.0 - math.exp(-1.5 / 0.5), rtol=1e-9)


# -- the step control ----------------------------------------------------------------------------

def _pressed_pair(**kw):
    """Two people starting with a 10 cm overlap, in open space."""
    walls = [((-50.0, -50.0), (-49.0, -50.0))]
    return sf.run(n_pedestrians=None, door_width=None, desired_speed=0.0, duration=0.5, seed=0,
                  walls=walls, door=((40.0, -20.0), (40.0, 20.0)), outward=(1.0, 0.0),
                  starts=[[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]], radii=[0.3, 0.3], shells=False, **kw)


def test_adaptive_step_stays_below_the_stiffness_limit():
    res = _pressed_pair()
    d = res.diagnostics
    # one contact, rest of the pair: omega^2 = 2 k / m at least, so dt <= 0.5 * 2/omega
    omega = math.sqrt(2 * K / 80.0)
    assert d["dt_min_s"] <= 0.5 * 2 / omega + 1e-12
    assert d["steps_limited_by_stiffness"] > 0
    assert np.all(np.isfinite(res.final[["x", "y", "vx", "vy"]].to_numpy()))


def test_fixed_step_above_the_limit_overshoots_and_the_control_does_not():
    # a pair overlapping by 10 cm: K = k + (A/B) e^(g/B), omega = sqrt(2 K/m) = 72/s, limit 2/omega
    # = 0.028 s. A fixed 0.05 s step throws them apart at > 10 m/s; the control separates them gently.
    walls = [((-50.0, -50.0), (-49.0, -50.0))]
    base = dict(n_pedestrians=None, door_width=None, desired_speed=0.0, duration=1.0, seed=0, walls=walls,
                door=((40.0, -20.0), (40.0, 20.0)), outward=(1.0, 0.0), radii=[0.3, 0.3], shells=False,
                starts=[[0.0, -0.25, 0.0], [0.0, 0.25, 0.0]])
    good = sf.run(**base)
    bad = sf.run(**base, dt_fixed=0.05)
    # released from 10 cm overlap, the energy k g^2/2 + repulsion gives a few m/s at most
    assert good.diagnostics["max_speed_mps"] < 4.0
    assert bad.diagnostics["max_speed_mps"] > 10.0


# -- invariants on crowded runs ------------------------------------------------------------------

def _invariants(res, n):
    d = res.diagnostics
    assert d["n_evacuated"] + d["n_present"] + d["n_waiting"] == n
    assert res.events["particle"].is_unique and len(res.events) == d["n_evacuated"]
    assert d["wall_crossings"] == 0
    assert math.isfinite(d["max_force_N"]) and math.isfinite(d["max_speed_mps"])
    assert np.all(np.isfinite(res.final[["x", "y", "vx", "vy"]].to_numpy()))
    # nobody inside a wall: every person in the room is within the room's box
    room = res.final[res.final["status"] == 1]
    L = res.params["room_depth"]
    W = res.params["room_width"]
    assert room["x"].between(0, L).all() and room["y"].between(0, W).all()


def test_high_speed_narrow_door_no_blow_up():
    # 200 people at v0 = 5 m/s through a 0.6 m door (bodies 0.5-0.7 m): jams, never leaks
    res = sf.run(n_pedestrians=200, door_width=0.6, desired_speed=5.0, duration=6.0, seed=4, shells=False)
    _invariants(res, 200)
    assert res.diagnostics["max_overlap_pair_m"] < 0.15
    assert res.diagnostics["max_speed_mps"] < 10.0


def test_people_starting_overlapping():
    # a dense block of 16 people with 10 cm overlaps between neighbours, v0 = 2
    xs, ys = np.meshgrid(np.arange(4) * 0.5 + 5.0, np.arange(4) * 0.5 + 5.0)
    starts = np.column_stack([np.zeros(16), xs.ravel(), ys.ravel()])
    res = sf.run(n_pedestrians=16, starts=starts, radii=np.full(16, 0.3), desired_speed=2.0, duration=5.0,
                 seed=0, shells=False)
    _invariants(res, 16)
    assert res.diagnostics["max_speed_mps"] < 8.0


def test_people_entering_later_appear_on_time():
    starts = [[0.0, 5.0, 7.5], [2.0, 5.0, 3.0], [2.5, 3.0, 10.0]]
    res = sf.run(n_pedestrians=None, starts=starts, desired_speed=1.0, duration=1.0, seed=0, shells=False,
                 trajectories=True, sample_dt=0.5)
    first = res.trajectories.groupby("particle")["t"].min()
    assert list(first.index) == [0]
    assert res.diagnostics["n_waiting"] == 2
    res = sf.run(n_pedestrians=None, starts=starts, desired_speed=1.0, duration=3.0, seed=0, shells=False,
                 trajectories=True, sample_dt=0.5)
    first = res.trajectories.groupby("particle")["t"].min()
    np.testing.assert_allclose(first.to_numpy(), [0.0, 2.0, 2.5])


def _free_walk_time(dist: float, v0: float = 1.0, tau: float = 0.5) -> float:
    """Time a person starting at rest needs to walk ``dist`` freely: v0 (s - tau (1 - e^(-s/tau))) = dist."""
    lo, hi = 0.0, 100.0
    for _ in range(200):
        s = 0.5 * (lo + hi)
        lo, hi = (s, hi) if v0 * (s - tau * (1 - math.exp(-s / tau))) < dist else (lo, s)
    return 0.5 * (lo + hi)


def _queue_at_one_spot(n=5, duration=30.0, **kw):
    """n people due at t = 1 s at the same spot (5, 7.5) of the default room, alone in it."""
    starts = np.tile([1.0, 5.0, 7.5], (n, 1))
    return sf.run(n_pedestrians=None, starts=starts, radii=np.full(n, 0.3), desired_speed=1.0, duration=duration,
                  seed=0, shells=False, trajectories=True, sample_dt=0.01, **kw)


@pytest.mark.parametrize("gap", [0.0, 0.2])
def test_entries_at_one_spot_enter_one_after_the_other(gap):
    res = _queue_at_one_spot(entry_gap=gap)
    t_in = res.final["t_entered"].to_numpy()
    assert t_in[0] == 1.0 and np.all(np.diff(t_in) > 0.1)  # in order of the starts, one at a time
    # the second enters when the first, walking freely from rest, is r_1 + r_2 + gap away (the
    # first-order position error v0 dt = 1 cm and the retry every 1 cm step: +-0.03 s); without
    # the hold-back both would enter at t = 1 on top of each other
    assert t_in[1] == pytest.approx(1.0 + _free_walk_time(0.6 + gap), abs=0.03)
    # nobody overlaps anybody present when entering: entries land on the 0.01 s sample grid
    tr = res.trajectories
    frames = np.rint(t_in / 0.01).astype(int)
    np.testing.assert_allclose(frames * 0.01, t_in, atol=1e-9)
    for i, f in enumerate(frames):
        snap = tr[tr["frame"] == f].set_index("particle")
        others = snap.drop(index=i)[["x", "y"]].to_numpy()
        d = np.hypot(*(others - snap.loc[i, ["x", "y"]].to_numpy(float)).T)
        np.testing.assert_allclose(snap.loc[i, ["x", "y"]].to_numpy(float), [5.0, 7.5])
        assert d.size == i and np.all(d >= 0.6 + gap - 1e-9)
    d = res.diagnostics
    assert d["entries_delayed"] == 4 and d["entries_held_at_end"] == 0
    assert d["entry_delay_total_s"] == pytest.approx(np.sum(t_in - 1.0), abs=1e-9)
    assert d["entry_delay_max_s"] == pytest.approx(t_in[-1] - 1.0, abs=1e-9)
    _invariants(res, 5)
    assert d["n_evacuated"] == 5


def test_people_held_back_at_the_end_are_counted_as_waiting():
    # stopped at t = 1.5 s: the first of the queue is in, the other four still wait for its spot
    res = _queue_at_one_spot(duration=1.5)
    d = res.diagnostics
    assert (d["n_evacuated"], d["n_present"], d["n_waiting"], d["entries_held_at_end"]) == (0, 1, 4, 4)
    assert d["n_evacuated"] + d["n_present"] + d["n_waiting"] == 5
    assert d["entries_delayed"] == 0 and d["entry_delay_total_s"] == 0.0
    assert np.isnan(res.final["t_entered"].to_numpy()[1:]).all()
    assert set(res.trajectories["particle"]) == {0}


# -- walls cannot be tunnelled -------------------------------------------------------------------

@pytest.mark.parametrize("control", [dict(dt_fixed=0.2), dict(dt_max=0.2, max_displacement=10.0)])
def test_a_thin_wall_cannot_be_tunnelled_with_long_steps(control):
    # a lone person at v0 = 10 m/s towards a door behind a thin wall 1 m ahead, with 0.2 s steps
    # (up to 2 m each: one step jumps the wall; before the fix they ended at x = 41-44 m, out)
    res = sf.run(n_pedestrians=None, door_width=None, walls=[((1.0, -30.0), (1.0, 30.0))],
                 door=((40.0, -20.0), (40.0, 20.0)), outward=(1.0, 0.0), starts=[[0.0, 0.0, 0.0]], radii=[0.3],
                 desired_speed=10.0, duration=40.0, seed=0, shells=False, trajectories=True, sample_dt=0.2,
                 **control)
    d = res.diagnostics
    assert d["dt_max_s"] == pytest.approx(0.2)  # the steps are long enough to jump the wall
    assert d["wall_crossings"] > 0               # the jumps were tried, and undone
    assert (res.trajectories["x"] < 1.0).all() and res.final["x"].iloc[0] < 1.0
    assert d["n_evacuated"] == 0
    assert np.all(np.isfinite(res.final[["x", "y", "vx", "vy"]].to_numpy()))


def test_door_narrower_than_every_body_is_refused():
    with pytest.raises(ValueError, match="door_width.*narrower than every body"):
        sf.run(n_pedestrians=10, door_width=0.45, duration=1.0, seed=0)


def test_door_narrower_than_one_body_clogs_without_leaking():
    # a big person (0.7 m) in front of a 0.6 m door, a small one (0.5 m) pushing from behind, both
    # at 5 m/s: the big one squeezes into the door but the driving forces (2 x 800 N) cannot push
    # 5 cm of body overlap per side (k g = 6 kN) through: a permanent clog, nobody through a wall
    res = sf.run(n_pedestrians=None, starts=[[0.0, 14.0, 7.5], [0.0, 13.0, 7.5]], radii=[0.35, 0.25],
                 door_width=0.6, desired_speed=5.0, duration=10.0, seed=0, shells=False)
    assert res.diagnostics["n_evacuated"] == 0
    assert res.diagnostics["wall_crossings"] == 0
    assert (res.final["x"] < 15.0).all()


def test_5000_people_short_run():
    res = sf.run(n_pedestrians=5000, room_width=100.0, room_depth=100.0, desired_speed=1.5, duration=1.0,
                 seed=0, shells=False)
    _invariants(res, 5000)


def test_fluctuations_give_the_ornstein_uhlenbeck_variance():
    # people standing (v0 = 0) far apart with the noise force: stationary velocity variance per axis
    # = noise^2 tau / (2 m^2) (exact OU increments); 400 people x the last 2 s, a 10 % tolerance
    xs, ys = np.meshgrid(np.arange(20) * 3.0 + 2.0, np.arange(20) * 3.0 + 2.0)
    starts = np.column_stack([np.zeros(400), xs.ravel(), ys.ravel()])
    noise = 40.0
    # (3 m apart: the repulsion 2000 exp(-2.5/0.08) N is nil; walls >= 1.75 m away: 6e-7 N)
    res = sf.run(n_pedestrians=None, starts=starts, radii=np.full(400, 0.25), desired_speed=0.0, duration=4.0,
                 seed=5, shells=False, effects=list(sf.EFFECTS), noise=noise, room_width=70.0, room_depth=70.0,
                 door_width=1.0)
    v = res.final[["vx", "vy"]].to_numpy()
    expected = noise ** 2 * 0.5 / (2 * 80.0 ** 2)
    assert abs(v.var() / expected - 1.0) < 0.1


# -- bad input -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    (dict(n_pedestrians=0), "n_pedestrians"),
    (dict(desired_speed=-1.0), "desired_speed"),
    (dict(duration=0.0), "duration"),
    (dict(tau=0.0), "tau"),
    (dict(B=float("nan")), "B"),
    (dict(cutoff=0.5), "cutoff"),
    (dict(effects=["gravity"]), "effects"),
    (dict(diameter_min=0.8), "diameter_min"),
    (dict(n_pedestrians=2000), "n_pedestrians"),  # a 15 m room cannot hold 2000 bodies
    (dict(bogus=1.0), "bogus"),
    (dict(starts=[[0.0, 20.0, 7.5]], n_pedestrians=None), "starts"),  # past the exit line
    (dict(starts=[[0.0, 5.0, 5.0]], n_pedestrians=3), "n_pedestrians"),
])
def test_bad_input_is_refused_with_the_field_name(kw, match):
    args = dict(n_pedestrians=10, duration=1.0, seed=0)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        sf.run(**args)


def test_door_width_must_match_a_given_door():
    with pytest.raises(ValueError, match="door_width"):
        sf.run(n_pedestrians=None, door_width=1.0, walls=[((0.0, 0.0), (0.0, 1.0))], door=((1.0, 0.0), (1.0, 0.5)),
               starts=[[0.0, 0.5, 0.5]], duration=1.0, seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("v0", [1.0, 5.0])
def test_full_evacuation_of_200_people_stays_bounded(v0):
    # the paper's set-up to the end: everybody out, no leak, overlaps a fraction of a body
    res = sf.run(n_pedestrians=200, door_width=1.0, desired_speed=v0, duration=900.0, seed=7, shells=False)
    _invariants(res, 200)
    assert res.diagnostics["n_evacuated"] == 200
    assert res.diagnostics["max_overlap_pair_m"] < 0.2
    assert res.diagnostics["max_speed_mps"] < 2 * v0 + 2
