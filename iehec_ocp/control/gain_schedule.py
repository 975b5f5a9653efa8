"""A gain schedule of the cylinder-velocity PI: gains per cylinder on a (speed, load) grid, interpolated.

The loop plant of the velocity PI (thesis section 5.4, Fig. 5.4) changes with the operating point:
the on/off valves' pressure drop grows with the flow (Eq. 3.4), so the hydraulic resonance is damped
more at high speed; the load sets the chamber pressures and the moving mass (Eq. 2.16).  A
:class:`GainSchedule` holds, per cylinder, ``kp`` and ``ki`` on a grid of

* the signed piston speed in the pumping sense [m/s] (``> 0`` lifts the load: positive pumping;
  ``< 0`` lowers it), so that one axis carries speed and direction, and
* the load mass [kg] (the payload parameter of the cylinder's load slot),

interpolated bilinearly and clamped at the grid's edges.  The same interpolation is available on
numbers (:meth:`GainSchedule.gains`) and on CasADi expressions (:meth:`GainSchedule.expressions`,
used by :func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`).

The schedule file is a gains file (``[pi]`` table: the fixed gains used where no schedule applies,
feed-forward, tracking time) with one ``[schedule.<cylinder>]`` table per cylinder::

    [pi]
    kp = 300.0
    ki = 18000.0
    [schedule.lift]
    speeds = [-0.15, -0.02, 0.02, 0.064]   # m/s, pumping sense
    loads = [50.0, 500.0]                  # kg
    kp = [[...], [...], [...], [...]]      # one row per speed, one column per load
    ki = [[...], [...], [...], [...]]
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any

import casadi as ca
import numpy as np
from pydantic import ConfigDict, Field

from iehec_ocp.control.gains import GainsFileError, PIGains, load_gains
from iehec_ocp.io.specs import SpecModel, load_spec

__all__ = ["ScheduleTable", "GainSchedule", "load_schedule", "interpolation_weights"]


def _axis(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not out or not all(math.isfinite(v) for v in out):
        raise ValueError(f"schedule axis {name} must be a non-empty list of finite numbers, got {values!r}")
    if any(b <= a for a, b in zip(out, out[1:], strict=False)):
        raise ValueError(f"schedule axis {name} must be strictly increasing, got {list(out)}")
    return out


def interpolation_weights(x: Any, nodes: Sequence[float]) -> list[Any]:
    """Weights of piecewise-linear interpolation on ``nodes`` at ``x`` (clamped to the end nodes).

    ``w_k(x) = max(0, min((x - x_{k-1}) / (x_k - x_{k-1}), (x_{k+1} - x) / (x_{k+1} - x_k)))``
    (the hat functions; the end nodes' outer halves are 1), so that ``sum_k w_k = 1`` and
    ``sum_k w_k f_k`` is the linear interpolant.  Works on floats and on CasADi expressions (the
    expressions are exact piecewise-linear functions with kinks at the nodes).

    Parameters
    ----------
    x : float or casadi.SX
        Where to interpolate.
    nodes : sequence of float
        Strictly increasing nodes.

    Returns
    -------
    list
        One weight per node.
    """
    n = len(nodes)
    if n == 1:
        return [1.0 if not isinstance(x, ca.SX) else ca.SX(1.0)]
    xc = ca.fmin(ca.fmax(x, nodes[0]), nodes[-1])
    out = []
    for k in range(n):
        rise = (xc - nodes[k - 1]) / (nodes[k] - nodes[k - 1]) if k > 0 else None
        fall = (nodes[k + 1] - xc) / (nodes[k + 1] - nodes[k]) if k < n - 1 else None
        w = fall if rise is None else rise if fall is None else ca.fmin(rise, fall)
        out.append(ca.fmax(w, 0.0))
    return out


@dataclass(frozen=True)
class ScheduleTable:
    """The gains of one cylinder on a (signed speed, load) grid.

    Attributes
    ----------
    speeds : tuple of float
        Signed piston speeds in the pumping sense [m/s], increasing (``< 0`` lowers the load).
    loads : tuple of float
        Load masses [kg], increasing.
    kp, ki : numpy.ndarray
        Gains [(rad/s)/(m/s)], [(rad/s)/m], shape ``(len(speeds), len(loads))``, all >= 0.
    """

    speeds: tuple[float, ...]
    loads: tuple[float, ...]
    kp: np.ndarray
    ki: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "speeds", _axis("speeds", self.speeds))
        object.__setattr__(self, "loads", _axis("loads", self.loads))
        shape = (len(self.speeds), len(self.loads))
        for name in ("kp", "ki"):
            v = np.array(getattr(self, name), dtype=float)
            if v.shape != shape or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"schedule {name} must be a {shape[0]} x {shape[1]} table (speeds x loads) of "
                                 f"finite gains >= 0, got {getattr(self, name)!r}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def at(self, speed: Any, load: Any) -> tuple[Any, Any]:
        """``(kp, ki)`` interpolated at a signed speed and a load (floats or CasADi expressions).

        Bilinear in the table's nodes (:func:`interpolation_weights` on each axis), clamped to the
        grid's edges.

        Parameters
        ----------
        speed : float or casadi.SX
            Signed piston speed in the pumping sense [m/s] (``> 0`` lifts the load).
        load : float or casadi.SX
            Load mass [kg].

        Returns
        -------
        kp : float or casadi.SX
            Proportional gain [(rad/s)/(m/s)].
        ki : float or casadi.SX
            Integral gain [(rad/s)/m].
        """
        ws = interpolation_weights(speed, self.speeds)
        wl = interpolation_weights(load, self.loads)
        kp = sum(ws[i] * wl[j] * float(self.kp[i, j]) for i in range(len(ws)) for j in range(len(wl)))
        ki = sum(ws[i] * wl[j] * float(self.ki[i, j]) for i in range(len(ws)) for j in range(len(wl)))
        return kp, ki


@dataclass(frozen=True)
class GainSchedule:
    """Velocity-PI gains scheduled on speed and load, per cylinder (see the module docstring).

    Attributes
    ----------
    tables : Mapping[str, ScheduleTable]
        Cylinder name -> its gain table.
    base : PIGains
        The fixed gains of cylinders without a table, and the feed-forward weight and anti-windup
        tracking time of every loop.
    source : str
        Where the schedule comes from.
    info : Mapping[str, Any]
        Free-form notes on how the schedule was made (read-only; not compared or hashed).
    """

    tables: Mapping[str, ScheduleTable]
    base: PIGains
    source: str = ""
    info: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.base, PIGains):
            raise ValueError(f"base must be PIGains, got {type(self.base).__name__}")
        object.__setattr__(self, "tables", MappingProxyType(dict(self.tables)))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    @property
    def feedforward(self) -> float:
        """Weight of the flow feed-forward (as :attr:`PIGains.feedforward`)."""
        return self.base.feedforward

    @property
    def tracking_time(self) -> float:
        """Anti-windup back-calculation time constant [s]."""
        return self.base.tracking_time

    def gains(self, cylinder: str, speed: float, load: float) -> PIGains:
        """The interpolated gains of one cylinder at a signed speed [m/s] and load [kg].

        Parameters
        ----------
        cylinder : str
            The cylinder (the base gains without a table for it).
        speed : float
            Signed speed in the pumping sense [m/s] (> 0 lifting).
        load : float
            Load mass [kg].

        Returns
        -------
        PIGains
            The base gains with the interpolated ``kp`` and ``ki``.
        """
        table = self.tables.get(cylinder)
        if table is None:
            return self.base
        kp, ki = table.at(float(speed), float(load))
        return PIGains(float(kp), float(ki), self.base.feedforward, self.base.tracking_time,
                       source=f"{self.source or 'schedule'} at {cylinder} {speed:+.3f} m/s, {load:g} kg")

    def expressions(self, cylinder: str, speed: ca.SX, load: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``(kp, ki)`` of one cylinder as CasADi expressions of the scheduling variables.

        Parameters
        ----------
        cylinder : str
            The cylinder.
        speed : casadi.SX
            Signed speed in the pumping sense [m/s].
        load : casadi.SX
            Load mass [kg].

        Returns
        -------
        tuple of casadi.SX
            ``(kp, ki)``, bilinear in the nodes and clamped at the table's ends.
        """
        table = self.tables.get(cylinder)
        if table is None:
            return ca.SX(self.base.kp), ca.SX(self.base.ki)
        return table.at(speed, load)

    def to_toml(self) -> dict:
        """The schedule file's content (``[pi]`` and ``[schedule.<cylinder>]`` tables).

        Returns
        -------
        dict
            ``{"pi": {kp, ki, feedforward, tracking_time}, "schedule": {cylinder: {speeds, loads, kp,
            ki}}}`` as plain floats and lists (the ``kp``/``ki`` tables one row per speed), ready for
            a TOML writer; :func:`load_schedule` reads it back.
        """
        b = self.base
        doc: dict = {"pi": {"kp": b.kp, "ki": b.ki, "feedforward": b.feedforward, "tracking_time": b.tracking_time},
                     "schedule": {}}
        for name, t in self.tables.items():
            doc["schedule"][name] = {"speeds": list(t.speeds), "loads": list(t.loads),
                                     "kp": t.kp.tolist(), "ki": t.ki.tolist()}
        return doc


_Gain = Annotated[float, Field(ge=0)]


class _TableFile(SpecModel):
    speeds: list[float] = Field(min_length=1, description="signed speeds in the pumping sense [m/s], increasing")
    loads: list[float] = Field(min_length=1, description="load masses [kg], increasing")
    kp: list[list[_Gain]] = Field(min_length=1, description="one row per speed, one column per load")
    ki: list[list[_Gain]] = Field(min_length=1, description="one row per speed, one column per load")


class _ScheduleFile(SpecModel):
    model_config = ConfigDict(extra="ignore", strict=True)
    schedule: dict[str, _TableFile] = Field(description="one [schedule.<cylinder>] table per cylinder")


def load_schedule(path: str | Path) -> GainSchedule:
    """Read a schedule file (a gains file with ``[schedule.<cylinder>]`` tables).

    Parameters
    ----------
    path : str or Path
        The schedule file.

    Returns
    -------
    GainSchedule
        The tables and the file's ``[pi]`` gains (for cylinders without a table).

    Raises
    ------
    GainsFileError
        Naming the file, the key and the value, for a missing or invalid table.
    """
    path = Path(path)
    base = load_gains(path)
    f = load_spec(path, _ScheduleFile, GainsFileError)
    tables = {}
    for name, t in f.schedule.items():
        try:
            tables[name] = ScheduleTable(tuple(t.speeds), tuple(t.loads), np.array(t.kp), np.array(t.ki))
        except ValueError as exc:
            raise GainsFileError(str(exc), path=path, key=f"[schedule.{name}]") from None
    return GainSchedule(tables, base, source=str(path))
