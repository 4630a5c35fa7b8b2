"""Peer engines side by side (issue 16): LAMMPS next to pymunk for the grains, JuPedSim next to our
social-force kernel for the crowd, on the same scenes.

Report section "Peer engines". Every simulation goes through the same functions as the main studies
(:func:`comparison.studies.hopper.flow_rate_data` / :func:`~comparison.studies.hopper.clogging_data`
with the scene key ``engine``; the experiments' rooms of :mod:`comparison.studies._evacuation_core`),
so the two engines of a pair get the same geometry, filling or starts, seeds, protocol and tables.

1. Grains (:func:`granular_data`): W(D) over D = 3...10 d from both engines, the Beverloo law
   W = C (D - k)^a fitted to each (free a and a = 3/2), the engines' parameter differences with 95 %
   intervals (normal, from the fits' standard errors), the relative difference of W at every D with
   its interval, <s>(D) at the clogging widths and the lapse tails from both.
2. Crowd (:func:`crowd_data`): N(t), time gaps and the capacity (flow over the first half of the
   passages) on the Wuppertal 2018 room (and AO_300 at full scale) from our SFM (the paper's
   parameters, with and without sliding friction), JuPedSim's SFM (friction off: its wall friction
   has the wrong sign) and its collision-free speed model, against the measured passages
   (``jupedsim-avm``, its anticipation velocity model, is in :data:`CROWD_ENGINES` for a scale that
   asks for it).
3. Throughput (:func:`throughput_data`): particle-steps and simulated time units per wall second of
   each engine on the same scene, in one process.

An engine that is not installed skips its part, with the reason in the report.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from comparison.pipeline.progress import Progress, silent
from comparison.analysis.evacuation import compare_with_experiment, n_of_t
from comparison.analysis.granular import (D_AGREE, W_AGREE, avalanche_table, beverloo_difference, beverloo_fit,
                                          ccdf_table, clogging_width_table, lapse_table, n_for_fill, w_ratio_table)
from comparison.pipeline.report import ReportSection, markdown_table, section_start

__all__ = ["SCALES", "GRANULAR_ENGINES", "CROWD_ENGINES", "engine_available", "granular_data",
           "beverloo_difference", "w_ratio_table", "clogging_width_table", "crowd_data", "throughput_data", "lammps_accuracy_data",
           "reproduce"]

GRANULAR_ENGINES = ("pymunk", "lammps")
#: label -> (engine, effects); "egress" is the paper's SFM, "egress-nf" the same without sliding friction
#: (the physics JuPedSim's SFM can run).
CROWD_ENGINES: dict[str, tuple[str, tuple[str, ...]]] = {
    "egress": ("egress", ("repulsion", "body_force", "friction", "walls")),
    "egress-nf": ("egress", ("repulsion", "body_force", "walls")),
    "jupedsim-sfm": ("jupedsim-sfm", ("repulsion", "body_force", "walls")),
    "jupedsim-cfsm": ("jupedsim-cfsm", ("repulsion", "body_force", "walls")),
    "jupedsim-avm": ("jupedsim-avm", ("repulsion", "body_force", "walls")),
}
SCALES: dict[str, dict[str, Any]] = {
    "quick": dict(
        D_list=[3.0, 5.0, 7.0, 9.0], replicates=1, duration=22.0, transient=6.0,
        flow_keys=dict(width=20.0, fill_height=15.0),
        clog_D=[1.75, 2.0], clog_replicates=1, clog_duration=100.0,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        crowd_rooms=["wuppertal2018_040_c_56_h-"], crowd_engines=["egress", "egress-nf", "jupedsim-sfm",
                                                                  "jupedsim-cfsm"],
        crowd_members=1, n_resamples=199,
        tp_hopper=dict(orifice_width=6.0, width=20.0, fill_height=15.0, duration=4.0),
        tp_crowd=dict(n_pedestrians=60, room_width=8.0, room_depth=8.0, door_width=1.0, duration=8.0),
    ),
    "full": dict(
        D_list=[3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0], replicates=1, duration=90.0, transient=10.0,
        flow_keys=dict(width=25.0, fill_height=30.0),
        clog_D=[1.5, 1.75, 2.0, 2.25], clog_replicates=1, clog_duration=400.0,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        crowd_rooms=["wuppertal2018_040_c_56_h-", "ao_300"],
        crowd_engines=["egress", "egress-nf", "jupedsim-sfm", "jupedsim-cfsm"], crowd_members=1, n_resamples=999,
        tp_hopper=dict(orifice_width=6.0, width=25.0, fill_height=30.0, duration=10.0),
        tp_crowd=dict(n_pedestrians=200, room_width=15.0, room_depth=15.0, door_width=1.0, duration=20.0),
    ),
}


def engine_available(engine: str) -> str:
    """'' if ``engine`` can run here, else the one-line reason (the missing extra)."""
    try:
        if engine == "lammps":
            from discrete.hopper_lammps import lammps_class

            lammps_class()
        elif engine.startswith("jupedsim"):
            from discrete.crowd_jupedsim import jupedsim_module

            jupedsim_module(engine)
    except ImportError as exc:
        return str(exc)
    return ""


# --------------------------------------------------------------------------------------------
# 1. Grains
# --------------------------------------------------------------------------------------------

def granular_data(cfg: dict, *, seed: int, engines: Sequence[str] = GRANULAR_ENGINES, workers: int | None = None,
                  progress: Progress | None = None) -> dict:
    """W(D), Beverloo fits, avalanches and lapse tails of each engine (same seeds: same fillings).

    Returns ``flow`` (rows ``engine``, ``D``, ``W``, ``W_se``, ``runs``, ``exits``, ``wall_s``), ``fits``
    (engine -> (free-a fit, a = 3/2 fit)), ``avalanches`` (``engine``, ``D``, ``n_avalanches``,
    ``mean_size``, ``se_mean``, ``se_log``, ``max_size``), ``lapses`` (``engine``, ``case``, ``alpha``,
    ``ci_lo``, ``ci_hi``, ``verdict``, ...), ``ccdf`` (``engine``, ``D``, ``lapse``, ``ccdf``).
    """
    from comparison.studies import hopper as hs

    progress = progress or silent()
    flows, fits, avs, laps, ccdfs = [], {}, [], [], []
    ne = len(engines)
    for j, eng in enumerate(engines):
        sub = progress.sub(j / ne, (j + 0.6) / ne)
        _, wsum, blocks, _ = hs.flow_rate_data(seed=seed, D_list=cfg["D_list"], replicates=cfg["replicates"],
                                               duration=cfg["duration"], transient=cfg["transient"],
                                               keys=dict(cfg["flow_keys"], engine=eng), workers=workers,
                                               progress=sub)
        bl = [blocks[D] for D in wsum.D]
        ss = np.random.SeedSequence(seed, spawn_key=(21, j))
        fit = beverloo_fit(wsum.D, wsum.W, wsum.W_se, blocks=bl, n_boot=0, seed=ss)
        fit32 = beverloo_fit(wsum.D, wsum.W, wsum.W_se, a_fixed=1.5, blocks=bl, n_boot=0, seed=ss)
        fits[eng] = (fit, fit32)
        flows.append(wsum[["D", "W", "W_se", "runs", "exits", "wall_s"]].assign(engine=eng))
        cases = [dict(orifice_width=float(D)) for D in cfg["clog_D"]]
        out = hs.clogging_data(seed=seed, cases=cases, replicates=cfg["clog_replicates"],
                               duration=cfg["clog_duration"], transient=cfg["transient"],
                               keys=dict(cfg["clog_keys"], engine=eng), workers=workers,
                               progress=progress.sub((j + 0.6) / ne, (j + 1) / ne))
        sizes, lapses = out[0], out[1]
        avs.append(avalanche_table(sizes).assign(engine=eng))
        named = {f"D={D:g}": x for (_mu, D), x in lapses.items()}
        laps.append(lapse_table(named, min_tail=10, seed=seed).assign(engine=eng))
        for (_mu, D), x in lapses.items():
            c = ccdf_table(f"D={D:g}", np.asarray(x, float))
            ccdfs.append(c.assign(engine=eng, D=D))
    flow = pd.concat(flows, ignore_index=True)
    return dict(flow=flow[["engine"] + [c for c in flow.columns if c != "engine"]], fits=fits,
                avalanches=pd.concat(avs, ignore_index=True), lapses=pd.concat(laps, ignore_index=True),
                ccdf=pd.concat(ccdfs, ignore_index=True) if ccdfs else pd.DataFrame())


# --------------------------------------------------------------------------------------------
# 2. Crowd
# --------------------------------------------------------------------------------------------

def _crowd_run(task: dict) -> dict:
    """Worker: one crowd run on the engine in ``task['engine']``, reduced like the evacuation study's."""
    from comparison.columns import PARTICLE, TIME
    from comparison.studies._evacuation_core import _plain, _trajectory_keys

    kw = dict(task)
    engine = kw.pop("engine")
    fps = kw.pop("_sample_fps")
    kw.update(_trajectory_keys(fps))
    t0 = time.perf_counter()
    if engine == "egress":
        from discrete import social_force as sf

        res = sf.run(**kw)
    else:
        from discrete import crowd_jupedsim as cj

        res = cj.run(engine=engine, **kw)
    wall = time.perf_counter() - t0
    tr = pd.DataFrame(res.trajectories)[[PARTICLE, TIME, "x", "y"]].copy()
    return dict(t=res.events[TIME].to_numpy(float), wall_s=wall, diagnostics=_plain(res.diagnostics),
                trajectories=tr)


def crowd_data(cfg: dict, *, seed: int, engines: Sequence[str], workers: int | None = None,
               progress: Progress | None = None) -> dict:
    """Each room x engine: the passages at the data's measurement line against the measured ones.

    Returns ``table`` (rows ``room``, ``engine``, ``members``, ``n_exp``, ``n_sim``, ``J_exp``, ``J_sim``,
    ``J_half_exp`` (measured capacity), ``J_half_sim``, ``capacity_ratio``, ``gap_ratio`` (+ ``_lo``/``_hi``),
    ``nt_max_dev``, ``engine_error``, ``wall_s``) and ``nt`` (``room``, ``engine``, ``t``, ``N``: N(t) of
    the first member and of the measurement, engine 'measured').
    """
    from comparison.studies import _evacuation_core as ec

    progress = progress or silent()
    tasks, meta = [], []
    setups = {name: ec.experiment_setup(name) for name in cfg["crowd_rooms"]}
    for r, (name, setup) in enumerate(setups.items()):
        for e, label in enumerate(engines):
            engine, effects = CROWD_ENGINES[label]
            for m in range(cfg["crowd_members"]):
                # one seed per (room, member): every engine gets the same radii and starts
                kw = ec.experiment_task(setup, seed=ec.task_seed(seed, 31, r, m))
                kw.update(engine=engine, effects=list(effects))
                tasks.append(kw)
                meta.append((name, label, m))
    res = ec.run_tasks(tasks, workers=workers, progress=progress, label="peer crowd runs", runner=_crowd_run)
    rows, nts = [], []
    for name, setup in setups.items():
        grid = np.linspace(0.0, setup.duration, 400)
        nts.append(pd.DataFrame({"room": name, "engine": "measured", "t": grid, "N": n_of_t(setup.exp_times, grid)}))
        for label in engines:
            idx = [i for i, mt in enumerate(meta) if mt[0] == name and mt[1] == label]
            passes = [ec.measured_passages(res[i], setup) for i in idx]
            cmp_ = compare_with_experiment(passes, setup.exp_times, fps=setup.fps, width=setup.width_m, seed=seed,
                                              n_resamples=cfg["n_resamples"])
            errs = sorted({res[i]["diagnostics"].get("engine_error", "") for i in idx} - {""})
            rows.append({"room": name, "engine": label, "members": len(idx), **{k: cmp_[k] for k in (
                "n_exp", "n_sim", "J_exp", "J_sim", "J_half_exp", "J_half_sim", "gap_ratio", "gap_ratio_lo",
                "gap_ratio_hi", "nt_max_dev")}, "capacity_ratio": cmp_["J_half_sim"] / cmp_["J_half_exp"],
                "engine_error": "; ".join(errs)[:120], "wall_s": float(sum(res[i]["wall_s"] for i in idx))})
            nts.append(pd.DataFrame({"room": name, "engine": label, "t": grid, "N": n_of_t(passes[0], grid)}))
    return dict(table=pd.DataFrame(rows), nt=pd.concat(nts, ignore_index=True))


# --------------------------------------------------------------------------------------------
# 3. Throughput
# --------------------------------------------------------------------------------------------

def throughput_data(cfg: dict, *, seed: int, granular: Sequence[str], crowd: Sequence[str]) -> pd.DataFrame:
    """Each engine once on the same scene, in this process: rows ``system``, ``engine``, ``n``,
    ``simulated`` (time units or s), ``steps`` (time steps), ``particle_steps``, ``wall_s``, ``cpu_s``
    (this process's CPU seconds, all its threads), ``particle_steps_per_s`` (per wall s),
    ``simulated_per_wall_s``, ``simulated_per_cpu_s``, ``ratio`` (simulated per CPU s over the first
    engine's of its system)."""
    from discrete import hopper

    rows = []
    h = dict(cfg["tp_hopper"])
    n = n_for_fill(h.pop("width"), h.pop("fill_height"))
    width = cfg["tp_hopper"]["width"]
    for eng in granular:
        t0, c0 = time.perf_counter(), time.process_time()
        r = hopper.run(seed=seed, n_particles=n, width=width, record_shells=False, transient=1.0, engine=eng, **h)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        steps = int(r.diagnostics["steps"])
        rows.append(dict(system="hopper", engine=eng, n=n, simulated=h["duration"], steps=steps,
                         particle_steps=steps * n, wall_s=wall, cpu_s=cpu))
    c = dict(cfg["tp_crowd"])
    for label in crowd:
        engine, effects = CROWD_ENGINES[label]
        kw = dict(c, seed=seed, effects=list(effects), shells=False)
        t0, c0 = time.perf_counter(), time.process_time()
        if engine == "egress":
            from discrete import social_force as sf

            r = sf.run(**kw)
        else:
            from discrete import crowd_jupedsim as cj

            r = cj.run(engine=engine, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        d = r.diagnostics
        rows.append(dict(system="crowd", engine=label, n=c["n_pedestrians"], simulated=float(d["t_end_s"]),
                         steps=int(d["steps"]), particle_steps=int(d["agent_steps"]), wall_s=wall, cpu_s=cpu))
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    df["particle_steps_per_s"] = df.particle_steps / df.wall_s
    df["simulated_per_wall_s"] = df.simulated / df.wall_s
    df["simulated_per_cpu_s"] = df.simulated / df.cpu_s
    # on a shared machine the CPU seconds of this process move far less with the load than the wall time
    first = df.groupby("system")["simulated_per_cpu_s"].transform("first")
    df["ratio"] = df.simulated_per_cpu_s / first
    return df


# --------------------------------------------------------------------------------------------
# 4. LAMMPS accuracy versus cost (docs/peers.md; benchmarks/peers.py --accuracy)
# --------------------------------------------------------------------------------------------

def lammps_accuracy_data(*, seed: int, targets: Sequence[float] = (0.04, 0.02, 0.01, 0.005),
                         flow: dict | None = None, clog: dict | None = None, workers: int | None = None,
                         progress: Progress | None = None) -> pd.DataFrame:
    """W at a flowing width and <s> at a clogging width against the LAMMPS overlap target, with the
    measured largest overlaps, MD steps and wall / CPU seconds; pymunk's default on the same runs
    (same seeds) as the first row. Rows: ``engine``, ``overlap_target``, ``kn``, ``dt_md``, ``W``, ``W_se``,
    ``max_overlap`` (d), ``mean_size``, ``se_mean``, ``n_avalanches``, ``wall_flow_s``, ``wall_clog_s``."""
    from comparison.studies import hopper as hs

    flow = flow or dict(orifice_width=5.0, width=15.0, fill_height=16.0, duration=40.0, transient=10.0, replicates=2)
    clog = clog or dict(orifice_width=1.75, width=10.0, fill_height=12.0, t_clog=2.0, duration=200.0,
                        transient=10.0, replicates=1)
    progress = progress or silent()
    runs = [("pymunk", None)] + [("lammps", float(t)) for t in targets]
    rows = []
    for j, (eng, tgt) in enumerate(runs):
        keys = dict(engine=eng) if tgt is None else dict(engine=eng, overlap_target=tgt)
        fk = {k: v for k, v in flow.items() if k not in ("orifice_width", "duration", "transient", "replicates")}
        fruns, fsum, _, _ = hs.flow_rate_data(seed=seed, D_list=[flow["orifice_width"]], replicates=flow["replicates"],
                                              duration=flow["duration"], transient=flow["transient"],
                                              keys=dict(fk, **keys), workers=workers,
                                              progress=progress.sub(j / len(runs), (j + 0.5) / len(runs)))
        ck = {k: v for k, v in clog.items() if k not in ("orifice_width", "duration", "transient", "replicates")}
        out = hs.clogging_data(seed=seed, cases=[dict(orifice_width=clog["orifice_width"])],
                               replicates=clog["replicates"], duration=clog["duration"], transient=clog["transient"],
                               keys=dict(ck, **keys), workers=workers,
                               progress=progress.sub((j + 0.5) / len(runs), (j + 1) / len(runs)))
        av = avalanche_table(out[0])
        crun = out[2]
        ovl = [c for c in fruns.columns if c == "diag_max_penetration"]
        rows.append(dict(engine=eng, overlap_target=tgt if tgt is not None else math.nan,
                         kn=float(fruns["diag_kn"].iloc[0]) if "diag_kn" in fruns else math.nan,
                         dt_md=float(fruns["diag_dt_md"].iloc[0]) if "diag_dt_md" in fruns else 0.01,
                         W=float(fsum.W.iloc[0]), W_se=float(fsum.W_se.iloc[0]),
                         max_overlap=float(fruns[ovl[0]].max()) if ovl else math.nan,
                         mean_size=float(av.mean_size.iloc[0]) if len(av) else math.nan,
                         se_mean=float(av.se_mean.iloc[0]) if len(av) else math.nan,
                         n_avalanches=int(av.n_avalanches.iloc[0]) if len(av) else 0,
                         wall_flow_s=float(fruns.wall_s.sum()), wall_clog_s=float(crun.wall_s.sum())))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# The report section
# --------------------------------------------------------------------------------------------

def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Write the peer-engine figures and CSV tables; return the report section "Peer engines"."""
    from figures.peers import draw_peer_beverloo, draw_peer_crowd

    cfg, progress, out = section_start(out_dir, scale=scale, scales=SCALES, progress=progress)
    files: list[str] = []
    summary: dict[str, Any] = {"scale": scale}
    md: list[str] = [
        "The same scenes on a second engine per system (issue 16, `docs/peers.md`): LAMMPS (soft-sphere DEM, "
        "`hopper.engine = \"lammps\"`, GPL-2.0, optional extra `egress[peers]`) next to pymunk, and JuPedSim 1.4.2 "
        "(`crowd.engine = \"jupedsim-sfm\" | \"jupedsim-cfsm\" | \"jupedsim-avm\"`) next to our social-force kernel. "
        "Same geometry, filling or starts, seeds, re-injection and unclogging protocol, exit detection and "
        "tables; only the contact mechanics or the pedestrian model differ.\n"]
    skipped = {e: engine_available(e) for e in ("lammps", "jupedsim-sfm")}
    summary["skipped"] = {e: r for e, r in skipped.items() if r}
    t_all = time.perf_counter()

    # 1. grains
    if skipped["lammps"]:
        md.append(f"**Grains: skipped** — {skipped['lammps']}.\n")
    else:
        t0 = time.perf_counter()
        g = granular_data(cfg, seed=seed, workers=workers, progress=progress.sub(0.0, 0.5))
        diff = beverloo_difference(g["fits"])
        wr = w_ratio_table(g["flow"])
        for name, df in (("peers_flow.csv", g["flow"]), ("peers_beverloo_diff.csv", diff), ("peers_w_ratio.csv", wr),
                         ("peers_avalanches.csv", g["avalanches"]), ("peers_lapses.csv", g["lapses"])):
            df.to_csv(out / name, index=False)
            files.append(name)
        draw_peer_beverloo(g["flow"], {e: f[0] for e, f in g["fits"].items()}, g["avalanches"], g["ccdf"],
                           out / "peers_hopper.png")
        files.append("peers_hopper.png")
        dstar = clogging_width_table(g["avalanches"], seed=seed)
        dstar.to_csv(out / "peers_clogging_width.csv", index=False)
        files.append("peers_clogging_width.csv")
        big = wr[wr.D >= D_AGREE]
        worst = float(big.rel_diff.abs().max()) if len(big) else math.nan
        agree = bool(len(big) and big.within_5pct.all())
        # a miss counts only where the whole 95 % interval lies outside the 5 % band
        missed = big[(big.rel_lo > W_AGREE) | (big.rel_hi < -W_AGREE)]
        verdict = ("met" if agree else f"NOT met at D = {', '.join(f'{d:g}' for d in missed.D)}" if len(missed)
                   else "not decided at this scale (the 95 % intervals cross the 5 % band)")
        fk = cfg["flow_keys"]
        md.append(
            f"### Grains: pymunk and LAMMPS\n\nFlat silo, width {fk['width']:g} d, nominal fill height "
            f"{fk['fill_height']:g} d, the hopper study's default effects (polydispersity 0.1, restitution 0.5, "
            f"re-injection, unclogging), frictionless; {cfg['replicates']} run(s) per D of {cfg['duration']:g} time "
            f"units, the first {cfg['transient']:g} discarded; LAMMPS at its default overlap target 0.02 d "
            f"(k_n = 1.99e4, dt = 5e-4, 25 steps per contact). Same seeds, so both engines start from the same "
            f"filling.\n\n" + markdown_table(wr, ".4g") +
            f"\nGoal (|W_LAMMPS / W_pymunk - 1| <= 5 % at every D >= 4): "
            f"{verdict}; largest |difference| at D >= 4: {worst:.1%}.\n\n"
            "Beverloo fits W = C (D - k)^a of each engine and the difference LAMMPS - pymunk (95 % interval from "
            "the fits' standard errors):\n\n" + markdown_table(diff, ".4g") +
            "\nAvalanche sizes (exits between lapses > t_clog) at the clogging widths:\n\n"
            + markdown_table(g["avalanches"][["engine", "D", "n_avalanches", "mean_size", "se_mean", "max_size"]],
                             ".4g") +
            "\nln<s> = b + c D^2 fitted to each engine, and the width D* where <s> = 10 (95 % interval):\n\n"
            + markdown_table(dstar, ".4g") +
            "\nTime-lapse tails (power-law exponent alpha of the lapses between exits; alpha <= 2: clogged):\n\n"
            + markdown_table(g["lapses"][["engine", "case", "n", "n_tail", "alpha", "ci_lo", "ci_hi", "verdict"]],
                             ".3g") + "\n![peer hopper](peers_hopper.png)\n")
        summary["granular"] = {
            "W": {e: {f"{d:g}": float(w) for d, w in zip(g["flow"][g["flow"].engine == e].D,
                                                        g["flow"][g["flow"].engine == e].W)}
                  for e in GRANULAR_ENGINES},
            "rel_diff_max_D_ge_4": worst, "goal_met": agree, "goal_verdict": verdict,
            "fits": {e: {"C": f[0].C, "k": f[0].k, "a": f[0].a, "C_32": f[1].C, "k_32": f[1].k}
                     for e, f in g["fits"].items()},
            "mean_size": {e: {f"{d:g}": float(s) for d, s in zip(gg.D, gg.mean_size)}
                          for e, gg in g["avalanches"].groupby("engine")},
            "D_star": {r.engine: r.D_star for r in dstar.itertuples()},
            "wall_s": time.perf_counter() - t0}

    # 2. crowd
    if skipped["jupedsim-sfm"]:
        md.append(f"**Crowd: skipped** — {skipped['jupedsim-sfm']}.\n")
        crowd_engines = ["egress"]
    else:
        crowd_engines = cfg["crowd_engines"]
        t0 = time.perf_counter()
        c = crowd_data(cfg, seed=seed, engines=crowd_engines, workers=workers, progress=progress.sub(0.5, 0.9))
        c["table"].to_csv(out / "peers_crowd.csv", index=False)
        c["nt"].to_csv(out / "peers_crowd_nt.csv", index=False)
        files += ["peers_crowd.csv", "peers_crowd_nt.csv"]
        draw_peer_crowd(c["nt"], c["table"], out / "peers_crowd.png")
        files.append("peers_crowd.png")
        tab = c["table"]
        md.append(
            "### Crowd: our social force and JuPedSim\n\nThe experiments' rooms as in the evacuation section (each "
            "person enters where and when the recording first sees them, body diameters 0.30-0.40 m, v0 = 1.34 m/s, "
            f"{cfg['crowd_members']} member(s) per engine, the same radii and starts for every engine). `egress` = "
            "our SFM with the paper's parameters; `egress-nf` the same without sliding friction; `jupedsim-sfm` "
            "JuPedSim's SFM with the same parameters and friction off (its wall friction has the wrong sign, "
            "notes/pedestrians.md 2.1); `jupedsim-cfsm` / `-avm` its velocity models at their defaults. "
            "Capacity = flow over the first half of the passages (J_half); engine_error = JuPedSim stopped the run.\n\n"
            + markdown_table(tab[["room", "engine", "n_exp", "n_sim", "J_exp", "J_sim", "J_half_exp", "J_half_sim",
                                  "capacity_ratio", "gap_ratio", "nt_max_dev", "engine_error"]], ".3g")
            + "\n![peer crowd](peers_crowd.png)\n")
        summary["crowd"] = {f"{r.room}/{r.engine}": {"J_half_sim": r.J_half_sim, "J_half_exp": r.J_half_exp,
                                                     "J_sim": r.J_sim, "capacity_ratio": r.capacity_ratio,
                                                     "gap_ratio": r.gap_ratio}
                            for r in tab.itertuples()}
        for room, gg in tab.groupby("room"):
            caps = gg.set_index("engine").J_half_sim
            summary["crowd"][f"{room}/engine_spread"] = float(caps.max() - caps.min())
        summary["crowd_wall_s"] = time.perf_counter() - t0

    # 3. throughput
    progress.sub(0.9, 1.0)(0.0, "peer throughput")
    gran = [e for e in GRANULAR_ENGINES if not (e == "lammps" and skipped["lammps"])]
    tp = throughput_data(cfg, seed=seed, granular=gran, crowd=[e for e in crowd_engines if e != "egress-nf"])
    tp.to_csv(out / "peers_throughput.csv", index=False)
    files.append("peers_throughput.csv")
    md.append("### Throughput on the same scene (one process, this machine)\n\nHopper: flat silo "
              f"D = {cfg['tp_hopper']['orifice_width']:g}, width {cfg['tp_hopper']['width']:g}; crowd: default room "
              f"{cfg['tp_crowd']['room_width']:g} m, {cfg['tp_crowd']['n_pedestrians']} people, 1 m door. ratio = "
              "simulated time per CPU second over the first engine's (the CPU seconds of this process move far "
              "less with a shared machine's load than the wall time; read the ratios).\n\n"
              + markdown_table(tp[["system", "engine", "n", "steps", "particle_steps_per_s", "simulated_per_wall_s",
                                   "simulated_per_cpu_s", "ratio"]], ".3g"))
    summary["throughput"] = {f"{r.system}/{r.engine}": {"particle_steps_per_s": r.particle_steps_per_s,
                                                        "simulated_per_wall_s": r.simulated_per_wall_s,
                                                        "ratio": r.ratio} for r in tp.itertuples()}
    summary["wall_s"] = time.perf_counter() - t_all
    progress(1.0, "peers done")
    return ReportSection(title="Peer engines (LAMMPS, JuPedSim)", markdown="\n".join(md), key="peers",
                         summary=summary, files=files)
