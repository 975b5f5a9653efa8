"""Units of an FMU: each unit string of the model as an FMI ``<Unit>`` with its SI base-unit exponents.

The toolkit writes SI units as short strings (``"Pa"``, ``"m^3/s"``,
``"N s/m"``).  FMI 2.0 declares each unit once in ``<UnitDefinitions>`` with
the exponents of the SI base units (``kg m s A K mol cd rad``), so an importing
tool can check connections, and with display units (``bar`` for ``Pa``) whose
``factor`` maps the SI value to the displayed one (``display = factor * value``).
"""

from __future__ import annotations

import math
import re

__all__ = ["BASE_UNITS", "base_exponents", "derivative_unit", "DISPLAY_UNITS", "fmi_unit"]

#: The SI base units FMI 2.0 knows, in the order of its ``<BaseUnit>`` attributes.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

_SYMBOLS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1}, "mol": {"mol": 1},
    "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "Hz": {"s": -1},
    "1": {},
}
_TOKEN = re.compile(r"^([A-Za-z]+|1)(?:\^(-?\d+))?$")

#: Display units offered for an SI unit: name -> factor (display value = factor * SI value).
DISPLAY_UNITS: dict[str, dict[str, float]] = {
    "Pa": {"bar": 1e-5, "MPa": 1e-6},
    "m^3/s": {"L/min": 6e4},
    "rad/s": {"rpm": 60.0 / (2.0 * math.pi)},
    "m": {"mm": 1e3},
    "m^3": {"L": 1e3, "cm^3": 1e6},
    "s": {"ms": 1e3},
    "rad": {"deg": 180.0 / math.pi},
    "J": {"kJ": 1e-3},
    "W": {"kW": 1e-3},
}


def fmi_unit(unit: str) -> str:
    """The FMI unit name of a model unit string: ``"-"`` (dimensionless) becomes ``"1"``, ``""`` stays empty.

    Parameters
    ----------
    unit : str
        Unit string of the model, e.g. ``"Pa"`` or ``"-"``.

    Returns
    -------
    str
        The FMI unit name.
    """
    unit = unit.strip()
    return "1" if unit == "-" else unit


def base_exponents(unit: str) -> dict[str, int] | None:
    """SI base-unit exponents of a unit string, or None when it cannot be parsed.

    Parameters
    ----------
    unit : str
        E.g. ``"N s/m"`` (numerator factors separated by spaces or ``*``, each
        ``/`` starts a denominator factor group, ``^n`` an exponent).

    Returns
    -------
    dict or None
        Base unit -> non-zero exponent (``{}`` for dimensionless).
    """
    unit = fmi_unit(unit)
    if not unit:
        return None
    out: dict[str, int] = {}
    for k, group in enumerate(unit.split("/")):
        sign = 1 if k == 0 else -1
        for token in group.replace("*", " ").split():
            m = _TOKEN.match(token)
            if not m or m.group(1) not in _SYMBOLS:
                return None
            power = int(m.group(2) or 1)
            for base, e in _SYMBOLS[m.group(1)].items():
                out[base] = out.get(base, 0) + sign * power * e
    return {b: e for b, e in out.items() if e}


def derivative_unit(unit: str) -> str:
    """The unit of a time derivative: ``"m"`` -> ``"m/s"``, ``"m/s"`` -> ``"m/s^2"``, ``"-"`` -> ``"1/s"``.

    Parameters
    ----------
    unit : str
        Unit of the state.

    Returns
    -------
    str
        Unit of its time derivative.
    """
    unit = fmi_unit(unit)
    if unit in ("", "1"):
        return "1/s"
    m = re.search(r"/s(?:\^(\d+))?$", unit)
    if m:
        return f"{unit[:m.start()]}/s^{int(m.group(1) or 1) + 1}"
    return f"{unit}/s"
