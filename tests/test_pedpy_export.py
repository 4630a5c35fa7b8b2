"""PedPy export: frames, the text format, and the round trip through PedPy's own N(t)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from comparison.records import export as pe

pedpy = pytest.importorskip("pedpy")

LINE = ((-0.5, 0.0), (0.5, 0.0))


def walkers(n=12, fps=10.0, seed=3, jitter=False):
    """People walking in +y at speeds 0.8-1.6 m/s from y0 < 0; exact crossing times of y = 0."""
    rng = np.random.default_rng(seed)
    rows, cross = [], {}
    for i in range(n):
        v = rng.uniform(0.8, 1.6)
        y0 = -rng.uniform(1.0, 4.0)
        t0 = rng.integers(0, 20) / fps
        t = t0 + np.arange(0, int(8 * fps)) / fps
        if jitter:  # irregular samples (adaptive step)
            t = np.sort(t0 + rng.uniform(0, 8, size=60))
        y = y0 + v * (t - t0)
        rows.append(pd.DataFrame({"particle": i + 7, "t": t, "x": rng.uniform(-0.3, 0.3), "y": y}))
        cross[i + 7] = t0 - y0 / v
    return pd.concat(rows, ignore_index=True), pd.Series(cross)


def test_frames_on_grid_and_off_grid_refused():
    tr, _ = walkers()
    fr = pe.to_frames(tr, frame_rate=10.0)
    assert list(fr.columns) == list(pe.PEDPY_COLUMNS)
    assert fr["frame"].dtype == np.int64
    assert len(fr) == len(tr)
    np.testing.assert_allclose(fr["frame"].to_numpy() / 10.0,
                               tr.sort_values(["particle", "t"])["t"].to_numpy(), atol=1e-9)
    assert pe.frame_rate_of(tr) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="off the grid"):
        pe.to_frames(tr, frame_rate=7.0)
    with pytest.raises(ValueError, match="frame_rate"):
        pe.to_frames(tr, frame_rate=-1)
    with pytest.raises(ValueError, match="missing columns"):
        pe.to_frames(tr.drop(columns="y"), frame_rate=10.0)


def test_resample_interpolates_inside_the_span_only():
    tr, _ = walkers(jitter=True)
    fr = pe.to_frames(tr, frame_rate=25.0, resample=True)
    for pid, g in tr.groupby("particle"):
        f = fr[fr["id"] == pid]
        assert f["frame"].min() / 25 >= g["t"].min() - 1e-9
        assert f["frame"].max() / 25 <= g["t"].max() + 1e-9
        # straight line at constant speed: interpolation is exact
        np.testing.assert_allclose(f["y"].to_numpy(), np.interp(f["frame"] / 25, g["t"], g["y"]), atol=1e-12)


@pytest.mark.parametrize("via_file", [False, True])
def test_pedpy_round_trip_gives_our_exit_events_within_one_frame(tmp_path, via_file):
    fps = 10.0
    tr, cross = walkers(fps=fps)
    if via_file:
        path = pe.write_txt(tr, tmp_path / "run.txt", frame_rate=fps)
        traj = pedpy.load_trajectory_from_txt(trajectory_file=path)
        assert traj.frame_rate == fps
    else:
        traj = pe.to_trajectory_data(tr, frame_rate=fps)
    _, crossing = pedpy.compute_n_t(traj_data=traj, measurement_line=pedpy.MeasurementLine(list(LINE)))
    got = crossing.set_index("id")["frame"].sort_index() / fps
    assert sorted(got.index) == sorted(cross.index)
    # PedPy counts the first frame past the line: within (0, 1] frame after the exact time
    lag = (got - cross.loc[got.index]) * fps
    assert lag.min() >= -1e-9 and lag.max() <= 1 + 1e-9


def test_text_file_reads_back_with_the_project_loader(tmp_path):
    from comparison.records.datasets import crossing_times, load_trajectories

    tr, cross = walkers(fps=25.0)
    path = pe.write_txt(tr, tmp_path / "run.txt", frame_rate=25.0)
    back = load_trajectories(path)
    assert back.attrs["fps"] == 25.0
    ev = crossing_times(back, LINE).set_index("particle")["t"]
    lag = (ev - cross.loc[ev.index]) * 25
    assert lag.min() >= -1e-9 and lag.max() <= 1 + 1e-9


def test_write_refuses_bad_input_before_writing(tmp_path):
    tr, _ = walkers()
    target = tmp_path / "bad.txt"
    with pytest.raises(ValueError, match="off the grid"):
        pe.write_txt(tr, target, frame_rate=7.0)
    bad = tr.copy()
    bad.loc[3, "x"] = np.nan
    with pytest.raises(ValueError, match="finite"):
        pe.write_txt(bad, target, frame_rate=10.0)
    assert not target.exists()


def test_model_run_exported_to_pedpy_gives_the_models_exit_events(tmp_path):
    """A social-force run with trajectories at 25 fps: PedPy's compute_n_t at the door line finds
    every exit event of the model within one frame."""
    sf = pytest.importorskip("discrete.social_force")
    fps = 25.0
    # record 1 s past the end: PedPy 1.5.1 drops a crossing in a person's last recorded frame, which
    # happens to the last person when the run stops at the sample after the last exit
    res = sf.run(n_pedestrians=30, door_width=1.0, desired_speed=1.5, duration=60.0, seed=4, shells=False,
                 trajectories=True, sample_dt=1 / fps, room_width=6.0, room_depth=6.0, stop_when_empty=False)
    assert len(res.events) == 30 and res.events["t"].max() < 59.0
    path = pe.write_txt(res.trajectories[["particle", "t", "x", "y"]], tmp_path / "sf.txt", frame_rate=fps)
    traj = pedpy.load_trajectory_from_txt(trajectory_file=path)
    (x1, y1), (x2, y2) = res.params["door"]
    _, crossing = pedpy.compute_n_t(traj_data=traj, measurement_line=pedpy.MeasurementLine([(x1, y1), (x2, y2)]))
    got = crossing.set_index("id")["frame"].sort_index() / fps
    ours = res.events.set_index("particle")["t"].sort_index()
    assert list(got.index) == list(ours.index)
    lag = (got - ours) * fps
    assert lag.min() >= -1e-6 and lag.max() <= 1 + 1e-6


def test_frame_rate_is_exact_despite_accumulated_sample_times():
    """Sample times summed step by step (t += 0.04) drift off k / 25 by round-off; the frame rate
    is still exactly 25 (it was 25.000000000004974), and 1/3 s sampling gives exactly 3."""
    t = np.cumsum(np.full(2000, 0.04)) - 0.04
    tr = pd.DataFrame({"particle": 1, "t": t, "x": 0.0, "y": t})
    assert 1.0 / np.diff(t).min() != 25.0
    assert pe.frame_rate_of(tr) == 25.0
    assert pe.exact_rate(1 / 0.3333333333333333) == 3.0
    assert pe.exact_rate(0.5000000000001) == 0.5
    assert pe.exact_rate(29.97) == 29.97
    fr = pe.to_frames(tr)
    assert fr.attrs["frame_rate"] == 25.0 and fr["frame"].iloc[-1] == 1999
