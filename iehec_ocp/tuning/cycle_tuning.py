"""Tuning by the nonlinear thesis cycle: the tracking metric and the gains that minimise it.

:func:`cycle_iae` measures how well a closed velocity loop tracks its reference over a thesis-cycle
run (the IAE of the connected cylinder's velocity and the growth of the error from one period to
the next); :func:`tune_cycle_iae` searches the PI gains that minimise it on the full nonlinear
model subject to ``Ms <= Ms_max`` on the linearised grid (the ``cycle_iae`` method of a tuning run,
:mod:`iehec_ocp.tuning.run`).
"""

from __future__ import annotations

import math

import control
import numpy as np

from iehec_ocp.analysis.frequency import loop_metrics
from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.simulator import SimulationResult, Simulator
from iehec_ocp.tuning.migo import tune_migo
from iehec_ocp.tuning.pi_design import PIDesign

__all__ = ["cycle_iae", "tune_cycle_iae"]


def tune_cycle_iae(system: SystemModel, plants: list[control.StateSpace], *, Ms_max: float = 1.4,
                   duration: float = 4.0, start: PIDesign | None = None, hand: PIGains | None = None,
                   max_evaluations: int = 60, progress: bool = False) -> PIDesign:
    """Gains that minimise the nonlinear thesis-cycle IAE subject to ``Ms <= Ms_max`` on the grid.

    The objective is :func:`cycle_iae` of a ``duration``-second thesis cycle
    simulated on the full nonlinear model (the PI integrates the valve/shaft
    lag after every switch, which no linear criterion sees); the constraint is
    the maximum sensitivity of every grid plant, evaluated on the exact
    linearisations.  Nelder-Mead on (log Kp, log Ki) with an exact-penalty
    for the Ms constraint, started from ``start`` (default: MIGO); the best
    feasible point evaluated is returned.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    plants : list of control.StateSpace
        Linearised loop plants of the grid (for the Ms constraint).
    Ms_max : float, optional
        Bound on the maximum sensitivity [-].
    duration : float, optional
        Length of the simulated thesis cycle [s].
    start : PIDesign, optional
        Start of the search (default: the MIGO design).
    hand : PIGains, optional
        Gains whose feed-forward and tracking time are kept.
    max_evaluations : int, optional
        Most cycle simulations.
    progress : bool, optional
        Print one line per evaluation.

    Returns
    -------
    PIDesign
        The best feasible gains found, with their metrics on the grid.
    """
    from scipy.optimize import minimize

    topo = iehec_topology(system)
    cyc = thesis_cycle(topo, duration=duration)
    start = start or tune_migo(plants, Ms_max=Ms_max)
    base = hand or PIGains(0.0, 0.0)
    best = {"J": math.inf, "z": None}
    history = []

    def worst_ms(kp, ki):
        C = PIGains(kp, ki).controller()
        return max(loop_metrics(G, C).Ms for G in plants)

    def objective(z):
        kp, ki = float(np.exp(z[0])), float(np.exp(z[1]))
        ms = worst_ms(kp, ki)
        if ms > Ms_max:
            return 1e3 * (1 + ms - Ms_max)
        gains = PIGains(kp, ki, base.feedforward, base.tracking_time)
        try:
            r = Simulator(close_velocity_loop(system, gains)).run(cyc.schedule, cyc.duration)
        except Exception:  # noqa: BLE001 - a failed simulation is an infeasible point
            return 1e3
        J = cycle_iae(r)[0]
        history.append((kp, ki, ms, J))
        if progress:
            print(f"    cycle-IAE tuning: Kp = {kp:8.1f}, Ki = {ki:9.1f}, Ms = {ms:.3f}, IAE = {J:.5f} m",
                  flush=True)
        if J < best["J"]:
            best.update(J=J, z=(kp, ki, ms))
        return J

    z0 = np.log([max(start.gains.kp, 1.0), max(start.gains.ki, 1.0)])
    minimize(objective, z0, method="Nelder-Mead",
             options={"maxfev": max_evaluations, "xatol": 0.02, "fatol": 1e-5, "initial_simplex":
                      np.array([z0, z0 + [0.7, 0.0], z0 + [0.0, -0.7]])})
    if best["z"] is None:
        raise RuntimeError("cycle-IAE tuning found no gains with Ms <= Ms_max whose cycle simulates")
    kp, ki, ms = best["z"]
    gains = PIGains(kp, ki, source="cycle_iae")
    return PIDesign(gains, method="cycle_iae", metrics=tuple(loop_metrics(G, gains.controller()) for G in plants),
                    info={"objective_iae_m": best["J"], "worst_Ms": ms, "evaluations": len(history),
                          "cycle_duration_s": duration, "start": (start.gains.kp, start.gains.ki)})


def cycle_iae(result: SimulationResult, period: float = 10.0) -> tuple[float, float]:
    """Tracking of a thesis-cycle run, independent of the controller's internals.

    Returns the IAE [m] of the connected cylinder's velocity against its
    reference ``v_ref`` (each cylinder weighted by its valve commands), and
    the ratio of the largest such error in the second period of the (periodic)
    cycle to that in the first: a growing oscillation shows as a ratio well
    above 1.

    Parameters
    ----------
    result : SimulationResult
        A thesis-cycle run of the closed velocity loop.
    period : float, optional
        Period of the cycle [s].

    Returns
    -------
    iae : float
        IAE of the connected cylinder's velocity [m].
    growth : float
        Largest error in the second period over that in the first [-].
    """
    s = result.system
    topo = iehec_topology(s)
    err = np.zeros_like(result.t)
    for c in topo.cylinders:
        w = sum(result.input(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        err += w * np.abs(result.input(f"{c.name}.v_ref") - result[f"{c.name}.v"])
    # the same phase of two periods, away from the start and from the reversals
    first = (result.t > 0.2 * period) & (result.t < 0.5 * period)
    second = (result.t > 1.2 * period) & (result.t < 1.5 * period)
    growth = float(err[second].max() / max(err[first].max(), 1e-12)) if second.any() else float("nan")
    return float(np.trapezoid(err, result.t)), growth
