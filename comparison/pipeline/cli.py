"""The ``egress`` command line: a thin layer over the library.

::

    egress run SCENE --out DIR [--seed N] [--set section.key=value ...]
    egress validate SCENE [--set ...]      # check a scene, print the resolved configuration
    egress describe [MODEL]                # every scene key with its default and allowed range
    egress scenes                          # the built-in scenes
    egress sweep SCENE --out DIR --vary section.key=v1,v2,... [--replicates R] [--workers W]
    egress reproduce [--out egress-out] [--scale quick|full] [--seed N] [--only STUDY ...]

SCENE is a path to a TOML file or the name of a built-in scene (``fig1a``, ``fig1b``, ``fig2``).
A bad scene or bad arguments give one line on stderr naming the key and the allowed range, exit
status 2, no traceback and no output written.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Sequence

from comparison import models
from comparison.pipeline.progress import Progress
from comparison.pipeline.runner import DEFAULT_SEED, builtin_scenes, load_scene, resolve_scene, resolve_seed, run_scene
from comparison.pipeline.scene import SEED_MAX, SceneError, describe, load_toml

__all__ = ["main", "console"]

EXIT_USAGE = 2
EXIT_IO = 1
WORKERS_MAX = 1024
REPLICATES_MAX = 1_000_000


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors, like the rest of the CLI."""

    def error(self, message: str):  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def check_out_dir(path: str) -> Path:
    """Refuse an output directory that cannot be created, before any work starts."""
    if not str(path).strip():
        raise SceneError("--out: empty; expected a directory path")
    out = Path(path)
    if out.exists():
        if not out.is_dir():
            raise SceneError(f"--out {out}: exists and is not a directory")
        if not os.access(out, os.W_OK | os.X_OK):
            raise SceneError(f"--out {out}: directory is not writable")
        return out
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise SceneError(f"--out {out}: cannot be created ({parent} is not a directory)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SceneError(f"--out {out}: cannot be created ({parent} is not writable)")
    return out


def _int_range(name: str, lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is out of range; allowed: an integer in [{lo}, {hi}]")
        return v
    parse.__name__ = name
    return parse


_seed_arg = _int_range("seed", 0, SEED_MAX)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="egress", description="Bottleneck-flow cross-validation suite "
                                "(Helbing et al., PRL 97, 168001, 2006).")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    r = sub.add_parser("run", help="run one scene and write DIR/run.json plus Parquet tables")
    r.add_argument("scene", help="scene TOML file or built-in scene name")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--seed", type=_seed_arg, default=None,
                   help=f"root seed (overrides the scene's; default: the scene's, else {DEFAULT_SEED})")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (TOML syntax); repeatable")
    r.add_argument("--quiet", action="store_true", help="no progress output")

    v = sub.add_parser("validate", help="validate a scene and print the resolved configuration")
    v.add_argument("scene")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")

    d = sub.add_parser("describe", help="print the scene keys of a model (or all models)")
    d.add_argument("model", nargs="?", default=None)

    sub.add_parser("scenes", help="list the built-in scenes")

    sw = sub.add_parser("sweep", help="run a scene over a parameter grid and replicate seeds")
    sw.add_argument("scene")
    sw.add_argument("--out", required=True, help="output directory (runs/<key>/ and sweep.parquet)")
    sw.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                    help="a swept key and its values; repeatable (grid = product)")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    sw.add_argument("--replicates", type=_int_range("replicates", 1, REPLICATES_MAX), default=1,
                    help="seeds per grid point (default 1)")
    sw.add_argument("--seed", type=_seed_arg, default=0, help="root seed (default 0)")
    sw.add_argument("--workers", type=_int_range("workers", 1, WORKERS_MAX), default=1,
                    help="processes (default 1, at most the CPU count is used); results do not depend on it")
    sw.add_argument("--quiet", action="store_true")

    rp = sub.add_parser("reproduce", help="reproduce the paper's figures, the accuracy-cost studies and the report")
    rp.add_argument("--out", default="egress-out", help="output directory (default: egress-out)")
    rp.add_argument("--scale", choices=("quick", "full"), default="quick",
                    help="quick (default, a few minutes) or full (publication statistics, long)")
    rp.add_argument("--seed", type=_seed_arg, default=2006, help="root seed (default 2006)")
    rp.add_argument("--only", action="append", default=None, metavar="STUDY",
                    help="run only this study (repeatable)")
    rp.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def _fail(msg: str) -> int:
    print(f"egress: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``egress`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.version:
        from comparison.pipeline.store import package_version

        print(package_version())
        return 0
    try:
        if args.command == "run":
            config = load_scene(args.scene, args.overrides)
            out = check_out_dir(args.out)
            seed = resolve_seed(args.seed, config)
            progress = Progress(config.get("name") or config["model"], enabled=not args.quiet)
            record = run_scene(config, out, seed=seed, progress=progress)
            print(json.dumps({"out": str(out), "seed": seed, "key": record["key"],
                              "summary": record["summary"]}, indent=2))
            return 0
        if args.command == "validate":
            config = load_scene(args.scene, args.overrides)
            print(json.dumps(config, indent=2))
            return 0
        if args.command == "describe":
            schemas = models.schemas()
            if args.model is not None and args.model not in schemas:
                raise SceneError(f"model {args.model!r}: unknown; allowed: one of {', '.join(schemas)}")
            for name, schema in schemas.items():
                if args.model in (None, name):
                    print(describe(schema))
            return 0
        if args.command == "scenes":
            for name, path in sorted(builtin_scenes().items()):
                print(f"{name:12s} {path}")
            return 0
        if args.command == "sweep":
            from comparison.pipeline.sweep import parse_vary, plan, run_sweep

            raw = load_toml(resolve_scene(args.scene))
            out = check_out_dir(args.out)
            tasks = plan(raw, parse_vary(args.vary), replicates=args.replicates, root_seed=args.seed,
                         overrides=args.overrides)
            workers = min(args.workers, len(tasks), os.cpu_count() or 1)
            df = run_sweep(tasks, out, workers=workers,
                           progress=Progress("sweep", enabled=not args.quiet))
            print(json.dumps({"out": str(out), "runs": len(df), "cached": int(df["cached"].sum())}))
            return 0
        if args.command == "reproduce":
            from comparison.pipeline.reproduce import STUDIES, reproduce

            only = args.only
            if only:
                for s in only:
                    if s not in STUDIES:
                        raise SceneError(f"--only {s!r}: unknown study; allowed: one of {', '.join(STUDIES)}")
            out = check_out_dir(args.out)
            summary = reproduce(out, scale=args.scale, seed=args.seed, only=only,
                                progress=Progress("reproduce", enabled=not args.quiet))
            print(json.dumps({"out": str(out), "report": str(out / "report.md"),
                              "wall_time_s": summary["wall_time_s"]}, indent=2))
            return 0
        _parser().print_help()
        return EXIT_USAGE
    except SceneError as exc:
        return _fail(str(exc))
    except ValueError as exc:
        # A model's own argument check (raised before it starts work). EGRESS_DEBUG=1 shows where.
        if os.environ.get("EGRESS_DEBUG"):
            raise
        return _fail(str(exc))
    except OSError as exc:
        # Writing the results failed (disk full, permissions changed during the run).
        if os.environ.get("EGRESS_DEBUG"):
            raise
        print(f"egress: error: {exc}", file=sys.stderr)
        return EXIT_IO


def console() -> int:
    """Console-script entry point: ``main`` plus quiet handling of a closed pipe (``| head``)."""
    try:
        return main()
    except BrokenPipeError:
        # Python's documented recipe: silence the flush at exit, then leave with status 1.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
