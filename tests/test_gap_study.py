"""The gap-propagation report section (comparison.studies.gap) and its figure."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from comparison.commands.reproduce import STUDIES


def test_registered():
    assert STUDIES["gap"] == "comparison.studies.gap"


def test_reversal_table_and_figure(tmp_path):
    from comparison.analysis.fronts import reversal_table
    from figures.gap import draw_gap

    t = np.arange(0.0, 200.0)
    recs = [pd.DataFrame({"t": t, "R": 5 + 3 * np.sin(2 * np.pi * t / 50 + k)}) for k in range(3)]
    rev = reversal_table({"sine": (recs, 0.5, 1.0), "flat": ([pd.DataFrame({"t": t, "R": 2.0 + 0 * t})], 1.0, 1.0)},
                         n_boot=99, seed=0)
    assert list(rev["system"]) == ["sine", "flat"]
    assert rev.loc[1, "reversals"] == 0 and rev.loc[0, "reversals"] >= 21
    # rate per shell time = rate dr / v0; the amplitude in dr
    assert rev.loc[0, "rate_per_shell_time"] == pytest.approx(rev.loc[0, "rate"] * 0.5)
    assert rev.loc[0, "amplitude_over_dr"] == pytest.approx(12.0, rel=0.02)
    speed = pd.DataFrame({"r_lo": [3.0, 4.0], "r_hi": [4.0, 6.0], "V_paper": [1e-3, 2e-3], "V_p_max": [1.4e-3, 2.1e-3],
                          "V_stochastic": [1.3e-3, 1.9e-3], "lo": [1.2e-3, 1.8e-3], "hi": [1.4e-3, 2e-3],
                          "V_mean_field": [1.25e-3, 1.8e-3], "V_switched": [1.1e-3, 1.6e-3]})
    reg = pd.DataFrame({"regime": ["free", "free"], "r0_over_dr": [12.0, 12.0], "model": ["stochastic", "mean-field shell"],
                        "mean_outflow": [4.0, 4.0], "lo": [4.0, np.nan], "hi": [4.0, np.nan]})
    fr = pd.concat([r.assign(system="sine", dr=0.5, v0=1.0) for r in recs[:1]])
    draw_gap(speed, pd.DataFrame({"model": [], "t": [], "R": []}), reg, fr, rev, tmp_path / "gap.png")
    assert (tmp_path / "gap.png").stat().st_size > 10_000


@pytest.mark.slow
def test_reproduce_quick(tmp_path):
    from comparison.studies.gap import reproduce

    sec = reproduce(tmp_path, scale="quick", seed=3)
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    json.dumps(sec.summary)  # JSON-serialisable
    assert sec.summary["channel"]["disagree"] == 0
    rev = pd.read_csv(tmp_path / "gap_front_reversals.csv").set_index("system")
    assert rev.loc["stochastic shell model", "reversals"] > 0
    assert rev.loc["switched solver (lwr)", "reversals"] == 0
