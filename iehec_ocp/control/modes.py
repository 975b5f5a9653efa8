"""Valve modes of the time-shared IEHEC: the valve commands of a mode sequence and the
thesis's 100 ms alternation (section 7.1)."""

from __future__ import annotations

import math

import numpy as np

from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.topology import IehecTopology

__all__ = ["mode_schedule", "alternating_modes"]


def mode_schedule(topology: IehecTopology, times, modes, *, u_on: float | None = None,
                  valves_per_port: int | None = None) -> Schedule:
    """Valve commands for a sequence of modes.

    Parameters
    ----------
    topology : IehecTopology
        Circuit roles (which valves belong to which cylinder).
    times : array_like
        Start time of each mode [s].
    modes : array_like of int
        0 = all valves closed, k = cylinder k (1-based, netlist order) open.
    u_on : float, optional
        Command of an open valve [V] (default: the valves' ``u_max``).
    valves_per_port : int, optional
        Open only the first ``n`` valves of each port (default: all).

    Returns
    -------
    Schedule
        Commands for every on/off valve input.
    """
    u_on = topology.u_max if u_on is None else u_on
    if not isinstance(u_on, float | int | np.floating):
        raise TypeError("mode_schedule needs valve commands in volts: pass the topology at a parameter "
                        "vector (iehec_topology(system, params)), not the symbolic one")
    modes = np.asarray(modes, dtype=int)
    n_cyl = len(topology.cylinders)
    if modes.size and (modes.min() < 0 or modes.max() > n_cyl):
        raise ValueError(f"modes must be in 0..{n_cyl}, got {sorted(set(modes.tolist()))}")
    values = {}
    for k, c in enumerate(topology.cylinders, start=1):
        used = set(c.valves) if valves_per_port is None else \
            set(c.valves_A[:valves_per_port]) | set(c.valves_B[:valves_per_port])
        for v in c.valves:
            values[f"{v}.U_in"] = np.where(modes == k, u_on if v in used else 0.0, 0.0)
    return Schedule(np.asarray(times, float), values)


def alternating_modes(duration: float, period: float = 0.1, n_cylinders: int = 2,
                      t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's valve alternation: cylinder 1, 2, 1, ... each ``period`` s.

    Parameters
    ----------
    duration : float
        Length of the schedule [s].
    period : float, optional
        Time each cylinder is connected before the next one [s].
    n_cylinders : int, optional
        Number of cylinders taking turns.
    t0 : float, optional
        Start time [s].

    Returns
    -------
    times : numpy.ndarray
        Start times of the modes [s].
    modes : numpy.ndarray
        The mode from each start time on (1-based cylinder index).
    """
    n = int(math.ceil(duration / period - 1e-9))
    times = t0 + period * np.arange(n)
    return times, 1 + (np.arange(n) % n_cylinders)
