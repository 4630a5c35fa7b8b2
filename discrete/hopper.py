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
# the parameters and their checks (discrete.hopper_params imports no physics), re-exported
from discrete.hopper_params import (_BOOLS, _CHOICES, CLOG_COLUMNS, DEFAULT_EFFECTS, DEFAULTS, DURATION_MAX,  # noqa: F401
                                    EFFECTS, FEEDS, FREE_GAP, GRAVITY, N_MAX, PEER_ENGINES, R_MEAN, RANGES,
                                    ROW_DY, SLOT_PITCH, SPATIAL_INDEXES, STEPS_PER_PERIOD_MIN, VIB_AMPLITUDE,
                                    VIB_FREQUENCY, WALL_RADIUS, HopperError, _floor_sig, _lattice, _num, _peer,
                                    _tan_alpha, fill_capacity, validate_params)

__all__ = ["EFFECTS", "DEFAULT_EFFECTS", "DEFAULTS", "RANGES", "CLOG_COLUMNS", "HopperResult",
           "HopperError", "validate_params", "build", "run", "avalanche_sizes", "fill_capacity"]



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
