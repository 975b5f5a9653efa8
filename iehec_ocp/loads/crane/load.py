"""The log crane as the mechanical load of the circuit (spec section 4).

:class:`CraneLoad` owns the four mechanical states
``crane.theta1, crane.theta2`` [rad] and ``crane.omega1, crane.omega2``
[rad/s].  It tells the circuit the stroke position and velocity of the
``lift`` and ``tilt`` cylinders (``x = L(theta) - L_min``,
``v = (dL/dtheta) omega``, :mod:`iehec_ocp.loads.crane.geometry`) and integrates
the Lagrangian rigid-body dynamics (:mod:`iehec_ocp.loads.crane.dynamics`) under
the cylinder forces, mapped to joint torques by ``tau = J_L^T F``.

Parameters (``[load]`` table of a model file, ``type = "crane"``, no slot
tables; see ``models/crane_params.toml``) are all global: link lengths,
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
:func:`gravity_load_report` computes these figures for any parameter set.

Options (strings / booleans in ``[load]``): ``tip_force`` (default true)
adds the inputs ``crane.F_tip_x``, ``crane.F_tip_y`` [N], an external force
on the tip in base-frame axes.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from iehec_ocp.loads.crane.dynamics import CraneBodies, equations_of_motion, static_cylinder_forces
from iehec_ocp.loads.crane.geometry import (
    CylinderMount,
    check_mount,
    joint_angle_from_stroke,
    joint_range,
    lever_arm,
    mount_from_pins,
    stroke_position,
)
from iehec_ocp.loads.crane.inverse import inverse_kinematics
from iehec_ocp.loads.crane.jacobians import check_singularity, singularity_measure
from iehec_ocp.loads.crane.kinematics import CraneLinks
from iehec_ocp.model.component import InputSpec, ParamSpec, StateSpec
from iehec_ocp.model.load import GRAVITY, MechanicalLoad, MechanicsEquations
from iehec_ocp.model.units import split_key

__all__ = [
    "CraneLoad",
    "CRANE_FILE_DEFAULTS",
    "default_values",
    "links_from_params",
    "bodies_from_params",
    "mounts_from_params",
    "gravity_load_report",
]

_S = "crane."  # state / input prefix

#: Smallest ``|sin(theta2 + delta)|`` of a tip target (about 3 deg from a singularity, section 4.7).
TIP_SINGULAR_BAND = 0.05

#: Default ``[load]`` values in model-file units (keys with unit suffix);
#: the provenance of each is in ``models/crane_params.toml``.
CRANE_FILE_DEFAULTS: dict[str, float] = {
    "l1_mm": 2875.0,
    "l2_mm": 2580.0,
    "l3_mm": 400.0,
    "theta3_deg": 0.0,
    "pivot1_x_mm": -90.0,
    "pivot1_y_mm": 1426.0,
    "lift_base_x_mm": 170.0,
    "lift_base_y_mm": 386.0,
    "lift_rod_x_mm": 304.0,
    "lift_rod_y_mm": -100.0,
    "tilt_base_x_mm": 1258.0,
    "tilt_base_y_mm": 195.0,
    "tilt_rod_x_mm": -720.0,
    "tilt_rod_y_mm": 580.0,
    "lift_L_min_mm": 820.0,
    "tilt_L_min_mm": 1050.0,
    "lift_stroke_mm": 530.0,
    "tilt_stroke_mm": 780.0,
    "lift_lever_sign": 1.0,
    "tilt_lever_sign": -1.0,
    "m1": 143.7,
    "m2": 177.3,
    "m3": 58.6,
    "c1_x_mm": 1400.0,
    "c1_y_mm": 0.0,
    "c2_x_mm": 1149.0,
    "c2_y_mm": 0.0,
    "c3_x_mm": 200.0,
    "c3_y_mm": 0.0,
    "J1": 108.5,
    "J2": 116.3,
    "J3": 1.58,
    "payload_mass": 0.0,
    "damping1": 0.0,
    "damping2": 0.0,
    "lift_x0_mm": 0.0,
    "tilt_x0_mm": 780.0,
}


def _opt(key: str, description: str, check: str, unit: str) -> ParamSpec:
    """Optional parameter whose SI default is the file default converted."""
    factor = split_key(key)[1]
    return ParamSpec(key, description, check, unit, optional=True,
                     default=CRANE_FILE_DEFAULTS[key] * factor)


_GLOBAL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("l1_mm", "lift-boom pivot to tilt-boom pivot (link 1)", "positive", "m"),
    ParamSpec("l2_mm", "tilt boom, joint 2 to the extension (link 2)", "positive", "m"),
    ParamSpec("l3_mm", "fixed extension to the grapple point (link 3)", "positive", "m"),
    _opt("theta3_deg", "fixed angle of the extension relative to the tilt boom", "any", "rad"),
    ParamSpec("pivot1_x_mm", "lift-boom pivot (joint 1), pillar frame, x", "any", "m"),
    ParamSpec("pivot1_y_mm", "lift-boom pivot (joint 1), pillar frame, y", "any", "m"),
    ParamSpec("lift_base_x_mm", "lift-cylinder pin on the pillar, pillar frame, x", "any", "m"),
    ParamSpec("lift_base_y_mm", "lift-cylinder pin on the pillar, pillar frame, y", "any", "m"),
    ParamSpec("lift_rod_x_mm", "lift-cylinder pin on the lift boom, lift-boom frame, x",
              "any", "m"),
    ParamSpec("lift_rod_y_mm", "lift-cylinder pin on the lift boom, lift-boom frame, y",
              "any", "m"),
    ParamSpec("tilt_base_x_mm", "tilt-cylinder pin on the lift boom, lift-boom frame "
              "(origin joint 1), x", "any", "m"),
    ParamSpec("tilt_base_y_mm", "tilt-cylinder pin on the lift boom, lift-boom frame, y",
              "any", "m"),
    ParamSpec("tilt_rod_x_mm", "tilt-cylinder pin on the tilt boom, tilt-boom frame "
              "(origin joint 2), x", "any", "m"),
    ParamSpec("tilt_rod_y_mm", "tilt-cylinder pin on the tilt boom, tilt-boom frame, y",
              "any", "m"),
    ParamSpec("lift_L_min_mm", "lift cylinder pin-to-pin length fully retracted", "positive",
              "m"),
    ParamSpec("tilt_L_min_mm", "tilt cylinder pin-to-pin length fully retracted", "positive",
              "m"),
    ParamSpec("lift_stroke_mm", "lift cylinder stroke (= its component's stroke_mm)",
              "positive", "m"),
    ParamSpec("tilt_stroke_mm", "tilt cylinder stroke (= its component's stroke_mm)",
              "positive", "m"),
    _opt("lift_lever_sign", "+1: extending the lift cylinder increases theta1", "sign", "-"),
    _opt("tilt_lever_sign", "-1: extending the tilt cylinder decreases theta2", "sign", "-"),
    ParamSpec("m1", "lift boom mass [kg]", "positive", "kg"),
    ParamSpec("m2", "tilt boom mass incl. the lumped tilt linkage [kg]", "positive", "kg"),
    ParamSpec("m3", "extension boom mass [kg]", "positive", "kg"),
    ParamSpec("c1_x_mm", "lift-boom centre of mass, frame {1}, x", "any", "m"),
    ParamSpec("c1_y_mm", "lift-boom centre of mass, frame {1}, y", "any", "m"),
    ParamSpec("c2_x_mm", "tilt-boom centre of mass, frame {2}, x", "any", "m"),
    ParamSpec("c2_y_mm", "tilt-boom centre of mass, frame {2}, y", "any", "m"),
    ParamSpec("c3_x_mm", "extension centre of mass, frame {3}, x", "any", "m"),
    ParamSpec("c3_y_mm", "extension centre of mass, frame {3}, y", "any", "m"),
    ParamSpec("J1", "lift-boom inertia about its centre of mass [kg m^2]", "positive",
              "kg m^2"),
    ParamSpec("J2", "tilt-boom inertia about its centre of mass [kg m^2]", "positive",
              "kg m^2"),
    ParamSpec("J3", "extension inertia about its centre of mass [kg m^2]", "positive",
              "kg m^2"),
    _opt("payload_mass", "payload point mass at the tip [kg]", "nonnegative", "kg"),
    _opt("damping1", "viscous damping of joint 1 [N m s/rad]", "nonnegative", "N m s/rad"),
    _opt("damping2", "viscous damping of joint 2 [N m s/rad]", "nonnegative", "N m s/rad"),
    ParamSpec("lift_x0_mm", "initial lift stroke position (0 = retracted)", "nonnegative", "m"),
    ParamSpec("tilt_x0_mm", "initial tilt stroke position (0 = retracted)", "nonnegative", "m"),
)


def default_values() -> dict[str, float]:
    """The default parameters in SI, keyed by SI name (as a circuit passes them).

    Returns
    -------
    dict
        SI parameter name -> default value (SI).
    """
    return {split_key(k)[0]: v * split_key(k)[1] for k, v in CRANE_FILE_DEFAULTS.items()}


def _get(p, key: str):
    if key in p:
        return p[key]
    for spec in _GLOBAL_PARAMS:
        if split_key(spec.key)[0] == key and spec.optional:
            return spec.default
    raise ValueError(f"crane parameter {key!r} is missing; the crane needs "
                     f"{sorted(split_key(s.key)[0] for s in _GLOBAL_PARAMS)}")


def links_from_params(p) -> CraneLinks:
    """:class:`CraneLinks` from SI parameters (numbers or CasADi symbols).

    Parameters
    ----------
    p : mapping
        SI crane parameters by name (floats or CasADi symbols).

    Returns
    -------
    CraneLinks
        Link lengths ``l1``, ``l2``, ``l3`` [m] and extension angle ``theta3`` [rad].
    """
    return CraneLinks(_get(p, "l1"), _get(p, "l2"), _get(p, "l3"), _get(p, "theta3"))


def bodies_from_params(p) -> CraneBodies:
    """:class:`CraneBodies` from SI parameters (numbers or CasADi symbols).

    Parameters
    ----------
    p : mapping
        SI crane parameters by name (floats or CasADi symbols).

    Returns
    -------
    CraneBodies
        Masses, centres of mass, inertias and damping of the booms and the payload.
    """
    return CraneBodies(
        m1=_get(p, "m1"), m2=_get(p, "m2"), m3=_get(p, "m3"),
        c1=(_get(p, "c1_x"), _get(p, "c1_y")), c2=(_get(p, "c2_x"), _get(p, "c2_y")),
        c3=(_get(p, "c3_x"), _get(p, "c3_y")),
        J1=_get(p, "J1"), J2=_get(p, "J2"), J3=_get(p, "J3"),
        payload=_get(p, "payload_mass"), damping=(_get(p, "damping1"), _get(p, "damping2")),
        gravity=GRAVITY,
    )


def mounts_from_params(p) -> tuple[CylinderMount, CylinderMount]:
    """Lift and tilt :class:`CylinderMount` from SI parameters.

    The lift pins are given in the pillar frame together with the joint-1
    pivot; the tilt base pin in the lift-boom frame, where joint 2 is at
    ``(l1, 0)``; each rod pin in the frame of the boom it is fixed to.

    Parameters
    ----------
    p : mapping
        SI crane parameters by name (floats or CasADi symbols).

    Returns
    -------
    lift : CylinderMount
        Mount of the lift cylinder (spans joint 1).
    tilt : CylinderMount
        Mount of the tilt cylinder (spans joint 2).
    """
    lift = mount_from_pins((_get(p, "lift_base_x"), _get(p, "lift_base_y")),
                           (_get(p, "pivot1_x"), _get(p, "pivot1_y")),
                           (_get(p, "lift_rod_x"), _get(p, "lift_rod_y")),
                           _get(p, "lift_L_min"), _get(p, "lift_stroke"),
                           _get(p, "lift_lever_sign"), "lift")
    tilt = mount_from_pins((_get(p, "tilt_base_x"), _get(p, "tilt_base_y")),
                           (_get(p, "l1"), 0.0 * _get(p, "l1")),
                           (_get(p, "tilt_rod_x"), _get(p, "tilt_rod_y")),
                           _get(p, "tilt_L_min"), _get(p, "tilt_stroke"),
                           _get(p, "tilt_lever_sign"), "tilt")
    return lift, tilt


def gravity_load_report(values: dict[str, float], samples: int = 21) -> dict[str, float]:
    """Static cylinder forces over the stroke box, for the gravity-sign check.

    The holding forces ``F = G / (dL/dtheta)`` (:func:`static_cylinder_forces`)
    on a ``samples x samples`` grid of the two strokes.  Gravity pushes the
    lift cylinder in where ``F_lift > 0`` and pulls the tilt cylinder out
    where ``F_tilt < 0`` (the convention of the mass-load variant).

    Parameters
    ----------
    values : dict
        SI crane parameters by name (numbers).
    samples : int, optional
        Grid points per stroke.

    Returns
    -------
    dict
        ``lift_min``, ``lift_max``, ``tilt_min``, ``tilt_max`` [N],
        ``lift_pushed_in`` and ``tilt_pulled_out`` (1.0 / 0.0 over the
        whole box), ``lift_at_x0``, ``tilt_at_x0`` [N] at the initial pose.
    """
    links, bodies = links_from_params(values), bodies_from_params(values)
    lift, tilt = mounts_from_params(values)
    t1 = np.linspace(*joint_range(lift), samples)
    t2 = np.linspace(*joint_range(tilt), samples)
    F = np.array([[static_cylinder_forces((a, b), links, bodies, lift, tilt) for b in t2]
                  for a in t1])
    q0 = (float(joint_angle_from_stroke(_get(values, "lift_x0"), lift)),
          float(joint_angle_from_stroke(_get(values, "tilt_x0"), tilt)))
    F0 = static_cylinder_forces(q0, links, bodies, lift, tilt)
    return {
        "lift_min": float(F[..., 0].min()), "lift_max": float(F[..., 0].max()),
        "tilt_min": float(F[..., 1].min()), "tilt_max": float(F[..., 1].max()),
        "lift_pushed_in": float(np.all(F[..., 0] > 0)),
        "tilt_pulled_out": float(np.all(F[..., 1] < 0)),
        "lift_at_x0": float(F0[0]), "tilt_at_x0": float(F0[1]),
    }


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
    global_params = _GLOBAL_PARAMS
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
        qdd = ca.solve(M, tau_cyl + tau_tip - cqd - G - damp)  # M qdd + C qd + G = tau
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
            _S + "theta1": float(joint_angle_from_stroke(_get(values, "lift_x0"), lift)),
            _S + "theta2": float(joint_angle_from_stroke(_get(values, "tilt_x0"), tilt)),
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
            x0 = float(_get(values, key))
            if not 0.0 <= x0 <= float(mount.stroke):
                problems.append(f"{key}_mm = {x0 * 1e3:g}: the initial {mount.name} position "
                                f"must be within the stroke 0 .. {float(mount.stroke) * 1e3:g} mm")
        for key in ("l1", "l2", "l3"):
            v = float(_get(values, key))
            if not (v > 0 and math.isfinite(v)):
                problems.append(f"{key}_mm = {v * 1e3:g}: must be > 0")
        return "; ".join(problems) if problems else None
