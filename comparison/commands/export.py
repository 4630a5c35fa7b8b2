"""``egress export RUN_DIR --format pedpy|jupedsim|xyz|lammps --out FILE``: a stored run's positions
(and walkable area) as files PedPy, JuPedSim's visualiser or OVITO open
(:func:`comparison.records.export.export_run`)."""
from __future__ import annotations

import json
from pathlib import Path

from comparison.commands import options
from comparison.pipeline.scene import SceneError, check_stored

__all__ = ["add_subparser", "run_command"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "export": "write a run's trajectories and walkable area for PedPy / JuPedSim / OVITO",
}

EXPORT_EPILOG = """writes (--format pedpy, the default):
  FILE          PeTrack text: '# framerate: F' (the run's exact rate), then 'id frame x y z' in metres
  STEM.wkt      the walkable area as one WKT polygon (STEM: FILE without its suffix, runs/evac.txt -> runs/evac.wkt)
  STEM_geo.xml  the same area as a JuPedSim / JPSreport geometry XML (runs/evac_geo.xml)
  --format jupedsim, xyz, lammps: FILE alone
  Existing files are replaced only if FILE is an earlier 'egress export' of that format (a LAMMPS
  dump carries no mark of its writer: give a new name); nothing is written inside the run directory.

examples:
  egress run evacuation --out runs/evac --set output.trajectories=true
  egress export runs/evac --format pedpy --out runs/evac.txt
  egress export runs/evac --format jupedsim --out runs/evac.sqlite   # JuPedSim's visualiser opens it"""


def add_subparser(sub) -> None:
    """Register ``egress export`` (called by comparison.commands.main)."""
    from comparison.records.export import FORMATS

    e = sub.add_parser("export", help=HELP["export"], formatter_class=options.HelpFormatter,
                       description="Write the positions of a stored run (a crowd run of 'egress run' or 'egress "
                                   "replay' with output.trajectories = true; a hopper run stores none) and, for "
                                   "PedPy, its walkable area in the files PedPy, JuPedSim's visualiser or OVITO "
                                   "open. The run's record is checked first; nothing is written inside the run.",
                       epilog=EXPORT_EPILOG)
    e.add_argument("run_dir", help="a run directory of 'egress run' with positions (a crowd run with "
                                   "output.trajectories = true)")
    e.add_argument("--format", choices=tuple(FORMATS), default="pedpy", dest="export_format",
                   help="; ".join(f"{k}: {v}" for k, v in FORMATS.items()) + " (default pedpy)")
    e.add_argument("--out", required=True, metavar="FILE",
                   help="trajectory file to write (e.g. run.txt, run.sqlite, run.xyz, run.dump); with pedpy, "
                        "STEM.wkt and STEM_geo.xml go beside it (run.txt: run.wkt, run_geo.xml)")


def _output_paths(out: Path, fmt: str = "pedpy") -> list[Path]:
    return [out, out.with_suffix(".wkt"), out.with_name(out.stem + "_geo.xml")] if fmt == "pedpy" else [out]


def _check_out(run_dir: Path, out: Path, *, fmt: str = "pedpy") -> None:
    """--out may not lie inside the run (it would overwrite the run's own tables or run.json), and
    files of the same names are replaced only if they are an earlier export (their mark,
    :func:`comparison.records.export.is_earlier_export`; a LAMMPS dump has none, so never)."""
    from comparison.records.export import is_earlier_export

    if out.is_dir():
        raise SceneError(f"--out {out}: is a directory; give a file name such as {out / 'run.txt'}")
    run = run_dir.resolve()
    for p in _output_paths(out, fmt):
        target = p.resolve()
        if target == run or run in target.parents:
            raise SceneError(f"--out {out}: {p.name} would be written inside the run directory {run_dir} (its "
                             f"tables and run.json are the run's record); allowed: a path outside it")
    existing = [p for p in _output_paths(out, fmt) if p.exists() or p.is_symlink()]
    if existing and not (out.is_file() and not out.is_symlink() and is_earlier_export(out, fmt)):
        why = {"pedpy": f"no '{_HEADER}' first line",
               "jupedsim": "no metadata row generator = egress",
               "xyz": "no generator=egress on its first comment line",
               "lammps": "a LAMMPS dump carries no mark of the program that wrote it, so egress replaces none"}[fmt]
        raise SceneError(f"--out {out}: {', '.join(p.name for p in existing)} exist(s) and {out.name} is not an "
                         f"earlier 'egress export' ({why}); allowed: a new file name")


_HEADER = "# description: egress run"


def run_command(args) -> int:
    """``egress export``: print the written files as JSON. The run's record is checked first (its
    configuration as a scene's would be), then the output paths, then everything is written."""
    from comparison import models
    from comparison.pipeline.store import StoreError, read_record
    from comparison.records.export import export_run

    run_dir = Path(args.run_dir)
    try:
        record = read_record(run_dir)
    except StoreError as exc:
        raise SceneError(str(exc)) from None
    check_stored(record.get("config"), models.schemas(), where=f"{run_dir / 'run.json'}: config")
    out = options.check_out_file(args.out)
    _check_out(run_dir, out, fmt=args.export_format)
    paths = export_run(args.run_dir, out, fmt=args.export_format)
    print(json.dumps({k: str(v) for k, v in paths.items()}, indent=2))
    return 0
