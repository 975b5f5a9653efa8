"""Tip targets in the user's terms: the load's tip at a point of its plane, resolved into cylinder targets.

A tip target ``(x, z)`` at time ``t`` with tolerance ``r`` (a distance in the plane) becomes one
target per cylinder: the strokes of the inverse kinematics (the load's
:meth:`~iehec_ocp.model.load.MechanicalLoad.tip_strokes`: for the crane the closed form of thesis
section 4.5 with the singularity check of section 4.7), each with a tolerance ``tau_i = r / (2
|dp/dx_i|)`` from the columns of the tip's Jacobian with respect to the strokes at that pose (finite
differences of the model's own tip outputs): any stroke errors within those tolerances keep the tip
within ``|dp| <= sum_i |dp/dx_i| tau_i = r`` of the point.  The whole pipeline (NLP, rounding,
correction, verification) then works on cylinder targets; :func:`tip_errors` reports the distance of
the simulated tip from each point.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.ocp.problem import OcpProblem, ProblemError, Target, TipTarget
from iehec_ocp.ocp.signals import signal_function

__all__ = ["TIP_OUTPUTS", "resolve_tip_targets", "tip_errors", "tip_jacobian"]

#: The load outputs of the tip position (base frame, z up) [m].
TIP_OUTPUTS = ("load.tip_x", "load.tip_y")


def tip_jacobian(plant: SystemModel, params: np.ndarray, strokes: dict[str, float], step: float = 1e-4,
                 tip_fn=None) -> np.ndarray:
    """The tip's Jacobian ``d (tip_x, tip_z) / d stroke`` at rest at the stroke positions (central differences).

    Parameters
    ----------
    plant : SystemModel
        A model with the tip outputs :data:`TIP_OUTPUTS`.
    params : ndarray
        Its parameter vector.
    strokes : dict
        Cylinder -> stroke position [m] (the pose).
    step : float
        Difference step [m].
    tip_fn : casadi.Function, optional
        ``signal_function(plant, TIP_OUTPUTS, params)``, built once by a caller that asks at many poses.

    Returns
    -------
    ndarray (2, n)
        One column per cylinder of ``strokes``, in its order [m/m].
    """
    F = tip_fn if tip_fn is not None else signal_function(plant, TIP_OUTPUTS, params)
    names = list(strokes)
    J = np.zeros((2, len(names)))
    for k, c in enumerate(names):
        up, dn = dict(strokes), dict(strokes)
        up[c] += step
        dn[c] -= step
        tip_up = np.asarray(F(plant.state_with_positions(up, params))).ravel()
        tip_dn = np.asarray(F(plant.state_with_positions(dn, params))).ravel()
        J[:, k] = (tip_up - tip_dn) / (2 * step)
    return J


def resolve_tip_targets(problem: OcpProblem, plant: SystemModel, params: np.ndarray) -> OcpProblem:
    """The problem with its tip targets replaced by cylinder targets (module docstring).

    Parameters
    ----------
    problem : OcpProblem
        The problem (its ``tip_targets``).
    plant : SystemModel
        The full model (its load's inverse kinematics and tip outputs).
    params : ndarray
        Its parameter vector (the payload does not move the tip; the pins and links do).

    Returns
    -------
    OcpProblem
        ``problem`` with one cylinder target per cylinder and tip target added (``problem`` itself
        when it has no tip target).

    Raises
    ------
    ProblemError
        Naming the target: the model has no tip, the point is out of reach, needs a singular pose
        or a stroke beyond an end.
    """
    if not problem.tip_targets:
        return problem
    load = plant.topology.load if plant.topology is not None else None
    out = list(problem.targets)
    for tt in problem.tip_targets:
        where = f"[[targets]] #{tt.index}" if tt.index else "tip target"
        point = f"tip ({tt.x * 1e3:g}, {tt.z * 1e3:g}) mm at {tt.time:g} s"
        try:
            if load is None or any(n not in plant.output_index for n in TIP_OUTPUTS):
                raise ValueError(f"the model {plant.name} has no tip (outputs {list(TIP_OUTPUTS)})")
            strokes = load.tip_strokes(plant.param_names, params, tt.x, tt.z)
        except ValueError as exc:
            raise ProblemError(f"{problem.source}: {where}: {point} cannot be reached: {exc}") from None
        cyls = {c.slot: c.name for c in plant.topology.iehec.cylinders}
        strokes = {cyls[s]: x for s, x in strokes.items()}
        J = tip_jacobian(plant, params, strokes)
        for k, (c, x) in enumerate(strokes.items()):
            tol = tt.tolerance / (len(strokes) * max(float(np.linalg.norm(J[:, k])), 1e-9))
            out.append(Target(c, tt.time, x, tol))
    return replace(problem, targets=tuple(out))


def tip_errors(result, tips: tuple[TipTarget, ...]) -> dict[str, float]:
    """Distance of the simulated tip from each tip target's point.

    Parameters
    ----------
    result : SimulationResult
        A run of a model with the outputs :data:`TIP_OUTPUTS`.
    tips : tuple of TipTarget
        The tip targets.

    Returns
    -------
    dict
        ``"tip@<t>s"`` -> distance [m] at the target's time.
    """
    out: dict[str, float] = {}
    for tt in tips:
        x = float(np.interp(tt.time, result.t, result[TIP_OUTPUTS[0]]))
        z = float(np.interp(tt.time, result.t, result[TIP_OUTPUTS[1]]))
        out[tt.label] = float(np.hypot(x - tt.x, z - tt.z))
    return out
