"""Exporting a model file (or a :class:`~iehec_ocp.model.system.SystemModel`) as an FMI 2.0 FMU.

The pipeline: the system (plant or closed loop, :mod:`~iehec_ocp.apps.fmu.loops`)
-> its FMI variables (:mod:`~iehec_ocp.apps.fmu.variables`) -> C code that
CasADi generates for ``f``, ``h``, the directional derivatives and the
Jacobian, plus the wrapper (:mod:`~iehec_ocp.apps.fmu.codegen`) -> the
system C compiler (:mod:`~iehec_ocp.apps.fmu.build`) -> ``modelDescription.xml``
(:mod:`~iehec_ocp.apps.fmu.description`) -> the ``.fmu`` archive, which always
carries its sources too, so another platform can compile it.
"""

from __future__ import annotations

import html
import re
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from iehec_ocp.apps.fmu.build import compile_binary, find_compiler, pack_fmu, platform_folder
from iehec_ocp.apps.fmu.catalogue import VariableInfo, model_file_catalogue
from iehec_ocp.apps.fmu.codegen import generate_sources
from iehec_ocp.apps.fmu.description import model_description_xml
from iehec_ocp.apps.fmu.errors import FmuExportError
from iehec_ocp.apps.fmu.loops import exported_system
from iehec_ocp.apps.fmu.options import ENERGY_CHOICES, KIND_CHOICES
from iehec_ocp.apps.fmu.variables import FmuModel, build_fmu_model
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.system import QUADRATURE_PREFIXES, SystemModel
from iehec_ocp.simulation.simulator import recommended_tolerance

__all__ = ["FmuExport", "export_fmu", "export_system_fmu", "KINDS", "ENERGIES", "FMU_TOLERANCE", "model_identifier"]

#: ``--kind`` choices and the FMI interfaces each gives.
KINDS: dict[str, tuple[str, ...]] = {"me": ("me",), "cs": ("cs",), "both": ("me", "cs")}
assert tuple(KINDS) == KIND_CHOICES, "the CLI's --kind choices (apps.fmu.options) must match"
#: ``--energies`` choices: the outputs integrated as extra states ``E.<name>``.
ENERGIES: dict[str, tuple[str, ...]] = {"electric": ("electric.",), "all": QUADRATURE_PREFIXES, "none": ()}
assert tuple(ENERGIES) == ENERGY_CHOICES, "the CLI's --energies choices (apps.fmu.options) must match"
#: Largest default tolerance of an FMU (its DefaultExperiment and solver.rtol).  Measured on the open-loop
#: check run (+-1500 rpm, lift / tilt / lift / tilt, 8 s, an end stop against the 250 bar relief in phase 3):
#: at 1e-4 FMPy's CVode ends 15 mm and our own CVODES 3.8 mm from the converged tilt position, at 1e-6
#: both are within 0.04 mm of it.
FMU_TOLERANCE = 1e-6


@dataclass
class FmuExport:
    """What an export wrote.

    Attributes
    ----------
    path : pathlib.Path
        The ``.fmu`` archive.
    model : FmuModel
        Its variables.
    guid : str
        Its GUID.
    binary : bool
        Whether it holds a compiled binary (else sources only).
    seconds : dict
        Wall time of the stages: ``codegen``, ``compile``, ``pack``, ``total`` [s].
    """

    path: Path
    model: FmuModel
    guid: str
    binary: bool
    seconds: dict[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        """One line for the command line.

        Returns
        -------
        str
            E.g. ``"wrote x.fmu: FMI 2.0 ME FMU ..."``.
        """
        m = self.model
        kinds = " + ".join({"me": "Model Exchange", "cs": "Co-Simulation"}[k] for k in m.kinds)
        energies = sum(1 for v in m.block("state") if v.name.startswith("E."))
        where = f"{platform_folder()[0]} binary + sources" if self.binary else "sources only"
        return (f"wrote {self.path}: FMI 2.0 {kinds} FMU {m.identifier} of {m.system.name} "
                f"({m.count('state')} states incl. {energies} energies, {m.count('input')} inputs, "
                f"{m.count('parameter')} parameters, {m.count('output')} outputs; {where}) "
                f"in {self.seconds.get('total', 0.0):.1f} s")


def model_identifier(path: str | Path) -> str:
    """The FMI ``modelIdentifier`` for an archive path: its stem as a C identifier.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` path.

    Returns
    -------
    str
        A C identifier.
    """
    stem = re.sub(r"\W", "_", Path(path).stem)
    return stem if re.match(r"[A-Za-z_]", stem) else f"fmu_{stem}"


def _documentation(m: FmuModel) -> str:
    rows = "".join(f"<tr><td>{html.escape(v.name)}</td><td>{v.causality}</td><td>{html.escape(v.unit)}</td>"
                   f"<td>{html.escape(v.description)}</td></tr>" for v in m.variables if v.block != "derivative")
    return (f"<html><head><meta charset='utf-8'><title>{html.escape(m.system.name)}</title></head><body>"
            f"<h1>{html.escape(m.system.name)}</h1><p>{html.escape(m.description)}</p>"
            "<p>Co-Simulation: the embedded solver is Rodas3 (L-stable Rosenbrock, order 3, exact Jacobian), "
            "inputs held over each communication step; settings solver.rtol, solver.max_step, "
            "solver.fixed_step.</p><table border='1'><tr><th>name</th><th>causality</th><th>unit</th>"
            f"<th>description</th></tr>{rows}</table></body></html>")


def export_system_fmu(system: SystemModel, out: str | Path, *, kind: str = "me", source_only: bool = False,
                      catalogue: Mapping[str, VariableInfo] | None = None, energies: str = "electric",
                      constants: Mapping[str, tuple[float, str, str]] | None = None, description: str = "",
                      optimization: str = "-O1", source: str = "") -> FmuExport:
    """Export a :class:`SystemModel` as an FMU.

    Parameters
    ----------
    system : SystemModel
        The model (plant or closed loop).
    out : str or path-like
        The ``.fmu`` to write; its stem is the model identifier.
    kind : str
        ``"me"`` (Model Exchange), ``"cs"`` (Co-Simulation with the embedded
        Rodas3 solver) or ``"both"``.
    source_only : bool
        Write a source-code FMU (no compiler needed here).
    catalogue : mapping, optional
        Variable descriptions (:func:`~iehec_ocp.apps.fmu.catalogue.model_file_catalogue`).
    energies : str
        Outputs integrated as extra states: ``"electric"``, ``"all"`` or ``"none"``.
    constants : mapping, optional
        Informative constants (name -> (value, unit, description)).
    description : str
        Model description.
    optimization : str
        C compiler optimisation flag.
    source : str
        Where the system comes from, for messages (default: its name).

    Returns
    -------
    FmuExport
        The archive written, its variables, GUID and timings.

    Raises
    ------
    FmuExportError
        For a bad option, a model feature an FMU cannot carry, a missing C
        compiler or a compiler failure.
    """
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuExportError(f"--out {out}: the file name must end in .fmu")
    if kind not in KINDS:
        raise FmuExportError(f"--kind {kind!r}: allowed {list(KINDS)}")
    if energies not in ENERGIES:
        raise FmuExportError(f"--energies {energies!r}: allowed {list(ENERGIES)}")
    compiler = None if source_only else find_compiler()
    t0 = time.perf_counter()
    model = build_fmu_model(system, model_identifier(out), kinds=KINDS[kind], catalogue=catalogue,
                            energy_prefixes=ENERGIES[energies], constants=constants,
                            description=description or system.name,
                            tolerance=min(recommended_tolerance(system), FMU_TOLERANCE), source=source)
    seconds = {}
    with tempfile.TemporaryDirectory(prefix="iehec_fmu_") as tmp:
        sources = generate_sources(model, Path(tmp) / "sources")
        seconds["codegen"] = time.perf_counter() - t0
        binary = None
        if not source_only:
            binary = compile_binary(sources, model.identifier, Path(tmp) / "binaries", optimization=optimization,
                                    compiler=compiler)
        seconds["compile"] = time.perf_counter() - t0 - seconds["codegen"]
        xml = model_description_xml(model, sources.guid, list(sources.compile_units))
        pack_fmu(out, xml, sources, binary, _documentation(model))
    seconds["total"] = time.perf_counter() - t0
    seconds["pack"] = seconds["total"] - seconds["codegen"] - seconds["compile"]
    return FmuExport(out, model, sources.guid, binary is not None, seconds)


def export_fmu(model_path: str | Path, out: str | Path, *, loop: str = "none", gains: str | Path | None = None,
               kind: str = "me", source_only: bool = False, energies: str = "electric",
               optimization: str = "-O1") -> FmuExport:
    """Export a model file as an FMU: ``iehec-ocp export-fmu MODEL ... --out NAME.fmu``.

    Parameters
    ----------
    model_path : str or path-like
        The model file (TOML).
    out : str or path-like
        The ``.fmu`` to write.
    loop : str
        ``"none"`` (the circuit), ``"velocity-pi"`` or ``"position"``
        (:mod:`~iehec_ocp.apps.fmu.loops`).
    gains : str or path-like, optional
        PI gains file for the closed loops.
    kind : str, optional
        As in :func:`export_system_fmu`: ``"me"``, ``"cs"`` or ``"both"``.
    source_only : bool, optional
        As in :func:`export_system_fmu`: write a source-code FMU.
    energies : str, optional
        As in :func:`export_system_fmu`: ``"electric"``, ``"all"`` or ``"none"``.
    optimization : str, optional
        As in :func:`export_system_fmu`: C compiler optimisation flag.

    Returns
    -------
    FmuExport
        The archive written, its variables, GUID and timings.

    Raises
    ------
    ModelFileError
        For a bad model file.
    FmuExportError
        See :func:`export_system_fmu`; also a loop the circuit cannot have.
    """
    mf = load_model(model_path)
    exported = exported_system(mf.system, loop, gains=gains, source=str(model_path))
    catalogue = {**model_file_catalogue(mf), **exported.catalogue}
    text = mf.data["model"].get("description", mf.name)
    description = f"{text} (model file {model_path})" + (f"; {exported.description}" if exported.description
                                                          else "") + "; exported by iehec-ocp from its CasADi model"
    return export_system_fmu(exported.system, out, kind=kind, source_only=source_only, catalogue=catalogue,
                             energies=energies, constants=exported.constants, description=description,
                             optimization=optimization, source=str(model_path))
