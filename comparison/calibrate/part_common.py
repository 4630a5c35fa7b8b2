"""Shared pieces of the calibration study: its scales and the report helpers that every part uses.

:mod:`comparison.studies.calibration` (the section) and its parts
:mod:`comparison.calibrate.part_hopper` and :mod:`comparison.calibrate.part_crowd`
import these from here, so the parts do not import the section that calls them (no import circle).
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from comparison.calibrate import PARAMS, fit_p
from comparison.pipeline.report import markdown_table

__all__ = ["SCALES", "widths_vs_time", "comp_md", "fit_md", "write_cal", "summ"]

SCALES = {
    "quick": dict(rt_steps=2000, rt_members=2, exp_members=50, n_boot=50, hop_duration=60.0, hop_n=600,
                  hop_width=30.0, crowd_n=100, crowd_room=10.0, shell_members=5),
    "full": dict(rt_steps=8000, rt_members=10, exp_members=400, n_boot=400, hop_duration=300.0, hop_n=1200,
                 hop_width=40.0, crowd_n=200, crowd_room=15.0, shell_members=20),
}
def widths_vs_time(source: str, transitions: pd.DataFrame, *, dr: float, rho_max: float, fractions,
                   wall_per_time: float, observation: str = "gap") -> pd.DataFrame:
    """Relative 95 % profile-interval widths when fitting only the first fraction of the record."""
    t = transitions["t"].to_numpy()
    t0, t1 = t.min(), t.max()
    rows = []
    for fr in fractions:
        cut = t0 + fr * (t1 - t0)
        sub = transitions[t <= cut]
        T = float(cut - t0)
        try:
            f = fit_p(sub, dr=dr, rho_max=rho_max, observation=observation)
        except ValueError:
            continue
        for k in PARAMS:
            c = f.ci[k]
            w = (c[1] - c[0]) / f.mle[k] if (c is not None and None not in c and f.mle[k] > 0) else math.nan
            rows.append({"source": source, "T": T, "wall_s": T * wall_per_time, "parameter": k, "mle": f.mle[k],
                         "rel_width": w, "identified": f.identified[k], "n_obs": f.n_obs})
    return pd.DataFrame(rows)


def comp_md(cal) -> str:
    t = cal.comparison.table[["quantity", "discrete", "model", "effect", "effect_lo", "effect_hi", "effect_kind",
                              "verdict"]]
    return markdown_table(t)


def fit_md(cal) -> str:
    """The parameters of the law that ran the shell model (the paper's when no other was fitted)."""
    if getattr(cal, "law_fit", None) is not None:
        from comparison.calibrate.report import law_md

        return law_md(cal.law_fit)
    rows = [{"parameter": k, "estimate": cal.fit.describe(k),
             "bootstrap 95 %": ("-" if cal.fit.ci_bootstrap[k] is None else
                                f"[{cal.fit.ci_bootstrap[k][0]:.3g}, {cal.fit.ci_bootstrap[k][1]:.3g}]")}
            for k in PARAMS]
    return markdown_table(pd.DataFrame(rows))


def write_cal(out: Path, tag: str, cal, files: list[str]) -> None:
    from comparison.pipeline.store import write_json
    from figures.calibration import draw_crossval, draw_p_check

    cal.binned.to_csv(out / f"calibration_{tag}_p.csv", index=False)
    cal.comparison.table.to_csv(out / f"calibration_{tag}_crossval.csv", index=False)
    if not cal.sensitivity.empty:
        cal.sensitivity.to_csv(out / f"calibration_{tag}_sensitivity.csv", index=False)
        files.append(f"calibration_{tag}_sensitivity.csv")
    write_json(out / f"calibration_{tag}.json", cal.to_json())
    draw_p_check(cal.binned, out / f"calibration_{tag}_p.png", title=f"{cal.source}: moved/n vs fitted P")
    draw_crossval({"discrete": cal.comparison.sizes_discrete, "shell model (fitted p)": cal.comparison.sizes_model},
                  out / f"calibration_{tag}_avalanches.png", title=f"{cal.source}: avalanche sizes")
    files += [f"calibration_{tag}_p.csv", f"calibration_{tag}_crossval.csv", f"calibration_{tag}.json",
              f"calibration_{tag}_p.png", f"calibration_{tag}_avalanches.png"]


def summ(cal) -> dict:
    return {"units": cal.units.to_dict(), "parameters": {k: cal.fit.describe(k) for k in PARAMS},
            "mle": cal.fit.mle, "identified": cal.fit.identified, "dispersion": cal.fit.dispersion,
            "verdicts": {r["quantity"]: r["verdict"] for r in cal.comparison.table.to_dict("records")}}
