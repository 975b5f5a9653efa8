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

    [initial]                  # optional: state overrides (SI, names of the model's states)
    "lift.x" = 0.0
    [params]                   # optional: parameter overrides (SI)
    "load.lift.mass" = 500.0

    [[targets]]                # one table per target; times on the slot grid
    cylinder = "lift"
    time = 5.0
    position_mm = 200.0
    tolerance_mm = 5.0

Every error names the file, the key and the value (:class:`ProblemError`).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

from iehec_ocp.io.files import read_toml

__all__ = ["ProblemError", "Target", "OcpProblem", "load_problem", "validate_problem", "VALVE_OPTIONS", "HESSIANS",
           "STARTS"]

#: Allowed values of ``[constraints] valves``.
VALVE_OPTIONS = ("two", "one", "choice")
#: Allowed values of ``[solver] hessian``.
HESSIANS = ("limited-memory", "exact")
#: Allowed warm starts of the relaxation (``[solver] starts``): the thesis's 100 ms alternation and the
#: few-switch sequential schedule (:mod:`iehec_ocp.ocp.baselines`), both simulated with the velocity PI.
STARTS = ("thesis", "sequential")


class ProblemError(ValueError):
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
class OcpProblem:
    """An energy-optimal switching problem (see the module docstring for the file)."""

    name: str
    model: Path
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
    starts: tuple[str, ...] = STARTS
    conventional_model: Path | None = None
    initial: dict[str, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    source: str = "<problem>"

    @property
    def n_slots(self) -> int:
        """Number of slots of the horizon."""
        return int(round(self.horizon / self.slot))

    def with_(self, **changes) -> OcpProblem:
        """A copy with some fields replaced (validated again)."""
        from dataclasses import replace

        out = replace(self, **changes)
        validate_problem(out)
        return out


_ALLOWED = {
    "problem": {"name", "model", "horizon", "slot", "description", "conventional_model"},
    "constraints": {"relief_margin_bar", "p_min_bar", "v_max", "min_dwell_ms", "max_switches", "valves"},
    "objective": {"regularisation"},
    "solver": {"hessian", "elements_per_slot", "degree", "max_iter", "valve_dynamics", "switch_search",
               "starts"},
    "initial": None,  # state name -> value (SI), e.g. "lift.x" = 0.0
    "params": None,  # parameter name -> value (SI)
    "targets": {"cylinder", "time", "position_mm", "tolerance_mm"},
}


def _model_path(src: str, path: Path, key: str, value) -> Path:
    """A model-file path of ``[problem]``, relative to the problem file, that exists."""
    if not isinstance(value, str):
        raise ProblemError(f"{src}: [problem] {key} = {value!r} must be a path string")
    out = Path(value)
    if not out.is_absolute():
        out = (path.parent / out).resolve()
    if not out.exists():
        raise ProblemError(f"{src}: [problem] {key} = {value!r}: no such file ({out})")
    return out


def _unknown(src: str, table: str, key: str, allowed) -> ProblemError:
    close = difflib.get_close_matches(key, sorted(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ProblemError(f"{src}: [{table}] unknown key {key!r}{hint}; allowed: {sorted(allowed)}")


def _num(src: str, where: str, value, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProblemError(f"{src}: {where} = {value!r} must be a finite number")
    if positive and value <= 0:
        raise ProblemError(f"{src}: {where} = {value!r} must be > 0")
    if nonneg and value < 0:
        raise ProblemError(f"{src}: {where} = {value!r} must be >= 0")
    return float(value)


def _int(src: str, where: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ProblemError(f"{src}: {where} = {value!r} must be an integer >= {lo}")
    return int(value)


def validate_problem(prob: OcpProblem) -> None:
    """Check the consistency of a problem (times on the slot grid, ...).

    Raises
    ------
    ProblemError
        Naming the source and the offending key and value.
    """
    src = prob.source
    if prob.horizon <= 0 or prob.slot <= 0:
        raise ProblemError(f"{src}: [problem] horizon and slot must be > 0")
    n = prob.horizon / prob.slot
    if abs(n - round(n)) > 1e-6:
        raise ProblemError(f"{src}: [problem] horizon = {prob.horizon} is not a multiple of slot = {prob.slot}")
    if prob.valves not in VALVE_OPTIONS:
        raise ProblemError(f"{src}: [constraints] valves = {prob.valves!r}; allowed: {list(VALVE_OPTIONS)}")
    for st in prob.starts:
        if st not in STARTS:
            raise ProblemError(f"{src}: [solver] starts contains {st!r}; allowed: {list(STARTS)}")
    if prob.hessian not in HESSIANS:
        raise ProblemError(f"{src}: [solver] hessian = {prob.hessian!r}; allowed: {list(HESSIANS)}")
    if not prob.targets:
        raise ProblemError(f"{src}: no [[targets]]: at least one target position is needed")
    for k, t in enumerate(prob.targets):
        where = f"[[targets]] #{k + 1} ({t.cylinder} at {t.time:g} s)"
        if not 0 < t.time <= prob.horizon + 1e-9:
            raise ProblemError(f"{src}: {where}: time = {t.time} must be in (0, horizon = {prob.horizon}]")
        m = t.time / prob.slot
        if abs(m - round(m)) > 1e-6:
            raise ProblemError(f"{src}: {where}: time = {t.time} is not a multiple of slot = {prob.slot}")
        if t.tolerance <= 0:
            raise ProblemError(f"{src}: {where}: tolerance_mm must be > 0")
    if prob.min_dwell < 0:
        raise ProblemError(f"{src}: [constraints] min_dwell_ms = {prob.min_dwell * 1e3} must be >= 0")


def load_problem(path: str | Path) -> OcpProblem:
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or Path
        The TOML problem file.

    Returns
    -------
    OcpProblem

    Raises
    ------
    ProblemError
        On a missing file, a TOML syntax error, a missing or unknown key, or
        an invalid value (the message names the file, the key and the value).
    """
    path = Path(path)
    src = str(path)
    data = read_toml(path, lambda msg: ProblemError(f"{src}: {msg}"))
    for table in data:
        if table not in _ALLOWED:
            raise _unknown(src, "<top level>", table, _ALLOWED)
    for table, keys in _ALLOWED.items():
        if keys is None or table == "targets" or table not in data:
            continue
        if not isinstance(data[table], dict):
            raise ProblemError(f"{src}: [{table}] must be a table")
        for key in data[table]:
            if key not in keys:
                raise _unknown(src, table, key, keys)
    prob_t = data.get("problem")
    if not isinstance(prob_t, dict):
        raise ProblemError(f"{src}: missing table [problem] (name, model, horizon, slot)")
    for key in ("model", "horizon", "slot"):
        if key not in prob_t:
            raise ProblemError(f"{src}: [problem] missing key {key!r}")
    model_path = _model_path(src, path, "model", prob_t["model"])
    kw: dict = {}
    if "conventional_model" in prob_t:
        kw["conventional_model"] = _model_path(src, path, "conventional_model", prob_t["conventional_model"])
    horizon = _num(src, "[problem] horizon", prob_t["horizon"], positive=True)
    slot = _num(src, "[problem] slot", prob_t["slot"], positive=True)
    con = data.get("constraints", {})
    if "relief_margin_bar" in con:
        kw["relief_margin"] = 1e5 * _num(src, "[constraints] relief_margin_bar", con["relief_margin_bar"], nonneg=True)
    if "p_min_bar" in con:
        kw["p_min"] = 1e5 * _num(src, "[constraints] p_min_bar", con["p_min_bar"])
    if "v_max" in con:
        kw["v_max"] = _num(src, "[constraints] v_max", con["v_max"], positive=True)
    if "min_dwell_ms" in con:
        kw["min_dwell"] = 1e-3 * _num(src, "[constraints] min_dwell_ms", con["min_dwell_ms"], nonneg=True)
    if "max_switches" in con:
        kw["max_switches"] = _int(src, "[constraints] max_switches", con["max_switches"], 0)
    if "valves" in con:
        kw["valves"] = con["valves"]
    obj = data.get("objective", {})
    if "regularisation" in obj:
        kw["regularisation"] = _num(src, "[objective] regularisation", obj["regularisation"], nonneg=True)
    sol = data.get("solver", {})
    if "hessian" in sol:
        kw["hessian"] = sol["hessian"]
    for key in ("elements_per_slot", "degree", "max_iter"):
        if key in sol:
            kw[key] = _int(src, f"[solver] {key}", sol[key], 1)
    if "switch_search" in sol:
        kw["switch_search"] = _int(src, "[solver] switch_search", sol["switch_search"], 0)
    if "valve_dynamics" in sol:
        if not isinstance(sol["valve_dynamics"], bool):
            raise ProblemError(f"{src}: [solver] valve_dynamics = {sol['valve_dynamics']!r} must be true or false")
        kw["valve_dynamics"] = sol["valve_dynamics"]
    if "starts" in sol:
        st = sol["starts"]
        if not isinstance(st, list) or not st or not all(isinstance(x, str) for x in st):
            raise ProblemError(f"{src}: [solver] starts = {st!r} must be a non-empty list of names from "
                               f"{list(STARTS)}")
        kw["starts"] = tuple(st)
    if kw.get("degree", 3) > 9:
        raise ProblemError(f"{src}: [solver] degree = {kw['degree']} must be <= 9")
    initial = {}
    for k, v in data.get("initial", {}).items():
        initial[k] = _num(src, f"[initial] {k}", v)
    params = {}
    for k, v in data.get("params", {}).items():
        params[k] = _num(src, f"[params] {k}", v)
    targets_t = data.get("targets", [])
    if not isinstance(targets_t, list):
        raise ProblemError(f"{src}: targets must be an array of tables [[targets]]")
    targets = []
    for k, t in enumerate(targets_t):
        where = f"[[targets]] #{k + 1}"
        if not isinstance(t, dict):
            raise ProblemError(f"{src}: {where} must be a table")
        for key in t:
            if key not in _ALLOWED["targets"]:
                raise _unknown(src, f"targets #{k + 1}", key, _ALLOWED["targets"])
        for key in ("cylinder", "time", "position_mm"):
            if key not in t:
                raise ProblemError(f"{src}: {where} missing key {key!r}")
        if not isinstance(t["cylinder"], str):
            raise ProblemError(f"{src}: {where} cylinder = {t['cylinder']!r} must be a name")
        targets.append(Target(
            t["cylinder"],
            _num(src, f"{where} time", t["time"], positive=True),
            1e-3 * _num(src, f"{where} position_mm", t["position_mm"]),
            1e-3 * _num(src, f"{where} tolerance_mm", t.get("tolerance_mm", 5.0), positive=True),
        ))
    prob = OcpProblem(name=str(prob_t.get("name", path.stem)), model=model_path, horizon=horizon, slot=slot,
                      targets=tuple(targets), initial=initial, params=params, source=src, **kw)
    validate_problem(prob)
    return prob
