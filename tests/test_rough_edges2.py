"""Rough edges II (issue 25): data safety of the store, scenes and output paths; what a new user sees.

Each test fails on the code the issue was filed against.
"""
from __future__ import annotations

import os
import re
import socket
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from comparison.pipeline import cli, store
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
