"""A calm, quasi-static warm start of the relaxation: the few-switch schedule as smooth motions.

The reference simulations (:mod:`~iehec_ocp.ocp.baselines`) are closed-loop runs of the full model;
on the crane they ring.  Lowering a boom with an asymmetric cylinder whose differential flow is
balanced by pilot-operated check valves (thesis Fig. 3.2, the lowering quadrant) is a relaxation
oscillator once the boom lags the pump: line 1 falls to the charge pressure, the pilot closes
``cvB``, the pump pressurises the rod side and drives the boom down until it is caught at the
relief (measured: at any constant lowering speed from 30 to 110 rad/s the lift chamber swings
between 25 and 260 bar, period 0.4 s).  Started from such a trajectory IPOPT stays in that basin
(hundreds of iterations, no convergence).  The optimum lowers smoothly; this start does too.

:func:`smooth_motion_guess` builds it from the blocks of a few-switch schedule shared by the time
each motion needs at its speed limit (:func:`speed_limits`: ``v_max``, ``n_max`` and the charge
supply of the differential flow): inside a block the connected cylinder moves to
its block target on a velocity profile with raised-cosine ramps (zero velocity and acceleration at
both ends), the others stand still.  Its states are those of a quasi-static motion:

* the load states from the positions and velocities (the load's ``slot_state_values``: a mass load's
  piston, the crane's joint angle and rate);
* every cylinder's chambers hold the static force against gravity (the load's gravity output at
  the pose), the low side at the charge pressure: ``F = p_A A_A - p_B A_B`` (Eq. 2.16, corrected);
* lines 1 and 2 at the pressures of the connected cylinder's chambers (the charge pressure when no
  cylinder is connected), each relief line at the running maximum of the lines feeding it (it is
  isolated by its check valves below that, Eq. 3.8);
* the shaft speed that delivers the line-1 chamber flow, ``omega = sigma A_1 v / (V_p eta_vol)``
  (Eq. 3.2 inverted).

Inertia, friction and the valve pressure drops are neglected: the collocation defects it leaves
are small and smooth, unlike those of a ringing trajectory.
"""

from __future__ import annotations

import math

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology
from iehec_ocp.ocp.baselines import straight_paths
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.signals import cylinder_positions, signal_function

__all__ = ["ramp_profile", "speed_limits", "few_switch_blocks", "mode_index", "smooth_motion_guess", "settle_pressures",
           "SAMPLES_PER_SLOT"]

#: Trajectory samples per slot of the warm start.
SAMPLES_PER_SLOT = 8


def ramp_profile(tau: np.ndarray, ramp: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised travel ``s(tau)`` in [0, 1] and its rate ``ds/dtau`` of a move with raised-cosine ramps.

    The velocity shape is ``g = (1 - cos(pi tau / r)) / 2`` on ``[0, r]``, 1 in the middle and the
    mirror image on ``[1 - r, 1]``; its integral is ``1 - r``, so ``s = G / (1 - r)``.

    Parameters
    ----------
    tau : ndarray
        Normalised time in [0, 1].
    ramp : float
        Ramp fraction ``r`` of each end, in (0, 0.5].

    Returns
    -------
    s : ndarray
        Travel fraction.
    ds : ndarray
        Its rate with respect to ``tau``.
    """
    tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
    r = float(np.clip(ramp, 1e-6, 0.5))

    def ramp_integral(u):  # integral of g over [0, u], u in [0, r]
        return 0.5 * (u - r / math.pi * np.sin(math.pi * u / r))

    g = np.where(tau < r, 0.5 * (1 - np.cos(math.pi * tau / r)),
                 np.where(tau > 1 - r, 0.5 * (1 - np.cos(math.pi * (1 - tau) / r)), 1.0))
    G = np.where(tau < r, ramp_integral(np.minimum(tau, r)),
                 np.where(tau > 1 - r, (1 - r) - ramp_integral(np.minimum(1 - tau, r)), r / 2 + (tau - r)))
    return G / (1 - r), g / (1 - r)


def speed_limits(model: SystemModel, topology: IehecTopology, problem: OcpProblem,
                 params: np.ndarray) -> dict[str, tuple[float, float]]:
    """Cylinder -> (speed limit extending, retracting) [m/s] of one cylinder connected alone, in steady state.

    The smallest of ``v_max``, the pump at ``n_max`` (``a_1 v = n_max V_p eta_vol``, Eq. 3.2) and the
    charge supply: the asymmetric cylinder's differential flow ``|a_1 - a_2| v`` is drawn from the charge
    line when the larger chamber fills (the lift extending, the tilt extending: its ports are reversed),
    and the boost pumps deliver only their flow ``q`` (spec section 1: 10 L/min; the 1 L accumulator
    buffers a fraction of a litre).

    Parameters
    ----------
    model : SystemModel
        The optimiser model (its boost pumps' flows).
    topology : IehecTopology
        The IEHEC roles (areas, displacement, ``n_max``).
    problem : OcpProblem
        The problem (``v_max``).
    params : ndarray
        Parameter vector of ``model``.

    Returns
    -------
    dict
        Cylinder -> (extending, retracting) speed limit [m/s].
    """
    topo = model.topology.at(params)
    boost = sum(model.quantity_value(f"{c.name}.q", params)
                for c in topo.of_kind("boost_pump")) or np.inf
    out = {}
    for c in topology.cylinders:
        v_pump = topology.n_max * topology.flow_per_radian / c.area_line1
        lims = []
        for direction in (1.0, -1.0):  # extending, retracting
            fills_line1 = direction * c.sign > 0  # the line-1 chamber grows: the pump delivers into line 1
            deficit = (c.area_line1 - c.area_line2) if fills_line1 else (c.area_line2 - c.area_line1)
            v_charge = boost / deficit if deficit > 0 else np.inf
            lims.append(float(min(problem.v_max, v_pump, v_charge)))
        out[c.name] = (lims[0], lims[1])
    return out


def few_switch_blocks(model: SystemModel, topology: IehecTopology, problem: OcpProblem, x0: np.ndarray,
                      params: np.ndarray, ramp_time: float) -> list[tuple[float, float, int | None, float]]:
    """(start, end, cylinder index or None, travel [m]) of a few-switch schedule within the speed limits.

    Between consecutive target times each moving cylinder is connected once (the straight paths of
    :func:`~iehec_ocp.ocp.baselines.straight_paths`), for a share of the interval in proportion to
    the time it needs at its speed limit (:func:`speed_limits`, the ramps included), whole slots; the
    last cylinder of one interval is the first of the next.

    Parameters
    ----------
    model : SystemModel
        The optimiser model.
    topology : IehecTopology
        The IEHEC roles at ``params``.
    problem : OcpProblem
        Targets, horizon, slots and ``v_max``.
    x0, params : ndarray
        Initial state and parameter vector of ``model``.
    ramp_time : float
        Length of each raised-cosine ramp [s].

    Returns
    -------
    list of (float, float, int or None, float)
        Block start and end [s], the connected cylinder's index in ``topology.cylinders`` (None: no
        cylinder moves in that interval) and its travel [m].
    """
    names = topology.names
    start = cylinder_positions(model, topology, x0, params)
    edges, vel = straight_paths(problem, start)
    ends = np.append(edges[1:], problem.horizon)
    limits = speed_limits(model, topology, problem, params)
    slot = problem.slot
    out, last = [], None
    for q, (a, b) in enumerate(zip(edges, ends, strict=True)):
        n_slots = int(round((b - a) / slot))
        moves = [(k, vel[c][q] * (b - a)) for k, c in enumerate(names) if abs(vel[c][q] * (b - a)) > 1e-9]
        if not moves or n_slots < 1:
            out.append((a, b, None, 0.0))
            continue
        if len(moves) > 1 and moves[-1][0] == last:
            moves = moves[::-1]
        need = []
        for k, dx in moves:
            v_lim = limits[names[k]][0 if dx > 0 else 1]
            r = min(ramp_time / max((b - a) / len(moves), 1e-9), 0.25)
            need.append(abs(dx) / (v_lim * (1 - r)))
        share = np.maximum(np.round(n_slots * np.array(need) / sum(need)).astype(int), 1)
        share[-1] = max(n_slots - share[:-1].sum(), 1)
        t_b = a
        for (k, dx), n in zip(moves, share, strict=True):
            out.append((t_b, min(t_b + n * slot, b), k, dx))
            t_b += n * slot
        last = moves[-1][0]
    return out


def mode_index(modes: tuple[Mode, ...], cylinder: str | None) -> int:
    """The mode that connects ``cylinder`` (its first variant), or 0 (all closed).

    Parameters
    ----------
    modes : tuple of Mode
        The modes (``modes[0]`` has every valve closed).
    cylinder : str or None
        Cylinder name; None for the mode with every valve closed.

    Returns
    -------
    int
        Index into ``modes``.
    """
    if cylinder is None:
        return 0
    return next(i for i, m in enumerate(modes) if m.cylinder == cylinder)


def _chamber_pressures(force: float, area_a: float, area_b: float, p_low: float) -> tuple[float, float]:
    """Chamber pressures holding ``force`` (+ pushes the rod out), the low side at ``p_low`` (Eq. 2.16)."""
    if force >= 0:
        return (force + p_low * area_b) / area_a, p_low
    return p_low, (p_low * area_a - force) / area_b


def smooth_motion_guess(model: SystemModel, topology: IehecTopology, problem: OcpProblem, modes: tuple[Mode, ...],
                        params: np.ndarray, x0: np.ndarray, *, ramp_time: float = 0.5,
                        p_max: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The quasi-static trajectory of the few-switch schedule with smooth motions (module docstring).

    Parameters
    ----------
    model : SystemModel
        The optimiser model (its states are set; ``model.topology`` names the roles).
    topology : IehecTopology
        The IEHEC roles at ``params``.
    problem : OcpProblem
        Targets, horizon and slots.
    modes : tuple of Mode
        The switching modes.
    params, x0 : ndarray
        Parameter vector and initial state of ``model``.
    ramp_time : float
        Length of each raised-cosine ramp [s] (at most a quarter of the block).
    p_max : float, optional
        Pressure cap of the guess [Pa] (the optimiser's bound).

    Returns
    -------
    t : ndarray (n,)
        Sample times [s].
    x : ndarray (n, nx)
        States (SI, ``model`` order).
    omega_ref : ndarray (N,)
        Mean shaft speed per slot [rad/s].
    weights : ndarray (N, M)
        One-hot mode weights per slot.
    """
    N = problem.n_slots
    t = np.linspace(0.0, problem.horizon, N * SAMPLES_PER_SLOT + 1)
    cyls = topology.cylinders
    start = cylinder_positions(model, topology, x0, params)
    pos = {c.name: np.full(t.size, start[c.name]) for c in cyls}
    vel = {c.name: np.zeros(t.size) for c in cyls}
    active = np.full(t.size, -1)
    for a, b, k, dx in few_switch_blocks(model, topology, problem, x0, params, ramp_time):
        inside = (t > a + 1e-12) & (t <= b + 1e-12)
        if k is None or not inside.any():
            continue
        c = cyls[k].name
        s, ds = ramp_profile((t - a) / (b - a), min(ramp_time / (b - a), 0.25))
        x_a = float(np.interp(a, t, pos[c]))
        seg = t > a + 1e-12
        pos[c][seg] = x_a + dx * s[seg]  # later blocks start from the end of this one
        vel[c][inside] = dx / (b - a) * ds[inside]
        active[inside] = k
    X = _assemble_states(model, topology, params, x0, t, pos, vel, active, p_max)
    U = np.array([model.inputs_with({f"{topology.pump}.omega_ref": float(X[i, model.state(f"{topology.pump}.omega")]),
                                     **modes[mode_index(modes, None if k < 0 else cyls[k].name)].commands})
                  for i, k in enumerate(active)])
    vstates = tuple(dict.fromkeys(model.state(s_.velocity_state) for s_ in model.topology.load.slots))
    accel = {k: np.gradient(X[:, k], t) for k in vstates}  # the profile's accelerations
    for _ in range(2):  # the relief lines follow the settled lines (isolated by their check valves below)
        X = settle_pressures(model, topology, params, X, U, accel)
        _relief_lines(model, topology, X, x0)
    omega = X[:, model.state(f"{topology.pump}.omega")]
    om_slot = np.array([np.mean(omega[i * SAMPLES_PER_SLOT + 1:(i + 1) * SAMPLES_PER_SLOT + 1]) for i in range(N)])
    w = np.zeros((N, len(modes)))
    for i in range(N):
        ks = active[i * SAMPLES_PER_SLOT + 1:(i + 1) * SAMPLES_PER_SLOT + 1]
        k = int(np.bincount(ks + 1).argmax()) - 1
        w[i, mode_index(modes, None if k < 0 else cyls[k].name)] = 1.0
    return t, X, om_slot, w


def _assemble_states(model: SystemModel, topology: IehecTopology, params: np.ndarray, x0: np.ndarray,
                     t: np.ndarray, pos: dict, vel: dict, active: np.ndarray, p_max: float | None) -> np.ndarray:
    """States along the motion: load states, static chamber pressures, lines, relief lines, shaft speed."""
    topo = model.topology
    load = topo.load
    cyls = topology.cylinders
    X = np.tile(np.asarray(x0, float), (t.size, 1))
    for c in cyls:
        slot = c.slot
        for i in range(t.size):
            for s, v in load.slot_state_values(model.param_names, params, slot, float(pos[c.name][i]),
                                                float(vel[c.name][i])).items():
                X[i, model.state(s)] = v
    gravity = tuple(load.slot(c.slot).gravity_force for c in cyls)
    F = np.zeros((t.size, len(cyls)))
    named = [(k, g) for k, g in enumerate(gravity) if g]
    if named:
        fn = signal_function(model, tuple(n for _, n in named), params).map(t.size)
        vals = np.asarray(fn(X.T), float).reshape(len(named), t.size)
        for (k, _), row in zip(named, vals, strict=True):
            F[:, k] = -row  # the cylinder holds the load against gravity
    charge = float(topo.at(params).hydraulics.charge_pressure)
    p_low = charge if math.isfinite(charge) else float(x0[model.state(f"{topology.line1}.p")])
    cap = np.inf if p_max is None else p_max
    lines = np.full((t.size, 2), p_low)
    for k, c in enumerate(cyls):
        for i in range(t.size):
            pa, pb = _chamber_pressures(F[i, k], c.area_piston, c.area_rod, p_low)
            pa, pb = min(pa, cap), min(pb, cap)
            X[i, model.state(f"{c.chamber_A}.p")] = pa
            X[i, model.state(f"{c.chamber_B}.p")] = pb
            if active[i] == k:
                lines[i] = (pa, pb) if c.sign > 0 else (pb, pa)  # line 1 feeds A unless the ports are reversed
    X[:, model.state(f"{topology.line1}.p")] = lines[:, 0]
    X[:, model.state(f"{topology.line2}.p")] = lines[:, 1]
    _relief_lines(model, topology, X, x0)
    om = np.zeros(t.size)
    for k, c in enumerate(cyls):
        on = active == k
        om[on] = c.sign * c.area_line1 * vel[c.name][on] / topology.flow_per_radian  # Eq. 3.2 inverted
    X[:, model.state(f"{topology.pump}.omega")] = np.clip(om, -topology.n_max, topology.n_max)
    return X


def _relief_lines(model: SystemModel, topology: IehecTopology, X: np.ndarray, x0: np.ndarray) -> None:
    """Each relief line at the running maximum of lines 1 and 2 (its check valves close below it, Eq. 3.8)."""
    lines = np.maximum(X[:, model.state(f"{topology.line1}.p")], X[:, model.state(f"{topology.line2}.p")])
    for node in model.topology.hydraulics.relief_lines:
        k = model.state_index.get(f"{node}.p")
        if k is not None:
            X[:, k] = np.maximum.accumulate(np.maximum(lines, x0[k]))


def settle_pressures(model: SystemModel, topology: IehecTopology, params: np.ndarray, X: np.ndarray,
                     U: np.ndarray, accel: dict[int, np.ndarray] | None = None, *,
                     iterations: int = 40) -> np.ndarray:
    """Settle the pressures of a trajectory on the model's own equations, sample by sample.

    The line, charge and chamber pressures at each sample are made quasi-steady (``dp/dt = 0``,
    Eq. 3.5, 3.6) and the load's velocity states accelerate as ``accel`` says (the equations of
    motion with the cylinder forces, Eq. 2.16), the other states and the inputs held: damped
    Gauss-Newton (Levenberg-Marquardt).

    A static force balance leaves out the valve pressure drops that carry the flows, friction and
    inertia; the line nodes are stiff (a 1 bar error is a defect of about 1 in the collocation's
    scaled states) and the tilt boom light (a 1 kN error is 1 m/s^2), so both come from the model.
    Directions without a restoring term keep their starting value (the damping holds them).

    Parameters
    ----------
    model : SystemModel
        The optimiser model.
    topology : IehecTopology
        The IEHEC roles (lines, cylinders' chambers).
    params : ndarray
        Parameter vector of ``model``.
    X : ndarray (n, nx)
        States at the samples (SI); the pressures are the starting point.
    U : ndarray (n, nu)
        Inputs at the samples.
    accel : dict, optional
        State index of a load velocity state -> its target derivative at each sample.
    iterations : int
        Gauss-Newton iterations.

    Returns
    -------
    ndarray (n, nx)
        ``X`` with the settled pressures.
    """
    import casadi as ca

    nodes = [topology.line1, topology.line2, *model.topology.hydraulics.charge_nodes]
    nodes += [n for c in topology.cylinders for n in (c.chamber_A, c.chamber_B)]
    free = [model.state(f"{n}.p") for n in dict.fromkeys(nodes) if f"{n}.p" in model.state_index]
    nom = np.asarray(model.state_nominal, float)[free]
    z = ca.SX.sym("z", len(free))
    xs = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    full = ca.vertcat(*[z[free.index(i)] * nom[free.index(i)] if i in free else xs[i] for i in range(model.nx)])
    r = ca.substitute(model.xdot, ca.vertcat(model.x, model.u, model.p), ca.vertcat(full, u, ca.DM(params)))
    accel = accel or {}
    mech = list(accel)
    nom_all = np.asarray(model.state_nominal, float)
    a = ca.SX.sym("a", max(len(mech), 1))
    rows = [r[i] / nom[k] for k, i in enumerate(free)]
    rows += [(r[i] - a[k]) / nom_all[i] for k, i in enumerate(mech)]
    r = ca.vertcat(*rows) * 1e-3  # scaled rates over 1 ms
    F = ca.Function("settle", [z, xs, u, a], [r, ca.jacobian(r, z)]).map(X.shape[0])
    Z = (X[:, free] / nom).T
    A_t = np.vstack([accel[k] for k in mech]) if mech else np.zeros((1, X.shape[0]))
    n_r = len(rows)
    for _ in range(iterations):
        R, J = F(Z, X.T, U.T, A_t)
        R = np.asarray(R, float)
        J = np.asarray(J, float).reshape(n_r, X.shape[0], len(free)).transpose(1, 0, 2)
        step = np.zeros_like(Z)
        for i in range(X.shape[0]):
            A = J[i].T @ J[i]
            step[:, i] = -np.linalg.solve(A + 1e-6 * np.diag(np.diag(A)) + 1e-8 * np.eye(len(free)), J[i].T @ R[:, i])
        Z = Z + np.clip(step, -0.5, 0.5)  # at most 5 bar per iteration
    out = X.copy()
    out[:, free] = np.clip(Z.T * nom, 0.0, None)
    return out
