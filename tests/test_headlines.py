"""The headline claims read off the sections' summaries (comparison.reports.headlines)."""
import math

import pytest

from comparison.pipeline.claims import render_claim
from comparison.reports.headlines import BUILDERS, headline_claims


@pytest.mark.parametrize("key", sorted(BUILDERS))
def test_an_empty_summary_gives_reasons_not_numbers(key):
    # a part not run at this scale: every claim says why it has no number, none invents one
    for c in headline_claims(key, {}, scale="quick", seed=7):
        assert c.id.startswith(key + ".") and c.scale == "quick" and c.seeds == (7,)
        assert c.value is None and c.reason


def test_hopper_claims_carry_the_summary_numbers_and_interval():
    s = {"beverloo_a": 1.62, "beverloo_ci": {"a": [1.55, 1.70]}, "a_consistent_with_3_2": False,
         "clog_D": 3.0, "clog_mean_size": 12.5, "clog_exponential_p": 0.3, "clog_n_avalanches": 40,
         "D_star_shift": 0.4, "D_star_shift_95": 0.1}
    cs = {c.id: c for c in headline_claims("hopper", s, scale="full", seed=1)}
    a = cs["hopper.beverloo_exponent"]
    assert a.value == 1.62 and a.interval == (1.55, 1.70) and a.verdict == "3/2 outside the interval"
    assert "1.62" in render_claim(a) and "[1.55, 1.70]" in render_claim(a)
    sh = cs["hopper.friction_shift"]
    assert sh.interval == pytest.approx((0.3, 0.5))
    assert cs["hopper.avalanche_mean_size"].verdict == "exponential: not rejected"
    assert "egress reproduce --only hopper --scale full --seed 1" == a.command


def test_a_nan_in_a_summary_becomes_a_reason():
    s = {"high_speed": {"v0": 5.0, "alpha": math.nan, "alpha_ci": [math.nan, math.nan], "verdict": "too few"},
         "faster_is_slower": {"v0_star": 1.5, "t_star_s": 60.0, "t_star_ci": [55.0, 65.0], "interior": True,
                              "ratio_high": 1.4},
         "experiments": {"fitted/ao_300": {"J_exp": 2.0, "J_censored": 2.1, "rel_err": 0.05},
                         "paper/ao_300": {"J_exp": 2.0, "J_censored": 3.0, "rel_err": 0.5}}}
    cs = {c.id: c for c in headline_claims("evacuation", s, scale="quick", seed=3)}
    assert cs["evacuation.arrest_tail_alpha"].value is None and cs["evacuation.arrest_tail_alpha"].reason
    assert cs["evacuation.faster_is_slower"].verdict.startswith("interior")
    assert cs["evacuation.flow_error_ao_300"].value == 0.05 and "evacuation.flow_error_paper" not in "".join(cs)


def test_a_sections_own_claim_is_kept():
    s = {"beverloo_a": 1.5, "beverloo_se": {"a": 0.05}}
    ids = [c.id for c in headline_claims("hopper", s, scale="quick", seed=1, taken={"hopper.beverloo_exponent"})]
    assert "hopper.beverloo_exponent" not in ids and "hopper.avalanche_mean_size" in ids
    c = headline_claims("hopper", s, scale="quick", seed=1)[0]
    assert c.interval == pytest.approx((1.5 - 1.96 * 0.05, 1.5 + 1.96 * 0.05))


def test_unknown_sections_get_no_headlines():
    assert headline_claims("calibration", {"x": 1}, scale="quick", seed=1) == []


@pytest.mark.parametrize("key", sorted(BUILDERS))
def test_no_raw_nan_in_rendered_claims(key):
    s = {"experiments": {"fitted/w": {}}, "high_speed": {}, "faster_is_slower": {}, "granular": {},
         "front_reversals": [{"system": "x"}], "room": {"passages": 3}}
    for c in headline_claims(key, s, scale="quick", seed=1) + headline_claims(key, {}, scale="quick", seed=1):
        text = render_claim(c)
        assert "nan" not in text.replace("Fig.", "").lower().split("`")[0], text
