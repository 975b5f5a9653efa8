"""The thesis's IEHEC drive control (section 5.4, Fig. 5.4): the cylinder-velocity PI
loop with flow feed-forward, closed symbolically; the result is again a
:class:`~iehec_ocp.model.system.SystemModel` (usable for simulation,
linearisation and optimisation alike).
"""

from __future__ import annotations

import casadi as ca

from iehec_ocp.control.gains import PIGains
from iehec_ocp.model.smooth import smooth_saturate
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["close_velocity_loop"]


def close_velocity_loop(system: SystemModel, gains: PIGains) -> SystemModel:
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

    Parameters
    ----------
    system : SystemModel
        IEHEC circuit with the input ``<pump>.omega_ref``.
    gains : PIGains
        Controller gains.

    Returns
    -------
    SystemModel
        Closed loop: ``<pump>.omega_ref`` replaced, inputs ``<cyl>.v_ref``
        [m/s] added, states ``pi.<cyl>.integral`` [m] added, outputs
        ``pi.omega_ref``, ``pi.omega_ff``, ``pi.<cyl>.error``.
    """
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
