"""Synthetic transitions with a known p(rho, r): binomial draws, for round trips and benchmarks."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from comparison.calibrate.fit import p_model

__all__ = ["binomial_transitions", "units_transitions", "UNITS_TRUTH"]


def binomial_transitions(n_rows: int, *, beta: float = 3.0, gamma: float = 0.4, epsilon: float = 0.01,
                         r0: float = 3.0, n_shells: int = 20, rho_range=(0.3, 1.0), seed=0,
                         n_runs: int = 1, integer_counts: bool = True) -> pd.DataFrame:
    """Rows ``run, t, shell, r, n, moved, density, area`` in shell units (dr = rho_max = 1).

    Shell k >= 1 has radius r0 + k - 1 and area pi r; a row's occupancy n is drawn so that its
    density n/area is spread over ``rho_range`` (uniform fill, integer n when ``integer_counts``),
    and moved ~ Binomial(n, p(rho, r)) with :func:`comparison.calibrate.p_model`.
    """
    rng = np.random.default_rng(seed)
    shell = rng.integers(1, n_shells + 1, n_rows)
    r = r0 + shell - 1.0
    area = np.pi * r
    fill = rng.uniform(rho_range[0], rho_range[1], n_rows)
    n = np.maximum(1, np.round(fill * area))
    # integer counts: density n/area (a particle model); else the continuous density with
    # N = round(rho A) trials, like the shell model's ``paper`` variant
    rho = np.minimum(n / area, 1.0) if integer_counts else fill
    p = p_model(rho, r, beta=beta, gamma=gamma, epsilon=epsilon)
    moved = rng.binomial(n.astype(np.int64), p)
    run = rng.integers(0, n_runs, n_rows) if n_runs > 1 else np.zeros(n_rows, np.int64)
    t = np.arange(n_rows, dtype=float)
    return pd.DataFrame({"run": run, "t": t, "shell": shell, "r": r, "n": n.astype(np.int64),
                         "moved": moved.astype(np.int64), "density": rho, "area": area})


#: the law and units :func:`units_transitions` draws from (``logistic_r0`` with lam = v0 / v_exit and
#: rho_fac = rho_max / rho_max(measured) of :mod:`comparison.calibrate.units_fit`)
UNITS_TRUTH = {"a": 0.5, "c": -1.0, "beta": 2.0, "a_jam": -2.0, "lam": 4.0, "rho_fac": 1.25}


def units_transitions(n_rows: int, *, truth: dict | None = None, r0: float = 3.0, n_shells: int = 8,
                      rho_meas: float = 1.0, seed=0) -> pd.DataFrame:
    """Rows drawn from the units observation model of :mod:`comparison.calibrate.units_fit` (the
    ``logistic_r0`` law, ``truth`` defaults to :data:`UNITS_TRUTH`), with the units columns: shell k >= 1
    of radius r0 + k - 1 and area pi r, receiving shell of area pi (r - 1) (shell 1: the exit
    half-disc pi r0^2 / 2); integer occupancies; P1 = p(fill, r/r0) q_inner m, P = 1 - (1 - P1)^lam.
    For benchmarks and round trips (dr = 1)."""
    from comparison.calibrate.units_fit import units_table

    tr = dict(UNITS_TRUTH, **(truth or {}))
    rng = np.random.default_rng(seed)
    shell = rng.integers(1, n_shells + 1, n_rows)
    r = r0 + shell - 1.0
    area = np.pi * r
    area_in = np.where(shell == 1, np.pi * r0 ** 2 / 2, np.pi * (r - 1.0))
    n = np.maximum(1, np.round(rng.uniform(0.1, 1.2, n_rows) * rho_meas * area)).astype(np.int64)
    rho = n / area
    n_in = np.round(rng.uniform(0.0, 1.2, n_rows) * rho_meas * area_in).astype(np.int64)
    rho_in = n_in / area_in
    rm = tr["rho_fac"] * rho_meas
    fill = np.minimum(rho / rm, 1.0)
    v = np.where(fill < 1, 1 / np.maximum(fill, 1e-300) - 1, 0.0)
    X = (r / r0) ** tr["c"] * (math.exp(tr["a"]) * v ** tr["beta"] + math.exp(tr["a_jam"]))
    p = X / (1 + X)
    q = np.clip(1 - rho_in / rm, np.minimum(0.5 / (rm * area_in), 1), 1)
    m = np.minimum(1.0, rm * area_in / n)
    P = 1 - (1 - p * q * m) ** tr["lam"]
    moved = rng.binomial(n, P)
    t = np.repeat(np.arange(n_rows // n_shells + 1), n_shells)[:n_rows].astype(float)
    df = pd.DataFrame({"t": t, "shell": shell, "r": r, "area": area, "n": n, "moved": moved, "density": rho,
                       "n_inner": n_in, "density_inner": rho_in, "area_inner": area_in})
    return units_table(df, rho_max=rho_meas, r0=r0, dr=1.0)
