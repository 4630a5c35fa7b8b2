"""The hopper's parameters without its physics (issue 28: ``egress describe`` and scene validation
start without importing pymunk, pandas or the compiled kernels): the effects, the keys with their
defaults and ranges, :class:`HopperError` and :func:`validate_params`. :mod:`discrete.hopper`
re-exports every name; see its docstring for the model."""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = ["EFFECTS", "DEFAULT_EFFECTS", "DEFAULTS", "RANGES", "CLOG_COLUMNS", "FEEDS", "SPATIAL_INDEXES",
           "HopperError", "validate_params", "fill_capacity", "PEER_ENGINES", "LAMMPS_DEFAULTS", "LAMMPS_RANGES"]

EFFECTS = ("friction", "restitution", "polydispersity", "reinjection", "unclogging", "vibration")
DEFAULT_EFFECTS = ("polydispersity", "restitution", "reinjection", "unclogging")
CLOG_COLUMNS = ("start", "duration", "attempts", "method", "removed")
FEEDS = ("reinject", "rate")
SPATIAL_INDEXES = ("tree", "hash")

R_MEAN = 0.5
WALL_RADIUS = 0.05
SLOT_PITCH = 1.15        # injection slot spacing (> max diameter 1.1 at delta <= 0.1... checked)
FREE_GAP = 0.02          # extra clearance of a free injection slot
ROW_DY = 1.0             # initial lattice: row spacing and x pitch (offset rows)
DURATION_MAX = 1e6
GRAVITY = 1.0            # g = 1 (units d = g = 1)
STEPS_PER_PERIOD_MIN = 20  # a vibration period must span at least this many steps
# default vibration: f = 1, Gamma = A (2 pi f)^2 / g = 2 (A = 0.051 d). A rigid-contact pile rides a
# container below Gamma = 1 without relative motion, so a silo arrests and restarts by itself only
# above it; at Gamma = 2 a D = 2 d silo (N = 128, width 10) had 13 spontaneous restarts of stops
# > 2 time units in 400 and was stopped 11 % of the time (Gamma = 1.5: stopped 89 %, a last arrest
# still open). A must also exceed the collision slop (0.01 d): at f = 2, Gamma = 1.25 (A = 0.008)
# a D = 2 silo stayed stopped for 148 time units. docs/hopper.md, "Vibration".
VIB_FREQUENCY = 1.0
VIB_AMPLITUDE = 2.0 / (2.0 * math.pi * VIB_FREQUENCY) ** 2
N_MAX = 20000

# Keyword -> default. None = derived (documented per key in RANGES' docs).
DEFAULTS: dict[str, Any] = {
    # geometry / filling
    "n_particles": 1200, "width": 40.0, "f": 1.0, "height": None,
    # materials (used only with their effect on)
    "polydispersity": 0.1, "restitution": 0.5, "friction": 0.5,
    # solver
    "dt": 0.01, "iterations": 10, "collision_slop": 0.01, "spatial_index": "tree",
    # loop / sampling
    "check_every": 5, "chunk_steps": 250, "dt_s": 0.25, "transient": 10.0, "dr": 1.0,
    "n_shells": 20, "record_shells": True, "exit_depth": 1.5,
    # feeding
    "feed": "reinject", "q_in": 10.0, "inject_rows": 8, "inject_speed": 3.0,
    # clogging
    "t_clog": 5.0, "kick_speed": 1.0, "kick_growth": 2.0, "kick_interval": 1.0, "max_kicks": 4,
    "kick_reach": 2.0,
    # vibration (effect "vibration"): container y(t) = A sin(2 pi f t)
    "vibration_amplitude": VIB_AMPLITUDE, "vibration_frequency": VIB_FREQUENCY,
}

# key -> (kind, lo, hi, lo_open, doc); choices for strings in _CHOICES.
RANGES: dict[str, tuple] = {
    "orifice_width": (float, 1.0, 100.0, True, "orifice width D = 2 r0 (d); > one largest disk is not required"),
    "duration": (float, 0.0, DURATION_MAX, True, "simulated time (sqrt(d/g))"),
    "n_particles": (int, 1, N_MAX, False, "disks N"),
    "width": (float, 2.0, 500.0, False, "container width L (d), > D + 1"),
    "f": (float, 0.2, 1.0, False, "opening factor: the flow sector spans f 180 deg (1 = flat silo)"),
    "height": (float, 2.0, 2000.0, False, "wall height (d); default: initial fill + injection rows + 2"),
    "polydispersity": (float, 0.0, 0.1, False, "relative half-width delta of the radius distribution"),
    "restitution": (float, 0.0, 1.0, False, "pair restitution e (each shape sqrt(e))"),
    "friction": (float, 0.0, 2.0, False, "pair friction mu (each shape sqrt(mu))"),
    "dt": (float, 0.0, 0.02, True, "time step (sqrt(d/g))"),
    "iterations": (int, 1, 100, False, "pymunk solver iterations"),
    "collision_slop": (float, 0.0, 0.1, False, "allowed overlap before correction (d)"),
    "check_every": (int, 1, 50, False, "steps between read-outs (exit detection, invariants)"),
    "chunk_steps": (int, 1, 100_000, False, "steps between progress calls"),
    "dt_s": (float, 0.0, 100.0, True, "shell sampling interval (rounded to whole read-outs)"),
    "transient": (float, 0.0, DURATION_MAX, False, "time before shells are recorded and W is measured"),
    "dr": (float, 0.1, 10.0, False, "shell thickness (d)"),
    "n_shells": (int, 1, 500, False, "shells besides the exit half-disc"),
    "exit_depth": (float, 0.6, 20.0, False, "a disk below y = -exit_depth has left"),
    "q_in": (float, 0.0, 1e4, True, "feed rate with feed = 'rate' (disks per sqrt(d/g))"),
    "inject_rows": (int, 1, 50, False, "rows of injection slots under the lid"),
    "inject_speed": (float, 0.0, 20.0, False, "downward speed of an injected disk"),
    "t_clog": (float, 0.0, 1e4, True, "no exit for this long = a clog"),
    "kick_speed": (float, 0.0, 100.0, True, "first kick amplitude (sqrt(g d))"),
    "kick_growth": (float, 1.0, 10.0, False, "amplitude factor per failed kick"),
    "kick_interval": (float, 0.0, 1e3, True, "time between kicks"),
    "max_kicks": (int, 0, 100, False, "failed kicks before the arch is removed"),
    "kick_reach": (float, 0.5, 20.0, False, "kicked disks are within r0 + kick_reach of the orifice centre"),
    "vibration_amplitude": (float, 0.0, 5.0, False, "vibration amplitude A (d) of the container, y(t) = A sin(2 pi f t)"),
    "vibration_frequency": (float, 0.0, 50.0, True, "vibration frequency f (per sqrt(d/g)); >= 20 steps per period"),
}
_CHOICES = {"spatial_index": SPATIAL_INDEXES, "feed": FEEDS}
_BOOLS = ("record_shells",)


class HopperError(ValueError):
    """A hopper argument is missing, of the wrong type or out of range."""


# --------------------------------------------------------------------------- validation

def _num(key: str, value: Any) -> float | int:
    kind, lo, hi, lo_open, _ = RANGES[key]
    rng = f"{'(' if lo_open else '['}{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise HopperError(f"{key}: expected a {'whole ' if kind is int else ''}number in {rng}, got {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise HopperError(f"{key}: expected a whole number in {rng}, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
        raise HopperError(f"{key}: {value!r} is out of range; allowed: {rng}")
    return value


def fill_capacity(width: float, f: float, r0: float, height: float, r_max: float) -> int:
    """Disks the initial lattice places below ``height`` (the container's capacity at start)."""
    return _lattice(width, f, r0, height, r_max, N_MAX + 1).shape[0]


def _tan_alpha(f: float) -> float:
    return math.tan((1.0 - f) * math.pi / 2.0)


def _lattice(width, f, r0, y_top, r_max, n_max) -> np.ndarray:
    """Offset-row (triangular-like) lattice of centres inside the container below y_top.

    Even rows sit at x = j pitch, odd rows at x = (j + 1/2) pitch (both symmetric about the orifice
    axis), so neighbours of adjacent rows are sqrt((pitch/2)^2 + dy^2) >= 1.14 apart and no two disks
    overlap at t = 0 (pitch = 2 r_max + 0.02 within a row). The slanted walls start at the orifice
    edges x = +-(r0 + WALL_RADIUS) (the clear gap between the walls' surfaces is D)."""
    pitch = 2.0 * r_max + 0.02
    dy = max(ROW_DY, pitch * math.sqrt(3.0) / 2.0 + 0.01)
    clear = r_max + WALL_RADIUS + 0.02
    ta = _tan_alpha(f)
    x_edge = r0 + WALL_RADIUS
    pts = []
    y = clear
    row = 0
    count = 0
    while y <= y_top - clear and count < n_max:
        # distance from a slanted wall: centre must be `clear` from the wall line
        if ta <= 1e-12:
            half = width / 2.0 - clear
        else:
            cos_a = 1.0 / math.sqrt(1.0 + ta * ta)
            half = min(x_edge + (y - clear / cos_a) / ta, width / 2.0 - clear)
        off = 0.5 * pitch if row % 2 else 0.0
        j = math.floor((half - off) / pitch + 1e-9) if half >= off else -1
        if j >= 0:
            k = np.arange(-j - (1 if off else 0), j + 1)
            xs = k * pitch + off
            xs = xs[np.abs(xs) <= half + 1e-9]
            pts.append(np.column_stack([xs, np.full(xs.size, y)]))
            count += xs.size
        y += dy
        row += 1
    if not pts:
        return np.zeros((0, 2))
    return np.concatenate(pts)[:n_max]


def _floor_sig(x: float, digits: int = 3) -> str:
    """``x`` rounded DOWN to ``digits`` significant figures: a printed upper limit the refused value
    cannot appear to satisfy (0.0178 refused with "allowed: dt <= 0.0178")."""
    if not (x > 0 and math.isfinite(x)):
        return f"{x:g}"
    e = math.floor(math.log10(x)) - digits + 1
    return f"{math.floor(x / 10 ** e) * 10 ** e:.{max(0, -e)}f}"


def validate_params(orifice_width: Any, duration: Any, seed: Any, effects: Iterable[str] | None,
                    keys: Mapping[str, Any]) -> dict:
    """Resolve and check every argument (before any work); raise :class:`HopperError` naming the key."""
    if keys.get("engine", "pymunk") != "pymunk":  # a peer engine (issue 16): its own checks, then these
        return _peer(keys["engine"]).validate_params(orifice_width, duration, seed, effects, keys)
    keys = {k: v for k, v in keys.items() if k != "engine"}
    unknown = sorted(set(keys) - set(DEFAULTS))
    if unknown:
        raise HopperError(f"{unknown[0]}: unknown hopper key; allowed: {', '.join(sorted(DEFAULTS))}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**63:
        raise HopperError(f"seed: expected a whole number in [0, 2**63 - 1], got {seed!r}")
    eff = tuple(DEFAULT_EFFECTS if effects is None else effects)
    bad = [e for e in eff if e not in EFFECTS]
    if bad or isinstance(effects, str):
        raise HopperError(f"effects: {bad or effects!r} unknown; allowed: a list from {', '.join(EFFECTS)}")
    p: dict[str, Any] = {"orifice_width": _num("orifice_width", orifice_width),
                         "duration": _num("duration", duration), "seed": int(seed),
                         "effects": sorted(set(eff))}
    for key, default in DEFAULTS.items():
        v = keys.get(key, default)
        if key in _CHOICES:
            if v not in _CHOICES[key]:
                raise HopperError(f"{key}: expected one of {', '.join(map(repr, _CHOICES[key]))}, got {v!r}")
        elif key in _BOOLS:
            if not isinstance(v, bool):
                raise HopperError(f"{key}: expected true or false, got {v!r}")
        elif v is not None:
            v = _num(key, v)
        p[key] = v
    on = set(p["effects"])
    D = p["orifice_width"]
    r0 = D / 2.0
    delta = p["polydispersity"] if "polydispersity" in on else 0.0
    r_max = R_MEAN * (1.0 + delta)
    L = p["width"]
    if L < D + 1.0:
        raise HopperError(f"width: {L} must exceed orifice_width + 1 = {D + 1.0} (walls beside the orifice)")
    if p["dt"] * p["check_every"] > p["dt_s"] + 1e-12:
        raise HopperError(f"dt_s: {p['dt_s']} is shorter than one read-out dt * check_every = "
                          f"{p['dt'] * p['check_every']:g}; allowed: dt_s >= dt * check_every")
    # geometry of the injection zone and the wall height
    inject_depth = p["inject_rows"] * SLOT_PITCH + 0.2
    h_wedge = (L / 2.0 - r0 - WALL_RADIUS) * _tan_alpha(p["f"])
    if p["height"] is None:
        lat = _lattice(L, p["f"], r0, 1e6, r_max, p["n_particles"])
        p["height"] = float(max(lat[:, 1].max(), h_wedge) + r_max + inject_depth + 2.0)
    H = p["height"]
    if H <= h_wedge + inject_depth:
        raise HopperError(f"height: {H} leaves no room for the {p['inject_rows']} injection rows above the "
                          f"hopper walls (top at y = {h_wedge:.3g}); allowed: height > {h_wedge + inject_depth:.3g}")
    cap = fill_capacity(L, p["f"], r0, H, r_max)
    if p["n_particles"] > cap:
        raise HopperError(f"n_particles: {p['n_particles']} disks do not fit in the container "
                          f"(width {L}, height {H}): allowed at most {cap} (raise height or width)")
    # no tunnelling: the fastest disk (free fall over the height plus the injection speed, or the
    # largest kick) must move less than half the smallest radius per step.
    r_min = R_MEAN * (1.0 - delta)
    v_fall = math.sqrt(2.0 * H) + p["inject_speed"]
    v_kick = p["kick_speed"] * p["kick_growth"] ** max(0, p["max_kicks"] - 1) if "unclogging" in on else 0.0
    v_max = max(v_fall, v_kick + math.sqrt(2.0 * (p["orifice_width"] + p["kick_reach"])))
    if "vibration" in on:
        A, fv = p["vibration_amplitude"], p["vibration_frequency"]
        steps = 1.0 / (fv * p["dt"])
        if steps < STEPS_PER_PERIOD_MIN - 1e-9:
            raise HopperError(f"vibration_frequency: {fv:g} leaves {steps:.3g} steps of dt = {p['dt']:g} per period; "
                              f"allowed: vibration_frequency <= {_floor_sig(1.0 / (STEPS_PER_PERIOD_MIN * p['dt']))} "
                              f"(>= {STEPS_PER_PERIOD_MIN} steps per period; or a smaller dt)")
        v_max += 2.0 * A * 2.0 * math.pi * fv  # a disk thrown by the container: up to twice its peak speed
    if v_max * p["dt"] > 0.5 * r_min:
        raise HopperError(f"dt: {p['dt']} lets the fastest disk (v ~ {v_max:.3g}: free fall over height {H:.3g} "
                          f"plus injection or kick) move {v_max * p['dt']:.3g} d per step; allowed: "
                          f"dt <= {_floor_sig(0.5 * r_min / v_max)} (half the smallest radius per step)")
    n_check = max(1, int(round(p["dt_s"] / (p["dt"] * p["check_every"]))))
    p["dt_s"] = n_check * p["dt"] * p["check_every"]
    p["r_max"] = r_max
    p["r_min"] = r_min
    if "vibration" in on:
        p["vibration_gamma"] = p["vibration_amplitude"] * (2.0 * math.pi * p["vibration_frequency"]) ** 2 / GRAVITY
    return p


# --------------------------------------------------------------------------- model


PEER_ENGINES = {"lammps": "discrete.hopper_lammps"}
#: the LAMMPS engine's own keys (solver section) with their defaults and ranges (discrete.hopper_lammps)
LAMMPS_DEFAULTS: dict[str, Any] = {"overlap_target": 0.02, "steps_per_contact": 25}
LAMMPS_RANGES: dict[str, tuple] = {
    "overlap_target": (float, 0.001, 0.2, False, "LAMMPS: largest collision overlap the stiffness aims at (d)"),
    "steps_per_contact": (int, 20, 1000, False, "LAMMPS: MD steps per contact time (>= 20)"),
}


def _peer(engine: Any):
    """The module of a peer engine (issue 16); :class:`HopperError` for an unknown one."""
    if engine not in PEER_ENGINES:
        raise HopperError(f"engine: {engine!r} unknown; allowed: 'pymunk', {', '.join(map(repr, PEER_ENGINES))}")
    import importlib
    return importlib.import_module(PEER_ENGINES[engine])
