"""Figures of ``egress avalanches``: the size histogram with the geometric fit and its band, and the
sensitivity of the avalanche statistics to the clog threshold t_clog (the lapse CCDF with its tail
fit is :func:`figures.lapses.draw_lapse_ccdf`)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["draw_size_histogram", "draw_t_clog_scan"]


#: with fewer avalanches than this in the fullest size the counts are drawn on a linear axis (a log axis
#: for counts 0-2 hides the zeros and stretches 1 and 2 apart)
LOG_AXIS_MIN_COUNT = 30


def draw_size_histogram(hist: pd.DataFrame, path: str | Path, *, title: str = "", fit_label: str = "") -> Path:
    """Avalanche counts per size with the fitted geometric law and its band.

    ``hist`` columns: ``size``, ``count`` (observed avalanches of that size), ``expected`` (n P(s)
    of the fit), ``band_lo``, ``band_hi`` (the counts over the fit's confidence interval of p).
    Log-linear axes when the counts span decades (an exponential law is a straight line, paper
    Fig. 2a), linear ones for a few avalanches; the fit is drawn over every size up to the largest
    observed, and sizes with no avalanche are marked on the axis.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.8), constrained_layout=True)
    s = hist["size"].to_numpy(float)
    obs = hist["count"].to_numpy(float)
    expected = hist["expected"].to_numpy(float)
    log_axis = obs.size > 0 and float(obs.max()) >= LOG_AXIS_MIN_COUNT
    ax.bar(s, np.where(obs > 0, obs, np.nan), width=0.8, color="0.65", label="observed")
    ax.fill_between(s, hist["band_lo"], hist["band_hi"], step="mid", color="C0", alpha=0.25,
                    label="fit band (95 % interval of p)")
    ax.step(s, expected, where="mid", color="C0", lw=1.5, label=fit_label or "geometric fit")
    zero = obs == 0
    if log_axis:
        ax.set_yscale("log")
        # low enough for the fit at the largest size (expected counts below 1 are part of the law)
        tail = expected[np.isfinite(expected) & (expected > 0)]
        lo = max(min(0.3, float(tail.min()) / 1.5 if tail.size else 0.3), 1e-4 * float(obs.max()))
        hi = max(float(np.nanmax(hist["band_hi"])) if len(hist) else 1.0, float(obs.max()))
        ax.set_ylim(lo, hi * 2)
    else:
        hi = max(float(np.nanmax(hist["band_hi"])) if len(hist) else 1.0, float(obs.max()) if obs.size else 1.0)
        ax.set_ylim(0, hi * 1.15)
        ax.yaxis.get_major_locator().set_params(integer=True)
    if zero.any():
        # on the axis line, in axes coordinates: visible on a log axis too
        ax.plot(s[zero], np.full(int(zero.sum()), 0.02), "x", color="k", ms=4, mew=1.0,
                transform=ax.get_xaxis_transform(), clip_on=False, label="no avalanche of this size")
    ax.set_xlim(0.3, s.max() + 0.7 if s.size else 1.7)
    ax.set_xlabel("avalanche size s (passages)")
    ax.set_ylabel("number of avalanches")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def draw_t_clog_scan(scan: pd.DataFrame, path: str | Path, *, t_clog: float, unit: str = "s", title: str = "") -> Path:
    """Number of uncensored avalanches and their mean size against the clog threshold.

    ``scan`` columns: ``t_clog``, ``n_avalanches``, ``mean_size`` (comparison.stats.avalanches.t_clog_scan);
    the chosen ``t_clog`` is marked.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.6), constrained_layout=True)
    x = scan["t_clog"].to_numpy(float)
    ax.plot(x, scan["mean_size"], "o-", color="C0", label="mean size <s>")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"clog threshold t_clog ({unit})")
    ax.set_ylabel("mean avalanche size <s> (passages)", color="C0")
    ax2 = ax.twinx()
    ax2.plot(x, scan["n_avalanches"], "s--", color="C1", label="avalanches")
    ax2.set_ylabel("uncensored avalanches", color="C1")
    if math.isfinite(t_clog):
        ax.axvline(t_clog, color="k", lw=0.8, ls=":")
        ax.annotate(f"chosen {t_clog:.3g} {unit}", (t_clog, 0.97), xycoords=("data", "axes fraction"),
                    fontsize=8, ha="left", va="top")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
