"""Search internals of the CIA branch and bound: constraint model, look-ahead, bounds and tree search.

The combinatorial constraints are compiled to a finite state machine
(:class:`_Rules`), a backward dynamic programme gives the exact feasibility
look-ahead (fewest switches needed from every state), :func:`greedy` builds a
constraint-respecting incumbent, and :func:`search` runs the depth-first
branch and bound with a transposition table.  These are implementation
details of :func:`iehec_ocp.ocp.cia.cia_branch_and_bound` (see the
conventions in :mod:`iehec_ocp.ocp.cia`); input validation happens there.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "OBJ_RTOL",
    "build_rules",
    "count_switches",
    "first_violation",
    "greedy",
    "min_switch_table",
    "raise_infeasible",
    "root_min_switches",
    "search",
]

_DWELL_RTOL = 1e-9  # dwell comparisons: absolute tolerance _DWELL_RTOL * max(dt)
OBJ_RTOL = 1e-11  # B&B optimality: absolute tolerance OBJ_RTOL * max(dt)
_KEY_RES = 1e9  # memo keys: deviations resolved to max(dt) / _KEY_RES
_TIME_CHECK_EVERY = 1024  # nodes between two clock reads


# --------------------------------------------------------------------------- #
# constraint model
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class _Rules:
    """Combinatorial constraints compiled to a finite state machine.

    State before deciding slot ``i``: ``(last, wait, sw)`` -- the mode of slot
    ``i - 1`` (or of the initial run; ``-1`` at slot 0 without an initial mode),
    the number of further slots the current run must still be kept before it
    may be left (``wait == 0``: switching in slot ``i`` is allowed), and the
    number of switches used so far.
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
) -> _Rules:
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
    return _Rules(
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


def min_switch_table(r: _Rules) -> NDArray[np.float64]:
    """``tab[i, a, w]``: fewest switches to complete slots i..N-1 from state (a, w).

    ``inf`` where no completion exists.  Backward dynamic programme; it is
    the exact feasibility look-ahead of the search.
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


def root_min_switches(r: _Rules, tab: NDArray[np.float64]) -> float:
    if r.initial_mode >= 0:
        return float(tab[0, r.initial_mode, r.initial_wait])
    cands = [tab[1, b, r.first_wait] for b in range(r.m) if r.allowed[0, b]]
    return float(min(cands)) if cands else math.inf


def raise_infeasible(
    r: _Rules,
    need: float,
    rebuild: dict[str, _Rules],
) -> None:
    """Raise a ValueError that names the constraint that makes the problem infeasible."""
    init = f" starting from initial_mode={r.initial_mode}" if r.initial_mode >= 0 else ""
    if math.isfinite(need):
        raise ValueError(
            f"infeasible CIA problem: max_switches={r.max_switches} is too small; "
            f"at least {int(need)} mode change(s) are required{init} "
            f"(with {r.dwell_desc}, the allowed-mode mask and forbidden transitions)"
        )

    def ok(rr: _Rules) -> bool:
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


def _step(r: _Rules, i: int, last: int, wait: int, sw: int) -> list[tuple[int, int, int]]:
    """Locally admissible moves ``(mode, next_wait, next_sw)`` in slot i."""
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


def first_violation(modes: NDArray[np.int_], r: _Rules) -> str | None:
    """Why `modes` violates the rules (``None`` if it satisfies them)."""
    last, wait, sw = r.initial_mode, r.initial_wait, 0
    for i, b in enumerate(modes.tolist()):
        for mode, nw, nsw in _step(r, i, last, wait, sw):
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
    n_sw = int(np.count_nonzero(modes[1:] != modes[:-1]))
    if initial_mode is not None and modes.size and modes[0] != initial_mode:
        n_sw += 1
    return n_sw


# --------------------------------------------------------------------------- #
# lower bound
# --------------------------------------------------------------------------- #
def _suffix_lower_bound(w: NDArray[np.float64], dt: NDArray[np.float64]) -> list[float]:
    """``lb[i]``: lower bound on ``max_{k >= i, j} |deviation after slot k|``.

    For a uniform grid ``dt = h`` the deviation after slot k is
    ``C_j(k) - n_j h`` with ``C_j(k) = h sum_{l <= k} w[l, j]`` and integers
    ``n_j >= 0`` summing to ``k + 1`` (one-hot) -- independent of the path.  The
    smallest achievable infinity norm of ``x - n`` with ``x = C(k) / h`` and
    ``sum n = k + 1`` rounds the ``D = k + 1 - sum floor(x)`` largest fractional
    parts up and the others down.  For a non-uniform grid no bound is used
    (zeros).  ``lb[N] = 0``.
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
# branch and bound
# --------------------------------------------------------------------------- #
def greedy(
    w: NDArray[np.float64],
    dt: NDArray[np.float64],
    r: _Rules,
    tab: NDArray[np.float64],
    *,
    pace: bool = False,
) -> NDArray[np.int_]:
    """Constraint-respecting SUR: largest deficit among moves with a feasible completion.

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
        for b, nw, nsw in _step(r, i, last, wait, sw):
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


def search(
    w: NDArray[np.float64],
    d: NDArray[np.float64],
    r: _Rules,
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

    Returns ``(modes, objective, finished, nodes, improved)``.
    """
    n, m = w.shape
    dmax = float(d.max())
    tol = OBJ_RTOL * dmax
    scale = _KEY_RES / dmax
    lbs = _suffix_lower_bound(w, d)
    root_lb = lbs[0]

    best_modes = inc.copy()
    best_obj = inc_obj
    thr = best_obj if upper_bound is None else min(best_obj, upper_bound + 2.0 * tol)
    gcut = thr - tol  # only completions with objective < gcut are of interest
    if best_obj <= root_lb + tol:
        return best_modes, best_obj, True, 0, False

    wdt = (w * d[:, None]).tolist()
    dtl = d.tolist()
    allowed = r.allowed.tolist()
    forb = r.forbidden.tolist()
    start_wait = r.start_wait.tolist()
    first_wait = r.first_wait
    maxsw = r.max_switches
    tabl = tab.tolist()
    check_feas = (
        r.dwell_active or maxsw is not None or bool(r.forbidden.any()) or not bool(r.allowed.all())
    )
    need_last = r.dwell_active or maxsw is not None or bool(r.forbidden.any())
    need_wait = r.dwell_active
    modes_range = range(m)
    inf = math.inf

    # table: state key -> [lower bound, exact?, best move (mode, child key)]
    table: dict[tuple, list] = {}

    def state_key(i: int, theta: tuple, last: int, wait: int, sw: int) -> tuple:
        rem = 0
        if maxsw is not None:
            rem = min(maxsw - sw, n - i)  # a budget beyond the remaining slots is moot
        return (
            i,
            last if need_last else -1,
            min(wait, n - i) if need_wait else 0,
            rem,
            tuple([round(x * scale) for x in theta]),
        )

    def expand(i: int, theta: tuple, last: int, wait: int, sw: int) -> list[tuple]:
        """Children ``(dev, mode, theta', key')`` of a node, best deficit first."""
        row = wdt[i]
        h = dtl[i]
        base = [theta[j] + row[j] for j in modes_range]
        al = allowed[i]
        if last < 0:
            moves = [(b, first_wait, 0) for b in modes_range if al[b]]
        else:
            moves = []
            if al[last]:
                moves.append((last, wait - 1 if wait > 0 else 0, sw))
            if wait == 0 and (maxsw is None or sw < maxsw):
                cw = start_wait[i]
                fl = forb[last]
                for b in modes_range:
                    if b != last and al[b] and not fl[b]:
                        moves.append((b, cw, sw + 1))
        if len(moves) > 1:
            moves.sort(key=lambda mv: (-base[mv[0]], mv[0]))
        absb = [abs(x) for x in base]
        leaf = i + 1 == n
        out = []
        for b, cw, csw in moves:
            if check_feas and not leaf:
                need = tabl[i + 1][b][cw]
                if need == inf or (maxsw is not None and need + csw > maxsw):
                    continue
            dev = 0.0
            for j in modes_range:
                v = abs(base[j] - h) if j == b else absb[j]
                if v > dev:
                    dev = v
            if leaf:
                out.append((dev, b, None, None, None, None, None))
            else:
                nt = tuple([base[j] - h if j == b else base[j] for j in modes_range])
                out.append((dev, b, nt, cw, csw, state_key(i + 1, nt, b, cw, csw), None))
        return out

    def completion(key: tuple | None, i: int, seq: list[int]) -> None:
        """Append the stored optimal completion of state `key` at slot i to `seq`."""
        while i < n:
            entry = table[key]
            b, key = entry[2]
            seq.append(b)
            i += 1

    path = [0] * n
    # frame: [i, theta, last, wait, sw, mx, key, children, next index, best, best move,
    #         smallest lower bound of unresolved children, cut]
    root = [
        0,
        (0.0,) * m,
        r.initial_mode,
        r.initial_wait,
        0,
        0.0,
        None,
        None,
        0,
        inf,
        None,
        inf,
        gcut,
    ]
    stack: list[list] = [root]
    nodes = 0
    improved = False
    finished = True
    done = False
    deadline = time.perf_counter() + time_limit
    child_result: tuple[float, bool] | None = None

    while stack:
        fr = stack[-1]
        i = fr[0]
        if fr[7] is None:  # first visit: expand
            nodes += 1
            if nodes % _TIME_CHECK_EVERY == 0 and time.perf_counter() > deadline:
                finished = False
                break
            fr[7] = expand(i, fr[1], fr[2], fr[3], fr[4])
        children = fr[7]
        mx = fr[5]

        if child_result is not None:  # integrate the result of the child just finished
            v, exact = child_result
            child_result = None
            c = children[fr[8] - 1]
            t = c[0] if c[0] > v else v
            if exact:
                if t < fr[9]:
                    fr[9] = t
                    fr[10] = (c[1], c[5])
                obj = mx if mx > t else t
                if obj < gcut:
                    seq = path[:i] + [c[1]]
                    completion(c[5], i + 1, seq)
                    best_modes = np.array(seq, dtype=np.int_)
                    best_obj = obj
                    thr = obj
                    gcut = thr - tol
                    improved = True
                    if thr <= root_lb + tol:
                        done = True
                        break
            elif t < fr[11]:
                fr[11] = t

        nxt_lb = lbs[i + 1]
        pushed = False
        while fr[8] < len(children) and mx < gcut:
            ecut = min(fr[12], fr[9], gcut)
            c = children[fr[8]]
            fr[8] += 1
            dev = c[0]
            if dev >= ecut or nxt_lb >= ecut:
                lb = dev if dev > nxt_lb else nxt_lb
                if lb < fr[11]:
                    fr[11] = lb
                continue
            if c[5] is None:  # leaf child
                t = dev
                exact = True
            else:
                entry = table.get(c[5])
                if entry is None or (not entry[1] and entry[0] < ecut):
                    path[i] = c[1]
                    stack.append(
                        [
                            i + 1,
                            c[2],
                            c[1],
                            c[3],
                            c[4],
                            mx if mx > dev else dev,
                            c[5],
                            None,
                            0,
                            inf,
                            None,
                            inf,
                            ecut,
                        ]
                    )
                    pushed = True
                    break
                t = dev if dev > entry[0] else entry[0]
                exact = entry[1]
            if exact:
                if t < fr[9]:
                    fr[9] = t
                    fr[10] = (c[1], c[5])
                obj = mx if mx > t else t
                if obj < gcut:
                    seq = path[:i] + [c[1]]
                    completion(c[5], i + 1, seq)
                    best_modes = np.array(seq, dtype=np.int_)
                    best_obj = obj
                    thr = obj
                    gcut = thr - tol
                    improved = True
                    if thr <= root_lb + tol:
                        done = True
                        break
            elif t < fr[11]:
                fr[11] = t
        if done:
            break
        if pushed:
            continue

        # all children handled (or the node became irrelevant): finish the frame
        best, unres = fr[9], fr[11]
        if fr[8] < len(children):  # aborted: remaining children only bounded by their deviation
            for c in children[fr[8] :]:
                if c[0] < unres:
                    unres = c[0]
        if best < inf and unres >= best:
            val, exact = best, True
        else:
            val, exact = (best if best < unres else unres), False
            if lbs[i] > val:
                val = lbs[i]
        key = fr[6]
        if key is not None:
            entry = table.get(key)
            if entry is None:
                table[key] = [val, exact, fr[10]]
            elif exact or val > entry[0]:
                entry[0] = val
                entry[1] = exact
                entry[2] = fr[10]
        stack.pop()
        child_result = (val, exact)

    return best_modes, best_obj, finished, nodes, improved
