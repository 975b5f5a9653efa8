"""A plant's frequency response kept on a grid, for many ``Ms`` evaluations of PI loops.

The worst-case search over an operating envelope evaluates the maximum sensitivity of one PI gain
set on thousands of plants, and of many gain sets on the same plants; :class:`LoopResponse`
computes a plant's response ``G(j w)`` once (equilibrated state space, SLICOT TB01ID, then one
complex solve per frequency), and then ``Ms = max_w |1 / (1 + G (Kp + Ki / (j w)))|`` of any
``(Kp, Ki)`` on that grid with the largest local maxima refined by a bounded scalar search, and
the closed loop's stability from its poles.  The certified numbers are checked independently with
python-control (:func:`~iehec_ocp.analysis.frequency.loop_metrics`).
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.optimize import minimize_scalar

from iehec_ocp.analysis.checks import as_siso
from iehec_ocp.analysis.frequency import frequency_grid

__all__ = ["LoopResponse"]


class LoopResponse:
    """Frequency response of a SISO plant on a grid; fast ``Ms`` and stability of PI loops around it.

    Parameters
    ----------
    plant : control.LTI
        SISO continuous-time plant (state space; equilibrated here).
    points_per_decade : int, optional
        Density of the :func:`~iehec_ocp.analysis.frequency.frequency_grid` (with every pole and
        damped frequency on it).
    n_refine : int, optional
        Number of local maxima of ``|S|`` refined off the grid.
    """

    def __init__(self, plant: control.LTI, points_per_decade: int = 120, n_refine: int = 3) -> None:
        G = as_siso(control.ss(plant), "plant")
        self.plant = G
        self.A, self.B, self.C, self.D = (np.asarray(M, dtype=float) for M in (G.A, G.B, G.C, G.D))
        self.poles = np.linalg.eigvals(self.A) if self.A.size else np.zeros(0, complex)
        self.omega = frequency_grid(G, points_per_decade=points_per_decade)
        self.g = self.response(self.omega)
        self.n_refine = int(n_refine)

    @property
    def growth_rate(self) -> float:
        """Largest real part of the plant's poles [1/s] (``< 0``: asymptotically stable)."""
        return float(self.poles.real.max()) if self.poles.size else -math.inf

    @property
    def dc_gain(self) -> float:
        """Static gain ``G(0) = D - C A^-1 B`` of the plant (``inf`` with a pole at the origin).

        Two steady states on different branches of a fold (the PO check valves' critical load
        region) have different static gains; :mod:`iehec_ocp.tuning.fold_search` tells the
        branches apart by it.
        """
        if self.A.size == 0:
            return float(self.D[0, 0])
        try:
            return float(self.D[0, 0] - (self.C @ np.linalg.solve(self.A, self.B))[0, 0])
        except np.linalg.LinAlgError:
            return math.inf

    @property
    def open_loop_stable(self) -> bool:
        """Whether every pole of the plant has a negative real part."""
        return self.growth_rate < 0.0

    def response(self, omega: np.ndarray) -> np.ndarray:
        """``G(j w)`` at the angular frequencies ``omega`` [rad/s].

        Parameters
        ----------
        omega : array_like
            Angular frequencies [rad/s], scalar or 1-D.

        Returns
        -------
        numpy.ndarray
            Complex ``G(j w)``, shape ``(len(omega),)`` (``(1,)`` for a scalar).
        """
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        n = self.A.shape[0]
        if n == 0:
            return np.full(w.shape, complex(self.D[0, 0]))
        M = 1j * w[:, None, None] * np.eye(n) - self.A
        x = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (w.size, n, 1)))
        return (self.C @ x)[:, 0, 0] + self.D[0, 0]

    def stable(self, kp: float, ki: float) -> bool:
        """Whether the unity-feedback loop with ``kp + ki/s`` is asymptotically stable (closed-loop poles).

        Parameters
        ----------
        kp : float
            Proportional gain (plant input per output unit; [(rad/s)/(m/s)] for the velocity loop).
        ki : float
            Integral gain (the same per second; [(rad/s)/m] for the velocity loop).

        Returns
        -------
        bool
            ``True`` if every closed-loop pole has a negative real part (``False`` for an ill-posed
            loop, ``1 + kp D = 0``).
        """
        A, B, C, D = self.A, self.B, self.C, self.D
        den = 1.0 + kp * float(D[0, 0])
        if den == 0.0:
            return False
        g = 1.0 / den
        Acl = A - g * kp * (B @ C)
        if ki != 0.0:
            Acl = np.block([[Acl, g * ki * B], [-g * C, -g * ki * D]])
        return bool(Acl.size == 0 or np.all(np.linalg.eigvals(Acl).real < 0.0))

    def ms(self, kp: float, ki: float) -> tuple[float, float]:
        """Maximum sensitivity of the loop with ``kp + ki/s`` and its frequency [rad/s].

        ``inf`` (at frequency ``nan``) when the closed loop is not asymptotically stable.

        Parameters
        ----------
        kp : float
            Proportional gain (plant input per output unit; [(rad/s)/(m/s)] for the velocity loop).
        ki : float
            Integral gain (the same per second; [(rad/s)/m] for the velocity loop).

        Returns
        -------
        Ms : float
            ``max_w |1 / (1 + G (kp + ki / (j w)))|`` [-], the grid's maximum with the largest local
            maxima refined.
        omega : float
            Frequency of the maximum [rad/s].
        """
        if not self.stable(kp, ki):
            return math.inf, math.nan
        w = self.omega

        def s_mag(x: np.ndarray) -> np.ndarray:
            lv = self.response(x) * (kp + ki / (1j * x))
            return 1.0 / np.abs(1.0 + lv)

        s = 1.0 / np.abs(1.0 + self.g * (kp + ki / (1j * w)))
        i = int(np.argmax(s))
        best, w_best = float(s[i]), float(w[i])
        interior = np.flatnonzero((s[1:-1] >= s[:-2]) & (s[1:-1] >= s[2:])) + 1
        for k in interior[np.argsort(s[interior])[::-1][: self.n_refine]]:
            res = minimize_scalar(lambda x: -float(s_mag(np.array([math.exp(x)]))[0]),
                                  bounds=(math.log(w[k - 1]), math.log(w[k + 1])), method="bounded",
                                  options={"xatol": 1e-7})
            if -res.fun > best:
                best, w_best = float(-res.fun), float(math.exp(res.x))
        return best, w_best
