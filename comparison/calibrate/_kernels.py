"""Compiled log-likelihood of the p(rho, r) fit (one fused loop over the sufficient statistics)."""
from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _softplus(x):
    # log(1 + e^x) without overflow
    if x > 0:
        return x + math.log1p(math.exp(-x))
    return math.log1p(math.exp(x))


@numba.njit(cache=True, inline="always")
def _logaddexp(a, b):
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    m = max(a, b)
    return m + math.log1p(math.exp(-abs(a - b)))


@numba.njit(cache=True, inline="always")
def _sigmoid(x):
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


@numba.njit(cache=True)
def loglik_grad(b, e, g, r_min_inv, logr, inv_r, logu, logs, log1ms, K, N, out_grad):
    """Binomial log-likelihood (without the log binomial coefficients) and its gradient in the
    transformed parameters (b, e, g) = (log beta, log eps, log(gamma - dr/r_min)); see fit._loglik."""
    beta = math.exp(b)
    eg = math.exp(g)
    ll = 0.0
    gb = 0.0
    ge = 0.0
    gg = 0.0
    for i in range(K.size):
        gm = r_min_inv + eg - inv_r[i]
        l2 = e + math.log(gm)
        lu = logu[i]
        if lu == -np.inf:
            lx = l2
            w2 = 1.0
        else:
            l1 = logr[i] + beta * lu
            if l1 > l2:
                lx = l1 + math.log1p(math.exp(l2 - l1))
            else:
                lx = l2 + math.log1p(math.exp(l1 - l2))
            w2 = math.exp(l2 - lx)          # X2/X; X1/X = 1 - w2
        logp = -_softplus(-lx)              # log X/(1+X)
        p = math.exp(logp)
        k = K[i]
        m = N[i] - k
        if log1ms[i] == -np.inf:
            lom = logp - lx                 # log 1/(1+X)
            dl = k * (1.0 - p) - m * p
        else:
            lom = _softplus(lx + log1ms[i]) - _softplus(lx)
            dl = k * (1.0 - p) + m * (_sigmoid(lx + log1ms[i]) - p)
        ll += k * (logp + logs[i]) + m * lom
        if lu != -np.inf:
            gb += dl * (1.0 - w2) * beta * lu
        ge += dl * w2
        gg += dl * w2 * eg / gm
    out_grad[0] = gb
    out_grad[1] = ge
    out_grad[2] = gg
    return ll
