"""Independent NLP solves on several cores (forked processes).

IPOPT with MUMPS runs on one core, and the pipeline has independent solves
(the relaxation from several warm starts; the relaxation re-solved from the
integer point beside the switching-time optimisation).  Forked workers
inherit the already built CasADi functions, so nothing is serialised but the
results (plain NumPy data).  On one core, or where ``fork`` does not exist,
the tasks run one after the other in this process.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

from iehec_ocp.io.interrupts import quiet_worker_interrupts

__all__ = ["run_parallel", "race", "available_workers"]

T = TypeVar("T")

_TASKS: Sequence[Callable[[], object]] = ()


def _run_task(index: int):
    return _TASKS[index]()


def available_workers() -> int:
    """Cores this process may use (``IEHEC_OCP_WORKERS`` overrides; 1 disables the processes).

    Returns
    -------
    int
        Number of worker processes, at least 1.
    """
    env = os.environ.get("IEHEC_OCP_WORKERS")
    if env:
        return max(int(env), 1)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_parallel(tasks: Sequence[Callable[[], T]]) -> list[T]:
    """Call every task and return their results in order, on up to :func:`available_workers` processes.

    Parameters
    ----------
    tasks : sequence of callables
        Zero-argument callables; the results of all but the first must be picklable.

    Returns
    -------
    list
        ``[task() for task in tasks]``.  An exception in a task is raised here.

    Notes
    -----
    The first task runs in this process (its result need not be picklable),
    the others in forked workers meanwhile.
    """
    global _TASKS
    workers = min(available_workers(), len(tasks))
    if workers < 2 or "fork" not in mp.get_all_start_methods():
        return [t() for t in tasks]
    _TASKS = tasks
    try:
        with ProcessPoolExecutor(max_workers=workers - 1, mp_context=mp.get_context("fork"),
                                 initializer=quiet_worker_interrupts) as pool:
            futures = [pool.submit(_run_task, k) for k in range(1, len(tasks))]
            first = tasks[0]()
            return [first] + [f.result() for f in futures]
    finally:
        _TASKS = ()


def race(tasks: Sequence[Callable[[], T]], *, done: Callable[[T], bool], grace: float = 0.5,
         min_wait: float = 3.0) -> list[T | None]:
    """Run every task in a worker process; stop the laggards once one task has succeeded.

    When the first result with ``done(result)`` arrives after ``T`` seconds,
    the others get ``max(grace * T, min_wait)`` more seconds, then their
    processes are terminated and their results are ``None``.  Used for the
    relaxation from several warm starts: a start that converges late (or
    runs into the iteration limit) rarely beats one that converged early.

    Parameters
    ----------
    tasks : sequence of callables
        Zero-argument callables with picklable results.
    done : callable
        Whether a result counts as a success.
    grace, min_wait : float
        Extra time of the others after the first success: a share of the
        time so far, and its minimum [s].

    Returns
    -------
    list
        The results in task order, ``None`` for terminated tasks.
    """
    global _TASKS
    workers = min(available_workers(), len(tasks))
    if workers < 2 or "fork" not in mp.get_all_start_methods():
        return [t() for t in tasks]
    _TASKS = tasks
    t0 = time.perf_counter()
    pool = mp.get_context("fork").Pool(processes=workers, initializer=quiet_worker_interrupts)
    try:
        pending = {k: pool.apply_async(_run_task, (k,)) for k in range(len(tasks))}
        results: list[T | None] = [None] * len(tasks)
        deadline = None
        while pending:
            for k in [k for k, a in pending.items() if a.ready()]:
                results[k] = pending.pop(k).get()
                if deadline is None and done(results[k]):
                    elapsed = time.perf_counter() - t0
                    deadline = time.perf_counter() + max(grace * elapsed, min_wait)
            if deadline is not None and time.perf_counter() > deadline:
                break
            time.sleep(0.02)
        return results
    finally:
        pool.terminate()
        pool.join()
        _TASKS = ()
