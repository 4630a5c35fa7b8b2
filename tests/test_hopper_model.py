"""The pymunk hopper (discrete.hopper): flow, invariants, balance, determinism (small, fast runs)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from comparison.columns import ESCAPE_EVENT_COLUMNS, SHELL_OCCUPANCY_COLUMNS, TRANSITION_COLUMNS
from discrete import hopper as hp

# A small flowing silo: N = 250 disks, width 16 d, D = 4 d.
SMALL = dict(n_particles=250, width=16.0, transient=2.0, n_shells=8)


@pytest.fixture(scope="module")
def flowing():
    return hp.run(orifice_width=4.0, duration=12.0, seed=3, **SMALL)


def test_tables_have_documented_columns(flowing):
    r = flowing
    assert tuple(r.events.columns) == ESCAPE_EVENT_COLUMNS
    assert tuple(r.shells.columns) == SHELL_OCCUPANCY_COLUMNS
    assert tuple(r.transitions.columns) == TRANSITION_COLUMNS
    assert tuple(r.clogs.columns) == hp.CLOG_COLUMNS
    assert np.array_equal(r.exit_times, r.events["t"].to_numpy())
    json.dumps(r.params)  # resolved parameters are JSON-able


def test_flowing_silo_flows_at_a_beverloo_rate(flowing):
    # 2D Beverloo W = C (D - k)^1.5 with C in [1.0, 1.4], k in [0.3, 1.5] (notes 1.6, ranges not fitted
    # here) gives W in [4.0, 10.0] at D = 4; a small silo of width 16 = 4 D is inside Mankoc's L > 2.5 D.
    W = flowing.diagnostics["flow_rate"]
    assert 1.0 * (4 - 1.5) ** 1.5 <= W <= 1.4 * (4 - 0.3) ** 1.5
    assert flowing.diagnostics["n_clogs"] == 0


def test_invariants(flowing):
    d = flowing.diagnostics
    assert d["balance"] == 0
    assert d["n_present"] + d["n_exits"] + d["n_removed"] - d["n_injected"] == 250
    assert d["n_outside"] == 0
    assert np.isfinite(d["max_speed"]) and d["max_speed"] < 15.0
    # impulse solver with slop 0.01: overlaps of a few hundredths of d (notes 1.4: max 0.01-0.03 d)
    assert 0.0 < d["max_penetration"] < 0.1
    assert np.all(np.diff(flowing.exit_times) >= 0)
    assert flowing.events["particle"].is_unique  # a re-injected disk gets a new particle id


def test_same_seed_same_exit_times(flowing):
    again = hp.run(orifice_width=4.0, duration=12.0, seed=3, **SMALL)
    assert np.array_equal(again.exit_times, flowing.exit_times)
    other = hp.run(orifice_width=4.0, duration=12.0, seed=4, **SMALL)
    assert not np.array_equal(other.exit_times[:50], flowing.exit_times[:50])
