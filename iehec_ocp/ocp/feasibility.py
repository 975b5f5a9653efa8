"""Necessary conditions of a problem, checked before solving (clear errors instead of IPOPT failures).

Every check uses the model's own numbers at the problem's parameters (its topology): the targets
against the strokes and the time the pump needs at ``n_max``; the pressure window
``[p_min, relief setting - relief_margin]`` of the path constraints against the relief setting, the
charge pressure (the make-up check valves feed every line from the charge circuit, so no line stays
below it) and the pressure that holds each moved cylinder's load (``gravity / area``, in the chamber
the load presses on).  A problem failing one is refused with :class:`~iehec_ocp.ocp.problem.ProblemError`
(exit status 2 of ``iehec-ocp optimize``) naming the constraint, its value and why, before any IPOPT run.
"""

from __future__ import annotations

import math

import numpy as np

from iehec_ocp.io.validation import cylinder_limits
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.ocp.models import relief_setting
from iehec_ocp.ocp.problem import OcpProblem, ProblemError
from iehec_ocp.ocp.signals import cylinder_positions

__all__ = ["check_problem_feasibility", "check_pressure_window", "CHECK_VALVE_ALLOWANCE"]

#: How far below the charge pressure a line may sit with its make-up check valve open [Pa]
#: (the valves' cracking pressure, 0.5 bar in the bundled models, with margin).
CHECK_VALVE_ALLOWANCE = 1e5


def check_problem_feasibility(problem: OcpProblem, plant: SystemModel, x0: np.ndarray,
                              params: np.ndarray | None = None, topology: IehecTopology | None = None) -> None:
    """Check that every target can be reached.

    Parameters
    ----------
    problem : OcpProblem
        The cycle, targets and constraints.
    plant : SystemModel
        The circuit (with its topology).
    x0 : ndarray
        Initial state of ``plant`` (the start positions are its cylinders' position signals).
    params : ndarray, optional
        Parameter vector (default ``plant.p0``).
    topology : IehecTopology, optional
        ``iehec_topology(plant, params)``, if already evaluated.

    Raises
    ------
    ProblemError
        If the pressure window is empty or below what the circuit holds
        (:func:`check_pressure_window`), a target lies outside the stroke, a cylinder is unknown,
        or the time to a target is too short even at ``min(n_max flow, v_max)`` with the pump
        serving one cylinder at a time.
    """
    params = plant.p0 if params is None else np.asarray(params, float)
    topo = topology or iehec_topology(plant, params)
    check_pressure_window(problem, plant, x0, params)
    names = topo.names
    need_total = 0.0
    start = cylinder_positions(plant, topo, x0, params)
    last = {c: (0.0, start[c]) for c in names}
    for t in sorted(problem.targets, key=lambda t: t.time):
        if t.cylinder not in names:
            raise ProblemError(f"{problem.source}: target cylinder {t.cylinder!r} is not in the model; "
                               f"cylinders: {list(names)}")
        role = topo.cylinder(t.cylinder)
        if not (0.0 <= t.position <= role.stroke):
            raise ProblemError(f"{problem.source}: infeasible: target {t.cylinder} = {t.position * 1e3:g} mm at "
                               f"{t.time:g} s is beyond the stroke [0, {role.stroke * 1e3:g}] mm")
        v_pump = topo.n_max * topo.flow_per_radian / role.area_line1  # Eq. 3.2 at n_max
        v_lim = min(v_pump, problem.v_max)
        t_prev, x_prev = last[t.cylinder]
        dist = max(abs(t.position - x_prev) - t.tolerance, 0.0)
        need = dist / v_lim
        need_total += need
        if need > t.time - t_prev + 1e-9:
            raise ProblemError(f"{problem.source}: infeasible: target {t.cylinder} = {t.position * 1e3:g} mm at "
                               f"{t.time:g} s needs {need:.2f} s at {v_lim:.3f} m/s (n_max / v_max), only "
                               f"{t.time - t_prev:.2f} s available")
        last[t.cylinder] = (t.time, t.position)
    if need_total > problem.horizon + 1e-9:
        raise ProblemError(f"{problem.source}: infeasible: the targets need {need_total:.2f} s of pump time at "
                           f"n_max / v_max with one cylinder connected at a time, horizon {problem.horizon:g} s")


def _bar(p: float) -> str:
    return f"{p / 1e5:.4g} bar"


def check_pressure_window(problem: OcpProblem, plant: SystemModel, x0: np.ndarray,
                          params: np.ndarray | None = None) -> None:
    """Check that the path constraints' pressure window ``[p_min, relief - relief_margin]`` can be kept.

    Parameters
    ----------
    problem : OcpProblem
        The constraints (``p_min``, ``relief_margin``) and targets.
    plant : SystemModel
        The circuit (with its topology).
    x0 : ndarray
        Initial state (the pose at which the loads' gravity forces are taken).
    params : ndarray, optional
        Parameter vector (default ``plant.p0``).

    Raises
    ------
    ProblemError
        ``"<file>: [constraints] <key> = <value>: infeasible: ...; allowed: ..."`` when the window is
        empty (``p_min_bar`` at or above the relief setting, or ``relief_margin_bar`` leaving an
        upper bound at or below ``p_min``), when its upper bound lies below the charge pressure
        (less :data:`CHECK_VALVE_ALLOWANCE`), or below the pressure that holds the load of a
        cylinder with a target.
    """
    params = plant.p0 if params is None else np.asarray(params, float)
    relief = relief_setting(plant, params)
    if not math.isfinite(relief):
        return  # no relief valve: no upper bound to check
    p_min, margin = problem.p_min, problem.relief_margin
    p_max = relief - margin
    upper = f"the upper bound relief setting - relief_margin_bar = {_bar(relief)} - {_bar(margin)} = {_bar(p_max)}"

    def refuse(key: str, value: float, reason: str, allowed: str) -> None:
        raise ProblemError(f"infeasible: {reason}", path=problem.source, key=f"[constraints] {key}",
                           value=value / 1e5, allowed=allowed)

    if p_min >= relief:
        refuse("p_min_bar", p_min, f"the pressure window is empty: the main relief valve opens at {_bar(relief)}, "
               f"so no pressure stays above {_bar(p_min)} ({upper})", f"p_min_bar < {(p_max) / 1e5:.4g} bar")
    if p_max <= p_min:
        refuse("relief_margin_bar", margin, f"the pressure window is empty: {upper} is not above p_min_bar = "
               f"{_bar(p_min)}", f"relief_margin_bar < {(relief - p_min) / 1e5:.4g} bar")
    charge = float(plant.topology.at(params).hydraulics.charge_pressure)
    if math.isfinite(charge) and p_max < charge - CHECK_VALVE_ALLOWANCE:
        refuse("relief_margin_bar", margin, f"{upper} is below the charge pressure {_bar(charge)}: the make-up "
               "check valves feed every line from the charge circuit, so no line stays below it",
               f"relief_margin_bar <= {(relief - charge + CHECK_VALVE_ALLOWANCE) / 1e5:.4g} bar")
    moved = {t.cylinder for t in problem.targets}
    for lim in cylinder_limits(plant, params, x0):
        if lim.name not in moved or lim.gravity == 0.0:
            continue
        c = plant.topology.at(params).cylinder(lim.name)
        area, chamber = (float(c.area_A), "piston") if lim.gravity < 0 else (float(c.area_B), "rod")
        hold = abs(lim.gravity) / area
        if p_max < hold:
            refuse("relief_margin_bar", margin, f"{upper} is below the {_bar(hold)} that holds the load of "
                   f"{lim.name} in its {chamber} chamber (gravity {abs(lim.gravity):.4g} N on {area * 1e4:.4g} cm^2): "
                   "the load cannot be held, let alone moved", f"relief_margin_bar < {(relief - hold) / 1e5:.4g} bar")
