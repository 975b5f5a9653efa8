"""Full-model target correction of an optimised schedule (shooting on the speed of each stage group).

The optimiser's model (quasi-static valves, one Radau element per slot) and
the full model (valve signal dynamics, CVODES) differ by a few millimetres to
centimetres of piston travel over a cycle.  Instead of re-solving the NLP with
shifted targets, the schedule itself is corrected on the full model: every
target ``k`` (cylinder ``c`` at ``t_k``) owns the slots in which ``c`` is
connected between the previous target of ``c`` and ``t_k``, and the shaft-speed
references of those slots are scaled by ``1 + alpha_k``.  The piston travel is
monotone in each factor (the displaced volume is ``V_p omega`` integrated over
the connected time, Eq. 3.2), so a Newton iteration on ``alpha`` with a
finite-difference Jacobian of the full-model target errors, refreshed by
Broyden updates, converges in two or three simulations per target.  The mode
sequence and the switching times stay as optimised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.problem import OcpProblem

__all__ = ["TargetCorrection", "stage_groups", "correct_targets"]


@dataclass
class TargetCorrection:
    """Result of :func:`correct_targets`.

    Attributes
    ----------
    omega_ref : ndarray (N,)
        Corrected shaft-speed reference per slot [rad/s].
    factors : ndarray
        ``1 + alpha_k`` per target (1 for targets without connected slots).
    verification : object
        The full-model verification of the corrected schedule.
    simulations : int
        Full-model simulations used.
    history : list of float
        Largest ``|error| / tolerance`` after each Newton step (the first is
        the uncorrected schedule).
    """

    omega_ref: np.ndarray
    factors: np.ndarray
    verification: object
    simulations: int
    history: list


def stage_groups(problem: OcpProblem, modes: tuple[Mode, ...], slot_modes, slot_lengths) -> list[np.ndarray]:
    """Slot indices owned by each target, in the order of ``problem.targets``.

    A target owns the slots connecting its cylinder after the previous target of that cylinder and before the target
    time (slot start times, on the slot lengths given).

    Parameters
    ----------
    problem : OcpProblem
        The targets.
    modes : tuple of Mode
        The modes.
    slot_modes : numpy.ndarray of int
        Mode per slot.
    slot_lengths : numpy.ndarray
        Slot lengths [s].

    Returns
    -------
    list of numpy.ndarray
        One index array per target.
    """
    seq = np.asarray(slot_modes, int)
    h = np.asarray(slot_lengths, float)
    t_start = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    groups = []
    for t in problem.targets:
        prev = max((u.time for u in problem.targets if u.cylinder == t.cylinder and u.time < t.time), default=0.0)
        sel = [i for i in range(seq.size) if modes[seq[i]].cylinder == t.cylinder
               and prev - 1e-9 <= t_start[i] < t.time - 1e-9 and h[i] > 0]
        groups.append(np.asarray(sel, int))
    return groups


def correct_targets(problem: OcpProblem, modes: tuple[Mode, ...], slot_modes, slot_lengths, omega_ref,
                    verify: Callable[[np.ndarray], object], *, n_max: float, share: float = 0.5,
                    max_steps: int = 4, fd_step: float = 0.02, first=None,
                    log: Callable[[str], None] = lambda m: None) -> TargetCorrection:
    """Scale the shaft speed of each target's slots until the full model meets every target.

    Parameters
    ----------
    problem : OcpProblem
        Targets and tolerances.
    modes : tuple of Mode
        The modes of the optimised schedule.
    slot_modes : numpy.ndarray of int
        Mode per slot.
    slot_lengths : numpy.ndarray
        Slot lengths [s].
    omega_ref : numpy.ndarray
        Shaft-speed reference per slot [rad/s].
    verify : callable
        ``verify(omega_ref) -> Verification`` on the full model (its
        ``target_errors`` in the order of ``problem.targets``).
    n_max : float
        Shaft-speed limit [rad/s]; corrected references are clipped to it.
    share : float
        Aim at ``|error| <= share * tolerance`` (the rest is margin).
    max_steps : int
        Newton steps at most.
    fd_step : float
        Relative speed change of the finite-difference Jacobian.
    first : Verification, optional
        The verification of the uncorrected schedule, if already simulated.
    log : callable, optional
        Progress messages.

    Returns
    -------
    TargetCorrection
        The best schedule found (targets met with the smallest largest error).
    """
    om0 = np.asarray(omega_ref, float)
    groups = stage_groups(problem, modes, slot_modes, slot_lengths)
    tol = np.array([t.tolerance for t in problem.targets])
    active = np.array([g.size > 0 for g in groups])
    n = len(groups)
    sims = 0

    def run(alpha: np.ndarray):
        nonlocal sims
        om = om0.copy()
        for k, g in enumerate(groups):
            om[g] = om0[g] * (1.0 + alpha[k])
        om = np.clip(om, -n_max, n_max)
        ver = verify(om)
        sims += 1
        return om, ver, np.array(list(ver.target_errors.values()))

    alpha = np.zeros(n)
    if first is None:
        om, ver, err = run(alpha)
    else:
        om, ver, err = np.clip(om0, -n_max, n_max), first, np.array(list(first.target_errors.values()))
    best = (om, ver, alpha.copy())

    def score(e: np.ndarray) -> float:
        return float(np.max(np.abs(e) / tol, initial=0.0))

    history = [score(err)]
    if not active.any() or score(err) <= share:
        return TargetCorrection(om, np.ones(n), ver, sims, history)
    # finite-difference Jacobian d error / d alpha (only the active targets move)
    J = np.zeros((n, n))
    for k in np.flatnonzero(active):
        a = alpha.copy()
        a[k] += fd_step
        _, _, e_k = run(a)
        J[:, k] = (e_k - err) / fd_step
    for k in np.flatnonzero(~active):
        J[k, k] = 1.0  # a target without slots cannot move: keep the system square
    for step in range(max_steps):
        try:
            d_alpha = -np.linalg.lstsq(J, err, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        d_alpha[~active] = 0.0
        d_alpha = np.clip(d_alpha, -0.3, 0.3)  # the travel is near-linear in alpha only over tens of percent
        a_new = alpha + d_alpha
        om, ver, e_new = run(a_new)
        history.append(score(e_new))
        log(f"      full-model correction {step + 1}: speed factors "
            + ", ".join(f"{1 + a:.4f}" for a in a_new) + f"; largest error {history[-1]:.2f} tolerances")
        if score(e_new) < score(np.array(list(best[1].target_errors.values()))):
            best = (om, ver, a_new.copy())
        # Broyden's update of the Jacobian with the step just taken
        s = a_new - alpha
        if np.dot(s, s) > 0:
            J += np.outer(e_new - err - J @ s, s) / np.dot(s, s)
        alpha, err = a_new, e_new
        if history[-1] <= share:
            break
    om, ver, a = best
    return TargetCorrection(om, 1.0 + a, ver, sims, history)
