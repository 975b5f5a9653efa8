"""Energy-optimal switching OCP (issue 6) on tiny problems.

The tiny problem (``design/ocp_tiny.toml``): 6 slots of 100 ms, modes none /
lift / tilt, lift out 30 mm and tilt in 15 mm by 0.6 s, at most one switch.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from iehec_ocp.apps.optimize_cli import optimize_command
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.ocp.problem import ProblemError, load_problem
from iehec_ocp.ocp.collocation import radau_matrices
from iehec_ocp.ocp.fixed_mode import TOLERANCE_SHARE, fixed_mode_solve, tightened
from iehec_ocp.ocp.models import optimiser_model
from iehec_ocp.ocp.modes import build_modes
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
    C, B = radau_matrices(3)
    assert B.sum() == pytest.approx(1.0)
    tau = np.array([0.0, 0.15505102572168222, 0.6449489742783179, 1.0])
    # derivative of tau^2 at the collocation points
    assert np.allclose((tau ** 2) @ C, 2 * tau[1:])


def test_problem_file_errors_name_file_key_value(tmp_path):
    p = _write(tmp_path, BASE.replace("POS", "30.0") + "[solver]\nhesian = 'exact'\n")
    with pytest.raises(ProblemError, match=r"p\.toml.*\[solver\].*'hesian'.*did you mean 'hessian'"):
        load_problem(p)
    p = _write(tmp_path, BASE.replace("POS", "30.0").replace("slot = 0.1", "slot = -0.1"))
    with pytest.raises(ProblemError, match=r"\[problem\] slot = -0.1 must be > 0"):
        load_problem(p)
    p = _write(tmp_path, BASE.replace("POS", "30.0").replace("time = 0.6", "time = 0.55"))
    with pytest.raises(ProblemError, match="not a multiple of slot"):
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
    switching-time problem: the pipeline's integer optimum is the best of them."""
    modes = build_modes(topology, tiny_problem.valves)
    red = optimiser_model(plant, topology, valve_dynamics=tiny_problem.valve_dynamics)  # the final model
    x0 = plant.x0[red.metadata["kept_states"]]
    tight = tightened(tiny_problem, TOLERANCE_SHARE)
    n, m = tiny_problem.n_slots, len(modes)
    need = {t.cylinder for t in tiny_problem.targets}
    best, evaluated = math.inf, 0
    for seq in itertools.product(range(m), repeat=n):
        if sum(a != b for a, b in itertools.pairwise(seq)) > tiny_problem.max_switches:
            continue
        # a sequence that never connects a cylinder with a target cannot move it: not admissible
        if not need <= {modes[k].cylinder for k in seq}:
            continue
        res, _ = fixed_mode_solve(red, tight, modes, tiny_problem.params and plant.params_with(tiny_problem.params)
                                  or plant.p0, x0, np.array(seq), tiny.relaxed)
        evaluated += 1
        if res.success:
            best = min(best, res.energy)
    assert evaluated == 10
    assert tiny.integer.energy <= best * (1 + 5e-3)


def test_cli_writes_a_replayable_schedule(tmp_path, capsys, plant):
    out = tmp_path / "ocp"
    code = optimize_command(str(TINY), str(out), quick=True)
    text = capsys.readouterr().out
    assert code == 0, text
    assert "relaxed optimum" in text and "thesis schedule" in text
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
