"""Delta r, Delta t and rho_max of a discrete model or an experiment, measured from its positions.

The shell model has three scales the paper takes as given (text before eq. ``min``): the shell
thickness Delta r ("for example, the particle diameter"), the step Delta t = Delta r / v0 (v0 the
free speed) and the maximum density rho_max. For a discrete record they are measured:

- **Delta r = body size**: the median nearest-neighbour distance between particles upstream of the
  exit, within ``r_near`` of it, over the sampled frames whose local density is in the top
  ``dense_quantile`` (contacts, so a centre-to-centre distance of about one diameter). For the
  hopper the disks' mean diameter is known by construction (d = 1); the measurement is a check.
- **rho_max**: a high percentile (``percentile``, default 95) of the shell densities n/area of the
  shells >= 1 with n >= ``min_count`` (the densest measured shells; a jammed crowd has few shells
  above it). For a hopper, :func:`rho_max_static_pile`: the packing density of the pile away from
  the orifice and the free surface (the largest time-averaged shell density).
- **v0 = free exit speed**: the median speed of particles just downstream of the exit line (0 <
  distance past the line < ``exit_window``), from finite differences of consecutive frames; there
  the flow is no longer hindered (pedestrians walk at their free speed, disks fall freely).
- **Delta t = Delta r / v0**.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

__all__ = ["Units", "body_size", "free_speed", "rho_max_from_shells", "rho_max_static_pile", "measure_units"]


@dataclass(frozen=True)
class Units:
    """Measured scales (data units): ``dr`` (body size), ``v_free``, ``dt`` = dr / v_free, ``rho_max``
    and the numbers behind them (``n_pairs`` NN distances, ``n_speeds``, ``n_shell_rows``)."""

    dr: float
    v_free: float
    dt: float
    rho_max: float
    n_pairs: int
    n_speeds: int
    n_shell_rows: int
    method: dict

    def to_dict(self) -> dict:
        return asdict(self)

    def scaled(self, *, dr: float = 1.0, dt: float = 1.0, rho_max: float = 1.0) -> "Units":
        """The same units with dr, dt, rho_max multiplied by the factors (sensitivity tables)."""
        return Units(self.dr * dr, self.dr * dr / (self.dt * dt), self.dt * dt, self.rho_max * rho_max,
                     self.n_pairs, self.n_speeds, self.n_shell_rows, dict(self.method))


def _upstream(df: pd.DataFrame, center, inward):
    dx = df["x"].to_numpy() - center[0]
    dy = df["y"].to_numpy() - center[1]
    along = dx * inward[0] + dy * inward[1]
    return along, np.hypot(dx, dy)


def body_size(positions: pd.DataFrame, *, center, inward, r_near: float, dense_quantile: float = 0.25,
              max_frames: int = 400) -> tuple[float, int]:
    """Median nearest-neighbour distance upstream within ``r_near`` of the exit, over the densest
    ``dense_quantile`` of the sampled frames (frames with >= 3 such particles); (value, pairs)."""
    along, r = _upstream(positions, center, inward)
    sel = positions[(along <= 0) & (r < r_near)]
    if sel.empty:
        raise ValueError("positions: no particle upstream within r_near of the exit; cannot measure the body size")
    frames = np.unique(sel["t"].to_numpy())
    if frames.size > max_frames:
        frames = frames[np.linspace(0, frames.size - 1, max_frames).astype(int)]
    counts, nn = [], []
    for t, g in sel[sel["t"].isin(frames)].groupby("t", sort=True):
        if len(g) < 3:
            continue
        xy = g[["x", "y"]].to_numpy()
        d, _ = cKDTree(xy).query(xy, k=2)
        counts.append(len(g))
        nn.append(d[:, 1])
    if not nn:
        raise ValueError("positions: no frame with >= 3 particles near the exit; cannot measure the body size")
    counts = np.asarray(counts)
    cut = np.quantile(counts, 1.0 - dense_quantile)
    dist = np.concatenate([v for v, c in zip(nn, counts) if c >= cut])
    return float(np.median(dist)), int(dist.size)


def free_speed(positions: pd.DataFrame, *, center, inward, exit_window: float) -> tuple[float, int]:
    """Median speed just past the exit line (0 < distance past it < ``exit_window``); (value, n)."""
    df = positions.sort_values(["particle", "t"], kind="stable")
    pid = df["particle"].to_numpy()
    t = df["t"].to_numpy()
    x, y = df["x"].to_numpy(), df["y"].to_numpy()
    same = (pid[1:] == pid[:-1]) & (np.diff(t) > 0)
    v = np.hypot(np.diff(x), np.diff(y)) / np.where(same, np.diff(t), 1.0)
    along = (0.5 * (x[1:] + x[:-1]) - center[0]) * inward[0] + (0.5 * (y[1:] + y[:-1]) - center[1]) * inward[1]
    ok = same & (along > 0) & (along < exit_window)
    if ok.sum() < 5:
        raise ValueError(f"positions: only {int(ok.sum())} movements within exit_window = {exit_window:g} past "
                         "the exit line; cannot measure the free exit speed")
    return float(np.median(v[ok])), int(ok.sum())


def rho_max_from_shells(shells: pd.DataFrame, *, percentile: float = 95.0, min_count: int = 2) -> tuple[float, int]:
    """The ``percentile`` of n/area over shell rows with shell >= 1 and n >= ``min_count``; (value, rows)."""
    if not 50.0 <= percentile <= 100.0:
        raise ValueError(f"percentile: {percentile!r}; allowed: a number in [50, 100]")
    s = shells[(shells["shell"] >= 1) & (shells["n"] >= min_count)]
    if s.empty:
        raise ValueError(f"shells: no shell >= 1 with n >= {min_count}; cannot measure rho_max")
    rho = s["n"].to_numpy(float) / s["area"].to_numpy(float)
    return float(np.percentile(rho, percentile)), int(rho.size)


def rho_max_static_pile(shells: pd.DataFrame, *, min_shell: int = 1) -> tuple[float, int]:
    """Packing density of the pile: the largest time-averaged shell density (sum n / sum area over
    the samples) among shells >= ``min_shell``; (value, shell).

    Near the orifice the pile dilates (it flows), near its free surface the shells are partly
    empty; in between the time-averaged density has a plateau, the packing of the (nearly static)
    pile far from the orifice. Its maximum is that plateau (measured on the D = 6 silo: shells 6-12
    within 1 % of each other, docs/calibration.md).
    """
    s = shells[shells["shell"] >= min_shell]
    if s.empty or s["n"].sum() == 0:
        raise ValueError(f"shells: no particle in shells >= {min_shell}; no pile to measure")
    g = s.groupby("shell").agg(n=("n", "sum"), area=("area", "sum"))
    rho = g["n"] / g["area"]
    return float(rho.max()), int(rho.idxmax())


def measure_units(positions: pd.DataFrame, shells: pd.DataFrame, *, center, inward, r_near: float,
                  exit_window: float, percentile: float = 95.0, dr: float | None = None,
                  rho_max: float | None = None) -> Units:
    """Measure Delta r, v0, Delta t = Delta r / v0 and rho_max (module docstring).

    ``dr`` or ``rho_max`` given: used instead of the measurement (e.g. a hopper's known mean
    diameter, or the static-pile density), recorded in ``method``.
    """
    method = {}
    if dr is None:
        dr, n_pairs = body_size(positions, center=center, inward=inward, r_near=r_near)
        method["dr"] = "median nearest-neighbour distance near the exit, densest quarter of frames"
    else:
        n_pairs = 0
        method["dr"] = "given"
    v, n_v = free_speed(positions, center=center, inward=inward, exit_window=exit_window)
    method["v_free"] = f"median speed within {exit_window:g} past the exit line"
    if rho_max is None:
        rho_max, n_s = rho_max_from_shells(shells, percentile=percentile)
        method["rho_max"] = f"{percentile:g}th percentile of shell densities (shells >= 1, n >= 2)"
    else:
        n_s = 0
        method["rho_max"] = "given"
    if not (math.isfinite(dr) and dr > 0 and math.isfinite(v) and v > 0 and rho_max > 0):
        raise ValueError(f"measure_units: non-positive scale (dr={dr}, v_free={v}, rho_max={rho_max})")
    return Units(dr=float(dr), v_free=float(v), dt=float(dr / v), rho_max=float(rho_max), n_pairs=n_pairs,
                 n_speeds=n_v, n_shell_rows=n_s, method=method)
