"""The clogging threshold r0/dr = 1/gamma from a profile likelihood over the paper's whole gamma range.

:func:`comparison.calibrate.fit_p` keeps gamma >= dr/r_min so that p > 0 on every row (a smooth
likelihood for the optimiser and its profile intervals). The paper's p(rho, r) allows any
gamma > 0 with p := 0 where X = (r/dr) u^beta + eps (gamma - dr/r) <= 0: at rho = rho_max
(u = 0) p = 0 for every r/dr < 1/gamma, which is the complete clogging of Fig. 2b/c below
r0/dr = 1/gamma. A threshold above the smallest radius in the data therefore needs gamma below
fit_p's bound. Here gamma is fixed on a grid over (0, inf) and the binomial log-likelihood is
maximised over beta and eps at each value (the profile); a row group with p = 0 contributes 0 if
nobody moved and makes that gamma impossible (log-likelihood -inf) otherwise. The 95 % interval is
{gamma : 2 (l_max - l(gamma)) <= chi2_1(0.95)} on the grid, linearly interpolated; an end of the
grid inside it is reported open.

Result columns of ``profile`` (:class:`GammaProfile`): ``gamma``, ``log_likelihood`` (-inf where
infeasible), ``beta``, ``epsilon`` (the maximisers), ``infeasible_groups`` (groups with moves and
p = 0 at that gamma for every beta, eps: the jammed groups with r/dr < 1/gamma).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import optimize

from comparison.calibrate.fit import CHI2_95, prepare

__all__ = ["GammaProfile", "gamma_profile", "profile_loglik"]

_B_RANGE = (math.log(0.01), math.log(50.0))   # fit_p's bounds on beta and eps
_E_RANGE = (math.log(1e-8), math.log(1e4))


def profile_loglik(b: float, e: float, gamma: float, d) -> float:
    """Binomial log-likelihood (without the binomial constant) at beta = e^b, eps = e^e and the
    given gamma, for prepared data ``d`` (:func:`comparison.calibrate.fit.prepare`), with
    p := 0 where X <= 0 (-inf if such a group has a move)."""
    beta, eps = math.exp(b), math.exp(e)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        x1 = np.exp(d.logr + beta * d.logu)          # 0 at rho_max (logu = -inf)
        x = x1 + eps * (gamma - d.inv_r)
    pos = x > 0
    if np.any(~pos & (d.K > 0)):
        return -math.inf
    lx = np.log(x[pos])
    K, M = d.K[pos], d.N[pos] - d.K[pos]
    logs, log1ms = d.logs[pos], d.log1ms[pos]
    direct = np.isneginf(log1ms)
    logp = -np.logaddexp(0.0, -lx)
    with np.errstate(invalid="ignore"):
        lom = np.where(direct, -np.logaddexp(0.0, lx), np.logaddexp(0.0, lx + log1ms) - np.logaddexp(0.0, lx))
    # groups with p = 0 and no move contribute M log 1 = 0
    return float(np.sum(K * (logp + logs)) + np.sum(np.where(M > 0, M * lom, 0.0)))


@dataclass(frozen=True)
class GammaProfile:
    """Result of :func:`gamma_profile`.

    gamma_hat : the grid maximiser; ci : (lo, hi) with None for an open end (the grid's end lies
    inside the interval); identified : both ends closed; threshold : r0/dr = 1/gamma-hat and its
    interval (1/hi, 1/lo; None where open); D_threshold : 2 r0/dr likewise (the orifice width in
    units of dr); bounded_gamma_min : fit_p's lower bound dr/r_min (a gamma-hat below it is what
    fit_p cannot express); D_excluded_above : every threshold D/dr above this is impossible (2 over
    the largest grid gamma that is infeasible: a jammed group with moves lies inside r/dr < 1/gamma;
    None if no grid gamma is infeasible); profile : the table of the module docstring;
    log_likelihood : l_max (with the binomial constant).
    """
    gamma_hat: float
    ci: tuple
    identified: bool
    threshold: tuple
    D_threshold: tuple
    bounded_gamma_min: float
    D_excluded_above: float | None
    log_likelihood: float
    profile: pd.DataFrame = field(repr=False)

    def text(self) -> str:
        lo, hi = self.D_threshold[1], self.D_threshold[2]
        iv = f"[{'open' if lo is None else f'{lo:.3g}'}, {'open' if hi is None else f'{hi:.3g}'}]"
        head = f"2/gamma = {self.D_threshold[0]:.3g} {iv} (gamma = {self.gamma_hat:.3g})"
        return head if self.identified else f"not pinned down: {head}"


def _interp_edge(g, ok, ll, thr, side):
    """Where the profile crosses ``thr`` next to the interval's outermost grid point (log-linear)."""
    idx = np.flatnonzero(ok)
    i = idx[0] if side == "lo" else idx[-1]
    j = i - 1 if side == "lo" else i + 1
    if j < 0 or j >= g.size:
        return None
    if not np.isfinite(ll[j]):  # the neighbour is impossible: the edge lies between, take the midpoint
        return float(math.sqrt(g[i] * g[j]))
    w = (ll[i] - thr) / (ll[i] - ll[j])
    return float(math.exp(math.log(g[i]) + w * (math.log(g[j]) - math.log(g[i]))))


def gamma_profile(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "direct",
                  gammas=None, starts=((math.log(3.0), math.log(0.01)), (math.log(1.0), math.log(1.0)),
                                       (math.log(10.0), math.log(1e-4)))) -> GammaProfile:
    """Profile log-likelihood of gamma over ``gammas`` (default 97 values, log-spaced over
    [0.01, 100]) for a transitions table (the columns of :func:`comparison.calibrate.fit_p`),
    maximised over beta and eps (Nelder-Mead from ``starts``, the neighbouring grid point's optimum
    and the lower bounds of both, within fit_p's bounds). Bad input raises ValueError as in fit_p."""
    d = prepare(transitions, dr=dr, rho_max=rho_max, observation=observation)
    g = np.asarray(np.geomspace(0.01, 100.0, 97) if gammas is None else gammas, float)
    if g.ndim != 1 or g.size < 3 or np.any(~np.isfinite(g)) or np.any(g <= 0) or np.any(np.diff(g) <= 0):
        raise ValueError("gammas: expected an increasing 1-d array of >= 3 finite values > 0")
    lo_b = np.array([_B_RANGE[0], _E_RANGE[0]])
    hi_b = np.array([_B_RANGE[1], _E_RANGE[1]])
    rows, prev = [], None
    jam = np.isneginf(d.logu) & (d.K > 0)
    # beta and eps at their lower bounds make X > 0 on every group below rho_max, so this start is
    # feasible exactly when gamma is (no jammed group with moves inside r/dr < 1/gamma); the grid is
    # walked from large gamma down, each point starting also from its neighbour's optimum
    always = np.array([_B_RANGE[0], _E_RANGE[0]])
    for gam in g[::-1]:
        def nll(th, gam=gam):
            th = np.clip(th, lo_b, hi_b)
            v = profile_loglik(th[0], th[1], gam, d)
            return 1e300 if not np.isfinite(v) else -v

        best = None
        for s0 in ([prev] if prev is not None else []) + [np.array(s) for s in starts] + [always]:
            if nll(s0) >= 1e300:
                continue
            res = optimize.minimize(nll, s0, method="Nelder-Mead",
                                    options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 600})
            if best is None or res.fun < best.fun:
                best = res
        infeasible = int(np.sum(jam & (d.inv_r >= gam)))
        if best is None or best.fun >= 1e300:
            rows.append({"gamma": gam, "log_likelihood": -math.inf, "beta": math.nan, "epsilon": math.nan,
                         "infeasible_groups": infeasible})
            continue
        th = np.clip(best.x, lo_b, hi_b)
        prev = th
        rows.append({"gamma": gam, "log_likelihood": -best.fun + d.log_binom, "beta": math.exp(th[0]),
                     "epsilon": math.exp(th[1]), "infeasible_groups": infeasible})
    prof = pd.DataFrame(rows[::-1])
    ll = prof["log_likelihood"].to_numpy(float)
    if not np.isfinite(ll).any():
        raise ValueError("transitions: every gamma on the grid is impossible (a jammed group with moves at every "
                         "r/dr < 1/gamma); widen gammas")
    i = int(np.nanargmax(np.where(np.isfinite(ll), ll, -np.inf)))
    l_max = float(ll[i])
    thr = l_max - CHI2_95 / 2.0
    ok = np.isfinite(ll) & (ll >= thr)
    # the interval is the connected run of grid points around the maximum
    left = i
    while left - 1 >= 0 and ok[left - 1]:
        left -= 1
    right = i
    while right + 1 < g.size and ok[right + 1]:
        right += 1
    run = np.zeros_like(ok)
    run[left:right + 1] = True
    g_lo = _interp_edge(g, run, ll, thr, "lo")
    g_hi = _interp_edge(g, run, ll, thr, "hi")
    gh = float(g[i])
    bad = np.flatnonzero(~np.isfinite(ll))
    D_excl = float(2.0 / g[bad.max()]) if bad.size else None
    thr_r0 = (1.0 / gh, None if g_hi is None else 1.0 / g_hi, None if g_lo is None else 1.0 / g_lo)
    thr_D = tuple(None if v is None else 2.0 * v for v in thr_r0)
    return GammaProfile(gamma_hat=gh, ci=(g_lo, g_hi), identified=g_lo is not None and g_hi is not None,
                        threshold=thr_r0, D_threshold=thr_D, bounded_gamma_min=1.0 / d.r_min_over_dr,
                        D_excluded_above=D_excl, log_likelihood=l_max, profile=prof)
