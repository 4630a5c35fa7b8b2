"""Benchmark of fit_p: 1e5 and 1e6 transition rows, with and without profile intervals, and where
the time goes (preparation = validation + sufficient statistics, multi-start optimisation,
profiles, bootstrap). Prints seconds and ratios against the baseline measured in the same process:
one evaluation of the binomial log-likelihood over the raw rows with numpy/scipy (the cost a fit
without sufficient statistics would pay per evaluation).

    python benchmarks/calibrate.py [--rows 100000 1000000] [--bootstrap 0]

Target (issue 10): fit_p with profile intervals on 1e6 rows <= 20 s on one core.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from scipy import stats

from comparison.calibrate import fit_p, p_model
from comparison.calibrate.fit import _default_starts, _fit_theta, _profile_intervals, prepare
from comparison.calibrate.synthetic import binomial_transitions


def _t(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--bootstrap", type=int, default=0)
    args = ap.parse_args()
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
