"""Where the runs of a sweep execute: local processes or a Dask distributed cluster.

Both take the task list of :func:`comparison.runs.sweep.plan`, a store path, and call
``on_result(index, result, completed)`` in this (the client) process as runs finish, in whatever
order they finish; the caller assembles ``sweep.parquet``. Results never depend on where a run
executed: each task carries its configuration and its seed.

Dask (the optional ``dask`` extra, ``pip install -e ".[dask]"``): ``scheduler="local"`` starts a
``LocalCluster`` of ``workers`` processes with one thread each (nannies restart a worker that
dies) and no dashboard; any other value is the address of a running scheduler
(``tcp://host:port``), whose workers write the run directories to the store path (a shared
filesystem, same path on every host) and return the summaries. See ``docs/deployment.md``.
"""
from __future__ import annotations

import concurrent.futures as cf
import signal
import uuid
from typing import Callable, Sequence

__all__ = ["run_on_processes", "run_on_executor", "run_on_dask", "check_scheduler", "DASK_MISSING", "SCHEDULER_SCHEMES"]

OnResult = Callable[[int, dict, int], None]
RunTask = Callable[[dict, str], dict]

SCHEDULER_SCHEMES = ("tcp://", "tls://", "ucx://", "ws://", "wss://", "inproc://")
DASK_MISSING = "--scheduler needs Dask distributed: python3 -m pip install -e '.[dask]' (or 'dask[distributed]>=2024')"
# Seconds to wait for a remote scheduler before giving up with a one-line error.
CONNECT_TIMEOUT_S = 10


def check_scheduler(scheduler: str) -> None:
    """Refuse a ``--scheduler`` value that is neither ``local`` nor an address, and a missing Dask,
    before any work (``ValueError`` naming the option)."""
    if scheduler != "local" and not scheduler.startswith(SCHEDULER_SCHEMES):
        raise ValueError(f"--scheduler {scheduler!r}: expected 'local' or a scheduler address such as "
                         f"tcp://host:8786")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError(DASK_MISSING) from None


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group; the parent alone decides (it stops the workers).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_on_processes(tasks: Sequence[dict], out_dir: str, *, workers: int, run_task: RunTask,
                     on_result: OnResult) -> None:
    """Run the tasks on a local process pool; on KeyboardInterrupt stop the workers at once."""
    pool = cf.ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    try:
        run_on_executor(pool, tasks, out_dir, run_task=run_task, on_result=on_result)
    except BaseException:
        # Interrupted (or a run failed): the running workers are stopped now rather than after
        # their run. A killed run leaves no run.json (store: run.json last).
        for proc in list(getattr(pool, "_processes", {}).values()):  # no public API for this
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def run_on_executor(executor: cf.Executor, tasks: Sequence[dict], out_dir: str, *, run_task: RunTask,
                    on_result: OnResult) -> None:
    """Run the tasks on any ``concurrent.futures.Executor``; on an error or KeyboardInterrupt
    nothing more starts (pending tasks are cancelled) and the exception propagates."""
    futures = {executor.submit(run_task, t, out_dir): n for n, t in enumerate(tasks)}
    try:
        for count, fut in enumerate(cf.as_completed(futures), 1):
            on_result(futures[fut], fut.result(), count)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise


def run_on_dask(tasks: Sequence[dict], out_dir: str, *, scheduler: str, workers: int, run_task: RunTask,
                on_result: OnResult) -> None:
    """Run the tasks on Dask distributed (a ``LocalCluster`` for ``"local"``, else ``scheduler``).

    Each run is one task with ``pure=False`` and a key naming its run key, so it is recomputed
    (not shared) if submitted again, and the dashboard and logs show which run a task is. A task
    whose worker dies is rerun by the scheduler on another worker (up to the scheduler's
    ``distributed.scheduler.allowed-failures``); the run directory it half wrote has no
    ``run.json`` and is overwritten.
    """
    check_scheduler(scheduler)
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise OSError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
    token = uuid.uuid4().hex[:8]
    futures = []
    try:
        index = {}
        for n, t in enumerate(tasks):
            fut = client.submit(run_task, t, out_dir, key=f"egress-run-{t['key']}-{token}", pure=False)
            index[fut.key] = n
            futures.append(fut)
        for count, fut in enumerate(as_completed(futures), 1):
            on_result(index[fut.key], fut.result(), count)
            fut.release()
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
