"""Units and escape law fitted together (issue 23, item 3): the model's free speed and rho_max are
parameters, not assumptions.

The paper's shell model moves particles one shell per step dt = dr / v0 (eq. ``min``) and lets the
exit half-disc empty at its own speed (eq. ``eleven``). Measuring v0 as the exit speed and rho_max as
the pile's bulk density makes the gap observation model reject a silo's moves (a shell passes 4-11
times what p <= 1 allows: ``crossval.gap_capacity_test``): the bulk flows at rho ~ rho_max, at a
speed that continuity sets, not the exit's. Here both are fitted with the law:

- ``lam`` = v0 / v_exit >= 1: the model's free speed in units of the record's (one sampling
  interval dt = dr / v_exit holds lam substeps of eq. ``min``); lam = 1 is the measured value;
- ``rho_fac`` = rho_max / rho_max(measured): the model's jam density in units of the record's
  measured one (1 = the measured value).
- ``lam_D`` (instead of ``lam``): the free speed scaled with the width, lam = lam_D (D / dr)^lam_k per
  row, D = 2 r0 the exit width in units of the shell thickness; ``lam_k`` held at 1 (lam proportional
  to D / dr: one parameter) or fitted (``free_units=("lam_D", "lam_k")``), or held at another value
  (``held={"lam_k": 0.5}``: Beverloo's sqrt(D)). Why D / dr: the record's interval dt = dr / v_exit
  passes W dt = rho_0 D dr particles through every shell of a silo (continuity), while eq. ``min``
  moves about one particle per substep into a shell at rho ~ rho_max (its free slots: the floor of
  half a slot), so the substeps per interval must grow like D / dr for the same free fraction.
  ``lam_k`` = 0 is the width-independent ``lam``.

Observation model (the gap model of :mod:`comparison.calibrate.fit` over lam substeps): a row says
``moved`` of the ``n`` particles in shell j at t were further in at t + dt; per substep a particle
moves with P1 = p(fill, x) s, s = q_inner m (q_inner = 1 - rho_inner / rho_max floored at half a free
slot, m = min(1, rho_max A_inner / n)), fill = min(rho / rho_max, 1); over the interval, with the
state held at its start, P = 1 - (1 - P1)^lam (at least one move in lam substeps). lam = 1 is the
one-step gap model exactly. Rows are binomial given the state (a partial likelihood).

Laws (:data:`LAWS`; every p = X / (1 + X), written log X, so p is continuous at the jam fill = 1
and never NaN): ``free`` (p = 1), ``paper`` (X = (r/dr) v^beta + eps (gamma - dr/r), v = rho_max/rho - 1,
gamma = dr/r_min + e^g as in fit.py), ``logistic`` (X = x^c (e^a v^beta + e^a_jam), x = r/dr: the
paper's form at a = 0, c = 1 with a jam term of the same radius dependence) and ``logistic_r0``
(the same with x = r/r0: a law in the width's own scale, which the silo's continuity v_r ~ 1/r
suggests: the moving fraction per dt = dr/v_exit is (rho_0/rho) D/(pi r), a function of r/D alone).
Every parameter except the per-record measurements is shared by all rows, so a fit pooled over
several records (widths, rooms) is one law for all of them.

Rows carry their record's units in columns ``rho_meas`` (measured rho_max), ``r0`` (exit half-width)
and ``dr`` (shell thickness), so records of different widths pool (:func:`units_table`).

Speed: the likelihood depends on the rows through K = sum(moved), N = sum(n) per group of
(r/dr, r/r0, n, rho/rho_meas, rho_inner/rho_meas, rho_meas A_inner) on fine bins (densities in
steps of :data:`FILL_BIN`, the inner capacity in log steps of :data:`CAP_BIN`); the log-likelihood and
its analytic gradient are vectorised over the groups. Intervals: profile likelihood (brentq on
2 (l_hat - l_p) = chi2_1(0.95)); a side reaching a bound is open; ``identified`` = both sides closed,
the MLE not on a bound, at most a factor 100 on the fitted scale (as fit.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import optimize, special

__all__ = ["LAWS", "UNIT_PARAMS", "SCALED_UNITS", "UnitsFit", "units_table", "prepare_units", "fit_units", "heldout_units",
           "FILL_BIN", "CAP_BIN", "LAM_BOUNDS", "RHO_FAC_BOUNDS", "LAM_D_BOUNDS", "LAM_K_BOUNDS", "lam_of_width"]

CHI2_95 = 3.841458820694124
MAX_LOG_SPAN = math.log(100.0)
FILL_BIN = 0.002
CAP_BIN = 0.01
#: lam = v0 / v_exit: at least 1 (the model's step never exceeds the sampling interval), at most 100
LAM_BOUNDS = (1.0, 100.0)
#: rho_max / rho_max(measured)
RHO_FAC_BOUNDS = (0.7, 2.0)
UNIT_PARAMS = ("lam", "rho_fac")
#: the free speed scaled with the width: lam = lam_D (D / dr)^lam_k (module docstring)
SCALED_UNITS = ("lam_D", "lam_k")
#: lam_D: lam at D = dr (a width of one shell); fit_units cuts this box so that lam stays in LAM_BOUNDS at
#: every width of the fitted table
LAM_D_BOUNDS = (0.01, 100.0)
#: lam_k: the exponent of the width (0: width-independent, 0.5: Beverloo's exit speed, 1: D / dr)
LAM_K_BOUNDS = (-2.0, 4.0)
_BOUND_TOL = 1e-3


def lam_of_width(parameters: dict, *, r0: float, dr: float) -> float:
    """The model's lam = v0 / v_exit for a record of exit half-width ``r0`` and shell thickness ``dr``
    from a fit's ``parameters``: ``lam`` when fitted width-independent, else lam_D (2 r0 / dr)^lam_k."""
    if "lam_D" in parameters:
        return float(parameters["lam_D"]) * (2.0 * float(r0) / float(dr)) ** float(parameters.get("lam_k", 1.0))
    return float(parameters["lam"])


# ---------------------------------------------------------------------------------------------
# grouped data
# ---------------------------------------------------------------------------------------------

@dataclass
class _Groups:
    xdr: np.ndarray       # r / dr per group
    xr0: np.ndarray       # r / r0 per group
    n: np.ndarray         # trials per row of the group (integer n)
    phi: np.ndarray       # rho / rho_meas
    phi_in: np.ndarray    # rho_inner / rho_meas
    c_in: np.ndarray      # rho_meas A_inner (inf: no receiving shell known)
    K: np.ndarray
    N: np.ndarray
    xdr_min: float
    log_binom: float
    rows: int
    group: np.ndarray     # group per kept row
    rows_k: np.ndarray
    rows_n: np.ndarray
    fold: np.ndarray | None = None  # per kept row: record/run label codes
    log_w: np.ndarray | None = None  # log(D / dr) = log(2 r0 / dr) per group (the width's scale of lam)


def units_table(transitions: pd.DataFrame, *, rho_max: float, r0: float, dr: float, record: str | None = None) -> pd.DataFrame:
    """One record's transitions with its units as columns (``rho_meas``, ``r0``, ``dr``, and ``record``
    when given), ready to pool with other records' (:func:`fit_units`)."""
    for k, v in (("rho_max", rho_max), ("r0", r0), ("dr", dr)):
        if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{k}: {v!r}; allowed: a finite number > 0")
    out = transitions.assign(rho_meas=float(rho_max), r0=float(r0), dr=float(dr))
    if record is not None:
        out = out.assign(record=str(record))
    return out


def _inner_capacity(df: pd.DataFrame) -> np.ndarray:
    """rho_meas A_inner per row: A_inner from ``area_inner``, else n_inner / density_inner, else the
    median of that over the record's rows of the same shell (inf where never known)."""
    rho_in = df["density_inner"].to_numpy(float)
    if "area_inner" in df.columns:
        a_in = df["area_inner"].to_numpy(float)
    else:
        n_in = df["n_inner"].to_numpy(float)
        with np.errstate(divide="ignore", invalid="ignore"):
            a_row = np.where((n_in > 0) & (rho_in > 0), n_in / rho_in, np.nan)
        key = df["shell"].astype(str) + "|" + (df["record"].astype(str) if "record" in df.columns else "")
        med = pd.Series(a_row, index=df.index).groupby(key.to_numpy()).transform("median").to_numpy()
        a_in = np.where(np.isfinite(med), med, np.inf)
    return df["rho_meas"].to_numpy(float) * a_in


def prepare_units(table: pd.DataFrame, *, fold_column: str | None = None) -> _Groups:
    """Validate a pooled table (transitions + ``rho_meas``, ``r0``, ``dr``) and reduce it to groups."""
    need = ("shell", "r", "n", "moved", "density", "density_inner", "n_inner", "rho_meas", "r0", "dr")
    missing = [c for c in need if c not in table.columns]
    if missing:
        raise ValueError(f"transitions: missing columns {missing}; expected at least {list(need)} "
                         "(units_table adds rho_meas, r0, dr)")
    df = table[(table["n"] >= 1) & (table["shell"] >= 1)]
    if df.empty:
        raise ValueError("transitions: no rows with n >= 1 outside the exit cell (shell >= 1)")
    n = df["n"].to_numpy(float)
    k = df["moved"].to_numpy(float)
    if np.any(k < 0) or np.any(k > n) or np.any(n != np.round(n)) or np.any(k != np.round(k)):
        raise ValueError("transitions: 'n' and 'moved' must be integers with 0 <= moved <= n")
    for c in ("r", "density", "density_inner", "rho_meas", "r0", "dr"):
        v = df[c].to_numpy(float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"transitions: column {c!r} has non-finite values; allowed: finite numbers")
    rho_meas = df["rho_meas"].to_numpy(float)
    xdr = df["r"].to_numpy(float) / df["dr"].to_numpy(float)
    xr0 = df["r"].to_numpy(float) / df["r0"].to_numpy(float)
    if np.any(xdr <= 0) or np.any(rho_meas <= 0):
        raise ValueError("transitions: 'r' and 'rho_meas' must be > 0 for shells >= 1")
    phi = df["density"].to_numpy(float) / rho_meas
    phi_in = df["density_inner"].to_numpy(float) / rho_meas
    if np.any(phi <= 0):
        raise ValueError("transitions: rows with n >= 1 and density <= 0; allowed: density > 0")
    c_in = _inner_capacity(df)
    lc = np.where(np.isfinite(c_in), np.round(np.log(np.maximum(c_in, 1e-300)) / CAP_BIN), 1e9)
    keys = pd.DataFrame({"xdr": xdr, "xr0": xr0, "n": n, "f": np.round(phi / FILL_BIN), "fi": np.round(phi_in / FILL_BIN),
                         "c": lc})
    group = keys.groupby(list(keys.columns), sort=False).ngroup().to_numpy()
    G = int(group.max()) + 1
    N = np.bincount(group, weights=n, minlength=G)
    K = np.bincount(group, weights=k, minlength=G)
    cnt = np.bincount(group, minlength=G).astype(float)

    def mean(x):
        return np.bincount(group, weights=x, minlength=G) / cnt

    first = np.zeros(G, np.int64)
    first[group[::-1]] = np.arange(group.size)[::-1]
    cg = np.where(np.isfinite(c_in[first]), np.exp(mean(np.where(np.isfinite(c_in), np.log(np.maximum(c_in, 1e-300)), 0.0))),
                  np.inf)
    log_binom = float(np.sum(special.gammaln(n + 1) - special.gammaln(k + 1) - special.gammaln(n - k + 1)))
    fold = None
    if fold_column is not None:
        if fold_column not in df.columns:
            raise ValueError(f"fold_column: {fold_column!r} is not a column of the table")
        fold = pd.factorize(df[fold_column])[0]
    log_w = np.log(2.0 * df["r0"].to_numpy(float) / df["dr"].to_numpy(float))[first]
    return _Groups(xdr=xdr[first], xr0=xr0[first], n=n[first], phi=mean(phi), phi_in=mean(phi_in), c_in=cg, K=K, N=N,
                   xdr_min=float(xdr.min()), log_binom=log_binom, rows=int(n.size), group=group, rows_k=k,
                   rows_n=n, fold=fold, log_w=log_w)


# ---------------------------------------------------------------------------------------------
# laws: log X and its derivatives, p = X / (1 + X)
# ---------------------------------------------------------------------------------------------

class _Law:
    name = ""
    names: tuple = ()
    lo: tuple = ()
    hi: tuple = ()
    starts: tuple = ()

    def logx(self, th, fill, g: _Groups):
        """(log X, d log X / d theta (G x P), d log X / d fill)."""
        raise NotImplementedError

    def natural(self, th, g: _Groups) -> dict:
        return dict(zip(self.names, map(float, th)))


def _logv(fill):
    with np.errstate(divide="ignore"):
        return np.where(fill >= 1.0, -np.inf, np.log(np.maximum(1.0 / np.maximum(fill, 1e-300) - 1.0, 0.0)))


class _Free(_Law):
    name = "free"

    def logx(self, th, fill, g):
        G = fill.size
        return np.full(G, np.inf), np.zeros((G, 0)), np.zeros(G)


class _Paper(_Law):
    """X = (r/dr) v^beta + eps (gamma - dr/r); coords (log beta, log eps, log(gamma - dr/r_min))."""

    name = "paper"
    names = ("beta", "epsilon", "gamma")
    lo = (math.log(0.01), math.log(1e-8), math.log(1e-8))
    hi = (math.log(50.0), math.log(1e4), math.log(1e4))
    starts = ((math.log(2.0), math.log(1e-2), 0.0), (math.log(0.5), math.log(1e-3), math.log(0.05)))

    def logx(self, th, fill, g):
        b, e, gg = th
        beta, eps = math.exp(b), math.exp(e)
        gamma = 1.0 / g.xdr_min + math.exp(gg)
        lv = _logv(fill)
        fin = np.isfinite(lv)
        l1 = np.where(fin, np.log(g.xdr) + beta * np.where(fin, lv, 0.0), -np.inf)
        jam = eps * (gamma - 1.0 / g.xdr)
        l2 = np.log(jam)
        lx = np.logaddexp(l1, l2)
        w1 = np.exp(l1 - lx)
        w2 = 1.0 - w1
        d = np.zeros((fill.size, 3))
        d[:, 0] = np.where(np.isfinite(lv), w1 * beta * np.where(np.isfinite(lv), lv, 0.0), 0.0)
        d[:, 1] = w2
        d[:, 2] = w2 * eps * math.exp(gg) / jam
        with np.errstate(divide="ignore", invalid="ignore"):
            dfill = np.where(fill < 1.0, -w1 * beta / (fill * (1.0 - fill)), 0.0)
        return lx, d, dfill

    def natural(self, th, g):
        return {"beta": math.exp(th[0]), "epsilon": math.exp(th[1]), "gamma": 1.0 / g.xdr_min + math.exp(th[2])}


class _Logistic(_Law):
    """X = x^c (e^a v^beta + e^a_jam), x = r/dr (``logistic``) or r/r0 (``logistic_r0``)."""

    names = ("a", "c", "beta", "a_jam")
    lo = (-30.0, -10.0, 0.0, -30.0)
    hi = (30.0, 10.0, 50.0, 30.0)
    starts = ((0.0, -1.0, 1.0, -2.0), (2.0, -1.0, 3.0, 0.0), (-2.0, 0.0, 0.5, -4.0))

    def __init__(self, name: str, scale: str):
        self.name, self.scale = name, scale

    def logx(self, th, fill, g):
        a, c, beta, aj = th
        x = g.xdr if self.scale == "dr" else g.xr0
        lx_r = np.log(x)
        lv = _logv(fill)
        fin = np.isfinite(lv)
        l1 = np.where(fin, a + beta * np.where(fin, lv, 0.0), -np.inf)
        if beta == 0.0:
            l1 = np.where(fin, a, -np.inf)
        lx0 = np.logaddexp(l1, aj)
        w1 = np.where(np.isfinite(l1), np.exp(l1 - lx0), 0.0)
        lx = c * lx_r + lx0
        d = np.zeros((fill.size, 4))
        d[:, 0] = w1
        d[:, 1] = lx_r
        d[:, 2] = np.where(np.isfinite(lv), w1 * np.where(np.isfinite(lv), lv, 0.0), 0.0)
        d[:, 3] = 1.0 - w1
        with np.errstate(divide="ignore", invalid="ignore"):
            dfill = np.where(fill < 1.0, -w1 * beta / (fill * (1.0 - fill)), 0.0)
        return lx, d, dfill


class _Power(_Law):
    """p = min(1, (r/r0)^-c), c >= 0: unobstructed at the exit's own radius, falling as a power of r/r0
    (c = 1: the radial speed of an incompressible flow, v_r ~ 1/r)."""

    name = "power_r0"
    names = ("c",)
    lo = (0.0,)
    hi = (5.0,)
    starts = ((1.0,), (0.3,))

    def logx(self, th, fill, g):
        (c,) = th
        lxr = np.log(np.maximum(g.xr0, 1.0))
        lp = -c * lxr
        with np.errstate(divide="ignore", invalid="ignore"):
            l1mp = np.log(-np.expm1(lp))
            lx = np.where(lp < 0, lp - l1mp, np.inf)
            one_m_p = -np.expm1(lp)
            d = np.where(lp < 0, -lxr / one_m_p, 0.0)[:, None]
        return lx, d, np.zeros(fill.size)


class _Radial(_Law):
    """X = e^a (r/r0)^c: p depends on the radius in the exit's own scale only (no density term; the
    receiving shell's free fraction q_inner is eq. ``min``'s density dependence)."""

    name = "radial_r0"
    names = ("a", "c")
    lo = (-30.0, -10.0)
    hi = (30.0, 10.0)
    starts = ((-2.0, -1.0), (0.0, 0.0))

    def logx(self, th, fill, g):
        a, c = th
        lxr = np.log(g.xr0)
        d = np.column_stack([np.ones(fill.size), lxr])
        return a + c * lxr, d, np.zeros(fill.size)


LAWS: dict[str, _Law] = {"free": _Free(), "paper": _Paper(), "logistic": _Logistic("logistic", "dr"),
                         "logistic_r0": _Logistic("logistic_r0", "r0"), "power_r0": _Power(), "radial_r0": _Radial()}


def law_p(law: str, params: dict, fill, r_over_dr, r_over_r0, *, xdr_min: float | None = None) -> np.ndarray:
    """p of a fitted law (``UnitsFit.law``, ``UnitsFit.law_parameters``) at fill = rho / rho_max (clipped
    to [0, 1]) and radius r/dr, r/r0 (numpy, broadcasting)."""
    L = LAWS[law]
    fill = np.clip(np.asarray(fill, float), 0.0, 1.0)
    fill, xdr, xr0 = np.broadcast_arrays(fill, np.asarray(r_over_dr, float), np.asarray(r_over_r0, float))
    shape = fill.shape
    g = _Groups(xdr=xdr.ravel(), xr0=xr0.ravel(), n=None, phi=None, phi_in=None, c_in=None, K=None, N=None,
                xdr_min=float(xdr_min if xdr_min is not None else xdr.min()), log_binom=0.0, rows=0, group=None,
                rows_k=None, rows_n=None)
    if law == "free":
        return np.ones(shape)
    if law == "paper":
        th = (math.log(params["beta"]), math.log(params["epsilon"]), math.log(params["gamma"] - 1.0 / g.xdr_min))
    else:
        th = tuple(params[k] for k in L.names)
    f = fill.ravel()
    with np.errstate(divide="ignore"):
        lx, _, _ = L.logx(np.asarray(th, float), np.where(f <= 0, 1e-300, f), g)
    p = special.expit(lx)
    p = np.where(f <= 0, 1.0, p)
    return p.reshape(shape)


# ---------------------------------------------------------------------------------------------
# likelihood
# ---------------------------------------------------------------------------------------------

def _unpack(z, law: _Law, fixed: dict):
    """Full coordinate vector (law coords, log lam, log rho_fac, lam_k) from the free ones: the units
    in ``fixed`` at their values, the others from ``z`` in that order; lam_k (the exponent of the
    width, lam = e^(log lam) (D / dr)^lam_k) from ``fixed``, else the last entry of ``z`` when there is
    one left, else 0 (width-independent)."""
    P = len(law.names)
    full = np.empty(P + 3)
    full[:P] = z[:P] if P else []
    j = P
    for i, nm in enumerate(UNIT_PARAMS):
        if nm in fixed:
            full[P + i] = math.log(fixed[nm])
        else:
            full[P + i] = z[j]
            j += 1
    if "lam_k" in fixed:
        full[P + 2] = float(fixed["lam_k"])
    else:
        full[P + 2] = float(z[j]) if j < len(z) else 0.0
    return full


def _k_free(fixed: dict, scaled: bool) -> bool:
    return scaled and "lam_k" not in fixed


def _loglik_grad(full, law: _Law, g: _Groups, K, N, want_grad=True):
    P = len(law.names)
    th = full[:P]
    k_w = float(full[P + 2]) if full.size > P + 2 else 0.0
    lam = np.exp(full[P] + k_w * g.log_w) if k_w != 0.0 else math.exp(full[P])
    rf = math.exp(full[P + 1])
    fill_raw = g.phi / rf
    jam = fill_raw >= 1.0
    fill = np.minimum(fill_raw, 1.0)
    lx, dlx, dlx_fill = law.logx(th, fill, g)
    p = special.expit(lx)
    dp_dlx = p * (1.0 - p)
    finite_c = np.isfinite(g.c_in)
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(finite_c, np.minimum(0.5 / (rf * g.c_in), 1.0), 0.0)
        q_raw = 1.0 - g.phi_in / rf
        q = np.clip(q_raw, floor, 1.0)
        m_raw = np.where(finite_c, rf * g.c_in / g.n, np.inf)
    m = np.minimum(1.0, m_raw)
    s = q * m
    P1 = np.clip(p * s, 1e-300, 1.0 - 1e-12)
    L1 = np.log1p(-P1)
    Pm = -np.expm1(lam * L1)
    Pm = np.maximum(Pm, 1e-300)
    ll = float(np.sum(np.where(K > 0, K * np.log(Pm), 0.0) + (N - K) * lam * L1)) + g.log_binom
    if not want_grad:
        return ll, None
    W = K * (1.0 - Pm) / Pm - (N - K)
    dP1 = lam * W / (1.0 - P1)
    grad = np.zeros(full.size)
    if P:
        grad[:P] = (dP1 * s * dp_dlx) @ dlx
    dl = -lam * L1 * W
    grad[P] = float(np.sum(dl))
    if full.size > P + 2:
        grad[P + 2] = float(np.sum(dl * g.log_w))
    dq = np.where((q_raw > floor) & (q_raw < 1.0), g.phi_in / rf, np.where(q_raw <= floor, -floor, 0.0))
    dm = np.where(m_raw < 1.0, m, 0.0)
    ds = m * dq + q * dm
    dfill = np.where(jam, 0.0, -fill)
    dP1_du = p * ds + s * dp_dlx * dlx_fill * dfill
    grad[P + 1] = float(np.sum(dP1 * dP1_du))
    return ll, grad


def _bounds(law: _Law, fixed: dict, scaled: bool = False):
    lo = list(law.lo)
    hi = list(law.hi)
    for nm, (a, b) in zip(UNIT_PARAMS, (LAM_D_BOUNDS if scaled else LAM_BOUNDS, RHO_FAC_BOUNDS)):
        if nm not in fixed:
            lo.append(math.log(a))
            hi.append(math.log(b))
    if _k_free(fixed, scaled):
        lo.append(LAM_K_BOUNDS[0])
        hi.append(LAM_K_BOUNDS[1])
    return np.asarray(lo, float), np.asarray(hi, float)


def _minimize(f, z0, lo, hi, maxiter: int = 500):
    """Bounded minimisation of ``f`` (value, gradient): SLSQP, L-BFGS-B when SLSQP does not converge.
    (On a loaded 2-core machine OpenBLAS threads make each L-BFGS-B iteration ~10 ms on a 6-parameter
    problem, measured 0.65 s against SLSQP's 0.04 s for the same optimum.)"""
    b = list(zip(lo, hi))
    r = optimize.minimize(f, z0, jac=True, method="SLSQP", bounds=b, options={"maxiter": maxiter, "ftol": 1e-11})
    if not r.success or not np.all(np.isfinite(r.x)):
        r2 = optimize.minimize(f, z0, jac=True, method="L-BFGS-B", bounds=b,
                               options={"maxiter": maxiter, "ftol": 1e-12, "gtol": 1e-7})
        if not np.isfinite(r.fun) or r2.fun <= r.fun:
            r = r2
    return r


def _maximise(law, g, K, N, fixed, starts, lo, hi):
    def f(z):
        ll, gr = _loglik_grad(_unpack(z, law, fixed), law, g, K, N)
        gfree = _free_grad(gr, law, fixed, z.size)
        if not np.isfinite(ll):
            return 1e300, np.zeros_like(z)
        return -ll, -gfree

    if lo.size == 0:
        return np.zeros(0), _loglik_grad(_unpack(np.zeros(0), law, fixed), law, g, K, N, want_grad=False)[0]
    best = None
    for z0 in starts:
        z0 = np.clip(np.asarray(z0, float), lo + 1e-9, hi - 1e-9)
        r = _minimize(f, z0, lo, hi)
        if best is None or r.fun < best.fun:
            best = r
    return best.x, -float(best.fun)


def _free_grad(gr, law, fixed, nz: int):
    """The gradient's entries of the ``nz`` free coordinates (lam_k last when it is free)."""
    P = len(law.names)
    keep = list(range(P)) + [P + i for i, nm in enumerate(UNIT_PARAMS) if nm not in fixed]
    if len(keep) < nz:
        keep.append(P + 2)
    return gr[keep]


# ---------------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------------

@dataclass
class UnitsFit:
    """A law fitted with (or without) the units (:func:`fit_units`).

    law : name (:data:`LAWS`). free_units : which of ``lam``, ``rho_fac`` were fitted (the others at
    their measured value 1). parameters : natural values of every parameter (law's, then ``lam``,
    ``rho_fac``); ci : 95 % profile intervals (None for an open side); identified : per fitted
    parameter (both sides closed, within a factor 100 on the fitted scale, not on a bound);
    on_bound : the parameters whose MLE sits on a bound of the box; loglik (with binomial constants),
    n_rows, n_params, aic."""

    law: str
    free_units: tuple
    parameters: dict
    ci: dict
    identified: dict
    on_bound: list
    loglik: float
    n_rows: int
    n_params: int
    aic: float
    coords: np.ndarray = field(repr=False, default=None)
    xdr_min: float = 1.0
    notes: list = field(default_factory=list)
    #: the units not fitted and their values (1 = measured)
    held: dict = field(default_factory=dict)

    @property
    def all_identified(self) -> bool:
        return bool(self.identified) and all(self.identified.values())

    @property
    def law_parameters(self) -> dict:
        return {k: self.parameters[k] for k in LAWS[self.law].names}

    def lam_for(self, *, r0: float, dr: float) -> float:
        """The model's lam = v0 / v_exit for a record of exit half-width ``r0`` and shell thickness
        ``dr`` (:func:`lam_of_width`: width-independent unless the fit scales lam with D / dr)."""
        return lam_of_width(self.parameters, r0=r0, dr=dr)

    def p(self, fill, r_over_dr, r_over_r0) -> np.ndarray:
        """p at fill = rho / rho_max (the model's rho_max) and radius r/dr, r/r0."""
        return law_p(self.law, self.law_parameters, fill, r_over_dr, r_over_r0, xdr_min=self.xdr_min)

    def describe(self, name: str) -> str:
        v = self.parameters[name]
        ci = self.ci.get(name)
        if name not in self.ci:
            if name == "lam_k":
                return f"{v:.4g} (held: the width's exponent of lam)"
            return f"{v:.4g} (held: {'measured' if v == 1.0 else 'not fitted'})"
        side = lambda x: "open" if x is None else f"{x:.4g}"  # noqa: E731
        txt = f"{v:.4g} [{side(ci[0]) if ci else 'open'}, {side(ci[1]) if ci else 'open'}]"
        if name in self.on_bound:
            return txt + " (on its bound: not identified)"
        return txt if self.identified.get(name) else txt + " (not identified)"

    def to_dict(self) -> dict:
        return {"law": self.law, "free_units": list(self.free_units), "parameters": self.parameters,
                "ci": {k: (None if v is None else list(v)) for k, v in self.ci.items()}, "identified": self.identified,
                "on_bound": list(self.on_bound), "all_identified": self.all_identified, "loglik": self.loglik,
                "n_rows": self.n_rows, "n_params": self.n_params, "aic": self.aic, "notes": list(self.notes),
                "text": {k: self.describe(k) for k in self.parameters}}


def _natural_all(law, full, g):
    P = len(law.names)
    out = law.natural(full[:P], g) if P else {}
    out["lam"] = math.exp(full[P])
    out["rho_fac"] = math.exp(full[P + 1])
    return out


def _natural_one(law, name, coord, g):
    """Natural value of one fitted coordinate (for interval ends)."""
    if name in ("lam", "rho_fac", "lam_D"):
        return math.exp(coord)
    if name == "lam_k":
        return float(coord)
    if law.name == "paper":
        if name == "gamma":
            return 1.0 / g.xdr_min + math.exp(coord)
        return math.exp(coord)
    return float(coord)


def fit_units(table: pd.DataFrame | _Groups, *, law: str = "logistic_r0", free_units=UNIT_PARAMS,
              profile: bool | tuple = True, starts=None, held: dict | None = None) -> UnitsFit:
    """Fit ``law`` and the units in ``free_units`` (a subset of ``("lam", "rho_fac")``; the others held
    at their measured value 1) by maximum likelihood on a pooled table (:func:`units_table`) or its
    groups (:func:`prepare_units`). ``profile``: 95 % profile-likelihood intervals for every fitted
    parameter (True), for the named ones (a tuple; the others get no interval and are not identified),
    or none (False). ``held``: values for units that are not fitted (default 1, the measured ones),
    e.g. ``{"lam": 50}``: many substeps, the continuous-time limit of eq. ``min`` where the data
    determine the rate lam p, not lam and p apart.

    The free speed scaled with the width: ``"lam_D"`` in ``free_units`` instead of ``"lam"`` fits
    lam = lam_D (D / dr)^lam_k per row (D = 2 r0; :data:`SCALED_UNITS`, module docstring), lam_k held
    at ``held.get("lam_k", 1)`` or fitted with ``"lam_k"`` in ``free_units`` as well. The fit's
    parameters then hold ``lam_D`` and ``lam_k`` instead of ``lam`` (:func:`lam_of_width` gives a
    record's lam)."""
    if law not in LAWS:
        raise ValueError(f"law: {law!r}; allowed: one of {', '.join(LAWS)}")
    free_units = tuple(free_units)
    for u in free_units:
        if u not in UNIT_PARAMS + SCALED_UNITS:
            raise ValueError(f"free_units: {u!r}; allowed: a subset of {UNIT_PARAMS + SCALED_UNITS}")
    scaled = "lam_D" in free_units
    if scaled and "lam" in free_units:
        raise ValueError("free_units: 'lam' and 'lam_D' together; allowed: one of them (lam_D scales lam with the width)")
    if "lam_k" in free_units and not scaled:
        raise ValueError("free_units: 'lam_k' without 'lam_D'; allowed: lam_k (the width's exponent) only with lam_D")
    if held and "lam_k" in held and not scaled:
        raise ValueError("held: 'lam_k' without 'lam_D' in free_units; allowed: the width's exponent only with lam_D")
    L = LAWS[law]
    g = table if isinstance(table, _Groups) else prepare_units(table)
    internal = tuple(nm for nm in UNIT_PARAMS if nm in free_units or (nm == "lam" and scaled))
    fixed = {nm: float((held or {}).get(nm, 1.0)) for nm in UNIT_PARAMS if nm not in internal}
    if scaled and "lam_k" not in free_units:
        fixed["lam_k"] = float((held or {}).get("lam_k", 1.0))
    for nm, v in fixed.items():
        a, b = {"lam": LAM_BOUNDS, "rho_fac": RHO_FAC_BOUNDS, "lam_k": LAM_K_BOUNDS}[nm]
        if not a <= v <= b:
            raise ValueError(f"held[{nm!r}]: {v!r}; allowed: [{a:g}, {b:g}]"
                             + (" (the model's step may not exceed the sampling interval)" if nm == "lam" else ""))
    lo, hi = _bounds(L, fixed, scaled)
    k_free = _k_free(fixed, scaled)
    if scaled:
        # lam = lam_D (D / dr)^k must stay in LAM_BOUNDS at every width of the table (lam < 1: the model's
        # step would exceed the sampling interval): with k held, lam_D's box is cut to that; with k
        # fitted, a fit leaving it is reported on its bound (below)
        lw = g.log_w[g.N > 0]
        w_lo, w_hi = float(lw.min()), float(lw.max())
        if not k_free:
            kk = fixed["lam_k"]
            i_l = len(L.names)
            lo[i_l] = max(lo[i_l], math.log(LAM_BOUNDS[0]) - kk * w_lo, math.log(LAM_BOUNDS[0]) - kk * w_hi)
            hi[i_l] = min(hi[i_l], math.log(LAM_BOUNDS[1]) - kk * w_lo, math.log(LAM_BOUNDS[1]) - kk * w_hi)
            if lo[i_l] >= hi[i_l]:
                raise ValueError(f"free_units: lam = lam_D (D / dr)^{kk:g} cannot stay in [{LAM_BOUNDS[0]:g}, "
                                 f"{LAM_BOUNDS[1]:g}] over D / dr = {math.exp(w_lo):.3g} .. {math.exp(w_hi):.3g}")
    if starts is None:
        law_starts = L.starts or ((),)
        unit_starts = []
        for lam0 in ((0.7, 2.5) if scaled else (1.5, 6.0)):
            for rf0 in (1.05, 1.3):
                unit_starts.append(tuple(math.log(v) for nm, v in (("lam", lam0), ("rho_fac", rf0)) if nm not in fixed)
                                   + ((1.0,) if k_free else ()))
        # every unit start with the law's first start, the law's other starts with the first unit start
        starts = [tuple(law_starts[0]) + tuple(b) for b in unit_starts]
        starts += [tuple(a) + tuple(unit_starts[0]) for a in law_starts[1:]]
    z, ll = _maximise(L, g, g.K, g.N, fixed, starts, lo, hi)
    unit_names = [("lam_D" if scaled and nm == "lam" else nm) for nm in UNIT_PARAMS if nm not in fixed]
    names = list(L.names) + unit_names + (["lam_k"] if k_free else [])
    full = _unpack(z, L, fixed)
    prm = _natural_all(L, full, g)
    if scaled:
        prm = {("lam_D" if k == "lam" else k): v for k, v in prm.items()}
        prm["lam_k"] = float(full[len(L.names) + 2])
    on_bound = [nm for i, nm in enumerate(names) if z[i] <= lo[i] + _BOUND_TOL or z[i] >= hi[i] - _BOUND_TOL]
    bound_notes = []
    if scaled:
        lam_w = [math.exp(full[len(L.names)] + full[len(L.names) + 2] * w) for w in (w_lo, w_hi)]
        if min(lam_w) < LAM_BOUNDS[0] * (1 - _BOUND_TOL) or max(lam_w) > LAM_BOUNDS[1] * (1 + _BOUND_TOL):
            bound_notes.append(f"lam = lam_D (D / dr)^lam_k = {lam_w[0]:.3g} .. {lam_w[1]:.3g} over the table's D / dr = "
                               f"{math.exp(w_lo):.3g} .. {math.exp(w_hi):.3g}, outside [{LAM_BOUNDS[0]:g}, "
                               f"{LAM_BOUNDS[1]:g}] (lam < 1: the model's step would exceed the sampling interval)")
            if "lam_D" not in on_bound:
                on_bound.append("lam_D")
    ci, ident = {}, {}
    if profile:
        wanted = names if profile is True else [nm for nm in names if nm in tuple(profile)]
        for i, nm in enumerate(names):
            if nm not in wanted:
                ident[nm] = False
                continue
            a, b = _profile(L, g, fixed, z, ll, i, lo, hi)
            lo_n = None if a is None else _natural_one(L, nm, a, g)
            hi_n = None if b is None else _natural_one(L, nm, b, g)
            ci[nm] = (lo_n, hi_n)
            ident[nm] = (a is not None and b is not None and nm not in on_bound and (b - a) <= MAX_LOG_SPAN)
    k = len(names)
    notes = []
    if on_bound:
        notes.append(f"on a bound of the box: {', '.join(on_bound)} (not identified)")
    notes += bound_notes
    return UnitsFit(law=law, free_units=tuple(unit_names + (["lam_k"] if k_free else [])), parameters=prm, ci=ci,
                    identified=ident, on_bound=on_bound, loglik=ll, n_rows=g.rows, n_params=k, aic=2 * k - 2 * ll,
                    coords=z, xdr_min=g.xdr_min, notes=notes, held=fixed)


def _profile(L, g, fixed, z_hat, ll_hat, i, lo, hi):
    """Both ends of the 95 % profile interval of coordinate i (None: open, the bound reached)."""
    target = ll_hat - CHI2_95 / 2.0
    others = [j for j in range(z_hat.size) if j != i]

    def lp(v, warm):
        if not others:
            zz = z_hat.copy()
            zz[i] = v
            return _loglik_grad(_unpack(zz, L, fixed), L, g, g.K, g.N, want_grad=False)[0], zz

        def f(y):
            zz = z_hat.copy()
            zz[i] = v
            zz[others] = y
            ll, gr = _loglik_grad(_unpack(zz, L, fixed), L, g, g.K, g.N)
            if not np.isfinite(ll):
                return 1e300, np.zeros_like(y)
            return -ll, -_free_grad(gr, L, fixed, z_hat.size)[others]

        r = _minimize(f, np.clip(warm[others], lo[others] + 1e-9, hi[others] - 1e-9), lo[others], hi[others],
                      maxiter=300)
        zz = z_hat.copy()
        zz[i] = v
        zz[others] = r.x
        return -float(r.fun), zz

    ends = []
    for direction in (-1.0, 1.0):
        bound = lo[i] if direction < 0 else hi[i]
        step = 0.05 * max(1.0, abs(z_hat[i]))
        v_in, warm = z_hat[i], z_hat.copy()
        found = None
        for _ in range(40):
            v = v_in + direction * step
            if (direction < 0 and v <= bound) or (direction > 0 and v >= bound):
                v = bound
            val, zz = lp(v, warm)
            if val < target:
                found = (v_in, v, warm)
                break
            if v == bound:
                break
            v_in, warm = v, zz
            step *= 1.6
        if found is None:
            ends.append(None)
            continue
        a, b, w = found
        try:
            root = optimize.brentq(lambda v: lp(v, w)[0] - target, min(a, b), max(a, b), xtol=1e-4)
        except ValueError:
            root = b
        ends.append(float(root))
    return ends[0], ends[1]


def heldout_units(train: pd.DataFrame, held: pd.DataFrame, *, law: str, free_units=UNIT_PARAMS,
                  held_units: dict | None = None) -> dict:
    """Fit on ``train`` (MLE only), score ``held``: held-out log-likelihood per row (constants included)."""
    f = fit_units(train, law=law, free_units=free_units, profile=False, held=held_units)
    gh = prepare_units(held)
    L = LAWS[law]
    fixed = f.held
    ll, _ = _loglik_grad(_unpack(f.coords, L, fixed), L, gh, gh.K, gh.N, want_grad=False)
    return {"loglik": ll, "rows": gh.rows, "per_row": ll / gh.rows, "fit": f}
