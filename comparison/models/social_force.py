"""Scene adapter of the social-force evacuation model (:mod:`discrete.social_force`,
Helbing, Farkas & Vicsek, Nature 407, 487, 2000).

Sections: ``[crowd]`` (people, door, room, speed, duration), ``[forces]`` (the paper's
parameters), ``[numerics]`` (time-step control, cut-off), ``[geometry]`` (optional walls / a
JuPedSim geometry XML instead of the default room), ``[output]`` (shells, trajectories). Keys are
the keyword names of :func:`discrete.social_force.run`.

Effects: ``repulsion``, ``body_force``, ``friction``, ``walls``, ``fluctuations``; an effect that
is off runs a different compiled kernel.

Tables: ``events`` (run, particle, t: exit-line crossings, s), ``shells`` (t, shell, r, n, area:
m, m^2), ``transitions`` (:data:`comparison.columns.TRANSITION_COLUMNS`, densities in 1/m^2),
``trajectories`` (particle, frame, t, x, y) with ``output.trajectories = true``.
"""
from __future__ import annotations

import math

import numpy as np

from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import Field, RunResult, Schema
from comparison.records.replay_names import REPLAYS

__all__ = ["SCHEMA", "run", "estimate_output_bytes"]


def _f(name, **kw):
    from discrete.social_force_params import DEFAULTS

    default, lo, hi, lo_open, doc = DEFAULTS[name]
    return Field(float, default, lo=lo, hi=hi, lo_open=lo_open, doc=doc, **kw)


_CROWD = {
    "n_pedestrians": Field(int, 200, lo=1, hi=200_000, doc="people, random non-overlapping starts in the room"),
    "door_width": Field(float, 1.0, lo=0.0, lo_open=True, hi=100.0, doc="door width (m), default room"),
    "desired_speed": Field(float, 1.0, lo=0.0, hi=20.0, doc="desired speed v0 (m/s)"),
    "duration": Field(float, 300.0, lo=0.0, lo_open=True, hi=1e5, doc="simulated time limit (s); ends earlier when the room is empty"),
    "room_width": _f("room_width"),
    "room_depth": _f("room_depth"),
    "corridor_length": _f("corridor_length"),
    "diameter_min": _f("diameter_min"),
    "diameter_max": _f("diameter_max"),
    "wall_clearance": _f("wall_clearance"),
    "bodies": Field(str, "uniform", choices=("uniform", "shoulders"),
                    doc="body sizes: 'uniform' diameters in [diameter_min, diameter_max] (the paper's 0.5-0.7 m), "
                        "'shoulders' the published adult shoulder breadths (discrete.social_force.SHOULDER_BREADTH)"),
    "replay": Field(str, "", choices=("",) + tuple(REPLAYS),
                    doc="replay a shipped experiment: its walls, measurement line, entry times and positions, "
                        "published shoulder breadths (events = passages of the data's line; the keys a replay "
                        "replaces are refused)"),
    "engine": Field(str, "egress", choices=("egress", "jupedsim-sfm", "jupedsim-cfsm", "jupedsim-avm"),
                    doc="'egress' (our kernel) or a JuPedSim model (optional extra egress[peers]; issue 16)"),
}
_FORCES = {name: _f(name) for name in ("mass", "tau", "A", "B", "A_wall", "B_wall", "k", "kappa", "noise", "cutoff",
                                        "lambda_aniso", "dt_ellipse", "depth_ratio", "turn_force", "turn_tau")}
_NUMERICS = {name: _f(name) for name in ("dt_max", "dt_safety", "max_displacement", "dt_fixed",
                                        "removal_distance", "door_lookahead", "route_spacing", "route_clearance")}
_GEOMETRY = {
    "geometry_xml": Field(str, "", doc="JuPedSim/JPSreport geometry XML whose walls replace the default room ('' = default room)"),
    "walls": Field(list, [], doc="extra wall segments as a flat list x1, y1, x2, y2, ... (m); replaces the default room"),
    "door": Field(list, [], doc="exit line x1, y1, x2, y2 (m); required with walls/geometry_xml"),
    "outward": Field(list, [], doc="direction of passage (2 numbers); default: away from the room"),
}
_OUTPUT = {
    "shells": Field(bool, True, doc="record shell occupancies and transitions"),
    "shell_dr": _f("shell_dr"),
    "shell_dt": _f("shell_dt"),
    "n_shells": Field(int, None, lo=1, hi=1000, doc="shells besides the exit half-disc (default: up to the far end of the room)"),
    "trajectories": Field(bool, False, doc="write the trajectories table"),
    "sample_dt": _f("sample_dt"),
}


#: Keys a replay scene replaces by the recording's (people, room, bodies, duration, sampling): given
#: with ``crowd.replay`` they are refused (issue 27), not silently overridden.
REPLAY_REPLACES = {
    "crowd.n_pedestrians": "its people and their entry times and places come from the recording",
    "crowd.door_width": "its walls and exit line come from the recording's room",
    "crowd.room_width": "its walls come from the recording's room",
    "crowd.room_depth": "its walls come from the recording's room",
    "crowd.corridor_length": "its walls come from the recording's room",
    "crowd.diameter_min": "its bodies are the published shoulder breadths",
    "crowd.diameter_max": "its bodies are the published shoulder breadths",
    "crowd.bodies": "its bodies are the published shoulder breadths",
    "crowd.wall_clearance": "its starts are the recorded positions (random starts only)",
    "crowd.duration": "it runs the recording's length plus 20 s",
    "geometry.geometry_xml": "its walls come from the recording's room",
    "geometry.walls": "its walls come from the recording's room",
    "geometry.door": "its exit line comes from the recording's room",
    "geometry.outward": "its direction of passage comes from the recording's room",
    "output.sample_dt": "its trajectories are sampled at the recording's frame rate",
}


def _check(cfg: dict, given: frozenset[str] = frozenset()) -> list[str]:
    out = []
    c, g = cfg["crowd"], cfg["geometry"]
    if c["replay"]:
        for key in sorted(given):
            if key in REPLAY_REPLACES:
                out.append(f"{key}: a replay scene (crowd.replay = '{c['replay']}') does not take it: "
                           f"{REPLAY_REPLACES[key]}; allowed: leave it out")
        if out:
            return out
    if c["bodies"] != "uniform" and c["engine"] != "egress" and not c["replay"]:
        out.append(f"crowd.bodies: '{c['bodies']}' is drawn by crowd.engine = 'egress' only; allowed: 'uniform' "
                   f"with crowd.engine = '{c['engine']}'")
    if c["diameter_min"] > c["diameter_max"]:
        out.append(f"crowd.diameter_min ({c['diameter_min']}) > crowd.diameter_max ({c['diameter_max']}); allowed: min <= max")
    if c["door_width"] < c["diameter_min"] and not (g["walls"] or g["geometry_xml"]):
        out.append(f"crowd.door_width: {c['door_width']} m is narrower than every body (crowd.diameter_min = "
                   f"{c['diameter_min']} m); allowed: >= crowd.diameter_min")
    if c["door_width"] >= c["room_width"]:
        out.append(f"crowd.door_width: {c['door_width']} must be smaller than crowd.room_width ({c['room_width']})")
    if len(g["walls"]) % 4:
        out.append(f"geometry.walls: {len(g['walls'])} numbers; allowed: a multiple of 4 (x1, y1, x2, y2 per segment)")
    if g["door"] and len(g["door"]) != 4:
        out.append("geometry.door: allowed: 4 numbers x1, y1, x2, y2")
    if (g["walls"] or g["geometry_xml"]) and not g["door"]:
        out.append("geometry.door: required with geometry.walls or geometry.geometry_xml")
    if g["door"] and not (g["walls"] or g["geometry_xml"]):
        out.append("geometry.door: applies only with geometry.walls or geometry.geometry_xml")
    if g["outward"] and len(g["outward"]) != 2:
        out.append("geometry.outward: allowed: 2 numbers")
    if cfg["forces"]["cutoff"] < c["diameter_max"]:
        out.append(f"forces.cutoff: {cfg['forces']['cutoff']} m is shorter than crowd.diameter_max; allowed: >= diameter_max")
    if c["engine"] != "egress":  # a JuPedSim model: refuse what it cannot honour (discrete/crowd_jupedsim.py)
        from discrete.crowd_jupedsim import UnsupportedKey, check_supported

        try:
            check_supported(c["engine"], cfg["effects"], {k.split(".")[1]: cfg[k.split(".")[0]][k.split(".")[1]]
                                                           for k in given if k.split(".")[0] in ("forces", "numerics")})
        except UnsupportedKey as exc:
            out.append(str(exc))
    o = cfg["output"]
    if "output.sample_dt" in given and not o["trajectories"]:
        out.append("output.sample_dt: applies only with output.trajectories = true")
    if estimate_output_bytes(cfg) > 4e9:
        out.append(f"output: the tables would take about {estimate_output_bytes(cfg) / 1e9:.1f} GB; "
                   "allowed: at most 4 GB (raise output.sample_dt / output.shell_dt or shorten crowd.duration)")
    return out


SCHEMA = Schema(
    model="social_force",
    sections={"crowd": _CROWD, "forces": _FORCES, "numerics": _NUMERICS, "geometry": _GEOMETRY, "output": _OUTPUT},
    effects={
        "repulsion": "psychological repulsion A exp((r_ij - d_ij)/B) between people (and from walls with 'walls')",
        "body_force": "body force k g(r_ij - d_ij) at contact",
        "friction": "sliding friction kappa g(r_ij - d_ij) Dv^t at contact (walls: -kappa g (v.t) t)",
        "walls": "every wall force (off: walls are not felt)",
        "fluctuations": "white-noise force of strength forces.noise (N s^1/2)",
        "anisotropy": "the repulsion of j on i weighted by lambda + (1 - lambda)(1 + cos phi)/2, phi between i's "
                      "desired direction and j (Helbing & Molnar 1995; forces.lambda_aniso)",
        "elliptical": "the repulsion on the semi-minor axis of an ellipse stretched along the relative velocity "
                      "times forces.dt_ellipse (elliptical specification II, Johansson, Helbing & Shukla 2007)",
        "geodesic": "the desired direction along the shortest path to the exit line round walls and jambs "
                    "(-grad of a fast-marching distance field, discrete/routing.py; off: aim at the exit line)",
        "turning": "bodies that turn: ellipses (shoulder breadth across, forces.depth_ratio times it along the "
                   "facing) whose torso turns up to sideways when squeezed from both sides (forces.turn_force, "
                   "forces.turn_tau)",
    },
    default_effects=("repulsion", "body_force", "friction", "walls"),
    # A and B also set the walls' repulsion when A_wall/B_wall are not given, so they are not tied to one effect
    effect_keys={"forces.k": "body_force",
                 "forces.kappa": "friction", "forces.A_wall": "walls", "forces.B_wall": "walls",
                 "forces.noise": "fluctuations", "forces.lambda_aniso": "anisotropy",
                 "forces.dt_ellipse": "elliptical", "numerics.route_spacing": "geodesic",
                 "numerics.route_clearance": "geodesic", "forces.depth_ratio": "turning",
                 "forces.turn_force": "turning", "forces.turn_tau": "turning"},
    check=_check,
    doc="Social-force evacuation (Helbing, Farkas & Vicsek, Nature 407, 487, 2000), SI units (m, s, kg).",
)


def estimate_output_bytes(config: dict) -> int:
    """Upper bound on the bytes of the tables of a run (8 bytes a value)."""
    c, o = config["crowd"], config["output"]
    n, T = int(c["n_pedestrians"]), float(c["duration"])
    total = n * 3 * 8  # events
    if o["shells"]:
        sdt = o["shell_dt"] or (o["shell_dr"] / c["desired_speed"] if c["desired_speed"] > 0 else 1.0)
        n_sh = (o["n_shells"] or int(math.hypot(c["room_width"], c["room_depth"]) / o["shell_dr"]) + 2) + 1
        total += int((T / sdt + 2) * n_sh * (5 + 10) * 8)
    if o["trajectories"]:
        total += int(n * (T / o["sample_dt"] + 1) * 5 * 8)
    return int(total)


def run_kwargs(config: dict, seed: int) -> dict:
    """Keyword arguments of :func:`discrete.social_force.run` for a validated configuration."""
    c, f, nu, g, o = (config[s] for s in ("crowd", "forces", "numerics", "geometry", "output"))
    kw = {k: v for k, v in c.items() if k not in ("engine", "replay")}  # scene choices, not model keywords
    if c["engine"] != "egress":
        kw.pop("bodies")  # uniform (checked): the JuPedSim adapter draws them from diameter_min/max
    kw.update(f)
    kw.update(nu)
    kw.update(o)
    kw["seed"] = seed
    kw["effects"] = list(config["effects"])
    if g["walls"] or g["geometry_xml"]:
        kw["walls"] = np.asarray(g["walls"], float).reshape(-1, 4) if g["walls"] else None
        kw["geometry_xml"] = g["geometry_xml"] or None
        kw["door"] = np.asarray(g["door"], float).reshape(2, 2)
        kw["outward"] = tuple(g["outward"]) if g["outward"] else None
        kw["door_width"] = None
        for key in ("room_width", "room_depth", "corridor_length"):
            kw.pop(key)
    return kw


def run(config: dict, *, seed: int, progress: Progress, setup=None) -> RunResult:
    """Run a validated ``social_force`` scene; summary numbers and the tables. ``setup``: a replay
    of any record (:class:`comparison.records.replay.ExperimentSetup`, ``egress replay``) instead
    of the scene's ``crowd.replay`` experiment."""
    from discrete import social_force as sf

    kw = run_kwargs(config, seed)
    replay = config["crowd"]["replay"] if setup is None else setup.name
    setup = _replay(kw, replay, seed, setup=setup) if replay else None
    engine = config["crowd"]["engine"]
    progress(0.0, "social force" if engine == "egress" else engine)
    if engine == "egress":
        res = sf.run(progress=progress, **kw)
    else:
        from discrete import crowd_jupedsim

        res = crowd_jupedsim.run(engine=engine, progress=progress, **kw)
    if setup is not None:
        res = _replay_passages(res, setup, keep_trajectories=config["output"]["trajectories"])
    t = res.exit_times
    n = res.params["n_pedestrians"]
    tables = {"events": res.events}
    if res.shells is not None:
        tables["shells"] = res.shells
        tables["transitions"] = res.transitions
    if res.trajectories is not None:
        tables["trajectories"] = res.trajectories
    summary = {
        "n_pedestrians": n,
        "n_evacuated": int(t.size),
        "evacuation_time_s": float(t[-1]) if t.size == n else float("nan"),
        "first_exit_s": float(t[0]) if t.size else float("nan"),
        "flow_per_s": float((t.size - 1) / (t[-1] - t[0])) if t.size >= 2 and t[-1] > t[0] else float("nan"),
        "door_width_m": res.params["door_width"],
    }
    summary.update({k: v for k, v in res.diagnostics.items() if isinstance(v, (int, float))})
    summary.update(people_counts(summary))
    summary["engine"] = engine
    if setup is not None:
        from comparison.records.replay import record_metrics

        summary["replay"] = replay
        summary.update({f"replay_{k}": v for k, v in record_metrics(
            t, setup.exp_times, n_people=int(setup.ids.size), sim_ids=res.events["particle"].to_numpy(),
            exp_ids=getattr(setup, "exp_passers", None)).items()})
    if engine != "egress":
        summary["jupedsim_version"] = res.diagnostics["jupedsim_version"]
        summary["engine_error"] = res.diagnostics["engine_error"]
    return RunResult(summary=summary, tables=tables)


#: the run summary's head counts at the end of the run, under names that say what they count (the
#: model's diagnostics call the first three n_present, n_waiting, n_removed); docs/social_force.md
PEOPLE_COUNTS = {
    "n_evacuated": "passed the exit line (their escape events)",
    "n_in_room_at_end": "still inside, not through the door when the run ended",
    "n_not_entered_at_end": "never entered: entry time after the end, or held back for space",
    "n_removed_past_exit": "evacuated and taken out of the simulation once well past the exit line",
    "n_walking_past_exit_at_end": "evacuated but still walking away past the line when the run ended",
}


def people_counts(summary: dict) -> dict:
    """The head counts of :data:`PEOPLE_COUNTS` from the diagnostics' n_present / n_waiting / n_removed
    (those names are removed from the summary): n_evacuated + n_in_room_at_end + n_not_entered_at_end
    = n_pedestrians, and n_removed_past_exit + n_walking_past_exit_at_end = n_evacuated."""
    out = {}
    if "n_present" in summary:
        out["n_in_room_at_end"] = int(summary.pop("n_present"))
    if "n_waiting" in summary:
        out["n_not_entered_at_end"] = int(summary.pop("n_waiting"))
    if "n_removed" in summary:
        out["n_removed_past_exit"] = int(summary.pop("n_removed"))
        out["n_walking_past_exit_at_end"] = int(summary["n_evacuated"]) - out["n_removed_past_exit"]
    return out


def unresolved(config: dict, summary: dict) -> list[str]:
    """Diagnostics of a run the step control did not resolve: steps that would have crossed a wall
    (undone by the guard, so the run's dynamics near walls are not the model's)."""
    n = int(summary.get("wall_crossings") or 0)
    if n > 0:
        return [f"wall_crossings = {n} steps would have carried a person through a wall (allowed: 0; max speed "
                f"{summary.get('max_speed_mps', float('nan')):.3g} m/s): lower numerics.dt_safety, numerics.dt_max "
                f"or numerics.max_displacement (or remove numerics.dt_fixed)"]
    return []


def _replay(kw: dict, name: str, seed: int, setup=None):
    """Turn the keywords of a replay scene into a replay of experiment ``name``: its walls, exit
    line, entry times and positions (the people present at the start moved apart), the published
    shoulder breadths (:func:`comparison.records.replay.crowd_task`), the recording's length plus
    20 s, trajectories at the data's frame rate (the passages are measured on the data's line).
    The keys it replaces are refused by the scene check (:data:`REPLAY_REPLACES`). Returns the setup."""
    from comparison.records import replay as rp

    setup = rp.experiment_setup(REPLAYS[name]) if setup is None else setup
    task = rp.crowd_task(setup, seed=seed)
    for key in ("room_width", "room_depth", "corridor_length", "diameter_min", "diameter_max", "geometry_xml",
                "bodies", "wall_clearance"):
        kw.pop(key, None)
    fps = task.pop("_sample_fps")
    kw.update(n_pedestrians=None, door_width=None, starts=task["starts"], walls=task["walls"], door=task["door"],
              outward=task["outward"], radii=task["radii"], duration=setup.duration, trajectories=True,
              sample_dt=1.0 / fps)
    return setup


def _replay_passages(res, setup, *, keep_trajectories: bool):
    """The events of a replay: passages of the data's measurement line (:func:`comparison.records.replay.passages`)."""
    import dataclasses

    import pandas as pd

    from comparison.columns import ESCAPE_EVENT_COLUMNS, PARTICLE, RUN, TIME
    from comparison.records.replay import passages

    cr = passages(res.trajectories, setup)
    ev = pd.DataFrame({RUN: np.zeros(len(cr), np.int64), PARTICLE: cr[PARTICLE].to_numpy(np.int64),
                       TIME: cr[TIME].to_numpy(float)}, columns=list(ESCAPE_EVENT_COLUMNS))
    return dataclasses.replace(res, events=ev, exit_times=ev[TIME].to_numpy(float),
                               trajectories=res.trajectories if keep_trajectories else None)
