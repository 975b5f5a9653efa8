"""Exact linearisation and model reduction of an IEHEC circuit at an operating point.

* :func:`~iehec_ocp.analysis.trim.trim` (re-exported here) finds the operating point.
* :func:`linearize` returns the Jacobians of ``f`` and ``h`` at an operating
  point (CasADi algorithmic differentiation, exact) as a named
  :class:`control.StateSpace`.
* :func:`minimal_realization` and :func:`reduce` remove uncontrollable /
  unobservable states and truncate the model (balanced truncation).
* :func:`hydraulic_natural_frequency` compares the resonance of the
  linearised, valve-closed cylinder with the textbook formula
  ``omega_h = sqrt(beta_e (A_A^2 / V_A + A_B^2 / V_B) / m)``.

Examples
--------
>>> plant = load_model("models/iehec_mass.toml").system
>>> op = trim(plant, cylinder="lift", speed=0.05, position=0.265)
>>> print(op.table())
>>> G = linearize(plant, op)                                  # omega_ref -> lift.v
>>> G2 = linearize(plant, op, inputs=["iehec.omega_ref", "lift.F_ext"],
...                outputs=["lift.v", "lift_A.p"])             # 2 x 2, named signals
>>> bode_figure({"omega_ref -> v": G})                          # iehec_ocp.analysis.frequency
>>> red = reduce(G, 6); red.sys, red.error_bound
>>> hydraulic_natural_frequency(plant, op, "lift").wn_poles
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
import scipy.linalg as sla

from iehec_ocp.analysis.trim import OperatingPoint, TrimError, holding_point, trim
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = [
    "TrimError",
    "OperatingPoint",
    "trim",
    "holding_point",
    "linearize",
    "signal_label",
    "model_name",
    "minimal_realization",
    "ReducedModel",
    "reduce",
    "HydraulicFrequency",
    "hydraulic_natural_frequency",
]

# ---------------------------------------------------------------------------
# linearisation
# ---------------------------------------------------------------------------
#: python-control reserves "." in signal names (subsystem.signal); model names
#: such as ``lift.v`` are labelled ``lift:v`` in the StateSpace objects.
LABEL_SEP = ":"


def signal_label(name: str) -> str:
    """python-control signal label of a model name (``"lift.v"`` -> ``"lift:v"``)."""
    return name.replace(".", LABEL_SEP)


def model_name(label: str) -> str:
    """Model name of a python-control signal label (``"lift:v"`` -> ``"lift.v"``)."""
    return label.replace(LABEL_SEP, ".")


def _output_rows(system: SystemModel, names: Sequence[str]) -> ca.SX:
    rows = []
    for n in names:
        if n in system.output_index:
            rows.append(system.output_expr(n))
        elif n in system.state_index:
            rows.append(system.state_expr(n))
        else:
            system.output(n)  # KeyError with suggestions
    return ca.vertcat(*rows) if rows else ca.SX(0, 1)


def linearize(
    system: SystemModel,
    op: OperatingPoint,
    inputs: Sequence[str] = ("iehec.omega_ref",),
    outputs: Sequence[str] = ("lift.v",),
    *,
    remove_states: Sequence[str] = (),
    minimal: bool = False,
    tol: float = 1e-9,
) -> control.StateSpace:
    """Exact linearisation ``dx' = A dx + B du``, ``dy = C dx + D du`` at ``op``.

    ``A = df/dx``, ``B = df/du``, ``C = dh/dx``, ``D = dh/du`` by CasADi
    algorithmic differentiation at ``(op.x, op.u, op.p)``.  Signals are
    deviations from the operating point.

    Parameters
    ----------
    system : SystemModel
        The model the operating point belongs to.
    op : OperatingPoint
        Operating point (e.g. from :func:`trim`).
    inputs : sequence of str
        Input names of ``system`` (e.g. ``"iehec.omega_ref"``,
        ``"lift.F_ext"``).
    outputs : sequence of str
        Output or state names (e.g. ``"lift.v"``, ``"lift_A.p"``).
    remove_states : sequence of str
        States deleted from the model (held at their operating value),
        e.g. piston positions, whose pure integrators are only weakly coupled
        (through the chamber volumes) and make the model marginally stable.
    minimal : bool
        Return :func:`minimal_realization` of the result (state names are
        then lost).
    tol : float
        Tolerance of the minimal realisation.

    Returns
    -------
    control.StateSpace
        With named ``states``, ``inputs`` and ``outputs``; python-control
        forbids "." in signal names, so every name is labelled with
        :func:`signal_label` (``"lift.v"`` -> ``"lift:v"``; back with
        :func:`model_name`).  Accepted names on input are the model names.

    Examples
    --------
    >>> G = linearize(plant, op, ["iehec.omega_ref", "lift.F_ext"], ["lift.v", "lift_A.p"])
    >>> G.input_labels, G.output_labels
    (['iehec:omega_ref', 'lift:F_ext'], ['lift:v', 'lift_A:p'])
    >>> G.A[G.state_labels.index(signal_label("lift.v"))]   # a row of df/dx
    """
    inputs, outputs = list(inputs), list(outputs)
    if not inputs or not outputs:
        raise ValueError("linearize needs at least one input and one output")
    if op.x.size != system.nx or op.u.size != system.nu or op.p.size != system.n_params:
        raise ValueError(f"operating point does not match {system.name} "
                         f"(sizes x {op.x.size}/{system.nx}, u {op.u.size}/{system.nu})")
    u_sel = ca.vertcat(*[system.input_expr(n) for n in inputs])
    y_sel = _output_rows(system, outputs)
    fun = ca.Function("lin", [system.x, system.u, system.p],
                      [ca.jacobian(system.xdot, system.x), ca.jacobian(system.xdot, u_sel),
                       ca.jacobian(y_sel, system.x), ca.jacobian(y_sel, u_sel)])
    A, B, C, D = (np.asarray(M, float) for M in fun(op.x, op.u, op.p))
    keep = [i for i, n in enumerate(system.state_names) if n not in set(remove_states)]
    for n in remove_states:
        system.state(n)
    A, B, C = A[np.ix_(keep, keep)], B[keep], C[:, keep]
    states = [system.state_names[i] for i in keep]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sys = control.StateSpace(A, B, C, D, inputs=[signal_label(n) for n in inputs],
                                 outputs=[signal_label(n) for n in outputs],
                                 states=[signal_label(n) for n in states],
                                 name=f"{system.name}_lin")
    return minimal_realization(sys, tol) if minimal else sys


def _staircase(A: np.ndarray, B: np.ndarray, tol: float) -> tuple[np.ndarray, int]:
    """Orthogonal ``T`` and the dimension of the controllable subspace (staircase form)."""
    n = A.shape[0]
    T = np.eye(n)
    At = A.copy()
    blk = B.copy()
    off = 0
    scale = max(np.linalg.norm(A, 1), np.linalg.norm(B, 1), 1.0)
    while off < n and blk.size:
        U, s, _ = np.linalg.svd(blk, full_matrices=True)
        r = int(np.sum(s > tol * scale))
        if r == 0:
            break
        Tk = np.eye(n)
        Tk[off:, off:] = U
        At = Tk.T @ At @ Tk
        T = T @ Tk
        blk = At[off + r:, off:off + r]
        off += r
    return T, off


def minimal_realization(sys: control.StateSpace, tol: float = 1e-9) -> control.StateSpace:
    """Remove uncontrollable and unobservable states.

    Uses :func:`control.minreal` when slycot is installed; otherwise an
    orthogonal controllability / observability staircase (Rosenbrock /
    Varga) on the diagonally balanced model (:func:`scipy.linalg.matrix_balance`),
    with the rank tolerance ``tol`` relative to the matrix norms.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model.
    tol : float
        Rank tolerance.

    Returns
    -------
    control.StateSpace
        Minimal model with the same inputs and outputs (states unnamed).
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            red = control.minreal(sys, tol=tol, verbose=False)
        return control.StateSpace(red.A, red.B, red.C, red.D, inputs=sys.input_labels,
                                  outputs=sys.output_labels)
    except (TypeError, ImportError, control.ControlSlycot):
        pass
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    if A.shape[0] == 0:
        return control.StateSpace(A, B, C, D, inputs=sys.input_labels, outputs=sys.output_labels)
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    A, B, C = A * (1 / sc)[:, None] * sc[None, :], B / sc[:, None], C * sc[None, :]
    T, nc = _staircase(A, B, tol)
    A, B, C = (T.T @ A @ T)[:nc, :nc], (T.T @ B)[:nc], (C @ T)[:, :nc]
    T, no = _staircase(A.T, C.T, tol)
    A, B, C = (T.T @ A @ T)[:no, :no], (T.T @ B)[:no], (C @ T)[:, :no]
    return control.StateSpace(A, B, C, D, inputs=sys.input_labels, outputs=sys.output_labels)


# ---------------------------------------------------------------------------
# model reduction
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ReducedModel:
    """Result of :func:`reduce`.

    Attributes
    ----------
    sys : control.StateSpace
        Reduced model.
    hankel : numpy.ndarray
        Hankel singular values of the stable part (descending).
    error_bound : float
        H-infinity bound of the error, ``2 * sum`` of the discarded Hankel
        singular values (of the stable part; the unstable / marginal part is
        kept exactly).
    n_unstable : int
        Number of kept modes with ``Re(p) >= -stability_margin`` (integrators).
    method : str
        ``"balred"`` (python-control + slycot) or ``"sqrt-balanced"`` (scipy).
    """

    sys: control.StateSpace
    hankel: np.ndarray
    error_bound: float
    n_unstable: int
    method: str


def _split_stable(A, B, C, margin):
    """Block-diagonalise into (stable, rest) parts: ordered Schur + Sylvester."""
    n = A.shape[0]
    T, Z, ns = sla.schur(A, output="real", sort=lambda re, im: re < -margin)
    if ns in (0, n):
        return (Z.T @ A @ Z, Z.T @ B, C @ Z, ns)
    A11, A12, A22 = T[:ns, :ns], T[:ns, ns:], T[ns:, ns:]
    X = sla.solve_sylvester(A11, -A22, -A12)  # A11 X - X A22 + A12 = 0
    W = np.eye(n)
    W[:ns, ns:] = X
    Winv = np.eye(n)
    Winv[:ns, ns:] = -X
    M = Z @ W
    Minv = Winv @ Z.T
    return Minv @ A @ M, Minv @ B, C @ M, ns


def reduce(sys: control.StateSpace, order: int, *, stability_margin: float = 1e-8) -> ReducedModel:
    """Balanced truncation to ``order`` states.

    With slycot, :func:`control.balred` (method ``"truncate"``, which itself
    keeps the unstable part).  Without it, a square-root balanced truncation
    (Laub / Tombs-Postlethwaite) with scipy: the model is split into its
    stable part (``Re(p) < -stability_margin``) and the rest (integrators,
    unstable modes), which is kept exactly; the stable part is truncated to
    ``order - n_rest`` states.  ``error_bound = 2 sum(discarded Hankel
    singular values)`` bounds the H-infinity norm of the error in both cases.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model.
    order : int
        Number of states of the reduced model.
    stability_margin : float
        Poles with real part above ``-stability_margin`` are not truncated.

    Returns
    -------
    ReducedModel

    Raises
    ------
    ValueError
        If ``order`` is not in ``[n_rest, n]``.
    """
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if not (isinstance(order, int | np.integer) and 0 <= order <= n):
        raise ValueError(f"order must be an integer in [0, {n}], got {order!r}")
    As, Bs, Cs, ns = _split_stable(A, B, C, stability_margin)
    n_rest = n - ns
    if order < n_rest:
        raise ValueError(f"order {order} < {n_rest} modes with Re(p) >= -{stability_margin} "
                         "(integrators / unstable), which balanced truncation keeps")
    A11, B1, C1 = As[:ns, :ns], Bs[:ns], Cs[:, :ns]
    if ns:
        Wc = sla.solve_continuous_lyapunov(A11, -B1 @ B1.T)
        Wo = sla.solve_continuous_lyapunov(A11.T, -C1.T @ C1)
        hsv = np.sqrt(np.clip(np.linalg.eigvals(Wc @ Wo).real, 0, None))
        hsv = np.sort(hsv)[::-1]
    else:
        hsv = np.zeros(0)
    k = order - n_rest
    bound = float(2 * np.sum(hsv[k:]))
    if order == n:
        return ReducedModel(control.StateSpace(A, B, C, D, inputs=sys.input_labels,
                                               outputs=sys.output_labels), hsv, 0.0, n_rest, "none")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            red = control.balred(sys, order, method="truncate")
        return ReducedModel(control.StateSpace(red.A, red.B, red.C, red.D, inputs=sys.input_labels,
                                               outputs=sys.output_labels),
                            hsv, bound, n_rest, "balred")
    except (TypeError, ImportError, ValueError, control.ControlSlycot):
        pass
    if ns:
        Lc = _psd_factor(Wc)
        Lo = _psd_factor(Wo)
        U, s, Vt = np.linalg.svd(Lo.T @ Lc)
        s_k = np.maximum(s[:k], np.finfo(float).eps * max(s[0], np.finfo(float).tiny))
        Si = np.diag(1 / np.sqrt(s_k))
        Tl = Si @ U[:, :k].T @ Lo.T  # k x ns
        Tr = Lc @ Vt[:k].T @ Si  # ns x k
        Ar, Br, Cr = Tl @ A11 @ Tr, Tl @ B1, C1 @ Tr
    else:
        Ar, Br, Cr = np.zeros((0, 0)), np.zeros((0, B.shape[1])), np.zeros((C.shape[0], 0))
    A2, B2, C2 = As[ns:, ns:], Bs[ns:], Cs[:, ns:]
    Af = sla.block_diag(Ar, A2)
    Bf = np.vstack([Br, B2])
    Cf = np.hstack([Cr, C2])
    out = control.StateSpace(Af, Bf, Cf, D, inputs=sys.input_labels, outputs=sys.output_labels)
    return ReducedModel(out, hsv, bound, n_rest, "sqrt-balanced")


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = W`` for a symmetric positive semi-definite ``W``."""
    W = 0.5 * (W + W.T)
    w, V = np.linalg.eigh(W)
    return V * np.sqrt(np.clip(w, 0, None))[None, :]


# ---------------------------------------------------------------------------
# hydraulic natural frequency
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class HydraulicFrequency:
    """Hydraulic natural frequency of one cylinder, two ways.

    Attributes
    ----------
    wn_poles : float
        ``|p|`` of the least-damped complex pole pair of the linearised
        cylinder with closed valves [rad/s].
    zeta : float
        Its damping ratio [-].
    wn_analytic : float
        ``sqrt(beta_e (A_A^2 / V_A + A_B^2 / V_B) / m)`` [rad/s].
    beta_e, V_A, V_B, mass : float
        Values used in the formula (``beta_e`` the nominal fluid parameter).
    poles : numpy.ndarray
        Poles of the chamber / piston subsystem.
    """

    wn_poles: float
    zeta: float
    wn_analytic: float
    beta_e: float
    V_A: float
    V_B: float
    mass: float
    poles: np.ndarray

    @property
    def relative_difference(self) -> float:
        """``wn_poles / wn_analytic - 1``."""
        return self.wn_poles / self.wn_analytic - 1.0


def hydraulic_natural_frequency(system: SystemModel, op: OperatingPoint,
                                cylinder: str) -> HydraulicFrequency:
    """Hydraulic natural frequency of ``cylinder`` at ``op``: poles and formula.

    The valves are closed (commands and signals set to zero) and the piston
    stopped (``v = 0``; pressures and position as in ``op``), the model is
    linearised at the otherwise unchanged operating point and the
    subsystem of the two chamber pressures and the piston position / velocity
    (input ``<body>.F_ext``, output ``<body>.v``; exactly decoupled from the
    rest when the valves are closed) is passed to
    :func:`iehec_ocp.analysis.frequency.dominant_resonance`.  The formula uses
    ``beta_e`` (the parameter ``fluid.beta_e``), ``V_A = V_hA + A_A x``,
    ``V_B = V_hB + A_B (L - x)`` and the load mass; friction, damping and the
    pressure dependence of the bulk modulus (cavitation floor) make the two
    differ slightly.  When friction at rest over-damps the mode (two real
    poles; the Stribeck ``tanh`` has a steep slope at ``v = 0``),
    ``wn_poles = sqrt(p1 p2)`` of the two non-zero poles (the undamped
    frequency of that second-order factor) and ``zeta > 1``.

    Returns
    -------
    HydraulicFrequency
    """
    from iehec_ocp.analysis.frequency import dominant_resonance

    topo = iehec_topology(system, op.p)
    role = topo.cylinder(cylinder)
    load = system.topology.load
    payload = load.slot(role.slot).payload if load is not None else None
    force_input = f"{role.slot}.F_ext"
    if load is None or load.kind != "mass" or payload is None or force_input not in system.input_index:
        raise ValueError(f"{system.name}: the analytic hydraulic frequency needs a point-mass load on "
                         f"{cylinder!r} with a force input {force_input!r} (a mass load, thesis section 7.1)")
    x, u = op.x.copy(), op.u.copy()
    for v in topo.valve_inputs:
        u[system.input(v)] = 0.0
        x[system.state(v[:-len("_in")])] = 0.0
    x[system.state(role.velocity_state)] = 0.0
    op_closed = OperatingPoint(x=x, u=u, p=op.p, names=op.names)
    G = linearize(system, op_closed, [force_input], [role.velocity_state])
    keep = [G.state_labels.index(signal_label(n)) for n in
            (f"{role.chamber_A}.p", f"{role.chamber_B}.p", role.position_state, role.velocity_state)]
    sub = control.StateSpace(G.A[np.ix_(keep, keep)], G.B[keep], G.C[:, keep], G.D)
    poles = np.asarray(control.poles(sub), dtype=complex)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            wn, zeta = dominant_resonance(sub)
    except ValueError:
        # over-damped (e.g. the static friction's slope at rest): the hydraulic
        # mode is a real pole pair; its undamped frequency is sqrt(p1 p2)
        scale = np.max(np.abs(poles))
        nz = poles[np.abs(poles) > 1e-9 * scale]
        if nz.size != 2:
            raise ValueError(f"{cylinder!r}: cannot identify the hydraulic mode among the poles "
                             f"{np.round(poles, 6).tolist()}") from None
        wn = math.sqrt(abs((nz[0] * nz[1]).real))
        zeta = float(-(nz[0] + nz[1]).real / (2 * wn))
    pv = dict(zip(system.param_names, op.p, strict=True))
    a_a, a_b = role.area_piston, role.area_rod
    xpos = x[system.state(role.position_state)]
    v_a = pv[f"{role.chamber_A}.volume"] + a_a * xpos  # Eq. 3.7 with the hose volume
    v_b = pv[f"{role.chamber_B}.volume"] + a_b * (role.stroke - xpos)
    beta = pv["fluid.beta_e"]
    mass = pv[payload]
    wa = math.sqrt(beta * (a_a**2 / v_a + a_b**2 / v_b) / mass)  # Merritt, hydraulic spring and mass
    return HydraulicFrequency(float(wn), float(zeta), float(wa), float(beta), float(v_a), float(v_b),
                              float(mass), poles)

