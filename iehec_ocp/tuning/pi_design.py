"""PI controller tuning for SISO plants: phase margin, MIGO and SIMC.

The controller is the parallel-form PI

.. math:: C(s) = K_p + K_i / s = K_p (1 + 1/(T_i s)),\\quad T_i = K_p / K_i,

in a unity negative feedback loop ``L = G C``.  Three methods are provided:

1. :func:`tune_phase_margin` - loop shaping at one crossover frequency (as
   MATLAB ``pidtune``): ``|L(j wc)| = 1`` and ``angle L(j wc) = -180 + PM``.
2. :func:`tune_migo` - Åström-Hägglund MIGO: maximise the integral gain
   ``Ki`` subject to ``max|S| <= Ms_max`` for every plant of an operating
   grid (one robust gain set), and :func:`tune_migo_schedule` for one gain
   set per operating point.
3. :func:`fit_foptd` + :func:`tune_simc` - first-order-plus-dead-time model
   of the step response and Skogestad's SIMC rules.

All gains are returned as :class:`PIDesign`, together with the
:class:`~iehec_ocp.analysis.frequency.LoopMetrics` of each design plant.

Units follow the plant: for the IEHEC crane (pump-speed reference [rad/s] to
piston velocity [m/s]) ``Kp`` is in (rad/s)/(m/s) and ``Ki`` in (rad/s)/m.

References
----------
K. J. Åström, T. Hägglund, *Advanced PID Control*, ISA, 2006 (MIGO, ch. 7).
S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", *J. Process Control* 13 (2003) 291-309 (SIMC).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import control
import numpy as np
from scipy.optimize import minimize_scalar

from iehec_ocp.analysis.frequency import (
    LoopMetrics,
    as_siso,
    equilibrate,
    evaluate,
    frequency_grid,
    loop_metrics,
    max_complementary_sensitivity,
    max_sensitivity,
)

__all__ = [
    "FOPTDFit",
    "PIDesign",
    "fit_foptd",
    "pi_at_crossover",
    "tune_migo",
    "tune_migo_schedule",
    "tune_phase_margin",
    "tune_simc",
]


# ---------------------------------------------------------------------------
# result type
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PIDesign:
    """Gains of a parallel PI controller ``C(s) = Kp + Ki/s``.

    Attributes
    ----------
    Kp : float
        Proportional gain [plant input / plant output].
    Ki : float
        Integral gain [plant input / (plant output * s)].
    method : str
        Tuning method that produced the gains (``"phase_margin"``, ``"MIGO"``,
        ``"SIMC"``, ...).
    crossover : float or None
        Design gain-crossover frequency [rad/s] (phase-margin method).
    metrics : tuple of LoopMetrics
        Loop metrics for each design plant, in the order the plants were given.
    info : Mapping
        Method-specific read-only details (targets, search bounds, ...).
        Excluded from comparison and hashing.
    """

    Kp: float
    Ki: float
    method: str = "manual"
    crossover: float | None = None
    metrics: tuple[LoopMetrics, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name in ("Kp", "Ki"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise ValueError(f"{name} must be a real number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        object.__setattr__(self, "metrics", tuple(self.metrics))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    @property
    def Ti(self) -> float:
        """Integral time ``Ti = Kp / Ki`` [s] (``inf`` for ``Ki = 0``)."""
        if self.Ki == 0.0:
            return math.inf
        return self.Kp / self.Ki

    @property
    def Ms_worst(self) -> float:
        """Largest ``Ms`` over :attr:`metrics` (``nan`` if no metrics)."""
        return max((m.Ms for m in self.metrics), default=float("nan"))

    def controller(self) -> control.TransferFunction:
        """The controller as a transfer function.

        Returns
        -------
        control.TransferFunction
            ``(Kp s + Ki) / s``; a static gain ``Kp`` if ``Ki == 0`` (so that no
            pole-zero pair at the origin is created).
        """
        if self.Ki == 0.0:
            return control.tf([self.Kp], [1.0])
        return control.tf([self.Kp, self.Ki], [1.0, 0.0])

    def evaluate_on(self, plants: Sequence[control.LTI] | control.LTI) -> PIDesign:
        """Return a copy whose :attr:`metrics` are computed for other plants.

        Parameters
        ----------
        plants : control.LTI or sequence of control.LTI
            Plants to analyse the fixed gains on.

        Returns
        -------
        PIDesign
            Same gains, method and info; new metrics.
        """
        plist = _plant_list(plants)
        return PIDesign(
            self.Kp,
            self.Ki,
            self.method,
            self.crossover,
            tuple(loop_metrics(p, self) for p in plist),
            self.info,
        )


def _plant_list(plants: Sequence[control.LTI] | control.LTI) -> list[control.LTI]:
    if isinstance(plants, control.LTI):
        plants = [plants]
    if isinstance(plants, Mapping) or not isinstance(plants, Sequence) or len(plants) == 0:
        raise ValueError("plants must be a control.LTI or a non-empty list of control.LTI systems")
    return [as_siso(p, f"plants[{i}]") for i, p in enumerate(plants)]


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {rel}, got {value!r}")
    return v


# ---------------------------------------------------------------------------
# 1. phase-margin design
# ---------------------------------------------------------------------------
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
    Kp, Ki : float
        The gains (either may be negative if the plant phase at ``wc`` lies
        outside ``[-180 + PM, -90 + PM]`` deg modulo 360).
    """
    wc = _check_positive("crossover", crossover)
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
    L = equilibrate(control.series(control.tf([kp, ki], [1.0, 0.0]), plant))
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
        wc = _check_positive("crossover", crossover)
        kp, ki = pi_at_crossover(plant, wc, pm)
        if kp < 0.0 or ki < 0.0:
            phase = float(np.degrees(np.angle(evaluate(plant, wc)[0])))
            raise ValueError(
                f"a PI with Kp, Ki >= 0 cannot give PM={pm} deg at wc={wc} rad/s: the plant "
                f"phase there is {phase:.1f} deg, it must lie in [{-180 + pm:.1f}, "
                f"{-90 + pm:.1f}] deg (mod 360); choose another crossover"
            )
        gains = PIDesign(kp, ki, "phase_margin", wc, info={"phase_margin_deg": pm})
        return PIDesign(kp, ki, "phase_margin", wc, (loop_metrics(plant, gains),), gains.info)

    mip = _check_positive("min_integral_phase_deg", min_integral_phase_deg, allow_zero=True)
    if mip >= 90.0:
        raise ValueError(f"min_integral_phase_deg must be < 90 deg, got {mip}")
    mgm = None
    if min_gain_margin_db is not None:
        mgm = _check_positive("min_gain_margin_db", min_gain_margin_db, allow_zero=True)
    if omega is None:
        cand = frequency_grid(plant, points_per_decade=100)
    else:
        cand = np.unique(np.asarray(omega, dtype=float))
        if cand.ndim != 1 or cand.size < 2 or np.any(cand <= 0) or not np.all(np.isfinite(cand)):
            raise ValueError("omega must be a 1-D array of >= 2 positive finite frequencies")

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

    i_ok = None
    for i in range(cand.size - 1, -1, -1):
        if pre[i] and ok(float(cand[i])):
            i_ok = i
            break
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
    wc = math.exp(lo)
    _, kp, ki = _pm_design_check(plant, wc, pm, mip, mgm)
    info = {
        "phase_margin_deg": pm,
        "min_integral_phase_deg": mip,
        "min_gain_margin_db": mgm,
        "search_range": (float(cand[0]), float(cand[-1])),
    }
    gains = PIDesign(kp, ki, "phase_margin", wc, info=info)
    return PIDesign(kp, ki, "phase_margin", wc, (loop_metrics(plant, gains),), info)


# ---------------------------------------------------------------------------
# 2. MIGO
# ---------------------------------------------------------------------------
class _LoopSet:
    """Precomputed frequency responses and state-space matrices of a set of plants."""

    def __init__(
        self,
        plants: list[control.LTI],
        Ms_max: float,
        Mt_max: float | None,
        omega: np.ndarray | None,
        points_per_decade: int,
    ) -> None:
        self.Ms_max = Ms_max
        self.Mt_max = Mt_max
        self.G: list[np.ndarray] = []
        self.inv_jw: list[np.ndarray] = []
        self.ss: list[tuple[np.ndarray, ...]] = []
        self.n_eval = 0
        dc = []
        for i, p in enumerate(plants):
            poles = np.asarray(control.poles(p), dtype=complex)
            if poles.size and np.any(poles.real >= 0.0):
                raise ValueError(
                    f"plants[{i}] is not asymptotically stable (poles "
                    f"{np.round(poles, 6).tolist()}); MIGO here needs stable plants"
                )
            k0 = float(np.real(np.squeeze(control.dcgain(p))))
            if not (np.isfinite(k0) and k0 > 0.0):
                raise ValueError(
                    f"plants[{i}] has steady-state gain {k0}; MIGO here needs a positive, "
                    "finite DC gain (flip the sign of the plant for reverse acting loops)"
                )
            dc.append(k0)
            w = (
                frequency_grid(p, points_per_decade=points_per_decade)
                if omega is None
                else np.asarray(omega, dtype=float)
            )
            self.G.append(evaluate(p, w))
            self.inv_jw.append(1.0 / (1j * w))
            # state space, not polynomials: a transfer function of a plant in SI units (pressures
            # ~1e7 Pa next to velocities ~0.1 m/s) is numerically meaningless (SLICOT TB04AD
            # returns 0/1 for the crane's plants, numpy's roots of its order-12 sum are inaccurate)
            r = control.ss(p)
            self.ss.append(tuple(np.asarray(M, dtype=float) for M in (r.A, r.B, r.C, r.D)))
        self.dc_max = max(dc)
        self.w_low = min(float(np.min(np.abs(np.asarray(control.poles(p))))) for p in plants)

    def _stable(self, kp: float, ki: float, j: int) -> bool:
        """Whether the unity-feedback loop of plant ``j`` with ``kp + ki/s`` is asymptotically stable.

        Eigenvalues of the closed loop's A matrix (plant ``x' = A x + B u, y = C x + D u``,
        integrator ``xi' = r - y``, ``u = kp (r - y) + ki xi``, solved for ``u``).
        """
        A, B, C, D = self.ss[j]
        if 1.0 + kp * float(D[0, 0]) == 0.0:
            return False  # ill-posed loop
        g = 1.0 / (1.0 + kp * float(D[0, 0]))
        if A.shape[0] == 0 and ki == 0.0:
            return True
        Acl = A - g * kp * (B @ C)
        if ki != 0.0:
            Acl = np.block([[Acl, g * ki * B], [-g * C, -g * ki * D]])
        return bool(np.all(np.linalg.eigvals(Acl).real < 0.0))

    def peaks(self, kp: float, ki: float) -> tuple[float, float]:
        """Worst grid Ms and Mt over the plants (inf if any loop is unstable)."""
        self.n_eval += 1
        ms_w, mt_w = 0.0, 0.0
        for j, g in enumerate(self.G):
            lv = (kp + ki * self.inv_jw[j]) * g
            one = 1.0 + lv
            ms = float(np.max(1.0 / np.abs(one)))
            mt = float(np.max(np.abs(lv / one))) if self.Mt_max is not None else 0.0
            if not self._stable(kp, ki, j):
                return math.inf, math.inf
            ms_w, mt_w = max(ms_w, ms), max(mt_w, mt)
        return ms_w, mt_w

    def feasible(self, kp: float, ki: float) -> bool:
        ms, mt = self.peaks(kp, ki)
        if ms > self.Ms_max:
            return False
        return self.Mt_max is None or mt <= self.Mt_max

    def kp_max(self) -> float:
        """Largest Kp for which the P loop (Ki -> 0+) satisfies the constraints."""
        lo, hi = 0.0, 1.0 / self.dc_max
        while self.feasible(hi, 0.0):
            lo, hi = hi, 2.0 * hi
            if hi > 1e8 / self.dc_max:
                raise ValueError(
                    "the Ms constraint does not bound Kp (relative degree 1 plant without "
                    "lag or delay?); MIGO is unbounded for such plants, add the neglected "
                    "dynamics or use Mt_max"
                )
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.feasible(mid, 0.0):
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-10 * hi:
                break
        return lo

    def ki_max(self, kp: float, rtol: float, guess: float | None = None) -> float:
        """Largest Ki (feasible side of the boundary) at this Kp; 0 if none."""
        scale = self.w_low / self.dc_max
        k = guess if guess and guess > 0 else scale
        if self.feasible(kp, k):
            lo, hi = k, 2.0 * k
            while self.feasible(kp, hi):
                lo, hi = hi, 2.0 * hi
                if hi > 1e12 * scale:
                    raise ValueError("the Ms constraint does not bound Ki for this plant set")
        else:
            hi, lo = k, 0.5 * k
            while not self.feasible(kp, lo):
                hi, lo = lo, 0.5 * lo
                if lo < 1e-12 * scale:
                    return 0.0
        while hi - lo > rtol * hi:
            mid = 0.5 * (lo + hi)
            if self.feasible(kp, mid):
                lo = mid
            else:
                hi = mid
        return lo


def _refined_worst(plants: list[control.LTI], kp: float, ki: float, Mt: bool) -> tuple[float, ...]:
    """Independent check: refined Ms (and Mt) and stability via python-control."""
    C = control.tf([kp, ki], [1.0, 0.0]) if ki else control.tf([kp], [1.0])
    ms_w, mt_w = 0.0, 0.0
    for p in plants:
        L = control.series(C, p)
        poles = np.asarray(control.poles(control.feedback(L, 1)), dtype=complex)
        if poles.size and np.any(poles.real >= 0.0):
            return math.inf, math.inf
        w = frequency_grid(p, L)
        ms_w = max(ms_w, max_sensitivity(L, w)[0])
        if Mt:
            mt_w = max(mt_w, max_complementary_sensitivity(L, w)[0])
    return ms_w, mt_w


def tune_migo(
    plants: Sequence[control.LTI] | control.LTI,
    Ms_max: float = 1.4,
    *,
    Mt_max: float | None = None,
    omega: np.ndarray | None = None,
    points_per_decade: int = 300,
    n_kp: int = 31,
    rtol: float = 1e-6,
) -> PIDesign:
    """Robust MIGO PI design: maximise ``Ki`` s.t. ``Ms <= Ms_max`` on every plant.

    Parameters
    ----------
    plants : control.LTI or sequence of control.LTI
        Asymptotically stable SISO plants with positive DC gain (e.g. the
        linearisations on an operating grid).  One gain set is designed for
        all of them.
    Ms_max : float, optional
        Bound on the maximum sensitivity ``max|1/(1 + L)|`` (default 1.4,
        i.e. a distance >= 0.71 of the Nyquist curve from -1), must be > 1.
    Mt_max : float, optional
        Optional additional bound on ``max|T|`` (> 1).  The original MIGO uses
        a combined Ms/Mt circle; here the constraints are applied separately.
    omega : array_like, optional
        Common frequency grid [rad/s]; default a per-plant
        :func:`~iehec_ocp.analysis.frequency.frequency_grid`
        (``points_per_decade``, with all poles and damped frequencies).
    points_per_decade : int, optional
        Density of the default grid (300, i.e. 0.77 % spacing).
    n_kp : int, optional
        Number of points of the coarse ``Kp`` scan (>= 5).
    rtol : float, optional
        Relative tolerance of the ``Ki`` bisection.

    Returns
    -------
    PIDesign
        ``method="MIGO"``; :attr:`PIDesign.metrics` holds the
        :class:`LoopMetrics` of every plant; ``info`` the bound, ``Kp_max``,
        the index of the active (worst) plant and the verified worst Ms.

    Raises
    ------
    ValueError
        Bad arguments, unstable / negative-gain plants, or an unbounded problem.
    RuntimeError
        If the final independent verification cannot be satisfied.

    Notes
    -----
    Algorithm.  For fixed ``Kp`` the admissible set in ``Ki`` (all closed
    loops stable - eigenvalues of the closed loop's state matrix - and
    grid ``Ms <= Ms_max`` for every plant) is an interval ``[0, Ki_max(Kp)]``;
    its end is found by geometric expansion and bisection.  ``Kp`` ranges over
    ``[0, Kp_max]`` where ``Kp_max`` is the largest admissible P gain (also by
    bisection).  ``Ki_max(Kp)`` is scanned on ``n_kp`` equidistant points and
    the best bracket is refined with a bounded Brent search.  Finally the
    gains are verified independently with python-control closed-loop poles
    and the refined ``Ms`` of :func:`~iehec_ocp.analysis.frequency.max_sensitivity`;
    if a grid-missed peak violates the bound, ``Ki`` is reduced until it holds.

    ``Kp`` is restricted to ``>= 0``.  For lightly damped plants (zeta ~ 0.05)
    the optimum is typically ``Kp = 0`` (pure integral control): proportional
    gain only lifts the resonance peak towards the Ms circle.
    """
    ms_max = float(Ms_max)
    if not (math.isfinite(ms_max) and ms_max > 1.0):
        raise ValueError(f"Ms_max must be finite and > 1, got {Ms_max!r}")
    mt_max = None
    if Mt_max is not None:
        mt_max = float(Mt_max)
        if not (math.isfinite(mt_max) and mt_max > 1.0):
            raise ValueError(f"Mt_max must be finite and > 1 (or None), got {Mt_max!r}")
    if int(n_kp) < 5:
        raise ValueError(f"n_kp must be >= 5, got {n_kp}")
    rtol = _check_positive("rtol", rtol)
    plist = _plant_list(plants)
    if omega is not None:
        omega = np.unique(np.asarray(omega, dtype=float))
        if omega.ndim != 1 or omega.size < 3 or np.any(omega <= 0):
            raise ValueError("omega must be a 1-D array of >= 3 positive frequencies [rad/s]")
    prob = _LoopSet(plist, ms_max, mt_max, omega, int(points_per_decade))

    kp_hi = prob.kp_max()
    kps = np.linspace(0.0, kp_hi, int(n_kp))
    kis = np.zeros_like(kps)
    guess = None
    for i, kp in enumerate(kps):
        kis[i] = prob.ki_max(float(kp), rtol, guess)
        guess = kis[i] if kis[i] > 0 else guess
    i_best = int(np.argmax(kis))
    lo_b, hi_b = kps[max(i_best - 1, 0)], kps[min(i_best + 1, kps.size - 1)]
    best_kp, best_ki = float(kps[i_best]), float(kis[i_best])
    if hi_b > lo_b:
        res = minimize_scalar(
            lambda kp: -prob.ki_max(float(kp), rtol, best_ki),
            bounds=(lo_b, hi_b),
            method="bounded",
            options={"xatol": 1e-6 * max(kp_hi, 1e-300)},
        )
        if -res.fun > best_ki:
            best_kp, best_ki = float(res.x), float(-res.fun)
    if best_ki <= 0.0:
        raise ValueError("no PI gains with Ki > 0 satisfy the constraints for all plants")

    # independent verification with refined peaks and python-control poles
    ki = best_ki
    for _ in range(500):
        ms_v, mt_v = _refined_worst(plist, best_kp, ki, mt_max is not None)
        if ms_v <= ms_max * (1.0 + 1e-9) and (mt_max is None or mt_v <= mt_max * (1 + 1e-9)):
            break
        excess = (ms_v - ms_max) / ms_max if math.isfinite(ms_v) else 0.05
        if mt_max is not None and math.isfinite(mt_v):
            excess = max(excess, (mt_v - mt_max) / mt_max)
        ki *= 1.0 - min(max(excess, 1e-4), 0.05)
    else:  # pragma: no cover - defensive
        raise RuntimeError("MIGO result could not be verified against the refined Ms")
    info = {
        "Ms_max": ms_max,
        "Mt_max": mt_max,
        "Kp_max": kp_hi,
        "n_plants": len(plist),
        "grid_Ki": best_ki,
        "n_evaluations": prob.n_eval,
        "Kp_scan": tuple(float(v) for v in kps),
        "Ki_scan": tuple(float(v) for v in kis),
    }
    gains = PIDesign(best_kp, ki, "MIGO", info=info)
    metrics = tuple(loop_metrics(p, gains) for p in plist)
    worst = int(np.argmax([m.Ms for m in metrics]))
    info.update(active_plant=worst, Ms_verified=metrics[worst].Ms)
    return PIDesign(best_kp, ki, "MIGO", None, metrics, info)


def tune_migo_schedule(
    plants: Mapping[Hashable, control.LTI], Ms_max: float = 1.4, **kwargs: Any
) -> dict[Hashable, PIDesign]:
    """MIGO gains per operating point (gain scheduling table).

    Parameters
    ----------
    plants : Mapping
        ``{key: plant}``, e.g. keyed by (load, boom angle) tuples.
    Ms_max : float, optional
        Ms bound applied to each point separately.
    **kwargs
        Passed to :func:`tune_migo`.

    Returns
    -------
    dict
        ``{key: PIDesign}`` in the order of ``plants``; each has the metrics
        of its own plant and ``info["key"]``.
    """
    if not isinstance(plants, Mapping) or not plants:
        raise ValueError("plants must be a non-empty mapping {key: control.LTI}")
    out: dict[Hashable, PIDesign] = {}
    for key, p in plants.items():
        g = tune_migo([p], Ms_max, **kwargs)
        out[key] = PIDesign(g.Kp, g.Ki, g.method, g.crossover, g.metrics, {**g.info, "key": key})
    return out


# SIMC lives in its own module; re-exported here for the tuning API.
from iehec_ocp.tuning.simc import FOPTDFit, fit_foptd, tune_simc  # noqa: E402

