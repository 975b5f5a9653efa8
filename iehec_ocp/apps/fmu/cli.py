"""``iehec-ocp export-fmu`` and ``iehec-ocp export-controller``.

Errors (bad model file, gains file, option, unsupported model feature,
missing compiler) raise exceptions the main command line prints as one line
with exit status 2.
"""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.io.bundled import DEFAULT_GAINS, bundled_file

__all__ = ["add_fmu_parsers", "run_export_fmu", "run_export_controller", "DEFAULT_GAINS"]


def run_export_fmu(args) -> int:
    """``export-fmu``: write the FMU, print one summary line (and FMPy's verdict with --check).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``export-fmu`` arguments.

    Returns
    -------
    int
        Exit status 0 (errors are raised).
    """
    from iehec_ocp.apps.fmu.errors import FmuExportError
    from iehec_ocp.apps.fmu.export import export_fmu

    out = args.out or f"{Path(args.model).stem}{'' if args.loop == 'none' else '_' + args.loop.replace('-', '_')}.fmu"
    gains = args.gains if args.loop != "none" else None
    result = export_fmu(args.model, out, loop=args.loop, gains=gains, kind=args.kind, source_only=args.source_only,
                        energies=args.energies, optimization=f"-O{args.opt}")
    print(result.summary())
    if args.check:
        from iehec_ocp.apps.fmu.fmpy_run import validate_with_fmpy

        problems = validate_with_fmpy(result.path)
        if problems:
            raise FmuExportError(f"{result.path}: FMPy finds the FMU invalid: " + "; ".join(problems))
        print("FMPy validates it: no problems")
    return 0


def run_export_controller(args) -> int:
    """``export-controller``: write the plain-C velocity PI (and build its example with --build).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``export-controller`` arguments.

    Returns
    -------
    int
        Exit status 0 (errors are raised).
    """
    from iehec_ocp.apps.fmu.controller import build_example, export_velocity_pi_c
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.io.output_folder import OutputFolder

    folder = OutputFolder(args.out, command="export-controller")
    plant = load_model(args.model).system
    gains = load_gains(args.gains)
    with folder as tmp:  # the sources (and the example built from them) whole, or --out as it was
        code = export_velocity_pi_c(plant, gains, tmp, name=args.name, source=args.model)
        exe = folder.final(build_example(code)) if args.build else None
    print(f"wrote {', '.join(code.files)} in {folder.dest} (cylinders {', '.join(code.law.cylinders)}; "
          f"valves {', '.join(code.law.valves)})")
    if exe is not None:
        print(f"built {exe} with -Wall -Werror")
    return 0


def _output_folder(text: str) -> str:
    from iehec_ocp.apps.simulate_cli import output_folder_option

    return output_folder_option(text)


def add_fmu_parsers(sub) -> None:
    """Add ``export-fmu`` and ``export-controller`` to an ``argparse`` sub-parser collection.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The collection (from ``add_subparsers``).
    """
    from iehec_ocp.apps.fmu.options import ENERGY_CHOICES, KIND_CHOICES, LOOP_CHOICES

    e = sub.add_parser(
        "export-fmu", help="export a model file (optionally with its controllers) as an FMI 2.0 FMU",
        description="Build an FMI 2.0 FMU from MODEL: C code CasADi generates for f, h, the Jacobian and the "
                    "directional derivatives, compiled with the system C compiler into binaries/<platform>/, "
                    "its sources always included (--source-only: sources only, no compiler needed). Model "
                    "Exchange (--kind me, the default), Co-Simulation with an embedded Rodas3 solver (cs) or "
                    "both; integrated electric energies as extra states E.electric.* [J].")
    e.add_argument("model", help="model file (TOML), e.g. models/iehec_mass.toml")
    e.add_argument("--loop", default="none", choices=LOOP_CHOICES,
                   help="none: the circuit (inputs shaft speed reference, valve commands); velocity-pi: the "
                        "velocity PI with flow feed-forward closed (inputs <cyl>.v_ref and valve commands); "
                        "position: the position loop on top (inputs <cyl>.v_avg); default none")
    e.add_argument("--gains", default=str(bundled_file(DEFAULT_GAINS)), metavar="FILE",
                   help=f"PI gains file for the closed loops (default: the bundled {DEFAULT_GAINS})")
    e.add_argument("--kind", default="me", choices=list(KIND_CHOICES),
                   help="me: Model Exchange; cs: Co-Simulation (embedded Rodas3); both (default: me)")
    e.add_argument("--out", metavar="NAME.fmu", help="FMU to write; its stem is the model identifier "
                                                      "(default: <model>[_<loop>].fmu)")
    e.add_argument("--source-only", action="store_true", help="a source-code FMU: no binary, no compiler needed")
    e.add_argument("--energies", default="electric", choices=list(ENERGY_CHOICES),
                   help="power outputs integrated as extra states E.<output>: electric (default), all "
                        "(every energy and volume account) or none")
    e.add_argument("--opt", default="1", choices=["0", "1", "2", "3"], help="C optimisation level (default 1)")
    e.add_argument("--check", action="store_true", help="validate the FMU with FMPy (pip install fmpy)")
    e.set_defaults(func=run_export_fmu)

    c = sub.add_parser(
        "export-controller", help="write the velocity PI with feed-forward as plain C for embedded targets",
        description="Write the IEHEC velocity PI with flow feed-forward of MODEL as plain C (CasADi code "
                    "generation) with a header, an example main and a Makefile (-Wall -Werror).")
    c.add_argument("model", help="model file of an IEHEC circuit")
    c.add_argument("--gains", default=str(bundled_file(DEFAULT_GAINS)), metavar="FILE",
                   help=f"PI gains (default: the bundled {DEFAULT_GAINS})")
    c.add_argument("--out", default="out/controller", type=_output_folder, metavar="DIR",
                   help="output folder, replaced whole when everything is written (default out/controller)")
    c.add_argument("--name", default="iehec_velocity_pi", help="C prefix of every symbol")
    c.add_argument("--build", action="store_true", help="compile the example with -Wall -Werror")
    c.set_defaults(func=run_export_controller)
