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
comes from the model and its parameter vector.

A load whose force on a cylinder depends on the pose (the crane, :mod:`~iehec_ocp.mpc.load_levels`) gets
these maps at :data:`LOAD_LEVELS` poses per cylinder whose static loads span its range over the stroke
box; the controller blends them linearly in the load measured at each step
(:meth:`ReducedModel.schedule`).  tests/test_mpc_crane.py checks the blend against trims of the full
crane at other poses.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.analysis.operating_point import TrimError
from iehec_ocp.analysis.trim import trim
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.charge import RESERVE, ChargeCircuit, charge_circuit, charge_valves
from iehec_ocp.mpc.load_levels import level_poses, load_force_outputs

__all__ = ["CylinderMap", "ChargeCircuit", "ReducedModel", "build_reduced_model", "main_nodes", "RESERVE",
           "LOAD_LEVELS"]

#: Load levels per cylinder of a load whose forces depend on the pose (the crane): the maps are linear in
#: the load between them (tests/test_mpc_crane.py checks them against trims at other poses).
LOAD_LEVELS = 3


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
    levels : tuple of tuple of CylinderMap
        Per cylinder, its maps at the load levels (a pose-dependent load, the crane; one per cylinder, its
        ``maps`` entry, for mass loads).
    loads : tuple of ndarray
        Per cylinder, the static load force of each level [N] (increasing; ``[nan]`` for one level).
    load_outputs : tuple of str
        The model outputs of those forces (empty for one level).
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
    levels: tuple[tuple[CylinderMap, ...], ...] = ()
    loads: tuple[np.ndarray, ...] = ()
    load_outputs: tuple[str, ...] = ()
    _fns: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if not self.levels:
            self.levels = tuple((m,) for m in self.maps)
            self.loads = tuple(np.array([math.nan]) for _ in self.maps)

    @property
    def cylinders(self) -> tuple[str, ...]:
        """Cylinder names (netlist order)."""
        return tuple(m.cylinder for m in self.maps)

    @property
    def n_levels(self) -> int:
        """Load levels per cylinder (1: the load does not depend on the pose)."""
        return max(len(lv) for lv in self.levels)

    def schedule(self, forces: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The level weights and speed bounds at the measured static loads (linear in the load between levels).

        Parameters
        ----------
        forces : ndarray (n_cyl,) or None
            Static load force on each cylinder [N] (the outputs :attr:`load_outputs` at the measured state);
            None or one level: the nominal maps.

        Returns
        -------
        lam : ndarray (n_cyl, n_levels)
            Weights of the levels' maps (hat functions of the load, clipped to the levels' range; rows sum to 1).
        v_min, v_max : ndarray (n_cyl,)
            Admissible speeds while connected [m/s], interpolated the same way.
        """
        L = self.n_levels
        lam = np.zeros((len(self.maps), L))
        for k, f_k in enumerate(self.loads):
            if forces is None or len(f_k) == 1:
                lam[k, min(len(f_k) // 2, L - 1)] = 1.0
                continue
            eye = np.eye(len(f_k))
            lam[k, :len(f_k)] = [np.interp(float(forces[k]), f_k, eye[j]) for j in range(len(f_k))]
        lo = np.array([sum(w * m.v_min for w, m in zip(lam[k], lv, strict=False)) for k, lv in enumerate(self.levels)])
        hi = np.array([sum(w * m.v_max for w, m in zip(lam[k], lv, strict=False)) for k, lv in enumerate(self.levels)])
        return lam, lo, hi

    def _spline(self, k: int, what: str, j: int | None = None) -> ca.Function:
        key = (k, what, j)
        if key not in self._fns:
            m = self.maps[k] if j is None else self.levels[k][j]
            self._fns[key] = ca.interpolant(f"{m.cylinder}_{what}_{j}", "bspline", [m.v], getattr(m, what))
        return self._fns[key]

    def _blend(self, k: int, what: str, v, lam):
        """The map ``what`` of cylinder ``k`` at ``v``: nominal (``lam`` None) or the levels weighted by ``lam``."""
        if lam is None:
            return self._spline(k, what)(v)
        return sum(lam[j] * self._spline(k, what, j)(v) for j in range(len(self.levels[k])))

    def power(self, k: int, v, lam=None):
        """Hydraulic power ``P_k(v)`` [W] of cylinder ``k`` connected at ``v`` (numeric or CasADi).

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).
        lam : sequence, optional
            Level weights of cylinder ``k`` (numeric or CasADi; :meth:`schedule`); default the nominal map.

        Returns
        -------
        float or casadi.SX
            [W].
        """
        return self._blend(k, "p_hyd", v, lam)

    def omega(self, k: int, v, lam=None):
        """Shaft-speed reference ``omega_k(v)`` [rad/s] that moves cylinder ``k`` at ``v``.

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).
        lam : sequence, optional
            Level weights of cylinder ``k`` (numeric or CasADi; :meth:`schedule`); default the nominal map.

        Returns
        -------
        float or casadi.SX
            [rad/s].
        """
        return self._blend(k, "omega_ref", v, lam)

    def charge_draw(self, k: int, v, lam=None):
        """Flow ``q_k(v)`` [m^3/s] cylinder ``k`` draws from the charge line while connected at ``v``.

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s] (numeric or CasADi).
        lam : sequence, optional
            Level weights of cylinder ``k`` (numeric or CasADi; :meth:`schedule`); default the nominal map.

        Returns
        -------
        float or casadi.SX
            [m^3/s].
        """
        return self._blend(k, "q_charge", v, lam)

    def electric_power(self, k: int, v: float, lam=None) -> float:
        """Electric power [W] with the exact 0.90 / 0.86 rule at ``v`` (numeric).

        Parameters
        ----------
        k : int
            Cylinder index (netlist order).
        v : float or casadi.SX
            Piston speed while connected [m/s].
        lam : sequence, optional
            Level weights of cylinder ``k`` (numeric or CasADi; :meth:`schedule`); default the nominal map.

        Returns
        -------
        float
            [W].
        """
        ph = float(self.power(k, v, lam))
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
                 hold: dict, start, base: dict | None = None) -> list:
    """Trim points ``(v, point)`` along ``speeds``: each started from its neighbour (continuation from
    ``start``), else from the load's guesses in both quadrants of Fig. 3.2 (where the flow path changes
    quadrant, e.g. a light lift pushed out by the charge pressure over its area difference, ``omega(v)``
    jumps between the chambers' areas and the neighbour is no start).  A speed where neither converges is
    left out (inside a quadrant change there may be no steady motion); beyond n_max none does."""
    points, guess = [], start.x
    for v in speeds:
        for x_guess in (guess, base):  # base: the pose (None: the load's guesses at the initial state)
            try:
                op = trim(plant, cylinder=cyl, speed=float(v), position=position, params=params, x_guess=x_guess,
                          hold=hold)
            except TrimError:
                continue
            points.append((float(v), op))
            guess = op.x
            break
    return points


def _cylinder_map(plant: SystemModel, k: int, params: np.ndarray, hold: dict, v_limit: float, n_points: int,
                  p_min: float, p_max: float, pose: dict | None = None) -> CylinderMap:
    """The map of cylinder ``k`` at ``pose`` (cylinder -> position [m]; default its mid-stroke, the others
    at the model's initial state): the others rest there, which sets the load a pose-dependent load puts on
    cylinder ``k`` (the crane)."""
    topo = iehec_topology(plant, params)
    c = topo.cylinders[k]
    position = float(pose[c.name]) if pose else 0.5 * c.stroke
    base = None
    if pose:  # the load's states at the pose (the pressures guessed from its load by the trim)
        xp, x0 = plant.state_with_positions(pose, params), plant.x0
        base = {n: float(xp[i]) for n, i in plant.state_index.items() if xp[i] != x0[i]}
    half = np.linspace(0.0, v_limit, n_points)[1:]
    free = trim(plant, cylinder=c.name, speed=0.0, position=position, params=params,
                x_guess=base)  # at rest the charge settles
    zero = trim(plant, cylinder=c.name, speed=0.0, position=position, params=params, hold=hold, x_guess=free.x)
    ups = _trim_branch(plant, c.name, position, half, params, hold, zero, base)
    downs = _trim_branch(plant, c.name, position, -half, params, hold, zero, base)
    pts = downs[::-1] + [(0.0, zero)] + ups
    v = np.array([s for s, _ in pts])  # the piston speed the trim moves at (a state of a mass load only)
    pts = [op for _, op in pts]
    om = np.array([op.input(f"{topo.pump}.omega_ref") for op in pts])
    # the bounds of the offline problem on the nodes this mode moves: both lines and the connected cylinder's
    # chambers (the others' closed chambers hold whatever the trim's guess left there, independent of v)
    nodes = [n for n in main_nodes(plant) if n in (topo.line1, topo.line2, c.chamber_A, c.chamber_B)]
    valves = charge_valves(plant)
    ph, hi, lo, qc = [], [], [], []
    for op in pts:
        y = plant.evaluate_outputs(op.x, op.u, op.p)
        ph.append(y[f"{topo.pump}.P_hyd"])
        qc.append(sum(sign * y[f"{name}.Q"] for name, sign in valves))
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


def build_reduced_model(plant: SystemModel, params: np.ndarray | None = None, *, v_max: float = 0.15,
                        p_min: float = 2e5, relief_margin: float = 20e5, n_points: int = 31,
                        n_levels: int = LOAD_LEVELS, verbose: bool = False) -> ReducedModel:
    """Derive the controller model from the full open-loop plant (see the module docstring).

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit (open loop, valve signal states), mass loads or the crane.
    params : ndarray, optional
        Its parameter vector (default ``plant.p0``): e.g. the controller's payload.
    v_max : float
        Piston speed limit [m/s] (the grid spans ``[-v_max, v_max]``).
    p_min, relief_margin : float
        Pressure bounds [Pa]: every main pressure in ``[p_min, relief setting - relief_margin]``.
    n_points : int
        Grid points per direction (0 included).
    n_levels : int
        Load levels per cylinder where the load depends on the pose (the crane, module docstring); a
        mass load has one.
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
    poses, loads = level_poses(plant, p, n_levels)
    with contextlib.redirect_stderr(chatter), contextlib.redirect_stdout(chatter):
        if poses:  # the crane: maps per load level, the nominal one at the initial pose's level
            levels = tuple(tuple(_cylinder_map(plant, k, p, hold, v_max, n_points, p_min, p_max, q) for q in poses[k])
                           for k in range(len(topo.cylinders)))
            maps = tuple(lv[len(lv) // 2] for lv in levels)
        else:
            maps = tuple(_cylinder_map(plant, k, p, hold, v_max, n_points, p_min, p_max)
                         for k in range(len(topo.cylinders)))
            levels, loads = (), ()
    if verbose:
        print(chatter.getvalue(), end="")
    return ReducedModel(plant, p, maps, float(topo.eta_pump), float(topo.eta_regen), float(topo.n_max),
                        float(topo.tau), float(next(iter(hold.values()), math.nan)), charge_circuit(plant, rest.x, p),
                        levels, tuple(loads), load_force_outputs(plant) if poses else ())
