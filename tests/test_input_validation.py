"""Physical input ranges, losses non-negative by construction, pistons inside their strokes, and a
property test over valid parameter sets (issue 15)."""

from __future__ import annotations

import concurrent.futures as cf
import functools
import math
import os
import warnings

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from iehec_ocp.apps.sweep.engine import SweepSpec, run_sweep
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.cylinder_limits import cylinder_limits
from iehec_ocp.io.errors import InputFileError
from iehec_ocp.io.findings import RangeWarning
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule, ScheduleError
from iehec_ocp.io.validation import check_schedule
from iehec_ocp.model.smooth import CLOSED_CORNER, smooth_opening
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationError, Simulator, evaluate_outputs

from .conftest import DEFAULT_GAINS, DEFAULT_MODEL, ROOT

S = ("t", "iehec.omega_ref", "sv_1A_1.U_in", "sv_1A_2.U_in", "sv_1B_1.U_in", "sv_1B_2.U_in")


@pytest.fixture(scope="module")
def conventional():
    return load_model(ROOT / "models" / "conventional_mass.toml").system


# ------------------------------------------------------------------------------------ valve laws

def test_opening_is_the_signal_on_its_range_never_negative_and_smooth():
    """Eq. 3.4's opening U / u_max on [0, 1]; |U| below (a solenoid opens for either polarity), never negative,
    no leakage when closed, no further opening past full signal, and C-infinity (no corner on a state)."""
    z = ca.SX.sym("z")
    exact = ca.Function("y", [z], [smooth_opening(z)])
    rounded = ca.Function("y", [z], [smooth_opening(z, 0.005)])
    slope = ca.Function("dy", [z], [ca.jacobian(smooth_opening(z), z)])
    curvature = ca.Function("d2y", [z], [ca.hessian(smooth_opening(z), z)[0]])
    w = CLOSED_CORNER
    assert float(exact(0.0)) == 0.0 and float(exact(1.0)) == pytest.approx(1.0, abs=1e-15)
    for v in (0.01, 0.3, 0.5, 0.999):
        assert float(exact(v)) == pytest.approx(v, rel=w**2 / v**2)  # Eq. 3.4 on [0, u_max]
        assert float(exact(-v)) == pytest.approx(float(exact(v)), rel=1e-15)
    assert all(float(exact(v)) >= 0 for v in np.linspace(-3, 3, 601))  # no negative conductance
    assert 1.0 <= float(exact(5.0)) <= 1.0 + 3.01e-4  # 50 V opens no further than 10 V
    assert float(slope(0.0)) == 0.0 and float(slope(0.5)) == pytest.approx(1.0, abs=1e-7)
    assert np.isfinite([float(curvature(v)) for v in (-1e-6, 0.0, 1e-6)]).all()
    assert float(rounded(1.0)) == pytest.approx(1.0, abs=1e-12) and float(rounded(-1.0)) >= 0.0
    assert all(float(rounded(v)) >= 0 for v in np.linspace(-3, 3, 61))


def _random_states(system, n, rng):
    X = np.tile(system.x0, (n, 1))
    U = np.tile(system.u0, (n, 1))
    for i, name in enumerate(system.state_names):
        if name.endswith(".p"):
            X[:, i] = rng.uniform(-1.0e5, 400e5, n)
        elif name.endswith(".U"):
            X[:, i] = rng.uniform(-60.0, 60.0, n)  # valve signals far outside [0, u_max] / [-u_max, u_max]
        elif name.endswith(".omega"):
            X[:, i] = rng.uniform(-400.0, 400.0, n)
        elif name.endswith(".v"):
            X[:, i] = rng.uniform(-0.3, 0.3, n)
        elif name.endswith(".x"):
            X[:, i] = rng.uniform(-0.01, 0.8, n)
    U[:] = rng.uniform(-60.0, 60.0, U.shape)
    return X, U


@pytest.mark.parametrize("model", ["iehec_mass", "conventional_mass"])
def test_losses_are_non_negative_for_any_state_and_signal(model):
    """Every dissipation class is >= 0 at 3000 random states with signals far out of range (the end
    stops' class is the net work of their springs and dampers, stored and returned, so it is not)."""
    system = load_model(ROOT / "models" / f"{model}.toml").system
    X, U = _random_states(system, 3000, np.random.default_rng(15))
    Y = evaluate_outputs(system, X, U, system.p0)
    for name in system.output_names:
        if name.startswith("loss.") and name != "loss.end_stops":
            assert Y[:, system.output_index[name]].min() >= 0.0, name


def test_negative_valve_voltage_creates_no_energy(plant):
    """The issue's first case with the validation switched off: -10 V no longer reports negative
    throttling (it reported -55.7 kJ against 7.9 kJ of electric input)."""
    sched = Schedule(np.array([0.0, 0.5]), {n: [v, 0.0] for n, v in zip(S[1:], (100, -10, -10, -10, -10),
                                                                            strict=True)})
    with pytest.raises(ScheduleError, match="out of its range"):
        Simulator(plant).run(sched, 1.0)
    acc = energy_account(Simulator(plant).run(sched, 1.0, validate=False))
    assert all(v >= 0.0 for k, v in acc.losses.items() if k != "end_stops"), acc.losses
    assert acc.relative_residual < 1e-4


# ------------------------------------------------------------------------------------ ranges

def test_ranges_follow_the_parameters(plant, conventional):
    """The ranges are expressions of p: a 24 V valve accepts 24 V, the default one refuses it."""
    sched = Schedule.constant({"sv_1A_1.U_in": 24.0})
    assert check_schedule(plant, sched)[0].allowed == "[0, 10] V"
    p = plant.params_with({"sv_1A_1.u_max": 24.0})
    assert check_schedule(plant, sched, p) == []
    assert conventional.topology.at(conventional.p0).input_ranges["pv_lift.U_in"] == (-10.0, 10.0)


def test_force_between_relief_and_end_stop_is_a_warning(plant):
    lim = {c.name: c for c in cylinder_limits(plant)}["lift"]
    assert lim.relief_in == pytest.approx(250e5 * math.pi / 4 * 0.1**2)
    assert lim.rated_compliance == pytest.approx(2 * lim.relief_in / 5e7)
    assert lim.compliance == pytest.approx(2 * (lim.relief_in + 500 * 9.81) / 5e7)
    warn = check_schedule(plant, Schedule.constant({"lift.F_ext": -(lim.relief_in + 1e4)}))
    assert [f.severity for f in warn] == ["warning"]
    err = check_schedule(plant, Schedule.constant({"lift.F_ext": -(lim.hold_in + 1e4)}))
    assert [f.severity for f in err] == ["error"]
    with pytest.warns(RangeWarning, match="sinks onto its end stop"):
        Simulator(plant).run(Schedule.constant({"lift.F_ext": -(lim.relief_in + 1e4)}), 0.01)


def test_parameters_and_initial_state_checked_before_integrating(plant):
    sim = Simulator(plant)
    with pytest.raises(InputFileError, match=r"load\.lift\.mass = 1000000000\.0: .*beyond the model's valid range"):
        sim.run(None, 0.01, params={"load.lift.mass": 1e9})
    with pytest.raises(InputFileError, match=r"lift_A\.volume = nan: not a finite number"):
        sim.run(None, 0.01, params={"lift_A.volume": float("nan")})
    x0 = plant.state_with({"lift.x": 0.6})
    with pytest.raises(InputFileError, match=r"lift\.x = 0\.6: the piston of lift starts outside its stroke"):
        sim.run(None, 0.01, x0=x0)


def test_piston_leaving_its_stroke_stops_the_run(plant):
    sched = Schedule(np.array([0.0, 0.05]), {"tilt.F_ext": [0.0, 1e6]})
    with pytest.raises(ScheduleError):
        Simulator(plant).run(sched, 0.2)
    with pytest.raises(SimulationError) as info:
        Simulator(plant).run(sched, 0.2, validate=False)
    msg = str(info.value)
    assert msg.startswith("tilt left its stroke at t = 0.05")
    assert "tilt.F_ext 1e+06 N" in msg and "end stop -5" in msg and "compliance of 5.22 mm" in msg


def test_default_cycles_stay_inside_the_strokes(thesis_run):
    """The thesis cycle presses the tilt piston 2.7 mm into its stop: well inside its 5 mm compliance."""
    for lim in cylinder_limits(thesis_run.system):
        x = thesis_run[f"{lim.name}.x"]
        assert x.min() > -0.5 * lim.compliance and x.max() < lim.stroke + 0.7 * lim.compliance


# ------------------------------------------------------------------------------------ sweeps

def nan_case(mass: float) -> dict[str, float]:
    """A case function returning NaN for a negative mass (importable by its dotted path)."""
    return {"force": math.nan if mass < 0 else 9.81 * mass}


def test_nan_result_is_a_failed_case():
    spec = SweepSpec(name="n", function="tests.test_input_validation:nan_case", grid={"mass": [1.0, -1.0]})
    with cf.ThreadPoolExecutor(1) as ex:
        res = run_sweep(spec, ex, progress=False)
    assert [r["status"] for r in res.rows] == ["ok", "failed"]
    assert "'force' = nan is not finite" in res.rows[1]["error"]


# ------------------------------------------------------------------------------------ property test

#: Parameters scaled by 0.5-2x their defaults in the property test: fluid, volumes, loads, valves,
#: pump, cylinders (rods with their bores), end stops and the main relief.
SCALED = ("fluid.beta_e", "line1.volume", "line2.volume", "lift_A.volume", "tilt_B.volume", "load.lift.mass",
          "load.tilt.mass", "iehec.displacement", "iehec.tau", "relief250.crack", "lift.endstop_stiffness",
          "tilt.endstop_stiffness", "lift.damping", "lift.viscous_friction")
VALVES = ("q_nom", "tau")
BORES = ("lift", "tilt")


@functools.cache
def _closed_loop():
    """The default plant, its closed velocity loop and the thesis cycle's first 0.6 s (built once)."""
    plant = load_model(DEFAULT_MODEL).system
    return close_velocity_loop(plant, load_gains(DEFAULT_GAINS)), thesis_cycle(iehec_topology(plant), duration=0.6)


@settings(max_examples=int(os.environ.get("IEHEC_PROPERTY_EXAMPLES", "4")), derandomize=True, database=None,
          deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scale=st.lists(st.floats(0.5, 2.0), min_size=len(SCALED) + len(VALVES) + len(BORES),
                      max_size=len(SCALED) + len(VALVES) + len(BORES)))
def test_valid_parameter_sets_give_finite_results_and_closing_balances(scale):
    """0.5-2x the defaults (rods with their bores): no warning, finite histories, a closing energy
    balance, non-negative losses, no pressure below vacuum, every piston inside its stroke.

    ``derandomize``: the same few examples on every run (CI); set ``IEHEC_PROPERTY_EXAMPLES`` for more.
    """
    system, cyc = _closed_loop()
    p0 = dict(zip(system.param_names, system.p0, strict=True))
    params = {n: p0[n] * f for n, f in zip(SCALED, scale, strict=False)}
    rest = scale[len(SCALED):]
    for key, f in zip(VALVES, rest, strict=False):
        params.update({n: p0[n] * f for n in system.param_names if n.startswith("sv_") and n.endswith(f".{key}")})
    for cyl, f in zip(BORES, rest[len(VALVES):], strict=True):
        params[f"{cyl}.bore"], params[f"{cyl}.rod"] = p0[f"{cyl}.bore"] * f, p0[f"{cyl}.rod"] * f
    with warnings.catch_warnings():
        warnings.simplefilter("error", RangeWarning)  # 0.5-2x the defaults is inside the valid range
        r = Simulator(system, dt_out=2e-3).run(cyc.schedule, 0.6, params=params)
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.y)) and np.all(np.isfinite(r.q))
    acc = energy_account(r)
    assert acc.relative_residual < 1e-3, acc.table()
    assert all(v >= -1e-9 for k, v in acc.losses.items() if k != "end_stops"), acc.losses
    p_atm = p0["fluid.p_atm"]
    for n in system.state_names:
        if n.endswith(".p"):
            assert r.state(n).min() > -p_atm - 0.3e5, n  # not below vacuum (the smooth cavitation floor's scale)


def test_output_files_have_the_ordinary_permissions(plant, tmp_path):
    """Issue 15 item 9: results.csv and energy.csv were 0600 beside 0644 files; all now as a plain new file."""
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    r = Simulator(plant).run(None, 0.01)
    files = [r.to_csv(tmp_path / "results.csv"), r.to_npz(tmp_path / "results.npz"),
             energy_account(r).to_csv(tmp_path / "energy.csv")]
    for f in files:
        assert (f.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777), f
