"""Shared by the calibration tests: records made by the cells' shell model (a route independent of
the hopper and of the extraction), and the finite-difference check of a units law's gradient."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.calibrate import cells as cl
from comparison.calibrate import units_fit as uf
from continuum.shell_model import run_cells


def cells_record(r0: float, *, lam: float, seed, steps: int, arrive: int, start: float, name: str, group: str,
                 nc: int = 12) -> cl.CellsRecord:
    """A record of ``run_cells`` with p = 1 and ``lam`` substeps per interval on half-annuli around an
    exit of half-width r0 (dr = 1, rho_max = 1), fed ``arrive`` per interval, exits at eq. eleven's
    kappa = 2 r0 dt / A0, starting from 3/4 full; the record is taken from ``start`` on."""
    radius = np.r_[r0, r0 + np.arange(nc - 1)]
    area = np.r_[math.pi * r0 ** 2 / 2, math.pi * (radius[1:] + 0.5)]
    cap = np.maximum(1, np.round(area)).astype(int)
    kappa = 2 * r0 / area[0]
    x0 = cap * 3 // 4
    run = run_cells(capacity=cap, p_table=[np.ones(c + 1) for c in cap], exit_fraction_per_substep=min(1.0, kappa / lam),
                    substeps=lam, steps=steps, seed=seed, initial_occupancy=x0, arrivals=np.full(steps, arrive),
                    record_transitions=True)
    tr = run.transitions_frame(radius=radius, area=area)
    occ = np.vstack([x0, run.occupancy])
    t = np.arange(steps + 1, dtype=float)
    sh = pd.DataFrame({"t": np.repeat(t, nc), "shell": np.tile(np.arange(nc), steps + 1), "r": np.tile(radius, steps + 1),
                       "n": occ.ravel(), "area": np.tile(area, steps + 1)})
    pas = np.repeat(np.arange(steps) + 0.5, run.outflow)  # each exit at a time inside its interval
    keep = sh["t"] >= start
    return cl.CellsRecord(name=name, group=group, kind="grains",
                          transitions=uf.units_table(tr[tr["t"] >= start], rho_max=1.0, r0=r0, dr=1.0),
                          shells=sh[keep], passages=pas[pas >= start], dt=1.0, dr=1.0, r0=r0, rho_max=1.0,
                          v_exit=1.0, n_cells=nc, window=(float(start), float(steps)), drains=False)


def assert_gradient_matches_differences(L, g, z) -> None:
    """The analytic log-likelihood gradient of law ``L`` at ``z`` against central differences."""
    _, gr = uf._loglik_grad(z, L, g, g.K, g.N)
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = 1e-6
        fd = (uf._loglik_grad(z + e, L, g, g.K, g.N, False)[0] - uf._loglik_grad(z - e, L, g, g.K, g.N, False)[0]) / 2e-6
        assert gr[i] == pytest.approx(fd, rel=1e-4, abs=1e-3)
