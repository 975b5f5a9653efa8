"""Energy-optimal valve-switching sequence and shaft speed (mixed-integer optimal control)."""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.apps.ocp_study import solution_artifacts, solve_quietly, summary_table
from iehec_ocp.apps.report import Artifact
from iehec_ocp.ocp.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Energy-optimal switching of the on/off valves and shaft speed (relaxation, CIA, re-solve, verification)"
ORDER = 35
MODELS = [str(ROOT / "design" / f"ocp_{n}.toml") for n in ("tiny", "comparison", "asymmetric")]


def run(out: Path, quick: bool) -> list[Artifact]:
    """Solve the tiny problem (quick) or the two 10 s benchmark cycles, each verified on the full model."""
    problems = [load_problem(MODELS[0])] if quick else [load_problem(m) for m in MODELS[1:]]
    out.mkdir(parents=True, exist_ok=True)
    artifacts, summaries = [], {}
    for problem in problems:
        sol = solve_quietly(problem)
        summaries[problem.name] = sol.summary()
        artifacts += solution_artifacts(sol, out / problem.name)
    artifacts.append(summary_table(summaries, out / "summary.csv", "Energies [J] per problem: relaxed optimum, "
                                   "integer solution on the grid and after switching-time optimisation, the verified "
                                   "schedule, the thesis and sequential schedules, the conventional circuit, the "
                                   "physical bound, the gaps, and the solve times [s]."))
    return artifacts
