"""Argument helpers of the command line, one floor below it: exit statuses, bounded integer
options, the output-directory check and the parser with one-line errors.

Shared by the subcommand modules of :mod:`comparison.commands`.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import SEED_MAX, SceneError

__all__ = ["EXIT_USAGE", "EXIT_IO", "EXIT_UNRESOLVED", "EXIT_INTERRUPTED", "WORKERS_MAX", "REPLICATES_MAX", "Parser",
           "check_out_dir", "int_range", "seed_arg", "progress_for"]

EXIT_USAGE = 2
EXIT_IO = 1
EXIT_UNRESOLVED = 3  # the run finished but was not physically resolved (nothing written)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C
WORKERS_MAX = 1024
REPLICATES_MAX = 1_000_000


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors, like the rest of the CLI."""

    def error(self, message: str):  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def check_out_dir(path: str) -> Path:
    """Refuse an output directory that cannot be created, before any work starts.

    A path with ``..`` comes back resolved (``a/x/../../b`` -> ``$PWD/b``): created as written,
    ``mkdir(parents=True)`` would first make the stray directories ``a/x``.
    """
    if not str(path).strip():
        raise SceneError("--out: empty; expected a directory path")
    out = Path(path)
    if ".." in out.parts:
        # symlinks in the existing part are followed as the kernel would; the rest is lexical
        out = out.resolve()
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


def int_range(name: str, lo: int, hi: int):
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


seed_arg = int_range("seed", 0, SEED_MAX)


def progress_for(args, label: str, **kw) -> Progress:
    """The progress display of a command: off with ``--quiet``."""
    return Progress(label, enabled=not getattr(args, "quiet", False), **kw)
