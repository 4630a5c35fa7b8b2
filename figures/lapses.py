"""Time-lapse distributions of escape records (complementary CDF, log-log) with tail fits."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["draw_lapse_ccdf"]


def draw_lapse_ccdf(lapses: Mapping[str, np.ndarray], fits: Mapping[str, object], path: str | Path,
                    *, unit: str = "s") -> Path:
    """Draw P(T >= t) of each record's lapses and its fitted power-law tail.

    ``fits[name]`` is a :class:`comparison.stats.TailExponent` (``alpha``, ``t_min``, ``n_tail``,
    ``n``, ``ci``).
    """
    fig, ax = plt.subplots(figsize=(5.0, 3.8), constrained_layout=True)
    for (name, t), color in zip(lapses.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        t = np.sort(np.asarray(t, float)[np.asarray(t) > 0])
        ccdf = 1.0 - np.arange(t.size) / t.size
        ax.step(t, ccdf, where="post", color=color, lw=1.4, label=name)
        f = fits.get(name)
        if f is not None:
            tt = np.geomspace(f.t_min, t.max(), 50)
            frac = f.n_tail / t.size
            ax.plot(tt, frac * (tt / f.t_min) ** (1.0 - f.alpha), "--", color=color, lw=1.2,
                    label=rf"tail fit $\alpha$={f.alpha:.1f} [{f.ci[0]:.1f}, {f.ci[1]:.1f}]")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"time lapse between consecutive passages $t$ ({unit})")
    ax.set_ylabel(r"$P(T \geq t)$")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
