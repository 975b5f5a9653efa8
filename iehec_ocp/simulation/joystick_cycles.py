"""Joystick cycles of the log crane on the IEHEC circuit and their evaluation.

Thesis section 5.5, Fig. 5.5: the Cartesian layer of
:mod:`iehec_ocp.control.joystick` turns joystick tip-velocity commands into
the velocity references of the two cylinders, which share the one IEHEC
through the fast on/off valves.  What is here:

* :func:`joystick_line_cycle`: a demo cycle, the tip along a straight line
  and back, with the valve time sharing; :func:`travel_cycle`: the thesis's
  comparison cycle (each cylinder 0.2 m in 5 s and back, section 7.4).
* :func:`path_tracking_error`: how far the simulated tip left the line.
* :func:`joystick_simulation`: closed loop + Cartesian layer + cycle in one
  call (what ``iehec-ocp simulate ... --cycle joystick`` needs).

Integration tolerance: the crane's defaults (rtol 1e-6, atol 1e-7 on the
scaled states, :func:`~iehec_ocp.simulation.simulator.default_tolerances`).
Every valve switch lets the heavy booms (an effective mass of 50 .. 260 t on
the lift rod, 87 t at the initial pose, about 1 t on the tilt rod) cavitate a
chamber for a moment; at 1e-4 the results are not converged (pistons stuck or
runaway).  With the crane-tuned gains the defaults are within 0.02 mm of
rtol 1e-8; with the thesis gains the boom rings between relief and cavitation
and no tolerance converges (see the README's benchmarks).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.joystick import (
    CYLINDER_SLOTS,
    SINGULAR_BAND,
    TIP_INPUTS,
    cartesian_control,
    crane_values,
    cylinder_velocity_map,
    flow_duties,
)
from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.loads.crane.geometry import CylinderMount, joint_angle_from_stroke, stroke_position
from iehec_ocp.loads.crane.inverse import inverse_kinematics
from iehec_ocp.loads.crane.jacobians import check_singularity
from iehec_ocp.loads.crane.kinematics import CraneLinks, tip_position
from iehec_ocp.loads.crane.parameters import default_values, links_from_params, mounts_from_params
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.simulation.cycles import Cycle
from iehec_ocp.simulation.simulator import SimulationResult

__all__ = [
    "JoystickCycle",
    "joystick_line_cycle",
    "travel_cycle",
    "PathTrackingError",
    "path_tracking_error",
    "joystick_simulation",
]

# ----------------------------------------------------------------- cycles --
@dataclass(frozen=True, eq=False)
class JoystickCycle(Cycle):
    """A :class:`~iehec_ocp.simulation.cycles.Cycle` of tip-velocity commands with its planned path.

    Attributes
    ----------
    start, end : ndarray (2,)
        Ends of the straight line [m], base frame (origin joint 1).
    t_plan : ndarray (n,)
        Times of the planned tip positions [s] (the valve-period grid).
    tip_plan : ndarray (n, 2)
        Planned tip positions [m] (the commanded velocity integrated; linear
        in between).
    duties : ndarray (n - 1, 2)
        Duties ``(d_lift, d_tilt)`` of each valve period.
    split : str
        ``"flow"`` or ``"alternate"``.
    """

    start: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    end: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    t_plan: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(1))
    tip_plan: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 2)))
    duties: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    split: str = "flow"

    def reference(self, t) -> np.ndarray:
        """Planned tip position at times ``t`` [m], shape (len(t), 2).

        Parameters
        ----------
        t : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
            Planned tip positions [m], shape ``(len(t), 2)``, interpolated linearly.
        """
        t = np.asarray(t, float)
        return np.column_stack([np.interp(t, self.t_plan, self.tip_plan[:, k]) for k in range(2)])


def _profile(length: float, speed: float, ramp: float, pause: float, settle: float):
    """Breakpoints (t, signed speed) of the out-and-back trapezoid, piecewise linear."""
    cruise = length / speed - ramp  # trapezoid: length = speed (cruise + ramp)
    leg = [0.0, ramp, ramp + cruise, 2 * ramp + cruise]
    t_leg = leg[-1]
    t = [*leg, t_leg + pause, *(t_leg + pause + np.array(leg[1:])), 2 * t_leg + pause + settle]
    s = [0.0, speed, speed, 0.0, 0.0, -speed, -speed, 0.0, 0.0]
    return np.array(t), np.array(s)


def _check_line_arguments(split: str, *, length: float, speed: float, ramp: float, pause: float,
                          settle: float, valve_period: float, margin: float) -> None:
    """Raise ``ValueError`` on a bad argument of :func:`joystick_line_cycle`."""
    if split not in ("flow", "alternate"):
        raise ValueError(f"split = {split!r}: allowed are 'flow' and 'alternate'")
    for name, val in (("length", length), ("speed", speed), ("ramp", ramp),
                      ("valve_period", valve_period)):
        if not (val > 0 and math.isfinite(val)):
            raise ValueError(f"{name} = {val!r}: must be > 0")
    for name, val in (("pause", pause), ("settle", settle), ("margin", margin)):
        if not (val >= 0 and math.isfinite(val)):
            raise ValueError(f"{name} = {val!r}: must be >= 0")
    if length / speed <= ramp:
        raise ValueError(f"length / speed = {length / speed:g} s must exceed ramp = {ramp:g} s "
                         "(trapezoidal profile)")


def _line_start(start, vals: dict[str, float], links: CraneLinks, lift: CylinderMount,
                tilt: CylinderMount) -> np.ndarray:
    """Start of the line [m]: ``start``, or the tip at the initial pose (``lift_x0``, ``tilt_x0``)."""
    if start is None:
        q0 = (float(joint_angle_from_stroke(vals["lift_x0"], lift)),
              float(joint_angle_from_stroke(vals["tilt_x0"], tilt)))
        start = tip_position(q0, links)  # Eq. 4.13
    start = np.asarray(start, float).ravel()
    if start.size != 2 or not np.all(np.isfinite(start)):
        raise ValueError(f"start = {start!r}: must be a finite (x, y) pair [m]")
    return start


def _plan_line(start: np.ndarray, unit: np.ndarray, length: float, speed: float, ramp: float,
               pause: float, settle: float,
               valve_period: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planned path: valve-period grid [s], mean commanded speed of each period [m/s], tip positions [m].

    The trapezoid of :func:`_profile` is integrated exactly, and each period
    carries its mean speed, so the plan ends at ``start + length unit`` and
    back; the last grid point is the end of the cycle.
    """
    tb, sb = _profile(length, speed, ramp, pause, settle)
    duration = float(tb[-1])
    n = int(math.ceil(duration / valve_period - 1e-9))
    grid = valve_period * np.arange(n + 1)
    grid[-1] = duration
    fine = np.union1d(np.linspace(0.0, duration, 20 * n + 1), tb)  # breakpoints are nodes:
    speed_fine = np.interp(fine, tb, sb)  # the trapezoid rule is exact for the profile
    dist = np.concatenate([[0.0], np.cumsum(np.diff(fine) * 0.5 * (speed_fine[1:] + speed_fine[:-1]))])
    s_grid = np.interp(grid, fine, dist)
    cmd = np.diff(s_grid) / np.diff(grid)  # mean speed over each period
    tip_plan = start[None, :] + s_grid[:, None] * unit[None, :]  # p(t) = start + s(t) u
    return grid, cmd, tip_plan


def _check_stroke_box(tip_plan: np.ndarray, grid: np.ndarray, links: CraneLinks, lift: CylinderMount,
                      tilt: CylinderMount, margin: float) -> None:
    """Raise if a planned tip position is out of reach, near a singularity or outside a stroke.

    Each planned position is mapped to the joint angles (inverse kinematics)
    and the cylinder positions, which must keep ``margin`` from the stroke
    ends; near a singularity
    :class:`~iehec_ocp.loads.crane.jacobians.SingularConfigurationError`.
    """
    for k in range(len(grid)):  # the whole planned path stays in the stroke box
        p_k = tip_plan[k]
        q = inverse_kinematics(float(p_k[0]), float(p_k[1]), links, elbow="up")
        check_singularity(q, SINGULAR_BAND, links)  # section 4.7
        for mount, qq, s in ((lift, q[0], "lift"), (tilt, q[1], "tilt")):
            x = float(stroke_position(qq, mount))
            if not (margin - 1e-6 <= x <= float(mount.stroke) - margin + 1e-6):
                raise ValueError(f"the line leaves the {s} stroke at t = {grid[k]:.3g} s, tip "
                                 f"({p_k[0]:.3f}, {p_k[1]:.3f}) m: {s} position {x * 1e3:.1f} mm, "
                                 f"allowed {margin * 1e3:g} .. {(float(mount.stroke) - margin) * 1e3:g}"
                                 " mm; change start, direction_deg or length")


def _flow_split_duties(tip_plan: np.ndarray, cmd: np.ndarray, unit: np.ndarray, links: CraneLinks,
                       lift: CylinderMount, tilt: CylinderMount, roles: dict[str, Any],
                       min_duty: float) -> np.ndarray:
    """Duties ``(d_lift, d_tilt)`` of each valve period in proportion to the flows it needs.

    At the planned pose of the middle of each period (inverse kinematics),
    the commanded tip velocity is mapped to the cylinder velocities
    (Eq. 4.35, lever arms) and the chamber flows ``Q_i = a_i |v_i|`` to the
    duties of :func:`~iehec_ocp.control.joystick.flow_duties`.
    """
    duties = np.full((len(cmd), 2), 0.5)
    for k in range(len(cmd)):
        p_mid = 0.5 * (tip_plan[k] + tip_plan[k + 1])
        q = inverse_kinematics(float(p_mid[0]), float(p_mid[1]), links, elbow="up")
        vm = cylinder_velocity_map(q, cmd[k] * unit, links, lift, tilt)  # Eq. 4.35, lever arms
        flows = [roles[s].area_line1 * abs(vm[s]) for s in CYLINDER_SLOTS]  # Q_i = a_i |v_i|
        duties[k] = flow_duties(flows, min_duty=min_duty)
    return duties


def _valve_schedules(topology: IehecTopology, grid: np.ndarray, duties: np.ndarray, split: str,
                     valve_period: float) -> tuple[Schedule, Schedule]:
    """The valve commands and the duty inputs of the time sharing.

    ``split="flow"``: every period opens the lift valves for ``d_lift`` of
    it, then the tilt valves; ``"alternate"``: the thesis's alternation,
    each cylinder for ``valve_period`` in turn, duties 1/2.
    """
    if split == "flow":
        order = [topology.names.index(s) + 1 for s in CYLINDER_SLOTS]
        vt, vm_ = [], []
        for k in range(len(grid) - 1):
            h = grid[k + 1] - grid[k]
            vt += [grid[k], grid[k] + duties[k, 0] * h]
            vm_ += order
        valves = mode_schedule(topology, np.array(vt), np.array(vm_))
        duty_sched = Schedule(grid[:-1], {"tip.duty.lift": duties[:, 0], "tip.duty.tilt": duties[:, 1]})
    else:
        times, modes = alternating_modes(float(grid[-1]), valve_period, len(topology.cylinders))
        valves = mode_schedule(topology, times, modes)
        duty_sched = Schedule(grid[:1], {"tip.duty.lift": [0.5], "tip.duty.tilt": [0.5]})
    return valves, duty_sched


def joystick_line_cycle(topology: IehecTopology, crane: dict[str, float] | None = None, *,
                        start=None, direction_deg: float = 35.0, length: float = 1.0,
                        speed: float = 0.2, ramp: float = 0.5, pause: float = 1.0,
                        settle: float = 0.5, valve_period: float = 0.5, split: str = "flow",
                        min_duty: float = 0.15, margin: float = 0.0) -> JoystickCycle:
    """The tip along a straight line and back under joystick commands (section 5.5).

    The joystick commands a tip speed along the unit vector
    ``u = (cos a, sin a)`` with a trapezoidal profile (``ramp`` up, cruise,
    ``ramp`` down over ``length``), holds still for ``pause``, returns the
    same way and holds for ``settle``.  The command is piecewise constant
    over the valve periods ``T = valve_period`` (each period carries the
    mean of the trapezoid over it, so the planned path ends exactly at
    ``start + length u`` and back).

    Valve time sharing (inputs of :func:`~iehec_ocp.control.joystick.cartesian_control`):

    * ``split="flow"`` (default): every period ``T`` opens the lift valves
      for ``d_lift T`` then the tilt valves for ``d_tilt T``, with
      :func:`~iehec_ocp.control.joystick.flow_duties` of the chamber flows
      ``Q_i = a_i |v_i|`` each cylinder needs at the planned pose of that
      period (inverse kinematics
      of the planned tip position, Eq. 4.35, lever arms); the IEHEC then
      delivers ``Q_lift + Q_tilt`` in both windows.
    * ``split="alternate"``: the thesis's alternation, lift then tilt for
      ``T`` each (``alternating_modes``), duties 1/2.

    Parameters
    ----------
    topology : IehecTopology
        Roles of the circuit's parts (valves, areas).
    crane : dict, optional
        Numeric crane parameters (SI,
        :func:`~iehec_ocp.control.joystick.crane_values`); the defaults of
        ``models/crane_params.toml`` when omitted.
    start : (float, float), optional
        Start of the line [m]; the tip at the initial pose (``lift_x0``,
        ``tilt_x0``) when omitted: the simulation must start there.
    direction_deg : float
        Direction of the line from the horizontal [deg]; the default 35 deg
        (out and up) extends the lift and retracts the tilt cylinder from
        the initial pose, both lifting.
    length : float
        Line length [m], > 0.
    speed : float
        Cruise tip speed [m/s], > 0.
    ramp, pause, settle : float
        Acceleration time, dwell at the far end and at the end [s].
    valve_period : float
        ``T`` [s].  Default 0.5 s, not the thesis's 0.1 s: every valve switch
        connects a line at one cylinder's load pressure to the other
        cylinder's chamber and, with the boom inertia, excites a pressure
        and velocity transient of some 50 ms; with ``T = 0.1`` s and a 20 %
        window these transients dominate the motion (``studies/crane_cycles.py``
        tabulates both).
    split : {"flow", "alternate"}
    min_duty : float
        Smallest window fraction of a cylinder (``split="flow"``).
    margin : float
        Required distance of the planned cylinder positions from the stroke
        ends [m] (the start pose may sit on an end stop: margin 0).

    Returns
    -------
    JoystickCycle
        The schedule of tip-velocity commands and valve windows, with the planned path and duties.

    Raises
    ------
    ValueError
        Bad arguments, a line that leaves the reachable set or the stroke box,
        or one that comes near a singularity
        (:class:`~iehec_ocp.loads.crane.jacobians.SingularConfigurationError`).
    """
    _check_line_arguments(split, length=length, speed=speed, ramp=ramp, pause=pause, settle=settle,
                          valve_period=valve_period, margin=margin)
    vals = dict(default_values() if crane is None else crane)
    links = links_from_params(vals)
    lift, tilt = mounts_from_params(vals)
    start = _line_start(start, vals, links, lift, tilt)
    a = math.radians(direction_deg)
    unit = np.array([math.cos(a), math.sin(a)])
    grid, cmd, tip_plan = _plan_line(start, unit, length, speed, ramp, pause, settle, valve_period)
    duration = float(grid[-1])
    roles = {s: topology.cylinder(s) for s in CYLINDER_SLOTS}
    _check_stroke_box(tip_plan, grid, links, lift, tilt, margin)
    if split == "flow":
        duties = _flow_split_duties(tip_plan, cmd, unit, links, lift, tilt, roles, min_duty)
    else:
        duties = np.full((len(cmd), 2), 0.5)
    valves, duty_sched = _valve_schedules(topology, grid, duties, split, valve_period)
    joystick = Schedule(grid[:-1], {TIP_INPUTS[0]: cmd * unit[0], TIP_INPUTS[1]: cmd * unit[1]})
    schedule = valves.merged(joystick).merged(duty_sched)
    end = start + length * unit
    desc = (f"joystick line: tip {length:g} m at {direction_deg:g} deg from ({start[0]:.2f}, "
            f"{start[1]:.2f}) m and back, {speed:g} m/s, valve split {split!r}, T = "
            f"{valve_period * 1e3:g} ms (thesis section 5.5)")
    return JoystickCycle("joystick", schedule, duration, desc, start=start, end=end, t_plan=grid,
                         tip_plan=tip_plan, duties=duties, split=split)


def travel_cycle(topology: IehecTopology, *, travel: float = 0.2, stroke_time: float = 5.0,
                 valve_period: float = 0.1, lift_sign: float = 1.0,
                 tilt_sign: float = -1.0) -> Cycle:
    """The comparison cycle of thesis section 7.4: each cylinder ``travel`` in ``stroke_time`` and back.

    Both cylinders share the IEHEC with the thesis's alternation (each
    connected half of the time), so the velocity reference of the
    connected cylinder is ``travel / (stroke_time / 2)``: twice the mean
    speed.  Default directions from the initial pose (lift retracted, tilt
    extended): the lift extends and the tilt retracts, both lifting, then
    both return.

    Parameters
    ----------
    topology : IehecTopology
        Roles of the circuit's parts (valves of the lift and tilt cylinders).
    travel : float
        Piston travel of each cylinder [m] (0.2 m, thesis section 7.4).
    stroke_time : float
        Time for one way [s] (5 s).
    valve_period : float
        Alternation period [s] (100 ms).
    lift_sign, tilt_sign : float
        +1: the first half extends the cylinder, -1: retracts it.

    Returns
    -------
    Cycle
        Inputs ``<cyl>.v_ref`` and the valve commands, ``2 stroke_time`` long.
    """
    if not (travel > 0 and stroke_time > 0 and valve_period > 0):
        raise ValueError("travel, stroke_time and valve_period must be > 0")
    if {lift_sign, tilt_sign} - {1.0, -1.0}:
        raise ValueError(f"lift_sign = {lift_sign!r}, tilt_sign = {tilt_sign!r}: must be +1 or -1")
    n_cyl = len(topology.cylinders)
    duration = 2 * stroke_time
    times, modes = alternating_modes(duration, valve_period, n_cyl)
    valves = mode_schedule(topology, times, modes)
    v = travel / (stroke_time / n_cyl)
    signs = {"lift": lift_sign, "tilt": tilt_sign}
    refs = Schedule(np.array([0.0, stroke_time]),
                    {f"{c.name}.v_ref": np.array([1.0, -1.0]) * signs.get(c.name, 1.0) * v
                     for c in topology.cylinders})
    return Cycle("travel", valves.merged(refs), duration,
                 f"thesis section 7.4 comparison cycle: each cylinder {travel:g} m in "
                 f"{stroke_time:g} s and back, alternating every {valve_period * 1e3:g} ms")


# ---------------------------------------------------------- path tracking --
class PathTrackingError(NamedTuple):
    """How well the tip followed the planned line [m].

    Attributes
    ----------
    max_cross_track, rms_cross_track : float
        Largest and RMS distance of the simulated tip from the planned
        segment ``start -> end`` (the *path* error, timing ignored).
    max_position_error : float
        Largest distance from the time-parametrised plan (includes lag).
    final_error : float
        Distance of the final tip position from the start (the return).
    reach : float
        Farthest progress along the line over its length [-] (1 = reached
        the far end).
    """

    max_cross_track: float
    rms_cross_track: float
    max_position_error: float
    final_error: float
    reach: float


def path_tracking_error(result: SimulationResult, cycle: JoystickCycle) -> PathTrackingError:
    """Path-tracking error of a joystick-cycle simulation.

    Parameters
    ----------
    result : SimulationResult
        Simulation of a crane model under ``cycle.schedule`` (outputs
        ``load.tip_x``, ``load.tip_y``).
    cycle : JoystickCycle
        The joystick cycle simulated (its planned path).

    Returns
    -------
    PathTrackingError
        Cross-track and position errors [m], the final error [m] and the reach along the line [-].
    """
    tip = np.column_stack([result["load.tip_x"], result["load.tip_y"]])
    seg = cycle.end - cycle.start
    L2 = float(seg @ seg)
    s = np.clip((tip - cycle.start) @ seg / L2, 0.0, 1.0)
    nearest = cycle.start[None, :] + s[:, None] * seg[None, :]
    cross = np.linalg.norm(tip - nearest, axis=1)
    t_rel = result.t - result.t[0]
    pos_err = np.linalg.norm(tip - cycle.reference(t_rel), axis=1)
    reach = float(np.max((tip - cycle.start) @ seg / L2))
    return PathTrackingError(float(cross.max()), float(np.sqrt(np.mean(cross**2))),
                             float(pos_err.max()), float(np.linalg.norm(tip[-1] - cycle.start)),
                             reach)


# -------------------------------------------------------------- one call --
def joystick_simulation(plant: SystemModel, gains: PIGains, *, position_gain: float = 1.0,
                        **cycle_options: Any) -> tuple[SystemModel, JoystickCycle]:
    """Closed velocity loop + Cartesian layer + joystick line cycle for a crane plant.

    Parameters
    ----------
    plant : SystemModel
        The crane circuit (``load_model("models/iehec_crane.toml").system``).
    gains : PIGains
        Velocity-PI gains.
    position_gain : float
        Tip-position feedback of
        :func:`~iehec_ocp.control.joystick.cartesian_control` [1/s] (default
        1/s; 0: the thesis's pure resolved-rate mapping).
    **cycle_options
        Keyword arguments of :func:`joystick_line_cycle` (``length``,
        ``speed``, ``split`` ...); the crane parameters are the plant's.

    Returns
    -------
    (SystemModel, JoystickCycle)
        Simulate with ``Simulator(system).run(cycle.schedule, cycle.duration)``
        from the model's initial state.
    """
    topo = iehec_topology(plant)
    system = cartesian_control(close_velocity_loop(plant, gains),
                               position_gain=position_gain)
    cycle_options.setdefault("crane", crane_values(plant))
    return system, joystick_line_cycle(topo, **cycle_options)
