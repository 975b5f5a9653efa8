"""The controller's model: the circuit's quasi-steady hydraulics per valve mode, derived from the full model.

Time scales of the full model (mass loads, 500 kg): valve signals 10 ms (Eq. 3.3), shaft speed 32 ms
(Eq. 3.1), line nodes ~0.05 ms (2e4 1/s), the connected cylinder's hydraulic natural frequency ~260 rad/s;
the controller's slot is 100 ms.  Slow are only the piston positions (integrators) and the charge
pressure (the accumulator, seconds).  By singular perturbation, with cylinder ``k`` connected and moving
at the piston speed ``v``, every fast state sits at its steady value: a trim of the full model
(:func:`~iehec_ocp.analysis.trim.trim`, every derivative zero except ``dx/dt = v``, the charge pressure
held at its resting value).  Along a grid of speeds this gives, per mode:

* ``omega_k(v)``: the shaft-speed reference that moves the piston at ``v`` (Eq. 3.2, the differential
  flow of the asymmetric cylinder balanced through the charge line: the four quadrants of Fig. 3.2);
* ``P_k(v)``: the pump's hydraulic power ``(p1 - p2) Q_p`` (Eq. 3.2) there, valve throttling, friction,
  the charge line's back pressure and the load all included;
* the main pressures, which bound the speed range (every pressure in ``[p_min, p_max]``) together with
  ``|v| <= v_max`` and ``|omega| <= n_max``.

* ``q_k(v)``: the flow the connected cylinder draws from the charge line through the PO check valves
  (its differential flow, ``(A_piston - A_rod) v`` in every quadrant).

The slow charge circuit (:class:`ChargeCircuit`) is the one state the reduced model keeps besides the
positions: the oil stored in the accumulator, ``dV/dt = S(V) - sum_k w_k q_k(v_k)`` with the boost pump
minus the charge relief ``S`` (Eq. 3.9) evaluated on the model's outputs along the accumulator's
characteristic.  Cubic B-splines through the points (``casadi.interpolant``) are the controller model:
with mode weights ``w_m`` and the speeds ``v_k`` while connected, ``dx_k/dt = w_k v_k`` and the electric
power is ``sum_k w_k max(P_k(v_k) / eta_pump, eta_regen P_k(v_k))`` (the 0.90 / 0.86 rule).  Every number
comes from the model and its parameter vector; :mod:`~iehec_ocp.mpc.verification` replays slots on the
full model.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.analysis.trim import TrimError, trim
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["CylinderMap", "ChargeCircuit", "ReducedModel", "build_reduced_model", "main_nodes", "RESERVE"]

#: Reserve of the accumulator the controller keeps [fraction of its oil at rest]: below its precharge the
#: accumulator is empty and the charge pressure, the suction line with it, collapses within a slot.
RESERVE = 0.15


def main_nodes(plant: SystemModel) -> tuple[str, ...]:
    """The pressure nodes the OCP bounds: both lines and every cylinder chamber.

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit.

    Returns
    -------
    tuple of str
        The main nodes (IEHEC lines and cylinder chambers).
    """
    topo = iehec_topology(plant, symbolic=True)
    nodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
    return tuple(dict.fromkeys(nodes))


@dataclass
class CylinderMap:
    """The quasi-steady points of one mode (one cylinder connected through all its valves).

    Attributes
    ----------
    cylinder : str
    v : ndarray
        Piston speeds of the grid [m/s] (+ extends).
    omega_ref : ndarray
        Shaft-speed reference of the steady motion [rad/s].
    p_hyd : ndarray
        Pump hydraulic power [W] (> 0 pumping).
    p_high, p_low : ndarray
        Highest and lowest main pressure [Pa].
    v_min, v_max : float
        Speed range [m/s] in which every constraint holds (piston speed, n_max, pressures).
    q_charge : ndarray
        Flow drawn from the charge line [m^3/s] (> 0 out of it).
    """

    cylinder: str
    v: np.ndarray
    omega_ref: np.ndarray
    p_hyd: np.ndarray
    p_high: np.ndarray
    p_low: np.ndarray
    v_min: float
    v_max: float
    q_charge: np.ndarray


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


@dataclass
class ReducedModel:
    """The controller model of one plant at one parameter vector (see the module docstring).

    Attributes
    ----------
    plant : SystemModel
        The full model it was derived from.
    params : ndarray
        Its parameter vector.
    maps : tuple of CylinderMap
        Per cylinder, in netlist order (mode ``k + 1`` connects cylinder ``k``).
    eta_pump, eta_regen, n_max, tau : float
        The 0.90 / 0.86 rule, the speed limit [rad/s] and the shaft's time constant [s] (Eq. 3.1).
    p_charge : float
        The charge pressure the points were computed at [Pa].
    charge : ChargeCircuit
    """

    plant: SystemModel
    params: np.ndarray
    maps: tuple[CylinderMap, ...]
    eta_pump: float
    eta_regen: float
    n_max: float
    tau: float
    p_charge: float
    charge: ChargeCircuit
    _fns: dict = field(default_factory=dict, repr=False)

    @property
    def cylinders(self) -> tuple[str, ...]:
        """Cylinder names (netlist order)."""
        return tuple(m.cylinder for m in self.maps)

    def _spline(self, k: int, what: str) -> ca.Function:
        key = (k, what)
        if key not in self._fns:
            m = self.maps[k]
            self._fns[key] = ca.interpolant(f"{m.cylinder}_{what}", "bspline", [m.v], getattr(m, what))
        return self._fns[key]

    def power(self, k: int, v):
        """Hydraulic power ``P_k(v)`` [W] of cylinder ``k`` connected at ``v`` (numeric or CasADi).

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).

        Returns
        -------
        float or casadi.SX
            [W].
        """
        return self._spline(k, "p_hyd")(v)

    def omega(self, k: int, v):
        """Shaft-speed reference ``omega_k(v)`` [rad/s] that moves cylinder ``k`` at ``v``.

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).

        Returns
        -------
        float or casadi.SX
            [rad/s].
        """
        return self._spline(k, "omega_ref")(v)

    def charge_draw(self, k: int, v):
        """Flow ``q_k(v)`` [m^3/s] cylinder ``k`` draws from the charge line while connected at ``v``.

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).

        Returns
        -------
        float or casadi.SX
            [m^3/s].
        """
        return self._spline(k, "q_charge")(v)

    def electric_power(self, k: int, v: float) -> float:
        """Electric power [W] with the exact 0.90 / 0.86 rule at ``v`` (numeric).

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s].

        Returns
        -------
        float
            [W].
        """
        ph = float(self.power(k, v))
        return max(ph / self.eta_pump, ph * self.eta_regen)

    def speed_of(self, k: int, omega: float) -> float:
        """The piston speed [m/s] at which cylinder ``k`` moves at the steady shaft speed ``omega`` (inverse map).

        Parameters
        ----------
        k : int
            Cylinder index.
        omega : float
            Shaft speed [rad/s].

        Returns
        -------
        float
            [m/s].
        """
        m = self.maps[k]
        order = np.argsort(m.omega_ref)
        return float(np.interp(omega, m.omega_ref[order], m.v[order]))

    def bounds(self, k: int) -> tuple[float, float]:
        """Admissible piston speeds ``(v_min, v_max)`` of cylinder ``k`` while it is connected [m/s].

        Parameters
        ----------
        k : int
            Cylinder index.

        Returns
        -------
        tuple of float
            ``(v_min, v_max)`` [m/s].
        """
        return self.maps[k].v_min, self.maps[k].v_max

    def shaped_reference(self, omega_target: float, omega_now: float, slot: float) -> tuple[float, float, float]:
        """A two-level speed reference over one slot that inverts the shaft's lag (Eq. 3.1).

        ``r1`` for ``t_b = min(tau, slot / 2)``, then ``r2``, such that the speed reaches ``r2`` at ``t_b``
        (no transient after it) and its mean over the slot is ``omega_target``: with ``a = exp(-t_b/tau)``,
        ``omega(t_b) = r1 (1 - a) + omega_now a = r2`` and
        ``r1 t_b + (omega_now - r1) tau (1 - a) + r2 (slot - t_b) = omega_target slot``.

        Parameters
        ----------
        omega_target : float
            Mean shaft speed wanted over the slot [rad/s].
        omega_now : float
            Measured shaft speed at its start [rad/s].
        slot : float
            Slot length [s].

        Returns
        -------
        r1 : float
            First level [rad/s], within ``+-n_max``.
        r2 : float
            Second level [rad/s], within ``+-n_max``.
        t_b : float
            Length of the first level [s].
        """
        tb = min(self.tau, 0.5 * slot)
        a = math.exp(-tb / self.tau)
        c1 = tb - self.tau * (1.0 - a) + (1.0 - a) * (slot - tb)
        c0 = self.tau * (1.0 - a) + a * (slot - tb)
        lim = 0.99 * self.n_max
        r1 = float(np.clip((omega_target * slot - c0 * omega_now) / c1, -lim, lim))
        r2 = float(np.clip(r1 * (1.0 - a) + omega_now * a, -lim, lim))
        return r1, r2, tb


def _trim_branch(plant: SystemModel, cyl: str, position: float, speeds: np.ndarray, params: np.ndarray,
                 hold: dict, start) -> list:
    """Trim points along ``speeds``: each started from its neighbour (continuation from ``start``), else from
    the load's guesses in both quadrants of Fig. 3.2 (where the flow path changes quadrant, e.g. a light
    lift pushed out by the charge pressure over its area difference, ``omega(v)`` jumps between the
    chambers' areas and the neighbour is no start).  A speed where neither converges is left out (inside
    a quadrant change there may be no steady motion); beyond n_max none does."""
    points, guess = [], start.x
    for v in speeds:
        for x_guess in (guess, None):
            try:
                op = trim(plant, cylinder=cyl, speed=float(v), position=position, params=params, x_guess=x_guess,
                          hold=hold)
            except TrimError:
                continue
            points.append(op)
            guess = op.x
            break
    return points


def _cylinder_map(plant: SystemModel, k: int, params: np.ndarray, hold: dict, v_limit: float, n_points: int,
                  p_min: float, p_max: float) -> CylinderMap:
    topo = iehec_topology(plant, params)
    c = topo.cylinders[k]
    position = 0.5 * c.stroke
    half = np.linspace(0.0, v_limit, n_points)[1:]
    free = trim(plant, cylinder=c.name, speed=0.0, position=position, params=params)  # at rest the charge settles
    zero = trim(plant, cylinder=c.name, speed=0.0, position=position, params=params, hold=hold, x_guess=free.x)
    ups = _trim_branch(plant, c.name, position, half, params, hold, zero)
    downs = _trim_branch(plant, c.name, position, -half, params, hold, zero)
    pts = downs[::-1] + [zero] + ups
    v = np.array([op.x[plant.state(c.velocity_state)] for op in pts])
    om = np.array([op.input(f"{topo.pump}.omega_ref") for op in pts])
    nodes = main_nodes(plant)
    charge_valves = _charge_valves(plant)
    ph, hi, lo, qc = [], [], [], []
    for op in pts:
        y = plant.evaluate_outputs(op.x, op.u, op.p)
        ph.append(y[f"{topo.pump}.P_hyd"])
        qc.append(sum(sign * y[f"{name}.Q"] for name, sign in charge_valves))
        pr = [op.state(f"{n}.p") for n in nodes]
        hi.append(max(pr))
        lo.append(min(pr))
    hi, lo = np.array(hi), np.array(lo)
    ok = (hi <= p_max) & (lo >= p_min) & (np.abs(om) <= 0.99 * topo.n_max)
    i0 = len(downs)
    a = i0
    while a > 0 and ok[a - 1]:
        a -= 1
    b = i0
    while b < len(pts) - 1 and ok[b + 1]:
        b += 1
    return CylinderMap(c.name, v, om, np.array(ph), hi, lo, float(v[a]), float(v[b]), np.array(qc))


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


def _charge_valves(plant: SystemModel) -> list[tuple[str, float]]:
    """The check valves between the charge line and the IEHEC lines (the cylinders' differential flow)."""
    return [(c.name, s) for c, s in _on_charge(plant) if c.kind not in _SUPPLY_KINDS]


def _charge_circuit(plant: SystemModel, rest: np.ndarray, params: np.ndarray) -> ChargeCircuit:
    """The accumulator's oil and the net supply along the charge pressure, from the model's outputs."""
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


def build_reduced_model(plant: SystemModel, params: np.ndarray | None = None, *, v_max: float = 0.15,
                        p_min: float = 2e5, relief_margin: float = 20e5, n_points: int = 31,
                        verbose: bool = False) -> ReducedModel:
    """Derive the controller model from the full open-loop plant (see the module docstring).

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit (open loop, valve signal states), mass loads.
    params : ndarray, optional
        Its parameter vector (default ``plant.p0``): e.g. the controller's payload.
    v_max : float
        Piston speed limit [m/s] (the grid spans ``[-v_max, v_max]``).
    p_min, relief_margin : float
        Pressure bounds [Pa]: every main pressure in ``[p_min, relief setting - relief_margin]``.
    n_points : int
        Grid points per direction (0 included).
    verbose : bool
        Print the root finders' messages (captured otherwise: a trim start failing across a quadrant
        change is expected, the next start or the next speed is tried).

    Returns
    -------
    ReducedModel
        The per-cylinder maps, the charge circuit and the drive's numbers.
    """
    p = plant.p0.copy() if params is None else np.asarray(params, float)
    topo = iehec_topology(plant, p)
    hyd = plant.topology.at(p).hydraulics
    rest = trim(plant, cylinder=topo.cylinders[0].name, speed=0.0, position=0.5 * topo.cylinders[0].stroke, params=p)
    charge = [n for n in hyd.charge_nodes if f"{n}.p" in plant.state_index]
    hold = {f"{n}.p": rest.state(f"{n}.p") for n in charge}
    p_max = float(hyd.relief_setting) - relief_margin
    chatter = io.StringIO()  # KINSOL's warnings of the starts that fail where the flow path changes quadrant
    with contextlib.redirect_stderr(chatter), contextlib.redirect_stdout(chatter):
        maps = tuple(_cylinder_map(plant, k, p, hold, v_max, n_points, p_min, p_max)
                     for k in range(len(topo.cylinders)))
    if verbose:
        print(chatter.getvalue(), end="")
    return ReducedModel(plant, p, maps, float(topo.eta_pump), float(topo.eta_regen), float(topo.n_max),
                        float(topo.tau), float(next(iter(hold.values()), math.nan)), _charge_circuit(plant, rest.x, p))
