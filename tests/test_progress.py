"""Progress: plain rate-limited lines off a terminal, a tqdm bar on one, silence with --quiet."""
from __future__ import annotations

import io
import pickle

import pytest

from comparison.commands import main as cli
from comparison.pipeline.progress import Progress, silent


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_with_count_rate_and_eta():
    out = io.StringIO()
    p = Progress("sweep", total=40, unit="runs", stream=out, min_interval=0.0)
    p(10 / 40, "10/40 runs")
    p(1.0, "40/40 runs")
    lines = out.getvalue().splitlines()
    assert len(lines) == 2
    assert "sweep: 10/40 runs (25.0 %)" in lines[0] and "runs/s" in lines[0] and "ETA" in lines[0]
    assert "40/40 runs (100.0 %)" in lines[1] and "ETA" not in lines[1]


def test_plain_lines_are_rate_limited_but_the_last_shows():
    out = io.StringIO()
    p = Progress("x", stream=out, min_interval=3600.0)
    for k in range(1, 101):
        p(k / 100)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and "1.0 %" in lines[0] and "100.0 %" in lines[1]


def test_sub_ranges_map_onto_the_root_and_never_go_back():
    out = io.StringIO()
    p = Progress("r", stream=out, min_interval=0.0)
    p.sub(0.5, 1.0).sub(0.0, 0.5)(0.5, "inner")  # 0.5 + 0.5 * 0.25
    p(0.1)  # backwards: shown as the furthest point reached
    lines = out.getvalue().splitlines()
    assert "62.5 %" in lines[0] and lines[0].endswith(": inner") and "62.5 %" in lines[1]


def test_bar_on_a_terminal():
    out = _Tty()
    p = Progress("sweep", total=8, unit="runs", stream=out)
    for k in range(1, 9):
        p(k / 8, f"{k}/8 runs")
    text = out.getvalue()
    assert "8/8" in text and "runs/s" in text and "100%" in text


def test_quiet_and_pickled_progress_print_nothing(capsys):
    out = io.StringIO()
    Progress("q", stream=out, enabled=False)(0.5)
    silent()(1.0)
    clone = pickle.loads(pickle.dumps(Progress("w", stream=None)))
    clone(0.5)
    assert out.getvalue() == "" and capsys.readouterr().err == ""


def test_cli_run_prints_progress_unless_quiet(dummy_model, tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('model = "dummy"\nname = "demo"\n')
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "a")]) == 0
    assert "demo: 100.0 %: done" in capsys.readouterr().err
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


class _Recorder:
    """A progress sink that records every call (what a bar would show)."""

    def __init__(self):
        self.calls = []

    def __call__(self, fraction, message=""):
        self.calls.append((fraction, message))

    def sub(self, lo, hi):
        return self


def test_numbers_do_not_depend_on_progress_reporting(tmp_path):
    # The same run with progress off, as plain lines, as a bar, and recorded: identical summaries
    # and tables (the progress calls between chunks must not touch the simulation).
    from comparison.runs.runner import load_scene, run_scene
    from comparison.pipeline.store import read_run

    for scene, sets in (("fig2", ["shell.steps=20000"]), ("fig1b", ["grid.n_cells=100"])):
        cfg = load_scene(scene, sets)
        sinks = [silent(), Progress("p", stream=io.StringIO(), min_interval=0.0),
                 Progress("b", stream=_Tty()), _Recorder()]
        results = []
        for n, sink in enumerate(sinks):
            rec = run_scene(cfg, tmp_path / f"{scene}{n}", seed=11, progress=sink)
            numbers = {k: v for k, v in rec["summary"].items() if "wall" not in k}  # timings differ
            results.append((numbers, read_run(tmp_path / f"{scene}{n}")[1]))
        assert sinks[-1].calls, f"{scene}: the model reported no progress"
        for summary, tables in results[1:]:
            assert summary == results[0][0]
            for name, df in tables.items():
                assert df.equals(results[0][1][name]), (scene, name)


@pytest.mark.parametrize("seconds, text", [(5, "5 s"), (59.6, "1 min 00 s"), (119.6, "2 min 00 s"),
                                           (125, "2 min 05 s"), (3599.7, "1 h 00 min"), (7260, "2 h 01 min")])
def test_durations_never_read_60(seconds, text):
    from comparison.pipeline.progress import _duration

    assert _duration(seconds) == text
