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

from comparison.calibrate.crossval import Comparison, binned_p, compare_outflows, outflow_steps, shell_with_fit
from comparison.calibrate.fit import PARAMS, PFit, fit_p
from comparison.calibrate.measure import Units, measure_units

__all__ = ["Calibration", "experiment_record", "calibrate_experiment", "calibrate_positions", "calibrate_record",
           "calibrate_hopper", "sensitivity_table",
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

    def to_json(self) -> dict[str, Any]:
        """``calibration.json`` content (docs/calibration.md)."""
        comp = self.comparison.table.replace({np.nan: None}).to_dict("records")
        return {
            "schema_version": SCHEMA_VERSION,
            "source": self.source,
            "units": self.units.to_dict(),
            "fit": self.fit.to_dict(),
            "parameters": {k: {"value": getattr(self.fit, k), "mle": self.fit.mle[k],
                               "ci": None if self.fit.ci[k] is None else list(self.fit.ci[k]),
                               "ci_bootstrap": None if self.fit.ci_bootstrap[k] is None else list(self.fit.ci_bootstrap[k]),
                               "identified": self.fit.identified[k], "text": self.fit.describe(k)} for k in PARAMS},
            "shell_model": self.shell,
            "comparison": comp,
            "sensitivity": self.sensitivity.replace({np.nan: None}).to_dict("records"),
            "caveats": list(self.caveats),
            "extra": self.extra,
        }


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

def _experiment_geometry(name: str):
    from comparison.experiments import DATASETS

    ds = DATASETS[name]
    (x1, y1), (x2, y2) = ds.line
    center = (0.5 * (x1 + x2), 0.5 * (y1 + y2))
    return ds, center


def experiment_record(name: str):
    """Trajectories, exit events, flow direction of a shipped experiment: (positions, events, center,
    inward, r0). The flow direction is the mean displacement of the people who cross the line."""
    from comparison.experiments import crossing_times, data_path, load_trajectories

    ds, center = _experiment_geometry(name)
    pos = load_trajectories(data_path(name))
    ev = crossing_times(pos, ds.line)
    (x1, y1), (x2, y2) = ds.line
    nx, ny = -(y2 - y1), x2 - x1
    norm = math.hypot(nx, ny)
    nx, ny = nx / norm, ny / norm
    g = pos[pos["particle"].isin(ev["particle"])].groupby("particle")
    disp = (g[["x", "y"]].last() - g[["x", "y"]].first()).mean()
    s = 1.0 if disp["x"] * nx + disp["y"] * ny > 0 else -1.0
    return pos, ev, center, (s * nx, s * ny), ds.width_m / 2


def calibrate_experiment(name: str, *, seed: int = 0, members: int = 200, n_bootstrap: int = 200,
                         sensitivity: bool = True, observation: str = "gap", progress=None) -> Calibration:
    """Fit p from a shipped experiment's trajectories and compare its exits with the shell model."""
    pos, ev, center, inward, r0 = experiment_record(name)
    return calibrate_positions(f"experiment:{name}", pos, ev, center=center, inward=inward, r0=r0, seed=seed,
                               members=members, n_bootstrap=n_bootstrap, sensitivity=sensitivity,
                               observation=observation, progress=progress, r_near=2.0, exit_window=1.0)


def calibrate_positions(source: str, pos: pd.DataFrame, ev: pd.DataFrame, *, center, inward, r0: float,
                        seed: int = 0, members: int = 200, n_bootstrap: int = 200, sensitivity: bool = True,
                        observation: str = "gap", progress=None, r_near: float = 2.0, exit_window: float = 1.0,
                        units: Units | None = None) -> Calibration:
    """Calibrate from positions (t, particle, x, y) and exit events (particle, t) of a draining crowd.

    Units measured (:func:`comparison.calibrate.measure.measure_units`) unless given; positions
    sampled every Delta t (``discrete.extraction``, greedy spacing >= Delta t); shells out to the
    crowd's extent (99th percentile of upstream distances); the shell model drains the measured
    initial occupancies without inflow.
    """
    from discrete.extraction import ShellGeometry, sample_times, shell_occupancies, shell_transitions

    progress = progress or (lambda f, m: None)
    dx = pos["x"].to_numpy() - center[0]
    dy = pos["y"].to_numpy() - center[1]
    up = dx * inward[0] + dy * inward[1] <= 0
    r_extent = float(np.quantile(np.hypot(dx, dy)[up], 0.99))
    if units is None:
        # Delta r first, then rho_max on shells of that thickness (the shells the fit uses)
        from comparison.calibrate.measure import body_size

        dr, _ = body_size(pos, center=center, inward=inward, r_near=r_near)
        probe = ShellGeometry(center=center, inward=inward, r0=r0, dr=dr,
                              n_shells=max(1, int(math.ceil((r_extent - r0) / dr))))
        units = measure_units(pos, shell_occupancies(pos, probe), center=center, inward=inward, r_near=r_near,
                              exit_window=exit_window)
    progress(0.1, f"{source}: units measured")

    def extract(u: Units):
        n_sh = max(1, int(math.ceil((r_extent - r0) / u.dr)))
        geo = ShellGeometry(center=center, inward=inward, r0=r0, dr=u.dr, n_shells=n_sh)
        times = sample_times(pos["t"].to_numpy(), u.dt)
        dt_eff = float(np.median(np.diff(times))) if times.size > 1 else u.dt
        return geo, times, dt_eff, shell_transitions(pos, geo, events=ev, dt_sample=u.dt)

    geo, times, dt_eff, tr = extract(units)
    fit = fit_p(tr, dr=units.dr, rho_max=units.rho_max, observation=observation, n_bootstrap=n_bootstrap,
                seed=seed)
    progress(0.4, f"{source}: fitted")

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
                          seed=seed, f=1.0, q_in=0.0, initial_occupancy=x0)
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
        f"{n_start} of {ev['particle'].nunique()} particles were inside the shells at the first sample; the shell "
        "model drains only those (no inflow)",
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
    caveats += list(fit.notes)
    if not all(fit.identified.values()):
        caveats.append("parameters not pinned down by these data: "
                       + ", ".join(k for k in PARAMS if not fit.identified[k])
                       + "; the shell model uses their maximum-likelihood values (possibly at a bound)")
    shell = {"r0_over_dr": r0 / units.dr, "n_shells": geo.n_shells, "f": 1.0, "dt": dt_eff, "q_in": 0.0,
             "members": members, "initial_particles": n_start, "clipped_fraction": runs[0].params["clipped"],
             "variant": "particles"}
    return Calibration(source=source, units=units, fit=fit, binned=binned_p(tr, fit),
                       comparison=comp, sensitivity=sens, shell=shell, caveats=caveats,
                       extra={"observed_steps": int(obs.size), "passages": int(len(ev)), "transitions": int(len(tr)),
                              "model_evacuation_steps_median": float(np.median(t_evac))},
                       transitions=tr)


# ---------------------------------------------------------------------------------------------
# a discrete model's record (hopper, crowd): events + shells + transitions tables
# ---------------------------------------------------------------------------------------------

def calibrate_record(source: str, *, events: pd.DataFrame, shells: pd.DataFrame, transitions: pd.DataFrame,
                     units: Units, r0: float, n_shells: int, f: float, q_in_per_step: float, t_start: float,
                     t_end: float, seed: int = 0, members: int = 20, n_bootstrap: int = 100,
                     observation: str = "gap", steps: int | None = None, burn_in: int | None = None,
                     shell_depth: int | None = None,
                     refit=None, caveats=()) -> Calibration:
    """Fit and cross-validate a discrete model's record sampled every ``units.dt``.

    ``events`` (run, particle, t) and ``transitions`` (with a ``run`` column for several runs)
    in the model's units; ``q_in_per_step`` the feeding in particles per dt (the shell model's q_in);
    ``t_start``/``t_end`` the window of the outflow comparison. ``refit(dr=, dt=, rho_max=)`` for the
    sensitivity table (None: skipped). ``shell_depth``/``burn_in`` None: the shell model's
    open-system depth and burn-in (a fed silo, docs/shell_model.md).
    """
    fit = fit_p(transitions, dr=units.dr, rho_max=units.rho_max, observation=observation,
                n_bootstrap=n_bootstrap, seed=seed)
    sens = sensitivity_table(refit, fit) if refit is not None else pd.DataFrame()
    obs = []
    runs_col = events["run"] if "run" in events.columns else pd.Series(0, index=events.index)
    for _, g in events.groupby(runs_col):
        obs.append(outflow_steps(g["t"].to_numpy(), dt=units.dt, t_start=t_start, t_end=t_end))
    n_steps = steps or max(x.size for x in obs)
    runs = shell_with_fit(fit, r0_over_dr=r0 / units.dr, n_shells=shell_depth, steps=n_steps, members=members,
                          seed=seed, f=f, q_in=q_in_per_step, burn_in=burn_in)
    comp = compare_outflows(obs, [r.outflow for r in runs], seed=seed)
    shell = {"r0_over_dr": r0 / units.dr, "n_shells": runs[0].params["n_shells"], "recorded_shells": n_shells,
             "burn_in": runs[0].params["burn_in"], "f": f, "dt": units.dt, "q_in": q_in_per_step,
             "members": members, "steps": n_steps, "variant": "particles"}
    cav = list(caveats) + list(fit.notes)
    if not all(fit.identified.values()):
        cav.append("parameters not pinned down: " + ", ".join(k for k in PARAMS if not fit.identified[k]))
    return Calibration(source=source, units=units, fit=fit, binned=binned_p(transitions, fit), comparison=comp,
                       sensitivity=sens, shell=shell, caveats=cav,
                       extra={"transitions": int(len(transitions)), "discrete_steps": int(sum(x.size for x in obs))})


# ---------------------------------------------------------------------------------------------
# the hopper (no positions stored: units from its shells and flow rate)
# ---------------------------------------------------------------------------------------------

def hopper_units(shells: pd.DataFrame, *, flow_rate: float, orifice_width: float, dr: float, dt_s: float) -> tuple[Units, dict]:
    """Units of a hopper record: dr = the shells' thickness (the disks' mean diameter, d = 1 by
    construction), rho_max = the pile's packing density (:func:`rho_max_static_pile`), the free
    exit speed from eq. ``eleven``'s outflow Q = 2 r0 rho_0 v0, v0 = W / (D rho_0) with rho_0 the
    time-mean density of the exit half-disc, and Delta t = the sampling interval ``dt_s`` of the
    transitions (the shell model's step must be the interval the moves were counted over); the
    measured dr / v0 is returned in the dict to compare with it."""
    from comparison.calibrate.measure import rho_max_static_pile

    rho_max, shell_at = rho_max_static_pile(shells)
    s0 = shells[shells["shell"] == 0]
    rho0 = float(s0["n"].sum() / s0["area"].sum())
    v0 = flow_rate / (orifice_width * rho0) if rho0 > 0 else math.nan
    u = Units(dr=float(dr), v_free=float(v0), dt=float(dt_s), rho_max=rho_max, n_pairs=0, n_speeds=int(len(s0)),
              n_shell_rows=int(len(shells)),
              method={"dr": "shell thickness = mean disk diameter (construction)",
                      "v_free": "W / (D rho_0), eq. eleven's exit flow", "rho_max": f"densest time-averaged shell ({shell_at})",
                      "dt": "sampling interval dt_s of the transitions"})
    return u, {"dt_measured": float(dr / v0) if v0 > 0 else math.nan, "rho_0": rho0, "pile_shell": shell_at}


def calibrate_hopper(records: list[dict], *, seed: int = 0, members: int = 10, n_bootstrap: int = 100,
                     observation: str = "gap", steps: int = 4000) -> Calibration:
    """Calibrate from hopper runs: ``records`` = [{"params", "events", "shells", "transitions", "flow_rate"}]
    (one per replicate, same scene). The shell model gets r0/dr = D/(2 dr), the same f and number
    of shells, and the inflow Q_in dt = W dt (re-injection keeps the silo at its outflow)."""
    p = records[0]["params"]
    D, dr, dt_s = float(p["orifice_width"]), float(p["dr"]), float(p["dt_s"])
    shells = pd.concat([r["shells"].assign(run=i) for i, r in enumerate(records)], ignore_index=True)
    tr = pd.concat([r["transitions"].assign(run=i) for i, r in enumerate(records)], ignore_index=True)
    ev = pd.concat([r["events"].assign(run=i) for i, r in enumerate(records)], ignore_index=True)
    W = float(np.mean([r["flow_rate"] for r in records]))
    units, info = hopper_units(shells, flow_rate=W, orifice_width=D, dr=dr, dt_s=dt_s)

    def refit(dr=1.0, dt=1.0, rho_max=1.0):
        if dt != 1.0:
            # the stored transitions were counted over dt_s; another interval needs a new run
            return None
        return fit_p(tr, dr=units.dr * dr, rho_max=units.rho_max * rho_max,
                     observation=observation, profile=False)

    cal = calibrate_record(f"hopper:D={D:g}", events=ev, shells=shells, transitions=tr, units=units, r0=D / 2,
                           n_shells=int(p["n_shells"]), f=float(p["f"]), q_in_per_step=W * dt_s,
                           t_start=float(p["transient"]), t_end=float(p["duration"]), seed=seed, members=members,
                           n_bootstrap=n_bootstrap, observation=observation, steps=steps, refit=None,
                           caveats=[f"shell step = sampling interval dt_s = {dt_s:g}; measured dr/v0 = "
                                    f"{info['dt_measured']:.3g} (v0 = W/(D rho_0), rho_0 = {info['rho_0']:.3g})",
                                    "dr changes enter p only (the recorded shells keep their thickness); "
                                    "dt cannot be varied without a new run"])
    rows = [{"change": "measured", **{k: cal.fit.mle[k] for k in PARAMS}, "log_likelihood": cal.fit.log_likelihood}]
    for key in ("dr", "rho_max"):
        for fac in (0.8, 1.2):
            f = refit(**{key: fac})
            rows.append({"change": f"{key} x{fac:g}", **{k: f.mle[k] for k in PARAMS}, "log_likelihood": f.log_likelihood})
    cal.sensitivity = pd.DataFrame(rows)
    cal.transitions = tr
    cal.extra.update(info, flow_rate=W, replicates=len(records))
    return cal

