"""The evacuation section's text: faster-is-slower, intermittency, the three experiments' rooms and
the accuracy-versus-cost table, from the tables :func:`comparison.studies.evacuation.reproduce`
computed (the study's parameters passed in), and the section's summary numbers."""
from __future__ import annotations

import math

import numpy as np

from comparison.analysis.evacuation import ACC_TOL, FINISHED_FRACTION, lone_stop_distance, recommend
from comparison.pipeline.report import markdown_table
from comparison.records.replay import EXP_DESIRED_SPEED, EXP_DIAMETERS


def format_ci(m, lo, hi, f=".2f") -> str:
    return f"{m:{f}} [{lo:{f}}, {hi:{f}}]"


def params_label(params: dict) -> str:
    """``k=v, ...`` of a parameter set."""
    return ", ".join(f"{k}={v:g}" for k, v in params.items())


def evacuation_markdown(*, paper_params, fitted_command, fitted_params, fit_result, control_defaults, room_door,
                        t_clog_s, fit_experiments, n_cores, cfg, summ, mv, inter, scan, exp_table, acc, runs,
                        sim_wall, scale, n_room) -> tuple[str, dict]:
    """The section's Markdown and summary from the study's tables and parameters."""
    hi = inter.loc[inter["v0"].idxmax()]
    lo_row = inter[inter["v0"] == 1.0]
    lo = lo_row.iloc[0] if len(lo_row) else inter.iloc[0]
    fis_cols = ["v0", "members", "mean", "ci_lo", "ci_hi", "censored", "flow_mean", "flow_sd"]
    it_cols = ["v0", "n_lapses", "lapse_mean_s", "lapse_max_s", "alpha", "alpha_lo", "alpha_hi", "n_tail",
               "verdict", "n_bursts", "burst_mean", "burst_lo", "burst_hi", "burst_gof_p"]
    ex_cols = ["source", "experiment", "n_exp", "n_sim", "J_exp", "J_sim", "J_censored", "flow_censored_err",
               "Js_exp", "Js_sim", "J_half_exp", "J_half_sim", "gap_ratio", "gap_ratio_lo", "gap_ratio_hi", "gap_shape_p", "nt_max_dev",
               "wall_crossings"]
    acc_cols = ["control", "value", "default", "members", "failed", "evac_time_s", "flow_per_s", "evac_err",
                "evac_err_se", "flow_err", "flow_err_se", "wall_s", "wall_ratio", "dt_mean_s"]
    rec = recommend(acc)
    paper = exp_table[exp_table["source"] == "paper"]
    fitted = exp_table[exp_table["source"] == "fitted"]
    fit_in = fitted[fitted["experiment"].isin(fit_experiments)]
    within = bool(len(fit_in) and (fit_in["flow_censored_err"].abs() <= 0.15).all())

    ao = exp_table[(exp_table["experiment"] == "ao_300") & (exp_table["source"] == "fitted")]
    half_ao = f"{ao['J_half_sim'].iloc[0]:.1f}/s" if len(ao) else "n/a"
    half_ao_exp = f"{ao['J_half_exp'].iloc[0]:.1f}/s" if len(ao) else "n/a"

    st = fit_result["stages"]
    fit_txt = (f"(1) a Latin-hypercube design of {st['n_design']} points over "
               + ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in fit_result["ranges"].items())
               + f" ({st['design_members']} seeds per point and room), (2) the best {st['top']} again with "
               f"{st['refine_members']} fresh seeds, (3) the best of those rounded to two digits")
    val_txt = "; ".join(f"{k}{'' if v['in_fit'] else ' (out of sample)'}: {v['J']:.2f}/s vs {v['J_exp']:.2f}/s "
                        f"({100 * v['rel_err']:+.1f} % +- {100 * v['rel_err_se']:.2g} %)"
                        for k, v in fit_result["validation"].items())
    cap = fit_result["capacity"]
    wu = exp_table[(exp_table["experiment"] == fit_experiments[0]) & (exp_table["source"] == "fitted")]
    js_narrow = float(wu["J_half_sim"].iloc[0] / wu["width_m"].iloc[0]) if len(wu) else float("nan")
    js_wide = float(ao["J_half_sim"].iloc[0] / ao["width_m"].iloc[0]) if len(ao) else float("nan")
    js_narrow_exp = float(wu["J_half_exp"].iloc[0] / wu["width_m"].iloc[0]) if len(wu) else float("nan")
    js_wide_exp = float(ao["J_half_exp"].iloc[0] / ao["width_m"].iloc[0]) if len(ao) else float("nan")
    wu_half_txt = ""
    if len(wu) and wu["J_half_sim"].iloc[0] > 1.15 * wu["J_half_exp"].iloc[0]:
        wu_half_txt = (f"In Wuppertal, too, the simulated first half passes faster than the measured one "
                       f"({wu['J_half_sim'].iloc[0]:.2f}/s against {wu['J_half_exp'].iloc[0]:.2f}/s); the whole-run "
                       "flow agrees because the simulated outflow slows down later (short clogs).")

    cens = runs[runs["censored"]]
    stuck_txt = ""
    if len(cens):
        v_c = float(cens["v0"].min())
        left = cens[cens["v0"] == v_c]
        rad = np.linspace(0.25, 0.35, 41)  # the default diameters 0.5-0.7 m
        dist = np.array([lone_stop_distance(v_c, radius=r) for r in rad])
        if np.isfinite(dist).any():
            r_star = float(rad[np.isfinite(dist)].min())
            stuck_txt = (
                f" At v0 = {v_c:g} m/s, {len(left)} of {int((runs['v0'] == v_c).sum())} runs end with "
                f"{int((left['n'] - left['n_exited']).max())} or fewer people still inside at {cfg['fis_duration']:g} s: "
                f"a lone person of radius >= {r_star:.3f} m stops {np.nanmax(dist):.2f} m before the door "
                f"line, where the jambs' repulsion (paper A, B) outweighs the driving force m v0/tau = "
                f"{80 * v_c / 0.5:.0f} N (`lone_stop_distance`); in the crowd the people behind pushed the "
                "others through. A property of the paper's parameters at low v0, not a numerical failure.")

    cut_ok = rec[rec["control"] == "cutoff"]
    cut_txt = ""
    if len(cut_ok) and np.isfinite(cut_ok["cheapest_ok"].iloc[0]) and \
            cut_ok["cheapest_ok"].iloc[0] < control_defaults["cutoff"]:
        c = float(cut_ok["cheapest_ok"].iloc[0])
        jump = paper_params["A"] * math.exp(-(c - 0.6) / paper_params["B"])  # r_ij = 0.6 m, the mean pair
        cut_txt = (f"The cut-off default stays {control_defaults['cutoff']:g} m although {c:g} m passes: at "
                   f"{c:g} m the pair force of two mean bodies jumps by {jump:.2g} N at the cut-off "
                   f"({100 * jump / (80 * 1.0 / 0.5):.0f} % of the driving force m v0/tau at 1 m/s), an error "
                   f"this table cannot resolve; at {control_defaults['cutoff']:g} m the jump is "
                   f"{paper_params['A'] * math.exp(-(control_defaults['cutoff'] - 0.6) / paper_params['B']):.1g} N.")

    def flows(df):
        return "; ".join(f"{r.experiment}: {r.J_censored:.2f}/s vs {r.J_exp:.2f}/s measured "
                         f"({100 * r.flow_censored_err:+.0f} %)" for r in df.itertuples())

    alpha_txt = (f"alpha = {hi['alpha']:.2f} [{hi['alpha_lo']:.2f}, {hi['alpha_hi']:.2f}] "
                 f"({int(hi['n_tail'])} arrests in the tail, t_min = {hi['t_min_s']:.2g} s): {hi['verdict']}")
    rec_txt = "; ".join(
        f"`{r.control}`: default {r.default:g} {'is' if r.default_ok else 'is NOT'} within {ACC_TOL:.0%} of the "
        f"finest setting; cheapest setting within it: {r.cheapest_ok:g} (wall-time ratio to the default "
        f"{r.cheapest_ok_wall_ratio:.2f}); resolution of the comparison +-{100 * r.resolution:.1f} % "
        f"(2 SE over seeds){' - coarser than the tolerance, so this is indicative only' if r.resolution > ACC_TOL else ''}"
        for r in rec.itertuples())
    md = f"""
Social-force model of Helbing, Farkas & Vicsek (Nature 407, 487, 2000), `discrete/social_force.py`,
paper parameters unless stated (m = 80 kg, tau = 0.5 s, A = 2000 N, B = 0.08 m, k = 1.2e5 kg/s²,
kappa = 2.4e5 kg/(m s)). Scale `{scale}`; simulations took {sim_wall:.0f} s of wall time on
{n_cores} worker processes (shared machine). Seeds: spawned `SeedSequence` streams per run; the
same crowd (positions, body sizes) at every desired speed and every numerical setting.

### Faster is slower

{n_room} people, random starts in the default 15 m x 15 m room, a {room_door:g} m door; evacuation
time = last exit (runs that did not finish within {cfg['fis_duration']:g} s count as that time,
a lower bound, column `censored`); {cfg['fis_members']} seeds per speed, Student-t 95 % intervals.

**Verdict:** {mv.text}. T(v_max)/T(v0*) = {mv.ratio_high:.2f}.{stuck_txt}

{markdown_table(summ[fis_cols])}
![faster is slower](evacuation_faster_is_slower.png)

### Intermittent outflow at high desired speed

Time lapses between consecutive exits (pooled over seeds, within runs), power-law tail of the
arrests (lapses >= t_clog = {t_clog_s:g} s) by the continuous MLE, t_min >= t_clog chosen by KS and
re-chosen in every bootstrap replicate (`comparison.stats.arrest_tail`); alpha <= 2 means a
diverging mean lapse, i.e. clogging (Zuriguel et al., Sci. Rep. 4, 7324, 2014). Bursts = exits
between lapses > t_clog = {t_clog_s:g} s (censored first/last burst of a run dropped), geometric fit
with a parametric-bootstrap KS p-value (`comparison.stats.exponential_gof`).

**At v0 = {hi['v0']:g} m/s:** {alpha_txt}; mean lapse {hi['lapse_mean_s']:.2f} s, longest
{hi['lapse_max_s']:.1f} s; {int(hi['n_bursts'])} bursts, mean size {hi['burst_mean']:.1f}
[{hi['burst_lo']:.1f}, {hi['burst_hi']:.1f}], geometric-law KS p = {hi['burst_gof_p']:.2g}.
At v0 = {lo['v0']:g} m/s: alpha = {lo['alpha']:.2f} [{lo['alpha_lo']:.2f}, {lo['alpha_hi']:.2f}] ({lo['verdict']}),
longest lapse {lo['lapse_max_s']:.1f} s.

{markdown_table(inter[it_cols])}
Sensitivity of the bursts at v0 = {hi['v0']:g} m/s to t_clog (sum over seeds of the bursts,
mean of the per-run mean sizes and clogged time fractions):

{markdown_table(scan)}
![intermittency](evacuation_intermittency.png)

### The experiments' own rooms

Each recorded person enters the simulation where and when the recording first sees them (all 75 at
frame 0 in Wuppertal 2018; 148 of 348 at frame 0 in AO_300, the others later), desired speed
{EXP_DESIRED_SPEED} m/s (Weidmann's mean free walking speed) towards the nearest point of the exit
line (the end of the bottleneck); passages are counted at the data's measurement line with the
data's rule (`comparison.records.datasets.crossing_times` on trajectories sampled at the recording's
frame rate). Body diameters uniform in [{EXP_DIAMETERS[0]}, {EXP_DIAMETERS[1]}] m, clipped so that nobody
starts overlapping a recorded neighbour: the paper's 0.5-0.7 m do not fit the recorded crowds
(median nearest-neighbour distance 0.42-0.44 m at frame 0) and cannot pass the 0.5 m bottleneck at
all (the model refuses such a door). AO_300: the waiting area is 4 m wider on both sides than the
geometry file (its sides are the camera's view, 200 people walk in through them), and side
entrants start 3 m further out, 3 m / v0 earlier (placed at the view's edge they would land on the
simulated crowd and, as the model holds an entry back until its spot is free, wait there for up to
~40 s, distorting the arrival schedule). Wuppertal: the geometry of
the data README, a back wall at y = 7 m.

Flow `J_censored` = (N-1)/(t_last - t_first), with t_last = the end of the run if someone never
passed (a clog cannot hide behind the flow of the few who passed); `J_sim` is the plain
(N-1)/(t_last - t_first) of the passages; specific flow `Js` = J / width. Time gaps are compared in
whole frames with `comparison.stats.two_sample` (runs pooled): `gap_ratio` = mean simulated gap /
mean measured gap with its 95 % interval, `gap_shape_p` the Cramér-von Mises permutation p-value
of equal distributions; `nt_max_dev` = max_t |N_sim(t) - N_exp(t)| of the first seed.

**Paper parameters:** {flows(paper)}.

**Fitted set** ({params_label(fitted_params)}). How: `{fitted_command}`
(`comparison/studies/_evacuation_fit.py`) minimises the sum over {', '.join(fit_experiments)} of the
squared relative error of `J_censored` (runs count as finished when >= {FINISHED_FRACTION:.0%} passed),
mean over seeds, in three stages: {fit_txt}. A_wall and B_wall are the wall term's own strength and
range (JuPedSim's `obstacle_scale`; the paper uses A and B for walls too). **Validation** with
{fit_result['stages']['validate_members']} fresh seeds: {val_txt}. Re-checked here with {cfg['exp_members']} seeds:
{flows(fitted)}. **Within 15 % in both fitted experiments: {'yes' if within else 'no'}** (at this
scale's seeds; the validation above is the tighter check).

**What the fit does not match: the capacity of the 3 m bottleneck.** With the fitted set the
simulated AO_300 crowd first passes at {half_ao} (flow over the first half of the passages) against
{half_ao_exp} measured and then waits for the late entrants, whose arrival schedule sets the
whole-run flow; so the whole-run flow of AO_300 tests the arrival schedule more than the model.
{wu_half_txt}
Over the {cap['points']} design points, the {cap['narrow_within']} that pass the Wuppertal flow within
15 % all have an AO_300 first-half flow of at least {cap['wide_half_min_given_narrow']:.1f}/s
({cap['wide_half_min_given_narrow'] / cap['wide_half_exp']:.1f}x the measured
{cap['wide_half_exp']:.1f}/s); the {cap['wide_capacity_within']} whose AO_300 first-half flow is within
15 % of the measured one all have v0 <= {cap['desired_speed_max_given_wide']:.2f} m/s, and the
best of them misses the Wuppertal flow by {100 * cap['narrow_best_err_given_wide']:.0f} %; {cap['both']} points do
both{': no point of the design gives the capacities of both rooms' if cap['both'] == 0 else ''}. First-half specific
flows (J_half / width): measured {js_narrow_exp:.1f} /(m s) at 0.5 m and {js_wide_exp:.1f} /(m s) at 3 m,
simulated with the fitted set {js_narrow:.1f} and {js_wide:.1f} /(m s).

The set fitted to the whole measured N(t) instead, with bodies from the data and the anisotropy,
is in the section "The crowd's capacity" (issue 18): it meets capacity within 10 % and N(t) within
5 % in all three rooms, each predicted by a fit that did not see it.

{markdown_table(exp_table[ex_cols])}
![experiments](evacuation_experiments.png)

### Accuracy versus cost

{n_room} people, v0 = {cfg['acc_v0']:g} m/s, {cfg['acc_members']} seeds (the same crowds for every
setting); `evac_err`, `flow_err` = seed-mean of the paired relative differences from the most
accurate setting of the control (smallest `dt_safety` / `dt_max`, largest `cutoff`), with standard
errors; wall time per run (loaded machine: compare ratios, `wall_ratio` = against the default).
Single runs are chaotic, so a difference within about 2 standard errors is seed noise, not step
error.

**Recommendation:** {rec_txt}. {cut_txt}

{markdown_table(acc[acc_cols])}
![accuracy versus cost](evacuation_accuracy.png)
"""
    summary = {
        "faster_is_slower": {"v0_star": mv.v0_star, "t_star_s": mv.t_star, "t_star_ci": list(mv.t_star_ci),
                             "interior": mv.interior, "ratio_high": mv.ratio_high,
                             "boot_interior": mv.boot_interior},
        "high_speed": {"v0": float(hi["v0"]), "alpha": float(hi["alpha"]),
                       "alpha_ci": [float(hi["alpha_lo"]), float(hi["alpha_hi"])], "verdict": str(hi["verdict"]),
                       "n_bursts": int(hi["n_bursts"]), "burst_mean": float(hi["burst_mean"])},
        "experiments": {f"{r.source}/{r.experiment}": {"J_exp": float(r.J_exp), "J_censored": float(r.J_censored),
                                                       "rel_err": float(r.flow_censored_err)}
                        for r in exp_table.itertuples()},
        "fitted": dict(fitted_params), "fitted_within_15pct": within,
        "fit_validation": fit_result["validation"], "fit_capacity": fit_result["capacity"],
        "accuracy": rec.to_dict("records"),
        "sim_wall_s": sim_wall,
    }
    return md, summary
