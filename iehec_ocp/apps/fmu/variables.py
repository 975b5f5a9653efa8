"""The variables of an FMU built from a :class:`~iehec_ocp.model.system.SystemModel`.

One ordered list of FMI scalar variables, each with its value reference,
causality, variability, start value, unit and description, in blocks:

1. states ``x`` (initial ``exact``, start from the model file), then the
   integrated energies ``E.<output>`` [J] of the power outputs chosen (extra
   states whose derivatives are those powers, so an FMI tool reports energies
   with the same error control as the positions);
2. their derivatives ``der(<state>)``;
3. inputs ``u``; 4. parameters ``p`` (tunable);
5. outputs ``y`` (an output that *is* a state is not repeated: that state gets
   causality ``output``);
6. constants (informative: the controller gains baked into a closed loop);
7. the embedded solver's settings (Co-Simulation only).

The value reference of a variable is its position in this list.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.apps.fmu.catalogue import VariableInfo
from iehec_ocp.apps.fmu.errors import FmuExportError
from iehec_ocp.apps.fmu.fmi_units import derivative_unit, fmi_unit
from iehec_ocp.model.system import SystemModel

__all__ = ["FmuVariable", "FmuModel", "build_fmu_model", "SOLVER_SETTINGS", "structured_name"]

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_STRUCTURED = re.compile(rf"^{_IDENT}(\.{_IDENT})*$")

#: Settings of the embedded Co-Simulation solver: name -> (start, unit, description); start None = tolerance.
SOLVER_SETTINGS: dict[str, tuple[float | None, str, str]] = {
    "solver.rtol": (None, "1", "relative tolerance of the embedded Rodas3 Rosenbrock solver (absolute "
                               "tolerance: rtol x nominal of each state)"),
    "solver.max_step": (0.0, "s", "largest internal step of the embedded solver (0: no limit below the "
                                  "communication step)"),
    "solver.fixed_step": (0.0, "s", "fixed internal step without error control, for real-time targets "
                                    "(0: adaptive steps under the tolerance)"),
}


def structured_name(name: str) -> bool:
    """True when a name follows FMI's structured naming (``a.b_c.d``).

    Parameters
    ----------
    name : str
        Variable name.

    Returns
    -------
    bool
        Whether it matches.
    """
    return bool(_STRUCTURED.match(name))


@dataclass(frozen=True)
class FmuVariable:
    """One FMI 2.0 scalar variable (``<ScalarVariable>`` with a ``<Real>`` element).

    Attributes
    ----------
    name : str
        Variable name (structured, ``a.b``).
    vr : int
        Value reference.
    block : str
        ``"state"``, ``"derivative"``, ``"input"``, ``"parameter"``, ``"output"``, ``"constant"`` or ``"solver"``.
    causality : str
        FMI causality.
    variability : str
        FMI variability.
    initial : str or None
        FMI ``initial`` attribute.
    start : float or None
        Start value (SI).
    unit : str
        FMI unit.
    description : str
        Description attribute.
    nominal : float or None
        Nominal magnitude (states).
    derivative_of : int or None
        1-based index of the state this is the derivative of.
    display_unit : str
        Display unit (e.g. ``"bar"``).
    """

    name: str
    vr: int
    block: str  # "state", "derivative", "input", "parameter", "output", "constant", "solver"
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str
    description: str = ""
    nominal: float | None = None
    derivative_of: int | None = None  # 1-based index of the state it is the derivative of
    display_unit: str = ""

    @property
    def index(self) -> int:
        """1-based index in ``<ModelVariables>`` (the numbering of ``<ModelStructure>``)."""
        return self.vr + 1


@dataclass
class FmuModel:
    """Everything the code generator and the model description need.

    Attributes
    ----------
    identifier : str
        The FMI ``modelIdentifier`` (a C identifier; the binary's file name).
    system : SystemModel
        The exported model (a plant or a closed loop).
    x, u, p : casadi.SX
        States (with the energy states appended), inputs and parameters.
    xdot : casadi.SX
        Derivatives of ``x``.
    y : casadi.SX
        The outputs that are not states.
    variables : list of FmuVariable
        In value-reference order (module docstring).
    x_nominal : numpy.ndarray
        Nominal magnitude of every state (the solvers' scaling).
    kinds : tuple of str
        ``("me",)``, ``("cs",)`` or both.
    description : str
        Model description.
    tolerance : float
        Recommended relative tolerance (the default experiment's and the CS solver's).
    naming : str
        ``"structured"`` or ``"flat"``.
    constants : dict
        Informative constant name -> value (e.g. the controller gains).
    """

    identifier: str
    system: SystemModel
    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX
    y: ca.SX
    variables: list[FmuVariable]
    x_nominal: np.ndarray
    kinds: tuple[str, ...]
    description: str
    tolerance: float
    naming: str = "structured"
    constants: dict[str, float] = field(default_factory=dict)

    def block(self, name: str) -> list[FmuVariable]:
        """The variables of one block, in order.

        Parameters
        ----------
        name : str
            Block name (see :class:`FmuVariable`).

        Returns
        -------
        list of FmuVariable
            The block's variables.
        """
        return [v for v in self.variables if v.block == name]

    def count(self, name: str) -> int:
        """Number of variables in a block.

        Parameters
        ----------
        name : str
            Block name (see :class:`FmuVariable`).

        Returns
        -------
        int
            Number of variables.
        """
        return sum(1 for v in self.variables if v.block == name)

    def by_name(self) -> dict[str, FmuVariable]:
        """Name -> variable.

        Returns
        -------
        dict
            Every variable by name.
        """
        return {v.name: v for v in self.variables}


def _check_exportable(system: SystemModel, source: str) -> None:
    """Raise :class:`FmuExportError` for what an FMU of this exporter cannot represent."""
    probe = ca.Function("probe", [system.x, system.u, system.p], [system.xdot, system.y], {"allow_free": True})
    if probe.has_free():
        free = sorted(str(s) for s in probe.free_sx())
        raise FmuExportError(
            f"{source}: the equations depend on symbols that are neither states, inputs nor parameters: "
            f"{free}; an FMU of this exporter supports time-invariant models xdot = f(x, u, p), y = h(x, u, p) "
            "only (make a time dependence a state or an input)")
    for label, names, values in (("start value of state", system.state_names, system.x0),
                                 ("nominal input", system.input_names, system.u0),
                                 ("value of parameter", system.param_names, system.p0)):
        bad = [n for n, v in zip(names, values, strict=True) if not np.isfinite(v)]
        if bad:
            raise FmuExportError(f"{source}: non-finite {label} {bad}")


def _output_description(name: str) -> str:
    prefix, _, rest = name.partition(".")
    accounts = {
        "electric": ("total electric power drawn" if rest == "total" else f"electric power drawn by {rest}")
        + " (negative when returned to the supply)",
        "hydraulic": f"hydraulic power delivered into the circuit by {rest}",
        "loss": f"dissipated power, loss class {rest}",
        "stored": f"rate of energy stored as {rest}",
        "volume": f"volume flow account {rest}",
    }
    if prefix in accounts and rest:
        return accounts[prefix] + " (energy account)"
    if name.startswith("mech.power."):
        return f"mechanical power, {name[len('mech.power.'):]} (energy account)"
    if name in ("mech.kinetic", "mech.potential"):
        return f"{rest} energy of the mechanical load"
    local = name.rsplit(".", 1)
    if len(local) == 2:
        return {"p": f"gauge pressure of node {local[0]}", "dpdt": f"pressure rate of node {local[0]}"}.get(
            local[1], f"output {local[1]} of {local[0]}")
    return name


def _energy_states(system: SystemModel, prefixes: Sequence[str]):
    """(name, symbol, rhs, unit, nominal, description) of the integrated power outputs."""
    out = []
    for n in system.quadrature_names:
        if not n.startswith(tuple(prefixes)):
            continue
        unit = system.units.get(n, "")
        integral_unit, nominal = ("J", 1e4) if unit == "W" else ("m^3", 1e-3) if unit == "m^3/s" else ("", 1.0)
        out.append((f"E.{n}", ca.SX.sym(f"E.{n}"), system.output_expr(n), integral_unit, nominal,
                    f"integral of {n} from the start: {_output_description(n)}"))
    return out


def _state_outputs(system: SystemModel, source: str) -> tuple[set[str], list[int]]:
    """States that are outputs too, and the indices of the outputs to export separately."""
    as_output, keep = set(), []
    taken = set(system.input_names) | set(system.param_names)
    for i, n in enumerate(system.output_names):
        if n in system.state_index:
            if not ca.is_equal(system.y[i], system.x[system.state_index[n]]):
                raise FmuExportError(f"{source}: output {n!r} has the name of a state but another value; "
                                     "FMI variable names must be unique (rename the output)")
            as_output.add(n)
        elif n in taken:
            raise FmuExportError(f"{source}: output {n!r} has the name of an input or parameter; "
                                 "FMI variable names must be unique (rename the output)")
        else:
            keep.append(i)
    return as_output, keep


def _info(catalogue: Mapping[str, VariableInfo], name: str, fallback: str) -> tuple[str, str]:
    info = catalogue.get(name)
    return (info.text(), info.display_unit) if info is not None else (fallback, "")


def _unit(system: SystemModel, catalogue: Mapping[str, VariableInfo], name: str) -> str:
    """The unit of a variable: the model's, else the declaration's, else N for a force output ``*.F*``."""
    unit = system.units.get(name, "")
    if not unit and name in catalogue:
        unit = catalogue[name].unit
    if not unit and name in system.output_index and name.rsplit(".", 1)[-1].startswith("F"):
        unit = "N"
    return fmi_unit(unit)


def build_fmu_model(system: SystemModel, identifier: str, *, kinds: Sequence[str] = ("me",),
                    catalogue: Mapping[str, VariableInfo] | None = None,
                    energy_prefixes: Sequence[str] = ("electric.",),
                    constants: Mapping[str, tuple[float, str, str]] | None = None, description: str = "",
                    tolerance: float = 1e-4, source: str = "") -> FmuModel:
    """Order and describe the variables of the FMU of ``system`` (see the module docstring).

    Parameters
    ----------
    system : SystemModel
        The model to export.
    identifier : str
        FMI ``modelIdentifier`` (a C identifier).
    kinds : sequence of str
        ``"me"`` and/or ``"cs"``.
    catalogue : mapping, optional
        Descriptions from the model file (:func:`~iehec_ocp.apps.fmu.catalogue.model_file_catalogue`).
    energy_prefixes : sequence of str
        Power outputs integrated as extra states ``E.<name>`` (default: the electric powers).
    constants : mapping, optional
        Name -> (value, unit, description) of informative constants (e.g. controller gains).
    description : str
        Model description.
    tolerance : float
        Recommended relative tolerance.
    source : str
        Where the model comes from, for messages (default: its name).

    Returns
    -------
    FmuModel
        The variables in value-reference order with their expressions.

    Raises
    ------
    FmuExportError
        For free symbols (an explicit time dependence), non-finite values or clashing names.
    """
    source = source or system.name
    _check_exportable(system, source)
    catalogue = catalogue or {}
    energy = _energy_states(system, energy_prefixes)
    as_output, keep = _state_outputs(system, source)
    units = system.units
    x = ca.vertcat(system.x, *[e[1] for e in energy])
    xdot = ca.vertcat(system.xdot, *[e[2] for e in energy])
    y = ca.vertcat(*[system.y[i] for i in keep]) if keep else ca.SX(0, 1)
    state_names = list(system.state_names) + [e[0] for e in energy]
    state_units = [units.get(n, "") for n in system.state_names] + [e[3] for e in energy]
    x0 = list(system.x0) + [0.0] * len(energy)
    nominal = np.concatenate([system.state_nominal, [e[4] for e in energy]])
    state_desc = {e[0]: e[5] for e in energy}
    vs: list[FmuVariable] = []

    def add(**kw) -> None:
        vs.append(FmuVariable(vr=len(vs), **kw))

    for i, n in enumerate(state_names):
        desc, disp = _info(catalogue, n, state_desc.get(n, n))
        add(name=n, block="state", causality="output" if n in as_output else "local", variability="continuous",
            initial="exact", start=float(x0[i]), unit=fmi_unit(state_units[i]), description=desc,
            nominal=float(nominal[i]), display_unit=disp)
    for i, n in enumerate(state_names):
        add(name=f"der({n})", block="derivative", causality="local", variability="continuous",
            initial="calculated", start=None, unit=derivative_unit(state_units[i]),
            description=f"time derivative of {n}", derivative_of=i + 1)
    for n, v in zip(system.input_names, system.u0, strict=True):
        desc, disp = _info(catalogue, n, n)
        add(name=n, block="input", causality="input", variability="continuous", initial=None, start=float(v),
            unit=_unit(system, catalogue, n), description=desc, display_unit=disp)
    for n, v in zip(system.param_names, system.p0, strict=True):
        desc, disp = _info(catalogue, n, n)
        add(name=n, block="parameter", causality="parameter", variability="tunable", initial="exact",
            start=float(v), unit=_unit(system, catalogue, n), description=desc, display_unit=disp)
    for i in keep:
        n = system.output_names[i]
        add(name=n, block="output", causality="output", variability="continuous", initial="calculated",
            start=None, unit=_unit(system, catalogue, n), description=_info(catalogue, n, _output_description(n))[0])
    for n, (v, unit, desc) in (constants or {}).items():
        add(name=n, block="constant", causality="local", variability="constant", initial="exact",
            start=float(v), unit=fmi_unit(unit), description=desc)
    if "cs" in kinds:
        for n, (v, unit, desc) in SOLVER_SETTINGS.items():
            add(name=n, block="solver", causality="parameter", variability="tunable", initial="exact",
                start=float(tolerance if v is None else v), unit=unit, description=desc)
    names = [v.name for v in vs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FmuExportError(f"{source}: duplicate variable names {dup}; FMI variable names must be unique")
    return FmuModel(identifier=identifier, system=system, x=x, u=system.u, p=system.p, xdot=xdot, y=y,
                    variables=vs, x_nominal=nominal, kinds=tuple(kinds), description=description,
                    tolerance=float(tolerance),
                    naming="structured" if all(structured_name(n) for n in names
                                               if not n.startswith("der(")) else "flat",
                    constants={n: float(v[0]) for n, v in (constants or {}).items()})
