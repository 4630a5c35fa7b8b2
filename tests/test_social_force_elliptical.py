"""The elliptical specification II (Johansson, Helbing & Shukla, Adv. Complex Syst. 10, 271, 2007):
f_ij = A exp((r_ij - b)/B) grad_d b, 2 b = sqrt((|d| + |d - y|)^2 - |y|^2), y = (v_j - v_i) dt."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import social_force as sf

A, B = 2000.0, 0.3
R = 0.25
# one compiled mask for every force test (a mask compiles a kernel: ~15 s on a fresh install);
# the pairs below do not touch (d > 2R), so only the repulsion acts
REP = sf.DEFAULT_EFFECTS + ("elliptical",)


def _forces(pos, vel, dt, effects=REP, radii=None, **kw):
    pos = np.asarray(pos, float)
    r = [R] * len(pos) if radii is None else radii
    return sf.interaction_forces(pos, np.asarray(vel, float), r, effects=effects, A=A, B=B, dt_ellipse=dt,
                                 cutoff=6.0, **kw)


def _b(d, y):
    d, y = np.asarray(d, float), np.asarray(y, float)
    return 0.5 * math.sqrt((np.linalg.norm(d) + np.linalg.norm(d - y)) ** 2 - np.linalg.norm(y) ** 2)


def test_head_on_pair_matches_the_closed_form():
    # i at 0 walking +x at 1 m/s towards j standing 2 m ahead, dt = 1 s: d = (-2, 0), y = (-1, 0),
    # |d - y| = 1, 2b = sqrt(3^2 - 1) -> b = sqrt(2); grad b = 3/(4 sqrt 2) * (-2, 0)
    F = _forces([(0.0, 0.0), (2.0, 0.0)], [(1.0, 0.0), (0.0, 0.0)], 1.0)
    e = A * math.exp((2 * R - math.sqrt(2.0)) / B)
    g = 3.0 / (4.0 * math.sqrt(2.0)) * 2.0
    assert F[0] == pytest.approx([-e * g, 0.0], rel=1e-12, abs=1e-9)
    assert F[1] == pytest.approx([e * g, 0.0], rel=1e-12, abs=1e-9)
    # the approach makes the force stronger than the circular one at the same distance
    assert e * g > A * math.exp((2 * R - 2.0) / B) * 2.0


def test_zero_look_ahead_is_the_circular_force():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 4, (15, 2))
    vel = rng.normal(0, 1, (15, 2))
    r = rng.uniform(0.2, 0.3, 15)
    circ = _forces(pos, vel, 0.5, effects=sf.DEFAULT_EFFECTS, radii=r)
    ell = _forces(pos, vel, 0.0, radii=r)
    np.testing.assert_allclose(ell, circ, rtol=1e-12, atol=1e-9 * np.abs(circ).max())


def test_force_is_minus_the_gradient_of_the_potential():
    # V = A B exp((r_ij - b)/B), b a function of d = x_i - x_j at fixed velocities
    rng = np.random.default_rng(7)
    for _ in range(10):
        xj = rng.uniform(-1.5, 1.5, 2)
        while np.hypot(*xj) < 2 * R + 0.05:  # no contact: the body force would add to the gradient
            xj = rng.uniform(-1.5, 1.5, 2)
        vi, vj = rng.normal(0, 1, 2), rng.normal(0, 1, 2)
        dt = rng.uniform(0.2, 2.0)
        y = (vj - vi) * dt
        V = lambda xi: A * B * math.exp((2 * R - _b(xi - xj, y)) / B)  # noqa: E731
        F = _forces([(0.0, 0.0), xj], [vi, vj], dt)
        h = 1e-6
        grad = np.array([(V(np.array([h, 0.0])) - V(np.array([-h, 0.0]))) / (2 * h),
                         (V(np.array([0.0, h])) - V(np.array([0.0, -h]))) / (2 * h)])
        np.testing.assert_allclose(F[0], -grad, rtol=1e-5, atol=1e-7 * np.abs(grad).max())


def test_pair_forces_cancel_in_a_crowd():
    rng = np.random.default_rng(11)
    pos = rng.uniform(0, 5, (40, 2))
    vel = rng.normal(0, 1, (40, 2))
    F = _forces(pos, vel, 1.0, radii=rng.uniform(0.2, 0.3, 40))
    assert np.abs(F.sum(axis=0)).max() <= 1e-9 * np.abs(F).max()


@pytest.mark.parametrize("xi", [(-0.5, 0.0), (-1.0, 0.0), (0.0, 0.0)])
def test_degenerate_ellipses_stay_finite(xi):
    # x_i on the segment from x_j to x_j + y (b = 0: grad b has no direction), at its end, and coincident
    F = _forces([xi, (0.0, 0.0)], [(0.0, 0.0), (-1.0, 0.0)], 1.0)
    assert np.all(np.isfinite(F))
    # bounded by the repulsion at b = 0 (times |grad b| <= 2 here) plus the body force at this overlap
    d = math.hypot(*xi)
    assert np.abs(F).max() <= A * math.exp(2 * R / B) * 2.0 + 1.2e5 * max(0.0, 2 * R - d)


def test_elliptical_off_ignores_dt_ellipse():
    kw = dict(n_pedestrians=40, desired_speed=1.2, duration=15.0, seed=5, shells=False, room_width=6, room_depth=6)
    a = sf.run(**kw)
    b = sf.run(**kw, dt_ellipse=3.0)
    np.testing.assert_array_equal(a.exit_times, b.exit_times)


def test_a_room_with_the_elliptical_force_conserves_people_and_is_seeded():
    kw = dict(n_pedestrians=40, desired_speed=1.2, duration=25.0, seed=5, shells=False, room_width=6, room_depth=6,
              effects=sf.DEFAULT_EFFECTS + ("elliptical", "anisotropy"), lambda_aniso=0.3, dt_ellipse=1.0,
              A=400.0, B=0.3, cutoff=3.0)
    a, b = sf.run(**kw), sf.run(**kw)
    np.testing.assert_array_equal(a.exit_times, b.exit_times)
    d = a.diagnostics
    assert d["n_evacuated"] + d["n_present"] + d["n_waiting"] == 40
    assert d["n_evacuated"] >= 5
    assert d["wall_crossings"] == 0 and np.all(np.isfinite(a.final[["x", "y"]].to_numpy()))


def test_the_velocity_coupling_keeps_the_paper_constants_resolved():
    # hard case: the paper's stiff A = 2000 N, B = 0.08 m with a 0.5 s look-ahead. Without the
    # velocity coupling in the step control this run undid 711 steps at walls.
    r = sf.run(n_pedestrians=40, desired_speed=1.2, duration=25.0, seed=5, shells=False, room_width=6, room_depth=6,
               effects=sf.DEFAULT_EFFECTS + ("elliptical",), dt_ellipse=0.5, cutoff=3.0)
    d = r.diagnostics
    assert d["wall_crossings"] == 0
    assert max(d["max_overlap_pair_m"], d["max_overlap_wall_m"]) < 0.1
