"""The free speed scaled with the width (issue 23, item 4): ``free + lam_D`` (p = 1, lam = lam_D D / dr)
against the width-independent ``free + lam``, on records made by the shell model itself whose free speed
was set proportional to the width by hand (``run_cells`` with lam = LAM_D x 2 r0 / dr substeps: a
different route than the fit's one-interval closure and than ``lam_for``)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import cells as cl
from comparison.calibrate import transfer as tf
from comparison.calibrate import units_fit as uf
from _calibrate_records import assert_gradient_matches_differences, cells_record

#: the generator's free speed per unit width: lam = LAM_D D / dr (D = 2 r0, dr = 1)
LAM_D = 0.5
#: exit half-widths r0 (dr = 1): D / dr = 3, 4, 6, 8 as the calibration study's hopper
R0S = (1.5, 2.0, 3.0, 4.0)
START = 50


def _record(r0: float, *, seed: int, steps: int = 450, nc: int = 12) -> cl.CellsRecord:
    """p = 1 on half-annuli around an exit of half-width r0 (dr = 1, rho_max = 1), lam = LAM_D 2 r0 substeps
    per interval, exits at eq. eleven's kappa = 2 r0 dt / A0 (kappa / lam per substep), fed 3 r0 per interval
    (more than the cells pass, so the outermost cell stays full and the flow is the model's transport:
    the record's arrivals are what got in)."""
    return cells_record(r0, lam=LAM_D * 2.0 * r0, seed=np.random.SeedSequence(seed, spawn_key=(int(10 * r0),)),
                        steps=steps, arrive=int(3 * r0), start=START, name=f"D={2 * r0:g} seed {seed}",
                        group=f"D={2 * r0:g}", nc=nc)


@pytest.fixture(scope="module")
def records():
    return [_record(r0, seed=s) for r0 in R0S for s in (1, 2)]


def test_lam_d_is_lam_over_the_width():
    assert uf.lam_of_width({"lam_D": 1.5, "lam_k": 1.0}, r0=3.0, dr=1.0) == pytest.approx(9.0)
    assert uf.lam_of_width({"lam_D": 2.0, "lam_k": 0.5}, r0=2.0, dr=1.0) == pytest.approx(4.0)
    assert uf.lam_of_width({"lam": 7.0, "rho_fac": 1.0}, r0=3.0, dr=1.0) == 7.0
    with pytest.raises(ValueError, match="'lam' and 'lam_D'"):
        uf.fit_units(_record(2.0, seed=0).table(), law="free", free_units=("lam", "lam_D"))
    with pytest.raises(ValueError, match="'lam_k' without 'lam_D'"):
        uf.fit_units(_record(2.0, seed=0).table(), law="free", free_units=("lam", "lam_k"))


def test_the_gradient_in_the_width_exponent_matches_finite_differences(records):
    g = uf.prepare_units(tf.pooled_table(records))
    L = uf.LAWS["free"]
    assert_gradient_matches_differences(L, g, np.array([math.log(0.6), math.log(1.1), 0.9]))


def test_per_record_lam_grows_like_the_width_and_the_exponent_is_recovered(records):
    # the width-independent lam fitted per width: its ratio to D / dr is the same at every width (the
    # one-interval closure under-reads the generator's lam by the same factor at every width, within 15 %)
    per_width = {}
    for r0 in R0S:
        f = tf.fit_pooled([r for r in records if r.r0 == r0], law="free", free_units=("lam",))
        per_width[r0] = f.parameters["lam"] / (2 * r0)
    ratios = np.array(list(per_width.values()))
    assert ratios.max() / ratios.min() < 1.15, per_width
    # the exponent fitted on all widths: 1 (lam proportional to D) within 0.15, sqrt(D) (0.5) excluded
    f2 = tf.fit_pooled(records, law="free", free_units=("lam_D", "lam_k"))
    assert f2.all_identified, f2
    lo, hi = f2.ci["lam_k"]
    assert abs(f2.parameters["lam_k"] - 1.0) < 0.15 and lo > 0.5, f2.parameters
    # the one-parameter spec: lam_D is LAM_D up to the closure's under-reading (the per-width ratios above),
    # recovered within 10 % of it
    f1 = tf.fit_pooled(records, law="free", free_units=("lam_D",))
    assert f1.all_identified and f1.free_units == ("lam_D",)
    assert f1.parameters["lam_D"] == pytest.approx(float(np.mean(ratios)), rel=0.10)
    assert 0.6 * LAM_D < f1.parameters["lam_D"] < 1.05 * LAM_D, f1.parameters


def _in_sample_errors(records) -> pd.Series:
    """Each record predicted by ``free + lam`` fitted on its own width's records (no transfer): the error the
    one-interval closure leaves at that width (it under-reads lam, so the model is a little slow)."""
    out = {}
    for r0 in R0S:
        w = [r for r in records if r.r0 == r0]
        f = tf.fit_pooled(w, law="free", free_units=("lam",))
        for i, r in enumerate(w):
            t = tf.predict(r, f, members=4, seed=3 + 7919 * i, n_resamples=99).table.set_index("quantity")
            out[r.name] = float(t.loc["mean outflow per step", "effect"])
    return pd.Series(out)


def test_lam_proportional_to_the_width_transfers_and_a_width_independent_lam_does_not(records):
    table, fits = tf.leave_one_out(records, specs=(("free", ("lam",)), tf.FREE_LAM_D), members=4, seed=3,
                                   n_resamples=199)
    out = table[table["quantity"] == "mean outflow per step"].set_index(["spec", "record"])["effect"]
    own = _in_sample_errors(records)
    scaled = out.loc["free + lam_D"].reindex(own.index)
    flat = out.loc["free + lam"].reindex(own.index)
    # held out, lam_D predicts every width as well as a fit on that width itself (the closure's own error,
    # -2 to -12 % here, is left; the Monte Carlo of 4 model runs per record is about 2 %): within 5 points
    assert ((scaled - own).abs() < 0.05).all(), pd.DataFrame({"lam_D": scaled, "own width": own})
    assert (scaled.abs() < 0.15).all(), scaled
    # a width-independent lam fitted without the narrowest width is too fast for it, without the widest too
    # slow for it: more than 10 points off the own-width fit at both ends
    narrow = [r for r in own.index if r.startswith("D=3 ")]
    wide = [r for r in own.index if r.startswith("D=8 ")]
    assert ((flat - own)[narrow] > 0.10).all() and ((flat - own)[wide] < -0.10).all(), pd.DataFrame(
        {"lam": flat, "own width": own})
    tt = tf.transfer_table(table).set_index("spec")
    assert not tt.loc["free + lam", "within_goal"]
    assert tt.loc["free + lam_D", "max_abs_error"] < 0.6 * tt.loc["free + lam", "max_abs_error"]
    # every fold's lam_D is the same number (one law for all widths): within 5 % of each other
    lam_d = [f.parameters["lam_D"] for (s, _), f in fits.items() if s == "free + lam_D"]
    assert max(lam_d) / min(lam_d) < 1.05, lam_d


def test_a_width_scaled_fit_that_needs_lam_below_one_is_on_its_bound():
    # a record at lam = 1 (the measured units): lam_D (D / dr) >= 1 at D / dr = 8 cuts lam_D's box at 1/8,
    # and a fit that wants a slower model sits on that bound (not identified)
    r0 = 4.0
    rec = _record(r0, seed=5)
    tr = rec.table()
    # fewer moves than the generator's: a tenth of the movers kept
    rng = np.random.default_rng(0)
    slow = tr.assign(moved=rng.binomial(tr["moved"].to_numpy(int), 0.1))
    f = uf.fit_units(slow, law="free", free_units=("lam_D",))
    assert "lam_D" in f.on_bound and not f.all_identified
    assert f.parameters["lam_D"] == pytest.approx(1 / (2 * r0), rel=1e-3)
