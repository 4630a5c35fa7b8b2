"""Continuum benchmarks (timings live here, never in tests).

    python benchmarks/continuum.py               # cell-updates/s, 1e3..1e6 cells, every scheme
    python benchmarks/continuum.py --second-order [--quick]   # fused vs reference second order
    python benchmarks/continuum.py --accuracy    # full-scale accuracy-vs-cost study -> DIR

``--second-order``: MUSCL-MC and wb2-MC with SSP-RK2 (and RK3), the fused pipelined kernels
against the single-pass reference kernels and against first-order Godunov, all in one process;
prints M cell-updates/s and the cost ratios godunov/scheme (a full second-order step costs at least
two first-order ones: two stages). Rates by wall time and by thread CPU time (``time.thread_time``:
on a shared, loaded machine the wall time includes waiting for a core).

Throughput: first-order Godunov (Greenshields closed form and the tabulated Weidmann path),
the well-balanced schemes (first order, and second order with SSP-RK2) and MUSCL + SSP-RK2/RK3, each as cell-updates per second of wall time
(one update = one cell advanced by one full time step, all RK stages included), and the ratio
against a plain numpy vectorised Godunov step measured in the same process. numba is warmed up
first; each figure is the best of 3 repeats. Then (also alone with ``--planar``) the cost of
the effect geometric_source: planar vs polar vs channel kernels, ratio planar/polar.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import continuum as C  # noqa: E402
from continuum import kernels as K  # noqa: E402
from continuum.solver import _Stepper  # noqa: E402


def _steps_for(n: int) -> int:
    return max(20, int(2e8 // n) // 10)  # ~2e7 cell-updates per timing


def numpy_rate(n: int) -> float:
    g = C.Grid.polar(1.0, 10.0, n)
    rho = np.full(n, 0.2)
    dt = C.time_step(g, C.greenshields(), C.Scheme())
    inv_A = 1 / g.areas
    steps = max(5, int(2e7 // n) // 10)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            K.numpy_godunov_step(rho, g.widths, inv_A, dt, 0.2)
        best = min(best, time.perf_counter() - t0)
    return n * steps / best


def kernel_rate(n: int, fd, scheme: C.Scheme, geometry: str = "polar", *, reference: bool = False,
                clock=time.perf_counter, rho0: np.ndarray | None = None) -> float:
    if geometry == "polar":
        g = C.Grid.polar(1.0, 10.0, n)
    elif geometry == "planar":
        g = C.Grid.planar(1.0, 10.0, n)
    else:  # converging channel, exponential taper
        g = C.Grid.channel(np.linspace(1.0, 10.0, n + 1), lambda x: 0.5 * np.exp(0.2 * x))
    rho = np.full(n, 0.2 * fd.rho_max) if rho0 is None else rho0.copy()
    rho_in = 0.2 * fd.rho_max if rho0 is None else float(rho0[-1])
    st = _Stepper(g, fd, C.InflowDensity(rho_in), C.FreeExit(), scheme, reference=reference)
    dt = C.time_step(g, fd, scheme)
    steps = _steps_for(n) // (4 if scheme.name != "godunov" else 1)
    st.advance(rho, dt, 2)
    best = np.inf
    for _ in range(3):
        if rho0 is not None:
            rho[:] = rho0  # the branch structure stays that of rho0
        t0 = clock()
        st.advance(rho, dt, steps)
        best = min(best, clock() - t0)
    return n * steps / best


def throughput() -> None:
    C.warmup()
    gs, wd = C.greenshields(), C.weidmann()
    cases = [
        ("godunov (greenshields)", gs, C.Scheme("godunov")),
        ("godunov (weidmann, tabulated)", wd, C.Scheme("godunov")),
        ("wb (greenshields)", gs, C.Scheme("wb")),
        ("muscl-mc-rk2", gs, C.Scheme("muscl", limiter="mc", rk=2)),
        ("muscl-mc-rk3", gs, C.Scheme("muscl", limiter="mc", rk=3)),
        ("wb2-mc-rk2", gs, C.Scheme("wb2", limiter="mc", rk=2)),
    ]
    print(f"{'N':>9} {'numpy godunov':>14} " + " ".join(f"{c[0]:>30}" for c in cases))
    for n in (1_000, 10_000, 100_000, 1_000_000):
        base = numpy_rate(n)
        rates = [kernel_rate(n, fd, sc) for _, fd, sc in cases]
        print(f"{n:>9} {base / 1e6:>11.1f} M/s " +
              " ".join(f"{r / 1e6:>14.1f} M/s ({r / base:>6.1f}x)" for r in rates), flush=True)
    print("M/s = 1e6 cell-updates per second (full time steps); ratio against numpy godunov at the same N")
    planar_vs_polar()
    second_order()


def planar_vs_polar() -> None:
    """The effect geometric_source off (planar) must cost no more than on (polar): separate
    compiled specialisations, no runtime branch. Ratio = planar rate / polar rate (>= 1 expected)."""
    gs = C.greenshields()
    cases = [("godunov", C.Scheme("godunov")), ("muscl-mc-rk2", C.Scheme("muscl", limiter="mc", rk=2)),
             ("muscl-mc-rk3", C.Scheme("muscl", limiter="mc", rk=3))]
    print()
    print("geometric_source off vs on (M/s; ratio planar/polar; channel = exponential taper)")
    print(f"{'N':>9} " + " ".join(f"{name + ' ' + geo:>24}" for name, _ in cases for geo in ("polar", "planar", "channel"))
          + " " + " ".join(f"{name + ' planar/polar':>26}" for name, _ in cases))
    for n in (1_000, 10_000, 100_000, 1_000_000):
        rates = {(name, geo): kernel_rate(n, gs, sc, geo) for name, sc in cases for geo in ("polar", "planar", "channel")}
        print(f"{n:>9} " + " ".join(f"{rates[(name, geo)] / 1e6:>20.1f} M/s" for name, _ in cases
                                     for geo in ("polar", "planar", "channel"))
              + " " + " ".join(f"{rates[(name, 'planar')] / rates[(name, 'polar')]:>26.2f}" for name, _ in cases),
              flush=True)


def second_order(quick: bool = False) -> None:
    """Fused (default) vs reference second-order kernels vs first-order Godunov, same process."""
    C.warmup()
    gs = C.greenshields()
    god = C.Scheme("godunov")
    cases = [("muscl-mc-rk2", C.Scheme("muscl", limiter="mc", rk=2)), ("wb2-mc-rk2", C.Scheme("wb2", limiter="mc", rk=2)),
             ("muscl-mc-rk3", C.Scheme("muscl", limiter="mc", rk=3))]
    for sc in (cases[0][1], cases[1][1], cases[2][1]):  # compile the reference kernels outside the timings
        st = _Stepper(C.Grid.polar(1.0, 2.0, 8), gs, C.InflowDensity(0.2), C.FreeExit(), sc, reference=True)
        st.advance(np.full(8, 0.2), 1e-3, 1)
    ns = (10_000, 1_000_000) if quick else (1_000, 10_000, 100_000, 1_000_000)
    for label, clock in (("wall time", time.perf_counter), ("thread CPU time", time.thread_time)):
        print(f"\nsecond order, polar, Greenshields: M cell-updates/s by {label} (best of 3); "
              "cost ratio = godunov rate / scheme rate")
        print(f"{'N':>9} {'godunov':>9} " + " ".join(f"{name + ' fused':>19} {name + ' ref':>17} {'ratio':>6} "
                                                    f"{'speed-up':>8}" for name, _ in cases))
        for n in ns:
            g_rate = kernel_rate(n, gs, god, clock=clock)
            row = f"{n:>9} {g_rate / 1e6:>9.1f} "
            for name, sc in cases:
                f = kernel_rate(n, gs, sc, clock=clock)
                r = kernel_rate(n, gs, sc, reference=True, clock=clock)
                row += f"{f / 1e6:>19.1f} {r / 1e6:>17.1f} {g_rate / f:>6.2f} {f / r:>7.2f}x "
            print(row, flush=True)
    print("ratio = godunov / fused (>= 2: two stages); speed-up = fused / reference")
    wb2_branches(gs, god)


def wb2_branches(gs, god, n: int = 10_000, reps: int = 25, steps: int = 100) -> None:
    """wb2's fused kernel takes a shorter path in blocks whose cells are all on one branch (the
    table above: all free). Here every branch structure at N = 1e4, with Godunov and MUSCL on the
    same profile, as interleaved short timings (best of ``reps``; on a busy host the rows above
    mix quiet and busy moments, the best of many interleaved timings compares like with like)."""
    x = np.arange(n)
    profiles = {"free (0.2)": np.full(n, 0.2), "jammed (0.8)": np.full(n, 0.8),
                "queue (one switch)": np.where(x < n // 2 + 100, 0.3, 0.8),
                "switch at every cell": np.where(x % 2 == 0, 0.3, 0.8)}
    g = C.Grid.polar(1.0, 10.0, n)
    schemes = {"godunov": god, "muscl": C.Scheme("muscl", limiter="mc", rk=2),
               "wb2 fused": C.Scheme("wb2", limiter="mc", rk=2), "wb2 ref": C.Scheme("wb2", limiter="mc", rk=2)}
    print(f"\nby branch structure, N = {n}, polar, Greenshields, MC RK2: M/s by thread CPU time, best of {reps} "
          f"interleaved timings of {steps} steps; ratio = godunov / wb2 fused")
    for name, rho0 in profiles.items():
        inl = C.InflowDensity(float(rho0[-1]))
        sts = {k: _Stepper(g, gs, inl, C.FreeExit(), sc, reference=(k == "wb2 ref")) for k, sc in schemes.items()}
        dts = {k: C.time_step(g, gs, sc) for k, sc in schemes.items()}
        best = dict.fromkeys(schemes, np.inf)
        for _ in range(reps):
            for k, st in sts.items():
                rho = rho0.copy()
                t0 = time.thread_time()
                st.advance(rho, dts[k], steps)
                best[k] = min(best[k], time.thread_time() - t0)
        r = {k: n * steps / b / 1e6 for k, b in best.items()}
        print(f"{name:>22}: " + "  ".join(f"{k} {v:6.1f}" for k, v in r.items())
              + f"  ratio {r['godunov'] / r['wb2 fused']:4.2f}  wb2/muscl {r['wb2 fused'] / r['muscl']:4.2f}"
              f"  fused/ref {r['wb2 fused'] / r['wb2 ref']:4.2f}x", flush=True)


def accuracy(out: Path, scale: str) -> None:
    import comparison.studies.continuum as S
    from comparison.pipeline.progress import Progress
    from comparison.pipeline.report import markdown_table
    from figures.accuracy_continuum import draw_accuracy

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    table = S.accuracy_table(scale, progress=Progress("accuracy"))
    table.to_csv(out / "accuracy_continuum.csv", index=False)
    orders = S.observed_orders(table)
    cheap = (S.cheapest(table, "steady", [1e-4, 1e-5, 1e-6, 1e-7]),
             S.cheapest(table, "shock", [3e-3, 1e-3, 3e-4, 1e-4]),
             S.cheapest(table, "transient", [1e-4, 1e-5, 1e-6, 1e-7]))
    draw_accuracy(table, out / "accuracy_continuum.png")
    print(markdown_table(table))
    print(markdown_table(orders))
    for c in cheap:
        print(markdown_table(c))
    print(f"wall time {time.perf_counter() - t0:.1f} s; files in {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--accuracy", action="store_true", help="run the accuracy-vs-cost study instead")
    ap.add_argument("--planar", action="store_true", help="only the planar-vs-polar (effect off/on) comparison")
    ap.add_argument("--second-order", action="store_true",
                    help="only fused vs reference second-order kernels vs godunov (same process)")
    ap.add_argument("--quick", action="store_true", help="with --second-order: N = 1e4 and 1e6 only")
    ap.add_argument("--scale", default="full", choices=("quick", "full"))
    ap.add_argument("--out", type=Path, default=Path("bench_out/continuum"))
    a = ap.parse_args()
    if a.accuracy:
        accuracy(a.out, a.scale)
    elif a.planar:
        C.warmup()
        planar_vs_polar()
    elif a.second_order:
        second_order(a.quick)
    else:
        throughput()


if __name__ == "__main__":
    main()
