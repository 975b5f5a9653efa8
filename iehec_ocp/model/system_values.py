"""Value vectors of a system model, by name: the :class:`SystemValues` mixin of the system model.

The :class:`~iehec_ocp.model.system.SystemModel` methods for parameter, input and state vectors
with some entries replaced by name, a state with cylinders placed at stroke positions, and all
outputs at one point.  The mixin uses only the model's public
attributes and name lookups (``p0``, ``u0``, ``x0``, ``param``, ``input``, ``state``, ``h``,
``output_names``, ``topology``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["SystemValues"]


class SystemValues:
    """Vectors of values by name, for a class with the attributes of :class:`~iehec_ocp.model.system.SystemModel`."""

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
