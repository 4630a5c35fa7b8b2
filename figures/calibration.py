"""Figures of the calibration: fitted p against binned moved/n, cross-validation, accuracy vs cost.

Functions take DataFrames (documented in comparison.calibrate) and a path; they never simulate.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = ["draw_p_check", "draw_crossval", "draw_accuracy_cost", "draw_profiles"]


def draw_p_check(binned: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Observed moved/n (Wilson 95 % bars) and fitted P per density bin, one colour per radius band
    (:func:`comparison.calibrate.crossval.binned_p`)."""
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    for i, (band, g) in enumerate(binned.groupby("r_band", sort=False)):
        c = f"C{i}"
        yerr = np.clip([g["p_obs"] - g["p_lo"], g["p_hi"] - g["p_obs"]], 0.0, None)  # rounding at p = 0, 1
        ax.errorbar(g["fill"], g["p_obs"], yerr=yerr, fmt="o", ms=4,
                    color=c, capsize=2, label=f"observed, r/dr {band}")
        ax.plot(g["fill"], g["p_fit"], "-", color=c, lw=1.5, label=f"fitted P, r/dr {band}")
    ax.set_xlabel(r"density $\rho/\rho_{\max}$")
    ax.set_ylabel("fraction moved per step, moved/n")
    ax.set_ylim(0, 1.02)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_crossval(sizes: dict[str, np.ndarray], path: str | Path, *, title: str) -> None:
    """Complementary CDF of avalanche sizes (particles per uninterrupted outflow), one line per source."""
    fig, ax = plt.subplots(figsize=(5.0, 3.8))
    for i, (name, s) in enumerate(sizes.items()):
        s = np.sort(np.asarray(s, float))
        if s.size == 0:
            continue
        ccdf = 1.0 - np.arange(s.size) / s.size
        ax.step(s, ccdf, where="post", color=f"C{i}", label=f"{name} (n={s.size})")
    ax.set_yscale("log")
    ax.set_xlabel("avalanche size s (particles)")
    ax.set_ylabel(r"$P(S \geq s)$")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_accuracy_cost(df: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Relative 95 % interval width of each parameter against simulated time (log-log), with the
    1/sqrt(T) slope for reference. Columns: ``source``, ``T``, ``parameter``, ``rel_width``."""
    fig, ax = plt.subplots(figsize=(5.2, 3.9))
    for i, ((src, par), g) in enumerate(df.dropna(subset=["rel_width"]).groupby(["source", "parameter"], sort=False)):
        ax.loglog(g["T"], g["rel_width"], "o-", color=f"C{i}", ms=4, label=f"{src}: {par}")
    d = df.dropna(subset=["rel_width"])
    if not d.empty:
        t = np.array([d["T"].min(), d["T"].max()])
        y0 = d["rel_width"].median()
        ax.loglog(t, y0 * np.sqrt(t[0] / t) * np.sqrt(t.mean() / t[0]) / np.sqrt(t.mean() / t[0]), "k--", lw=1,
                  label=r"$\propto T^{-1/2}$")
    ax.set_xlabel("simulated time T (model units)")
    ax.set_ylabel("relative 95 % interval width")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_profiles(df: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Time-averaged density per shell: discrete record, shell model with the fitted p and the
    continuum's rho_- / rho_+ (:func:`comparison.calibrate.crossval.density_profiles`)."""
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    ax.plot(df["r_over_dr"], df["discrete"], "o", ms=4, label="discrete (time mean)")
    ax.plot(df["r_over_dr"], df["shell_model"], "s-", ms=3, lw=1, label="shell model, fitted p")
    ax.plot(df["r_over_dr"], df["rho_minus"], "k--", lw=1, label=r"$\rho_-(r, Q)$")
    ax.plot(df["r_over_dr"], df["rho_plus"], "k:", lw=1, label=r"$\rho_+(r, Q)$")
    ax.set_xlabel(r"distance from the exit $r/\Delta r$")
    ax.set_ylabel(r"density $\rho/\rho_{\max}$")
    ax.set_ylim(0, 1.25)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
