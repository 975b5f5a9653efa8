"""The envelope tables of a tuning spec: ``[envelope]``, ``[uncertainty]``, ``[refine]`` and ``[schedule]``.

With an ``[envelope]`` table a tuning run (:func:`~iehec_ocp.tuning.envelope_run.run_envelope_tuning`)
tunes over the continuous operating envelope instead of the fixed ``[grid]`` (whose ``cylinders``
and ``directions`` still select the cases)::

    [envelope]
    speed_min = 0.02          # m/s, above the Stribeck region of the seal friction
    speed_max = "limit"       # or a number: each cylinder/direction up to its feed limit
    feed_margin = 0.05        # with "limit": stay 5 % below it
    positions = [0.05, 0.95]  # stroke fraction
    masses = [50.0, 500.0]    # load [kg]
    grid = [3, 3, 2]          # initial design grid: points per coordinate (speed, stroke, load)

    [uncertainty]
    Ms_max = 1.5              # bound at every corner of the box
    factors = {beta_e = [0.5, 1.5], volumes = [0.5, 1.5], valve_tau = [0.7, 1.3], shaft_tau = [0.7, 1.3],
               friction = [0.5, 2.0]}

    [refine]
    tolerance = 0.01          # stop when the worst Ms found <= Ms_max + tolerance

    [schedule]
    speeds = 3                # schedule nodes per direction
    loads = 2
    output = "velocity_pi_schedule.toml"
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from iehec_ocp.io.specs import RelativePath, SpecModel
from iehec_ocp.tuning.robust import RefineOptions
from iehec_ocp.tuning.schedule_design import ScheduleGrid

__all__ = ["EnvelopeSpec", "UncertaintySpec", "ScheduleSpec", "DEFAULT_FACTORS", "EnvelopeTable",
           "UncertaintyTable", "RefineTable", "ScheduleSpecTable", "envelope_spec", "uncertainty_spec",
           "refine_options", "schedule_spec"]

#: The uncertainty box of issue 14: bulk modulus 0.5-1.5x, line and hose volumes +-50 %, valve and
#: shaft time constants +-30 %, friction 0.5-2x.
DEFAULT_FACTORS = {"beta_e": (0.5, 1.5), "volumes": (0.5, 1.5), "valve_tau": (0.7, 1.3), "shaft_tau": (0.7, 1.3),
                   "friction": (0.5, 2.0)}

_Fraction = Annotated[float, Field(ge=0, le=1)]
_Range = Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=2, max_length=2)]


@dataclass(frozen=True)
class EnvelopeSpec:
    """The ``[envelope]`` table (see the module docstring).

    Attributes
    ----------
    speed_min : float
        Lowest speed of every case [m/s] (above the Stribeck region of the seal friction).
    speed_max : float or "limit"
        Highest speed [m/s], or ``"limit"``: each cylinder and direction up to its feed limit.
    feed_margin : float
        With ``"limit"``: fraction of the feed limit kept free (the PI's headroom).
    speed_cap : float
        The machine's speed limit [m/s] (thesis: 0.15 m/s); caps the ranges of ``"limit"``.
    positions : tuple of float
        Stroke-fraction range ``[low, high]`` of the active cylinder, in [0, 1].
    masses : tuple of float
        Load range ``[low, high]`` [kg].
    held_positions : tuple of float or None
        Stroke-fraction range of the held cylinder (loads that couple the cylinders: the crane);
        ``None``: the held cylinders stay at their initial state.
    grid : tuple of int
        Points per coordinate of the initial design grid (speed, stroke, load[, held stroke]).
    fold_margin : float
        The critical load band excluded: loads within this fraction of a fold's load
        (:attr:`~iehec_ocp.tuning.envelope.Envelope.fold_margin`).
    """

    speed_min: float = 0.02
    speed_max: float | str = "limit"
    feed_margin: float = 0.05
    speed_cap: float = 0.15
    positions: tuple[float, float] = (0.05, 0.95)
    masses: tuple[float, float] = (50.0, 500.0)
    held_positions: tuple[float, float] | None = None
    grid: tuple[int, ...] = (3, 3, 2)
    fold_margin: float = 0.05


@dataclass(frozen=True)
class UncertaintySpec:
    """The ``[uncertainty]`` table: the bound at the corners and the factor ranges.

    Attributes
    ----------
    Ms_max : float
        ``Ms`` bound at every corner of the uncertainty box [-], > 1.
    factors : dict of str to (float, float)
        Group (:data:`~iehec_ocp.tuning.uncertainty.GROUPS`) or parameter name -> factor range
        ``(low, high)`` (default :data:`DEFAULT_FACTORS`).
    """

    Ms_max: float = 1.5
    factors: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_FACTORS))


@dataclass(frozen=True)
class ScheduleSpec:
    """The ``[schedule]`` table: nodes and the schedule file.

    Attributes
    ----------
    grid : ScheduleGrid
        The schedule's nodes per axis and its refinement settings.
    output : pathlib.Path or None
        The schedule file ``iehec-ocp tune --write-gains`` writes (resolved against the spec file's
        folder); ``None``: the schedule goes only into the run's output folder.
    """

    grid: ScheduleGrid = ScheduleGrid()
    output: Path | None = None


class EnvelopeTable(SpecModel):
    """Layout of the ``[envelope]`` table of a tuning spec (validated; :func:`envelope_spec` converts it).

    Attributes
    ----------
    speed_min : float
        Lowest speed of every case [m/s] (above the Stribeck region of the seal friction).
    speed_max : float or "limit"
        Highest speed [m/s], or ``"limit"``: each cylinder and direction up to its feed limit.
    feed_margin : float
        With ``"limit"``: fraction of the feed limit kept free (the PI's headroom).
    speed_cap : float
        The machine's speed limit [m/s] (thesis: 0.15 m/s); caps the ranges of ``"limit"``.
    positions : list of float
        Stroke-fraction range ``[low, high]`` of the active cylinder, in [0, 1].
    masses : list of float
        Load range ``[low, high]`` [kg].
    held_positions : list of float or None
        Stroke-fraction range of the held cylinder (loads that couple the cylinders: the crane);
        ``None``: the held cylinders stay at their initial state.
    grid : list of int
        Points per coordinate of the initial design grid (speed, stroke, load[, held stroke]), 3 or 4
        values in 1-9.
    fold_margin : float
        The critical load band excluded from the envelope: loads within this fraction of the load at
        a fold of the stable steady state (the PO check valves' critical load region), in [0, 0.5).
    """

    speed_min: float = Field(0.02, gt=0, le=0.15, description="lowest speed [m/s]")
    speed_max: Annotated[float, Field(gt=0, le=0.15)] | Literal["limit"] = Field(
        "limit", description='highest speed [m/s] <= 0.15, or "limit" (each case up to its feed limit)')
    feed_margin: float = Field(0.05, ge=0, lt=0.5)
    speed_cap: float = Field(0.15, gt=0, le=0.15, description="the machine's speed limit [m/s]")
    positions: list[_Fraction] = Field([0.05, 0.95], min_length=2, max_length=2, description="stroke fractions")
    masses: list[Annotated[float, Field(ge=0)]] = Field([50.0, 500.0], min_length=2, max_length=2,
                                                       description="load range [kg]")
    held_positions: list[_Fraction] | None = Field(None, min_length=2, max_length=2,
                                                   description="stroke range of the held cylinder (crane)")
    grid: list[Annotated[int, Field(ge=1, le=9)]] = Field([3, 3, 2], min_length=3, max_length=4)
    fold_margin: float = Field(0.05, ge=0, lt=0.5, description="critical load band: fraction of a fold's load")


class UncertaintyTable(SpecModel):
    """Layout of the ``[uncertainty]`` table (:func:`uncertainty_spec` converts it).

    Attributes
    ----------
    Ms_max : float
        ``Ms`` bound at every corner of the uncertainty box [-], > 1.
    factors : dict of str to list of float
        Group (:data:`~iehec_ocp.tuning.uncertainty.GROUPS`) or parameter name -> factor range
        ``(low, high)`` (default :data:`DEFAULT_FACTORS`).
    """

    Ms_max: float = Field(1.5, gt=1, description="Ms bound at the corners of the uncertainty box")
    factors: dict[str, _Range] = Field(default_factory=lambda: {k: list(v) for k, v in DEFAULT_FACTORS.items()},
                                       description="group or parameter -> [low, high] factor")


class RefineTable(SpecModel):
    """Layout of the ``[refine]`` table: the refinement and certification settings.

    :func:`refine_options` turns it into :class:`~iehec_ocp.tuning.envelope_problem.RefineOptions`,
    whose docstring describes each setting in full.

    Attributes
    ----------
    tolerance : float
        Accepted excess of the worst ``Ms`` found over its bound [-], in [0, 0.5).
    max_rounds : int
        Largest number of tune-and-search rounds (1-50).
    n_sample, n_starts : int
        Latin-hypercube points per case and local searches, nominal model.
    corner_sample, corner_starts : int
        The same per (case, uncertainty corner), and local searches over all corners.
    max_local : int
        Evaluations per local search.
    add_per_round : int
        Largest number of points added to the design grid per round.
    final_factor : int
        Multiplier of the sample sizes in the final certification.
    strict : bool
        Back the gains off into the bounds after convergence and certify again.
    backoff_margin : float
        Margin below the bound the back-off aims at [-], in [0, 0.1).
    seed : int
        Seed of the samples.
    fold_lines, corner_fold_lines : int
        Load lines of the boundary search per case (nominal), and per case and corner.
    fold_scan : int
        Loads scanned per line (2-50).
    """

    tolerance: float = Field(0.01, ge=0, lt=0.5)
    max_rounds: int = Field(8, ge=1, le=50)
    n_sample: int = Field(24, ge=0)
    n_starts: int = Field(4, ge=0)
    corner_sample: int = Field(4, ge=0)
    corner_starts: int = Field(6, ge=0)
    max_local: int = Field(40, ge=1)
    add_per_round: int = Field(4, ge=1)
    final_factor: int = Field(2, ge=1)
    strict: bool = True
    backoff_margin: float = Field(0.002, ge=0, lt=0.1)
    seed: int = 0
    fold_lines: int = Field(8, ge=0)
    corner_fold_lines: int = Field(1, ge=0)
    fold_scan: int = Field(9, ge=2, le=50)


class ScheduleSpecTable(SpecModel):
    """Layout of the ``[schedule]`` table (:func:`schedule_spec` converts it).

    Attributes
    ----------
    speeds : int
        Schedule nodes per direction on the signed-speed axis (1-9).
    loads : int
        Schedule nodes on the load axis (1-9).
    positions : int
        Strokes of each node's initial design points (1-9).
    add_per_round : int
        Points added per refinement round.
    max_rounds : int
        Largest number of refinement rounds (1-100).
    output : pathlib.Path or None
        The schedule file ``iehec-ocp tune --write-gains`` writes, relative to the spec file.
    """

    speeds: int = Field(3, ge=1, le=9, description="schedule nodes per direction")
    loads: int = Field(2, ge=1, le=9)
    positions: int = Field(3, ge=1, le=9, description="strokes of each node's design points")
    add_per_round: int = Field(12, ge=1)
    max_rounds: int = Field(16, ge=1, le=100)
    output: RelativePath | None = None


def envelope_spec(t: EnvelopeTable) -> EnvelopeSpec:
    """The validated table as an :class:`EnvelopeSpec`.

    Parameters
    ----------
    t : EnvelopeTable
        The ``[envelope]`` table.

    Returns
    -------
    EnvelopeSpec
        The same values, lists as tuples.

    Raises
    ------
    ValueError
        If ``positions`` or ``masses`` is not an increasing range ``[low, high]``.
    """
    if t.positions[0] >= t.positions[1] or t.masses[0] >= t.masses[1]:
        raise ValueError("[envelope] positions and masses must be increasing ranges [low, high]")
    return EnvelopeSpec(t.speed_min, t.speed_max, t.feed_margin, t.speed_cap, tuple(t.positions), tuple(t.masses),
                        tuple(t.held_positions) if t.held_positions else None, tuple(t.grid), t.fold_margin)


def uncertainty_spec(t: UncertaintyTable) -> UncertaintySpec:
    """The validated table as an :class:`UncertaintySpec`.

    Parameters
    ----------
    t : UncertaintyTable
        The ``[uncertainty]`` table.

    Returns
    -------
    UncertaintySpec
        The bound and the factor ranges as ``(low, high)`` tuples.
    """
    return UncertaintySpec(t.Ms_max, {k: (float(v[0]), float(v[1])) for k, v in t.factors.items()})


def refine_options(t: RefineTable | None, grid: tuple[int, ...]) -> RefineOptions:
    """:class:`RefineOptions` of the ``[refine]`` table (defaults without one) and the initial grid.

    Parameters
    ----------
    t : RefineTable or None
        The ``[refine]`` table (``None``: every default).
    grid : tuple of int
        Points per coordinate of the initial design grid (the ``[envelope]`` table's ``grid``).

    Returns
    -------
    RefineOptions
        The refinement and certification settings.
    """
    t = t or RefineTable()
    return RefineOptions(tolerance=t.tolerance, max_rounds=t.max_rounds, grid=grid, n_sample=t.n_sample,
                         n_starts=t.n_starts, corner_sample=t.corner_sample, corner_starts=t.corner_starts,
                         max_local=t.max_local, add_per_round=t.add_per_round, final_factor=t.final_factor,
                         strict=t.strict, backoff_margin=t.backoff_margin, seed=t.seed, fold_lines=t.fold_lines,
                         corner_fold_lines=t.corner_fold_lines, fold_scan=t.fold_scan)


def schedule_spec(t: ScheduleSpecTable) -> ScheduleSpec:
    """The validated table as a :class:`ScheduleSpec`.

    Parameters
    ----------
    t : ScheduleSpecTable
        The ``[schedule]`` table.

    Returns
    -------
    ScheduleSpec
        Its nodes and refinement as a :class:`ScheduleGrid`, and the output file.
    """
    return ScheduleSpec(ScheduleGrid(t.speeds, t.loads, t.positions, t.add_per_round, t.max_rounds), t.output)
