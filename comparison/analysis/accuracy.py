"""Accuracy versus cost of a numerical scheme: observed orders of convergence (the slope of log
error against log N) and the cheapest scheme for a target error (interpolated in the measured
range, extrapolated with the fitted order beyond it). The continuum section
(:mod:`comparison.studies.continuum`) runs the schemes and hands these the error table."""
from __future__ import annotations

import numpy as np
import pandas as pd


def observed_orders(table: pd.DataFrame) -> pd.DataFrame:
    """Least-squares slope p of log error = c - p log N, per scheme and case (columns scheme,
    case, order, n_min, n_max). Shock errors are O(dr) but not monotone (numerics §2.4)."""
    out = []
    for (scheme, case), g in table.groupby(["scheme", "case"], sort=True):
        g = g[g["error"] > 0]
        p = -np.polyfit(np.log(g["n_cells"]), np.log(g["error"]), 1)[0] if len(g) >= 2 else np.nan
        out.append(dict(scheme=scheme, case=case, order=float(p), n_min=int(g["n_cells"].min()),
                        n_max=int(g["n_cells"].max())))
    return pd.DataFrame(out)


def cheapest(table: pd.DataFrame, case: str, targets: list[float]) -> pd.DataFrame:
    """Per target error: estimated seconds of each scheme and the cheapest one.

    Within the measured range: log-log interpolation of (error, seconds) sorted by N; beyond the
    finest grid: error ~ N^-p with the fitted order p and cost ~ N^2 (explicit scheme, fixed CFL
    and end time) from the finest point (``extrapolated`` True).
    """
    rows = []
    t = table[table["case"] == case]
    for target in targets:
        est = {}
        flags = {}
        for scheme, g in t.groupby("scheme"):
            g = g.sort_values("n_cells")
            e, s = np.log(g["error"].to_numpy()), np.log(g["seconds"].to_numpy())
            hit = np.nonzero(g["error"].to_numpy() <= target)[0]
            if hit.size and hit[0] > 0:
                i = hit[0]
                w = (np.log(target) - e[i - 1]) / (e[i] - e[i - 1])
                est[scheme] = float(np.exp(s[i - 1] + w * (s[i] - s[i - 1])))
                flags[scheme] = False
            elif hit.size:  # already below target at the coarsest grid
                est[scheme] = float(np.exp(s[0]))
                flags[scheme] = False
            else:
                # beyond the finest grid: error ~ N^-p (fitted order) and cost ~ N^2 (explicit
                # scheme, fixed CFL and end time), so seconds ~ s_last (e_last / target)^(2/p)
                p = -np.polyfit(np.log(g["n_cells"].to_numpy()), e, 1)[0]
                est[scheme] = float(np.exp(s[-1]) * (np.exp(e[-1]) / target) ** (2.0 / p)) if p > 0 else np.inf
                flags[scheme] = True
        best = min(est, key=est.get)
        row = dict(case=case, target=target, cheapest=best)
        for k in sorted(est):
            row[f"{k} [s]"] = est[k]
            row[f"{k} extrapolated"] = flags[k]
        rows.append(row)
    return pd.DataFrame(rows)
