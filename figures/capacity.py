"""The crowd's capacity (issue 18): fitted sets against the three measured rooms, specific flow
against bottleneck width."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["draw_capacity", "draw_specific_flow", "draw_frontier", "draw_room_frontier"]

_SHORT = {"wuppertal2018_040_c_56_h-": "Wuppertal 040\n(0.5 m)", "wuppertal2018_030_c_56_h0": "Wuppertal 030\n(0.5 m)",
          "ao_300": "AO_300\n(3 m)"}


def draw_capacity(summary: pd.DataFrame, path) -> Path:
    """(a) simulated / measured capacity per room and parameter set (seed mean +- sd), the 10 %
    goal as a band; (b) mean |N_sim(t) - N_exp(t)| / people per room and set, the 5 % goal.

    summary : rows ``set``, ``room``, ``capacity_sim``, ``capacity_sd``, ``capacity_exp``, ``nt_rel``.
    """
    # per room: the joint fit, the fit that did not see this room ("loo:<room>"), the reference sets
    summary = summary.copy()
    held = summary["set"] == "loo:" + summary["room"]
    summary.loc[held, "set"] = "held out"
    summary = summary[~summary["set"].str.startswith("loo:")]
    order = {"joint": 0, "held out": 1, "paper": 2, "johansson2007": 3, "issue9": 4}
    sets = sorted(dict.fromkeys(summary["set"]), key=lambda s: (order.get(s, 4), s))
    rooms = list(dict.fromkeys(summary["room"]))
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.8), constrained_layout=True)
    w = 0.8 / max(1, len(sets))
    x = np.arange(len(rooms))
    for k, s in enumerate(sets):
        d = summary[summary["set"] == s].set_index("room").reindex(rooms)
        ratio = d["capacity_sim"] / d["capacity_exp"]
        err = d["capacity_sd"].fillna(0) / d["capacity_exp"]
        label = {"held out": "fitted on the other two rooms (prediction)", "joint": "fitted on all three rooms",
                 "paper": "Helbing et al. 2000 (published bodies)", "issue9": "issue-9 flow fit"}.get(s, s)
        a.bar(x + (k - (len(sets) - 1) / 2) * w, ratio, w, yerr=err, capsize=2, label=label, color=f"C{k}")
        b.bar(x + (k - (len(sets) - 1) / 2) * w, 100 * d["nt_rel"], w, color=f"C{k}")
    a.axhspan(0.9, 1.1, color="0.85", zorder=0, label="goal: within 10 %")
    a.axhline(1.0, color="k", lw=0.8)
    b.axhline(5.0, color="k", ls="--", lw=0.8, label="goal: 5 %")
    for ax in (a, b):
        ax.set_xticks(x, [_SHORT.get(r, r) for r in rooms], fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    a.set_ylabel("capacity simulated / measured")
    a.set_title("(a) capacity")
    b.set_ylabel(r"mean $|N_{sim}(t) - N_{exp}(t)|$ (% of the people)")
    b.set_title("(b) the whole passage record N(t)")
    a.set_xlabel("room (capacity: flow between the 20 % and 80 % passages)", fontsize=8)
    b.set_xlabel("room", fontsize=8)
    handles, labels = [], []
    for ax in (a, b):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def draw_specific_flow(widths: pd.DataFrame, measured: pd.DataFrame, path, *, band=(1.6, 2.0),
                       band_label: str = "published") -> Path:
    """(a) capacity against bottleneck width (runs and mean) with the published band of specific
    flow drawn as capacity = J_s b; (b) specific flow capacity / width, the band and the measured
    rooms.

    widths : rows ``width_m``, ``capacity``, ``specific_flow`` (and ``form``: one line per form);
    measured : ``room``, ``width_m``, ``capacity``.
    """
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.0), constrained_layout=True)
    widths = widths if "form" in widths else widths.assign(form="simulated")
    bb = np.linspace(0.0, max(3.2, float(widths.width_m.max()) * 1.05), 50)
    a.fill_between(bb, band[0] * bb, band[1] * bb, color="0.85", label=f"{band_label} {band[0]:g}-{band[1]:g} /(m s)")
    a.plot(widths.width_m, widths.capacity, ".", color="0.5", ms=4, label="single runs")
    b.axhspan(*band, color="0.85", label=f"{band_label} range")
    b.plot(widths.width_m, widths.specific_flow, ".", color="0.5", ms=4)
    for k, (form, g) in enumerate(widths.groupby("form", sort=False)):
        m = g.groupby("width_m").mean(numeric_only=True).reset_index()
        a.plot(m.width_m, m.capacity, "o-", color=f"C{k}", label=f"{form} (mean)")
        b.plot(m.width_m, m.specific_flow, "o-", color=f"C{k}", label=f"{form} (mean)")
    a.plot(measured.width_m, measured.capacity, "s", color="C3", ms=7, mfc="none", mew=1.5, label="measured rooms")
    a.set_xlabel("bottleneck width b (m)")
    a.set_ylabel("capacity (persons/s)")
    a.set_title("(a) flow against width")
    b.plot(measured.width_m, measured.capacity / measured.width_m, "s", color="C3", ms=7, mfc="none", mew=1.5,
           label="measured rooms")
    b.set_xlabel("bottleneck width b (m)")
    b.set_ylabel("specific flow capacity / b (1/(m s))")
    b.set_title("(b) specific flow")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    path = Path(path)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def pareto_front(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the points not dominated in (x, y), both minimised, sorted by x."""
    order = np.lexsort((y, x))
    keep, best = [], np.inf
    for i in order:
        if y[i] < best:
            keep.append(i)
            best = y[i]
    return np.array(keep, dtype=int)


def draw_frontier(design: pd.DataFrame, marks: pd.DataFrame, path, *, goal=(0.10, 0.05)) -> Path:
    """Per room: every design point's |capacity error| against its N(t) error (mean |dN| /
    people), the Pareto front of each model form, the goal box, and the marked sets.

    design : rows ``form``, ``room``, ``cap_err``, ``nt_rel`` (seed means of one design point).
    marks : rows ``label``, ``room``, ``cap_err``, ``nt_rel`` (e.g. the held-out predictions).
    """
    rooms = list(dict.fromkeys(design["room"]))
    fig, axes = plt.subplots(1, len(rooms), figsize=(4.2 * len(rooms), 4.2), constrained_layout=True, squeeze=False)
    styles = {"circular": ("tab:blue", "o"), "elliptical": ("tab:orange", "^")}
    mk = ["*", "D", "s", "P", "X", "v"]
    labels = list(dict.fromkeys(marks["label"])) if len(marks) else []
    for ax, room in zip(axes[0], rooms):
        d = design[design["room"] == room]
        for form, g in d.groupby("form"):
            c, m = styles.get(form, ("tab:gray", "."))
            x, y = np.abs(g["cap_err"].to_numpy(float)), g["nt_rel"].to_numpy(float)
            ax.scatter(x, y, s=10, color=c, marker=m, alpha=0.35, label=f"{form} design ({len(g)})")
            f = pareto_front(x, y)
            ax.step(x[f], y[f], where="post", color=c, lw=1.5, label=f"{form} front")
        ax.add_patch(plt.Rectangle((0, 0), goal[0], goal[1], fill=True, alpha=0.15, color="tab:green", lw=0,
                                   label="goal"))
        for k, lab in enumerate(labels):
            r = marks[(marks["label"] == lab) & (marks["room"] == room)]
            if len(r):
                ax.scatter(np.abs(r["cap_err"]), r["nt_rel"], marker=mk[k % len(mk)], s=70, color="black",
                           facecolor="white" if k % 2 else "black", zorder=5, label=lab)
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_yscale("log")
        ax.set_xlim(0, max(1.0, float(np.abs(d["cap_err"]).max()) * 1.1))
        ax.set_xlabel("|capacity error| (simulated / measured − 1)")
        ax.set_ylabel("N(t) error: mean |ΔN| / people")
        ax.set_title(_SHORT.get(room, room).replace("\n", " "))
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle("What the social force can reach in each room: capacity error against N(t) error")
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def draw_room_frontier(design: pd.DataFrame, path, *, narrow: tuple[str, ...], wide: str, goal: float = 0.10,
                       marks: pd.DataFrame | None = None) -> Path:
    """The tension between a narrow and a wide bottleneck: every design point's capacity error in
    the ``narrow`` rooms (mean over them) against its error in the ``wide`` room, the goal box
    (both within ``goal``), the Pareto front of |errors| and the marked sets; colour = the point's
    desired speed (m/s) when the design has it.

    design : rows ``point``, ``room``, ``cap_err`` (seed means; one form). marks : rows ``label``,
    ``narrow``, ``wide`` (capacity errors)."""
    piv = design.pivot_table(index="point", columns="room", values="cap_err", aggfunc="mean")
    piv = piv.dropna(subset=[*narrow, wide])
    x = piv[list(narrow)].mean(axis=1).to_numpy(float)
    y = piv[wide].to_numpy(float)
    fig, ax = plt.subplots(figsize=(6.4, 5.2), constrained_layout=True)
    c = None
    if "desired_speed" in design:
        c = design.groupby("point").desired_speed.first().reindex(piv.index).to_numpy(float)
    sc = ax.scatter(x, y, c=c, s=18, cmap="viridis", alpha=0.8, label=f"design points ({len(x)})")
    if c is not None:
        fig.colorbar(sc, ax=ax, label="desired speed v0 (m/s)")
    f = pareto_front(np.abs(x), np.abs(y))
    ax.plot(x[f], y[f], "k-", lw=1, alpha=0.6, label="front of |errors|")
    ax.add_patch(plt.Rectangle((-goal, -goal), 2 * goal, 2 * goal, color="tab:green", alpha=0.2, lw=0,
                               label=f"goal: both within {goal:.0%}"))
    if marks is not None:
        for k, r in enumerate(marks.itertuples()):
            ax.scatter([r.narrow], [r.wide], marker="*DsPX"[k % 5], s=90, color="black", zorder=5, label=r.label)
    ax.axhline(0, color="0.5", lw=0.6)
    ax.axvline(0, color="0.5", lw=0.6)
    ax.set_xlabel("capacity error, 0.5 m bottleneck (Wuppertal runs, mean)")
    ax.set_ylabel("capacity error, 3 m bottleneck (AO_300)")
    ax.set_title("One crowd in a narrow and a wide bottleneck")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    path = Path(path)
    fig.savefig(path, dpi=140)
    plt.close(fig)
    return path
