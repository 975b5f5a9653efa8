"""Circuit assembly from a netlist: pressure nodes, flow elements between
them, and a mechanical load, into one :class:`~iehec_ocp.model.system.SystemModel`.

Capacitive/resistive split (as in Hopsan): every pressure node is a control
volume with a state pressure (continuity, Eq. 2.9); components compute flows
between nodes, may add volume (cylinders) or capacitance (accumulators) to
them, and may have states of their own.  The node named ``tank`` is the
reservoir at 0 bar gauge and has no state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.model.component import LOSS_CLASSES, Component, Context, Equations
from iehec_ocp.model.fluid import bulk_modulus_with_cavitation, pressure_rate
from iehec_ocp.model.load import MechanicalLoad
from iehec_ocp.model.netlist_info import ComponentInfo, LoadInfo, SlotInfo
from iehec_ocp.model.roles import describe_circuit
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import Topology
from iehec_ocp.model.units import split_key

__all__ = ["Circuit", "NetlistError", "TANK", "FLUID_KEYS", "MASS_MATRIX", "MASS_FORCE"]

#: The reservoir node (0 bar gauge, no state).
TANK = "tank"

#: Output prefixes of a load's implicit equations of motion ``M(q) qdd = Q``: ``load.mass_matrix.<i><j>``
#: (1-based rows and columns) and ``load.generalized_force.<rate state>`` (rows in output order).
MASS_MATRIX = "load.mass_matrix."
MASS_FORCE = "load.generalized_force."

#: Fluid parameters (SI names) every circuit has.
FLUID_KEYS = ("rho", "beta_e", "p_atm", "p_cav", "dp_lin")

_OUTPUT_UNITS = {"Q": "m^3/s", "dp": "Pa", "p": "Pa", "x": "m", "v": "m/s", "F": "N",
                 "omega": "rad/s", "omega_in": "rad/s", "U": "V", "torque": "N m",
                 "opening": "-", "lift": "m", "V_oil": "m^3", "dpdt": "Pa/s"}


class NetlistError(ValueError):
    """An inconsistent netlist (unknown node, unconnected port, duplicate...)."""


@dataclass
class Circuit:
    """A netlist ready to be built.

    Parameters
    ----------
    name : str
        Circuit name.
    fluid : dict
        SI values of :data:`FLUID_KEYS`.
    nodes : dict
        Node name -> fixed volume [m^3] (hose / line / dead volume).
    components : list of Component
        Flow elements and actuators, with ports bound to node names.
    values : dict
        Component name -> {SI parameter name -> value}.
    load : MechanicalLoad, optional
        The mechanical load the cylinders drive.
    load_values : dict
        SI parameter values of the load (keys as the load declares them).
    initial_pressure : dict
        Node name -> initial gauge pressure [Pa].
    metadata : dict, optional
        Free-form information carried into the built model (e.g. the model file's name).
    """

    name: str
    fluid: dict[str, float]
    nodes: dict[str, float]
    components: list[Component]
    values: dict[str, dict[str, float]]
    load: MechanicalLoad | None = None
    load_values: dict[str, float] = field(default_factory=dict)
    initial_pressure: dict[str, float] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    # ------------------------------------------------------------------
    def validate(self) -> None:
        """Check the netlist; raise :class:`NetlistError` naming the item."""
        names = [c.name for c in self.components]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise NetlistError(f"duplicate component names: {sorted(dup)}")
        valid = set(self.nodes) | {TANK}
        used: set[str] = set()
        for c in self.components:
            for port in c.port_names:
                if port not in c.ports:
                    raise NetlistError(f"component {c.name!r} ({c.kind}): port {port!r} is not "
                                       f"connected; it needs ports {list(c.port_names)}")
                node = c.ports[port]
                if node not in valid:
                    raise NetlistError(
                        f"component {c.name!r}: port {port} = {node!r} is not a node; "
                        f"nodes are {sorted(valid)}")
                used.add(node)
            for slot in c.mechanical_slots:
                target = c.ports.get(slot)
                if self.load is None or target not in self.load.slots:
                    allowed = self.load.slots if self.load else []
                    raise NetlistError(f"component {c.name!r}: {slot} = {target!r} is not a slot "
                                       f"of the mechanical load; slots are {allowed}")
        for n, vol in self.nodes.items():
            if n not in used:
                raise NetlistError(f"node {n!r} is connected to no component")
            if not vol > 0:
                raise NetlistError(f"node {n!r}: volume must be > 0, got {vol}")

    # ------------------------------------------------------------------
    def build(self) -> SystemModel:
        """Assemble the state equations, outputs and topology into a :class:`SystemModel`.

        Returns
        -------
        SystemModel
            The assembled model: named states, inputs, parameters, outputs, their ``casadi.Function`` objects and the
            topology.
        """
        self.validate()
        return _Assembly(self).system()


class _Assembly:
    """One build of a :class:`Circuit`: symbols, component equations, node equations, accounts."""

    def __init__(self, circuit: Circuit):
        self.c = circuit
        self.units: dict[str, str] = {}
        self.pnames: list[str] = []
        self.pvals: list[float] = []
        self.psyms: dict[str, ca.SX] = {}
        self.snames: list[str] = []
        self.ssyms: list[ca.SX] = []
        self.x0: list[float] = []
        self.nominal: list[float] = []
        self.unames: list[str] = []
        self.usyms: list[ca.SX] = []
        self.xdot: dict[str, ca.SX] = {}
        self.outputs: dict[str, ca.SX] = {}
        self.quantities: dict[str, ca.SX] = {}
        self.input_ranges: dict[str, tuple[ca.SX, ca.SX]] = {}

    # -- symbols -----------------------------------------------------------------
    def param(self, full: str, value: float, unit: str = "") -> ca.SX:
        s = ca.SX.sym(full)
        self.psyms[full] = s
        self.pnames.append(full)
        self.pvals.append(float(value))
        self.units[full] = unit
        return s

    def state(self, full: str, init: float, nom: float, unit: str) -> ca.SX:
        s = ca.SX.sym(full)
        self.snames.append(full)
        self.ssyms.append(s)
        self.x0.append(float(init))
        self.nominal.append(float(nom))
        self.units[full] = unit
        return s

    def input(self, full: str, unit: str) -> ca.SX:
        s = ca.SX.sym(full)
        self.unames.append(full)
        self.usyms.append(s)
        self.units[full] = unit
        return s

    def declare(self) -> None:
        """Parameters, states and inputs of the fluid, nodes, components and load (in this order)."""
        c = self.c
        self.fluid = {k: self.param(f"fluid.{k}", c.fluid[k]) for k in FLUID_KEYS}
        self.node_vol = {n: self.param(f"{n}.volume", v, "m^3") for n, v in c.nodes.items()}
        self.comp_p = {}
        for comp in c.components:
            self.comp_p[comp.name] = {
                split_key(spec.key)[0]: self.param(f"{comp.name}.{split_key(spec.key)[0]}",
                                                   c.values[comp.name][split_key(spec.key)[0]], spec.si_unit)
                for spec in comp.parameter_specs()}
        self.load_p = {}
        if c.load is not None:
            for spec in c.load.parameter_specs():
                key = split_key(spec.key)[0]
                self.load_p[key] = self.param(f"load.{key}", c.load_values[key], spec.si_unit)
        self.pressure = {TANK: ca.SX(0)}
        for n in c.nodes:
            self.pressure[n] = self.state(f"{n}.p", c.initial_pressure.get(n, 0.0), 1e7, "Pa")
        self.comp_x = {}
        for comp in c.components:
            init = comp.initial_state(c.values[comp.name])
            self.comp_x[comp.name] = {s.name: self.state(f"{comp.name}.{s.name}", init.get(s.name, 0.0), s.nominal,
                                                         s.unit) for s in comp.states()}
        self.load_x = {}
        if c.load is not None:
            init = c.load.initial_state(c.load_values)
            for s in c.load.states():
                self.load_x[s.name] = self.state(s.name, init[s.name], s.nominal, s.unit)
        self.comp_u = {comp.name: {i.name: self.input(f"{comp.name}.{i.name}", i.unit) for i in comp.inputs()}
                       for comp in c.components}
        self.load_u = {i.name: self.input(i.name, i.unit) for i in (c.load.inputs() if c.load else ())}

    # -- components --------------------------------------------------------------
    def components(self) -> None:
        """Every component's equations, gathered per node and per account."""
        c = self.c
        kin = c.load.kinematics(self.load_p, self.load_x) if c.load is not None else {}
        self.inflow = {n: ca.SX(0) for n in c.nodes}  # net flow into each node
        self.volume = dict(self.node_vol)
        self.vrate = {n: ca.SX(0) for n in c.nodes}
        self.cap_extra = {n: ca.SX(0) for n in c.nodes}
        self.tank_out = ca.SX(0)
        self.losses = {k: ca.SX(0) for k in LOSS_CLASSES}
        self.electric: dict[str, ca.SX] = {}
        self.sources: dict[str, ca.SX] = {}
        self.forces = {s: ca.SX(0) for s in (c.load.slots if c.load else [])}
        self.p_mech_in = ca.SX(0)
        for comp in c.components:
            ports = {port: self.pressure[node] for port, node in comp.ports.items() if port in comp.port_names}
            ctx = Context(p=self.comp_p[comp.name], x=self.comp_x[comp.name], u=self.comp_u[comp.name],
                          pressure=ports, fluid=self.fluid,
                          position={slot: kin[comp.ports[slot]][0] for slot in comp.mechanical_slots},
                          velocity={slot: kin[comp.ports[slot]][1] for slot in comp.mechanical_slots})
            self.add(comp, comp.equations(ctx))
            for k, v in comp.quantities(self.comp_p[comp.name]).items():
                self.quantities[f"{comp.name}.{k}"] = ca.SX(v)
            for k, (lo, hi) in comp.input_ranges(self.comp_p[comp.name]).items():
                self.input_ranges[f"{comp.name}.{k}"] = (ca.SX(lo), ca.SX(hi))

    def add(self, comp: Component, eq: Equations) -> None:
        """Add one component's contributions (flows leave the node at each port, Eq. 2.9)."""
        for port, q in eq.flows.items():
            node = comp.ports[port]
            if node == TANK:
                self.tank_out = self.tank_out + q
            else:
                self.inflow[node] = self.inflow[node] - q
        for port, vol in eq.volumes.items():
            self.volume[comp.ports[port]] = self.volume[comp.ports[port]] + vol
        for port, r in eq.volume_rates.items():
            self.vrate[comp.ports[port]] = self.vrate[comp.ports[port]] + r
            self.p_mech_in = self.p_mech_in + self.pressure[comp.ports[port]] * r
        for port, cap in eq.capacitances.items():
            self.cap_extra[comp.ports[port]] = self.cap_extra[comp.ports[port]] + cap
        for s, rhs in eq.derivatives.items():
            self.xdot[f"{comp.name}.{s}"] = rhs
        for k, v in eq.outputs.items():
            self.outputs[f"{comp.name}.{k}"] = v
            self.units[f"{comp.name}.{k}"] = _OUTPUT_UNITS.get(k, "W" if k.startswith("P") else "")
        for k, v in eq.losses.items():
            self.losses[k] = self.losses[k] + v
        for k, v in eq.electric.items():
            self.electric[k] = self.electric.get(k, 0) + v
        for k, v in eq.hydraulic_sources.items():
            self.sources[k] = self.sources.get(k, 0) + v
        for slot, f in eq.forces.items():
            self.forces[comp.ports[slot]] = self.forces[comp.ports[slot]] + f

    # -- nodes and mechanics -------------------------------------------------------
    def nodes(self) -> None:
        """Continuity of every node, Eq. 2.9 / 3.5-3.9, and the compression / accumulator accounts."""
        self.p_comp = self.p_acc = self.q_comp = self.q_acc = self.vrate_total = ca.SX(0)
        for n in self.c.nodes:
            p = self.pressure[n]
            beta = bulk_modulus_with_cavitation(p, self.fluid["beta_e"], self.fluid["p_atm"], self.fluid["p_cav"])
            c_oil = self.volume[n] / beta
            dpdt = pressure_rate(self.inflow[n], self.vrate[n], c_oil + self.cap_extra[n])
            self.xdot[f"{n}.p"] = dpdt
            self.outputs[f"{n}.p"] = p
            self.outputs[f"{n}.dpdt"] = dpdt
            self.units[f"{n}.p"], self.units[f"{n}.dpdt"] = "Pa", "Pa/s"
            q_comp, q_acc = c_oil * dpdt, self.cap_extra[n] * dpdt
            self.p_comp = self.p_comp + p * q_comp
            self.p_acc = self.p_acc + p * q_acc
            self.q_comp = self.q_comp + q_comp
            self.q_acc = self.q_acc + q_acc
            self.vrate_total = self.vrate_total + self.vrate[n]

    def mechanics(self) -> None:
        """The load's equations of motion under the cylinder forces."""
        self.kinetic = self.potential = self.p_ext = ca.SX(0)
        if self.c.load is not None:
            meq = self.c.load.dynamics(self.load_p, self.load_x, self.load_u, self.forces)
            self.xdot.update(meq.derivatives)
            for k, v in meq.outputs.items():
                self.outputs[f"load.{k}"] = v
            self.kinetic, self.potential, self.p_ext = meq.kinetic, meq.potential, meq.external_power
            if meq.mass_matrix is not None:  # M(q) qdd = Q: the implicit form (outputs, row order of Q)
                rates = list(meq.generalized_forces)
                for i, rate in enumerate(rates):
                    self.outputs[f"{MASS_FORCE}{rate}"] = meq.generalized_forces[rate]
                    self.units[f"{MASS_FORCE}{rate}"] = "N m"
                    for j in range(len(rates)):
                        self.outputs[f"{MASS_MATRIX}{i + 1}{j + 1}"] = meq.mass_matrix[i, j]
                        self.units[f"{MASS_MATRIX}{i + 1}{j + 1}"] = "kg m^2"

    def accounts(self) -> None:
        """Energy and volume rates (integrated by the simulator as quadratures)."""
        out = self.outputs
        for k, v in self.electric.items():
            out[f"electric.{k}"] = v
        out["electric.total"] = sum(self.electric.values(), ca.SX(0))
        for k, v in self.sources.items():
            out[f"hydraulic.{k}"] = v
        for k in LOSS_CLASSES:
            out[f"loss.{k}"] = self.losses[k]
        out["stored.compression"] = self.p_comp
        out["stored.accumulator"] = self.p_acc
        out["mech.power.hydraulic"] = self.p_mech_in  # sum p dV/dt: to the pistons
        out["mech.power.external"] = self.p_ext
        out["mech.kinetic"] = self.kinetic
        out["mech.potential"] = self.potential
        out["volume.tank_out"] = self.tank_out
        out["volume.compression"] = self.q_comp
        out["volume.accumulator"] = self.q_acc
        out["volume.displacement"] = self.vrate_total
        for k in out:
            if k.startswith(("electric.", "loss.", "hydraulic.", "stored.", "mech.power.")):
                self.units[k] = "W"
            elif k.startswith("volume."):
                self.units[k] = "m^3/s"
        self.units["mech.kinetic"] = self.units["mech.potential"] = "J"

    # -- the result ------------------------------------------------------------------
    def topology(self, p: ca.SX) -> Topology:
        """The typed netlist and roles (:func:`~iehec_ocp.model.topology.describe_circuit`)."""
        c = self.c
        infos = [ComponentInfo(comp.name, comp.kind, {k: v for k, v in comp.ports.items() if k in comp.port_names},
                               {k: comp.ports[k] for k in comp.mechanical_slots}, dict(comp.options))
                 for comp in c.components]
        load = None
        if c.load is not None:
            slots = []
            for s in c.load.slots:
                sx, sv = c.load.slot_states(s)
                payload, gravity = c.load.payload_parameter(s), c.load.gravity_output(s)
                slots.append(SlotInfo(s, sx, sv, f"load.{payload}" if payload else None,
                                      f"load.{gravity}" if gravity else None, c.load.force_input(s)))
            load = LoadInfo(c.load.kind, tuple(slots), float(c.load.recommended_rtol), c.load,
                            recommended_atol=float(c.load.recommended_atol))
        return describe_circuit(infos, list(c.nodes), self.quantities, load, p, input_ranges=self.input_ranges)

    def system(self) -> SystemModel:
        self.declare()
        self.components()
        self.nodes()
        self.mechanics()
        self.accounts()
        missing = [n for n in self.snames if n not in self.xdot]
        if missing:
            raise NetlistError(f"states without an equation: {missing}")
        p = ca.vertcat(*[self.psyms[n] for n in self.pnames])
        onames = tuple(self.outputs)
        return SystemModel(
            name=self.c.name,
            x=ca.vertcat(*self.ssyms),
            u=ca.vertcat(*self.usyms) if self.usyms else ca.SX(0, 1),
            p=p,
            xdot=ca.vertcat(*[self.xdot[n] for n in self.snames]),
            y=ca.vertcat(*[self.outputs[n] for n in onames]),
            state_names=tuple(self.snames),
            input_names=tuple(self.unames),
            param_names=tuple(self.pnames),
            output_names=onames,
            x0=np.array(self.x0),
            u0=np.zeros(len(self.unames)),
            p0=np.array(self.pvals),
            state_nominal=np.array(self.nominal),
            units=self.units,
            metadata=dict(self.c.metadata),
            topology=self.topology(p),
            quantities=dict(self.quantities),
        )
