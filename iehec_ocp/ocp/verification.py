"""Verification of a schedule on the full nonlinear model, and the schedule of a mode sequence.

A schedule (shaft-speed reference and every valve command per slot) is
replayed open loop by the foundation's simulator on the full model (valve
signal dynamics, all compressible volumes); target errors, constraint
violations (pressures, piston speed, relief flow; where the problem sets them
the stroke margin, the joint limits and the tip speed: :func:`path_limit_slacks`) and the energy account
are reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.tip_targets import tip_errors
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationResult, Simulator

__all__ = ["Verification", "modes_to_schedule", "verify_schedule", "assess_result", "path_limit_slacks",
           "main_relief_valves"]


@dataclass
class Verification:
    """A schedule replayed on the full model.

    Attributes
    ----------
    result : SimulationResult
        The simulation.
    energy_iehec : float
        IEHEC electric energy (0.90 / 0.86 rule) [J].
    energy_boost : float
        Boost-pump electric energy [J] (constant, not optimised).
    drawn, regenerated : float
        IEHEC energy drawn and returned [J].
    bound : float
        Physical bound of the simulated motion [J].
    target_errors : dict
        ``"<cyl>@<t>"`` -> signed position error [m].
    targets_met : bool
        Every ``|error| <= tolerance`` (times ``target_slack``).
    max_pressure, min_pressure : float
        Extremes over the main nodes [Pa].
    max_speed : float
        Largest piston speed [m/s].
    relief_volume : float
        Oil over the main relief valve [m^3] (0 if it stays closed).
    violations : dict
        Constraint name -> amount by which it is violated (0 = met).
    tip_errors : dict
        ``"tip@<t>s"`` -> distance of the tip from each tip target's point [m] (the cylinder targets
        they were resolved into carry the tolerance).
    balance : float
        ``|residual| / |electric energy|`` of the energy account (the account closes to the
        integration tolerance).
    """

    result: SimulationResult
    energy_iehec: float
    energy_boost: float
    drawn: float
    regenerated: float
    bound: float
    target_errors: dict
    targets_met: bool
    max_pressure: float
    min_pressure: float
    max_speed: float
    relief_volume: float
    violations: dict
    tip_errors: dict = field(default_factory=dict)
    balance: float = 0.0

    @property
    def feasible(self) -> bool:
        """Targets and constraints met on the full model."""
        return self.targets_met and all(v <= 0 for v in self.violations.values())


def modes_to_schedule(modes: tuple[Mode, ...], slot_modes, slot_lengths, omega_ref,
                      pump: str = "iehec") -> Schedule:
    """The schedule file of a solution: ``<pump>.omega_ref`` and every valve command per slot.

    One row per slot, plus a closing row at the end of the horizon (all valves closed, zero speed reference).

    Parameters
    ----------
    modes : tuple of Mode
        The modes.
    slot_modes : array_like of int
        Mode per slot.
    slot_lengths : array_like
        Slot lengths [s].
    omega_ref : array_like
        Shaft-speed reference per slot [rad/s].
    pump : str, optional
        Name of the IEHEC pump component.

    Returns
    -------
    Schedule
        The schedule.
    """
    slot_modes = np.asarray(slot_modes, int)
    h = np.asarray(slot_lengths, float)
    t = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    vals = {f"{pump}.omega_ref": np.asarray(omega_ref, float)}
    for name in modes[0].commands:
        vals[name] = np.array([modes[m].commands[name] for m in slot_modes])
    # drop zero-length slots so that the times increase strictly; a last row at the end of the horizon
    # (valves closed, shaft at rest) makes ``iehec-ocp simulate --schedule`` replay the whole horizon
    keep = [i for i in range(len(t)) if h[i] > 1e-12]
    t_end = float(np.sum(h))
    return Schedule(np.append(t[keep], t_end), {k: np.append(v[keep], 0.0) for k, v in vals.items()})


def verify_schedule(plant: SystemModel, problem: OcpProblem, schedule: Schedule, x0: np.ndarray,
                    params: np.ndarray, *, p_max: float, rtol: float | None = None) -> Verification:
    """Replay ``schedule`` on the full model and check targets and constraints.

    Parameters
    ----------
    plant : SystemModel
        The full model.
    problem : OcpProblem
        Targets and constraints.
    schedule : Schedule
        The schedule to replay.
    x0 : numpy.ndarray
        Initial state of ``plant``.
    params : numpy.ndarray
        Parameter vector of ``plant``.
    p_max : float
        Upper pressure bound [Pa].
    rtol : float, optional
        Integrator tolerance (``atol = rtol``); default: the model's converged tolerances
        (:func:`~iehec_ocp.simulation.simulator.default_tolerances`: the crane's boom modes need
        rtol 1e-6, atol 1e-7; at 1e-4 a crane cycle's energy is off by an order of magnitude).

    Returns
    -------
    Verification
        Energies, target errors and constraint violations of the replay.
    """
    sim = Simulator(plant, rtol=rtol, atol=rtol, dt_out=2e-3)
    res = sim.run(schedule, problem.horizon, x0=x0, params=params)
    return assess_result(res, plant, problem, p_max)


def assess_result(res: SimulationResult, plant: SystemModel, problem: OcpProblem, p_max: float) -> Verification:
    """Target errors, constraint violations and energy account of a run on the problem's cycle.

    Target errors are taken on the cylinders' position signals.

    Parameters
    ----------
    res : SimulationResult
        Simulation of ``plant``.
    plant : SystemModel
        The full model.
    problem : OcpProblem
        Targets and constraints.
    p_max : float
        Upper pressure bound [Pa].

    Returns
    -------
    Verification
        The assessment.
    """
    topo = iehec_topology(plant, res.params)
    errs = {}
    met = True
    for t in problem.targets:
        x = float(np.interp(t.time, res.t, res[topo.cylinder(t.cylinder).position]))
        e = x - t.position
        errs[f"{t.cylinder}@{t.time:g}s"] = e
        met &= abs(e) <= t.tolerance
    nodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
    pmax = max(float(np.max(res[f"{n}.p"])) for n in nodes)
    pmin = min(float(np.min(res[f"{n}.p"])) for n in nodes)
    vmax = max(float(np.max(np.abs(res[c.velocity]))) for c in topo.cylinders)
    relief = main_relief_valves(plant)
    relief_vol = sum(float(np.trapezoid(np.clip(res[f"{n}.Q"], 0, None), res.t)) for n in relief)
    acc = energy_account(res)
    viol = {"pressure max": max(pmax - p_max, 0.0), "pressure min": max(problem.p_min - pmin, 0.0),
            "piston speed": max(vmax - problem.v_max, 0.0),
            "relief flow": relief_vol if relief_vol > 1e-9 else 0.0}  # m^3; below 1 mm^3 is numerical noise
    viol.update({k: max(-v, 0.0) for k, v in path_limit_slacks(res, plant, problem).items()})
    tips = tip_errors(res, problem.tip_targets)
    balance = abs(acc.residual) / max(abs(acc.electric.get("total", 0.0)), 1e-12)
    return Verification(res, acc.electric.get("iehec", 0.0), acc.electric.get("boost", 0.0), acc.electric_drawn,
                        acc.electric_regenerated, acc.bound, errs, bool(met), pmax, pmin, vmax, relief_vol, viol,
                        tips, balance)


def path_limit_slacks(res: SimulationResult, plant: SystemModel, problem: OcpProblem) -> dict[str, float]:
    """The smallest distance of a run from the problem's stroke margin, joint limits and tip-speed limit.

    Only the limits the problem sets are reported, each as its smallest slack over the run (negative
    where the limit is broken): ``"stroke margin"`` [m] (each cylinder within ``[margin, stroke -
    margin]`` from its first target on, as the optimiser's slot bounds), ``"joint limits"`` [rad]
    (the angle of the joint a cylinder drives) and ``"tip speed"`` [m/s] (the tip outputs differenced
    on the output grid).

    Parameters
    ----------
    res : SimulationResult
        Simulation of ``plant``.
    plant : SystemModel
        The full model.
    problem : OcpProblem
        The limits.

    Returns
    -------
    dict
        Limit name -> smallest slack.
    """
    topo = iehec_topology(plant, res.params)
    out: dict[str, float] = {}
    if problem.stroke_margin > 0:
        slack = np.inf
        for c in topo.cylinders:
            first = min((t.time for t in problem.targets if t.cylinder == c.name), default=None)
            if first is not None:
                x = np.asarray(res[c.position])[res.t >= first - 1e-9]
                slack = min(slack, float(np.min(x - problem.stroke_margin)),
                            float(np.min(c.stroke - problem.stroke_margin - x)))
        out["stroke margin"] = slack
    if problem.joint_limits:
        slack = np.inf
        for cyl, (lo, hi) in problem.joint_limits.items():
            angle = np.asarray(res[plant.topology.load.slot(topo.cylinder(cyl).slot).position_state])
            slack = min(slack, float(np.min(angle - lo)), float(np.min(hi - angle)))
        out["joint limits"] = slack
    if problem.tip_speed_max is not None:
        speed = np.hypot(np.diff(res["load.tip_x"]), np.diff(res["load.tip_y"])) / np.diff(res.t)
        out["tip speed"] = problem.tip_speed_max - float(np.max(speed, initial=0.0))
    return out


def main_relief_valves(plant: SystemModel) -> list[str]:
    """Names of the relief valves outside the charge circuit.

    Parameters
    ----------
    plant : SystemModel
        The circuit.

    Returns
    -------
    list of str
        Relief valve names.
    """
    return list(plant.topology.hydraulics.main_reliefs)

