"""Hopper speed: particle-steps/s of the full loop against bare ``space.step`` on the same space.

The full loop (:class:`discrete.hopper._Loop`) is stepping plus the batch read-out every
``check_every`` steps, exit detection, re-injection, the invariant checks, clog detection, shell
counting and transitions (ShellRecorder) and the contact overlaps at every sample. The bare rate is
``space.step(dt)`` in a Python loop on the same space, in windows alternating with full-loop
windows in the same process (:func:`compare`), so the ratio is what counts on a loaded machine.
Times are process CPU times (``time.process_time``): on a shared machine, wall time also counts the
other processes' time slices. Also: spatial hash versus AABB tree, the step rate with friction and
restitution on and off, and loop options (unclogging off, no shell recording, check_every).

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
    return steps / _bare_cpu(hop.space, steps, dt)


def _full(p, hop, rng, steps: int, geo=None) -> tuple[float, float, object]:
    """CPU time of ``steps`` steps of the full loop, the part of it inside space.step, the geometry."""
    from discrete.extraction import ShellRecorder

    q = dict(p, duration=steps * p["dt"], transient=0.0, record_shells=p["record_shells"] and geo is None)
    loop = hp._Loop(hop, q, rng, hp._no_progress, time.perf_counter())  # set-up not timed
    if geo is not None:
        loop.rec = ShellRecorder(geo)  # reuse the shell areas (their quadrature is set-up)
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
    cpu = time.process_time() - t0 - t_tables[0]
    assert res.diagnostics["balance"] == 0 and res.diagnostics["n_outside"] == 0
    return cpu, loop.step_wall, (loop.rec.geometry if loop.rec is not None else geo)


def _bare_cpu(space, steps: int, dt: float) -> float:
    step = space.step
    t0 = time.process_time()
    for _ in range(steps):
        step(dt)
    return time.process_time() - t0


def compare(n: int, steps: int, warm: int, effects=None, window: int = 200, **keys) -> dict:
    """Alternate windows of bare ``space.step`` and of the full loop on the same space.

    The warm-up runs the full loop, so the pile flows and is stationary. A bare window lets the
    window's exits fall freely below the orifice (cheaper than re-entering the pile: a conservative
    baseline; short windows keep that small); the next full-loop window re-injects them at its first
    read-out. Rates are sums over all windows; ``in_step`` is the full loop's CPU share inside
    space.step (the same states exactly).
    """
    p, hop, rng = _setup(n, effects, **keys)
    dt = p["dt"]
    _, _, geo = _full(p, hop, rng, warm)
    reps = max(3, steps // window)
    bare = full = inside = 0.0
    bare_w = []
    for _ in range(reps):
        b = _bare_cpu(hop.space, window, dt)
        bare += b
        bare_w.append(b)
        c, s, _ = _full(p, hop, rng, window, geo)
        full += c
        inside += s
    steps_done = reps * window
    bare_rate, full_rate = steps_done / bare, steps_done / full
    return {"n": n, "bare": bare_rate * n, "full": full_rate * n, "ratio": full_rate / bare_rate,
            "spread": float(np.std(bare_w) / np.mean(bare_w)), "in_step": inside / full}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    sizes = (500, 2000) if args.quick else (500, 2000, 5000)
    steps = {500: 2000, 2000: 1000, 5000: 600}
    if args.quick:
        steps = {k: v // 2 for k, v in steps.items()}
    warm = 1000  # the initial lattice compacts and starts to flow: steady cost per step after ~10 time units
    print("machine shared and loaded: absolute rates are noisy, ratios are measured in one process\n")
    print("full loop vs bare space.step (D = 6, dt = 0.01, check_every = 5, dt_s = 0.25, default effects)")
    print("  full/bare: alternating 200-step windows of bare space.step and of the full loop on the same")
    print("  space; in-step: the full loop's CPU share inside space.step (the same states exactly);")
    print("  spread: relative sd of the bare windows")
    print(f"{'N':>6} {'bare M p-s/s':>13} {'full M p-s/s':>13} {'full/bare':>10} {'in-step':>8} {'spread':>8}")
    for n in sizes:
        r = compare(n, steps[n], warm)
        print(f"{n:>6} {r['bare'] / 1e6:>13.3f} {r['full'] / 1e6:>13.3f} {r['ratio']:>10.3f} "
              f"{r['in_step']:>8.3f} {r['spread']:>8.1%}")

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
