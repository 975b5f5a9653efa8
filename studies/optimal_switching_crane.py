"""Energy-optimal switching on the log crane: the tip path of section 5.5 and the comparison cycle (issue 12).

Full run: ``design/ocp_crane_tip_path.toml`` (the joystick line of section 5.5, out to a point and back,
250 kg log, settled start; about 160 s) and ``design/ocp_crane_comparison.toml`` (each cylinder 0.2 m in
5 s and back, the smooth-profile stage on the full model; about 90 s).  Quick run:
``design/ocp_crane_tiny.toml`` (4 slots, the jib folded up 15 mm; a few seconds).  Each solution is
verified on the full crane model and shown beside the thesis alternation and the sequential schedule with
the crane-tuned velocity PI and the conventional circuit: modes, valves and shaft speed, joint angles and
tip speed, pressures and power, the crane drawn at the target times with its tip path, where the energy
goes, and the physical bound.
"""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.apps.ocp_study import solution_artifacts, solve_quietly, summary_table
from iehec_ocp.apps.report import Artifact
from iehec_ocp.ocp.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Energy-optimal switching on the log crane (tip path of thesis section 5.5, comparison cycle)"
ORDER = 36
PROBLEMS = {"quick": [ROOT / "design" / "ocp_crane_tiny.toml"],
            "full": [ROOT / "design" / "ocp_crane_tip_path.toml", ROOT / "design" / "ocp_crane_comparison.toml"]}


def run(out: Path, quick: bool) -> list[Artifact]:
    """Solve the crane problems, verify them on the full crane model, write their figures and table."""
    out.mkdir(parents=True, exist_ok=True)
    artifacts, summaries = [], {}
    for path in PROBLEMS["quick" if quick else "full"]:
        problem = load_problem(path)
        sol = solve_quietly(problem)
        artifacts += solution_artifacts(sol, out / problem.name)
        summaries[problem.name] = sol.summary()
    artifacts.append(summary_table(summaries, out / "summary.csv",
                                   "Energies [J] on the crane: relaxed optimum, integer solutions, the verified "
                                   "schedule, the thesis and sequential schedules with the crane-tuned PI, the "
                                   "conventional circuit, the physical bound, the gaps, and the solve times [s]."))
    return artifacts
