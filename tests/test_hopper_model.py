"""The pymunk hopper (discrete.hopper): flow, invariants, balance, determinism (small, fast runs)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from comparison.columns import ESCAPE_EVENT_COLUMNS, ORIFICE_TIME, SHELL_OCCUPANCY_COLUMNS, TRANSITION_COLUMNS
from discrete import hopper as hp

# A small flowing silo: N = 250 disks, width 16 d, D = 4 d.
SMALL = dict(n_particles=250, width=16.0, transient=2.0, n_shells=8)


@pytest.fixture(scope="module")
def flowing():
    return hp.run(orifice_width=4.0, duration=12.0, seed=3, **SMALL)


def test_tables_have_documented_columns(flowing):
    r = flowing
    assert tuple(r.events.columns) == ESCAPE_EVENT_COLUMNS + (ORIFICE_TIME,)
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


def test_same_seed_same_exit_times_in_a_fresh_process():
    # body ids are pointers and differ between processes; the slot map and pymunk's order must not
    import subprocess
    import sys
    code = ("import numpy as np; from discrete import hopper as hp; "
            "r = hp.run(orifice_width=4.0, duration=6.0, seed=3, record_shells=False, "
            "n_particles=250, width=16.0, transient=2.0); print(repr(r.exit_times.tolist()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    here = hp.run(orifice_width=4.0, duration=6.0, seed=3, record_shells=False, n_particles=250, width=16.0,
                  transient=2.0)
    assert eval(out.stdout) == here.exit_times.tolist()


def test_wedge_hopper_shell_areas_and_walls():
    # f = 0.5: walls from the orifice edges (+-r0, 0) at alpha = 45 deg. A circle of radius r about the
    # orifice centre meets a wall at theta(r) = f pi/2 + asin(r0 sin(alpha) / r) from the vertical, so
    # the shell area is the integral of 2 theta(r) r dr (-> f pi r dr, the paper's A(r), for r >> r0)
    r0, f = 1.5, 0.5
    r = hp.run(orifice_width=2 * r0, duration=8.0, seed=2, f=f, n_particles=200, width=20.0, transient=1.0,
               n_shells=8)
    d = r.diagnostics
    assert d["n_outside"] == 0 and d["balance"] == 0 and d["n_exits"] > 0
    sh = r.shells[r.shells["t"] == r.shells["t"].iloc[0]].set_index("shell")
    # the recorded areas are the shell's disks' Voronoi cells (issue 14); the container's shell
    # areas come from the hopper's domain polygon
    from discrete.extraction import ShellGeometry

    _, hop, _ = hp.build(2 * r0, seed=2, f=f, n_particles=200, width=20.0, n_shells=8)
    geo = ShellGeometry(center=(0.0, 0.0), inward=(0.0, -1.0), r0=r0, dr=1.0, n_shells=8, domain=hop.domain())
    alpha = (1 - f) * np.pi / 2
    for k in (2, 4, 6):  # shells inside the wedge part (its walls reach y = 8.5 at x = +-10)
        rr = np.linspace(sh.loc[k, "r"], sh.loc[k, "r"] + 1.0, 2001)
        theta = f * np.pi / 2 + np.arcsin(r0 * np.sin(alpha) / rr)
        exact = np.trapezoid(2 * theta * rr, rr)
        assert geo.areas[k] == pytest.approx(exact, rel=0.02)
        assert sh.loc[k, "area"] > 0  # cells of disks at the free surface may reach beyond the shell


def test_params_are_resolved():
    p = hp.validate_params(6.0, 10.0, 0, None, {})
    assert p["effects"] == sorted(hp.DEFAULT_EFFECTS)
    assert p["height"] > 0 and p["dt_s"] == pytest.approx(0.25)
    p = hp.validate_params(6.0, 10.0, 0, None, {"dt_s": 0.33})
    assert p["dt_s"] == pytest.approx(0.35)  # a whole number of read-outs (0.05)


def test_progress_between_chunks_and_interrupt():
    calls = []

    def progress(frac, msg=""):
        calls.append(frac)
        if len(calls) == 3:
            raise KeyboardInterrupt  # what Ctrl-C does inside a chunk: the run stops, no result

    with pytest.raises(KeyboardInterrupt):
        hp.run(orifice_width=4.0, duration=10.0, seed=0, chunk_steps=100, progress=progress, **SMALL)
    assert calls[0] == 0.0 and 0 < calls[1] < calls[2] < 1
    assert calls[2] == pytest.approx(0.2)  # 2 chunks of 100 steps of 1000


def test_avalanche_sizes_count_exits_between_clogs():
    import pandas as pd
    t = np.array([1.0, 2.0, 3.0, 10.0, 11.0, 20.0, 21.0])
    clogs = pd.DataFrame({"start": [3.0, 11.0], "duration": [7.0, 9.0], "attempts": [1, 2],
                          "method": ["kick", "kick"], "removed": [0, 0]})
    # clog 1 starts at the exit t = 3 and ends at the exit t = 10; the exits after the last clog
    # (20, 21) are an open avalanche
    assert hp.avalanche_sizes(t, clogs).tolist() == [3, 2]
    assert hp.avalanche_sizes(t, clogs.iloc[:0]).size == 0
