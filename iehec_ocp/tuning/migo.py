"""Åström-Hägglund MIGO PI design: the largest integral gain with ``max|S| <= Ms_max``.

One robust gain set for a grid of plants (:func:`tune_migo`) or one per
operating point (:func:`tune_migo_schedule`).

References
----------
K. J. Åström, T. Hägglund, *Advanced PID Control*, ISA, 2006 (MIGO, ch. 7).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from typing import Any

import control
import numpy as np
from scipy.optimize import minimize_scalar

from iehec_ocp.analysis.checks import check_positive
from iehec_ocp.analysis.frequency import (
    evaluate,
    frequency_grid,
    loop_metrics,
    max_complementary_sensitivity,
    max_sensitivity,
)
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.pi_design import PIDesign, plant_list

__all__ = ["tune_migo", "tune_migo_schedule"]


class _LoopSet:
    """Precomputed frequency responses and state-space matrices of a set of plants."""

    def __init__(
        self,
        plants: list[control.LTI],
        Ms_max: float | np.ndarray,
        Mt_max: float | None,
        omega: np.ndarray | None,
        points_per_decade: int,
    ) -> None:
        self.Ms_max = np.broadcast_to(np.asarray(Ms_max, dtype=float), (len(plants),))
        self.Mt_max = Mt_max
        self.G: list[np.ndarray] = []
        self.inv_jw: list[np.ndarray] = []
        self.ss: list[tuple[np.ndarray, ...]] = []
        self.n_eval = 0
        self._last_unstable = 0
        dc = []
        for i, p in enumerate(plants):
            poles = np.asarray(control.poles(p), dtype=complex)
            if poles.size and np.any(poles.real >= 0.0):
                raise ValueError(
                    f"plants[{i}] is not asymptotically stable (poles "
                    f"{np.round(poles, 6).tolist()}); MIGO here needs stable plants"
                )
            k0 = float(np.real(np.squeeze(control.dcgain(p))))
            if not (np.isfinite(k0) and k0 > 0.0):
                raise ValueError(
                    f"plants[{i}] has steady-state gain {k0}; MIGO here needs a positive, "
                    "finite DC gain (flip the sign of the plant for reverse acting loops)"
                )
            dc.append(k0)
            w = (
                frequency_grid(p, points_per_decade=points_per_decade)
                if omega is None
                else np.asarray(omega, dtype=float)
            )
            self.G.append(evaluate(p, w))
            self.inv_jw.append(1.0 / (1j * w))
            # state space, not polynomials: a transfer function of a plant in SI units (pressures
            # ~1e7 Pa next to velocities ~0.1 m/s) is numerically meaningless (SLICOT TB04AD
            # returns 0/1 for the crane's plants, numpy's roots of its order-12 sum are inaccurate)
            r = control.ss(p)
            self.ss.append(tuple(np.asarray(M, dtype=float) for M in (r.A, r.B, r.C, r.D)))
        self.dc_max = max(dc)
        self.w_low = min(float(np.min(np.abs(np.asarray(control.poles(p))))) for p in plants)

    def _stable(self, kp: float, ki: float, j: int) -> bool:
        """Whether the unity-feedback loop of plant ``j`` with ``kp + ki/s`` is asymptotically stable.

        Eigenvalues of the closed loop's A matrix (plant ``x' = A x + B u, y = C x + D u``,
        integrator ``xi' = r - y``, ``u = kp (r - y) + ki xi``, solved for ``u``).
        """
        A, B, C, D = self.ss[j]
        if 1.0 + kp * float(D[0, 0]) == 0.0:
            return False  # ill-posed loop
        g = 1.0 / (1.0 + kp * float(D[0, 0]))
        if A.shape[0] == 0 and ki == 0.0:
            return True
        Acl = A - g * kp * (B @ C)
        if ki != 0.0:
            Acl = np.block([[Acl, g * ki * B], [-g * C, -g * ki * D]])
        return bool(np.all(np.linalg.eigvals(Acl).real < 0.0))

    def peaks(self, kp: float, ki: float) -> tuple[float, float]:
        """Worst grid ``Ms / Ms_max`` (each plant's own bound) and Mt over the plants (inf if a loop is unstable)."""
        self.n_eval += 1
        ms_w, mt_w = 0.0, 0.0
        for j, g in enumerate(self.G):
            lv = (kp + ki * self.inv_jw[j]) * g
            one = 1.0 + lv
            ms = float(np.max(1.0 / np.abs(one))) / self.Ms_max[j]
            mt = float(np.max(np.abs(lv / one))) if self.Mt_max is not None else 0.0
            ms_w, mt_w = max(ms_w, ms), max(mt_w, mt)
        if not self._all_stable(kp, ki):
            return math.inf, math.inf
        return ms_w, mt_w

    def near_bound(self, kp: float, ki: float, margin: float = 0.02) -> np.ndarray:
        """Per plant: whether its grid ``Ms`` (or ``Mt``) is within ``margin`` (relative) of its bound."""
        out = np.zeros(len(self.G), dtype=bool)
        for j, g in enumerate(self.G):
            lv = (kp + ki * self.inv_jw[j]) * g
            one = 1.0 + lv
            out[j] = float(np.max(1.0 / np.abs(one))) >= (1.0 - margin) * self.Ms_max[j]
            if self.Mt_max is not None:
                out[j] |= float(np.max(np.abs(lv / one))) >= (1.0 - margin) * self.Mt_max
        return out

    def _all_stable(self, kp: float, ki: float) -> bool:
        """Every closed loop stable; the plant found unstable last is checked first."""
        order = [self._last_unstable, *(j for j in range(len(self.G)) if j != self._last_unstable)]
        for j in order:
            if not self._stable(kp, ki, j):
                self._last_unstable = j
                return False
        return True

    def feasible(self, kp: float, ki: float) -> bool:
        """Whether every plant meets its ``Ms`` (and ``Mt``) bound with a stable loop.

        The grid peaks are checked first (cheap); the closed-loop poles only when they pass.
        """
        self.n_eval += 1
        for j, g in enumerate(self.G):
            lv = (kp + ki * self.inv_jw[j]) * g
            one = 1.0 + lv
            if float(np.max(1.0 / np.abs(one))) > self.Ms_max[j]:
                return False
            if self.Mt_max is not None and float(np.max(np.abs(lv / one))) > self.Mt_max:
                return False
        return self._all_stable(kp, ki)

    def kp_max(self) -> float:
        """Largest Kp for which the P loop (Ki -> 0+) satisfies the constraints."""
        lo, hi = 0.0, 1.0 / self.dc_max
        while self.feasible(hi, 0.0):
            lo, hi = hi, 2.0 * hi
            if hi > 1e8 / self.dc_max:
                raise ValueError(
                    "the Ms constraint does not bound Kp (relative degree 1 plant without "
                    "lag or delay?); MIGO is unbounded for such plants, add the neglected "
                    "dynamics or use Mt_max"
                )
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.feasible(mid, 0.0):
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-10 * hi:
                break
        return lo

    def ki_max(self, kp: float, rtol: float, guess: float | None = None) -> float:
        """Largest Ki (feasible side of the boundary) at this Kp; 0 if none."""
        scale = self.w_low / self.dc_max
        k = guess if guess and guess > 0 else scale
        if self.feasible(kp, k):
            lo, hi = k, 2.0 * k
            while self.feasible(kp, hi):
                lo, hi = hi, 2.0 * hi
                if hi > 1e12 * scale:
                    raise ValueError("the Ms constraint does not bound Ki for this plant set")
        else:
            hi, lo = k, 0.5 * k
            while not self.feasible(kp, lo):
                hi, lo = lo, 0.5 * lo
                if lo < 1e-12 * scale:
                    return 0.0
        while hi - lo > rtol * hi:
            mid = 0.5 * (lo + hi)
            if self.feasible(kp, mid):
                lo = mid
            else:
                hi = mid
        return lo


def _refined_worst(plants: list[control.LTI], kp: float, ki: float, Mt: bool,
                   bounds: np.ndarray, near: np.ndarray) -> tuple[float, ...]:
    """Independent check: worst refined ``Ms / bound`` (and Mt) and stability via python-control.

    Every loop's stability is checked; the refined peaks only of the plants ``near`` their bound on
    the design grid (a refinement between grid points 0.77 % apart cannot lift a peak by 2 %).
    """
    C = PIGains(kp, ki).controller()
    ms_w, mt_w = 0.0, 0.0
    for p, b, check in zip(plants, bounds, near, strict=True):
        L = control.series(C, p)
        poles = np.asarray(control.poles(control.feedback(L, 1)), dtype=complex)
        if poles.size and np.any(poles.real >= 0.0):
            return math.inf, math.inf
        if not check:
            continue
        w = frequency_grid(p, L)
        ms_w = max(ms_w, max_sensitivity(L, w)[0] / b)
        if Mt:
            mt_w = max(mt_w, max_complementary_sensitivity(L, w)[0])
    return ms_w, mt_w


def tune_migo(
    plants: Sequence[control.LTI] | control.LTI,
    Ms_max: float | Sequence[float] = 1.4,
    *,
    Mt_max: float | None = None,
    omega: np.ndarray | None = None,
    points_per_decade: int = 300,
    n_kp: int = 31,
    rtol: float = 1e-6,
) -> PIDesign:
    """Robust MIGO PI design: maximise ``Ki`` s.t. ``Ms <= Ms_max`` on every plant.

    Parameters
    ----------
    plants : control.LTI or sequence of control.LTI
        Asymptotically stable SISO plants with positive DC gain (e.g. the
        linearisations on an operating grid).  One gain set is designed for
        all of them.
    Ms_max : float or sequence of float, optional
        Bound on the maximum sensitivity ``max|1/(1 + L)|`` (default 1.4,
        i.e. a distance >= 0.71 of the Nyquist curve from -1), must be > 1;
        a sequence gives each plant its own bound (e.g. 1.4 at nominal
        parameters, 1.5 at the corners of an uncertainty box).
    Mt_max : float, optional
        Optional additional bound on ``max|T|`` (> 1).  The original MIGO uses
        a combined Ms/Mt circle; here the constraints are applied separately.
    omega : array_like, optional
        Common frequency grid [rad/s]; default a per-plant
        :func:`~iehec_ocp.analysis.frequency.frequency_grid`
        (``points_per_decade``, with all poles and damped frequencies).
    points_per_decade : int, optional
        Density of the default grid (300, i.e. 0.77 % spacing).
    n_kp : int, optional
        Number of points of the coarse ``Kp`` scan (>= 5).
    rtol : float, optional
        Relative tolerance of the ``Ki`` bisection.

    Returns
    -------
    PIDesign
        ``method="MIGO"``; :attr:`PIDesign.metrics` holds the
        :class:`LoopMetrics` of every plant; ``info`` the bound, ``Kp_max``,
        the index of the active (worst) plant and the verified worst Ms.

    Raises
    ------
    ValueError
        Bad arguments, unstable / negative-gain plants, or an unbounded problem.
    RuntimeError
        If the final independent verification cannot be satisfied.

    Notes
    -----
    Algorithm.  For fixed ``Kp`` the admissible set in ``Ki`` (all closed
    loops stable - eigenvalues of the closed loop's state matrix - and
    grid ``Ms <= Ms_max`` for every plant) is an interval ``[0, Ki_max(Kp)]``;
    its end is found by geometric expansion and bisection.  ``Kp`` ranges over
    ``[0, Kp_max]`` where ``Kp_max`` is the largest admissible P gain (also by
    bisection).  ``Ki_max(Kp)`` is scanned on ``n_kp`` equidistant points and
    the best bracket is refined with a bounded Brent search.  Finally the
    gains are verified independently with python-control closed-loop poles
    and the refined ``Ms`` of :func:`~iehec_ocp.analysis.frequency.max_sensitivity`;
    if a grid-missed peak violates the bound, ``Ki`` is reduced until it holds.

    ``Kp`` is restricted to ``>= 0``.  For lightly damped plants (zeta ~ 0.05)
    the optimum is typically ``Kp = 0`` (pure integral control): proportional
    gain only lifts the resonance peak towards the Ms circle.
    """
    plist = plant_list(plants)
    ms_max, mt_max = _bounds(Ms_max, Mt_max, len(plist))
    if int(n_kp) < 5:
        raise ValueError(f"n_kp must be >= 5, got {n_kp}")
    rtol = check_positive("rtol", rtol)
    if omega is not None:
        omega = np.unique(np.asarray(omega, dtype=float))
        if omega.ndim != 1 or omega.size < 3 or np.any(omega <= 0):
            raise ValueError("omega must be a 1-D array of >= 3 positive frequencies [rad/s]")
    prob = _LoopSet(plist, ms_max, mt_max, omega, int(points_per_decade))

    kp_hi = prob.kp_max()
    kps, kis, best_kp, best_ki = _best_gains(prob, kp_hi, int(n_kp), rtol)
    if best_ki <= 0.0:
        raise ValueError("no PI gains with Ki > 0 satisfy the constraints for all plants")
    best_kp, ki = _verified_gains(prob, plist, best_kp, best_ki, ms_max, mt_max)
    info = {
        "Ms_max": float(ms_max[0]) if np.ndim(Ms_max) == 0 else tuple(float(b) for b in ms_max),
        "Mt_max": mt_max,
        "Kp_max": kp_hi,
        "n_plants": len(plist),
        "grid_Ki": best_ki,
        "n_evaluations": prob.n_eval,
        "Kp_scan": tuple(float(v) for v in kps),
        "Ki_scan": tuple(float(v) for v in kis),
    }
    gains = PIGains(best_kp, ki, source="MIGO")
    metrics = tuple(loop_metrics(p, gains) for p in plist)
    worst = int(np.argmax([m.Ms for m in metrics]))
    info.update(active_plant=worst, Ms_verified=metrics[worst].Ms)
    return PIDesign(gains, "MIGO", None, metrics, info)



def _bounds(Ms_max: float | Sequence[float], Mt_max: float | None, n: int) -> tuple[np.ndarray, float | None]:
    """The checked ``Ms`` bounds, one per plant, and ``Mt`` bound (> 1; ``Mt`` optional)."""
    try:
        ms_max = np.broadcast_to(np.asarray(Ms_max, dtype=float), (n,)).copy()
    except ValueError:
        raise ValueError(f"Ms_max must be a number or one bound per plant ({n}), got {Ms_max!r}") from None
    if not (np.all(np.isfinite(ms_max)) and np.all(ms_max > 1.0)):
        raise ValueError(f"Ms_max must be finite and > 1, got {Ms_max!r}")
    if Mt_max is None:
        return ms_max, None
    mt_max = float(Mt_max)
    if not (math.isfinite(mt_max) and mt_max > 1.0):
        raise ValueError(f"Mt_max must be finite and > 1 (or None), got {Mt_max!r}")
    return ms_max, mt_max

def _best_gains(prob: _LoopSet, kp_hi: float, n_kp: int, rtol: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``Ki_max(Kp)`` on ``n_kp`` points of ``[0, kp_hi]`` and its maximum refined by Brent's method."""
    kps = np.linspace(0.0, kp_hi, n_kp)
    kis = np.zeros_like(kps)
    guess = None
    for i, kp in enumerate(kps):
        kis[i] = prob.ki_max(float(kp), rtol, guess)
        guess = kis[i] if kis[i] > 0 else guess
    i_best = int(np.argmax(kis))
    lo_b, hi_b = kps[max(i_best - 1, 0)], kps[min(i_best + 1, kps.size - 1)]
    best_kp, best_ki = float(kps[i_best]), float(kis[i_best])
    if hi_b > lo_b:
        res = minimize_scalar(
            lambda kp: -prob.ki_max(float(kp), rtol, best_ki),
            bounds=(lo_b, hi_b),
            method="bounded",
            options={"xatol": 1e-6 * max(kp_hi, 1e-300)},
        )
        if -res.fun > best_ki:
            best_kp, best_ki = float(res.x), float(-res.fun)
    return kps, kis, best_kp, best_ki


def _verified_gains(prob: _LoopSet, plants: list[control.LTI], kp: float, ki: float, ms_max: np.ndarray,
                    mt_max: float | None) -> tuple[float, float]:
    """``(kp, ki)``, reduced until the refined peaks and python-control's poles confirm the bounds.

    ``ki`` is reduced first; when that does not lower the excess (a peak above the crossover that
    the proportional gain sets, with ``kp`` near its largest admissible value), ``kp`` with it.
    """
    near = prob.near_bound(kp, ki)
    last = math.inf
    for _ in range(500):
        ms_v, mt_v = _refined_worst(plants, kp, ki, mt_max is not None, ms_max, near)
        if ms_v <= 1.0 + 1e-9 and (mt_max is None or mt_v <= mt_max * (1 + 1e-9)):
            return kp, ki
        excess = ms_v - 1.0 if math.isfinite(ms_v) else 0.05
        if mt_max is not None and math.isfinite(mt_v):
            excess = max(excess, (mt_v - mt_max) / mt_max)
        step = 1.0 - min(max(excess, 1e-4), 0.05)
        if excess > 0.9 * last:
            kp *= step
        last = excess
        ki *= step
    raise RuntimeError("MIGO result could not be verified against the refined Ms")  # pragma: no cover


def tune_migo_schedule(
    plants: Mapping[Hashable, control.LTI], Ms_max: float = 1.4, **kwargs: Any
) -> dict[Hashable, PIDesign]:
    """MIGO gains per operating point (gain scheduling table).

    Parameters
    ----------
    plants : Mapping
        ``{key: plant}``, e.g. keyed by (load, boom angle) tuples.
    Ms_max : float, optional
        Ms bound applied to each point separately.
    **kwargs
        Passed to :func:`tune_migo`.

    Returns
    -------
    dict
        ``{key: PIDesign}`` in the order of ``plants``; each has the metrics
        of its own plant and ``info["key"]``.
    """
    if not isinstance(plants, Mapping) or not plants:
        raise ValueError("plants must be a non-empty mapping {key: control.LTI}")
    out: dict[Hashable, PIDesign] = {}
    for key, p in plants.items():
        g = tune_migo([p], Ms_max, **kwargs)
        out[key] = PIDesign(g.gains, g.method, g.crossover, g.metrics, {**g.info, "key": key})
    return out
