"""Stochastic shell model (eqs. ``min``, ``eleven``): exact statements, limits and hard cases."""
from __future__ import annotations

import math

import numpy as np
import pytest

from continuum import _shell_kernels as K
from continuum import shell_model as sm
from continuum.analytic import rho_stationary

BETA, GAMMA, EPS = 3.0, 0.4, 0.01


# ---------------------------------------------------------------------------------------------
# p(rho, r): closed-form limits of the paper's formula
# ---------------------------------------------------------------------------------------------

def test_p_limits_closed_form():
    # rho -> 0: p = 1 (X = inf); written as X/(1+X) it must not give NaN.
    assert sm.p_unobstructed(0.0, 5.0) == 1.0
    assert sm.p_unobstructed(1e-300, 5.0) == 1.0
    # rho = rho_max: X = eps (gamma - dr/r), p = X/(1+X) (paper: max[0, eps(gamma - dr/r)] to first order).
    x = EPS * (GAMMA - 1 / 5.0)
    assert sm.p_unobstructed(1.0, 5.0) == pytest.approx(x / (1 + x), rel=1e-14)
    # densities above rho_max (not reachable, but the formula must stay defined): same limit.
    assert sm.p_unobstructed(1.3, 5.0) == pytest.approx(x / (1 + x), rel=1e-14)
    # r/dr <= 1/gamma = 2.5 at rho_max: X <= 0 -> p := 0 (complete clogging); 2.5 itself gives X = 0.
    assert sm.p_unobstructed(1.0, 2.0) == 0.0
    assert sm.p_unobstructed(1.0, 2.5) == 0.0
    assert sm.p_unobstructed(1.0, 2.5 + 1e-9) > 0.0
    # an interior value by hand: rho = rho_max/2, r = 5 dr: X = 5 * 1^3 + 0.01 * 0.2.
    assert sm.p_unobstructed(0.5, 5.0) == pytest.approx(5.002 / 6.002, rel=1e-14)
    # r -> infinity: p -> 1 for any rho < rho_max.
    assert sm.p_unobstructed(0.9, 1e12) == pytest.approx(1.0, abs=1e-9)


def test_p_never_nan_or_outside_unit_interval():
    rho = np.concatenate([[0.0, 1e-300, 1e-12], np.linspace(0, 1.2, 241), [1 - 1e-15, 1.0]])
    for r in (0.01, 0.5, 2.5, 3.0, 10.0, 1e6):
        p = sm.p_unobstructed(rho, r)
        assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= 1))
        # p is non-increasing in rho (the more crowded, the more obstruction)
        assert np.all(np.diff(p[3:-2]) <= 1e-15)


# ---------------------------------------------------------------------------------------------
# the binomial draw xi = k/N
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n,p", [(1, 0.3), (5, 0.003), (16, 0.0037), (50, 0.3), (50, 0.7), (200, 0.999),
                                 (1000, 0.4), (10**7, 0.2)])
def test_binomial_mean_and_variance(n, p):
    m = 40_000
    k = K.binomial_many(n, p, m, 12345)
    assert k.min() >= 0 and k.max() <= n
    xi = k / n
    mean, var = p, p * (1 - p) / n
    # 5 standard errors of the sample mean; the variance within 5 of its standard errors
    # (var of the sample variance ~ 2 var^2/m for near-normal, plus the kurtosis term; 5 SE is loose).
    assert abs(xi.mean() - mean) < 5 * math.sqrt(var / m)
    kurt = (1 - 6 * p * (1 - p)) / (n * p * (1 - p))  # excess kurtosis of the binomial
    se_var = var * math.sqrt((2 + kurt) / m)
    assert abs(xi.var() - var) < 5 * se_var


def test_binomial_degenerate_cases():
    assert np.all(K.binomial_many(0, 0.5, 10, 1) == 0)
    assert np.all(K.binomial_many(10, 0.0, 10, 1) == 0)
    assert np.all(K.binomial_many(10, 1.0, 10, 1) == 10)
    big = K.binomial_many(2**40, 1e-9, 1000, 1)
    assert np.all(big >= 0) and abs(big.mean() - 2**40 * 1e-9) < 5 * math.sqrt(2**40 * 1e-9 / 1000)


# ---------------------------------------------------------------------------------------------
# eq. min / eq. eleven by hand (deterministic limit xi = 1, no inflow)
# ---------------------------------------------------------------------------------------------

def _paper_density_step(rho, r, r0):
    """One step of eq. ``min`` (interior shells) and eq. ``eleven`` (exit), xi = 1, dr = rho_max = 1,
    written in the paper's density form (with the (1 +- dr/r) area ratios), no inflow."""
    new = rho.copy()
    n = rho.size
    # exit half-disc, eq. eleven
    new[0] = rho[0] + (1 - rho[0]) * min(2.0 / r0 * rho[1], 1.0) - 4.0 / (math.pi * r0) * rho[0]
    # first shell (r = r0): receives per eq. min, sends into the half-disc (A0/A(r0) = r0/2)
    for j in range(1, n):
        rr = r[j]
        gain = (1 - rho[j]) * min((1 + 1 / rr) * rho[j + 1], 1.0) if j + 1 < n else 0.0
        if j == 1:
            loss = (1 - rho[0]) * min(rho[1], (r0 / 2.0) * 1.0)
        else:
            loss = (1 - rho[j - 1]) * min(rho[j], 1 - 1 / rr)
        new[j] = rho[j] + gain - loss
    return new


def test_eq_min_hand_steps_deterministic():
    r0 = 5.0
    geo = sm.shell_geometry(r0, 4)
    area, r = geo["area"].to_numpy(), geo["r"].to_numpy()
    rho0 = np.array([0.3, 0.95, 0.2, 0.99, 0.6])  # mixes both branches of the min
    res = sm.run(r0_over_dr=r0, n_shells=4, steps=3, burn_in=0, seed=0, coordination_noise=False,
                 inflow=False, initial_occupancy=rho0 * area, record_occupancy=True)
    rho = rho0.copy()
    for t in range(3):
        rho = _paper_density_step(rho, r, r0)
        np.testing.assert_allclose(res.occupancy[t] / area, rho, rtol=1e-13, atol=1e-15)
        # outflow of step t is (4 dr/(pi r0)) N0 before the step
    np.testing.assert_allclose(res.outflow[0], 4 / (math.pi * r0) * rho0[0] * area[0], rtol=1e-14)


def test_min_branch_lack_of_space():
    # Full shell upstream of a shell whose capacity is smaller (merging): the second argument of
    # the min, A(r - dr) rho_max, limits the candidates. Shells at r0 = 3, 4: A = 3 pi, 4 pi.
    geo = sm.shell_geometry(3.0, 2)
    area = geo["area"].to_numpy()
    x0 = np.array([0.0, 0.0, area[2]])
    res = sm.run(r0_over_dr=3.0, n_shells=2, steps=1, burn_in=0, seed=0, coordination_noise=False,
                 inflow=False, initial_occupancy=x0, record_occupancy=True)
    # J = (1 - 0) * min(4 pi, 3 pi) = 3 pi: the receiving shell is filled exactly.
    assert res.occupancy[0, 1] == pytest.approx(area[1], rel=1e-14)
    assert res.occupancy[0, 2] == pytest.approx(area[2] - area[1], rel=1e-14)


def test_exit_fraction_capped():
    assert sm.exit_fraction(5.0) == pytest.approx(4 / (5 * math.pi))
    assert sm.exit_fraction(1.0) == 1.0  # 4/pi > 1: capped, the half-disc empties in one step
    res = sm.run(r0_over_dr=1.0, n_shells=3, steps=5, burn_in=0, seed=0, coordination_noise=False, inflow=False,
                 initial="jammed", record_occupancy=True)
    assert np.all(res.occupancy >= 0)


# ---------------------------------------------------------------------------------------------
# deterministic limit -> continuum stationary rho_-(r, Q_in)
# ---------------------------------------------------------------------------------------------

def _stationary_l1(h, r0=2.0, R=12.0, Q=math.pi / 4):
    n = int(round((R - r0) / h))
    res = sm.run(r0_over_dr=r0 / h, n_shells=n, q_in=Q / h, steps=2, burn_in=6 * n, seed=0,
                 coordination_noise=False, initial="empty")
    g = res.geometry
    rho = res.final_occupancy / g["area"].to_numpy()
    r = g["r"].to_numpy()[1:] * h
    return float(np.sum(np.abs(rho[1:] - rho_stationary(r, Q, "free"))) * h), res, Q / h


def test_deterministic_limit_converges_first_order():
    # Physical geometry fixed (r0 = 2, inlet at 12, r_crit = 1, i.e. Q = pi q_max), dr -> 0 in
    # shell units: r0/dr = 2/h, q_in = Q/h particles per step (rho_max = 1/dr^2).
    errs = [_stationary_l1(h)[0] for h in (0.1, 0.05, 0.025)]
    # The shell flux (1 - rho_d) rho_u is a first-order monotone flux: halving dr halves L1.
    # Ratios measured 1.97-1.99; the bracket [1.8, 2.2] rejects order 0.85 or 1.14.
    for a, b in zip(errs, errs[1:]):
        assert 1.8 < a / b < 2.2
    assert errs[-1] < 1e-3
    _, res, q = _stationary_l1(0.05)
    # stationary: the outflow equals the inflow Q_in (to round-off) and the balance is exact.
    assert res.outflow[-1] == pytest.approx(q, rel=1e-12)
    assert res.balance_max < 1e-9


# ---------------------------------------------------------------------------------------------
# clogging for r0/dr < 1/gamma
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", ["paper", "particles"])
@pytest.mark.parametrize("r0", [1.5, 2.0, 2.5])
def test_clogged_state_is_absorbing(variant, r0):
    # Start from a full jam: at the exit interface p(rho_max, r0) = 0, so nothing ever enters the
    # half-disc again; the first shell stays full and the half-disc drains by eq. eleven.
    res = sm.run(r0_over_dr=r0, steps=3000, burn_in=0, seed=7, variant=variant, initial="jammed",
                 record_occupancy=True)
    cap = (res.geometry["capacity"] if variant == "particles" else res.geometry["area"]).to_numpy()
    assert np.all(res.occupancy[:, 1] == cap[1])
    n0 = cap[0]
    c = sm.exit_fraction(r0)
    if variant == "paper":
        expect = n0 * (1 - c) ** np.arange(1, 3001)
        np.testing.assert_allclose(res.occupancy[:, 0], expect, rtol=1e-9, atol=1e-300)
    else:
        assert np.all(np.diff(res.occupancy[:, 0]) <= 0)  # the half-disc only loses particles
        assert res.occupancy[-1, 0] == 0 and res.stopped_fraction() > 0.99


@pytest.mark.parametrize("variant", ["paper", "particles"])
def test_clogging_threshold_at_one_over_gamma(variant):
    # Below and at 2.5 the flow stops for good (after an initial transient); just above it flows.
    below = sm.run(r0_over_dr=2.4, steps=20000, seed=3, variant=variant)
    at = sm.run(r0_over_dr=2.5, steps=20000, seed=3, variant=variant)
    above = sm.run(r0_over_dr=2.7, steps=20000, seed=3, variant=variant)
    assert below.stopped_fraction() == 1.0 and at.stopped_fraction() == 1.0
    assert below.outflow.sum() < 1e-6 and at.outflow.sum() < 1e-6
    # at 2.7 the exit interface leaks at p(rho_max) ~ 0.0003 per particle and step: a few
    # hundred particles in 20000 steps; zero would mean the clogging were not specific to < 2.5.
    assert above.outflow.sum() > 50 and above.stopped_fraction() < 1.0


# ---------------------------------------------------------------------------------------------
# the queue's stationary outflow (jam at the inlet) against the gap-propagation rate
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n_shells", [30, 45, 60])
def test_detached_queue_outflow_equals_inlet_leak(n_shells):
    # For 3.5 <~ r0/dr < r_crit(Q_in) = 16/pi the queue detaches from the exit and ends up at the
    # inlet (the jam front recedes by gap propagation) when the depth is below the open-system one
    # (issue 7; three depths: the law is linear in R). The full inlet shell (rho = rho_max) then
    # leaks E[J] = p(rho_max, R) A(R - dr) per step into the nearly empty shell below it, which is
    # the whole outflow. Derived, not fitted: p(rho_max, R) = X/(1+X), X = eps(gamma - dr/R).
    r0 = 5.0
    outs = [sm.run(r0_over_dr=r0, n_shells=n_shells, steps=40000, seed=s).mean_outflow for s in range(4)]
    R = r0 + n_shells - 1
    x = EPS * (GAMMA - 1 / R)
    expect = x / (1 + x) * math.pi * (R - 1)
    # 6 % covers the ensemble error (4 x 40000 steps: ~1.5 %) and the O(q) correction of the
    # nearly-but-not-quite empty receiving shell (measured: prediction 2-4 % above the mean).
    assert np.mean(outs) == pytest.approx(expect, rel=0.06)


# ---------------------------------------------------------------------------------------------
# conservation and invariants, hard cases
# ---------------------------------------------------------------------------------------------

def _assert_invariants(res, variant):
    g = res.geometry
    cap = (g["capacity"] if variant == "particles" else g["area"]).to_numpy()
    occ = res.occupancy if res.occupancy is not None else res.final_occupancy[None, :]
    assert np.all(np.isfinite(occ)) and np.all(np.isfinite(res.outflow))
    assert occ.min() >= 0.0
    assert np.all(occ <= cap * (1 + 1e-12))
    if variant == "particles":
        assert np.all(occ == np.round(occ)) and np.all(res.outflow == np.round(res.outflow))


def test_balance_one_million_steps():
    # 30 shells (the depth of the measurement in docs/shell_model.md; the open-system default
    # would make this 10x slower without testing anything else)
    res = sm.run(r0_over_dr=5.0, steps=1_000_000, burn_in=0, seed=11, n_shells=30)
    # each step: |inflow - outflow - change of total| ~ a few ulp of the total (~2000 particles,
    # ulp ~ 2e-13); 1e-9 per step and 1e-6 summed over 1e6 steps leave room for round-off only.
    assert res.balance_max < 1e-9
    assert abs(res.balance_total) < 1e-6
    total_now = res.final_occupancy.sum()
    assert total_now == pytest.approx(res.initial_total + res.total_in - res.total_out, abs=1e-6)
    _assert_invariants(res, "paper")
    part = sm.run(r0_over_dr=5.0, steps=1_000_000, burn_in=0, seed=11, variant="particles")
    assert part.balance_max == 0.0 and part.balance_total == 0.0  # integers: exact
    assert part.final_occupancy.sum() == part.initial_total + part.total_in - part.total_out


@pytest.mark.parametrize("variant", ["paper", "particles"])
@pytest.mark.parametrize("kw", [
    dict(r0_over_dr=4.0, q_in=1e9),                    # inflow far above capacity
    dict(r0_over_dr=5.0, n_shells=1),                  # a single shell
    dict(r0_over_dr=0.3, n_shells=5),                  # tiny cells: N << 1 in the binomial
    dict(r0_over_dr=2000.0, n_shells=3, q_in=1e5),     # huge N (~6000 per shell)
    dict(r0_over_dr=5.0, binomial_n="stochastic"),
    dict(r0_over_dr=5.0, p_shell="receiving"),
    dict(r0_over_dr=5.0, inflow_rule="eq_min", initial="jammed"),
    dict(r0_over_dr=3.0, f=0.3),
])
def test_hard_cases_keep_invariants(variant, kw):
    res = sm.run(steps=3000, burn_in=200, seed=5, variant=variant, record_occupancy=True, **kw)
    _assert_invariants(res, variant)
    assert res.balance_max < 1e-6 * max(1.0, res.total_in)


def test_inflow_far_above_capacity_is_throttled():
    # a shallow inlet (30 shells): the open-system default depth grows with min(q_in, 2 r0)
    res = sm.run(r0_over_dr=4.0, q_in=1e9, steps=2000, burn_in=0, seed=1, record_occupancy=True, n_shells=30)
    # the outermost shell can take at most its free space, so inflow <= capacity of that shell
    assert res.inflow.max() <= res.geometry["area"].iloc[-1] * (1 + 1e-12)
    assert res.inflow[100:].mean() < 10  # throttled to the jam's throughput, not 1e9


def test_particles_zero_outflow_steps_are_exactly_zero():
    res = sm.run(r0_over_dr=4.0, steps=5000, seed=2, variant="particles")
    assert set(np.unique(res.outflow)) <= set(range(0, 200))
    assert 0 < res.stopped_fraction() < 1 and res.stopped_fraction() == np.mean(res.outflow == 0)


# ---------------------------------------------------------------------------------------------
# seeds, effects, ensembles
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", ["paper", "particles"])
def test_same_seed_same_result(variant):
    a = sm.run(r0_over_dr=4.0, steps=2000, seed=42, variant=variant)
    b = sm.run(r0_over_dr=4.0, steps=2000, seed=42, variant=variant)
    c = sm.run(r0_over_dr=4.0, steps=2000, seed=43, variant=variant)
    np.testing.assert_array_equal(a.outflow, b.outflow)
    assert not np.array_equal(a.outflow, c.outflow)


def test_noise_off_is_deterministic_and_seed_free():
    a = sm.run(r0_over_dr=4.0, steps=500, seed=1, coordination_noise=False)
    b = sm.run(r0_over_dr=4.0, steps=500, seed=2, coordination_noise=False)
    np.testing.assert_array_equal(a.outflow, b.outflow)


def test_inflow_off_drains_the_queue():
    res = sm.run(r0_over_dr=6.0, steps=20000, burn_in=0, seed=1, inflow=False, initial="jammed")
    assert res.total_in == 0.0 and np.all(res.inflow == 0)
    assert res.final_occupancy.sum() < res.initial_total
    assert res.final_occupancy.sum() == pytest.approx(res.initial_total - res.total_out, abs=1e-8)


def test_ensemble_member_equals_single_run():
    df = sm.run_ensemble(r0_over_dr=[3.0, 5.0], members=3, seed=99, steps=3000, burn_in=500)
    assert list(df.columns) == list(sm.ENSEMBLE_COLUMNS) and len(df) == 6
    one = sm.run(r0_over_dr=5.0, steps=3000, burn_in=500, seed=sm.member_seed(99, 5.0, 2))
    row = df[(df.r0_over_dr == 5.0) & (df.member == 2)].iloc[0]
    assert row.mean_outflow == one.mean_outflow
    # a member does not depend on which other members or r0 run
    alone = sm.run_ensemble(r0_over_dr=5.0, members=3, seed=99, steps=3000, burn_in=500)
    np.testing.assert_array_equal(alone.mean_outflow.to_numpy(), df[df.r0_over_dr == 5.0].mean_outflow.to_numpy())


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw,name", [
    (dict(r0_over_dr=0.0), "r0_over_dr"), (dict(r0_over_dr=float("nan")), "r0_over_dr"),
    (dict(steps=0), "steps"), (dict(steps=2.5), "steps"), (dict(variant="x"), "variant"),
    (dict(beta=-1), "beta"), (dict(gamma=-0.1), "gamma"), (dict(epsilon=float("inf")), "epsilon"),
    (dict(q_in=-1), "q_in"), (dict(n_shells=0), "n_shells"), (dict(burn_in=-1), "burn_in"),
    (dict(f=0.0), "f"), (dict(f=1.5), "f"), (dict(p_shell="up"), "p_shell"),
    (dict(binomial_n="x"), "binomial_n"), (dict(inflow_rule="x"), "inflow_rule"),
    (dict(initial="full"), "initial"), (dict(coordination_noise=1), "coordination_noise"),
    (dict(seed=-1), "seed"), (dict(variant="particles", coordination_noise=False), "coordination_noise"),
    (dict(initial_occupancy=np.ones(3)), "initial_occupancy"),
])
def test_bad_arguments_raise_naming_parameter(kw, name):
    args = dict(r0_over_dr=5.0, steps=10, seed=1)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        sm.run(**args)
