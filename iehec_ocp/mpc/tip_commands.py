"""Tip-velocity commands of the crane: the grapple's velocity in the crane plane, mapped to piston speeds.

A crane command file may give ``tip.vx``, ``tip.vz`` [m/s] (base frame, z up) instead of the piston
speeds: the Cartesian joystick of thesis section 5.5.  Two mappings, both from the model's own
kinematics:

* **the references** (:func:`resolve_tip_commands`): the tip velocity integrated from the measured start
  tip (the model's outputs ``load.tip_x``, ``load.tip_y``) to a tip path, each slot boundary's point
  mapped to strokes by the load's inverse kinematics (closed form, thesis section 4.5, with the
  singularity band of section 4.7): a cylinder trace whose speeds are the stroke differences per slot, so
  the references integrate exactly to the strokes of the path (no drift).  A point out of reach, at a
  singular pose or beyond a stroke is refused, naming the file, the row and the point;
* **the commands at the measured pose** (:func:`piston_speeds`): ``v = J(x)^-1 v_tip`` with the tip's
  Jacobian with respect to the strokes at the measured strokes (finite differences of the tip outputs,
  :func:`~iehec_ocp.ocp.tip_targets.tip_jacobian`), the joystick's mapping (Eq. 4.35), used for the
  held-command horizon of each step.  Near a singular pose (the tip directions of the two strokes nearly
  parallel, ``|sin| <`` :data:`SINGULAR_SINE`) it raises; the loop then uses the path's speeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from iehec_ocp.io.schedule import Schedule, ScheduleError
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.signals import signal_function
from iehec_ocp.ocp.tip_targets import TIP_OUTPUTS, tip_jacobian

__all__ = ["TipCommands", "TIP_COLUMNS", "SINGULAR_SINE", "tip_commands_from_schedule", "resolve_tip_commands",
           "piston_speeds", "has_tip", "tip_tracking", "held_row"]

#: Tip-velocity columns of a crane command file [m/s] (base frame, z up).
TIP_COLUMNS = ("tip.vx", "tip.vz")
#: Smallest ``|sin|`` of the angle between the tip's directions of motion per stroke (the columns of its
#: Jacobian) at which tip commands are mapped: the load's tip-target band (about 3 deg).
SINGULAR_SINE = 0.05


def held_row(times: np.ndarray, t: float) -> int:
    """The row of commands held between rows that is in force at ``t``: the last with ``times <= t``.

    Parameters
    ----------
    times : ndarray
        Increasing row times [s].
    t : float
        Time [s] (a row starting within 1e-12 s of it counts as started).

    Returns
    -------
    int
        The row index (0 before the first row).
    """
    return max(int(np.searchsorted(times, t + 1e-12, side="right")) - 1, 0)


@dataclass(frozen=True)
class TipCommands:
    """Tip-velocity commands held between rows.

    Attributes
    ----------
    times : ndarray (n,)
        Row times [s], the first 0.
    velocities : ndarray (n, 2)
        ``(vx, vz)`` per row [m/s].
    source : str
        The file, for messages.
    rows : tuple of str
        Each row's name in messages (file line).
    """

    times: np.ndarray
    velocities: np.ndarray
    source: str
    rows: tuple[str, ...]

    def at(self, t: float) -> np.ndarray:
        """The tip velocity in force at ``t`` [m/s].

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        ndarray (2,)
            ``(vx, vz)`` [m/s].
        """
        return self.velocities[held_row(self.times, t)].copy()

    def row(self, t: float) -> str:
        """The name of the row in force at ``t`` (for messages).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        str
            E.g. ``"line 4"``.
        """
        return self.rows[held_row(self.times, t)]


def has_tip(plant: SystemModel) -> bool:
    """Whether the model has a tip (its outputs ``load.tip_x``, ``load.tip_y``: the crane).

    Parameters
    ----------
    plant : SystemModel
        The model.

    Returns
    -------
    bool
        True for a load with a tip.
    """
    return plant.topology.load is not None and all(n in plant.output_index for n in TIP_OUTPUTS)


def tip_commands_from_schedule(plant: SystemModel, sched: Schedule, path: str | Path | None) -> TipCommands:
    """Validate the tip columns of a command schedule (the caller checked the first row and the columns).

    Parameters
    ----------
    plant : SystemModel
        The circuit (it must have a tip).
    sched : Schedule
        Columns among :data:`TIP_COLUMNS`.
    path : str or Path or None
        The file, for messages.

    Returns
    -------
    TipCommands
        The commands (a missing column is 0).

    Raises
    ------
    ScheduleError
        The model has no tip (naming the column and the model).
    """
    if not has_tip(plant):
        col = next(c for c in sched.values if c in TIP_COLUMNS)
        cyls = iehec_topology(plant, symbolic=True).names
        raise ScheduleError(f"tip-velocity commands need a load with a tip (the crane); the model {plant.name} "
                            "has none", path=path, key=f"column {col!r}",
                            allowed="t, " + ", ".join(f"{c}.v_ref" for c in cyls))
    vel = np.column_stack([sched.values.get(c, np.zeros(sched.times.size)) for c in TIP_COLUMNS])
    return TipCommands(sched.times.copy(), vel, str(path) if path else "<commands>",
                       tuple(sched.row_name(k) for k in range(sched.times.size)))


def piston_speeds(plant: SystemModel, params: np.ndarray, strokes: dict[str, float], v_tip,
                  tip_fn=None) -> np.ndarray:
    """The piston speeds that move the tip at ``v_tip`` at the pose ``strokes``: ``J^-1 v_tip`` (Eq. 4.35).

    Parameters
    ----------
    plant : SystemModel
        A model with a tip.
    params : ndarray
        Its parameter vector.
    strokes : dict
        Cylinder -> stroke position [m] (netlist order; the measured pose).
    v_tip : array_like (2,)
        Tip velocity ``(vx, vz)`` [m/s].
    tip_fn : casadi.Function, optional
        The tip outputs' function (:func:`~iehec_ocp.ocp.tip_targets.tip_jacobian`), built once per run.

    Returns
    -------
    ndarray (n_cyl,)
        Piston speeds [m/s], in the order of ``strokes``.

    Raises
    ------
    ValueError
        Near a singular pose (the tip's directions per stroke within :data:`SINGULAR_SINE` of parallel).
    """
    J = tip_jacobian(plant, params, strokes, tip_fn=tip_fn)
    a, b = J[:, 0], J[:, 1]
    sine = abs(float(a[0] * b[1] - a[1] * b[0])) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    if sine < SINGULAR_SINE:
        pose = ", ".join(f"{c} {x * 1e3:.1f} mm" for c, x in strokes.items())
        raise ValueError(f"singular pose ({pose}): the strokes move the tip along nearly the same line "
                         f"(|sin| = {sine:.3f} < {SINGULAR_SINE}), a tip velocity cannot be mapped to piston speeds")
    return np.linalg.solve(J, np.asarray(v_tip, float))


def _path_strokes(plant: SystemModel, params: np.ndarray, tip: TipCommands, names: tuple[str, ...],
                  point: np.ndarray, t: float) -> np.ndarray:
    load = plant.topology.load
    cyls = {c.slot: c.name for c in iehec_topology(plant, params).cylinders}
    try:
        s = load.tip_strokes(plant.param_names, params, float(point[0]), float(point[1]))
    except ValueError as exc:
        raise ScheduleError(f"the tip commands lead the tip to ({point[0] * 1e3:.0f}, {point[1] * 1e3:.0f}) mm at "
                            f"t = {t:.2f} s, which the crane cannot follow: {exc}", path=tip.source,
                            key=f"{tip.row(max(t - 1e-9, 0.0))}, columns {', '.join(TIP_COLUMNS)}",
                            allowed="commands that keep the tip in reach, off the singular poses and inside "
                                    "the strokes") from None
    by_name = {cyls[k]: v for k, v in s.items()}
    return np.array([by_name[n] for n in names])


def resolve_tip_commands(plant: SystemModel, tip: TipCommands, x0: np.ndarray, params: np.ndarray, slot: float,
                         duration: float, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The piston-speed rows of the tip path from the start state (module docstring).

    Parameters
    ----------
    plant : SystemModel
        A model with a tip.
    tip : TipCommands
        The tip commands.
    x0 : ndarray
        The start state (its tip starts the path).
    params : ndarray
        Its parameter vector.
    slot : float
        Row spacing of the cylinder commands [s] (the controller's slot).
    duration : float
        Length of the run [s].
    v_max : float
        Piston speed limit [m/s].

    Returns
    -------
    times : ndarray (n,)
        Row times, every ``slot`` [s].
    velocities : ndarray (n, n_cyl)
        The stroke differences of the path per slot [m/s] (netlist order; the last row at rest).

    Raises
    ------
    ScheduleError
        A point of the path out of reach, at a singular pose or beyond a stroke, or a piston speed
        beyond ``v_max``: naming the file, the row and the point.
    """
    topo = iehec_topology(plant, params)
    names = topo.names
    p0 = np.asarray(signal_function(plant, TIP_OUTPUTS, params)(x0)).ravel()
    n = int(np.ceil(duration / slot - 1e-9))
    grid = slot * np.arange(n + 1)
    points = [p0]
    for a, b in zip(grid[:-1], grid[1:], strict=True):  # the held rows integrated exactly (row edges inside)
        edges = np.union1d([a, b], tip.times[(tip.times > a) & (tip.times < b)])
        p = points[-1].copy()
        for u, w in zip(edges[:-1], edges[1:], strict=True):
            p = p + tip.at(u) * (w - u)
        points.append(p)
    strokes = np.array([_path_strokes(plant, params, tip, names, q, t) for q, t in zip(points, grid, strict=True)])
    vel = np.vstack([np.diff(strokes, axis=0) / slot, np.zeros((1, len(names)))])
    bad = np.argwhere(np.abs(vel) > v_max * (1 + 1e-9))
    if bad.size:
        k, j = (int(i) for i in bad[0])
        raise ScheduleError(f"the tip commands need the {names[j]} piston at {vel[k, j]:.3f} m/s at t = "
                            f"{grid[k]:.2f} s, beyond the speed limit", path=tip.source,
                            key=f"{tip.row(grid[k])}, columns {', '.join(TIP_COLUMNS)}",
                            value=float(np.hypot(*tip.at(grid[k]))), allowed=f"piston speeds within +-{v_max:g} m/s")
    return grid, vel


def tip_tracking(result, tip: TipCommands) -> dict[str, float]:
    """Distance of the simulated tip from the commanded tip path (the commands integrated from its start).

    Parameters
    ----------
    result : SimulationResult
        A run of a model with the tip outputs (the plant or a closed loop around it).
    tip : TipCommands
        The commands.

    Returns
    -------
    dict
        ``rms``, ``max`` and ``final`` distance [m] (RMS uniform in time, trapezoidal).
    """
    t = np.asarray(result.t, float)
    tip_now = np.column_stack([np.asarray(result[n], float) for n in TIP_OUTPUTS])
    edges = np.union1d(t, tip.times[tip.times <= t[-1]])
    path = np.vstack([np.zeros(2), np.cumsum([tip.at(a) * (b - a) for a, b in zip(edges[:-1], edges[1:],
                                                                                   strict=True)], axis=0)])
    ref = tip_now[0] + np.column_stack([np.interp(t, edges, path[:, j]) for j in range(2)])
    e = np.hypot(*(tip_now - ref).T)
    w = np.zeros_like(t)
    w[:-1] += np.diff(t) / 2
    w[1:] += np.diff(t) / 2
    return {"rms": float(np.sqrt(np.sum(w * e**2) / max(float(w.sum()), 1e-12))), "max": float(e.max()),
            "final": float(e[-1])}
