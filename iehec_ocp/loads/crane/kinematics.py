"""Planar kinematics of the LUT log crane (thesis chapter 4).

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
thesis keeps ``theta3`` as the third joint of its 3x3 Jacobian (Eq. 4.34),
and so do :func:`jacobian_tip_frame` / :func:`jacobian_base_frame` when an
angle triple is given.  For control of the real crane (two driven joints,
tip x/y velocity from a joystick, thesis section 5.5) the 2x2 position
Jacobian :func:`position_jacobian` is the one to invert
(:func:`joint_rates`).

Angles are in rad, lengths in m, rates in rad/s and m/s.  Every function is
written with CasADi operations: called with floats / NumPy arrays it returns
floats / NumPy arrays, called with CasADi ``SX``/``MX`` it returns
expressions.

Singularities (thesis section 4.7).  ``det J = l1 l2 sin(theta2)`` for the
3x3 Jacobian and ``l1 L_e sin(theta2 + delta)`` for the 2x2 position
Jacobian (``L_e``, ``delta``: length and angle of the vector from joint 2 to
the tip, :func:`effective_outer_link`).  Both vanish only when the crane is
fully stretched (``theta2 + delta = 0``) or fully folded (``= pi``): the
*workspace-boundary* singularities.  The planar crane has no interior
singularity (its joint axes are always parallel); if the pillar slewing were
modelled, the tip on the slewing axis would be one.  :func:`check_singularity`
raises :class:`SingularConfigurationError` near either boundary singularity,
and :func:`joint_rates` calls it, so that a tip velocity is never silently
mapped to a huge joint rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from iehec_ocp.loads.crane.symbolic import components, finish, is_symbolic

__all__ = [
    "CraneLinks",
    "DEFAULT_LINKS",
    "SingularConfigurationError",
    "SingularityReport",
    "dh_transform",
    "link_transforms",
    "forward_kinematics",
    "frame_origins",
    "tip_position",
    "tip_pose",
    "propagate_velocities",
    "tip_velocity",
    "jacobian_tip_frame",
    "jacobian_base_frame",
    "position_jacobian",
    "effective_outer_link",
    "singularity_measure",
    "check_singularity",
    "joint_rates",
    "inverse_kinematics",
]


# ---------------------------------------------------------------- helpers --
def _angles(theta, links: CraneLinks) -> tuple[Any, Any, Any, int]:
    """``(theta1, theta2, theta3, n)``: theta3 from ``theta`` when it has 3 entries."""
    t = components(theta, (2, 3), "theta")
    if len(t) == 3:
        return t[0], t[1], t[2], 3
    return t[0], t[1], links.theta3, 2


def _rot(angle):
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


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


class SingularConfigurationError(ValueError):
    """The crane is at (or too near) a kinematic singularity.

    Attributes
    ----------
    theta_deg : tuple of float
        Joint angles [deg].
    det : float
        Determinant of the Jacobian that was to be inverted.
    normalized_det : float
        ``det`` divided by its largest possible magnitude (``l1 l2`` or
        ``l1 L_e``), in [-1, 1].
    condition : float
        2-norm condition number of that Jacobian.
    kind : str
        ``"full stretch"`` or ``"fully folded"`` (boundary singularities).
    """

    def __init__(self, theta_deg, det, normalized_det, condition, kind, tol):
        self.theta_deg = tuple(float(t) for t in theta_deg)
        self.det = float(det)
        self.normalized_det = float(normalized_det)
        self.condition = float(condition)
        self.kind = kind
        self.tol = float(tol)
        angles = ", ".join(f"theta{i + 1} = {t:.4g} deg" for i, t in enumerate(self.theta_deg))
        super().__init__(
            f"singular crane configuration ({kind}, workspace-boundary singularity, "
            f"thesis section 4.7): {angles}; det J = {self.det:.4g}, normalized det = "
            f"{self.normalized_det:.3g} (|.| < tol = {self.tol:g}), condition number = "
            f"{self.condition:.4g}; joint rates from a tip velocity are undefined here"
        )


class SingularityReport(NamedTuple):
    """Result of a passed :func:`check_singularity`."""

    det: float
    normalized_det: float
    condition: float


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
    ndarray (4, 4) or casadi expression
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
    """
    t1, t2, t3, _ = _angles(theta, links)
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

    Returns
    -------
    ndarray (4, 4) or casadi expression
    """
    Ts = [ca.DM(T) if not isinstance(T, ca.SX | ca.MX) else T
          for T in link_transforms(theta, links)]
    T = Ts[0]
    for Ti in Ts[1:]:
        T = ca.mtimes(T, Ti)  # Eq. 4.12
    return finish(T, is_symbolic(theta, links))


def frame_origins(theta, links: CraneLinks = DEFAULT_LINKS) -> list:
    """Base-frame positions of joint 1, joint 2, the extension joint and the tip.

    Returns
    -------
    list of 4 (x, y) pairs [m]
    """
    t1, t2, t3, _ = _angles(theta, links)
    p1 = ca.vertcat(0 * t1, 0 * t1)
    p2 = p1 + links.l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
    p3 = p2 + links.l2 * ca.vertcat(ca.cos(t1 + t2), ca.sin(t1 + t2))
    p4 = p3 + links.l3 * ca.vertcat(ca.cos(t1 + t2 + t3), ca.sin(t1 + t2 + t3))  # Eq. 4.13
    sym = is_symbolic(theta, links)
    return [finish(p, sym) for p in (p1, p2, p3, p4)]


def tip_position(theta, links: CraneLinks = DEFAULT_LINKS):
    """Tip (grapple point) position ``(x, y)`` in the base frame [m], Eq. 4.13."""
    return frame_origins(theta, links)[3]


def tip_pose(theta, links: CraneLinks = DEFAULT_LINKS):
    """Tip pose ``(x, y, phi)`` with ``phi = theta1 + theta2 + theta3`` (Eq. 4.13, 4.27)."""
    t1, t2, t3, _ = _angles(theta, links)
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

    Returns
    -------
    list of 4 (omega_i, v_i)
        For frames 1..4: angular velocity about z [rad/s] and the linear
        velocity ``(vx, vy)`` of the frame origin [m/s], in frame ``i``.
    """
    t1, t2, t3, _ = _angles(theta, links)
    w = components(theta_dot, (2, 3), "theta_dot")
    w3 = w[2] if len(w) == 3 else 0.0 * w[0]

    def cross(omega, px):  # omega z x (px, 0)
        return ca.vertcat(0 * omega, omega * px)

    om1 = w[0]  # Eq. 4.19
    v1 = ca.vertcat(0 * om1, 0 * om1)  # Eq. 4.20
    om2 = om1 + w[1]  # Eq. 4.21
    v2 = ca.mtimes(_rot(t2).T, v1 + cross(om1, links.l1))  # Eq. 4.22
    om3 = om2 + w3  # Eq. 4.23
    v3 = ca.mtimes(_rot(t3).T, v2 + cross(om2, links.l2))  # Eq. 4.24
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
    frame : {"base", "tip"}

    Returns
    -------
    ndarray (3,) or casadi expression
    """
    if frame not in ("base", "tip"):
        raise ValueError(f"frame = {frame!r}: allowed are 'base' and 'tip'")
    om4, v4 = propagate_velocities(theta, theta_dot, links)[3]
    sym = is_symbolic(theta, theta_dot, links)
    if not sym:
        om4, v4 = ca.DM(om4), ca.DM(v4)
    if frame == "base":
        t1, t2, t3, _ = _angles(theta, links)
        v4 = ca.mtimes(_rot(t1 + t2 + t3), v4)  # Eq. 4.27
    return finish(ca.vertcat(v4, om4), sym)


def jacobian_tip_frame(theta, links: CraneLinks = DEFAULT_LINKS):
    """3x3 Jacobian of the tip in the tip frame ``{4}``, thesis Eq. 4.34.

    ``(v4x, v4y, omega) = J4 (theta1_dot, theta2_dot, theta3_dot)`` with::

        J4 = [[l1 s23 + l2 s3,        l2 s3,        0 ],
              [l1 c23 + l2 c3 + l3,   l2 c3 + l3,   l3],
              [1,                     1,            1 ]]

    read off Eq. 4.26.  Two corrections to the extracted thesis text: its
    first entry ``2 l1 c2 s3`` is ``l1 (s2 c3 + c2 s3) = l1 s23``, and its
    third row of zeros (which would make J singular everywhere) is the
    angular-velocity row ``[1, 1, 1]`` of Craig's planar 3R example.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks
    """
    t1, t2, t3, _ = _angles(theta, links)
    l1, l2, l3 = links.l1, links.l2, links.l3
    s3, c3 = ca.sin(t3), ca.cos(t3)
    s23, c23 = ca.sin(t2 + t3), ca.cos(t2 + t3)
    one = 1 + 0 * t1
    J = ca.vertcat(
        ca.horzcat(l1 * s23 + l2 * s3, l2 * s3, 0 * t1),
        ca.horzcat(l1 * c23 + l2 * c3 + l3, l2 * c3 + l3, l3 + 0 * t1),
        ca.horzcat(one, one, one),
    )  # Eq. 4.34 (corrected, see docstring)
    return finish(J, is_symbolic(theta, links))


def jacobian_base_frame(theta, links: CraneLinks = DEFAULT_LINKS):
    """3x3 Jacobian in the base frame, ``J0 = diag(R_4^0, 1) J4`` (Eq. 4.27, 4.32).

    Maps ``(theta1_dot, theta2_dot, theta3_dot)`` to the base-frame tip
    velocity ``(vx, vy, omega)``; equals the derivative of
    :func:`tip_pose` with respect to the three angles.
    """
    t1, t2, t3, _ = _angles(theta, links)
    J4 = jacobian_tip_frame(theta, links)
    if not isinstance(J4, ca.SX | ca.MX):
        J4 = ca.DM(J4)
    R = _rot(t1 + t2 + t3)
    z = 0 * t1
    R3 = ca.vertcat(ca.horzcat(R, ca.vertcat(z, z)), ca.horzcat(z, z, 1 + z))
    return finish(ca.mtimes(R3, J4), is_symbolic(theta, links))


def position_jacobian(theta, links: CraneLinks = DEFAULT_LINKS):
    """2x2 base-frame position Jacobian of the two driven joints.

    ``(vx, vy) = J (theta1_dot, theta2_dot)`` with the extension fixed: the
    first two rows and columns of :func:`jacobian_base_frame`::

        J = [[-l1 s1 - l2 s12 - l3 s123,  -l2 s12 - l3 s123],
             [ l1 c1 + l2 c12 + l3 c123,   l2 c12 + l3 c123]]

    ``det J = l1 L_e sin(theta2 + delta)`` (:func:`effective_outer_link`).
    """
    J0 = jacobian_base_frame(theta, links)
    if not isinstance(J0, ca.SX | ca.MX):
        J0 = ca.DM(J0)
    return finish(J0[0:2, 0:2], is_symbolic(theta, links))


def effective_outer_link(links: CraneLinks = DEFAULT_LINKS):
    """Length ``L_e`` [m] and angle ``delta`` [rad] of joint 2 -> tip in frame ``{2}``.

    ``L_e exp(i delta) = l2 + l3 exp(i theta3)``; with ``theta3 = 0``:
    ``L_e = l2 + l3``, ``delta = 0``.
    """
    ex = links.l2 + links.l3 * ca.cos(links.theta3)
    ey = links.l3 * ca.sin(links.theta3)
    sym = is_symbolic(links)
    return finish(ca.sqrt(ex**2 + ey**2), sym), finish(ca.atan2(ey, ex), sym)


# ----------------------------------------------------------- singularities --
def singularity_measure(theta, links: CraneLinks = DEFAULT_LINKS):
    """Normalized Jacobian determinant in [-1, 1] (section 4.7).

    For ``(theta1, theta2)``: ``det(position_jacobian) / (l1 L_e) =
    sin(theta2 + delta)``; for ``(theta1, theta2, theta3)``:
    ``det(J0) / (l1 l2) = sin(theta2)``.  Zero at full stretch and fully
    folded; its magnitude is the distance from those singularities.
    """
    t1, t2, t3, n = _angles(theta, links)
    if n == 3:
        m = ca.sin(t2)
    else:
        _, delta = effective_outer_link(links)
        m = ca.sin(t2 + delta)
    return finish(m, is_symbolic(theta, links))


def check_singularity(theta, tol: float = 1e-2,
                      links: CraneLinks = DEFAULT_LINKS) -> SingularityReport:
    """Raise :class:`SingularConfigurationError` near a kinematic singularity.

    Parameters
    ----------
    theta : sequence of 2 or 3 floats
        ``(theta1, theta2)`` checks the 2x2 position Jacobian of the driven
        joints; ``(theta1, theta2, theta3)`` the 3x3 Jacobian Eq. 4.34.
    tol : float
        Threshold on ``|singularity_measure|`` (in (0, 1); default 0.01, i.e.
        within 0.57 deg of full stretch / fully folded).
    links : CraneLinks
        Numeric links.

    Returns
    -------
    SingularityReport
        ``det``, normalized det and condition number when the configuration
        is regular.

    Raises
    ------
    SingularConfigurationError
        With the angles [deg], det and condition number.
    ValueError
        If ``tol`` is not in (0, 1) or an argument is symbolic (a symbolic
        configuration cannot be checked; see :func:`joint_rates`).
    """
    if not 0.0 < tol < 1.0:
        raise ValueError(f"tol = {tol!r}: must be in (0, 1) (normalized determinant)")
    if is_symbolic(theta, links):
        raise ValueError("check_singularity needs numeric angles and links; got CasADi "
                         "symbols (use singularity_measure for an expression)")
    t1, t2, t3, n = _angles(theta, links)
    J = np.asarray(jacobian_base_frame(theta, links) if n == 3 else position_jacobian(theta, links))
    det = float(np.linalg.det(J))
    meas = float(singularity_measure(theta, links))
    sv = np.linalg.svd(J, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if abs(meas) < tol:
        delta = 0.0 if n == 3 else float(effective_outer_link(links)[1])
        kind = "full stretch" if math.cos(float(t2) + delta) > 0 else "fully folded"
        angles = [math.degrees(float(a)) for a in ((t1, t2, t3) if n == 3 else (t1, t2))]
        raise SingularConfigurationError(angles, det, meas, cond, kind, tol)
    return SingularityReport(det, meas, cond)


def joint_rates(theta, tip_velocity, links: CraneLinks = DEFAULT_LINKS, tol: float = 1e-2,
                frame: str = "base", check: bool = True):
    """Joint rates from a tip velocity by the inverse Jacobian, Eq. 4.35.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad].
    tip_velocity : sequence of 2 or 3
        ``(vx, vy)`` [m/s]: solved with the 2x2 :func:`position_jacobian`
        for ``(theta1_dot, theta2_dot)`` (the crane, thesis section 5.5);
        ``(vx, vy, omega)``: with the 3x3 Jacobian for all three rates.
    links : CraneLinks
    tol : float
        Singularity threshold of :func:`check_singularity`.
    frame : {"base", "tip"}
        Frame of ``tip_velocity`` (``"tip"``: frame ``{4}``, Eq. 4.34).
    check : bool
        Check the singularity first (numeric input).  Symbolic input cannot
        be checked; it requires ``check=False`` and returns ``J^-1 v``
        unguarded, which is then the caller's responsibility.

    Returns
    -------
    ndarray or casadi expression
        Joint rates [rad/s].

    Raises
    ------
    SingularConfigurationError
        Near full stretch or fully folded (never a silently huge rate).
    """
    if frame not in ("base", "tip"):
        raise ValueError(f"frame = {frame!r}: allowed are 'base' and 'tip'")
    v = components(tip_velocity, (2, 3), "tip_velocity")
    t1, t2, t3, n = _angles(theta, links)
    sym = is_symbolic(theta, tip_velocity, links)
    if sym and check:
        raise ValueError("joint_rates: symbolic input cannot be checked for singularities; "
                         "pass check=False to get the unguarded expression J^-1 v")
    if len(v) == 3:
        ang = (t1, t2, t3)
        J = jacobian_tip_frame(ang, links) if frame == "tip" else jacobian_base_frame(ang, links)
        if check:
            check_singularity(ang, tol, links)
    else:
        ang = (t1, t2)
        J = position_jacobian(theta, links)
        if frame == "tip":  # rotate the tip-frame velocity into the base frame (Eq. 4.27)
            R = _rot(t1 + t2 + t3)
            vv = ca.mtimes(R, ca.vertcat(*v))
            v = [vv[0], vv[1]]
        if check:
            check_singularity(ang, tol, links)
    if not sym:
        J = ca.DM(J)
    rates = ca.solve(J, ca.vertcat(*v))  # Eq. 4.35
    return finish(rates, sym)


# ------------------------------------------------------- inverse kinematics --
def inverse_kinematics(x, y, links: CraneLinks = DEFAULT_LINKS, elbow: str = "up"):
    """Closed-form joint angles of the driven joints for a tip position.

    Planar two-link solution with the outer link joint 2 -> tip
    (:func:`effective_outer_link`): ``cos q = (r^2 - l1^2 - L_e^2) /
    (2 l1 L_e)``, ``q = theta2 + delta``,
    ``theta1 = atan2(y, x) - atan2(L_e sin q, l1 + L_e cos q)``.

    Parameters
    ----------
    x, y : float or casadi expression
        Tip position in the base frame [m].
    links : CraneLinks
    elbow : {"up", "down"}
        ``"up"``: joint 2 above the line joint 1 -> tip, ``theta2 + delta <=
        0`` (the crane's working branch: the tilt boom hangs below the lift
        boom line); ``"down"``: the mirror solution.

    Returns
    -------
    (theta1, theta2) : floats [rad] in (-pi, pi], or casadi expressions

    Raises
    ------
    ValueError
        If a numeric target is outside the reachable annulus
        ``|l1 - L_e| <= r <= l1 + L_e``.
    """
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow = {elbow!r}: allowed are 'up' and 'down'")
    sym = is_symbolic(x, y, links)
    le, delta = effective_outer_link(links)
    l1 = links.l1
    r2 = x**2 + y**2
    c = (r2 - l1**2 - le**2) / (2 * l1 * le)
    if not sym:
        c = float(c)
        if not -1.0 - 1e-12 <= c <= 1.0 + 1e-12:
            r = math.sqrt(float(r2))
            raise ValueError(f"tip ({float(x):.4g}, {float(y):.4g}) m is out of reach: distance "
                             f"{r:.4g} m from joint 1, reachable are {abs(l1 - le):.4g} .. "
                             f"{l1 + le:.4g} m")
        c = min(1.0, max(-1.0, c))
    sgn = -1.0 if elbow == "up" else 1.0
    s = sgn * ca.sqrt(ca.fmax(1 - c**2, 0.0))
    q = ca.atan2(s, c)
    t1 = ca.atan2(y, x) - ca.atan2(le * s, l1 + le * c)
    t1 = ca.atan2(ca.sin(t1), ca.cos(t1))  # wrap to (-pi, pi]
    t2 = q - delta
    t2 = ca.atan2(ca.sin(t2), ca.cos(t2))
    return finish(t1, sym), finish(t2, sym)

