"""Arrest-time tail (``comparison.stats.arrests``): the O(n log n) t_min scan against a pure-numpy
reference in the same process, the whole fit (bootstrap, goodness of fit), and ``egress avalanches``
on 1e7 exit times (issue 26: <= 30 s on 2 cores, <= 1 GB).

Records: a flowing body of exponential lapses (mean 0.2) and ten times fewer power-law arrests
(alpha = 2.2) above t_clog = 2, interleaved.

* scan: the KS choice of t_min over every arrest (``t_min_grid=0``) by the compiled branch and
  bound, and by the textbook scan in numpy (alpha from cumulative sums, then the KS distance of
  every candidate over its whole tail: O(n^2)); the same t_min, alpha and D, and the time ratio.
  The reference runs only while it is cheap (it is quadratic); larger sizes print its time
  extrapolated from the largest measured one (n^2).
* fit: ``arrest_tail`` with 200 bootstrap replicates and 200 goodness-of-fit sets (CPU and wall).
* command: ``egress avalanches`` on a Parquet file of 1e7 exit times in a subprocess: wall, CPU,
  largest resident memory (``resource.getrusage`` of the child).

    python3 benchmarks/arrest_tail.py            # scan up to 1e5 arrests with the reference, the command on 1e7
    python3 benchmarks/arrest_tail.py --quick    # scan up to 1e4, the command on 1e6
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from comparison.stats import arrests as ar

T_CLOG = 2.0


def record(n_exits: int, seed: int = 2026, alpha: float = 2.2) -> np.ndarray:
    """Exit times of ``n_exits`` passages (first at 0)."""
    rng = np.random.default_rng(seed)
    n_arr = n_exits // 11
    lap = np.concatenate([rng.exponential(0.2, n_exits - 1 - n_arr),
                          T_CLOG * (1 - rng.random(n_arr)) ** (-1 / (alpha - 1))])
    return np.concatenate([[0.0], np.cumsum(rng.permutation(lap))])


def reference_scan(arrests: np.ndarray, min_tail: int):
    """The textbook CSN scan in numpy: every distinct value a candidate, the KS distance over its tail."""
    x = np.sort(arrests)
    v, first = np.unique(x, return_index=True)
    n = x.size
    logx = np.log(x)
    suffix = np.concatenate((np.cumsum(logx[::-1])[::-1], [0.0]))
    best = (np.inf, np.nan, np.nan)
    for k in first:
        m = n - k
        if m < min_tail:
            break
        s = suffix[k] - m * logx[k]
        if s <= 0:
            continue
        a = 1 + m / s
        tail = x[k:]
        f = 1 - np.exp((1 - a) * (logx[k:] - logx[k]))
        # ECDF after the last of each tie run, and before the first of it
        right = np.searchsorted(tail, tail, side="right") / m
        left = np.searchsorted(tail, tail, side="left") / m
        d = max(np.abs(right - f).max(), np.abs(left - f).max())
        if d < best[0]:
            best = (d, x[k], a)
    return best


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def bench_scan(sizes, ref_limit: int):
    print("t_min scan over every arrest (t_min_grid=0): compiled branch and bound vs numpy reference")
    print(f"{'arrests':>9} {'fast s':>8} {'numpy s':>9} {'ratio':>8}  same choice")
    ar.arrest_tail(record(2000)[1:] - record(2000)[:-1], t_clog=T_CLOG, n_bootstrap=0, compare=False,
                   t_clog_values=())  # compile / load the kernels
    ref_t = None
    for n_arr in sizes:
        lap = np.diff(record(11 * n_arr))
        arrests = lap[lap >= T_CLOG]
        t0 = time.perf_counter()
        res = ar.arrest_tail(lap, t_clog=T_CLOG, n_bootstrap=0, compare=False, t_clog_values=(), t_min_grid=0)
        fast = time.perf_counter() - t0
        if n_arr <= ref_limit:
            t0 = time.perf_counter()
            d, t_min, a = reference_scan(arrests, ar.MIN_TAIL)
            ref = time.perf_counter() - t0
            ref_t = (arrests.size, ref)
            same = bool(t_min == res.t_min and abs(a - res.alpha) < 1e-12 and abs(d - res.ks) < 1e-12)
            print(f"{arrests.size:>9} {fast:8.3f} {ref:9.3f} {ref / fast:8.0f}  {same}")
        else:
            est = ref_t[1] * (arrests.size / ref_t[0]) ** 2 if ref_t else float("nan")
            print(f"{arrests.size:>9} {fast:8.3f} {est:9.0f} {est / fast:8.0f}  (reference extrapolated as n^2)")


def bench_fit(n_arr: int):
    lap = np.diff(record(11 * n_arr))
    c0, w0 = cpu(), time.perf_counter()
    res = ar.arrest_tail(lap, t_clog=T_CLOG, n_bootstrap=200, n_gof=200, seed=1)
    print(f"arrest_tail on {res.n_arrests} arrests, 200 bootstrap + 200 GoF sets + {len(res.sensitivity) - 1} "
          f"sensitivity rows: {time.perf_counter() - w0:.1f} s wall, {cpu() - c0:.1f} s CPU; alpha = {res.alpha:.4f} "
          f"[{res.ci[0]:.4f}, {res.ci[1]:.4f}] ({res.verdict}), GoF p = {res.gof_p_value:.3f}")


def bench_command(n_exits: int):
    import pandas as pd

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "exits.parquet"
        pd.DataFrame({"t": record(n_exits)}).to_parquet(f)
        cmd = [sys.executable, "-m", "comparison.commands.main", "avalanches", str(f), "--column", "t",
               "--out", str(Path(d) / "out"), "--quiet"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            print(p.stderr)
            raise SystemExit(p.returncode)
        cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        load = os.getloadavg()[0]
        print(f"egress avalanches on {n_exits:.0e} exit times (defaults: 200 bootstrap, 200 GoF, 999 size "
              f"resamples): {wall:.1f} s wall, {cpu_s:.1f} s CPU, largest resident memory "
              f"{after.ru_maxrss / 1024:.0f} MB; load average {load:.1f} on {os.cpu_count()} cores")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    if a.quick:
        bench_scan([300, 1000, 3000, 10_000], ref_limit=10_000)
        bench_fit(10_000)
        bench_command(10**6)
    else:
        bench_scan([300, 1000, 3000, 10_000, 30_000, 100_000, 1_000_000], ref_limit=30_000)
        bench_fit(100_000)
        bench_command(10**7)


if __name__ == "__main__":
    main()
