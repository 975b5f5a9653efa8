"""The certificate of a robust tuning: the worst ``Ms`` found over the envelope, where, and how it was found.

A :class:`Certificate` is what :func:`~iehec_ocp.tuning.robust.tune_envelope` and
:func:`~iehec_ocp.tuning.schedule_design.tune_schedule` return next to the gains: for the nominal
model and for every corner of the uncertainty box the largest maximum sensitivity the worst-case
search (:mod:`iehec_ocp.tuning.worst_case`) found with the final gains, at which operating point,
with how many evaluations; the refinement rounds; the final design grid.  It is *empirical*: a
search, not a proof, but one that re-evaluates every point any round visited and adds a fresh
space-filling sample and local searches at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from iehec_ocp.control.gain_schedule import GainSchedule
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.envelope import Envelope, EnvelopePoint
from iehec_ocp.tuning.uncertainty import UncertaintyBox

__all__ = ["WorstSummary", "RoundRecord", "Certificate"]


@dataclass(frozen=True)
class WorstSummary:
    """The worst ``Ms`` found in one search (nominal model or one uncertainty corner).

    Attributes
    ----------
    corner : tuple of float
        The corner's factors (empty: nominal).
    bound : float
        The ``Ms`` bound there.
    value : float
        Worst ``Ms`` found (``inf``: a closed loop is unstable).
    point : EnvelopePoint or None
        Where.
    n_evaluations, n_failures : int
        Distinct points evaluated, and those without a physical steady state.
    growth_rate : float
        Largest real part of the plant's poles at the worst point [1/s] (``> 0``: the plant itself is
        unstable there, no PI loop can be certified).
    """

    corner: tuple[float, ...]
    bound: float
    value: float
    point: EnvelopePoint | None
    n_evaluations: int
    n_failures: int = 0
    growth_rate: float = -math.inf

    def ok(self, tolerance: float) -> bool:
        """Whether the worst found is within ``bound + tolerance``.

        Parameters
        ----------
        tolerance : float
            Accepted excess of the worst ``Ms`` found over the bound [-].

        Returns
        -------
        bool
            ``value <= bound + tolerance`` (``False`` for an unstable loop, ``value = inf``).
        """
        return self.value <= self.bound + tolerance


@dataclass(frozen=True)
class RoundRecord:
    """One refinement round: the gains tuned, the worst found with them, the points added.

    Attributes
    ----------
    round : int
        Round number, from 1.
    n_design : int
        Design points the round's gains were tuned on.
    kp, ki : float
        The round's gains [(rad/s)/(m/s)], [(rad/s)/m] (``nan`` for a gain schedule's round).
    worst_nominal : float
        Worst ``Ms`` the round's search found at nominal parameters.
    worst_corner : float
        Worst ``Ms`` found at the uncertainty corners (``-inf`` without an uncertainty box).
    added : tuple of EnvelopePoint
        Points added to the design grid after the round, worst excess first (empty: none beyond
        bound + tolerance).
    n_evaluations : int
        Distinct points the round's searches evaluated.
    seconds : float
        Wall time of the round [s].
    """

    round: int
    n_design: int
    kp: float
    ki: float
    worst_nominal: float
    worst_corner: float
    added: tuple[EnvelopePoint, ...]
    n_evaluations: int
    seconds: float


@dataclass
class Certificate:
    """Worst ``Ms`` over the envelope (nominal and every uncertainty corner) of a gain set or schedule.

    Attributes
    ----------
    gains : PIGains or GainSchedule
        The certified gain set or schedule.
    envelope : Envelope
        The operating envelope searched.
    uncertainty : UncertaintyBox or None
        The uncertainty box whose corners were searched (``None``: nominal model only).
    Ms_max, Ms_max_uncertain : float
        The bounds (nominal; at the uncertainty corners).
    tolerance : float
        Accepted excess of the worst found over the bound.
    nominal : WorstSummary
        The worst found at nominal parameters.
    corners : list of WorstSummary
        One per corner of the uncertainty box.
    rounds : list of RoundRecord
        The refinement rounds that led to the gains.
    design : list of EnvelopePoint
        The final design grid (the plants the gains were tuned on).
    n_trims : int
        Trims and linearisations made.
    seconds : float
        Wall time of the tuning and certification.
    backoff : float
        Factor the tuned gains were scaled by to bring the worst found within the bound (1: none).
    cases : list of WorstSummary
        The worst found per cylinder and direction, nominal parameters.
    failures : list of EnvelopePoint
        Points of the nominal search without a physical steady state.
    unstable : list of (EnvelopePoint, float)
        Points of the nominal search whose steady state is unstable, with the largest pole real
        part [1/s].  Like the points without a steady state they are outside what a PI loop can
        be certified on (the circuit has no stable operating point there: the critical load
        region of the PO check valves, a boom mode with negative damping); both are excluded from
        the worst ``Ms`` and listed.
    n_solver_messages : int
        Solver warnings captured during the trims (KINSOL's, when Newton failed and it was tried next;
        the trim's own result decides, so they are counted, not printed).
    folds : list of (EnvelopePoint, float)
        The boundary search's folds of the stable steady state: the last stable point next to each and
        the fold's load [kg] (:mod:`iehec_ocp.tuning.fold_band`).
    edges : list of (EnvelopePoint, float)
        The critical load band's edges inside the envelope and ``Ms`` there (``nan``: no stable steady
        state); they are part of the certified envelope and of every search.
    band : list of (EnvelopePoint, str)
        Search points (nominal and at the corners) inside the critical load band with ``Ms`` above
        their bound, excluded from the worst ``Ms`` as the envelope excludes the band, with the
        reason (the fold's load and the ``Ms`` there).
    fold_lines : int
        Load lines the boundary search scanned.
    """

    gains: PIGains | GainSchedule
    envelope: Envelope
    uncertainty: UncertaintyBox | None
    Ms_max: float
    Ms_max_uncertain: float
    tolerance: float
    nominal: WorstSummary
    corners: list[WorstSummary] = field(default_factory=list)
    rounds: list[RoundRecord] = field(default_factory=list)
    design: list[EnvelopePoint] = field(default_factory=list)
    n_trims: int = 0
    seconds: float = 0.0
    backoff: float = 1.0
    cases: list[WorstSummary] = field(default_factory=list)
    failures: list[EnvelopePoint] = field(default_factory=list)
    unstable: list[tuple[EnvelopePoint, float]] = field(default_factory=list)
    n_solver_messages: int = 0
    folds: list[tuple[EnvelopePoint, float]] = field(default_factory=list)
    edges: list[tuple[EnvelopePoint, float]] = field(default_factory=list)
    band: list[tuple[EnvelopePoint, str]] = field(default_factory=list)
    fold_lines: int = 0

    @property
    def certified(self) -> bool:
        """Whether the nominal and every corner's worst found are within their bound + tolerance.

        Only the points with a stable steady state count; :attr:`excluded` counts the others.
        """
        return self.nominal.ok(self.tolerance) and all(c.ok(self.tolerance) for c in self.corners)

    @property
    def excluded(self) -> int:
        """Points of the nominal search without a stable steady state (no steady state, or an unstable one)."""
        return len(self.failures) + len(self.unstable)

    @property
    def worst_corner(self) -> WorstSummary | None:
        """The corner with the largest worst ``Ms``."""
        return max(self.corners, key=lambda c: c.value, default=None)

    @property
    def n_evaluations(self) -> int:
        """Distinct (point, corner) evaluations of the final gains."""
        return self.nominal.n_evaluations + sum(c.n_evaluations for c in self.corners)

    def _gains_text(self) -> str:
        g = self.gains
        if isinstance(g, PIGains):
            return f"Kp = {g.kp:.4g} (rad/s)/(m/s), Ki = {g.ki:.4g} (rad/s)/m"
        n = sum(t.kp.size for t in g.tables.values())
        return f"gain schedule, {n} nodes on (speed, load) for {', '.join(g.tables)}"

    def table(self) -> str:
        """The certificate as text.

        Returns
        -------
        str
            Multi-line report: the verdict and gains, the envelope and uncertainty box, the worst
            ``Ms`` nominal (per case) and at the corners (the five worst), the excluded points, and
            one line per refinement round.
        """
        verdict = "CERTIFIED" if self.certified else "NOT CERTIFIED"
        if self.excluded:
            verdict += f" where the steady state is stable; {self.excluded} points without one excluded"
        if self.envelope.fold_margin > 0:
            verdict += f"; outside the critical load band ({100 * self.envelope.fold_margin:g} % of a fold's load)"
        lines = [f"certificate ({verdict}, tolerance {self.tolerance:g}): {self._gains_text()}",
                 self.envelope.describe()]
        if self.uncertainty is not None:
            lines.append(self.uncertainty.describe())
        n = self.nominal
        lines.append(f"nominal: worst Ms = {n.value:.4f} (bound {n.bound:g}) at {n.point.label if n.point else '-'}"
                     f"; {n.n_evaluations} evaluations, {n.n_failures} without steady state")
        for c in self.cases:
            lines.append(f"  {c.value:.4f} at {c.point.label if c.point else '-'} ({c.n_evaluations} evaluations)")
        if self.failures:
            lines.append(f"  no steady state at {len(self.failures)} points, e.g. "
                         + "; ".join(p.label for p in self.failures[:3]))
        if self.unstable:
            worst = sorted(self.unstable, key=lambda u: -u[1])
            lines.append(f"  open-loop unstable at {len(self.unstable)} points (excluded from the worst Ms; no PI "
                         "loop can be certified there), e.g. "
                         + "; ".join(f"{p.label} ({g:.3g} 1/s)" for p, g in worst[:3]))
        lines += self._band_lines()
        if self.corners:
            w = self.worst_corner
            ok = sum(c.ok(self.tolerance) for c in self.corners)
            lines.append(f"uncertainty corners: {ok}/{len(self.corners)} within {self.Ms_max_uncertain:g} + "
                         f"{self.tolerance:g}; worst Ms = {w.value:.4f} at {w.point.label if w.point else '-'} "
                         f"[{self.uncertainty.describe_corner(w.corner)}]; {sum(c.n_evaluations for c in self.corners)}"
                         " evaluations")
            for c in sorted(self.corners, key=lambda c: -c.value)[:5]:
                lines.append(f"  {c.value:.4f} at {c.point.label if c.point else '-'} "
                             f"[{self.uncertainty.describe_corner(c.corner)}]")
        lines.append(f"refinement: {len(self.rounds)} rounds, final design grid {len(self.design)} points, "
                     f"{self.n_trims} trims + linearisations ({self.n_solver_messages} solver warnings captured), "
                     f"{self.seconds:.1f} s"
                     + (f"; gains backed off x{self.backoff:.4f} into the bound" if self.backoff != 1.0 else ""))
        for r in self.rounds:
            gains = f", Kp = {r.kp:.4g}, Ki = {r.ki:.4g}" if math.isfinite(r.kp) else ""
            lines.append(f"  round {r.round}: {r.n_design} design points{gains}; worst nominal {r.worst_nominal:.4f}, "
                         f"corners {r.worst_corner:.4f}; {len(r.added)} added"
                         + (f" (worst: {r.added[0].label})" if r.added else ""))
        return "\n".join(lines)

    def _band_lines(self) -> list[str]:
        f = self.envelope.fold_margin
        out = [f"boundary search: {self.fold_lines} load lines, {len(self.folds)} folds of the stable steady state"
               + (f", e.g. {self.folds[0][0].label} (fold at {self.folds[0][1]:.2f} kg)" if self.folds else "")]
        ok = [(p, v) for p, v in self.edges if not math.isnan(v)]
        what = f"edges of the critical load band (loads {100 * f:g} % from a fold)" if f > 0 else \
            "last stable points next to the folds (no band excluded)"
        if ok:
            p, v = max(ok, key=lambda e: e[1])
            out.append(f"  {len(self.edges)} {what} evaluated: worst Ms {v:.4f} at {p.label}")
        if self.band:
            worst = max(self.band, key=lambda b: float(b[1].rsplit("Ms = ", 1)[-1].rstrip(")")))
            out.append(f"  excluded (inside the critical load band, not certified): {len(self.band)} search points "
                       f"above their bound, e.g. {worst[1]}")
        return out

    def as_dict(self) -> dict[str, Any]:
        """Plain values for a TOML/JSON file.

        Returns
        -------
        dict of str to Any
            The verdict, bounds, tolerance, the nominal, per-corner and per-case summaries (worst
            ``Ms``, ``"inf"`` for an unstable loop, evaluations, failures, the point), the counts
            (rounds, evaluations, trims, solver warnings), wall time [s], back-off factor, the
            excluded points and the final design grid (:meth:`EnvelopePoint.as_dict` each).
        """
        def summary(s: WorstSummary) -> dict:
            d = {"bound": s.bound, "worst_Ms": s.value if math.isfinite(s.value) else "inf",
                 "evaluations": s.n_evaluations, "failures": s.n_failures}
            if s.corner:
                d["corner"] = self.uncertainty.describe_corner(s.corner)
            if s.point is not None:
                d["point"] = s.point.as_dict()
            return d

        return {"certified": self.certified, "excluded": self.excluded, "tolerance": self.tolerance,
                "Ms_max": self.Ms_max, "Ms_max_uncertain": self.Ms_max_uncertain, "nominal": summary(self.nominal),
                "corners": [summary(c) for c in self.corners], "rounds": len(self.rounds),
                "evaluations": self.n_evaluations, "trims": self.n_trims,
                "solver_warnings": self.n_solver_messages, "seconds": self.seconds,
                "backoff": self.backoff, "cases": [summary(c) for c in self.cases],
                "no_steady_state": [p.as_dict() for p in self.failures],
                "open_loop_unstable": [{**p.as_dict(), "growth_rate": g} for p, g in self.unstable],
                "fold_margin": self.envelope.fold_margin, "fold_lines": self.fold_lines,
                "folds": [{**p.as_dict(), "fold_load": m} for p, m in self.folds],
                "band_edges": [{**p.as_dict(), "Ms": v if math.isfinite(v) else str(v)} for p, v in self.edges],
                "critical_load_band": [{**p.as_dict(), "reason": why} for p, why in self.band],
                "design": [p.as_dict() for p in self.design]}
