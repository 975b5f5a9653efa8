"""Model files (TOML): load, validate, convert units, save.

A model file holds the whole circuit: fluid, pressure nodes, components with
their ports and parameters, the mechanical load and the initial state.
Every numeric key is SI unless its suffix names an engineering unit
(:mod:`iehec_ocp.model.units`).  Loading validates everything and raises
:class:`ModelFileError`, whose message names the file, the key, the value
and what is allowed.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import tomli_w

from iehec_ocp.components import COMPONENT_TYPES
from iehec_ocp.io.errors import NO_VALUE, InputFileError, did_you_mean
from iehec_ocp.io.files import read_toml, write_atomic
from iehec_ocp.io.validation import RangeWarning, check_parameters
from iehec_ocp.loads.crane.load import CraneLoad
from iehec_ocp.loads.mass import MassLoad
from iehec_ocp.model.component import ParamSpec
from iehec_ocp.model.load import MechanicalLoad
from iehec_ocp.model.netlist import TANK, Circuit, NetlistError
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.units import split_key

__all__ = ["ModelFileError", "ModelFile", "load_model", "LOAD_TYPES", "register_load", "FLUID_PARAMS"]

#: Mechanical load types by the ``[load] type`` key.
LOAD_TYPES: dict[str, type[MechanicalLoad]] = {"mass": MassLoad, "crane": CraneLoad}

_TOP_KEYS = {"model", "fluid", "nodes", "initial", "components", "load"}
_MODEL_KEYS = {"name", "description", "circuit"}
_FLUID = (
    ParamSpec("rho", "oil density [kg/m^3]", "positive", "kg/m^3"),
    ParamSpec("beta_e_bar", "effective bulk modulus of every volume", "positive", "Pa"),
    ParamSpec("p_atm_bar", "atmospheric pressure (gauge -> absolute)", "positive", "Pa"),
    ParamSpec("p_cav_bar", "absolute-pressure scale of the cavitation floor", "positive", "Pa"),
    ParamSpec("dp_lin_bar", "laminar transition of orifice flows", "positive", "Pa"),
)
#: The ``[fluid]`` keys of a model file (descriptions and SI units, e.g. for exporters).
FLUID_PARAMS: tuple[ParamSpec, ...] = _FLUID


def register_load(cls: type[MechanicalLoad]) -> type[MechanicalLoad]:
    """Register a mechanical load class ``cls`` under its ``kind`` (usable as a decorator).

    Returns
    -------
    type
        The load class itself.
    """
    LOAD_TYPES[cls.kind] = cls
    return cls


class ModelFileError(InputFileError):
    """A model file that cannot be used; the message says where and why.

    Parameters
    ----------
    path : path-like
        The file.
    where : str
        The table and key, e.g. ``"[components.lift] bore_mm"`` (``""``: the whole file).
    message : str
        What is wrong.
    value, allowed : optional
        The offending value and what is allowed (see :class:`InputFileError`).
    """

    def __init__(self, path: str | os.PathLike, where: str, message: str, *, value=NO_VALUE, allowed: str = ""):
        super().__init__(message, path=path, key=where, value=value, allowed=allowed)

    @property
    def where(self) -> str:
        """The table and key (the ``key`` of :class:`InputFileError`)."""
        return self.key


def _suggest(key: str, allowed) -> str:
    return did_you_mean(key, allowed, n=2)


def _check_value(path, where: str, spec: ParamSpec, value) -> float:
    key = f"{where} {spec.key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelFileError(path, key, f"must be a number ({spec.description})", value=value)
    v = float(value)
    if not math.isfinite(v):
        raise ModelFileError(path, key, "must be finite", value=value)
    rule = spec.check
    bad = {
        "positive": (v <= 0, "must be > 0"),
        "nonnegative": (v < 0, "must be >= 0"),
        "fraction": (not 0 < v <= 1, "must be in (0, 1]"),
        "sign": (v not in (-1.0, 1.0), "must be +1 or -1"),
        "any": (False, ""),
    }[rule]
    if bad[0]:
        raise ModelFileError(path, key, f"{bad[1]} ({spec.description})", value=value)
    return v * split_key(spec.key)[1]


def _read_params(path, where: str, table: dict, specs, extra_allowed=()) -> dict[str, float]:
    """Validate one table against its parameter specs; return SI values."""
    allowed = {s.key for s in specs} | set(extra_allowed)
    for key in table:
        if key not in allowed:
            raise ModelFileError(path, f"{where} {key}", f"unknown key{_suggest(key, allowed)}",
                                 value=table[key], allowed=", ".join(sorted(allowed)))
    out = {}
    for spec in specs:
        name = split_key(spec.key)[0]
        if spec.key not in table:
            if spec.optional:
                out[name] = spec.default
                continue
            raise ModelFileError(path, f"{where} {spec.key}", f"missing key ({spec.description})")
        out[name] = _check_value(path, where, spec, table[spec.key])
    return out


@dataclass
class ModelFile:
    """A loaded, validated model file.

    Attributes
    ----------
    path : pathlib.Path
        Where it was read from.
    data : dict
        The file's content as parsed (file units), for saving.
    circuit : Circuit
        The validated netlist with SI values.
    """

    path: Path
    data: dict
    circuit: Circuit = field(repr=False)

    @cached_property
    def system(self) -> SystemModel:
        """The assembled :class:`SystemModel` (built once).

        Checked against the model's valid range on the way
        (:func:`~iehec_ocp.io.validation.check_parameters`): a load whose weight neither the circuit
        at its relief setting nor the end stop within its compliance can hold raises
        :class:`ModelFileError`; one the circuit cannot hold below its relief setting gives a
        :class:`~iehec_ocp.io.validation.RangeWarning`.
        """
        system = self.circuit.build()
        for f in check_parameters(system):
            key, value = self._file_key(f.key, f.value)
            if f.severity == "error":
                raise ModelFileError(self.path, key, f.reason, value=value, allowed=f.allowed)
            warnings.warn(str(ModelFileError(self.path, key, f.reason, value=value, allowed=f.allowed)),
                          RangeWarning, stacklevel=3)
        return system

    def _file_key(self, name: str, value):
        """``"[load.lift] mass"`` and the file's value for a parameter name such as ``load.lift.mass``."""
        head, _, rest = name.partition(".")
        table, where = None, ""
        if head == "load" and isinstance(self.data.get("load"), dict):
            slot, _, key = rest.rpartition(".")
            table = self.data["load"].get(slot) if slot else self.data["load"]
            where = f"[load.{slot}]" if slot else "[load]"
        elif isinstance(self.data.get("components", {}).get(head), dict):
            table, key, where = self.data["components"][head], rest, f"[components.{head}]"
        for k, v in (table or {}).items():
            if split_key(k)[0] == key and not isinstance(v, dict):
                return f"{where} {k}", v
        return name, value

    @property
    def name(self) -> str:
        """Model name from ``[model] name``."""
        return self.data["model"]["name"]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model (without comments) to ``path``, whole or not at all.

        Parameters
        ----------
        path : str or path-like
            Destination file (``.toml``).

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        path = Path(path)
        text = tomli_w.dumps(self.data)
        write_atomic(path, text)
        return path


def load_model(path: str | os.PathLike) -> ModelFile:
    """Load and validate a model file.

    Parameters
    ----------
    path : str or path-like
        A TOML model file (see ``models/``).

    Returns
    -------
    ModelFile
        With ``.system`` the assembled model.

    Raises
    ------
    ModelFileError
        For a missing file, bad TOML, missing or unknown keys, values out of
        range, inconsistent geometry or settings, unknown node names.
    """
    path = Path(path)
    return _parse(path, read_toml(path, lambda msg: ModelFileError(path, "", msg)))


def _read_top(path: Path, data: dict) -> dict:
    """The top-level tables and ``[model]``; returns ``[model]``."""
    for key in data:
        if key not in _TOP_KEYS:
            raise ModelFileError(path, f"[{key}]", f"unknown table{_suggest(key, _TOP_KEYS)}",
                                 allowed=", ".join(sorted(_TOP_KEYS)))
        if not isinstance(data[key], dict):
            raise ModelFileError(path, key, "must be a table", value=data[key],
                                 allowed=f"a [{key}] table" + (" of [nodes.<name>] tables" if key == "nodes" else ""))
    for key in ("model", "fluid", "nodes", "components"):
        if key not in data:
            raise ModelFileError(path, f"[{key}]", "missing table")
    model = data["model"]
    for key in model:
        if key not in _MODEL_KEYS:
            raise ModelFileError(path, f"[model] {key}", f"unknown key{_suggest(key, _MODEL_KEYS)}",
                                 value=model[key], allowed=", ".join(sorted(_MODEL_KEYS)))
        if not isinstance(model[key], str):
            raise ModelFileError(path, f"[model] {key}", "must be a string", value=model[key], allowed="a string")
    if "name" not in model:
        raise ModelFileError(path, "[model] name", "missing key", allowed="a string")
    if not model["name"].strip():
        raise ModelFileError(path, "[model] name", "empty", value=model["name"], allowed="a non-empty string")
    return model


def _read_nodes(path: Path, table: dict) -> dict[str, float]:
    """``[nodes]``: node name -> fixed volume [m^3]."""
    nodes: dict[str, float] = {}
    vol_spec = (ParamSpec("volume_L", "fixed volume of the node (hose, line, dead volume)",
                          "positive", "m^3"),)
    for name, node in table.items():
        if name == TANK:
            raise ModelFileError(path, f"[nodes.{name}]", "'tank' is the reservoir (0 bar) and "
                                 "must not be declared as a node")
        if not isinstance(node, dict):
            raise ModelFileError(path, f"[nodes] {name}", "must be a table {volume_L = ...}", value=node)
        nodes[name] = _read_params(path, f"[nodes.{name}]", node, vol_spec)["volume"]
    return nodes


def _read_load(path: Path, lt: dict) -> tuple[MechanicalLoad, dict[str, float]]:
    """``[load]``: the mechanical load and its SI values (``"slot.param"`` for slot tables)."""
    kind = lt.get("type")
    if not isinstance(kind, str) or kind not in LOAD_TYPES:
        raise ModelFileError(path, "[load] type", f"unknown load type{_suggest(str(kind), LOAD_TYPES)}",
                             value=kind, allowed=", ".join(sorted(LOAD_TYPES)))
    slots = [k for k, v in lt.items() if isinstance(v, dict)]
    options = {k: v for k, v in lt.items() if isinstance(v, str | bool) and k != "type"}
    cls = LOAD_TYPES[kind]
    load = cls(slots, options)
    load_values: dict[str, float] = {}
    glob = {k: v for k, v in lt.items() if not isinstance(v, dict | str | bool)}
    load_values.update(_read_params(path, "[load]", glob, cls.global_params))
    for slot in slots:
        vals = _read_params(path, f"[load.{slot}]", lt[slot], cls.slot_params)
        load_values.update({f"{slot}.{k}": v for k, v in vals.items()})
    _check_load(path, load, load_values)
    return load, load_values


def _read_components(path: Path, table: dict, valid_nodes: list[str], load: MechanicalLoad | None):
    """``[components.*]``: the components and their SI parameter values by component name."""
    components = []
    values: dict[str, dict[str, float]] = {}
    for name, comp_t in table.items():
        where = f"[components.{name}]"
        if not isinstance(comp_t, dict):
            raise ModelFileError(path, where, "must be a table", value=comp_t)
        kind = comp_t.get("type")
        if not isinstance(kind, str) or kind not in COMPONENT_TYPES:
            raise ModelFileError(path, f"{where} type", f"unknown component type"
                                 f"{_suggest(str(kind), COMPONENT_TYPES)}", value=kind,
                                 allowed=", ".join(sorted(COMPONENT_TYPES)))
        cls = COMPONENT_TYPES[kind]
        ports = _read_ports(path, where, comp_t, cls, valid_nodes, load)
        options = {}
        for opt, choices in cls.option_names.items():
            if opt in comp_t:
                if comp_t[opt] not in choices:
                    raise ModelFileError(path, f"{where} {opt}", "not one of the choices", value=comp_t[opt],
                                         allowed=", ".join(repr(c) for c in choices))
                options[opt] = comp_t[opt]
        comp = cls(name, ports, options)
        port_keys = set(cls.port_names) | set(cls.mechanical_slots)
        rest = {k: v for k, v in comp_t.items()
                if k not in port_keys and k != "type" and k not in cls.option_names}
        values[name] = _read_params(path, where, rest, comp.parameter_specs())
        components.append(comp)
    return components, values


def _read_ports(path: Path, where: str, table: dict, cls, valid_nodes: list[str],
                load: MechanicalLoad | None) -> dict[str, str]:
    """The hydraulic ports (node names) and mechanical slots (of ``[load]``) of one component."""
    ports = {}
    for port in cls.port_names:
        if port not in table:
            raise ModelFileError(path, f"{where} {port}", f"missing port ({cls.kind} has ports "
                                 f"{list(cls.port_names)})")
        node = table[port]
        if node not in valid_nodes:
            raise ModelFileError(path, f"{where} {port}", f"unknown node{_suggest(str(node), valid_nodes)}",
                                 value=node, allowed=", ".join(valid_nodes))
        ports[port] = node
    for slot in cls.mechanical_slots:
        allowed_slots = load.slots if load else []
        if table.get(slot) not in allowed_slots:
            raise ModelFileError(path, f"{where} {slot}", "must name a slot of [load]", value=table.get(slot),
                                 allowed=", ".join(allowed_slots) or "none: the file has no [load] slots")
        ports[slot] = table[slot]
    return ports


#: Lowest initial gauge pressure a model file may give [bar] (absolute pressure cannot be negative).
MIN_INITIAL_PRESSURE_BAR = -1.0


def _initial_pressure(path: Path, key: str, value) -> float:
    """One initial gauge pressure [bar] -> Pa, checked: a finite number >= -1 bar."""
    allowed = f"a number of bar (gauge) >= {MIN_INITIAL_PRESSURE_BAR:g}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelFileError(path, key, "must be a number", value=value, allowed=allowed)
    if not math.isfinite(value) or value < MIN_INITIAL_PRESSURE_BAR:
        raise ModelFileError(path, key, "below vacuum (gauge pressure, tank = 0 bar)" if math.isfinite(value)
                             else "must be finite", value=value, allowed=allowed)
    return float(value) * 1e5


def _read_initial(path: Path, initial: dict, nodes: dict[str, float]) -> dict[str, float]:
    """``[initial]``: initial gauge pressure of every node [Pa]."""
    allowed_init = {"pressure_bar", "pressures_bar"}
    for key in initial:
        if key not in allowed_init:
            raise ModelFileError(path, f"[initial] {key}", f"unknown key{_suggest(key, allowed_init)}",
                                 value=initial[key], allowed=", ".join(sorted(allowed_init)))
    p_default = _initial_pressure(path, "[initial] pressure_bar", initial.get("pressure_bar", 0.0))
    init_p = {n: p_default for n in nodes}
    table = initial.get("pressures_bar", {})
    if not isinstance(table, dict):
        raise ModelFileError(path, "[initial] pressures_bar", "must be a table", value=table,
                             allowed="a table node = pressure [bar], e.g. pressures_bar = { line1 = 20.0 }")
    for n, v in table.items():
        if n not in nodes:
            raise ModelFileError(path, f"[initial.pressures_bar] {n}", f"not a node{_suggest(n, nodes)}",
                                 value=v, allowed=", ".join(nodes))
        init_p[n] = _initial_pressure(path, f"[initial.pressures_bar] {n}", v)
    return init_p


def _parse(path: Path, data: dict) -> ModelFile:
    model = _read_top(path, data)
    fluid = _read_params(path, "[fluid]", data["fluid"], _FLUID)
    nodes = _read_nodes(path, data["nodes"])
    load, load_values = _read_load(path, data["load"]) if "load" in data else (None, {})
    components, values = _read_components(path, data["components"], sorted(set(nodes) | {TANK}), load)
    _check_components(path, components, values)
    if load is not None:
        _check_positions(path, components, values, load, load_values)
    init_p = _read_initial(path, data.get("initial", {}), nodes)

    circuit = Circuit(
        name=model["name"], fluid=fluid, nodes=nodes, components=components, values=values,
        load=load, load_values=load_values, initial_pressure=init_p,
        metadata={"source": str(path), "circuit": model.get("circuit", "")},
    )
    try:
        circuit.validate()
    except NetlistError as exc:
        raise ModelFileError(path, "netlist", str(exc)) from None
    return ModelFile(path=path, data=data, circuit=circuit)


def _check_positions(path, components, values, load: MechanicalLoad, load_values: dict[str, float]) -> None:
    """Initial stroke positions (a mass load's ``x0_mm``) inside the stroke of the cylinder on the slot."""
    spec = next((s for s in load.slot_params if split_key(s.key)[0] == "x0"), None)
    if spec is None:
        return
    scale = split_key(spec.key)[1]
    for c in components:
        for port in c.mechanical_slots:
            slot = c.ports[port]
            x0 = load_values.get(f"{slot}.x0")
            stroke = values[c.name].get("stroke")
            if x0 is None or stroke is None or 0.0 <= x0 <= stroke:
                continue
            raise ModelFileError(path, f"[load.{slot}] {spec.key}", f"outside the stroke of cylinder {c.name}",
                                 value=x0 / scale, allowed=f"in [0, {stroke / scale:g}] (stroke_mm of {c.name})")


def _check_load(path, load: MechanicalLoad, values: dict[str, float]) -> None:
    check = getattr(load, "check_values", None)
    if check is not None:
        problem = check(values)
        if problem:
            raise ModelFileError(path, "[load]", problem)


def _check_components(path, components, values) -> None:
    """Cross-checks between parameters: geometry and setting order."""
    by_kind: dict[str, list] = {}
    for c in components:
        by_kind.setdefault(c.kind, []).append(c)
    for c in by_kind.get("cylinder", []):
        v = values[c.name]
        if v["rod"] >= v["bore"]:
            raise ModelFileError(path, f"[components.{c.name}]",
                                 f"rod_mm = {v['rod'] * 1e3:g} must be smaller than "
                                 f"bore_mm = {v['bore'] * 1e3:g}")
        if v["static_friction"] < v["coulomb_friction"]:
            raise ModelFileError(path, f"[components.{c.name}]",
                                 f"static_friction = {v['static_friction']:g} must be >= "
                                 f"coulomb_friction = {v['coulomb_friction']:g}")
    for kind in ("check_valve", "po_check_valve"):
        for c in by_kind.get(kind, []):
            v = values[c.name]
            if v["crack"] >= v["dp_nom"]:
                raise ModelFileError(path, f"[components.{c.name}]",
                                     f"crack_bar = {v['crack'] / 1e5:g} must be below "
                                     f"dp_nom_bar = {v['dp_nom'] / 1e5:g} (fully open point)")
    for c in by_kind.get("prop_valve_4_3", []):
        v = values[c.name]
        if v["overlap"] >= v["u_max"]:
            raise ModelFileError(path, f"[components.{c.name}] overlap", "the spool overlap (dead band) must be "
                                 "below the signal at full opening", value=v["overlap"],
                                 allowed=f"0 <= overlap < u_max = {v['u_max']:g} V")
    for c in by_kind.get("constant_pressure_pump", []):
        v = values[c.name]
        if v["dp_band"] >= v["p_set"]:
            raise ModelFileError(path, f"[components.{c.name}] dp_band_bar", "the regulation band must be below "
                                 "the compensator setting", value=v["dp_band"] / 1e5,
                                 allowed=f"0 < dp_band_bar < p_set_bar = {v['p_set'] / 1e5:g}")
    # relief settings: a relief valve on a node fed by a boost pump (the charge
    # line) must open below every other relief valve; an accumulator there must
    # be precharged below that setting.
    charge_nodes = {c.ports["b"] for c in by_kind.get("boost_pump", [])}
    reliefs = by_kind.get("relief_valve", [])
    low = [c for c in reliefs if c.ports["a"] in charge_nodes]
    high = [c for c in reliefs if c.ports["a"] not in charge_nodes]
    for lo in low:
        for hi in high:
            if values[lo.name]["crack"] >= values[hi.name]["crack"]:
                raise ModelFileError(
                    path, f"[components.{lo.name}]",
                    f"crack_bar = {values[lo.name]['crack'] / 1e5:g}: the charge-line relief must "
                    f"open below the main relief {hi.name} (crack_bar = "
                    f"{values[hi.name]['crack'] / 1e5:g})")
        for acc in by_kind.get("accumulator", []):
            if acc.ports["a"] == lo.ports["a"] and \
                    values[acc.name]["precharge"] >= values[lo.name]["crack"]:
                raise ModelFileError(
                    path, f"[components.{acc.name}]",
                    f"precharge_bar = {values[acc.name]['precharge'] / 1e5:g} must be below the "
                    f"charge relief setting {values[lo.name]['crack'] / 1e5:g} bar of {lo.name}")
