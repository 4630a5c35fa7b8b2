"""The figures issue 25 found hard to read, drawn from small synthetic tables and inspected as drawn:
legends that cover no data, labels inside the figure and clear of the curves, every curve inside
its panel, the reference lines the text relies on, one interval per fit."""
from __future__ import annotations

import types

import matplotlib
import matplotlib.colors as mcolors
import matplotlib.figure
import numpy as np
import pandas as pd
import pytest

matplotlib.use("Agg")


@pytest.fixture
def drawn(monkeypatch):
    """Keep every figure a drawing function saves (drawn, so extents are final)."""
    figs = []
    save = matplotlib.figure.Figure.savefig

    def keep(self, *a, **k):
        save(self, *a, **k)
        figs.append(self)

    class Kept(list):
        def __getitem__(self, i):
            fig = list.__getitem__(self, i)
            # pyplot.close detaches the canvas: draw again on an Agg canvas, as saved, for final extents
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            FigureCanvasAgg(fig).draw()
            return fig

    figs = Kept()

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    return figs


def _points_display(ax):
    """Every drawn data point of the axes' lines and markers, in display coordinates, inside the axes."""
    pts = []
    for line in ax.get_lines():
        xy = np.asarray(line.get_xydata(), float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy):
            pts.append(line.get_transform().transform(xy))
    for coll in ax.collections:
        off = np.asarray(coll.get_offsets(), float)
        if off.size:
            pts.append(coll.get_offset_transform().transform(off))
    if not pts:
        return np.zeros((0, 2))
    pts = np.concatenate(pts)
    box = ax.get_window_extent()
    inside = (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)
    return pts[inside]


def _covered(ax, legend) -> int:
    box = legend.get_window_extent()
    p = _points_display(ax)
    return int(np.sum((p[:, 0] > box.x0) & (p[:, 0] < box.x1) & (p[:, 1] > box.y0) & (p[:, 1] < box.y1)))


def _within_figure(fig, artist) -> bool:
    box, fb = artist.get_window_extent(), fig.bbox
    return box.x0 >= fb.x0 - 1 and box.x1 <= fb.x1 + 1 and box.y0 >= fb.y0 - 1 and box.y1 <= fb.y1 + 1


# --- Fig. 2 -----------------------------------------------------------------------------------------

def _fig2_inputs():
    rows = []
    for v, shift in (("paper", 0.0), ("particles", 1.0)):
        for depth, default, n_of in (("open", True, lambda r0: int(240 + 17 * r0)), ("30", False, lambda r0: 30)):
            for r0 in (1.5, 2.0, 2.5, 3.0, 4.0, 4.5, 5.0, 5.5, 6.0, 8.0, 10.0):
                flowing = r0 > 2.5
                rows.append(dict(variant=v, default_depth=default, depth=depth, r0_over_dr=r0, n_shells=n_of(r0),
                                 members=3, mean_outflow=0.0, relative_std=(6.0 / r0 + shift) if flowing else np.nan,
                                 relative_std_se=0.1, stopped_fraction=float(np.clip(1.2 - r0 / 6 + 0.1 * shift, 0, 1)),
                                 stopped_fraction_se=0.01, members_flowing=3 if flowing else 0,
                                 members_free=0, members_jammed=0))
    regimes = pd.DataFrame(rows)
    s = np.arange(1, 41)
    sizes = pd.concat([pd.DataFrame({"variant": v, "size": s, "count": np.maximum(0, 900 * 0.8 ** s).astype(int),
                                     "expected": 900 * 0.8 ** s, "band_lo": 800 * 0.8 ** s, "band_hi": 1000 * 0.8 ** s})
                       for v in ("paper", "particles")], ignore_index=True)
    fit = types.SimpleNamespace(n=3000, mean=5.0, ci=(4.8, 5.2), p_value=0.3, n_resamples=99)
    return sizes, {"paper": fit, "particles": fit}, regimes


def test_fig2_reference_widths_are_labelled_clear_of_the_curves_and_c_has_no_legend(drawn, tmp_path):
    from figures.fig2 import draw_fig2

    draw_fig2(*_fig2_inputs(), tmp_path / "fig2.png", r_crit_qin=5.09)
    fig = drawn[-1]
    b, c = fig.axes[1], fig.axes[2]
    for ax in (b, c):
        assert not ax.texts, "labels in the data area run into the curves: they belong on the top axis"
        # points of one series are joined in the order of r0 (the open depth differs per r0)
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), float)
            x = x[np.isfinite(x)]
            if x.size > 2 and line.get_linestyle() not in ("None", ""):
                assert np.all(np.diff(x) >= 0), "a series drawn out of r0 order"
    tops = [t.get_text() for ax in fig.axes for sec in ax.child_axes for t in sec.get_xticklabels()
            if "crit" in t.get_text()]
    assert len(tops) == 2  # r_crit(Q_in) named above (b) and (c)
    # (b) and (c) draw the same series: one legend, below the panels, where it covers nothing
    assert b.get_legend() is None and c.get_legend() is None and len(fig.legends) == 1


# --- accuracy of the continuum schemes ---------------------------------------------------------------

def test_accuracy_continuum_defines_n_and_keeps_every_label_inside(drawn, tmp_path):
    from figures.accuracy_continuum import draw_accuracy

    rows = [dict(scheme=s, case=c, n_cells=n, seconds=1e-4 * n * (k + 1), error=10.0 ** -(k + 1) * (50 / n) ** (1 + k % 2))
            for k, s in enumerate(("godunov", "muscl-mc-rk2", "wb", "wb2-mc-rk2")) for c in ("steady", "shock", "transient")
            for n in (50, 100, 200, 400, 800, 1600)]
    draw_accuracy(pd.DataFrame(rows), tmp_path / "acc.png")
    fig = drawn[-1]
    texts = [t for ax in fig.axes for t in ax.texts] + list(fig.texts)
    for t in texts:
        assert _within_figure(fig, t), f"{t.get_text()!r} falls outside the figure"
    title = fig._suptitle.get_text()
    assert "N = 50, 100, 200, 400, 800, 1600" in title and "cells" in title
    for ax in fig.axes:
        assert ax.get_legend() is None or _covered(ax, ax.get_legend()) == 0


# --- accuracy of the shell model ----------------------------------------------------------------------

def test_accuracy_shell_labels_fit_their_panel(drawn, tmp_path):
    from figures.accuracy_shell import draw_accuracy_shell

    steps = np.repeat([1000, 3000, 10000, 30000, 100000], 3)
    ci = pd.DataFrame({"steps": steps, "member": np.tile([0, 1, 2], 5), "wall_s": steps * 1e-5 + np.tile([1.0, 0, 0], 5),
                       "mean_outflow": 1.6, "ci_outflow": 8.0 / np.sqrt(steps), "naive_ci_outflow": 1.6 / np.sqrt(steps),
                       "mean_avalanche": 60.0, "ci_avalanche": 600 / np.sqrt(steps), "ci_avalanche_geom": 400 / np.sqrt(steps)})
    conv = pd.DataFrame({"dr": [0.4, 0.2, 0.1, 0.05], "l1": [4e-3, 2e-3, 1e-3, 5e-4], "wall_s": [3e-4, 8e-4, 2e-3, 8e-3]})
    draw_accuracy_shell(ci, conv, tmp_path / "acc_shell.png")
    fig = drawn[-1]
    for ax in fig.axes:
        label = ax.yaxis.label
        assert label.get_window_extent().height <= ax.get_window_extent().height, \
            f"y label {label.get_text()!r} is taller than its panel"
        assert _within_figure(fig, ax.title)
    # the wall-time axis takes the fastest member (the first run of a process compiles the kernels)
    middle = fig.axes[1]
    assert min(middle.get_lines()[0].get_xdata()) == pytest.approx(1000 * 1e-5)


# --- Fig. 2 against depth -------------------------------------------------------------------------------

def test_fig2_convergence_colours_read_in_print_and_the_leak_stays_in_its_panel(drawn, tmp_path):
    from figures.fig2_convergence import draw_fig2_convergence

    rows = []
    for r0 in (2.6, 3.0, 3.5, 4.0, 4.5, 5.0):
        for depth, n in (("30", 30), ("60", 60), ("120", 120), ("open", 320), ("640", 640)):
            v = min(0.38, r0 / 10) if n < 60 else r0 / 3
            rows.append(dict(depth=depth, r0_over_dr=r0, n_shells=n, mean_outflow=v, mean_outflow_ci=0.02,
                             relative_std=2 / r0, relative_std_ci=0.1, stopped_fraction=1 - r0 / 8,
                             stopped_fraction_ci=0.02, mean_avalanche=r0 ** 2, mean_avalanche_ci=1.0))
    nn = np.unique(np.geomspace(30, 640, 40).astype(int))
    draw_fig2_convergence(pd.DataFrame(rows), tmp_path / "conv.png",
                          leak=pd.DataFrame({"n_shells": nn, "inlet_leak": 0.0125 * (4.0 + nn)}))
    fig = drawn[-1]
    for ax in fig.axes:
        for line in ax.get_lines():
            r, g, b = mcolors.to_rgb(line.get_color())
            assert 0.2126 * r + 0.7152 * g + 0.0722 * b < 0.6, f"{line.get_label()}: too light for print"
    a = fig.axes[0]
    top = a.get_ylim()[1]
    leak = [ln for ln in a.get_lines() if "leak" in ln.get_label()][0]
    assert np.nanmax(leak.get_ydata()) <= top
    assert any("leak grows" in t.get_text() for t in a.texts), "where the leak goes is said"


# --- lapse CCDF ---------------------------------------------------------------------------------------

def _tail(**kw):
    base = dict(alpha=2.9, ci=(2.6, 3.2), ci_bootstrap=None, t_min=0.12, n_tail=80, verdict="flowing",
                gof_p_value=float("nan"))
    base.update(kw)
    return types.SimpleNamespace(**base)


def test_lapse_ccdf_draws_the_alpha_2_line_and_the_verdicts_interval(drawn, tmp_path):
    from figures.lapses import draw_lapse_ccdf

    rng = np.random.default_rng(1)
    lap = {"a": 0.1 * (1 - rng.random(300)) ** (-1 / 1.9), "b": 0.1 * (1 - rng.random(300)) ** (-1 / 1.5)}
    fits = {"a": _tail(ci_bootstrap=(1.93, 2.80), verdict="undecided", gof_p_value=0.5),
            "b": _tail(alpha=2.5, gof_p_value=0.005)}
    draw_lapse_ccdf(lap, fits, tmp_path / "lapses.png")
    fig = drawn[-1]
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    ref = [ln for ln in ax.get_lines() if "alpha = 2" in ln.get_label()]
    assert len(ref) == 1
    x, y = np.asarray(ref[0].get_xdata()), np.asarray(ref[0].get_ydata())
    assert np.polyfit(np.log(x), np.log(y), 1)[0] == pytest.approx(-1.0)  # P(T >= t) ~ t^(1 - alpha)
    fit_a = next(lab for lab in labels if "1.93" in lab)
    assert "[1.93, 2.80]" in fit_a and "2.60" not in fit_a, "the bootstrap interval the verdict uses, only"
    assert any("power law rejected" in lab for lab in labels), "a tail fit that misses the data says so"
    legend = fig.legends[0] if fig.legends else ax.get_legend()
    assert _covered(ax, legend) == 0


# --- avalanche sizes --------------------------------------------------------------------------------------

def _hist(counts):
    s = np.arange(1, len(counts) + 1)
    n = float(np.sum(counts))
    pmf = 0.25 * 0.75 ** (s - 1)
    return pd.DataFrame({"size": s, "count": counts, "expected": n * pmf, "band_lo": 0.8 * n * pmf,
                         "band_hi": 1.2 * n * pmf})


def test_a_few_avalanches_are_drawn_on_a_linear_axis_with_zeros_marked(drawn, tmp_path):
    from figures.avalanches import draw_size_histogram

    counts = [2, 1, 2, 0, 1, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 1]  # sizes reach 18
    draw_size_histogram(_hist(counts), tmp_path / "h.png")
    ax = drawn[-1].axes[0]
    assert ax.get_yscale() == "linear"
    fit = [ln for ln in ax.get_lines() if "geometric" in ln.get_label()][0]
    assert max(fit.get_xdata()) >= 18 and min(fit.get_ydata()) >= ax.get_ylim()[0]
    zeros = [ln for ln in ax.get_lines() if "no avalanche" in ln.get_label()][0]
    assert len(zeros.get_xdata()) == counts.count(0)


def test_many_avalanches_use_a_log_axis_that_shows_the_fit_at_the_largest_size(drawn, tmp_path):
    from figures.avalanches import draw_size_histogram

    counts = (2000 * 0.25 * 0.75 ** np.arange(30)).astype(int)
    draw_size_histogram(_hist(counts), tmp_path / "h.png")
    ax = drawn[-1].axes[0]
    assert ax.get_yscale() == "log"
    fit = [ln for ln in ax.get_lines() if "geometric" in ln.get_label()][0]
    assert min(fit.get_ydata()) >= ax.get_ylim()[0], "the fit is cut off by the axis"


def test_crossval_sizes_decades_apart_get_a_log_size_axis(drawn, tmp_path):
    from figures.calibration import draw_crossval

    draw_crossval({"discrete": np.arange(1, 400), "shell model (fitted p)": np.array([1.0, 1, 2, 1, 3])},
                  tmp_path / "av.png", title="t")
    assert drawn[-1].axes[0].get_xscale() == "log"
