"""Tuning spec files (``design/tune_*.toml``): the model, the operating grid, the method
and its constraints, and the verification settings.

The paths of a spec (``model``, ``hand_gains``, ``output``) are relative to the spec file, like
those of a problem file; its layout is validated by :func:`iehec_ocp.io.specs.load_spec`.
``output`` is the gains file that ``iehec-ocp tune --write-gains`` updates; without that flag the
gains are written only into the run's ``--out`` folder.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from iehec_ocp.io.errors import InputFileError, did_you_mean
from iehec_ocp.io.specs import RelativePath, SpecModel, load_spec
from iehec_ocp.io.validation import check_parameters
from iehec_ocp.model.system import SystemModel

__all__ = ["METHODS", "TuningSpecError", "GridPoint", "TuningSpec", "load_tuning_spec", "check_spec_model"]

#: Tuning methods of a spec file.
METHODS = ("migo", "phase_margin", "simc", "cycle_iae")


class TuningSpecError(InputFileError):
    """A tuning spec file that cannot be used (names file, key, value)."""


@dataclass(frozen=True)
class GridPoint:
    """One operating point of the tuning grid.

    ``direction`` +1 lifts the load (positive pumping), -1 lowers it;
    ``position`` is a fraction of the stroke; ``mass`` the load [kg].

    Attributes
    ----------
    cylinder : str
        Cylinder name.
    direction : int
        +1 lifts the load (positive pumping), -1 lowers it.
    position : float
        Piston position as a fraction of the stroke, in [0, 1].
    mass : float
        Load mass [kg].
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
    """A tuning run: model, grid, method and constraints (see ``design/*.toml``).

    Attributes
    ----------
    name : str
        Name of the run (file names).
    model : pathlib.Path
        The model file.
    method : str
        One of :data:`METHODS`.
    Ms_max : float
        Bound on the maximum sensitivity [-], > 1.
    phase_margin_deg : float
        Target phase margin of the ``phase_margin`` method [deg].
    speed : float
        Piston speed at the operating points [m/s].
    cylinders : tuple of str
        Grid axis: cylinders.
    directions : tuple of int
        Grid axis: +1 lifting, -1 lowering.
    positions : tuple of float
        Grid axis: stroke fractions in [0, 1].
    masses : tuple of float
        Grid axis: load masses [kg].
    hand_gains : pathlib.Path or None
        Hand-tuned gains file to compare with.
    output : pathlib.Path or None
        The gains file that ``iehec-ocp tune --write-gains`` writes.
    step : float
        Velocity-reference step of the verification [m/s].
    step_duration : float
        Simulated time of each verification step [s].
    cycle_duration : float
        Length of the verification thesis cycle [s].
    max_evaluations : int
        Most cycle simulations of the ``cycle_iae`` method.
    source : pathlib.Path or None
        The spec file read, named in messages.
    """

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
        """Every combination of the grid axes.

        Returns
        -------
        list of GridPoint
            The grid points, cylinders varying slowest.
        """
        return [GridPoint(c, d, x, m) for c, d, x, m in
                itertools.product(self.cylinders, self.directions, self.positions, self.masses)]


class _TuningTable(SpecModel):
    name: str = Field(description="the name of the run (file names)")
    model: RelativePath = Field(description="the model file, relative to the spec file")
    method: Literal[METHODS] = "migo"
    Ms_max: float = Field(1.4, gt=1)
    phase_margin_deg: float = Field(60.0, gt=0, lt=90)
    hand_gains: RelativePath | None = None
    output: RelativePath | None = Field(None, description="the gains file that tune --write-gains writes")
    max_evaluations: int = Field(60, ge=1)


class _GridTable(SpecModel):
    cylinders: list[str] = Field(["lift", "tilt"], min_length=1)
    directions: list[Literal[1, -1]] = Field([1, -1], min_length=1)
    positions: list[Annotated[float, Field(ge=0, le=1)]] = Field([0.1, 0.5, 0.9], min_length=1,
                                                               description="fractions of the stroke in [0, 1]")
    masses: list[Annotated[float, Field(gt=0)]] = Field([50.0, 500.0], min_length=1, description="loads > 0 kg")
    speed: float = Field(0.05, gt=0, le=0.15)


class _VerifyTable(SpecModel):
    step: float = Field(0.02, gt=0, lt=0.1)
    step_duration: float = Field(0.6, gt=0)
    cycle_duration: float = Field(20.0, gt=0)


class _TuningFile(SpecModel):
    tuning: _TuningTable = Field(description="a [tuning] table with name and model")
    grid: _GridTable = _GridTable()
    verify: _VerifyTable = _VerifyTable()


def load_tuning_spec(path: str | Path) -> TuningSpec:
    """Read and validate a tuning spec (TOML); relative paths are relative to the spec file.

    Parameters
    ----------
    path : str or Path
        The spec file (TOML).

    Returns
    -------
    TuningSpec
        The validated spec, paths resolved.

    Raises
    ------
    TuningSpecError
        Naming the file, the key, the value and what is allowed.
    """
    path = Path(path)
    f = load_spec(path, _TuningFile, TuningSpecError)
    t, g, v = f.tuning, f.grid, f.verify
    return TuningSpec(
        name=t.name, model=t.model, method=t.method, Ms_max=t.Ms_max, phase_margin_deg=t.phase_margin_deg,
        speed=g.speed, cylinders=tuple(g.cylinders), directions=tuple(g.directions), positions=tuple(g.positions),
        masses=tuple(g.masses), hand_gains=t.hand_gains, output=t.output, step=v.step,
        step_duration=v.step_duration, cycle_duration=v.cycle_duration, max_evaluations=t.max_evaluations,
        source=path)


def check_spec_model(spec: TuningSpec, system: SystemModel) -> None:
    """Check the grid against the model before any trim: its cylinders exist, its masses are in the valid range.

    Parameters
    ----------
    spec : TuningSpec
        The tuning run.
    system : SystemModel
        The model it names.

    Raises
    ------
    TuningSpecError
        Naming the spec file, ``[grid] cylinders #k`` or ``[grid] masses #k``, the value and what is
        allowed (the model's cylinders; a load the model is valid for, see
        :func:`~iehec_ocp.io.validation.check_parameters`).
    """
    topo = system.topology
    names = [c.name for c in topo.cylinders] if topo is not None else []
    for i, c in enumerate(spec.cylinders):
        if c not in names:
            raise TuningSpecError(f"not a cylinder of {spec.model}{did_you_mean(c, names)}", path=spec.source,
                                  key=f"[grid] cylinders #{i + 1}", value=c, allowed=", ".join(names))
    slots = {c.name: c.slot for c in topo.cylinders}
    payloads = {topo.load.slot(slots[c]).payload for c in spec.cylinders} if topo.load is not None else set()
    payloads = sorted(n for n in payloads if n in system.param_index)
    for i, m in enumerate(spec.masses):
        errors = [f for f in check_parameters(system, system.params_with({n: m for n in payloads}))
                  if f.severity == "error"]
        if errors:
            raise TuningSpecError(errors[0].reason, path=spec.source, key=f"[grid] masses #{i + 1}", value=m,
                                  allowed=errors[0].allowed)
