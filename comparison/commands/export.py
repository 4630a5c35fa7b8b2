"""``egress export RUN_DIR --format pedpy|jupedsim|xyz|lammps --out FILE``: a stored run's positions
(and walkable area) as files PedPy, JuPedSim's visualiser or OVITO open
(:func:`comparison.records.export.export_run`)."""
from __future__ import annotations

import json

__all__ = ["add_subparser", "run_command"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "export": "write a run's trajectories and walkable area for PedPy / JuPedSim / OVITO",
}


def add_subparser(sub) -> None:
    """Register ``egress export`` (called by comparison.commands.main)."""
    from comparison.records.export import FORMATS

    e = sub.add_parser("export", help=HELP["export"])
    e.add_argument("run_dir", help="a run directory of 'egress run' with positions (a crowd run with "
                                   "output.trajectories = true)")
    e.add_argument("--format", choices=tuple(FORMATS), default="pedpy", dest="export_format",
                   help="; ".join(f"{k}: {v}" for k, v in FORMATS.items()) + " (default pedpy)")
    e.add_argument("--out", required=True, metavar="FILE",
                   help="trajectory file to write (e.g. run.txt, run.sqlite, run.xyz, run.dump); with pedpy, "
                        "FILE.wkt and FILE_geo.xml go beside it")


def run_command(args) -> int:
    """``egress export``: print the written files as JSON."""
    from comparison.records.export import export_run

    paths = export_run(args.run_dir, args.out, fmt=args.export_format)
    print(json.dumps({k: str(v) for k, v in paths.items()}, indent=2))
    return 0
