"""Problem files of the energy-optimal valve-switching OCP.

A problem file is a TOML document::

    [problem]
    name = "comparison"
    model = "../models/iehec_mass.toml"   # relative to the problem file
    conventional_model = "../models/conventional_mass.toml"  # optional: the valve-controlled baseline
    horizon = 10.0                        # s
    slot = 0.1                            # s, length of a mode / control slot

    [constraints]
    relief_margin_bar = 20.0   # every pressure <= relief setting - margin
    p_min_bar = 2.0            # every pressure >= this (cavitation / charge)
    v_max = 0.15               # |piston speed| [m/s]
    min_dwell_ms = 50.0        # minimum time between two valve switches
    max_switches = 40          # optional
    valves = "two"             # "two", "one" or "choice" (one- and two-valve modes)

    [objective]
    regularisation = 1.0       # J per (delta omega_ref / n_max)^2, reported separately

    [solver]                   # all optional
    hessian = "limited-memory" # or "exact"
    elements_per_slot = 2
    degree = 3
    max_iter = 400
    valve_dynamics = false     # true: final fixed-mode re-solve on the model with the valve signal
                               # states (relaxation and rounding always use quasi-static valves)
    switch_search = 0          # fixed-mode re-solves allowed for moving switches by one slot
    starts = ["thesis", "sequential"]  # warm starts of the relaxation (solved in parallel, best kept)
    transcription = "collocation"      # or "shooting" (direct multiple shooting, CVODES; slower)
    mass_matrix = "explicit"   # or "implicit": a load's M(q) qdd = Q as collocation defects (the crane)
    mixing_penalty = 0.0       # J per slot * sum_m w (1 - w): relaxed weights pushed to one mode
    integer_stage = "collocation"  # or "profile" (full-model profile shooting), "auto" (profile if collocation fails)

    [initial]                  # optional: state overrides (SI, names of the model's states)
    "lift.x" = 0.0
    [params]                   # optional: parameter overrides (SI)
    "load.lift.mass" = 500.0

    [[targets]]                # one table per target; times on the slot grid
    cylinder = "lift"
    time = 5.0
    position_mm = 200.0
    tolerance_mm = 5.0

    [[targets]]                # or a tip target (a load with a tip: the crane), its plane's (x, z)
    time = 5.0
    tip_x_mm = 5400.0
    tip_z_mm = -700.0
    tolerance_mm = 10.0        # distance of the tip from the point

Crane keys (any load where they make sense)::

    [problem]
    gains = "velocity_pi_crane_tuned.toml"  # velocity-PI gains of the reference schedules
    payload_kg = 250.0         # the load's payload parameter(s) (the crane's log at the tip)
    settled = true             # start with the holding chambers holding the load (ocp/initial_rest.py)
    [constraints]
    stroke_margin_mm = 2.0     # every cylinder this far from its end stops, from its first target on
    tip_speed_max = 0.6        # |tip velocity| [m/s]
    [constraints.joint_limits_deg]
    lift = [-26.0, 80.0]       # the angle of the joint a cylinder drives [deg]

Every error names the file, the key and the value (:class:`ProblemError`, an
:class:`~iehec_ocp.io.errors.InputFileError`); the file's layout is validated by
:func:`iehec_ocp.io.specs.load_spec`.  A problem built in Python has no file: its ``model`` and
``conventional_model`` may be ``None`` (the model objects are then passed to the solver).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from iehec_ocp.io.errors import InputFileError, did_you_mean
from iehec_ocp.io.specs import ExistingFile, SpecModel, load_spec

__all__ = ["ProblemError", "Target", "TipTarget", "OcpProblem", "load_problem", "validate_problem", "VALVE_OPTIONS",
           "HESSIANS", "STARTS", "DEFAULT_STARTS", "TRANSCRIPTION_NAMES", "MASS_MATRIX_FORMS", "INTEGER_STAGES"]

#: Allowed values of ``[constraints] valves``.
VALVE_OPTIONS = ("two", "one", "choice")
#: Allowed values of ``[solver] hessian``.
HESSIANS = ("limited-memory", "exact")
#: Allowed warm starts of the relaxation (``[solver] starts``): the thesis's 100 ms alternation and the
#: few-switch sequential schedule (:mod:`iehec_ocp.ocp.baselines`), both simulated with the velocity PI,
#: and a quasi-static smooth-motion trajectory (:mod:`iehec_ocp.ocp.warm_start`: calm, for the crane).
STARTS = ("thesis", "sequential", "smooth")
#: The default warm starts.
DEFAULT_STARTS = ("thesis", "sequential")
#: Allowed values of ``[solver] transcription`` (:func:`iehec_ocp.ocp.ocp.transcription_for`).
TRANSCRIPTION_NAMES = ("collocation", "shooting")
#: Allowed values of ``[solver] mass_matrix``: the load's mass matrix solved in closed form in the
#: equations of motion, or its Lagrange equations ``M(q) qdd = Q`` as collocation defects.
MASS_MATRIX_FORMS = ("explicit", "implicit")
#: Allowed values of ``[solver] integer_stage``: the fixed-mode NLPs on the slot collocation, the smooth-profile
#: shooting on the full model (:mod:`iehec_ocp.ocp.profile_shooting`), or the first and the second where it fails.
INTEGER_STAGES = ("collocation", "profile", "auto")


class ProblemError(InputFileError):
    """A problem file (or problem) that cannot be used; the message names file and key."""


@dataclass(frozen=True)
class Target:
    """Target position of one cylinder at one time.

    Attributes
    ----------
    cylinder : str
        Cylinder name (as in the model file).
    time : float
        Time [s] from the start of the horizon (a multiple of the slot).
    position : float
        Target rod position [m].
    tolerance : float
        Admissible ``|x(time) - position|`` [m].
    """

    cylinder: str
    time: float
    position: float
    tolerance: float


@dataclass(frozen=True)
class TipTarget:
    """Target position of the load's tip at one time (the crane's grapple point).

    Attributes
    ----------
    time : float
        Time [s] (a multiple of the slot).
    x, z : float
        The point [m] in the load's plane (the crane's base frame: origin joint 1, x horizontal
        towards the working side, z up).
    tolerance : float
        Admissible distance of the tip from the point [m].
    index : int
        Its ``[[targets]]`` number (1-based), for messages.
    """

    time: float
    x: float
    z: float
    tolerance: float
    index: int = 0

    @property
    def label(self) -> str:
        """``tip@<t>s``."""
        return f"tip@{self.time:g}s"


@dataclass(frozen=True, kw_only=True)
class OcpProblem:
    """An energy-optimal switching problem (see the module docstring for the file); SI values.

    ``model`` and ``conventional_model`` are model-file paths, or ``None`` for a problem built in
    Python without a file.  The fields are keyword-only.

    Attributes
    ----------
    name : str
        Problem name (file names, tables).
    model : pathlib.Path or None
        The IEHEC model file.
    horizon : float
        Length of the cycle [s].
    slot : float
        Length of a mode / control slot [s].
    targets : tuple of Target
        Target positions, times on the slot grid.
    relief_margin : float
        Every pressure stays below the relief setting minus this [Pa].
    p_min : float
        Every pressure stays above this [Pa] (cavitation, charge).
    v_max : float
        Bound on the piston speeds [m/s].
    min_dwell : float
        Minimum time between two valve switches [s].
    max_switches : int or None
        Switch budget (None: no limit).
    valves : str
        Mode set, one of :data:`VALVE_OPTIONS`.
    regularisation : float
        Weight of the shaft-speed smoothing term [J per (delta omega_ref / n_max)^2].
    hessian : str
        IPOPT Hessian, one of :data:`HESSIANS`.
    elements_per_slot : int
        Collocation elements per slot.
    degree : int
        Radau collocation points per element.
    max_iter : int
        IPOPT iteration limit.
    valve_dynamics : bool
        Final fixed-mode re-solve on the model with the valve signal states.
    switch_search : int
        Fixed-mode re-solves allowed for moving switches by one slot.
    starts : tuple of str
        Warm starts of the relaxation, from :data:`STARTS`.
    transcription : str
        One of :data:`TRANSCRIPTION_NAMES`.
    mass_matrix : str
        One of :data:`MASS_MATRIX_FORMS` (collocation only; loads without a mass matrix ignore it).
    mixing_penalty : float
        Relaxed problem: ``mixing_penalty * sum w (1 - w)`` [J per slot] against mixed mode weights.
    integer_stage : str
        One of :data:`INTEGER_STAGES`.
    conventional_model : pathlib.Path or None
        The valve-controlled baseline's model file.
    initial : dict
        State (or cylinder position) name -> initial value (SI).
    params : dict
        Parameter name -> override (SI).
    source : str
        The problem file, named in messages.
    tip_targets : tuple of TipTarget
        Tip targets (resolved into cylinder targets by
        :func:`iehec_ocp.ocp.tip_targets.resolve_tip_targets`).
    gains : pathlib.Path or None
        Velocity-PI gains file of the reference schedules (None: the solver's default).
    payload : float or None
        Payload [kg] on the load's payload parameters (None: the model's).
    stroke_margin : float
        Distance every cylinder keeps from its end stops from its first target on [m] (0: none).
    tip_speed_max : float or None
        Largest tip speed [m/s] (None: no limit).
    joint_limits : dict
        Cylinder -> (lower, upper) angle of the joint it drives [rad].
    settled : bool
        Start in the static equilibrium: each holding chamber at the pressure that holds the load
        (:func:`~iehec_ocp.ocp.initial_rest.holding_state`); else the model's initial pressures.
    """

    name: str
    model: Path | None = None
    horizon: float
    slot: float
    targets: tuple[Target, ...]
    relief_margin: float = 20e5
    p_min: float = 2e5
    v_max: float = 0.15
    min_dwell: float = 0.05
    max_switches: int | None = None
    valves: str = "two"
    regularisation: float = 1.0
    hessian: str = "limited-memory"
    elements_per_slot: int = 2
    degree: int = 3
    max_iter: int = 400
    valve_dynamics: bool = False
    switch_search: int = 0
    starts: tuple[str, ...] = DEFAULT_STARTS
    transcription: str = "collocation"
    mass_matrix: str = "explicit"
    mixing_penalty: float = 0.0
    integer_stage: str = "collocation"
    conventional_model: Path | None = None
    initial: dict[str, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    source: str = "<problem>"
    #: tip targets (resolved into cylinder targets by :func:`iehec_ocp.ocp.tip_targets.resolve_tip_targets`)
    tip_targets: tuple[TipTarget, ...] = ()
    #: velocity-PI gains file of the reference schedules (None: the solver's default)
    gains: Path | None = None
    #: payload [kg] (the load's payload parameters), None: the model's
    payload: float | None = None
    #: distance every cylinder keeps from its end stops from its first target on [m] (0: none)
    stroke_margin: float = 0.0
    #: largest tip speed [m/s] (None: no limit)
    tip_speed_max: float | None = None
    #: cylinder -> (lower, upper) angle of the joint it drives [rad]
    joint_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: start with the holding chambers at the pressures that hold the load (static equilibrium)
    settled: bool = False

    @property
    def n_slots(self) -> int:
        """Number of slots of the horizon."""
        return int(round(self.horizon / self.slot))

    def with_(self, **changes) -> OcpProblem:
        """A copy with some fields replaced (validated again).

        Parameters
        ----------
        **changes
            Field name -> new value.

        Returns
        -------
        OcpProblem
            The validated copy.
        """
        out = replace(self, **changes)
        validate_problem(out)
        return out


# ------------------------------------------------------------------------------------------ the file


class _ProblemTable(SpecModel):
    name: str | None = None
    description: str = ""
    model: ExistingFile = Field(description="the model file, relative to the problem file")
    conventional_model: ExistingFile | None = None
    horizon: float = Field(gt=0, description="the horizon [s], > 0")
    slot: float = Field(gt=0, description="the slot length [s], > 0")
    gains: ExistingFile | None = None
    payload_kg: float | None = Field(None, ge=0)
    settled: bool = False


class _Constraints(SpecModel):
    relief_margin_bar: float | None = Field(None, ge=0)
    p_min_bar: float | None = None
    v_max: float | None = Field(None, gt=0)
    min_dwell_ms: float | None = Field(None, ge=0)
    max_switches: int | None = Field(None, ge=0)
    valves: Literal[VALVE_OPTIONS] | None = None
    stroke_margin_mm: float | None = Field(None, ge=0)
    tip_speed_max: float | None = Field(None, gt=0)
    joint_limits_deg: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = {}


class _Objective(SpecModel):
    regularisation: float | None = Field(None, ge=0)


class _Solver(SpecModel):
    hessian: Literal[HESSIANS] | None = None
    elements_per_slot: int | None = Field(None, ge=1)
    degree: int | None = Field(None, ge=1, le=9)
    max_iter: int | None = Field(None, ge=1)
    valve_dynamics: bool | None = None
    switch_search: int | None = Field(None, ge=0)
    starts: list[Literal[STARTS]] | None = Field(None, min_length=1)
    transcription: Literal[TRANSCRIPTION_NAMES] | None = None
    mass_matrix: Literal[MASS_MATRIX_FORMS] | None = None
    mixing_penalty: float | None = Field(None, ge=0)
    integer_stage: Literal[INTEGER_STAGES] | None = None


class _TargetTable(SpecModel):
    cylinder: str | None = Field(None, description="a cylinder name of the model")
    time: float = Field(gt=0, description="the time of the target [s], on the slot grid")
    position_mm: float | None = Field(None, description="the target position [mm]")
    tip_x_mm: float | None = Field(None, description="the tip's target x [mm] (crane plane)")
    tip_z_mm: float | None = Field(None, description="the tip's target z [mm] (up)")
    tolerance_mm: float = Field(5.0, gt=0)


class _ProblemFile(SpecModel):
    problem: _ProblemTable = Field(description="a [problem] table with model, horizon and slot")
    constraints: _Constraints = _Constraints()
    objective: _Objective = _Objective()
    solver: _Solver = _Solver()
    initial: dict[str, float] = {}  # state name -> value (SI), e.g. "lift.x" = 0.0
    params: dict[str, float] = {}  # parameter name -> value (SI)
    targets: list[_TargetTable] = []


#: File keys in engineering units -> (field of OcpProblem, factor to SI).
_SI = {"relief_margin_bar": ("relief_margin", 1e5), "p_min_bar": ("p_min", 1e5), "min_dwell_ms": ("min_dwell", 1e-3),
       "stroke_margin_mm": ("stroke_margin", 1e-3)}


def load_problem(path: str | Path) -> OcpProblem:
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or Path
        The TOML problem file.

    Returns
    -------
    OcpProblem
        The problem, SI values, paths resolved.

    Raises
    ------
    ProblemError
        On a missing file, a TOML syntax error, a missing or unknown key, or
        an invalid value (the message names the file, the key and the value).
    """
    path = Path(path)
    spec = load_spec(path, _ProblemFile, ProblemError)
    kw: dict = {}
    for table in (spec.constraints, spec.objective, spec.solver):
        for key, value in table.model_dump(exclude_unset=True).items():
            name, scale = _SI.get(key, (key, None))
            kw[name] = value * scale if scale else value
    if "starts" in kw:
        kw["starts"] = tuple(kw["starts"])
    if "joint_limits_deg" in kw:
        kw["joint_limits"] = {c: (math.radians(lo), math.radians(hi))
                              for c, (lo, hi) in kw.pop("joint_limits_deg").items()}
    p = spec.problem
    targets, tips = _targets(spec.targets, path)
    prob = OcpProblem(name=p.name or path.stem, model=p.model, conventional_model=p.conventional_model,
                      horizon=p.horizon, slot=p.slot, targets=targets, initial=dict(spec.initial),
                      params=dict(spec.params), source=str(path), tip_targets=tips, gains=p.gains,
                      payload=p.payload_kg, settled=p.settled, **kw)
    validate_problem(prob)
    return prob


def _targets(tables: list[_TargetTable], path: Path) -> tuple[tuple[Target, ...], tuple[TipTarget, ...]]:
    """Cylinder targets and tip targets of the ``[[targets]]`` tables (each one or the other)."""
    targets, tips = [], []
    for k, t in enumerate(tables):
        where = f"[[targets]] #{k + 1}"
        cyl = t.cylinder is not None or t.position_mm is not None
        tip = t.tip_x_mm is not None or t.tip_z_mm is not None
        if cyl == tip or (cyl and (t.cylinder is None or t.position_mm is None)) or \
                (tip and (t.tip_x_mm is None or t.tip_z_mm is None)):
            raise ProblemError("a target is either a cylinder position or a tip point", path=str(path), key=where,
                               allowed="cylinder + position_mm, or tip_x_mm + tip_z_mm (with time, tolerance_mm)")
        if cyl:
            targets.append(Target(t.cylinder, t.time, 1e-3 * t.position_mm, 1e-3 * t.tolerance_mm))
        else:
            tips.append(TipTarget(t.time, 1e-3 * t.tip_x_mm, 1e-3 * t.tip_z_mm, 1e-3 * t.tolerance_mm, k + 1))
    return tuple(targets), tuple(tips)


def _choice(prob: OcpProblem, key: str, value, choices) -> None:
    if value not in choices:
        raise ProblemError(f"not one of the choices{did_you_mean(value, choices)}", path=prob.source, key=key,
                           value=value, allowed=", ".join(repr(c) for c in choices))


def _on_grid(t: float, slot: float) -> bool:
    m = t / slot
    return abs(m - round(m)) <= 1e-6


def validate_problem(prob: OcpProblem) -> None:
    """Check the consistency of a problem (times on the slot grid, ...).

    Parameters
    ----------
    prob : OcpProblem
        The problem.

    Raises
    ------
    ProblemError
        Naming the source and the offending key and value.
    """
    src = prob.source
    for key in ("horizon", "slot"):
        if not getattr(prob, key) > 0:
            raise ProblemError("out of range", path=src, key=f"[problem] {key}", value=getattr(prob, key),
                               allowed="> 0")
    if not _on_grid(prob.horizon, prob.slot):
        raise ProblemError(f"not a multiple of slot = {prob.slot:g}", path=src, key="[problem] horizon",
                           value=prob.horizon)
    _choice(prob, "[constraints] valves", prob.valves, VALVE_OPTIONS)
    for k, st in enumerate(prob.starts):
        _choice(prob, f"[solver] starts #{k + 1}", st, STARTS)
    _choice(prob, "[solver] hessian", prob.hessian, HESSIANS)
    _choice(prob, "[solver] transcription", prob.transcription, TRANSCRIPTION_NAMES)
    _choice(prob, "[solver] mass_matrix", prob.mass_matrix, MASS_MATRIX_FORMS)
    _choice(prob, "[solver] integer_stage", prob.integer_stage, INTEGER_STAGES)
    if not prob.targets and not prob.tip_targets:
        raise ProblemError("no target: at least one target position is needed", path=src, key="[[targets]]")
    for t in prob.tip_targets:
        where = f"[[targets]] #{t.index}" if t.index else "[[targets]] (tip)"
        if not 0 < t.time <= prob.horizon + 1e-9 or not _on_grid(t.time, prob.slot):
            raise ProblemError(f"not on the slot grid in (0, horizon = {prob.horizon:g}] s (tip target)", path=src,
                               key=f"{where} time", value=t.time)
    for c, (lo, hi) in prob.joint_limits.items():
        if not lo < hi:
            raise ProblemError("empty range", path=src, key=f"[constraints.joint_limits_deg] {c}",
                               value=[round(math.degrees(lo), 6), round(math.degrees(hi), 6)],
                               allowed="[lower, upper], lower < upper")
    for k, t in enumerate(prob.targets):
        where = f"[[targets]] #{k + 1}"
        if not 0 < t.time <= prob.horizon + 1e-9:
            raise ProblemError(f"out of range (target of {t.cylinder})", path=src, key=f"{where} time",
                               value=t.time, allowed=f"in (0, horizon = {prob.horizon:g}] s")
        if not _on_grid(t.time, prob.slot):
            raise ProblemError(f"not a multiple of slot = {prob.slot:g} (target of {t.cylinder})", path=src,
                               key=f"{where} time", value=t.time)
        if not t.tolerance > 0:
            raise ProblemError("out of range", path=src, key=f"{where} tolerance_mm", value=t.tolerance * 1e3,
                               allowed="> 0")
    if prob.min_dwell < 0:
        raise ProblemError("out of range", path=src, key="[constraints] min_dwell_ms", value=prob.min_dwell * 1e3,
                           allowed=">= 0")
