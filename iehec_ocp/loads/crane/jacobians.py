"""Jacobians and kinematic singularities of the LUT log crane (thesis
section 4.7), in the frames of :mod:`iehec_ocp.loads.crane.kinematics`.

:func:`jacobian_tip_frame` / :func:`jacobian_base_frame` are the thesis's 3x3
Jacobian (Eq. 4.34, ``theta3`` as a third joint).  For control of the real
crane (two driven joints, tip x/y velocity from a joystick, thesis section
5.5) the 2x2 position Jacobian :func:`position_jacobian` is the one to invert
(:func:`~iehec_ocp.loads.crane.inverse.joint_rates`).

Singularities (thesis section 4.7).  ``det J = l1 l2 sin(theta2)`` for the
3x3 Jacobian and ``l1 L_e sin(theta2 + delta)`` for the 2x2 position
Jacobian (``L_e``, ``delta``: length and angle of the vector from joint 2 to
the tip, :func:`~iehec_ocp.loads.crane.kinematics.effective_outer_link`).
Both vanish only when the crane is fully stretched (``theta2 + delta = 0``)
or fully folded (``= pi``): the *workspace-boundary* singularities.  The
planar crane has no interior singularity (its joint axes are always
parallel); if the pillar slewing were modelled, the tip on the slewing axis
would be one.  :func:`check_singularity` raises
:class:`SingularConfigurationError` near either boundary singularity, and
:func:`~iehec_ocp.loads.crane.inverse.joint_rates` calls it, so that a tip
velocity is never silently mapped to a huge joint rate.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import casadi as ca
import numpy as np

from iehec_ocp.loads.crane.kinematics import (
    DEFAULT_LINKS,
    CraneLinks,
    effective_outer_link,
    joint_angles,
    rotation_matrix,
)
from iehec_ocp.loads.crane.symbolic import finish, is_symbolic

__all__ = [
    "SingularConfigurationError",
    "SingularityReport",
    "jacobian_tip_frame",
    "jacobian_base_frame",
    "position_jacobian",
    "singularity_measure",
    "check_singularity",
]


class SingularConfigurationError(ValueError):
    """The crane is at (or too near) a kinematic singularity.

    Each parameter is kept as an attribute of the same name.

    Parameters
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
    tol : float
        Threshold on ``|normalized_det|`` the configuration failed.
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
    """Result of a passed :func:`check_singularity`.

    Attributes
    ----------
    det : float
        Determinant of the Jacobian that was checked.
    normalized_det : float
        ``det`` over its largest possible magnitude, in [-1, 1].
    condition : float
        2-norm condition number of the Jacobian.
    """

    det: float
    normalized_det: float
    condition: float


# -------------------------------------------------------------- Jacobians --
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
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    array or casadi expression
        ``J4``, shape (3, 3).
    """
    t1, t2, t3, _ = joint_angles(theta, links)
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
    :func:`~iehec_ocp.loads.crane.kinematics.tip_pose` with respect to the three angles.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    array or casadi expression
        ``J0``, shape (3, 3).
    """
    t1, t2, t3, _ = joint_angles(theta, links)
    J4 = jacobian_tip_frame(theta, links)
    if not isinstance(J4, ca.SX | ca.MX):
        J4 = ca.DM(J4)
    R = rotation_matrix(t1 + t2 + t3)
    z = 0 * t1
    R3 = ca.vertcat(ca.horzcat(R, ca.vertcat(z, z)), ca.horzcat(z, z, 1 + z))
    return finish(ca.mtimes(R3, J4), is_symbolic(theta, links))


def position_jacobian(theta, links: CraneLinks = DEFAULT_LINKS):
    """2x2 base-frame position Jacobian of the two driven joints.

    ``(vx, vy) = J (theta1_dot, theta2_dot)`` with the extension fixed: the
    first two rows and columns of :func:`jacobian_base_frame`::

        J = [[-l1 s1 - l2 s12 - l3 s123,  -l2 s12 - l3 s123],
             [ l1 c1 + l2 c12 + l3 c123,   l2 c12 + l3 c123]]

    ``det J = l1 L_e sin(theta2 + delta)`` (:func:`~iehec_ocp.loads.crane.kinematics.effective_outer_link`).

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad] (``theta3`` from ``links`` if omitted).
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    array or casadi expression
        ``J``, shape (2, 2) [m/rad].
    """
    J0 = jacobian_base_frame(theta, links)
    if not isinstance(J0, ca.SX | ca.MX):
        J0 = ca.DM(J0)
    return finish(J0[0:2, 0:2], is_symbolic(theta, links))


# ----------------------------------------------------------- singularities --
def singularity_measure(theta, links: CraneLinks = DEFAULT_LINKS):
    """Normalized Jacobian determinant in [-1, 1] (section 4.7).

    For ``(theta1, theta2)``: ``det(position_jacobian) / (l1 L_e) =
    sin(theta2 + delta)``; for ``(theta1, theta2, theta3)``:
    ``det(J0) / (l1 l2) = sin(theta2)``.  Zero at full stretch and fully
    folded; its magnitude is the distance from those singularities.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    float or casadi expression
        The normalised determinant, in [-1, 1].
    """
    t1, t2, t3, n = joint_angles(theta, links)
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
        configuration cannot be checked; see :func:`~iehec_ocp.loads.crane.inverse.joint_rates`).
    """
    if not 0.0 < tol < 1.0:
        raise ValueError(f"tol = {tol!r}: must be in (0, 1) (normalized determinant)")
    if is_symbolic(theta, links):
        raise ValueError("check_singularity needs numeric angles and links; got CasADi "
                         "symbols (use singularity_measure for an expression)")
    t1, t2, t3, n = joint_angles(theta, links)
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
