"""Sweeps on Dask distributed, against a real LocalCluster (two worker processes with nannies)."""
from __future__ import annotations

import json
import os
import signal

import pandas as pd
import pytest

distributed = pytest.importorskip("distributed")

from comparison.commands import main as cli  # noqa: E402
from comparison.runs.runner import resolve_scene  # noqa: E402
from comparison.pipeline.scene import load_toml  # noqa: E402
from comparison.pipeline.store import verify_run  # noqa: E402
from comparison.runs.sweep import plan, run_sweep  # noqa: E402

SUMMARY = ["point", "replicate", "seed", "key"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def _tasks(steps: int, values: str, replicates: int):
    raw = load_toml(resolve_scene("fig2"))
    return plan(raw, {"shell.r0_over_dr": values.split(",")}, replicates=replicates, root_seed=7,
                overrides=[f"shell.steps={steps}"])


def _summaries(df: pd.DataFrame) -> pd.DataFrame:
    cols = SUMMARY + sorted(c for c in df.columns if c.startswith("summary."))
    return df[cols].sort_values(["point", "replicate"]).reset_index(drop=True)


def test_dask_sweep_bit_identical_to_local(cluster, tmp_path):
    tasks = _tasks(3000, "3,5", 2)
    local = run_sweep(tasks, tmp_path / "local")
    dask = run_sweep(tasks, tmp_path / "dask", scheduler=cluster.scheduler_address, workers=2)
    assert not dask["cached"].any()
    # exact equality of every summary number (floats included), not a tolerance
    pd.testing.assert_frame_equal(_summaries(local), _summaries(dask), check_exact=True)
    # the workers wrote the run directories, whole and verified, into the shared store path
    for key in dask["key"]:
        assert verify_run(tmp_path / "dask" / "runs" / key) == []
    assert (tmp_path / "dask" / "sweep.parquet").exists()


def test_cli_scheduler_address(cluster, tmp_path, capsys):
    args = ["sweep", "fig2", "--out", str(tmp_path / "o"), "--vary", "shell.r0_over_dr=4,6", "--set",
            "shell.steps=3000", "--scheduler", cluster.scheduler_address, "--quiet"]
    assert cli.main(args) == 0
    assert json.loads(capsys.readouterr().out) == {"out": str(tmp_path / "o"), "runs": 2, "cached": 0}
    assert cli.main(args) == 0  # a second time: both cached
    assert json.loads(capsys.readouterr().out)["cached"] == 2


@pytest.mark.parametrize("value, needle", [("localhost:8786", "expected 'local' or a scheduler address"),
                                           ("", "expected 'local'")])
def test_bad_scheduler_refused_before_work(tmp_path, capsys, value, needle):
    assert cli.main(["sweep", "fig2", "--out", str(tmp_path / "o"), "--vary", "shell.steps=10,20",
                     "--scheduler", value, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_killed_worker_loses_no_run(cluster, tmp_path):
    tasks = _tasks(10_000, "3,4,5", 2)  # 6 runs
    with distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
    killed = []

    def kill_one_after_two(fraction, message=""):
        if not killed and fraction >= 1 / len(tasks):
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    df = run_sweep(tasks, tmp_path / "o", scheduler=cluster.scheduler_address, workers=2,
                   progress=kill_one_after_two)
    assert killed, "the sweep ended before a worker could be killed"
    assert len(df) == len(tasks) and set(df["key"]) == {t["key"] for t in tasks}
    for key in df["key"]:
        assert verify_run(tmp_path / "o" / "runs" / key) == []
    # the rerun tasks give the numbers a local run gives
    local = run_sweep(tasks[:2] + tasks[-2:], tmp_path / "local")
    merged = _summaries(df).merge(_summaries(local), on=SUMMARY, suffixes=("", "_local"))
    assert len(merged) == 4
    for c in (c for c in merged.columns if c.startswith("summary.") and not c.endswith("_local")):
        assert merged[c].equals(merged[f"{c}_local"]), c


def test_unreachable_scheduler_one_line_exit_1_nothing_written(tmp_path, capsys, monkeypatch):
    from comparison.runs import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1)
    assert cli.main(["sweep", "fig2", "--out", str(tmp_path / "o"), "--vary", "shell.steps=10,20",
                     "--scheduler", "tcp://127.0.0.1:9", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
