"""Worst-case search of a function over a box: a space-filling sample, then local maximisation.

The search finds the largest value of ``f(case, z)`` where ``case`` is one of finitely many discrete
cases (cylinder and direction, an uncertainty corner) and ``z`` a point of the case's box
``lo <= z <= hi`` (speed, stroke, load, ...).  It is plant independent: the robust tuning
(:mod:`iehec_ocp.tuning.robust`) uses it with ``f`` the maximum sensitivity of the loop at an
operating point, the tests with a synthetic family of plants whose worst point is known.

Algorithm:

1. evaluate the given start points (e.g. the tuning grid) and a Latin-hypercube sample of
   ``n_sample`` points in every case's box (seeded: reproducible);
2. from the ``n_starts`` largest values found (distinct points; optionally also the largest of
   every case), maximise ``f`` locally by the Nelder-Mead simplex in the box scaled to the unit
   cube (bounded, at most ``max_local`` evaluations each);
3. return the largest value with its case and point, every local maximum found, the number of
   evaluations and the points where ``f`` failed (raised one of the ``failures`` exceptions:
   recorded and skipped, never a maximum).

Evaluations are cached per ``(case, z)`` (``z`` rounded to 1e-9 of the box), so points the
local searches revisit cost nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

__all__ = ["Evaluation", "WorstCase", "search_worst"]

_BIG = 1e6  # stands for an unstable loop (inf) in the simplex, whose convergence test subtracts values


@dataclass(frozen=True)
class Evaluation:
    """One evaluated point: ``value = f(case, z)`` (``nan`` and a ``note`` when ``f`` failed).

    Attributes
    ----------
    case : Hashable
        The discrete case.
    z : tuple of float
        The point in the case's box (clipped into it).
    value : float
        ``f(case, z)`` (``inf`` allowed; ``nan`` if ``f`` raised one of the ``failures``).
    note : str
        The first line of the failure's message (at most 200 characters), empty otherwise.
    """

    case: Hashable
    z: tuple[float, ...]
    value: float
    note: str = ""

    @property
    def failed(self) -> bool:
        """Whether ``f`` raised at this point."""
        return math.isnan(self.value)


@dataclass
class WorstCase:
    """Result of :func:`search_worst`.

    Attributes
    ----------
    value : float
        Largest value found (``-inf`` if every evaluation failed).
    case : Hashable
        Its case.
    z : numpy.ndarray
        Its point.
    maxima : list of Evaluation
        The end point of every local search, largest first.
    evaluations : list of Evaluation
        Every distinct evaluation, in order.
    """

    value: float
    case: Hashable
    z: np.ndarray
    maxima: list[Evaluation] = field(default_factory=list)
    evaluations: list[Evaluation] = field(default_factory=list)

    @property
    def n_evaluations(self) -> int:
        """Number of distinct points evaluated."""
        return len(self.evaluations)

    @property
    def failures(self) -> list[Evaluation]:
        """Points where ``f`` failed."""
        return [e for e in self.evaluations if e.failed]

    def top(self, n: int) -> list[Evaluation]:
        """The ``n`` largest successful evaluations.

        Parameters
        ----------
        n : int
            How many.

        Returns
        -------
        list of Evaluation
            At most ``n`` evaluations that did not fail, largest value first.
        """
        ok = [e for e in self.evaluations if not e.failed]
        return sorted(ok, key=lambda e: -e.value)[:n]


class _Cached:
    """``f`` with failures caught and values cached per (case, rounded z)."""

    def __init__(self, f: Callable[[Hashable, np.ndarray], float], bounds, failures: tuple[type[BaseException], ...]):
        self.f, self.bounds, self.failures = f, bounds, failures
        self.seen: dict[tuple, Evaluation] = {}

    def __call__(self, case: Hashable, z: np.ndarray) -> float:
        lo, hi = self.bounds(case)
        z = np.clip(np.asarray(z, float), lo, hi)
        key = (case, *np.round((z - lo) / np.where(hi > lo, hi - lo, 1.0), 9))
        hit = self.seen.get(key)
        if hit is None:
            try:
                hit = Evaluation(case, tuple(float(v) for v in z), float(self.f(case, z)))
            except self.failures as exc:
                hit = Evaluation(case, tuple(float(v) for v in z), math.nan, str(exc).splitlines()[0][:200])
            self.seen[key] = hit
        return hit.value


def _local(fc: _Cached, case: Hashable, z0: np.ndarray, max_local: int, step: float) -> Evaluation:
    """Nelder-Mead maximisation of ``f(case, .)`` from ``z0`` in the unit-scaled box."""
    lo, hi = fc.bounds(case)
    span = np.where(hi > lo, hi - lo, 0.0)
    free = span > 0
    u0 = (z0 - lo)[free] / span[free]
    if not free.any():
        v = fc(case, z0)
        return Evaluation(case, tuple(float(x) for x in z0), v)

    def z_of(u: np.ndarray) -> np.ndarray:
        z = np.array(lo, float)
        z[free] += np.clip(u, 0.0, 1.0) * span[free]
        z[~free] = lo[~free]
        return z

    def neg(u: np.ndarray) -> float:  # finite stand-ins for failed (nan) and unstable (inf) points
        v = fc(case, z_of(u))
        return _BIG if math.isnan(v) else -min(v, _BIG)

    d = int(free.sum())
    simplex = [u0] + [np.clip(u0 + step * np.where(u0[k] + step <= 1.0, 1.0, -1.0) * np.eye(d)[k], 0, 1)
                      for k in range(d)]
    res = minimize(neg, u0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * d,
                   options={"maxfev": max_local, "xatol": 1e-3, "fatol": 1e-5, "initial_simplex": np.array(simplex)})
    z = z_of(res.x)
    return Evaluation(case, tuple(float(x) for x in z), fc(case, z))


def search_worst(f: Callable[[Hashable, np.ndarray], float], cases: Sequence[Hashable],
                 bounds: Callable[[Hashable], tuple[np.ndarray, np.ndarray]], *,
                 starts: Iterable[tuple[Hashable, Sequence[float]]] = (), n_sample: int = 32, n_starts: int = 4,
                 per_case: bool = False, max_local: int = 60, step: float = 0.15, seed: int = 0,
                 failures: tuple[type[BaseException], ...] = (ValueError,),
                 cache: dict | None = None) -> WorstCase:
    """Largest value of ``f(case, z)`` over the cases and their boxes (module docstring).

    Parameters
    ----------
    f : callable
        ``f(case, z) -> float``; ``inf`` is a valid (the worst) value.
    cases : sequence
        The discrete cases.
    bounds : callable
        ``bounds(case) -> (lo, hi)`` arrays of the case's box.
    starts : iterable of (case, z), optional
        Points evaluated first (e.g. the grid a design was tuned on).
    n_sample : int
        Latin-hypercube points per case.
    n_starts : int
        Local searches from the largest values found.
    per_case : bool
        Also start a local search from the largest value of every case.
    max_local : int
        Evaluations per local search.
    step : float
        Initial simplex size, as a fraction of the box.
    seed : int
        Seed of the sample.
    failures : tuple of exception types
        Exceptions of ``f`` recorded as failed points.
    cache : dict, optional
        Shared evaluation cache (keeps evaluations across calls with the same ``f``).

    Returns
    -------
    WorstCase
        The largest value with its case and point, the local maxima and every distinct evaluation
        of the given cases (failed ones included).
    """
    fc = _Cached(f, bounds, failures)
    if cache is not None:
        fc.seen = cache
    for case, z in starts:
        fc(case, np.asarray(z, float))
    rng = np.random.default_rng(seed)
    for case in cases:
        lo, hi = bounds(case)
        if n_sample > 0:
            u = qmc.LatinHypercube(d=lo.size, seed=rng).random(n_sample)
            for z in qmc.scale(u, lo, hi) if np.all(hi > lo) else lo + u * (hi - lo):
                fc(case, z)
    evaluated = [e for e in fc.seen.values() if e.case in set(cases) and not e.failed]
    ranked = sorted(evaluated, key=lambda e: -e.value)
    chosen, keys = [], set()
    for e in ranked[:n_starts] + ([max((x for x in ranked if x.case == c), key=lambda x: x.value, default=None)
                                   for c in cases] if per_case else []):
        if e is not None and (e.case, e.z) not in keys and math.isfinite(e.value):
            keys.add((e.case, e.z))
            chosen.append(e)
    maxima = [_local(fc, e.case, np.array(e.z), max_local, step) for e in chosen]
    maxima.sort(key=lambda e: -e.value if not e.failed else math.inf)
    all_evals = [e for e in fc.seen.values() if e.case in set(cases)]
    ok = [e for e in all_evals if not e.failed]
    best = max(ok, key=lambda e: e.value) if ok else None
    if best is None:
        return WorstCase(-math.inf, None, np.zeros(0), maxima, all_evals)
    return WorstCase(best.value, best.case, np.array(best.z), maxima, all_evals)
