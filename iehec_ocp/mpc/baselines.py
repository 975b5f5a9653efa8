"""The references the controller is measured against, on the same commands and the same full model.

* :func:`thesis_on_commands`: the thesis's fixed alternation (thesis section 7.1: each cylinder
  connected every other 100 ms) with the velocity PI (section 5.4), each cylinder's velocity
  reference the command times the number of cylinders (it is connected that share of the time);
* :func:`flow_sharing_on_commands`: the joystick controller's time sharing
  (:func:`~iehec_ocp.control.joystick.flow_duties`): in every valve period each cylinder is connected
  for a duty proportional to the flow it needs (``a_i |v_i|``, at least 15 %), the first cylinder first,
  its velocity reference the command over its duty, the same PI;

  in both the velocity reference is saturated at the piston speed limit ``v_max`` (0.15 m/s): the
  thesis's references stay below it ("the maximum velocity of both cylinders are limited to 0.15 m/s",
  section 7.1; spec section 3), so a command the share cannot deliver is followed at the limit, not
  asked of the PI beyond it (a reference beyond the limit saturates the shaft at ``n_max`` and drives the
  lift down at ~160 bar through the valves' throttling);
* the offline optimum (``iehec-ocp optimize``) where the whole cycle is known: the comparison cycle's
  problem file (:func:`offline_optimum`).

Both PI baselines are position-open-loop (the thesis's velocity control): their tracking error is the
drift of the integrated velocity error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.control.joystick import flow_duties
from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.commands import CommandTrace, references
from iehec_ocp.mpc.loop import stroke_box, tracking_errors
from iehec_ocp.ocp.baselines import DEFAULT_GAINS
from iehec_ocp.ocp.signals import signal_function
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationResult, Simulator

__all__ = ["BaselineRun", "thesis_on_commands", "flow_sharing_on_commands", "offline_optimum", "evaluate_run"]


@dataclass
class BaselineRun:
    """A reference run on a command trace.

    Attributes
    ----------
    name : str
    result : SimulationResult
        The closed loop (plant + velocity PI).
    energy : float
        IEHEC electric energy [J].
    positions, reference : ndarray (n, n_cyl)
        Measured and reference positions at ``result.t`` [m].
    switches : int
        Valve mode changes.
    cylinders : tuple of str
        The columns of ``positions``.
    """

    name: str
    result: SimulationResult
    energy: float
    positions: np.ndarray
    reference: np.ndarray
    switches: int
    cylinders: tuple[str, ...] = ()

    def tracking(self) -> dict[str, np.ndarray]:
        """RMS and largest tracking error per cylinder [m].

        Returns
        -------
        dict
            ``rms`` and ``max`` [m] per cylinder.
        """
        return tracking_errors(self.result.t, self.positions, self.reference)


def evaluate_run(name: str, result: SimulationResult, plant: SystemModel, trace: CommandTrace, params: np.ndarray,
                 switches: int) -> BaselineRun:
    """Energy and tracking of a simulation of ``plant`` (or a closed loop on it) on ``trace``.

    Parameters
    ----------
    name : str
        Label of the run.
    result : SimulationResult
        The simulation.
    plant : SystemModel
        The open-loop circuit.
    trace : CommandTrace
        The commands the references integrate.
    params : ndarray
        Plant parameters.
    switches : int
        Valve mode changes.

    Returns
    -------
    BaselineRun
        Energy, positions and references.
    """
    topo = iehec_topology(plant, params)
    fn = signal_function(result.system, tuple(c.position for c in topo.cylinders), params)
    n = len(topo.cylinders)
    P = np.asarray(fn.map(len(result.t))(result.x.T)).reshape(n, len(result.t)).T
    lo, hi = stroke_box(plant, params)
    R = references(trace, P[0], result.t, lo, hi)
    return BaselineRun(name, result, energy_account(result).electric.get("iehec", 0.0), P, R, switches, topo.names)


V_MAX = 0.15  # piston speed limit [m/s] (thesis section 7.1; spec section 2, "limits"), as MpcSettings.v_max


def _pi_run(plant: SystemModel, trace: CommandTrace, valves: Schedule, refs: Schedule, x0: np.ndarray,
            params: np.ndarray, gains: PIGains | None, rtol: float, dt_out: float) -> SimulationResult:
    loop = close_velocity_loop(plant, gains or load_gains(DEFAULT_GAINS))
    x = np.concatenate([np.asarray(x0, float), np.zeros(loop.nx - plant.nx)])
    sim = Simulator(loop, rtol=rtol, atol=rtol, dt_out=dt_out)
    return sim.run(valves.merged(refs), trace.duration, x0=x, params=params, validate=False)


def thesis_on_commands(plant: SystemModel, trace: CommandTrace, x0: np.ndarray, params: np.ndarray, *,
                       gains: PIGains | None = None, period: float = 0.1, v_max: float | None = V_MAX,
                       rtol: float = 1e-4, dt_out: float = 2e-3) -> BaselineRun:
    """The thesis's alternation every ``period`` with the velocity PI (module docstring).

    Parameters
    ----------
    plant : SystemModel
        The full open-loop circuit.
    trace : CommandTrace
        The commands.
    x0 : ndarray
        Plant start state.
    params : ndarray
        Plant parameters.
    gains : PIGains, optional
        Velocity-PI gains (default ``design/thesis_pi.toml``).
    period : float
        Valve period [s].
    v_max : float or None
        Saturation of the velocity references [m/s] (the piston speed limit; None: the doubled commands
        unsaturated, the baseline before the limit was applied).
    rtol : float
        Integration tolerance.
    dt_out : float
        Sample spacing of the result [s].

    Returns
    -------
    BaselineRun
        The run, its energy and tracking.
    """
    topo = iehec_topology(plant, params)
    n = len(topo.cylinders)
    times, modes = alternating_modes(trace.duration, period, n)
    res = _pi_run(plant, trace, mode_schedule(topo, times, modes), trace.schedule(scale=float(n), limit=v_max), x0,
                  params, gains, rtol, dt_out)
    return evaluate_run("thesis alternation + PI", res, plant, trace, params, len(times) - 1)


def flow_sharing_on_commands(plant: SystemModel, trace: CommandTrace, x0: np.ndarray, params: np.ndarray, *,
                             gains: PIGains | None = None, period: float = 0.1, min_duty: float = 0.15,
                             v_max: float | None = V_MAX, rtol: float = 1e-4, dt_out: float = 2e-3) -> BaselineRun:
    """The joystick controller's flow-proportional time sharing with the velocity PI (module docstring).

    Parameters
    ----------
    plant : SystemModel
        The full open-loop circuit.
    trace : CommandTrace
        The commands.
    x0 : ndarray
        Plant start state.
    params : ndarray
        Plant parameters.
    gains : PIGains, optional
        Velocity-PI gains (default ``design/thesis_pi.toml``).
    period : float
        Valve period [s].
    min_duty : float
        Smallest duty of a commanded cylinder.
    v_max : float or None
        Saturation of the velocity references [m/s] (the piston speed limit; None: unsaturated).
    rtol : float
        Integration tolerance.
    dt_out : float
        Sample spacing of the result [s].

    Returns
    -------
    BaselineRun
        The run, its energy and tracking.
    """
    topo = iehec_topology(plant, params)
    n = len(topo.cylinders)
    grid = np.arange(0.0, trace.duration - 1e-9, period)
    t_v, m_v, t_r, rows = [], [], [], []
    for t in grid:
        v = trace.at(t)
        d = flow_duties([c.area_line1 * abs(vk) for c, vk in zip(topo.cylinders, v, strict=True)], min_duty=min_duty)
        start = t
        for k in range(n):
            t_v.append(start)
            m_v.append(k + 1)
            start += d[k] * period
        t_r.append(t)
        rows.append(v / d)
    rows = np.array(rows) if v_max is None else np.clip(rows, -v_max, v_max)
    refs = Schedule(np.array(t_r), {f"{c.name}.v_ref": rows[:, k] for k, c in enumerate(topo.cylinders)})
    res = _pi_run(plant, trace, mode_schedule(topo, np.array(t_v), np.array(m_v)), refs, x0, params, gains, rtol,
                  dt_out)
    return evaluate_run("flow-proportional sharing + PI", res, plant, trace, params, len(t_v) - 1)


def offline_optimum(plant: SystemModel, problem, *, conventional: SystemModel | None = None, log=None):
    """The offline optimum of a problem, the whole cycle known.

    The pipeline of :class:`~iehec_ocp.ocp.ocp.Ocp`; in its :class:`~iehec_ocp.ocp.solution.OcpSolution`
    ``verification.energy_iehec`` is the verified energy.

    Parameters
    ----------
    plant : SystemModel
        The full circuit.
    problem : OcpProblem
        The problem (targets, horizon, constraints).
    conventional : SystemModel, optional
        The valve-controlled circuit for its comparison row.
    log : callable, optional
        Progress lines.

    Returns
    -------
    OcpSolution
        The verified solution.
    """
    from iehec_ocp.ocp.ocp import Ocp

    return Ocp(plant, problem, conventional=conventional).solve(log=log or (lambda m: None))
