"""Folds of the steady-state branches along one coordinate: where a stable steady state ceases to exist.

Near the quadrant change of thesis Fig. 3.2 the PO check valves give the steady motion of a
pump-controlled asymmetric cylinder two stable branches and an unstable middle one (the "critical
load region"): along the load, a stable branch ends in a fold, where a real pole of the linearised
plant runs into the origin and the loop's bandwidth collapses with it; beyond it there is either no
stable steady state or the other branch.  A worst-case search from samples meets these folds only by
chance, in thin slivers; this module finds them systematically.  It is plant independent (the tests
plant a fold in a synthetic family): ``branch(case, z)`` is the *signature* of the stable steady
state at ``z`` (its static gain; ``None`` where there is no stable one), and two points lie on the
same branch when both are stable and their static gains differ by less than a factor ``jump``
(across a fold of this circuit they differ by a factor 3-7: the pump flow reaches the piston on
another path).

* :func:`folds_on_line` scans a coordinate (the load) at ``n_scan`` values and bisects every
  interval where the branch changes to the fold, from each stable side;
* :func:`nearest_folds` follows the branch through one point outwards to the given limits and
  returns where it ends on each side (the critical-load-band test of
  :meth:`~iehec_ocp.tuning.envelope_problem.EnvelopeProblem.fold_near`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Fold", "Branch", "same_branch", "folds_on_line", "nearest_folds"]

#: ``branch(case, z) -> static gain`` of the stable steady state at ``z`` (``None``: none there).
Branch = Callable[[Hashable, np.ndarray], "float | None"]


@dataclass(frozen=True)
class Fold:
    """The end of a stable branch along one coordinate.

    Attributes
    ----------
    case : Hashable
        The discrete case of the line.
    z : tuple of float
        The last point found on the stable branch (its coordinate within ``tol`` of the fold).
    value : float
        The coordinate of the fold (the middle of the final bracket).
    side : int
        ``+1``: the branch lies at larger values of the coordinate than the fold, ``-1``: smaller.
    """

    case: Hashable
    z: tuple[float, ...]
    value: float
    side: int


def same_branch(a: float | None, b: float | None, jump: float) -> bool:
    """Whether two signatures belong to one stable branch.

    Parameters
    ----------
    a, b : float or None
        Static gains of the steady states (``None``: no stable steady state).
    jump : float
        Largest ratio of the static gains on one branch (> 1).

    Returns
    -------
    bool
        Both stable, finite, of one sign, and within a factor ``jump``.
    """
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or a * b <= 0.0:
        return False
    r = abs(a / b)
    return max(r, 1.0 / r) <= jump


def _at(z: Sequence[float], axis: int, value: float) -> np.ndarray:
    out = np.array(z, float)
    out[axis] = value
    return out


def _bisect(branch: Branch, case: Hashable, z: Sequence[float], axis: int, inside: float, outside: float,
            sig: float, tol: float, jump: float, decided: Callable[[float, float], bool] | None = None
            ) -> tuple[float, float, float] | None:
    """Bisect between ``inside`` (on the branch, signature ``sig``) and ``outside`` (off it).

    Returns the final bracket ``(inside, outside)`` and the last inside signature, or ``None`` when
    the bracket closes on a smooth change (both ends on one branch: a slow drift, no fold).  With
    ``decided(a, b)`` true the bisection stops early (the caller only needs the bracket).
    """
    a, b, s_a = inside, outside, sig
    while abs(b - a) > tol and not (decided is not None and decided(a, b)):
        c = 0.5 * (a + b)
        s_c = branch(case, _at(z, axis, c))
        if same_branch(s_c, s_a, jump):
            a, s_a = c, s_c
        else:
            b = c
    if abs(b - a) <= tol and same_branch(branch(case, _at(z, axis, b)), s_a, jump):
        return None
    return a, b, s_a


def folds_on_line(branch: Branch, case: Hashable, z: Sequence[float], axis: int, lo: float, hi: float, *,
                  n_scan: int = 9, tol: float = 0.05, jump: float = 1.5) -> list[Fold]:
    """Every fold found along coordinate ``axis`` of ``z`` between ``lo`` and ``hi``.

    Parameters
    ----------
    branch : callable
        ``branch(case, z) -> float | None``, the signature of the stable steady state.
    case : Hashable
        The case of the line.
    z : sequence of float
        A point of the line (its ``axis`` coordinate is replaced).
    axis : int
        The coordinate scanned (the load).
    lo, hi : float
        Its range.
    n_scan : int
        Equidistant values scanned, the ends included (>= 2).
    tol : float
        Width of the final bracket of each fold (in the coordinate's unit).
    jump : float
        Largest ratio of the static gains on one branch.

    Returns
    -------
    list of Fold
        One per end of a stable branch found, in the order of the coordinate; an interval where
        the branch changes is bisected from each of its stable ends.
    """
    values = np.linspace(lo, hi, max(2, int(n_scan)))
    sigs = [branch(case, _at(z, axis, v)) for v in values]
    out = []
    for k in range(values.size - 1):
        if same_branch(sigs[k], sigs[k + 1], jump):
            continue
        for i, j, side in ((k, k + 1, -1), (k + 1, k, +1)):
            if sigs[i] is None:
                continue
            hit = _bisect(branch, case, z, axis, float(values[i]), float(values[j]), sigs[i], tol, jump)
            if hit is not None:
                a, b, _ = hit
                out.append(Fold(case, tuple(float(v) for v in _at(z, axis, a)), 0.5 * (a + b), side))
    return out


def nearest_folds(branch: Branch, case: Hashable, z: Sequence[float], axis: int, lo: float, hi: float, *,
                  n: int = 3, tol: float = 0.05, jump: float = 1.5,
                  decided: Callable[[float, float], bool] | None = None) -> list[float]:
    """Where the stable branch through ``z`` ends below and above it, within ``[lo, hi]``.

    The branch is followed outwards in ``n`` equal steps to each limit; the first step off it is
    bisected to the fold.

    Parameters
    ----------
    branch : callable
        ``branch(case, z) -> float | None``, the signature of the stable steady state.
    case : Hashable
        The case.
    z : sequence of float
        The point (on a stable branch).
    axis : int
        The coordinate followed (the load).
    lo, hi : float
        Limits of the search below and above ``z[axis]``.
    n : int
        Steps to each limit.
    tol : float
        Width of the final bracket of a fold.
    jump : float
        Largest ratio of the static gains on one branch.
    decided : callable, optional
        ``decided(a, b)``: stop a bisection once its bracket ``(a, b)`` answers the caller's question
        (e.g. lies wholly within a band); the fold value returned is then the bracket's middle.

    Returns
    -------
    list of float
        The fold values found (at most one per side; empty when the branch spans both limits, or
        when ``z`` has no stable steady state).
    """
    m = float(z[axis])
    sig = branch(case, np.asarray(z, float))
    if sig is None:
        return []
    out = []
    for end in (lo, hi):
        prev, s_prev = m, sig
        for k in range(1, max(1, int(n)) + 1):
            v = m + (end - m) * k / max(1, int(n))
            if v == prev:
                break
            s = branch(case, _at(z, axis, v))
            if not same_branch(s, s_prev, jump):
                hit = _bisect(branch, case, z, axis, prev, v, s_prev, tol, jump, decided)
                if hit is not None:
                    out.append(0.5 * (hit[0] + hit[1]))
                    break
            prev, s_prev = v, s
    return out
