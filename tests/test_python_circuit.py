"""A circuit written in Python (no model file) carries its topology and works with every consumer.

The netlist is a one-cylinder IEHEC drive (thesis Fig. 3.1 with one actuator): the pump/motor between
two lines, one on/off valve per cylinder port (the cylinder's ports reversed, as the tilt's), the
shuttle to a relief valve, and the charge circuit (boost pump, 20 bar relief, pilot-operated checks).
Nothing is read from a file, nothing from ``metadata``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iehec_ocp.analysis.linearize import linearize
from iehec_ocp.analysis.loop_states import held_states
from iehec_ocp.analysis.trim import trim
from iehec_ocp.components import (
    IEHEC,
    BoostPump,
    CheckValve,
    Cylinder,
    OnOffValve,
    PilotCheckValve,
    ReliefValve,
)
from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.modes import mode_schedule
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.loads.mass import MassLoad
from iehec_ocp.model.netlist import Circuit
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import Simulator

BAR, LPM = 1e5, 1e-3 / 60
VALVE = {"q_nom": 30 * LPM, "dp_nom": 35 * BAR, "tau": 0.01, "u_max": 10.0}
CHECK = {"crack": 0.5 * BAR, "q_nom": 60 * LPM, "dp_nom": 5 * BAR}


def _circuit() -> Circuit:
    comps = [
        IEHEC("pump", {"a": "low", "b": "high"}),
        OnOffValve("v_in", {"a": "high", "b": "rod"}),  # line 1 feeds the ROD chamber: sign -1
        OnOffValve("v_out", {"a": "piston", "b": "low"}),
        Cylinder("arm", {"A": "piston", "B": "rod", "body": "arm"}),
        CheckValve("c_high", {"a": "high", "b": "shuttle"}),
        CheckValve("c_low", {"a": "low", "b": "shuttle"}),
        ReliefValve("hp", {"a": "shuttle", "b": "tank"}),
        BoostPump("boost", {"a": "tank", "b": "charge"}),
        ReliefValve("lp", {"a": "charge", "b": "tank"}),
        PilotCheckValve("po_high", {"a": "charge", "b": "high", "pilot": "low"}),
        PilotCheckValve("po_low", {"a": "charge", "b": "low", "pilot": "high"}),
    ]
    values = {
        "pump": {"displacement": 20e-6, "n_max": 3000 * 2 * math.pi / 60, "tau": 0.032, "eta_vol": 0.95,
                 "eta_pump": 0.9, "eta_regen": 0.86},
        "v_in": dict(VALVE), "v_out": dict(VALVE),
        "arm": {"bore": 0.08, "rod": 0.045, "stroke": 0.5, "damping": 3000.0, "coulomb_friction": 210.0,
                "static_friction": 300.0, "viscous_friction": 330.0, "stribeck_speed": 0.005,
                "friction_smoothing": 5e-4, "endstop_stiffness": 5e7, "endstop_damping": 5e4, "endstop_width": 1e-4},
        "c_high": dict(CHECK), "c_low": dict(CHECK),
        "hp": {"crack": 250 * BAR, "q_nom": 60 * LPM, "dp_over": 10 * BAR},
        "boost": {"q": 10 * LPM, "eta": 0.85},
        "lp": {"crack": 20 * BAR, "q_nom": 60 * LPM, "dp_over": 10 * BAR},
        "po_high": {**CHECK, "pilot_ratio": 3.0}, "po_low": {**CHECK, "pilot_ratio": 3.0},
    }
    nodes = {"high": 0.4e-3, "low": 0.4e-3, "piston": 0.25e-3, "rod": 0.25e-3, "shuttle": 0.05e-3, "charge": 1.2e-3}
    fluid = {"rho": 870.0, "beta_e": 1.2e9, "p_atm": 1.01325e5, "p_cav": 0.3e5, "dp_lin": 0.5 * BAR}
    return Circuit("python_arm", fluid, nodes, comps, values, load=MassLoad(["arm"]),
                   load_values={"arm.mass": 300.0, "arm.gravity_sign": 1.0, "arm.x0": 0.49},
                   initial_pressure={n: 20 * BAR for n in nodes})


@pytest.fixture(scope="module")
def plant():
    return _circuit().build()


def test_topology_found_from_the_netlist(plant):
    assert plant.metadata == {}
    topo = iehec_topology(plant)
    assert (topo.pump, topo.line1, topo.line2) == ("pump", "high", "low")
    (arm,) = topo.cylinders
    assert arm.sign == -1 and arm.valves == ("v_in", "v_out")
    assert arm.area_line1 == pytest.approx(math.pi / 4 * (0.08**2 - 0.045**2))
    assert topo.radian_volume == pytest.approx(20e-6 / (2 * math.pi))
    hyd = plant.topology.at(plant.p0).hydraulics
    assert hyd.relief_lines == ("shuttle",) and hyd.charge_nodes == ("charge",)
    assert hyd.relief_setting == pytest.approx(250 * BAR) and hyd.charge_pressure == pytest.approx(20 * BAR)


def test_trim_linearise_and_the_steady_flow(plant):
    """Retracting (lifting the pulling load) at 0.05 m/s: the pump delivers A_B v / eta_vol (Eq. 3.2)."""
    op = trim(plant, cylinder="arm", speed=-0.05, position=0.25)
    a_b = math.pi / 4 * (0.08**2 - 0.045**2)
    omega = op.state("pump.omega")
    assert omega * 20e-6 / (2 * math.pi) * 0.95 == pytest.approx(a_b * 0.05, rel=1e-6)
    G = linearize(plant, op, ["pump.omega_ref"], ["arm.v"], remove_states=held_states(plant, "arm"))
    dc = float(np.real(G.dcgain()))
    assert dc == pytest.approx(-(20e-6 / (2 * math.pi)) * 0.95 / a_b, rel=0.05)  # ports reversed: negative


def test_closed_loop_follows_a_velocity_reference(plant):
    loop = close_velocity_loop(plant, PIGains(300.0, 3000.0))
    topo = iehec_topology(plant)
    valves = mode_schedule(topo, [0.0], [1])
    sched = valves.merged(Schedule.constant({"arm.v_ref": -0.06}))
    r = Simulator(loop, rtol=1e-6, atol=1e-6).run(sched, 1.5)
    v = r["arm.v"]
    assert np.mean(v[r.t > 1.0]) == pytest.approx(-0.06, rel=0.05)
    acc = energy_account(r)
    assert acc.relative_residual < 1e-4
    assert acc.stored["potential"] > 0 and acc.electric["iehec"] > acc.bound > 0
