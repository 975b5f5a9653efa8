"""Gains of the IEHEC cylinder-velocity PI controller and the gains file (``[pi]`` table)."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from functools import cache
from numbers import Real
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ConfigDict, Field, create_model

from iehec_ocp.io.errors import InputFileError
from iehec_ocp.io.specs import SpecModel, load_spec

if TYPE_CHECKING:
    import control

__all__ = ["PIGains", "GainsFileError", "load_gains"]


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


class GainsFileError(InputFileError):
    """A gains file that cannot be used (names file, key, value)."""


#: Ranges of the gains-file keys; the other fields of :class:`PIGains` are checked by the class itself.
_LIMITS = {"kp": Field(ge=0), "ki": Field(ge=0), "tracking_time": Field(gt=0)}


@cache
def _gains_file() -> type[SpecModel]:
    """The file layout: a ``[pi]`` table with the fields of :class:`PIGains` (less ``source``), so that
    a gain added to the class is a key of the file."""
    hints = typing.get_type_hints(PIGains)
    keys = {}
    for f in dataclasses.fields(PIGains):
        if f.name == "source" or not f.init:
            continue
        limits = _LIMITS.get(f.name)
        ann = typing.Annotated[hints[f.name], limits] if limits is not None else hints[f.name]
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        default = ... if required else (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        keys[f.name] = (ann, default)
    table = create_model("PiTable", __base__=SpecModel, **keys)
    # other tables of a design file are not the gains file's business
    return create_model("GainsFile", __config__=ConfigDict(extra="ignore", strict=True),
                        pi=(table, Field(description="a [pi] table with kp and ki")))


def load_gains(path: str | Path) -> PIGains:
    """Read PI gains from a design file (``[pi]`` table: kp, ki, ...).

    Parameters
    ----------
    path : str or Path
        Design file (TOML) with a ``[pi]`` table.

    Returns
    -------
    PIGains
        The gains, with ``source`` naming the file.

    Raises
    ------
    GainsFileError
        Naming the file, the key, the value and what is allowed when a gain is missing, unknown or
        invalid (a ``ValueError``).
    """
    path = Path(path)
    table = load_spec(path, _gains_file(), GainsFileError).pi
    try:
        return PIGains(**dict(table), source=str(path))
    except (TypeError, ValueError) as exc:
        raise GainsFileError(str(exc), path=path, key="[pi]") from None
