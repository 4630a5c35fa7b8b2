"""The evacuation study's runs, shared by the study, its parameter fit and the capacity section.

Social-force runs on worker processes (:func:`run_tasks`, one integer seed per run from
:func:`task_seed`) and the experiments' rooms as simulation scenes (from
:mod:`comparison.records.replay`). They live here so that :mod:`comparison.studies._evacuation_fit`
can use them without importing the study (which dispatches to the fit's command line). The
analyses of the runs are :mod:`comparison.analysis.evacuation`.
"""
from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from comparison.columns import PARTICLE, TIME
from comparison.runs.tasks import map_tasks
from comparison.pipeline.progress import Progress
# the rooms as replay scenes live one layer down, where the crowd adapter's replay scenes use them too
from comparison.records.replay import (EXP_DESIRED_SPEED, EXP_DIAMETERS, ExperimentSetup, Segment,  # noqa: F401
                                       experiment_radii, experiment_setup, experiment_task, measured_passages,
                                       push_from_walls)


__all__ = ['EXP_DESIRED_SPEED', 'EXP_DIAMETERS', 'ExperimentSetup', 'FIT_EXPERIMENTS', 'Segment', 'experiment_radii',
           'experiment_setup', 'experiment_task', 'measured_passages', 'push_from_walls', 'run_tasks', 'task_seed']

#: Experiments the fit uses (one per room).
FIT_EXPERIMENTS = ("wuppertal2018_040_c_56_h-", "ao_300")


# --------------------------------------------------------------------------------------------
# Runs on worker processes
# --------------------------------------------------------------------------------------------

def task_seed(seed: int, *key: int) -> int:
    """Integer seed of the run with spawn key ``key`` under ``seed`` (63-bit)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))
    return int(ss.generate_state(1, np.uint64)[0] >> 1)


def _one_run(task: dict) -> dict:
    """Run :func:`discrete.social_force.run` and reduce the result to picklable arrays.

    ``task`` holds the model's keywords plus the private ``_sample_fps``: record trajectories
    at that rate (the experiment's frame rate) and return them.
    """
    from discrete import social_force as sf

    kw = dict(task)
    fps = kw.pop("_sample_fps", None)
    if fps is not None:
        kw.update(_trajectory_keys(fps))
    t0 = time.perf_counter()
    res = sf.run(**kw)
    wall = time.perf_counter() - t0
    ev = pd.DataFrame(res.events)
    out = dict(particle=ev[PARTICLE].to_numpy(np.int64), t=ev[TIME].to_numpy(float), wall_s=wall,
               diagnostics=_plain(getattr(res, "diagnostics", {}) or {}),
               params=_plain(getattr(res, "params", {}) or {}))
    if fps is not None:
        out["trajectories"] = pd.DataFrame(res.trajectories)[[PARTICLE, TIME, "x", "y"]].copy()
    return out


def _trajectory_keys(fps: float) -> dict:
    """Model keywords that switch on trajectory recording every 1/fps seconds."""
    return {"trajectories": True, "sample_dt": 1.0 / float(fps)}


def _plain(d: dict) -> dict:
    """The JSON-friendly scalars of a dict (diagnostics, params)."""
    out = {}
    for k, v in dict(d).items():
        if isinstance(v, (bool, str, type(None))):
            out[k] = v
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[k] = v.item() if hasattr(v, "item") else v
    return out


def run_tasks(tasks: Sequence[dict], *, workers: int | None = None, progress: Progress | None = None,
              label: str = "social-force runs", runner: Callable[[dict], dict] | None = None) -> list[dict]:
    """Run ``tasks`` (keyword dicts for :func:`discrete.social_force.run`) on ``workers`` processes.

    Returns the reduced results in task order (``particle``, ``t``: exit events; ``wall_s``;
    ``diagnostics``; ``params``; ``trajectories`` when asked for). ``workers=1`` runs in this
    process; ``runner`` replaces the worker function (tests). Ctrl-C cancels pending runs.
    """
    return map_tasks(runner or _one_run, tasks, workers=workers, progress=progress, label=label,
                     start_method="spawn")
