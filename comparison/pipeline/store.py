"""The results store: one directory per run, written atomically.

A run directory holds

- ``run.json``: the resolved scene configuration, the seed, the package version, the run key
  (sha256 of the canonical configuration + seed + version), wall time and the summary numbers;
- ``<table>.parquet``: one file per result table, with the same JSON in the Parquet schema
  metadata under the key ``egress``, so a table copied elsewhere still says where it came from.

Every file is first written under a temporary name in the same directory and then moved into
place with :func:`os.replace` (atomic on POSIX). ``run.json`` is removed first and written last,
so a directory with a ``run.json`` always describes complete tables; a failure midway leaves no
temporary file behind.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator, Mapping

import pandas as pd

__all__ = ["package_version", "run_key", "atomic_path", "write_json", "write_run", "read_run"]

RUN_FILE = "run.json"


def package_version() -> str:
    """Installed version of egress ("unknown" when run from a bare source tree)."""
    try:
        return metadata.version("egress")
    except metadata.PackageNotFoundError:
        return "unknown"


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def run_key(config: Mapping[str, Any], seed: int, version: str | None = None) -> str:
    """Content key of a run: sha256 of canonical JSON of (config without prose, seed, version)."""
    cfg = {k: v for k, v in config.items() if k not in ("name", "description")}
    payload = {"config": cfg, "seed": int(seed), "version": version or package_version()}
    return hashlib.sha256(_canonical(payload).encode()).hexdigest()


def _jsonable(x: Any) -> Any:
    """JSON fallback for numpy scalars/arrays and paths; non-finite floats become None."""
    import numpy as np

    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (int, float, str, bool)) or x is None:
        return x
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    raise TypeError(f"cannot store {type(x).__name__} in JSON")


def _clean(obj: Any) -> Any:
    # json.dumps writes NaN/Infinity, which is not JSON; map them to null first.
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return _jsonable(obj)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (NaN and inf stored as null)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n")


def _write_table(path: Path, df: pd.DataFrame, meta_json: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"egress"] = meta_json.encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def write_run(out_dir: str | Path, *, config: Mapping[str, Any], seed: int,
              summary: Mapping[str, Any], tables: Mapping[str, pd.DataFrame],
              wall_time_s: float | None = None) -> dict:
    """Write one run (tables first, ``run.json`` last) and return the run record."""
    out = Path(out_dir)
    for name in tables:
        if not name.isidentifier():
            raise ValueError(f"table name {name!r}: expected a Python identifier")
    record = {
        "egress_version": package_version(),
        "key": run_key(config, seed),
        "seed": int(seed),
        "config": _clean(dict(config)),
        "summary": _clean(dict(summary)),
        "tables": {name: f"{name}.parquet" for name in tables},
        "wall_time_s": wall_time_s,
    }
    out.mkdir(parents=True, exist_ok=True)
    # Invalidate any previous record before its tables are replaced.
    (out / RUN_FILE).unlink(missing_ok=True)
    meta_json = _canonical({k: record[k] for k in ("egress_version", "key", "seed", "config")})
    for name, df in tables.items():
        _write_table(out / f"{name}.parquet", df, meta_json)
    write_json(out / RUN_FILE, record)
    return record


def read_run(out_dir: str | Path) -> tuple[dict, dict[str, pd.DataFrame]]:
    """Read a run directory written by :func:`write_run`: (record, tables)."""
    out = Path(out_dir)
    run_file = out / RUN_FILE
    if not run_file.exists():
        raise FileNotFoundError(f"{run_file}: no complete run here (run.json missing)")
    record = json.loads(run_file.read_text())
    tables = {name: pd.read_parquet(out / fname) for name, fname in record["tables"].items()}
    return record, tables
