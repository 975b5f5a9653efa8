"""Physical ranges of a run's inputs, checked where a schedule (or a parameter set) meets the model.

The readers of input files check what a file alone can tell (types, signs, names).  What needs
the model is checked here, before any integration, by the command-line tool and by
:meth:`~iehec_ocp.simulation.simulator.Simulator.run` alike:

* every schedule column is an input of the system (or says why not: a typo, with a suggestion,
  or an input that a closed loop sets);
* every command lies in its component's physical range (:attr:`Topology.input_ranges
  <iehec_ocp.model.topology.Topology.input_ranges>`): an on/off valve in ``[0, u_max]``, a 4/3
  valve in ``[-u_max, u_max]``;
* the static force on every cylinder rod (the load's gravity plus an external force input) lies
  in the range the model is valid for (:func:`cylinder_limits`): beyond what the circuit holds at
  its relief setting it is a :class:`RangeWarning` (the load will sink onto its end stop), beyond
  that plus what the end stop holds within its modelled compliance it is an error;
* the initial state is finite and every piston starts inside its stroke (within the compliance).

Findings are :class:`Finding` records; :func:`raise_findings` turns the first error into an
:class:`~iehec_ocp.io.errors.InputFileError` (the message names the file, the key or the row and
column, the value and what is allowed) and the warnings into :class:`RangeWarning`.
"""

from __future__ import annotations

import math
import os
import warnings
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from iehec_ocp.io.errors import NO_VALUE, InputFileError, did_you_mean
from iehec_ocp.io.schedule import Schedule, ScheduleError
from iehec_ocp.model.load import GRAVITY
from iehec_ocp.model.system import SystemModel

__all__ = ["RangeWarning", "Finding", "CylinderLimits", "cylinder_limits", "check_parameters",
           "check_schedule", "check_initial_state", "raise_findings", "validate_run",
           "MIN_COMPLIANCE", "IMPACT_FACTOR"]

#: Smallest end-stop compliance [m] a cylinder is granted (see :func:`cylinder_limits`).
MIN_COMPLIANCE = 1e-3
#: Factor on the end stop's static penetration under the circuit's largest force at the relief
#: setting, for impacts: a suddenly applied force deflects a spring twice as far as a static one.
IMPACT_FACTOR = 2.0
#: Relative slack of the command ranges (an optimiser's bound tolerance, rounding in a CSV file).
RANGE_SLACK = 1e-6


class RangeWarning(UserWarning):
    """An input inside the model's valid range but beyond what the circuit can do.

    The message says what will happen (e.g. the relief opens and the load sinks onto its end stop).
    """


@dataclass(frozen=True)
class Finding:
    """One problem of a run's inputs.

    Attributes
    ----------
    severity : str
        ``"error"`` (the run must not start) or ``"warning"`` (it may, the message says what to expect).
    key : str
        Where: a parameter name (``"load.lift.mass"``), ``"column 'x'"``, ``"row 3, column 'x'"``,
        a state name.
    value : Any
        The offending value (SI), or :data:`~iehec_ocp.io.errors.NO_VALUE`.
    reason, allowed : str
        What is wrong and what would be accepted.
    """

    severity: str
    key: str
    value: Any
    reason: str
    allowed: str = ""

    def error(self, path: str | os.PathLike | None = None,
              cls: type[InputFileError] = InputFileError) -> InputFileError:
        """This finding as an exception of type ``cls`` (naming ``path``).

        Parameters
        ----------
        path : str or path-like, optional
            The file named in the message.
        cls : type of InputFileError, optional
            Exception class (a subclass of :class:`InputFileError`).

        Returns
        -------
        InputFileError
            The exception, not raised.
        """
        return cls(self.reason, path=path, key=self.key, value=self.value, allowed=self.allowed)

    def message(self, path: str | os.PathLike | None = None) -> str:
        """The one-line message (the same as the exception's).

        Parameters
        ----------
        path : str or path-like, optional
            The file named in the message.

        Returns
        -------
        str
            The message.
        """
        return str(self.error(path))


@dataclass(frozen=True)
class CylinderLimits:
    """The range of static forces and positions one cylinder's model is valid for, at one parameter set.

    Attributes
    ----------
    name, slot : str
        The cylinder and its load slot.
    stroke : float
        Stroke [m].
    rated_compliance : float
        The end stop's penetration under the largest force the circuit can press the piston with
        (its relief setting on the piston area), doubled for impacts [m]:
        ``max(MIN_COMPLIANCE, IMPACT_FACTOR p_relief A_A / k)``.  What the end stop may hold of a
        static load within it is the load's share of the valid range.
    compliance : float
        How far past either end of the stroke the end stop is modelled to yield in a run [m]:
        as ``rated_compliance`` with the load's gravity force added to the circuit's,
        ``max(MIN_COMPLIANCE, IMPACT_FACTOR (p_relief A_A + |gravity|) / k)``.  Beyond it a real
        cylinder's stop (a metal shoulder) would hold: the model is not valid there.
    relief_in, relief_out : float
        Largest static force pushing the rod in / pulling it out that the circuit holds below its
        relief setting [N]: ``p_relief A_A`` and ``p_relief A_B`` (0 without a relief valve).
    hold_in, hold_out : float
        Largest static force pushing the rod in / pulling it out the model is valid for [N]: the
        circuit at its relief setting plus the end stop within its rated compliance.
    gravity : float
        The load's gravity force on the rod at the initial state [N] (+ pulls it out; 0 if none).
    force_input : str or None
        The input of an external force along the rod (a mass load's ``<slot>.F_ext``).
    relief_bar : float
        The relief setting used [bar] (``nan`` without a relief valve).
    """

    name: str
    slot: str
    stroke: float
    rated_compliance: float
    compliance: float
    relief_in: float
    relief_out: float
    hold_in: float
    hold_out: float
    gravity: float
    force_input: str | None
    relief_bar: float

    def force_finding(self, parts: Sequence[tuple[str, float]], key: str, value: Any,
                      allowed: str = "") -> Finding | None:
        """The finding for the static force on the rod, or None when it is in range.

        Parameters
        ----------
        parts : sequence of (str, float)
            The forces making it up [N] (+ pulls the rod out), e.g. ``[("gravity", -4905.0),
            ("lift.F_ext", 1e9)]``.
        key : str
            Name of the offending input or parameter, e.g. ``"lift.F_ext"``.
        value : object
            Its value, quoted in the message.
        allowed : str, optional
            What is allowed (default: the range of the static force).

        Returns
        -------
        Finding or None
            An error (non-finite force, or beyond the model's range), a warning (beyond what the circuit can hold), or
            None.
        """
        force = sum(v for _, v in parts)
        if not math.isfinite(force):
            return Finding("error", key, value, "not a finite force", "a finite number")
        inward = force < 0
        load, hold, relief = abs(force), (self.hold_in if inward else self.hold_out), \
            (self.relief_in if inward else self.relief_out)
        what = " + ".join(f"{n} {v:.4g} N" for n, v in parts) + (f" = {force:.4g} N" if len(parts) > 1 else "")
        what = f"the static force on {self.name} ({what}, {'pushing the rod in' if inward else 'pulling it out'})"
        allowed = allowed or f"a static force on the rod in [{-self.hold_in:.4g}, {self.hold_out:.4g}] N"
        at_relief = f"at its relief setting ({self.relief_bar:g} bar)" if math.isfinite(self.relief_bar) \
            else "without a relief valve (no pressure limit to count on)"
        if load > hold:
            return Finding("error", key, value,
                           f"{what} is beyond the model's valid range: the circuit holds {relief:.4g} N {at_relief} "
                           f"and the end stop {hold - relief:.4g} N within its modelled compliance of "
                           f"{self.rated_compliance * 1e3:.3g} mm", allowed)
        if load > relief:
            return Finding("warning", key, value,
                           f"{what} is more than the circuit holds {at_relief}, {relief:.4g} N: the load cannot be "
                           "lifted and sinks onto its end stop when the valves open", allowed)
        return None


_GRAVITY_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _gravity_function(system: SystemModel):
    """Function (x, u, p) -> gravity force on each cylinder's rod (0 where the load declares none)."""
    fn = _GRAVITY_FUNCTIONS.get(system)
    if fn is None:
        import casadi as ca

        topo = system.topology
        slots = {s.name: s for s in topo.load.slots} if topo.load is not None else {}
        exprs = []
        for c in topo.cylinders:
            out = slots[c.slot].gravity_force if c.slot in slots else None
            exprs.append(system.output_expr(out) if out and out in system.output_index else ca.SX(0))
        fn = ca.Function("gravity_on_rods", [system.x, system.u, system.p], [ca.vertcat(*exprs)])
        _GRAVITY_FUNCTIONS[system] = fn
    return fn


def cylinder_limits(system: SystemModel, p: np.ndarray | None = None,
                    x0: np.ndarray | None = None) -> tuple[CylinderLimits, ...]:
    """The valid range of every cylinder of ``system`` at the parameter vector ``p``.

    Parameters
    ----------
    system : SystemModel
        A model built from a netlist (it carries a topology); closed loops built on one too.
    p : ndarray, optional
        Parameter vector (default ``system.p0``).
    x0 : ndarray, optional
        State at which the gravity forces are taken (default ``system.x0``; they depend on the
        pose for the crane).

    Returns
    -------
    tuple of CylinderLimits
        In netlist order; empty for a model without topology or cylinders.
    """
    topo = system.topology
    if topo is None or not topo.cylinders:
        return ()
    p = np.asarray(system.p0 if p is None else p, float)
    x0 = np.asarray(system.x0 if x0 is None else x0, float)
    num = topo.at(p)
    relief = float(num.hydraulics.relief_setting)
    relief = relief if math.isfinite(relief) and relief > 0 else 0.0
    gravity = np.asarray(_gravity_function(system)(x0, system.u0, p), float).ravel()
    slots = {s.name: s for s in num.load.slots} if num.load is not None else {}
    out = []
    for c, g in zip(num.cylinders, gravity, strict=True):
        k = c.endstop_stiffness
        k = float(k) if k is not None and float(k) > 0 else math.inf
        r_in, r_out = relief * c.area_A, relief * c.area_B
        rated = max(MIN_COMPLIANCE, IMPACT_FACTOR * r_in / k)
        compliance = max(MIN_COMPLIANCE, IMPACT_FACTOR * (r_in + abs(float(g))) / k)
        stop = k * rated if math.isfinite(k) else math.inf
        slot = slots.get(c.slot)
        out.append(CylinderLimits(c.name, c.slot, float(c.stroke), rated, compliance, r_in, r_out, r_in + stop,
                                  r_out + stop, float(g), slot.force_input if slot is not None else None,
                                  relief / 1e5 if relief else math.nan))
    return tuple(out)


# ------------------------------------------------------------------------------------------ checks

def check_parameters(system: SystemModel, p: np.ndarray | None = None) -> list[Finding]:
    """Findings on a parameter vector: non-finite values, loads beyond the model's valid range.

    Keys are parameter names (the load's payload parameter for a weight, e.g. ``load.lift.mass``).

    Parameters
    ----------
    system : SystemModel
        The model the parameters belong to.
    p : numpy.ndarray, optional
        Parameter vector (default ``system.p0``).

    Returns
    -------
    list of Finding
        The findings, errors and warnings (empty when all is well).
    """
    p = np.asarray(system.p0 if p is None else p, float)
    found = [Finding("error", n, float(v), "not a finite number", "a finite number")
             for n, v in zip(system.param_names, p, strict=True) if not math.isfinite(v)]
    if found:
        return found
    topo = system.topology
    slots = {s.name: s for s in topo.load.slots} if topo is not None and topo.load is not None else {}
    for lim in cylinder_limits(system, p):
        payload = slots[lim.slot].payload if lim.slot in slots else None
        key = payload if payload in system.param_index else f"{lim.name} gravity force"
        value = float(p[system.param_index[key]]) if key in system.param_index else lim.gravity
        hold = lim.hold_in if lim.gravity < 0 else lim.hold_out
        point_mass = key in system.param_index and math.isclose(abs(lim.gravity), value * GRAVITY, rel_tol=1e-9)
        allowed = f"<= {hold / GRAVITY:.4g} kg (a weight of at most {hold:.4g} N)" if point_mass else ""
        f = lim.force_finding([("gravity", lim.gravity)], key, value, allowed)
        if f is not None:
            found.append(f)
    return found


def check_initial_state(system: SystemModel, x0: np.ndarray, p: np.ndarray | None = None) -> list[Finding]:
    """Findings on an initial state: non-finite entries, pistons outside their strokes (beyond the compliance).

    Parameters
    ----------
    system : SystemModel
        The model the state belongs to.
    x0 : numpy.ndarray
        Initial state vector (SI), length ``system.nx``.
    p : numpy.ndarray, optional
        Parameter vector (default ``system.p0``): the strokes depend on it.

    Returns
    -------
    list of Finding
        The findings (empty when all is well).
    """
    x0 = np.asarray(x0, float)
    if x0.shape != (system.nx,):
        return [Finding("error", "x0", NO_VALUE, f"has shape {x0.shape}", f"a vector of {system.nx} states")]
    bad = [Finding("error", n, float(v), "not a finite number", "a finite initial state")
           for n, v in zip(system.state_names, x0, strict=True) if not math.isfinite(v)]
    if bad:
        return bad
    p = np.asarray(system.p0 if p is None else p, float)
    found = []
    for lim in cylinder_limits(system, p, x0):
        name = system.topology.cylinder(lim.name).position
        pos = _signal_value(system, name, x0, p)
        if not -lim.compliance <= pos <= lim.stroke + lim.compliance:
            found.append(Finding("error", name, pos, f"the piston of {lim.name} starts outside its stroke",
                                 f"[0, {lim.stroke:g}] m (within the end stop's {lim.compliance * 1e3:.3g} mm)"))
    return found


def _signal_value(system: SystemModel, name: str, x: np.ndarray, p: np.ndarray) -> float:
    if name in system.state_index:
        return float(x[system.state_index[name]])
    return float(system.evaluate_outputs(x, system.u0, p)[name])


def check_schedule(system: SystemModel, schedule: Schedule, p: np.ndarray | None = None, *,
                   x0: np.ndarray | None = None, extra_inputs: Sequence[str] = (),
                   closed_hint: str = "") -> list[Finding]:
    """Findings on a schedule for ``system``: unknown columns, commands and forces out of range.

    Parameters
    ----------
    system : SystemModel
        The system the schedule drives (a plant or a closed loop).
    schedule : Schedule
        The input schedule (time [s] and one column per input).
    p : ndarray, optional
        Parameter vector (default ``system.p0``): the ranges depend on it (``u_max``, areas).
    x0 : ndarray, optional
        Initial state (the crane's gravity forces depend on the pose).
    extra_inputs : sequence of str
        Names that would also be accepted (offered as suggestions for a misspelt column, e.g. the
        ``<cyl>.v_ref`` columns that close the velocity loop).
    closed_hint : str
        Why a plant input that a closed loop sets cannot be a column (default: names the loop).

    Returns
    -------
    list of Finding
        The findings (empty when all is well).
    """
    p = np.asarray(system.p0 if p is None else p, float)
    names = list(system.input_names)
    found = _column_findings(system, schedule.values, names, extra_inputs, closed_hint)
    if found:
        return found
    topo = system.topology
    if topo is None:
        return []
    num = topo.at(p)
    for name, (lo, hi) in num.input_ranges.items():
        if name in schedule.values:
            f = _range_finding(schedule, name, float(lo), float(hi), system.units.get(name, ""))
            if f is not None:
                found.append(f)
    found += _force_findings(system, schedule, p, x0)
    return found


def _column_findings(system: SystemModel, columns: Iterable[str], names: list[str], extra: Sequence[str],
                     closed_hint: str) -> list[Finding]:
    topo = system.topology
    plant_inputs = set(topo.input_ranges) if topo is not None else set()
    candidates = names + [n for n in extra if n not in names]
    allowed = "t, " + ", ".join(names) + (f", or {', '.join(extra)}" if extra else "")
    found = []
    for col in columns:
        if col in names:
            continue
        if col in plant_inputs:
            hint = closed_hint or f"the closed loop {system.name!r} sets it"
            found.append(Finding("error", f"column {col!r}", NO_VALUE, f"not an input here: {hint}", allowed))
        else:
            found.append(Finding("error", f"column {col!r}", NO_VALUE,
                                 f"unknown input{did_you_mean(col, candidates)}", allowed))
    return found


def _range_finding(schedule: Schedule, name: str, lo: float, hi: float, unit: str) -> Finding | None:
    v = np.asarray(schedule.values[name], float)
    slack = RANGE_SLACK * max(abs(lo) if math.isfinite(lo) else 0.0, abs(hi) if math.isfinite(hi) else 0.0, 1.0)
    bad = np.flatnonzero((v < lo - slack) | (v > hi + slack))
    if bad.size == 0:
        return None
    k = int(bad[0])
    u = f" {unit}" if unit else ""
    what = "a valve command" if unit == "V" else "an input"
    return Finding("error", f"{schedule.row_name(k)}, column {name!r}", float(v[k]), f"{what} out of its range",
                   f"[{lo:g}, {hi:g}]{u}")


def _force_findings(system: SystemModel, schedule: Schedule, p: np.ndarray, x0) -> list[Finding]:
    found = []
    for lim in cylinder_limits(system, p, x0):
        col = lim.force_input
        if col is None or col not in schedule.values:
            continue
        v = np.asarray(schedule.values[col], float)
        net = v + lim.gravity
        rows = np.flatnonzero(np.where(net < 0, -net > lim.relief_in, net > lim.relief_out) | ~np.isfinite(net))
        lo, hi = -lim.hold_in - lim.gravity, lim.hold_out - lim.gravity
        allowed = (f"[{lo:.4g}, {hi:.4g}] N (so that the static force on the rod, gravity {lim.gravity:.4g} N "
                   "included, stays in the model's valid range)")
        row_findings = [lim.force_finding([("gravity", lim.gravity), (col, float(v[k]))],
                                          f"{schedule.row_name(int(k))}, column {col!r}", float(v[k]), allowed)
                        for k in rows]
        errors = [f for f in row_findings if f is not None and f.severity == "error"]
        found += errors[:1] or [f for f in row_findings if f is not None][:1]
    return found


# ------------------------------------------------------------------------------------------ raising

def raise_findings(findings: Iterable[Finding], path: str | os.PathLike | None = None,
                   cls: type[InputFileError] = InputFileError, *, stacklevel: int = 3) -> None:
    """Warn the warnings (:class:`RangeWarning`) and raise the first error as ``cls``.

    Parameters
    ----------
    findings : iterable of Finding
        Findings from the ``check_*`` functions.
    path : str or path-like, optional
        The file named in the messages.
    cls : type of InputFileError, optional
        Exception class for the first error.
    stacklevel : int, optional
        Stack level of the warnings (as for :func:`warnings.warn`).
    """
    findings = list(findings)
    for f in findings:
        if f.severity == "warning":
            warnings.warn(f.message(path), RangeWarning, stacklevel=stacklevel)
    for f in findings:
        if f.severity == "error":
            raise f.error(path, cls)


def validate_run(system: SystemModel, schedule: Schedule | None, p: np.ndarray | None = None,
                 x0: np.ndarray | None = None, *, path: str | os.PathLike | None = None,
                 params_path: str | os.PathLike | None = None, extra_inputs: Sequence[str] = (),
                 closed_hint: str = "") -> None:
    """Check a run's inputs before integrating: parameters, initial state and schedule.

    Parameters
    ----------
    system : SystemModel
        The system to integrate (a plant or a closed loop).
    schedule : Schedule or None
        The input schedule, or None.
    p : numpy.ndarray, optional
        Parameter vector (default ``system.p0``).
    x0 : numpy.ndarray, optional
        Initial state (default ``system.x0``).
    path : path-like, optional
        The schedule file (named in schedule errors).
    params_path : path-like, optional
        The file the parameters came from (named in parameter errors).
    extra_inputs : sequence of str, optional
        See :func:`check_schedule`.
    closed_hint : str, optional
        See :func:`check_schedule`.

    Raises
    ------
    InputFileError
        For a parameter or initial-state problem; :class:`~iehec_ocp.io.schedule.ScheduleError`
        (naming ``path``, the row and the column) for a schedule problem.
    """
    p = np.asarray(system.p0 if p is None else p, float)
    x0 = np.asarray(system.x0 if x0 is None else x0, float)
    raise_findings(check_parameters(system, p), params_path, stacklevel=4)
    raise_findings(check_initial_state(system, x0, p), params_path, stacklevel=4)
    if schedule is not None:
        raise_findings(check_schedule(system, schedule, p, x0=x0, extra_inputs=extra_inputs,
                                      closed_hint=closed_hint), path, ScheduleError, stacklevel=4)

