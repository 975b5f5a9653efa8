"""Cartesian (joystick) control of the log crane on the IEHEC circuit.

Thesis section 5.5, Fig. 5.5: a control stick commands the tip velocity
``(vx, vy)`` in the base frame (Eq. 4.13); the joint rates follow from the
inverse Jacobian (Eq. 4.35), the cylinder velocities from the mounting
geometry (``v_i = (dL_i/dtheta_i) theta_dot_i``, lever arm of
:mod:`iehec_ocp.loads.crane.geometry`), and the chamber flows ``Q_i = a_i |v_i|``
from the cylinder velocities times the area of the chamber on line 1.  One
IEHEC serves both cylinders through the fast on/off valves, so the flows
are *time-shared*: within every valve period ``T`` cylinder ``i`` is
connected for the fraction ``d_i`` (its *duty*) and, to move on average at
``v_i``, must move at ``v_i / d_i`` while it is connected.  The thesis
alternates with ``d_i = 1/2`` (100 ms each, section 7.1); the default here
splits the period in proportion to the flow each cylinder needs,
``d_i = Q_i / (Q_1 + Q_2)``, which makes the IEHEC flow the same in both
windows (``a_i |v_i| / d_i = Q_1 + Q_2``): the speed reference does not
jump at a valve switch when both cylinders pump in the same sense.

What is here:

* :func:`close_crane_velocity_loop`: the thesis's velocity PI
  (:func:`iehec_ocp.control.velocity_pi.close_velocity_loop`) on a crane circuit,
  whose piston velocities are outputs (functions of the joint states), not
  states.
* :func:`cartesian_control`: the symbolic Cartesian layer.  It takes the
  closed loop and returns a new :class:`~iehec_ocp.model.system.SystemModel`
  (:meth:`~iehec_ocp.model.system.SystemModel.extend`) whose inputs
  ``tip.vx``, ``tip.vy`` [m/s] (and the duties ``tip.duty.<cyl>`` [-])
  replace ``lift.v_ref`` and ``tilt.v_ref``; optionally (``position_gain``)
  with tip-position feedback (closed-loop inverse kinematics), since the
  thesis's mapping is open loop in position and the time-shared drive
  drifts.
* :func:`cylinder_velocity_map`: the map tip velocity -> joint rates ->
  cylinder velocities, numeric or symbolic, with the smooth singularity
  guard (damped least squares).
* :func:`joystick_line_cycle`: a demo cycle, the tip along a straight line
  and back, with the valve time sharing; :func:`travel_cycle`: the thesis's
  comparison cycle (each cylinder 0.2 m in 5 s and back, section 7.4).
* :func:`path_tracking_error`: how far the simulated tip left the line.
* :func:`joystick_simulation`: closed loop + Cartesian layer + cycle in one
  call (what ``iehec-ocp simulate ... --cycle joystick`` needs).

Integration tolerance: simulate crane models with ``rtol = atol <= 1e-6``.
Every valve switch lets the heavy booms (an effective mass of 50 .. 260 t on
the lift rod, 87 t at the initial pose, about 1 t on the tilt rod) cavitate a
chamber for a moment; at 1e-4 the results are not converged
(pistons stuck or runaway), at 1e-6 and 1e-7 they agree.

Singularity guard.  The 2x2 position Jacobian ``J`` (Eq. 4.34 reduced to the
driven joints, :func:`~iehec_ocp.loads.crane.jacobians.position_jacobian`) is
singular at full stretch and fully folded (``m = sin(theta2 + delta) = 0``,
thesis section 4.7).  Inside the model a raising exception is not possible,
so the joint rates are the damped least-squares solution (Nakamura and
Hanafusa 1986; Chiaverini 1997)

``theta_dot = J^T (J J^T + lambda^2 I)^-1 v``,
``lambda^2 = lambda_max^2 max(0, 1 - (m / m_0)^2)^2``,

which is *exactly* ``J^-1 v`` (Eq. 4.35) wherever ``|m| >= m_0`` and bounds
the joint rates smoothly (``lambda^2`` is C1 in the state) inside the band
``|m| < m_0``.  With the default mounts the stroke box keeps
``|m| >= sin 5 deg = 0.087`` and the default band is ``m_0 = 0.05``: the
guard never acts on the real crane, only on parameter sets that reach a
singularity.  For numeric use the strict
:func:`~iehec_ocp.loads.crane.jacobians.check_singularity` /
:func:`~iehec_ocp.loads.crane.inverse.joint_rates` stay the tools that raise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.loads.crane.geometry import CylinderMount, joint_angle_from_stroke, lever_arm, stroke_position
from iehec_ocp.loads.crane.inverse import inverse_kinematics
from iehec_ocp.loads.crane.jacobians import check_singularity, position_jacobian, singularity_measure
from iehec_ocp.loads.crane.kinematics import CraneLinks, tip_position
from iehec_ocp.loads.crane.load import default_values, links_from_params, mounts_from_params
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.simulation.cycles import Cycle
from iehec_ocp.simulation.simulator import SimulationResult

__all__ = [
    "SINGULAR_BAND",
    "MAX_DAMPING",
    "TIP_INPUTS",
    "crane_values",
    "cylinder_velocity_map",
    "flow_duties",
    "cartesian_control",
    "JoystickCycle",
    "joystick_line_cycle",
    "travel_cycle",
    "PathTrackingError",
    "path_tracking_error",
    "joystick_simulation",
]

#: Default half-width ``m_0`` of the damped band of the normalized Jacobian
#: determinant (|m| < 0.05: within 2.9 deg of full stretch / fully folded).
SINGULAR_BAND = 0.05
#: Default largest damping ``lambda_max`` [m] of the damped least squares
#: (about the smallest singular value of J at the band edge, 0.07 m).
MAX_DAMPING = 0.1
#: Names of the joystick inputs of :func:`cartesian_control` [m/s].
TIP_INPUTS = ("tip.vx", "tip.vy")

_SLOTS = ("lift", "tilt")
_LOAD = "load."


# ------------------------------------------------------------- parameters --
def crane_values(system: SystemModel, params: dict[str, float] | None = None) -> dict[str, float]:
    """Numeric crane parameters (SI, without the ``load.`` prefix) of a model.

    Parameters
    ----------
    system : SystemModel
        A model built from a file with a ``[load] type = "crane"`` table (or
        any model derived from one).
    params : dict, optional
        Overrides by full parameter name (``"load.payload_mass"``) or SI
        crane name (``"payload_mass"``).

    Raises
    ------
    ValueError
        If the model has no crane parameters.
    """
    vals = {n[len(_LOAD):]: float(v) for n, v in zip(system.param_names, system.p0, strict=True)
            if n.startswith(_LOAD)}
    if "l1" not in vals or "lift_L_min" not in vals:
        raise ValueError(f"{system.name}: not a crane model (no load.l1 / load.lift_L_min "
                         "parameters; the model file needs [load] type = \"crane\")")
    for k, v in (params or {}).items():
        vals[k[len(_LOAD):] if k.startswith(_LOAD) else k] = float(v)
    return vals


def _symbolic_params(system: SystemModel) -> dict[str, ca.SX]:
    return {n[len(_LOAD):]: system.param_expr(n) for n in system.param_names if n.startswith(_LOAD)}


# ------------------------------------------------------------ the mapping --
def cylinder_velocity_map(theta, tip_velocity, links: CraneLinks, lift: CylinderMount,
                          tilt: CylinderMount, *, singular_band: float = SINGULAR_BAND,
                          max_damping: float = MAX_DAMPING) -> dict[str, Any]:
    """Tip velocity -> joint rates -> cylinder velocities (thesis Fig. 5.5).

    ``theta_dot = J^T (J J^T + lambda^2 I)^-1 v`` (Eq. 4.35 with the damped
    least-squares guard of the module docstring; ``= J^-1 v`` for
    ``|m| >= singular_band``), then ``v_lift = (dL_1/dtheta_1)
    theta1_dot``, ``v_tilt = (dL_2/dtheta_2) theta2_dot`` (virtual work,
    :func:`~iehec_ocp.loads.crane.geometry.lever_arm`).

    Parameters
    ----------
    theta : sequence of 2
        ``(theta1, theta2)`` [rad], floats or CasADi expressions.
    tip_velocity : sequence of 2
        ``(vx, vy)`` [m/s] in the base frame.
    links : CraneLinks
    lift, tilt : CylinderMount
    singular_band : float
        ``m_0`` in (0, 1).
    max_damping : float
        ``lambda_max`` [m], >= 0 (0: the plain inverse).

    Returns
    -------
    dict
        ``theta_dot`` (2,) [rad/s], ``lift`` and ``tilt`` cylinder velocities
        [m/s], ``lever`` (2,) [m], ``damping`` (``lambda^2`` [m^2]),
        ``measure`` (``m`` [-]); NumPy / floats for numeric input, CasADi
        expressions otherwise.

    Raises
    ------
    ValueError
        If ``singular_band`` or ``max_damping`` is out of range.
    """
    if not 0.0 < singular_band < 1.0:
        raise ValueError(f"singular_band = {singular_band!r}: must be in (0, 1) "
                         "(normalized Jacobian determinant)")
    if not (max_damping >= 0.0 and math.isfinite(max_damping)):
        raise ValueError(f"max_damping = {max_damping!r}: must be a finite length >= 0 m")
    t1, t2 = theta[0], theta[1]
    symbolic = any(isinstance(a, ca.SX | ca.MX) for a in (t1, t2, *tip_velocity))
    J = position_jacobian((t1, t2), links)
    J = J if isinstance(J, ca.SX | ca.MX) else ca.DM(J)
    v = ca.vertcat(tip_velocity[0], tip_velocity[1])
    m = singularity_measure((t1, t2), links)
    w = ca.fmax(0.0, 1.0 - (m / singular_band) ** 2)
    lam2 = max_damping**2 * w**2  # C1 in m, zero outside the band
    a, b, c, d = J[0, 0], J[0, 1], J[1, 0], J[1, 1]
    # (J J^T + lambda^2 I)^-1 v in closed form (2x2), then J^T (.)
    g11, g12, g22 = a * a + b * b + lam2, a * c + b * d, c * c + d * d + lam2
    det = g11 * g22 - g12 * g12
    y1 = (g22 * v[0] - g12 * v[1]) / det
    y2 = (-g12 * v[0] + g11 * v[1]) / det
    qd1, qd2 = a * y1 + c * y2, b * y1 + d * y2  # Eq. 4.35 (damped)
    lev1, lev2 = lever_arm(t1, lift), lever_arm(t2, tilt)
    out = {"theta_dot": ca.vertcat(qd1, qd2), "lift": lev1 * qd1, "tilt": lev2 * qd2,
           "lever": ca.vertcat(lev1, lev2), "damping": lam2, "measure": m}
    if symbolic:
        return out
    res = {}
    for k, val in out.items():
        arr = np.array(ca.DM(val), dtype=float).ravel()
        res[k] = arr if arr.size > 1 else float(arr[0])
    return res


def flow_duties(flows, *, q_min: float = 1e-8, min_duty: float = 0.15) -> np.ndarray:
    """Valve duties proportional to the flow each cylinder needs.

    ``d_i = (Q_i + q_min) / sum_j (Q_j + q_min)``, clipped to
    ``[min_duty, 1 - (n - 1) min_duty]`` and renormalised: each cylinder
    keeps a window of at least ``min_duty T`` so that its valves open
    fully (10 ms time constant) and its PI integrator is exercised.

    Parameters
    ----------
    flows : array_like (n,)
        Flow magnitudes ``a_i |v_i|`` [m^3/s].
    q_min : float
        Flow added to each [m^3/s] (equal split when nothing moves).
    min_duty : float
        Smallest duty, in [0, 1/n).

    Returns
    -------
    ndarray (n,)
        Duties, summing to 1.
    """
    q = np.abs(np.asarray(flows, float).ravel()) + q_min
    n = q.size
    if not 0.0 <= min_duty < 1.0 / n:
        raise ValueError(f"min_duty = {min_duty!r}: must be in [0, 1/{n})")
    d = q / q.sum()
    for _ in range(n):
        low = d < min_duty
        if not low.any():
            break
        free = ~low
        d = np.where(low, min_duty, d)
        d[free] = d[free] / d[free].sum() * (1.0 - min_duty * low.sum())
    return d


def cartesian_control(closed_loop: SystemModel, *, topology: IehecTopology | None = None,
                      singular_band: float = SINGULAR_BAND, max_damping: float = MAX_DAMPING,
                      position_gain: float = 0.0) -> SystemModel:
    """The Cartesian (joystick) layer on the closed velocity loop (Fig. 5.5).

    Replaces the velocity references ``lift.v_ref``, ``tilt.v_ref`` of the
    PI loop by ``v_ref,i = v_i(theta, tip velocity) / d_i``: the cylinder
    velocities of :func:`cylinder_velocity_map` (inverse Jacobian Eq. 4.35
    with the smooth singularity guard, times the lever arms) evaluated on
    the crane states, divided by the duty ``d_i`` of the cylinder's valve
    window (time sharing, module docstring).  The PI's flow feed-forward
    then turns them into the IEHEC speed reference
    ``omega_ff = sigma_i a_i v_ref,i / (V_p eta_vol)`` (Eq. 3.2 inverted):
    the chamber flow ``Q_i = a_i v_i`` delivered in ``d_i`` of the time.

    Parameters
    ----------
    closed_loop : SystemModel
        The crane circuit with its velocity loop closed
        (:func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`), inputs ``lift.v_ref`` and
        ``tilt.v_ref``.
    topology : IehecTopology, optional
        Found from ``closed_loop`` when omitted.
    singular_band, max_damping : float
        Singularity guard (``m_0`` [-], ``lambda_max`` [m]).
    position_gain : float
        ``K_p`` [1/s], >= 0.  0 (default): the thesis's resolved-rate
        control, the joystick velocity is mapped as it is.  > 0: closed-loop
        inverse kinematics (Siciliano 1990): the commanded tip velocity is
        integrated to a reference position (states ``tip.x_ref``,
        ``tip.y_ref`` [m], starting at the tip of the model's initial state)
        and ``v = v_joystick + K_p (p_ref - p_tip)`` is mapped instead, so
        the drift of the time-shared, position-open-loop drive is fed back.

    Returns
    -------
    SystemModel
        Inputs ``tip.vx``, ``tip.vy`` [m/s] (base frame, y up) and
        ``tip.duty.lift``, ``tip.duty.tilt`` [-] (nominal 0.5: the thesis's
        equal alternation; a schedule sets them per valve period, e.g.
        :func:`joystick_line_cycle`) instead of the two ``v_ref``; outputs
        ``cartesian.theta1_dot_ref``, ``cartesian.theta2_dot_ref`` [rad/s],
        ``cartesian.<cyl>.v_mean_ref`` (the average cylinder velocity asked
        for) and ``cartesian.<cyl>.v_ref`` [m/s], ``cartesian.<cyl>.flow``
        (``a_i |v_i|`` [m^3/s]), ``cartesian.damping`` [m^2],
        ``cartesian.tip_vx``, ``cartesian.tip_vy`` (actual tip velocity
        ``J theta_dot`` [m/s]).

    Raises
    ------
    ValueError
        If the model is not a crane circuit with the two velocity references.
    """
    topo = topology or iehec_topology(closed_loop)
    missing = [f"{s}.v_ref" for s in _SLOTS if f"{s}.v_ref" not in closed_loop.input_index]
    if missing:
        raise ValueError(f"{closed_loop.name}: inputs {missing} not found; close the velocity loop "
                         "first (iehec_ocp.control.velocity_pi.close_velocity_loop)")
    for s in _SLOTS:
        topo.cylinder(s)
    crane_values(closed_loop)  # raises if not a crane
    p = _symbolic_params(closed_loop)
    links = links_from_params(p)
    lift, tilt = mounts_from_params(p)
    theta = (closed_loop.state_expr("crane.theta1"), closed_loop.state_expr("crane.theta2"))
    omega = ca.vertcat(closed_loop.state_expr("crane.omega1"), closed_loop.state_expr("crane.omega2"))
    if not (position_gain >= 0.0 and math.isfinite(position_gain)):
        raise ValueError(f"position_gain = {position_gain!r}: must be a finite gain >= 0 1/s")
    vx, vy = ca.SX.sym(TIP_INPUTS[0]), ca.SX.sym(TIP_INPUTS[1])
    new_states = []
    v_map = (vx, vy)
    outputs = {}
    if position_gain > 0.0:
        tip = tip_position(theta, links)
        ix = closed_loop.state_index
        x0 = closed_loop.x0
        q0 = (float(x0[ix["crane.theta1"]]), float(x0[ix["crane.theta2"]]))
        tip0 = tip_position(q0, links_from_params(crane_values(closed_loop)))
        xr, yr = ca.SX.sym("tip.x_ref"), ca.SX.sym("tip.y_ref")
        new_states = [("tip.x_ref", xr, vx, float(tip0[0]), 1.0, "m"),
                      ("tip.y_ref", yr, vy, float(tip0[1]), 1.0, "m")]
        v_map = (vx + position_gain * (xr - tip[0]), vy + position_gain * (yr - tip[1]))
        outputs["cartesian.tip_error_x"] = (xr - tip[0], "m")
        outputs["cartesian.tip_error_y"] = (yr - tip[1], "m")
    vmap = cylinder_velocity_map(theta, v_map, links, lift, tilt, singular_band=singular_band,
                                 max_damping=max_damping)
    new_inputs = [(TIP_INPUTS[0], vx, 0.0, "m/s"), (TIP_INPUTS[1], vy, 0.0, "m/s")]
    subs = {}
    for s in _SLOTS:
        duty = ca.SX.sym(f"tip.duty.{s}")
        new_inputs.append((f"tip.duty.{s}", duty, 0.5, "-"))
        v_ref = vmap[s] / ca.fmax(duty, 0.01)  # a duty is an input: fmax is not on the state path
        subs[f"{s}.v_ref"] = v_ref
        outputs[f"cartesian.{s}.v_mean_ref"] = (vmap[s], "m/s")
        outputs[f"cartesian.{s}.v_ref"] = (v_ref, "m/s")
        outputs[f"cartesian.{s}.flow"] = (topo.cylinder(s).area_line1 * ca.fabs(vmap[s]), "m^3/s")
    J = position_jacobian(theta, links)
    tip_v = ca.mtimes(J, omega)
    outputs["cartesian.theta1_dot_ref"] = (vmap["theta_dot"][0], "rad/s")
    outputs["cartesian.theta2_dot_ref"] = (vmap["theta_dot"][1], "rad/s")
    outputs["cartesian.damping"] = (vmap["damping"], "m^2")
    outputs["cartesian.tip_vx"] = (tip_v[0], "m/s")
    outputs["cartesian.tip_vy"] = (tip_v[1], "m/s")
    return closed_loop.extend(
        f"{closed_loop.name}+cartesian",
        new_states=new_states,
        new_inputs=new_inputs,
        substitute_inputs=subs,
        new_outputs=outputs,
        metadata={"cartesian": {"singular_band": singular_band, "max_damping": max_damping,
                                "position_gain": position_gain, "inputs": TIP_INPUTS}},
    )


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
        """Planned tip position at times ``t`` [m], shape (len(t), 2)."""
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

    Valve time sharing (inputs of :func:`cartesian_control`):

    * ``split="flow"`` (default): every period ``T`` opens the lift valves
      for ``d_lift T`` then the tilt valves for ``d_tilt T``, with
      :func:`flow_duties` of the chamber flows ``Q_i = a_i |v_i|`` each
      cylinder needs at the planned pose of that period (inverse kinematics
      of the planned tip position, Eq. 4.35, lever arms); the IEHEC then
      delivers ``Q_lift + Q_tilt`` in both windows.
    * ``split="alternate"``: the thesis's alternation, lift then tilt for
      ``T`` each (``alternating_modes``), duties 1/2.

    Parameters
    ----------
    topology : IehecTopology
        Roles of the circuit's parts (valves, areas).
    crane : dict, optional
        Numeric crane parameters (SI, :func:`crane_values`); the defaults of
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

    Raises
    ------
    ValueError
        Bad arguments, a line that leaves the reachable set or the stroke box,
        or one that comes near a singularity
        (:class:`~iehec_ocp.loads.crane.jacobians.SingularConfigurationError`).
    """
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
    vals = dict(default_values() if crane is None else crane)
    links = links_from_params(vals)
    lift, tilt = mounts_from_params(vals)
    if start is None:
        q0 = (float(joint_angle_from_stroke(vals["lift_x0"], lift)),
              float(joint_angle_from_stroke(vals["tilt_x0"], tilt)))
        start = tip_position(q0, links)
    start = np.asarray(start, float).ravel()
    if start.size != 2 or not np.all(np.isfinite(start)):
        raise ValueError(f"start = {start!r}: must be a finite (x, y) pair [m]")
    a = math.radians(direction_deg)
    unit = np.array([math.cos(a), math.sin(a)])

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
    tip_plan = start[None, :] + s_grid[:, None] * unit[None, :]

    roles = {s: topology.cylinder(s) for s in _SLOTS}
    duties = np.full((n, 2), 0.5)
    for k in range(n + 1):  # the whole planned path stays in the stroke box
        p_k = tip_plan[k]
        q = inverse_kinematics(float(p_k[0]), float(p_k[1]), links, elbow="up")
        check_singularity(q, SINGULAR_BAND, links)
        for mount, qq, s in ((lift, q[0], "lift"), (tilt, q[1], "tilt")):
            x = float(stroke_position(qq, mount))
            if not (margin - 1e-6 <= x <= float(mount.stroke) - margin + 1e-6):
                raise ValueError(f"the line leaves the {s} stroke at t = {grid[k]:.3g} s, tip "
                                 f"({p_k[0]:.3f}, {p_k[1]:.3f}) m: {s} position {x * 1e3:.1f} mm, "
                                 f"allowed {margin * 1e3:g} .. {(float(mount.stroke) - margin) * 1e3:g}"
                                 " mm; change start, direction_deg or length")
    if split == "flow":
        for k in range(n):
            p_mid = 0.5 * (tip_plan[k] + tip_plan[k + 1])
            q = inverse_kinematics(float(p_mid[0]), float(p_mid[1]), links, elbow="up")
            vm = cylinder_velocity_map(q, cmd[k] * unit, links, lift, tilt)
            flows = [roles[s].area_line1 * abs(vm[s]) for s in _SLOTS]
            duties[k] = flow_duties(flows, min_duty=min_duty)
        order = [topology.names.index(s) + 1 for s in _SLOTS]
        vt, vm_ = [], []
        for k in range(n):
            h = grid[k + 1] - grid[k]
            vt += [grid[k], grid[k] + duties[k, 0] * h]
            vm_ += order
        valves = mode_schedule(topology, np.array(vt), np.array(vm_))
        duty_sched = Schedule(grid[:-1], {"tip.duty.lift": duties[:, 0], "tip.duty.tilt": duties[:, 1]})
    else:
        times, modes = alternating_modes(duration, valve_period, len(topology.cylinders))
        valves = mode_schedule(topology, times, modes)
        duty_sched = Schedule(grid[:1], {"tip.duty.lift": [0.5], "tip.duty.tilt": [0.5]})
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

    Returns
    -------
    PathTrackingError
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
        Tip-position feedback of :func:`cartesian_control` [1/s] (default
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
    system = cartesian_control(close_velocity_loop(plant, gains, topology=topo), topology=topo,
                               position_gain=position_gain)
    cycle_options.setdefault("crane", crane_values(plant))
    return system, joystick_line_cycle(topo, **cycle_options)
