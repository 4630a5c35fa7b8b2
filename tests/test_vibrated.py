"""The vibrated hopper (effect ``vibration``, issue 17): the container moves as a kinematic body,
y(t) = A sin(2 pi f t); exits, walls, clogs and shells are measured in its frame."""
from __future__ import annotations

import math
import time

import numpy as np
import pymunk
import pytest

from discrete import hopper as hp

TINY = dict(n_particles=120, width=10.0, transient=1.0, n_shells=4)
VIB = ("polydispersity", "restitution", "reinjection", "vibration")


def _A(gamma: float, f: float) -> float:
    return gamma / (2 * math.pi * f) ** 2


def test_amplitude_zero_is_the_unvibrated_run_bit_for_bit():
    kw = dict(orifice_width=3.0, duration=5.0, seed=4, **TINY)
    off = hp.run(effects=VIB[:-1], **kw)
    zero = hp.run(effects=VIB, vibration_amplitude=0.0, vibration_frequency=2.0, **kw)
    assert np.array_equal(off.exit_times, zero.exit_times) and off.exit_times.size > 10
    assert off.shells.equals(zero.shells)
    assert zero.diagnostics["vibration_gamma"] == 0.0 and "vibration_gamma" not in off.diagnostics


def test_frequency_at_the_step_resolution_limit_is_refused():
    # dt = 0.01: f = 5 leaves exactly 20 steps per period (allowed), f = 6 leaves 16.7 (refused)
    hp.validate_params(3.0, 1.0, 0, VIB, dict(vibration_frequency=5.0, vibration_amplitude=0.001))
    with pytest.raises(hp.HopperError, match=r"vibration_frequency: 6 leaves 16.7 steps .* allowed: "
                                             r"vibration_frequency <= 5"):
        hp.validate_params(3.0, 1.0, 0, VIB, dict(vibration_frequency=6.0, vibration_amplitude=0.001))
    with pytest.raises(hp.HopperError, match="vibration_amplitude"):
        hp.validate_params(3.0, 1.0, 0, VIB, dict(vibration_amplitude=-0.1))


def _closed_run(gamma: float, f: float, duration: float, seed: int = 1):
    """A vibrated silo whose orifice is closed by a segment on the container body; the centre of
    mass height in the container's frame at every progress call."""
    p, hop, _ = hp.build(3.0, seed=seed, effects=["polydispersity", "restitution", "vibration"],
                         vibration_amplitude=_A(gamma, f), vibration_frequency=f, chunk_steps=50,
                         record_shells=False, **{k: v for k, v in TINY.items() if k != "n_shells"})
    lid = pymunk.Segment(hop.wall_body, (-hop.x_edge, 0.0), (hop.x_edge, 0.0), hp.WALL_RADIUS)
    hop.space.add(lid)
    p = dict(p, duration=float(duration))
    com = []

    def progress(frac, msg=""):
        rd = hop.reader
        com.append(rd.pos[rd.present, 1].mean())

    loop = hp._Loop(hop, p, np.random.default_rng(seed), progress, time.perf_counter())
    res = loop.run()
    return res, np.array(com[1:])


def test_vibrated_closed_silo_conserves_particles_and_does_not_drift():
    # Gamma = 0.5 at f = 2: the pile moves with the container; in its frame nothing leaves, nothing
    # crosses a wall, and the centre of mass settles and then stays put (no net climb or sink
    # from the kinematic walls: their position is set exactly each step)
    res, com = _closed_run(0.5, 2.0, 20.0)
    d = res.diagnostics
    assert d["n_exits"] == 0 and d["n_outside"] == 0 and d["balance"] == 0 and d["n_present"] == 120
    late = com[len(com) // 2:]
    t = np.arange(late.size)
    slope = np.polyfit(t, late, 1)[0] * late.size  # drift over the second half (d)
    assert abs(slope) < 0.05 and np.ptp(late) < 0.1


def test_strong_vibration_throws_grains_off_the_floor_and_stays_sound():
    # Gamma = 3 > 1: the floor accelerates downward faster than g, grains leave it every period
    res, com = _closed_run(3.0, 2.0, 10.0)
    d = res.diagnostics
    assert d["n_outside"] == 0 and d["balance"] == 0 and math.isfinite(d["max_speed"])
    assert d["max_penetration"] < 0.15
    assert d["vibration_gamma"] == pytest.approx(3.0)


def test_weak_vibration_keeps_the_flow_rate():
    # Gamma = 0.05 << 1 at f = 1 (A = 0.0013 d): the pile rides the container; W of a free-flowing
    # silo stays within its error of the unvibrated W (block means of 5 time units, 3 SE combined)
    from comparison.analysis.granular import block_rates, block_se
    kw = dict(orifice_width=3.5, duration=21.0, seed=6, n_particles=160, width=12.0, transient=1.0,
              record_shells=False)
    rates = {}
    for name, extra in (("off", dict(effects=VIB[:-1])),
                        ("on", dict(effects=VIB, vibration_amplitude=_A(0.05, 1.0), vibration_frequency=1.0))):
        r = hp.run(**kw, **extra)
        b = block_rates(r.exit_times, t_start=1.0, t_end=21.0)
        rates[name] = (b.mean(), block_se(b))
        assert r.diagnostics["n_outside"] == 0 and r.diagnostics["balance"] == 0
    (w0, s0), (w1, s1) = rates["off"], rates["on"]
    assert w0 > 3.0
    assert abs(w1 - w0) < 3 * math.hypot(s0, s1)


def test_vibrated_scene_runs_and_reports_gamma(tmp_path):
    import json

    import pandas as pd

    from comparison.runs.runner import load_scene, run_scene
    from comparison.pipeline.scene import SceneError

    cfg = load_scene("hopper_vibrated", ["hopper.duration=12", "hopper.n_particles=120", "hopper.width=10",
                                         "sampling.transient=1"])
    run_scene(cfg, tmp_path / "v", seed=2)
    summary = json.loads((tmp_path / "v" / "run.json").read_text())["summary"]
    assert summary["vibration_gamma"] == pytest.approx(2.0)
    assert summary["balance"] == 0 and summary["n_outside"] == 0
    clogs = pd.read_parquet(tmp_path / "v" / "clogs.parquet")
    assert set(clogs["method"]) <= {"spontaneous", "open"}  # no protocol: arrests end by themselves
    with pytest.raises(SceneError, match="hopper.vibration_amplitude: applies only with the effect 'vibration'"):
        load_scene("hopper", ["hopper.vibration_amplitude=0.1"])
    with pytest.raises(SceneError, match="vibration_frequency"):
        load_scene("hopper_vibrated", ["hopper.vibration_frequency=8"])


TINY_STUDY = dict(
    keys=dict(width=6.0, fill_height=6.0, t_clog=2.0), frequency=1.0, gammas=[2.0], friction=0.5,
    D={0.0: [2.4]}, replicates=1, duration=12.0, transient=2.0, reference_replicates=1, reference_duration=8.0,
    flow_keys=dict(width=8.0, fill_height=6.0), flow_D=[3.0], flow_replicates=1, flow_duration=7.0,
    min_tail=5, n_resamples=19, n_gof=0,
)


def test_study_tiny_scale(tmp_path, monkeypatch):
    from comparison.studies import vibrated as vs
    monkeypatch.setitem(vs.SCALES, "tiny", TINY_STUDY)
    sec = vs.reproduce(tmp_path, scale="tiny", seed=3, workers=1, cache=tmp_path / "cache")
    for f in sec.files:
        assert (tmp_path / f).exists(), f
    import pandas as pd
    cases = pd.read_csv(tmp_path / "vibrated_cases.csv")
    assert len(cases) == 1 and (cases.exits > 0).all()
    assert (cases.t_clog >= cases.t_perm).all() and (cases.t_clog >= 2.0).all()
    tails = pd.read_csv(tmp_path / "vibrated_alpha.csv")
    assert {"alpha", "ci_lo", "ci_hi", "t_clog", "t_perm", "gof_p", "alpha_data", "alpha_floor", "alpha_2x"} <= set(
        tails.columns)
    ref = pd.read_csv(tmp_path / "vibrated_reference.csv")
    assert len(ref) == 1 and {"n_ended", "longest_ended", "n_open", "open_min"} <= set(ref.columns)
    assert "Vibrated silo" in sec.title and "Unvibrated reference" in sec.markdown
    ids = {c.id for c in sec.claims}
    assert "vibrated.d_c_mu0_gamma2" in ids and "vibrated.unvibrated_longest_stop_mu0" in ids
    # the cache: a second call reads every run back and gives the same tables
    n_cached = len(list((tmp_path / "cache").glob("*.pkl")))
    assert n_cached == 4  # 1 vibrated + 1 reference + 2 flow runs (unvibrated and Gamma = 2)
    sec2 = vs.reproduce(tmp_path / "again", scale="tiny", seed=3, workers=1, cache=tmp_path / "cache")
    assert pd.read_csv(tmp_path / "again" / "vibrated_cases.csv").drop(columns=["wall_s"]).equals(
        cases.drop(columns=["wall_s"]))
    assert [c.to_json() for c in sec2.claims] == [c.to_json() for c in sec.claims]


def test_an_unresolved_case_is_no_result():
    import pandas as pd

    from comparison.analysis.vibrated import tail_table
    from comparison.studies import vibrated as vb

    res = [{"diagnostics": {"max_penetration": 0.05, "n_outside": 0}},
           {"diagnostics": {"max_penetration": 0.2, "n_outside": 0}}]
    r = vb._resolution(res)
    assert r == {"max_penetration": 0.2, "n_outside": 0, "resolved": False}
    assert vb._resolution(res[:1])["resolved"]
    cases = pd.DataFrame([dict(friction=0.0, gamma=2.0, D=2.0, n_open=0, stopped_fraction=0.1, resolved=False)])
    key = (0.0, 2.0, 2.0)
    lapses = {key: np.random.default_rng(0).pareto(1.5, 500) + 0.1}
    th = {key: dict(t_clog=2.0, t_data=2.0, t_floor=2.0, t_perm=0.0, rule="floor", ref_over_floor=0, ref_over_data=0,
                    n_between=0)}
    a = tail_table(cases, lapses, th, min_tail=10, n_bootstrap=0)
    assert a.verdict.iloc[0] == "unresolved" and np.isnan(a.alpha.iloc[0])


def test_widths_added_to_the_full_grid_keep_every_measured_run():
    """``D_added`` (issue 26): the widths added to the measured full-scale grid run after it, so every
    case already measured keeps its case index, hence its seed and its cached run (the cache is keyed
    by the run's keywords); the quick scale has none and its tasks are those of the grid alone."""
    from comparison.studies import vibrated as vs

    assert "D_added" not in vs.SCALES["quick"]
    full = vs.SCALES["full"]
    assert full.get("D_added")
    # the measured grid itself, in run order: changing it would re-seed (and re-run) every case after the change
    assert vs._case_keys(dict(full, D_added=None)) == [
        (mu, g, D) for mu, Ds in ((0.0, [1.6, 1.8, 2.0, 2.3, 2.6]), (0.5, [2.8, 3.2, 3.6, 4.0]))
        for g in (1.5, 2.0) for D in Ds]
    for name, cfg in vs.SCALES.items():
        grid = {k: v for k, v in cfg.items() if k not in ("D_added", "replicates_added")}
        for build in (vs.arrest_tasks, vs.reference_tasks):
            k0, t0 = build(seed=1234, cfg=grid)
            k1, t1 = build(seed=1234, cfg=cfg)
            assert k1[:len(k0)] == k0 and t1[:len(t0)] == t0, (name, build.__name__)
            assert [t["seed"] for t in t1[:len(t0)]] == [t["seed"] for t in t0]
            assert len({t["seed"] for t in t1}) == len(t1)  # the added runs have seeds of their own
            assert {vs._task_key(t) for t in t0} <= {vs._task_key(t) for t in t1}
            if name == "quick":
                assert t1 == t0
    keys = vs._case_keys(full)
    added = keys[len(vs._case_keys(dict(full, D_added=None))):]
    tiers = vs._tiers(full)
    assert sorted(added) == sorted((mu, g, float(D)) for tier in tiers for mu, Ds in tier.items()
                                   for g in full["gammas"] for D in Ds)
    ref = vs.reference_keys(full)
    assert ref[:9] == sorted({(mu, D) for mu, _, D in keys[:len(keys) - len(added)]})
    assert sorted(ref[9:]) == sorted({(mu, D) for mu, _, D in added})
    # each tier runs after every tier before it: adding one leaves the earlier tiers' runs as they were
    for n in range(1, len(tiers)):
        for build in (vs.arrest_tasks, vs.reference_tasks):
            k0, t0 = build(seed=1234, cfg=dict(full, D_added=tiers[:n], replicates_added=None))
            k1, t1 = build(seed=1234, cfg=dict(full, D_added=tiers[:n + 1], replicates_added=None))
            assert k1[:len(k0)] == k0 and t1[:len(t0)] == t0, (n, build.__name__)
    assert vs._tiers(dict(full, D_added=tiers[0])) == tiers[:1]  # one grid is one tier
    with pytest.raises(ValueError, match="D_added"):
        vs._case_keys(dict(full, D_added={0.0: [1.6]}))
    with pytest.raises(ValueError, match="D_added"):
        vs._case_keys(dict(full, D_added=[{0.0: [1.2]}, {0.0: [1.2]}]))


def test_runs_added_to_a_case_keep_every_measured_run():
    """``replicates_added`` (issue 26): a case's added runs are its replicates R, R + 1, ... on the
    same seed stream, appended after every case's first R runs: the runs already made keep their
    keywords, the added ones are those a scale with more replicates would have run, and
    :func:`case_task_index` gives each case all of its runs."""
    from comparison.studies import vibrated as vs

    full = vs.SCALES["full"]
    extra = full.get("replicates_added")
    assert extra
    R = full["replicates"]
    base = dict(full, replicates_added=None)
    k0, t0 = vs.arrest_tasks(seed=1234, cfg=base)
    k1, t1 = vs.arrest_tasks(seed=1234, cfg=full)
    assert k1 == k0 and t1[:len(t0)] == t0
    assert len(t1) == len(t0) + sum(extra.values())
    assert len({t["seed"] for t in t1}) == len(t1)
    idx = vs.case_task_index(full, len(k1))
    assert sorted(i for ix in idx for i in ix) == list(range(len(t1)))
    n_more = max(extra.values())
    _, t_more = vs.arrest_tasks(seed=1234, cfg=dict(base, replicates=R + n_more))
    for c, key in enumerate(k1):
        n = R + extra.get(key, 0)
        assert len(idx[c]) == n
        assert [t1[i] for i in idx[c]] == t_more[c * (R + n_more):c * (R + n_more) + n], key
    assert vs.case_task_index(base, len(k0)) == [list(range(c * R, (c + 1) * R)) for c in range(len(k0))]
    with pytest.raises(ValueError, match="replicates_added"):
        vs.arrest_tasks(seed=1234, cfg=dict(full, replicates_added={(0.0, 1.5, 9.9): 2}))


def test_distribution_tests_seed_cases_in_run_order():
    """A case added after the grid takes the next Monte Carlo seed: the grid's p-values do not move,
    and the rows come sorted by width."""
    import pandas as pd

    from comparison.studies import vibrated as vs

    rng = np.random.default_rng(5)
    frames = [pd.DataFrame(dict(friction=0.0, gamma=2.0, D=D, size=rng.geometric(0.2, 40),
                                flow_time=rng.exponential(1.0, 40))) for D in (1.6, 1.8, 1.4)]
    grid = [(0.0, 2.0, 1.6), (0.0, 2.0, 1.8)]
    a = vs.distribution_tests(pd.concat(frames[:2]), n_resamples=19, seed=1)
    b = vs.distribution_tests(pd.concat(frames), n_resamples=19, seed=1, order=grid + [(0.0, 2.0, 1.4)])
    assert list(b.D) == [1.4, 1.6, 1.8]
    pd.testing.assert_frame_equal(b.iloc[1:].reset_index(drop=True), a)
