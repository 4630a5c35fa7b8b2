"""Side by side: our social-force model and JuPedSim's ``SocialForceModel`` on the same room and door.

Optional extra, not run in CI. Needs ``jupedsim==1.4.*`` (and shapely); without it the script
says so and exits 0. Install it in a throwaway environment, e.g.::

    python3 -m venv --system-site-packages /tmp/jps && /tmp/jps/bin/pip install --no-deps "jupedsim==1.4.*" deprecated
    /tmp/jps/bin/python benchmarks/jupedsim_side_by_side.py

Set-up (both simulators): a square room of side L with a door of width ``door`` in the middle of the
wall x = L and a corridor of the door's width and 3 m length behind it (JuPedSim needs its exit
zone inside the walkable area; its exit zone is the corridor's last metre, ours removes people
0.5 m past the door line); the same start positions (a random non-overlapping draw, at least 0.3 m
from the walls); everybody radius 0.3 m (JuPedSim's default), m = 80 kg, tau = 0.5 s, A = 2000 N,
B = 0.08 m, k = 1.2e5 kg/s^2. Friction kappa = 2.4e5 kg/(m s) where JuPedSim survives it, else 0
in **both** (JuPedSim 1.4.2 has the wrong sign on its wall friction and pushes people through walls
at v0 >= 1.5 m/s, ../shared/notes/pedestrians.md §2.1; its one ``friction`` parameter sets pair and
wall friction together). JuPedSim runs at its default dt = 0.01 s, ours with its stiffness-adaptive
step.

Printed per case: passages through the door line, flow J = (N-1)/(t_last - t_first), mean speed
of the people in the room (time average of the mean |v|), wall time, and simulated person-seconds
per wall second (ratio ours / JuPedSim). JuPedSim's wall time counts ``iterate()`` only (the
per-step Python polling of positions for the door-line events is left out; ours includes its
own trajectory recording). Timings on a shared machine: read the ratios.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

# Run as a script, this directory comes first on sys.path and benchmarks/continuum.py would shadow
# the continuum package.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import numpy as np  # noqa: E402

R = 0.3
PAR = dict(mass=80.0, tau=0.5, A=2000.0, B=0.08, k=1.2e5)
CORRIDOR = 3.0


def start_positions(n: int, L: float, seed: int) -> np.ndarray:
    """Random non-overlapping positions (centre distance >= 2R + 0.02 m, >= R from the walls)."""
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    tries = 0
    while len(pts) < n:
        tries += 1
        if tries > 200_000:
            raise RuntimeError(f"could not place {n} people in a {L:g} m room")
        p = rng.uniform(R + 0.05, L - R - 0.05, 2)
        if all(np.hypot(*(p - q)) >= 2 * R + 0.02 for q in pts):
            pts.append(p)
    return np.array(pts)


def ours(pos, *, L, door, v0, kappa, duration):
    from discrete import social_force as sf

    effects = ("repulsion", "body_force", "friction", "walls") if kappa > 0 else ("repulsion", "body_force", "walls")
    t0 = time.perf_counter()
    res = sf.run(n_pedestrians=None, door_width=door, desired_speed=v0, duration=duration, seed=1,
                 starts=np.column_stack([np.zeros(len(pos)), pos]), radii=np.full(len(pos), R),
                 room_width=L, room_depth=L, corridor_length=CORRIDOR, effects=effects, kappa=max(kappa, 0.0),
                 shells=False, trajectories=True, sample_dt=0.1, **PAR)
    wall = time.perf_counter() - t0
    tr = res.trajectories
    inside = tr[tr["x"] < L]
    sp = _speeds(tr)
    person_s = float(inside.groupby("frame").size().sum() * 0.1)
    return dict(t=np.sort(res.exit_times), speed=sp, wall=wall, person_s=person_s,
                crossings=res.diagnostics["wall_crossings"])


def _speeds(tr) -> float:
    """Time-averaged mean speed of people in the room from positions sampled every 0.1 s."""
    tr = tr.sort_values(["particle", "t"])
    same = tr["particle"].to_numpy()[1:] == tr["particle"].to_numpy()[:-1]
    v = np.hypot(np.diff(tr["x"].to_numpy()), np.diff(tr["y"].to_numpy())) / np.diff(tr["t"].to_numpy()).clip(1e-9)
    return float(np.mean(v[same])) if same.any() else float("nan")


def jupedsim_run(pos, *, L, door, v0, kappa, duration):
    import jupedsim as jps
    import shapely

    y0, y1 = L / 2 - door / 2, L / 2 + door / 2
    area = shapely.union(shapely.box(0, 0, L, L), shapely.box(L, y0, L + CORRIDOR, y1))
    sim = jps.Simulation(model=jps.SocialForceModel(body_force=PAR["k"], friction=kappa), geometry=area, dt=0.01)
    exit_id = sim.add_exit_stage(shapely.box(L + CORRIDOR - 1.0, y0, L + CORRIDOR, y1))
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    for p in pos:
        sim.add_agent(jps.SocialForceModelAgentParameters(
            position=(float(p[0]), float(p[1])), orientation=(1.0, 0.0), journey_id=journey, stage_id=exit_id,
            velocity=(0.0, 0.0), mass=PAR["mass"], desired_speed=v0, reaction_time=PAR["tau"],
            agent_scale=PAR["A"], obstacle_scale=PAR["A"], force_distance=PAR["B"], radius=R))
    passed: dict[int, float] = {}
    last_x: dict[int, float] = {}
    speeds, person_s = [], 0.0
    t0 = time.perf_counter()
    it_s = 0.0
    crashed = None
    while sim.agent_count() > 0 and sim.elapsed_time() < duration:
        t1 = time.perf_counter()
        try:
            sim.iterate()
        except RuntimeError as exc:  # "Point ... is outside of accessible area"
            crashed = f"{exc}"[:80] + f" at t = {sim.elapsed_time():.2f} s"
            break
        it_s += time.perf_counter() - t1
        t = sim.elapsed_time()
        vs = []
        for a in sim.agents():
            x = a.position[0]
            if a.id not in passed and last_x.get(a.id, -1e9) < L <= x:
                passed[a.id] = t
            last_x[a.id] = x
            if x < L:
                vx, vy = a.model.velocity
                vs.append(math.hypot(vx, vy))
        if vs and sim.iteration_count() % 10 == 0:
            speeds.append(float(np.mean(vs)))
        person_s += len(vs) * 0.01
    wall = time.perf_counter() - t0
    return dict(t=np.sort(np.array(list(passed.values()))), speed=float(np.mean(speeds)) if speeds else float("nan"),
                wall=it_s, wall_with_polling=wall, person_s=person_s, crashed=crashed)


def flow(t) -> float:
    return float((t.size - 1) / (t[-1] - t[0])) if t.size >= 2 and t[-1] > t[0] else float("nan")


CASES = [  # (N, L, door, v0, kappa)
    (100, 10.0, 1.0, 1.0, 2.4e5),
    (100, 10.0, 1.0, 1.0, 0.0),
    (100, 10.0, 1.0, 2.0, 0.0),
    (100, 10.0, 1.0, 5.0, 0.0),
    (100, 10.0, 1.0, 5.0, 2.4e5),   # JuPedSim is expected to crash here (wall-friction sign)
]


def main() -> int:
    try:
        import jupedsim  # noqa: F401
        import shapely  # noqa: F401
    except ImportError as exc:
        print(f"jupedsim side-by-side skipped: {exc} (pip install 'jupedsim==1.4.*' shapely)")
        return 0
    import jupedsim as jps

    print(f"jupedsim {jps.__version__}; duration 120 s per case; ratios ours/JuPedSim")
    hdr = ("N", "v0", "kappa", "sim", "passed", "J (1/s)", "mean speed (m/s)", "wall (s)", "person-s/wall-s")
    print(" | ".join(hdr))
    for n, L, door, v0, kappa in CASES:
        pos = start_positions(n, L, seed=7)
        a = ours(pos, L=L, door=door, v0=v0, kappa=kappa, duration=120.0)
        b = jupedsim_run(pos, L=L, door=door, v0=v0, kappa=kappa, duration=120.0)
        for name, r in (("ours", a), ("jupedsim", b)):
            note = f" CRASHED: {r['crashed']}" if r.get("crashed") else ""
            if name == "ours":
                note = f" (wall crossings {r['crossings']})"
            print(f"{n} | {v0:g} | {kappa:g} | {name} | {r['t'].size} | {flow(r['t']):.3f} | {r['speed']:.3f} | "
                  f"{r['wall']:.2f} | {r['person_s'] / r['wall']:.3g}{note}")
        if not b.get("crashed"):
            print(f"    ratio ours/jupedsim: J {flow(a['t']) / flow(b['t']):.2f}, speed {a['speed'] / b['speed']:.2f}, "
                  f"person-s per wall-s {(a['person_s'] / a['wall']) / (b['person_s'] / b['wall']):.2f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
