"""Plant-independent frequency-domain analysis of SISO feedback loops.

The functions here work on any single-input single-output python-control
system (:class:`control.StateSpace` or :class:`control.TransferFunction`).
For the IEHEC crane the plant is the linearisation from pump-speed reference
[rad/s] to piston velocity [m/s], but nothing in this module depends on that.

Conventions
-----------
* Frequencies are angular frequencies in rad/s unless a name or argument says
  ``_hz`` / ``hz=True``.
* The loop transfer function is ``L = G C`` (plant times controller) with
  unity negative feedback; ``S = 1/(1 + L)`` and ``T = L/(1 + L)``.
* python-control is used wherever it has the function (margins, bandwidth,
  damping, feedback).  Peak values of ``|S|`` and
  ``|T|`` are computed here on a dense logarithmic grid followed by a local
  bounded refinement, because python-control only reports the stability
  margin ``1/Ms`` from its own (coarser) grid.

Bode and Nyquist figures of these systems are in
:mod:`iehec_ocp.apps.frequency_figures`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, fields

import control
import numpy as np
from scipy.optimize import minimize_scalar

from iehec_ocp.analysis.checks import as_siso, equilibrate

__all__ = [
    "LoopMetrics",
    "dominant_resonance",
    "evaluate",
    "frequency_grid",
    "loop_metrics",
    "max_complementary_sensitivity",
    "max_sensitivity",
]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _characteristic_frequencies(sys: control.LTI) -> np.ndarray:
    """Return the nonzero finite |poles| and |zeros| of ``sys`` [rad/s]."""
    feats = []
    for roots in (control.poles(sys), control.zeros(equilibrate(sys))):
        roots = np.asarray(roots, dtype=complex)
        mags = np.abs(roots)
        feats.append(mags[np.isfinite(mags) & (mags > 1e-12)])
    return np.concatenate(feats) if feats else np.empty(0)


def frequency_grid(
    *systems: control.LTI,
    points_per_decade: int = 300,
    decades_beyond: float = 2.0,
    omega_limits: tuple[float, float] | None = None,
) -> np.ndarray:
    """Dense logarithmic angular-frequency grid adapted to some systems.

    The grid spans from ``decades_beyond`` decades below the smallest nonzero
    pole/zero magnitude to ``decades_beyond`` decades above the largest one,
    and additionally contains every pole/zero magnitude and every damped
    frequency ``|Im p|`` exactly, so that narrow resonance peaks are hit.

    Parameters
    ----------
    *systems : control.LTI
        Systems whose poles and zeros define the range.
    points_per_decade : int, optional
        Grid density (default 300, i.e. a spacing of 0.77 %).
    decades_beyond : float, optional
        Extension of the range beyond the characteristic frequencies.
    omega_limits : tuple of float, optional
        Explicit ``(w_min, w_max)`` in rad/s; overrides the automatic range.

    Returns
    -------
    numpy.ndarray
        Sorted, unique angular frequencies [rad/s], all strictly positive.

    Raises
    ------
    ValueError
        If ``points_per_decade`` < 10 or the limits are not ``0 < w_min < w_max``.
    """
    if int(points_per_decade) < 10:
        raise ValueError(f"points_per_decade must be >= 10, got {points_per_decade}")
    extra = []
    feats = []
    for sys in systems:
        f = _characteristic_frequencies(sys)
        feats.append(f)
        p = np.asarray(control.poles(sys), dtype=complex)
        extra.append(np.abs(p.imag[np.abs(p.imag) > 1e-12]))
    feats_all = np.concatenate(feats) if feats else np.empty(0)
    if omega_limits is not None:
        wmin, wmax = (float(v) for v in omega_limits)
        if not (0.0 < wmin < wmax and np.isfinite(wmax)):
            raise ValueError(f"omega_limits must satisfy 0 < w_min < w_max, got {omega_limits}")
    elif feats_all.size:
        wmin = feats_all.min() / 10.0**decades_beyond
        wmax = feats_all.max() * 10.0**decades_beyond
    else:
        wmin, wmax = 1e-2, 1e2
    n = int(np.ceil(np.log10(wmax / wmin) * points_per_decade)) + 1
    grid = np.logspace(np.log10(wmin), np.log10(wmax), n)
    grid[0], grid[-1] = wmin, wmax  # exact end points (no rounding outside the range)
    pts = np.concatenate([grid, feats_all, *extra])
    pts = pts[(pts >= wmin) & (pts <= wmax)]
    return np.unique(pts)


def evaluate(sys: control.LTI, omega: np.ndarray | float) -> np.ndarray:
    """Complex frequency response ``sys(j omega)`` of a SISO system.

    Parameters
    ----------
    sys : control.LTI
        SISO continuous-time system.
    omega : array_like
        Angular frequencies [rad/s].

    Returns
    -------
    numpy.ndarray
        Complex response with the shape of ``np.atleast_1d(omega)``.
    """
    return _response(as_siso(sys), omega)


def _response(sys: control.LTI, omega: np.ndarray | float) -> np.ndarray:
    """:func:`evaluate` of a system that :func:`as_siso` has already checked."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    return np.asarray(sys(1j * w, warn_infinite=False), dtype=complex).reshape(w.shape)


def _loop_grid(L: control.LTI, omega: np.ndarray | None) -> np.ndarray:
    """The sorted grid of :func:`max_sensitivity` / :func:`max_complementary_sensitivity`."""
    w = frequency_grid(L) if omega is None else np.sort(np.asarray(omega, dtype=float))
    if w.ndim != 1 or w.size < 3 or np.any(w <= 0):
        raise ValueError("omega must be a 1-D array of at least 3 positive frequencies [rad/s]")
    return w


def _loop_dc(L: control.LTI) -> complex:
    """Steady-state value L(0) (complex inf for integral action)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        v = complex(np.squeeze(control.dcgain(L)))
    return v if np.isfinite(v) else complex(np.inf)


def _peak(
    fun: Callable[[np.ndarray], np.ndarray], omega: np.ndarray, n_refine: int = 5
) -> tuple[float, float]:
    """Maximum of a positive function of frequency: grid search + local refinement.

    The ``n_refine`` largest local maxima on the grid are refined with a
    bounded scalar search in ``log(omega)`` between their grid neighbours.
    """
    vals = np.asarray(fun(omega), dtype=float)
    vals = np.where(np.isnan(vals), -np.inf, vals)
    i_best = int(np.argmax(vals))
    best_v, best_w = float(vals[i_best]), float(omega[i_best])
    if not np.isfinite(best_v):
        return best_v, best_w
    interior = np.flatnonzero((vals[1:-1] >= vals[:-2]) & (vals[1:-1] >= vals[2:])) + 1
    cand = interior[np.argsort(vals[interior])[::-1][:n_refine]]
    for i in cand:
        lo, hi = np.log(omega[i - 1]), np.log(omega[i + 1])
        res = minimize_scalar(
            lambda x: -float(fun(np.array([np.exp(x)]))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-10},
        )
        v = -float(res.fun)
        if np.isfinite(v) and v > best_v:
            best_v, best_w = v, float(np.exp(res.x))
    return best_v, best_w


# ---------------------------------------------------------------------------
# public analysis functions
# ---------------------------------------------------------------------------
def max_sensitivity(L: control.LTI, omega: np.ndarray | None = None) -> tuple[float, float]:
    """Maximum sensitivity ``Ms = max_w |S(jw)| = 1 / min_w |1 + L(jw)|``.

    Parameters
    ----------
    L : control.LTI
        SISO loop transfer function ``G C``.
    omega : array_like, optional
        Angular frequencies [rad/s] for the grid search.  Default:
        :func:`frequency_grid` of ``L`` (300 points per decade, poles and
        damped frequencies included).  The best few local maxima are refined
        with a bounded scalar search.

    Returns
    -------
    Ms : float
        Peak of ``|S|`` [-] (``inf`` if ``1 + L`` vanishes on the axis).
    w_at : float
        Angular frequency of the peak [rad/s] (0 if the supremum is the
        steady-state value ``|S(0)|``, which is included).

    Notes
    -----
    ``Ms`` is a robustness measure only when the closed loop is stable; check
    :attr:`LoopMetrics.stable` (or the closed-loop poles) as well.
    """
    L = as_siso(L, "L")
    w = _loop_grid(L, omega)

    def s_mag(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 / np.abs(1.0 + _response(L, x))

    ms, w_at = _peak(s_mag, w)
    # the grid is open towards w -> 0: include the steady-state value |S(0)|
    l0 = _loop_dc(L)
    s0 = 0.0 if np.isinf(l0) else (np.inf if l0 == -1 else 1.0 / abs(1.0 + l0))
    if s0 > ms:
        ms, w_at = float(s0), 0.0
    return ms, w_at


def max_complementary_sensitivity(
    L: control.LTI, omega: np.ndarray | None = None
) -> tuple[float, float]:
    """Maximum complementary sensitivity ``Mt = max_w |L/(1 + L)|``.

    Parameters
    ----------
    L : control.LTI
        SISO loop transfer function.
    omega : array_like, optional
        Grid [rad/s]; default as in :func:`max_sensitivity`.

    Returns
    -------
    Mt : float
        Peak of ``|T|`` [-].
    w_at : float
        Angular frequency of the peak [rad/s]; 0 if the supremum is the
        steady-state value ``|T(0)|`` (e.g. 1 with integral action and no
        resonance peak).
    """
    L = as_siso(L, "L")
    w = _loop_grid(L, omega)

    def t_mag(x: np.ndarray) -> np.ndarray:
        lv = _response(L, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.abs(lv / (1.0 + lv))
        return np.where(np.isinf(lv), 1.0, out)

    mt, w_at = _peak(t_mag, w)
    # the grid is open towards w -> 0: include the steady-state value |T(0)|
    l0 = _loop_dc(L)
    t0 = 1.0 if np.isinf(l0) else (np.inf if l0 == -1 else abs(l0 / (1.0 + l0)))
    if t0 > mt:
        mt, w_at = float(t0), 0.0
    return mt, w_at


@dataclass(frozen=True)
class LoopMetrics:
    """Classical robustness / performance metrics of a unity-feedback loop.

    Attributes
    ----------
    gain_margin : float
        Gain margin [-] (python-control convention: the margin closest to
        0 dB; ``inf`` if the phase never crosses -180 deg).
    gain_margin_db : float
        Gain margin in dB, ``20 log10(gain_margin)``.
    phase_margin_deg : float
        Phase margin [deg] at the gain crossover with the smallest |PM|.
    phase_crossover : float
        Frequency of the gain margin (phase = -180 deg) [rad/s]; ``nan`` if none.
    gain_crossover : float
        Frequency of the phase margin (``|L| = 1``) [rad/s]; ``nan`` if none.
    Ms : float
        Maximum sensitivity ``max |S(jw)|`` [-] (dense grid + refinement).
    w_ms : float
        Frequency of ``Ms`` [rad/s].
    Mt : float
        Maximum complementary sensitivity ``max |T(jw)|`` [-].
    w_mt : float
        Frequency of ``Mt`` [rad/s].
    bandwidth : float
        Closed-loop -3 dB bandwidth of ``T`` [rad/s] from
        :func:`control.bandwidth`; ``nan`` if the closed loop is unstable.
    stable : bool
        True if every closed-loop pole has a strictly negative real part.
    closed_loop_poles : tuple of complex
        Closed-loop poles [rad/s].
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover: float
    gain_crossover: float
    Ms: float
    w_ms: float
    Mt: float
    w_mt: float
    bandwidth: float
    stable: bool
    closed_loop_poles: tuple[complex, ...] = ()

    @property
    def bandwidth_hz(self) -> float:
        """Closed-loop bandwidth in Hz."""
        return self.bandwidth / (2.0 * np.pi)

    def as_dict(self) -> dict[str, float | bool]:
        """Scalar metrics as a plain dict (poles omitted), e.g. for tables.

        Returns
        -------
        dict
            Each scalar metric by field name (the closed-loop poles omitted), e.g. for tables.
        """
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "closed_loop_poles"}


def _controller_lti(controller: object) -> control.LTI:
    """Accept an LTI, a scalar gain or any object with a ``controller()`` method."""
    make = getattr(controller, "controller", None)
    if callable(make):
        controller = make()
    return as_siso(controller, "controller")


def loop_metrics(
    plant: control.LTI, controller: object, omega: np.ndarray | None = None
) -> LoopMetrics:
    """Margins, sensitivity peaks, bandwidth and stability of ``L = plant * controller``.

    Parameters
    ----------
    plant : control.LTI
        SISO plant ``G``.
    controller : control.LTI or float or object with ``controller()``
        SISO controller ``C`` (e.g. a :class:`~iehec_ocp.control.gains.PIGains`).
    omega : array_like, optional
        Grid [rad/s] for ``Ms`` / ``Mt``; default :func:`frequency_grid` of
        ``plant`` and ``L``.

    Returns
    -------
    LoopMetrics
        The metrics (margins from :func:`control.stability_margins`,
        bandwidth from :func:`control.bandwidth` of ``control.feedback(L, 1)``).
    """
    G = as_siso(plant, "plant")
    C = _controller_lti(controller)
    L = equilibrate(control.series(C, G))
    T = control.feedback(L, 1)
    poles = np.asarray(control.poles(T), dtype=complex)
    stable = bool(poles.size == 0 or np.all(poles.real < 0.0))
    gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(L)
    gm = float(gm)
    with np.errstate(divide="ignore"):
        gm_db = float(20.0 * np.log10(gm)) if gm > 0 else -np.inf
    if omega is None:
        omega = frequency_grid(G, L)
    ms, w_ms = max_sensitivity(L, omega)
    mt, w_mt = max_complementary_sensitivity(L, omega)
    if stable:
        try:
            bw = float(control.bandwidth(T))
        except (ValueError, RuntimeError):  # pragma: no cover - defensive
            bw = float("nan")
    else:
        bw = float("nan")
    return LoopMetrics(gain_margin=gm, gain_margin_db=gm_db, phase_margin_deg=float(pm), phase_crossover=float(wpc),
                       gain_crossover=float(wgc), Ms=float(ms), w_ms=float(w_ms), Mt=float(mt), w_mt=float(w_mt),
                       bandwidth=bw, stable=stable, closed_loop_poles=tuple(complex(p) for p in poles))


def dominant_resonance(sys: control.LTI) -> tuple[float, float]:
    """Natural frequency and damping of the least damped complex pole pair.

    For the hydraulic plant this is the "hydraulic natural frequency" and
    its damping ratio.

    Parameters
    ----------
    sys : control.LTI
        SISO (or any) continuous-time system.

    Returns
    -------
    wn : float
        Natural frequency ``|p|`` of the pair [rad/s].
    zeta : float
        Damping ratio ``-Re(p)/|p|`` [-] (negative for an unstable pair).

    Raises
    ------
    ValueError
        If the system has no complex (oscillatory) pole pair.
    """
    if not isinstance(sys, control.LTI):
        raise ValueError(f"sys must be a control LTI system, got {type(sys).__name__}")
    wn, zeta, poles = control.damp(sys, doprint=False)
    wn = np.asarray(wn, dtype=float)
    zeta = np.asarray(zeta, dtype=float)
    poles = np.asarray(poles, dtype=complex)
    osc = (poles.imag > 1e-9 * np.maximum(np.abs(poles), 1e-300)) & np.isfinite(zeta)
    if not np.any(osc):
        raise ValueError(
            f"system has no complex pole pair (poles: {np.round(poles, 6).tolist()}); "
            "dominant_resonance needs an oscillatory mode"
        )
    idx = np.flatnonzero(osc)
    k = idx[np.argmin(zeta[idx])]
    return float(wn[k]), float(zeta[k])
