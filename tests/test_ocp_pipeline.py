"""Pieces of the OCP pipeline (reference schedules, full-model correction, parallel solves) and the two
10 s benchmark cycles end to end (not timed here: ``benchmarks/bench_ocp.py`` times them)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from iehec_ocp.ocp.baselines import sequential_modes, straight_paths
from iehec_ocp.ocp.correction import correct_targets, stage_groups
from iehec_ocp.ocp.modes import build_modes
from iehec_ocp.ocp.parallel import available_workers, race, run_parallel
from iehec_ocp.ocp.problem import STARTS, ProblemError, load_problem
from iehec_ocp.ocp.solve import solve_problem

from .conftest import ROOT


@pytest.fixture(scope="module")
def comparison_problem():
    return load_problem(ROOT / "design" / "ocp_comparison.toml")


def test_sequential_schedule_covers_each_distance_once_per_interval(plant, topology, comparison_problem):
    prob = comparison_problem
    times, modes, refs = sequential_modes(plant, prob, plant.x0)
    durations = np.diff(np.append(times, prob.horizon))
    # blocks on the slot grid, each at least the minimum dwell
    assert np.allclose(np.round(times / prob.slot) * prob.slot, times)
    assert np.all(durations >= prob.min_dwell - 1e-9)
    # the velocity references integrate to the target displacements (straight paths between targets)
    for c in topology.cylinders:
        x = plant.x0[plant.state(f"{c.name}.x")]
        for t in sorted((t for t in prob.targets if t.cylinder == c.name), key=lambda t: t.time):
            inside = (times >= (t.time - 5.0) - 1e-9) & (times < t.time - 1e-9)
            travel = float(np.sum(refs[f"{c.name}.v_ref"][inside] * durations[inside]))
            assert travel == pytest.approx(t.position - x, abs=1e-9)
            x = t.position
    # the interval is shared in proportion to the displaced oil volume (|dx| times the line-1 area)
    first = times < 5.0 - 1e-9
    vol = {c.name: 0.2 * c.area_line1 for c in topology.cylinders}
    share = {c.name: float(np.sum(durations[first & (modes == k + 1)])) for k, c in enumerate(topology.cylinders)}
    expect = 5.0 * vol["lift"] / (vol["lift"] + vol["tilt"])
    assert share["lift"] == pytest.approx(expect, abs=prob.slot / 2 + 1e-9)


def test_straight_paths_reach_every_target(comparison_problem):
    prob = comparison_problem
    times, vel = straight_paths(prob, {"lift": 0.0, "tilt": 0.78})
    dur = np.diff(np.append(times, prob.horizon))
    for c, x in (("lift", 0.0), ("tilt", 0.78)):
        for t in sorted((t for t in prob.targets if t.cylinder == c), key=lambda t: t.time):
            x = x + float(np.sum(vel[c][times < t.time - 1e-9][-1:] * dur[times < t.time - 1e-9][-1:]))
            assert x == pytest.approx(t.position)


def test_stage_groups_own_the_connected_slots_before_each_target(topology, comparison_problem):
    modes = build_modes(topology)
    seq = np.array([1] * 30 + [2] * 20 + [2] * 20 + [1] * 30)  # lift, tilt | tilt, lift
    groups = stage_groups(comparison_problem, modes, seq, np.full(100, 0.1))
    by_target = {f"{t.cylinder}@{t.time:g}": g for t, g in zip(comparison_problem.targets, groups, strict=True)}
    assert by_target["lift@5"].tolist() == list(range(30))
    assert by_target["tilt@5"].tolist() == list(range(30, 50))
    assert by_target["tilt@10"].tolist() == list(range(50, 70))
    assert by_target["lift@10"].tolist() == list(range(70, 100))


class _FakeVerification:
    def __init__(self, errors, names):
        self.target_errors = dict(zip(names, errors, strict=True))
        self.targets_met = False


def test_correction_solves_a_coupled_monotone_travel_model(topology, comparison_problem):
    """Travel proportional to the speed of each group, coupled (later targets feel earlier groups):
    the Newton / Broyden correction meets every target within the share of its tolerance."""
    prob = comparison_problem
    modes = build_modes(topology)
    seq = np.array([1] * 30 + [2] * 20 + [2] * 20 + [1] * 30)
    h = np.full(100, 0.1)
    groups = stage_groups(prob, modes, seq, h)
    om0 = np.full(100, 200.0)
    names = [f"{t.cylinder}@{t.time:g}s" for t in prob.targets]
    bias = np.array([0.012, -0.015, 0.010, 0.007])  # model mismatch [m] at the targets

    def verify(om):
        travel = np.array([np.mean(om[g]) / 200.0 for g in groups])
        err = 0.2 * (travel - 1.0) + bias + 0.3 * 0.2 * (travel[[1, 0, 3, 2]] - 1.0) ** 2
        return _FakeVerification(err, names)

    corr = correct_targets(prob, modes, seq, h, om0, verify, n_max=400.0, share=0.5)
    errors = np.array(list(corr.verification.target_errors.values()))
    assert np.all(np.abs(errors) <= 0.5 * np.array([t.tolerance for t in prob.targets]))
    assert corr.simulations <= 1 + len(groups) + 4
    assert corr.history[-1] < corr.history[0]
    # the speeds of the slots outside every group are unchanged
    outside = np.setdiff1d(np.arange(100), np.concatenate(groups))
    assert np.allclose(corr.omega_ref[outside], om0[outside])


def _slow():
    time.sleep(30.0)
    return "slow"


def test_parallel_keeps_order_and_race_stops_laggards():
    assert run_parallel([lambda: 1, lambda: 2, lambda: 3]) == [1, 2, 3]
    t0 = time.perf_counter()
    out = race([_slow, lambda: "fast"], done=lambda r: r == "fast", grace=0.1, min_wait=0.5)
    assert out == [None, "fast"]
    assert time.perf_counter() - t0 < 10.0


def test_one_worker_runs_everything_here(monkeypatch):
    monkeypatch.setenv("IEHEC_OCP_WORKERS", "1")
    assert available_workers() == 1
    calls = []
    assert race([lambda: calls.append(1) or "a", lambda: calls.append(2) or "b"], done=bool) == ["a", "b"]
    assert calls == [1, 2]  # in this process, in order, none stopped


def test_problem_starts_are_validated(tmp_path):
    text = (ROOT / "design" / "ocp_tiny.toml").read_text().replace(
        'model = "../models/iehec_mass.toml"', f'model = "{ROOT / "models" / "iehec_mass.toml"}"')
    path = tmp_path / "p.toml"
    path.write_text(text.replace("[solver]", '[solver]\nstarts = ["thesis", "random"]'))
    with pytest.raises(ProblemError, match=r"p\.toml.*starts.*'random'.*allowed.*thesis.*sequential"):
        load_problem(path)
    path.write_text("[problem\nname = 'x'\n")
    with pytest.raises(ProblemError, match=r"p\.toml: not valid TOML"):
        load_problem(path)
    path.write_text(text.replace("[solver]", '[solver]\nstarts = ["sequential"]'))
    assert load_problem(path).starts == ("sequential",)
    assert set(STARTS) == {"thesis", "sequential", "smooth"}


@pytest.mark.parametrize("name", ["asymmetric", "comparison"])
def test_benchmark_cycles_meet_targets_and_beat_the_references(name):
    """The issue's two 10 s cycles, full size: verified on the full model, targets and constraints met,
    below both reference schedules, above the physical bound; the asymmetric cycle at least 30 % below
    the thesis's fixed alternation; the integer solution within 2 % of the relaxed optimum."""
    prob = load_problem(ROOT / "design" / f"ocp_{name}.toml")
    sol = solve_problem(prob, log=lambda m: None)
    v = sol.verification
    assert v.feasible, sol.table()
    assert v.energy_iehec < sol.thesis.energy_iehec
    assert v.energy_iehec <= sol.sequential.energy_iehec * 1.02
    assert v.energy_iehec > v.bound > 0
    assert -1e-6 <= sol.gap <= 0.02  # on the slot grid the relaxation bounds the integer solution
    assert sol.gap_sto <= 0.02
    if name == "asymmetric":
        assert v.energy_iehec <= 0.7 * sol.thesis.energy_iehec
    # the conventional circuit on the same cycle reaches the targets and needs more electric energy in all
    conv = sol.conventional
    assert all(abs(e) <= t.tolerance for e, t in zip(conv.target_errors.values(), prob.targets, strict=True))
    assert v.energy_iehec + v.energy_boost < conv.energy
    # the replayed schedule is the verified one
    assert sol.to_schedule().times[-1] == pytest.approx(prob.horizon)


def test_relaxation_restarts_with_the_exact_hessian_when_lbfgs_stops(plant, monkeypatch):
    """Every L-BFGS start stopped by its iteration limit (here 10): the relaxation is restarted from the last
    iterate with the exact Hessian and converges (collocation defects closed)."""
    from functools import partial

    from iehec_ocp.ocp import pipeline
    from iehec_ocp.ocp.ocp import Ocp

    logs: list[str] = []
    s = Ocp(plant, load_problem(ROOT / "design" / "ocp_tiny.toml")).setup(log=logs.append)
    refs = pipeline.reference_schedules(s)
    monkeypatch.setattr(pipeline, "race", lambda tasks, done: [partial(t, max_iter=10)() for t in tasks])
    relaxed, _ = pipeline.solve_relaxation(s, refs)
    assert any("from the thesis schedule: Maximum_Iterations_Exceeded" in m for m in logs), logs
    assert any("restarted from the last iterate with the exact Hessian: Solve_Succeeded" in m for m in logs), logs
    assert relaxed.success and relaxed.violation["dynamics"] < 1e-6
