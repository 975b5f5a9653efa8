"""Smooth-profile shooting on the full model (``[solver] integer_stage = "profile"``, issue 12).

The profile family (``ocp/profile_layout.py``, optimised by ``ocp/profile_shooting.py``): one stage per
cylinder move between target times, each a raised-cosine trapezoid of the shaft speed whose integral is
the stage's shaft angle ``W`` (Eq. 3.2: the displaced volume ``V_p eta_vol W``).  Checked here: the
layout's bookkeeping (every stage turns its shaft angle, the intervals keep their lengths, the shaft is
near rest where the valves switch), the kinematic guess against the full model (Eq. 3.2 inverted: the
guessed angles move each cylinder about its target travel), the attribution of a failed run to a stage,
the problem-file key, and the pipeline on the tiny mass-load and crane problems: the schedule it returns
meets the targets on the full model without a violation, never below the physical bound, and uses less
energy than the sequential reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.problem import ProblemError, load_problem
from iehec_ocp.ocp.profile_layout import (
    ANGLE_FACTOR_BOUNDS,
    RAMP_BOUNDS,
    ProfileLayout,
    ProfileStage,
    profile_layout,
    stage_at,
)
from iehec_ocp.ocp.verification import modes_to_schedule, verify_schedule
from iehec_ocp.simulation.simulator import SimulationError

from .conftest import ROOT

TINY_MASS = ROOT / "design" / "ocp_tiny.toml"
COMPARISON_MASS = ROOT / "design" / "ocp_comparison.toml"
TINY_CRANE = ROOT / "design" / "ocp_crane_tiny.toml"


def _layout() -> ProfileLayout:
    """Two target intervals of 5 s: lift then tilt, then tilt then lift (as the crane comparison cycle)."""
    stages = [ProfileStage(1, "lift", 0, 30, 370.0, 0.2), ProfileStage(2, "tilt", 0, 20, 160.0, -0.2),
              ProfileStage(2, "tilt", 1, 25, -158.0, 0.195), ProfileStage(1, "lift", 1, 25, -360.0, -0.195)]
    return ProfileLayout(stages, [5.0, 5.0], n_max=314.0)


def _random_z(layout: ProfileLayout, rng: np.random.Generator) -> np.ndarray:
    nm = len(layout.moving)
    z = np.concatenate([rng.uniform(*ANGLE_FACTOR_BOUNDS, nm), rng.uniform(*RAMP_BOUNDS, nm),
                        rng.uniform(0.2, 0.8, layout.n_vars - 2 * nm)])
    return z


def test_each_stage_turns_its_shaft_angle_and_the_intervals_keep_their_lengths():
    layout = _layout()
    rng = np.random.default_rng(3)
    for _ in range(5):
        z = _random_z(layout, rng)
        modes, h, om = layout.schedule(z)
        assert modes.size == h.size == om.size == 100
        assert np.all(h > 0)
        first = np.cumsum([0] + [st.n_slots for st in layout.stages])
        for j, st in enumerate(layout.stages):
            sl = slice(first[j], first[j + 1])
            assert np.all(modes[sl] == st.mode)
            # integral of omega over the stage = factor * W_0 (the displaced volume, Eq. 3.2)
            assert np.sum(om[sl] * h[sl]) == pytest.approx(z[layout.moving.index(j)] * st.angle0, rel=1e-12)
            assert np.all(np.sign(om[sl]) == np.sign(st.angle0))
            # near rest at both ends, where the valves switch: the ramp's first and last slot
            assert max(abs(om[sl][0]), abs(om[sl][-1])) < 0.15 * np.max(np.abs(om[sl]))
        assert np.sum(h[:first[2]]) == pytest.approx(5.0, rel=1e-12)
        assert np.sum(h[first[2]:]) == pytest.approx(5.0, rel=1e-12)
        assert np.sum(h[:first[1]]) == pytest.approx(5.0 * z[-2], rel=1e-12)  # the cut point of interval 1


def test_the_cut_rows_keep_every_stage_a_share_of_its_interval():
    stages = [ProfileStage(1, "lift", 0, 10, 100.0, 0.1), ProfileStage(2, "tilt", 0, 10, 50.0, -0.1),
              ProfileStage(1, "lift", 0, 10, -100.0, -0.1)]
    layout = ProfileLayout(stages, [3.0], n_max=314.0)
    A, b = layout.cut_order()
    z = np.concatenate([np.ones(3), np.full(3, 0.3), [0.3, 0.35]])  # second stage 5 % of the interval
    assert np.any(A @ z - b < 0)
    z[-1] = 0.6
    assert np.all(A @ z - b >= 0)


def test_a_failed_run_is_blamed_on_the_stage_running_then():
    layout = _layout()
    z = np.concatenate([np.ones(4), np.full(4, 0.3), [0.6, 0.5]])  # lift 0..3 s, tilt 3..5, tilt 5..7.5, lift
    for t, stage in ((1.0, 0), (4.0, 1), (6.0, 2), (9.4, 3)):
        exc = SimulationError(f"lift left its stroke at t = {t} s: piston at -10.8 mm")
        assert stage_at(layout, z, exc) == stage
    assert stage_at(layout, z, SimulationError("CVODES failed")) is None


def test_the_kinematic_guess_moves_each_cylinder_about_its_travel_on_the_full_model():
    """The mass-load comparison cycle (0.2 m moves of 500 kg in 5 s): Eq. 3.2 inverted."""
    prob = load_problem(COMPARISON_MASS)
    s = Ocp(load_model(prob.model).system, prob).setup(quick=True, log=lambda m: None)
    layout, shares = profile_layout(s.model, s.topology, s.problem, s.modes, s.params, s.x0_model)
    assert [st.cylinder for st in layout.stages] == ["lift", "tilt", "tilt", "lift"]
    for st in layout.stages:  # sigma a_1 dx / (V_p eta_vol)
        c = s.topology.cylinder(st.cylinder)
        assert st.angle0 == pytest.approx(c.sign * c.area_line1 * st.travel
                                          / (s.topology.radian_volume * s.topology.eta_vol), rel=1e-12)
    sched = modes_to_schedule(s.modes, *layout.schedule(layout.initial(shares)), s.topology.pump)
    ver = verify_schedule(s.plant, s.problem, sched, s.x0, s.params, p_max=230e5)
    for t in s.problem.targets:  # compressibility, leakage and the valve drops leave a few per cent
        err = ver.target_errors[f"{t.cylinder}@{t.time:g}s"]
        assert abs(err) < 0.1 * 0.2, (t, err)


def test_integer_stage_is_validated(tmp_path):
    text = TINY_MASS.read_text().replace('[solver]\n', '[solver]\ninteger_stage = "shooting"\n')
    path = tmp_path / "bad.toml"
    path.write_text(text.replace('"../models/', f'"{ROOT}/models/'))
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    msg = str(err.value)
    assert "integer_stage" in msg and "shooting" in msg and "profile" in msg and "bad.toml" in msg


@pytest.mark.parametrize("path", [TINY_MASS, TINY_CRANE], ids=["mass", "crane"])
def test_the_profile_stage_returns_a_verified_schedule(path):
    prob = load_problem(path).with_(integer_stage="profile")
    plant = load_model(prob.model).system
    gains = {"gains": load_gains(prob.gains)} if prob.gains else {}
    sol = Ocp(plant, prob, **gains).solve(quick=True, log=lambda m: None)
    ver = sol.verification
    assert sol.final_stage.startswith("smooth-profile")
    assert ver.feasible and ver.targets_met, ver.violations
    for t in prob.targets:
        assert abs(ver.target_errors[f"{t.cylinder}@{t.time:g}s"]) <= t.tolerance
    assert ver.energy_iehec >= ver.bound
    assert sol.integer.energy == ver.energy_iehec
    assert ver.energy_iehec < sol.sequential.energy_iehec
    # the schedule file replays the same run: energy and targets from the written schedule
    again = verify_schedule(plant, prob, sol.to_schedule(), ver.result.x[0], ver.result.params, p_max=230e5)
    assert again.energy_iehec == pytest.approx(ver.energy_iehec, rel=1e-6)
    assert sol.summary()["final_stage"] == sol.final_stage
    assert abs(ver.balance) < 1e-4


def test_auto_falls_back_to_the_profile_stage(monkeypatch):
    """``integer_stage = "auto"``: when the collocation stages fail (an ``OcpError``), or when their
    schedule breaks a constraint on the full model, the profile stage's verified schedule is returned;
    in the second case with the collocation's relaxation."""
    from dataclasses import replace

    from iehec_ocp.ocp.pipeline import OcpError

    prob = load_problem(TINY_MASS).with_(integer_stage="auto")
    plant = load_model(prob.model).system
    real = Ocp._solve_collocation

    def failing(self, *args):
        raise OcpError("forced failure of the fixed-mode re-solve")

    monkeypatch.setattr(Ocp, "_solve_collocation", failing)
    sol = Ocp(plant, prob).solve(quick=True, log=lambda m: None)
    assert sol.final_stage.startswith("smooth-profile") and sol.verification.feasible

    def infeasible(self, *args):
        sol = real(self, *args)
        return replace(sol, verification=replace(sol.verification, violations={"pressure min": 1e5}))

    monkeypatch.setattr(Ocp, "_solve_collocation", infeasible)
    lines: list[str] = []
    sol = Ocp(plant, prob).solve(quick=True, log=lines.append)
    assert sol.final_stage.startswith("smooth-profile") and sol.verification.feasible
    assert sol.relaxed.success  # the collocation's relaxation, reused
    assert any("does not hold on the full model (pressure min)" in m for m in lines)
