"""Gains of the IEHEC cylinder-velocity PI controller and the gains file (``[pi]`` table)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import TYPE_CHECKING

from iehec_ocp.io.files import read_toml

if TYPE_CHECKING:
    import control

__all__ = ["PIGains", "load_gains"]


@dataclass(frozen=True)
class PIGains:
    """Gains of the cylinder-velocity PI controller with flow feed-forward.

    The one gains type of the package: the controller reads it, the tuning
    methods return it (:class:`~iehec_ocp.tuning.pi_design.PIDesign` holds
    one), and its feedback part is the parallel PI ``C(s) = kp + ki/s``
    (:meth:`controller`) in a direct-acting loop, so both gains are >= 0.

    Attributes
    ----------
    kp : float
        Proportional gain [(rad/s) / (m/s)].
    ki : float
        Integral gain [(rad/s) / m].
    feedforward : float
        Weight of the flow feed-forward (1 = full, 0 = none) [-].
    tracking_time : float
        Anti-windup back-calculation time constant [s].
    source : str
        Where the gains come from (a gains file, a tuning method).
    """

    kp: float
    ki: float
    feedforward: float = 1.0
    tracking_time: float = 0.05
    source: str = ""

    def __post_init__(self):
        for name in ("kp", "ki", "tracking_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, Real) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PI gain {name} = {v!r} must be a finite number >= 0")
            object.__setattr__(self, name, float(v))
        if self.tracking_time <= 0:
            raise ValueError(f"tracking_time = {self.tracking_time} must be > 0")

    @property
    def integral_time(self) -> float:
        """Integral time ``Ti = kp / ki`` [s] (``inf`` for ``ki = 0``)."""
        return math.inf if self.ki == 0.0 else self.kp / self.ki

    def controller(self) -> control.TransferFunction:
        """The feedback part as a python-control transfer function ``kp + ki/s``.

        Returns
        -------
        control.TransferFunction
            ``(kp s + ki) / s``; the static gain ``kp`` if ``ki == 0`` (no
            pole-zero pair at the origin).  Feed-forward and anti-windup are not
            part of it (they act outside the linear feedback loop).
        """
        import control  # python-control only where a transfer function is wanted (import time)

        if self.ki == 0.0:
            return control.tf([self.kp], [1.0])
        return control.tf([self.kp, self.ki], [1.0, 0.0])


def load_gains(path: str | Path) -> PIGains:
    """Read PI gains from a design file (``[pi]`` table: kp, ki, ...).

    Raises
    ------
    ValueError
        Naming the file and key when a gain is missing or invalid.
    """
    path = Path(path)
    data = read_toml(path, lambda msg: ValueError(f"{path}: gains: {msg}"))
    table = data.get("pi")
    if not isinstance(table, dict):
        raise ValueError(f"{path}: missing table [pi] with kp and ki")
    allowed = {"kp", "ki", "feedforward", "tracking_time"}
    for key in table:
        if key not in allowed:
            raise ValueError(f"{path}: [pi] unknown key {key!r}; allowed: {sorted(allowed)}")
    for key in ("kp", "ki"):
        if key not in table:
            raise ValueError(f"{path}: [pi] missing key {key!r}")
    try:
        return PIGains(**{k: float(v) for k, v in table.items()}, source=str(path))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: [pi] {exc}") from None
