"""Hard cases of the hopper: each stays inside the walls, finite and balanced, or is refused up front."""
from __future__ import annotations

import math

import numpy as np
import pytest

from discrete import hopper as hp

TINY = dict(n_particles=120, width=10.0, transient=1.0, n_shells=4)


def _sound(r, n0):
    d = r.diagnostics
    assert d["n_outside"] == 0, "a disk centre crossed a wall (tunnelling)"
    assert math.isfinite(d["max_speed"])
    assert d["n_present"] + d["n_exits"] + d["n_removed"] - d["n_injected"] == n0
    assert d["balance"] == 0
    assert d["n_present"] + d["n_reservoir"] == (n0 if "reinjection" in r.params["effects"] else d["n_present"])
    return d


def test_orifice_barely_wider_than_one_disk():
    # D = 1.15 > the largest disk (1.1): the silo clogs, kicks and arch removal restart it
    r = hp.run(orifice_width=1.15, duration=30.0, seed=5, **TINY)
    d = _sound(r, 120)
    assert d["max_penetration"] < 0.15
    assert d["n_clogs"] >= 1
    assert (r.clogs["attempts"] >= 1).all()


def test_orifice_narrower_than_the_largest_disk_runs():
    # D = 1.02: only the smaller disks fit through; still sound
    d = _sound(hp.run(orifice_width=1.02, duration=15.0, seed=6, **TINY), 120)
    assert d["max_penetration"] < 0.15


def test_silo_filled_to_the_brim():
    # as many disks as the initial lattice places below the lid: the injection rows start occupied,
    # exited disks wait in the reservoir until a slot frees up
    D, L, H = 3.0, 10.0, 16.0
    n = hp.fill_capacity(L, 1.0, D / 2, H, 0.55)
    r = hp.run(orifice_width=D, duration=12.0, seed=7, n_particles=n, width=L, height=H, transient=1.0, n_shells=4)
    d = _sound(r, n)
    assert d["n_exits"] > 0 and d["max_penetration"] < 0.15
    with pytest.raises(hp.HopperError, match="n_particles"):
        hp.validate_params(D, 1.0, 0, None, dict(n_particles=n + 1, width=L, height=H))


def test_injection_never_overlaps():
    # a slot is free only if no centre is closer than 2 r_max + gap: a disk at exactly that distance
    # (contact with the largest injected disk, no overlap) leaves it free, one 0.01 closer does not
    p, hop, _ = hp.build(3.0, **TINY)
    slot = hop.slots[0]
    reach = 2 * p["r_max"] + hp.FREE_GAP
    pos = np.array([[slot[0] + reach, slot[1]], [slot[0] - 100, 0.0]])
    present = np.array([True, True])
    assert 0 in hop.free_slots(pos, present)
    pos[0, 0] -= 0.01
    assert 0 not in hop.free_slots(pos, present)
    # slots are far enough apart that two disks injected at once do not touch
    d = np.hypot(*(hop.slots[:, None, :] - hop.slots[None, :, :]).transpose(2, 0, 1))
    assert d[~np.eye(len(d), dtype=bool)].min() >= 2 * p["r_max"]


def test_saturated_injection_into_contact():
    # a wide orifice in a narrow silo: exits outpace the free slots, disks are injected onto the
    # pile's surface (into contact); overlaps stay bounded
    r = hp.run(orifice_width=6.0, duration=15.0, seed=8, n_particles=200, width=10.0, transient=1.0,
               n_shells=4, inject_rows=2)
    d = _sound(r, 200)
    assert d["max_penetration"] < 0.15


@pytest.mark.parametrize("e", [0.0, 1.0])
def test_restitution_limits(e):
    r = hp.run(orifice_width=3.0, duration=15.0, seed=9, effects=["restitution", "polydispersity", "reinjection"],
               restitution=e, **TINY)
    d = _sound(r, 120)
    assert d["n_exits"] > 0
    # elastic disks under gravity: speed bounded by the free fall over the container plus the injection speed
    assert d["max_speed"] < math.sqrt(2 * r.params["height"]) + r.params["inject_speed"] + 2.0


def test_n5000_short_run():
    r = hp.run(orifice_width=8.0, duration=3.0, seed=10, n_particles=5000, width=80.0, transient=2.5)
    d = _sound(r, 5000)
    assert d["n_exits"] > 0 and d["max_penetration"] < 0.15


def test_largest_allowed_time_step():
    keys = dict(TINY, dt=0.02, check_every=5)
    r = hp.run(orifice_width=3.0, duration=15.0, seed=11, **keys)
    d = _sound(r, 120)
    assert d["max_penetration"] < 0.3
    with pytest.raises(hp.HopperError, match="dt"):
        hp.run(orifice_width=3.0, duration=1.0, seed=0, **dict(keys, dt=0.0201))
    # a tall container makes the free fall too fast for dt = 0.02: refused before any work
    with pytest.raises(hp.HopperError, match="dt: 0.02 lets the fastest disk"):
        hp.validate_params(3.0, 1.0, 0, None, dict(keys, height=100.0))


@pytest.mark.parametrize("kwargs, needle", [
    (dict(orifice_width=-1.0), "orifice_width"),
    (dict(orifice_width="6"), "orifice_width"),
    (dict(orifice_width=float("nan")), "orifice_width"),
    (dict(duration=0.0), "duration"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(effects=["magic"]), "effects"),
    (dict(effects="friction"), "effects"),
    (dict(dt=0.05), "dt"),
    (dict(iterations=0), "iterations"),
    (dict(n_particles=2.5), "n_particles"),
    (dict(width=5.0), "width"),
    (dict(spatial_index="grid"), "spatial_index"),
    (dict(record_shells=1), "record_shells"),
    (dict(dt_s=0.01), "dt_s"),
    (dict(foo=1), "foo"),
    (dict(f=0.1), "f"),
])
def test_bad_input_refused_before_work(kwargs, needle, monkeypatch):
    base = dict(orifice_width=6.0, duration=1.0, seed=0)
    base.update(kwargs)
    monkeypatch.setattr(hp, "_Hopper", None)  # any work would fail with a TypeError, not HopperError
    with pytest.raises(hp.HopperError, match=needle):
        hp.run(**base)


def test_free_slots_grid_matches_brute_force():
    p, hop, _ = hp.build(3.0, **TINY)
    rng = np.random.default_rng(0)
    lo, hi = hop.slots.min(0) - 1.5, hop.slots.max(0) + 1.5
    pos = rng.uniform(lo, hi, size=(60, 2))
    present = rng.random(60) < 0.8
    reach = 2 * p["r_max"] + hp.FREE_GAP
    d2 = ((hop.slots[:, None, :] - pos[present][None, :, :]) ** 2).sum(-1)
    np.testing.assert_array_equal(hop.free_slots(pos, present), np.flatnonzero(d2.min(1) >= reach ** 2))
