"""Necessary conditions of a problem, checked before solving (clear errors instead of IPOPT failures)."""

from __future__ import annotations

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.ocp.problem import OcpProblem, ProblemError
from iehec_ocp.ocp.signals import cylinder_positions

__all__ = ["check_problem_feasibility"]


def check_problem_feasibility(problem: OcpProblem, plant: SystemModel, x0: np.ndarray,
                              params: np.ndarray | None = None, topology: IehecTopology | None = None) -> None:
    """Check that every target can be reached.

    Parameters
    ----------
    problem : OcpProblem
    plant : SystemModel
    x0 : ndarray
        Initial state of ``plant`` (the start positions are its cylinders' position signals).
    params : ndarray, optional
        Parameter vector (default ``plant.p0``).
    topology : IehecTopology, optional
        ``iehec_topology(plant, params)``, if already evaluated.

    Raises
    ------
    ProblemError
        If a target lies outside the stroke, a cylinder is unknown, or the
        time to a target is too short even at ``min(n_max flow, v_max)`` with the
        pump serving one cylinder at a time.
    """
    params = plant.p0 if params is None else np.asarray(params, float)
    topo = topology or iehec_topology(plant, params)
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
