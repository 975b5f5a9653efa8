"""The operator's commands: piston-velocity commands per cylinder, their files, and the positions they
integrate to.

A command file is a CSV with a column ``t`` [s] (the first row at ``t = 0``) and one column
``<cylinder>.v_ref`` [m/s] per commanded cylinder (a cylinder without a column is commanded to rest);
each row holds until the next one, the last until the end of the run.  A crane command file may give
the tip velocity ``tip.vx``, ``tip.vz`` [m/s] instead (not mixed with piston columns), mapped to piston
speeds along the tip path by :func:`resolve_tip_trace` (:mod:`~iehec_ocp.mpc.tip_commands`).  Errors name
the file, the row and column, the value and what is allowed (:class:`~iehec_ocp.io.schedule.ScheduleError`).

The reference positions are the commands integrated from the measured start positions and clipped to
the stroke (the operator cannot ask for a position beyond an end stop): ``r(t) = clip(r(t0) +
int v dt)``.  Built-in commands: :func:`comparison_commands` (the 10 s comparison cycle of
``design/ocp_comparison.toml``: the straight paths between its targets) and :func:`operator_traces`
(a seeded family of operator-like traces: both cylinders at once, piecewise-smooth speeds, pauses,
reversals).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from iehec_ocp.io.bundled import bundled_file
from iehec_ocp.io.errors import did_you_mean
from iehec_ocp.io.schedule import Schedule, ScheduleError
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.tip_commands import (
    TIP_COLUMNS,
    TipCommands,
    held_row,
    resolve_tip_commands,
    tip_commands_from_schedule,
)
from iehec_ocp.ocp.baselines import straight_paths
from iehec_ocp.ocp.problem import OcpProblem, load_problem
from iehec_ocp.ocp.signals import cylinder_positions
from iehec_ocp.tuning.feed_limits import feed_limits

__all__ = ["CommandTrace", "load_commands", "commands_from_schedule", "comparison_commands", "operator_traces",
           "references", "resolve_tip_trace", "COMPARISON_PROBLEM", "TIP_COLUMNS"]

#: The problem file of the comparison cycle (targets, horizon).
COMPARISON_PROBLEM = bundled_file("design/ocp_comparison.toml")


@dataclass(frozen=True)
class CommandTrace:
    """Velocity commands held between rows.

    Attributes
    ----------
    name : str
    times : ndarray (n,)
        Row times [s], the first 0.
    velocities : ndarray (n, n_cyl)
        Piston-velocity command of each cylinder (netlist order) per row [m/s].
    cylinders : tuple of str
    duration : float
        Length of the run [s].
    source : str
        The file, or a description.
    start : tuple of float, optional
        Start positions the trace was made for [m] (None: the model's initial state).
    tip : TipCommands, optional
        The tip-velocity commands the rows come from (crane); ``velocities`` are their piston speeds
        along the tip path once :func:`resolve_tip_trace` has mapped them (``pending`` until then).
    pending : bool
        Tip commands not mapped to piston speeds yet (the start pose is needed).
    """

    name: str
    times: np.ndarray
    velocities: np.ndarray
    cylinders: tuple[str, ...]
    duration: float
    source: str = "<commands>"
    start: tuple[float, ...] | None = None
    tip: TipCommands | None = None
    pending: bool = False

    def at(self, t: float) -> np.ndarray:
        """The commands in force at ``t`` (the last row with ``times <= t``) [m/s].

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        ndarray (n_cyl,)
            Piston-velocity commands [m/s].
        """
        return self.velocities[held_row(self.times, t)].copy()

    def schedule(self, scale: float = 1.0, limit: float | None = None) -> Schedule:
        """The commands as a schedule of ``<cylinder>.v_ref`` inputs, times ``scale`` (the velocity PI's input).

        Parameters
        ----------
        scale : float
            Factor on every command.
        limit : float, optional
            Saturation of the scaled commands at ``+-limit`` [m/s] (the piston speed limit; None: none).

        Returns
        -------
        Schedule
            Columns ``<cylinder>.v_ref`` [m/s].
        """
        v = scale * self.velocities if limit is None else np.clip(scale * self.velocities, -limit, limit)
        return Schedule(self.times, {f"{c}.v_ref": v[:, k] for k, c in enumerate(self.cylinders)})


def _check_speeds(sched: Schedule, v_max: float, path) -> None:
    for name, vals in sched.values.items():
        bad = np.flatnonzero(np.abs(vals) > v_max * (1 + 1e-9))
        if bad.size:
            k = int(bad[0])
            raise ScheduleError("a piston-velocity command beyond the speed limit", path=path,
                                key=f"{sched.row_name(k)}, column {name!r}", value=float(vals[k]),
                                allowed=f"[{-v_max:g}, {v_max:g}] m/s")


def commands_from_schedule(plant: SystemModel, sched: Schedule, *, v_max: float = 0.15,
                           duration: float | None = None, name: str = "commands",
                           path: str | Path | None = None) -> CommandTrace:
    """Validate a schedule of velocity commands for ``plant`` (columns ``<cylinder>.v_ref``).

    Parameters
    ----------
    plant : SystemModel
        The circuit (its cylinders name the allowed columns).
    sched : Schedule
        Columns ``<cylinder>.v_ref`` [m/s].
    v_max : float
        Speed limit [m/s].
    duration : float, optional
        Length of the run [s] (default: the last row's time).
    name : str
        Name of the trace.
    path : str or Path, optional
        The file, for messages.

    Returns
    -------
    CommandTrace
        The validated commands.

    Raises
    ------
    ScheduleError
        For an unknown column (with a suggestion), a first row not at ``t = 0``, a command beyond
        ``v_max``; each names ``path``, the row and the column.
    """
    cyls = iehec_topology(plant).names
    allowed_cols = [f"{c}.v_ref" for c in cyls]
    for col in sched.values:
        if col not in allowed_cols and col not in TIP_COLUMNS:
            raise ScheduleError(f"unknown column{did_you_mean(col, allowed_cols + list(TIP_COLUMNS))}", path=path,
                                key=f"column {col!r}", allowed="t, " + ", ".join(allowed_cols) + " (or, for the "
                                "crane, " + ", ".join(TIP_COLUMNS) + ")")
    tips = [c for c in sched.values if c in TIP_COLUMNS]
    mixed = [c for c in sched.values if c in allowed_cols]
    if tips and mixed:
        raise ScheduleError("piston-velocity and tip-velocity columns mixed", path=path,
                            key=f"columns {', '.join(mixed + tips)}",
                            allowed=f"either {', '.join(allowed_cols)} or {', '.join(TIP_COLUMNS)}")
    tip = tip_commands_from_schedule(plant, sched, path) if tips else None
    if abs(float(sched.times[0])) > 1e-12:
        raise ScheduleError("the first row must be at t = 0", path=path, key=f"{sched.row_name(0)}, column 't'",
                            value=float(sched.times[0]), allowed="0")
    if tip is None:
        _check_speeds(sched, v_max, path)
    vel = np.column_stack([sched.values.get(f"{c}.v_ref", np.zeros(sched.times.size)) for c in cyls])
    dur = float(duration) if duration is not None else float(sched.times[-1])
    if not dur > 0:
        raise ScheduleError("no duration: the last row is at t = 0; give the run's length (--duration)", path=path,
                            allowed="a last row at the end of the run, or a duration > 0 s")
    return CommandTrace(name, sched.times.copy(), vel, cyls, dur, str(path) if path else "<commands>", tip=tip,
                        pending=tip is not None)


def resolve_tip_trace(trace: CommandTrace, plant: SystemModel, x0: np.ndarray, params: np.ndarray, slot: float,
                      v_max: float = 0.15) -> CommandTrace:
    """The trace with its tip commands mapped to piston speeds along the tip path from ``x0``.

    :func:`~iehec_ocp.mpc.tip_commands.resolve_tip_commands`; a trace of piston speeds is returned as it is.

    Parameters
    ----------
    trace : CommandTrace
        The commands.
    plant : SystemModel
        The circuit (with a tip for tip commands).
    x0 : ndarray
        The start state.
    params : ndarray
        Its parameter vector.
    slot : float
        Row spacing of the mapped commands [s].
    v_max : float
        Piston speed limit [m/s].

    Returns
    -------
    CommandTrace
        Rows every ``slot`` with the piston speeds of the tip path (``tip`` kept, not ``pending``).

    Raises
    ------
    ScheduleError
        A point of the path out of reach, at a singular pose or beyond a stroke, a piston speed beyond
        ``v_max``.
    """
    if not trace.pending:
        return trace
    times, vel = resolve_tip_commands(plant, trace.tip, x0, params, slot, trace.duration, v_max)
    return replace(trace, times=times, velocities=vel, pending=False)


def load_commands(path: str | Path, plant: SystemModel, *, v_max: float = 0.15,
                  duration: float | None = None) -> CommandTrace:
    """Read and validate a command file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    plant : SystemModel
        The circuit.
    v_max : float
        Speed limit [m/s].
    duration : float, optional
        Length of the run [s] (default: the last row's time).

    Returns
    -------
    CommandTrace
        The validated commands.

    Raises
    ------
    ScheduleError
        A missing ``t`` column, a non-number or non-finite value (NaN), an unknown column, a command
        beyond ``v_max``: the message names the file, the row, the column, the value and what is allowed.
    """
    sched = Schedule.from_csv(path)
    return commands_from_schedule(plant, sched, v_max=v_max, duration=duration, name=Path(path).stem, path=path)


def comparison_commands(plant: SystemModel,
                        problem_file: str | Path = COMPARISON_PROBLEM) -> tuple[CommandTrace, OcpProblem]:
    """The comparison cycle as velocity commands.

    The straight paths between the problem's targets from the plant's initial positions
    (:func:`~iehec_ocp.ocp.baselines.straight_paths`).

    Parameters
    ----------
    plant : SystemModel
        The circuit.
    problem_file : str or Path
        The problem file (default the bundled comparison cycle).

    Returns
    -------
    tuple
        ``(CommandTrace, OcpProblem)``.
    """
    problem = load_problem(problem_file)
    params = plant.params_with(problem.params)
    topo = iehec_topology(plant, params)
    starts, vel = straight_paths(problem, cylinder_positions(plant, topo, plant.x0, params))
    rows = np.column_stack([vel.get(c, np.zeros(starts.size)) for c in topo.names])
    times = np.append(starts, problem.horizon)
    rows = np.vstack([rows, np.zeros(len(topo.names))])
    return CommandTrace("comparison", times, rows, topo.names, problem.horizon, str(problem_file)), problem


def references(trace: CommandTrace, start: np.ndarray, t: np.ndarray, lower: np.ndarray,
               upper: np.ndarray) -> np.ndarray:
    """The positions the commands integrate to at the times ``t``.

    From ``start`` at 0, clipped to ``[lower, upper]`` as they integrate; a start outside the box stays
    until a command moves it inwards.

    Parameters
    ----------
    trace : CommandTrace
        The commands.
    start : ndarray (n_cyl,)
        Positions at ``t = 0`` [m].
    t : ndarray
        Times [s].
    lower, upper : ndarray (n_cyl,)
        The box [m].

    Returns
    -------
    ndarray (len(t), n_cyl)
        Reference positions [m].
    """
    t = np.asarray(t, float)
    edges = np.union1d(trace.times, t)
    edges = edges[(edges >= 0) & (edges <= max(float(t.max(initial=0.0)), 0.0) + 1e-12)]
    r = np.asarray(start, float).copy()
    out_t, out_r = [0.0], [r.copy()]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        # a start outside the box (a piston resting on its end stop) is not moved onto the box's edge
        r = np.clip(r + trace.at(a) * (b - a), np.minimum(lower, r), np.maximum(upper, r))
        out_t.append(b)
        out_r.append(r.copy())
    out_t, out_r = np.array(out_t), np.array(out_r)
    return np.column_stack([np.interp(t, out_t, out_r[:, k]) for k in range(out_r.shape[1])])


def _profile(rng: np.random.Generator, duration: float, dt: float, cap: tuple[float, float], start: float,
             lo: float, hi: float) -> np.ndarray:
    """One cylinder's piecewise-smooth speed: segments of 1-3.5 s, pauses (30 %), raised-cosine ramps of
    0.3-0.6 s between the segment speeds, directions chosen so the integrated position stays in [lo, hi]."""
    t = np.arange(0.0, duration, dt)
    v = np.zeros_like(t)
    pos, tk, v_prev = start, 0.0, 0.0
    while tk < duration:
        seg = rng.uniform(1.0, 3.5)
        ramp = rng.uniform(0.3, 0.6)
        if rng.uniform() < 0.3:
            target = 0.0
        else:
            sign = rng.choice([-1.0, 1.0])
            room = (hi - pos) if sign > 0 else (pos - lo)
            if room < 0.3 * (hi - lo):
                sign = -sign
            target = sign * rng.uniform(0.3, 1.0) * (cap[1] if sign > 0 else -cap[0])
            target = float(np.clip(target, -(pos - lo) / seg, (hi - pos) / seg))
        m = (t >= tk) & (t < tk + seg)
        s = np.clip((t[m] - tk) / ramp, 0.0, 1.0)
        v[m] = v_prev + (target - v_prev) * 0.5 * (1 - np.cos(math.pi * s))
        pos += float(np.sum(v[m]) * dt)
        tk += seg
        v_prev = target
    return v


def _kept_inside(v: np.ndarray, dt: float, start: float, lo: float, hi: float) -> np.ndarray:
    """``v`` with the rows that would carry the integrated position out of ``[lo, hi]`` set to rest."""
    out, pos = v.copy(), start
    for i, vi in enumerate(v):
        if not lo <= pos + vi * dt <= hi:
            out[i] = 0.0
        pos += out[i] * dt
    return out


def operator_traces(plant: SystemModel, seed: int = 0, n: int = 5, *, duration: float = 30.0,
                    caps: Mapping[str, tuple[float, float]] | None = None, share: float = 0.85,
                    dt: float = 0.05, start: Mapping[str, float] | None = None,
                    feed: float | None = 1.0) -> list[CommandTrace]:
    """A seeded family of operator command traces (both cylinders commanded at once).

    Parameters
    ----------
    plant : SystemModel
        The circuit (cylinder names, strokes and initial positions).
    seed : int
        Seed of the random generator.
    n : int
        Number of traces.
    duration : float
        Length of each [s].
    caps : mapping, optional
        Cylinder -> (most negative, most positive) speed while connected [m/s] (default +-0.12).  Where
        the two cylinders together would need more than ``share`` of the time at their caps, both are
        scaled down (one pump serves both).
    share : float
        Largest combined time share.
    dt : float
        Row spacing of the traces [s] (20 Hz: a joystick's sample rate).
    start : mapping, optional
        Cylinder -> start position [m] (default: mid-stroke); stored in each trace's ``start``.
    feed : float or None
        Largest share of the boost pump's flow the extending cylinders may draw together
        (:func:`~iehec_ocp.tuning.feed_limits.feed_limits`): an extension takes its rod's volume
        ``(A_A - A_B) v`` from the charge line, which in steady state only the boost pump feeds (Eq. 3.9),
        so ``sum_k (A_A - A_B)_k max(v_k, 0) <= feed Q_boost`` (both scaled down where it is exceeded;
        the lift alone: 0.068 m/s).  Speeds beyond it cannot be sustained by the circuit.  None: no cap.

    Returns
    -------
    list of CommandTrace
        ``n`` traces, each with its start positions.
    """
    topo = iehec_topology(plant)
    limits = [f for f in feed_limits(plant) if f.extends]
    rod = np.array([next(f.area_difference for f in limits if f.cylinder == c.name) for c in topo.cylinders])
    q_boost = limits[0].q_boost
    rng = np.random.default_rng(seed)
    x0 = {c.name: float((start or {}).get(c.name, 0.5 * c.stroke)) for c in topo.cylinders}
    caps = dict(caps or {})
    out = []
    for j in range(n):
        cols = []
        for c in topo.cylinders:
            cap = caps.get(c.name, (-0.12, 0.12))
            cap = (max(cap[0], -0.12), min(cap[1], 0.12))
            lo, hi = 0.1 * c.stroke, 0.9 * c.stroke
            cols.append(_profile(rng, duration, dt, cap, float(np.clip(x0[c.name], lo, hi)), lo, hi))
        vel = np.column_stack(cols)
        need = sum(np.where(vel[:, k] >= 0, vel[:, k] / caps.get(c.name, (-0.12, 0.12))[1],
                            vel[:, k] / caps.get(c.name, (-0.12, 0.12))[0]) for k, c in enumerate(topo.cylinders))
        vel *= np.minimum(1.0, share / np.maximum(need, 1e-12))[:, None]
        if feed is not None:  # the charge line's steady feed: the boost pump's flow (Eq. 3.9)
            draw = np.clip(vel, 0.0, None) @ rod
            vel *= np.minimum(1.0, feed * q_boost / np.maximum(draw, 1e-15))[:, None]
        for k, c in enumerate(topo.cylinders):  # the operator stops at 5 % / 95 % of the stroke
            vel[:, k] = _kept_inside(vel[:, k], dt, x0[c.name], 0.05 * c.stroke, 0.95 * c.stroke)
        times = np.arange(vel.shape[0]) * dt
        out.append(CommandTrace(f"operator_{seed}_{j}", times, np.round(vel, 5), topo.names, duration,
                                f"operator_traces(seed={seed})[{j}]", tuple(x0[c] for c in topo.names)))
    return out
