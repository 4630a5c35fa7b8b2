"""Sweeps: many scene runs over a parameter grid and replicate seeds, serial or in parallel.

Seeding: point ``i`` (row-major over the grid), replicate ``j`` runs with the integer seed
derived from ``SeedSequence(root, spawn_key=(i, j))``, so a run's result is the same whether it
runs alone, in a sweep of any size, on one core or on many.

Results: one run directory per task under ``out_dir/runs/<key>/`` (``comparison.pipeline.store``), where
``key`` is the content key of (configuration, seed, version). A task whose directory already holds
a complete ``run.json`` with that key is not run again (a cache), so an interrupted sweep resumes.
A cached run is used only if its tables match the sizes and sha256 in its ``run.json``; otherwise
it is recomputed, with a warning naming the run and the file. ``out_dir/sweep.parquet`` collects
one row per task: the varied values, the replicate, the seed, the key and the summary numbers.
Where runs execute (this process, local processes, a Dask cluster) is :mod:`comparison.runs.executors`.
"""
from __future__ import annotations

import concurrent.futures as cf
import itertools
import warnings
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from comparison import models
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.scene import SceneError, apply_overrides, validate
from comparison.pipeline.store import RUN_FILE, StoreError, atomic_path, read_record, run_key, verify_run

__all__ = ["task_seed", "parse_vary", "plan", "run_sweep", "cached_summary", "MAX_TASKS"]

MAX_TASKS = 1_000_000


def task_seed(root: int, *spawn_key: int) -> int:
    """Integer seed of the task with ``spawn_key`` under ``root`` (63-bit, for numba and CLI)."""
    ss = np.random.SeedSequence(root, spawn_key=tuple(int(k) for k in spawn_key))
    return int(ss.generate_state(1, np.uint64)[0] >> 1)


def parse_vary(items: Sequence[str]) -> dict[str, list[str]]:
    """Parse ``section.key=v1,v2,...`` items into {"section.key": ["v1", "v2", ...]}.

    A list value inside brackets is not split (``a.b=[1,2]`` is one value).
    """
    out: dict[str, list[str]] = {}
    for item in items:
        if "=" not in item:
            raise SceneError(f"--vary {item!r}: expected section.key=v1,v2,...")
        key, text = item.split("=", 1)
        if key.strip() in out:
            raise SceneError(f"--vary {key.strip()}: given twice; list all its values in one --vary")
        values = [text] if text.strip().startswith("[") else [v for v in text.split(",") if v.strip()]
        if not values:
            raise SceneError(f"--vary {item!r}: no values")
        out[key.strip()] = [v.strip() for v in values]
    return out


def plan(raw_scene: Mapping[str, Any], vary: Mapping[str, Sequence[str]], *, replicates: int,
         root_seed: int, overrides: Sequence[str] = ()) -> list[dict]:
    """Validate every point of the sweep (keys, ranges, output size) before any work starts;
    return the task list."""
    from comparison.runs.runner import check_output_size

    if replicates < 1:
        raise SceneError(f"--replicates: {replicates} is out of range; allowed: an integer >= 1")
    keys = list(vary)
    n_tasks = replicates * int(np.prod([len(vary[k]) for k in keys], dtype=np.float64))
    if n_tasks > MAX_TASKS:
        raise SceneError(f"sweep: {n_tasks:.0f} runs (grid points x replicates); allowed: at most {MAX_TASKS}")
    schemas = models.schemas()
    tasks = []
    for i, combo in enumerate(itertools.product(*(vary[k] for k in keys))):
        point = apply_overrides(apply_overrides(dict(raw_scene), overrides),
                                [f"{k}={v}" for k, v in zip(keys, combo)], option="--vary")
        config = validate(point, schemas)
        check_output_size(config)
        for j in range(replicates):
            seed = task_seed(root_seed, i, j)
            tasks.append({"point": i, "replicate": j, "seed": seed, "config": config,
                          "vary": dict(zip(keys, combo)), "key": run_key(config, seed)})
    return tasks


def cached_summary(run_dir: str | Path, key: str) -> tuple[dict | None, str | None]:
    """The summary of a complete, verified run in ``run_dir`` with this key, else (None, why).

    ``why`` is None when there is simply no run yet; otherwise it names the run and the file
    that failed verification (truncated, corrupted, missing), so the caller can warn.
    """
    run_dir = Path(run_dir)
    if not (run_dir / RUN_FILE).exists():
        return None, None
    try:
        record = read_record(run_dir)
    except StoreError as exc:
        return None, f"run {key[:12]}: {exc}; recomputing it"
    if record.get("key") != key:
        return None, f"run {key[:12]}: {run_dir / RUN_FILE} belongs to another run; recomputing it"
    problems = verify_run(run_dir, record)
    if problems:
        return None, f"run {key[:12]}: {'; '.join(problems)}; recomputing it"
    return record["summary"], None


def _run_task(task: dict, out_dir: str) -> dict:
    """Run one task unless its verified result is in the store; returns what the client needs."""
    from comparison.runs.runner import run_scene

    run_dir = Path(out_dir) / "runs" / task["key"]
    summary, why = cached_summary(run_dir, task["key"])
    if summary is not None:
        return {"cached": True, "summary": summary, "warning": None}
    record = run_scene(task["config"], run_dir, seed=task["seed"], progress=silent())
    return {"cached": False, "summary": record["summary"], "warning": why}


def _row(task: dict, result: dict) -> dict:
    row = {"point": task["point"], "replicate": task["replicate"], "seed": task["seed"], "key": task["key"],
           "cached": result["cached"]}
    row.update({k: task["config"][k.split(".")[0]][k.split(".")[1]] if "." in k else task["config"][k]
                for k in task["vary"]})
    row.update({f"summary.{k}": v for k, v in result["summary"].items()
                if isinstance(v, (int, float, str, bool)) or v is None})
    return row


def run_sweep(tasks: Iterable[dict], out_dir: str | Path, *, workers: int = 1,
              executor: cf.Executor | None = None, scheduler: str | None = None,
              progress: Progress | None = None) -> pd.DataFrame:
    """Run the tasks (from :func:`plan`) and write ``out_dir/sweep.parquet``.

    Where the runs execute (results never depend on it):

    - ``scheduler`` = ``"local"`` (a Dask ``LocalCluster`` of ``workers`` processes) or the
      address of a running Dask scheduler (``tcp://host:port``; its workers must see
      ``out_dir`` at the same path);
    - else ``executor``: any ``concurrent.futures.Executor``;
    - else ``workers`` > 1: a local process pool; ``workers`` = 1: this process.

    Every run directory is written by whoever runs it; ``sweep.parquet`` is written here, last,
    atomically. A cached run whose tables fail verification gets a warning naming the run and the
    file, and is recomputed. On KeyboardInterrupt the pending runs are cancelled, the local workers
    stopped, and no ``sweep.parquet`` is written; completed runs stay cached.
    """
    from comparison.runs import executors

    tasks = list(tasks)
    out = Path(out_dir)  # created by the first run written (nothing is written if none starts)
    progress = progress or silent()
    out_str = str(out.resolve())
    results: list[dict | None] = [None] * len(tasks)

    def done(n: int, result: dict, count: int) -> None:
        results[n] = result
        if result["warning"]:
            warnings.warn(result["warning"], RuntimeWarning, stacklevel=3)
        progress(count / len(tasks), f"{count}/{len(tasks)} runs")

    progress(0.0, f"0/{len(tasks)} runs")
    if scheduler is not None:
        executors.run_on_dask(tasks, out_str, scheduler=scheduler, workers=workers, run_task=_run_task,
                              on_result=done)
    elif executor is not None:
        executors.run_on_executor(executor, tasks, out_str, run_task=_run_task, on_result=done)
    elif workers > 1:
        executors.run_on_processes(tasks, out_str, workers=workers, run_task=_run_task, on_result=done)
    else:
        for n, t in enumerate(tasks):
            done(n, _run_task(t, out_str), n + 1)
    df = pd.DataFrame([_row(t, r) for t, r in zip(tasks, results)])
    with atomic_path(out / "sweep.parquet") as tmp:
        df.to_parquet(tmp, index=False)
    return df
