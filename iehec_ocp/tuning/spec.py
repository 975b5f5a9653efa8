"""Tuning spec files (``design/tune_*.toml``): the model, the operating grid, the method
and its constraints, and the verification settings."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from iehec_ocp.io.files import read_toml

__all__ = ["METHODS", "TuningSpecError", "GridPoint", "TuningSpec", "load_tuning_spec"]

#: Tuning methods of a spec file.
METHODS = ("migo", "phase_margin", "simc", "cycle_iae")


class TuningSpecError(ValueError):
    """A tuning spec file that cannot be used (names file, key, value)."""


@dataclass(frozen=True)
class GridPoint:
    """One operating point of the tuning grid.

    ``direction`` +1 lifts the load (positive pumping), -1 lowers it;
    ``position`` is a fraction of the stroke; ``mass`` the load [kg].
    """

    cylinder: str
    direction: int
    position: float
    mass: float

    @property
    def label(self) -> str:
        """Short label, e.g. ``lift+ x=0.5 m=500``."""
        return f"{self.cylinder}{'+' if self.direction > 0 else '-'} x={self.position:g} m={self.mass:g}"


@dataclass(frozen=True)
class TuningSpec:
    """A tuning run: model, grid, method and constraints (see ``design/*.toml``)."""

    name: str
    model: Path
    method: str = "migo"
    Ms_max: float = 1.4
    phase_margin_deg: float = 60.0
    speed: float = 0.05
    cylinders: tuple[str, ...] = ("lift", "tilt")
    directions: tuple[int, ...] = (1, -1)
    positions: tuple[float, ...] = (0.1, 0.5, 0.9)
    masses: tuple[float, ...] = (50.0, 500.0)
    hand_gains: Path | None = None
    output: Path | None = None
    step: float = 0.02
    step_duration: float = 0.6
    cycle_duration: float = 20.0
    max_evaluations: int = 60
    source: Path | None = None

    def grid(self) -> list[GridPoint]:
        """Every combination of the grid axes."""
        return [GridPoint(c, d, x, m) for c, d, x, m in
                itertools.product(self.cylinders, self.directions, self.positions, self.masses)]


_KEYS = {
    "tuning": {"name", "model", "method", "Ms_max", "phase_margin_deg", "hand_gains", "output",
               "max_evaluations"},
    "grid": {"cylinders", "directions", "positions", "masses", "speed"},
    "verify": {"step", "step_duration", "cycle_duration"},
}


def load_tuning_spec(path: str | Path) -> TuningSpec:
    """Read and validate a tuning spec (TOML); relative paths are relative to the CWD.

    Raises
    ------
    TuningSpecError
        Naming the file, the key, the value and what is allowed.
    """
    path = Path(path)
    data = read_toml(path, lambda msg: TuningSpecError(f"{path}: {msg}"))
    for table, keys in data.items():
        if table not in _KEYS:
            raise TuningSpecError(f"{path}: unknown table [{table}]; allowed: {sorted(_KEYS)}")
        for k in keys:
            if k not in _KEYS[table]:
                raise TuningSpecError(f"{path}: [{table}] unknown key {k!r}; allowed: {sorted(_KEYS[table])}")
    t, g, v = data.get("tuning", {}), data.get("grid", {}), data.get("verify", {})
    for key in ("name", "model"):
        if key not in t:
            raise TuningSpecError(f"{path}: [tuning] missing key {key!r}")
    method = t.get("method", "migo")
    if method not in METHODS:
        raise TuningSpecError(f"{path}: [tuning] method = {method!r}: allowed {list(METHODS)}")
    spec = TuningSpec(
        name=str(t["name"]), model=Path(t["model"]), method=method,
        Ms_max=float(t.get("Ms_max", 1.4)), phase_margin_deg=float(t.get("phase_margin_deg", 60.0)),
        speed=float(g.get("speed", 0.05)),
        cylinders=tuple(g.get("cylinders", ("lift", "tilt"))),
        directions=tuple(int(d) for d in g.get("directions", (1, -1))),
        positions=tuple(float(x) for x in g.get("positions", (0.1, 0.5, 0.9))),
        masses=tuple(float(m) for m in g.get("masses", (50.0, 500.0))),
        hand_gains=Path(t["hand_gains"]) if "hand_gains" in t else None,
        output=Path(t["output"]) if "output" in t else None,
        step=float(v.get("step", 0.02)), step_duration=float(v.get("step_duration", 0.6)),
        cycle_duration=float(v.get("cycle_duration", 20.0)),
        max_evaluations=int(t.get("max_evaluations", 60)), source=path)
    checks = [
        ("[tuning] Ms_max", spec.Ms_max, spec.Ms_max > 1.0, "> 1"),
        ("[tuning] phase_margin_deg", spec.phase_margin_deg, 0 < spec.phase_margin_deg < 90, "in (0, 90)"),
        ("[grid] speed", spec.speed, 0 < spec.speed <= 0.15, "in (0, 0.15] m/s"),
        ("[grid] directions", spec.directions, set(spec.directions) <= {1, -1} and spec.directions, "+1 / -1"),
        ("[grid] positions", spec.positions, all(0 <= x <= 1 for x in spec.positions) and spec.positions,
         "fractions of the stroke in [0, 1]"),
        ("[grid] masses", spec.masses, all(m > 0 for m in spec.masses) and spec.masses, "> 0 kg"),
        ("[verify] step", spec.step, 0 < spec.step < 0.1, "in (0, 0.1) m/s"),
    ]
    for where, value, ok, allowed in checks:
        if not ok:
            raise TuningSpecError(f"{path}: {where} = {value!r}: allowed {allowed}")
    return spec


# ---------------------------------------------------------------------------
