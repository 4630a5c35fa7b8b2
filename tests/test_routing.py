"""Desired directions from the geodesic distance field (discrete/routing.py, effect ``geodesic``):
analytic distance fields within the grid's first-order error, nobody aims into a wall, a lone
person around a corner, the overlaps of the start configuration."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import geometry as geo
from discrete import routing
from discrete import social_force as sf

H = 0.02  # grid spacing of the analytic tests (m)


def _tol(h, c):
    # first-order fast marching: O(h) on paths of a few metres; the clearance c rounds corners by O(c)
    return 4 * h + 2 * c


def test_straight_corridor_is_the_distance_to_its_end():
    L, W = 6.0, 2.0
    walls = np.array([[0, 0, L, 0], [0, W, L, W], [0, 0, 0, W]], float)
    f = routing.geodesic_field(walls, ((L, 0.0), (L, W)), (1.0, 0.0), clearance=2 * H, spacing=H)
    X, Y = f.nodes()
    sel = f.walkable
    assert sel.sum() > 0.9 * (L / H) * (W / H) * (1 - 4 * H / W)
    err = np.abs(f.T[sel] - (L - X[sel]))
    assert err.max() < _tol(H, 2 * H)
    d = f.direction_at(np.column_stack([X[sel], Y[sel]]))
    assert np.abs(d[:, 0] - 1.0).max() < 1e-6 and np.abs(d[:, 1]).max() < 1e-3


def test_l_shaped_room_goes_round_the_inner_corner():
    # horizontal leg [0, 4] x [0, 1], vertical leg [3, 4] x [0, 4]; exit at the top (y = 4, x in [3, 4])
    poly = [(0, 0), (4, 0), (4, 4), (3, 4), (3, 1), (0, 1)]
    walls = geo.polygon_segments(poly, closed=True)
    walls = walls[~((np.abs(walls[:, 1] - 4) < 1e-9) & (np.abs(walls[:, 3] - 4) < 1e-9))]  # the exit is open
    c = 2 * H
    f = routing.geodesic_field(walls, ((3.0, 4.0), (4.0, 4.0)), (0.0, 1.0), clearance=c, spacing=H)
    X, Y = f.nodes()
    sel = f.walkable
    px, py = X[sel], Y[sel]
    # analytic: straight up in the vertical leg (x >= 3); round the corner (3, 1) from the horizontal leg
    corner = np.hypot(px - 3.0, py - 1.0) + 3.0
    up = 4.0 - py
    # points of the horizontal leg that see (4, 4) past the corner are left out (the straight path is shorter)
    sees = (px < 3) & (py + (4 - py) * (3 - px) / (4 - px) <= 1.0)
    want = np.where(px >= 3.0, up, corner)
    keep = ~sees
    err = np.abs(f.T[sel][keep] - want[keep])
    assert err.max() < _tol(H, c) and np.median(err) < 2 * H
    # in the horizontal leg far from the corner everybody heads for the corner, not at the exit (through the wall)
    far = (px < 2.0) & keep
    d = f.direction_at(np.column_stack([px[far], py[far]]))
    to_c = np.column_stack([3.0 - px[far], 1.0 - py[far]])
    to_c /= np.hypot(to_c[:, 0], to_c[:, 1])[:, None]
    assert np.min(np.sum(d * to_c, axis=1)) > math.cos(math.radians(6))


def test_door_in_a_wall_is_the_distance_to_the_door():
    L = 5.0
    room = [(L, 2.0), (L, 0.0), (0.0, 0.0), (0.0, L), (L, L), (L, 3.0)]
    walls = geo.polygon_segments(room, closed=False)
    c = 2 * H
    f = routing.geodesic_field(walls, ((L, 2.0), (L, 3.0)), (1.0, 0.0), clearance=c, spacing=H)
    X, Y = f.nodes()
    sel = f.walkable
    px, py = X[sel], Y[sel]
    # the door shrunk by the clearance at its jambs
    want = np.hypot(L - px, np.maximum(0.0, np.abs(py - 2.5) - (0.5 - c)))
    err = np.abs(f.T[sel] - want)
    assert err.max() < _tol(H, c)
    assert np.median(err) < 2 * H


def _wuppertal():
    from comparison.records.replay import _wuppertal_walls

    return np.array([[*a, *b] for a, b in _wuppertal_walls()], float), ((-0.25, -1.1), (0.25, -1.1)), (0.0, -1.0)


def _old_rule(p, door, outward, r, look=0.5):
    (x1, y1), (x2, y2) = door
    c = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
    u = np.array([x2 - x1, y2 - y1]) / math.hypot(x2 - x1, y2 - y1)
    n = np.asarray(outward)
    lat = np.clip((p - c) @ u, -(0.25 - r), 0.25 - r)
    aim = c + lat[:, None] * u + look * n
    d = aim - p
    return d / np.hypot(d[:, 0], d[:, 1])[:, None]


def _aims_into_a_wall(p, e, walls, *, ahead=0.3, keep=0.5 * 0.175):
    """A person at p heading along e aims into a wall if the step ahead crosses a wall or ends
    closer to one than ``keep`` (half the field's clearance)."""
    q = p + ahead * e
    cross = np.zeros(len(p), bool)
    for x1, y1, x2, y2 in walls:
        d1 = (x2 - x1) * (p[:, 1] - y1) - (y2 - y1) * (p[:, 0] - x1)
        d2 = (x2 - x1) * (q[:, 1] - y1) - (y2 - y1) * (q[:, 0] - x1)
        d3 = (q[:, 0] - p[:, 0]) * (y1 - p[:, 1]) - (q[:, 1] - p[:, 1]) * (x1 - p[:, 0])
        d4 = (q[:, 0] - p[:, 0]) * (y2 - p[:, 1]) - (q[:, 1] - p[:, 1]) * (x2 - p[:, 0])
        cross |= (d1 * d2 < 0) & (d3 * d4 < 0)
    return cross | (routing.wall_distance(q[:, 0], q[:, 1], walls) < keep)


def test_nobody_aims_into_a_wall_in_the_wuppertal_entrance():
    walls, door, outward = _wuppertal()
    f = routing.geodesic_field(walls, door, outward, clearance=0.175, spacing=0.05)
    # a fine sample (2 cm) of the room and the bottleneck, every point a clearance from the walls
    g = np.arange(-2.8, 2.8, 0.02)
    X, Y = np.meshgrid(g, np.arange(-1.09, 6.9, 0.02))
    p = np.column_stack([X.ravel(), Y.ravel()])
    inside = (p[:, 1] >= 0) | (np.abs(p[:, 0]) < 0.25)
    p = p[inside & (routing.wall_distance(p[:, 0], p[:, 1], walls) >= 0.175)]
    assert len(p) > 50_000
    e = f.direction_at(p)
    assert np.all(np.hypot(e[:, 0], e[:, 1]) > 0.999)
    assert not np.any(_aims_into_a_wall(p, e, walls))
    # the old rule (aim at the far end of the bottleneck) does, beside the entrance (the corner people)
    bad = _aims_into_a_wall(p, _old_rule(p, door, outward, 0.215), walls)
    assert bad.sum() > 1000
    beside = (np.abs(p[:, 0]) > 0.5) & (p[:, 1] < 0.4)
    assert bad[beside].mean() > 0.5  # measured 0.65


def test_the_field_refuses_a_clearance_that_closes_the_door():
    walls, door, outward = _wuppertal()
    with pytest.raises(ValueError, match="route_clearance"):
        routing.geodesic_field(walls, door, outward, clearance=0.3, spacing=0.05)


def _l_corridor():
    # a 1.2 m corridor: 6 m along +x, then 4 m up; the exit at the top: the straight line to it runs
    # through the inner wall from anywhere in the first leg
    poly = [(0, 0), (7.2, 0), (7.2, 5.2), (6.0, 5.2), (6.0, 1.2), (0, 1.2)]
    walls = geo.polygon_segments(poly, closed=True)
    return np.array([w for w in walls if not (abs(w[1] - 5.2) < 1e-9 and abs(w[3] - 5.2) < 1e-9)])  # open exit


def test_a_lone_person_walks_round_the_corner_with_the_geodesic():
    walls = _l_corridor()
    door = ((6.0, 5.2), (7.2, 5.2))
    t_exit = {}
    for geodesic in (True, False):
        eff = list(sf.DEFAULT_EFFECTS) + (["geodesic"] if geodesic else [])
        r = sf.run(n_pedestrians=None, walls=walls, door=door, starts=[[0.0, 0.5, 0.6]], radii=[0.22],
                   desired_speed=1.3, duration=60.0, shells=False, effects=eff, A_wall=300.0, B_wall=0.02)
        t_exit[geodesic] = r.exit_times[0] if r.exit_times.size else np.inf
        if geodesic:
            assert r.params["route_clearance"] == pytest.approx(0.2)
            assert r.diagnostics["max_overlap_wall_m"] < 0.02
    f = routing.geodesic_field(walls, door, (0.0, 1.0), clearance=0.2, spacing=0.05)
    t_free = float(f.distance_at(np.array([[0.5, 0.6]]))[0]) / 1.3 + 0.5  # plus the relaxation time tau
    assert t_exit[True] == pytest.approx(t_free, rel=0.15)
    # aiming through the inner wall, the person slides along it (measured 17.4 s against 8.8 s)
    assert t_exit[False] > 1.5 * t_exit[True]


def test_separate_bodies_resolves_overlaps_with_small_moves():
    rng = np.random.default_rng(4)
    walls = geo.polygon_segments([(0, 0), (4, 0), (4, 4), (0, 4)], closed=True)
    p = rng.uniform(0.5, 3.5, (40, 2))
    r = np.full(40, 0.2)
    q = geo.separate_bodies(p, r, walls, gap=0.001)
    d = np.hypot(*(q[:, None, :] - q[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.4 + 0.001 - 2e-4
    assert routing.wall_distance(q[:, 0], q[:, 1], walls).min() >= 0.2 - 2e-4
    # nobody who did not overlap moves far; no move is longer than the overlaps it resolved call for
    assert np.hypot(*(q - p).T).max() < 0.6
    # 60 bodies of 0.4 m cannot fit a 2 m x 2 m room
    small = geo.polygon_segments([(0, 0), (2, 0), (2, 2), (0, 2)], closed=True)
    with pytest.raises(ValueError, match="starts"):
        geo.separate_bodies(rng.uniform(0.5, 1.5, (60, 2)), np.full(60, 0.2), small, max_sweeps=50)


def test_shoulder_diameters_follow_the_published_breadths():
    d = sf.shoulder_diameters(20_000, np.random.default_rng(0))
    sb = sf.SHOULDER_BREADTH
    assert d.min() >= sb["p05_women"] and d.max() <= sb["p95_men"]
    # a 50/50 mixture of N(0.465, 0.028) and N(0.395, 0.024), truncated: mean 0.43 m
    assert d.mean() == pytest.approx(0.43, abs=0.004)
    assert sf.shoulder_diameters(2000, np.random.default_rng(0), max_diameter=0.5).max() <= 0.5
    with pytest.raises(ValueError, match="door_width"):
        sf.shoulder_diameters(3, np.random.default_rng(0), max_diameter=0.3)


def test_directions_converge_at_first_order_in_the_spacing():
    # accuracy against cost: the route field's directions on the Wuppertal entrance against a
    # 1.25 cm reference grid; halving the spacing halves the median angle (measured 4.9, 2.6,
    # 1.3, 0.5 degrees at 0.2, 0.1, 0.05, 0.025 m; benchmarks/social_force.py --route)
    walls, door, outward = _wuppertal()
    ref = routing.geodesic_field(walls, door, outward, clearance=0.15, spacing=0.0125)
    g = np.arange(-2.6, 2.6, 0.04)
    X, Y = np.meshgrid(g, np.arange(-1.05, 6.8, 0.04))
    p = np.column_stack([X.ravel(), Y.ravel()])
    p = p[((p[:, 1] >= 0) | (np.abs(p[:, 0]) < 0.25)) & (routing.wall_distance(p[:, 0], p[:, 1], walls) >= 0.18)]
    e_ref = ref.direction_at(p)
    med = []
    for h in (0.2, 0.1, 0.05):
        e = routing.geodesic_field(walls, door, outward, clearance=0.15, spacing=h).direction_at(p)
        med.append(np.median(np.degrees(np.arccos(np.clip(np.sum(e * e_ref, axis=1), -1, 1)))))
    assert med[0] > med[1] > med[2]
    assert 1.4 < med[0] / med[1] < 2.8 and 1.4 < med[1] / med[2] < 2.8
    assert med[2] < 2.0  # the default spacing: within 2 degrees at the median


def test_a_person_against_the_front_wall_heads_along_it_not_into_it():
    # the stuck people stood at (+-0.87, 0.13): in contact with the front wall (y = 0), inside
    # the band the field does not cover; they take the direction of the nearest walkable node
    walls, door, outward = _wuppertal()
    f = routing.geodesic_field(walls, door, outward, clearance=0.175, spacing=0.05)
    e = f.direction_at(np.array([[0.87, 0.13], [-0.87, 0.13]]))
    assert e[0, 0] < -0.95 and e[1, 0] > 0.95  # along the wall towards the entrance
    assert np.all(e[:, 1] > -0.2)  # at most 12 degrees into the wall (the grid's error near the corner)
