"""Combinatorial integral approximation (CIA): rounding relaxed mode weights.

Second step of the partial-outer-convexification decomposition of a
mixed-integer optimal control problem (Sager et al.): a relaxed OCP returns,
for every time slot ``i = 0..N-1`` of length ``dt[i]``, convex weights
``w[i, j]`` of the modes ``j = 0..M-1`` (SOS1: ``sum_j w[i, j] = 1``).  This
module finds a one-hot sequence ``b[i, j]`` (exactly one active mode per slot)
that minimises the CIA objective

.. math::

    \\max_{k, j} \\Big| \\sum_{i \\le k} (w_{ij} - b_{ij})\\, \\Delta t_i \\Big|,

the infinity norm of the accumulated integral deviation, optionally subject to
combinatorial constraints (minimum dwell time, a maximum number of switches,
forbidden transitions, and a per-slot mask of admissible modes).

Pure NumPy; no MILP solver is needed.

Constraint conventions
----------------------
*Runs.*  A run is a maximal block of consecutive slots with the same mode.  If
``initial_mode`` is given, the mode that was active before slot 0 forms the
*initial run*: it has lasted ``initial_dwell`` seconds at ``t0`` and continues
into the horizon for as long as slot 0, 1, ... keep that mode.  Choosing a mode
other than ``initial_mode`` in slot 0 counts as a switch.

*Minimum dwell.*  Every run that is left before the end of the horizon must
have lasted at least ``min_dwell`` seconds (the initial run's duration includes
``initial_dwell``).  The **last run is exempt**: it is cut by the horizon end and
is continued by the next (receding-horizon) problem, which sees it through
``initial_mode``/``initial_dwell``.  With ``first_run_dwell=False`` the first
run (the initial run if ``initial_mode`` is given, else the run starting at
slot 0) is exempt as well, e.g. when its history is unknown.  Durations are
compared with an absolute tolerance of ``1e-9 * max(dt)`` so that, e.g., three
slots of 0.02 s satisfy a 0.06 s dwell despite rounding.

*Switches.*  ``max_switches`` bounds the number of mode changes ``b[i] !=
b[i-1]``, plus one if ``initial_mode`` is given and ``b[0] != initial_mode``.

*Forbidden transitions.*  ``forbidden[a, c] = True`` forbids a direct change
from mode ``a`` to mode ``c`` (also from ``initial_mode`` into slot 0).  The
diagonal is ignored (staying in a mode is not a transition).

*Admissible modes.*  ``allowed[i, j] = False`` excludes mode ``j`` in slot ``i``.

Module layout
-------------
This module holds the public API (:class:`CiaResult`, :func:`cia_objective`,
:func:`sum_up_rounding`, :func:`cia_branch_and_bound`); the input validation
is in :mod:`iehec_ocp.ocp.cia_inputs`.  The branch-and-bound internals live in
:mod:`iehec_ocp.ocp.cia_rules` (constraint model and feasibility look-ahead),
:mod:`iehec_ocp.ocp.cia_bounds` (lower bound and incumbent heuristic) and
:mod:`iehec_ocp.ocp.cia_search` (tree search).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iehec_ocp.ocp.cia_bounds import greedy
from iehec_ocp.ocp.cia_inputs import BnbProblem, as_dt, as_weights, validate_bnb_problem
from iehec_ocp.ocp.cia_rules import (
    Rules,
    build_rules,
    count_switches,
    first_violation,
    min_switch_table,
    raise_infeasible,
    root_min_switches,
)
from iehec_ocp.ocp.cia_search import OBJ_RTOL, search

__all__ = [
    "CiaResult",
    "cia_branch_and_bound",
    "cia_objective",
    "sum_up_rounding",
]

# --------------------------------------------------------------------------- #
# result type
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class CiaResult:
    """Result of :func:`cia_branch_and_bound`.

    Attributes
    ----------
    modes : ndarray of int, shape (N,)
        Active mode index per slot (read-only).
    onehot : ndarray of float, shape (N, M)
        One-hot encoding of `modes` (read-only).
    objective : float
        CIA objective (infinity norm of the accumulated deviation) of `modes`.
    n_switches : int
        Number of mode changes, including a change from ``initial_mode``.
    optimal : bool
        True if the search finished and `modes` is proven optimal (to within
        ``1e-11 * max(dt)``) among all sequences satisfying the constraints.
    nodes : int
        Number of search-tree nodes expanded.
    method : str
        Where `modes` comes from: ``"branch-and-bound"`` (found by the tree
        search), or the initial incumbent that the search could not improve,
        ``"sum-up-rounding"`` or ``"greedy"`` (dwell/switch-respecting
        sum-up rounding).

    Notes
    -----
    ``eq=False``: results hold arrays, so equality is left to the caller.
    """

    modes: NDArray[np.int_]
    onehot: NDArray[np.float64]
    objective: float
    n_switches: int
    optimal: bool
    nodes: int
    method: str


# --------------------------------------------------------------------------- #
# objective and sum-up rounding
# --------------------------------------------------------------------------- #
def cia_objective(weights: ArrayLike, onehot: ArrayLike, dt: ArrayLike) -> float:
    """CIA objective: infinity norm of the accumulated integral deviation.

    Parameters
    ----------
    weights : array_like, shape (N, M)
        Relaxed SOS1 mode weights (validated like in :func:`sum_up_rounding`).
    onehot : array_like, shape (N, M)
        Candidate (usually binary one-hot) controls.
    dt : float or array_like, shape (N,)
        Slot lengths, strictly positive.

    Returns
    -------
    float
        ``max_{k, j} | sum_{i <= k} (weights[i, j] - onehot[i, j]) * dt[i] |``.

    Raises
    ------
    ValueError
        On invalid weights or dt, or if `onehot` does not have the shape of
        `weights` or is not finite.
    """
    w = as_weights(weights)
    d = as_dt(dt, w.shape[0])
    try:
        b = np.asarray(onehot, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"onehot must be a numeric array of shape {w.shape}: {exc}") from exc
    if b.shape != w.shape:
        raise ValueError(f"onehot must have the shape of weights {w.shape}, got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError("onehot must be finite")
    dev = np.cumsum((w - b) * d[:, None], axis=0)
    return float(np.max(np.abs(dev)))


def sum_up_rounding(weights: ArrayLike, dt: ArrayLike) -> NDArray[np.int_]:
    """SOS1 sum-up rounding (SUR).

    In every slot the mode with the largest accumulated deficit
    ``sum_{l <= i} w[l, j] dt[l] - sum_{l < i} b[l, j] dt[l]`` is chosen; exact
    ties go to the lowest mode index.

    Parameters
    ----------
    weights : array_like, shape (N, M)
        Relaxed mode weights in [0, 1] whose rows sum to 1.
    dt : float or array_like, shape (N,)
        Slot lengths, strictly positive.

    Returns
    -------
    ndarray of int, shape (N,)
        Active mode index per slot.

    Raises
    ------
    ValueError
        If the weights or dt are invalid (shape, range, SOS1 row sums, sign).

    Notes
    -----
    SUR ignores combinatorial constraints.  Its CIA objective is bounded by
    ``(M - 1) * max(dt)`` (Sager, Bock & Diehl, Math. Program. 133, 2012),
    sharpened to ``(1/2 + 1/3 + ... + 1/M) * max(dt)`` by Kirches, Lenders &
    Manns (Math. Program. 2020).
    """
    w = as_weights(weights)
    d = as_dt(dt, w.shape[0])
    n, m = w.shape
    modes = np.empty(n, dtype=np.int_)
    acc = np.zeros(m)
    for i in range(n):
        acc += w[i] * d[i]
        j = int(np.argmax(acc))  # argmax returns the first maximum: lowest index
        modes[i] = j
        acc[j] -= d[i]
    return modes


# --------------------------------------------------------------------------- #
# branch and bound
# --------------------------------------------------------------------------- #
def _onehot(modes: NDArray[np.int_], m: int) -> NDArray[np.float64]:
    b = np.zeros((modes.size, m))
    b[np.arange(modes.size), modes] = 1.0
    return b


def _compile_rules(p: BnbProblem) -> tuple[Rules, NDArray[np.float64]]:
    """Constraint model and feasibility look-ahead; raises the ValueError of an infeasible problem."""
    m = p.w.shape[1]
    kw = p.rule_options()
    rules = build_rules(p.d, m, **kw)
    tab = min_switch_table(rules)
    need = root_min_switches(rules, tab)
    if not math.isfinite(need) or (p.max_switches is not None and need > p.max_switches):
        raise_infeasible(
            rules,
            need,
            {
                "no_dwell": build_rules(p.d, m, use_dwell=False, **kw),
                "no_forbidden": build_rules(p.d, m, use_forbidden=False, **kw),
            },
        )
    return rules, tab


def _initial_incumbent(p: BnbProblem, rules: Rules, tab: NDArray[np.float64]) -> tuple[NDArray[np.int_], float, str]:
    """``(modes, objective, method)``: sum-up rounding if admissible, else the better greedy variant."""
    w, d = p.w, p.d
    m = w.shape[1]
    sur = sum_up_rounding(w, d)
    if first_violation(sur, rules) is None:
        return sur, cia_objective(w, _onehot(sur, m), d), "sum-up-rounding"
    inc, inc_obj = sur, math.inf
    for pace in (False, True) if p.max_switches is not None else (False,):
        cand = greedy(w, d, rules, tab, pace=pace)
        obj = cia_objective(w, _onehot(cand, m), d)
        if obj < inc_obj:
            inc, inc_obj = cand, obj
    return inc, inc_obj, "greedy"


def _result(p: BnbProblem, modes: NDArray[np.int_], finished: bool, nodes: int, method: str) -> CiaResult:
    """The read-only result of a search that returned `modes`."""
    onehot = _onehot(modes, p.w.shape[1])
    objective = cia_objective(p.w, onehot, p.d)
    tol = OBJ_RTOL * float(p.d.max())
    optimal = finished and (p.upper_bound is None or objective <= p.upper_bound + tol)
    modes.setflags(write=False)
    onehot.setflags(write=False)
    return CiaResult(
        modes=modes,
        onehot=onehot,
        objective=objective,
        n_switches=count_switches(modes, p.initial_mode),
        optimal=bool(optimal),
        nodes=nodes,
        method=method,
    )


def cia_branch_and_bound(
    weights: ArrayLike, dt: ArrayLike, *, min_dwell: float | None = None, max_switches: int | None = None,
    initial_mode: int | None = None, initial_dwell: float = math.inf, time_limit: float = 10.0,
    upper_bound: float | None = None, first_run_dwell: bool = True, forbidden: ArrayLike | None = None,
    allowed: ArrayLike | None = None,
) -> CiaResult:
    """Solve the CIA problem exactly by depth-first branch and bound.

    Slots are branched in time order and children visited best-first by
    accumulated deficit (the sum-up-rounding rule), so the first dive is
    (constraint-respecting) sum-up rounding.  Nodes are pruned by a lower
    bound, by an exact feasibility look-ahead and by a transposition table of
    the states met before (see :mod:`iehec_ocp.ocp.cia_search`).  The initial
    incumbent is sum-up rounding when it satisfies the constraints, otherwise
    the greedy dwell-respecting variant.

    Parameters
    ----------
    weights : array_like, shape (N, M)
        Relaxed mode weights in [0, 1] (tolerance 1e-9) whose rows sum to 1
        (tolerance 1e-6).
    dt : float or array_like, shape (N,)
        Slot lengths in seconds, strictly positive.
    min_dwell : float, optional
        Minimum duration (s) of every run except the last one (and except the
        first one if `first_run_dwell` is False).  None or 0: no constraint.
    max_switches : int, optional
        Maximum number of mode changes, including a change from
        `initial_mode` in slot 0.
    initial_mode : int, optional
        Mode active before slot 0.
    initial_dwell : float, default inf
        Time (s) `initial_mode` has been active at the start of the horizon.
    time_limit : float, default 10.0
        Wall-clock limit (s) of the tree search (the set-up and the incumbent
        heuristics are not counted); on expiry the incumbent is returned with
        ``optimal=False``.
    upper_bound : float, optional
        Known upper bound on the optimal objective (e.g. from a previous
        solve); the search only looks for sequences with an objective at most
        this value.  If none exists, the heuristic incumbent is returned with
        ``optimal=False``.
    first_run_dwell : bool, default True
        Whether the first run (the initial run if `initial_mode` is given)
        must satisfy `min_dwell` before it may be left.
    forbidden : array_like of bool, shape (M, M), optional
        ``forbidden[a, c]``: direct change from mode a to mode c is not allowed.
        The diagonal is ignored.
    allowed : array_like of bool, shape (N, M), optional
        ``allowed[i, j]``: mode j may be active in slot i (default: all).

    Returns
    -------
    CiaResult
        Best sequence found, its objective, switch count and search statistics.

    Raises
    ------
    ValueError
        On invalid inputs (the message says which argument and why), or if no
        sequence satisfies the constraints (the message names the constraint:
        ``max_switches``, ``min_dwell``, forbidden transitions or the allowed
        mask).

    Notes
    -----
    Exactness: when ``optimal`` is True no admissible sequence has an
    objective smaller than ``objective - 1e-11 * max(dt)``.  Accumulated
    deviation vectors are identified (as table keys) to ``1e-9 * max(dt)``;
    on a uniform grid distinct vectors differ by multiples of dt, so there the
    identification is exact.  On a non-uniform grid neither the
    path-independent bound nor many table hits are available, and long
    horizons may need the time limit.

    On a uniform grid the lower bound of a node adds a path-independent bound
    on the remaining slots (:func:`iehec_ocp.ocp.cia_bounds.suffix_lower_bound`)
    to its running maximum deviation; when the incumbent reaches the root value
    of that bound, the search stops immediately.

    Examples
    --------
    >>> import numpy as np
    >>> w = np.array([[0.5, 0.5], [0.5, 0.5], [0.5, 0.5], [0.5, 0.5]])
    >>> res = cia_branch_and_bound(w, 0.1)
    >>> res.objective, res.optimal
    (0.05, True)
    """
    p = validate_bnb_problem(
        weights, dt, min_dwell=min_dwell, max_switches=max_switches, initial_mode=initial_mode,
        initial_dwell=initial_dwell, time_limit=time_limit, upper_bound=upper_bound,
        first_run_dwell=first_run_dwell, forbidden=forbidden, allowed=allowed,
    )
    rules, tab = _compile_rules(p)
    inc, inc_obj, method = _initial_incumbent(p, rules, tab)
    modes, _obj, finished, nodes, improved = search(p.w, p.d, rules, tab, inc, inc_obj, p.upper_bound, p.time_limit)
    assert first_violation(modes, rules) is None
    return _result(p, modes, finished, nodes, "branch-and-bound" if improved else method)
