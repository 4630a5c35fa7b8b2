"""The gap section's text: gap speeds, the regimes, the convergence, the channel switch and the
front reversals, from the tables :func:`comparison.studies.gap.reproduce` computed."""
from __future__ import annotations

from comparison.analysis.fronts import FRONT_HYSTERESIS, FRONT_R0
from comparison.pipeline.report import ReportSection, markdown_table


def gap_section(*, cfg, ch, conv, cpu, files, reg, rev, speed, wall, walls) -> ReportSection:
    """The section "Gap propagation and the alternating jam front" from the study's tables."""
    far = speed.iloc[-3:]
    near = speed.iloc[:2]
    md = f"""The paper's second continuum regime: where eq. `min`'s second terms bind, the gap density
rho-hat = rho_max - rho obeys d rho-hat/dt + d(rho-hat V-hat)/dr = -rho-hat V-hat/r with V-hat = v0 xi-bar, in queues
V-hat = v0 eps (gamma - dr/r). `continuum.gap.solve_switched` solves it switched with particle propagation
(eq. `cont`), `continuum.mean_field` is eq. `min`/`eleven` with xi -> p (docs/gap_regime.md).

![gap regime](gap.png)

**Gap speed in a queue** (stochastic shell model, {cfg['speed_members']} members; a gap of 2 % of the shell at
r0 = 2 dr behind a clogged exit, its centroid followed; bootstrap over members):

{markdown_table(speed[['r_lo', 'r_hi', 'V_paper', 'V_p_max', 'V_stochastic', 'lo', 'hi', 'V_mean_field', 'V_switched', 'ratio', 'ratio_lo', 'ratio_hi']])}
Stochastic / paper: {near['ratio'].iloc[0]:.3g} [{near['ratio_lo'].iloc[0]:.3g}, {near['ratio_hi'].iloc[0]:.3g}] at
3-4 dr, {far['ratio'].iloc[-1]:.3g} [{far['ratio_lo'].iloc[-1]:.3g}, {far['ratio_hi'].iloc[-1]:.3g}] at 20-28 dr: the paper's V-hat
holds far from the exit; near it the discrete shells' O(dr/r) terms matter (a gap in shell k jumps at
p(rho_max, r_k + dr), column V_p_max, an upper envelope). Stochastic against mean-field: the noise does not change the
mean gap speed. The switched solver's gap content moves at V-hat (1 - dr/r) (eq. `min`'s A(r - dr)/A(r)).

**Fig. 2 regimes** (Q_in = 4, open-system depth, {cfg['regime_members']} members x {cfg['regime_steps']} steps):

{markdown_table(reg[['regime', 'r0_over_dr', 'model', 'mean_outflow', 'lo', 'hi', 'outflow_ratio', 'profile_L1', 'gap_share']])}
What the noise xi adds = stochastic against mean-field (same p, same geometry).

**Mean-field shell model against the switched solver as dr -> 0** (r0 = 1, a jam on [1, 2.5] draining, T = 4):

{markdown_table(conv)}
**Channel scene** (scenes/channel.toml, step = {ch['step']:.3g} m): the solver's regime map agrees with the paper's
condition w rho > [w + dx dw/dx] rho_max at {ch['agree']} of {ch['faces']} face samples ({ch['disagree']} disagree);
the printed form rho-hat < -rho_max dx dw/dx (no 1/w) would decide {ch['printed_form_differs']} samples differently;
{ch['gap_faces']} samples are gap faces; the queue's largest density is {ch['max_fill']:.3g} rho_max against a
threshold of {ch['threshold_fill_there']:.3g} rho_max there; max |rho - rho_godunov| = {ch['max_diff_godunov']:.3g}.

**Alternating jam front** (R(t) of `comparison.calibrate.queue.queue_front`, threshold rho_max/2, a reversal = a move back
by >= {FRONT_HYSTERESIS:g} dr; models at r0 = {FRONT_R0:g} dr; crowd: the calibration's fed room; Wuppertal 2018 entrance records):

{markdown_table(rev[['system', 'records', 'duration', 'reversals', 'rate_per_shell_time', 'rate_per_shell_time_lo', 'rate_per_shell_time_hi', 'amplitude_over_dr', 'amplitude_lo', 'amplitude_hi', 'mean_R_over_dr']])}
Wall time {wall:.1f} s, CPU time {cpu:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in walls.items())} wall).
"""
    summary = {"gap_speed": speed.to_dict("records"), "regimes": reg.to_dict("records"),
               "convergence": conv.to_dict("records"), "channel": ch, "front_reversals": rev.to_dict("records"),
               "wall_s": wall, "cpu_s": cpu, "wall_parts_s": walls}
    return ReportSection(title="Gap propagation and the alternating jam front", markdown=md, key="gap",
                         summary=summary, files=files)
