"""The closed loop: the controller decides every slot, the full model runs in between.

Slot ``k`` (``t_k = k h``): the controller measures the piston positions and the shaft speed of the
full model's state, gets the reference positions over its horizon (the commands integrated, clipped to
the stroke) and decides a mode and a shaft-speed reference; the full model
(:class:`~iehec_ocp.simulation.simulator.Simulator`: valve signal dynamics, every volume) is then
integrated over the slot with those inputs.  A fallback decision runs the slot on the thesis's
alternation (the next cylinder in turn) with the velocity PI closed around the plant
(:func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`, references ``n_cyl`` times the commands
saturated at the piston speed limit as in the baselines, its integrators carried over fallback slots).
The slots are joined into one :class:`~iehec_ocp.simulation.simulator.SimulationResult` of the plant
(the quadratures, so the energy account, are exact).  Decisions are applied at the start of the slot
they were computed for (the computation delay is not simulated; the benchmark reports it against the
slot).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.commands import CommandTrace, references, resolve_tip_trace
from iehec_ocp.mpc.controller import Decision, MpcController
from iehec_ocp.mpc.tip_commands import piston_speeds
from iehec_ocp.ocp.baselines import DEFAULT_GAINS
from iehec_ocp.ocp.signals import signal_function
from iehec_ocp.ocp.tip_targets import TIP_OUTPUTS
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationError, SimulationResult, Simulator

__all__ = ["ClosedLoopRun", "run_closed_loop", "resting_state", "tracking_errors", "stroke_box", "STROKE_MARGIN"]


def resting_state(plant: SystemModel, positions: dict[str, float] | None, params: np.ndarray) -> np.ndarray:
    """The plant at rest at the given positions.

    Every load held by its closed chambers (a holding point of
    :func:`~iehec_ocp.analysis.trim.holding_point`); ``None``: the model's initial state.

    Parameters
    ----------
    plant : SystemModel
        The full circuit.
    positions : dict or None
        Cylinder -> position [m].
    params : ndarray
        Its parameter vector.

    Returns
    -------
    ndarray
        The state vector.
    """
    if not positions:
        return plant.x0.copy()
    from iehec_ocp.analysis.trim import holding_point

    x = plant.state_with_positions(positions, params)
    first = next(iter(positions))
    return holding_point(plant, cylinder=first, position=positions[first], params=params, x_guess=x).x


#: Distance of the reference positions from the end stops [m].
STROKE_MARGIN = 0.005


def stroke_box(plant: SystemModel, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper reference positions of each cylinder.

    Its stroke less :data:`STROKE_MARGIN` at either end (a load driven onto its end stop leaves the
    model's valid range).

    Parameters
    ----------
    plant : SystemModel
        The circuit.
    params : ndarray
        Its parameter vector.

    Returns
    -------
    tuple of ndarray
        Lower and upper bounds per cylinder [m].
    """
    topo = iehec_topology(plant, params)
    stroke = np.array([c.stroke for c in topo.cylinders])
    return np.full(stroke.size, STROKE_MARGIN), stroke - STROKE_MARGIN


def tracking_errors(t: np.ndarray, x: np.ndarray, r: np.ndarray) -> dict[str, np.ndarray]:
    """RMS and largest position-tracking error per cylinder (uniform weight in time, trapezoidal).

    Parameters
    ----------
    t : ndarray (n,)
        Sample times [s].
    x : ndarray (n, n_cyl)
        Measured positions [m].
    r : ndarray (n, n_cyl)
        Reference positions [m].

    Returns
    -------
    dict
        ``rms`` and ``max`` [m], one entry per cylinder each.
    """
    e = x - r
    dt = np.diff(t)
    w = np.zeros_like(t)
    w[:-1] += dt / 2
    w[1:] += dt / 2
    rms = np.sqrt(np.sum(w[:, None] * e**2, axis=0) / max(float(np.sum(w)), 1e-12))
    return {"rms": rms, "max": np.max(np.abs(e), axis=0)}


@dataclass
class ClosedLoopRun:
    """A closed-loop run.

    Attributes
    ----------
    result : SimulationResult
        The full model over the run (plant states, applied inputs, exact quadratures).
    trace : CommandTrace
    slot_times : ndarray (K,)
        Decision times [s].
    decisions : list of Decision
    modes : ndarray (K,) of int
        Mode applied per slot (fallback slots: the alternation's cylinder).
    reference : ndarray (n, n_cyl)
        Reference positions at ``result.t`` [m].
    positions : ndarray (n, n_cyl)
        Measured positions at ``result.t`` [m].
    cylinders : tuple of str
        The columns of ``positions`` and ``reference``.
    shadow_times : ndarray
        Wall time of the same steps with the shadow solver [s] (empty without one).
    shadow_cpu : ndarray
        Process time of the same steps with the shadow solver [s].
    aborted : str
        Why the run stopped early (the full model left its valid range: a piston beyond its end stop's
        compliance, the integrator gave up); empty when it ran to the end.
    tip_unmapped : int
        Tip commands: slots whose measured pose was too near a singular one to map the tip velocity
        through the Jacobian (the tip path's piston speeds used instead).
    """

    result: SimulationResult
    trace: CommandTrace
    slot_times: np.ndarray
    decisions: list[Decision]
    modes: np.ndarray
    reference: np.ndarray
    positions: np.ndarray
    cylinders: tuple[str, ...]
    shadow_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    shadow_cpu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    aborted: str = ""
    tip_unmapped: int = 0

    @property
    def energy(self) -> float:
        """IEHEC electric energy (0.90 / 0.86 rule) [J]."""
        return energy_account(self.result).electric.get("iehec", 0.0)

    @property
    def fallbacks(self) -> int:
        """Number of fallback slots."""
        return sum(d.fallback for d in self.decisions)

    @property
    def switches(self) -> int:
        """Number of mode changes."""
        return int(np.count_nonzero(np.diff(self.modes)))

    @property
    def solve_times(self) -> np.ndarray:
        """Wall time per step [s]."""
        return np.array([d.solve_time for d in self.decisions])

    @property
    def cpu_times(self) -> np.ndarray:
        """Process time per step [s]."""
        return np.array([d.cpu_time for d in self.decisions])

    def tracking(self) -> dict[str, np.ndarray]:
        """RMS and largest tracking error per cylinder [m].

        Returns
        -------
        dict
            ``rms`` and ``max`` [m] (:func:`tracking_errors`).
        """
        return tracking_errors(self.result.t, self.positions, self.reference)

    def dwell_violations(self, min_dwell: float, slot: float) -> int:
        """Runs (but the last) shorter than ``min_dwell``.

        Parameters
        ----------
        min_dwell : float
            Minimum time between two switches [s].
        slot : float
            Slot length [s].

        Returns
        -------
        int
            Number of runs of one mode shorter than ``min_dwell``.
        """
        runs, n = [], 1
        for a, b in zip(self.modes[:-1], self.modes[1:], strict=True):
            if a == b:
                n += 1
            else:
                runs.append(n)
                n = 1
        return sum(1 for r in runs if r * slot < min_dwell - 1e-9)


class _Plant:
    """The full model integrated slot by slot, open loop or with the fallback's velocity PI."""

    def __init__(self, plant: SystemModel, params: np.ndarray, gains: PIGains, rtol: float | None,
                 dt_out: float, v_max: float):
        self.plant, self.params, self.v_max = plant, params, v_max
        self.topo = iehec_topology(plant, params)
        self.sim = Simulator(plant, rtol=rtol, atol=rtol, dt_out=dt_out)
        self.loop = close_velocity_loop(plant, gains)
        self.loop_sim = Simulator(self.loop, rtol=rtol, atol=rtol, dt_out=dt_out)
        self.xi = np.zeros(self.loop.nx - plant.nx)
        self.pump = self.topo.pump
        self.omega_index = plant.state(f"{self.pump}.omega")
        self.charge_index = plant.state(f"{plant.topology.hydraulics.charge_nodes[0]}.p")

    def valves(self, mode: int) -> dict[str, float]:
        out = {n: 0.0 for n in self.topo.valve_inputs}
        if mode > 0:
            for v in self.topo.cylinders[mode - 1].valves:
                out[f"{v}.U_in"] = self.topo.u_max
        return out

    def open_loop(self, t: float, h: float, x: np.ndarray, mode: int, dec: Decision, first: bool):
        valves = self.valves(mode)
        if dec.t_shape > 0:
            sched = Schedule(np.array([t, t + dec.t_shape]), {f"{self.pump}.omega_ref": [dec.omega_first,
                                                                                      dec.omega_ref], **valves})
        else:
            sched = Schedule.constant({f"{self.pump}.omega_ref": dec.omega_ref, **valves}, t0=t)
        r = self.sim.run(sched, h, x0=x, params=self.params, validate=first)
        return r.t, r.x, r.u, self._quad(r)

    def with_pi(self, t: float, h: float, x: np.ndarray, mode: int, v_cmd: np.ndarray):
        n = len(self.topo.cylinders)
        # the alternation's reference (n x the command) saturated at the speed limit, as the baselines' (thesis 7.1)
        refs = {f"{c.name}.v_ref": float(np.clip(n * v, -self.v_max, self.v_max))
                for c, v in zip(self.topo.cylinders, v_cmd, strict=True)}
        sched = Schedule.constant({**refs, **self.valves(mode)}, t0=t)
        r = self.loop_sim.run(sched, h, x0=np.concatenate([x, self.xi]), params=self.params, validate=False)
        self.xi = r.x[-1, self.plant.nx:].copy()
        u = np.tile(self.plant.inputs_with(self.valves(mode)), (len(r.t), 1))
        u[:, self.plant.input(f"{self.pump}.omega_ref")] = r.output("pi.omega_ref")
        return r.t, r.x[:, : self.plant.nx], u, self._quad(r)

    def _quad(self, r: SimulationResult) -> np.ndarray:
        names = r.system.quadrature_names
        return np.column_stack([r.q[:, names.index(n)] for n in self.plant.quadrature_names])


def run_closed_loop(plant: SystemModel, controller: MpcController, trace: CommandTrace, *,
                    x0: np.ndarray | None = None, params=None, gains: PIGains | None = None,
                    rtol: float | None = 1e-4, dt_out: float = 2e-3, shadow: MpcController | None = None,
                    progress=None) -> ClosedLoopRun:
    """Run ``controller`` on the full ``plant`` for ``trace``.

    Parameters
    ----------
    plant : SystemModel
        The full open-loop circuit.
    controller : MpcController
        Its model may differ from the plant (e.g. another payload).
    trace : CommandTrace
        The operator's commands.
    x0 : ndarray, optional
        Plant start state (default: at rest at ``trace.start``, else the model's initial state).
    params : ndarray or mapping, optional
        The plant's parameters (default ``plant.p0``).
    gains : PIGains, optional
        The fallback's velocity-PI gains (default ``design/thesis_pi.toml``).
    rtol : float
        Integration tolerance of the full model.
    dt_out : float
        Sample spacing of the result [s].
    shadow : MpcController, optional
        A second controller (e.g. with IPOPT) asked the same steps, for timing only.
    progress : callable, optional
        Called with ``(k, n_slots)`` after each slot.

    Returns
    -------
    ClosedLoopRun
        Always: a failed step is a fallback slot, counted in the run.
    """
    pp = plant.params_with(params) if params is None or isinstance(params, dict) else np.asarray(params, float)
    topo = iehec_topology(plant, pp)
    names = tuple(c.name for c in topo.cylinders)
    if x0 is None:
        x0 = resting_state(plant, dict(zip(names, trace.start, strict=True)) if trace.start else None, pp)
    pos_fn = signal_function(plant, tuple(c.position for c in topo.cylinders), pp)
    h, N = controller.settings.slot, controller.settings.n_slots
    trace = resolve_tip_trace(trace, plant, x0, pp, h, controller.settings.v_max)
    outs = controller.model.load_outputs
    load_fn = signal_function(plant, outs, pp) if outs else None
    tip_fn = signal_function(plant, TIP_OUTPUTS, pp) if trace.tip is not None else None  # built once, asked every slot
    K = int(round(trace.duration / h))
    lo, hi = stroke_box(plant, pp)
    x = np.asarray(x0, float).copy()
    start = np.asarray(pos_fn(x)).ravel()
    grid = np.arange(0.0, (K + N + 1) * h + 1e-9, h / 10)
    R = references(trace, start, grid, lo, hi)
    sim = _Plant(plant, pp, gains or load_gains(DEFAULT_GAINS), rtol, dt_out, controller.settings.v_max)
    controller.reset(0)
    parts, decisions, modes, shadow_t, shadow_c, aborted, unmapped = [], [], [], [], [], "", 0
    q_off = np.zeros(len(plant.quadrature_names))
    for k in range(K):
        t = k * h
        pos = np.asarray(pos_fn(x)).ravel()
        omega = float(x[sim.omega_index])
        v_cmd = trace.at(t)
        if trace.tip is not None:  # the tip velocity through the Jacobian at the measured pose (Eq. 4.35)
            try:
                v_cmd = np.clip(piston_speeds(plant, pp, dict(zip(names, pos, strict=True)), trace.tip.at(t), tip_fn),
                                -controller.settings.v_max, controller.settings.v_max)
            except ValueError:  # near a singular pose: the tip path's piston speeds
                unmapped += 1
        loads = np.asarray(load_fn(x)).ravel() if load_fn is not None else None
        r_now = np.array([np.interp(t, grid, R[:, j]) for j in range(len(names))])
        if controller.settings.preview:
            tf = t + h * np.arange(1, N + 1)
            refs = np.column_stack([np.interp(tf, grid, R[:, j]) for j in range(len(names))])
        else:
            refs = np.clip(r_now + np.outer(h * np.arange(1, N + 1), v_cmd), np.minimum(lo, r_now),
                           np.maximum(hi, r_now))
        pc = float(x[sim.charge_index])
        if shadow is not None:
            shadow.last_mode, shadow.on_for = controller.last_mode, controller.on_for
            sd = shadow.decide(pos, omega, refs, pc, loads)
            shadow_t.append(sd.solve_time)
            shadow_c.append(sd.cpu_time)
        dec = controller.decide(pos, omega, refs, pc, loads)
        mode = 1 + (controller.last_mode % len(names)) if dec.fallback else dec.mode  # fallback: next in turn
        try:
            if dec.fallback:
                tt, xx, uu, qq = sim.with_pi(t, h, x, mode, v_cmd)
            else:
                tt, xx, uu, qq = sim.open_loop(t, h, x, mode, dec, first=(k == 0))
                sim.xi[:] = 0.0  # a later fallback starts its PI integrators afresh
        except SimulationError as exc:  # the plant left its valid range: the run ends here, reported
            aborted = f"t = {t:.1f} s: {exc}"
            break
        controller.applied(mode, dec, pos)
        sl = slice(0 if k == 0 else 1, None)
        parts.append((tt[sl], xx[sl], uu[sl], qq[sl] + q_off))
        q_off = q_off + qq[-1]
        x = xx[-1].copy()
        decisions.append(dec)
        modes.append(mode)
        if progress is not None:
            progress(k + 1, K)
    if not parts:  # aborted in the first slot: the start state alone
        parts.append((np.zeros(1), x[None, :], plant.u0[None, :], np.zeros((1, q_off.size))))
    T = np.concatenate([p[0] for p in parts])
    X = np.concatenate([p[1] for p in parts])
    res = SimulationResult(plant, T, X, np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
                           pp, {"slots": K})
    P = np.asarray(pos_fn.map(len(T))(X.T)).T if len(names) else np.zeros((len(T), 0))
    P = P.reshape(len(T), len(names))
    Rt = np.column_stack([np.interp(T, grid, R[:, j]) for j in range(len(names))])
    return ClosedLoopRun(res, trace, h * np.arange(len(decisions)), decisions, np.array(modes, int), Rt, P, names,
                         np.array(shadow_t[: len(decisions)]), np.array(shadow_c[: len(decisions)]), aborted,
                         unmapped)
