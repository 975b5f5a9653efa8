"""Executors of a parameter sweep: a local process pool or a Dask cluster behind the
:class:`concurrent.futures.Executor` interface (see :mod:`iehec_ocp.apps.sweep.engine`)."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import re
from collections.abc import Callable
from typing import Any

__all__ = ["DASK_HINT", "make_executor", "as_cf_executor"]

#: What to do when dask is missing.
DASK_HINT = 'dask is not installed: pip install "iehec-ocp[dask]"'


class _DaskExecutor(cf.Executor):
    """A ``ClientExecutor`` that also closes the client (and cluster) it owns on shutdown."""

    def __init__(self, client: Any, cluster: Any = None) -> None:
        self.client = client
        self.cluster = cluster
        self._inner = client.get_executor(pure=False)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        return self._inner.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._inner.shutdown(wait=wait and not cancel_futures)
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.client!r}>"


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(DASK_HINT) from exc
    return distributed


def make_executor(scheduler: str | None = None, max_workers: int | None = None) -> cf.Executor:
    """Create an executor for :func:`run_sweep`.

    Parameters
    ----------
    scheduler : str or None, optional
        * ``None`` or ``"process"``: a :class:`concurrent.futures.ProcessPoolExecutor` with
          the ``"spawn"`` start method.  Spawn (rather than Linux's default ``fork``) is
          safe in a process that already runs threads (tqdm, a dask client, BLAS or CasADi
          thread pools) and behaves the same on every OS; its workers start a fresh
          interpreter with the parent's ``sys.path``, so the calling script needs an
          ``if __name__ == "__main__":`` guard.
        * ``"local"``: a local ``dask.distributed.LocalCluster`` (one single-threaded
          worker process per core, bound to 127.0.0.1; its HTTP server and
          dashboard, if bokeh is installed, on a free loopback port) and a client on it.
        * an address such as ``"tcp://10.0.0.5:8786"``: a ``dask.distributed.Client``
          connected to that scheduler.  Its workers must be able to import ``iehec_ocp``
          and the case function.
    max_workers : int or None, optional
        Number of worker processes (``os.cpu_count()`` when None).  Ignored for a remote
        scheduler address.

    Returns
    -------
    concurrent.futures.Executor
        For dask, a wrapper around ``client.get_executor(pure=False)`` whose ``shutdown``
        also closes the client and, for ``"local"``, the cluster.  Use it as a context
        manager or call ``shutdown()``.

    Raises
    ------
    ImportError
        For ``"local"`` or an address when dask is not installed
        (``pip install "iehec-ocp[dask]"``).
    ValueError
        For any other string, or a non-positive ``max_workers``.
    """
    if max_workers is not None and (not isinstance(max_workers, int) or max_workers < 1):
        raise ValueError(f"max_workers must be a positive int or None, got {max_workers!r}")
    if scheduler is None or scheduler == "process":
        from iehec_ocp.io.interrupts import quiet_worker_interrupts

        return cf.ProcessPoolExecutor(
            max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=quiet_worker_interrupts,  # Ctrl-C: the workers end silently, the parent reports
        )
    if scheduler == "local":
        distributed = _import_distributed()
        cluster = distributed.LocalCluster(
            n_workers=max_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )
        try:
            client = distributed.Client(cluster)
        except BaseException:
            cluster.close()
            raise
        return _DaskExecutor(client, cluster)
    if isinstance(scheduler, str) and re.match(r"^[a-z][a-z0-9+.-]*://\S+$", scheduler):
        distributed = _import_distributed()
        return _DaskExecutor(distributed.Client(scheduler))
    raise ValueError(
        f"unknown scheduler {scheduler!r}; allowed: None or 'process' (local process pool), "
        "'local' (local dask cluster), or a dask scheduler address such as "
        "'tcp://host:8786'"
    )


def as_cf_executor(executor: Any) -> cf.Executor:
    """The ``concurrent.futures`` executor of ``executor`` (a dask client's, with ``pure=False``).

    Parameters
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client
        Where the cases run.

    Returns
    -------
    concurrent.futures.Executor
        ``executor`` itself, or the client's executor.
    """
    if isinstance(executor, cf.Executor):
        return executor
    get_executor = getattr(executor, "get_executor", None)
    if callable(get_executor):  # dask.distributed.Client
        # pure=False: Client.submit defaults to pure=True, which gives identical cases the
        # same key and runs them once; each case must run (and be timed) on its own.
        return get_executor(pure=False)
    raise TypeError(
        "executor must be a concurrent.futures.Executor or a dask.distributed.Client, "
        f"got {type(executor).__name__}"
    )
