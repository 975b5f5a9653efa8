"""The log crane as the mechanical load of the circuit (spec section 4).

:class:`CraneLoad` owns the four mechanical states
``crane.theta1, crane.theta2`` [rad] and ``crane.omega1, crane.omega2``
[rad/s].  It tells the circuit the stroke position and velocity of the
``lift`` and ``tilt`` cylinders (``x = L(theta) - L_min``,
``v = (dL/dtheta) omega``, :mod:`iehec_ocp.loads.crane.geometry`) and integrates
the Lagrangian rigid-body dynamics (:mod:`iehec_ocp.loads.crane.dynamics`) under
the cylinder forces, mapped to joint torques by ``tau = J_L^T F``.

Parameters (``[load]`` table of a model file, ``type = "crane"``, no slot
tables; see ``models/crane_params.toml``; declared in
:mod:`iehec_ocp.loads.crane.parameters`) are all global: link lengths,
masses, centres of mass, inertias, pin coordinates (mm), the cylinders'
minimum pin-to-pin lengths ``lift_L_min_mm``, ``tilt_L_min_mm`` and strokes
``lift_stroke_mm``, ``tilt_stroke_mm`` (these two must equal the
``stroke_mm`` of the cylinder components), payload, joint damping and the
initial stroke positions ``lift_x0_mm``, ``tilt_x0_mm`` from which the
initial joint angles are computed.  The circuit builder finds the minimum
length of the cylinder in slot ``s`` as the parameter ``f"{s}_L_min"`` (SI),
see :meth:`CraneLoad.min_length_key`.

Gravity sign (as for the mass-load variant): with the default pins gravity
pushes the lift cylinder in (holding force 4.4 .. 48.6 kN, positive) and
pulls the tilt cylinder out (holding force -4.38 .. -0.47 kN, negative) over
the whole stroke box, so positive IEHEC pumping lifts both loads;
:func:`~iehec_ocp.loads.crane.parameters.gravity_load_report` computes these figures for any parameter set.

Options (strings / booleans in ``[load]``): ``tip_force`` (default true)
adds the inputs ``crane.F_tip_x``, ``crane.F_tip_y`` [N], an external force
on the tip in base-frame axes.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca

from iehec_ocp.loads.crane.dynamics import equations_of_motion
from iehec_ocp.loads.crane.geometry import check_mount, joint_angle_from_stroke, lever_arm, stroke_position
from iehec_ocp.loads.crane.inverse import inverse_kinematics
from iehec_ocp.loads.crane.jacobians import check_singularity, singularity_measure
from iehec_ocp.loads.crane.parameters import (
    CRANE_GLOBAL_PARAMS,
    bodies_from_params,
    crane_param,
    links_from_params,
    mounts_from_params,
)
from iehec_ocp.model.component import InputSpec, StateSpec
from iehec_ocp.model.load import MechanicalLoad, MechanicsEquations

__all__ = ["CraneLoad"]

_S = "crane."  # state / input prefix

#: Smallest ``|sin(theta2 + delta)|`` of a tip target (about 3 deg from a singularity, section 4.7).
TIP_SINGULAR_BAND = 0.05


class CraneLoad(MechanicalLoad):
    """The planar two-joint log crane driven by the lift and tilt cylinders.

    Parameters
    ----------
    slots : list of str, optional
        Must be ``["lift", "tilt"]`` (any order) or empty / None (a model
        file's ``[load]`` of type ``"crane"`` has no slot tables).
    options : dict, optional
        ``tip_force`` (bool, default True): external tip-force inputs.
    """

    kind = "crane"
    #: The heavy, lightly damped boom modes need rtol 1e-6 and atol 1e-7 on the scaled states to be
    #: within 0.1 mm of rtol 1e-8 on the crane cycles with the crane-tuned gains (1e-6 / 1e-6 was
    #: 0.24 mm off on the thesis cycle; benchmarks/tolerance_study.py, README).
    recommended_rtol = 1e-6
    recommended_atol = 1e-7
    slot_params = ()
    global_params = CRANE_GLOBAL_PARAMS
    SLOTS = ("lift", "tilt")

    def __init__(self, slots: list[str] | None = None, options: dict | None = None):
        given = list(slots) if slots else list(self.SLOTS)
        if sorted(given) != sorted(self.SLOTS):
            raise ValueError(f"crane load: slots = {given!r}; the crane has exactly the slots "
                             f"{list(self.SLOTS)}")
        options = dict(options or {})
        for key, val in options.items():
            if key != "tip_force":
                raise ValueError(f"crane load: unknown option {key!r}; allowed: ['tip_force']")
            if not isinstance(val, bool):
                raise ValueError(f"crane load: tip_force = {val!r}: must be true or false")
        super().__init__(list(self.SLOTS), options)
        self.tip_force = bool(options.get("tip_force", True))

    # -- declarations ------------------------------------------------------
    @staticmethod
    def min_length_key(slot: str) -> str:
        """SI parameter name of the minimum pin-to-pin length of ``slot``.

        Parameters
        ----------
        slot : str
            Cylinder name (``"lift"`` or ``"tilt"``).

        Returns
        -------
        str
            The parameter name, ``"<slot>_L_min"``.
        """
        if slot not in CraneLoad.SLOTS:
            raise ValueError(f"slot {slot!r}: the crane has the slots {list(CraneLoad.SLOTS)}")
        return f"{slot}_L_min"

    def states(self) -> tuple[StateSpec, ...]:
        """``crane.theta1, crane.theta2`` [rad], ``crane.omega1, crane.omega2`` [rad/s].

        Returns
        -------
        tuple of StateSpec
            The four joint states.
        """
        return (
            StateSpec(_S + "theta1", "rad", 1.0, "lift-boom angle from horizontal"),
            StateSpec(_S + "theta2", "rad", 1.0, "tilt-boom angle relative to the lift boom"),
            StateSpec(_S + "omega1", "rad/s", 0.3, "lift-boom angular velocity"),
            StateSpec(_S + "omega2", "rad/s", 0.3, "tilt-boom relative angular velocity"),
        )

    def inputs(self) -> tuple[InputSpec, ...]:
        """Tip force ``crane.F_tip_x``, ``crane.F_tip_y`` [N] (option ``tip_force``).

        Returns
        -------
        tuple of InputSpec
            The two tip-force inputs, or none without the ``tip_force`` option.
        """
        if not self.tip_force:
            return ()
        return (InputSpec(_S + "F_tip_x", "N", "external force on the tip, base-frame x"),
                InputSpec(_S + "F_tip_y", "N", "external force on the tip, base-frame y (up)"))

    # -- equations ---------------------------------------------------------
    def kinematics(self, p: dict, x: dict) -> dict[str, tuple[Any, Any]]:
        """Stroke position ``L(theta) - L_min`` [m] and velocity ``(dL/dtheta) omega`` [m/s].

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key.
        x : dict
            The load's state symbols by local name.

        Returns
        -------
        dict
            Slot -> (stroke position [m], stroke velocity [m/s]).
        """
        lift, tilt = mounts_from_params(p)
        t1, t2 = x[_S + "theta1"], x[_S + "theta2"]
        w1, w2 = x[_S + "omega1"], x[_S + "omega2"]
        return {
            "lift": (stroke_position(t1, lift), lever_arm(t1, lift) * w1),
            "tilt": (stroke_position(t2, tilt), lever_arm(t2, tilt) * w2),
        }

    def dynamics(self, p: dict, x: dict, u: dict, forces: dict) -> MechanicsEquations:
        """Lagrange's equations under the cylinder forces and the tip force.

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key.
        x : dict
            The load's state symbols by local name.
        u : dict
            The load's input symbols (tip forces [N]).
        forces : dict
            Slot -> cylinder force [N] (positive extends).

        Returns
        -------
        MechanicsEquations
            Joint-state derivatives, outputs (tip position, joint torques, lever arms, gravity forces) and the
            kinetic, potential and external-power terms.
        """
        links, bodies = links_from_params(p), bodies_from_params(p)
        lift, tilt = mounts_from_params(p)
        t1, t2 = x[_S + "theta1"], x[_S + "theta2"]
        w1, w2 = x[_S + "omega1"], x[_S + "omega2"]
        eom = equations_of_motion((t1, t2), (w1, w2), links, bodies)
        M, cqd, G = (ca.SX(v) if not isinstance(v, ca.SX | ca.MX) else v
                     for v in (eom.M, eom.Cqd, eom.G))
        J_tip = eom.J_tip if isinstance(eom.J_tip, ca.SX | ca.MX) else ca.SX(eom.J_tip)
        lev1, lev2 = lever_arm(t1, lift), lever_arm(t2, tilt)
        tau_cyl = ca.vertcat(lev1 * forces["lift"], lev2 * forces["tilt"])  # tau = J_L^T F
        qd = ca.vertcat(w1, w2)
        if self.tip_force:
            f_tip = ca.vertcat(u.get(_S + "F_tip_x", 0.0), u.get(_S + "F_tip_y", 0.0))
        else:
            f_tip = ca.vertcat(0.0, 0.0)
        tau_tip = ca.mtimes(J_tip.T, f_tip)  # virtual work of the tip force
        damp = ca.vertcat(bodies.damping[0] * w1, bodies.damping[1] * w2)
        force = tau_cyl + tau_tip - cqd - G - damp
        qdd = ca.solve(M, force)  # M qdd + C qd + G = tau
        tip = eom.tip if isinstance(eom.tip, ca.SX | ca.MX) else ca.SX(eom.tip)
        eq = MechanicsEquations()
        eq.derivatives = {_S + "theta1": w1, _S + "theta2": w2,
                          _S + "omega1": qdd[0], _S + "omega2": qdd[1]}
        eq.outputs = {
            "tip_x": tip[0], "tip_y": tip[1],
            "theta1": t1, "theta2": t2,
            "tau1": tau_cyl[0], "tau2": tau_cyl[1],
            "tau_gravity1": -G[0], "tau_gravity2": -G[1],
            "lift.lever": lev1, "tilt.lever": lev2,
            "lift.F_gravity": -G[0] / lev1, "tilt.F_gravity": -G[1] / lev2,
            "singularity": singularity_measure((t1, t2), links),
        }
        eq.kinetic = eom.T
        eq.potential = eom.V
        eq.external_power = ca.dot(f_tip, ca.mtimes(J_tip, qd))
        eq.mass_matrix = M  # the implicit form M qdd = Q for the optimiser's collocation
        eq.generalized_forces = {_S + "omega1": force[0], _S + "omega2": force[1]}
        return eq

    def payload_parameter(self, slot: str) -> str | None:
        """The payload at the tip, ``payload_mass`` (the booms' masses are fixed parameters).

        Parameters
        ----------
        slot : str
            Cylinder name (the payload acts on both).

        Returns
        -------
        str or None
            ``"payload_mass"``.
        """
        self._joint(slot)
        return "payload_mass"

    def gravity_output(self, slot: str) -> str | None:
        """``<slot>.F_gravity``: the gravity torque of the joint over the lever arm.

        Parameters
        ----------
        slot : str
            Cylinder name.

        Returns
        -------
        str or None
            ``"<slot>.F_gravity"``.
        """
        self._joint(slot)
        return f"{slot}.F_gravity"

    def slot_states(self, slot: str) -> tuple[str, str]:
        """Joint angle and rate of the joint a cylinder drives (lift: joint 1, tilt: joint 2).

        Parameters
        ----------
        slot : str
            Cylinder name (``"lift"`` or ``"tilt"``).

        Returns
        -------
        (str, str)
            Names of the joint angle and rate states.
        """
        k = self._joint(slot)
        return f"{_S}theta{k}", f"{_S}omega{k}"

    def slot_state_values(self, values: dict[str, float], slot: str, position: float,
                          velocity: float) -> dict[str, float]:
        """Joint angle from the stroke (law of cosines) and rate ``v / (dL/dtheta)``.

        Parameters
        ----------
        values : dict
            SI crane parameters by name (numbers).
        slot : str
            Cylinder name.
        position : float
            Stroke position [m] (0 = retracted).
        velocity : float
            Stroke velocity [m/s] (positive extends).

        Returns
        -------
        dict
            Joint angle [rad] and rate [rad/s] by state name.
        """
        k = self._joint(slot)
        mount = mounts_from_params(values)[k - 1]
        theta = float(joint_angle_from_stroke(position, mount))
        return {f"{_S}theta{k}": theta, f"{_S}omega{k}": float(velocity / lever_arm(theta, mount))}

    def tip_strokes(self, values: dict[str, float], x: float, z: float) -> dict[str, float]:
        """Lift and tilt strokes [m] of the tip at ``(x, z)`` [m] (base frame, origin joint 1, z up).

        Closed-form inverse kinematics on the working branch (elbow up, thesis section 4.5), the
        singularity check of section 4.7 (``|sin(theta2 + delta)| >= 0.05``, about 3 deg from full
        stretch or fully folded: the joint rates of a tip speed grow without bound there), the
        stroke positions of the joint angles (law of cosines, the mounts' geometry).

        Parameters
        ----------
        values : dict
            The crane's parameter values (SI, keys without the ``load.`` prefix).
        x, z : float
            The tip point [m].

        Returns
        -------
        dict
            ``{"lift": s1, "tilt": s2}`` strokes [m].

        Raises
        ------
        ValueError
            Out of reach (distance and reachable annulus), a singular pose (angles, kind), or a
            stroke beyond an end (which cylinder, how far).
        """
        links = links_from_params(values)
        mounts = mounts_from_params(values)
        q = inverse_kinematics(float(x), float(z), links, elbow="up")  # ValueError: out of reach
        check_singularity(q, TIP_SINGULAR_BAND, links)  # SingularConfigurationError (a ValueError)
        out = {}
        for slot, mount, theta in zip(self.SLOTS, mounts, q, strict=True):
            s = float(stroke_position(theta, mount))
            stroke = float(mount.stroke)
            if not -1e-3 <= s <= stroke + 1e-3:  # 1 mm: the rounding of a target given in mm
                raise ValueError(f"tip ({x:.4g}, {z:.4g}) m needs the {slot} cylinder at {s * 1e3:.1f} mm "
                                 f"(theta = {math.degrees(theta):.1f} deg), beyond its stroke 0 .. "
                                 f"{stroke * 1e3:g} mm")
            out[slot] = min(max(s, 0.0), stroke)
        return out

    def _joint(self, slot: str) -> int:
        if slot not in self.SLOTS:
            raise ValueError(f"slot {slot!r}: the crane has the slots {list(self.SLOTS)}")
        return self.SLOTS.index(slot) + 1

    def initial_state(self, values: dict[str, float]) -> dict[str, float]:
        """Joint angles at the initial stroke positions ``lift_x0``, ``tilt_x0``; at rest.

        Parameters
        ----------
        values : dict
            SI crane parameters by name (numbers).

        Returns
        -------
        dict
            Joint angles [rad] and rates (zero) by state name.
        """
        lift, tilt = mounts_from_params(values)
        return {
            _S + "theta1": float(joint_angle_from_stroke(crane_param(values, "lift_x0"), lift)),
            _S + "theta2": float(joint_angle_from_stroke(crane_param(values, "tilt_x0"), tilt)),
            _S + "omega1": 0.0,
            _S + "omega2": 0.0,
        }

    def check_values(self, values: dict[str, float]) -> str | None:
        """Describe what is wrong with the parameter values, or return None.

        Checks that each stroke maps monotonically to a joint range without
        a dead centre inside it (5 deg margin), that the lever arm has the
        declared sign, and that the initial stroke positions lie within the
        strokes.

        Parameters
        ----------
        values : dict
            SI crane parameters by name (numbers).

        Returns
        -------
        str or None
            The problems joined by ``"; "``, or None when the values are valid.
        """
        problems = []
        try:
            mounts = mounts_from_params(values)
        except ValueError as exc:
            return str(exc)
        for mount in mounts:
            msg = check_mount(mount, min_margin_deg=5.0)
            if msg:
                problems.append(msg)
        for mount, key in zip(mounts, ("lift_x0", "tilt_x0"), strict=True):
            x0 = float(crane_param(values, key))
            if not 0.0 <= x0 <= float(mount.stroke):
                problems.append(f"{key}_mm = {x0 * 1e3:g}: the initial {mount.name} position "
                                f"must be within the stroke 0 .. {float(mount.stroke) * 1e3:g} mm")
        for key in ("l1", "l2", "l3"):
            v = float(crane_param(values, key))
            if not (v > 0 and math.isfinite(v)):
                problems.append(f"{key}_mm = {v * 1e3:g}: must be > 0")
        return "; ".join(problems) if problems else None
