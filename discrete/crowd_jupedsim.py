"""The crowd on JuPedSim, a peer engine of :mod:`discrete.social_force` (issue 16).

``crowd.engine = "jupedsim-sfm" | "jupedsim-cfsm" | "jupedsim-avm"``: JuPedSim 1.4.2's
``SocialForceModel`` (Helbing, Farkas & Vicsek 2000), ``CollisionFreeSpeedModel`` (Tordeux et al.
2016) or ``AnticipationVelocityModel``, on the same scene as our social-force kernel: the same
argument checks and defaults (:data:`discrete.social_force.DEFAULTS`), the same geometry
(:func:`discrete.social_force._build_geometry`: default room, wall segments, JuPedSim XML), the same
radii and random starts (same seed, same draws) or explicit starts with entry times, the same exit
events (the centre crossing the door line between its ends, time interpolated inside the step),
the same shells/transitions (:class:`discrete.extraction.ShellRecorder`) and trajectory table.
JuPedSim is LGPL-3.0 and an optional extra (``pip install 'egress[peers]'``).

What differs, by construction of JuPedSim:
- Walkable area: the region enclosed by the wall segments and the door line (shapely polygonize),
  plus a corridor of the door's width behind the line, ``removal_distance + 1`` m long; the exit
  stage is its part beyond ``removal_distance`` (JuPedSim removes an agent on reaching it; an exit
  zone closer to a dead end is never reached, notes/pedestrians.md 2.2). Our default room with
  ``corridor_length = 0`` has free space behind the door instead.
- Entries: an entry (or a start JuPedSim's ``add_agent`` refuses: SFM closer than one radius to
  another agent or r/2 to a wall, CFSM/AVM closer than 2 r or r) waits and is retried every step
  until it is accepted and its disc is ``entry_gap`` clear of everybody present.
- The time step is JuPedSim's fixed ``dt`` (0.01 s; ``dt_fixed`` sets it), the neighbour range its own.

Refused (:class:`UnsupportedKey`, naming the engine): every effect but repulsion, body_force,
friction and walls (``fluctuations``, ``anisotropy``, ...) and walls off on every engine; on the SFM the effect ``friction`` (JuPedSim 1.4.2's wall-friction term
has the wrong sign and throws agents through walls, notes/pedestrians.md 2.1; its one friction
parameter sets pair and wall friction together) and ``B_wall`` different from ``B`` (one force
distance); on CFSM/AVM every social-force parameter set away from its default (mass, tau, A, B,
A_wall, B_wall, k, kappa, noise); everywhere the time-step control (dt_max, dt_safety,
max_displacement), ``cutoff`` and ``door_lookahead`` set away from their defaults.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from comparison.columns import ESCAPE_EVENT_COLUMNS, PARTICLE, RUN, TIME
from discrete import geometry as geo
from discrete import social_force as sf

__all__ = ["ENGINES", "MISSING_JUPEDSIM", "EngineMissing", "UnsupportedKey", "check_supported", "jupedsim_module",
           "walkable_area", "run"]

ENGINES = ("jupedsim-sfm", "jupedsim-cfsm", "jupedsim-avm")
MISSING_JUPEDSIM = ("crowd.engine = '{engine}' needs JuPedSim, which is not installed: pip install 'egress[peers]' "
                    "(or pip install 'jupedsim==1.4.*')")
DT_DEFAULT = 0.01
_SFM_ONLY = ("mass", "tau", "A", "B", "A_wall", "B_wall", "k", "kappa")
_NOT_HONOURED = ("dt_max", "dt_safety", "max_displacement", "cutoff", "door_lookahead", "noise", "lambda_aniso",
                 "dt_ellipse")
_HONOURED_EFFECTS = ("repulsion", "body_force", "friction", "walls")


class EngineMissing(ImportError):
    """JuPedSim is not installed (the message names the extra)."""


class UnsupportedKey(ValueError):
    """A scene key or effect the chosen JuPedSim model cannot honour (the message names the engine)."""


def jupedsim_module(engine: str = "jupedsim-sfm"):
    """The ``jupedsim`` module, or :class:`EngineMissing` naming the extra."""
    try:
        import jupedsim
        import shapely  # noqa: F401
    except ImportError:
        raise EngineMissing(MISSING_JUPEDSIM.format(engine=engine)) from None
    return jupedsim


def check_supported(engine: str, effects: Sequence[str], keys: dict) -> None:
    """Refuse what ``engine`` cannot honour (:class:`UnsupportedKey`); ``keys`` as given to :func:`run`."""
    if engine not in ENGINES:
        raise UnsupportedKey(f"engine: {engine!r} unknown; allowed: 'egress', {', '.join(map(repr, ENGINES))}")
    eff = set(effects)
    extra = sorted(eff - set(_HONOURED_EFFECTS))
    if extra:  # fluctuations (no noise term), anisotropy, ...
        raise UnsupportedKey(f"effects: {extra[0]!r} cannot be honoured by crowd.engine = '{engine}'; allowed: "
                             f"{', '.join(_HONOURED_EFFECTS)}")
    if "walls" not in eff:
        raise UnsupportedKey(f"effects: without 'walls' cannot be honoured by crowd.engine = '{engine}' "
                             "(its walls always act)")
    if engine == "jupedsim-sfm":
        if "friction" in eff:
            raise UnsupportedKey("effects: 'friction' cannot be honoured by crowd.engine = 'jupedsim-sfm': JuPedSim "
                                 "1.4.2's wall-friction term has the wrong sign and pushes agents through walls; "
                                 "leave 'friction' out of the effects")
        bw = keys.get("B_wall")
        if bw is not None and bw != keys.get("B", sf.DEFAULTS["B"][0]):
            raise UnsupportedKey("forces.B_wall: crowd.engine = 'jupedsim-sfm' has one force distance for people "
                                 "and walls; allowed: B_wall unset or equal to B")
    else:
        for k in _SFM_ONLY:
            if k in keys and keys[k] is not None and keys[k] != sf.DEFAULTS[k][0]:
                raise UnsupportedKey(f"forces.{k}: a social-force parameter; crowd.engine = '{engine}' "
                                     "(a velocity model) has none")
    for k in _NOT_HONOURED:
        if k in keys and k in sf.DEFAULTS and keys[k] is not None and keys[k] != sf.DEFAULTS[k][0]:
            raise UnsupportedKey(f"{k}: crowd.engine = '{engine}' cannot honour it (JuPedSim steps at a fixed dt "
                                 "with its own neighbour range and steering; dt_fixed sets its step)")


def walkable_area(G: geo.Geometry, starts: np.ndarray, *, removal_distance: float):
    """(walkable polygon, exit polygon): the region enclosed by the walls and the door line that holds
    the starts, plus the corridor behind the door (see the module docstring)."""
    import shapely
    from shapely.ops import polygonize, unary_union

    (x1, y1), (x2, y2) = G.door
    nx, ny = G.outward
    lines = [shapely.LineString([(a, b), (c, d)]) for a, b, c, d in G.walls]
    lines.append(shapely.LineString(G.door))
    polys = list(polygonize(unary_union(lines)))
    pts = shapely.points(np.asarray(starts, float))
    room = [p for p in polys if np.any(shapely.contains(p, pts) | shapely.touches(p, pts))]
    if not room:
        raise ValueError("walls: the walls and the door line enclose no region holding the starts; "
                         "JuPedSim needs a closed walkable area")
    depth = removal_distance + 1.0
    corr = shapely.Polygon([(x1, y1), (x2, y2), (x2 + nx * depth, y2 + ny * depth), (x1 + nx * depth, y1 + ny * depth)])
    r = removal_distance
    exit_poly = shapely.Polygon([(x1 + nx * r, y1 + ny * r), (x2 + nx * r, y2 + ny * r),
                                 (x2 + nx * depth, y2 + ny * depth), (x1 + nx * depth, y1 + ny * depth)])
    area = unary_union(room + [corr]).buffer(0)
    if area.geom_type != "Polygon":
        area = max(getattr(area, "geoms", [area]), key=lambda g: g.area)
    return area, exit_poly


def run(*, engine: str = "jupedsim-sfm", n_pedestrians: int | None = 200, door_width: float | None = None,
        desired_speed: float = 1.0, duration: float = 300.0, seed: int = 0,
        effects: Sequence[str] = ("repulsion", "body_force", "walls"), walls=None, door=None, outward=None,
        geometry_xml=None, domain=None, spawn=None, starts=None, radii=None, shells: bool = True,
        n_shells: int | None = None, trajectories: bool = False, stop_when_empty: bool = True,
        progress: Callable[[float, str], None] | None = None, **scene_keys) -> sf.SocialForceResult:
    """Simulate an evacuation on JuPedSim; arguments and result as :func:`discrete.social_force.run`
    (diagnostics add ``engine``, ``jupedsim_version``, ``engine_error``: JuPedSim's exception text if
    it stopped the run, else ''). Every argument is checked before any work."""
    t_wall0 = time.perf_counter()
    unknown = [k for k in scene_keys if k not in sf.DEFAULTS]
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown keyword; allowed: {', '.join(sf.DEFAULTS)}")
    p: dict[str, Any] = {}
    for name, (default, lo, hi, lo_open, _doc) in sf.DEFAULTS.items():
        v = scene_keys.get(name, default)
        p[name] = None if v is None else sf._num(name, v, lo, hi, lo_open)
    mask = sf._effects(effects)
    eff = [e for e, on in zip(sf.EFFECTS, mask) if on]
    check_supported(engine, eff, scene_keys)
    jps = jupedsim_module(engine)
    v0 = sf._num("desired_speed", desired_speed, 0.0, 20.0)
    duration = sf._num("duration", duration, 0.0, sf.DURATION_MAX, lo_open=True)
    seed = sf._num("seed", seed, 0, 2**63 - 1, integer=True)
    if p["diameter_min"] > p["diameter_max"]:
        raise ValueError(f"diameter_min: {p['diameter_min']} > diameter_max {p['diameter_max']}; allowed: min <= max")
    if starts is not None:
        st = np.asarray(starts, dtype=float)
        if st.ndim != 2 or st.shape[1] != 3 or len(st) == 0 or not np.all(np.isfinite(st)) or st[:, 0].min() < 0:
            raise ValueError(f"starts: expected a finite array (N, 3) of (t_enter >= 0, x, y), got shape {st.shape}")
        if n_pedestrians is not None and int(n_pedestrians) != len(st):  # as discrete.social_force.run
            raise ValueError(f"n_pedestrians: {n_pedestrians} but starts has {len(st)} rows; allowed: None or {len(st)}")
        n = len(st)
    else:
        if n_pedestrians is None:
            raise ValueError(f"n_pedestrians: required without starts; allowed: an integer in [1, {sf.N_MAX}]")
        st = None
        n = sf._num("n_pedestrians", n_pedestrians, 1, sf.N_MAX, integer=True)
    rng = np.random.default_rng(np.random.SeedSequence(seed))  # the same draws as discrete.social_force.run
    if radii is not None:
        rad = np.asarray(radii, dtype=float).reshape(-1)
        if rad.shape != (n,) or not np.all(np.isfinite(rad)) or rad.min() <= 0.05 or rad.max() > 1.0:
            raise ValueError(f"radii: expected {n} finite radii in (0.05, 1] m, got shape {rad.shape}")
    else:
        rad = 0.5 * rng.uniform(p["diameter_min"], p["diameter_max"], n)
    gkw = dict(walls=walls, door=door, geometry_xml=geometry_xml, outward=outward, domain=domain, spawn=spawn,
               room_width=p["room_width"], room_depth=p["room_depth"], corridor_length=p["corridor_length"])
    if st is not None:
        gkw["_start_centroid"] = st[:, 1:].mean(axis=0)
    if walls is None and geometry_xml is None:
        door_width = sf._num("door_width", 1.0 if door_width is None else door_width, 0.0, p["room_width"],
                             lo_open=True)
    G = sf._build_geometry(gkw, door_width if door_width is not None else 1.0)
    if walls is not None or geometry_xml is not None:
        if door_width is not None and abs(float(door_width) - G.door_width) > 1e-6:
            raise ValueError(f"door_width: {door_width} differs from the door's length {G.door_width:.6g} m; "
                             "pass None or the same width")
    door_w = G.door_width
    if door_w < 2 * rad.min():
        raise ValueError(f"door_width: {door_w:.3g} m is narrower than every body (smallest diameter "
                         f"{2 * rad.min():.3g} m); allowed: at least the smallest diameter")
    (dx1, dy1), (dx2, dy2) = G.door
    cxd, cyd = G.door_center
    uxd, uyd = (dx2 - dx1) / door_w, (dy2 - dy1) / door_w
    nxd, nyd = G.outward
    if st is not None:
        xy, t_enter = st[:, 1:].copy(), st[:, 0].copy()
        if np.any((xy[:, 0] - cxd) * nxd + (xy[:, 1] - cyd) * nyd >= 0):
            raise ValueError("starts: start positions lie on or past the exit line; allowed: upstream of the door")
    else:
        xy = sf.random_positions(G, rad, rng, wall_clearance=p["wall_clearance"])
        t_enter = np.zeros(n)
    if p["shell_dt"] is None:
        p["shell_dt"] = p["shell_dr"] / v0 if v0 > 0 else 1.0
    dt = p["dt_fixed"] or DT_DEFAULT
    area, exit_poly = walkable_area(G, xy, removal_distance=p["removal_distance"])

    rec = None
    if shells:
        from discrete.extraction import ShellGeometry, ShellRecorder

        if n_shells is None:
            bx = G.bounds()
            corners = G.domain if G.domain is not None else [(bx[0], bx[1]), (bx[0], bx[3]), (bx[2], bx[1]),
                                                             (bx[2], bx[3])]
            reach = max(math.hypot(x - cxd, y - cyd) for x, y in corners)
            n_shells = int(min(1000, max(1, math.ceil((reach - door_w / 2) / p["shell_dr"]))))
        # the same accessible-area shells as discrete.social_force (walls thickened by the mean radius)
        rec = ShellRecorder(ShellGeometry(center=(cxd, cyd), inward=(nxd, nyd), r0=door_w / 2, dr=p["shell_dr"],
                                          n_shells=int(n_shells), domain=G.domain,
                                          walls=G.walls if len(G.walls) else None,
                                          particle_radius=float(np.mean(rad)) if len(G.walls) else 0.0))

    # the model and its agents
    on = dict(zip(sf.EFFECTS, mask))
    if engine == "jupedsim-sfm":
        model = jps.SocialForceModel(body_force=p["k"] if on["body_force"] else 0.0, friction=0.0)
        a_w = p["A"] if p["A_wall"] is None else p["A_wall"]

        def agent(i, journey, stage):
            return jps.SocialForceModelAgentParameters(
                position=(float(xy[i, 0]), float(xy[i, 1])), orientation=(nxd, nyd), journey_id=journey,
                stage_id=stage, velocity=(0.0, 0.0), mass=p["mass"], desired_speed=v0, reaction_time=p["tau"],
                agent_scale=p["A"] if on["repulsion"] else 0.0, obstacle_scale=a_w if on["repulsion"] else 0.0,
                force_distance=p["B"], radius=float(rad[i]))
    elif engine == "jupedsim-cfsm":
        model = jps.CollisionFreeSpeedModel()

        def agent(i, journey, stage):
            return jps.CollisionFreeSpeedModelAgentParameters(
                position=(float(xy[i, 0]), float(xy[i, 1])), desired_speed=v0, radius=float(rad[i]),
                journey_id=journey, stage_id=stage)
    else:
        model = jps.AnticipationVelocityModel()

        def agent(i, journey, stage):
            return jps.AnticipationVelocityModelAgentParameters(
                position=(float(xy[i, 0]), float(xy[i, 1])), desired_speed=v0, radius=float(rad[i]),
                journey_id=journey, stage_id=stage)
    sim = jps.Simulation(model=model, geometry=area, dt=dt)
    stage = sim.add_exit_stage(exit_poly)
    journey = sim.add_journey(jps.JourneyDescription([stage]))

    status = np.zeros(n, np.int8)  # 0 waiting, 1 in the room, 2 past the line, 3 removed
    pos = xy.copy()
    exit_t = np.full(n, np.nan)
    t_in = np.full(n, np.nan)
    jid = np.full(n, -1, np.int64)
    of_jid: dict[int, int] = {}
    order = np.argsort(t_enter, kind="stable")
    waiting: list[int] = []
    ptr = 0
    delayed, delay_sum, delay_max = 0, 0.0, 0.0
    gap = p["entry_gap"]

    def admit(t_now: float) -> None:
        nonlocal ptr, delayed, delay_sum, delay_max
        while ptr < n and t_enter[order[ptr]] <= t_now + 1e-9:
            waiting.append(int(order[ptr]))
            ptr += 1
        if not waiting:
            return
        keep = []
        live = np.flatnonzero((status == 1) | (status == 2))
        for i in waiting:
            if live.size:
                d = np.hypot(pos[live, 0] - xy[i, 0], pos[live, 1] - xy[i, 1]) - rad[live] - rad[i]
                if d.min() < gap - 1e-12 and t_enter[i] > 0:
                    keep.append(i)
                    continue
            try:
                a = sim.add_agent(agent(i, journey, stage))
            except RuntimeError:
                keep.append(i)
                continue
            jid[i] = a
            of_jid[int(a)] = i
            status[i] = 1
            pos[i] = xy[i]
            t_in[i] = t_now
            live = np.append(live, i)
            late = t_now - t_enter[i]
            if late > 1e-9:
                delayed += 1
                delay_sum += late
                delay_max = max(delay_max, late)
        waiting[:] = keep

    traj_parts: list[tuple] = []
    sdt, tdt = p["shell_dt"], p["sample_dt"]
    k_sh, k_tr = 0, 0
    t_last_shell = -1.0

    def record(t_now: float) -> None:
        nonlocal k_sh, k_tr, t_last_shell
        if rec is not None and t_now >= k_sh * sdt - 1e-9:
            inside = np.flatnonzero(status == 1)
            ex = np.flatnonzero((exit_t > t_last_shell) & (exit_t <= t_now))
            rec.add(k_sh * sdt, inside, pos[inside], ex)
            t_last_shell = t_now
            k_sh += 1
        if trajectories and t_now >= k_tr * tdt - 1e-9:
            idx = np.flatnonzero((status == 1) | (status == 2))
            traj_parts.append((idx, np.full(idx.size, k_tr, np.int64), np.full(idx.size, k_tr * tdt),
                               pos[idx, 0].copy(), pos[idx, 1].copy()))
            k_tr += 1

    progress = progress or (lambda f, m="": None)
    admit(0.0)
    record(0.0)
    steps, agent_steps, person_s, it_s = 0, 0, 0.0, 0.0
    error = ""
    t = 0.0
    n_steps = int(math.ceil(duration / dt - 1e-9))
    report_every = max(1, n_steps // 200)
    empty_since = None
    for step in range(1, n_steps + 1):
        n_live = int(np.count_nonzero((status == 1) | (status == 2)))
        k0 = time.perf_counter()
        try:
            sim.iterate()
        except RuntimeError as exc:  # e.g. "Point ... is outside of accessible area"
            error = f"{exc}"[:200] + f" (t = {t:.2f} s)"
            break
        it_s += time.perf_counter() - k0
        steps += 1
        agent_steps += n_live
        person_s += n_live * dt
        t_prev, t = t, step * dt
        for a in sim.removed_agents():
            i = of_jid.get(int(a))
            if i is not None:
                if status[i] == 1:  # removed before a seen crossing: it crossed in this step
                    exit_t[i] = t
                status[i] = 3
        agents = list(sim.agents())
        if agents:
            # one pass over JuPedSim's agents, then the door-line test vectorised
            idx = np.fromiter((of_jid[a.id] for a in agents), np.int64, len(agents))
            new = np.array([a.position for a in agents], dtype=np.float64).reshape(-1, 2)
            old = pos[idx]
            s0 = (old[:, 0] - cxd) * nxd + (old[:, 1] - cyd) * nyd
            s1 = (new[:, 0] - cxd) * nxd + (new[:, 1] - cyd) * nyd
            hit = np.flatnonzero((status[idx] == 1) & (s0 < 0.0) & (s1 >= 0.0))
            if hit.size:
                w = np.where(s1[hit] > s0[hit], -s0[hit] / np.maximum(s1[hit] - s0[hit], 1e-300), 1.0)
                c = old[hit] + w[:, None] * (new[hit] - old[hit])
                ok = np.abs((c[:, 0] - cxd) * uxd + (c[:, 1] - cyd) * uyd) <= door_w / 2 + 1e-6
                exit_t[idx[hit[ok]]] = t_prev + w[ok] * dt
                status[idx[hit[ok]]] = 2
            pos[idx] = new
        admit(t)
        record(t)
        if step % report_every == 0:
            progress(t / duration, f"t = {t:.1f} s, {int(np.isfinite(exit_t).sum())}/{n} out ({engine})")
        if stop_when_empty and ptr >= n and not waiting and not np.any(status == 1):
            if empty_since is None:
                empty_since = t
            # run on to the next sample of each clock, as the social-force run does
            nxt = max(k_sh * sdt if rec is not None else t, k_tr * tdt if trajectories else t)
            if t >= nxt - 1e-9 or t - empty_since > max(sdt, tdt) + dt:
                break
    wall = time.perf_counter() - t_wall0

    ids = np.flatnonzero(np.isfinite(exit_t))
    ids = ids[np.argsort(exit_t[ids], kind="stable")]
    events = pd.DataFrame({RUN: np.zeros(ids.size, np.int64), PARTICLE: ids.astype(np.int64), TIME: exit_t[ids]},
                          columns=list(ESCAPE_EVENT_COLUMNS))
    traj = None
    if trajectories:
        cols = ([np.concatenate(c) for c in zip(*traj_parts)] if traj_parts else
                [np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)])
        traj = pd.DataFrame(dict(zip(sf.TRAJECTORY_COLUMNS, cols)), columns=list(sf.TRAJECTORY_COLUMNS))
        traj[PARTICLE] = traj[PARTICLE].astype(np.int64)
    params = dict(p, n_pedestrians=n, door_width=door_w, desired_speed=v0, duration=duration, seed=seed,
                  effects=eff, engine=engine, dt=dt, n_walls=len(G.walls), geometry=G.name, door=G.door,
                  outward=G.outward, n_shells=n_shells, explicit_starts=st is not None)
    diagnostics = {
        "engine": engine, "jupedsim_version": str(jps.__version__), "engine_error": error,
        "steps": steps, "dt_min_s": dt, "dt_max_s": dt, "dt_mean_s": dt,
        "entries_delayed": delayed, "entry_delay_total_s": delay_sum, "entry_delay_max_s": delay_max,
        "entries_held_at_end": len(waiting) + (n - ptr),
        "n_evacuated": int(ids.size), "n_present": int(np.sum(status == 1)), "n_waiting": int(np.sum(status == 0)),
        "n_removed": int(np.sum(status == 3)), "t_end_s": float(t), "wall_time_s": wall, "kernel_time_s": it_s,
        "outside_kernel_fraction": float(1.0 - it_s / wall) if wall > 0 else float("nan"),
        "agent_steps": int(agent_steps), "person_seconds": float(person_s),
    }
    final = pd.DataFrame({PARTICLE: np.arange(n), "status": status.astype(np.int64), "x": pos[:, 0], "y": pos[:, 1],
                          "vx": np.zeros(n), "vy": np.zeros(n), "r": rad, "t_entered": t_in})
    return sf.SocialForceResult(exit_times=exit_t[ids].copy(), events=events,
                                shells=rec.shells() if rec is not None else None,
                                transitions=rec.transitions() if rec is not None else None,
                                params=params, trajectories=traj, diagnostics=diagnostics, final=final)
