"""The netlist of a built circuit as typed records: components, load slots, cylinders.

Part of the :class:`~iehec_ocp.model.topology.Topology` that
:meth:`~iehec_ocp.model.netlist.Circuit.build` puts into every model.  Numbers
(areas, strokes) are CasADi expressions of the parameter vector, or floats in
a topology evaluated at a parameter vector.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ComponentInfo", "SlotInfo", "LoadInfo", "CylinderInfo", "Number"]

#: A number of the topology: a CasADi expression of ``p`` (symbolic topology) or a float (at ``p``).
Number = Any


@dataclass(frozen=True)
class ComponentInfo:
    """One component of the netlist.

    Attributes
    ----------
    name : str
        Component name (prefix of its symbols).
    kind : str
        Its ``type`` in a model file (e.g. ``"onoff_valve"``).
    ports : Mapping
        Hydraulic port -> node name (``"tank"`` for the reservoir).
    slots : Mapping
        Mechanical port (e.g. ``"body"``) -> load slot name.
    options : Mapping
        Non-numeric options.
    """

    name: str
    kind: str
    ports: Mapping[str, str]
    slots: Mapping[str, str] = field(default_factory=dict)
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SlotInfo:
    """A cylinder slot of the mechanical load.

    Attributes
    ----------
    name : str
        Slot name (e.g. ``"lift"``).
    position_state, velocity_state : str
        States that carry the slot's motion: the piston position and velocity
        of a mass load, the joint angle and rate of the crane.
    payload : str or None
        Parameter name of the load mass acting on the slot (a mass load's
        ``load.<slot>.mass``, the crane's ``load.payload_mass``).
    gravity_force : str or None
        Output name of the gravity force on the rod [N] (+ pushes it out).
    force_input : str or None
        Input name of an external force along the rod [N] (+ pushes it out),
        e.g. a mass load's ``<slot>.F_ext``.
    """

    name: str
    position_state: str
    velocity_state: str
    payload: str | None = None
    gravity_force: str | None = None
    force_input: str | None = None


@dataclass(frozen=True)
class LoadInfo:
    """The mechanical load: its kind, slots and the recipe that built it.

    Attributes
    ----------
    kind : str
        ``"mass"``, ``"crane"``, ...
    slots : tuple of SlotInfo
    recommended_rtol : float
        Relative integrator tolerance measured to be converged for this load.
    recipe : MechanicalLoad
        The load object (pure recipe of expressions): maps a stroke position and velocity to its states
        (:meth:`slot_state_values`).
    recommended_atol : float
        Absolute tolerance on the states scaled by their nominal magnitudes.
    """

    kind: str
    slots: tuple[SlotInfo, ...]
    recommended_rtol: float
    recipe: Any = field(compare=False, repr=False)
    recommended_atol: float = 1e-6

    def slot(self, name: str) -> SlotInfo:
        """The slot by name.

        Parameters
        ----------
        name : str
            Slot (cylinder) name.

        Returns
        -------
        SlotInfo
            The slot's description.
        """
        for s in self.slots:
            if s.name == name:
                return s
        raise KeyError(f"no load slot {name!r}; slots are {[s.name for s in self.slots]}")

    def slot_state_values(self, param_names: Sequence[str], p: np.ndarray, slot: str, position: float,
                          velocity: float) -> dict[str, float]:
        """State values putting ``slot``'s stroke at ``position`` [m] moving at ``velocity`` [m/s], at ``p``.

        Parameters
        ----------
        param_names : sequence of str
            Names of the model parameters, in the order of ``p``.
        p : numpy.ndarray
            Parameter vector (SI).
        slot : str
            Slot (cylinder) name.
        position : float
            Stroke position [m] (0 = retracted).
        velocity : float
            Stroke velocity [m/s] (positive extends).

        Returns
        -------
        dict
            Local load state name -> value.
        """
        values = {n[len("load."):]: float(v) for n, v in zip(param_names, p, strict=True) if n.startswith("load.")}
        return self.recipe.slot_state_values(values, slot, position, velocity)

    def tip_strokes(self, param_names: Sequence[str], p: np.ndarray, x: float, z: float) -> dict[str, float]:
        """Stroke positions putting the load's tip at a point of its plane.

        Parameters
        ----------
        param_names : sequence of str
            The system's parameter names.
        p : ndarray
            Its parameter vector.
        x, z : float
            The point [m].

        Returns
        -------
        dict
            Slot -> stroke position [m].

        Raises
        ------
        ValueError
            Naming why not: no tip, out of reach, singular, beyond a stroke.
        """
        values = {n[len("load."):]: float(v) for n, v in zip(param_names, p, strict=True) if n.startswith("load.")}
        return self.recipe.tip_strokes(values, x, z)


@dataclass(frozen=True)
class CylinderInfo:
    """A cylinder of the circuit.

    Attributes
    ----------
    name : str
        Component name.
    slot : str
        Load slot it drives.
    chamber_A, chamber_B : str
        Nodes of the piston and rod chambers.
    area_A, area_B, stroke : Number
        Piston and annulus areas [m^2] and stroke [m].
    position, velocity : str
        Signal names of the stroke position [m] and velocity [m/s] (a state
        of a mass load, an output of the crane; :meth:`SystemModel.signal`).
    endstop_stiffness : Number or None
        Spring rate of the end stops [N/m] (None: the cylinder declares none).
    """

    name: str
    slot: str
    chamber_A: str
    chamber_B: str
    area_A: Number
    area_B: Number
    stroke: Number
    position: str
    velocity: str
    endstop_stiffness: Number = None
