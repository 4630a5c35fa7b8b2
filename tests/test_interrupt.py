"""Stopping long work: Ctrl-C gives exit 130 and no half record; SIGKILL of a sweep resumes;
runs whose tables would be too large are refused up front."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from comparison.commands import main as cli
from comparison.pipeline.store import verify_run

EGRESS = [sys.executable, "-m", "comparison.commands.main"]


def _wait_for(predicate, proc, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _complete_runs(out: Path) -> list[Path]:
    return [p.parent for p in (out / "runs").glob("*/run.json")] if (out / "runs").exists() else []


def test_keyboard_interrupt_in_model_exit_130_no_record(dummy_model, tmp_path, monkeypatch, capsys):
    def interrupted(config, *, seed, progress):
        raise KeyboardInterrupt

    monkeypatch.setattr(dummy_model, "run", interrupted)
    scene = tmp_path / "s.toml"
    scene.write_text('model = "dummy"\n')
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not (tmp_path / "o" / "run.json").exists()


def test_interrupted_sweep_keeps_finished_runs_writes_no_sweep_table(dummy_model, tmp_path, monkeypatch):
    real = dummy_model.run

    def third_interrupts(config, *, seed, progress):
        if len(dummy_model.calls) == 2:
            raise KeyboardInterrupt
        return real(config, seed=seed, progress=progress)

    monkeypatch.setattr(dummy_model, "run", third_interrupts)
    scene = tmp_path / "s.toml"
    scene.write_text('model = "dummy"\n')
    args = ["sweep", str(scene), "--out", str(tmp_path / "o"), "--vary", "grid.n=1,2,3,4", "--quiet"]
    assert cli.main(args) == 130
    assert not (tmp_path / "o" / "sweep.parquet").exists()
    assert len(_complete_runs(tmp_path / "o")) == 2
    monkeypatch.setattr(dummy_model, "run", real)
    assert cli.main(args) == 0
    assert pd.read_parquet(tmp_path / "o" / "sweep.parquet")["cached"].tolist() == [True, True, False, False]


def test_sigint_stops_a_long_run_exit_130(tmp_path):
    # A continuum run of minutes; Ctrl-C (SIGINT) after it has started. The continuum solver checks
    # for interrupts between output times, so the run has many (1000) short ones.
    out = tmp_path / "o"
    scene = tmp_path / "long.toml"
    scene.write_text('model = "continuum"\nname = "long"\neffects = ["geometric_source"]\n'
                     '[initial]\nprofile = "uniform"\nrho = 0.5\n[grid]\nn_cells = 1000\n'
                     '[output]\nt_end = 2e4\nn_profiles = 1000\n')
    proc = subprocess.Popen([*EGRESS, "run", str(scene), "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # started: the progress line of the first output time (stderr is not a TTY: plain lines)
        first = proc.stderr.readline()
        assert "long" in first, first
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not (out / "run.json").exists()


def test_sigkill_mid_sweep_then_resume(tmp_path):
    out = tmp_path / "o"
    args = [*EGRESS, "sweep", "fig2", "--out", str(out), "--vary", "shell.r0_over_dr=4,5,6,7", "--replicates", "2",
            "--set", "shell.steps=20000", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert _wait_for(lambda: len(_complete_runs(out)) >= 2, proc), "sweep ended or stalled before 2 runs"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    done = _complete_runs(out)
    assert 2 <= len(done) < 8 and not (out / "sweep.parquet").exists()
    for run in done:  # every record left behind describes whole tables
        assert verify_run(run) == []
    res = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["runs"] == 8 and report["cached"] >= len(done)
    assert all(verify_run(run) == [] for run in _complete_runs(out)) and len(_complete_runs(out)) == 8


def test_too_large_output_refused_before_work(tmp_path, capsys):
    scene = tmp_path / "big.toml"
    scene.write_text('model = "continuum"\neffects = ["geometric_source"]\n[initial]\nprofile = "uniform"\n'
                     '[grid]\nn_cells = 2000000\n[output]\nn_profiles = 500\n')
    # 3 columns x 8 bytes x 2e6 cells x 500 profiles = 24 GB
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "max_output_gb" in err and "estimated at 24 GB" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
    assert cli.main(["sweep", str(scene), "--out", str(tmp_path / "o"), "--vary", "grid.stretch=1,1.01",
                     "--quiet"]) == 2
    assert "estimated at 24 GB" in capsys.readouterr().err and not (tmp_path / "o").exists()
    assert cli.main(["validate", str(scene)]) == 2  # validate applies the same limit
    capsys.readouterr()
    assert cli.main(["validate", str(scene), "--set", "max_output_gb=30"]) == 0


@pytest.mark.parametrize("scene", ["fig1a", "fig1b", "channel"])
def test_continuum_estimate_bounds_the_written_tables(scene, tmp_path):
    from comparison.models.continuum import estimate_output_bytes
    from comparison.runs.runner import load_scene, run_scene

    cfg = load_scene(scene, ["grid.n_cells=200"])
    record = run_scene(cfg, tmp_path, seed=0)
    from comparison.pipeline.store import read_run

    _, tables = read_run(tmp_path)
    in_memory = sum(int(df.memory_usage(index=False).sum()) for df in tables.values())
    est = estimate_output_bytes(cfg)
    # the estimate counts every value at 8 bytes: exact for the all-float64 tables
    assert est == in_memory, (est, in_memory)
    # on disk: at most the values plus a fixed Parquet footer and provenance metadata per file
    assert sum(e["bytes"] for e in record["tables"].values()) < est + 16_000 * len(tables)


def test_sigint_stops_a_parallel_sweep_and_its_workers(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([*EGRESS, "sweep", "fig2", "--out", str(out), "--vary", "shell.r0_over_dr=4,5",
                             "--replicates", "2", "--workers", "2", "--set", "shell.steps=50000000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    def children():
        return subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()

    try:
        assert _wait_for(lambda: len(children()) >= 2, proc), "the worker processes did not start"
        workers = [int(pid) for pid in children()]
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert not (out / "sweep.parquet").exists() and _complete_runs(out) == []
    # the pool's worker processes were stopped with the sweep, not left running their 50M-step runs
    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return Path(f"/proc/{pid}/stat").exists() and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"

    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers), f"workers {workers} still running"
