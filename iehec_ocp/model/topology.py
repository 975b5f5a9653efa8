"""Roles of the parts of a built circuit (placeholder: moved from control; rewritten next)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from iehec_ocp.components.actuators import cylinder_areas
from iehec_ocp.model.system import SystemModel

__all__ = ["CylinderRole", "IehecTopology", "iehec_topology"]


@dataclass(frozen=True)
class CylinderRole:
    """How one cylinder hangs on the IEHEC lines.

    Attributes
    ----------
    name : str
        Cylinder component (and mechanical slot) name.
    valves : tuple of str
        On/off valves connecting its chambers to lines 1 and 2.
    sign : int
        +1 when line 1 feeds the piston chamber (positive pumping extends
        the cylinder), -1 when it feeds the rod chamber (ports reversed).
    area_line1 : float
        Area of the chamber on line 1 [m^2] (sets the pump flow per m/s).
    area_piston, area_rod : float
        Piston and annulus areas [m^2].
    stroke : float
        Stroke [m].
    """

    name: str
    valves: tuple[str, ...]
    sign: int
    area_line1: float
    area_piston: float
    area_rod: float
    stroke: float


@dataclass(frozen=True)
class IehecTopology:
    """The roles of the parts of an IEHEC circuit, found from its netlist."""

    pump: str
    line1: str
    line2: str
    radian_volume: float
    eta_vol: float
    n_max: float
    u_max: float
    cylinders: tuple[CylinderRole, ...]

    def cylinder(self, name: str) -> CylinderRole:
        """The role of a cylinder by name."""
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


def iehec_topology(system: SystemModel) -> IehecTopology:
    """Identify pump, lines, valves and cylinder orientation of an IEHEC circuit.

    Raises
    ------
    ValueError
        If the circuit has no ``iehec`` component or a cylinder has no valves.
    """
    comps = system.metadata.get("components", {})
    values = system.metadata.get("values", {})
    pumps = [n for n, c in comps.items() if c["kind"] == "iehec"]
    if len(pumps) != 1:
        raise ValueError(f"{system.name}: expected one 'iehec' component, found {pumps}")
    pump = pumps[0]
    line1, line2 = comps[pump]["ports"]["b"], comps[pump]["ports"]["a"]
    pv = values[pump]
    valves = {n: c["ports"] for n, c in comps.items() if c["kind"] == "onoff_valve"}
    roles = []
    u_max = None
    for name, c in comps.items():
        if c["kind"] != "cylinder":
            continue
        chamber_a, chamber_b = c["ports"]["A"], c["ports"]["B"]
        mine = tuple(v for v, ports in valves.items()
                     if {ports["a"], ports["b"]} & {chamber_a, chamber_b})
        if not mine:
            raise ValueError(f"{system.name}: cylinder {name!r} has no on/off valves")
        feeds_a = any({valves[v]["a"], valves[v]["b"]} == {line1, chamber_a} for v in mine)
        a_a, a_b = cylinder_areas(values[name]["bore"], values[name]["rod"])
        roles.append(CylinderRole(name, mine, 1 if feeds_a else -1, a_a if feeds_a else a_b,
                                  a_a, a_b, values[name]["stroke"]))
        u_max = values[mine[0]]["u_max"]
    return IehecTopology(pump, line1, line2, pv["displacement"] / (2 * math.pi), pv["eta_vol"],
                         pv["n_max"], float(u_max), tuple(roles))
