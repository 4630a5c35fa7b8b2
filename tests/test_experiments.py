"""Escape events from real trajectories, checked against PedPy 1.5.1's published reference numbers
(data README: crossings, flow J = (N-1)/(t_last - t_first), median and maximum time gap)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from comparison.records.datasets import DATASETS, crossing_times, flow_summary
from comparison.records.record import from_dataset

# name: (crossings, J [1/s], gap median [s], gap max [s]) from the data README (PedPy compute_n_t).
PEDPY_REFERENCE = {
    "wuppertal2018_040_c_56_h-": (75, 1.15, 0.84, 2.52),
    "wuppertal2018_030_c_56_h0": (71, 1.12, 0.82, 2.64),
    "ao_300": (348, 6.69, 0.125, 1.00),
}


@pytest.mark.parametrize("name", list(PEDPY_REFERENCE))
def test_matches_pedpy_reference(name):
    n, flow, gap_med, gap_max = PEDPY_REFERENCE[name]
    ev = from_dataset(name).events
    s = flow_summary(ev["t"].to_numpy())
    assert s["n"] == n
    assert s["flow"] == pytest.approx(flow, abs=0.005)       # reference is given to 2 decimals
    # Gaps are whole frames (1/25 s or 1/16 s): they must agree to float round-off.
    assert s["gap_median"] == pytest.approx(gap_med, abs=1e-9)
    assert s["gap_max"] == pytest.approx(gap_max, abs=1e-9)
    assert ev["particle"].is_unique and ev["t"].is_monotonic_increasing


def _traj(points, fps=10.0):
    pts = np.asarray(points, float)
    return pd.DataFrame({"particle": 1, "frame": np.arange(len(pts)), "t": np.arange(len(pts)) / fps,
                         "x": pts[:, 0], "y": pts[:, 1]})


def test_crossing_rules_like_pedpy():
    line = ((-1.0, 0.0), (1.0, 0.0))
    # ends on the line at frame 1: not a crossing; leaves it at frame 2: crossing at frame 2
    assert crossing_times(_traj([(0, 1), (0, 0), (0, -1)]), line)["frame"].tolist() == [2]
    # plain crossing between frames 0 and 1 counts at frame 1
    assert crossing_times(_traj([(0, 1), (0, -1), (0, -2)]), line)["frame"].tolist() == [1]
    # passing beside the line's end is not a crossing
    assert crossing_times(_traj([(2, 1), (2, -1)]), line).empty
    # only the first passage counts
    assert crossing_times(_traj([(0, 1), (0, -1), (0, 1), (0, -1)]), line)["frame"].tolist() == [1]


def test_bad_input():
    with pytest.raises(ValueError, match="dataset"):
        from_dataset("nope")
    with pytest.raises(ValueError, match="event_times"):
        flow_summary(np.array([1.0]))
    with pytest.raises(ValueError, match="line"):
        crossing_times(_traj([(0, 1), (0, -1)]), ((0, 0), (0, 0)))


def test_registry_files_exist():
    from comparison.records.datasets import data_path

    for name in DATASETS:
        assert data_path(name).exists()


def test_real_runs_do_not_clog():
    """These non-competitive runs never clog (data README): wherever enough lapses reach t_clog for
    an arrest tail, its exponent comes out above 2 (finite mean lapse) with its whole interval; a
    record with too few arrests has no tail and no verdict either way."""
    from comparison.stats.arrests import MIN_TAIL
    from comparison.studies.experiments import lapse_table

    table, _, fits = lapse_table(seed=0, n_bootstrap=0)
    fitted = table["n_arrests"] >= MIN_TAIL
    assert fitted.sum() >= 2  # the two Wuppertal runs
    assert (table.loc[fitted, "verdict"] == "flowing").all()
    assert (table.loc[fitted, "alpha_lo"] > 2).all()
    assert table.loc[~fitted, "alpha"].isna().all()
    assert table.loc[~fitted, "verdict"].str.startswith("no arrests").all()
