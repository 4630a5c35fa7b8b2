"""``egress replay FILE``: the fitted crowd replays any recorded bottleneck flow (issue 27).

::

    egress replay FILE --exit-line X1,Y1,X2,Y2 --out DIR [--walkable-area WKT|FILE] [--fps F]
                  [--unit m|cm|mm] [--format F] [--seed S] [--set SECTION.KEY=V ...]
                  [--engine egress|jupedsim-sfm|jupedsim-cfsm]

FILE is a trajectory file in any format of :mod:`comparison.records.loaders`. The room is the
walkable area (``--walkable-area``: WKT text or a file; default the file's own geometry), the
people enter where and when the record first shows them and walk to and past the exit line
(:mod:`comparison.records.replay_any`: the rules, what is refused); the crowd is the one the
shipped replay scenes run (:data:`BASE_SCENE`: the parameters fitted to the three shipped rooms),
or a JuPedSim model at its own defaults (``--engine``). Writes, as one set: ``run.json`` (the
configuration, the record's description, the seed, the ``replay_*`` summary of the shipped
replays: simulated and measured capacity, N(t) distance, counts, and the contact diagnostics),
``events.parquet`` (the simulated passages of the exit line: particle = the record's person id,
frame and t = frame / fps on the record's own clock), ``measured_events.parquet`` (the record's
passages, the same columns) and ``replay.png`` (N(t) and the time gaps). Bad input is one line,
exit status 2, before any work; an unresolved run (a wall crossing) exit status 3; nothing is
written in either case.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comparison.commands import options

__all__ = ["BASE_SCENE", "PEER_EFFECTS", "ENGINES", "HELP", "OPEN_MARGIN", "ReplayResult", "add_subparser",
           "run_command", "replay_config", "replay_file", "replay_record", "removal_distance", "write_replay"]

#: the commands this module registers, with their one-line help
HELP = {"replay": "replay any recorded bottleneck flow with the fitted crowd (simulated vs measured N(t))"}

#: the crowd of ``--engine egress``: the shipped replay scenes' (all three hold the joint fit)
BASE_SCENE = "wuppertal_040"
#: effects of the JuPedSim models at their own defaults (the capacity study's peer references)
PEER_EFFECTS = ("repulsion", "body_force", "walls")
#: desired speed (m/s) of the JuPedSim models: Weidmann's mean free walking speed
PEER_DESIRED_SPEED = 1.34
ENGINES = ("egress", "jupedsim-sfm", "jupedsim-cfsm")
#: keys a replay decides itself: refused in --set (with the crowd's own list of the keys a replay
#: scene replaces, comparison.models.social_force.REPLAY_REPLACES, where it has one)
_OWN_KEYS = {"crowd.replay": "the record is FILE", "crowd.engine": "use --engine",
             "crowd.n_pedestrians": "its people come from the record",
             "crowd.wall_clearance": "its starts are the recorded positions",
             "crowd.duration": "it runs the record's length plus 20 s",
             "output.sample_dt": "it samples the crowd at the record's frame rate",
             **{k: "its room comes from the walkable area and the exit line" for k in (
                 "crowd.door_width", "crowd.room_width", "crowd.room_depth", "crowd.corridor_length",
                 "geometry.geometry_xml", "geometry.walls", "geometry.door", "geometry.outward")}}

_EPILOG = """writes (into --out, as one set):
  run.json                 configuration, record, seed, summary: replay_capacity_sim / _exp, replay_cap_err,
                           replay_nt_mad / _rel (mean |N_sim(t) - N_exp(t)|), replay_n_sim / _exp, the counts
                           (replay_people, _left_out, ...), the contact diagnostics (max_overlap_pair_m, ...)
  events.parquet           the simulated passages: particle (the record's id), frame, t = frame / fps
  measured_events.parquet  the record's passages of the same line, same columns
  replay.png               N(t) measured and simulated, and the time gaps between passages

examples:
  egress replay traj.txt --exit-line=0.4,0,-0.4,0 --walkable-area room.wkt --out rep
  egress replay run.sqlite --exit-line 2,0,2,1 --out rep --seed 7     # JuPedSim's walkable area
  egress replay postvis.traj --fps 10 --exit-line 3.5,3,4.5,3 --out rep --engine jupedsim-cfsm
  egress replay traj.txt --exit-line=-1,0,1,0 --walkable-area "POLYGON ((-3 -6, 3 -6, 3 0.5, -3 0.5, -3 -6))" --out rep"""


def add_subparser(sub) -> None:
    """Register ``egress replay`` (called by comparison.commands.main)."""
    from comparison.records.loaders import FORMATS, UNITS

    r = sub.add_parser("replay", help=HELP["replay"], formatter_class=options.HelpFormatter,
                       description="Replay a recorded bottleneck flow with the crowd model: everybody enters where "
                                   "and when the record first shows them, in the room of the walkable area, and "
                                   "walks to and past the exit line; the simulated passages of the line are "
                                   "compared with the record's (capacity, mean |dN(t)|). The crowd is the shipped "
                                   "replay scenes' (fitted to the three shipped rooms only), or a JuPedSim model at "
                                   "its defaults. Everything is checked before the simulation starts; the files are "
                                   "written as one set.",
                       epilog=_EPILOG)
    r.add_argument("file", help="trajectory file (PeTrack/PedPy text, CSV, JuPedSim SQLite, HDF5, Vadere, "
                                "Pathfinder CSV/JSON, crowd:it, Viswalk)")
    r.add_argument("--exit-line", required=True, metavar="X1,Y1,X2,Y2",
                   help="the exit (measurement) line in the file's length unit (write --exit-line=-1,0,1,0 when X1 "
                        "is negative)")
    r.add_argument("--walkable-area", default=None, metavar="WKT|FILE",
                   help="the room: WKT text, or a WKT file, JuPedSim/JPSreport geometry XML, JuPedSim SQLite, "
                        "Vadere scenario or crowd:it floor (default: the file's own geometry)")
    r.add_argument("--fps", type=float, default=None, help="frame rate, when the file has none (frames per s)")
    r.add_argument("--unit", choices=tuple(UNITS), default=None, help="length unit of the file, when it does not say")
    r.add_argument("--format", choices=FORMATS, default="auto", dest="traj_format",
                   help="file format (default auto: by content)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--seed", type=options.seed_arg, default=None,
                   help="root seed (default: the replay scenes', 2018); the same seed gives the same passages")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a crowd value, e.g. crowd.desired_speed=1.2 or forces.tau=0.5 (TOML syntax; "
                        "'egress describe social_force' lists them); repeatable")
    r.add_argument("--engine", choices=ENGINES, default="egress",
                   help="egress (the fitted crowd, default) or a JuPedSim model at its own defaults (optional "
                        "extra egress[peers])")
    r.add_argument("--quiet", action="store_true", help="no progress output")


def replay_config(engine: str = "egress", overrides=()) -> dict:
    """The validated ``social_force`` configuration of a replay: the crowd of :data:`BASE_SCENE`
    (``egress``) or a JuPedSim model at its defaults, with ``overrides``; keys the replay decides
    itself (the room, the people, the duration, ``crowd.replay``, ``crowd.engine``) are refused."""
    from comparison import models
    from comparison.models import social_force as sf_model
    from comparison.pipeline.scene import SceneError, apply_overrides, load_toml, validate
    from comparison.runs.runner import resolve_scene

    refused = dict(getattr(sf_model, "REPLAY_REPLACES", {}))
    refused.update(_OWN_KEYS)
    for text in overrides:
        key = str(text).split("=", 1)[0].strip()
        if key in refused:
            raise SceneError(f"--set {key}: egress replay does not take it ({refused[key]}); allowed: leave it out")
    if engine == "egress":
        raw = load_toml(resolve_scene(BASE_SCENE))
    else:
        raw = {"model": "social_force", "seed": load_toml(resolve_scene(BASE_SCENE)).get("seed"),
               "effects": list(PEER_EFFECTS),
               "crowd": {"replay": BASE_SCENE, "engine": engine, "desired_speed": PEER_DESIRED_SPEED},
               "output": {"shells": False}}
    raw["name"] = "replay"
    raw["description"] = ("Replay of a recorded bottleneck flow: " +
                          ("the crowd of the shipped replay scenes" if engine == "egress" else
                           f"{engine} at its defaults"))
    raw = apply_overrides(raw, overrides)
    return validate(raw, models.schemas())


def _walkable_area(value: str | None, rec):
    """The room's walkable area: ``--walkable-area`` (a file, else WKT text) in the file's unit,
    or the file's own; refused if there is none."""
    from comparison.records.loaders import read_walkable_area, walkable_area_from_wkt

    s = rec.units.scale
    if value is None:
        if rec.geometry.walkable_area is None:
            raise ValueError(f"--walkable-area: required: {rec.provenance['file']} ({rec.provenance['format']}) "
                             "carries no geometry; give the room as WKT text or a WKT file, JuPedSim/JPSreport "
                             "geometry XML, JuPedSim SQLite, Vadere scenario or crowd:it floor")
        return rec.geometry.walkable_area, rec.provenance.get("walkable_area") or "the file's own"
    if os.path.exists(value):
        return read_walkable_area(value, scale=s), str(value)
    return walkable_area_from_wkt(value, scale=s), "WKT given"


def _load(path, exit_line, *, fmt: str = "auto", fps=None, unit=None):
    """The record of a trajectory file (:func:`comparison.records.record.from_file`: every check);
    ``exit_line`` is (x1, y1, x2, y2) in the file's length unit."""
    from comparison.records.record import from_file

    x1, y1, x2, y2 = (float(v) for v in exit_line)
    if (x1, y1) == (x2, y2):
        raise ValueError(f"--exit-line {x1:g},{y1:g},{x2:g},{y2:g}: the two end points must differ")
    return from_file(path, ((x1, y1), (x2, y2)), fmt=fmt, fps=fps, unit=unit)


def removal_distance(config: dict, fps: float | None) -> float:
    """How far past the exit line (m) a replayed person is removed: the model's default, or more
    when the record's frames are far apart (a person crossing the line must still be there at the
    next frame, or the passage is not seen: 2 v0 / fps + 0.3 m)."""
    base = float(config["numerics"]["removal_distance"])
    if not fps:
        return base
    return max(base, 2.0 * float(config["crowd"]["desired_speed"]) / float(fps) + 0.3)


#: the way out is opened this far (m) beyond the removal distance (a body past it)
OPEN_MARGIN = 0.5


def replay_record(rec, walkable_area=None, *, depth: float | None = None):
    """Everything a replay of a loaded trajectory record needs, checked before any simulation:
    ``(record, room, inputs, setup)`` (:mod:`comparison.records.replay_any`); ``walkable_area``
    is ``--walkable-area`` (None: the file's own); ``depth``: how far behind the exit line walls
    across the way out are opened (default :data:`comparison.records.replay_any.OPEN_DEPTH`)."""
    from comparison.records.replay import ExperimentSetup
    from comparison.records.replay_any import OPEN_DEPTH, replay_inputs, room_from_area

    area, area_source = _walkable_area(walkable_area, rec)
    rec = rec.with_geometry(walkable_area=area, method=dict(rec.geometry.method, walkable_area=area_source))
    room = room_from_area(area, rec.geometry.exit_line, rec.geometry.inward, source=area_source,
                          depth=OPEN_DEPTH if depth is None else depth)
    inputs = replay_inputs(rec, room, name=f"replay:{Path(rec.provenance['file']).name}")
    fields = dict(inputs.setup)
    if "exp_passers" in ExperimentSetup.__dataclass_fields__:  # the crowd's n_missing (issue 27 item 1)
        fields["exp_passers"] = inputs.passers
    return rec, room, inputs, ExperimentSetup(**fields)


def _record_config(config: dict, rec, room, path) -> dict:
    """The configuration that ran, with the record it replayed (file, sha256, format, clock, exit
    line in the file's unit, direction of passage, walkable area as WKT, the room's rule)."""
    import shapely

    from comparison.pipeline.store import sha256_file

    out = dict(config)
    out["crowd"] = dict(config["crowd"], replay="")
    (x1, y1), (x2, y2) = rec.geometry.exit_line
    s = rec.units.scale
    out["record"] = {"file": str(Path(path).resolve()), "sha256": sha256_file(path),
                     "format": rec.provenance["format"], "fps": rec.units.fps, "unit": rec.units.file_unit,
                     "exit_line": [v / s for v in (x1, y1, x2, y2)],
                     "exit_opening": [v / s for v in (*room.door[0], *room.door[1])],
                     "direction_of_passage": list(rec.geometry.inward),
                     "walkable_area": shapely.to_wkt(room.area, rounding_precision=-1),
                     "walkable_area_from": rec.geometry.method.get("walkable_area", ""), "room": room.method}
    return out


@dataclass(frozen=True)
class ReplayResult:
    """One replay: the configuration that ran (with the record's description, ``config["record"]``),
    the seed, the summary (``replay_*``, the contact diagnostics), the tables on the record's
    clock (``events``, ``measured_events``, ``trajectories`` if asked for), the inputs
    (:class:`comparison.records.replay_any.ReplayInputs`), the Record and the Room, the wall time."""

    config: dict
    seed: int
    summary: dict
    tables: dict
    inputs: Any
    record: Any
    room: Any
    wall_time_s: float


def replay_file(path, exit_line, *, walkable_area=None, fmt: str = "auto", fps=None, unit=None,
                engine: str = "egress", overrides=(), seed: int | None = None, config: dict | None = None,
                progress=None) -> ReplayResult:
    """Replay a trajectory file with the crowd (module docstring): ``exit_line`` (x1, y1, x2, y2)
    in the file's length unit, ``walkable_area`` a file or WKT text (None: the file's own),
    ``engine``, ``overrides`` (``SECTION.KEY=VALUE``) or a validated ``config``
    (:func:`replay_config`), ``seed`` (None: the replay scenes'). Every check runs before the
    simulation; an unresolved run raises :class:`comparison.pipeline.scene.UnresolvedRunError`."""
    import resource
    import time

    from comparison.models import social_force as sf_model
    from comparison.pipeline.progress import Progress
    from comparison.runs.runner import check_resolved, resolve_seed

    config = replay_config(engine, overrides) if config is None else config
    engine = config["crowd"]["engine"]
    seed = resolve_seed(seed, config)
    rec = _load(path, exit_line, fmt=fmt, fps=fps, unit=unit)
    given = {str(t).split("=", 1)[0].strip() for t in overrides}
    if "numerics.removal_distance" not in given:
        config["numerics"]["removal_distance"] = removal_distance(config, rec.units.fps)
    rec, room, inputs, setup = replay_record(rec, walkable_area, depth=config["numerics"]["removal_distance"]
                                             + OPEN_MARGIN)
    if engine != "egress":
        from comparison.studies.peers import engine_available

        missing = engine_available(engine)
        if missing:
            raise ValueError(f"--engine {engine}: {missing}")
    progress = progress or Progress("replay", enabled=False)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t_wall = time.perf_counter()
    progress(0.0, f"{len(setup.ids)} people, {setup.duration:.0f} s")
    result = sf_model.run(config, seed=seed, progress=progress, setup=setup)
    check_resolved(config, result.summary)
    progress(1.0, "done")
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    summary = _summary(result.summary, inputs, rec)
    summary["simulation_cpu_s"] = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    stored = _record_config(config, rec, room, path)
    return ReplayResult(config=stored, seed=seed, summary=summary, tables=_tables(result.tables, inputs, rec),
                        inputs=inputs, record=rec, room=room, wall_time_s=time.perf_counter() - t_wall)


def run_command(args) -> int:
    """``egress replay``: check everything, run the crowd, write the set."""
    import json

    from comparison.calibrate.own_data import parse_exit_line

    line = parse_exit_line(args.exit_line)
    config = replay_config(args.engine, args.overrides)
    out = options.check_out_dir(args.out, command="replay")
    with options.progress_for(args, "replay") as progress:
        res = replay_file(args.file, line, walkable_area=args.walkable_area, fmt=args.traj_format, fps=args.fps,
                          unit=args.unit, overrides=args.overrides, seed=args.seed, config=config,
                          progress=progress)
    write_replay(out, res, title=f"{Path(args.file).name}: {args.engine}, seed {res.seed}")
    s = res.summary
    shown = {k: s[k] for k in s if k.startswith("replay_") or k in (
        "max_overlap_pair_m", "max_force_N", "max_contact_load_N", "time_above_1kN_s", "simulation_cpu_s")}
    print(json.dumps({"out": str(out), "seed": res.seed, "people": len(res.inputs.setup["ids"]),
                      "notes": list(res.inputs.notes), "summary": shown}, indent=2, default=_json_default))
    return 0


def _json_default(v):
    return float(v) if isinstance(v, (int, float)) else str(v)


def _summary(model_summary: dict, inputs, rec) -> dict:
    """The model's summary (``replay_*``, diagnostics) with the replay's counts and notes."""
    s = dict(model_summary)
    s["replay"] = f"trajectories:{Path(rec.provenance['file']).name}"
    s.update({f"replay_{k}": int(v) for k, v in inputs.counts.items()})
    s["replay_notes"] = list(inputs.notes)
    s["replay_t0_s"] = inputs.t0
    return s


def _tables(model_tables: dict, inputs, rec) -> dict:
    """events (simulated passages) and measured_events on the record's clock and ids; the
    trajectories too when they were asked for (``--set output.trajectories=true``)."""
    import numpy as np
    import pandas as pd

    from comparison.columns import PARTICLE, RUN, TIME
    from comparison.records.replay_any import to_record_clock

    ev = model_tables["events"]
    sim = to_record_clock(ev[[PARTICLE, TIME]], inputs)
    sim.insert(0, RUN, np.zeros(len(sim), np.int64))
    mine = rec.events[rec.events[PARTICLE].isin(inputs.setup["ids"])]
    measured = pd.DataFrame({RUN: np.zeros(len(mine), np.int64), PARTICLE: mine[PARTICLE].to_numpy(np.int64),
                             "frame": mine["frame"].to_numpy(np.int64),
                             TIME: mine["frame"].to_numpy(np.int64) / inputs.setup["fps"]})
    tables = {"events": sim.reset_index(drop=True), "measured_events": measured}
    if "trajectories" in model_tables:
        tables["trajectories"] = to_record_clock(model_tables["trajectories"], inputs)
    return tables


def write_replay(out: Path, res: ReplayResult, *, title: str = "") -> None:
    """run.json, the tables and replay.png into ``out`` as one set (store.staged_set)."""
    from comparison.pipeline.store import staged_set, write_run
    from figures.replay import draw_replay

    with staged_set(out, command="replay") as stage:
        write_run(stage, config=res.config, seed=res.seed, summary=res.summary, tables=res.tables,
                  wall_time_s=res.wall_time_s)
        draw_replay(res.tables["events"]["t"], res.tables["measured_events"]["t"], stage / "replay.png", title=title)
