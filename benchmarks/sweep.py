"""Sweep throughput: serial vs 2 local processes vs a 2-worker Dask LocalCluster; store overhead.

    python3 benchmarks/sweep.py [--runs 40] [--target 0.5] [--workers 2]

A shell-model sweep (scene fig2, shell.r0_over_dr varied, replicates) of ``--runs`` runs whose
shell.steps is chosen so one run takes about ``--target`` seconds here. Printed, all measured in
this process against the serial sweep as the baseline:

- runs/s of each executor and its parallel efficiency T_serial / (workers x T_parallel);
- store overhead: writing the tables and run.json (write_run) plus verifying them on a cache hit
  (verify_run), as a share of the model's own run time (run.json's wall_time_s);
- Dask per-task overhead: worker time not spent in runs, (workers x T_dask - T_serial) / runs, and
  the round trip of empty tasks on the same cluster.

Targets (issue 6): efficiency >= 80 % on 2 workers locally and on Dask, store overhead < 5 %,
Dask overhead < 50 ms a task. On a shared machine the parallel numbers only mean something when
the cores are otherwise idle; the script prints the load average next to them.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, benchmarks/ is sys.path[0] and its continuum.py would shadow the package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from comparison.pipeline.progress import silent  # noqa: E402
from comparison.runs.runner import load_scene, resolve_scene, run_scene
from comparison.pipeline.scene import load_toml
from comparison.pipeline.store import read_run, verify_run, write_run
from comparison.runs.sweep import plan, run_sweep


def _one_run_seconds(steps: int) -> float:
    cfg = load_scene("fig2", [f"shell.steps={steps}"])
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_scene(cfg, d, seed=1, progress=silent())
        return time.perf_counter() - t0


def _choose_steps(target: float) -> int:
    _one_run_seconds(20_000)  # load the compiled kernels
    steps = 100_000
    for _ in range(3):
        t = _one_run_seconds(steps)
        steps = max(1000, int(steps * target / t))
    return steps


def _tasks(steps: int, runs: int):
    raw = load_toml(resolve_scene("fig2"))
    values = ["3", "4", "5", "6"]
    reps = max(1, runs // len(values))
    return plan(raw, {"shell.r0_over_dr": values}, replicates=reps, root_seed=2006,
                overrides=[f"shell.steps={steps}"])


def _timed_sweep(tasks, out: Path, **kw) -> float:
    t0 = time.perf_counter()
    df = run_sweep(tasks, out, **kw)
    dt = time.perf_counter() - t0
    assert not df["cached"].any()
    return dt


def _store_overhead(out: Path, keys) -> tuple[float, float, float]:
    """(write s, verify s, model s) summed over the runs of a finished sweep."""
    write = verify = model = 0.0
    with tempfile.TemporaryDirectory() as scratch:
        for n, key in enumerate(keys):
            run_dir = out / "runs" / key
            record, tables = read_run(run_dir)
            model += record["wall_time_s"]
            t0 = time.perf_counter()
            assert verify_run(run_dir) == []
            verify += time.perf_counter() - t0
            t0 = time.perf_counter()
            write_run(Path(scratch) / str(n), config=record["config"], seed=record["seed"],
                      summary=record["summary"], tables=tables, wall_time_s=record["wall_time_s"])
            write += time.perf_counter() - t0
    return write, verify, model


def _noop(x):
    return x


def _spin(n: int = 4_000_000) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def _machine_efficiency(w: int) -> float:
    """What w processes of a pure-Python loop get here: t(one alone) / t(each of w at once).

    1.0 on w free cores; less when the cores are shared (other jobs, oversubscribed vCPUs)."""
    import multiprocessing as mp

    one = min(_spin() for _ in range(2))
    with mp.get_context("spawn").Pool(w) as pool:
        each = max(pool.map(_spin, [4_000_000] * w))
    return one / each


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--target", type=float, default=0.5, help="seconds per run (default 0.5)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    w = args.workers
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    steps = _choose_steps(args.target)
    tasks = _tasks(steps, args.runs)
    n = len(tasks)
    print(f"sweep: {n} shell runs, shell.steps = {steps} (~{args.target} s a run)")
    root = Path(tempfile.mkdtemp(prefix="egress-bench-sweep-"))

    machine = _machine_efficiency(w)
    c0 = time.process_time()
    t1 = _timed_sweep(tasks, root / "serial")
    cpu1 = time.process_time() - c0
    c0, k0 = time.process_time(), os.times()
    tw = _timed_sweep(tasks, root / "local", workers=w)
    k1 = os.times()  # the pool's workers are reaped by now: their CPU time is in children_*
    cpuw = time.process_time() - c0 + (k1.children_user - k0.children_user) + (k1.children_system - k0.children_system)

    import distributed

    with distributed.LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        # warm the workers (imports, compiled-kernel cache) outside the timing, as a long-lived cluster is
        warm = _tasks(2000, 2 * w)
        run_sweep(warm, root / "warm", scheduler=cluster.scheduler_address)
        cpu_before = client.run(time.process_time)
        c0 = time.process_time()
        td = _timed_sweep(tasks, root / "dask", scheduler=cluster.scheduler_address, workers=w)
        cpu_client = time.process_time() - c0
        cpu_after = client.run(time.process_time)
        cpud = cpu_client + sum(cpu_after[a] - cpu_before[a] for a in cpu_after if a in cpu_before)
        m = 400
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(m), pure=False))
        t_noop = (time.perf_counter() - t0) / m

    write, verify, model = _store_overhead(root / "serial", [t["key"] for t in tasks])
    # the same runs' own wall times on the Dask workers: what the workers spent outside the model
    dask_model = sum(read_run(root / "dask" / "runs" / t["key"])[0]["wall_time_s"] for t in tasks)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print()
    print("| executor | wall s | runs/s | speed-up | efficiency |")
    print("|---|---|---|---|---|")
    print(f"| serial (baseline) | {t1:.2f} | {n / t1:.2f} | 1.00 | - |")
    print(f"| {w} local processes | {tw:.2f} | {n / tw:.2f} | {t1 / tw:.2f} | {t1 / (w * tw):.0%} |")
    print(f"| Dask LocalCluster, {w} workers | {td:.2f} | {n / td:.2f} | {t1 / td:.2f} | {t1 / (w * td):.0%} |")
    print(f"machine check: {w} processes of a pure-Python loop each run at {machine:.0%} of one alone "
          f"(100 % = {w} free cores); efficiencies relative to it: local {t1 / (w * tw) / machine:.0%}, "
          f"Dask {t1 / (w * td) / machine:.0%}")
    print(f"CPU seconds for the whole sweep (all processes): serial {cpu1:.1f}, local {cpuw:.1f} "
          f"({cpu1 / cpuw:.0%} of it useful), Dask {cpud:.1f} ({cpu1 / cpud:.0%}) -- the efficiency "
          f"the executors would reach on {w} free cores, up to waiting for the last run")
    print()
    print(f"model time per run (run.json wall_time_s): {model / n * 1e3:.0f} ms")
    print(f"store overhead: write {write / n * 1e3:.1f} ms + verify {verify / n * 1e3:.1f} ms a run "
          f"= {(write + verify) / model:.2%} of the model time (target < 5 %)")
    print(f"Dask per-task overhead (target < 50 ms): empty-task round trip {t_noop * 1e3:.1f} ms ({m} tasks, "
          f"{w} workers); CPU beyond the serial sweep {(cpud - cpu1) / n * 1e3:.0f} ms a task (scheduler, "
          f"client, workers); wall, contention included, {(w * td - t1) / n * 1e3:.0f} ms of worker time a task")
    print(f"Dask workers outside the model: {(w * td - dask_model) / n * 1e3:.0f} ms a task (store writes, "
          f"scheduling, idle tail); model time on the workers {dask_model / n * 1e3:.0f} ms a run "
          f"vs {model / n * 1e3:.0f} ms serial (contention shows here)")
    import shutil

    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
