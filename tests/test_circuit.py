"""System-level physics of the assembled IEHEC circuit (mass loads)."""

import math

import numpy as np
import pytest

from iehec_ocp.components import cylinder_areas
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.load import GRAVITY
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import Simulator

BAR = 1e5
RPM = 2 * math.pi / 60


def _areas(plant, cyl):
    v = dict(zip(plant.param_names, plant.p0, strict=True))
    return cylinder_areas(v[f"{cyl}.bore"], v[f"{cyl}.rod"])


def _valves(topology, cyl, on):
    return {f"{v}.U_in": (10.0 if on else 0.0) for v in topology.cylinder(cyl).valves}


def test_oil_volume_balance_thesis_cycle(thesis_run, plant):
    r = thesis_run
    tank_out = r.integral("volume.tank_out")[-1]
    compression = r.integral("volume.compression")[-1]
    accumulator = r.integral("volume.accumulator")[-1]
    # displacement from the states (not from the integrated rates)
    disp = 0.0
    for cyl in ("lift", "tilt"):
        a_a, a_b = _areas(plant, cyl)
        x = r.state(f"{cyl}.x")
        disp += (a_a - a_b) * (x[-1] - x[0])
    moved = np.trapezoid(np.abs(r.output("iehec.Q")), r.t)
    assert moved > 1e-3  # the cycle moves litres of oil
    assert abs(tank_out - (compression + accumulator + disp)) < 1e-3 * moved


def test_energy_balance_thesis_cycle(thesis_run):
    acc = energy_account(thesis_run)
    assert acc.electric["total"] > 0
    # closes to the integration tolerance (3e-5 at rtol 1e-4): a whole loss class (the check valves,
    # 0.4 kJ of 68) missing would leave a residual of 6e-3
    assert abs(acc.residual) < 1e-4 * acc.electric["total"]
    assert acc.relative_residual < 1e-4
    # the IEHEC draws more than the physical bound, and pays conversion losses
    assert acc.electric["iehec"] > acc.bound
    assert acc.losses["conversion"] > 0 and acc.losses["throttling"] > 0


@pytest.mark.parametrize("cyl", ["lift", "tilt"])
def test_holding_a_load_static_pressure(plant, topology, cyl):
    """At rest with the valves closed, p_A A_A - p_B A_B balances m g."""
    x0 = plant.state_with({f"{cyl}.x": 0.25, "lift.x": 0.25 if cyl == "lift" else 0.0})
    sim = Simulator(plant, rtol=1e-7, atol=1e-7)
    r = sim.run(Schedule.constant({}), 4.0, x0=x0)
    a_a, a_b = _areas(plant, cyl)
    m = plant.p0[plant.param(f"load.{cyl}.mass")]
    sign = plant.p0[plant.param(f"load.{cyl}.gravity_sign")]
    p_a, p_b = r.state(f"{cyl}_A.p")[-1], r.state(f"{cyl}_B.p")[-1]
    assert abs(r.state(f"{cyl}.v")[-1]) < 1e-4
    # piston-side pressure: m g / A_A plus the rod-side term (gravity sign: lift pushes in)
    expected_pa = (-sign * m * GRAVITY + p_b * a_b) / a_a
    assert p_a == pytest.approx(expected_pa, rel=5e-3)


def test_relief_caps_dead_headed_pump(plant, topology):
    """Valves closed, shaft turning: line 1 is capped near 250 bar, pistons stay."""
    sched = Schedule.constant({"iehec.omega_ref": 1000 * RPM})
    sim = Simulator(plant)
    # let the loads settle on their trapped oil first, then turn the shaft
    settled = sim.run(None, 2.0, x0=plant.state_with({"lift.x": 0.2, "tilt.x": 0.4}))
    x0 = settled.x[-1]
    r = sim.run(sched, 1.5, x0=x0)
    p1 = r.state("line1.p")
    q = 1000 * RPM * 28e-6 / (2 * math.pi) * 0.95
    over = 10 * BAR * q / (60e-3 / 60)  # static characteristic: 60 L/min at 10 bar over
    assert 250 * BAR < p1.max() < 250 * BAR + over + 5 * BAR
    assert p1[-1] == pytest.approx(250 * BAR + over, abs=4 * BAR)
    for cyl in ("lift", "tilt"):
        assert np.abs(r.state(f"{cyl}.x") - x0[plant.state(f"{cyl}.x")]).max() < 5e-5
    # the charge pump cannot feed the dead-headed pump: line 2 cavitates, but only
    # down to about vapour pressure (0 bar absolute), never far below
    assert r.state("line2.p").min() > -plant.p0[plant.param("fluid.p_atm")] - 0.3 * BAR
    assert energy_account(r).losses["relief"] > 0


def test_steady_piston_speed_matches_pump_flow(plant, topology):
    omega = 1000 * RPM
    sched = Schedule.constant({"iehec.omega_ref": omega, **_valves(topology, "lift", True)})
    x0 = plant.state_with({"lift.x": 0.1})
    r = Simulator(plant, rtol=1e-6, atol=1e-6).run(sched, 1.2, x0=x0)
    a_a, _ = _areas(plant, "lift")
    v_p = 28e-6 / (2 * math.pi)
    m = (r.t > 0.7) & (r.t < 1.2)
    v = np.mean(r.state("lift.v")[m])
    assert v == pytest.approx(omega * v_p * 0.95 / a_a, rel=5e-3)
    # the tilt cylinder, its valves closed, does not move (after settling on its oil)
    assert np.abs(r.state("tilt.v")[m]).max() < 1e-4


def test_jacobian_matches_finite_differences(closed_loop):
    s = closed_loop
    rng = np.random.default_rng(7)
    nom = s.state_nominal
    for _ in range(5):
        x = s.x0.copy()
        for i, n in enumerate(s.state_names):
            if n.endswith(".p"):
                x[i] = rng.uniform(5, 200) * BAR
            elif n.endswith(".U"):
                x[i] = rng.uniform(0, 10)
            elif n.endswith(".x") and not n.startswith("pi."):
                x[i] = rng.uniform(0.05, 0.45)
            elif n.endswith(".v"):
                x[i] = rng.uniform(-0.1, 0.1)
            elif n == "iehec.omega":
                x[i] = rng.uniform(-200, 200)
        u = s.inputs_with({"lift.v_ref": 0.1, "tilt.v_ref": -0.1,
                           **{f"{v}.U_in": 10.0 for v in ("sv_1A_1", "sv_1A_2", "sv_1B_1",
                                                          "sv_1B_2")}})
        jac = np.array(s.jac_x(x, u, s.p0))
        fd = np.zeros_like(jac)
        for j in range(s.nx):
            h = 1e-6 * nom[j]
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            fd[:, j] = (np.asarray(s.f(xp, u, s.p0)).ravel()
                        - np.asarray(s.f(xm, u, s.p0)).ravel()) / (2 * h)
        scale = np.abs(jac) * nom[None, :] + 1e-9 * np.abs(np.asarray(s.f(x, u, s.p0))) + 1e-12
        err = np.abs(jac - fd) * nom[None, :]
        assert np.all(np.isfinite(jac))
        assert np.max(err / (scale + np.max(scale, axis=1, keepdims=True) * 1e-6)) < 1e-3


def test_dynamic_relief_poppet_caps_pressure(tmp_path):
    """The poppet relief (Eq. 3.10-3.17, option dynamic = true) also caps line 1 near 250 bar."""
    import tomllib

    import tomli_w

    from iehec_ocp.io.model_file import load_model

    from .conftest import DEFAULT_MODEL

    data = tomllib.loads(DEFAULT_MODEL.read_text())
    data["components"]["relief250"].update(
        dynamic=True, poppet_diameter_mm=8.0, poppet_mass=0.02, spring_rate=2e5, damping=20.0,
        seat_angle_deg=30.0, discharge_coefficient=0.7, stroke_mm=3.0)
    path = tmp_path / "dynamic_relief.toml"
    path.write_text(tomli_w.dumps(data))
    plant = load_model(path).system
    assert "relief250.x" in plant.state_names
    sim = Simulator(plant)
    settled = sim.run(None, 1.0, x0=plant.state_with({"lift.x": 0.2, "tilt.x": 0.4}))
    r = sim.run(Schedule.constant({"iehec.omega_ref": 1000 * RPM}), 1.0, x0=settled.x[-1])
    p1 = r.state("line1.p")
    lift = r.state("relief250.x")
    assert 250 * BAR < p1[-1] < 300 * BAR  # opens at the setting
    assert 0 < lift[-1] < 3e-3  # open, within its stroke
    q = 1000 * RPM * 28e-6 / (2 * math.pi) * 0.95
    assert r.output("relief250.Q")[-1] == pytest.approx(q, rel=0.02)  # all pump flow relieved
    # static force balance of the open poppet, Eq. 3.11-3.15, computed by hand
    p_hp, x = r.state("hp_relief.p")[-1], lift[-1]
    d, alpha, k = 8e-3, math.radians(30), 2e5
    area = math.pi / 4 * d**2
    x0 = 250 * BAR * area / k
    f_flow = 2 * 0.7 * p_hp * math.pi * d * x * math.sin(alpha) * math.cos(alpha)
    assert p_hp * area == pytest.approx(k * (x + x0) + f_flow, rel=2e-3)
    q_orifice = 0.7 * math.pi * d * x * math.sin(alpha) * math.sqrt(2 * p_hp / 870.0)  # Eq. 3.10
    assert q_orifice == pytest.approx(q, rel=0.02)
