"""Planar kinematics of the LUT log crane (thesis chapter 4): frames, links,
forward kinematics (section 4.4) and velocity propagation (section 4.6).

Frames (Craig's modified Denavit-Hartenberg convention, thesis Eq. 4.8-4.13,
all link twists ``alpha_i = 0`` and offsets ``d_i = 0``; every z axis points
out of the plane of the crane):

* ``{0}`` base, fixed to the pillar, origin on the lift-boom pivot (joint 1),
  ``x0`` horizontal towards the working side, ``y0`` vertically up.  It
  coincides with ``{1}`` when ``theta1 = 0`` (lift boom horizontal).
* ``{1}`` lift boom, rotated by ``theta1`` about ``z0``; ``x1`` runs from the
  lift-boom pivot to the tilt-boom pivot (joint 2) at ``(l1, 0)``.
* ``{2}`` tilt boom, origin on joint 2, rotated by ``theta2`` relative to the
  lift boom; the tilt boom ends at ``(l2, 0)``.
* ``{3}`` extension boom, origin at the end of the tilt boom, rotated by the
  *fixed* angle ``theta3`` (default 0: in line with the tilt boom).
* ``{4}`` tip (grapple point) at ``(l3, 0)`` in ``{3}``, orientation of ``{3}``
  (Eq. 4.11).

Only ``theta1`` and ``theta2`` are driven (lift and tilt cylinders); the
thesis keeps ``theta3`` as the third joint of its 3x3 Jacobian (Eq. 4.34).
The Jacobians and the singularities (section 4.7) are in
:mod:`iehec_ocp.loads.crane.jacobians`, the inverse kinematics and the joint
rates of a tip velocity (Eq. 4.35) in :mod:`iehec_ocp.loads.crane.inverse`.

Angles are in rad, lengths in m, rates in rad/s and m/s.  Every function is
written with CasADi operations: called with floats / NumPy arrays it returns
floats / NumPy arrays, called with CasADi ``SX``/``MX`` it returns
expressions (:mod:`iehec_ocp.loads.crane.symbolic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from iehec_ocp.loads.crane.symbolic import components, finish, is_symbolic

__all__ = [
    "CraneLinks",
    "DEFAULT_LINKS",
    "joint_angles",
    "rotation_matrix",
    "effective_outer_link",
    "dh_transform",
    "link_transforms",
    "forward_kinematics",
    "frame_origins",
    "tip_position",
    "tip_pose",
    "propagate_velocities",
    "tip_velocity",
]


# ------------------------------------------------------------------ links --
@dataclass(frozen=True)
class CraneLinks:
    """Link lengths of the planar crane [m] and the fixed extension angle [rad].

    Fields may be floats or CasADi symbols (model parameters).

    Parameters
    ----------
    l1 : float
        Lift-boom pivot to tilt-boom pivot (P: 2.875 m, PATU multibody model).
    l2 : float
        Tilt boom, joint 2 to the extension (P: 2.58 m).
    l3 : float
        Fixed extension to the grapple point (A: 0.4 m, spec section 4).
    theta3 : float
        Fixed angle of the extension relative to the tilt boom (A: 0).
    """

    l1: Any = 2.875
    l2: Any = 2.58
    l3: Any = 0.4
    theta3: Any = 0.0

    def __post_init__(self):
        for name in ("l1", "l2", "l3"):
            v = getattr(self, name)
            if not is_symbolic(v) and not float(v) > 0.0:
                raise ValueError(f"CraneLinks.{name} = {v!r}: link lengths must be > 0 m")
        if not is_symbolic(self.theta3) and not math.isfinite(float(self.theta3)):
            raise ValueError(f"CraneLinks.theta3 = {self.theta3!r}: must be a finite angle [rad]")


#: Default links of the spec (section 4).
DEFAULT_LINKS = CraneLinks()


def joint_angles(theta, links: CraneLinks) -> tuple[Any, Any, Any, int]:
    """``(theta1, theta2, theta3, n)``: theta3 from ``theta`` when it has 3 entries.

    Parameters
    ----------
    theta : sequence of 2 or 3
        ``(theta1, theta2[, theta3])`` [rad], floats or CasADi expressions.
    links : CraneLinks
        Gives ``theta3`` when ``theta`` has 2 entries.

    Returns
    -------
    (theta1, theta2, theta3, n)
        The three angles and the number ``n`` of entries of ``theta``.
    """
    t = components(theta, (2, 3), "theta")
    if len(t) == 3:
        return t[0], t[1], t[2], 3
    return t[0], t[1], links.theta3, 2


def rotation_matrix(angle):
    """Planar rotation ``R(angle) = [[cos, -sin], [sin, cos]]`` (the 2x2 block of Eq. 4.8-4.11).

    Parameters
    ----------
    angle : float or casadi expression
        Rotation angle [rad].

    Returns
    -------
    casadi.DM or casadi expression
        The rotation matrix, shape (2, 2).
    """
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def effective_outer_link(links: CraneLinks = DEFAULT_LINKS):
    """Length ``L_e`` [m] and angle ``delta`` [rad] of joint 2 -> tip in frame ``{2}``.

    ``L_e exp(i delta) = l2 + l3 exp(i theta3)``; with ``theta3 = 0``:
    ``L_e = l2 + l3``, ``delta = 0``.

    Parameters
    ----------
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    L_e : float or casadi expression
        Distance joint 2 -> tip [m].
    delta : float or casadi expression
        Angle of joint 2 -> tip in frame ``{2}`` [rad].
    """
    ex = links.l2 + links.l3 * ca.cos(links.theta3)
    ey = links.l3 * ca.sin(links.theta3)
    sym = is_symbolic(links)
    return finish(ca.sqrt(ex**2 + ey**2), sym), finish(ca.atan2(ey, ex), sym)


# ------------------------------------------------------ forward kinematics --
def dh_transform(theta, a):
    """Homogeneous link transform of a planar DH link (alpha = 0, d = 0).

    ``T = [[cos t, -sin t, 0, a], [sin t, cos t, 0, 0], [0, 0, 1, 0],
    [0, 0, 0, 1]]`` (Craig's modified convention, thesis Eq. 4.8-4.11: the
    translation ``a`` is the length of the *previous* link).

    Parameters
    ----------
    theta : float or casadi expression
        Joint angle [rad].
    a : float or casadi expression
        Length of the previous link [m].

    Returns
    -------
    numpy.ndarray or casadi expression
        The homogeneous transform, shape (4, 4).
    """
    c, s = ca.cos(theta), ca.sin(theta)
    z = 0 * c
    T = ca.vertcat(
        ca.horzcat(c, -s, z, a + z),
        ca.horzcat(s, c, z, z),
        ca.horzcat(z, z, 1 + z, z),
        ca.horzcat(z, z, z, 1 + z),
    )  # Eq. 4.8-4.11
    return finish(T, is_symbolic(theta, a))


def link_transforms(theta, links: CraneLinks = DEFAULT_LINKS) -> list:
    """The four link transforms ``T_1^0, T_2^1, T_3^2, T_4^3`` (Eq. 4.8-4.11).

    Parameters
    ----------
    theta : sequence of 2 or 3
        ``(theta1, theta2[, theta3])`` [rad]; ``theta3`` defaults to
        ``links.theta3``.
    links : CraneLinks
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    list
        The four homogeneous transforms, each of shape (4, 4).
    """
    t1, t2, t3, _ = joint_angles(theta, links)
    return [
        dh_transform(t1, 0.0 * links.l1),  # Eq. 4.8
        dh_transform(t2, links.l1),  # Eq. 4.9
        dh_transform(t3, links.l2),  # Eq. 4.10
        dh_transform(0.0 * t3, links.l3),  # Eq. 4.11
    ]


def forward_kinematics(theta, links: CraneLinks = DEFAULT_LINKS):
    """Tip frame in the base frame, ``T_4^0 = T_1^0 T_2^1 T_3^2 T_4^3``.

    Thesis Eq. 4.12-4.13 (with the ``l3`` term the extraction dropped): the
    translation column is
    ``x = l1 c1 + l2 c12 + l3 c123``, ``y = l1 s1 + l2 s12 + l3 s123``.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    numpy.ndarray or casadi expression
        ``T_4^0``, shape (4, 4).
    """
    Ts = [ca.DM(T) if not isinstance(T, ca.SX | ca.MX) else T
          for T in link_transforms(theta, links)]
    T = Ts[0]
    for Ti in Ts[1:]:
        T = ca.mtimes(T, Ti)  # Eq. 4.12
    return finish(T, is_symbolic(theta, links))


def frame_origins(theta, links: CraneLinks = DEFAULT_LINKS) -> list:
    """Base-frame positions of joint 1, joint 2, the extension joint and the tip.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    list
        Four ``(x, y)`` positions [m], base frame.
    """
    t1, t2, t3, _ = joint_angles(theta, links)
    p1 = ca.vertcat(0 * t1, 0 * t1)
    p2 = p1 + links.l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
    p3 = p2 + links.l2 * ca.vertcat(ca.cos(t1 + t2), ca.sin(t1 + t2))
    p4 = p3 + links.l3 * ca.vertcat(ca.cos(t1 + t2 + t3), ca.sin(t1 + t2 + t3))  # Eq. 4.13
    sym = is_symbolic(theta, links)
    return [finish(p, sym) for p in (p1, p2, p3, p4)]


def tip_position(theta, links: CraneLinks = DEFAULT_LINKS):
    """Tip (grapple point) position ``(x, y)`` in the base frame [m], Eq. 4.13.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    array or casadi expression
        ``(x, y)`` [m], shape (2,).
    """
    return frame_origins(theta, links)[3]


def tip_pose(theta, links: CraneLinks = DEFAULT_LINKS):
    """Tip pose ``(x, y, phi)`` with ``phi = theta1 + theta2 + theta3`` (Eq. 4.13, 4.27).

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    array or casadi expression
        ``(x [m], y [m], phi [rad])``, shape (3,).
    """
    t1, t2, t3, _ = joint_angles(theta, links)
    p = frame_origins(theta, links)[3]
    if not isinstance(p, ca.SX | ca.MX):
        p = ca.DM(p)
    return finish(ca.vertcat(p, t1 + t2 + t3), is_symbolic(theta, links))


# --------------------------------------------------------------- velocity --
def propagate_velocities(theta, theta_dot, links: CraneLinks = DEFAULT_LINKS) -> list:
    """Outward velocity propagation, link by link (thesis Eq. 4.14-4.26).

    ``omega_{i+1} = omega_i + theta_dot_{i+1}`` (Eq. 4.16, planar) and
    ``v_{i+1} = R_i^{i+1} (v_i + omega_i x P_{i+1})`` (Eq. 4.18), each in its
    own frame.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad].
    theta_dot : sequence of 2 or 3
        Joint rates [rad/s]; a missing ``theta3_dot`` is 0 (fixed extension).
    links : CraneLinks
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    list of 4 (omega_i, v_i)
        For frames 1..4: angular velocity about z [rad/s] and the linear
        velocity ``(vx, vy)`` of the frame origin [m/s], in frame ``i``.
    """
    t1, t2, t3, _ = joint_angles(theta, links)
    w = components(theta_dot, (2, 3), "theta_dot")
    w3 = w[2] if len(w) == 3 else 0.0 * w[0]

    def cross(omega, px):  # omega z x (px, 0)
        return ca.vertcat(0 * omega, omega * px)

    om1 = w[0]  # Eq. 4.19
    v1 = ca.vertcat(0 * om1, 0 * om1)  # Eq. 4.20
    om2 = om1 + w[1]  # Eq. 4.21
    v2 = ca.mtimes(rotation_matrix(t2).T, v1 + cross(om1, links.l1))  # Eq. 4.22
    om3 = om2 + w3  # Eq. 4.23
    v3 = ca.mtimes(rotation_matrix(t3).T, v2 + cross(om2, links.l2))  # Eq. 4.24
    om4 = om3  # Eq. 4.25
    v4 = v3 + cross(om3, links.l3)  # Eq. 4.26
    sym = is_symbolic(theta, theta_dot, links)
    return [(finish(o, sym), finish(v, sym))
            for o, v in ((om1, v1), (om2, v2), (om3, v3), (om4, v4))]


def tip_velocity(theta, theta_dot, links: CraneLinks = DEFAULT_LINKS, frame: str = "base"):
    """Tip velocity ``(vx, vy, omega)`` by velocity propagation.

    Eq. 4.26 gives it in the tip frame ``{4}``; ``frame="base"`` rotates it
    with ``R_4^0`` (Eq. 4.27).

    Parameters
    ----------
    theta, theta_dot : sequence of 2 or 3
        Joint angles [rad] and rates [rad/s].
    links : CraneLinks
        Link lengths [m] and extension angle [rad].
    frame : {"base", "tip"}
        Frame of the result: ``"base"`` (frame ``{0}``) or ``"tip"`` (frame ``{4}``).

    Returns
    -------
    numpy.ndarray or casadi expression
        ``(vx [m/s], vy [m/s], omega [rad/s])``, shape (3,).
    """
    if frame not in ("base", "tip"):
        raise ValueError(f"frame = {frame!r}: allowed are 'base' and 'tip'")
    om4, v4 = propagate_velocities(theta, theta_dot, links)[3]
    sym = is_symbolic(theta, theta_dot, links)
    if not sym:
        om4, v4 = ca.DM(om4), ca.DM(v4)
    if frame == "base":
        t1, t2, t3, _ = joint_angles(theta, links)
        v4 = ca.mtimes(rotation_matrix(t1 + t2 + t3), v4)  # Eq. 4.27
    return finish(ca.vertcat(v4, om4), sym)
