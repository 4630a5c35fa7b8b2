"""Fig. 2 statistics versus system depth (issue 7): where the shell model reaches its open-system limit."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import NullFormatter, ScalarFormatter

__all__ = ["draw_fig2_convergence"]

_PANELS = [
    ("mean_outflow", "mean outflow (particles per $\\Delta t$)"),
    ("relative_std", "std / mean of the outflow"),
    ("stopped_fraction", "fraction of stopped steps"),
    ("mean_avalanche", "mean avalanche size (particles)"),
]


def draw_fig2_convergence(summ: pd.DataFrame, path: str | Path, *, leak: pd.DataFrame | None = None,
                          r0_values=None) -> Path:
    """Four panels (the Fig. 2a-c statistics) against the number of shells, one line per r0/dr.

    summ : :func:`comparison.studies.shell.summarize_convergence` table (``depth``, ``r0_over_dr``,
        ``n_shells``, each statistic and ``<stat>_ci``); the open-system default depth is drawn
        with a filled marker.
    leak : optional table ``n_shells``, ``inlet_leak`` (the packed inlet jam's leak
        p(rho_max, R) A(R - dr), drawn in the mean-outflow panel).
    r0_values : the r0/dr to draw (default: those whose statistics change with depth).
    """
    if r0_values is None:
        spread = summ.groupby("r0_over_dr").mean_outflow.agg(lambda x: x.max() - x.min())
        r0_values = sorted(spread[spread > 0.02].index) or sorted(summ.r0_over_dr.unique())
    fig, axes = plt.subplots(1, 4, figsize=(17.0, 4.8), constrained_layout=True)
    # dark, distinct colours and a marker each (readable in print and in grey; viridis' yellow end was not)
    colors = ["#1b1b1b", "#1f4e9c", "#2a9d8f", "#7b3294", "#d95f02", "#c51b7d", "#66a61e", "#a6761d", "#e6ab02"]
    markers = "osv^<>ph*"
    for k, (ax, (col, ylabel)) in enumerate(zip(axes, _PANELS)):
        ax.set_title(f"({'abcd'[k]}) {ylabel.split(' (')[0]}", fontsize=10)
        for c, r0 in enumerate(r0_values):
            d = summ[summ.r0_over_dr == r0].sort_values("n_shells")
            color, marker = colors[c % len(colors)], markers[c % len(markers)]
            ax.errorbar(d.n_shells, d[col], yerr=d[col + "_ci"], fmt=marker + "-", ms=4, lw=1.1, capsize=2,
                        color=color, label=f"$r_0 = {r0:g}\\,\\Delta r$")
            o = d[d.depth == "open"]
            ax.plot(o.n_shells, o[col], "D", ms=7, mfc=color, mec="k", ls="none")
        if col == "mean_outflow" and leak is not None:
            top = 1.3 * float(np.nanmax(summ[summ.r0_over_dr.isin(r0_values)].mean_outflow))
            # the leak grows in proportion to the depth; draw it up to the panel's top and say where it goes
            lk = leak.sort_values("n_shells")
            inside = lk[lk.inlet_leak <= top]
            ax.plot(inside.n_shells, inside.inlet_leak, "k--", lw=1.0,
                    label="inlet jam leak $p(\\rho_{max},R)\\,A(R-\\Delta r)$, $r_0 = 5\\,\\Delta r$")
            if len(inside) < len(lk) and len(inside):
                last = lk.iloc[-1]
                ax.annotate(f"leak grows with depth:\n{last.inlet_leak:.1f} at {int(last.n_shells)} shells",
                            (inside.n_shells.iloc[-1], inside.inlet_leak.iloc[-1]), xytext=(6, -4),
                            textcoords="offset points", fontsize=7, ha="left", va="top")
            ax.set_ylim(0, top)
        ax.set_xscale("log")
        ticks = sorted(summ.n_shells[summ.depth != "open"].unique().tolist() +
                       [int(summ[summ.depth == "open"].n_shells.median())] if (summ.depth == "open").any() else
                       summ.n_shells.unique().tolist())
        ax.set_xticks(ticks)
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("number of shells (system depth / $\\Delta r$)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    # one legend for all panels, below them, where it covers no data
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(6, len(labels)), fontsize=8, frameon=False)
    fig.suptitle("Fig. 2 statistics against system depth (diamonds: open-system default depth; "
                 "error bars: 95 % batch-means CI)", fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
