"""Stage structure of a fixed mode sequence (switching-time optimisation).

A *stage* is a run of equal modes between two target times; its duration is
a decision variable of the switching-time problem, and the slots inside it
share it equally.  The stages between two target times keep that interval's
length (*segments*); every mode run but the last lasts at least the minimum
dwell time.
"""

from __future__ import annotations

import numpy as np

from iehec_ocp.ocp.problem import OcpProblem

__all__ = ["Stage", "mode_stages", "stage_segments", "dwell_groups", "stage_lower_bound", "slot_share"]

#: (mode, slot indices) of one stage.
Stage = tuple[int, list[int]]

#: Smallest stage duration as a share of its slots' nominal length.
MIN_STAGE_SHARE = 0.3


def _cuts(problem: OcpProblem) -> set[int]:
    return {int(round(t.time / problem.slot)) for t in problem.targets}


def mode_stages(problem: OcpProblem, slot_modes: np.ndarray) -> list[Stage]:
    """Runs of equal modes, split at target times: (mode, slot indices).

    Parameters
    ----------
    problem : OcpProblem
        The target times.
    slot_modes : numpy.ndarray
        Mode per slot.

    Returns
    -------
    list of Stage
        ``(mode, slot indices)`` per stage.
    """
    cut = _cuts(problem)
    stages: list[Stage] = []
    for i, m in enumerate(np.asarray(slot_modes, int)):
        if stages and stages[-1][0] == m and i not in cut:
            stages[-1][1].append(i)
        else:
            stages.append((int(m), [i]))
    return stages


def stage_segments(problem: OcpProblem, stages: list[Stage]) -> list[tuple[int, int, float]]:
    """Stage ranges ``[a, b)`` between target times with their fixed lengths [s].

    Parameters
    ----------
    problem : OcpProblem
        The target times and slot length.
    stages : list of Stage
        The stages (:func:`mode_stages`).

    Returns
    -------
    list of (int, int, float)
        ``(a, b, length [s])`` per segment.
    """
    cuts = sorted({0} | _cuts(problem) | {problem.n_slots})
    out = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        ja = next(j for j, s in enumerate(stages) if s[1][0] == a)
        jb = next(j for j, s in enumerate(stages) if s[1][-1] == b - 1) + 1
        out.append((ja, jb, (b - a) * problem.slot))
    return out


def stage_lower_bound(problem: OcpProblem, stage: Stage) -> float:
    """Smallest duration of a stage [s].

    Parameters
    ----------
    problem : OcpProblem
        The slot length.
    stage : Stage
        ``(mode, slot indices)``.

    Returns
    -------
    float
        The lower bound [s].
    """
    return MIN_STAGE_SHARE * problem.slot * len(stage[1])


def dwell_groups(problem: OcpProblem, stages: list[Stage]) -> list[list[int]]:
    """Stage groups forming one mode run whose lower bounds do not already imply the dwell time.

    The last run is excluded (it need not meet the dwell time).

    Parameters
    ----------
    problem : OcpProblem
        The dwell time and slot length.
    stages : list of Stage
        The stages (:func:`mode_stages`).

    Returns
    -------
    list of list of int
        Stage indices per run.
    """
    runs: list[list[int]] = []
    for j, (m, _) in enumerate(stages):
        if runs and stages[runs[-1][-1]][0] == m:
            runs[-1].append(j)
        else:
            runs.append([j])
    return [r for r in runs[:-1]
            if sum(stage_lower_bound(problem, stages[j]) for j in r) < problem.min_dwell - 1e-12]


def slot_share(stages: list[Stage], n_slots: int) -> np.ndarray:
    """Matrix (N, stages): slot length = ``slot_share @ stage durations``.

    Parameters
    ----------
    stages : list of Stage
        The stages.
    n_slots : int
        Number of slots ``N``.

    Returns
    -------
    numpy.ndarray
        Shape (N, stages).
    """
    out = np.zeros((n_slots, len(stages)))
    for j, (_, slots) in enumerate(stages):
        out[slots, j] = 1.0 / len(slots)
    return out
