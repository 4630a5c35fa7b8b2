"""Part 5's claims (issue 23, item 5) from hand-written tables: each verdict follows its numbers."""
from __future__ import annotations

import pandas as pd

from comparison.studies import calibration as cs


def _thr(lo, hi, identified=True):
    return dict(spec="paper + lam", gamma=2.0, gamma_lo=1.9, gamma_hi=2.1, D_c_model=(lo + hi) / 2, D_c_lo=lo,
                D_c_hi=hi, gamma_identified=identified, D_stopped_hopper_no_kicks=2.0)


def _table(verdicts, p_model, p_hopper):
    return pd.DataFrame([dict(spec="paper + lam", record=f"r{i}", avalanche_verdict=v, lapse_verdict="consistent",
                              geometric_p_model=pm, geometric_p_hopper=ph)
                         for i, (v, pm, ph) in enumerate(zip(verdicts, p_model, p_hopper))])


def test_the_threshold_verdict_is_whether_the_hopper_lies_in_the_interval():
    tab = _table(["consistent"], [0.5], [0.5])
    for (lo, hi, ident), want in [((0.92, 1.01, True), "differs from the hopper"),
                                  ((1.8, 2.3, True), "agrees with the hopper"),
                                  ((1.8, 2.3, False), "not identified")]:
        c = [x for x in cs.clogging_claims(tab, pd.DataFrame([_thr(lo, hi, ident)]), "full", 1)
             if "threshold" in x.id][0]
        assert c.verdict == want and c.interval == (lo, hi) and c.id == "calibration.clogging_threshold_paper_lam"


def test_avalanche_and_geometric_counts():
    tab = _table(["differs", "differs", "inconclusive", "consistent"], [0.01, 0.2, float("nan"), 0.03],
                 [0.5, float("nan"), float("nan"), 0.001])
    got = {c.id.split(".")[1]: c for c in cs.clogging_claims(tab, pd.DataFrame([_thr(0.9, 1.0)]), "full", 1)}
    av = got["clogging_avalanches_paper_lam"]
    assert av.value == 2 and av.verdict == "mixed"  # 2 of 4 differ: not a majority
    assert got["clogging_lapses_paper_lam"].value == 0 and got["clogging_lapses_paper_lam"].verdict == "reproduced"
    geo = got["clogging_geometric_paper_lam"]
    assert geo.value == 2 and "of 3 records" in geo.text and "in 1 of 2 hopper records" in geo.text
    assert geo.verdict == "exponential rejected"  # 2 of 3: a majority
    tab3 = _table(["differs"] * 3, [0.5] * 3, [0.5] * 3)
    got3 = {c.id.split(".")[1]: c for c in cs.clogging_claims(tab3, pd.DataFrame([_thr(0.9, 1.0)]), "full", 1)}
    assert got3["clogging_avalanches_paper_lam"].verdict == "differs"
    assert got3["clogging_geometric_paper_lam"].verdict == "exponential not rejected"
    tab1 = _table(["differs"] * 3, [0.01, 0.5, 0.5], [0.5] * 3)
    got1 = {c.id.split(".")[1]: c for c in cs.clogging_claims(tab1, pd.DataFrame([_thr(0.9, 1.0)]), "full", 1)}
    assert got1["clogging_geometric_paper_lam"].verdict == "exponential rejected in some"
