"""Tree search of the CIA branch and bound: depth-first search with a transposition table.

:func:`search` runs the exact depth-first branch and bound on the constraint
model of :mod:`iehec_ocp.ocp.cia_rules`, pruned by the bounds of
:mod:`iehec_ocp.ocp.cia_bounds`.  It is an implementation detail of
:func:`iehec_ocp.ocp.cia.cia_branch_and_bound` (see the conventions in
:mod:`iehec_ocp.ocp.cia`); input validation happens there.
"""

from __future__ import annotations

import math
import time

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

    Returns ``(modes, objective, finished, nodes, improved)``.
    """
    n, m = w.shape
    dmax = float(d.max())
    tol = OBJ_RTOL * dmax
    scale = _KEY_RES / dmax
    lbs = suffix_lower_bound(w, d)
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
