"""The cost of ``egress reproduce`` per study: wall, CPU, and the share of compiling the kernels.

Runs ``egress reproduce`` twice in child processes with one fresh numba cache directory
(``NUMBA_CACHE_DIR``): first cold, as on a new install (every kernel compiles), then warm (every
kernel loads from the cache). Each run's ``summary.json`` gives per study the wall and CPU seconds
(the process and its worker pools) and the seconds numba compiled in the main process; the
difference cold - warm is the whole compile share, workers included. Then it times the CLI's
start-up commands (``--help``, ``scenes``, ``describe``, ``validate``).

::

    python3 benchmarks/reproduce_budget.py                  # cold + warm quick reproduce, CLI start-up
    python3 benchmarks/reproduce_budget.py --only gap --only continuum
    python3 benchmarks/reproduce_budget.py --runs cold      # one run only
    python3 benchmarks/reproduce_budget.py --cli-only       # the start-up table alone (seconds)

The last line printed is the README's sentence on the main job's cost (generated, not typed).
Wall times are only comparable on an otherwise idle machine; CPU seconds are comparable anywhere.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI_COMMANDS = (["--help"], ["scenes"], ["describe"], ["validate", "fig1a"])


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _egress(args: list[str], env: dict, **kw) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run ``egress ARGS`` (this checkout first on the path); (result, wall s, CPU s incl. its children)."""
    c0, w0 = _children_cpu(), time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "comparison.commands.main", *args], env=env, **kw)
    return res, time.perf_counter() - w0, _children_cpu() - c0


def _env(cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["NUMBA_CACHE_DIR"] = str(cache)
    return env


def run_reproduce(label: str, out: Path, cache: Path, scale: str, only: list[str], log: Path) -> dict:
    args = ["reproduce", "--out", str(out), "--scale", scale] + [a for n in only for a in ("--only", n)]
    print(f"{label}: egress {' '.join(args)} (progress in {log})", flush=True)
    with open(log, "w") as fh:
        res, wall, cpu = _egress(args, _env(cache), stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        sys.exit(f"{label} run failed with exit status {res.returncode}; see {log}")
    summary = json.loads((out / "summary.json").read_text())
    summary["process"] = {"wall_s": wall, "cpu_s": cpu}
    print(f"{label}: {wall:.0f} s wall, {cpu:.0f} CPU-s (whole process incl. start-up)", flush=True)
    return summary


def print_budget(runs: dict[str, dict]) -> None:
    from comparison.commands.reproduce import STUDY_COST_S

    first = next(iter(runs.values()))
    budget = STUDY_COST_S.get(first["scale"], {})
    cold, warm = runs.get("cold"), runs.get("warm")
    head = ["study", "budget wall s"]
    for label in runs:
        head += [f"{label} wall s", f"{label} CPU s"]
    if cold:
        head += ["compiling CPU s (main process, kernels)"]
    if cold and warm:
        head += ["compile share of CPU"]
    print("\n| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    names = list(first["study_cost"])
    totals = {"wall": {k: r["process"]["wall_s"] for k, r in runs.items()},
              "cpu": {k: r["process"]["cpu_s"] for k, r in runs.items()}}
    for name in names + ["all"]:
        row = [name, f"{budget.get(name, float('nan')):.0f}" if name != "all" else f"{sum(budget.get(n, 0) for n in names):.0f}"]
        for label, r in runs.items():
            if name == "all":
                row += [f"{totals['wall'][label]:.1f}", f"{totals['cpu'][label]:.1f}"]
            else:
                c = r["study_cost"][name]
                row += [f"{c['wall_s']:.1f}", f"{c['cpu_s']:.1f}"]
        if cold:
            if name == "all":
                cs = sum(c["compile_cpu_s"] for c in cold["study_cost"].values())
                kc = sum(c["kernels_compiled"] for c in cold["study_cost"].values())
            else:
                cs, kc = cold["study_cost"][name]["compile_cpu_s"], cold["study_cost"][name]["kernels_compiled"]
            row += [f"{cs:.1f} ({kc})"]
        if cold and warm:
            c_cpu = totals["cpu"]["cold"] if name == "all" else cold["study_cost"][name]["cpu_s"]
            w_cpu = totals["cpu"]["warm"] if name == "all" else warm["study_cost"][name]["cpu_s"]
            row += [f"{100 * (c_cpu - w_cpu) / c_cpu:.0f} %" if c_cpu > 0 else "no CPU time"]
        print("| " + " | ".join(row) + " |")


def time_cli(repeat: int) -> list[tuple[str, float, float]]:
    """Best-of-``repeat`` wall and CPU seconds of each start-up command (warm file cache)."""
    env = _env(Path(tempfile.gettempdir()) / "egress-cli-bench-cache")
    rows = []
    for args in CLI_COMMANDS:
        best = (float("inf"), float("inf"))
        for _ in range(repeat):
            res, wall, cpu = _egress(args, env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            if res.returncode != 0:
                sys.exit(f"egress {' '.join(args)} failed: {res.stderr.decode()[-400:]}")
            best = min(best, (wall, cpu))
        rows.append((" ".join(args), *best))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", choices=("quick", "full"), default="quick")
    ap.add_argument("--only", action="append", default=[], metavar="STUDY")
    ap.add_argument("--runs", default="cold,warm", help="cold, warm or cold,warm (default)")
    ap.add_argument("--work", default=None, help="directory for outputs, logs and the numba cache (default: a temp dir)")
    ap.add_argument("--cli-only", action="store_true", help="time only the CLI's start-up commands")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of each start-up command (best is shown)")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} "
          "(wall times mean something only at load ~0)")
    rows = time_cli(a.repeat)
    print("\n| start-up command | wall s | CPU s |\n|---|---:|---:|")
    for cmd, wall, cpu in rows:
        print(f"| egress {cmd} | {wall:.2f} | {cpu:.2f} |")
    if a.cli_only:
        return 0

    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="egress-budget-"))
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "numba-cache"
    labels = [x.strip() for x in a.runs.split(",") if x.strip()]
    if not set(labels) <= {"cold", "warm"}:
        sys.exit("--runs: allowed: cold, warm or cold,warm")
    runs: dict[str, dict] = {}
    for label in labels:
        runs[label] = run_reproduce(label, work / f"out-{label}", cache, a.scale, a.only, work / f"{label}.log")
    print_budget(runs)

    first = runs.get("cold") or runs["warm"]
    which = "with the kernels compiling (a fresh install)" if "cold" in runs else "with the kernels cached"
    load = os.getloadavg()[0]
    print(f"\nREADME: `egress reproduce{'' if a.scale == 'quick' else ' --scale full'}` took "
          f"{first['process']['wall_s'] / 60:.1f} min wall and {first['process']['cpu_s'] / 60:.1f} CPU-min "
          f"{which} on a {os.cpu_count()}-core machine (load average {load:.1f} at the end; "
          "`python3 benchmarks/reproduce_budget.py`)"
          + (f"; {runs['warm']['process']['wall_s'] / 60:.1f} min wall, "
             f"{runs['warm']['process']['cpu_s'] / 60:.1f} CPU-min with them cached." if "warm" in runs and "cold" in runs else "."))
    return 0


if __name__ == "__main__":
    sys.exit(main())
