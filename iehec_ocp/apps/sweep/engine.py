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
import math
import os
import time
from collections.abc import Mapping
from typing import Any

from iehec_ocp.apps.sweep.executors import as_cf_executor, make_executor
from iehec_ocp.apps.sweep.results import SweepResult
from iehec_ocp.apps.sweep.spec import (
    RESERVED_COLUMNS,
    SweepSpec,
    SweepSpecError,
    expand_cases,
    resolve_function,
)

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
        if not math.isfinite(outputs[key]):
            raise ValueError(f"output {key!r} = {outputs[key]!r} is not finite (a NaN or inf result is a failed case)")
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
        Rows in case order (see :func:`expand_cases`).  A case whose function raises or
        returns a NaN or infinite output, or whose future fails (e.g. a worker died), is a
        row with ``status="failed"``,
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
        pool = as_cf_executor(executor)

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
