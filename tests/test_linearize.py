"""Trim, exact linearisation, reduction and the hydraulic natural frequency."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from iehec_ocp.analysis.linearize import (
    TrimError,
    holding_point,
    hydraulic_natural_frequency,
    linearize,
    minimal_realization,
    model_name,
    reduce,
    signal_label,
    trim,
)
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.simulation.simulator import Simulator

SPEED = 0.05
MID = 0.265  # half of the lift's 530 mm stroke
NO_FRICTION = {f"lift.{k}": 0.0 for k in ("damping", "coulomb_friction", "static_friction",
                                          "viscous_friction")}


@pytest.fixture(scope="module")
def op(plant):
    return trim(plant, cylinder="lift", speed=SPEED, position=MID)


def test_trim_lift_extending(plant, topology, op):
    assert op.residual < 1e-9
    assert op.state("lift.x") == MID and op.state("lift.v") == SPEED
    xdot = dict(zip(plant.state_names, op.xdot, strict=True))
    assert xdot["lift.x"] == pytest.approx(SPEED)
    assert xdot["tilt.x"] == 0.0
    # flow continuity: omega delivers A_A v into the piston chamber
    role = topology.cylinder("lift")
    omega = role.area_line1 * SPEED / (topology.radian_volume * topology.eta_vol)
    assert op.state("iehec.omega") == pytest.approx(omega, rel=1e-9)
    assert op.input("iehec.omega_ref") == pytest.approx(omega, rel=1e-6)
    for v in role.valves:
        assert op.state(f"{v}.U") == topology.u_max and op.input(f"{v}.U_in") == topology.u_max
    # the piston chamber holds the 500 kg load plus friction above the rod chamber
    force = op.state("lift_A.p") * role.area_piston - op.state("lift_B.p") * role.area_rod
    assert 500 * 9.81 < force < 500 * 9.81 + 1000
    assert 15e5 < op.state("charge.p") < 25e5
    assert "line1.p" in op.table() and "iehec.omega_ref" in op.table()


def test_trim_impossible_speed_names_residual(plant):
    with pytest.raises(TrimError, match=r"residual of iehec\.omega") as exc:
        trim(plant, cylinder="lift", speed=1.0, position=MID)
    assert "n_max" in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_trim_residual_not_vanishing_names_state(plant):
    with pytest.raises(TrimError, match=r"residual of \S+ \(d/dt\) = "):
        trim(plant, cylinder="lift", speed=SPEED, position=MID, tol=1e-300)


def test_trim_bad_arguments(plant):
    with pytest.raises(ValueError, match="no cylinder"):
        trim(plant, cylinder="boom", speed=SPEED, position=MID)
    with pytest.raises(ValueError, match="outside the stroke"):
        trim(plant, cylinder="lift", speed=SPEED, position=0.6)


def test_trim_tilt_retracting(plant):
    op_t = trim(plant, cylinder="tilt", speed=0.04, position=0.4, direction=-1)
    assert op_t.state("tilt.v") == -0.04 and op_t.residual < 1e-9
    assert op_t.input("iehec.omega_ref") > 0  # ports reversed: retracting tilt = positive pumping


def test_linearize_names_and_physics(plant, op):
    G = linearize(plant, op, ["iehec.omega_ref", "lift.F_ext"], ["lift.v", "lift_A.p"])
    assert G.input_labels == ["iehec:omega_ref", "lift:F_ext"]
    assert G.output_labels == ["lift:v", "lift_A:p"]
    assert [model_name(s) for s in G.state_labels] == list(plant.state_names)
    iv, ipa = G.state_labels.index(signal_label("lift.v")), G.state_labels.index("lift_A:p")
    a_a = math.pi / 4 * 0.1**2
    assert G.A[iv, ipa] == pytest.approx(a_a / 500.0, rel=1e-12)  # dv' / dp_A = A_A / m
    assert G.B[iv, 1] == pytest.approx(1 / 500.0, rel=1e-12)  # dv' / dF_ext = 1 / m
    assert np.all(G.D == 0)
    with pytest.raises(KeyError, match="did you mean"):
        linearize(plant, op, outputs=["lift.vv"])


def test_jacobians_match_finite_differences(plant, op):
    inputs = ["iehec.omega_ref", "lift.F_ext", "sv_1A_1.U_in"]
    outputs = ["lift.v", "lift_A.p", "iehec.omega_in", "sv_1A_1.Q"]
    G = linearize(plant, op, inputs, outputs)
    nom = plant.state_nominal
    iu = [plant.input(n) for n in inputs]
    iy = [plant.output(n) for n in outputs]
    unom = np.array([100.0, 1000.0, 10.0])

    def f(x, u):
        return np.asarray(plant.f(x, u, op.p)).ravel()

    def h(x, u):
        return np.asarray(plant.h(x, u, op.p)).ravel()[iy]

    eps = 1e-6
    A_fd = np.zeros((plant.nx, plant.nx))
    C_fd = np.zeros((len(iy), plant.nx))
    for j in range(plant.nx):
        dx = np.zeros(plant.nx)
        dx[j] = eps * nom[j]
        # a closed valve's signal sits at the corner of its opening clamp (exactly max(U, 0), issue 15):
        # differentiate on the side the valve opens to
        lo = op.x if plant.state_names[j].endswith(".U") and op.x[j] == 0.0 else op.x - dx
        A_fd[:, j] = (f(op.x + dx, op.u) - f(lo, op.u)) / (op.x + dx - lo)[j]
        C_fd[:, j] = (h(op.x + dx, op.u) - h(lo, op.u)) / (op.x + dx - lo)[j]
    B_fd = np.zeros((plant.nx, len(iu)))
    D_fd = np.zeros((len(iy), len(iu)))
    for k, i in enumerate(iu):
        du = np.zeros(plant.nu)
        du[i] = eps * unom[k]
        B_fd[:, k] = (f(op.x, op.u + du) - f(op.x, op.u - du)) / (2 * du[i])
        D_fd[:, k] = (h(op.x, op.u + du) - h(op.x, op.u - du)) / (2 * du[i])

    def close(M, M_fd, row_scale, col_scale):
        S, S_fd = M * col_scale[None, :] / row_scale[:, None], M_fd * col_scale[None, :] / row_scale[:, None]
        np.testing.assert_allclose(S, S_fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(S_fd)))

    ynom = np.array([0.1, 1e7, 300.0, 1e-3])
    close(G.A, A_fd, nom, nom)
    close(G.B, B_fd, nom, unom)
    close(G.C, C_fd, ynom, nom)
    close(G.D, D_fd, ynom, unom)
    assert abs(G.D[2, 0]) == pytest.approx(1.0, rel=1e-6)  # omega_in = omega_ref far below n_max
    assert G.D[3, 2] == 0.0  # the valve flow depends on the valve signal state, not the command
    assert G.B[plant.state("sv_1A_1.U"), 2] == pytest.approx(1 / 0.010)  # dU/dt = (U_in - U) / tau


def test_small_signal_step_matches_nonlinear_simulation(plant, op):
    G = linearize(plant, op)
    w0 = op.input("iehec.omega_ref")
    dw = 0.01 * w0
    held = {n: float(v) for n, v in zip(plant.input_names, op.u, strict=True)}
    sim = Simulator(plant, rtol=1e-8, atol=1e-8, dt_out=1e-3)
    duration = 0.5  # many time constants (tau = 32 ms, hydraulic mode 50 rad/s decay)
    base = sim.run(Schedule.constant(held), duration, x0=op.x, params=op.p)
    step = sim.run(Schedule.constant({**held, "iehec.omega_ref": w0 + dw}), duration, x0=op.x,
                   params=op.p)
    assert np.max(np.abs(base["lift.v"] - SPEED)) < 1e-9  # the trim point is steady
    dv = step["lift.v"] - base["lift.v"]
    _, y_lin = control.forced_response(G, step.t, np.full(step.t.size, dw))
    y_lin = np.ravel(y_lin)
    peak = np.max(np.abs(y_lin))
    assert peak == pytest.approx(SPEED * 0.01, rel=0.02)  # +1 % speed -> +1 % velocity
    assert np.max(np.abs(dv - y_lin)) < 0.02 * peak
    for t_i in (0.01, 0.02, 0.05, 0.1, 0.3):
        k = int(np.argmin(np.abs(step.t - t_i)))
        assert dv[k] == pytest.approx(y_lin[k], rel=0.02)
    integral_nl = np.sum(0.5 * (dv[1:] + dv[:-1]) * np.diff(step.t))
    integral_lin = np.sum(0.5 * (y_lin[1:] + y_lin[:-1]) * np.diff(step.t))
    assert integral_nl == pytest.approx(integral_lin, rel=0.02)


def test_hydraulic_natural_frequency_analytic(plant):
    hold = holding_point(plant, cylinder="lift", position=MID, params=NO_FRICTION)
    assert hold.residual < 1e-9
    hf = hydraulic_natural_frequency(plant, hold, "lift")
    a_a = math.pi / 4 * 0.1**2
    a_b = a_a - math.pi / 4 * 0.056**2
    v_a = 0.25e-3 + a_a * MID
    v_b = 0.25e-3 + a_b * (0.53 - MID)
    w_h = math.sqrt(1.2e9 * (a_a**2 / v_a + a_b**2 / v_b) / 500.0)
    assert hf.wn_analytic == pytest.approx(w_h, rel=1e-12)
    assert hf.wn_poles == pytest.approx(w_h, rel=0.01)
    assert abs(hf.relative_difference) < 1e-3  # only the cavitation floor differs
    assert abs(hf.zeta) < 1e-6  # undamped without friction
    # with the default friction the mode is over-damped at rest; sqrt(p1 p2) is still w_h
    hf_f = hydraulic_natural_frequency(plant, holding_point(plant, cylinder="lift", position=MID),
                                       "lift")
    assert hf_f.zeta > 1 and hf_f.wn_poles == pytest.approx(w_h, rel=0.01)


def test_hydraulic_frequency_at_trim_point(plant, op):
    hf = hydraulic_natural_frequency(plant, op, "lift")
    assert hf.wn_poles == pytest.approx(hf.wn_analytic, rel=0.01)
    # the open-valve linearisation has a lightly damped pair with the line volumes added
    G = linearize(plant, op)
    poles = G.poles()
    osc = poles[np.abs(poles.imag) > 1.0]
    assert osc.size == 2 and np.abs(osc[0]) < hf.wn_analytic


def test_minimal_and_reduced_models(plant, op):
    G = linearize(plant, op)
    Gm = minimal_realization(G, tol=1e-9)
    assert Gm.nstates < G.nstates
    assert Gm.input_labels == G.input_labels
    w = np.logspace(-1, 4, 60)
    resp = np.ravel(G(1j * w))
    np.testing.assert_allclose(np.ravel(Gm(1j * w)), resp, rtol=1e-6, atol=1e-9 * np.max(np.abs(resp)))
    assert linearize(plant, op, minimal=True).nstates == Gm.nstates
    Gx = linearize(plant, op, remove_states=["lift.x", "tilt.x"])
    assert Gx.nstates == G.nstates - 2 and "lift:x" not in Gx.state_labels
    red = reduce(Gm, 5)
    assert red.sys.nstates == 5 and red.error_bound > 0
    assert red.error_bound == pytest.approx(2 * np.sum(red.hankel[5 - red.n_unstable:]))
    err = np.max(np.abs(np.ravel(red.sys(1j * w)) - np.ravel(Gm(1j * w))))
    assert err <= red.error_bound * (1 + 1e-6)
    with pytest.raises(ValueError, match="order"):
        reduce(G, 1)  # fewer than the marginal modes kept exactly


def test_bode_figure_of_linearisation(plant, op):
    from iehec_ocp.analysis.frequency import bode_figure

    G = linearize(plant, op, remove_states=["lift.x", "tilt.x"], minimal=True)
    fig = bode_figure({"omega_ref -> lift.v": G}, omega=np.logspace(0, 4, 50))
    assert len(fig.axes) == 2
