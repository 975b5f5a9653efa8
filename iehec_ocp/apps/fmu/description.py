"""``modelDescription.xml`` (FMI 2.0) of an :class:`~iehec_ocp.apps.fmu.variables.FmuModel`.

The model structure comes from the exact structural sparsity of the CasADi
expressions: ``<Derivatives>`` and ``<Outputs>`` list, per unknown, the states
and inputs its Jacobian row depends on; ``<InitialUnknowns>`` add the
parameters.  The FMU provides directional derivatives of those Jacobians
(``fmi2GetDirectionalDerivative``, forward mode of the same expressions).
"""

from __future__ import annotations

import os
import time
import xml.etree.ElementTree as ET

import casadi as ca

from iehec_ocp.apps.fmu.fmi_units import BASE_UNITS, DISPLAY_UNITS, base_exponents
from iehec_ocp.apps.fmu.variables import FmuModel, FmuVariable

__all__ = ["model_description_xml", "dependencies", "GENERATION_TOOL"]

GENERATION_TOOL = f"iehec-ocp (CasADi {ca.__version__} code generation)"

#: Display unit chosen when the model file gives none.
_DEFAULT_DISPLAY = {"Pa": "bar", "m^3/s": "L/min", "rad/s": "rpm"}


def _num(v: float) -> str:
    return repr(float(v))


def _rows(expr: ca.SX, var: ca.SX) -> list[list[int]]:
    """Column indices of the structural non-zeros of each row of ``d expr / d var``."""
    rows: list[list[int]] = [[] for _ in range(expr.numel())]
    if expr.numel() and var.numel():
        r, c = ca.jacobian_sparsity(expr, var).get_triplet()
        for i, j in zip(r, c, strict=True):
            rows[i].append(j)
    return rows


def dependencies(model: FmuModel) -> dict[str, list[tuple[FmuVariable, list[int]]]]:
    """The ``<ModelStructure>`` lists: ``"outputs"``, ``"derivatives"``, ``"initial"`` -> (unknown, indices).

    Indices are the 1-based ``<ModelVariables>`` positions of the states and
    inputs (and, for initial unknowns, parameters) each unknown depends on.

    Parameters
    ----------
    model : FmuModel
        The variables and expressions.

    Returns
    -------
    dict
        List name -> (unknown, indices of what it depends on).
    """
    states, inputs, params = model.block("state"), model.block("input"), model.block("parameter")
    known = [v.index for v in states + inputs]
    known_p = known + [v.index for v in params]
    z = ca.vertcat(model.x, model.u)
    zp = ca.vertcat(model.x, model.u, model.p)
    d_rows, y_rows = _rows(model.xdot, z), _rows(model.y, z)
    d_rows_p, y_rows_p = _rows(model.xdot, zp), _rows(model.y, zp)
    out: dict[str, list[tuple[FmuVariable, list[int]]]] = {"outputs": [], "derivatives": [], "initial": []}
    outputs = iter(range(model.y.numel()))
    for v in model.variables:
        if v.block == "state" and v.causality == "output":
            out["outputs"].append((v, [v.index]))
        elif v.block == "output":
            k = next(outputs)
            out["outputs"].append((v, sorted(known[j] for j in y_rows[k])))
            out["initial"].append((v, sorted(known_p[j] for j in y_rows_p[k])))
        elif v.block == "derivative":
            k = v.derivative_of - 1
            out["derivatives"].append((v, sorted(known[j] for j in d_rows[k])))
            out["initial"].append((v, sorted(known_p[j] for j in d_rows_p[k])))
    out["initial"].sort(key=lambda e: e[0].index)
    return out


def _units(model: FmuModel, root: ET.Element) -> None:
    used = sorted({v.unit for v in model.variables if v.unit})
    if not used:
        return
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in used:
        u = ET.SubElement(defs, "Unit", name=unit)
        exps = base_exponents(unit)
        if exps is not None:
            ET.SubElement(u, "BaseUnit", {b: str(exps[b]) for b in BASE_UNITS if b in exps})
        for name, factor in DISPLAY_UNITS.get(unit, {}).items():
            ET.SubElement(u, "DisplayUnit", name=name, factor=_num(factor))


def _variable(parent: ET.Element, v: FmuVariable) -> None:
    attrs = {"name": v.name, "valueReference": str(v.vr)}
    if v.description:
        attrs["description"] = v.description
    attrs["causality"] = v.causality
    attrs["variability"] = v.variability
    if v.initial:
        attrs["initial"] = v.initial
    sv = ET.SubElement(parent, "ScalarVariable", attrs)
    real: dict[str, str] = {}
    if v.unit:
        real["unit"] = v.unit
        display = v.display_unit or _DEFAULT_DISPLAY.get(v.unit, "")
        if display in DISPLAY_UNITS.get(v.unit, {}):
            real["displayUnit"] = display
    if v.derivative_of is not None:
        real["derivative"] = str(v.derivative_of)
    if v.nominal is not None and v.nominal > 0:
        real["nominal"] = _num(v.nominal)
    if v.start is not None:
        real["start"] = _num(v.start)
    ET.SubElement(sv, "Real", real)


def _interfaces(model: FmuModel, root: ET.Element, sources: list[str]) -> None:
    common = {"modelIdentifier": model.identifier, "needsExecutionTool": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
              "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
              "providesDirectionalDerivative": "true"}
    if "me" in model.kinds:
        me = ET.SubElement(root, "ModelExchange", {**common, "completedIntegratorStepNotNeeded": "true"})
        _source_files(me, sources)
    if "cs" in model.kinds:
        cs = ET.SubElement(root, "CoSimulation", {
            **common, "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false"})
        _source_files(cs, sources)


def _source_files(parent: ET.Element, sources: list[str]) -> None:
    if sources:
        files = ET.SubElement(parent, "SourceFiles")
        for s in sources:
            ET.SubElement(files, "File", name=s)


def model_description_xml(model: FmuModel, guid: str, sources: list[str]) -> str:
    """The text of ``modelDescription.xml``.

    Parameters
    ----------
    model : FmuModel
        The variables and expressions.
    guid : str
        The FMU's GUID (also compiled into the binary, checked at instantiation).
    sources : list of str
        C files under ``sources/`` to list for importers that compile (empty: none).

    Returns
    -------
    str
        The XML document.
    """
    stamp = float(os.environ.get("SOURCE_DATE_EPOCH", time.time()))
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.system.name, "guid": guid, "description": model.description,
        "generationTool": GENERATION_TOOL,
        "generationDateAndTime": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(stamp)),
        "variableNamingConvention": model.naming, "numberOfEventIndicators": "0"})
    _interfaces(model, root, sources)
    _units(model, root)
    ET.SubElement(root, "DefaultExperiment", startTime="0", tolerance=_num(model.tolerance), stepSize="0.001")
    mv = ET.SubElement(root, "ModelVariables")
    for v in model.variables:
        _variable(mv, v)
    ms = ET.SubElement(root, "ModelStructure")
    deps = dependencies(model)
    for tag, key in (("Outputs", "outputs"), ("Derivatives", "derivatives"), ("InitialUnknowns", "initial")):
        if deps[key]:
            el = ET.SubElement(ms, tag)
            for v, idx in deps[key]:
                ET.SubElement(el, "Unknown", index=str(v.index), dependencies=" ".join(map(str, idx)))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
