"""Granular hopper: a pymunk (Chipmunk2D) silo of disks draining through an orifice (issue 8).

Units: mean disk diameter d = 1, gravity g = 1, time unit sqrt(d/g); every length, time and rate in
the API, the scenes and the tables is in these units (flow rate W in disks per sqrt(d/g)).

Geometry: a container of width ``width`` = L with static segment walls, the orifice of width
``orifice_width`` = D = 2 r0 centred at x = 0 on y = 0. ``f = 1`` is a flat-bottom silo; ``f < 1`` a
wedge hopper whose two bottom walls rise from the orifice edges at (1 - f) 90 deg above the
horizontal, so the sector open to the flow around the orifice centre spans f 180 deg (the paper's
shell area A(r) = f pi r dr). A lid closes the top (elastic disks cannot leave over the walls).

Disks: radii uniform in [0.5 (1 - delta), 0.5 (1 + delta)] (effect ``polydispersity``, delta =
``polydispersity``; off = monodisperse 0.5), mass pi r^2. Pair restitution ``restitution`` = e
(effect ``restitution``; off = e = 0, pymunk's default, perfectly inelastic) and pair friction
``friction`` = mu (effect ``friction``; off = 0, frictionless): pymunk multiplies the two shapes'
values, so each shape (walls included) gets sqrt(e) and sqrt(mu).

Protocol (``run``): the space is stepped with ``dt`` in chunks; every ``check_every`` steps all
positions and velocities are read in one :mod:`pymunk.batch` call. A disk whose centre is below
``y = -exit_depth`` has left: one escape event (time of the crossing of that depth on the free-fall
parabola through the step positions, exact for Chipmunk's integrator), which also carries the time
its centre last crossed the orifice line y = 0 downwards (column ``t_orifice``, linear between
read-outs): the passage an experiment counts, about one sampling interval earlier at D ~ 6 (issue 23).
With ``reinjection`` on it is re-inserted with a new particle id at a random free slot of
``inject_rows`` rows under the lid (free = no disk centre closer than r_new + r_max + 0.02), moving
down at ``inject_speed``, immediately (``feed = "reinject"``) or at the rate ``q_in``
(``feed = "rate"``); an exited disk that finds no free slot waits in a reservoir (removed from the
space). Particle balance: present + left - injected = initial, exactly, where left = exits + arch
removals.

Clogs: a stop is no exit for ``t_clog`` while a disk is near the orifice. Its start is the last exit,
its end the next exit. With ``unclogging`` on the stop is broken like the experiments' air blow:
every ``kick_interval`` the disks within r0 + ``kick_reach`` of the orifice centre get a random
velocity kick (isotropic direction) of amplitude ``kick_speed * kick_growth**k`` (k = 0, 1, ...); after
``max_kicks`` failed kicks the arch is removed: the disks within r0 + 1 of the centre (upstream)
are taken out and re-injected, and the kicks start again. Each clog's start, duration, attempts and
method ('kick', 'removal', 'spontaneous', or 'open' at the end of the run) go to ``clogs``.
Avalanche = exits between two clogs.

Vibration (effect ``vibration``, issue 17): the walls, floor and lid are one kinematic body moved as
y(t) = ``vibration_amplitude`` sin(2 pi ``vibration_frequency`` t); before every step its position is
set to y(t_n) and its velocity to the secant to y(t_n+1) (exact displacement, no drift, contact
velocities seen by the solver). Read-outs are shifted into the container's frame before exits, walls,
clogs, shells and injection use them. A = 0 or the effect off: static walls, the unvibrated loop.

Observables: ``events`` (run, particle, t, t_orifice), ``shells``/``transitions`` from the shared streaming
:class:`discrete.extraction.ShellRecorder` sampled every ``dt_s`` after ``transient``; diagnostics
(max penetration from the contact arbiters, max speed, disks found outside the walls, balance).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd
import pymunk
import pymunk.batch as pb

from comparison.columns import ESCAPE_EVENT_COLUMNS, ORIFICE_TIME, PARTICLE, RUN, TIME
from discrete import _hopper_kernels as kern
from discrete._hopper_batch import BodyReader, contact_pairs

__all__ = ["EFFECTS", "DEFAULT_EFFECTS", "DEFAULTS", "RANGES", "CLOG_COLUMNS", "HopperResult",
           "HopperError", "validate_params", "build", "run", "avalanche_sizes", "fill_capacity"]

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


@dataclass
class HopperResult:
    """Outcome of :func:`run`. Tables have documented columns (docs/hopper.md)."""

    exit_times: np.ndarray
    events: pd.DataFrame
    shells: pd.DataFrame
    transitions: pd.DataFrame
    clogs: pd.DataFrame
    params: dict
    diagnostics: dict = field(default_factory=dict)

    @property
    def flow_rate(self) -> float:
        """Exits per time unit after the transient (W)."""
        return self.diagnostics["flow_rate"]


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


class _Hopper:
    """The pymunk space, the bodies (slots), walls and injection slots of one run."""

    def __init__(self, p: dict, rng: np.random.Generator):
        self.p = p
        on = set(p["effects"])
        self.L, self.f, self.H = p["width"], p["f"], p["height"]
        self.r0 = p["orifice_width"] / 2.0
        self.ta = _tan_alpha(self.f)
        # the wall segments end at x = +-(r0 + WALL_RADIUS): their rounded ends leave a clear gap D
        self.x_edge = self.r0 + WALL_RADIUS
        self.h_wedge = (self.L / 2.0 - self.x_edge) * self.ta
        e = p["restitution"] if "restitution" in on else 0.0
        mu = p["friction"] if "friction" in on else 0.0
        self.e_shape, self.mu_shape = math.sqrt(e), math.sqrt(mu)
        space = pymunk.Space()
        space.gravity = (0.0, -GRAVITY)
        space.iterations = p["iterations"]
        space.collision_slop = p["collision_slop"]
        # collision_bias stays pymunk's default (10 % of an overlap corrected per 1/60 time unit),
        # the setting of the measured flow rates (notes section 1.6).
        n = p["n_particles"]
        if p["spatial_index"] == "hash":
            space.use_spatial_hash(2.0 * R_MEAN, 10 * n)
        self.space = space
        # vibration with A > 0 moves the container; A = 0 keeps the static walls (nothing to simulate)
        A = p["vibration_amplitude"] if "vibration" in on else 0.0
        self.vib = (A, 2.0 * math.pi * p["vibration_frequency"]) if A > 0 else None
        self.wall_body = None
        self._walls()
        # disks
        delta = p["polydispersity"] if "polydispersity" in on else 0.0
        radii = R_MEAN * (1.0 + delta * rng.uniform(-1.0, 1.0, n)) if delta > 0 else np.full(n, R_MEAN)
        self.radii = radii
        lat = _lattice(self.L, self.f, self.r0, self.H - (p["inject_rows"] * SLOT_PITCH + 0.2), p["r_max"], n)
        if lat.shape[0] < n:  # brim: the injection zone is used for the initial fill too
            lat = _lattice(self.L, self.f, self.r0, self.H, p["r_max"], n)
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Circle] = []
        for i in range(n):
            m = math.pi * radii[i] ** 2
            moment = pymunk.moment_for_circle(m, 0.0, radii[i]) if mu > 0 else float("inf")
            b = pymunk.Body(m, moment)
            b.position = (float(lat[i, 0]), float(lat[i, 1]))
            s = pymunk.Circle(b, float(radii[i]))
            s.elasticity = self.e_shape
            s.friction = self.mu_shape
            space.add(b, s)
            self.bodies.append(b)
            self.shapes.append(s)
        self.in_space = np.ones(n, dtype=bool)
        self.reader = BodyReader(space, self.bodies)
        self.slots = self._slots()

    def _walls(self) -> None:
        L, H, xe = self.L, self.H, self.x_edge
        hw = self.h_wedge
        sb = self.space.static_body
        if self.vib is not None:
            # the container as one kinematic body: the loop sets its position and velocity every step,
            # so contacts see the walls' velocity (infinite mass, not moved by the disks)
            sb = self.wall_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            self.space.add(sb)
        segs = [((-L / 2, H), (-L / 2, hw)), ((-L / 2, hw), (-xe, 0.0)), ((xe, 0.0), (L / 2, hw)),
                ((L / 2, hw), (L / 2, H)), ((-L / 2, H), (L / 2, H))]
        self.seg_a, self.seg_b = [], []
        for a, b in segs:
            if a == b:
                continue
            self.seg_a.append(a)
            self.seg_b.append(b)
            s = pymunk.Segment(sb, a, b, WALL_RADIUS)
            s.elasticity = self.e_shape
            s.friction = self.mu_shape
            self.space.add(s)
        self._seg_a = np.asarray(self.seg_a, dtype=np.float64)
        self._seg_b = np.asarray(self.seg_b, dtype=np.float64)

    def overlaps(self, pairs: np.ndarray) -> tuple[float, float]:
        """Largest disk-disk and disk-wall overlap (d) from the current positions.

        Disk pairs are the arbiters' (``pairs``: body ids); walls are checked against every present
        disk. Positions, not pymunk's stored contact distances, so teleported disks cannot fake one."""
        rd = self.reader
        return kern.overlaps(rd.pos, rd.present, self.radii, pairs, rd.sorted_ids, rd.sorter,
                             self._seg_a, self._seg_b, WALL_RADIUS)

    def domain(self) -> list[tuple[float, float]]:
        """The container as a polygon along the wall segments' centre lines (for the shell areas);
        the orifice edges are the segments' ends at x = +-(r0 + WALL_RADIUS)."""
        L, H, xe, hw = self.L, self.H, self.x_edge, self.h_wedge
        pts = [(-L / 2, H), (-L / 2, hw), (-xe, 0.0), (xe, 0.0), (L / 2, hw), (L / 2, H)]
        out = []
        for q in pts:
            if not out or q != out[-1]:
                out.append(q)
        return out

    def _slots(self) -> np.ndarray:
        """Injection slots: ``inject_rows`` rows of pitch SLOT_PITCH under the lid, a regular grid.

        Validation keeps every row above the hopper walls, so all rows span the full width."""
        p = self.p
        clear = p["r_max"] + WALL_RADIUS + 0.02
        half = self.L / 2.0 - clear
        xs = np.arange(-half, half + 1e-9, SLOT_PITCH)
        xs = xs - (xs[0] + xs[-1]) / 2.0
        ys = self.H - clear - SLOT_PITCH * np.arange(p["inject_rows"])
        assert ys[-1] >= self.h_wedge + clear
        self._slot_x0, self._slot_y0 = float(xs[0]), float(ys[0])
        self._slot_shape = (ys.size, xs.size)
        self._blocked = np.zeros(ys.size * xs.size, dtype=np.bool_)
        gx, gy = np.meshgrid(xs, ys)  # row-major: slot = row * n_cols + col
        return np.column_stack([gx.ravel(), gy.ravel()])

    def free_slots(self, pos: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Indices of injection slots with no disk centre closer than 2 r_max + gap (vectorised).

        The reach (<= 1.12) is below the slot pitch (1.15), so a disk can block only the 2 x 2 slots
        around it: O(disks near the slots), not slots x disks."""
        reach = 2.0 * self.p["r_max"] + FREE_GAP  # <= 1.12 < SLOT_PITCH (polydispersity <= 0.1)
        nr, nc = self._slot_shape
        kern.free_slots(pos, present, self._slot_x0, self._slot_y0, SLOT_PITCH, nr, nc, reach, self._blocked)
        return np.flatnonzero(~self._blocked)


def build(orifice_width: float, *, seed: int = 0, effects: Iterable[str] | None = None, **keys):
    """The validated parameters and the set-up hopper (space, bodies) without running (benchmarks)."""
    p = validate_params(orifice_width, 1.0, seed, effects, keys)
    rng = np.random.default_rng(np.random.SeedSequence(p["seed"]))
    return p, _Hopper(p, rng), rng


def _no_progress(fraction: float, message: str = "") -> None:
    return None


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The build (filling) and run (loop) streams of ``seed``; the peer engines take the same ones,
    so a seed gives every engine the same initial filling."""
    return tuple(np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))


#: Peer engines (issue 16): name -> module, imported by name (like reproduce's STUDIES) because the
#: engine module builds on this one (no import circle).
PEER_ENGINES = {"lammps": "discrete.hopper_lammps"}


def _peer(engine: Any):
    """The module of a peer engine (issue 16); :class:`HopperError` for an unknown one."""
    if engine not in PEER_ENGINES:
        raise HopperError(f"engine: {engine!r} unknown; allowed: 'pymunk', {', '.join(map(repr, PEER_ENGINES))}")
    import importlib
    return importlib.import_module(PEER_ENGINES[engine])


def run(*, orifice_width: float, duration: float, seed: int, effects: Iterable[str] | None = None,
        progress: Callable[[float, str], Any] | None = None, **scene_keys) -> HopperResult:
    """Run the hopper for ``duration`` (sqrt(d/g)) with orifice width ``orifice_width`` (d).

    ``effects``: names from :data:`EFFECTS` (default :data:`DEFAULT_EFFECTS`); ``scene_keys``: see
    :data:`DEFAULTS`/:data:`RANGES` and docs/hopper.md. Every argument is checked before any work
    (:class:`HopperError` names the key and the allowed range). Same seed -> identical exit times.
    ``engine="lammps"`` runs the same scene on LAMMPS (:mod:`discrete.hopper_lammps`, issue 16).
    """
    if scene_keys.get("engine", "pymunk") != "pymunk":
        return _peer(scene_keys["engine"]).run(orifice_width=orifice_width, duration=duration, seed=seed,
                                               effects=effects, progress=progress, **scene_keys)
    scene_keys.pop("engine", None)
    p = validate_params(orifice_width, duration, seed, effects, scene_keys)
    progress = progress or _no_progress
    t_wall0 = time.perf_counter()
    rng_build, rng_run = _streams(p["seed"])
    hop = _Hopper(p, rng_build)
    return _Loop(hop, p, rng_run, progress, t_wall0).run()


class _Loop:
    """The stepping loop with read-out, exits, feeding, clogs and shell recording."""

    def __init__(self, hop: _Hopper, p: dict, rng: np.random.Generator, progress, t_wall0: float):
        self.hop, self.p, self.rng, self.progress, self.t_wall0 = hop, p, rng, progress, t_wall0
        on = set(p["effects"])
        self.reinject = "reinjection" in on
        self.unclog = "unclogging" in on
        n = p["n_particles"]
        self.pid = np.arange(n, dtype=np.int64)
        self.next_pid = n
        self.reservoir: list[int] = []         # slots waiting for injection (removed from the space)
        self.exit_t: list[float] = []
        self.exit_line_t: list[float] = []   # orifice-line crossing of each exit (column t_orifice)
        self.line_t = np.full(n, np.nan)     # per slot: last downward crossing of y = 0 (NaN above it)
        self.exit_pid: list[int] = []
        self.n_exits = 0
        self.n_removed = 0
        self.n_injected = 0
        self.n_outside = 0
        self.max_speed = 0.0
        self.max_overlap = 0.0        # disk-disk, at sample times
        self.max_wall_overlap = 0.0   # disk-wall, at sample times
        self.sample_exited: list[int] = []
        self.rec = None
        if p["record_shells"]:
            from discrete.extraction import ShellGeometry, ShellRecorder
            # densities on the area disk centres reach: clipped Voronoi cells (issue 14, docs/tables.md);
            # every 8th sample the pile's bulk density from interior cells (rho_max, diagnostics)
            geo = ShellGeometry(center=(0.0, 0.0), inward=(0.0, -1.0), r0=hop.r0, dr=p["dr"],
                                n_shells=p["n_shells"], domain=hop.domain(),
                                particle_radius=R_MEAN + WALL_RADIUS, density="voronoi")
            self.rec = ShellRecorder(geo, bulk_every=8, bulk_margin=3.0)
        self.clogs: list[tuple] = []
        self.clog: dict | None = None          # the open clog
        self.t_last_exit = 0.0
        # feed = 'rate': a credit of q_in per time unit, capped so a long wait gives no burst
        self.rate_feed = self.reinject and p["feed"] == "rate"
        self.q_check = p["q_in"] * p["dt"] * p["check_every"]
        self.credit = 0.0
        self.credit_cap = 1.0 + self.q_check
        self.n_samples = 0
        self.yc = self.vc = 0.0  # container offset and velocity at the last read-out (vibration)

    # -- one read-out ---------------------------------------------------------------------------
    def run(self) -> HopperResult:
        p, hop = self.p, self.hop
        space, reader = hop.space, hop.reader
        dt, ce = p["dt"], p["check_every"]
        n_checks = int(math.ceil(p["duration"] / (dt * ce) - 1e-9))
        checks_per_chunk = max(1, p["chunk_steps"] // ce)
        step = space.step
        present = reader.read()
        prev = reader.pos.copy()
        t = 0.0
        sample_next = p["transient"]
        buf_arb = pb.Buffer()
        kern.warm_up()
        gone_buf = np.zeros(p["n_particles"], dtype=np.intp)
        back_buf = np.zeros(p["n_particles"])
        line_buf = np.zeros(p["n_particles"])
        half_w, exit_y = hop.L / 2.0, -p["exit_depth"]
        max_v2 = 0.0
        vib, wb = hop.vib, hop.wall_body
        A_v, w_v = vib if vib is not None else (0.0, 0.0)
        self.progress(0.0, f"hopper D={p['orifice_width']:g}, N={p['n_particles']}")
        k = 0
        while k < n_checks:
            k_end = min(n_checks, k + checks_per_chunk)
            while k < k_end:
                if vib is None:
                    for _ in range(ce):
                        step(dt)
                else:
                    for j in range(k * ce, (k + 1) * ce):
                        # the step moves the container from y(t_j) exactly to y(t_j+1) with the secant
                        # velocity, which the contacts see: no drift, the displacement is exact
                        y0, y1 = A_v * math.sin(w_v * j * dt), A_v * math.sin(w_v * (j + 1) * dt)
                        wb.position = (0.0, y0)
                        wb.velocity = (0.0, (y1 - y0) / dt)
                        step(dt)
                k += 1
                t = k * ce * dt
                present = reader.read()
                pos, vel = reader.pos, reader.vel
                if vib is not None:
                    # everything below (exits, walls, clogs, shells, injection) in the container's frame
                    self.yc, self.vc = A_v * math.sin(w_v * t), A_v * w_v * math.cos(w_v * t)
                    pos[:, 1] -= self.yc
                    vel[:, 1] -= self.vc
                # one compiled pass: max speed, wall crossings since the last read-out, exits
                vmax2, bad, n_gone = kern.scan(pos, vel, prev, present, half_w, hop.H, hop.x_edge, hop.ta,
                                               exit_y, 0.05, gone_buf, back_buf, dt * ce, dt, GRAVITY, t,
                                               self.line_t, line_buf)
                if not math.isfinite(vmax2):
                    raise FloatingPointError(f"hopper: non-finite velocity at t = {t:.6g} (dt = {dt}); "
                                             "the solver blew up")
                if vmax2 > max_v2:
                    max_v2 = vmax2
                self.n_outside += bad
                if t >= sample_next - 1e-9:
                    dd, dw = hop.overlaps(contact_pairs(space, buf_arb))
                    self.max_overlap = max(self.max_overlap, dd)
                    self.max_wall_overlap = max(self.max_wall_overlap, dw)
                if n_gone:
                    self._exits(gone_buf[:n_gone].copy(), t - back_buf[:n_gone], line_buf[:n_gone].copy())
                if self.rate_feed:
                    self.credit = min(self.credit + self.q_check, self.credit_cap)
                if self.reservoir:
                    self._feed(t)
                self._clog_logic(t, pos)
                if t >= sample_next - 1e-9:
                    self._sample(t, buf_arb)
                    sample_next = t + p["dt_s"]
                prev[:] = pos
            self.max_speed = math.sqrt(max_v2)
            self.progress(k / n_checks, f"t = {t:.1f}, exits = {self.n_exits}, clogs = {len(self.clogs)}")
        return self._result(t)

    def _exits(self, gone: np.ndarray, te: np.ndarray, tl: np.ndarray) -> None:
        """Record exits (slots ``gone`` crossed the exit depth at times ``te``, the orifice line at
        ``tl``) and re-feed them."""
        if gone.size > 1:
            order = np.argsort(te, kind="stable")
            gone, te, tl = gone[order], te[order], tl[order]
        self.exit_t.extend(te.tolist())
        self.exit_line_t.extend(tl.tolist())
        self.exit_pid.extend(self.pid[gone].tolist())
        self.sample_exited.extend(self.pid[gone].tolist())
        self.n_exits += gone.size
        self.t_last_exit = float(te[-1])
        if self.clog is not None:
            self._close_clog(float(te[0]))
        if self.reinject and not self.rate_feed:
            # straight back in where a slot is free (a teleport: no removal, no remap)
            placed = self._place(gone.tolist(), in_space=True)
            gone = gone[placed:]
        if gone.size:
            self._take_out(gone)

    def _take_out(self, slots: np.ndarray) -> None:
        """Disks that left (exit or arch removal): into the reservoir (reinjection) or gone."""
        hop = self.hop
        for s in slots.tolist():
            b = hop.bodies[s]
            hop.space.remove(b, hop.shapes[s])
            hop.in_space[s] = False
            if self.reinject:
                self.reservoir.append(s)
        hop.reader.present[slots] = False

    def _feed(self, t: float) -> None:
        """Inject waiting disks from the reservoir (all that find a slot, or the rate's credit)."""
        if not self.reservoir:
            return
        want = len(self.reservoir)
        if self.rate_feed:
            want = min(want, int(math.floor(self.credit)))
        if want <= 0:
            return
        m = self._place(self.reservoir[:want], in_space=False)
        del self.reservoir[:m]
        if self.rate_feed:
            self.credit -= m

    def _place(self, slots: list[int], *, in_space: bool) -> int:
        """Put the first disks of ``slots`` at random free injection slots; returns how many."""
        p, hop = self.p, self.hop
        free = hop.free_slots(hop.reader.pos, hop.reader.present)
        m = min(len(slots), free.size)
        if m == 0:
            return 0
        # one exit per read-out is the common case; rng.choice without replacement costs ~15 us
        pick = free[self.rng.integers(free.size, size=1)] if m == 1 else self.rng.choice(free, size=m, replace=False)
        v_in = -p["inject_speed"]
        for j in range(m):
            s = slots[j]
            x, y = hop.slots[pick[j]]
            b = hop.bodies[s]
            b.position = (float(x), float(y) + self.yc)  # slots are in the container's frame
            b.velocity = (0.0, v_in + self.vc)
            b.angular_velocity = 0.0
            if not in_space:
                hop.space.add(b, hop.shapes[s])
                hop.in_space[s] = True
            hop.reader.present[s] = True
            self.line_t[s] = math.nan
            hop.reader.pos[s] = (x, y)  # later placements in this call see it
            self.pid[s] = self.next_pid
            self.next_pid += 1
        self.n_injected += m
        return m

    # -- clogs ----------------------------------------------------------------------------------
    def _near(self, pos, reach: float) -> np.ndarray:
        present = self.hop.reader.present
        d2 = pos[:, 0] ** 2 + pos[:, 1] ** 2
        return np.flatnonzero(present & (d2 < (self.hop.r0 + reach) ** 2) & (pos[:, 1] > -0.5))

    def _clog_logic(self, t: float, pos) -> None:
        p = self.p
        if self.clog is None:
            if t - self.t_last_exit < p["t_clog"]:
                return
            if self._near(pos, p["kick_reach"]).size == 0:
                return  # nothing near the orifice: drained, not clogged
            self.clog = {"start": self.t_last_exit, "attempts": 0, "kicks": 0, "method": "spontaneous",
                         "removed": 0, "next": t}
        c = self.clog
        if not self.unclog or t < c["next"] - 1e-9:
            return
        if c["kicks"] < p["max_kicks"]:
            amp = p["kick_speed"] * p["kick_growth"] ** c["kicks"]
            idx = self._near(pos, p["kick_reach"])
            # isotropic directions: an upward-only kick lifts the arch whole and it re-forms as it
            # falls back (measured at D = 1.8: 7.0 attempts and 11.4 time units per clog upward-only,
            # 3.8 and 8.2 isotropic, seeds 81/82, 150 time units)
            ang = self.rng.uniform(-math.pi, math.pi, idx.size)
            mag = amp * self.rng.uniform(0.5, 1.0, idx.size)
            for j, s in enumerate(idx.tolist()):
                b = self.hop.bodies[s]
                vx, vy = b.velocity
                b.velocity = (vx + mag[j] * math.cos(ang[j]), vy + mag[j] * math.sin(ang[j]))
            c["kicks"] += 1
            c["method"] = "kick"
        else:
            # arch removal: the disks in the exit region r < r0 + 1 (upstream) leave and are re-fed
            idx = self._near(pos, 1.0)
            idx = idx[pos[idx, 1] >= -0.1]
            if idx.size:
                self._take_out(idx)
                self.n_removed += idx.size
                c["removed"] += int(idx.size)
                self._feed(t)
            c["kicks"] = 0
            c["method"] = "removal"
        c["attempts"] += 1
        c["next"] = t + p["kick_interval"]

    def _close_clog(self, t_end: float) -> None:
        c = self.clog
        self.clogs.append((c["start"], t_end - c["start"], c["attempts"], c["method"], c["removed"]))
        self.clog = None

    # -- sampling -------------------------------------------------------------------------------
    def _sample(self, t: float, buf_arb) -> None:
        hop = self.hop
        if self.rec is not None:
            present = hop.reader.present
            # exits before the first sample belong to no recorded interval
            exited = np.asarray(self.sample_exited if self.n_samples else [], dtype=np.int64)
            self.rec.add(t, self.pid[present], hop.reader.pos[present], exited)
        self.sample_exited.clear()
        self.n_samples += 1

    # -- result ---------------------------------------------------------------------------------
    def _result(self, t_end: float) -> HopperResult:
        p, hop = self.p, self.hop
        if self.clog is not None:
            c = self.clog
            self.clogs.append((c["start"], t_end - c["start"], c["attempts"], "open", c["removed"]))
            self.clog = None
        exit_times = np.asarray(self.exit_t, dtype=np.float64)
        events = pd.DataFrame({RUN: np.zeros(exit_times.size, dtype=np.int64),
                               PARTICLE: np.asarray(self.exit_pid, dtype=np.int64), TIME: exit_times,
                               ORIFICE_TIME: np.asarray(self.exit_line_t, dtype=np.float64)},
                              columns=list(ESCAPE_EVENT_COLUMNS) + [ORIFICE_TIME])
        clogs = pd.DataFrame(self.clogs, columns=list(CLOG_COLUMNS)).astype(
            {"start": float, "duration": float, "attempts": np.int64, "method": str, "removed": np.int64})
        if self.rec is not None:
            shells, transitions = self.rec.shells(), self.rec.transitions()
        else:
            shells = transitions = pd.DataFrame()
        n_present = int(np.count_nonzero(hop.in_space))
        left = self.n_exits + self.n_removed
        balance = n_present + left - self.n_injected - p["n_particles"]
        t0 = min(p["transient"], t_end)
        span = t_end - t0
        W = float(np.count_nonzero(exit_times >= t0) / span) if span > 0 else math.nan
        stopped = float(sum(min(s + d, t_end) - max(s, t0) for s, d, *_ in self.clogs if s + d > t0))
        diag = {
            "flow_rate": W,
            "n_exits": self.n_exits,
            "n_removed": self.n_removed,
            "n_injected": self.n_injected,
            "n_present": n_present,
            "n_reservoir": len(self.reservoir),
            "balance": int(balance),
            "n_clogs": int(len(clogs)),
            "stopped_fraction": stopped / span if span > 0 else math.nan,
            "max_penetration": max(self.max_overlap, self.max_wall_overlap),
            "max_overlap_disks": self.max_overlap,
            "max_overlap_walls": self.max_wall_overlap,
            "max_speed": self.max_speed,
            "n_outside": self.n_outside,
            "steps": int(round(t_end / p["dt"])),
            "t_end": t_end,
            **(self.rec.bulk_summary() if self.rec is not None else {}),
            "wall_time_s": time.perf_counter() - self.t_wall0,
            "remaps": hop.reader.remaps,
            "pymunk_version": pymunk.version,
        }
        if "vibration" in p["effects"]:
            diag.update(vibration_amplitude=p["vibration_amplitude"], vibration_frequency=p["vibration_frequency"],
                        vibration_gamma=p["vibration_gamma"],
                        n_spontaneous=int(np.count_nonzero(clogs["method"] == "spontaneous")))
        av = avalanche_sizes(exit_times, clogs)
        diag["n_avalanches"] = int(av.size)
        diag["mean_avalanche"] = float(av.mean()) if av.size else math.nan
        params = {k: v for k, v in p.items()}
        return HopperResult(exit_times=exit_times, events=events, shells=shells, transitions=transitions,
                            clogs=clogs, params=params, diagnostics=diag)


def avalanche_sizes(exit_times: np.ndarray, clogs: pd.DataFrame) -> np.ndarray:
    """Exits between consecutive clogs: the avalanche before each clog start, after the previous end.

    The first avalanche (before the first clog) starts at t = 0, so it includes the start-up; callers
    that want only stationary avalanches drop the first. Exits after the last clog are an open
    avalanche and not returned.
    """
    if len(clogs) == 0:
        return np.zeros(0, dtype=np.int64)
    starts = clogs["start"].to_numpy()
    ends = starts + clogs["duration"].to_numpy()
    lo = np.concatenate([[-np.inf], ends[:-1]])
    # an avalanche runs from the exit that ended the previous clog to the exit that started this one
    c_hi = np.searchsorted(exit_times, starts, side="right")
    c_lo = np.searchsorted(exit_times, lo, side="left")
    return (c_hi - c_lo).astype(np.int64)
