"""The thesis's IEHEC drive control (section 5.4, Fig. 5.4): the cylinder-velocity PI
loop with flow feed-forward, closed symbolically; the result is again a
:class:`~iehec_ocp.model.system.SystemModel` (usable for simulation,
linearisation and optimisation alike).
"""

from __future__ import annotations

import casadi as ca

from iehec_ocp.control.gain_schedule import GainSchedule
from iehec_ocp.control.gains import PIGains
from iehec_ocp.model.smooth import smooth_saturate
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["close_velocity_loop", "integral_state"]


def integral_state(gains: PIGains | GainSchedule, cylinder: str, action: float) -> tuple[str, float]:
    """The PI integrator state of ``cylinder`` and its value for an integral action ``action`` [rad/s].

    With fixed gains the state ``pi.<cyl>.integral`` is the integrated velocity error [m] and the
    action is ``Ki xi``; with a schedule it is the action itself, ``pi.<cyl>.integral_action``
    [rad/s] (integrated ``Ki(sigma) e``, so that a gain change moves no integral action: bumpless).

    Parameters
    ----------
    gains : PIGains or GainSchedule
        The loop's gains.
    cylinder : str
        Cylinder name.
    action : float
        Wanted integral action [rad/s].

    Returns
    -------
    tuple
        ``(state name, value)``; with fixed gains and ``Ki = 0`` the value is 0 (no integral action).
    """
    if isinstance(gains, GainSchedule):
        return f"pi.{cylinder}.integral_action", float(action)
    return f"pi.{cylinder}.integral", float(action) / gains.ki if gains.ki > 0 else 0.0


def _scheduled(system: SystemModel, gains: GainSchedule, c, v_ref):
    """``(kp, ki)`` of one cylinder's loop: expressions of sigma v_ref and the slot's payload parameter."""
    load = system.topology.load
    payload = load.slot(c.slot).payload if load is not None else None
    mass = system.param_expr(payload) if payload is not None else ca.SX(0.0)
    return gains.expressions(c.name, c.sign * v_ref, mass)


def close_velocity_loop(system: SystemModel, gains: PIGains | GainSchedule) -> SystemModel:
    """Close the thesis's cylinder-velocity PI loop (section 5.4, Fig. 5.4).

    The active cylinder is the one whose on/off valves are commanded open:
    its weight ``s_i`` is the mean valve command over ``u_max`` (so the loop
    stays smooth in the commands).  With ``sigma_i`` the cylinder's
    orientation on line 1 and ``a_i`` the area of its line-1 chamber:

    * feed-forward: the pump speed that delivers the reference flow,
      ``omega_ff = sum_i s_i sigma_i a_i v_ref,i / (V_p eta_vol)`` (Eq. 3.2
      inverted);
    * PI on the velocity error in the pumping sense,
      ``e_i = sigma_i (v_ref,i - v_i)``, one integrator per cylinder that
      integrates only while the cylinder is active (bumpless time sharing);
    * speed reference ``omega_ref = sat(omega_ff + sum_i s_i (K_p e_i +
      K_i xi_i))`` at ``+-n_max`` (smooth), with back-calculation anti-windup.

    Every circuit number in these laws (``a_i``, ``V_p``, ``eta_vol``,
    ``n_max``, ``u_max``) is the model's expression of its parameter vector,
    so a parameter override reaches the feed-forward and the saturation too.

    With a :class:`~iehec_ocp.control.gain_schedule.GainSchedule` the gains
    of cylinder ``i`` are interpolated at the reference speed in the pumping
    sense ``sigma_i v_ref,i`` and at the payload parameter of its load slot;
    the integrator then holds the integral action
    ``x_i' = s_i (K_i(sigma) e_i + aw)`` [rad/s] (state
    ``pi.<cyl>.integral_action``), so that a change of the gains does not
    move the speed reference (bumpless; :func:`integral_state`).

    Parameters
    ----------
    system : SystemModel
        IEHEC circuit with the input ``<pump>.omega_ref``.
    gains : PIGains or GainSchedule
        Controller gains, fixed or scheduled on speed and load.

    Returns
    -------
    SystemModel
        Closed loop: ``<pump>.omega_ref`` replaced, inputs ``<cyl>.v_ref``
        [m/s] added, states ``pi.<cyl>.integral`` [m] (or
        ``pi.<cyl>.integral_action`` [rad/s] with a schedule) added, outputs
        ``pi.omega_ref``, ``pi.omega_ff``, ``pi.<cyl>.error`` (and
        ``pi.<cyl>.kp``, ``pi.<cyl>.ki`` with a schedule).
    """
    if isinstance(gains, GainSchedule):
        return _close_scheduled(system, gains)
    topo = iehec_topology(system, symbolic=True)
    kp, ki = gains.kp, gains.ki
    den = topo.flow_per_radian  # V_p eta_vol, Eq. 3.2
    omega_ff = ca.SX(0)
    feedback = ca.SX(0)
    new_inputs, outputs, loops = [], {}, []
    for c in topo.cylinders:
        # active weight: mean valve command of the cylinder over u_max (smooth in the commands)
        s_i = sum(system.input_expr(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        v_ref = ca.SX.sym(f"{c.name}.v_ref")
        xi = ca.SX.sym(f"pi.{c.name}.integral")
        e = c.sign * (v_ref - system.signal(c.velocity))
        omega_ff = omega_ff + gains.feedforward * s_i * c.sign * c.area_line1 * v_ref / den  # Eq. 3.2
        feedback = feedback + s_i * (kp * e + ki * xi)
        new_inputs.append((f"{c.name}.v_ref", v_ref, 0.0, "m/s"))
        outputs[f"pi.{c.name}.error"] = (e, "m/s")
        loops.append((c.name, xi, s_i, e))
    omega_unsat = omega_ff + feedback
    omega_ref = smooth_saturate(omega_unsat, topo.n_max, 0.01 * topo.n_max)
    # back-calculation anti-windup (Åström & Hägglund): the integral is pulled back
    # while the speed reference saturates; each integrates only while its cylinder is active
    aw = (omega_ref - omega_unsat) / (ki * gains.tracking_time) if ki > 0 else 0.0
    new_states = [(f"pi.{name}.integral", xi, s_i * (e + aw) if ki > 0 else ca.SX(0), 0.0, 0.01, "m")
                  for name, xi, s_i, e in loops]
    outputs["pi.omega_ref"] = (omega_ref, "rad/s")
    outputs["pi.omega_ff"] = (omega_ff, "rad/s")
    return system.extend(
        f"{system.name}+pi",
        new_states=new_states,
        new_inputs=new_inputs,
        substitute_inputs={f"{topo.pump}.omega_ref": omega_ref},
        new_outputs=outputs,
        metadata={"pi_gains": gains, "closed_loop": True},
    )


def _close_scheduled(system: SystemModel, gains: GainSchedule) -> SystemModel:
    """:func:`close_velocity_loop` with scheduled gains (integral-action form, see there)."""
    topo = iehec_topology(system, symbolic=True)
    den = topo.flow_per_radian  # V_p eta_vol, Eq. 3.2
    omega_ff, feedback = ca.SX(0), ca.SX(0)
    new_inputs, outputs, loops = [], {}, []
    for c in topo.cylinders:
        s_i = sum(system.input_expr(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        v_ref = ca.SX.sym(f"{c.name}.v_ref")
        x_i = ca.SX.sym(f"pi.{c.name}.integral_action")
        kp, ki = _scheduled(system, gains, c, v_ref)
        e = c.sign * (v_ref - system.signal(c.velocity))
        omega_ff = omega_ff + gains.feedforward * s_i * c.sign * c.area_line1 * v_ref / den  # Eq. 3.2
        feedback = feedback + s_i * (kp * e + x_i)
        new_inputs.append((f"{c.name}.v_ref", v_ref, 0.0, "m/s"))
        outputs.update({f"pi.{c.name}.error": (e, "m/s"), f"pi.{c.name}.kp": (kp, "(rad/s)/(m/s)"),
                        f"pi.{c.name}.ki": (ki, "(rad/s)/m")})
        loops.append((c.name, x_i, s_i, ki * e))
    omega_unsat = omega_ff + feedback
    omega_ref = smooth_saturate(omega_unsat, topo.n_max, 0.01 * topo.n_max)
    aw = (omega_ref - omega_unsat) / gains.tracking_time  # back-calculation on the integral action
    new_states = [(f"pi.{name}.integral_action", x_i, s_i * (ki_e + aw), 0.0, 10.0, "rad/s")
                  for name, x_i, s_i, ki_e in loops]
    outputs["pi.omega_ref"] = (omega_ref, "rad/s")
    outputs["pi.omega_ff"] = (omega_ff, "rad/s")
    return system.extend(
        f"{system.name}+pi_schedule",
        new_states=new_states,
        new_inputs=new_inputs,
        substitute_inputs={f"{topo.pump}.omega_ref": omega_ref},
        new_outputs=outputs,
        metadata={"pi_gains": gains, "closed_loop": True},
    )
