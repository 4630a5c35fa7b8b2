"""Units fitted with the law (issue 23, item 3): the model's free speed lam = v0/v_exit and rho_max as
parameters, with profile intervals; the measured units as the nested special case, compared held out."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from _calibrate_records import assert_gradient_matches_differences

from comparison.calibrate import units_fit as uf

TRUTH = {"a": 0.5, "c": -1.0, "beta": 2.0, "a_jam": -2.0, "lam": 4.0, "rho_fac": 1.25}


def _rows(truth=TRUTH, *, n_rows=12_000, seed=0, r0=3.0, rho_meas=1.0):
    """Transitions drawn from the units observation model, written out here independently of
    units_fit: P1 = p(fill, r/r0) q_inner m, P = 1 - (1 - P1)^lam, p = X/(1+X), X = x^c (e^a v^beta + e^a_jam)."""
    rng = np.random.default_rng(seed)
    shell = rng.integers(1, 9, n_rows)
    r = r0 + shell - 1.0
    area = np.pi * r
    area_in = np.where(shell == 1, np.pi * r0 ** 2 / 2, np.pi * (r - 1.0))
    rho = rng.uniform(0.1, 1.2, n_rows) * rho_meas
    n = np.maximum(1, np.round(rho * area)).astype(int)
    rho = n / area
    n_in = np.round(rng.uniform(0.0, 1.2, n_rows) * rho_meas * area_in).astype(int)
    rho_in = n_in / area_in
    rm = truth["rho_fac"] * rho_meas
    fill = np.minimum(rho / rm, 1.0)
    v = np.where(fill < 1, 1 / fill - 1, 0.0)
    x = r / r0
    X = x ** truth["c"] * (math.exp(truth["a"]) * v ** truth["beta"] + math.exp(truth["a_jam"]))
    p = X / (1 + X)
    q = np.clip(1 - rho_in / rm, np.minimum(0.5 / (rm * area_in), 1), 1)
    m = np.minimum(1.0, rm * area_in / n)
    P = 1 - (1 - p * q * m) ** truth["lam"]
    moved = rng.binomial(n, P)
    t = np.repeat(np.arange(n_rows // 8), 8)[:n_rows].astype(float)
    df = pd.DataFrame({"t": t, "shell": shell, "r": r, "area": area, "n": n, "moved": moved, "density": rho,
                       "n_inner": n_in, "density_inner": rho_in})
    return uf.units_table(df, rho_max=rho_meas, r0=r0, dr=1.0)


@pytest.mark.parametrize("law", ["free", "paper", "logistic", "logistic_r0", "power_r0"])
def test_gradient_matches_finite_differences(law):
    g = uf.prepare_units(_rows(n_rows=2000, seed=1))
    L = uf.LAWS[law]
    z = np.array([0.3 * (i + 1) / max(1, len(L.names)) for i in range(len(L.names))] + [math.log(3.0), math.log(1.1)])
    if law == "paper":
        z[:3] = [math.log(2.0), math.log(0.05), math.log(0.5)]
    if law == "power_r0":
        z[0] = 0.8
    assert_gradient_matches_differences(L, g, z)


def _near(f, k, v, widen=2.0):
    """v within ``widen`` times the 95 % profile interval's half-width of the MLE, on each side."""
    lo, hi = f.ci[k]
    m = f.parameters[k]
    return lo is not None and hi is not None and m - widen * (m - lo) <= v <= m + widen * (hi - m)


def test_round_trip_recovers_the_units_and_the_law():
    f = uf.fit_units(_rows(n_rows=8000), law="logistic_r0", profile=("c", "beta", "lam", "rho_fac"))
    assert f.free_units == ("lam", "rho_fac")
    for k in ("c", "beta", "lam", "rho_fac"):
        assert _near(f, k, TRUTH[k]), (k, f.describe(k))
    for k in ("a", "a_jam"):
        assert f.parameters[k] == pytest.approx(TRUTH[k], abs=0.3)
    assert f.identified["lam"] and f.identified["rho_fac"] and not f.on_bound
    assert "lam" in f.to_dict()["text"]


def test_measured_units_are_the_nested_case_and_lose_held_out():
    train, held = _rows(seed=2, n_rows=6000), _rows(seed=3, n_rows=3000)
    free = uf.heldout_units(train, held, law="logistic_r0")
    measured = uf.heldout_units(train, held, law="logistic_r0", free_units=())
    assert measured["fit"].parameters["lam"] == 1.0 and measured["fit"].parameters["rho_fac"] == 1.0
    assert free["per_row"] > measured["per_row"] + 0.05
    # rows made at the measured units: the nested model is as good held out, and lam's MLE sits at its bound 1
    truth1 = dict(TRUTH, lam=1.0, rho_fac=1.0)
    tr1, ho1 = _rows(truth1, seed=4, n_rows=6000), _rows(truth1, seed=5, n_rows=3000)
    f1 = uf.fit_units(tr1, law="logistic_r0", profile=("lam",))
    assert f1.ci["lam"][0] is None and not f1.identified["lam"]  # the profile runs into lam's bound 1
    a = uf.heldout_units(tr1, ho1, law="logistic_r0")
    b = uf.heldout_units(tr1, ho1, law="logistic_r0", free_units=())
    assert abs(a["per_row"] - b["per_row"]) < 0.01


def test_a_pooled_table_of_two_widths_shares_the_law_in_r_over_r0():
    t3 = _rows(seed=6, r0=3.0, n_rows=6000).assign(record="D=6")
    t5 = _rows(seed=7, r0=5.0, n_rows=6000, rho_meas=1.1).assign(record="D=10")
    f = uf.fit_units(pd.concat([t3, t5], ignore_index=True), law="logistic_r0", profile=("c", "lam", "rho_fac"))
    for k in ("c", "lam", "rho_fac"):
        assert _near(f, k, TRUTH[k]), (k, f.describe(k))


def test_bad_input_is_named():
    df = _rows(n_rows=200)
    with pytest.raises(ValueError, match="law"):
        uf.fit_units(df, law="cubic")
    with pytest.raises(ValueError, match="free_units"):
        uf.fit_units(df, free_units=("v0",))
    with pytest.raises(ValueError, match="missing columns"):
        uf.fit_units(df.drop(columns="rho_meas"))
    with pytest.raises(ValueError, match="rho_max"):
        uf.units_table(df, rho_max=0.0, r0=1.0, dr=1.0)
