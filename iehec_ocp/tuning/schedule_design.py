"""A gain schedule on speed and load, tuned and certified over the envelope between its nodes.

The schedule (:class:`~iehec_ocp.control.gain_schedule.GainSchedule`) has, per cylinder, nodes on
the signed speed in the pumping sense (``n_speed`` per direction, from the envelope's lowest to its
highest speed) and on the load (``n_load`` from the lightest to the heaviest).  Each node's gains are
MIGO gains (:func:`~iehec_ocp.tuning.robust.tune_design`) on its design points: the node's speed
and load at ``n_position`` strokes (and held strokes), plus every point the refinement adds.

The controller interpolates the gains bilinearly between the nodes, so the certificate must hold
*between* them: the worst-case search (:func:`~iehec_ocp.tuning.robust.search_envelope`) runs over
the continuous envelope with the interpolated gains; the worst point of each violating case is
added to the design points of the (up to four) nodes of its cell, those nodes are re-tuned, and so
on until the worst found is within the bound + tolerance (nominal and every uncertainty corner).
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from iehec_ocp.control.gain_schedule import GainSchedule, ScheduleTable
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.certificate import Certificate, RoundRecord
from iehec_ocp.tuning.envelope import EnvelopePoint
from iehec_ocp.tuning.fold_band import FoldSearch
from iehec_ocp.tuning.robust import (
    EnvelopeProblem,
    RefineOptions,
    certify,
    finish,
    folds_of,
    gains_function,
    search_envelope,
    tune_design,
    worst_violations,
)

__all__ = ["ScheduleGrid", "schedule_axes", "tune_schedule"]

Node = tuple[str, int, int]  # cylinder, speed index, load index


@dataclass(frozen=True)
class ScheduleGrid:
    """Nodes of a schedule and its refinement.

    Attributes
    ----------
    n_speed, n_load : int
        Nodes per direction on the speed axis, and on the load axis.
    n_position : int
        Strokes of each node's initial design points.
    add_per_round : int
        Points added per round (the cells of a schedule violate independently).
    max_rounds : int
        Largest number of refinement rounds.
    """

    n_speed: int = 3
    n_load: int = 2
    n_position: int = 3
    add_per_round: int = 12
    max_rounds: int = 16


def schedule_axes(problem: EnvelopeProblem, cylinder: str, grid: ScheduleGrid) -> tuple[tuple[float, ...],
                                                                                        tuple[float, ...]]:
    """Signed speed nodes (lowering ``< 0``, lifting ``> 0``, increasing) and load nodes of one cylinder.

    Parameters
    ----------
    problem : EnvelopeProblem
        The problem (its envelope's speed and load ranges).
    cylinder : str
        The cylinder.
    grid : ScheduleGrid
        Node counts.

    Returns
    -------
    tuple of tuple of float
        ``(speeds, loads)``: signed speeds [m/s] and loads [kg], increasing.
    """
    env = problem.envelope
    speeds: list[float] = []
    for d in (-1, 1):
        if (cylinder, d) in env.speeds:
            lo, hi = env.speeds[(cylinder, d)]
            axis = np.linspace(lo, hi, grid.n_speed) if grid.n_speed > 1 else np.array([0.5 * (lo + hi)])
            speeds += sorted(float(d * v) for v in axis)
    m = np.linspace(*env.masses, grid.n_load) if grid.n_load > 1 else np.array([float(np.mean(env.masses))])
    return tuple(sorted(speeds)), tuple(float(v) for v in m)


class _Schedule:
    """The nodes, their design points and gains, during the refinement."""

    def __init__(self, problem: EnvelopeProblem, grid: ScheduleGrid, base: PIGains,
                 corners: Sequence[tuple[float, ...]] = ()) -> None:
        self.problem, self.base = problem, base
        self.axes = {c: schedule_axes(problem, c, grid) for c in dict.fromkeys(c for c, _ in problem.envelope.cases)}
        self.design: dict[Node, list[EnvelopePoint]] = {}
        self.gains: dict[Node, PIGains] = {}
        env = problem.envelope
        pos = np.linspace(*env.positions, grid.n_position) if grid.n_position > 1 else [np.mean(env.positions)]
        held = [None] if env.held_positions is None else list(np.linspace(*env.held_positions, 2))
        for c, (speeds, loads) in self.axes.items():
            for i, s in enumerate(speeds):
                for j, m in enumerate(loads):
                    self.design[(c, i, j)] = [EnvelopePoint(c, 1 if s > 0 else -1, abs(s), float(x), m,
                                                            None if h is None else float(h), k)
                                              for k in ((), *corners) for x in pos for h in held]

    def cell(self, point: EnvelopePoint) -> list[Node]:
        """The nodes whose interpolation weight at the point is positive."""
        speeds, loads = self.axes[point.cylinder]

        def bracket(axis, x):
            k = bisect.bisect_left(axis, x)
            if k <= 0 or k >= len(axis):
                return [min(max(k, 0), len(axis) - 1)]
            return [k - 1, k] if axis[k] != x else [k]

        return [(point.cylinder, i, j) for i in bracket(speeds, point.signed_speed) for j in bracket(loads, point.mass)]

    def tune(self, nodes) -> None:
        for n in nodes:
            self.gains[n] = tune_design(self.problem, self.design[n], self.gains.get(n)).gains

    def schedule(self) -> GainSchedule:
        tables = {}
        for c, (speeds, loads) in self.axes.items():
            kp = np.array([[self.gains[(c, i, j)].kp for j in range(len(loads))] for i in range(len(speeds))])
            ki = np.array([[self.gains[(c, i, j)].ki for j in range(len(loads))] for i in range(len(speeds))])
            tables[c] = ScheduleTable(speeds, loads, kp, ki)
        return GainSchedule(tables, self.base, source="tuned schedule (MIGO per node, certified between nodes)")


def tune_schedule(problem: EnvelopeProblem, base: PIGains, options: RefineOptions | None = None,
                  grid: ScheduleGrid | None = None, *, corners: Sequence[tuple[float, ...]] = (),
                  folds: FoldSearch | None = None, progress: bool = False) -> tuple[GainSchedule, Certificate]:
    """A gain schedule on speed and load whose interpolated gains keep ``Ms`` within bounds (module docstring).

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty and bounds.
    base : PIGains
        The schedule file's fixed gains (e.g. the robust single gain set), feed-forward and tracking time.
    options : RefineOptions
        Refinement and certification settings (``grid`` is not used: the nodes are ``grid`` here).
    grid : ScheduleGrid
        The schedule's nodes and refinement.
    corners : sequence of tuple, optional
        Uncertainty corners whose plants join every node's initial design points (e.g. the corners
        that bound the single gain set: they tend to bound the nodes too).
    folds : FoldSearch, optional
        The single gain set's boundary search (:func:`~iehec_ocp.tuning.robust.folds_of`): its band
        edges start every search; the first certificate adds a fresh boundary search, later ones
        reuse it (the folds do not depend on the gains).
    progress : bool
        Print one line per round.

    Returns
    -------
    GainSchedule
        Per cylinder a ``kp``/``ki`` table on the (signed speed, load) nodes, ``base`` for the rest;
        backed off into the bounds with ``options.strict``.
    Certificate
        Its certificate over the envelope (nominal and every uncertainty corner), with the rounds
        and the final design points of all nodes.
    """
    t0 = time.perf_counter()
    options, grid = options or RefineOptions(), grid or ScheduleGrid()
    sched = _Schedule(problem, grid, base, corners)
    sched.tune(list(sched.design))
    corners = problem.corners()
    rounds: list[RoundRecord] = []
    folds, refresh = folds or FoldSearch(), True
    for k in range(grid.max_rounds):
        t_round = time.perf_counter()
        gs = sched.schedule()
        at = gains_function(gs)
        seed = options.seed + 7919 * k
        starts = [p for pts in sched.design.values() for p in pts]
        res = [search_envelope(problem, at, [()], n_sample=options.n_sample, n_starts=options.n_starts,
                               max_local=options.max_local, seed=seed, per_case=True, starts=starts + folds.edges)]
        if corners:
            res.append(search_envelope(problem, at, corners, n_sample=options.corner_sample,
                                       n_starts=options.corner_starts, max_local=options.max_local, seed=seed + 1,
                                       starts=starts + folds.edges))
        added = worst_violations(problem, res, options.tolerance, grid.add_per_round)
        worst_c = res[1].value if corners else -math.inf
        rounds.append(RoundRecord(k + 1, len(starts), math.nan, math.nan, res[0].value, worst_c, tuple(added),
                                  sum(r.n_evaluations for r in res), time.perf_counter() - t_round))
        if progress:
            print(f"  schedule round {k + 1}: {len(sched.design)} nodes, {len(starts)} design points; worst Ms nominal "
                  f"{res[0].value:.4f}, corners {worst_c:.4f}; {len(added)} points added "
                  f"({time.perf_counter() - t_round:.1f} s)", flush=True)
        if not added:
            cert = certify(problem, gs, options, rounds=rounds, design=starts, folds=folds, refresh=refresh)
            folds, refresh = folds_of(cert), False
            if cert.certified or k == grid.max_rounds - 1:
                break
            added = [c.point for c in [cert.nominal, *cert.corners] if not c.ok(options.tolerance)]
            if not added:  # only unstable steady states left: no tuning fixes those
                break
        changed = set()
        for p in added[: grid.add_per_round]:
            for n in sched.cell(p):
                if p not in sched.design[n]:
                    sched.design[n].append(p)
                    changed.add(n)
        sched.tune(sorted(changed))
    else:
        gs = sched.schedule()
        starts = [p for pts in sched.design.values() for p in pts]
        cert = certify(problem, gs, options, rounds=rounds, design=starts, folds=folds, refresh=refresh)
    gs, cert = finish(problem, gs, options, cert, rounds=rounds, design=starts)
    cert.seconds = time.perf_counter() - t0
    return gs, cert
