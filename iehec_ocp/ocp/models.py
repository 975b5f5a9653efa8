"""The optimiser's model of the circuit and its mode-convexified, scaled dynamics.

The optimiser's model is the assembled circuit with quasi-static valves: the
eight valve-signal states (first order, Eq. 3.3, tau = 10 ms) are replaced by
their commands with ``casadi.substitute`` on the
:class:`~iehec_ocp.model.system.SystemModel` expressions (no equation is
copied by hand); all pressures, the shaft speed and the load states stay
states, scaled by ``state_nominal``.

Partial outer convexification: with modes ``m = 0..M-1`` (none / cylinder k /
one-valve variants), each giving the input vector ``u_m(omega_ref)``, the
dynamics on a slot are

    ``zdot = sum_m w[m] f(z nominal, u_m(omega_ref), p) / nominal``,
    ``sum_m w[m] = 1``, ``w >= 0``,

the same for every transcription (:class:`ConvexifiedModel`).

Implicit mechanics (``[solver] mass_matrix = "implicit"``): a load whose rates obey Lagrange's
equations ``M(q) qdd = Q`` (the crane; :data:`~iehec_ocp.model.netlist.MASS_MATRIX` outputs) gets
the defects of its rate states as ``M(q) (h qdd_colloc) - h Q``, scaled by ``M_ii(q0) nominal_i``,
instead of ``h qdd_colloc - h solve(M, Q)``: the same zeros, a polynomial instead of a rational
function of the joint angles.  ``Q`` is convexified over the modes as ``f`` is, and ``M`` does not
depend on the inputs, so ``M qdd = sum_m w_m Q_m`` is the convexified ``qdd = sum_m w_m solve(M, Q_m)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from iehec_ocp.model.netlist import MASS_FORCE, MASS_MATRIX
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.ocp.modes import Mode

__all__ = ["quasi_static_valves", "optimiser_model", "relief_setting", "electric_power", "mass_matrix_rows",
           "ConvexifiedModel"]


def quasi_static_valves(plant: SystemModel, topology: IehecTopology | None = None) -> SystemModel:
    """The plant with every on/off valve signal state replaced by its command.

    Uses ``casadi.substitute`` on the plant's expressions; the valve states
    are removed, their outputs then equal the commands.

    Parameters
    ----------
    plant : SystemModel
        The plant (with valve signal states).
    topology : IehecTopology, optional
        ``iehec_topology(plant, symbolic=True)``, if already built.

    Returns
    -------
    SystemModel
        The reduced model; ``metadata["kept_states"]`` lists the plant-state indices of its states.
    """
    topo = topology or iehec_topology(plant, symbolic=True)
    valves = [v for c in topo.cylinders for v in c.valves]
    drop = {plant.state(f"{v}.U") for v in valves}
    keep = [i for i in range(plant.nx) if i not in drop]
    syms = [plant.x[plant.state(f"{v}.U")] for v in valves]
    cmds = [plant.u[plant.input(f"{v}.U_in")] for v in valves]
    xdot, y = ca.substitute([plant.xdot, plant.y], syms, cmds)
    return replace(
        plant, name=f"{plant.name}+quasi_static_valves", x=ca.vertcat(*[plant.x[i] for i in keep]),
        xdot=ca.vertcat(*[xdot[i] for i in keep]), y=y, state_names=tuple(plant.state_names[i] for i in keep),
        x0=plant.x0[keep], u0=plant.u0.copy(), p0=plant.p0.copy(), state_nominal=plant.state_nominal[keep],
        units=dict(plant.units), metadata={**plant.metadata, "reduced_from": plant.name, "kept_states": keep},
    )


def optimiser_model(plant: SystemModel, topology: IehecTopology | None = None, *,
                    valve_dynamics: bool = False) -> SystemModel:
    """The optimiser's model: quasi-static valves (default) or the plant itself.

    ``metadata["kept_states"]`` lists the plant-state indices of its states.

    Parameters
    ----------
    plant : SystemModel
        The plant.
    topology : IehecTopology, optional
        ``iehec_topology(plant, symbolic=True)``, if already built.
    valve_dynamics : bool, optional
        Keep the valve signal states (the plant itself).

    Returns
    -------
    SystemModel
        The optimiser's model.
    """
    if not valve_dynamics:
        return quasi_static_valves(plant, topology)
    return replace(plant, metadata={**plant.metadata, "reduced_from": plant.name,
                                    "kept_states": list(range(plant.nx))})


def relief_setting(model: SystemModel, params: np.ndarray | None = None) -> float:
    """Cracking pressure of the main relief valve(s) [Pa] (the charge-circuit relief excluded), at ``params``.

    Parameters
    ----------
    model : SystemModel
        The circuit.
    params : numpy.ndarray, optional
        Parameter vector (default ``model.p0``).

    Returns
    -------
    float
        The cracking pressure [Pa].
    """
    p = model.p0 if params is None else np.asarray(params, float)
    return float(model.topology.at(p).hydraulics.relief_setting)


def mass_matrix_rows(model: SystemModel) -> tuple[list[int], ca.SX, ca.SX] | None:
    """The load's implicit equations of motion ``M(q) qdd = Q``, from the model's outputs.

    Parameters
    ----------
    model : SystemModel
        The circuit (its ``load.mass_matrix.<i><j>`` and ``load.generalized_force.<rate>`` outputs).

    Returns
    -------
    (list of int, casadi.SX, casadi.SX) or None
        The rate states' indices (in the rows' order), ``M`` (n x n) and ``Q`` (n,) as expressions of
        ``x``, ``u``, ``p``; None when the load has no mass matrix (the mass loads).
    """
    rates = [n[len(MASS_FORCE):] for n in model.output_names if n.startswith(MASS_FORCE)]
    if not rates:
        return None
    n = len(rates)
    M = ca.SX(n, n)
    for i in range(n):
        for j in range(n):
            M[i, j] = model.output_expr(f"{MASS_MATRIX}{i + 1}{j + 1}")
    Q = ca.vertcat(*[model.output_expr(MASS_FORCE + r) for r in rates])
    return [model.state(r) for r in rates], M, Q


def electric_power(p_h: np.ndarray, eta_pump: float, eta_regen: float) -> np.ndarray:
    """Electric power of the IEHEC by the 0.90 / 0.86 rule (spec section 1).

    ``P_h / eta_pump`` when pumping, ``P_h eta_regen`` when regenerating; as ``max`` of the two (both are equal at 0 and
    the larger one is the right one).

    Parameters
    ----------
    p_h : numpy.ndarray
        Hydraulic power [W], any shape.
    eta_pump : float
        Efficiency when pumping [-].
    eta_regen : float
        Efficiency when regenerating [-].

    Returns
    -------
    numpy.ndarray
        Electric power [W], same shape as ``p_h``.
    """
    return np.maximum(p_h / eta_pump, p_h * eta_regen)


@dataclass
class ConvexifiedModel:
    """The mode-convexified, scaled dynamics and the pump's hydraulic power of one optimiser model.

    Attributes
    ----------
    model : SystemModel
        The optimiser model.
    params : ndarray
        Its parameter vector (every number below is evaluated there).
    nominal : ndarray (nx,)
        State scaling: ``x = z * nominal``.
    n_max, eta_pump, eta_regen : float
        Shaft-speed limit [rad/s] and the 0.90 / 0.86 efficiencies at ``params``.
    pump : str
        The IEHEC component.
    G : casadi.Function
        ``G(z, w, om) -> zdot``: scaled dynamics with mode weights ``w`` (M,)
        and the shaft-speed reference ``om = omega_ref / n_max``.
    Ph : casadi.Function
        ``Ph(z) -> P_h`` [kW], the pump's hydraulic power ``(p1 - p2) Q_p``
        (Eq. 3.2; a function of the states only).
    defect : casadi.Function or None
        With implicit mechanics: ``defect(z, w, om, dz, h) -> rows``, the collocation defects of
        ``dz = h zdot`` (scaled states): ``dz - h G`` except the rate rows, which are
        ``(M(q) nominal_r dz_r - h Q) / (M_rr(x0) nominal_r)``.  None: the explicit form only.
    """

    model: SystemModel
    params: np.ndarray
    nominal: np.ndarray
    n_max: float
    eta_pump: float
    eta_regen: float
    pump: str
    G: ca.Function
    Ph: ca.Function
    defect: ca.Function | None = None

    @classmethod
    def build(cls, model: SystemModel, modes: tuple[Mode, ...], params: np.ndarray,
              topology: IehecTopology, *, implicit: bool = False) -> ConvexifiedModel:
        """Build the functions at the parameter vector ``params`` (``topology`` evaluated there).

        Parameters
        ----------
        model : SystemModel
            Optimiser model.
        modes : tuple of Mode
            The modes.
        params : numpy.ndarray
            Parameter vector of ``model``.
        topology : IehecTopology
            The IEHEC roles evaluated at ``params``.
        implicit : bool, optional
            Build :attr:`defect` with the implicit mechanics (when the load has a mass matrix).

        Returns
        -------
        ConvexifiedModel
            The functions.
        """
        params = np.asarray(params, float)
        nx, M = model.nx, len(modes)
        nom = np.asarray(model.state_nominal, float)
        n_max = topology.n_max
        z = ca.SX.sym("z", nx)
        w = ca.SX.sym("w", M)
        om = ca.SX.sym("om")  # omega_ref / n_max
        xs = z * nom
        xdot_p = ca.substitute(model.xdot, ca.vertcat(model.x, model.p), ca.vertcat(xs, ca.DM(params)))
        rows = mass_matrix_rows(model) if implicit else None
        q_p = ca.substitute(rows[2], ca.vertcat(model.x, model.p), ca.vertcat(xs, ca.DM(params))) if rows else None
        rhs, force = ca.SX.zeros(nx), 0
        om_index = model.input(f"{topology.pump}.omega_ref")
        for m, mode in enumerate(modes):
            u_m = ca.SX(ca.DM(model.inputs_with({f"{topology.pump}.omega_ref": 0.0, **mode.commands})))
            u_m[om_index] = om * n_max
            rhs += w[m] * ca.substitute(xdot_p, model.u, u_m)  # outer convexification: sum_m w_m f(x, u_m, p)
            if rows:
                force = force + w[m] * ca.substitute(q_p, model.u, u_m)  # sum_m w_m Q(x, u_m, p)
        G = ca.Function("G", [z, w, om], [rhs / nom])
        defect = _implicit_defect(model, rows, force, z, w, om, rhs / nom, params) if rows else None
        ph = ca.substitute(model.output_expr(f"{topology.pump}.P_hyd"), ca.vertcat(model.x, model.p),
                           ca.vertcat(xs, ca.DM(params)))
        ph = ca.substitute(ph, model.u, ca.DM(model.u0))  # P_h = (p1 - p2) Q_p depends on the states only
        Ph = ca.Function("Ph", [z], [ph / 1e3])  # kW
        return cls(model, params, nom, float(n_max), float(topology.eta_pump), float(topology.eta_regen),
                   topology.pump, G, Ph, defect)

    def hydraulic_power(self, X: np.ndarray) -> np.ndarray:
        """``P_h`` [W] at the states ``X`` (SI, one column per point).

        Parameters
        ----------
        X : numpy.ndarray
            States (SI), shape (nx, points).

        Returns
        -------
        numpy.ndarray
            ``P_h`` [W], shape (points,).
        """
        fn = self.__dict__.get("_ph_si")
        if fn is None:
            model = self.model
            ph = ca.substitute(model.output_expr(f"{self.pump}.P_hyd"), model.p, ca.DM(self.params))
            fn = self.__dict__["_ph_si"] = ca.Function("ph_si", [model.x], [ca.substitute(ph, model.u,
                                                                                          ca.DM(model.u0))])
        return np.asarray(fn.map(X.shape[1])(X)).ravel()

    def electric_power(self, X: np.ndarray) -> np.ndarray:
        """IEHEC electric power [W] with the exact 0.90 / 0.86 rule at the states ``X`` (SI, columns).

        Parameters
        ----------
        X : numpy.ndarray
            States (SI), shape (nx, points).

        Returns
        -------
        numpy.ndarray
            Electric power [W], shape (points,).
        """
        return electric_power(self.hydraulic_power(X), self.eta_pump, self.eta_regen)


def _implicit_defect(model: SystemModel, rows, force, z, w, om, zdot, params: np.ndarray) -> ca.Function:
    """``defect(z, w, om, dz, h)``: ``dz - h zdot``; the rate rows ``M(q) nominal dz - h Q`` (Lagrange), scaled."""
    rates, M_expr, _ = rows
    nom = np.asarray(model.state_nominal, float)
    M_p = ca.substitute(M_expr, ca.vertcat(model.x, model.p), ca.vertcat(z * nom, ca.DM(params)))
    M_p = ca.substitute(M_p, model.u, ca.DM(model.u0))  # M(q): no input enters the mass matrix
    M0 = np.asarray(ca.Function("M0", [z], [M_p])(model.x0 / nom), float)
    scale = np.array([M0[i, i] * nom[r] for i, r in enumerate(rates)])  # J dz ~ M_rr nominal_r
    dz, h = ca.SX.sym("dz", model.nx), ca.SX.sym("h")
    out = dz - h * zdot
    lagrange = (ca.mtimes(M_p, dz[rates] * nom[rates]) - h * force) / scale  # M qdd = Q on the element
    for i, r in enumerate(rates):
        out[r] = lagrange[i]
    return ca.Function("defect", [z, w, om, dz, h], [out])
