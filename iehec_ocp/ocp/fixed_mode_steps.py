"""Step 4 of the switching-OCP pipeline: the fixed-mode re-solves of the rounded mode sequence.

:func:`solve_slot_grid` solves the shaft speed on the slot grid for the rounded modes;
:func:`solve_fixed_modes` optimises the switching times (then on the valve-state model when the
problem asks) and, beside it, re-solves the relaxation from the integer point;
:func:`search_switches` re-solves neighbouring sequences; :func:`back_off_tip_speed` lowers the tip-speed row
until the full model keeps the limit.  Each step is a small function on one
:class:`~iehec_ocp.ocp.pipeline.OcpSetup`; the other steps are in :mod:`iehec_ocp.ocp.pipeline`,
and :class:`~iehec_ocp.ocp.ocp.Ocp` runs them in order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.ocp.fixed_mode import switch_search
from iehec_ocp.ocp.models import optimiser_model
from iehec_ocp.ocp.nlp import TranscribedNlp
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.parallel import run_parallel
from iehec_ocp.ocp.pipeline import OcpError, OcpSetup
from iehec_ocp.ocp.verification import Verification, path_limit_slacks

__all__ = ["FixedModeOutcome", "solve_slot_grid", "solve_fixed_modes", "search_switches", "back_off_tip_speed",
           "BACK_OFF_ROUNDS"]


def solve_slot_grid(s: OcpSetup, slot_modes: np.ndarray, relaxed: NlpResult,
                    cia: dict) -> tuple[NlpResult, TranscribedNlp]:
    """The shaft speed on the slot grid for the rounded modes.

    Initial guess: the relaxed trajectory itself when the rounding hardly changes the modes, else a
    simulation of the rounded modes (a consistent trajectory; measured: from the relaxed trajectory
    with a CIA deviation of one slot the re-solve did not converge, from the simulation it did); the
    other one if that fails.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    slot_modes : numpy.ndarray
        Rounded mode per slot.
    relaxed : NlpResult
        The relaxed optimum.
    cia : dict
        The rounding's figures.

    Returns
    -------
    grid : NlpResult
        The fixed-mode solution on the slot grid.
    grid_nlp : TranscribedNlp
        Its NLP.
    """
    close = cia["bnb"] <= 0.25 * s.problem.slot
    grid, grid_nlp = s.fixed_mode(s.model, s.x0_model, slot_modes, relaxed, switching_times=False,
                                  simulate_guess=not close, ipopt_options={"mu_init": 1e-3} if close else None)
    if not grid.success:
        retry, retry_nlp = s.fixed_mode(s.model, s.x0_model, slot_modes, relaxed, switching_times=False,
                                        simulate_guess=close)
        s.log(f"      slot grid {grid.status}; retried from the " + ("simulation" if close else "relaxed trajectory")
              + f": {retry.status}, {retry.iterations} iterations")
        if retry.success or retry.violation.get("dynamics", 1.0) < grid.violation.get("dynamics", 1.0):
            grid, grid_nlp = retry, retry_nlp
    s.log(f"[4/5] fixed modes on the slot grid (shaft speed only): {grid.status}, {grid.iterations} iterations, "
          f"{grid.wall:.2f} s; energy {grid.energy / 1e3:.3f} kJ")
    return grid, grid_nlp


@dataclass
class FixedModeOutcome:
    """The final fixed-mode solution and the model it was solved on.

    Attributes
    ----------
    model : SystemModel
        The model of the final solve.
    x0 : numpy.ndarray
        Its initial state.
    integer : NlpResult
        The final fixed-mode solution.
    nlp : TranscribedNlp
        Its NLP.
    relaxed : NlpResult
        The relaxed optimum (the better one of the two solves).
    valve_dynamics : bool
        True when ``model`` keeps the valve dynamics.
    """

    model: SystemModel
    x0: np.ndarray
    integer: NlpResult
    nlp: TranscribedNlp
    relaxed: NlpResult
    #: solved on the plant itself (valve signal states), not on the quasi-static model
    valve_dynamics: bool = False


def _switching_times(s: OcpSetup, slot_modes, grid: NlpResult, grid_nlp: TranscribedNlp, relaxed: NlpResult):
    """Switching times from the slot grid (then on the valve-state model when asked), in this process."""
    warm = grid if grid.success else relaxed
    res_s, nlp_s = s.fixed_mode(s.model, s.x0_model, slot_modes, warm,
                                simulate_guess=not warm.success or warm is relaxed)
    s.log(f"      switching-time optimisation (shaft speed + {len(nlp_s.stages)} stage durations): "
          f"{res_s.status}, {res_s.iterations} iterations, {res_s.wall:.2f} s; energy {res_s.energy / 1e3:.3f} kJ")
    if s.problem.valve_dynamics and res_s.success:
        # once more on the model with the valve signal states, from a simulation of that schedule on it
        # (a consistent initial trajectory); the quasi-static result stays if this one fails
        fine = optimiser_model(s.plant, s.topology, valve_dynamics=True)
        res_f, nlp_f = s.fixed_mode(fine, s.x0, slot_modes, res_s)
        s.log(f"      switching-time optimisation with valve dynamics: {res_f.status}, {res_f.iterations} "
              f"iterations, {res_f.wall:.2f} s; energy {res_f.energy / 1e3:.3f} kJ")
        if res_f.success:
            return fine, s.x0, res_f, nlp_f, res_f, nlp_f
    return s.model, s.x0_model, grid, grid_nlp, res_s, nlp_s


def solve_fixed_modes(s: OcpSetup, slot_modes: np.ndarray, grid: NlpResult, grid_nlp: TranscribedNlp,
                      relaxed: NlpResult, relaxed_nlp: TranscribedNlp) -> FixedModeOutcome:
    """Switching-time optimisation of the rounded sequence; beside it, the relaxation from the integer point.

    The relaxation is non-convex: its local optimum can lie above an integer point, so it is re-solved
    from the integer point on the grid and the better one kept.  Measured: re-solving it from the
    switching-time solution averaged onto the grid took 450-780 iterations and still ended above that
    solution, so that is not done.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    slot_modes : numpy.ndarray
        Rounded mode per slot.
    grid : NlpResult
        The fixed-mode solution on the slot grid.
    grid_nlp : TranscribedNlp
        Its NLP.
    relaxed : NlpResult
        The relaxed optimum.
    relaxed_nlp : TranscribedNlp
        The relaxed NLP.

    Returns
    -------
    FixedModeOutcome
        The final solution, its model and the relaxation kept.
    """
    tasks = [partial(_switching_times, s, slot_modes, grid, grid_nlp, relaxed)]
    resolve = grid.success and grid.energy < relaxed.energy
    if resolve:
        tasks.append(partial(relaxed_nlp.solve, relaxed_nlp.guess(grid.t, grid.x, grid.omega_ref,
                                                                  weights=grid.weights),
                             hessian=s.hessian, print_level=s.print_level))
    out = run_parallel(tasks)
    fmodel, fx0, integer, fixed_nlp, res_s, nlp_s = out[0]
    if resolve:
        again = out[1]
        s.log(f"      relaxed re-solved from the integer point: {again.status}, {again.iterations} iterations, "
              f"{again.wall:.2f} s; energy {again.energy / 1e3:.3f} kJ")
        if again.success and again.energy < relaxed.energy:
            relaxed = again
    if res_s.success:
        integer, fixed_nlp = res_s, nlp_s
    elif not integer.success:
        raise OcpError(f"{s.problem.source}: fixed-mode re-solve failed ({res_s.status}): "
                       f"{nlp_s.worst_violation(res_s)}")
    return FixedModeOutcome(fmodel, fx0, integer, fixed_nlp, relaxed, fmodel is not s.model)


def search_switches(s: OcpSetup, slot_modes: np.ndarray, fixed: FixedModeOutcome) -> np.ndarray:
    """Best-first local search over neighbouring sequences (``[solver] switch_search`` re-solves).

    Updates ``fixed`` in place.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    slot_modes : numpy.ndarray
        Rounded mode per slot.
    fixed : FixedModeOutcome
        The fixed-mode outcome, updated with the best sequence's solution.

    Returns
    -------
    numpy.ndarray
        The best sequence found.
    """
    slot_modes, fixed.integer, fixed.nlp, tried = switch_search(
        fixed.model, s.tight, s.modes, s.params, fixed.x0, slot_modes, fixed.integer, fixed.nlp,
        budget=s.problem.switch_search, quick=s.quick, hessian=s.hessian, print_level=s.print_level,
        transcription=s.transcription)
    s.log(f"      switch search: {tried} neighbouring sequences re-solved; energy {fixed.integer.energy / 1e3:.3f} "
          f"kJ, {int(np.sum(np.diff(slot_modes) != 0))} switches")
    return slot_modes


#: Rounds of the tip-speed back-off (:func:`back_off_tip_speed`).
BACK_OFF_ROUNDS = 3


def back_off_tip_speed(s: OcpSetup, slot_modes: np.ndarray, fixed: FixedModeOutcome, ver: Verification,
                       verify: Callable[[NlpResult], tuple]) -> tuple[NlpResult, tuple] | None:
    """Re-solve the switching times with a lower tip-speed row until the full model keeps the limit.

    The optimiser holds ``|tip speed| <= tip_speed_max`` at its collocation points; the full model runs
    faster between them and rings after the switches (measured on the tip path: 0.503 m/s against
    0.4 m/s; with 0.32 m/s in the optimiser still 0.434 m/s).  So each round scales the optimiser's
    limit by ``limit / measured`` (2 % below it), re-solves the switching times of the same sequence
    from the last solution, and verifies it (with the full-model target correction) again.

    Parameters
    ----------
    s : OcpSetup
        The problem's setup (``tight.tip_speed_max`` is the optimiser's limit).
    slot_modes : numpy.ndarray
        The mode sequence.
    fixed : FixedModeOutcome
        The fixed-mode outcome (its model and the solution to start from).
    ver : Verification
        The full-model replay of ``fixed.integer`` (it breaks the tip-speed limit).
    verify : callable
        ``verify(integer) -> (Verification, correction, omega_ref)``: the replay with the correction.

    Returns
    -------
    tuple or None
        ``(integer, verify(integer))`` of the first solution whose replay keeps every limit, or None.
    """
    limit = s.problem.tip_speed_max
    row, warm = s.tight.tip_speed_max, fixed.integer
    for k in range(BACK_OFF_ROUNDS):
        measured = limit - path_limit_slacks(ver.result, ver.result.system, s.problem)["tip speed"]
        row *= 0.98 * limit / measured
        tighter = replace(s, tight=s.tight.with_(tip_speed_max=row))
        res, _ = tighter.fixed_mode(fixed.model, fixed.x0, slot_modes, warm, simulate_guess=False)
        s.log(f"      tip-speed back-off {k + 1}: {measured:.3f} m/s on the full model (limit {limit:g}); "
              f"optimiser row {row:.3f} m/s: {res.status}, {res.iterations} iterations, energy "
              f"{res.energy / 1e3:.3f} kJ")
        if not res.success:
            return None
        warm = res
        out = verify(warm)
        ver = out[0]
        if ver.feasible:
            return warm, out
    return None
