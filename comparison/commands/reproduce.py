"""``egress reproduce``: the paper's figures, the accuracy-versus-cost studies and the report.

Each study is a module with ``reproduce(out_dir, *, scale, seed, progress) -> ReportSection``.
Studies write into a staging directory next to the output directory; only when every study has
succeeded are the files moved into place (``os.replace``, one by one) and ``report.md`` and
``summary.json`` written last. A failed or interrupted (Ctrl-C) study leaves the previous output
untouched; an interrupt during the move leaves no ``summary.json``.

Seeds: study ``i`` gets ``SeedSequence(seed, spawn_key=(i,))`` reduced to an integer, so a
study's numbers do not depend on which other studies run (``--only``).
"""
from __future__ import annotations

import importlib
import os
import platform
import shutil
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

import numpy as np

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection
from comparison.pipeline.store import package_version, write_json

__all__ = ["STUDIES", "reproduce", "study_seed", "add_subparser", "run_command"]

# study name -> module; the order is the report's order and fixes each study's seed index.
STUDIES: dict[str, str] = {
    "continuum": "comparison.studies.continuum",
    "shell": "comparison.studies.shell",
    "experiments": "comparison.studies.experiments",
    "hopper": "comparison.studies.hopper",
    "evacuation": "comparison.studies.evacuation",
    "calibration": "comparison.studies.calibration",
    "peers": "comparison.studies.peers",
    "vibrated": "comparison.studies.vibrated",  # new studies go last: the others keep their seed index
    "capacity": "comparison.studies.capacity",
    "gap": "comparison.studies.gap",
}


#: Wall seconds of each study on an otherwise idle 2-core machine (measured with ``egress reproduce``),
#: used only to share the progress bar between the studies, so its ETA is honest when the studies
#: differ tenfold in cost (an equal share each said "4 min 40 s left" at 67 %). Unlisted: 30 s.
STUDY_COST_S: dict[str, dict[str, float]] = {
    # measured 2026-12-17, egress reproduce on a quiet 2-core machine right after the kernels
    # changed (numba compiling afresh, as on a new install): 522 s in all (capacity since trimmed to 26 s)
    "quick": {"continuum": 10, "shell": 61, "experiments": 1, "hopper": 80, "evacuation": 62, "calibration": 212,
              "peers": 29, "vibrated": 5, "capacity": 26, "gap": 10},
    # full: rough (the hopper's 1778 s measured, the others scaled from their quick share)
    "full": {"continuum": 60, "shell": 2400, "experiments": 5, "hopper": 1800, "evacuation": 900,
             "calibration": 900},
}


def _progress_shares(names: Sequence[str], scale: str) -> list[tuple[float, float]]:
    """(lo, hi) of the overall progress for each study, proportional to its expected cost."""
    cost = [float(STUDY_COST_S.get(scale, {}).get(n, 30.0)) for n in names]
    total = sum(cost) or 1.0
    edges = [0.0]
    for c in cost:
        edges.append(edges[-1] + c / total)
    edges[-1] = 1.0
    return list(zip(edges[:-1], edges[1:]))


def study_seed(root: int, name: str) -> int:
    """Integer seed of a study: independent of which other studies run."""
    index = list(STUDIES).index(name)
    return int(np.random.SeedSequence(root, spawn_key=(index,)).generate_state(1, np.uint64)[0] >> 1)


def _move_tree(src: Path, dst: Path) -> None:
    for path in sorted(src.rglob("*")):
        if path.is_file():
            target = dst / path.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)


def reproduce(out_dir: str | Path, *, scale: str = "quick", seed: int = 2006,
              only: Sequence[str] | None = None, progress: Progress | None = None) -> dict:
    """Run the studies and write figures, tables, ``report.md`` and ``summary.json``.

    Returns the summary dictionary (also written to ``summary.json``).
    """
    if scale not in ("quick", "full"):
        raise ValueError(f"scale: {scale!r}; allowed: 'quick' or 'full'")
    names = list(STUDIES) if not only else [n for n in STUDIES if n in only]
    unknown = set(only or ()) - set(STUDIES)
    if unknown:
        raise ValueError(f"only: unknown studies {sorted(unknown)}; allowed: {', '.join(STUDIES)}")
    progress = progress or silent()
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    t_start = time.perf_counter()
    sections: list[ReportSection] = []
    timings: dict[str, float] = {}
    try:
        shares = _progress_shares(names, scale)
        for i, name in enumerate(names):
            module = importlib.import_module(STUDIES[name])
            sub = progress.sub(*shares[i])
            sub(0.0, f"study {name}")
            t0 = time.perf_counter()
            section = module.reproduce(staging, scale=scale, seed=study_seed(seed, name), progress=sub)
            timings[name] = time.perf_counter() - t0
            sub(1.0, f"study {name} done in {timings[name]:.1f} s")
            sections.append(section)
        out.mkdir(parents=True, exist_ok=True)
        # The old record goes first: a move interrupted halfway leaves no summary.json/report.md
        # that would describe a mix of old and new files.
        for name in ("summary.json", "report.md"):
            (out / name).unlink(missing_ok=True)
        _move_tree(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)

    wall = time.perf_counter() - t_start
    summary = {
        "egress_version": package_version(),
        "command": f"egress reproduce --scale {scale} --seed {seed}" + "".join(f" --only {n}" for n in only or ()),
        "scale": scale,
        "seed": seed,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "wall_time_s": wall,
        "study_wall_time_s": timings,
        "studies": {s.key: s.summary for s in sections},
        "files": sorted({f for s in sections for f in s.files}),
    }
    _write_report(out, sections, summary)
    write_json(out / "summary.json", summary)
    return summary


def _write_report(out: Path, sections: list[ReportSection], summary: dict) -> None:
    from comparison.pipeline.store import atomic_path

    lines = [
        "# egress report",
        "",
        "Reproduction of Helbing, Johansson, Mathiesen, Jensen & Hansen, *Analytical approach to "
        "continuous and intermittent bottleneck flows*, PRL 97, 168001 (2006), with measured "
        "accuracy-versus-cost studies.",
        "",
        f"- command: `{summary['command']}`",
        f"- egress {summary['egress_version']}, Python {summary['machine']['python']}, "
        f"{summary['machine']['cpus']} CPUs, {summary['created_utc']}",
        f"- wall time: {summary['wall_time_s']:.1f} s "
        + "(" + ", ".join(f"{k} {v:.1f} s" for k, v in summary["study_wall_time_s"].items()) + ")",
        "- numbers behind every figure are in the CSV files next to it; `summary.json` holds the "
        "headline numbers.",
        "",
    ]
    for s in sections:
        lines += [f"## {s.title}", "", s.markdown.strip(), ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def add_subparser(sub) -> None:
    from comparison.commands.options import seed_arg

    rp = sub.add_parser("reproduce", help="reproduce the paper's figures, the accuracy-cost studies and the report")
    rp.add_argument("--out", default="egress-out", help="output directory (default: egress-out)")
    rp.add_argument("--scale", choices=("quick", "full"), default="quick",
                    help="quick (default, a few minutes) or full (publication statistics, long)")
    rp.add_argument("--seed", type=seed_arg, default=2006, help="root seed (default 2006)")
    rp.add_argument("--only", action="append", default=None, metavar="STUDY",
                    help="run only this study (repeatable); one of: " + ", ".join(STUDIES))
    rp.add_argument("--quiet", action="store_true", help="no progress output")


def run_command(args) -> int:
    import json

    from comparison.commands.options import check_out_dir, progress_for
    from comparison.pipeline.scene import SceneError

    only = args.only
    if only:
        for s in only:
            if s not in STUDIES:
                raise SceneError(f"--only {s!r}: unknown study; allowed: one of {', '.join(STUDIES)}")
    out = check_out_dir(args.out)
    with progress_for(args, "reproduce") as progress:
        summary = reproduce(out, scale=args.scale, seed=args.seed, only=only, progress=progress)
    print(json.dumps({"out": str(out), "report": str(out / "report.md"),
                      "wall_time_s": summary["wall_time_s"]}, indent=2))
    return 0
