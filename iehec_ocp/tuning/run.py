"""PI tuning of the IEHEC cylinder-velocity loop over an operating grid.

A tuning run (spec file under ``design/``) trims the open-loop circuit at
every grid point (cylinder, direction, stroke position, load), linearises it
exactly from the shaft-speed reference to the active piston's velocity in
the pumping sense (the loop the PI of thesis Fig. 5.4 closes), tunes one gain
set (MIGO: the largest integral gain with ``Ms <= Ms_max`` at every point;
the phase-margin method; SIMC), a gain schedule, and verifies the gains on
the nonlinear model: velocity steps at every grid point next to the linear
prediction, and the thesis cycle against the hand gains.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np
import tomli_w

from iehec_ocp.analysis.foptd import fit_foptd
from iehec_ocp.analysis.frequency import loop_metrics
from iehec_ocp.analysis.linearize import linearize
from iehec_ocp.analysis.loop_states import held_states
from iehec_ocp.analysis.trim import OperatingPoint, trim
from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.files import write_atomic
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.simulator import SimulationResult, Simulator
from iehec_ocp.tuning.migo import tune_migo, tune_migo_schedule
from iehec_ocp.tuning.phase_margin import tune_phase_margin
from iehec_ocp.tuning.pi_design import PIDesign
from iehec_ocp.tuning.simc import tune_simc
from iehec_ocp.tuning.spec import (
    METHODS,
    GridPoint,
    TuningSpec,
    TuningSpecError,
    check_spec_model,
    load_tuning_spec,
)

__all__ = ["TuningSpec", "GridPoint", "TuningResult", "load_tuning_spec", "velocity_plant", "run_tuning",
           "verify_steps", "cycle_iae", "METHODS"]

def _load_params(system: SystemModel, point: GridPoint) -> dict[str, float]:
    """The grid's load mass as a parameter: the slot's payload (mass on the cylinder, the crane's payload)."""
    role = iehec_topology(system, symbolic=True).cylinder(point.cylinder)
    load = system.topology.load
    name = load.slot(role.slot).payload if load is not None else None
    if name is None:
        raise ValueError(f"{system.name}: the load of {point.cylinder!r} declares no payload parameter")
    return {name: point.mass}


def velocity_plant(system: SystemModel, point: GridPoint, speed: float) -> tuple[control.StateSpace, OperatingPoint]:
    """Exact linear loop plant at one grid point: shaft-speed reference -> piston velocity.

    The output is the velocity in the pumping sense (sign of the cylinder's
    orientation on line 1), so that the plant's DC gain is positive and the
    PI gains apply as in :func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    point : GridPoint
        The grid point (cylinder, direction, stroke fraction, load mass).
    speed : float
        Piston speed of the operating point [m/s].

    Returns
    -------
    plant : control.StateSpace
        Linearised plant, ``omega_ref`` [rad/s] -> piston velocity [m/s].
    op : OperatingPoint
        The trimmed operating point.
    """
    params = _load_params(system, point)
    topo = iehec_topology(system, params)
    role = topo.cylinder(point.cylinder)
    op = trim(system, cylinder=point.cylinder, speed=point.direction * role.sign * speed,
              position=point.position * role.stroke, params=params)
    G = linearize(system, op, inputs=[f"{topo.pump}.omega_ref"], outputs=[role.velocity],
                  remove_states=held_states(system, point.cylinder))
    return role.sign * G, op


@dataclass
class TuningResult:
    """Gains, their per-point loop metrics and the verification on the nonlinear model.

    Attributes
    ----------
    spec : TuningSpec
        The tuning run.
    design : PIDesign
        The robust gain set and how it was found.
    points : list of GridPoint
        The grid points.
    plants : list of control.StateSpace
        The linearised loop plant at each point.
    ops : list of OperatingPoint
        The trimmed operating point at each point.
    metrics : list of LoopMetrics
        Loop metrics (margins, Ms, bandwidth) of the gains at each point.
    schedule : dict
        Grid point -> gains tuned for that point alone (the gain schedule).
    steps : list of dict
        Nonlinear step verification at each point (:func:`verify_steps`).
    cycle : dict
        Thesis-cycle verification: IAE and growth ratio of the tuned and the hand gains.
    """

    spec: TuningSpec
    design: PIDesign
    points: list[GridPoint]
    plants: list[control.StateSpace]
    ops: list[OperatingPoint]
    metrics: list
    schedule: dict[GridPoint, PIDesign] = field(default_factory=dict)
    steps: list[dict] = field(default_factory=list)
    cycle: dict = field(default_factory=dict)

    def gains(self, base: PIGains | None = None) -> PIGains:
        """The tuned gains as the controller's :class:`~iehec_ocp.control.velocity_pi.PIGains`.

        Parameters
        ----------
        base : PIGains, optional
            Gains whose feed-forward and tracking time are kept (default ``PIGains(0, 0)``: the default ones).

        Returns
        -------
        PIGains
            ``Kp`` and ``Ki`` tuned, the other settings from ``base``.
        """
        base = base or PIGains(0.0, 0.0)
        return dataclasses.replace(self.design.gains, feedforward=base.feedforward, tracking_time=base.tracking_time,
                                   source=f"tuned: {self.design.method}")

    def rows(self) -> list[dict]:
        """One row per grid point: margins, Ms, bandwidth, resonance, verification.

        Returns
        -------
        list of dict
            One dict per grid point, keyed by column name.
        """
        rows = []
        steps = {s["point"]: s for s in self.steps}
        for pt, m, G in zip(self.points, self.metrics, self.plants, strict=True):
            poles = np.linalg.eigvals(G.A) if G.nstates else np.array([])
            osc = poles[np.abs(poles.imag) > 1e-6]
            wn = float(np.abs(osc).min()) if osc.size else float("nan")
            row = {"point": pt.label, "cylinder": pt.cylinder, "direction": pt.direction,
                   "position": pt.position, "mass": pt.mass, "gain_margin_db": m.gain_margin_db,
                   "phase_margin_deg": m.phase_margin_deg, "Ms": m.Ms, "bandwidth_rad_s": m.bandwidth,
                   "stable": m.stable, "resonance_rad_s": wn}
            if pt in self.schedule:
                row["Kp_scheduled"] = self.schedule[pt].gains.kp
                row["Ki_scheduled"] = self.schedule[pt].gains.ki
            s = steps.get(pt.label)
            if s:
                row.update({k: s[k] for k in ("overshoot", "overshoot_linear", "settling_time",
                                              "settling_time_linear", "iae", "iae_linear")})
            rows.append(row)
        return rows

    def table(self) -> str:
        """Human-readable summary.

        Returns
        -------
        str
            The run's summary: gains, one line per grid point and the verification.
        """
        d = self.design
        lines = [f"{self.spec.name}: method {d.method}, Kp = {d.gains.kp:.4g} (rad/s)/(m/s), Ki = {d.gains.ki:.4g} "
                 f"(rad/s)/m, worst Ms = {max(m.Ms for m in self.metrics):.3f} (limit {self.spec.Ms_max})"]
        lines.append(f"{'point':<26}{'GM [dB]':>9}{'PM [deg]':>10}{'Ms':>7}{'BW [rad/s]':>12}"
                     f"{'OS [%]':>8}{'OS lin':>8}{'IAE':>10}{'IAE lin':>10}")
        for r in self.rows():
            lines.append(f"{r['point']:<26}{r['gain_margin_db']:>9.1f}{r['phase_margin_deg']:>10.1f}"
                         f"{r['Ms']:>7.3f}{r['bandwidth_rad_s']:>12.1f}"
                         f"{100 * r.get('overshoot', math.nan):>8.1f}{100 * r.get('overshoot_linear', math.nan):>8.1f}"
                         f"{r.get('iae', math.nan):>10.2e}{r.get('iae_linear', math.nan):>10.2e}")
        if self.cycle:
            c = self.cycle
            lines.append(f"thesis cycle: IAE tuned {c['iae_tuned']:.4g} m vs hand gains {c['iae_hand']:.4g} m; "
                         f"late/early error ratio {c['growth_tuned']:.2f} (tuned), {c['growth_hand']:.2f} (hand)")
        return "\n".join(lines)

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write the gains file (``<name>_gains.toml``, a ``[pi]`` table), the per-point CSV and the table.

        Everything goes into ``out_dir``; the spec's ``[tuning] output`` is written only by
        :meth:`write_gains` (``iehec-ocp tune --write-gains``), so that a run never overwrites a
        tracked gains file unless told to.

        Parameters
        ----------
        out_dir : str or Path
            Output folder.

        Returns
        -------
        dict
            ``{"csv": ..., "table": ..., "gains": ...}``: the paths written.
        """
        out_dir = Path(out_dir)
        rows = self.rows()
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n", restval="")
        w.writeheader()
        w.writerows(rows)
        return {"csv": write_atomic(out_dir / f"{self.spec.name}_points.csv", buf.getvalue()),
                "table": write_atomic(out_dir / f"{self.spec.name}.txt", self.table() + "\n"),
                "gains": self.write_gains(out_dir / f"{self.spec.name}_gains.toml")}

    def write_gains(self, path: str | Path) -> Path:
        """Write the tuned gains (a gains file: ``[pi]`` table with a header naming the run) to ``path``, whole.

        Parameters
        ----------
        path : str or Path
            Destination gains file (TOML).

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        base = load_gains(self.spec.hand_gains) if self.spec.hand_gains else PIGains(0.0, 0.0)
        g = self.gains(base)
        doc = {"pi": {"kp": g.kp, "ki": g.ki, "feedforward": g.feedforward, "tracking_time": g.tracking_time}}
        header = (f"# PI gains tuned by `iehec-ocp tune {self.spec.source}` ({self.design.method}, "
                  f"Ms_max = {self.spec.Ms_max}); worst Ms over the grid = "
                  f"{max(m.Ms for m in self.metrics):.3f}\n")
        return write_atomic(path, header + tomli_w.dumps(doc))


def _tune(spec: TuningSpec, plants: list[control.StateSpace], system: SystemModel,
          progress: bool = False) -> PIDesign:
    if spec.method == "migo":
        return tune_migo(plants, Ms_max=spec.Ms_max)
    if spec.method == "cycle_iae":
        hand = load_gains(spec.hand_gains) if spec.hand_gains else None
        return tune_cycle_iae(system, plants, Ms_max=spec.Ms_max, duration=min(spec.cycle_duration, 4.0),
                              start=tune_migo(plants, Ms_max=spec.Ms_max), hand=hand,
                              max_evaluations=spec.max_evaluations, progress=progress)
    nominal = plants[len(plants) // 2]
    if spec.method == "phase_margin":
        return tune_phase_margin(nominal, phase_margin_deg=spec.phase_margin_deg)
    fit = fit_foptd(nominal)
    return tune_simc(fit.K, fit.T, fit.L, plant=plants)


def tune_cycle_iae(system: SystemModel, plants: list[control.StateSpace], *, Ms_max: float = 1.4,
                   duration: float = 4.0, start: PIDesign | None = None, hand: PIGains | None = None,
                   max_evaluations: int = 60, progress: bool = False) -> PIDesign:
    """Gains that minimise the nonlinear thesis-cycle IAE subject to ``Ms <= Ms_max`` on the grid.

    The objective is :func:`cycle_iae` of a ``duration``-second thesis cycle
    simulated on the full nonlinear model (the PI integrates the valve/shaft
    lag after every switch, which no linear criterion sees); the constraint is
    the maximum sensitivity of every grid plant, evaluated on the exact
    linearisations.  Nelder-Mead on (log Kp, log Ki) with an exact-penalty
    for the Ms constraint, started from ``start`` (default: MIGO); the best
    feasible point evaluated is returned.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    plants : list of control.StateSpace
        Linearised loop plants of the grid (for the Ms constraint).
    Ms_max : float, optional
        Bound on the maximum sensitivity [-].
    duration : float, optional
        Length of the simulated thesis cycle [s].
    start : PIDesign, optional
        Start of the search (default: the MIGO design).
    hand : PIGains, optional
        Gains whose feed-forward and tracking time are kept.
    max_evaluations : int, optional
        Most cycle simulations.
    progress : bool, optional
        Print one line per evaluation.

    Returns
    -------
    PIDesign
        The best feasible gains found, with their metrics on the grid.
    """
    from scipy.optimize import minimize

    topo = iehec_topology(system)
    cyc = thesis_cycle(topo, duration=duration)
    start = start or tune_migo(plants, Ms_max=Ms_max)
    base = hand or PIGains(0.0, 0.0)
    best = {"J": math.inf, "z": None}
    history = []

    def worst_ms(kp, ki):
        C = PIGains(kp, ki).controller()
        return max(loop_metrics(G, C).Ms for G in plants)

    def objective(z):
        kp, ki = float(np.exp(z[0])), float(np.exp(z[1]))
        ms = worst_ms(kp, ki)
        if ms > Ms_max:
            return 1e3 * (1 + ms - Ms_max)
        gains = PIGains(kp, ki, base.feedforward, base.tracking_time)
        try:
            r = Simulator(close_velocity_loop(system, gains)).run(cyc.schedule, cyc.duration)
        except Exception:  # noqa: BLE001 - a failed simulation is an infeasible point
            return 1e3
        J = cycle_iae(r)[0]
        history.append((kp, ki, ms, J))
        if progress:
            print(f"    cycle-IAE tuning: Kp = {kp:8.1f}, Ki = {ki:9.1f}, Ms = {ms:.3f}, IAE = {J:.5f} m",
                  flush=True)
        if J < best["J"]:
            best.update(J=J, z=(kp, ki, ms))
        return J

    z0 = np.log([max(start.gains.kp, 1.0), max(start.gains.ki, 1.0)])
    minimize(objective, z0, method="Nelder-Mead",
             options={"maxfev": max_evaluations, "xatol": 0.02, "fatol": 1e-5, "initial_simplex":
                      np.array([z0, z0 + [0.7, 0.0], z0 + [0.0, -0.7]])})
    if best["z"] is None:
        raise RuntimeError("cycle-IAE tuning found no gains with Ms <= Ms_max whose cycle simulates")
    kp, ki, ms = best["z"]
    gains = PIGains(kp, ki, source="cycle_iae")
    return PIDesign(gains, method="cycle_iae", metrics=tuple(loop_metrics(G, gains.controller()) for G in plants),
                    info={"objective_iae_m": best["J"], "worst_Ms": ms, "evaluations": len(history),
                          "cycle_duration_s": duration, "start": (start.gains.kp, start.gains.ki)})


def _step_metrics(t, y, final) -> tuple[float, float, float]:
    """Overshoot (fraction), 2 % settling time [s], IAE of ``final - y`` [m]."""
    overshoot = max(0.0, (np.max(y) - final) / final)
    outside = np.abs(y - final) > 0.02 * abs(final)
    settle = float(t[np.nonzero(outside)[0][-1]]) if outside.any() else 0.0
    return overshoot, settle, float(np.trapezoid(np.abs(final - y), t))


def verify_steps(system: SystemModel, result_points, plants, ops, design: PIDesign, gains: PIGains,
                 step: float, duration: float) -> list[dict]:
    """Velocity-reference steps on the nonlinear closed loop at every grid point.

    The closed loop starts at the trimmed operating point (integrator state
    set so that the speed reference is continuous) with the active cylinder's
    valves open; the reference steps by ``step`` in the pumping sense.  The
    linear prediction is ``G (F + C) / (1 + G C)`` with the feed-forward gain
    ``F`` of the loop.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    result_points : list of GridPoint
        The grid points.
    plants : list of control.StateSpace
        The linearised loop plant at each point.
    ops : list of OperatingPoint
        The trimmed operating point at each point.
    design : PIDesign
        The gains to verify (the linear prediction uses them).
    gains : PIGains
        The controller settings of the closed loop (feed-forward, tracking time).
    step : float
        Velocity-reference step [m/s].
    duration : float
        Simulated time after the step [s].

    Returns
    -------
    list of dict
        Per point: time [s], nonlinear and linear velocity responses [m/s], overshoot, settling time [s] and IAE [m].
    """
    loop = close_velocity_loop(system, gains)
    sim = Simulator(loop, rtol=1e-6, atol=1e-6)
    out = []
    C = design.gains.controller()
    for pt, G, op in zip(result_points, plants, ops, strict=True):
        topo = iehec_topology(system, op.p)
        role = topo.cylinder(pt.cylinder)
        ff = gains.feedforward * role.area_line1 / topo.flow_per_radian  # Eq. 3.2 inverted
        v0 = system.evaluate_outputs(op.x, op.u, op.p)[role.velocity] \
            if role.velocity not in system.state_index else op.state(role.velocity)
        omega0 = op.input(f"{topo.pump}.omega_ref")
        x0 = np.concatenate([op.x, np.zeros(loop.nx - system.nx)])
        # integral so that omega_ref = ff v0 sigma + Ki xi equals the trimmed reference
        x0[loop.state(f"pi.{pt.cylinder}.integral")] = (omega0 - ff * role.sign * v0) / gains.ki
        inputs = {f"{v}.U_in": topo.u_max for v in role.valves}
        inputs.update({f"{c.name}.v_ref": 0.0 for c in topo.cylinders})
        inputs[f"{pt.cylinder}.v_ref"] = v0 + role.sign * step
        r = sim.run(Schedule.constant(inputs), duration, x0=x0, params=_load_params(system, pt))
        dv = role.sign * (r[role.velocity] - v0)
        T = control.feedback(G * C, 1) + control.feedback(G, C) * ff
        _, y_lin = control.forced_response(T, r.t, np.full_like(r.t, step))
        os_, st, iae = _step_metrics(r.t, dv, step)
        os_l, st_l, iae_l = _step_metrics(r.t, np.asarray(y_lin).ravel(), step)
        out.append({"point": pt.label, "t": r.t, "v": dv, "v_linear": np.asarray(y_lin).ravel(),
                    "overshoot": os_, "settling_time": st, "iae": iae, "overshoot_linear": os_l,
                    "settling_time_linear": st_l, "iae_linear": iae_l})
    return out


def cycle_iae(result: SimulationResult, period: float = 10.0) -> tuple[float, float]:
    """Tracking of a thesis-cycle run, independent of the controller's internals.

    Returns the IAE [m] of the connected cylinder's velocity against its
    reference ``v_ref`` (each cylinder weighted by its valve commands), and
    the ratio of the largest such error in the second period of the (periodic)
    cycle to that in the first: a growing oscillation shows as a ratio well
    above 1.

    Parameters
    ----------
    result : SimulationResult
        A thesis-cycle run of the closed velocity loop.
    period : float, optional
        Period of the cycle [s].

    Returns
    -------
    iae : float
        IAE of the connected cylinder's velocity [m].
    growth : float
        Largest error in the second period over that in the first [-].
    """
    s = result.system
    topo = iehec_topology(s)
    err = np.zeros_like(result.t)
    for c in topo.cylinders:
        w = sum(result.input(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        err += w * np.abs(result.input(f"{c.name}.v_ref") - result[f"{c.name}.v"])
    # the same phase of two periods, away from the start and from the reversals
    first = (result.t > 0.2 * period) & (result.t < 0.5 * period)
    second = (result.t > 1.2 * period) & (result.t < 1.5 * period)
    growth = float(err[second].max() / max(err[first].max(), 1e-12)) if second.any() else float("nan")
    return float(np.trapezoid(err, result.t)), growth


def run_tuning(spec: TuningSpec, *, verify: bool = True, progress: bool = True) -> TuningResult:
    """Trim, linearise, tune and verify (see module docstring).

    Parameters
    ----------
    spec : TuningSpec
        The tuning run.
    verify : bool
        Run the nonlinear verification (steps at each point, thesis cycle).
    progress : bool
        Print one line per grid point.

    Returns
    -------
    TuningResult
        Gains, per-point plants and metrics, the gain schedule and the verification.
    """
    if not Path(spec.model).is_file():
        raise TuningSpecError("no such file", path=spec.source, key="[tuning] model", value=str(spec.model),
                              allowed="a model file, relative to the spec file")
    system = load_model(spec.model).system
    check_spec_model(spec, system)
    points = spec.grid()
    plants, ops = [], []
    for k, pt in enumerate(points, start=1):
        G, op = velocity_plant(system, pt, spec.speed)
        plants.append(G)
        ops.append(op)
        if progress:
            print(f"  [{k}/{len(points)}] trimmed and linearised {pt.label}: {G.nstates} states, "
                  f"omega_ref = {op.input('iehec.omega_ref'):.1f} rad/s", flush=True)
    if progress:
        print(f"  tuning ({spec.method})", flush=True)
    design = _tune(spec, plants, system, progress)
    metrics = [loop_metrics(G, design.gains.controller()) for G in plants]
    schedule = {}
    if spec.method in ("migo", "cycle_iae"):
        sched = tune_migo_schedule({pt: G for pt, G in zip(points, plants, strict=True)}, Ms_max=spec.Ms_max)
        schedule = dict(sched)
    result = TuningResult(spec, design, points, plants, ops, metrics, schedule)
    if verify:
        hand = load_gains(spec.hand_gains) if spec.hand_gains else PIGains(1000.0, 10000.0)
        gains = result.gains(hand)
        if progress:
            print("  verifying velocity steps on the nonlinear model", flush=True)
        result.steps = verify_steps(system, points, plants, ops, design, gains, spec.step, spec.step_duration)
        topo = iehec_topology(system)
        cyc = thesis_cycle(topo, duration=spec.cycle_duration)
        runs = {}
        for label, g in (("tuned", gains), ("hand", hand)):
            if progress:
                print(f"  thesis cycle with the {label} gains", flush=True)
            r = Simulator(close_velocity_loop(system, g)).run(cyc.schedule, cyc.duration)
            runs[label] = cycle_iae(r)
        result.cycle = {"iae_tuned": runs["tuned"][0], "iae_hand": runs["hand"][0],
                        "growth_tuned": runs["tuned"][1], "growth_hand": runs["hand"][1]}
    return result
