"""Gains of the IEHEC cylinder-velocity PI controller and the gains file (``[pi]`` table)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from iehec_ocp.io.files import read_toml

__all__ = ["PIGains", "load_gains"]


@dataclass(frozen=True)
class PIGains:
    """Gains of the cylinder-velocity PI controller with flow feed-forward.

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
    """

    kp: float
    ki: float
    feedforward: float = 1.0
    tracking_time: float = 0.05
    source: str = ""

    def __post_init__(self):
        for name in ("kp", "ki", "tracking_time"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PI gain {name} = {v!r} must be a finite number >= 0")
        if self.tracking_time <= 0:
            raise ValueError(f"tracking_time = {self.tracking_time} must be > 0")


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
