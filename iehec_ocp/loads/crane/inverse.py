"""Inverse kinematics of the LUT log crane: the joint angles of a tip
position (closed form, thesis section 4.5) and the joint rates of a tip
velocity (inverse Jacobian, Eq. 4.35, guarded against the singularities of
section 4.7), in the frames of :mod:`iehec_ocp.loads.crane.kinematics`.
"""

from __future__ import annotations

import math

import casadi as ca

from iehec_ocp.loads.crane.jacobians import (
    check_singularity,
    jacobian_base_frame,
    jacobian_tip_frame,
    position_jacobian,
)
from iehec_ocp.loads.crane.kinematics import (
    DEFAULT_LINKS,
    CraneLinks,
    effective_outer_link,
    joint_angles,
    rotation_matrix,
)
from iehec_ocp.loads.crane.symbolic import components, finish, is_symbolic

__all__ = [
    "joint_rates",
    "inverse_kinematics",
]


# ------------------------------------------------------------ joint rates --
def joint_rates(theta, tip_velocity, links: CraneLinks = DEFAULT_LINKS, tol: float = 1e-2,
                frame: str = "base", check: bool = True):
    """Joint rates from a tip velocity by the inverse Jacobian, Eq. 4.35.

    Parameters
    ----------
    theta : sequence of 2 or 3
        Joint angles [rad].
    tip_velocity : sequence of 2 or 3
        ``(vx, vy)`` [m/s]: solved with the 2x2 :func:`~iehec_ocp.loads.crane.jacobians.position_jacobian`
        for ``(theta1_dot, theta2_dot)`` (the crane, thesis section 5.5);
        ``(vx, vy, omega)``: with the 3x3 Jacobian for all three rates.
    links : CraneLinks
        Link lengths [m] and extension angle [rad].
    tol : float
        Singularity threshold of :func:`~iehec_ocp.loads.crane.jacobians.check_singularity`.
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
    t1, t2, t3, n = joint_angles(theta, links)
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
            R = rotation_matrix(t1 + t2 + t3)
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
    (:func:`~iehec_ocp.loads.crane.kinematics.effective_outer_link`):
    ``cos q = (r^2 - l1^2 - L_e^2) / (2 l1 L_e)``, ``q = theta2 + delta``,
    ``theta1 = atan2(y, x) - atan2(L_e sin q, l1 + L_e cos q)``.

    Parameters
    ----------
    x, y : float or casadi expression
        Tip position in the base frame [m].
    links : CraneLinks
        Link lengths [m] and extension angle [rad].
    elbow : {"up", "down"}
        ``"up"``: joint 2 above the line joint 1 -> tip, ``theta2 + delta <=
        0`` (the crane's working branch: the tilt boom hangs below the lift
        boom line); ``"down"``: the mirror solution.

    Returns
    -------
    theta1 : float or casadi expression
        Angle of joint 1 [rad], in (-pi, pi] for numeric input.
    theta2 : float or casadi expression
        Angle of joint 2 [rad], in (-pi, pi] for numeric input.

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
