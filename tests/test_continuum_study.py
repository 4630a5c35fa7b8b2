"""Study and figures: the accuracy table, order fit and cheapest-scheme logic, Fig. 1 drawing."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import continuum as C
import comparison.studies.continuum as S


def test_accuracy_table_small_and_orders():
    t = S.accuracy_table("quick", schemes={"godunov": C.Scheme("godunov"), "wb": C.Scheme("wb")}, sizes=[40, 80, 160])
    assert set(t.columns) >= {"scheme", "case", "n_cells", "dr", "seconds", "steps", "error", "error_over_dr",
                              "mass_balance"}
    assert len(t) == 2 * 3 * 3
    assert np.all(t["seconds"] > 0) and np.all(np.abs(t["mass_balance"]) < 1e-12)
    o = S.observed_orders(t).set_index(["scheme", "case"])["order"]
    # godunov steady: first order (numerics §2.3: 1.00); wb vs cell averages: 2 (midpoint rule)
    assert 0.9 < o[("godunov", "steady")] < 1.1
    assert 1.8 < o[("wb", "steady")] < 2.2
    # the smooth transient: first order for both first-order schemes (self-convergence)
    assert 0.8 < o[("godunov", "transient")] < 1.2 and 0.8 < o[("wb", "transient")] < 1.2
    # godunov's shock error is a fixed fraction of a cell (first order); <= 1 dr
    g = t[(t["scheme"] == "godunov") & (t["case"] == "shock")]
    assert np.all(g["error_over_dr"] <= 1.0)


def test_cheapest_interpolates_and_flags_extrapolation():
    t = pd.DataFrame({
        "scheme": ["a"] * 3 + ["b"] * 3, "case": "steady", "n_cells": [10, 20, 40] * 2,
        "seconds": [1.0, 4.0, 16.0, 2.0, 8.0, 32.0], "error": [1e-2, 5e-3, 2.5e-3, 1e-3, 2.5e-4, 6.25e-5],
    })
    c = S.cheapest(t, "steady", [5e-3, 1e-4, 1e-6]).set_index("target")
    assert c.loc[5e-3, "a [s]"] == pytest.approx(4.0)  # a measured point
    assert c.loc[5e-3, "cheapest"] == "b" and c.loc[5e-3, "b [s]"] == 2.0  # b already below at N = 10
    # b: error ~ N^-2, seconds ~ N^2 -> seconds ~ 1/error; interpolate between 2.5e-4 and 6.25e-5 in log-log
    assert c.loc[1e-4, "b [s]"] == pytest.approx(8.0 * (2.5e-4 / 1e-4), rel=1e-9)
    assert bool(c.loc[1e-6, "b extrapolated"]) and not bool(c.loc[1e-4, "b extrapolated"])
    # extrapolation: order 2, cost ~ N^2, so seconds ~ 32 * (6.25e-5 / 1e-6)
    assert c.loc[1e-6, "b [s]"] == pytest.approx(32.0 * 6.25e-5 / 1e-6, rel=1e-9)


def test_fig1_and_accuracy_figures(tmp_path):
    from figures.accuracy_continuum import draw_accuracy
    from figures.fig1 import draw_fig1, draw_fig1a, draw_fig1b
    _, a = S.run_scene("fig1a", "grid.n_cells=40")
    _, b = S.run_scene("fig1b", "grid.n_cells=40", "output.n_shock_times=9")
    p = draw_fig1(a.tables["profile"], a.tables["stationary"], b.tables["profile"], b.tables["stationary"],
                  b.tables["shock"], tmp_path / "f.png")
    assert p.stat().st_size > 10_000
    assert draw_fig1a(a.tables["profile"], a.tables["stationary"], tmp_path / "a.png").exists()
    assert draw_fig1b(b.tables["profile"], b.tables["stationary"], b.tables["shock"], tmp_path / "b.png").exists()
    t = pd.DataFrame({"scheme": ["x", "x"], "case": ["steady", "steady"], "n_cells": [10, 20],
                      "seconds": [1e-3, 4e-3], "error": [1e-3, 5e-4]})
    assert draw_accuracy(t, tmp_path / "acc.png").exists()


@pytest.mark.slow
def test_reproduce_quick(tmp_path):
    sec = S.reproduce(tmp_path, scale="quick", seed=0)
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    s = sec.summary
    assert s["fig1a_residual"] < 1e-12 and abs(s["fig1a_mass_balance"]) < 1e-12
    assert s["fig1b_shock_error_max_over_dr"] <= 1.0
    assert s["fig1b_R8_theory"] == pytest.approx(2.24110, abs=1e-5)
    assert 0.9 < s["orders"]["godunov/steady"] < 1.1
    assert 1.8 < s["orders"]["muscl-mc-rk2/steady"] < 2.2
