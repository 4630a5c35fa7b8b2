"""Deterministic mean-field shell model: eqs. ``min`` and ``eleven`` with xi replaced by its mean p.

The stochastic shell model (:mod:`continuum.shell_model`) draws xi = k/N, k ~ Binomial(N, p(rho, r))
at every interface and step. Replacing xi by its mean p(rho, r) (the paper's step "after averaging
over the noise terms", which gives V-hat = v0 xi-bar) gives a deterministic map per step
dt = dr/v0::

    J_j = p(rho_j, r_j) (1 - rho_{j-1}/rho_max) min[A_j rho_j, A_{j-1} rho_max]          (eq. min)
    N_0(t + dt) = N_0 + J_1 - (4 dr/(pi r0)) N_0                                          (eq. eleven)

the discrete counterpart of :func:`continuum.gap.solve_switched` with ``particle="mean_field"``: the
first term of the min is the particle flux v0 p rho (1 - rho/rho_max), the second the gap flux
v0 p (A_{j-1}/A_j) rho-hat, and the min is the switch. Same geometry, inflow rule ("free_space"),
exit cap and choices as the stochastic model (p of the sending shell), so the two differ only by the
noise: ``run(...)`` against the ensemble mean of ``shell_model.run(...)`` measures what xi adds.
With p = 1 it is bit-identical to ``shell_model.run(coordination_noise=False)`` (tested).

Units: shell units dr = dt = v0 = rho_max = 1 (as the shell model).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from continuum import _gap_kernels as K
from continuum import shell_model as S
from continuum.validate import check_number

__all__ = ["MeanFieldRun", "run", "N_TABLE"]

#: Fill nodes of the per-shell table of a user law p (linear interpolation).
N_TABLE = 1025


@dataclass
class MeanFieldRun:
    """Result of :func:`run` (shell units).

    outflow, inflow : float64[steps] particles per step after the burn-in. occupancy : float64[K, n+1]
    occupancies every ``record_every`` steps (None if 0); times : the step counts (from the start of
    the burn-in) of those records. final_occupancy, geometry (:func:`continuum.shell_model.shell_geometry`),
    params; balance_max / balance_total : the per-step particle balance (max |.|, sum).
    """
    outflow: np.ndarray
    inflow: np.ndarray
    occupancy: np.ndarray | None
    times: np.ndarray
    final_occupancy: np.ndarray
    geometry: pd.DataFrame
    params: dict
    balance_max: float
    balance_total: float

    @property
    def mean_outflow(self) -> float:
        return float(self.outflow.mean()) if self.outflow.size else math.nan

    def density_profile(self) -> pd.DataFrame:
        """Time-mean density per cell over the records: columns shell, r, rho (N/A, rho_max = 1)."""
        if self.occupancy is None:
            raise ValueError("record_every: the run kept no occupancies; rerun with record_every > 0")
        g = self.geometry
        return pd.DataFrame({"shell": g["shell"], "r": g["r"],
                             "rho": self.occupancy.mean(axis=0) / g["area"].to_numpy()})

    def occupancy_frame(self) -> pd.DataFrame:
        """Long table t, shell, r, n, area (as :meth:`continuum.shell_model.ShellRun.occupancy_frame`)."""
        if self.occupancy is None:
            raise ValueError("record_every: the run kept no occupancies; rerun with record_every > 0")
        k, ncell = self.occupancy.shape
        g = self.geometry
        return pd.DataFrame({"t": np.repeat(self.times.astype(float), ncell), "shell": np.tile(g["shell"].to_numpy(), k),
                             "r": np.tile(g["r"].to_numpy(), k), "n": self.occupancy.ravel(),
                             "area": np.tile(g["area"].to_numpy(), k)})


def run(*, r0_over_dr: float, steps: int, beta: float = 3.0, gamma: float = 0.4, epsilon: float = 0.01,
        q_in: float = 4.0, n_shells: int | None = None, burn_in: int | None = None, f: float = 1.0,
        p: Callable | None = None, inflow: bool = True, initial: str = "empty",
        initial_occupancy: np.ndarray | None = None, record_every: int = 0, chunk_steps: int | None = None,
        progress=None) -> MeanFieldRun:
    """Run the mean-field shell model (eqs. ``min``, ``eleven``, xi -> p) for burn_in + steps steps.

    Arguments as :func:`continuum.shell_model.run` (same defaults: open-system depth, its burn-in,
    an empty start), plus ``p``: None for the paper's law (beta, gamma, epsilon), or a vectorised
    callable ``p(rho_over_rho_max, r_over_dr)`` in [0, 1] (tabulated per shell on ``N_TABLE`` fills).
    ``record_every`` > 0 keeps the occupancies every that many recorded steps.
    """
    r0 = check_number("r0_over_dr", r0_over_dr, lo=0.0, hi=S.R0_MAX, lo_open=True)
    steps = check_number("steps", steps, lo=1, hi=S.STEPS_MAX, integer=True)
    beta = check_number("beta", beta, lo=0.0, hi=100.0)
    gamma = check_number("gamma", gamma, lo=0.0, hi=1e6)
    epsilon = check_number("epsilon", epsilon, lo=0.0, hi=1e6)
    q_in = check_number("q_in", q_in, lo=0.0, hi=1e12)
    f = check_number("f", f, lo=0.0, hi=1.0, lo_open=True)
    record_every = check_number("record_every", record_every, lo=0, hi=S.STEPS_MAX, integer=True)
    if not isinstance(inflow, (bool, np.bool_)):
        raise ValueError(f"inflow: expected True or False, got {inflow!r}")
    if initial not in ("empty", "jammed"):
        raise ValueError(f"initial: {initial!r}; allowed: one of 'empty', 'jammed'")
    if p is not None and not callable(p):
        raise ValueError(f"p: expected None or a callable p(rho_over_rho_max, r_over_dr), got {p!r}")
    if n_shells is None:
        n_shells = S.default_n_shells(r0, q_in=q_in, f=f, gamma=gamma, epsilon=epsilon, inflow=bool(inflow))
    n_shells = check_number("n_shells", n_shells, lo=1, hi=S.N_SHELLS_MAX, integer=True)
    if burn_in is None:
        burn_in = S.default_burn_in(n_shells, r0, epsilon=epsilon, gamma=gamma, q_in=q_in, f=f, inflow=bool(inflow))
    burn_in = check_number("burn_in", burn_in, lo=0, hi=S.STEPS_MAX, integer=True)
    n_rec = steps // record_every if record_every else 0
    if n_rec * (n_shells + 1) > 5e8:
        raise ValueError(f"record_every: {n_rec * (n_shells + 1):.3g} values; allowed: at most 5e8; record less often")
    if chunk_steps is not None:
        chunk_steps = check_number("chunk_steps", chunk_steps, lo=1, hi=S.STEPS_MAX, integer=True)
    geo = S.shell_geometry(r0, n_shells, f)
    area = geo["area"].to_numpy()
    radius = geo["r"].to_numpy()
    ncell = n_shells + 1
    if initial_occupancy is not None:
        x0 = np.array(initial_occupancy, dtype=float)
        if x0.shape != (ncell,) or not np.all(np.isfinite(x0)) or np.any(x0 < 0) or np.any(x0 > area * (1 + 1e-12)):
            raise ValueError(f"initial_occupancy: expected {ncell} finite values in [0, area] per cell")
    else:
        x0 = area.copy() if initial == "jammed" else np.zeros(ncell)
    limit = epsilon * (gamma - 1.0 / radius)
    if p is None:
        p_kind, ptab = K.P_PAPER, np.zeros((1, 2))
    else:
        fill = np.linspace(0.0, 1.0, N_TABLE)
        try:
            tab = np.broadcast_to(np.asarray(p(fill[None, :], radius[:, None]), float), (ncell, N_TABLE)).copy()
        except Exception as exc:
            raise ValueError(f"p: the law must accept numpy arrays p(rho_over_rho_max, r_over_dr) ({exc})")
        if not np.all(np.isfinite(tab)) or np.any(tab < 0) or np.any(tab > 1):
            raise ValueError("p: the law must return finite values in [0, 1] on fills [0, 1] and the shells' radii")
        p_kind, ptab = K.P_TABLE, np.ascontiguousarray(tab)
    count = x0.copy()
    outflow = np.zeros(steps)
    inflow_arr = np.zeros(steps)
    occ = np.zeros((max(n_rec, 1), ncell))
    state = np.zeros(8)
    state[0] = float(x0.sum())
    total = burn_in + steps
    chunk = S.default_chunk_steps(ncell) if chunk_steps is None else chunk_steps
    efrac = S.exit_fraction(r0)
    t0 = 0
    while t0 < total:
        t1 = min(total, t0 + chunk)
        K.mean_field_steps(count, area, radius, limit, beta, p_kind, ptab, efrac, q_in, bool(inflow), t0, t1, burn_in,
                           outflow, inflow_arr, occ, record_every, state)
        t0 = t1
        if progress is not None:
            progress(t0 / total, f"mean-field shell model r0/dr={r0:g}: step {t0} of {total}")
    times = burn_in + record_every * np.arange(1, n_rec + 1) if n_rec else np.zeros(0)
    params = dict(r0_over_dr=r0, steps=steps, beta=beta, gamma=gamma, epsilon=epsilon, q_in=q_in, n_shells=n_shells,
                  burn_in=burn_in, f=f, p="paper" if p is None else "callable", inflow=bool(inflow),
                  initial="given" if initial_occupancy is not None else initial, record_every=record_every)
    return MeanFieldRun(outflow=outflow, inflow=inflow_arr, occupancy=occ[:n_rec] if n_rec else None,
                        times=np.asarray(times, float), final_occupancy=count, geometry=geo, params=params,
                        balance_max=float(state[1]), balance_total=float(state[2]))
