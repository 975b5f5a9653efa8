"""Constraint model of the CIA branch and bound: rules, feasibility look-ahead and checks.

The combinatorial constraints of :func:`iehec_ocp.ocp.cia.cia_branch_and_bound`
(minimum dwell, switch budget, forbidden transitions, allowed-mode mask; see
the conventions in :mod:`iehec_ocp.ocp.cia`) are compiled to a finite state
machine (:class:`Rules`).  A backward dynamic programme
(:func:`min_switch_table`) gives the exact feasibility look-ahead: the fewest
switches needed to complete the horizon from every state.  Input validation
happens in :mod:`iehec_ocp.ocp.cia`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Rules",
    "admissible_moves",
    "build_rules",
    "count_switches",
    "first_violation",
    "min_switch_table",
    "raise_infeasible",
    "root_min_switches",
]

_DWELL_RTOL = 1e-9  # dwell comparisons: absolute tolerance _DWELL_RTOL * max(dt)


# --------------------------------------------------------------------------- #
# constraint model
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class Rules:
    """Combinatorial constraints compiled to a finite state machine.

    State before deciding slot ``i``: ``(last, wait, sw)`` -- the mode of slot
    ``i - 1`` (or of the initial run; ``-1`` at slot 0 without an initial mode),
    the number of further slots the current run must still be kept before it
    may be left (``wait == 0``: switching in slot ``i`` is allowed), and the
    number of switches used so far.

    Attributes
    ----------
    n : int
        Number of slots ``N``.
    m : int
        Number of modes ``M``.
    allowed : numpy.ndarray of bool
        Shape (N, M): modes allowed per slot.
    forbidden : numpy.ndarray of bool
        Shape (M, M), zero diagonal: forbidden direct mode changes.
    start_wait : numpy.ndarray of int
        Shape (N,): the wait at slot ``s + 1`` of a run started at slot ``s``.
    first_wait : int
        The wait at slot 1 of the run starting at slot 0 (no initial mode).
    initial_mode : int
        Mode before slot 0, -1 if none.
    initial_wait : int
        The wait at slot 0 of the initial run.
    max_switches : int or None
        Switch budget (None: no limit).
    dwell_active : bool
        Whether a dwell constraint is in force.
    dwell_desc : str
        The dwell constraint in words, for messages.
    """

    n: int
    m: int
    allowed: NDArray[np.bool_]  # (N, M)
    forbidden: NDArray[np.bool_]  # (M, M), zero diagonal
    start_wait: NDArray[np.int_]  # (N,): wait at slot s+1 for a run started at slot s
    first_wait: int  # wait at slot 1 for the run starting at slot 0 (no initial mode)
    initial_mode: int  # -1 if none
    initial_wait: int  # wait at slot 0 for the initial run
    max_switches: int | None
    dwell_active: bool
    dwell_desc: str

    @property
    def wmax(self) -> int:
        """Largest remaining-dwell value of any state (size of the wait axis minus one)."""
        return int(max(int(self.start_wait.max(initial=0)), self.first_wait, self.initial_wait))


def build_rules(
    dt: NDArray[np.float64],
    m: int,
    *,
    min_dwell: float | None,
    first_run_dwell: bool,
    initial_mode: int | None,
    initial_dwell: float,
    max_switches: int | None,
    forbidden: NDArray[np.bool_] | None,
    allowed: NDArray[np.bool_] | None,
    use_dwell: bool = True,
    use_forbidden: bool = True,
) -> Rules:
    """Compile the (validated) constraints to :class:`Rules`.

    Parameters
    ----------
    dt : ndarray, shape (N,)
        Slot lengths (s).
    m : int
        Number of modes.
    min_dwell : float or None
        As in :func:`~iehec_ocp.ocp.cia.cia_branch_and_bound`: minimum run duration [s] (None or 0: none).
    first_run_dwell : bool
        As there: whether the first run must satisfy ``min_dwell``.
    initial_mode : int or None
        As there: mode active before slot 0 (None: none).
    initial_dwell : float
        As there: time [s] ``initial_mode`` has been active at the start.
    max_switches : int or None
        As there: maximum number of mode changes (None: no limit).
    forbidden : numpy.ndarray of bool or None
        Boolean (M, M): forbidden direct mode changes (None: none).
    allowed : numpy.ndarray of bool or None
        Boolean (N, M): modes allowed per slot (None: all).
    use_dwell, use_forbidden : bool, default True
        False drops the dwell constraint or the forbidden transitions (used to
        find out which constraint makes a problem infeasible).

    Returns
    -------
    Rules
        The constraints as a finite state machine.
    """
    n = dt.shape[0]
    cum = np.concatenate(([0.0], np.cumsum(dt)))
    s = np.arange(n)
    dwell_active = use_dwell and min_dwell is not None and min_dwell > 0.0
    if not dwell_active:
        start_wait = np.zeros(n, dtype=np.int_)
        first_wait = 0
        initial_wait = 0
    else:
        assert min_dwell is not None
        thr = min_dwell - _DWELL_RTOL * float(dt.max())
        # ready[s]: first slot in which a run started in slot s may be left
        ready = np.searchsorted(cum, cum[:-1] + thr, side="left")
        ready = np.minimum(np.maximum(ready, s + 1), n)
        start_wait = (ready - (s + 1)).astype(np.int_)
        first_wait = int(start_wait[0]) if first_run_dwell else 0
        if initial_mode is not None and first_run_dwell and initial_dwell < thr:
            initial_wait = int(min(np.searchsorted(cum, thr - initial_dwell, side="left"), n))
        else:
            initial_wait = 0
    forb = np.zeros((m, m), dtype=bool)
    if use_forbidden and forbidden is not None:
        forb[:] = forbidden
        np.fill_diagonal(forb, False)
    allw = np.ones((n, m), dtype=bool) if allowed is None else allowed
    if min_dwell is None:
        desc = "no min_dwell"
    else:
        desc = f"min_dwell={min_dwell:g} s"
    return Rules(
        n=n,
        m=m,
        allowed=allw,
        forbidden=forb,
        start_wait=start_wait,
        first_wait=first_wait,
        initial_mode=-1 if initial_mode is None else initial_mode,
        initial_wait=initial_wait,
        max_switches=max_switches,
        dwell_active=dwell_active,
        dwell_desc=desc,
    )


def min_switch_table(r: Rules) -> NDArray[np.float64]:
    """Fewest switches to complete the horizon from every state (backward dynamic programme).

    Parameters
    ----------
    r : Rules
        The constraints.

    Returns
    -------
    ndarray, shape (N + 1, M, wmax + 1)
        ``tab[i, a, w]``: fewest switches to complete slots i..N-1 from state
        (last mode a, remaining dwell w); ``inf`` where no completion exists.
        It is the exact feasibility look-ahead of the search.
    """
    n, m, wm = r.n, r.m, r.wmax
    tab = np.full((n + 1, m, wm + 1), np.inf)
    tab[n] = 0.0
    stay_idx = np.maximum(np.arange(wm + 1) - 1, 0)
    for i in range(n - 1, -1, -1):
        nxt = tab[i + 1]
        cw = int(r.start_wait[i])
        for a in range(m):
            row = nxt[a, stay_idx] if r.allowed[i, a] else np.full(wm + 1, np.inf)
            best = np.inf
            for b in range(m):
                if b != a and r.allowed[i, b] and not r.forbidden[a, b]:
                    best = min(best, 1.0 + nxt[b, cw])
            row[0] = min(row[0], best)
            tab[i, a] = row
    return tab


def root_min_switches(r: Rules, tab: NDArray[np.float64]) -> float:
    """Fewest switches any admissible sequence needs (``inf``: the problem is infeasible).

    Parameters
    ----------
    r : Rules
        The constraints.
    tab : ndarray
        :func:`min_switch_table` of `r`.

    Returns
    -------
    float
        The fewest switches from the root state (before slot 0).
    """
    if r.initial_mode >= 0:
        return float(tab[0, r.initial_mode, r.initial_wait])
    cands = [tab[1, b, r.first_wait] for b in range(r.m) if r.allowed[0, b]]
    return float(min(cands)) if cands else math.inf


def raise_infeasible(
    r: Rules,
    need: float,
    rebuild: dict[str, Rules],
) -> None:
    """Raise a ValueError that names the constraint that makes the problem infeasible.

    Parameters
    ----------
    r : Rules
        The constraints of the infeasible problem.
    need : float
        :func:`root_min_switches` of `r`: finite if only the switch budget is too small.
    rebuild : dict of str to Rules
        `r` without the dwell constraint (``"no_dwell"``) and without the
        forbidden transitions (``"no_forbidden"``).

    Raises
    ------
    ValueError
        Always; the message names the constraint.
    """
    init = f" starting from initial_mode={r.initial_mode}" if r.initial_mode >= 0 else ""
    if math.isfinite(need):
        raise ValueError(
            f"infeasible CIA problem: max_switches={r.max_switches} is too small; "
            f"at least {int(need)} mode change(s) are required{init} "
            f"(with {r.dwell_desc}, the allowed-mode mask and forbidden transitions)"
        )

    def ok(rr: Rules) -> bool:
        return math.isfinite(root_min_switches(rr, min_switch_table(rr)))

    no_dwell, no_forb = ok(rebuild["no_dwell"]), ok(rebuild["no_forbidden"])
    hint = ""
    if r.initial_mode >= 0 and r.initial_wait > 0:
        hint = " (first_run_dwell=False would exempt the initial run)"
    if no_dwell and not no_forb:
        what = (
            f"{r.dwell_desc} cannot be satisfied{init}: the allowed-mode mask forces a run "
            f"to be left before it has lasted min_dwell{hint}"
        )
    elif no_forb and not no_dwell:
        what = (
            f"the forbidden transitions leave no admissible mode sequence{init}: the "
            "allowed-mode mask forces a forbidden mode change"
        )
    elif no_forb and no_dwell:
        what = f"{r.dwell_desc} cannot be satisfied together with the forbidden transitions{init}"
    else:
        what = f"the allowed-mode mask leaves no admissible mode sequence{init}"
    raise ValueError(f"infeasible CIA problem: {what}")


def admissible_moves(r: Rules, i: int, last: int, wait: int, sw: int) -> list[tuple[int, int, int]]:
    """Locally admissible moves in slot i from state (last, wait, sw).

    Parameters
    ----------
    r : Rules
        The constraints.
    i : int
        Slot.
    last, wait, sw : int
        State before slot i: mode of slot i - 1 (``-1`` at slot 0 without an
        initial mode), remaining dwell in slots, switches used.

    Returns
    -------
    list of tuple of int
        ``(mode, next_wait, next_sw)`` per move, staying first.  A move may
        still have no feasible completion (see :func:`min_switch_table`).
    """
    allowed = r.allowed[i]
    if last < 0:
        return [(b, r.first_wait, 0) for b in range(r.m) if allowed[b]]
    moves = []
    if allowed[last]:
        moves.append((last, wait - 1 if wait > 0 else 0, sw))
    if wait == 0 and (r.max_switches is None or sw < r.max_switches):
        cw = int(r.start_wait[i])
        for b in range(r.m):
            if b != last and allowed[b] and not r.forbidden[last, b]:
                moves.append((b, cw, sw + 1))
    return moves


def first_violation(modes: NDArray[np.int_], r: Rules) -> str | None:
    """Why a mode sequence violates the rules.

    Parameters
    ----------
    modes : ndarray of int, shape (N,)
        Active mode per slot.
    r : Rules
        The constraints.

    Returns
    -------
    str or None
        The first violation, or None if `modes` satisfies the rules.
    """
    last, wait, sw = r.initial_mode, r.initial_wait, 0
    for i, b in enumerate(modes.tolist()):
        for mode, nw, nsw in admissible_moves(r, i, last, wait, sw):
            if mode == b:
                last, wait, sw = mode, nw, nsw
                break
        else:
            if not r.allowed[i, b]:
                return f"mode {b} is not allowed in slot {i}"
            if wait > 0:
                return f"run of mode {last} left in slot {i} before {r.dwell_desc}"
            if r.forbidden[last, b]:
                return f"forbidden transition {last} -> {b} in slot {i}"
            return f"more than max_switches={r.max_switches} switches (slot {i})"
    return None


def count_switches(modes: NDArray[np.int_], initial_mode: int | None) -> int:
    """Number of mode changes of a sequence.

    Parameters
    ----------
    modes : ndarray of int, shape (N,)
        Active mode per slot.
    initial_mode : int or None
        Mode before slot 0; a change from it counts as a switch.

    Returns
    -------
    int
        Mode changes ``modes[i] != modes[i - 1]``, plus one for a change from `initial_mode`.
    """
    n_sw = int(np.count_nonzero(modes[1:] != modes[:-1]))
    if initial_mode is not None and modes.size and modes[0] != initial_mode:
        n_sw += 1
    return n_sw
