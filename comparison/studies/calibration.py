"""Study: the shell model calibrated on the records it predicts (issue 23; issues 10, 14 before it).

Orchestration only: the records, fits, simulations and tests are in :mod:`comparison.calibrate`
(``cells``, ``units_fit``, ``transfer``, ``crossval``, ``laws``), the figures in
:mod:`figures.calibration`. Parts (quick scale: 1-4; full scale adds 5-6):

1. Hopper records at several orifice widths D (a pilot per D measures dr / v_exit, the runs are
   sampled at it): the diagnostics per record (:func:`comparison.calibrate.transfer.diagnose_record`):
   exits counted at the orifice line and at the exit depth against eq. ``eleven``, eq. ``min``'s free
   fraction shell by shell, the measured-units law at its bound (the observation model rejected), the
   free speed fitted with p = 1 and its exponent in the width (lam ~ (D / dr)^k, least squares).
2. Leave-one-width-out: each law specification (:data:`comparison.calibrate.transfer.LAW_SPECS`) fitted
   on the other widths, the shell model on the held-out width's own cells and boundary conditions.
3. Leave-one-room-out on the real rooms (two Wuppertal 2018 runs, AO_300; full scale: and a
   social-force crowd).
4. The transfer table: which law specification transfers (every held-out record within 10 %, every
   parameter identified).
5. (full) Avalanches and lapses at clogging widths, the calibrated model against the hopper.
6. (full) The earlier parts (issues 10/14): the shipped experiment's classic fit, the hopper regimes,
   the crowd's queue front, accuracy against cost (:mod:`comparison.calibrate.part_hopper`,
   :mod:`comparison.calibrate.part_crowd`).
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.calibrate.part_common import SCALES, widths_vs_time  # noqa: F401  (re-exported)
from comparison.pipeline.progress import Progress
from comparison.pipeline.report import ReportSection, markdown_table

__all__ = ["reproduce", "SCALES", "TRANSFER", "REAL_ROOMS", "QUICK_SPECS", "widths_vs_time", "at_scale"]

#: the three real rooms fitted and predicted (comparison/records/datasets.py)
REAL_ROOMS = ("wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0", "ao_300")

#: law specifications of the quick scale: the paper's law at the measured units (today's calibration),
#: p = 1 with the free speed fitted (width-independent, and proportional to the width: lam = lam_D D / dr),
#: and a radius-only law in r/r0 in the continuous-time limit
QUICK_SPECS = (("paper", ()), ("free", ("lam",)), ("free", ("lam_D",)), ("radial_r0", (), {"lam": 30.0}))

#: record sets per scale: hopper widths ``D`` (d), ``seeds`` runs per D of ``duration`` time units after a
#: ``pilot``, silo of ``n`` disks and ``width`` d; ``members`` shell-model runs per held-out record;
#: ``specs`` the law specifications; ``crowd`` adds the social-force room; ``clogging`` part 5's widths
TRANSFER = {
    "quick": dict(D=(3.0, 4.0, 6.0, 8.0), seeds=2, duration=45.0, pilot=15.0, n=600, width=30.0, members=4,
                  specs=QUICK_SPECS, rooms=REAL_ROOMS, crowd=False, clogging=None, old_parts=False),
    "full": dict(D=(2.0, 3.0, 4.0, 6.0, 8.0), seeds=3, duration=150.0, pilot=25.0, n=1200, width=40.0, members=10,
                 specs=None, rooms=REAL_ROOMS, crowd=True, clogging=(1.5, 2.0, 2.5, 3.0), old_parts=True),
}


def _pct(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:+.1f} %"


def _diagnostics_md(diag: pd.DataFrame) -> str:
    cols = {"record": "record", "exit_slope": "slope at the line", "depth_slope": "slope at the depth",
            "exit_kappa_eleven": "eq. eleven", "gap_shell1": "shell 1 / bound", "gap_worst": "largest / bound",
            "gap_worst_shell": "at shell", "gap_failing_shells": "shells > 1", "table_ratio": "table law: data / bound",
            "free_lam": "lam (p = 1)"}
    d = diag[[c for c in cols if c in diag.columns]].rename(columns=cols)
    return markdown_table(d)


def _transfer_md(tt: pd.DataFrame) -> str:
    t = tt.copy()
    t["max_abs_error"] = [f"{100 * x:.1f} %" if np.isfinite(x) else "undefined at a record's radii"
                          for x in t["max_abs_error"]]
    return markdown_table(t[["spec", "records", "records_within_goal", "max_abs_error", "worst_record",
                             "identified_every_fold", "unidentified", "transfers"]])


def _key(x: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", str(x).lower()).strip("_")


def headline_spec(tt: pd.DataFrame) -> str:
    """The specification the per-record claims speak about: among those identified in every fold, the
    most held-out records within the goal, then the smallest largest error; every specification when
    none is identified."""
    ok = tt[tt["identified_every_fold"]]
    pool = ok if len(ok) else tt
    return str(pool.sort_values(["records_within_goal", "max_abs_error"], ascending=[False, True]).iloc[0]["spec"])


#: the quick scale's claims are a preview: the rooms' held-out verdicts there (4 model runs per record) do not all
#: hold at the full scale (10), `python3 -m comparison.pipeline.claims scales`
QUICK_PREVIEW = " (quick scale: fewer, shorter records and model runs, a preview; the full scale's claims decide)"

def _claims(tab: pd.DataFrame, tt: pd.DataFrame, group: str, scale: str, seed: int):
    """The section's headline (issue 23's goal): per law specification the largest held-out error and how
    many records are within 10 %, and per held-out record the headline specification's
    (:func:`headline_spec`) mean-outflow error with its interval, identified or not."""
    from comparison.calibrate.transfer import TRANSFER_GOAL
    from comparison.pipeline.claims import Claim

    cmd = f"egress reproduce --only calibration --scale {scale}"
    out = []
    pre = QUICK_PREVIEW if scale == "quick" else ""
    for r in tt.to_dict("records"):
        unid = f"; not identified in every fold: {r['unidentified']}" if not r["identified_every_fold"] else ""
        out.append(Claim(id=f"calibration.transfer_{group}.{_key(r['spec'])}",
                         text=f"{group}, '{r['spec']}' transferred (leave one out): the largest |held-out mean outflow "
                              f"error| over {r['records']} records is {{value}} (worst: {r['worst_record']}); "
                              f"{r['records_within_goal']} of {r['records']} within {100 * TRANSFER_GOAL:g} %{unid}{pre}",
                         value=100 * float(r["max_abs_error"]) if np.isfinite(r["max_abs_error"]) else None,
                         reason=None if np.isfinite(r["max_abs_error"]) else
                         f"the law is undefined at the radii of a held-out record ({r['worst_record']})",
                         unit="%", interval=None, method="leave-one-out (comparison.calibrate.transfer)", seeds=[seed],
                         verdict="transfers" if r["transfers"] else "does not transfer", command=cmd, scale=scale))
    from comparison.calibrate.transfer import outflow_errors

    spec = headline_spec(tt)
    q = outflow_errors(tab[tab["spec"] == spec])
    for r in q.to_dict("records"):
        if not np.isfinite(float(r["effect"])):  # the fold predicts nothing for this record
            out.append(Claim(id=f"calibration.heldout_{group}.{_key(r['record'])}",
                             text=f"{r['record']} held out, '{spec}': mean outflow (model - record) / record {{value}}{pre}",
                             value=None, reason=str(r["effect_kind"]), unit="%", seeds=[seed],
                             verdict=str(r["verdict"]), command=cmd, scale=scale))
            continue
        e, lo, hi = (100 * float(r[k]) for k in ("effect", "effect_lo", "effect_hi"))
        ident = bool(r["identified"])
        within = abs(e) <= 100 * TRANSFER_GOAL
        verdict = ("within 10 %" if within else "outside 10 %") + (", identified" if ident else
                                                                  f", not identified ({r['unidentified']})")
        who = f"{r['record']} held out ({'its width ' + r['held_out'] if group == 'hopper' else 'the room'} not in the fit)"
        if r["error_kind"] != "window mean outflow":  # the window's mean is censored: the drained flow instead
            out.append(Claim(id=f"calibration.heldout_{group}.{_key(r['record'])}",
                             text=f"{who}, '{spec}': the model {r['error_kind']}; flow (model - record) / record {{value}}{pre}",
                             value=e, unit="%", interval=None,
                             method="evacuation times (transfer.outflow_errors): the record's, the model runs' median",
                             seeds=[seed], verdict=verdict, command=cmd, scale=scale))
            continue
        out.append(Claim(id=f"calibration.heldout_{group}.{_key(r['record'])}",
                         text=f"{who}, '{spec}': mean outflow "
                              f"(model - record) / record {{value}} {{interval}} (record {r['discrete']:.3g}, model "
                              f"{r['model']:.3g} per interval){pre}",
                         value=e, unit="%", interval=(lo, hi),
                         method="block bootstrap of the record, whole model runs (crossval.compare_outflows)",
                         seeds=[seed], verdict=verdict, command=cmd, scale=scale))
    return out


def _rooms(names, crowd_records=()):
    from comparison.calibrate.cells import from_positions_record
    from comparison.records.record import from_dataset

    recs, notes = [], []
    for name in names:
        try:
            recs.append(from_positions_record(from_dataset(name), name=name, group=name))
        except ValueError as exc:
            notes.append(f"{name}: not used: {exc}")
    for rec in crowd_records:
        try:
            recs.append(from_positions_record(rec, name="crowd (social force)", group="crowd"))
        except ValueError as exc:
            notes.append(f"crowd: not used: {exc}")
    return recs, notes


#: part 5's silo: the clogging scan's small silo (comparison.calibrate.part_hopper.SCAN_KEYS)
CLOG_SILO = dict(n=257, width=15.0, duration=300.0, seeds=3, extra=dict(t_clog=2.0, n_shells=12))


def clogging_claims(table: pd.DataFrame, thr: pd.DataFrame, scale: str, seed: int) -> list:
    """Part 5's claims (issue 23, item 5): per law specification the clogging threshold D_c = 2 dr / gamma
    with its profile interval against the widest width the hopper without kicks leaves stopped, and the
    avalanche-size and lapse comparisons of the calibrated model with the hopper, record by record
    (``table``: :func:`comparison.calibrate.transfer.clogging_comparison`, one row per spec and record)."""
    from comparison.pipeline.claims import Claim

    cmd = f"egress reproduce --only calibration --scale {scale}"
    out = []
    for r in thr.to_dict("records"):
        lo, hi, hop = float(r["D_c_lo"]), float(r["D_c_hi"]), float(r["D_stopped_hopper_no_kicks"])
        if not r["gamma_identified"]:
            verdict = "not identified"
        else:
            verdict = "agrees with the hopper" if lo <= hop <= hi else "differs from the hopper"
        out.append(Claim(id="calibration.clogging_threshold_" + _key(r["spec"]),
                         text=f"clogging threshold D_c = 2 dr / gamma of '{r['spec']}' fitted at clogging widths "
                              "{value} {interval} (the hopper without kicks stays stopped at least half the time "
                              f"up to D = {hop:g} d)", value=float(r["D_c_model"]), unit="d", interval=(lo, hi),
                         method="profile likelihood of gamma (units_fit)", seeds=[seed], verdict=verdict,
                         command=cmd, scale=scale))
    for spec, g in table.groupby("spec", sort=False):
        n = len(g)
        for what, col in (("avalanche sizes", "avalanche_verdict"), ("lapses", "lapse_verdict")):
            counts = g[col].value_counts().to_dict()
            differ = int(counts.get("differs", 0))
            parts = ", ".join(f"{counts[k]} {k}" for k in ("consistent", "differs", "inconclusive") if k in counts)
            out.append(Claim(id=f"calibration.clogging_{'avalanches' if what[0] == 'a' else 'lapses'}_{_key(spec)}",
                             text=f"'{spec}' calibrated at clogging widths: mean {what}, model against hopper record by "
                                  f"record (ratio with its bootstrap interval): {{value}} of {n} records differ ({parts})",
                             value=differ, interval=None,
                             method="two-sample ratio of means, bootstrap (comparison.calibrate.transfer.clogging_comparison)",
                             seeds=[seed], verdict="differs" if differ > n / 2 else
                             ("reproduced" if differ == 0 and counts.get("consistent", 0) > n / 2 else "mixed"),
                             command=cmd, scale=scale))
        pm = pd.to_numeric(g["geometric_p_model"], errors="coerce")
        ph = pd.to_numeric(g["geometric_p_hopper"], errors="coerce")
        rej_m, n_m, rej_h, n_h = int((pm < 0.05).sum()), int(pm.notna().sum()), int((ph < 0.05).sum()), int(ph.notna().sum())
        out.append(Claim(id=f"calibration.clogging_geometric_{_key(spec)}",
                         text=f"'{spec}' at clogging widths: the paper's exponential (geometric) avalanche sizes "
                              f"rejected (parametric-bootstrap KS p < 0.05) for the model on {{value}} of {n_m} records' cells, "
                              f"and in {rej_h} of {n_h} hopper records with enough avalanches",
                         value=rej_m, interval=None, method="parametric-bootstrap KS of the geometric law",
                         seeds=[seed], verdict="exponential not rejected" if rej_m == 0 else
                         ("exponential rejected" if rej_m > n_m / 2 else "exponential rejected in some"),
                         command=cmd, scale=scale))
    return out


def _clogging_part(out: Path, cfg: dict, seed: int, files: list, claims: list, scale: str) -> tuple[str, dict]:
    from comparison.calibrate import transfer as tf
    from comparison.calibrate.part_hopper import NO_KICK_EFFECTS
    from comparison.calibrate.pipeline import hopper_cells_records

    c = CLOG_SILO
    recs, runs = hopper_cells_records(cfg["clogging"], seeds=c["seeds"], duration=c["duration"], n=c["n"],
                                         width=c["width"], seed=seed, extra=c["extra"], name="clogging hopper")
    _, nk = hopper_cells_records(cfg["clogging"], seeds=1, duration=c["duration"], n=c["n"], width=c["width"],
                                    seed=seed + 1, extra=dict(c["extra"], effects=NO_KICK_EFFECTS),
                                    name="hopper without kicks")
    no_kicks = {float(r["params"]["orifice_width"]): float(r["diagnostics"]["stopped_fraction"]) for r in nk}
    table, thr, fits = tf.clogging_comparison(recs, members=cfg["members"], seed=seed, n_resamples=299,
                                              no_kicks=no_kicks)
    table.to_csv(out / "calibration_clogging.csv", index=False)
    thr.to_csv(out / "calibration_clogging_threshold.csv", index=False)
    files += ["calibration_clogging.csv", "calibration_clogging_threshold.csv"]
    cols = ["spec", "record", "avalanche_hopper", "avalanche_model", "avalanche_ratio", "avalanche_verdict",
            "geometric_p_hopper", "geometric_p_model", "lapse_ratio", "lapse_verdict", "stopped_hopper", "stopped_model",
            "outflow_error", "identified"]
    claims += clogging_claims(table, thr, scale, seed)
    md = ("**5. Avalanches at clogging widths** (the clogging scan's silo, " + ", ".join(f"{d:g}" for d in cfg["clogging"])
          + f" d, {c['seeds']} runs of {c['duration']:g} time units with the unclogging kicks; each law fitted on all "
          "of them, the model run on each record's cells and boundary conditions). Avalanche = a maximal run of "
          "sampling intervals with a passage; geometric p = the parametric-bootstrap KS test of the geometric law "
          "(the paper's exponential avalanche sizes) on each side:\n\n" + markdown_table(table[[x for x in cols if x in table]])
          + "\nClogging threshold (the paper's law: complete clogging for r0/dr < 1/gamma), against the widest width "
          "the hopper without kicks leaves stopped at least half the time (stopped fractions "
          + ", ".join(f"D = {d:g}: {v:.2f}" for d, v in sorted(no_kicks.items())) + "):\n\n" + markdown_table(thr) + "\n")
    return md, {"table": table.to_dict("records"), "threshold": thr.to_dict("records"), "no_kicks": no_kicks}


def reproduce(out_dir: Path, *, scale: str, seed: int, progress: Progress) -> ReportSection:
    """Report section (module docstring)."""
    from comparison.calibrate import transfer as tf
    from comparison.calibrate.pipeline import hopper_cells_records
    from figures.calibration import draw_gap_profile, draw_transfer

    cfg = TRANSFER[scale]
    specs = cfg["specs"] or tf.LAW_SPECS + (("radial_r0", (), {"lam": 30.0}),)
    out = Path(out_dir)
    files, md, summary, claims = [], [], {}, []
    s_hop, s_rooms, s_clog, s_old = (int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(4))
    t0 = time.perf_counter()

    # 1. hopper records and their diagnostics ------------------------------------------------------
    progress(0.0, "calibration: hopper records")
    hop, runs = hopper_cells_records(cfg["D"], seeds=cfg["seeds"], duration=cfg["duration"], n=cfg["n"],
                                        width=cfg["width"], seed=s_hop, pilot=cfg["pilot"],
                                        progress=progress.sub(0.0, 0.35) if hasattr(progress, "sub") else None)
    progress(0.35, "calibration: diagnostics")
    diags = [tf.diagnose_record(r, events=run["events"], seed=seed, n_resamples=299) for r, run in zip(hop, runs)]
    per_shell = pd.concat([d.pop("_per_shell") for d in diags], ignore_index=True)
    diag = pd.DataFrame(diags)
    diag.to_csv(out / "calibration_diagnostics.csv", index=False)
    per_shell.to_csv(out / "calibration_gap_per_shell.csv", index=False)
    draw_gap_profile(per_shell[per_shell["record"].str.endswith("seed 0")], out / "calibration_gap_per_shell.png",
                     title="hopper: moves out of each shell / what eq. min passes at p = 1 (measured units)")
    files += ["calibration_diagnostics.csv", "calibration_gap_per_shell.csv", "calibration_gap_per_shell.png"]
    n_ok = int(diag["exit_slope_consistent"].sum())
    n_depth = int(diag.get("depth_slope_consistent", pd.Series(dtype=bool)).sum())
    rej = int(diag["table_rejected"].sum())
    # lam = v0 / v_exit fitted per record against the width: the exponent k of lam ~ (D / dr)^k (least squares
    # on logs; 1 = lam proportional to D, 0.5 = Beverloo's exit speed sqrt(D))
    w_d = np.array([2.0 * r.r0 / r.dr for r in hop])
    ok_lam = np.isfinite(diag["free_lam"].to_numpy(float)) if "free_lam" in diag else np.zeros(len(hop), bool)
    k_lam = (float(np.polyfit(np.log(w_d[ok_lam]), np.log(diag["free_lam"].to_numpy(float)[ok_lam]), 1)[0])
             if ok_lam.sum() >= 2 and np.unique(w_d[ok_lam]).size >= 2 else float("nan"))
    summary["diagnostics"] = {"records": len(diag), "exit_line_consistent": n_ok, "exit_depth_consistent": n_depth,
                              "table_rejected": rej, "gap_worst_median": float(diag["gap_worst"].median()),
                              "free_lam": diag[["record", "free_lam", "free_lam_lo", "free_lam_hi"]].to_dict("records"),
                              "free_lam_width_exponent": k_lam}
    md.append(
        "**1. Diagnostics** (hopper, D = " + ", ".join(f"{d:g}" for d in cfg["D"]) + f" d, {cfg['seeds']} runs each, "
        f"{cfg['n']} disks, sampled at the measured dr / v_exit). Exits per interval against the exit half-disc's "
        f"occupancy: the slope's 95 % interval contains eq. eleven's 4 dr / (pi r0) in {n_ok} of {len(diag)} records "
        f"when exits are counted at the orifice line, in {n_depth} when counted at the exit depth 1.5 d below it "
        "(where the hopper removes them, about one sampling interval later). Eq. min's free fraction: the moves out "
        f"of each shell over the most p = 1 allows (median of the records' largest: {diag['gap_worst'].median():.3g}, "
        "figure below); the table law at the measured units sits at p = 1 with its observation model rejected in "
        f"{rej} of {len(diag)} records. With p = 1 and the model's free speed fitted, lam = v0 / v_exit per record is "
        f"in the last column; it grows with the width as (D / dr)^k with k = {k_lam:.2f} (least squares on the logs "
        "over the records; 1: lam proportional to D, the specification `free + lam_D` below; 0.5: Beverloo's exit "
        "speed).\n\n" + _diagnostics_md(diag)
        + "\n![moves over the bound per shell](calibration_gap_per_shell.png)\n")

    # 2. leave one width out ---------------------------------------------------------------------
    progress(0.45, "calibration: leave one width out")
    hop_use = [r for r in hop if r.group != "D=2"] if scale == "quick" else hop
    tab_h, fits_h = tf.leave_one_out(hop_use, specs=specs, members=cfg["members"], seed=seed, n_resamples=299)
    tt_h = tf.transfer_table(tab_h)
    tab_h.to_csv(out / "calibration_transfer_hopper.csv", index=False)
    tt_h.to_csv(out / "calibration_transfer_hopper_summary.csv", index=False)
    draw_transfer(tf.outflow_errors(tab_h), out / "calibration_transfer_hopper.png",
                  title="hopper, leave one width out: held-out mean outflow error per record and law")
    files += ["calibration_transfer_hopper.csv", "calibration_transfer_hopper_summary.csv",
              "calibration_transfer_hopper.png"]
    claims += _claims(tab_h, tt_h, "hopper", scale, seed)
    params_h = pd.DataFrame([{"spec": k[0], "held out": k[1], "parameters": tf._fmt_params(f)} for k, f in fits_h.items()])
    md.append("**2. Leave one width out** (each law specification fitted on the other widths' pooled transitions, "
              "the shell model run on the held-out width's own cells, initial occupancies, arrivals through its "
              "outermost cell and eq. eleven at the measured exit speed):\n\n" + _transfer_md(tt_h)
              + "\nFitted parameters per held-out width (95 % profile intervals):\n\n" + markdown_table(params_h)
              + "\n![held-out outflow](calibration_transfer_hopper.png)\n")
    summary["transfer_hopper"] = tt_h.to_dict("records")

    # 3. leave one room out ------------------------------------------------------------------------
    progress(0.75, "calibration: leave one room out")
    crowd = []
    if cfg["crowd"]:
        from comparison.calibrate.part_crowd import crowd_part

        crowd_md, crowd_sum, _ = crowd_part(out, SCALES[scale], s_rooms, files, scale=scale, records=crowd)
    rooms, notes = _rooms(cfg["rooms"], crowd)
    tab_r, fits_r = tf.leave_one_out(rooms, specs=specs, members=cfg["members"] * 2, seed=seed + 1, n_resamples=299)
    tt_r = tf.transfer_table(tab_r)
    tab_r.to_csv(out / "calibration_transfer_rooms.csv", index=False)
    tt_r.to_csv(out / "calibration_transfer_rooms_summary.csv", index=False)
    draw_transfer(tf.outflow_errors(tab_r), out / "calibration_transfer_rooms.png",
                  title="rooms, leave one room out: held-out mean outflow error per room and law")
    files += ["calibration_transfer_rooms.csv", "calibration_transfer_rooms_summary.csv", "calibration_transfer_rooms.png"]
    claims += _claims(tab_r, tt_r, "rooms", scale, seed)
    params_r = pd.DataFrame([{"spec": k[0], "held out": k[1], "parameters": tf._fmt_params(f)} for k, f in fits_r.items()])
    md.append("**3. Leave one room out** (" + ", ".join(r.name for r in rooms) + "; units measured per room: body "
              "size dr, free speed past the exit line, rho_max from interior Voronoi cells, dt = dr / v_exit):\n\n"
              + _transfer_md(tt_r) + "\n" + markdown_table(params_r)
              + ("\nNotes: " + "; ".join(notes) + ".\n" if notes else "")
              + "\n![held-out outflow](calibration_transfer_rooms.png)\n")
    summary["transfer_rooms"] = tt_r.to_dict("records")

    # 4. which law transfers -----------------------------------------------------------------------
    both = pd.concat([tt_h.assign(records_of="hopper"), tt_r.assign(records_of="rooms")], ignore_index=True)
    both.to_csv(out / "calibration_transfer.csv", index=False)
    files.append("calibration_transfer.csv")
    ok = both[both["transfers"]]
    md.append("**4. Which law transfers.** " + (
        "; ".join(f"{r['spec']} on the {r['records_of']} (largest held-out error {100 * r['max_abs_error']:.1f} %)"
                  for r in ok.to_dict("records")) + "." if len(ok) else
        "None: no law specification has every held-out record within 10 % with every parameter identified.")
        + " Records and reasons where a specification fails are in the tables above.\n")
    summary["transfers"] = ok[["records_of", "spec", "max_abs_error"]].to_dict("records")

    # 5. avalanches at clogging widths (full scale) ------------------------------------------------------
    if cfg["clogging"]:
        progress(0.8, "calibration: avalanches at clogging widths")
        clog_md, clog_sum = _clogging_part(out, cfg, s_clog, files, claims, scale)
        md.append(clog_md)
        summary["clogging"] = clog_sum

    # 6. full scale only ---------------------------------------------------------------------------
    if cfg["old_parts"]:
        progress(0.85, "calibration: earlier parts")
        from comparison.calibrate.part_hopper import hopper_part

        hop_md, hop_sum, _ = hopper_part(out, SCALES[scale], s_old, files, progress)
        md.append(hop_md)
        summary["hopper_regimes"] = hop_sum
        if cfg["crowd"]:
            md.append(crowd_md)
            summary["crowd"] = crowd_sum
    summary["wall_s"] = time.perf_counter() - t0
    progress(1.0, "calibration done")
    return ReportSection(title="Calibration: a shell model that predicts the records it was calibrated on",
                         markdown="\n".join(md), key="calibration", summary=summary, files=files,
                         claims=[at_scale(c) for c in claims])


def at_scale(c):
    """A full-scale claim under its own id (``calibration.full_*``, :func:`comparison.pipeline.claims.full_scale_id`):
    it stands beside the quick one in docs/claims.json (the full scale has other records: D = 2, three seeds,
    150 time units)."""
    from comparison.pipeline.claims import full_scale_id

    return full_scale_id(c)
