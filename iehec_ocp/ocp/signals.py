"""The signals the OCP bounds, read through the model's topology.

Pressures are states of the pressure nodes; the shaft speed is the pump's
state; piston positions and speeds are the cylinders' signals
(:attr:`~iehec_ocp.model.topology.CylinderRole.position` / ``.velocity``):
states of a mass load, outputs of the crane (functions of the joint states,
thesis section 4.3).  A bound on a state is a variable bound of the NLP, a
bound on an output a constraint row on its expression.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology
from iehec_ocp.ocp.problem import OcpProblem, Target

__all__ = ["signal_function", "cylinder_positions", "TargetPoint", "PathConstraints", "path_constraints"]


def signal_function(model: SystemModel, names: tuple[str, ...], params: np.ndarray,
                    nominal: np.ndarray | None = None) -> ca.Function:
    """``F(z) -> [signal values]`` (SI) at ``params`` with the inputs at ``u0``; ``x = z * nominal``
    (``nominal`` default: 1, i.e. ``z`` is the SI state)."""
    nom = np.ones(model.nx) if nominal is None else np.asarray(nominal, float)
    z = ca.SX.sym("z", model.nx)
    expr = ca.vertcat(*[model.signal(n) for n in names]) if names else ca.SX(0, 1)
    expr = ca.substitute(expr, ca.vertcat(model.x, model.p, model.u),
                         ca.vertcat(z * nom, ca.DM(np.asarray(params, float)), ca.DM(model.u0)))
    return ca.Function("signals", [z], [expr])


def cylinder_positions(model: SystemModel, topology: IehecTopology, x: np.ndarray,
                       params: np.ndarray) -> dict[str, float]:
    """Cylinder name -> piston position [m] at the state ``x`` (SI, ``model`` order)."""
    names = tuple(c.position for c in topology.cylinders)
    vals = np.asarray(signal_function(model, names, params)(np.asarray(x, float))).ravel()
    return {c.name: float(v) for c, v in zip(topology.cylinders, vals, strict=True)}


@dataclass(frozen=True)
class TargetPoint:
    """A target at the end of a slot.

    Attributes
    ----------
    target : Target
    boundary : int
        Slot boundary ``round(time / slot)`` (the end of slot ``boundary - 1``).
    signal : str
        The cylinder's position signal.
    state : int or None
        Its state index, or None when it is an output.
    """

    target: Target
    boundary: int
    signal: str
    state: int | None


@dataclass
class PathConstraints:
    """Path bounds and target points of one problem on one optimiser model (SI).

    Attributes
    ----------
    p_max : float
        Upper pressure bound (main relief setting minus the margin) [Pa].
    pressure_nodes : tuple of str
        Nodes bounded in ``[p_min, p_max]``.
    state_lower, state_upper : ndarray (nx,)
        Bounds on the states (pressures, shaft speed, piston speeds that are states).
    output_names : tuple of str
        Bounded signals that are outputs (piston speeds of the crane).
    output_lower, output_upper : ndarray
        Their bounds.
    targets : tuple of TargetPoint
    """

    model: SystemModel
    params: np.ndarray
    nominal: np.ndarray
    p_max: float
    pressure_nodes: tuple[str, ...]
    state_lower: np.ndarray
    state_upper: np.ndarray
    output_names: tuple[str, ...]
    output_lower: np.ndarray
    output_upper: np.ndarray
    targets: tuple[TargetPoint, ...]
    _functions: dict = field(default_factory=dict, repr=False)

    def function(self, names: tuple[str, ...]) -> ca.Function:
        """``F(z) -> values`` of some signals at the scaled state ``z`` (built once per name tuple)."""
        key = tuple(names)
        if key not in self._functions:
            self._functions[key] = signal_function(self.model, key, self.params, self.nominal)
        return self._functions[key]

    @property
    def outputs(self) -> ca.Function:
        """``F(z) -> values`` of :attr:`output_names`."""
        return self.function(self.output_names)

    @property
    def output_targets(self) -> tuple[TargetPoint, ...]:
        """The targets whose position is an output (constraint rows)."""
        return tuple(tp for tp in self.targets if tp.state is None)

    def values(self, names: tuple[str, ...], X: np.ndarray) -> np.ndarray:
        """Signal values along a trajectory ``X`` (SI states, one row per point): shape (points, signals)."""
        X = np.atleast_2d(np.asarray(X, float))
        F = self.function(tuple(names)).map(X.shape[0])
        return np.asarray(F((X / self.nominal).T), float).reshape(len(names), X.shape[0]).T


def path_constraints(model: SystemModel, topology: IehecTopology, problem: OcpProblem, params: np.ndarray,
                     p_max: float) -> PathConstraints:
    """The bounds of ``problem`` on ``model``: every main pressure in ``[p_min, p_max]`` (the reliefs stay
    closed), ``|piston speed| <= v_max``, ``|omega| <= n_max``, each target within its tolerance.

    ``topology`` must be evaluated at ``params`` (its ``n_max``)."""
    nx = model.nx
    lb, ub = np.full(nx, -np.inf), np.full(nx, np.inf)
    nodes = [topology.line1, topology.line2] + [n for c in topology.cylinders for n in (c.chamber_A, c.chamber_B)]
    nodes = [n for n in dict.fromkeys(nodes) if f"{n}.p" in model.state_index]
    for n in nodes:
        k = model.state(f"{n}.p")
        lb[k], ub[k] = problem.p_min, p_max
    outs = []
    for c in topology.cylinders:
        if c.velocity in model.state_index:
            k = model.state(c.velocity)
            lb[k], ub[k] = -problem.v_max, problem.v_max
        else:
            model.output(c.velocity)  # raises naming the signal if the model has neither
            outs.append(c.velocity)
    k = model.state(f"{topology.pump}.omega")
    lb[k], ub[k] = -topology.n_max, topology.n_max
    targets = []
    for t in problem.targets:
        sig = topology.cylinder(t.cylinder).position
        state = model.state_index.get(sig)
        if state is None:
            model.output(sig)
        targets.append(TargetPoint(t, int(round(t.time / problem.slot)), sig, state))
    n_out = len(outs)
    return PathConstraints(model, np.asarray(params, float), np.asarray(model.state_nominal, float), p_max,
                           tuple(nodes), lb, ub, tuple(outs), np.full(n_out, -problem.v_max),
                           np.full(n_out, problem.v_max), tuple(targets))
