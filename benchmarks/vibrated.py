"""Vibrated hopper (effect ``vibration``): accuracy versus cost over the time step and the solver
iterations, and the loop's overhead against the unvibrated loop, in the same process.

Quantities against a fine reference (dt = 0.0025, 40 iterations): W of a flowing vibrated silo
(D = 3 d) and the arrest statistics of an intermittent one (D = 2 d: stopped fraction, lapses
> 2, tail exponent alpha with t_min by KS), both frictionless at Gamma = 2, f = 1 (the defaults).
Cost = CPU seconds per simulated time unit relative to the default (dt = 0.01, 10 iterations).
The vibrated loop sets the container's position and velocity before every step (two pymunk
property sets); its overhead is the CPU time of a vibrated run over the same run with A = 0
(static walls).

    python3 benchmarks/vibrated.py           # 3 replicates x 150 time units per setting
    python3 benchmarks/vibrated.py --quick   # 1 x 60
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from comparison.stats import tail_exponent
from comparison.analysis.granular import block_rates, block_se
from comparison.studies.vibrated import VIB_EFFECTS, amplitude
from discrete import hopper as hp

BASE = dict(width=10.0, n_particles=128, record_shells=False, t_clog=2.0, transient=5.0,
            vibration_amplitude=amplitude(2.0, 1.0), vibration_frequency=1.0)
SETTINGS = [("reference", dict(dt=0.0025, iterations=40)), ("default", dict(dt=0.01, iterations=10)),
            ("dt=0.005", dict(dt=0.005, iterations=10)), ("dt=0.015", dict(dt=0.015, iterations=10)),
            ("iterations=5", dict(dt=0.01, iterations=5)), ("iterations=20", dict(dt=0.01, iterations=20))]


def _runs(D: float, setting: dict, reps: int, duration: float, **extra) -> tuple[list, float]:
    out, cpu = [], 0.0
    for r in range(reps):
        c0 = time.process_time()
        res = hp.run(orifice_width=D, duration=duration, seed=100 + r, effects=VIB_EFFECTS,
                     **dict(BASE, **setting, **extra))
        cpu += time.process_time() - c0
        out.append(res)
    return out, cpu / (reps * duration)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    reps, dur = (1, 60.0) if a.quick else (3, 150.0)
    print(f"vibrated hopper, Gamma = 2, f = 1, N = 128, width 10; {reps} x {dur:g} time units per setting")
    print(f"{'setting':>14} {'W(D=3)':>14} {'err %':>7} {'stopped(D=2)':>13} {'lapses>2':>9} {'alpha(D=2)':>16} "
          f"{'max pen':>8} {'cpu/tu':>8} {'cost':>6}")
    rows = []
    for name, s in SETTINGS:
        try:
            fl, cpu = _runs(3.0, s, reps, dur)
        except hp.HopperError as e:  # e.g. dt = 0.02 with the container's speed added to the tunnelling bound
            print(f"{name:>14} refused: {str(e).split(';')[0]}")
            continue
        b = np.concatenate([block_rates(r.exit_times, t_start=5.0, t_end=dur) for r in fl])
        W, se = b.mean(), block_se(b)
        cl, _ = _runs(2.0, s, reps, dur)
        lap = np.concatenate([np.diff(r.exit_times[r.exit_times >= 5.0]) for r in cl])
        stopped = float(np.mean([r.diagnostics["stopped_fraction"] for r in cl]))
        try:
            te = tail_exponent(lap, min_tail=10)
            al = f"{te.alpha:.2f} [{te.ci[0]:.2f},{te.ci[1]:.2f}]"
        except ValueError:
            al = "no fit"
        pen = max(r.diagnostics["max_penetration"] for r in fl + cl)
        rows.append((name, W, se, stopped, int((lap > 2).sum()), al, pen, cpu))
    ref_W = rows[0][1]
    dflt_cpu = next(r[7] for r in rows if r[0] == "default")
    for name, W, se, stopped, n2, al, pen, cpu in rows:
        print(f"{name:>14} {W:8.2f}+-{se:4.2f} {100 * (W / ref_W - 1):+7.1f} {stopped:13.2f} {n2:9d} {al:>16} "
              f"{pen:8.3f} {cpu:8.3f} {cpu / dflt_cpu:6.2f}")
    # overhead of the per-step container update: the same runs with A = 0 take the static path
    _, c_vib = _runs(3.0, dict(dt=0.01, iterations=10), reps, dur)
    _, c_static = _runs(3.0, dict(dt=0.01, iterations=10), reps, dur, vibration_amplitude=0.0)
    print(f"vibrated / static loop CPU per time unit (D = 3, the dynamics differ too): {c_vib / c_static:.2f}")


if __name__ == "__main__":
    main()
