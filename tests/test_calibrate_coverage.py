"""Slow: coverage of the profile-likelihood intervals of fit_p over replicates (nominal 95 %)."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from comparison.calibrate import fit_p
from comparison.calibrate.synthetic import binomial_transitions

TRUE = {"beta": 3.0, "gamma": 0.4, "epsilon": 0.01}


def _covered(f, name, v):
    c = f.ci[name]
    if c is None:
        return True  # unidentified: the whole range
    lo, hi = c
    return (lo is None or lo <= v) and (hi is None or v <= hi)


def coverage(fits):
    out = {}
    for name, v in TRUE.items():
        hits = np.array([_covered(f, name, v) for f in fits])
        ident = np.array([f.identified[name] for f in fits])
        out[name] = {"coverage": float(hits.mean()), "identified": float(ident.mean()), "n": len(fits)}
    return out


@pytest.mark.slow
def test_coverage_synthetic_binomial():
    fits = [fit_p(binomial_transitions(20_000, **TRUE, r0=3.0, n_shells=10, rho_range=(0.7, 1.0), seed=1000 + i),
                  dr=1.0, rho_max=1.0) for i in range(200)]
    cov = coverage(fits)
    print(json.dumps(cov))
    _dump("synthetic", cov)
    # 200 replicates: binomial sd of a 95 % coverage = 1.5 %, so 3 sd = 4.6 %
    for name in TRUE:
        assert abs(cov[name]["coverage"] - 0.95) < 0.046, (name, cov[name])


@pytest.mark.slow
def test_coverage_shell_model():
    from continuum import shell_model as sm

    fits = []
    for i in range(40):
        res = sm.run(r0_over_dr=3.0, steps=2000, seed=2000 + i, record_transitions=True, n_shells=12,
                     initial="jammed", burn_in=100)
        fits.append(fit_p(res.transitions_frame(), dr=1.0, rho_max=1.0))
    cov = coverage(fits)
    print(json.dumps(cov))
    _dump("shell_model", cov)
    # 40 replicates: sd 3.4 %, 3 sd = 10 %
    for name in TRUE:
        assert abs(cov[name]["coverage"] - 0.95) < 0.10, (name, cov[name])


def _dump(key, cov):
    path = os.environ.get("EGRESS_COVERAGE_OUT")
    if path:
        with open(f"{path}.{key}.json", "w") as fh:
            json.dump(cov, fh)
