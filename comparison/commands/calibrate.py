"""``egress calibrate``: run a discrete scene through the sweep machinery (resumable, any scheduler),
fit p(rho, r), run the shell model with the fit, compare, write ``calibration.json``, tables,
figures and a report section.

::

    egress calibrate SCENE --out DIR [--replicates N] [--workers W] [--scheduler ADDRESS] [--seed N]
                         [--set section.key=value ...] [--members M] [--bootstrap B]
    egress calibrate --data NAME --out DIR          # a shipped experiment (comparison.records.datasets)
    egress calibrate --trajectories FILE --exit-line X1,Y1,X2,Y2 --out DIR   # your own (docs/own-data.md)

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

__all__ = ["add_subparser", "run_command", "calibrate_scene", "calibrate_crowd_replicates", "write_outputs"]

MODELS = ("hopper", "social_force")


def _dataset_names() -> list[str]:
    from comparison.records.datasets import DATASETS

    return list(DATASETS)


def add_subparser(sub) -> None:
    """Register ``calibrate`` on the CLI's subparsers (called by comparison.commands.main)."""
    from comparison.commands.options import REPLICATES_MAX, WORKERS_MAX, int_range as _int_range, seed_arg as _seed_arg

    c = sub.add_parser("calibrate", help="fit p(rho, r) from a discrete scene, a shipped experiment or your own "
                                         "trajectories and cross-validate the shell model")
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
                   help="skip the +-20 %% unit-sensitivity refits (--data)")
    c.add_argument("--sampling-dt", choices=("measured", "scene"), default="measured",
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
    out = check_out_dir(args.out)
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
        cal = calibrate_scene(args.scene, out, replicates=args.replicates, workers=args.workers,
                              scheduler=args.scheduler, seed=args.seed, overrides=args.overrides,
                              members=args.members or 10, n_bootstrap=args.bootstrap, progress=progress,
                              sampling_dt=args.sampling_dt, law=args.law, observation=args.observation)
    files = write_outputs(cal, out)
    calibrated, status = calibration_status(getattr(cal, "law_fit", None))
    print(json.dumps({"out": str(out), "calibration": str(out / "calibration.json"), "files": files,
                      "law": getattr(cal.law_fit, "law", "paper"), "calibrated": calibrated, "status": status,
                      "parameters": ({k: cal.law_fit.describe(k) for k in cal.law_fit.parameters}
                                     if getattr(cal, "law_fit", None) is not None else
                                     {k: cal.fit.describe(k) for k in ("beta", "gamma", "epsilon")}),
                      "verdicts": {r["quantity"]: r["verdict"] for r in cal.comparison.table.to_dict("records")}},
                     indent=2))
    return 0


def calibrate_scene(scene: str, out: Path, *, replicates: int, workers: int, scheduler, seed: int, overrides,
                    members: int, n_bootstrap: int, progress=None, sampling_dt: str = "measured", law: str = "auto",
                    observation: str = "gap"):
    """Run a hopper / social_force scene's replicates via the sweep machinery and calibrate.

    Hopper, ``sampling_dt="measured"``: a pilot run (:data:`PILOT_DURATION`, same seed) measures
    dr / v0 (:func:`comparison.calibrate.pipeline.hopper_dt_measured`); the replicates are then
    sampled at that interval (whole read-outs, ``solver.check_every`` = 2) and, for the
    sensitivity table's dt rows, again at 0.8 and 1.2 of it (the same seeds: the same trajectories,
    the transitions re-extracted). Every run goes through the sweep store, so all of it resumes."""
    from comparison.runs.runner import resolve_scene
    from comparison.pipeline.scene import SceneError, load_toml
    from comparison.pipeline.store import read_run
    from comparison.runs.sweep import plan, run_sweep

    raw = load_toml(resolve_scene(scene))
    model = raw.get("model")
    if model not in MODELS:
        raise SceneError(f"calibrate: scene model {model!r}; allowed: one of {', '.join(MODELS)} (the discrete models)")
    overrides = list(overrides)
    if model == "social_force":
        overrides += ["output.trajectories=true", "output.shells=true"]
    if scheduler is not None:
        from comparison.runs.executors import check_scheduler

        check_scheduler(scheduler)
    if sampling_dt not in ("measured", "scene"):
        raise SceneError(f"sampling_dt: {sampling_dt!r}; allowed: 'measured' or 'scene'")
    sweep_dir = out / "sweep"
    kw = {"scheduler": scheduler} if scheduler is not None else {}
    # every run this command will do is validated before the first one starts (nothing written on a bad value)
    plan(raw, {}, replicates=replicates, root_seed=seed, overrides=list(overrides))
    if model == "hopper" and sampling_dt == "measured":
        from comparison.calibrate.pipeline import MEASURED_DT_CHECK_EVERY as _ce

        try:
            plan(raw, {}, replicates=1, root_seed=seed,
                 overrides=list(overrides) + [f"solver.check_every={_ce}", f"hopper.duration={PILOT_DURATION}"])
        except SceneError as exc:
            raise SceneError(f"calibrate: the pilot run that measures dr/v0 (hopper.duration = {PILOT_DURATION:g}) "
                             f"cannot run with these settings: {exc}; lower the value or use --sampling-dt scene") from None

    def sweep(ovr, reps, sub, prog=None):
        ts = plan(raw, {}, replicates=reps, root_seed=seed, overrides=list(ovr))
        base = sweep_dir if sub is None else sweep_dir / sub
        d = run_sweep(ts, base, workers=min(workers, len(ts), os.cpu_count() or 1), progress=prog, **kw)
        return d, [(t["config"], *read_run(base / "runs" / t["key"])) for t in ts]

    dt_info, dt_recs = None, {}
    if model == "hopper" and sampling_dt == "measured":
        from comparison.calibrate.pipeline import (MEASURED_DT_CHECK_EVERY, hopper_dt_measured,
                                                   hopper_sampling_interval)

        ce = f"solver.check_every={MEASURED_DT_CHECK_EVERY}"
        _, pil = sweep(overrides + [ce, f"hopper.duration={PILOT_DURATION}"], 1, "pilot",
                       progress.sub(0.0, 0.1) if progress else None)
        pc, prec, ptab = pil[0]
        dt_pilot, _ = hopper_dt_measured(ptab["shells"], flow_rate=float(prec["summary"]["flow_rate"]),
                                         orifice_width=float(pc["hopper"]["orifice_width"]),
                                         dr=float(pc["sampling"]["dr"]))
        if not (math.isfinite(dt_pilot) and dt_pilot > 0):
            raise SceneError("calibrate: the pilot run had no outflow, so dr/v0 cannot be measured; "
                             "use --sampling-dt scene")
        step = float(pc["solver"]["dt"])
        dt_s = hopper_sampling_interval(dt_pilot, dt=step, check_every=MEASURED_DT_CHECK_EVERY)
        overrides = overrides + [ce, f"sampling.dt_s={dt_s!r}"]
        dt_info = {"dt_pilot": dt_pilot, "dt_s": dt_s, "pilot_duration": PILOT_DURATION}
        for f in DT_FACTORS:
            dtf = hopper_sampling_interval(f * dt_s, dt=step, check_every=MEASURED_DT_CHECK_EVERY)
            _, rr = sweep([o for o in overrides if not o.startswith("sampling.dt_s=")] + [f"sampling.dt_s={dtf!r}"],
                          replicates, f"dt_{f:g}")
            dt_recs[round(dtf / dt_s, 3)] = [_hopper_record(c, r, t) for c, r, t in rr]
    df, recs = sweep(overrides, replicates, None, progress.sub(0.1, 0.8) if (progress and dt_info) else progress)
    if model == "hopper":
        from comparison.calibrate.pipeline import calibrate_hopper

        records = [_hopper_record(c, r, t) for c, r, t in recs]
        cal = calibrate_hopper(records, seed=seed, members=members, n_bootstrap=n_bootstrap,
                               dt_records=dt_recs or None, law=law, observation=observation)
        if dt_info:
            cal.extra["dt_pilot"] = dt_info
    else:
        from comparison.calibrate.pipeline import calibrate_positions

        cfg = recs[0][0]
        center, inward, r0 = _crowd_door(cfg)
        source = f"scene:{cfg.get('name') or model}"
        if len(recs) == 1:
            tables = recs[0][2]
            cal = calibrate_positions(source, tables["trajectories"], tables["events"], center=center, inward=inward,
                                      r0=r0, seed=seed, members=members, n_bootstrap=n_bootstrap, progress=progress,
                                      law=law, observation=observation)
        else:
            cal = calibrate_crowd_replicates(source, [(t["trajectories"], t["events"]) for _, _, t in recs],
                                             center=center, inward=inward, r0=r0, seed=seed, members=members,
                                             n_bootstrap=n_bootstrap, progress=progress, law=law,
                                             observation=observation)
    cal.extra["sweep"] = {"runs": int(len(df)), "cached": int(df["cached"].sum()), "dir": str(sweep_dir)}
    return cal


#: Length of the hopper pilot run that measures dr / v0 (time units; includes the transient).
PILOT_DURATION = 25.0
#: Sampling intervals of the dt sensitivity rows, relative to the measured one.
DT_FACTORS = (0.8, 1.2)


def _hopper_record(cfg: dict, record: dict, tables: dict) -> dict:
    """A stored hopper run as the record :func:`comparison.calibrate.pipeline.calibrate_hopper` takes."""
    from comparison.pipeline.scene import SceneError

    if "transitions" not in tables:
        raise SceneError("sampling.record_shells: the calibration needs the shells and transitions tables; "
                         "set sampling.record_shells = true")
    h, s, so = cfg["hopper"], cfg["sampling"], cfg.get("solver", {})
    params = {"orifice_width": h["orifice_width"], "dr": s["dr"], "dt_s": record["summary"]["dt_s"],
              "n_shells": s["n_shells"], "f": h["f"], "transient": s["transient"], "duration": h["duration"],
              "dt": so.get("dt", 0.01), "check_every": so.get("check_every", 5)}
    bulk = {k: record["summary"][k] for k in ("rho_bulk", "rho_bulk_sd", "rho_bulk_frames", "rho_bulk_cells")
            if record["summary"].get(k) is not None}  # the pile's rho_max (pipeline.hopper_bulk)
    return {"params": params, "events": tables["events"], "shells": tables["shells"],
            "transitions": tables["transitions"], "flow_rate": record["summary"]["flow_rate"], "diagnostics": bulk}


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
    # the default room (discrete.geometry.default_room): door in the middle of the wall x = room_depth
    # (y from 0 to room_width), passage towards +x
    return (float(c["room_depth"]), 0.5 * float(c["room_width"])), (1.0, 0.0), 0.5 * float(c["door_width"])


def _median_units(units: list):
    """One set of units for several rooms of one scene: the medians of the per-room measurements
    (dt = dr / v0 of the medians), the counts behind them summed."""
    from comparison.calibrate.measure import Units

    dr = float(np.median([u.dr for u in units]))
    v = float(np.median([u.v_free for u in units]))
    method = dict(units[0].method)
    method["replicates"] = f"median over {len(units)} independent rooms of dr, v_free, rho_max; dt = dr / v_free"
    return Units(dr=dr, v_free=v, dt=dr / v, rho_max=float(np.median([u.rho_max for u in units])),
                 n_pairs=int(sum(u.n_pairs for u in units)), n_speeds=int(sum(u.n_speeds for u in units)),
                 n_shell_rows=int(sum(u.n_shell_rows for u in units)), method=method)


def calibrate_crowd_replicates(source: str, records: list, *, center, inward, r0: float, seed: int, members: int,
                               n_bootstrap: int, observation: str = "gap", progress=None, r_near: float = 2.0,
                               exit_window: float = 1.0, law: str = "auto"):
    """Calibrate from several independent rooms of one crowd scene (``records`` = [(positions,
    events)], one per replicate seed): units measured per room and their medians used for all
    (:func:`_median_units`); each room's transitions extracted with them (the room's own shells,
    out to its crowd's extent, as in :func:`comparison.calibrate.pipeline.calibrate_positions`) and
    pooled with a ``run`` column, so one fit sees every room and its cluster bootstrap resamples
    whole rooms (the issue: consecutive intervals share particles, rooms are independent); the
    shell model with the pooled fit drains each room's initial occupancies (``members`` runs per
    room) and :func:`comparison.calibrate.crossval.compare_outflows` compares all rooms' outflow
    series with all model runs. The +-20 % unit refits are skipped (``sensitivity`` empty)."""
    from comparison.calibrate.crossval import binned_p, compare_outflows, outflow_steps, shell_with_fit
    from comparison.calibrate.pipeline import (Calibration, crowd_extent, draining_geometry, measure_crowd_units,
                                               sampling)
    from discrete.extraction import shell_occupancies, shell_transitions

    progress = progress or (lambda f, m: None)
    if len(records) < 2:
        raise ValueError("records: need at least 2 rooms (one room: calibrate_positions)")
    rooms, units = [], []
    for pos, ev in records:
        r_extent = crowd_extent(pos, center=center, inward=inward)
        units.append(measure_crowd_units(pos, center=center, inward=inward, r0=r0, r_extent=r_extent,
                                         r_near=r_near, exit_window=exit_window))
        rooms.append((pos, ev, r_extent))
    u = _median_units(units)
    progress(0.1, f"{source}: units measured in {len(rooms)} rooms")
    trs, starts = [], []
    for i, (pos, ev, r_extent) in enumerate(rooms):
        geo = draining_geometry(center=center, inward=inward, r0=r0, dr=u.dr, r_extent=r_extent)
        times, dt_eff = sampling(pos, u.dt)
        trs.append(shell_transitions(pos, geo, events=ev, dt_sample=u.dt).assign(run=i))
        x0 = shell_occupancies(pos[pos["t"] == times[0]], geo).sort_values("shell")["n"].to_numpy(float)
        starts.append((geo, float(times[0]), dt_eff, x0))
    tr = pd.concat(trs, ignore_index=True)
    from comparison.calibrate.pipeline import LawInDataUnits, fit_laws, law_caveats, law_p_table

    fit, selection, law_fit, markov = fit_laws(tr, dr=u.dr, rho_max=u.rho_max, observation=observation, law=law,
                                               n_bootstrap=n_bootstrap, seed=seed)
    progress(0.5, f"{source}: fitted on {len(rooms)} rooms ({len(tr)} rows; law {law_fit.law})")
    obs_all, model_all, quant, t_obs, t_mod = [], [], [], [], []
    for i, ((pos, ev, _), (geo, t0, dt_eff, x0)) in enumerate(zip(rooms, starts)):
        obs = outflow_steps(ev["t"].to_numpy(), dt=dt_eff, t_start=t0, t_end=float(ev["t"].max()) + dt_eff)
        runs = shell_with_fit(fit, r0_over_dr=r0 / u.dr, n_shells=geo.n_shells, steps=int(4 * obs.size + 50),
                              members=members,
                              seed=int(np.random.SeedSequence(seed, spawn_key=(i,)).generate_state(1)[0]),
                              initial_occupancy=x0,
                              p_table=law_p_table(law_fit, r0_over_dr=r0 / u.dr, n_shells=geo.n_shells))
        t_evac = []
        for run in runs:
            done = np.flatnonzero(run.outflow > 0.5)
            last = int(done[-1]) + 1 if done.size else 0
            model_all.append(run.outflow[:last])
            t_evac.append(last)
        obs_all.append(obs)
        quant.append(float(np.mean(np.asarray(t_evac) <= obs.size)))
        t_obs.append(obs.size)
        t_mod.extend(t_evac)
    comp = compare_outflows(obs_all, model_all, seed=seed)
    ok = all(0.025 <= q <= 0.975 for q in quant)
    comp.table = pd.concat([comp.table, pd.DataFrame([{
        "quantity": "evacuation time (steps)", "discrete": float(np.mean(t_obs)), "model": float(np.median(t_mod)),
        "effect": float(np.mean(quant)), "effect_lo": float(min(quant)), "effect_hi": float(max(quant)),
        "effect_kind": "mean over rooms of the model quantile of the room's observed time; lo/hi = min/max over rooms",
        "verdict": "consistent" if ok else "differs", "p_value": math.nan,
        "n_discrete": len(rooms), "n_model": len(model_all)}])], ignore_index=True)
    progress(0.9, f"{source}: shell model compared")
    caveats = [f"{len(rooms)} independent rooms pooled: one fit, bootstrap over whole rooms; units = medians of "
               "the per-room measurements",
               "the +-20 % unit sensitivity is not computed for --replicates > 1 (run one replicate for it)"]
    if len(rooms) < 10:
        n_distinct = math.comb(2 * len(rooms) - 1, len(rooms))
        caveats.append(f"the cluster bootstrap resamples only {len(rooms)} rooms ({n_distinct} "
                       "distinct resamples): its interval is too narrow; use >= 10 replicates to quote it")
    caveats += law_caveats(selection, law_fit)
    shell = {"r0_over_dr": r0 / u.dr, "n_shells": [s[0].n_shells for s in starts], "f": 1.0,
             "dt": [s[2] for s in starts], "q_in": 0.0, "members": members, "rooms": len(rooms),
             "initial_particles": [int(s[3].sum()) for s in starts], "variant": "particles", "law": law_fit.law}
    return Calibration(source=source, units=u, fit=fit,
                       binned=binned_p(tr, LawInDataUnits(law_fit, dr=u.dr, rho_max=u.rho_max)),
                       selection=selection, law_fit=law_fit, markov=markov, comparison=comp,
                       sensitivity=pd.DataFrame(), shell=shell, caveats=caveats,
                       extra={"replicates": len(rooms), "transitions": int(len(tr)),
                              "transitions_per_room": [int(len(x)) for x in trs],
                              "passages": int(sum(len(r[1]) for r in rooms)),
                              "evacuation_quantiles": quant},
                       transitions=tr)


def laws_table(selection) -> pd.DataFrame:
    """One row per escape law: held-out log-likelihood per row with its interval, AIC, parameters,
    identified (the report's table)."""
    rows = []
    for name, v in selection.laws.items():
        lo, hi = v["heldout_ci"]
        nid = sum(1 for p in v["parameters"].values() if p["identified"])
        rows.append({"law": name, "heldout_loglik_per_row": v["heldout_loglik_per_row"],
                     "heldout_lo": lo, "heldout_hi": hi, "aic": v["aic"], "n_params": v["n_params"],
                     "identified": f"{nid}/{len(v['parameters'])}", "selected": name == selection.law})
    return pd.DataFrame(rows)


def calibration_status(law_fit) -> tuple[bool, str]:
    """Is the law that ran the shell model a calibration? ``(calibrated, sentence)``.

    Not when a parameter is not pinned down (open or over-wide interval, or an MLE on the box's
    bounds: the paper's corners) and not when p sits at its bound 1 in every cell (the data then
    bound p from below and the receiving shell's free fraction, eq. ``min``, explains the moves)."""
    if law_fit is None:
        return False, "**Not a calibration:** no escape law was fitted."
    loose = [k for k, ok in law_fit.identified.items() if not ok]
    if loose:
        corner = f" ({law_fit.corner})" if law_fit.corner else ""
        return False, (f"**Not a calibration:** the {law_fit.law} law's parameters {', '.join(loose)} are not pinned "
                       f"down by these data{corner}; the shell-model comparison below runs with their maximum-likelihood "
                       "values and does not test a calibrated p.")
    vals = np.asarray([float(v) for v in law_fit.parameters.values()], float)
    if law_fit.law == "table" and vals.size and np.all(vals >= 1.0 - 1e-6):
        lows = [lo for lo, _ in (c for c in law_fit.ci.values() if c is not None) if lo is not None]
        bound = f" >= {min(lows):.3g}" if lows else ""
        return False, ("**p sits at its bound 1 in every cell:** the data say only that p" + bound + " (the receiving "
                       "shell's free fraction alone explains the moves); p is bounded, not calibrated.")
    return True, f"Calibrated: every parameter of the {law_fit.law} law is pinned down by the data."


def write_outputs(cal, out: Path) -> list[str]:
    """calibration.json, the tables (CSV), the figures and report.md into ``out``; returns the files."""
    from comparison.pipeline.store import atomic_path, write_json
    from comparison.studies.calibration import _comp_md, _fit_md
    from comparison.pipeline.report import markdown_table
    from figures.calibration import draw_crossval, draw_p_check

    out.mkdir(parents=True, exist_ok=True)
    files = ["calibration.json", "p_check.csv", "crossval.csv", "p_check.png", "avalanches.png", "report.md"]
    calibrated, status = calibration_status(getattr(cal, "law_fit", None))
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
    md = [f"# Calibration: {cal.source}", "", status, "",
          f"Units: dr = {cal.units.dr:.4g}, v0 = {cal.units.v_free:.4g}, dt = {cal.units.dt:.4g}, "
          f"rho_max = {cal.units.rho_max:.4g} ({'; '.join(f'{k}: {v}' for k, v in cal.units.method.items())}). "
          f"Observation model {cal.fit.observation}; over-dispersion chi2/df = {cal.fit.dispersion:.3g}.", "",
          _fit_md(cal), "", "Cross-validation against the shell model with the fitted p:", "", _comp_md(cal), ""]
    if getattr(cal, "selection", None) is not None:
        md += ["Escape laws (held-out log-likelihood per row over folds, docs/calibration.md \"Escape laws\"):", "",
               markdown_table(laws_table(cal.selection)), "",
               f"Law used: {cal.law_fit.law}. {cal.selection.reason}.", ""]
        if cal.markov and cal.markov.get("statistic") is not None:
            m = cal.markov
            md += [f"Markov test ({m['law']} law, lag {m['lag']}): LR {m['statistic']:.3g} on {m['df']} df, "
                   f"p = {m['p_value']:.2g} (over-dispersion-corrected {m['p_value_quasi']:.2g}); odds ratio "
                   f"{m['odds_ratio']:.3g} {m['odds_ratio_ci']}.", ""]
        elif cal.markov:
            md += [f"Markov test: {cal.markov.get('note') or cal.markov.get('error', '')}.", ""]
    if not cal.sensitivity.empty:
        md += ["Sensitivity to the units (+-20 %):", "", markdown_table(cal.sensitivity), ""]
    md += ["Caveats: " + "; ".join(cal.caveats) + ".", "", "![p check](p_check.png) ![avalanches](avalanches.png)", ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(md))
    return files
