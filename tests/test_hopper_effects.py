"""Hopper effects on/off: what each switches, and physics checks of the material rules."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import hopper as hp

TINY = dict(n_particles=120, width=10.0, transient=1.0, n_shells=4)


def test_polydispersity():
    _, mono, _ = hp.build(3.0, effects=["reinjection"], **TINY)
    assert np.all(mono.radii == 0.5)
    _, poly, _ = hp.build(3.0, effects=["polydispersity"], **TINY)
    assert 0.45 <= poly.radii.min() < 0.47 and 0.53 < poly.radii.max() <= 0.55
    assert abs(poly.radii.mean() - 0.5) < 0.01  # mean diameter d = 1 (n = 120: sd of mean 0.003)


def test_friction_switch():
    _, off, _ = hp.build(3.0, effects=[], **TINY)
    assert all(s.friction == 0.0 for s in off.shapes)
    assert all(math.isinf(b.moment) for b in off.bodies)  # no rotation at all without friction
    _, on, _ = hp.build(3.0, effects=["friction"], friction=0.5, **TINY)
    assert all(s.friction == pytest.approx(math.sqrt(0.5)) for s in on.shapes)
    for _ in range(300):
        on.space.step(0.01)
    assert max(abs(b.angular_velocity) for b in on.bodies) > 1e-3


def _bounce(e: float) -> float:
    """Drop one disk of the model's material on the flat bottom; rebound / impact speed."""
    _, hop, _ = hp.build(3.0, effects=["restitution"], restitution=e, **TINY)
    keep = hop.bodies[0]
    for b, s in zip(hop.bodies[1:], hop.shapes[1:]):
        hop.space.remove(b, s)
    keep.position, keep.velocity = (3.5, 2.0), (0.0, 0.0)
    v_in = v_out = 0.0
    for _ in range(400):
        vy = keep.velocity.y
        hop.space.step(0.01)
        if vy < 0 <= keep.velocity.y:
            v_in, v_out = -vy, keep.velocity.y
            break
    return v_out / v_in


@pytest.mark.parametrize("e", [0.25, 0.5, 0.81])
def test_pair_restitution_is_e(e):
    # each shape (disk and wall) gets sqrt(e); pymunk multiplies them, so the pair restitution is e.
    # One contact step: rebound speed = e * impact speed up to the gravity of one step (g dt / v ~ 0.5 %)
    assert _bounce(e) == pytest.approx(e, abs=0.02)


def test_restitution_off_is_inelastic():
    _, hop, _ = hp.build(3.0, effects=[], **TINY)
    assert all(s.elasticity == 0.0 for s in hop.shapes)


def test_reinjection_off_drains():
    r = hp.run(orifice_width=4.0, duration=12.0, seed=1, effects=["polydispersity"], **TINY)
    d = r.diagnostics
    assert d["n_injected"] == 0 and d["n_present"] == 120 - d["n_exits"] - d["n_removed"]
    assert d["n_exits"] > 60


def test_unclogging_off_never_kicks():
    r = hp.run(orifice_width=1.3, duration=25.0, seed=2, effects=["polydispersity", "reinjection"], **TINY)
    assert len(r.clogs) >= 1
    assert (r.clogs["attempts"] == 0).all() and set(r.clogs["method"]) <= {"spontaneous", "open"}
    assert r.diagnostics["n_removed"] == 0


def test_unclogging_on_restarts_flow():
    r = hp.run(orifice_width=1.3, duration=25.0, seed=2, **TINY)
    closed = r.clogs[r.clogs["method"] != "open"]
    assert len(closed) >= 1 and (closed["attempts"] >= 1).all()
    assert set(closed["method"]) <= {"kick", "removal"}


def test_rate_feed_limits_injection():
    r = hp.run(orifice_width=5.0, duration=10.0, seed=3, feed="rate", q_in=4.0, **TINY)
    d = r.diagnostics
    # D = 5 drains ~10 disks per time unit > q_in: from the first exit on the reservoir is never
    # empty, so injections = q_in * (t_end - t_first) up to the credit cap of one disk
    expected = 4.0 * (10.0 - r.exit_times[0])
    assert expected - 1.5 <= d["n_injected"] <= expected + 1.5
    assert d["balance"] == 0
