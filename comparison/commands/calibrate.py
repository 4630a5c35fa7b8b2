"""``egress calibrate``: fit p(rho, r) from a discrete scene's runs, a shipped experiment or your own
trajectories, run the shell model with the fit, compare, and write ``calibration.json``, tables,
figures and a report section.

::

    egress calibrate SCENE --out DIR [--replicates N] [--workers W] [--scheduler ADDRESS] [--seed N]
                         [--set section.key=value ...] [--members M] [--bootstrap B]
    egress calibrate --data NAME --out DIR          # a shipped experiment (comparison.records.datasets)
    egress calibrate --trajectories FILE --exit-line X1,Y1,X2,Y2 --out DIR   # your own (docs/own-data.md)

SCENE must be a ``hopper`` or ``social_force`` scene (the discrete models); the crowd records its
trajectories for the calibration (``output.trajectories = true`` is set). Runs go to
``DIR/sweep/runs/<key>/`` (a rerun reuses finished runs; :mod:`comparison.calibrate.scenes`).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from comparison.commands import options

if TYPE_CHECKING:  # pandas loads when a command runs, not for --help
    import pandas as pd


__all__ = ["add_subparser", "run_command", "laws_table", "calibration_status", "write_outputs"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "calibrate": "fit p(rho, r) from a discrete scene, a shipped experiment or your own trajectories and cross-validate the shell model",
}


def _dataset_names() -> list[str]:
    from comparison.records.datasets import DATASETS

    return list(DATASETS)


CALIBRATE_EPILOG = """writes (into --out, as one set; a SCENE's runs also go to DIR/sweep/runs/<key>/, reused by a rerun):
  calibration.json   the units, the fit, the law selection, the cross-validation and the status
  p_check.csv, crossval.csv, sensitivity.csv (--data and hopper scenes)
  p_check.png, avalanches.png
  report.md

examples:
  egress calibrate hopper --out runs/cal
  egress calibrate --data wuppertal2018_040_c_56_h- --out runs/cal-wup --law logistic
  egress calibrate --trajectories my.txt --exit-line=-0.4,0,0.4,0 --out runs/mine --walkable-area room.wkt"""


def add_subparser(sub) -> None:
    """Register ``calibrate`` on the CLI's subparsers (called by comparison.commands.main)."""
    from comparison.commands.options import REPLICATES_MAX, WORKERS_MAX, int_range as _int_range, seed_arg as _seed_arg

    c = sub.add_parser("calibrate", help=HELP["calibrate"],
                       usage="egress calibrate (SCENE | --data NAME | --trajectories FILE --exit-line X1,Y1,X2,Y2) "
                             "--out DIR [options]",
                       formatter_class=options.HelpFormatter,
                       description="Fit the escape law p(rho, r) of the shell model (eq. min) to the shell-to-shell "
                                   "moves of one source -- a hopper or social_force SCENE run here, a shipped "
                                   "experiment (--data) or your own trajectory file (--trajectories) -- then run "
                                   "the shell model with the fitted law and compare it with the source. Give "
                                   "exactly one of the three sources.",
                       epilog=CALIBRATE_EPILOG)
    c.add_argument("scene", nargs="?", default=None, help="hopper or social_force scene (file or built-in name)")
    c.add_argument("--data", default=None, metavar="NAME",
                   help="a shipped experiment instead of a scene: " + ", ".join(_dataset_names()))
    c.add_argument("--out", required=True, help="output directory")
    c.add_argument("--replicates", type=_int_range("replicates", 1, REPLICATES_MAX), default=1,
                   help="seeds of the discrete scene (default 1)")
    c.add_argument("--workers", type=_int_range("workers", 1, WORKERS_MAX), default=1,
                   help="local processes for the scene's runs (default 1); results do not depend on it")
    c.add_argument("--scheduler", default=None, metavar="ADDRESS", help="as for egress sweep")
    c.add_argument("--seed", type=_seed_arg, default=0, help="root seed (default 0)")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (TOML syntax); repeatable")
    c.add_argument("--members", type=_int_range("members", 1, 10_000), default=None,
                   help="shell-model runs with the fitted p (default 100 for --data, 10 for a scene)")
    c.add_argument("--bootstrap", type=_int_range("bootstrap", 0, 100_000), default=200,
                   help="cluster-bootstrap resamples of the fit (default 200)")
    c.add_argument("--no-sensitivity", dest="sensitivity", action="store_false",
                   help="skip the +-20 %% unit-sensitivity refits (--data, --trajectories)")
    c.add_argument("--sampling-dt", choices=("measured", "scene"), default=None,
                   help="hopper scenes: sample the transitions at the measured dr/v0 from a pilot run, with "
                        "+-20 %% re-extractions for the sensitivity table (default), or at the scene's dt_s")
    c.add_argument("--law", choices=("auto", "paper", "logistic", "table"), default="auto",
                   help="escape law p(rho, r) for the fit and the shell model: auto (default) = the best held-out "
                        "law among those with all parameters identified (docs/calibration.md, Escape laws)")
    c.add_argument("--observation", choices=("gap", "direct"), default="gap",
                   help="observation model of the moves: gap (P = p q_inner m, default) or direct (P = p)")
    c.add_argument("--quiet", action="store_true", help="no progress output")
    from comparison.calibrate.own_data import add_arguments as add_own_data  # --trajectories FILE ...

    add_own_data(c)


def _check_source_options(args: argparse.Namespace) -> None:
    """Options of one source given with another are refused (silently ignored, a --set or --replicates
    with --data would look like it had changed the result)."""
    from comparison.pipeline.scene import SceneError

    if args.scene is None:
        other = "--data" if args.data is not None else "--trajectories"
        for flag, given in (("--set", bool(args.overrides)), ("--replicates", args.replicates != 1),
                            ("--workers", args.workers != 1), ("--scheduler", args.scheduler is not None),
                            ("--sampling-dt", args.sampling_dt is not None)):
            if given:
                raise SceneError(f"{flag}: applies only with a SCENE (it runs the scene), not with {other}")
    elif not args.sensitivity:
        raise SceneError("--no-sensitivity: applies only with --data or --trajectories (a hopper scene's dt rows "
                         "go with --sampling-dt scene)")


def run_command(args: argparse.Namespace) -> int:
    """Dispatch of ``egress calibrate`` (errors as SceneError/ValueError, handled by the CLI)."""
    from comparison.commands.options import check_out_dir
    from comparison.pipeline.progress import Progress
    from comparison.pipeline.scene import SceneError

    from comparison.calibrate.own_data import calibrate_from_args, own_data_given

    own = own_data_given(args)
    n_sources = (args.scene is not None) + (args.data is not None) + own
    if n_sources == 0:
        raise SceneError("calibrate: nothing to calibrate: give a SCENE (e.g. hopper), --data NAME or "
                         "--trajectories FILE")
    if n_sources > 1:
        raise SceneError("calibrate: give either SCENE or --data NAME or --trajectories FILE (exactly one, "
                         f"{n_sources} were given)")
    _check_source_options(args)
    out = check_out_dir(args.out, command="calibrate")
    progress = Progress("calibrate", enabled=not args.quiet)
    if own:
        cal = calibrate_from_args(args, progress)
    elif args.data is not None:
        from comparison.calibrate.pipeline import calibrate_experiment
        from comparison.records.datasets import DATASETS

        if args.data not in DATASETS:
            raise SceneError(f"--data {args.data!r}: unknown; allowed: one of {', '.join(DATASETS)}")
        cal = calibrate_experiment(args.data, seed=args.seed, members=args.members or 100,
                                   n_bootstrap=args.bootstrap, sensitivity=args.sensitivity, progress=progress,
                                   law=args.law, observation=args.observation)
    else:
        from comparison.calibrate.scenes import calibrate_scene

        cal = calibrate_scene(args.scene, out, replicates=args.replicates, workers=args.workers,
                              scheduler=args.scheduler, seed=args.seed, overrides=args.overrides,
                              members=args.members or 10, n_bootstrap=args.bootstrap, progress=progress,
                              sampling_dt=args.sampling_dt or "measured", law=args.law,
                              observation=args.observation)
    files = write_outputs(cal, out)
    calibrated, status = status_of(cal)
    from comparison.calibrate.report import stdout_summary

    print(json.dumps(stdout_summary(cal, out=out, files=files, calibrated=calibrated, status=status), indent=2))
    return 0


def laws_table(selection) -> pd.DataFrame:
    """One row per escape law: held-out log-likelihood per row with its interval, AIC, parameters,
    identified (the report's table)."""
    import pandas as pd

    rows = []
    for name, v in selection.laws.items():
        lo, hi = v["heldout_ci"]
        nid = sum(1 for p in v["parameters"].values() if p["identified"])
        rows.append({"law": name, "heldout_loglik_per_row": v["heldout_loglik_per_row"],
                     "heldout_lo": lo, "heldout_hi": hi, "aic": v["aic"], "n_params": v["n_params"],
                     "identified": f"{nid}/{len(v['parameters'])}", "selected": name == selection.law})
    return pd.DataFrame(rows)


def status_of(cal) -> tuple[bool, str]:
    """The headline of a calibration (:func:`comparison.calibrate.report.status_of`)."""
    from comparison.calibrate.report import status_of as status

    return status(cal)


def calibration_status(law_fit) -> tuple[bool, str]:
    """Is the law that ran the shell model a calibration? (:func:`comparison.calibrate.report.calibration_status`:
    one wording for report.md, calibration.json and stdout.)"""
    from comparison.calibrate.report import calibration_status as status

    return status(law_fit)


#: what ``egress calibrate`` writes into ``--out`` as one set (besides ``sweep/``, the scene runs' cache)
OUTPUT_FILES = ("calibration.json", "p_check.csv", "crossval.csv", "sensitivity.csv (--data, a hopper scene)",
                "p_check.png", "avalanches.png", "report.md")


def write_outputs(cal, out: Path) -> list[str]:
    """calibration.json, the tables (CSV), the figures and report.md into ``out`` as one set
    (:func:`comparison.pipeline.store.staged_set`: interrupted or failed, the previous set stays
    whole; a rerun with other options leaves none of the previous run's files beside its own).
    Returns the files."""
    from comparison.pipeline.store import staged_set

    with staged_set(out, command="calibrate") as stage:
        files = _write_files(cal, stage)
    return files


def _write_files(cal, out: Path) -> list[str]:
    from comparison.pipeline.store import atomic_path, write_json
    from comparison.calibrate.report import report_markdown
    from figures.calibration import draw_crossval, draw_p_check

    out.mkdir(parents=True, exist_ok=True)
    files = ["calibration.json", "p_check.csv", "crossval.csv", "p_check.png", "avalanches.png", "report.md"]
    calibrated, status = status_of(cal)
    write_json(out / "calibration.json", dict(cal.to_json(), calibrated=calibrated, calibration_status=status))
    with atomic_path(out / "p_check.csv") as tmp:
        cal.binned.to_csv(tmp, index=False)
    with atomic_path(out / "crossval.csv") as tmp:
        cal.comparison.table.to_csv(tmp, index=False)
    if not cal.sensitivity.empty:
        with atomic_path(out / "sensitivity.csv") as tmp:
            cal.sensitivity.to_csv(tmp, index=False)
        files.append("sensitivity.csv")
    draw_p_check(cal.binned, out / "p_check.png", title=f"{cal.source}: moved/n vs fitted P")
    draw_crossval({"discrete": cal.comparison.sizes_discrete, "shell model (fitted p)": cal.comparison.sizes_model},
                  out / "avalanches.png", title=f"{cal.source}: avalanche sizes")
    md = report_markdown(cal, status=status,
                         laws_table=laws_table(cal.selection) if getattr(cal, "selection", None) is not None else None)
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(md)
    return files
