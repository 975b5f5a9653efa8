"""``iehec-ocp simulate``: a model file on a work cycle or a schedule file, its results and energy account.

The options are added by :func:`add_simulate_parser`; the run is :func:`cmd_simulate`.  Only what a run
needs is imported (no matplotlib without figures, no optimiser): see ``tests/test_simulate_speed.py``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path

from iehec_ocp.io.bundled import DEFAULT_GAINS, DEFAULT_MODEL, bundled_file

__all__ = ["add_simulate_parser", "cmd_simulate", "build_run", "write_simulation_outputs", "number_option",
           "output_folder_option", "gains_option", "DEFAULT_GAINS", "JIT_HELP", "SIMULATION_DT"]

#: ``--jit`` help: what the compile cache buys end to end (measured by benchmarks/bench_simulate.py).
JIT_HELP = ("use the model compiled to C, compiled once per model and compiler flags into the per-user cache "
            "($IEHEC_OCP_CACHE or ~/.cache/iehec-ocp) and reused by every later run. Measured end to end "
            "(benchmarks/bench_simulate.py, 2 shared cores): the first run compiles for about 0.8 s; then the 20 s "
            "thesis cycle takes 1.2 s instead of 1.9 s (integration 0.66 s instead of 1.45 s), while a short run such "
            "as the 8 s open-loop one gains nothing end to end (0.25 s either way: imports and model building "
            "dominate; integration 0.02 s instead of 0.04 s)")


def number_option(allowed: str, lo: float | None = None, hi: float | None = None, *, closed: bool = False,
            integer: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number (an integer) in ``(lo, hi)`` (``[lo, hi]`` if ``closed``).

    A bad value is an argparse error (exit status 2, the option, the value and ``allowed``).

    Parameters
    ----------
    allowed : str
        What is allowed, in words (quoted in the error).
    lo : float, optional
        Lower bound (None: none).
    hi : float, optional
        Upper bound (None: none).
    closed : bool, optional
        Include the bounds.
    integer : bool, optional
        Require an integer.

    Returns
    -------
    callable
        The parser of the option's value.
    """
    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}; "
                                             f"allowed: {allowed}") from None
        above = lo is None or (value >= lo if closed else value > lo)
        below = hi is None or (value <= hi if closed else value < hi)
        if not (math.isfinite(value) and above and below):
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: {allowed}")
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def output_folder_option(text: str) -> str:
    """An argparse ``type`` for ``--out``: a folder a run may replace whole.

    Checked by :func:`~iehec_ocp.io.output_folder.check_output_folder`; a bad one is an argparse error (exit 2).

    Parameters
    ----------
    text : str
        The option's value.

    Returns
    -------
    str
        ``text`` unchanged.
    """
    from iehec_ocp.io.output_folder import check_output_folder

    try:
        check_output_folder(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


output_folder_option.__name__ = "folder"


def gains_option(parser: argparse.ArgumentParser, help: str = "PI gains file") -> None:
    """Add ``--gains FILE`` with the bundled thesis gains as its default (found beside the package).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The (sub-)parser.
    help : str, optional
        Help text of the option.
    """
    parser.add_argument("--gains", default=str(bundled_file(DEFAULT_GAINS)), metavar="FILE",
                        help=f"{help} (default: the bundled {DEFAULT_GAINS})")


def build_run(args):
    """Model, system to integrate, schedule, duration and cycle of ``simulate`` (imports only what it needs).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``simulate`` arguments.

    Returns
    -------
    model : ModelFile
        The model file read.
    system : SystemModel
        The system to integrate (plant or closed loop).
    schedule : Schedule
        The inputs.
    duration : float
        Simulated time [s].
    cycle : Cycle or None
        The built-in cycle, None for a schedule file.
    """
    from iehec_ocp.io.model_file import load_model

    model = load_model(args.model)
    plant = model.system
    topology = plant.topology
    if args.schedule:
        from iehec_ocp.io.schedule import Schedule

        schedule = Schedule.from_csv(args.schedule)
        duration = args.duration or float(schedule.times[-1] - schedule.times[0]) or 1.0
        system = plant
        if any(n.endswith(".v_ref") for n in schedule.values):
            from iehec_ocp.control.gains import load_gains
            from iehec_ocp.control.velocity_pi import close_velocity_loop

            system = close_velocity_loop(plant, load_gains(args.gains))
        _validate_schedule(args, plant, system, schedule)
        return model, system, schedule, duration, None
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.control.position import close_iehec_position_loop, close_valve_position_loop
    from iehec_ocp.control.velocity_pi import close_velocity_loop
    from iehec_ocp.model.topology import iehec_topology
    from iehec_ocp.simulation.cycles import comparison_cycle_conventional, comparison_cycle_iehec, thesis_cycle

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


def _validate_schedule(args, plant, system, schedule) -> None:
    """The schedule file against the system it drives, before anything is written (names the file)."""
    from iehec_ocp.io.validation import validate_run

    iehec = plant.topology.iehec
    v_refs = tuple(f"{c.name}.v_ref" for c in iehec.cylinders) if iehec is not None else ()
    hint = (f"the velocity PI sets {iehec.pump}.omega_ref when the schedule has <cylinder>.v_ref columns; give "
            f"either {iehec.pump}.omega_ref (open loop) or {', '.join(v_refs)}, not both") if iehec is not None else ""
    validate_run(system, schedule, path=args.schedule, params_path=args.model,
                 extra_inputs=v_refs if system is plant else (), closed_hint=hint)


#: Sample spacing of the simulation itself when the files are coarser (figures, energy split) [s].
SIMULATION_DT = 1e-3


def _formats(text: str) -> list[str]:
    """The ``--format`` list, checked (Parquet only with pyarrow)."""
    from iehec_ocp.io.tables import FORMATS, parquet_available

    chosen = list(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise ValueError(f"--format {text!r}: choose from {', '.join(FORMATS)} (comma-separated)")
    if "parquet" in chosen and not parquet_available():
        raise ValueError("--format parquet needs pyarrow: pip install pyarrow (or choose csv or npz)")
    return chosen


def write_simulation_outputs(out: Path, result, account, *, formats, columns: str, dt: float | None,
                             compress: bool = False) -> list[Path]:
    """Every file of ``simulate`` except the figures: results in each format, the energy account.

    Parameters
    ----------
    out : Path
        Output folder (created).
    result : SimulationResult
        The run.
    account : EnergyAccount
        Its energy account.
    formats : sequence of str
        ``csv``, ``npz``, ``parquet``.
    columns : str
        Columns of the CSV and Parquet tables (``main``, ``all`` or patterns).
    dt : float or None
        Sample spacing of the results files [s].
    compress : bool
        Deflate the NPZ archive.

    Returns
    -------
    list of Path
        The files written, each whole (:mod:`iehec_ocp.io.files`).
    """
    out.mkdir(parents=True, exist_ok=True)
    sampled = result.sampled(dt)
    files = []
    if "csv" in formats:
        files.append(sampled.to_csv(out / "results.csv", columns=columns))
    if "npz" in formats:
        files.append(sampled.to_npz(out / "results.npz", compress=compress))
    if "parquet" in formats:
        files.append(sampled.to_parquet(out / "results.parquet", columns=columns))
    from iehec_ocp.io.files import write_atomic

    files.append(account.to_csv(out / "energy.csv"))
    files.append(write_atomic(out / "energy.txt", account.table() + "\n"))
    return files


def _simulation_figures(args, system, model, result, cycle, out: Path) -> dict:
    """The figures of ``simulate`` (matplotlib is imported here only)."""
    load = model.system.topology.load
    figs = {}
    if "iehec.P_el" in system.output_index and system is not model.system:
        from iehec_ocp.apps.plotting import thesis_figures

        figs = thesis_figures(result, out / "figures")
    if load is not None and load.kind == "crane":
        from iehec_ocp.apps.crane_figures import crane_figures
        from iehec_ocp.simulation.joystick_cycles import JoystickCycle, path_tracking_error

        joystick = cycle if isinstance(cycle, JoystickCycle) else None
        figs.update(crane_figures(result, out / "figures", cycle=joystick))
        if joystick is not None and not args.quiet:
            print(f"path tracking: {path_tracking_error(result, joystick)}")
    return figs


def cmd_simulate(args) -> int:
    """Run ``simulate``: integrate, print the energy account, write the tables and figures into ``--out``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``simulate`` arguments.

    Returns
    -------
    int
        Exit status 0 (errors are raised).
    """
    import math

    from iehec_ocp.simulation.energy import energy_account
    from iehec_ocp.simulation.simulator import Simulator

    formats = _formats(args.format)
    if not args.dt_out > 0:
        raise ValueError(f"--dt-out must be > 0 s, got {args.dt_out}")
    model, system, schedule, duration, cycle = build_run(args)
    from iehec_ocp.simulation.columns import select_columns

    select_columns(system, args.columns)  # a bad --columns is refused before the run, not after it
    cycle_name = cycle.name if cycle is not None else Path(args.schedule).stem
    from iehec_ocp.io.output_folder import OutputFolder

    folder = OutputFolder(args.out, command="simulate")
    if not args.quiet:
        print(f"model {model.name} ({args.model}): {system.nx} states, {system.nu} inputs; "
              f"cycle {cycle_name}, {duration:g} s" + (" with the velocity PI" if system is not model.system else ""))
    sim_dt = args.dt_out / math.ceil(args.dt_out / SIMULATION_DT - 1e-9)  # files' spacing a multiple of it
    sim = Simulator(system, rtol=args.rtol, atol=args.atol, dt_out=sim_dt, jit=args.jit)
    t0 = time.perf_counter()
    result = sim.run(schedule, duration, progress=not args.quiet, validate=not args.schedule)
    wall = time.perf_counter() - t0
    acc = energy_account(result)
    with folder as tmp:  # the whole folder or nothing: replaces --out only when everything is written
        files = write_simulation_outputs(tmp, result, acc, formats=formats, columns=args.columns, dt=args.dt_out,
                                         compress=args.compress)
        figs = {} if args.no_figures else _simulation_figures(args, system, model, result, cycle, tmp)
        files = [folder.final(f) for f in files]
    out = folder.dest
    if not args.quiet:
        jit = ""
        if sim.library is not None:
            jit = "; model compiled now into" if sim.library.compiled else "; compiled model from"
            jit += f" {sim.library.path}"
        print(f"simulated {duration:g} s in {wall:.3f} s wall ({result.stats['nsteps']} steps, "
              f"rtol {sim.rtol:g}, atol {sim.atol:g}{jit})")
        print(acc.table())
        print(f"wrote {', '.join(str(f) for f in files)}"
              + (f" and {2 * len(figs)} figure files in {out}/figures" if figs else ""))
    return 0


def add_simulate_parser(sub) -> None:
    """The ``simulate`` sub-command and its options.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The collection (from ``add_subparsers``).
    """
    s = sub.add_parser(
        "simulate", help="simulate a model file on a work cycle or a schedule file",
        description="Simulate MODEL on the thesis cycle (closed velocity loop) or on a "
                    "schedule file, write results (CSV, NPZ), the energy account and the "
                    "thesis Fig. 7.1-7.6 analogues into a new folder that replaces --out when the run "
                    "completed (a failed or interrupted run leaves --out as it was).")
    s.add_argument("model", nargs="?", default=str(bundled_file(DEFAULT_MODEL)),
                   help=f"model file (TOML); default: the bundled {DEFAULT_MODEL}")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--cycle", default="thesis", choices=["thesis", "comparison", "joystick"],
                   help="built-in work cycle: thesis (20 s, IEHEC), comparison (thesis 7.4, 10 s, both "
                        "circuits) or joystick (crane: the tip along a straight line and back, section 5.5); "
                        "default: thesis")
    g.add_argument("--schedule", metavar="FILE",
                   help="CSV schedule: column t [s] + one column per input (SI); with "
                        "<cyl>.v_ref columns the velocity PI is closed around the plant")
    s.add_argument("--duration", type=number_option("a number of seconds > 0", 0.0), metavar="S",
                   help="simulated time [s]")
    s.add_argument("--out", default="out", type=output_folder_option, metavar="DIR",
                   help="output folder, replaced whole when the run completes (default: out)")
    gains_option(s)
    s.add_argument("--rtol", type=number_option("a number in (0, 0.1)", 0.0, 0.1), default=None,
                   help="integrator relative tolerance (default: the model's converged one, "
                        "see the README's benchmarks)")
    s.add_argument("--atol", type=number_option("a number in (0, 0.1)", 0.0, 0.1), default=None,
                   help="absolute tolerance of the states scaled by their nominal magnitudes (each state's "
                        "absolute tolerance is ATOL x its nominal: 100 bar, 0.1 m, ...); default: the model's, "
                        "or RTOL when --rtol is given")
    s.add_argument("--dt-out", type=number_option("a number of seconds > 0", 0.0), default=0.01, metavar="S",
                   help="sample spacing of the results files [s] (default 0.01; the simulation itself, the "
                        "energy account and the figures use 1 ms or finer)")
    s.add_argument("--format", default="csv,npz", metavar="LIST",
                   help="results files, comma-separated: csv, npz, parquet (needs pyarrow); default csv,npz")
    s.add_argument("--columns", default="main", metavar="SPEC",
                   help="columns of the CSV/Parquet table: main (default: pressures, shaft speed, positions, "
                        "velocities, inputs, electric power, cumulative energies), all, or comma-separated "
                        "patterns such as 'lift.*,E.*' (the NPZ archive always holds every signal)")
    s.add_argument("--compress", action="store_true", help="deflate the NPZ archive (smaller, slower to write)")
    s.add_argument("--jit", action="store_true", help=JIT_HELP)
    s.add_argument("--no-figures", action="store_true", help="skip the figures")
    s.add_argument("--quiet", action="store_true", help="no progress bar or tables")
    s.set_defaults(func=cmd_simulate)
