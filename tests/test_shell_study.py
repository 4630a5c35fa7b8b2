"""Fig. 2 study helpers and a smoke run of the report section at a tiny scale."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from comparison import study_shell as st


def test_batch_means_matches_ar1_variance():
    # AR(1), phi = 0.9: Var(mean) = sigma_x^2 (1 + phi)/(1 - phi)/n exactly in the large-n limit.
    rng = np.random.default_rng(5)
    n, phi = 400_000, 0.9
    e = rng.normal(size=n)
    e[0] /= math.sqrt(1 - phi**2)  # stationary start
    x = lfilter([1.0], [1.0, -phi], e)
    mean, half = st.batch_means_ci(x, n_batches=20)
    sd_mean = math.sqrt(1 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)
    # 20 batches estimate sd to ~16 % (1/sqrt(2*19)); t_19 = 2.09 vs 1.96: bracket is ~3 sigma.
    assert 0.6 < half / (1.96 * sd_mean) < 1.6
    assert abs(mean) < 4 * sd_mean
    # the naive iid interval is ~sqrt(19) times too small here; batch means must not be.
    assert half > 2.5 * 1.96 * x.std() / math.sqrt(n)


def test_batch_means_rejects_short_input():
    with pytest.raises(ValueError, match="x"):
        st.batch_means_ci(np.ones(5), n_batches=20)


def test_continuum_limit_table():
    df = st.continuum_limit([0.1, 0.05])
    assert list(df.columns) == ["dr", "n_shells", "steps", "l1", "linf", "outflow_error", "wall_s",
                                "shell_updates_per_s"]
    assert 1.8 < df.l1.iloc[0] / df.l1.iloc[1] < 2.2  # first order (see test_shell_model)
    assert df.outflow_error.max() < 1e-10


def test_reproduce_tiny_scale(tmp_path, monkeypatch):
    tiny = dict(aval_members=2, aval_steps=6000, n_resamples=19, r0_grid=[2.0, 3.0, 5.0, 8.0], members=2,
                steps=3000, n_shells_alt=40, ci_steps=[1000, 3000], ci_members=2, dr_list=[0.2, 0.1])
    monkeypatch.setitem(st.SCALES, "quick", tiny)
    sec = st.reproduce(tmp_path, scale="quick", seed=1)
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    assert "fig2.png" in sec.files and "fig2bc.csv" in sec.files
    summ = pd.read_csv(tmp_path / "fig2bc.csv")
    paper = summ[(summ.variant == "paper") & (summ.n_shells == 0)].set_index("r0_over_dr")
    assert paper.loc[2.0, "stopped_fraction"] == 1.0          # clogged below 1/gamma
    assert paper.loc[8.0, "stopped_fraction"] == 0.0          # smooth above r_crit(Q_in)
    assert paper.loc[8.0, "relative_std"] < 0.05
    assert paper.loc[3.0, "relative_std"] > 0.5               # intermittent in between
    assert sec.summary["fig2a_paper_n"] > 100


def test_reproduce_rejects_unknown_scale(tmp_path):
    with pytest.raises(ValueError, match="scale"):
        st.reproduce(tmp_path, scale="huge", seed=1)


@pytest.mark.slow
def test_three_regimes_long_runs():
    # 6 seeds x 100000 steps per outlet (~8 s). Regimes per the paper's Fig. 2b/c, boundaries from
    # 1/gamma = 2.5 and r_crit(Q_in) = 16/pi = 5.09 (see docs/shell_model.md for why 5.25 may still jam).
    grid = [2.0, 2.5, 2.55, 3.0, 4.0, 5.0, 5.5, 8.0]
    df = st.summarize_regimes(st.regime_data(seed=11, r0_grid=grid, members=6, steps=100_000,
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
