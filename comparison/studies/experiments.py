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
from comparison.stats import arrest_tail
from comparison.stats.arrests import MIN_TAIL

__all__ = ["reproduce", "lapse_table"]

# t_clog values (s) for the burst-count sensitivity: around the 1 s scale quoted for sheep.
T_CLOG = (0.5, 1.0, 1.5, 2.0)
#: the clog threshold (s) of the arrest-tail fit: the 1 s scale quoted for sheep (Zuriguel et al. 2014),
#: about 1.2 median lapses at Wuppertal and 8 at AO_300; the fit is repeated at every T_CLOG value
TAIL_T_CLOG = 1.0


def lapse_table(*, seed: int, n_bootstrap: int, n_gof: int = 0) -> tuple[pd.DataFrame, dict, dict]:
    """Per-experiment flow summary, tail exponent and burst counts; plus lapses and fits."""
    rows, lapses, fits = [], {}, {}
    rng = np.random.SeedSequence(seed)
    for i, (name, ds) in enumerate(DATASETS.items()):
        t = from_dataset(name).events["t"].to_numpy()
        lap = time_lapses(t)
        n_arrests = int(np.count_nonzero(lap >= TAIL_T_CLOG))
        try:
            fit = arrest_tail(lap, t_clog=TAIL_T_CLOG, n_bootstrap=n_bootstrap, n_gof=n_gof, seed=rng.spawn(1)[0],
                              compare=False, t_clog_values=())
        except ValueError:  # fewer arrests than a tail needs: nothing clogs
            fit = None
        lapses[name], fits[name] = lap, fit
        s = flow_summary(t)
        nan = float("nan")
        row = {"experiment": name, "width_m": ds.width_m, "passages": s["n"], "flow_per_s": s["flow"],
               "flow_per_m_s": s["flow"] / ds.width_m, "gap_median_s": s["gap_median"],
               "gap_max_s": s["gap_max"], "t_clog_s": TAIL_T_CLOG, "n_arrests": n_arrests,
               "alpha": fit.alpha if fit else nan, "alpha_lo": fit.ci[0] if fit else nan,
               "alpha_hi": fit.ci[1] if fit else nan, "t_min_s": fit.t_min if fit else nan,
               "n_tail": fit.n_tail if fit else 0, "tail_gof_p": fit.gof_p_value if fit else nan,
               "verdict": fit.verdict if fit else f"no arrests to fit ({n_arrests} lapses >= {TAIL_T_CLOG:g} s)"}
        for tc in T_CLOG:  # the same fit at other thresholds, whether or not 1 s leaves a tail
            try:
                row[f"alpha_tclog_{tc:g}s"] = arrest_tail(lap, t_clog=tc, n_bootstrap=0, compare=False,
                                                          t_clog_values=()).alpha
            except ValueError:
                row[f"alpha_tclog_{tc:g}s"] = nan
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
    draw_lapse_ccdf(lapses, {k: f for k, f in fits.items() if f is not None}, out_dir / "experiments_lapses.png")
    progress(1.0, "experiments done")
    show = table[["experiment", "passages", "flow_per_s", "flow_per_m_s", "gap_median_s", "gap_max_s",
                  "n_arrests", "alpha", "alpha_lo", "alpha_hi", "n_tail", "tail_gof_p", "verdict"]]
    sens = table[["experiment"] + [c for c in table.columns if c.startswith("alpha_tclog_")]]
    bursts = table[["experiment"] + [c for c in table.columns if c.startswith("bursts_")]]
    fitted = table[table["n_tail"] > 0]
    tail_txt = ("No record has enough arrests for a tail." if fitted.empty else
                "Verdicts of the fitted tails: " + "; ".join(f"{r.experiment}: {r.verdict}" for r in fitted.itertuples())
                + (" (every interval above 2: a finite mean lapse, not clogging, as expected)."
                   if (fitted["alpha_lo"] > 2).all() else "."))
    md = (
        "Passages through the measurement line of three real bottleneck experiments shipped in "
        "`comparison/data/pedestrian_bottleneck/` (first crossing per person, PedPy's rule). "
        "Passage counts, flows and time gaps equal PedPy 1.5.1's published values (tested in "
        "`tests/test_experiments.py`). The arrest-time tail (`comparison.stats.arrest_tail`) is fitted "
        f"on the arrests only, lapses >= t_clog = {TAIL_T_CLOG:g} s (the 1 s scale quoted for sheep), "
        "t_min >= t_clog by KS and re-chosen in every bootstrap replicate; the verdict uses that "
        "bootstrap interval. These non-competitive runs hardly arrest ("
        + "; ".join(f"{r.experiment}: {r.n_arrests} of {r.passages - 1} lapses >= {TAIL_T_CLOG:g} s, longest "
                    f"{r.gap_max_s:.2f} s" for r in table.itertuples())
        + f"; a record with fewer than {MIN_TAIL} arrests gets no tail and no claim). {tail_txt} "
        "`tail_gof_p` is the Clauset-Shalizi-Newman bootstrap p of the power law (t_min re-chosen in every replicate); with a few dozen arrests it has "
        "little power. AO_300's lapses are whole frames of 1/16 s.\n\n"
        + markdown_table(show) + "\n"
        "alpha at other thresholds (the same fit at t_clog = " + ", ".join(f"{v:g}" for v in T_CLOG)
        + " s; not available: too few arrests):\n\n" + markdown_table(sens) + "\n"
        "Bursts (clog = lapse > t_clog) as a function of t_clog, the sensitivity the statistics "
        "notes ask for (counts include the censored first and last burst):\n\n"
        + markdown_table(bursts) + "\n"
        "![time lapses](experiments_lapses.png)\n"
    )
    summary = {r["experiment"]: {"passages": int(r["passages"]), "flow_per_s": float(r["flow_per_s"]),
                                 "alpha": float(r["alpha"]), "alpha_lo": float(r["alpha_lo"]),
                                 "alpha_hi": float(r["alpha_hi"]), "n_arrests": int(r["n_arrests"]),
                                 "verdict": r["verdict"]}
               for r in table.to_dict("records")}
    return ReportSection(title="Real bottleneck passages: time lapses and the clogging criterion",
                         markdown=md, key="experiments", summary=summary,
                         files=["experiments_lapses.csv", "experiments_lapses.png"])
