"""First-order-plus-dead-time (FOPTD) model of a step response: the fit and its result.

``K exp(-L s) / (T s + 1)`` from the unit-step response of a stable plant or
from measured step data: Smith's two-point method (28.3 % and 63.2 % times)
and a least-squares refinement (:func:`scipy.optimize.least_squares`).  The
model feeds Skogestad's SIMC rules (:func:`iehec_ocp.tuning.simc.tune_simc`).

References
----------
C. L. Smith, *Digital Computer Process Control*, Intext, 1972 (two-point method).
S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import control
import numpy as np
from scipy.optimize import least_squares

from iehec_ocp.analysis.checks import as_siso, check_positive

__all__ = ["FOPTDFit", "fit_foptd"]


@dataclass(frozen=True)
class FOPTDFit:
    """First-order-plus-dead-time model ``K exp(-L s) / (T s + 1)``.

    Iterating gives ``(K, T, L)``, so ``K, T, L = fit_foptd(...)`` works.

    Attributes
    ----------
    K : float
        Steady-state gain [output / input].
    T : float
        Time constant [s].
    L : float
        Dead time (apparent delay) [s].
    rms_error : float
        RMS of the step-response residual divided by ``|K|`` [-].
    method : str
        ``"least_squares"`` or ``"two_point"``.
    """

    K: float
    T: float
    L: float
    rms_error: float = float("nan")
    method: str = "least_squares"

    def __iter__(self) -> Iterator[float]:
        """Iterate over ``(K, T, L)``."""
        return iter((self.K, self.T, self.L))

    def step(self, t: np.ndarray) -> np.ndarray:
        """Unit-step response of the model at times ``t`` [s].

        Parameters
        ----------
        t : numpy.ndarray
            Times [s] at which to evaluate the response, any shape.

        Returns
        -------
        numpy.ndarray
            Unit-step response of the fitted model at ``t``, same shape as ``t`` (in the units of ``K``).
        """
        t = np.asarray(t, dtype=float)
        return _foptd_step(t, self.K, self.T, self.L)


def _foptd_step(t: np.ndarray, K: float, T: float, L: float) -> np.ndarray:
    x = np.clip((t - L) / T, 0.0, None)
    return K * (-np.expm1(-x))


def fit_foptd(
    data: control.LTI | np.ndarray,
    y: np.ndarray | None = None,
    *,
    step_size: float = 1.0,
    method: Literal["least_squares", "two_point"] = "least_squares",
    t_final: float | None = None,
    n_points: int = 4000,
) -> FOPTDFit:
    """Fit a FOPTD model to the step response of a plant or to step data.

    Parameters
    ----------
    data : control.LTI or array_like
        A stable SISO plant (its unit-step response is simulated with
        :func:`control.step_response`), or the time vector ``t`` [s] of
        measured step data (then ``y`` is required).
    y : array_like, optional
        Measured output for time vector ``data``; the step is applied at
        ``t[0]`` from steady state ``y[0]``, and the response must have
        settled at the end: the mean of the last 5 % of samples is the final
        value, and the linear trend over the last 10 % may change the output
        by at most 2 % of it.
    step_size : float, optional
        Input step amplitude for measured data (ignored for a plant).
    method : {"least_squares", "two_point"}, optional
        ``"two_point"``: Smith's method from the 28.3 % and 63.2 % times,
        ``T = 1.5 (t63 - t28)``, ``L = t63 - T``.  ``"least_squares"``
        (default): start from the two-point values and minimise the
        squared step-response error over ``(T, L)`` with
        :func:`scipy.optimize.least_squares` (``K`` fixed to the final value).
    t_final : float, optional
        Simulation horizon for a plant [s]; default ``10 / min|Re p|``.
    n_points : int, optional
        Number of simulation samples for a plant.

    Returns
    -------
    FOPTDFit
        ``K``, ``T``, ``L`` and the relative RMS error.

    Raises
    ------
    ValueError
        For an unstable or integrating plant (no finite steady state), for
        data that has not settled, or malformed arrays.

    Notes
    -----
    * Oscillatory (lightly damped) plants: the FOPTD cannot represent the
      oscillation; the least-squares fit follows the mean rise of the
      response, ``L`` absorbs the initial lag of the higher-order dynamics
      and the ringing ends up in ``rms_error``.  SIMC gains from such a fit
      ignore the resonance, so check them with
      :func:`~iehec_ocp.analysis.frequency.loop_metrics` on the real plant.
    * Integrating or unstable plants have no steady state; they are
      rejected with a ``ValueError`` (Skogestad's integrating-process rules
      would need a ``k' exp(-theta s)/s`` fit instead, not provided here).
    """
    if method not in ("least_squares", "two_point"):
        raise ValueError(f"method must be 'least_squares' or 'two_point', got {method!r}")
    if isinstance(data, control.LTI):
        t, yv, K = _plant_step(data, t_final, n_points)
    else:
        t, yv, K = _data_step(data, y, step_size)
    yn = yv / K  # normalised, ends at 1
    T0, L0 = _two_point(t, yn)
    if method == "two_point":
        r = _foptd_step(t, 1.0, T0, L0) - yn
        return FOPTDFit(K, T0, L0, float(np.sqrt(np.mean(r**2))), "two_point")

    def resid(x: np.ndarray) -> np.ndarray:
        return _foptd_step(t, 1.0, x[0], x[1]) - yn

    sol = least_squares(
        resid,
        x0=[T0, min(L0, 0.99 * t[-1])],
        bounds=([1e-9 * t[-1], 0.0], [10.0 * t[-1], t[-1]]),
        x_scale=[max(T0, 1e-9), max(T0, L0, 1e-9)],
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
    )
    T, L = float(sol.x[0]), float(sol.x[1])
    return FOPTDFit(K, T, L, float(np.sqrt(np.mean(sol.fun**2))), "least_squares")


def _plant_step(plant: control.LTI, t_final: float | None, n_points: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Simulated unit-step response ``(t, y)`` of a stable plant and its steady-state gain."""
    plant = as_siso(plant, "plant")
    poles = np.asarray(control.poles(plant), dtype=complex)
    if poles.size and np.any(poles.real >= 0.0):
        raise ValueError(
            "the plant has poles with Re >= 0 (integrating or unstable: "
            f"{np.round(poles, 6).tolist()}); a FOPTD fit needs a settling step response"
        )
    K = float(np.real(np.squeeze(control.dcgain(plant))))
    if K == 0.0:
        raise ValueError("the plant has zero steady-state gain; FOPTD fit impossible")
    if t_final is None:
        sigma = float(np.min(-poles.real)) if poles.size else 1.0
        t_final = 10.0 / sigma
    t = np.linspace(0.0, check_positive("t_final", t_final), int(n_points))
    resp = control.step_response(plant, t)
    return t, np.asarray(resp.outputs, dtype=float).reshape(-1), K


def _data_step(data: np.ndarray, y: np.ndarray | None, step_size: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Measured step data as ``(t - t0, (y - y0) / step)`` and its final value; checks that it settled."""
    if y is None:
        raise ValueError("y is required when data is a time vector")
    t = np.asarray(data, dtype=float).reshape(-1)
    yv = np.asarray(y, dtype=float).reshape(-1)
    if t.size != yv.size or t.size < 10:
        raise ValueError(f"t and y must be 1-D with equal length >= 10, got {t.size} and {yv.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(yv))):
        raise ValueError("t and y must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    u = float(step_size)
    if not math.isfinite(u) or u == 0.0:
        raise ValueError(f"step_size must be finite and nonzero, got {step_size!r}")
    t = t - t[0]
    yv = (yv - yv[0]) / u
    n_tail = max(2, int(0.05 * yv.size))
    K = float(np.mean(yv[-n_tail:]))
    n_drift = max(3, int(0.10 * yv.size))
    slope = np.polyfit(t[-n_drift:], yv[-n_drift:], 1)[0]
    drift = abs(slope) * (t[-1] - t[-n_drift])
    if K == 0.0 or drift > 0.02 * abs(K):
        raise ValueError(
            "the step data have not settled (the linear trend over the last 10 % of the "
            f"record changes the output by {drift:.3g}, more than 2 % of the final value "
            f"{K:.3g}); integrating processes or too short records cannot be fitted"
        )
    return t, yv, K


def _two_point(t: np.ndarray, yn: np.ndarray) -> tuple[float, float]:
    """Smith's two-point ``(T, L)`` of a normalised response: ``T = 1.5 (t63 - t28)``, ``L = t63 - T``."""

    def first_time(level: float) -> float:
        idx = np.flatnonzero(yn >= level)
        if idx.size == 0:
            raise ValueError(f"normalised response never reaches {level:.3f}")
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        return float(np.interp(level, [yn[i - 1], yn[i]], [t[i - 1], t[i]]))

    t28, t63 = first_time(0.283), first_time(0.632)
    T0 = max(1.5 * (t63 - t28), 1e-6 * t[-1])
    return T0, max(t63 - T0, 0.0)
