"""Sweeps: many scene runs over a parameter grid and replicate seeds, serial or in parallel.

Seeding: point ``i`` (row-major over the grid), replicate ``j`` runs with the integer seed
derived from ``SeedSequence(root, spawn_key=(i, j))``, so a run's result is the same whether it
runs alone, in a sweep of any size, on one core or on many.

Results: one run directory per task under ``out_dir/runs/<key>/`` (``comparison.pipeline.store``), where
``key`` is the content key of (configuration, seed, version). A task whose directory already holds
a complete ``run.json`` with that key is not run again (a cache), so an interrupted sweep resumes.
``out_dir/sweep.parquet`` collects one row per task: the varied values, the replicate, the seed,
the key and the summary numbers.
"""
from __future__ import annotations

import concurrent.futures as cf
import itertools
import json
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from comparison import models
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.scene import SceneError, apply_overrides, validate
from comparison.pipeline.store import atomic_path, run_key

__all__ = ["task_seed", "parse_vary", "plan", "run_sweep", "MAX_TASKS"]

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
    """Validate every point of the sweep before any work starts; return the task list."""
    if replicates < 1:
        raise SceneError(f"--replicates: {replicates} is out of range; allowed: an integer >= 1")
    keys = list(vary)
    n_tasks = replicates * int(np.prod([len(vary[k]) for k in keys], dtype=np.float64))
    if n_tasks > MAX_TASKS:
        raise SceneError(f"sweep: {n_tasks:.0f} runs (grid points x replicates); allowed: at most {MAX_TASKS}")
    schemas = models.schemas()
    tasks = []
    for i, combo in enumerate(itertools.product(*(vary[k] for k in keys))):
        sets = list(overrides) + [f"{k}={v}" for k, v in zip(keys, combo)]
        config = validate(apply_overrides(dict(raw_scene), sets), schemas)
        for j in range(replicates):
            seed = task_seed(root_seed, i, j)
            tasks.append({"point": i, "replicate": j, "seed": seed, "config": config,
                          "vary": dict(zip(keys, combo)), "key": run_key(config, seed)})
    return tasks


def _run_task(task: dict, out_dir: str) -> dict:
    from comparison.pipeline.runner import run_scene

    run_dir = Path(out_dir) / "runs" / task["key"]
    run_file = run_dir / "run.json"
    if run_file.exists():
        record = json.loads(run_file.read_text())
        if record.get("key") == task["key"]:
            return {"cached": True, "summary": record["summary"]}
    record = run_scene(task["config"], run_dir, seed=task["seed"], progress=silent())
    return {"cached": False, "summary": record["summary"]}


def run_sweep(tasks: Iterable[dict], out_dir: str | Path, *, workers: int = 1,
              executor: cf.Executor | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """Run the tasks (from :func:`plan`) and write ``out_dir/sweep.parquet``.

    ``workers`` > 1 uses a process pool; any ``concurrent.futures.Executor`` (e.g. a Dask
    client's ``get_executor()``) can be passed instead. Results do not depend on either.
    """
    tasks = list(tasks)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    progress = progress or silent()
    own = executor is None and workers > 1
    pool = cf.ProcessPoolExecutor(max_workers=workers) if own else executor
    results: list[dict | None] = [None] * len(tasks)
    try:
        if pool is None:
            for n, t in enumerate(tasks):
                results[n] = _run_task(t, str(out))
                progress((n + 1) / len(tasks), f"{n + 1}/{len(tasks)} runs")
        else:
            futures = {pool.submit(_run_task, t, str(out)): n for n, t in enumerate(tasks)}
            for done, fut in enumerate(cf.as_completed(futures), 1):
                results[futures[fut]] = fut.result()
                progress(done / len(tasks), f"{done}/{len(tasks)} runs")
    finally:
        if own:
            pool.shutdown()
    rows = []
    for t, r in zip(tasks, results):
        row = {"point": t["point"], "replicate": t["replicate"], "seed": t["seed"], "key": t["key"],
               "cached": r["cached"]}
        row.update({k: t["config"][k.split(".")[0]][k.split(".")[1]] if "." in k else t["config"][k]
                    for k in t["vary"]})
        row.update({f"summary.{k}": v for k, v in r["summary"].items()
                    if isinstance(v, (int, float, str, bool)) or v is None})
        rows.append(row)
    df = pd.DataFrame(rows)
    with atomic_path(out / "sweep.parquet") as tmp:
        df.to_parquet(tmp, index=False)
    return df
