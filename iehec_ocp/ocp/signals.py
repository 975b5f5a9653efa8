"""The signals the OCP bounds, read through the model's topology.

Pressures are states of the pressure nodes; the shaft speed is the pump's
state; piston positions and speeds are the cylinders' signals
(:attr:`~iehec_ocp.model.topology.CylinderRole.position` / ``.velocity``):
states of a mass load, outputs of the crane (functions of the joint states,
thesis section 4.3).  A bound on a state is a variable bound of the NLP, a
bound on an output a constraint row on its expression.

Bounds that depend on the slot (:attr:`PathConstraints.slot_lower` /
``slot_upper``): the stroke margin (every cylinder ``stroke_margin`` from its end
stops, from its first target on: a cylinder may start on a stop) and the joint
limits, both on the load's position states (a mass load's piston position, the
crane's joint angle: the stroke maps monotonically to the angle, so a stroke
bound is an angle bound).  Derived path signals (:attr:`PathConstraints.limit_names`):
the squared tip speed ``|J_tip(q) qdot|^2`` of a load with a tip (thesis Eq.
4.35's Jacobian, here differentiated from the model's tip outputs).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology
from iehec_ocp.ocp.problem import OcpProblem, ProblemError, Target

__all__ = ["signal_function", "cylinder_positions", "TargetPoint", "PathConstraints", "path_constraints",
           "TIP_SPEED", "tip_speed_expression"]

#: Name of the derived path signal ``|tip velocity|^2`` [m^2/s^2].
TIP_SPEED = "tip.speed_sq"


def tip_speed_expression(model: SystemModel, outputs: tuple[str, str] = ("load.tip_x", "load.tip_y")) -> ca.SX:
    """The squared tip speed ``|d tip / dt|^2 = |(d tip / d x) xdot|^2`` [m^2/s^2].

    The tip position outputs differentiated along the dynamics (the tip depends on the joint angles
    only, whose rates are states).

    Parameters
    ----------
    model : SystemModel
        A model with the tip outputs.
    outputs : tuple of str
        The tip's (x, z) outputs.

    Returns
    -------
    casadi.SX
        The expression in the model's symbols.
    """
    tip = ca.vertcat(*[model.output_expr(n) for n in outputs])
    return ca.sumsqr(ca.mtimes(ca.jacobian(tip, model.x), model.xdot))


def signal_function(model: SystemModel, names: tuple[str, ...], params: np.ndarray,
                    nominal: np.ndarray | None = None, extra: dict | None = None) -> ca.Function:
    """``F(z) -> [signal values]`` (SI) at ``params`` with the inputs at ``u0``.

    ``x = z * nominal`` (``nominal`` default: 1, i.e. ``z`` is the SI state).

    Parameters
    ----------
    model : SystemModel
        The model.
    names : tuple of str
        State or output names.
    params : numpy.ndarray
        Parameter vector.
    nominal : numpy.ndarray, optional
        State scaling (default 1).
    extra : dict, optional
        Further names -> expressions of the model's symbols (derived signals such as
        :data:`TIP_SPEED`).

    Returns
    -------
    casadi.Function
        The function.
    """
    nom = np.ones(model.nx) if nominal is None else np.asarray(nominal, float)
    z = ca.SX.sym("z", model.nx)
    extra = extra or {}
    expr = ca.vertcat(*[extra[n] if n in extra else model.signal(n) for n in names]) if names else ca.SX(0, 1)
    expr = ca.substitute(expr, ca.vertcat(model.x, model.p, model.u),
                         ca.vertcat(z * nom, ca.DM(np.asarray(params, float)), ca.DM(model.u0)))
    return ca.Function("signals", [z], [expr])


def cylinder_positions(model: SystemModel, topology: IehecTopology, x: np.ndarray,
                       params: np.ndarray) -> dict[str, float]:
    """Cylinder name -> piston position [m] at the state ``x`` (SI, ``model`` order).

    Parameters
    ----------
    model : SystemModel
        The model.
    topology : IehecTopology
        Its IEHEC roles.
    x : numpy.ndarray
        State (SI, ``model`` order).
    params : numpy.ndarray
        Parameter vector.

    Returns
    -------
    dict
        Cylinder name -> piston position [m].
    """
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
    model : SystemModel
        The optimiser model.
    params : numpy.ndarray
        Its parameter vector.
    nominal : numpy.ndarray
        State scaling (``x = z * nominal``).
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
    slot_lower, slot_upper : ndarray (nx, N)
        State bounds per slot (``state_lower`` / ``state_upper`` with the stroke margins and the
        joint limits); None: those of every slot.
    limit_names : tuple of str
        Derived path signals bounded from above (:data:`TIP_SPEED`).
    limit_upper : ndarray
        Their upper bounds.
    expressions : dict
        Their expressions.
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
    slot_lower: np.ndarray | None = None
    slot_upper: np.ndarray | None = None
    limit_names: tuple[str, ...] = ()
    limit_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    expressions: dict = field(default_factory=dict, repr=False)

    def function(self, names: tuple[str, ...]) -> ca.Function:
        """``F(z) -> values`` of some signals at the scaled state ``z`` (built once per name tuple).

        Parameters
        ----------
        names : tuple of str
            Signal names.

        Returns
        -------
        casadi.Function
            ``F(z)`` of the signals at the scaled state ``z``.
        """
        key = tuple(names)
        if key not in self._functions:
            self._functions[key] = signal_function(self.model, key, self.params, self.nominal, self.expressions)
        return self._functions[key]

    def slot_bounds(self, n_slots: int) -> tuple[np.ndarray, np.ndarray]:
        """State bounds per slot (SI).

        Parameters
        ----------
        n_slots : int
            Number of slots.

        Returns
        -------
        tuple of ndarray
            Lower and upper bounds, shape (nx, n_slots) each.
        """
        if self.slot_lower is None:
            return (np.repeat(self.state_lower[:, None], n_slots, 1), np.repeat(self.state_upper[:, None], n_slots, 1))
        return self.slot_lower, self.slot_upper

    @property
    def limits(self) -> ca.Function:
        """``F(z) -> values`` of :attr:`limit_names`."""
        return self.function(self.limit_names)

    @property
    def outputs(self) -> ca.Function:
        """``F(z) -> values`` of :attr:`output_names`."""
        return self.function(self.output_names)

    @property
    def output_targets(self) -> tuple[TargetPoint, ...]:
        """The targets whose position is an output (constraint rows)."""
        return tuple(tp for tp in self.targets if tp.state is None)

    def values(self, names: tuple[str, ...], X: np.ndarray) -> np.ndarray:
        """Signal values along a trajectory ``X`` (SI states, one row per point): shape (points, signals).

        Parameters
        ----------
        names : tuple of str
            Signal names.
        X : numpy.ndarray
            SI states, one row per point.

        Returns
        -------
        numpy.ndarray
            Shape (points, signals).
        """
        X = np.atleast_2d(np.asarray(X, float))
        F = self.function(tuple(names)).map(X.shape[0])
        return np.asarray(F((X / self.nominal).T), float).reshape(len(names), X.shape[0]).T


def path_constraints(model: SystemModel, topology: IehecTopology, problem: OcpProblem, params: np.ndarray,
                     p_max: float) -> PathConstraints:
    """The bounds of ``problem`` on ``model``: pressures, piston speeds, shaft speed, targets.

    Every main pressure in ``[p_min, p_max]`` (the reliefs stay closed), ``|piston speed| <= v_max``, ``|omega| <=
    n_max``, each target within its tolerance.  ``topology`` must be evaluated at ``params`` (its ``n_max``).

    Parameters
    ----------
    model : SystemModel
        The optimiser model.
    topology : IehecTopology
        Its IEHEC roles, evaluated at ``params``.
    problem : OcpProblem
        The constraints and targets.
    params : numpy.ndarray
        Parameter vector.
    p_max : float
        Upper pressure bound [Pa].

    Returns
    -------
    PathConstraints
        The bounds and target points.
    """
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
    slot_lb, slot_ub = _slot_bounds(model, topology, problem, params, lb, ub)
    limits, upper, expressions = [], [], {}
    if problem.tip_speed_max is not None:
        try:
            expressions[TIP_SPEED] = tip_speed_expression(model)
        except KeyError:
            raise ProblemError(f"{problem.source}: [constraints] tip_speed_max: the model {model.name} has no tip "
                               "(outputs load.tip_x, load.tip_y)") from None
        limits.append(TIP_SPEED)
        upper.append(problem.tip_speed_max ** 2)
    return PathConstraints(model, np.asarray(params, float), np.asarray(model.state_nominal, float), p_max,
                           tuple(nodes), lb, ub, tuple(outs), np.full(n_out, -problem.v_max),
                           np.full(n_out, problem.v_max), tuple(targets), slot_lower=slot_lb, slot_upper=slot_ub,
                           limit_names=tuple(limits), limit_upper=np.array(upper, float), expressions=expressions)


def _position_bound(model: SystemModel, params: np.ndarray, slot: str, lo: float,
                    hi: float) -> tuple[str, float, float]:
    """The load's position state of a slot and its bounds for strokes in ``[lo, hi]`` (monotone map)."""
    load = model.topology.load
    a = load.slot_state_values(model.param_names, params, slot, lo, 0.0)
    b = load.slot_state_values(model.param_names, params, slot, hi, 0.0)
    name = load.slot(slot).position_state
    return name, min(a[name], b[name]), max(a[name], b[name])


def _slot_bounds(model: SystemModel, topology: IehecTopology, problem: OcpProblem, params: np.ndarray,
                 lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per-slot state bounds with the stroke margins (from each cylinder's first target on) and joint limits."""
    if not problem.stroke_margin and not problem.joint_limits:
        return None, None
    N = problem.n_slots
    slot_lb, slot_ub = np.repeat(lb[:, None], N, 1), np.repeat(ub[:, None], N, 1)
    names = {c.name for c in topology.cylinders}
    for cyl, (lo, hi) in problem.joint_limits.items():
        if cyl not in names:
            raise ProblemError(f"{problem.source}: [constraints.joint_limits_deg] {cyl}: no such cylinder; "
                               f"cylinders: {sorted(names)}")
        state = model.topology.load.slot(topology.cylinder(cyl).slot).position_state
        if model.units.get(state) != "rad":
            raise ProblemError(f"{problem.source}: [constraints.joint_limits_deg] {cyl}: its load state {state} is "
                               f"not a joint angle (unit {model.units.get(state)!r}); use stroke_margin_mm")
        k = model.state(state)
        slot_lb[k] = np.maximum(slot_lb[k], lo)
        slot_ub[k] = np.minimum(slot_ub[k], hi)
    if problem.stroke_margin > 0:
        for c in topology.cylinders:
            first = min((t.time for t in problem.targets if t.cylinder == c.name), default=None)
            if first is None:
                continue
            state, lo, hi = _position_bound(model, params, c.slot, problem.stroke_margin,
                                            c.stroke - problem.stroke_margin)
            k = model.state(state)
            after = np.arange(N) >= int(round(first / problem.slot))
            slot_lb[k, after] = np.maximum(slot_lb[k, after], lo)
            slot_ub[k, after] = np.minimum(slot_ub[k, after], hi)
    return slot_lb, slot_ub
