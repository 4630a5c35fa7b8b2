"""Speed of the social-force model (discrete.social_force): agent-steps per second.

Prints, for N = 200, 1000, 5000 people in a square room at about 1 person/m^2 (side sqrt(N) m,
1 m door, v0 = 1 m/s, all effects on), measured in this process:

1. the compiled kernel at a fixed step dt = 0.01 s (JuPedSim's default) and with the adaptive
   step control, against a plain numpy all-pairs implementation of the same forces and step
   (the baseline, same process): agent-steps/s and the ratio;
2. the fraction of wall time spent outside the compiled kernel;
3. simulated person-seconds per wall second at N = 1000 (what a user feels) with the control;
4. the step time with each effect switched off, relative to all on (N = 1000);
5. JuPedSim's SocialForceModel on the same room when ``jupedsim`` is importable (optional).

``--route``: the geodesic route field (effect ``geodesic``, discrete/routing.py) on the Wuppertal
entrance: its cost and its direction error against a 1.25 cm reference grid per grid spacing,
and the kernel's step time with the effect on relative to off (same room, same people).

Usage: ``python3 benchmarks/social_force.py [--quick | --accuracy | --route]``. The machine may be shared: read ratios,
not absolute numbers.
"""
from __future__ import annotations

import argparse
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

from discrete import social_force as sf  # noqa: E402

A, B, K, KAPPA, M, TAU = 2000.0, 0.08, 1.2e5, 2.4e5, 80.0, 0.5


def room(n: int) -> dict:
    side = max(5.0, math.sqrt(n))
    return dict(room_width=side, room_depth=side)


def kernel_rate(n: int, sim_s: float, **kw) -> dict:
    sf.run(n_pedestrians=min(n, 20), duration=0.05, seed=0, shells=False, **{**room(min(n, 20)), **kw})  # compile/load
    res = sf.run(n_pedestrians=n, duration=sim_s, seed=1, shells=False, stop_when_empty=False, **room(n), **kw)
    d = res.diagnostics
    loop = d["wall_time_s"] - d["setup_time_s"]
    return dict(rate=d["agent_steps"] / loop, kernel_rate=d["agent_steps"] / d["kernel_time_s"],
                outside=d["outside_kernel_fraction"], steps=d["steps"], dt_mean=d["dt_mean_s"],
                person_s_per_s=d["person_seconds"] / loop, wall=loop)


def numpy_all_pairs_rate(n: int, steps: int) -> float:
    """Plain numpy O(N^2) implementation of the same forces (pairs and the four walls) and the
    same semi-implicit step, dt = 0.01 s: agent-steps per second."""
    side = max(5.0, math.sqrt(n))
    res = sf.run(n_pedestrians=n, duration=1e-3, seed=1, shells=False, **room(n))  # same start positions
    x = res.final[["x", "y"]].to_numpy().copy()
    r = res.final["r"].to_numpy()
    v = np.zeros_like(x)
    walls = np.array([[0, 0, side, 0], [side, 0, side, side], [side, side, 0, side], [0, side, 0, 0]], float)
    door = np.array([side, side / 2])
    dt = 0.01
    rr = r[:, None] + r[None, :]
    t0 = time.perf_counter()
    blk = 500  # rows per block: bounded memory at N = 5000
    for _ in range(steps):
        f = np.zeros_like(x)
        for b0 in range(0, n, blk):
            sl = slice(b0, min(n, b0 + blk))
            d = x[sl, None, :] - x[None, :, :]
            dist = np.sqrt((d ** 2).sum(-1))
            rows = np.arange(sl.start, sl.stop)
            dist[rows - sl.start, rows] = np.inf
            nvec = d / dist[..., None]
            g = rr[sl] - dist
            gp = np.maximum(g, 0.0)
            fn = A * np.exp(g / B) + K * gp
            tvec = np.stack([-nvec[..., 1], nvec[..., 0]], -1)
            dvt = ((v[None, :, :] - v[sl, None, :]) * tvec).sum(-1)
            f[sl] = (fn[..., None] * nvec + (KAPPA * gp * dvt)[..., None] * tvec).sum(1)
        for x1, y1, x2, y2 in walls:
            e = np.array([x2 - x1, y2 - y1])
            s = np.clip(((x - [x1, y1]) @ e) / (e @ e), 0, 1)
            q = np.array([x1, y1]) + s[:, None] * e
            dw = x - q
            dd = np.hypot(dw[:, 0], dw[:, 1])
            nw = dw / dd[:, None]
            gw = r - dd
            gwp = np.maximum(gw, 0)
            tw = np.stack([-nw[:, 1], nw[:, 0]], -1)
            f += (A * np.exp(gw / B) + K * gwp)[:, None] * nw - (KAPPA * gwp * (v * tw).sum(1))[:, None] * tw
        e = door - x
        e /= np.hypot(e[:, 0], e[:, 1])[:, None]
        v = v + dt * ((1.0 * e - v) / TAU + f / M)
        x = x + dt * v
    return n * steps / (time.perf_counter() - t0)


def effects_off(n: int, sim_s: float, repeats: int = 3) -> list[tuple[str, float]]:
    """Kernel time per agent-step of each effect mask relative to the 4 default effects, at a
    fixed dt = 0.01 s (same steps for every mask); masks interleaved, best of ``repeats``."""
    masks = {"all on (4 default effects)": list(sf.DEFAULT_EFFECTS),
             "+ fluctuations": list(sf.DEFAULT_EFFECTS) + ["fluctuations"],
             "+ anisotropy": list(sf.DEFAULT_EFFECTS) + ["anisotropy"],
             "+ elliptical": list(sf.DEFAULT_EFFECTS) + ["elliptical"],
             "+ anisotropy + elliptical": list(sf.DEFAULT_EFFECTS) + ["anisotropy", "elliptical"]}
    for off in ("repulsion", "body_force", "friction", "walls"):
        masks[f"- {off}"] = [e for e in sf.DEFAULT_EFFECTS if e != off]
    masks["repulsion only"] = ["repulsion"]
    for eff in masks.values():
        sf.run(n_pedestrians=10, duration=0.05, seed=0, shells=False, effects=eff)  # compile/load
    best = {k: np.inf for k in masks}
    for _ in range(repeats):
        for name, eff in masks.items():
            res = sf.run(n_pedestrians=n, duration=sim_s, seed=1, shells=False, stop_when_empty=False,
                         effects=eff, dt_fixed=0.01, **room(n))
            d = res.diagnostics
            best[name] = min(best[name], d["kernel_time_s"] / d["agent_steps"])
    base = best["all on (4 default effects)"]
    return [(k, v / base) for k, v in best.items()]


def jupedsim_rate(n: int, sim_s: float) -> float | None:
    try:
        import jupedsim as jps
        import shapely
    except ImportError:
        return None
    side = max(5.0, math.sqrt(n))
    area = shapely.union(shapely.box(0, 0, side, side), shapely.box(side, side / 2 - 0.5, side + 1.0, side / 2 + 0.5))
    sim = jps.Simulation(model=jps.SocialForceModel(body_force=K, friction=0.0), geometry=area, dt=0.01)
    exit_id = sim.add_exit_stage(shapely.box(side + 0.5, side / 2 - 0.5, side + 1.0, side / 2 + 0.5))
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    pos = jps.distribute_by_number(polygon=shapely.box(0, 0, side, side), number_of_agents=n, distance_to_agents=0.6,
                                   distance_to_polygon=0.35, seed=1)
    for p in pos:
        sim.add_agent(jps.SocialForceModelAgentParameters(journey_id=journey, stage_id=exit_id, position=p,
                                                          orientation=(1.0, 0.0), desired_speed=1.0, radius=0.3))
    steps = int(sim_s / 0.01)
    t0 = time.perf_counter()
    agent_steps = 0
    for _ in range(steps):
        agent_steps += sim.agent_count()
        sim.iterate()
    return agent_steps / (time.perf_counter() - t0)


def accuracy_table(v0: float, seeds: int, configs: list[dict]) -> None:
    """Evacuation time of 200 people (1 m door) and flow against the step control and cut-off:
    mean over ``seeds`` seeds, relative to the finest setting, with wall time per run."""
    rows = []
    for cfg in configs:
        T, J, W, dt = [], [], [], []
        for s in range(seeds):
            try:
                res = sf.run(n_pedestrians=200, door_width=1.0, desired_speed=v0, duration=600.0, seed=100 + s,
                             shells=False, **cfg)
            except FloatingPointError:  # a blow-up (fixed steps above the stability limit)
                T.append(np.nan), J.append(np.nan), W.append(np.nan), dt.append(np.nan)
                continue
            t = res.exit_times
            T.append(t[-1] if t.size == 200 else np.nan)
            J.append((t.size - 1) / (t[-1] - t[0]))
            W.append(res.diagnostics["wall_time_s"])
            dt.append(res.diagnostics["dt_mean_s"])
        rows.append((cfg, np.mean(T), np.std(T, ddof=1) if seeds > 1 else np.nan, np.mean(J), np.mean(W), np.mean(dt)))
    ref = rows[0]
    print(f"\n# accuracy vs cost, v0 = {v0} m/s, 200 people, 1 m door, {seeds} seeds (first row = reference)")
    print(f"{'setting':<44} {'T_evac (s)':>10} {'sd':>6} {'dT/T':>7} {'J (1/s)':>8} {'dJ/J':>7} {'mean dt':>8} {'wall (s)':>8}")
    for cfg, T, sd, J, W, dt in rows:
        name = ", ".join(f"{k}={v}" for k, v in cfg.items()) or "defaults"
        print(f"{name:<44} {T:>10.1f} {sd:>6.1f} {T / ref[1] - 1:>+7.1%} {J:>8.3f} {J / ref[3] - 1:>+7.1%} {dt:>8.4f} {W:>8.1f}")


def route_table(spacings=(0.2, 0.1, 0.05, 0.025), reference: float = 0.0125, repeats: int = 3) -> None:
    """Cost and accuracy of the route field per grid spacing (Wuppertal entrance, clearance 0.15 m):
    best-of-``repeats`` build time, the median and 99th percentile angle between its directions
    and the reference grid's on a 2 cm sample of the walkable area, and the kernel with the
    effect on against off (a 400-person random crowd in the same room, 3 s)."""
    from discrete import routing

    w, b, L, back = 2.8, 0.25, 1.1, 7.0
    walls = np.array([[-w, back, w, back], [-w, 0, -w, back], [w, 0, w, back], [-w, 0, -b, 0], [b, 0, w, 0],
                      [-b, 0, -b, -L], [b, 0, b, -L]], float)
    door, out, clear = ((-b, -L), (b, -L)), (0.0, -1.0), 0.15
    ref = routing.geodesic_field(walls, door, out, clearance=clear, spacing=reference)
    g = np.arange(-2.6, 2.6, 0.02)
    X, Y = np.meshgrid(g, np.arange(-1.05, 6.8, 0.02))
    p = np.column_stack([X.ravel(), Y.ravel()])
    p = p[((p[:, 1] >= 0) | (np.abs(p[:, 0]) < b)) & (routing.wall_distance(p[:, 0], p[:, 1], walls) >= clear + 0.03)]
    e_ref = ref.direction_at(p)
    print(f"\n# route field, Wuppertal entrance (clearance {clear} m), against a {reference} m grid, {len(p)} points")
    print(f"{'spacing (m)':>11} {'cells':>8} {'build (s)':>10} {'median angle':>13} {'p99 angle':>10} {'max |dT| (m)':>12}")
    for h in spacings:
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            f = routing.geodesic_field(walls, door, out, clearance=clear, spacing=h)
            best = min(best, time.perf_counter() - t0)
        e = f.direction_at(p)
        ang = np.degrees(np.arccos(np.clip(np.sum(e * e_ref, axis=1), -1, 1)))
        dT = np.abs(f.distance_at(p) - ref.distance_at(p))
        print(f"{h:>11.4g} {f.T.size:>8d} {best:>10.3f} {np.median(ang):>12.2f}° {np.quantile(ang, 0.99):>9.1f}° "
              f"{dT.max():>12.3f}")
    # the kernel's cost of the effect: same people, same room, on against off
    walls_l = [list(r) for r in walls]
    rates = {}
    for geo_on in (False, True):
        eff = list(sf.DEFAULT_EFFECTS) + (["geodesic"] if geo_on else [])
        kw = dict(n_pedestrians=90, walls=walls_l, door=door, desired_speed=1.3, duration=3.0, shells=False,
                  effects=eff, spawn=[(-2.6, 0.3), (2.6, 0.3), (2.6, 6.8), (-2.6, 6.8)], diameter_min=0.36,
                  diameter_max=0.5, seed=1)
        sf.run(**dict(kw, duration=0.1))  # compile
        best = np.inf
        for _ in range(repeats):
            r = sf.run(**kw)
            best = min(best, r.diagnostics["kernel_time_s"] / max(r.diagnostics["agent_steps"], 1))
        rates[geo_on] = best
    print(f"kernel time per agent-step with geodesic / without (90 people, best of {repeats}): "
          f"{rates[True] / rates[False]:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--accuracy", action="store_true", help="print the accuracy-versus-cost tables instead")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per setting of --accuracy")
    ap.add_argument("--route", action="store_true", help="the geodesic route field's cost and accuracy per spacing")
    args = ap.parse_args(argv)
    if args.route:
        route_table()
        return 0
    if args.accuracy:
        fine = dict(dt_max=0.005, dt_safety=0.25, max_displacement=0.01)
        configs = [fine, dict(dt_max=0.01, dt_safety=0.5, max_displacement=0.02), {},
                   dict(dt_max=0.04, dt_safety=0.9, max_displacement=0.06), dict(dt_fixed=0.01),
                   dict(cutoff=1.0), dict(cutoff=3.0)]
        accuracy_table(1.0, args.seeds, configs)
        accuracy_table(5.0, max(2, args.seeds - 1), [fine, {}, dict(dt_safety=0.9), dict(dt_fixed=0.005)])
        return 0
    sim = 2.0 if args.quick else 5.0
    print("# social-force benchmark (single thread; machine may be shared: read the ratios)")
    print(f"{'N':>6} {'numpy all-pairs':>16} {'kernel dt=0.01':>15} {'ratio':>7} {'adaptive':>10} "
          f"{'mean dt':>8} {'outside kernel':>15}")
    rows = {}
    for n in (200, 1000, 5000):
        base = numpy_all_pairs_rate(n, {200: 50, 1000: 6, 5000: 1}[n])
        fix = kernel_rate(n, sim, dt_fixed=0.01)
        ada = kernel_rate(n, sim)
        rows[n] = (fix, ada)
        print(f"{n:>6} {base:>16.3g} {fix['rate']:>15.3g} {fix['rate'] / base:>7.0f} {ada['rate']:>10.3g} "
              f"{ada['dt_mean']:>8.4f} {fix['outside']:>14.1%}")
    r200, r5000 = rows[200][0]["kernel_rate"], rows[5000][0]["kernel_rate"]
    print(f"cost per agent-step at N=5000 / N=200 (1 = linear in N): {r200 / r5000:.2f}")
    ada = rows[1000][1]
    print(f"N=1000, adaptive step: {ada['person_s_per_s']:.3g} simulated person-seconds per wall second "
          f"(JuPedSim measured ~2.1e3 at dt=0.01 in the notes)")
    print("\n# effects off (N=1000, dt=0.01): kernel time per agent-step relative to the 4 default effects")
    for name, rel in effects_off(1000, sim):
        print(f"  {name:<28} {rel:6.2f}")
    j = jupedsim_rate(1000, 2.0)
    if j is None:
        print("\nJuPedSim: not installed (optional; pip install 'jupedsim==1.4.*' in a throwaway venv)")
    else:
        print(f"\nJuPedSim SocialForceModel N=1000 (friction 0: its wall friction has the wrong sign): {j:.3g} agent-steps/s; "
              f"ours / JuPedSim = {rows[1000][0]['rate'] / j:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
