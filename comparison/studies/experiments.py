"""Study: the avalanche and time-lapse statistics applied to real pedestrian bottleneck data.

The shipped experiments (:mod:`comparison.records.datasets`) are non-competitive runs that never clog;
they anchor *continuous* flow: the escape-event extraction must reproduce PedPy's reference
numbers, and the clogging criterion (Zuriguel et al. 2014: the mean lapse diverges for a tail
exponent alpha <= 2) must come out "flowing".
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from comparison.stats.avalanches import avalanche_sizes, time_lapses
from comparison.records.datasets import DATASETS, flow_summary
from comparison.records.record import from_dataset
from comparison.pipeline.progress import Progress
from comparison.pipeline.report import ReportSection, markdown_table
from comparison.stats import tail_exponent

__all__ = ["reproduce", "lapse_table"]

# t_clog values (s) for the burst-count sensitivity: around the 1 s scale quoted for sheep.
T_CLOG = (0.5, 1.0, 1.5, 2.0)


def lapse_table(*, seed: int, n_bootstrap: int, n_gof: int = 0) -> tuple[pd.DataFrame, dict, dict]:
    """Per-experiment flow summary, tail exponent and burst counts; plus lapses and fits."""
    rows, lapses, fits = [], {}, {}
    rng = np.random.SeedSequence(seed)
    for i, (name, ds) in enumerate(DATASETS.items()):
        t = from_dataset(name).events["t"].to_numpy()
        lap = time_lapses(t)
        fit = tail_exponent(lap, n_bootstrap=n_bootstrap, n_gof=n_gof, seed=rng.spawn(1)[0])
        lapses[name], fits[name] = lap, fit
        s = flow_summary(t)
        row = {"experiment": name, "width_m": ds.width_m, "passages": s["n"], "flow_per_s": s["flow"],
               "flow_per_m_s": s["flow"] / ds.width_m, "gap_median_s": s["gap_median"],
               "gap_max_s": s["gap_max"], "alpha": fit.alpha, "alpha_lo": fit.ci[0], "alpha_hi": fit.ci[1],
               "t_min_s": fit.t_min, "n_tail": fit.n_tail, "tail_gof_p": fit.gof_p_value,
               "verdict": fit.verdict}
        for tc in T_CLOG:
            sizes = avalanche_sizes(event_times=t, t_clog=tc, censored="flag")
            row[f"bursts_tclog_{tc:g}s"] = int(len(sizes))
        rows.append(row)
    return pd.DataFrame(rows), lapses, fits


def reproduce(out_dir: Path, *, scale: str, seed: int, progress: Progress) -> ReportSection:
    """Report section: real bottleneck passages, time lapses and the clogging criterion."""
    from figures.lapses import draw_lapse_ccdf

    progress(0.0, "experiments: escape events")
    table, lapses, fits = lapse_table(seed=seed, n_bootstrap=200 if scale == "full" else 0,
                                      n_gof=999 if scale == "full" else 199)
    table.to_csv(out_dir / "experiments_lapses.csv", index=False)
    draw_lapse_ccdf(lapses, fits, out_dir / "experiments_lapses.png")
    progress(1.0, "experiments done")
    show = table[["experiment", "passages", "flow_per_s", "flow_per_m_s", "gap_median_s", "gap_max_s",
                  "alpha", "alpha_lo", "alpha_hi", "n_tail", "tail_gof_p", "verdict"]]
    bursts = table[["experiment"] + [c for c in table.columns if c.startswith("bursts_")]]
    md = (
        "Passages through the measurement line of three real bottleneck experiments shipped in "
        "`comparison/data/pedestrian_bottleneck/` (first crossing per person, PedPy's rule). "
        "Passage counts, flows and time gaps equal PedPy 1.5.1's published values (tested in "
        "`tests/test_experiments.py`). The power-law tail exponent alpha of the lapse distribution "
        "(continuous MLE, t_min by KS minimisation, exact chi-square interval) is well above 2 for "
        "all three, i.e. a finite mean lapse: flowing, not clogging, as expected for these "
        "non-competitive runs. `tail_gof_p` is the parametric-bootstrap KS p-value of the Pareto "
        "tail (t_min re-chosen in every replicate). For AO_300 it is small: its lapses are whole "
        "frames of 1/16 s, and a continuous power law is a poor description of a tail that spans "
        "only a few frame values; its alpha is a rough index, not a measured exponent.\n\n"
        + markdown_table(show) + "\n"
        "Bursts (clog = lapse > t_clog) as a function of t_clog, the sensitivity the statistics "
        "notes ask for (counts include the censored first and last burst):\n\n"
        + markdown_table(bursts) + "\n"
        "![time lapses](experiments_lapses.png)\n"
    )
    summary = {r["experiment"]: {"passages": int(r["passages"]), "flow_per_s": float(r["flow_per_s"]),
                                 "alpha": float(r["alpha"]), "verdict": r["verdict"]}
               for r in table.to_dict("records")}
    return ReportSection(title="Real bottleneck passages: time lapses and the clogging criterion",
                         markdown=md, key="experiments", summary=summary,
                         files=["experiments_lapses.csv", "experiments_lapses.png"])
