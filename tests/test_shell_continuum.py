"""Deterministic limit xi = 1 of the shell model against the continuum Godunov solver (transient).

Same physical problem for both: r0 = 2, inlet at 12, v0 = rho_max = f = 1, inflow Q = pi/4
(r_crit = 1, free flow), start empty, compared at t = 6 when the particle front is half-way in.
Shell units: r0/dr = 2/h, n_shells = 10/h, q_in = Q/h per step, t = 6/h steps.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from continuum import shell_model as sm
from continuum.fundamental import greenshields
from continuum.grid import Grid
from continuum.solver import FreeExit, InflowRate, Scheme, solve

R0, R_IN, Q, T = 2.0, 12.0, math.pi / 4, 6.0


def _both(h):
    n = int(round((R_IN - R0) / h))
    steps = int(round(T / h))
    res = sm.run(r0_over_dr=R0 / h, n_shells=n, q_in=Q / h, steps=1, burn_in=steps - 1, seed=0,
                 coordination_noise=False)
    rho_shell = res.final_occupancy[1:] / res.geometry["area"].to_numpy()[1:]
    grid = Grid.polar(R0, R_IN, n)  # the same cells [r0 + (k-1) h, r0 + k h]
    sol = solve(grid, greenshields(), np.zeros(n), [T], inlet=InflowRate(Q), exit=FreeExit(), scheme=Scheme("godunov"))
    return grid.centres, rho_shell, sol.rho, res


def test_xi1_transient_matches_godunov_behind_the_front():
    # Behind the front (r > 8: the region the inflow has filled, smooth rho_- like profile) both are
    # consistent first-order schemes for eq. cont: their L1 difference must fall like dr.
    # Measured 1.58e-5, 3.91e-6 for h = 0.05, 0.0125 (ratio 4.04 for a 4x finer grid); the bracket
    # [3, 5.3] rejects order 0.8 or 1.2.
    d = []
    for h in (0.05, 0.0125):
        r, a, b, res = _both(h)
        far = r > 8.0
        d.append(np.abs(a - b)[far].sum() * h)
        # same particles in: the shell inflow min(Q_in dt, free space) delivers exactly Q_in here
        assert res.total_in * h * h == pytest.approx(Q * T, rel=1e-12)
    assert 3.0 < d[0] / d[1] < 5.3
    assert d[1] < 1e-5


def test_xi1_front_into_vacuum_is_a_jump_not_the_fan():
    # A FINDING, not a wish: the entropy solution of the filling front is a rarefaction fan (speeds
    # v0 (1 - 2 rho_L) to v0), which Godunov resolves. With dt = dr/v0 and the eq. min flux
    # q_d min[N_u, A_d], a shell in front of an empty shell passes all its particles on in one
    # step, so the leading shell keeps its content and travels at exactly v0: a jump from 0 to
    # rho_in r_in/r (geometric compression of the first shell filled) instead of the fan.
    # The L1 difference therefore does not shrink with dr (measured 9.3e-3, 7.9e-3, 7.4e-3 for
    # h = 0.05, 0.0125, 0.003125, against an L1 norm of 0.171 of the solution).
    diffs = []
    for h in (0.05, 0.0125):
        r, a, b, _ = _both(h)
        k = np.argmax(a > 0)
        # leading edge at R_IN - v0 T within one cell (cell centres are half a cell inside)
        assert abs(r[k] - h / 2 - (R_IN - T)) <= h * (1 + 1e-9)
        # its density: the first inflow step's density Q dt/A(r_in - dr) compressed by the area ratio
        first = Q * h / (math.pi * (R_IN - h) * h)  # rho after step 1 in the outermost shell (rho_max = 1)
        assert a[k] == pytest.approx(first * (R_IN - h) / (R_IN - T), rel=0.02)
        # Godunov has the fan: particles ahead of where the half-level of the fan is, none in the shells
        fan = (r > R_IN - T - 0.5) & (r < R_IN - T + 0.6)
        diffs.append(np.abs(a - b)[fan].sum() * h)
    # a first-order convergent pair would shrink this 4x; measured 1.2x (a jump does not converge
    # to a fan). Both differences are ~5 % of the solution's L1 norm 0.171.
    assert diffs[1] > 5e-3 and diffs[0] / diffs[1] < 1.5
