"""Calibration figures as drawn (issue 25): every legend entry stands for something drawn."""
from __future__ import annotations

import numpy as np
import pandas as pd


def _figure_of(draw, monkeypatch, *args, **kw):
    import matplotlib.pyplot as plt

    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    draw(*args, **kw)
    return kept[-1]


def test_p_check_legend_has_no_entry_for_a_line_not_drawn(monkeypatch, tmp_path):
    from figures.calibration import draw_p_check

    # band "3-4" has a single density bin (a one-point "line" used to be a legend entry with nothing drawn);
    # band "4-9" has a bin with no fitted P
    binned = pd.DataFrame({
        "r_band": ["1-3", "1-3", "3-4", "4-9", "4-9"], "fill": [0.5, 0.9, 0.95, 0.8, 0.9],
        "p_obs": [0.4, 0.2, 0.3, 0.1, 0.05], "p_lo": [0.3, 0.1, 0.2, 0.05, 0.01], "p_hi": [0.5, 0.3, 0.4, 0.2, 0.1],
        "p_fit": [0.38, 0.22, 0.31, np.nan, np.nan], "n": 10, "moved": 2})
    fig = _figure_of(draw_p_check, monkeypatch, binned, tmp_path / "p.png", title="t")
    ax = fig.axes[0]
    handles, labels = ax.get_legend_handles_labels()
    for h, lab in zip(handles, labels):
        line = h[0] if isinstance(h, tuple) else (h.lines[0] if hasattr(h, "lines") else h)
        visible_line = line.get_linestyle() not in ("None", "none", "") and len(line.get_xdata()) > 1
        visible_marker = line.get_marker() not in ("None", "none", "", None) and len(line.get_xdata()) >= 1
        assert visible_line or visible_marker, lab
    assert "fitted P, r/dr 4-9" not in labels  # nothing fitted there, nothing in the legend
    assert "fitted P, r/dr 3-4" in labels
