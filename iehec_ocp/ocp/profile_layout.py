"""The schedule family of the smooth-profile shooting: stages, decision vector, slot schedule.

One *stage* per cylinder move between two target times (the few-switch blocks of
:func:`~iehec_ocp.ocp.warm_start.few_switch_blocks`), each a raised-cosine trapezoid of the shaft speed
(:func:`~iehec_ocp.ocp.warm_start.ramp_profile`) whose integral is the stage's shaft angle ``W``: the
displaced volume is ``V_p eta_vol W`` (Eq. 3.2), the guess ``W_0 = sigma a_1 dx / (V_p eta_vol)``.  The
optimiser (:mod:`iehec_ocp.ocp.profile_shooting`) varies ``W / W_0``, the ramp shares and the cut points
between the stages of each target interval.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.warm_start import few_switch_blocks, mode_index, ramp_profile
from iehec_ocp.simulation.simulator import SimulationError

__all__ = ["ProfileStage", "ProfileLayout", "profile_layout", "stage_at", "ANGLE_FACTOR_BOUNDS", "RAMP_BOUNDS",
           "MIN_STAGE_SHARE"]

#: Bounds of the shaft-angle factor ``W / W_0`` of a stage.
ANGLE_FACTOR_BOUNDS = (0.3, 2.0)
#: Bounds of a stage's ramp share (0.5: a raised-cosine bell without a constant part).
RAMP_BOUNDS = (0.1, 0.5)
#: Smallest share of its target interval a stage keeps.
MIN_STAGE_SHARE = 0.1


@dataclass(frozen=True)
class ProfileStage:
    """One cylinder move (or an idle interval) of the profile family.

    Attributes
    ----------
    mode : int
        Index into the modes (0: every valve closed).
    cylinder : str or None
        The connected cylinder.
    segment : int
        Index of its target interval.
    n_slots : int
        Slots of the schedule it spans.
    angle0 : float
        Shaft angle of the kinematic guess [rad]: ``sigma a_1 dx / (V_p eta_vol)`` (Eq. 3.2).
    travel : float
        The piston travel ``dx`` it is for [m].
    """

    mode: int
    cylinder: str | None
    segment: int
    n_slots: int
    angle0: float
    travel: float = 0.0


@dataclass
class ProfileLayout:
    """The stages and the decision vector ``z`` of the profile family.

    ``z`` holds, in this order, the shaft-angle factor ``W / W_0`` of every moving stage, its ramp
    share, and per target interval with several stages the cut points between them (shares of the
    interval, increasing).

    Attributes
    ----------
    stages : list of ProfileStage
        In time order.
    lengths : list of float
        Length of each target interval [s].
    n_max : float
        Shaft-speed limit [rad/s].
    """

    stages: list[ProfileStage]
    lengths: list[float]
    n_max: float
    moving: list[int] = field(init=False)
    cuts: list[list[int]] = field(init=False)

    def __post_init__(self) -> None:
        self.moving = [j for j, st in enumerate(self.stages) if st.mode != 0 and st.angle0 != 0.0]
        self.cuts = [[j for j, st in enumerate(self.stages) if st.segment == q] for q in range(len(self.lengths))]

    @property
    def n_vars(self) -> int:
        """Length of ``z``."""
        return 2 * len(self.moving) + sum(max(len(c) - 1, 0) for c in self.cuts)

    def initial(self, shares: list[float]) -> np.ndarray:
        """``z`` of the guess: angle factors 1, ramp share 0.3, the given stage durations.

        Parameters
        ----------
        shares : list of float
            Duration of each stage as a share of its target interval.

        Returns
        -------
        numpy.ndarray
            The decision vector.
        """
        z = [1.0] * len(self.moving) + [0.3] * len(self.moving)
        for idx in self.cuts:
            z += list(np.cumsum([shares[j] for j in idx])[:-1])
        return np.array(z, float)

    def bounds(self) -> list[tuple[float, float]]:
        """Bounds of every entry of ``z``.

        Returns
        -------
        list of (float, float)
            Lower and upper bound per entry.
        """
        n_cut = self.n_vars - 2 * len(self.moving)
        return ([ANGLE_FACTOR_BOUNDS] * len(self.moving) + [RAMP_BOUNDS] * len(self.moving)
                + [(MIN_STAGE_SHARE, 1.0 - MIN_STAGE_SHARE)] * n_cut)

    def cut_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear inequalities ``A z >= b`` keeping each stage at least ``MIN_STAGE_SHARE`` of its interval.

        Returns
        -------
        A : numpy.ndarray
            Constraint matrix.
        b : numpy.ndarray
            Right-hand side.
        """
        rows, rhs = [], []
        k = 2 * len(self.moving)
        for idx in self.cuts:
            n_cut = max(len(idx) - 1, 0)
            for i in range(n_cut - 1):  # c_{i+1} - c_i >= min share
                row = np.zeros(self.n_vars)
                row[k + i + 1], row[k + i] = 1.0, -1.0
                rows.append(row)
                rhs.append(MIN_STAGE_SHARE)
            k += n_cut
        if not rows:
            return np.zeros((0, self.n_vars)), np.zeros(0)
        return np.array(rows), np.array(rhs)

    def schedule(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mode, length and shaft-speed reference of every slot.

        A stage of duration ``d`` on ``n`` slots of ``d / n`` each gets, in slot ``i``, the mean speed
        ``W (s(tau_{i+1}) - s(tau_i)) / (d / n)`` of the ramp profile ``s`` (so its shaft turns ``W``).

        Parameters
        ----------
        z : numpy.ndarray
            The decision vector.

        Returns
        -------
        slot_modes : numpy.ndarray of int
            Mode per slot.
        slot_lengths : numpy.ndarray
            Slot lengths [s].
        omega_ref : numpy.ndarray
            Shaft-speed reference per slot [rad/s].
        """
        z = np.asarray(z, float)
        nm = len(self.moving)
        factor = dict(zip(self.moving, z[:nm], strict=True))
        ramp = dict(zip(self.moving, z[nm:2 * nm], strict=True))
        duration = np.zeros(len(self.stages))
        k = 2 * nm
        for q, idx in enumerate(self.cuts):
            n_cut = max(len(idx) - 1, 0)
            edges = np.concatenate([[0.0], z[k:k + n_cut], [1.0]])
            k += n_cut
            duration[idx] = self.lengths[q] * np.diff(edges)
        modes, lengths, omega = [], [], []
        for j, st in enumerate(self.stages):
            h = duration[j] / st.n_slots
            modes += [st.mode] * st.n_slots
            lengths += [h] * st.n_slots
            if j in factor:
                s, _ = ramp_profile(np.linspace(0.0, 1.0, st.n_slots + 1), ramp[j])
                omega += list(factor[j] * st.angle0 * np.diff(s) / h)
            else:
                omega += [0.0] * st.n_slots
        return np.array(modes, int), np.array(lengths), np.array(omega)


def profile_layout(model, topology, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                   x0: np.ndarray, *, ramp_time: float = 0.5) -> tuple[ProfileLayout, list[float]]:
    """The stages of the few-switch blocks and their durations as shares of their intervals.

    Parameters
    ----------
    model : SystemModel
        Model whose initial state ``x0`` is (optimiser model or full model).
    topology : IehecTopology
        The IEHEC roles at ``params``.
    problem : OcpProblem
        Targets, horizon, slot and limits.
    modes : tuple of Mode
        The modes.
    params, x0 : numpy.ndarray
        Parameter vector and initial state of ``model``.
    ramp_time : float
        Ramp length of the blocks' speed-limit estimate [s].

    Returns
    -------
    layout : ProfileLayout
        The stages.
    shares : list of float
        Each stage's share of its target interval.
    """
    cuts = sorted({0.0, problem.horizon} | {t.time for t in problem.targets})
    lengths = list(np.diff(cuts))
    blocks = few_switch_blocks(model, topology, problem, x0, params, ramp_time)
    stages, shares = [], []
    for a, b, k, dx in blocks:
        q = int(np.searchsorted(cuts, a + 1e-9, side="right") - 1)
        n = max(int(round((b - a) / problem.slot)), 1)
        if k is None:
            stages.append(ProfileStage(0, None, q, n, 0.0, 0.0))
        else:
            c = topology.cylinders[k]
            # Eq. 3.2 inverted: line 1's chamber takes sigma a_1 dx of oil, the pump delivers V_p eta_vol W
            angle = float(c.sign * c.area_line1 * dx / (topology.radian_volume * topology.eta_vol))
            stages.append(ProfileStage(mode_index(modes, c.name), c.name, q, n, angle, float(dx)))
        shares.append((b - a) / lengths[q])
    return ProfileLayout(stages, lengths, float(topology.n_max)), shares


def stage_at(layout: ProfileLayout, z: np.ndarray, exc: SimulationError) -> int | None:
    """The moving stage running at the failure time a simulator's message names.

    Parameters
    ----------
    layout : ProfileLayout
        The stages.
    z : numpy.ndarray
        The decision vector of the failed run.
    exc : SimulationError
        Its error; the simulator names the time as ``at t = <time> s``.

    Returns
    -------
    int or None
        Index of the stage in ``layout.stages``; None when the message names no time or the stage
        does not move.
    """
    found = re.search(r"at t = ([0-9.eE+-]+) s", str(exc))
    if not found:
        return None
    _, h, _ = layout.schedule(z)
    k = int(np.searchsorted(np.cumsum(h), float(found.group(1))))   # the slot running then
    first = np.cumsum([0] + [st.n_slots for st in layout.stages])   # first slot of each stage
    j = int(np.searchsorted(first, min(k, first[-1] - 1), side="right") - 1)
    return j if j in layout.moving else None
