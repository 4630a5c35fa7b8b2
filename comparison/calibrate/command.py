"""``egress calibrate``: run a discrete scene through the sweep machinery (resumable, any scheduler),
fit p(rho, r), run the shell model with the fit, compare, write ``calibration.json``, tables,
figures and a report section.

::

    egress calibrate SCENE --out DIR [--replicates N] [--workers W] [--scheduler ADDRESS] [--seed N]
                         [--set section.key=value ...] [--members M] [--bootstrap B]
    egress calibrate --data NAME --out DIR          # a shipped experiment (comparison.experiments)

SCENE must be a ``hopper`` or ``social_force`` scene (the discrete models); the crowd records its
trajectories for the calibration (``output.trajectories = true`` is set). Runs go to
``DIR/sweep/runs/<key>/`` (a rerun reuses finished runs).

Default run lengths: those of the scene. ``docs/calibration.md`` ("accuracy versus cost") gives
the interval widths per simulated time; the hopper's 95 % interval of beta narrows as T^-0.5, so
a 60-time-unit run pins beta to ~3 % and longer runs buy sqrt(T).
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["add_subparser", "run_command", "calibrate_scene", "write_outputs"]

MODELS = ("hopper", "social_force")


def add_subparser(sub) -> None:
    """Register ``calibrate`` on the CLI's subparsers (called by comparison.pipeline.cli)."""
    from comparison.pipeline.options import REPLICATES_MAX, WORKERS_MAX, int_range as _int_range, seed_arg as _seed_arg

    c = sub.add_parser("calibrate", help="fit p(rho, r) from a discrete scene or a shipped experiment and "
                                         "cross-validate the shell model")
    c.add_argument("scene", nargs="?", default=None, help="hopper or social_force scene (file or built-in name)")
    c.add_argument("--data", default=None, metavar="NAME", help="a shipped experiment instead of a scene")
    c.add_argument("--out", required=True, help="output directory")
    c.add_argument("--replicates", type=_int_range("replicates", 1, REPLICATES_MAX), default=1,
                   help="seeds of the discrete scene (default 1)")
    c.add_argument("--workers", type=_int_range("workers", 1, WORKERS_MAX), default=1)
    c.add_argument("--scheduler", default=None, metavar="ADDRESS", help="as for egress sweep")
    c.add_argument("--seed", type=_seed_arg, default=0, help="root seed (default 0)")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    c.add_argument("--members", type=_int_range("members", 1, 10_000), default=None,
                   help="shell-model runs with the fitted p (default 100 for --data, 10 for a scene)")
    c.add_argument("--bootstrap", type=_int_range("bootstrap", 0, 100_000), default=200,
                   help="cluster-bootstrap resamples of the fit (default 200)")
    c.add_argument("--no-sensitivity", dest="sensitivity", action="store_false",
                   help="skip the +-20 %% unit-sensitivity refits (--data)")
    c.add_argument("--quiet", action="store_true")


def run_command(args: argparse.Namespace) -> int:
    """Dispatch of ``egress calibrate`` (errors as SceneError/ValueError, handled by the CLI)."""
    from comparison.pipeline.options import check_out_dir
    from comparison.pipeline.progress import Progress
    from comparison.pipeline.scene import SceneError

    if (args.scene is None) == (args.data is None):
        raise SceneError("calibrate: give either SCENE or --data NAME (not both)")
    out = check_out_dir(args.out)
    progress = Progress("calibrate", enabled=not args.quiet)
    if args.data is not None:
        from comparison.calibrate.pipeline import calibrate_experiment
        from comparison.experiments import DATASETS

        if args.data not in DATASETS:
            raise SceneError(f"--data {args.data!r}: unknown; allowed: one of {', '.join(DATASETS)}")
        cal = calibrate_experiment(args.data, seed=args.seed, members=args.members or 100,
                                   n_bootstrap=args.bootstrap, sensitivity=args.sensitivity, progress=progress)
    else:
        cal = calibrate_scene(args.scene, out, replicates=args.replicates, workers=args.workers,
                              scheduler=args.scheduler, seed=args.seed, overrides=args.overrides,
                              members=args.members or 10, n_bootstrap=args.bootstrap, progress=progress)
    files = write_outputs(cal, out)
    print(json.dumps({"out": str(out), "calibration": str(out / "calibration.json"), "files": files,
                      "parameters": {k: cal.fit.describe(k) for k in ("beta", "gamma", "epsilon")},
                      "verdicts": {r["quantity"]: r["verdict"] for r in cal.comparison.table.to_dict("records")}},
                     indent=2))
    return 0


def calibrate_scene(scene: str, out: Path, *, replicates: int, workers: int, scheduler, seed: int, overrides,
                    members: int, n_bootstrap: int, progress=None):
    """Run a hopper / social_force scene's replicates via the sweep machinery and calibrate."""
    from comparison.pipeline.runner import resolve_scene
    from comparison.pipeline.scene import SceneError, load_toml
    from comparison.pipeline.store import read_run
    from comparison.pipeline.sweep import plan, run_sweep

    raw = load_toml(resolve_scene(scene))
    model = raw.get("model")
    if model not in MODELS:
        raise SceneError(f"calibrate: scene model {model!r}; allowed: one of {', '.join(MODELS)} (the discrete models)")
    overrides = list(overrides)
    if model == "social_force":
        overrides += ["output.trajectories=true", "output.shells=true"]
    if scheduler is not None:
        from comparison.pipeline.executors import check_scheduler

        check_scheduler(scheduler)
    tasks = plan(raw, {}, replicates=replicates, root_seed=seed, overrides=overrides)
    sweep_dir = out / "sweep"
    w = min(workers, len(tasks), os.cpu_count() or 1)
    kw = {"scheduler": scheduler} if scheduler is not None else {}
    df = run_sweep(tasks, sweep_dir, workers=w, progress=progress, **kw)
    recs = []
    for t in tasks:
        record, tables = read_run(sweep_dir / "runs" / t["key"])
        recs.append((t["config"], record, tables))
    if model == "hopper":
        from comparison.calibrate.pipeline import calibrate_hopper

        records = []
        for cfg, record, tables in recs:
            if "transitions" not in tables:
                raise SceneError("sampling.record_shells: the calibration needs the shells and transitions tables; "
                                 "set sampling.record_shells = true")
            h, s = cfg["hopper"], cfg["sampling"]
            params = {"orifice_width": h["orifice_width"], "dr": s["dr"], "dt_s": record["summary"]["dt_s"],
                      "n_shells": s["n_shells"], "f": h["f"], "transient": s["transient"], "duration": h["duration"]}
            records.append({"params": params, "events": tables["events"], "shells": tables["shells"],
                            "transitions": tables["transitions"], "flow_rate": record["summary"]["flow_rate"]})
        cal = calibrate_hopper(records, seed=seed, members=members, n_bootstrap=n_bootstrap)
    else:
        from comparison.calibrate.pipeline import calibrate_positions

        # pool replicates as one record of independent rooms: particle ids made unique per run
        pos, ev = [], []
        for i, (cfg, record, tables) in enumerate(recs):
            off = i * 1_000_000
            pos.append(tables["trajectories"].assign(particle=tables["trajectories"]["particle"] + off, t=lambda d, i=i: d["t"]))
            ev.append(tables["events"].assign(particle=tables["events"]["particle"] + off))
        cfg = recs[0][0]
        center, inward, r0 = _crowd_door(cfg)
        if len(recs) > 1:
            raise SceneError("calibrate: the crowd pipeline drains one room; use --replicates 1 "
                             "(several rooms would need one shell-model comparison each)")
        cal = calibrate_positions(f"scene:{cfg.get('name') or model}", pos[0], ev[0], center=center, inward=inward,
                                  r0=r0, seed=seed, members=members, n_bootstrap=n_bootstrap, progress=progress)
    cal.extra["sweep"] = {"runs": int(len(df)), "cached": int(df["cached"].sum()), "dir": str(sweep_dir)}
    return cal


def _crowd_door(cfg: dict):
    """Door centre, flow direction and half-width of a social_force scene."""
    c, g = cfg["crowd"], cfg.get("geometry", {})
    if g.get("door"):
        x1, y1, x2, y2 = map(float, g["door"])
        center = (0.5 * (x1 + x2), 0.5 * (y1 + y2))
        if g.get("outward"):
            ox, oy = map(float, g["outward"])
        else:
            ox, oy = -(y2 - y1), x2 - x1
        n = math.hypot(ox, oy)
        return center, (ox / n, oy / n), 0.5 * math.hypot(x2 - x1, y2 - y1)
    # the default room: door in the middle of the wall x = room_width, passage towards +x
    return (float(c["room_width"]), 0.5 * float(c["room_depth"])), (1.0, 0.0), 0.5 * float(c["door_width"])


def write_outputs(cal, out: Path) -> list[str]:
    """calibration.json, the tables (CSV), the figures and report.md into ``out``; returns the files."""
    from comparison.pipeline.store import atomic_path, write_json
    from comparison.studies.calibration import _comp_md, _fit_md
    from comparison.pipeline.report import markdown_table
    from figures.calibration import draw_crossval, draw_p_check

    out.mkdir(parents=True, exist_ok=True)
    files = ["calibration.json", "p_check.csv", "crossval.csv", "p_check.png", "avalanches.png", "report.md"]
    write_json(out / "calibration.json", cal.to_json())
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
    md = [f"# Calibration: {cal.source}", "",
          f"Units: dr = {cal.units.dr:.4g}, v0 = {cal.units.v_free:.4g}, dt = {cal.units.dt:.4g}, "
          f"rho_max = {cal.units.rho_max:.4g} ({'; '.join(f'{k}: {v}' for k, v in cal.units.method.items())}). "
          f"Observation model {cal.fit.observation}; over-dispersion chi2/df = {cal.fit.dispersion:.3g}.", "",
          _fit_md(cal), "", "Cross-validation against the shell model with the fitted p:", "", _comp_md(cal), ""]
    if not cal.sensitivity.empty:
        md += ["Sensitivity to the units (+-20 %):", "", markdown_table(cal.sensitivity), ""]
    md += ["Caveats: " + "; ".join(cal.caveats) + ".", "", "![p check](p_check.png) ![avalanches](avalanches.png)", ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(md))
    return files
