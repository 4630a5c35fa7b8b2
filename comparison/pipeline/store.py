"""The results store: one directory per run, written atomically.

A run directory holds

- ``run.json``: the resolved scene configuration, the seed, the package version, the run key
  (sha256 of the canonical configuration + seed + version), wall time, the summary numbers and,
  per table, its file name, byte size and sha256 (``"tables": {name: {"file", "bytes",
  "sha256"}}``);
- ``<table>.parquet``: one file per result table, with the same JSON in the Parquet schema
  metadata under the key ``egress``, so a table copied elsewhere still says where it came from.

Every file is first written under a temporary name in the same directory and then moved into
place with :func:`os.replace` (atomic on POSIX). ``run.json`` is removed first and written last,
so a directory with a ``run.json`` always describes complete tables; a failure midway leaves no
temporary file behind. A killed process (SIGKILL skips the clean-up) may leave its temporaries,
named ``.<file>.egress-<host>-<pid>-<token>.tmp``; the next write into that directory removes those
whose writer is dead (same host, no such process) and nothing else: not a user's hidden ``*.tmp``,
not the temporaries of a writer that is still running (two runs writing one directory at once).

A record is trusted only if its tables are whole: :func:`verify_run` compares each file's size
and sha256 with ``run.json`` (a truncated or bit-flipped file after a disk fault); :func:`read_run`
refuses a run that fails it. Reading the store parses JSON and Parquet only: nothing from it is
unpickled or executed, and table paths are confined to the run directory.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import signal
import socket
import stat
import tempfile
import threading
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import pandas as pd

__all__ = ["package_version", "run_key", "atomic_path", "write_json", "write_run", "read_run",
           "read_record", "verify_run", "StoreError", "RUN_FILE", "remove_stale_temporaries",
           "temporary_prefix", "write_set", "staged_set", "read_manifest", "MANIFEST", "deferred_interrupt"]

#: the record of a set of files written together by :func:`write_set` (hidden; names the command
#: and the files, so a rerun replaces exactly them and recognises its own previous output)
MANIFEST = ".egress-output.json"

RUN_FILE = "run.json"
# Keys of a configuration that do not change results, so not part of the run key.
_PROSE_KEYS = ("name", "description", "max_output_gb")


class StoreError(Exception):
    """A run directory's record or tables are missing, unreadable or do not match their checksums."""


def package_version() -> str:
    """Installed version of egress ("unknown" when run from a bare source tree)."""
    try:
        return metadata.version("egress")
    except metadata.PackageNotFoundError:
        return "unknown"


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def run_key(config: Mapping[str, Any], seed: int, version: str | None = None) -> str:
    """Content key of a run: sha256 of canonical JSON of (config without prose and the output
    limit, seed, version)."""
    cfg = {k: v for k, v in config.items() if k not in _PROSE_KEYS}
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


def _umask() -> int:
    """The process umask (read by setting and restoring it; there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _host_tag() -> str:
    """This host's name as it appears in a temporary's name (letters, digits, '_' only)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40] or "host"


# .<file>.egress-<host>-<pid>-<token>.tmp, where <token> is mkstemp's random part
_TEMPORARY = re.compile(r"^\..+\.egress-(?P<host>[A-Za-z0-9_]+)-(?P<pid>[0-9]{1,10})-[A-Za-z0-9_]+\.tmp$")
# .egress-set-<host>-<pid>-<token>: write_set's staging directory
_STAGING = re.compile(r"^\.egress-set-(?P<host>[A-Za-z0-9_]+)-(?P<pid>[0-9]{1,10})-[A-Za-z0-9_]+$")


def temporary_prefix(path: Path) -> str:
    """Name prefix of this process's temporaries for ``path`` (the writer's host and pid in it,
    so a later write can tell a dead writer's leftovers from a running writer's files)."""
    return f".{path.name}.egress-{_host_tag()}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return True  # not a process of ours: never treat as dead
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists (another user's) or cannot tell: keep its files
    return True


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was. The
    temporary's name carries this host and process id (:func:`temporary_prefix`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(path), suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600; a result file gets what open() would give it under the umask
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (NaN and inf stored as null)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n")


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _write_table(path: Path, df: pd.DataFrame, meta_json: str) -> dict:
    """Write one table atomically; returns its entry of ``run.json`` (file, bytes, sha256)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"egress"] = meta_json.encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
        entry = {"file": path.name, "bytes": tmp.stat().st_size, "sha256": sha256_file(tmp)}
    return entry


def remove_stale_temporaries(out: str | Path) -> list[Path]:
    """Remove the temporaries of dead writers in ``out`` (not recursive); returns what was removed.

    Only regular files of this user named like :func:`atomic_path`'s temporaries, written on this
    host by a process that no longer exists, are removed (a killed process's leftovers). A
    user's own ``.notes.tmp``, a symlink, another host's file (the writer may be alive there) and
    the temporaries of a running writer are left alone.
    """
    out = Path(out)
    host, uid, removed = _host_tag(), os.getuid(), []
    try:
        entries = list(os.scandir(out))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMPORARY.match(entry.name) or _STAGING.match(entry.name)
        if m is None or m["host"] != host:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        kind_ok = stat.S_ISREG(st.st_mode) if m.re is _TEMPORARY else stat.S_ISDIR(st.st_mode)
        if not kind_ok or st.st_uid != uid or _pid_alive(int(m["pid"])):
            continue
        with contextlib.suppress(OSError):
            if m.re is _TEMPORARY:
                os.unlink(entry.path)
            else:
                shutil.rmtree(entry.path)
            removed.append(Path(entry.path))
    return removed


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) for the duration of a short commit; raise it afterwards.

    Used around the few renames that replace one set of files by another, so an interrupt leaves
    the old set or the new one, never a mix. Outside the main thread signals cannot be held; the
    commit then runs unprotected.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def read_manifest(out: str | Path) -> dict | None:
    """The :data:`MANIFEST` of a directory written by :func:`write_set` (None if absent or not one)."""
    try:
        m = json.loads((Path(out) / MANIFEST).read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(m, dict) or not isinstance(m.get("command"), str) or not isinstance(m.get("files"), list) \
            or not all(isinstance(f, str) and _plain_name(f) for f in m["files"]):
        return None
    return m


def _plain_name(name: str) -> bool:
    return bool(name) and name not in (".", "..", MANIFEST) and "/" not in name and "\\" not in name \
        and "\0" not in name


@contextlib.contextmanager
def staged_set(out: str | Path, *, command: str) -> Iterator[Path]:
    """Yield a hidden staging directory inside ``out``; on success move what was written there
    into ``out`` as one set (see :func:`write_set`), on an exception discard it."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    staging = Path(tempfile.mkdtemp(prefix=f".egress-set-{_host_tag()}-{os.getpid()}-", dir=out))
    try:
        yield staging
        names = sorted(p.name for p in staging.iterdir())
        for name in names:
            if not _plain_name(name) or not (staging / name).is_file() or (staging / name).is_symlink():
                raise OSError(f"{command}: {name} in the set is not a plain file")
            os.chmod(staging / name, 0o666 & ~_umask())
        old = read_manifest(out)
        previous = set(old["files"]) if old else set()
        record = {"command": command, "files": names, "egress_version": package_version(),
                  "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        with deferred_interrupt():
            (out / MANIFEST).unlink(missing_ok=True)
            for name in names:
                os.replace(staging / name, out / name)
            for name in sorted(previous - set(names)):
                with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                    (out / name).unlink()
            write_json(out / MANIFEST, record)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_set(out: str | Path, writers: Mapping[str, Callable[[Path], Any]], *, command: str) -> list[str]:
    """Write a set of files into ``out`` as one: all of them, or (interrupted, failed) none.

    ``writers`` maps a file name (no directories) to a function that writes that file at the path
    it is given. Every file is first written into a hidden staging directory inside ``out``
    (:func:`staged_set`); only when all are written are they moved into place, with Ctrl-C held for
    those renames (:func:`deferred_interrupt`): the manifest of the previous set (:data:`MANIFEST`)
    is removed first, the new files replace the old, the previous set's files that the new one
    does not have are removed (only names its manifest lists: nothing else in ``out`` is touched),
    and the new manifest is written last. A crash (SIGKILL, power) inside those renames leaves no
    manifest, so the directory is not taken for a complete set. Returns the names written.
    """
    names = list(writers)
    for name in names:
        if not _plain_name(name):
            raise ValueError(f"write_set: {name!r} is not a plain file name")
    with staged_set(out, command=command) as staging:
        for name in names:
            writers[name](staging / name)
            if not (staging / name).is_file():
                raise OSError(f"write_set: the writer of {name} wrote no file")
    return names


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
        "tables": {},
        "wall_time_s": wall_time_s,
    }
    out.mkdir(parents=True, exist_ok=True)
    # Invalidate any previous record before its tables are replaced.
    (out / RUN_FILE).unlink(missing_ok=True)
    remove_stale_temporaries(out)
    meta_json = _canonical({k: record[k] for k in ("egress_version", "key", "seed", "config")})
    for name, df in tables.items():
        record["tables"][name] = _write_table(out / f"{name}.parquet", df, meta_json)
    write_json(out / RUN_FILE, record)
    return record


def read_record(out_dir: str | Path) -> dict:
    """The parsed ``run.json`` of a run directory (:class:`StoreError` if missing or not JSON)."""
    run_file = Path(out_dir) / RUN_FILE
    try:
        record = json.loads(run_file.read_text())
    except FileNotFoundError:
        raise StoreError(f"{run_file}: no complete run here (run.json missing)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{run_file}: unreadable ({exc})") from None
    except RecursionError:
        raise StoreError(f"{run_file}: not a run record (nested too deeply to be one)") from None
    if not isinstance(record, dict) or not isinstance(record.get("tables"), dict):
        raise StoreError(f"{run_file}: not a run record (no 'tables')")
    return record


def _table_path(out: Path, name: Any, entry: Any) -> Path:
    if not isinstance(name, str) or not name.isidentifier() or not isinstance(entry, dict) \
            or entry.get("file") != f"{name}.parquet":
        raise StoreError(f"{out / RUN_FILE}: table {name!r} has no valid entry (file, bytes, sha256)")
    return out / entry["file"]


def verify_run(out_dir: str | Path, record: Mapping[str, Any] | None = None) -> list[str]:
    """Check every table of a run against the size and sha256 in ``run.json``.

    Returns the problems, one line each naming the file (empty: the run is whole). A record
    written before checksums existed counts as unverifiable.
    """
    out = Path(out_dir)
    record = read_record(out) if record is None else record
    problems = []
    for name, entry in record["tables"].items():
        try:
            path = _table_path(out, name, entry)
        except StoreError as exc:
            problems.append(str(exc))
            continue
        if not {"bytes", "sha256"} <= set(entry):
            problems.append(f"{path}: no checksum in run.json")
            continue
        try:
            size = path.stat().st_size
        except OSError as exc:
            problems.append(f"{path}: missing ({exc.strerror})")
            continue
        if size != entry["bytes"]:
            problems.append(f"{path}: {size} bytes, run.json says {entry['bytes']} (truncated or replaced)")
        elif sha256_file(path) != entry["sha256"]:
            problems.append(f"{path}: sha256 differs from run.json (corrupted)")
    return problems


def read_run(out_dir: str | Path, *, verify: bool = True) -> tuple[dict, dict[str, pd.DataFrame]]:
    """Read a run directory written by :func:`write_run`: (record, tables).

    With ``verify`` (default) a table that does not match its checksum raises :class:`StoreError`.
    Only JSON and Parquet are parsed (pyarrow >= 15 does not unpickle extension types).
    """
    import pyarrow.parquet as pq

    out = Path(out_dir)
    record = read_record(out)
    if verify:
        problems = verify_run(out, record)
        if problems:
            raise StoreError("; ".join(problems))
    tables = {name: pq.read_table(_table_path(out, name, entry)).to_pandas()
              for name, entry in record["tables"].items()}
    return record, tables
