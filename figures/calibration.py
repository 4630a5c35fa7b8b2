"""Figures of the calibration: fitted p against binned moved/n, cross-validation, accuracy vs cost.

Functions take DataFrames (documented in comparison.calibrate) and a path; they never simulate.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = ["draw_p_check", "draw_crossval", "draw_accuracy_cost", "draw_profiles", "draw_regimes", "draw_heldout",
           "draw_gap_profile", "draw_transfer"]


def draw_p_check(binned: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Observed moved/n (Wilson 95 % bars) and fitted P per density bin, one colour per radius band
    (:func:`comparison.calibrate.crossval.binned_p`)."""
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    for i, (band, g) in enumerate(binned.groupby("r_band", sort=False)):
        c = f"C{i}"
        obs = g[np.isfinite(g["p_obs"])]
        if len(obs):
            yerr = np.clip([obs["p_obs"] - obs["p_lo"], obs["p_hi"] - obs["p_obs"]], 0.0, None)  # rounding at p = 0, 1
            ax.errorbar(obs["fill"], obs["p_obs"], yerr=yerr, fmt="o", ms=4,
                        color=c, capsize=2, label=f"observed, r/dr {band}")
        fit = g[np.isfinite(g["p_fit"])].sort_values("fill")
        if len(fit):
            # a band with one density bin is a single point: marked, so a legend entry is never a line
            # that is not drawn (issue 25)
            ax.plot(fit["fill"], fit["p_fit"], "-" if len(fit) > 1 else "none", marker="_" if len(fit) > 1 else "D",
                    ms=6, color=c, lw=1.5, label=f"fitted P, r/dr {band}")
    ax.set_xlabel(r"density $\rho/\rho_{\max}$")
    ax.set_ylabel("fraction moved per step, moved/n")
    ax.set_ylim(0, 1.02)
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_crossval(sizes: dict[str, np.ndarray], path: str | Path, *, title: str) -> None:
    """Complementary CDF of avalanche sizes (particles per uninterrupted outflow), one line per source."""
    fig, ax = plt.subplots(figsize=(5.0, 3.8))
    empty = []
    for i, (name, s) in enumerate(sizes.items()):
        s = np.sort(np.asarray(s, float))
        if s.size == 0:
            # said in the legend and on the axes: a missing line is not a line hidden under another
            ax.plot([], [], color=f"C{i}", label=f"{name}: no avalanche in the record")
            empty.append(name)
            continue
        ccdf = 1.0 - np.arange(s.size) / s.size
        ax.step(s, ccdf, where="post", color=f"C{i}", label=f"{name} (n={s.size})")
    if empty:
        ax.text(0.03, 0.04, "no avalanche: " + ", ".join(empty) + "\n(it never stopped for a whole step)",
                transform=ax.transAxes, fontsize=7, color="0.3")
    ax.set_yscale("log")
    # sources whose sizes differ by decades (a shell model's few-particle avalanches beside a record's
    # hundreds) need a log size axis, or the smaller CCDF is a vertical line on the y axis
    drawn = [np.asarray(v, float) for v in sizes.values() if np.size(v)]
    if drawn and all(v.min() > 0 for v in drawn):
        lo, hi = min(v.min() for v in drawn), max(v.max() for v in drawn)
        if hi > 10 * lo:
            ax.set_xscale("log")
    ax.set_xlabel("avalanche size s (particles)")
    ax.set_ylabel(r"$P(S \geq s)$")
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_accuracy_cost(df: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Relative 95 % interval width of each parameter against simulated time (log-log), with the
    1/sqrt(T) slope for reference. Columns: ``source``, ``T``, ``parameter``, ``rel_width``."""
    fig, ax = plt.subplots(figsize=(5.2, 3.9))
    d = df.dropna(subset=["rel_width"]).copy()
    # the sources' clocks differ (hopper: sqrt(d/g); crowds and real rooms: s), so each is drawn
    # against T over its own shortest record: the slopes compare, the units never mix on one axis
    t_min = d.groupby("source")["T"].transform("min")
    d["T_rel"] = d["T"] / t_min
    units = {src: ("s" if any(w in str(src).lower() for w in ("crowd", "wuppertal", "ao_", "experiment", "room"))
                   else r"$\sqrt{d/g}$") for src in d["source"].unique()}
    for i, ((src, par), g) in enumerate(d.groupby(["source", "parameter"], sort=False)):
        ax.loglog(g["T_rel"], g["rel_width"], "o-", color=f"C{i}", ms=4,
                  label=f"{src}: {par} ($T_{{min}}$ = {g['T'].min():.3g} {units[src]})")
    if not d.empty:
        t = np.array([1.0, d["T_rel"].max()])
        y0 = d["rel_width"].median()
        ax.loglog(t, y0 * np.sqrt(t[0] / t), "k--", lw=1, label=r"$\propto T^{-1/2}$")
    ax.set_xlabel(r"simulated time relative to the source's shortest record, $T/T_{min}$")
    ax.set_ylabel("relative 95 % interval width")
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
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
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_regimes(df: pd.DataFrame, path: str | Path, *, thresholds: dict, title: str) -> None:
    """Stopped fraction against D/dr (Fig. 2c): the hopper on the shell clock (steps without exit) and
    its clog time fraction, the shell model with each fitted p, and each fit's threshold 2/gamma
    with its 95 % band. ``df``: :data:`comparison.calibrate.part_hopper.REGIME_COLUMNS`;
    ``thresholds``: label -> (D/dr, lo, hi) (hi None = open)."""
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    hop = df.drop_duplicates("D_over_dr").sort_values("D_over_dr")
    ax.plot(hop["D_over_dr"], hop["hopper_stopped_fraction"], "ko", ms=6, label="hopper: steps without exit")
    ax.plot(hop["D_over_dr"], hop["hopper_clog_stopped_fraction"], "ks", mfc="none", ms=6,
            label="hopper: time in clogs (t_clog, kicks)")
    if "nokick_stopped_fraction" in hop.columns:
        ax.plot(hop["D_over_dr"], hop["nokick_stopped_fraction"], "kx", ms=7, mew=1.5,
                label="hopper without kicks: steps without exit")
    for i, (name, g) in enumerate(df.groupby("fit", sort=False)):
        g = g.sort_values("D_over_dr")
        c = f"C{i}"
        yerr = np.clip([g["shell_stopped_fraction"] - (g["hopper_stopped_fraction"] + g["stopped_lo"]),
                        (g["hopper_stopped_fraction"] + g["stopped_hi"]) - g["shell_stopped_fraction"]], 0.0, None)
        ax.errorbar(g["D_over_dr"], g["shell_stopped_fraction"], yerr=yerr, fmt="-^", color=c, ms=5, capsize=2,
                    label=f"shell model, {name} fit")
    xmax = float(df["D_over_dr"].max()) * 1.05
    for i, (label, (d, lo, hi)) in enumerate(thresholds.items()):
        c = f"C{i}"
        hi_ = xmax if hi is None or not np.isfinite(hi) else min(hi, xmax)
        lo_ = max(lo or 0.0, 0.0)
        if hi_ > lo_:
            ax.axvspan(lo_, hi_, color=c, alpha=0.12)
        if np.isfinite(d) and d <= xmax:
            ax.axvline(d, color=c, ls="--", lw=1, label=f"{label} = {d:.3g}")
        else:
            ax.plot([], [], color=c, ls="--", lw=1, label=f"{label} = {d:.3g} (off scale)")
    ax.set_xlim(0, xmax)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(r"orifice width $D/\Delta r$ ($\Delta r$ = 1 disk diameter)")
    ax.set_ylabel(r"stopped fraction (steps of $\Delta t$ without outflow)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_heldout(table: pd.DataFrame, path: str | Path, *, title: str, goal: float = 0.05) -> None:
    """Held-out mean outflow error per record and fold, (model - discrete)/discrete with its 95 %
    interval, the selected law and ``paper`` side by side, and the goal's +-``goal`` band
    (``table``: :data:`comparison.calibrate.crossval.HELDOUT_COLUMNS` rows)."""
    t = table[table["quantity"] == "mean outflow per step"]
    records = list(dict.fromkeys(t["record"]))
    fig, ax = plt.subplots(figsize=(max(5.5, 0.9 * len(records) + 2), 4.0))
    ax.axhspan(-100 * goal, 100 * goal, color="0.88", label=f"goal: within {goal:.0%}")
    ax.axhline(0.0, color="0.4", lw=0.8)
    for j, (law, mk) in enumerate((("selected", "o"), ("paper", "s"))):
        g = t[t["law"] == law]
        if g.empty:
            continue
        x = np.array([records.index(r) for r in g["record"]], float) + (j - 0.5) * 0.3 + 0.05 * g["fold"].to_numpy()
        y = 100 * g["effect"].to_numpy(float)
        err = np.clip([y - 100 * g["effect_lo"].to_numpy(float), 100 * g["effect_hi"].to_numpy(float) - y], 0, None)
        ax.errorbar(x, y, yerr=err, fmt=mk, ms=5, capsize=2, color=f"C{j}",
                    label="selected law" if law == "selected" else "paper's law")
    ax.set_xticks(range(len(records)))
    ax.set_xticklabels([r.replace("experiment:", "").replace("wuppertal2018_", "W") for r in records], rotation=30,
                       ha="right", fontsize=8)
    drained = "error_kind" in t and bool((t["error_kind"] != "window mean outflow").any())
    ax.set_ylabel("held-out outflow error (%)\nno bar: model drained first, N / evac. time" if drained
                  else "held-out mean outflow error (%)")
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_gap_profile(per_shell: pd.DataFrame, path: str | Path, *, title: str) -> None:
    """Observed moves over the most eq. ``min`` passes at p = 1, shell by shell (log scale), one line per
    record with its 95 % band; the line 1 is the bound no law p <= 1 exceeds. ``per_shell``: columns
    ``record, shell, ratio, lo, hi`` (:class:`comparison.calibrate.crossval.GapCapacityTest`.per_shell
    with a ``record`` column)."""
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    for i, (rec, g) in enumerate(per_shell.groupby("record", sort=False)):
        g = g.sort_values("shell")
        c = f"C{i % 10}"
        ax.plot(g["shell"], g["ratio"], "-o", ms=3, lw=1.3, color=c, label=str(rec))
        ax.fill_between(g["shell"], g["lo"], g["hi"], color=c, alpha=0.18, lw=0)
    ax.axhline(1.0, color="k", lw=1.0, ls="--", label="p = 1 (the most any law p <= 1 passes)")
    ax.set_yscale("log")
    ax.set_xlabel("shell j (1 = next to the exit half-disc)")
    ax.set_ylabel("observed moves / allowed at p = 1")
    ax.set_title(textwrap.fill(title, 58), fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def draw_transfer(table: pd.DataFrame, path: str | Path, *, title: str, goal: float = 0.10) -> None:
    """Held-out mean outflow error per record, one marker per law specification, with the 95 %
    interval and the goal's +-``goal`` band (``table``: rows of
    :func:`comparison.calibrate.transfer.leave_one_out` with quantity ``mean outflow per step``, best
    through :func:`comparison.calibrate.transfer.outflow_errors`, which judges a record that drains by its
    evacuation time: those points have no interval). A specification whose parameters were not all
    identified in that fold is drawn hollow."""
    t = table[table["quantity"] == "mean outflow per step"]
    records = list(dict.fromkeys(t["record"]))
    specs = list(dict.fromkeys(t["spec"]))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(records) + 3), 4.4))
    ax.axhspan(-100 * goal, 100 * goal, color="0.88", label=f"goal: within {goal:.0%}")
    ax.axhline(0.0, color="0.4", lw=0.8)
    w = 0.7 / max(1, len(specs))
    markers = "osD^vP*X"
    for j, spec in enumerate(specs):
        g = t[t["spec"] == spec]
        x = np.array([records.index(r) for r in g["record"]], float) - 0.35 + (j + 0.5) * w
        y = 100 * g["effect"].to_numpy(float)
        err = np.clip([y - 100 * g["effect_lo"].to_numpy(float), 100 * g["effect_hi"].to_numpy(float) - y], 0, None)
        ident = g["identified"].to_numpy(bool)
        c = f"C{j % 10}"
        for filled in (True, False):
            m = ident == filled
            if not m.any():
                continue
            ax.errorbar(x[m], y[m], yerr=err[:, m], fmt=markers[j % len(markers)], ms=5, capsize=2, color=c,
                        mfc=c if filled else "white",
                        label=spec + ("" if filled else " (not identified)"))
    ax.set_xticks(range(len(records)))
    ax.set_xticklabels([str(r).replace("wuppertal2018_", "W").replace("hopper ", "") for r in records], rotation=35,
                       ha="right", fontsize=7)
    drained = "error_kind" in t and bool((t["error_kind"] != "window mean outflow").any())
    ax.set_ylabel("held-out outflow error (%)\nno bar: model drained first, N / evac. time" if drained
                  else "held-out mean outflow error (%)")
    lim = np.nanmax(np.abs(100 * t["effect"].to_numpy(float))) if len(t) else 20.0
    ax.set_ylim(-min(max(30.0, 1.15 * lim), 250.0), min(max(30.0, 1.15 * lim), 250.0))
    ax.set_title(textwrap.fill(title, 70), fontsize=10)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
