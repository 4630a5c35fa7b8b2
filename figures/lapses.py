"""Time-lapse distributions of escape records (complementary CDF, log-log) with tail fits."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["draw_lapse_ccdf", "verdict_interval"]

#: a goodness-of-fit p below this says the power law does not describe the tail (Clauset et al. 2009)
GOF_REJECT = 0.1


def verdict_interval(fit) -> tuple[tuple[float, float], str]:
    """The interval of alpha that the fit's verdict uses, and its kind.

    The estimator's result may name it (``ci_verdict``); otherwise it is the bootstrap interval
    when one was computed, else the exact one given t_min (``comparison.stats.TailExponent``).
    Figures, reports and JSON show this one interval, so a figure never draws another.
    """
    named = getattr(fit, "ci_verdict", None)
    if named is not None:
        return tuple(named), str(getattr(fit, "ci_verdict_kind", "verdict"))
    boot = getattr(fit, "ci_bootstrap", None)
    if boot is not None:
        return tuple(boot), "bootstrap"
    return tuple(fit.ci), "exact"


def _fit_label(f) -> str:
    (lo, hi), _ = verdict_interval(f)
    text = rf"tail fit $\alpha$ = {f.alpha:.2f} [{lo:.2f}, {hi:.2f}]"
    verdict = getattr(f, "verdict", None)
    if verdict:
        text += f", {verdict}"
    gof = float(getattr(f, "gof_p_value", math.nan))
    if math.isfinite(gof):
        # say it when the power law misses the tail, rather than leave a line beside the data
        text += f"; GoF p = {gof:.2g}" + (" (power law rejected)" if gof < GOF_REJECT else "")
    return text


def _ccdf_points(n: int, top: int = 1000, rest: int = 3000) -> np.ndarray:
    """Indices of a sorted sample drawn on a log-log CCDF: the ``top`` largest values, then log-spaced
    ranks below them (a 1e7-lapse record draws ~4000 steps, indistinguishable at print size)."""
    if n <= top + rest:
        return np.arange(n)
    ranks = np.unique(np.concatenate((np.arange(top), np.geomspace(top, n - 1, rest).astype(np.int64))))
    return np.sort(n - 1 - ranks)


def draw_lapse_ccdf(lapses: Mapping[str, np.ndarray], fits: Mapping[str, object], path: str | Path,
                    *, unit: str = "s") -> Path:
    """Draw P(T >= t) of each record's lapses, its fitted power-law tail and the alpha = 2 line.

    ``fits[name]`` is the tail estimator's result (``alpha``, ``t_min``, ``n_tail``, the interval the
    verdict uses -- :func:`verdict_interval` --, ``verdict`` and ``gof_p_value`` when known). The
    dotted grey line has the slope of alpha = 2 (P(T >= t) ~ 1/t), the clogging boundary of Zuriguel
    et al. (2014); a tail steeper than it is flowing.
    """
    fig, ax = plt.subplots(figsize=(5.6, 5.2), constrained_layout=True)
    t_lo, t_hi = math.inf, 0.0
    for (name, t), color in zip(lapses.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        t = np.asarray(t, float)
        t = t[t > 0]  # a copy, sorted in place
        t.sort()
        if t.size == 0:
            continue
        t_lo, t_hi = min(t_lo, t[0]), max(t_hi, t[-1])
        keep = _ccdf_points(t.size)
        ax.step(t[keep], 1.0 - keep / t.size, where="post", color=color, lw=1.4, label=name)
        f = fits.get(name)
        if f is not None:
            tt = np.geomspace(f.t_min, t.max(), 50)
            frac = f.n_tail / t.size
            ax.plot(tt, frac * (tt / f.t_min) ** (1.0 - f.alpha), "--", color=color, lw=1.2, label=_fit_label(f))
    if t_hi > 0:
        # alpha = 2 through the upper right quarter of the data's time range, where it crosses the tails
        t_ref = math.exp(math.log(t_lo) + 0.7 * (math.log(t_hi) - math.log(t_lo)))
        tt = np.geomspace(t_lo, t_hi, 20)
        ax.plot(tt, 0.3 * t_ref / tt, ":", color="0.45", lw=1.3,
                label=r"$\alpha = 2$ ($P \propto t^{-1}$): clogged at or below it, flowing if steeper")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(top=1.6)
    ax.set_xlabel(f"time lapse between consecutive passages $t$ ({unit})")
    ax.set_ylabel(r"$P(T \geq t)$")
    ax.grid(True, which="both", alpha=0.3)
    # below the axes: inside, the legend covered the steepest tail
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", fontsize=6.5, frameon=False)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
