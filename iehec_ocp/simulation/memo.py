"""A run-scoped memo of simulations: the same simulation asked twice in one run is computed once.

``iehec-ocp report`` runs its studies inside :func:`memoized_runs`; while it is active,
:meth:`iehec_ocp.simulation.simulator.Simulator.run` looks every run up by a key of everything
that determines its result (the generated code of the model's right-hand side and quadratures,
the state, input and quadrature names, the parameter values, initial state, input schedule,
duration, tolerances, sample spacing and step limit) and returns a copy of a stored result
instead of integrating again.  Studies that share a simulation (the thesis cycle with the thesis
gains in the chapter-7 study and in the tuning study's verification) therefore share it without
knowing of each other.  Outside :func:`memoized_runs` nothing is stored.

The memo is bounded (least recently used results are dropped beyond :data:`MAX_BYTES`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
from collections import OrderedDict
from collections.abc import Iterator

import numpy as np

from iehec_ocp.simulation.results import SimulationResult

__all__ = ["RunMemo", "memoized_runs", "active_memo", "MAX_BYTES"]

#: Largest total size of the stored results [bytes].
MAX_BYTES = 256 * 2**20

_ACTIVE: list[RunMemo] = []


def _nbytes(r: SimulationResult) -> int:
    return sum(a.nbytes for a in (r.t, r.x, r.u, r.q))


class RunMemo:
    """Simulation results by key, least recently used dropped beyond ``max_bytes``.

    Parameters
    ----------
    max_bytes : int, optional
        Bound on the memory the stored results take [bytes].

    Attributes
    ----------
    hits, misses : int
        How many runs were served from the memo and how many were computed.
    """

    def __init__(self, max_bytes: int = MAX_BYTES):
        self.max_bytes = max_bytes
        self._store: OrderedDict[str, SimulationResult] = OrderedDict()
        self._bytes = 0
        self.hits = self.misses = 0

    @staticmethod
    def key(model_code: str, parts: tuple) -> str:
        """A SHA-256 of the model's code and the run's arguments (arrays by their bytes).

        Parameters
        ----------
        model_code : str
            Generated code of the model (identifies it).
        parts : tuple
            The run's arguments (names, scaling, parameters, ``x0``, schedule, duration, integrator settings).

        Returns
        -------
        str
            The hexadecimal digest.
        """
        h = hashlib.sha256(model_code.encode())
        for p in parts:
            if isinstance(p, np.ndarray):
                h.update(np.ascontiguousarray(p, float).tobytes())
                h.update(str(p.shape).encode())
            else:
                h.update(repr(p).encode())
            h.update(b"\0")
        return h.hexdigest()

    def get(self, key: str, system) -> SimulationResult | None:
        """A copy of the stored result, for ``system`` (the caller's model object), or None.

        Parameters
        ----------
        key : str
            Key of the run (:meth:`key`).
        system : SystemModel
            The caller's model object, attached to the returned copy.

        Returns
        -------
        SimulationResult or None
            A copy of the stored result, or None on a miss.
        """
        r = self._store.get(key)
        if r is None:
            self.misses += 1
            return None
        self.hits += 1
        self._store.move_to_end(key)
        return dataclasses.replace(r, system=system, t=r.t.copy(), x=r.x.copy(), u=r.u.copy(), q=r.q.copy(),
                                   params=r.params.copy(), stats=dict(r.stats, memo_hit=True), _y=None,
                                   _ycols={})

    def put(self, key: str, result: SimulationResult) -> None:
        """Store a copy of ``result`` (dropping the oldest beyond the size bound).

        Parameters
        ----------
        key : str
            Key of the run (:meth:`key`).
        result : SimulationResult
            The result to store (a copy is kept).
        """
        stored = dataclasses.replace(result, t=result.t.copy(), x=result.x.copy(), u=result.u.copy(),
                                     q=result.q.copy(), params=result.params.copy(), _y=None, _ycols={})
        self._store[key] = stored
        self._bytes += _nbytes(stored)
        while self._bytes > self.max_bytes and len(self._store) > 1:
            _, old = self._store.popitem(last=False)
            self._bytes -= _nbytes(old)


def active_memo() -> RunMemo | None:
    """The memo of the innermost :func:`memoized_runs`, or None.

    Returns
    -------
    RunMemo or None
        The active memo, or None outside any :func:`memoized_runs` block.
    """
    return _ACTIVE[-1] if _ACTIVE else None


@contextlib.contextmanager
def memoized_runs(memo: RunMemo | None = None) -> Iterator[RunMemo]:
    """Memoise every :meth:`Simulator.run <iehec_ocp.simulation.simulator.Simulator.run>` inside the block.

    Parameters
    ----------
    memo : RunMemo, optional
        The memo to use (default a new one), e.g. to share one between blocks.

    Yields
    ------
    RunMemo
        The memo in force inside the block (its ``hits`` and ``misses`` count the runs).
    """
    memo = memo if memo is not None else RunMemo()
    _ACTIVE.append(memo)
    try:
        yield memo
    finally:
        _ACTIVE.remove(memo)
