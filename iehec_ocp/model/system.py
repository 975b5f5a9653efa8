"""The frozen system model every consumer takes: named symbols and Functions.

A :class:`SystemModel` is what :func:`iehec_ocp.model.netlist.Circuit.build`
returns.  Simulation, linearisation, tuning and optimisation all use its
``casadi.Function`` objects ``f(x, u, p) -> xdot`` and ``h(x, u, p) -> y``
(or its symbolic expressions, to compose closed loops); none reads a
component's internals.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from iehec_ocp.model.topology import Topology

__all__ = ["SystemModel", "QUADRATURE_PREFIXES"]

#: Outputs whose names start with these prefixes are rates (power [W] or
#: volume flow [m^3/s]) that the simulator integrates exactly as quadratures.
QUADRATURE_PREFIXES = ("electric.", "loss.", "hydraulic.", "stored.", "mech.power.", "volume.")


def _index(names: Sequence[str]) -> dict[str, int]:
    return {n: i for i, n in enumerate(names)}


@dataclass(frozen=True, eq=False)
class SystemModel:
    """A continuous-time system ``xdot = f(x, u, p)``, ``y = h(x, u, p)``.

    Attributes
    ----------
    name : str
        Model name.
    x, u, p : casadi.SX
        Column vectors of state, input and parameter symbols.
    xdot, y : casadi.SX
        State derivatives and outputs as expressions of ``x, u, p``.
    state_names, input_names, param_names, output_names : tuple of str
        Names of the entries of ``x, u, p, y``.
    x0, u0, p0 : numpy.ndarray
        Default initial state, nominal inputs and parameter values (SI).
    state_nominal : numpy.ndarray
        Typical magnitude of each state (for scaling and tolerances).
    units : dict
        Unit of every state, input, parameter and output name (SI).
    metadata : dict
        Free-form provenance (source file, circuit description, closed-loop
        gains); no consumer reads the circuit's numbers from it.
    topology : Topology or None
        The typed netlist and the roles of its parts, every number an
        expression of ``p`` (:mod:`iehec_ocp.model.topology`).
    quantities : dict
        ``"<component>.<quantity>"`` -> expression of ``p`` that components
        declare for consumers (areas, radian volume, ratings).
    """

    name: str
    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX
    y: ca.SX
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    param_names: tuple[str, ...]
    output_names: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    p0: np.ndarray
    state_nominal: np.ndarray
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    topology: Topology | None = field(default=None, repr=False)
    quantities: Mapping[str, ca.SX] = field(default_factory=dict, repr=False)

    # -- CasADi functions (built once, cached) ------------------------------
    @cached_property
    def f(self) -> ca.Function:
        """``f(x, u, p) -> xdot`` as a ``casadi.Function``."""
        return ca.Function("f", [self.x, self.u, self.p], [self.xdot],
                           ["x", "u", "p"], ["xdot"])

    @cached_property
    def h(self) -> ca.Function:
        """``h(x, u, p) -> y`` (all named outputs) as a ``casadi.Function``."""
        return ca.Function("h", [self.x, self.u, self.p], [self.y], ["x", "u", "p"], ["y"])

    @cached_property
    def h_chunked(self) -> ca.Function:
        """``h`` mapped over 2048 columns (vectorised output evaluation)."""
        return self.h.map(2048, "serial")

    @cached_property
    def _output_functions(self) -> dict[tuple[tuple[str, ...], int], ca.Function]:
        return {}

    def output_function(self, names: Sequence[str], columns: int = 1) -> ca.Function:
        """``(x, u, p) -> y[names]``: some outputs only, as a ``casadi.Function`` (cached).

        Evaluating a few outputs this way costs a fraction of :attr:`h` (which computes all of
        them).  With ``columns > 1`` the function is mapped over that many samples at once
        (``x`` and ``u`` with ``columns`` columns, ``p`` shared).

        Parameters
        ----------
        names : sequence of str
            Output names to evaluate, in this order.
        columns : int, optional
            Number of samples evaluated per call (``casadi.Function.map``).

        Returns
        -------
        casadi.Function
            Function of ``(x, u, p)`` returning the selected outputs (one row each, ``columns`` columns).
        """
        key = (tuple(names), int(columns))
        fns = self._output_functions
        if key not in fns:
            if columns > 1:
                base = self.output_function(key[0])
                fns[key] = base.map(f"{base.name()}_map", "serial", key[1], [2], [])
            else:
                idx = [self.output(n) for n in key[0]]
                fns[key] = ca.Function("h_some", [self.x, self.u, self.p],
                                       [self.y[idx] if idx else ca.SX(0, 1)], ["x", "u", "p"], ["y"])
        return fns[key]

    @cached_property
    def jac_x(self) -> ca.Function:
        """Sparse state Jacobian ``df/dx (x, u, p)``."""
        return ca.Function("jac_x", [self.x, self.u, self.p],
                           [ca.jacobian(self.xdot, self.x)], ["x", "u", "p"], ["A"])

    @cached_property
    def quadrature_names(self) -> tuple[str, ...]:
        """Output names that are integrated as energies / volumes."""
        return tuple(n for n in self.output_names if n.startswith(QUADRATURE_PREFIXES))

    @cached_property
    def quadrature(self) -> ca.SX:
        """Expressions of :attr:`quadrature_names`."""
        idx = self.output_index
        return ca.vertcat(*[self.y[idx[n]] for n in self.quadrature_names])

    # -- name lookup --------------------------------------------------------
    @cached_property
    def state_index(self) -> dict[str, int]:
        """State name -> index."""
        return _index(self.state_names)

    @cached_property
    def input_index(self) -> dict[str, int]:
        """Input name -> index."""
        return _index(self.input_names)

    @cached_property
    def param_index(self) -> dict[str, int]:
        """Parameter name -> index."""
        return _index(self.param_names)

    @cached_property
    def output_index(self) -> dict[str, int]:
        """Output name -> index."""
        return _index(self.output_names)

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @property
    def n_params(self) -> int:
        """Number of parameters."""
        return len(self.param_names)

    def _lookup(self, kind: str, names: Mapping[str, int], name: str) -> int:
        try:
            return names[name]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(name, list(names), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"{self.name}: no {kind} named {name!r}{hint}") from None

    def state(self, name: str) -> int:
        """Index of a state by name (``KeyError`` with suggestions).

        Parameters
        ----------
        name : str
            State name, e.g. ``"lift.x"``.

        Returns
        -------
        int
            Position of the state in ``x``.
        """
        return self._lookup("state", self.state_index, name)

    def input(self, name: str) -> int:
        """Index of an input by name.

        Parameters
        ----------
        name : str
            Input name, e.g. ``"iehec.omega_ref"``.

        Returns
        -------
        int
            Position of the input in ``u``.
        """
        return self._lookup("input", self.input_index, name)

    def param(self, name: str) -> int:
        """Index of a parameter by name.

        Parameters
        ----------
        name : str
            Parameter name, e.g. ``"iehec.displacement"``.

        Returns
        -------
        int
            Position of the parameter in ``p``.
        """
        return self._lookup("parameter", self.param_index, name)

    def output(self, name: str) -> int:
        """Index of an output by name.

        Parameters
        ----------
        name : str
            Output name, e.g. ``"iehec.P_el"``.

        Returns
        -------
        int
            Position of the output in ``y``.
        """
        return self._lookup("output", self.output_index, name)

    def output_expr(self, name: str) -> ca.SX:
        """Symbolic expression of one output.

        Parameters
        ----------
        name : str
            Output name.

        Returns
        -------
        casadi.SX
            Expression of the output in ``x``, ``u`` and ``p``.
        """
        return self.y[self.output(name)]

    def state_expr(self, name: str) -> ca.SX:
        """Symbol of one state.

        Parameters
        ----------
        name : str
            State name.

        Returns
        -------
        casadi.SX
            The state's symbol in ``x``.
        """
        return self.x[self.state(name)]

    def signal(self, name: str) -> ca.SX:
        """A state's symbol, or else an output's expression, by name.

        Piston positions and velocities are states of a mass load but outputs
        (functions of the joint states) of the crane; consumers that only need
        the value use this.

        Parameters
        ----------
        name : str
            State or output name, e.g. ``"lift.x"``.

        Returns
        -------
        casadi.SX
            The state's symbol, or the output's expression in ``x``, ``u`` and ``p``.
        """
        if name in self.state_index:
            return self.x[self.state_index[name]]
        return self.output_expr(name)

    def initial_value(self, name: str) -> float:
        """Value of :meth:`signal` at the default initial state, inputs and parameters.

        Parameters
        ----------
        name : str
            State or output name.

        Returns
        -------
        float
            Its value at ``x0``, ``u0`` and ``p0`` (SI).
        """
        if name in self.state_index:
            return float(self.x0[self.state_index[name]])
        return float(self.evaluate_outputs(self.x0, self.u0)[name])

    def quantity(self, name: str) -> ca.SX:
        """A component quantity (``"lift.area_A"``, ``"iehec.radian_volume"``) as an expression of ``p``.

        Parameters
        ----------
        name : str
            Qualified quantity name, ``"<component>.<quantity>"``.

        Returns
        -------
        casadi.SX
            The quantity as an expression of ``p``.
        """
        try:
            return self.quantities[name]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(name, list(self.quantities), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"{self.name}: no quantity named {name!r}{hint}") from None

    def quantity_value(self, name: str, p: np.ndarray | Mapping[str, float] | None = None) -> float:
        """Value of :meth:`quantity` at a parameter vector (or overrides of ``p0``).

        Parameters
        ----------
        name : str
            Qualified quantity name, ``"<component>.<quantity>"``.
        p : numpy.ndarray or mapping, optional
            Parameter vector, or overrides of ``p0`` by name (default ``p0``).

        Returns
        -------
        float
            The quantity's value (SI).
        """
        pv = self.params_with(p) if p is None or isinstance(p, Mapping) else np.asarray(p, float)
        f = ca.Function("quantity", [self.p], [self.quantity(name)])
        return float(f(pv))

    def input_expr(self, name: str) -> ca.SX:
        """Symbol of one input.

        Parameters
        ----------
        name : str
            Input name.

        Returns
        -------
        casadi.SX
            The input's symbol in ``u``.
        """
        return self.u[self.input(name)]

    def param_expr(self, name: str) -> ca.SX:
        """Symbol of one parameter.

        Parameters
        ----------
        name : str
            Parameter name.

        Returns
        -------
        casadi.SX
            The parameter's symbol in ``p``.
        """
        return self.p[self.param(name)]

    # -- values ---------------------------------------------------------------
    def params_with(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Default parameter vector with some values replaced (SI, by name).

        Parameters
        ----------
        overrides : mapping, optional
            Parameter name -> SI value.

        Returns
        -------
        numpy.ndarray
            A copy of ``p0`` with the overrides applied.
        """
        p = self.p0.copy()
        for k, v in (overrides or {}).items():
            p[self.param(k)] = v
        return p

    def inputs_with(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Nominal input vector with some values replaced (SI, by name).

        Parameters
        ----------
        values : mapping, optional
            Input name -> SI value.

        Returns
        -------
        numpy.ndarray
            A copy of ``u0`` with the values applied.
        """
        u = self.u0.copy()
        for k, v in (values or {}).items():
            u[self.input(k)] = v
        return u

    def state_with(self, values: Mapping[str, float] | None = None,
                   base: np.ndarray | None = None) -> np.ndarray:
        """Initial (or ``base``) state vector with some values replaced.

        Parameters
        ----------
        values : mapping, optional
            State name -> SI value.
        base : numpy.ndarray, optional
            State vector to start from (default ``x0``).

        Returns
        -------
        numpy.ndarray
            A copy of ``base`` with the values applied.
        """
        x = (self.x0 if base is None else np.asarray(base, float)).copy()
        for k, v in (values or {}).items():
            x[self.state(k)] = v
        return x

    def state_with_positions(self, positions: Mapping[str, float], p: np.ndarray | Mapping[str, float] | None = None,
                             base: np.ndarray | None = None) -> np.ndarray:
        """Initial (or ``base``) state with cylinders placed at stroke positions [m], at rest.

        Parameters
        ----------
        positions : mapping
            Cylinder name -> stroke position [m] (0 = retracted); the load's
            states that carry each cylinder's motion are set (a mass load's
            piston position, the crane's joint angle).
        p : array_like or mapping, optional
            Parameter vector or overrides (the crane's geometry maps strokes to angles).
        base : array_like, optional
            State to start from (default :attr:`x0`).

        Returns
        -------
        numpy.ndarray
            A copy of ``base`` with the cylinders' load states set.
        """
        x = self.state_with(None, base)
        pv = self.params_with(p) if p is None or isinstance(p, Mapping) else np.asarray(p, float)
        topo = self.topology
        for name, pos in positions.items():
            cyl = topo.cylinder(name)
            if topo.load is None:
                raise ValueError(f"{self.name}: no mechanical load to place {name!r}")
            for s, v in topo.load.slot_state_values(self.param_names, pv, cyl.slot, float(pos), 0.0).items():
                x[self.state(s)] = v
        return x

    def evaluate_outputs(self, x, u, p=None) -> dict[str, float]:
        """All outputs at one point, as a name -> value dict.

        Parameters
        ----------
        x : array_like
            State vector (SI), length ``nx``.
        u : array_like
            Input vector (SI), length ``nu``.
        p : array_like, optional
            Parameter vector (default ``p0``).

        Returns
        -------
        dict
            Output name -> value (SI).
        """
        p = self.p0 if p is None else p
        y = np.asarray(self.h(x, u, p)).ravel()
        return dict(zip(self.output_names, y, strict=True))

    # -- composition ----------------------------------------------------------
    def extend(
        self,
        name: str,
        *,
        new_states: Iterable[tuple[str, ca.SX, ca.SX, float, float, str]] = (),
        new_inputs: Iterable[tuple[str, ca.SX, float, str]] = (),
        substitute_inputs: Mapping[str, ca.SX] | None = None,
        new_outputs: Mapping[str, tuple[ca.SX, str]] | None = None,
        metadata: Mapping | None = None,
    ) -> SystemModel:
        """Return a new model with extra states/inputs and some inputs replaced.

        This is how closed loops are formed symbolically: a controller's
        output expression replaces a plant input, its states and inputs are
        appended.

        Parameters
        ----------
        name : str
            Name of the new model.
        new_states : iterable of (name, symbol, rhs, x0, nominal, unit)
            Appended states with their derivative expressions.
        new_inputs : iterable of (name, symbol, u0, unit)
            Appended inputs.
        substitute_inputs : mapping
            Input name -> expression replacing it (the input is removed).
        new_outputs : mapping
            Output name -> (expression, unit), appended to the outputs.
        metadata : mapping
            Entries added to the metadata.

        Returns
        -------
        SystemModel
            The extended model (this one is unchanged).
        """
        substitute_inputs = dict(substitute_inputs or {})
        new_states = list(new_states)
        new_inputs = list(new_inputs)
        keep = [i for i, n in enumerate(self.input_names) if n not in substitute_inputs]
        for n in substitute_inputs:
            self.input(n)
        sub_syms = [self.u[self.input(n)] for n in substitute_inputs]
        sub_vals = list(substitute_inputs.values())
        xdot = self.xdot
        y = self.y
        extra_rhs = [s[2] for s in new_states]
        extra_out = [v[0] for v in (new_outputs or {}).values()]
        if sub_syms:
            res = ca.substitute([xdot, y, *extra_rhs, *extra_out], sub_syms, sub_vals)
            # substitute twice so that substitutions referring to other substituted
            # inputs resolve too
            res = ca.substitute(res, sub_syms, sub_vals)
            xdot, y = res[0], res[1]
            extra_rhs, extra_out = res[2:2 + len(extra_rhs)], res[2 + len(extra_rhs):]
        x = ca.vertcat(self.x, *[s[1] for s in new_states])
        u = ca.vertcat(*[self.u[i] for i in keep], *[s[1] for s in new_inputs])
        units = dict(self.units)
        units.update({s[0]: s[5] for s in new_states})
        units.update({s[0]: s[3] for s in new_inputs})
        units.update({k: v[1] for k, v in (new_outputs or {}).items()})
        meta = dict(self.metadata)
        meta.update(metadata or {})
        return SystemModel(
            name=name,
            x=x,
            u=u if u.numel() else ca.SX(0, 1),
            p=self.p,
            xdot=ca.vertcat(xdot, *extra_rhs),
            y=ca.vertcat(y, *extra_out),
            state_names=self.state_names + tuple(s[0] for s in new_states),
            input_names=tuple(self.input_names[i] for i in keep) + tuple(s[0] for s in new_inputs),
            param_names=self.param_names,
            output_names=self.output_names + tuple((new_outputs or {}).keys()),
            x0=np.concatenate([self.x0, [s[3] for s in new_states]]),
            u0=np.concatenate([self.u0[keep], [s[2] for s in new_inputs]]),
            p0=self.p0.copy(),
            state_nominal=np.concatenate([self.state_nominal, [s[4] for s in new_states]]),
            units=units,
            metadata=meta,
            topology=self.topology,
            quantities=self.quantities,
        )
