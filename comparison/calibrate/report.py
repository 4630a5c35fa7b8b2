"""What a calibration says, in one wording for report.md, calibration.json and stdout (issue 23 item 1,
issue 25's calibration-report items).

:func:`calibration_status` decides the case from the law that ran the shell model:

1. **observation model rejected**: the law sits at p = 1 where the data move more than eq. ``min``
   passes at p = 1 (:func:`comparison.calibrate.laws.bound_info`, ``rejected``): no law p <= 1 fits
   under that observation model, so nothing about p is learned;
2. **not a calibration**: a parameter is not identified (on a bound of its box, an open side, or an
   interval wider than a factor 100 on its fitted scale; a table cell at p = 1 included);
3. **calibrated**: every parameter identified.

The parameter table printed under it is always the law it speaks about (:func:`law_md`); numbers are
printed with 3-4 significant digits (never a float's repr).
"""
from __future__ import annotations

import math

import pandas as pd

__all__ = ["status_of", "prediction_status", "calibration_status", "law_md", "comparison_md", "markov_text", "fmt", "report_markdown", "stdout_summary"]


def fmt(x, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; 'open' for None, 'n/a' for NaN."""
    if x is None:
        return "open"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.{digits}g}"


def calibration_status(law_fit) -> tuple[bool, str]:
    """``(calibrated, sentence)`` for the law that ran the shell model (module docstring: one of three
    cases). The sentence names the law and the numbers it rests on."""
    if law_fit is None:
        return False, "**Not a calibration:** no escape law was fitted."
    bound = getattr(law_fit, "bound", None) or {}
    if bound.get("rejected"):
        lo, hi = bound["ratio_ci"]
        return False, (f"**Not a calibration: the {law_fit.observation} observation model is rejected.** The "
                       f"{law_fit.law} law sits at p = 1 on {bound['saturated_share']:.0%} of the trials, where the "
                       f"data move {fmt(bound['ratio_to_bound'])} [{fmt(lo)}, {fmt(hi)}] times what eq. min passes at "
                       "p = 1 (the receiving shell's free fraction): no law p <= 1 fits these moves, so p is not "
                       "measured; the shell-model comparison below runs with the maximum-likelihood values.")
    loose = [k for k, ok in law_fit.identified.items() if not ok]
    if loose:
        on = set(bound.get("at_bound") or [])
        at = [k for k in loose if k in on]
        why = []
        if at:
            why.append(f"on a bound of the box: {_names(at)}")
        rest = [k for k in loose if k not in on]
        if rest:
            why.append(f"open or over-wide interval: {_names(rest)}")
        corner = f"; {law_fit.corner}" if getattr(law_fit, "corner", None) else ""
        return False, (f"**Not a calibration:** {len(loose)} of the {len(law_fit.identified)} parameters of the "
                       f"{law_fit.law} law are not identified ({'; '.join(why)}{corner}); the shell-model comparison "
                       "below runs with their maximum-likelihood values and does not test a calibrated p.")
    return True, (f"Calibrated: every parameter of the {law_fit.law} law is identified by the data (95 % profile "
                  "intervals closed, within a factor 100, none on a bound).")


def prediction_status(rp) -> tuple[bool, str]:
    """``(calibrated, sentence)`` for the law specification that ran the shell model on the record's own
    cells (:class:`comparison.calibrate.transfer.RecordPrediction`)."""
    f = rp.fit
    if rp.spec is not None:
        return True, (f"Calibrated: every parameter of '{rp.spec}' (the law and the units it fits) is identified by "
                      "the data (95 % profile intervals closed, within a factor 100, none on a bound); it was chosen "
                      "by held-out log-likelihood and runs the shell model on the record's own cells below.")
    loose = [k for k, ok in f.identified.items() if not ok]
    on = [k for k in loose if k in f.on_bound]
    return False, (f"**Not a calibration:** no law specification has every parameter identified; the shell model "
                   f"below runs the best held-out one, '{rp.used}', whose {_names(loose)} "
                   + ("are" if len(loose) > 1 else "is") + " not identified"
                   + (f" ({_names(on)} on a bound of the box)" if on else "") + ".")


def status_of(cal) -> tuple[bool, str]:
    """The headline of a calibration: about the specification that ran the shell model (the record's
    prediction when there is one, else the measured-units law)."""
    if getattr(cal, "prediction", None) is not None:
        ok, text = prediction_status(cal.prediction)
        lf = getattr(cal, "law_fit", None)
        if lf is not None:
            ok_lf, _ = calibration_status(lf)
            if not ok_lf:
                # the measured-units law is printed further down: the headline names it, never "Calibrated" alone
                loose = [k for k, v in lf.identified.items() if not v]
                why = ("its observation model is rejected (the data move more than p = 1 allows)"
                       if (getattr(lf, "bound", None) or {}).get("rejected") else
                       f"{len(loose)} of its {len(lf.identified)} parameters are not identified ({_names(loose)})")
                text += (f" The {lf.law} law at the measured units, reported below for comparison, is not a "
                         f"calibration: {why}.")
        return ok, text
    return calibration_status(getattr(cal, "law_fit", None))


def _names(keys, n: int = 6) -> str:
    return ", ".join(keys[:n]) + (f", ... ({len(keys)} in all)" if len(keys) > n else "")


def law_md(law_fit, *, max_rows: int = 40) -> str:
    """The parameters of ``law_fit`` (the law the status speaks about) as a markdown table."""
    from comparison.pipeline.report import markdown_table

    rows = []
    for k in list(law_fit.parameters)[:max_rows]:
        cb = law_fit.ci_bootstrap.get(k) if getattr(law_fit, "ci_bootstrap", None) else None
        rows.append({"parameter": k, "estimate [95 % profile]": law_fit.describe(k),
                     "identified": "yes" if law_fit.identified.get(k) else "no",
                     "bootstrap 95 %": "-" if cb is None else f"[{fmt(cb[0])}, {fmt(cb[1])}]"})
    md = markdown_table(pd.DataFrame(rows))
    if len(law_fit.parameters) > max_rows:
        md += f"\n({len(law_fit.parameters) - max_rows} more cells in calibration.json.)\n"
    return md


def comparison_md(table: pd.DataFrame) -> str:
    from comparison.pipeline.report import markdown_table

    cols = [c for c in ("quantity", "discrete", "model", "effect", "effect_lo", "effect_hi", "effect_kind", "verdict")
            if c in table.columns]
    return markdown_table(table[cols])


def markov_text(m: dict | None) -> str:
    """One sentence for the Markov test dict (``laws.MarkovTest.to_dict``), 3 significant digits."""
    if not m:
        return ""
    if m.get("statistic") is None:
        return f"Markov test: {m.get('note') or m.get('error', 'not testable')}."
    ci = m.get("odds_ratio_ci") or (None, None)
    return (f"Markov test ({m.get('law')} law, lag {m.get('lag')}): LR {fmt(m['statistic'])} on {m.get('df')} df, "
            f"p = {fmt(m.get('p_value'), 2)} (over-dispersion-corrected {fmt(m.get('p_value_quasi'), 2)}); odds ratio "
            f"{fmt(m.get('odds_ratio'))} [{fmt(ci[0])}, {fmt(ci[1])}].")


def _units_md(f) -> str:
    from comparison.pipeline.report import markdown_table

    rows = [{"parameter": k, "estimate [95 % profile]": f.describe(k),
             "identified": "yes" if f.identified.get(k) else ("held" if k not in f.ci else "no")}
            for k in f.parameters]
    return markdown_table(pd.DataFrame(rows))


def report_markdown(cal, *, status: str, laws_table: pd.DataFrame | None = None) -> str:
    """report.md of ``egress calibrate`` for a :class:`comparison.calibrate.pipeline.Calibration`."""
    from comparison.pipeline.report import markdown_table

    lf = getattr(cal, "law_fit", None)
    rp = getattr(cal, "prediction", None)
    u = cal.units
    md = [f"# Calibration: {cal.source}", "", status, "",
          f"Units: dr = {fmt(u.dr, 4)}, v0 = {fmt(u.v_free, 4)}, dt = {fmt(u.dt, 4)}, rho_max = {fmt(u.rho_max, 4)} "
          f"({'; '.join(f'{k}: {v}' for k, v in u.method.items())}).", ""]
    if rp is not None:
        md += [f"The record predicted on its own cells (capacities rho_max x its shells' areas), its initial occupancies "
               "and arrivals through its outermost cell, eq. eleven at its exit speed, over its window from the first "
               f"passage to the last ({'the record drains' if _drains(rp) else 'the record does not drain: no evacuation time'}). "
               f"Specification used: '{rp.used}'. {rp.reason}.", "",
               "Law specifications scored held out (log-likelihood per row):", "",
               markdown_table(rp.scores), "", f"'{rp.used}' fitted on the whole record:", "", _units_md(rp.fit), ""]
    md += ["Comparison with the record (mean outflow per sampling interval and per time unit, std/mean, stopped "
           "fraction, avalanches, lapses, the cells' content):", "", comparison_md(cal.comparison.table), ""]
    if lf is not None:
        cs = calibration_status(lf)[1]
        md += [f"The measured-units law ({lf.law}, observation model {lf.observation}, over-dispersion chi2/df = "
               f"{fmt(lf.dispersion)}): {cs}", "", law_md(lf), ""]
        if lf.bound.get("text"):
            md += [f"At the bound: {lf.bound['text']}.", ""]
        if getattr(cal, "comparison_classic", None) is not None:
            md += ["The shell model with it in the paper's cells (the measured units):", "",
                   comparison_md(cal.comparison_classic.table), ""]
    if getattr(cal, "selection", None) is not None:
        md += ["Escape laws at the measured units (held-out log-likelihood per row over folds, docs/calibration.md "
               "\"Escape laws\"):", ""]
        if laws_table is not None:
            md += [markdown_table(laws_table), ""]
        md += [f"Law used there: {lf.law}. {cal.selection.reason}.", ""]
        if cal.markov:
            md += [markov_text(cal.markov), ""]
    if not cal.sensitivity.empty:
        md += ["Sensitivity to the units (+-20 %, the paper's law):", "", markdown_table(cal.sensitivity), ""]
    md += ["Caveats: " + "; ".join(cal.caveats) + ".", "", "![p check](p_check.png) ![avalanches](avalanches.png)", ""]
    return "\n".join(md)


def _drains(rp) -> bool:
    return bool((rp.prediction.table["quantity"] == "evacuation time (steps)").any())


def stdout_summary(cal, *, out, files, calibrated: bool, status: str) -> dict:
    """The JSON ``egress calibrate`` prints: the same status sentence and the used law's parameters."""
    lf = getattr(cal, "law_fit", None)
    rp = getattr(cal, "prediction", None)
    if rp is not None:
        law, params = rp.used, {k: rp.fit.describe(k) for k in rp.fit.parameters}
    elif lf is not None:
        law, params = lf.law, {k: lf.describe(k) for k in lf.parameters}
    else:
        law, params = "paper", {k: cal.fit.describe(k) for k in ("beta", "gamma", "epsilon")}
    return {"out": str(out), "calibration": str(out / "calibration.json"), "files": files,
            "law": law, "calibrated": calibrated, "status": status, "parameters": params,
            "verdicts": {r["quantity"]: r["verdict"] for r in cal.comparison.table.to_dict("records")}}
