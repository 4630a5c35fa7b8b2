"""Calibration study, part 6: held-out cross-validation and the diagnostics (issue 14 §3).

Every record is fitted on some of its rows and validated on others (never the same rows):

- the hopper at D = 2, 3, 4, 6, 8 d: runs with different seeds at the measured Delta t (a pilot
  run per D measures dr/v0, :func:`comparison.calibrate.pipeline.hopper_dt_measured`); fold = one
  seed, fitted on the others; the shell model is the silo kept full (outermost shell full);
- the social-force crowd (the draining room of part 4) and the three real rooms (two Wuppertal
  2018 runs, AO_300): one run each, split into two contiguous time blocks with equal exits; fit
  on one block, drain the other block's initial occupancies in the shell model;
- for the selected law (``comparison.calibrate.laws.select_law`` on the training rows) and for
  ``paper``; quantities: mean outflow, avalanche mean, lapse, std/mean, stopped fraction, density
  profile (:func:`comparison.calibrate.crossval.crossvalidate`);
- per record the three assumption tests (:func:`comparison.calibrate.crossval.diagnose`): the
  Markov test, the observation model (gap vs direct, held out) and eq. ``eleven``'s exit rule.

Called by :func:`comparison.studies.calibration.reproduce`; :func:`heldout_part` returns
(markdown, summary). Files: ``calibration_heldout.csv`` (law x record x fold x quantity x
verdict), ``calibration_heldout_summary.csv`` (law x record x quantity, folds pooled),
``calibration_diagnostics.csv``, ``calibration_goal.csv``.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.calibrate.cells import passage_times
from comparison.calibrate.crossval import (OUTFLOW_GOAL, CrossRecord, Part, crossvalidate, diagnose,
                                           split_in_time)
from comparison.pipeline.report import markdown_table

__all__ = ["HELDOUT", "REAL_ROOMS", "hopper_crossrecords", "positions_crossrecord", "experiment_crossrecord",
           "heldout_part", "summary_table", "goal_table", "diagnostics_table"]

#: The three real rooms (comparison/records/datasets.py): two Wuppertal 2018 runs and AO_300.
REAL_ROOMS = ("wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0", "ao_300")

#: Record sets per scale: hopper widths ``D`` (d), ``seeds`` runs per D of ``duration`` time units
#: after a ``pilot`` run (measured dr/v0), silo of ``n`` disks and ``width`` d; shell-model
#: ``members`` per held-out part; ``max_folds`` parts held out per record (None: every part);
#: ``select_folds`` the law selection's folds within a training set; ``rooms`` the real rooms.
#: The quick scale (inside ``egress reproduce``'s budget) holds out one part per record on D = 2
#: (clogging) and 8 (free flow), the crowd and one real room; the full scale runs the issue's whole set:
#: D = 2, 3, 4, 6, 8, every fold, the three rooms (the law selection, three laws with intervals
#: per training set, is the cost).
HELDOUT = {
    "quick": dict(D=(2.0, 8.0), seeds=2, duration=50.0, pilot=20.0, n=600, width=30.0, members=4,
                  max_folds=1, select_folds=3, rooms=REAL_ROOMS[:1]),
    "full": dict(D=(2.0, 3.0, 4.0, 6.0, 8.0), seeds=3, duration=150.0, pilot=25.0, n=1200, width=40.0,
                 members=10, max_folds=None, select_folds=5, rooms=REAL_ROOMS),
}


# ---------------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------------

def hopper_crossrecords(cfg: dict, seed: int, *, workers: int | None = None, progress=None) -> tuple[list, dict]:
    """One :class:`CrossRecord` per hopper width: a pilot run per D measures dr/v0, then ``seeds``
    runs per D sampled at that interval (whole read-outs); fold = one seed. Returns (records,
    {D: info})."""
    from comparison.calibrate.pipeline import (MEASURED_DT_CHECK_EVERY, hopper_dt_measured, hopper_runs,
                                               hopper_bulk, hopper_sampling_interval, hopper_units)

    base = dict(n_particles=cfg["n"], width=cfg["width"], check_every=MEASURED_DT_CHECK_EVERY)
    ss = np.random.SeedSequence(seed)
    seeds = [int(s.generate_state(1)[0]) for s in ss.spawn(len(cfg["D"]) * (cfg["seeds"] + 1))]
    pilots = [dict(base, orifice_width=D, duration=cfg["pilot"], seed=seeds[i * (cfg["seeds"] + 1)])
              for i, D in enumerate(cfg["D"])]
    pil = hopper_runs(pilots, workers=workers, progress=progress, label="held-out hopper pilots")
    tasks, info = [], {}
    for i, (D, p) in enumerate(zip(cfg["D"], pil)):
        dt_p, _ = hopper_dt_measured(p["shells"], flow_rate=p["flow_rate"], orifice_width=D, dr=float(p["params"]["dr"]))
        if not (math.isfinite(dt_p) and dt_p > 0):
            dt_p = 0.4  # the pilot clogged for good: the default interval (noted below)
        dt_s = hopper_sampling_interval(dt_p, dt=float(p["params"]["dt"]), check_every=MEASURED_DT_CHECK_EVERY)
        info[D] = {"dt_pilot": dt_p, "dt_s": dt_s}
        for j in range(cfg["seeds"]):
            tasks.append(dict(base, orifice_width=D, duration=cfg["duration"], dt_s=dt_s,
                              seed=seeds[i * (cfg["seeds"] + 1) + 1 + j]))
    runs = hopper_runs(tasks, workers=workers, progress=progress, label="held-out hopper runs")
    recs = []
    for i, D in enumerate(cfg["D"]):
        rr = runs[i * cfg["seeds"]:(i + 1) * cfg["seeds"]]
        p = rr[0]["params"]
        t0, t1 = float(p["transient"]), float(p["duration"])
        shells = pd.concat([r["shells"].assign(run=k) for k, r in enumerate(rr)], ignore_index=True)
        W = float(np.mean([r["flow_rate"] for r in rr]))
        units, uinfo = hopper_units(shells, flow_rate=W, orifice_width=D, dr=float(p["dr"]), dt_s=float(p["dt_s"]),
                                   bulk=hopper_bulk(rr))
        parts = []
        for k, r in enumerate(rr):
            tr = r["transitions"]
            tr = tr[tr["t"] >= t0]
            sh = r["shells"][r["shells"]["t"] >= t0]
            parts.append(Part(label=f"seed {k}", transitions=tr, exit_times=passage_times(r["events"]),
                              shells=sh, t_start=t0, t_end=t1))
        notes = [f"D = {D:g}: dt = {units.dt:g} (pilot dr/v0 = {info[D]['dt_pilot']:.3g}, this record's "
                 f"{uinfo['dt_measured']:.3g}); rho_max = {units.rho_max:.3g} ({units.method['rho_max']})"]
        info[D].update(dt_measured=uinfo["dt_measured"], rho_max=units.rho_max, flow_rate=W,
                       wall_s=float(sum(r["wall_s"] for r in rr)))
        recs.append(CrossRecord(name=f"hopper D={D:g}", kind="fed", dr=units.dr, dt=units.dt, rho_max=units.rho_max,
                                r0=D / 2.0, n_shells=int(p["n_shells"]), f=float(p["f"]), parts=parts, notes=notes))
    return recs, info


def positions_crossrecord(name: str, pos: pd.DataFrame, ev: pd.DataFrame, *, center, inward, r0: float,
                          units=None, n_parts: int = 2) -> CrossRecord:
    """A draining record (positions t, particle, x, y; exits particle, t) as a :class:`CrossRecord`:
    units measured as in :func:`comparison.calibrate.pipeline.calibrate_positions` (unless given),
    shells to the crowd's extent, transitions and occupancies every Delta t, split into ``n_parts``
    contiguous time blocks with equal numbers of exits."""
    from comparison.calibrate.pipeline import crowd_extent, draining_geometry, measure_crowd_units, sampling
    from discrete.extraction import shell_occupancies, shell_transitions

    r_extent = crowd_extent(pos, center=center, inward=inward)
    if units is None:
        units = measure_crowd_units(pos, center=center, inward=inward, r0=r0, r_extent=r_extent)
    geo = draining_geometry(center=center, inward=inward, r0=r0, dr=units.dr, r_extent=r_extent)
    times, dt_eff = sampling(pos, units.dt)
    tr = shell_transitions(pos, geo, events=ev, dt_sample=units.dt)
    sh = shell_occupancies(pos[pos["t"].isin(times)], geo)
    full = np.arange(geo.n_shells + 1)

    def occupancy_at(t):
        ts = times[min(np.searchsorted(times, t - 1e-9), times.size - 1)]
        s = sh[sh["t"] == ts].set_index("shell")["n"]
        return s.reindex(full, fill_value=0).to_numpy(float)

    e = ev["t"].to_numpy(float)
    parts = split_in_time(tr, e, sh, n_parts=n_parts, t_start=float(times[0]), t_end=float(e.max()) + dt_eff,
                          initial_occupancy=occupancy_at)
    return CrossRecord(name=name, kind="draining", dr=units.dr, dt=dt_eff, rho_max=units.rho_max, r0=r0,
                       n_shells=geo.n_shells, parts=parts,
                       notes=[f"{name}: dr = {units.dr:.3g} m, dt = {dt_eff:.3g} s, rho_max = {units.rho_max:.3g} /m^2, "
                              f"{len(ev)} exits, {n_parts} time blocks"])


def experiment_crossrecord(name: str) -> CrossRecord:
    """:func:`positions_crossrecord` of a shipped experiment."""
    from comparison.calibrate.pipeline import experiment_record

    pos, ev, center, inward, r0 = experiment_record(name)
    return positions_crossrecord(f"experiment:{name}", pos, ev, center=center, inward=inward, r0=r0)


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------

def summary_table(table: pd.DataFrame) -> pd.DataFrame:
    """Law x record x quantity over the folds: the folds' effects (mean, min, max), the verdict
    words of the folds, and ``verdict`` = the common word when all folds agree, else ``mixed``."""
    rows = []
    for (rec, law, q), g in table.groupby(["record", "law", "quantity"], sort=False):
        v = list(g["verdict"])
        rows.append({"record": rec, "law": law, "law_name": "/".join(sorted(set(g["law_name"]))), "quantity": q,
                     "discrete": float(g["discrete"].mean()), "model": float(g["model"].mean()),
                     "effect": float(g["effect"].mean()), "effect_min": float(g["effect_lo"].min()),
                     "effect_max": float(g["effect_hi"].max()), "effect_kind": g["effect_kind"].iloc[0].split(" (")[0],
                     "folds": len(g), "verdicts": ", ".join(v),
                     "verdict": v[0] if len(set(v)) == 1 else "mixed", "identified": bool(g["identified"].all())})
    return pd.DataFrame(rows)


def diagnostics_table(diags) -> pd.DataFrame:
    """One row per record: the Markov test, the observation test and the exit-rule test's numbers."""
    rows = []

    def num(x):
        return math.nan if x is None else float(x)

    for d in diags:
        m, o, e = d.markov or {}, d.observation, d.exit_rule
        ci = [num(x) for x in (m.get("odds_ratio_ci") or [None, None])]
        rows.append({
            "record": d.record,
            "markov_statistic": num(m.get("statistic")), "markov_p": num(m.get("p_value")),
            "markov_p_quasi": num(m.get("p_value_quasi")), "markov_odds_ratio": num(m.get("odds_ratio")),
            "markov_or_lo": ci[0], "markov_or_hi": ci[1],
            "markov_share_after_exit": (m.get("fraction_moved") or {}).get("n_z1", math.nan)
            / max(1, (m.get("fraction_moved") or {}).get("n_z1", 0) + (m.get("fraction_moved") or {}).get("n_z0", 0)),
            "obs_heldout_gap": o.heldout["gap"] if o else math.nan,
            "obs_heldout_direct": o.heldout["direct"] if o else math.nan,
            "obs_diff": o.difference if o else math.nan, "obs_diff_lo": o.difference_ci[0] if o else math.nan,
            "obs_diff_hi": o.difference_ci[1] if o else math.nan, "obs_preferred": o.preferred if o else "",
            "obs_fit_dispersion_gap": o.fit_dispersion.get("gap", math.nan) if o else math.nan,
            "obs_fit_dispersion_direct": o.fit_dispersion.get("direct", math.nan) if o else math.nan,
            "obs_impossible_gap": o.impossible.get("gap", math.nan) if o else math.nan,
            "exit_kappa": e.kappa if e else math.nan, "exit_kappa_lo": e.kappa_ci[0] if e else math.nan,
            "exit_kappa_hi": e.kappa_ci[1] if e else math.nan, "exit_kappa_eleven": e.kappa_eleven if e else math.nan,
            "exit_ratio": e.ratio if e else math.nan, "exit_ratio_lo": e.ratio_ci[0] if e else math.nan,
            "exit_ratio_hi": e.ratio_ci[1] if e else math.nan, "exit_verdict": e.verdict if e else "",
            "exit_slope": e.slope if e else math.nan, "exit_slope_lo": e.slope_ci[0] if e else math.nan,
            "exit_slope_hi": e.slope_ci[1] if e else math.nan, "exit_intercept": e.intercept if e else math.nan,
            "exit_dispersion": e.dispersion if e else math.nan,
            "exit_from_empty": e.exits_from_empty if e else math.nan,
            "gap_capacity_ratio": d.gap_capacity.ratio if d.gap_capacity else math.nan,
            "gap_capacity_lo": d.gap_capacity.ratio_ci[0] if d.gap_capacity else math.nan,
            "gap_capacity_hi": d.gap_capacity.ratio_ci[1] if d.gap_capacity else math.nan,
            "gap_capacity_worst_shell": d.gap_capacity.worst if d.gap_capacity else None,
            "gap_capacity_failing_shells": len(d.gap_capacity.fails) if d.gap_capacity else 0,
            "gap_capacity_text": d.gap_capacity.text() if d.gap_capacity else "",
            "notes": "; ".join(d.notes + ([] if d.markov is None or d.markov.get("available", True)
                                          else [d.markov.get("text", "")])),
        })
    return pd.DataFrame(rows)


def goal_table(cvs) -> pd.DataFrame:
    """Issue 14's goal per record (:meth:`comparison.calibrate.crossval.CrossValidation.goal`)."""
    rows = []
    for cv in cvs:
        g = cv.goal()
        rows.append({**g, "laws": "/".join(g["laws"]), "avalanche": "/".join(g["avalanche"]),
                     "lapse": "/".join(g["lapse"])})
    return pd.DataFrame(rows)


def _why(rec_name: str, summ: pd.DataFrame, diag_row: dict) -> str:
    """Which assumption fails for one record, in words with the numbers."""
    parts = []
    p_m = diag_row.get("markov_p_quasi", math.nan)
    if math.isfinite(diag_row.get("markov_p", math.nan)):
        hi = diag_row["markov_or_hi"]
        share = diag_row.get("markov_share_after_exit", math.nan)
        parts.append(f"Markov: odds ratio {diag_row['markov_odds_ratio']:.3g} [{diag_row['markov_or_lo']:.3g}, "
                     f"{'open' if not math.isfinite(hi) else format(hi, '.3g')}], p = {diag_row['markov_p']:.2g} "
                     f"(quasi {p_m:.2g})"
                     + (" - **fails**" if math.isfinite(p_m) and p_m < 0.05 else
                        (f" - not testable: {share:.1%} of the trials follow an interval with an exit" if share > 0.97
                         else " - not rejected (quasi p >= 0.05)")))
    if math.isfinite(diag_row.get("obs_diff", math.nan)):
        parts.append(f"observation: gap - direct held-out {diag_row['obs_diff']:+.3g} [{diag_row['obs_diff_lo']:+.3g}, "
                     f"{diag_row['obs_diff_hi']:+.3g}] per row (preferred {diag_row['obs_preferred']}; fit dispersion gap "
                     f"{diag_row['obs_fit_dispersion_gap']:.3g}, direct {diag_row['obs_fit_dispersion_direct']:.3g})")
    if math.isfinite(diag_row.get("exit_ratio", math.nan)):
        slope_ok = diag_row["exit_slope_lo"] <= diag_row["exit_kappa_eleven"] <= diag_row["exit_slope_hi"]
        if not (math.isfinite(diag_row["exit_slope_lo"]) and math.isfinite(diag_row["exit_slope_hi"])):
            slope_ok = True  # N0 never varies: the slope is not estimable, only the level is tested
        parts.append(f"exit rule: kappa/kappa_eleven {diag_row['exit_ratio']:.3g} [{diag_row['exit_ratio_lo']:.3g}, "
                     f"{diag_row['exit_ratio_hi']:.3g}] ({diag_row['exit_verdict']}), slope {diag_row['exit_slope']:.3g} "
                     f"[{diag_row['exit_slope_lo']:.3g}, {diag_row['exit_slope_hi']:.3g}] vs {diag_row['exit_kappa_eleven']:.3g}"
                     + (" - the exits scale with N0 as eq. eleven says" if slope_ok else
                        " - **fails**: the exits grow with the exit shell's occupancy N0 "
                        + ("not at all" if diag_row["exit_slope_lo"] <= 0 else "more slowly" if
                           diag_row["exit_slope_hi"] < diag_row["exit_kappa_eleven"] else "faster")
                        + " than eq. eleven says"))
    if diag_row.get("gap_capacity_text"):
        parts.append("eq. min's free fraction, shell by shell: " + diag_row["gap_capacity_text"]
                     + (" - **fails**" if diag_row.get("gap_capacity_failing_shells") else " - holds"))
    return f"*{rec_name}*: " + "; ".join(parts)


# ---------------------------------------------------------------------------------------------
# the section part
# ---------------------------------------------------------------------------------------------

def heldout_part(out: Path, scale, seed: int, files: list[str], progress=None, *,
                 extra_records=()) -> tuple[str, dict]:
    """Run the held-out cross-validation and the diagnostics on every record (module docstring);
    ``scale`` a key of :data:`HELDOUT` or a dict like its values; ``extra_records`` (e.g. the crowd
    of part 4) are added as given."""
    cfg = HELDOUT[scale] if isinstance(scale, str) else dict(scale)
    t0 = time.perf_counter()
    ss = np.random.SeedSequence(seed)
    s_hop, s_cv = (int(s.generate_state(1)[0]) for s in ss.spawn(2))
    recs, notes = [], []
    try:
        hop, hop_info = hopper_crossrecords(cfg, s_hop)
        recs += hop
    except ImportError as exc:  # pragma: no cover - the discrete model is optional at import time
        hop_info = {}
        notes.append(f"hopper not available: {exc}")
    wall_hop = time.perf_counter() - t0
    recs += list(extra_records)
    for name in cfg["rooms"]:
        try:
            recs.append(experiment_crossrecord(name))
        except (ValueError, FileNotFoundError) as exc:
            notes.append(f"{name}: not prepared: {exc}")
    wall_rec = time.perf_counter() - t0
    cvs, diags = [], []
    for i, rec in enumerate(recs):
        if progress is not None:
            progress(i / max(len(recs), 1), f"held-out cross-validation: {rec.name}")
        cvs.append(crossvalidate(rec, members=cfg["members"], seed=s_cv + i, max_folds=cfg.get("max_folds"),
                                 n_select_folds=int(cfg.get("select_folds", 5))))
        diags.append(diagnose(rec, seed=s_cv + i))
    table = pd.concat([c.table for c in cvs], ignore_index=True)
    summ = summary_table(table)
    dtab = diagnostics_table(diags)
    goal = goal_table(cvs)
    table.to_csv(out / "calibration_heldout.csv", index=False)
    summ.to_csv(out / "calibration_heldout_summary.csv", index=False)
    dtab.to_csv(out / "calibration_diagnostics.csv", index=False)
    goal.to_csv(out / "calibration_goal.csv", index=False)
    from figures.calibration import draw_heldout

    draw_heldout(table, out / "calibration_heldout.png", title="held-out mean outflow: shell model vs record")
    files += ["calibration_heldout.csv", "calibration_heldout_summary.csv", "calibration_diagnostics.csv",
              "calibration_goal.csv", "calibration_heldout.png"]
    wall = time.perf_counter() - t0
    sel = [{"record": c.record, **s} for c in cvs for s in c.selection]
    md = _markdown(cfg, recs, summ, dtab, goal, sel, cvs, notes, hop_info, wall)
    summary = {"goal": goal.replace({np.nan: None}).to_dict("records"),
               "diagnostics": [d.to_dict() for d in diags], "selection": sel,
               "notes": notes + [n for c in cvs for n in c.notes],
               "wall_s": {"hopper_runs": wall_hop, "records": wall_rec, "total": wall}}
    return md, summary


def _fmt(x, f=".3g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, f)


def _markdown(cfg, recs, summ, dtab, goal, sel, cvs, notes, hop_info, wall) -> str:
    show = summ.assign(effect=lambda d: d["effect"].map(_fmt), range=lambda d: [
        f"[{_fmt(a)}, {_fmt(b)}]" for a, b in zip(d["effect_min"], d["effect_max"])])
    show = show[show["quantity"].isin(["mean outflow per step", "avalanche mean size", "lapse length (steps)",
                                       "density profile (rho/rho_max)"])]
    selt = pd.DataFrame(sel)
    sel_words = "; ".join(f"{r}: " + ", ".join(f"fold {g['fold']} {g['law']}" + ("" if g["selected"] else
                                                                                  " (none identified: best held-out)")
                                                for g in grp.to_dict("records"))
                          for r, grp in selt.groupby("record", sort=False)) if len(selt) else "-"
    hop_md = "; ".join(f"D = {D:g}: dt = {v['dt_s']:g} (pilot dr/v0 {v['dt_pilot']:.3g}, runs {v['dt_measured']:.3g})"
                       for D, v in hop_info.items())
    why = "\n".join("- " + _why(r["record"], summ, r) for r in dtab.to_dict("records"))
    g = goal
    reached = g[g["identified"] & g["outflow_within_5pct"]]["record"].tolist()
    return (
        "\n**Held-out cross-validation (issue 14).** Fit on some rows, validate on others, never the same: the "
        f"hopper at D = {', '.join(f'{D:g}' for D in cfg['D'])} d ({cfg['seeds']} seeds of {cfg['duration']:g} time "
        f"units per D, {cfg['n']} disks, silo {cfg['width']:g} d; fold = one seed, fitted on the others; {hop_md}); "
        "the crowd and the real rooms (one run each: two contiguous time blocks with equal exits, fit on one, the "
        "shell model drains the other's initial occupancies). The shell model runs with the selected law "
        "(`laws.select_law` on the training rows; when no law has all parameters identified, its best held-out "
        "law, flagged) and with `paper`, gap observation model, particles variant, one shell-model particle = "
        f"rho_max dr^2 real ones; a fed hopper is fed above its exit's capacity at the open-system depth (the "
        f"outflow is the law's prediction, not the inflow fed back). {cfg['members']} shell-model runs per held-out part. Laws per fold: {sel_words}.\n\n"
        "Law x record x quantity (folds pooled: effect = mean over folds, range = the folds' 95 % intervals' "
        "envelope, verdicts per fold; `calibration_heldout.csv` has every fold and also std/mean and the stopped "
        "fraction):\n\n"
        + markdown_table(show[["record", "law", "law_name", "quantity", "discrete", "model", "effect", "range",
                               "effect_kind", "verdicts", "identified"]])
        + "\n**Goal** (issue 14: the selected law has all parameters identified and its shell model gives the held-out "
        f"mean outflow within {OUTFLOW_GOAL:.0%}; avalanche and lapse ratios consistent where the structure allows):\n\n"
        + markdown_table(g[["record", "identified", "laws", "outflow_rel_max", "outflow_within_5pct",
                            "outflow_ci_within_5pct", "avalanche", "lapse"]])
        + "\n![held-out outflow](calibration_heldout.png)\n"
        + f"\nReached on {len(reached)} of {len(g)} records"
        + (f" ({', '.join(reached)})" if reached else "") + ". Avalanche and lapse verdicts are `inconclusive` "
        "where a side has fewer than two uncensored runs (a hopper that never stops for a whole step has no "
        "avalanches on the shell clock; a single real run has few).\n\n"
        "**Which assumption fails** (`calibration_diagnostics.csv`): (a) the Markov test (`laws.markov_test`: does a "
        "shell's moving fraction depend on whether the exit passed anyone in the previous interval, beyond rho and r; "
        "likelihood ratio, odds ratio with its interval; quasi p divides by the over-dispersion); (b) the observation "
        "model (held-out log-likelihood per row of gap minus direct, fitted on the other folds, with its interval, and "
        "the fits' Pearson dispersion); (c) the exit rule eq. eleven (measured exits per step / exit-shell occupancy "
        "N0 against 4 dr/(pi r0), capped at 1, and the slope of exits on N0; for the hopper the level holds by "
        "construction up to the rounding of dt to whole read-outs, since v0 is measured as W/(D rho_0), so the slope "
        "is the test); (d) eq. min's free fraction next to the exit (moves out of shell 1 against the most the gap "
        "model allows with p = 1, n q_inner m: above 1, no law can match and the structure, not the law, fails):\n\n" + why + "\n"
        + ("\nNotes: " + "; ".join(notes + [n for c in cvs for n in c.notes]) + ".\n" if notes or any(c.notes for c in cvs)
           else "")
        + f"\nWall time of this part: {wall:.0f} s.\n")
