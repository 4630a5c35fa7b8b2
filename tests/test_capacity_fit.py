"""The capacity fit's tools (issue 18): ranking noise, the design frontier, body sizes per series,
the body-size elasticity, the reference sets."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.studies import capacity as C
from figures.capacity import pareto_front

ROOMS = ("r1", "r2")


def _runs(obj_by_point: dict[int, np.ndarray]) -> pd.DataFrame:
    """Runs whose per-seed objective over the two rooms is obj (split as cap_err^2 in room r1)."""
    rows = []
    for pi, obj in obj_by_point.items():
        for m, o in enumerate(obj):
            rows.append(dict(point=pi, room="r1", member=m, cap_err=math.sqrt(o), nt_rel=0.0, capacity_sim=1.0,
                             A=float(pi), B=0.1))
            rows.append(dict(point=pi, room="r2", member=m, cap_err=0.0, nt_rel=0.0, capacity_sim=1.0,
                             A=float(pi), B=0.1))
    return pd.DataFrame(rows)


def test_ranking_noise_separates_a_consistent_gap_and_ties_a_noisy_one():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.01, 0.03, 16)
    # point 1 is worse by exactly 0.01 on every seed (paired SE 0): separated;
    # point 2 is worse by 0.0005 +- 0.004 (paired SE 0.001): tied at 2 SE
    runs = _runs({0: base, 1: base + 0.01, 2: base + 0.0005 + 0.004 * (-1.0) ** np.arange(16)})
    r = C.ranking_noise(runs, ROOMS)
    assert r["members"] == 16 and r["n_candidates"] == 3
    tab = C.point_table(runs, ROOMS)
    assert list(tab.point) == [0, 2, 1]
    assert r["best_objective"] == pytest.approx(np.mean(np.sqrt(base)) ** 2, rel=1e-9)
    assert r["gap_to_runner_up"] == pytest.approx(0.0005, rel=1e-9)
    assert r["gap_se"] == pytest.approx(0.004 * math.sqrt(16 / 15) / 4, rel=1e-9)
    assert r["n_tied"] == 1


def test_ranking_noise_of_identical_points_is_a_tie():
    base = np.linspace(0.01, 0.02, 8)
    r = C.ranking_noise(_runs({0: base, 1: base.copy()}), ROOMS)
    assert r["n_tied"] == 1 and r["gap_to_runner_up"] == pytest.approx(0.0, abs=1e-9)


def test_pareto_front_keeps_the_undominated_points():
    x = np.array([0.1, 0.2, 0.05, 0.3, 0.15])
    y = np.array([0.05, 0.01, 0.2, 0.005, 0.04])
    f = pareto_front(x, y)
    assert list(f) == [2, 0, 4, 1, 3]
    x2 = np.array([0.1, 0.2])
    assert list(pareto_front(x2, np.array([0.1, 0.2]))) == [0]  # the second is dominated


def test_design_summary_offsets_local_points_and_prefers_refined_rows():
    g = _runs({0: np.array([0.04]), 1: np.array([0.09])})
    loc = _runs({0: np.array([0.01])})
    ref = _runs({1: np.array([0.04, 0.04, 0.04])})
    d = C.design_summary({"global": g, "local": loc, "refine": ref}, form="circular")
    assert sorted(d.point.unique()) == [0, 1, 2]
    row = d[(d.point == 1) & (d.room == "r1")].iloc[0]
    assert row.stage == "refine" and row.members == 3 and row.cap_err == pytest.approx(0.2)
    assert d[(d.point == 2) & (d.room == "r1")].cap_err.iloc[0] == pytest.approx(0.1)
    f = C.frontier_table(d.assign(nt_rel=[0.03, 0.0, 0.02, 0.0, 0.01, 0.0]))
    r1 = f[f.room == "r1"].iloc[0]
    # |cap_err| 0.2, 0.2, 0.1: one point within 10 %, whose N(t) error is the best_nt_rel
    assert r1.points == 3 and r1.within_cap_goal == 1


def test_elasticity_of_a_power_law_is_its_exponent():
    rows = [dict(scale=s, member=m, capacity_sim=2.0 * s ** -1.5 * (1 + 0.01 * m)) for s in (0.9, 1.0, 1.1)
            for m in range(4)]
    slope, se = C.elasticity(pd.DataFrame(rows))
    assert slope == pytest.approx(-1.5, abs=1e-9) and se == pytest.approx(0.0, abs=1e-9)


def test_one_series_has_one_body_range():
    w40, w30 = "wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0"
    pooled = C.series_bodies(w40)
    assert C.series_bodies(w30) == pooled
    a, b = C.body_diameters(w40), C.body_diameters(w30)
    # the pooled quantiles lie between the two runs' own (measured 0.215-0.265, 0.225-0.277, 0.243-0.293 m)
    assert b[0] <= pooled[0] <= a[0] and b[1] <= pooled[1] <= a[1]
    assert C.series_bodies("ao_300") == C.body_diameters("ao_300")


def test_johansson_reference_converts_their_acceleration_to_our_newtons():
    p = C.JOHANSSON2007
    assert p["A"] == pytest.approx(80 * 0.11 * math.exp(-0.35 / 0.84), rel=1e-3)
    assert "elliptical" in p["effects"] and "anisotropy" in p["effects"]
    assert set(C.REFERENCES) == {"paper", "johansson2007", "issue9"}


def test_fit_search_refuses_an_unknown_form():
    with pytest.raises(ValueError, match="form"):
        C.fit_search(form="square", n_global=1)


def test_the_turning_form_searches_the_turn_threshold_with_the_repulsion_on_the_discs(monkeypatch):
    seen: list[dict] = []
    fake = _fake_evaluate([])

    def evaluate(points, members, **kw):
        seen.extend(points)
        return fake(points, members, **kw)

    monkeypatch.setattr(C, "evaluate", evaluate)
    r = C.fit_search(form="turning", **KW)
    design = [p for p in seen if "turn_force" in p]  # (the validation also replays the reference sets)
    assert len(design) > KW["n_global"]
    assert all("turning" in p["effects"] and p["turn_social"] == 0.0 and 5.0 <= p["turn_force"] <= 500.0
               for p in design)
    joint = r["fits"]["joint"]
    assert set(C.TURNING_RANGES) <= set(joint) and joint["turn_social"] == 0.0 and "turning" in joint["effects"]


def test_tied_predictions_list_the_chosen_and_the_inseparable_candidates():
    rows = []
    for pi, shift in ((0, 0.0), (1, 0.0005), (2, 0.05)):
        for m in range(12):
            for room in C.ROOMS:
                ce = 0.1 + shift + (0.004 * (-1) ** m if pi == 1 else 0.0)
                rows.append(dict(point=pi, room=room, member=m, cap_err=ce if room != C.ROOMS[0] else 0.2 * pi,
                                 nt_rel=0.01, capacity_sim=1.0, A=float(pi), B=0.1))
    t = C.tied_predictions(pd.DataFrame(rows))
    first = t[t.held_out == C.ROOMS[0]]
    # point 2 is separated on the fitted rooms; points 0 (chosen) and 1 (tied) predict the held-out room
    assert list(first.point) == [0, 1] and list(first.chosen) == [True, False]
    assert first.cap_err.tolist() == pytest.approx([0.0, 0.2])


def _fake_evaluate(calls, best=None):
    """A stand-in for the replays: cap_err and nt_rel are smooth functions of A and B per room,
    a different optimum per room, plus a small seeded noise."""
    best = best or {C.ROOMS[0]: (500.0, 0.05), C.ROOMS[1]: (900.0, 0.08), C.ROOMS[2]: (2000.0, 0.2)}

    def evaluate(points, members, *, seed, group, rooms=C.ROOMS, workers=None, progress=None, first_member=0):
        calls.append(len(points))
        rows = []
        for pi, p in enumerate(points):
            for j, room in enumerate(rooms):
                a0, b0 = best[room]
                for i in range(int(first_member), int(members)):
                    # the one-seed design stages are noisy, the refine stage is not; like a replay, a run is
                    # a function of the point, room, member and stage (not of the point's place in the call)
                    key = [int(round(1e6 * p["A"])), int(round(1e9 * p["B"]))]
                    e = np.random.default_rng([seed, group, j, i, *key]).normal(0, 0.002 if group >= 3 else 0.1)
                    ce = math.log(p["A"] / a0) * 0.3 + e
                    nt = abs(math.log(p["B"] / b0)) * 0.05 + 0.01
                    rows.append(dict({k: v for k, v in p.items() if k != "effects"}, point=pi, room=room, member=i,
                                     n_sim=50, n_exp=50, capacity_sim=1 + ce, capacity_exp=1.0, cap_err=ce,
                                     nt_mad=nt * 50, nt_rel=nt, wall_crossings=0))
        return pd.DataFrame(rows)
    return evaluate


KW = dict(seed=3, n_global=24, n_local=4, top_local=1, top=2, refine_members=3, max_refine_members=3,
          validate_members=2, workers=1)


@pytest.mark.parametrize("held", C.ROOMS)
def test_a_held_out_room_cannot_move_its_leave_one_out_fit_at_the_studys_sizes(monkeypatch, held):
    # the study's own design sizes (fit_search's defaults), the refine seeds growing while tied:
    # moving only the held-out room's optimum leaves its leave-one-out fit, candidates and seeds alone
    others = {C.ROOMS[0]: (500.0, 0.05), C.ROOMS[1]: (900.0, 0.08), C.ROOMS[2]: (2000.0, 0.2)}
    res = []
    for optimum in (others[held], (300.0, 0.03), (4000.0, 0.25)):
        best = dict(others, **{held: optimum})
        monkeypatch.setattr(C, "evaluate", _fake_evaluate([], best))
        res.append(C.fit_search(seed=3, workers=1))
    f = f"loo:{held}"
    for r in res[1:]:
        assert r["fits"][f] == res[0]["fits"][f]
        assert r["candidates"][f] == res[0]["candidates"][f] and r["members"][f] == res[0]["members"][f]
    assert res[0]["fits"]["joint"] != res[1]["fits"]["joint"]
    # the study's sizes were used (those of the shipped fit): 40 global points, 4 local points per own centre
    assert len(res[0]["tables"]["global"]) == 40 * 3
    assert len(res[0]["tables"]["local"]) == 4 * 2 * 4 * 3


def test_fit_search_resumes_every_stage_point_by_point(monkeypatch, tmp_path):
    calls: list[int] = []
    monkeypatch.setattr(C, "evaluate", _fake_evaluate(calls))
    res = C.fit_search(**KW)
    assert len(res["tables"]["global"]) == 24 * 3
    assert all(len(v) == 2 for k, v in res["candidates"].items())
    for name, t in res["tables"].items():
        t.to_csv(tmp_path / f"capacity_fit_{name}.csv", index=False)
    n_before = len(calls)
    again = C.fit_search(**KW, resume=tmp_path)
    # every stage was reused: only the validation ran again
    assert len(calls) == n_before + 1
    assert again["fits"] == res["fits"]


def test_resuming_with_more_refine_seeds_runs_only_the_new_members(monkeypatch, tmp_path):
    calls: list[int] = []
    monkeypatch.setattr(C, "evaluate", _fake_evaluate(calls))
    res = C.fit_search(**KW)
    for name, t in res["tables"].items():
        t.to_csv(tmp_path / f"capacity_fit_{name}.csv", index=False)
    more = C.fit_search(**dict(KW, refine_members=5), resume=tmp_path)
    ref = more["tables"]["refine"]
    assert sorted(ref.member.unique()) == [0, 1, 2, 3, 4]
    old = res["tables"]["refine"]
    # the stored members are reused as they were
    pd.testing.assert_frame_equal(ref[ref.member < 3].reset_index(drop=True)[old.columns], old.reset_index(drop=True),
                                  check_dtype=False)


@pytest.mark.parametrize("scene", ["wuppertal_040", "wuppertal_030", "ao_300"])
def test_replay_scenes_carry_the_stored_joint_fit_and_no_body_keys(scene):
    import tomllib
    from importlib import resources

    cfg = tomllib.loads((resources.files("scenes") / f"{scene}.toml").read_text())
    j = C.FITTED["joint"]
    keys = [k for k in C.FIT_RANGES if k != "desired_speed"]
    assert cfg["crowd"]["desired_speed"] == j["desired_speed"]
    assert {k: cfg["forces"][k] for k in keys} == {k: j[k] for k in keys}
    # the bodies are the published shoulder breadths: a replay refuses body keys
    assert not {"diameter_min", "diameter_max", "bodies", "duration"} & set(cfg["crowd"])
    assert sorted(cfg["effects"]) == sorted(j.get("effects", C.EFFECTS))


def test_a_point_with_an_unresolved_run_is_not_ranked():
    # point 1 has the better objective but one of its runs crossed a wall: it is not a result
    runs = _runs({0: np.full(4, 0.02), 1: np.full(4, 0.001)}).assign(wall_crossings=0)
    runs.loc[(runs.point == 1) & (runs.member == 2) & (runs.room == "r2"), "wall_crossings"] = 3
    assert list(C.point_table(runs, ROOMS).point) == [0]
    with pytest.raises(ValueError, match="unresolved"):
        C.point_table(runs.assign(wall_crossings=1), ROOMS)
    s = C._summarise(runs[runs.point == 1].assign(set="x", capacity_exp=1.0, n_sim=50, n_exp=50, nt_mad=0.0))
    # room r2 has cap_err 0 and nt_rel 0 but a wall crossing: not within the goal; r1 is
    assert s.set_index("room").within_goal.to_dict() == {"r1": True, "r2": False}


@pytest.mark.parametrize("args, pattern", [(["--form", "square"], "invalid choice"),
                                           (["--n-global", "0"], "--n-global: 0; allowed: an integer >= 1"),
                                           (["--refine-members", "-2"], "--refine-members: -2")])
def test_fit_command_refuses_bad_input_before_writing(tmp_path, capsys, args, pattern):
    out = tmp_path / "fit"
    with pytest.raises(SystemExit) as e:
        C.main(["fit", "--out", str(out), *args])
    assert e.value.code == 2 and pattern in capsys.readouterr().err
    assert not out.exists()
