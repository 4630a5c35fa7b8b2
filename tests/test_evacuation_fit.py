"""The social-force parameter fit (comparison/studies/_evacuation_fit.py)."""
import math

import numpy as np
import pandas as pd
import pytest

from comparison.studies import _evacuation_fit as fit
from comparison.studies import evacuation as ev


def test_design_is_a_seeded_latin_hypercube_inside_the_ranges():
    pts = fit.design(20, seed=3)
    assert pts == fit.design(20, seed=3) and pts != fit.design(20, seed=4)
    for k, (lo, hi, sc) in fit.FIT_RANGES.items():
        x = np.array([p[k] for p in pts])
        assert np.all((x >= lo) & (x <= hi)), k
        u = (np.log(x / lo) / math.log(hi / lo)) if sc == "log" else (x - lo) / (hi - lo)
        # one point in each of the 20 strata of every coordinate
        assert sorted(np.floor(u * 20).astype(int)) == list(range(20)), k


def test_round_params_two_significant_digits():
    assert fit.round_params({"A": 1710.304, "B": 0.06213, "kappa": 0.0, "tau": 0.3744}) == \
        {"A": 1700.0, "B": 0.062, "kappa": 0.0, "tau": 0.37}


def _runs(errs):
    rows = []
    for p, (e1, e2, h2) in enumerate(errs):
        for m in range(2):
            rows.append(dict(A=100.0 * (p + 1), point=p, experiment="narrow", member=m, J=1.0 + e1, J_exp=1.0,
                             J_half=1.2, desired_speed=1.0 + p))
            rows.append(dict(A=100.0 * (p + 1), point=p, experiment="wide", member=m, J=6.0 * (1 + e2), J_exp=6.0,
                             J_half=h2, desired_speed=1.0 + p))
    return pd.DataFrame(rows)


def test_point_table_objective_and_capacity_tradeoff():
    runs = _runs([(0.3, 0.0, 8.0), (-0.05, 0.1, 16.0), (0.1, -0.1, 15.0)])
    t = fit.point_table(runs, ["narrow", "wide"])
    assert list(t["point"]) == [1, 2, 0]  # objectives 0.0125, 0.02, 0.09
    assert t.loc[t.point == 1, "objective"].iloc[0] == pytest.approx(0.05 ** 2 + 0.1 ** 2)
    assert t.loc[t.point == 0, "max_abs_err"].iloc[0] == pytest.approx(0.3)
    cap = fit.capacity_tradeoff(t, narrow="narrow", wide="wide", wide_half_exp=7.7)
    assert cap["narrow_within"] == 2 and cap["wide_half_min_given_narrow"] == pytest.approx(15.0)
    assert cap["wide_capacity_within"] == 1 and cap["narrow_best_err_given_wide"] == pytest.approx(0.3)
    assert cap["both"] == 0


def test_bad_stage_sizes_are_refused_before_any_run():
    with pytest.raises(ValueError, match="top"):
        fit.fit_search(top=0)


def test_fit_search_smoke_end_to_end():
    fs = fit.fit_search(seed=5, n_design=2, design_members=1, top=1, refine_members=1, validate_members=2,
                        workers=1)
    assert set(fs.best) == set(fit.FIT_RANGES)
    assert set(fs.validation) == set(ev.FIT_EXPERIMENTS) | {fit.HOLDOUT}
    assert not fs.validation[fit.HOLDOUT]["in_fit"]
    assert len(fs.design_runs) == 2 * len(ev.FIT_EXPERIMENTS) and len(fs.validate_runs) == 2 * 3
    for v in fs.validation.values():
        assert np.isfinite(v["J"]) and v["n_out_min"] <= v["n"]


def test_stored_fit_is_inside_the_searched_ranges():
    for k, (lo, hi, _) in fit.FIT_RANGES.items():
        assert lo <= ev.FITTED[k] <= hi, k
    assert ev.FIT_RESULT["ranges"] == {k: [lo, hi] for k, (lo, hi, _) in fit.FIT_RANGES.items()}


def test_fit_command_writes_its_tables(tmp_path, capsys):
    out = tmp_path / "fit"
    assert ev.main(["fit", "--seed", "3", "--n-design", "2", "--design-members", "1", "--top", "1",
                    "--refine-members", "1", "--validate-members", "2", "--out", str(out)]) == 0
    for name in ("fit_design", "fit_refine", "fit_validate", "fit_design_points", "fit_refine_points"):
        df = pd.read_csv(out / f"{name}.csv")
        assert len(df) > 0, name
    assert "best (rounded):" in capsys.readouterr().out
    assert ev.main([]) == 2  # no sub-command: usage
