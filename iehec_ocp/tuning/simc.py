"""Skogestad's SIMC PI rules for a first-order-plus-dead-time model.

The model comes from :func:`iehec_ocp.analysis.foptd.fit_foptd`.

S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import control

from iehec_ocp.analysis.checks import check_positive
from iehec_ocp.tuning.pi_design import PIDesign

__all__ = ["tune_simc"]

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
    T = check_positive("T", T)
    theta = check_positive("theta", theta, allow_zero=True)
    if tau_c is None:
        if theta == 0.0:
            raise ValueError("tau_c must be given (> 0) when theta = 0 (default tau_c = theta)")
        tau_c = theta
    tau_c = check_positive("tau_c", tau_c)
    kc = T / (K * (tau_c + theta))
    ti = min(T, 4.0 * (tau_c + theta))
    info = {"K": K, "T": T, "theta": theta, "tau_c": tau_c, "Kc": kc, "Ti": ti}
    gains = PIDesign(kc, kc / ti, "SIMC", info=info)
    if plant is not None:
        gains = gains.evaluate_on(plant)
    return gains
