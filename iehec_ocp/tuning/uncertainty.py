"""Model uncertainty for robust tuning: groups of parameters scaled together by a factor in a range.

The groups a tuning spec can name are resolved from the model's topology (no parameter names are
hard-coded beyond the component kinds' own):

``beta_e``
    The effective bulk modulus ``fluid.beta_e`` (Eq. 2.5: oil, hoses and entrained air).
``volumes``
    The line and hose volumes: IEHEC lines 1 and 2 and every cylinder chamber's hose/dead volume
    (``<node>.volume``, Eq. 3.5-3.7).
``valve_tau``
    The time constants of the fast on/off valves (Eq. 3.3).
``shaft_tau``
    The IEHEC shaft's speed time constant (Eq. 3.1).
``friction``
    The cylinders' viscous damping and seal friction (Coulomb, static, viscous; Eq. 2.16).

Any other key containing a dot is one parameter by name (e.g. ``"boost.q"``).  The uncertainty
box is the product of the groups' factor ranges; its corners are all combinations of the range
ends (``2^n`` for ``n`` groups).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["GROUPS", "UncertainGroup", "UncertaintyBox", "group_parameters", "make_uncertainty"]

#: The named parameter groups (module docstring).
GROUPS = ("beta_e", "volumes", "valve_tau", "shaft_tau", "friction")

_FRICTION = ("damping", "coulomb_friction", "static_friction", "viscous_friction")


def group_parameters(system: SystemModel, group: str) -> tuple[str, ...]:
    """The parameter names of a named group (or the one parameter ``group`` names).

    Parameters
    ----------
    system : SystemModel
        The circuit model (its topology names the components).
    group : str
        One of :data:`GROUPS`, or a parameter name with a dot.

    Returns
    -------
    tuple of str
        The parameter names.

    Raises
    ------
    ValueError
        For an unknown group or a parameter the model does not have.
    """
    topo = iehec_topology(system, symbolic=True)
    if group == "beta_e":
        names = ["fluid.beta_e"]
    elif group == "volumes":
        nodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
        names = [f"{n}.volume" for n in nodes]
    elif group == "valve_tau":
        names = [f"{v}.tau" for c in topo.cylinders for v in c.valves]
    elif group == "shaft_tau":
        names = [f"{topo.pump}.tau"]
    elif group == "friction":
        names = [f"{c.name}.{k}" for c in topo.cylinders for k in _FRICTION]
    elif "." in group:
        names = [group]
    else:
        raise ValueError(f"unknown uncertainty group {group!r}; groups are {', '.join(GROUPS)} or a parameter name")
    names = [n for n in names if n in system.param_index] if group in GROUPS else names
    missing = [n for n in names if n not in system.param_index]
    if missing or not names:
        raise ValueError(f"{system.name}: uncertainty group {group!r}: no parameter {missing or names}")
    return tuple(names)


@dataclass(frozen=True)
class UncertainGroup:
    """Parameters scaled together by one factor in ``[low, high]``.

    Attributes
    ----------
    name : str
        Group name (one of :data:`GROUPS`) or the parameter's name.
    parameters : tuple of str
        The model parameters scaled by the group's factor.
    low, high : float
        Factor range on the nominal values [-], ``0 < low <= high``.
    """

    name: str
    parameters: tuple[str, ...]
    low: float
    high: float


@dataclass(frozen=True)
class UncertaintyBox:
    """The uncertain parameter groups and their nominal values.

    Attributes
    ----------
    groups : tuple of UncertainGroup
        The groups, in the order of a corner's factors.
    nominal : Mapping[str, float]
        Nominal value of every parameter of the groups.
    """

    groups: tuple[UncertainGroup, ...]
    nominal: Mapping[str, float]

    @property
    def names(self) -> tuple[str, ...]:
        """Group names, in the order of a corner's factors."""
        return tuple(g.name for g in self.groups)

    def corners(self) -> list[tuple[float, ...]]:
        """Every corner of the box (all combinations of the range ends), ``2^n`` factor tuples.

        Returns
        -------
        list of tuple of float
            One factor per group (in the order of :attr:`names`) per corner, ``2^n`` corners for
            ``n`` groups, the last group's factor varying fastest.
        """
        return [tuple(c) for c in itertools.product(*[(g.low, g.high) for g in self.groups])]

    def overrides(self, factors: Sequence[float]) -> dict[str, float]:
        """Parameter values at a factor tuple (empty tuple: no overrides, the nominal model).

        Parameters
        ----------
        factors : sequence of float
            One factor per group (e.g. a corner), or empty.

        Returns
        -------
        dict of str to float
            Parameter name -> nominal value times its group's factor (in the parameter's SI unit).

        Raises
        ------
        ValueError
            If the number of factors is neither 0 nor the number of groups.
        """
        if not len(factors):
            return {}
        if len(factors) != len(self.groups):
            raise ValueError(f"{len(factors)} factors for {len(self.groups)} uncertainty groups")
        return {n: self.nominal[n] * float(f) for g, f in zip(self.groups, factors, strict=True)
                for n in g.parameters}

    def describe_corner(self, factors: Sequence[float]) -> str:
        """``beta_e x0.5, volumes x1.5, ...`` (``nominal`` for the empty tuple).

        Parameters
        ----------
        factors : sequence of float
            One factor per group, or empty.

        Returns
        -------
        str
            The group names with their factors, or ``"nominal"``.
        """
        if not len(factors):
            return "nominal"
        return ", ".join(f"{g.name} x{f:g}" for g, f in zip(self.groups, factors, strict=True))

    def describe(self) -> str:
        """One line per group: range and parameters.

        Returns
        -------
        str
            A header with the numbers of groups and corners, then one line per group.
        """
        lines = [f"uncertainty: {len(self.groups)} groups, {2 ** len(self.groups)} corners"]
        for g in self.groups:
            lines.append(f"  {g.name}: x{g.low:g} .. x{g.high:g} on {', '.join(g.parameters)}")
        return "\n".join(lines)


def make_uncertainty(system: SystemModel, factors: Mapping[str, tuple[float, float]]) -> UncertaintyBox:
    """The uncertainty box of a model: group (or parameter) name -> factor range ``(low, high)``.

    Parameters
    ----------
    system : SystemModel
        The circuit model.
    factors : mapping
        Group (:data:`GROUPS`) or parameter name -> factor range ``(low, high)``.

    Returns
    -------
    UncertaintyBox
        The groups, their parameters and nominal values.

    Raises
    ------
    ValueError
        For an unknown group, or a range that is not ``0 < low <= high``.
    """
    groups = []
    for name, (lo, hi) in factors.items():
        if not 0.0 < float(lo) <= float(hi):
            raise ValueError(f"uncertainty {name!r}: factor range must satisfy 0 < low <= high, got [{lo}, {hi}]")
        groups.append(UncertainGroup(name, group_parameters(system, name), float(lo), float(hi)))
    p0 = np.asarray(system.p0, float)
    nominal = {n: float(p0[system.param(n)]) for g in groups for n in g.parameters}
    return UncertaintyBox(tuple(groups), nominal)
