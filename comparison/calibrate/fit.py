"""Binomial maximum-likelihood fit of the paper's p(rho, r) to shell transitions.

Model (Helbing et al. 2006, the equation defining p(rho, r) below eq. ``min``)::

    p(rho, r) = X / (1 + X),   X = (r/dr) (rho_max/rho - 1)^beta + eps (gamma - dr/r),   p := 0 if X <= 0.

Observation model. A row of a transitions table (``t, shell, r, n, moved, density`` and, for the
gap model, ``density_inner``) says that of the ``n`` particles in shell ``shell`` at time ``t``,
``moved`` were one shell further in at the next sample. Rows are treated as independent binomial
observations given the state (a partial likelihood: each factor conditions on the present
occupancies), ``moved ~ Binomial(n, P)``, with

- ``observation="direct"``: P = p(rho, r). Exact for the shell model's own draws
  (``continuum.shell_model.run(record_transitions=True)`` records the binomial k of N with
  probability p), an approximation for a discrete model (p then absorbs the receiving shell's
  free fraction).
- ``observation="gap"``: P = p(rho, r) * q_inner * m, the expected moving fraction of eq. ``min``:
  q_inner = 1 - rho_inner/rho_max (free fraction of the receiving shell, floored at half a free
  slot, 0.5/(rho_max A_inner), so a move into a shell counted full is possible) and the merging
  factor m = min(1, rho_max A_inner / n). Beyond the exit line (shell 1 into the exit half-disc is
  inside, the exit half-disc itself is excluded) there is no receiving shell. With p fitted
  this way the shell model run with the fitted p reproduces the same mean moving fraction.

Rows of shell 0 (the exit half-disc) are dropped: eq. ``eleven`` gives its outflow, not p.

Parametrisation (statistics notes §3): beta = e^b, eps = e^e, gamma = dr/r_min + e^g, so X > 0 and
p in (0, 1) for every row; r_min is the smallest radius in the data. A gamma at or below dr/r_min
(the innermost shell would clog completely at rho_max) is outside the fitted family and shows as an
open lower end of gamma's interval.

Speed: the log-likelihood depends on the rows only through K = sum(moved), N = sum(n) per distinct
(density, r, P-factor) group (sufficient statistics), computed exactly when there are at most
``max_groups`` distinct groups, else on fine bins (log(rho_max/rho - 1) in steps of 0.02, the gap
factor in steps of 1/1024, r exact; each bin evaluated at its n-weighted mean; measured on 1e6
synthetic rows: estimates move by < 5 % of their standard errors, tests/test_calibrate_fit.py). The
log-likelihood and its gradient are evaluated in log space (never overflow, never NaN).

Uncertainty: profile-likelihood intervals (brentq on 2 (l_hat - l_profile) = chi2_1(0.95)); an
interval side that reaches a parameter bound without crossing is open (``None``); a parameter is
identified only if both sides are closed and no more than a factor of 100 apart on its fitted scale
(:data:`MAX_LOG_SPAN`), otherwise it is reported as unidentified (its interval is still given). Pearson chi2/df measures over-dispersion (consecutive
samples share particles); ``ci_quasi`` scales the profile threshold by it; ``ci_bootstrap``
resamples whole runs (column ``run``) or, for a single run, contiguous time blocks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import optimize, special, stats

from comparison.calibrate import _kernels as _kern

__all__ = ["PFit", "fit_p", "p_model", "prepare", "PARAMS", "REQUIRED_COLUMNS", "OBSERVATIONS"]

PARAMS = ("beta", "gamma", "epsilon")
REQUIRED_COLUMNS = ("t", "shell", "r", "n", "moved", "density")
OBSERVATIONS = ("direct", "gap")
CHI2_95 = float(stats.chi2.ppf(0.95, 1))

# bounds of the transformed parameters (b, e, g): beta in [0.01, 50], eps and gamma - dr/r_min in [1e-8, 1e4]
_LO = np.array([math.log(0.01), math.log(1e-8), math.log(1e-8)])
_HI = np.array([math.log(50.0), math.log(1e4), math.log(1e4)])
_BOUND_TOL = 1e-3
LOGU_BIN = 0.02
GAP_BINS = 1024


def p_model(rho_over_rho_max, r_over_dr, *, beta: float, gamma: float, epsilon: float) -> np.ndarray:
    """The paper's p(rho, r) (numpy, any shapes): p = X/(1+X), p := 0 where X <= 0; rho >= rho_max
    is the jam limit X = eps (gamma - dr/r), as in :func:`continuum.shell_model.p_unobstructed`."""
    fill = np.asarray(rho_over_rho_max, dtype=float)
    rr = np.asarray(r_over_dr, dtype=float)
    u = np.maximum(1.0 / np.maximum(fill, 1e-300) - 1.0, 0.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        x = rr * u ** beta + epsilon * (gamma - 1.0 / rr)
        p = np.where(x > 0, x / (1.0 + x), 0.0)
        p = np.where(np.isinf(x), 1.0, p)
    return p


@dataclass(frozen=True)
class PFit:
    """Result of :func:`fit_p` (documented like a scipy.stats result).

    Attributes
    ----------
    beta, gamma, epsilon : float or None
        Maximum-likelihood estimates; ``None`` when the parameter is unidentified (its profile
        interval is open on both sides). The numbers are always in ``mle``.
    mle : dict
        The maximum-likelihood values of all three, identified or not.
    ci : dict name -> (lo, hi) or None
        95 % profile-likelihood interval; a side that reached a parameter bound without the
        profile dropping by chi2_1(0.95)/2 is ``None``; ``None`` for the whole entry when both are.
    identified : dict name -> bool
        Both sides of ``ci`` closed.
    ci_quasi : dict
        Profile intervals with the threshold multiplied by ``dispersion`` (quasi-likelihood), when
        ``dispersion`` > 1; else equal to ``ci``.
    ci_bootstrap : dict name -> (lo, hi) or None
        Percentile interval of the cluster bootstrap (``None`` entries if not run).
    se : dict name -> float or None
        Wald standard errors from the observed information (finite-difference Hessian), delta
        method to the natural scale; ``None`` if the Hessian is not positive definite.
    log_likelihood : float
        Maximised binomial log-likelihood, including the log binomial coefficients.
    n_obs : int
        Rows (transitions) used; ``n_trials`` the particles in them, ``n_moved`` the moves.
    dispersion : float
        Pearson chi2 / df over the informative rows (n P (1 - P) >= 1/4; see
        :func:`_dispersion`): 1 for binomial data, > 1 over-dispersed; NaN with fewer than 4 rows.
    n_groups : int
        Distinct sufficient-statistic groups; ``aggregation`` is ``"exact"`` or ``"binned"``.
    observation : str
        ``"direct"`` or ``"gap"`` (module docstring).
    dr, rho_max, r_min : float
        The units used (data units) and the smallest radius, which bounds gamma from below.
    n_dropped : dict
        Rows dropped: ``n_zero`` (n = 0), ``exit_cell`` (shell 0); ``above_rho_max`` counts
        densities clipped to rho_max.
    convergence : dict
        ``n_starts``, ``n_converged``, ``n_agree`` (starts ending within 1 log-likelihood unit of the best),
        ``message``, ``grad_norm``, ``at_bound`` (parameters at a bound).
    bootstrap : dict
        ``n_resamples``, ``n_clusters``, ``cluster`` (``"run"`` or ``"time_block"``), ``n_failed``.
    notes : list of str
        Warnings about the intervals, e.g. a parameter estimated on a bound: the other parameters'
        profile intervals are then conditional on that bound and too narrow (measured:
        docs/calibration.md, coverage of eps on the shell model's own draws).
    """

    beta: float | None
    gamma: float | None
    epsilon: float | None
    mle: dict
    ci: dict
    identified: dict
    ci_quasi: dict
    ci_bootstrap: dict
    se: dict
    log_likelihood: float
    n_obs: int
    n_trials: int
    n_moved: int
    dispersion: float
    n_groups: int
    aggregation: str
    observation: str
    dr: float
    rho_max: float
    r_min: float
    n_dropped: dict = field(default_factory=dict)
    convergence: dict = field(default_factory=dict)
    bootstrap: dict = field(default_factory=dict)
    notes: tuple = ()

    def p(self, rho, r) -> np.ndarray:
        """Fitted p(rho, r) in data units (MLE values)."""
        return p_model(np.asarray(rho, float) / self.rho_max, np.asarray(r, float) / self.dr, **self.mle)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (stable names; tuples become lists, None stays None)."""
        def iv(d):
            return {k: (None if v is None else [None if x is None else float(x) for x in v]) for k, v in d.items()}
        return {
            "beta": self.beta, "gamma": self.gamma, "epsilon": self.epsilon,
            "mle": {k: float(v) for k, v in self.mle.items()},
            "ci": iv(self.ci), "ci_quasi": iv(self.ci_quasi), "ci_bootstrap": iv(self.ci_bootstrap),
            "identified": dict(self.identified), "se": dict(self.se),
            "log_likelihood": self.log_likelihood, "n_obs": self.n_obs, "n_trials": self.n_trials,
            "n_moved": self.n_moved, "dispersion": self.dispersion, "n_groups": self.n_groups,
            "aggregation": self.aggregation, "observation": self.observation, "dr": self.dr,
            "rho_max": self.rho_max, "r_min": self.r_min, "n_dropped": dict(self.n_dropped),
            "convergence": dict(self.convergence), "bootstrap": dict(self.bootstrap), "notes": list(self.notes),
        }

    def describe(self, name: str) -> str:
        """One-line text for a parameter: 'value [lo, hi]' or 'unidentified (...)'."""
        v, c = self.mle[name], self.ci[name]
        fmt = lambda x: "open" if x is None else f"{x:.4g}"  # noqa: E731
        if c is None:
            return f"unidentified (MLE {v:.3g}, flat profile)"
        if not self.identified[name]:
            return f"not pinned down: [{fmt(c[0])}, {fmt(c[1])}] (MLE {v:.3g})"
        return f"{v:.4g} [{fmt(c[0])}, {fmt(c[1])}]"


# ---------------------------------------------------------------------------------------------
# data preparation: validation and sufficient statistics
# ---------------------------------------------------------------------------------------------

@dataclass
class _Data:
    logr: np.ndarray      # log(r/dr) per group
    inv_r: np.ndarray     # dr/r per group
    logu: np.ndarray      # log(rho_max/rho - 1) per group (-inf at rho_max)
    logs: np.ndarray      # log of the observation factor (0 for direct)
    log1ms: np.ndarray    # log(1 - factor) (-inf for direct)
    K: np.ndarray         # moved per group
    N: np.ndarray         # trials per group
    r_min_over_dr: float
    group: np.ndarray     # group index per row (for the bootstrap and dispersion)
    rows_k: np.ndarray
    rows_n: np.ndarray
    log_binom: float
    aggregation: str
    dropped: dict
    cluster: np.ndarray
    cluster_kind: str
    rows_t: np.ndarray | None = None    # t per kept row (folds of comparison.calibrate.laws)
    rows_run: np.ndarray | None = None  # run index per kept row (factorized), None for one run
    extra: np.ndarray | None = None     # the optional extra grouping key per group (Markov test)
    keep: np.ndarray | None = None      # which input rows were kept (n >= 1, shell >= 1)


def _col(df: pd.DataFrame, name: str) -> np.ndarray:
    a = df[name].to_numpy()
    if not np.issubdtype(a.dtype, np.number) and a.dtype != bool:
        raise ValueError(f"transitions: column {name!r} must be numeric, got dtype {a.dtype}")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        bad = int((~np.isfinite(a)).sum())
        raise ValueError(f"transitions: column {name!r} has {bad} non-finite values; allowed: finite numbers")
    return a


def prepare(transitions: pd.DataFrame, *, dr: float, rho_max: float, observation: str = "direct",
            above_rho_max: str = "clip", max_groups: int = 20_000, n_blocks: int = 20,
            extra: np.ndarray | None = None) -> _Data:
    """Validate a transitions table and reduce it to sufficient statistics (see :func:`fit_p`).

    ``extra``: an optional numeric array, one value per row of ``transitions``, used as a further
    grouping key (kept per group in ``_Data.extra``; the Markov test of comparison.calibrate.laws)."""
    if not isinstance(transitions, pd.DataFrame):
        raise ValueError(f"transitions: expected a pandas DataFrame, got {type(transitions).__name__}")
    for name, v in (("dr", dr), ("rho_max", rho_max)):
        if not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name}: {v!r}; allowed: a finite number > 0")
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation: {observation!r}; allowed: one of {OBSERVATIONS}")
    if above_rho_max not in ("clip", "error"):
        raise ValueError(f"above_rho_max: {above_rho_max!r}; allowed: 'clip' or 'error'")
    need = REQUIRED_COLUMNS + (("density_inner",) if observation == "gap" else ())
    missing = [c for c in need if c not in transitions.columns]
    if missing:
        raise ValueError(f"transitions: missing columns {missing}; expected at least {list(need)}")
    if len(transitions) == 0:
        raise ValueError("transitions: empty table; need at least one row with n >= 1")
    n = _col(transitions, "n")
    k = _col(transitions, "moved")
    shell = _col(transitions, "shell")
    if np.any(n < 0) or np.any(n != np.round(n)) or np.any(k != np.round(k)):
        raise ValueError("transitions: 'n' and 'moved' must be non-negative integers")
    if np.any(k < 0) or np.any(k > n):
        bad = int(((k < 0) | (k > n)).sum())
        raise ValueError(f"transitions: {bad} rows with moved outside [0, n]; allowed: 0 <= moved <= n")
    keep = (n >= 1) & (shell >= 1)
    dropped = {"n_zero": int((n < 1).sum()), "exit_cell": int(((shell < 1) & (n >= 1)).sum())}
    if not keep.any():
        raise ValueError("transitions: no rows with n >= 1 outside the exit half-disc (shell >= 1); "
                         "p(rho, r) is fitted on shells 1, 2, ...")
    df = transitions.loc[keep]
    n, k = n[keep], k[keep]
    if extra is not None:
        extra = np.asarray(extra, float)
        if extra.shape != (len(transitions),) or not np.all(np.isfinite(extra)):
            raise ValueError(f"extra: expected {len(transitions)} finite values (one per row)")
        z = extra[keep]
    else:
        z = np.zeros(n.size)
    r = _col(df, "r")
    rho = _col(df, "density")
    if np.any(r <= 0):
        raise ValueError("transitions: column 'r' must be > 0 for shells >= 1")
    if np.any(rho <= 0):
        raise ValueError(f"transitions: {int((rho <= 0).sum())} rows with n >= 1 and density <= 0; "
                         "allowed: density in (0, rho_max]")
    above = rho > rho_max * (1 + 1e-12)
    if above.any() and above_rho_max == "error":
        raise ValueError(f"transitions: {int(above.sum())} rows with density > rho_max = {rho_max:g} "
                         f"(max {rho.max():.4g}); allowed: density in (0, rho_max], or above_rho_max='clip'")
    dropped["above_rho_max"] = int(above.sum())
    fill = np.minimum(rho / rho_max, 1.0)
    if np.all(k == n):
        raise ValueError("transitions: every particle moved (moved == n in every row): p = 1 everywhere, "
                         "so beta, gamma, epsilon are not determined (the MLE is at infinity)")
    if np.all(k == 0):
        raise ValueError("transitions: no particle moved in any row: p = 0 is outside the model's range "
                         "for rho < rho_max (p -> 1 as rho -> 0), nothing to fit")

    if observation == "gap":
        factor = _gap_factor(df, n, rho_max)
    else:
        factor = np.ones_like(n)

    # cluster labels for the bootstrap: whole runs, else contiguous time blocks
    t = _col(df, "t")
    run_rows = None
    if "run" in df.columns and df["run"].nunique() >= 2:
        cluster = pd.factorize(df["run"])[0]
        run_rows = cluster
        kind = "run"
    else:
        ut = np.unique(t)
        nb = max(1, min(n_blocks, ut.size))
        edges = ut[np.linspace(0, ut.size, nb + 1).astype(int)[1:-1]]
        cluster = np.searchsorted(edges, t, side="right")
        kind = "time_block"

    keys = pd.DataFrame({"fill": fill, "r": r, "s": factor, "z": z})
    group = keys.groupby(["fill", "r", "s", "z"], sort=False).ngroup().to_numpy()
    aggregation = "exact"
    if group.max() + 1 > max_groups:
        # bins of width LOGU_BIN in log u = log(rho_max/rho - 1) (the variable p depends on through
        # u^beta; rho = rho_max is its own bin), r exact, the gap factor in steps of 1/GAP_BINS;
        # each bin is evaluated at its n-weighted mean log u and factor
        with np.errstate(divide="ignore"):
            lu_row = np.where(fill >= 1.0, -np.inf, np.log(np.maximum(1.0 / fill - 1.0, 1e-300)))
        ub = np.where(np.isneginf(lu_row), -1, np.floor((np.clip(lu_row, -30.0, 30.0) + 30.0) / LOGU_BIN)).astype(np.int64)
        keys = pd.DataFrame({"ub": ub, "r": r,
                             "sb": np.minimum((factor * GAP_BINS).astype(np.int64), GAP_BINS - 1), "z": z})
        group = keys.groupby(["ub", "r", "sb", "z"], sort=False).ngroup().to_numpy()
        aggregation = "binned"
    G = int(group.max()) + 1
    N = np.bincount(group, weights=n, minlength=G)
    K = np.bincount(group, weights=k, minlength=G)
    rg = np.zeros(G)
    rg[group] = r
    zg = np.zeros(G)
    zg[group] = z
    if aggregation == "exact":
        sg = np.ones(G)
        fg = np.zeros(G)
        fg[group] = fill
        sg[group] = factor
        with np.errstate(divide="ignore"):
            logu = np.where(fg >= 1.0, -np.inf, np.log(np.maximum(1.0 / fg - 1.0, 0.0)))
    else:
        jam = np.zeros(G, bool)
        jam[group[np.isneginf(lu_row)]] = True
        lu_fin = np.where(np.isneginf(lu_row), 0.0, lu_row)
        logu = np.where(jam, -np.inf, np.bincount(group, weights=n * lu_fin, minlength=G) / N)
        sg = np.bincount(group, weights=n * factor, minlength=G) / N
    with np.errstate(divide="ignore"):
        logs = np.log(sg)
        log1ms = np.where(sg >= 1.0, -np.inf, np.log1p(-np.minimum(sg, 1.0)))
    log_binom = float(np.sum(special.gammaln(n + 1) - special.gammaln(k + 1) - special.gammaln(n - k + 1)))
    return _Data(logr=np.log(rg / dr), inv_r=dr / rg, logu=logu, logs=logs, log1ms=log1ms, K=K, N=N,
                 r_min_over_dr=float(r.min() / dr), group=group, rows_k=k, rows_n=n, log_binom=log_binom,
                 aggregation=aggregation, dropped=dropped, cluster=cluster, cluster_kind=kind, rows_t=t,
                 rows_run=run_rows, extra=zg, keep=keep)


def time_blocks(t: np.ndarray, n_blocks: int) -> np.ndarray:
    """Contiguous time-block index of every row (equal counts of distinct times per block): the
    clusters of the block bootstraps (consecutive samples share particles)."""
    u = np.unique(t)
    edges = u[np.linspace(0, u.size, n_blocks + 1).astype(int)[1:-1]] if u.size > n_blocks else u[1:]
    return np.searchsorted(edges, t, side="right")


def _gap_factor(df: pd.DataFrame, n: np.ndarray, rho_max: float) -> np.ndarray:
    """q_inner * m of the gap observation model (module docstring), per row, in (0, 1]."""
    rho_in = _col(df, "density_inner")
    shell = df["shell"].to_numpy().astype(np.int64)
    if "area_inner" in df.columns:
        a_in = _col(df, "area_inner")
    elif "n_inner" in df.columns:
        n_in = _col(df, "n_inner")
        with np.errstate(divide="ignore", invalid="ignore"):
            a_row = np.where((n_in > 0) & (rho_in > 0), n_in / rho_in, np.nan)
        per_shell = pd.Series(a_row).groupby(shell).median()
        a_in = per_shell.reindex(shell).to_numpy()
        if np.any(~np.isfinite(a_in)):
            # a receiving shell never occupied: its area is not in the table; no merge limit there
            a_in = np.where(np.isfinite(a_in), a_in, np.inf)
    else:
        raise ValueError("transitions: observation='gap' needs 'n_inner' (or 'area_inner') besides "
                         "'density_inner' to know the receiving shell's area")
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(np.isfinite(a_in), 0.5 / (rho_max * a_in), 0.0)
        q = np.clip(1.0 - rho_in / rho_max, np.minimum(floor, 1.0), 1.0)
        m = np.where(np.isfinite(a_in), np.minimum(1.0, rho_max * a_in / n), 1.0)
    return np.clip(q * m, 1e-12, 1.0)


# ---------------------------------------------------------------------------------------------
# likelihood (log space, analytic gradient)
# ---------------------------------------------------------------------------------------------

def _softplus(x):
    return np.logaddexp(0.0, x)


def _sigmoid(x):
    return special.expit(x)


def _natural(theta, r_min_over_dr):
    b, e, g = theta
    return math.exp(b), 1.0 / r_min_over_dr + math.exp(g), math.exp(e)


def _loglik_numpy(theta, d: _Data, K=None, N=None):
    """Reference numpy version of :func:`_loglik` (tests compare the compiled kernel with it)."""
    K = d.K if K is None else K
    N = d.N if N is None else N
    b, e, g = theta
    beta, eg = math.exp(b), math.exp(g)
    gam_minus = 1.0 / d.r_min_over_dr + eg - d.inv_r          # gamma - dr/r >= e^g > 0
    l1 = d.logr + beta * d.logu                               # log X1 (-inf at rho_max)
    l2 = e + np.log(gam_minus)                                # log X2
    lx = np.logaddexp(l1, l2)
    M = N - K
    logp = -_softplus(-lx)
    direct = np.isneginf(d.log1ms)
    with np.errstate(invalid="ignore"):
        lom = np.where(direct, -_softplus(lx), _softplus(lx + d.log1ms) - _softplus(lx))
    ll = float(np.sum(K * (logp + d.logs)) + np.sum(M * lom))
    p = _sigmoid(lx)
    with np.errstate(invalid="ignore"):
        dl_dlx = K * (1.0 - p) + M * (np.where(direct, 0.0, _sigmoid(lx + d.log1ms)) - p)
    w1 = np.exp(l1 - lx)
    w2 = np.exp(l2 - lx)
    dlu = np.where(np.isneginf(d.logu), 0.0, d.logu)
    return ll, np.array([np.sum(dl_dlx * w1 * beta * dlu), np.sum(dl_dlx * w2),
                         np.sum(dl_dlx * w2 * eg / gam_minus)])


def _loglik(theta, d: _Data, K=None, N=None):
    """(log-likelihood without the binomial constant, gradient in (b, e, g)): compiled kernel.

    l = sum_groups K log(P) + (N - K) log(1 - P), P = s X/(1+X), evaluated as log X =
    logaddexp(log X1, log X2) with X1 = (r/dr) u^beta, X2 = eps (gamma - dr/r), u = rho_max/rho - 1.
    """
    K = d.K if K is None else K
    N = d.N if N is None else N
    grad = np.empty(3)
    ll = _kern.loglik_grad(float(theta[0]), float(theta[1]), float(theta[2]), 1.0 / d.r_min_over_dr,
                           d.logr, d.inv_r, d.logu, d.logs, d.log1ms, K, N, grad)
    return ll, grad


def _minimise(fun_grad, x0, bounds, ftol=1e-9):
    return optimize.minimize(fun_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                             options={"ftol": ftol, "gtol": 1e-7, "maxiter": 500, "maxls": 50})


def _newton(fg, x0, lo, hi, *, max_iter: int = 60):
    """Maximise ``fg(x) -> (value, gradient)`` on the box [lo, hi] by damped Newton steps.

    Finite-difference Hessian of the analytic gradient, Levenberg damping when it is not negative
    definite, backtracking line search, and an active set for coordinates held at a bound. From a
    warm start it needs a few iterations, far fewer function calls than L-BFGS-B for these 2-3
    parameter problems. Returns (x, value, converged).
    """
    x = np.clip(np.asarray(x0, float), lo, hi)
    val, g = fg(x)
    h = 1e-5
    for _ in range(max_iter):
        free = ~(((x <= lo + 1e-12) & (g < 0)) | ((x >= hi - 1e-12) & (g > 0)))
        if not free.any():
            return x, val, True
        idx = np.flatnonzero(free)
        H = np.zeros((idx.size, idx.size))
        for a, i in enumerate(idx):
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            H[a] = (fg(xp)[1][idx] - fg(xm)[1][idx]) / (2 * h)
        H = 0.5 * (H + H.T)
        gf = g[idx]
        lam = 0.0
        step = None
        for _ in range(40):
            Hl = H - lam * np.eye(idx.size)
            try:
                np.linalg.cholesky(-Hl)
                step = np.linalg.solve(-Hl, gf)
                break
            except np.linalg.LinAlgError:
                lam = 10 * lam if lam else 1e-8 * max(1.0, float(np.abs(H).max()))
        if step is None:
            step = gf / max(1e-300, float(np.linalg.norm(gf)))
        full = np.zeros_like(x)
        full[idx] = step
        t = 1.0
        for _ in range(50):
            xn = np.clip(x + t * full, lo, hi)
            vn, gn = fg(xn)
            if np.isfinite(vn) and vn >= val:
                break
            t *= 0.5
        else:
            return x, val, True   # no ascent direction left: at the optimum to rounding
        moved = float(np.max(np.abs(xn - x)))
        gain = vn - val
        x, val, g = xn, vn, gn
        if moved < 1e-9 or gain < 1e-15:
            return x, val, True
    return x, val, False


def _fit_theta(d: _Data, starts, K=None, N=None, polish_only: bool = False):
    """Best of several starts: L-BFGS-B from each, Newton polish of the best.

    Returns (theta, ll, results, scale); ``results`` are the starts' scipy results (empty when
    ``polish_only``: Newton from the single start, e.g. a bootstrap replicate started at the MLE).
    The objective is the log-likelihood per trial (scale = trials), so tolerances do not depend on
    the table's size.
    """
    scale = max(1.0, float(np.sum(d.N if N is None else N)))

    def f(th):
        ll, g = _loglik(th, d, K, N)
        return -ll / scale, -g / scale

    def fg(th):
        ll, g = _loglik(th, d, K, N)
        return ll / scale, g / scale

    results = []
    if polish_only:
        best_x = np.asarray(starts[0], float)
    else:
        bounds = list(zip(_LO, _HI))
        for x0 in starts:
            results.append(_minimise(f, np.clip(np.asarray(x0, float), _LO, _HI), bounds))
        best_x = min(results, key=lambda r: r.fun).x
    x, val, _ = _newton(fg, best_x, _LO, _HI)
    return x, val * scale, results, scale


def _default_starts(r_min_over_dr):
    starts = []
    for beta in (0.7, 2.0, 5.0):
        for eps, gm in ((1e-3, 1.0), (0.05, 0.05)):
            starts.append([math.log(beta), math.log(eps), math.log(gm)])
    return starts


# ---------------------------------------------------------------------------------------------
# profile likelihood
# ---------------------------------------------------------------------------------------------

def _profile_fn(d: _Data, j: int, theta_hat, scale):
    """l_p(v): the log-likelihood maximised over the other two transformed parameters at theta_j = v
    (Newton from the previous point's nuisance values and from the MLE's; the better one)."""
    others = [i for i in range(3) if i != j]
    hat_o = np.asarray(theta_hat, float)[others]
    state = {"x": hat_o.copy()}

    def lp(v):
        def fg(x):
            th = np.empty(3)
            th[j] = v
            th[others] = x
            ll, g = _loglik(th, d)
            return ll / scale, g[others] / scale

        best = _newton(fg, state["x"], _LO[others], _HI[others])
        if not np.allclose(state["x"], hat_o):
            alt = _newton(fg, hat_o, _LO[others], _HI[others])
            if alt[1] > best[1]:
                best = alt
        state["x"] = best[0]
        return best[1] * scale

    return lp


def _profile_side(lp, v_hat, ll_hat, threshold, lo, hi, direction, step0):
    """Where the profile drops by threshold/2 on one side; None if it reaches the bound first."""
    target = ll_hat - threshold / 2.0
    edge = hi if direction > 0 else lo
    if abs(edge - v_hat) < _BOUND_TOL:
        return None
    inside, step = v_hat, step0
    for _ in range(16):
        v = v_hat + direction * step
        if (direction > 0 and v >= edge) or (direction < 0 and v <= edge):
            v = edge
        val = lp(v)
        if val < target:
            return optimize.brentq(lambda x: lp(x) - target, min(inside, v), max(inside, v), xtol=1e-4)
        if v == edge:
            return None
        inside, step = v, step * 2.0
    return None


def _to_natural(j, v, r_min_over_dr):
    if v is None:
        return None
    if j == 0:
        return math.exp(v)
    if j == 1:
        return math.exp(v)      # epsilon
    return 1.0 / r_min_over_dr + math.exp(v)


#: Widest 95 % interval, on the fitted scale (log beta, log eps, log(gamma - dr/r_min)), of a
#: parameter reported as identified: ln 100, i.e. known to within a factor of 100.
MAX_LOG_SPAN = math.log(100.0)

# internal order (b, e, g) -> names
_ORDER = ("beta", "epsilon", "gamma")


def _profile_intervals(d, theta_hat, ll_hat, scale, se_t, threshold):
    ci, ident = {}, {}
    for j, name in enumerate(_ORDER):
        lp = _profile_fn(d, j, theta_hat, scale)
        step0 = float(np.clip(se_t[j] if se_t is not None and np.isfinite(se_t[j]) else 0.1, 0.01, 1.0))
        lo = _profile_side(lp, theta_hat[j], ll_hat, threshold, _LO[j], _HI[j], -1, step0)
        hi = _profile_side(lp, theta_hat[j], ll_hat, threshold, _LO[j], _HI[j], +1, step0)
        lo_n, hi_n = _to_natural(j, lo, d.r_min_over_dr), _to_natural(j, hi, d.r_min_over_dr)
        ci[name] = None if (lo_n is None and hi_n is None) else (lo_n, hi_n)
        # pinned down = both sides closed and within MAX_LOG_SPAN (a factor of 100) of each other
        # on the fitted (log) scale: a "closed" interval over seven decades determines nothing
        ident[name] = lo_n is not None and hi_n is not None and (hi - lo) <= MAX_LOG_SPAN
    return ci, ident


def _hessian(d, theta, scale):
    h = 1e-4
    H = np.zeros((3, 3))
    for i in range(3):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        H[i] = (_loglik(tp, d)[1] - _loglik(tm, d)[1]) / (2 * h)
    return 0.5 * (H + H.T)


# ---------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------

def fit_p(transitions: pd.DataFrame, *, dr: float, rho_max: float, seed=None, observation: str = "direct",
          n_bootstrap: int = 0, above_rho_max: str = "clip", profile: bool = True,
          max_groups: int = 20_000, n_blocks: int = 20, starts=None) -> PFit:
    """Fit beta, gamma, epsilon of p(rho, r) by binomial maximum likelihood (module docstring).

    Parameters
    ----------
    transitions : DataFrame with at least ``t, shell, r, n, moved, density`` (data units; the
        ``gap`` observation model also needs ``density_inner`` and ``n_inner`` or ``area_inner``;
        an optional ``run`` column defines the bootstrap clusters).
    dr : shell thickness Delta r (data units), > 0.
    rho_max : maximum density (data units), > 0; densities above it are the jam limit (clipped,
        counted in ``n_dropped["above_rho_max"]``) unless ``above_rho_max="error"``.
    seed : seed of the bootstrap (int or SeedSequence); the fit itself is deterministic.
    observation : ``"direct"`` (P = p) or ``"gap"`` (P = p q_inner m).
    n_bootstrap : cluster-bootstrap resamples (0 = none).
    profile : compute profile-likelihood intervals (the slow part).
    max_groups : above this many distinct (density, r, factor) groups the statistics are binned.
    n_blocks : time blocks of the bootstrap for a single run.
    starts : optional list of (beta, epsilon, gamma - dr/r_min) starting points.

    Raises
    ------
    ValueError
        Bad table or units (named column or argument, allowed range), an empty table, moved > n,
        density <= 0, all or none of the particles moving, or every start failing.
    """
    if not isinstance(n_bootstrap, (int, np.integer)) or not 0 <= n_bootstrap <= 100_000:
        raise ValueError(f"n_bootstrap: {n_bootstrap!r}; allowed: an integer in [0, 100000]")
    d = prepare(transitions, dr=dr, rho_max=rho_max, observation=observation, above_rho_max=above_rho_max,
                max_groups=max_groups, n_blocks=n_blocks)
    st = _default_starts(d.r_min_over_dr) if starts is None else [
        [math.log(b), math.log(e), math.log(g)] for b, e, g in starts]
    theta, ll, results, scale = _fit_theta(d, st)
    if not np.isfinite(ll):
        raise ValueError("fit_p: every optimiser start failed (non-finite log-likelihood); check the table")
    converged = [r for r in results if r.success]
    best_ll = ll
    # starts whose (unpolished) optimum is within 1 log-likelihood unit of the best: the same peak
    agree = sum(1 for r in results if -r.fun * scale > best_ll - 1.0)
    _, grad = _loglik(theta, d)
    at_bound = [_ORDER[j] for j in range(3) if theta[j] - _LO[j] < _BOUND_TOL or _HI[j] - theta[j] < _BOUND_TOL]

    # Wald SEs from the observed information
    se_t = None
    se = {name: None for name in PARAMS}
    try:
        H = _hessian(d, theta, scale)
        cov = np.linalg.inv(-H)
        if np.all(np.linalg.eigvalsh(-H) > 0) and np.all(np.diag(cov) > 0):
            se_t = np.sqrt(np.diag(cov))
            beta, gamma, eps = _natural(theta, d.r_min_over_dr)
            se = {"beta": float(beta * se_t[0]), "epsilon": float(eps * se_t[1]),
                  "gamma": float(math.exp(theta[2]) * se_t[2])}
    except np.linalg.LinAlgError:
        pass

    beta, gamma, eps = _natural(theta, d.r_min_over_dr)
    mle = {"beta": beta, "gamma": gamma, "epsilon": eps}

    disp = _dispersion(d, theta)
    if profile:
        ci, ident = _profile_intervals(d, theta, ll, scale, se_t, CHI2_95)
        if disp > 1.0:
            ci_q, _ = _profile_intervals(d, theta, ll, scale, se_t, CHI2_95 * disp)
        else:
            ci_q = dict(ci)
    else:
        ci = {n: None for n in PARAMS}
        ident = {n: False for n in PARAMS}
        ci_q = dict(ci)
    for name in at_bound:
        # an estimate on a bound cannot have both interval sides inside the parameter range
        ident[name] = False

    notes = []
    # gamma within 10 % of its lower bound dr/r_min counts as next to it (the shell-model misses had
    # gamma-hat = dr/r_min and 1.07 dr/r_min)
    near = [n for n in at_bound] + (["gamma"] if "gamma" not in at_bound and theta[2] < math.log(0.1 / d.r_min_over_dr)
                                    else [])
    if near:
        notes.append(f"{', '.join(near)} on or next to a bound: the other parameters' profile intervals are "
                     "conditional on it and too narrow (on the shell model's own draws eps covered 0.85 instead of "
                     "0.95, all misses with gamma at dr/r_min); quote the bootstrap interval")
    ci_b, boot = _bootstrap(d, theta, n_bootstrap, seed)
    return PFit(
        beta=beta if ident["beta"] else None, gamma=gamma if ident["gamma"] else None,
        epsilon=eps if ident["epsilon"] else None, mle=mle, ci=ci, identified=ident, ci_quasi=ci_q,
        ci_bootstrap=ci_b, se=se, log_likelihood=float(ll + d.log_binom), n_obs=int(d.rows_n.size),
        n_trials=int(d.rows_n.sum()), n_moved=int(d.rows_k.sum()), dispersion=disp,
        n_groups=int(d.K.size), aggregation=d.aggregation, observation=observation, dr=float(dr),
        rho_max=float(rho_max), r_min=float(d.r_min_over_dr * dr), n_dropped=d.dropped,
        convergence={"n_starts": len(results), "n_converged": len(converged), "n_agree": agree,
                     "message": str(min(results, key=lambda r: r.fun).message),
                     "grad_norm": float(np.linalg.norm(grad) / scale), "at_bound": at_bound},
        bootstrap=boot, notes=tuple(notes))


def _group_p(d: _Data, theta) -> np.ndarray:
    b, e, g = theta
    beta = math.exp(b)
    gam_minus = 1.0 / d.r_min_over_dr + math.exp(g) - d.inv_r
    lx = np.logaddexp(d.logr + beta * d.logu, e + np.log(gam_minus))
    return _sigmoid(lx) * np.exp(d.logs)


def _dispersion(d: _Data, theta) -> float:
    """Pearson chi2/df, sum (k - n P)^2 / (n P (1 - P)) / (rows - 3), over the informative rows.

    Informative = binomial variance n P (1 - P) >= 1/4. Rows with
    P within 1/n of 0 or 1 (e.g. the nearly empty far shells, P ~ 1 - 1e-6) have Pearson residuals
    whose variance is 1 only through rare huge values, so a sample of them gives chi2/df << 1
    (measured: 0.03 on the shell model's own binomial draws) and would hide over-dispersion.
    """
    P = _group_p(d, theta)[d.group]
    mean_k = d.rows_n * P
    var = mean_k * (1.0 - P)
    ok = var >= 0.25
    if ok.sum() < 10:
        ok = var > 1e-300
    chi2 = float(np.sum((d.rows_k[ok] - mean_k[ok]) ** 2 / var[ok]))
    df = int(ok.sum()) - 3
    return chi2 / df if df > 0 else math.nan


def _bootstrap(d: _Data, theta, n_boot: int, seed):
    empty = {n: None for n in PARAMS}
    n_cl = int(d.cluster.max()) + 1
    info = {"n_resamples": int(n_boot), "n_clusters": n_cl, "cluster": d.cluster_kind, "n_failed": 0}
    if n_boot == 0:
        return empty, info
    if n_cl < 2:
        info["n_failed"] = n_boot
        return empty, info
    G = d.K.size
    idx = d.cluster * G + d.group
    Kc = np.bincount(idx, weights=d.rows_k, minlength=n_cl * G).reshape(n_cl, G)
    Nc = np.bincount(idx, weights=d.rows_n, minlength=n_cl * G).reshape(n_cl, G)
    rng = np.random.default_rng(seed)
    draws, failed = [], 0
    for _ in range(n_boot):
        w = np.bincount(rng.integers(0, n_cl, n_cl), minlength=n_cl).astype(float)
        K, N = w @ Kc, w @ Nc
        if K.sum() in (0.0, N.sum()):
            failed += 1
            continue
        th, ll, _, _ = _fit_theta(d, [theta], K, N, polish_only=True)
        if not np.isfinite(ll):
            failed += 1
            continue
        draws.append(_natural(th, d.r_min_over_dr))
    info["n_failed"] = failed
    if len(draws) < 10:
        return empty, info
    a = np.array(draws)  # columns beta, gamma, eps
    out = {}
    for col, name in enumerate(("beta", "gamma", "epsilon")):
        out[name] = (float(np.quantile(a[:, col], 0.025)), float(np.quantile(a[:, col], 0.975)))
    return out, info
