"""The conventional valve-controlled circuit (thesis section 6.2, Fig. 6.2):
4/3 proportional valve, constant-pressure pump, the model file, a short run."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.components import (
    COMPONENT_TYPES,
    ConstantPressurePump,
    ProportionalValve43,
    flow_coefficient,
)
from iehec_ocp.components.proportional import EDGES
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.component import Context
from iehec_ocp.model.units import split_key
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import simulate

BAR = 1e5
LPM = 1e-3 / 60
FLUID = {"rho": 870.0, "beta_e": 1.2e9, "p_atm": 1.01325e5, "p_cav": 0.3e5, "dp_lin": 0.5e5}
MODEL = Path(__file__).resolve().parents[1] / "models" / "conventional_mass.toml"
VALVE = {"q_nom": 40 * LPM, "dp_nom": 35 * BAR, "u_max": 10.0, "f45_hz": 12.0, "overlap": 0.5,
         "leak": 0.0}
PUMP = {"p_set": 100 * BAR, "dp_band": 2 * BAR, "q_max": 80 * LPM, "eta": 1.0, "eta_drive": 0.9}
PORTS = {"P": "s", "T": "tank", "A": "a", "B": "b"}


def evaluate(comp, params, pressure, x=None, u=None):
    """Evaluate a component's equations numerically (through CasADi)."""
    p = {split_key(s.key)[0]: params.get(split_key(s.key)[0], s.default)
         for s in comp.parameter_specs()}
    syms = {n: ca.SX.sym(n) for n in pressure}
    ctx = Context(p=p, x=x or {}, u=u or {}, pressure=syms, fluid=FLUID)
    eq = comp.equations(ctx)

    def num(expr):
        f = ca.Function("f", list(syms.values()), [ca.SX(expr)])
        return float(f(*pressure.values()))

    return eq, num


def valve_flows(params, pressure, u_spool):
    comp = ProportionalValve43("pv", PORTS)
    eq, num = evaluate(comp, params, pressure, x={"U": u_spool}, u={"U_in": u_spool})
    return {e: num(eq.outputs[f"Q_{e}"]) for e in EDGES}, eq, num


def test_registered_kinds():
    assert COMPONENT_TYPES["prop_valve_4_3"] is ProportionalValve43
    assert COMPONENT_TYPES["constant_pressure_pump"] is ConstantPressurePump


@pytest.mark.parametrize("edge", list(EDGES))
def test_full_signal_edge_flow_is_nominal_at_half_drop(edge):
    inlet, outlet, sign = EDGES[edge]
    pressure = {"P": 0.0, "T": 0.0, "A": 0.0, "B": 0.0}
    pressure[inlet] = 60 * BAR
    pressure[outlet] = 60 * BAR - 17.5 * BAR  # dp_N / 2 across one edge, Eq. 2.13
    q, _, _ = valve_flows(VALVE, pressure, sign * 10.0)
    assert q[edge] == pytest.approx(40 * LPM, rel=1e-9)


def test_flow_coefficient_is_eq_2_13_with_two_edges():
    cv = float(flow_coefficient(40 * LPM, 35 * BAR, 10.0, edges_in_series=2))
    assert cv == pytest.approx(40 * LPM / (10.0 * math.sqrt(17.5 * BAR)), rel=1e-14)


def test_edges_closed_for_opposite_sign_and_centre():
    pressure = {"P": 100 * BAR, "T": 0.0, "A": 50 * BAR, "B": 50 * BAR}
    q_pos, _, _ = valve_flows(VALVE, pressure, 10.0)
    q_neg, _, _ = valve_flows(VALVE, pressure, -10.0)
    q_mid, _, _ = valve_flows(VALVE, pressure, 0.0)
    q_lap, _, _ = valve_flows(VALVE, pressure, 0.25)  # inside the 0.5 V overlap
    for e, (_, _, sign) in EDGES.items():
        closed = q_neg if sign > 0 else q_pos
        opened = q_pos if sign > 0 else q_neg
        assert opened[e] > 40 * LPM  # 50 bar across the edge, more than the 17.5 bar rating
        assert abs(closed[e]) < 1e-12 * 40 * LPM
        # centre: only the rounded corner of the smooth opening, 0.3 mL/min at 50 bar
        assert abs(q_mid[e]) < 1e-5 * 40 * LPM
        assert abs(q_lap[e]) < 1e-4 * 40 * LPM
    # P-A and B-T carry the same flow direction into / out of the cylinder
    assert q_pos["PA"] > 0 and q_pos["BT"] > 0 and q_neg["PB"] > 0 and q_neg["AT"] > 0


def test_leakage_small_laminar_and_zero_at_zero_drop():
    leaky = dict(VALVE, leak=0.05 * LPM)
    pressure = {"P": 100 * BAR, "T": 0.0, "A": 50 * BAR, "B": 50 * BAR}
    q, eq, num = valve_flows(leaky, pressure, 0.0)
    for e in EDGES:
        # laminar: leak_lpm at dp_N / 2 = 17.5 bar, here 50 bar
        assert q[e] == pytest.approx(0.05 * LPM * 50 / 17.5, rel=1e-3)
        assert q[e] < 1e-2 * 40 * LPM
    # continuity of the valve: what enters at P leaves at T (closed centre, equal leaks)
    assert num(eq.flows["P"] + eq.flows["T"] + eq.flows["A"] + eq.flows["B"]) == \
        pytest.approx(0.0, abs=1e-15)
    # zero drop on every edge: no flow at any signal
    for u in (-10.0, -3.0, 0.0, 3.0, 10.0):
        q, _, _ = valve_flows(leaky, {"P": 70 * BAR, "T": 70 * BAR, "A": 70 * BAR, "B": 70 * BAR}, u)
        assert all(v == 0.0 for v in q.values())


def test_valve_losses_port_flows_and_time_constant():
    pressure = {"P": 100 * BAR, "T": 0.0, "A": 60 * BAR, "B": 20 * BAR}
    comp = ProportionalValve43("pv", PORTS)
    eq, num = evaluate(comp, dict(VALVE, leak=0.05 * LPM), pressure, x={"U": 6.0},
                       u={"U_in": 10.0})
    q = {e: num(eq.outputs[f"Q_{e}"]) for e in EDGES}
    dp = {e: pressure[i] - pressure[o] for e, (i, o, _) in EDGES.items()}
    total = sum(q[e] * dp[e] for e in EDGES)  # Eq. 2.14 per edge
    assert num(eq.losses["throttling"]) == pytest.approx(total, rel=1e-12)
    for e in EDGES:
        assert num(eq.outputs[f"loss_{e}"]) == pytest.approx(q[e] * dp[e], rel=1e-12)
    # flows leave the node into the valve at P and at the chamber it drains
    assert num(eq.flows["P"]) == pytest.approx(q["PA"] + q["PB"], rel=1e-12)
    assert num(eq.flows["A"]) == pytest.approx(q["AT"] - q["PA"], rel=1e-12)
    # opening linear beyond the overlap: 6 V -> (6 - 0.5) / 9.5 of full
    assert num(eq.outputs["opening_PA"]) == pytest.approx(10 * 5.5 / 9.5, rel=1e-9)
    tau = 1 / (2 * math.pi * 12.0)  # Eq. 6.1
    assert float(ca.evalf(eq.derivatives["U"])) == pytest.approx((10.0 - 6.0) / tau, rel=1e-12)


def test_constant_pressure_pump_characteristic_and_power():
    comp = ConstantPressurePump("pump", {"a": "tank", "b": "s"})

    def at(p_b):
        eq, num = evaluate(comp, PUMP, {"a": 0.0, "b": p_b})
        return {k: num(v) for k, v in eq.outputs.items()}, num(eq.losses["conversion"]), \
            num(eq.electric["supply"])

    full, _, _ = at(95 * BAR)
    assert full["Q"] == pytest.approx(80 * LPM, rel=1e-6)
    half, loss, p_el = at(99 * BAR)  # middle of the 2 bar band
    assert half["Q"] == pytest.approx(40 * LPM, rel=1e-6)
    assert half["P_shaft"] == pytest.approx(99 * BAR * half["Q"], rel=1e-12)
    assert p_el == pytest.approx(half["P_shaft"] / 0.9, rel=1e-12)
    assert loss == pytest.approx(p_el - half["P_hyd"], rel=1e-12)
    dead, _, _ = at(100.2 * BAR)  # dead-headed just above the cut-off
    assert dead["Q"] < 1e-3 * 80 * LPM
    # monotone decreasing through the band
    qs = [at(p * BAR)[0]["Q"] for p in np.linspace(96, 101, 21)]
    assert np.all(np.diff(qs) <= 0) and np.all(np.diff(qs)[8:16] < 0)


def test_model_file_loads_and_builds():
    m = load_model(MODEL)
    s = m.system
    for name in ("supply.p", "lift_A.p", "lift_B.p", "pv_lift.U", "pv_tilt.U", "lift.x", "tilt.x"):
        assert name in s.state_index
    for name in ("pv_lift.U_in", "pv_tilt.U_in"):
        assert name in s.input_index
    assert "electric.supply" in s.quadrature_names
    assert s.x0[s.state("supply.p")] == pytest.approx(100 * BAR)
    xdot = np.asarray(s.f(s.x0, s.u0, s.p0)).ravel()
    assert np.all(np.isfinite(xdot))


@pytest.fixture(scope="module")
def lift_run():
    s = load_model(MODEL).system
    sch = Schedule(np.array([0.0, 0.2, 1.7]), {"pv_lift.U_in": np.array([0.0, 10.0, 0.0])})
    return simulate(s, sch, 3.0, rtol=1e-6, atol=1e-6, dt_out=1e-3)


def test_lift_extends_supply_holds_and_energy_closes(lift_run):
    r = lift_run
    x = r["lift.x"]
    assert x[0] == pytest.approx(0.0, abs=1e-6)
    assert x[-1] > 0.2  # about 0.25 m in 1.5 s at full signal
    moving = (r.t > 0.4) & (r.t < 1.7)
    assert np.all(r["lift.v"][moving] > 0.1)
    # the tilt valve stays closed: the tilt does not move
    assert abs(r["tilt.x"][-1] - r["tilt.x"][0]) < 1e-3
    # after closing the lift holds (only leakage creep)
    assert abs(x[-1] - x[r.t >= 2.0][0]) < 1e-3
    p_s = r["supply.p"]
    assert np.all(p_s > 97 * BAR) and np.all(p_s < 100.5 * BAR)
    assert np.all(np.abs(p_s[r.t > 2.0] - 100 * BAR) < 0.5 * BAR)  # dead-headed: at the cut-off
    ea = energy_account(r)
    assert ea.relative_residual < 1e-4
    assert ea.losses["relief"] < 1.0  # the relief valve stays shut
    # the supply's electric energy is its hydraulic power over eta * eta_drive = 0.90 (spec section 3),
    # integrated here from the sampled pressure and flow
    p_hyd = r["supply.p"] * r["pump.Q"]
    assert ea.electric["supply"] == pytest.approx(np.trapezoid(np.clip(p_hyd, 0, None), r.t) / 0.90, rel=2e-3)
    assert ea.losses["throttling"] > ea.stored["potential"] > 0


def test_throttling_integral_equals_sum_of_edge_q_dp(lift_run):
    r = lift_run
    e_q = float(r.integral("loss.throttling")[-1])
    parts = {}
    for valve in ("pv_lift", "pv_tilt"):
        for e in EDGES:
            parts[f"{valve}.{e}"] = np.trapezoid(r[f"{valve}.Q_{e}"] * r[f"{valve}.dp_{e}"], r.t)
            assert np.trapezoid(r[f"{valve}.loss_{e}"], r.t) == pytest.approx(parts[f"{valve}.{e}"],
                                                                             rel=1e-9, abs=1e-9)
    assert sum(parts.values()) == pytest.approx(e_q, rel=0.01)
    # metering at extension: P-A and B-T carry the loss (the rest is leakage)
    assert parts["pv_lift.PA"] + parts["pv_lift.BT"] > 0.97 * e_q


def test_negative_signal_retracts_tilt_through_pb_and_at():
    s = load_model(MODEL).system
    sch = Schedule(np.array([0.0, 0.2, 1.2]), {"pv_tilt.U_in": np.array([0.0, -10.0, 0.0])})
    r = simulate(s, sch, 1.5, rtol=1e-6, atol=1e-6, dt_out=1e-3)
    moving = (r.t > 0.4) & (r.t < 1.1)
    assert np.all(r["tilt.v"][moving] < -0.1)  # retracts (lifts the tilt load)
    assert r["tilt.x"][-1] < r["tilt.x"][0] - 0.1
    assert np.all(r["pv_tilt.Q_PB"][moving] > 20 * LPM) and np.all(r["pv_tilt.Q_AT"][moving] > 20 * LPM)
    # only laminar leakage on the closed edges (0.05 L/min per 17.5 bar)
    leak_max = 0.05 * LPM * 100 / 17.5
    assert np.all(np.abs(r["pv_tilt.Q_PA"][moving]) <= leak_max)
    assert np.all(np.abs(r["pv_tilt.Q_BT"][moving]) <= leak_max)
    assert np.all(r["supply.p"][moving] > 97 * BAR)
    assert energy_account(r).relative_residual < 1e-4
