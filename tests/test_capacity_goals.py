"""Issue 27's goals as claims (comparison.studies.capacity.goal_runs / goal_claims): the verdicts
are decided by the numbers, each goal can fail, and the per-run table holds what the claims say."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparison.pipeline.claims import Claim, claims_to_json
from comparison.studies import capacity as C


def _goal(members=5, *, lost=0, overlap=0.03, force=3000.0, cap_err=0.02, nt=0.03, outlier=None):
    rows = []
    for j, r in enumerate(C.ROOMS):
        for i in range(members):
            for role, s in (("replay", "joint"), ("held out", f"loo:{r}")):
                ce = cap_err + 0.01 * (i - members // 2)
                if outlier is not None and role == "held out" and r == outlier and i == 0:
                    ce = 0.2
                rows.append(dict(role=role, set=s, room=r, member=i, seed=100 * j + i, n_exp=75, n_sim=75 - lost, n_never=0,
                                 n_missing=lost if (role == "replay" and i == 1) else 0, n_left=0, stalled=False,
                                 max_overlap_pair_m=overlap if i == 2 else 0.01, max_force_N=force if i == 3 else 900.0,
                                 time_above_1kN_s=0.0, cap_err=ce, nt_rel=nt, capacity_sim=1.0, capacity_exp=1.0,
                                 nt_mad=1.0, wall_crossings=0))
    return pd.DataFrame(rows)


def _widths(sf=(2.0, 2.1, 2.2)):
    return pd.DataFrame([dict(width_m=w, member=i, seed=i, n_out=120, capacity=f * w, specific_flow=f + 0.01 * i)
                         for w, f in zip(C.GOAL_WIDTHS, sf) for i in range(2)])


def _by_id(claims):
    return {c.id: c for c in claims}


def test_every_goal_met_gives_met_verdicts_and_valid_claims():
    cl = C.goal_claims(_goal(), _widths(), scale="quick", width_n=120)
    assert all(isinstance(c, Claim) and c.id.startswith("capacity.") for c in cl)
    claims_to_json(cl)  # unique ids, serialisable
    d = _by_id(cl)
    for k in ("w040", "w030", "ao_300"):
        assert d[f"capacity.replay_lost_{k}"].verdict == "met" and d[f"capacity.replay_lost_{k}"].value == 0
        assert d[f"capacity.held_out_cap_err_{k}"].verdict == "met"
        assert d[f"capacity.held_out_nt_{k}"].verdict == "met"
        ce = d[f"capacity.held_out_cap_err_{k}"]
        assert ce.value == pytest.approx(2.0) and ce.interval[0] < 2.0 < ce.interval[1]
        assert ce.spread["n"] == 5 and len(ce.seeds) == 5
    assert d["capacity.replay_max_overlap"].verdict == "met" and d["capacity.replay_max_force"].verdict == "met"
    assert d["capacity.specific_flow_flat"].verdict == "met"
    assert {d[f"capacity.specific_flow_{w}"].verdict for w in ("1_0", "1_6", "2_4")} == {"inside"}


@pytest.mark.parametrize("kw, failing", [
    (dict(lost=1), "capacity.replay_lost_w040"),
    (dict(overlap=0.06), "capacity.replay_max_overlap"),
    (dict(force=5200.0), "capacity.replay_max_force"),
    (dict(cap_err=0.12), "capacity.held_out_cap_err_ao_300"),
    (dict(outlier="wuppertal2018_030_c_56_h0"), "capacity.held_out_cap_err_w030"),  # one seed at +20 %
    (dict(nt=0.051), "capacity.held_out_nt_w040"),
])
def test_each_goal_can_fail(kw, failing):
    d = _by_id(C.goal_claims(_goal(**kw), None, scale="quick"))
    assert d[failing].verdict == "not met", d[failing]
    assert "capacity.specific_flow_flat" not in d


def test_a_seed_outside_15_percent_fails_even_when_the_mean_is_within_10():
    g = _goal(outlier="ao_300")
    c = _by_id(C.goal_claims(g, None, scale="quick"))["capacity.held_out_cap_err_ao_300"]
    assert abs(c.value) <= 10 and "1 of 5 seeds outside" in c.text and c.verdict == "not met"


def test_specific_flow_outside_the_band_or_rising_fails():
    d = _by_id(C.goal_claims(_goal(), _widths((2.2, 2.6, 3.0)), scale="quick"))
    assert d["capacity.specific_flow_1_0"].verdict == "inside"
    assert d["capacity.specific_flow_2_4"].verdict == "outside"
    assert d["capacity.specific_flow_flat"].verdict == "not met"
    # inside the band but not flat (spread 40 %)
    d = _by_id(C.goal_claims(_goal(), _widths((1.6, 2.0, 2.4)), scale="quick"))
    assert d["capacity.specific_flow_flat"].verdict == "not met"


def test_tied_candidates_reported_as_the_predictions_spread():
    ties = pd.DataFrame([dict(held_out="ao_300", point=1, chosen=True, cap_err=0.58, cap_err_se=0.01, nt_rel=0.1,
                              members=12),
                         dict(held_out="ao_300", point=2, chosen=False, cap_err=0.50, cap_err_se=0.01, nt_rel=0.1,
                              members=12)])
    c = _by_id(C.goal_claims(_goal(), None, scale="quick", ties=ties))["capacity.held_out_ties_ao_300"]
    assert c.value == pytest.approx(58.0) and "50.0 % to 58.0 %" in c.text and "2 candidates" in c.text


def test_goal_runs_rows_per_room_role_and_seed(monkeypatch):
    """goal_runs replays the joint set in every room and each leave-one-out set in its own room, on
    the same seeds, and flags a run that stalled (people left, no passage in the last 10 s)."""
    import comparison.runs.tasks as tasks

    seen = []

    def fake_map(fn, tk, **kw):
        out = []
        for t in tk:
            seen.append((t["_room"], t["seed"], t["A"]))
            assert t["duration"] == pytest.approx(C._setup(t["_room"]).duration + C.GOAL_EXTRA_S)
            n = 10 if t["_room"] == "ao_300" else 8
            out.append(dict(times=np.linspace(5.0, 30.0, n), ids=np.arange(n),
                            diagnostics=dict(t_end_s=50.0, n_present=2, n_waiting=0, max_overlap_pair_m=0.02,
                                             max_force_N=100.0, max_contact_load_N=0.0, time_above_1kN_s=0.0)))
        return out

    monkeypatch.setattr(tasks, "map_tasks", fake_map)
    g = C.goal_runs(2, seed=7)
    assert len(g) == 2 * 2 * len(C.ROOMS)
    for r in C.ROOMS:
        sub = g[g.room == r]
        assert set(sub.set) == {"joint", f"loo:{r}"}
        # common random numbers: the same seeds under both sets
        assert sorted(sub[sub.role == "replay"].seed) == sorted(sub[sub.role == "held out"].seed)
        assert {a for (rm, _, a) in seen if rm == r} == {C.FITTED["joint"]["A"], C.FITTED[f"loo:{r}"]["A"]}
    assert g.stalled.all() and (g.idle_end_s == 20.0).all() and (g.n_left == 2).all()
    # the recorded passers who are not among the run's passers (ids 0 .. n-1) never passed
    for r in C.ROOMS:
        n = 10 if r == "ao_300" else 8
        assert (g[g.room == r].n_never == int(np.sum(C._setup(r).exp_passers >= n))).all()
    assert {"n_missing", "max_overlap_pair_m", "max_force_N", "cap_err", "nt_rel"} <= set(g)


def test_bodies_are_not_read_from_the_held_out_rooms_recording(monkeypatch):
    """Issue 26 item 3: a replay's bodies come from the published shoulder breadths, not from a
    recording. Moving every person of a held-out room's recording (which moves the
    nearest-neighbour rule the issue-18 bodies came from) leaves every room's bodies the same, and
    the fitted rooms' replays entirely the same; each room in turn."""
    import comparison.records.datasets as ds

    real, reads = ds.load_trajectories, {}

    def read(path, **kw):
        key = (str(path), tuple(sorted(kw.items())))
        if key not in reads:
            reads[key] = real(path, **kw)
        return reads[key].copy()

    held = [None]

    def moved(path, **kw):
        t = read(path, **kw)
        t.attrs = dict(reads[(str(path), tuple(sorted(kw.items())))].attrs)
        if held[0] is not None and Path(path) == Path(ds.data_path(held[0])):
            rng = np.random.default_rng(0)
            # people pressed closer together: every position pulled 10 % towards its frame's centroid
            c = t.groupby("frame")[["x", "y"]].transform("mean")
            t = t.assign(x=t.x + 0.1 * (c.x - t.x) + rng.normal(0, 0.01, len(t)),
                         y=t.y + 0.1 * (c.y - t.y) + rng.normal(0, 0.01, len(t)))
        return t

    monkeypatch.setattr(ds, "load_trajectories", moved)
    monkeypatch.setattr(C, "_SETUPS", {})
    C._nn_distances.cache_clear()
    try:
        base = {r: C.room_task(r, C.FITTED["joint"], seed=11) for r in C.ROOMS}
        for h in C.ROOMS:
            nn_before = C.body_diameters(h)
            held[0] = h
            C._SETUPS.clear()
            C._nn_distances.cache_clear()
            assert C.body_diameters(h) != nn_before  # the data-derived rule would have moved
            for r in C.ROOMS:
                kw = C.room_task(r, C.FITTED["joint"], seed=11)
                np.testing.assert_array_equal(kw["radii"], base[r]["radii"])
                if r != h:
                    np.testing.assert_array_equal(kw["starts"], base[r]["starts"])
            held[0] = None
            C._nn_distances.cache_clear()
    finally:
        C._nn_distances.cache_clear()
        C._SETUPS.clear()
