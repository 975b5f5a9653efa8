"""Checks and conditioning of the arguments of the analysis and tuning functions.

* :func:`as_siso` validates a SISO continuous-time system (or a real gain) and
  returns it :func:`equilibrate`-d, the form every analysis function works on;
* :func:`check_positive` validates a positive (or non-negative) real number.
"""

from __future__ import annotations

import math

import control
import numpy as np
from slycot import tb01id

__all__ = ["as_siso", "check_positive", "equilibrate"]


def equilibrate(sys: control.LTI) -> control.LTI:
    """The same system with its state-space matrices balanced (other LTI objects unchanged).

    SLICOT ``TB01ID`` (through slycot) applies a diagonal similarity
    ``inv(D) A D``, ``inv(D) B``, ``C D`` with ``D`` a power of the radix
    (exact), making the rows and columns of ``[[A, B], [C, 0]]`` close in
    norm.  python-control's SLICOT routines do not scale the model
    themselves: on a linearised circuit in SI units (pressures in Pa next to
    velocities in m/s) the frequency response (``TB05AD``) loses five
    digits, ``AB08ND`` drops zeros, and the conversion to a transfer function
    (``TB04AD``, used by :func:`control.stability_margins`) returns ``0/1``.

    Parameters
    ----------
    sys : control.LTI
        Continuous-time system.

    Returns
    -------
    control.LTI
        A :class:`control.StateSpace` with the same transfer function, inputs
        and outputs (state coordinates scaled, states unnamed), or ``sys``
        itself if it is not a state space with states.
    """
    if not isinstance(sys, control.StateSpace) or sys.nstates == 0:
        return sys
    A, B, C = (np.array(M, dtype=float, order="F") for M in (sys.A, sys.B, sys.C))
    _, A, B, C, _ = tb01id(sys.nstates, sys.ninputs, sys.noutputs, 0.0, A, B, C, job="A")
    return control.StateSpace(A, B, C, sys.D, inputs=sys.input_labels, outputs=sys.output_labels)


def as_siso(sys: object, name: str = "system") -> control.LTI:
    """Validate and return a SISO python-control LTI system.

    Parameters
    ----------
    sys : control.LTI or float
        A :class:`control.StateSpace` / :class:`control.TransferFunction`
        with one input and one output.  A real scalar is accepted and turned
        into a static gain transfer function.
    name : str, optional
        Name used in error messages.

    Returns
    -------
    control.LTI
        The (possibly converted) system; a state space is
        :func:`equilibrate`-d.

    Raises
    ------
    ValueError
        If ``sys`` is not an LTI system or a finite real scalar, if it is not
        SISO, or if it is a discrete-time system.
    """
    if isinstance(sys, bool):
        raise ValueError(f"{name} must be a control.LTI system or a real number, got a bool")
    if isinstance(sys, int | float | np.integer | np.floating):
        if not np.isfinite(sys):
            raise ValueError(f"{name} must be finite, got {sys!r}")
        return control.tf([float(sys)], [1.0])
    if not isinstance(sys, control.LTI):
        raise ValueError(f"{name} must be a control.StateSpace or control.TransferFunction "
                         f"(or a real number), got {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ValueError(f"{name} must be SISO (1 input, 1 output), got {sys.ninputs} inputs "
                         f"and {sys.noutputs} outputs")
    if sys.isdtime(strict=True):
        raise ValueError(f"{name} must be a continuous-time system, got dt={sys.dt}")
    return equilibrate(sys)


def check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    """Check that a value is a finite positive real number and return it as a float.

    Parameters
    ----------
    name : str
        Name of the quantity, used in the error message.
    value : float
        Value to check.
    allow_zero : bool, optional
        Accept ``0`` as well (check ``>= 0`` instead of ``> 0``).

    Returns
    -------
    float
        ``value`` converted to ``float``.

    Raises
    ------
    ValueError
        Naming ``name``, if ``value`` is not a real number or out of range.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {rel}, got {value!r}")
    return v
