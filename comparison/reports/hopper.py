"""The hopper section's text: the Markdown of :func:`comparison.studies.hopper.reproduce` from its
tables and fits (verdicts against the published laws, the accuracy-versus-cost table), and the
section's summary numbers."""
from __future__ import annotations

import math
from typing import Any
import numpy as np
from comparison.pipeline.report import markdown_table
from comparison.analysis.granular import (BLOCK, n_for_fill, P_TOL, S_STAR, S_TOL, W_TOL, acceptable_settings,
                                          clogging_width, saturation)


def silo_text(keys: dict) -> str:
    extra = "".join(f", {k} = {v:g}" for k, v in keys.items() if k not in ("width", "fill_height"))
    return (f"width {keys['width']:g} d, nominal fill height {keys['fill_height']:g} d, "
            f"N = {n_for_fill(keys['width'], keys['fill_height'])}{extra}")


def format_ci(ci) -> str:
    return f"[{ci[0]:.3g}, {ci[1]:.3g}]"


def hopper_markdown(*, cfg, scale, other_scale, seed, wall, walls, wsum, fit, fit32, fit_tab, silo, avt, mean_fits,
                    dstar, gof, lrt, lap, crun, acc, mu, runs, tcl, choices=None, dstar_p=None):
    """The section's Markdown and summary from the study's tables and fits; ``other_scale``: (name,
    (work here, work there) or None) for the other scale's cost estimate."""
    summary: dict[str, Any] = {"scale": scale, "wall_time_s": wall, "part_wall_time_s": walls}
    # --- Beverloo verdict
    a_ci = fit.ci["a"] if fit.ci else (fit.a - 1.96 * fit.se["a"], fit.a + 1.96 * fit.se["a"])
    inside = a_ci[0] <= 1.5 <= a_ci[1]
    z = (fit.a - 1.5) / fit.se["a"] if fit.se["a"] > 0 else math.inf
    a_txt = (f"The free exponent is a = {fit.a:.3f} +- {fit.se['a']:.3f} (bootstrap 95 % CI {format_ci(a_ci)}): "
             + ("**consistent with the 2D Beverloo exponent 3/2**" if inside else
                f"**3/2 lies outside the interval** ({z:+.1f} standard errors)") + ".")
    chi_txt = (f"The free fit has chi2/dof = {fit.chi2:.1f}/{fit.dof} (p = {fit.p_value:.2g}), the a = 3/2 fit "
               f"{fit32.chi2:.1f}/{fit32.dof} (p = {fit32.p_value:.2g}) with the block-mean errors; ")
    if fit32.p_value < 0.01 and fit.p_value >= 0.01:
        chi_txt += "the data resolve a departure from 3/2 that a free exponent absorbs."
    elif fit.p_value < 0.01:
        chi_txt += ("even the free law misfits beyond the statistical errors: W = C (D - k)^a holds only "
                    "approximately over D = 3...10 (Mankoc et al. 2007: the (D - kd) correction holds over a limited "
                    "range; their law adds a factor (1 - e^{-b(D/d-1)}/2)).")
    else:
        chi_txt += "both describe the data within their errors."
    summary.update(beverloo_C=fit.C, beverloo_k=fit.k, beverloo_a=fit.a, beverloo_se=fit.se, beverloo_ci=fit.ci,
                   beverloo_chi2=fit.chi2, beverloo_dof=fit.dof, beverloo_a32_C=fit32.C, beverloo_a32_k=fit32.k,
                   beverloo_a32_p=fit32.p_value, a_consistent_with_3_2=bool(inside))
    sw = silo[silo.vary == "width"]
    sh = silo[silo.vary == "height"]
    L_sat = saturation(sw, "width") if len(sw) > 1 else math.nan
    H_sat = saturation(sh, "fill_height") if len(sh) > 1 else math.nan
    D_s = cfg["silo_D"]
    def sat_txt(x_sat, d, col, what, unit_txt):
        xs = sorted(d[col])
        if not math.isfinite(x_sat) or x_sat >= xs[-1]:
            lo, hi = d.sort_values(col).W.iloc[[0, -1]]
            return (f"W does **not** saturate in {what} on the tested grid ({col} {xs[0]:g}...{xs[-1]:g} d: "
                    f"W = {lo:.2f} ... {hi:.2f})")
        return f"W agrees (within 2 standard errors) with the largest {what}'s from {col} = {x_sat:g} d ({unit_txt(x_sat)})"
    silo_txt = (f"At D = {D_s:g}: " + sat_txt(L_sat, sw, "width", "width", lambda x: f"L/D = {x / D_s:.1f}")
                + "; Mankoc et al.: L > 2.5 D. " + sat_txt(H_sat, sh, "fill_height", "fill height",
                                                            lambda x: f"H/L = {x / cfg['silo_base_width']:.2f}")
                + "; Mankoc et al.: H > ~1.2 L (Janssen screening by wall friction; these walls and disks are "
                  "frictionless, so the pressure at the orifice keeps growing with the fill, as in a liquid). "
                  "Widths and heights are nominal (N = 1.07 L H) and resolved only to the tested grid.")
    summary.update(silo_width_saturation=L_sat, fill_height_saturation=H_sat)

    # --- clogging verdicts
    gsel = gof[(gof.s_min == 1) & (gof.t_clog_rule == "chosen")] if len(gof) else gof
    g1 = gsel.iloc[0] if len(gsel) else None
    gp = gof[gof.t_clog_rule == "protocol"] if len(gof) else gof
    if g1 is not None:
        fav = lrt[lrt.s_min == 1].set_index("alternative").favoured.to_dict() if len(lrt) else {}
        exp_txt = (f"At D = {cfg['clog_main_D']:g} (frictionless) {int(g1.n)} avalanches, <s> = {g1['mean']:.2f} "
                   f"(exact 95 % CI {format_ci((g1.ci_lo, g1.ci_hi))}), KS distance {g1.ks:.3f}: the exponential "
                   f"(geometric) law is **{'not rejected' if g1.p_value > 0.05 else 'rejected'}** (parametric-bootstrap "
                   f"p = {g1.p_value:.3g}, {cfg['n_resamples']} resamples). Likelihood ratios (s >= 1): "
                   + ", ".join(f"vs {k.replace('_', ' ')}: {v}" for k, v in fav.items()) + ".")
        exp_txt = exp_txt.replace(f"At D = {cfg['clog_main_D']:g} (frictionless) ",
                                  f"At D = {cfg['clog_main_D']:g} (frictionless, t_clog = {g1.t_clog:.3g} chosen from "
                                  "the lapses) ", 1)
        if len(gp):
            r = gp.iloc[0]
            exp_txt += (f" Split at the protocol's t_clog = {r.t_clog:g} instead: {int(r.n)} avalanches, <s> = "
                        f"{r['mean']:.2f} {format_ci((r.ci_lo, r.ci_hi))}, geometric law "
                        f"{'not rejected' if r.p_value > 0.05 else 'rejected'} (p = {r.p_value:.3g}).")
        if int(g1.n) < 1000:
            exp_txt += f" ({int(g1.n)} < 10^3 avalanches at this scale: a weak test; `--scale full` for more.)"
        summary.update(clog_D=cfg["clog_main_D"], clog_n_avalanches=int(g1.n), clog_mean_size=float(g1["mean"]),
                       clog_exponential_p=float(g1.p_value), clog_lrt=fav)
    else:
        exp_txt = f"Too few avalanches at D = {cfg['clog_main_D']:g} for the exponential test."
    f0 = mean_fits.get(0.0)
    if f0 is not None:
        line_ok = not (f0.dof > 0 and f0.p_value < 0.05)
        g0 = avt[(avt.friction == 0.0) & (avt.n_avalanches >= 5)].sort_values("D")
        last_res = float(np.log(g0.mean_size.iloc[-1]) - (f0.b + f0.c * g0.D.iloc[-1] ** 2))
        ms_txt = (f"Frictionless: ln<s> = {f0.b:.2f} + c D^2 with c = {f0.c:.3f} +- {f0.se_c:.3f} "
                  f"(95 % CI {format_ci(f0.ci_c)}) over D = {avt[avt.friction == 0].D.min():g}...{cfg['clog_D'][-1]:g}"
                  + (f", chi2/dof = {f0.chi2:.1f}/{f0.dof} (p = {f0.p_value:.2g}): " if f0.dof > 0 else ": ")
                  + ("a straight line in D^2 describes <s>(D), as Thomas & Durian's exp(c D^2) without a sharp critical "
                     "width." if line_ok else
                     "**not** a straight line in D^2 within these errors: at the largest D, <s> lies "
                     + ("above the line (a growth steeper than exp(c D^2), as a divergence at a finite D_c would give)"
                        if last_res > 0 else "below the line (a growth slower than exp(c D^2))")
                     + f", with {int(g0.n_avalanches.iloc[-1])} avalanches there."))
        summary.update(ln_s_slope_c=f0.c, ln_s_slope_ci=list(f0.ci_c), ln_s_line_p=f0.p_value)
    else:
        ms_txt = "Too few clogging widths with avalanches for the ln<s> vs D^2 fit."
    fm = mean_fits.get(mu)
    d0, dm = dstar.get(0.0, (math.nan, (math.nan, math.nan))), dstar.get(mu, (math.nan, (math.nan, math.nan)))
    if fm is not None and math.isfinite(d0[0]) and math.isfinite(dm[0]):
        shift = dm[0] - d0[0]
        half = math.hypot((d0[1][1] - d0[1][0]) / 2, (dm[1][1] - dm[1][0]) / 2)
        fr_txt = (f"With friction mu = {mu:g}: ln<s> = {fm.b:.2f} + {fm.c:.3f} D^2 (slope 95 % CI {format_ci(fm.ci_c)}). "
                  f"The width where <s> reaches {S_STAR:g} grains moves from D* = {d0[0]:.2f} d "
                  f"{format_ci(d0[1])} without friction to D* = {dm[0]:.2f} d {format_ci(dm[1])} with friction: "
                  f"**a shift of {shift:+.2f} +- {half:.2f} d** (95 %, intervals combined in quadrature).")
        for m, f in ((0.0, f0), (mu, fm)):
            Dm = avt[avt.friction == m].D
            if f is not None and not (Dm.min() <= dstar[m][0] <= Dm.max()):
                fr_txt += f" (mu = {m:g}: D* is extrapolated outside the measured D = {Dm.min():g}...{Dm.max():g}.)"
        summary.update(D_star_frictionless=d0[0], D_star_friction=dm[0], D_star_shift=shift, D_star_shift_95=half)
        # the slopes differ, so the shift depends on the criterion: the same at 10x the threshold
        e0, em = clogging_width(f0, 10 * S_STAR), clogging_width(fm, 10 * S_STAR)
        if math.isfinite(e0[0]) and math.isfinite(em[0]):
            fr_txt += (f" The slopes differ (friction: {fm.c / f0.c:.2f}x the frictionless slope), so the shift grows "
                       f"with the criterion: at <s> = {10 * S_STAR:g}, D* = {e0[0]:.2f} {format_ci(e0[1])} vs "
                       f"{em[0]:.2f} {format_ci(em[1])}, a shift of {em[0] - e0[0]:+.2f} d"
                       + (" (extrapolated beyond the measured widths)" if em[0] > avt[avt.friction == mu].D.max()
                          or e0[0] > avt[avt.friction == 0].D.max() else "") + ".")
            summary.update(D_star10_frictionless=e0[0], D_star10_friction=em[0])
    else:
        fr_txt = f"Friction mu = {mu:g}: not enough avalanches on both sides for D* (table above)."
    if dstar_p:
        fr_txt += (" t_clog sensitivity: split at the protocol's t_clog instead, D* = "
                   + ", ".join(f"{v[0]:.2f} {format_ci(v[1])} (mu = {m:g})" for m, v in dstar_p.items()
                               if math.isfinite(v[0])) + " (`hopper_mean_size_fit.csv`, rule 'protocol').")
        summary.update(D_star_protocol_t_clog={float(m): v[0] for m, v in dstar_p.items()})
    ch_txt = ""
    if choices is not None and len(choices):
        ch_txt = ("**t_clog from the data** (`hopper_t_clog_choice.csv`; `comparison.stats.avalanches.choose_t_clog`: "
                  "the widest empty interval of log lapses between the flowing mode and the arrests, capped at the "
                  "protocol's stop detector): "
                  + "; ".join(f"mu = {r.friction:g}, D = {r.D:g}: t_clog = {r.t_clog:.3g} ({r.method}"
                              + (f", gap {format_ci((r.gap_lo, r.gap_hi))}, valley ratio {r.valley_ratio:.2g}"
                                 if r.method == "gap" else "")
                              + (", clear" if r.clear_gap else ", **no clear gap**")
                              + (", capped at the protocol's" if r.capped else "") + ")"
                              for r in choices.itertuples())
                  + ". The table above gives <s> at that t_clog and, beside it, at half and twice it and at the "
                  "protocol's t_clog (`hopper_t_clog_sensitivity.csv`).")
        summary.update(t_clog_chosen={f"mu={r.friction:g},D={r.D:g}": r.t_clog for r in choices.itertuples()},
                       t_clog_clear={f"mu={r.friction:g},D={r.D:g}": bool(r.clear_gap) for r in choices.itertuples()})
    tc_txt = (f"Split at other thresholds (D = {cfg['clog_main_D']:g}, same runs, `hopper_t_clog_scan.csv`): "
              + ", ".join(f"t_clog = {r.t_clog:g}: {r.n_avalanches} avalanches, <s> = {r.mean_size:.2f}"
                          for r in tcl.itertuples()) + f" (the model kicks after t_clog = {tcl.model_t_clog.iloc[0]:g}, "
              "so thresholds above it see lapses lengthened by the protocol; below it, slow flow splits into "
              "more, smaller avalanches).") if len(tcl) else ""
    lap_txt = "; ".join((f"{r.case}: alpha = {r.alpha:.2f} {format_ci((r.ci_lo, r.ci_hi))}, t_min = {r.t_min:.3g}, "
                         f"{r.n_tail} of {r.n_arrests} arrests (lapses >= {r.t_clog:.3g}) in the tail, longest {r.max_lapse:.3g}, "
                         f"verdict **{r.verdict}**")
                        if math.isfinite(r.alpha) else f"{r.case}: {r.n} lapses, {r.verdict}"
                        for r in lap.itertuples())
    summary.update(lapse_alpha={r.case: r.alpha for r in lap.itertuples()},
                   lapse_verdict={r.case: r.verdict for r in lap.itertuples()})

    # --- accuracy verdict
    ok = acceptable_settings(acc)
    acc = acc.assign(acceptable=ok)
    dflt = acc[acc.setting == "default"].iloc[0]
    cand = acc[ok & (acc.setting != "reference")].sort_values("cost_ratio")
    rec = cand.iloc[0] if len(cand) else None
    acc_txt = (f"Default (dt = {dflt['dt']:g}, iterations = {int(dflt.iterations)}, slop = {dflt.collision_slop:g}): "
               f"W error {100 * dflt.W_rel_err:+.2f} +- {196 * dflt.W_rel_err_se:.2f} % (95 %) against the reference "
               f"(dt = {cfg['acc_reference']['dt']:g}, iterations = {cfg['acc_reference']['iterations']}, slop = "
               f"{cfg['acc_reference']['collision_slop']:g}), which costs {acc.cost_ratio.iloc[0]:.1f}x the default.")
    if "s_rel_err" in acc.columns and math.isfinite(dflt.get("s_rel_err", math.nan)):
        acc_txt += f" <s> error at D = {cfg['acc_D_clog']:g}: {100 * dflt.s_rel_err:+.1f} +- {196 * dflt.s_rel_err_se:.1f} %."
    target = (f"|W error| + 2 SE <= {100 * W_TOL:g} %, max penetration <= {P_TOL:g} d"
              + (f" and |<s> error| + 2 SE <= {100 * S_TOL:g} %" if "s_rel_err" in acc.columns else ""))
    resolution = float(2 * acc.W_rel_err_se.median())
    if rec is not None:
        acc_txt += (f" The cheapest setting shown accurate ({target}) is **{rec.setting}** (dt = {rec['dt']:g}, "
                    f"iterations = {int(rec.iterations)}, slop = {rec.collision_slop:g}) at {rec.cost_ratio:.2f}x the "
                    f"default's CPU time per simulated time unit.")
        if rec.setting != "default" and bool(ok[acc.setting == "default"].iloc[0]):
            acc_txt += " The default is shown accurate too."
        summary.update(recommended_setting=rec.setting, recommended_solver=dict(dt=float(rec["dt"]),
                       iterations=int(rec.iterations), collision_slop=float(rec.collision_slop)))
    else:
        acc_txt += (f" No setting is shown accurate ({target}): the statistical resolution at this scale is "
                    f"about +-{100 * resolution:.1f} % (2 SE of W), so the table bounds the solver errors only at "
                    f"that level; `--scale full` resolves them better.")
        summary.update(recommended_setting=None)
    bad = acc[~ok].setting.tolist()
    if bad and rec is not None:
        acc_txt += " Not shown accurate: " + ", ".join(bad) + "."
    pen = [c for c in acc.columns if c == "diag_max_penetration"]
    if pen:
        acc_txt += (" Largest contact penetration: " + ", ".join(f"{r.setting} {getattr(r, pen[0]):.3f} d"
                                                           for r in acc.itertuples()) + ".")
    summary.update(default_W_rel_err=float(dflt.W_rel_err), default_W_rel_err_se=float(dflt.W_rel_err_se),
                   accuracy=acc[["setting", "W_rel_err", "W_rel_err_se", "cost_ratio"]].to_dict("records"))

    other, work = other_scale
    est_txt = ""
    if work is not None and all(f"cpu_{k}_s" in walls for k in ("flow", "clogging", "accuracy")):
        w_here, w_other = work
        est = sum(walls[f"cpu_{k}_s"] * w_other[k] / w_here[k] for k in w_here)
        est_txt = (f"Expected cost of `--scale {other}`: about {est / 3600:.1f} CPU hours ({est / 7200:.1f} h on two "
                   f"idle cores), scaled from this run's CPU time per particle-step of each part.")
        summary[f"expected_{other}_cpu_hours"] = est / 3600
    show_acc = acc[[c for c in ("setting", "dt", "iterations", "collision_slop", "W", "W_rel_err", "W_rel_err_se",
                                "mean_size", "t_clog", "mean_size_protocol", "s_rel_err", "s_rel_err_se", "cpu_per_time",
                                "cost_ratio", "acceptable")
                    if c in acc.columns] + [c for c in acc.columns if c.startswith("diag_") and "penetration" in c]]
    md = f"""
Flat-bottom silo of frictionless, slightly polydisperse disks (`discrete.hopper`, pymunk; units d = g = 1,
time sqrt(d/g)); exits re-injected above the pile, so runs are stationary. Flow rates from block means of
{BLOCK:g} time units after a {cfg['transient']:g}-unit transient; avalanches = exits between two lapses
longer than a t_clog chosen from each case's lapse distribution, at most the protocol's stop detector
(censored ends dropped). Scale `{scale}`, seed {seed}, {wall:.0f} s wall
(flow {walls['flow']:.0f} s, clogging {walls['clogging']:.0f} s, accuracy {walls['accuracy']:.0f} s;
{walls['cpu_s']:.0f} CPU seconds in all processes, i.e. about {walls['cpu_s'] / 2:.0f} s on two idle cores).
{est_txt}

![Beverloo](hopper_beverloo.png)

**Flow rate and the 2D Beverloo law** (D = {', '.join(f'{d:g}' for d in cfg['D_list'])};
{cfg['replicates']} runs x {cfg['duration'] - cfg['transient']:g} time units per D; silo
{silo_text(cfg['flow_keys'])}; `hopper_beverloo.csv`, `hopper_beverloo_fit.csv`):

{markdown_table(fit_tab)}
{a_txt} {chi_txt} With a = 3/2 fixed: C = {fit32.C:.3f} +- {fit32.se['C']:.3f}, k = {fit32.k:.2f} +- {fit32.se['k']:.2f}
(an earlier 100-unit pymunk run of the notes gave C = 1.23, k = 0.83: a consistency check, not a validation).
k is well below the 1.5-2.5 d quoted for frictional disks, plausible for frictionless disks.

**Silo width and fill height** (D = {D_s:g}; `hopper_silo_size.csv`):

{markdown_table(silo)}
{silo_txt}

![clogging](hopper_clogging.png)

**Clogging** (silo {silo_text(cfg['clog_keys'])}; {cfg['clog_replicates']} runs x {cfg['clog_duration'] - cfg['transient']:g}
time units per frictionless D, {cfg['friction_replicates']} x {cfg['friction_duration'] - cfg['transient']:g} with
friction; `hopper_mean_size.csv`, `hopper_avalanches.csv`, `hopper_clog_runs.csv`):

{markdown_table(avt)}
{ch_txt}

{exp_txt}

{markdown_table(gof) if len(gof) else ''}
{markdown_table(lrt) if len(lrt) else ''}
{tc_txt}

{ms_txt}

{fr_txt}

**Time lapses between exits** (`hopper_lapse_tail.csv`; power-law tail of the arrests, lapses >= the
case's t_clog, by `comparison.stats.arrest_tail`, t_min >= t_clog chosen by KS): {lap_txt}. Zuriguel et al. (2014) call a system clogging when alpha <= 2 (the mean lapse
diverges). Here every clog is broken by the model's unclogging protocol (kicks from `t_clog` on, arch
removal after the failed kicks), which caps the lapses near t_clog + max_kicks x kick_interval plus the
removal: the tail of a clogging D measures this protocol, not a spontaneous unclogging (frictionless
pymunk arches do not break by themselves), so alpha near 2 there is no evidence either way; the flowing
D shows the light tail (alpha well above 2) of a continuous flow.

![accuracy](hopper_accuracy.png)

**What accuracy costs** (W at D = {cfg['acc_D_flow']:g}, {cfg['acc_replicates_flow']} x
{cfg['acc_duration_flow'] - cfg['transient']:g} time units per setting{'' if not cfg['acc_replicates_clog'] else f"; <s> at D = {cfg['acc_D_clog']:g}, {cfg['acc_replicates_clog']} x {cfg['acc_duration_clog'] - cfg['transient']:g} time units"};
one knob varied at a time from the default; cost = CPU seconds per simulated time unit (the machine was
shared with other jobs, which inflates wall times more than CPU times); `hopper_accuracy.csv`):

{markdown_table(show_acc)}
{acc_txt}
"""
    return md, summary
