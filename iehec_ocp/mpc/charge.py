"""The slow charge circuit as the receding-horizon controller sees it: the accumulator's oil against supply.

The charge line (boost pump, charge relief, accumulator(s), the PO check valves to the IEHEC lines) is the
one slow state the controller's model keeps besides the positions (:mod:`~iehec_ocp.mpc.reduced`): the oil
stored in the accumulator, ``dV/dt = S(V) - sum_k w_k q_k(v_k)``, with the boost pump minus the charge
relief ``S`` (Eq. 3.9) evaluated on the model's outputs along the accumulator's characteristic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel

__all__ = ["ChargeCircuit", "RESERVE", "charge_circuit", "charge_valves"]

#: Reserve of the accumulator the controller keeps [fraction of its oil at rest]: below its precharge the
#: accumulator is empty and the charge pressure, the suction line with it, collapses within a slot.
RESERVE = 0.15


@dataclass
class ChargeCircuit:
    """The charge line as the controller sees it: stored oil against supply.

    Attributes
    ----------
    node : str
        The charge node.
    pressure : ndarray
        Pressures of the table [Pa] (the accumulator holding oil, increasing).
    volume : ndarray
        Oil in the accumulator(s) there [m^3].
    net_supply : ndarray
        Boost pump minus charge relief flow there [m^3/s] (Eq. 3.9).
    v_rest : float
        Oil at the resting charge pressure [m^3] (the unit of the controller's charge state).
    reserve : float
        Smallest stored oil the controller keeps [fraction of ``v_rest``].
    """

    node: str
    pressure: np.ndarray
    volume: np.ndarray
    net_supply: np.ndarray
    v_rest: float
    reserve: float = RESERVE
    _fn: dict = field(default_factory=dict, repr=False)

    def fraction(self, p: float) -> float:
        """The stored oil at the charge pressure ``p`` [fraction of ``v_rest``] (0 below the precharge).

        Parameters
        ----------
        p : float
            Charge pressure [Pa].

        Returns
        -------
        float
            Stored oil [fraction of ``v_rest``].
        """
        return float(np.interp(p, self.pressure, self.volume, left=0.0)) / self.v_rest

    def supply(self, c):
        """Net supply [fraction of ``v_rest`` per s] at the stored oil ``c`` (numeric or CasADi).

        Parameters
        ----------
        c : float or casadi.SX
            Stored oil [fraction of ``v_rest``].

        Returns
        -------
        float or casadi.SX
            Net supply [fraction of ``v_rest`` per s].
        """
        if "s" not in self._fn:
            self._fn["s"] = ca.interpolant("charge_supply", "bspline", [self.volume / self.v_rest],
                                           self.net_supply / self.v_rest)
        return self._fn["s"](c)


_SUPPLY_KINDS = ("boost_pump", "relief_valve")


def _on_charge(plant: SystemModel):
    """``(component, sign)`` of every component on the charge node except accumulators: ``sign`` +1 when its
    flow (a -> b) leaves the node."""
    node = plant.topology.hydraulics.charge_nodes[0]
    for comp in plant.topology.components:
        ports = comp.ports
        if comp.kind == "accumulator" or node not in ports.values():
            continue
        yield comp, (1.0 if ports.get("a") == node else -1.0)


def charge_valves(plant: SystemModel) -> list[tuple[str, float]]:
    """The check valves between the charge line and the IEHEC lines (the cylinders' differential flow).

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit.

    Returns
    -------
    list of (str, float)
        ``(component, sign)``: ``sign`` +1 when its flow (a -> b) leaves the charge node.
    """
    return [(c.name, s) for c, s in _on_charge(plant) if c.kind not in _SUPPLY_KINDS]


def charge_circuit(plant: SystemModel, rest: np.ndarray, params: np.ndarray) -> ChargeCircuit:
    """The accumulator's oil and the net supply along the charge pressure, from the model's outputs.

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit.
    rest : ndarray
        A state at rest (the charge pressure varied from it).
    params : ndarray
        Its parameter vector.

    Returns
    -------
    ChargeCircuit
        The table of stored oil and net supply.
    """
    node = plant.topology.hydraulics.charge_nodes[0]
    i = plant.state(f"{node}.p")
    supply = [(c.name, -s) for c, s in _on_charge(plant) if c.kind in _SUPPLY_KINDS]  # + into the node
    accs = [c.name for c in plant.topology.components if c.kind == "accumulator" and node in c.ports.values()]
    p_rest = float(rest[i])
    grid = np.linspace(0.2 * p_rest, p_rest + 3e5, 241)
    vol, net = [], []
    for p in grid:
        x = rest.copy()
        x[i] = p
        y = plant.evaluate_outputs(x, plant.u0, params)
        vol.append(sum(y[f"{a}.V_oil"] for a in accs))
        net.append(sum(s * y[f"{n}.Q"] for n, s in supply))
    vol, net = np.array(vol), np.array(net)
    keep = np.concatenate([[False], np.diff(vol) > 1e-12]) & (vol > 0)
    v_rest = float(np.interp(p_rest, grid, vol))
    return ChargeCircuit(node, grid[keep], vol[keep], net[keep], v_rest)
