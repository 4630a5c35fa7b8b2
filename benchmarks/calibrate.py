"""Benchmark of the calibration (issues 10, 23). Prints CPU seconds (this process and the sweep's
finished workers) and wall seconds; the machine is shared, so CPU-s is the number to quote.

1. ``units`` (issue 23): :func:`comparison.calibrate.units_fit.fit_units`, the units (lam = v0/v_exit,
   rho_fac) fitted jointly with the law with profile intervals, on 1e6 rows drawn from its observation
   model; target <= 30 s.
2. ``command``: the whole ``egress calibrate hopper --out DIR`` (the scene's default lengths, one
   replicate, this process; ``--sampling-dt measured``, the default: the scene's own ``dt_s`` is
   refused, shorter than the model's step), with where the
   time goes: the discrete run (pymunk stepping), the extraction (the streaming ShellRecorder inside
   the run), storing/reading the run, the measured-units fits (fit_p, the escape laws), the record's
   prediction (law specifications scored held out, units fitted, the shell model on the record's own
   cells: :func:`comparison.calibrate.transfer.record_prediction`), the classic shell model and
   comparison, writing (JSON, CSV, figures, report). Each part is timed by wrapping the function that
   does it; the fractions are of the command's wall total. Target (issue 23): <= 3 min.
3. ``fit``: ``fit_p`` on 1e5 and 1e6 rows with and without profile intervals, and where the time goes,
   against one raw numpy/scipy evaluation of the likelihood (issue 10's target: <= 20 s on 1e6 rows).
4. ``laws``: ``laws.fit_law`` of every escape law on 1e6 rows (issue 14).

    python benchmarks/calibrate.py [--rows 100000 1000000] [--bootstrap 0] [--parts units command fit laws]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# Run as a script, this directory comes first on sys.path and benchmarks/continuum.py would shadow
# the continuum package (the shell model of the command part).
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


from scipy import stats  # noqa: E402

from comparison.calibrate import fit_p, p_model  # noqa: E402
from comparison.calibrate.fit import _default_starts, _fit_theta, _profile_intervals, prepare  # noqa: E402
from comparison.calibrate.synthetic import binomial_transitions  # noqa: E402


def _t(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


class _Timers:
    """Accumulated wall time per part, filled by wrappers installed on module attributes."""

    def __init__(self):
        self.t: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._undo = []

    def wrap(self, owner, name: str, part: str) -> None:
        fn = getattr(owner, name)

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.t[part] = self.t.get(part, 0.0) + time.perf_counter() - t0
                self.calls[part] = self.calls.get(part, 0) + 1

        setattr(owner, name, timed)
        self._undo.append((owner, name, fn))

    def restore(self) -> None:
        for owner, name, fn in reversed(self._undo):
            setattr(owner, name, fn)
        self._undo.clear()


def bench_command(scene: str = "hopper", sampling_dt: str = "measured") -> None:
    """The whole ``egress calibrate SCENE --out DIR --sampling-dt MODE`` in this process, with where
    the time goes (``measured``, the default, adds the pilot and the two re-sampled runs)."""
    import contextlib
    import io
    import tempfile

    import comparison.commands.calibrate as command
    import comparison.calibrate.pipeline as pipeline
    import comparison.pipeline.store as store
    import comparison.runs.sweep as sweep
    import discrete.extraction as extraction
    import discrete.hopper as hopper
    from comparison.commands.main import main as cli_main

    tm = _Timers()
    tm.wrap(sweep, "_run_task", "run + store")
    tm.wrap(hopper, "run", "discrete run (incl. extraction)")
    for meth in ("add", "shells", "transitions"):
        tm.wrap(extraction.ShellRecorder, meth, "extraction")
    tm.wrap(store, "read_run", "read run")
    import comparison.calibrate.transfer as transfer

    tm.wrap(pipeline, "fit_p", "fit")
    tm.wrap(pipeline, "fit_laws", "fit")
    tm.wrap(transfer, "record_prediction", "record prediction")
    tm.wrap(pipeline, "shell_with_fit", "shell model")
    tm.wrap(pipeline, "compare_outflows", "comparison")
    tm.wrap(pipeline, "binned_p", "comparison")
    tm.wrap(command, "write_outputs", "writing")
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "cal"
        t0, c0 = time.perf_counter(), _cpu()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # the command's JSON summary
                rc = cli_main(["calibrate", scene, "--out", str(out), "--quiet", "--sampling-dt", sampling_dt])
        finally:
            tm.restore()
        total, cpu = time.perf_counter() - t0, _cpu() - c0
        cal = json.loads((out / "calibration.json").read_text()) if rc == 0 else {}
    t = tm.t
    ext = t.get("extraction", 0.0)
    parts = [
        ("discrete run (pymunk stepping, exits, feeding)", t.get("discrete run (incl. extraction)", 0.0) - ext),
        ("extraction (ShellRecorder: shells, transitions)", ext),
        ("storing + reading the run", t.get("run + store", 0.0) - t.get("discrete run (incl. extraction)", 0.0)
         + t.get("read run", 0.0)),
        (f"measured-units fits (x{tm.calls.get('fit', 0)}: fit_p, escape laws, sensitivity refits)", t.get("fit", 0.0)),
        ("record prediction (specs held out, units fit, the record's cells)", t.get("record prediction", 0.0)),
        (f"shell model with the fit (x{tm.calls.get('shell model', 0)})", t.get("shell model", 0.0)),
        ("comparison (binned p, outflow comparison)", t.get("comparison", 0.0)),
        ("writing (json, csv, figures, report)", t.get("writing", 0.0)),
    ]
    parts.append(("other (scene, planning, units, json to stdout)", total - sum(v for _, v in parts)))
    ok = ("meets" if cpu <= COMMAND_TARGET_S else "MISSES") if rc == 0 else "refused: no timing against"
    print(f"\negress calibrate {scene} --out DIR --sampling-dt {sampling_dt} (exit {rc}): {cpu:.1f} s CPU ({ok} the "
          f"{COMMAND_TARGET_S:g} s target), {total:.1f} s wall")
    print(f"  {'part':<62s} {'s':>7s} {'fraction':>9s}")
    for name, v in parts:
        print(f"  {name:<62s} {v:7.2f} {v / total:9.1%}")
    if cal:
        rp = cal.get("record_prediction") or {}
        if rp:
            print(f"  headline: '{rp['used']}' on the record's own cells, calibrated = {cal.get('calibrated')}: "
                  + ", ".join(f"{k} {v}" for k, v in rp["fit"]["text"].items()))
        print(f"  units dt = {cal['units']['dt']:.3g}; the measured-units {cal.get('law', 'paper')} law: "
              + ", ".join(f"{k} {v['text']}" for k, v in cal["parameters"].items()))


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the sweep's workers)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


#: issue 23's targets: units + law fitted on 1e6 rows, ``egress calibrate hopper`` (CPU-s)
UNITS_TARGET_S = 30.0
COMMAND_TARGET_S = 180.0


def bench_units(rows: int = 1_000_000) -> None:
    """Issue 23: :func:`comparison.calibrate.units_fit.fit_units` (the units lam, rho_fac fitted jointly with
    the law, 95 % profile intervals of every fitted parameter) on ``rows`` rows drawn from the units
    observation model (:func:`comparison.calibrate.synthetic.units_transitions`), for the law
    specifications the transfer compares. Prints wall and CPU seconds against the 30 s target, and
    where the time goes (grouping the rows, the maximisation, the profiles)."""
    from comparison.calibrate import units_fit as uf
    from comparison.calibrate.synthetic import UNITS_TRUTH, units_transitions

    df = units_transitions(rows, seed=1)
    uf.fit_units(df.head(5000), law="logistic_r0", profile=False)  # warm up
    print(f"\nunits_fit.fit_units on {rows} rows (units + law, profile intervals; target <= {UNITS_TARGET_S:g} s CPU)")
    for law, fu in (("logistic_r0", ("lam", "rho_fac")), ("paper", ("lam",)), ("free", ("lam", "rho_fac")),
                    ("power_r0", ("lam", "rho_fac"))):
        c0, w0 = time.process_time(), time.perf_counter()
        g = uf.prepare_units(df)
        c1 = time.process_time()
        f0 = uf.fit_units(g, law=law, free_units=fu, profile=False)
        c2 = time.process_time()
        f = uf.fit_units(g, law=law, free_units=fu, profile=True)
        c3, w3 = time.process_time(), time.perf_counter()
        cpu = (c1 - c0) + (c3 - c2)  # grouping + one fit with its profiles (f0 only times the maximisation)
        ok = "meets" if cpu <= UNITS_TARGET_S else "MISSES"
        print(f"   {law:12s} + {'+'.join(fu):12s} {cpu:6.2f} s CPU ({ok} the target; wall {w3 - w0 - (c2 - c1):6.2f} s): "
              f"grouping {c1 - c0:5.2f} s ({g.K.size} groups), maximisation {c2 - c1:5.2f} s, with profiles "
              f"{c3 - c2:5.2f} s; lam {f.describe('lam')} (truth {UNITS_TRUTH['lam'] if law == 'logistic_r0' else '-'}), "
              f"{sum(f.identified.values())}/{len(f.identified)} identified")
        del f0


def bench_laws(rows: int = 1_000_000) -> None:
    """Issue 14: ``laws.fit_law`` of every law on ``rows`` synthetic rows with intervals (target <= 20 s
    each), under ``direct`` and ``gap`` (receiving-shell densities drawn from 16 values), and
    ``select_law`` (5 folds + the fits) on the gap rows; ratios against the paper's fit."""
    import numpy as np

    from comparison.calibrate.laws import LAW_NAMES, fit_law, select_law

    df = binomial_transitions(rows, beta=3.0, gamma=0.4, epsilon=0.01, r0=3.0, n_shells=20, rho_range=(0.3, 1.0),
                              seed=1, n_runs=10)
    rng = np.random.default_rng(2)
    gap = df.assign(density_inner=rng.choice(np.linspace(0.0, 0.9, 16), len(df)), area_inner=1e6)
    gap["moved"] = rng.binomial(gap["n"].to_numpy(), p_model(gap["density"], gap["r"], beta=3.0, gamma=0.4,
                                                              epsilon=0.01) * (1 - gap["density_inner"]))
    fit_law("logistic", df.head(2000), dr=1.0, rho_max=1.0, observation="direct")  # warm up
    print(f"\nlaws.fit_law on {rows} rows, with profile intervals (target <= 20 s each)")
    for obs, data in (("direct", df), ("gap", gap)):
        base = None
        for name in LAW_NAMES:
            c0 = time.process_time()
            t, f = _t(lambda: fit_law(name, data, dr=1.0, rho_max=1.0, observation=obs))
            cpu = time.process_time() - c0
            base = base or t
            nid = sum(f.identified.values())
            print(f"   {obs:6s} {name:9s} {t:6.2f} s wall, {cpu:6.2f} s cpu ({t / base:5.2f} x paper), {f.n_params} params, "
                  f"{nid}/{len(f.identified)} identified, loglik {f.loglik:.6g}")
    t, sel = _t(lambda: select_law(gap, dr=1.0, rho_max=1.0, observation="gap"))
    print(f"   select_law (gap, 5 folds x 3 laws + fits with intervals): {t:6.2f} s, selected {sel.law}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--bootstrap", type=int, default=0)
    ap.add_argument("--parts", nargs="+", choices=("units", "command", "fit", "laws"),
                    default=["units", "command", "fit", "laws"])
    args = ap.parse_args()
    if "laws" in args.parts:
        bench_laws(max(args.rows))
    if "units" in args.parts:
        bench_units(max(args.rows))
    if "command" in args.parts:
        # the default only: the shipped scene's own dt_s (--sampling-dt scene) is shorter than the model's
        # step dr / v_exit, so that record is refused after its run (docs/calibration.md, "Bad input")
        bench_command(sampling_dt="measured")
    if "fit" not in args.parts:
        return
    # warm up the compiled kernel
    fit_p(binomial_transitions(2000, seed=0), dr=1.0, rho_max=1.0, profile=False)
    for rows in args.rows:
        for integer in (True, False):
            df = binomial_transitions(rows, beta=3.0, gamma=0.4, epsilon=0.01, r0=3.0, n_shells=20,
                                      rho_range=(0.3, 1.0), seed=1, integer_counts=integer)
            # baseline: one log-likelihood evaluation over the raw rows (numpy/scipy, no aggregation)
            base, _ = _t(lambda: stats.binom.logpmf(df["moved"].to_numpy(), df["n"].to_numpy(),
                                                    p_model(df["density"].to_numpy(), df["r"].to_numpy(),
                                                            beta=3.0, gamma=0.4, epsilon=0.01)).sum())
            t_prep, d = _t(lambda: prepare(df, dr=1.0, rho_max=1.0))
            t_opt, (theta, ll, _, scale) = _t(lambda: _fit_theta(d, _default_starts(d.r_min_over_dr)))
            t_prof, _ = _t(lambda: _profile_intervals(d, theta, ll, scale, None, 3.841458820694124))
            t_all, f = _t(lambda: fit_p(df, dr=1.0, rho_max=1.0, n_bootstrap=args.bootstrap, seed=0))
            kind = "integer counts (exact groups)" if integer else "continuous density (binned)"
            print(f"{rows:>8d} rows, {kind}: {f.n_groups} groups ({f.aggregation})")
            print(f"   fit_p total {t_all:6.2f} s = {t_all / base:7.0f} x one raw numpy evaluation ({base * 1e3:.1f} ms)")
            print(f"   prepare {t_prep:5.2f} s, multi-start {t_opt:5.2f} s, profiles {t_prof:5.2f} s"
                  + (f", bootstrap {args.bootstrap}" if args.bootstrap else ""))
            print(f"   beta {f.describe('beta')}, gamma {f.describe('gamma')}, eps {f.describe('epsilon')}")


if __name__ == "__main__":
    main()
