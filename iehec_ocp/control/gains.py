"""Gains of the IEHEC cylinder-velocity PI controller and the gains file (``[pi]`` table)."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from pydantic import ConfigDict, Field, create_model

from iehec_ocp.io.errors import InputFileError
from iehec_ocp.io.specs import SpecModel, load_spec

__all__ = ["PIGains", "GainsFileError", "load_gains"]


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
