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

* :func:`cartesian_control`: the symbolic Cartesian layer.  It takes the
  closed velocity loop
  (:func:`iehec_ocp.control.velocity_pi.close_velocity_loop`, whose piston
  velocities on a crane circuit are outputs, functions of the joint states)
  and returns a new :class:`~iehec_ocp.model.system.SystemModel`
  (:meth:`~iehec_ocp.model.system.SystemModel.extend`) whose inputs
  ``tip.vx``, ``tip.vy`` [m/s] (and the duties ``tip.duty.<cyl>`` [-])
  replace ``lift.v_ref`` and ``tilt.v_ref``; optionally (``position_gain``)
  with tip-position feedback (closed-loop inverse kinematics), since the
  thesis's mapping is open loop in position and the time-shared drive
  drifts.
* :func:`cylinder_velocity_map`: the map tip velocity -> joint rates ->
  cylinder velocities, numeric or symbolic, with the smooth singularity
  guard (damped least squares).
* :func:`flow_duties`: the valve duties in proportion to the flows.
* :func:`crane_values`: the numeric crane parameters of a model.

The joystick cycles (the tip along a line and back, the thesis's comparison
cycle), their path-tracking error and the one-call setup are in
:mod:`iehec_ocp.simulation.joystick_cycles`.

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

import math
from typing import Any

import casadi as ca
import numpy as np

from iehec_ocp.loads.crane.geometry import CylinderMount, lever_arm
from iehec_ocp.loads.crane.jacobians import position_jacobian, singularity_measure
from iehec_ocp.loads.crane.kinematics import CraneLinks, tip_position
from iehec_ocp.loads.crane.parameters import links_from_params, mounts_from_params
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = [
    "SINGULAR_BAND",
    "MAX_DAMPING",
    "TIP_INPUTS",
    "CYLINDER_SLOTS",
    "crane_values",
    "cylinder_velocity_map",
    "flow_duties",
    "cartesian_control",
]

#: Default half-width ``m_0`` of the damped band of the normalized Jacobian
#: determinant (|m| < 0.05: within 2.9 deg of full stretch / fully folded).
SINGULAR_BAND = 0.05
#: Default largest damping ``lambda_max`` [m] of the damped least squares
#: (about the smallest singular value of J at the band edge, 0.07 m).
MAX_DAMPING = 0.1
#: Names of the joystick inputs of :func:`cartesian_control` [m/s].
TIP_INPUTS = ("tip.vx", "tip.vy")

#: The crane's two cylinders (their names in the circuit topology), in joint
#: order: lift (joint 1), tilt (joint 2).
CYLINDER_SLOTS = ("lift", "tilt")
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

    Returns
    -------
    dict
        SI crane parameter name -> value.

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
        Link lengths [m] and extension angle [rad].
    lift : CylinderMount
        Mount of the lift cylinder (spans joint 1).
    tilt : CylinderMount
        Mount of the tilt cylinder (spans joint 2).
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


def _check_velocity_references(closed_loop: SystemModel) -> None:
    """Raise ``ValueError`` unless ``closed_loop`` has the velocity references of both cylinders."""
    missing = [f"{s}.v_ref" for s in CYLINDER_SLOTS if f"{s}.v_ref" not in closed_loop.input_index]
    if missing:
        raise ValueError(f"{closed_loop.name}: inputs {missing} not found; close the velocity loop "
                         "first (iehec_ocp.control.velocity_pi.close_velocity_loop)")


def _tip_position_feedback(closed_loop: SystemModel, theta, links: CraneLinks, vx: ca.SX, vy: ca.SX,
                           position_gain: float) -> tuple[list, tuple[Any, Any], dict[str, tuple[Any, str]]]:
    """Closed-loop inverse kinematics (Siciliano 1990) of :func:`cartesian_control`.

    Returns
    -------
    (new_states, v_map, outputs)
        For ``position_gain > 0``: the reference-position states ``tip.x_ref``,
        ``tip.y_ref`` (``d p_ref / dt = v_joystick``, from the tip at the
        model's initial state), the velocity to map ``v_joystick + K_p
        (p_ref - p_tip)`` and the tip-error outputs; for 0: no states, the
        joystick velocity itself and no outputs.
    """
    if position_gain <= 0.0:
        return [], (vx, vy), {}
    tip = tip_position(theta, links)  # Eq. 4.13
    ix = closed_loop.state_index
    x0 = closed_loop.x0
    q0 = (float(x0[ix["crane.theta1"]]), float(x0[ix["crane.theta2"]]))
    tip0 = tip_position(q0, links_from_params(crane_values(closed_loop)))
    xr, yr = ca.SX.sym("tip.x_ref"), ca.SX.sym("tip.y_ref")
    new_states = [("tip.x_ref", xr, vx, float(tip0[0]), 1.0, "m"),
                  ("tip.y_ref", yr, vy, float(tip0[1]), 1.0, "m")]
    v_map = (vx + position_gain * (xr - tip[0]), vy + position_gain * (yr - tip[1]))  # v + K_p (p_ref - p)
    outputs = {"cartesian.tip_error_x": (xr - tip[0], "m"), "cartesian.tip_error_y": (yr - tip[1], "m")}
    return new_states, v_map, outputs


def _rate_outputs(theta, omega: ca.SX, links: CraneLinks, vmap: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """Outputs of :func:`cartesian_control`: joint-rate references, damping, actual tip velocity."""
    J = position_jacobian(theta, links)
    tip_v = ca.mtimes(J, omega)  # (vx, vy) = J theta_dot (Eq. 4.34, driven joints)
    return {
        "cartesian.theta1_dot_ref": (vmap["theta_dot"][0], "rad/s"),
        "cartesian.theta2_dot_ref": (vmap["theta_dot"][1], "rad/s"),
        "cartesian.damping": (vmap["damping"], "m^2"),
        "cartesian.tip_vx": (tip_v[0], "m/s"),
        "cartesian.tip_vy": (tip_v[1], "m/s"),
    }


def cartesian_control(closed_loop: SystemModel, *,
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
        :func:`~iehec_ocp.simulation.joystick_cycles.joystick_line_cycle`) instead of the two
        ``v_ref``; outputs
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
    topo = iehec_topology(closed_loop, symbolic=True)
    _check_velocity_references(closed_loop)
    for s in CYLINDER_SLOTS:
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
    new_states, v_map, outputs = _tip_position_feedback(closed_loop, theta, links, vx, vy, position_gain)
    vmap = cylinder_velocity_map(theta, v_map, links, lift, tilt, singular_band=singular_band,
                                 max_damping=max_damping)
    new_inputs = [(TIP_INPUTS[0], vx, 0.0, "m/s"), (TIP_INPUTS[1], vy, 0.0, "m/s")]
    subs = {}
    for s in CYLINDER_SLOTS:
        duty = ca.SX.sym(f"tip.duty.{s}")
        new_inputs.append((f"tip.duty.{s}", duty, 0.5, "-"))
        v_ref = vmap[s] / ca.fmax(duty, 0.01)  # a duty is an input: fmax is not on the state path
        subs[f"{s}.v_ref"] = v_ref
        outputs[f"cartesian.{s}.v_mean_ref"] = (vmap[s], "m/s")
        outputs[f"cartesian.{s}.v_ref"] = (v_ref, "m/s")
        outputs[f"cartesian.{s}.flow"] = (topo.cylinder(s).area_line1 * ca.fabs(vmap[s]), "m^3/s")
    outputs.update(_rate_outputs(theta, omega, links, vmap))
    return closed_loop.extend(
        f"{closed_loop.name}+cartesian",
        new_states=new_states,
        new_inputs=new_inputs,
        substitute_inputs=subs,
        new_outputs=outputs,
        metadata={"cartesian": {"singular_band": singular_band, "max_damping": max_damping,
                                "position_gain": position_gain, "inputs": TIP_INPUTS}},
    )
