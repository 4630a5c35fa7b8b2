"""A law that transfers (issue 23, item 4): fit on some records, predict another one it never saw.

Every record is a :class:`comparison.calibrate.cells.CellsRecord` (its own cells, boundary
conditions and units). A *law specification* is an escape law of
:mod:`comparison.calibrate.units_fit` with the units it fits (``free_units``): e.g. ``("free",
("lam",))`` = p = 1 with the model's free speed fitted, ``("paper", ())`` = the paper's p at the
measured units. Its parameters do not depend on the width: the law's radius enters as r/dr or r/r0,
the units as ratios to the record's measured ones (lam = v0/v_exit, rho_fac = rho_max/rho_max(meas.)).

:func:`leave_one_out` holds out each ``group`` (a hopper width, a room) in turn, fits the law on the
other groups' pooled transitions (with profile intervals), and runs the shell model on every record of
the held-out group with its own cells and boundary conditions (:func:`predict`): the measured initial
occupancies, the measured arrivals through the outermost cell, exits at eq. ``eleven``'s physical rate,
over the record's window. Compared: mean outflow (per interval and per time unit; relative difference
with a block-bootstrap interval), std/mean, stopped fraction, avalanche and lapse ratios
(:func:`comparison.calibrate.crossval.compare_outflows`), the mean content of the cells (relative
difference) and, for a record that drains, the evacuation time.

:func:`transfer_table` says which law transfers: every held-out record within
:data:`TRANSFER_GOAL` (10 %) on the mean outflow, with every parameter identified in every fold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from comparison.calibrate.cells import CellsRecord, simulate
from comparison.calibrate.crossval import compare_outflows, verdict_difference
from comparison.calibrate.units_fit import UnitsFit, fit_units

__all__ = ["LAW_SPECS", "TRANSFER_GOAL", "STRETCH_GOAL", "Prediction", "predict", "pooled_table", "fit_pooled",
           "leave_one_out", "transfer_table", "PREDICTION_COLUMNS", "spec_name"]

#: issue 23's goal: the held-out mean outflow within 10 % (5 % the stretch)
TRANSFER_GOAL = 0.10
STRETCH_GOAL = 0.05

#: the law specifications compared: (law, fitted units)
LAW_SPECS = (("paper", ()), ("paper", ("lam",)), ("free", ("lam",)), ("free", ("lam", "rho_fac")),
             ("logistic_r0", ("lam",)), ("power_r0", ("lam", "rho_fac")))

#: columns of :func:`leave_one_out`'s table
PREDICTION_COLUMNS = ("spec", "law", "free_units", "held_out", "record", "quantity", "discrete", "model", "effect",
                      "effect_lo", "effect_hi", "effect_kind", "verdict", "identified", "unidentified", "parameters")


def spec_name(law: str, free_units, held: dict | None = None) -> str:
    """``free + lam``, ``paper (measured units)``, ``logistic_r0 (lam = 50)``."""
    fu = tuple(free_units)
    h = {k: v for k, v in (held or {}).items() if v != 1.0}
    txt = f"{law} + {' + '.join(fu)}" if fu else f"{law} (measured units)" if not h else law
    if h:
        txt += " (" + ", ".join(f"{k} = {v:g}" for k, v in h.items()) + ")"
    return txt


def pooled_table(records) -> pd.DataFrame:
    """The records' window transitions with their units columns, pooled."""
    return pd.concat([r.table() for r in records], ignore_index=True)


def fit_pooled(records, *, law: str, free_units=(), profile=True, held: dict | None = None) -> UnitsFit:
    """:func:`comparison.calibrate.units_fit.fit_units` on the pooled records."""
    return fit_units(pooled_table(records), law=law, free_units=free_units, profile=profile, held=held)


@dataclass
class Prediction:
    """One record predicted by a fitted law: ``table`` rows (quantity, discrete, model, effect,
    interval, kind, verdict), ``content`` (per cell: data and model mean occupancy over the window),
    the simulated ``runs``."""

    record: str
    table: pd.DataFrame
    content: pd.DataFrame
    runs: list = field(default_factory=list, repr=False)
    notes: list = field(default_factory=list)


def _content_difference(obs_occ: np.ndarray, runs, *, seed, n_blocks: int = 10, n_resamples: int = 499):
    """Relative difference of the cells' mean total content, model - data, with a bootstrap over time
    blocks of the record and whole model runs."""
    d_tot = obs_occ.sum(axis=1)
    m_tot = [np.asarray(r.occupancy, float).sum(axis=1) for r in runs]
    blocks = [b for b in np.array_split(d_tot, max(1, min(n_blocks, d_tot.size))) if b.size]
    rng = np.random.default_rng(seed)
    d_hat, m_hat = d_tot.mean(), float(np.mean([m.mean() for m in m_tot]))
    boots = []
    for _ in range(n_resamples):
        db = np.concatenate([blocks[i] for i in rng.integers(0, len(blocks), len(blocks))]).mean()
        mb = float(np.mean([m_tot[i].mean() for i in rng.integers(0, len(m_tot), len(m_tot))]))
        boots.append((mb - db) / db if db > 0 else math.nan)
    lo, hi = np.nanquantile(boots, [0.025, 0.975])
    return (m_hat - d_hat) / d_hat if d_hat > 0 else math.nan, float(lo), float(hi), d_hat, m_hat


def predict(rec: CellsRecord, fit: UnitsFit, *, members: int = 4, seed: int = 0, n_resamples: int = 499) -> Prediction:
    """Run the shell model with ``fit`` on ``rec``'s cells and boundary conditions and compare."""
    lam = float(fit.parameters["lam"])
    cells = rec.cells(float(fit.parameters["rho_fac"]))
    x0, arr, neg = rec.boundary()
    obs = rec.observed()
    runs, clipped = simulate(cells, fit.p, lam=lam, steps=obs.size, members=members, seed=seed, initial_occupancy=x0,
                             arrivals=arr)
    comp = compare_outflows([obs], [r.outflow.astype(float) for r in runs], seed=seed, n_resamples=n_resamples)
    t = comp.table.copy()
    # the same mean outflow per time unit (the relative difference does not change with the unit)
    row = t[t["quantity"] == "mean outflow per step"].iloc[0].to_dict()
    row.update(quantity=f"mean outflow per {rec.time_unit}", discrete=row["discrete"] / rec.dt,
               model=row["model"] / rec.dt)
    t = pd.concat([t, pd.DataFrame([row])], ignore_index=True)
    sh = rec.shells[(rec.shells["t"] >= rec.window[0] - 1e-9) & (rec.shells["t"] <= rec.window[1] + 1e-9)]
    occ = (sh[sh["shell"] < rec.n_cells].pivot_table(index="t", columns="shell", values="n", aggfunc="sum")
           .reindex(columns=range(rec.n_cells), fill_value=0).fillna(0).to_numpy(float))[1:]
    d, lo, hi, dd, mm = _content_difference(occ, runs, seed=seed, n_resamples=n_resamples)
    t = pd.concat([t, pd.DataFrame([{"quantity": "cells' content", "discrete": dd, "model": mm, "effect": d,
                                     "effect_lo": lo, "effect_hi": hi,
                                     "effect_kind": "relative difference (model - discrete)/discrete",
                                     "verdict": verdict_difference(lo, hi), "p_value": math.nan,
                                     "n_discrete": int(occ.shape[0]), "n_model": len(runs)}])], ignore_index=True)
    if rec.drains:
        # the record empties its cells: the time of its last passage against the model's
        t_obs = float(np.flatnonzero(obs > 0)[-1] + 1) if obs.sum() > 0 else math.nan
        t_mod = np.array([float(np.flatnonzero(r.outflow > 0)[-1] + 1) if r.outflow.sum() > 0 else math.nan
                          for r in runs])
        q = float(np.nanmean(t_mod <= t_obs)) if np.isfinite(t_mod).any() else math.nan
        t = pd.concat([t, pd.DataFrame([{"quantity": "evacuation time (steps)", "discrete": t_obs,
                                         "model": float(np.nanmedian(t_mod)), "effect": q, "effect_lo": math.nan,
                                         "effect_hi": math.nan,
                                         "effect_kind": "fraction of model runs done by the observed time",
                                         "verdict": ("consistent" if 0.025 <= q <= 0.975 else "differs")
                                         if math.isfinite(q) else "inconclusive", "p_value": math.nan,
                                         "n_discrete": 1, "n_model": len(runs)}])], ignore_index=True)
    content = pd.DataFrame({"cell": np.arange(rec.n_cells), "capacity": cells.capacity, "discrete": occ.mean(axis=0),
                            "model": np.mean([np.asarray(r.occupancy, float).mean(axis=0) for r in runs], axis=0)})
    notes = list(cells.notes)
    if clipped:
        notes.append(f"{rec.name}: {clipped} particles of the initial occupancy above the cells' capacities were left out")
    if neg:
        notes.append(f"{rec.name}: {neg} intervals with more leaving than arriving upstream (set to 0 arrivals)")
    backlog = [r.backlog for r in runs]
    if max(backlog) > 0:
        notes.append(f"{rec.name}: arrivals still waiting at the end in the model (the outermost cell full): {backlog}")
    return Prediction(record=rec.name, table=t, content=content, runs=runs, notes=notes)


def _fmt_params(f: UnitsFit) -> str:
    return "; ".join(f"{k} = {f.describe(k)}" for k in f.parameters if k in f.ci or k in f.free_units)


def leave_one_out(records, *, specs=LAW_SPECS, members: int = 4, seed: int = 0, profile=True, n_resamples: int = 499,
                  progress=None) -> tuple[pd.DataFrame, dict]:
    """Hold out each group of ``records`` in turn (module docstring). Returns (the table,
    :data:`PREDICTION_COLUMNS`; {(spec, held-out group): UnitsFit})."""
    progress = progress or (lambda f, m: None)
    groups = list(dict.fromkeys(r.group for r in records))
    if len(groups) < 2:
        raise ValueError(f"records: {len(groups)} group(s); leave-one-out needs at least 2")
    rows, fits = [], {}
    n, k = len(specs) * len(groups), 0
    for spec in specs:
        law, fu = spec[0], tuple(spec[1])
        held = spec[2] if len(spec) > 2 else None
        name = spec_name(law, fu, held)
        for g in groups:
            train = [r for r in records if r.group != g]
            try:
                f = fit_pooled(train, law=law, free_units=fu, profile=profile, held=held)
            except ValueError as exc:
                rows.append({"spec": name, "law": law, "free_units": "+".join(fu), "held_out": g, "record": "",
                             "quantity": "fit", "verdict": "not fitted", "effect_kind": str(exc)})
                continue
            fits[(name, g)] = f
            unid = [p for p, ok in f.identified.items() if not ok]
            for i, rec in enumerate(r for r in records if r.group == g):
                pr = predict(rec, f, members=members, seed=seed + 7919 * i, n_resamples=n_resamples)
                for r in pr.table.to_dict("records"):
                    rows.append({"spec": name, "law": law, "free_units": "+".join(fu), "held_out": g,
                                 "record": rec.name, **{c: r[c] for c in ("quantity", "discrete", "model", "effect",
                                                                       "effect_lo", "effect_hi", "effect_kind",
                                                                       "verdict")},
                                 "identified": not unid, "unidentified": ", ".join(unid),
                                 "parameters": _fmt_params(f)})
            k += 1
            progress(k / n, f"leave-one-out: {name}, {g} held out")
    return pd.DataFrame(rows, columns=list(PREDICTION_COLUMNS)), fits


def transfer_table(table: pd.DataFrame, *, goal: float = TRANSFER_GOAL) -> pd.DataFrame:
    """Per law specification: the held-out mean outflow errors (largest |error|, every record within
    ``goal``, within the stretch 5 %), the parameters identified in every fold, and ``transfers`` =
    both. One row per spec; ``records`` the number of held-out records."""
    out = []
    q = table[table["quantity"] == "mean outflow per step"]
    for spec, g in q.groupby("spec", sort=False):
        e = g["effect"].astype(float)
        ok_all = bool((e.abs() <= goal).all())
        ident = bool(g["identified"].all())
        worst = g.loc[e.abs().idxmax()]
        out.append({"spec": spec, "records": int(len(g)), "max_abs_error": float(e.abs().max()),
                    "worst_record": worst["record"], "within_goal": ok_all,
                    "within_stretch": bool((e.abs() <= STRETCH_GOAL).all()),
                    "records_within_goal": int((e.abs() <= goal).sum()), "identified_every_fold": ident,
                    "unidentified": "; ".join(sorted(set(x for x in g["unidentified"] if x))),
                    "transfers": ok_all and ident})
    return pd.DataFrame(out)


# ---------------------------------------------------------------------------------------------
# records and per-record diagnostics
# ---------------------------------------------------------------------------------------------

def hopper_cells_records(widths, *, seeds: int, duration: float, n: int, width: float, seed: int,
                         pilot: float = 15.0, workers: int | None = None, progress=None) -> tuple[list, list]:
    """Hopper runs at each orifice width D (``seeds`` runs each, spawned seeds), sampled at the measured
    dt = dr / v_exit of a ``pilot``-time-unit run per D, as :class:`CellsRecord` (group ``D=...``).
    Returns (records, the runs' dicts)."""
    from comparison.calibrate.cells import from_hopper
    from comparison.calibrate.pipeline import (MEASURED_DT_CHECK_EVERY, hopper_dt_measured, hopper_runs,
                                               hopper_sampling_interval)

    base = dict(n_particles=n, width=width, check_every=MEASURED_DT_CHECK_EVERY)
    ss = np.random.SeedSequence(seed)
    per = seeds + 1
    st = [int(s.generate_state(1)[0]) for s in ss.spawn(len(widths) * per)]
    pil = hopper_runs([dict(base, orifice_width=float(D), duration=pilot, seed=st[i * per]) for i, D in enumerate(widths)],
                      workers=workers, progress=progress, label="hopper pilots (dr / v_exit)")
    tasks = []
    for i, (D, p) in enumerate(zip(widths, pil)):
        dt_p, _ = hopper_dt_measured(p["shells"], flow_rate=p["flow_rate"], orifice_width=float(D),
                                     dr=float(p["params"]["dr"]))
        if not (math.isfinite(dt_p) and dt_p > 0):
            dt_p = 1.0  # the pilot clogged for good: sampled every time unit (its record says why)
        dt_s = hopper_sampling_interval(dt_p, dt=float(p["params"]["dt"]), check_every=MEASURED_DT_CHECK_EVERY)
        tasks += [dict(base, orifice_width=float(D), duration=duration, dt_s=dt_s, seed=st[i * per + 1 + j])
                  for j in range(seeds)]
    runs = hopper_runs(tasks, workers=workers, progress=progress, label="hopper runs")
    recs = []
    for k, r in enumerate(runs):
        D = float(r["params"]["orifice_width"])
        recs.append(from_hopper(r, name=f"hopper D={D:g} seed {k % seeds}", group=f"D={D:g}"))
    return recs, runs


def diagnose_record(rec: CellsRecord, *, events=None, seed: int = 0, n_resamples: int = 499) -> dict:
    """The diagnostics of one record (issue 23, item 1), as a flat dict:

    - eq. ``eleven`` with exits counted at the exit line (``exit_*``) and, given the hopper's ``events``,
      at its exit depth as well (``depth_*``): slope of exits per interval on the exit cell's occupancy
      against eq. eleven's 4 dr / (pi r0);
    - eq. ``min``'s free fraction shell by shell (``gap_*``: shell 1's ratio, the largest and where,
      how many shells exceed 1);
    - the measured-units law fits: the table law's bound (``table_*``: saturated share, ratio to the
      bound, rejected) and the status sentence;
    - the units fitted per record (``free_lam``: p = 1 with the free speed fitted)."""
    from comparison.calibrate.crossval import exit_rule_from_samples, gap_capacity_test
    from comparison.calibrate.laws import fit_law
    from comparison.calibrate.report import calibration_status

    out = {"record": rec.name, "group": rec.group, "dt": rec.dt, "rho_max": rec.rho_max, "v_exit": rec.v_exit,
           "n_cells": rec.n_cells}
    sh = rec.shells[(rec.shells["t"] >= rec.window[0] - 1e-9) & (rec.shells["t"] <= rec.window[1] + 1e-9)]

    def samples(times):
        occ = sh[sh["shell"] == 0].sort_values("t")
        t = occ["t"].to_numpy(float)
        e = np.sort(np.asarray(times, float))
        ex = np.searchsorted(e, t + rec.dt * (1 - 1e-9)) - np.searchsorted(e, t)
        return pd.DataFrame({"n0": occ["n"].to_numpy(float), "exits": ex.astype(float)})

    for tag, times in (("exit", rec.passages), ("depth", None if events is None else events["t"].to_numpy(float))):
        if times is None:
            continue
        try:
            er = exit_rule_from_samples(samples(times), r0_over_dr=rec.r0 / rec.dr, seed=seed, n_resamples=n_resamples)
        except ValueError as exc:
            out[f"{tag}_note"] = str(exc)
            continue
        out.update({f"{tag}_kappa_eleven": er.kappa_eleven, f"{tag}_kappa": er.kappa, f"{tag}_slope": er.slope,
                    f"{tag}_slope_lo": er.slope_ci[0], f"{tag}_slope_hi": er.slope_ci[1],
                    f"{tag}_slope_consistent": bool(er.slope_ci[0] <= er.kappa_eleven <= er.slope_ci[1])})
    tr = rec.table()
    gc = gap_capacity_test(tr, rho_max=rec.rho_max, seed=seed, n_resamples=n_resamples)
    ps = gc.per_shell.set_index("shell")
    first = int(ps.index.min())
    out.update(gap_shell1=float(ps.loc[first, "ratio"]), gap_shell1_lo=float(ps.loc[first, "lo"]),
               gap_shell1_hi=float(ps.loc[first, "hi"]), gap_worst_shell=gc.worst,
               gap_worst=float(ps.loc[gc.worst, "ratio"]), gap_failing_shells=len(gc.fails), gap_shells=len(ps),
               gap_text=gc.text())
    out["_per_shell"] = gc.per_shell.assign(record=rec.name)
    try:
        tab = fit_law("table", tr, dr=rec.dr, rho_max=rec.rho_max, observation="gap")
        b = tab.bound
        out.update(table_saturated=b.get("saturated_share"), table_ratio=b.get("ratio_to_bound"),
                   table_ratio_lo=(b.get("ratio_ci") or [math.nan])[0], table_ratio_hi=(b.get("ratio_ci") or [0, math.nan])[1],
                   table_rejected=bool(b.get("rejected")), table_status=calibration_status(tab)[1])
    except ValueError as exc:
        out["table_status"] = f"not fitted: {exc}"
    try:
        f = fit_units(tr, law="free", free_units=("lam",))
        lo, hi = f.ci["lam"]
        out.update(free_lam=f.parameters["lam"], free_lam_lo=lo, free_lam_hi=hi, free_lam_identified=f.identified["lam"])
    except ValueError as exc:
        out["free_lam_note"] = str(exc)
    return out
