"""``egress export RUN_DIR --out FILE``: a stored run's trajectories and walkable area as files
PedPy and JuPedSim read (:func:`comparison.records.export.export_run`)."""
from __future__ import annotations

import json

from comparison.records.export import FORMATS, export_run

__all__ = ["add_subparser", "run_command"]


def add_subparser(sub) -> None:
    """Register ``egress export`` (called by comparison.commands.main)."""
    e = sub.add_parser("export", help="write a run's trajectories and walkable area for PedPy / JuPedSim")
    e.add_argument("run_dir", help="a run directory of 'egress run' (a crowd run with output.trajectories = true)")
    e.add_argument("--format", choices=FORMATS, default="pedpy", dest="export_format",
                   help="pedpy: PeTrack text (id frame x y z, exact frame rate) + walkable area as WKT and "
                        "JuPedSim geometry XML (default)")
    e.add_argument("--out", required=True, metavar="FILE",
                   help="trajectory file to write (e.g. run.txt); FILE.wkt and FILE_geo.xml go beside it")


def run_command(args) -> int:
    """``egress export``: print the written files as JSON."""
    paths = export_run(args.run_dir, args.out, fmt=args.export_format)
    print(json.dumps({k: str(v) for k, v in paths.items()}, indent=2))
    return 0
