"""The figure of ``egress replay``: measured and simulated N(t), and the time gaps between passages."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["draw_replay"]


def draw_replay(sim_t, exp_t, path, *, title: str = "", sim_label: str = "simulated") -> Path:
    """(a) N(t): passages up to time t, measured (black) and simulated; (b) P(gap >= g) of the
    time gaps between consecutive passages (log scale). Times in s on the record's clock."""
    sim, exp = np.sort(np.asarray(sim_t, float)), np.sort(np.asarray(exp_t, float))
    fig, (a, b) = plt.subplots(1, 2, figsize=(9.0, 3.8), constrained_layout=True)
    styles = (("measured", exp, dict(color="k", lw=2.0)), (sim_label, sim, dict(color="C3", lw=1.3)))
    for label, t, st in styles:
        if t.size:
            a.step(np.concatenate([[t[0]], t]), np.arange(t.size + 1), where="post",
                   label=f"{label} ({t.size})", **st)
        g = np.sort(np.diff(t))
        if g.size:
            b.step(g, 1.0 - np.arange(g.size) / g.size, where="post", label=label, **st)
    a.set_xlabel("time $t$ (s)")
    a.set_ylabel("passages $N(t)$")
    a.grid(alpha=0.3)
    a.legend(fontsize=8, loc="upper left")
    b.set_yscale("log")
    b.set_xlabel("time gap between passages (s)")
    b.set_ylabel(r"$P(\mathrm{gap} \geq g)$")
    b.grid(alpha=0.3, which="both")
    b.legend(fontsize=8, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=9)
    path = Path(path)
    fig.savefig(path, dpi=150, format="png")
    plt.close(fig)
    return path
