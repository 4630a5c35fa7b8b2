"""Kept against fresh spawned worker pools: the cost of ``map_tasks`` calls of tiny crowd runs.

::

    python3 benchmarks/worker_pools.py [--calls 4] [--workers 2]

Runs ``--calls`` calls of ``map_tasks`` (two tiny social-force runs per worker, start method
spawn) twice in this process: with the pool made afresh for every call (the behaviour before
pools were kept), then with the kept pool. Prints wall and CPU seconds (this process and its
workers) and the ratio fresh / kept. CPU seconds are the comparable figure on a shared machine.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from comparison.pipeline.progress import CostMeter  # noqa: E402
from comparison.runs import tasks as T  # noqa: E402
from comparison.studies import _evacuation_core as ec  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    tasks = [dict(seed=i, n_pedestrians=10, duration=1.0) for i in range(2 * a.workers)]
    cost = {}
    for mode in ("fresh", "kept"):
        T.shutdown_pools()
        with CostMeter() as c:
            for _ in range(a.calls):
                T.map_tasks(ec._one_run, tasks, workers=a.workers, start_method="spawn")
                if mode == "fresh":
                    T.shutdown_pools()
            T.shutdown_pools()
        cost[mode] = c
        print(f"{mode:5s}: {a.calls} calls, {c.wall_s:6.1f} s wall, {c.cpu_s:6.1f} CPU-s")
    f, k = cost["fresh"], cost["kept"]
    print(f"fresh / kept: {f.wall_s / k.wall_s:.1f}x wall, {f.cpu_s / k.cpu_s:.1f}x CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
