"""Tree search of the CIA branch and bound: depth-first search with a transposition table.

:func:`search` runs the exact depth-first branch and bound on the constraint
model of :mod:`iehec_ocp.ocp.cia_rules`, pruned by the bounds of
:mod:`iehec_ocp.ocp.cia_bounds`.  It is an implementation detail of
:func:`iehec_ocp.ocp.cia.cia_branch_and_bound` (see the conventions in
:mod:`iehec_ocp.ocp.cia`); input validation happens there.

Slots are branched in time order; children are visited best-first by
accumulated deficit (the sum-up-rounding rule), so the first dive is
(constraint-respecting) sum-up rounding.  A node is pruned when

* its running maximum deviation -- a valid lower bound, because the maximum
  is monotone along the path -- combined with a path-independent bound on the
  remaining slots (:func:`iehec_ocp.ocp.cia_bounds.suffix_lower_bound`,
  uniform grids only) reaches the incumbent;
* it has no feasible completion (exact look-ahead: a backward dynamic
  programme gives the fewest switches needed from every (slot, mode,
  remaining dwell) state, :func:`iehec_ocp.ocp.cia_rules.min_switch_table`);
* its state was met before along another path.  The best achievable maximum
  deviation over the remaining slots depends only on the state (slot,
  accumulated deviation vector, and -- where the constraints make them
  matter -- last mode, remaining dwell, remaining switch budget), not on the
  path; a transposition table stores it exactly (with the best move), or a
  proven lower bound when the subtree was cut off, so the state is resolved
  without a second search.

Pieces: :class:`_Expander` (node expansion: the children of a node and
their table keys), :class:`_Frame` (a node on the depth-first stack and the
value it resolves to), :class:`_SearchState` (incumbent update and
transposition table) and :func:`_depth_first` (the loop over the stack: the
bound test and the integration of child results).  The loop is the hot path
(it runs once per node), so it works on local variables, and a child result
-- from a searched subtree, a leaf or a table hit -- is integrated by one
block of code rather than by a function call.
"""

from __future__ import annotations

import math
import time
from operator import add

import numpy as np
from numpy.typing import NDArray

from iehec_ocp.ocp.cia_bounds import suffix_lower_bound
from iehec_ocp.ocp.cia_rules import Rules

__all__ = [
    "OBJ_RTOL",
    "search",
]

OBJ_RTOL = 1e-11  # B&B optimality: absolute tolerance OBJ_RTOL * max(dt)
_KEY_RES = 1e9  # memo keys: deviations resolved to max(dt) / _KEY_RES
_TIME_CHECK_EVERY = 1024  # nodes between two clock reads

# A child is a tuple (dev, mode, theta, wait, sw, key): the deviation of the
# slot it decides, its mode, and the state after that slot -- accumulated
# deviation vector, remaining dwell, switches used and its table key (theta,
# wait, sw and key are None for a leaf, i.e. a child in the last slot).
_Child = tuple


# --------------------------------------------------------------------------- #
# node expansion
# --------------------------------------------------------------------------- #
class _Expander:
    """Children of a search node: admissible moves with a feasible completion, best deficit first.

    Holds the problem data as plain Python lists (faster to index than arrays
    in the search loop) and builds the transposition-table key of each child's
    state: what of it matters for the future -- the slot, the deviation vector
    (resolved to ``max(dt) / _KEY_RES``) and, where the constraints make them
    matter, the last mode, the remaining dwell and the remaining switch budget.
    """

    __slots__ = ("_consts",)

    def __init__(self, w: NDArray[np.float64], d: NDArray[np.float64], r: Rules, tab: NDArray[np.float64]):
        n, m = w.shape
        maxsw = r.max_switches
        forbidden = bool(r.forbidden.any())
        self._consts = (
            n,
            range(m),
            (w * d[:, None]).tolist(),
            d.tolist(),
            r.allowed.tolist(),
            r.forbidden.tolist(),
            r.start_wait.tolist(),
            r.first_wait,
            maxsw,
            tab.tolist(),
            r.dwell_active or maxsw is not None or forbidden or not bool(r.allowed.all()),  # check feasibility
            r.dwell_active or maxsw is not None or forbidden,  # the last mode matters
            r.dwell_active,  # the remaining dwell matters
            (_KEY_RES / float(d.max())).__mul__,  # deviation -> key units
        )

    def expand(self, i: int, theta: tuple, last: int, wait: int, sw: int) -> list[_Child]:
        """Children of the node before slot i in state (theta, last, wait, sw), best deficit first."""
        (n, modes, wdt, dtl, allowed, forb, start_wait, first_wait, maxsw, tabl, check_feas, need_last, need_wait,
         to_key) = self._consts
        base = list(map(add, theta, wdt[i]))  # deviation after slot i if no mode were active
        al = allowed[i]
        # moves (-deficit, mode, wait, switches) after slot i; sorted: best deficit first, ties to the lowest mode
        if last < 0:
            moves = [(-base[b], b, first_wait, 0) for b in modes if al[b]]
        else:
            moves = []
            if al[last]:
                moves.append((-base[last], last, wait - 1 if wait > 0 else 0, sw))
            if wait == 0 and (maxsw is None or sw < maxsw):
                cw = start_wait[i]
                fl = forb[last]
                for b in modes:
                    if b != last and al[b] and not fl[b]:
                        moves.append((-base[b], b, cw, sw + 1))
        if len(moves) > 1:
            moves.sort()
        h = dtl[i]
        ni = i + 1
        leaf = ni == n
        left = n - ni
        tnext = tabl[ni]
        out = []
        for _, b, cw, csw in moves:
            if check_feas and not leaf:
                need = tnext[b][cw]
                if need == math.inf or (maxsw is not None and need + csw > maxsw):
                    continue
            nt = base.copy()
            nt[b] -= h
            dev = max(map(abs, nt))
            if leaf:
                out.append((dev, b, None, None, None, None))
            else:
                key = (
                    ni,
                    b if need_last else -1,
                    min(cw, left) if need_wait else 0,
                    0 if maxsw is None else min(maxsw - csw, left),  # a budget beyond the remaining slots is moot
                    tuple(map(round, map(to_key, nt))),
                )
                out.append((dev, b, tuple(nt), cw, csw, key))
        return out


# --------------------------------------------------------------------------- #
# search state
# --------------------------------------------------------------------------- #
class _Frame:
    """A node on the depth-first stack.

    ``children`` is None until the node is expanded; ``next`` indexes the next
    child to visit.  ``best``/``move``: smallest exact future value of a
    resolved child and its move ``(mode, child key)``; ``unres``: smallest lower
    bound of the children that were cut off; ``cut``: only futures below it are
    of interest to the parent.
    """

    __slots__ = ("i", "theta", "last", "wait", "sw", "mx", "key", "children", "next", "best", "move", "unres", "cut")

    def __init__(self, i: int, theta: tuple, last: int, wait: int, sw: int, mx: float, key: tuple | None, cut: float):
        self.i = i
        self.theta = theta
        self.last = last
        self.wait = wait
        self.sw = sw
        self.mx = mx  # running maximum deviation along the path
        self.key = key
        self.children: list[_Child] | None = None
        self.next = 0
        self.best = math.inf
        self.move: tuple[int, tuple | None] | None = None
        self.unres = math.inf
        self.cut = cut

    def value(self, lb: float) -> tuple[float, bool]:
        """Future value of the finished node: ``(exact value, True)`` or ``(lower bound, False)``.

        `lb` is the path-independent bound of the node's slot.  Children not
        visited (the node became irrelevant) are bounded by their deviation.
        """
        best, unres = self.best, self.unres
        children = self.children
        for c in children[self.next :]:
            if c[0] < unres:
                unres = c[0]
        if best < math.inf and unres >= best:
            return best, True
        val = best if best < unres else unres
        return (lb if lb > val else val), False


class _SearchState:
    """Incumbent, cut-off and transposition table of a search.

    The table maps a state key to ``[value, exact?, best move (mode, child
    key)]``: the exact future value of the state, or a proven lower bound on it.
    """

    __slots__ = ("n", "modes", "obj", "gcut", "improved", "tol", "root_lb", "table", "path")

    def __init__(self, n: int, inc: NDArray[np.int_], inc_obj: float, thr: float, tol: float, root_lb: float):
        self.n = n
        self.modes = inc.copy()
        self.obj = inc_obj
        self.gcut = thr - tol  # only completions with objective < gcut are of interest
        self.improved = False
        self.tol = tol
        self.root_lb = root_lb
        self.table: dict[tuple, list] = {}
        self.path = [0] * n  # modes of the slots before the node on top of the stack

    def improve(self, obj: float, i: int, mode: int, key: tuple | None) -> bool:
        """New incumbent: the path to slot i, `mode`, then the stored completion of `key`.

        Returns True if it reaches the root lower bound (the search is done).
        """
        seq = self.path[:i] + [mode]
        j = i + 1
        while j < self.n:
            mode, key = self.table[key][2]
            seq.append(mode)
            j += 1
        self.modes = np.array(seq, dtype=np.int_)
        self.obj = obj
        self.gcut = obj - self.tol
        self.improved = True
        return obj <= self.root_lb + self.tol

    def store(self, key: tuple | None, val: float, exact: bool, move: tuple | None) -> None:
        """Record the future value of a finished node (exact, or a lower bound) under its state key.

        An exact value replaces the entry; a bound replaces it only if it is higher.
        """
        if key is None:
            return
        entry = self.table.get(key)
        if entry is None:
            self.table[key] = [val, exact, move]
        elif exact or val > entry[0]:
            entry[0] = val
            entry[1] = exact
            entry[2] = move


# --------------------------------------------------------------------------- #
# tree search
# --------------------------------------------------------------------------- #
def _depth_first(
    st: _SearchState, ex: _Expander, root: _Frame, lbs: list[float], deadline: float
) -> tuple[bool, int]:
    """Run the search from `root`; returns ``(finished, nodes)`` (False: time limit)."""
    table_get = st.table.get
    path = st.path
    gcut = st.gcut
    stack = [root]
    nodes = 0
    # a result (value v, exact?) of children[fr.next - 1] waits to be integrated into frame fr
    pending, v, exact = False, 0.0, False
    while stack:
        fr = stack[-1]
        i = fr.i
        children = fr.children
        if children is None:  # first visit: expand
            nodes += 1
            if nodes % _TIME_CHECK_EVERY == 0 and time.perf_counter() > deadline:
                return False, nodes
            children = fr.children = ex.expand(i, fr.theta, fr.last, fr.wait, fr.sw)
        mx = fr.mx
        nxt_lb = lbs[i + 1]
        n_children = len(children)
        while True:
            if pending:  # integrate the result of the last child visited
                pending = False
                c = children[fr.next - 1]
                t = c[0] if c[0] > v else v
                if exact:
                    if t < fr.best:
                        fr.best = t
                        fr.move = (c[1], c[5])
                    obj = mx if mx > t else t
                    if obj < gcut:  # new incumbent
                        if st.improve(obj, i, c[1], c[5]):
                            return True, nodes
                        gcut = st.gcut
                elif t < fr.unres:
                    fr.unres = t
            if fr.next >= n_children or mx >= gcut:
                break
            ecut = min(fr.cut, fr.best, gcut)
            c = children[fr.next]
            fr.next += 1
            dev = c[0]
            if dev >= ecut or nxt_lb >= ecut:  # bound: no completion below the cut-off
                lb = dev if dev > nxt_lb else nxt_lb
                if lb < fr.unres:
                    fr.unres = lb
            elif c[5] is None:  # leaf
                pending, v, exact = True, dev, True
            else:
                entry = table_get(c[5])
                if entry is None or (not entry[1] and entry[0] < ecut):  # search the child
                    path[i] = c[1]
                    stack.append(_Frame(i + 1, c[2], c[1], c[3], c[4], mx if mx > dev else dev, c[5], ecut))
                    break
                pending, v, exact = True, entry[0], entry[1]  # resolved by the table
        if fr is not stack[-1]:  # a child was pushed
            continue
        # all children handled (or the node became irrelevant): finish the frame
        v, exact = fr.value(lbs[i])
        st.store(fr.key, v, exact, fr.move)
        stack.pop()
        pending = True
    return True, nodes


def search(
    w: NDArray[np.float64],
    d: NDArray[np.float64],
    r: Rules,
    tab: NDArray[np.float64],
    inc: NDArray[np.int_],
    inc_obj: float,
    upper_bound: float | None,
    time_limit: float,
) -> tuple[NDArray[np.int_], float, bool, int, bool]:
    """Depth-first branch and bound with a transposition table.

    The future of a node -- ``F(s)``, the smallest achievable maximum
    deviation over the remaining slots -- depends only on its state ``s`` =
    (slot, accumulated deviation vector, last mode, remaining dwell, switches
    used), not on the path that led to it; the objective of a completion is
    ``max(running max, F(s))``.  Every finished node stores either the exact
    ``F(s)`` with its best move, or a proven lower bound on ``F(s)`` (when its
    subtree was cut off).  A state met again along another path is then
    resolved from the table instead of being searched again.

    Parameters
    ----------
    w : ndarray, shape (N, M)
        Relaxed mode weights.
    d : ndarray, shape (N,)
        Slot lengths.
    r : Rules
        The constraints (the problem must be feasible).
    tab : ndarray
        :func:`iehec_ocp.ocp.cia_rules.min_switch_table` of `r`.
    inc : ndarray of int, shape (N,)
        Initial incumbent, a sequence that satisfies `r`.
    inc_obj : float
        CIA objective of `inc`.
    upper_bound : float or None
        Only sequences with an objective at most this value are searched for.
    time_limit : float
        Wall-clock limit (s) of the search.

    Returns
    -------
    tuple
        ``(modes, objective, finished, nodes, improved)``: the best sequence
        and its objective, whether the search finished within the time limit,
        the number of nodes expanded, and whether `modes` improves on `inc`.
    """
    n, m = w.shape
    tol = OBJ_RTOL * float(d.max())
    lbs = suffix_lower_bound(w, d)
    if inc_obj <= lbs[0] + tol:
        return inc.copy(), inc_obj, True, 0, False
    thr = inc_obj if upper_bound is None else min(inc_obj, upper_bound + 2.0 * tol)
    st = _SearchState(n, inc, inc_obj, thr, tol, lbs[0])
    root = _Frame(0, (0.0,) * m, r.initial_mode, r.initial_wait, 0, 0.0, None, st.gcut)
    deadline = time.perf_counter() + time_limit
    finished, nodes = _depth_first(st, _Expander(w, d, r, tab), root, lbs, deadline)
    return st.modes, st.obj, finished, nodes, st.improved
