"""Argument helpers of the command line, one floor below it: exit statuses, bounded integer
options, the output-directory check and the parser with one-line errors.

Shared by the subcommand modules of :mod:`comparison.commands`.
"""
from __future__ import annotations

import argparse
import fnmatch
import os
import re
import sys
from pathlib import Path

from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import SEED_MAX, SceneError

__all__ = ["EXIT_USAGE", "EXIT_IO", "EXIT_UNRESOLVED", "EXIT_INTERRUPTED", "WORKERS_MAX", "REPLICATES_MAX", "Parser",
           "check_out_dir", "check_out_file", "HelpFormatter", "int_range", "seed_arg", "progress_for"]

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


#: each command's record file: a directory holding it is the command's earlier output when it is a
#: JSON object carrying one of :data:`RECORD_MARKS` (a user's own ``summary.json`` is not)
OWN_RECORD = {"run": "run.json", "reproduce": "summary.json", "calibrate": "calibration.json",
              "avalanches": "avalanches.json", "sweep": "sweep.parquet"}
#: keys only egress writes into its records
RECORD_MARKS = ("egress_version", "schema_version")
#: the files a command writes before its record (glob patterns): without a record (an interrupted
#: earlier run), a directory is the command's own only if every entry matches one of these and one
#: of them is not a generic name (:data:`GENERIC_NAMES`: a user's lone ``report.md`` is theirs)
OWN_OUTPUT = {
    "run": ("*.parquet",),
    "sweep": ("runs", "*.parquet"),
    "reproduce": ("*.png", "*.csv", "*.json", "*.parquet", "*.md"),
    "calibrate": ("sweep", "*.csv", "*.png", "*.md", "*.parquet", "*.json"),
    "avalanches": ("*.csv", "*.png", "*.md", "*.parquet"),
}
GENERIC_NAMES = ("report.md", "notes.md", "README.md")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Prose paragraphs wrapped to the terminal, indented blocks (lists of files, examples) as written."""

    def _fill_text(self, text, width, indent):
        import textwrap

        paras = []
        for para in text.split("\n\n"):
            lines = para.splitlines()
            if any(ln.startswith(" ") for ln in lines):
                paras.append("\n".join(indent + ln for ln in lines))
            else:
                paras.append(textwrap.fill(" ".join(para.split()), width, initial_indent=indent,
                                           subsequent_indent=indent))
        return "\n\n".join(paras)


def _foreign_entries(out: Path) -> list[str]:
    """What is in ``out`` apart from the store's own temporaries and staging directories."""
    from comparison.pipeline.store import MANIFEST

    names = sorted(os.listdir(out))
    return [n for n in names if n != MANIFEST and not n.startswith(".egress-set-")
            and not re.match(r"^\..+\.egress-[A-Za-z0-9_]+-[0-9]+-[A-Za-z0-9_]+\.tmp$", n)]


def check_out_dir(path: str, *, command: str | None = None) -> Path:
    """Refuse an output directory that cannot be created, before any work starts.

    A path with ``..`` comes back resolved (``a/x/../../b`` -> ``$PWD/b``): created as written,
    ``mkdir(parents=True)`` would first make the stray directories ``a/x``. With ``command``, an
    existing directory that is not empty must be that command's own previous output (its manifest
    or its record file, :data:`OWN_OUTPUT`): the command replaces only its own files, but a user's
    directory holding ``report.md`` or ``sizes.csv`` of their own would lose them.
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
        if command is not None:
            _check_own_output(out, command)
        return out
    _check_creatable(out)
    return out


def _check_creatable(out: Path) -> None:
    """``out`` does not exist: its nearest existing ancestor (a dangling symlink counts as one) must
    be a writable directory."""
    parent = out.absolute().parent
    while not parent.exists() and not parent.is_symlink():
        parent = parent.parent
    if not parent.is_dir():
        raise SceneError(f"--out {out}: cannot be created ({parent} is not a directory)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SceneError(f"--out {out}: cannot be created ({parent} is not writable)")


def check_out_file(path: str, *, example: str = "run.txt") -> Path:
    """Refuse an output file whose directory cannot be created, before anything is read: the rules
    of :func:`check_out_dir` for the file's parent (``..`` resolved first, so that ``a/x/../../b.txt``
    leaves no stray ``a/x``; a file where a directory must go is one line, not an OSError)."""
    if not str(path).strip():
        raise SceneError(f"--out: empty; expected a file path such as {example}")
    out = Path(path)
    if ".." in out.parts:
        out = out.resolve()  # as check_out_dir: symlinks followed as the kernel would
    if out.is_dir():
        raise SceneError(f"--out {out}: is a directory; give a file name such as {out / example}")
    _check_creatable(out)
    return out


def _check_own_output(out: Path, command: str) -> None:
    from comparison.pipeline.store import read_manifest

    entries = _foreign_entries(out)
    if not entries:
        return
    manifest = read_manifest(out)
    if manifest is not None and manifest["command"] == command:
        return
    if manifest is None and _looks_own(out, entries, command):
        return
    shown = ", ".join(entries[:4]) + (f" and {len(entries) - 4} more" if len(entries) > 4 else "")
    whose = f" (it is the output of 'egress {manifest['command']}')" if manifest is not None else ""
    raise SceneError(f"--out {out}: not empty and not an earlier output of 'egress {command}'{whose}; it holds "
                     f"{shown}; allowed: a new or empty directory, or one 'egress {command}' wrote before")


def _looks_own(out: Path, entries: list[str], command: str) -> bool:
    """Without a manifest: the command's record carries egress's mark, or (no record: an interrupted
    run) every entry is a file the command writes and not all of them are generic names."""
    record = OWN_RECORD.get(command)
    if record in entries:
        if record.endswith(".json"):
            import json

            try:
                doc = json.loads((out / record).read_text())
            except (OSError, ValueError):
                return False
            return isinstance(doc, dict) and any(k in doc for k in RECORD_MARKS)
        return True
    pats = OWN_OUTPUT.get(command, ())
    return (all(any(fnmatch.fnmatchcase(n, pat) for pat in pats) for n in entries)
            and any(n not in GENERIC_NAMES for n in entries))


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
