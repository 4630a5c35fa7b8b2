"""``egress replay``: the cost of a 150-person record, and the crowd in rooms it was never fitted to.

Part 1, cost. CPU seconds (the machine is shared: CPU, not wall, is the comparable figure) of the
whole ``egress replay`` command on a synthetic 150-person record (a 6 m x 8 m waiting area before
a 1.2 m bottleneck, 100 people present at the start and 50 entering from the back, about 100 s),
in a fresh process with the numba kernels compiling (an empty cache) and with them cached, and
in this process; the baseline is the shipped replay scene ``egress run wuppertal_040`` (75
people) run in this process, printed as a ratio per simulated person-second.

Part 2, rooms the crowd was never fitted to (issue 27 item 5: the fit uses the three shipped
rooms only): PedPy's Vadere demo (tests/data/pedpy_demo: 20 people simulated by Vadere, a 1 m
gap), a JuPedSim room (20 collision-free-speed agents through a 1 m door, docs/own-data.md §5)
and, with ``--pathfinder FILE --pathfinder-area WKT-FILE``, PedPy's Pathfinder demo (150 people;
not shipped, the room drawn from its trajectories). Per room, over ``--seeds`` seeds: capacity
error, mean |dN(t)| / N, people passing simulated / recorded, largest pair overlap, largest force;
mean and standard deviation over the seeds. The "measured" records here are other simulators'
crowds, not people.

Run: ``nice -n 10 python3 benchmarks/replay.py [--seeds 5]`` (a few minutes); the tables are
copied into docs/own-data.md (section 10).
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
# Run as a script, this directory comes first on sys.path and benchmarks/continuum.py would shadow
# the continuum package: take it off
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(ROOT))
DEMO = ROOT / "tests" / "data" / "pedpy_demo"
ROOM_150 = "POLYGON ((-3 -8, 3 -8, 3 0, 0.6 0, 0.6 1, -0.6 1, -0.6 0, -3 0, -3 -8))"


def synthetic_150(path: Path, *, fps: float = 10.0, seed: int = 1) -> None:
    """A 150-person record in PeTrack text: straight walks to the bottleneck, passages queued at
    0.55 s (1.8 /s), on at 1.2 m/s past the line y = 0."""
    rng = np.random.default_rng(seed)
    rows = []
    t_free = 0.0
    starts = [(rng.uniform(-2.6, 2.6), rng.uniform(-7.6, -0.8), 0.0) for _ in range(100)]
    starts += [(rng.uniform(-2.6, 2.6), -7.6, float(rng.uniform(5, 60))) for _ in range(50)]
    order = sorted(range(150), key=lambda i: (starts[i][2] + np.hypot(*starts[i][:2]) / 1.2))
    for i in order:
        x0, y0, t_in = starts[i]
        goal = np.array([x0 / 6, 0.0])
        t_arr = t_in + np.hypot(x0 - goal[0], y0) / 1.2
        t_p = max(t_arr, t_free + 0.55)
        t_free = t_p
        f = np.arange(int(np.ceil(t_in * fps)), int((t_p + 1.2) * fps) + 1)
        t = f / fps
        a = np.clip((t - t_in) / (t_p - t_in), 0, 1)[:, None]
        pts = np.array([x0, y0]) + a * (goal - np.array([x0, y0]))
        pts[:, 1] += np.clip(t - t_p, 0, None) * 1.2
        rows.append(pd.DataFrame({"id": i + 1, "frame": f, "x": pts[:, 0], "y": pts[:, 1]}))
    df = pd.concat(rows)
    path.write_text(f"# framerate: {fps:g}\n# id frame x/m y/m z/m\n" + "".join(
        f"{i} {fr} {x:.4f} {y:.4f} 1.7\n" for i, fr, x, y in df.itertuples(index=False)))


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _replay_argv(tmp: Path, out: str) -> list[str]:
    return ["replay", str(tmp / "r150.txt"), "--exit-line=-0.6,0,0.6,0", "--walkable-area", ROOM_150,
            "--out", str(tmp / out), "--quiet", "--seed", "1"]


def cost(tmp: Path) -> None:
    """Part 1 of the module docstring."""
    from comparison.commands.main import main
    from comparison.pipeline.store import read_record

    synthetic_150(tmp / "r150.txt")
    rows = []
    for label, cache in (("fresh process, kernels compiling", tmp / "numba-empty"),
                         ("fresh process, kernels cached", None)):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        if cache is not None:
            env["NUMBA_CACHE_DIR"] = str(cache)
        c0, w0 = _cpu_children(), time.perf_counter()
        subprocess.run([sys.executable, "-m", "comparison.commands.main", *_replay_argv(tmp, f"p{len(rows)}")],
                       env=env, check=True, stdout=subprocess.DEVNULL)
        rows.append((label, _cpu_children() - c0, time.perf_counter() - w0))
    c0, w0 = time.process_time(), time.perf_counter()
    assert main(_replay_argv(tmp, "in")) == 0
    rows.append(("this process (imports done, kernels cached)", time.process_time() - c0, time.perf_counter() - w0))
    rec = read_record(tmp / "in")["summary"]
    c0 = time.process_time()
    assert main(["run", "wuppertal_040", "--out", str(tmp / "w040"), "--quiet", "--seed", "1"]) == 0
    base_cpu = time.process_time() - c0
    base = read_record(tmp / "w040")["summary"]
    print("\n## Cost of a 150-person replay (CPU s; the machine is shared)\n")
    print("| run | CPU s | wall s |\n|---|---|---|")
    for label, cpu, wall in rows:
        print(f"| {label} | {cpu:.1f} | {wall:.1f} |")
    print(f"\nsimulation alone: {rec['simulation_cpu_s']:.2f} CPU s for 150 people "
          f"({rec['replay_n_sim']} passed); baseline `egress run wuppertal_040` (75 people, the whole command in this "
          f"process) {base_cpu:.2f} CPU s ({base['replay_n_sim']} passed); ratio of the whole commands in this process "
          f"(150-person replay / baseline): {rows[-1][1] / base_cpu:.1f}")


def rooms(tmp: Path, seeds: int, pathfinder: str | None, pathfinder_area: str | None) -> None:
    from comparison.commands.replay import replay_file

    cases = [("PedPy Vadere demo (20, Vadere OSM)", dict(path=DEMO / "vadere_bottleneck" / "postvis.traj",
                                                         exit_line=(3.5, 3, 4.5, 3), fps=10.0))]
    room = _jupedsim_room(tmp)
    if room is not None:
        cases.append(("JuPedSim room (20, CFSM)", dict(path=room, exit_line=(5, 2, 5, 3))))
    if pathfinder:
        cases.append(("PedPy Pathfinder demo (150)", dict(path=Path(pathfinder), exit_line=(-0.75, -0.6, -0.75, 0.6),
                                                          walkable_area=pathfinder_area)))
    print(f"\n## Rooms the crowd was never fitted to ({seeds} seeds, mean ± sd)\n")
    print("| record | capacity measured (1/s) | capacity error | mean abs dN / N | passing sim / record | "
          "largest overlap (m) | largest force (kN) | CPU s per replay |\n|---|---|---|---|---|---|---|---|")
    for label, kw in cases:
        rs = []
        for s in range(seeds):
            c0 = time.process_time()
            r = replay_file(seed=1000 + s, **kw)
            rs.append(dict(r.summary, cpu=time.process_time() - c0))
        d = pd.DataFrame(rs)

        def ms(col, f=1.0, fmt=".3g"):
            v = d[col].to_numpy(float) * f
            return f"{v.mean():{fmt}} ± {v.std(ddof=1) if len(v) > 1 else 0:{fmt}}"
        print(f"| {label} | {d.replay_capacity_exp.iloc[0]:.3g} | {ms('replay_cap_err', 100, '.0f')} % | "
              f"{ms('replay_nt_rel', 100, '.1f')} % | {d.replay_n_sim.mean():.1f} / {d.replay_n_exp.iloc[0]} | "
              f"{ms('max_overlap_pair_m')} | {ms('max_force_N', 1e-3)} | {d.cpu.mean():.1f} |")
    print(f"\nseeds 1000-{999 + seeds}; python3 benchmarks/replay.py --seeds {seeds}")


def _jupedsim_room(tmp: Path):
    """docs/own-data.md §5's JuPedSim room (None without jupedsim)."""
    try:
        import jupedsim as jps
        import shapely
    except ImportError:
        return None
    path = tmp / "room.sqlite"
    room = shapely.union(shapely.box(0, 0, 5, 5), shapely.box(5, 2, 7, 3))
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=room, dt=0.01,
                         trajectory_writer=jps.SqliteTrajectoryWriter(output_file=path, every_nth_frame=4))
    exit_id = sim.add_exit_stage(shapely.box(6.5, 2, 7, 3))
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    for p in jps.distribute_by_number(polygon=shapely.box(0.5, 0.5, 4.5, 4.5), number_of_agents=20,
                                      distance_to_agents=0.5, distance_to_polygon=0.3, seed=1):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(journey_id=journey, stage_id=exit_id, position=p,
                                                                 desired_speed=1.2, radius=0.2))
    while sim.agent_count() > 0 and sim.elapsed_time() < 60:
        sim.iterate()
    return path


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--pathfinder", default=None)
    ap.add_argument("--pathfinder-area", default=None)
    ap.add_argument("--skip-cost", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if not a.skip_cost:
            cost(Path(d))
        rooms(Path(d), a.seeds, a.pathfinder, a.pathfinder_area)
