"""Hopper speed: particle-steps/s of the full loop against bare ``space.step`` on the same space.

The full loop (:class:`discrete.hopper._Loop`) is stepping plus the batch read-out every
``check_every`` steps, exit detection, re-injection, the invariant checks, clog detection, shell
counting and transitions (ShellRecorder) and the contact overlaps at every sample. The bare rate is
``space.step(dt)`` in a Python loop on the same space, in windows alternating with full-loop
windows in the same process (:func:`compare`), so the ratio is what counts on a loaded machine.
On a shared machine other processes' time slices land in some windows: the fastest window of each
kind estimates the undisturbed rate. (Process CPU time was tried and is not better here: on this VM
the CPU-time clock itself costs ~20 us a call after a step and inflates the loop's share.) Also: spatial hash versus AABB tree, the step rate with friction and
restitution on and off, and loop options (unclogging off, no shell recording, check_every).

    python3 benchmarks/hopper.py            # N = 500, 2000, 5000
    python3 benchmarks/hopper.py --quick    # N = 500, 2000, fewer windows
    python3 benchmarks/hopper.py --only effects --only index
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


def _full(p, hop, rng, steps: int, geo=None) -> tuple[float, object]:
    """Wall time of ``steps`` steps of the full loop (tables excluded) and the shell geometry."""
    from discrete.extraction import ShellRecorder

    q = dict(p, duration=steps * p["dt"], transient=0.0, record_shells=p["record_shells"] and geo is None)
    loop = hp._Loop(hop, q, rng, hp._no_progress, time.perf_counter())  # set-up not timed
    if geo is not None and p["record_shells"]:
        loop.rec = ShellRecorder(geo)  # reuse the shell areas (their quadrature is set-up)
    # the tables are assembled once per run (DataFrames): timed apart, not part of the per-step loop
    t_tables = [0.0]
    assemble = loop._result

    def timed_result(t_end):
        t1 = time.perf_counter()
        out = assemble(t_end)
        t_tables[0] = time.perf_counter() - t1
        return out

    loop._result = timed_result
    t0 = time.perf_counter()
    res = loop.run()
    wall = time.perf_counter() - t0 - t_tables[0]
    assert res.diagnostics["balance"] == 0 and res.diagnostics["n_outside"] == 0
    return wall, (loop.rec.geometry if loop.rec is not None else geo)


def _bare_wall(space, steps: int, dt: float) -> float:
    step = space.step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(dt)
    return time.perf_counter() - t0


def compare(n: int, reps: int, warm: int, effects=None, window: int = 100, **keys) -> dict:
    """Alternate short windows of bare ``space.step`` and of the full loop on the same space.

    The warm-up runs the full loop, so the pile flows and is stationary. A bare window lets its
    exits fall freely below the orifice (cheaper than re-entering the pile: a conservative baseline;
    short windows keep that small); the next full-loop window re-injects them at its first read-out.
    The machine is shared: other processes' time slices land in some windows, so the *fastest*
    window of each kind is the estimate of the undisturbed rate (the median is printed too).
    """
    p, hop, rng = _setup(n, effects, **keys)
    dt = p["dt"]
    _, geo = _full(p, hop, rng, warm)
    bare, full = [], []
    for _ in range(reps):
        bare.append(_bare_wall(hop.space, window, dt))
        full.append(_full(p, hop, rng, window, geo)[0])
    bare, full = np.array(bare), np.array(full)
    return {"n": n, "bare": window * n / bare.min(), "full": window * n / full.min(),
            "ratio": bare.min() / full.min(), "ratio_median": float(np.median(bare) / np.median(full))}


def _bare_pair(n: int, setups: list[dict], reps: int, warm: int, window: int = 100) -> list[float]:
    """Bare particle-steps/s of several set-ups: alternating windows, fastest window of each.

    Each set-up is warmed up by the full loop (stationary pile); after each bare window a short
    untimed full-loop window re-injects the disks that fell out."""
    runs = []
    for kw in setups:
        kw = dict(kw)
        effects = kw.pop("effects", None)
        p, hop, rng = _setup(n, effects, record_shells=False, **kw)
        _full(p, hop, rng, warm)
        runs.append((p, hop, rng, []))
    for _ in range(reps):
        for p, hop, rng, walls in runs:
            walls.append(_bare_wall(hop.space, window, p["dt"]))
            _full(p, hop, rng, 20)
    return [window * n / min(w) for *_, w in runs]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=("loop", "index", "effects", "options"), action="append",
                    help="run only these parts (repeatable)")
    args = ap.parse_args(argv)
    parts = set(args.only or ("loop", "index", "effects", "options"))
    sizes = (500, 2000) if args.quick else (500, 2000, 5000)
    reps = {500: 20, 2000: 12, 5000: 8}  # 100-step windows of each kind
    if args.quick:
        reps = {k: v // 2 for k, v in reps.items()}
    warm = 1000  # the initial lattice compacts and starts to flow: steady cost per step after ~10 time units
    print("machine shared and loaded: absolute rates are noisy, ratios are measured in one process\n")
    if "loop" in parts:
        _loop_table(sizes, reps, warm)
    if "index" in parts:
        _index_table(sizes, reps, warm)
    n = 2000 if not args.quick else 500
    if "effects" in parts:
        _effects_table(n, reps, warm)
    if "options" in parts:
        _options_table(n, reps, warm)


def _loop_table(sizes, reps, warm) -> None:
    print("full loop vs bare space.step (D = 6, dt = 0.01, check_every = 5, dt_s = 0.25, default effects)")
    print("  alternating 100-step windows of bare space.step and of the full loop on the same space;")
    print("  rates from the fastest window of each kind (median ratio alongside)")
    print(f"{'N':>6} {'bare M p-s/s':>13} {'full M p-s/s':>13} {'full/bare':>10} {'(median)':>9}")
    for n in sizes:
        r = compare(n, reps[n], warm)
        print(f"{n:>6} {r['bare'] / 1e6:>13.3f} {r['full'] / 1e6:>13.3f} {r['ratio']:>10.3f} {r['ratio_median']:>9.3f}")


def _index_table(sizes, reps, warm) -> None:
    print("\nspatial index: bare stepping, hash / tree (alternating 100-step windows, fastest of each)")
    print(f"{'N':>6} {'tree M p-s/s':>13} {'hash M p-s/s':>13} {'hash/tree':>10}")
    for n in sizes:
        t, h = _bare_pair(n, [dict(spatial_index="tree"), dict(spatial_index="hash")], reps[n], warm)
        print(f"{n:>6} {t / 1e6:>13.3f} {h / 1e6:>13.3f} {h / t:>10.3f}")


def _effects_table(n, reps, warm) -> None:
    print(f"\neffects at N = {n}: bare step rate with the material effect on / off (same windows; the")
    print("  dynamics differ too: friction and bounces change the contacts, not only the solver's work)")
    base = ["polydispersity", "reinjection"]
    for eff, key in (("friction", dict(friction=0.5)), ("restitution", dict(restitution=0.5))):
        off, on = _bare_pair(n, [dict(effects=base), dict(effects=base + [eff], **key)], reps[n], warm)
        print(f"  {eff:<12} on/off step rate = {on / off:.3f}")


def _options_table(n, reps, warm) -> None:
    print(f"\nloop options at N = {n}: full-loop rate relative to the bare rate")
    for label, effects, keys in (("default effects", None, {}),
                                 ("unclogging off", ["polydispersity", "restitution", "reinjection"], {}),
                                 ("no shell recording", None, dict(record_shells=False)),
                                 ("check_every = 10", None, dict(check_every=10))):
        r = compare(n, reps[n], warm, effects, **keys)
        print(f"  {label:<20} full/bare = {r['ratio']:.3f} (median {r['ratio_median']:.3f})")


if __name__ == "__main__":
    main()
