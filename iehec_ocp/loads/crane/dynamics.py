"""Planar rigid-body dynamics of the log crane by Lagrange's equations.

Generalized coordinates ``q = (theta1, theta2)`` (lift and tilt joints,
frames of :mod:`iehec_ocp.loads.crane.kinematics`).  Three rigid bodies move:
the lift boom (link 1), the tilt boom with the lumped tilt linkage (link 2)
and the extension boom (link 3, fixed to link 2 at the angle ``theta3``), plus
a payload point mass at the tip.  Each body has a mass, a centre of mass
fixed in its own frame and an inertia about that centre (about z).

The kinetic energy ``T = sum (1/2 m_i |v_ci|^2 + 1/2 J_i omega_i^2)`` uses
the COM velocities ``v_ci = (d p_ci / d q) qd`` and the potential energy is
``V = g sum m_i y_ci``, both written symbolically; the Lagrangian
``L = T - V`` is differentiated with CasADi
(``d/dt dL/dqd - dL/dq = tau``), which gives

``M(q) qdd + C(q, qd) qd + G(q) = tau``

with ``M = d^2 L / dqd^2``, ``C(q, qd) qd = (d^2 L / dqd dq) qd - dT/dq``,
``G = dV/dq``; the Coriolis matrix ``C`` itself is built from the
Christoffel symbols of ``M`` (so that ``dM/dt - 2 C`` is skew-symmetric).
Nothing of it is written by hand.

Cylinder forces ``F_i`` [N, positive pushes the rod out] act on the joints
through the lever arms (principle of virtual work):
``tau = J_L(q)^T F`` with ``J_L = d(L_lift, L_tilt)/dq``.  Both lift pins are
on the pillar and the lift boom and both tilt pins on the lift boom and the
tilt boom, so ``J_L = diag(dL_lift/dtheta1, dL_tilt/dtheta2)``: the lift
cylinder drives joint 1 only and the tilt cylinder joint 2 only.

Default bodies (spec section 4; (P) PATU multibody model, (A) assumed):
lift boom 143.7 kg (P), COM (1.40, 0) m (A), J = 108.5 kg m^2 (A: slender
beam of the 3.01 m boom length (P), m l^2 / 12); tilt boom 157.9 kg + tilt
linkage 19.4 kg lumped = 177.3 kg (P), COM (1.149, 0) m, J = 116.3 kg m^2
(A: 2.58 m slender beam with the linkage as a point mass at joint 2);
extension boom 58.6 kg (P), COM (0.20, 0) m in its frame, J = 1.58 kg m^2
(A: 0.569 m slender beam (P)).  The moving total is 379.6 kg; with the
pillar (93.3 kg, does not move) 472.9 kg of the thesis's 495 kg, the rest
being mainly the cylinders, which are not modelled as bodies.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca

from iehec_ocp.loads.crane.geometry import LIFT_MOUNT, TILT_MOUNT, CylinderMount, lever_arm
from iehec_ocp.loads.crane.kinematics import DEFAULT_LINKS, CraneLinks
from iehec_ocp.loads.crane.symbolic import components, finish, is_symbolic
from iehec_ocp.model.load import GRAVITY

__all__ = [
    "CraneBodies",
    "DEFAULT_BODIES",
    "EquationsOfMotion",
    "equations_of_motion",
    "mass_matrix",
    "coriolis_matrix",
    "coriolis_vector",
    "gravity_vector",
    "kinetic_energy",
    "potential_energy",
    "body_positions",
    "cylinder_torques",
    "forward_dynamics",
    "static_cylinder_forces",
]


@dataclass(frozen=True)
class CraneBodies:
    """Inertial data of the moving bodies; fields may be floats or CasADi symbols.

    Parameters
    ----------
    m1, m2, m3 : float
        Masses of the lift boom, the tilt boom (with the lumped linkage) and
        the extension boom [kg].
    c1, c2, c3 : (float, float)
        Centres of mass in the frames ``{1}``, ``{2}``, ``{3}`` [m].
    J1, J2, J3 : float
        Moments of inertia about the centres of mass (z axis) [kg m^2].
    payload : float
        Point mass at the tip [kg].
    damping : (float, float)
        Viscous joint damping [N m s/rad] (optional, default 0).
    gravity : float
        Gravitational acceleration [m/s^2], acting along ``-y0``.
    """

    m1: Any = 143.7
    m2: Any = 177.3
    m3: Any = 58.6
    c1: tuple[Any, Any] = (1.40, 0.0)
    c2: tuple[Any, Any] = (1.149, 0.0)
    c3: tuple[Any, Any] = (0.20, 0.0)
    J1: Any = 108.5
    J2: Any = 116.3
    J3: Any = 1.58
    payload: Any = 0.0
    damping: tuple[Any, Any] = (0.0, 0.0)
    gravity: Any = GRAVITY

    def __post_init__(self):
        for key in ("m1", "m2", "m3", "J1", "J2", "J3", "gravity"):
            v = getattr(self, key)
            if not is_symbolic(v) and not float(v) > 0.0:
                raise ValueError(f"CraneBodies.{key} = {v!r}: must be > 0")
        for key in ("payload",):
            v = getattr(self, key)
            if not is_symbolic(v) and float(v) < 0.0:
                raise ValueError(f"CraneBodies.{key} = {v!r}: must be >= 0 kg")
        for d in self.damping:
            if not is_symbolic(d) and float(d) < 0.0:
                raise ValueError(f"CraneBodies.damping = {self.damping!r}: must be >= 0")


#: Default bodies of the spec (see the module docstring).
DEFAULT_BODIES = CraneBodies()


class EquationsOfMotion(NamedTuple):
    """Terms of ``M qdd + C qd + G = tau`` and the energies at one state.

    Attributes
    ----------
    M : array or casadi expression
        Mass matrix, shape (2, 2) [kg m^2].
    C : array or casadi expression
        Coriolis matrix, shape (2, 2) [kg m^2/s].
    Cqd : array or casadi expression
        Coriolis and centrifugal torques ``C qd``, shape (2,) [N m].
    G : array or casadi expression
        Gravity torques ``dV/dq``, shape (2,) [N m].
    T : float or casadi expression
        Kinetic energy [J].
    V : float or casadi expression
        Potential energy [J], zero at the height of joint 1.
    tip : array or casadi expression
        Tip position, shape (2,) [m].
    J_tip : array or casadi expression
        Tip position Jacobian ``d tip / dq``, shape (2, 2) [m].
    """

    M: Any  # mass matrix (2, 2) [kg m^2]
    C: Any  # Coriolis matrix (2, 2) [kg m^2 / s]
    Cqd: Any  # Coriolis / centrifugal torques C qd (2,) [N m]
    G: Any  # gravity torques dV/dq (2,) [N m]
    T: Any  # kinetic energy [J]
    V: Any  # potential energy [J], zero at the height of joint 1
    tip: Any  # tip position (2,) [m]
    J_tip: Any  # tip position Jacobian d tip / dq (2, 2) [m]


_NPARAM = 18


def _pack(links: CraneLinks, bodies: CraneBodies):
    b = bodies
    vals = [links.l1, links.l2, links.l3, links.theta3, b.m1, b.m2, b.m3,
            b.c1[0], b.c1[1], b.c2[0], b.c2[1], b.c3[0], b.c3[1], b.J1, b.J2, b.J3,
            b.payload, b.gravity]
    return ca.vertcat(*vals)


def _rot(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def _positions(q, P):
    """COM positions, absolute body angles and tip in the base frame."""
    l1, l2, l3, t3 = P[0], P[1], P[2], P[3]
    c1, c2, c3 = ca.vertcat(P[7], P[8]), ca.vertcat(P[9], P[10]), ca.vertcat(P[11], P[12])
    a1, a2 = q[0], q[0] + q[1]
    a3 = a2 + t3
    j2 = l1 * ca.vertcat(ca.cos(a1), ca.sin(a1))  # joint 2, Eq. 4.13
    j3 = j2 + l2 * ca.vertcat(ca.cos(a2), ca.sin(a2))
    tip = j3 + l3 * ca.vertcat(ca.cos(a3), ca.sin(a3))
    coms = [ca.mtimes(_rot(a1), c1), j2 + ca.mtimes(_rot(a2), c2), j3 + ca.mtimes(_rot(a3), c3)]
    return coms, [a1, a2, a3], tip


@functools.lru_cache(maxsize=1)
def _eom_function() -> ca.Function:
    """CasADi function (q, qd, P) -> M, C, Cqd, G, T, V, tip, J_tip, by Lagrange."""
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    P = ca.SX.sym("P", _NPARAM)
    masses = [P[4], P[5], P[6]]
    inertias = [P[13], P[14], P[15]]
    m_pay, g = P[16], P[17]
    coms, angles, tip = _positions(q, P)
    T = 0
    V = 0
    for m, J, pc, a in zip(masses, inertias, coms, angles, strict=True):
        vc = ca.mtimes(ca.jacobian(pc, q), qd)  # COM velocity
        om = ca.mtimes(ca.jacobian(a, q), qd)  # body angular velocity
        T = T + 0.5 * m * ca.dot(vc, vc) + 0.5 * J * om**2  # kinetic energy
        V = V + m * g * pc[1]  # potential energy
    v_tip = ca.mtimes(ca.jacobian(tip, q), qd)
    T = T + 0.5 * m_pay * ca.dot(v_tip, v_tip)  # payload point mass
    V = V + m_pay * g * tip[1]
    lag = T - V  # Lagrangian
    dl_dqd = ca.gradient(lag, qd)
    M = ca.jacobian(dl_dqd, qd)  # d^2 L / dqd^2
    G = ca.gradient(V, q)  # dV/dq
    cqd = ca.mtimes(ca.jacobian(dl_dqd, q), qd) - ca.gradient(T, q)  # d/dt dL/dqd - dL/dq - M qdd - G
    # Coriolis matrix from the Christoffel symbols of M
    dM = [ca.jacobian(M[:, j], q) for j in range(2)]  # dM[j][k, i] = dM_kj / dq_i
    C = ca.SX.zeros(2, 2)
    for k in range(2):
        for j in range(2):
            cij = 0
            for i in range(2):
                cij = cij + 0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * qd[i]
            C[k, j] = cij
    return ca.Function("crane_lagrange", [q, qd, P],
                       [M, C, cqd, G, T, V, tip, ca.jacobian(tip, q)],
                       ["q", "qd", "P"], ["M", "C", "Cqd", "G", "T", "V", "tip", "J_tip"])


def equations_of_motion(q, qd, links: CraneLinks = DEFAULT_LINKS,
                        bodies: CraneBodies = DEFAULT_BODIES) -> EquationsOfMotion:
    """All terms of ``M(q) qdd + C(q, qd) qd + G(q) = tau`` at ``(q, qd)``.

    Parameters
    ----------
    q : sequence of 2
        ``(theta1, theta2)`` [rad].
    qd : sequence of 2
        ``(omega1, omega2)`` [rad/s].
    links : CraneLinks
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies
        Masses, centres of mass, inertias and joint damping of the booms and the payload.

    Returns
    -------
    EquationsOfMotion
        NumPy arrays for numeric input, CasADi expressions otherwise.
    """
    qv = ca.vertcat(*components(q, (2,), "q"))
    qdv = ca.vertcat(*components(qd, (2,), "qd"))
    out = _eom_function()(qv, qdv, _pack(links, bodies))
    sym = is_symbolic(q, qd, links) or is_symbolic(*_pack_list(bodies))
    return EquationsOfMotion(*[finish(o, sym) for o in out])


def _pack_list(bodies: CraneBodies) -> list:
    return [bodies.m1, bodies.m2, bodies.m3, *bodies.c1, *bodies.c2, *bodies.c3, bodies.J1,
            bodies.J2, bodies.J3, bodies.payload, bodies.gravity, *bodies.damping]


def mass_matrix(q, links: CraneLinks = DEFAULT_LINKS, bodies: CraneBodies = DEFAULT_BODIES):
    """Mass matrix ``M(q) = d^2 L / dqd^2`` (2x2, symmetric positive definite).

    Parameters
    ----------
    q : sequence of 2
        Joint angles ``(theta1, theta2)`` [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses, centres of mass and inertias of the booms and the payload.

    Returns
    -------
    array or casadi expression
        ``M(q)``, shape (2, 2) [kg m^2].
    """
    return equations_of_motion(q, (0.0, 0.0), links, bodies).M


def coriolis_matrix(q, qd, links: CraneLinks = DEFAULT_LINKS,
                    bodies: CraneBodies = DEFAULT_BODIES):
    """Coriolis matrix ``C(q, qd)`` from the Christoffel symbols of ``M``.

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    qd : sequence of 2
        Joint rates [rad/s].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses, centres of mass and inertias of the booms and the payload.

    Returns
    -------
    array or casadi expression
        ``C(q, qd)``, shape (2, 2) [kg m^2/s].
    """
    return equations_of_motion(q, qd, links, bodies).C


def coriolis_vector(q, qd, links: CraneLinks = DEFAULT_LINKS,
                    bodies: CraneBodies = DEFAULT_BODIES):
    """Coriolis and centrifugal torques ``C(q, qd) qd`` [N m] (from the Lagrangian).

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    qd : sequence of 2
        Joint rates [rad/s].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses, centres of mass and inertias of the booms and the payload.

    Returns
    -------
    array or casadi expression
        ``C(q, qd) qd``, shape (2,) [N m].
    """
    return equations_of_motion(q, qd, links, bodies).Cqd


def gravity_vector(q, links: CraneLinks = DEFAULT_LINKS, bodies: CraneBodies = DEFAULT_BODIES):
    """Gravity torques ``G(q) = dV/dq`` [N m]; the joint torques that hold the pose.

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses and centres of mass of the booms and the payload.

    Returns
    -------
    array or casadi expression
        ``G(q)``, shape (2,) [N m].
    """
    return equations_of_motion(q, (0.0, 0.0), links, bodies).G


def kinetic_energy(q, qd, links: CraneLinks = DEFAULT_LINKS,
                   bodies: CraneBodies = DEFAULT_BODIES):
    """Kinetic energy ``T`` [J].

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    qd : sequence of 2
        Joint rates [rad/s].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses, centres of mass and inertias of the booms and the payload.

    Returns
    -------
    float or casadi expression
        ``T`` [J].
    """
    return equations_of_motion(q, qd, links, bodies).T


def potential_energy(q, links: CraneLinks = DEFAULT_LINKS, bodies: CraneBodies = DEFAULT_BODIES):
    """Gravitational potential energy ``V`` [J], zero at the height of joint 1.

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses and centres of mass of the booms and the payload.

    Returns
    -------
    float or casadi expression
        ``V`` [J].
    """
    return equations_of_motion(q, (0.0, 0.0), links, bodies).V


def body_positions(q, links: CraneLinks = DEFAULT_LINKS) -> dict[str, Any]:
    """Base-frame positions of the joints and the tip (for plots and checks).

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].

    Returns
    -------
    dict
        ``joint1``, ``joint2``, ``joint3`` (extension), ``tip``: (x, y) [m].
    """
    t1, t2 = components(q, (2,), "q")
    a2 = t1 + t2
    a3 = a2 + links.theta3
    j1 = ca.vertcat(0 * t1, 0 * t1)
    j2 = links.l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
    j3 = j2 + links.l2 * ca.vertcat(ca.cos(a2), ca.sin(a2))
    tip = j3 + links.l3 * ca.vertcat(ca.cos(a3), ca.sin(a3))
    sym = is_symbolic(q, links)
    return {k: finish(v, sym) for k, v in
            (("joint1", j1), ("joint2", j2), ("joint3", j3), ("tip", tip))}


def cylinder_torques(q, forces, lift: CylinderMount = LIFT_MOUNT,
                     tilt: CylinderMount = TILT_MOUNT):
    """Joint torques of the cylinder forces, ``tau = J_L^T F`` (virtual work).

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    forces : sequence of 2
        ``(F_lift, F_tilt)`` [N], positive pushes the rod out.
    lift, tilt : CylinderMount
        The lift cylinder spans joint 1, the tilt cylinder joint 2, so
        ``J_L = diag(dL_lift/dtheta1, dL_tilt/dtheta2)``.

    Returns
    -------
    array or casadi expression
        Joint torques ``(tau1, tau2)`` [N m].
    """
    t1, t2 = components(q, (2,), "q")
    f1, f2 = components(forces, (2,), "forces")
    tau = ca.vertcat(lever_arm(t1, lift) * f1, lever_arm(t2, tilt) * f2)  # tau = J_L^T F
    return finish(tau, is_symbolic(q, forces) or lift.symbolic or tilt.symbolic)


def forward_dynamics(q, qd, tau, links: CraneLinks = DEFAULT_LINKS,
                     bodies: CraneBodies = DEFAULT_BODIES):
    """Joint accelerations ``qdd = M^-1 (tau - C qd - G - D qd)`` [rad/s^2].

    Parameters
    ----------
    q, qd : sequence of 2
        Joint angles [rad] and rates [rad/s].
    tau : sequence of 2
        Applied joint torques [N m] (cylinders, tip forces).
    links : CraneLinks
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies
        ``bodies.damping`` adds ``-d_i omega_i``.

    Returns
    -------
    array or casadi expression
        Joint accelerations ``qdd``, shape (2,) [rad/s^2].
    """
    eom = equations_of_motion(q, qd, links, bodies)
    tv = ca.vertcat(*components(tau, (2,), "tau"))
    w = components(qd, (2,), "qd")
    damp = ca.vertcat(bodies.damping[0] * w[0], bodies.damping[1] * w[1])
    M = eom.M if isinstance(eom.M, ca.SX | ca.MX) else ca.DM(eom.M)
    rhs = tv - eom.Cqd - eom.G - damp
    qdd = ca.solve(M, rhs)  # Lagrange's equations solved for qdd
    sym = is_symbolic(q, qd, tau, links) or is_symbolic(*_pack_list(bodies))
    return finish(qdd, sym)


def static_cylinder_forces(q, links: CraneLinks = DEFAULT_LINKS,
                           bodies: CraneBodies = DEFAULT_BODIES,
                           lift: CylinderMount = LIFT_MOUNT, tilt: CylinderMount = TILT_MOUNT):
    """Cylinder forces that hold the crane at rest at ``q`` [N].

    Solves ``G(q) = J_L(q)^T F`` (``J_L`` diagonal): ``F_i = G_i /
    (dL_i/dtheta_i)``.  Positive pushes the rod out: the lift cylinder must
    push (gravity pushes it in) where ``F_lift > 0``, the tilt cylinder must
    pull (gravity pulls it out) where ``F_tilt < 0``.

    Parameters
    ----------
    q : sequence of 2
        Joint angles [rad].
    links : CraneLinks, optional
        Link lengths [m] and extension angle [rad].
    bodies : CraneBodies, optional
        Masses and centres of mass of the booms and the payload.
    lift : CylinderMount, optional
        Mount of the lift cylinder (spans joint 1).
    tilt : CylinderMount, optional
        Mount of the tilt cylinder (spans joint 2).

    Returns
    -------
    array or casadi expression
        ``(F_lift, F_tilt)`` [N], positive pushes the rod out.
    """
    t1, t2 = components(q, (2,), "q")
    G = gravity_vector(q, links, bodies)
    if not isinstance(G, ca.SX | ca.MX):
        G = ca.DM(G)
    F = ca.vertcat(G[0] / lever_arm(t1, lift), G[1] / lever_arm(t2, tilt))
    sym = (is_symbolic(q, links) or is_symbolic(*_pack_list(bodies))
           or lift.symbolic or tilt.symbolic)
    return finish(F, sym)
