"""Longer hopper runs (slow-marked): flow rate against the measured anchor and the 2D Beverloo law,
and the clogging scene's avalanches."""
from __future__ import annotations

import numpy as np
import pytest

from discrete import hopper as hp

pytestmark = pytest.mark.slow


def _W(D, seed, duration=50.0, transient=10.0):
    r = hp.run(orifice_width=D, duration=duration, seed=seed, transient=transient, record_shells=False)
    assert r.diagnostics["balance"] == 0 and r.diagnostics["n_outside"] == 0
    assert r.diagnostics["n_clogs"] == 0
    return r.diagnostics["flow_rate"], r


def test_flow_rate_at_D6_matches_the_measured_anchor():
    # notes/granular.md 1.6 (prototype, same settings, 100 units): W(6) = 14.61. Over 40 units the
    # count has a relative sd of ~2-3 % (block estimates); allow 8 %.
    W, r = _W(6.0, seed=61)
    assert W == pytest.approx(14.61, rel=0.08)
    assert r.diagnostics["max_penetration"] < 0.1


def test_beverloo_three_halves():
    # 2D Beverloo W = C (D - k)^(3/2): W^(2/3) is linear in D; k in [0.3, 1.5] and C in [1.0, 1.4]
    # (notes' ranges for these disks, C = 1.23, k = 0.83 measured by the prototype)
    Ds = np.array([3.0, 5.0, 8.0])
    W = np.array([_W(D, seed=70 + i)[0] for i, D in enumerate(Ds)])
    y = W ** (2 / 3)
    slope, icpt = np.polyfit(Ds, y, 1)
    resid = y - (slope * Ds + icpt)
    assert np.max(np.abs(resid)) < 0.05 * y.mean()
    C, k = slope ** 1.5, -icpt / slope
    assert 1.0 <= C <= 1.4 and 0.3 <= k <= 1.5


def test_clogging_scene_has_avalanches():
    from comparison.runs.runner import load_scene
    from comparison.models import hopper as adapter
    cfg = load_scene("hopper_clog")
    res = adapter.run(cfg, seed=81, progress=lambda f, m="": None)
    s = res.summary
    assert s["balance"] == 0 and s["n_outside"] == 0
    assert s["n_clogs"] >= 5 and s["n_avalanches"] >= 5
    clogs = res.tables["clogs"]
    assert (clogs["attempts"][clogs["method"] != "open"] >= 1).all()
