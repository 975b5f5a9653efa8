"""The PI baselines of the receding-horizon controller (iehec_ocp.mpc.baselines) on an operator trace.

Small settings: the first 7.5 s of operator trace 3 (seed 0), where the thesis alternation's doubled
lowering command (-0.09 m/s -> -0.18 m/s) lies beyond the 0.15 m/s piston speed limit; simulated on the
full circuit model (mass loads), about 1 s.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from iehec_ocp.io.bundled import DEFAULT_MODEL, bundled_file
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.baselines import V_MAX, thesis_on_commands
from iehec_ocp.mpc.commands import operator_traces
from iehec_ocp.mpc.loop import resting_state


@pytest.fixture(scope="module")
def plant():
    return load_model(bundled_file(DEFAULT_MODEL)).system


@pytest.fixture(scope="module")
def trace(plant):
    tr = operator_traces(plant, seed=0, n=5, duration=30.0)[3]
    return replace(tr, duration=7.5)


@pytest.fixture(scope="module")
def thesis_run(plant, trace):
    names = iehec_topology(plant).names
    x0 = resting_state(plant, dict(zip(names, trace.start, strict=True)), plant.p0)
    return thesis_on_commands(plant, trace, x0, plant.p0)


def test_thesis_reference_is_the_doubled_command_saturated_at_the_speed_limit(plant, trace, thesis_run):
    # thesis section 7.1: the pistons' speed is limited to 0.15 m/s; each cylinder has half the time
    r = thesis_run.result
    inside = np.min(np.abs(r.t[:, None] - trace.times[None, :]), axis=1) > 1e-6  # samples between command rows
    for k, c in enumerate(trace.cylinders):
        ref = r.input(f"{c}.v_ref")
        want = np.clip(2.0 * np.array([trace.at(t)[k] for t in r.t]), -V_MAX, V_MAX)
        assert np.max(np.abs(ref)) <= V_MAX + 1e-12
        np.testing.assert_allclose(ref[inside], want[inside], atol=1e-12)
    assert np.max(np.abs(2.0 * trace.velocities[trace.times < trace.duration])) > V_MAX  # the limit binds here


def test_charge_line_does_not_empty_on_the_fast_lowering(plant, thesis_run):
    # without the limit the charge line emptied at 6.6 s (gauge < 0) and never recovered
    pc = thesis_run.result.x[:, plant.state(f"{plant.topology.hydraulics.charge_nodes[0]}.p")]
    accumulator_precharge = 15e5  # spec section 2: 1.0 L gas at 15 bar
    assert pc.min() > accumulator_precharge
