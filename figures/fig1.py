"""Fig. 1 of Helbing et al. (2006): density profiles at several times with the asymptotic
rho_-(r, Q_in) and rho_+(r, Q_out) curves, and (extra panel) the shock position against R(t).

Inputs are the tables of ``comparison.models.continuum.run``: ``profile`` (t, r, rho),
``stationary`` (r, rho_free, rho_jammed) and ``shock`` (t, R_numerical, R_theory).
No simulation happens here.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["draw_fig1a", "draw_fig1b", "draw_fig1", "draw_channel"]

R_LABEL = r"distance from the exit $r$ (length unit; $v_0=\rho_{\max}=1$)"
RHO_LABEL = r"density $\rho/\rho_{\max}$"


def _profiles(ax, profile: pd.DataFrame, stationary: pd.DataFrame, *, free: bool, jammed: bool,
              xlabel: str = R_LABEL, ylabel: str = RHO_LABEL, scale: float = 1.0, t_unit: str = "",
              x_name: str = "r") -> None:
    times = np.sort(profile["t"].unique())
    cmap = plt.get_cmap("viridis")
    for k, t in enumerate(times):
        p = profile[profile["t"] == t]
        ax.plot(p["r"], p["rho"] / scale, color=cmap(k / max(len(times) - 1, 1)), lw=1.3, label=f"$t$ = {t:g}{t_unit}")
    if free:
        ax.plot(stationary["r"], stationary["rho_free"] / scale, "k--", lw=1.0, label=rf"$\rho_-({x_name}, Q_{{\rm in}})$")
    if jammed:
        ax.plot(stationary["r"], stationary["rho_jammed"] / scale, "r:", lw=1.4, label=rf"$\rho_+({x_name}, Q_{{\rm out}})$")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def _shock(ax, shock: pd.DataFrame, *, t_unit: str = "time unit", r_unit: str = "length unit") -> None:
    ax.plot(shock["t"], shock["R_theory"], "k-", lw=1.2, label="shock equation $R(t)$")
    ax.plot(shock["t"], shock["R_numerical"], "o", ms=3, mfc="none", color="C3", label="simulation")
    ax.set_xlabel(f"time $t$ ({t_unit})")
    ax.set_ylabel(f"shock position $R$ ({r_unit})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def draw_fig1a(profile: pd.DataFrame, stationary: pd.DataFrame, path: str | Path) -> Path:
    """Fig. 1a: free flow with a hump, converging to rho_-(r, Q_in)."""
    fig, ax = plt.subplots(figsize=(5.0, 3.6), constrained_layout=True)
    _profiles(ax, profile, stationary, free=True, jammed=False)
    ax.set_title("(a) low inflow, hump, free exit", fontsize=9)
    return _save(fig, path)


def draw_fig1b(profile: pd.DataFrame, stationary: pd.DataFrame, shock: pd.DataFrame, path: str | Path) -> Path:
    """Fig. 1b: queue behind a capacity-limited exit; second panel: R(t) against the shock law."""
    fig, axs = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    _profiles(axs[0], profile, stationary, free=True, jammed=True)
    axs[0].set_title("(b) inflow above the maximum outflow, step", fontsize=9)
    _shock(axs[1], shock)
    axs[1].set_title("shock position", fontsize=9)
    return _save(fig, path)


def draw_fig1(profile_a: pd.DataFrame, stationary_a: pd.DataFrame, profile_b: pd.DataFrame,
              stationary_b: pd.DataFrame, shock_b: pd.DataFrame, path: str | Path) -> Path:
    """Fig. 1a, 1b and the shock-position panel side by side."""
    fig, axs = plt.subplots(1, 3, figsize=(13.0, 3.8), constrained_layout=True)
    _profiles(axs[0], profile_a, stationary_a, free=True, jammed=False)
    axs[0].set_title("(a) low inflow, hump, free exit", fontsize=9)
    _profiles(axs[1], profile_b, stationary_b, free=True, jammed=True)
    axs[1].set_title("(b) inflow above maximum outflow, step", fontsize=9)
    _shock(axs[2], shock_b)
    axs[2].set_title("(c) shock position vs shock equation", fontsize=9)
    return _save(fig, path)


def draw_channel(profile: pd.DataFrame, stationary: pd.DataFrame, shock: pd.DataFrame, path: str | Path) -> Path:
    """Converging pedestrian corridor (``scenes/channel.toml``, Weidmann diagram, SI units): density
    profiles with the branches w(x) q(rho) = Q_in (free) and = Q_out (jammed), and the queue front
    against the general shock equation."""
    fig, axs = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    _profiles(axs[0], profile, stationary, free=True, jammed=True,
              xlabel=r"distance upstream from the door $x$ (m)", ylabel=r"density $\rho$ (persons/m$^2$)",
              t_unit=" s", x_name="x")
    axs[0].set_title("converging corridor: queue behind a 1.2 m door", fontsize=9)
    _shock(axs[1], shock, t_unit="s", r_unit="m")
    axs[1].set_title("queue front vs shock equation (Weidmann)", fontsize=9)
    return _save(fig, path)
