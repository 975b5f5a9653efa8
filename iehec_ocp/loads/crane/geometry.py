"""Cylinder mounting geometry of the log crane: pin-to-pin lengths and levers.

Each cylinder is a straight pin-to-pin connector across one revolute joint:
its *base* pin is fixed in the proximal body and its *rod* pin in the distal
body.  With the joint angle ``theta`` and both pins written relative to the
joint axis (the base pin in proximal-frame axes, the rod pin in the distal
frame), the pin-to-pin length is

``L(theta) = |R(theta) r - b| = sqrt(r_b^2 + r_r^2 - 2 r_b r_r cos(theta + phi))``

(law of cosines; ``r_b = |b|``, ``r_r = |r|``, ``phi = angle(r) - angle(b)``)
and its lever arm, the factor of the principle of virtual work
(``tau = (dL/dtheta) F``), is

``dL/dtheta = (b x R(theta) r) / L = r_b r_r sin(theta + phi) / L``.

The lever arm vanishes at the two *dead centres* (``theta + phi = 0``: pins
in line on the same side, shortest length ``|r_b - r_r|``; ``= pi``: in line
on opposite sides, longest ``r_b + r_r``).  Between them ``L`` is monotonic;
a usable mounting keeps the whole stroke ``[L_min, L_min + stroke]`` strictly
inside one such branch.  ``lever_sign`` says which branch: ``+1`` when
extending the cylinder increases ``theta``, ``-1`` when it decreases it.

Stroke position (circuit convention): ``x = L(theta) - L_min``, ``x = 0``
fully retracted, ``x = stroke`` fully extended.

Default mounts (spec section 4; (P) public PATU crane multibody model, (A)
chosen here):

* Lift cylinder (P): pillar pin (0.170, 0.386) m with the lift-boom pivot at
  (-0.090, 1.426) m in the pillar frame, boom pin (0.304, -0.100) m in the
  lift-boom frame; ``L_min = 0.820`` m (P, "cylinder length" of the PATU
  model), stroke 0.530 m (T).  Extending raises the lift boom (lever > 0):
  ``theta1`` from -25.3 deg (x = 0, boom lowest) to +88.6 deg (x = 0.53 m);
  lever arm 0.224 m .. 0.141 m, 32.4 deg / 33.7 deg from the dead centres.
* Tilt cylinder (A, direct-acting replacement of the real two-bracket
  linkage): base pin on the lift boom at the real linkage's base
  (1.258, 0.195) m (P, lift-boom frame, origin at joint 1; joint 2 at
  (2.875, 0)), rod pin on a lever ("horn") of the tilt boom at
  (-0.720, 0.580) m in the tilt-boom frame (origin at joint 2, x along the
  boom): 0.925 m from joint 2, behind it and above the boom axis.
  ``L_min = 1.050`` m (P, "cylinder length" of the PATU model), stroke
  0.780 m (T).  Extending folds the tilt boom down (lever < 0): ``theta2``
  from -5.0 deg (x = 0) to -55.0 deg (x = 0.78 m), lever arm -0.863 m ..
  -0.822 m, 37 deg and 93 deg from the dead centres.  The real linkage pin
  (-0.095, 0.243) m is only 0.26 m from the joint; a direct-acting cylinder
  with such a short lever can travel at most 2 x 0.26 = 0.52 m between its
  dead centres, less than the 0.78 m stroke, hence the longer lever.  The
  tilt range is kept within ``-90 deg - theta1_min < theta2 < 90 deg -
  theta1_max`` so that the outer booms stay on the working side of joint 2
  over the whole stroke box (gravity then pulls the tilt rod out, see
  :mod:`iehec_ocp.loads.crane.load`), and short of full stretch (``theta2 = 0``,
  a kinematic singularity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from iehec_ocp.loads.crane.symbolic import finish, is_symbolic

__all__ = [
    "CylinderMount",
    "LIFT_MOUNT",
    "TILT_MOUNT",
    "PILLAR_LIFT_PIN",
    "LIFT_PIVOT",
    "LIFT_BOOM_LIFT_PIN",
    "LIFT_BOOM_TILT_PIN",
    "TILT_BOOM_TILT_PIN",
    "mount_from_pins",
    "pin_geometry",
    "cylinder_length",
    "lever_arm",
    "stroke_position",
    "stroke_velocity",
    "joint_angle_from_length",
    "joint_angle_from_stroke",
    "dead_centres",
    "joint_range",
    "check_mount",
    "mount_report",
]

#: Lift-cylinder pin on the pillar, pillar frame [m] (P).
PILLAR_LIFT_PIN = (0.170, 0.386)
#: Lift-boom pivot (joint 1) on the pillar, pillar frame [m] (P).
LIFT_PIVOT = (-0.090, 1.426)
#: Lift-cylinder rod pin on the lift boom, lift-boom frame [m] (P).
LIFT_BOOM_LIFT_PIN = (0.304, -0.100)
#: Tilt-cylinder base pin on the lift boom, lift-boom frame (origin joint 1) [m] (P).
LIFT_BOOM_TILT_PIN = (1.258, 0.195)
#: Tilt-cylinder rod pin on the tilt boom, tilt-boom frame (origin joint 2) [m] (A).
TILT_BOOM_TILT_PIN = (-0.720, 0.580)


@dataclass(frozen=True)
class CylinderMount:
    """A cylinder between a pin on the proximal and a pin on the distal body.

    Fields may be floats or CasADi symbols.

    Parameters
    ----------
    base : (float, float)
        Base pin, fixed in the proximal body, relative to the joint axis, in
        proximal-frame axes [m].
    rod : (float, float)
        Rod pin, fixed in the distal body, in the distal frame (origin on the
        joint axis, x along the distal link) [m].
    L_min : float
        Pin-to-pin length fully retracted [m].
    stroke : float
        Stroke [m].
    lever_sign : int
        +1 if extending increases the joint angle, -1 if it decreases it
        (selects the branch of the inverse map).
    name : str
        Label used in messages.
    """

    base: tuple[Any, Any]
    rod: tuple[Any, Any]
    L_min: Any
    stroke: Any
    lever_sign: Any = 1
    name: str = "cylinder"

    def __post_init__(self):
        if len(self.base) != 2 or len(self.rod) != 2:
            raise ValueError(f"{self.name}: base and rod pins must be (x, y) pairs; got "
                             f"base = {self.base!r}, rod = {self.rod!r}")
        for key in ("L_min", "stroke"):
            v = getattr(self, key)
            if not is_symbolic(v) and not float(v) > 0.0:
                raise ValueError(f"{self.name}: {key} = {v!r}: must be > 0 m")
        if not is_symbolic(self.lever_sign) and float(self.lever_sign) not in (-1.0, 1.0):
            raise ValueError(f"{self.name}: lever_sign = {self.lever_sign!r}: must be +1 or -1")
        if not is_symbolic(*self.base, *self.rod):
            if math.hypot(*map(float, self.base)) == 0.0 or math.hypot(*map(float, self.rod)) == 0:
                raise ValueError(f"{self.name}: a pin on the joint axis has no lever "
                                 f"(base = {self.base!r}, rod = {self.rod!r})")

    @property
    def symbolic(self) -> bool:
        """Whether any field is a CasADi symbol."""
        return is_symbolic(*self.base, *self.rod, self.L_min, self.stroke, self.lever_sign)


def mount_from_pins(base_pin, joint, rod_pin, L_min, stroke, lever_sign=1,
                    name: str = "cylinder") -> CylinderMount:
    """Mount from a base pin and the joint position given in the same proximal frame.

    Parameters
    ----------
    base_pin, joint : (float, float)
        Base pin and joint axis in the proximal body's frame [m].
    rod_pin : (float, float)
        Rod pin in the distal frame (origin on the joint axis) [m].
    L_min : float or casadi expression
        As in :class:`CylinderMount`: pin-to-pin length fully retracted [m].
    stroke : float or casadi expression
        As in :class:`CylinderMount`: stroke [m].
    lever_sign : int, optional
        As in :class:`CylinderMount`: +1 or -1, the sign of ``dL/dtheta`` on the working branch.
    name : str, optional
        As in :class:`CylinderMount`: the cylinder's name, used in messages.

    Returns
    -------
    CylinderMount
        The mount, the base pin expressed relative to the joint axis.
    """
    base = (base_pin[0] - joint[0], base_pin[1] - joint[1])
    return CylinderMount(base, tuple(rod_pin), L_min, stroke, lever_sign, name)


#: Lift cylinder, across joint 1 (pillar -> lift boom), see the module docstring.
LIFT_MOUNT = mount_from_pins(PILLAR_LIFT_PIN, LIFT_PIVOT, LIFT_BOOM_LIFT_PIN,
                             L_min=0.820, stroke=0.530, lever_sign=1, name="lift")
#: Tilt cylinder, across joint 2 (lift boom -> tilt boom), see the module docstring.
TILT_MOUNT = mount_from_pins(LIFT_BOOM_TILT_PIN, (2.875, 0.0), TILT_BOOM_TILT_PIN,
                             L_min=1.050, stroke=0.780, lever_sign=-1, name="tilt")


# -------------------------------------------------------------- the maps --
def pin_geometry(mount: CylinderMount):
    """``(r_b, r_r, phi)``: pin radii about the joint [m] and ``phi`` [rad].

    ``L^2 = r_b^2 + r_r^2 - 2 r_b r_r cos(theta + phi)`` (law of cosines).

    Parameters
    ----------
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    r_b : float or casadi expression
        Distance of the base pin from the joint axis [m].
    r_r : float or casadi expression
        Distance of the rod pin from the joint axis [m].
    phi : float or casadi expression
        Angle offset of the law of cosines [rad].
    """
    bx, by = mount.base
    rx, ry = mount.rod
    rb = ca.sqrt(bx**2 + by**2)
    rr = ca.sqrt(rx**2 + ry**2)
    phi = ca.atan2(ry, rx) - ca.atan2(by, bx)
    sym = mount.symbolic
    return finish(rb, sym), finish(rr, sym), finish(phi, sym)


def _rod_pin(theta, mount: CylinderMount):
    c, s = ca.cos(theta), ca.sin(theta)
    rx, ry = mount.rod
    return c * rx - s * ry, s * rx + c * ry


def cylinder_length(theta, mount: CylinderMount):
    """Pin-to-pin length ``L(theta) = |R(theta) r - b|`` [m].

    Parameters
    ----------
    theta : float or casadi expression
        Angle of the joint the cylinder spans [rad].
    mount : CylinderMount
        The cylinder mount (pins, ``L_min``, stroke).

    Returns
    -------
    float or casadi expression
        ``L(theta)`` [m].
    """
    px, py = _rod_pin(theta, mount)
    dx, dy = px - mount.base[0], py - mount.base[1]
    L = ca.sqrt(dx**2 + dy**2)  # pin-to-pin distance
    return finish(L, is_symbolic(theta) or mount.symbolic)


def lever_arm(theta, mount: CylinderMount):
    """Lever arm ``dL/dtheta = (b x R(theta) r) / L`` [m/rad].

    The joint torque of a cylinder force ``F`` (positive pushes the rod
    out) is ``tau = (dL/dtheta) F`` (principle of virtual work); the stroke
    velocity is ``v = (dL/dtheta) omega``.

    Parameters
    ----------
    theta : float or casadi expression
        Angle of the joint the cylinder spans [rad].
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    float or casadi expression
        ``dL/dtheta`` [m/rad].
    """
    px, py = _rod_pin(theta, mount)
    bx, by = mount.base
    L = ca.sqrt((px - bx) ** 2 + (py - by) ** 2)
    lev = (bx * py - by * px) / L  # d|R r - b|/dtheta
    return finish(lev, is_symbolic(theta) or mount.symbolic)


def stroke_position(theta, mount: CylinderMount):
    """Stroke position ``x = L(theta) - L_min`` [m] (0 = fully retracted).

    Parameters
    ----------
    theta : float or casadi expression
        Joint angle [rad].
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    float or casadi expression
        ``x`` [m].
    """
    L = cylinder_length(theta, mount)
    return L - mount.L_min


def stroke_velocity(theta, omega, mount: CylinderMount):
    """Stroke velocity ``v = (dL/dtheta) omega`` [m/s].

    Parameters
    ----------
    theta : float or casadi expression
        Joint angle [rad].
    omega : float or casadi expression
        Joint rate [rad/s].
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    float or casadi expression
        ``v`` [m/s] (positive extends).
    """
    return lever_arm(theta, mount) * omega


def _branch_centre(mount: CylinderMount):
    """Angle of the largest lever on the working branch, wrapped to (-pi, pi]."""
    _, _, phi = pin_geometry(mount)
    c = mount.lever_sign * math.pi / 2 - phi
    return ca.atan2(ca.sin(c), ca.cos(c))


def joint_angle_from_length(L, mount: CylinderMount):
    """Joint angle for a pin-to-pin length, closed form (law of cosines).

    ``gamma = lever_sign * acos((r_b^2 + r_r^2 - L^2) / (2 r_b r_r))`` and
    ``theta = gamma - phi``, taken on the working branch (the result lies
    within +-90 deg of the branch centre, so the map is continuous over
    the stroke).

    Parameters
    ----------
    L : float or casadi expression
        Pin-to-pin length [m].
    mount : CylinderMount
        The cylinder mount (pins and working branch).

    Returns
    -------
    float or casadi expression
        ``theta`` [rad].

    Raises
    ------
    ValueError
        If a numeric ``L`` is outside ``[|r_b - r_r|, r_b + r_r]``.
    """
    rb, rr, _ = pin_geometry(mount)
    sym = is_symbolic(L) or mount.symbolic
    c = (rb**2 + rr**2 - L**2) / (2 * rb * rr)
    if not sym:
        lo, hi = abs(rb - rr), rb + rr
        if not lo - 1e-12 <= float(L) <= hi + 1e-12:
            raise ValueError(f"{mount.name}: pin-to-pin length L = {float(L):.6g} m is not "
                             f"reachable; the pins allow {lo:.6g} .. {hi:.6g} m")
        c = min(1.0, max(-1.0, float(c)))
    gamma = mount.lever_sign * ca.acos(c)
    centre = _branch_centre(mount)
    theta = centre + (gamma - mount.lever_sign * math.pi / 2)  # = gamma - phi, on the branch
    return finish(theta, sym)


def joint_angle_from_stroke(x, mount: CylinderMount):
    """Joint angle at stroke position ``x`` [m] (``L = L_min + x``) [rad].

    Parameters
    ----------
    x : float or casadi expression
        Stroke position [m] (0 = retracted).
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    float or casadi expression
        ``theta`` [rad].
    """
    return joint_angle_from_length(mount.L_min + x, mount)


def dead_centres(mount: CylinderMount):
    """The dead centres bounding the working branch [rad].

    Parameters
    ----------
    mount : CylinderMount
        The cylinder mount.

    Returns
    -------
    theta_short : float or casadi expression
        Angle of the shortest pin-to-pin length ``|r_b - r_r|`` [rad].
    theta_long : float or casadi expression
        Angle of the longest pin-to-pin length ``r_b + r_r`` [rad]; the lever is zero at both.
    """
    centre = _branch_centre(mount)
    sym = mount.symbolic
    return (finish(centre - mount.lever_sign * math.pi / 2, sym),
            finish(centre + mount.lever_sign * math.pi / 2, sym))


def _numeric(mount: CylinderMount, what: str):
    if mount.symbolic:
        raise ValueError(f"{what} needs a numeric mount; {mount.name} has CasADi symbols")


def joint_range(mount: CylinderMount) -> tuple[float, float]:
    """Joint angles at the two ends of the stroke [rad].

    Parameters
    ----------
    mount : CylinderMount
        A numeric cylinder mount.

    Returns
    -------
    theta_retracted : float
        Joint angle at ``x = 0`` [rad].
    theta_extended : float
        Joint angle at ``x = stroke`` [rad].

    Raises
    ------
    ValueError
        If the stroke is not reachable without passing a dead centre.
    """
    _numeric(mount, "joint_range")
    rb, rr, _ = pin_geometry(mount)
    lo, hi = abs(rb - rr), rb + rr
    L0, L1 = float(mount.L_min), float(mount.L_min + mount.stroke)
    if not (lo < L0 and L1 < hi):
        raise ValueError(f"{mount.name}: the stroke L = {L0:.4g} .. {L1:.4g} m passes a dead "
                         f"centre; the pins give a monotonic length only in ({lo:.4g}, "
                         f"{hi:.4g}) m")
    return float(joint_angle_from_length(L0, mount)), float(joint_angle_from_length(L1, mount))


def mount_report(mount: CylinderMount, samples: int = 201) -> dict[str, float]:
    """Figures of a numeric mount (angles in degrees, lengths in metres).

    Keys: ``r_base``, ``r_rod``, ``L_reach_min``, ``L_reach_max``,
    ``theta_retracted_deg``, ``theta_extended_deg``, ``dead_centre_short_deg``,
    ``dead_centre_long_deg``, ``margin_short_deg``, ``margin_long_deg``
    (angular distance of the stroke ends from the dead centres),
    ``lever_retracted``, ``lever_extended``, ``lever_min_abs`` and
    ``lever_max_abs`` (over ``samples`` stroke positions), ``lever_sign_ok``
    (1.0 if the lever has the declared sign over the whole stroke).

    Parameters
    ----------
    mount : CylinderMount
        A numeric cylinder mount.
    samples : int, optional
        Number of stroke positions at which the lever arm is sampled.

    Returns
    -------
    dict
        The figures listed above, by key.
    """
    _numeric(mount, "mount_report")
    rb, rr, _ = pin_geometry(mount)
    t0, t1 = joint_range(mount)
    ds, dl = dead_centres(mount)
    th = np.linspace(t0, t1, samples)
    lev = np.array([lever_arm(t, mount) for t in th])
    return {
        "r_base": rb,
        "r_rod": rr,
        "L_reach_min": abs(rb - rr),
        "L_reach_max": rb + rr,
        "theta_retracted_deg": math.degrees(t0),
        "theta_extended_deg": math.degrees(t1),
        "dead_centre_short_deg": math.degrees(ds),
        "dead_centre_long_deg": math.degrees(dl),
        "margin_short_deg": abs(math.degrees(t0 - ds)),
        "margin_long_deg": abs(math.degrees(dl - t1)),
        "lever_retracted": float(lev[0]),
        "lever_extended": float(lev[-1]),
        "lever_min_abs": float(np.min(np.abs(lev))),
        "lever_max_abs": float(np.max(np.abs(lev))),
        "lever_sign_ok": float(np.all(np.sign(lev) == float(mount.lever_sign))),
    }


def check_mount(mount: CylinderMount, min_margin_deg: float = 5.0) -> str | None:
    """Describe what is wrong with a numeric mount, or return None.

    Problems: the stroke passes a dead centre, comes within
    ``min_margin_deg`` of one, or the lever arm has the wrong sign.

    Parameters
    ----------
    mount : CylinderMount
        A numeric cylinder mount.
    min_margin_deg : float, optional
        Smallest accepted angular distance of a stroke end from a dead centre [deg].

    Returns
    -------
    str or None
        A one-line description of the problem, or None when the mount is valid.
    """
    try:
        rep = mount_report(mount)
    except ValueError as exc:
        return str(exc)
    if min(rep["margin_short_deg"], rep["margin_long_deg"]) < min_margin_deg:
        return (f"{mount.name}: the stroke ends {rep['margin_short_deg']:.3g} deg / "
                f"{rep['margin_long_deg']:.3g} deg from the dead centres; at least "
                f"{min_margin_deg:g} deg are required (the lever arm must not vanish)")
    if rep["lever_sign_ok"] != 1.0:
        return (f"{mount.name}: the lever arm dL/dtheta does not have the declared sign "
                f"{int(mount.lever_sign):+d} over the stroke (it is {rep['lever_retracted']:.4g}"
                f" m .. {rep['lever_extended']:.4g} m)")
    return None
