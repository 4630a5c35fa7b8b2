"""Chunked runs (progress, Ctrl-C, chunk-size invariance) and the transition record of the shell model."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from continuum import shell_model as sm


def _same(a: sm.ShellRun, b: sm.ShellRun) -> None:
    assert np.array_equal(a.outflow, b.outflow)
    assert np.array_equal(a.inflow, b.inflow)
    assert np.array_equal(a.final_occupancy, b.final_occupancy)
    # the Kahan-compensated diagnostics carry across chunks: bit-identical, not just close
    assert (a.balance_max, a.balance_total, a.total_in, a.total_out) == \
           (b.balance_max, b.balance_total, b.total_in, b.total_out)


@pytest.mark.parametrize("kw", [dict(variant="paper"), dict(variant="paper", binomial_n="stochastic"),
                                dict(variant="particles"), dict(variant="paper", coordination_noise=False),
                                dict(variant="paper", inflow_rule="eq_min")])
def test_result_does_not_depend_on_chunk_size(kw):
    base = dict(r0_over_dr=4.0, steps=6000, burn_in=1500, seed=42, n_shells=30, **kw)
    ref = sm.run(**base)
    for chunk in (1, 997, 1500, 10**6):
        _same(ref, sm.run(chunk_steps=chunk, **base))


def test_transitions_do_not_depend_on_chunk_size_and_recording_changes_nothing():
    base = dict(r0_over_dr=5.0, steps=4000, burn_in=3000, seed=7, n_shells=30)
    plain = sm.run(**base)
    a = sm.run(record_transitions=True, **base)
    b = sm.run(record_transitions=True, chunk_steps=333, **base)
    _same(plain, a)          # recording draws nothing extra
    pd.testing.assert_frame_equal(a.transitions_frame(), b.transitions_frame())
    with pytest.raises(ValueError, match="record_transitions"):
        plain.transitions_frame()


def test_progress_is_called_between_chunks_and_can_stop_the_run():
    calls = []
    sm.run(r0_over_dr=5.0, steps=5000, burn_in=0, seed=1, chunk_steps=1000,
           progress=lambda f, m: calls.append(f))
    assert calls == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])

    # Ctrl-C arrives as KeyboardInterrupt between chunks: the run stops there, no result.
    seen = []

    def interrupt(f, m):
        seen.append(f)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sm.run(r0_over_dr=5.0, steps=100_000, burn_in=0, seed=1, chunk_steps=1000, progress=interrupt)
    assert len(seen) == 2


def test_default_chunk_is_bounded_work():
    # CHUNK_WORK (4e6) cell-updates per compiled call: 0.04-0.2 s at the benchmarked 2e7-1e8 updates/s, so
    # Ctrl-C waits at most about that long (the rate itself is in benchmarks/, never asserted)
    for cells in (2, 31, 301, 3001, 10**6):
        c = sm.default_chunk_steps(cells)
        assert c >= 1 and (c * cells <= sm.CHUNK_WORK or c == 1)
        assert sm.default_chunk_steps(cells, True) * cells <= max(sm.CHUNK_TRANSITION_ROWS, cells)
    with pytest.raises(ValueError, match="chunk_steps"):
        sm.run(r0_over_dr=5.0, steps=10, seed=1, chunk_steps=0)


def test_interrupted_ensemble_stops_workers():
    # the consumer abandons the ensemble after the first member; the other workers stop at
    # their next chunk boundary (pool shut down in the generator's finally) instead of running on
    it = sm.ensemble_runs(r0_over_dr=[5.0], members=4, seed=3, steps=2000, workers=2, chunk_steps=100)
    r0, i, res = next(it)
    assert i == 0 and res.outflow.size == 2000
    it.close()


def test_transition_columns_and_rows_only_where_drawn():
    res = sm.run(r0_over_dr=5.0, steps=3000, seed=2, n_shells=30, record_transitions=True)
    tr = res.transitions_frame()
    assert tuple(tr.columns) == sm.TRANSITION_COLUMNS
    burn = res.params["burn_in"]
    assert tr.t.min() >= burn and tr.t.max() < burn + 3000 and (tr.dt == 1).all()
    assert tr.shell.between(1, 30).all()
    g = res.geometry.set_index("shell")
    assert np.allclose(tr.r, g.r.loc[tr.shell].to_numpy()) and np.allclose(tr.area, g.area.loc[tr.shell].to_numpy())
    # a draw needs a non-empty sender and a receiver with free space
    assert (tr.density > 0).all() and (tr.density_inner < 1).all()
    assert ((tr.moved >= 0) & (tr.moved <= tr.n)).all()
    # trials = max(1, round(N_j)) (binomial_n = "round")
    nj = tr.density * tr.area
    assert np.array_equal(tr.n.to_numpy(), np.maximum(1, np.floor(nj.to_numpy() + 0.5)).astype(int))


def test_clogged_interface_records_no_draw():
    # r0 = 2 < 1/gamma: the full first shell has p(rho_max, r0) = 0, no binomial at interface 1
    res = sm.run(r0_over_dr=2.0, steps=2000, seed=1, record_transitions=True)
    tr = res.transitions_frame()
    full = tr[(tr.shell == 1) & (tr.density >= 1.0)]
    assert len(full) == 0


@pytest.mark.parametrize("variant", ["paper", "particles"])
def test_transitions_recover_p_unobstructed(variant):
    # The calibration round trip's first check: k ~ Binomial(m, P) with P = p(rho_j, r_j) (paper)
    # or p * q_{j-1} (particles), so sum k - sum m P over any set of rows has variance
    # sum m P (1 - P) exactly. Per density bin the z-score must stay within 4.5 (12 bins: a
    # false alarm has probability < 1e-4); a wrong p (e.g. the receiving shell's) gives |z| >> 10.
    res = sm.run(r0_over_dr=4.0, steps=20000, seed=5, n_shells=40, variant=variant, record_transitions=True)
    tr = res.transitions_frame()
    fill = tr.density.to_numpy()
    if variant == "particles":
        cap = res.geometry.capacity.to_numpy()
        fill = (tr.density * tr.area).to_numpy() / cap[tr.shell]
    P = sm.p_unobstructed(np.minimum(fill, 1.0), tr.r.to_numpy())
    if variant == "particles":
        cap = res.geometry.capacity.to_numpy()
        P = P * (1.0 - (tr.n_inner.to_numpy() / cap[tr.shell - 1]))
    m, k = tr.n.to_numpy(float), tr.moved.to_numpy(float)
    bins = np.quantile(fill, np.linspace(0, 1, 13))
    idx = np.clip(np.searchsorted(bins, fill, side="right") - 1, 0, 11)
    zs = []
    for b in range(12):
        s = idx == b
        var = np.sum(m[s] * P[s] * (1 - P[s]))
        if var > 0:
            zs.append((k[s].sum() - np.sum(m[s] * P[s])) / math.sqrt(var))
    assert len(zs) >= 6
    assert np.max(np.abs(zs)) < 4.5, zs
    # and a wrong law is detected: p with beta = 2 instead of 3
    Pw = sm.p_unobstructed(np.minimum(fill, 1.0), tr.r.to_numpy(), beta=2.0)
    if variant == "particles":
        Pw = Pw * (1.0 - (tr.n_inner.to_numpy() / cap[tr.shell - 1]))
    zw = (k.sum() - np.sum(m * Pw)) / math.sqrt(np.sum(m * Pw * (1 - Pw)))
    assert abs(zw) > 10


def test_scene_writes_transitions_and_estimates_bytes():
    from comparison.models import shell as adapter
    from comparison.pipeline.progress import silent
    from comparison.runs.runner import load_scene

    cfg = load_scene("scenes/fig2.toml", ["shell.steps=2000", "shell.n_shells=30", "shell.record_transitions=true"])
    out = adapter.run(cfg, seed=1, progress=silent())
    tr = out.tables["transitions"]
    assert tuple(tr.columns) == sm.TRANSITION_COLUMNS and len(tr) > 0
    assert adapter.estimate_output_bytes(cfg) >= 2000 * 24 + len(tr) * 80
    # the example: 3e8 steps would write ~7 GB of outflow alone; the estimate says so up front
    big = load_scene("scenes/fig2.toml", ["shell.steps=300000000"])
    assert adapter.estimate_output_bytes(big) >= 300_000_000 * 24


def test_transitions_without_noise_refused():
    from comparison.runs.runner import load_scene
    from comparison.pipeline.scene import SceneError

    with pytest.raises(SceneError, match="record_transitions"):
        load_scene("scenes/fig2.toml", ["shell.record_transitions=true", 'effects=["inflow"]'])
