"""Shared fixtures: a tiny registered model for testing the scene/CLI/store machinery."""
from __future__ import annotations

import os
import sys
import types

import pandas as pd
import pytest

from comparison import models
from comparison.pipeline.scene import Field, RunResult, Schema


def _dummy_module() -> types.ModuleType:
    mod = types.ModuleType("egress_test_dummy_model")
    calls: list[dict] = []

    def check(cfg, given):
        if cfg["grid"]["n"] < cfg["grid"]["n_min"]:
            return [f"grid.n ({cfg['grid']['n']}) must be >= grid.n_min ({cfg['grid']['n_min']})"]
        return []

    mod.SCHEMA = Schema(
        model="dummy",
        sections={
            "grid": {
                "n": Field(int, 10, lo=1, hi=1000, doc="cells"),
                "n_min": Field(int, 1, lo=1, hi=1000, doc="lower bound for n"),
                "x": Field(float, 0.5, lo=0.0, hi=1.0, hi_open=True, doc="a fraction"),
                "scheme": Field(str, "a", choices=("a", "b"), doc="scheme"),
                "flag": Field(bool, False, doc="a switch"),
                "times": Field(list, [1.0], lo=0.0, doc="times"),
                "opt": Field(float, None, lo=0.0, doc="optional"),
            },
        },
        effects={"noise": "adds noise", "inflow": "adds inflow"},
        default_effects=("inflow",),
        check=check,
        doc="A test model.",
    )

    def run(config, *, seed, progress):
        calls.append({"config": config, "seed": seed})
        if config["grid"]["scheme"] == "b":
            raise RuntimeError("scheme b fails on purpose")
        df = pd.DataFrame({"i": range(config["grid"]["n"]), "seed": seed})
        return RunResult(summary={"n": config["grid"]["n"], "nan": float("nan")}, tables={"cells": df})

    mod.run = run
    mod.calls = calls
    return mod


@pytest.fixture
def dummy_model(monkeypatch):
    mod = _dummy_module()
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(models.MODELS, "dummy", models.ModelSpec(mod.__name__))
    return mod


#: frame rate of the shared crowd run (its output.sample_dt = 1 / CROWD_RUN_FPS)
CROWD_RUN_FPS = 25.0


@pytest.fixture(scope="session")
def crowd_run(tmp_path_factory):
    """A small default-room evacuation recorded every 1/25 s (a 4 m room, 1 m door at x = 4), stored
    by ``egress run``; shared by the export tests."""
    from comparison.commands.main import main

    run = tmp_path_factory.mktemp("run") / "sf"
    assert main(["run", "evacuation", "--out", str(run), "--quiet", "--set", "crowd.n_pedestrians=12",
                 "--set", "crowd.room_width=4", "--set", "crowd.room_depth=4", "--set", "crowd.duration=12",
                 "--set", "crowd.desired_speed=1.5", "--set", "output.trajectories=true",
                 "--set", f"output.sample_dt={1 / CROWD_RUN_FPS!r}", "--set", "output.shells=false"]) == 0
    return run


#: the kernels compiled before the xdist workers start, split in two halves of similar cost
PRECOMPILE_HALVES = (["continuum"], ["experiments", "shell", "evacuation", "gap"])


def pytest_configure(config):
    """On a fresh clone every worker compiles the numba kernels its tests call, the common ones on
    both workers at once. Compiling them once, in two processes side by side, before the workers
    start (numba's on-disk cache then serves both) takes that off the suite's wall time; with a warm
    cache it only loads them. Off with ``EGRESS_TEST_PRECOMPILE=0`` and without xdist workers."""
    if hasattr(config, "workerinput") or os.environ.get("EGRESS_TEST_PRECOMPILE", "1") == "0":
        return
    try:
        n = config.getoption("numprocesses")
    except ValueError:  # xdist not loaded
        return
    if not n:
        return
    from comparison.commands.precompile import compile_now

    compile_now(PRECOMPILE_HALVES)
