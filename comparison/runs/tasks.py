"""Running a study's independent simulations on worker processes, results in task order."""
from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

from comparison.pipeline.progress import Progress, silent

__all__ = ["cores", "map_tasks"]


def cores() -> int:
    """The cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def map_tasks(runner: Callable[[dict], dict], tasks: Sequence[dict], *, workers: int | None = None,
              progress: Progress | None = None, label: str = "runs", start_method: str = "spawn") -> list[dict]:
    """``[runner(t) for t in tasks]`` on ``workers`` processes (default :func:`cores`), in task order.

    ``workers=1`` runs in this process. Each task carries its own seed, so the results do not
    depend on ``workers``. ``start_method`` is the multiprocessing context ("fork" is cheaper but
    only safe for workers that start no threads; it falls back to "spawn" where it does not
    exist). Ctrl-C (or any error) cancels the pending runs.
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
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method))
    try:
        futs = {ex.submit(runner, kw): i for i, kw in enumerate(tasks)}
        for done, fut in enumerate(as_completed(futs), 1):
            out[futs[fut]] = fut.result()
            progress(done / n, f"{label} {done}/{n}")
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    return out  # type: ignore[return-value]
