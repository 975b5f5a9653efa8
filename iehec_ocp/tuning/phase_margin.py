"""PI design for a phase margin at a chosen or the highest admissible crossover frequency.

Loop shaping at one frequency, as MATLAB ``pidtune``: ``|L(j wc)| = 1`` and
``angle L(j wc) = -180 + PM`` for ``L = G (Kp + Ki/s)``.
"""

from __future__ import annotations

import math

import control
import numpy as np

from iehec_ocp.analysis.checks import as_siso, check_positive, equilibrate
from iehec_ocp.analysis.frequency import evaluate, frequency_grid, loop_metrics
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.pi_design import PIDesign

__all__ = ["pi_at_crossover", "tune_phase_margin"]


def pi_at_crossover(
    plant: control.LTI, crossover: float, phase_margin_deg: float
) -> tuple[float, float]:
    """PI gains placing ``L(j wc) = exp(j(-180 deg + PM))`` exactly.

    With ``C(j w) = Kp - j Ki / w`` the two real conditions ``|L(j wc)| = 1``
    and ``angle L(j wc) = -180 + PM`` give
    ``C(j wc) = exp(j(-pi + PM)) / G(j wc)``, hence
    ``Kp = Re C(j wc)`` and ``Ki = -wc Im C(j wc)``.

    Parameters
    ----------
    plant : control.LTI
        SISO plant.
    crossover : float
        Gain-crossover frequency ``wc`` [rad/s], > 0.
    phase_margin_deg : float
        Phase margin [deg].

    Returns
    -------
    Kp : float
        Proportional gain (either gain may be negative if the plant phase at ``wc`` lies outside ``[-180 + PM, -90 +
        PM]`` deg modulo 360).
    Ki : float
        Integral gain [1/s times the unit of ``Kp``].
    """
    wc = check_positive("crossover", crossover)
    g = complex(evaluate(plant, wc)[0])
    if g == 0 or not np.isfinite(g):
        raise ValueError(f"plant response at wc={wc} rad/s is {g}; choose another crossover")
    c = np.exp(1j * np.deg2rad(-180.0 + float(phase_margin_deg))) / g
    return float(c.real), float(-wc * c.imag)


def _pm_design_check(
    plant: control.LTI,
    wc: float,
    pm: float,
    min_integral_phase_deg: float,
    min_gain_margin_db: float | None,
) -> tuple[bool, float, float]:
    """Full acceptance test of the PI designed at ``wc`` (see tune_phase_margin)."""
    kp, ki = pi_at_crossover(plant, wc, pm)
    if not (kp > 0.0 and ki > 0.0):
        return False, kp, ki
    if math.degrees(math.atan2(ki, kp * wc)) < min_integral_phase_deg - 1e-9:
        return False, kp, ki
    L = equilibrate(control.series(PIGains(kp, ki).controller(), plant))
    poles = np.asarray(control.poles(control.feedback(L, 1)), dtype=complex)
    if poles.size and np.any(poles.real >= 0.0):
        return False, kp, ki
    gms, pms, *_ = control.stability_margins(L, returnall=True)
    pms = np.asarray(pms, dtype=float)
    if pms.size and np.any(pms < pm - 1e-3):
        return False, kp, ki
    if min_gain_margin_db:
        gms = np.asarray(gms, dtype=float)
        gms = gms[np.isfinite(gms) & (gms > 0)]
        if gms.size and np.any(np.abs(20.0 * np.log10(gms)) < min_gain_margin_db):
            return False, kp, ki
    return True, kp, ki


def tune_phase_margin(
    plant: control.LTI,
    phase_margin_deg: float = 60.0,
    crossover: float | None = None,
    *,
    min_integral_phase_deg: float = 10.0,
    min_gain_margin_db: float | None = 6.0,
    omega: np.ndarray | None = None,
) -> PIDesign:
    """PI design for a phase margin at a (chosen or searched) crossover frequency.

    Parameters
    ----------
    plant : control.LTI
        SISO plant with positive gain (the gains are restricted to
        ``Kp > 0, Ki > 0``).
    phase_margin_deg : float, optional
        Target phase margin [deg], ``0 < PM < 180`` (default 60).
    crossover : float, optional
        Gain-crossover frequency [rad/s].  If given, the gains follow directly
        from :func:`pi_at_crossover` and are returned with their metrics
        (no further acceptance test; a ``ValueError`` is raised only if a PI
        with positive gains cannot reach the target at that frequency).
    min_integral_phase_deg : float, optional
        Used only for the crossover search: minimum phase lag of the PI at
        ``wc``, ``atan(1/(wc Ti))`` [deg] (default 10 deg, i.e.
        ``wc Ti <= 5.67``).  Without it the highest admissible crossover
        always degenerates to a pure P controller (``Ki -> 0``).
    min_gain_margin_db : float or None, optional
        Used only for the crossover search: every phase crossover of the
        final loop must have ``|20 log10 GM| >= min_gain_margin_db`` (default
        6 dB).  This keeps a lightly damped resonance peak well below 0 dB;
        ``None`` or 0 disables it.
    omega : array_like, optional
        Candidate crossover frequencies [rad/s] for the search; default
        :func:`~iehec_ocp.analysis.frequency.frequency_grid` of the plant with
        100 points per decade.

    Returns
    -------
    PIDesign
        Gains with ``method="phase_margin"``, ``crossover`` = ``wc`` and the
        plant's :class:`LoopMetrics`.

    Raises
    ------
    ValueError
        For a bad target or crossover, or if no candidate crossover satisfies
        the requirements.

    Notes
    -----
    Crossover search (``crossover=None``): a candidate ``wc`` is *admissible*
    if (a) ``Kp > 0`` and ``Ki > 0``, (b) the PI phase lag at ``wc`` is at
    least ``min_integral_phase_deg``, (c) the closed loop is stable (poles of
    ``control.feedback``), (d) the phase margin at *every* gain crossover
    reported by ``control.stability_margins(..., returnall=True)`` is at
    least the target (so a resonance peak re-crossing 0 dB is rejected), and
    (e) the gain-margin requirement holds.  The candidates are scanned from
    the highest frequency downwards; the first admissible one and its
    inadmissible upper neighbour bracket the admissibility boundary, which is
    located by bisection in ``log(wc)`` (40 steps, keeping the admissible
    side).  The result is the highest admissible crossover on the grid
    resolution, refined to ~1e-10 relative.
    """
    pm = float(phase_margin_deg)
    if not (math.isfinite(pm) and 0.0 < pm < 180.0):
        raise ValueError(f"phase_margin_deg must be in (0, 180) deg, got {phase_margin_deg!r}")
    plant = as_siso(plant, "plant")
    if crossover is not None:
        return _design_at(plant, check_positive("crossover", crossover), pm)
    mip = check_positive("min_integral_phase_deg", min_integral_phase_deg, allow_zero=True)
    if mip >= 90.0:
        raise ValueError(f"min_integral_phase_deg must be < 90 deg, got {mip}")
    mgm = None
    if min_gain_margin_db is not None:
        mgm = check_positive("min_gain_margin_db", min_gain_margin_db, allow_zero=True)
    if omega is None:
        cand = frequency_grid(plant, points_per_decade=100)
    else:
        cand = np.unique(np.asarray(omega, dtype=float))
        if cand.ndim != 1 or cand.size < 2 or np.any(cand <= 0) or not np.all(np.isfinite(cand)):
            raise ValueError("omega must be a 1-D array of >= 2 positive finite frequencies")
    wc = _highest_admissible(plant, cand, pm, mip, mgm)
    _, kp, ki = _pm_design_check(plant, wc, pm, mip, mgm)
    info = {
        "phase_margin_deg": pm,
        "min_integral_phase_deg": mip,
        "min_gain_margin_db": mgm,
        "search_range": (float(cand[0]), float(cand[-1])),
    }
    gains = PIGains(kp, ki, source="phase_margin")
    return PIDesign(gains, "phase_margin", wc, (loop_metrics(plant, gains),), info)


def _design_at(plant: control.LTI, wc: float, pm: float) -> PIDesign:
    """The PI for ``PM`` at the given crossover ``wc`` (no acceptance test), with its metrics."""
    kp, ki = pi_at_crossover(plant, wc, pm)
    if kp < 0.0 or ki < 0.0:
        phase = float(np.degrees(np.angle(evaluate(plant, wc)[0])))
        raise ValueError(
            f"a PI with Kp, Ki >= 0 cannot give PM={pm} deg at wc={wc} rad/s: the plant "
            f"phase there is {phase:.1f} deg, it must lie in [{-180 + pm:.1f}, "
            f"{-90 + pm:.1f}] deg (mod 360); choose another crossover"
        )
    gains = PIGains(kp, ki, source="phase_margin")
    return PIDesign(gains, "phase_margin", wc, (loop_metrics(plant, gains),), {"phase_margin_deg": pm})


def _highest_admissible(plant: control.LTI, cand: np.ndarray, pm: float, mip: float,
                        mgm: float | None) -> float:
    """The highest admissible crossover: downward scan of ``cand``, then bisection (see tune_phase_margin)."""
    # cheap vectorised prefilter of conditions (a), (b)
    g = evaluate(plant, cand)
    with np.errstate(all="ignore"):
        c = np.exp(1j * np.deg2rad(-180.0 + pm)) / g
    kp_v, ki_v = c.real, -cand * c.imag
    with np.errstate(all="ignore"):
        lag = np.degrees(np.arctan2(ki_v, kp_v * cand))
    pre = (kp_v > 0) & (ki_v > 0) & (lag >= mip - 1e-9) & np.isfinite(c)

    def ok(w: float) -> bool:
        return _pm_design_check(plant, w, pm, mip, mgm)[0]

    i_ok = next((i for i in range(cand.size - 1, -1, -1) if pre[i] and ok(float(cand[i]))), None)
    if i_ok is None:
        raise ValueError(
            f"no crossover in [{cand[0]:.3g}, {cand[-1]:.3g}] rad/s gives a stable loop with "
            f"PM >= {pm} deg at every crossover, PI lag >= {mip} deg and |GM| >= {mgm} dB; "
            "lower the targets or pass crossover= explicitly"
        )
    lo = math.log(cand[i_ok])
    if i_ok + 1 < cand.size:
        hi = math.log(cand[i_ok + 1])
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if ok(math.exp(mid)):
                lo = mid
            else:
                hi = mid
    return math.exp(lo)
