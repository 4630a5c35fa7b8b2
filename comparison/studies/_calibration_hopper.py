"""Calibration study, part 3: the hopper (pymunk silo), its fit, cross-validation, regimes and profile.

Called by :func:`comparison.studies.calibration.reproduce`; returns (markdown, summary, widths).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.calibrate import PARAMS, fit_p
from comparison.pipeline.report import markdown_table
from comparison.studies.calibration import _comp_md, _fit_md, _summ, _write_cal, widths_vs_time

__all__ = ["hopper_part", "hopper_record"]


def hopper_record(D: float, cfg: dict, seed: int) -> dict:
    from discrete import hopper

    t0 = time.perf_counter()
    res = hopper.run(orifice_width=D, duration=cfg["hop_duration"], seed=seed, n_particles=cfg["hop_n"],
                     width=cfg["hop_width"])
    return {"params": res.params, "events": res.events, "shells": res.shells, "transitions": res.transitions,
            "flow_rate": res.diagnostics["flow_rate"], "clogs": res.clogs, "diagnostics": res.diagnostics,
            "wall_s": time.perf_counter() - t0}


def hopper_part(out: Path, cfg: dict, seed: int, files: list[str], progress):
    from comparison.calibrate.pipeline import calibrate_hopper

    try:
        rec = hopper_record(6.0, cfg, seed)
    except ImportError as exc:  # pragma: no cover - the discrete model is optional at import time
        return f"**Hopper.** not available ({exc}).\n", {"available": False}, None
    cal = calibrate_hopper([rec], seed=seed, members=cfg["shell_members"], n_bootstrap=cfg["n_boot"])
    _write_cal(out, "hopper", cal, files)
    progress(0.5, "calibration: hopper, small orifice")
    # regimes: a smaller orifice, and the shell model with the fitted p at both r0/dr
    small = hopper_record(cfg["hop_small"], cfg, seed + 1)
    from comparison.calibrate.crossval import shell_with_fit

    rows = []
    for D, r in ((6.0, rec), (cfg["hop_small"], small)):
        t_obs = float(r["params"]["duration"] - r["params"]["transient"])
        runs = shell_with_fit(cal.fit, r0_over_dr=D / 2, n_shells=None, steps=2000,
                              members=cfg["shell_members"], seed=seed, f=1.0,
                              q_in=r["flow_rate"] * cal.units.dt, burn_in=None)
        rows.append({"D_over_dr": D, "hopper_flow_rate": r["flow_rate"], "hopper_clogs": int(len(r["clogs"])),
                     "hopper_stopped_fraction": r["diagnostics"].get("stopped_fraction"),
                     "hopper_time": t_obs,
                     "shell_mean_outflow_per_dt": float(np.mean([x.mean_outflow for x in runs])),
                     "shell_stopped_fraction": float(np.mean([x.stopped_fraction() for x in runs])),
                     "shell_relative_std": float(np.nanmean([x.relative_std for x in runs]))})
    reg = pd.DataFrame(rows)
    reg.to_csv(out / "calibration_hopper_regimes.csv", index=False)
    files.append("calibration_hopper_regimes.csv")
    # time-averaged density profile: hopper, shell model with the fit, continuum rho_-/rho_+
    from comparison.calibrate.crossval import density_profiles
    from figures.calibration import draw_profiles

    q_step = rec["flow_rate"] * cal.units.dt
    prof_run = shell_with_fit(cal.fit, r0_over_dr=3.0, n_shells=None, steps=2000, members=1, seed=seed, f=1.0,
                              q_in=q_step, burn_in=None, record_occupancy=True)[0]
    prof = density_profiles(rec["shells"], prof_run, rho_max=cal.units.rho_max, dr=cal.units.dr, q_per_step=q_step)
    prof.to_csv(out / "calibration_hopper_profile.csv", index=False)
    draw_profiles(prof, out / "calibration_hopper_profile.png", title="hopper D = 6: time-averaged density")
    files += ["calibration_hopper_profile.csv", "calibration_hopper_profile.png"]
    mad_model = float(np.mean(np.abs(prof["shell_model"] - prof["discrete"])))
    below = prof["r_over_dr"] <= 12
    g = cal.fit
    thr = (f"not determined ({g.describe('gamma')})") if not g.identified["gamma"] else f"{2 / g.gamma:.3g}"
    # the direct observation model on the same transitions, for comparison
    fd = fit_p(cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max, observation="direct")
    direct_md = markdown_table(pd.DataFrame([{"parameter": k, "direct model (P = p)": fd.describe(k)} for k in PARAMS]))
    md = (f"**Hopper (D = 6 d, {cfg['hop_n']} disks, {cfg['hop_duration']:g} time units).** Units: "
          f"dr = 1 d (mean diameter), rho_max = {cal.units.rho_max:.3g} /d^2 (pile packing), v0 = W/(D rho_0) = "
          f"{cal.units.v_free:.3g}, measured dr/v0 = {cal.extra['dt_measured']:.3g} against the sampling "
          f"interval {cal.units.dt:g} used as the shell step. Over-dispersion chi2/df = {g.dispersion:.2f} "
          "(particles move together; the profile intervals are too narrow by about its square root, the "
          "bootstrap over time blocks is the interval to quote).\n\n" + _fit_md(cal)
          + "\nA gap-model fit at p = 1 (beta at its lower bound, eps large) means the disks move into shells "
          "faster than eq. min's free fraction 1 - rho_inner/rho_max allows: the pile dilates as it flows, so the "
          "packing density is not a hard capacity. The direct model (P = p, the receiving shell's state absorbed "
          f"into p; dispersion {fd.dispersion:.2f}) on the same rows:\n\n" + direct_md
          + "\nCross-validation (shell model with the gap-model p, open-system depth, inflow W dt):\n\n" + _comp_md(cal)
          + "\nSensitivity (+-20 %):\n\n" + markdown_table(cal.sensitivity)
          + f"\nRegimes: the shell model with the fitted p predicts complete clogging for D/dr < 2/gamma-hat = {thr}. "
          "Hopper runs and the fitted shell model at two orifices:\n\n" + markdown_table(reg)
          + f"\nTime-averaged density (shells 1-{int(prof['shell'].max())}, rho/rho_max): mean |shell model - hopper| = "
          f"{mad_model:.3f}; the hopper's pile sits at {prof.loc[below, 'discrete'].mean():.2f} for r <= 12 dr, the fitted "
          f"shell model at {prof.loc[below, 'shell_model'].mean():.2f}, the continuum's jammed branch rho_+(r, Q = W dt = "
          f"{q_step:.2f}) at {np.nanmean(prof.loc[below, 'rho_plus']):.2f} and its free branch at "
          f"{np.nanmean(prof.loc[below, 'rho_minus']):.2f} (NaN inside r_crit): the jammed branch is the one that "
          "applies (a queue behind the exit); the shell model with the fitted p lies "
          f"{np.nanmean(prof.loc[below, 'shell_model'] - prof.loc[below, 'rho_plus']):+.2f} from it, the hopper "
          f"{np.nanmean(prof.loc[below, 'discrete'] - prof.loc[below, 'rho_plus']):+.2f} (its gravity-packed pile is "
          "denser than the linear fundamental diagram's jam).\n\n![profile](calibration_hopper_profile.png)\n"
          + "\nCaveats: " + "; ".join(cal.caveats) + ".\n\n"
          "![p check](calibration_hopper_p.png) ![avalanches](calibration_hopper_avalanches.png)\n")
    widths = widths_vs_time("hopper D=6", cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max,
                            fractions=(0.125, 0.25, 0.5, 1.0), wall_per_time=rec["wall_s"] / rec["params"]["duration"],
                            observation="direct")
    return md, {**_summ(cal), "regimes": reg.to_dict("records"), "profile_mad": mad_model,
                "direct": {k: fd.describe(k) for k in PARAMS}}, widths
