"""Input validation of the CIA API (:mod:`iehec_ocp.ocp.cia`).

Weights and slot lengths (:func:`as_weights`, :func:`as_dt`) and the options of
:func:`iehec_ocp.ocp.cia.cia_branch_and_bound`, validated into a
:class:`BnbProblem`.  Every error is a ValueError that names the argument and
says why it is invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BnbProblem",
    "as_dt",
    "as_weights",
    "validate_bnb_problem",
]

_WEIGHT_TOL = 1e-9  # admissible excursion of weights outside [0, 1]
_SOS1_TOL = 1e-6  # admissible |sum_j w[i, j] - 1|


# --------------------------------------------------------------------------- #
# arrays and scalars
# --------------------------------------------------------------------------- #
def as_weights(weights: ArrayLike) -> NDArray[np.float64]:
    """Validated relaxed mode weights.

    Parameters
    ----------
    weights : array_like, shape (N, M)
        Mode weights in [0, 1] (tolerance 1e-9) whose rows sum to 1 (tolerance 1e-6).

    Returns
    -------
    ndarray, shape (N, M)
        A float copy of `weights`.

    Raises
    ------
    ValueError
        If the shape, a value or a row sum is invalid (the message names the entry).
    """
    try:
        w = np.array(weights, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"weights must be a numeric array of shape (N, M): {exc}") from exc
    if w.ndim != 2:
        raise ValueError(
            f"weights must be a 2-D array of shape (N slots, M modes), got shape {w.shape}"
        )
    if w.shape[0] == 0 or w.shape[1] == 0:
        raise ValueError(f"weights needs at least one slot and one mode, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        i, j = np.argwhere(~np.isfinite(w))[0]
        raise ValueError(f"weights must be finite; weights[{i}, {j}] = {float(w[i, j])!r}")
    bad = (w < -_WEIGHT_TOL) | (w > 1.0 + _WEIGHT_TOL)
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"weights must lie in [0, 1] (tolerance {_WEIGHT_TOL:g}); "
            f"weights[{i}, {j}] = {float(w[i, j])!r}"
        )
    rows = w.sum(axis=1)
    bad_rows = np.abs(rows - 1.0) > _SOS1_TOL
    if np.any(bad_rows):
        i = int(np.flatnonzero(bad_rows)[0])
        raise ValueError(
            f"each row of weights must sum to 1 (SOS1, tolerance {_SOS1_TOL:g}); "
            f"row {i} sums to {float(rows[i])!r}"
        )
    return w


def as_dt(dt: ArrayLike, n: int) -> NDArray[np.float64]:
    """Validated slot lengths.

    Parameters
    ----------
    dt : float or array_like, shape (N,)
        Slot lengths, finite and strictly positive.
    n : int
        Number of slots N.

    Returns
    -------
    ndarray, shape (N,)
        The slot lengths (a scalar is broadcast).

    Raises
    ------
    ValueError
        If the shape or a value is invalid (the message names the entry).
    """
    try:
        d = np.array(dt, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"dt must be a positive scalar or an array of shape ({n},): {exc}"
        ) from exc
    if d.ndim == 0:
        d = np.full(n, float(d))
    elif d.shape != (n,):
        raise ValueError(
            f"dt must be a scalar or have shape ({n},) (one length per slot), got shape {d.shape}"
        )
    if not np.all(np.isfinite(d)):
        i = int(np.flatnonzero(~np.isfinite(d))[0])
        raise ValueError(f"dt must be finite; dt[{i}] = {float(d[i])!r}")
    if np.any(d <= 0.0):
        i = int(np.flatnonzero(d <= 0.0)[0])
        raise ValueError(f"dt must be strictly positive; dt[{i}] = {float(d[i])!r}")
    return d


def _as_nonneg_float(value: object, name: str, *, allow_inf: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if math.isnan(v) or v < 0.0 or (math.isinf(v) and not allow_inf):
        kind = "a non-negative number" if allow_inf else "a finite non-negative number"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return v


def _as_int(value: object, name: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be {rng}, got {v}")
    return v


def _as_bool_matrix(value: ArrayLike, name: str, shape: tuple[int, int]) -> NDArray[np.bool_]:
    a = np.asarray(value)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if a.dtype != np.bool_:
        if not np.issubdtype(a.dtype, np.number) or not np.all((a == 0) | (a == 1)):
            raise ValueError(f"{name} must be a boolean array (or 0/1), got dtype {a.dtype}")
        a = a.astype(bool)
    return a.copy()


# --------------------------------------------------------------------------- #
# branch-and-bound options
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class BnbProblem:
    """A validated CIA branch-and-bound problem (see :func:`iehec_ocp.ocp.cia.cia_branch_and_bound`).

    Attributes
    ----------
    w : ndarray, shape (N, M)
        Relaxed mode weights.
    d : ndarray, shape (N,)
        Slot lengths.
    min_dwell, max_switches, initial_mode, initial_dwell, time_limit, upper_bound, first_run_dwell
        The options, as plain Python numbers (None: not given).
    forbidden : ndarray of bool, shape (M, M), or None
        Forbidden transitions.
    allowed : ndarray of bool, shape (N, M), or None
        Admissible modes per slot.
    """

    w: NDArray[np.float64]
    d: NDArray[np.float64]
    min_dwell: float | None
    max_switches: int | None
    initial_mode: int | None
    initial_dwell: float
    time_limit: float
    upper_bound: float | None
    first_run_dwell: bool
    forbidden: NDArray[np.bool_] | None
    allowed: NDArray[np.bool_] | None

    def rule_options(self) -> dict[str, object]:
        """The constraints, as keyword arguments of :func:`iehec_ocp.ocp.cia_rules.build_rules`.

        Returns
        -------
        dict
            ``min_dwell``, ``first_run_dwell``, ``initial_mode``, ``initial_dwell``,
            ``max_switches``, ``forbidden`` and ``allowed``.
        """
        return dict(
            min_dwell=self.min_dwell,
            first_run_dwell=self.first_run_dwell,
            initial_mode=self.initial_mode,
            initial_dwell=self.initial_dwell,
            max_switches=self.max_switches,
            forbidden=self.forbidden,
            allowed=self.allowed,
        )


def validate_bnb_problem(
    weights: ArrayLike, dt: ArrayLike, *, min_dwell: float | None, max_switches: int | None,
    initial_mode: int | None, initial_dwell: float, time_limit: float, upper_bound: float | None,
    first_run_dwell: bool, forbidden: ArrayLike | None, allowed: ArrayLike | None,
) -> BnbProblem:
    """Validate the arguments of :func:`iehec_ocp.ocp.cia.cia_branch_and_bound`.

    Parameters
    ----------
    weights : array_like
        Relaxed mode weights, shape (N, M), rows summing to 1.
    dt : array_like
        Slot lengths [s], shape (N,) or one float.
    min_dwell : float or None
        Minimum run duration [s] (None or 0: none).
    max_switches : int or None
        Maximum number of mode changes (None: no limit).
    initial_mode : int or None
        Mode active before slot 0 (None: none).
    initial_dwell : float
        Time [s] ``initial_mode`` has been active at the start.
    time_limit : float
        Wall-clock limit of the tree search [s].
    upper_bound : float or None
        Known upper bound on the objective (None: none).
    first_run_dwell : bool
        Whether the first run must satisfy ``min_dwell``.
    forbidden : array_like or None
        Boolean (M, M): forbidden direct mode changes (None: none).
    allowed : array_like or None
        Boolean (N, M): modes allowed per slot (None: all).

    Returns
    -------
    BnbProblem
        The validated problem.

    Raises
    ------
    ValueError
        On the first invalid argument (checked in the order above), or if the
        allowed mask admits no mode in some slot.
    """
    w = as_weights(weights)
    n, m = w.shape
    d = as_dt(dt, n)
    if min_dwell is not None:
        min_dwell = _as_nonneg_float(min_dwell, "min_dwell", allow_inf=True)
    if max_switches is not None:
        max_switches = _as_int(max_switches, "max_switches", 0)
    if initial_mode is not None:
        initial_mode = _as_int(initial_mode, "initial_mode", 0, m - 1)
    initial_dwell = _as_nonneg_float(initial_dwell, "initial_dwell", allow_inf=True)
    time_limit = _as_nonneg_float(time_limit, "time_limit", allow_inf=True)
    if time_limit <= 0.0:
        raise ValueError(f"time_limit must be positive, got {time_limit!r}")
    if upper_bound is not None:
        upper_bound = _as_nonneg_float(upper_bound, "upper_bound", allow_inf=True)
    if not isinstance(first_run_dwell, (bool, np.bool_)):
        raise ValueError(f"first_run_dwell must be a bool, got {first_run_dwell!r}")
    forb = None if forbidden is None else _as_bool_matrix(forbidden, "forbidden", (m, m))
    allw = None if allowed is None else _as_bool_matrix(allowed, "allowed", (n, m))
    if allw is not None and not np.all(allw.any(axis=1)):
        i = int(np.flatnonzero(~allw.any(axis=1))[0])
        raise ValueError(f"infeasible CIA problem: the allowed mask admits no mode in slot {i}")
    return BnbProblem(
        w=w,
        d=d,
        min_dwell=min_dwell,
        max_switches=max_switches,
        initial_mode=initial_mode,
        initial_dwell=initial_dwell,
        time_limit=time_limit,
        upper_bound=upper_bound,
        first_run_dwell=bool(first_run_dwell),
        forbidden=forb,
        allowed=allw,
    )
