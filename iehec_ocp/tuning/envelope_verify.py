"""Verification of envelope-tuned gains on the nonlinear model, next to other gain sets.

For every gain set (fixed gains or a schedule):

* velocity-reference steps at the worst points of the certificate (each cylinder and direction at
  nominal parameters, and the worst uncertainty corner with its parameters): the closed loop starts
  at the trimmed operating point (integrator set so that the speed reference is continuous) and
  the speed steps by ``step`` towards the inside of the envelope (up from its lower half, down
  from its upper half: a step beyond the feed limit only measures the saturation), for at most the
  time the piston needs to reach 80 % of the way to the end of its stroke (a worst point near an end
  moves towards it); overshoot, 2 % settling time and IAE of the nonlinear response, and the same of
  the linear prediction ``G (F + C) / (1 + G C)``;
* the thesis cycle (section 7.1: +-0.1 m/s, valves alternating every 100 ms): velocity-tracking IAE
  and the late/early error ratio (:func:`~iehec_ocp.tuning.cycle_tuning.cycle_iae`);
* the comparison cycle (section 7.4: each cylinder 0.2 m in 5 s and back under the position loop
  around the velocity PI): IAE of the position error and of the velocity tracking.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from iehec_ocp.control.gain_schedule import GainSchedule
from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.position import close_iehec_position_loop
from iehec_ocp.control.velocity_pi import close_velocity_loop, integral_state
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import comparison_cycle_iehec, thesis_cycle
from iehec_ocp.simulation.simulator import SimulationResult, Simulator, recommended_tolerance
from iehec_ocp.tuning.cycle_tuning import cycle_iae
from iehec_ocp.tuning.envelope import Envelope, EnvelopePoint, envelope_plant
from iehec_ocp.tuning.run import step_metrics

__all__ = ["EnvelopeVerification", "envelope_step", "comparison_iae", "verify_envelope"]

Gains = PIGains | GainSchedule


def _at(gains: Gains, point: EnvelopePoint) -> PIGains:
    return gains.gains(point.cylinder, point.signed_speed, point.mass) if isinstance(gains, GainSchedule) else gains


def envelope_step(system: SystemModel, loop: SystemModel, gains: Gains, point: EnvelopePoint,
                  params: Mapping[str, float] | None, step: float, duration: float) -> dict:
    """Velocity-reference step of the closed loop ``loop`` at an envelope point (module docstring).

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC circuit (trimmed and linearised at the point).
    loop : SystemModel
        The closed loop of ``system`` with ``gains`` (:func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`).
    gains : PIGains or GainSchedule
        The gains of ``loop`` (a schedule is evaluated at the point for the linear prediction).
    point : EnvelopePoint
        Where the step starts.
    params : mapping or None
        Parameter overrides (the uncertainty corner's values), ``None``: nominal.
    step : float
        Change of the speed magnitude [m/s] (``> 0`` faster, ``< 0`` slower).
    duration : float
        Longest simulated time [s]; shortened so that the piston covers at most 80 % of the way to
        the stroke end it moves towards (at least 0.1 s).

    Returns
    -------
    dict
        ``point`` (label), ``step`` [m/s], ``t`` [s], ``v`` and ``v_linear`` (velocity change in the
        pumping sense [m/s], nonlinear and linear prediction, arrays on ``t``), ``overshoot``
        (fraction), ``settling_time`` (2 % band) [s] and ``iae`` [m] of the response normalised to a
        positive step, the same with suffix ``_linear``, and the gains ``kp``, ``ki`` applied there.
    """
    G, op = envelope_plant(system, point, params)
    topo = iehec_topology(system, op.p)
    role = topo.cylinder(point.cylinder)
    y = system.evaluate_outputs(op.x, op.u, op.p)
    v0 = op.state(role.velocity) if role.velocity in system.state_index else y[role.velocity]
    g = _at(gains, point)
    ff = g.feedforward * role.area_line1 / topo.flow_per_radian  # Eq. 3.2 inverted, pumping sense
    x0 = np.concatenate([op.x, np.zeros(loop.nx - system.nx)])
    name, value = integral_state(gains, point.cylinder, op.input(f"{topo.pump}.omega_ref") - ff * role.sign * v0)
    x0[loop.state(name)] = value
    inputs = {f"{v}.U_in": topo.u_max for v in role.valves}
    inputs.update({f"{c.name}.v_ref": 0.0 for c in topo.cylinders})
    # the step in the pumping sense: the speed magnitude changes by +-step
    dp = point.direction * step
    x = point.position * role.stroke
    room = role.stroke - x if role.sign * point.direction > 0 else x  # to the end it moves towards [m]
    duration = min(duration, max(0.1, 0.8 * room / (point.speed + abs(step))))
    inputs[f"{point.cylinder}.v_ref"] = v0 + role.sign * dp
    r = Simulator(loop, rtol=1e-6, atol=1e-6).run(Schedule.constant(inputs), duration, x0=x0, params=op.p)
    dv = role.sign * (r[role.velocity] - v0)
    C = g.controller()
    T = control.feedback(G * C, 1) + control.feedback(G, C) * ff
    _, y_lin = control.forced_response(T, r.t, np.full_like(r.t, dp))
    y_lin = np.asarray(y_lin).ravel()
    unit = abs(dp)  # metrics of the response normalised to a positive step
    os_, st, iae = step_metrics(r.t, dv * np.sign(dp), unit)
    os_l, st_l, iae_l = step_metrics(r.t, y_lin * np.sign(dp), unit)
    return {"point": point.label, "step": step, "t": r.t, "v": dv, "v_linear": y_lin, "overshoot": os_,
            "settling_time": st, "iae": iae, "overshoot_linear": os_l, "settling_time_linear": st_l,
            "iae_linear": iae_l, "kp": g.kp, "ki": g.ki}


def comparison_iae(result: SimulationResult) -> tuple[float, float]:
    """IAE of the position error [m s] and of the velocity tracking [m] of a comparison-cycle run.

    The velocity error of each cylinder is weighted by its valve commands (as :func:`cycle_iae`).

    Parameters
    ----------
    result : SimulationResult
        A run of the comparison cycle under the position loop
        (:func:`~iehec_ocp.control.position.close_iehec_position_loop`; its ``ref.<cylinder>.error``
        and ``ref.<cylinder>.v_ref`` outputs).

    Returns
    -------
    position_iae : float
        Time integral of the summed absolute position errors [m s].
    velocity_iae : float
        Time integral of the valve-weighted absolute velocity-tracking errors [m].
    """
    s = result.system
    topo = iehec_topology(s)
    pos = sum(np.abs(result[f"ref.{c.name}.error"]) for c in topo.cylinders)
    vel = np.zeros_like(result.t)
    for c in topo.cylinders:
        w = sum(result.input(f"{v}.U_in") for v in c.valves) / (len(c.valves) * topo.u_max)
        vel += w * np.abs(result[f"ref.{c.name}.v_ref"] - result[f"{c.name}.v"])
    return float(np.trapezoid(pos, result.t)), float(np.trapezoid(vel, result.t))


@dataclass
class EnvelopeVerification:
    """Steps at the worst points and the two cycles, per gain set.

    Attributes
    ----------
    steps : dict
        Gain-set label -> one :func:`envelope_step` dict per point.
    cycles : dict
        Gain-set label -> ``{"thesis_iae", "thesis_growth", "comparison_position_iae",
        "comparison_velocity_iae"}``.
    points : list of EnvelopePoint
    certificates : dict
        Gain-set label -> its :class:`~iehec_ocp.tuning.certificate.Certificate` over the envelope
        (filled by the caller for the gain sets that were not tuned there).
    """

    steps: dict[str, list[dict]] = field(default_factory=dict)
    cycles: dict[str, dict[str, float]] = field(default_factory=dict)
    points: list[EnvelopePoint] = field(default_factory=list)
    certificates: dict[str, Any] = field(default_factory=dict)

    def table(self) -> str:
        """Step IAE per point and the cycle numbers, one row per gain set.

        Returns
        -------
        str
            A header, one row per gain set (step IAE [m] / overshoot [%] per point, thesis-cycle IAE
            and growth ratio, comparison-cycle position and velocity IAE), one line per step point,
            and the worst ``Ms`` of every certificate.
        """
        lines = ["nonlinear verification (steps at the certificate's worst points; thesis and comparison cycles)"]
        head = "".join(f"{'step ' + str(k + 1) + ' IAE/OS':>18}" for k in range(len(self.points)))
        lines.append(f"{'gains':<20}{head}{'thesis IAE':>12}{'growth':>8}{'comp. pos':>11}{'comp. vel':>11}")
        for label, steps in self.steps.items():
            cells = "".join(f"{s['iae']:>11.2e}/{100 * s['overshoot']:>4.0f}% " for s in steps)
            c = self.cycles.get(label, {})
            lines.append(f"{label:<20}{cells}{c.get('thesis_iae', math.nan):>12.4f}"
                         f"{c.get('thesis_growth', math.nan):>8.2f}{c.get('comparison_position_iae', math.nan):>11.4f}"
                         f"{c.get('comparison_velocity_iae', math.nan):>11.4f}")
        first = next(iter(self.steps.values()), [])
        for k, p in enumerate(self.points):
            dp = first[k]["step"] if k < len(first) else math.nan
            lines.append(f"  step {k + 1}: {p.label}, speed {dp:+g} m/s (magnitude)")
        for label, c in self.certificates.items():
            lines.append(f"  certificate of {label}: worst Ms {c.nominal.value:.4f} nominal at "
                         f"{c.nominal.point.label if c.nominal.point else '-'}"
                         + (f", {c.worst_corner.value:.4f} at the corners" if c.corners else ""))
        return "\n".join(lines)


def verify_envelope(system: SystemModel, gain_sets: Mapping[str, Gains], points: Sequence[EnvelopePoint],
                    corner_params: Mapping[EnvelopePoint, Mapping[str, float]] | None = None, *, step: float = 0.02,
                    step_duration: float = 0.6, cycle_duration: float = 20.0, envelope: Envelope | None = None,
                    progress: bool = False) -> EnvelopeVerification:
    """Steps at ``points`` and the thesis and comparison cycles for every gain set (module docstring).

    With ``envelope``, a point in the upper half of its case's speed range steps down (``-step``).

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC circuit.
    gain_sets : mapping of str to PIGains or GainSchedule
        Label -> gain set; each is closed around ``system`` and verified.
    points : sequence of EnvelopePoint
        Where the steps start (e.g. the certificate's worst points).
    corner_params : mapping, optional
        Point -> its parameter overrides (the points of uncertainty corners); other points nominal.
    step : float
        Change of the speed magnitude of every step [m/s].
    step_duration : float
        Longest simulated time of each step [s] (:func:`envelope_step`).
    cycle_duration : float
        Length of the thesis cycle [s].
    envelope : Envelope, optional
        The envelope the points come from (sets the step direction; without it every step is ``+step``).
    progress : bool
        Print one line per gain set.

    Returns
    -------
    EnvelopeVerification
        The steps and cycle numbers per gain set label (``certificates`` left empty).
    """
    def signed(p: EnvelopePoint) -> float:
        if envelope is None or p.case not in envelope.speeds:
            return step
        lo, hi = envelope.speeds[p.case]
        return -step if p.speed > 0.5 * (lo + hi) else step

    out = EnvelopeVerification(points=list(points))
    topo = iehec_topology(system)
    tol = recommended_tolerance(system)
    thesis = thesis_cycle(topo, duration=cycle_duration)
    comparison = comparison_cycle_iehec(topo)
    for label, g in gain_sets.items():
        if progress:
            print(f"  verifying {label}: steps at {len(points)} points, thesis and comparison cycles", flush=True)
        loop = close_velocity_loop(system, g)
        out.steps[label] = [envelope_step(system, loop, g, p, (corner_params or {}).get(p), signed(p),
                                          step_duration) for p in points]
        r = Simulator(loop, rtol=tol, atol=tol).run(thesis.schedule, thesis.duration)
        iae, growth = cycle_iae(r)
        rc = Simulator(close_iehec_position_loop(loop), rtol=tol, atol=tol).run(comparison.schedule,
                                                                                comparison.duration)
        pos, vel = comparison_iae(rc)
        out.cycles[label] = {"thesis_iae": iae, "thesis_growth": growth, "comparison_position_iae": pos,
                             "comparison_velocity_iae": vel}
    return out
