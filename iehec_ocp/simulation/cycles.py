"""Work cycles of the thesis (chapter 7; reference circuit, section 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.topology import IehecTopology

__all__ = ["Cycle", "thesis_cycle", "direction_signal", "comparison_cycle_iehec",
           "comparison_cycle_conventional", "comparison_targets", "CYCLES"]


@dataclass(frozen=True)
class Cycle:
    """A work cycle: the input schedule of the closed loop and its length.

    Attributes
    ----------
    name : str
        Cycle name.
    schedule : Schedule
        Inputs of the closed-loop system (velocity references and valve
        commands).
    duration : float
        Length [s].
    description : str
        One line, what the cycle does (for reports).
    """

    name: str
    schedule: Schedule
    duration: float
    description: str = ""


def direction_signal(t, half_period: float = 5.0) -> np.ndarray:
    """The IEHEC direction signal of Fig. 7.1: +1 for 5 s, -1 for 5 s, repeated.

    Parameters
    ----------
    t : float or array_like
        Time [s].
    half_period : float, optional
        Time between reversals [s].

    Returns
    -------
    numpy.ndarray
        +1 or -1 at each ``t``, same shape as ``t``.
    """
    t = np.asarray(t, float)
    return np.where(np.floor(t / half_period + 1e-9) % 2 == 0, 1.0, -1.0)


def thesis_cycle(topology: IehecTopology, *, duration: float = 20.0, speed: float = 0.1,
                 half_period: float = 5.0, valve_period: float = 0.1) -> Cycle:
    """The thesis's 20 s cycle (Fig. 7.1-7.6, reference circuit section 3).

    Direction +1 for ``half_period``, -1 for ``half_period``, repeated; the
    fast on/off valves alternate every ``valve_period`` (cylinder 1 first,
    never both open).  Velocity reference of each cylinder: the direction
    times ``speed`` in the pumping sense (positive pumping extends a cylinder
    whose piston chamber is on line 1 and retracts one whose rod chamber is).

    Parameters
    ----------
    topology : IehecTopology
        Roles of the circuit's parts.
    duration : float
        Cycle length [s].
    speed : float
        Piston speed of the reference [m/s] (below the 0.15 m/s limit).
    half_period : float
        Time between direction reversals [s].
    valve_period : float
        Valve alternation sample time [s].

    Returns
    -------
    Cycle
        The schedule (valve commands and ``<cyl>.v_ref`` [m/s]) and its duration [s].
    """
    if not 0 < speed <= 0.15:
        raise ValueError(f"speed = {speed} m/s: must be in (0, 0.15] (thesis piston speed limit)")
    times, modes = alternating_modes(duration, valve_period, len(topology.cylinders))
    valves = mode_schedule(topology, times, modes)
    rev = half_period * np.arange(int(np.ceil(duration / half_period)))
    d = direction_signal(rev, half_period)
    refs = Schedule(rev, {f"{c.name}.v_ref": c.sign * speed * d for c in topology.cylinders})
    return Cycle("thesis", valves.merged(refs), duration,
                 f"thesis chapter 7 cycle: direction +-1 every {half_period:g} s, valves "
                 f"alternating every {valve_period * 1e3:g} ms, {speed:g} m/s reference")


def comparison_targets(signs: dict[str, int], x0: dict[str, float], travel: float = 0.2,
                       phase: float = 5.0) -> list[tuple[float, dict[str, float]]]:
    """Target positions of the comparison cycle: (time [s], cylinder -> x [m]).

    Each cylinder travels ``travel`` in its lifting direction (``sign``: +1
    extends, -1 retracts) by ``phase`` and is back at its start by
    ``2 phase``.

    Parameters
    ----------
    signs : dict
        Cylinder name -> lifting direction (+1 extends, -1 retracts).
    x0 : dict
        Cylinder name -> start position [m].
    travel : float, optional
        Distance each cylinder travels [m].
    phase : float, optional
        Duration of each way [s].

    Returns
    -------
    list of (float, dict)
        ``(time [s], cylinder -> target position [m])`` at the far end and back at the start.
    """
    out = {c: x0[c] + signs[c] * travel for c in signs}
    return [(phase, out), (2 * phase, dict(x0))]


def comparison_cycle_iehec(topology: IehecTopology, *, travel: float = 0.2, phase: float = 5.0,
                           valve_period: float = 0.1) -> Cycle:
    """Comparison cycle (thesis section 7.4) for the time-shared IEHEC circuit.

    Inputs of :func:`~iehec_ocp.control.position.close_iehec_position_loop`:
    both cylinders follow ramps of ``travel / phase`` in their lifting
    direction (positive pumping: extends a piston-on-line-1 cylinder, retracts
    a rod-on-line-1 one) for ``phase`` seconds and back, while the valves
    alternate every ``valve_period``.

    Parameters
    ----------
    topology : IehecTopology
        Roles of the circuit's parts (valves, line of each chamber).
    travel : float, optional
        Distance each cylinder travels [m].
    phase : float, optional
        Duration of each way [s].
    valve_period : float, optional
        Valve alternation period [s].

    Returns
    -------
    Cycle
        The schedule (valve commands and the ramp speeds ``<cyl>.v_avg`` [m/s]) and its duration ``2 phase``
        [s].
    """
    duration = 2 * phase
    times, modes = alternating_modes(duration, valve_period, len(topology.cylinders))
    valves = mode_schedule(topology, times, modes)
    v = travel / phase
    refs = Schedule(np.array([0.0, phase]),
                    {f"{c.name}.v_avg": np.array([c.sign * v, -c.sign * v]) for c in topology.cylinders})
    return Cycle("comparison", valves.merged(refs), duration,
                 f"comparison cycle (thesis 7.4): each cylinder {travel:g} m in {phase:g} s and back; "
                 f"valves alternating every {valve_period * 1e3:g} ms")


def comparison_cycle_conventional(cylinders: dict[str, int], *, travel: float = 0.2,
                                  phase: float = 5.0) -> Cycle:
    """Comparison cycle for the conventional circuit: one valve after the other.

    Thesis Fig. 7.10: in each phase the first cylinder travels ``travel`` in
    ``phase / n`` seconds while the others hold, then the next.  ``cylinders``
    maps each cylinder (in order) to its lifting direction (+1 extend, -1
    retract).  Inputs of
    :func:`~iehec_ocp.control.position.close_valve_position_loop`.

    Parameters
    ----------
    cylinders : dict
        Cylinder name -> lifting direction (+1 extends, -1 retracts), in the order they move.
    travel : float, optional
        Distance each cylinder travels [m].
    phase : float, optional
        Duration of each way, shared by the cylinders [s].

    Returns
    -------
    Cycle
        The schedule of the ramp speeds ``<cyl>.v_avg`` [m/s] and its duration ``2 phase`` [s].
    """
    names = list(cylinders)
    n = len(names)
    window = phase / n
    v = travel / window
    times, vals = [], {f"{c}.v_avg": [] for c in names}
    for ph, direction in ((0, 1), (1, -1)):
        for k, c in enumerate(names):
            times.append(ph * phase + k * window)
            for other in names:
                vals[f"{other}.v_avg"].append(direction * cylinders[c] * v if other == c else 0.0)
    return Cycle("comparison", Schedule(np.array(times), {k: np.array(a) for k, a in vals.items()}),
                 2 * phase, f"comparison cycle (thesis 7.4, Fig. 7.10): each cylinder {travel:g} m in "
                 f"{window:g} s, one valve after the other, and back")


#: Cycle builders by name (CLI ``--cycle``).
CYCLES = {"thesis": thesis_cycle, "comparison": comparison_cycle_iehec}
