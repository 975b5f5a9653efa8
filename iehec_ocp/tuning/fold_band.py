"""The boundary search of the envelope tuning: the folds of the steady state and the critical load band.

The worst ``Ms`` of a PI loop in this circuit sits next to the folds of the steady-state branches
(the PO check valves' critical load region, thesis Fig. 3.2): approaching a fold along the load, a
real pole of the plant runs into the origin (lift lifting at 0.031 m/s, 5 % stroke: -24 1/s at
215.0 kg, -6 1/s at 215.9 kg, no stable steady state from 216.0 kg) and ``Ms`` of any fixed PI with
integral action grows without bound.  A search from samples meets these slivers by chance;
:func:`fold_edges` finds them systematically: on load lines at sampled (speed, stroke) of every case
and uncertainty corner, and through given points (those where a search found no steady state), it
scans the load and bisects every end of a stable branch
(:func:`~iehec_ocp.tuning.fold_search.folds_on_line`).  The envelope excludes the critical load band,
loads within ``fold_margin`` of a fold's load (:attr:`~iehec_ocp.tuning.envelope.Envelope.fold_margin`),
so the points the certificate must hold at are the band's edges, ``m_f (1 +- fold_margin)`` on the
stable side; with ``fold_margin = 0`` the edges are the last stable points themselves, within the
bisection's tolerance of the fold.  The edges are evaluated first in every search of the refinement
and of the certification (:mod:`iehec_ocp.tuning.robust`); :func:`boundary_search` runs
:func:`fold_edges` at nominal parameters and at every uncertainty corner with the refinement's
line counts.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy.stats import qmc

from iehec_ocp.tuning.envelope import EnvelopePoint, InfeasiblePointError
from iehec_ocp.tuning.envelope_problem import EnvelopeProblem, RefineOptions
from iehec_ocp.tuning.fold_search import folds_on_line

__all__ = ["FoldSearch", "fold_edges", "boundary_search", "no_steady_state"]

_LOAD = 2  # index of the load in the envelope's coordinates (speed, stroke, load[, held stroke])


class FoldSearch:
    """Result of :func:`fold_edges`.

    Parameters
    ----------
    lines : int
        Load lines scanned.
    folds : list of (EnvelopePoint, float)
        The last stable point found next to each fold, and the fold's load [kg].
    edges : list of EnvelopePoint
        The band's edges inside the envelope (the stable side of each fold, ``fold_margin`` away).
    """

    def __init__(self, lines: int = 0, folds: Sequence[tuple[EnvelopePoint, float]] = (),
                 edges: Sequence[EnvelopePoint] = ()) -> None:
        self.lines, self.folds, self.edges = int(lines), list(folds), list(edges)

    def merged(self, other: FoldSearch) -> FoldSearch:
        """The union of two searches.

        Parameters
        ----------
        other : FoldSearch
            Another search.

        Returns
        -------
        FoldSearch
            Both searches' lines, folds and edges (edges once each).
        """
        edges = self.edges + [e for e in other.edges if e not in set(self.edges)]
        return FoldSearch(self.lines + other.lines, self.folds + other.folds, edges)


def _lines(problem: EnvelopeProblem, corners: Sequence[tuple[float, ...]], n_lines: int, seed: int,
           through: Iterable[EnvelopePoint]) -> list[tuple[tuple, np.ndarray]]:
    env = problem.envelope
    rng = np.random.default_rng(seed)
    out = []
    for corner in corners:
        for case in env.cases:
            lo, hi = env.bounds(case)
            free = [i for i in range(lo.size) if i != _LOAD]
            if n_lines <= 0:
                continue
            for row in qmc.LatinHypercube(d=len(free), seed=rng).random(n_lines):
                z = lo.copy()
                z[free] = lo[free] + row * (hi[free] - lo[free])
                out.append(((case[0], case[1], corner), z))
    seen = set()
    for p in through:
        key = (p.cylinder, p.direction, p.corner, round(p.speed, 6), round(p.position, 6), p.held_position)
        if key not in seen:
            seen.add(key)
            out.append(((p.cylinder, p.direction, p.corner), env.coordinates(p)))
    return out


def fold_edges(problem: EnvelopeProblem, corners: Sequence[tuple[float, ...]], n_lines: int, *, n_scan: int = 9,
               seed: int = 0, through: Iterable[EnvelopePoint] = ()) -> FoldSearch:
    """The folds on load lines of every case at the given corners, and the critical load band's edges.

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope (its ``fold_margin``), uncertainty and cached plants.
    corners : sequence of tuple
        Uncertainty corners (``()``: nominal parameters).
    n_lines : int
        Load lines per case and corner, at (speed, stroke[, held stroke]) of a Latin-hypercube sample.
    n_scan : int
        Loads scanned per line (the envelope's load range widened by the band, so that folds just
        outside it are found too).
    seed : int
        Seed of the sample.
    through : iterable of EnvelopePoint
        Further points whose load lines are scanned (e.g. points without a steady state).

    Returns
    -------
    FoldSearch
        The lines scanned, the folds found, and the band's edges inside the envelope.
    """
    env = problem.envelope
    f = env.fold_margin
    m_lo, m_hi = env.masses
    tol = problem.fold_tol * (m_hi - m_lo)
    lines = _lines(problem, corners, n_lines, seed, through)
    folds, edges = [], []
    for case, z in lines:
        scan = folds_on_line(lambda c, zz: problem.branch(problem.point(c, zz, clip=False)), case, z, _LOAD,
                             max(0.0, m_lo / (1.0 + f)), m_hi / (1.0 - f), n_scan=n_scan, tol=tol)
        for fold in scan:
            last = problem.point(case, fold.z, clip=False)
            folds.append((last, fold.value))
            if f <= 0.0:
                edge = last
            else:
                m_e = fold.value + fold.side * (f * fold.value + 2.0 * tol)
                z_e = np.array(z, float)
                z_e[_LOAD] = m_e
                edge = problem.point(case, z_e, clip=False)
            if m_lo <= edge.mass <= m_hi and edge not in edges:
                edges.append(edge)
    return FoldSearch(len(lines), folds, edges)


def boundary_search(problem: EnvelopeProblem, options: RefineOptions, *, factor: int = 1, seed: int = 0,
                    through: Iterable[EnvelopePoint] = ()) -> FoldSearch:
    """The folds of the steady state and the critical load band's edges, nominal and at every corner.

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty and cached plants.
    options : RefineOptions
        ``fold_lines`` (per case, nominal), ``corner_fold_lines`` (per case and corner), ``fold_scan``.
    factor : int
        Multiplier of the line counts (the certification's ``final_factor``).
    seed : int
        Seed of the lines.
    through : iterable of EnvelopePoint
        Further points whose load lines are scanned.

    Returns
    -------
    FoldSearch
        Lines, folds, and the edges every later search evaluates first
        (:func:`fold_edges`).
    """
    through = list(through)
    out = fold_edges(problem, [()], factor * options.fold_lines, n_scan=options.fold_scan, seed=seed,
                     through=[p for p in through if not p.corner])
    corners = problem.corners()
    if corners:
        out = out.merged(fold_edges(problem, corners, factor * options.corner_fold_lines, n_scan=options.fold_scan,
                                    seed=seed + 1, through=[p for p in through if p.corner]))
    return out


def no_steady_state(problem: EnvelopeProblem, n: int, seed: int) -> list[EnvelopePoint]:
    """At most ``n`` of the visited points without a physical steady state (their load lines cross a fold).

    Parameters
    ----------
    problem : EnvelopeProblem
        The problem (its cache of visited points).
    n : int
        Largest number of points returned.
    seed : int
        Seed of the random choice when there are more.

    Returns
    -------
    list of EnvelopePoint
        The points, in the cache's order.
    """
    pts = [p for p, r in problem.cache.items() if isinstance(r, InfeasiblePointError)]
    if len(pts) <= n:
        return pts
    return [pts[i] for i in sorted(np.random.default_rng(seed).choice(len(pts), n, replace=False))]
