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
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.units import split_key

__all__ = ["Circuit", "NetlistError", "TANK", "FLUID_KEYS"]

#: The reservoir node (0 bar gauge, no state).
TANK = "tank"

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
        """Assemble the state equations and outputs into a :class:`SystemModel`."""
        self.validate()
        units: dict[str, str] = {}
        # ---- parameters --------------------------------------------------
        pnames: list[str] = []
        pvals: list[float] = []
        psyms: dict[str, ca.SX] = {}

        def param(full: str, value: float, unit: str = "") -> ca.SX:
            s = ca.SX.sym(full)
            psyms[full] = s
            pnames.append(full)
            pvals.append(float(value))
            units[full] = unit
            return s

        fluid = {k: param(f"fluid.{k}", self.fluid[k]) for k in FLUID_KEYS}
        node_vol = {n: param(f"{n}.volume", v, "m^3") for n, v in self.nodes.items()}
        comp_p: dict[str, dict[str, ca.SX]] = {}
        for c in self.components:
            comp_p[c.name] = {}
            for spec in c.parameter_specs():
                key = split_key(spec.key)[0]
                comp_p[c.name][key] = param(f"{c.name}.{key}", self.values[c.name][key],
                                            spec.si_unit)
        load_p: dict[str, ca.SX] = {}
        if self.load is not None:
            for spec in self.load.parameter_specs():
                key = split_key(spec.key)[0]
                load_p[key] = param(f"load.{key}", self.load_values[key], spec.si_unit)

        # ---- states --------------------------------------------------------
        snames: list[str] = []
        ssyms: list[ca.SX] = []
        x0: list[float] = []
        nominal: list[float] = []

        def state(full: str, init: float, nom: float, unit: str) -> ca.SX:
            s = ca.SX.sym(full)
            snames.append(full)
            ssyms.append(s)
            x0.append(float(init))
            nominal.append(float(nom))
            units[full] = unit
            return s

        pressure = {TANK: ca.SX(0)}
        for n in self.nodes:
            pressure[n] = state(f"{n}.p", self.initial_pressure.get(n, 0.0), 1e7, "Pa")
        comp_x: dict[str, dict[str, ca.SX]] = {}
        for c in self.components:
            init = c.initial_state(self.values[c.name])
            comp_x[c.name] = {s.name: state(f"{c.name}.{s.name}", init.get(s.name, 0.0),
                                            s.nominal, s.unit) for s in c.states()}
        load_x: dict[str, ca.SX] = {}
        if self.load is not None:
            init = self.load.initial_state(self.load_values)
            for s in self.load.states():
                load_x[s.name] = state(s.name, init[s.name], s.nominal, s.unit)

        # ---- inputs --------------------------------------------------------
        unames: list[str] = []
        usyms: list[ca.SX] = []

        def inp(full: str, unit: str) -> ca.SX:
            s = ca.SX.sym(full)
            unames.append(full)
            usyms.append(s)
            units[full] = unit
            return s

        comp_u = {c.name: {i.name: inp(f"{c.name}.{i.name}", i.unit) for i in c.inputs()}
                  for c in self.components}
        load_u = {i.name: inp(i.name, i.unit) for i in (self.load.inputs() if self.load else ())}

        # ---- components ---------------------------------------------------
        kin = self.load.kinematics(load_p, load_x) if self.load is not None else {}
        inflow = {n: ca.SX(0) for n in self.nodes}  # net flow into each node
        volume = {n: node_vol[n] for n in self.nodes}
        vrate = {n: ca.SX(0) for n in self.nodes}
        cap_extra = {n: ca.SX(0) for n in self.nodes}
        stored_vol = {n: ca.SX(0) for n in self.nodes}
        tank_out = ca.SX(0)
        outputs: dict[str, ca.SX] = {}
        xdot: dict[str, ca.SX] = {}
        losses = {k: ca.SX(0) for k in LOSS_CLASSES}
        electric: dict[str, ca.SX] = {}
        sources: dict[str, ca.SX] = {}
        forces: dict[str, ca.SX] = {s: ca.SX(0) for s in (self.load.slots if self.load else [])}
        p_mech_in = ca.SX(0)
        for c in self.components:
            ports = {port: pressure[node] for port, node in c.ports.items()
                     if port in c.port_names}
            pos = {slot: kin[c.ports[slot]][0] for slot in c.mechanical_slots}
            vel = {slot: kin[c.ports[slot]][1] for slot in c.mechanical_slots}
            ctx = Context(p=comp_p[c.name], x=comp_x[c.name], u=comp_u[c.name],
                          pressure=ports, fluid=fluid, position=pos, velocity=vel)
            eq: Equations = c.equations(ctx)
            for port, q in eq.flows.items():
                node = c.ports[port]
                if node == TANK:
                    tank_out = tank_out + q
                else:
                    inflow[node] = inflow[node] - q
            for port, vol in eq.volumes.items():
                volume[c.ports[port]] = volume[c.ports[port]] + vol
            for port, r in eq.volume_rates.items():
                vrate[c.ports[port]] = vrate[c.ports[port]] + r
                p_mech_in = p_mech_in + pressure[c.ports[port]] * r
            for port, cap in eq.capacitances.items():
                cap_extra[c.ports[port]] = cap_extra[c.ports[port]] + cap
            for port, sv in eq.stored_volumes.items():
                stored_vol[c.ports[port]] = stored_vol[c.ports[port]] + sv
            for s, rhs in eq.derivatives.items():
                xdot[f"{c.name}.{s}"] = rhs
            for k, v in eq.outputs.items():
                outputs[f"{c.name}.{k}"] = v
                units[f"{c.name}.{k}"] = _OUTPUT_UNITS.get(k, "W" if k.startswith("P") else "")
            for k, v in eq.losses.items():
                losses[k] = losses[k] + v
            for k, v in eq.electric.items():
                electric[k] = electric.get(k, 0) + v
            for k, v in eq.hydraulic_sources.items():
                sources[k] = sources.get(k, 0) + v
            for slot, f in eq.forces.items():
                forces[c.ports[slot]] = forces[c.ports[slot]] + f

        # ---- nodes (Eq. 2.9, 3.5-3.9) -------------------------------------
        p_comp = ca.SX(0)
        p_acc = ca.SX(0)
        q_comp_total = ca.SX(0)
        q_acc_total = ca.SX(0)
        vrate_total = ca.SX(0)
        for n in self.nodes:
            p = pressure[n]
            beta = bulk_modulus_with_cavitation(p, fluid["beta_e"], fluid["p_atm"], fluid["p_cav"])
            c_oil = volume[n] / beta
            dpdt = pressure_rate(inflow[n], vrate[n], c_oil + cap_extra[n])
            xdot[f"{n}.p"] = dpdt
            outputs[f"{n}.p"] = p
            outputs[f"{n}.dpdt"] = dpdt
            units[f"{n}.p"], units[f"{n}.dpdt"] = "Pa", "Pa/s"
            q_comp, q_acc = c_oil * dpdt, cap_extra[n] * dpdt
            p_comp = p_comp + p * q_comp
            p_acc = p_acc + p * q_acc
            q_comp_total = q_comp_total + q_comp
            q_acc_total = q_acc_total + q_acc
            vrate_total = vrate_total + vrate[n]

        # ---- mechanics ------------------------------------------------------
        kinetic = potential = ca.SX(0)
        p_ext = ca.SX(0)
        if self.load is not None:
            meq = self.load.dynamics(load_p, load_x, load_u, forces)
            xdot.update(meq.derivatives)
            for k, v in meq.outputs.items():
                outputs[f"load.{k}"] = v
            kinetic, potential, p_ext = meq.kinetic, meq.potential, meq.external_power

        # ---- energy and volume accounts -------------------------------------
        for k, v in electric.items():
            outputs[f"electric.{k}"] = v
        outputs["electric.total"] = sum(electric.values(), ca.SX(0))
        for k, v in sources.items():
            outputs[f"hydraulic.{k}"] = v
        for k in LOSS_CLASSES:
            outputs[f"loss.{k}"] = losses[k]
        outputs["stored.compression"] = p_comp
        outputs["stored.accumulator"] = p_acc
        outputs["mech.power.hydraulic"] = p_mech_in  # sum p dV/dt: to the pistons
        outputs["mech.power.external"] = p_ext
        outputs["mech.kinetic"] = kinetic
        outputs["mech.potential"] = potential
        outputs["volume.tank_out"] = tank_out
        outputs["volume.compression"] = q_comp_total
        outputs["volume.accumulator"] = q_acc_total
        outputs["volume.displacement"] = vrate_total
        for k in outputs:
            if k.startswith(("electric.", "loss.", "hydraulic.", "stored.", "mech.power.")):
                units[k] = "W"
            elif k.startswith("volume."):
                units[k] = "m^3/s"
        units["mech.kinetic"] = units["mech.potential"] = "J"

        missing = [n for n in snames if n not in xdot]
        if missing:
            raise NetlistError(f"states without an equation: {missing}")
        x = ca.vertcat(*ssyms)
        u = ca.vertcat(*usyms) if usyms else ca.SX(0, 1)
        onames = tuple(outputs)
        meta = dict(self.metadata)
        meta.setdefault("slots", list(self.load.slots) if self.load else [])
        return SystemModel(
            name=self.name,
            x=x,
            u=u,
            p=ca.vertcat(*[psyms[n] for n in pnames]),
            xdot=ca.vertcat(*[xdot[n] for n in snames]),
            y=ca.vertcat(*[outputs[n] for n in onames]),
            state_names=tuple(snames),
            input_names=tuple(unames),
            param_names=tuple(pnames),
            output_names=onames,
            x0=np.array(x0),
            u0=np.zeros(len(unames)),
            p0=np.array(pvals),
            state_nominal=np.array(nominal),
            units=units,
            metadata=meta,
        )
