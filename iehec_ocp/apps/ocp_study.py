"""What the report's optimal-switching studies share: a problem solved quietly, its files, figures and table.

:func:`solve_quietly` runs the pipeline with its progress lines captured, :func:`solution_artifacts`
writes one solution's ``result.txt``, ``schedule.csv`` and figures (:func:`~iehec_ocp.apps.ocp_figures.ocp_figures`,
the crane figures on a crane plant) with a caption per figure, and :func:`summary_table` the energies and
times of several solutions side by side.  Used by ``studies/optimal_switching.py`` (mass loads) and
``studies/optimal_switching_crane.py`` (the log crane).
"""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

from iehec_ocp.apps.ocp_figures import ocp_figures
from iehec_ocp.apps.report import Artifact
from iehec_ocp.io.files import write_atomic
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.solution import OcpSolution
from iehec_ocp.ocp.solve import solve_problem

__all__ = ["solve_quietly", "solution_artifacts", "summary_table", "FIGURE_CAPTIONS"]

#: Caption of each figure of :func:`~iehec_ocp.apps.ocp_figures.ocp_figures`, by file stem.
FIGURE_CAPTIONS = {
    "modes_valves_speed": "Relaxed mode weights, integer modes, valve signals and shaft speed of the energy-optimal "
                          "schedule against the thesis schedule with the velocity PI",
    "positions_pressures_power": "Positions with their targets, pressures and electric power of the optimal schedule "
                                 "on the full model against the thesis schedule and the conventional circuit",
    "crane_joint_angles": "Joint angles theta1, theta2 and tip speed of the optimal schedule against the thesis "
                          "and sequential schedules with the crane-tuned velocity PI (full crane model)",
    "crane_energy_breakdown": "Where the energy goes (full crane model): throttling, reliefs, check valves, "
                              "friction, end stops, conversion, stored and regenerated energy of the optimal, "
                              "thesis and sequential schedules, with the physical bound",
    "crane_poses_optimal": "The crane drawn at the start and at the target times with the tip path of the "
                           "optimal schedule (full crane model)",
    "optimal_fig7_7_positions": "Thesis Fig. 7.7 analogue for the optimal schedule: piston positions",
    "optimal_fig7_8_velocities": "Thesis Fig. 7.8 analogue for the optimal schedule: piston velocities",
    "optimal_fig7_9_power": "Thesis Fig. 7.9 analogue for the optimal schedule: IEHEC pump power",
}


def solve_quietly(problem: OcpProblem) -> OcpSolution:
    """The pipeline on ``problem`` with its progress lines captured (the report prints one line per study).

    Parameters
    ----------
    problem : OcpProblem
        The problem.

    Returns
    -------
    OcpSolution
        The solution (:func:`~iehec_ocp.ocp.solve.solve_problem`).
    """
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        return solve_problem(problem, log=lambda m: print(m))


def solution_artifacts(sol: OcpSolution, out: Path) -> list[Artifact]:
    """Write ``result.txt``, ``schedule.csv`` and the figures of ``sol`` to ``out``; one figure artifact each.

    Parameters
    ----------
    sol : OcpSolution
        A solved problem.
    out : pathlib.Path
        Its folder (created).

    Returns
    -------
    list of Artifact
        The figures with their captions (the problem, horizon and slots appended).
    """
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "result.txt", sol.table() + "\n")
    sol.to_schedule().to_csv(out / "schedule.csv")
    problem = sol.problem
    cap = f"problem {problem.name}, {problem.horizon:g} s in {problem.n_slots} slots"
    return [Artifact("figure", f, f"{FIGURE_CAPTIONS.get(Path(f).stem, Path(f).stem.replace('_', ' '))} ({cap}).")
            for f in ocp_figures(sol, out)]


def summary_table(summaries: dict[str, dict], path: Path, caption: str) -> Artifact:
    """The numeric entries of several solutions' :meth:`~iehec_ocp.ocp.solution.OcpSolution.summary`, one column each.

    Parameters
    ----------
    summaries : dict
        Problem name -> its summary.
    path : pathlib.Path
        The CSV file (written whole).
    caption : str
        The table's caption.

    Returns
    -------
    Artifact
        The table.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(summaries)
    w.writerow(["quantity", *names])
    for key in summaries[names[0]]:
        vals = [summaries[n].get(key) for n in names]
        if all(isinstance(v, int | float) for v in vals):
            w.writerow([key, *(repr(float(v)) for v in vals)])
    write_atomic(path, buf.getvalue())
    return Artifact("table", path, caption)
