"""Energy-optimal switching on the log crane (issue 12) on tiny problems.

The tiny crane problem (``design/ocp_crane_tiny.toml``, the report's quick crane study): 4 slots of
100 ms, modes none / lift / tilt, the tilt 15 mm in by 0.4 s (folding the jib up against gravity) with a
250 kg log at the tip, at most one switch, from the static equilibrium (``settled``: the model file's
20 bar start lets the booms drop, and the optimiser then spends the lift's fall), with the switch search
and the final re-solve on the model with the valve signal states, as the mass load's tiny problem
(measured: without the valve states the lift-first schedule it finds cavitates on the full model at
-1.1 bar).  ``TINY`` below is the same cycle from the model file's start, the template of the tests of
single features (tip targets, tip-speed rows, joint limits, errors).  The
piston positions and speeds are outputs of the crane's joint states; the physical bound is the
potential energy of boom, jib, extension and log.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from iehec_ocp.apps.ocp_figures import ocp_figures
from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.ocp import pipeline
from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE, fixed_mode_solve, tightened
from iehec_ocp.ocp.models import optimiser_model
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import smooth_guess
from iehec_ocp.ocp.problem import ProblemError, load_problem
from iehec_ocp.ocp.signals import cylinder_positions, signal_function
from iehec_ocp.ocp.verification import path_limit_slacks, verify_schedule
from iehec_ocp.simulation.energy import drive_efficiencies
from iehec_ocp.simulation.simulator import SimulationError, Simulator

from .conftest import ROOT

CRANE = ROOT / "models" / "iehec_crane.toml"

TINY = """
[problem]
name = "crane_tiny"
model = "MODEL"
payload_kg = 250.0
horizon = 0.4
slot = 0.1
[constraints]
max_switches = 1
[solver]
elements_per_slot = 1
max_iter = 300
TARGETS
"""

TILT_TARGET = """
[[targets]]
cylinder = "tilt"
time = 0.4
position_mm = POS
tolerance_mm = 4.0
"""


def _problem(tmp_path, targets: str, extra: str = ""):
    path = tmp_path / "crane.toml"
    path.write_text(TINY.replace("MODEL", str(CRANE)).replace("TARGETS", targets) + extra)
    return load_problem(path)


@pytest.fixture(scope="module")
def crane():
    return load_model(CRANE).system


@pytest.fixture(scope="module")
def tiny(crane):
    """``design/ocp_crane_tiny.toml`` solved, with its crane-tuned PI references and the conventional crane
    circuit."""
    problem = load_problem(ROOT / "design" / "ocp_crane_tiny.toml")
    assert problem.targets[0].position == pytest.approx(crane.initial_value("tilt.x") - 0.015)
    ocp = Ocp(crane, problem, conventional=load_model(problem.conventional_model).system,
              gains=load_gains(problem.gains))
    return ocp, ocp.solve(log=lambda m: None)


def test_payload_is_a_problem_parameter(crane, tiny):
    """``payload_kg`` sets the crane's ``load.payload_mass``: the log at the tip."""
    ocp, _ = tiny
    assert ocp.params[crane.param_index["load.payload_mass"]] == pytest.approx(250.0)
    assert crane.p0[crane.param_index["load.payload_mass"]] == pytest.approx(0.0)


def test_relaxed_below_integer_and_verified_above_the_physical_bound(tiny):
    """Relaxed <= integer on the grid; the verified schedule meets the target on the full crane model,
    costs more than the potential energy it stores (boom, jib, log) over eta_pump, and its energy
    account closes."""
    _, sol = tiny
    assert sol.relaxed.success and sol.integer.success
    grid = sol.grid if sol.grid is not None and sol.grid.success else sol.integer
    assert sol.relaxed.energy <= grid.energy * (1 + 1e-6)
    v = sol.verification
    assert v.targets_met, sol.table()
    assert v.feasible, sol.table()
    # the bound integrates the potential energy of boom, jib and log (the optimum may let the lift sink, which has
    # no target): lifting over eta_pump, lowering times eta_regen, so never below the net change times eta_regen
    eta_pump, eta_regen = drive_efficiencies(v.result)
    pe = v.result.output("mech.potential")
    assert v.bound != 0.0
    assert v.bound >= (pe[-1] - pe[0]) * eta_regen - 1e-9
    assert v.energy_iehec >= v.bound
    assert v.balance < 1e-4
    assert v.energy_iehec < sol.thesis.energy_iehec


def test_replayed_schedule_meets_the_target_on_the_full_crane_model(crane, tiny):
    """The written schedule replayed from scratch by the simulator reaches the tilt target."""
    ocp, sol = tiny
    replay = verify_schedule(crane, ocp.problem, sol.to_schedule(), ocp.x0, ocp.params, p_max=sol.relaxed_p_max)
    target = ocp.problem.targets[0]
    reached = float(np.interp(target.time, replay.result.t, replay.result["tilt.x"]))
    assert abs(reached - target.position) <= target.tolerance
    assert replay.energy_iehec == pytest.approx(sol.verification.energy_iehec, rel=1e-3)


def test_crane_figures_are_written(tiny, tmp_path):
    """Joint angles, energy breakdown with the bound, the crane at the target times, Fig. 7.7-7.9."""
    _, sol = tiny
    files = ocp_figures(sol, tmp_path)
    names = {f.stem for f in files}
    assert {"crane_joint_angles", "crane_energy_breakdown", "crane_poses_optimal", "modes_valves_speed"} <= names
    assert all(f.stat().st_size > 0 and f.with_suffix(".pdf").exists() for f in files)


def test_integer_optimum_equals_brute_force_on_the_crane(crane, tiny):
    """Every admissible mode sequence (<= 1 switch, connecting the tilt) re-solved with the same
    fixed-mode switching-time problem: the pipeline's integer optimum is the best of them.

    The rounding gives tilt x3 then lift (100.0 J on the slot grid); the switch search, as on the mass
    load's tiny problem, reaches the best sequence, lift for one slot then tilt (80.5 J), through the
    end-slot moves of :func:`~iehec_ocp.ocp.fixed_mode.neighbours`."""
    ocp, sol = tiny
    s = ocp.setup(log=lambda m: None)
    prob = tightened(s.problem, TOLERANCE_SHARE)
    red = optimiser_model(s.plant, s.topology, valve_dynamics=prob.valve_dynamics)  # the final model
    x0 = s.x0[red.metadata["kept_states"]]
    n, m = prob.n_slots, len(s.modes)
    energies, failed = {}, {}
    for seq in itertools.product(range(m), repeat=n):
        if sum(a != b for a, b in itertools.pairwise(seq)) > prob.max_switches:
            continue
        if "tilt" not in {s.modes[k].cylinder for k in seq}:
            continue
        res, _ = fixed_mode_solve(red, prob, s.modes, s.params, x0, np.array(seq), sol.relaxed)
        if not res.success:
            res, _ = fixed_mode_solve(red, prob, s.modes, s.params, x0, np.array(seq), sol.relaxed,
                                      ipopt_options={"mu_init": 1e-2})
        (energies if res.success else failed)[seq] = res.energy if res.success else res.status
    assert energies, f"no fixed-mode solve succeeded: {failed}"
    assert sol.integer.energy <= min(energies.values()) * (1 + 5e-3)


def test_tip_target_is_resolved_by_the_inverse_kinematics(crane, tmp_path):
    """A tip target (x, z) becomes one cylinder target per cylinder whose strokes put the tip there."""
    p = crane.params_with({"load.payload_mass": 250.0})
    x = crane.state_with_positions({"lift": 0.02, "tilt": 0.76}, p)
    tip = np.asarray(signal_function(crane, ("load.tip_x", "load.tip_y"), p)(x)).ravel()
    problem = _problem(tmp_path, f"""
[[targets]]
time = 0.4
tip_x_mm = {tip[0] * 1e3:.3f}
tip_z_mm = {tip[1] * 1e3:.3f}
tolerance_mm = 10.0
""")
    ocp = Ocp(crane, problem)
    by_cyl = {t.cylinder: t for t in ocp.problem.targets}
    assert by_cyl["lift"].position == pytest.approx(0.02, abs=1e-5)
    assert by_cyl["tilt"].position == pytest.approx(0.76, abs=1e-5)
    # the per-cylinder tolerances keep the tip within the 10 mm (first order)
    assert all(0 < t.tolerance < 10e-3 for t in by_cyl.values())
    start = cylinder_positions(crane, ocp.topology, ocp.x0, ocp.params)
    assert start["lift"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("x_mm, z_mm, words", [
    (8000.0, 0.0, "out of reach"),
    (5854.0, 0.0, "singular"),
    (3000.0, 500.0, "beyond its stroke"),
])
def test_unreachable_or_singular_tip_target_names_it(crane, tmp_path, x_mm, z_mm, words):
    """A tip target outside the reach, at a singular pose or beyond a stroke: a ProblemError naming
    the file, the target and the point, not a traceback."""
    problem = _problem(tmp_path, f"""
[[targets]]
time = 0.4
tip_x_mm = {x_mm}
tip_z_mm = {z_mm}
tolerance_mm = 10.0
""")
    with pytest.raises(ProblemError, match=rf"crane\.toml: \[\[targets\]\] #1: tip \({x_mm:g}, {z_mm:g}\) mm at "
                                           rf"0\.4 s cannot be reached: .*{words}"):
        Ocp(crane, problem)


def test_tip_target_on_a_load_without_tip_is_refused(tmp_path):
    """The mass load has no tip: a tip target names that."""
    mass = load_model(ROOT / "models" / "iehec_mass.toml").system
    path = tmp_path / "mass.toml"
    path.write_text(TINY.replace("MODEL", str(ROOT / "models" / "iehec_mass.toml")).replace("payload_kg = 250.0\n", "")
                    .replace("TARGETS", "[[targets]]\ntime = 0.4\ntip_x_mm = 3000.0\ntip_z_mm = 0.0\n"))
    with pytest.raises(ProblemError, match=r"\[\[targets\]\] #1: .*no tip"):
        Ocp(mass, load_problem(path))


def test_joint_limits_are_checked_at_the_initial_pose(crane, tmp_path):
    """A joint limit the initial pose violates is named (joint, range, the pose's angle)."""
    start = crane.initial_value("tilt.x")
    problem = _problem(tmp_path, TILT_TARGET.replace("POS", f"{start * 1e3 - 15.0:.3f}"),
                       "[constraints.joint_limits_deg]\nlift = [0.0, 80.0]\n")
    with pytest.raises(ProblemError, match=r"joint_limits_deg\] lift = \[0, 80\] deg: the initial pose has "
                                           r"crane\.theta1 = -25\.\d+ deg"):
        Ocp(crane, problem)


def test_tip_speed_limit_bounds_the_relaxed_trajectory(crane, tmp_path):
    """``tip_speed_max`` adds ``|J_tip qdot|^2`` rows: the relaxed optimum keeps the tip below it at
    every collocation point (the tip speed from the joint rates, differentiated tip outputs)."""
    start = crane.initial_value("tilt.x")
    limit = 0.2
    path = tmp_path / "speed.toml"
    text = TINY.replace("MODEL", str(CRANE)).replace("max_switches = 1", f"max_switches = 1\ntip_speed_max = {limit}")
    path.write_text(text.replace("TARGETS", TILT_TARGET.replace("POS", f"{start * 1e3 - 15.0:.3f}")))
    ocp = Ocp(crane, load_problem(path))
    nlp = ocp.relaxed_nlp()
    assert nlp.path.limit_names == ("tip.speed_sq",)
    s = ocp.setup(log=lambda m: None)
    res = nlp.solve(smooth_guess(s, nlp))
    assert res.success, res.status
    speed_sq = np.asarray(nlp.path.limits.map(res.x.shape[0])((res.x / nlp.path.nominal).T)).ravel()
    assert speed_sq.max() <= limit ** 2 * (1 + 1e-4)
    assert speed_sq.max() > 0.0  # the tip moves


def test_a_failed_correction_trial_keeps_the_uncorrected_schedule(tiny, monkeypatch):
    """A full-model correction trial that leaves the model's validity (measured on the crane comparison
    cycle: the lift boom driven 10.7 mm into its end stop) ends the correction with a log line naming
    it; the uncorrected verification is reported instead of an abort."""
    ocp, sol = tiny
    logs: list[str] = []
    s = ocp.setup(log=logs.append)
    missed = replace(sol.verification, targets_met=False)
    monkeypatch.setattr(pipeline, "verify_schedule", lambda *a, **k: missed)

    def trial_fails(*a, **k):
        raise SimulationError("lift left its stroke at t = 0.3 s")

    monkeypatch.setattr(pipeline, "correct_targets", trial_fails)
    ver, corr, omega = pipeline.verify_and_correct(s, sol.slot_modes, sol.integer, sol.relaxed_p_max)
    assert ver is missed and corr is None
    assert np.array_equal(omega, sol.integer.omega_ref)
    assert any("correction stopped" in m and "left its stroke" in m for m in logs)


def test_settled_start_holds_the_crane_at_rest(crane, tmp_path):
    """``[problem] settled = true``: the holding chambers (lift A, tilt B: gravity pushes the lift in and
    pulls the tilt out) hold the booms; the full model with closed valves stays at rest, where the
    model file's 20 bar start drops the jib onto its trapped oil (tilt_B.p below 3 bar within 20 ms)."""
    start = crane.initial_value("tilt.x")
    targets = TILT_TARGET.replace("POS", f"{start * 1e3 - 15.0:.3f}")
    plain = Ocp(crane, _problem(tmp_path, targets))
    settled = Ocp(crane, _problem(tmp_path, targets).with_(settled=True))
    changed = {crane.state_names[i] for i in np.flatnonzero(settled.x0 != plain.x0)}
    assert changed == {"lift_A.p", "tilt_B.p"}
    assert settled.x0[crane.state("lift_A.p")] > plain.x0[crane.state("lift_A.p")]
    closed = {n: 0.0 for n in crane.input_names if n.endswith(".U_in")}
    closed[f"{plain.topology.pump}.omega_ref"] = 0.0
    sched = Schedule(np.array([0.0]), {n: np.array([v]) for n, v in closed.items()})
    runs = [Simulator(crane, rtol=1e-6, atol=1e-7, dt_out=1e-3).run(sched, 0.05, x0=o.x0, params=o.params)
            for o in (plain, settled)]
    assert runs[0]["tilt_B.p"].min() < 3e5
    assert np.abs(runs[1]["crane.omega1"]).max() < 1e-9 and np.abs(runs[1]["crane.omega2"]).max() < 1e-9
    assert np.ptp(runs[1]["tilt_B.p"]) < 1.0 and np.ptp(runs[1]["lift_A.p"]) < 1.0  # Pa


def test_the_verification_checks_stroke_margin_joint_limits_and_tip_speed(crane, tmp_path):
    """A crane held at rest from the settled start (valves closed, pump stopped) with a tilt target at
    0.4 s: the tilt stands on its extended end, so it breaks a 2 mm stroke margin by 2 mm; a joint limit
    0.01 rad above the lift's angle is broken by 0.01 rad; the tip does not move, so its speed keeps the
    whole limit."""
    start = crane.initial_value("tilt.x")
    targets = TILT_TARGET.replace("POS", f"{start * 1e3 - 15.0:.3f}")
    base = Ocp(crane, _problem(tmp_path, targets).with_(settled=True))
    theta1 = float(base.x0[crane.state("crane.theta1")])
    problem = base.problem.with_(stroke_margin=2e-3, tip_speed_max=0.5, joint_limits={"lift": (theta1 + 0.01, 1.5)})
    closed = {n: 0.0 for n in crane.input_names if n.endswith(".U_in")}
    closed[f"{base.topology.pump}.omega_ref"] = 0.0
    sched = Schedule(np.array([0.0]), {n: np.array([v]) for n, v in closed.items()})
    ver = verify_schedule(crane, problem, sched, base.x0, base.params, p_max=230e5)
    assert ver.violations["stroke margin"] == pytest.approx(2e-3, abs=1e-6)
    assert ver.violations["joint limits"] == pytest.approx(0.01, abs=1e-6)
    assert ver.violations["tip speed"] == 0.0
    slacks = path_limit_slacks(ver.result, crane, problem)
    assert slacks["tip speed"] == pytest.approx(0.5, abs=1e-6)
    assert not ver.feasible


def test_the_tip_speed_back_off_keeps_the_limit_on_the_full_model(crane):
    """The tiny crane problem with ``tip_speed_max = 0.25`` m/s: the optimiser's rows hold it at the
    collocation points, but the full model runs faster (about 0.32 m/s); the back-off lowers the rows until
    the replay keeps the limit, at a higher energy than without a limit."""
    problem = load_problem(ROOT / "design" / "ocp_crane_tiny.toml").with_(tip_speed_max=0.25)
    lines: list[str] = []
    sol = Ocp(crane, problem, gains=load_gains(problem.gains)).solve(log=lines.append)
    r = sol.verification.result
    speed = np.hypot(np.diff(r["load.tip_x"]), np.diff(r["load.tip_y"])) / np.diff(r.t)
    assert any("tip-speed back-off" in m for m in lines)
    assert speed.max() <= 0.25 and sol.verification.feasible and sol.verification.targets_met
    assert sol.verification.energy_iehec >= sol.verification.bound
