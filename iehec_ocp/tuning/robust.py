"""PI tuning that holds over the operating envelope and the model's uncertainty, by adaptive refinement.

:func:`tune_envelope` tunes one gain set (MIGO, :func:`~iehec_ocp.tuning.migo.tune_migo`: the
largest ``Ki`` with ``Ms <= Ms_max`` on every design plant; ``Ms_max_uncertain`` on the plants of
uncertainty corners) on a design grid, then searches the continuous envelope for the worst ``Ms``
of those gains (:func:`~iehec_ocp.tuning.worst_case.search_worst`: a Latin-hypercube sample per
cylinder, direction and uncertainty corner, and local Nelder-Mead maximisation from the worst
points; every plant is the exact linearisation at a trimmed operating point,
:func:`~iehec_ocp.tuning.envelope.envelope_plant`), adds the worst points found to the design grid
and re-tunes, until the worst found is within ``Ms_max + tolerance`` everywhere.  A final
certification re-evaluates every point any round visited and adds a fresh sample and local searches
from the worst point of every case; its result is the :class:`~iehec_ocp.tuning.certificate.Certificate`.

:class:`~iehec_ocp.tuning.envelope_problem.EnvelopeProblem` keeps the plants (one trim and
linearisation per point, cached), so that every round re-evaluates the earlier rounds' points at
the cost of a frequency response only.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterable, Sequence

import numpy as np

from iehec_ocp.control.gain_schedule import GainSchedule, ScheduleTable
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.certificate import Certificate, RoundRecord, WorstSummary
from iehec_ocp.tuning.envelope import (
    EnvelopePoint,
    InfeasiblePointError,
)
from iehec_ocp.tuning.envelope_problem import EnvelopeProblem, GainsAt, RefineOptions, gains_function
from iehec_ocp.tuning.fold_band import FoldSearch, boundary_search, no_steady_state
from iehec_ocp.tuning.loop_response import LoopResponse
from iehec_ocp.tuning.migo import tune_migo
from iehec_ocp.tuning.pi_design import PIDesign
from iehec_ocp.tuning.worst_case import WorstCase, search_worst

__all__ = ["RefineOptions", "EnvelopeProblem", "GainsAt", "gains_function", "search_envelope", "certify",
           "tune_envelope", "tune_design", "folds_of", "worst_violations", "scaled_gains", "back_off", "finish"]

def search_envelope(problem: EnvelopeProblem, gains_at: GainsAt, corners: Sequence[tuple[float, ...]], *,
                    n_sample: int, n_starts: int, max_local: int, seed: int, per_case: bool = False,
                    starts: Iterable[EnvelopePoint] = ()) -> WorstCase:
    """Worst ``Ms`` over the envelope at the given corners (``()`` for the nominal model).

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty and cached plants.
    gains_at : callable
        ``gains_at(point) -> (kp, ki)`` (:func:`gains_function`).
    corners : sequence of tuple
        Uncertainty corners to search at (``()``: nominal parameters).
    n_sample : int
        Latin-hypercube sample size per case.
    n_starts : int
        Local maximisations started from the worst points found.
    max_local : int
        Evaluations of each local (Nelder-Mead) maximisation.
    seed : int
        Seed of the sample.
    per_case : bool
        Also start a local maximisation from the worst point of every case.
    starts : iterable of EnvelopePoint
        Points evaluated first (the design grid, earlier rounds' points).

    Returns
    -------
    WorstCase
        The worst ``Ms`` found, where, and every evaluation.
    """
    env = problem.envelope
    cases = [(c, d, corner) for corner in corners for (c, d) in env.cases]
    wanted = set(corners)
    first = [((p.cylinder, p.direction, p.corner), env.coordinates(p)) for p in starts if p.corner in wanted]
    return search_worst(lambda case, z: problem.ms(problem.point(case, z), gains_at), cases,
                        lambda case: env.bounds(case[:2]), starts=first, n_sample=n_sample, n_starts=n_starts,
                        per_case=per_case, max_local=max_local, seed=seed, failures=(InfeasiblePointError,))


def _summaries(problem: EnvelopeProblem, result: WorstCase, corners: Sequence[tuple[float, ...]],
               by_case: bool = False) -> list[WorstSummary]:
    """One :class:`WorstSummary` per corner (or per cylinder and direction) from a search's evaluations."""
    groups = [(lambda e, c=c: e.case[:2] == c, ()) for c in problem.envelope.cases] if by_case else \
        [(lambda e, c=c: e.case[2] == c, c) for c in corners]
    out = []
    for member, corner in groups:
        ev = [e for e in result.evaluations if member(e)]
        ok = [e for e in ev if not e.failed]
        best = max(ok, key=lambda e: e.value, default=None)
        point = problem.point(best.case, best.z) if best is not None else None
        growth = problem.response(point).growth_rate if point is not None else -math.inf
        out.append(WorstSummary(corner, problem.Ms_max_uncertain if corner else problem.Ms_max,
                                best.value if best else -math.inf, point, len(ev), len(ev) - len(ok), growth))
    return out


def certify(problem: EnvelopeProblem, gains: PIGains | GainSchedule, options: RefineOptions, *,
            rounds: Sequence[RoundRecord] = (), design: Sequence[EnvelopePoint] = (), seconds: float = 0.0,
            seed: int | None = None, folds: FoldSearch | None = None, refresh: bool = True) -> Certificate:
    """The certificate of fixed gains or a schedule: every cached point and a fresh search (module docstring).

    The search starts from a fresh boundary search (:func:`boundary_search`, ``final_factor`` times the
    refinement's lines, and the lines through up to 64 visited points without a steady state) and
    the edges of ``folds``; points in the critical load band are excluded and listed.

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty and cached plants.
    gains : PIGains or GainSchedule
        The gains to certify.
    options : RefineOptions
        Search sizes (the fresh sample is ``final_factor`` times the refinement's).
    rounds : sequence of RoundRecord
        The refinement rounds that led to the gains (for the record).
    design : sequence of EnvelopePoint
        The final design grid (for the record).
    seconds : float
        Wall time of the tuning (for the record).
    seed : int, optional
        Seed of the fresh search (default: the options' seed + 1000).
    folds : FoldSearch, optional
        An earlier boundary search (the refinement's) whose edges are evaluated too.
    refresh : bool
        Run the fresh boundary search (``False``: only the edges of ``folds``, e.g. when certifying
        backed-off gains again: the folds do not depend on the gains).

    Returns
    -------
    Certificate
        Worst ``Ms`` nominal and per corner, where, evaluations, excluded points, the boundary
        search.
    """
    gains_at = gains_function(gains)
    seed = options.seed + 1000 if seed is None else seed
    folds = folds or FoldSearch()
    if refresh:
        folds = folds.merged(boundary_search(problem, options, factor=options.final_factor, seed=seed + 2,
                                             through=no_steady_state(problem, 64, seed)))
    visited = [p for p, r in problem.cache.items() if isinstance(r, LoopResponse)] + folds.edges
    nominal = search_envelope(problem, gains_at, [()], n_sample=options.final_factor * options.n_sample,
                              n_starts=options.n_starts, max_local=options.max_local, seed=seed, per_case=True,
                              starts=visited)
    corners = problem.corners()
    corner_results = [] if not corners else [search_envelope(
        problem, gains_at, corners, n_sample=options.final_factor * options.corner_sample,
        n_starts=options.final_factor * options.corner_starts, max_local=options.max_local, seed=seed + 1,
        per_case=False, starts=visited)]
    result = [] if not corners else _summaries(problem, corner_results[0], corners)
    band = [(problem.point(e.case, e.z), e.note) for res in (nominal, *corner_results) for e in res.failures
            if e.note.startswith("critical load band")]
    return Certificate(gains, problem.envelope, problem.uncertainty, problem.Ms_max, problem.Ms_max_uncertain,
                       options.tolerance, _summaries(problem, nominal, [()])[0], result, list(rounds), list(design),
                       problem.n_trims, seconds, cases=_summaries(problem, nominal, [()], by_case=True),
                       n_solver_messages=len(problem.solver_messages),
                       failures=[problem.point(e.case, e.z) for e in nominal.failures
                                 if not e.note.startswith(("open-loop unstable", "critical load band"))],
                       unstable=[(problem.point(e.case, e.z), problem.response(problem.point(e.case, e.z)).growth_rate)
                                 for e in nominal.failures if e.note.startswith("open-loop unstable")],
                       folds=folds.folds, edges=_edge_values(problem, folds.edges, gains_at), band=band,
                       fold_lines=folds.lines)


def folds_of(cert: Certificate) -> FoldSearch:
    """The boundary search a certificate holds (its lines, folds and band edges).

    Parameters
    ----------
    cert : Certificate
        A certificate of :func:`certify`.

    Returns
    -------
    FoldSearch
        Its boundary search, to be passed on to later certificates (``refresh=False``).
    """
    return FoldSearch(cert.fold_lines, cert.folds, [p for p, _ in cert.edges])


def _edge_values(problem: EnvelopeProblem, edges: Sequence[EnvelopePoint], gains_at: GainsAt
                 ) -> list[tuple[EnvelopePoint, float]]:
    """``Ms`` at each edge of the critical load band (``nan`` where the edge has no stable steady state)."""
    out = []
    for p in edges:
        try:
            out.append((p, problem.ms(p, gains_at)))
        except InfeasiblePointError:
            out.append((p, math.nan))
    return out


def scaled_gains(gains: PIGains | GainSchedule, c: float) -> PIGains | GainSchedule:
    """The gains (every node of a schedule) times ``c``, feed-forward and tracking time unchanged.

    Parameters
    ----------
    gains : PIGains or GainSchedule
        The gains.
    c : float
        Factor on ``kp`` and ``ki``.

    Returns
    -------
    PIGains or GainSchedule
        The scaled gains.
    """
    if isinstance(gains, GainSchedule):
        tables = {n: ScheduleTable(t.speeds, t.loads, c * t.kp, c * t.ki) for n, t in gains.tables.items()}
        return GainSchedule(tables, gains.base, gains.source, gains.info)
    return dataclasses.replace(gains, kp=c * gains.kp, ki=c * gains.ki)


def back_off(problem: EnvelopeProblem, gains: PIGains | GainSchedule, margin: float = 0.0
             ) -> tuple[PIGains | GainSchedule, float]:
    """The gains scaled by the largest ``c <= 1`` that keeps ``Ms <= bound - margin`` at every visited point.

    Only the points within 0.05 of their bound at ``c = 1`` are evaluated (lowering both gains
    moves the loop away from -1 at the frequencies that set these peaks); ``c`` by bisection.

    Parameters
    ----------
    problem : EnvelopeProblem
        The problem (its cached points with a stable steady state are the ones checked).
    gains : PIGains or GainSchedule
        The gains to back off.
    margin : float
        Margin below each point's bound to reach [-].

    Returns
    -------
    gains : PIGains or GainSchedule
        The scaled gains (``gains`` itself if no scaling is needed).
    c : float
        The factor on ``kp`` and ``ki``, in (0, 1] (1: none); the halving stops near 1e-3, so a
        bound no scaling meets returns that smallest factor.
    """
    # the visited points with a stable steady state (an unstable one has no Ms to bound: excluded, as in certify)
    pts = [p for p, r in problem.cache.items() if isinstance(r, LoopResponse) and r.open_loop_stable]

    def worst(g, points) -> float:
        at = gains_function(g)
        return max((problem.ms(p, at) - problem.bound(p) + margin for p in points), default=-math.inf)

    at1 = gains_function(gains)
    near = [p for p in pts if problem.response(p).ms(*at1(p))[0] > problem.bound(p) - margin - 0.05]
    near = [p for p in near if problem.fold_near(p) is None]  # the critical load band is not certified
    if worst(gains, near) <= 0.0:
        return gains, 1.0
    lo, hi = 0.5, 1.0
    while worst(scaled_gains(gains, lo), near) > 0.0 and lo > 1e-3:
        lo, hi = 0.5 * lo, lo
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if worst(scaled_gains(gains, mid), near) <= 0.0 else (lo, mid)
    return scaled_gains(gains, lo), lo


def finish(problem: EnvelopeProblem, gains: PIGains | GainSchedule, options: RefineOptions, cert: Certificate, *,
           rounds: Sequence[RoundRecord] = (), design: Sequence[EnvelopePoint] = ()
           ) -> tuple[PIGains | GainSchedule, Certificate]:
    """With ``options.strict``: back off and certify again until the worst found is inside every bound.

    Up to three times, the gains are backed off (:func:`back_off`) and certified again until the
    worst found is at least ``options.backoff_margin`` inside every bound (MIGO puts design points
    exactly on the bound, so a point next to them can be a hair above it).

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty and cached plants.
    gains : PIGains or GainSchedule
        The converged gains.
    options : RefineOptions
        ``strict``, ``backoff_margin``, ``seed`` and the search sizes of the new certificates.
    cert : Certificate
        The certificate of ``gains``.
    rounds : sequence of RoundRecord
        The refinement rounds (recorded in a new certificate).
    design : sequence of EnvelopePoint
        The final design grid (recorded in a new certificate).

    Returns
    -------
    gains : PIGains or GainSchedule
        The backed-off gains (``gains`` unchanged when not strict or already inside).
    cert : Certificate
        Their certificate, ``backoff`` the total factor applied.
    """
    total = 1.0
    for k in range(3):
        inside = all(c.value <= c.bound - options.backoff_margin for c in [cert.nominal, *cert.corners])
        if not options.strict or inside:
            break
        gains, c = back_off(problem, gains, options.backoff_margin)
        total *= c
        cert = certify(problem, gains, options, rounds=rounds, design=design, seed=options.seed + 2000 + k,
                       folds=folds_of(cert), refresh=False)
        cert.backoff = total
    return gains, cert


def tune_design(problem: EnvelopeProblem, design: Sequence[EnvelopePoint], previous: PIGains | None = None
                ) -> PIDesign:
    """MIGO on the design plants, each with its bound, by active sets.

    MIGO is run on the plants whose ``Ms`` at the ``previous`` gains is within 0.15 of their bound
    (all without previous gains); plants that then exceed their bound join the active set and MIGO
    runs again, so the result satisfies every design plant's bound.  Design points without a steady
    state, or with an unstable one, are skipped (the certificate reports them).

    Parameters
    ----------
    problem : EnvelopeProblem
        The problem (cached plants and bounds).
    design : sequence of EnvelopePoint
        The design points (nominal or at an uncertainty corner, each with its bound).
    previous : PIGains, optional
        The previous round's gains, to select the initial active set.

    Returns
    -------
    PIDesign
        The MIGO gains (``method="MIGO (envelope)"``), their loop metrics on the final active set's
        plants, and in ``info`` the size of that set (``"active"``).

    Raises
    ------
    ValueError
        If no design point has a stable steady state.
    """
    usable = []
    for p in design:
        try:
            r = problem.response(p)
        except InfeasiblePointError:
            continue
        if r.open_loop_stable:
            usable.append((p, r))
    if not usable:
        raise ValueError(f"no stable steady state at any of the {len(design)} design points")
    design = [p for p, _ in usable]
    responses = [r for _, r in usable]
    bounds = np.array([problem.bound(p) for p in design])
    active = list(range(len(design)))
    if previous is not None:
        ms = np.array([r.ms(previous.kp, previous.ki)[0] for r in responses])
        active = [i for i in active if not (ms[i] < bounds[i] - 0.15)]
    while True:
        d = tune_migo([responses[i].plant for i in active], Ms_max=bounds[active])
        ms = np.array([r.ms(d.gains.kp, d.gains.ki)[0] for r in responses])
        extra = [i for i in range(len(design)) if i not in active and ms[i] > bounds[i] * (1 + 1e-6)]
        if not extra:
            return PIDesign(d.gains, "MIGO (envelope)", None, d.metrics, {**d.info, "active": len(active)})
        active += extra


def worst_violations(problem: EnvelopeProblem, results: Iterable[WorstCase], tol: float, n: int) -> list[EnvelopePoint]:
    """The worst points beyond their bound + ``tol``, one per search case, largest excess first, at most ``n``.

    Parameters
    ----------
    problem : EnvelopeProblem
        The problem (its bounds).
    results : iterable of WorstCase
        Searches whose evaluations are scanned.
    tol : float
        Accepted excess over the bound.
    n : int
        Largest number of points returned.

    Returns
    -------
    list of EnvelopePoint
        The points to add to the design grid.
    """
    cand = {}
    for res in results:
        for e in res.evaluations:
            if e.failed:
                continue
            p = problem.point(e.case, e.z)
            excess = e.value - problem.bound(p)
            if excess > tol and excess > cand.get(e.case, (-math.inf, None))[0]:
                cand[e.case] = (excess, p)
    return [p for _, p in sorted(cand.values(), key=lambda c: -c[0])[:n]]


def tune_envelope(problem: EnvelopeProblem, options: RefineOptions | None = None, *,
                  progress: bool = False) -> tuple[PIDesign, Certificate]:
    """One PI gain set that keeps ``Ms`` within its bounds over the envelope (module docstring).

    Parameters
    ----------
    problem : EnvelopeProblem
        The model, envelope, uncertainty, bounds and cached plants.
    options : RefineOptions, optional
        Initial grid, search sizes, tolerance, rounds, back-off.
    progress : bool
        Print one line per round.

    Returns
    -------
    PIDesign
        The gains (``method="MIGO (envelope)"``).
    Certificate
        Their certificate (:func:`certify`), with the rounds and the final design grid.
    """
    t0 = time.perf_counter()
    options = options or RefineOptions()
    design = problem.envelope.grid(options.grid)
    rounds: list[RoundRecord] = []
    corners = problem.corners()
    folds = boundary_search(problem, options, seed=options.seed + 17)
    if progress:
        print(f"  boundary search: {folds.lines} load lines, {len(folds.folds)} folds of the steady state, "
              f"{len(folds.edges)} band edges ({time.perf_counter() - t0:.1f} s)", flush=True)
    d = None
    for k in range(options.max_rounds):
        t_round = time.perf_counter()
        d = tune_design(problem, design, d.gains if d is not None else None)
        at = gains_function(d.gains)
        seed = options.seed + 7919 * k
        res = [search_envelope(problem, at, [()], n_sample=options.n_sample, n_starts=options.n_starts,
                               max_local=options.max_local, seed=seed, per_case=True, starts=design + folds.edges)]
        if corners:
            res.append(search_envelope(problem, at, corners, n_sample=options.corner_sample,
                                       n_starts=options.corner_starts, max_local=options.max_local, seed=seed + 1,
                                       starts=design + folds.edges))
        added = worst_violations(problem, res, options.tolerance, options.add_per_round)
        worst_c = res[1].value if corners else -math.inf
        rounds.append(RoundRecord(k + 1, len(design), d.gains.kp, d.gains.ki, res[0].value, worst_c, tuple(added),
                                  sum(r.n_evaluations for r in res), time.perf_counter() - t_round))
        if progress:
            print(f"  round {k + 1}: {len(design)} design points, Kp = {d.gains.kp:.4g}, Ki = {d.gains.ki:.4g}; "
                  f"worst Ms nominal {res[0].value:.4f}, corners {worst_c:.4f}; {len(added)} points added "
                  f"({time.perf_counter() - t_round:.1f} s)", flush=True)
        if not added:
            cert = certify(problem, d.gains, options, rounds=rounds, design=design, folds=folds)
            if cert.certified or k == options.max_rounds - 1:
                break
            added = [c.point for c in [cert.nominal, *cert.corners] if not c.ok(options.tolerance)]
            added = [p for p in added[: options.add_per_round] if p not in design]
            if not added:  # only unstable steady states left: no tuning fixes those
                break
        design = design + [p for p in added if p not in design]
    else:
        cert = certify(problem, d.gains, options, rounds=rounds, design=design, folds=folds)
    gains, cert = finish(problem, d.gains, options, cert, rounds=rounds, design=design)
    cert.seconds = time.perf_counter() - t0
    if gains is not d.gains:  # backed off: the MIGO metrics belong to other gains
        d = PIDesign(gains, d.method, None, (), {**d.info, "backoff": cert.backoff})
    return d, cert
