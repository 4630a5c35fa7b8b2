"""The ``egress`` command line: the parser built from the subcommand modules, and the dispatch.

::

    egress run SCENE --out DIR [--seed N] [--set section.key=value ...]
    egress validate SCENE [--set ...]      # check a scene, print the resolved configuration
    egress describe [MODEL]                # every scene key with its default and allowed range
    egress scenes                          # the built-in scenes
    egress sweep SCENE --out DIR --vary section.key=v1,v2,... [--replicates R] [--workers W]
                 [--scheduler local|tcp://host:port]
    egress reproduce [--out egress-out] [--scale quick|full] [--seed N] [--only STUDY ...]
    egress calibrate SCENE|--data NAME|--trajectories FILE --out DIR ...
    egress avalanches FILE --out DIR       # avalanche and lapse statistics of a record
    egress export RUN_DIR --out FILE       # a run for PedPy / JuPedSim
    egress replay FILE --exit-line X1,Y1,X2,Y2 --out DIR   # the fitted crowd replays your record

SCENE is a path to a TOML file or the name of a built-in scene (``fig1a``, ``fig1b``, ``fig2``).
A bad scene or bad arguments give one line on stderr naming the key and the allowed range, exit
status 2, no traceback and no output written. Ctrl-C stops a command with exit status 130 and
no record of the unfinished work (no ``run.json``, ``sweep.parquet`` or ``summary.json``).

Each subcommand is a module of this package (``run``, ``sweep``, ``reproduce``, ``calibrate``,
``avalanches``, ``export``, ``replay``, ``scenes`` for scenes/describe/validate) with
``add_subparser(sub)`` and a handler ``args -> exit status``; :data:`COMMANDS` maps names to handlers.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Sequence

from comparison.commands import avalanches, calibrate, export, replay, reproduce, run, scenes, sweep
from comparison.commands.options import EXIT_INTERRUPTED, EXIT_IO, EXIT_UNRESOLVED, EXIT_USAGE, Parser
from comparison.pipeline.scene import SceneError, UnresolvedRunError

__all__ = ["main", "console", "COMMANDS"]

#: the subcommand modules, in the order of ``egress --help`` (scenes registers validate, describe, scenes).
#: Each imports only the standard library and light modules at its top; what a command needs loads
#: when it runs, so ``egress --help`` and ``egress scenes`` start in a fraction of a second.
SUBCOMMANDS = (run, scenes, sweep, reproduce, calibrate, avalanches, export, replay)


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command``, only that command's arguments are built (the others are listed by
    their one-line ``HELP``: some, like ``calibrate``'s dataset names, cost imports to build)."""
    p = Parser(prog="egress", description="Bottleneck-flow cross-validation suite "
                                          "(Helbing et al., PRL 97, 168001, 2006).",
               epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=Parser)
    for module in SUBCOMMANDS:
        if command is None or command in module.HELP:
            module.add_subparser(sub)
        else:
            for name, text in module.HELP.items():
                sub.add_parser(name, help=text, add_help=False)
    return p


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (its first word), else None."""
    known = {name for module in SUBCOMMANDS for name in module.HELP}
    for a in argv:
        if not a.startswith("-"):
            return a if a in known else None
    return None


_EXAMPLES = """examples:
  egress scenes                                  # built-in scenes, their model and what they show
  egress describe hopper                         # every key of a scene's model, default and range
  egress run fig2 --out runs/r3 --set shell.r0_over_dr=3 --seed 7
  egress sweep fig2 --out runs/sw --vary shell.r0_over_dr=2,3,4 --replicates 4 --workers 2
  egress calibrate hopper --out runs/cal         # fit p(rho, r), cross-validate the shell model
  egress reproduce                               # the paper's figures and the report (quick scale)

'egress COMMAND --help' explains each command's arguments."""


def _fail(msg: str) -> int:
    print(f"egress: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


# subcommand -> handler(args) -> exit status. A new subcommand: a module here and one line here.
COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": run.run_command,
    "validate": scenes.run_validate,
    "describe": scenes.run_describe,
    "scenes": scenes.run_scenes,
    "sweep": sweep.run_command,
    "reproduce": reproduce.run_command,
    "calibrate": calibrate.run_command,
    "avalanches": avalanches.run_command,
    "export": export.run_command,
    "replay": replay.run_command,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``egress`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser(_command_in(argv) or "").parse_args(argv)
    if args.version:
        from comparison.pipeline.store import package_version

        print(package_version())
        return 0
    handler = COMMANDS.get(args.command)
    if handler is None:
        _parser("").print_help()
        return EXIT_USAGE
    try:
        return handler(args)
    except KeyboardInterrupt:
        # Ctrl-C: the run record is written only after a model returns, so nothing half-done
        # looks complete; completed runs of a sweep stay cached for the next invocation.
        print("\negress: interrupted; no result was written for the unfinished work", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SceneError as exc:
        return _fail(str(exc))
    except UnresolvedRunError as exc:
        print(f"egress: error: {exc}", file=sys.stderr)
        return EXIT_UNRESOLVED
    except ValueError as exc:
        # A model's own argument check (raised before it starts work). EGRESS_DEBUG=1 shows where.
        if os.environ.get("EGRESS_DEBUG"):
            raise
        return _fail(str(exc))
    except BrokenPipeError:
        raise  # stdout closed by the reader (`egress run ... | head`): console() leaves quietly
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
