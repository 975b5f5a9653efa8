"""Load levels of a pose-dependent load: where the controller's per-cylinder maps are derived.

A mass load puts the same force on its cylinder wherever it is.  The crane's boom does not: the force
on each cylinder is its joint's gravity torque over the lever arm (thesis section 4.6, the model's outputs
``load.<slot>.F_gravity``), which changes with both cylinders' strokes (the lift carries about 15 to
35 kN over the stroke box with the 250 kg log).  In a quasi-steady motion the hydraulics see the pose
only through that force and the piston speed (chamber volumes do not enter a steady state), so the
maps ``P_k(v)`` of :mod:`~iehec_ocp.mpc.reduced` are derived at poses whose loads span the range and
the controller blends them linearly in the measured load.
"""

from __future__ import annotations

import itertools

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.signals import signal_function

__all__ = ["load_force_outputs", "level_poses"]


def load_force_outputs(plant: SystemModel) -> tuple[str, ...]:
    """The model outputs of the static load force on each cylinder [N] (netlist order; empty without them).

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit.

    Returns
    -------
    tuple of str
        ``load.<slot>.F_gravity`` per cylinder (the load's gravity over the lever arm), or ``()``.
    """
    load = plant.topology.load
    if load is None:
        return ()
    by_slot = {s.name: s.gravity_force for s in load.slots}
    names = tuple(by_slot.get(c.slot) for c in iehec_topology(plant, symbolic=True).cylinders)
    return names if all(n and n in plant.output_index for n in names) else ()


def level_poses(plant: SystemModel, params: np.ndarray, n_levels: int, box: tuple[float, float] = (0.1, 0.9),
                 n_grid: int = 5) -> tuple[list, list]:
    """Per cylinder, ``n_levels`` poses whose static loads on it span its range over the stroke box.

    The poses of a grid over the box (``box`` of each stroke, ``n_grid`` points per cylinder) whose load on
    the cylinder is nearest to ``n_levels`` loads evenly spread over its range there.

    Parameters
    ----------
    plant : SystemModel
        The IEHEC circuit.
    params : ndarray
        Its parameter vector (the payload).
    n_levels : int
        Levels per cylinder.
    box : tuple of float
        The stroke box [fractions of each stroke].
    n_grid : int
        Grid points per cylinder.

    Returns
    -------
    poses : list of list of dict
        Per cylinder, the poses (cylinder -> position [m]) in increasing load.
    loads : list of ndarray
        Per cylinder, their loads [N].  Both empty when no load depends on the pose (mass loads).
    """
    names = load_force_outputs(plant)
    topo = iehec_topology(plant, params)
    if not names or n_levels < 2:
        return [], []
    F = signal_function(plant, names, params)
    axes = [np.linspace(box[0] * c.stroke, box[1] * c.stroke, n_grid) for c in topo.cylinders]
    poses = [dict(zip(topo.names, (float(a) for a in pt), strict=True)) for pt in itertools.product(*axes)]
    loads = np.array([np.asarray(F(plant.state_with_positions(q, params))).ravel() for q in poses])
    spread = loads.max(axis=0) - loads.min(axis=0)
    if np.all(spread <= 0.01 * np.maximum(np.abs(loads).max(axis=0), 1.0)):
        return [], []
    level_poses, level_loads = [], []
    for k in range(len(topo.cylinders)):
        picks = []
        for f in np.linspace(loads[:, k].min(), loads[:, k].max(), n_levels):
            i = int(np.argmin(np.abs(loads[:, k] - f)))
            if i not in picks:
                picks.append(i)
        picks.sort(key=lambda i: loads[i, k])
        level_poses.append([poses[i] for i in picks])
        level_loads.append(np.array([loads[i, k] for i in picks]))
    return level_poses, level_loads
