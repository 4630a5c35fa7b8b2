"""Scene adapter of the stochastic shell model (:mod:`continuum.shell_model`, eqs. ``min``, ``eleven``).

Scene keys of ``[shell]`` are the keyword names of :func:`continuum.shell_model.run`, so
``egress run scenes/fig2.toml --set shell.r0_over_dr=3`` works. Effects:

- ``coordination_noise``: the binomial xi = k/N; off = the deterministic limit xi = 1 (a
  different compiled kernel without any p evaluation or draws; ``variant = "paper"`` only).
- ``inflow``: Q_in dt particles per step into the outermost shell; off = no inflow (a draining
  queue; start from ``initial = "jammed"``).

Tables:

- ``outflow``: ``step`` (int, index of the step in the whole run, burn-in included, so the first
  recorded step is ``burn_in``), ``outflow`` (float, particles leaving per dt), ``inflow`` (float,
  particles entering per dt).
- ``transitions`` (with ``record_transitions = true``): columns of
  :data:`continuum.shell_model.TRANSITION_COLUMNS` (``t, dt, shell, r, area, n, moved, density,
  n_inner, density_inner``), one row per drawn binomial; see
  :meth:`continuum.shell_model.ShellRun.transitions_frame` for which rows exist and why.
- ``occupancy`` (with ``record_occupancy = true``): columns of
  :data:`comparison.columns.SHELL_OCCUPANCY_COLUMNS` (``t``, ``shell``, ``r``, ``n``, ``area``); ``t``
  is the number of steps done, so the state after outflow step ``step`` has ``t = step + 1``.
"""
from __future__ import annotations

import math

import numpy as np

from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import Field, RunResult, Schema
from continuum import shell_limits as sm  # choices and limits: the model loads when it runs

__all__ = ["SCHEMA", "run", "estimate_output_bytes"]

# Bytes per row of the written tables (parquet of float64/int64 columns, before compression):
# outflow 3 columns, occupancy 5, transitions 10.
BYTES_OUTFLOW_ROW = 24
BYTES_OCCUPANCY_ROW = 40
BYTES_TRANSITION_ROW = 80

_SHELL = {
    "r0_over_dr": Field(float, 5.0, lo=0.0, lo_open=True, hi=sm.R0_MAX, doc="exit half-width r0 in shell thicknesses dr"),
    "steps": Field(int, 100_000, lo=1, hi=sm.STEPS_MAX, doc="recorded time steps dt = dr/v0 (after the burn-in)"),
    "variant": Field(str, "paper", choices=sm.VARIANTS,
                     doc="'paper': continuous occupancies (eq. min literally); 'particles': integer occupancies"),
    "beta": Field(float, 3.0, lo=0.0, hi=100.0, doc="exponent beta of p(rho, r)"),
    "gamma": Field(float, 0.4, lo=0.0, hi=1e6, doc="gamma of p(rho, r); complete clogging for r0/dr < 1/gamma"),
    "epsilon": Field(float, 0.01, lo=0.0, hi=1e6, doc="epsilon of p(rho, r); jam gap speed v0 eps (gamma - dr/r)"),
    "q_in": Field(float, 4.0, lo=0.0, hi=1e12, doc="inflow Q_in dt, particles per step into the outermost shell"),
    "n_shells": Field(int, None, lo=1, hi=sm.N_SHELLS_MAX, doc="shells besides the exit half-disc (default: the open-system depth, "
                                                                          "inlet jam leak >= q_in; 320 for Fig. 2)"),
    "burn_in": Field(int, None, lo=0, hi=sm.STEPS_MAX,
                     doc="steps before recording (default 2 n_shells + n_shells / (eps (gamma - dr/r_last)))"),
    "f": Field(float, 1.0, lo=0.0, lo_open=True, hi=1.0, doc="opening factor of A(r) = f pi r dr"),
    "p_shell": Field(str, "sending", choices=sm.P_SHELLS, doc="whose density and radius enter p(rho, r)"),
    "binomial_n": Field(str, "round", choices=sm.BINOMIAL_N,
                        doc="binomial N: 'round' = max(1, round(N)), 'stochastic' = floor + Bernoulli(frac)"),
    "inflow_rule": Field(str, "free_space", choices=sm.INFLOW_RULES,
                         doc="inflow: min(Q_in dt, free space) or the eq. min form q(r_last) min(Q_in dt, A)"),
    "initial": Field(str, "empty", choices=sm.INITIAL, doc="start empty or from a full jam"),
    "record_occupancy": Field(bool, False, doc="write the occupancy table (steps x (n_shells + 1) rows)"),
    "record_transitions": Field(bool, False, doc="write the transitions table: one row per drawn binomial "
                                                 "(interface and recorded step), for calibrating p(rho, r)"),
    "stop_threshold": Field(float, sm.STOP_THRESHOLD, lo=0.0, hi=1e12,
                            doc="a step with outflow <= this is a stop (Fig. 2c); avalanches are the runs between stops"),
}


def _depth(cfg: dict) -> int:
    """n_shells of a scene: the given one or the open-system default of the model."""
    s = cfg["shell"]
    if s["n_shells"] is not None:
        return int(s["n_shells"])
    from continuum.shell_model import default_n_shells

    return default_n_shells(s["r0_over_dr"], q_in=s["q_in"], f=s["f"], gamma=s["gamma"], epsilon=s["epsilon"],
                            inflow="inflow" in cfg["effects"])


def _check(cfg: dict, given: frozenset[str] = frozenset()) -> list[str]:
    s = cfg["shell"]
    out = []
    if s["variant"] == "particles" and "coordination_noise" not in cfg["effects"]:
        out.append("effects: the deterministic limit (coordination_noise off) needs shell.variant = 'paper'")
    if s["record_occupancy"]:
        n = _depth(cfg)
        if s["steps"] * (n + 1) > 5e7:
            out.append(f"shell.record_occupancy: steps * (n_shells + 1) = {s['steps'] * (n + 1):.3g} rows; "
                       "allowed: at most 5e7 (reduce shell.steps)")
    if s["record_transitions"]:
        n = _depth(cfg)
        if "coordination_noise" not in cfg["effects"]:
            out.append("shell.record_transitions: needs the coordination_noise effect (without it no binomial "
                       "is drawn, so there is nothing to record)")
        if s["steps"] * n > 5e7:
            out.append(f"shell.record_transitions: up to steps * n_shells = {s['steps'] * n:.3g} rows; "
                       "allowed: at most 5e7 (reduce shell.steps)")
    return out


SCHEMA = Schema(
    model="shell",
    sections={"shell": _SHELL},
    effects={
        "coordination_noise": "binomial xi = k/N with p(rho, r); off = deterministic limit xi = 1 (no draws)",
        "inflow": "Q_in dt particles per step enter the outermost shell; off = a draining queue",
    },
    default_effects=("coordination_noise", "inflow"),
    check=_check,
    doc="Stochastic shell model of the bottleneck (Helbing et al. 2006, eqs. min and eleven), shell units "
        "dr = dt = v0 = rho_max = 1.",
)


def estimate_output_bytes(config: dict) -> int:
    """Upper estimate of the bytes the tables of a validated ``shell`` scene take (before writing).

    outflow: one row per recorded step (24 bytes); occupancy: steps x (n_shells + 1) rows (40 bytes);
    transitions: at most steps x n_shells rows (80 bytes; fewer in practice, only drawn binomials).
    """
    s = config["shell"]
    steps = int(s["steps"])
    n = _depth(config)
    total = steps * BYTES_OUTFLOW_ROW
    if s.get("record_occupancy"):
        total += steps * (n + 1) * BYTES_OCCUPANCY_ROW
    if s.get("record_transitions"):
        total += steps * n * BYTES_TRANSITION_ROW
    return int(total)


def run(config: dict, *, seed: int, progress: Progress) -> RunResult:
    """Run a validated ``shell`` scene; summary numbers and the ``outflow`` (and ``occupancy``,
    ``transitions``) tables. The model advances in chunks and reports ``progress`` between them, so
    Ctrl-C stops it within about a second."""
    import pandas as pd

    from comparison.stats.avalanches import avalanche_sizes
    from continuum import shell_model

    s = dict(config["shell"])
    thr = s.pop("stop_threshold")
    progress(0.0, "shell model")
    res = shell_model.run(seed=seed, coordination_noise="coordination_noise" in config["effects"],
                 inflow="inflow" in config["effects"], progress=progress.sub(0.0, 0.8), **s)
    progress(0.8, "avalanches")
    av = avalanche_sizes(res.outflow, threshold=thr)
    steps = np.arange(res.params["burn_in"], res.params["burn_in"] + res.outflow.size, dtype=np.int64)
    tables = {"outflow": pd.DataFrame({"step": steps, "outflow": res.outflow, "inflow": res.inflow})}
    if res.occupancy is not None:
        tables["occupancy"] = res.occupancy_frame()
    if res.transitions is not None:
        tables["transitions"] = res.transitions_frame()
    std = float(res.outflow.std())
    summary = {
        "mean_outflow": res.mean_outflow,
        "std_outflow": std,
        "relative_std": res.relative_std,
        "stopped_fraction": res.stopped_fraction(thr),
        "n_avalanches": int(len(av)),
        "mean_avalanche": float(av["size"].mean()) if len(av) else math.nan,
        "balance_max": res.balance_max,
        "balance_total": res.balance_total,
        "total_in": res.total_in,
        "total_out": res.total_out,
        "n_shells": res.params["n_shells"],
        "burn_in": res.params["burn_in"],
        "stop_threshold": thr,
    }
    return RunResult(summary=summary, tables=tables)
