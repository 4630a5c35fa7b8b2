"""The fused wb2 kernel's three block paths (all cells free, all jammed, mixed branches: see
``K._wb2_block``) against the single-pass reference ``K.rk_steps_wb2``: profiles and boundary
transfers equal to <= 1e-13 relative (in fact bit for bit) on random states built so that every
path, every kind of block boundary and a branch switch at every cell occur, for every exit and
inlet kind, limiter, RK order and diagram (closed form and tabulated)."""
from __future__ import annotations

import zlib

import numpy as np
import pytest

import continuum as C
from continuum import kernels as K
from continuum.solver import _Stepper

EXITS = [(C.FreeExit(), "free"), (C.ZeroGradientExit(), "zero-gradient"), (C.CapacityExit(0.05), "capacity"),
         (C.ClosedExit(), "closed")]


def _state(kind: str, n: int, rng, rho_max: float, rho_c: float) -> np.ndarray:
    """Random densities in [0, rho_max] of one branch structure."""
    free = rng.uniform(0.0, rho_c, n)
    jam = rng.uniform(rho_c, rho_max, n)
    jam[jam <= rho_c] = 0.5 * (rho_c + rho_max)
    if kind == "free":
        return free
    if kind == "jammed":
        return jam
    if kind == "alternating":  # a branch switch at every cell
        return np.where(np.arange(n) % 2 == 0, free, jam)
    if kind == "queue":  # free downstream, jammed queue upstream, switch inside a block
        k = int(0.6 * n)
        return np.concatenate([free[:k], jam[k:]])
    if kind == "smooth-free":  # long runs of one-signed slopes (the limiter's interior case)
        x = np.linspace(0.0, 1.0, n)
        return rho_c * (0.3 + 0.6 * x + 0.05 * np.sin(17 * x))
    return np.where(rng.uniform(size=n) < 0.5, free, jam)  # "mixed"


def _run(fused: bool, st: _Stepper, rho0, dt, steps, block, rk):
    fd = st.fd
    rho = rho0.copy()
    u1, u2 = np.zeros_like(rho), np.zeros_like(rho)
    args = (st.w, st.inv_w, st.wc, st.inv_A, st.cm, st.cp, st.cs, st.limiter, rk, dt, steps, fd.kind, fd.params,
            fd.table, st.inlet_kind, st.rho_in, st.exit_kind, st.q_cap)
    if fused:
        bufs = [np.zeros((rk, block + 2)) for _ in range(3)]
        io = K.rk_steps_wb2_fused(rho, u1, u2, *args, *bufs)
    else:
        io = K.rk_steps_wb2(rho, u1, u2, *args)
    return rho, io


def _compare(st, rho0, steps, block, rk):
    dt = C.time_step(st.grid, st.fd, st.scheme)
    a, io_a = _run(True, st, rho0, dt, steps, block, rk)
    b, io_b = _run(False, st, rho0, dt, steps, block, rk)
    assert np.all(np.isfinite(a))
    assert np.max(np.abs(a - b)) <= 1e-13 * st.fd.rho_max
    for x, y in zip(io_a, io_b):
        assert abs(x - y) <= 1e-13 * max(abs(y), 1e-300), (x, y)
    assert np.array_equal(a, b)  # the stronger statement: same arithmetic, bit for bit
    return a, b


@pytest.mark.parametrize("state", ["free", "jammed", "alternating", "queue", "smooth-free", "mixed"])
@pytest.mark.parametrize("fd", [C.greenshields(), C.weidmann()], ids=["greenshields", "weidmann"])
def test_fused_wb2_paths_equal_reference(state, fd):
    """Blocks of 7 cells (many block boundaries, partial last block) on 40 cells, polar and
    channel, every exit kind, both inlet kinds, all limiters, RK2 and RK3."""
    rng = np.random.default_rng(zlib.crc32(f"{state}/{fd.name}".encode()))
    grids = [C.Grid.polar(0.5, 4.0, 40, stretch=1.01),
             C.Grid.channel(np.linspace(0.0, 5.0, 41), lambda x: 0.7 * np.exp(0.3 * x))]
    k = 0
    for g in grids:
        for lim in ("mc", "minmod", "vanleer"):
            for rk in (2, 3):
                ex = EXITS[k % 4][0]
                inl = C.InflowDensity(0.3 * fd.rho_max) if (k // 4) % 2 == 0 else C.ClosedInlet()
                k += 1
                st = _Stepper(g, fd, inl, ex, C.Scheme("wb2", limiter=lim, rk=rk), reference=False)
                rho0 = _state(state, g.n_cells, rng, fd.rho_max, fd.rho_c)
                _compare(st, rho0, 6, 7, rk)


@pytest.mark.parametrize("exit_, name", EXITS, ids=[e[1] for e in EXITS])
@pytest.mark.parametrize("inlet", ["density", "closed", "jammed-density"])
def test_fused_wb2_exit_and_inlet_kinds(exit_, name, inlet):
    """Every exit kind with the exit cell on either branch, every inlet kind with the inlet cell
    on either branch; MC (the branch-specialised loops) with blocks of 5 and the default size."""
    fd = C.greenshields()
    rng = np.random.default_rng(7)
    inl = {"density": C.InflowDensity(0.2), "closed": C.ClosedInlet(),
           "jammed-density": C.InflowDensity(0.9)}[inlet]
    g = C.Grid.polar(1.0, 6.0, 33)
    for state in ("free", "jammed", "queue"):
        for rk in (2, 3):
            st = _Stepper(g, fd, inl, exit_, C.Scheme("wb2", limiter="mc", rk=rk), reference=False)
            rho0 = _state(state, g.n_cells, rng, fd.rho_max, fd.rho_c)
            for block in (5, K.FUSED_BLOCK):
                _compare(st, rho0, 8, block, rk)


def test_fused_wb2_switch_on_block_boundaries():
    """A branch switch at each cell around a block boundary (b0 - 1, b0, b0 + 1, b0 + m): the
    carried face value decides the first face of the next block; single-cell and two-cell grids."""
    fd = C.greenshields()
    B = 6
    n = 4 * B + 3
    g = C.Grid.polar(1.0, 5.0, n)
    st = _Stepper(g, fd, C.InflowDensity(0.3), C.FreeExit(), C.Scheme("wb2", limiter="mc", rk=2), reference=False)
    for s in range(B - 2, 2 * B + 3):
        for lo, hi in ((0.3, 0.8), (0.8, 0.3)):
            rho0 = np.where(np.arange(n) < s, lo, hi) + 0.01 * np.sin(np.arange(n))
            _compare(st, rho0, 5, B, 2)
    for m in (1, 2, 3):
        g = C.Grid.polar(1.0, 2.0, m)
        for rho in (0.2, 0.7):
            st = _Stepper(g, fd, C.InflowDensity(0.4), C.ZeroGradientExit(), C.Scheme("wb2"), reference=False)
            _compare(st, np.full(m, rho) + 0.05 * np.arange(m), 4, 2, 2)


def test_fused_wb2_benchmark_case_is_the_free_path_and_equal():
    """The benchmark's case (polar, Greenshields, rho = 0.2 rho_max, free exit, 1e4 cells: five
    blocks on the free branch) evolves and equals the reference."""
    fd = C.greenshields()
    n = 10_000
    g = C.Grid.polar(1.0, 10.0, n)
    st = _Stepper(g, fd, C.InflowDensity(0.2), C.FreeExit(), C.Scheme("wb2", limiter="mc", rk=2), reference=False)
    rho0 = np.full(n, 0.2) + 0.1 * np.sin(np.linspace(0, 30, n)) ** 2  # all below rho_c = 0.5
    assert np.all(rho0 <= fd.rho_c)
    a, _ = _compare(st, rho0, 20, K.FUSED_BLOCK, 2)
    assert np.max(np.abs(a - rho0)) > 1e-4


def _stage_w_undistributed(st, src, dt):
    """One wb2 stage (a0 = 0, a1 = 1) in the former form F = w min(q_max, K / w) with 1/w from
    ``inv_w`` (Python transliteration, kernel helpers called one value at a time)."""
    fd = st.fd
    kind, fp, tab = fd.kind, fd.params, fd.table
    w, inv_w, wc = st.w, st.inv_w, st.wc
    n = src.size
    rc, qm = fp[2], fp[3]
    K_ = [wc[i] * K.flux_q(src[i], kind, fp, tab) for i in range(n)]
    free = [src[i] <= rc for i in range(n)]
    F = np.zeros(n + 1)
    qf0 = min(qm, K_[0] * inv_w[0])
    F[0] = (w[0] * qf0 if st.exit_kind == 1 else
            K._exit_flux(src[0], qf0 if free[0] else qm, w[0], st.exit_kind, st.q_cap, kind, fp, tab))
    d = np.zeros(n)
    for j in range(1, n - 1):
        if free[j - 1] == free[j] == free[j + 1]:
            dj = K._limited(K_[j] - K_[j - 1], K_[j + 1] - K_[j], st.cm[j], st.cp[j], st.cs[j], st.limiter)
            d[j] = max(-K_[j], min(K_[j], dj))
    for j in range(1, n):
        d_up = min(qm, (K_[j] - d[j]) * inv_w[j]) if free[j] else qm
        s_dn = qm if free[j - 1] else min(qm, (K_[j - 1] + d[j - 1]) * inv_w[j])
        F[j] = w[j] * min(d_up, s_dn)
    if st.inlet_kind == 0:
        s_dn = qm if free[n - 1] else min(qm, K_[n - 1] * inv_w[n])
        F[n] = w[n] * min(K.demand(st.rho_in, kind, fp, tab), s_dn)
    return src + dt * st.inv_A * (F[1:] - F[:-1]), F[n], F[0]


@pytest.mark.parametrize("fd", [C.greenshields(), C.weidmann()], ids=["greenshields", "weidmann"])
def test_wb2_w_distributed_equals_former_form_to_round_off(fd):
    """The kernels compute a face flux w min(q_max, K / w) as min(w q_max, K) (w / w = 1 only to
    round-off): one stage equals the former form to <= 1e-13 relative (observed ~1e-16) on every
    branch structure, exit and inlet kind, limiter, polar and channel grid."""
    rng = np.random.default_rng(11)
    grids = [C.Grid.polar(0.5, 4.0, 30, stretch=1.01),
             C.Grid.channel(np.linspace(0.0, 5.0, 31), lambda x: 0.7 * np.exp(0.3 * x))]
    k = 0
    for g in grids:
        for state in ("free", "jammed", "alternating", "queue", "mixed"):
            for lim in ("mc", "minmod", "vanleer"):
                ex = EXITS[k % 4][0]
                inl = C.InflowDensity((0.3, 0.9)[(k // 4) % 2] * fd.rho_max) if k % 3 else C.ClosedInlet()
                k += 1
                st = _Stepper(g, fd, inl, ex, C.Scheme("wb2", limiter=lim, rk=2), reference=True)
                rho0 = _state(state, g.n_cells, rng, fd.rho_max, fd.rho_c)
                dt = C.time_step(st.grid, st.fd, st.scheme)
                want, f_in, f_out = _stage_w_undistributed(st, rho0, dt)
                got = np.zeros_like(rho0)
                g_in, g_out = K.wb2_stage(rho0, got, rho0, 0.0, 1.0, dt, st.w, st.inv_w, st.wc, st.inv_A, st.cm,
                                          st.cp, st.cs, st.limiter, fd.kind, fd.params, fd.table, st.inlet_kind,
                                          st.rho_in, st.exit_kind, st.q_cap)
                assert np.max(np.abs(got - want)) <= 1e-13 * fd.rho_max
                assert np.max(np.abs(got - rho0)) > 1e-6  # the stage moves particles
                for x, y in ((g_in, f_in), (g_out, f_out)):
                    assert abs(x - y) <= 1e-13 * max(abs(y), 1e-300), (x, y)
