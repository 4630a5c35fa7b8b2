"""Escape laws p(rho, r) behind one interface: fit, compare by held-out likelihood, test Markov (issue 14 §2).

A law gives the probability p(rho/rho_max, r/dr) that a particle in a shell is not obstructed
(the paper's p, eq. ``min``). Every law is fitted by binomial maximum likelihood to a transitions
table under one of the observation models of :mod:`comparison.calibrate.fit` (``direct``: P = p;
``gap``: P = p q_inner m), and reports parameters, 95 % profile-likelihood intervals and
``identified`` (both interval sides closed and at most a factor 100 apart, ``fit.MAX_LOG_SPAN``
on the fitted scale) in a :class:`LawFit`.

Laws (:data:`LAWS`):

- ``paper``: X = (r/dr)(rho_max/rho - 1)^beta + eps(gamma - dr/r), p = X/(1+X) (beta, gamma,
  epsilon; :func:`comparison.calibrate.fit.fit_p`). An MLE on the box's corners is put in words
  (:attr:`LawFit.corner`).
- ``logistic``: logit p = a + c log(r/dr) + beta log(rho_max/rho - 1) below rho_max and
  logit p = a_jam + c log(r/dr) at rho >= rho_max (the jam limit, where the density term is
  -inf; a_jam is a parameter only when the data have rows at rho_max, else p(rho_max) = 0, the
  density term's limit). The paper's law with eps = 0 is logit p = log X = log(r/dr) + beta log u,
  i.e. this law at a = 0, c = 1: :attr:`LawFit.tests` ``paper_form_lrt`` is the likelihood-ratio
  test of a = 0, c = 1 (chi2 with 2 df; exact nesting on the rows below rho_max, a_jam free).
  The fitted scale of every parameter is the logit scale, so "a factor 100" is a width of
  ln 100 = 4.6 in the parameter.
- ``table``: p constant on cells (density bins x radius bands: bands = sets of whole radii with
  about equal trials, density bins = trial-weighted quantiles, plus a cell rho >= rho_max when
  present), non-increasing in rho within a band. Fitted by the pool-adjacent-violators algorithm
  with each block's binomial MLE: under ``direct`` the block value is K/N (weighted isotonic
  regression of K/N with weights N); under ``gap`` the block value maximises the concave
  sum K log(p s) + (N - K) log(1 - p s) (a 1-d root), which is the exact constrained MLE
  (PAVA is exact for separable concave objectives on a chain). Intervals: the profile of the
  block's likelihood (cells pooled into one block share it). A cell at p = 1 sits on the bound of
  [0, 1] and is not identified (issue 23: the data then say only that p is at least the interval's
  lower end); a lower side reaching 0 is open. ``n_params`` = the number of distinct blocks (the effective dimension of an isotonic fit,
  Meyer & Woodroofe 2000), used in the AIC. Held-out p is clipped to [1e-6, 1 - 1e-6].

:func:`select_law` compares laws by held-out log-likelihood per row (folds are whole runs where
the table has several, else contiguous time blocks) and AIC; :func:`markov_test` asks whether a
shell's moving fraction depends on the previous interval beyond rho and r.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd
from scipy import optimize, special, stats

from comparison.calibrate import _law_kernels as _lk
from comparison.calibrate import fit as _fit

__all__ = ["LawFit", "EscapeLaw", "LAWS", "LAW_NAMES", "fit_law", "select_law", "LawSelection", "markov_test",
           "MarkovTest", "lagged_indicator", "HELDOUT_P_CLIP", "bound_info", "TABLE_BOUND_TOL", "SATURATED_P"]

LAW_NAMES = ("paper", "logistic", "table")
HELDOUT_P_CLIP = 1e-6
#: a table cell within this of p = 1 is on its bound (not identified)
TABLE_BOUND_TOL = 1e-6
#: p at least 1 - this on a row counts as saturated (p = 1, the bound) in :func:`bound_info`
SATURATED_P = 1e-3
CHI2_95 = _fit.CHI2_95
MAX_LOG_SPAN = _fit.MAX_LOG_SPAN


# ---------------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LawFit:
    """One law fitted to one transitions table (module docstring).

    law, observation : names. parameters : MLE per parameter. ci : 95 % profile interval per
    parameter, (lo, hi) with ``None`` for an open side, ``None`` when both are open.
    identified : both sides closed and within a factor 100 (fit.MAX_LOG_SPAN) on the fitted scale,
    and the MLE not on a bound. loglik : maximised log-likelihood including the binomial
    constants; n_rows : rows used (n >= 1, shell >= 1); n_params : free parameters (table: distinct
    blocks); aic = 2 n_params - 2 loglik. corner : words for an MLE on the box's corners (paper),
    else None. spec : what :meth:`p` needs besides ``parameters`` (table: the cell grid).
    ci_bootstrap : cluster-bootstrap percentile intervals (empty without resamples).
    tests : law-specific tests (logistic: ``paper_form_lrt``). detail : the paper's
    :class:`comparison.calibrate.fit.PFit` (law ``paper``), else None.
    """

    law: str
    observation: str
    parameters: dict
    ci: dict
    identified: dict
    loglik: float
    n_rows: int
    n_params: int
    aic: float
    corner: str | None = None
    spec: dict = field(default_factory=dict)
    ci_bootstrap: dict = field(default_factory=dict)
    tests: dict = field(default_factory=dict)
    notes: tuple = ()
    dispersion: float = math.nan
    detail: Any = None
    #: :func:`bound_info`: parameters on a bound, the saturated share of the trials and, under ``gap``,
    #: the data's moves over what p = 1 allows on the saturated rows (``ratio_to_bound``, with an interval),
    #: ``rejected`` when that interval lies above 1 (no law p <= 1 fits: the observation model fails)
    bound: dict = field(default_factory=dict)

    @property
    def all_identified(self) -> bool:
        return bool(self.identified) and all(self.identified.values())

    def p(self, rho_over_rho_max, r_over_dr) -> np.ndarray:
        """p of the fitted law (numpy, broadcasting; rho/rho_max >= 1 is the jam limit)."""
        return LAWS[self.law].p_of(self, np.asarray(rho_over_rho_max, float), np.asarray(r_over_dr, float))

    def P(self, transitions: pd.DataFrame, *, dr: float, rho_max: float, clip: bool = False) -> np.ndarray:
        """Predicted move probability per row of ``transitions`` under :attr:`observation`
        (``gap``: p q_inner m, :func:`comparison.calibrate.fit._gap_factor`); NaN on rows not used
        by a fit (n = 0 or shell 0). ``clip``: the table law's p clipped to [HELDOUT_P_CLIP,
        1 - HELDOUT_P_CLIP], as held out."""
        tr = transitions
        n = tr["n"].to_numpy(float)
        ok = (n >= 1) & (tr["shell"].to_numpy() >= 1)
        out = np.full(len(tr), np.nan)
        sub = tr.loc[ok]
        fill = np.minimum(sub["density"].to_numpy(float) / rho_max, 1.0)
        p = self.p(fill, sub["r"].to_numpy(float) / dr)
        if self.law == "table" and clip:
            p = np.clip(p, HELDOUT_P_CLIP, 1.0 - HELDOUT_P_CLIP)
        if self.observation == "gap":
            p = p * _fit._gap_factor(sub, n[ok], rho_max)
        out[ok] = p
        return out

    def loglik_rows(self, transitions: pd.DataFrame, *, dr: float, rho_max: float) -> float:
        """Binomial log-likelihood (with constants) of ``transitions`` under this fit: for held-out
        rows. p is clipped to [HELDOUT_P_CLIP, 1 - HELDOUT_P_CLIP] for the table law only."""
        P = self.P(transitions, dr=dr, rho_max=rho_max, clip=True)
        ok = np.isfinite(P)
        k = transitions["moved"].to_numpy(float)[ok]
        n = transitions["n"].to_numpy(float)[ok]
        return float(stats.binom.logpmf(k, n, P[ok]).sum())

    def p_table(self, rho_grid=None, r_grid=None):
        """This law tabulated for :func:`continuum.shell_model.run` (``p_table=``): a
        :class:`continuum.shell_model.PTable` on ``rho_grid`` (rho/rho_max, uniform on [0, 1];
        default 257 points) x ``r_grid`` (r/dr, increasing; default 400 log-spaced in [0.25, 1e4];
        pass the model's shell radii for an exact r)."""
        from continuum.shell_model import PTable

        fill = np.linspace(0.0, 1.0, 257) if rho_grid is None else np.asarray(rho_grid, float)
        rr = np.geomspace(0.25, 1e4, 400) if r_grid is None else np.unique(np.asarray(r_grid, float))
        with np.errstate(all="ignore"):
            vals = self.p(fill[:, None], rr[None, :])
        return PTable(fill=fill, r=rr, values=np.clip(np.nan_to_num(vals, nan=0.0), 0.0, 1.0), label=self.law)

    def describe(self, name: str) -> str:
        """'value [lo, hi]', 'not pinned down: [...]' or 'unidentified (...)' for one parameter."""
        v, c = self.parameters[name], self.ci.get(name)
        fmt = lambda x: "open" if x is None else f"{x:.4g}"  # noqa: E731
        if name in (self.bound or {}).get("at_bound", ()):
            return f"on its bound (not identified): MLE {v:.4g}" + ("" if c is None else f", [{fmt(c[0])}, {fmt(c[1])}]")
        if c is None:
            return f"unidentified (MLE {v:.3g}, flat profile)"
        if not self.identified.get(name, False):
            return f"not pinned down: [{fmt(c[0])}, {fmt(c[1])}] (MLE {v:.3g})"
        return f"{v:.4g} [{fmt(c[0])}, {fmt(c[1])}]"

    def parameters_dict(self) -> dict:
        """``{name: {"value", "mle", "ci", "ci_bootstrap", "identified", "text"}}`` (calibration.json)."""
        out = {}
        for k, v in self.parameters.items():
            c = self.ci.get(k)
            cb = self.ci_bootstrap.get(k)
            out[k] = {"value": float(v) if self.identified.get(k) else None, "mle": float(v),
                      "ci": None if c is None else [None if x is None else float(x) for x in c],
                      "ci_bootstrap": None if cb is None else [float(x) for x in cb],
                      "identified": bool(self.identified.get(k, False)), "text": self.describe(k)}
        return out

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {"law": self.law, "observation": self.observation, "parameters": self.parameters_dict(),
                "all_identified": self.all_identified, "loglik": self.loglik, "n_rows": self.n_rows,
                "n_params": self.n_params, "aic": self.aic, "corner": self.corner, "spec": _jsonable(self.spec),
                "tests": _jsonable(self.tests), "notes": list(self.notes), "dispersion": _num(self.dispersion),
                "bound": _jsonable(self.bound)}


def _num(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return [_jsonable(v) for v in o.tolist()]
    if isinstance(o, (np.floating, float)):
        return _num(float(o))
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    return o


# ---------------------------------------------------------------------------------------------
# the likelihood on sufficient statistics, for any logit eta per group
# ---------------------------------------------------------------------------------------------

def _ll_eta(eta, d, K, N):
    """sum K log P + (N - K) log(1 - P), P = sigmoid(eta) s (s the observation factor), and
    d ll / d eta per group (compiled, :mod:`comparison.calibrate._law_kernels`)."""
    dl = np.empty(eta.size)
    ll = _lk.ll_eta(np.ascontiguousarray(eta, dtype=float), d.logs, d.log1ms, np.asarray(K, float),
                    np.asarray(N, float), dl)
    return float(ll), dl


def _ll_eta_numpy(eta, d, K, N):
    """Reference numpy version of :func:`_ll_eta` (tests compare the two)."""
    M = N - K
    direct = np.isneginf(d.log1ms)
    with np.errstate(invalid="ignore", over="ignore"):
        logp = -np.logaddexp(0.0, -eta)
        lom = np.where(direct, -np.logaddexp(0.0, eta), np.logaddexp(0.0, eta + d.log1ms) - np.logaddexp(0.0, eta))
        p = special.expit(eta)
        dl = K * (1.0 - p) + M * (np.where(direct, 0.0, special.expit(eta + d.log1ms)) - p)
        terms = np.where(K > 0, K * (logp + d.logs), 0.0) + np.where(M > 0, M * lom, 0.0)
    return float(terms.sum()), dl


def _maximise(fg, starts, lo, hi):
    """Best of L-BFGS-B from ``starts`` on ``fg(x) -> (value, grad)`` (scaled), Newton-polished."""
    best = None
    for x0 in starts:
        x0 = np.clip(np.asarray(x0, float), lo, hi)
        try:
            r = optimize.minimize(lambda x: tuple(-v for v in fg(x)), x0, jac=True, method="L-BFGS-B",
                                  bounds=list(zip(lo, hi)),
                                  options={"ftol": 1e-10, "gtol": 1e-8, "maxiter": 500, "maxls": 50})
        except (ValueError, FloatingPointError):
            continue
        if np.isfinite(r.fun) and (best is None or r.fun < best.fun):
            best = r
    if best is None:
        raise ValueError("every optimiser start failed (non-finite log-likelihood)")
    x, val, _ = _fit._newton(fg, best.x, lo, hi)
    return x, val


def _profile_ci(fg, theta, val_hat, lo, hi, scale, threshold=CHI2_95, only=None):
    """Profile intervals of every coordinate (or those in ``only``) of a maximised ``fg`` (scaled
    values); returns per coordinate (lo, hi) with None for an open side (fit._profile_side)."""
    k = theta.size
    out = []
    for j in range(k):
        if only is not None and j not in only:
            out.append((None, None))
            continue
        others = [i for i in range(k) if i != j]
        hat_o = theta[others].copy()
        state = {"x": hat_o.copy()}

        def lp(v, j=j, others=others, hat_o=hat_o, state=state):
            if not others:
                th = theta.copy()
                th[j] = v
                return fg(th)[0] * scale

            def sub(x):
                th = np.empty(k)
                th[j] = v
                th[others] = x
                f, g = fg(th)
                return f, g[others]

            best = _fit._newton(sub, state["x"], lo[others], hi[others])
            if not np.allclose(state["x"], hat_o):
                alt = _fit._newton(sub, hat_o, lo[others], hi[others])
                if alt[1] > best[1]:
                    best = alt
            state["x"] = best[0]
            return best[1] * scale

        a = _fit._profile_side(lp, theta[j], val_hat * scale, threshold, lo[j], hi[j], -1, 0.1)
        b = _fit._profile_side(lp, theta[j], val_hat * scale, threshold, lo[j], hi[j], +1, 0.1)
        out.append((a, b))
    return out


def _identified(a, b, v, lo, hi):
    at_bound = v - lo < _fit._BOUND_TOL or hi - v < _fit._BOUND_TOL
    return a is not None and b is not None and (b - a) <= MAX_LOG_SPAN and not at_bound


def _log_binom_const(k, n):
    return special.gammaln(n + 1) - special.gammaln(k + 1) - special.gammaln(n - k + 1)


def _dispersion_P(d, Pg, n_par):
    P = Pg[d.group]
    mean_k = d.rows_n * P
    var = mean_k * (1.0 - P)
    ok = var >= 0.25
    if ok.sum() < 10:
        ok = var > 1e-300
    df = int(ok.sum()) - n_par
    return float(np.sum((d.rows_k[ok] - mean_k[ok]) ** 2 / var[ok]) / df) if df > 0 else math.nan


def _cluster_KN(d):
    n_cl = int(d.cluster.max()) + 1
    G = d.K.size
    idx = d.cluster * G + d.group
    Kc = np.bincount(idx, weights=d.rows_k, minlength=n_cl * G).reshape(n_cl, G)
    Nc = np.bincount(idx, weights=d.rows_n, minlength=n_cl * G).reshape(n_cl, G)
    return Kc, Nc


def _bootstrap(d, n_boot, seed, refit: Callable, names):
    """Percentile intervals of ``refit(K, N) -> dict`` over cluster resamples (runs or time blocks)."""
    if n_boot <= 0 or int(d.cluster.max()) < 1:
        return {}
    Kc, Nc = _cluster_KN(d)
    n_cl = Kc.shape[0]
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(n_boot):
        w = np.bincount(rng.integers(0, n_cl, n_cl), minlength=n_cl).astype(float)
        K, N = w @ Kc, w @ Nc
        if K.sum() in (0.0, N.sum()):
            continue
        try:
            draws.append(refit(K, N))
        except (ValueError, FloatingPointError):
            continue
    if len(draws) < 10:
        return {}
    return {k: (float(np.quantile([x[k] for x in draws], 0.025)), float(np.quantile([x[k] for x in draws], 0.975)))
            for k in names}


# ---------------------------------------------------------------------------------------------
# the laws
# ---------------------------------------------------------------------------------------------

class EscapeLaw:
    """A law: ``name``, ``parameter_names`` (may depend on the data: table cells, a_jam),
    ``fit(transitions, *, dr, rho_max, observation, seed, n_bootstrap) -> LawFit``, and the
    group-level pieces :func:`select_law` uses (``fit_groups``, ``group_p``)."""

    name = ""
    parameter_names: tuple = ()

    def fit(self, transitions, *, dr, rho_max, observation="gap", seed=None, n_bootstrap=0) -> LawFit:
        raise NotImplementedError

    def fit_groups(self, d, K, N, start=None):
        """Fit on sufficient statistics (K, N per group of ``d``); returns a state for group_p.
        ``start``: a full fit (LawFit) to start from (held-out folds: one start instead of several)."""
        raise NotImplementedError

    def group_p(self, d, state) -> np.ndarray:
        """p per group of ``d`` (no observation factor)."""
        raise NotImplementedError

    def p_of(self, fit: LawFit, fill, rr) -> np.ndarray:
        raise NotImplementedError


def _fill_of(d):
    with np.errstate(over="ignore"):
        return np.where(np.isneginf(d.logu), 1.0, 1.0 / (1.0 + np.exp(d.logu)))


# --- paper ------------------------------------------------------------------------------------

class PaperLaw(EscapeLaw):
    """The paper's p (beta, gamma, epsilon), fitted by :func:`comparison.calibrate.fit.fit_p`."""

    name = "paper"
    parameter_names = ("beta", "gamma", "epsilon")

    def fit(self, transitions, *, dr, rho_max, observation="gap", seed=None, n_bootstrap=0) -> LawFit:
        pf = _fit.fit_p(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed,
                        n_bootstrap=n_bootstrap)
        return law_fit_from_pfit(pf)

    def fit_groups(self, d, K, N, start=None):
        if start is not None:
            m = start.parameters
            g = max(m["gamma"] - 1.0 / d.r_min_over_dr, 1e-8)
            starts = [[math.log(m["beta"]), math.log(m["epsilon"]), math.log(g)]]
        else:
            starts = _fit._default_starts(d.r_min_over_dr)
        theta, _, _, _ = _fit._fit_theta(d, starts, K, N)
        return theta

    def group_p(self, d, theta):
        b, e, g = theta
        gm = 1.0 / d.r_min_over_dr + math.exp(g) - d.inv_r
        lx = np.logaddexp(d.logr + math.exp(b) * d.logu, e + np.log(gm))
        return special.expit(lx)

    def p_of(self, fit, fill, rr):
        return _fit.p_model(fill, rr, **{k: fit.parameters[k] for k in self.parameter_names})


def _paper_corner(pf, p_rows: np.ndarray | None) -> str | None:
    at = list(pf.convergence.get("at_bound", []))
    if not at:
        return None
    words = []
    if p_rows is not None and p_rows.size and float(np.min(p_rows)) > 0.99:
        # p = 1 is the top of the family: the data want at least that (under gap: at least the receiving
        # shell's free fraction; bound_info says whether they want more, i.e. reject the observation model)
        words.append("p ≡ 1 (the MLE at the top of the family): " + ("the moves are at or above what eq. min passes at "
                                                                   "p = 1" if pf.observation == "gap" else
                                                                   "every particle moves one shell per interval"))
    m = pf.mle
    for name in at:
        if name == "beta":
            words.append("beta at its lower bound 0.01: p does not depend on the density below rho_max"
                         if m["beta"] < 0.1 else "beta at its upper bound 50: p is a step at rho = rho_max/2")
        elif name == "epsilon":
            words.append("epsilon at its lower bound: no jam-limit term, p -> 0 as rho -> rho_max (the pure power law)"
                         if m["epsilon"] < 1e-6 else
                         "epsilon at its upper bound 1e4: the jam-limit term eps (gamma - dr/r) dominates X")
        elif name == "gamma":
            words.append("gamma at dr/r_min: the innermost shell clogs completely at rho_max"
                         if m["gamma"] - pf.dr / pf.r_min < 1e-6 else
                         "gamma at its upper bound: the jam-limit term is eps gamma, the same at every radius")
    return "; ".join(words)


def law_fit_from_pfit(pf) -> LawFit:
    """A :class:`LawFit` of law ``paper`` from a :class:`comparison.calibrate.fit.PFit`."""
    names = ("beta", "gamma", "epsilon")
    # p over the fitted radii and densities: a p within 1 % of 1 everywhere is the corner "p = 1"
    fill = np.linspace(0.0, 1.0, 51)
    rr = np.array([pf.r_min / pf.dr, 2 * pf.r_min / pf.dr, 10 * pf.r_min / pf.dr])
    p_rows = _fit.p_model(fill[:, None], rr[None, :], **pf.mle).ravel()
    corner = _paper_corner(pf, p_rows)
    return LawFit(law="paper", observation=pf.observation, parameters={k: float(pf.mle[k]) for k in names},
                  ci={k: pf.ci[k] for k in names}, identified={k: bool(pf.identified[k]) for k in names},
                  loglik=float(pf.log_likelihood), n_rows=int(pf.n_obs), n_params=3,
                  aic=float(2 * 3 - 2 * pf.log_likelihood), corner=corner, spec={"r_min_over_dr": pf.r_min / pf.dr},
                  ci_bootstrap={k: v for k, v in pf.ci_bootstrap.items() if v is not None}, notes=tuple(pf.notes),
                  dispersion=float(pf.dispersion), detail=pf)


# --- logistic -----------------------------------------------------------------------------------

_LG_LO = {"a": -30.0, "c": -10.0, "beta": -10.0, "a_jam": -30.0}
_LG_HI = {"a": 30.0, "c": 10.0, "beta": 50.0, "a_jam": 30.0}


class LogisticLaw(EscapeLaw):
    """logit p = a + c log(r/dr) + beta log(rho_max/rho - 1); a_jam + c log(r/dr) at rho >= rho_max."""

    name = "logistic"
    parameter_names = ("a", "c", "beta", "a_jam")

    @staticmethod
    def names(d) -> tuple:
        return ("a", "c", "beta", "a_jam") if np.isneginf(d.logu).any() else ("a", "c", "beta")

    @staticmethod
    def eta_jac(theta, d, z=None):
        """eta per group and d eta / d theta (columns a, c, beta[, a_jam][, delta])."""
        jam = np.isneginf(d.logu)
        lu = np.where(jam, 0.0, d.logu)
        has_jam = jam.any()
        a, c, beta = theta[0], theta[1], theta[2]
        aj = theta[3] if has_jam else 0.0
        eta = np.where(jam, aj, a + beta * lu) + c * d.logr
        cols = [(~jam).astype(float), d.logr, lu] + ([jam.astype(float)] if has_jam else [])
        if z is not None:  # extra covariates, coefficients last in theta
            Z = z.reshape(z.shape[0], -1)
            eta = eta + Z @ theta[-Z.shape[1]:]
            cols.extend(Z.T)
        return eta, np.column_stack(cols)

    def _bounds(self, d, extra=0):
        names = self.names(d)
        lo = np.array([_LG_LO[n] for n in names] + [-20.0] * extra)
        hi = np.array([_LG_HI[n] for n in names] + [20.0] * extra)
        return names, lo, hi

    def _starts(self, d, K, N, names):
        jam = np.isneginf(d.logu)
        s = []
        for beta in (1.0, 3.0):
            x = [0.0, 1.0, beta]
            if "a_jam" in names:
                kj, nj = K[jam].sum(), N[jam].sum()
                pj = min(max((kj + 0.5) / (nj + 1.0), 1e-6), 1 - 1e-6)
                x.append(math.log(pj / (1 - pj)) - float(np.average(d.logr[jam], weights=N[jam] + 1e-12)))
            s.append(x)
        return s

    def _objective(self, d, K, N, z=None, fixed=None):
        scale = max(1.0, float(N.sum()))

        def fg(th):
            th = np.asarray(th, float)
            if fixed is not None:
                th = th.copy()
                for j, v in fixed.items():
                    th[j] = v
            eta, J = self.eta_jac(th, d, z)
            ll, dl = _ll_eta(eta, d, K, N)
            g = J.T @ dl
            if fixed is not None:
                for j in fixed:
                    g[j] = 0.0
            if not np.isfinite(ll):
                return -1e300, np.zeros_like(g)
            return ll / scale, g / scale

        return fg, scale

    def fit_groups(self, d, K, N, z=None, fixed=None, starts=None, start=None):
        names, lo, hi = self._bounds(d, extra=0 if z is None else 1)
        fg, scale = self._objective(d, K, N, z, fixed)
        if start is not None and starts is None and z is None and set(start.parameters) == set(names):
            starts = [[start.parameters[n] for n in names]]
        if starts is None:
            starts = [s + ([0.0] if z is not None else []) for s in self._starts(d, K, N, names)]
        if fixed:
            lo, hi = lo.copy(), hi.copy()
            for j, v in fixed.items():
                lo[j] = hi[j] = v
            starts = [[fixed.get(j, x) for j, x in enumerate(s)] for s in starts]
        x, val = _maximise(fg, starts, lo, hi)
        return x

    def group_p(self, d, theta):
        eta, _ = self.eta_jac(theta, d)
        return special.expit(eta)

    def p_of(self, fit, fill, rr):
        pr = fit.parameters
        with np.errstate(divide="ignore", invalid="ignore"):
            lu = np.log(np.maximum(1.0 - fill, 0.0)) - np.log(np.maximum(fill, 0.0))
            eta = pr["a"] + pr["c"] * np.log(rr) + pr["beta"] * lu
            if "a_jam" in pr:
                eta = np.where(fill >= 1.0, pr["a_jam"] + pr["c"] * np.log(rr), eta)
            p = special.expit(eta)
        return np.where(fill <= 0.0, 1.0, np.where((fill >= 1.0) & ("a_jam" not in pr), 0.0, p))

    def fit(self, transitions, *, dr, rho_max, observation="gap", seed=None, n_bootstrap=0, d=None) -> LawFit:
        d = d if d is not None else _fit.prepare(transitions, dr=dr, rho_max=rho_max, observation=observation)
        names, lo, hi = self._bounds(d)
        fg, scale = self._objective(d, d.K, d.N)
        theta, val = _maximise(fg, self._starts(d, d.K, d.N, names), lo, hi)
        ll = val * scale + d.log_binom
        ivs = _profile_ci(fg, theta, val, lo, hi, scale)
        ci, ident = {}, {}
        for j, n in enumerate(names):
            a, b = ivs[j]
            ci[n] = None if (a is None and b is None) else (a, b)
            ident[n] = _identified(a, b, theta[j], lo[j], hi[j])
        notes = []
        if "a_jam" in names:
            j = names.index("a_jam")
            if hi[j] - theta[j] < _fit._BOUND_TOL:
                # p_jam -> 1: the jam-limit term sits on its bound (issue 23: a law at a bound of its
                # box is not identified, whatever the other side of its interval says)
                notes.append("a_jam on its upper bound: the jam-limit p at rho_max -> 1 (not identified)")
        Pg = self.group_p(d, theta) * np.exp(d.logs)
        disp = _dispersion_P(d, Pg, len(names))
        # the paper's form (eps = 0): a = 0, c = 1 nested in this law
        th0 = self.fit_groups(d, d.K, d.N, fixed={0: 0.0, 1: 1.0})
        ll0 = self._objective(d, d.K, d.N)[0](th0)[0] * scale + d.log_binom
        stat = max(0.0, 2.0 * (ll - ll0))
        tests = {"paper_form_lrt": {"H0": "a = 0, c = 1 (the paper's law with eps = 0 below rho_max; a_jam free)",
                                    "statistic": stat, "df": 2, "p_value": float(stats.chi2.sf(stat, 2)),
                                    "p_value_quasi": float(stats.chi2.sf(stat / disp, 2)) if disp > 1 else
                                    float(stats.chi2.sf(stat, 2)),
                                    "loglik_H0": ll0, "beta_H0": float(th0[2])}}

        def refit(K, N):
            fgb, _ = self._objective(d, K, N)
            x, _, _ = _fit._newton(fgb, theta, lo, hi)
            return dict(zip(names, map(float, x)))

        ci_b = _bootstrap(d, n_bootstrap, seed, refit, names)
        if "a_jam" not in names:
            notes.append("no rows at rho >= rho_max: no jam-limit parameter, p(rho_max) = 0 (the density term's limit)")
        return LawFit(law="logistic", observation=observation, parameters=dict(zip(names, map(float, theta))),
                      ci=ci, identified=ident, loglik=float(ll), n_rows=int(d.rows_n.size), n_params=len(names),
                      aic=float(2 * len(names) - 2 * ll), spec={}, ci_bootstrap=ci_b, tests=tests,
                      notes=tuple(notes), dispersion=disp)


# --- table --------------------------------------------------------------------------------------

def _block_mle(K, N, s):
    """argmax_p sum K log(p s) + (N - K) log(1 - p s) on [0, 1] (s = 1: K/N)."""
    Kt, Nt = K.sum(), N.sum()
    if Kt <= 0:
        return 0.0
    if np.all(s >= 1.0):
        return float(Kt / Nt)
    M = N - K

    def D(p):
        return Kt / p - np.sum(M * s / np.maximum(1.0 - p * s, 1e-300))

    if D(1.0) >= 0:
        return 1.0
    return float(optimize.brentq(D, 1e-15, 1.0, xtol=1e-14, rtol=1e-12))


def _block_ll(p, K, N, s):
    M = N - K
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(K > 0, K * np.log(np.maximum(p * s, 0.0)), 0.0)
        b = np.where(M > 0, M * np.log(np.maximum(1.0 - p * s, 0.0)), 0.0)
    return float(a.sum() + b.sum())


def _block_ci(p_hat, K, N, s, threshold=CHI2_95):
    target = _block_ll(p_hat, K, N, s) - threshold / 2.0
    f = lambda p: _block_ll(p, K, N, s) - target  # noqa: E731
    lo = None
    if p_hat > 0 and f(1e-300 if p_hat > 1e-300 else p_hat) < 0:
        lo = float(optimize.brentq(f, 1e-300, p_hat, xtol=1e-14 * max(p_hat, 1e-300), rtol=1e-10))
    if p_hat >= 1.0 or f(1.0) >= 0:
        hi = 1.0  # the probability's top: closed
    else:
        hi = float(optimize.brentq(f, p_hat, 1.0, xtol=1e-12, rtol=1e-10))
    return lo, hi


def _pava_decreasing(cells):
    """cells: list of (K, N, s) arrays in increasing density; returns (value per cell, block id per cell)."""
    blocks = []  # [K, N, s, value, [cells]]
    for i, (K, N, s) in enumerate(cells):
        blocks.append([K, N, s, _block_mle(K, N, s), [i]])
        while len(blocks) > 1 and blocks[-2][3] < blocks[-1][3] - 1e-15:
            b2 = blocks.pop()
            b1 = blocks.pop()
            K2, N2, s2 = (np.concatenate([b1[j], b2[j]]) for j in range(3))
            blocks.append([K2, N2, s2, _block_mle(K2, N2, s2), b1[4] + b2[4]])
    val = np.zeros(len(cells))
    bid = np.zeros(len(cells), int)
    for b, blk in enumerate(blocks):
        for i in blk[4]:
            val[i] = blk[3]
            bid[i] = b
    return val, bid, blocks


def _table_grid(rr, fill, N, n_bands, n_fill_bins):
    """Bands (sets of whole radii, about equal trials) and density bins (trial-weighted quantiles)."""
    ur = np.unique(rr)
    w = np.array([N[rr == u].sum() for u in ur])
    nb = max(1, min(n_bands, ur.size))
    cw = np.cumsum(w) / w.sum()
    band_of_r = np.minimum((np.searchsorted(np.linspace(0, 1, nb + 1)[1:-1], cw - 0.5 * w / w.sum())), nb - 1)
    # relabel to consecutive bands actually present
    _, band_of_r = np.unique(band_of_r, return_inverse=True)
    nb = int(band_of_r.max()) + 1
    r_edges = [0.0]
    for b in range(1, nb):
        r_edges.append(0.5 * (ur[band_of_r == b - 1].max() + ur[band_of_r == b].min()))
    r_edges.append(math.inf)
    fill_edges, has_jam = [], []
    for b in range(nb):
        m = np.isin(rr, ur[band_of_r == b])
        fb, nb_w = fill[m], N[m]
        below = fb < 1.0
        has_jam.append(bool((~below).any()))
        if below.any():
            order = np.argsort(fb[below])
            f_s, w_s = fb[below][order], nb_w[below][order]
            q = np.cumsum(w_s) / w_s.sum()
            cuts = [f_s[min(np.searchsorted(q, t), f_s.size - 1)] for t in np.linspace(0, 1, n_fill_bins + 1)[1:-1]]
            e = np.unique(np.concatenate(([0.0], np.asarray(cuts, float), [1.0])))
            e = e[(e > 0) & (e < 1)]
            fill_edges.append([0.0] + [float(x) for x in e] + [1.0])
        else:
            fill_edges.append([0.0, 1.0])
    return np.asarray(r_edges), fill_edges, has_jam


def _table_cells(rr, fill, r_edges, fill_edges, has_jam):
    """Cell index per point: band b, bin i (the jam cell is the last bin of a band with has_jam)."""
    band = np.clip(np.searchsorted(r_edges, rr, side="right") - 1, 0, len(fill_edges) - 1)
    out_b = band
    out_i = np.zeros(np.shape(rr), int)
    for b, e in enumerate(fill_edges):
        m = band == b
        nbins = len(e) - 1
        i = np.clip(np.searchsorted(np.asarray(e), fill[m], side="right") - 1, 0, nbins - 1)
        if has_jam[b]:
            i = np.where(fill[m] >= 1.0, nbins, i)
        out_i[m] = i
    return out_b, out_i


class TableLaw(EscapeLaw):
    """p on density bins x radius bands, non-increasing in rho (weighted isotonic binomial fit)."""

    name = "table"
    parameter_names = ()

    def __init__(self, n_bands: int = 3, n_fill_bins: int = 8):
        self.n_bands = n_bands
        self.n_fill_bins = n_fill_bins

    def _fit_cells(self, d, K, N, grid=None):
        rr = np.exp(d.logr)
        fill = _fill_of(d)
        use = N > 0
        if grid is None:
            grid = _table_grid(rr[use], fill[use], N[use], self.n_bands, self.n_fill_bins)
        r_edges, fill_edges, has_jam = grid
        b, i = _table_cells(rr, fill, r_edges, fill_edges, has_jam)
        s = np.exp(d.logs)
        values, blocks_all, cell_info = [], [], []
        for band, e in enumerate(fill_edges):
            nbins = len(e) - 1 + (1 if has_jam[band] else 0)
            cells = []
            for j in range(nbins):
                m = (b == band) & (i == j) & use
                cells.append((K[m], N[m], s[m]))
            nonempty = [j for j, c in enumerate(cells) if c[1].sum() > 0]
            val = np.full(nbins, np.nan)
            bid = np.full(nbins, -1)
            if nonempty:
                v, bb, blocks = _pava_decreasing([cells[j] for j in nonempty])
                val[nonempty] = v
                bid[nonempty] = bb + len(blocks_all)
                blocks_all.extend(blocks)
            # empty cells: the nearest non-empty cell's value on the denser side, else the sparser
            for j in range(nbins):
                if not np.isfinite(val[j]):
                    right = [q for q in nonempty if q > j]
                    left = [q for q in nonempty if q < j]
                    src = right[0] if right else (left[-1] if left else None)
                    val[j] = val[src] if src is not None else 1.0
            values.append(val)
            cell_info.append((bid, [c[1].sum() for c in cells]))
        return grid, values, blocks_all, cell_info

    def fit_groups(self, d, K, N, start=None):
        grid, values, _, _ = self._fit_cells(d, K, N)
        return grid, values

    def group_p(self, d, state):
        grid, values = state
        return self._lookup(grid, values, _fill_of(d), np.exp(d.logr))

    @staticmethod
    def _lookup(grid, values, fill, rr):
        r_edges, fill_edges, has_jam = grid
        fill, rr = np.broadcast_arrays(np.asarray(fill, float), np.asarray(rr, float))
        shape = fill.shape
        b, i = _table_cells(rr.ravel(), fill.ravel(), r_edges, fill_edges, has_jam)
        out = np.empty(b.size)
        for band in range(len(fill_edges)):
            m = b == band
            out[m] = np.asarray(values[band])[i[m]]
        return out.reshape(shape)

    def p_of(self, fit, fill, rr):
        sp = fit.spec
        grid = (np.asarray(sp["r_edges"], float), sp["fill_edges"], sp["has_jam"])
        vals = [np.asarray(v, float) for v in sp["values"]]
        return self._lookup(grid, vals, fill, rr)

    def fit(self, transitions, *, dr, rho_max, observation="gap", seed=None, n_bootstrap=0, d=None) -> LawFit:
        d = d if d is not None else _fit.prepare(transitions, dr=dr, rho_max=rho_max, observation=observation)
        grid, values, blocks, cell_info = self._fit_cells(d, d.K, d.N)
        r_edges, fill_edges, has_jam = grid
        block_ci = [_block_ci(blk[3], blk[0], blk[1], blk[2]) for blk in blocks]
        params, ci, ident, labels = {}, {}, {}, {}
        for band, e in enumerate(fill_edges):
            bid, ns = cell_info[band]
            nb = len(e) - 1
            for j in range(len(values[band])):
                key = f"p[{band},{j}]"
                params[key] = float(values[band][j])
                lo_r, hi_r = r_edges[band], r_edges[band + 1]
                labels[key] = (f"r/dr {lo_r:.3g}-{hi_r:.3g}, rho/rho_max " +
                               (f"{e[j]:.3g}-{e[j + 1]:.3g}" if j < nb else ">= 1"))
                if bid[j] < 0:
                    ci[key] = None
                    ident[key] = False
                    continue
                lo, hi = block_ci[bid[j]]
                ci[key] = (lo, hi)
                # a cell at p = 1 sits on the bound of [0, 1]: the data bound it, they do not determine it
                ident[key] = (lo is not None and lo > 0 and hi / lo <= 100.0
                              and values[band][j] < 1.0 - TABLE_BOUND_TOL)
        P_g = self._lookup(grid, values, _fill_of(d), np.exp(d.logr)) * np.exp(d.logs)
        with np.errstate(divide="ignore", invalid="ignore"):
            ll = float(np.where(d.K > 0, d.K * np.log(P_g), 0.0).sum()
                       + np.where(d.N > d.K, (d.N - d.K) * np.log1p(-np.minimum(P_g, 1.0)), 0.0).sum()) + d.log_binom
        k_eff = len(blocks)
        disp = _dispersion_P(d, P_g, k_eff)

        def refit(K, N):
            _, vb, _, _ = self._fit_cells(d, K, N, grid=grid)
            return {f"p[{band},{j}]": float(v) for band, vv in enumerate(vb) for j, v in enumerate(vv)}

        ci_b = _bootstrap(d, n_bootstrap, seed, refit, list(params))
        spec = {"r_edges": [float(x) for x in r_edges], "fill_edges": fill_edges, "has_jam": has_jam,
                "values": [[float(x) for x in v] for v in values], "labels": labels,
                "n_trials": [list(map(float, ci_[1])) for ci_ in cell_info], "n_blocks": k_eff}
        return LawFit(law="table", observation=observation, parameters=params, ci=ci, identified=ident,
                      loglik=float(ll), n_rows=int(d.rows_n.size), n_params=k_eff, aic=float(2 * k_eff - 2 * ll),
                      spec=spec, ci_bootstrap=ci_b, dispersion=disp,
                      notes=("intervals are profiles of the pooled blocks, conditional on the pooling",))


LAWS: dict[str, EscapeLaw] = {"paper": PaperLaw(), "logistic": LogisticLaw(), "table": TableLaw()}


def _check(name, observation):
    if name not in LAWS:
        raise ValueError(f"law: {name!r}; allowed: one of {', '.join(LAWS)}")
    if observation not in _fit.OBSERVATIONS:
        raise ValueError(f"observation: {observation!r}; allowed: one of {_fit.OBSERVATIONS}")


def bound_info(lf: LawFit, transitions: pd.DataFrame, *, dr: float, rho_max: float, n_blocks: int = 20,
               n_resamples: int = 499, seed=0) -> dict:
    """Where a fitted law sits on the bound p = 1 of its box and what that says about the observation
    model: ``at_bound`` (parameters, or table cells, whose MLE is on a bound), ``saturated_share`` (the
    share of the trials whose p is within :data:`SATURATED_P` of 1), and under ``gap`` on those rows
    ``ratio_to_bound`` = observed moves / the most eq. ``min`` passes at p = 1 (sum n q_inner m), with a
    95 % interval (bootstrap over ``n_blocks`` contiguous time blocks) and ``rejected`` = its lower end
    above 1: the data need p > 1, so the observation model the law was fitted under is rejected
    (a law that sits at p = 1 because the moves exceed the free fraction measures the observation
    model, not an obstruction). ``text`` says it in one sentence (or None)."""
    at = [k for k, v in lf.parameters.items() if not lf.identified.get(k, False) and _on_bound(lf, k)]
    tr = transitions[(transitions["n"] >= 1) & (transitions["shell"] >= 1)]
    out = {"at_bound": at, "saturated_share": None, "ratio_to_bound": None, "ratio_ci": None, "rejected": False,
           "text": None}
    if tr.empty:
        return out
    n = tr["n"].to_numpy(float)
    k = tr["moved"].to_numpy(float)
    fill = np.minimum(tr["density"].to_numpy(float) / rho_max, 1.0)
    with np.errstate(all="ignore"):
        p = np.nan_to_num(np.asarray(lf.p(fill, tr["r"].to_numpy(float) / dr), float), nan=0.0)
    sat = p >= 1.0 - SATURATED_P
    out["saturated_share"] = float(n[sat].sum() / n.sum())
    if lf.observation == "gap" and sat.any():
        s = _fit._gap_factor(tr, n, rho_max)
        K, A = k[sat], (n * s)[sat]
        ratio = float(K.sum() / A.sum())
        b = _fit.time_blocks(tr["t"].to_numpy(float)[sat], n_blocks)
        Kb, Ab = np.bincount(b, K), np.bincount(b, A)
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, Kb.size, (n_resamples, Kb.size))
        boots = Kb[idx].sum(axis=1) / np.maximum(Ab[idx].sum(axis=1), 1e-300)
        lo, hi = (float(x) for x in np.quantile(boots, [0.025, 0.975]))
        out.update(ratio_to_bound=ratio, ratio_ci=[lo, hi], rejected=bool(lo > 1.0))
        if out["rejected"]:
            out["text"] = (f"the gap observation model is rejected: on the {out['saturated_share']:.0%} of the trials "
                           f"where the fitted p is 1 the data move {ratio:.3g} [{lo:.3g}, {hi:.3g}] times what "
                           "eq. min passes at p = 1 (the receiving shell's free fraction), so no law p <= 1 fits")
    if out["text"] is None and at:
        out["text"] = f"{len(at)} parameter(s) on a bound of the box ({', '.join(at[:4])}{', ...' if len(at) > 4 else ''})"
    return out


def _on_bound(lf: LawFit, k: str) -> bool:
    """Whether parameter ``k`` of a fit sits on a bound (the MLE at an edge of its box, a table cell at
    p = 0 or 1, or a side of the interval running into the box)."""
    v = lf.parameters[k]
    if lf.law == "table":
        return v >= 1.0 - TABLE_BOUND_TOL or v <= TABLE_BOUND_TOL
    if lf.law == "logistic":
        return v <= _LG_LO.get(k, -math.inf) + _fit._BOUND_TOL or v >= _LG_HI.get(k, math.inf) - _fit._BOUND_TOL
    if lf.law == "paper" and lf.detail is not None:
        return k in lf.detail.convergence.get("at_bound", [])
    return False


def _with_bound(lf: LawFit, transitions, dr, rho_max, seed) -> LawFit:
    import dataclasses

    return dataclasses.replace(lf, bound=bound_info(lf, transitions, dr=dr, rho_max=rho_max, seed=seed or 0))


def fit_law(name: str, transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap",
            seed=None, n_bootstrap: int = 0) -> LawFit:
    """Fit law ``name`` (:data:`LAWS`) with intervals (and ``n_bootstrap`` cluster resamples), and its
    :func:`bound_info`."""
    _check(name, observation)
    lf = LAWS[name].fit(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed,
                        n_bootstrap=n_bootstrap)
    return _with_bound(lf, transitions, dr, rho_max, seed)


# ---------------------------------------------------------------------------------------------
# model selection by held-out log-likelihood
# ---------------------------------------------------------------------------------------------

@dataclass
class LawSelection:
    """Result of :func:`select_law`: ``law`` the selected name (None when no law has all its
    parameters identified), ``reason`` in words, ``fits`` name -> LawFit on all rows, ``laws`` name ->
    {heldout_loglik_per_row, heldout_ci, heldout_folds, aic, all_identified, parameters}, ``best_heldout``
    the best held-out law regardless of identification, ``folds`` {kind, n_folds, rows}."""

    law: str | None
    reason: str
    fits: dict
    laws: dict
    best_heldout: str
    folds: dict

    @property
    def used(self) -> str:
        """The law to run the shell model with: the selected one, else the best held-out one."""
        return self.law or self.best_heldout

    def to_dict(self) -> dict:
        return {"law": self.law, "used": self.used, "reason": self.reason, "best_heldout": self.best_heldout,
                "folds": _jsonable(self.folds), "laws": _jsonable(self.laws)}


def fold_labels(d, n_folds: int) -> tuple[np.ndarray, str]:
    """Fold per kept row: whole runs (run index mod n_folds) when there are >= 2 runs, else
    ``n_folds`` contiguous time blocks of the distinct sample times."""
    if d.rows_run is not None and int(d.rows_run.max()) >= 1:
        n_runs = int(d.rows_run.max()) + 1
        return d.rows_run % min(n_folds, n_runs), "run"
    ut = np.unique(d.rows_t)
    nb = max(1, min(n_folds, ut.size))
    edges = ut[np.linspace(0, ut.size, nb + 1).astype(int)[1:-1]]
    return np.searchsorted(edges, d.rows_t, side="right"), "time_block"


def select_law(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap",
               laws=LAW_NAMES, n_folds: int = 5, seed=None, n_bootstrap: int = 0, progress=None) -> LawSelection:
    """Fit every law in ``laws`` on all rows (intervals) and on each training fold; the selected law is
    the best held-out log-likelihood per row among the laws whose parameters are all identified.

    Held-out log-likelihood per row: sum over folds of the held-out rows' binomial log-likelihood
    (constants included) / rows; its 95 % interval is a t interval over the folds' per-row values
    (weights = rows). Each fold's fit starts at the all-rows MLE (one start). ``n_bootstrap``
    cluster resamples go to every law's all-rows fit. ``progress(fraction, message)`` optional."""
    for name in laws:
        _check(name, observation)
    if not isinstance(n_folds, (int, np.integer)) or not 2 <= n_folds <= 100:
        raise ValueError(f"n_folds: {n_folds!r}; allowed: an integer in [2, 100]")
    progress = progress or (lambda f, m: None)
    d = _fit.prepare(transitions, dr=dr, rho_max=rho_max, observation=observation)
    fold, kind = fold_labels(d, n_folds)
    F = int(fold.max()) + 1
    if F < 2:
        raise ValueError("select_law: fewer than 2 folds (one sample time?); need at least 2 runs or 2 sample times")
    G = d.K.size
    idx = fold * G + d.group
    Kf = np.bincount(idx, weights=d.rows_k, minlength=F * G).reshape(F, G)
    Nf = np.bincount(idx, weights=d.rows_n, minlength=F * G).reshape(F, G)
    cst = np.bincount(fold, weights=_log_binom_const(d.rows_k, d.rows_n), minlength=F)
    rows = np.bincount(fold, minlength=F).astype(float)
    s = np.exp(d.logs)
    fits, table = {}, {}
    n_steps = len(laws) * (F + 1)
    step = 0
    for name in laws:
        law = LAWS[name]
        if name in ("logistic", "table"):
            fits[name] = law.fit(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed,
                                 n_bootstrap=n_bootstrap, d=d)
        else:
            fits[name] = law.fit(transitions, dr=dr, rho_max=rho_max, observation=observation, seed=seed,
                                 n_bootstrap=n_bootstrap)
        fits[name] = _with_bound(fits[name], transitions, dr, rho_max, seed)
        step += 1
        progress(step / n_steps, f"law {name}: fitted on all rows")
        lls = np.zeros(F)
        for f in range(F):
            Kt, Nt = d.K - Kf[f], d.N - Nf[f]
            # training folds are 1 - 1/F of the rows: started at the all-rows MLE (one start)
            state = law.fit_groups(d, Kt, Nt, start=fits[name])
            p = np.clip(law.group_p(d, state), HELDOUT_P_CLIP if name == "table" else 0.0,
                        1 - HELDOUT_P_CLIP if name == "table" else 1.0)
            P = p * s
            with np.errstate(divide="ignore", invalid="ignore"):
                k, n = Kf[f], Nf[f]
                a = np.where(k > 0, k * np.log(P), 0.0)
                b = np.where(n - k > 0, (n - k) * np.log1p(-P), 0.0)
            lls[f] = float(a.sum() + b.sum() + cst[f])
            step += 1
            progress(step / n_steps, f"law {name}: fold {f + 1} of {F}")
        per = lls / np.maximum(rows, 1)
        w = rows / rows.sum()
        mean = float(lls.sum() / rows.sum())
        se = float(math.sqrt(np.sum(w ** 2 * (per - mean) ** 2) * F / (F - 1)))
        tq = float(stats.t.ppf(0.975, F - 1))
        if not np.all(np.isfinite(lls)):
            ci = (None, None)
        else:
            ci = (mean - tq * se, mean + tq * se)
        lf = fits[name]
        table[name] = {"heldout_loglik_per_row": mean if math.isfinite(mean) else None,
                       "heldout_ci": list(ci), "heldout_folds": [float(x) for x in per],
                       "aic": lf.aic, "loglik": lf.loglik, "n_params": lf.n_params, "all_identified": lf.all_identified,
                       "corner": lf.corner, "bound": lf.bound, "tests": lf.tests, "parameters": {k: {"value": v, "ci": (None if lf.ci.get(k) is None
                                                                                else list(lf.ci[k])),
                                                               "identified": lf.identified.get(k, False)}
                                                           for k, v in lf.parameters.items()}}
    score = {n: (table[n]["heldout_loglik_per_row"] if table[n]["heldout_loglik_per_row"] is not None else -math.inf)
             for n in laws}
    best = max(laws, key=lambda n: score[n])
    # a law whose fit rejects its own observation model (the data need p > 1) is no candidate either
    ok = [n for n in laws if table[n]["all_identified"] and not fits[n].bound.get("rejected")]
    unident = {n: [k for k, v in fits[n].identified.items() if not v] for n in laws}

    def which(n):
        u = unident[n]
        if fits[n].bound.get("rejected"):
            r = fits[n].bound
            return (f"{n} (at p = 1 with the data {r['ratio_to_bound']:.3g} times over the bound: its observation "
                    "model is rejected)")
        return f"{n} ({len(u)} unidentified: {', '.join(u[:4])}{', ...' if len(u) > 4 else ''})"

    if ok:
        sel = max(ok, key=lambda n: score[n])
        reason = (f"{sel}: best held-out log-likelihood per row ({score[sel]:.5g}) among the laws with all "
                  f"parameters identified ({', '.join(ok)})")
        if sel != best:
            reason += f"; {best} is better held out ({score[best]:.5g}) but not identified"
        rest = [n for n in laws if n not in ok]
        if rest:
            reason += "; not a candidate: " + "; ".join(which(n) for n in rest)
    else:
        sel = None
        reason = ("no law has all its parameters identified (and its observation model not rejected): "
                  + "; ".join(which(n) for n in laws)
                  + f"; the best held-out law is {best} ({score[best]:.5g} per row)")
    return LawSelection(law=sel, reason=reason, fits=fits, laws=table, best_heldout=best,
                        folds={"kind": kind, "n_folds": F, "rows": [int(x) for x in rows]})


# ---------------------------------------------------------------------------------------------
# Markov test
# ---------------------------------------------------------------------------------------------

LAGS = ("exit", "inner")


def lagged_indicator(transitions: pd.DataFrame, lag: str = "exit") -> np.ndarray:
    """Per row, 1.0 if in the previous sample interval of the same run something happened, 0.0 if
    not, NaN for a run's first interval.

    ``lag="exit"``: the exit half-disc (shell 0) passed anyone (its row had moved > 0; no row = n = 0
    = nobody). ``lag="inner"``: the receiving shell j - 1 passed anyone on (its row at the
    previous sample had moved > 0)."""
    if lag not in LAGS:
        raise ValueError(f"lag: {lag!r}; allowed: one of {LAGS}")
    tr = transitions
    run = tr["run"].to_numpy() if "run" in tr.columns else np.zeros(len(tr), np.int64)
    run = pd.factorize(run)[0]
    t = tr["t"].to_numpy(float)
    shell = tr["shell"].to_numpy().astype(np.int64)
    active = (tr["moved"].to_numpy() > 0)
    if lag == "exit" and not (shell == 0).any():
        raise ValueError("lag='exit': the table has no exit half-disc rows (shell 0); use lag='inner'")
    # previous sample time per (run, t)
    keys = pd.DataFrame({"run": run, "t": t}).drop_duplicates().sort_values(["run", "t"])
    keys["t_prev"] = keys.groupby("run")["t"].shift(1)
    prev = pd.DataFrame({"run": run, "t": t}).merge(keys, on=["run", "t"], how="left")["t_prev"].to_numpy()
    want_shell = np.zeros_like(shell) if lag == "exit" else shell - 1
    act = pd.DataFrame({"run": run[active], "t": t[active], "shell": shell[active], "a": 1.0}).drop_duplicates(
        ["run", "t", "shell"])
    q = pd.DataFrame({"run": run, "t": prev, "shell": want_shell})
    z = np.array(q.merge(act, on=["run", "t", "shell"], how="left")["a"].fillna(0.0).to_numpy(), dtype=float)
    z[~np.isfinite(prev)] = np.nan
    if lag == "inner":
        z[shell < 1] = np.nan
    return z


@dataclass
class MarkovTest:
    """Likelihood-ratio test of the lagged indicator z: logit P-part eta -> eta + delta z.

    statistic = 2 (l1 - l0), df = 1, p_value (binomial) and p_value_quasi (statistic divided by the
    alternative's Pearson dispersion, the over-dispersion of consecutive samples); odds_ratio =
    e^delta with its 95 % profile interval; moving fractions with and without z; n_rows used."""

    law: str
    lag: str
    statistic: float
    df: int
    p_value: float
    p_value_quasi: float
    dispersion: float
    odds_ratio: float
    odds_ratio_ci: tuple
    n_rows: int
    n_lagged: int
    fraction_moved: dict
    note: str = ""

    def to_dict(self) -> dict:
        return _jsonable(self.__dict__)


def _paper_eta_jac(theta, d, z=None):
    b, e, g = theta[0], theta[1], theta[2]
    beta, eg = math.exp(b), math.exp(g)
    gm = 1.0 / d.r_min_over_dr + eg - d.inv_r
    l1 = d.logr + beta * d.logu
    l2 = e + np.log(gm)
    lx = np.logaddexp(l1, l2)
    w1, w2 = np.exp(l1 - lx), np.exp(l2 - lx)
    lu = np.where(np.isneginf(d.logu), 0.0, d.logu)
    cols = [w1 * beta * lu, w2, w2 * eg / gm]
    if z is not None:  # extra covariates, coefficients last in theta
        Z = z.reshape(z.shape[0], -1)
        lx = lx + Z @ theta[-Z.shape[1]:]
        cols.extend(Z.T)
    return lx, np.column_stack(cols)


def markov_test(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "gap",
                law: str = "paper", lag: str = "exit", adjust_gap: bool = False) -> MarkovTest:
    """Does a shell's moving fraction depend on the previous interval beyond rho and r?

    The law (``paper`` or ``logistic``) is refitted jointly with delta in logit p + delta z
    (:func:`lagged_indicator`: z = 1 if the exit half-disc passed anyone, ``lag="exit"``, or the
    receiving shell did, ``"inner"``, in the previous interval); the null is delta = 0. Rows of a
    run's first interval (no previous one) are left out of both fits.

    ``adjust_gap=True``: the moving fraction P itself is modelled, logit P = law's logit +
    kappa log(q_inner m) [+ delta z] (direct likelihood, the gap factor a covariate). Use it where
    the gap law saturates (p = 1: then p's logit has no room for delta, and a lag effect on P would
    be invisible); it needs ``density_inner`` like the gap model."""
    if law not in ("paper", "logistic"):
        raise ValueError(f"law: {law!r}; allowed: 'paper' or 'logistic' (a parametric law)")
    _check(law, observation)
    z_all = lagged_indicator(transitions, lag)
    ok = np.isfinite(z_all)
    if ok.sum() == 0:
        raise ValueError("markov_test: no row has a previous interval")
    sub = transitions.loc[ok].reset_index(drop=True)
    d = _fit.prepare(sub, dr=dr, rho_max=rho_max, observation="gap" if adjust_gap else observation,
                     extra=z_all[ok])
    cov = None
    if adjust_gap:
        import dataclasses

        cov = d.logs.copy()
        d = dataclasses.replace(d, logs=np.zeros_like(d.logs), log1ms=np.full_like(d.logs, -np.inf))
        observation = "direct+gap covariate"
    z = d.extra
    K, N = d.K, d.N
    zr = z[d.group]
    if np.all(zr == zr[0]):
        frac = {"z=1" if zr[0] else "z=0": float(d.rows_k.sum() / max(d.rows_n.sum(), 1)),
                "n_z1": int(d.rows_n[zr == 1].sum()), "n_z0": int(d.rows_n[zr == 0].sum())}
        return MarkovTest(law=law, lag=lag, statistic=math.nan, df=1, p_value=math.nan, p_value_quasi=math.nan,
                          dispersion=math.nan, odds_ratio=math.nan, odds_ratio_ci=(None, None),
                          n_rows=int(d.rows_n.size), n_lagged=int((zr == 1).sum()), fraction_moved=frac,
                          note=f"not testable: the lagged indicator ({lag}) is {int(zr[0])} in every interval "
                               + ("(the exit passed someone in every interval)" if zr[0] and lag == "exit" else ""))
    scale = max(1.0, float(N.sum()))
    if law == "paper":
        lo0, hi0 = _fit._LO.copy(), _fit._HI.copy()
        eta_jac = _paper_eta_jac
        starts0 = _fit._default_starts(d.r_min_over_dr)
    else:
        lg = LAWS["logistic"]
        _, lo0, hi0 = lg._bounds(d)
        eta_jac = lg.eta_jac
        starts0 = lg._starts(d, K, N, lg.names(d))

    Z0 = None if cov is None else cov[:, None]
    Z1 = z[:, None] if cov is None else np.column_stack([cov, z])
    if cov is not None:
        lo0, hi0 = np.append(lo0, -20.0), np.append(hi0, 20.0)
        starts0 = [list(x) + [1.0] for x in starts0]

    def make(with_z):
        def fg(th):
            eta, J = eta_jac(np.asarray(th, float), d, Z1 if with_z else Z0)
            ll, dl = _ll_eta(eta, d, K, N)
            if not np.isfinite(ll):
                return -1e300, np.zeros(J.shape[1])
            return ll / scale, (J.T @ dl) / scale
        return fg

    fg0, fg1 = make(False), make(True)
    th0, v0 = _maximise(fg0, starts0, lo0, hi0)
    lo1, hi1 = np.append(lo0, -20.0), np.append(hi0, 20.0)
    th1, v1 = _maximise(fg1, [np.append(th0, 0.0)], lo1, hi1)
    stat = max(0.0, 2.0 * (v1 - v0) * scale)
    eta1, _ = eta_jac(th1, d, Z1)
    disp = _dispersion_P(d, special.expit(eta1) * np.exp(d.logs), th1.size)
    ivs = _profile_ci(fg1, th1, v1, lo1, hi1, scale, only=(th1.size - 1,))
    dl_, dh_ = ivs[-1]
    frac = {"z=1": float(d.rows_k[zr == 1].sum() / max(d.rows_n[zr == 1].sum(), 1)),
            "z=0": float(d.rows_k[zr == 0].sum() / max(d.rows_n[zr == 0].sum(), 1)),
            "n_z1": int(d.rows_n[zr == 1].sum()), "n_z0": int(d.rows_n[zr == 0].sum())}
    return MarkovTest(law=law + (" + kappa log(q_inner m), direct" if cov is not None else ""), lag=lag,
                      statistic=float(stat), df=1, p_value=float(stats.chi2.sf(stat, 1)),
                      p_value_quasi=float(stats.chi2.sf(stat / disp, 1)) if disp > 1 else float(stats.chi2.sf(stat, 1)),
                      dispersion=float(disp), odds_ratio=float(math.exp(th1[-1])),
                      odds_ratio_ci=(None if dl_ is None else math.exp(dl_), None if dh_ is None else math.exp(dh_)),
                      n_rows=int(d.rows_n.size), n_lagged=int((zr == 1).sum()), fraction_moved=frac)
