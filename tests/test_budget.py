"""The cost budget of ``egress reproduce``: CPU of worker processes counted, compilations seen."""
from __future__ import annotations

import io
import subprocess
import sys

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
    assert sum(rp.STUDY_COST_S["quick"].values()) <= 300
    assert set(rp.STUDY_COST_S["quick"]) == set(rp.STUDIES)
