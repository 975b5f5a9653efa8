"""Energy-optimal valve-switching sequence and shaft speed (mixed-integer optimal control)."""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

from iehec_ocp.apps.ocp_figures import ocp_figures
from iehec_ocp.apps.report import Artifact
from iehec_ocp.io.files import write_atomic
from iehec_ocp.ocp.problem import load_problem
from iehec_ocp.ocp.solve import solve_problem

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
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            sol = solve_problem(problem, log=lambda m: print(m))
        sub = out / problem.name
        sub.mkdir(parents=True, exist_ok=True)
        write_atomic(sub / "result.txt", sol.table() + "\n")
        sol.to_schedule().to_csv(sub / "schedule.csv")
        summaries[problem.name] = sol.summary()
        figs = ocp_figures(sol, sub)
        cap = f"problem {problem.name}, {problem.horizon:g} s in {problem.n_slots} slots"
        artifacts += [
            Artifact("figure", figs[0], f"Relaxed mode weights, integer modes, valve signals and shaft speed of the "
                     f"energy-optimal schedule against the thesis schedule with the velocity PI ({cap})."),
            Artifact("figure", figs[1], f"Positions with their targets, pressures and electric power of the "
                     f"optimal schedule on the full model against the thesis schedule and the conventional "
                     f"circuit ({cap})."),
        ]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(summaries)
    w.writerow(["quantity", *names])
    for key in summaries[names[0]]:
        vals = [summaries[n].get(key) for n in names]
        if all(isinstance(v, int | float) for v in vals):
            w.writerow([key, *(repr(float(v)) for v in vals)])
    write_atomic(out / "summary.csv", buf.getvalue())
    artifacts.append(Artifact("table", out / "summary.csv", "Energies [J] per problem: relaxed optimum, integer "
                              "solution on the grid and after switching-time optimisation, the verified schedule, "
                              "the thesis and sequential schedules, the conventional circuit, the physical bound, "
                              "the gaps, and the solve times [s]."))
    return artifacts
