"""Exact linearisation and model reduction of an IEHEC circuit at an operating point.

* :func:`~iehec_ocp.analysis.trim.trim` (re-exported here) finds the operating point.
* :func:`linearize` returns the Jacobians of ``f`` and ``h`` at an operating
  point (CasADi algorithmic differentiation, exact) as a named
  :class:`control.StateSpace`.
* :func:`minimal_realization` and :func:`reduce` remove uncontrollable /
  unobservable states and truncate the model (balanced truncation; SLICOT
  through slycot).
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
>>> bode_figure({"omega_ref -> v": G})                          # iehec_ocp.apps.frequency_figures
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
from slycot import ab09md
from slycot.exceptions import SlycotResultWarning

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
    """Python-control signal label of a model name (``"lift.v"`` -> ``"lift:v"``).

    Parameters
    ----------
    name : str
        Model signal name, e.g. ``"lift.v"``.

    Returns
    -------
    str
        The label with ``.`` replaced by ``:``.
    """
    return name.replace(".", LABEL_SEP)


def model_name(label: str) -> str:
    """Model name of a python-control signal label (``"lift:v"`` -> ``"lift.v"``).

    Parameters
    ----------
    label : str
        Python-control signal label, e.g. ``"lift:v"``.

    Returns
    -------
    str
        The model name with ``:`` replaced by ``.``.
    """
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


def minimal_realization(sys: control.StateSpace, tol: float = 1e-9) -> control.StateSpace:
    """Remove uncontrollable and unobservable states.

    :func:`control.minreal`, i.e. SLICOT ``TB01PD`` (orthogonal staircase
    reduction of the scaled model; Varga 1981) through slycot.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model.
    tol : float
        Rank tolerance (``TB01PD``: a block whose estimated reciprocal
        condition number is below ``tol`` counts as rank deficient).

    Returns
    -------
    control.StateSpace
        Minimal model with the same inputs and outputs (states unnamed).
    """
    red = control.minreal(sys, tol=tol, verbose=False)
    return control.StateSpace(red.A, red.B, red.C, red.D, inputs=sys.input_labels, outputs=sys.output_labels)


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
        ``"balred"`` (square-root balanced truncation, SLICOT ``AB09MD``) or
        ``"none"`` (``order`` = number of states: the model is returned as is).
    """

    sys: control.StateSpace
    hankel: np.ndarray
    error_bound: float
    n_unstable: int
    method: str


def _ab09md(sys: control.StateSpace, order: int, margin: float) -> tuple[control.StateSpace, int, np.ndarray]:
    """SLICOT ``AB09MD``: balanced truncation of the ``Re(p) < -margin`` part, the rest kept.

    Returns the reduced model (at most ``order`` states), the dimension of the
    stable part and its Hankel singular values.
    """
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    A, B, C = (np.array(M, dtype=float, order="F") for M in (sys.A, sys.B, sys.C))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlycotResultWarning)  # "order > minimal order: order reduced"
        nr, Ar, Br, Cr, ns, hsv = ab09md("C", "B", "N", n, m, p, A, B, C, alpha=-margin, nr=order, tol=0.0)
    red = control.StateSpace(Ar[:nr, :nr], Br[:nr], Cr[:, :nr], sys.D, inputs=sys.input_labels,
                             outputs=sys.output_labels)
    return red, int(ns), np.asarray(hsv[:ns], dtype=float)


def reduce(sys: control.StateSpace, order: int, *, stability_margin: float = 1e-8) -> ReducedModel:
    """Balanced truncation to ``order`` states, integrators and unstable modes kept exactly.

    Square-root balanced truncation (Tombs & Postlethwaite 1987) of the stable
    part after an additive stable / unstable decomposition (Safonov, Jonckheere,
    Verma & Limebeer 1987): SLICOT ``AB09MD`` through slycot, the routine
    :func:`control.balred` calls for unstable systems.  It is called directly
    because ``balred`` drops the Hankel singular values and the dimension of
    the stable part, and switches to ``AB09AD`` (no stability boundary) when
    every pole has ``Re(p) < 0``, so that a numerically marginal integrator
    (``Re(p) = -1e-20``) would be balanced as a stable mode.  Here the
    boundary is ``Re(p) < -stability_margin`` (``alpha`` of ``AB09MD``);
    ``error_bound = 2 sum(discarded Hankel singular values)`` bounds the
    H-infinity norm of the error.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model.
    order : int
        Number of states of the reduced model.  ``AB09MD`` never keeps more
        stable states than the stable part's minimal order (Hankel singular
        values above ``n eps sigma_1``), so the result may have fewer.
    stability_margin : float
        Poles with real part above ``-stability_margin`` are not truncated.

    Returns
    -------
    ReducedModel
        The reduced state-space model with its Hankel singular values, error bound and number of unstable states kept.

    Raises
    ------
    ValueError
        If ``order`` is not in ``[n_rest, n]``.
    """
    n = sys.nstates
    if not (isinstance(order, int | np.integer) and 0 <= order <= n):
        raise ValueError(f"order must be an integer in [0, {n}], got {order!r}")
    if n == 0:
        return ReducedModel(sys, np.zeros(0), 0.0, 0, "none")
    _, ns, hsv = _ab09md(sys, n, stability_margin)  # the stable part's dimension and Hankel singular values
    n_rest = n - ns
    if order < n_rest:
        raise ValueError(f"order {order} < {n_rest} modes with Re(p) >= -{stability_margin} "
                         "(integrators / unstable), which balanced truncation keeps")
    if order == n:
        full = control.StateSpace(sys.A, sys.B, sys.C, sys.D, inputs=sys.input_labels, outputs=sys.output_labels)
        return ReducedModel(full, hsv, 0.0, n_rest, "none")
    red, _, _ = _ab09md(sys, order, stability_margin)
    return ReducedModel(red, hsv, float(2 * np.sum(hsv[order - n_rest:])), n_rest, "balred")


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

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    op : OperatingPoint
        Operating point (e.g. from :func:`iehec_ocp.analysis.trim.trim`) giving the pressures, position and parameters.
    cylinder : str
        Cylinder name (e.g. ``"lift"``).

    Returns
    -------
    HydraulicFrequency
        Natural frequency [rad/s] and damping from the poles, the analytic frequency [rad/s] and the numbers that enter
        the formula (``beta_e`` [Pa], ``V_A``, ``V_B`` [m^3], mass [kg]).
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

