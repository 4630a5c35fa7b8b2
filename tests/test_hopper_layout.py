"""pymunk.batch layout: queried (7.4) or known (7.3), verified with sentinel values; rows by BODY_ID."""
from __future__ import annotations

import numpy as np
import pymunk
import pytest

from discrete import _hopper_batch as hb

F = hb.F


@pytest.mark.parametrize("flags", [F.POSITION | F.VELOCITY, F.POSITION | F.ANGLE,
                                   F.POSITION | F.ANGLE | F.VELOCITY | F.ANGULAR_VELOCITY | F.FORCE | F.TORQUE])
def test_layout_verified(flags):
    offsets, stride = hb.body_layout(flags)
    assert stride == sum(hb.FIELD_SIZES[n] for n in offsets)
    hb.verify_layout(flags, offsets, stride)  # does not raise


def test_wrong_layout_fails_loudly():
    # the 7.3.1 <-> 7.4.0 difference: POSITION|ANGLE is [x, y, angle] in 7.3.1 and [angle, x, y] in 7.4.0
    offsets, stride = hb.body_layout(F.POSITION | F.ANGLE)
    swapped = {"POSITION": 1, "ANGLE": 0} if offsets["POSITION"] == 0 else {"POSITION": 0, "ANGLE": 2}
    with pytest.raises(hb.BatchLayoutError, match="packing changed"):
        hb.verify_layout(F.POSITION | F.ANGLE, swapped, stride)


def _space(n):
    space = pymunk.Space()
    space.add(pymunk.Segment(space.static_body, (-10, 0), (10, 0), 0.05))  # static body gets a row
    bodies = []
    for i in range(n):
        b = pymunk.Body(1.0, float("inf"))
        b.position = (float(i), 1.0 + i)
        b.velocity = (0.5 * i, -float(i))
        space.add(b, pymunk.Circle(b, 0.5))
        bodies.append(b)
    return space, bodies


def test_reader_maps_rows_by_id_and_remaps_after_removal():
    space, bodies = _space(6)
    r = hb.BodyReader(space, bodies)
    present = r.read()
    assert present.all()
    np.testing.assert_array_equal(r.pos, [[b.position.x, b.position.y] for b in bodies])
    np.testing.assert_array_equal(r.vel, [[b.velocity.x, b.velocity.y] for b in bodies])
    # remove and re-add bodies: native order changes, slots must not
    space.remove(bodies[1], *bodies[1].shapes)
    space.remove(bodies[4], *bodies[4].shapes)
    bodies[1].position = (42.0, 43.0)
    r.read()
    assert r.remaps == 2 and list(np.flatnonzero(~r.present)) == [1, 4]
    space.add(bodies[1], *bodies[1].shapes)
    r.read()
    assert list(np.flatnonzero(~r.present)) == [4]
    np.testing.assert_array_equal(r.pos[1], [42.0, 43.0])
    np.testing.assert_array_equal(r.pos[5], [5.0, 6.0])


def test_min_contact_distance_reads_overlap():
    space = pymunk.Space()
    a, b = pymunk.Body(1, float("inf")), pymunk.Body(1, float("inf"))
    a.position, b.position = (0, 0), (0.9, 0)
    space.add(a, pymunk.Circle(a, 0.5), b, pymunk.Circle(b, 0.5))
    assert hb.min_contact_distance(space) == float("inf")  # no step yet, no arbiters
    space.step(1e-6)
    assert hb.min_contact_distance(space) == pytest.approx(-0.1, abs=1e-3)


def test_contact_pairs_and_slots():
    space, bodies = _space(3)
    bodies[2].position = (0.8, 1.0)  # overlaps body 0 at (0, 1) by 0.2
    space.step(1e-6)
    r = hb.BodyReader(space, bodies)
    pairs = hb.contact_pairs(space)
    slots = r.slots_of(pairs)
    assert sorted(map(sorted, slots.tolist())) == [[0, 2]]
    assert r.slots_of(np.array([space.static_body.id], dtype=np.uintp)).tolist() == [-1]
