"""Tests of the log-crane kinematics, cylinder geometry, Lagrangian dynamics
and the CraneLoad adapter (iehec_ocp.loads.crane, thesis chapter 4)."""

from __future__ import annotations

import math
import pathlib
import tomllib

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.loads.crane import (
    CRANE_FILE_DEFAULTS,
    DEFAULT_BODIES,
    DEFAULT_LINKS,
    LIFT_MOUNT,
    TILT_MOUNT,
    CraneBodies,
    CraneLinks,
    CraneLoad,
    CylinderMount,
    SingularConfigurationError,
    check_singularity,
    coriolis_matrix,
    coriolis_vector,
    cylinder_length,
    default_values,
    equations_of_motion,
    forward_dynamics,
    forward_kinematics,
    gravity_load_report,
    inverse_kinematics,
    jacobian_base_frame,
    jacobian_tip_frame,
    joint_angle_from_length,
    joint_angle_from_stroke,
    joint_range,
    joint_rates,
    lever_arm,
    mass_matrix,
    mount_report,
    mounts_from_params,
    position_jacobian,
    static_cylinder_forces,
    stroke_position,
    tip_pose,
    tip_position,
    tip_velocity,
)
from iehec_ocp.model.load import GRAVITY
from iehec_ocp.model.units import split_key

ROOT = pathlib.Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(20240607)


def _regular_angles(n: int, size: int) -> np.ndarray:
    """Random angle sets with theta2 at least 6 deg away from 0 and pi."""
    out = []
    while len(out) < size:
        t = RNG.uniform(-math.pi, math.pi, n)
        if abs(math.sin(t[1])) > 0.1:
            out.append(t)
    return np.array(out)


# ------------------------------------------------------------- kinematics --
def test_eq_4_34_jacobian_equals_automatic_differentiation():
    th = ca.SX.sym("th", 3)
    ad = ca.Function("ad", [th], [ca.jacobian(tip_pose(th), th)])
    eq = ca.Function("eq", [th], [jacobian_base_frame(th)])
    th2 = ca.SX.sym("th2", 2)
    ad2 = ca.Function("ad2", [th2], [ca.jacobian(tip_position(th2), th2)])
    links = CraneLinks(2.875, 2.58, 0.4, 0.3)  # a non-zero extension angle too
    th2l = ca.SX.sym("th2l", 2)
    ad2l = ca.Function("ad2l", [th2l], [ca.jacobian(tip_position(th2l, links), th2l)])
    for t in RNG.uniform(-math.pi, math.pi, (20, 3)):
        J_ad = np.array(ad(t))
        np.testing.assert_allclose(np.array(eq(t)), J_ad, rtol=0, atol=1e-10)
        np.testing.assert_allclose(jacobian_base_frame(t), J_ad, rtol=0, atol=1e-10)
        # tip frame: J0 = diag(R_4^0, 1) J4, Eq. 4.27
        phi = t.sum()
        R = np.array([[math.cos(phi), -math.sin(phi), 0], [math.sin(phi), math.cos(phi), 0],
                      [0, 0, 1]])
        np.testing.assert_allclose(R @ jacobian_tip_frame(t), J_ad, rtol=0, atol=1e-10)
        # velocity propagation Eq. 4.14-4.26 agrees with the Jacobian
        w = RNG.normal(size=3)
        np.testing.assert_allclose(tip_velocity(t, w, frame="tip"), jacobian_tip_frame(t) @ w,
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(tip_velocity(t, w), J_ad @ w, rtol=0, atol=1e-10)
        # 2x2 position Jacobian of the driven joints
        np.testing.assert_allclose(position_jacobian(t[:2]), np.array(ad2(t[:2])),
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(position_jacobian(t[:2], links), np.array(ad2l(t[:2])),
                                   rtol=0, atol=1e-10)
        assert np.linalg.det(J_ad) == pytest.approx(2.875 * 2.58 * math.sin(t[1]), abs=1e-10)
        # the DH product Eq. 4.12 carries the same pose
        T04 = forward_kinematics(t)
        np.testing.assert_allclose(T04[:2, 3], tip_pose(t)[:2], atol=1e-12)
        assert math.atan2(T04[1, 0], T04[0, 0]) == pytest.approx(
            math.remainder(phi, 2 * math.pi), abs=1e-12)


def test_inverse_jacobian_and_joint_rates_away_from_singularities():
    for t in _regular_angles(3, 20):
        J = jacobian_base_frame(t)
        np.testing.assert_allclose(np.linalg.solve(J, J), np.eye(3), atol=1e-10)
        w = RNG.normal(size=3)
        np.testing.assert_allclose(joint_rates(t, J @ w), w, atol=1e-9)
        np.testing.assert_allclose(joint_rates(t, jacobian_tip_frame(t) @ w, frame="tip"), w,
                                   atol=1e-9)
        J2 = position_jacobian(t[:2])
        np.testing.assert_allclose(np.linalg.inv(J2) @ J2, np.eye(2), atol=1e-10)
        np.testing.assert_allclose(joint_rates(t[:2], J2 @ w[:2]), w[:2], atol=1e-9)
    # symbolic use needs the explicit opt-out of the (numeric) singularity check
    th, v = ca.SX.sym("th", 2), ca.SX.sym("v", 2)
    with pytest.raises(ValueError, match="check=False"):
        joint_rates(th, v)
    f = ca.Function("f", [th, v], [joint_rates(th, v, check=False)])
    t = np.array([0.4, -0.7])
    np.testing.assert_allclose(np.array(f(t, [0.1, -0.2])).ravel(),
                               joint_rates(t, [0.1, -0.2]), atol=1e-12)


@pytest.mark.parametrize("theta2, kind", [(0.0, "full stretch"), (1e-4, "full stretch"),
                                          (math.pi, "fully folded"),
                                          (-math.pi + 1e-4, "fully folded")])
def test_singularity_check_fires_at_full_stretch_and_fully_folded(theta2, kind):
    for theta in ((0.3, theta2), (0.3, theta2, 0.0)):
        with pytest.raises(SingularConfigurationError) as err:
            check_singularity(theta)
        assert err.value.kind == kind
        assert err.value.theta_deg[1] == pytest.approx(math.degrees(theta2))
        assert abs(err.value.normalized_det) < 1e-2
        assert err.value.condition > 100
        assert "deg" in str(err.value) and "condition number" in str(err.value)
        with pytest.raises(SingularConfigurationError):
            joint_rates(theta, (0.1, 0.0, 0.0)[: len(theta)])
        assert isinstance(err.value, ValueError)
    # regular configuration: the report, no exception
    rep = check_singularity((0.3, -0.5))
    assert rep.normalized_det == pytest.approx(math.sin(-0.5))
    assert rep.det == pytest.approx(2.875 * 2.98 * math.sin(-0.5))
    with pytest.raises(ValueError, match="tol"):
        check_singularity((0.3, -0.5), tol=2.0)


def test_inverse_kinematics_round_trip():
    links = CraneLinks(2.875, 2.58, 0.4, -0.2)
    for lk in (DEFAULT_LINKS, links):
        _, delta = (0.0, 0.0) if lk is DEFAULT_LINKS else (0, math.atan2(
            0.4 * math.sin(-0.2), 2.58 + 0.4 * math.cos(-0.2)))
        for _ in range(30):
            t1 = RNG.uniform(-math.pi, math.pi)
            q = RNG.uniform(0.05, math.pi - 0.05)
            for elbow, sgn in (("up", -1.0), ("down", 1.0)):
                t2 = sgn * q - delta
                x, y = tip_position((t1, t2), lk)
                s1, s2 = inverse_kinematics(x, y, lk, elbow=elbow)
                assert math.remainder(s1 - t1, 2 * math.pi) == pytest.approx(0, abs=1e-9)
                assert math.remainder(s2 - t2, 2 * math.pi) == pytest.approx(0, abs=1e-9)
    # symbolic evaluation gives the same
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("ik", [x, y], list(inverse_kinematics(x, y)))
    p = tip_position((0.5, -0.8))
    np.testing.assert_allclose([float(v) for v in f(*p)], [0.5, -0.8], atol=1e-12)
    with pytest.raises(ValueError, match="out of reach"):
        inverse_kinematics(6.0, 0.0)
    with pytest.raises(ValueError, match="elbow"):
        inverse_kinematics(3.0, 0.0, elbow="sideways")


# ---------------------------------------------------------------- geometry --
@pytest.mark.parametrize("mount", [LIFT_MOUNT, TILT_MOUNT], ids=["lift", "tilt"])
def test_length_angle_round_trip_over_the_whole_stroke(mount):
    xs = np.linspace(0.0, mount.stroke, 201)
    th = np.array([joint_angle_from_stroke(x, mount) for x in xs])
    np.testing.assert_allclose([stroke_position(t, mount) for t in th], xs, atol=1e-12)
    back = [joint_angle_from_length(cylinder_length(t, mount), mount) for t in th]
    np.testing.assert_allclose(back, th, atol=1e-10)
    assert np.all(np.diff(th) * mount.lever_sign > 0)  # monotonic
    # the symbolic inverse agrees with the numeric one
    L = ca.SX.sym("L")
    f = ca.Function("f", [L], [joint_angle_from_length(L, mount)])
    assert float(f(mount.L_min + 0.3 * mount.stroke)) == pytest.approx(
        joint_angle_from_stroke(0.3 * mount.stroke, mount), abs=1e-12)
    with pytest.raises(ValueError, match="not reachable"):
        joint_angle_from_length(10.0, mount)


@pytest.mark.parametrize("mount", [LIFT_MOUNT, TILT_MOUNT], ids=["lift", "tilt"])
def test_lever_arm_is_the_derivative_and_keeps_its_sign(mount):
    t0, t1 = joint_range(mount)
    h = 1e-6
    for t in np.linspace(t0, t1, 41):
        fd = (cylinder_length(t + h, mount) - cylinder_length(t - h, mount)) / (2 * h)
        assert lever_arm(t, mount) == pytest.approx(fd, rel=1e-7, abs=1e-9)
    lev = np.array([lever_arm(t, mount) for t in np.linspace(t0, t1, 1001)])
    assert np.all(np.sign(lev) == mount.lever_sign)
    assert np.min(np.abs(lev)) > 0.1  # margin: at least 0.1 m of lever everywhere
    rep = mount_report(mount)
    assert min(rep["margin_short_deg"], rep["margin_long_deg"]) > 30.0


def test_default_joint_ranges_and_sign_conventions():
    lift = [math.degrees(t) for t in joint_range(LIFT_MOUNT)]
    tilt = [math.degrees(t) for t in joint_range(TILT_MOUNT)]
    assert lift == pytest.approx([-25.34, 88.55], abs=0.01)  # x = 0: lift boom lowest
    assert tilt == pytest.approx([-5.03, -55.00], abs=0.01)  # x = stroke: tilt boom lowest
    # a direct-acting tilt cylinder on the real linkage pin cannot make 0.78 m
    short = CylinderMount((1.258 - 2.875, 0.195), (-0.095, 0.243), 1.05, 0.78, -1, "short")
    with pytest.raises(ValueError, match="dead"):
        joint_range(short)


# ---------------------------------------------------------------- dynamics --
def test_unactuated_crane_conserves_energy():
    load = CraneLoad(options={"tip_force": False})
    p = default_values()
    p["payload_mass"] = 100.0
    x = {s.name: ca.SX.sym(s.name) for s in load.states()}
    eq = load.dynamics(p, x, {}, {"lift": 0.0, "tilt": 0.0})
    xs = ca.vertcat(*x.values())
    ode = ca.vertcat(*[eq.derivatives[s.name] for s in load.states()])
    energy = ca.Function("E", [xs], [eq.kinetic, eq.potential])
    ts = np.linspace(0.0, 5.0, 251)
    F = ca.integrator("F", "cvodes", {"x": xs, "ode": ode}, 0.0, ts,
                      {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000})
    x0 = np.array([0.3, -0.6, 0.0, 0.0])  # at rest, far from equilibrium
    X = np.array(F(x0=x0)["xf"])
    T, V = (np.array([float(energy(X[:, k])[i]) for k in range(X.shape[1])]) for i in (0, 1))
    E0 = float(sum(energy(x0)))
    scale = V.max() - V.min()  # energy exchanged in the swing
    assert scale > 1e3 and T.max() > 1e3  # it really swings
    assert np.max(np.abs(T + V - E0)) < 1e-3 * scale


def test_lagrangian_terms_are_consistent():
    for q in _regular_angles(2, 5):
        qd = RNG.normal(size=2)
        eom = equations_of_motion(q, qd)
        M = mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        np.testing.assert_allclose(coriolis_matrix(q, qd) @ qd, coriolis_vector(q, qd),
                                   atol=1e-9)
        assert eom.T == pytest.approx(0.5 * qd @ M @ qd, rel=1e-12)
        # dM/dt - 2 C is skew-symmetric (passivity of Lagrangian mechanics)
        h = 1e-6
        dM = (mass_matrix(q + h * qd) - mass_matrix(q - h * qd)) / (2 * h)
        S = dM - 2 * coriolis_matrix(q, qd)
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-5)
        # forward dynamics solves the equations of motion
        tau = RNG.normal(size=2) * 1e3
        qdd = forward_dynamics(q, qd, tau)
        np.testing.assert_allclose(M @ qdd + eom.Cqd + eom.G, tau, atol=1e-8)


def _hand_holding_forces(q, payload):
    """Moment balance about each joint in plain numpy, divided by the lever arm."""
    g = GRAVITY
    t1, t2 = q
    b = DEFAULT_BODIES
    l1, l2, l3 = 2.875, 2.58, 0.4

    def rot(a):
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    j2 = l1 * np.array([math.cos(t1), math.sin(t1)])
    j3 = j2 + l2 * np.array([math.cos(t1 + t2), math.sin(t1 + t2)])
    tip = j3 + l3 * np.array([math.cos(t1 + t2), math.sin(t1 + t2)])
    com1 = rot(t1) @ np.array(b.c1)
    com2 = j2 + rot(t1 + t2) @ np.array(b.c2)
    com3 = j3 + rot(t1 + t2) @ np.array(b.c3)
    outer = [(b.m2, com2), (b.m3, com3), (payload, tip)]
    # torque the cylinder must supply = moment of the weights about the joint
    m_joint1 = g * (b.m1 * com1[0] + sum(m * c[0] for m, c in outer))
    m_joint2 = g * sum(m * (c[0] - j2[0]) for m, c in outer)
    # lever arm: moment about the joint of a unit force pushing the rod pin
    # away from the base pin (pins in base-frame coordinates)
    pillar_pin = np.array([0.170 + 0.090, 0.386 - 1.426])
    lift_rod = rot(t1) @ np.array([0.304, -0.100])
    tilt_base = rot(t1) @ np.array([1.258, 0.195])
    tilt_rod = j2 + rot(t1 + t2) @ np.array([-0.720, 0.580])

    def lever(base, rod, joint):
        u = (rod - base) / np.linalg.norm(rod - base)
        r = rod - joint
        return r[0] * u[1] - r[1] * u[0]

    return (m_joint1 / lever(pillar_pin, lift_rod, np.zeros(2)),
            m_joint2 / lever(tilt_base, tilt_rod, j2))


@pytest.mark.parametrize("q, payload", [((0.2, -0.5), 0.0), ((1.2, -0.3), 250.0)])
def test_static_equilibrium_matches_hand_moment_balance(q, payload):
    bodies = CraneBodies(payload=payload)
    F = static_cylinder_forces(q, DEFAULT_LINKS, bodies)
    np.testing.assert_allclose(F, _hand_holding_forces(q, payload), rtol=1e-10)
    assert F[0] > 0 and F[1] < 0  # gravity pushes the lift in, pulls the tilt out
    # and these forces really hold the crane: zero acceleration at rest
    load = CraneLoad(options={"tip_force": False})
    p = default_values()
    p["payload_mass"] = payload
    x = {"crane.theta1": q[0], "crane.theta2": q[1], "crane.omega1": 0.0, "crane.omega2": 0.0}
    eq = load.dynamics(p, x, {}, {"lift": F[0], "tilt": F[1]})
    assert abs(float(eq.derivatives["crane.omega1"])) < 1e-9
    assert abs(float(eq.derivatives["crane.omega2"])) < 1e-9


def test_gravity_signs_over_the_whole_stroke_box():
    rep = gravity_load_report(default_values())
    assert rep["lift_pushed_in"] == 1.0 and rep["tilt_pulled_out"] == 1.0
    assert rep["lift_min"] > 4e3 and rep["tilt_max"] < -400.0
    assert rep["lift_at_x0"] > 0 and rep["tilt_at_x0"] < 0


# -------------------------------------------------------------- CraneLoad --
def test_crane_load_interface():
    load = CraneLoad()
    assert load.kind == "crane" and load.slots == ["lift", "tilt"]
    names = [s.name for s in load.states()]
    assert names == ["crane.theta1", "crane.theta2", "crane.omega1", "crane.omega2"]
    assert [i.name for i in load.inputs()] == ["crane.F_tip_x", "crane.F_tip_y"]
    assert load.slot_params == ()
    keys = {split_key(s.key)[0] for s in load.parameter_specs()}
    assert {"lift_L_min", "tilt_L_min", "lift_x0", "tilt_x0", "l1"} <= keys
    assert load.min_length_key("tilt") == "tilt_L_min"
    p = {k: ca.SX.sym(k) for k in keys}
    x = {n: ca.SX.sym(n) for n in names}
    u = {i.name: ca.SX.sym(i.name) for i in load.inputs()}
    forces = {"lift": ca.SX.sym("F_lift"), "tilt": ca.SX.sym("F_tilt")}
    allowed = {*(ca.symvar(ca.vertcat(*p.values(), *x.values(), *u.values(),
                                      *forces.values())))}
    allowed = {str(s) for s in allowed}
    kin = load.kinematics(p, x)
    assert set(kin) == {"lift", "tilt"}
    for pos, vel in kin.values():
        assert {str(s) for s in ca.symvar(ca.vertcat(pos, vel))} <= allowed
    # velocity = d(position)/dt along the state trajectory
    th = ca.vertcat(x["crane.theta1"], x["crane.theta2"])
    om = ca.vertcat(x["crane.omega1"], x["crane.omega2"])
    for pos, vel in kin.values():
        dpos = ca.mtimes(ca.jacobian(pos, th), om)
        assert float(ca.Function("d", list(p.values()) + [th, om], [dpos - vel])(
            *default_values().values(), [0.3, -0.4], [0.2, -0.1])) == pytest.approx(0, abs=1e-12)
    eq = load.dynamics(p, x, u, forces)
    assert set(eq.derivatives) == set(names)
    exprs = ca.vertcat(*eq.derivatives.values(), *eq.outputs.values(), eq.kinetic,
                       eq.potential, eq.external_power)
    assert {str(s) for s in ca.symvar(exprs)} <= allowed
    assert {"tip_x", "tip_y", "theta1", "theta2", "tau1", "tau2"} <= set(eq.outputs)
    # the tip-force power equals F . v_tip
    vals = default_values()
    pv = [vals[k] for k in p]
    f = ca.Function("f", [ca.vertcat(*p.values()), ca.vertcat(*x.values()),
                          ca.vertcat(*u.values())], [eq.external_power])
    q, w, ft = np.array([0.3, -0.4]), np.array([0.2, -0.1]), np.array([100.0, -50.0])
    v_tip = position_jacobian(q) @ w
    assert float(f(pv, np.r_[q, w], ft)) == pytest.approx(ft @ v_tip, rel=1e-12)


@pytest.mark.parametrize("x0", [(0.0, 0.78), (0.2, 0.3), (0.53, 0.0)])
def test_initial_state_reproduces_the_requested_cylinder_positions(x0):
    load = CraneLoad()
    values = default_values()
    values["lift_x0"], values["tilt_x0"] = x0
    assert load.check_values(values) is None
    init = load.initial_state(values)
    assert init["crane.omega1"] == 0.0 and init["crane.omega2"] == 0.0
    kin = load.kinematics(values, init)
    assert float(kin["lift"][0]) == pytest.approx(x0[0], abs=1e-12)
    assert float(kin["tilt"][0]) == pytest.approx(x0[1], abs=1e-12)


def test_check_values_and_validation():
    load = CraneLoad()
    values = default_values()
    bad = dict(values, lift_x0=0.6)
    assert "lift_x0_mm = 600" in load.check_values(bad)
    bad = dict(values, tilt_rod_x=-0.095, tilt_rod_y=0.243)  # the real linkage pin
    assert "dead" in load.check_values(bad)
    # the other assembly branch: same cylinder positions, mirrored tilt angles
    mirror = dict(values, tilt_lever_sign=1.0)
    t2 = load.initial_state(values)["crane.theta2"]
    t2m = load.initial_state(mirror)["crane.theta2"]
    assert t2m != pytest.approx(t2, abs=0.1)
    assert cylinder_length(t2m, TILT_MOUNT) == pytest.approx(cylinder_length(t2, TILT_MOUNT))
    with pytest.raises(ValueError, match="exactly the slots"):
        CraneLoad(["lift"])
    with pytest.raises(ValueError, match="unknown option"):
        CraneLoad(options={"tipforce": True})
    assert CraneLoad(["tilt", "lift"]).slots == ["lift", "tilt"]
    lift, tilt = mounts_from_params(values)
    assert lift.base == pytest.approx(LIFT_MOUNT.base) and tilt.rod == pytest.approx(
        TILT_MOUNT.rod)


def test_toml_fragment_declares_every_parameter():
    data = tomllib.loads((ROOT / "models" / "crane_params.toml").read_text())
    table = data["load"]
    assert table["type"] == "crane"
    params = {k: v for k, v in table.items() if not isinstance(v, str | bool)}
    assert set(params) == {s.key for s in CraneLoad.global_params}
    assert params == pytest.approx(CRANE_FILE_DEFAULTS)
    assert not any(isinstance(v, dict) for v in table.values())  # no slot tables


def test_crane_model_file_builds_and_holds_still():
    """The fragment merged into the mass-load model file gives a working circuit."""
    mf_mod = pytest.importorskip("iehec_ocp.io.model_file")
    tomli_w = pytest.importorskip("tomli_w")
    base = ROOT / "models" / "iehec_mass.toml"
    if not base.exists():
        pytest.skip("no base model file")
    data = tomllib.loads(base.read_text())
    data["load"] = tomllib.loads((ROOT / "models" / "crane_params.toml").read_text())["load"]
    data["model"]["name"] = "iehec_crane_test"
    mf_mod.register_load(CraneLoad)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "crane.toml"
        path.write_text(tomli_w.dumps(data))
        model = mf_mod.load_model(path).circuit.build()
    ix = model.state_index
    assert model.x0[ix["crane.theta1"]] == pytest.approx(joint_range(LIFT_MOUNT)[0])
    assert model.x0[ix["crane.theta2"]] == pytest.approx(joint_range(TILT_MOUNT)[1])
    xdot = np.array(model.f(model.x0, model.u0, model.p0)).ravel()
    assert np.all(np.isfinite(xdot))
