"""The switching OCP as one object: ``Ocp(plant, problem).solve()`` (relax -> round -> fixed-mode
re-solves -> verify and correct, :mod:`~iehec_ocp.ocp.pipeline`).

Example
-------
>>> from iehec_ocp.io.model_file import load_model
>>> from iehec_ocp.ocp.problem import load_problem
>>> from iehec_ocp.ocp.shooting import MultipleShooting
>>> problem = load_problem("design/ocp_tiny.toml")
>>> plant = load_model(problem.model).system
>>> solution = Ocp(plant, problem, transcription=MultipleShooting()).solve()  # doctest: +SKIP
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.baselines import DEFAULT_GAINS
from iehec_ocp.ocp.collocation import Collocation
from iehec_ocp.ocp.feasibility import check_problem_feasibility
from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE, tightened
from iehec_ocp.ocp.fixed_mode_steps import back_off_tip_speed, search_switches, solve_fixed_modes, solve_slot_grid
from iehec_ocp.ocp.initial_rest import holding_state
from iehec_ocp.ocp.models import optimiser_model, relief_setting
from iehec_ocp.ocp.modes import build_modes
from iehec_ocp.ocp.nlp import TranscribedNlp, Transcription
from iehec_ocp.ocp.parallel import available_workers, run_parallel
from iehec_ocp.ocp.pipeline import (
    OcpError,
    OcpSetup,
    References,
    profile_integer,
    reference_schedules,
    round_relaxation,
    solve_profiles,
    solve_relaxation,
    verify_and_correct,
)
from iehec_ocp.ocp.problem import TRANSCRIPTION_NAMES, OcpProblem, ProblemError
from iehec_ocp.ocp.profile_shooting import PROFILE_BUDGET
from iehec_ocp.ocp.shooting import MultipleShooting
from iehec_ocp.ocp.solution import OcpSolution
from iehec_ocp.ocp.tip_targets import resolve_tip_targets
from iehec_ocp.ocp.verification import modes_to_schedule, verify_schedule

__all__ = ["Ocp", "initial_state", "problem_params", "check_joint_limits", "TRANSCRIPTIONS", "transcription_for"]

#: Names of the transcriptions (``[solver] transcription`` of a problem file).
TRANSCRIPTIONS = TRANSCRIPTION_NAMES


def transcription_for(problem: OcpProblem, name: str | None = None) -> Transcription:
    """The transcription of a name: ``"collocation"`` or ``"shooting"``.

    ``"collocation"`` with the problem's ``[solver] degree`` and ``elements_per_slot``, or ``"shooting"``
    (:class:`~iehec_ocp.ocp.shooting.MultipleShooting`, CVODES).

    Parameters
    ----------
    problem : OcpProblem
        The problem (its ``[solver]`` settings).
    name : str, optional
        Transcription name (default: the problem's ``[solver] transcription``).

    Returns
    -------
    Transcription
        The transcription strategy.

    Raises
    ------
    ProblemError
        For another name.
    """
    name = problem.transcription if name is None else name
    if name == "collocation":
        return Collocation.from_problem(problem)
    if name == "shooting":
        return MultipleShooting()
    raise ProblemError(f"{problem.source}: [solver] transcription = {name!r}; allowed: {list(TRANSCRIPTIONS)}")


def problem_params(plant: SystemModel, problem: OcpProblem) -> dict[str, float]:
    """The parameter overrides of a problem.

    ``[params]``, and ``payload_kg`` on every payload parameter of the load's slots (the crane's
    ``load.payload_mass``, each mass of a mass load) that ``[params]`` does not set.

    Parameters
    ----------
    plant : SystemModel
        The full model (its load's slots).
    problem : OcpProblem
        The problem.

    Returns
    -------
    dict
        Parameter name -> value (SI).

    Raises
    ------
    ProblemError
        ``payload_kg`` on a model without a payload parameter.
    """
    out = dict(problem.params)
    if problem.payload is not None:
        load = plant.topology.load if plant.topology is not None else None
        names = sorted({s.payload for s in load.slots if s.payload}) if load is not None else []
        if not names:
            raise ProblemError(f"{problem.source}: [problem] payload_kg: the model {plant.name} has no payload "
                               "parameter")
        out.update({n: float(problem.payload) for n in names if n not in problem.params})
    return out


def check_joint_limits(problem: OcpProblem, plant: SystemModel, x0: np.ndarray) -> None:
    """Check that the initial state lies within the problem's joint limits.

    Parameters
    ----------
    problem : OcpProblem
        The problem (``joint_limits``: cylinder -> angle range [rad]).
    plant : SystemModel
        The full model.
    x0 : ndarray
        Its initial state.

    Raises
    ------
    ProblemError
        Naming the joint, its range and the initial angle.
    """
    load = plant.topology.load if plant.topology is not None else None
    for cyl, (lo, hi) in problem.joint_limits.items():
        if load is None:
            break
        try:
            state = load.slot(plant.topology.iehec.cylinder(cyl).slot).position_state
        except KeyError:
            continue  # an unknown cylinder is named when the NLP is built
        v = float(x0[plant.state(state)])
        if not lo - 1e-9 <= v <= hi + 1e-9:
            raise ProblemError(f"{problem.source}: [constraints.joint_limits_deg] {cyl} = [{np.degrees(lo):g}, "
                               f"{np.degrees(hi):g}] deg: the initial pose has {state} = {np.degrees(v):.2f} deg")


def initial_state(plant: SystemModel, problem: OcpProblem, params: np.ndarray) -> np.ndarray:
    """The plant's initial state with ``problem.initial`` applied.

    State names set the states; a cylinder's position signal (an output of the crane) places that cylinder at rest
    (:meth:`~iehec_ocp.model.system.SystemModel.state_with_positions`).

    Parameters
    ----------
    plant : SystemModel
        The full model.
    problem : OcpProblem
        The problem (its ``[initial]`` table).
    params : numpy.ndarray
        Parameter vector of ``plant``.

    Returns
    -------
    numpy.ndarray
        The initial state (SI, ``plant`` order).
    """
    roles = {c.position: c.name for c in plant.topology.cylinders}
    states = {k: v for k, v in problem.initial.items() if k in plant.state_index or k not in roles}
    positions = {roles[k]: v for k, v in problem.initial.items() if k not in states}
    x0 = plant.state_with(states)
    return plant.state_with_positions(positions, params, base=x0) if positions else x0


def _lap(timings: dict[str, float], name: str, t_start: float) -> float:
    """Record the time since ``t_start`` under ``name``; the time now."""
    timings[name] = time.perf_counter() - t_start
    return time.perf_counter()


class Ocp:
    """The energy-optimal switching OCP of one plant and one problem.

    Parameters
    ----------
    plant : SystemModel
        The open-loop IEHEC circuit (full model, valve signal states): references and verification
        run on it, the optimiser on its quasi-static-valve reduction.
    problem : OcpProblem
        The cycle, constraints and solver settings (``problem.model`` is not read).
    transcription : Transcription, optional
        :class:`~iehec_ocp.ocp.collocation.Collocation` or
        :class:`~iehec_ocp.ocp.shooting.MultipleShooting`; default: collocation with the problem's
        ``[solver] degree`` and ``elements_per_slot`` (:func:`transcription_for`).
    conventional : SystemModel, optional
        The valve-controlled baseline circuit (open loop); without it no conventional reference.
    gains : PIGains, optional
        Velocity-PI gains of the reference schedules (default: the problem's ``[problem] gains`` file,
        else ``design/thesis_pi.toml``).

    Raises
    ------
    ProblemError
        Unknown parameter or state names, a target beyond the stroke or too little time at n_max.
    """

    def __init__(self, plant: SystemModel, problem: OcpProblem, *, transcription: Transcription | None = None,
                 conventional: SystemModel | None = None, gains: PIGains | None = None):
        self.plant, self.conventional = plant, conventional
        self.transcription = transcription if transcription is not None else transcription_for(problem)
        self.gains = gains if gains is not None else load_gains(problem.gains or DEFAULT_GAINS)
        try:
            self.params = plant.params_with(problem_params(plant, problem))
            self.x0 = initial_state(plant, problem, self.params)
        except KeyError as exc:
            raise ProblemError(f"{problem.source}: {exc.args[0]}") from None
        #: the problem with its tip targets resolved into cylinder targets (inverse kinematics)
        self.problem = problem = resolve_tip_targets(problem, plant, self.params)
        self.topology = iehec_topology(plant, self.params)
        if problem.settled:
            try:
                self.x0 = holding_state(plant, self.topology, self.params, self.x0)
            except ValueError as exc:
                raise ProblemError(str(exc), path=problem.source, key="[problem] settled", value=True) from None
        check_problem_feasibility(problem, plant, self.x0, self.params, self.topology)
        check_joint_limits(problem, plant, self.x0)
        self.modes = build_modes(self.topology, problem.valves)
        self.model = optimiser_model(plant, self.topology)  # quasi-static valves: relaxation, first re-solves
        self.x0_model = self.x0[self.model.metadata["kept_states"]]

    def setup(self, *, quick: bool = False, log: Callable[[str], None] = print, print_level: int = 0,
              hessian: str | None = None) -> OcpSetup:
        """What the pipeline steps share (:class:`~iehec_ocp.ocp.pipeline.OcpSetup`).

        Parameters
        ----------
        quick : bool, optional
            Looser solver settings.
        log : callable, optional
            Progress messages.
        print_level : int, optional
            IPOPT print level.
        hessian : str, optional
            ``"limited-memory"`` or ``"exact"`` (default: the problem's).

        Returns
        -------
        OcpSetup
            The shared problem, models and settings.
        """
        return OcpSetup(self.plant, self.problem, tightened(self.problem, TOLERANCE_SHARE), self.params, self.x0,
                        self.topology, self.modes, self.model, self.x0_model, self.transcription, self.gains,
                        self.conventional, quick, hessian, print_level, log)

    def relaxed_nlp(self) -> TranscribedNlp:
        """The relaxed NLP (tightened targets) as the pipeline builds it.

        Returns
        -------
        TranscribedNlp
            The relaxed NLP, not solved.
        """
        s = self.setup()
        return self.transcription.build(s.model, s.tight, s.modes, s.params, s.x0_model)

    def solve(self, *, quick: bool = False, log: Callable[[str], None] = print, print_level: int = 0,
              hessian: str | None = None) -> OcpSolution:
        """Run the pipeline.

        Parameters
        ----------
        quick : bool
            Looser solver settings (tests and smoke runs).
        log : callable
            Progress messages.
        print_level : int
            IPOPT print level (5: one line per iteration, every 10th printed).
        hessian : {"limited-memory", "exact"}, optional
            Overrides the problem's setting.

        Returns
        -------
        OcpSolution
            The relaxed and integer solutions, their verification on the full model and the references.

        Raises
        ------
        OcpError
            IPOPT found the relaxed or the fixed-mode problem infeasible or failed (the message names
            the most violated target or constraint), or a reference simulation failed.
        """
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        s = self.setup(quick=quick, log=log, print_level=print_level, hessian=hessian)

        t1 = _lap(timings, "setup", t0)
        refs = reference_schedules(s)
        t1 = _lap(timings, "thesis_sim", t1)
        stage = self.problem.integer_stage
        if stage == "profile":
            return self._solve_profiles(s, refs, timings, t0)
        try:
            sol = self._solve_collocation(s, refs, timings, t0, t1)
        except OcpError as exc:
            if stage != "auto":
                raise
            s.log(f"      the collocation stages failed ({exc}); the smooth-profile stage instead")
            return self._solve_profiles(s, refs, timings, t0)
        if stage == "auto" and not sol.verification.feasible:
            broken = [k for k, v in sol.verification.violations.items() if v > 0]
            s.log("      the collocation schedule does not hold on the full model ("
                  + ", ".join(broken + ([] if sol.verification.targets_met else ["targets"]))
                  + "); the smooth-profile stage instead")
            alt = self._solve_profiles(s, refs, dict(timings), t0, relaxed=sol)
            if alt.verification.feasible:
                return alt
            s.log("      the profile stage found no accepted schedule either; the collocation schedule is reported")
        return sol

    def _solve_collocation(self, s: OcpSetup, refs: References, timings: dict[str, float], t0: float,
                           t1: float) -> OcpSolution:
        """The relaxation, the CIA rounding, the fixed-mode NLPs and the verification (steps 2-5)."""
        relaxed, relaxed_nlp = solve_relaxation(s, refs)
        t1 = _lap(timings, "relaxed", t1)
        slot_modes, cia = round_relaxation(s, relaxed)
        t1 = _lap(timings, "cia", t1)
        grid, grid_nlp = solve_slot_grid(s, slot_modes, relaxed, cia)
        t1 = _lap(timings, "fixed_grid", t1)
        fixed = solve_fixed_modes(s, slot_modes, grid, grid_nlp, relaxed, relaxed_nlp)
        t1 = _lap(timings, "fixed_mode", t1)
        if self.problem.switch_search > 0:
            slot_modes = search_switches(s, slot_modes, fixed)
            t1 = _lap(timings, "switch_search", t1)
        ver, correction, omega = verify_and_correct(s, slot_modes, fixed.integer, relaxed_nlp.p_max)
        if ver.violations.get("tip speed", 0.0) > 0 and fixed.nlp.switching_times:
            backed = back_off_tip_speed(s, slot_modes, fixed, ver,
                                        lambda res: verify_and_correct(s, slot_modes, res, relaxed_nlp.p_max))
            if backed is not None:
                fixed.integer, (ver, correction, omega) = backed
        _lap(timings, "verify", t1)
        _lap(timings, "total", t0)
        final = (("switching times" if fixed.nlp.switching_times else "slot grid") + ", "
                 + ("valve dynamics" if fixed.valve_dynamics else "quasi-static valves"))
        return OcpSolution(self.problem, self.modes, fixed.relaxed, slot_modes, cia, fixed.integer, ver, refs.thesis,
                           timings, self.topology.pump, refs.thesis_schedule, grid=grid,
                           reduced_integer=None if fixed.valve_dynamics else fixed.integer, final_stage=final,
                           omega_ref=omega, correction=correction, sequential=refs.sequential,
                           conventional=refs.conventional, relaxed_p_max=relaxed_nlp.p_max,
                           transcription=self.transcription.describe())

    def _solve_profiles(self, s: OcpSetup, refs: References, timings: dict[str, float], t0: float,
                        relaxed: OcpSolution | None = None) -> OcpSolution:
        """The profile shooting (beside the relaxation unless ``relaxed`` brings one), then the verification.

        The relaxation (reported, not built on) runs in this process with the profile's time budget;
        the profile shooting runs in a worker with serial gradients, so the two share the two cores.
        ``relaxed``: a collocation solution whose relaxation is reused (``integer_stage = "auto"``).
        """
        p_max = relief_setting(s.model, s.params) - s.problem.relief_margin
        budget = PROFILE_BUDGET  # the relaxation beside the profile stage gets the same wall time
        if relaxed is None:
            tasks = [partial(solve_relaxation, s, refs, required=False, wall_limit=budget),
                     partial(solve_profiles, s, p_max, parallel=available_workers() < 2, time_budget=budget)]
            (relaxation, relaxed_nlp), prof = run_parallel(tasks)
            relaxed_p_max = relaxed_nlp.p_max
        else:
            relaxation, relaxed_p_max = relaxed.relaxed, relaxed.relaxed_p_max
            prof = solve_profiles(s, p_max, time_budget=budget)
        t1 = time.perf_counter()
        timings["relaxed"], timings["profile"] = relaxation.wall, prof.wall  # side by side, not in sequence
        sched = modes_to_schedule(s.modes, prof.slot_modes, prof.slot_lengths, prof.omega_ref, s.topology.pump)
        ver = verify_schedule(s.plant, s.problem, sched, s.x0, s.params, p_max=p_max)
        s.log(f"[5/5] verified on the full model: IEHEC {ver.energy_iehec / 1e3:.3f} kJ, targets "
              + ("met" if ver.targets_met else "MISSED") + " ("
              + ", ".join(f"{k} {e * 1e3:+.2f} mm" for k, e in ver.target_errors.items()) + ")")
        timings["verify"] = time.perf_counter() - t1
        timings["total"] = time.perf_counter() - t0
        integer = profile_integer(s, prof, ver)
        n_sw = int(np.sum(np.diff(prof.slot_modes) != 0))
        cia = {"sur": math.nan, "bnb": math.nan, "method": "none (profile shooting)", "optimal": False,
               "switches": n_sw, "nodes": 0, "sur_switches": 0}
        return OcpSolution(self.problem, self.modes, relaxation, prof.slot_modes, cia, integer, ver, refs.thesis,
                           timings, self.topology.pump, refs.thesis_schedule, grid=None, reduced_integer=None,
                           final_stage="smooth-profile shooting, full model", omega_ref=prof.omega_ref,
                           correction=None, sequential=refs.sequential, conventional=refs.conventional,
                           relaxed_p_max=relaxed_p_max, transcription=self.transcription.describe())
