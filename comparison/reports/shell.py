"""The shell-model section's text: Fig. 2's verdicts, the depth convergence, the regimes and what
accuracy costs, from the tables :func:`comparison.studies.shell.reproduce` computed, and the
section's summary numbers."""
from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd

from comparison.analysis.shell import CONV_STATS, Q_IN, R0_FIG2A, R_CRIT_QIN, TAIL_S_MIN, regime_boundaries
from comparison.pipeline.report import ReportSection, markdown_table
from continuum import shell_model as sm
from figures.fig2 import format_p_value



def _adaptive_note(cfg: dict, cost) -> str:
    """The depths run only where the shallower one had not converged (the quick scale's budget)."""
    a = cfg.get("depths_adaptive_from")
    deep = [d for d in cfg["depths"] if d is not None and a is not None and d >= a]
    if not deep:
        return ""
    runs = {str(r.depth): int(r.runs) for r in cost.itertuples()}
    done = ", ".join(f"{d} shells at {runs.get(str(d), 0) // cfg['members']} of them" for d in deep)
    return (f" ({done}: a depth from {a} shells on is run only at the r0 where the next shallower one is not "
            "within in every statistic, and counts as within where it was not needed)")

def ranges_text(x: pd.Series, fmt: str) -> str:
    lo, hi = float(x.min()), float(x.max())
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{lo:{fmt}}-{hi:{fmt}}"


def regime_text(summ: pd.DataFrame, variant: str, label: str) -> str:
    """The regimes of one variant as measured (default depth), every number from ``summ``."""
    p = summ[(summ.variant == variant) & summ.default_depth].sort_values("r0_over_dr")
    b = regime_boundaries(summ, variant)
    parts = []
    if math.isfinite(b["none_max"]):
        parts.append(f"no outflow in any run for r0/dr <= {b['none_max']:g}")
    inter = p[p.r0_over_dr.isin(b["jammed"] + b["mixed"])]
    if len(inter):
        jam = p[p.r0_over_dr.isin(b["jammed"])]
        txt = (f"jammed/intermittent for {inter.r0_over_dr.min():g} <= r0/dr <= {inter.r0_over_dr.max():g} "
               f"(mean outflow {ranges_text(inter.mean_outflow, '.2f')} of Q_in = {Q_IN:g}, std/mean "
               f"{ranges_text(inter.relative_std, '.2f')}, stopped fraction {ranges_text(inter.stopped_fraction, '.2f')}")
        if b["mixed"]:
            mx = p[p.r0_over_dr.isin(b["mixed"])]
            txt += "; " + ", ".join(f"{int(j)} of {int(m)} runs jammed at {r:g}"
                                    for r, j, m in zip(mx.r0_over_dr, mx.members_jammed, mx.members))
        elif len(jam):
            txt += "; every run jammed"
        parts.append(txt + ")")
    if math.isfinite(b["free_min"]):
        f = p[p.r0_over_dr >= b["free_min"]]
        parts.append(f"free flow carrying Q_in in every run for r0/dr >= {b['free_min']:g} (std/mean "
                     f"{ranges_text(f.relative_std, '.3f')}, stopped fraction {ranges_text(f.stopped_fraction, '.3f')})")
    else:
        parts.append("no grid point where every run carries Q_in")
    n = ranges_text(p.n_shells.astype(float), ".0f")
    return f"{label}, {n} shells: " + "; ".join(parts) + "."


_LABEL = {"paper": "paper", "particles": "integer"}


def verdict_text(p_value: float) -> str:
    return "not rejected" if p_value > 0.05 else "rejected"


def alternative_name(alternative: str, beta: float) -> str:
    if alternative != "stretched_exponential" or not math.isfinite(beta):
        return alternative.replace("_", " ")
    return f"stretched exponential (beta {beta:.2f}, {'heavier' if beta < 1 else 'lighter'} tail)"


def lrt_sentence(lrt: pd.DataFrame, variant: str, s_min: int) -> str:
    d = lrt[(lrt.variant == variant) & (lrt.s_min == s_min)]
    alt = [alternative_name(a, b) for a, f, b in zip(d.alternative, d.favoured, d.stretched_beta) if f == a]
    exp = [a.replace("_", " ") for a, f in zip(d.alternative, d.favoured) if f == "exponential"]
    inc = [a.replace("_", " ") for a, f in zip(d.alternative, d.favoured) if f == "inconclusive"]
    out = []
    if alt:
        out.append(f"{', '.join(alt)} favoured over the exponential")
    if exp:
        out.append(f"the exponential favoured over {', '.join(exp)}")
    if inc:
        out.append(f"inconclusive against {', '.join(inc)}")
    return "; ".join(out)


def claim_text(fits: dict, tails: dict, lrt: pd.DataFrame, fmt_p) -> str:
    """What the tests say about the paper's "exponentially distributed avalanche sizes"."""
    ok, bad = [], []
    for v, d in (("full range", fits), (f"s >= {TAIL_S_MIN}", tails)):
        for var, f in d.items():
            l = lrt[(lrt.variant == var) & (lrt.s_min == f.s_min)]
            favoured_alt = [alternative_name(a, b) for a, x, b in zip(l.alternative, l.favoured, l.stretched_beta) if x == a]
            name = f"{_LABEL.get(var, var)} variant, {v}"
            if f.p_value > 0.05 and not favoured_alt:
                ok.append(name)
            else:
                why = []
                if f.p_value <= 0.05:
                    why.append(f"KS p {fmt_p(f.p_value)}")
                if favoured_alt:
                    why.append(", ".join(favoured_alt) + " preferred")
                bad.append(f"{name} ({'; '.join(why)})")
    txt = "**The paper's claim of exponentially distributed avalanche sizes** "
    if ok and not bad:
        return txt + "holds in every case tested here: " + "; ".join(ok) + "."
    if not ok:
        return (txt + "is not reproduced: the exponential (geometric) law is rejected by the KS test or "
                "beaten by another law in every case: " + "; ".join(bad) + ".")
    return (txt + "holds only in part. The exponential is consistent with the data (KS not rejected, no "
            "alternative preferred) for: " + "; ".join(ok) + ". It is not for: " + "; ".join(bad) +
            "." + (" So an exponential describes at most the tail of the distribution (of the variants "
                   "listed), not the whole of it." if all("full range" not in o for o in ok) else "") +
            " A straight line in log-linear axes, the paper's evidence, does not distinguish these cases.")


def shell_section(*, cfg, ci_summ, conv, conv_depth, conv_summ, conv_summ_q, cost, files, fit_tab, fits, fits30, fluct,
                  leak, limit, lrt, scale, seed, sizes, summ, t_start, tails, trans) -> ReportSection:
    """The section "Stochastic shell model: Fig. 2 and its cost" from the study's tables and fits."""
    fp, fq = fits["paper"], fits["particles"]
    tp, tq = tails["paper"], tails["particles"]

    def fmt_p(x):
        return format_p_value(x, cfg["n_resamples"])

    # convergence order from the last two resolutions
    order = float(np.log(conv.l1.iloc[-2] / conv.l1.iloc[-1]) / np.log(conv.dr.iloc[-2] / conv.dr.iloc[-1]))
    # measured cost scaling: wall ~ dr^-a, least squares over all dr and over the two finest
    cost_all = -float(np.polyfit(np.log(conv.dr), np.log(conv.wall_s), 1)[0])
    cost_fine = -float(np.log(conv.wall_s.iloc[-1] / conv.wall_s.iloc[-2]) / np.log(conv.dr.iloc[-1] / conv.dr.iloc[-2]))
    work = -float(np.polyfit(np.log(conv.dr), np.log(conv.n_shells * conv.steps), 1)[0])
    s_open = summ[(summ.variant == "paper") & summ.default_depth].set_index("r0_over_dr")
    s30 = summ[(summ.variant == "paper") & (summ.depth == "30")].set_index("r0_over_dr")
    n_default = ranges_text(s_open.n_shells.astype(float), ".0f")
    # the largest avalanche against the fitted law: expected number of avalanches at least that large
    big = {v: int(sizes.loc[sizes.variant == v, "size"].max()) for v in fits}
    big_expected = {v: float(f.n * f.sf(big[v])) for v, f in fits.items()}
    bp, bq = regime_boundaries(summ, "paper"), regime_boundaries(summ, "particles")
    fl = fluct.set_index("variant")

    def where_free(b):
        return f"r0/dr >= {b['free_min']:g}" if math.isfinite(b["free_min"]) else "nowhere on the grid"

    def jam_max(b):
        return max(b["jammed"] + b["mixed"]) if b["jammed"] or b["mixed"] else math.nan

    if math.isfinite(bp["free_min"]) and math.isfinite(bq["free_min"]) and bq["free_min"] > bp["free_min"]:
        shift = (f"So the integer variant still jams at r0/dr = {jam_max(bq):g}, {jam_max(bq) - R_CRIT_QIN:.2f} dr above "
                 f"r_crit(Q_in), and flows freely only from {bq['free_min']:g} on this grid (paper variant: jams up "
                 f"to {jam_max(bp):g}, free from {bp['free_min']:g}). ")
    else:
        shift = (f"Free flow in every run: paper variant {where_free(bp)}, integer variant {where_free(bq)}. ")
    q_free = summ[(summ.variant == "particles") & summ.default_depth & (summ.r0_over_dr >= bq["free_min"])]
    if len(q_free) and q_free.stopped_fraction.min() > 0:
        q_free_txt = (f"The integer variant's free flow has stopped fraction {ranges_text(q_free.stopped_fraction, '.3f')} "
                      f"(the exit's Binomial count is sometimes 0) and std/mean {ranges_text(q_free.relative_std, '.2f')}, "
                      f"so \"no stopped step\" cannot mark its free flow; the mean outflow does.")
    else:
        q_free_txt = ""
    wall = time.perf_counter() - t_start
    # convergence: the intermittent range, where depth matters
    inter_r0 = [r for r in sorted(conv_summ.r0_over_dr.unique()) if 1 / 0.4 < r < R_CRIT_QIN]
    cs = conv_summ.assign(all_ok=conv_summ[[c + "_ok" for c in CONV_STATS]].all(axis=1))
    show = cs[cs.r0_over_dr.isin(inter_r0)].sort_values(["r0_over_dr", "n_shells"])
    conv_tab = show[["r0_over_dr", "depth", "n_shells", "mean_outflow", "mean_outflow_ci", "relative_std",
                     "stopped_fraction", "mean_avalanche", "mean_avalanche_ci", "tau_int", "all_ok", "wall_s"]]
    open_rows = cs[cs.depth == "open"]
    open_ok = open_rows[[c + "_ok" for c in CONV_STATS]].all(axis=1)
    not_ok = open_rows[~open_ok.to_numpy()]
    need = conv_depth[conv_depth.r0_over_dr.isin(inter_r0)]
    need_max = np.nanmax(need[list(CONV_STATS)].to_numpy()) if need[list(CONV_STATS)].notna().any().any() else math.nan
    tau_open = open_rows[open_rows.r0_over_dr.isin(inter_r0)].tau_int
    batch_len = cfg["steps"] // 20
    lk = leak[leak.leak_limited]
    lx = leak[leak.crossover]
    q_open = conv_summ_q[conv_summ_q.depth == "open"].set_index("r0_over_dr")
    q_30 = conv_summ_q[conv_summ_q.depth == "30"].set_index("r0_over_dr")
    q_diff = [r for r in q_open.index if abs(q_open.mean_outflow[r] - q_30.mean_outflow[r]) >
              2 * math.hypot(q_open.mean_outflow_ci[r], q_30.mean_outflow_ci[r])]
    f30 = fits30["paper, 30 shells"]
    t30 = fits30["paper, 30 shells (tail)"]
    md = f"""
Stochastic shell model (eqs. `min`, `eleven`) with the paper's parameters beta = 3, gamma = 2/5,
epsilon = 0.01, Q_in = 4/dt, shell units dr = dt = v0 = rho_max = 1; p from the sending shell, binomial
N = max(1, round(N)), inflow min(Q_in dt, free space), start empty. **Depth: the open-system limit**
({n_default} shells, `continuum.shell_model.default_n_shells`: the smallest depth whose packed inlet
jam leaks at least Q_in, so the inlet can never be the bottleneck), unless stated; 30 and 60 shells
are kept as the finite-size comparison (choices and reasons: `docs/shell_model.md`). A step is
*stopped* when its outflow is <= 0.5 particles (exactly zero for the integer `particles` variant); an
avalanche is the number of particles between two stopped steps (censored ends dropped). Scale
`{scale}`, seed {seed}, {wall:.0f} s.

![Fig. 2 depth convergence](fig2_convergence.png)

**Depth convergence (issue 7).** {cfg['members']} runs x {cfg['steps']} recorded steps per r0 and depth
(default burn-in of each depth), paper variant, for every r0 of Fig. 2b/c{_adaptive_note(cfg, cost)}; each statistic with a 95 %
batch-means CI (20 batches per run, batch length {batch_len} steps against tau_int below); a depth is
*within* when every statistic lies within {conv_summ.tolerance_factor.iloc[0]:.2f} x the combined CI of the
deepest system ({limit} shells; the factor makes the {conv_summ.r0_over_dr.nunique() * len(CONV_STATS)} comparisons
at one depth family-wise 95 %, Bonferroni).
Cost per run (single core, shared machine; `fig2_depth_cost.csv`):
{", ".join(f"{r.depth}: {r.wall_s:.2f} s ({r.shell_updates / r.runs:.2g} shell-updates)" for r in cost.itertuples())}.
Intermittent range (full table for every r0: `fig2_depth_convergence.csv`):

{markdown_table(conv_tab)}
Depth from which each statistic stays within its CI of the limit (not available: only the limit itself;
`fig2_converged_depth.csv`):

{markdown_table(conv_depth)}
{"At the open-system default depth every statistic is within its CI of the limit for every r0." if not len(not_ok) else
 "At the open-system default depth some statistic is outside its tolerance of the limit at r0/dr = " +
 ", ".join(f"{r:g}" for r in not_ok.r0_over_dr) + " (see the table)."}
The deepest depth any statistic needed in the intermittent range is {need_max:.0f} shells. Outside it
(no outflow below 2.5, free flow above r_crit) nothing depends on depth. The integer variant (depths
{", ".join(str(d) if d else "open" for d in cfg['depths_particles'])}): the mean outflow at 30 shells
differs from the open system by more than 2 combined CIs at r0/dr = {", ".join(f"{r:g}" for r in q_diff) or "none"}
(`fig2_depth_convergence_particles.csv`).

*Why a shallow system is not the open one: the inlet-leak law.* With the free-space inflow a queue that
reaches the inlet packs the outermost shell (inner radius R = r0 + n - 1) to exactly rho_max, which no
interior shell reaches (an interior shell is filled by xi q min(N, A): only the fraction q of its free
space per step). A packed shell passes at most p(rho_max, R) A(R - dr) particles per step into the shell
below, p(rho_max, R) = X/(1+X), X = eps (gamma - dr/R): linear in R, ~ eps gamma pi R = 0.0126 R. Where
that is below what the exit would pass with a queue behind it, the jam front recedes from the exit by
gap propagation and ends up packed against the inlet, and the outflow of the whole system *is* the
inlet leak. Measured (`fig2_inlet_leak.csv`, every (r0, depth) where the limit is jammed and the leak is
below 0.8 of its outflow): measured / predicted = {ranges_text(lk.ratio, '.3f') if len(lk) else 'n/a'} over
{len(lk)} (r0, depth) pairs (r0/dr = {", ".join(f"{r:g}" for r in sorted(lk.r0_over_dr.unique()))}; depths
{", ".join(str(int(n)) for n in sorted(lk.n_shells.unique()))}). Near the crossover (leak between 0.8 and 1 times the limit's
outflow: {", ".join(f"r0 = {a:g}, {int(b)} shells: {c:.2f} measured, {d:.2f} leak, {e:.2f} limit" for a, b, c, d, e in
zip(lx.r0_over_dr, lx.n_shells, lx.mean_outflow, lx.inlet_leak, lx.limit_outflow)) or "none"}) the packed inlet is
intermittent and the outflow lies between the leak and the limit.
Once the leak exceeds the exit-limited throughput (e.g. r0 = 5: {s_open.loc[R0_FIG2A, 'mean_outflow']:.2f} per step,
reached near {(s_open.loc[R0_FIG2A, 'mean_outflow'] / 0.01257):.0f} dr) the inlet stops mattering: that is the
convergence seen above. Since no throughput exceeds Q_in, the depth with leak >= Q_in (R >= {R0_FIG2A + sm.default_n_shells(R0_FIG2A) - 1:g} dr) is
open for every r0, which is the default. (The literal eq. `min` inflow, `inflow_rule = "eq_min"`, is not
an open boundary: it matched the limit at r0 = 5 with 30 shells by coincidence but not with 60
shells, docs/shell_model.md.)

*Autocorrelation in the limit.* tau_int of the outflow at the default depth, intermittent range:
{ranges_text(tau_open, '.0f')} steps (`fig2_depth_convergence.csv`, column tau_int), against batches of
{batch_len} steps ({batch_len / max(tau_open.max(), 1):.0f} tau_int or more), so the batch-means intervals
remain valid; the deep queue does not lengthen the correlation time of the exit flow beyond that
(at 30 shells where the queue detached, r0 = 5: {cs[(cs.depth == '30') & (cs.r0_over_dr == R0_FIG2A)].tau_int.iloc[0]:.0f} steps).

![Fig. 2](fig2.png)

**Fig. 2a** (r0 = 5 dr, open-system depth, {cfg['aval_members']} runs x {cfg['aval_steps']} steps per variant):
geometric (discrete exponential) fits with exact 95 % bands; the rows with depth 30 are the finite-size
comparison (paper variant, 30 shells).

{markdown_table(fit_tab)}
Full range (s >= 1): the geometric law is {verdict_text(fp.p_value)} for the paper variant
(parametric-bootstrap KS with refit, p {fmt_p(fp.p_value)}, {fp.n} avalanches, mean {fp.mean:.2f}
particles, KS distance {fp.statistic:.4f}) and {verdict_text(fq.p_value)} for the integer variant
(p {fmt_p(fq.p_value)}, {fq.n} avalanches, mean {fq.mean:.2f}, KS distance {fq.statistic:.4f}).
Tail s >= {TAIL_S_MIN} (refitted on the tail, as experiments do): {verdict_text(tp.p_value)} for the paper
variant ({tp.n} avalanches, mean {tp.mean:.2f}, p {fmt_p(tp.p_value)}) and {verdict_text(tq.p_value)} for the
integer variant ({tq.n} avalanches, mean {tq.mean:.2f}, p {fmt_p(tq.p_value)}). The largest avalanche is
{big['paper']} particles (paper variant; the full-range fit expects {big_expected['paper']:.2g} avalanches
that large or larger) and {big['particles']} (integer variant; expected {big_expected['particles']:.2g}).
Finite-size comparison, 30 shells (the jam packed at the inlet): mean {f30.mean:.2f}, KS p {fmt_p(f30.p_value)}
(full range), tail s >= {TAIL_S_MIN} p {fmt_p(t30.p_value)} ({t30.n} avalanches): the shallow system's
avalanches are {f30.mean / fp.mean:.2g} times the size of the open system's, so the verdicts below are
those of the open system.

Likelihood-ratio tests of the exponential against other laws (`comparison.stats.exponential_vs`;
Vuong's test for the non-nested power law and lognormal, the nested LR test for the stretched
exponential, whose beta = 1 is the geometric law; R > 0 favours the exponential; verdict at 5 %;
`fig2a_lrt.csv`):

{markdown_table(lrt)}
Paper variant, full range: {lrt_sentence(lrt, 'paper', 1)}. Paper variant, s >= {TAIL_S_MIN}:
{lrt_sentence(lrt, 'paper', TAIL_S_MIN)}. Integer variant, full range: {lrt_sentence(lrt, 'particles', 1)}.
Integer variant, s >= {TAIL_S_MIN}: {lrt_sentence(lrt, 'particles', TAIL_S_MIN)}.

{claim_text(fits, tails, lrt, fmt_p)}

**Fig. 2b/2c** (the runs of the depth study: {cfg['members']} seeds x {cfg['steps']} steps per point; error
bars: standard error over seeds; a run is *free flow* when its mean outflow is Q_in within 5 %, *jammed*
when it flows but less; dashed: 30 and 60 shells, paper variant).
{regime_text(summ, 'paper', 'Paper variant')} {regime_text(summ, 'particles', 'Integer variant')}
The expected boundaries are 1/gamma = 2.5 (p(rho_max, r0) = 0 at the exit interface: the clogged
state is absorbing, tested) and r_crit(Q_in) = 16/pi dr = {R_CRIT_QIN:.2f} dr, above which a stationary
free flow carrying Q_in exists (for Q_in = 4 the paper's "large outlets"). Above r_crit(Q_in) the jam
is bistable (started from a full jam, r0 = 6 and 8 stay jammed, docs/shell_model.md): noise can start
a jam that never clears, so where free flow begins depends on the noise and the run length.
{shift}The reason is the noise, not the mean flux: in stationary free flow at r0 = {fl.loc['paper', 'r0_over_dr']:g} dr the
first shell's fill fraction N/capacity is {fl.loc['paper', 'fill_mean']:.3f} +- {fl.loc['paper', 'fill_std']:.3f}
(max {fl.loc['paper', 'fill_max']:.2f}) in the paper variant and {fl.loc['particles', 'fill_mean']:.3f} +-
{fl.loc['particles', 'fill_std']:.3f} (max {fl.loc['particles', 'fill_max']:.2f}) in the integer variant
(`shell_free_flow_fluctuations.csv`). In the paper variant only the coordination draw is random
(J = q min(N, A) k/N, k ~ Binomial(N, p), p close to 1 in free flow, so Var J ~ q^2 N p (1 - p) is
small); in the integer variant every particle also draws whether it finds a free slot
(Binomial(m, p q), Var ~ m p q (1 - p q)), on integer counts of a few particles, and the exit
releases Binomial numbers. These fluctuations fill the first shell now and then, p drops to
p(rho_max) and the bistable jam takes over; the further above r_crit(Q_in), the rarer (times to the
first jam: docs/shell_model.md). {q_free_txt}

In the open system the intermittent range is exit-controlled throughout: at r0 = 5 dr the mean outflow
is {s_open.loc[R0_FIG2A, 'mean_outflow']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'mean_outflow']:.2f}), the stopped fraction
{s_open.loc[R0_FIG2A, 'stopped_fraction']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'stopped_fraction']:.2f}), std/mean
{s_open.loc[R0_FIG2A, 'relative_std']:.2f} (30 shells: {s30.loc[R0_FIG2A, 'relative_std']:.2f}). The paper does not
give its system depth; its three regimes and boundaries (2.5 and 16/pi) are reproduced, the numbers are
those of the open system.

*The same geometry for the hopper and the crowd* (docs/shell_model.md): a silo with a free surface and
re-injection corresponds to the open-system depth (its discharge does not depend on the fill height,
and a shell model cut at the fill height H would be limited by its packed inlet wherever
inlet_leak(H) is below the exit's throughput, H < ~{(s_open.loc[R0_FIG2A, 'mean_outflow'] / 0.01257):.0f} d at r0 = 5 d); a room
emptied without inflow corresponds to its physical depth, n_shells = (R_room - r0)/dr, with the inflow
effect off and the measured initial occupancy.

![accuracy versus cost](accuracy_shell.png)

**What accuracy costs (run length).** Left: 95 % CI half-width of the mean outflow at r0 = 5 dr, open-system depth, by batch means
(20 batches, valid once a batch is much longer than the integrated autocorrelation time
tau_int ~ {ci_summ.tau_int.iloc[-1]:.0f} steps), with the naive iid interval for comparison (too small by
sqrt(tau_int)), and the CI of the mean avalanche size (batch means over consecutive avalanches, and
the exact geometric interval, which assumes independent geometric sizes); all fall as steps^(-1/2)
once batches are long, so one more digit costs 100 times the steps. Middle: the same against wall
time per run (open-system depth, its burn-in of ~1.1e4 steps included, compiled kernel). Right: deterministic limit
(xi = 1) against the continuum rho_-(r, Q_in) at fixed geometry r0 = 2, inlet 12, r_crit = 1: L1 error
versus dr and wall time (best of 5 after a warm-up run), observed order {order:.2f} (first-order monotone
flux (1 - rho_d) rho_u). The work (shells x steps) grows as dr^-{work:.2f}; the measured wall time as
dr^-{cost_all:.2f} (least squares over dr = {conv.dr.max():g} ... {conv.dr.min():g}, {conv.wall_s.iloc[0] * 1e3:.2f} to
{conv.wall_s.iloc[-1] * 1e3:.2f} ms per run) and as dr^-{cost_fine:.2f} between the two finest: at coarse dr the
fixed cost per run (Python set-up, geometry table) is a large part of the time, so the cost approaches
the work's dr^-2 only at fine dr ({conv.shell_updates_per_s.iloc[0]:.1e} to {conv.shell_updates_per_s.iloc[-1]:.1e}
shell-updates/s). The L-infinity error does not converge
({conv.linf.iloc[-1]:.4f} for every dr, at the first shell): eq. `eleven` lets the half-disc leave at
2 r0 rho0 v0 (no (1 - rho) factor), so its stationary density is Q_in/(2 r0 v0), not rho_-(r0), and the
first shell adjusts to it; a one-cell boundary layer, O(dr) in L1.

**The deterministic limit in a transient** (`shell_godunov_transient.csv`): the same geometry filled
from empty (Q = pi/4, t = 6) against the continuum Godunov solver on the same cells. Behind the front
the difference falls like dr ({trans.l1_behind_front.iloc[0]:.1e} to {trans.l1_behind_front.iloc[-1]:.1e}); at the
front it does not ({trans.l1_front.iloc[0]:.1e} to {trans.l1_front.iloc[-1]:.1e}, against an L1 norm of
{trans.l1_norm.iloc[-1]:.2f}): the entropy solution is a rarefaction fan into vacuum, but with dt = dr/v0 a
shell in front of an empty shell passes all its particles on in one step, so the shell model moves
a jump at exactly v0 (leading edge at {trans.front_shell.iloc[-1]:.3f}, fan edge {trans.front_exact.iloc[-1]:.3f}).
The paper's discretisation reproduces the continuum's stationary states and smooth parts, not its
fans into empty space (docs/shell_model.md).

{markdown_table(ci_summ)}
{markdown_table(conv)}
{markdown_table(trans)}
"""
    summary = {
        "fig2a_paper_mean": fp.mean, "fig2a_paper_ci": list(fp.ci), "fig2a_paper_p_value": fp.p_value,
        "fig2a_paper_n": fp.n, "fig2a_particles_mean": fits["particles"].mean,
        "fig2a_particles_p_value": fits["particles"].p_value,
        "fig2a_paper_tail_mean": tails["paper"].mean, "fig2a_paper_tail_p_value": tails["paper"].p_value,
        "fig2a_particles_tail_p_value": tails["particles"].p_value,
        "fig2a_lrt_favoured": {f"{v}_s{s}_{a}": f for v, s, a, f in
                               zip(lrt.variant, lrt.s_min, lrt.alternative, lrt.favoured)},
        "free_flow_from_r0_over_dr_paper": bp["free_min"], "free_flow_from_r0_over_dr_particles": bq["free_min"],
        "continuum_limit_wall_exponent": cost_all,
        "clog_threshold_r0_over_dr": 2.5, "r_crit_qin_over_dr": R_CRIT_QIN,
        "continuum_limit_order": order, "continuum_limit_l1_finest": float(conv.l1.iloc[-1]),
        "godunov_transient_l1_front_finest": float(trans.l1_front.iloc[-1]),
        "godunov_transient_l1_behind_front_finest": float(trans.l1_behind_front.iloc[-1]),
        "mean_outflow_r0_5_30_shells": float(s30.loc[5.0, "mean_outflow"]),
        "mean_outflow_r0_5_open": float(s_open.loc[5.0, "mean_outflow"]),
        "stopped_fraction_r0_5_open": float(s_open.loc[5.0, "stopped_fraction"]),
        "relative_std_r0_5_open": float(s_open.loc[5.0, "relative_std"]),
        "open_depth_all_within_ci": bool(len(not_ok) == 0),
        "converged_depth_max_intermittent": float(need_max),
        "tau_int_open_max": float(tau_open.max()) if len(tau_open) else math.nan,
        "inlet_leak_ratio_range": [float(lk.ratio.min()), float(lk.ratio.max())] if len(lk) else [],
        "inlet_leak_pairs": int(len(lk)),
        "wall_time_s": wall,
    }
    return ReportSection(title="Stochastic shell model: Fig. 2 and its cost", markdown=md, key="shell",
                         summary=summary, files=files)
