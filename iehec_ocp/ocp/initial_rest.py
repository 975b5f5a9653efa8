"""A settled initial state: the holding chambers at the pressures that hold the load at rest.

A model file's initial state has every chamber at one pressure (the 20 bar charge).  That is
not a static equilibrium of a load under gravity: with the valves closed the crane's booms
drop onto their trapped oil and ring (measured on the crane tip path: ``tilt_B.p`` from 20 to
2.1 bar within 12 ms, ``lift_A.p`` up to 154 bar, at about 25 Hz), far faster than the
optimiser's 100 ms collocation elements resolve.  With ``[problem] settled = true`` the problem
starts instead in the static equilibrium with closed valves and the pump stopped: for each
cylinder the chamber whose pressure opposes gravity (the holding side) is set so that no joint
accelerates: each generalised force ``Q`` of Lagrange's equations ``M(q) qdd = Q`` is zero (at
rest ``Q_k`` is joint k's torque balance alone; a mass load: its rates' derivatives, Eq. 2.16).
The other chamber keeps its pressure.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology
from iehec_ocp.ocp.models import mass_matrix_rows

__all__ = ["holding_state"]


def holding_state(plant: SystemModel, topology: IehecTopology, params: np.ndarray, x0: np.ndarray, *,
                  iterations: int = 30) -> np.ndarray:
    """The initial state with each cylinder's holding chamber at the pressure that holds the load.

    Valves closed and the pump stopped; the holding side of a cylinder is the chamber a Newton step
    on that cylinder's own rate would raise (sign-safe for any lever arm).  Newton's method on all
    holding pressures at once (the joints are coupled through the mass matrix).

    Parameters
    ----------
    plant : SystemModel
        The full model.
    topology : IehecTopology
        Its IEHEC roles at ``params`` (cylinders, chambers, valve inputs, pump).
    params : numpy.ndarray
        Parameter vector of ``plant``.
    x0 : numpy.ndarray
        The initial state (SI, ``plant`` order) at rest.
    iterations : int, optional
        Newton iterations.

    Returns
    -------
    numpy.ndarray
        ``x0`` with the holding chambers' pressures.

    Raises
    ------
    ValueError
        The holding pressures do not hold the load (names the largest joint acceleration) or are
        negative (the load cannot be held with the other chamber at its pressure).
    """
    u = plant.u0.copy()
    for name in topology.valve_inputs:
        u[plant.input(name)] = 0.0
    u[plant.input(f"{topology.pump}.omega_ref")] = 0.0
    rates = [plant.state(s.velocity_state) for s in plant.topology.load.slots]
    by_slot = {c.slot: c for c in topology.cylinders}
    x, sym = np.asarray(x0, float).copy(), ca.SX.sym("x", plant.nx)
    lagrange = mass_matrix_rows(plant)
    if lagrange is not None:  # M(q) qdd = Q: at rest each Q_k is joint k's torque balance alone (no coupling)
        forces = dict(zip(lagrange[0], ca.vertsplit(lagrange[2]), strict=True))
        rows = [forces[r] for r in rates]
    else:  # a diagonal mass: the rates' derivatives
        rows = [plant.xdot[r] for r in rates]
    acc = ca.substitute(ca.vertcat(*rows), ca.vertcat(plant.x, plant.u, plant.p),
                        ca.vertcat(sym, ca.DM(u), ca.DM(params)))
    grad = ca.Function("grad", [sym], [acc, ca.jacobian(acc, sym)])
    a0, J0 = (np.asarray(v, float) for v in grad(x))
    hold = []
    for k, s in enumerate(plant.topology.load.slots):
        c = by_slot[s.name]
        i_a = plant.state(f"{c.chamber_A}.p")
        # a Newton step on this rate alone raises the A side when -a / (da/dp_A) > 0
        hold.append(i_a if -a0[k, 0] / J0[k, i_a] > 0 else plant.state(f"{c.chamber_B}.p"))
    scale = 1e7  # Pa: the pressures' magnitude, for a well-scaled Newton matrix
    for _ in range(iterations):
        a, J = (np.asarray(v, float) for v in grad(x))
        x[hold] -= np.linalg.solve(J[:, hold] * scale, a.ravel()) * scale
    a = np.asarray(grad(x)[0], float).ravel()
    worst = int(np.argmax(np.abs(a)))
    if not np.all(np.isfinite(x)) or abs(a[worst]) > 1e-9 * max(1.0, np.max(np.abs(a0))):
        raise ValueError(f"no holding pressures hold the load at rest: the balance of "
                         f"{plant.state_names[rates[worst]]} is off by {a[worst]:.3g}")
    if np.any(x[hold] < 0):
        bad = [plant.state_names[i] for i in hold if x[i] < 0]
        raise ValueError(f"the load cannot be held at rest with the valves closed: {bad} would be below 0 Pa")
    return x
