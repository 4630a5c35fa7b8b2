"""Peer engines (issue 16): LAMMPS for the hopper, JuPedSim for the crowd, through the same adapters.

Small scenes on each engine (tables with the same columns, particles conserved, exits detected,
seeds reproducible), refusals naming the engine, the missing-engine line, and (slow) LAMMPS's W at
D = 6 against pymunk's.
"""
from __future__ import annotations

import importlib
import math
import sys

import numpy as np
import pytest

from comparison.columns import ESCAPE_EVENT_COLUMNS, ORIFICE_TIME, SHELL_OCCUPANCY_COLUMNS, TRANSITION_COLUMNS
from comparison.models import schemas
from comparison.pipeline.scene import SceneError, validate
from comparison.pipeline.progress import silent

lammps_ok = importlib.util.find_spec("lammps") is not None
jps_ok = importlib.util.find_spec("jupedsim") is not None
needs_lammps = pytest.mark.skipif(not lammps_ok, reason="LAMMPS not installed (pip install 'egress[peers]')")
needs_jps = pytest.mark.skipif(not jps_ok, reason="JuPedSim not installed (pip install 'egress[peers]')")

HOPPER = {"model": "hopper", "hopper": {"orifice_width": 4.0, "duration": 6.0, "n_particles": 150, "width": 10.0},
          "sampling": {"transient": 1.0, "n_shells": 6}}
CROWD_EFFECTS = ["repulsion", "body_force", "walls"]
CROWD = {"model": "social_force", "effects": CROWD_EFFECTS,
         "crowd": {"n_pedestrians": 15, "room_width": 5.0, "room_depth": 5.0, "door_width": 1.0, "duration": 15.0}}


def _scene(base: dict, section: str, **keys) -> dict:
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    raw[section] = dict(raw.get(section, {}), **keys)
    return raw


def _run(raw: dict, seed: int):
    from comparison.models import adapter

    cfg = validate(raw, schemas())
    return adapter(cfg["model"]).run(cfg, seed=seed, progress=silent())


# ---------------------------------------------------------------------------------------- grains

@pytest.fixture(scope="module")
def hopper_pair():
    if not lammps_ok:
        pytest.skip("LAMMPS not installed")
    return (_run(_scene(HOPPER, "hopper", engine="pymunk"), 7), _run(_scene(HOPPER, "hopper", engine="lammps"), 7),
            _run(_scene(HOPPER, "hopper", engine="lammps"), 7))


@needs_lammps
def test_lammps_tables_match_pymunk_columns(hopper_pair):
    pm, lm, _ = hopper_pair
    assert set(lm.tables) == set(pm.tables) == {"events", "clogs", "shells", "transitions"}
    for name in pm.tables:
        assert list(lm.tables[name].columns) == list(pm.tables[name].columns), name
    # a hopper's events add the orifice-line crossing (comparison.columns.ORIFICE_TIME), in both engines
    assert tuple(lm.tables["events"].columns) == ESCAPE_EVENT_COLUMNS + (ORIFICE_TIME,)
    assert tuple(lm.tables["shells"].columns) == SHELL_OCCUPANCY_COLUMNS
    assert tuple(lm.tables["transitions"].columns) == TRANSITION_COLUMNS
    assert lm.summary["engine"] == "lammps" and pm.summary["engine"] == "pymunk"


@needs_lammps
def test_lammps_conserves_disks_and_detects_exits(hopper_pair):
    _, lm, _ = hopper_pair
    s = lm.summary
    assert s["balance"] == 0
    assert s["n_present"] + s["n_exits"] + s["n_removed"] - s["n_injected"] == 150
    assert s["n_exits"] > 20 and s["n_outside"] == 0
    # the stiffness aims at 2 % d collision overlaps (notes: 1.8-2.2 % d measured at this k_n)
    assert 0.0 < s["max_penetration"] < 0.05
    ev = lm.tables["events"]
    assert ev["particle"].is_unique and np.all(np.diff(ev["t"].to_numpy()) >= 0)


@needs_lammps
def test_lammps_seed_reproducible(hopper_pair):
    _, a, b = hopper_pair
    assert np.array_equal(a.tables["events"]["t"].to_numpy(), b.tables["events"]["t"].to_numpy())


@needs_lammps
def test_lammps_same_filling_as_pymunk():
    # the LAMMPS engine builds the pymunk hopper with the same stream and copies its disks
    from discrete import hopper as hp
    from discrete import hopper_lammps as hl

    p = hl.validate_params(4.0, 1.0, 5, None, dict(n_particles=100, width=10.0))
    rng = np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0])
    eng = hl._Lammps(p, rng)
    try:
        rng2 = np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0])
        base = hp._Hopper(hp.validate_params(4.0, 1.0, 5, None, dict(n_particles=100, width=10.0)), rng2)
        assert np.array_equal(eng.radii, base.radii)
        x0 = np.array([b.position for b in base.bodies])
        assert np.allclose(eng.reader.pos, x0, atol=1e-12) or eng.relaxed > 0
    finally:
        eng.close()


def test_contact_constants_from_the_overlap_target():
    from discrete.hopper_lammps import contact_constants

    c = contact_constants(0.02, 25, 0.45, 0.01)
    # notes: k_n = 2e4 gave 1.8-2.2 % d; the contact time of the lightest pair ~ 0.0128 -> dt 5e-4
    assert 1.9e4 < c["kn"] < 2.1e4
    assert c["dt_md"] == pytest.approx(5e-4)
    assert c["steps_per_contact_actual"] >= 25
    # halving the target quadruples k_n and halves the step
    c2 = contact_constants(0.01, 25, 0.45, 0.01)
    assert c2["kn"] == pytest.approx(4 * c["kn"])
    assert c2["dt_md"] <= c["dt_md"] / 2 + 1e-12


@pytest.mark.parametrize("section,key,value,word", [
    ("solver", "iterations", 20, "pymunk"),
    ("solver", "collision_slop", 0.02, "pymunk"),
])
def test_lammps_refuses_pymunk_keys(section, key, value, word):
    raw = _scene(_scene(HOPPER, "hopper", engine="lammps"), section, **{key: value})
    with pytest.raises(SceneError, match=rf"{section}\.{key}.*engine = 'lammps'"):
        validate(raw, schemas())


def test_pymunk_refuses_lammps_keys():
    raw = _scene(HOPPER, "solver", overlap_target=0.01)
    with pytest.raises(SceneError, match=r"solver\.overlap_target.*engine = 'pymunk'"):
        validate(raw, schemas())


def test_lammps_refuses_a_wedge():
    raw = _scene(HOPPER, "hopper", engine="lammps", f=0.5)
    with pytest.raises(SceneError, match=r"f: .*hopper.engine = 'lammps'"):
        validate(raw, schemas())


def test_missing_lammps_gives_one_line_naming_the_extra(monkeypatch):
    from discrete import _lammps_import as li
    from discrete import hopper as hp

    li.lammps_class.cache_clear()
    monkeypatch.setitem(sys.modules, "lammps", None)  # import lammps -> ImportError
    try:
        with pytest.raises(ImportError) as ei:
            hp.run(orifice_width=4.0, duration=1.0, seed=0, n_particles=50, width=10.0, engine="lammps")
        msg = str(ei.value)
        assert "egress[peers]" in msg and "\n" not in msg and "lammps" in msg
    finally:
        li.lammps_class.cache_clear()


# ---------------------------------------------------------------------------------------- crowd

@pytest.fixture(scope="module")
def crowd_runs():
    if not jps_ok:
        pytest.skip("JuPedSim not installed")
    return {e: _run(_scene(CROWD, "crowd", engine=e), 11) for e in ("egress", "jupedsim-sfm", "jupedsim-cfsm")}


@needs_jps
def test_jupedsim_tables_match_egress_columns(crowd_runs):
    ref = crowd_runs["egress"]
    for e in ("jupedsim-sfm", "jupedsim-cfsm"):
        r = crowd_runs[e]
        assert set(r.tables) == set(ref.tables)
        for name in ref.tables:
            assert list(r.tables[name].columns) == list(ref.tables[name].columns), (e, name)
        assert r.summary["engine"] == e and r.summary["engine_error"] == ""


@needs_jps
def test_jupedsim_conserves_people_and_detects_exits(crowd_runs):
    for e in ("jupedsim-sfm", "jupedsim-cfsm"):
        s = crowd_runs[e].summary
        assert s["n_evacuated"] + s["n_in_room_at_end"] + s["n_not_entered_at_end"] == s["n_pedestrians"]
        ev = crowd_runs[e].tables["events"]
        assert len(ev) >= 5, e  # a 1 m door and 15 s: several people pass on every model
        assert ev["particle"].is_unique and np.all(np.diff(ev["t"].to_numpy()) >= 0)
        assert s["n_evacuated"] == len(ev)
        assert s["n_evacuated"] <= 15


@needs_jps
def test_jupedsim_same_starts_and_radii_as_egress():
    from discrete import crowd_jupedsim as cj
    from discrete import social_force as sf

    kw = dict(n_pedestrians=12, room_width=5.0, room_depth=5.0, door_width=1.0, duration=0.5, seed=4,
              effects=CROWD_EFFECTS, shells=False, trajectories=True, sample_dt=0.5)
    a = sf.run(**kw)
    b = cj.run(engine="jupedsim-cfsm", **kw)
    assert np.allclose(a.final["r"], b.final["r"])
    ta = a.trajectories[a.trajectories.frame == 0].sort_values("particle")
    tb = b.trajectories[b.trajectories.frame == 0].sort_values("particle")
    assert np.allclose(ta[["x", "y"]].to_numpy(), tb[["x", "y"]].to_numpy())


@needs_jps
def test_jupedsim_shells_count_on_the_same_accessible_area_as_egress():
    from discrete import crowd_jupedsim as cj
    from discrete import social_force as sf

    kw = dict(n_pedestrians=20, door_width=1.0, desired_speed=1.0, duration=1.0, seed=3, room_width=6.0,
              room_depth=6.0, effects=CROWD_EFFECTS, n_shells=5)
    a = sf.run(**kw).shells.groupby("shell").area.first()
    b = cj.run(engine="jupedsim-cfsm", **kw).shells.groupby("shell").area.first()
    np.testing.assert_allclose(b.to_numpy(), a.to_numpy(), rtol=1e-12)
    # the walls thickened by the mean radius: less than the geometric half-annuli
    assert a.iloc[1] < math.pi * ((0.5 + 0.6) ** 2 - 0.5 ** 2) / 2


@needs_jps
def test_jupedsim_seed_reproducible():
    from discrete import crowd_jupedsim as cj

    kw = dict(n_pedestrians=10, room_width=5.0, room_depth=5.0, door_width=1.0, duration=8.0, seed=2,
              effects=CROWD_EFFECTS, shells=False)
    a, b = cj.run(engine="jupedsim-sfm", **kw), cj.run(engine="jupedsim-sfm", **kw)
    assert np.array_equal(a.exit_times, b.exit_times)


@pytest.mark.parametrize("engine,patch,pattern", [
    ("jupedsim-sfm", {}, r"'friction' cannot be honoured by crowd.engine = 'jupedsim-sfm'"),
    ("jupedsim-cfsm", {"forces": {"A": 100.0}}, r"forces.A: .*crowd.engine = 'jupedsim-cfsm'"),
    ("jupedsim-sfm", {"forces": {"B_wall": 0.2}, "effects": CROWD_EFFECTS}, r"B_wall.*'jupedsim-sfm'"),
    ("jupedsim-cfsm", {"effects": CROWD_EFFECTS + ["fluctuations"]}, r"'fluctuations'.*'jupedsim-cfsm'"),
    ("jupedsim-avm", {"numerics": {"dt_max": 0.01}, "effects": CROWD_EFFECTS}, r"dt_max.*'jupedsim-avm'"),
])
def test_jupedsim_refusals_name_the_engine(engine, patch, pattern):
    raw = _scene({"model": "social_force", "crowd": dict(CROWD["crowd"])}, "crowd", engine=engine)
    for k, v in patch.items():
        raw[k] = v
    with pytest.raises(SceneError, match=pattern):
        validate(raw, schemas())


def test_missing_jupedsim_gives_one_line_naming_the_extra(monkeypatch):
    from discrete import crowd_jupedsim as cj

    monkeypatch.setitem(sys.modules, "jupedsim", None)
    with pytest.raises(ImportError) as ei:
        cj.run(engine="jupedsim-cfsm", n_pedestrians=5, room_width=5.0, room_depth=5.0, duration=1.0,
               effects=CROWD_EFFECTS)
    msg = str(ei.value)
    assert "egress[peers]" in msg and "jupedsim-cfsm" in msg and "\n" not in msg


@needs_jps
@pytest.mark.parametrize("extra, pattern", [
    (dict(n_pedestrians=5, starts=[[0.0, 1.0, 1.0], [0.0, 2.0, 2.0]]), "n_pedestrians: 5 but starts has 2 rows"),
    (dict(n_pedestrians=4, door_width=2.0, outward=(0.0, -1.0), door=((1.5, 0.0), (2.5, 0.0)),
          walls=[((0, 0), (0, 4)), ((0, 4), (4, 4)), ((4, 4), (4, 0)), ((4, 0), (2.5, 0)), ((1.5, 0), (0, 0))]),
     "door_width: 2.0 differs from the door's length 1 m"),
])
def test_jupedsim_refuses_what_egress_refuses(extra, pattern):
    # the same bad input discrete.social_force.run refuses, never silently ignored by the peer
    from discrete import crowd_jupedsim as cj

    with pytest.raises(ValueError, match=pattern):
        cj.run(engine="jupedsim-cfsm", duration=0.5, effects=CROWD_EFFECTS, **extra)


# ---------------------------------------------------------------------------------------- slow

@needs_lammps
@pytest.mark.slow
def test_lammps_flow_rate_matches_pymunk_at_D6():
    # notes/lammps.md (N = 1200, width 40, one seed, t = 15-80): pymunk 14.69 +- 0.10, LAMMPS 14.40 +- 0.24,
    # i.e. -2.0 % +- 1.8 %. Allowed: the 5 % goal plus two combined standard errors of this run.
    from comparison.analysis.granular import block_rates, block_se
    from discrete import hopper as hp

    kw = dict(orifice_width=6.0, duration=60.0, seed=16, n_particles=1200, width=40.0, transient=10.0,
              record_shells=False)
    W, se = {}, {}
    for eng in ("pymunk", "lammps"):
        r = hp.run(engine=eng, **kw)
        b = block_rates(r.exit_times, t_start=10.0, t_end=60.0)
        W[eng], se[eng] = b.mean(), block_se(b)
    rel = W["lammps"] / W["pymunk"] - 1
    tol = 0.05 + 2 * np.hypot(se["lammps"] / W["lammps"], se["pymunk"] / W["pymunk"])
    assert abs(rel) <= tol, (W, se)


def test_report_section_skips_missing_engines_with_the_reason(monkeypatch, tmp_path):
    from comparison.studies import peers

    reasons = {"lammps": "hopper.engine = 'lammps' needs LAMMPS ... pip install 'egress[peers]'",
               "jupedsim-sfm": "crowd.engine = 'jupedsim-sfm' needs JuPedSim ... pip install 'egress[peers]'"}
    monkeypatch.setattr(peers, "engine_available", lambda e: reasons.get(e, ""))
    cfg = dict(peers.SCALES["quick"], tp_hopper=dict(orifice_width=4.0, width=10.0, fill_height=8.0, duration=2.0),
               tp_crowd=dict(n_pedestrians=8, room_width=4.0, room_depth=4.0, door_width=1.0, duration=3.0))
    monkeypatch.setitem(peers.SCALES, "quick", cfg)
    sec = peers.reproduce(tmp_path, scale="quick", seed=1)
    assert "Grains: skipped** — " + reasons["lammps"] in sec.markdown
    assert "Crowd: skipped** — " + reasons["jupedsim-sfm"] in sec.markdown
    assert sec.summary["skipped"] == reasons
    assert set(sec.summary["throughput"]) == {"hopper/pymunk", "crowd/egress"}
    assert (tmp_path / "peers_throughput.csv").exists()
