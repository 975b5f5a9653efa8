"""Energy-optimal switching on the log crane: the tip path of thesis section 5.5 (issue 12).

Full run: ``design/ocp_crane_tip_path.toml`` (the joystick line of section 5.5, out to a point and back,
250 kg log, settled start; about 100 s).  Quick run: ``design/ocp_crane_tiny.toml`` (4 slots, the jib
folded up 15 mm; a few seconds).  Each solution is verified on the full crane model and shown beside the
thesis alternation and the sequential schedule with the crane-tuned velocity PI and the conventional
circuit: modes, valves and shaft speed, joint angles and tip speed, pressures and power, the crane drawn at
the target times with its tip path, where the energy goes, and the physical bound.

The crane comparison cycle (``design/ocp_crane_comparison.toml``) is not in the report: its integer
stage has no verified schedule yet (README, "What limits the comparison cycle").
"""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.apps.ocp_study import solution_artifacts, solve_quietly, summary_table
from iehec_ocp.apps.report import Artifact
from iehec_ocp.ocp.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Energy-optimal switching on the log crane (tip path of thesis section 5.5)"
ORDER = 36
PROBLEMS = {"quick": ROOT / "design" / "ocp_crane_tiny.toml", "full": ROOT / "design" / "ocp_crane_tip_path.toml"}


def run(out: Path, quick: bool) -> list[Artifact]:
    """Solve the crane problem, verify it on the full crane model, write its figures and table."""
    problem = load_problem(PROBLEMS["quick" if quick else "full"])
    out.mkdir(parents=True, exist_ok=True)
    sol = solve_quietly(problem)
    artifacts = solution_artifacts(sol, out / problem.name)
    artifacts.append(summary_table({problem.name: sol.summary()}, out / "summary.csv",
                                   "Energies [J] on the crane: relaxed optimum, integer solutions, the verified "
                                   "schedule, the thesis and sequential schedules with the crane-tuned PI, the "
                                   "conventional circuit, the physical bound, the gaps, and the solve times [s]."))
    return artifacts
