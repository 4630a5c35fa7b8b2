"""The granular hopper on LAMMPS (soft-sphere DEM), a peer engine of :mod:`discrete.hopper` (issue 16).

``hopper.engine = "lammps"``: the same scene as the pymunk engine — the same validation
(:func:`discrete.hopper.validate_params`), container, initial filling (the pymunk hopper is built
with the same random stream and its disks' radii, lattice positions, wall segments and injection
slots are copied), and the same loop (:class:`discrete.hopper._Loop`: read-out every
``dt * check_every``, exit detection and interpolation, re-injection, feeding, the clog rule and the
unclogging protocol, shells through :class:`discrete.extraction.ShellRecorder`). Only the contact
mechanics differ: LAMMPS integrates soft disks, pymunk resolves hard ones by impulses. LAMMPS is
GPL-2.0: an optional extra (``pip install 'egress[peers]'``), imported only here, never bundled.

Contacts (``pair_style granular``, walls ``fix wall/gran`` / ``wall/gran/region`` with the same model):
Hookean normal spring k_n with the damping of ``damping coeff_restitution``, which gives every pair
the restitution e exactly whatever its masses (pymunk's pair restitution; e = 0 with the effect off),
frictionless by default (``tangential linear_nohistory 0 0``), Coulomb friction mu with the effect
``friction`` (``tangential linear_history`` k_t = 2/7 k_n, tangential damping 1/2 of the normal).

Stiffness from an overlap target (``overlap_target`` = delta, in d): collisions dominate the largest
overlaps (measured: 2.8 % d at k_n = 1e4 and 2.0 % at 2e4, so delta ~ k_n^-1/2, notes/lammps.md), i.e.
delta = v_c sqrt(m_eff / k_n) with an impact speed v_c = 4.5 sqrt(g d) fitted to those two runs:
k_n = m_eff (v_c / delta)^2 with m_eff = pi/8 (two mean disks). Time step from the contact time of
the lightest pair, t_c = pi / sqrt(k_n / m_eff,min) (undamped: the shortest), with at least
``steps_per_contact`` steps per contact: dt_md = dt / ceil(dt / (t_c / steps_per_contact)), so a
loop step ``dt`` is a whole number of MD steps and the read-out times are the pymunk engine's.

Between read-outs LAMMPS runs ``run n pre no post no``; positions and velocities written from Python
(exits teleported to injection slots, kicks, parking) are picked up by the neighbour check (a moved
disk forces a rebuild on the next step; notes/lammps.md). A disk taken out of the space (reservoir,
or gone without re-injection) is parked at its own spot far below the orifice, at rest, touching
nothing, and reset there at every read-out. A lattice with overlapping disks (stiff springs would
eject them) is relaxed before t = 0 with ``fix nve/limit`` (0.002 d per step, 200 steps).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable

import numpy as np
import pymunk

from discrete import _hopper_kernels as kern
from discrete import hopper as hp
from discrete.hopper_params import LAMMPS_DEFAULTS, LAMMPS_RANGES
from discrete._lammps_import import lammps_class, lammps_version, new_instance

__all__ = ["ENGINE", "EFFECTS", "DEFAULTS", "RANGES", "PYMUNK_ONLY", "V_IMPACT", "validate_params",
           "contact_constants", "run", "lammps_class"]

ENGINE = "lammps"
#: Effects this engine honours (any other effect of :data:`discrete.hopper.EFFECTS` is refused).
EFFECTS = ("friction", "restitution", "polydispersity", "reinjection", "unclogging")
#: Engine keys (solver section) and their defaults.
#: (defined in discrete.hopper_params, which the scene schema reads without this module)
DEFAULTS: dict[str, Any] = LAMMPS_DEFAULTS
RANGES: dict[str, tuple] = LAMMPS_RANGES
#: pymunk solver keys a LAMMPS run cannot honour (refused when set to anything but pymunk's default).
PYMUNK_ONLY = ("iterations", "collision_slop", "spatial_index")
#: Impact speed (sqrt(g d)) that sets the largest overlap (fitted to the notes' two measured stiffnesses).
V_IMPACT = 4.5
#: Effective mass of two mean disks (pi 0.5^2 / 2).
M_EFF_MEAN = math.pi * hp.R_MEAN ** 2 / 2.0
PARK_PITCH = 1.2
RELAX_STEPS = 200
RELAX_XMAX = 0.002


def _err(msg: str) -> hp.HopperError:
    return hp.HopperError(msg)


def contact_constants(overlap_target: float, steps_per_contact: int, r_min: float, dt_loop: float) -> dict:
    """k_n, contact time of the lightest pair, MD steps per loop step and the MD time step."""
    kn = M_EFF_MEAN * (V_IMPACT / overlap_target) ** 2
    m_eff_min = math.pi * r_min ** 2 / 2.0
    t_c = math.pi / math.sqrt(kn / m_eff_min)
    n_inner = int(math.ceil(dt_loop / (t_c / steps_per_contact) - 1e-9))
    dt_md = dt_loop / n_inner
    return {"kn": kn, "t_contact": t_c, "n_inner": n_inner, "dt_md": dt_md,
            "steps_per_contact_actual": t_c / dt_md}


def validate_params(orifice_width: Any, duration: Any, seed: Any, effects: Iterable[str] | None,
                    keys: dict) -> dict:
    """Check a LAMMPS run's arguments (the pymunk engine's checks plus this engine's): :class:`HopperError`."""
    keys = dict(keys)
    keys.pop("engine", None)
    own = {}
    for k, default in DEFAULTS.items():
        v = keys.pop(k, default)
        kind, lo, hi, lo_open, _ = RANGES[k]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) \
                or v < lo or v > hi or (kind is int and float(v) != int(v)):
            raise _err(f"{k}: {v!r} is out of range; allowed: {'whole number ' if kind is int else ''}[{lo}, {hi}]")
        own[k] = kind(v)
    for k in PYMUNK_ONLY:
        if k in keys and keys[k] != hp.DEFAULTS[k]:
            raise _err(f"{k}: a pymunk solver setting; hopper.engine = 'lammps' cannot honour it "
                       f"(its accuracy is set by overlap_target and steps_per_contact)")
    eff = list(hp.DEFAULT_EFFECTS if effects is None else effects)
    bad = [e for e in eff if e not in EFFECTS]
    if bad and not isinstance(effects, str):
        raise _err(f"effects: {bad[0]!r} is not implemented by hopper.engine = 'lammps'; allowed: "
                   f"{', '.join(EFFECTS)}")
    p = hp.validate_params(orifice_width, duration, seed, effects, keys)
    if p["f"] != 1.0:
        raise _err(f"f: {p['f']} (a wedge hopper) is not implemented by hopper.engine = 'lammps'; allowed: f = 1 "
                   "(flat-bottom silo)")
    p.update(own)
    p.update(contact_constants(own["overlap_target"], own["steps_per_contact"], p["r_min"], p["dt"]))
    p["engine"] = ENGINE
    return p


# --------------------------------------------------------------------------- the pymunk-shaped facade

class _Space(pymunk.Space):
    """An empty pymunk space standing in for the LAMMPS system inside :class:`discrete.hopper._Loop`.

    ``step`` only counts (LAMMPS runs at the next read-out); ``add``/``remove`` of a disk un-park / park
    it; having no bodies, its arbiter list (the loop's overlap sampling) is empty."""

    def __init__(self, eng: "_Lammps"):
        super().__init__()
        self.eng = eng
        self.pending = 0

    def step(self, dt: float) -> None:  # noqa: D401  (pymunk's signature)
        self.pending += 1

    def add(self, *objs) -> None:
        for o in objs:
            if isinstance(o, _Body):
                self.eng.parked[o.slot] = False
                self.eng.dirty[o.slot] = True

    def remove(self, *objs) -> None:
        for o in objs:
            if isinstance(o, _Body):
                self.eng.parked[o.slot] = True


class _Body:
    """One disk as the loop sees a pymunk body: position / velocity / angular velocity setters write
    to the mirror arrays and mark the disk for the next flush into LAMMPS."""

    __slots__ = ("eng", "slot")

    def __init__(self, eng: "_Lammps", slot: int):
        self.eng, self.slot = eng, slot

    @property
    def position(self):
        return tuple(self.eng.reader.pos[self.slot])

    def _set(self, mirror: np.ndarray, value) -> None:
        mirror[self.slot] = value
        self.eng.dirty[self.slot] = True

    @position.setter
    def position(self, xy):
        self._set(self.eng.x_set, xy)

    @property
    def velocity(self):
        return tuple(self.eng.v_set[self.slot])

    @velocity.setter
    def velocity(self, v):
        self._set(self.eng.v_set, v)

    @property
    def angular_velocity(self):
        return 0.0

    @angular_velocity.setter
    def angular_velocity(self, w):
        self._set(self.eng.w_zero, True)  # the loop only ever sets w = 0


class _Reader:
    """``BodyReader`` stand-in: ``read()`` runs LAMMPS for the pending steps and fills pos / vel."""

    def __init__(self, eng: "_Lammps", n: int):
        self.eng = eng
        self.present = np.ones(n, dtype=bool)
        self.pos = np.zeros((n, 2))
        self.vel = np.zeros((n, 2))
        self.remaps = 0

    def read(self) -> np.ndarray:
        self.eng.advance()
        return self.present


class _Lammps:
    """The LAMMPS system of one run, with the pymunk hopper's attributes that the loop uses."""

    def __init__(self, p: dict, rng: np.random.Generator):
        base = hp._Hopper(p, rng)  # same random stream -> same radii and lattice as the pymunk engine
        self.base = base
        self.p = p
        n = p["n_particles"]
        self.n = n
        x0 = np.array([b.position for b in base.bodies], dtype=np.float64).reshape(n, 2)
        self.in_space = np.ones(n, dtype=bool)
        self.parked = np.zeros(n, dtype=bool)
        self.dirty = np.zeros(n, dtype=bool)
        self.w_zero = np.zeros(n, dtype=bool)
        self.x_set = x0.copy()
        self.v_set = np.zeros((n, 2))
        self.reader = _Reader(self, n)
        self.reader.pos[:] = x0
        self.space = _Space(self)
        self.bodies = [_Body(self, s) for s in range(n)]
        self.shapes = [None] * n
        self.md_steps = 0
        self.md_wall_s = 0.0
        self._park_spots()
        self._setup(x0)

    # -- delegation to the pymunk hopper's geometry -------------------------------------------------
    def __getattr__(self, name):
        # geometry the loop reads (L, H, r0, ta, x_edge, radii, slots, segments, ...): the pymunk
        # hopper's own values, so a change of its geometry is followed here without a copy
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def domain(self):
        return self.base.domain()

    def free_slots(self, pos, present):
        return self.base.free_slots(pos, present)

    def overlaps(self, pairs) -> tuple[float, float]:
        """Largest disk-disk (KD tree over present disks) and disk-wall overlap, from positions."""
        from scipy.spatial import cKDTree

        rd = self.reader
        idx = np.flatnonzero(rd.present)
        dd = 0.0
        if idx.size > 1:
            pos = rd.pos[idx]
            pr = cKDTree(pos).query_pairs(2.0 * self.p["r_max"], output_type="ndarray")
            if pr.size:
                d = np.hypot(*(pos[pr[:, 0]] - pos[pr[:, 1]]).T)
                dd = max(0.0, float(np.max(self.radii[idx[pr[:, 0]]] + self.radii[idx[pr[:, 1]]] - d)))
        _, dw = kern.overlaps(rd.pos, rd.present, self.radii, np.zeros((0, 2), np.uintp), np.zeros(0, np.uintp),
                              np.zeros(0, np.intp), self._seg_a, self._seg_b, hp.WALL_RADIUS)
        return dd, float(dw)

    # -- LAMMPS -------------------------------------------------------------------------------------
    def _park_spots(self) -> None:
        L, n = self.L, self.n
        ncols = max(1, int((L - PARK_PITCH) // PARK_PITCH) + 1)
        s = np.arange(n)
        self.park = np.column_stack([-L / 2 + PARK_PITCH / 2 + PARK_PITCH * (s % ncols),
                                     -(self.p["exit_depth"] + 4.0) - PARK_PITCH * (s // ncols)])
        self.y_floor = float(self.park[:, 1].min()) - 3.0

    def _model(self) -> str:
        p, on = self.p, set(self.p["effects"])
        e = p["restitution"] if "restitution" in on else 0.0
        kn = p["kn"]
        if "friction" in on and p["friction"] > 0:
            tang = f"tangential linear_history {2.0 / 7.0 * kn:.10g} 0.5 {p['friction']:.10g}"
        else:
            tang = "tangential linear_nohistory 0 0"
        return f"hooke {kn:.10g} {e:.10g} {tang} damping coeff_restitution"

    def _wall_fixes(self, model: str) -> list[str]:
        """LAMMPS walls from the pymunk hopper's segments (radius WALL_RADIUS): vertical -> planes,
        the lid -> a plane, the floor pieces -> thin blocks around the segment (caps as square ends)."""
        w = hp.WALL_RADIUS
        xlo = xhi = None
        lid = None
        cmds = []
        for k, (a, b) in enumerate(zip(self._seg_a, self._seg_b)):
            (ax, ay), (bx, by) = a, b
            if abs(ax - bx) < 1e-12:
                if ax < 0:
                    xlo = ax + w
                else:
                    xhi = ax - w
            elif abs(ay - by) < 1e-12 and ay >= self.H - 1e-9:
                lid = ay - w
            elif abs(ay - by) < 1e-12:
                x1, x2 = min(ax, bx) - w, max(ax, bx) + w
                cmds.append(f"region seg{k} block {x1:.10g} {x2:.10g} {ay - w:.10g} {ay + w:.10g} INF INF side out")
                cmds.append(f"fix wseg{k} all wall/gran/region granular {model} region seg{k}")
            else:  # validation refuses f < 1
                raise _err("f: slanted walls are not implemented by hopper.engine = 'lammps'")
        cmds.append(f"fix wside all wall/gran granular {model} xplane {xlo if xlo is not None else 'NULL'} "
                    f"{xhi if xhi is not None else 'NULL'}")
        if lid is not None:
            cmds.append(f"fix wlid all wall/gran granular {model} yplane NULL {lid:.10g}")
        return cmds

    def _setup(self, x0: np.ndarray) -> None:
        p, n, L = self.p, self.n, self.L
        lmp = new_instance()
        self.lmp = lmp
        lmp.commands_string("\n".join([
            "units lj", "dimension 2", "atom_style sphere", "atom_modify map array sort 0 0.0",
            "boundary f f p", "newton off", "comm_modify vel yes",
            f"region box block {-L / 2 - 1.0:.10g} {L / 2 + 1.0:.10g} {self.y_floor:.10g} {self.H + 1.0:.10g} -0.5 0.5",
            "create_box 1 box"]))
        x3 = np.zeros((n, 3))
        x3[:, :2] = x0
        lmp.create_atoms(n, list(range(1, n + 1)), [1] * n, x3.ravel().tolist())
        self._view()
        self.rad_l[:] = self.radii
        self.m_l[:] = math.pi * self.radii ** 2
        model = self._model()
        lmp.commands_string("\n".join([
            "pair_style granular", f"pair_coeff * * {model}",
            "fix nve all nve/sphere disc", "fix grav all gravity 1.0 vector 0 -1 0", "fix e2d all enforce2d",
            *self._wall_fixes(model),
            # skin 0.2 d; a teleported or kicked disk moves > skin/2 and forces a rebuild
            "neighbor 0.2 bin", "neigh_modify delay 0 every 1 check yes",
            f"timestep {p['dt_md']:.12g}", "thermo_modify lost error", "thermo 0"]))
        # relax a lattice with overlaps before t = 0 (stiff springs would eject the disks)
        self.relaxed = 0
        from scipy.spatial import cKDTree

        pr = cKDTree(x0).query_pairs(2.0 * p["r_max"], output_type="ndarray")
        if pr.size and np.any(self.radii[pr[:, 0]] + self.radii[pr[:, 1]] - np.hypot(*(x0[pr[:, 0]] - x0[pr[:, 1]]).T)
                              > 1e-9):
            lmp.commands_string("\n".join(["unfix nve", "unfix grav", f"fix relax all nve/limit {RELAX_XMAX}",
                                           f"run {RELAX_STEPS} post no", "unfix relax",
                                           "fix nve all nve/sphere disc", "fix grav all gravity 1.0 vector 0 -1 0"]))
            self.relaxed = RELAX_STEPS
            self._view()
            self.v_l[:n] = 0.0
            self.w_l[:n] = 0.0
        lmp.command("run 0 post no")
        self._view()
        self._gather()

    def _view(self) -> None:
        """Numpy views of the per-atom arrays (re-taken after any run: LAMMPS may reallocate)."""
        lmp, n = self.lmp, self.n
        ex = lmp.numpy.extract_atom
        self.x_l, self.v_l, self.w_l = ex("x")[:n], ex("v")[:n], ex("omega")[:n]
        self.rad_l, self.m_l = ex("radius")[:n], ex("rmass")[:n]
        tag = ex("id")[:n]
        self.order = None if np.array_equal(tag, np.arange(1, n + 1)) else np.argsort(tag)

    def _rows(self, slots: np.ndarray) -> np.ndarray:
        return slots if self.order is None else self.order[slots]

    def _gather(self) -> None:
        rd = self.reader
        if self.order is None:
            rd.pos[:] = self.x_l[:, :2]
            rd.vel[:] = self.v_l[:, :2]
        else:
            rd.pos[:] = self.x_l[self.order, :2]
            rd.vel[:] = self.v_l[self.order, :2]
        self.x_set[:] = rd.pos
        self.v_set[:] = rd.vel
        rd.vel[~rd.present] = 0.0  # parked disks are at rest (the loop's speed scan sees all rows)

    def advance(self) -> None:
        """Flush Python's writes into LAMMPS, run the pending loop steps, read positions back."""
        steps = self.space.pending * self.p["n_inner"]
        self.space.pending = 0
        d = np.flatnonzero(self.dirty)
        if d.size:
            r = self._rows(d)
            self.x_l[r, :2] = self.x_set[d]
            self.v_l[r, :2] = self.v_set[d]
            wz = d[self.w_zero[d]]
            self.w_l[self._rows(wz)] = 0.0
            self.dirty[d] = False
            self.w_zero[d] = False
        pk = np.flatnonzero(self.parked)
        if pk.size:
            r = self._rows(pk)
            self.x_l[r, :2] = self.park[pk]
            self.v_l[r] = 0.0
            self.w_l[r] = 0.0
        if steps:
            t0 = time.perf_counter()
            self.lmp.command(f"run {steps} pre no post no")
            self.md_wall_s += time.perf_counter() - t0
            self.md_steps += steps
            self._view()
        self._gather()

    def close(self) -> None:
        self.lmp.close()


def run(*, orifice_width: float, duration: float, seed: int, effects: Iterable[str] | None = None,
        progress: Callable[[float, str], Any] | None = None, **scene_keys) -> hp.HopperResult:
    """Run the hopper on LAMMPS: :func:`discrete.hopper.run`'s arguments and result, plus the keys of
    :data:`DEFAULTS`; the result's diagnostics add ``engine``, ``lammps_version``, ``kn``, ``dt_md``,
    ``md_steps`` (``steps``), ``md_wall_s`` and ``relax_steps``. Same seed -> identical exit times."""
    p = validate_params(orifice_width, duration, seed, effects, scene_keys)
    progress = progress or hp._no_progress
    t_wall0 = time.perf_counter()
    rng_build, rng_run = hp._streams(p["seed"])
    eng = _Lammps(p, rng_build)
    try:
        res = hp._Loop(eng, p, rng_run, progress, t_wall0).run()
    finally:
        eng.close()
    d = res.diagnostics
    d.pop("pymunk_version", None)
    d.update(engine=ENGINE, lammps_version=lammps_version(), kn=p["kn"], dt_md=p["dt_md"], md_steps=eng.md_steps,
             steps=eng.md_steps, md_wall_s=eng.md_wall_s, relax_steps=eng.relaxed,
             steps_per_contact=p["steps_per_contact_actual"])
    return res
