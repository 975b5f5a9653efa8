"""The thesis's IEHEC drive control (section 5.4, Fig. 5.4) and valve scheduling.

* :func:`iehec_topology` reads from a built IEHEC circuit which on/off valves
  serve which cylinder and which chamber line 1 feeds (the port reversal of
  the tilt cylinder), so controllers need no hand configuration.
* :func:`close_velocity_loop` closes the cylinder-velocity PI loop with flow
  feed-forward symbolically: the result is again a
  :class:`~iehec_ocp.model.system.SystemModel` (usable for simulation,
  linearisation and optimisation alike).
* :func:`mode_schedule` turns a sequence of valve modes (none / a cylinder)
  into the on/off valve commands; :func:`alternating_modes` is the thesis's
  100 ms alternation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.components.actuators import cylinder_areas
from iehec_ocp.io.files import read_toml
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.smooth import smooth_saturate
from iehec_ocp.model.system import SystemModel

__all__ = [
    "CylinderRole",
    "IehecTopology",
    "iehec_topology",
    "PIGains",
    "load_gains",
    "close_velocity_loop",
    "mode_schedule",
    "alternating_modes",
]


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


@dataclass(frozen=True)
class PIGains:
    """Gains of the cylinder-velocity PI controller with flow feed-forward.

    Attributes
    ----------
    kp : float
        Proportional gain [(rad/s) / (m/s)].
    ki : float
        Integral gain [(rad/s) / m].
    feedforward : float
        Weight of the flow feed-forward (1 = full, 0 = none) [-].
    tracking_time : float
        Anti-windup back-calculation time constant [s].
    """

    kp: float
    ki: float
    feedforward: float = 1.0
    tracking_time: float = 0.05
    source: str = ""

    def __post_init__(self):
        for name in ("kp", "ki", "tracking_time"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PI gain {name} = {v!r} must be a finite number >= 0")
        if self.tracking_time <= 0:
            raise ValueError(f"tracking_time = {self.tracking_time} must be > 0")


def load_gains(path: str | Path) -> PIGains:
    """Read PI gains from a design file (``[pi]`` table: kp, ki, ...).

    Raises
    ------
    ValueError
        Naming the file and key when a gain is missing or invalid.
    """
    path = Path(path)
    data = read_toml(path, lambda msg: ValueError(f"{path}: gains: {msg}"))
    table = data.get("pi")
    if not isinstance(table, dict):
        raise ValueError(f"{path}: missing table [pi] with kp and ki")
    allowed = {"kp", "ki", "feedforward", "tracking_time"}
    for key in table:
        if key not in allowed:
            raise ValueError(f"{path}: [pi] unknown key {key!r}; allowed: {sorted(allowed)}")
    for key in ("kp", "ki"):
        if key not in table:
            raise ValueError(f"{path}: [pi] missing key {key!r}")
    try:
        return PIGains(**{k: float(v) for k, v in table.items()}, source=str(path))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: [pi] {exc}") from None


def close_velocity_loop(system: SystemModel, gains: PIGains, *,
                        topology: IehecTopology | None = None) -> SystemModel:
    """Close the thesis's cylinder-velocity PI loop (section 5.4, Fig. 5.4).

    The active cylinder is the one whose on/off valves are commanded open:
    its weight ``s_i`` is the mean valve command over ``u_max`` (so the loop
    stays smooth in the commands).  With ``sigma_i`` the cylinder's
    orientation on line 1 and ``a_i`` the area of its line-1 chamber:

    * feed-forward: the pump speed that delivers the reference flow,
      ``omega_ff = sum_i s_i sigma_i a_i v_ref,i / (V_p eta_vol)`` (Eq. 3.2
      inverted);
    * PI on the velocity error in the pumping sense,
      ``e_i = sigma_i (v_ref,i - v_i)``, one integrator per cylinder that
      integrates only while the cylinder is active (bumpless time sharing);
    * speed reference ``omega_ref = sat(omega_ff + sum_i s_i (K_p e_i +
      K_i xi_i))`` at ``+-n_max`` (smooth), with back-calculation anti-windup.

    Parameters
    ----------
    system : SystemModel
        IEHEC circuit with the input ``<pump>.omega_ref``.
    gains : PIGains
        Controller gains.
    topology : IehecTopology, optional
        Found from ``system`` when omitted.

    Returns
    -------
    SystemModel
        Closed loop: ``<pump>.omega_ref`` replaced, inputs ``<cyl>.v_ref``
        [m/s] added, states ``pi.<cyl>.integral`` [m] added, outputs
        ``pi.omega_ref``, ``pi.omega_ff``, ``pi.<cyl>.error``.
    """
    topo = topology or iehec_topology(system)
    kp, ki = gains.kp, gains.ki
    den = topo.radian_volume * topo.eta_vol
    omega_ff = ca.SX(0)
    feedback = ca.SX(0)
    new_inputs, outputs, loops = [], {}, []
    for c in topo.cylinders:
        # active weight: mean valve command of the cylinder over u_max (smooth in the commands)
        s_i = sum(system.input_expr(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        v_ref = ca.SX.sym(f"{c.name}.v_ref")
        xi = ca.SX.sym(f"pi.{c.name}.integral")
        e = c.sign * (v_ref - system.signal(f"{c.name}.v"))
        omega_ff = omega_ff + gains.feedforward * s_i * c.sign * c.area_line1 * v_ref / den  # Eq. 3.2
        feedback = feedback + s_i * (kp * e + ki * xi)
        new_inputs.append((f"{c.name}.v_ref", v_ref, 0.0, "m/s"))
        outputs[f"pi.{c.name}.error"] = (e, "m/s")
        loops.append((c.name, xi, s_i, e))
    omega_unsat = omega_ff + feedback
    omega_ref = smooth_saturate(omega_unsat, topo.n_max, 0.01 * topo.n_max)
    # back-calculation anti-windup (Åström & Hägglund): the integral is pulled back
    # while the speed reference saturates; each integrates only while its cylinder is active
    aw = (omega_ref - omega_unsat) / (ki * gains.tracking_time) if ki > 0 else 0.0
    new_states = [(f"pi.{name}.integral", xi, s_i * (e + aw) if ki > 0 else ca.SX(0), 0.0, 0.01, "m")
                  for name, xi, s_i, e in loops]
    outputs["pi.omega_ref"] = (omega_ref, "rad/s")
    outputs["pi.omega_ff"] = (omega_ff, "rad/s")
    return system.extend(
        f"{system.name}+pi",
        new_states=new_states,
        new_inputs=new_inputs,
        substitute_inputs={f"{topo.pump}.omega_ref": omega_ref},
        new_outputs=outputs,
        metadata={"pi_gains": gains, "closed_loop": True},
    )


def mode_schedule(topology: IehecTopology, times, modes, *, u_on: float | None = None,
                  valves_per_port: int | None = None) -> Schedule:
    """Valve commands for a sequence of modes.

    Parameters
    ----------
    topology : IehecTopology
        Circuit roles (which valves belong to which cylinder).
    times : array_like
        Start time of each mode [s].
    modes : array_like of int
        0 = all valves closed, k = cylinder k (1-based, netlist order) open.
    u_on : float, optional
        Command of an open valve [V] (default: the valves' ``u_max``).
    valves_per_port : int, optional
        Open only the first ``n`` valves of each port (default: all).

    Returns
    -------
    Schedule
        Commands for every on/off valve input.
    """
    u_on = topology.u_max if u_on is None else u_on
    modes = np.asarray(modes, dtype=int)
    n_cyl = len(topology.cylinders)
    if modes.size and (modes.min() < 0 or modes.max() > n_cyl):
        raise ValueError(f"modes must be in 0..{n_cyl}, got {sorted(set(modes.tolist()))}")
    values = {}
    for k, c in enumerate(topology.cylinders, start=1):
        for j, v in enumerate(c.valves):
            on = u_on
            if valves_per_port is not None and (j % max(len(c.valves) // 2, 1)) >= valves_per_port:
                on = 0.0
            values[f"{v}.U_in"] = np.where(modes == k, on, 0.0)
    return Schedule(np.asarray(times, float), values)


def alternating_modes(duration: float, period: float = 0.1, n_cylinders: int = 2,
                      t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's valve alternation: cylinder 1, 2, 1, ... each ``period`` s.

    Returns
    -------
    times, modes : ndarray
        Start times [s] and modes (1-based cylinder index).
    """
    n = int(math.ceil(duration / period - 1e-9))
    times = t0 + period * np.arange(n)
    return times, 1 + (np.arange(n) % n_cylinders)
