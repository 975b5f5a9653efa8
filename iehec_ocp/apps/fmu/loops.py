"""The system an FMU exports: the plant, or the plant with its controllers closed around it.

* ``none``: the circuit itself (inputs: shaft speed reference, valve commands,
  external forces);
* ``velocity-pi``: the thesis's cylinder-velocity PI with flow feed-forward
  (section 5.4) replaces the shaft speed reference: a co-simulation drives it
  with valve commands and velocity references ``<cyl>.v_ref`` only;
* ``position``: the outer position loop on top (IEHEC: around the velocity PI,
  inputs ``<cyl>.v_avg``; a valve-controlled circuit: its valve position loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from iehec_ocp.apps.fmu.catalogue import VariableInfo
from iehec_ocp.apps.fmu.errors import FmuExportError
from iehec_ocp.apps.fmu.options import LOOP_CHOICES
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.position import close_iehec_position_loop, close_valve_position_loop
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.model.system import SystemModel

__all__ = ["LOOPS", "ExportedSystem", "exported_system"]

#: The ``--loop`` choices.
LOOPS = LOOP_CHOICES


@dataclass
class ExportedSystem:
    """The system to export with what the loop adds to its description.

    Attributes
    ----------
    system : SystemModel
        Plant or closed loop.
    constants : dict
        Name -> (value, unit, description) of the controller gains baked into it.
    catalogue : dict
        Descriptions of the variables the loop adds.
    description : str
        One line on the loop (empty for the plant).
    """

    system: SystemModel
    constants: dict[str, tuple[float, str, str]] = field(default_factory=dict)
    catalogue: dict[str, VariableInfo] = field(default_factory=dict)
    description: str = ""


def _pi(plant: SystemModel, source: str, gains_path: str | Path) -> ExportedSystem:
    topo = plant.topology
    if topo is None or topo.iehec is None:
        why = getattr(topo, "iehec_problem", "") or "it has no 'iehec' pump with on/off valves"
        raise FmuExportError(f"{source}: --loop velocity-pi needs an IEHEC circuit, but {why}; allowed for this "
                             "model: --loop none" + (" or --loop position" if topo and topo.proportional else ""))
    gains = load_gains(gains_path)
    system = close_velocity_loop(plant, gains)
    cat = {}
    for c in topo.iehec.cylinders:
        cat[f"{c.name}.v_ref"] = VariableInfo(f"velocity reference of cylinder {c.name} [m/s] (+ extends), "
                                              "input of the velocity PI")
        cat[f"pi.{c.name}.integral"] = VariableInfo(
            f"integral of the velocity error of {c.name} while its valves are open (velocity PI state)")
        cat[f"pi.{c.name}.error"] = VariableInfo(f"velocity error of {c.name} in the pumping sense")
    cat["pi.omega_ref"] = VariableInfo("shaft speed reference of the velocity PI with flow feed-forward "
                                       "(smoothly saturated at n_max)")
    cat["pi.omega_ff"] = VariableInfo("flow feed-forward part of the shaft speed reference (Eq. 3.2 inverted)")
    g = f"design file {gains.source}" if gains.source else "gains"
    constants = {
        "pi.kp": (gains.kp, "rad/m", f"proportional gain of the velocity PI [(rad/s)/(m/s)] ({g})"),
        "pi.ki": (gains.ki, "rad/m/s", f"integral gain of the velocity PI [(rad/s)/m] ({g})"),
        "pi.feedforward": (gains.feedforward, "1", f"weight of the flow feed-forward ({g})"),
        "pi.tracking_time": (gains.tracking_time, "s", f"anti-windup back-calculation time ({g})"),
    }
    return ExportedSystem(system, constants, cat,
                          f"closed loop: cylinder-velocity PI with flow feed-forward (thesis 5.4), {g}")


def _position(plant: SystemModel, source: str, gains_path: str | Path) -> ExportedSystem:
    topo = plant.topology
    if topo is not None and topo.iehec is not None:
        inner = _pi(plant, source, gains_path)
        system = close_iehec_position_loop(inner.system)
        cylinders = [c.name for c in topo.iehec.cylinders]
        text = inner.description + "; position loop v_ref = v_avg / duty + k_x (r - x) on top"
        constants, cat = inner.constants, dict(inner.catalogue)
    elif topo is not None and topo.proportional:
        system = close_valve_position_loop(plant)
        cylinders = [r.cylinder for r in topo.proportional]
        text, constants, cat = "closed loop: valve position loop U = sat(k_v v_avg + k_x (r - x))", {}, {}
    else:
        raise FmuExportError(f"{source}: --loop position needs an IEHEC circuit or 4/3 proportional valves; "
                             "allowed for this model: --loop none")
    for c in cylinders:
        cat[f"{c}.v_avg"] = VariableInfo(f"speed of the position reference ramp of {c} [m/s] (position loop input)")
        cat[f"ref.{c}.x"] = VariableInfo(f"position reference ramp of {c} (position loop state)")
    return ExportedSystem(system, constants, cat, text)


def exported_system(plant: SystemModel, loop: str, *, gains: str | Path | None = None,
                    source: str = "") -> ExportedSystem:
    """The plant, or the closed loop ``loop`` around it.

    Parameters
    ----------
    plant : SystemModel
        The circuit.
    loop : str
        One of :data:`LOOPS`.
    gains : str or path-like, optional
        PI gains file (needed for ``velocity-pi`` and the IEHEC ``position`` loop).
    source : str
        Where the plant comes from (for messages).

    Returns
    -------
    ExportedSystem
        The system to export, its description and constants (e.g. the gains) and the variable catalogue.

    Raises
    ------
    FmuExportError
        For an unknown loop or a loop the circuit cannot have.
    """
    source = source or plant.name
    if loop not in LOOPS:
        raise FmuExportError(f"--loop {loop!r}: allowed {list(LOOPS)}")
    if loop == "none":
        return ExportedSystem(plant)
    if gains is None and (loop == "velocity-pi" or (plant.topology and plant.topology.iehec)):
        raise FmuExportError(f"--loop {loop} needs --gains FILE (a [pi] table with kp and ki)")
    return _pi(plant, source, gains) if loop == "velocity-pi" else _position(plant, source, gains)
