"""Vibrated-silo figure: stop-length CCDFs with and without vibration, the arrest-tail exponent alpha(D)
with D_c, the clog thresholds against the unvibrated silo's stops, arrests per case, W under vibration.

Functions take the DataFrames of :mod:`comparison.studies.vibrated` and a path; they never simulate.
Units: d = g = 1 (lengths in grain diameters, time in sqrt(d/g)).
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["draw_vibrated", "key_width"]

TIME = r"$\sqrt{d/g}$"


def key_width(Ds) -> float:
    """The width a CCDF panel shows: the middle of the scanned widths."""
    Ds = sorted(set(float(d) for d in Ds))
    return Ds[len(Ds) // 2]


def _ccdf_panel(ax, ccdf: pd.DataFrame, tails: pd.DataFrame, ref: pd.DataFrame, mu: float) -> None:
    Ds = tails.D[tails.friction == mu]
    if not len(Ds):
        ax.set_visible(False)
        return
    D = key_width(Ds)
    sel = ccdf[(ccdf.friction == mu) & (ccdf.D == D)]
    for i, (g, grp) in enumerate(sel.groupby("gamma", sort=True)):
        grp = grp.sort_values("lapse")
        if g == 0:
            r = ref[(ref.friction == mu) & (ref.D == D)]
            n_open = int(r.n_open.iloc[0]) if len(r) else 0
            ax.step(grp.lapse, grp.ccdf, where="post", color="k", lw=1.6,
                    label=f"no vibration: {len(grp)} ended stops (+{n_open} permanent)")
        else:
            ax.step(grp.lapse, grp.ccdf, where="post", color=f"C{i}", lw=1.2, label=f"Gamma = {g:g}")
            t = tails[(tails.friction == mu) & (tails.gamma == g) & (tails.D == D)]
            if len(t) and math.isfinite(float(t.t_clog.iloc[0])):
                ax.axvline(float(t.t_clog.iloc[0]), color=f"C{i}", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"stop length t ({TIME})")
    ax.set_ylabel("P(stop >= t | stop >= 2)")
    ax.set_title(f"stops, mu = {mu:g}, D = {D:g} d (dotted: t_clog)", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="lower left")
    ax.grid(True, which="both", alpha=0.3)


def draw_vibrated(ccdf: pd.DataFrame, tails: pd.DataFrame, dc: pd.DataFrame, ref: pd.DataFrame, cases: pd.DataFrame,
                  flow: pd.DataFrame, path: str | Path, *, min_arrests: int | None = None) -> Path:
    """Six panels: (a, b) CCDFs of stops >= 2 at the middle width of each friction, unvibrated and at
    every Gamma, with each case's t_clog; (c) alpha(D) with bootstrap 95 % intervals per (friction,
    Gamma), the line alpha = 2 and each bracketed D_c with its interval; (d) the clog thresholds:
    the data's gap t_data, the unvibrated silo's longest self-ended stop and its shortest permanent
    one; (e) arrests per case (and the goal ``min_arrests``); (f) W / W_Beverloo under vibration.

    ccdf : rows ``friction``, ``gamma`` (0 = unvibrated), ``D``, ``lapse``, ``ccdf``; tails : the
    study's ``vibrated_alpha`` rows; dc : ``critical_width`` rows; ref : ``reference_table`` rows;
    cases : ``arrest_data`` rows; flow : ``flow_data`` rows.
    """
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.6), constrained_layout=True)
    mus = sorted(tails.friction.unique())
    for ax, mu in zip(axes[0, :2], (mus + [None, None])[:2]):
        if mu is None:
            ax.set_visible(False)
        else:
            _ccdf_panel(ax, ccdf, tails, ref, mu)
    ax = axes[0, 2]
    k = 0
    for (mu, g), grp in tails.groupby(["friction", "gamma"], sort=True):
        grp = grp.sort_values("D")
        ok = np.isfinite(grp.alpha.to_numpy(float))
        col, fmt = f"C{k}", "o-" if mu == 0 else "s--"
        k += 1
        if ok.any():
            gg = grp[ok]
            ax.errorbar(gg.D, gg.alpha, yerr=[gg.alpha - gg.ci_lo, gg.ci_hi - gg.alpha], fmt=fmt, color=col, ms=4,
                        capsize=2, label=f"mu = {mu:g}, Gamma = {g:g}")
        d = dc[(dc.friction == mu) & (dc.gamma == g)]
        if len(d) and bool(d.bracketed.iloc[0]):
            r = d.iloc[0]
            ax.errorbar([r.D_c], [2.0], xerr=[[r.D_c - r.D_c_lo], [r.D_c_hi - r.D_c]], fmt="D", color=col, ms=6,
                        mfc="white", capsize=3)
    ax.axhline(2.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("orifice width D (d)")
    ax.set_ylabel(r"tail exponent alpha, $p(t) \sim t^{-\alpha}$ (arrests only)")
    ax.set_title("alpha (bootstrap 95 % CI); open diamonds: D_c; below 2 clogged", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    for j, (mu, grp) in enumerate(ref.groupby("friction", sort=True)):
        grp = grp.sort_values("D")
        grp = grp.assign(longest_ended=grp.longest_ended.where(grp.longest_ended > 0))
        ax.plot(grp.D, grp.longest_ended, "k" + ("o-" if mu == 0 else "s--"), ms=5,
                label=f"no vibration, longest self-ended stop (mu = {mu:g})")
        op = grp[np.isfinite(grp.open_min.to_numpy(float))]
        ax.plot(op.D, op.open_min, "x", color="0.4", ms=7,
                label="no vibration, shortest permanent stop" if j == 0 else None)
    k = 0
    for (mu, g), grp in cases.groupby(["friction", "gamma"], sort=True):
        grp = grp.sort_values("D")
        ax.plot(grp.D, grp.t_data, ("o:" if mu == 0 else "s:"), color=f"C{k}", ms=3,
                label=f"t_data (gap in the lapses, sensitivity only), mu = {mu:g}, Gamma = {g:g}")
        k += 1
    ax.set_yscale("log")
    ax.set_xlabel("orifice width D (d)")
    ax.set_ylabel(f"stop length ({TIME})")
    for mu, grp in cases.groupby("friction", sort=True):
        grp = grp.groupby("D", as_index=False).t_clog.max()
        ax.plot(grp.D, grp.t_clog, "_", color="r", ms=14, mew=2,
                label="t_clog used = max(stop threshold, longest self-ended)" if mu == cases.friction.min() else None)
    ax.set_title("clog thresholds against the unvibrated silo's stops", fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1, 1]
    k = 0
    for (mu, g), grp in tails.groupby(["friction", "gamma"], sort=True):
        grp = grp.sort_values("D")
        ax.plot(grp.D, np.maximum(grp.n_arrests, 0.8), ("o-" if mu == 0 else "s--"), color=f"C{k}", ms=4,
                label=f"mu = {mu:g}, Gamma = {g:g}")
        k += 1
    if min_arrests:
        ax.axhline(min_arrests, color="k", lw=0.8, ls=":", label=f"goal: {min_arrests} arrests")
    ax.set_yscale("log")
    ax.set_xlabel("orifice width D (d)")
    ax.set_ylabel("arrests (lapses >= t_clog), all runs")
    ax.set_title("arrests per case", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1, 2]
    for i, (g, grp) in enumerate(flow.groupby("gamma", sort=True)):
        ax.errorbar(grp.D + 0.04 * i, grp.ratio, yerr=1.96 * grp.ratio_se, fmt="o-", color=f"C{i}", ms=4, capsize=2,
                    label="unvibrated" if g == 0 else f"Gamma = {g:g}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("orifice width D (d)")
    ax.set_ylabel("W / W_Beverloo (unvibrated fit, a = 3/2)")
    ax.set_title("flow rate under vibration (95 % CI)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)
