"""The joystick layer's flow-proportional time sharing as a reference on a cycle of cylinder targets.

``ocp/baselines.py``, :func:`flow_sharing_baseline` (thesis section 5.5): per interval between target
times each cylinder is connected for the share ``d_i`` of every 100 ms period that
:func:`~iehec_ocp.control.joystick.flow_duties` gives its straight-path flow ``a_1 |v_i|``, and its
velocity reference is ``v_i / d_i``, so that it moves at ``v_i`` on average.  Checked on the mass-load
comparison cycle (0.2 m in 5 s and back): the valve shares and references of the schedule, and that the
closed loop on the full model covers each cylinder's travel, never below the physical bound, with its
energy account closed.
"""

from __future__ import annotations

import numpy as np
import pytest

from iehec_ocp.control.joystick import flow_duties
from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.baselines import flow_sharing_baseline, straight_paths
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.problem import load_problem
from iehec_ocp.ocp.signals import cylinder_positions

from .conftest import ROOT


@pytest.fixture(scope="module")
def comparison():
    prob = load_problem(ROOT / "design" / "ocp_comparison.toml")
    return Ocp(load_model(prob.model).system, prob).setup(quick=True, log=lambda m: None)


def _sample(sched, t: np.ndarray) -> dict[str, np.ndarray]:
    """Every input of a schedule at the times ``t`` (the row in force, as the simulator holds it)."""
    k = np.maximum(np.searchsorted(sched.times, t, side="right") - 1, 0)
    return {n: np.asarray(v)[k] for n, v in sched.values.items()}


def test_valve_shares_and_references_follow_the_flows(comparison):
    s = comparison
    ver, sched = flow_sharing_baseline(s.plant, s.problem, s.x0, s.params, gains=s.gains)
    cyls = s.topology.cylinders
    _, vel = straight_paths(s.problem, cylinder_positions(s.plant, s.topology, s.x0, s.params))
    duty = flow_duties([c.area_line1 * abs(vel[c.name][0]) for c in cyls])
    t = np.linspace(0.0, 5.0, 50001)[:-1]  # the first interval, finely sampled
    u = _sample(sched, t)
    for c, d in zip(cyls, duty, strict=True):
        valve = u[f"{c.valves_A[0]}.U_in"]
        assert np.mean(valve > 0) == pytest.approx(d, abs=2e-3)          # connected a share d of the time
        v_ref = u[f"{c.name}.v_ref"]
        assert np.mean(v_ref * (valve > 0)) == pytest.approx(vel[c.name][0], rel=2e-3)  # mean speed v_i
    for k, e in ver.target_errors.items():
        # the velocity PI under time sharing overshoots (its integrator restarts behind the reference at
        # every reconnection; measured +54 mm on the lift), but each cylinder covers its 0.2 m travel
        assert abs(e) < 0.3 * 0.2, k
    assert ver.energy_iehec >= ver.bound  # never below the potential energy over the drive efficiencies
    assert ver.balance < 1e-4
