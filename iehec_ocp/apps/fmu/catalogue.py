"""What the model file says about every variable: description, file key and provenance comment.

The model file reader keeps values, not comments (``tomllib`` drops them), so
the provenance notes of a model file (``# (T) thesis``, ``# (A) assumption``)
are read from the file text here: the comment on a key's line and the comment
on a table's header line.  Descriptions come from the component, load and
fluid declarations (:class:`~iehec_ocp.model.component.ParamSpec`,
``StateSpec``, ``InputSpec``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from iehec_ocp.io.model_file import FLUID_PARAMS, ModelFile
from iehec_ocp.model.units import SUFFIXES, split_key

__all__ = ["VariableInfo", "read_comments", "model_file_catalogue", "file_display_unit"]

_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


@dataclass(frozen=True)
class VariableInfo:
    """What is known about one variable from the model file.

    Attributes
    ----------
    description : str
        One line: what the variable is.
    source : str
        Where its value is set, e.g. ``"[components.lift] bore_mm = 100.0"``
        (empty for computed variables).
    comment : str
        The provenance comment on that line of the model file, if any.
    display_unit : str
        The engineering unit the file uses for it (``"bar"``, ``"mm"``), if any.
    unit : str
        SI unit as declared (``ParamSpec.si_unit``), if any.
    """

    description: str
    source: str = ""
    comment: str = ""
    display_unit: str = ""
    unit: str = ""

    def text(self) -> str:
        """The description attribute of the FMU: description, file source and provenance.

        Returns
        -------
        str
            The parts joined by ``"; "``.
        """
        parts = [self.description]
        if self.source:
            parts.append(f"model file {self.source}")
        if self.comment:
            parts.append(f"# {self.comment}")
        return "; ".join(p for p in parts if p)


def _strip_comment(line: str) -> tuple[str, str]:
    """Split a TOML line into its content and its trailing comment (``#`` outside strings)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[:i], line[i + 1:].strip()
    return line, ""


def read_comments(path: str | Path) -> dict[tuple[str, str], str]:
    """Trailing comments of a TOML file by ``(table, key)``; a table header's comment under key ``""``.

    Parameters
    ----------
    path : str or path-like
        The model file.

    Returns
    -------
    dict
        ``("components.lift", "bore_mm") -> "(P)"``, ``("components.lift", "") -> ...``.
    """
    out: dict[tuple[str, str], str] = {}
    table = ""
    for raw in Path(path).read_text().splitlines():
        content, comment = _strip_comment(raw)
        header = _HEADER.match(content)
        if header:
            table = header.group(1).strip()
            if comment:
                out[(table, "")] = comment
            continue
        key = _KEY.match(content)
        if key and comment:
            out[(table, key.group(1))] = comment
    return out


def file_display_unit(key: str) -> str:
    """The display unit of a model-file key's unit suffix (``"bore_mm"`` -> ``"mm"``), or ``""``.

    Parameters
    ----------
    key : str
        Model-file key, e.g. ``"bore_mm"``.

    Returns
    -------
    str
        The display unit, or ``""`` for a key without a unit suffix.
    """
    for suffix, (_, _, display) in SUFFIXES.items():
        if key.endswith(suffix) and len(key) > len(suffix):
            return display
    return ""


class _Reader:
    """Builds the catalogue of one model file."""

    def __init__(self, model: ModelFile):
        self.model = model
        self.data = model.data
        self.comments = read_comments(model.path)
        self.out: dict[str, VariableInfo] = {}

    def value_source(self, table: str, key: str) -> tuple[str, str]:
        node = self.data
        for part in table.split("."):
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict) and key in node:
            return f"[{table}] {key} = {node[key]!r}", self.comments.get((table, key), "")
        return "", ""

    def param(self, name: str, table: str, spec) -> None:
        source, comment = self.value_source(table, spec.key)
        desc = spec.description
        if not source and spec.optional:
            unit = f" {spec.si_unit}" if spec.si_unit and spec.si_unit != "-" else ""
            desc += f" (default {spec.default:g}{unit}, not set in the model file)"
        self.out[name] = VariableInfo(desc, source, comment, file_display_unit(spec.key) if source else "",
                                      spec.si_unit)

    def parameters(self) -> None:
        circuit = self.model.circuit
        for spec in FLUID_PARAMS:
            self.param(f"fluid.{split_key(spec.key)[0]}", "fluid", spec)
        for node in circuit.nodes:
            source, comment = self.value_source(f"nodes.{node}", "volume_L")
            self.out[f"{node}.volume"] = VariableInfo(
                f"fixed volume of node {node} (hose, line, dead volume)", source, comment, "L", "m^3")
        for comp in circuit.components:
            for spec in comp.parameter_specs():
                self.param(f"{comp.name}.{split_key(spec.key)[0]}", f"components.{comp.name}", spec)
        if circuit.load is not None:
            for spec in circuit.load.parameter_specs():
                slot, _, key = spec.key.rpartition(".")
                table = f"load.{slot}" if slot else "load"
                local = type(spec)(key, spec.description, spec.check, spec.si_unit, spec.optional, spec.default)
                self.param(f"load.{split_key(spec.key)[0]}", table, local)

    def states_and_inputs(self) -> None:
        circuit = self.model.circuit
        init = self.data.get("initial", {})
        for node in circuit.nodes:
            src, com = self.value_source("initial.pressures_bar", node)
            if not src and "pressure_bar" in init:
                src, com = self.value_source("initial", "pressure_bar")
            where = self.comments.get((f"nodes.{node}", "volume_L"), "")
            self.out[f"{node}.p"] = VariableInfo(
                f"gauge pressure of node {node}" + (f" ({where})" if where else ""), src, com)
        for comp in circuit.components:
            header = self.comments.get((f"components.{comp.name}", ""), "")
            what = f"[{comp.name}, {comp.kind}{': ' + header if header else ''}]"
            for s in comp.states():
                self.out[f"{comp.name}.{s.name}"] = VariableInfo(f"{s.description or s.name} {what}")
            for i in comp.inputs():
                self.out[f"{comp.name}.{i.name}"] = VariableInfo(f"{i.description or i.name} {what}")
        load = circuit.load
        if load is not None:
            for s in load.states():
                src, com = "", ""
                slot = s.name.split(".")[0]
                if s.name.endswith(".x"):
                    src, com = self.value_source(f"load.{slot}", "x0_mm")
                self.out[s.name] = VariableInfo(s.description or s.name, src, com)
            for i in load.inputs():
                self.out[i.name] = VariableInfo(i.description or i.name)


def model_file_catalogue(model: ModelFile) -> dict[str, VariableInfo]:
    """Description, file source and provenance comment of every parameter, state and input of a model file.

    Parameters
    ----------
    model : ModelFile
        A loaded model file (its text is re-read for the comments).

    Returns
    -------
    dict
        Variable name (as in the :class:`~iehec_ocp.model.system.SystemModel`) -> :class:`VariableInfo`.
    """
    reader = _Reader(model)
    reader.parameters()
    reader.states_and_inputs()
    return reader.out
