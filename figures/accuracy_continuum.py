"""Accuracy versus cost of the continuum schemes (error against wall time, log-log).

Input: the table of ``comparison.studies.continuum.accuracy_table`` with columns ``scheme``,
``case`` ("steady", "shock" or "transient"), ``n_cells`` (N, the grid's cells), ``seconds``, ``error``.
The grid sizes are named once, in the title, rather than at each line's end (those labels
overlapped and fell outside the axes).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.ticker import NullFormatter

__all__ = ["draw_accuracy"]

YLABEL = {
    "steady": "L1 error vs exact cell averages\n" r"of $\rho_-$ (density)",
    "shock": r"max $|R_{\rm num}-R(t)|$" "\n(length unit)",
    "transient": "L1 error vs fine-grid\nreference (density)",
}
TITLE = {"steady": "Fig. 1a steady state (exact)", "shock": "Fig. 1b shock position vs shock equation",
         "transient": "Fig. 1a hump at t = 2 (self-convergence)"}


def draw_accuracy(table: pd.DataFrame, path: str | Path) -> Path:
    """One panel per case, one line per scheme: error against wall time (s), log-log."""
    cases = [c for c in ("steady", "shock", "transient") if c in set(table["case"])]
    fig, axs = plt.subplots(1, len(cases), figsize=(5.0 * len(cases), 3.8), constrained_layout=True, squeeze=False)
    sizes = sorted(set(table["n_cells"].astype(int)))
    for ax, case in zip(axs[0], cases):
        t = table[table["case"] == case]
        for k, (scheme, g) in enumerate(t.groupby("scheme", sort=True)):
            g = g.sort_values("n_cells")
            ax.loglog(g["seconds"], g["error"], "o-", color=f"C{k}", ms=4, lw=1.3, label=scheme)
            # the coarsest grid open, so the direction of refinement shows without a label per point
            ax.loglog(g["seconds"].iloc[:1], g["error"].iloc[:1], "o", color="w", mec=f"C{k}", ms=4)
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels collide on short decades
        ax.set_xlabel("wall time per run (s)")
        ax.set_ylabel(YLABEL[case])
        ax.set_title(TITLE[case], fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    # the schemes are the same in every panel: one legend below them, where it covers no line
    handles, labels = axs[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(f"error against wall time; each line: N = {', '.join(map(str, sizes))} grid cells "
                 f"(N = number of finite-volume cells between exit and inlet; open marker: N = {sizes[0]})",
                 fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
