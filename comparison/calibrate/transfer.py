"""A law that transfers (issue 23, item 4): fit on some records, predict another one it never saw.

Every record is a :class:`comparison.calibrate.cells.CellsRecord` (its own cells, boundary
conditions and units). A *law specification* is an escape law of
:mod:`comparison.calibrate.units_fit` with the units it fits (``free_units``): e.g. ``("free",
("lam",))`` = p = 1 with the model's free speed fitted, ``("paper", ())`` = the paper's p at the
measured units. Its parameters do not depend on the width: the law's radius enters as r/dr or r/r0,
the units as ratios to the record's measured ones (lam = v0/v_exit, rho_fac = rho_max/rho_max(meas.)),
or lam scaled with the record's width (lam_D = lam / (D / dr), :func:`UnitsFit.lam_for`).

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

from comparison.calibrate.cells import CellsRecord, LawUndefinedError, simulate
from comparison.calibrate.crossval import compare_outflows, verdict_difference
from comparison.calibrate.units_fit import UnitsFit, fit_units

__all__ = ["evacuation_verdict", "evacuation_steps", "EVAC_EXTRA", "clogging_comparison", "CLOGGING_SPECS", "LAW_SPECS", "FREE_LAM_D", "FREE_LAM_D_K", "TRANSFER_GOAL", "STRETCH_GOAL", "Prediction", "predict", "outflow_errors", "pooled_table", "fit_pooled",
           "leave_one_out", "transfer_table", "PREDICTION_COLUMNS", "spec_name"]

#: issue 23's goal: the held-out mean outflow within 10 % (5 % the stretch)
TRANSFER_GOAL = 0.10
STRETCH_GOAL = 0.05

#: p = 1 with the free speed proportional to the width: lam = lam_D D / dr (units_fit.SCALED_UNITS), one
#: parameter shared by every width
FREE_LAM_D = ("free", ("lam_D",))
#: the same with the width's exponent fitted: lam = lam_D (D / dr)^lam_k (and held at 0.5 in LAW_SPECS:
#: lam proportional to Beverloo's exit speed sqrt(D))
FREE_LAM_D_K = ("free", ("lam_D", "lam_k"))

#: the law specifications compared: (law, fitted units[, held units])
LAW_SPECS = (("paper", ()), ("paper", ("lam",)), ("free", ("lam",)), ("free", ("lam", "rho_fac")),
             ("logistic_r0", ("lam",)), ("power_r0", ("lam", "rho_fac")), FREE_LAM_D, FREE_LAM_D_K,
             ("free", ("lam_D",), {"lam_k": 0.5}))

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
    #: avalanche sizes on the record's clock (maximal runs of intervals with a passage), both sides
    sizes_discrete: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    sizes_model: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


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


#: a draining record's model runs continue for this many times the window (at least
#: :data:`EVAC_MIN_EXTRA` intervals) after it, without arrivals, so that a slower model's evacuation
#: time is measured, not cut at the observed one
EVAC_EXTRA = 3.0
EVAC_MIN_EXTRA = 50


def evacuation_steps(content: np.ndarray, *, level: float, after: int = 0) -> float:
    """The first interval (1-based) at or after ``after`` (the last arrival) at whose end ``content`` (the
    cells' total after each interval) is at most ``level`` (the record's content at its window's end);
    inf when it never is (censored at the run's end)."""
    c = np.asarray(content, float)
    idx = np.flatnonzero(c[after:] <= level + 1e-9)
    return float(after + idx[0] + 1) if idx.size else math.inf


def evacuation_verdict(t_obs: float, t_model, *, alpha: float = 0.05) -> tuple[float, str]:
    """Is the observed evacuation time a draw of the model's? Rank test: two-sided p = 2 min(#(model <=
    obs) + 1, #(model >= obs) + 1) / (n + 1) (ties counted on both sides, so conservative; inf = a run
    not done, later than any finite time). ``differs`` when p < alpha, ``consistent`` otherwise, and
    ``inconclusive`` when n runs cannot reach p < alpha (2 / (n + 1) >= alpha: fewer than 40 runs at 5 %)
    or the record has no time."""
    t = np.asarray(t_model, float)
    n = t.size
    if not math.isfinite(t_obs) or n == 0:
        return math.nan, "inconclusive"
    p = min(1.0, 2.0 * min(int((t <= t_obs).sum()) + 1, int((t >= t_obs).sum()) + 1) / (n + 1))
    if 2.0 / (n + 1) >= alpha:
        return p, "inconclusive"
    return p, "differs" if p < alpha else "consistent"


def predict(rec: CellsRecord, fit: UnitsFit, *, members: int = 4, seed: int = 0, n_resamples: int = 499) -> Prediction:
    """Run the shell model with ``fit`` on ``rec``'s cells and boundary conditions and compare over the
    record's window. A record that drains is also compared on its evacuation time: its model runs go on
    after the window without arrivals (:data:`EVAC_EXTRA`), so the time is not censored at the
    observed one."""
    from dataclasses import replace

    lam_raw = fit.lam_for(r0=rec.r0, dr=rec.dr)
    lam = max(1.0, lam_raw)
    cells = rec.cells(float(fit.parameters["rho_fac"]))
    x0, arr, neg = rec.boundary()
    obs = rec.observed()
    steps = int(obs.size)
    extra = int(max(EVAC_MIN_EXTRA, math.ceil(EVAC_EXTRA * steps))) if rec.drains else 0
    arr_run = np.concatenate([arr, np.zeros(extra, np.int64)]) if extra else arr
    full, clipped = simulate(cells, fit.p, lam=lam, steps=steps + extra, members=members, seed=seed,
                             initial_occupancy=x0, arrivals=arr_run)
    runs = [replace(r, outflow=r.outflow[:steps], delivered=r.delivered[:steps],
                    occupancy=None if r.occupancy is None else r.occupancy[:steps]) for r in full] if extra else full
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
        # the record empties its cells: the interval at whose end its cells hold no more than at the
        # window's end (after the last arrival), against the model's, run on past the window
        last_arr = int(np.flatnonzero(arr > 0)[-1] + 1) if arr.sum() > 0 else 0
        level = float(occ[-1].sum()) if occ.size else 0.0
        t_obs = evacuation_steps(occ.sum(axis=1), level=level, after=last_arr) if occ.size else math.nan
        t_mod = np.array([evacuation_steps(np.asarray(r.occupancy, float).sum(axis=1), level=level, after=last_arr)
                          for r in full])
        q = float(np.mean(t_mod <= t_obs)) if math.isfinite(t_obs) else math.nan
        p_ev, verdict_ev = evacuation_verdict(t_obs, t_mod)
        done = np.isfinite(t_mod)
        t = pd.concat([t, pd.DataFrame([{"quantity": "evacuation time (steps)", "discrete": t_obs,
                                         "model": float(np.median(t_mod)) if done.any() else math.inf,
                                         "effect": q, "effect_lo": math.nan, "effect_hi": math.nan,
                                         "effect_kind": "fraction of model runs done by the observed time (model runs "
                                                        f"continued {extra} intervals after the window; "
                                                        f"{int((~done).sum())} of {len(full)} not done by then)",
                                         "verdict": verdict_ev, "p_value": p_ev,
                                         "n_discrete": 1, "n_model": len(runs)}])], ignore_index=True)
    content = pd.DataFrame({"cell": np.arange(rec.n_cells), "capacity": cells.capacity, "discrete": occ.mean(axis=0),
                            "model": np.mean([np.asarray(r.occupancy, float).mean(axis=0) for r in runs], axis=0)})
    notes = list(cells.notes)
    if lam_raw < 1.0:
        notes.append(f"{rec.name}: the fit's lam = {lam_raw:.3g} at D / dr = {2 * rec.r0 / rec.dr:.3g} is below 1 (the "
                     "model's step would exceed the sampling interval): run at lam = 1")
    if clipped:
        notes.append(f"{rec.name}: {clipped} particles of the initial occupancy above the cells' capacities were left out")
    if neg:
        notes.append(f"{rec.name}: {neg} intervals with more leaving than arriving upstream (set to 0 arrivals)")
    backlog = [r.backlog for r in runs]
    if max(backlog) > 0:
        notes.append(f"{rec.name}: arrivals still waiting at the end in the model (the outermost cell full): {backlog}")
    return Prediction(record=rec.name, table=t, content=content, runs=runs, notes=notes,
                      sizes_discrete=comp.sizes_discrete, sizes_model=comp.sizes_model)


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
                try:
                    pr = predict(rec, f, members=members, seed=seed + 7919 * i, n_resamples=n_resamples)
                except LawUndefinedError as exc:  # the fold predicts nothing for this record: say so
                    rows.append({"spec": name, "law": law, "free_units": "+".join(fu), "held_out": g,
                                 "record": rec.name, "quantity": "mean outflow per step", "effect": math.nan,
                                 "effect_kind": str(exc), "verdict": "law undefined at the record's radii",
                                 "identified": not unid, "unidentified": ", ".join(unid),
                                 "parameters": _fmt_params(f)})
                    continue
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


def outflow_errors(table: pd.DataFrame) -> pd.DataFrame:
    """The held-out mean outflow error per (spec, record) that the transfer verdicts use: the rows
    ``mean outflow per step`` of :func:`predict`'s tables, with ``effect`` replaced where the window's
    mean cannot measure it. A record that drains ends its window at its last passage; a model that has
    drained by then (median evacuation time <= the record's) passes the same people in the window,
    so the window's error is 0 however much sooner it drained. There the error is that of the flow N /
    evacuation time, t_record / t_model - 1 at the model's median time (no interval: the record is one
    evacuation), and ``error_kind`` says so; elsewhere ``error_kind`` = "window mean outflow"."""
    q = table[table["quantity"] == "mean outflow per step"].copy()
    q["error_kind"] = "window mean outflow"
    ev = table[table["quantity"] == "evacuation time (steps)"].set_index(["spec", "record"])
    for i, r in q.iterrows():
        key = (r["spec"], r["record"])
        if key not in ev.index:
            continue
        e = ev.loc[key]
        e = e.iloc[0] if isinstance(e, pd.DataFrame) else e
        t_rec, t_mod = float(e["discrete"]), float(e["model"])
        if math.isfinite(t_rec) and t_rec > 0 and math.isfinite(t_mod) and 0 < t_mod <= t_rec:
            q.loc[i, ["effect", "effect_lo", "effect_hi"]] = [t_rec / t_mod - 1.0, math.nan, math.nan]
            q.loc[i, "error_kind"] = (f"drained before the record's last passage: flow N / evacuation time, record "
                                      f"{t_rec:g} against model median {t_mod:g} intervals")
    return q


def transfer_table(table: pd.DataFrame, *, goal: float = TRANSFER_GOAL) -> pd.DataFrame:
    """Per law specification: the held-out mean outflow errors (:func:`outflow_errors`: largest |error|,
    every record within ``goal``, within the stretch 5 %), the parameters identified in every fold, and
    ``transfers`` = both. One row per spec; ``records`` the number of held-out records."""
    out = []
    q = outflow_errors(table)
    for spec, g in q.groupby("spec", sort=False):
        # a record the law predicts nothing for (undefined at its radii) counts as the worst
        e = g["effect"].astype(float)
        a = e.abs().fillna(math.inf)
        ok_all = bool((a <= goal).all())
        ident = bool(g["identified"].all())
        worst = g.loc[a.idxmax()]
        out.append({"spec": spec, "records": int(len(g)), "max_abs_error": float(a.max()),
                    "worst_record": worst["record"], "within_goal": ok_all,
                    "within_stretch": bool((e.abs() <= STRETCH_GOAL).all()),
                    "records_within_goal": int((e.abs() <= goal).sum()), "identified_every_fold": ident,
                    "unidentified": "; ".join(sorted(set(x for x in g["unidentified"] if x))),
                    "transfers": ok_all and ident})
    return pd.DataFrame(out)


# ---------------------------------------------------------------------------------------------
# records and per-record diagnostics
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# avalanches at clogging widths (issue 23, item 5)
# ---------------------------------------------------------------------------------------------

#: laws compared at clogging widths: the paper's (its jam limit eps (gamma - dr/r) can clog the exit for
#: r0 < dr / gamma) with the free speed fitted or held at many substeps, and p = 1 (cannot clog)
CLOGGING_SPECS = (("paper", ("lam",)), ("paper", (), {"lam": 30.0}), ("free", ("lam",)))


def _geom(sizes, seed, n_resamples):
    from comparison.stats import exponential_gof

    s = np.round(np.asarray(sizes, float)).astype(int)
    s = s[s >= 1]
    if s.size < 10:
        return {"n": int(s.size), "mean": float(s.mean()) if s.size else math.nan, "ks_p": math.nan}
    g = exponential_gof(s, n_resamples=n_resamples, seed=seed, s_min=1)
    return {"n": int(g.n), "mean": float(g.mean), "ks_p": float(g.p_value), "ks": float(g.statistic)}


def clogging_comparison(records, *, specs=CLOGGING_SPECS, members: int = 8, seed: int = 0, n_resamples: int = 499,
                        no_kicks: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """The calibrated model at clogging widths against the hopper: each law specification fitted on the
    pooled records (the clogging widths; in-sample: the model calibrated where it is compared), then
    every record predicted on its own cells and boundary conditions (:func:`predict`). Per record and
    specification: avalanche sizes and lapses on the record's clock (means, the model/hopper ratio
    with two_sample's interval, the geometric law's parametric-bootstrap KS p on both sides: the
    paper's "exponentially distributed avalanche sizes"), the stopped fraction. The threshold: for the
    paper's law, complete clogging for r0/dr < 1/gamma, i.e. D < 2 dr / gamma, with gamma's profile
    interval, beside the hopper's: the widest width whose run without the unclogging kicks
    (``no_kicks`` {D: stopped fraction}) stays stopped at least half the time.

    Returns (per-record table, threshold table, {spec: UnitsFit})."""
    rows, thr, fits = [], [], {}
    for spec in specs:
        law, fu = spec[0], tuple(spec[1])
        held = spec[2] if len(spec) > 2 else None
        name = spec_name(law, fu, held)
        try:
            f = fit_pooled(records, law=law, free_units=fu, held=held)
        except ValueError as exc:
            rows.append({"spec": name, "record": "", "note": f"not fitted: {exc}"})
            continue
        fits[name] = f
        for i, rec in enumerate(records):
            pr = predict(rec, f, members=members, seed=seed + 104729 * i, n_resamples=n_resamples)
            t = pr.table.set_index("quantity")
            gd = _geom(pr.sizes_discrete, seed, n_resamples)
            gm = _geom(pr.sizes_model, seed + 1, n_resamples)
            av = t.loc["avalanche mean size"]
            lp = t.loc["lapse length (steps)"]
            st = t.loc["stopped fraction"]
            rows.append({"spec": name, "record": rec.name, "group": rec.group,
                         "avalanche_hopper": av["discrete"], "avalanche_model": av["model"], "avalanche_ratio": av["effect"],
                         "avalanche_ratio_lo": av["effect_lo"], "avalanche_ratio_hi": av["effect_hi"],
                         "avalanche_verdict": av["verdict"], "n_hopper": gd["n"], "n_model": gm["n"],
                         "geometric_p_hopper": gd["ks_p"], "geometric_p_model": gm["ks_p"],
                         "lapse_hopper": lp["discrete"], "lapse_model": lp["model"], "lapse_ratio": lp["effect"],
                         "lapse_ratio_lo": lp["effect_lo"], "lapse_ratio_hi": lp["effect_hi"], "lapse_verdict": lp["verdict"],
                         "stopped_hopper": st["discrete"], "stopped_model": st["model"],
                         "outflow_error": t.loc["mean outflow per step", "effect"],
                         "identified": f.all_identified, "parameters": _fmt_params(f)})
        if law == "paper":
            g = f.parameters["gamma"]
            lo, hi = f.ci.get("gamma", (None, None))
            widest = None
            if no_kicks:
                stopped = [D for D, sf in sorted(no_kicks.items()) if sf >= 0.5]
                widest = max(stopped) if stopped else None
            thr.append({"spec": name, "gamma": g, "gamma_lo": lo, "gamma_hi": hi, "D_c_model": 2.0 / g,
                        "D_c_lo": None if hi is None else 2.0 / hi, "D_c_hi": None if lo is None else 2.0 / lo,
                        "gamma_identified": bool(f.identified.get("gamma")), "D_stopped_hopper_no_kicks": widest})
    return pd.DataFrame(rows), pd.DataFrame(thr), fits


# ---------------------------------------------------------------------------------------------
# one record (egress calibrate): the law specification chosen held out, the record predicted
# ---------------------------------------------------------------------------------------------

#: the specifications ``egress calibrate`` chooses among
COMMAND_SPECS = (("paper", ()), ("paper", ("lam",)), ("free", ("lam",)), ("radial_r0", (), {"lam": 30.0}))


@dataclass
class RecordPrediction:
    """``egress calibrate``'s prediction of its record: ``spec`` the chosen law specification (the best
    held-out log-likelihood per row among those with every parameter identified; None when none is,
    then ``used`` is the best held-out one), ``reason``, ``scores`` per spec (held-out log-likelihood
    per row, identified), ``fit`` the used spec's fit on the whole record, ``prediction``."""

    spec: str | None
    used: str
    reason: str
    scores: pd.DataFrame
    fit: UnitsFit
    prediction: Prediction

    def to_dict(self) -> dict:
        return {"spec": self.spec, "used": self.used, "reason": self.reason,
                "scores": self.scores.replace({np.nan: None}).to_dict("records"), "fit": self.fit.to_dict(),
                "comparison": self.prediction.table.replace({np.nan: None}).to_dict("records"),
                "content": self.prediction.content.to_dict("records"), "notes": list(self.prediction.notes)}


def _halves(rec: CellsRecord) -> list[CellsRecord]:
    """Two contiguous time blocks of a record's window (for held-out scoring within one record)."""
    from dataclasses import replace

    a, b = rec.window
    ts = np.unique(rec.shells["t"].to_numpy(float))
    ts = ts[(ts >= a) & (ts <= b)]
    mid = float(ts[ts.size // 2])
    return [replace(rec, name=rec.name + " (1st half)", window=(a, mid)),
            replace(rec, name=rec.name + " (2nd half)", window=(mid, b))]


def record_prediction(records, *, specs=COMMAND_SPECS, members: int = 10, seed: int = 0,
                      n_resamples: int = 499) -> RecordPrediction:
    """Choose a law specification for ``records`` (one record, or several runs of one scene) by held-out
    log-likelihood (folds: the runs, else the two halves of the record's window), fit it on everything
    with profile intervals, and predict the record on its own cells and boundary conditions
    (:func:`predict`; several runs: the first)."""
    from comparison.calibrate.units_fit import LAWS, _loglik_grad, _unpack, prepare_units

    records = list(records) if isinstance(records, (list, tuple)) else [records]
    folds = records if len(records) >= 2 else _halves(records[0])
    rows = []
    for spec in specs:
        law, fu = spec[0], tuple(spec[1])
        held = spec[2] if len(spec) > 2 else None
        name = spec_name(law, fu, held)
        ll, n = 0.0, 0
        try:
            for i, test in enumerate(folds):
                train = [f for j, f in enumerate(folds) if j != i]
                f = fit_pooled(train, law=law, free_units=fu, profile=False, held=held)
                g = prepare_units(test.table())
                ll += _loglik_grad(_unpack(f.coords, LAWS[law], f.held), LAWS[law], g, g.K, g.N, want_grad=False)[0]
                n += g.rows
            full = fit_pooled(records, law=law, free_units=fu, profile=True, held=held)
        except ValueError as exc:
            rows.append({"spec": name, "heldout_loglik_per_row": math.nan, "identified": False, "note": str(exc)})
            continue
        rows.append({"spec": name, "heldout_loglik_per_row": ll / max(n, 1), "identified": full.all_identified,
                     "unidentified": ", ".join(k for k, v in full.identified.items() if not v), "_fit": full})
    scores = pd.DataFrame(rows)
    ok = scores[scores["identified"] & np.isfinite(scores["heldout_loglik_per_row"])]
    best_all = scores.loc[scores["heldout_loglik_per_row"].idxmax()]
    if len(ok):
        best = ok.loc[ok["heldout_loglik_per_row"].idxmax()]
        chosen = best["spec"]
        reason = (f"{chosen}: the best held-out log-likelihood per row ({best['heldout_loglik_per_row']:.4g}) among the "
                  f"specifications with every parameter identified ({', '.join(ok['spec'])})")
        if best_all["spec"] != chosen:
            reason += f"; {best_all['spec']} is better held out but not identified ({best_all['unidentified']})"
    else:
        best, chosen = best_all, None
        reason = ("no law specification has every parameter identified ("
                  + "; ".join(f"{r['spec']}: {r.get('unidentified') or r.get('note', '')}" for r in rows)
                  + f"); the best held-out one, {best_all['spec']}, ran the shell model")
    fit = best["_fit"]
    pred = predict(records[0], fit, members=members, seed=seed, n_resamples=n_resamples)
    return RecordPrediction(spec=chosen, used=str(best["spec"]), reason=reason, scores=scores.drop(columns="_fit", errors="ignore"),
                            fit=fit, prediction=pred)
