"""The vibrated silo's analysis on arrests only (issue 26), on synthetic exit times made by hand:
the unvibrated reference's stops, the clog threshold that outlasts them, the arrest tail per case
and D_c's bracket. The synthetic lapses are drawn here by inverse CDFs (not by the estimator's own
generators), with a flowing body ten times as large as the arrests."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.analysis import vibrated as av


def _exits_from_lapses(lapses: np.ndarray, t0: float = 0.0) -> np.ndarray:
    return t0 + np.concatenate([[0.0], np.cumsum(lapses)])


def test_split_runs_ended_and_open_stops():
    # run 1: exits at 10, 10.5, 11, then a stop of 6 (ended), 17.2, then nothing until 60 (open 42.8)
    r1 = (np.array([10.0, 10.5, 11.0, 17.0, 17.2]), 60.0)
    # run 2: exits before the transient only: its whole observed time is one open stop
    r2 = (np.array([1.0, 2.0]), 30.0)
    ended, open_ = av.split_runs([r1, r2], t_start=5.0)
    assert ended == pytest.approx([0.5, 0.5, 6.0, 0.2])
    assert open_ == pytest.approx([42.8, 25.0])


def test_censored_alpha_takes_the_open_arrests_back():
    """Arrests drawn with alpha = 1.8 (inverse CDF) and cut by a run end at a uniform time: the
    ended ones alone overstate alpha (the longest are the ones cut), the censored MLE recovers it."""
    rng = np.random.default_rng(11)
    alpha, t_min, n = 1.8, 5.0, 4000
    t = t_min * (1.0 - rng.random(n)) ** (-1.0 / (alpha - 1.0))
    cut = rng.uniform(10.0, 300.0, n)
    ended, open_ = t[t <= cut], cut[t > cut]
    a, n_e, n_o = av.censored_alpha(ended, open_, t_min)
    assert (n_e, n_o) == (ended.size, open_.size) and n_o > 200
    assert a == pytest.approx(alpha, abs=0.06)
    naive = 1.0 + ended.size / np.log(ended / t_min).sum()
    assert naive > alpha + 0.1
    # no open arrest: the plain MLE; no t_min: nothing to say
    assert av.censored_alpha(ended, np.zeros(0), t_min)[0] == pytest.approx(naive)
    assert math.isnan(av.censored_alpha(ended, open_, math.nan)[0])


def test_runs_to_decide_scales_the_half_width_on_the_side_of_2():
    # alpha 1.8 [1.6, 2.2] from 6 runs: the upper half-width 0.4 must shrink below 0.2: 4 x the runs
    assert av.runs_to_decide(1.8, 1.6, 2.2, 6) == pytest.approx(24.0)
    # above 2 the lower half-width counts
    assert av.runs_to_decide(2.5, 1.5, 2.6, 6) == pytest.approx(6 * 4.0)
    assert math.isinf(av.runs_to_decide(2.005, 1.5, 2.5, 6))
    rows = pd.DataFrame(dict(friction=0.0, gamma=2.0, D=[1.4, 1.8], alpha=[1.8, 2.5], ci_lo=[1.6, 2.1],
                             ci_hi=[2.2, 2.9], verdict=["undecided", "flowing"], n_arrests=40, n_tail=30, runs=6))
    dc = av.critical_width(rows)
    assert dc.to_decide.iloc[0] == "D = 1.4: 1.80 [1.60, 2.20] on 30 tail arrests, ~24 runs (has 6)"


def test_reference_table_counts_self_ended_and_permanent_stops():
    ref = {(0.5, 3.0): [(np.array([5.0, 5.3, 9.3, 9.5, 12.0]), 100.0),   # stops 4.0, 2.5 ended; 88 open
                        (np.array([5.0, 5.1, 5.2]), 100.0)],               # 94.8 open
           (0.0, 2.0): [(np.arange(5.0, 100.0, 0.25), 100.0)]}            # never stops
    tab, lap = av.reference_table(ref, t_start=5.0, t_stop=2.0)
    r = tab.set_index(["friction", "D"]).loc[(0.5, 3.0)]
    assert r.runs == 2 and r.n_ended == 2 and r.ended_max == pytest.approx(4.0)
    assert r.longest_ended == pytest.approx(4.0) and r.t_perm == pytest.approx(4.01)
    assert r.n_open == 2 and r.open_min == pytest.approx(88.0)
    assert r.permanent_fraction == pytest.approx(0.5)
    r = tab.set_index(["friction", "D"]).loc[(0.0, 2.0)]
    assert r.n_ended == 0 and r.n_open == 0 and math.isnan(r.permanent_fraction)
    assert r.longest_ended == pytest.approx(0.25) and r.t_perm == pytest.approx(0.26)
    assert lap[(0.5, 3.0)].size == 6


def test_threshold_outlasts_every_self_ended_unvibrated_stop():
    rng = np.random.default_rng(4)
    flow = rng.exponential(0.2, 3000)
    arrests = 1.0 + rng.exponential(6.0, 300)  # a clear gap above the flowing lapses
    x = rng.permutation(np.concatenate([flow, arrests]))
    ref = np.array([0.1, 0.4, 2.2, 7.345, 3.0])
    th = av.case_t_clog(x, ref, default=2.0, floor=2.0)
    assert th["t_perm"] == pytest.approx(7.35) and th["t_clog"] == pytest.approx(7.35)
    assert th["rule"] == "unvibrated longest self-ended stop" and th["ref_over"] == 0
    # the overlap the stop threshold alone would leave, and the arrests the rule drops
    assert th["ref_over_floor"] == 3
    assert th["n_between"] == int(((x >= 2.0) & (x < 7.35)).sum()) > 0
    assert th["ref_over_data"] == int((ref >= th["t_data"]).sum())
    # without a reference the floor decides
    th0 = av.case_t_clog(x, None, default=2.0, floor=2.0)
    assert th0["t_clog"] == 2.0 and th0["rule"] == "floor" and th0["t_perm"] == 0.0 and th0["ref_over"] == 0
    assert av.case_t_clog(x[:5], None, default=2.0, floor=2.0)["t_data_method"].startswith("default")
    with pytest.raises(ValueError, match="floor"):
        av.case_t_clog(x, None, default=2.0, floor=0.0)


def _pareto(rng, alpha: float, t_min: float, n: int) -> np.ndarray:
    # inverse CDF of p(t) ~ t^-alpha above t_min
    return t_min * (1.0 - rng.random(n)) ** (-1.0 / (alpha - 1.0))


@pytest.mark.parametrize("alpha,verdict", [(1.6, "clogged"), (2.6, "flowing")])
def test_tail_table_fits_arrests_not_the_flowing_body(alpha, verdict):
    rng = np.random.default_rng(int(alpha * 10))
    n_arr = 400
    # flowing body: 10x as many short lapses, some of them up to ~3 (the transient stops an
    # unvibrated silo also has); arrests: a power law above 4
    body = np.concatenate([rng.exponential(0.25, 9 * n_arr), rng.uniform(1.0, 3.0, n_arr)])
    x = rng.permutation(np.concatenate([body, _pareto(rng, alpha, 4.0, n_arr)]))
    ref = rng.uniform(0.0, 3.5, 40)  # the unvibrated silo's self-ended stops: all < 3.5
    key = (0.5, 1.5, 3.2)
    th = {key: av.case_t_clog(x, ref, default=2.0, floor=2.0)}
    assert th[key]["t_clog"] >= ref.max()
    cases = pd.DataFrame([dict(friction=0.5, gamma=1.5, D=3.2, n_open=0, stopped_fraction=0.2, resolved=True)])
    tab = av.tail_table(cases, {key: x}, th, min_tail=20, n_bootstrap=200, n_gof=0, seed=5)
    r = tab.iloc[0]
    assert r.t_min >= r.t_clog and r.n_arrests == int((x >= r.t_clog).sum())
    assert r.ci_kind == "bootstrap" and r.ci_lo <= alpha <= r.ci_hi
    assert r.verdict == verdict
    # the sensitivity columns: the fit at twice t_clog is made and has fewer arrests; at the floor, more
    assert r.n_arrests_2x < r.n_arrests and math.isfinite(r.alpha_2x)
    assert r.n_arrests_floor > r.n_arrests and math.isfinite(r.alpha_floor)


def test_too_few_arrests_is_said_and_a_stuck_case_counts_as_clogged():
    key = (0.0, 1.5, 1.6)
    x = np.array([0.2, 0.3, 0.1, 5.0, 0.2] * 3)
    cases = pd.DataFrame([dict(friction=0.0, gamma=1.5, D=1.6, n_open=1, stopped_fraction=0.9, resolved=True),
                          dict(friction=0.0, gamma=2.0, D=1.6, n_open=0, stopped_fraction=0.1, resolved=True)])
    th = dict(t_clog=2.0, t_data=2.0, t_floor=2.0, t_perm=0.0, rule="floor", ref_over_floor=0, ref_over_data=0,
              n_between=0)
    tab = av.tail_table(cases, {key: x, (0.0, 2.0, 1.6): x}, {key: th, (0.0, 2.0, 1.6): th}, min_tail=10,
                        n_bootstrap=10)
    assert list(tab.verdict) == ["clogged (no tail fit)", "too few arrests (3)"]


def _table(D, alpha, half, verdicts, mu=0.5, g=1.5):
    a = np.asarray(alpha, float)
    return pd.DataFrame(dict(friction=mu, gamma=g, D=D, alpha=a, ci_lo=a - half, ci_hi=a + half, verdict=verdicts,
                             n_arrests=300, n_tail=200))


def test_critical_width_bracketed():
    # alpha(D) = 1 + D / 2 with +-0.3: clogged at 1 (1.5 [1.2, 1.8]), undecided at 2 (2 [1.7, 2.3]),
    # flowing from 3 on: crosses 2 at D = 2, the upper limit at 1.4, the lower at 2.6
    D = [1.0, 2.0, 3.0, 4.0]
    t = _table(D, [1.5, 2.0, 2.5, 3.0], 0.3, ["clogged", "undecided", "flowing", "flowing"])
    r = av.critical_width(t).iloc[0]
    assert r.bracketed and r.bracket_lo == 1.0 and r.bracket_hi == 3.0
    assert r.D_c == pytest.approx(2.0) and r.D_c_lo == pytest.approx(1.4) and r.D_c_hi == pytest.approx(2.6)
    assert r.undecided_widths == "2" and r.statement == "1 <= D_c <= 3 d"


def test_critical_width_not_bracketed_says_so():
    D = [2.8, 3.2, 3.6, 4.0]
    # clogged at 2.8, undecided above: "D_c >= 2.8 d or undecided"
    r = av.critical_width(_table(D, [1.7, 2.0, 2.1, 2.2], 0.25, ["clogged", "undecided", "undecided",
                                                                  "undecided"])).iloc[0]
    assert not r.bracketed and math.isnan(r.D_c) and r.statement.startswith("D_c >= 2.8 d or undecided")
    # a flowing width followed by an undecided wider one does not close the bracket
    r = av.critical_width(_table(D, [1.7, 2.5, 2.0, 2.6], 0.25, ["clogged", "flowing", "undecided",
                                                                  "flowing"])).iloc[0]
    assert r.bracketed and r.bracket_hi == 4.0
    # every width flowing: only an upper bound
    r = av.critical_width(_table(D, [2.5] * 4, 0.2, ["flowing"] * 4)).iloc[0]
    assert not r.bracketed and r.statement.startswith("D_c <= 2.8 d")
    # a width too clogged to fit counts as clogged; too few arrests takes no part
    t = _table(D, [np.nan, 2.6, np.nan, 3.0], 0.2, ["clogged (no tail fit)", "flowing", "too few arrests (3)",
                                                     "flowing"])
    r = av.critical_width(t).iloc[0]
    assert r.bracketed and r.bracket_lo == 2.8 and r.bracket_hi == 3.2 and 2.8 <= r.D_c <= 3.2


def test_claims_carry_d_c_or_the_reason():
    from comparison.reports.vibrated import QUICK_PREVIEW, vibrated_claims

    D = [1.0, 2.0, 3.0, 4.0]
    t1 = _table(D, [1.5, 2.0, 2.5, 3.0], 0.3, ["clogged", "undecided", "flowing", "flowing"], mu=0.0, g=2.0)
    t2 = _table(D, [1.7, 2.0, 2.1, 2.2], 0.25, ["clogged", "undecided", "undecided", "undecided"], mu=0.5, g=2.0)
    tails = pd.concat([t1, t2], ignore_index=True).assign(t_clog=2.5, t_min=3.0, gof_p=0.4, ci_kind="bootstrap",
                                                         stopped_fraction=0.3, n_open=0)
    dc = av.critical_width(tails)
    ref = pd.DataFrame([dict(friction=0.0, D=1.0, runs=4, n_open=3, longest_ended=2.2),
                        dict(friction=0.5, D=1.0, runs=4, n_open=4, longest_ended=np.nan)])
    claims = {c.id: c for c in vibrated_claims(tails=tails, dc=dc, ref=ref, cases=None, scale="full", seed=9)}
    c = claims["vibrated.full_d_c_mu0_gamma2"]
    assert c.value == pytest.approx(2.0) and c.interval == pytest.approx((1.4, 2.6)) and c.verdict == "bracketed"
    c = claims["vibrated.full_d_c_mu0_5_gamma2"]
    assert c.value is None and c.reason.startswith("D_c >= 1 d or undecided") and c.verdict == "undecided"
    a = claims["vibrated.full_alpha_mu0_gamma2_d3"]
    assert a.value == pytest.approx(2.5) and a.verdict == "flowing" and a.interval == pytest.approx((2.2, 2.8))
    assert claims["vibrated.full_unvibrated_longest_stop_mu0"].value == pytest.approx(2.2)
    assert claims["vibrated.full_unvibrated_longest_stop_mu0_5"].reason
    assert all(c.scale == "full" and c.seeds == (9,) for c in claims.values())
    # the quick scale: its own ids, each verdict marked a preview
    quick = vibrated_claims(tails=tails, dc=dc, ref=ref, cases=None, scale="quick", seed=9)
    assert {c.id.replace("vibrated.", "vibrated.full_") for c in quick} == set(claims)
    assert all(c.text.endswith(QUICK_PREVIEW) for c in quick if c.verdict)
