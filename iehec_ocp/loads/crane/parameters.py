"""The log crane's ``[load]`` parameters (spec section 4) and what is built from them.

The declarations of the global parameters (:data:`CRANE_GLOBAL_PARAMS`, all
global, no slot tables; see ``models/crane_params.toml``), their model-file
defaults (:data:`CRANE_FILE_DEFAULTS`), and the maps from SI parameter values
(numbers or CasADi symbols) to the crane's links, bodies and cylinder mounts
that :class:`~iehec_ocp.loads.crane.load.CraneLoad` and the consumers of the
crane (joystick control, cycles, figures) share; :func:`gravity_load_report`
checks the gravity sign of a parameter set over the stroke box.
"""

from __future__ import annotations

import numpy as np

from iehec_ocp.loads.crane.bodies import CraneBodies
from iehec_ocp.loads.crane.dynamics import static_cylinder_forces
from iehec_ocp.loads.crane.geometry import CylinderMount, joint_angle_from_stroke, joint_range, mount_from_pins
from iehec_ocp.loads.crane.kinematics import CraneLinks
from iehec_ocp.model.component import ParamSpec
from iehec_ocp.model.load import GRAVITY
from iehec_ocp.model.units import split_key

__all__ = [
    "CRANE_FILE_DEFAULTS",
    "CRANE_GLOBAL_PARAMS",
    "crane_param",
    "default_values",
    "links_from_params",
    "bodies_from_params",
    "mounts_from_params",
    "gravity_load_report",
]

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


CRANE_GLOBAL_PARAMS: tuple[ParamSpec, ...] = (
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


def crane_param(p, key: str):
    """One crane parameter by SI name, the default of an optional one when it is not given.

    Parameters
    ----------
    p : mapping
        SI crane parameters by name (floats or CasADi symbols).
    key : str
        SI parameter name (no unit suffix), e.g. ``"l1"``.

    Returns
    -------
    object
        The value in ``p``, or the SI default of an optional parameter.

    Raises
    ------
    ValueError
        A required parameter is missing (the message lists the crane's parameters).
    """
    if key in p:
        return p[key]
    for spec in CRANE_GLOBAL_PARAMS:
        if split_key(spec.key)[0] == key and spec.optional:
            return spec.default
    raise ValueError(f"crane parameter {key!r} is missing; the crane needs "
                     f"{sorted(split_key(s.key)[0] for s in CRANE_GLOBAL_PARAMS)}")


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
    return CraneLinks(crane_param(p, "l1"), crane_param(p, "l2"), crane_param(p, "l3"), crane_param(p, "theta3"))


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
        m1=crane_param(p, "m1"), m2=crane_param(p, "m2"), m3=crane_param(p, "m3"),
        c1=(crane_param(p, "c1_x"), crane_param(p, "c1_y")), c2=(crane_param(p, "c2_x"), crane_param(p, "c2_y")),
        c3=(crane_param(p, "c3_x"), crane_param(p, "c3_y")),
        J1=crane_param(p, "J1"), J2=crane_param(p, "J2"), J3=crane_param(p, "J3"),
        payload=crane_param(p, "payload_mass"), damping=(crane_param(p, "damping1"), crane_param(p, "damping2")),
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
    lift = mount_from_pins((crane_param(p, "lift_base_x"), crane_param(p, "lift_base_y")),
                           (crane_param(p, "pivot1_x"), crane_param(p, "pivot1_y")),
                           (crane_param(p, "lift_rod_x"), crane_param(p, "lift_rod_y")),
                           crane_param(p, "lift_L_min"), crane_param(p, "lift_stroke"),
                           crane_param(p, "lift_lever_sign"), "lift")
    tilt = mount_from_pins((crane_param(p, "tilt_base_x"), crane_param(p, "tilt_base_y")),
                           (crane_param(p, "l1"), 0.0 * crane_param(p, "l1")),
                           (crane_param(p, "tilt_rod_x"), crane_param(p, "tilt_rod_y")),
                           crane_param(p, "tilt_L_min"), crane_param(p, "tilt_stroke"),
                           crane_param(p, "tilt_lever_sign"), "tilt")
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
    q0 = (float(joint_angle_from_stroke(crane_param(values, "lift_x0"), lift)),
          float(joint_angle_from_stroke(crane_param(values, "tilt_x0"), tilt)))
    F0 = static_cylinder_forces(q0, links, bodies, lift, tilt)
    return {
        "lift_min": float(F[..., 0].min()), "lift_max": float(F[..., 0].max()),
        "tilt_min": float(F[..., 1].min()), "tilt_max": float(F[..., 1].max()),
        "lift_pushed_in": float(np.all(F[..., 0] > 0)),
        "tilt_pulled_out": float(np.all(F[..., 1] < 0)),
        "lift_at_x0": float(F0[0]), "tilt_at_x0": float(F0[1]),
    }
