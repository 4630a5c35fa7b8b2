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
