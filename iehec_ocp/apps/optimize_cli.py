"""``iehec-ocp optimize PROBLEM [--out DIR]``: energy-optimal switching schedule.

Exit status: 0 the verified schedule meets targets and constraints on the
full model; 1 it was computed but misses a target or a constraint on the full
model (written anyway, the table says which); 2 a bad problem file or an
infeasible problem detected before solving (an empty pressure window, targets
beyond the strokes or out of reach: :mod:`iehec_ocp.ocp.feasibility`); 3 IPOPT
found the problem infeasible or failed (the message names the most violated
target or constraint); 130 interrupted.  The output folder is replaced whole
once everything is written (:mod:`iehec_ocp.io.output_folder`); after exit
status 2, 3 or 130 it is left as it was.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["optimize_command", "add_optimize_parser", "run_from_args"]


def optimize_command(problem_path: str, out_dir: str, quick: bool = False, verbose: bool = False) -> int:
    """Solve a problem file, verify on the full model and write the results.

    Writes to ``out_dir``: ``schedule.csv`` (replay with ``iehec-ocp simulate
    MODEL --schedule``), ``thesis_schedule.csv``, ``result.txt`` (the table),
    ``summary.json``, ``verification.csv`` (the full-model simulation) and
    ``figures/``.

    Parameters
    ----------
    problem_path : str
        The TOML problem file.
    out_dir : str
        Output directory (created).
    quick : bool
        Looser iteration limits (smoke runs).
    verbose : bool
        Show IPOPT's iteration log (every 10th iteration) of every solve; by
        default each solve is summarised in one line (status, iterations,
        time, energy).

    Returns
    -------
    int
        Exit status (see the module docstring).
    """
    from iehec_ocp.io.errors import InputFileError
    from iehec_ocp.io.output_folder import OutputFolder
    from iehec_ocp.ocp.problem import load_problem
    from iehec_ocp.ocp.solve import OcpError, solve_problem

    try:
        folder = OutputFolder(out_dir, command="optimize")
        problem = load_problem(problem_path)
        print(f"problem {problem.name} ({problem_path}): horizon {problem.horizon:g} s, {problem.n_slots} slots, "
              f"{len(problem.targets)} targets, valves {problem.valves!r}, {problem.hessian} Hessian", flush=True)
        sol = solve_problem(problem, quick=quick, log=lambda m: print(m, flush=True),
                             print_level=5 if verbose else 0)
    except (InputFileError, ValueError) as exc:  # a bad problem, model or schedule file, or an infeasible problem
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OcpError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    with folder as tmp:
        figs = _write_solution(sol, tmp)
    out = folder.dest
    print(sol.table())
    print(f"wrote {out / 'schedule.csv'} (replay: iehec-ocp simulate {problem.model} --schedule "
          f"{out / 'schedule.csv'}), result.txt, summary.json, verification.csv, {len(figs)} figures")
    if not sol.verification.feasible:
        bad = [k for k, v in sol.verification.violations.items() if v > 0]
        if not sol.verification.targets_met:
            bad.append("targets")
        print(f"warning: on the full model the schedule violates {bad}", file=sys.stderr)
        return 1
    return 0


def _write_solution(sol, out: Path) -> dict:
    """The files of a solution in ``out``; returns the figures."""
    from iehec_ocp.apps.ocp_figures import ocp_figures
    from iehec_ocp.io.files import write_atomic

    sol.to_schedule().to_csv(out / "schedule.csv")
    if sol.thesis_schedule is not None:
        sol.thesis_schedule.to_csv(out / "thesis_schedule.csv")
    write_atomic(out / "result.txt", sol.table() + "\n")
    write_atomic(out / "summary.json", json.dumps(sol.summary(), indent=2, default=float) + "\n")
    sol.verification.result.to_csv(out / "verification.csv")
    return ocp_figures(sol, out / "figures")


def add_optimize_parser(sub) -> None:
    """Add the ``optimize`` sub-command to an ``argparse`` sub-parser collection.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The collection (from ``add_subparsers``).
    """
    from iehec_ocp.apps.simulate_cli import output_folder_option

    p = sub.add_parser("optimize",
                       help="energy-optimal valve-switching schedule and shaft speed, verified on the full model")
    p.add_argument("problem", help="problem file (TOML), e.g. design/ocp_comparison.toml")
    p.add_argument("--out", default="out/ocp", type=output_folder_option, metavar="DIR",
                   help="output folder, replaced whole when the run completes (default out/ocp)")
    p.add_argument("--quick", action="store_true", help="looser iteration limits")
    p.add_argument("--verbose", action="store_true",
                   help="show IPOPT's iteration log of every solve (default: one line per solve)")
    p.set_defaults(func=run_from_args)


def run_from_args(args) -> int:
    """Entry point for parsed ``argparse`` arguments.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``optimize`` arguments.

    Returns
    -------
    int
        The exit status.
    """
    return optimize_command(args.problem, args.out, quick=args.quick, verbose=args.verbose)


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(prog="iehec-ocp")
    add_optimize_parser(ap.add_subparsers(dest="cmd", required=True))
    a = ap.parse_args()
    sys.exit(a.func(a))
