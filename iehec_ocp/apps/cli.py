"""Command-line interface: ``iehec-ocp <command> ...``.

Every user error (bad model file, schedule, option, a value out of its
physical range) is printed as one clear message on stderr with exit status 2,
never as a traceback, and before anything is written; a run that fails after
its inputs were accepted (the integrator gives up, a piston leaves its stroke)
is one line with exit status 1 (see :func:`main`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from iehec_ocp.apps.fmu.cli import add_fmu_parsers
from iehec_ocp.apps.simulate_cli import add_simulate_parser, gains_option, number_option, output_folder_option
from iehec_ocp.io.bundled import DEFAULT_CONVENTIONAL_MODEL, DEFAULT_MODEL, bundled_file

__all__ = ["main", "build_parser"]


def _cmd_compare(args) -> int:
    from iehec_ocp.apps.comparison import run_comparison
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.files import write_atomic
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.io.output_folder import OutputFolder

    folder = OutputFolder(args.out, command="compare")
    res = run_comparison(load_model(args.iehec_model).system, load_model(args.conventional_model).system,
                         load_gains(args.gains), progress=not args.quiet)
    table = res.table()
    with folder as tmp:
        res.to_csv(tmp / "comparison_energy.csv")
        write_atomic(tmp / "comparison.txt", table + "\n")
        figs = {} if args.no_figures else res.figures(tmp / "figures")
    if not args.quiet:
        print(table)
        print(f"wrote {folder.dest}/comparison_energy.csv, comparison.txt"
              + (f" and {2 * len(figs)} figure files" if figs else ""))
    return 0


def _check_operating_point(args, system) -> None:
    """``--cylinder`` names a cylinder of the model and ``--position`` lies inside its stroke."""
    from iehec_ocp.io.errors import did_you_mean

    cylinders = {c.name: c for c in system.topology.at(system.p0).cylinders}
    if args.cylinder not in cylinders:
        raise ValueError(f"--cylinder {args.cylinder!r}: not a cylinder of {args.model}"
                         f"{did_you_mean(args.cylinder, cylinders)}; allowed: {', '.join(cylinders)}")
    stroke = cylinders[args.cylinder].stroke
    if not 0.0 <= args.position <= stroke:
        raise ValueError(f"--position {args.position:g}: outside the stroke of {args.cylinder}; "
                         f"allowed: [0, {stroke:g}] m")


def _cmd_linearize(args) -> int:
    import warnings

    import numpy as np

    from iehec_ocp.analysis.linearize import hydraulic_natural_frequency, linearize, reduce, trim
    from iehec_ocp.analysis.loop_states import held_states
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.io.output_folder import OutputFolder

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    folder = OutputFolder(args.out, command="linearize")
    system = load_model(args.model).system
    _check_operating_point(args, system)
    from iehec_ocp.io.solver_chatter import SolverChatter

    with SolverChatter(verbose=args.verbose) as chatter:  # a failed first start's KINSOL warnings: counted
        op = trim(system, cylinder=args.cylinder, speed=args.speed, position=args.position)
    if chatter.summary():
        print(chatter.summary(), file=sys.stderr)
    print(op.table())
    inputs = args.input or ["iehec.omega_ref"]
    outputs = args.output or [f"{args.cylinder}.v"]
    G = linearize(system, op, inputs=inputs, outputs=outputs,
                  remove_states=[] if args.full else held_states(system, args.cylinder))
    print(f"\nlinear model {inputs} -> {outputs}: {G.nstates} states")
    print(G)
    poles = np.linalg.eigvals(G.A)
    print("poles [rad/s]:", ", ".join(f"{p:.4g}" for p in sorted(poles, key=lambda z: abs(z))))
    if args.reduce:
        red = reduce(G, args.reduce)
        print(f"balanced truncation to {args.reduce} states ({red.method}): H-infinity error bound "
              f"{red.error_bound:.3g}")
        G = red.sys
    try:
        hf = hydraulic_natural_frequency(system, op, args.cylinder)
        print(f"hydraulic natural frequency of {args.cylinder}: {hf.wn_poles:.1f} rad/s from the poles, "
              f"{hf.wn_analytic:.1f} rad/s analytic sqrt(beta (A_A^2/V_A + A_B^2/V_B) / m)")
    except ValueError as exc:  # the analytic formula needs a point mass (not the crane's booms)
        print(f"hydraulic natural frequency: not computed ({exc})")
    with folder as out:
        files = _linearize_figures(args, system, G, inputs, outputs, out)
    print(f"wrote {sum(len(v) for v in files.values())} figure files in {folder.dest}")
    return 0


def _linearize_figures(args, system, G, inputs: list[str], outputs: list[str], out: Path) -> dict:
    """The Bode figure, and for the speed reference the loop margins with the gains and the Nyquist figure."""
    from iehec_ocp.analysis.frequency import loop_metrics
    from iehec_ocp.apps.frequency_figures import bode_figure, nyquist_figure
    from iehec_ocp.apps.plotting import save_figure
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.model.topology import iehec_topology

    files = {}
    siso = G.nstates and len(inputs) == 1 and len(outputs) == 1
    files["bode"] = save_figure(bode_figure({f"{inputs[0]} -> {outputs[0]}": G[0, 0]},
                                            title=f"Bode: {inputs[0]} -> {outputs[0]} at the operating point"),
                                out / "bode")
    if siso and inputs == ["iehec.omega_ref"]:
        g = load_gains(args.gains)
        sign = iehec_topology(system).cylinder(args.cylinder).sign
        L = sign * G * g.controller()
        m = loop_metrics(sign * G, g)
        print(f"loop with {args.gains}: GM {m.gain_margin_db:.1f} dB, PM {m.phase_margin_deg:.1f} deg, "
              f"Ms {m.Ms:.3f}, bandwidth {m.bandwidth:.1f} rad/s, stable {m.stable}")
        files["nyquist"] = save_figure(nyquist_figure(L, Ms_circle=1.4, xlim=(-3, 2), ylim=(-3, 2),
                                                      title="Nyquist of the velocity loop"), out / "nyquist")
    return files


def _cmd_tune(args) -> int:
    import warnings

    from iehec_ocp.apps.tuning_figures import tuning_figures
    from iehec_ocp.io.output_folder import OutputFolder
    from iehec_ocp.io.solver_chatter import SolverChatter
    from iehec_ocp.tuning.envelope_run import run_spec
    from iehec_ocp.tuning.run import load_tuning_spec

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    folder = OutputFolder(args.out, command="tune")
    spec = load_tuning_spec(args.spec)
    gains_file = _gains_target(args, spec)
    print(f"tuning {spec.name}: " + ("over the operating envelope" if spec.envelope else
                                     f"{len(spec.grid())} grid points") + f", method {spec.method}")
    with SolverChatter(verbose=args.verbose) as chatter:  # KINSOL's warnings of failed trim starts: counted
        res = run_spec(spec, verify=not args.no_verify, progress=True)
    if chatter.summary():
        print(chatter.summary(), file=sys.stderr)
    with folder as tmp:
        files = {k: folder.final(v) for k, v in res.write(tmp).items()}
        figs = tuning_figures(res, tmp / "figures")
    print(res.table())
    print(f"wrote gains {files['gains']}, table {files['csv']} and {2 * len(figs)} figure files")
    if gains_file is not None:
        print(f"wrote gains {res.write_gains(gains_file)} (--write-gains)")
        if res.gain_schedule is not None and spec.schedule.output is not None:
            print(f"wrote gain schedule {res.write_schedule(spec.schedule.output)} (--write-gains)")
    return 0


def _gains_target(args, spec) -> Path | None:
    """The gains file ``--write-gains`` names (the spec's ``[tuning] output`` without a FILE), or None."""
    if args.write_gains is None:
        return None
    if args.write_gains:
        return Path(args.write_gains)
    if spec.output is None:
        raise ValueError(f"--write-gains: {args.spec} has no [tuning] output (the gains file to update); "
                         "allowed: --write-gains FILE, or an output key in the spec")
    return Path(spec.output)


def _cmd_report(args) -> int:
    import warnings

    from iehec_ocp.apps.report import run_report
    from iehec_ocp.io.output_folder import OutputFolder
    from iehec_ocp.io.solver_chatter import SolverChatter

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    folder = OutputFolder(args.out, command="report")
    t0 = time.perf_counter()
    with folder as tmp, SolverChatter(verbose=args.verbose) as chatter:
        # a complete report (failed studies named in it) replaces --out; an interrupted one not
        index, outcomes = run_report(tmp, quick=args.quick, studies_dir=args.studies, only=args.only)
        index = folder.final(index)
    if chatter.summary():
        print(chatter.summary(), file=sys.stderr)
    failed = [o.name for o in outcomes if o.error]
    print(f"wrote {index} in {time.perf_counter() - t0:.1f} s wall ({'quick' if args.quick else 'full'} settings)"
          + (f"; failed studies: {failed}" if failed else ""))
    return 1 if failed else 0


def _cmd_sweep(args) -> int:
    from iehec_ocp.apps.sweep.engine import SweepSpec, make_executor, run_sweep
    from iehec_ocp.io.output_folder import OutputFolder

    folder = OutputFolder(args.out, command="sweep")
    spec = SweepSpec.from_toml(args.spec)
    executor = make_executor(args.scheduler, args.workers) if args.scheduler else None
    try:
        res = run_sweep(spec, executor, max_workers=args.workers)
    finally:
        if executor is not None:
            executor.shutdown()
    with folder as tmp:  # every row, failed cases with their errors: the run completed
        path = folder.final(res.to_csv(tmp / f"{spec.name}.csv"))
        msg = f"wrote {path}"
        try:
            msg += f" and {folder.final(res.to_parquet(tmp / f'{spec.name}.parquet'))}"
        except ImportError:
            pass
    print(f"{len(res.rows)} cases, {len(res.failed)} failed; {msg}")
    for r in res.failed:
        print(f"  case {r['case_id']} failed: {r['error']}")
    if res.failed:
        print(f"iehec-ocp sweep: error: {len(res.failed)} of {len(res.rows)} cases failed (see {path})",
              file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``iehec-ocp``.

    Returns
    -------
    argparse.ArgumentParser
        The parser with every sub-command.
    """
    p = argparse.ArgumentParser(
        prog="iehec-ocp",
        description="Model, simulate, tune and optimise IEHEC pump-controlled circuits.")
    sub = p.add_subparsers(dest="command", required=True)
    add_simulate_parser(sub)

    c = sub.add_parser(
        "compare", help="IEHEC vs conventional valve-controlled circuit on the comparison cycle",
        description="Run both circuits on the thesis 7.4 comparison cycle (each cylinder 0.2 m in 5 s "
                    "and back), print and save the energy per phase with its breakdown, the ratio, the "
                    "physical bound, the reached targets, and the Fig. 7.7-7.12 analogues.")
    c.add_argument("--cycle", default="comparison", choices=["comparison"], help="work cycle")
    c.add_argument("--iehec-model", default=str(bundled_file(DEFAULT_MODEL)), metavar="FILE",
                   help=f"IEHEC model file (default: the bundled {DEFAULT_MODEL})")
    c.add_argument("--conventional-model", default=str(bundled_file(DEFAULT_CONVENTIONAL_MODEL)), metavar="FILE",
                   help=f"valve-controlled model file (default: the bundled {DEFAULT_CONVENTIONAL_MODEL})")
    gains_option(c)
    c.add_argument("--out", default="out/compare", type=output_folder_option, metavar="DIR",
                   help="output folder, replaced whole when the run completes (default: out/compare)")
    c.add_argument("--no-figures", action="store_true")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_compare)

    lz = sub.add_parser(
        "linearize", help="trim at an operating point and print the exact linear model",
        description="Find the steady motion of the open-loop circuit (active cylinder's valves open), "
                    "linearise it exactly (CasADi AD) for the chosen input/output pair, print the "
                    "state-space model, poles, hydraulic natural frequency and the loop margins with the "
                    "PI gains, and write Bode and Nyquist figures.")
    lz.add_argument("model", help="model file")
    lz.add_argument("--cylinder", default="lift")
    lz.add_argument("--speed", type=number_option("a finite number of m/s", None), default=0.05,
                    help="piston speed [m/s] (+ extends)")
    lz.add_argument("--position", type=number_option("a number of metres >= 0 (inside the stroke)", 0.0, closed=True),
                    default=0.25, help="piston position [m]")
    lz.add_argument("--input", action="append", help="input name (default iehec.omega_ref); repeatable")
    lz.add_argument("--output", action="append", help="output or state name (default <cyl>.v); repeatable")
    lz.add_argument("--full", action="store_true", help="keep every state (no quasi-static positions)")
    lz.add_argument("--reduce", type=number_option("an integer >= 1", 1, closed=True, integer=True), metavar="N",
                    help="balanced truncation to N states")
    gains_option(lz, "PI gains file of the loop margins")
    lz.add_argument("--out", default="out/linearize", type=output_folder_option, metavar="DIR",
                    help="output folder of the figures, replaced whole when the run completes (default: out/linearize)")
    lz.add_argument("--verbose", action="store_true",
                    help="show CasADi's solver warnings as they come (default: counted, one line)")
    lz.set_defaults(func=_cmd_linearize)

    tu = sub.add_parser(
        "tune", help="tune the velocity PI over an operating grid (spec file under design/)",
        description="Trim and linearise at every grid point, tune (MIGO / phase margin / SIMC / "
                    "cycle IAE), verify on the nonlinear model, write gains, tables and figures. With an "
                    "[envelope] table: tune over the operating envelope and the uncertainty box by adaptive "
                    "refinement, write the certificate (and a gain schedule with [schedule]).")
    tu.add_argument("spec", help="tuning spec, e.g. design/tune_velocity_pi.toml")
    tu.add_argument("--out", default="out/tune", type=output_folder_option, metavar="DIR",
                    help="output folder (gains <name>_gains.toml, tables, figures), replaced whole when the run "
                         "completes (default: out/tune)")
    tu.add_argument("--write-gains", nargs="?", const="", metavar="FILE",
                    help="also write the tuned gains to FILE, or without FILE to the spec's [tuning] output "
                         "(relative to the spec, e.g. design/velocity_pi_tuned.toml), and a tuned gain schedule "
                         "to the spec's [schedule] output; without this option no file outside --out is written")
    tu.add_argument("--no-verify", action="store_true", help="skip the nonlinear verification")
    tu.add_argument("--verbose", action="store_true",
                    help="show CasADi's solver warnings as they come (default: counted, one line at the end)")
    tu.set_defaults(func=_cmd_tune)

    rp = sub.add_parser("report", help="run every study and write a self-contained report",
                        description="Run every study under studies/ (progress per study) and write PNG/PDF "
                                    "figures, CSV tables and index.html into DIR.")
    rp.add_argument("--out", default="report", type=output_folder_option, metavar="DIR",
                    help="report folder, replaced whole when the report is complete (default: report)")
    rp.add_argument("--quick", action="store_true", help="coarse settings (a few minutes)")
    rp.add_argument("--studies", metavar="DIR", help="folder of the study files (default: the bundled studies/)")
    rp.add_argument("--only", action="append", metavar="STUDY", help="run only this study; repeatable")
    rp.add_argument("--verbose", action="store_true",
                    help="show CasADi's solver warnings as they come (default: counted, one line at the end)")
    rp.set_defaults(func=_cmd_report)

    sw = sub.add_parser("sweep", help="run a parameter sweep (local process pool or a Dask cluster)",
                        description="Run every case of a sweep spec (TOML) on a local process pool, or on a "
                                    "dask.distributed cluster with --scheduler (needs pip install "
                                    "'iehec-ocp[dask]'); one row per case, failed cases with their error.")
    sw.add_argument("spec", help="sweep spec, e.g. studies/sweep_payload.toml")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="'local' or a dask scheduler address tcp://host:port")
    sw.add_argument("--workers", type=number_option("an integer >= 1", 1, closed=True, integer=True),
                    help="number of local worker processes")
    sw.add_argument("--out", default="out/sweep", type=output_folder_option, metavar="DIR",
                    help="output folder, replaced whole when every case has run (default: out/sweep)")
    sw.set_defaults(func=_cmd_sweep)

    from iehec_ocp.apps.optimize_cli import add_optimize_parser

    add_optimize_parser(sub)
    from iehec_ocp.apps.mpc_cli import add_mpc_parser

    add_mpc_parser(sub)
    add_fmu_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``iehec-ocp`` console script.

    Exit status: 0 done; 2 a bad input (file, option, value out of range: nothing was run);
    1 the inputs were accepted but the run failed (the integrator gave up, or a piston left its
    stroke: the model left its valid range) or, for ``sweep`` and ``report``, some cases failed;
    130 interrupted (Ctrl-C).  Every error is one line on stderr; a
    :class:`~iehec_ocp.io.findings.RangeWarning` too.  A command's output folder is replaced
    only when its run completed (:mod:`iehec_ocp.io.output_folder`): after exit status 2, 130 or
    a failed run, ``--out`` is as it was.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (0, 1, 2 or 130, as above).
    """
    args = build_parser().parse_args(argv)  # before the imports below: --help needs neither numpy nor casadi
    if args.command == "simulate" and "numpy" not in sys.modules:
        # a simulation does no dense linear algebra in NumPy; starting OpenBLAS's thread pool at the
        # import costs about 50 ms of a 0.3 s command (an explicit setting of the user's wins)
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import warnings

    from iehec_ocp.io.findings import RangeWarning
    from iehec_ocp.io.interrupts import watch_interrupts

    prefix = f"iehec-ocp {args.command}"

    def one_line(message, category, *rest, **kw):
        print(f"{prefix}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings(), watch_interrupts() as watch:
        warnings.simplefilter("always", RangeWarning)
        warnings.showwarning = one_line
        try:
            return args.func(args)
        except BaseException as exc:  # noqa: BLE001 - sorted into one line and an exit status, or re-raised
            status = _exit_status(exc, interrupted=watch.triggered)
            if status is None:
                raise
            code, message = status
            print(f"{prefix}: {message}", file=sys.stderr)
            return code


def _exit_status(exc: BaseException, *, interrupted: bool) -> tuple[int, str] | None:
    """``(exit status, message)`` of an exception that ended a command, or None for a bug (a traceback).

    A Ctrl-C is 130, also when CasADi turned it into a failed integration or solve (``interrupted``).
    """
    from iehec_ocp.io.errors import InputFileError
    from iehec_ocp.simulation.simulator import SimulationError

    if isinstance(exc, KeyboardInterrupt) or (interrupted and isinstance(exc, Exception)):
        at = getattr(exc, "at", None)
        return 130, "interrupted" + (f" at t = {at:.6g} s" if at is not None else "") + "; nothing written"
    if isinstance(exc, SimulationError):
        return 1, f"error: {exc}"
    if isinstance(exc, InputFileError | ValueError | KeyError | FileNotFoundError | ImportError):
        return 2, f"error: {exc.args[0] if isinstance(exc, KeyError) and exc.args else exc}"
    if isinstance(exc, OSError):  # writing failed: a full disk, a permission taken away during the run
        return 1, f"error: {exc}"
    return None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
