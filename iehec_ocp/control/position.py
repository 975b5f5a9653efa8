"""Outer position loops that make a circuit reach position targets.

Both circuits of the comparison (thesis section 7.4) follow the same
reference: a ramp generator per cylinder, ``d r / dt = v_avg`` (a state, so the
reference is a true ramp driven by a piecewise-constant speed input), and a
proportional position correction on top of a velocity feed-forward:

* IEHEC (:func:`close_iehec_position_loop`): the velocity reference of the
  PI loop of :func:`~iehec_ocp.control.velocity_pi.close_velocity_loop` becomes
  ``v_ref = v_avg / duty + k_x (r - x)`` (saturated at ``v_max``), where
  ``duty`` is the share of time the valves connect the cylinder.
* Conventional (:func:`close_valve_position_loop`): each 4/3 valve command
  becomes ``U_in = sat(k_v v_avg + k_x (r - x), u_max)`` with the velocity
  gain ``k_v`` from the valve's nominal flow (Eq. 2.13).

Each loop returns a new :class:`~iehec_ocp.model.system.SystemModel`; the inputs
are ``<cyl>.v_avg`` [m/s], the states ``ref.<cyl>.x`` [m].
"""

from __future__ import annotations

import casadi as ca

from iehec_ocp.model.smooth import smooth_saturate
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology, proportional_roles

__all__ = ["close_iehec_position_loop", "close_valve_position_loop"]


def _reference_states(system: SystemModel, cylinders):
    states, inputs, refs = [], [], {}
    for name in cylinders:
        r = ca.SX.sym(f"ref.{name}.x")
        v_avg = ca.SX.sym(f"{name}.v_avg")
        x0 = system.initial_value(system.topology.cylinder(name).position)
        states.append((f"ref.{name}.x", r, v_avg, x0, 0.1, "m"))
        inputs.append((f"{name}.v_avg", v_avg, 0.0, "m/s"))
        refs[name] = (r, v_avg)
    return states, inputs, refs


def close_iehec_position_loop(closed_velocity_loop: SystemModel, *, gain: float = 5.0,
                              duty: float | None = None, v_max: float = 0.15) -> SystemModel:
    """Position loop around the IEHEC velocity PI loop (see module docstring).

    Parameters
    ----------
    closed_velocity_loop : SystemModel
        Output of :func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`.
    gain : float
        Position gain ``k_x`` [1/s].
    duty : float, optional
        Share of time each cylinder is connected (default: 1 / number of
        cylinders, the thesis alternation).
    v_max : float
        Saturation of the velocity reference [m/s] (thesis limit 0.15 m/s).

    Returns
    -------
    SystemModel
        The closed loop: inputs ``<cyl>.v_avg`` [m/s] (ramp speeds) in place of the velocity references,
        reference states ``ref.<cyl>.x`` [m].
    """
    topo = iehec_topology(closed_velocity_loop, symbolic=True)
    duty = 1.0 / len(topo.cylinders) if duty is None else duty
    if not 0 < duty <= 1:
        raise ValueError(f"duty = {duty}: must be in (0, 1]")
    states, inputs, refs = _reference_states(closed_velocity_loop, topo.names)
    subs, outputs = {}, {}
    for name, (r, v_avg) in refs.items():
        x = closed_velocity_loop.signal(topo.cylinder(name).position)
        v_ref = smooth_saturate(v_avg / duty + gain * (r - x), v_max, 0.01 * v_max)
        subs[f"{name}.v_ref"] = v_ref
        outputs[f"ref.{name}.error"] = (r - x, "m")
        outputs[f"ref.{name}.v_ref"] = (v_ref, "m/s")
    return closed_velocity_loop.extend(
        f"{closed_velocity_loop.name}+position", new_states=states, new_inputs=inputs,
        substitute_inputs=subs, new_outputs=outputs)


def close_valve_position_loop(system: SystemModel, *, gain: float = 1000.0,
                              feedforward: float = 1.0) -> SystemModel:
    """Position loop of the conventional valve-controlled circuit.

    Parameters
    ----------
    system : SystemModel
        A circuit with ``prop_valve_4_3`` valves driving cylinders.
    gain : float
        Position gain [V/m] (1000 V/m: full signal at 10 mm error).
    feedforward : float
        Weight of the velocity feed-forward ``k_v v_avg`` [-].

    Returns
    -------
    SystemModel
        The closed loop: inputs ``<cyl>.v_avg`` [m/s] (ramp speeds) in place of the valve commands,
        reference states ``ref.<cyl>.x`` [m].
    """
    roles = proportional_roles(system, symbolic=True)
    states, inputs, refs = _reference_states(system, [r.cylinder for r in roles])
    subs, outputs = {}, {}
    for role in roles:
        r, v_avg = refs[role.cylinder]
        x = system.signal(system.topology.cylinder(role.cylinder).position)
        u = smooth_saturate(feedforward * role.velocity_gain * v_avg + gain * (r - x), role.u_max,
                            0.01 * role.u_max)
        subs[f"{role.valve}.U_in"] = u
        outputs[f"ref.{role.cylinder}.error"] = (r - x, "m")
        outputs[f"ref.{role.valve}.U_cmd"] = (u, "V")
    return system.extend(f"{system.name}+position", new_states=states, new_inputs=inputs,
                         substitute_inputs=subs, new_outputs=outputs)
