"""First-order-plus-dead-time fit of a step response and Skogestad's SIMC PI rules.

S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import control
import numpy as np
from scipy.optimize import least_squares

from iehec_ocp.analysis.frequency import (
    as_siso,
)
from iehec_ocp.tuning.pi_design import PIDesign, _check_positive

__all__ = ["FOPTDFit", "fit_foptd", "tune_simc"]

# ---------------------------------------------------------------------------
# 3. FOPTD fit and SIMC
# ---------------------------------------------------------------------------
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
        """Unit-step response of the model at times ``t`` [s]."""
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
        plant = as_siso(data, "plant")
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
        t = np.linspace(0.0, _check_positive("t_final", t_final), int(n_points))
        resp = control.step_response(plant, t)
        yv = np.asarray(resp.outputs, dtype=float).reshape(-1)
    else:
        if y is None:
            raise ValueError("y is required when data is a time vector")
        t = np.asarray(data, dtype=float).reshape(-1)
        yv = np.asarray(y, dtype=float).reshape(-1)
        if t.size != yv.size or t.size < 10:
            raise ValueError(
                f"t and y must be 1-D with equal length >= 10, got {t.size} and {yv.size}"
            )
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

    yn = yv / K  # normalised, ends at 1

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
    L0 = max(t63 - T0, 0.0)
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


def tune_simc(
    K: float,
    T: float,
    theta: float,
    tau_c: float | None = None,
    *,
    plant: control.LTI | Sequence[control.LTI] | None = None,
) -> PIDesign:
    """Skogestad's SIMC PI rules for ``K exp(-theta s)/(T s + 1)``.

    ``Kc = T / (K (tau_c + theta))``, ``Ti = min(T, 4 (tau_c + theta))``,
    ``Ki = Kc / Ti`` (Skogestad 2003, Table 3, first-order model).

    Parameters
    ----------
    K : float
        Process gain (nonzero; negative gives negative controller gains).
    T : float
        Time constant [s], > 0.
    theta : float
        (Effective) time delay [s], >= 0.
    tau_c : float, optional
        Desired closed-loop time constant [s]; default ``tau_c = theta``
        (Skogestad's recommendation for tight yet robust control, Ms ~ 1.6).
        Required when ``theta = 0``.
    plant : control.LTI or sequence of control.LTI, optional
        Plants on which to compute :attr:`PIDesign.metrics`.

    Returns
    -------
    PIDesign
        ``method="SIMC"``.

    References
    ----------
    S. Skogestad, "Simple analytic rules for model reduction and PID
    controller tuning", J. Process Control 13 (2003) 291-309.
    """
    try:
        K = float(K)
    except (TypeError, ValueError):
        raise ValueError(f"K must be a real number, got {K!r}") from None
    if not math.isfinite(K) or K == 0.0:
        raise ValueError(f"K must be finite and nonzero, got {K!r}")
    T = _check_positive("T", T)
    theta = _check_positive("theta", theta, allow_zero=True)
    if tau_c is None:
        if theta == 0.0:
            raise ValueError("tau_c must be given (> 0) when theta = 0 (default tau_c = theta)")
        tau_c = theta
    tau_c = _check_positive("tau_c", tau_c)
    kc = T / (K * (tau_c + theta))
    ti = min(T, 4.0 * (tau_c + theta))
    info = {"K": K, "T": T, "theta": theta, "tau_c": tau_c, "Kc": kc, "Ti": ti}
    gains = PIDesign(kc, kc / ti, "SIMC", info=info)
    if plant is not None:
        gains = gains.evaluate_on(plant)
    return gains
