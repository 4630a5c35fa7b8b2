"""What accuracy costs in the shell model: CI width versus steps and wall time, and the
deterministic limit's L1 error against the continuum profile versus dr and wall time."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import NullFormatter

__all__ = ["draw_accuracy_shell"]


def draw_accuracy_shell(ci: pd.DataFrame, conv: pd.DataFrame, path: str | Path) -> Path:
    """Three panels, saved as PNG (dpi 150).

    ci : :func:`comparison.studies.shell.ci_versus_steps` rows (``steps``, ``wall_s``, ``ci_outflow``,
        ``naive_ci_outflow``, ``mean_outflow``, ``mean_avalanche``, ``ci_avalanche``, ``ci_avalanche_geom``).
    conv : :func:`comparison.studies.shell.continuum_limit` rows (``dr``, ``l1``, ``wall_s``); the right
        panel's title gives the least-squares exponent a of wall_s ~ dr^-a.
    """
    g = ci.groupby("steps").mean(numeric_only=True).reset_index()
    # wall time: the fastest member (the first run of a process includes compiling the kernels, and
    # other jobs on a shared machine only ever add time), as the right panel's best of repeats
    g["wall_s"] = ci.groupby("steps")["wall_s"].min().to_numpy()
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.3), constrained_layout=True)
    series = [
        ("ci_outflow", "mean_outflow", "o-", "C0", "mean outflow, batch means (20 batches)"),
        ("naive_ci_outflow", "mean_outflow", "s--", "C0", "mean outflow, naive iid interval"),
        ("ci_avalanche", "mean_avalanche", "^-", "C1", "mean avalanche size, batch means"),
        ("ci_avalanche_geom", "mean_avalanche", "v--", "C1", "mean avalanche size, geometric CI (iid)"),
    ]
    for ax, xcol, xlabel in [(axes[0], "steps", r"recorded time steps $\Delta t$ ($r_0 = 5\,\Delta r$)"),
                             (axes[1], "wall_s", "wall time per run (s, one core, burn-in included;\n"
                                                 "fastest of the members)")]:
        for col, mcol, fmt, c, lab in series:
            ax.loglog(g[xcol], g[col] / g[mcol], fmt, color=c, label=lab, alpha=0.55 if "--" in fmt else 1.0)
        if xcol == "steps":
            rel = g["ci_outflow"] / g["mean_outflow"]
            ax.loglog(g["steps"], rel.iloc[-1] * np.sqrt(g["steps"].iloc[-1] / g["steps"]), ":", color="k", lw=1,
                      label=r"$\propto$ steps$^{-1/2}$")
        ax.set_xlabel(xlabel)
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels collide on short decades
        ax.set_ylabel("relative 95 % CI half-width")
        ax.grid(True, which="both", alpha=0.3)
        # left: the lower left is below every line; middle: long runs fill the lower right, short
        # runs the upper left
        ax.legend(fontsize=7, loc="lower left" if xcol == "steps" else "upper right")
    axes[0].set_title("statistical accuracy vs simulated steps", fontsize=9)
    axes[1].set_title("statistical accuracy vs wall time", fontsize=9)

    ax = axes[2]
    ax.loglog(conv["dr"], conv["l1"], "o-", color="C2",
              label=r"$\sum_k |\rho_k - \rho_-(r_k, Q_{in})|\,\Delta r$ ($\xi = 1$)")
    ax.loglog(conv["dr"], conv["l1"].iloc[0] * conv["dr"] / conv["dr"].iloc[0], ":", color="k", lw=1,
              label=r"$\propto \Delta r$")
    ax.set_xlabel(r"shell thickness $\Delta r$ (units of $r_{crit}(Q_{in})$)")
    ax.set_ylabel(r"L1 error vs $\rho_-$ ($\rho_{max}\, r_{crit}$)")
    ax.invert_xaxis()
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    for _, row in conv.iterrows():
        ax.annotate(f"{row['wall_s'] * 1e3:.1f} ms", (row["dr"], row["l1"]), textcoords="offset points",
                    xytext=(4, 4), fontsize=7)
    ax.legend(fontsize=7)
    # measured cost scaling (least squares in log-log), stated rather than assumed
    a = -np.polyfit(np.log(conv["dr"]), np.log(conv["wall_s"]), 1)[0]
    ax.set_title("deterministic limit vs continuum\n(labels: wall time per run, best of repeats after warm-up;\n"
                 rf"fit: wall $\propto \Delta r^{{-{a:.2f}}}$)", fontsize=9)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
