"""The component protocol shared by every hydraulic and mechanical part.

A component declares its ports, parameters (with the unit used in model files
and the SI unit used inside the code), states and inputs, and returns its
equations as pure CasADi expressions of a :class:`Context`.  The netlist
(:mod:`iehec_ocp.model.netlist`) binds ports to pressure nodes and assembles the
system.

Sign convention, stated once: a flow reported by a component at one of its
ports is the volume flow *leaving the node into the component* at that port
[m^3/s].  A two-port restrictor with flow ``Q`` from port ``a`` to port ``b``
therefore reports ``{a: Q, b: -Q}``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

__all__ = [
    "ParamSpec",
    "StateSpec",
    "InputSpec",
    "Equations",
    "Context",
    "Component",
    "LOSS_CLASSES",
]

#: Loss classes of the energy account (spec section 3).  Every dissipated
#: power a component reports belongs to one of these.
LOSS_CLASSES = (
    "throttling",  # valve metering / on-off valve throttling, Eq. 2.14
    "relief",  # relief valves, Eq. 2.14 applied to the relief flow
    "check_valves",  # check and pilot-operated check valves, Eq. 2.14
    "friction",  # cylinder seal friction and viscous damping
    "end_stops",  # end-stop springs and dampers (net work)
    "conversion",  # electric <-> hydraulic conversion in pumps / motors
)


@dataclass(frozen=True)
class ParamSpec:
    """A parameter of a component as it appears in a model file.

    Parameters
    ----------
    key : str
        Key in the model file, with its unit suffix where the file uses an
        engineering unit (``bore_mm``, ``crack_bar``); see
        :mod:`iehec_ocp.model.units`.
    description : str
        One line, what the parameter is.
    check : str
        Validation rule: ``"positive"``, ``"nonnegative"``, ``"fraction"``
        (in (0, 1]), ``"any"``, ``"sign"`` (+1 or -1), ``"integer"``.
    si_unit : str
        Unit inside the code after conversion.
    optional : bool
        When true, the key may be omitted and ``default`` (SI) is used.
    default : float
        SI default for optional parameters.
    """

    key: str
    description: str
    check: str = "positive"
    si_unit: str = ""
    optional: bool = False
    default: float = 0.0


@dataclass(frozen=True)
class StateSpec:
    """A state of a component: local name, SI unit, nominal magnitude (scaling).

    Attributes
    ----------
    name : str
        Local state name (prefixed with the component name on assembly), e.g. ``"U"``.
    unit : str
        SI unit, e.g. ``"V"``, ``"rad/s"``.
    nominal : float, optional
        Typical magnitude, used to scale the state for the integrator and the optimiser.
    description : str, optional
        One-line meaning of the state.
    """

    name: str
    unit: str
    nominal: float = 1.0
    description: str = ""


@dataclass(frozen=True)
class InputSpec:
    """An input of a component: local name, SI unit, description, bounds.

    Attributes
    ----------
    name : str
        Local input name, e.g. ``"U_in"``.
    unit : str
        SI unit.
    description : str, optional
        One-line meaning of the input.
    lower : float, optional
        Lower bound of the input (``-inf`` when unbounded).
    upper : float, optional
        Upper bound of the input (``inf`` when unbounded).
    """

    name: str
    unit: str
    description: str = ""
    lower: float = -float("inf")
    upper: float = float("inf")


@dataclass
class Equations:
    """What a component contributes to the assembled system.

    All values are CasADi expressions.  Keys of ``flows``, ``volumes``,
    ``volume_rates`` and ``capacitances`` are port names; keys of
    ``derivatives`` are the component's own state names; ``outputs`` are
    local output names (prefixed with the component name on assembly);
    ``losses`` maps a class of :data:`LOSS_CLASSES` to dissipated power [W];
    ``electric`` maps a supply name to the electric power drawn [W] (negative
    when returned); ``hydraulic_sources`` is the hydraulic power the
    component delivers into the circuit [W]; ``forces`` maps a mechanical slot
    to the force the component exerts on it [N].

    Attributes
    ----------
    flows : dict, optional
        Port name -> volume flow leaving that port's node into the component [m^3/s] (Eq. 2.9).
    volumes : dict, optional
        Port name -> volume the component adds to that node [m^3] (e.g. a cylinder chamber).
    volume_rates : dict, optional
        Port name -> rate of that volume [m^3/s].
    capacitances : dict, optional
        Port name -> extra capacitance at that node [m^3/Pa] (e.g. an accumulator).
    stored_volumes : dict, optional
        Port name -> oil volume stored in the component [m^3] (energy account).
    derivatives : dict, optional
        Own state name -> its time derivative.
    outputs : dict, optional
        Local output name -> expression.
    losses : dict, optional
        Loss class of :data:`LOSS_CLASSES` -> dissipated power [W].
    electric : dict, optional
        Supply name -> electric power drawn [W] (negative when returned).
    hydraulic_sources : dict, optional
        Name -> hydraulic power delivered into the circuit [W].
    stored_energy : dict, optional
        Name -> energy stored in the component [J].
    forces : dict, optional
        Mechanical slot -> force the component exerts on it [N].
    """

    flows: dict[str, Any] = field(default_factory=dict)
    volumes: dict[str, Any] = field(default_factory=dict)
    volume_rates: dict[str, Any] = field(default_factory=dict)
    capacitances: dict[str, Any] = field(default_factory=dict)
    stored_volumes: dict[str, Any] = field(default_factory=dict)
    derivatives: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    losses: dict[str, Any] = field(default_factory=dict)
    electric: dict[str, Any] = field(default_factory=dict)
    hydraulic_sources: dict[str, Any] = field(default_factory=dict)
    stored_energy: dict[str, Any] = field(default_factory=dict)
    forces: dict[str, Any] = field(default_factory=dict)


@dataclass
class Context:
    """Symbols a component sees when it writes its equations.

    Attributes
    ----------
    p : dict
        The component's parameters (SI) by local key without unit suffix
        (``bore`` for ``bore_mm``), as CasADi symbols.
    x : dict
        The component's states by local name.
    u : dict
        The component's inputs by local name.
    pressure : dict
        Gauge pressure [Pa] of the node bound to each port (tank: 0).
    fluid : dict
        Fluid parameters: ``rho``, ``beta_e``, ``p_atm``, ``dp_lin``,
        ``p_cav`` (all SI).
    position, velocity : dict
        Stroke position [m] and velocity [m/s] of each mechanical slot the
        component is attached to (cylinders only).
    """

    p: dict[str, Any]
    x: dict[str, Any]
    u: dict[str, Any]
    pressure: dict[str, Any]
    fluid: dict[str, Any]
    position: dict[str, Any] = field(default_factory=dict)
    velocity: dict[str, Any] = field(default_factory=dict)


class Component:
    """Base class of circuit components.

    Subclasses set the class attributes and implement :meth:`equations`.
    A component never holds numeric state; it is a recipe of expressions.

    Parameters
    ----------
    name : str
        Unique component name in the circuit (prefix of its symbols).
    ports : dict
        Port name -> node name.
    options : dict, optional
        Non-numeric options (strings/booleans) from the model file.
    """

    kind: ClassVar[str] = ""
    port_names: ClassVar[tuple[str, ...]] = ()
    mechanical_slots: ClassVar[tuple[str, ...]] = ()
    params: ClassVar[tuple[ParamSpec, ...]] = ()
    option_names: ClassVar[dict[str, tuple]] = {}
    description: ClassVar[str] = ""

    def __init__(self, name: str, ports: dict[str, str], options: dict | None = None):
        self.name = name
        self.ports = dict(ports)
        self.options = dict(options or {})

    # -- declarations that may depend on options ---------------------------
    def parameter_specs(self) -> tuple[ParamSpec, ...]:
        """Parameters of this instance (may depend on options).

        Returns
        -------
        tuple of ParamSpec
            The declared parameters (name, description, check, SI unit, default).
        """
        return self.params

    def states(self) -> tuple[StateSpec, ...]:
        """States of this instance.

        Returns
        -------
        tuple of StateSpec
            The declared states (empty for a stateless component).
        """
        return ()

    def inputs(self) -> tuple[InputSpec, ...]:
        """Inputs of this instance.

        Returns
        -------
        tuple of InputSpec
            The declared inputs (empty when the component has none).
        """
        return ()

    def initial_state(self, values: dict[str, float]) -> dict[str, float]:
        """Initial values of the states, from the SI parameter values.

        Parameters
        ----------
        values : dict
            SI parameter values of this component by key.

        Returns
        -------
        dict
            Local state name -> initial value (zero by default).
        """
        return {s.name: 0.0 for s in self.states()}

    def equations(self, ctx: Context) -> Equations:  # pragma: no cover - abstract
        """Return the component's equations.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, states, inputs and port pressures.

        Returns
        -------
        Equations
            Flows, volumes, derivatives, outputs, losses and forces; see :class:`Equations`.
        """
        raise NotImplementedError

    def input_ranges(self, p: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
        """The physical range of each input, as expressions of the parameters ``p``.

        The input validation (:mod:`iehec_ocp.io.validation`) refuses commands
        outside it.  The default is the ``lower`` / ``upper`` of each
        :class:`InputSpec`; components whose range depends on a parameter
        (a valve's ``u_max``) override it.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            Local input name -> ``(lower, upper)`` (``-inf`` / ``inf`` when unbounded).
        """
        return {i.name: (i.lower, i.upper) for i in self.inputs()}

    def quantities(self, p: dict[str, Any]) -> dict[str, Any]:
        """Numbers consumers need, as expressions of the parameters ``p`` (areas, ratings...).

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key (as in :class:`Context`).

        Returns
        -------
        dict
            Local name -> CasADi expression of ``p`` (prefixed with the
            component name on assembly, ``SystemModel.quantities``).
        """
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.ports})"


