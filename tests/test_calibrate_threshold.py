"""The clogging threshold over the paper's whole gamma range (comparison/calibrate/threshold.py)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import fit_p, p_model
from comparison.calibrate.fit import _loglik_numpy, prepare
from comparison.calibrate.synthetic import binomial_transitions
from comparison.calibrate.threshold import gamma_profile, profile_loglik


def _rows(gamma, seed=3, n=20000):
    # r0 = 1: shells at r = 1, 2, 3, ...; fill up to rho_max so jammed rows exist next to the exit
    return binomial_transitions(n, beta=3.0, gamma=gamma, epsilon=0.05, r0=1.0, n_shells=12,
                                rho_range=(0.5, 1.0), seed=seed)


def test_loglik_equals_fit_p_s_inside_its_family():
    tr = _rows(0.4)
    d = prepare(tr, dr=1.0, rho_max=1.0)
    for b, e, gam in ((math.log(3.0), math.log(0.05), 1.7), (math.log(1.5), math.log(0.2), 4.0)):
        ref = _loglik_numpy((b, e, math.log(gam - 1.0 / d.r_min_over_dr)), d)[0]
        assert profile_loglik(b, e, gam, d) == pytest.approx(ref, rel=1e-12)


def test_a_threshold_above_the_smallest_radius_is_recovered():
    # gamma = 0.4: the jammed shells at r = 1, 2 (< 1/gamma = 2.5) never pass a particle
    tr = _rows(0.4)
    gp = gamma_profile(tr, dr=1.0, rho_max=1.0)
    assert gp.identified and gp.ci[0] <= 0.4 <= gp.ci[1]
    assert gp.gamma_hat < gp.bounded_gamma_min == pytest.approx(1.0)
    assert gp.D_threshold[0] == pytest.approx(2.0 / gp.gamma_hat)
    # fit_p cannot go there: its gamma is bounded below by dr/r_min = 1
    f = fit_p(tr, dr=1.0, rho_max=1.0)
    assert f.mle["gamma"] >= 1.0 - 1e-9


def _with_jammed_exit_shell(gamma, eps=0.05, seed=4):
    # the bulk rows plus 200 jammed rows (rho = rho_max, 10 trials) in the shell at r = 1
    tr = _rows(gamma, seed=seed)
    rng = np.random.default_rng(seed + 1)
    p = p_model(np.ones(200), np.ones(200), beta=3.0, gamma=gamma, epsilon=eps)
    jam = pd.DataFrame({"run": 0, "t": np.arange(200) + len(tr), "shell": 1, "r": 1.0, "n": 10,
                        "moved": rng.binomial(10, p), "density": 1.0, "area": math.pi})
    return pd.concat([tr, jam], ignore_index=True)


def test_jammed_moves_next_to_the_exit_exclude_wide_thresholds():
    # gamma = 2: the jammed shell at r = 1 passes particles (p = eps (2 - 1) / (1 + eps) > 0), so every
    # gamma < 1 (a threshold r0/dr = 1/gamma > 1, D/dr > 2) is impossible
    tr = _with_jammed_exit_shell(2.0)
    assert tr[(tr.density >= 1.0) & (tr.r == 1.0)].moved.sum() > 0
    gp = gamma_profile(tr, dr=1.0, rho_max=1.0)
    prof = gp.profile
    assert np.all(np.isneginf(prof.loc[prof.gamma < 0.99, "log_likelihood"]))
    assert 2.0 <= gp.D_excluded_above <= 2.0 * 1.1  # 2/gamma at or just below 1, to the grid step (10 %)
    assert gp.ci[0] <= 2.0 and (gp.ci[1] is None or gp.ci[1] >= 2.0)


def test_bad_grid_is_refused():
    with pytest.raises(ValueError, match="gammas"):
        gamma_profile(_rows(0.4, n=500), dr=1.0, rho_max=1.0, gammas=[1.0, 0.5, 2.0])
