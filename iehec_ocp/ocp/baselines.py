"""Reference schedules on an OCP's cycle, simulated on the full model with the thesis's velocity PI.

* :func:`thesis_baseline`: the thesis's fixed 100 ms alternation (thesis
  section 7.4), each cylinder given half the time whatever it needs;
* :func:`sequential_baseline`: a hand-made few-switch schedule: between two
  target times each moving cylinder is connected once, for a share of the
  interval proportional to the oil volume it must displace (distance times
  piston area, Eq. 2.15), with the velocity reference that covers the
  distance in that time.

Both serve as the "never worse than" references of the optimiser and as warm
starts of its relaxation (the relaxation is non-convex: starting from both
and keeping the better local optimum is cheap insurance).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..controllers import alternating_modes, close_velocity_loop, iehec_topology, load_gains, mode_schedule
from ..schedule import Schedule
from ..simulate import Simulator
from ..system import SystemModel
from .problem import OcpProblem
from .transcription import relief_setting
from .verification import Verification, assess_result

__all__ = ["DEFAULT_GAINS", "thesis_baseline", "sequential_baseline", "sequential_modes"]

DEFAULT_GAINS = Path(__file__).resolve().parents[2] / "design" / "thesis_pi.toml"


def thesis_baseline(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray,
                    *, gains_path: str | Path = DEFAULT_GAINS, period: float = 0.1) -> tuple[Verification, Schedule]:
    """The thesis schedule on the problem's cycle, simulated on the full model.

    Valves alternate cylinder 1, 2, ... every ``period``; each cylinder's
    velocity reference between two of its targets is the distance over the
    time, times the number of cylinders (it is connected that fraction of
    the time); the thesis's velocity PI with feed-forward sets the speed.
    """
    topo = iehec_topology(plant)
    n_cyl = len(topo.cylinders)
    times, modes = alternating_modes(problem.horizon, period, n_cyl)
    valves = mode_schedule(topo, times, modes)
    edges = sorted({0.0} | {t.time for t in problem.targets})
    refs = {}
    for c in topo.cylinders:
        mine = sorted((t for t in problem.targets if t.cylinder == c.name), key=lambda t: t.time)
        x_prev, t_prev = float(x0[plant.state(f"{c.name}.x")]), 0.0
        v = np.zeros(len(edges))
        for t in mine:
            speed = (t.position - x_prev) / (t.time - t_prev) * n_cyl
            for k, e in enumerate(edges):
                if t_prev - 1e-9 <= e < t.time - 1e-9:
                    v[k] = speed
            x_prev, t_prev = t.position, t.time
        refs[f"{c.name}.v_ref"] = v
    return _run_with_pi(plant, problem, x0, params, valves.merged(Schedule(np.array(edges), refs)), gains_path)


def _run_with_pi(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray, sched: Schedule,
                 gains_path: str | Path) -> tuple[Verification, Schedule]:
    """Simulate valve commands and velocity references with the thesis's velocity PI, on the full model."""
    loop = close_velocity_loop(plant, load_gains(gains_path), topology=iehec_topology(plant))
    x0_loop = np.concatenate([x0, np.zeros(loop.nx - plant.nx)])
    sim = Simulator(loop, rtol=1e-4, atol=1e-4, dt_out=2e-3)
    res = sim.run(sched, problem.horizon, x0=x0_loop, params=params)
    relief = relief_setting(plant) - problem.relief_margin
    return assess_result(res, loop, problem, relief), sched



def sequential_modes(plant: SystemModel, problem: OcpProblem, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """The few-switch schedule: mode start times, modes (1-based cylinder, 0 = none) and velocity references.

    Between consecutive target times every cylinder's path is the straight
    line to its next target; the interval is shared between the moving
    cylinders in proportion to their displaced volume ``|dx| A`` (whole
    slots, each block at least the minimum dwell), blocks ordered so that
    the last cylinder of one interval is the first of the next.

    Returns
    -------
    times : ndarray
        Block start times [s].
    modes : ndarray of int
        Cylinder per block (1-based, netlist order; 0 = all valves closed).
    refs : dict
        ``"<cyl>.v_ref"`` -> velocity reference per block [m/s].
    """
    topo = iehec_topology(plant)
    cyls = topo.cylinders
    slot = problem.slot
    dwell = max(int(np.ceil((problem.min_dwell or 0.0) / slot - 1e-9)), 1)
    edges = sorted({0.0, problem.horizon} | {t.time for t in problem.targets})
    pos = {c.name: float(x0[plant.state(f"{c.name}.x")]) for c in cyls}
    times, modes, refs = [], [], {f"{c.name}.v_ref": [] for c in cyls}
    last_first = 0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        n_slots = int(round((b - a) / slot))
        moves = []
        for k, c in enumerate(cyls):
            nxt = min((t for t in problem.targets if t.cylinder == c.name and t.time > a + 1e-9),
                      key=lambda t: t.time, default=None)
            if nxt is None:
                continue
            dx = (nxt.position - pos[c.name]) * (b - a) / (nxt.time - a)
            if abs(dx) > 1e-9:
                moves.append((k, c, dx, abs(dx) * c.area_line1))
        if not moves or n_slots < 1:
            times.append(a)
            modes.append(0)
            for c in cyls:
                refs[f"{c.name}.v_ref"].append(0.0)
            continue
        if len(moves) > 1 and moves[-1][0] == last_first:  # continue with the cylinder that ended the last one
            moves = moves[::-1]
        vol = np.array([m[3] for m in moves])
        share = np.maximum(np.round(n_slots * vol / vol.sum()).astype(int), min(dwell, n_slots // len(moves)))
        share[-1] = n_slots - share[:-1].sum()
        t_b = a
        for (k, c, dx, _), n in zip(moves, share, strict=True):
            if n <= 0:
                continue
            times.append(t_b)
            modes.append(k + 1)
            for c2 in cyls:
                refs[f"{c2.name}.v_ref"].append(dx / (n * slot) if c2.name == c.name else 0.0)
            pos[c.name] += dx
            t_b += n * slot
        last_first = moves[-1][0]
    return np.array(times), np.array(modes, int), {k: np.array(v) for k, v in refs.items()}


def sequential_baseline(plant: SystemModel, problem: OcpProblem, x0: np.ndarray, params: np.ndarray,
                        *, gains_path: str | Path = DEFAULT_GAINS) -> tuple[Verification, Schedule]:
    """The few-switch schedule of :func:`sequential_modes` with the thesis's velocity PI, on the full model."""
    times, modes, refs = sequential_modes(plant, problem, x0)
    valves = mode_schedule(iehec_topology(plant), times, modes)
    return _run_with_pi(plant, problem, x0, params, valves.merged(Schedule(times, refs)), gains_path)
