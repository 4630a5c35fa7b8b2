"""The reproduce orchestrator: all-or-nothing output, study seeds independent of --only."""
from __future__ import annotations

import json
import sys
import types

import pytest

from comparison.commands import reproduce as rp
from comparison.pipeline.report import ReportSection


def _study(name, fail=False):
    mod = types.ModuleType(f"egress_test_study_{name}")
    mod.seeds = []

    def reproduce(out_dir, *, scale, seed, progress):
        mod.seeds.append(seed)
        (out_dir / f"{name}.csv").write_text("a\n1\n")
        if fail:
            raise RuntimeError("study failed on purpose")
        return ReportSection(title=name, markdown=f"text {name}", key=name, summary={"v": 1},
                             files=[f"{name}.csv"])

    mod.reproduce = reproduce
    return mod


@pytest.fixture
def studies(monkeypatch):
    mods = {"one": _study("one"), "two": _study("two")}
    for m in mods.values():
        monkeypatch.setitem(sys.modules, m.__name__, m)
    monkeypatch.setattr(rp, "STUDIES", {k: m.__name__ for k, m in mods.items()})
    return mods


def test_writes_report_summary_and_files(studies, tmp_path):
    out = tmp_path / "out"
    summary = rp.reproduce(out, seed=1)
    assert sorted(p.name for p in out.iterdir()) == ["claims.json", "one.csv", "report.md", "summary.json", "two.csv"]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["studies"] == {"one": {"v": 1}, "two": {"v": 1}} == summary["studies"]
    assert "## one" in (out / "report.md").read_text()
    assert not list(tmp_path.glob(".out.staging-*"))


def test_study_seed_independent_of_only(studies, tmp_path):
    rp.reproduce(tmp_path / "a", seed=7)
    rp.reproduce(tmp_path / "b", seed=7, only=["two"])
    assert studies["two"].seeds[0] == studies["two"].seeds[1]
    assert studies["one"].seeds[0] != studies["two"].seeds[0]


def test_failure_leaves_previous_output(studies, tmp_path, monkeypatch):
    out = tmp_path / "out"
    rp.reproduce(out, seed=1)
    before = (out / "summary.json").read_text()
    bad = _study("two", fail=True)
    monkeypatch.setitem(sys.modules, bad.__name__ + "_bad", bad)
    monkeypatch.setitem(rp.STUDIES, "two", bad.__name__ + "_bad")
    with pytest.raises(RuntimeError):
        rp.reproduce(out, seed=2)
    assert (out / "summary.json").read_text() == before
    assert not list(tmp_path.glob(".out.staging-*"))


def test_bad_arguments(studies, tmp_path):
    with pytest.raises(ValueError, match="scale"):
        rp.reproduce(tmp_path, scale="huge")
    with pytest.raises(ValueError, match="only"):
        rp.reproduce(tmp_path, only=["three"])


def test_interrupt_exit_130_leaves_previous_output(studies, tmp_path, monkeypatch, capsys):
    from comparison.commands import main as cli

    out = tmp_path / "out"
    rp.reproduce(out, seed=1)
    before = (out / "summary.json").read_text()

    def interrupted(out_dir, *, scale, seed, progress):
        (out_dir / "two.csv").write_text("half\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(studies["two"], "reproduce", interrupted)
    assert cli.main(["reproduce", "--out", str(out), "--quiet"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == before and (out / "two.csv").read_text() == "a\n1\n"
    assert not list(tmp_path.glob(".out.staging-*"))


def test_interrupted_move_leaves_no_summary(studies, tmp_path, monkeypatch):
    out = tmp_path / "out"
    rp.reproduce(out, seed=1)

    def move_interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "_move_tree", move_interrupted)
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(out, seed=2)
    # a record that would describe a mix of old and new files is gone, not left looking whole
    assert not (out / "summary.json").exists() and not (out / "report.md").exists()


# --------------------------------------------------------------------------------------------
# Studies run beside the others (a second process)
# --------------------------------------------------------------------------------------------

_FAKE = '''
from pathlib import Path
from comparison.pipeline.report import ReportSection

def reproduce(out_dir, *, scale, seed, progress):
    (Path(out_dir) / "{name}.csv").write_text(f"seed\\n{{seed}}\\n")
    if {fail}:
        raise RuntimeError("beside study failed on purpose")
    return ReportSection(title="{name}", markdown="text {name}", key="{name}", summary={{"seed": seed}},
                         files=["{name}.csv"])
'''


@pytest.fixture
def file_studies(tmp_path, monkeypatch):
    """Studies as importable files (the beside process imports them by name)."""
    pkg = tmp_path / "pkgs"
    pkg.mkdir()
    for name, fail in (("one", False), ("two", False), ("bad", True)):
        (pkg / f"egress_file_study_{name}.py").write_text(_FAKE.format(name=name, fail=fail))
    monkeypatch.syspath_prepend(str(pkg))
    monkeypatch.setenv("PYTHONPATH", str(pkg) + ":" + __import__("os").environ.get("PYTHONPATH", ""))
    monkeypatch.setattr(rp, "STUDIES", {"one": "egress_file_study_one", "two": "egress_file_study_two"})
    monkeypatch.setattr(rp, "BESIDE", ("two",))
    return pkg


def test_beside_study_same_result_as_in_process(file_studies, tmp_path, monkeypatch):
    a = rp.reproduce(tmp_path / "a", seed=5)
    assert a["beside_studies"] == ["two"]
    monkeypatch.setenv("EGRESS_BESIDE", "0")
    b = rp.reproduce(tmp_path / "b", seed=5)
    assert b["beside_studies"] == []
    # the same seed (the study's own), the same files, the report's order
    assert a["studies"] == b["studies"] and a["studies"]["two"]["seed"] == rp.study_seed(5, "two")
    assert (tmp_path / "a" / "two.csv").read_text() == (tmp_path / "b" / "two.csv").read_text()
    report = (tmp_path / "a" / "report.md").read_text()
    assert report.index("## one") < report.index("## two") and "two (beside the others)" in report
    assert list(a["study_cost"]) == ["one", "two"] and a["study_cost"]["two"]["wall_s"] > 0
    assert not list(tmp_path.glob(".a.staging-*"))


def test_beside_failure_leaves_previous_output(file_studies, tmp_path, monkeypatch):
    out = tmp_path / "out"
    rp.reproduce(out, seed=1)
    before = (out / "summary.json").read_text()
    monkeypatch.setitem(rp.STUDIES, "two", "egress_file_study_bad")
    with pytest.raises(RuntimeError, match="beside study failed on purpose"):
        rp.reproduce(out, seed=2)
    assert (out / "summary.json").read_text() == before and (out / "two.csv").read_text() == "seed\n" + \
        str(rp.study_seed(1, "two")) + "\n"
    assert not list(tmp_path.glob(".out.staging-*"))


def test_beside_only_when_something_runs_beside_it(file_studies, tmp_path):
    assert rp.beside_studies(["one", "two"]) == ["two"]
    assert rp.beside_studies(["two"]) == []  # alone: in this process
    assert rp.beside_studies(["one"]) == []
    assert rp.reproduce(tmp_path / "c", seed=3, only=["two"])["beside_studies"] == []


def test_execution_order_keeps_the_report_order(file_studies, tmp_path, monkeypatch):
    """The job may run the studies in another order than the report's; the report, the summary and
    the seeds do not change with it."""
    monkeypatch.setattr(rp, "BESIDE", ())
    monkeypatch.setattr(rp, "EXECUTION_ORDER", ("two", "one"))
    assert rp.execution_order(["one", "two"]) == ["two", "one"]
    a = rp.reproduce(tmp_path / "a", seed=9)
    monkeypatch.setattr(rp, "EXECUTION_ORDER", ())
    b = rp.reproduce(tmp_path / "b", seed=9)
    assert list(a["studies"]) == list(b["studies"]) == ["one", "two"] and a["studies"] == b["studies"]
    assert list(a["study_cost"]) == ["one", "two"]
    ra, rb = ((tmp_path / d / "report.md").read_text() for d in "ab")
    assert ra.index("## one") < ra.index("## two") and rb.index("## one") < rb.index("## two")
