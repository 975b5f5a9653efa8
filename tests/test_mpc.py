"""The receding-horizon controller (iehec_ocp.mpc) in closed loop on the full model, and its command files.

Small settings: a 2 s trace with both cylinders commanded, 100 ms slots, a 1 s horizon; the plant is the
full circuit model (mass loads).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iehec_ocp.io.bundled import DEFAULT_MODEL, bundled_file
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import ScheduleError
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.commands import CommandTrace, load_commands
from iehec_ocp.mpc.controller import CAP_FRACTION, MpcController, MpcSettings
from iehec_ocp.mpc.loop import run_closed_loop

#: A 200 ms dwell (two slots); a generous time budget: the shared test machine's timing must not decide
#: (the budget's fallback is tested on its own).
SETTINGS = MpcSettings(slot=0.1, horizon=1.0, min_dwell=0.2, budget=10.0)


@pytest.fixture(scope="module")
def plant():
    return load_model(bundled_file(DEFAULT_MODEL)).system


@pytest.fixture(scope="module")
def controller(plant):
    return MpcController(plant, SETTINGS)


def _trace(plant, duration: float = 2.0) -> CommandTrace:
    """Both cylinders commanded at once: lift out then back, tilt in then at rest."""
    names = iehec_topology(plant).names
    times = np.array([0.0, 0.8, 1.4])
    v = np.zeros((3, len(names)))
    v[:, names.index("lift")] = [0.04, -0.03, 0.0]
    v[:, names.index("tilt")] = [-0.03, -0.03, 0.0]
    return CommandTrace("short", times, v, names, duration, "test")


@pytest.fixture(scope="module")
def short_run(plant, controller):
    return run_closed_loop(plant, controller, _trace(plant))


def test_decisions_respect_dwell_and_one_cylinder_at_a_time(plant, short_run):
    run = short_run
    assert run.aborted == ""
    assert len(run.modes) == 20
    assert set(np.unique(run.modes)) <= {0, 1, 2}
    assert run.dwell_violations(SETTINGS.min_dwell, SETTINGS.slot) == 0
    # the commands of the valves: one cylinder's valves at a time (the valve signals' transition aside)
    u = run.result.u
    topo = iehec_topology(plant)
    cmd = np.column_stack([np.max([u[:, plant.input(f"{v}.U_in")] for v in c.valves], axis=0)
                           for c in topo.cylinders])
    assert np.all(np.count_nonzero(cmd > 0, axis=1) <= 1)
    assert 2 <= run.switches <= 19  # both cylinders served, not every slot
    assert run.fallbacks == 0


def test_closed_loop_tracks(short_run):
    run = short_run
    err = run.tracking()
    # references moving 32 mm (lift out and back) and 42 mm (tilt): tracked within millimetres (the PI
    # baselines' position drift is not corrected at all)
    assert np.all(err["rms"] < 6e-3), err
    assert np.all(err["max"] < 15e-3), err
    assert np.all(np.abs(run.positions[-1] - run.reference[-1]) < 8e-3)
    st = run.solve_times
    assert st.size == 20 and np.all(np.isfinite(st)) and np.all(st > 0)
    assert run.energy > 0


def test_realtime_cap_bounds_each_solve_by_the_measured_iteration_time(plant, controller):
    capped = MpcController(plant, SETTINGS.with_(realtime_cap=True, budget=0.1), model=controller.model)
    assert 0 < capped.t_iter < 0.01  # about 1.5 ms per iteration (not compiled) on the 2 shared cores
    assert capped.max_iter == min(SETTINGS.max_iter, max(5, math.floor(CAP_FRACTION * 0.1 / capped.t_iter)))
    run = run_closed_loop(plant, capped, _trace(plant, 1.0))
    assert run.aborted == "" and len(run.decisions) == 10
    assert all(d.iterations <= 2 * capped.max_iter for d in run.decisions)  # a solve and at most one retry


def test_forced_solver_failure_falls_back_and_completes(plant, controller):
    failing = MpcController(plant, SETTINGS.with_(max_iter=1, accept_feasible=False), model=controller.model)
    run = run_closed_loop(plant, failing, _trace(plant, 1.0))
    assert run.aborted == ""
    assert run.fallbacks == len(run.decisions) == 10
    assert all(d.reason for d in run.decisions)
    assert run.result.t[-1] == pytest.approx(1.0)
    # the fallback is the thesis alternation: the cylinders in turn
    assert list(run.modes[:4]) == [1, 2, 1, 2]
    # a budget no solve meets: the same
    late = MpcController(plant, SETTINGS.with_(budget=1e-6), model=controller.model)
    run2 = run_closed_loop(plant, late, _trace(plant, 0.5))
    assert run2.fallbacks == 5 and "budget" in run2.decisions[0].reason


@pytest.mark.parametrize("text, words", [
    ("time,lift.v_ref\n0,0.05\n1,0\n", ["first column must be 't'"]),
    ("t,lift.vref\n0,0.05\n1,0\n", ["unknown column", "lift.vref", "lift.v_ref"]),
    ("t,lift.v_ref,tilt.v_ref\n0,nan,0\n1,0,0\n", ["row 2", "lift.v_ref"]),
    ("t,lift.v_ref\n0,0.05\n0.5,0.4\n1,0\n", ["beyond the speed limit", "lift.v_ref", "0.4", "0.15"]),
    ("t,tilt.v_ref\n0.2,0.05\n1,0\n", ["t = 0"]),
])
def test_bad_command_files_are_refused_clearly(plant, tmp_path, text, words):
    f = tmp_path / "cmd.csv"
    f.write_text(text)
    with pytest.raises(ScheduleError) as info:
        load_commands(f, plant)
    msg = str(info.value)
    assert "cmd.csv" in msg
    for w in words:
        assert w in msg, msg


def test_command_file_held_between_rows(plant, tmp_path):
    f = tmp_path / "ok.csv"
    f.write_text("t,tilt.v_ref\n0,-0.02\n0.5,0\n1.0,0\n")
    tr = load_commands(f, plant)
    names = iehec_topology(plant).names
    assert tr.duration == pytest.approx(1.0)
    assert tr.at(0.49)[names.index("tilt")] == pytest.approx(-0.02)
    assert tr.at(0.51)[names.index("tilt")] == 0.0
    assert np.all(tr.velocities[:, names.index("lift")] == 0.0)  # not commanded: at rest
