"""Fig. 2 of Helbing et al. (2006) from the stochastic shell model: (a) avalanche sizes, (b) std/mean
of the outflow and (c) fraction of stopped steps versus r0/dr."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["draw_fig2", "format_p_value"]

_VARIANT_LABEL = {"paper": "paper (continuous N)", "particles": "particles (integer N)"}
_COLORS = {"paper": "C0", "particles": "C3"}


def format_p_value(p: float, n_resamples: int | None = None) -> str:
    """``"= 0.4"``-style text for a p-value (2 significant figures), ``"<= 0.002"`` at the bootstrap
    resolution 1/(n_resamples + 1) (no replicate as extreme as the data), ``"n/a"`` for NaN."""
    if not np.isfinite(p):
        return "n/a"
    if n_resamples:
        floor = 1.0 / (n_resamples + 1)
        if p <= floor * (1 + 1e-9):
            return f"<= {floor:.2g}"
    return f"= {p:.2g}"


def draw_fig2(sizes: pd.DataFrame, fits: Mapping[str, object], regimes: pd.DataFrame, path: str | Path, *,
              r0_fig2a: float = 5.0, r_crit_qin: float | None = None, gamma: float = 0.4,
              tail_fits: Mapping[str, object] | None = None, n_resamples: int | None = None) -> Path:
    """Draw the three panels and save a PNG (dpi 150).

    sizes : columns ``variant``, ``size``, ``count``, ``expected``, ``band_lo``, ``band_hi`` (one row per
        integer size; ``expected`` and the band are n times the fitted geometric pmf).
    fits : variant -> :class:`comparison.stats.GeometricFit` (``mean``, ``ci``, ``p_value``).
    regimes : :func:`comparison.studies.shell.summarize_regimes` table.
    tail_fits : optional variant -> GeometricFit of the tail s >= s_min, drawn dashed.
    n_resamples : bootstrap replicates behind the KS p-values (p at the resolution 1/(n+1) is shown as
        "p <= 1/(n+1)"); default: the fits' own ``n_resamples``.
    """
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.0), constrained_layout=True)
    ax = axes[0]
    # long tails (open system: mean ~60 particles) are drawn in bins of w sizes, counts summed
    w = max(1, int(np.ceil(sizes["size"].max() / 80)))
    for v, d in sizes.groupby("variant", sort=False):
        c = _COLORS.get(v, "C2")
        f = fits[v]
        if w > 1:
            d = d.assign(_b=(d["size"] - 1) // w)
            d = d.groupby("_b").agg(size=("size", "min"), count=("count", "sum"), expected=("expected", "sum"),
                                    band_lo=("band_lo", "sum"), band_hi=("band_hi", "sum")).reset_index()
        nz = d["count"] > 0
        ax.plot(d["size"][nz], d["count"][nz], "o", ms=3.5, color=c,
                label=f"{_VARIANT_LABEL.get(v, v)}: {f.n} avalanches")
        ax.plot(d["size"], d["expected"], "-", color=c, lw=1.2,
                label=f"geometric fit, mean {f.mean:.2f} [{f.ci[0]:.2f}, {f.ci[1]:.2f}], KS p {format_p_value(f.p_value, n_resamples or f.n_resamples)}")
        ax.fill_between(d["size"], d["band_lo"], d["band_hi"], color=c, alpha=0.25, lw=0)
        if tail_fits and v in tail_fits:
            t = tail_fits[v]
            s = d["size"].to_numpy()
            s = s[s >= t.s_min]
            tail_y = t.n * t.pmf(s) if w == 1 else np.array([t.n * t.pmf(np.arange(a, a + w)[np.arange(a, a + w) >= t.s_min]).sum()
                                                             for a in s])
            ax.plot(s, tail_y, "--", color=c, lw=1.0,
                    label=rf"tail fit $s \geq {t.s_min}$: mean {t.mean:.2f}, KS p {format_p_value(t.p_value, n_resamples or t.n_resamples)}")
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.5)
    ax.set_xlabel("avalanche size $s$ (particles between two stopped steps)")
    ax.set_ylabel("number of avalanches of size $s$" if w == 1 else
                  f"avalanches per bin of {w} sizes")
    ax.set_title(f"(a) avalanche sizes, $r_0 = {r0_fig2a:g}\\,\\Delta r$", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)

    for ax, col, ylabel, title in [
        (axes[1], "relative_std", "std / mean of the outflow per $\\Delta t$", "(b) relative fluctuation of the outflow"),
        (axes[2], "stopped_fraction", "fraction of time steps $\\Delta t$ with stopped outflow",
         "(c) stopped outflow"),
    ]:
        # default depth first in the legend
        if "depth" not in regimes:
            regimes = regimes.assign(depth=np.where(regimes.default_depth, "open", regimes.n_shells.astype(str)))
        order = regimes.sort_values(["variant", "default_depth", "n_shells"], ascending=[True, False, True],
                                    kind="stable")
        for (v, default, _), d in order.groupby(["variant", "default_depth", "depth"], sort=False):
            # the open depth differs per r0 (243-323 shells): connect the points in r0 order
            d = d.sort_values("r0_over_dr", kind="stable")
            c = _COLORS.get(v, "C2")
            ls = "-" if default else (":" if d["n_shells"].max() <= 30 else "--")
            lo, hi = int(d["n_shells"].min()), int(d["n_shells"].max())
            lab = f"{_VARIANT_LABEL.get(v, v)}, {lo if lo == hi else f'{lo}-{hi}'} shells" + (" (open)" if default else "")
            ax.errorbar(d["r0_over_dr"], d[col], yerr=d[col + "_se"], fmt="o", ls=ls, ms=3.5, lw=1.1,
                        capsize=2, color=c, label=lab, alpha=0.9 if default else 0.6)
            if col == "relative_std":
                none = d["members_flowing"] == 0
                if none.any():
                    # different open markers per variant, so coinciding points stay visible
                    ax.plot(d["r0_over_dr"][none], np.zeros(int(none.sum())), "x" if v == "paper" else "s",
                            color=c, ms=6 if v == "paper" else 8, mfc="none", ls="none",
                            label=f"{_VARIANT_LABEL.get(v, v)}: no outflow" if default else None)
        # the two reference widths are labelled on a top axis, where no curve or legend can cover them
        marks = {1.0 / gamma: rf"$1/\gamma = {1.0 / gamma:g}$"}
        ax.axvline(1.0 / gamma, color="k", ls=":", lw=1)
        if r_crit_qin is not None:
            ax.axvline(r_crit_qin, color="0.4", ls="-.", lw=1)
            marks[r_crit_qin] = r"$r_{\rm crit}(Q_{\rm in})$"
        top = ax.secondary_xaxis("top")
        top.set_xticks(list(marks), list(marks.values()), fontsize=8)
        top.tick_params(length=3, pad=1)
        ax.set_xlabel(r"exit half-width $r_0 / \Delta r$")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
    # (b) and (c) draw the same series: one legend below the panels (inside, it covered the curves)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
