"""The vibrated-silo section's text and claims, from the tables of :mod:`comparison.studies.vibrated`
(arrest tails on arrests only, the unvibrated reference beside every vibrated case, D_c(Gamma))."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from comparison.pipeline.claims import Claim
from comparison.pipeline.report import markdown_table
from comparison.reports.hopper import silo_text

__all__ = ["vibrated_markdown", "vibrated_claims", "claim_key", "MIN_ARRESTS_GOAL"]

#: arrests per width the issue asks for (issue 26: ">= 200 arrests per width where affordable")
MIN_ARRESTS_GOAL = 200


def _g(x: Any, fmt: str = ".2f") -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "n/a"
    return format(v, fmt) if math.isfinite(v) else "n/a"


def claim_key(x: float) -> str:
    """``0.5 -> "0_5"``: a number inside a claim id."""
    return f"{float(x):g}".replace(".", "_").replace("-", "m")


def _command(scale: str) -> str:
    return f"egress reproduce --scale {scale} --only vibrated"


def _alpha_txt(r) -> str:
    if not math.isfinite(r.alpha):
        return str(r.verdict)
    return f"{r.alpha:.2f} [{r.ci_lo:.2f}, {r.ci_hi:.2f}] ({r.verdict}, {int(r.n_tail)} in the tail)"


def _key_widths(tails: pd.DataFrame, d) -> list[float]:
    """The widths a D_c result rests on: the bracket's two ends, else the widest fitted width."""
    ws = [w for w in (d.bracket_lo, d.bracket_hi) if math.isfinite(w)]
    g = tails[(tails.friction == d.friction) & (tails.gamma == d.gamma) & np.isfinite(tails.alpha)]
    if not ws and len(g):
        ws = [float(g.D.max())]
    return sorted(set(ws))


def vibrated_claims(*, tails: pd.DataFrame, dc: pd.DataFrame, ref: pd.DataFrame, cases: pd.DataFrame, scale: str,
                    seed: int) -> list[Claim]:
    """D_c per (friction, Gamma) with its interval or the reason there is none; alpha at the widths
    each D_c rests on (interval, verdict); the unvibrated silo's longest self-ended stop per friction."""
    out: list[Claim] = []
    cmd = _command(scale)
    scale = scale if scale in ("quick", "full") else "quick"  # a test's own scale counts as quick
    for d in dc.itertuples():
        mu, g = d.friction, d.gamma
        base = f"mu{claim_key(mu)}_gamma{claim_key(g)}"
        lab = f"mu = {mu:g}, Gamma = {g:g}"
        if d.bracketed:
            out.append(Claim(id=f"vibrated.d_c_{base}",
                             text=f"Vibrated silo ({lab}): clogging width D_c, where the arrest-time tail exponent "
                                  f"crosses 2 (arrests only), {{value}} {{interval}}; bracketed by a clogged width "
                                  f"{d.bracket_lo:g} d and flowing widths from {d.bracket_hi:g} d on",
                             value=float(d.D_c), interval=(d.D_c_lo, d.D_c_hi), unit="d",
                             method="alpha(D) interpolated at 2; interval where the bootstrap 95 % limits cross 2",
                             seeds=[seed], verdict="bracketed", command=cmd, scale=scale))
        else:
            out.append(Claim(id=f"vibrated.d_c_{base}",
                             text=f"Vibrated silo ({lab}): clogging width D_c on arrests only {{value}}",
                             value=None, reason=f"{d.statement}; widths {d.widths} d"
                                                + (f", undecided at {d.undecided_widths} d" if d.undecided_widths else ""),
                             method="verdicts of the arrest-time tail per width", seeds=[seed], verdict="undecided",
                             command=cmd, scale=scale))
        for w in _key_widths(tails, d):
            r = tails[(tails.friction == mu) & (tails.gamma == g) & (tails.D == w)].iloc[0]
            if not math.isfinite(r.alpha):
                out.append(Claim(id=f"vibrated.alpha_{base}_d{claim_key(w)}",
                                 text=f"Vibrated silo ({lab}, D = {w:g} d): arrest-time tail exponent alpha {{value}}",
                                 value=None, reason=f"{r.verdict}: {int(r.n_arrests)} arrests >= t_clog = "
                                                    f"{r.t_clog:.2f}, stopped {100 * r.stopped_fraction:.0f} % of "
                                                    f"the time, {int(r.n_open)} run(s) ended inside an arrest",
                                 method="comparison.stats.arrest_tail", seeds=[seed],
                                 verdict="clogged" if str(r.verdict).startswith("clogged") else "undecided",
                                 command=cmd, scale=scale))
                continue
            out.append(Claim(id=f"vibrated.alpha_{base}_d{claim_key(w)}",
                             text=f"Vibrated silo ({lab}, D = {w:g} d): arrest-time tail exponent alpha {{value}} "
                                  f"{{interval}} ({int(r.n_tail)} of {int(r.n_arrests)} arrests >= t_clog = "
                                  f"{r.t_clog:.2f}, t_min = {r.t_min:.2f}; CSN goodness of fit p = {_g(r.gof_p)})",
                             value=float(r.alpha), interval=(r.ci_lo, r.ci_hi),
                             method=f"comparison.stats.arrest_tail, {r.ci_kind} (t_min re-chosen per replicate)",
                             seeds=[seed], verdict=str(r.verdict), command=cmd, scale=scale))
    for mu, grp in ref.groupby("friction", sort=True):
        le = grp.longest_ended.to_numpy(float)
        cid = f"vibrated.unvibrated_longest_stop_mu{claim_key(mu)}"
        tail_txt = (f"{int(grp.n_open.sum())} of {int(grp.runs.sum())} runs ended inside a stop (permanent within "
                    "the run); vibrated arrests are counted from just above it")
        if not np.isfinite(le).any():
            out.append(Claim(id=cid, text=f"Unvibrated silo (mu = {mu:g}, amplitude 0): longest stop that ended by "
                                          f"itself {{value}}; {tail_txt}", value=None,
                             reason="no run had two exits after the transient", seeds=[seed], command=cmd, scale=scale))
            continue
        r = grp.iloc[int(np.nanargmax(le))]
        out.append(Claim(id=cid,
                         text=f"Unvibrated silo (mu = {mu:g}, same silo, amplitude 0): longest stop that ended by "
                              f"itself {{value}} time units (at D = {r.D:g} d); {tail_txt}",
                         value=float(r.longest_ended), interval=None, method="maximum over the reference runs",
                         seeds=[seed], command=cmd, scale=scale))
    return [_at_scale(c) for c in out]


#: what a quick-scale verdict adds: one short run per width decides nothing the full scale has not
QUICK_PREVIEW = " (quick scale, one short run per width: a preview; the full scale's claims decide)"


def _at_scale(c: Claim) -> Claim:
    """A full-scale claim under its own id (``vibrated.full_*``: it stands beside the quick one in
    docs/claims.json); a quick-scale verdict marked as a preview (:data:`QUICK_PREVIEW`)."""
    from dataclasses import replace

    from comparison.pipeline.claims import full_scale_id

    if c.scale == "full":
        return full_scale_id(c)
    return replace(c, text=c.text + QUICK_PREVIEW) if c.verdict else c


def _censored_text(tails: pd.DataFrame, dc: pd.DataFrame) -> str:
    """The bias of leaving the open arrests out of the tail, from ``alpha_censored``."""
    if "alpha_censored" not in tails:
        return ""
    t = tails[np.isfinite(tails.alpha) & np.isfinite(tails.alpha_censored)]
    shift = t[(t.alpha - t.alpha_censored) > 0.1]
    low = t[(t.alpha_censored <= 2) & ~t.verdict.isin(["clogged"])]
    below = t[t.ci_hi_censored <= 2] if "ci_hi_censored" in t else t.iloc[:0]
    lab = lambda r: f"mu = {r.friction:g}, Gamma = {r.gamma:g}, D = {r.D:g}"  # noqa: E731
    ends = []
    for d in dc.itertuples():
        for side, D in (("bracket_lo", d.bracket_lo), ("bracket_hi", d.bracket_hi)):
            r = t[(t.friction == d.friction) & (t.gamma == d.gamma) & (t.D == D)]
            if len(r):
                r = r.iloc[0]
                ends.append(f"{lab(r)} ({side}, {r.verdict}): {r.alpha:.2f} -> {r.alpha_censored:.2f}")
    return ("**Open arrests** (`alpha_censored`, `n_open_tail`): the tail fit leaves out the arrests still open when "
            "a run ended, and those are the longest where the silo stops for good. With them as right-censored values "
            "(the power-law MLE with censoring at the fit's own t_min) alpha is lower by more than 0.1 in "
            f"{len(shift)} of {len(t)} fitted cases"
            + (" (" + ", ".join(f"{lab(r)}: {r.alpha:.2f} -> {r.alpha_censored:.2f} with {int(r.n_open_tail)} open"
                                for r in shift.itertuples()) + ")" if len(shift) else "")
            + "; it is <= 2 where the verdict is not clogged at "
            + (", ".join(f"{lab(r)} ({r.verdict}, {r.alpha_censored:.2f})" for r in low.itertuples()) if len(low)
               else "no width")
            + "; its interval (a bootstrap of whole runs at that t_min, `ci_lo_censored`, `ci_hi_censored`) lies at or "
              "below 2 at "
            + (", ".join(f"{lab(r)} ({r.alpha_censored:.2f} [{r.ci_lo_censored:.2f}, {r.ci_hi_censored:.2f}], verdict "
                         f"{r.verdict})" for r in below.itertuples()) if len(below) else "no width")
            + ". So the verdicts on ended arrests lean towards flowing at the narrow widths, where runs end inside "
              "arrests, and D_c on them leans low. At the widths that bound D_c: "
            + ("; ".join(ends) if ends else "none fitted") + ".")


def vibrated_markdown(*, cfg, scale, seed, wall, sim_cpu, cases, ref, tails, dc, dist, flow, fit, **_):
    """The section's Markdown and summary numbers."""
    summary: dict[str, Any] = {"scale": scale, "wall_time_s": wall, "simulation_cpu_s": sim_cpu}
    f = cfg["frequency"]
    g_txt = ", ".join(f"{g:g} (A = {g / (2 * math.pi * f) ** 2:.3g} d)" for g in cfg["gammas"])
    n_tot = int(cases.n_arrests.sum())
    bad = cases[~cases.resolved] if "resolved" in cases else cases.iloc[:0]
    res_txt = (f"Every case was physically resolved (largest contact penetration {cases.max_penetration.max():.3g} d "
               f"<= 0.1 d, no disk outside the walls)." if bad.empty else
               f"**{len(bad)} case(s) not physically resolved** (penetration > 0.1 d or disks outside the walls: "
               + ", ".join(f"mu = {r.friction:g}, Gamma = {r.gamma:g}, D = {r.D:g}" for r in bad.itertuples())
               + "): they are no result and take no part in D_c.")
    ref_show = ref[["friction", "D", "runs", "exits", "n_ended", "ended_median", "ended_max", "longest_ended", "n_open",
                    "open_min", "open_median", "permanent_fraction", "t_perm"]]
    show = tails[["friction", "gamma", "D", "W", "t_perm", "t_clog", "n_arrests", "ref_over_floor", "n_between", "t_min", "n_tail", "alpha", "ci_lo", "ci_hi", "verdict", "gof_p", "R_lognormal",
                  "p_lognormal", "R_truncated_power_law", "p_truncated_power_law", "alpha_floor", "verdict_floor",
                  "t_data", "ref_over_data", "alpha_data", "verdict_data", "alpha_2x", "verdict_2x", "n_open",
                  "stopped_fraction", "alpha_censored", "ci_lo_censored", "ci_hi_censored", "n_open_tail"]]
    few = tails[tails.n_arrests < MIN_ARRESTS_GOAL]
    width = (tails.ci_hi - tails.ci_lo).to_numpy(float)
    n_arr = tails.n_arrests.to_numpy(float)
    ok = np.isfinite(width) & (n_arr > 0)
    few_txt = (f"{len(few)} of {len(tails)} cases have fewer than {MIN_ARRESTS_GOAL} arrests ("
               + ", ".join(f"mu = {r.friction:g}, Gamma = {r.gamma:g}, D = {r.D:g}: {int(r.n_arrests)}"
                           for r in few.itertuples()) + ")"
               if len(few) else f"every case has at least {MIN_ARRESTS_GOAL} arrests")
    if ok.sum() >= 3:
        slope = float(np.polyfit(np.log(n_arr[ok]), np.log(width[ok]), 1)[0])
        few_txt += (f"; across the fitted cases the interval's width scales as n_arrests^{slope:.2f} (1/sqrt(n) "
                    f"would be -0.5), so a case with a quarter of the arrests has an interval about "
                    f"{4 ** -slope:.1f} times as wide")
        summary["ci_width_exponent"] = slope
    dc_lines = []
    for r in dc.itertuples():
        if r.bracketed:
            dc_lines.append(f"mu = {r.friction:g}, Gamma = {r.gamma:g}: **D_c = {r.D_c:.2f} d [{_g(r.D_c_lo)}, "
                            f"{_g(r.D_c_hi)}]** ({r.statement}; {r.n_arrests_total} arrests, {r.n_tail_total} in "
                            f"the tails)")
        else:
            dc_lines.append(f"mu = {r.friction:g}, Gamma = {r.gamma:g}: **{r.statement}** (widths {r.widths} d"
                            + (f"; undecided at {r.undecided_widths} d" if r.undecided_widths else "")
                            + (f"; to decide, if alpha stayed and the interval shrank as 1/sqrt(runs): "
                               f"{r.to_decide}" if getattr(r, "to_decide", "") else "") + ")")
    summary.update(D_c={f"mu={r.friction:g},Gamma={r.gamma:g}": (float(r.D_c) if r.bracketed else r.statement)
                        for r in dc.itertuples()},
                   alpha={f"mu={r.friction:g},Gamma={r.gamma:g},D={r.D:g}": r.alpha for r in tails.itertuples()},
                   n_arrests=n_tot, unresolved_cases=int(len(bad)))
    cens_txt = _censored_text(tails, dc)
    vib = flow[flow.gamma > 0]
    w_txt = ("W under vibration / the unvibrated Beverloo fit (a = 3/2"
             + (f", C = {fit.C:.3f}, k = {fit.k:.2f}" if fit is not None else ", too few widths: ratio to the unvibrated W")
             + "): " + ", ".join(f"Gamma = {r.gamma:g}, D = {r.D:g}: {r.ratio:.3f} +- {r.ratio_se:.3f} "
                                 f"(z = {r.z:+.1f} against the unvibrated run)" for r in vib.itertuples()) + ".")
    summary.update(W_ratio={f"Gamma={r.gamma:g},D={r.D:g}": r.ratio for r in vib.itertuples()})
    lr = tails[np.isfinite(tails.alpha)]
    rej = lr[lr.gof_p <= 0.1] if "gof_p" in lr else lr.iloc[:0]
    gof_txt = ("CSN goodness of fit not computed at this scale" if not np.isfinite(lr.gof_p).any() else
               f"the power law is rejected (CSN p <= 0.1) in {len(rej)} of {int(np.isfinite(lr.gof_p).sum())} fitted "
               "cases" + (" (" + ", ".join(f"mu = {r.friction:g}, Gamma = {r.gamma:g}, D = {r.D:g}: p = {r.gof_p:.3f}"
                                             for r in rej.itertuples()) + ")" if len(rej) else ""))
    added = cfg.get("replicates_added") or {}
    added_txt = ("" if not added else " (runs added to judge a width: "
                 + ", ".join(f"mu = {mu:g}, Gamma = {g:g}, D = {D:g}: {cfg['replicates'] + n} runs"
                             for (mu, g, D), n in sorted(added.items())) + ")")
    md = f"""
The container of the pymunk silo moves as a kinematic body, y(t) = A sin(2 pi f t) with f = {f:g} per
sqrt(d/g), Gamma = A (2 pi f)^2 / g = {g_txt}; the unclogging protocol is off, so every arrest ends by
itself. Silo {silo_text(cfg['keys'])}; {cfg['replicates']} run(s) x {cfg['duration'] - cfg['transient']:g}
time units per case{added_txt}; beside every (friction, D) the **same silo without vibration** (amplitude 0, bit for bit
the unvibrated silo), {cfg['reference_replicates']} run(s) x {cfg['reference_duration'] - cfg['transient']:g}
time units. Scale `{scale}`, seed {seed}, {wall:.0f} s wall, {sim_cpu:.0f} CPU s of simulation, {n_tot} arrests
in all. {res_txt}

![vibrated silo](vibrated.png)

**What counts as an arrest** (issue 26). Without vibration the silo also stops and restarts by itself for
a while before it clogs for good, so a threshold of 2 time units mixes such transient stops with arches
that only vibration breaks. Each case's t_clog is the larger of the silo's stop threshold
{cfg['keys']['t_clog']:g} and `t_perm`, just above the longest stop the unvibrated silo ended by itself at that
(friction, D): in the reference runs no stop that long ever ended without vibration. `ref_over_floor` is
how many self-ended unvibrated stops the stop threshold alone would have let in, `n_between` how many
vibrated arrests the rule drops for that; the fit at the stop threshold (`alpha_floor`), at the gap in the
case's own lapses (`t_data`, `choose_t_clog`; `ref_over_data` unvibrated stops above it) and at twice
t_clog (`alpha_2x`) stands beside.

**Unvibrated reference** (`vibrated_reference.csv`; stops >= {cfg['keys']['t_clog']:g} time units; `n_ended`
stops ended by themselves, their median and longest, `longest_ended` the longest lapse of any length;
`n_open` runs that ended inside a stop (permanent within the run), `open_min`/`open_median` how long those
had lasted; `permanent_fraction` = n_open / (n_open + n_ended)):

{markdown_table(ref_show)}

**Arrest-time tail on arrests only** (`vibrated_alpha.csv`; `comparison.stats.arrest_tail`: lapses >= t_clog,
t_min >= t_clog chosen by KS and re-chosen in each of {cfg['n_resamples']} bootstrap replicates, whose 95 %
interval gives the verdict -- clogged if it lies at or below 2, flowing above 2 (Zuriguel et al., Sci. Rep. 4,
7324 (2014)); CSN goodness-of-fit p from {cfg.get('n_gof', 0)} replicates; R > 0 favours the power law over the
lognormal / truncated power law, p its Vuong / nested p; `n_open` runs ended inside an arrest whose censored
length is not in the tail). {gof_txt}. Arrests per case: {few_txt}.

{markdown_table(show)}

{cens_txt}

**Clogging transition** (`vibrated_critical_width.csv`; D_c is bracketed by the widest clogged width and the
narrowest width from which every wider judged width flows; the point where alpha(D) crosses 2, the interval
where the bootstrap limits do; "clogged (no tail fit)": too few arrests to fit, stopped most of the time with
an arrest open at the end): {'; '.join(dc_lines)}.

**Avalanche sizes and flow times** (`vibrated_distributions.csv`; at each case's t_clog; geometric law of the
sizes by parametric bootstrap, exponential flow times by `scipy.stats.goodness_of_fit`, KS, refit):

{markdown_table(dist)}

**Flow rate under vibration** (`vibrated_flow.csv`; free-flowing widths, silo {silo_text(cfg['flow_keys'])},
{cfg['flow_replicates']} x {cfg['flow_duration'] - cfg['transient']:g} time units): {w_txt} Janda et al. (2009): vibration
hardly changes the flow rate.

{markdown_table(flow)}
"""
    if scale == "quick":
        md += ("\nAt the quick scale each case has one short run of "
               f"{cfg['duration'] - cfg['transient']:g} time units: its verdicts and D_c statements are quick-scale "
               "only (a handful of arrests per case, intervals several times wider than at `--scale full`, no "
               "goodness of fit); `--scale full` gives the numbers.\n")
    return md, summary
