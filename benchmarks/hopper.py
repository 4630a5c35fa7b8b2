"""Hopper speed: particle-steps/s of the full loop against bare ``space.step`` on the same space.

The full loop (:class:`discrete.hopper._Loop`) is stepping plus the batch read-out every
``check_every`` steps, exit detection, re-injection, the invariant checks, clog detection, shell
counting and transitions (ShellRecorder) and the contact read-out at every sample. The bare rate is
``space.step(dt)`` in a Python loop on the same space, measured before and after the full loop in
the same process (the mean of the two is the baseline), so the ratio is what counts on a loaded
machine. Times are process CPU times (``time.process_time``): on a shared machine, wall time also
counts the other processes' time slices. Also: spatial hash versus AABB tree, and the cost of effects (friction, restitution,
unclogging/clog detection, shell recording) on and off.

    python3 benchmarks/hopper.py            # N = 500, 2000, 5000
    python3 benchmarks/hopper.py --quick    # N = 500, 2000, fewer steps
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from discrete import hopper as hp


def _width(n: int) -> float:
    return max(20.0, round(1.1 * math.sqrt(n)))  # fill height ~ width, as in the notes (section 1.5)


def _setup(n: int, effects=None, **keys):
    p = hp.validate_params(6.0, 1.0, 0, effects, dict(n_particles=n, width=_width(n), **keys))
    rng = np.random.default_rng(0)
    hop = hp._Hopper(p, rng)
    return p, hop, rng


def _bare(hop, steps: int, dt: float) -> float:
    step = hop.space.step
    t0 = time.process_time()
    for _ in range(steps):
        step(dt)
    return steps / (time.process_time() - t0)


def _full(p, hop, rng, steps: int) -> tuple[float, float]:
    """Full-loop step rate and the fraction of its wall time spent inside space.step."""
    q = dict(p, duration=steps * p["dt"], transient=0.0)
    loop = hp._Loop(hop, q, rng, hp._no_progress, time.perf_counter())  # geometry set-up not timed
    loop.time_steps = True
    # the tables are assembled once per run (DataFrames): timed apart, not part of the per-step loop
    t_tables = [0.0]
    assemble = loop._result

    def timed_result(t_end):
        t1 = time.process_time()
        out = assemble(t_end)
        t_tables[0] = time.process_time() - t1
        return out

    loop._result = timed_result
    t0 = time.process_time()
    res = loop.run()
    wall = time.process_time() - t0 - t_tables[0]
    assert res.diagnostics["balance"] == 0 and res.diagnostics["n_outside"] == 0
    return steps / wall, loop.step_wall / wall


def compare(n: int, steps: int, warm: int, effects=None, **keys) -> dict:
    """Bare stepping on a copy of the space and the full loop on the original, from the same state.

    The warm-up runs the full loop, so both start from a flowing, stationary pile; the bare copy
    then drains (its exits fall freely instead of re-entering the pile), which makes it slightly
    cheaper than the loop's state: a conservative baseline. Bare, full, bare again on a second copy.
    """
    p, hop, rng = _setup(n, effects, **keys)
    dt = p["dt"]
    _full(p, hop, rng, warm)  # flowing, with re-injection
    c1 = hop.space.copy()
    b1 = _bare_space(c1, steps, dt)
    full, in_step = _full(p, hop, rng, steps)
    c2 = hop.space.copy()
    b2 = _bare_space(c2, steps, dt)
    bare = 0.5 * (b1 + b2)
    return {"n": n, "bare": bare * n, "full": full * n, "ratio": full / bare, "spread": abs(b1 - b2) / bare,
            "in_step": in_step}


def _bare_space(space, steps: int, dt: float) -> float:
    step = space.step
    t0 = time.process_time()
    for _ in range(steps):
        step(dt)
    return steps / (time.process_time() - t0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    sizes = (500, 2000) if args.quick else (500, 2000, 5000)
    steps = {500: 1500, 2000: 600, 5000: 300}
    if args.quick:
        steps = {k: v // 2 for k, v in steps.items()}
    warm = 1000  # the initial lattice compacts and starts to flow: steady cost per step after ~10 time units
    print("machine shared and loaded: absolute rates are noisy, ratios are measured in one process\n")
    print("full loop vs bare space.step (D = 6, dt = 0.01, check_every = 5, dt_s = 0.25, default effects)")
    print("  full/bare: bare = space.step on copies of the space (same state); in-step: fraction of the")
    print("  full loop's own wall time spent inside space.step (the same states exactly)")
    print(f"{'N':>6} {'bare M p-s/s':>13} {'full M p-s/s':>13} {'full/bare':>10} {'in-step':>8} {'bare drift':>11}")
    for n in sizes:
        r = compare(n, steps[n], warm)
        print(f"{n:>6} {r['bare'] / 1e6:>13.3f} {r['full'] / 1e6:>13.3f} {r['ratio']:>10.3f} "
              f"{r['in_step']:>8.3f} {r['spread']:>10.1%}")

    print("\nspatial index: bare stepping, hash / tree in the same process")
    print(f"{'N':>6} {'tree M p-s/s':>13} {'hash M p-s/s':>13} {'hash/tree':>10}")
    for n in sizes:
        rates = {}
        for idx in ("tree", "hash", "tree", "hash"):
            p, hop, _ = _setup(n, spatial_index=idx)
            _bare(hop, warm, p["dt"])
            rates.setdefault(idx, []).append(_bare(hop, steps[n], p["dt"]) * n)
        t, h = np.mean(rates["tree"]), np.mean(rates["hash"])
        print(f"{n:>6} {t / 1e6:>13.3f} {h / 1e6:>13.3f} {h / t:>10.3f}")

    n = 2000 if not args.quick else 500
    print(f"\neffects at N = {n}: bare stepping with the material effect on / off (same process)")
    for eff, key in (("friction", dict(friction=0.5)), ("restitution", dict(restitution=0.5))):
        rates = {}
        for on in (False, True, False, True):
            effects = ["polydispersity", "reinjection"] + ([eff] if on else [])
            p, hop, _ = _setup(n, effects, **(key if on else {}))
            _bare(hop, warm, p["dt"])
            rates.setdefault(on, []).append(_bare(hop, steps[n], p["dt"]))
        print(f"  {eff:<12} on/off step rate = {np.mean(rates[True]) / np.mean(rates[False]):.3f}")
    print(f"\nloop options at N = {n}: full-loop rate relative to the bare rate")
    for label, effects, keys in (("default effects", None, {}),
                                 ("unclogging off", ["polydispersity", "restitution", "reinjection"], {}),
                                 ("no shell recording", None, dict(record_shells=False)),
                                 ("check_every = 10", None, dict(check_every=10))):
        r = compare(n, steps[n], warm, effects, **keys)
        print(f"  {label:<20} full/bare = {r['ratio']:.3f}, in-step = {r['in_step']:.3f}")


if __name__ == "__main__":
    main()
