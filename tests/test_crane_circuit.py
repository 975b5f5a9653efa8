"""The crane as the load of the IEHEC circuit, Cartesian control and crane figures (issue 4).

Physics checks, not numbers copied from the code: the crane model file is
the mass-load circuit with the crane load; the energy balance electric ->
hydraulic -> mechanical closes on the thesis cycle; the Cartesian layer maps
a tip velocity to the joint rates of the inverse Jacobian (Eq. 4.35) and
the cylinder velocities of the lever arms; the joystick line stays on its
line within a stated bound; the figures are written.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib

import numpy as np
import pytest

from iehec_ocp.apps.crane_figures import crane_figures
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.joystick import (
    SINGULAR_BAND,
    TIP_INPUTS,
    cartesian_control,
    crane_values,
    cylinder_velocity_map,
    flow_duties,
)
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.loads.crane import (
    SingularConfigurationError,
    check_singularity,
    joint_angle_from_stroke,
    joint_rates,
    lever_arm,
    position_jacobian,
    tip_position,
)
from iehec_ocp.loads.crane.parameters import links_from_params, mounts_from_params
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.joystick_cycles import (
    joystick_line_cycle,
    joystick_simulation,
    path_tracking_error,
    travel_cycle,
)
from iehec_ocp.simulation.simulator import Simulator

from .conftest import DEFAULT_GAINS, DEFAULT_MODEL, ROOT

CRANE_MODEL = ROOT / "models" / "iehec_crane.toml"
#: The crane results are converged at 1e-6 (at 1e-4, the CLI default, they are not).
RTOL = 1e-6
#: Velocity-PI gains for the joystick test: a third of design/thesis_pi.toml (set for 500 kg
#: masses; on the crane they make the tilt loop ring, and the path error is then sensitive to
#: small changes: about 90 mm on this line, see studies/crane_cycles.py).
CRANE_GAINS = load_gains(ROOT / "design" / "velocity_pi_crane_tuned.toml")  # tuned on the crane (MIGO)
#: Stated bound of the joystick-line path error (0.5 m line, cycle defaults, CRANE_GAINS;
#: measured 30 mm max, 5.4 mm RMS, the same at rtol 1e-5 .. 1e-7).
MAX_CROSS_TRACK = 0.05  # m
RMS_CROSS_TRACK = 0.015  # m


@pytest.fixture(scope="module")
def crane_plant():
    return load_model(CRANE_MODEL).system


@pytest.fixture(scope="module")
def crane_topology(crane_plant):
    return iehec_topology(crane_plant)


@pytest.fixture(scope="module")
def crane_loop(crane_plant, crane_topology):
    return close_velocity_loop(crane_plant, load_gains(DEFAULT_GAINS))


@pytest.fixture(scope="module")
def crane_thesis_short(crane_loop, crane_topology):
    cyc = thesis_cycle(crane_topology, duration=3.0)
    return Simulator(crane_loop, rtol=RTOL, atol=RTOL).run(cyc.schedule, cyc.duration)


@pytest.fixture(scope="module")
def joystick_run(crane_plant):
    system, cyc = joystick_simulation(crane_plant, CRANE_GAINS, length=0.5)
    result = Simulator(system, rtol=RTOL, atol=RTOL).run(cyc.schedule, cyc.duration)
    return system, cyc, result


def _balance_ok(result):
    acc = energy_account(result)
    e_el = acc.electric["total"]
    assert abs(e_el) > 1e3  # a real cycle, kJ of electric energy
    assert acc.relative_residual < 1e-4
    assert abs(acc.residual) < 1e-4 * abs(e_el)
    return acc


# ------------------------------------------------------------------ model --
def test_crane_model_file_is_the_mass_circuit_with_the_crane_load(crane_plant):
    crane = tomllib.loads(CRANE_MODEL.read_text())
    mass = tomllib.loads(DEFAULT_MODEL.read_text())
    frag = tomllib.loads((ROOT / "models" / "crane_params.toml").read_text())
    for key in ("fluid", "initial", "nodes", "components"):
        assert crane[key] == mass[key], key
    assert crane["load"] == frag["load"]
    assert crane["components"]["lift"]["body"] == "lift" and crane["components"]["tilt"]["body"] == "tilt"
    s = crane_plant
    assert s.topology.slots == ("lift", "tilt")
    assert [(c.name, c.position_state) for c in s.topology.iehec.cylinders] == [("lift", "crane.theta1"),
                                                                               ("tilt", "crane.theta2")]
    for n in ("crane.theta1", "crane.theta2", "crane.omega1", "crane.omega2"):
        assert n in s.state_index
    xdot = np.asarray(s.f(s.x0, s.u0, s.p0)).ravel()
    assert np.all(np.isfinite(xdot))
    # initial pose: the stroke positions of the file, tip where the kinematics put it
    out = s.evaluate_outputs(s.x0, s.u0)
    assert out["lift.x"] == pytest.approx(crane["load"]["lift_x0_mm"] * 1e-3, abs=1e-9)
    assert out["tilt.x"] == pytest.approx(crane["load"]["tilt_x0_mm"] * 1e-3, abs=1e-9)
    vals = crane_values(s)
    q0 = (s.x0[s.state("crane.theta1")], s.x0[s.state("crane.theta2")])
    assert [out["load.tip_x"], out["load.tip_y"]] == pytest.approx(
        list(tip_position(q0, links_from_params(vals))), abs=1e-12)


def test_crane_velocity_loop_reads_the_piston_velocity_output(crane_loop):
    """On the crane the piston velocity is an output (lever arm x joint rate); the PI error uses it."""
    s = crane_loop
    assert "lift.v" not in s.state_index and "lift.v" in s.output_index
    x = s.x0.copy()
    x[s.state("crane.omega1")] = 0.05
    u = s.inputs_with({"lift.v_ref": 0.08, "tilt.v_ref": -0.03})
    y = s.evaluate_outputs(x, u)
    assert y["pi.lift.error"] == pytest.approx(0.08 - y["lift.v"], abs=1e-12)
    assert y["pi.tilt.error"] == pytest.approx(-(-0.03 - y["tilt.v"]), abs=1e-12)
    assert abs(y["lift.v"]) > 1e-3  # the joint rate really moves the lift piston
    assert "pi.lift.integral" in s.state_index


# -------------------------------------------------------- energy balance --
def test_crane_thesis_cycle_energy_balance_short(crane_thesis_short):
    r = crane_thesis_short
    acc = _balance_ok(r)
    # positive pumping in the first half lifts both loads: lift extends, tilt retracts
    assert r["lift.x"][-1] > r["lift.x"][0] + 0.05
    assert r["tilt.x"][-1] < r["tilt.x"][0] - 0.05
    assert acc.stored["potential"] > 0
    assert acc.electric_drawn > acc.stored["potential"]  # no free lunch


def test_crane_thesis_cycle_energy_balance_full(crane_loop, crane_topology):
    """The full 20 s cycle (about 5-7 s wall at rtol 1e-6)."""
    cyc = thesis_cycle(crane_topology)
    r = Simulator(crane_loop, rtol=RTOL, atol=RTOL).run(cyc.schedule, cyc.duration)
    acc = _balance_ok(r)
    assert acc.losses["relief"] >= 0 and acc.losses["throttling"] > 0


# ------------------------------------------------------- Cartesian layer --
def _mid_state(system, lift_x=0.2, tilt_x=0.4):
    vals = crane_values(system)
    lift, tilt = mounts_from_params(vals)
    q = (float(joint_angle_from_stroke(lift_x, lift)), float(joint_angle_from_stroke(tilt_x, tilt)))
    x = system.state_with({"crane.theta1": q[0], "crane.theta2": q[1],
                           "crane.omega1": 0.01, "crane.omega2": -0.02})
    return x, q, vals


def test_cartesian_layer_maps_a_pure_tip_x_command_to_the_inverse_jacobian(crane_loop, crane_topology):
    cart = cartesian_control(crane_loop)
    assert "lift.v_ref" not in cart.input_index and "tilt.v_ref" not in cart.input_index
    assert set(TIP_INPUTS) <= set(cart.input_index)
    x, q, vals = _mid_state(cart)
    links = links_from_params(vals)
    lift, tilt = mounts_from_params(vals)
    duty = 0.3
    u = cart.inputs_with({"tip.vx": 0.1, "tip.vy": 0.0, "tip.duty.lift": duty,
                          "sv_1A_1.U_in": 10.0, "sv_1A_2.U_in": 10.0,
                          "sv_1B_1.U_in": 10.0, "sv_1B_2.U_in": 10.0})
    out = cart.evaluate_outputs(x, u)
    qd = joint_rates(q, (0.1, 0.0), links)
    qd_model = np.array([out["cartesian.theta1_dot_ref"], out["cartesian.theta2_dot_ref"]])
    assert qd_model == pytest.approx(qd, rel=1e-10, abs=1e-14)
    # the joint rates move the tip in pure x (Eq. 4.35 inverts Eq. 4.34)
    assert np.asarray(position_jacobian(q, links)) @ qd_model == pytest.approx([0.1, 0.0], abs=1e-12)
    # cylinder velocity = lever arm x joint rate; the reference of the window = that / duty
    v_lift = float(lever_arm(q[0], lift)) * qd[0]
    assert out["cartesian.lift.v_mean_ref"] == pytest.approx(v_lift, rel=1e-10)
    assert out["cartesian.lift.v_ref"] == pytest.approx(v_lift / duty, rel=1e-10)
    assert out["cartesian.tilt.v_mean_ref"] == pytest.approx(float(lever_arm(q[1], tilt)) * qd[1], rel=1e-10)
    # chamber flow -> IEHEC speed feed-forward (lift valves open: Eq. 3.2 inverted)
    role = crane_topology.cylinder("lift")
    assert out["cartesian.lift.flow"] == pytest.approx(role.area_line1 * abs(v_lift), rel=1e-10)
    den = crane_topology.radian_volume * crane_topology.eta_vol
    assert out["pi.omega_ff"] == pytest.approx(role.sign * role.area_line1 * v_lift / duty / den, rel=1e-9)
    # actual tip velocity output = J omega
    assert [out["cartesian.tip_vx"], out["cartesian.tip_vy"]] == pytest.approx(
        list(np.asarray(position_jacobian(q, links)) @ [0.01, -0.02]), rel=1e-10)


def test_singularity_guard_is_exact_outside_the_band_and_bounded_inside():
    from iehec_ocp.loads.crane.parameters import default_values

    vals = default_values()
    links = links_from_params(vals)
    lift, tilt = mounts_from_params(vals)
    v = (0.1, 0.05)
    q_ok = (0.3, -0.4)
    m = cylinder_velocity_map(q_ok, v, links, lift, tilt)
    assert m["damping"] == 0.0
    assert m["theta_dot"] == pytest.approx(joint_rates(q_ok, v, links), rel=1e-12)
    for t2 in (-0.03, -1e-3, -1e-6, 0.0, 1e-6, 0.02):
        q = (0.3, t2)
        with pytest.raises(SingularConfigurationError):
            check_singularity(q, SINGULAR_BAND, links)  # the numeric tool still refuses
        g = cylinder_velocity_map(q, v, links, lift, tilt)
        assert g["damping"] > 0 and np.all(np.isfinite(g["theta_dot"]))
        # damped least squares: |theta_dot| <= |v| max sigma / (sigma^2 + lambda^2) <= |v| / (2 lambda)
        assert np.linalg.norm(g["theta_dot"]) <= np.linalg.norm(v) / (2 * np.sqrt(g["damping"])) * (1 + 1e-9)
        # and the tip still moves (nearly) as commanded along the well-conditioned direction
        J = np.asarray(position_jacobian(q, links))
        assert np.dot(J @ g["theta_dot"], v) > 0
    # the guard is continuous at the band edge (C1 in the determinant)
    edge = float(np.arcsin(SINGULAR_BAND))
    a = cylinder_velocity_map((0.3, -edge + 1e-7), v, links, lift, tilt)["theta_dot"]
    b = cylinder_velocity_map((0.3, -edge - 1e-7), v, links, lift, tilt)["theta_dot"]
    assert a == pytest.approx(b, rel=1e-5)


def test_flow_duties():
    d = flow_duties([3e-4, 1e-4], q_min=0.0, min_duty=0.0)
    assert d == pytest.approx([0.75, 0.25])
    d = flow_duties([1e-3, 0.0], min_duty=0.15)
    assert d == pytest.approx([0.85, 0.15]) and d.sum() == pytest.approx(1.0)
    assert flow_duties([0.0, 0.0]) == pytest.approx([0.5, 0.5])
    with pytest.raises(ValueError, match="min_duty"):
        flow_duties([1.0, 1.0], min_duty=0.6)


# ------------------------------------------------------------------ cycles --
def test_joystick_cycle_plan(crane_topology, crane_plant, crane_loop):
    vals = crane_values(crane_plant)
    cyc = joystick_line_cycle(crane_topology, vals, length=0.5)
    # the plan goes out to the end of the line and back to the start
    dist = np.linalg.norm(cyc.tip_plan - cyc.start, axis=1)
    assert dist.max() == pytest.approx(0.5, abs=1e-9)
    assert np.linalg.norm(cyc.tip_plan[-1] - cyc.start) < 1e-9
    assert np.linalg.norm(cyc.end - cyc.start) == pytest.approx(0.5)
    # every valve period is shared, never both cylinders at once, duties sum to 1
    assert np.allclose(cyc.duties.sum(axis=1), 1.0) and cyc.duties.min() >= 0.15 - 1e-12
    sched = cyc.schedule
    lift_on = sched.values["sv_1A_1.U_in"] > 0
    tilt_on = sched.values["sv_2A_1.U_in"] > 0
    assert not np.any(lift_on & tilt_on) and np.all(lift_on | tilt_on)
    # flow split: the IEHEC delivers the same flow in both windows, a_i |v_i| / d_i
    links = links_from_params(vals)
    lift, tilt = mounts_from_params(vals)
    from iehec_ocp.loads.crane import inverse_kinematics

    checked = 0
    for k in range(len(cyc.duties)):
        v = (cyc.tip_plan[k + 1] - cyc.tip_plan[k]) / (cyc.t_plan[k + 1] - cyc.t_plan[k])
        if np.linalg.norm(v) < 0.1 or cyc.duties[k].min() < 0.16:
            continue
        q = inverse_kinematics(*(0.5 * (cyc.tip_plan[k] + cyc.tip_plan[k + 1])), links)
        m = cylinder_velocity_map(q, v, links, lift, tilt)
        flows = [crane_topology.cylinder(c).area_line1 * abs(m[c]) / d
                 for c, d in zip(("lift", "tilt"), cyc.duties[k], strict=True)]
        assert flows[0] == pytest.approx(flows[1], rel=0.02)
        checked += 1
    assert checked > 5
    cart = cartesian_control(crane_loop)
    sched.input_matrix(cart.input_names, cart.u0)  # every scheduled input exists
    with pytest.raises(ValueError, match="stroke"):
        joystick_line_cycle(crane_topology, vals, direction_deg=215.0, length=0.5)
    with pytest.raises(ValueError, match="split"):
        joystick_line_cycle(crane_topology, vals, split="random")


def test_travel_cycle(crane_topology):
    cyc = travel_cycle(crane_topology)
    assert cyc.duration == 10.0
    first, second = cyc.schedule.at(1.0), cyc.schedule.at(6.0)
    assert first["lift.v_ref"] == pytest.approx(0.08) and first["tilt.v_ref"] == pytest.approx(-0.08)
    assert second["lift.v_ref"] == pytest.approx(-0.08) and second["tilt.v_ref"] == pytest.approx(0.08)


# ---------------------------------------------------------- joystick line --
def test_joystick_line_tracking_and_energy(joystick_run):
    system, cyc, r = joystick_run
    err = path_tracking_error(r, cyc)
    assert err.max_cross_track < MAX_CROSS_TRACK
    assert err.rms_cross_track < RMS_CROSS_TRACK
    assert 0.9 < err.reach < 1.1  # went out to (about) the end of the line, not beyond
    assert err.final_error < 0.05  # and came back
    _balance_ok(r)
    # the tip moved out along the line: its farthest point is near the planned end
    tip = np.column_stack([r["load.tip_x"], r["load.tip_y"]])
    assert np.linalg.norm(tip - cyc.end, axis=1).min() < 0.1


# ------------------------------------------------------------------ figures --
def test_crane_figures_are_written(joystick_run, crane_thesis_short, tmp_path):
    _, cyc, r = joystick_run
    files = crane_figures(r, tmp_path / "joy", cycle=cyc, prefix="joy_", label="joystick line")
    files.update({f"thesis_{k}": v for k, v in
                  crane_figures(crane_thesis_short, tmp_path / "thesis", label="thesis cycle").items()})
    keys = {"fig7_7_positions", "fig7_8_velocities", "fig7_9_power", "crane_poses", "tip_path"}
    assert keys <= set(files)
    for paths in files.values():
        assert {p.suffix for p in paths} == {".png", ".pdf"}
        for p in paths:
            assert p.exists() and p.stat().st_size > 5000


def test_study_script_quick(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "studies" / "crane_cycles.py"), "--quick",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = (tmp_path / "crane_cycles.csv").read_text().splitlines()
    assert rows[0].startswith("run,") and len(rows) == 4  # header, thesis, comparison, joystick
    assert len(list((tmp_path / "figures").glob("*.png"))) >= 13
