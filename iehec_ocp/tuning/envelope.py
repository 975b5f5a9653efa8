"""The operating envelope of the velocity loop: the speeds the circuit can feed, the envelope box, its plants.

The speeds the circuit can feed are bounded by the boost-flow and pump limits of
:mod:`iehec_ocp.tuning.feed_limits`; above either limit no steady state exists.

An :class:`Envelope` is a box of operating points per cylinder and direction: a speed range (up to
the feed limit), a stroke range, a load range and, for loads that couple the cylinders (the crane's
joints), the held cylinder's stroke (the other boom angle).  :func:`envelope_plant` trims and
linearises exactly at one :class:`EnvelopePoint`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import control
import numpy as np

from iehec_ocp.analysis.linearize import linearize
from iehec_ocp.analysis.loop_states import held_states
from iehec_ocp.analysis.operating_point import OperatingPoint, TrimError
from iehec_ocp.analysis.trim import trim
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import CylinderRole, iehec_topology
from iehec_ocp.tuning.feed_limits import FeedLimit, feed_limits

__all__ = ["EnvelopeError", "InfeasiblePointError", "UnstablePlantError", "CriticalLoadError", "EnvelopePoint",
           "Envelope", "make_envelope",
           "envelope_plant", "payload_parameter"]

Case = tuple[str, int]


class EnvelopeError(ValueError):
    """An envelope the circuit cannot run: the message names the case, the speed and the limit."""


class InfeasiblePointError(ValueError):
    """No physical steady state at an envelope point (trim failed, or pressures below vapour pressure)."""


class UnstablePlantError(InfeasiblePointError):
    """The steady state at an envelope point is itself unstable: no PI loop can be certified there.

    The message starts with ``open-loop unstable`` and gives the largest pole real part.
    """


class CriticalLoadError(InfeasiblePointError):
    """A point within the critical load band: its load is within the envelope's ``fold_margin`` of a fold.

    The message starts with ``critical load band`` and gives the fold's load and the ``Ms`` there.
    """


@dataclass(frozen=True)
class EnvelopePoint:
    """One operating point of the envelope.

    Attributes
    ----------
    cylinder : str
        Active cylinder.
    direction : int
        +1 lifts the load (positive pumping), -1 lowers it.
    speed : float
        Piston speed magnitude [m/s].
    position : float
        Stroke fraction of the active cylinder in [0, 1].
    mass : float
        Load [kg] (the payload parameter of the cylinder's load slot).
    held_position : float or None
        Stroke fraction of the other cylinders (held, valves closed); ``None``: their initial state.
    corner : tuple of float
        Factors on the uncertain parameter groups (empty: nominal parameters).
    """

    cylinder: str
    direction: int
    speed: float
    position: float
    mass: float
    held_position: float | None = None
    corner: tuple[float, ...] = ()

    @property
    def case(self) -> Case:
        """``(cylinder, direction)``."""
        return self.cylinder, self.direction

    @property
    def signed_speed(self) -> float:
        """Speed in the pumping sense (``< 0`` lowers the load) [m/s], the schedule's speed axis."""
        return self.direction * self.speed

    @property
    def label(self) -> str:
        """Short label, e.g. ``tilt- v=0.150 x=0.10 m=500``."""
        s = f"{self.cylinder}{'+' if self.direction > 0 else '-'} v={self.speed:.3f} x={self.position:.2f} " \
            f"m={self.mass:.0f}"
        if self.held_position is not None:
            s += f" held x={self.held_position:.2f}"
        if self.corner:
            s += " corner(" + ",".join(f"{f:g}" for f in self.corner) + ")"
        return s

    def as_dict(self) -> dict:
        """Plain values (for tables and files).

        Returns
        -------
        dict
            ``cylinder``, ``direction``, ``speed`` [m/s], ``position``, ``mass`` [kg], and
            ``held_position`` and ``corner`` (a list of factors) when set.
        """
        d = {"cylinder": self.cylinder, "direction": self.direction, "speed": self.speed,
             "position": self.position, "mass": self.mass}
        if self.held_position is not None:
            d["held_position"] = self.held_position
        if self.corner:
            d["corner"] = list(self.corner)
        return d


@dataclass(frozen=True)
class Envelope:
    """A box of operating points per cylinder and direction (see the module docstring).

    Attributes
    ----------
    speeds : Mapping
        ``(cylinder, direction)`` -> ``(v_min, v_max)`` [m/s]; its keys are the envelope's cases.
    positions : tuple of float
        Stroke-fraction range of the active cylinder.
    masses : tuple of float
        Load range [kg].
    held_positions : tuple of float or None
        Stroke-fraction range of the held cylinders (a coordinate only for loads that couple them).
    limits : tuple of FeedLimit
        The circuit's feed limits the speed ranges were checked against.
    fold_margin : float
        The critical load band excluded from the envelope: loads within this fraction of the load
        at a fold of the stable steady state (where it ceases to exist, or jumps to the other branch
        of the PO check valves' critical load region), at the same speed, stroke and parameters
        (0: none excluded).
    """

    speeds: Mapping[Case, tuple[float, float]]
    positions: tuple[float, float]
    masses: tuple[float, float]
    held_positions: tuple[float, float] | None = None
    limits: tuple[FeedLimit, ...] = field(default=(), compare=False)
    fold_margin: float = 0.0

    @property
    def cases(self) -> tuple[Case, ...]:
        """``(cylinder, direction)`` pairs."""
        return tuple(self.speeds)

    @property
    def names(self) -> tuple[str, ...]:
        """The continuous coordinates of a point."""
        return ("speed", "position", "mass") + (("held_position",) if self.held_positions is not None else ())

    def bounds(self, case: Case) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the continuous coordinates of one case.

        Parameters
        ----------
        case : tuple of (str, int)
            ``(cylinder, direction)``, one of :attr:`cases`.

        Returns
        -------
        lo : numpy.ndarray
            Lower bounds of the coordinates :attr:`names` (speed [m/s], stroke fraction, load [kg][,
            held stroke fraction]), shape ``(len(names),)``.
        hi : numpy.ndarray
            Upper bounds, the same shape.
        """
        rng = [self.speeds[case], self.positions, self.masses]
        if self.held_positions is not None:
            rng.append(self.held_positions)
        lo, hi = np.array([r[0] for r in rng], float), np.array([r[1] for r in rng], float)
        return lo, hi

    def point(self, case: Case, z: Sequence[float], corner: tuple[float, ...] = ()) -> EnvelopePoint:
        """The point of one case at coordinates ``z`` (clipped into the box).

        Parameters
        ----------
        case : tuple of (str, int)
            ``(cylinder, direction)``.
        z : sequence of float
            Coordinates in the order of :attr:`names`: speed [m/s], stroke fraction, load [kg][, held
            stroke fraction].
        corner : tuple of float, optional
            Factors on the uncertain parameter groups (empty: nominal parameters).

        Returns
        -------
        EnvelopePoint
            The point, ``z`` clipped to :meth:`bounds`.
        """
        lo, hi = self.bounds(case)
        z = np.clip(np.asarray(z, float), lo, hi)
        held = float(z[3]) if self.held_positions is not None else None
        return EnvelopePoint(case[0], case[1], float(z[0]), float(z[1]), float(z[2]), held, tuple(corner))

    @staticmethod
    def coordinates(point: EnvelopePoint) -> np.ndarray:
        """The continuous coordinates of a point.

        Parameters
        ----------
        point : EnvelopePoint
            The point.

        Returns
        -------
        numpy.ndarray
            ``[speed, position, mass(, held_position)]`` ([m/s], stroke fraction, [kg], stroke
            fraction), the inverse of :meth:`point`.
        """
        z = [point.speed, point.position, point.mass]
        if point.held_position is not None:
            z.append(point.held_position)
        return np.array(z, float)

    def grid(self, counts: Sequence[int], corner: tuple[float, ...] = ()) -> list[EnvelopePoint]:
        """A full-factorial grid per case, ``counts[k]`` equidistant values of coordinate ``k`` (1: mid-range).

        Parameters
        ----------
        counts : sequence of int
            Values per coordinate, in the order of :attr:`names`, each range's ends included; extra
            entries are ignored, missing ones count as 1 (the mid-range value).
        corner : tuple of float, optional
            Factors on the uncertain parameter groups of every point (empty: nominal parameters).

        Returns
        -------
        list of EnvelopePoint
            The grid points, case by case (in the order of :attr:`cases`), ``prod(counts)`` per case.
        """
        out = []
        counts = list(counts)[: len(self.names)] + [1] * max(0, len(self.names) - len(counts))  # missing: mid-range
        for case in self.cases:
            lo, hi = self.bounds(case)
            axes = [np.linspace(a, b, n) if n > 1 else np.array([0.5 * (a + b)])
                    for a, b, n in zip(lo, hi, counts, strict=True)]
            out += [self.point(case, z, corner) for z in itertools.product(*axes)]
        return out

    def describe(self) -> str:
        """The envelope and its limits, one line per case.

        Returns
        -------
        str
            A header with the stroke, load (and held-stroke) ranges and the excluded critical load
            band, then one line per case with its speed range [m/s] and its :meth:`FeedLimit.describe`.
        """
        lines = [f"envelope: stroke {self.positions[0]:g}-{self.positions[1]:g}, load {self.masses[0]:g}-"
                 f"{self.masses[1]:g} kg" + (f", held stroke {self.held_positions[0]:g}-{self.held_positions[1]:g}"
                                             if self.held_positions is not None else "")]
        if self.fold_margin > 0:
            lines.append(f"  excluded: the critical load band, loads within {100 * self.fold_margin:g} % of the load "
                         "at a fold of the stable steady state (the PO check valves' critical load region, Fig. 3.2)")
        by_case = {(f.cylinder, f.direction): f for f in self.limits}
        for case, (lo, hi) in self.speeds.items():
            f = by_case.get(case)
            lines.append(f"  {case[0]}{'+' if case[1] > 0 else '-'}: {lo:.3f}-{hi:.4f} m/s"
                         + (f"   [{f.describe()}]" if f else ""))
        return "\n".join(lines)


def make_envelope(system: SystemModel, *, cylinders: Sequence[str], directions: Sequence[int], speed_min: float,
                  speed_max: float | str, positions: tuple[float, float], masses: tuple[float, float],
                  held_positions: tuple[float, float] | None = None, feed_margin: float = 0.05,
                  speed_cap: float = 0.15, params: Mapping[str, float] | None = None,
                  fold_margin: float = 0.0) -> Envelope:
    """The envelope box, its speed ranges checked against the circuit's feed limits.

    Parameters
    ----------
    system : SystemModel
        The circuit.
    cylinders, directions : sequence
        The cases.
    speed_min : float
        Lowest speed [m/s] (above the Stribeck region of the seal friction).
    speed_max : float or "limit"
        Highest speed [m/s]; ``"limit"``: each case up to ``min(speed_cap, (1 - feed_margin) limit)``.
    positions, masses, held_positions : tuple of float
        Ranges of the stroke fraction, load [kg] and held cylinders' stroke fraction.
    feed_margin : float
        Fraction of the feed limit kept free with ``"limit"`` (the PI's headroom).
    speed_cap : float
        The machine's speed limit [m/s] (thesis: 0.15 m/s).
    params : mapping, optional
        Parameter overrides at which the limits are evaluated.
    fold_margin : float
        The critical load band excluded (:attr:`Envelope.fold_margin`), a fraction of the fold's load.

    Returns
    -------
    Envelope
        The box, one speed range ``(speed_min, v_max)`` [m/s] per case of ``cylinders x directions``,
        with the feed limits it was checked against.

    Raises
    ------
    EnvelopeError
        When a speed range reaches above its case's feed limit (every such case with its limit),
        or a range is empty.
    """
    limits = feed_limits(system, params)
    by_case = {(f.cylinder, f.direction): f for f in limits}
    speeds, bad = {}, []
    for case in itertools.product(cylinders, directions):
        if case not in by_case:
            raise EnvelopeError(f"{system.name}: no cylinder {case[0]!r}; cylinders are "
                                f"{sorted({f.cylinder for f in limits})}")
        f = by_case[case]
        hi = min(speed_cap, (1.0 - feed_margin) * f.limit) if speed_max == "limit" else float(speed_max)
        if hi >= f.limit:
            bad.append(f"{case[0]} {'lifting' if case[1] > 0 else 'lowering'} at {hi:g} m/s: {f.describe()}")
        elif hi <= speed_min:
            bad.append(f"{case[0]} {'lifting' if case[1] > 0 else 'lowering'}: empty speed range "
                       f"[{speed_min:g}, {hi:g}] m/s ({f.describe()})")
        speeds[case] = (float(speed_min), float(hi))
    if bad:
        raise EnvelopeError(f"{system.name}: the envelope contains speeds the circuit cannot feed:\n  "
                            + "\n  ".join(bad) + "\n(lower speed_max, or set speed_max = \"limit\")")
    return Envelope(speeds, tuple(positions), tuple(masses), held_positions, limits, float(fold_margin))


def payload_parameter(system: SystemModel, cylinder: str) -> str:
    """The parameter name of the load mass on a cylinder (its load slot's payload).

    Parameters
    ----------
    system : SystemModel
        An IEHEC circuit with a load that declares payload parameters.
    cylinder : str
        Cylinder name.

    Returns
    -------
    str
        The parameter name (its value is the load mass [kg]).

    Raises
    ------
    ValueError
        If the cylinder's load slot declares no payload parameter.
    """
    role = iehec_topology(system, symbolic=True).cylinder(cylinder)
    load = system.topology.load
    name = load.slot(role.slot).payload if load is not None else None
    if name is None:
        raise ValueError(f"{system.name}: the load of {cylinder!r} declares no payload parameter")
    return name


def _held_guess(system: SystemModel, p: np.ndarray, role: CylinderRole, fraction: float) -> dict[str, float]:
    """States of a held cylinder at a stroke fraction, its low-pressure chamber at the charge pressure.

    Its closed chambers hold whatever pressures they had when its valves closed; after a motion the
    low-pressure chamber is at the charge pressure and the other holds the load (Eq. 2.16 at rest).
    """
    load = system.topology.load
    values = load.slot_state_values(system.param_names, p, role.slot, fraction * role.stroke, 0.0)
    x = system.state_with(values)
    f_need = 0.0
    g = load.slot(role.slot).gravity_force
    if g is not None and g in system.output_index:
        f_need = -float(system.evaluate_outputs(x, system.u0, p)[g])
    p_c = float(system.topology.at(p).hydraulics.charge_pressure)
    p_c = p_c if math.isfinite(p_c) else float(system.x0[system.state(f"{role.chamber_B}.p")])
    if f_need >= 0:
        p_b, p_a = p_c, (f_need + p_c * role.area_rod) / role.area_piston
    else:
        p_a, p_b = p_c, (p_c * role.area_piston - f_need) / role.area_rod
    return {**values, f"{role.chamber_A}.p": p_a, f"{role.chamber_B}.p": p_b}


def _check_pressures(system: SystemModel, op: OperatingPoint, point: EnvelopePoint, skip: set[str]) -> None:
    """Every pressure of the moving circuit at or above vapour pressure (the cavitation floor's scale)."""
    names = system.param_names
    p_atm, p_cav = (float(op.p[names.index(k)]) if k in names else v
                    for k, v in (("fluid.p_atm", 101325.0), ("fluid.p_cav", 0.3e5)))
    for i, n in enumerate(system.state_names):
        if n.endswith(".p") and n not in skip and op.x[i] + p_atm < p_cav:
            raise InfeasiblePointError(f"no physical steady state at {point.label}: {n} = {op.x[i] / 1e5:.4g} bar is "
                                  f"below vapour pressure ({(p_cav - p_atm) / 1e5:.3g} bar gauge)")


#: Chamber pressures (A, B) above the charge pressure [bar] of the extra trim starts near the quadrant change.
_CROSSOVER_STARTS = ((0.5, 2.0), (2.0, 0.5), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0), (-0.5, 1.5), (1.5, -0.5))


def _linear_plant(system: SystemModel, op: OperatingPoint, role: CylinderRole, pump: str) -> control.StateSpace:
    G = linearize(system, op, inputs=[f"{pump}.omega_ref"], outputs=[role.velocity],
                  remove_states=held_states(system, role.name))
    return role.sign * G


def envelope_plant(system: SystemModel, point: EnvelopePoint,
                   params: Mapping[str, float] | None = None) -> tuple[control.StateSpace, OperatingPoint]:
    """Exact loop plant at an envelope point: shaft-speed reference -> piston velocity (pumping sense).

    As :func:`~iehec_ocp.tuning.run.velocity_plant`, at the point's speed, stroke, load, held
    stroke and parameter overrides ``params`` (the uncertainty corner's values).

    Near the quadrant change of thesis Fig. 3.2 (the load carried by the charge pressure on the
    area difference, both lines near the charge pressure) the steady state is not unique: the PO
    check valves give a fold with two stable branches and an unstable middle one (a real pole in
    the right half-plane; the "critical load region" of pump-controlled asymmetric cylinders).
    The machine rests on a stable branch, so when the first trim is unstable, or fails there, the
    trim is restarted from chamber pressures near the charge pressure and the first stable
    steady state is taken (the unstable one if no start finds another).

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC circuit.
    point : EnvelopePoint
        Where: active cylinder, direction, speed [m/s], stroke fraction, load [kg] (set on the
        cylinder's payload parameter) and held stroke fraction.
    params : mapping, optional
        Parameter overrides (e.g. :meth:`UncertaintyBox.overrides` of the point's corner).

    Returns
    -------
    G : control.StateSpace
        The SISO loop plant, shaft-speed reference [rad/s] -> piston velocity in the pumping sense
        [m/s], the held cylinders' states removed; open-loop unstable if no stable steady state was
        found.
    op : OperatingPoint
        The trimmed operating point it was linearised at.

    Raises
    ------
    InfeasiblePointError
        If no steady state exists there (the trim's message), or one below vapour pressure.
    """
    pv = system.params_with({**(params or {}), payload_parameter(system, point.cylinder): point.mass})
    topo = iehec_topology(system, pv)
    role = topo.cylinder(point.cylinder)
    held = [c for c in topo.cylinders if c.name != point.cylinder]
    skip = {f"{c.chamber_A}.p" for c in held} | {f"{c.chamber_B}.p" for c in held}
    skip |= {f"{n}.p" for n in system.topology.hydraulics.relief_lines}
    guess: dict[str, float] = {}
    if point.held_position is not None:
        for c in held:
            guess.update(_held_guess(system, pv, c, point.held_position))
    p_c = float(system.topology.at(pv).hydraulics.charge_pressure)
    starts: list[dict | None] = [guess or None]
    if math.isfinite(p_c):
        lines = (topo.line1, topo.line2) if role.sign > 0 else (topo.line2, topo.line1)
        starts += [{**guess, f"{role.chamber_A}.p": p_c + 1e5 * da, f"{lines[0]}.p": p_c + 1e5 * da,
                    f"{role.chamber_B}.p": p_c + 1e5 * db, f"{lines[1]}.p": p_c + 1e5 * db}
                   for da, db in _CROSSOVER_STARTS]
    first_error, unstable = None, None
    for x_guess in starts:
        try:
            op = trim(system, cylinder=point.cylinder, speed=point.direction * role.sign * point.speed,
                      position=point.position * role.stroke, params=pv, x_guess=x_guess)
            _check_pressures(system, op, point, skip)
        except (TrimError, InfeasiblePointError) as exc:
            first_error = first_error or exc
            continue
        G = _linear_plant(system, op, role, topo.pump)
        if G.nstates == 0 or np.all(np.linalg.eigvals(G.A).real < 0):
            return G, op
        unstable = unstable or (G, op)
    if unstable is not None:
        return unstable
    raise InfeasiblePointError(str(first_error)) from None
