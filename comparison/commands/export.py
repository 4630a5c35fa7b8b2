"""``egress export RUN_DIR --out FILE``: a stored run's trajectories and walkable area as files
PedPy and JuPedSim read (:func:`comparison.records.export.export_run`)."""
from __future__ import annotations

from comparison.commands import options
import argparse
import json
from pathlib import Path

from comparison.pipeline.scene import SceneError, check_stored
from comparison.records.export import FORMATS, export_run

__all__ = ["add_subparser", "run_command"]


EXPORT_EPILOG = """writes:
  FILE          PeTrack text: '# framerate: F' (the run's exact rate), then 'id frame x y z' in metres
  FILE.wkt      the walkable area as one WKT polygon
  FILE_geo.xml  the same area as a JuPedSim / JPSreport geometry XML
  (FILE and its two companions are replaced only if FILE is an earlier 'egress export')

examples:
  egress run evacuation --out runs/evac --set output.trajectories=true
  egress export runs/evac --format pedpy --out runs/evac.txt
  egress export runs/ao --out exports/ao.txt      # a replay of AO_300 (run with output.trajectories=true)"""


def add_subparser(sub) -> None:
    """Register ``egress export`` (called by comparison.commands.main)."""
    e = sub.add_parser("export", help="write a run's trajectories and walkable area for PedPy / JuPedSim",
                       formatter_class=options.HelpFormatter,
                       description="Write the trajectories of a stored crowd run (egress run ... --set "
                                   "output.trajectories=true) and its walkable area in the files PedPy and JuPedSim "
                                   "read. The run's record is checked first; nothing is written inside the run.",
                       epilog=EXPORT_EPILOG)
    e.add_argument("run_dir", help="a run directory of 'egress run' (a crowd run with output.trajectories = true)")
    e.add_argument("--format", choices=FORMATS, default="pedpy", dest="export_format",
                   help="pedpy: PeTrack text (id frame x y z, exact frame rate) + walkable area as WKT and "
                        "JuPedSim geometry XML (default)")
    e.add_argument("--out", required=True, metavar="FILE",
                   help="trajectory file to write (e.g. run.txt); FILE.wkt and FILE_geo.xml go beside it")


def _output_paths(out: Path) -> list[Path]:
    return [out, out.with_suffix(".wkt"), out.with_name(out.stem + "_geo.xml")]


def _check_out(run_dir: Path, out: Path) -> None:
    """--out may not lie inside the run (it would overwrite the run's own tables or run.json), and
    files of the same names are replaced only if they are an earlier export."""
    if out.is_dir():
        raise SceneError(f"--out {out}: is a directory; give a file name such as {out / 'run.txt'}")
    run = run_dir.resolve()
    for p in _output_paths(out):
        target = p.resolve()
        if target == run or run in target.parents:
            raise SceneError(f"--out {out}: {p.name} would be written inside the run directory {run_dir} (its "
                             f"tables and run.json are the run's record); allowed: a path outside it")
    existing = [p for p in _output_paths(out) if p.exists()]
    if existing and not _earlier_export(out):
        raise SceneError(f"--out {out}: {', '.join(p.name for p in existing)} exist(s) and {out.name} is not an "
                         f"earlier 'egress export' (no '{_HEADER}' first line); allowed: a new file name")


_HEADER = "# description: egress run"


def _earlier_export(out: Path) -> bool:
    try:
        with out.open(encoding="utf-8", errors="replace") as fh:
            return fh.readline().startswith(_HEADER)
    except OSError:
        return False


def run_command(args) -> int:
    """``egress export``: print the written files as JSON. The run's record is checked first (its
    configuration as a scene's would be), then the output paths, then everything is written."""
    from comparison import models
    from comparison.pipeline.store import StoreError, read_record

    run_dir = Path(args.run_dir)
    try:
        record = read_record(run_dir)
    except StoreError as exc:
        raise SceneError(str(exc)) from None
    check_stored(record.get("config"), models.schemas(), where=f"{run_dir / 'run.json'}: config")
    out = Path(args.out)
    _check_out(run_dir, out)
    paths = export_run(args.run_dir, args.out, fmt=args.export_format)
    print(json.dumps({k: str(v) for k, v in paths.items()}, indent=2))
    return 0
