"""Fixed-mode re-solves: shaft speed (and switching times) for a given mode sequence, and a local
search over neighbouring sequences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.ocp.collocation import Collocation
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.nlp import TranscribedNlp, Transcription
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.problem import OcpProblem, Target
from iehec_ocp.ocp.verification import modes_to_schedule
from iehec_ocp.simulation.simulator import SimulationError, Simulator

__all__ = ["TOLERANCE_SHARE", "tightened", "fixed_mode_solve", "admissible", "switch_search", "neighbours"]

#: Share of each target tolerance the optimiser may use (the rest absorbs the full-model mismatch).
TOLERANCE_SHARE = 0.5


def tightened(problem: OcpProblem, share: float) -> OcpProblem:
    """The problem with every target tolerance scaled by ``share`` (the optimiser's targets).

    Parameters
    ----------
    problem : OcpProblem
        The problem.
    share : float
        Factor on every target tolerance, in (0, 1].

    Returns
    -------
    OcpProblem
        A copy with the tightened tolerances.
    """
    return replace(problem, targets=tuple(Target(t.cylinder, t.time, t.position, t.tolerance * share)
                                          for t in problem.targets))


def _stage_durations(nlp: TranscribedNlp, res: NlpResult) -> np.ndarray | None:
    if not nlp.switching_times:
        return None
    return np.array([float(np.sum(res.slot_lengths[slots])) for _, slots in nlp.stages])


def fixed_mode_solve(model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                     x0: np.ndarray, slot_modes, warm: NlpResult, *, hessian: str | None = None,
                     quick: bool = False, switching_times: bool = True, print_level: int = 0,
                     simulate_guess: bool = True, ipopt_options: dict | None = None,
                     transcription: Transcription | None = None) -> tuple[NlpResult, TranscribedNlp]:
    """Shaft speed and switching times for a fixed mode sequence.

    The initial guess is a simulation of the mode sequence with the shaft-speed
    references of ``warm`` on the optimiser model itself (a consistent
    trajectory: collocation from a plain or inconsistent guess converges badly
    on this circuit); with ``simulate_guess=False`` it is ``warm``'s trajectory.

    Parameters
    ----------
    model : SystemModel
        Optimiser model.
    problem : OcpProblem
        The (tightened) problem.
    modes : tuple of Mode
        The modes.
    params : numpy.ndarray
        Parameter vector of ``model``.
    x0 : numpy.ndarray
        Initial state (SI, ``model`` order).
    slot_modes : array_like of int
        The fixed mode sequence, one per slot.
    warm : NlpResult
        A previous solution: its shaft-speed references seed the guess.
    hessian : str, optional
        ``"limited-memory"`` or ``"exact"`` (default: the problem's).
    quick : bool, optional
        Looser solver settings.
    switching_times : bool, optional
        Optimise the stage durations (else the slot grid).
    print_level : int, optional
        IPOPT print level.
    simulate_guess : bool, optional
        Guess from a simulation of the sequence (else ``warm``'s trajectory).
    ipopt_options : dict, optional
        Extra IPOPT options.
    transcription : Transcription, optional
        Default: :meth:`Collocation.from_problem <iehec_ocp.ocp.collocation.Collocation.from_problem>`.

    Returns
    -------
    result : NlpResult
        The solution.
    nlp : TranscribedNlp
        The NLP it solved.
    """
    strategy = transcription or Collocation.from_problem(problem)
    nlp = strategy.build(model, problem, modes, params, x0, fixed_modes=slot_modes, switching_times=switching_times)
    nlp.ipopt_options.update(ipopt_options or {})
    t_w, x_w = warm.t, warm.x
    if simulate_guess:
        sched = modes_to_schedule(modes, slot_modes, warm.slot_lengths, warm.omega_ref)
        try:
            sim = Simulator(model, rtol=1e-4, atol=1e-4, dt_out=5e-3).run(sched, float(np.sum(warm.slot_lengths)),
                                                                          x0=x0, params=params)
            t_w, x_w = sim.t, sim.x
        except SimulationError:
            pass
    g = nlp.guess(t_w, x_w, warm.omega_ref, stage_durations=_stage_durations(nlp, warm))
    res = nlp.solve(g, hessian=hessian, print_level=print_level,
                    max_iter=min(problem.max_iter, 150) if quick else None)
    return res, nlp


def admissible(problem: OcpProblem, modes: tuple[Mode, ...], seq) -> bool:
    """Whether a mode sequence meets the dwell time, the switch budget and connects every target cylinder.

    The dwell time is asked of every run but the last.

    Parameters
    ----------
    problem : OcpProblem
        Dwell time, switch budget and targets.
    modes : tuple of Mode
        The modes.
    seq : array_like of int
        Mode per slot.

    Returns
    -------
    bool
        True when admissible.
    """
    seq = np.asarray(seq, int)
    switches = np.flatnonzero(np.diff(seq) != 0) + 1
    if problem.max_switches is not None and switches.size > problem.max_switches:
        return False
    starts = np.concatenate([[0], switches])
    lengths = np.diff(np.append(starts, seq.size)) * problem.slot
    if lengths.size > 1 and np.any(lengths[:-1] < problem.min_dwell - 1e-9 * problem.slot):
        return False
    used = {modes[k].cylinder for k in seq}
    return {t.cylinder for t in problem.targets} <= used


def switch_search(model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                  x0: np.ndarray, seq, best: NlpResult, nlp: TranscribedNlp, *, budget: int, quick: bool = False,
                  hessian: str | None = None, print_level: int = 0, transcription: Transcription | None = None):
    """Local search over the rounded sequence, re-solving each neighbour with the fixed-mode problem.

    Neighbours (:func:`neighbours`): one switch moved by one slot either way, two adjacent
    runs swapped (their lengths kept), or the first or last slot given another mode (a new
    one-slot run: the only move that adds a switch, so that a rounding without switches can
    still reach a sequence with one).  Best-first: the best evaluated sequence not yet
    expanded is expanded next, until ``budget`` fixed-mode re-solves are used; only
    admissible sequences (:func:`admissible`) are tried.

    Parameters
    ----------
    model : SystemModel
        Optimiser model.
    problem : OcpProblem
        The (tightened) problem.
    modes : tuple of Mode
        The modes.
    params : numpy.ndarray
        Parameter vector of ``model``.
    x0 : numpy.ndarray
        Initial state (SI, ``model`` order).
    seq : numpy.ndarray of int
        The rounded sequence, one mode per slot.
    best : NlpResult
        Its fixed-mode solution.
    nlp : TranscribedNlp
        The NLP of that solution.
    budget : int
        Number of fixed-mode re-solves allowed.
    quick : bool, optional
        Looser solver settings.
    hessian : str, optional
        ``"limited-memory"`` or ``"exact"`` (default: the problem's).
    print_level : int, optional
        IPOPT print level.
    transcription : Transcription, optional
        Default: the problem's collocation.

    Returns
    -------
    seq : numpy.ndarray
        The best sequence found.
    result : NlpResult
        Its fixed-mode solution.
    nlp : TranscribedNlp
        The NLP of that solution.
    tried : int
        Number of re-solves used.
    """
    seq = np.asarray(seq, int).copy()
    seen = {tuple(seq)}
    tried = 0
    frontier = [(best.energy, tuple(seq), best, nlp)]
    expanded: set[tuple] = set()
    while tried < budget:
        open_ = [f for f in frontier if f[1] not in expanded]
        if not open_:
            break
        _, key0, res0, _ = min(open_, key=lambda f: f[0])
        expanded.add(key0)
        for cand in neighbours(np.array(key0), len(modes)):
            key = tuple(cand)
            if key in seen or not admissible(problem, modes, cand):
                continue
            seen.add(key)
            if tried >= budget:
                break
            tried += 1
            res, cnlp = fixed_mode_solve(model, problem, modes, params, x0, cand, res0, quick=quick,
                                         hessian=hessian, print_level=print_level, transcription=transcription)
            if res.success:
                frontier.append((res.energy, key, res, cnlp))
    _, key, best, nlp = min(frontier, key=lambda f: f[0])
    return np.array(key), best, nlp, tried


def neighbours(seq: np.ndarray, n_modes: int | None = None) -> list[np.ndarray]:
    """Sequences with one switch moved by one slot, two adjacent runs swapped, or an end slot changed.

    Parameters
    ----------
    seq : numpy.ndarray
        Mode per slot.
    n_modes : int, optional
        Number of modes.  When given, the first and the last slot are also given each other mode
        (a new one-slot run at either end of the horizon, one more switch).  Measured on the tiny
        crane problem: the rounding has no switch (tilt x4, 115.6 J) and the best sequence, lift
        first for two slots (89.3 J), is two such moves away.

    Returns
    -------
    list of numpy.ndarray
        The neighbouring sequences.
    """
    out = []
    for i in np.flatnonzero(np.diff(seq) != 0) + 1:
        a = i - 1
        while a > 0 and seq[a - 1] == seq[i - 1]:
            a -= 1
        b = i
        while b < seq.size and seq[b] == seq[i]:
            b += 1
        out += [np.concatenate([seq[:i], [seq[i - 1]], seq[i + 1:]]),
                np.concatenate([seq[:i - 1], [seq[i]], seq[i:]]),
                np.concatenate([seq[:a], seq[i:b], seq[a:i], seq[b:]])]
    for end in sorted({0, seq.size - 1}) if n_modes else ():
        for m in range(n_modes):
            if m != seq[end]:
                cand = seq.copy()
                cand[end] = m
                out.append(cand)
    return out
