"""The receding-horizon controller on the crane: its load-level maps checked on the full model, tip
commands through the tip's Jacobian, and the closed loop following a tip line.

Small settings: maps on 16 speeds per direction, the first 3 s of the bundled tip line
(``design/mpc_crane_tip_line.csv``), 100 ms slots, a 1.5 s horizon, a 200 ms dwell.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from iehec_ocp.analysis.trim import trim
from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.bundled import bundled_file
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.commands import commands_from_schedule, load_commands, resolve_tip_trace
from iehec_ocp.mpc.controller import MpcController, MpcSettings
from iehec_ocp.mpc.loop import run_closed_loop
from iehec_ocp.mpc.reduced import build_reduced_model
from iehec_ocp.mpc.tip_commands import piston_speeds, tip_tracking
from iehec_ocp.ocp.signals import signal_function
from iehec_ocp.ocp.tip_targets import TIP_OUTPUTS

#: A 200 ms dwell (two slots), the default 1.5 s horizon; a generous budget (the machine's timing must not decide).
SETTINGS = MpcSettings(slot=0.1, horizon=1.5, min_dwell=0.2, budget=10.0)
#: Poses away from the load levels' poses (a grid over 10 .. 90 % of the strokes) [m].
POSES = ({"lift": 0.12, "tilt": 0.55}, {"lift": 0.40, "tilt": 0.20})


@pytest.fixture(scope="module")
def plant():
    return load_model(bundled_file("models/iehec_crane.toml")).system


@pytest.fixture(scope="module")
def reduced(plant):
    return build_reduced_model(plant, plant.p0, n_points=16)


def _pose_state(plant, pose):
    xp, x0 = plant.state_with_positions(pose, plant.p0), plant.x0
    return xp, {n: float(xp[i]) for n, i in plant.state_index.items() if xp[i] != x0[i]}


def test_load_level_maps_match_trims_of_the_full_crane_at_other_poses(plant, reduced):
    topo = iehec_topology(plant, plant.p0)
    assert reduced.n_levels == 3 and reduced.load_outputs == ("load.lift.F_gravity", "load.tilt.F_gravity")
    # the load matters: the lift's power at 0.06 m/s differs between its lightest and heaviest level
    lift = topo.names.index("lift")
    lv = reduced.levels[lift]
    assert abs(float(reduced.power(lift, 0.06, [1, 0, 0])) - float(reduced.power(lift, 0.06, [0, 0, 1]))) > 500.0
    loads = signal_function(plant, reduced.load_outputs, plant.p0)
    hold = {f"{reduced.charge.node}.p": reduced.p_charge}
    for pose in POSES:
        xp, base = _pose_state(plant, pose)
        lam, _, _ = reduced.schedule(np.asarray(loads(xp)).ravel())
        assert np.allclose(lam.sum(axis=1), 1.0) and np.all(lam >= 0)
        for k, c in enumerate(topo.cylinders):
            for v in (-0.06, 0.02, 0.06):
                with contextlib.redirect_stderr(io.StringIO()):
                    rest = trim(plant, cylinder=c.name, speed=0.0, position=pose[c.name], params=plant.p0,
                                x_guess=base)
                    op = trim(plant, cylinder=c.name, speed=v, position=pose[c.name], params=plant.p0,
                              x_guess=rest.x, hold=hold)
                p_full = plant.evaluate_outputs(op.x, op.u, op.p)[f"{topo.pump}.P_hyd"]
                om_full = op.input(f"{topo.pump}.omega_ref")
                # measured: equal to 0.1 W (the steady hydraulics are affine in the load); 2 % + 20 W allowed
                assert abs(float(reduced.power(k, v, lam[k])) - p_full) <= 0.02 * abs(p_full) + 20.0, (pose, c.name, v)
                assert abs(float(reduced.omega(k, v, lam[k])) - om_full) <= 0.01 * abs(om_full) + 0.5
    assert all(m.v_min < 0 < m.v_max for m in lv)


def test_tip_commands_through_the_jacobian_equal_the_inverse_kinematics(plant):
    topo = iehec_topology(plant, plant.p0)
    pose = {"lift": 0.20, "tilt": 0.50}
    xp, _ = _pose_state(plant, pose)
    tip = np.asarray(signal_function(plant, TIP_OUTPUTS, plant.p0)(xp)).ravel()
    v_tip = np.array([0.12, 0.05])
    v = piston_speeds(plant, plant.p0, pose, v_tip)
    # the load's closed-form inverse kinematics (section 4.5) differentiated along the tip velocity
    load = plant.topology.load
    slot = {c.name: c.slot for c in topo.cylinders}
    dt = 1e-3
    up = load.tip_strokes(plant.param_names, plant.p0, *(tip + v_tip * dt))
    dn = load.tip_strokes(plant.param_names, plant.p0, *(tip - v_tip * dt))
    v_ik = np.array([(up[slot[n]] - dn[slot[n]]) / (2 * dt) for n in pose])
    assert np.allclose(v, v_ik, rtol=1e-3, atol=1e-6), (v, v_ik)
    with pytest.raises(ValueError, match="singular pose"):  # fully folded: both strokes move the tip alike
        piston_speeds(plant, plant.p0, {"lift": 0.001, "tilt": 0.001}, v_tip)


def test_tip_path_maps_to_the_strokes_of_its_points(plant):
    trace = load_commands(bundled_file("design/mpc_crane_tip_line.csv"), plant)
    assert trace.pending and trace.tip is not None
    res = resolve_tip_trace(trace, plant, plant.x0, plant.p0, 0.1)
    assert not res.pending and np.all(np.abs(res.velocities) <= 0.15)
    pos = signal_function(plant, tuple(c.position for c in iehec_topology(plant).cylinders), plant.p0)
    start = np.asarray(pos(plant.x0)).ravel()
    end = start + 0.1 * res.velocities.sum(axis=0)
    # the line ends 0.2 m short of its start: both strokes inside the references' 5 mm margin
    assert np.all(end - start > [5e-3, -1.0]) and np.all(end - start < [1.0, -5e-3])
    bad = Schedule(np.array([0.0, 1.0]), {"tip.vx": np.array([0.1, 0.0]), "lift.v_ref": np.array([0.0, 0.0])})
    with pytest.raises(ValueError, match="mixed"):
        commands_from_schedule(plant, bad)


def test_closed_loop_follows_the_tip_line(plant, reduced):
    trace = load_commands(bundled_file("design/mpc_crane_tip_line.csv"), plant, duration=3.0)
    ctl = MpcController(plant, SETTINGS, model=reduced)
    run = run_closed_loop(plant, ctl, trace, gains=load_gains(bundled_file("design/velocity_pi_crane_tuned.toml")),
                          rtol=1e-5)
    assert run.aborted == "" and run.fallbacks == 0 and run.tip_unmapped == 0
    assert len(run.modes) == 30 and run.dwell_violations(SETTINGS.min_dwell, SETTINGS.slot) == 0
    topo = iehec_topology(plant)
    u = run.result.u
    cmd = np.column_stack([np.max([u[:, plant.input(f"{v}.U_in")] for v in c.valves], axis=0)
                           for c in topo.cylinders])
    assert np.all(np.count_nonzero(cmd > 0, axis=1) <= 1)  # one cylinder's valves at a time
    assert {1, 2} <= set(run.modes.tolist())
    err = run.tracking()
    # strokes: the lift moves 21 mm, the tilt -28 mm in these 3 s; measured RMS 1.6 / 2.1 mm, max 4.6 / 5.4 mm
    # (a 50 ms dwell: 1.1 / 1.4, 3.1 / 3.9 mm); bounds 1.5 x those
    assert np.all(err["rms"] < 3.2e-3) and np.all(err["max"] < 8.5e-3), err
    tip = tip_tracking(run.result, run.trace.tip)
    # the tip moves 0.43 m.  1 mm of lift stroke moves it 23 mm (the Jacobian's column at the start pose), so
    # its error is the lift's magnified: a 200 ms dwell leaves the lift unserved for 0.2 s and more at 8 mm/s,
    # 1.6 mm of stroke, 37 mm at the tip.  Measured RMS 30 mm, max 92 mm (a 50 ms dwell: 21 / 61 mm); bounds
    # 1.5 x those
    assert tip["rms"] < 0.045 and tip["max"] < 0.14, tip
    tips = np.column_stack([run.result[n] for n in TIP_OUTPUTS])
    assert np.hypot(*(tips[-1] - tips[0])) > 0.35
