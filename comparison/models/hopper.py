"""Scene adapter of the pymunk granular hopper (:mod:`discrete.hopper`, issue 8).

Units d = g = 1, time sqrt(d/g) (docs/hopper.md). The scene keys of all four sections are the keyword
names of :func:`discrete.hopper.run`, so ``egress run scenes/hopper.toml --set hopper.orifice_width=4``
works. Sections: ``[hopper]`` geometry, filling, materials and feeding; ``[solver]`` pymunk settings
and the loop; ``[sampling]`` shells and the measuring window; ``[clogging]`` the stop rule and the
unclogging protocol. Effects: ``friction``, ``restitution``, ``polydispersity``, ``reinjection``,
``unclogging`` (an effect that is off is not computed: see docs/hopper.md).

Tables: ``events`` (run, particle, t), ``clogs`` (start, duration, attempts, method, removed),
``shells`` (t, shell, r, n, area) and ``transitions`` (columns of
:data:`comparison.columns.TRANSITION_COLUMNS`) when ``sampling.record_shells`` is true.
"""
from __future__ import annotations

import math

from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import Field, RunResult, Schema
from discrete import hopper_params as hp  # the keys and checks only: pymunk loads when a run starts

__all__ = ["SCHEMA", "run", "estimate_output_bytes"]


def _f(key: str, default=None, *, kind=None) -> Field:
    k, lo, hi, lo_open, doc = hp.RANGES[key]
    d = hp.DEFAULTS.get(key) if default is None else default
    return Field(kind or k, d, lo=lo, hi=hi, lo_open=lo_open, doc=doc)


def _lf(key: str) -> Field:
    k, lo, hi, lo_open, doc = hp.LAMMPS_RANGES[key]
    return Field(k, hp.LAMMPS_DEFAULTS[key], lo=lo, hi=hi, lo_open=lo_open, doc=doc)


# keys one engine cannot honour (refused when a scene sets them for the other engine)
_ENGINE_ONLY = {"solver.iterations": "pymunk", "solver.collision_slop": "pymunk", "solver.spatial_index": "pymunk",
                "solver.overlap_target": "lammps", "solver.steps_per_contact": "lammps"}

_SECTIONS = {
    "hopper": {
        "orifice_width": _f("orifice_width", 6.0),
        "duration": _f("duration", 100.0),
        "n_particles": _f("n_particles"),
        "width": _f("width"),
        "f": _f("f"),
        "height": _f("height"),
        "polydispersity": _f("polydispersity"),
        "restitution": _f("restitution"),
        "friction": _f("friction"),
        "feed": Field(str, hp.DEFAULTS["feed"], choices=hp.FEEDS,
                      doc="'reinject': an exited disk goes straight back in; 'rate': fed at q_in"),
        "q_in": _f("q_in"),
        "inject_rows": _f("inject_rows"),
        "inject_speed": _f("inject_speed"),
        "exit_depth": _f("exit_depth"),
        "vibration_amplitude": _f("vibration_amplitude"),
        "vibration_frequency": _f("vibration_frequency"),
        "engine": Field(str, "pymunk", choices=("pymunk", "lammps"),
                        doc="'pymunk' (hard disks) or 'lammps' (soft-sphere DEM, optional extra egress[peers]; issue 16)"),
    },
    "solver": {
        "dt": _f("dt"),
        "iterations": _f("iterations"),
        "collision_slop": _f("collision_slop"),
        "spatial_index": Field(str, hp.DEFAULTS["spatial_index"], choices=hp.SPATIAL_INDEXES,
                               doc="pymunk broad phase: AABB tree or spatial hash"),
        "check_every": _f("check_every"),
        "chunk_steps": _f("chunk_steps"),
        # LAMMPS engine only (discrete/hopper_lammps.py)
        "overlap_target": _lf("overlap_target"),
        "steps_per_contact": _lf("steps_per_contact"),
    },
    "sampling": {
        "dt_s": _f("dt_s"),
        "transient": _f("transient"),
        "dr": _f("dr"),
        "n_shells": _f("n_shells"),
        "record_shells": Field(bool, True, doc="write the shells and transitions tables"),
    },
    "clogging": {
        "t_clog": _f("t_clog"),
        "kick_speed": _f("kick_speed"),
        "kick_growth": _f("kick_growth"),
        "kick_interval": _f("kick_interval"),
        "max_kicks": _f("max_kicks"),
        "kick_reach": _f("kick_reach"),
    },
}

# keys that only mean something with an effect on (a scene that writes one with the effect off is refused)
_EFFECT_KEYS = {
    "hopper.friction": "friction", "hopper.restitution": "restitution",
    "hopper.polydispersity": "polydispersity", "hopper.feed": "reinjection", "hopper.q_in": "reinjection",
    "clogging.kick_speed": "unclogging", "clogging.kick_growth": "unclogging",
    "clogging.kick_interval": "unclogging", "clogging.max_kicks": "unclogging",
    "hopper.vibration_amplitude": "vibration", "hopper.vibration_frequency": "vibration",
}


def _keys(cfg: dict) -> dict:
    out = {}
    for sec in _SECTIONS:
        out.update(cfg[sec])
    engine = out.get("engine", "pymunk")
    for key, eng in _ENGINE_ONLY.items():
        if eng != engine:
            out.pop(key.split(".")[1], None)
    return out


def _check(cfg: dict, given: frozenset[str] = frozenset()) -> list[str]:
    out = []
    engine = cfg["hopper"].get("engine", "pymunk")
    for key, eng in _ENGINE_ONLY.items():
        sec, name = key.split(".", 1)
        # a key at its default means nothing to the other engine (a scene written for pymunk lists its
        # solver defaults); a changed value would be silently ignored, so it is refused
        if key in given and eng != engine and cfg[sec][name] != _SECTIONS[sec][name].default:
            out.append(f"{key}: applies only with hopper.engine = '{eng}'; hopper.engine = '{engine}' cannot honour it "
                       f"(leave it at its default {_SECTIONS[sec][name].default!r})")
    if "hopper.q_in" in given and cfg["hopper"]["feed"] != "rate":
        out.append("hopper.q_in: applies only with hopper.feed = 'rate'")
    if cfg["sampling"]["transient"] >= cfg["hopper"]["duration"]:
        out.append(f"sampling.transient: {cfg['sampling']['transient']:g} is not shorter than hopper.duration "
                   f"({cfg['hopper']['duration']:g}), so nothing would be measured; allowed: transient < duration")
    keys = _keys(cfg)
    D, dur = keys.pop("orifice_width"), keys.pop("duration")
    try:
        hp.validate_params(D, dur, 0, cfg["effects"], keys)
    except hp.HopperError as exc:
        sec = next((s for s, fl in _SECTIONS.items() if str(exc).split(":")[0] in fl), "hopper")
        out.append(f"{sec}.{exc}")
    return out


SCHEMA = Schema(
    model="hopper",
    sections=_SECTIONS,
    effects={
        "friction": "Coulomb friction mu between disks and with the walls; off = frictionless (mu = 0)",
        "restitution": "pair restitution e; off = e = 0 (perfectly inelastic)",
        "polydispersity": "radii uniform in [0.5 (1 - delta), 0.5 (1 + delta)]; off = monodisperse 0.5",
        "reinjection": "exited disks are re-injected above the pile (stationary run); off = the silo drains",
        "unclogging": "a clog is broken by escalating kicks, then arch removal; off = clogs stay until they break",
        "vibration": "the container moves as a kinematic body, y(t) = A sin(2 pi f t); Gamma = A (2 pi f)^2 / g "
                     "in the summary; off = static walls",
    },
    default_effects=hp.DEFAULT_EFFECTS,
    effect_keys=_EFFECT_KEYS,
    check=_check,
    doc="pymunk 2D silo/hopper of disks (issue 8), units d = g = 1, time sqrt(d/g).",
)


def estimate_output_bytes(config: dict) -> int:
    """Upper estimate of the tables' size in bytes (uncompressed), for a guard before the run."""
    h, s = config["hopper"], config["sampling"]
    D, dur = h["orifice_width"], h["duration"]
    # 2D Beverloo W = C (D - k)^1.5 (notes: C = 1.23, k = 0.83), doubled as a margin
    W = 2.0 * 1.3 * max(D - 0.5, 0.5) ** 1.5
    n_events = W * dur
    rows = 0.0
    if s["record_shells"]:
        n_samples = max(0.0, dur - s["transient"]) / s["dt_s"] + 1
        rows = n_samples * (s["n_shells"] + 1)
    n_clogs = dur / config["clogging"]["t_clog"]
    return int(n_events * 3 * 8 + rows * (5 + 10) * 8 + n_clogs * 5 * 8 + 4096)


def run(config: dict, *, seed: int, progress: Progress) -> RunResult:
    """Run a validated ``hopper`` scene: summary numbers and the events/clogs/shells/transitions tables."""
    keys = _keys(config)
    from discrete import hopper

    res = hopper.run(seed=seed, effects=config["effects"], progress=progress, **keys)
    d = res.diagnostics
    tables = {"events": res.events, "clogs": res.clogs}
    if config["sampling"]["record_shells"]:
        tables["shells"] = res.shells
        tables["transitions"] = res.transitions
    summary = {k: d[k] for k in ("flow_rate", "n_exits", "n_clogs", "n_avalanches", "mean_avalanche",
                                 "stopped_fraction", "max_penetration", "max_speed", "n_outside", "balance",
                                 "n_injected", "n_removed", "n_present", "n_reservoir", "steps")}
    summary = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()}
    summary["height"] = res.params["height"]
    summary["dt_s"] = res.params["dt_s"]
    summary["engine"] = d.get("engine", "pymunk")
    for k in ("pymunk_version", "lammps_version", "kn", "dt_md", "vibration_gamma", "vibration_amplitude",
              "vibration_frequency", "n_spontaneous"):
        if k in d:
            summary[k] = d[k]
    for k in ("rho_bulk", "rho_bulk_sd", "rho_bulk_frames", "rho_bulk_cells"):  # the pile's rho_max (issue 14)
        if k in d:
            summary[k] = None if isinstance(d[k], float) and math.isnan(d[k]) else d[k]
    return RunResult(summary=summary, tables=tables)


#: Largest contact penetration (in d) a stored run may have; the accuracy table's limit (docs/hopper.md).
MAX_PENETRATION = 0.1


def unresolved(config: dict, summary: dict) -> list[str]:
    """Diagnostics of a run that the solver did not resolve (see :func:`comparison.runs.runner.check_resolved`)."""
    # what to change depends on the engine: pymunk resolves contacts by iteration, LAMMPS by stiffness
    fix = ("lower solver.overlap_target" if config.get("hopper", {}).get("engine") == "lammps"
           else "lower solver.dt or raise solver.iterations")
    out = []
    if summary.get("n_outside"):
        out.append(f"n_outside = {summary['n_outside']} disk read-outs outside the walls (allowed: 0; "
                   f"max_speed {summary.get('max_speed', float('nan')):.3g}): {fix}")
    pen = summary.get("max_penetration")
    if pen is not None and pen > MAX_PENETRATION:
        out.append(f"max_penetration = {pen:.3g} d (allowed: <= {MAX_PENETRATION:g} d): {fix}")
    return out
