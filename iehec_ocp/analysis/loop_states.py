"""Which states the cylinder-velocity loop model holds at the operating point.

The loop the velocity PI closes (thesis section 5.4, Fig. 5.4) runs from the
shaft-speed reference to the active piston's velocity.  Its linear model keeps
the fast states and holds, at their operating values:

* the piston positions (crane: joint angles): pure integrators, coupled to the
  rest only through the slowly changing chamber volumes (Eq. 3.7);
* the inactive cylinders' chambers, velocities and valves (closed, decoupled);
* the relief line behind its check valves (not excited while the reliefs are shut).
"""

from __future__ import annotations

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["held_states"]


def held_states(system: SystemModel, active: str) -> list[str]:
    """States held at the operating point in the velocity-loop model of cylinder ``active``.

    Parameters
    ----------
    system : SystemModel
        An IEHEC circuit (open loop).
    active : str
        The cylinder whose valves are open.

    Returns
    -------
    list of str
        State names, in the order above.
    """
    topo = iehec_topology(system, symbolic=True)
    out = [c.position_state for c in topo.cylinders]
    for c in topo.cylinders:
        if c.name != active:
            out += [c.velocity_state, f"{c.chamber_A}.p", f"{c.chamber_B}.p", *(f"{v}.U" for v in c.valves)]
    out += [f"{n}.p" for n in system.topology.hydraulics.relief_lines]
    return [n for n in out if n in system.state_index]
