"""The receding-horizon controller against the offline optimum on the tiny problem (design/ocp_tiny.toml:
lift out 30 mm and tilt in 15 mm in 0.6 s, six 100 ms slots).

With the horizon covering the whole problem (six slots, the commands known ahead: ``preview``) the
controller sees what the offline optimum sees; its closed-loop energy on the full model is then
within 5 % of the offline optimum's verified energy, and it reaches the targets.  The offline solve
(``quick``) takes ~30 s on 2 cores.
"""

from __future__ import annotations

import numpy as np
import pytest

from iehec_ocp.io.bundled import bundled_file
from iehec_ocp.io.model_file import load_model
from iehec_ocp.mpc.commands import comparison_commands
from iehec_ocp.mpc.controller import MpcController, MpcSettings
from iehec_ocp.mpc.horizon import HorizonWeights
from iehec_ocp.mpc.loop import run_closed_loop
from iehec_ocp.ocp.problem import load_problem
from iehec_ocp.ocp.solve import solve_problem

TINY = bundled_file("design/ocp_tiny.toml")


@pytest.fixture(scope="module")
def problem():
    return load_problem(TINY)


@pytest.fixture(scope="module")
def offline(problem):
    return solve_problem(problem, quick=True, log=lambda m: None)


def test_whole_horizon_closed_loop_is_near_the_offline_optimum(problem, offline):
    plant = load_model(problem.model).system
    trace, _ = comparison_commands(plant, TINY)
    assert trace.duration == pytest.approx(problem.horizon)
    # the targets' tolerance (3 mm) is tight: the tracking weighted so that a millimetre costs about what
    # moving the lift's load costs
    settings = MpcSettings(slot=problem.slot, horizon=problem.horizon, preview=True, budget=10.0,
                           min_dwell=problem.min_dwell, weights=HorizonWeights(tracking=2e7, terminal=2e6))
    run = run_closed_loop(plant, MpcController(plant, settings), trace)
    assert run.aborted == "" and run.fallbacks == 0
    e_off = offline.verification.energy_iehec
    assert offline.verification.targets_met
    assert run.energy == pytest.approx(e_off, rel=0.05), (run.energy, e_off)
    names = run.cylinders
    for tgt in problem.targets:
        k = names.index(tgt.cylinder)
        assert abs(run.positions[-1, k] - tgt.position) < 5e-3, (tgt.cylinder, run.positions[-1, k], tgt.position)
    # and far below the thesis alternation on the same targets (the offline solution's own reference)
    assert run.energy < 0.75 * offline.summary()["thesis_energy_J"]
    assert np.all(run.solve_times < 10.0)
