"""Results store: atomic writes, complete records, provenance in the Parquet metadata."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from comparison.pipeline import store


def test_round_trip_and_metadata(tmp_path):
    df = pd.DataFrame({"t": [0.0, 1.0], "rho": [0.1, np.nan]})
    rec = store.write_run(tmp_path / "r", config={"model": "m", "a": 1}, seed=3,
                          summary={"x": np.float64(2.5), "bad": float("inf")}, tables={"profile": df})
    back, tables = store.read_run(tmp_path / "r")
    assert back["key"] == rec["key"] and back["seed"] == 3
    assert back["summary"] == {"x": 2.5, "bad": None}  # inf is not JSON: stored as null
    pd.testing.assert_frame_equal(tables["profile"], df)
    meta = json.loads(pq.read_schema(tmp_path / "r" / "profile.parquet").metadata[b"egress"])
    assert meta["key"] == rec["key"] and meta["config"]["a"] == 1
    # nothing temporary left behind
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["profile.parquet", "run.json"]


def test_key_depends_on_config_and_seed_not_on_prose():
    a = store.run_key({"model": "m", "x": 1, "name": "a"}, 1, "v")
    assert a == store.run_key({"x": 1, "model": "m", "name": "b", "description": "z"}, 1, "v")
    assert a != store.run_key({"model": "m", "x": 2}, 1, "v")
    assert a != store.run_key({"model": "m", "x": 1}, 2, "v")


def test_failed_write_leaves_no_partial_record(tmp_path, monkeypatch):
    out = tmp_path / "r"
    store.write_run(out, config={"model": "m"}, seed=1, summary={}, tables={"a": pd.DataFrame({"x": [1]})})

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(OSError):
        store.write_run(out, config={"model": "m"}, seed=2, summary={}, tables={"a": pd.DataFrame({"x": [2]})})
    # The old record is invalidated (its tables were about to be replaced) and no temp file is left.
    assert not (out / "run.json").exists()
    assert [p.name for p in out.iterdir()] == ["a.parquet"]
    with pytest.raises(store.StoreError, match="run.json missing"):
        store.read_run(out)


def test_bad_table_name(tmp_path):
    with pytest.raises(ValueError, match="table name"):
        store.write_run(tmp_path, config={}, seed=0, summary={}, tables={"a b": pd.DataFrame()})


def _one_run(path, n=50):
    df = pd.DataFrame({"i": np.arange(n), "x": np.linspace(0.0, 1.0, n)})
    return store.write_run(path, config={"model": "m"}, seed=1, summary={"s": 1}, tables={"a": df, "b": df})


def test_record_holds_size_and_checksum(tmp_path):
    rec = _one_run(tmp_path / "r")
    entry = rec["tables"]["a"]
    path = tmp_path / "r" / "a.parquet"
    assert entry["file"] == "a.parquet" and entry["bytes"] == path.stat().st_size
    import hashlib

    assert entry["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert store.verify_run(tmp_path / "r") == []


@pytest.mark.parametrize("damage, needle", [
    (lambda p: p.write_bytes(p.read_bytes()[:-7]), "truncated"),
    (lambda p: p.write_bytes(bytes([p.read_bytes()[0] ^ 1]) + p.read_bytes()[1:]), "sha256 differs"),
    (lambda p: p.unlink(), "missing"),
])
def test_damaged_table_is_named_and_refused(tmp_path, damage, needle):
    _one_run(tmp_path / "r")
    damage(tmp_path / "r" / "b.parquet")
    problems = store.verify_run(tmp_path / "r")
    assert len(problems) == 1 and "b.parquet" in problems[0] and needle in problems[0]
    with pytest.raises(store.StoreError, match="b.parquet"):
        store.read_run(tmp_path / "r")


def test_record_cannot_point_outside_its_directory(tmp_path):
    _one_run(tmp_path / "r")
    rec = json.loads((tmp_path / "r" / "run.json").read_text())
    rec["tables"]["a"]["file"] = "../../etc/passwd"
    (tmp_path / "r" / "run.json").write_text(json.dumps(rec))
    with pytest.raises(store.StoreError, match="no valid entry"):
        store.read_run(tmp_path / "r", verify=False)


def test_stale_temporaries_are_removed_by_the_next_write(tmp_path):
    import socket
    import subprocess
    import sys

    (tmp_path / "r").mkdir()
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()  # a writer killed mid-write: its pid no longer exists
    host = "".join(c if c.isalnum() or c == "_" else "_" for c in socket.gethostname())[:40]
    (tmp_path / "r" / f".a.parquet.egress-{host}-{child.pid}-x1.tmp").write_bytes(b"half")
    _one_run(tmp_path / "r")
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["a.parquet", "b.parquet", "run.json"]
