"""The cost budget of ``egress reproduce``: CPU of worker processes counted, compilations seen."""
from __future__ import annotations

import io
import subprocess
import sys

import pytest

from comparison.commands import reproduce as rp
from comparison.pipeline.progress import CostMeter, Progress


def test_cost_meter_counts_a_child_process_cpu():
    # the child burns ~0.3 CPU-s; this process waits (no CPU of its own to speak of)
    with CostMeter() as cost:
        subprocess.run([sys.executable, "-c", "import time\nt = time.process_time()\n"
                        "while time.process_time() - t < 0.3: pass"], check=True)
    assert cost.cpu_s >= 0.3
    assert cost.wall_s >= 0.3


def test_kernel_compiles_sees_a_compilation_and_says_so():
    import numba

    stream = io.StringIO()
    progress = Progress("t", stream=stream, tty=False)

    @numba.njit(cache=False)
    def add_one(x):
        return x + 1

    with rp.KernelCompiles(progress) as compiles:
        assert add_one(1) == 2
        add_one(2)  # compiled already: no second compilation
    assert compiles.count == 1
    assert compiles.seconds > 0 and compiles.cpu_seconds > 0
    assert list(compiles.by_kernel) == [f"{__name__}.test_kernel_compiles_sees_a_compilation_and_says_so.<locals>.add_one"]
    assert "compiling kernels" in stream.getvalue() and "add_one" in stream.getvalue()
    with rp.KernelCompiles() as after:  # unregistered on exit: a new watch starts from zero
        add_one(3.5)  # a new signature compiles
    assert after.count == 1 and compiles.count == 1


def test_budget_lines_show_every_study_and_the_total():
    summary = {"scale": "quick", "wall_time_s": 12.0, "cpu_time_s": 20.0,
               "study_cost": {"gap": {"wall_s": 4.0, "cpu_s": 7.0, "compile_s": 1.0, "compile_cpu_s": 1.0,
                                      "kernels_compiled": 2},
                              "new_study": {"wall_s": 8.0, "cpu_s": 13.0, "compile_s": 0.0, "compile_cpu_s": 0.0,
                                            "kernels_compiled": 0}}}
    lines = rp.budget_lines(summary)
    assert lines[2] == f"| gap | 4.0 | 7.0 | 1.0 (2) | {rp.STUDY_COST_S['quick']['gap']:.0f} |"
    assert lines[3] == "| new_study | 8.0 | 13.0 | 0.0 (0) | not budgeted |"
    assert lines[4].startswith("| all (incl. start-up and report) | 12.0 | 20.0 | 1.0 (2) |")


def test_the_quick_budget_is_five_minutes():
    # the studies beside the others overlap them: their wall time is not added
    beside = set(rp.beside_studies(list(rp.STUDIES)))
    assert beside == set(rp.BESIDE)
    assert sum(v for k, v in rp.STUDY_COST_S["quick"].items() if k not in beside) <= 300
    assert set(rp.STUDY_COST_S["quick"]) == set(rp.STUDIES)


def test_budget_total_leaves_out_the_studies_beside():
    cost = {"wall_s": 4.0, "cpu_s": 7.0, "compile_s": 1.0, "compile_cpu_s": 1.0, "kernels_compiled": 2}
    summary = {"scale": "quick", "wall_time_s": 12.0, "cpu_time_s": 20.0, "beside_studies": ["gap"],
               "study_cost": {"gap": cost, "shell": cost}}
    lines = rp.budget_lines(summary)
    assert lines[2].startswith("| gap (beside the others) | 4.0 |")
    assert lines[4].endswith(f"| {rp.STUDY_COST_S['quick']['shell']:.0f} |")


# --- no raw nan/None in report.md ---------------------------------------------------------

def test_markdown_table_says_what_is_missing():
    import numpy as np
    import pandas as pd

    from comparison.pipeline.report import MISSING, markdown_table, raw_missing

    df = pd.DataFrame({"t_clog": [np.nan, 2.5], "law": [None, "paper"], "n": pd.array([pd.NA, 3], dtype="Int64"),
                       "when": [pd.NaT, pd.Timestamp("2026-01-01")]})
    md = markdown_table(df, missing={"t_clog": "no clog: the hopper never stopped"})
    assert raw_missing(md) == []
    rows = md.splitlines()[2:]
    assert rows[0] == f"| no clog: the hopper never stopped | {MISSING} | {MISSING} | {MISSING} |"
    assert rows[1].startswith("| 2.5 | paper | 3 |")


@pytest.mark.parametrize("line, raw", [
    ("t_clog = nan s", True), ("| None |", True), ("(nan, 3.1)", True), ("interval [NaN, 2]", True),
    ("value <NA>", True), ("None of the runs stopped.", False), ("`--set x=None`", False),
    ("nan_count: 3", False), ("finite (no nan)", True), ("Nancy", False),
])
def test_raw_missing_finds_raw_values_only(line, raw):
    from comparison.pipeline.report import raw_missing

    assert bool(raw_missing(line)) is raw
    assert raw_missing("```\n" + line + "\n```") == []  # a fenced block is code


def test_reproduce_flags_a_section_with_a_raw_nan(monkeypatch, tmp_path):
    import sys
    import types

    from comparison.pipeline.report import ReportSection

    mod = types.ModuleType("egress_test_study_nan")
    mod.reproduce = lambda out_dir, *, scale, seed, progress: ReportSection(
        title="nan", markdown="fine line\n| a | nan |\n", key="bad")
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(rp, "STUDIES", {"bad": mod.__name__})
    stream = io.StringIO()
    summary = rp.reproduce(tmp_path / "out", seed=1, progress=Progress("r", stream=stream, tty=False))
    assert summary["raw_missing_values"] == {"bad": {"lines": 1, "first": "| a | nan |"}}
    assert "section bad shows a raw nan/None" in stream.getvalue()
    assert summary["study_cost"]["bad"]["cpu_s"] >= 0 and "## Cost budget" in (tmp_path / "out" / "report.md").read_text()


# --- worker pools: spawned workers kept, their CPU counted ------------------------------------

def _pid_task(task):
    import os

    if task.get("fail"):
        raise RuntimeError("task failed on purpose")
    return {"pid": os.getpid(), "i": task["i"]}


def test_spawned_workers_are_reused_and_an_error_ends_them():
    from comparison.runs import tasks as T

    T.shutdown_pools()
    try:
        a = T.map_tasks(_pid_task, [{"i": i} for i in range(4)], workers=2, start_method="spawn")
        b = T.map_tasks(_pid_task, [{"i": i} for i in range(4)], workers=2, start_method="spawn")
        assert [r["i"] for r in a] == [0, 1, 2, 3]  # task order
        assert {r["pid"] for r in b} <= {r["pid"] for r in a}  # the same workers, no new spawn
        with pytest.raises(RuntimeError, match="on purpose"):
            T.map_tasks(_pid_task, [{"i": 0, "fail": True}, {"i": 1}], workers=2, start_method="spawn")
        assert T._POOLS == {}  # the failed pool is gone
        c = T.map_tasks(_pid_task, [{"i": i} for i in range(2)], workers=2, start_method="spawn")
        assert not {r["pid"] for r in c} & {r["pid"] for r in a}
    finally:
        T.shutdown_pools()


def test_cost_meter_counts_a_running_child():
    # the child burns ~0.3 CPU-s, then waits on stdin: it is still running when the meter reads
    child = subprocess.Popen([sys.executable, "-c", "import sys, time\nt = time.process_time()\n"
                              "while time.process_time() - t < 0.3: pass\nprint('done', flush=True)\n"
                              "sys.stdin.read()"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        with CostMeter() as cost:
            assert child.stdout.readline().strip() == "done"
        assert child.poll() is None  # not reaped: only /proc saw its CPU
    finally:
        child.communicate("")
    if sys.platform.startswith("linux"):
        assert cost.cpu_s >= 0.25


def test_progress_shares_follow_the_previous_run(tmp_path):
    import json

    names = ["continuum", "shell", "gap"]
    (tmp_path / "summary.json").write_text(json.dumps(
        {"scale": "quick", "study_cost": {"continuum": {"wall_s": 10.0}, "shell": {"wall_s": 30.0}}}))
    measured = rp._measured_costs(tmp_path, "quick")
    assert measured == {"continuum": 10.0, "shell": 30.0}
    assert rp._measured_costs(tmp_path, "full") == {}  # another scale says nothing
    shares = rp._progress_shares(names, "quick", measured)
    gap = rp.STUDY_COST_S["quick"]["gap"]  # not measured: its budget
    total = 40.0 + gap
    assert [hi - lo for lo, hi in shares] == pytest.approx([10 / total, 30 / total, gap / total])
    (tmp_path / "summary.json").write_text("{broken")
    assert rp._measured_costs(tmp_path, "quick") == {}


def test_no_eta_before_the_first_percent():
    stream = io.StringIO()
    p = Progress("r", stream=stream, tty=False, min_interval=0.0)
    p(0.004, "compiling")
    p(0.5, "half")
    first, second = stream.getvalue().splitlines()
    assert "ETA" not in first and "ETA" in second
