"""Skogestad's SIMC PI rules for a first-order-plus-dead-time model.

The model comes from :func:`iehec_ocp.analysis.foptd.fit_foptd`.

S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309.
"""

from __future__ import annotations

from collections.abc import Sequence

import control

from iehec_ocp.analysis.checks import check_positive
from iehec_ocp.control.gains import PIGains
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
        Process gain, > 0: the gains are :class:`~iehec_ocp.control.gains.PIGains`
        of a direct-acting loop (flip the sign of a reverse-acting plant, as
        :func:`~iehec_ocp.tuning.run.velocity_plant` does).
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
    K = check_positive("K", K)  # a reverse-acting plant (K < 0) would need negative gains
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
    design = PIDesign(PIGains(kc, kc / ti, source="SIMC"), "SIMC", info=info)
    return design if plant is None else design.evaluate_on(plant)
