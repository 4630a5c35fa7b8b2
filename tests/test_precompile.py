"""The side process that compiles later studies' kernels ahead (issue 28): every warm call is a valid
call of the public function it warms (a renamed argument would silently bring the compilation back
onto the main job's path), it is started only when there is a later study to warm, can be turned
off, and is ended when the job ends."""
from __future__ import annotations

from comparison.commands.reproduce import STUDIES
from comparison.commands import precompile


def test_every_warm_call_runs():
    assert precompile.warm() == []


def test_warmers_name_studies_in_the_jobs_order():
    from comparison.commands.reproduce import execution_order

    order = execution_order(list(STUDIES))
    names = [n for n, _ in precompile.WARMERS]
    assert set(names) <= set(order) and sorted(order) == sorted(STUDIES)
    # the order the job runs the studies in (the studies beside the others compile their own)
    main = [n for n in names if n not in precompile.NOT_AHEAD]
    assert [order.index(n) for n in main] == sorted(order.index(n) for n in main)


def test_started_only_for_later_studies_and_stopped(monkeypatch):
    monkeypatch.delenv("EGRESS_PRECOMPILE", raising=False)
    assert precompile.start(["shell"]) is None  # the main process is on it already
    assert precompile.start(["experiments", "vibrated"]) is None  # nothing to warm
    assert precompile.start(["experiments", "shell", "gap"]) is None  # they compile their own at once
    p = precompile.start(["continuum"])  # compiled from the other end
    assert p is not None
    precompile.stop(p)
    monkeypatch.setenv("EGRESS_PRECOMPILE", "0")
    assert precompile.start(["continuum", "shell"]) is None
    monkeypatch.setenv("EGRESS_PRECOMPILE", "1")
    p = precompile.start(["continuum", "shell"])
    assert p is not None
    precompile.stop(p)
    assert p.poll() is not None
    precompile.stop(None)


def test_compile_now_waits_for_every_group():
    import time

    t0 = time.perf_counter()
    precompile.compile_now([["vibrated"], []])  # nothing to warm, and an empty group skipped
    assert time.perf_counter() - t0 < 60
