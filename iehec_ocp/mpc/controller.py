"""The receding-horizon (mixed-integer MPC) controller of the time-shared IEHEC.

Every slot (100 ms by default) the controller, from the measured piston positions and shaft speed and
the reference positions over the horizon (the operator's commands integrated):

1. solves the relaxed short-horizon problem (:class:`~iehec_ocp.mpc.horizon.HorizonNlp`: mode weights,
   speeds, energy with the 0.90 / 0.86 rule, tracking, switch cost, the offline problem's bounds),
   warm-started from the previous solution shifted by one slot;
2. rounds the weights by CIA (:func:`~iehec_ocp.ocp.cia.cia_branch_and_bound`) with the dwell time and
   the mode applied last (how long it has been on), and keeps the first slot's mode;
3. checks the proposal against staying in the last mode: the problem is solved again with the first
   slot's weights fixed to each candidate (the rest relaxed) and the cheaper one is applied; the CIA
   proposal is kept unless staying costs less (the switch cost is in both objectives);
4. turns the first slot's connected speed into the shaft-speed reference through the reduced model's
   ``omega_k(v)``, shaped against the shaft's first-order lag (Eq. 3.1) from the measured speed: a
   first level for ``tau`` that brings the speed onto a second level held for the rest of the slot,
   the two chosen so that the slot's mean speed is the target
   (:meth:`~iehec_ocp.mpc.reduced.ReducedModel.shaped_reference`).

A failed solve (or a step over its time budget) returns a fallback decision: the loop then runs the
thesis's alternation with the velocity PI for that slot (:mod:`~iehec_ocp.mpc.loop`).

What the controller measures: the piston positions (position sensors) and the shaft speed (the
machine's resolver); the reduced model's state is exactly these (its fast states are at their
quasi-steady values by construction).  What the reduced model does not see is the valve transition
at a switch: for ~10 ms both cylinders' valves are partly open (Eq. 3.3) and oil crosses between the
chambers, so a cylinder switched in moves up to ~2.5 mm less in its first slot than predicted (full
model, 8 mm planned).  :class:`SlotEstimator` learns that residual from the measured displacements
(per cylinder, direction, switched-in or continuing; exponential filter) and the controller adds it to
the applied speed: offset-free tracking without a model of the transition.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from iehec_ocp.io.interrupts import raise_if_interrupted, watch_interrupts
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.horizon import HorizonNlp, HorizonSolution, HorizonWeights
from iehec_ocp.mpc.reduced import ReducedModel, build_reduced_model
from iehec_ocp.ocp.cia import cia_branch_and_bound
from iehec_ocp.ocp.modes import Mode, build_modes

__all__ = ["MpcSettings", "Decision", "MpcController", "SlotEstimator", "WARM_BLEND", "CAP_FRACTION"]

#: Weight of the shifted previous solution in the initial point (the rest: the consistent guess from the
#: references).  Measured on the comparison cycle (fatrop, 33 steps): 0.5 needs a median of 20 iterations
#: (max 27), the shifted solution alone 32 (max 37), the consistent guess alone 22 (max 33).
WARM_BLEND = 0.5
#: Share of a step's budget one capped solve may take (``MpcSettings.realtime_cap``): a retry from the
#: consistent guess runs only after a first solve within 40 % of the budget, so two solves stay within
#: 85 % of it and the rest is left for the rounding and the bookkeeping.
CAP_FRACTION = 0.45


@dataclass(frozen=True)
class MpcSettings:
    """Settings of the controller (the constraint values default to the offline problem's).

    Attributes
    ----------
    slot : float
        Decision interval [s].
    horizon : float
        Prediction horizon [s] (a multiple of the slot).
    min_dwell : float
        Minimum time between two valve switches [s].
    v_max, p_min, relief_margin : float
        Piston speed limit [m/s], pressure floor [Pa] and the margin below the relief setting [Pa].
    weights : HorizonWeights
    solver : str
        ``fatrop`` (default) or ``ipopt`` (:data:`~iehec_ocp.mpc.horizon.SOLVERS`).
    max_iter : int
        Iteration limit of one solve.
    accept_feasible : bool
        At the iteration limit, use the last iterate if it satisfies every constraint
        (:attr:`~iehec_ocp.mpc.horizon.HorizonSolution.feasible`): a suboptimal plan rather than a
        fallback, as a real-time iteration scheme does.
    jit : bool
        Compile the horizon NLP to C before the run (~8 s per solver; about half the time per iteration).
    budget : float or None
        Time budget of one step [s] (default: the slot); a step beyond it falls back.
    refine : bool
        Check the CIA proposal against staying in the last mode (step 3 of the module docstring).
    lag_compensation : bool
        Correct the speed reference for the shaft's lag.
    estimator : bool or None
        Correct the applied speed by the :class:`SlotEstimator`; None (default): for loads whose force
        does not depend on the pose (mass loads), not for the crane.  The estimator learns a repeatable
        shortfall (the valve transition at a switch); the crane's boom swings through its lightly damped
        modes after every switch, so a slot's residual depends on the swing's phase and correcting by it
        drives the swing (measured on the bundled tip line, 11.5 s: with it 4379 J, stroke RMS 3.5 / 2.0 mm,
        tip RMS 73 mm; without 1311 J, 1.5 / 1.5 mm, 29 mm).
    preview : bool
        The future commands are known (a planned cycle); default: the current command is held over
        the horizon (an operator's joystick).
    realtime_cap : bool
        Cap the iterations of a solve at what fits :data:`CAP_FRACTION` of the budget at the per-iteration
        time measured at start-up (:meth:`MpcController.calibrate`), as a real-time iteration scheme
        bounds its work; at the cap the last iterate is used when it satisfies every constraint
        (``accept_feasible``).
    """

    slot: float = 0.1
    horizon: float = 1.5
    min_dwell: float = 0.05
    v_max: float = 0.15
    p_min: float = 2e5
    relief_margin: float = 20e5
    weights: HorizonWeights = field(default_factory=HorizonWeights)
    solver: str = "fatrop"
    max_iter: int = 100
    accept_feasible: bool = True
    jit: bool = False
    budget: float | None = None
    refine: bool = False
    lag_compensation: bool = True
    estimator: bool | None = None
    preview: bool = False
    realtime_cap: bool = False

    @property
    def n_slots(self) -> int:
        """Slots of the horizon."""
        return max(1, int(round(self.horizon / self.slot)))

    def with_(self, **changes) -> MpcSettings:
        """A copy with some fields replaced.

        Parameters
        ----------
        **changes
            Fields and their new values.

        Returns
        -------
        MpcSettings
            The copy.
        """
        return replace(self, **changes)


@dataclass
class Decision:
    """What the controller decided for one slot.

    Attributes
    ----------
    mode : int
        Mode index (0 all valves closed, ``k + 1`` cylinder ``k`` connected).
    omega_ref : float
        Shaft-speed reference [rad/s] held from ``t_shape`` to the end of the slot.
    speed : float
        Planned piston speed of the connected cylinder [m/s].
    fallback : bool
        The slot falls back to the thesis alternation with the velocity PI.
    reason : str
        Why it falls back (empty otherwise).
    solve_time : float
        Wall time of the step [s] (every solve, the rounding, the bookkeeping).
    cpu_time : float
        Process time of the step [s].
    iterations : int
        Solver iterations (all solves of the step).
    proposal : int
        CIA's mode for the first slot.
    weights : ndarray (M,)
        The relaxed first-slot weights.
    predicted_energy : float
        Electric energy of the chosen plan over the horizon [J].
    applied_speed : float
        The speed the reference is computed for: ``speed`` plus the estimator's correction [m/s].
    omega_first : float
        Shaft-speed reference for the first ``t_shape`` of the slot [rad/s] (the lag's inversion).
    t_shape : float
        [s]; 0 without lag compensation.
    suboptimal : bool
        The relaxed solve stopped at its iteration limit on an admissible iterate, which was used.
    """

    mode: int
    omega_ref: float
    speed: float
    fallback: bool = False
    reason: str = ""
    solve_time: float = 0.0
    cpu_time: float = 0.0
    iterations: int = 0
    proposal: int = -1
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    predicted_energy: float = math.nan
    applied_speed: float = 0.0
    omega_first: float = 0.0
    t_shape: float = 0.0
    suboptimal: bool = False


class SlotEstimator:
    """The displacement the full plant falls short of the reduced model's prediction in one slot [m].

    Keyed by (cylinder, direction, switched in); each estimate is an exponential filter of the measured
    residuals ``h v_applied - dx_measured`` of the slots with that key.

    Parameters
    ----------
    gain : float
        Filter gain in (0, 1] (1: the last residual).
    limit : float
        Largest correction [m] (a safeguard against a wrong measurement).
    """

    def __init__(self, gain: float = 0.5, limit: float = 0.01):
        self.gain, self.limit = float(gain), float(limit)
        self.offsets: dict[tuple[int, int, bool], float] = {}

    def correction(self, k: int, v: float, switched_in: bool) -> float:
        """The estimated shortfall of cylinder ``k`` moving at ``v`` [m].

        Parameters
        ----------
        k : int
            Cylinder index.
        v : float
            Planned speed [m/s] (its sign is the key's direction).
        switched_in : bool
            The cylinder is connected at the start of the slot.

        Returns
        -------
        float
            [m].
        """
        return self.offsets.get((k, int(np.sign(v)), bool(switched_in)), 0.0)

    def update(self, k: int, v: float, switched_in: bool, predicted: float, measured: float) -> None:
        """Learn from one slot: predicted and measured displacement [m].

        Parameters
        ----------
        k : int
            Cylinder index.
        v : float
            Applied speed [m/s].
        switched_in : bool
            The cylinder was connected at the start of the slot.
        predicted, measured : float
            Displacement over the slot [m].
        """
        key = (k, int(np.sign(v)), bool(switched_in))
        old = self.offsets.get(key, 0.0)
        self.offsets[key] = float(np.clip(old + self.gain * (predicted - measured - old), -self.limit, self.limit))


class MpcController:
    """The receding-horizon controller of one plant (see the module docstring).

    Parameters
    ----------
    plant : SystemModel
        The full open-loop IEHEC circuit (mass loads).
    settings : MpcSettings, optional
        Slot, horizon, dwell, solver, weights (default :class:`MpcSettings`).
    params : ndarray or mapping, optional
        The controller model's parameters (e.g. its payload); default the plant's.
    model : ReducedModel, optional
        A reduced model built before (else derived here, ~1 s).
    """

    def __init__(self, plant: SystemModel, settings: MpcSettings | None = None, *, params=None,
                 model: ReducedModel | None = None):
        self.plant = plant
        self.settings = s = settings or MpcSettings()
        p = plant.params_with(params) if params is None or isinstance(params, dict) else np.asarray(params, float)
        self.params = p
        self.model = model or build_reduced_model(plant, p, v_max=s.v_max, p_min=s.p_min,
                                                  relief_margin=s.relief_margin)
        self.nlp = HorizonNlp(self.model, s.n_slots, s.slot, s.weights)
        self.estimate = (self.model.n_levels == 1) if s.estimator is None else bool(s.estimator)
        self.fixed_nlp = HorizonNlp(self.model, s.n_slots, s.slot, s.weights, fixed_first=True) if s.refine else None
        self.modes: tuple[Mode, ...] = build_modes(iehec_topology(plant, p), "two")
        self.max_iter, self.t_iter = s.max_iter, math.nan
        self.nlp.solver(s.solver, max_iter=s.max_iter, jit=s.jit)  # build now, not in the first step
        if s.realtime_cap:
            self.t_iter = self.calibrate()
            budget = s.budget if s.budget is not None else s.slot
            self.max_iter = int(min(s.max_iter, max(5, math.floor(CAP_FRACTION * budget / self.t_iter))))
            self.nlp.solver(s.solver, max_iter=self.max_iter, jit=s.jit)
        if self.fixed_nlp is not None:
            self.fixed_nlp.solver(s.solver, max_iter=self.max_iter, jit=s.jit)
        self.reset()

    def calibrate(self, repeats: int = 3) -> float:
        """The time of one iteration of the horizon solver on this machine [s] (for ``realtime_cap``).

        The largest process (CPU) time per iteration of ``repeats`` cold solves of a problem from rest at
        mid-stroke with every cylinder's reference moving at a third of the speed limit (set-up and
        the function evaluations of the solver included).  CPU, not wall time: on a shared machine the
        wall time per iteration measured at start-up varied by 1.8 x between two controllers built a
        minute apart (0.76 and 1.36 ms, benchmarks/bench_mpc.py), which made the cap a lottery.

        Parameters
        ----------
        repeats : int
            Solves timed.

        Returns
        -------
        float
            Seconds per iteration.
        """
        s, nlp = self.settings, self.nlp
        mid = np.array([0.5 * c.stroke for c in iehec_topology(self.plant, self.params).cylinders])
        x0 = nlp.state(mid, 1.0, 0)
        refs = mid + np.outer(s.slot * np.arange(1, nlp.N + 1), np.full(nlp.nc, s.v_max / 3))
        per = []
        for _ in range(repeats):
            c0 = time.process_time()
            sol = nlp.solve(nlp.parameters(x0, refs), nlp.initial_guess(x0, refs), solver=s.solver,
                            max_iter=s.max_iter, jit=s.jit)
            per.append((time.process_time() - c0) / max(sol.iterations, 1))
        return float(max(per))

    @property
    def n_modes(self) -> int:
        """Number of modes (none + one per cylinder)."""
        return len(self.modes)

    def reset(self, mode: int = 0, on_for: float = math.inf) -> None:
        """Forget the warm start and the estimates; ``mode`` has been applied for ``on_for`` seconds.

        Parameters
        ----------
        mode : int
            The mode applied before the run.
        on_for : float
            How long it has been applied [s].
        """
        self.last_mode, self.on_for = int(mode), float(on_for)
        self._z: np.ndarray | None = None
        self._schedule = self.model.schedule(None)  # the load schedule of the step being decided
        self.estimator = SlotEstimator()
        self._pending: tuple | None = None  # (positions, mode, applied speed, switched in) of the last slot
        self._dprev = np.zeros(self.nlp.nc)  # mean speeds of the last slot [m/s]

    def applied(self, mode: int, decision: Decision | None = None, positions: np.ndarray | None = None) -> None:
        """Record the mode applied in the slot just decided (also after a fallback).

        For the estimator also the decision and the positions it was taken at.

        Parameters
        ----------
        mode : int
            The mode applied.
        decision : Decision, optional
            The decision it came from.
        positions : ndarray, optional
            The positions the decision was taken at [m].
        """
        switched = mode != self.last_mode
        if mode == self.last_mode:
            self.on_for += self.settings.slot
        else:
            self.last_mode, self.on_for = int(mode), self.settings.slot
        ok = decision is not None and not decision.fallback and mode > 0 and positions is not None
        self._pending = (np.asarray(positions, float).copy(), mode, decision.applied_speed, switched) if ok else None
        self._dprev = np.zeros(self.nlp.nc)
        if ok:
            self._dprev[mode - 1] = decision.speed

    def _learn(self, positions: np.ndarray) -> None:
        if self._pending is None:
            return
        pos0, mode, v, switched = self._pending
        k = mode - 1
        self.estimator.update(k, v, switched, self.settings.slot * v, float(positions[k] - pos0[k]))
        self._pending = None

    # -- one step -------------------------------------------------------------------------
    def decide(self, positions: np.ndarray, omega: float, references: np.ndarray,
               charge_pressure: float | None = None, loads: np.ndarray | None = None) -> Decision:
        """The decision for the next slot.

        Parameters
        ----------
        positions : ndarray (n_cyl,)
            Measured piston positions [m].
        omega : float
            Measured shaft speed [rad/s].
        references : ndarray (N, n_cyl)
            Reference positions at the ends of the horizon's slots [m].
        charge_pressure : float, optional
            Measured charge pressure [Pa] (default: the resting one).
        loads : ndarray (n_cyl,), optional
            Static load on each cylinder at the measured pose [N] (the reduced model's
            ``load_outputs``; a pose-dependent load, the crane); default the nominal maps.

        Returns
        -------
        Decision
            Never raises for a solver failure: a failed or over-budget step is a fallback decision.
        """
        t0, c0 = time.perf_counter(), time.process_time()
        s = self.settings
        self._learn(np.asarray(positions, float))
        with watch_interrupts() as watch:
            try:
                pc = self.model.p_charge if charge_pressure is None else float(charge_pressure)
                self._schedule = self.model.schedule(None if loads is None else np.asarray(loads, float))
                dec = self._decide(np.asarray(positions, float), float(omega), np.asarray(references, float),
                                   self.model.charge.fraction(pc))
            except Exception as exc:  # noqa: BLE001 - any failure of the step is a fallback slot, not a crash
                raise_if_interrupted(watch)  # a Ctrl-C that CasADi turned into a failed solve: stop the run
                text = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
                dec = Decision(-1, 0.0, 0.0, fallback=True, reason=f"error: {text}")
            raise_if_interrupted(watch)  # CasADi may have stopped a solve on it quietly (a usable iterate)
        dec.solve_time = time.perf_counter() - t0
        dec.cpu_time = time.process_time() - c0
        budget = s.budget if s.budget is not None else s.slot
        if not dec.fallback and dec.solve_time > budget:
            dec.fallback, dec.reason = True, f"over budget ({dec.solve_time * 1e3:.1f} ms > {budget * 1e3:.0f} ms)"
        if dec.fallback:
            self._z = None if "error" in dec.reason else self._z
        return dec

    def _decide(self, positions: np.ndarray, omega: float, references: np.ndarray, charge: float) -> Decision:
        s, nlp = self.settings, self.nlp
        x0 = nlp.state(positions, charge, self.last_mode, self._dprev, omega)
        sch = self._schedule
        p = nlp.parameters(x0, references, schedule=sch)
        cold = nlp.initial_guess(x0, references, sch)
        # warm start: the previous solution shifted by one slot, half-way to the consistent guess (an
        # interior-point method started on the shifted solution's active bounds needs ~50 % more iterations)
        z0 = cold if self._z is None else WARM_BLEND * nlp.shifted(self._z, x0) + (1.0 - WARM_BLEND) * cold
        relaxed = nlp.solve(p, z0, solver=s.solver, max_iter=self.max_iter, jit=s.jit)
        iters = relaxed.iterations
        usable = relaxed.success or (s.accept_feasible and relaxed.feasible)
        budget = s.budget if s.budget is not None else s.slot
        if not usable and self._z is not None and relaxed.wall < 0.4 * budget:  # retry from the consistent guess
            relaxed = nlp.solve(p, cold, solver=s.solver, max_iter=self.max_iter, jit=s.jit)
            iters += relaxed.iterations
            usable = relaxed.success or (s.accept_feasible and relaxed.feasible)
        if not usable:
            return Decision(-1, 0.0, 0.0, fallback=True, reason=f"relaxed solve failed ({relaxed.status})",
                            iterations=iters, weights=relaxed.weights[0])
        proposal = self._round(relaxed.weights)
        chosen, mode = relaxed, proposal
        if s.refine:
            best = None
            for m in dict.fromkeys((proposal, self.last_mode)):
                sol = self._fixed_first(x0, references, relaxed, m)
                iters += sol.iterations
                if sol.success and (best is None or sol.objective < best[0].objective - 1e-9):
                    best = (sol, m)
            if best is not None:
                chosen, mode = best
        speed = float(chosen.speeds[0, mode - 1]) if mode > 0 else 0.0
        lo, hi = (float(sch[1][mode - 1]), float(sch[2][mode - 1])) if mode > 0 else (0.0, 0.0)
        if mode > 0 and chosen is relaxed:  # no fixed solve succeeded: the relaxed speed while connected
            speed = float(np.clip(speed, lo, hi))
        applied = speed
        if mode > 0 and self.estimate:
            corr = self.estimator.correction(mode - 1, speed, mode != self.last_mode)
            applied = float(np.clip(speed + corr / s.slot, lo, hi))
        r1, r2, tb = self._omega_ref(mode, applied, omega)
        self._z = chosen.primal
        return Decision(mode, r2, speed, iterations=iters, proposal=proposal, weights=relaxed.weights[0],
                        predicted_energy=chosen.energy, applied_speed=applied, omega_first=r1, t_shape=tb,
                        suboptimal=not relaxed.success)

    def _round(self, weights: np.ndarray) -> int:
        """CIA on the horizon with the dwell time and the last applied mode: the first slot's mode."""
        w = np.clip(np.asarray(weights, float), 0.0, 1.0)
        w /= w.sum(axis=1, keepdims=True)
        s = self.settings
        res = cia_branch_and_bound(w, s.slot, min_dwell=s.min_dwell or None, initial_mode=self.last_mode,
                                   initial_dwell=min(self.on_for, 1e6), time_limit=0.005)
        return int(res.modes[0])

    def _fixed_first(self, x0: np.ndarray, references: np.ndarray, relaxed: HorizonSolution,
                     mode: int) -> HorizonSolution:
        """The problem with the first slot's weights fixed to ``mode`` (the rest relaxed), warm-started
        from the relaxed solution."""
        nlp = self.fixed_nlp
        p = nlp.parameters(x0, references, first_mode=mode, schedule=self._schedule)
        return nlp.solve(p, relaxed.primal, solver=self.settings.solver, max_iter=self.max_iter,
                         jit=self.settings.jit)

    def _omega_ref(self, mode: int, speed: float, omega: float) -> tuple[float, float, float]:
        """The speed reference of the decision, ``omega_k(v)``: ``(first level, second level, switch time)``."""
        if mode == 0:
            return 0.0, 0.0, 0.0
        target = float(self.model.omega(mode - 1, speed, self._schedule[0][mode - 1]))
        if not self.settings.lag_compensation:
            return target, target, 0.0
        return self.model.shaped_reference(target, omega, self.settings.slot)
