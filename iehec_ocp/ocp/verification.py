"""Verification of a schedule on the full nonlinear model, and the schedule of a mode sequence.

A schedule (shaft-speed reference and every valve command per slot) is
replayed open loop by the foundation's simulator on the full model (valve
signal dynamics, all compressible volumes); target errors, constraint
violations (pressures, piston speed, relief flow) and the energy account are
reported.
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

__all__ = ["Verification", "modes_to_schedule", "verify_schedule", "assess_result", "main_relief_valves"]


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
    tips = tip_errors(res, problem.tip_targets)
    balance = abs(acc.residual) / max(abs(acc.electric.get("total", 0.0)), 1e-12)
    return Verification(res, acc.electric.get("iehec", 0.0), acc.electric.get("boost", 0.0), acc.electric_drawn,
                        acc.electric_regenerated, acc.bound, errs, bool(met), pmax, pmin, vmax, relief_vol, viol,
                        tips, balance)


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

