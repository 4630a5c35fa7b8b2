"""Calibration pipelines: measure the units, extract transitions, fit p, run the shell model with
the fit and compare (a shipped experiment, the hopper, the crowd).

Each returns a :class:`Calibration`; :meth:`Calibration.to_json` gives ``calibration.json`` with
the stable names documented in ``docs/calibration.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from comparison.calibrate.crossval import Comparison, passage_times, binned_p, compare_outflows, outflow_steps, shell_with_fit
from comparison.calibrate.fit import PARAMS, PFit, fit_p
from comparison.calibrate.measure import (Units, crowd_rho_max, hopper_bulk, hopper_dt_measured,  # noqa: F401
                                          hopper_units, measure_crowd_units, measure_units, sampling)

__all__ = ["hopper_cells_records", "with_prediction", "Calibration", "fit_laws", "LAW_CHOICES", "LawInDataUnits", "law_p_table", "law_caveats", "experiment_record", "crossing_direction", "calibrate_experiment", "calibrate_crowd_record", "calibrate_positions", "calibrate_record",
           "calibrate_hopper", "sensitivity_table", "hopper_units", "hopper_bulk", "hopper_dt_measured", "hopper_record_run",
           "hopper_runs", "hopper_sampling_interval", "hopper_records_at_measured_dt", "hopper_sensitivity",
           "MEASURED_DT_CHECK_EVERY", "DT_MATCH_REL", "crowd_extent", "draining_geometry", "measure_crowd_units", "crowd_rho_max",
           "sampling",
           "SCHEMA_VERSION"]

SCHEMA_VERSION = 1


@dataclass
class Calibration:
    """A calibration: where the data came from, the measured units, the fit, the binned p check,
    the cross-validation and the +-20 % sensitivity of the fit to the units."""

    source: str
    units: Units
    fit: PFit
    binned: pd.DataFrame
    comparison: Comparison
    sensitivity: pd.DataFrame
    shell: dict
    caveats: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    transitions: pd.DataFrame | None = None
    #: the escape laws (issue 14 §2): :class:`comparison.calibrate.laws.LawSelection` and the
    #: :class:`comparison.calibrate.laws.LawFit` used (selected, or asked for with ``law=``)
    selection: Any = None
    law_fit: Any = None
    markov: dict | None = None
    #: issue 23: the record predicted on its own cells and boundary conditions by the law specification
    #: chosen held out (:class:`comparison.calibrate.transfer.RecordPrediction`); ``comparison`` is then its
    #: table and the measured-units law's own comparison stays in ``comparison_classic``
    prediction: Any = None
    comparison_classic: Any = None

    def to_json(self) -> dict[str, Any]:
        """``calibration.json`` content (docs/calibration.md)."""
        comp = self.comparison.table.replace({np.nan: None}).to_dict("records")
        return {
            "schema_version": SCHEMA_VERSION,
            "source": self.source,
            "units": self.units.to_dict(),
            # the fit of the law that ran the shell model (issue 25: it was the paper's whatever the law);
            # the paper's PFit stays under fit_paper
            "fit": self.law_fit.to_dict() if self.law_fit is not None else self.fit.to_dict(),
            "fit_paper": self.fit.to_dict(),
            "parameters": {k: {"value": getattr(self.fit, k), "mle": self.fit.mle[k],
                               "ci": None if self.fit.ci[k] is None else list(self.fit.ci[k]),
                               "ci_bootstrap": None if self.fit.ci_bootstrap[k] is None else list(self.fit.ci_bootstrap[k]),
                               "identified": self.fit.identified[k], "text": self.fit.describe(k)} for k in PARAMS},
            **self._laws_json(),
            "shell_model": self.shell,
            "comparison": comp,
            "record_prediction": None if self.prediction is None else self.prediction.to_dict(),
            "comparison_classic": None if self.comparison_classic is None else
            self.comparison_classic.table.replace({np.nan: None}).to_dict("records"),
            "sensitivity": self.sensitivity.replace({np.nan: None}).to_dict("records"),
            "caveats": list(self.caveats),
            "extra": self.extra,
        }


    def _laws_json(self) -> dict:
        """``law`` (the law whose ``parameters`` are given and that ran the shell model), ``law_selected``
        (select_law's choice: None when no law has all parameters identified), ``law_reason``,
        ``laws`` (name -> heldout_loglik_per_row, heldout_ci, aic, parameters with identified),
        ``markov`` (the Markov test), and ``parameters`` replaced by the used law's."""
        if self.law_fit is None:
            return {"law": "paper"}
        out = {"law": self.law_fit.law, "parameters": self.law_fit.parameters_dict(),
               "law_corner": self.law_fit.corner}
        if self.selection is not None:
            sd = self.selection.to_dict()
            out.update(law_selected=sd["law"], law_reason=sd["reason"], laws=sd["laws"], law_folds=sd["folds"])
        if self.markov is not None:
            out["markov"] = self.markov
        return out


LAW_CHOICES = ("auto", "paper", "logistic", "table")


def fit_laws(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap", law: str = "auto",
             n_bootstrap: int = 0, seed=0, markov: bool = True):
    """Every escape law fitted and compared (:func:`comparison.calibrate.laws.select_law`): returns
    (the paper's PFit, the LawSelection, the LawFit to use, the Markov test dict or None).

    ``law="auto"``: the selected law (the best held-out law with all parameters identified; the
    best held-out law when none is, the selection's reason says so); else the named law.
    ``n_bootstrap`` cluster resamples go to every law's all-rows fit. ``markov``: run
    :func:`comparison.calibrate.laws.markov_test` on the moving fraction itself (logistic law with the gap
    factor as a covariate, ``adjust_gap``), and with the law used when it is parametric
    (``with_used_law``); lag "exit" when the table has exit half-disc rows, else "inner"."""
    from comparison.calibrate.laws import markov_test, select_law

    if law not in LAW_CHOICES:
        raise ValueError(f"law: {law!r}; allowed: one of {', '.join(LAW_CHOICES)}")
    sel = select_law(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed,
                     n_bootstrap=n_bootstrap)
    used = sel.fits[sel.used if law == "auto" else law]
    mk = None
    if markov:
        lag = "exit" if (transitions["shell"] == 0).any() else "inner"
        try:
            # on P itself (logistic + the gap factor as a covariate): a saturated p = 1 cannot hide a lag effect
            adj = "density_inner" in transitions.columns
            mk = markov_test(transitions, dr=dr, rho_max=rho_max, observation="direct", law="logistic", lag=lag,
                             adjust_gap=adj).to_dict()
            if used.law in ("paper", "logistic"):
                mk["with_used_law"] = markov_test(transitions, dr=dr, rho_max=rho_max, observation=observation,
                                                  law=used.law, lag=lag).to_dict()
        except ValueError as e:  # e.g. a single sample interval: nothing lagged
            mk = {"error": str(e)}
    return sel.fits["paper"].detail, sel, used, mk


class LawInDataUnits:
    """A LawFit seen as :func:`comparison.calibrate.crossval.binned_p` expects a fit: ``p(rho, r)`` in
    data units, ``observation``, ``rho_max``, ``dr``."""

    def __init__(self, law_fit, *, dr: float, rho_max: float):
        self.law_fit, self.dr, self.rho_max = law_fit, float(dr), float(rho_max)
        self.observation = law_fit.observation

    def p(self, rho, r):
        return self.law_fit.p(np.minimum(np.asarray(rho, float) / self.rho_max, 1.0), np.asarray(r, float) / self.dr)


def law_caveats(selection, law_fit) -> list[str]:
    """Caveats on the law used: why it was chosen, its unidentified parameters, a corner MLE."""
    out = [f"escape law {law_fit.law!r} ({law_fit.observation} observation): "
           + (selection.reason if selection is not None else "asked for")]
    if selection is not None and selection.law is not None and law_fit.law != selection.law:
        out[-1] = f"escape law {law_fit.law!r} as asked (the selection would take {selection.law!r}: {selection.reason})"
    bad = [k for k, v in law_fit.identified.items() if not v]
    if bad:
        out.append(f"{law_fit.law} parameters not pinned down by these data: " + ", ".join(bad[:8])
                   + (", ..." if len(bad) > 8 else "") + "; the shell model uses their maximum-likelihood values")
    if law_fit.corner:
        out.append(f"{law_fit.law} MLE on the box's corners: {law_fit.corner}")
    if law_fit.law == "paper":
        out += list(law_fit.notes)
    return out


def law_p_table(law_fit, *, r0_over_dr: float, n_shells: int | None, f: float = 1.0):
    """The p_table of ``law_fit`` for the shell model (None for the paper's law, which runs in closed
    form): on the model's shell radii when the depth is known, else on the default log grid."""
    if law_fit is None or law_fit.law == "paper":
        return None
    from continuum.shell_model import shell_geometry

    rr = shell_geometry(r0_over_dr, n_shells, f)["r"].to_numpy() if n_shells else None
    return law_fit.p_table(None, rr)


def sensitivity_table(refit, base: PFit) -> pd.DataFrame:
    """Fitted MLEs when dr, dt or rho_max is changed by -20 % / +20 %.

    ``refit(dr=f1, dt=f2, rho_max=f3) -> PFit`` refits with the units scaled by the factors (dt
    changes the sampling interval, so the transitions are extracted again).
    """
    rows = [{"change": "measured", **{k: base.mle[k] for k in PARAMS}, "log_likelihood": base.log_likelihood}]
    for key in ("dr", "dt", "rho_max"):
        for fac in (0.8, 1.2):
            f = refit(**{key: fac})
            rows.append({"change": f"{key} x{fac:g}", **{k: f.mle[k] for k in PARAMS},
                         "log_likelihood": f.log_likelihood})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------
# a shipped experiment (real trajectories through discrete.extraction)
# ---------------------------------------------------------------------------------------------

def experiment_record(name: str):
    """Trajectories, exit events and exit of a shipped experiment as the tuple the studies take:
    (positions, events, center, inward, r0) of its Record (:func:`comparison.records.record.from_dataset`)."""
    from comparison.records.record import from_dataset

    rec = from_dataset(name)
    g = rec.geometry
    return rec.positions, rec.events, g.center, g.inward, g.r0


def crossing_direction(pos: pd.DataFrame, ev: pd.DataFrame, line) -> tuple[float, float]:
    """:func:`comparison.records.record.passage_direction` (the one rule)."""
    from comparison.records.record import passage_direction

    return passage_direction(pos, ev, line)


def calibrate_experiment(name: str, *, seed: int = 0, members: int = 200, n_bootstrap: int = 200,
                         sensitivity: bool = True, observation: str = "gap", progress=None,
                         law: str = "auto") -> Calibration:
    """Fit p from a shipped experiment's trajectories and compare its exits with the shell model."""
    from comparison.records.record import from_dataset

    # the waiting area bounds the shells and the Voronoi cells (issue 14)
    return calibrate_crowd_record(from_dataset(name), seed=seed, members=members, n_bootstrap=n_bootstrap,
                                  sensitivity=sensitivity, observation=observation, progress=progress, r_near=2.0,
                                  exit_window=1.0, law=law)


def calibrate_crowd_record(record, *, units: Units | None = None, use_domain: bool = True, **kw) -> Calibration:
    """:func:`calibrate_positions` on a draining crowd's :class:`comparison.records.record.Record`: its
    positions, events, source and geometry (centre, direction, r0, walkable area unless
    ``use_domain`` is False); ``kw`` as for :func:`calibrate_positions`."""
    g = record.geometry
    return calibrate_positions(record.source, record.positions, record.events, center=g.center, inward=g.inward,
                               r0=g.r0, units=units, domain=g.domain if use_domain else None, **kw)


def crowd_extent(pos: pd.DataFrame, *, center, inward) -> float:
    """:func:`comparison.records.record.crowd_extent` (the one rule: the 99th percentile of the
    upstream distances from ``center``)."""
    from comparison.records.record import crowd_extent as extent

    return extent(pos, center=center, inward=inward)


def draining_geometry(*, center, inward, r0: float, dr: float, r_extent: float, domain=None,
                      density: str | None = None):
    """The shells of a draining record (:func:`comparison.records.record.shell_geometry`, the one
    rule): thickness ``dr`` out to ``r_extent``, cut by the walkable area ``domain`` on the area
    centres reach; densities per ``density`` (default :data:`comparison.records.record.CROWD_DENSITY`)."""
    from comparison.records.record import CROWD_DENSITY, shell_geometry

    return shell_geometry(center, inward, r0, dr, r_extent=r_extent, domain=domain,
                          density=density or CROWD_DENSITY)


def calibrate_positions(source: str, pos: pd.DataFrame, ev: pd.DataFrame, *, center, inward, r0: float,
                        seed: int = 0, members: int = 200, n_bootstrap: int = 200, sensitivity: bool = True,
                        observation: str = "gap", progress=None, r_near: float = 2.0, exit_window: float = 1.0,
                        units: Units | None = None, domain=None, law: str = "auto", on_checked=None) -> Calibration:
    """Calibrate from positions (t, particle, x, y) and exit events (particle, t) of a draining crowd.

    Units measured (:func:`comparison.calibrate.measure.measure_units`) unless given; positions
    sampled every Delta t (``discrete.extraction``, greedy spacing >= Delta t); shells out to the
    crowd's extent (99th percentile of upstream distances), cut by the walkable area ``domain`` if
    given; the shell model drains the measured initial occupancies without inflow. ``on_checked()``
    is called once the record has passed its checks on its own cells (window, inflow, step), before
    any fit (``egress calibrate --trajectories`` prints its warnings then, so a refused record gets
    one line).
    """
    from discrete.extraction import shell_occupancies, shell_transitions

    progress = progress or (lambda f, m: None)
    r_extent = crowd_extent(pos, center=center, inward=inward)
    if units is None:
        units = measure_crowd_units(pos, center=center, inward=inward, r0=r0, r_extent=r_extent, r_near=r_near,
                                    exit_window=exit_window, domain=domain)
    progress(0.1, f"{source}: units measured")
    # the record on its own cells first: its window, inflow and units are checked before any fit (issue 23)
    from comparison.calibrate.cells import from_positions

    rec = from_positions(source, pos, ev, center=center, inward=inward, r0=r0, domain=domain, units=units,
                         r_extent=r_extent)
    if on_checked is not None:
        on_checked()

    def extract(u: Units):
        geo = draining_geometry(center=center, inward=inward, r0=r0, dr=u.dr, r_extent=r_extent, domain=domain)
        times, dt_eff = sampling(pos, u.dt)
        return geo, times, dt_eff, shell_transitions(pos, geo, events=ev, dt_sample=u.dt)

    geo, times, dt_eff, tr = extract(units)
    fit, selection, law_fit, markov = fit_laws(tr, dr=units.dr, rho_max=units.rho_max, observation=observation,
                                               law=law, n_bootstrap=n_bootstrap, seed=seed)
    progress(0.4, f"{source}: fitted ({law_fit.law})")

    def refit(dr=1.0, dt=1.0, rho_max=1.0):
        u = units.scaled(dr=dr, dt=dt, rho_max=rho_max)
        _, _, _, t2 = extract(u)
        return fit_p(t2, dr=u.dr, rho_max=u.rho_max, observation=observation, profile=False)

    sens = sensitivity_table(refit, fit) if sensitivity else pd.DataFrame()
    progress(0.6, f"{source}: sensitivity done")

    # the same crowd in the shell model: initial occupancies, no inflow, one step = dt_eff
    occ = shell_occupancies(pos[pos["t"] == times[0]], geo)
    t0 = float(times[0])
    x0 = occ.sort_values("shell")["n"].to_numpy(float)
    n_start = int(x0.sum())
    t_last = float(ev["t"].max())
    obs = outflow_steps(ev["t"].to_numpy(), dt=dt_eff, t_start=t0, t_end=t_last + dt_eff)
    steps = int(4 * obs.size + 50)
    runs = shell_with_fit(fit, r0_over_dr=r0 / units.dr, n_shells=geo.n_shells, steps=steps, members=members,
                          seed=seed, f=1.0, q_in=0.0, initial_occupancy=x0,
                          p_table=law_p_table(law_fit, r0_over_dr=r0 / units.dr, n_shells=geo.n_shells))
    model, t_evac = [], []
    for run in runs:
        out = run.outflow
        done = np.flatnonzero(out > 0.5)
        last = int(done[-1]) + 1 if done.size else 0
        model.append(out[:last])
        t_evac.append(last)
    comp = compare_outflows([obs], model, seed=seed)
    t_evac = np.asarray(t_evac, float)
    q = float(np.mean(t_evac <= obs.size))
    comp.table = pd.concat([comp.table, pd.DataFrame([{
        "quantity": "evacuation time (steps)", "discrete": float(obs.size), "model": float(np.median(t_evac)),
        "effect": q, "effect_lo": float(np.quantile(t_evac, 0.025)), "effect_hi": float(np.quantile(t_evac, 0.975)),
        "effect_kind": "model quantile of the observed time; lo/hi = model 95 % range (steps)",
        "verdict": "consistent" if 0.025 <= q <= 0.975 else "differs", "p_value": 2 * min(q, 1 - q),
        "n_discrete": 1, "n_model": len(runs)}])], ignore_index=True)
    progress(0.9, f"{source}: shell model compared")
    caveats = [
        f"one run, {len(ev)} passages, {obs.size} steps of {dt_eff:.3g}: {comp.sizes_discrete.size} "
        "uncensored avalanches; intervals are wide and shape tests have little power (statistics notes §2: "
        ">= 300 avalanches per condition)",
        f"{n_start} of the {pos.loc[pos['t'] == times[0], 'particle'].nunique()} particles in the first sample were "
        f"inside the shells ({ev['particle'].nunique()} passed the exit line in the record); the shell model "
        "drains only those (no inflow)",
        f"shell capacity: the shell model holds area/dr^2 particles per cell, the measured rho_max dr^2 = "
        f"{units.rho_max * units.dr ** 2:.3g}",
        "the fit conditions on the measured units; the sensitivity table shows how they move the estimates",
    ]
    from continuum.shell_model import shell_geometry

    cap0 = int(shell_geometry(r0 / units.dr, 1)["capacity"].iloc[0])
    if cap0 <= 2:
        caveats.append(f"the shell model's exit half-disc (r0/dr = {r0 / units.dr:.3g}) holds {cap0} particle(s): at "
                       "most that many exits per step, and a cell emptied by eq. eleven is refilled only the next "
                       "step, so its avalanches are short by construction (a door narrower than ~2 dr is below "
                       "the model's resolution)")
    caveats += law_caveats(selection, law_fit)
    shell = {"r0_over_dr": r0 / units.dr, "n_shells": geo.n_shells, "f": 1.0, "dt": dt_eff, "q_in": 0.0,
             "members": members, "initial_particles": n_start, "clipped_fraction": runs[0].params["clipped"],
             "variant": "particles", "law": law_fit.law}
    cal = Calibration(source=source, units=units, fit=fit,
                      binned=binned_p(tr, LawInDataUnits(law_fit, dr=units.dr, rho_max=units.rho_max)),
                      selection=selection, law_fit=law_fit, markov=markov,
                      comparison=comp, sensitivity=sens, shell=shell, caveats=caveats,
                      extra={"observed_steps": int(obs.size), "passages": int(len(ev)), "transitions": int(len(tr)),
                             "model_evacuation_steps_median": float(np.median(t_evac))},
                      transitions=tr)
    progress(0.8, f"{source}: the record predicted on its own cells")
    return with_prediction(cal, [rec], members=members, seed=seed)


def with_prediction(cal: Calibration, records, *, members: int, seed: int) -> Calibration:
    """``cal`` with the record predicted on its own cells and boundary conditions (issue 23): the law
    specification chosen held out (:func:`comparison.calibrate.transfer.record_prediction`); its table
    becomes ``comparison`` (the measured-units law's moves to ``comparison_classic``)."""
    from comparison.calibrate.transfer import record_prediction

    rp = record_prediction(records, members=max(2, min(members, 40)), seed=seed)
    cal.prediction = rp
    cal.comparison_classic = cal.comparison
    cal.comparison = Comparison(table=rp.prediction.table, sizes_discrete=rp.prediction.sizes_discrete,
                                sizes_model=rp.prediction.sizes_model)
    cal.caveats = list(cal.caveats) + list(rp.prediction.notes)
    return cal


# ---------------------------------------------------------------------------------------------
# a discrete model's record (hopper, crowd): events + shells + transitions tables
# ---------------------------------------------------------------------------------------------

def calibrate_record(source: str, *, events: pd.DataFrame, shells: pd.DataFrame, transitions: pd.DataFrame,
                     units: Units, r0: float, n_shells: int, f: float, q_in_per_step: float, t_start: float,
                     t_end: float, seed: int = 0, members: int = 20, n_bootstrap: int = 100,
                     observation: str = "gap", steps: int | None = None, burn_in: int | None = None,
                     shell_depth: int | None = None,
                     refit=None, caveats=(), law: str = "auto") -> Calibration:
    """Fit and cross-validate a discrete model's record sampled every ``units.dt``.

    ``events`` (run, particle, t) and ``transitions`` (with a ``run`` column for several runs)
    in the model's units; ``q_in_per_step`` the feeding in particles per dt (the shell model's q_in);
    ``t_start``/``t_end`` the window of the outflow comparison. ``refit(dr=, dt=, rho_max=)`` for the
    sensitivity table (None: skipped). ``shell_depth``/``burn_in`` None: the shell model's
    open-system depth and burn-in (a fed silo, docs/shell_model.md).
    """
    fit, selection, law_fit, markov = fit_laws(transitions, dr=units.dr, rho_max=units.rho_max,
                                               observation=observation, law=law, n_bootstrap=n_bootstrap, seed=seed)
    sens = sensitivity_table(refit, fit) if refit is not None else pd.DataFrame()
    obs = []
    runs_col = events["run"] if "run" in events.columns else pd.Series(0, index=events.index)
    for _, g in events.groupby(runs_col):
        # exits counted where the particles cross the exit line (a hopper's orifice, not its exit depth)
        obs.append(outflow_steps(passage_times(g), dt=units.dt, t_start=t_start, t_end=t_end))
    n_steps = steps or max(x.size for x in obs)
    runs = shell_with_fit(fit, r0_over_dr=r0 / units.dr, n_shells=shell_depth, steps=n_steps, members=members,
                          seed=seed, f=f, q_in=q_in_per_step, burn_in=burn_in,
                          p_table=law_p_table(law_fit, r0_over_dr=r0 / units.dr, n_shells=shell_depth, f=f))
    comp = compare_outflows(obs, [r.outflow for r in runs], seed=seed)
    shell = {"r0_over_dr": r0 / units.dr, "n_shells": runs[0].params["n_shells"], "recorded_shells": n_shells,
             "burn_in": runs[0].params["burn_in"], "f": f, "dt": units.dt, "q_in": q_in_per_step,
             "members": members, "steps": n_steps, "variant": "particles", "law": law_fit.law}
    cav = list(caveats) + law_caveats(selection, law_fit)
    return Calibration(source=source, units=units, fit=fit,
                       binned=binned_p(transitions, LawInDataUnits(law_fit, dr=units.dr, rho_max=units.rho_max)),
                       selection=selection, law_fit=law_fit, markov=markov, comparison=comp,
                       sensitivity=sens, shell=shell, caveats=cav,
                       extra={"transitions": int(len(transitions)), "discrete_steps": int(sum(x.size for x in obs))})


# ---------------------------------------------------------------------------------------------
# the hopper (no positions stored: units from its shells and flow rate)
# ---------------------------------------------------------------------------------------------

def hopper_record_run(kwargs: dict) -> dict:
    """One :func:`discrete.hopper.run` reduced to the record :func:`calibrate_hopper` takes (picklable,
    a worker of :func:`hopper_runs`): ``params, events, shells, transitions, flow_rate, clogs,
    diagnostics, wall_s``."""
    import time

    from discrete import hopper

    t0 = time.perf_counter()
    res = hopper.run(**kwargs)
    return {"params": dict(res.params), "events": res.events, "shells": res.shells, "transitions": res.transitions,
            "flow_rate": float(res.diagnostics["flow_rate"]), "clogs": res.clogs, "diagnostics": dict(res.diagnostics),
            "wall_s": time.perf_counter() - t0}


def hopper_runs(tasks: list[dict], *, workers: int | None = None, progress=None, label: str = "hopper runs") -> list[dict]:
    """:func:`hopper_record_run` for every keyword dict in ``tasks`` (each with its own seed), on
    ``workers`` processes, in task order (the arguments are checked before any run starts)."""
    from comparison.runs.tasks import map_tasks
    from discrete import hopper

    for kw in tasks:
        kw = dict(kw)
        hopper.validate_params(kw.pop("orifice_width"), kw.pop("duration"), kw.pop("seed"), kw.pop("effects", None), kw)
    # fork: the workers run only pymunk/numpy (as the hopper study)
    return map_tasks(hopper_record_run, tasks, workers=workers, progress=progress, label=label, start_method="fork")


def hopper_sampling_interval(dt_target: float, *, dt: float, check_every: int) -> float:
    """The sampling interval the hopper can record closest to ``dt_target``: whole read-outs of
    dt * check_every (``discrete.hopper`` rounds ``dt_s`` the same way), at least one."""
    if not (math.isfinite(dt_target) and dt_target > 0):
        raise ValueError(f"dt_target: {dt_target!r}; allowed: a finite number > 0 (the measured dr/v0)")
    ro = dt * check_every
    return max(1, int(round(dt_target / ro))) * ro


#: read-out interval of the measured-Delta-t runs: 2 steps of 0.01, so +-20 % of Delta t ~ 0.4 is
#: representable to +-0.01 (the default 5 steps would turn +-20 % into +-25 %)
MEASURED_DT_CHECK_EVERY = 2


#: dt_s counts as the measured dr/v0 within this relative difference (a 15-time-unit pilot measures
#: W and rho_0 to a few per cent: 0.41 against 0.425 from the 50-unit run at D = 6)
DT_MATCH_REL = 0.1


def hopper_records_at_measured_dt(run_kwargs: dict, *, pilot_duration: float = 25.0, factors=(0.8, 1.2),
                                  workers: int | None = None, progress=None) -> tuple[dict, dict, dict]:
    """Hopper records whose transitions are sampled at the measured Delta t = dr / v0.

    1. a pilot run (``run_kwargs`` with ``duration = pilot_duration``) gives W and rho_0, hence the
       measured dr / v0 (:func:`hopper_dt_measured`);
    2. the run proper with ``dt_s`` = that value (whole read-outs of ``dt * check_every``,
       ``check_every`` = :data:`MEASURED_DT_CHECK_EVERY` unless given) and, with the same seed, runs
       sampled at ``factor * dt_s`` for the sensitivity table. Sampling does not act on the
       dynamics, so these are the same trajectory with the transitions re-extracted at another
       interval (their exit times are identical, tested).

    Returns (main record, {actual factor: record}, info with ``dt_pilot``, ``dt_s``, ``factors``).
    """
    kw = dict(run_kwargs)
    kw.setdefault("check_every", MEASURED_DT_CHECK_EVERY)
    dt, ce = float(kw.get("dt", 0.01)), int(kw["check_every"])
    transient = float(kw.get("transient", 10.0))
    if not pilot_duration > transient:
        raise ValueError(f"pilot_duration: {pilot_duration!r}; allowed: > transient = {transient:g}")
    pilot = hopper_record_run(dict(kw, duration=float(pilot_duration)))
    p = pilot["params"]
    dt_pilot, _ = hopper_dt_measured(pilot["shells"], flow_rate=pilot["flow_rate"],
                                     orifice_width=float(p["orifice_width"]), dr=float(p["dr"]))
    if not (math.isfinite(dt_pilot) and dt_pilot > 0):
        raise ValueError(f"hopper pilot: no outflow (W = {pilot['flow_rate']:g}); cannot measure dr/v0")
    dt_s = hopper_sampling_interval(dt_pilot, dt=dt, check_every=ce)
    dts = [dt_s] + [hopper_sampling_interval(f * dt_s, dt=dt, check_every=ce) for f in factors]
    recs = hopper_runs([dict(kw, dt_s=d) for d in dts], workers=workers, progress=progress, label="hopper dt runs")
    main = recs[0]
    others = {round(d / dt_s, 3): r for d, r in zip(dts[1:], recs[1:])}
    info = {"dt_pilot": dt_pilot, "dt_s": float(main["params"]["dt_s"]), "factors": sorted(others),
            "pilot_duration": float(pilot_duration), "check_every": ce, "pilot_wall_s": pilot["wall_s"]}
    return main, others, info


def hopper_sensitivity(transitions: pd.DataFrame, units: Units, *, dt_s: float, observation: str = "gap",
                       dt_records: dict | None = None, base: PFit | None = None) -> pd.DataFrame:
    """Fitted MLEs (no profiles) when dr or rho_max is scaled by 0.8 / 1.2 (refits of the same rows;
    dr enters p only, the recorded shells keep their thickness) and, with ``dt_records`` {factor:
    [records]} (the same runs sampled at another interval), dt rows fitted on those re-extracted
    transitions. Columns ``change, beta, gamma, epsilon, log_likelihood, dt`` (the rows' sampling
    interval; log-likelihoods of different dt are of different data)."""
    def refit(tr, *, dr_fac=1.0, rho_fac=1.0):
        return fit_p(tr, dr=units.dr * dr_fac, rho_max=units.rho_max * rho_fac, observation=observation, profile=False)

    base = base or refit(transitions)
    rows = [{"change": "measured", **{k: base.mle[k] for k in PARAMS}, "log_likelihood": base.log_likelihood,
             "dt": dt_s}]
    for key in ("dr", "dt", "rho_max"):
        if key == "dt":
            for fac, recs in sorted((dt_records or {}).items()):
                recs = recs if isinstance(recs, list) else [recs]
                f = refit(_pool(recs, "transitions"))
                d2 = float(recs[0]["params"]["dt_s"])
                rows.append({"change": f"dt x{d2 / dt_s:.3g}", **{k: f.mle[k] for k in PARAMS},
                             "log_likelihood": f.log_likelihood, "dt": d2})
            continue
        for fac in (0.8, 1.2):
            f = refit(transitions, **({"dr_fac": fac} if key == "dr" else {"rho_fac": fac}))
            rows.append({"change": f"{key} x{fac:g}", **{k: f.mle[k] for k in PARAMS},
                         "log_likelihood": f.log_likelihood, "dt": dt_s})
    return pd.DataFrame(rows)


def _pool(records: list[dict], key: str) -> pd.DataFrame:
    return pd.concat([r[key].assign(run=i) for i, r in enumerate(records)], ignore_index=True)


def calibrate_hopper(records: list[dict], *, seed: int = 0, members: int = 10, n_bootstrap: int = 100,
                     observation: str = "gap", steps: int = 4000, dt_records: dict | None = None, law: str = "auto") -> Calibration:
    """Calibrate from hopper runs: ``records`` = [{"params", "events", "shells", "transitions", "flow_rate"}]
    (one per replicate, same scene). The shell model gets r0/dr = D/(2 dr), the same f and number
    of shells, and the inflow Q_in dt = W dt (re-injection keeps the silo at its outflow); its step
    is the records' sampling interval ``dt_s`` (:func:`hopper_records_at_measured_dt` makes it the
    measured dr / v0).

    ``dt_records`` {factor: [records]}: the same runs sampled every factor * dt_s (same seeds);
    the sensitivity table's dt rows are fits of those re-extracted transitions. Without them the
    dt rows are absent (another interval needs new runs)."""
    p = records[0]["params"]
    D, dr, dt_s = float(p["orifice_width"]), float(p["dr"]), float(p["dt_s"])
    shells = _pool(records, "shells")
    tr = _pool(records, "transitions")
    ev = _pool(records, "events")
    W = float(np.mean([r["flow_rate"] for r in records]))
    units, info = hopper_units(shells, flow_rate=W, orifice_width=D, dr=dr, dt_s=dt_s, bulk=hopper_bulk(records))
    readout = float(p.get("dt", 0.01)) * int(p.get("check_every", 5))
    dt_meas = info["dt_measured"]
    matched = bool(math.isfinite(dt_meas) and abs(dt_meas - dt_s) <= max(readout, DT_MATCH_REL * dt_meas))
    if matched:
        dt_note = (f"shell step = sampling interval dt_s = {dt_s:g} = the measured dr/v0 = {dt_meas:.3g} of this "
                   f"record within {DT_MATCH_REL:.0%} (the pilot's measurement error; read-out {readout:g}; v0 = "
                   f"W/(D rho_0), rho_0 = {info['rho_0']:.3g})")
    else:
        dt_note = (f"shell step = sampling interval dt_s = {dt_s:g}, but the measured dr/v0 = {dt_meas:.3g} (v0 = "
                   f"W/(D rho_0), rho_0 = {info['rho_0']:.3g}): record with sampling.dt_s = {dt_meas:.2g} "
                   "(hopper_records_at_measured_dt) for a step equal to the measured one")
    cav = [dt_note, "dr changes enter p only (the recorded shells keep their thickness)"]
    if not dt_records:
        cav.append("dt was not varied (needs the same runs sampled at another interval)")
    from comparison.calibrate.cells import from_hopper

    # the records on their own cells first: window and units checked before any fit (issue 23)
    recs = [from_hopper(r, name=f"hopper:D={D:g} run {i}", group=f"run {i}") for i, r in enumerate(records)]
    cal = calibrate_record(f"hopper:D={D:g}", events=ev, shells=shells, transitions=tr, units=units, r0=D / 2,
                           n_shells=int(p["n_shells"]), f=float(p["f"]), q_in_per_step=W * dt_s,
                           t_start=float(p["transient"]), t_end=float(p["duration"]), seed=seed, members=members,
                           n_bootstrap=n_bootstrap, observation=observation, steps=steps, refit=None, caveats=cav,
                           law=law)

    cal.sensitivity = hopper_sensitivity(tr, units, dt_s=dt_s, observation=observation, dt_records=dt_records,
                                         base=cal.fit)
    cal.transitions = tr
    cal.extra.update(info, flow_rate=W, replicates=len(records), dt_matches_measured=matched, readout=readout)
    return with_prediction(cal, recs, members=members, seed=seed)


def hopper_cells_records(widths, *, seeds: int, duration: float, n: int, width: float, seed: int,
                         pilot: float = 15.0, workers: int | None = None, progress=None, extra: dict | None = None,
                         name: str = "hopper") -> tuple[list, list]:
    """Hopper runs at each orifice width D (``seeds`` runs each, spawned seeds), sampled at the measured
    dt = dr / v_exit of a ``pilot``-time-unit run per D, as :class:`CellsRecord` (group ``D=...``).
    Returns (records, the runs' dicts)."""
    from comparison.calibrate.cells import from_hopper

    base = dict(n_particles=n, width=width, check_every=MEASURED_DT_CHECK_EVERY, **(extra or {}))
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
        try:
            recs.append(from_hopper(r, name=f"{name} D={D:g} seed {k % seeds}", group=f"D={D:g}"))
        except ValueError:
            continue  # no outflow after the transient (a clog that never broke): nothing to calibrate on

    return recs, runs
