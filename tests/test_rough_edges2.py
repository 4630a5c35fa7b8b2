"""Rough edges II (issue 25): data safety of the store, scenes and output paths; what a new user sees.

Each test fails on the code the issue was filed against.
"""
from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from comparison.commands import main as cli
from comparison.pipeline import store
from comparison.commands.options import check_out_dir
from comparison.pipeline.scene import SceneError, apply_overrides, load_toml


def _table(n=20):
    return pd.DataFrame({"i": np.arange(n), "x": np.linspace(0.0, 1.0, n)})


def _write(out):
    return store.write_run(out, config={"model": "m"}, seed=1, summary={"s": 1}, tables={"a": _table()})


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _host() -> str:
    # written out here, not taken from the store: the name a temporary of this host carries
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40]


# --- the store removes only its own temporaries of dead writers ------------------------------------

def test_a_users_hidden_tmp_files_survive_a_write(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    mine = {".notes.tmp": b"my notes", ".a.parquet.x1.tmp": b"not the store's name",
            f".a.parquet.egress-otherhost-{_dead_pid()}-abc.tmp": b"another host's writer"}
    for name, data in mine.items():
        (out / name).write_bytes(data)
    _write(out)
    for name, data in mine.items():
        assert (out / name).read_bytes() == data


def test_through_a_symlinked_out_nothing_of_the_users_is_removed(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / ".notes.tmp").write_text("keep")
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    _write(link)
    assert (real / ".notes.tmp").read_text() == "keep"
    assert (real / "run.json").is_file()


def test_a_dead_writers_temporary_is_removed_and_a_live_ones_kept(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    dead = out / f".a.parquet.egress-{_host()}-{_dead_pid()}-k1x2y3.tmp"
    dead.write_bytes(b"half")
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = out / f".b.parquet.egress-{_host()}-{sleeper.pid}-z9.tmp"
        live.write_bytes(b"being written")
        _write(out)
        assert not dead.exists()
        assert live.read_bytes() == b"being written"
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_symlink_named_like_a_temporary_is_not_followed(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    (out / f".a.parquet.egress-{_host()}-{_dead_pid()}-q.tmp").symlink_to(target)
    _write(out)
    assert target.read_text() == "keep"


def test_a_temporary_being_written_survives_another_write_into_the_same_directory(tmp_path):
    # two sweeps into one --out: one writer's temporary must not vanish under it
    out = tmp_path / "r"
    with store.atomic_path(out / "c.parquet") as tmp:
        tmp.write_bytes(b"first writer")
        _write(out)  # the second writer starts while the first is mid-write
    assert (out / "c.parquet").read_bytes() == b"first writer"


def test_the_store_names_its_temporaries_with_host_and_pid(tmp_path):
    with store.atomic_path(tmp_path / "t.json") as tmp:
        assert tmp.name.startswith(f".t.json.egress-{_host()}-{os.getpid()}-") and tmp.name.endswith(".tmp")
        tmp.write_text("{}")


def test_a_run_json_nested_too_deeply_is_a_store_error(tmp_path):
    (tmp_path / "run.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(store.StoreError, match="run.json: not a run record"):
        store.read_record(tmp_path)


# --- scenes nested deeply: one line, exit 2 --------------------------------------------------------

@pytest.mark.parametrize("value", ["[" * 1000 + "]" * 1000, "{a=" * 1000 + "1" + "}" * 1000, "[" * 200_000],
                         ids=["arrays", "inline_tables", "unclosed_200000"])
def test_a_scene_nested_1000_deep_is_one_line(tmp_path, capsys, value):
    scene = tmp_path / "deep.toml"
    scene.write_text(f'model = "shell"\n[shell]\nr0_over_dr = {value}\n')
    with pytest.raises(SceneError, match="nested too deeply"):
        load_toml(scene)
    assert cli.main(["validate", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "deep.toml: arrays or inline tables nested too deeply" in err


def test_a_set_value_nested_1000_deep_is_one_line():
    with pytest.raises(SceneError, match="--set value .*nested too deeply"):
        apply_overrides({}, ["shell.r0_over_dr=" + "[" * 1000 + "]" * 1000])


# --- output paths ----------------------------------------------------------------------------------

def test_out_with_dotdot_leaves_no_stray_directories(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = check_out_dir("a/x/../../b")
    assert out == tmp_path / "b"
    _write(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_out_with_dotdot_through_a_symlink_goes_where_the_kernel_goes(tmp_path, monkeypatch):
    (tmp_path / "far" / "deep").mkdir(parents=True)
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "link").symlink_to(tmp_path / "far" / "deep")
    monkeypatch.chdir(tmp_path / "here")
    assert check_out_dir("link/../b") == tmp_path / "far" / "b"


def test_reproduces_staging_directory_is_ignored_by_git():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if subprocess.run(["git", "-C", root, "rev-parse"], capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    probe = subprocess.run(["git", "-C", root, "check-ignore", "-q", ".egress-out.staging-k2j3/summary.json"])
    assert probe.returncode == 0


# --- outputs written as one set ------------------------------------------------------------------------

def _set(out, files, command="avalanches"):
    def writer(text):
        return lambda p: p.write_text(text)
    return store.write_set(out, {n: writer(t) for n, t in files.items()}, command=command)


def test_an_interrupted_write_phase_leaves_the_previous_set_whole(tmp_path):
    out = tmp_path / "o"
    _set(out, {"a.json": "old a", "report.md": "old report", "fig.png": "old fig"})

    def boom(path):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.write_set(out, {"a.json": lambda p: p.write_text("new a"), "report.md": boom}, command="avalanches")
    assert {p.name: p.read_text() for p in out.iterdir() if p.name != store.MANIFEST} == \
        {"a.json": "old a", "report.md": "old report", "fig.png": "old fig"}
    assert sorted(store.read_manifest(out)["files"]) == ["a.json", "fig.png", "report.md"]
    assert not [p for p in out.iterdir() if p.name.startswith(".egress-set-")]


def test_a_rerun_with_other_options_leaves_no_file_of_the_previous_set(tmp_path):
    out = tmp_path / "o"
    _set(out, {"a.json": "times", "lapse_ccdf.png": "times only", "report.md": "r1"})
    (out / "notes.txt").write_text("mine")
    _set(out, {"a.json": "sizes", "report.md": "r2"})
    assert sorted(p.name for p in out.iterdir()) == sorted([store.MANIFEST, "a.json", "notes.txt", "report.md"])
    assert (out / "notes.txt").read_text() == "mine"


def test_ctrl_c_during_the_commit_is_held_until_the_set_is_in_place(tmp_path):
    import signal

    out = tmp_path / "o"
    _set(out, {"a.txt": "old", "b.txt": "old"})

    def interrupt_then_write(path):
        path.write_text("new")

    with pytest.raises(KeyboardInterrupt):
        with store.deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)  # arrives inside the commit
            store.write_set(out, {"a.txt": interrupt_then_write, "b.txt": interrupt_then_write}, command="x")
    assert (out / "a.txt").read_text() == "new" and (out / "b.txt").read_text() == "new"


def test_calibrate_writes_its_outputs_as_one_set(tmp_path, monkeypatch):
    from comparison.commands import calibrate as cmd

    out = tmp_path / "cal"
    _set(out, {"calibration.json": "{}", "report.md": "old", "crossval.csv": "old"}, command="calibrate")

    def half(cal, stage):
        (stage / "calibration.json").write_text('{"new": 1}')
        raise KeyboardInterrupt  # Ctrl-C while the figures are drawn

    monkeypatch.setattr(cmd, "_write_files", half)
    with pytest.raises(KeyboardInterrupt):
        cmd.write_outputs(object(), out)
    assert (out / "calibration.json").read_text() == "{}" and (out / "report.md").read_text() == "old"


# --- --out into a directory that is not the command's own ------------------------------------------------

def test_out_into_an_unrelated_non_empty_directory_is_refused(tmp_path, capsys):
    (tmp_path / "sizes.txt").write_text("\n".join(str(k) for k in [1, 2, 3, 1, 4, 2, 5, 1, 1, 2] * 3) + "\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.md").write_text("my own report")
    assert cli.main(["avalanches", str(tmp_path / "sizes.txt"), "--sizes", "--out", str(mine), "--resamples", "0",
                     "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "not empty and not an earlier output of 'egress avalanches'" in err and "report.md" in err
    assert (mine / "report.md").read_text() == "my own report"
    # a new directory, then the same one again: the command's own output is replaced
    fresh = tmp_path / "fresh"
    for _ in range(2):
        assert cli.main(["avalanches", str(tmp_path / "sizes.txt"), "--sizes", "--out", str(fresh),
                         "--resamples", "0", "--quiet"]) == 0
    assert store.read_manifest(fresh)["command"] == "avalanches"
    # another command's output is not this one's
    assert cli.main(["run", "fig1a", "--out", str(fresh), "--quiet"]) == 2
    assert "it is the output of 'egress avalanches'" in capsys.readouterr().err


# --- egress avalanches: numbers from files, units, wording ------------------------------------------------

def _bursty(seed=5, n_bursts=60):
    rng = np.random.default_rng(seed)
    t, cur = [], 0.0
    for _ in range(n_bursts):
        for _ in range(rng.geometric(1 / 8)):
            cur += rng.exponential(0.3)
            t.append(cur)
        cur += 3.0 * (1.0 + rng.pareto(1.0))
    return np.asarray(t)


FAST = ["--resamples", "49", "--bootstrap", "10", "--quiet"]


def test_an_avalanche_size_of_1e30_is_refused_with_a_line(tmp_path, capsys):
    (tmp_path / "s.txt").write_text("\n".join(["3", "1", "2", "1e30"] * 10) + "\n")
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("error")  # not a RuntimeWarning and a dropped value
        assert cli.main(["avalanches", str(tmp_path / "s.txt"), "--sizes", "--out", str(tmp_path / "o"), *FAST]) == 2
    err = capsys.readouterr().err
    assert "avalanche size 1e+30 in row 4 is out of range" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_run_id_of_1e20_is_refused_not_wrapped(tmp_path, capsys):
    t = _bursty()
    runs = np.where(np.arange(t.size) < t.size // 2, 1e20, 1.0)
    (tmp_path / "ev.csv").write_text("run,t\n" + "\n".join(f"{r:.17g},{x:.17g}" for r, x in zip(runs, t)) + "\n")
    assert cli.main(["avalanches", str(tmp_path / "ev.csv"), "--column", "t", "--out", str(tmp_path / "o"), *FAST]) == 2
    assert "column 'run': 1e+20 in row 1" in capsys.readouterr().err


def test_a_hopper_runs_events_are_in_sqrt_d_over_g_by_default(tmp_path, capsys):
    t = _bursty()
    store.write_run(tmp_path / "run", config={"model": "hopper"}, seed=0, summary={},
                    tables={"events": pd.DataFrame({"run": 0, "particle": np.arange(t.size), "t": t})})
    assert cli.main(["avalanches", str(tmp_path / "run"), "--out", str(tmp_path / "o"), *FAST]) == 0
    report = (tmp_path / "o" / "report.md").read_text()
    assert "sqrt(d/g)" in report and " s)" not in report and " s," not in report
    assert cli.main(["avalanches", str(tmp_path / "run" / "events.parquet"), "--column", "t", "--out",
                     str(tmp_path / "o2"), *FAST]) == 0
    assert "sqrt(d/g)" in (tmp_path / "o2" / "report.md").read_text()


def test_the_report_gives_the_verdicts_reason_and_no_none(tmp_path):
    t = _bursty()
    (tmp_path / "ev.csv").write_text("t\n" + "\n".join(f"{x:.17g}" for x in t) + "\n")
    assert cli.main(["avalanches", str(tmp_path / "ev.csv"), "--column", "t", "--t-clog", "20", "--out",
                     str(tmp_path / "o"), *FAST]) == 0
    report = (tmp_path / "o" / "report.md").read_text()
    assert "p of 'flowing'" not in report  # a p-value of another test beside the interval's verdict
    assert "None" not in report and "nan" not in report
    verdict = json.loads((tmp_path / "o" / "avalanches.json").read_text())["tail"]["verdict"]
    reason = {"undecided": "contains 2", "flowing": "lies above 2", "clogged": "at or below 2"}[verdict]
    assert reason in report
