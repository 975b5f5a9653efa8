"""The range of static forces and positions each cylinder's model is valid for.

:func:`cylinder_limits` gives, per cylinder and parameter set, what the circuit holds at its relief
setting and what the end stop holds within its modelled compliance; the checks of
:mod:`iehec_ocp.io.validation` and the stroke checks of the simulation compare a run's forces and
positions with it.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from iehec_ocp.io.findings import Finding
from iehec_ocp.model.system import SystemModel

__all__ = ["CylinderLimits", "cylinder_limits", "MIN_COMPLIANCE", "IMPACT_FACTOR"]

#: Smallest end-stop compliance [m] a cylinder is granted (see :func:`cylinder_limits`).
MIN_COMPLIANCE = 1e-3
#: Factor on the end stop's static penetration under the circuit's largest force at the relief
#: setting, for impacts: a suddenly applied force deflects a spring twice as far as a static one.
IMPACT_FACTOR = 2.0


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
