"""Reference schedules on an OCP's cycle, simulated on the full model with the thesis's velocity PI.

* :func:`thesis_baseline`: the thesis's fixed 100 ms alternation (thesis
  section 7.4), each cylinder given half the time whatever it needs;
* :func:`sequential_baseline`: a hand-made few-switch schedule: between two
  target times each moving cylinder is connected once, for a share of the
  interval proportional to the oil volume it must displace (distance times
  piston area, Eq. 2.15), with the velocity reference that covers the
  distance in that time.

Both serve as the "never worse than" references of the optimiser and as warm
starts of its relaxation (the relaxation is non-convex: starting from both
and keeping the better local optimum is cheap insurance).

* :func:`conventional_baseline`: the conventional valve-controlled circuit
  (constant-pressure pump, one 4/3 proportional valve per cylinder, thesis
  chapter 6) with its position loop on the same cycle: both cylinders follow
  the straight paths between their targets at the same time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.control.joystick import flow_duties
from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.control.position import close_valve_position_loop
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.bundled import DEFAULT_GAINS as BUNDLED_GAINS
from iehec_ocp.io.bundled import bundled_file
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology, proportional_roles
from iehec_ocp.ocp.models import relief_setting
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.signals import cylinder_positions
from iehec_ocp.ocp.verification import Verification, assess_result
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationResult, Simulator, default_tolerances

__all__ = ["DEFAULT_GAINS", "thesis_baseline", "sequential_baseline", "flow_sharing_baseline", "sequential_modes",
           "straight_paths", "ConventionalRun", "conventional_baseline", "REFERENCE_RTOL", "reference_tolerances"]

DEFAULT_GAINS = bundled_file(BUNDLED_GAINS)  #: the bundled thesis gains (beside the package, not the working folder)


def thesis_baseline(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray,
                    *, gains: PIGains | str | Path = DEFAULT_GAINS,
                    period: float = 0.1) -> tuple[Verification, Schedule]:
    """The thesis schedule on the problem's cycle, simulated on the full model.

    Valves alternate cylinder 1, 2, ... every ``period``; each cylinder's
    velocity reference between two of its targets is the distance over the
    time, times the number of cylinders (it is connected that fraction of
    the time); the thesis's velocity PI with feed-forward sets the speed.

    Parameters
    ----------
    plant : SystemModel
        The full model (valve dynamics).
    problem : OcpProblem
        The cycle, targets and constraints.
    x0 : numpy.ndarray
        Initial state of ``plant``.
    params : numpy.ndarray
        Parameter vector of ``plant``.
    gains : PIGains or str or Path, optional
        Velocity-PI gains, or a gains file.
    period : float, optional
        Valve alternation period [s].

    Returns
    -------
    verification : Verification
        The schedule replayed on the full model (energy, target errors).
    schedule : Schedule
        The thesis schedule (valve commands and velocity references).
    """
    topo = iehec_topology(plant, params)
    n_cyl = len(topo.cylinders)
    times, modes = alternating_modes(problem.horizon, period, n_cyl)
    valves = mode_schedule(topo, times, modes)
    starts, vel = straight_paths(problem, cylinder_positions(plant, topo, x0, params))
    refs = {f"{c}.v_ref": v * n_cyl for c, v in vel.items()}
    return _run_with_pi(plant, problem, x0, params, valves.merged(Schedule(starts, refs)), gains)


#: Integration tolerance of the PI reference runs (rtol = atol) on a load that converges at it (the mass
#: loads: the relaxation's warm starts of issue 6 were measured on these runs).
REFERENCE_RTOL = 1e-4


def reference_tolerances(plant: SystemModel) -> tuple[float, float]:
    """Integration tolerances of the PI reference runs.

    :data:`REFERENCE_RTOL`, or the load's recommended tolerances when they are tighter than
    ``REFERENCE_RTOL / 10`` (the crane's, rtol 1e-6 and atol 1e-7: its boom modes are not converged
    at 1e-4, a crane cycle's energy is then off by an order of magnitude).

    Parameters
    ----------
    plant : SystemModel
        The full model.

    Returns
    -------
    tuple of float
        ``(rtol, atol)``.
    """
    rtol, atol = default_tolerances(plant)
    return (rtol, atol) if rtol < REFERENCE_RTOL / 10 else (REFERENCE_RTOL, REFERENCE_RTOL)


def _run_with_pi(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray, sched: Schedule,
                 gains: PIGains | str | Path) -> tuple[Verification, Schedule]:
    """Simulate valve commands and velocity references with the thesis's velocity PI, on the full model."""
    loop = close_velocity_loop(plant, gains if isinstance(gains, PIGains) else load_gains(gains))
    x0_loop = np.concatenate([x0, np.zeros(loop.nx - plant.nx)])
    rtol, atol = reference_tolerances(plant)
    sim = Simulator(loop, rtol=rtol, atol=atol, dt_out=2e-3)
    res = sim.run(sched, problem.horizon, x0=x0_loop, params=params)
    relief = relief_setting(plant, params) - problem.relief_margin
    return assess_result(res, loop, problem, relief), sched



def sequential_modes(plant: SystemModel, problem: OcpProblem, x0: np.ndarray,
                     params: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The few-switch schedule: mode start times, modes (1-based cylinder, 0 = none) and velocity references.

    Between consecutive target times every cylinder's path is the straight
    line to its next target; the interval is shared between the moving
    cylinders in proportion to their displaced volume ``|dx| A`` (whole
    slots, each block at least the minimum dwell), blocks ordered so that
    the last cylinder of one interval is the first of the next.

    Parameters
    ----------
    plant : SystemModel
        The full model (valve dynamics).
    problem : OcpProblem
        The cycle, targets and constraints.
    x0 : numpy.ndarray
        Initial state of ``plant``.
    params : numpy.ndarray, optional
        Parameter vector of ``plant``.

    Returns
    -------
    times : ndarray
        Block start times [s].
    modes : ndarray of int
        Cylinder per block (1-based, netlist order; 0 = all valves closed).
    refs : dict
        ``"<cyl>.v_ref"`` -> velocity reference per block [m/s].
    """
    topo = iehec_topology(plant, params)
    cyls = topo.cylinders
    slot = problem.slot
    dwell = max(int(np.ceil((problem.min_dwell or 0.0) / slot - 1e-9)), 1)
    starts, vel = straight_paths(problem, cylinder_positions(plant, topo, x0, plant.p0 if params is None else params))
    ends = np.append(starts[1:], problem.horizon)
    times, modes, refs = [], [], {f"{c.name}.v_ref": [] for c in cyls}
    last_first = 0
    for q, (a, b) in enumerate(zip(starts, ends, strict=True)):
        n_slots = int(round((b - a) / slot))
        moves = [(k, c, vel[c.name][q] * (b - a), abs(vel[c.name][q] * (b - a)) * c.area_line1)
                 for k, c in enumerate(cyls) if abs(vel[c.name][q] * (b - a)) > 1e-9]
        if not moves or n_slots < 1:
            times.append(a)
            modes.append(0)
            for c in cyls:
                refs[f"{c.name}.v_ref"].append(0.0)
            continue
        if len(moves) > 1 and moves[-1][0] == last_first:  # continue with the cylinder that ended the last one
            moves = moves[::-1]
        vol = np.array([m[3] for m in moves])
        share = np.maximum(np.round(n_slots * vol / vol.sum()).astype(int), min(dwell, n_slots // len(moves)))
        share[-1] = n_slots - share[:-1].sum()
        t_b = a
        for (k, c, dx, _), n in zip(moves, share, strict=True):
            if n <= 0:
                continue
            times.append(t_b)
            modes.append(k + 1)
            for c2 in cyls:
                refs[f"{c2.name}.v_ref"].append(dx / (n * slot) if c2.name == c.name else 0.0)
            t_b += n * slot
        last_first = moves[-1][0]
    return np.array(times), np.array(modes, int), {k: np.array(v) for k, v in refs.items()}


def sequential_baseline(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray,
                        *, gains: PIGains | str | Path = DEFAULT_GAINS) -> tuple[Verification, Schedule]:
    """The few-switch schedule of :func:`sequential_modes` with the thesis's velocity PI, on the full model.

    Parameters
    ----------
    plant : SystemModel
        The full model (valve dynamics).
    problem : OcpProblem
        The cycle, targets and constraints.
    x0 : numpy.ndarray
        Initial state of ``plant``.
    params : numpy.ndarray
        Parameter vector of ``plant``.
    gains : PIGains or str or Path, optional
        Velocity-PI gains, or a gains file.

    Returns
    -------
    verification : Verification
        The schedule replayed on the full model (energy, target errors).
    schedule : Schedule
        The few-switch schedule (valve commands and velocity references).
    """
    times, modes, refs = sequential_modes(plant, problem, x0, params)
    valves = mode_schedule(iehec_topology(plant, params), times, modes)
    return _run_with_pi(plant, problem, x0, params, valves.merged(Schedule(times, refs)), gains)


def flow_sharing_baseline(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray,
                          *, gains: PIGains | str | Path = DEFAULT_GAINS, period: float = 0.1,
                          min_duty: float = 0.15) -> tuple[Verification, Schedule]:
    """Flow-proportional time sharing (the joystick layer's, thesis section 5.5) on the problem's cycle.

    The Cartesian joystick layer maps a tip-velocity command to cylinder velocities and shares each
    valve period between the cylinders in proportion to the flows they need
    (:func:`~iehec_ocp.control.joystick.flow_duties`, ``Q_i = a_1 |v_i|``, each at least ``min_duty``).
    On a cycle given by cylinder targets the tip command of the straight cylinder paths maps back to
    those paths, so this is that controller on the cycle: per interval between target times the
    duties of the straight-path velocities; in each period the cylinders connected in netlist order
    for their duty; each one's velocity reference its path velocity over its duty; the velocity PI.

    Parameters
    ----------
    plant : SystemModel
        The full model (valve dynamics).
    problem : OcpProblem
        The cycle, targets and constraints.
    x0 : numpy.ndarray
        Initial state of ``plant``.
    params : numpy.ndarray
        Parameter vector of ``plant``.
    gains : PIGains or str or Path, optional
        Velocity-PI gains, or a gains file.
    period : float, optional
        Valve period [s] (the joystick layer's 100 ms).
    min_duty : float, optional
        Smallest duty of a cylinder.

    Returns
    -------
    verification : Verification
        The schedule replayed on the full model.
    schedule : Schedule
        Valve commands and velocity references.
    """
    topo = iehec_topology(plant, params)
    cyls = topo.cylinders
    starts, vel = straight_paths(problem, cylinder_positions(plant, topo, x0, params))
    ends = np.append(starts[1:], problem.horizon)
    times, modes, ref_t = [], [], []
    refs: dict[str, list[float]] = {f"{c.name}.v_ref": [] for c in cyls}
    for q, (a, b) in enumerate(zip(starts, ends, strict=True)):
        v = np.array([vel[c.name][q] for c in cyls])
        duty = flow_duties([c.area_line1 * abs(vi) for c, vi in zip(cyls, v, strict=True)], min_duty=min_duty)
        ref_t.append(a)
        for c, vi, d in zip(cyls, v, duty, strict=True):
            refs[f"{c.name}.v_ref"].append(vi / d)  # connected a share d of the time: the mean is vi
        n_periods = max(int(round((b - a) / period)), 1)
        for k in range(n_periods):
            t = a + k * (b - a) / n_periods
            for i, d in enumerate(duty):
                times.append(t)
                modes.append(i + 1)
                t += d * (b - a) / n_periods
    valves = mode_schedule(topo, np.array(times), np.array(modes, int))
    sched = valves.merged(Schedule(np.array(ref_t), {k: np.array(x) for k, x in refs.items()}))
    return _run_with_pi(plant, problem, x0, params, sched, gains)


def straight_paths(problem: OcpProblem, x_start: dict[str, float]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Velocities of the straight paths between each cylinder's targets, per interval between target times.

    Parameters
    ----------
    problem : OcpProblem
        The cycle (targets and their times).
    x_start : dict
        Cylinder -> start position [m].

    Returns
    -------
    times : ndarray
        Interval start times [s] (``0`` and every target time before the horizon).
    velocities : dict
        Cylinder -> velocity per interval [m/s] (0 after its last target).
    """
    edges = sorted({0.0, problem.horizon} | {t.time for t in problem.targets})
    vel = {}
    for c, x in x_start.items():
        v = np.zeros(len(edges) - 1)
        t_prev, x_prev = 0.0, x
        for t in sorted((t for t in problem.targets if t.cylinder == c), key=lambda t: t.time):
            for k, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
                if t_prev - 1e-9 <= a and b <= t.time + 1e-9:
                    v[k] = (t.position - x_prev) / (t.time - t_prev)
            t_prev, x_prev = t.time, t.position
        vel[c] = v
    return np.array(edges[:-1]), vel


@dataclass
class ConventionalRun:
    """The conventional circuit on an OCP's cycle.

    Attributes
    ----------
    result : SimulationResult
        The simulation (position loop closed).
    energy : float
        Electric energy of all its sources over the cycle [J] (the constant-pressure pump).
    target_errors : dict
        ``"<cyl>@<t>"`` -> signed position error [m].
    """

    result: SimulationResult
    energy: float
    target_errors: dict


def conventional_baseline(problem: OcpProblem, plant: SystemModel, x_start: dict[str, float]) -> ConventionalRun:
    """The conventional valve-controlled circuit with its position loop on the problem's cycle.

    Parameters
    ----------
    problem : OcpProblem
        The cycle (targets); its ``[params]`` overrides that exist in the
        conventional model (the loads) are applied to it too.
    plant : SystemModel
        The conventional circuit (open loop), e.g. ``models/conventional_mass.toml``.
    x_start : dict
        Cylinder -> start position [m] (the OCP's initial state).

    Returns
    -------
    ConventionalRun
        The simulation, its electric energy [J] and the target errors [m].
    """
    loop = close_valve_position_loop(plant)
    names = [r.cylinder for r in proportional_roles(plant)]
    missing = sorted({t.cylinder for t in problem.targets} - set(names))
    if missing:
        raise ValueError(f"{plant.name}: the conventional circuit has no cylinder {missing}; it drives {names}")
    times, vel = straight_paths(problem, {c: x_start[c] for c in names})
    sched = Schedule(times, {f"{c}.v_avg": vel[c] for c in names})
    over = dict(problem.params)
    load = plant.topology.load if plant.topology is not None else None
    if problem.payload is not None and load is not None:  # [problem] payload_kg on the same load parameters
        over.update({f"{s.payload}": problem.payload for s in load.slots if s.payload and s.payload not in over})
    params = loop.params_with({k: v for k, v in over.items() if k in loop.param_index})
    x0 = loop.state_with({f"ref.{c}.x": x_start[c] for c in names},
                         loop.state_with_positions({c: x_start[c] for c in names}, params))
    res = Simulator(loop, dt_out=2e-3).run(sched, problem.horizon, x0=x0, params=params)
    topo = loop.topology
    errs = {f"{t.cylinder}@{t.time:g}s": float(np.interp(t.time, res.t, res[topo.cylinder(t.cylinder).position]))
            - t.position for t in problem.targets}
    return ConventionalRun(res, energy_account(res).electric.get("total", 0.0), errs)
