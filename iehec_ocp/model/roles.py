"""Inference of the roles of a netlist's parts (which component is the pump, which valves
serve which cylinder port, the relief and charge circuit, the drive): builds the
:class:`~iehec_ocp.model.topology.Topology` of :meth:`~iehec_ocp.model.netlist.Circuit.build`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from iehec_ocp.model.netlist_info import ComponentInfo, CylinderInfo, LoadInfo, SlotInfo
from iehec_ocp.model.topology import CylinderRole, Drive, HydraulicLayout, IehecTopology, ProportionalRole, Topology

__all__ = ["describe_circuit"]


# ---------------------------------------------------------------------------
# inference from the netlist
# ---------------------------------------------------------------------------
def describe_circuit(components: Sequence[ComponentInfo], nodes: Sequence[str], quantities: Mapping[str, Any],
                     load: LoadInfo | None, p: Any, *,
                     input_ranges: Mapping[str, tuple[Any, Any]] | None = None) -> Topology:
    """Infer the roles of a netlist's parts (see the module docstring).

    Parameters
    ----------
    components : sequence of ComponentInfo
        The netlist's components with their ports, kinds and parameter names.
    nodes : sequence of str
        Pressure nodes with a state.
    quantities : mapping
        ``"<component>.<quantity>"`` -> expression of ``p`` (what each
        component declares in ``Component.quantities``).
    load : LoadInfo or None
        The mechanical load, or None for a circuit without one.
    p : casadi.SX
        Parameter vector.
    input_ranges : mapping, optional
        Component input name -> (lower, upper), expressions of ``p`` (what each
        component declares in ``Component.input_ranges``).

    Returns
    -------
    Topology
        The netlist and the roles inferred for its parts.
    """
    comps = tuple(components)
    cylinders = tuple(_cylinder_info(c, quantities) for c in comps if c.kind == "cylinder")
    hydraulics = _hydraulic_layout(comps, nodes, quantities)
    iehec, problem = _iehec(comps, cylinders, quantities, load)
    return Topology(components=comps, nodes=tuple(nodes), cylinders=cylinders, load=load, hydraulics=hydraulics,
                    iehec=iehec, proportional=_proportional(comps, cylinders, quantities),
                    drive=_drive(comps, quantities), p=p, iehec_problem=problem,
                    input_ranges=dict(input_ranges or {}))


def _cylinder_info(c: ComponentInfo, q: Mapping[str, Any]) -> CylinderInfo:
    return CylinderInfo(c.name, c.slots.get("body", c.name), c.ports["A"], c.ports["B"], q[f"{c.name}.area_A"],
                        q[f"{c.name}.area_B"], q[f"{c.name}.stroke"], f"{c.name}.x", f"{c.name}.v",
                        q.get(f"{c.name}.endstop_stiffness"))


def _iehec(comps, cylinders, q, load) -> tuple[IehecTopology | None, str]:
    pumps = [c for c in comps if c.kind == "iehec"]
    if len(pumps) != 1:
        return None, f"expected one 'iehec' component, found {[c.name for c in pumps]}"
    pump = pumps[0]
    line1, line2 = pump.ports["b"], pump.ports["a"]
    valves = [c for c in comps if c.kind == "onoff_valve"]
    roles = []
    u_max = None
    for cyl in cylinders:
        ends = {cyl.chamber_A, cyl.chamber_B}
        mine = [v for v in valves if set(v.ports.values()) & ends]
        if not mine:
            return None, f"cylinder {cyl.name!r} has no on/off valves"
        v_a = tuple(v.name for v in mine if cyl.chamber_A in v.ports.values())
        v_b = tuple(v.name for v in mine if cyl.chamber_B in v.ports.values())
        feeds_a = any(set(v.ports.values()) == {line1, cyl.chamber_A} for v in mine)
        slot = load.slot(cyl.slot) if load is not None else SlotInfo(cyl.slot, cyl.position, cyl.velocity)
        a_1, a_2 = (cyl.area_A, cyl.area_B) if feeds_a else (cyl.area_B, cyl.area_A)
        roles.append(CylinderRole(cyl.name, tuple(v.name for v in mine), v_a, v_b, 1 if feeds_a else -1, a_1, a_2,
                                  cyl.area_A, cyl.area_B, cyl.stroke, cyl.position, cyl.velocity, slot.position_state,
                                  slot.velocity_state, cyl.chamber_A, cyl.chamber_B, cyl.slot))
        u_max = q[f"{mine[0].name}.u_max"]
    if not roles:
        return None, "the IEHEC serves no cylinder"
    n = pump.name
    return IehecTopology(n, line1, line2, q[f"{n}.radian_volume"], q[f"{n}.eta_vol"], q[f"{n}.eta_pump"],
                         q[f"{n}.eta_regen"], q[f"{n}.n_max"], q[f"{n}.tau"], u_max, tuple(roles)), ""


def _proportional(comps, cylinders, q) -> tuple[ProportionalRole, ...]:
    roles = []
    for v in comps:
        if v.kind != "prop_valve_4_3":
            continue
        for cyl in cylinders:
            if cyl.chamber_A == v.ports["A"] and cyl.chamber_B == v.ports["B"]:
                u_max, q_nom = q[f"{v.name}.u_max"], q[f"{v.name}.q_nom"]
                roles.append(ProportionalRole(v.name, cyl.name, u_max, u_max * cyl.area_A / q_nom))  # Eq. 2.13
    return tuple(roles)


def _drive(comps, q) -> Drive | None:
    for kind in ("iehec", "constant_pressure_pump"):
        for c in comps:
            if c.kind == kind:
                return Drive(c.name, q[f"{c.name}.eta_pump"], q[f"{c.name}.eta_regen"])
    return None


def _lowest(values: list[Any], empty: float) -> Any:
    if not values:
        return empty
    out = values[0]
    for v in values[1:]:
        out = ca.fmin(out, v)
    return out


def _hydraulic_layout(comps, nodes, q) -> HydraulicLayout:
    charge = {c.ports["b"] for c in comps if c.kind == "boost_pump"}
    charge |= {c.ports["a"] for c in comps if c.kind == "accumulator"}
    reliefs = [c for c in comps if c.kind == "relief_valve"]
    main = [c for c in reliefs if c.ports["a"] not in charge]
    low = [c for c in reliefs if c.ports["a"] in charge]
    touching: dict[str, list[tuple[str, str]]] = {}
    for c in comps:
        for port, node in c.ports.items():
            touching.setdefault(node, []).append((c.kind, port))
    lines, line_set = [], {}
    for node in nodes:
        uses = touching.get(node, [])
        kinds = {k for k, _ in uses}
        if "relief_valve" in kinds and kinds <= {"check_valve", "relief_valve"} and all(
                (k == "check_valve" and port == "b") or (k == "relief_valve" and port == "a") for k, port in uses):
            lines.append(node)
            line_set[node] = _lowest([q[f"{c.name}.crack"] for c in reliefs if c.ports["a"] == node], np.inf)
    return HydraulicLayout(tuple(sorted(charge)), tuple(c.name for c in main), tuple(c.name for c in low),
                           tuple(lines), _lowest([q[f"{c.name}.crack"] for c in main], np.inf),
                           _lowest([q[f"{c.name}.crack"] for c in low], np.nan), line_set)
