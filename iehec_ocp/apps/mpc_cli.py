"""``iehec-ocp mpc MODEL --commands FILE.csv | --cycle comparison|operator|tip``: the receding-horizon
controller in closed loop on the full model, beside its baselines on the same commands.  Mass loads take
piston-velocity commands; the crane also tip-velocity commands (``tip.vx``, ``tip.vz``; ``--cycle tip``),
with the crane-tuned PI gains for its fallback and baselines unless ``--gains`` is given.

Writes into ``--out`` (replaced whole when the run completed, :mod:`iehec_ocp.io.output_folder`): the
full model's results (``results.csv``/``.npz``, like ``simulate``), ``energy.csv``/``energy.txt``,
``decisions.csv`` (per slot: mode, fallback and why, solve time, iterations, shaft-speed reference),
``summary.json`` and ``summary.txt`` (energies of the controller, the baselines and, for the comparison
cycle with ``--offline``, the offline optimum; solve-time median, p95 and max; fallbacks; tracking
errors) and ``figures/``.  Exit status: 0 done; 1 the plant left its valid range (the run stopped
early: written anyway, the summary says where); 2 a bad input; 130 interrupted.
"""

from __future__ import annotations

import json
import sys
import time

from iehec_ocp.apps.simulate_cli import gains_option, number_option, output_folder_option
from iehec_ocp.io.bundled import DEFAULT_GAINS, DEFAULT_MODEL, bundled_file

__all__ = ["add_mpc_parser", "cmd_mpc"]

#: The crane's bundled tip-velocity commands (``--cycle tip``): the joystick line of thesis section 5.5.
TIP_LINE = "design/mpc_crane_tip_line.csv"
#: The bundled crane model (in messages).
CRANE_MODEL = "models/iehec_crane.toml"
#: The velocity-PI gains of the baselines and the fallback on the crane (``optimize``'s crane problems use
#: the same file); the thesis gains elsewhere.
CRANE_GAINS = "design/velocity_pi_crane_tuned.toml"


def _gains_file(args, plant) -> str:
    """``--gains``, else the crane-tuned gains for a model with a tip, else the thesis gains."""
    from iehec_ocp.mpc.tip_commands import has_tip

    if args.gains:
        return args.gains
    return str(bundled_file(CRANE_GAINS if has_tip(plant) else DEFAULT_GAINS))


def _trace(args, plant, settings):
    from iehec_ocp.mpc.commands import comparison_commands, load_commands, operator_traces, resolve_tip_trace
    from iehec_ocp.mpc.tip_commands import has_tip

    if args.cycle == "tip" or args.commands:
        if args.cycle == "tip" and not has_tip(plant):
            raise ValueError(f"--cycle tip: the model {plant.name} ({args.model}) has no tip; allowed: a crane "
                             f"model, e.g. {CRANE_MODEL}")
        path = args.commands or bundled_file(TIP_LINE)
        trace = load_commands(path, plant, v_max=settings.v_max, duration=args.duration)
        # tip commands: mapped to piston speeds along the tip path from the start now, so that a path the
        # crane cannot follow is refused before anything is built or run
        return resolve_tip_trace(trace, plant, plant.x0, plant.p0, settings.slot, settings.v_max), None
    if has_tip(plant):
        raise ValueError(f"--cycle {args.cycle} is given as piston speeds for the mass loads; allowed on the crane "
                         f"({args.model}): --cycle tip or --commands FILE.csv")
    if args.cycle == "comparison":
        trace, problem = comparison_commands(plant)
    else:
        trace, problem = operator_traces(plant, seed=args.seed, n=1)[0], None
    if args.duration is not None:
        from dataclasses import replace

        trace = replace(trace, duration=float(args.duration))
    return trace, problem


def _settings(args):
    from iehec_ocp.mpc.controller import MpcSettings

    if args.horizon < args.slot:
        raise ValueError(f"--horizon {args.horizon:g} s is shorter than the slot ({args.slot:g} s); allowed: "
                         f"a horizon of at least one slot")
    return MpcSettings(slot=args.slot, horizon=args.horizon, min_dwell=args.min_dwell, solver=args.solver,
                       budget=args.budget, preview=args.preview, jit=args.jit)


def _progress(quiet: bool):
    if quiet:
        return None
    t0 = time.perf_counter()
    shown = [-1]

    def report(k: int, n: int) -> None:
        tenth = (10 * k) // n
        if tenth > shown[0]:
            shown[0] = tenth
            print(f"  slot {k}/{n} ({time.perf_counter() - t0:.1f} s wall)", flush=True)

    return report


def _baselines(args, plant, trace, run, params, problem, log, rtol):
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.mpc.baselines import flow_sharing_on_commands, offline_optimum, thesis_on_commands

    out, offline = [], None
    if not args.no_baselines:
        gains = load_gains(_gains_file(args, plant))
        x0 = run.result.x[0]
        log("baselines on the same commands and plant: thesis alternation + PI, flow-proportional sharing + PI")
        out.append(thesis_on_commands(plant, run.trace, x0, params, gains=gains, rtol=rtol))
        out.append(flow_sharing_on_commands(plant, run.trace, x0, params, gains=gains, rtol=rtol))
    if args.offline:
        log(f"offline optimum of {problem.name} (the whole cycle known; minutes)")
        offline = offline_optimum(plant, problem)
    return out, offline


def cmd_mpc(args) -> int:
    """Run the ``mpc`` command (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options of :func:`add_mpc_parser`.

    Returns
    -------
    int
        Exit status.
    """
    from iehec_ocp.apps.simulate_cli import write_simulation_outputs
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.files import write_atomic
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.io.output_folder import OutputFolder
    from iehec_ocp.mpc.controller import MpcController
    from iehec_ocp.mpc.loop import run_closed_loop
    from iehec_ocp.mpc.reduced import build_reduced_model
    from iehec_ocp.mpc.summary import baseline_summary, decisions_csv, run_summary, summary_table
    from iehec_ocp.simulation.energy import energy_account

    log = (lambda m: None) if args.quiet else (lambda m: print(m, flush=True))
    settings = _settings(args)
    model = load_model(args.model)
    plant = model.system
    trace, problem = _trace(args, plant, settings)
    gains = load_gains(_gains_file(args, plant))
    rtol = min(1e-4, plant.topology.load.recommended_rtol) if plant.topology.load is not None else 1e-4
    if args.offline and problem is None:
        raise ValueError("--offline needs a cycle with targets known ahead; allowed: --cycle comparison")
    folder = OutputFolder(args.out, command="mpc")
    params = plant.p0
    log(f"model {model.name} ({args.model}); commands {trace.name} ({trace.source}), {trace.duration:g} s; slot "
        f"{settings.slot * 1e3:.0f} ms, horizon {settings.horizon:g} s ({settings.n_slots} slots), {settings.solver}")
    t0 = time.perf_counter()
    reduced = build_reduced_model(plant, params, v_max=settings.v_max, p_min=settings.p_min,
                                  relief_margin=settings.relief_margin, verbose=args.verbose)
    ctl = MpcController(plant, settings, model=reduced)
    shadow = None if args.beside == "none" else MpcController(plant, settings.with_(solver=args.beside, budget=1e9),
                                                              model=reduced)
    log(f"reduced model and solver built in {time.perf_counter() - t0:.2f} s")
    run = run_closed_loop(plant, ctl, trace, params=params, shadow=shadow, progress=_progress(args.quiet),
                          gains=gains, rtol=rtol)
    summary = run_summary(run, min_dwell=settings.min_dwell)
    summary["shadow"] = args.beside
    base, offline = _baselines(args, plant, trace, run, params, problem, log, rtol)
    summary["baselines"] = [baseline_summary(b, run.trace) for b in base]
    if offline is not None:
        summary["offline"] = {"energy_J": float(offline.verification.energy_iehec),
                              "targets_met": bool(offline.verification.targets_met)}
    acc = energy_account(run.result)
    with folder as tmp:
        write_simulation_outputs(tmp, run.result, acc, formats=args.format.split(","), columns="main", dt=args.dt_out)
        write_atomic(tmp / "decisions.csv", decisions_csv(run))
        write_atomic(tmp / "summary.json", json.dumps(summary, indent=2) + "\n")
        write_atomic(tmp / "summary.txt", summary_table(summary) + "\n")
        n_figs = 0
        if not args.no_figures:
            from iehec_ocp.apps.mpc_figures import mpc_figures

            n_figs = len(mpc_figures(run, tmp / "figures", base, budget=settings.budget or settings.slot))
    if not args.quiet:
        print(summary_table(summary))
        print(f"wrote {folder.dest}/: results, energy, decisions.csv, summary.json/txt, {2 * n_figs} figure files")
    if run.aborted:
        print(f"error: the plant left its valid range at {run.aborted}; results up to there written", file=sys.stderr)
        return 1
    return 0


def add_mpc_parser(sub) -> None:
    """Add the ``mpc`` sub-command to an ``argparse`` sub-parser collection.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The collection (``parser.add_subparsers()``).
    """
    s = sub.add_parser("mpc", help="receding-horizon energy-optimal switching in closed loop on the full model",
                       description="Run the receding-horizon (mixed-integer MPC) controller on MODEL for velocity "
                                   "commands, beside the thesis alternation + PI and the flow-proportional time "
                                   "sharing on the same commands; write results, energy account, decisions, "
                                   "solve times, tracking errors and figures into --out.")
    s.add_argument("model", nargs="?", default=str(bundled_file(DEFAULT_MODEL)),
                   help=f"model file (TOML, mass loads or the crane); default: the bundled {DEFAULT_MODEL}")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--commands", metavar="FILE", help="CSV: column t [s] and <cylinder>.v_ref [m/s] (or, for the "
                                                      "crane, tip.vx and tip.vz [m/s]), each row held until the next")
    g.add_argument("--cycle", choices=["comparison", "operator", "tip"],
                   help="built-in commands: comparison (the 10 s comparison cycle as velocity commands) or "
                        "operator (a seeded 30 s operator trace, --seed), mass loads; tip (the crane: the "
                        f"joystick line of thesis section 5.5, {TIP_LINE})")
    s.add_argument("--seed", type=int, default=0, help="seed of --cycle operator (default 0)")
    s.add_argument("--duration", type=number_option("a number of seconds > 0", 0.0), metavar="S",
                   help="length of the run [s] (default: the commands' last row, the cycle's length)")
    s.add_argument("--slot", type=number_option("a number in [0.02, 1] s", 0.02, 1.0, closed=True), default=0.1,
                   metavar="S", help="decision interval [s] (default 0.1)")
    s.add_argument("--horizon", type=number_option("a number in (0, 5] s", 0.0, 5.0, closed=False), default=1.5,
                   metavar="S", help="prediction horizon [s] (default 1.5)")
    s.add_argument("--min-dwell", type=number_option("a number >= 0 s", 0.0, closed=True), default=0.05,
                   metavar="S", help="minimum time between valve switches [s] (default 0.05)")
    s.add_argument("--solver", choices=["fatrop", "ipopt"], default="fatrop", help="horizon solver (default fatrop)")
    s.add_argument("--beside", choices=["none", "ipopt", "fatrop"], default="none",
                   help="also time this solver on the same steps (not applied)")
    s.add_argument("--budget", type=number_option("a number of seconds > 0", 0.0), metavar="S",
                   help="time budget of a step [s], beyond it the slot falls back (default: the slot)")
    s.add_argument("--jit", action="store_true",
                   help="compile the horizon problem to C first (gcc, ~8 s per solver): about half the time per "
                        "step (benchmarks/bench_mpc.py)")
    s.add_argument("--preview", action="store_true", help="the future commands are known (a planned cycle); "
                                                          "default: the current command held over the horizon")
    s.add_argument("--no-baselines", action="store_true", help="skip the baselines")
    s.add_argument("--offline", action="store_true", help="also the offline optimum (--cycle comparison; minutes)")
    gains_option(s, f"velocity-PI gains of the fallback and the baselines; a crane model: {CRANE_GAINS}")
    s.set_defaults(gains=None)  # the model's: the crane-tuned gains for the crane (CRANE_GAINS), else the thesis's
    s.add_argument("--out", default="out/mpc", type=output_folder_option, metavar="DIR",
                   help="output folder, replaced whole when the run completes (default: out/mpc)")
    s.add_argument("--format", default="csv,npz", choices=["csv", "npz", "csv,npz", "npz,csv"], metavar="LIST",
                   help="results files: csv, npz or csv,npz (default)")
    s.add_argument("--dt-out", type=number_option("a number of seconds > 0", 0.0), default=0.01, metavar="S",
                   help="sample spacing of the results files [s] (default 0.01)")
    s.add_argument("--no-figures", action="store_true", help="skip the figures")
    s.add_argument("--quiet", action="store_true", help="no progress lines or tables")
    s.add_argument("--verbose", action="store_true", help="the root finders' messages while deriving the reduced model")
    s.set_defaults(func=cmd_mpc)
