"""Tests for the PI design methods in iehec_ocp.tuning and the FOPTD fit (checked independently with numpy)."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from iehec_ocp.analysis.foptd import FOPTDFit, fit_foptd
from iehec_ocp.analysis.frequency import LoopMetrics, loop_metrics
from iehec_ocp.control.gains import PIGains
from iehec_ocp.tuning.migo import tune_migo, tune_migo_schedule
from iehec_ocp.tuning.phase_margin import pi_at_crossover, tune_phase_margin
from iehec_ocp.tuning.pi_design import PIDesign
from iehec_ocp.tuning.simc import tune_simc

from .test_frequency import pump_cylinder_si

TAU = 0.032
K_PLANT = 2.0e-4  # (m/s) per (rad/s): piston velocity per pump speed, order of magnitude


def hydraulic(f_hz: float, zeta: float, K: float = K_PLANT, tau: float = TAU):
    """(num, den) of K/((tau s+1)(s^2/wh^2 + 2 zeta s/wh + 1))."""
    wh = 2 * np.pi * f_hz
    return np.array([K]), np.polymul([tau, 1.0], [1 / wh**2, 2 * zeta / wh, 1.0])


def as_tf(nd) -> control.TransferFunction:
    return control.tf(list(nd[0]), list(nd[1]))


def L_np(nd, kp: float, ki: float, w: np.ndarray) -> np.ndarray:
    """Loop response with numpy polynomials only (independent of python-control)."""
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(nd[0], s) / np.polyval(nd[1], s) * (kp + ki / s)


def stable_np(nd, kp: float, ki: float) -> bool:
    char = np.polyadd(np.polymul([1.0, 0.0], nd[1]), np.polymul([kp, ki], nd[0]))
    return bool(np.all(np.roots(char).real < 0))


W_DENSE = np.logspace(-1, 4, 200_001)


def ms_np(nd, kp: float, ki: float, w: np.ndarray = W_DENSE) -> float:
    return float(np.max(1.0 / np.abs(1.0 + L_np(nd, kp, ki, w))))


def crossovers_np(nd, kp, ki, w=W_DENSE):
    """All gain-crossover PMs [deg] and all |GM| [dB] on a dense grid (numpy)."""
    lv = L_np(nd, kp, ki, w)
    mag = np.abs(lv)
    i = np.flatnonzero(np.diff(np.sign(mag - 1.0)))
    pms = [180.0 + np.degrees(np.angle(lv[k])) for k in i]
    pms = [((p + 180.0) % 360.0) - 180.0 for p in pms]
    ph = np.unwrap(np.angle(lv))
    j = np.flatnonzero(np.diff(np.floor((ph + np.pi) / (2 * np.pi))))
    gms_db = [abs(20 * np.log10(mag[k])) for k in j]
    return pms, gms_db


PLANTS = {(f, z): hydraulic(f, z) for f in (5.0, 10.0, 15.0) for z in (0.05, 0.1, 0.3)}


# ---------------------------------------------------------------------------
# PIDesign
# ---------------------------------------------------------------------------
def test_pigains_controller_and_design() -> None:
    g = PIGains(2.0, 0.5)
    C = g.controller()
    assert isinstance(C, control.TransferFunction)
    w = np.array([0.3, 1.0, 7.0])
    assert C(1j * w) == pytest.approx(2.0 + 0.5 / (1j * w))
    assert g.integral_time == pytest.approx(4.0)
    p = PIGains(3.0, 0.0)
    assert p.integral_time == np.inf
    assert control.poles(p.controller()).size == 0
    assert PIGains(np.float64(2.0), np.int64(1)).ki == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.kp = 1.0  # type: ignore[misc]
    for bad in (np.nan, -1.0, "x", True):
        with pytest.raises(ValueError, match="kp"):
            PIGains(bad, 1.0)  # type: ignore[arg-type]
    d = PIDesign(g, "manual")
    assert hash(d) == hash(PIDesign(PIGains(2.0, 0.5), "manual", info={"a": 1}))
    with pytest.raises(ValueError, match="PIGains"):
        PIDesign((2.0, 0.5))  # type: ignore[arg-type]
    m = d.evaluate_on([as_tf(PLANTS[(10.0, 0.1)])]).metrics
    assert len(m) == 1 and isinstance(m[0], LoopMetrics)
    assert m[0] == loop_metrics(as_tf(PLANTS[(10.0, 0.1)]), C)


# ---------------------------------------------------------------------------
# phase margin design
# ---------------------------------------------------------------------------
PM_FEASIBLE = [(10.0, 0.1), (10.0, 0.3), (15.0, 0.05), (15.0, 0.1), (15.0, 0.3)]


@pytest.mark.parametrize("key", PM_FEASIBLE)
def test_phase_margin_design_independent(key) -> None:
    nd = PLANTS[key]
    g = tune_phase_margin(as_tf(nd), 60.0)
    assert g.method == "phase_margin" and g.gains.kp > 0 and g.gains.ki > 0
    wc = g.crossover
    lc = L_np(nd, g.gains.kp, g.gains.ki, np.array([wc]))[0]
    assert abs(lc) == pytest.approx(1.0, abs=1e-9)
    assert np.degrees(np.angle(lc)) == pytest.approx(-120.0, abs=0.5)
    assert np.degrees(np.angle(lc)) == pytest.approx(-120.0, abs=1e-6)
    # the whole loop: stable, every crossover has PM >= 60, |GM| >= 6 dB, PI lag >= 10 deg
    assert stable_np(nd, g.gains.kp, g.gains.ki)
    pms, gms = crossovers_np(nd, g.gains.kp, g.gains.ki)
    assert min(pms) >= 60.0 - 0.5
    assert min(gms) >= 6.0 - 1e-3
    assert np.degrees(np.arctan(g.gains.ki / (g.gains.kp * wc))) >= 10.0 - 1e-6
    assert g.metrics[0].phase_margin_deg == pytest.approx(60.0, abs=1e-6)
    assert g.metrics[0].stable
    # "highest": 2 % above the chosen crossover one of the requirements fails
    wc2 = 1.02 * wc
    kp2, ki2 = pi_at_crossover(as_tf(nd), wc2, 60.0)
    pms2, gms2 = crossovers_np(nd, kp2, ki2)
    lag2 = np.degrees(np.arctan2(ki2, kp2 * wc2))
    fails = (
        kp2 <= 0
        or ki2 <= 0
        or lag2 < 10.0
        or not stable_np(nd, kp2, ki2)
        or min(pms2) < 60.0 - 1e-3
        or min(gms2) < 6.0
    )
    assert fails


def test_phase_margin_given_crossover_and_state_space() -> None:
    nd = PLANTS[(10.0, 0.3)]
    G = control.ss(as_tf(nd))
    g = tune_phase_margin(G, 45.0, crossover=30.0)
    lc = L_np(nd, g.gains.kp, g.gains.ki, np.array([30.0]))[0]
    assert abs(lc) == pytest.approx(1.0, rel=1e-9)
    assert np.degrees(np.angle(lc)) == pytest.approx(-135.0, abs=1e-6)
    assert g.crossover == 30.0
    with pytest.raises(ValueError, match="cannot give PM"):
        tune_phase_margin(G, 60.0, crossover=1.0)  # plant phase ~ -2 deg: needs a PD
    with pytest.raises(ValueError, match="phase_margin_deg"):
        tune_phase_margin(G, 190.0)
    with pytest.raises(ValueError, match="crossover"):
        tune_phase_margin(G, 60.0, crossover=-1.0)


def test_phase_margin_infeasible_for_low_lightly_damped_resonance() -> None:
    # PM = 60 deg exactly needs >= 30 deg plant lag at wc, which for a 5 Hz resonance
    # lies on the resonance itself: every candidate is unstable or re-crosses 0 dB
    with pytest.raises(ValueError, match="no crossover"):
        tune_phase_margin(as_tf(PLANTS[(5.0, 0.05)]), 60.0, min_gain_margin_db=None)
    # better damped: feasible, but only with a gain margin below 6 dB
    G = as_tf(PLANTS[(5.0, 0.3)])
    with pytest.raises(ValueError, match="GM"):
        tune_phase_margin(G, 60.0)
    g = tune_phase_margin(G, 60.0, min_gain_margin_db=None)
    nd = PLANTS[(5.0, 0.3)]
    lc = L_np(nd, g.gains.kp, g.gains.ki, np.array([g.crossover]))[0]
    assert abs(lc) == pytest.approx(1.0, abs=1e-9)
    assert 180 + np.degrees(np.angle(lc)) == pytest.approx(60.0, abs=1e-6)
    assert stable_np(nd, g.gains.kp, g.gains.ki) and min(crossovers_np(nd, g.gains.kp, g.gains.ki)[0]) >= 59.5
    assert 0.0 < g.metrics[0].gain_margin_db < 6.0


def test_phase_margin_without_gain_margin_requirement_is_higher() -> None:
    G = as_tf(PLANTS[(10.0, 0.1)])
    g6 = tune_phase_margin(G, 60.0)
    g0 = tune_phase_margin(G, 60.0, min_gain_margin_db=None)
    assert g0.crossover > g6.crossover
    assert g0.metrics[0].stable
    assert g0.metrics[0].phase_margin_deg == pytest.approx(60.0, abs=1e-3)


# ---------------------------------------------------------------------------
# MIGO
# ---------------------------------------------------------------------------
def brute_force_ki(nds, Ms_max, kp_grid, ki_grid, w) -> float:
    """Largest Ki on a (Kp, Ki) grid with stable loops and Ms <= Ms_max for all plants."""
    best = 0.0
    resp = [np.polyval(nd[0], 1j * w) / np.polyval(nd[1], 1j * w) for nd in nds]
    for kp in kp_grid:
        c = kp + ki_grid[:, None] / (1j * w[None, :])
        ok = np.ones(ki_grid.size, dtype=bool)
        for g in resp:
            ok &= np.max(1.0 / np.abs(1.0 + c * g[None, :]), axis=1) <= Ms_max
        for k in np.flatnonzero(ok)[::-1]:
            if ki_grid[k] <= best:
                break
            if all(stable_np(nd, kp, ki_grid[k]) for nd in nds):
                best = float(ki_grid[k])
                break
    return best


@pytest.mark.parametrize(
    "keys",
    [
        [(5.0, 0.05), (5.0, 0.3), (10.0, 0.1), (15.0, 0.05), (15.0, 0.3)],  # robust set
        [(10.0, 0.3)],  # single well damped plant: interior optimum Kp > 0
        [(15.0, 0.3), (10.0, 0.3)],
    ],
)
def test_migo_constraint_and_optimality(keys) -> None:
    nds = [PLANTS[k] for k in keys]
    g = tune_migo([as_tf(nd) for nd in nds], Ms_max=1.4)
    assert g.method == "MIGO" and g.gains.ki > 0 and g.gains.kp >= 0
    # independent check of the returned gains on every plant
    for nd in nds:
        assert stable_np(nd, g.gains.kp, g.gains.ki)
        assert ms_np(nd, g.gains.kp, g.gains.ki) <= 1.4 + 1e-3
    assert len(g.metrics) == len(nds)
    assert max(m.Ms for m in g.metrics) <= 1.4 + 1e-6
    assert all(m.stable for m in g.metrics)
    # the constraint is active (otherwise Ki could be larger)
    assert max(ms_np(nd, g.gains.kp, g.gains.ki) for nd in nds) == pytest.approx(1.4, abs=2e-3)
    # coarse brute force over (Kp, Ki) with the same constraint
    kp_grid = np.linspace(0.0, 1.2 * g.info["Kp_max"], 41)
    ki_grid = np.linspace(0.0, 2.0 * g.gains.ki, 101)
    w = np.logspace(-1, 4, 6000)
    ki_bf = brute_force_ki(nds, 1.4, kp_grid, ki_grid, w)
    assert ki_bf > 0
    assert g.gains.ki >= 0.97 * ki_bf
    assert g.gains.ki <= 1.03 * ki_bf  # and the brute force is not far above (sanity)


def test_migo_robust_is_conservative_and_schedule() -> None:
    keys = [(5.0, 0.3), (10.0, 0.3), (15.0, 0.1)]
    plants = {k: as_tf(PLANTS[k]) for k in keys}
    sched = tune_migo_schedule(plants, Ms_max=1.4)
    assert list(sched) == keys
    robust = tune_migo(list(plants.values()), Ms_max=1.4)
    for k, g in sched.items():
        assert g.info["key"] == k
        assert ms_np(PLANTS[k], g.gains.kp, g.gains.ki) <= 1.4 + 1e-3
        assert robust.gains.ki <= g.gains.ki * (1 + 1e-4)
    # a looser bound allows a larger integral gain
    loose = tune_migo([plants[(10.0, 0.3)]], Ms_max=2.0)
    assert loose.gains.ki > sched[(10.0, 0.3)].gains.ki


def test_migo_mt_bound_and_state_space() -> None:
    G = control.ss(as_tf(PLANTS[(10.0, 0.3)]))
    g = tune_migo(G, Ms_max=1.4, Mt_max=1.1)
    nd = PLANTS[(10.0, 0.3)]
    lv = L_np(nd, g.gains.kp, g.gains.ki, W_DENSE)
    assert np.max(np.abs(lv / (1 + lv))) <= 1.1 + 1e-3
    assert ms_np(nd, g.gains.kp, g.gains.ki) <= 1.4 + 1e-3


def test_migo_on_a_plant_in_si_units() -> None:
    """MIGO must not depend on the state coordinates (regression: the crane grid found no Ki > 0).

    python-control's state-space -> transfer-function conversion (SLICOT TB04AD with slycot) returns
    0/1 for this realisation, so a stability test on the characteristic polynomial called every
    closed loop unstable.
    """
    G, H = pump_cylinder_si()
    np.testing.assert_allclose(np.ravel(G(1j * W_DENSE[::1000])), np.ravel(H(1j * W_DENSE[::1000])), rtol=1e-6)
    g_ss, g_tf = tune_migo(G), tune_migo(H)
    assert g_ss.gains.ki > 0
    assert g_ss.gains.kp == pytest.approx(g_tf.gains.kp, rel=1e-4, abs=1e-6 * g_tf.gains.ki)
    assert g_ss.gains.ki == pytest.approx(g_tf.gains.ki, rel=1e-4)
    assert g_ss.metrics[0].Ms == pytest.approx(1.4, abs=2e-3)


def test_migo_errors() -> None:
    G = as_tf(PLANTS[(10.0, 0.1)])
    with pytest.raises(ValueError, match="Ms_max"):
        tune_migo([G], Ms_max=1.0)
    with pytest.raises(ValueError, match="not asymptotically stable"):
        tune_migo([G, control.tf([1.0], [1.0, -1.0])])
    with pytest.raises(ValueError, match="positive"):
        tune_migo([-G])
    with pytest.raises(ValueError, match="unbounded"):
        tune_migo([control.tf([1.0], [0.1, 1.0])])
    with pytest.raises(ValueError, match="non-empty"):
        tune_migo([])
    with pytest.raises(ValueError, match="mapping"):
        tune_migo_schedule([G])  # type: ignore[arg-type]


# ---------------------------------------------------------------------------
# SIMC and FOPTD
# ---------------------------------------------------------------------------
def test_simc_hand_computed() -> None:
    # K=2, T=10 s, theta=1 s, tau_c = theta = 1: Kc = 10/(2*2) = 2.5, Ti = min(10, 8) = 8
    g = tune_simc(2.0, 10.0, 1.0)
    assert g.gains.kp == pytest.approx(2.5)
    assert g.gains.integral_time == pytest.approx(8.0)
    assert g.gains.ki == pytest.approx(0.3125)
    assert g.method == "SIMC" and g.info["tau_c"] == 1.0
    # tau_c = 3: Kc = 10/(2*4) = 1.25, Ti = min(10, 16) = 10, Ki = 0.125
    g3 = tune_simc(2.0, 10.0, 1.0, tau_c=3.0)
    assert (g3.gains.kp, g3.gains.integral_time, g3.gains.ki) == pytest.approx((1.25, 10.0, 0.125))
    # lag dominant vs delay dominant: K=0.5, T=1, theta=0.5 -> Kc = 1/(0.5*1) = 2, Ti = 1
    g4 = tune_simc(0.5, 1.0, 0.5)
    assert (g4.gains.kp, g4.gains.integral_time) == pytest.approx((2.0, 1.0))
    # theta = 0 needs tau_c: K=4, T=2, tau_c=0.5 -> Kc = 2/(4*0.5) = 1, Ti = min(2, 2) = 2
    g5 = tune_simc(4.0, 2.0, 0.0, tau_c=0.5)
    assert (g5.gains.kp, g5.gains.integral_time) == pytest.approx((1.0, 2.0))
    with pytest.raises(ValueError, match="K must be finite and > 0"):
        tune_simc(-4.0, 2.0, 0.0, tau_c=0.5)  # reverse acting: flip the plant's sign
    with pytest.raises(ValueError, match="tau_c must be given"):
        tune_simc(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="T must be finite and > 0"):
        tune_simc(1.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="K must be finite and > 0"):
        tune_simc(0.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="theta"):
        tune_simc(1.0, 1.0, -0.1)


def test_fit_foptd_exact_data_and_two_point() -> None:
    K, T, L = 3.0, 0.5, 0.2
    t = np.linspace(0.0, 6.0, 3001)
    y = 1.5 + 0.1 * K * np.where(t > L, 1 - np.exp(-(t - L) / T), 0.0)  # offset, step 0.1
    fit = fit_foptd(t, y, step_size=0.1)
    assert isinstance(fit, FOPTDFit)
    k_, t_, l_ = fit
    assert k_ == pytest.approx(K, rel=1e-3)  # final value of a 12-time-constant record
    assert t_ == pytest.approx(T, rel=5e-3)
    assert l_ == pytest.approx(L, rel=5e-3)
    two = fit_foptd(t, y, step_size=0.1, method="two_point")
    assert two.method == "two_point"
    assert two.T == pytest.approx(T, rel=0.01) and two.L == pytest.approx(L, rel=0.02)
    assert fit.step(np.array([0.1, L + T]))[0] == 0.0


def test_fit_foptd_plant_and_simc_on_it() -> None:
    # overdamped second order 1/((s+1)(0.2 s+1)): half rule gives T ~ 1.1, theta ~ 0.1
    G = control.tf([2.0], np.polymul([1.0, 1.0], [0.2, 1.0]).tolist())
    fit = fit_foptd(G)
    assert fit.K == pytest.approx(2.0, rel=1e-9)
    assert 0.9 < fit.T < 1.3 and 0.02 < fit.L < 0.25
    assert fit.rms_error < 0.02
    g = tune_simc(*fit, plant=G)
    assert g.metrics[0].stable and 1.2 < g.metrics[0].Ms < 2.0
    # oscillatory hydraulic plant: fit follows the mean rise, ringing -> residual
    H = as_tf(PLANTS[(10.0, 0.1)])
    fh = fit_foptd(control.ss(H))
    assert fh.K == pytest.approx(K_PLANT, rel=1e-9)
    assert fh.T > 0 and fh.L >= 0 and fh.rms_error > 0.01


def test_fit_foptd_errors() -> None:
    with pytest.raises(ValueError, match="integrating or unstable"):
        fit_foptd(control.tf([1.0], [1.0, 0.0]))
    t = np.linspace(0, 1, 100)
    with pytest.raises(ValueError, match="not settled"):
        fit_foptd(t, t)  # ramp
    with pytest.raises(ValueError, match="y is required"):
        fit_foptd(t)
    with pytest.raises(ValueError, match="equal length"):
        fit_foptd(t, t[:-1])
    with pytest.raises(ValueError, match="method"):
        fit_foptd(control.tf([1.0], [1.0, 1.0]), method="bogus")  # type: ignore[arg-type]
