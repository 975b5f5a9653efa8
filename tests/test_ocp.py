"""Energy-optimal switching OCP (issue 6) on tiny problems.

The tiny problem (``design/ocp_tiny.toml``): 6 slots of 100 ms, modes none /
lift / tilt, lift out 30 mm and tilt in 15 mm by 0.6 s, at most one switch.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.apps.optimize_cli import optimize_command
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.ocp.collocation import Collocation, radau_matrices
from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE, fixed_mode_solve, neighbours, tightened
from iehec_ocp.ocp.models import optimiser_model
from iehec_ocp.ocp.modes import build_modes
from iehec_ocp.ocp.ocp import Ocp, initial_state, transcription_for
from iehec_ocp.ocp.pipeline import verify_and_correct
from iehec_ocp.ocp.problem import ProblemError, load_problem
from iehec_ocp.ocp.shooting import MultipleShooting
from iehec_ocp.ocp.signals import cylinder_positions
from iehec_ocp.ocp.solve import solve_problem
from iehec_ocp.ocp.verification import verify_schedule

from .conftest import ROOT

TINY = ROOT / "design" / "ocp_tiny.toml"


@pytest.fixture(scope="module")
def tiny_problem():
    return load_problem(TINY)


@pytest.fixture(scope="module")
def tiny(tiny_problem):
    return solve_problem(tiny_problem, log=lambda m: None)


def _write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text.replace("MODEL", str(ROOT / "models" / "iehec_mass.toml")))
    return path


BASE = """
[problem]
model = "MODEL"
horizon = 0.6
slot = 0.1
[[targets]]
cylinder = "lift"
time = 0.6
position_mm = POS
tolerance_mm = 3.0
"""


def test_radau_matrices_integrate_polynomials():
    """``casadi.collocation_coeff`` gives the Radau IIA matrices the hand-written Lagrange basis gave."""
    C, B = radau_matrices(3)
    assert B.sum() == pytest.approx(1.0)
    tau = np.array([0.0, 0.15505102572168222, 0.6449489742783179, 1.0])
    # derivative of tau^2 at the collocation points
    assert np.allclose((tau ** 2) @ C, 2 * tau[1:])


def test_problem_file_errors_name_file_key_value(tmp_path):
    p = _write(tmp_path, BASE.replace("POS", "30.0") + "[solver]\nhesian = 'exact'\n")
    with pytest.raises(ProblemError, match=r"p\.toml: \[solver\] hesian = 'exact': unknown key "
                                           r"\(did you mean 'hessian'\?\)"):
        load_problem(p)
    p = _write(tmp_path, BASE.replace("POS", "30.0").replace("slot = 0.1", "slot = -0.1"))
    with pytest.raises(ProblemError, match=r"\[problem\] slot = -0.1: out of range; allowed: > 0"):
        load_problem(p)
    p = _write(tmp_path, BASE.replace("POS", "30.0").replace("time = 0.6", "time = 0.55"))
    with pytest.raises(ProblemError, match=r"\[\[targets\]\] #1 time = 0.55: not a multiple of slot"):
        load_problem(p)
    with pytest.raises(ProblemError, match="cannot read"):
        load_problem(tmp_path / "missing.toml")


@pytest.mark.parametrize("pos, horizon, message", [
    ("600.0", "0.6", "beyond the stroke"),       # target beyond the 530 mm stroke
    ("200.0", "0.6", "needs .* only"),          # 0.2 m in 0.6 s at <= 0.15 m/s
])
def test_infeasible_problem_gives_documented_error(tmp_path, capsys, pos, horizon, message):
    p = _write(tmp_path, BASE.replace("POS", pos).replace("horizon = 0.6", f"horizon = {horizon}"))
    with pytest.raises(ProblemError, match=message):
        solve_problem(load_problem(p), log=lambda m: None)
    code = optimize_command(str(p), str(tmp_path / "out"))
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and "infeasible" in err and "Traceback" not in err


def test_mode_weights_coincide_with_relaxed_valve_commands(plant, topology):
    """Outer convexification on this circuit equals relaxing the valve commands (documented)."""
    red = optimiser_model(plant, topology)
    modes = build_modes(topology, "two")
    x = red.x0.copy()
    x[red.state("line1.p")] = 60e5
    x[red.state("lift_A.p")] = 40e5
    w = np.array([0.2, 0.5, 0.3])
    conv = sum(wm * np.asarray(red.f(x, red.inputs_with({"iehec.omega_ref": 100.0, **m.commands}), red.p0)).ravel()
               for wm, m in zip(w, modes, strict=True))
    mixed = {k: sum(wm * m.commands[k] for wm, m in zip(w, modes, strict=True)) for k in modes[0].commands}
    rel = np.asarray(red.f(x, red.inputs_with({"iehec.omega_ref": 100.0, **mixed}), red.p0)).ravel()
    assert np.allclose(conv, rel, rtol=1e-9, atol=1e-6 * np.abs(rel).max())


def test_relaxed_below_integer_below_thesis_above_bound(tiny):
    assert tiny.relaxed.success and tiny.integer.success
    # relaxed optimum <= integer on the same grid (same optimiser model)
    assert tiny.relaxed.energy <= tiny.grid.energy * (1 + 1e-6) or not tiny.grid.success
    # the verified integer schedule is better than the thesis schedule on the same cycle
    assert tiny.verification.energy_iehec < tiny.thesis.energy_iehec
    # and never below the physical bound of its motion
    assert tiny.integer.energy >= tiny.verification.bound
    assert tiny.verification.energy_iehec >= tiny.verification.bound
    # the epigraph is exact at the optimum (the slack equals the 0.90/0.86 rule)
    assert tiny.integer.energy == pytest.approx(tiny.integer.energy_exact, rel=1e-3)


def test_dwell_time_and_switch_budget_hold(tiny, tiny_problem):
    sched = tiny.to_schedule()
    assert sched.times[-1] == pytest.approx(tiny_problem.horizon)  # closing row: replay covers the horizon
    names = [n for n in sched.values if n.endswith(".U_in")]
    inside = sched.times < tiny_problem.horizon - 1e-9
    rows = np.column_stack([sched.values[n][inside] for n in names])
    sched = Schedule(sched.times[inside], {n: sched.values[n][inside] for n in names})
    change = [0] + [k for k in range(1, len(sched.times)) if not np.array_equal(rows[k], rows[k - 1])]
    starts = sched.times[change]
    runs = np.diff(np.append(starts, tiny_problem.horizon))
    assert np.all(runs[:-1] >= tiny_problem.min_dwell - 1e-9)
    assert len(change) - 1 <= tiny_problem.max_switches


def test_replayed_schedule_meets_targets_and_constraints(tiny, tiny_problem, plant, tmp_path):
    path = tiny.to_schedule().to_csv(tmp_path / "schedule.csv")
    sched = Schedule.from_csv(path)
    ver = verify_schedule(plant, tiny_problem, sched, plant.x0, plant.p0, p_max=tiny.relaxed_p_max)
    for t in tiny_problem.targets:
        assert abs(ver.target_errors[f"{t.cylinder}@{t.time:g}s"]) <= t.tolerance
    assert ver.max_pressure <= tiny.relaxed_p_max
    assert ver.min_pressure >= tiny_problem.p_min
    assert ver.max_speed <= tiny_problem.v_max
    assert ver.relief_volume < 1e-9
    assert ver.energy_iehec == pytest.approx(tiny.verification.energy_iehec, rel=1e-3)


def test_integer_optimum_equals_brute_force(tiny, tiny_problem, plant, topology):
    """Every admissible mode sequence (<= 1 switch, dwell) re-solved with the same fixed-mode
    switching-time problem: the pipeline's integer optimum is the best of them.  Every one of them is
    feasible (switching times let a one-slot run stretch), so a solve that fails (also after one retry
    with another barrier start) fails the test."""
    modes = build_modes(topology, tiny_problem.valves)
    red = optimiser_model(plant, topology, valve_dynamics=tiny_problem.valve_dynamics)  # the final model
    x0 = plant.x0[red.metadata["kept_states"]]
    tight = tightened(tiny_problem, TOLERANCE_SHARE)
    params = plant.params_with(tiny_problem.params)
    n, m = tiny_problem.n_slots, len(modes)
    need = {t.cylinder for t in tiny_problem.targets}
    energies, failed = {}, {}
    for seq in itertools.product(range(m), repeat=n):
        if sum(a != b for a, b in itertools.pairwise(seq)) > tiny_problem.max_switches:
            continue
        # a sequence that never connects a cylinder with a target cannot move it: not admissible
        if not need <= {modes[k].cylinder for k in seq}:
            continue
        res, _ = fixed_mode_solve(red, tight, modes, params, x0, np.array(seq), tiny.relaxed)
        if not res.success:  # measured: (tilt x4, lift x2) needs 320 iterations from mu = 1e-3, 46 from 1e-2
            res, _ = fixed_mode_solve(red, tight, modes, params, x0, np.array(seq), tiny.relaxed,
                                      ipopt_options={"mu_init": 1e-2})
        if res.success:
            energies[seq] = res.energy
        else:
            failed[seq] = res.status
    assert len(energies) + len(failed) == 10
    assert not failed, f"fixed-mode solves failed: {failed}"
    assert tiny.integer.energy <= min(energies.values()) * (1 + 5e-3)


def test_cli_writes_a_replayable_schedule(tmp_path, capfd, plant):
    out = tmp_path / "ocp"
    code = optimize_command(str(TINY), str(out), quick=True)
    text = capfd.readouterr().out  # file-descriptor level: IPOPT writes from C, worker processes too
    assert code == 0, text
    assert "relaxed optimum" in text and "thesis schedule" in text
    assert "inf_pr" not in text, "IPOPT's iteration log is shown only with --verbose"
    for name in ("schedule.csv", "thesis_schedule.csv", "result.txt", "summary.json", "verification.csv"):
        assert (out / name).is_file()
    assert len(list((out / "figures").glob("*.png"))) == 2
    sched = Schedule.from_csv(out / "schedule.csv")
    assert set(sched.values) == {"iehec.omega_ref", *[n for n in plant.input_names if n.endswith(".U_in")]}
    # `iehec-ocp simulate --schedule` replays it: same IEHEC energy as the verification
    import json

    from iehec_ocp.apps.cli import main

    rep = tmp_path / "replay"
    assert main(["simulate", str(ROOT / "models" / "iehec_mass.toml"), "--schedule", str(out / "schedule.csv"),
                 "--out", str(rep), "--no-figures", "--quiet"]) == 0
    e = {tuple(r.split(",")[:2]): float(r.split(",")[2]) for r in (rep / "energy.csv").read_text().splitlines()[1:]}
    summary = json.loads((out / "summary.json").read_text())
    assert e[("electric", "iehec")] == pytest.approx(summary["verified_energy_J"], rel=2e-3)


def test_solver_infeasibility_names_the_constraint(tmp_path, capsys):
    """Feasible by the pre-checks, infeasible for IPOPT: every pressure >= 30 bar while the
    circuit starts at the 20 bar charge pressure."""
    text = BASE.replace("POS", "20.0") + "[constraints]\np_min_bar = 30.0\n[solver]\nmax_iter = 60\n"
    p = _write(tmp_path, text)
    code = optimize_command(str(p), str(tmp_path / "out"), quick=True)
    err = capsys.readouterr().err
    assert code == 3, err
    assert err.startswith("error: ") and "relaxed problem not solved" in err and "Traceback" not in err


def _changed_model(tmp_path, replacements: dict[str, str]):
    text = (ROOT / "models" / "iehec_mass.toml").read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "iehec_changed.toml"
    path.write_text(text)
    return load_model(path).system


@pytest.mark.parametrize("transcription", [Collocation(3, 2), MultipleShooting()], ids=["collocation", "shooting"])
@pytest.mark.parametrize("fixed_modes", [None, (1, 1, 1, 2, 2, 2)], ids=["relaxed", "fixed"])
def test_parameter_override_equals_a_changed_plant(tmp_path, tiny_problem, plant, fixed_modes, transcription):
    """``[params]`` overrides of the efficiency, the speed limit and the displacement give the NLP of
    the plant whose model file has those values: same bounds, same objective and constraints at one
    primal point (to 1e-9 relative)."""
    changed = _changed_model(tmp_path, {"n_max_rpm = 3000.0": "n_max_rpm = 2500.0",
                                        "eta_pump = 0.90 ": "eta_pump = 0.80 ",
                                        "displacement_cm3 = 28.0": "displacement_cm3 = 31.0"})
    overrides = {"iehec.n_max": 2500.0 * 2 * math.pi / 60, "iehec.eta_pump": 0.80,
                 "iehec.displacement": 31.0e-6}
    by_params = Ocp(plant, replace(tiny_problem, params=overrides), transcription=transcription)
    by_file = Ocp(changed, tiny_problem, transcription=transcription)
    assert by_params.topology.n_max == pytest.approx(by_file.topology.n_max, rel=1e-12)
    nlps = []
    for ocp in (by_params, by_file):
        s = ocp.setup(log=lambda m: None)
        nlps.append(s.transcription.build(s.model, s.tight, s.modes, s.params, s.x0_model, fixed_modes=fixed_modes))
    a, b = nlps
    # the bounds carry n_max (speed bound, omega_ref scaling) and the relief margin
    for name in ("lbx", "ubx", "lbg", "ubg"):
        va, vb = getattr(a, name), getattr(b, name)
        assert np.array_equal(np.isinf(va), np.isinf(vb)), name
        fin = np.isfinite(va)
        assert np.allclose(va[fin], vb[fin], rtol=1e-9, atol=0.0), name
    # objective and constraints (the 0.90 -> 0.80 rule and the displacement in P_h: epigraph rows) at one
    # primal point
    t = np.linspace(0.0, tiny_problem.horizon, 13)
    x = np.tile(a.x0, (t.size, 1))
    x[:, a.model.state("line1.p")] = np.linspace(20e5, 80e5, t.size)
    x[:, a.model.state("iehec.omega")] = np.linspace(0.0, 150.0, t.size)
    z = a.guess(t, x, np.full(a.N, 150.0))
    fa, ga = (np.asarray(v).ravel() for v in ca.Function("fg", [a.nlp["x"]], [a.nlp["f"], a.nlp["g"]])(z))
    fb, gb = (np.asarray(v).ravel() for v in ca.Function("fg", [b.nlp["x"]], [b.nlp["f"], b.nlp["g"]])(z))
    assert fa == pytest.approx(fb, rel=1e-9)
    assert np.allclose(ga, gb, rtol=1e-9, atol=1e-9 * np.abs(gb).max())
    # and they differ from the unchanged plant's (the test sees the parameters)
    base = Ocp(plant, tiny_problem, transcription=transcription).setup(log=lambda m: None)
    c = base.transcription.build(base.model, base.tight, base.modes, base.params, base.x0_model,
                                 fixed_modes=fixed_modes)
    gc = np.asarray(ca.Function("g", [c.nlp["x"]], [c.nlp["g"]])(z)).ravel()
    assert not np.allclose(gc, ga, rtol=1e-3, atol=0.0)
    assert not np.allclose(c.ubx[np.isfinite(c.ubx)], a.ubx[np.isfinite(a.ubx)], rtol=1e-3, atol=0.0)


CRANE_PROBLEM = """
[problem]
name = "crane_tiny"
model = "MODEL"
horizon = 0.4
slot = 0.1
[constraints]
max_switches = 1
[solver]
elements_per_slot = 1
max_iter = 200
[[targets]]
cylinder = "tilt"
time = 0.4
position_mm = POS
tolerance_mm = 4.0
"""


def test_crane_plant_builds_and_solves_a_tiny_problem(tmp_path):
    """On the crane the piston positions and speeds are outputs of the joint states: the OCP bounds
    them by constraint rows and reaches a tilt target, verified on the full crane model."""
    crane = load_model(ROOT / "models" / "iehec_crane.toml").system
    assert "tilt.x" not in crane.state_index
    start = crane.initial_value("tilt.x")
    path = tmp_path / "crane.toml"
    path.write_text(CRANE_PROBLEM.replace("MODEL", str(ROOT / "models" / "iehec_crane.toml"))
                    .replace("POS", f"{start * 1e3 - 15.0:.3f}"))
    problem = load_problem(path)
    ocp = Ocp(crane, problem)
    nlp = ocp.relaxed_nlp()
    assert nlp.path.output_names == ("lift.v", "tilt.v")
    assert [tp.state for tp in nlp.path.targets] == [None]
    # an [initial] position of a cylinder whose position is an output places it (joint angle) at rest
    x = initial_state(crane, replace(problem, initial={"lift.x": 0.1}), ocp.params)
    assert cylinder_positions(crane, ocp.topology, x, ocp.params)["lift"] == pytest.approx(0.1, abs=1e-9)
    sol = ocp.solve(log=lambda m: None)
    assert sol.relaxed.success and sol.integer.success
    assert sol.verification.feasible, sol.table()
    assert sol.verification.energy_iehec < sol.thesis.energy_iehec


def test_shooting_and_collocation_agree_on_the_tiny_problem(tiny, tiny_problem, plant):
    """Multiple shooting (CVODES) and Radau collocation on the same convexified model: the relaxed
    optimum, and the switching-time solution of the pipeline's mode sequence verified (and corrected)
    on the full model, agree within 1 %.  Shooting starts from the collocation solutions, so both
    find the same local optimum (its own warm starts take minutes, ``benchmarks/bench_ocp.py
    --shooting``)."""
    shooting = MultipleShooting()
    s = Ocp(plant, tiny_problem, transcription=shooting).setup(log=lambda m: None)
    nlp = shooting.build(s.model, s.tight, s.modes, s.params, s.x0_model)
    rel = tiny.relaxed
    relaxed = nlp.solve(nlp.guess(rel.t, rel.x, rel.omega_ref, weights=rel.weights))
    assert relaxed.success, relaxed.status
    assert relaxed.energy == pytest.approx(rel.energy, rel=0.01)
    assert relaxed.energy == pytest.approx(relaxed.energy_exact, rel=1e-3)  # the smoothing is negligible
    verified, energy = {}, {}
    for name, tr in (("collocation", Collocation.from_problem(tiny_problem)), ("shooting", shooting)):
        s.transcription = tr
        if name == "collocation":  # from a simulation of the slot-grid solution, as the pipeline does
            res, fnlp = s.fixed_mode(s.model, s.x0_model, tiny.slot_modes, tiny.grid)
        else:  # from the collocation's switching-time solution itself
            res, fnlp = s.fixed_mode(s.model, s.x0_model, tiny.slot_modes, res, simulate_guess=False)
        assert res.success, (name, res.status)
        ver, _, _ = verify_and_correct(s, tiny.slot_modes, res, fnlp.p_max)
        assert ver.feasible, name
        verified[name], energy[name] = ver.energy_iehec, res.energy
    assert energy["shooting"] == pytest.approx(energy["collocation"], rel=0.01)
    assert verified["shooting"] == pytest.approx(verified["collocation"], rel=0.01)


def test_transcriptions_are_chosen_by_name(tiny_problem):
    assert transcription_for(tiny_problem) == Collocation(tiny_problem.degree, tiny_problem.elements_per_slot)
    assert isinstance(transcription_for(tiny_problem, "shooting"), MultipleShooting)
    assert Ocp.__init__.__kwdefaults__["transcription"] is None  # default: the problem's collocation
    with pytest.raises(ProblemError, match=r"transcription = 'pseudospectral'.*collocation.*shooting"):
        transcription_for(tiny_problem, "pseudospectral")
    with pytest.raises(ValueError, match="integrator 'euler'"):
        MultipleShooting(integrator="euler")


def test_problem_file_selects_the_transcription(tmp_path):
    """``[solver] transcription`` picks the strategy; a wrong name is refused with the allowed ones."""
    text = (ROOT / "design" / "ocp_tiny.toml").read_text().replace("../models/", str(ROOT / "models") + "/")
    assert isinstance(transcription_for(load_problem(_write_problem(tmp_path, text))), Collocation)
    shoot = text.replace("[solver]", '[solver]\ntranscription = "shooting"', 1)
    assert isinstance(transcription_for(load_problem(_write_problem(tmp_path, shoot))), MultipleShooting)
    bad = text.replace("[solver]", '[solver]\ntranscription = "shoting"', 1)
    with pytest.raises(ProblemError, match=r"\[solver\] transcription.*shoting.*collocation"):
        load_problem(_write_problem(tmp_path, bad))


def _write_problem(folder, text):
    path = folder / "problem.toml"
    path.write_text(text)
    return path


def test_neighbours_add_a_switch_only_at_the_ends_of_the_horizon():
    """The switch search's moves: a switch moved by one slot, two runs swapped, and (given the number of
    modes) the first or last slot given another mode, the one move that adds a switch."""
    flat = np.array([2, 2, 2, 2])
    assert neighbours(flat) == []
    assert {tuple(c) for c in neighbours(flat, 3)} == {(0, 2, 2, 2), (1, 2, 2, 2), (2, 2, 2, 0), (2, 2, 2, 1)}
    two = {tuple(c) for c in neighbours(np.array([1, 1, 2, 2]), 3)}
    assert {(1, 2, 2, 2), (1, 1, 1, 2), (2, 2, 1, 1)} <= two  # moved either way, runs swapped
    assert {(0, 1, 2, 2), (2, 1, 2, 2), (1, 1, 2, 0), (1, 1, 2, 1)} <= two  # end slots
    assert len(two) == 7


def test_a_dynamics_failure_names_the_state_and_time_of_the_largest_defect(tiny, tiny_problem, plant):
    """A solve that fails on its collocation equations says where: the relaxed optimum with one collocation
    value of ``lift.x`` moved by 2 mm gives the largest defect in that state, inside that element."""
    nlp = Ocp(plant, tiny_problem).relaxed_nlp()
    x = tiny.relaxed.primal.copy()
    st, k = nlp.model.state("lift.x"), 3
    x[k * nlp.model.nx + st] += 2e-3 / nlp.nom[st]  # first collocation point of element 3 (0.15 .. 0.2 s)
    res = nlp.unpack(x, {"return_status": "test"}, 0.0)
    sentence = nlp.worst_violation(res)
    assert "largest in lift.x at t = " in sentence, sentence
    t = float(sentence.split("largest in lift.x at t = ")[1].split(" s")[0])
    h = tiny_problem.slot / tiny_problem.elements_per_slot
    assert k * h < t <= (k + 1) * h + 1e-9
