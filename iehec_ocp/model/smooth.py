"""Named, regularised replacements for the non-smooth laws of fluid power.

Every model equation that would need ``if``, ``abs``, ``sign``, ``max`` or a
square root at zero goes through one of these helpers, so that the assembled
circuit is differentiable everywhere and CasADi's derivatives exist.  Each
helper documents its regularisation scale.

All functions accept CasADi ``SX``/``MX`` expressions as well as floats and
NumPy arrays (they use ``casadi`` operators only).
"""

from __future__ import annotations

import math

import casadi as ca

__all__ = [
    "signed_sqrt",
    "softplus",
    "smooth_ramp",
    "smooth_clamp01",
    "smooth_opening",
    "FULL_OPENING_EPS",
    "smooth_sign",
    "smooth_abs",
    "smooth_saturate",
    "smooth_union",
    "logistic",
]


def signed_sqrt(dp, dp_lin):
    """Signed square root ``sign(dp) sqrt(|dp|)`` with a laminar region.

    Turbulent orifice law, Eq. 2.10-2.12 and 3.4 (flow proportional to the
    square root of the pressure drop).  Below ``|dp| < dp_lin`` the root is
    replaced by the odd cubic ``a dp + b dp^3`` with ``a = 1.25 / sqrt(dp_lin)``,
    ``b = -0.25 dp_lin^(-5/2)``, which matches value and slope at
    ``|dp| = dp_lin`` (C1), has the finite slope ``1.25 / sqrt(dp_lin)`` at 0
    (laminar flow) and is strictly increasing.  Above ``dp_lin`` the result is
    the exact square root.

    Parameters
    ----------
    dp : casadi expression or float
        Pressure drop [Pa].
    dp_lin : casadi expression or float
        Laminar transition pressure [Pa], > 0 (default in model files 0.5 bar).

    Returns
    -------
    casadi expression
        ``sign(dp) sqrt(|dp|)`` regularised [Pa^0.5].
    """
    a = 1.25 / ca.sqrt(dp_lin)
    b = -0.25 * dp_lin ** (-2.5)
    laminar = a * dp + b * dp**3
    # the clamp keeps the unselected branch (and its derivative) finite at dp = 0
    turbulent = ca.sign(dp) * ca.sqrt(ca.fmax(ca.fabs(dp), 0.5 * dp_lin))
    return ca.if_else(ca.fabs(dp) < dp_lin, laminar, turbulent)


def softplus(z, eps):
    """Smooth ``max(z, 0)``: ``eps * log(1 + exp(z / eps))``, overflow-safe.

    Written as ``max(z, 0) + eps log1p(exp(-|z| / eps))``: the sum is C-infinity
    (its derivative is the logistic function) although each term is not.
    The error against ``max(z, 0)`` is at most ``eps log 2`` at ``z = 0`` and
    decays as ``eps exp(-|z|/eps)``.

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    eps : float
        Smoothing width, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        Smooth ``max(z, 0)``, in the units of ``z``.
    """
    return ca.fmax(z, 0) + eps * ca.log1p(ca.exp(-ca.fabs(z) / eps))


def smooth_ramp(z, eps):
    """Alias of :func:`softplus` for readability where a ramp is meant.

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    eps : float
        Smoothing width, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        ``softplus(z, eps)``.
    """
    return softplus(z, eps)


def smooth_clamp01(z, eps=0.02):
    """Smooth clamp of ``z`` to [0, 1]: ``softplus(z) - softplus(z - 1)``.

    Used for the opening of check and relief valves (0 = closed, 1 = fully
    open).  ``eps`` is the smoothing width in units of the full opening span.

    Parameters
    ----------
    z : casadi expression or float
        Argument, normalised (0 closed, 1 fully open).
    eps : float, optional
        Smoothing width, in units of the full opening span.

    Returns
    -------
    casadi expression or float
        ``z`` clamped smoothly to ``[0, 1]``.
    """
    return softplus(z, eps) - softplus(z - 1.0, eps)


#: Smoothing width of the clamp at full opening in :func:`smooth_opening`, in
#: units of the opening span.
FULL_OPENING_EPS = 1e-5

#: Distance of that clamp's corner beyond full opening, in units of its width:
#: ``exp(-30)`` leaves the opening at full signal exact in double precision.
_FULL_OPENING_SHIFT = 30.0
#: Width of the closing corner of :func:`smooth_opening` without a dead band, in units of the signal span
#: (1e-4: 1 mV of a 10 V valve; the opening is within 0.5 % of the signal above 10 mV).
CLOSED_CORNER = 1e-4


def smooth_opening(z, eps=0.0, eps_full=FULL_OPENING_EPS):
    """Opening fraction of a valve for a normalised signal ``z`` (0 closed, 1 fully open), never negative.

    ``low(z) - softplus(z - 1 - 30 eps_full, eps_full)`` with ``low(z) =
    softplus(z, eps)`` (a rounded closing corner of width ``eps``) or, for
    ``eps = 0``, ``z^2 sqrt(1 + w^2) / sqrt(z^2 + w^2)`` with ``w =``
    :data:`CLOSED_CORNER`: exact at ``|z| = 1`` and ``0``, within ``w^2 / (2 z^2)``
    of ``|z|`` between (0.5 % at 0.1 % signal), so a closed valve does not leak,
    and C-infinity.  A negative
    signal opens a solenoid valve as a positive one does (the magnet's force
    grows with the square of the coil current, whatever its sign).  The clamp
    at full opening lies 30 widths beyond ``z = 1``, so the opening is ``z``
    to ``exp(-30)`` up to full signal and at most ``1 + 30 eps_full`` beyond
    it: a signal past full opening opens the valve no further.  Never
    negative, so a valve's ``Q dp`` loss is non-negative for any signal.

    Parameters
    ----------
    z : casadi expression or float
        Signal over the signal at full opening (``U / u_max``, or past a dead band).
    eps : float
        Width of the closing corner, in units of the opening span (0: exact).
    eps_full : float
        Width of the clamp at full opening (``<= eps`` when ``eps > 0``, so
        that the opening increases up to full signal).

    Returns
    -------
    casadi expression or float
        Opening fraction, ``>= 0``, equal to ``|z|`` on ``[-1, 1]`` up to the corner smoothing.
    """
    w2 = CLOSED_CORNER**2
    low = softplus(z, eps) if eps > 0 else z**2 * math.sqrt(1.0 + w2) / ca.sqrt(z**2 + w2)
    return low - softplus(z - 1.0 - _FULL_OPENING_SHIFT * eps_full, eps_full)


def smooth_sign(z, eps):
    """Smooth ``sign(z)``: ``tanh(z / eps)``; ``eps`` in the units of ``z``.

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    eps : float
        Width of the transition, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        ``tanh(z / eps)``, in ``(-1, 1)``.
    """
    return ca.tanh(z / eps)


def smooth_abs(z, eps):
    """Smooth ``|z|``: ``sqrt(z^2 + eps^2) - eps`` (exact 0 at 0, C-infinity).

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    eps : float
        Width of the rounded corner at 0, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        Smooth ``|z|``, in the units of ``z``.
    """
    return ca.sqrt(z**2 + eps**2) - eps


def smooth_saturate(z, limit, eps):
    """Smooth saturation of ``z`` to ``[-limit, limit]``.

    ``z - softplus(z - limit) + softplus(-z - limit)``: identical to ``z``
    (to ``eps exp(-(limit-|z|)/eps)``) inside the limits and to ``+-limit``
    outside.  ``eps`` is the width of the knee in the units of ``z``.

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    limit : casadi expression or float
        Saturation limit (> 0), in the units of ``z``.
    eps : float
        Width of the knee, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        ``z`` saturated smoothly to ``[-limit, limit]``.
    """
    return z - softplus(z - limit, eps) + softplus(-z - limit, eps)


def smooth_union(s1, s2):
    """Probabilistic OR of two openings in [0, 1]: ``1 - (1 - s1)(1 - s2)``.

    Parameters
    ----------
    s1 : casadi expression or float
        First opening, in ``[0, 1]``.
    s2 : casadi expression or float
        Second opening, in ``[0, 1]``.

    Returns
    -------
    casadi expression or float
        Combined opening, in ``[0, 1]``.
    """
    return 1.0 - (1.0 - s1) * (1.0 - s2)


def logistic(z, eps):
    """Smooth step from 0 to 1: ``1 / (1 + exp(-z / eps))``, overflow-safe.

    Written as ``(1 + tanh(z / (2 eps))) / 2`` so that neither the value nor
    its derivative overflows for large ``|z| / eps``.

    Parameters
    ----------
    z : casadi expression or float
        Argument.
    eps : float
        Width of the step, in the units of ``z``.

    Returns
    -------
    casadi expression or float
        Smooth step, in ``(0, 1)``.
    """
    return 0.5 * (1.0 + ca.tanh(z / (2.0 * eps)))
