"""The envelope tuning problem: the model, envelope, uncertainty, ``Ms`` bounds and the cached plants.

:class:`EnvelopeProblem` keeps the plants (one trim and linearisation per point, cached), so that
every refinement round (:mod:`iehec_ocp.tuning.robust`) re-evaluates the earlier rounds' points at
the cost of a frequency response only; :class:`RefineOptions` are the refinement's settings.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import control

from iehec_ocp.control.gain_schedule import GainSchedule
from iehec_ocp.control.gains import PIGains
from iehec_ocp.io.solver_chatter import SolverChatter
from iehec_ocp.model.system import SystemModel
from iehec_ocp.tuning.envelope import (
    CriticalLoadError,
    Envelope,
    EnvelopePoint,
    InfeasiblePointError,
    UnstablePlantError,
    envelope_plant,
)
from iehec_ocp.tuning.fold_search import nearest_folds
from iehec_ocp.tuning.loop_response import LoopResponse
from iehec_ocp.tuning.uncertainty import UncertaintyBox

__all__ = ["RefineOptions", "EnvelopeProblem", "GainsAt", "gains_function"]

#: ``gains_at(point) -> (kp, ki)``: the gains a controller applies at an envelope point.
GainsAt = Callable[[EnvelopePoint], tuple[float, float]]


@dataclass(frozen=True)
class RefineOptions:
    """Settings of the adaptive refinement and the certification.

    Attributes
    ----------
    tolerance : float
        Accepted excess of the worst ``Ms`` found over its bound (0.01).
    max_rounds : int
        Largest number of tune-and-search rounds.
    grid : tuple of int
        Points per envelope coordinate of the initial design grid (speed, stroke, load, held stroke).
    n_sample, n_starts : int
        Latin-hypercube points per case and local searches, nominal model.
    corner_sample, corner_starts : int
        The same per (case, uncertainty corner), and local searches over all corners.
    max_local : int
        Evaluations per local search.
    add_per_round : int
        Largest number of points added to the design grid per round (the worst of distinct cases).
    final_factor : int
        The final certification samples ``final_factor`` times as many fresh points and starts a
        local search from the worst point of every case.
    strict : bool
        After convergence, scale the gains down (:func:`back_off`) until the worst ``Ms`` of every
        point visited is within its bound less ``backoff_margin`` (not bound + tolerance), and
        certify again.
    backoff_margin : float
        Margin below the bound the back-off aims at (room for points a later search may find).
    seed : int
        Seed of the samples.
    fold_lines, corner_fold_lines : int
        Load lines of the boundary search (:mod:`iehec_ocp.tuning.fold_band`) per case at nominal
        parameters, and per case and uncertainty corner (the certification: ``final_factor`` times).
    fold_scan : int
        Loads scanned per line before the bisections.
    """

    tolerance: float = 0.01
    max_rounds: int = 8
    grid: tuple[int, ...] = (3, 3, 2, 2)
    n_sample: int = 24
    n_starts: int = 4
    corner_sample: int = 4
    corner_starts: int = 6
    max_local: int = 40
    add_per_round: int = 4
    final_factor: int = 2
    strict: bool = True
    backoff_margin: float = 0.002
    seed: int = 0
    fold_lines: int = 8
    corner_fold_lines: int = 1
    fold_scan: int = 9


class EnvelopeProblem:
    """The model, its envelope and uncertainty, the ``Ms`` bounds, and the cached plants.

    Parameters
    ----------
    system : SystemModel or None
        Open-loop IEHEC circuit (``None`` only with a ``plant`` that does not need it).
    envelope : Envelope
        The operating envelope: cases and coordinate ranges of the points.
    uncertainty : UncertaintyBox, optional
        The uncertain parameter groups; its corners are searched next to the nominal model
        (``None``: nominal model only).
    Ms_max : float
        Bound at nominal parameters.
    Ms_max_uncertain : float
        Bound at the corners of the uncertainty box.
    points_per_decade : int
        Frequency-grid density of the plants' responses.
    plant : callable, optional
        ``plant(point, params) -> control.LTI``, the loop plant at a point with parameter overrides;
        default :func:`~iehec_ocp.tuning.envelope.envelope_plant` of ``system`` (a synthetic family
        of plants in tests).  It raises :class:`InfeasiblePointError` where no steady state exists.
    """

    def __init__(self, system: SystemModel | None, envelope: Envelope, uncertainty: UncertaintyBox | None = None,
                 Ms_max: float = 1.4, Ms_max_uncertain: float = 1.5, points_per_decade: int = 120,
                 plant: Callable[[EnvelopePoint, dict], control.LTI] | None = None) -> None:
        self.system, self.envelope, self.uncertainty = system, envelope, uncertainty
        self.plant = plant or (lambda point, params: envelope_plant(system, point, params)[0])
        self.Ms_max, self.Ms_max_uncertain = float(Ms_max), float(Ms_max_uncertain)
        self.points_per_decade = int(points_per_decade)
        self.cache: dict[EnvelopePoint, LoopResponse | InfeasiblePointError] = {}
        self.branches: dict[EnvelopePoint, float | None] = {}  # static gain of the stable steady state (folds)
        self.bands: dict[EnvelopePoint, float | None] = {}  # the fold within the critical load band, if any
        self.fold_tol = 1e-4  # width of the final bracket of a fold, a fraction of the load range
        self.n_trims = 0
        self.solver_messages: list[str] = []  # CasADi's solver warnings during the trims (KINSOL fallbacks)

    def corners(self) -> list[tuple[float, ...]]:
        """The uncertainty corners (none without an uncertainty box).

        Returns
        -------
        list of tuple
            One factor tuple per corner.
        """
        return self.uncertainty.corners() if self.uncertainty is not None else []

    def bound(self, point: EnvelopePoint) -> float:
        """The ``Ms`` bound at a point: ``Ms_max`` nominal, ``Ms_max_uncertain`` at a corner.

        Parameters
        ----------
        point : EnvelopePoint
            The point (its ``corner`` is empty at nominal parameters).

        Returns
        -------
        float
            The bound.
        """
        return self.Ms_max_uncertain if point.corner else self.Ms_max

    def point(self, case: tuple, z: Sequence[float], clip: bool = True) -> EnvelopePoint:
        """The point of a search case ``(cylinder, direction, corner)`` at coordinates ``z``.

        Parameters
        ----------
        case : tuple
            ``(cylinder, direction, corner)``.
        z : sequence of float
            Coordinates in the case's box (speed, stroke, load[, held stroke]).
        clip : bool
            Clip ``z`` into the box (``False``: the boundary search's loads just outside it).

        Returns
        -------
        EnvelopePoint
            The point, its coordinates rounded to 1e-10 (cache keys).
        """
        if clip:
            p = self.envelope.point(case[:2], z, case[2])
        else:
            held = float(z[3]) if len(z) > 3 else None
            p = EnvelopePoint(case[0], case[1], float(z[0]), float(z[1]), float(z[2]), held, tuple(case[2]))
        return EnvelopePoint(p.cylinder, p.direction, *(round(float(v), 10) for v in (p.speed, p.position, p.mass)),
                             None if p.held_position is None else round(p.held_position, 10), p.corner)

    def response(self, point: EnvelopePoint) -> LoopResponse:
        """The plant's frequency response at a point (trimmed and linearised once, then cached).

        Solver warnings printed during the trim are captured into :attr:`solver_messages`; an
        infeasible point is cached too (its error is raised again on every call).

        Parameters
        ----------
        point : EnvelopePoint
            The point; its ``corner`` selects the uncertainty overrides.

        Returns
        -------
        LoopResponse
            Frequency response of the loop plant (shaft-speed reference [rad/s] -> piston velocity
            [m/s]) on the problem's grid, with its poles.

        Raises
        ------
        InfeasiblePointError
            Where no physical steady state exists.
        """
        hit = self.cache.get(point)
        if hit is None:
            params = self.uncertainty.overrides(point.corner) if self.uncertainty is not None else {}
            self.n_trims += 1
            with SolverChatter() as chatter:  # CasADi's solver warnings: counted in the certificate
                try:
                    hit = LoopResponse(self.plant(point, params), self.points_per_decade)
                except InfeasiblePointError as exc:
                    hit = exc
            self.solver_messages += chatter.messages
            self.cache[point] = hit
        if isinstance(hit, InfeasiblePointError):
            raise hit
        return hit

    def usable(self, points: Iterable[EnvelopePoint]) -> list[EnvelopePoint]:
        """The points with a stable steady state (trimmed if not yet).

        Parameters
        ----------
        points : iterable of EnvelopePoint
            Candidate points.

        Returns
        -------
        list of EnvelopePoint
            Those with a physical, open-loop stable steady state.
        """
        out = []
        for p in points:
            try:
                if self.response(p).open_loop_stable:
                    out.append(p)
            except InfeasiblePointError:
                pass
        return out

    def branch(self, point: EnvelopePoint) -> float | None:
        """The signature of the stable steady state at a point: the plant's static gain (``None``: none).

        Points the problem has trimmed are reused; the others are trimmed into a separate cache (the
        boundary search's scans are not envelope evaluations).

        Parameters
        ----------
        point : EnvelopePoint
            The point.

        Returns
        -------
        float or None
            Static gain [(m/s)/(rad/s)] of the plant on a stable steady state, ``None`` where there is no
            physical one or it is unstable.
        """
        hit = self.cache.get(point)
        if hit is not None:
            return hit.dc_gain if isinstance(hit, LoopResponse) and hit.open_loop_stable else None
        if point not in self.branches:
            params = self.uncertainty.overrides(point.corner) if self.uncertainty is not None else {}
            self.n_trims += 1
            with SolverChatter() as chatter:
                try:
                    r = LoopResponse(self.plant(point, params), 10)
                    self.branches[point] = r.dc_gain if r.open_loop_stable else None
                except InfeasiblePointError:
                    self.branches[point] = None
            self.solver_messages += chatter.messages
        return self.branches[point]

    def fold_near(self, point: EnvelopePoint) -> float | None:
        """The load of a fold within the critical load band of a point, if there is one (cached).

        The point is in the band when the stable branch through it ends (a fold,
        :func:`~iehec_ocp.tuning.fold_search.nearest_folds` along the load at the same speed, stroke
        and corner) at a load ``m_f`` with ``|m - m_f| < fold_margin m_f``.

        Parameters
        ----------
        point : EnvelopePoint
            A point with a stable steady state.

        Returns
        -------
        float or None
            The fold's load [kg] (the middle of a bracket bisected only until it lies wholly within the
            band), or ``None`` (not in the band, or no band: ``fold_margin = 0``).
        """
        f = self.envelope.fold_margin
        if f <= 0.0:
            return None
        if point not in self.bands:
            case, z = (point.cylinder, point.direction, point.corner), self.envelope.coordinates(point)
            m = point.mass
            tol = self.fold_tol * (self.envelope.masses[1] - self.envelope.masses[0])
            def inside(x: float) -> bool:
                return abs(m - x) < f * x

            folds = nearest_folds(lambda c, zz: self.branch(self.point(c, zz, clip=False)), case, z, 2,
                                  max(0.0, m / (1.0 + f) - tol), m / (1.0 - f) + tol, tol=tol,
                                  decided=lambda a, b: inside(a) == inside(b))
            near = [mf for mf in folds if abs(m - mf) < f * mf]
            self.bands[point] = min(near, key=lambda mf: abs(m - mf)) if near else None
        return self.bands[point]

    def ms(self, point: EnvelopePoint, gains_at: GainsAt) -> float:
        """``Ms`` of the loop at a point with the gains the controller applies there.

        Parameters
        ----------
        point : EnvelopePoint
            The point.
        gains_at : callable
            ``gains_at(point) -> (kp, ki)`` (:func:`gains_function`), [(rad/s)/(m/s)], [(rad/s)/m].

        Returns
        -------
        float
            Maximum sensitivity ``max_w |1 / (1 + G C)|`` [-] (``inf`` if the closed loop is unstable).

        Raises
        ------
        InfeasiblePointError
            Where no physical steady state exists; :class:`UnstablePlantError` where the steady
            state is unstable (a pole in the right half-plane: the middle branch of a fold, or a
            mechanical mode with negative damping), which no PI loop can be certified on;
            :class:`CriticalLoadError` where ``Ms`` exceeds the point's bound and the point lies in
            the envelope's critical load band (:meth:`fold_near`), which the envelope excludes.
        """
        r = self.response(point)
        if not r.open_loop_stable:
            raise UnstablePlantError(f"open-loop unstable at {point.label}: pole real part {r.growth_rate:.4g} 1/s")
        kp, ki = gains_at(point)
        value = r.ms(kp, ki)[0]
        if value > self.bound(point):
            mf = self.fold_near(point)
            if mf is not None:
                raise CriticalLoadError(f"critical load band at {point.label}: a fold of the stable steady state near "
                                        f"{mf:.2f} kg, within {100 * self.envelope.fold_margin:g} % (Ms = {value:.4g})")
        return value


def gains_function(gains: PIGains | GainSchedule) -> GainsAt:
    """``gains_at(point)`` of fixed gains or of a schedule (interpolated at signed speed and load).

    Parameters
    ----------
    gains : PIGains or GainSchedule
        Fixed gains, or a schedule on signed speed and load.

    Returns
    -------
    callable
        ``gains_at(point) -> (kp, ki)``.
    """
    if isinstance(gains, GainSchedule):
        def at(point: EnvelopePoint) -> tuple[float, float]:
            g = gains.gains(point.cylinder, point.signed_speed, point.mass)
            return g.kp, g.ki
        return at
    return lambda point: (gains.kp, gains.ki)
