"""The feed limits of the IEHEC circuit: the largest steady piston speed of each cylinder and direction.

Feed limits (:func:`feed_limits`).  In a steady motion every pressure is constant, so the continuity
equations of the chambers and lines (Eq. 3.5-3.6 with ``dp/dt = 0``) say that the flows into the
closed circuit balance the chamber volume rates ``A_A v`` and ``-A_B v`` (Eq. 3.7).  The pump moves
oil from one line to the other (Eq. 3.2), so it cannot supply the net volume change
``(A_A - A_B) v`` of an extending asymmetric cylinder: that comes from the charge line through the
PO check valve of the low-pressure line, and in steady state the charge line is fed only by the
boost pump (Eq. 3.9 with the accumulator at rest).  Hence the **boost-flow limit** of an extension,

.. math:: (A_A - A_B)\\,v \\le Q_{boost},

the same for lifting and lowering (the lift cylinder extends when lifting, the tilt cylinder, with
its ports reversed, when lowering).  A retraction returns ``(A_A - A_B) |v|`` to the charge line,
which the 20 bar relief drains: no limit.  The **pump limit** is the speed at which the pump's flow
(Eq. 3.2, ``Q = omega V_p eta_vol``) at ``n_max`` equals the larger chamber's flow (the pump serves
the chamber on the high-pressure line; the larger area is the conservative choice):
``A_A |v| <= n_max V_p eta_vol``.  Above either limit no steady state exists
(:func:`~iehec_ocp.analysis.trim.trim` finds none, or, with the model's cavitation floor, one with
pressures far below vapour pressure, which :func:`~iehec_ocp.tuning.envelope.envelope_plant` rejects).

The operating envelope (:mod:`iehec_ocp.tuning.envelope`) keeps its speed ranges below these limits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["FeedLimit", "feed_limits"]


@dataclass(frozen=True)
class FeedLimit:
    """The largest steady piston speed of one cylinder and direction (see the module docstring).

    Attributes
    ----------
    cylinder : str
        Cylinder name.
    direction : int
        +1 lifts the load (positive pumping), -1 lowers it.
    extends : bool
        Whether the piston extends in this direction (the boost-flow limit applies).
    boost : float
        ``Q_boost / (A_A - A_B)`` for an extension, ``inf`` otherwise [m/s].
    pump : float
        ``n_max V_p eta_vol / A_A`` [m/s].
    q_boost : float
        Boost-pump flow [m^3/s].
    area_difference : float
        ``A_A - A_B`` [m^2] (the rod area).
    """

    cylinder: str
    direction: int
    extends: bool
    boost: float
    pump: float
    q_boost: float
    area_difference: float

    @property
    def limit(self) -> float:
        """The binding limit [m/s]."""
        return min(self.boost, self.pump)

    @property
    def binding(self) -> str:
        """Which limit binds: ``"boost flow"`` or ``"pump speed"``."""
        return "boost flow" if self.boost <= self.pump else "pump speed"

    def describe(self) -> str:
        """One line: the limit, what binds and the physics behind it.

        Returns
        -------
        str
            ``<cylinder> <lifting|lowering> (<extends|retracts>): v <= <limit> m/s, <binding> limit,
            <the inequality and its equations>; pump limit <pump> m/s``.
        """
        sense = "lifting" if self.direction > 0 else "lowering"
        motion = "extends" if self.extends else "retracts"
        if self.binding == "boost flow":
            why = (f"(A_A - A_B) v <= Q_boost: {self.area_difference * 1e4:.3f} cm^2 x v <= "
                   f"{self.q_boost * 6e4:.3g} L/min (Eq. 3.6, 3.9)")
        else:
            why = "A_A v <= n_max V_p eta_vol (Eq. 3.2)"
        return (f"{self.cylinder} {sense} ({motion}): v <= {self.limit:.4f} m/s, {self.binding} limit, {why}; "
                f"pump limit {self.pump:.4f} m/s")


def _boost_flow(system: SystemModel, p: np.ndarray) -> float:
    """Total boost-pump flow [m^3/s] (0 without a boost pump)."""
    names = [c.name for c in system.topology.of_kind("boost_pump")]
    return sum(system.quantity_value(f"{n}.q", p) for n in names)


def feed_limits(system: SystemModel, params: Mapping[str, float] | np.ndarray | None = None) -> tuple[FeedLimit, ...]:
    """Boost-flow and pump-speed limits of every cylinder and direction (module docstring).

    Parameters
    ----------
    system : SystemModel
        An IEHEC circuit.
    params : mapping or array_like, optional
        Parameter overrides (or a whole vector) at which to evaluate areas, flows and speeds.

    Returns
    -------
    tuple of FeedLimit
        Per cylinder (netlist order), direction +1 then -1.
    """
    p = system.params_with(params) if params is None or isinstance(params, Mapping) else np.asarray(params, float)
    topo = iehec_topology(system, p)
    q_boost = _boost_flow(system, p)
    out = []
    for c in topo.cylinders:
        for d in (1, -1):
            extends = d * c.sign > 0
            diff = c.area_piston - c.area_rod
            boost = (q_boost / diff if diff > 0 else math.inf) if extends else math.inf
            pump = topo.n_max * topo.flow_per_radian / max(c.area_piston, c.area_rod)
            out.append(FeedLimit(c.name, d, extends, boost, pump, q_boost, diff))
    return tuple(out)
