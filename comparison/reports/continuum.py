"""The continuum section's text: Fig. 1a/1b and the channel against the closed forms, the orders
and the cheapest scheme per target error, from what :func:`comparison.studies.continuum.reproduce`
computed."""
from __future__ import annotations

from comparison.pipeline.report import ReportSection, markdown_table


def continuum_section(*, cheap, files, n_fig, orders, res_a, res_b, res_c, scale, table, sizes,
                      ref_factor) -> ReportSection:
    """The section "Continuum model: Fig. 1 and accuracy versus cost" from the study's runs and tables."""
    sa, sb, sc = res_a.summary, res_b.summary, res_c.summary
    fin = table[(table["case"] == "shock")].sort_values("n_cells").groupby("scheme").tail(1)
    shock_dr = ", ".join(f"{r.scheme} {r.error_over_dr:.3g} dr (N={r.n_cells})" for r in fin.itertuples())
    ordd = {f"{r.scheme}/{r.case}": round(r.order, 3) for r in orders.itertuples()}
    cheap_txt = "\n".join(
        f"- {r['case']}, error {r['target']:g}: **{r['cheapest']}** ({r[r['cheapest'] + ' [s]']:.3g} s"
        + (", extrapolated" if r[r["cheapest"] + " extrapolated"] else "") + ")"
        for r in cheap.to_dict("records"))
    md = f"""Continuum model (eq. `cont` with eq. `velocity`), finite volumes on the area-weighted form,
scene files `scenes/fig1a.toml` and `scenes/fig1b.toml` with `grid.n_cells={n_fig}`, first-order Godunov
as in the paper.

![Fig. 1](fig1_continuum.png)

**Fig. 1a** (lengths in units of r_crit(Q_in), Q_in = pi/4, r0 = 2, inflow rho_-(12, Q_in) = {sa['rho_in']:.4f},
free exit, a Gaussian hump of height 0.2 at r = 8): the hump moves to the exit, steepens and leaves; at t = 40
the profile is stationary (residual {sa['residual']:.1e}) and its L1 distance to the exact cell averages of
rho_-(r, Q_in) is {sa['L1_error_free']:.2e} (first order, O(dr)). Particle balance {sa['mass_balance']:.1e}.

**Fig. 1b** (rho(2.8) = 0.1, r0 = 0.5, Q_out = 2 r0 q_max = 0.25, step at R0 = 1.2): a queue on
rho_+(r, Q_out) behind the exit; the shock moves upstream and follows the shock equation: R(8) =
{sb['R_final_numerical']:.4f} against {sb['R_final_theory']:.4f}, max error {sb['shock_error_max_over_dr']:.2f} dr over
t in [0, 8] (table `fig1b_shock.csv`). Particle balance {sb['mass_balance']:.1e}.

**Channel** (`scenes/channel.toml`: the width-varying form d rho/dt + d(rho V)/dx = -(rho V/w) dw/dx of the
paper's closing section; a corridor narrowing linearly from 8 m to a 1.2 m door over 20 m, Weidmann diagram,
Q_in = 3 persons/s against the door capacity Q_out = {sc['Q_out']:.3f} persons/s): a queue on the jammed branch
w(x) q(rho) = Q_out grows upstream; its front follows the shock equation with f pi R replaced by w(R) and the
diagram's numerical branches: R(60 s) = {sc['R_final_numerical']:.3f} m against {sc['R_final_theory']:.3f} m,
max error {sc['shock_error_max_over_dr']:.2f} dr (table `channel_shock.csv`). Particle balance {sc['mass_balance']:.1e}.

![channel](channel_continuum.png)

**What accuracy costs.** Error against wall time for each scheme ({scale} scale, N = {', '.join(map(str, sizes))};
numba warmed up). Steady: L1 against exact cell averages of rho_- (Fig. 1a set-up without hump, to t = 60).
Shock: max |R_num - R(t)| over 17 times in [0, 8] (Fig. 1b). Transient: L1 error of the smooth Fig. 1a hump
at t = 2 against a reference solution on a grid {ref_factor}x finer than the finest one (wb2, MC, SSP-RK3) --
self-convergence, the only case without a closed form.

![accuracy](accuracy_continuum.png)

Observed orders (fit of log error against log N):

{markdown_table(orders)}
Shock-position error in units of the cell size at the finest grid: {shock_dr}.
The well-balanced scheme is exact at cell centres for the steady state, so its "steady" error is only the
difference between centre values and cell averages (O(dr^2)). In the shock case the states on both sides of the
shock are stationary, so the shock position is fixed by particle conservation and by how well each scheme
represents rho_- and rho_+: godunov's discrete steady states are rho_+- shifted by O(dr), which moves the shock by
a fixed fraction of a cell (first order); wb holds rho_+- exactly and MUSCL to O(dr^2), so their shock errors are
far below one cell (the estimator is the sub-cell volume-of-fluid position of `scene_continuum.shock_location`).

Cheapest scheme for a target error (seconds per run, interpolated in the measured range):

{markdown_table(cheap)}
{cheap_txt}

Full table: `accuracy_continuum.csv`.
"""
    summary = {
        "fig1a_L1_error_free": sa["L1_error_free"], "fig1a_residual": sa["residual"],
        "fig1a_mass_balance": sa["mass_balance"], "fig1b_shock_error_max_over_dr": sb["shock_error_max_over_dr"],
        "fig1b_R8_numerical": sb["R_final_numerical"], "fig1b_R8_theory": sb["R_final_theory"],
        "fig1b_mass_balance": sb["mass_balance"], "orders": ordd,
        "cheapest": {f"{r['case']}@{r['target']:g}": r["cheapest"] for r in cheap.to_dict("records")},
        "n_cells_fig1": n_fig,
        "channel_shock_error_max_over_dr": sc["shock_error_max_over_dr"],
        "channel_R60_numerical": sc["R_final_numerical"], "channel_R60_theory": sc["R_final_theory"],
        "channel_mass_balance": sc["mass_balance"],
    }
    return ReportSection(title="Continuum model: Fig. 1 and accuracy versus cost", markdown=md, key="continuum",
                         summary=summary, files=files)
