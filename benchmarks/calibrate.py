"""Benchmark of the calibration (issue 10).

1. ``fit_p``: 1e5 and 1e6 transition rows, with and without profile intervals, and where the time
   goes (preparation = validation + sufficient statistics, multi-start optimisation, profiles,
   bootstrap). Prints seconds and ratios against the baseline measured in the same process: one
   evaluation of the binomial log-likelihood over the raw rows with numpy/scipy (the cost a fit
   without sufficient statistics would pay per evaluation).
2. The whole ``egress calibrate scenes/hopper.toml --out DIR`` (the scene's default lengths, one
   replicate, this process), with where the time goes: the discrete run (pymunk stepping), the
   extraction (the streaming ShellRecorder inside the run), storing/reading the run, the fits
   (fit_p with profiles and bootstrap, the sensitivity refits), the shell model with the fit, the
   comparison (binned p, outflow comparison), writing (JSON, CSV, figures, report). Each part is
   timed by wrapping the function that does it; the fractions are of the command's total.

3. The held-out cross-validation of the calibration study (issue 14 §3, quick scale) with where
   the time goes (:func:`bench_heldout`).

    python benchmarks/calibrate.py [--rows 100000 1000000] [--bootstrap 0] [--parts fit command heldout laws]

Target (issue 10): fit_p with profile intervals on 1e6 rows <= 20 s on one core.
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


def bench_command(scene: str = "scenes/hopper.toml", sampling_dt: str = "measured") -> None:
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
    tm.wrap(pipeline, "fit_p", "fit")
    tm.wrap(pipeline, "shell_with_fit", "shell model")
    tm.wrap(pipeline, "compare_outflows", "comparison")
    tm.wrap(pipeline, "binned_p", "comparison")
    tm.wrap(command, "write_outputs", "writing")
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "cal"
        t0 = time.perf_counter()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # the command's JSON summary
                rc = cli_main(["calibrate", scene, "--out", str(out), "--quiet", "--sampling-dt", sampling_dt])
        finally:
            tm.restore()
        total = time.perf_counter() - t0
        cal = json.loads((out / "calibration.json").read_text()) if rc == 0 else {}
    t = tm.t
    ext = t.get("extraction", 0.0)
    parts = [
        ("discrete run (pymunk stepping, exits, feeding)", t.get("discrete run (incl. extraction)", 0.0) - ext),
        ("extraction (ShellRecorder: shells, transitions)", ext),
        ("storing + reading the run", t.get("run + store", 0.0) - t.get("discrete run (incl. extraction)", 0.0)
         + t.get("read run", 0.0)),
        (f"fit (fit_p x{tm.calls.get('fit', 0)}: profiles, bootstrap, sensitivity refits)", t.get("fit", 0.0)),
        (f"shell model with the fit (x{tm.calls.get('shell model', 0)})", t.get("shell model", 0.0)),
        ("comparison (binned p, outflow comparison)", t.get("comparison", 0.0)),
        ("writing (json, csv, figures, report)", t.get("writing", 0.0)),
    ]
    parts.append(("other (scene, planning, units, json to stdout)", total - sum(v for _, v in parts)))
    print(f"\negress calibrate {scene} --out DIR --sampling-dt {sampling_dt} (exit {rc}): {total:.1f} s wall")
    print(f"  {'part':<62s} {'s':>7s} {'fraction':>9s}")
    for name, v in parts:
        print(f"  {name:<62s} {v:7.2f} {v / total:9.1%}")
    if cal:
        print(f"  units dt = {cal['units']['dt']:.3g}, parameters: "
              + ", ".join(f"{k} {v['text']}" for k, v in cal["parameters"].items()))


def bench_heldout(scale: str = "quick") -> None:
    """The held-out cross-validation part of the calibration study (issue 14 §3,
    ``comparison.studies._calibration_heldout.heldout_part`` at ``scale``) with where the time goes:
    the hopper records (pilot + seeds per D), the real rooms' extraction, the law selection on each
    training set, the law fits, the shell model with each law, the comparisons and the diagnostics.
    Baseline, same process: one hopper run of the part's length at D = 4."""
    import tempfile

    import comparison.calibrate.crossval as cv
    import comparison.studies._calibration_heldout as ho
    from comparison.calibrate.pipeline import hopper_record_run

    cfg = ho.HELDOUT[scale]
    base, _ = _t(lambda: hopper_record_run(dict(orifice_width=4.0, duration=cfg["duration"], seed=1,
                                                n_particles=cfg["n"], width=cfg["width"])))
    tm = _Timers()
    tm.wrap(ho, "hopper_crossrecords", "hopper records")
    tm.wrap(ho, "experiment_crossrecord", "real rooms: extraction")
    tm.wrap(cv, "select_law_any", "law selection")
    tm.wrap(cv, "fit_law_any", "law fits")
    tm.wrap(cv, "_shell_runs", "shell model")
    tm.wrap(cv, "compare_outflows", "comparison")
    tm.wrap(cv, "_profile_difference", "comparison")
    tm.wrap(cv, "markov_diagnostic", "diagnostics")
    tm.wrap(cv, "observation_test", "diagnostics")
    tm.wrap(cv, "exit_rule_from_samples", "diagnostics")
    tm.wrap(cv, "gap_capacity_test", "diagnostics")
    with tempfile.TemporaryDirectory() as d:
        try:
            total, _ = _t(lambda: ho.heldout_part(Path(d), scale, 2006, []))
        finally:
            tm.restore()
    print(f"\nheld-out cross-validation ({scale}): {total:.1f} s wall = {total / base:.1f} x one hopper run of "
          f"{cfg['duration']:g} time units at D = 4 ({base:.2f} s)")
    for name, v in sorted(tm.t.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<40s} {v:7.2f} s {v / total:7.1%} ({tm.calls.get(name, 0)} calls)")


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
    ap.add_argument("--parts", nargs="+", choices=("fit", "command", "heldout", "laws"),
                    default=["fit", "command", "heldout", "laws"])
    args = ap.parse_args()
    if "laws" in args.parts:
        bench_laws(max(args.rows))
    if "heldout" in args.parts:
        bench_heldout()
    if "command" in args.parts:
        for mode in ("scene", "measured"):
            bench_command(sampling_dt=mode)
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
