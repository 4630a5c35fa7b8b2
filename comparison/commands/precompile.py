"""Kernels compiled ahead, in a side process, while the main job runs its first study (issue 28).

On the first ``egress reproduce`` after an install every numba kernel compiles, about a minute of
one core in the main process alone, in sections that otherwise run on one core (the continuum, the
experiments, the gap regime). :func:`start` launches ``python -m comparison.commands.precompile``,
which calls each later study's kernels once on tiny inputs through the same public functions the
studies call (so with the same argument types); numba's on-disk cache (``cache=True``) then hands the
main process and its workers a compiled kernel instead of a compilation. With a warm cache the side
process only loads the kernels and ends within seconds.

Nothing here changes a result: the warm calls use their own seeds and their outputs are discarded.
It is best effort: a warm call that fails is skipped (the study then compiles the kernel itself), and
``EGRESS_PRECOMPILE=0`` turns the side process off. The order of :data:`WARMERS` is the order the job
runs the studies in (:data:`comparison.commands.reproduce.EXECUTION_ORDER`).
"""
from __future__ import annotations

import os
import subprocess
import sys
from typing import Callable, Sequence

import numpy as np

__all__ = ["WARMERS", "warm", "start", "stop", "compile_now"]


def _continuum_backwards() -> None:
    """The continuum's kernels in the reverse of the order the study compiles them: the main process
    and this one meet in the middle."""
    from continuum.solver import warmup

    warmup(reverse=True)


def _shell() -> None:
    from comparison.stats import exponential_gof
    from continuum import shell_model as sm

    for v in ("paper", "particles"):
        sm.run(r0_over_dr=3.0, steps=200, seed=1, variant=v)
    sm.run(r0_over_dr=3.0, steps=200, seed=1, coordination_noise=False)
    exponential_gof(np.arange(1, 40) % 7 + 1, n_resamples=9, seed=1)


def _tails() -> None:
    from comparison.stats.arrests import arrest_tail

    rng = np.random.default_rng(1)
    arrest_tail(np.concatenate([rng.exponential(0.2, 300), 2.0 * (1 + rng.pareto(1.2, 60))]), t_clog=2.0,
                n_bootstrap=5, n_gof=2, seed=1)


def _crowd() -> None:
    from discrete import social_force as sf

    sf.run(n_pedestrians=6, duration=1.0, seed=1)


def _crowd_variants() -> None:
    """The effect sets of the later crowd sections, one compiled kernel each (flags are compile-time
    constants): without this, each of a section's worker processes compiles the same kernel at once
    (~10 s of one core each). The peers' "egress-nf" (no friction) and the replay rooms' set
    (capacity, and its body-size and width studies)."""
    from comparison.records.replay import CROWD_EFFECTS
    from comparison.studies.capacity import FITTED as ROOM_SETS
    from comparison.studies.peers import CROWD_ENGINES
    from discrete import social_force as sf

    sets = [list(CROWD_ENGINES["egress-nf"][1]), list(ROOM_SETS["joint"].get("effects", CROWD_EFFECTS))]
    for eff in sets:
        sf.run(n_pedestrians=6, duration=1.0, seed=1, effects=eff)


def _two_sample() -> None:
    from comparison.stats.inference import two_sample

    two_sample(np.arange(1, 30) % 5 + 1, np.arange(1, 25) % 4 + 1, seed=1, n_resamples=9)


def _gap() -> None:
    from continuum import gap
    from continuum import mean_field as mf

    gap.warmup()
    mf.run(r0_over_dr=3.0, steps=50)


#: (study, warm call): each study's kernels, in the order the main job reaches them
#: (:data:`comparison.commands.reproduce.EXECUTION_ORDER`; shell and gap are only the test suite's)
WARMERS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("continuum", _continuum_backwards), ("shell", _shell), ("peers", _crowd_variants), ("experiments", _tails),
    ("evacuation", _crowd), ("evacuation", _two_sample), ("gap", _gap),
)


#: studies whose warm call compiles in the reverse of the study's own order (worth running beside it)
BACKWARDS = ("continuum",)
#: studies the job's side process does not warm (the test suite's start still does): the shell model
#: starts second, before this process, busy with the continuum's kernels from the other end, could
#: reach it, and the gap regime runs beside the others from the first study's end
#: (:data:`comparison.commands.reproduce.BESIDE`) and compiles its own kernels at once; warming
#: them here only compiled them a second time, beside, on a job that has no idle core to spare
NOT_AHEAD = ("shell", "gap")


def warm(studies: Sequence[str] | None = None) -> list[str]:
    """Call the warm calls of ``studies`` (default: all) in order; returns the ones that failed."""
    failed = []
    for name, fn in WARMERS:
        if studies is not None and name not in studies:
            continue
        try:
            fn()
        except Exception as e:  # best effort: the study compiles the kernel itself
            failed.append(f"{name}.{fn.__name__}: {type(e).__name__}: {e}")
    return failed


def start(studies: Sequence[str]) -> subprocess.Popen | None:
    """Launch the side process (niceness :data:`NICE`) for ``studies`` after the first (the main process is already on that
    one, unless it is in :data:`BACKWARDS`); None when off (``EGRESS_PRECOMPILE=0``) or nothing to warm."""
    # the first study is the main process's; only the continuum's warm call runs the other way round
    later = [s for i, s in enumerate(studies) if (i > 0 or s in BACKWARDS) and s not in NOT_AHEAD
             and any(s == n for n, _ in WARMERS)]
    if not later or os.environ.get("EGRESS_PRECOMPILE", "1") == "0":
        return None
    return _spawn(later)


def _spawn(studies: Sequence[str]) -> subprocess.Popen | None:
    """``python -m comparison.commands.precompile STUDIES...`` (silent), None if it cannot start."""
    from comparison.pipeline.progress import UNMETERED_CHILDREN

    try:
        proc = subprocess.Popen([sys.executable, "-m", "comparison.commands.precompile", *studies],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None
    UNMETERED_CHILDREN.add(proc.pid)  # not a study's cost: the job's total counts it once reaped
    return proc


def compile_now(groups: Sequence[Sequence[str]], *, timeout: float = 600.0) -> None:
    """Warm each group of studies in its own side process, all at once, and wait for them (the test
    suite's start: ``tests/conftest.py``)."""
    procs = [_spawn(g) for g in groups if g]  # (no studies would mean all of them)
    for proc in procs:
        if proc is None:
            continue
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def stop(proc: subprocess.Popen | None) -> None:
    """End a side process of the job if it is still running (the job is done or interrupted): this
    one, or the studies run beside the others (:mod:`comparison.commands.reproduce`)."""
    from comparison.pipeline.progress import UNMETERED_CHILDREN

    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    UNMETERED_CHILDREN.discard(proc.pid)


#: niceness of the side process. Not lower: the job keeps both cores busy (the studies beside the
#: others fill the idle time, :data:`comparison.commands.reproduce.BESIDE`), and at niceness 19 this
#: process starved until the studies it warms had compiled their kernels themselves, the crowd's in
#: each worker at once (measured: 30 compilations and 610 CPU-s in a job against 21 and 558). Its
#: compilations are work the job needs anyway, done once and before they are needed.
NICE = 0

if __name__ == "__main__":
    try:
        if NICE:
            os.nice(NICE)
    except OSError:
        pass
    bad = warm(sys.argv[1:] or None)
    for line in bad:
        print(line, file=sys.stderr)
    sys.exit(0)
