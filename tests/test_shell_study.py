"""Fig. 2 study helpers and a smoke run of the report section at a tiny scale."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from comparison.analysis import shell as an
from comparison.reports.shell import regime_text
from comparison.studies import shell as st
from continuum import shell_model as sm


def test_batch_means_matches_ar1_variance():
    # AR(1), phi = 0.9: Var(mean) = sigma_x^2 (1 + phi)/(1 - phi)/n exactly in the large-n limit.
    rng = np.random.default_rng(5)
    n, phi = 400_000, 0.9
    e = rng.normal(size=n)
    e[0] /= math.sqrt(1 - phi**2)  # stationary start
    x = lfilter([1.0], [1.0, -phi], e)
    mean, half = an.batch_means_ci(x, n_batches=20)
    sd_mean = math.sqrt(1 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)
    # 20 batches estimate sd to ~16 % (1/sqrt(2*19)); t_19 = 2.09 vs 1.96: bracket is ~3 sigma.
    assert 0.6 < half / (1.96 * sd_mean) < 1.6
    assert abs(mean) < 4 * sd_mean
    # the naive iid interval is ~sqrt(19) times too small here; batch means must not be.
    assert half > 2.5 * 1.96 * x.std() / math.sqrt(n)


def test_batch_means_rejects_short_input():
    with pytest.raises(ValueError, match="x"):
        an.batch_means_ci(np.ones(5), n_batches=20)


def test_continuum_limit_table():
    df = st.continuum_limit([0.1, 0.05])
    assert list(df.columns) == ["dr", "n_shells", "steps", "l1", "linf", "outflow_error", "wall_s",
                                "shell_updates_per_s"]
    assert 1.8 < df.l1.iloc[0] / df.l1.iloc[1] < 2.2  # first order (see test_shell_model)
    assert df.outflow_error.max() < 1e-10


def test_reproduce_tiny_scale(tmp_path, monkeypatch):
    tiny = dict(aval_members=2, aval_steps=6000, n_resamples=19, r0_grid=[2.0, 3.0, 5.0, 8.0], members=2,
                steps=3000, depths=[30, 60, None], depths_particles=[30, None], ci_steps=[1000, 3000], ci_members=2,
                dr_list=[0.2, 0.1])
    monkeypatch.setitem(st.SCALES, "quick", tiny)
    sec = st.reproduce(tmp_path, scale="quick", seed=1)
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    assert "fig2.png" in sec.files and "fig2bc.csv" in sec.files
    summ = pd.read_csv(tmp_path / "fig2bc.csv")
    paper = summ[(summ.variant == "paper") & summ.default_depth].set_index("r0_over_dr")
    # the depth simulated (the open-system default), not a 0 placeholder
    assert (paper.n_shells == [sm.default_n_shells(r) for r in paper.index]).all() and (paper.n_shells > 300).all()
    assert paper.loc[2.0, "stopped_fraction"] == 1.0          # clogged below 1/gamma
    assert paper.loc[8.0, "stopped_fraction"] == 0.0          # smooth above r_crit(Q_in)
    assert paper.loc[8.0, "relative_std"] < 0.05
    assert paper.loc[3.0, "relative_std"] > 0.5               # intermittent in between
    assert sec.summary["fig2a_paper_n"] > 100
    lrt = pd.read_csv(tmp_path / "fig2a_lrt.csv")
    assert len(lrt) == 2 * 2 * 3                              # variants x (s >= 1, s >= 5) x alternatives
    assert set(lrt.favoured) <= {"exponential", "inconclusive", "power_law", "lognormal", "stretched_exponential"}
    # every verdict sentence is built from the numbers: the KS p-values quoted are the table's
    fit = pd.read_csv(tmp_path / "fig2a_fit.csv")
    from figures.fig2 import format_p_value
    for p in fit.p_value:
        assert f"p {format_p_value(p, 19)}" in sec.markdown
    assert "close to one straight line" not in sec.markdown


def test_reproduce_rejects_unknown_scale(tmp_path):
    with pytest.raises(ValueError, match="scale"):
        st.reproduce(tmp_path, scale="huge", seed=1)


@pytest.mark.slow
def test_three_regimes_long_runs():
    # 6 seeds x 100000 steps per outlet (~8 s). Regimes per the paper's Fig. 2b/c, boundaries from
    # 1/gamma = 2.5 and r_crit(Q_in) = 16/pi = 5.09 (see docs/shell_model.md for why 5.25 may still jam).
    grid = [2.0, 2.5, 2.55, 3.0, 4.0, 5.0, 5.5, 8.0]
    df = an.summarize_regimes(st.regime_data(seed=11, r0_grid=grid, members=6, steps=100_000,
                                             variants=("paper", "particles")))
    for v in ("paper", "particles"):
        d = df[df.variant == v].set_index("r0_over_dr")
        assert (d.loc[[2.0, 2.5], "stopped_fraction"] == 1.0).all()
        assert (d.loc[[2.0, 2.5], "members_flowing"] == 0).all()
        inter = d.loc[[2.55, 3.0, 4.0, 5.0]]
        assert ((inter.stopped_fraction > 0.3) & (inter.stopped_fraction < 1.0)).all()
        assert (inter.relative_std > 0.4).all()
    p = df[df.variant == "paper"].set_index("r0_over_dr")
    assert (p.loc[[5.5, 8.0], "stopped_fraction"] == 0.0).all() and (p.loc[[5.5, 8.0], "relative_std"] < 0.05).all()
    # std/mean falls through the intermittent range (the clog-dominated end is the most erratic)
    assert p.loc[2.55, "relative_std"] > p.loc[3.0, "relative_std"] > p.loc[5.0, "relative_std"]


def test_godunov_transient_table():
    df = st.godunov_transient([0.1, 0.05])
    assert list(df.columns) == ["dr", "l1_behind_front", "l1_front", "l1_total", "l1_norm", "front_shell",
                                "front_exact"]
    # behind the front: first order (ratio ~2 per halving; [1.6, 2.5] rejects order 0.7 or 1.3)
    assert 1.6 < df.l1_behind_front.iloc[0] / df.l1_behind_front.iloc[1] < 2.5
    # at the front: the shell model's jump does not converge to the fan (measured ratio 1.12)
    assert df.l1_front.iloc[1] > 5e-3 and df.l1_front.iloc[0] / df.l1_front.iloc[1] < 1.4


def test_format_p_value_resolution_and_digits():
    from figures.fig2 import format_p_value

    # 1/(499+1) = 0.002 is the smallest p a 499-replicate bootstrap can give: shown as a bound
    assert format_p_value(0.002, 499) == "<= 0.002"
    assert format_p_value(0.004, 499) == "= 0.004"   # not "0.00"
    assert format_p_value(0.402, 499) == "= 0.4"
    assert format_p_value(float("nan"), 499) == "n/a"


def _summ(variant, rows):
    # rows: (r0, members, flowing, free, jammed, mean_outflow, relative_std, stopped_fraction)
    return pd.DataFrame([dict(variant=variant, default_depth=True, r0_over_dr=r, n_shells=30, members=m,
                              members_flowing=fl, members_free=fr, members_jammed=j, mean_outflow=mo,
                              relative_std=rs, stopped_fraction=sf)
                         for r, m, fl, fr, j, mo, rs, sf in rows])


def test_regime_boundaries_and_text_from_the_table():
    s = _summ("particles", [(2.0, 4, 0, 0, 0, 0.0, math.nan, 1.0), (4.0, 4, 4, 0, 4, 0.38, 1.9, 0.72),
                            (6.0, 4, 4, 1, 3, 1.2, 1.5, 0.5), (7.0, 4, 4, 4, 0, 4.0, 0.48, 0.016),
                            (8.0, 4, 4, 4, 0, 4.0, 0.49, 0.015)])
    b = an.regime_boundaries(s, "particles")
    assert b == dict(none_max=2.0, free_min=7.0, jammed=[4.0], mixed=[6.0])
    txt = regime_text(s, "particles", "Integer variant")
    assert "r0/dr <= 2" in txt and "4 <= r0/dr <= 6" in txt and "r0/dr >= 7" in txt
    assert "3 of 4 runs jammed at 6" in txt and "30 shells" in txt
    # a free point below a jammed one does not start the free regime
    s2 = _summ("paper", [(5.0, 2, 2, 2, 0, 4.0, 0.02, 0.0), (6.0, 2, 2, 0, 2, 0.4, 1.5, 0.7),
                         (7.0, 2, 2, 2, 0, 4.0, 0.01, 0.0)])
    assert an.regime_boundaries(s2, "paper")["free_min"] == 7.0


def test_summarize_regimes_counts_free_and_jammed_runs():
    runs = pd.DataFrame(dict(variant="particles", default_depth=True, n_shells=30, r0_over_dr=6.0,
                             member=[0, 1, 2], mean_outflow=[0.39, 3.9, 0.0],
                             relative_std=[1.6, 0.5, math.nan], stopped_fraction=[0.67, 0.02, 1.0]))
    s = an.summarize_regimes(runs)
    row = s.iloc[0]
    # 3.9 is within 5 % of Q_in = 4 (free), 0.39 flows but is throttled (jammed), 0 does not flow
    assert (row.members, row.members_flowing, row.members_free, row.members_jammed) == (3, 2, 1, 1)
    assert row.n_shells == 30


def test_likelihood_ratio_table_can_tell_the_laws_apart():
    rng = np.random.default_rng(3)
    geo = rng.geometric(0.3, size=5000)
    # discrete power law alpha = 2.2 by inversion of the continuous Pareto (floor), s >= 1
    pl = np.floor(rng.pareto(1.2, size=5000) + 1).astype(int)
    sizes = pd.concat([pd.DataFrame({"variant": "geo", "size": geo}), pd.DataFrame({"variant": "pl", "size": pl})])
    t = an.likelihood_ratio_table(sizes, s_mins=(1,))
    assert list(t.columns) == ["variant", "s_min", "n", "alternative", "log_likelihood_ratio", "normalized_ratio",
                               "p_value", "favoured", "alternative_params", "stretched_beta"]
    f = t.set_index(["variant", "alternative"]).favoured
    # 5000 draws: either law beats the other by many standard errors (|z| >> 2)
    assert f[("geo", "power_law")] == "exponential"
    assert f[("pl", "power_law")] == "power_law"
    assert f[("pl", "stretched_exponential")] == "stretched_exponential"
    beta = t.set_index(["variant", "alternative"]).stretched_beta
    assert beta[("pl", "stretched_exponential")] < 1 and beta.isna().sum() == 4
