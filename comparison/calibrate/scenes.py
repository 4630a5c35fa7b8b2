"""Calibration of a discrete scene: its runs through the sweep machinery (resumable, any
scheduler), each stored run made a Record (:mod:`comparison.records.record`), then the fit and
the shell-model comparison (:mod:`comparison.calibrate.pipeline`). ``egress calibrate SCENE``.

Default run lengths: those of the scene. ``docs/calibration.md`` ("accuracy versus cost") gives
the interval widths per simulated time; the hopper's 95 % interval of beta narrows as T^-0.5, so
a 60-time-unit run pins beta to ~3 % and longer runs buy sqrt(T).
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["MODELS", "PILOT_DURATION", "DT_FACTORS", "calibrate_scene", "undo_on_refusal", "calibrate_crowd_replicates"]

#: the discrete models a scene may name
MODELS = ("hopper", "social_force")


def calibrate_scene(scene: str, out: Path, **kw):
    """Run a hopper / social_force scene's replicates via the sweep machinery and calibrate
    (:func:`_calibrate_scene`). A record refused after its runs (the model's step beyond the sampling
    interval, no passage in the window, an exit speed that cannot be measured: a ``ValueError``
    naming it) leaves ``out`` as it was before the call (:func:`undo_on_refusal`): the runs of a
    refused configuration would be refused again, so they are not kept."""
    with undo_on_refusal(Path(out)):
        return _calibrate_scene(scene, Path(out), **kw)


@contextlib.contextmanager
def undo_on_refusal(out: Path):
    """On a ``ValueError`` (``SceneError`` included) raised inside, remove what was written under
    ``out`` since entry: ``out`` itself when it did not exist, else every new file and directory,
    and the files that were there are put back as they were (a sweep's ``sweep.parquet`` index is
    rewritten by every sweep). Other exceptions (Ctrl-C) keep the finished runs for a resume."""
    existed = out.exists()
    before_dirs: set[Path] = set()
    saved: dict[Path, tuple[int, bytes | None]] = {}
    if existed:
        for p in out.rglob("*"):
            if p.is_dir() and not p.is_symlink():
                before_dirs.add(p)
            elif p.is_file():
                # a sweep's index is rewritten by every sweep and is kept to be put back; a stored run
                # (runs/<key>/) is written once per content key and never rewritten, so it is not read
                saved[p] = (p.stat().st_mtime_ns, p.read_bytes() if p.name == "sweep.parquet" else None)
    try:
        yield
    except ValueError:
        with contextlib.suppress(OSError):
            if not existed:
                shutil.rmtree(out, ignore_errors=True)
            else:
                for p in sorted(out.rglob("*"), key=lambda q: len(q.parts), reverse=True):
                    if p.is_dir() and not p.is_symlink():
                        if p not in before_dirs:
                            shutil.rmtree(p, ignore_errors=True)
                    elif p not in saved:
                        p.unlink(missing_ok=True)
                    elif p.stat().st_mtime_ns != saved[p][0] and saved[p][1] is not None:
                        p.write_bytes(saved[p][1])
        raise


def _calibrate_scene(scene: str, out: Path, *, replicates: int, workers: int, scheduler, seed: int, overrides,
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
        from comparison.calibrate.pipeline import calibrate_crowd_record
        from comparison.records.record import from_crowd_run

        rooms = [from_crowd_run(c, t, summary=r.get("summary")) for c, r, t in recs]
        if len(rooms) == 1:
            cal = calibrate_crowd_record(rooms[0], seed=seed, members=members, n_bootstrap=n_bootstrap,
                                         progress=progress, law=law, observation=observation)
        else:
            cal = calibrate_crowd_replicates(rooms, seed=seed, members=members, n_bootstrap=n_bootstrap,
                                             progress=progress, law=law, observation=observation)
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


def calibrate_crowd_replicates(records: list, *, seed: int, members: int, n_bootstrap: int, observation: str = "gap",
                               progress=None, r_near: float = 2.0, exit_window: float = 1.0, law: str = "auto"):
    """Calibrate from several independent rooms of one crowd scene (``records`` = their
    :class:`comparison.records.record.Record`, one per replicate seed, one exit): units measured
    per room and their medians used for all (:func:`_median_units`); each room's transitions
    extracted with them (the room's own shells, out to its crowd's extent, as in
    :func:`comparison.calibrate.pipeline.calibrate_positions`) and pooled with a ``run`` column,
    so one fit sees every room and its cluster bootstrap resamples whole rooms (the issue:
    consecutive intervals share particles, rooms are independent); the shell model with the
    pooled fit drains each room's initial occupancies (``members`` runs per room) and
    :func:`comparison.calibrate.crossval.compare_outflows` compares all rooms' outflow series with
    all model runs. The +-20 % unit refits are skipped (``sensitivity`` empty)."""
    from comparison.calibrate.crossval import binned_p, compare_outflows, outflow_steps, shell_with_fit
    from comparison.calibrate.pipeline import Calibration, measure_crowd_units, sampling
    from discrete.extraction import shell_occupancies, shell_transitions

    progress = progress or (lambda f, m: None)
    if len(records) < 2:
        raise ValueError("records: need at least 2 rooms (one room: calibrate_crowd_record)")
    source, geo0 = records[0].source, records[0].geometry
    center, inward, r0 = geo0.center, geo0.inward, geo0.r0
    rooms, units = [], []
    for rec in records:
        pos, ev, r_extent = rec.positions, rec.events, rec.extent()
        units.append(measure_crowd_units(pos, center=center, inward=inward, r0=r0, r_extent=r_extent,
                                         r_near=r_near, exit_window=exit_window))
        rooms.append((pos, ev, r_extent))
    u = _median_units(units)
    progress(0.1, f"{source}: units measured in {len(rooms)} rooms")
    trs, starts = [], []
    for i, (pos, ev, r_extent) in enumerate(rooms):
        geo = geo0.shells(u.dr, r_extent=r_extent, use_domain=False)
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
