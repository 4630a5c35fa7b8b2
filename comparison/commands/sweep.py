"""``egress sweep SCENE --out DIR --vary section.key=v1,v2,...``: a scene over a parameter grid and
replicate seeds (:mod:`comparison.runs.sweep`), here or on Dask."""
from __future__ import annotations

import json
import os

from comparison.commands.options import REPLICATES_MAX, WORKERS_MAX, check_out_dir, int_range, progress_for, seed_arg
from comparison.runs.runner import resolve_scene
from comparison.pipeline.scene import load_toml
from comparison.commands import options

__all__ = ["add_subparser", "run_command"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "sweep": "run a scene over a parameter grid and replicate seeds",
}


SWEEP_EPILOG = """writes (into --out):
  runs/<key>/run.json, runs/<key>/*.parquet   one run directory per point and seed (as 'egress run')
  sweep.parquet                               one row per run: the varied values, replicate, seed, key, summary

examples:
  egress sweep fig2 --out runs/sw --vary shell.r0_over_dr=2,3,4 --replicates 4 --workers 2
  egress sweep fig2 --out runs/sw --vary shell.r0_over_dr=2,3 --scheduler tcp://host:8786   # on Dask"""


def add_subparser(sub) -> None:
    sw = sub.add_parser("sweep", help=HELP["sweep"],
                        formatter_class=options.HelpFormatter,
                        description="Run a scene at every point of a parameter grid (the product of the --vary "
                                    "values), each with --replicates seeds spawned from --seed; every point is "
                                    "validated before any run starts. Finished runs are kept and reused, so an "
                                    "interrupted sweep resumes.",
                        epilog=SWEEP_EPILOG)
    sw.add_argument("scene", help="scene TOML file or built-in scene name")
    sw.add_argument("--out", required=True, help="output directory (runs/<key>/ and sweep.parquet)")
    sw.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                    help="a swept key and its values; repeatable (grid = product)")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scene value at every grid point (TOML syntax); repeatable")
    sw.add_argument("--replicates", type=int_range("replicates", 1, REPLICATES_MAX), default=1,
                    help="seeds per grid point (default 1)")
    sw.add_argument("--seed", type=seed_arg, default=0, help="root seed (default 0)")
    sw.add_argument("--workers", type=int_range("workers", 1, WORKERS_MAX), default=1,
                    help="local processes, or LocalCluster workers with --scheduler local (default 1, at most "
                         "the CPU count and the number of runs); results do not depend on it")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on Dask distributed: 'local' (a LocalCluster of --workers processes) or a "
                         "scheduler address tcp://host:port whose workers see --out at the same path "
                         "(needs the dask extra)")
    sw.add_argument("--quiet", action="store_true", help="no progress output")


def run_command(args) -> int:
    from comparison.runs.sweep import parse_vary, plan, run_sweep

    if args.scheduler is not None:
        from comparison.runs.executors import check_scheduler

        check_scheduler(args.scheduler)
    raw = load_toml(resolve_scene(args.scene))
    out = check_out_dir(args.out, command="sweep")
    tasks = plan(raw, parse_vary(args.vary), replicates=args.replicates, root_seed=args.seed,
                 overrides=args.overrides)
    # a remote cluster has its own workers; locally at most one process per run and per CPU
    workers = min(args.workers, len(tasks), os.cpu_count() or 1)
    with progress_for(args, "sweep", total=len(tasks), unit="runs") as progress:
        df = run_sweep(tasks, out, workers=workers, scheduler=args.scheduler, progress=progress)
    print(json.dumps({"out": str(out), "runs": len(df), "cached": int(df["cached"].sum())}))
    return 0
