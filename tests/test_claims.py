"""Headline claims: validation, rendering, merging, the reproduce writer and README's generated block."""
from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import pytest

from comparison.commands import reproduce as rp
from comparison.pipeline import claims as cl
from comparison.pipeline.claims import Claim
from comparison.pipeline.report import ReportSection

ROOT = Path(__file__).resolve().parents[1]


def _c(**kw):
    base = dict(id="hopper.beverloo_exponent", text="Beverloo exponent a = {value} {interval}", value=1.5071,
                interval=(1.4651, 1.5491), method="bootstrap over seeds", command="egress reproduce --only hopper")
    base.update(kw)
    return Claim(**base)


def test_render_value_interval_command():
    line = cl.render_claim(_c())
    assert line == ("- Beverloo exponent a = 1.51 [1.47, 1.55] (95 %). `egress reproduce --only hopper`")


def test_render_open_side_spread_verdict_and_full_scale():
    c = _c(interval=(1.9, float("inf")), spread={"sd": 0.0512, "min": 1.41, "max": 1.58, "n": 4},
           verdict="reproduced", scale="full", command="egress reproduce --scale full --only hopper")
    line = cl.render_claim(c)
    assert "[1.90, open] (95 %)" in line
    assert "(per seed: SD 0.051, range 1.41 to 1.58; 4 seeds)" in line
    assert line.endswith("**reproduced**. `egress reproduce --scale full --only hopper`, full scale")


def test_render_reason_instead_of_a_number():
    c = _c(id="hopper.mean_avalanche", text="mean avalanche size {value}", value=None, interval=None,
           reason="no avalanche: the hopper never stopped")
    line = cl.render_claim(c)
    assert "nan" not in line and "None" not in line
    assert "(no avalanche: the hopper never stopped)" in line


@pytest.mark.parametrize("kw, match", [
    (dict(id="Hopper"), "claim id"),
    (dict(text="a = {val}"), "unknown placeholders"),
    (dict(command=" "), "command"),
    (dict(scale="medium"), "scale"),
    (dict(interval=(2.0, 1.0)), "lower 2.0 > upper 1.0"),
    (dict(value=float("nan"), reason=None), "no value and no reason"),
    (dict(spread={"sd": 1.0}), "needs 'n'"),
    (dict(digits=0), "digits"),
])
def test_bad_claims_are_refused_with_the_field_named(kw, match):
    with pytest.raises(ValueError, match=match):
        _c(**kw)


def test_numpy_values_and_json_round_trip(tmp_path):
    import numpy as np

    c = _c(value=np.float64(2.5), seeds=[np.int64(3), 4])
    assert type(c.value) is float and c.seeds == (3, 4)
    path = tmp_path / "claims.json"
    cl.write_claims(path, [c])
    doc = json.loads(path.read_text())
    assert doc["schema"] == 1 and list(doc["claims"]) == [c.id]
    assert cl.read_claims(path) == [c]


def test_duplicate_ids_and_bad_files_are_refused():
    with pytest.raises(ValueError, match="given twice"):
        cl.claims_to_json([_c(), _c()])
    with pytest.raises(ValueError, match="schema"):
        cl.claims_from_json({"claims": {}})
    with pytest.raises(ValueError, match="unknown fields"):
        cl.claims_from_json({"schema": 1, "claims": {"a.b": {**_c(id="a.b").to_json(), "extra": 1}}})


def test_merge_replaces_a_rerun_sections_scale_only():
    old = [_c(id="hopper.a"), _c(id="hopper.b"), _c(id="hopper.c", scale="full"), _c(id="shell.x")]
    new = [_c(id="hopper.a", value=9.0)]
    merged = {c.id: c for c in cl.merge_claims(old, new)}
    assert sorted(merged) == ["hopper.a", "hopper.c", "shell.x"]  # hopper.b (quick) dropped: not made again
    assert merged["hopper.a"].value == 9.0


def test_update_readme_replaces_exactly_the_block():
    text = f"intro\n{cl.BEGIN}\nold\n{cl.END}\noutro\n"
    new = cl.update_readme(text, [_c()])
    assert new.startswith("intro\n") and new.endswith("\noutro\n") and "old" not in new
    assert "Beverloo exponent a = 1.51" in new
    with pytest.raises(ValueError, match="exactly one claims block"):
        cl.update_readme("no block", [_c()])


def _study_with_claims(name, claim_id):
    mod = types.ModuleType(f"egress_test_claims_study_{name}")

    def reproduce(out_dir, *, scale, seed, progress):
        c = Claim(id=claim_id, text="x = {value}", value=1.0, command=f"egress reproduce --only {name}", scale=scale)
        return ReportSection(title=name.title(), markdown="body", key=name, claims=[c])

    mod.reproduce = reproduce
    return mod


def test_reproduce_writes_claims_and_renders_them_in_the_report(monkeypatch, tmp_path):
    mods = {"one": _study_with_claims("one", "one.x"), "two": _study_with_claims("two", "two.x")}
    for m in mods.values():
        monkeypatch.setitem(sys.modules, m.__name__, m)
    monkeypatch.setattr(rp, "STUDIES", {k: m.__name__ for k, m in mods.items()})
    rp.reproduce(tmp_path / "out", seed=1)
    # every section's claims, and (a run of every section) the main job's cost
    assert [c.id for c in cl.read_claims(tmp_path / "out" / "claims.json")] == ["one.x", "reproduce.cpu_s",
                                                                                "reproduce.wall_s", "two.x"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Headline claims" in report and "**One**" in report and "`egress reproduce --only two`" in report


def test_reproduce_refuses_a_claim_outside_its_section(monkeypatch, tmp_path):
    mod = _study_with_claims("one", "two.x")
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(rp, "STUDIES", {"one": mod.__name__})
    with pytest.raises(ValueError, match="must start with 'one.'"):
        rp.reproduce(tmp_path / "out", seed=1)
    assert not (tmp_path / "out" / "claims.json").exists()


def test_update_refuses_bad_input_and_touches_nothing(tmp_path, capsys):
    claims_file, readme = tmp_path / "claims.json", tmp_path / "README.md"
    good = tmp_path / "run_claims.json"
    cl.write_claims(good, [Claim(id="one.x", text="x = {value}", value=1.0, command="egress reproduce")])
    readme.write_text(f"intro\n{cl.BEGIN}\n{cl.END}\n")
    before = readme.read_text()
    # a --from that does not exist, one that is not a claims file, a README without the block
    (tmp_path / "bad.json").write_text('{"not": "claims"}')
    for argv, text in ((["--from", str(tmp_path / "missing.json")], None),
                       (["--from", str(tmp_path / "bad.json")], None),
                       (["--from", str(good)], "no block here\n")):
        if text is not None:
            readme.write_text(text)
        rc = cl._main(["update", *argv, "--claims", str(claims_file), "--readme", str(readme)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "error" in err, err
        assert not claims_file.exists()
        assert readme.read_text() == (text if text is not None else before)
    readme.write_text(before)
    assert cl._main(["update", "--from", str(good), "--claims", str(claims_file), "--readme", str(readme)]) == 0
    assert [c.id for c in cl.read_claims(claims_file)] == ["one.x"] and "x = 1.00" in readme.read_text()


def test_full_scale_calibration_claims_have_their_own_ids():
    """The full calibration (other records: D = 2, three seeds, 150 time units) stands beside the
    quick one in docs/claims.json instead of replacing it."""
    from comparison.studies.calibration import at_scale

    q = Claim(id="calibration.transfer_hopper.free_lam", text="x = {value}", value=1.0,
              command="egress reproduce --only calibration", scale="quick")
    f = Claim(id="calibration.transfer_hopper.free_lam", text="x = {value}", value=2.0,
              command="egress reproduce --scale full --only calibration", scale="full")
    assert at_scale(q).id == "calibration.transfer_hopper.free_lam"
    assert at_scale(f).id == "calibration.full_transfer_hopper.free_lam" and at_scale(f).value == 2.0


def test_scale_agreement_pairs_each_quick_verdict_with_its_full_scale_claim():
    from comparison.pipeline.claims import Claim, scale_agreement, scale_agreement_markdown

    def c(i, verdict, scale):
        return Claim(id=i, text="x {value}", value=1.0, command="egress reproduce", verdict=verdict, scale=scale)
    claims = [c("hopper.a", "yes", "quick"), c("hopper.full_a", "yes", "full"),
              c("hopper.b", "yes", "quick"), c("hopper.full_b", "no", "full"),
              c("shell.c", "yes", "quick"), c("shell.d", None, "quick")]
    rows = {r["id"]: r for r in scale_agreement(claims)}
    assert set(rows) == {"hopper.a", "hopper.b", "shell.c"}  # no verdict, no row; full claims are not rows
    assert [rows[k]["status"] for k in ("hopper.a", "hopper.b", "shell.c")] == [
        "confirmed", "differs", "no full-scale claim"]
    md = scale_agreement_markdown(list(rows.values()))
    assert "| hopper | 2 | 1 | 1 | 0 |" in md and "| shell | 1 | 0 | 0 | 1 |" in md
    assert "`hopper.b`: quick **yes**, full **no**" in md


def test_full_scale_claims_stand_beside_the_quick_ones():
    from comparison.pipeline.claims import Claim, merge_claims

    def c(i, v, scale):
        return Claim(id=i, text="x {value}", value=v, command="egress reproduce", verdict="ok", scale=scale)
    merged = {x.id: x for x in merge_claims([c("hopper.a", 1.0, "quick")], [c("hopper.a", 2.0, "full")])}
    assert merged["hopper.a"].value == 1.0 and merged["hopper.full_a"].value == 2.0
    # already prefixed (calibration.at_scale, the vibrated study): unchanged
    merged = {x.id: x for x in merge_claims([], [c("vibrated.full_b", 3.0, "full")])}
    assert set(merged) == {"vibrated.full_b"}
