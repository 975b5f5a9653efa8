"""Command-line interface: ``iehec-ocp <command> ...``.

Every user error (bad model file, schedule, option) is printed as one clear
message on stderr with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main", "build_parser"]

DEFAULT_GAINS = "design/thesis_pi.toml"


def _build_run(args):
    """Model, system to integrate, schedule, duration and cycle name of ``simulate``."""
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.control.position import close_iehec_position_loop, close_valve_position_loop
    from iehec_ocp.control.velocity_pi import close_velocity_loop
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.io.schedule import Schedule
    from iehec_ocp.model.topology import iehec_topology
    from iehec_ocp.simulation.cycles import comparison_cycle_conventional, comparison_cycle_iehec, thesis_cycle

    model = load_model(args.model)
    plant = model.system
    topology = plant.topology
    if args.schedule:
        schedule = Schedule.from_csv(args.schedule)
        duration = args.duration or float(schedule.times[-1] - schedule.times[0]) or 1.0
        system = plant
        if any(n.endswith(".v_ref") for n in schedule.values):
            system = close_velocity_loop(plant, load_gains(args.gains))
        return model, system, schedule, duration, None
    if topology.iehec is not None:
        loop = close_velocity_loop(plant, load_gains(args.gains))
        topo = iehec_topology(plant)
        if args.cycle == "joystick":
            if topology.load is None or topology.load.kind != "crane":
                raise ValueError(f"{args.model}: the joystick cycle needs a crane load ([load] type = 'crane')")
            from iehec_ocp.simulation.joystick_cycles import joystick_simulation

            system, cycle = joystick_simulation(plant, load_gains(args.gains))
            return model, system, cycle.schedule, args.duration or cycle.duration, cycle
        if args.cycle == "comparison":
            cycle, system = comparison_cycle_iehec(topo), close_iehec_position_loop(loop)
        else:
            cycle, system = thesis_cycle(topo), loop
    elif topology.proportional:
        if args.cycle != "comparison":
            raise ValueError(f"{args.model}: the {args.cycle} cycle needs an IEHEC circuit; use "
                             "--cycle comparison or --schedule FILE for a valve-controlled circuit")
        roles = topology.proportional
        system = close_valve_position_loop(plant)
        signs = {r.cylinder: (1 if plant.initial_value(f"{r.cylinder}.x") < 1e-9 else -1) for r in roles}
        cycle = comparison_cycle_conventional(signs)
    else:
        raise ValueError(f"{args.model}: no IEHEC and no 4/3 valve: only --schedule FILE can drive it")
    return model, system, cycle.schedule, args.duration or cycle.duration, cycle


def _cmd_simulate(args) -> int:
    from iehec_ocp.apps.plotting import thesis_figures
    from iehec_ocp.simulation.energy import energy_account
    from iehec_ocp.simulation.simulator import Simulator

    model, system, schedule, duration, cycle = _build_run(args)
    cycle_name = cycle.name if cycle is not None else Path(args.schedule).stem
    closed = system is not model.system
    load = model.system.topology.load
    crane = load is not None and load.kind == "crane"
    from iehec_ocp.simulation.simulator import recommended_tolerance

    rtol = args.rtol or recommended_tolerance(model.system)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.quiet:
        print(f"model {model.name} ({args.model}): {system.nx} states, {system.nu} inputs; "
              f"cycle {cycle_name}, {duration:g} s" + (" with the velocity PI" if closed else ""))
    sim = Simulator(system, rtol=rtol, atol=rtol, dt_out=args.dt_out, jit=args.jit)
    t0 = time.perf_counter()
    result = sim.run(schedule, duration, progress=not args.quiet)
    wall = time.perf_counter() - t0
    result.to_csv(out / "results.csv")
    result.to_npz(out / "results.npz")
    acc = energy_account(result)
    acc.to_csv(out / "energy.csv")
    table = acc.table()
    (out / "energy.txt").write_text(table + "\n")
    figs = {}
    if not args.no_figures and "iehec.P_el" in system.output_index and closed:
        figs = thesis_figures(result, out / "figures")
    if not args.no_figures and crane:
        from iehec_ocp.apps.crane_figures import crane_figures
        from iehec_ocp.simulation.joystick_cycles import JoystickCycle, path_tracking_error

        joystick = cycle if isinstance(cycle, JoystickCycle) else None
        figs.update(crane_figures(result, out / "figures", cycle=joystick))
        if joystick is not None and not args.quiet:
            print(f"path tracking: {path_tracking_error(result, joystick)}")
    if not args.quiet:
        print(f"simulated {duration:g} s in {wall:.2f} s wall ({result.stats['nsteps']} steps)")
        print(table)
        print(f"wrote {out}/results.csv, results.npz, energy.csv, energy.txt"
              + (f" and {2 * len(figs)} figure files in {out}/figures" if figs else ""))
    return 0


def _cmd_compare(args) -> int:
    from iehec_ocp.apps.comparison import run_comparison

    out = Path(args.out)
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.model_file import load_model

    res = run_comparison(load_model(args.iehec_model).system, load_model(args.conventional_model).system,
                         load_gains(args.gains), progress=not args.quiet)
    res.to_csv(out / "comparison_energy.csv")
    table = res.table()
    from iehec_ocp.io.files import write_atomic

    write_atomic(out / "comparison.txt", table + "\n")
    figs = {} if args.no_figures else res.figures(out / "figures")
    if not args.quiet:
        print(table)
        print(f"wrote {out}/comparison_energy.csv, comparison.txt" + (f" and {2 * len(figs)} figure files"
                                                                    if figs else ""))
    return 0


def _cmd_linearize(args) -> int:
    import warnings

    import control
    import numpy as np

    from iehec_ocp.analysis.frequency import loop_metrics
    from iehec_ocp.analysis.linearize import hydraulic_natural_frequency, linearize, reduce, trim
    from iehec_ocp.analysis.loop_states import held_states
    from iehec_ocp.apps.frequency_figures import bode_figure, nyquist_figure
    from iehec_ocp.apps.plotting import save_figure
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.model_file import load_model

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    system = load_model(args.model).system
    op = trim(system, cylinder=args.cylinder, speed=args.speed, position=args.position)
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
    out = Path(args.out)
    files = {}
    siso = G.nstates and len(inputs) == 1 and len(outputs) == 1
    files["bode"] = save_figure(bode_figure({f"{inputs[0]} -> {outputs[0]}": G[0, 0]},
                                            title=f"Bode: {inputs[0]} -> {outputs[0]} at the operating point"),
                                out / "bode")
    if siso and inputs == ["iehec.omega_ref"]:
        g = load_gains(args.gains)
        from iehec_ocp.model.topology import iehec_topology

        sign = iehec_topology(system).cylinder(args.cylinder).sign
        L = sign * G * g.controller()
        m = loop_metrics(sign * G, g)
        print(f"loop with {args.gains}: GM {m.gain_margin_db:.1f} dB, PM {m.phase_margin_deg:.1f} deg, "
              f"Ms {m.Ms:.3f}, bandwidth {m.bandwidth:.1f} rad/s, stable {m.stable}")
        files["nyquist"] = save_figure(nyquist_figure(L, Ms_circle=1.4, xlim=(-3, 2), ylim=(-3, 2),
                                                      title="Nyquist of the velocity loop"), out / "nyquist")
        del control
    print(f"wrote {sum(len(v) for v in files.values())} figure files in {out}")
    return 0


def _cmd_tune(args) -> int:
    import warnings

    from iehec_ocp.apps.tuning_figures import tuning_figures
    from iehec_ocp.tuning.envelope_run import run_spec
    from iehec_ocp.tuning.run import load_tuning_spec

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    spec = load_tuning_spec(args.spec)
    print(f"tuning {spec.name}: " + ("over the operating envelope" if spec.envelope else
                                     f"{len(spec.grid())} grid points") + f", method {spec.method}")
    res = run_spec(spec, verify=not args.no_verify, progress=True)
    out = Path(args.out)
    files = res.write(out)
    figs = tuning_figures(res, out / "figures")
    print(res.table())
    print(f"wrote gains {files['gains']}, table {files['csv']} and {2 * len(figs)} figure files")
    return 0


def _cmd_report(args) -> int:
    import warnings

    from iehec_ocp.apps.report import run_report

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    index, outcomes = run_report(args.out, quick=args.quick, studies_dir=args.studies, only=args.only)
    failed = [o.name for o in outcomes if o.error]
    print(f"wrote {index}" + (f"; failed studies: {failed}" if failed else ""))
    return 1 if failed else 0


def _cmd_sweep(args) -> int:
    from iehec_ocp.apps.sweep.engine import SweepSpec, make_executor, run_sweep

    spec = SweepSpec.from_toml(args.spec)
    executor = make_executor(args.scheduler, args.workers) if args.scheduler else None
    try:
        res = run_sweep(spec, executor, max_workers=args.workers)
    finally:
        if executor is not None:
            executor.shutdown()
    out = Path(args.out)
    path = res.to_csv(out / f"{spec.name}.csv")
    msg = f"wrote {path}"
    try:
        msg += f" and {res.to_parquet(out / f'{spec.name}.parquet')}"
    except ImportError:
        pass
    print(f"{len(res.rows)} cases, {len(res.failed)} failed; {msg}")
    for r in res.failed:
        print(f"  case {r['case_id']} failed: {r['error']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``iehec-ocp``."""
    p = argparse.ArgumentParser(
        prog="iehec-ocp",
        description="Model, simulate, tune and optimise IEHEC pump-controlled circuits.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser(
        "simulate", help="simulate a model file on a work cycle or a schedule file",
        description="Simulate MODEL on the thesis cycle (closed velocity loop) or on a "
                    "schedule file, write results (CSV, NPZ), the energy account and the "
                    "thesis Fig. 7.1-7.6 analogues.")
    s.add_argument("model", help="model file (TOML), e.g. models/iehec_mass.toml")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--cycle", default="thesis", choices=["thesis", "comparison", "joystick"],
                   help="built-in work cycle: thesis (20 s, IEHEC), comparison (thesis 7.4, 10 s, both "
                        "circuits) or joystick (crane: the tip along a straight line and back, section 5.5); "
                        "default: thesis")
    g.add_argument("--schedule", metavar="FILE",
                   help="CSV schedule: column t [s] + one column per input (SI); with "
                        "<cyl>.v_ref columns the velocity PI is closed around the plant")
    s.add_argument("--duration", type=float, metavar="S", help="simulated time [s]")
    s.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    s.add_argument("--gains", default=DEFAULT_GAINS, metavar="FILE",
                   help=f"PI gains file (default: {DEFAULT_GAINS})")
    s.add_argument("--rtol", type=float, default=None,
                   help="integrator tolerance (relative; absolute on scaled states); default 1e-4, "
                        "1e-6 for crane models")
    s.add_argument("--dt-out", type=float, default=1e-3, metavar="S",
                   help="output sample spacing [s] (default 1 ms)")
    s.add_argument("--jit", action="store_true",
                   help="compile the model to C first (about 1.4 s once, then ~2x faster runs)")
    s.add_argument("--no-figures", action="store_true", help="skip the figures")
    s.add_argument("--quiet", action="store_true", help="no progress bar or tables")
    s.set_defaults(func=_cmd_simulate)

    c = sub.add_parser(
        "compare", help="IEHEC vs conventional valve-controlled circuit on the comparison cycle",
        description="Run both circuits on the thesis 7.4 comparison cycle (each cylinder 0.2 m in 5 s "
                    "and back), print and save the energy per phase with its breakdown, the ratio, the "
                    "physical bound, the reached targets, and the Fig. 7.7-7.12 analogues.")
    c.add_argument("--cycle", default="comparison", choices=["comparison"], help="work cycle")
    c.add_argument("--iehec-model", default="models/iehec_mass.toml", metavar="FILE")
    c.add_argument("--conventional-model", default="models/conventional_mass.toml", metavar="FILE")
    c.add_argument("--gains", default=DEFAULT_GAINS, metavar="FILE")
    c.add_argument("--out", default="out/compare", metavar="DIR")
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
    lz.add_argument("--speed", type=float, default=0.05, help="piston speed [m/s] (+ extends)")
    lz.add_argument("--position", type=float, default=0.25, help="piston position [m]")
    lz.add_argument("--input", action="append", help="input name (default iehec.omega_ref); repeatable")
    lz.add_argument("--output", action="append", help="output or state name (default <cyl>.v); repeatable")
    lz.add_argument("--full", action="store_true", help="keep every state (no quasi-static positions)")
    lz.add_argument("--reduce", type=int, metavar="N", help="balanced truncation to N states")
    lz.add_argument("--gains", default=DEFAULT_GAINS, metavar="FILE")
    lz.add_argument("--out", default="out/linearize", metavar="DIR")
    lz.set_defaults(func=_cmd_linearize)

    tu = sub.add_parser(
        "tune", help="tune the velocity PI over an operating grid (spec file under design/)",
        description="Trim and linearise at every grid point, tune (MIGO / phase margin / SIMC / "
                    "cycle IAE), verify on the nonlinear model, write gains, tables and figures.")
    tu.add_argument("spec", help="tuning spec, e.g. design/tune_velocity_pi.toml")
    tu.add_argument("--out", default="out/tune", metavar="DIR")
    tu.add_argument("--no-verify", action="store_true", help="skip the nonlinear verification")
    tu.set_defaults(func=_cmd_tune)

    rp = sub.add_parser("report", help="run every study and write a self-contained report",
                        description="Run every study under studies/ (progress per study) and write PNG/PDF "
                                    "figures, CSV tables and index.html into DIR.")
    rp.add_argument("--out", default="report", metavar="DIR")
    rp.add_argument("--quick", action="store_true", help="coarse settings (a few minutes)")
    rp.add_argument("--studies", metavar="DIR", help="folder of the study files (default: studies/)")
    rp.add_argument("--only", action="append", metavar="STUDY", help="run only this study; repeatable")
    rp.set_defaults(func=_cmd_report)

    sw = sub.add_parser("sweep", help="run a parameter sweep (local process pool or a Dask cluster)",
                        description="Run every case of a sweep spec (TOML) on a local process pool, or on a "
                                    "dask.distributed cluster with --scheduler (needs pip install "
                                    "'iehec-ocp[dask]'); one row per case, failed cases with their error.")
    sw.add_argument("spec", help="sweep spec, e.g. studies/sweep_payload.toml")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="'local' or a dask scheduler address tcp://host:port")
    sw.add_argument("--workers", type=int, help="number of local worker processes")
    sw.add_argument("--out", default="out/sweep", metavar="DIR")
    sw.set_defaults(func=_cmd_sweep)

    from iehec_ocp.apps.optimize_cli import add_optimize_parser

    add_optimize_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``iehec-ocp`` console script."""
    from iehec_ocp.io.errors import InputFileError
    from iehec_ocp.simulation.simulator import SimulationError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (InputFileError, SimulationError, ValueError, KeyError, FileNotFoundError,
            ImportError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"iehec-ocp {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
