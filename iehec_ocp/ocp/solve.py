"""Relax -> round (CIA) -> fixed-mode re-solve -> verify and correct: the switching-OCP pipeline on a
problem file's models (:func:`solve_problem`, a convenience over :class:`~iehec_ocp.ocp.ocp.Ocp`).

1. *Reference schedules* (:mod:`~iehec_ocp.ocp.baselines`), simulated on the
   full model: the thesis's 100 ms alternation and a few-switch sequential
   schedule, both with the velocity PI, and the conventional valve-controlled
   circuit on the same cycle.
2. *Relaxation*: the partially outer-convexified OCP (a
   :class:`~iehec_ocp.ocp.nlp.Transcription`: Radau collocation or multiple
   shooting) on the quasi-static valve model, raced from the two reference
   schedules on two cores (:func:`~iehec_ocp.ocp.parallel.race`); the best
   local optimum is kept.
3. *Rounding*: sum-up rounding and the exact CIA branch and bound with the
   minimum dwell time and the switch budget.
4. *Fixed-mode re-solves*: shaft speed on the slot grid, then shaft speed and
   switching times (stage durations) for the rounded mode sequence; beside
   the latter the relaxation is re-solved from the integer point.
5. *Verification*: the schedule (``iehec.omega_ref`` and the valve commands)
   is replayed open loop by the simulator on the full nonlinear model; where
   a target is missed, the stage speeds are corrected on the full model
   (:mod:`~iehec_ocp.ocp.correction`).  Target errors, constraint violations
   and the energy drawn are reported.
"""

from __future__ import annotations

from collections.abc import Callable

from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.nlp import Transcription
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import OcpError
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.solution import OcpSolution

__all__ = ["OcpError", "OcpSolution", "solve_problem"]


def solve_problem(problem: OcpProblem, *, quick: bool = False, log: Callable[[str], None] = print,
                  hessian: str | None = None, print_level: int = 0,
                  transcription: Transcription | None = None) -> OcpSolution:
    """Run the whole pipeline on one problem, its models read from its model files.

    The files are ``problem.model`` and ``problem.conventional_model``.

    Parameters
    ----------
    problem : OcpProblem
        The problem (see :func:`~iehec_ocp.ocp.problem.load_problem`).
    quick : bool
        Looser solver settings (for tests and smoke runs).
    log : callable
        Progress messages.
    hessian : {"limited-memory", "exact"}, optional
        Overrides the problem's setting.
    print_level : int
        IPOPT print level (5: one line per iteration, every 10th printed).
    transcription : Transcription, optional
        See :class:`~iehec_ocp.ocp.ocp.Ocp`.

    Returns
    -------
    OcpSolution
        The solution (see :class:`~iehec_ocp.ocp.ocp.Ocp`).

    Raises
    ------
    ProblemError
        A target beyond the stroke, too little time at n_max, bad names.
    OcpError
        IPOPT found the relaxed or the fixed-mode problem infeasible or failed
        (the message names the most violated target or constraint).
    """
    plant = load_model(problem.model).system
    conventional = load_model(problem.conventional_model).system if problem.conventional_model is not None else None
    ocp = Ocp(plant, problem, transcription=transcription, conventional=conventional)
    return ocp.solve(quick=quick, log=log, print_level=print_level, hessian=hessian)
