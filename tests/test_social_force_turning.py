"""Effect ``turning`` (bodies that turn, discrete/_social_force_kernels.py): off it changes nothing
(bit-identical to the kernels before it existed), on the bodies are ellipses whose extents are
the support function, and a person passes a gap narrower than its shoulders by turning."""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from discrete import _social_force_kernels as _k
from discrete import social_force as sf

CROWD = ["repulsion", "body_force", "friction", "walls", "anisotropy", "geodesic"]
#: Small seeded runs covering the kernel's variants: the paper's effects, the replays' crowd
#: (anisotropy, geodesic routes, shoulder bodies) and every other effect (fluctuations, elliptical).
FINGERPRINT_CASES = {
    "default": dict(n_pedestrians=40, door_width=1.0, duration=8.0, seed=3, room_width=6.0, room_depth=6.0),
    "crowd": dict(n_pedestrians=40, door_width=0.6, duration=8.0, seed=4, room_width=6.0, room_depth=6.0,
                  bodies="shoulders", desired_speed=1.5, A=534.5, B=0.09, A_wall=10.0, B_wall=0.033, kappa=4.75e4,
                  lambda_aniso=0.18, tau=0.42, effects=CROWD),
    "all": dict(n_pedestrians=30, door_width=0.8, duration=6.0, seed=5, room_width=6.0, room_depth=6.0, cutoff=3.0,
                effects=["repulsion", "body_force", "friction", "walls", "fluctuations", "anisotropy", "elliptical"]),
}
#: sha256 of the cases' exit times, trajectories, final states and diagnostics, computed with the
#: code of main at 2768b7c (before the effect existed).
MAIN_FINGERPRINTS = {
    "default": "4593f740febb8897983bc760462b1bb7525eca70d38bb900b0ad5c8de8eac38c",
    "crowd": "70afcdf38d25a77f79951e2b01b1fc27bc1c17b1e7bc916adfc8a8ea91ca4c11",
    "all": "e7cb69a3f629d08c08e21723286afe4be0a8eb2627aa547404272983c70e8ce0",
}


def _fingerprint(case: str) -> str:
    r = sf.run(shells=False, trajectories=True, **FINGERPRINT_CASES[case])
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(r.events["t"].to_numpy(float)).tobytes())
    h.update(np.ascontiguousarray(r.trajectories[["x", "y"]].to_numpy(float)).tobytes())
    h.update(np.ascontiguousarray(r.final[["x", "y", "vx", "vy"]].to_numpy(float)).tobytes())
    d = r.diagnostics
    for k in ("max_overlap_pair_m", "max_overlap_wall_m", "max_force_N", "max_contact_load_N", "steps"):
        h.update(repr(float(d[k])).encode())
    return h.hexdigest()


@pytest.mark.parametrize("case", sorted(FINGERPRINT_CASES))
def test_turning_off_is_bit_identical_to_the_kernels_before_it(case):
    assert _fingerprint(case) == MAIN_FINGERPRINTS[case]


def test_body_extent_is_the_support_function_of_the_ellipse():
    """rho(n) = max over the ellipse (half-axis a along f, b across) of x . n, by brute force on
    its boundary; a disc (a = b) has rho = b in every direction."""
    rng = np.random.default_rng(1)
    phi = np.linspace(0.0, 2 * np.pi, 200_001)
    for _ in range(20):
        a, b = rng.uniform(0.05, 0.3, 2)
        th, al = rng.uniform(0, 2 * np.pi, 2)
        fx, fy = math.cos(th), math.sin(th)
        nx, ny = math.cos(al), math.sin(al)
        # boundary: a cos(phi) f + b sin(phi) f_perp
        x = a * np.cos(phi) * fx - b * np.sin(phi) * fy
        y = a * np.cos(phi) * fy + b * np.sin(phi) * fx
        assert _k.body_extent(a, b, fx, fy, nx, ny) == pytest.approx(np.max(x * nx + y * ny), abs=1e-9)
        assert _k.body_extent(b, b, fx, fy, nx, ny) == pytest.approx(b, rel=1e-12)
    # along the facing: the half depth; across it: the half breadth
    assert _k.body_extent(0.12, 0.2, 1.0, 0.0, 1.0, 0.0) == pytest.approx(0.12)
    assert _k.body_extent(0.12, 0.2, 1.0, 0.0, 0.0, 1.0) == pytest.approx(0.2)


K = 1.2e5


def _contact(pos, r, *, turn=None, walls=None, effects=("body_force", "turning")):
    # the door far along +x: everybody faces +x (turned by ``turn``)
    return sf.interaction_forces(np.array(pos, float), np.zeros((len(pos), 2)), np.full(len(pos), r), walls=walls,
                                 effects=list(effects), k=K, kappa=0.0, depth_ratio=0.6, turn=turn)


def test_pair_contact_measures_the_ellipses_along_the_centre_line():
    r, a = 0.2, 0.12  # half breadth, half depth (depth_ratio 0.6)
    # side by side (across the facing): the shoulders, k (2 r - d)
    f = _contact([(0.0, 0.0), (0.0, 0.35)], r)
    assert f[1] == pytest.approx([0.0, K * (2 * r - 0.35)], abs=1e-9)
    assert f[0] == pytest.approx(-f[1], abs=1e-9)
    # both turned sideways: 2 a < d, no contact
    assert np.all(_contact([(0.0, 0.0), (0.0, 0.35)], r, turn=math.pi / 2) == 0.0)
    # one behind the other (along the facing): 2 a < 0.3, no contact; discs (effect off) overlap 0.1 m
    assert np.all(_contact([(0.0, 0.0), (0.3, 0.0)], r) == 0.0)
    assert _contact([(0.0, 0.0), (0.3, 0.0)], r, effects=("body_force",))[1, 0] == pytest.approx(K * (2 * r - 0.3))
    # one turned by 45 degrees, the other straight: rho_1 + rho_2 along the centre line
    d = 0.3
    rho45 = math.sqrt(0.5 * a * a + 0.5 * r * r)
    f = _contact([(0.0, 0.0), (0.0, d)], r, turn=[math.pi / 4, 0.0])
    assert f[1, 1] == pytest.approx(K * (rho45 + r - d))


def test_wall_contact_is_the_exact_penetration_of_the_ellipse():
    r, a, y = 0.2, 0.12, 0.15
    wall = [((-5.0, 0.0), (5.0, 0.0))]
    for th, rho in ((0.0, r), (math.pi / 2, a), (math.pi / 4, math.sqrt(0.5 * (a * a + r * r)))):
        f = _contact([(0.0, y)], r, turn=th, walls=wall, effects=("body_force", "walls", "turning"))
        assert f[0, 1] == pytest.approx(K * max(rho - y, 0.0), abs=1e-9)
        assert f[0, 0] == pytest.approx(0.0, abs=1e-9)


#: A room with a 1 m exit line at x = 0 behind a 0.36 m gap between two thin walls at x = -1.
GAP_WALLS = [((-4, -2), (0, -2)), ((0, -2), (0, -0.5)), ((0, 0.5), (0, 2)), ((0, 2), (-4, 2)), ((-4, 2), (-4, -2)),
             ((-1, -2), (-1, -0.18)), ((-1, 0.18), (-1, 2))]


def _lone(effects):
    return sf.run(n_pedestrians=None, starts=[[0.0, -2.5, 0.0]], radii=[0.23], walls=GAP_WALLS,
                  door=((0, -0.5), (0, 0.5)), duration=20.0, shells=False, desired_speed=1.3, effects=effects,
                  A=534.5, B=0.09, A_wall=10.0, B_wall=0.033, kappa=4.75e4, tau=0.42)


def test_a_lone_body_passes_a_gap_narrower_than_its_shoulders_only_by_turning():
    """Shoulders 0.46 m, depth 0.276 m, gap 0.36 m: the disc stands at the gap for good, the
    turning body passes (squeezed by both jambs, it turns sideways)."""
    base = ["repulsion", "body_force", "friction", "walls"]
    off = _lone(base)
    on = _lone(base + ["turning"])
    assert off.diagnostics["n_evacuated"] == 0 and off.diagnostics["wall_crossings"] == 0
    assert off.final.x.iloc[0] < -1.0  # stuck in front of the gap
    assert on.diagnostics["n_evacuated"] == 1 and on.diagnostics["wall_crossings"] == 0
    assert on.diagnostics["turn_max_deg"] > 45.0
    assert on.diagnostics["max_overlap_wall_m"] < 0.05


def test_a_door_narrower_than_the_shoulders_is_refused_only_without_turning():
    kw = dict(n_pedestrians=1, radii=[0.23], door_width=0.4, duration=0.5, shells=False, room_width=4.0,
              room_depth=4.0)
    with pytest.raises(ValueError, match="narrower than every body"):
        sf.run(**kw)
    sf.run(effects=list(sf.DEFAULT_EFFECTS) + ["turning"], **kw)
    with pytest.raises(ValueError, match="narrower than every turned body"):
        sf.run(effects=list(sf.DEFAULT_EFFECTS) + ["turning"], **dict(kw, door_width=0.25))
