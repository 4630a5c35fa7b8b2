"""Running a study's independent simulations on worker processes, results in task order.

Spawned workers are kept for the next call (one pool per worker count): a spawned worker pays
~1.5-2 CPU-s to import numpy, pandas, numba and the model and to load its compiled kernels, and a
study makes several calls (``egress reproduce`` some ten). Forked workers are made afresh for
each call: they cost little and see the parent's state as it is at the call.
"""
from __future__ import annotations

import atexit
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

from comparison.pipeline.progress import Progress, silent

__all__ = ["cores", "map_tasks", "shutdown_pools"]

# (start method, workers) -> a pool kept between calls (spawn only)
_POOLS: dict[tuple[str, int], ProcessPoolExecutor] = {}


def cores() -> int:
    """The cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _pool(method: str, workers: int) -> tuple[ProcessPoolExecutor, bool]:
    """A pool for this call and whether it is kept afterwards."""
    if method != "spawn":
        return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method)), False
    key = (method, workers)
    ex = _POOLS.get(key)
    if ex is None or getattr(ex, "_broken", False) or getattr(ex, "_shutdown_thread", False):
        ex = _POOLS[key] = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method))
    return ex, True


def shutdown_pools() -> None:
    """End the kept worker processes (also done at exit)."""
    while _POOLS:
        _, ex = _POOLS.popitem()
        ex.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown_pools)


def _discard(ex: ProcessPoolExecutor) -> None:
    """Stop a pool now (an error or Ctrl-C): pending runs cancelled, its workers ended."""
    for key, kept in list(_POOLS.items()):
        if kept is ex:
            del _POOLS[key]
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # a kept pool's workers may be mid-run: do not leave them computing
        if p.is_alive():
            p.terminate()


def map_tasks(runner: Callable[[dict], dict], tasks: Sequence[dict], *, workers: int | None = None,
              progress: Progress | None = None, label: str = "runs", start_method: str = "spawn") -> list[dict]:
    """``[runner(t) for t in tasks]`` on ``workers`` processes (default :func:`cores`), in task order.

    ``workers=1`` runs in this process. Each task carries its own seed, so the results do not
    depend on ``workers``. ``start_method`` is the multiprocessing context ("fork" is cheaper but
    only safe for workers that start no threads; it falls back to "spawn" where it does not
    exist); spawned workers are reused by the next call with the same number of workers (a
    ``runner`` must therefore not rely on state a previous task left in its process). Ctrl-C (or
    any error) cancels the pending runs and ends the workers.
    """
    progress = progress or silent()
    n = len(tasks)
    workers = min(workers or cores(), max(n, 1))
    out: list[dict | None] = [None] * n
    if workers <= 1:
        for i, kw in enumerate(tasks):
            out[i] = runner(kw)
            progress((i + 1) / n, f"{label} {i + 1}/{n}")
        return out  # type: ignore[return-value]
    method = start_method if start_method in mp.get_all_start_methods() else "spawn"
    ex, kept = _pool(method, workers)
    try:
        futs = {ex.submit(runner, kw): i for i, kw in enumerate(tasks)}
        for done, fut in enumerate(as_completed(futs), 1):
            out[futs[fut]] = fut.result()
            progress(done / n, f"{label} {done}/{n}")
    except BaseException:
        _discard(ex)
        raise
    if not kept:
        ex.shutdown(wait=True)
    return out  # type: ignore[return-value]
