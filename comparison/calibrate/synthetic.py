"""Synthetic transitions with a known p(rho, r): binomial draws, for round trips and benchmarks."""
from __future__ import annotations

import numpy as np
import pandas as pd

from comparison.calibrate.fit import p_model

__all__ = ["binomial_transitions"]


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
