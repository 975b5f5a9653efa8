"""Engineering units allowed in model files, converted to SI in one place.

A key in a model file carries its unit in its suffix when the unit is not SI:
``bore_mm = 100`` is 0.1 m inside the code.  Keys without one of these
suffixes are SI.  This table is the only place where units are converted.
"""

from __future__ import annotations

import math

__all__ = ["SUFFIXES", "split_key", "to_si", "from_si"]

#: suffix -> (factor to SI, SI unit, display unit)
SUFFIXES: dict[str, tuple[float, str, str]] = {
    "_bar": (1e5, "Pa", "bar"),
    "_lpm": (1e-3 / 60.0, "m^3/s", "L/min"),
    "_rpm": (2.0 * math.pi / 60.0, "rad/s", "rpm"),
    "_mm": (1e-3, "m", "mm"),
    "_L": (1e-3, "m^3", "L"),
    "_cm3": (1e-6, "m^3", "cm^3"),
    "_ms": (1e-3, "s", "ms"),
    "_deg": (math.pi / 180.0, "rad", "deg"),
}


def split_key(key: str) -> tuple[str, float]:
    """Split a model-file key into its SI name and conversion factor.

    Parameters
    ----------
    key : str
        Model-file key, e.g. ``"crack_bar"``.

    Returns
    -------
    name : str
        Key without the unit suffix (``"crack"``).
    factor : float
        Multiply the file value by this to get SI (``1e5``).
    """
    for suffix, (factor, _, _) in SUFFIXES.items():
        if key.endswith(suffix) and len(key) > len(suffix):
            return key[: -len(suffix)], factor
    return key, 1.0


def to_si(key: str, value: float) -> float:
    """Convert a model-file value to SI according to its key's suffix.

    Parameters
    ----------
    key : str
        Model-file key with a unit suffix, e.g. ``"bore_mm"``.
    value : float
        Value in the unit of the suffix.

    Returns
    -------
    float
        The value in SI units.
    """
    return float(value) * split_key(key)[1]


def from_si(key: str, value: float) -> float:
    """Convert an SI value back to the unit of the model-file key.

    Parameters
    ----------
    key : str
        Model-file key with a unit suffix, e.g. ``"bore_mm"``.
    value : float
        Value in SI units.

    Returns
    -------
    float
        The value in the unit of the suffix.
    """
    return float(value) / split_key(key)[1]
