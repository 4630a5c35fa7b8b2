"""The record's own cells and boundary conditions, and the leave-one-out transfer (issue 23, items 2, 4),
on records made by the shell model itself on known cells (a different route than the fit's closure)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import cells as cl
from comparison.calibrate import transfer as tf
from _calibrate_records import cells_record


def _record(r0, *, lam=5.0, seed=0, steps=500, arrive=4, name=None):
    """A record of the cells model with p = 1 and lam substeps per interval on half-annuli around an exit
    of half-width r0 (dr = 1, rho_max = 1), fed at ``arrive`` per interval, exits at kappa = 2 r0 dt / A0;
    the first 100 intervals are the start-up from 3/4 full: the record is taken after them."""
    return cells_record(r0, lam=lam, seed=seed, steps=steps, arrive=arrive, start=100,
                        name=name or f"r0={r0:g} seed {seed}", group=f"r0={r0:g}")


def test_arrivals_are_the_change_of_content_plus_the_passages():
    rec = _record(3.0)
    t, arr, neg = cl.arrivals(rec.shells, rec.passages, n_cells=rec.n_cells)
    assert neg == 0 and t[0] == 100.0
    assert arr.sum() == 4 * (t.size - 1)  # the model was fed 4 per interval and nothing else came in


def test_window_without_a_passage_is_refused_by_name():
    with pytest.raises(ValueError, match="window: no passage"):
        cl.passage_window(np.array([50.0]), np.array([0.0, 1.0, 2.0]))
    a, b = cl.passage_window(np.array([1.5, 2.2, 7.9]), np.arange(10.0))
    assert (a, b) == (1.0, 8.0)


def test_drained_or_not_is_decided_from_the_data():
    sh = pd.DataFrame({"t": np.repeat([0.0, 1.0, 2.0], 2), "shell": [0, 1] * 3, "n": [3, 9, 1, 4, 0, 0],
                       "r": 1.0, "area": 1.0})
    assert cl.drains(sh, n_cells=2)
    assert not cl.drains(sh[sh["t"] < 2], n_cells=2)


@pytest.fixture(scope="module")
def two_widths():
    return [_record(3.0, seed=1), _record(3.0, seed=2), _record(4.0, seed=3), _record(4.0, seed=4)]


def test_leave_one_width_out_predicts_a_width_the_fit_never_saw(two_widths):
    table, fits = tf.leave_one_out(two_widths, specs=(("free", ("lam",)), ("free", ())), members=4, seed=0,
                                   n_resamples=199)
    out = table[table["quantity"] == "mean outflow per step"].set_index(["spec", "record"])["effect"]
    content = table[table["quantity"] == "cells' content"].set_index(["spec", "record"])["effect"]
    fitted = out.loc["free + lam"]
    assert (fitted.abs() < 0.10).all(), fitted
    assert (content.loc["free + lam"].abs() < 0.10).all()
    lam = [f.parameters["lam"] for (s, _), f in fits.items() if s == "free + lam"]
    # the one-interval closure (state held at the interval's start) under-reads the free speed of this record
    # made with lam = 5 (measured 3.9-4.1): the prediction is what is tested, lam is identified
    assert all(2.5 < v < 5.5 for v in lam) and all(f.identified["lam"] for (s, _), f in fits.items() if s == "free + lam")
    # the measured units (lam = 1, one shell per interval) cannot pass the flow at r0 = 3: the held-out outflow
    # falls short there (at r0 = 4 the slow model's capacity is about the feed), and never exceeds the fitted one's
    slow = out.loc["free (measured units)"]
    assert (slow[[r for r in slow.index if r.startswith("r0=3")]] < -0.15).all()
    assert (slow < fitted + 0.01).all()
    tt = tf.transfer_table(table).set_index("spec")
    assert tt.loc["free + lam", "transfers"] and not tt.loc["free (measured units)", "transfers"]


def test_leave_one_out_needs_two_groups(two_widths):
    with pytest.raises(ValueError, match="at least 2"):
        tf.leave_one_out(two_widths[:2], specs=(("free", ("lam",)),))


def test_a_law_undefined_at_a_held_out_radius_is_a_failed_fold_not_a_crash(two_widths, monkeypatch):
    """The paper's law fitted on wider exits can have gamma < dr / r at a narrower held-out exit (a
    negative jam term, no probability): law_tables says so by name, and leave-one-out records that
    fold as predicting nothing (the worst record, outside the goal) instead of ending the study."""
    cells = cl.RecordCells(radius=np.array([1.5, 2.5, 3.5]), area=np.array([3.5, 8.0, 11.0]),
                           capacity=np.array([3, 8, 11]), r0=1.5, dr=1.0, rho_max=1.0, kappa=0.5, dt=1.0)

    def p_of(fill, r_over_dr, r_over_r0):  # undefined inside r/dr = 2
        return np.full(np.shape(fill), np.nan if r_over_dr < 2 else 0.5)

    with pytest.raises(cl.LawUndefinedError, match="cell 0"):
        cl.law_tables(cells, p_of)
    real = tf.predict
    bad = two_widths[0].name

    def predict(rec, *a, **k):
        if rec.name == bad:
            raise cl.LawUndefinedError("the law gives no probability at cell 0")
        return real(rec, *a, **k)

    monkeypatch.setattr(tf, "predict", predict)
    table, _ = tf.leave_one_out(two_widths, specs=(("free", ("lam",)),), members=2, seed=0, n_resamples=49)
    row = table[(table["record"] == bad) & (table["quantity"] == "mean outflow per step")].iloc[0]
    assert math.isnan(row["effect"]) and "undefined" in row["verdict"]
    tt = tf.transfer_table(table).iloc[0]
    assert tt["worst_record"] == bad and math.isinf(tt["max_abs_error"]) and not tt["transfers"]
    assert tt["records_within_goal"] == len(two_widths) - 1


def test_a_model_that_drains_sooner_is_judged_on_its_evacuation_time_not_the_censored_window():
    # hand-built prediction rows (spec, record): a drained record whose model empties in half its time
    # has the same people in the window (window error 0) but twice the flow (+100 %); a slower model keeps
    # its window error; a model not done, or a record that does not drain (no evacuation row), too
    def rows(rec, window_err, t_rec=None, t_mod=None):
        base = dict(spec="s", record=rec, identified=True, unidentified="", discrete=1.0, model=1.0 + window_err)
        out = [dict(base, quantity="mean outflow per step", effect=window_err, effect_lo=window_err - 0.1,
                    effect_hi=window_err + 0.1)]
        if t_rec is not None:
            out.append(dict(base, quantity="evacuation time (steps)", discrete=t_rec, model=t_mod, effect=1.0,
                            effect_lo=float("nan"), effect_hi=float("nan")))
        return out
    table = pd.DataFrame(rows("fast", 0.0, 100.0, 50.0) + rows("slow", -0.3, 100.0, 160.0)
                         + rows("never", -0.6, 100.0, float("inf")) + rows("fed", 0.04))
    q = tf.outflow_errors(table).set_index("record")
    assert q.loc["fast", "effect"] == pytest.approx(1.0) and np.isnan(q.loc["fast", "effect_lo"])
    assert "evacuation time" in q.loc["fast", "error_kind"]
    for rec, e in (("slow", -0.3), ("never", -0.6), ("fed", 0.04)):
        assert q.loc[rec, "effect"] == e and q.loc[rec, "error_kind"] == "window mean outflow"
    tt = tf.transfer_table(table).iloc[0]
    assert tt["records_within_goal"] == 1 and tt["worst_record"] == "fast" and tt["max_abs_error"] == pytest.approx(1.0)
