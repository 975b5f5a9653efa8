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

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.optimize import BFGS, Bounds, LinearConstraint, NonlinearConstraint, minimize

from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE
from iehec_ocp.ocp.parallel import run_parallel
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.profile_layout import ANGLE_FACTOR_BOUNDS, ProfileLayout, stage_at
from iehec_ocp.ocp.verification import Verification, path_limit_slacks
from iehec_ocp.simulation.simulator import SimulationError

__all__ = ["ProfileResult", "shoot_profiles", "PROFILE_BUDGET", "TARGET_SHARE", "STALL_RUNS"]

#: Relative forward-difference step of the gradients (the full model's tolerance is 1e-6).
FD_STEP = 1e-3
#: The optimiser aims at this share of each target's tolerance, as the fixed-mode NLPs do (the same
#: target window as the relaxation's).  Measured on the crane comparison cycle: with 0.8 the accepted
#: schedule used 13.29 kJ with the lift 4.64 mm short of a 5 mm tolerance; with 0.5, 13.43 kJ and
#: every target within 1.6 mm.
TARGET_SHARE = TOLERANCE_SHARE
#: Initial trust radius in ``z`` (angle factors, ramp and cut shares are all of order 1).  Measured on the
#: crane comparison cycle (75 s, parallel gradients): 0.05 accepted 15.11 kJ, 0.15 14.25 kJ and still
#: improving, 0.3 stalled on a cavitating chamber (the lowest pressure is flat on the vapour floor).
TRUST_RADIUS = 0.15
#: Full-model runs without a better accepted schedule after which the search stops.
STALL_RUNS = 120
#: Wall time of the search [s] (and, in ``optimize``, of the relaxation beside it): the issue's 120 s from
#: the start, less the references (3-4 s) and the overrun of the last iteration (up to 11 runs, 5 s), with
#: room for a loaded machine.  Measured on the crane comparison cycle: 14.35 kJ, still improving at 75 s.
PROFILE_BUDGET = 75.0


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
        ``trust-constr`` iterations.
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


#: Scales of the path limits' slacks in the constraint vector [m, rad, m/s].  Each scaled slack is capped
#: at 1: a limit farther than its scale does not act.  Measured on the crane comparison cycle: with the
#: stroke-margin and joint-limit slacks uncapped (3 and 20 scaled, far from binding) the interior-point
#: iterates took another way and no run was accepted in 75 s (14.07 kJ, -1.0 bar).
LIMIT_SCALES = {"stroke margin": 1e-3, "joint limits": 1e-2, "tip speed": 0.1}


def _constraint_names(problem: OcpProblem) -> list[str]:
    """Names of the entries of :func:`_measures` (progress lines)."""
    names = [f"{t.cylinder}@{t.time:g}s {side}" for side in ("high", "low") for t in problem.targets]
    names += ["p_max", "p_min", "v_max", "n_max"]
    used = {"stroke margin": problem.stroke_margin > 0, "joint limits": bool(problem.joint_limits),
            "tip speed": problem.tip_speed_max is not None}
    return names + [k for k in LIMIT_SCALES if used[k]]


def _measures(ver: Verification, problem: OcpProblem, p_max: float, omega: np.ndarray, n_max: float,
              share: float) -> np.ndarray:
    """Scaled constraint values (>= 0 where met) of one full-model run."""
    tol = np.array([t.tolerance for t in problem.targets])
    err = np.array(list(ver.target_errors.values()))
    slacks = path_limit_slacks(ver.result, ver.result.system, problem)
    return np.concatenate([
        (share * tol - err) / tol, (share * tol + err) / tol,   # each target within share * tolerance
        [(p_max - ver.max_pressure) / 1e6,                      # [10 bar]
         (ver.min_pressure - problem.p_min) / 1e5,              # [bar]
         10.0 * (problem.v_max - ver.max_speed) / problem.v_max,
         10.0 * (n_max - float(np.max(np.abs(omega), initial=0.0))) / n_max],
        [min(slacks[k] / LIMIT_SCALES[k], 1.0) for k in LIMIT_SCALES if k in slacks]])  # flat when far (note)


def _calibrate(layout: ProfileLayout, z: np.ndarray, problem: OcpProblem,
               verify: Callable[[np.ndarray, np.ndarray, np.ndarray], Verification], log: Callable[[str], None],
               passes: int = 4) -> np.ndarray:
    """Scale each stage's shaft angle until its target is met on the full model (a few secant passes).

    Stage ``j`` serves its cylinder's target at the end of its interval; an error ``e`` there asks
    for the travel ``dx - e`` instead of ``dx`` (the travel is nearly proportional to the shaft
    angle, Eq. 3.2).  A run that leaves the model's validity (a boom driven into its end stop)
    shrinks by 10 % the angle of the stage running at the failure time (every angle when the message
    names no time) and caps it below the failed value.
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
            j = stage_at(layout, z, exc)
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
                   max_iter: int = 40, time_budget: float = PROFILE_BUDGET, share: float = TARGET_SHARE,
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
    names = _constraint_names(problem)
    n_g = len(names)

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
            best.update(energy=e, z=np.array(z, float), sims=sims)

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
            f"{float(np.min(g)):+.3f} ({names[int(np.argmin(g))]}), best accepted "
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
