"""Valve modes of the switching OCP: which cylinder the IEHEC serves and through which valves.

Mode ``0`` closes every on/off valve; then, per cylinder (netlist order),
its valve variants: both valves of each port open (``"two"``), one valve per
port (``"one"``), or both variants as separate modes (``"choice"``).  One
cylinder is connected at a time (thesis section 3.1: one IEHEC time-shared
between the cylinders).
"""

from __future__ import annotations

from dataclasses import dataclass

from iehec_ocp.model.topology import IehecTopology

__all__ = ["Mode", "build_modes", "VALVE_VARIANTS"]

#: Open valves per port of each variant of ``[constraints] valves``.
VALVE_VARIANTS = {"two": (2,), "one": (1,), "choice": (2, 1)}


@dataclass(frozen=True)
class Mode:
    """One valve mode: a name, its cylinder (or None) and the valve commands [V].

    Attributes
    ----------
    name : str
        Mode name, e.g. ``"lift"`` or ``"closed"``.
    cylinder : str or None
        The cylinder it connects (None: all valves closed).
    commands : dict
        Valve command input name -> value [V].
    """

    name: str
    cylinder: str | None
    commands: dict[str, float]


def build_modes(topology: IehecTopology, valves: str = "two") -> tuple[Mode, ...]:
    """The modes of a problem: ``none``, then per cylinder its valve variants.

    Parameters
    ----------
    topology : IehecTopology
        Circuit roles, evaluated at the problem's parameters (the open-valve
        command is ``topology.u_max``).
    valves : {"two", "one", "choice"}
        Two valves per port, one valve per port, or both variants as modes.

    Returns
    -------
    tuple of Mode
        ``modes[0]`` has every valve closed.
    """
    all_off = {n: 0.0 for n in topology.valve_inputs}
    modes = [Mode("none", None, dict(all_off))]
    for c in topology.cylinders:
        for nv in VALVE_VARIANTS[valves]:
            cmd = dict(all_off)
            used = set(c.valves_A[:nv]) | set(c.valves_B[:nv])
            for v in c.valves:
                cmd[f"{v}.U_in"] = topology.u_max if v in used else 0.0
            modes.append(Mode(c.name if nv == 2 and valves != "one" else f"{c.name}/{nv}", c.name, cmd))
    return tuple(modes)
