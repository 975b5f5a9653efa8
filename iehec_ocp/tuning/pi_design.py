"""PI controller tuning for SISO plants: phase margin, MIGO and SIMC.

The controller is the parallel-form PI

.. math:: C(s) = K_p + K_i / s = K_p (1 + 1/(T_i s)),\\quad T_i = K_p / K_i,

in a unity negative feedback loop ``L = G C``.  Three methods are provided:

1. :func:`~iehec_ocp.tuning.phase_margin.tune_phase_margin` - loop shaping
   at one crossover frequency (as MATLAB ``pidtune``): ``|L(j wc)| = 1`` and
   ``angle L(j wc) = -180 + PM``.
2. :func:`~iehec_ocp.tuning.migo.tune_migo` - Åström-Hägglund MIGO: maximise
   the integral gain ``Ki`` subject to ``max|S| <= Ms_max`` for every plant of
   an operating grid (one robust gain set), and
   :func:`~iehec_ocp.tuning.migo.tune_migo_schedule` for one gain set per
   operating point.
3. :func:`~iehec_ocp.analysis.foptd.fit_foptd` +
   :func:`~iehec_ocp.tuning.simc.tune_simc` - first-order-plus-dead-time
   model of the step response and Skogestad's SIMC rules.

This module holds the result type of all of them, :class:`PIDesign`: the
gains (:class:`~iehec_ocp.control.gains.PIGains`, the controller's type) with
the :class:`~iehec_ocp.analysis.frequency.LoopMetrics` of each design plant.

Units follow the plant: for the IEHEC crane (pump-speed reference [rad/s] to
piston velocity [m/s]) ``kp`` is in (rad/s)/(m/s) and ``ki`` in (rad/s)/m.

References
----------
K. J. Åström, T. Hägglund, *Advanced PID Control*, ISA, 2006 (MIGO, ch. 7).
S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309 (SIMC).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import control

from iehec_ocp.analysis.checks import as_siso
from iehec_ocp.analysis.frequency import LoopMetrics, loop_metrics
from iehec_ocp.control.gains import PIGains

__all__ = ["PIDesign", "plant_list"]


@dataclass(frozen=True)
class PIDesign:
    """A tuned parallel PI controller ``C(s) = kp + ki/s``: the gains, how they were found, their loops.

    Attributes
    ----------
    gains : PIGains
        The gains (:meth:`PIGains.controller` is ``C(s)``; feed-forward and
        tracking time at their defaults).
    method : str
        Tuning method that produced the gains (``"phase_margin"``, ``"MIGO"``,
        ``"SIMC"``, ...).
    crossover : float or None
        Design gain-crossover frequency [rad/s] (phase-margin method).
    metrics : tuple of LoopMetrics
        Loop metrics for each design plant, in the order the plants were given.
    info : Mapping
        Method-specific read-only details (targets, search bounds, ...).
        Excluded from comparison and hashing.
    """

    gains: PIGains
    method: str = "manual"
    crossover: float | None = None
    metrics: tuple[LoopMetrics, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.gains, PIGains):
            raise ValueError(f"gains must be PIGains, got {type(self.gains).__name__}")
        object.__setattr__(self, "metrics", tuple(self.metrics))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    @property
    def Ms_worst(self) -> float:
        """Largest ``Ms`` over :attr:`metrics` (``nan`` if no metrics)."""
        return max((m.Ms for m in self.metrics), default=float("nan"))

    def evaluate_on(self, plants: Sequence[control.LTI] | control.LTI) -> PIDesign:
        """Return a copy whose :attr:`metrics` are computed for other plants.

        Parameters
        ----------
        plants : control.LTI or sequence of control.LTI
            Plants to analyse the fixed gains on.

        Returns
        -------
        PIDesign
            Same gains, method and info; new metrics.
        """
        metrics = tuple(loop_metrics(p, self.gains) for p in plant_list(plants))
        return PIDesign(self.gains, self.method, self.crossover, metrics, self.info)


def plant_list(plants: Sequence[control.LTI] | control.LTI) -> list[control.LTI]:
    """One plant or a non-empty sequence of plants as a list of checked SISO systems (:func:`as_siso`).

    Parameters
    ----------
    plants : sequence of control.LTI or control.LTI
        One SISO plant or a non-empty sequence of them.

    Returns
    -------
    list of control.LTI
        The plants, each checked to be SISO.
    """
    if isinstance(plants, control.LTI):
        plants = [plants]
    if isinstance(plants, Mapping) or not isinstance(plants, Sequence) or len(plants) == 0:
        raise ValueError("plants must be a control.LTI or a non-empty list of control.LTI systems")
    return [as_siso(p, f"plants[{i}]") for i, p in enumerate(plants)]
