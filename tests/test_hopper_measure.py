"""Hopper measurement fixes (issue 14 section 1): continuous exit times, an initial packing without
overlaps, and an orifice whose clear width is D."""
from __future__ import annotations


import numpy as np
import pytest

from discrete import hopper as hp

SMALL = dict(n_particles=250, width=16.0, transient=1.0, record_shells=False)


def _overlaps(hop) -> tuple[int, float]:
    from scipy.spatial import cKDTree
    pos = np.array([[b.position.x, b.position.y] for b in hop.bodies])
    pairs = np.array(sorted(cKDTree(pos).query_pairs(1.2)))
    d = np.hypot(*(pos[pairs[:, 0]] - pos[pairs[:, 1]]).T)
    gap = d - hop.radii[pairs[:, 0]] - hop.radii[pairs[:, 1]]
    return int((gap < 0).sum()), float(gap.min())


@pytest.mark.parametrize("kw", [dict(n_particles=1200, width=40.0), dict(n_particles=300, width=20.0, f=0.5),
                                dict(n_particles=200, width=12.0, effects=["reinjection"])])
def test_initial_packing_has_no_overlap(kw):
    # issue 14: rows straight above each other 1.0 apart gave 598 overlapping pairs (N = 1200)
    _, hop, _ = hp.build(3.0, **kw)
    n, gmin = _overlaps(hop)
    assert n == 0 and gmin > 0.0
    # and no disk touches a wall: the overlap diagnostic reads 0 at t = 0
    rd = hop.reader
    rd.read()
    assert hop.overlaps(np.zeros((0, 2), dtype=np.uintp)) == (0.0, 0.0)


def test_orifice_clear_gap_is_D():
    D = 2.4
    for f in (1.0, 0.5):
        _, hop, _ = hp.build(D, f=f, n_particles=100, width=12.0)
        a, b = np.asarray(hop.seg_a), np.asarray(hop.seg_b)
        # the two segments ending at the orifice: their rounded ends' surfaces are D apart
        ends = np.r_[a, b]
        at_floor = ends[np.abs(ends[:, 1]) < 1e-12]
        inner = at_floor[np.argsort(np.abs(at_floor[:, 0]))[:2]]
        assert np.ptp(inner[:, 0]) - 2 * hp.WALL_RADIUS == pytest.approx(D)


def test_exit_times_are_continuous():
    # issue 14: back_out = (exit_y - y)/vy was never positive, so every exit time was a read-out time
    # (8.4 % exactly-zero gaps at D = 4); interpolated crossings give distinct, non-zero gaps
    r = hp.run(orifice_width=4.0, duration=12.0, seed=3, **SMALL)
    g = np.diff(r.exit_times)
    assert g.size > 40
    assert np.count_nonzero(g == 0) == 0
    assert np.unique(g).size == g.size
    # and not multiples of the read-out interval
    ro = r.params["dt"] * r.params["check_every"]
    frac = (r.exit_times / ro) % 1.0
    assert np.count_nonzero(np.minimum(frac, 1 - frac) < 1e-9) <= 1


def test_interpolated_exit_time_matches_a_run_read_out_every_step():
    # without re-injection the read-out does not act on the dynamics until a disk leaves (it is then
    # removed below the orifice), so the first exits are the same crossings seen every step or every
    # 5 / 10 steps; the step parabola is exact in free fall (measured: equal to 1e-15); 1e-6 leaves
    # room for a contact inside the jet below the orifice (the linear fall-back)
    kw = dict(orifice_width=4.0, duration=5.0, seed=3, effects=["polydispersity", "restitution"], **SMALL)
    fine = hp.run(check_every=1, **kw).exit_times
    for ce in (5, 10):
        coarse = hp.run(check_every=ce, **kw).exit_times
        n = min(20, fine.size, coarse.size)
        assert n >= 10
        assert np.max(np.abs(coarse[:n] - fine[:n])) < 1e-6


def test_free_fall_crossing_is_exact():
    # a disk falling freely in pymunk (symplectic Euler) through y = exit_y between two read-outs 7
    # steps apart: the kernel's crossing time equals the trajectory's own (the parabola through the
    # step positions, pinned down by stepping on with a tiny dt), to 1e-9
    import pymunk
    from discrete import _hopper_kernels as kern
    dt, ce, exit_y = 0.01, 7, -1.5
    space = pymunk.Space()
    space.gravity = (0.0, -hp.GRAVITY)
    b = pymunk.Body(1.0, float("inf"))
    b.position, b.velocity = (0.0, 0.3), (0.0, -0.7)
    space.add(b, pymunk.Circle(b, 0.5))
    ys, vs = [b.position.y], [b.velocity.y]
    while ys[-1] >= exit_y or len(ys) % ce != 1:
        space.step(dt)
        ys.append(b.position.y)
        vs.append(b.velocity.y)
    ys, vs = np.array(ys), np.array(vs)
    k = int(np.flatnonzero(ys < exit_y)[0])        # first step below: crossed in (k - 1, k) steps
    # in free fall the step positions lie on one parabola: the one through three of them, fitted
    # without assuming the integrator's order, crosses exit_y at the trajectory's crossing time
    tt = dt * np.array([k - 2, k - 1, k])
    c = np.polyfit(tt, ys[k - 2:k + 1], 2)
    assert c[0] == pytest.approx(-0.5 * hp.GRAVITY, rel=1e-6)
    roots = np.roots(c - np.array([0.0, 0.0, exit_y]))
    t_cross = float(roots[(roots > (k - 1) * dt) & (roots < k * dt)][0])
    pos = np.array([[0.0, ys[-1]]])
    vel = np.array([[0.0, vs[-1]]])
    prev = np.array([[0.0, ys[-1 - ce]]])
    gone, back = np.zeros(1, dtype=np.intp), np.zeros(1)
    # (t_now, the orifice-line times per slot, their output: not under test here)
    _, bad, n = kern.scan(pos, vel, prev, np.ones(1, dtype=np.bool_), 5.0, 50.0, 3.0, 0.0, exit_y, 0.05,
                          gone, back, dt * ce, dt, hp.GRAVITY, (len(ys) - 1) * dt, np.full(1, np.nan), np.zeros(1))
    assert n == 1 and bad == 0
    t_now = (len(ys) - 1) * dt
    assert t_now - back[0] == pytest.approx(t_cross, abs=1e-9)
