"""The steps of the switching-OCP pipeline, each a small function on one :class:`OcpSetup`.

1. :func:`reference_schedules`: the thesis's 100 ms alternation and the few-switch
   sequential schedule with the velocity PI, and the conventional circuit, on the full model;
2. :func:`solve_relaxation`: the relaxed NLP raced from the reference schedules;
3. :func:`round_relaxation`: sum-up rounding and the CIA branch and bound;
4. :func:`~iehec_ocp.ocp.fixed_mode_steps.solve_slot_grid`,
   :func:`~iehec_ocp.ocp.fixed_mode_steps.solve_fixed_modes`,
   :func:`~iehec_ocp.ocp.fixed_mode_steps.search_switches` (:mod:`iehec_ocp.ocp.fixed_mode_steps`): the
   fixed-mode re-solves (beside the switching-time one the relaxation from the integer point);
5. :func:`verify_and_correct`: the schedule on the full model, corrected where it misses a target.

Where the replay breaks the tip-speed limit, the switching times are re-solved with a lower limit
(:func:`~iehec_ocp.ocp.fixed_mode_steps.back_off_tip_speed`).  With ``[solver] integer_stage = "profile"``
steps 3-5 are replaced by :func:`solve_profiles` (the smooth-profile shooting on the full model,
:mod:`iehec_ocp.ocp.profile_shooting`), run beside the relaxation, which is then only reported
(:func:`profile_integer` wraps its schedule); with ``"auto"`` that is done where steps 3-5 fail.

:class:`~iehec_ocp.ocp.ocp.Ocp` runs them in order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from iehec_ocp.control.gains import PIGains
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology
from iehec_ocp.ocp.baselines import ConventionalRun, conventional_baseline, sequential_baseline, thesis_baseline
from iehec_ocp.ocp.cia import cia_branch_and_bound, cia_objective, sum_up_rounding
from iehec_ocp.ocp.correction import TargetCorrection, correct_targets
from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE, fixed_mode_solve
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.nlp import TranscribedNlp, Transcription
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.parallel import available_workers, race
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.profile_layout import profile_layout
from iehec_ocp.ocp.profile_shooting import PROFILE_BUDGET, ProfileResult, shoot_profiles
from iehec_ocp.ocp.signals import cylinder_positions
from iehec_ocp.ocp.verification import Verification, modes_to_schedule, verify_schedule
from iehec_ocp.ocp.warm_start import smooth_motion_guess
from iehec_ocp.simulation.simulator import SimulationError

__all__ = ["OcpError", "OcpSetup", "References", "MAX_CORRECTIONS", "reference_schedules",
           "reference_guess", "smooth_guess", "solve_relaxation", "round_relaxation", "verify_and_correct",
           "solve_profiles", "profile_integer"]

#: Newton steps of the full-model target correction (:func:`~iehec_ocp.ocp.correction.correct_targets`).
MAX_CORRECTIONS = 3


class OcpError(RuntimeError):
    """The OCP is infeasible or the solver failed; the message says which target or constraint."""


@dataclass
class OcpSetup:
    """One problem on one plant, ready to solve: everything the steps share.

    Attributes
    ----------
    plant : SystemModel
        The full model (valve dynamics): references, verification.
    problem : OcpProblem
        As given (full tolerances: verification).
    tight : OcpProblem
        The optimiser's problem: ``TOLERANCE_SHARE`` of each tolerance (the rest absorbs the
        full-model mismatch).
    params, x0 : ndarray
        Parameter vector and initial state of ``plant``.
    topology : IehecTopology
        The IEHEC roles at ``params``.
    modes : tuple of Mode
    model : SystemModel
        The optimiser model (quasi-static valves); ``x0_model`` its initial state.
    x0_model : numpy.ndarray
        Initial state of ``model``.
    transcription : Transcription
    gains : PIGains
        Velocity-PI gains of the reference schedules.
    conventional : SystemModel or None
        The valve-controlled baseline circuit.
    quick : bool
        Looser solver settings.
    hessian : str or None
        ``"limited-memory"`` or ``"exact"`` (None: the problem's).
    print_level : int
        IPOPT print level.
    log : callable
        Progress messages.
    """

    plant: SystemModel
    problem: OcpProblem
    tight: OcpProblem
    params: np.ndarray
    x0: np.ndarray
    topology: IehecTopology
    modes: tuple[Mode, ...]
    model: SystemModel
    x0_model: np.ndarray
    transcription: Transcription
    gains: PIGains
    conventional: SystemModel | None = None
    quick: bool = False
    hessian: str | None = None
    print_level: int = 0
    log: Callable[[str], None] = print

    @property
    def max_iter(self) -> int | None:
        """IPOPT iteration limit of the relaxation (None: the problem's)."""
        return min(self.problem.max_iter, 150) if self.quick else None

    def fixed_mode(self, model: SystemModel, x0: np.ndarray, slot_modes, warm: NlpResult,
                   **kw) -> tuple[NlpResult, TranscribedNlp]:
        """:func:`~iehec_ocp.ocp.fixed_mode.fixed_mode_solve` with this setup's problem and settings.

        Parameters
        ----------
        model : SystemModel
            Model to solve on (optimiser model, or the plant with valve dynamics).
        x0 : numpy.ndarray
            Initial state of ``model``.
        slot_modes : array_like of int
            The fixed mode sequence.
        warm : NlpResult
            A previous solution seeding the guess.
        **kw
            Further options of :func:`~iehec_ocp.ocp.fixed_mode.fixed_mode_solve`.

        Returns
        -------
        result : NlpResult
            The solution.
        nlp : TranscribedNlp
            The NLP it solved.
        """
        return fixed_mode_solve(model, self.tight, self.modes, self.params, x0, slot_modes, warm,
                                hessian=self.hessian, quick=self.quick, print_level=self.print_level,
                                transcription=self.transcription, **kw)


@dataclass
class References:
    """The reference schedules on the full model.

    Attributes
    ----------
    thesis : Verification
        The thesis's alternation with the velocity PI.
    thesis_schedule : Schedule
        Its schedule.
    sequential : Verification
        The few-switch sequential schedule with the velocity PI.
    conventional : ConventionalRun or None
        The valve-controlled circuit on the same cycle.
    """

    thesis: Verification
    thesis_schedule: Schedule
    sequential: Verification
    conventional: ConventionalRun | None


def _errors(errors: dict, digits: int = 1) -> str:
    return ", ".join(f"{k} {e * 1e3:+.{digits}f}" for k, e in errors.items())


def reference_schedules(s: OcpSetup) -> References:
    """The thesis and sequential schedules with the velocity PI, and the conventional circuit.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.

    Returns
    -------
    References
        The reference runs.
    """
    s.log(f"[1/5] reference schedules (velocity PI) on the full model, {s.problem.horizon:g} s ...")
    try:
        thesis, thesis_sched = thesis_baseline(s.plant, s.problem, s.x0, s.params, gains=s.gains)
        sequential, _ = sequential_baseline(s.plant, s.problem, s.x0, s.params, gains=s.gains)
        conventional = None
        if s.conventional is not None:
            starts = cylinder_positions(s.plant, s.topology, s.x0, s.params)
            conventional = conventional_baseline(s.problem, s.conventional, starts)
    except SimulationError as exc:
        raise OcpError(f"a reference schedule simulation failed: {exc}") from None
    for label, ref in (("thesis 100 ms alternation", thesis), ("sequential (few switches)", sequential)):
        s.log(f"      {label}: IEHEC {ref.energy_iehec / 1e3:.3f} kJ; target errors (mm) {_errors(ref.target_errors)}")
    if conventional is not None:
        s.log(f"      conventional circuit (position loop): electric {conventional.energy / 1e3:.3f} kJ; target "
              f"errors (mm) {_errors(conventional.target_errors)}")
    return References(thesis, thesis_sched, sequential, conventional)


def reference_guess(nlp: TranscribedNlp, base: Verification, modes: tuple[Mode, ...], pump: str) -> np.ndarray:
    """Primal guess from a simulated reference run (full model -> optimiser model states).

    The mean speed reference per slot and the share of each mode's valve commands.

    Parameters
    ----------
    nlp : TranscribedNlp
        The NLP to seed.
    base : Verification
        The reference run.
    modes : tuple of Mode
        The modes.
    pump : str
        Name of the IEHEC pump component.

    Returns
    -------
    numpy.ndarray
        The primal vector.
    """
    r = base.result
    x = r.x[:, nlp.model.metadata["kept_states"]]
    N, slot = nlp.N, nlp.problem.slot
    om = np.zeros(N)
    w = np.zeros((N, len(modes)))
    om_name = "pi.omega_ref" if "pi.omega_ref" in r.system.output_index else f"{pump}.omega_in"
    omr = r[om_name]
    U = {n: r.system.input(n) for n in modes[0].commands}
    for i in range(N):
        m = (r.t > i * slot - 1e-9) & (r.t <= (i + 1) * slot + 1e-9)
        om[i] = float(np.mean(omr[m]))
        for k in np.flatnonzero(m):
            best = min(range(len(modes)), key=lambda j: sum(abs(r.u[k, U[n]] - modes[j].commands[n]) for n in U))
            w[i, best] += 1
        w[i] /= max(w[i].sum(), 1)
    return nlp.guess(r.t, x, om, weights=w)


def smooth_guess(s: OcpSetup, nlp: TranscribedNlp) -> np.ndarray:
    """Primal guess of the calm quasi-static trajectory (:func:`~iehec_ocp.ocp.warm_start.smooth_motion_guess`).

    Parameters
    ----------
    s : OcpSetup
        The problem's setup.
    nlp : TranscribedNlp
        The relaxed NLP the guess is for.

    Returns
    -------
    ndarray
        Its primal vector.
    """
    t, x, om, w = smooth_motion_guess(s.model, s.topology, s.tight, s.modes, s.params, s.x0_model, p_max=nlp.p_max)
    return nlp.guess(t, x, om, weights=w)


def solve_relaxation(s: OcpSetup, refs: References, *, required: bool = True,
                     wall_limit: float | None = None) -> tuple[NlpResult, TranscribedNlp]:
    """The relaxed NLP from every warm start of ``problem.starts`` at once; the best local optimum.

    The relaxation has the fixed-mode problems' targets (``TOLERANCE_SHARE`` of each tolerance), so
    that it bounds them: measured on the asymmetric cycle, a relaxation with the full tolerances sat
    7 % below the integer solution of the same mode sequence, all of it from stopping 2.5 mm short
    of the targets.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    refs : References
        The reference runs (warm starts).
    required : bool
        Raise :class:`OcpError` when no start converges (else log it and return the best iterate:
        the profile stage does not build on the relaxation, which is then only reported).
    wall_limit : float, optional
        IPOPT's wall-time limit per start [s].

    Returns
    -------
    relaxed : NlpResult
        The best relaxed optimum.
    nlp : TranscribedNlp
        The relaxed NLP.
    """
    prob = s.problem
    nlp = s.transcription.build(s.model, s.tight, s.modes, s.params, s.x0_model)
    if wall_limit is not None:
        nlp.ipopt_options["max_wall_time"] = float(wall_limit)
    bases = {"thesis": refs.thesis, "sequential": refs.sequential}
    guesses = [smooth_guess(s, nlp) if name == "smooth" else reference_guess(nlp, bases[name], s.modes, s.topology.pump)
               for name in prob.starts]
    s.log(f"[2/5] relaxed OCP: {nlp.nlp['x'].numel()} variables, {nlp.nlp['g'].numel()} constraints "
          f"({s.transcription.describe()}, {s.hessian or prob.hessian} Hessian), built in {nlp.build_wall:.2f} s; "
          f"warm starts {', '.join(prob.starts)} (on {min(available_workers(), len(guesses))} processes)")
    raced = race([partial(nlp.solve, g, hessian=s.hessian, print_level=s.print_level, max_iter=s.max_iter)
                  for g in guesses], done=lambda r: r.success)
    for name, r in zip(prob.starts, raced, strict=True):
        if r is None:
            s.log(f"      from the {name} schedule: stopped (another start had converged)")
        else:
            s.log(f"      from the {name} schedule: {r.status}, {r.iterations} iterations, {r.wall:.2f} s; energy "
                  f"{r.energy / 1e3:.3f} kJ")
    starts = [r for r in raced if r is not None]
    solved = [r for r in starts if r.success]
    relaxed = min(solved, key=lambda r: r.energy) if solved else starts[0]  # non-convex: the best local optimum
    if not solved and required and (s.hessian or prob.hessian) == "limited-memory" and relaxed.primal is not None:
        # measured on the crane tip path (another machine's BLAS): L-BFGS stopped at 800 iterations with a defect
        # of 2.3; the exact Hessian from its last iterate converged in 297 iterations (28 s), from the start in 131
        again = nlp.solve(relaxed.primal, hessian="exact", print_level=s.print_level, max_iter=s.max_iter)
        s.log(f"      restarted from the last iterate with the exact Hessian: {again.status}, {again.iterations} "
              f"iterations, {again.wall:.2f} s; energy {again.energy / 1e3:.3f} kJ")
        if again.success:
            relaxed = again
    s.log(f"      relaxed optimum {relaxed.energy / 1e3:.3f} kJ (exact rule at the states "
          f"{relaxed.energy_exact / 1e3:.3f} kJ)")
    if not relaxed.success:
        why = f"relaxed problem not solved ({relaxed.status}): {nlp.worst_violation(relaxed)}"
        if required:
            raise OcpError(f"{prob.source}: {why}")
        s.log(f"      {why}; its energy is no lower bound (reported only: the profile stage does not use it)")
    return relaxed, nlp


def round_relaxation(s: OcpSetup, relaxed: NlpResult) -> tuple[np.ndarray, dict]:
    """Sum-up rounding and the exact CIA branch and bound with the dwell time and the switch budget.

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    relaxed : NlpResult
        The relaxed optimum.

    Returns
    -------
    slot_modes : numpy.ndarray of int
        Mode per slot.
    cia : dict
        CIA objectives of sum-up rounding and branch and bound, switches, nodes.
    """
    prob = s.problem
    w = np.clip(relaxed.weights, 0.0, None)
    w = w / w.sum(axis=1, keepdims=True)
    sur = sum_up_rounding(w, prob.slot)
    sur_obj = cia_objective(w, np.eye(len(s.modes))[sur], prob.slot)
    try:
        bnb = cia_branch_and_bound(w, prob.slot, min_dwell=prob.min_dwell or None, max_switches=prob.max_switches,
                                   time_limit=5.0 if s.quick else 20.0)
    except ValueError as exc:
        raise OcpError(f"{prob.source}: no mode sequence meets the dwell / switch constraints: {exc}") from None
    cia = {"sur": sur_obj, "bnb": bnb.objective, "method": bnb.method, "optimal": bnb.optimal,
           "switches": bnb.n_switches, "nodes": bnb.nodes, "sur_switches": int(np.sum(np.diff(sur) != 0))}
    s.log(f"[3/5] CIA: sum-up rounding {sur_obj:.3g} s ({cia['sur_switches']} switches), branch and bound "
          f"{bnb.objective:.3g} s ({bnb.n_switches} switches, {bnb.method}, optimal={bnb.optimal})")
    return np.asarray(bnb.modes, int), cia


def verify_and_correct(s: OcpSetup, slot_modes: np.ndarray, integer: NlpResult,
                       p_max: float) -> tuple[Verification, TargetCorrection | None, np.ndarray]:
    """Replay the schedule on the full model; correct the speeds where it misses a target.

    Where it misses a target, shoot on the full model with one speed factor per target (measured: re-solving the NLP
    with shifted targets failed to converge).

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    slot_modes : numpy.ndarray
        Mode per slot.
    integer : NlpResult
        The fixed-mode solution.
    p_max : float
        Upper pressure bound [Pa].

    Returns
    -------
    verification : Verification
        The final schedule on the full model.
    correction : TargetCorrection or None
        The correction, None if not needed.
    omega_ref : numpy.ndarray
        The final shaft-speed references per slot [rad/s].
    """

    def verify(omega: np.ndarray) -> Verification:
        sched = modes_to_schedule(s.modes, slot_modes, integer.slot_lengths, omega, s.topology.pump)
        return verify_schedule(s.plant, s.problem, sched, s.x0, s.params, p_max=p_max)

    def report(ver: Verification) -> str:
        return (f"IEHEC {ver.energy_iehec / 1e3:.3f} kJ, targets " + ("met" if ver.targets_met else "MISSED")
                + f" ({', '.join(f'{k} {e * 1e3:+.2f} mm' for k, e in ver.target_errors.items())})")

    ver = verify(integer.omega_ref)
    s.log(f"[5/5] verified on the full model: {report(ver)}")
    if ver.targets_met:
        return ver, None, integer.omega_ref
    try:
        corr = correct_targets(s.problem, s.modes, slot_modes, integer.slot_lengths, integer.omega_ref, verify,
                               n_max=s.topology.n_max, share=TOLERANCE_SHARE, max_steps=MAX_CORRECTIONS, first=ver,
                               log=s.log)
    except SimulationError as exc:  # a trial left the model's validity (e.g. a boom driven into its end stop)
        s.log(f"      full-model correction stopped, a trial simulation failed: {exc}; the uncorrected "
              "schedule is reported")
        return ver, None, integer.omega_ref
    s.log(f"      corrected on the full model ({corr.simulations} simulations): {report(corr.verification)}")
    return corr.verification, corr, corr.omega_ref


def solve_profiles(s: OcpSetup, p_max: float, *, parallel: bool = True,
                   time_budget: float = PROFILE_BUDGET) -> ProfileResult:
    """The smooth-profile shooting on the full model (:mod:`iehec_ocp.ocp.profile_shooting`).

    Parameters
    ----------
    s : OcpSetup
        The problem, plant, models and settings the pipeline steps share.
    p_max : float
        Upper pressure bound [Pa].
    parallel : bool
        Spread each gradient's runs over the cores (False while the relaxation runs beside it).
    time_budget : float
        Wall time after which no new iteration starts [s].

    Returns
    -------
    ProfileResult
        The best accepted schedule (plain data).
    """
    layout, shares = profile_layout(s.model, s.topology, s.problem, s.modes, s.params, s.x0_model)
    names = " / ".join(st.cylinder or "none" for st in layout.stages)
    s.log(f"[4/5] smooth-profile shooting on the full model: stages {names}, {layout.n_vars} variables")

    def verify(slot_modes: np.ndarray, slot_lengths: np.ndarray, omega_ref: np.ndarray) -> Verification:
        sched = modes_to_schedule(s.modes, slot_modes, slot_lengths, omega_ref, s.topology.pump)
        return verify_schedule(s.plant, s.problem, sched, s.x0, s.params, p_max=p_max)

    res = shoot_profiles(layout, shares, s.problem, verify, p_max=p_max, parallel=parallel, time_budget=time_budget,
                         log=s.log)
    s.log(f"      profile shooting: {res.message}; {res.iterations} iterations, {res.simulations} full-model runs, "
          f"{res.wall:.1f} s; " + (f"accepted {res.energy / 1e3:.3f} kJ" if res.accepted else "no accepted schedule"))
    return res


def profile_integer(s: OcpSetup, res: ProfileResult, ver: Verification) -> NlpResult:
    """The profile schedule as the pipeline's integer solution (energies of the full model).

    Parameters
    ----------
    s : OcpSetup
        The problem's setup.
    res : ProfileResult
        The profile shooting's result.
    ver : Verification
        Its replay on the full model.

    Returns
    -------
    NlpResult
        Modes one-hot, the slot lengths and speeds of the profile, the trajectory of the replay on
        the optimiser model's states.
    """
    r = ver.result
    x = r.x[:, s.model.metadata["kept_states"]]
    weights = np.eye(len(s.modes))[res.slot_modes]
    return NlpResult(res.accepted, f"profile shooting: {res.message}", ver.energy_iehec, ver.energy_iehec, 0.0,
                     weights, res.omega_ref, res.slot_lengths, r.t, x, res.iterations, res.wall, 0.0, {})
