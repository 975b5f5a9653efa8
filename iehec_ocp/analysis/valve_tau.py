"""First-order time constant of a valve (or pump-speed loop) from Bode data.

The thesis (Eq. 6.1) models the valve / speed loop as a first-order lag
``K / (tau s + 1)`` and identifies the time constant from the frequency at
which the manufacturer's Bode phase reaches -45 deg:

.. math:: \\tau = \\frac{1}{2 \\pi f_{-45}}.

This module provides Eq. 6.1 (:func:`tau_from_phase_45`), the -45 deg
frequency from an LTI system or from tabulated data
(:func:`f_minus45_from_bode`), a nonlinear least-squares first-order fit of
complete amplitude/phase data (:func:`fit_first_order`), and a reader for
manufacturer-style CSV files (:func:`read_bode_csv`) with the columns
``frequency_hz, amplitude_db, phase_deg``.

Units: frequencies in Hz (``_hz``) unless stated otherwise, phases in deg,
amplitudes in dB or as ratio [-] as stated by the argument.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from typing import Literal, NamedTuple

import control
import numpy as np
from scipy.optimize import brentq, least_squares

from iehec_ocp.analysis.checks import as_siso
from iehec_ocp.analysis.frequency import evaluate, frequency_grid

__all__ = [
    "BodeData",
    "FirstOrderFit",
    "REQUIRED_COLUMNS",
    "f_minus45_from_bode",
    "fit_first_order",
    "read_bode_csv",
    "tau_from_phase_45",
]

REQUIRED_COLUMNS: tuple[str, str, str] = ("frequency_hz", "amplitude_db", "phase_deg")


def tau_from_phase_45(frequency_hz: float | np.ndarray) -> float | np.ndarray:
    """Thesis Eq. 6.1: time constant from the -45 deg phase frequency.

    Parameters
    ----------
    frequency_hz : float or array_like
        Frequency ``f_-45`` [Hz] at which the phase of the first-order lag is
        -45 deg; must be finite and > 0.

    Returns
    -------
    float or numpy.ndarray
        ``tau = 1 / (2 pi f_-45)`` [s] (float for scalar input).

    Raises
    ------
    ValueError
        If any frequency is not finite and positive.
    """
    f = np.asarray(frequency_hz, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"frequency_hz must be finite and > 0 [Hz], got {frequency_hz!r}")
    tau = 1.0 / (2.0 * np.pi * f)
    return float(tau) if tau.ndim == 0 else tau


def _crossing_index(phase_unwrapped: np.ndarray, target: float) -> int | None:
    """Index i of the first sample with phase <= target (i >= 1), or None."""
    below = np.flatnonzero(phase_unwrapped <= target)
    if below.size == 0:
        return None
    return int(below[0])


def f_minus45_from_bode(
    data: control.LTI | np.ndarray,
    phase_deg: np.ndarray | None = None,
    *,
    target_deg: float = -45.0,
    interpolation: Literal["log", "linear", "first_order"] = "log",
) -> float:
    """Frequency [Hz] at which the Bode phase first reaches ``target_deg``.

    Parameters
    ----------
    data : control.LTI or array_like
        Either a SISO continuous-time system, or the frequency vector [Hz]
        of tabulated Bode data (then ``phase_deg`` is required).
    phase_deg : array_like, optional
        Phase [deg] at the frequencies ``data``.  It is unwrapped (period
        360 deg) after sorting by frequency and shifted by a multiple of
        360 deg so that the lowest-frequency phase lies in [-180, 180] deg.
    target_deg : float, optional
        Phase level [deg] (default -45).
    interpolation : {"log", "linear", "first_order"}, optional
        For tabulated data: interpolate the phase linearly in ``log f``
        (default, the usual Bode-plot assumption), linearly in ``f``, or
        interpolate ``tan(-phase)`` linearly in ``f`` (``"first_order"``),
        which is exact for a first-order lag because
        ``tan(-phase) = 2 pi f tau``; needs phases in (-90, 0) deg at the
        bracketing points.  Ignored for an LTI system, whose phase is
        solved for exactly with :func:`scipy.optimize.brentq` after a dense
        grid search.

    Returns
    -------
    float
        The frequency [Hz] of the first crossing (lowest frequency).

    Raises
    ------
    ValueError
        If the phase never reaches the target within the data (or within
        the system's automatic frequency range), or for malformed input.
    """
    target = float(target_deg)
    if not math.isfinite(target):
        raise ValueError(f"target_deg must be finite, got {target_deg!r}")
    if interpolation not in ("log", "linear", "first_order"):
        raise ValueError(
            f"interpolation must be 'log', 'linear' or 'first_order', got {interpolation!r}"
        )
    if isinstance(data, control.LTI):
        return _f_minus45_system(as_siso(data, "data"), target)
    if phase_deg is None:
        raise ValueError("phase_deg is required when data is a frequency vector [Hz]")
    return _f_minus45_table(data, phase_deg, target, interpolation)


def _f_minus45_system(sys: control.LTI, target: float) -> float:
    """First crossing of ``target`` deg by the phase of ``sys`` [Hz]: dense grid, then Brent's method."""
    w = frequency_grid(sys, points_per_decade=200, decades_beyond=3.0)
    ph = np.unwrap(np.angle(evaluate(sys, w)))
    i = _crossing_index(np.degrees(ph), target)
    if i is None or i == 0:
        raise ValueError(
            f"the phase of the system does not cross {target} deg between "
            f"{w[0] / (2 * np.pi):.4g} and {w[-1] / (2 * np.pi):.4g} Hz "
            f"(it starts at {np.degrees(ph[0]):.2f} deg)"
        )
    ref = ph[i - 1]

    def fun(x: float) -> float:
        # phase continued from the bracket's lower end (no branch jumps)
        z = complex(evaluate(sys, x)[0]) * np.exp(-1j * ref)
        return float(np.degrees(np.angle(z) + ref) - target)

    a, b = float(w[i - 1]), float(w[i])
    fa, fb = fun(a), fun(b)
    if fb >= 0.0:  # grid point is on the target up to rounding
        wc = b
    elif fa <= 0.0:
        wc = a
    else:
        wc = brentq(fun, a, b, xtol=1e-14 * b, rtol=4 * np.finfo(float).eps)
    return float(wc / (2.0 * np.pi))


def _f_minus45_table(freq_hz: np.ndarray, phase_deg: np.ndarray, target: float, interpolation: str) -> float:
    """First crossing of ``target`` deg in tabulated Bode data [Hz], interpolated between the bracket."""
    f = np.asarray(freq_hz, dtype=float).reshape(-1)
    p = np.asarray(phase_deg, dtype=float).reshape(-1)
    if f.size != p.size or f.size < 2:
        raise ValueError(
            f"frequency and phase arrays must have equal length >= 2, got {f.size}, {p.size}"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(p))) or np.any(f <= 0):
        raise ValueError("frequencies must be finite and > 0 [Hz], phases finite [deg]")
    order = np.argsort(f, kind="stable")
    f, p = f[order], p[order]
    if np.any(np.diff(f) == 0):
        raise ValueError("frequencies must be unique")
    p = np.unwrap(p, period=360.0)
    p = p - 360.0 * np.round(p[0] / 360.0)  # first phase in [-180, 180] deg
    i = _crossing_index(p, target)
    if i is None:
        raise ValueError(
            f"phase never reaches {target} deg in the data ({f[0]:.4g}..{f[-1]:.4g} Hz, "
            f"minimum phase {p.min():.2f} deg)"
        )
    if i == 0:
        if p[0] == target:
            return float(f[0])
        raise ValueError(
            f"the phase is already below {target} deg at the lowest frequency {f[0]:.4g} Hz "
            "(crossing not bracketed by the data)"
        )
    f0, f1, p0, p1 = f[i - 1], f[i], p[i - 1], p[i]
    if interpolation == "log":
        x0, x1 = math.log(f0), math.log(f1)
        return float(math.exp(x0 + (target - p0) * (x1 - x0) / (p1 - p0)))
    if interpolation == "linear":
        return float(f0 + (target - p0) * (f1 - f0) / (p1 - p0))
    if not (-90.0 < p0 < 0.0 and -90.0 < p1 < 0.0 and -90.0 < target < 0.0):
        raise ValueError(
            "interpolation='first_order' needs the bracketing phases and the target in "
            f"(-90, 0) deg, got {p0:.3f}, {p1:.3f} and {target}"
        )
    q0, q1, qt = (math.tan(math.radians(-v)) for v in (p0, p1, target))
    return float(f0 + (qt - q0) * (f1 - f0) / (q1 - q0))


@dataclass(frozen=True)
class FirstOrderFit:
    """Result of :func:`fit_first_order`: ``H(s) = gain / (tau s + 1)``.

    Attributes
    ----------
    tau : float
        Time constant [s].
    gain : float
        Static gain [-] (ratio, not dB).
    residual : float
        RMS of the relative complex residual ``|H_fit - H| / |H|`` [-].
    """

    tau: float
    gain: float
    residual: float

    @property
    def f_minus45_hz(self) -> float:
        """Frequency of -45 deg phase of the fitted model [Hz]."""
        return 1.0 / (2.0 * math.pi * self.tau)

    def transfer_function(self) -> control.TransferFunction:
        """The fitted model as ``control.tf([gain], [tau, 1])``.

        Returns
        -------
        control.TransferFunction
            ``gain / (tau s + 1)`` with ``tau`` [s].
        """
        return control.tf([self.gain], [self.tau, 1.0])


def fit_first_order(
    freq_hz: np.ndarray,
    amplitude: np.ndarray,
    phase_deg: np.ndarray,
    *,
    amplitude_unit: Literal["dB", "ratio"] = "dB",
    gain: float | None = None,
) -> FirstOrderFit:
    """Least-squares first-order fit ``gain / (1 + j 2 pi f tau)`` to Bode data.

    Parameters
    ----------
    freq_hz : array_like
        Frequencies [Hz], > 0.
    amplitude : array_like
        Amplitude in the unit given by ``amplitude_unit``.
    phase_deg : array_like
        Phase [deg].
    amplitude_unit : {"dB", "ratio"}, optional
        ``"dB"`` (default): ``amplitude`` is ``20 log10 |H|``; ``"ratio"``:
        ``amplitude`` is ``|H|`` [-] (> 0).
    gain : float, optional
        Fix the static gain (ratio) instead of fitting it.

    Returns
    -------
    FirstOrderFit
        ``tau`` [s], ``gain`` [-] and the RMS relative residual.

    Notes
    -----
    The residual vector is the real and imaginary part of
    ``(H_model - H_data) / |H_data|`` (relative complex error, so that all
    frequencies weigh alike), minimised by :func:`scipy.optimize.least_squares`
    over ``log(tau)`` (and ``log(gain)``).  The start value of ``tau`` is Eq. 6.1
    applied to the interpolated -45 deg frequency when the data reach -45 deg,
    otherwise ``1/(2 pi f_median)``.
    """
    if amplitude_unit not in ("dB", "ratio"):
        raise ValueError(f"amplitude_unit must be 'dB' or 'ratio', got {amplitude_unit!r}")
    f = np.asarray(freq_hz, dtype=float).reshape(-1)
    a = np.asarray(amplitude, dtype=float).reshape(-1)
    p = np.asarray(phase_deg, dtype=float).reshape(-1)
    if not (f.size == a.size == p.size) or f.size < 2:
        raise ValueError(
            f"freq_hz, amplitude, phase_deg must have equal length >= 2, got "
            f"{f.size}, {a.size}, {p.size}"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(a)) and np.all(np.isfinite(p))):
        raise ValueError("freq_hz, amplitude and phase_deg must be finite")
    if np.any(f <= 0):
        raise ValueError("freq_hz must be > 0 [Hz]")
    if amplitude_unit == "ratio":
        if np.any(a <= 0):
            raise ValueError("amplitude ratios must be > 0 (did you pass dB? use amplitude_unit)")
        mag = a
    else:
        mag = 10.0 ** (a / 20.0)
    h = mag * np.exp(1j * np.radians(p))
    w = 2.0 * np.pi * f
    try:
        tau0 = tau_from_phase_45(f_minus45_from_bode(f, p))
    except ValueError:
        tau0 = 1.0 / (2.0 * np.pi * float(np.median(f)))
    if gain is not None:
        k_fixed = float(gain)
        if not (math.isfinite(k_fixed) and k_fixed > 0):
            raise ValueError(f"gain must be finite and > 0, got {gain!r}")
    k0 = float(np.median(mag * np.abs(1.0 + 1j * w * tau0)))

    def model(x: np.ndarray) -> np.ndarray:
        tau = math.exp(x[0])
        k = k_fixed if gain is not None else math.exp(x[1])
        return k / (1.0 + 1j * w * tau)

    def resid(x: np.ndarray) -> np.ndarray:
        r = (model(x) - h) / mag
        return np.concatenate([r.real, r.imag])

    x0 = [math.log(tau0)] if gain is not None else [math.log(tau0), math.log(k0)]
    sol = least_squares(resid, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14, method="lm")
    tau = math.exp(sol.x[0])
    k = k_fixed if gain is not None else math.exp(sol.x[1])
    r = (model(sol.x) - h) / mag
    return FirstOrderFit(tau=tau, gain=k, residual=float(np.sqrt(np.mean(np.abs(r) ** 2))))


class BodeData(NamedTuple):
    """Tabulated Bode data (sorted by frequency).

    Attributes
    ----------
    frequency_hz : numpy.ndarray
        Frequencies [Hz], strictly increasing.
    amplitude_db : numpy.ndarray
        Amplitude [dB].
    phase_deg : numpy.ndarray
        Phase [deg].
    """

    frequency_hz: np.ndarray
    amplitude_db: np.ndarray
    phase_deg: np.ndarray


def read_bode_csv(path: str | os.PathLike[str]) -> BodeData:
    """Read manufacturer-style Bode data from a CSV file.

    The file is comma separated; blank lines and lines starting with ``#``
    are ignored; the first other line is the header, which must contain
    (case-insensitive, surrounding spaces ignored, any order, extra columns
    allowed) ``frequency_hz``, ``amplitude_db`` and ``phase_deg``.

    Parameters
    ----------
    path : str or os.PathLike
        CSV file.

    Returns
    -------
    BodeData
        Arrays sorted by increasing frequency.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        Naming the file (and line / column) for a missing header or column,
        a non-numeric or non-finite value, a wrong number of fields,
        non-positive or duplicate frequencies, or fewer than 2 data rows.
    """
    name = os.fspath(path)
    with open(name, encoding="utf-8-sig", newline="") as fh:
        lines = list(enumerate(fh, start=1))
    content = [(n, ln) for n, ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not content:
        raise ValueError(f"{name}: no header line found (file is empty or only comments)")
    rows = list(csv.reader([ln for _, ln in content]))
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise ValueError(
            f"{name}: missing column(s) {missing} in header {rows[0]} (line {content[0][0]}); "
            f"required columns are {list(REQUIRED_COLUMNS)}"
        )
    idx = {c: header.index(c) for c in REQUIRED_COLUMNS}
    data: dict[str, list[float]] = {c: [] for c in REQUIRED_COLUMNS}
    for (lineno, _), row in zip(content[1:], rows[1:], strict=True):
        if len(row) != len(header):
            raise ValueError(
                f"{name}, line {lineno}: expected {len(header)} fields, got {len(row)}: {row}"
            )
        for c, j in idx.items():
            text = row[j].strip()
            try:
                v = float(text)
            except ValueError:
                raise ValueError(
                    f"{name}, line {lineno}: column '{c}' value {text!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ValueError(
                    f"{name}, line {lineno}: column '{c}' value {text!r} is not finite"
                )
            if c == "frequency_hz" and v <= 0:
                raise ValueError(
                    f"{name}, line {lineno}: column 'frequency_hz' value {text!r} must be > 0"
                )
            data[c].append(v)
    n = len(data["frequency_hz"])
    if n < 2:
        raise ValueError(f"{name}: need at least 2 data rows, got {n}")
    f = np.asarray(data["frequency_hz"])
    order = np.argsort(f, kind="stable")
    f = f[order]
    if np.any(np.diff(f) == 0):
        dup = f[1:][np.diff(f) == 0][0]
        raise ValueError(f"{name}: duplicate frequency {dup} Hz in column 'frequency_hz'")
    return BodeData(
        frequency_hz=f,
        amplitude_db=np.asarray(data["amplitude_db"])[order],
        phase_deg=np.asarray(data["phase_deg"])[order],
    )
