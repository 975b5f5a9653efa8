"""Physics of each component in isolation: nominal points, directions, analytic cases."""

import math

import casadi as ca
import pytest

from iehec_ocp.components import (
    IEHEC,
    CheckValve,
    Cylinder,
    GasAccumulator,
    OnOffValve,
    PilotCheckValve,
    ReliefValve,
    accumulator_oil_volume,
    flow_coefficient,
    orifice_flow,
)
from iehec_ocp.model.component import Context
from iehec_ocp.model.fluid import effective_bulk_modulus
from iehec_ocp.model.units import split_key

BAR = 1e5
LPM = 1e-3 / 60
FLUID = {"rho": 870.0, "beta_e": 1.2e9, "p_atm": 1.01325e5, "p_cav": 0.3e5, "dp_lin": 0.5e5}


def evaluate(comp, params, pressure, x=None, u=None, position=None, velocity=None):
    """Evaluate a component's equations numerically (through CasADi)."""
    p = {split_key(s.key)[0]: params.get(split_key(s.key)[0], s.default)
         for s in comp.parameter_specs()}
    syms = {n: ca.SX.sym(n) for n in pressure}
    ctx = Context(p=p, x=x or {}, u=u or {}, pressure=syms, fluid=FLUID,
                  position=position or {}, velocity=velocity or {})
    eq = comp.equations(ctx)

    def num(expr):
        f = ca.Function("f", list(syms.values()), [ca.SX(expr)])
        return float(f(*pressure.values()))

    return eq, num


VALVE = {"q_nom": 30 * LPM, "dp_nom": 35 * BAR, "tau": 0.01, "u_max": 10.0}


def test_onoff_valve_nominal_flow_and_direction():
    comp = OnOffValve("v", {"a": "n1", "b": "n2"})
    for p_a, p_b, expected in [(35 * BAR, 0.0, 30 * LPM), (0.0, 35 * BAR, -30 * LPM),
                               (100 * BAR, 100 * BAR, 0.0)]:
        eq, num = evaluate(comp, VALVE, {"a": p_a, "b": p_b}, x={"U": 10.0}, u={"U_in": 10.0})
        assert num(eq.flows["a"]) == pytest.approx(expected, abs=1e-12)
        assert num(eq.flows["b"]) == pytest.approx(-expected, abs=1e-12)
    # Eq. 3.4: flow linear in the signal, Eq. 2.14 loss = Q dp
    eq, num = evaluate(comp, VALVE, {"a": 35 * BAR, "b": 0.0}, x={"U": 5.0}, u={"U_in": 0.0})
    assert num(eq.flows["a"]) == pytest.approx(15 * LPM)
    assert num(eq.losses["throttling"]) == pytest.approx(15 * LPM * 35 * BAR)
    # Eq. 3.3 first-order signal
    assert float(eq.derivatives["U"]) == pytest.approx((0.0 - 5.0) / 0.01)


def test_flow_coefficient_eq_2_13_half_drop_per_edge():
    cv = float(flow_coefficient(40 * LPM, 35 * BAR, 10.0, edges_in_series=2))
    q = float(orifice_flow(cv * 10.0, 17.5 * BAR, 0.5 * BAR))
    assert q == pytest.approx(40 * LPM, rel=1e-12)


def test_check_valve_cracks_and_blocks():
    comp = CheckValve("c", {"a": "n1", "b": "n2"})
    par = {"crack": 0.5 * BAR, "q_nom": 60 * LPM, "dp_nom": 5 * BAR}
    flows = {}
    for dp in (-50 * BAR, -1 * BAR, 0.0, 0.2 * BAR, 5 * BAR):
        eq, num = evaluate(comp, par, {"a": 100 * BAR + dp, "b": 100 * BAR})
        flows[dp] = num(eq.flows["a"])
    assert abs(flows[-50 * BAR]) < 1e-9 and abs(flows[-1 * BAR]) < 1e-9
    assert abs(flows[0.2 * BAR]) < 1e-3 * 60 * LPM
    assert flows[5 * BAR] == pytest.approx(60 * LPM, rel=1e-3)


def test_pilot_check_valve_reverse_flow_only_when_piloted():
    comp = PilotCheckValve("po", {"a": "charge", "b": "line", "pilot": "other"})
    par = {"crack": 0.5 * BAR, "q_nom": 60 * LPM, "dp_nom": 5 * BAR, "pilot_ratio": 3.0}
    # line at 100 bar above a 20 bar charge line: closed when the pilot is at charge pressure
    eq, num = evaluate(comp, par, {"a": 20 * BAR, "b": 100 * BAR, "pilot": 20 * BAR})
    assert abs(num(eq.flows["a"])) < 1e-9
    # pilot at 60 bar: 3 * 40 = 120 bar > 80 bar + crack -> opens, flow line -> charge (< 0)
    eq, num = evaluate(comp, par, {"a": 20 * BAR, "b": 100 * BAR, "pilot": 60 * BAR})
    assert num(eq.flows["a"]) < -60 * LPM
    # free flow charge -> line when the line is below the charge pressure
    eq, num = evaluate(comp, par, {"a": 20 * BAR, "b": 15 * BAR, "pilot": 20 * BAR})
    assert num(eq.flows["a"]) == pytest.approx(60 * LPM, rel=1e-3)


def test_relief_valve_static_characteristic():
    comp = ReliefValve("r", {"a": "hp", "b": "tank"})
    par = {"crack": 250 * BAR, "q_nom": 60 * LPM, "dp_over": 10 * BAR}
    eq, num = evaluate(comp, par, {"a": 240 * BAR, "b": 0.0})
    assert abs(num(eq.flows["a"])) < 1e-9
    eq, num = evaluate(comp, par, {"a": 260 * BAR, "b": 0.0})
    assert num(eq.flows["a"]) == pytest.approx(60 * LPM, rel=1e-6)
    assert num(eq.losses["relief"]) == pytest.approx(60 * LPM * 260 * BAR, rel=1e-6)


def test_accumulator_polytropic_volume():
    v0, p0, n = 1e-3, 15 * BAR, 1.4
    pa = FLUID["p_atm"]
    for p in (30 * BAR, 100 * BAR):
        v = float(accumulator_oil_volume(p, v0, p0, n, pa))
        assert v == pytest.approx(v0 * (1 - ((p0 + pa) / (p + pa)) ** (1 / n)), rel=1e-6)
    assert abs(float(accumulator_oil_volume(5 * BAR, v0, p0, n, pa))) < 1e-12
    comp = GasAccumulator("acc", {"a": "charge"})
    eq, num = evaluate(comp, {"gas_volume": v0, "precharge": p0, "polytropic_n": n},
                       {"a": 20 * BAR})
    # capacitance = dV/dp of the polytropic law
    p = 20 * BAR
    dvdp = v0 / n * (p0 + pa) ** (1 / n) * (p + pa) ** (-1 / n - 1)
    assert num(eq.capacitances["a"]) == pytest.approx(dvdp, rel=1e-4)


def test_effective_bulk_modulus_eq_2_5():
    b = effective_bulk_modulus(1.5e9, 1e-3, v_container=0.5e-3, beta_container=2e10,
                               v_hose=0.5e-3, beta_hose=2e9)
    assert 1 / b == pytest.approx(1 / 1.5e9 + 0.5 / 2e10 + 0.5 / 2e9)


def test_cylinder_force_chambers_and_end_stops():
    comp = Cylinder("c", {"A": "a", "B": "b", "body": "s"})
    par = {"bore": 0.1, "rod": 0.056, "stroke": 0.53, "damping": 3000.0,
           "coulomb_friction": 210.0, "static_friction": 300.0, "viscous_friction": 330.0,
           "stribeck_speed": 0.005, "friction_smoothing": 5e-4, "endstop_stiffness": 5e7,
           "endstop_damping": 5e4, "endstop_width": 1e-4}
    a_a = math.pi / 4 * 0.1**2
    a_b = a_a - math.pi / 4 * 0.056**2
    eq, num = evaluate(comp, par, {"A": 100 * BAR, "B": 20 * BAR}, position={"body": 0.2},
                       velocity={"body": 0.0})
    assert num(eq.forces["body"]) == pytest.approx(100 * BAR * a_a - 20 * BAR * a_b, rel=1e-9)
    assert num(eq.volumes["A"]) == pytest.approx(a_a * 0.2)
    assert num(eq.volumes["B"]) == pytest.approx(a_b * 0.33)
    # moving out at 0.1 m/s: friction + damping oppose; Stribeck: Coulomb level above v_s
    eq, num = evaluate(comp, par, {"A": 0.0, "B": 0.0}, position={"body": 0.2},
                       velocity={"body": 0.1})
    assert num(eq.forces["body"]) == pytest.approx(-(210 + 330 * 0.1 + 3000 * 0.1), rel=1e-6)
    # 1 mm beyond the stroke the end stop pushes back with about k * 1 mm
    eq, num = evaluate(comp, par, {"A": 0.0, "B": 0.0}, position={"body": 0.531},
                       velocity={"body": 0.0})
    assert num(eq.forces["body"]) == pytest.approx(-5e7 * 1e-3, rel=1e-3)


def test_iehec_flow_and_electric_rule():
    comp = IEHEC("pump", {"a": "l2", "b": "l1"})
    par = {"displacement": 28e-6, "n_max": 3000 * 2 * math.pi / 60, "tau": 0.032,
           "eta_vol": 0.95, "eta_pump": 0.9, "eta_regen": 0.86}
    omega = 100.0
    for p1, p2 in [(100 * BAR, 20 * BAR), (20 * BAR, 100 * BAR)]:
        eq, num = evaluate(comp, par, {"a": p2, "b": p1}, x={"omega": omega},
                           u={"omega_ref": 0.0})
        q = omega * 28e-6 / (2 * math.pi) * 0.95  # Eq. 3.2
        assert num(eq.outputs["Q"]) == pytest.approx(q)
        ph = (p1 - p2) * q
        assert num(eq.outputs["P_hyd"]) == pytest.approx(ph)
        expected = ph / 0.9 if ph > 0 else ph * 0.86
        assert num(eq.electric["iehec"]) == pytest.approx(expected)
