"""``egress run SCENE --out DIR``: run one scene and write DIR/run.json plus Parquet tables."""
from __future__ import annotations

import json

from comparison.commands.options import check_out_dir, progress_for, seed_arg
from comparison.runs.runner import DEFAULT_SEED, load_scene, resolve_seed, run_scene

__all__ = ["add_subparser", "run_command"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "run": "run one scene and write DIR/run.json plus Parquet tables",
}


def add_subparser(sub) -> None:
    r = sub.add_parser("run", help=HELP["run"])
    r.add_argument("scene", help="scene TOML file or built-in scene name")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--seed", type=seed_arg, default=None,
                   help=f"root seed (overrides the scene's; default: the scene's, else {DEFAULT_SEED})")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (TOML syntax); repeatable")
    r.add_argument("--quiet", action="store_true", help="no progress output")


def run_command(args) -> int:
    config = load_scene(args.scene, args.overrides)
    out = check_out_dir(args.out, command="run")
    seed = resolve_seed(args.seed, config)
    with progress_for(args, config.get("name") or config["model"]) as progress:
        record = run_scene(config, out, seed=seed, progress=progress)
    print(json.dumps({"out": str(out), "seed": seed, "key": record["key"],
                      "summary": record["summary"]}, indent=2))
    return 0
