"""The typed description of a built circuit: its netlist and the roles of its parts.

:meth:`~iehec_ocp.model.netlist.Circuit.build` puts a :class:`Topology` into
every :class:`~iehec_ocp.model.system.SystemModel` it builds, so that a circuit
written in Python and one read from a model file are described alike, and
consumers (controllers, trim, the energy account, the optimiser) need no hand
configuration:

* the netlist (:class:`ComponentInfo` per component, the pressure nodes);
* the mechanical load and, per cylinder slot, the states that carry its
  motion (:class:`LoadInfo`, :class:`SlotInfo`);
* the cylinders with their chambers, areas and position / velocity signals
  (:class:`CylinderInfo`);
* the IEHEC drive (:class:`IehecTopology`): the pump, its lines, which on/off
  valves serve which cylinder port and which chamber line 1 feeds (the port
  reversal of the tilt cylinder, thesis section 3.1);
* the 4/3 proportional valves of a valve-controlled circuit
  (:class:`ProportionalRole`);
* the relief and charge circuit (:class:`HydraulicLayout`);
* the electric drive's efficiencies for the physical bound (:class:`Drive`).

Every number in it (areas, displacement, efficiencies, n_max, relief
settings, valve ratings) is a CasADi expression of the parameter vector ``p``
(:attr:`Topology.p`), never a copy of a file value; :meth:`Topology.at`
evaluates the whole description at a parameter vector.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "CylinderRole",
    "IehecTopology",
    "ProportionalRole",
    "HydraulicLayout",
    "Drive",
    "Topology",
    "iehec_topology",
    "proportional_roles",
]

from iehec_ocp.model.netlist_info import ComponentInfo, CylinderInfo, LoadInfo, Number


@dataclass(frozen=True)
class CylinderRole:
    """How one cylinder hangs on the IEHEC lines.

    Attributes
    ----------
    name : str
        Cylinder component name.
    valves : tuple of str
        Its on/off valves, in netlist order.
    valves_A, valves_B : tuple of str
        The valves of each chamber.
    sign : int
        +1 when line 1 feeds the piston chamber (positive pumping extends
        the cylinder), -1 when it feeds the rod chamber (ports reversed).
    area_line1, area_line2 : Number
        Areas of the chambers on line 1 and line 2 [m^2].
    area_piston, area_rod, stroke : Number
        Piston and annulus areas [m^2], stroke [m].
    position, velocity : str
        Signal names of the piston position and velocity.
    position_state, velocity_state : str
        States carrying the motion (see :class:`SlotInfo`).
    chamber_A, chamber_B : str
        Chamber nodes.
    slot : str
        Load slot.
    """

    name: str
    valves: tuple[str, ...]
    valves_A: tuple[str, ...]
    valves_B: tuple[str, ...]
    sign: int
    area_line1: Number
    area_line2: Number
    area_piston: Number
    area_rod: Number
    stroke: Number
    position: str
    velocity: str
    position_state: str
    velocity_state: str
    chamber_A: str
    chamber_B: str
    slot: str


@dataclass(frozen=True)
class IehecTopology:
    """The IEHEC drive: pump, lines, the cylinders it serves and their valves.

    Attributes
    ----------
    pump : str
        The ``iehec`` component.
    line1, line2 : str
        Nodes at pump port 1 (``b``) and port 2 (``a``).
    radian_volume : Number
        Displacement per radian ``V_p`` [m^3/rad] (Eq. 3.2).
    eta_vol, eta_pump, eta_regen : Number
        Volumetric efficiency (Eq. 3.2) and the electric <-> hydraulic
        efficiencies (0.90 / 0.86 rule, spec section 1).
    n_max : Number
        Speed limit [rad/s].
    tau : Number
        Speed time constant [s] (Eq. 3.1).
    u_max : Number
        Signal of a fully open on/off valve [V].
    cylinders : tuple of CylinderRole
        In netlist order (mode ``k`` selects cylinder ``k``, 1-based).
    """

    pump: str
    line1: str
    line2: str
    radian_volume: Number
    eta_vol: Number
    eta_pump: Number
    eta_regen: Number
    n_max: Number
    tau: Number
    u_max: Number
    cylinders: tuple[CylinderRole, ...]

    def cylinder(self, name: str) -> CylinderRole:
        """The role of a cylinder by name.

        Parameters
        ----------
        name : str
            Cylinder name, e.g. ``"lift"``.

        Returns
        -------
        CylinderRole
            Its ports, valves and orientation in the IEHEC drive.
        """
        for c in self.cylinders:
            if c.name == name:
                return c
        raise KeyError(f"no cylinder {name!r}; cylinders are {[c.name for c in self.cylinders]}")

    @property
    def names(self) -> tuple[str, ...]:
        """Cylinder names in netlist order (mode k+1 selects cylinder k)."""
        return tuple(c.name for c in self.cylinders)

    @property
    def valve_inputs(self) -> tuple[str, ...]:
        """Input names of every on/off valve command."""
        return tuple(f"{v}.U_in" for c in self.cylinders for v in c.valves)

    @property
    def flow_per_radian(self) -> Number:
        """Delivered flow per unit shaft speed ``V_p eta_vol`` [m^3/rad] (Eq. 3.2)."""
        return self.radian_volume * self.eta_vol


@dataclass(frozen=True)
class ProportionalRole:
    """A 4/3 proportional valve and the cylinder it drives (positive signal extends it).

    Attributes
    ----------
    valve, cylinder : str
    u_max : Number
        Signal at full opening [V].
    velocity_gain : Number
        Signal per piston speed at the nominal flow, ``u_max A_A / Q_N`` [V s/m]
        (Eq. 2.13 at the nominal drop).
    """

    valve: str
    cylinder: str
    u_max: Number
    velocity_gain: Number


@dataclass(frozen=True)
class HydraulicLayout:
    """Relief and charge circuit of a netlist.

    Attributes
    ----------
    charge_nodes : tuple of str
        Nodes on the charge (low-pressure) circuit: fed by a boost pump or
        carrying an accumulator.
    main_reliefs, charge_reliefs : tuple of str
        Relief valves outside / on the charge circuit.
    relief_lines : tuple of str
        Nodes fed only through check valves and drained only by relief valves
        (the shuttle line to the main relief).
    relief_setting : Number
        Lowest cracking pressure of the main reliefs [Pa] (``inf`` if none).
    charge_pressure : Number
        Lowest cracking pressure of the charge reliefs [Pa] (``nan`` if none).
    relief_line_setting : Mapping
        Relief line -> lowest cracking pressure of the reliefs draining it [Pa].
    """

    charge_nodes: tuple[str, ...]
    main_reliefs: tuple[str, ...]
    charge_reliefs: tuple[str, ...]
    relief_lines: tuple[str, ...]
    relief_setting: Number
    charge_pressure: Number
    relief_line_setting: Mapping[str, Number] = field(default_factory=dict)


@dataclass(frozen=True)
class Drive:
    """The main electric machine: the efficiencies of the physical bound.

    Attributes
    ----------
    component : str
        The pump component (IEHEC or supply pump).
    eta_pump : Number
        Electric -> hydraulic efficiency when pumping.
    eta_regen : Number
        Hydraulic -> electric efficiency when regenerating (0: cannot).
    """

    component: str
    eta_pump: Number
    eta_regen: Number


@dataclass(frozen=True, eq=False)
class Topology:
    """The netlist of a built circuit and the roles of its parts (see the module docstring).

    Attributes
    ----------
    components : tuple of ComponentInfo
    nodes : tuple of str
        Pressure nodes with a state (the tank excluded).
    cylinders : tuple of CylinderInfo
    load : LoadInfo or None
    hydraulics : HydraulicLayout
    iehec : IehecTopology or None
        The IEHEC drive, when the circuit has exactly one ``iehec`` pump
        serving cylinders through on/off valves.
    proportional : tuple of ProportionalRole
        The 4/3 valves driving cylinders (valve-controlled circuits).
    drive : Drive or None
    p : casadi.SX
        The parameter vector every number is an expression of.
    numeric : bool
        True for a topology evaluated at a parameter vector (:meth:`at`).
    iehec_problem : str
        Why the circuit is not an IEHEC circuit (empty when :attr:`iehec` is set), for error messages.
    input_ranges : Mapping
        Component input name (e.g. ``"sv_1A_1.U_in"``) -> its physical range
        ``(lower, upper)`` (``-inf`` / ``inf`` when unbounded), e.g. ``(0, u_max)``
        for an on/off valve command.
    """

    components: tuple[ComponentInfo, ...]
    nodes: tuple[str, ...]
    cylinders: tuple[CylinderInfo, ...]
    load: LoadInfo | None
    hydraulics: HydraulicLayout
    iehec: IehecTopology | None
    proportional: tuple[ProportionalRole, ...]
    drive: Drive | None
    p: Any = field(repr=False)
    numeric: bool = False
    iehec_problem: str = ""
    input_ranges: Mapping[str, tuple[Number, Number]] = field(default_factory=dict)

    # -- lookup ----------------------------------------------------------------
    def of_kind(self, kind: str) -> tuple[ComponentInfo, ...]:
        """Components of one kind, in netlist order.

        Parameters
        ----------
        kind : str
            Component kind, e.g. ``"on_off_valve"``.

        Returns
        -------
        tuple of ComponentInfo
            The matching components (possibly none).
        """
        return tuple(c for c in self.components if c.kind == kind)

    def component(self, name: str) -> ComponentInfo:
        """A component by name.

        Parameters
        ----------
        name : str
            Component name.

        Returns
        -------
        ComponentInfo
            Its kind, ports and parameters.
        """
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"no component {name!r}; components are {[c.name for c in self.components]}")

    def cylinder(self, name: str) -> CylinderInfo:
        """A cylinder by name (``ValueError`` naming the cylinders).

        Parameters
        ----------
        name : str
            Cylinder name.

        Returns
        -------
        CylinderInfo
            Its ports, areas, stroke and the states that carry its motion.
        """
        for c in self.cylinders:
            if c.name == name:
                return c
        raise ValueError(f"no cylinder {name!r}; cylinders are {[c.name for c in self.cylinders]}")

    @property
    def slots(self) -> tuple[str, ...]:
        """Names of the load's cylinder slots."""
        return tuple(s.name for s in self.load.slots) if self.load is not None else ()

    # -- numbers ------------------------------------------------------------------
    def at(self, p: np.ndarray | Sequence[float]) -> Topology:
        """The same description with every number evaluated at the parameter vector ``p``.

        Parameters
        ----------
        p : numpy.ndarray or sequence of float
            Parameter vector (SI), length ``system.np``.

        Returns
        -------
        Topology
            A numeric topology: every expression replaced by its float value at ``p``.
        """
        if self.numeric:
            raise ValueError("this topology is already evaluated at a parameter vector")
        values = iter(np.asarray(self._values_function(np.asarray(p, float)), float).ravel()) \
            if self._n_leaves else iter(())
        return dataclasses.replace(_rebuild(self, values), numeric=True)

    @property
    def _n_leaves(self) -> int:
        return len(_leaves(self))

    @property
    def _values_function(self) -> ca.Function:
        cached = self.__dict__.get("_values_fn")
        if cached is None:
            leaves = [ca.SX(v) for v in _leaves(self)]
            cached = ca.Function("topology_values", [self.p], [ca.vertcat(*leaves)])
            self.__dict__["_values_fn"] = cached
        return cached


# ---------------------------------------------------------------------------
# symbolic leaves of the description
# ---------------------------------------------------------------------------
_SKIP = {"p", "recipe", "components"}


def _children(obj: Any) -> Iterator[tuple[str, Any]]:
    for f in dataclasses.fields(obj):
        if f.name not in _SKIP:
            yield f.name, getattr(obj, f.name)


def _leaves(obj: Any) -> list[Any]:
    """Every CasADi expression of a (nested) description, in a fixed order."""
    if isinstance(obj, ca.SX | ca.DM):
        return [obj]
    if dataclasses.is_dataclass(obj):
        return [leaf for _, c in _children(obj) for leaf in _leaves(c)]
    if isinstance(obj, tuple):
        return [leaf for c in obj for leaf in _leaves(c)]
    if isinstance(obj, Mapping):
        return [leaf for c in obj.values() for leaf in _leaves(c)]
    return []


def _rebuild(obj: Any, values: Iterator[float]) -> Any:
    """``obj`` with its expressions (in :func:`_leaves` order) replaced by ``values``."""
    if isinstance(obj, ca.SX | ca.DM):
        return float(next(values))
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(obj, **{k: _rebuild(c, values) for k, c in _children(obj)})
    if isinstance(obj, tuple):
        return tuple(_rebuild(c, values) for c in obj)
    if isinstance(obj, Mapping):
        return {k: _rebuild(c, values) for k, c in obj.items()}
    return obj


# ---------------------------------------------------------------------------
# accessors
# ---------------------------------------------------------------------------
def _topology_of(system: Any) -> Topology:
    topo = getattr(system, "topology", None)
    if topo is None:
        raise ValueError(f"{system.name}: the model carries no circuit topology (build it with "
                         "iehec_ocp.Circuit(...).build() or load a model file)")
    return topo


def iehec_topology(system: Any, params: Mapping[str, float] | np.ndarray | None = None, *,
                   symbolic: bool = False) -> IehecTopology:
    """The IEHEC drive of a model: pump, lines, valves and cylinder orientation.

    Parameters
    ----------
    system : SystemModel
        A circuit with one ``iehec`` pump (or a closed loop built on one).
    params : mapping or array_like, optional
        Parameter overrides by name, or a whole parameter vector: the numbers
        are evaluated there (default: the model's parameters ``p0``).
    symbolic : bool
        Return the numbers as CasADi expressions of ``system.p`` instead (to
        build controllers whose feed-forward follows the parameters).

    Returns
    -------
    IehecTopology
        The pump, its lines, the on/off valves per cylinder port and the drive's numbers (areas, displacement,
        efficiencies, ``n_max``).

    Raises
    ------
    ValueError
        If the circuit has no (or more than one) ``iehec`` component, or a
        cylinder has no on/off valves.
    """
    topo = _topology_of(system)
    if topo.iehec is None:
        raise ValueError(f"{system.name}: {topo.iehec_problem or 'not an IEHEC circuit'}")
    if symbolic:
        return topo.iehec
    p = system.params_with(params) if params is None or isinstance(params, Mapping) else np.asarray(params, float)
    return topo.at(p).iehec


def proportional_roles(system: Any, params: Mapping[str, float] | np.ndarray | None = None, *,
                       symbolic: bool = False) -> tuple[ProportionalRole, ...]:
    """The 4/3 proportional valves of a valve-controlled circuit and their cylinders.

    Parameters
    ----------
    system : SystemModel
        A valve-controlled circuit (or a closed loop built on one).
    params : mapping or numpy.ndarray, optional
        Parameter overrides by name, or a whole parameter vector: the numbers are evaluated there (default: ``p0``).
    symbolic : bool, optional
        Return the numbers as CasADi expressions of ``system.p`` instead.

    Returns
    -------
    tuple of ProportionalRole
        One role per 4/3 valve: the valve, its cylinder and the ports it meters.

    Raises
    ------
    ValueError
        If no 4/3 proportional valve drives a cylinder.
    """
    topo = _topology_of(system)
    if not topo.proportional:
        raise ValueError(f"{system.name}: no 4/3 proportional valve drives a cylinder")
    if symbolic:
        return topo.proportional
    p = system.params_with(params) if params is None or isinstance(params, Mapping) else np.asarray(params, float)
    return topo.at(p).proportional
