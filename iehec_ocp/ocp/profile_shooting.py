"""Smooth-profile shooting on the full model: a verified schedule where the slot collocation fails.

Why.  The crane's sealed boom rings on its trapped oil (about 3.6 Hz) and the ringing hardly decays:
measured on the comparison cycle, ``lift_A.p`` swings by +-25 bar through a whole 2.5 s sealed phase
(the cylinder's viscous terms, 3.3 kN s/m in the model file, are all that damps it).  A switch taken
while a cylinder moves, or a sharp change of the shaft speed, leaves such a ringing, and it takes the
sealed chambers to the cavitation floor or the relief (README, "Smooth-profile shooting").  On 100 ms
Radau elements the fixed-mode NLP cannot hold those transients (an exact trajectory leaves a
collocation residual of 18 in scaled states), so its schedules fail on the full model.

What.  A schedule family that does not excite the ringing, optimised on the full model itself:

* one *stage* per cylinder move between two target times, in the order of the few-switch blocks
  (:func:`~iehec_ocp.ocp.warm_start.few_switch_blocks`: the last cylinder of one interval is the
  first of the next, so a cylinder moving on both sides of a target time keeps its valves open);
* inside a stage the shaft-speed reference follows the raised-cosine trapezoid of
  :func:`~iehec_ocp.ocp.warm_start.ramp_profile`, averaged over each slot: the shaft is near rest
  when the valves switch, and it accelerates without a step;
* decision variables: per stage the shaft angle ``W = integral of omega dt`` (the displaced volume
  is ``V_p eta_vol W``, Eq. 3.2, so the travel is nearly linear in it) and the ramp share ``r``;
  per target interval the cut points between its stages (the interval's length is fixed).

The problem is solved with SciPy's ``trust-constr`` (BFGS Hessians) on the full model at its
recommended tolerances: the objective is the IEHEC electric energy (0.90 / 0.86 rule), the
constraints are the targets (``TOLERANCE_SHARE`` of each tolerance, as in the fixed-mode NLPs), the
pressure window, the piston-speed limit and the shaft-speed limit.  Gradients are forward
differences; their perturbed runs share the cores (:func:`~iehec_ocp.ocp.parallel.run_parallel`)
unless the relaxation runs beside them.  Every run that the full model accepts (targets within their
tolerances, no violation) is remembered, and the best one is returned.  A few secant passes on the
shaft angles first bring the targets near (:func:`_calibrate`).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from scipy.optimize import BFGS, Bounds, LinearConstraint, NonlinearConstraint, minimize

from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.parallel import run_parallel
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.verification import Verification
from iehec_ocp.ocp.warm_start import few_switch_blocks, mode_index, ramp_profile
from iehec_ocp.simulation.simulator import SimulationError

__all__ = ["ProfileStage", "ProfileLayout", "ProfileResult", "profile_layout", "shoot_profiles"]

#: Bounds of the shaft-angle factor ``W / W_0`` of a stage.
ANGLE_FACTOR_BOUNDS = (0.3, 2.0)
#: Bounds of a stage's ramp share (0.5: a raised-cosine bell without a constant part).
RAMP_BOUNDS = (0.1, 0.5)
#: Smallest share of its target interval a stage keeps.
MIN_STAGE_SHARE = 0.1
#: Relative forward-difference step of the gradients (the full model's tolerance is 1e-6).
FD_STEP = 1e-3
#: The optimiser aims at this share of each target's tolerance, as the fixed-mode NLPs do (the same
#: target window as the relaxation's).  Measured on the crane comparison cycle: with 0.8 the accepted
#: schedule used 13.29 kJ with the lift 4.64 mm short of a 5 mm tolerance; with 0.5, 13.43 kJ and
#: every target within 1.6 mm.
TARGET_SHARE = TOLERANCE_SHARE
#: Initial trust radius in ``z`` (angle factors, ramp and cut shares are all of order 1).
TRUST_RADIUS = 0.05
#: Full-model runs without a better accepted schedule after which the search stops.
STALL_RUNS = 120


@dataclass(frozen=True)
class ProfileStage:
    """One cylinder move (or an idle interval) of the profile family.

    Attributes
    ----------
    mode : int
        Index into the modes (0: every valve closed).
    cylinder : str or None
        The connected cylinder.
    segment : int
        Index of its target interval.
    n_slots : int
        Slots of the schedule it spans.
    angle0 : float
        Shaft angle of the kinematic guess [rad]: ``sigma a_1 dx / (V_p eta_vol)`` (Eq. 3.2).
    travel : float
        The piston travel ``dx`` it is for [m].
    """

    mode: int
    cylinder: str | None
    segment: int
    n_slots: int
    angle0: float
    travel: float = 0.0


@dataclass
class ProfileLayout:
    """The stages and the decision vector ``z`` of the profile family.

    ``z`` holds, in this order, the shaft-angle factor ``W / W_0`` of every moving stage, its ramp
    share, and per target interval with several stages the cut points between them (shares of the
    interval, increasing).

    Attributes
    ----------
    stages : list of ProfileStage
        In time order.
    lengths : list of float
        Length of each target interval [s].
    n_max : float
        Shaft-speed limit [rad/s].
    """

    stages: list[ProfileStage]
    lengths: list[float]
    n_max: float
    moving: list[int] = field(init=False)
    cuts: list[list[int]] = field(init=False)

    def __post_init__(self) -> None:
        self.moving = [j for j, st in enumerate(self.stages) if st.mode != 0 and st.angle0 != 0.0]
        self.cuts = [[j for j, st in enumerate(self.stages) if st.segment == q] for q in range(len(self.lengths))]

    @property
    def n_vars(self) -> int:
        """Length of ``z``."""
        return 2 * len(self.moving) + sum(max(len(c) - 1, 0) for c in self.cuts)

    def initial(self, shares: list[float]) -> np.ndarray:
        """``z`` of the guess: angle factors 1, ramp share 0.3, the given stage durations.

        Parameters
        ----------
        shares : list of float
            Duration of each stage as a share of its target interval.

        Returns
        -------
        numpy.ndarray
            The decision vector.
        """
        z = [1.0] * len(self.moving) + [0.3] * len(self.moving)
        for idx in self.cuts:
            z += list(np.cumsum([shares[j] for j in idx])[:-1])
        return np.array(z, float)

    def bounds(self) -> list[tuple[float, float]]:
        """Bounds of every entry of ``z``.

        Returns
        -------
        list of (float, float)
            Lower and upper bound per entry.
        """
        n_cut = self.n_vars - 2 * len(self.moving)
        return ([ANGLE_FACTOR_BOUNDS] * len(self.moving) + [RAMP_BOUNDS] * len(self.moving)
                + [(MIN_STAGE_SHARE, 1.0 - MIN_STAGE_SHARE)] * n_cut)

    def cut_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear inequalities ``A z >= b`` keeping each stage at least ``MIN_STAGE_SHARE`` of its interval.

        Returns
        -------
        A : numpy.ndarray
            Constraint matrix.
        b : numpy.ndarray
            Right-hand side.
        """
        rows, rhs = [], []
        k = 2 * len(self.moving)
        for idx in self.cuts:
            n_cut = max(len(idx) - 1, 0)
            for i in range(n_cut - 1):  # c_{i+1} - c_i >= min share
                row = np.zeros(self.n_vars)
                row[k + i + 1], row[k + i] = 1.0, -1.0
                rows.append(row)
                rhs.append(MIN_STAGE_SHARE)
            k += n_cut
        if not rows:
            return np.zeros((0, self.n_vars)), np.zeros(0)
        return np.array(rows), np.array(rhs)

    def schedule(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mode, length and shaft-speed reference of every slot.

        A stage of duration ``d`` on ``n`` slots of ``d / n`` each gets, in slot ``i``, the mean speed
        ``W (s(tau_{i+1}) - s(tau_i)) / (d / n)`` of the ramp profile ``s`` (so its shaft turns ``W``).

        Parameters
        ----------
        z : numpy.ndarray
            The decision vector.

        Returns
        -------
        slot_modes : numpy.ndarray of int
            Mode per slot.
        slot_lengths : numpy.ndarray
            Slot lengths [s].
        omega_ref : numpy.ndarray
            Shaft-speed reference per slot [rad/s].
        """
        z = np.asarray(z, float)
        nm = len(self.moving)
        factor = dict(zip(self.moving, z[:nm], strict=True))
        ramp = dict(zip(self.moving, z[nm:2 * nm], strict=True))
        duration = np.zeros(len(self.stages))
        k = 2 * nm
        for q, idx in enumerate(self.cuts):
            n_cut = max(len(idx) - 1, 0)
            edges = np.concatenate([[0.0], z[k:k + n_cut], [1.0]])
            k += n_cut
            duration[idx] = self.lengths[q] * np.diff(edges)
        modes, lengths, omega = [], [], []
        for j, st in enumerate(self.stages):
            h = duration[j] / st.n_slots
            modes += [st.mode] * st.n_slots
            lengths += [h] * st.n_slots
            if j in factor:
                s, _ = ramp_profile(np.linspace(0.0, 1.0, st.n_slots + 1), ramp[j])
                omega += list(factor[j] * st.angle0 * np.diff(s) / h)
            else:
                omega += [0.0] * st.n_slots
        return np.array(modes, int), np.array(lengths), np.array(omega)


@dataclass
class ProfileResult:
    """Result of :func:`shoot_profiles` (plain data: it crosses process boundaries).

    Attributes
    ----------
    slot_modes : numpy.ndarray of int
        Mode per slot.
    slot_lengths : numpy.ndarray
        Slot lengths [s].
    omega_ref : numpy.ndarray
        Shaft-speed reference per slot [rad/s].
    energy : float
        IEHEC electric energy of the returned schedule on the full model [J].
    accepted : bool
        The full model meets every target within its tolerance with no constraint violation.
    iterations : int
        SLSQP iterations.
    simulations : int
        Full-model runs.
    wall : float
        Wall time [s].
    message : str
        How it ended.
    """

    slot_modes: np.ndarray
    slot_lengths: np.ndarray
    omega_ref: np.ndarray
    energy: float
    accepted: bool
    iterations: int
    simulations: int
    wall: float
    message: str


def profile_layout(model, topology, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                   x0: np.ndarray, *, ramp_time: float = 0.5) -> tuple[ProfileLayout, list[float]]:
    """The stages of the few-switch blocks and their durations as shares of their intervals.

    Parameters
    ----------
    model : SystemModel
        Model whose initial state ``x0`` is (optimiser model or full model).
    topology : IehecTopology
        The IEHEC roles at ``params``.
    problem : OcpProblem
        Targets, horizon, slot and limits.
    modes : tuple of Mode
        The modes.
    params, x0 : numpy.ndarray
        Parameter vector and initial state of ``model``.
    ramp_time : float
        Ramp length of the blocks' speed-limit estimate [s].

    Returns
    -------
    layout : ProfileLayout
        The stages.
    shares : list of float
        Each stage's share of its target interval.
    """
    cuts = sorted({0.0, problem.horizon} | {t.time for t in problem.targets})
    lengths = list(np.diff(cuts))
    blocks = few_switch_blocks(model, topology, problem, x0, params, ramp_time)
    stages, shares = [], []
    for a, b, k, dx in blocks:
        q = int(np.searchsorted(cuts, a + 1e-9, side="right") - 1)
        n = max(int(round((b - a) / problem.slot)), 1)
        if k is None:
            stages.append(ProfileStage(0, None, q, n, 0.0, 0.0))
        else:
            c = topology.cylinders[k]
            # Eq. 3.2 inverted: line 1's chamber takes sigma a_1 dx of oil, the pump delivers V_p eta_vol W
            angle = float(c.sign * c.area_line1 * dx / (topology.radian_volume * topology.eta_vol))
            stages.append(ProfileStage(mode_index(modes, c.name), c.name, q, n, angle, float(dx)))
        shares.append((b - a) / lengths[q])
    return ProfileLayout(stages, lengths, float(topology.n_max)), shares


def _measures(ver: Verification, problem: OcpProblem, p_max: float, omega: np.ndarray, n_max: float,
              share: float) -> np.ndarray:
    """Scaled constraint values (>= 0 where met) of one full-model run."""
    tol = np.array([t.tolerance for t in problem.targets])
    err = np.array(list(ver.target_errors.values()))
    return np.concatenate([
        (share * tol - err) / tol, (share * tol + err) / tol,   # each target within share * tolerance
        [(p_max - ver.max_pressure) / 1e6,                      # [10 bar]
         (ver.min_pressure - problem.p_min) / 1e5,              # [bar]
         10.0 * (problem.v_max - ver.max_speed) / problem.v_max,
         10.0 * (n_max - float(np.max(np.abs(omega), initial=0.0))) / n_max]])


def _stage_at(layout: ProfileLayout, z: np.ndarray, exc: SimulationError) -> int | None:
    """The moving stage running at the failure time the simulator's message names (None if none)."""
    found = re.search(r"at t = ([0-9.eE+-]+) s", str(exc))
    if not found:
        return None
    _, h, _ = layout.schedule(z)
    k = int(np.searchsorted(np.cumsum(h), float(found.group(1))))   # the slot running then
    first = np.cumsum([0] + [st.n_slots for st in layout.stages])   # first slot of each stage
    j = int(np.searchsorted(first, min(k, first[-1] - 1), side="right") - 1)
    return j if j in layout.moving else None


def _calibrate(layout: ProfileLayout, z: np.ndarray, problem: OcpProblem,
               verify: Callable[[np.ndarray, np.ndarray, np.ndarray], Verification], log: Callable[[str], None],
               passes: int = 4) -> np.ndarray:
    """Scale each stage's shaft angle until its target is met on the full model (a few secant passes).

    Stage ``j`` serves its cylinder's target at the end of its interval; an error ``e`` there asks
    for the travel ``dx - e`` instead of ``dx`` (the travel is nearly proportional to the shaft
    angle, Eq. 3.2).  A run that leaves the model's validity (a boom driven into its end stop)
    shrinks every angle by 10 % and is tried again.
    """
    cuts = sorted({0.0, problem.horizon} | {t.time for t in problem.targets})
    keys = {f"{t.cylinder}@{t.time:g}s": t for t in problem.targets}
    z = np.array(z, float)
    nm = len(layout.moving)
    cap = np.full(nm, ANGLE_FACTOR_BOUNDS[1])  # below the smallest factor that failed, per stage
    for k in range(passes):
        try:
            ver = verify(*layout.schedule(z))
        except SimulationError as exc:
            j = _stage_at(layout, z, exc)
            log(f"      profile calibration {k + 1}: {exc}; "
                + ("every shaft angle" if j is None else f"the {layout.stages[j].cylinder} stage's shaft angle")
                + " 10 % smaller")
            failed = np.arange(nm) if j is None else [layout.moving.index(j)]
            cap[failed] = np.minimum(cap[failed], 0.97 * z[failed])
            z[failed] *= 0.9
            continue
        worst = max(abs(e) / keys[n].tolerance for n, e in ver.target_errors.items())
        log(f"      profile calibration {k + 1}: IEHEC {ver.energy_iehec / 1e3:.3f} kJ, largest target error "
            f"{worst:.2f} tolerances")
        if worst <= TOLERANCE_SHARE:
            break
        for i, j in enumerate(layout.moving):
            st = layout.stages[j]
            name = f"{st.cylinder}@{cuts[st.segment + 1]:g}s"
            if name in ver.target_errors and st.travel != 0.0:
                z[i] *= float(np.clip((st.travel - ver.target_errors[name]) / st.travel, 0.7, 1.4))
        z[:nm] = np.clip(z[:nm], ANGLE_FACTOR_BOUNDS[0], cap)
    return z


def shoot_profiles(layout: ProfileLayout, shares: list[float], problem: OcpProblem,
                   verify: Callable[[np.ndarray, np.ndarray, np.ndarray], Verification], *, p_max: float,
                   max_iter: int = 40, time_budget: float = 90.0, share: float = TARGET_SHARE,
                   parallel: bool = True, log: Callable[[str], None] = lambda m: None) -> ProfileResult:
    """Minimise the IEHEC energy of the profile family on the full model (module docstring).

    Parameters
    ----------
    layout : ProfileLayout
        The stages (:func:`profile_layout`).
    shares : list of float
        Initial stage durations as shares of their intervals.
    problem : OcpProblem
        Targets and constraints (full tolerances: the acceptance test).
    verify : callable
        ``verify(slot_modes, slot_lengths, omega_ref) -> Verification`` on the full model.
    p_max : float
        Upper pressure bound [Pa].
    max_iter : int
        Optimiser iterations at most.
    time_budget : float
        Wall time after which no new iteration starts [s].
    share : float
        The optimiser aims at ``|error| <= share * tolerance``.
    parallel : bool
        Run the perturbed simulations of a gradient on the available cores.
    log : callable
        One line per iteration.

    Returns
    -------
    ProfileResult
        The best accepted schedule, else the last iterate.
    """
    t0 = time.perf_counter()
    cache: dict[bytes, tuple[float, np.ndarray, bool]] = {}
    best: dict = {}
    sims = 0
    n_g = 2 * len(problem.targets) + 4

    def run(z: np.ndarray) -> tuple[float, np.ndarray, bool]:
        modes_z, h, om = layout.schedule(z)
        try:
            ver = verify(modes_z, h, om)
        except SimulationError:  # e.g. a boom driven out of its stroke: infeasible, not an error
            return np.nan, np.full(n_g, -1.0), False
        return ver.energy_iehec, _measures(ver, problem, p_max, om, layout.n_max, share), ver.feasible

    def remember(z: np.ndarray, out: tuple[float, np.ndarray, bool]) -> None:
        cache[np.asarray(z, float).tobytes()] = out
        e, _, ok = out
        if ok and (not best or e < best["energy"]):
            best.update(energy=e, z=np.array(z, float), at=time.perf_counter() - t0, sims=sims)

    def evaluate(z: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal sims
        key = np.asarray(z, float).tobytes()
        if key not in cache:
            sims += 1
            remember(z, run(z))
        e, g, _ = cache[key]
        return e, g

    z0 = _calibrate(layout, layout.initial(shares), problem, verify, log)
    e0, _ = evaluate(z0)
    scale = abs(e0) if np.isfinite(e0) and abs(e0) > 0 else 1.0
    lo, hi = np.array(layout.bounds()).T
    grads: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def gradients(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward differences (backward at an upper bound) of the energy and the constraints."""
        nonlocal sims
        key = np.asarray(z, float).tobytes()
        if key in grads:
            return grads[key]
        e, g = evaluate(z)
        steps = np.array([FD_STEP * max(abs(v), 0.1) for v in z])
        steps = np.where(z + steps > hi, -steps, steps)
        points = [z + np.eye(z.size)[i] * steps[i] for i in range(z.size)]
        tasks = [partial(run, q) for q in points]
        runs = run_parallel(tasks) if parallel else [task() for task in tasks]
        sims += len(points)
        de, dg = np.zeros(z.size), np.zeros((n_g, z.size))
        for i, out in enumerate(runs):
            remember(points[i], out)
            if np.isfinite(out[0]) and np.isfinite(e):
                de[i] = (out[0] - e) / steps[i]
                dg[:, i] = (out[1] - g) / steps[i]
        grads[key] = (de / scale, dg)
        return grads[key]

    def objective(z: np.ndarray) -> float:
        e, _ = evaluate(z)
        return e / scale if np.isfinite(e) else 1e3

    cons = [NonlinearConstraint(lambda z: evaluate(z)[1], 0.0, np.inf, jac=lambda z: gradients(z)[1], hess=BFGS())]
    A, b = layout.cut_order()
    if A.size:
        cons.append(LinearConstraint(A, b, np.inf))
    iterations = 0
    stop = ""

    def progress(intermediate_result) -> None:  # scipy passes the OptimizeResult under this name
        nonlocal iterations, stop
        iterations += 1
        e, g = evaluate(intermediate_result.x)
        log(f"      profile shooting {iterations}: IEHEC {e / 1e3:.3f} kJ, worst scaled constraint "
            f"{float(np.min(g)):+.3f}, best accepted "
            + (f"{best['energy'] / 1e3:.3f} kJ" if best else "none")
            + f" ({sims} full-model runs, {time.perf_counter() - t0:.1f} s)")
        if time.perf_counter() - t0 > time_budget:
            stop = f"time budget of {time_budget:g} s spent"
        elif best and sims - best["sims"] > STALL_RUNS:
            stop = f"no better accepted schedule in the last {sims - best['sims']} runs"
        if stop:
            raise StopIteration

    # trust-constr: measured on the crane comparison cycle, SLSQP's full steps jumped between 13 and 27 kJ
    # (the ringing makes the extremes rugged) and accepted nothing in 30 iterations; the trust region did
    res = minimize(objective, z0, jac=lambda z: gradients(z)[0], hess=BFGS(), bounds=Bounds(lo, hi),
                   constraints=cons, method="trust-constr", callback=progress,
                   options={"maxiter": max_iter, "initial_tr_radius": TRUST_RADIUS})
    accepted = bool(best)
    z = best["z"] if accepted else np.asarray(res.x, float)
    energy = best["energy"] if accepted else evaluate(z)[0]
    slot_modes, h, om = layout.schedule(z)
    return ProfileResult(slot_modes, h, om, float(energy), accepted, iterations, sims,
                         time.perf_counter() - t0, stop or str(res.message))
