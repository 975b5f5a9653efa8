"""Mechanical loads driven by the circuit's cylinders.

A mechanical load owns the mechanical states.  It tells each cylinder (by
its *slot* name) the stroke position ``x`` [m, 0 = fully retracted] and
velocity ``v`` [m/s] as expressions of its states (:meth:`kinematics`), and
takes the cylinder forces [N, positive pushes the rod out] to form its
equations of motion (:meth:`dynamics`).  The mass-load variant of the thesis
(section 7.1) is :class:`iehec_ocp.loads.mass.MassLoad`; the crane (chapter
4) is :class:`iehec_ocp.loads.crane.load.CraneLoad`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from iehec_ocp.model.component import InputSpec, ParamSpec, StateSpec

__all__ = ["MechanicalLoad", "MechanicsEquations", "GRAVITY"]

#: Standard gravity [m/s^2].
GRAVITY = 9.81


@dataclass
class MechanicsEquations:
    """Equations of a mechanical load.

    Attributes
    ----------
    derivatives : dict
        State name -> time derivative.
    outputs : dict
        Local output name -> expression.
    kinetic : expression
        Kinetic energy [J].
    potential : expression
        Gravitational potential energy [J] (zero at the initial pose is not
        required; only differences are used).
    external_power : expression
        Power delivered to the load by external inputs [W].
    mass_matrix : expression or None
        The mass matrix ``M(q)`` (n x n) of Lagrange's equations ``M(q) qdd = Q``, when the
        load's rate derivatives are ``solve(M, Q)``: the implicit form for the optimiser.
    generalized_forces : dict
        Rate-state name -> the entry of ``Q`` of its row of ``mass_matrix`` (in row order), so that
        ``derivatives[rate] = solve(M, Q)``.
    """

    derivatives: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    kinetic: Any = 0.0
    potential: Any = 0.0
    external_power: Any = 0.0
    mass_matrix: Any = None
    generalized_forces: dict[str, Any] = field(default_factory=dict)


class MechanicalLoad:
    """Base class of mechanical loads.

    Parameters
    ----------
    slots : list of str
        Names of the cylinder slots the load offers (e.g. ``["lift", "tilt"]``).
    options : dict, optional
        Non-numeric options from the model file.

    Notes
    -----
    Parameter keys are ``"<slot>.<key>"`` for :attr:`slot_params` and
    ``"<key>"`` for :attr:`global_params`; the symbols a method sees in
    ``p`` use the SI names (unit suffix removed).
    """

    kind: ClassVar[str] = ""
    slot_params: ClassVar[tuple[ParamSpec, ...]] = ()
    global_params: ClassVar[tuple[ParamSpec, ...]] = ()
    #: Integrator tolerances measured to be converged for this load (benchmarks/tolerance_study.py,
    #: README): relative, and absolute on the states scaled by their nominal magnitudes (1e-6 of
    #: 100 bar, 0.1 m, 0.1 m/s ...).  The absolute one matters most: near an end stop or a
    #: cavitating line the states are near zero and the relative tolerance controls nothing.
    recommended_rtol: ClassVar[float] = 3e-5
    recommended_atol: ClassVar[float] = 1e-6

    def __init__(self, slots: list[str], options: dict | None = None):
        self.slots = list(slots)
        self.options = dict(options or {})

    def parameter_specs(self) -> tuple[ParamSpec, ...]:
        """All parameters with their full keys.

        Returns
        -------
        tuple of ParamSpec
            The load's parameters, keys prefixed as they appear in the model file.
        """
        specs = list(self.global_params)
        for slot in self.slots:
            for s in self.slot_params:
                specs.append(ParamSpec(f"{slot}.{s.key}", s.description, s.check, s.si_unit,
                                       s.optional, s.default))
        return tuple(specs)

    def states(self) -> tuple[StateSpec, ...]:
        """Mechanical states."""
        raise NotImplementedError

    def inputs(self) -> tuple[InputSpec, ...]:
        """External inputs (forces).

        Returns
        -------
        tuple of InputSpec
            External inputs (forces [N]); none by default.
        """
        return ()

    def kinematics(self, p: dict, x: dict) -> dict[str, tuple[Any, Any]]:
        """Slot -> (stroke position [m], stroke velocity [m/s]).

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key.
        x : dict
            The load's state symbols by local name.

        Returns
        -------
        dict
            Slot -> (stroke position [m], stroke velocity [m/s]) as expressions.
        """
        raise NotImplementedError

    def dynamics(self, p: dict, x: dict, u: dict, forces: dict) -> MechanicsEquations:
        """Equations of motion under the cylinder forces ``forces[slot]`` [N].

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key.
        x : dict
            The load's state symbols by local name.
        u : dict
            The load's input symbols by local name.
        forces : dict
            Slot -> cylinder force on it [N] (positive extends).

        Returns
        -------
        MechanicsEquations
            State derivatives and outputs of the load.
        """
        raise NotImplementedError

    def initial_state(self, values: dict[str, float]) -> dict[str, float]:
        """Initial state from the SI parameter values (keys as in ``p``).

        Parameters
        ----------
        values : dict
            SI parameter values of the load by key.

        Returns
        -------
        dict
            Local state name -> initial value.
        """
        raise NotImplementedError

    def payload_parameter(self, slot: str) -> str | None:
        """SI key (without the ``load.`` prefix) of the load mass acting on a slot, if any.

        Parameters
        ----------
        slot : str
            Mechanical slot (cylinder) name.

        Returns
        -------
        str or None
            The key, or None when no load mass acts on the slot.
        """
        return None

    def gravity_output(self, slot: str) -> str | None:
        """Local output name (without ``load.``) of the gravity force on a slot's rod [N], if any.

        Parameters
        ----------
        slot : str
            Mechanical slot (cylinder) name.

        Returns
        -------
        str or None
            The output name, or None when the load has no gravity force on the slot.
        """
        return None

    def force_input(self, slot: str) -> str | None:
        """Input name of an external force along a slot's rod [N] (+ pushes it out), if any.

        Parameters
        ----------
        slot : str
            Mechanical slot (cylinder) name.

        Returns
        -------
        str or None
            The input name, or None when the load has no external force on the slot.
        """
        return None

    def slot_states(self, slot: str) -> tuple[str, str]:
        """Names of the (position-like, velocity-like) states that carry a slot's motion.

        Parameters
        ----------
        slot : str
            Mechanical slot (cylinder) name.

        Returns
        -------
        (str, str)
            Local names of the position-like and velocity-like states.
        """
        raise NotImplementedError

    def tip_strokes(self, values: dict[str, float], x: float, z: float) -> dict[str, float]:
        """Stroke positions [m] per slot that put the load's tip at ``(x, z)`` [m] in its plane.

        Parameters
        ----------
        values : dict
            The load's parameter values (SI, keys without the ``load.`` prefix).
        x, z : float
            The point [m] (the load's base frame, z up).

        Returns
        -------
        dict
            Slot -> stroke position [m].

        Raises
        ------
        ValueError
            The load has no tip, the point is out of reach, needs a singular pose or a stroke
            beyond an end (the message says which).
        """
        raise ValueError(f"the {self.kind or type(self).__name__} load has no tip: tip targets need a load "
                         "with a tip (the crane)")

    def slot_state_values(self, values: dict[str, float], slot: str, position: float,
                          velocity: float) -> dict[str, float]:
        """State values that put a slot's stroke at ``position`` [m] moving at ``velocity`` [m/s].

        Used to fix the mechanical states of an operating point (trim).

        Parameters
        ----------
        values : dict
            SI parameter values of the load by key (the geometry maps strokes to states).
        slot : str
            Mechanical slot (cylinder) name.
        position : float
            Stroke position [m] (0 = retracted).
        velocity : float
            Stroke velocity [m/s] (positive extends).

        Returns
        -------
        dict
            Local state name -> value.
        """
        raise NotImplementedError
