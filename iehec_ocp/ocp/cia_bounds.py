"""Bounds of the CIA branch and bound: the path-independent lower bound and the heuristic incumbent.

:func:`suffix_lower_bound` bounds the objective of every sequence from below
over the remaining slots (uniform grids); :func:`greedy` builds a
constraint-respecting sequence whose objective is the initial upper bound
(incumbent) of :func:`iehec_ocp.ocp.cia_search.search`.  Implementation details
of :func:`iehec_ocp.ocp.cia.cia_branch_and_bound`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from iehec_ocp.ocp.cia_rules import Rules, admissible_moves

__all__ = [
    "greedy",
    "suffix_lower_bound",
]


# --------------------------------------------------------------------------- #
# lower bound
# --------------------------------------------------------------------------- #
def suffix_lower_bound(w: NDArray[np.float64], dt: NDArray[np.float64]) -> list[float]:
    """Path-independent lower bound on the deviation over the remaining slots.

    Parameters
    ----------
    w : ndarray, shape (N, M)
        Relaxed mode weights.
    dt : ndarray, shape (N,)
        Slot lengths.

    Returns
    -------
    list of float, length N + 1
        ``lb[i]``: lower bound on ``max_{k >= i, j} |deviation after slot k|``
        for every one-hot sequence; ``lb[N] = 0``.

    Notes
    -----
    For a uniform grid ``dt = h`` the deviation after slot k is
    ``C_j(k) - n_j h`` with ``C_j(k) = h sum_{l <= k} w[l, j]`` and integers
    ``n_j >= 0`` summing to ``k + 1`` (one-hot) -- independent of the path.  The
    smallest achievable infinity norm of ``x - n`` with ``x = C(k) / h`` and
    ``sum n = k + 1`` rounds the ``D = k + 1 - sum floor(x)`` largest fractional
    parts up and the others down.  For a non-uniform grid no bound is used
    (zeros).
    """
    n, m = w.shape
    lb = np.zeros(n + 1)
    h = float(dt.max())
    if float(np.ptp(dt)) > 1e-12 * h:
        return lb.tolist()
    x = np.cumsum(w, axis=0)
    fl = np.floor(x)
    f = x - fl
    d = (np.arange(1, n + 1) - fl.sum(axis=1)).round().astype(int)
    fs = -np.sort(-f, axis=1)  # descending fractional parts
    per_slot = np.empty(n)
    for k in range(n):
        dk = d[k]
        if 0 <= dk <= m:
            up = (1.0 - fs[k, :dk]).max(initial=0.0)
            down = fs[k, dk:].max(initial=0.0)
            per_slot[k] = max(up, down)
        else:  # rows not exactly SOS1: fall back to per-mode distance to the grid
            per_slot[k] = np.minimum(f[k], 1.0 - f[k]).max()
    lb[:n] = np.maximum.accumulate(per_slot[::-1])[::-1] * h
    return lb.tolist()


# --------------------------------------------------------------------------- #
# incumbent heuristic
# --------------------------------------------------------------------------- #
def greedy(
    w: NDArray[np.float64],
    dt: NDArray[np.float64],
    r: Rules,
    tab: NDArray[np.float64],
    *,
    pace: bool = False,
) -> NDArray[np.int_]:
    """Constraint-respecting SUR: largest deficit among moves with a feasible completion.

    Parameters
    ----------
    w : ndarray, shape (N, M)
        Relaxed mode weights.
    dt : ndarray, shape (N,)
        Slot lengths.
    r : Rules
        The constraints (the problem must be feasible).
    tab : ndarray
        :func:`iehec_ocp.ocp.cia_rules.min_switch_table` of `r`.
    pace : bool, default False
        Spread the switch budget over the horizon (see Notes).

    Returns
    -------
    ndarray of int, shape (N,)
        A mode sequence that satisfies `r`; exact deficit ties go to the lowest mode.

    Notes
    -----
    With ``pace=True`` (and a switch limit) a switch in slot i is only taken
    while the switches used stay within ``ceil(max_switches * t_{i+1} / T)``,
    i.e. the budget is spread over the horizon instead of being spent early
    (moves forced by the constraints are always taken).
    """
    n, m = w.shape
    theta = np.zeros(m)
    last, wait, sw = r.initial_mode, r.initial_wait, 0
    modes = np.empty(n, dtype=np.int_)
    frac = np.cumsum(dt) / float(np.sum(dt))
    for i in range(n):
        theta += w[i] * dt[i]
        feasible = []
        for b, nw, nsw in admissible_moves(r, i, last, wait, sw):
            need = tab[i + 1, b, nw]
            if not math.isfinite(need):
                continue
            if r.max_switches is not None and need + nsw > r.max_switches:
                continue
            feasible.append((b, nw, nsw))
        assert feasible, "root feasibility implies a feasible move"
        if pace and r.max_switches is not None:
            budget = math.ceil(r.max_switches * float(frac[i]) - 1e-12)
            paced = [mv for mv in feasible if mv[2] == sw or mv[2] <= budget]
            feasible = paced or feasible
        last, wait, sw = max(feasible, key=lambda mv: (theta[mv[0]], -mv[0]))
        modes[i] = last
        theta[last] -= dt[i]
    return modes
