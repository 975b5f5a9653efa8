"""Generic parameter-sweep engine running cases on any ``concurrent.futures`` executor.

A sweep is described by a :class:`SweepSpec`: a case function given by its dotted path
``"package.module:function"``, a dict of fixed keyword arguments (``base``), and a full
factorial ``grid`` and/or an explicit list of ``cases``.  :func:`run_sweep` submits every
case to an executor, gathers the results as they complete (with a tqdm progress bar) and
returns a :class:`SweepResult` whose rows are in case order, whatever the completion order
and whichever executor ran them.

Executors
---------
Anything implementing :class:`concurrent.futures.Executor` whose ``submit`` returns real
:class:`concurrent.futures.Future` objects works:

* ``None`` (default): a local :class:`~concurrent.futures.ProcessPoolExecutor` using the
  ``"spawn"`` start method (see :func:`make_executor`).
* a :class:`dask.distributed.Client`: it is *not* a ``concurrent.futures.Executor`` and its
  ``submit`` returns ``distributed.Future`` objects, which ``concurrent.futures.wait`` and
  ``as_completed`` reject (``AttributeError: 'Future' object has no attribute
  '_condition'``).  :func:`run_sweep` therefore converts a client with
  ``client.get_executor(pure=False)``, a ``distributed.cfexecutor.ClientExecutor`` (a real
  ``concurrent.futures.Executor`` returning ``concurrent.futures.Future`` objects).
* :func:`make_executor` builds either of those from a scheduler string.

How cases reach the workers
---------------------------
Workers receive only the private top-level helper of this module plus the dotted path of
the case function and the case's keyword arguments (a plain dict, passed positionally, so
that case parameters named ``key``, ``workers``, ``priority``, ``pure`` ... are never taken
by ``dask.distributed.Client.submit`` as its own options).  Each worker imports the case
function by its dotted path, so ``iehec_ocp`` and the module defining the case function must
be importable *on the workers*: installed (``pip install -e .``) or on ``sys.path``.  Local
process pools and local dask clusters start their workers with ``spawn``, which hands the
parent's ``sys.path`` to the children, so running from the repository root works too.

Scripts that call :func:`run_sweep` with a process-based executor must guard their entry
point with ``if __name__ == "__main__":`` (the ``spawn`` start method re-imports the main
module in every worker).

Example
-------
>>> spec = SweepSpec(name="demo", function="iehec_ocp.apps.sweep.engine:example_case",
...                  base={"length": 2.0}, grid={"mass": [100.0, 300.0]})
>>> [case["mass"] for case in expand_cases(spec)]
[100.0, 300.0]
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import math
import multiprocessing
import numbers
import os
import re
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RESERVED_COLUMNS",
    "SweepResult",
    "SweepSpec",
    "SweepSpecError",
    "example_case",
    "expand_cases",
    "make_executor",
    "resolve_function",
    "run_sweep",
]

#: Column names that the engine adds to every row; case parameters and outputs may not use them.
from iehec_ocp.apps.sweep.spec import (  # noqa: E402 - re-exported API
    _DASK_HINT,
    RESERVED_COLUMNS,
    SweepSpec,
    SweepSpecError,
    expand_cases,
    resolve_function,
)

# --------------------------------------------------------------------------- worker side


def _run_case(function_path: str, case: dict[str, Any]) -> dict[str, Any]:
    """Run one case in a worker; never raises an ``Exception`` (returns it as text).

    Returning the error as a string avoids shipping exception objects (which may not
    pickle, e.g. from compiled extensions) back from the worker.
    """
    start = time.perf_counter()
    try:
        func = resolve_function(function_path, source="<worker>")
        raw = func(**case)
        outputs = _check_outputs(raw, case)
        error = None
    except Exception as exc:  # a failing case must not abort the sweep
        outputs = {}
        error = f"{type(exc).__name__}: {exc}"
    return {"outputs": outputs, "error": error, "wall_time_s": time.perf_counter() - start}


def _check_outputs(raw: Any, case: Mapping[str, Any]) -> dict[str, float]:
    if not isinstance(raw, Mapping):
        raise TypeError(f"a case function must return a dict[str, float], got {type(raw).__name__}")
    outputs: dict[str, float] = {}
    for key, value in raw.items():
        if not isinstance(key, str):
            raise TypeError(f"output names must be strings, got {key!r}")
        if key in RESERVED_COLUMNS or key in case:
            raise ValueError(f"output {key!r} collides with a case parameter or a reserved column")
        try:
            outputs[key] = float(value)
        except (TypeError, ValueError):
            raise TypeError(
                f"output {key!r} must be a real number, got {type(value).__name__} {value!r}"
            ) from None
    return outputs


def example_case(
    mass: float, length: float = 1.0, gravity: float = 9.81, delay_s: float = 0.0
) -> dict[str, float]:
    """Toy deterministic case function for documentation and tests.

    A point mass ``mass`` [kg] held at the tip of a horizontal boom of ``length`` [m].

    Parameters
    ----------
    mass : float
        Payload mass [kg]; must be non-negative.
    length : float, optional
        Boom length [m]; must be positive.
    gravity : float, optional
        Gravitational acceleration [m/s^2].
    delay_s : float, optional
        Sleep this long before returning, to mimic a long simulation (it does not change
        the outputs).

    Returns
    -------
    dict of str to float
        ``force`` = m g [N], ``moment`` = m g L [N m], ``energy`` = m g L / 2 [J]
        (potential energy gained lifting the mass by L/2).

    Raises
    ------
    ValueError
        If ``mass`` is negative or ``length`` is not positive.
    """
    if mass < 0:
        raise ValueError(f"mass must be >= 0 kg, got {mass}")
    if length <= 0:
        raise ValueError(f"length must be > 0 m, got {length}")
    if delay_s > 0:
        time.sleep(delay_s)
    force = mass * gravity
    return {"force": force, "moment": force * length, "energy": 0.5 * force * length}


# --------------------------------------------------------------------------- results


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass
class SweepResult:
    """Rows of a finished sweep, in case order.

    Parameters
    ----------
    rows : list of dict
        One dict per case with every key of ``columns``: ``case_id`` (0-based position in
        :func:`expand_cases` order), the case parameters (``None`` where a case lacks one),
        the outputs (NaN for a failed case), ``status`` (``"ok"`` or ``"failed"``),
        ``error`` (``""`` or ``"ExceptionType: message"``) and ``wall_time_s`` (time spent
        in the case function, measured on the worker).
    columns : list of str
        Column order: ``case_id``, parameters, outputs, ``status``, ``error``,
        ``wall_time_s``.
    param_names : list of str, optional
        The parameter columns.
    output_names : list of str, optional
        The output columns (union over successful cases, in order of first appearance).
    name : str, optional
        Name of the sweep.
    """

    rows: list[dict[str, Any]]
    columns: list[str]
    param_names: list[str] = field(default_factory=list)
    output_names: list[str] = field(default_factory=list)
    name: str = "sweep"

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows whose case failed (``status == "failed"``), in case order."""
        return [row for row in self.rows if row["status"] == "failed"]

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Return the columns as numpy arrays.

        Returns
        -------
        dict of str to numpy.ndarray
            ``case_id`` as int, outputs and ``wall_time_s`` as float (NaN for failures),
            parameters as float where every value is a real number (else object arrays),
            ``status`` and ``error`` as str arrays.
        """
        arrays: dict[str, np.ndarray] = {}
        for col in self.columns:
            values = [row[col] for row in self.rows]
            if col == "case_id":
                arrays[col] = np.asarray(values, dtype=int)
            elif col in ("status", "error"):
                arrays[col] = np.asarray(values, dtype=str)
            elif col == "wall_time_s" or col in self.output_names:
                arrays[col] = np.asarray(values, dtype=float)
            elif values and all(_is_number(v) for v in values):
                arrays[col] = np.asarray(values, dtype=float)
            else:
                arr = np.empty(len(values), dtype=object)
                arr[:] = values
                arrays[col] = arr
        return arrays

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows to a CSV file, atomically.

        The file is written to a temporary file in the same directory, flushed to disk, then
        moved over ``path`` with :func:`os.replace`: readers see either the old file or the
        whole new one, and a failure leaves no partial file (nor the temporary file).

        Parameters
        ----------
        path : str or os.PathLike
            Destination file.

        Returns
        -------
        pathlib.Path
            ``path``.

        Notes
        -----
        Floats are written with ``repr`` (exact round trip), NaN as ``nan``, a missing
        parameter (``None``) as an empty field.
        """

        def write(tmp: Path) -> None:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                writer = csv.writer(fh)
                writer.writerow(self.columns)
                for row in self.rows:
                    writer.writerow(["" if row[c] is None else row[c] for c in self.columns])
                fh.flush()
                os.fsync(fh.fileno())

        return _atomic_write(Path(path), write)

    def to_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows to a Parquet file, atomically (see :meth:`to_csv`).

        Parameters
        ----------
        path : str or os.PathLike
            Destination file.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        ImportError
            If neither pyarrow nor pandas (with a Parquet engine) is installed.
        """
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            pa = pq = None
        if pa is not None:

            def write(tmp: Path) -> None:
                table = pa.Table.from_pylist(
                    [{c: row[c] for c in self.columns} for row in self.rows]
                )
                pq.write_table(table, tmp)

            return _atomic_write(Path(path), write)
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                "SweepResult.to_parquet needs pyarrow (or pandas with a Parquet engine): "
                "pip install pyarrow"
            ) from None

        def write_pd(tmp: Path) -> None:
            pd.DataFrame(self.rows, columns=self.columns).to_parquet(tmp, index=False)

        return _atomic_write(Path(path), write_pd)


def _atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    directory = path.parent
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    # Create it ourselves (mode 0o666 minus umask, like a plain open()) so the final file
    # gets ordinary permissions, unlike tempfile's 0o600.
    os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if hasattr(os, "O_DIRECTORY"):  # persist the rename itself (POSIX), best effort
        with contextlib.suppress(OSError):
            fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    return path


# --------------------------------------------------------------------------- executors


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
        raise ImportError(_DASK_HINT) from exc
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
        return cf.ProcessPoolExecutor(
            max_workers=max_workers, mp_context=multiprocessing.get_context("spawn")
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


def _as_cf_executor(executor: Any) -> cf.Executor:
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


# --------------------------------------------------------------------------- engine


def _failed(error: str, wall: float = math.nan) -> dict[str, Any]:
    return {"outputs": {}, "error": error, "wall_time_s": wall}


def run_sweep(
    spec: SweepSpec,
    executor: Any = None,
    *,
    progress: bool = True,
    max_workers: int | None = None,
) -> SweepResult:
    """Run every case of a sweep and collect the results in case order.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where to run the cases.  None (default) creates a spawn-based
        ``ProcessPoolExecutor`` with ``min(max_workers or os.cpu_count(), n_cases)``
        workers and shuts it down afterwards; an executor or client passed in is left
        running.  A dask client is used through ``client.get_executor(pure=False)``.
    progress : bool, optional
        Show a tqdm progress bar (on stderr) while cases complete.
    max_workers : int, optional
        Workers of the default process pool; ignored when ``executor`` is given.

    Returns
    -------
    SweepResult
        Rows in case order (see :func:`expand_cases`).  A case whose function raises, or
        whose future fails (e.g. a worker died), is a row with ``status="failed"``,
        ``error="ExceptionType: message"`` and NaN outputs; the other cases still run.
        For deterministic case functions the rows are identical whichever executor ran
        them, except ``wall_time_s``.

    Raises
    ------
    SweepSpecError
        If ``spec.function`` cannot be imported here (checked before submitting anything).
    """
    from tqdm import tqdm

    resolve_function(spec.function)
    cases = expand_cases(spec)
    n = len(cases)
    owned = executor is None
    if owned:
        workers = min(max_workers or os.cpu_count() or 1, max(n, 1))
        pool: cf.Executor = make_executor(None, workers)
    else:
        pool = _as_cf_executor(executor)

    results: list[dict[str, Any] | None] = [None] * n
    futures: dict[cf.Future, int] = {}
    interrupted = False
    try:
        with tqdm(total=n, desc=spec.name, unit="case", disable=not progress) as bar:
            for i, case in enumerate(cases):
                try:
                    fut = pool.submit(_run_case, spec.function, case)
                except cf.BrokenExecutor as exc:  # a worker died: the pool takes no more work
                    results[i] = _failed(f"{type(exc).__name__}: {exc}")
                    bar.update(1)
                    continue
                except RuntimeError:
                    raise  # "cannot schedule new futures after shutdown": a usage error
                except Exception as exc:  # e.g. an unpicklable parameter
                    results[i] = _failed(f"{type(exc).__name__}: {exc}")
                    bar.update(1)
                    continue
                if not isinstance(fut, cf.Future):
                    raise TypeError(
                        f"{type(pool).__name__}.submit returned {type(fut).__name__}, not a "
                        "concurrent.futures.Future (for dask, pass the Client itself or "
                        "client.get_executor())"
                    )
                futures[fut] = i
            n_failed = sum(1 for r in results if r is not None)
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    res = fut.result()
                except cf.CancelledError:
                    res = _failed("CancelledError: the case was cancelled")
                except Exception as exc:  # dead worker, unpicklable case...
                    res = _failed(f"{type(exc).__name__}: {exc}")
                results[i] = res
                if res["error"] is not None:
                    n_failed += 1
                    bar.set_postfix(failed=n_failed, refresh=False)
                bar.update(1)
    except BaseException:
        interrupted = True
        for fut in futures:
            fut.cancel()
        raise
    finally:
        if owned:
            pool.shutdown(wait=not interrupted, cancel_futures=interrupted)

    return _build_result(spec, cases, results)


def _build_result(
    spec: SweepSpec, cases: list[dict[str, Any]], results: list[dict[str, Any] | None]
) -> SweepResult:
    params: list[str] = []
    for case in cases:
        params.extend(k for k in case if k not in params)
    outputs: list[str] = []
    for res in results:
        if res is not None and res["error"] is None:
            outputs.extend(k for k in res["outputs"] if k not in outputs)
    columns = ["case_id", *params, *outputs, "status", "error", "wall_time_s"]

    rows: list[dict[str, Any]] = []
    for i, (case, res) in enumerate(zip(cases, results, strict=True)):
        assert res is not None  # every future was gathered
        ok = res["error"] is None
        row: dict[str, Any] = {"case_id": i}
        row.update({p: case.get(p) for p in params})
        row.update({o: res["outputs"].get(o, math.nan) if ok else math.nan for o in outputs})
        row["status"] = "ok" if ok else "failed"
        row["error"] = "" if ok else res["error"]
        row["wall_time_s"] = float(res["wall_time_s"])
        rows.append(row)
    return SweepResult(
        rows=rows, columns=columns, param_names=params, output_names=outputs, name=spec.name
    )
