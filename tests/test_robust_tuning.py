"""Robust PI tuning over an envelope: the worst-case search, the refinement, feed limits and schedules.

The search and the refinement are checked on a synthetic family of plants whose worst point is
known (a hydraulic resonance whose damping is smallest at a planted point); the tuning on the
circuit model on a small envelope, its gains at random points not used in tuning, with
python-control.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest

from iehec_ocp.analysis.frequency import loop_metrics
from iehec_ocp.control.gain_schedule import GainSchedule, ScheduleTable, load_schedule
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.envelope import Envelope, EnvelopeError, EnvelopePoint, envelope_plant, make_envelope
from iehec_ocp.tuning.feed_limits import feed_limits
from iehec_ocp.tuning.robust import EnvelopeProblem, RefineOptions, certify, gains_function, tune_envelope
from iehec_ocp.tuning.schedule_design import ScheduleGrid, tune_schedule
from iehec_ocp.tuning.uncertainty import make_uncertainty
from iehec_ocp.tuning.worst_case import search_worst

# --------------------------------------------------------------------------- synthetic family
Z_STAR = np.array([0.63, 0.27, 0.81])  # planted worst point (unit box), not on any grid used below
Z_DECOY = np.array([0.15, 0.85, 0.2])  # a second, milder local maximum
TAU, WH, K = 0.032, 2 * np.pi * 6.0, 2e-4


def zeta(z: np.ndarray) -> float:
    """Damping of the family in [0.06, 0.40]: smallest at Z_STAR, a local minimum of 0.09 at Z_DECOY.

    For the PI gains used here ``Ms`` decreases monotonically with the damping on [0.06, 0.4], so the
    family's worst point is Z_STAR.
    """
    return min(0.06 + 0.34 * math.tanh(float(np.sum((z - Z_STAR) ** 2)) / 0.08),
               0.09 + 0.34 * math.tanh(float(np.sum((z - Z_DECOY) ** 2)) / 0.02))


def family(z: np.ndarray) -> control.TransferFunction:
    return control.tf([K], np.polymul([TAU, 1.0], [1 / WH**2, 2 * zeta(z) / WH, 1.0]))


def ms_numpy(z: np.ndarray, kp: float, ki: float) -> float:
    """Ms of the PI loop around family(z) by numpy polynomials on a dense grid (independent of the package)."""
    w = np.logspace(-1, 4, 40001)
    s = 1j * w
    den = np.polymul([TAU, 1.0], [1 / WH**2, 2 * zeta(z) / WH, 1.0])
    char = np.polyadd(np.polymul([1.0, 0.0], den), np.polymul([kp, ki], [K]))
    if np.any(np.roots(char).real >= 0):
        return math.inf
    L = K / np.polyval(den, s) * (kp + ki / s)
    return float(np.max(1 / np.abs(1 + L)))


GAINS = (0.0, 10000.0)


def test_worst_case_search_finds_the_planted_worst_point():
    lo, hi = np.zeros(3), np.ones(3)
    res = search_worst(lambda case, z: ms_numpy(z, *GAINS), ["a"], lambda case: (lo, hi),
                       starts=[("a", z) for z in np.array(np.meshgrid(*[[0.0, 0.5, 1.0]] * 3)).reshape(3, -1).T],
                       n_sample=24, n_starts=3, max_local=80, seed=3)
    planted = ms_numpy(Z_STAR, *GAINS)
    # the planted point is the family's maximum (checked on a sample), and the search finds it
    sample = np.random.default_rng(0).random((200, 3))
    assert planted > max(ms_numpy(z, *GAINS) for z in sample)
    assert np.linalg.norm(res.z - Z_STAR) < 0.03, res.z
    assert res.value == pytest.approx(planted, abs=2e-3)
    # the decoy was found as a separate, lower local maximum or skipped, never returned as the worst
    assert res.value > ms_numpy(Z_DECOY, *GAINS)
    assert res.n_evaluations < 27 + 24 + 3 * 80 + 1


def test_refinement_converges_on_the_synthetic_family():
    env = Envelope({("syn", 1): (0.0, 1.0)}, (0.0, 1.0), (0.0, 1.0))
    prob = EnvelopeProblem(None, env, plant=lambda p, params: family(np.array([p.speed, p.position, p.mass])))
    opts = RefineOptions(grid=(2, 2, 2), n_sample=16, n_starts=3, max_local=60, max_rounds=6, seed=1)
    design, cert = tune_envelope(prob, opts)
    g = design.gains
    # the 2x2x2 grid misses the planted point: refinement added it (or a point close to it)
    assert len(cert.rounds) >= 2
    assert min(np.linalg.norm(Envelope.coordinates(p) - Z_STAR) for p in cert.design) < 0.05
    assert cert.certified and cert.nominal.value <= 1.4 + 1e-6  # strict: backed off into the bound
    assert ms_numpy(Z_STAR, g.kp, g.ki) <= 1.4 + 2e-3
    # the grid alone gives gains that violate the bound at the planted point
    grid_only = tune_envelope(prob, RefineOptions(grid=(2, 2, 2), max_rounds=1, n_sample=0, n_starts=0,
                                                  strict=False))[0].gains
    assert ms_numpy(Z_STAR, grid_only.kp, grid_only.ki) > 1.45


def test_schedule_is_certified_between_its_nodes_on_a_synthetic_family():
    """Damping falls with the load and the plant gain rises with the speed: the schedule's gains follow
    both, and its interpolated gains keep Ms within the bound at random points between the nodes."""
    def zeta_of(p):
        return 0.07 + 0.3 * (1.0 - p.mass) + 0.02 * p.position

    def gain_of(p):
        return K * (1.0 + 4.0 * p.speed)

    def den(p):
        return np.polymul([TAU, 1.0], [1 / WH**2, 2 * zeta_of(p) / WH, 1.0])

    def ms_point(p, kp, ki):
        s = 1j * np.logspace(-1, 4, 40001)
        if np.any(np.roots(np.polyadd(np.polymul([1.0, 0.0], den(p)), np.polymul([kp, ki], [gain_of(p)]))).real >= 0):
            return math.inf
        return float(np.max(1 / np.abs(1 + gain_of(p) / np.polyval(den(p), s) * (kp + ki / s))))

    env = Envelope({("syn", 1): (0.02, 0.1), ("syn", -1): (0.02, 0.1)}, (0.0, 1.0), (0.0, 1.0))
    prob = EnvelopeProblem(None, env, plant=lambda p, params: control.tf([gain_of(p)], den(p)))
    opts = RefineOptions(grid=(2, 2, 2), n_sample=12, n_starts=2, max_local=40, max_rounds=4, seed=2)
    gs, cert = tune_schedule(prob, PIGains(0.0, 1.0), opts, ScheduleGrid(n_speed=2, n_load=2, n_position=2,
                                                                         max_rounds=6))
    assert cert.certified and cert.nominal.value <= 1.4 + opts.tolerance, cert.table()
    ki = gs.tables["syn"].ki  # rows: signed speeds (-0.1, -0.02, 0.02, 0.1), columns: loads (0, 1)
    assert np.all(ki[:, 0] > 1.5 * ki[:, 1])  # light load, better damped: more integral gain
    assert ki[1, 0] > ki[0, 0] and ki[2, 0] > ki[3, 0]  # higher speed, higher plant gain: less
    at = gains_function(gs)
    rng = np.random.default_rng(3)
    for case in env.cases:
        lo, hi = env.bounds(case)
        for z in lo + rng.random((8, 3)) * (hi - lo):
            p = env.point(case, z)
            assert ms_point(p, *at(p)) <= 1.4 + opts.tolerance, p.label


# --------------------------------------------------------------------------- uncertainty box
def test_uncertainty_box_scales_the_circuit_parameters(plant):
    box = make_uncertainty(plant, {"beta_e": (0.5, 1.5), "volumes": (0.5, 1.5), "valve_tau": (0.7, 1.3),
                                   "shaft_tau": (0.7, 1.3), "friction": (0.5, 2.0)})
    groups = {g.name: g.parameters for g in box.groups}
    assert groups["beta_e"] == ("fluid.beta_e",) and groups["shaft_tau"] == ("iehec.tau",)
    assert {"line1.volume", "line2.volume", "lift_A.volume", "tilt_B.volume"} <= set(groups["volumes"])
    assert len(groups["valve_tau"]) == 8 and all(n.endswith(".tau") for n in groups["valve_tau"])
    assert {"lift.coulomb_friction", "tilt.damping"} <= set(groups["friction"])
    corners = box.corners()
    assert len(corners) == 32 and (0.5, 0.5, 0.7, 0.7, 0.5) in corners and (1.5, 1.5, 1.3, 1.3, 2.0) in corners
    soft = box.overrides((0.5, 1.0, 1.0, 1.0, 1.0))
    assert soft["fluid.beta_e"] == pytest.approx(0.5 * box.nominal["fluid.beta_e"])
    assert soft["line1.volume"] == pytest.approx(box.nominal["line1.volume"])

    def hydraulic_mode(params):
        G, _ = envelope_plant(plant, EnvelopePoint("tilt", 1, 0.1, 0.5, 500.0), params)
        ev = np.linalg.eigvals(G.A)
        ev = ev[ev.imag > 1.0]
        return abs(ev[np.argmin(-ev.real / abs(ev))])  # the least damped oscillatory mode [rad/s]

    w0 = hydraulic_mode({})
    # the oil spring: omega_h ~ sqrt(beta_e) (Eq. 2.5, 3.5-3.7), so half the bulk modulus gives about
    # 1/sqrt(2) of the frequency (less exactly: the valves and the shaft share the mode)
    assert 0.65 < hydraulic_mode(soft) / w0 < 0.8
    # smaller hose volumes stiffen the spring a little (the chambers' own volumes dominate)
    assert 1.0 < hydraulic_mode(box.overrides((1.0, 0.5, 1.0, 1.0, 1.0))) / w0 < 1.2


def test_back_off_skips_points_whose_steady_state_is_unstable():
    """An open-loop unstable plant in the cache (no PI bound applies there) does not stop the back-off."""
    from iehec_ocp.tuning.robust import back_off

    env = Envelope({("syn", 1): (0.0, 1.0)}, (0.0, 1.0), (0.0, 1.0))
    unstable = control.tf([K], np.polymul([TAU, 1.0], [1 / WH**2, -0.1 / WH, 1.0]))
    prob = EnvelopeProblem(None, env, plant=lambda p, params: unstable if p.mass > 0.9 else family(
        np.array([p.speed, p.position, p.mass])))
    for z in ([0.63, 0.27, 0.81], [0.5, 0.5, 0.95], [0.1, 0.9, 0.2]):
        prob.response(env.point(("syn", 1), np.array(z)))
    gains, c = back_off(prob, PIGains(0.0, 3e4), margin=0.002)
    assert 0.0 < c < 1.0 and ms_numpy(Z_STAR, gains.kp, gains.ki) <= 1.4 - 0.002 + 1e-3


# --------------------------------------------------------------------------- feed limits
def test_feed_limits_from_continuity(plant):
    lim = {(f.cylinder, f.direction): f for f in feed_limits(plant)}
    q_boost = 10.0 / 60000.0
    # extensions: the boost pump feeds the rod area (A_A - A_B) v (Eq. 3.6, 3.9)
    assert lim[("lift", 1)].extends and lim[("lift", 1)].limit == pytest.approx(q_boost / (math.pi / 4 * 0.056**2))
    assert lim[("tilt", -1)].extends and lim[("tilt", -1)].limit == pytest.approx(q_boost / (math.pi / 4 * 0.045**2))
    # retractions: only the pump speed (Eq. 3.2)
    v_pump = 3000 * 2 * math.pi / 60 * 28e-6 / (2 * math.pi) * 0.95 / (math.pi / 4 * 0.1**2)
    assert not lim[("lift", -1)].extends and lim[("lift", -1)].limit == pytest.approx(v_pump)
    assert lim[("lift", 1)].binding == "boost flow" and lim[("lift", -1)].binding == "pump speed"


def test_infeasible_envelope_is_reported_with_the_limit(plant):
    with pytest.raises(EnvelopeError) as info:
        make_envelope(plant, cylinders=["lift", "tilt"], directions=[1, -1], speed_min=0.02, speed_max=0.12,
                      positions=(0.05, 0.95), masses=(50.0, 500.0))
    msg = str(info.value)
    assert "lift lifting at 0.12 m/s" in msg and "0.0677 m/s" in msg and "boost flow" in msg
    assert "tilt lowering at 0.12 m/s" in msg and "0.1048 m/s" in msg
    assert "lift lowering" not in msg and "Traceback" not in msg
    env = make_envelope(plant, cylinders=["lift"], directions=[1], speed_min=0.02, speed_max="limit",
                        positions=(0.05, 0.95), masses=(50.0, 500.0), feed_margin=0.05)
    assert env.speeds[("lift", 1)][1] == pytest.approx(0.95 * 0.0676679, rel=1e-4)


# --------------------------------------------------------------------------- the circuit model
@pytest.fixture(scope="module")
def small(plant):
    """Tilt lifting over speed, stroke and load, tuned with a coarse grid and a small search."""
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    env = make_envelope(plant, cylinders=["tilt"], directions=[1], speed_min=0.03, speed_max=0.15,
                        positions=(0.05, 0.95), masses=(50.0, 500.0))
    prob = EnvelopeProblem(plant, env)
    opts = RefineOptions(grid=(2, 2, 2), n_sample=8, n_starts=2, max_local=25, max_rounds=4, seed=5)
    return prob, opts, tune_envelope(prob, opts)


def test_certified_gains_meet_the_bound_at_random_points(small):
    prob, opts, (design, cert) = small
    assert cert.certified, cert.table()
    rng = np.random.default_rng(12345)
    lo, hi = prob.envelope.bounds(("tilt", 1))
    for z in lo + rng.random((6, 3)) * (hi - lo):
        p = prob.envelope.point(("tilt", 1), z)
        assert p not in cert.design
        G = prob.response(p).plant
        m = loop_metrics(G, design.gains)  # the package's loop metrics: margins, poles, refined Ms
        assert m.stable and m.Ms <= 1.4 + opts.tolerance, p.label
        # independently, with python-control alone: S = 1 / (1 + C G) stable, max |S| on a dense grid
        C = control.tf([design.gains.kp, design.gains.ki], [1.0, 0.0])
        S = control.feedback(1, control.ss(C) * control.ss(G))
        assert np.all(np.real(control.poles(S)) < 0), p.label
        ms = float(np.max(np.abs(S.frequency_response(np.logspace(-1, 4.5, 6000)).fresp)))
        assert ms == pytest.approx(m.Ms, abs=5e-3) and ms <= 1.4 + opts.tolerance, p.label


def test_schedule_interpolates_and_closes_the_loop(plant, tmp_path):
    t = ScheduleTable((-0.1, 0.02, 0.1), (50.0, 500.0), np.array([[100, 200], [300, 400], [500, 600.0]]),
                      np.full((3, 2), 1e4))
    gs = GainSchedule({"lift": t}, PIGains(10.0, 20.0))
    assert gs.gains("lift", 0.06, 275.0).kp == pytest.approx(450.0)
    assert gs.gains("lift", 1.0, 1e4).kp == pytest.approx(600.0)  # clamped
    assert gs.gains("tilt", 0.06, 275.0).kp == 10.0  # no table: the base gains
    import casadi as ca
    import tomli_w

    v, m = ca.SX.sym("v"), ca.SX.sym("m")
    f = ca.Function("f", [v, m], list(gs.expressions("lift", v, m)))
    for vv, mm in [(-0.2, 0.0), (-0.05, 100.0), (0.02, 500.0), (0.07, 321.0)]:
        kp, ki = (float(x) for x in f(vv, mm))
        g = gs.gains("lift", vv, mm)
        assert (kp, ki) == pytest.approx((g.kp, g.ki))
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(gs.to_toml()))
    back = load_schedule(path)
    assert np.array_equal(back.tables["lift"].kp, t.kp) and back.base.kp == 10.0
    from iehec_ocp.control.velocity_pi import close_velocity_loop

    loop = close_velocity_loop(plant, gs)
    assert "pi.lift.integral_action" in loop.state_index and "pi.lift.kp" in loop.output_index


def test_nonlinear_steps_follow_the_linear_prediction_with_fixed_gains_and_a_schedule(plant):
    """The verification's velocity step on the nonlinear closed loop, at an envelope point: with fixed
    gains and with a schedule implemented in the loop, each matches the linear prediction of its own
    gains at the point (so the loop applies the interpolated gains) and the two differ."""
    from iehec_ocp.control.velocity_pi import close_velocity_loop
    from iehec_ocp.tuning.envelope_verify import envelope_step

    point = EnvelopePoint("tilt", 1, 0.08, 0.5, 500.0)
    fixed = PIGains(163.0, 7531.0)
    table = ScheduleTable((-0.1, 0.02, 0.15), (50.0, 500.0), np.array([[150.0, 150.0], [150.0, 150.0], [100.0, 60.0]]),
                          np.array([[5e3, 5e3], [5e3, 5e3], [4e3, 2e3]]))
    sched = GainSchedule({"tilt": table}, fixed)
    steps = {}
    for label, gains in (("fixed", fixed), ("schedule", sched)):
        steps[label] = r = envelope_step(plant, close_velocity_loop(plant, gains), gains, point, None, 0.02, 0.3)
        assert r["overshoot"] == pytest.approx(r["overshoot_linear"], abs=0.02), label
        assert r["iae"] == pytest.approx(r["iae_linear"], rel=0.1), label
    w = (0.08 - 0.02) / (0.15 - 0.02)  # bilinear weight on the signed speed, load at the upper node
    assert steps["schedule"]["kp"] == pytest.approx(150.0 + w * (60.0 - 150.0))
    assert steps["fixed"]["overshoot"] - steps["schedule"]["overshoot"] > 0.05


def test_certificate_of_fixed_gains_on_the_small_envelope(small):
    prob, opts, (design, cert) = small
    hand = PIGains(1000.0, 10000.0)
    c = certify(prob, hand, opts)
    assert c.nominal.value > cert.nominal.value  # the hand gains are less robust on this envelope
    text = cert.table()
    assert "worst Ms" in text and "tilt+" in text and "evaluations" in text
    d = cert.as_dict()
    assert d["certified"] and d["nominal"]["point"]["cylinder"] == "tilt"


def test_cli_reports_an_infeasible_envelope_with_the_limit(tmp_path):
    import subprocess
    import sys

    from .conftest import ROOT

    spec = tmp_path / "env.toml"
    spec.write_text(f"""
[tuning]
name = "env"
model = "{ROOT}/models/iehec_mass.toml"
[grid]
cylinders = ["lift"]
directions = [1, -1]
[envelope]
speed_max = 0.1
positions = [0.05, 0.95]
masses = [50.0, 500.0]
""")
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "tune", str(spec), "--no-verify", "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "TrimError" not in proc.stderr
    assert str(spec) in proc.stderr and "[envelope] speed_max" in proc.stderr
    assert "lift lifting at 0.1 m/s" in proc.stderr and "v <= 0.0677 m/s, boost flow limit" in proc.stderr


def test_cli_envelope_tune_writes_into_out_and_the_spec_outputs_only_when_told(tmp_path, capsys):
    """A tiny envelope spec with a schedule: the certificate, schedule and schedule certificate go into
    --out; the spec's [tuning] output and [schedule] output only with --write-gains."""
    from iehec_ocp.apps.cli import main
    from iehec_ocp.control.gains import load_gains

    from .conftest import ROOT

    spec = tmp_path / "env.toml"
    spec.write_text(f"""
[tuning]
name = "env"
model = "{ROOT}/models/iehec_mass.toml"
output = "gains.toml"
[grid]
cylinders = ["tilt"]
directions = [1]
[envelope]
speed_min = 0.05
speed_max = 0.1
positions = [0.3, 0.7]
masses = [100.0, 400.0]
grid = [1, 1, 2]
[refine]
n_sample = 2
n_starts = 1
max_local = 4
max_rounds = 1
final_factor = 1
[schedule]
speeds = 1
loads = 1
positions = 1
max_rounds = 1
output = "schedule.toml"
""")
    out = tmp_path / "o"
    assert main(["tune", str(spec), "--no-verify", "--out", str(out)]) == 0
    for name in ("env_gains.toml", "env_certificate.toml", "env_schedule.toml", "env_schedule_certificate.toml"):
        assert (out / name).stat().st_size > 0, name
    assert not (tmp_path / "gains.toml").exists() and not (tmp_path / "schedule.toml").exists()
    assert "worst Ms" in (out / "env_gains.toml").read_text().splitlines()[0]
    capsys.readouterr()
    assert main(["tune", str(spec), "--no-verify", "--write-gains", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "(--write-gains)" in text and "wrote gain schedule" in text
    assert load_gains(tmp_path / "gains.toml").ki == pytest.approx(load_gains(out / "env_gains.toml").ki)
    assert load_schedule(tmp_path / "schedule.toml").tables["tilt"].ki.shape == (1, 1)
