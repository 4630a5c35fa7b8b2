"""Sweeps: validated up front, seeds from spawn keys, results independent of the executor."""
from __future__ import annotations

import concurrent.futures as cf

import pytest

from comparison.commands import main as cli
from comparison.pipeline.scene import SceneError
from comparison.runs.sweep import parse_vary, plan, run_sweep, task_seed

import numpy as np


def test_task_seed_matches_spawn():
    child = np.random.SeedSequence(5).spawn(3)[2]
    assert task_seed(5, 2) == int(child.generate_state(1, np.uint64)[0] >> 1)


def test_parse_vary():
    assert parse_vary(["grid.n=1,2, 3", "grid.times=[1,2]"]) == {"grid.n": ["1", "2", "3"],
                                                                   "grid.times": ["[1,2]"]}
    with pytest.raises(SceneError):
        parse_vary(["grid.n"])


def test_plan_validates_every_point_before_work(dummy_model):
    with pytest.raises(SceneError, match="grid.n: 0 is out of range"):
        plan({"model": "dummy"}, {"grid.n": ["3", "0"]}, replicates=1, root_seed=0)
    assert dummy_model.calls == []


def test_sweep_serial_equals_threaded_and_caches(dummy_model, tmp_path):
    tasks = plan({"model": "dummy"}, {"grid.n": ["2", "3"]}, replicates=2, root_seed=1)
    assert len({t["seed"] for t in tasks}) == 4
    a = run_sweep(tasks, tmp_path / "a")
    with cf.ThreadPoolExecutor(2) as ex:
        b = run_sweep(tasks, tmp_path / "b", executor=ex)
    cols = ["point", "replicate", "seed", "key", "grid.n", "summary.n"]
    assert a[cols].equals(b[cols])
    assert list(a["summary.n"]) == [2, 2, 3, 3]
    n_calls = len(dummy_model.calls)
    c = run_sweep(tasks, tmp_path / "a")
    assert c["cached"].all() and len(dummy_model.calls) == n_calls


def test_sweep_cli(dummy_model, tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('model = "dummy"\n')
    assert cli.main(["sweep", str(scene), "--out", str(tmp_path / "o"), "--vary", "grid.n=1,2",
                     "--replicates", "2", "--quiet"]) == 0
    assert '"runs": 4' in capsys.readouterr().out
    assert cli.main(["sweep", str(scene), "--out", str(tmp_path / "o"), "--vary", "grid.n=1,5000",
                     "--quiet"]) == 2


def test_corrupted_cached_table_is_recomputed_alone(dummy_model, tmp_path):
    tasks = plan({"model": "dummy"}, {"grid.n": ["2", "3", "4"]}, replicates=1, root_seed=1)
    first = run_sweep(tasks, tmp_path)
    n_calls = len(dummy_model.calls)
    bad = tmp_path / "runs" / tasks[1]["key"] / "cells.parquet"
    bad.write_bytes(bad.read_bytes()[:-10])
    with pytest.warns(RuntimeWarning, match=rf"run {tasks[1]['key'][:12]}: .*cells.parquet.*truncated"):
        again = run_sweep(tasks, tmp_path)
    assert len(dummy_model.calls) == n_calls + 1 and dummy_model.calls[-1]["seed"] == tasks[1]["seed"]
    assert list(again["cached"]) == [True, False, True]
    cols = ["key", "summary.n"]
    assert again[cols].equals(first[cols])
    from comparison.pipeline.store import verify_run

    assert verify_run(bad.parent) == []


def test_output_size_limit_refused_before_work(dummy_model, tmp_path, monkeypatch):
    monkeypatch.setattr(dummy_model, "estimate_output_bytes", lambda cfg: cfg["grid"]["n"] * 10**9, raising=False)
    with pytest.raises(SceneError, match=r"max_output_gb: .* estimated at 5 GB, above the limit of 4 GB"):
        plan({"model": "dummy"}, {"grid.n": ["3", "5"]}, replicates=1, root_seed=0)
    tasks = plan({"model": "dummy", "max_output_gb": 6}, {"grid.n": ["3", "5"]}, replicates=1, root_seed=0)
    assert dummy_model.calls == [] and len(tasks) == 2
    # the limit does not change results, so it is not part of the run key
    assert tasks[0]["key"] == plan({"model": "dummy"}, {"grid.n": ["3"]}, replicates=1, root_seed=0)[0]["key"]
