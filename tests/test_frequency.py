"""Tests for iehec_ocp.analysis.frequency (independent numpy checks)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from iehec_ocp.analysis.checks import as_siso, equilibrate
from iehec_ocp.analysis.frequency import (
    LoopMetrics,
    dominant_resonance,
    evaluate,
    frequency_grid,
    loop_metrics,
    max_complementary_sensitivity,
    max_sensitivity,
)

TAU = 0.032


def hydraulic_tf(K: float, f_hz: float, zeta: float, tau: float = TAU) -> tuple[list, list]:
    """num, den of K/((tau s+1)(s^2/wh^2 + 2 zeta s/wh + 1))."""
    wh = 2 * np.pi * f_hz
    den = np.polymul([tau, 1.0], [1 / wh**2, 2 * zeta / wh, 1.0])
    return [K], list(den)


def np_loop(num, den, kp, ki, w):
    """L(jw) of plant num/den with PI kp + ki/s, evaluated with numpy only."""
    s = 1j * w
    return np.polyval(num, s) / np.polyval(den, s) * (kp + ki / s)


DENSE = np.logspace(-1, 4, 400_001)


@pytest.mark.parametrize("wn", [2 * np.pi * 5, 2 * np.pi * 10, 2 * np.pi * 15, 3.7])
@pytest.mark.parametrize("zeta", [0.05, 0.1, 0.3, 0.7])
def test_dominant_resonance_second_order_exact(wn: float, zeta: float) -> None:
    G = control.tf([2.5 * wn**2], [1.0, 2 * zeta * wn, wn**2])
    for sys in (G, control.ss(G)):
        w_est, z_est = dominant_resonance(sys)
        assert w_est == pytest.approx(wn, rel=1e-6)
        assert z_est == pytest.approx(zeta, rel=1e-6)


def test_dominant_resonance_picks_least_damped_pair() -> None:
    num, den = hydraulic_tf(2e-4, 10.0, 0.08)
    # add a better damped, faster pair and the speed lag
    den2 = np.polymul(den, [1 / 300.0**2, 2 * 0.5 / 300.0, 1.0])
    w_est, z_est = dominant_resonance(control.tf(num, list(den2)))
    assert w_est == pytest.approx(2 * np.pi * 10, rel=1e-6)
    assert z_est == pytest.approx(0.08, rel=1e-6)


def test_dominant_resonance_no_complex_pair() -> None:
    with pytest.raises(ValueError, match="no complex pole pair"):
        dominant_resonance(control.tf([1.0], [0.1, 1.0]))
    with pytest.raises(ValueError, match="LTI"):
        dominant_resonance([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("f_hz", "zeta", "kp", "ki"),
    [(10.0, 0.1, 200.0, 2.0e4), (5.0, 0.05, 0.0, 6.0e3), (15.0, 0.3, 1500.0, 1.3e5)],
)
def test_max_sensitivity_matches_dense_numpy(f_hz, zeta, kp, ki) -> None:
    num, den = hydraulic_tf(2e-4, f_hz, zeta)
    C = control.tf([kp, ki], [1.0, 0.0])
    L = control.tf(num, den) * C
    ms, w_at = max_sensitivity(L)
    S = 1.0 / np.abs(1.0 + np_loop(num, den, kp, ki, DENSE))
    i = int(np.argmax(S))
    ms_np = S[i]
    # refined value is at least the dense value (up to rounding) and very close to it
    assert ms >= ms_np * (1 - 1e-9)
    assert ms == pytest.approx(ms_np, rel=1e-5)
    assert w_at == pytest.approx(DENSE[i], rel=1e-3)
    # same for state space input
    ms_ss, _ = max_sensitivity(control.ss(control.tf(num, den)) * C)
    assert ms_ss == pytest.approx(ms, rel=1e-8)
    mt, _ = max_complementary_sensitivity(L)
    lv = np_loop(num, den, kp, ki, DENSE)
    # sup |T| includes the steady state |T(0)| = 1 (integral action)
    assert mt == pytest.approx(max(np.max(np.abs(lv / (1 + lv))), 1.0), rel=1e-5)


def test_loop_metrics_against_numpy() -> None:
    num, den = hydraulic_tf(2e-4, 10.0, 0.1)
    G = control.tf(num, den)
    kp, ki = 50.0, 8.0e4
    m = loop_metrics(G, control.tf([kp, ki], [1.0, 0.0]))
    assert isinstance(m, LoopMetrics)
    assert m.stable
    char = np.polyadd(np.polymul([1.0, 0.0], den), np.polymul([kp, ki], num))
    assert np.all(np.roots(char).real < 0)
    assert sorted(np.round(np.roots(char), 6), key=lambda z: (z.real, z.imag)) == pytest.approx(
        sorted(np.round(np.array(m.closed_loop_poles), 6), key=lambda z: (z.real, z.imag)),
        rel=1e-5,
    )

    def mag_minus_one(w):
        return np.abs(np_loop(num, den, kp, ki, np.array([w])))[0] - 1.0

    lv = np_loop(num, den, kp, ki, DENSE)
    idx = np.flatnonzero(np.diff(np.sign(np.abs(lv) - 1.0)))
    assert idx.size == 1  # a single gain crossover for this loop
    wgc = brentq(mag_minus_one, DENSE[idx[0]], DENSE[idx[0] + 1], xtol=1e-12)
    pm = 180.0 + np.degrees(np.angle(np_loop(num, den, kp, ki, np.array([wgc]))[0]))
    assert m.gain_crossover == pytest.approx(wgc, rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-5)
    # gain margin at the -180 deg crossing (phase unwrapped from the -90 deg start)
    ph = np.unwrap(np.angle(lv))
    j = np.flatnonzero(np.diff(np.sign(ph + np.pi)))[0]
    wpc = brentq(
        lambda w: np.interp(w, DENSE[j : j + 2], ph[j : j + 2]) + np.pi, DENSE[j], DENSE[j + 1]
    )
    gm_np = 1.0 / np.abs(np_loop(num, den, kp, ki, np.array([wpc]))[0])
    assert m.phase_crossover == pytest.approx(wpc, rel=1e-4)
    assert m.gain_margin == pytest.approx(gm_np, rel=1e-4)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(m.gain_margin))
    ms_np = np.max(1 / np.abs(1 + lv))
    assert m.Ms == pytest.approx(ms_np, rel=1e-5)
    # bandwidth (python-control: exactly -3 dB, not 1/sqrt(2)) with T(0) = 1
    tb = np_loop(num, den, kp, ki, np.array([m.bandwidth]))[0]
    assert abs(tb / (1 + tb)) == pytest.approx(10 ** (-3 / 20), rel=1e-6)
    wb = np.logspace(0, 3, 30001)
    tw = np.abs(np_loop(num, den, kp, ki, wb) / (1 + np_loop(num, den, kp, ki, wb)))
    assert m.bandwidth == pytest.approx(wb[np.argmax(tw < 10 ** (-3 / 20))], rel=1e-3)
    assert m.bandwidth_hz == pytest.approx(m.bandwidth / (2 * np.pi))
    assert m.Mt >= 1.0 - 1e-12  # |T(0)| = 1
    d = m.as_dict()
    assert d["Ms"] == m.Ms and d["stable"] is True


def test_loop_metrics_unstable_and_duck_typing() -> None:
    num, den = hydraulic_tf(2e-4, 10.0, 0.05)
    G = control.ss(control.tf(num, den))
    m = loop_metrics(G, 5.0e3)  # far too much proportional gain
    assert not m.stable
    assert np.isnan(m.bandwidth)

    class Dummy:
        def controller(self):
            return control.tf([10.0, 1.0e3], [1.0, 0.0])

    m1 = loop_metrics(G, Dummy())
    m2 = loop_metrics(G, control.tf([10.0, 1.0e3], [1.0, 0.0]))
    assert m1 == m2


def pump_cylinder_si():
    """Shaft speed reference [rad/s] -> piston velocity [m/s] of a pump and a cylinder with a zero.

    States in SI units: shaft speed [rad/s], chamber pressure [Pa], piston velocity [m/s], a
    output ``v + p Ac / (4 m)`` for a zero at ``-(4 + b/m) = -8`` rad/s (entries of A from 1e-5 to
    1e10), and its (well scaled) transfer function.
    """
    tau, beta, V, Dp, Ac, m, b = 0.032, 1.2e9, 1e-3, 28e-6 / (2 * np.pi), np.pi / 4 * 0.1**2, 500.0, 2000.0
    A = np.array([[-1 / tau, 0.0, 0.0], [beta / V * Dp, 0.0, -beta / V * Ac], [0.0, Ac / m, -b / m]])
    k = beta / V * Dp * Ac / m / tau  # v / omega_ref = k / ((s + 1/tau)(s^2 + b/m s + beta Ac^2/(V m)))
    # p = (m s + b) v / Ac, so v + p Ac / (4 m) = v (s + 8) / 4
    G = control.ss(A, [[1 / tau], [0.0], [0.0]], [[0.0, Ac / (4 * m), 1.0]], 0.0)
    H = control.tf([k / 4, 2 * k], np.polymul([1.0, 1 / tau], [1.0, b / m, beta / V * Ac**2 / m]).tolist())
    return G, H


def test_analysis_does_not_depend_on_state_coordinates() -> None:
    """A plant in SI units: python-control's SLICOT routines need the balanced realisation.

    Unbalanced, TB04AD turns it into the transfer function 0/1 (stability_margins then reports no
    crossover) and TB05AD's frequency response loses digits.
    """
    G, H = pump_cylinder_si()
    w = np.logspace(-1, 4, 200)
    np.testing.assert_allclose(evaluate(G, w), evaluate(H, w), rtol=1e-12)
    Ge = equilibrate(G)
    assert isinstance(Ge, control.StateSpace) and np.abs(Ge.A).max() < 1e-3 * np.abs(G.A).max()
    assert np.abs(control.zeros(Ge)) == pytest.approx([8.0], rel=1e-9)
    C = control.tf([0.0, 139.0], [1.0, 0.0])
    m_ss, m_tf = loop_metrics(G, C), loop_metrics(H, C)
    assert np.isfinite(m_ss.phase_margin_deg) and np.isfinite(m_ss.gain_margin)
    for key, value in m_tf.as_dict().items():
        assert m_ss.as_dict()[key] == pytest.approx(value, rel=1e-7), key
    assert equilibrate(H) is H


def test_frequency_grid_contains_resonance_and_validates() -> None:
    num, den = hydraulic_tf(1.0, 10.0, 0.05)
    G = control.tf(num, den)
    w = frequency_grid(G)
    assert np.all(np.diff(w) > 0)
    wd = np.abs(np.roots(den).imag).max()
    assert np.any(np.isclose(w, wd, rtol=1e-14))
    # two decades beyond the slowest (1/tau = 31.25) and fastest (wh = 62.8) features
    assert w[0] == pytest.approx(31.25 / 100) and w[-1] == pytest.approx(2 * np.pi * 10 * 100)
    with pytest.raises(ValueError, match="points_per_decade"):
        frequency_grid(G, points_per_decade=3)
    with pytest.raises(ValueError, match="omega_limits"):
        frequency_grid(G, omega_limits=(10.0, 1.0))
    assert evaluate(G, [1.0, 2.0]).shape == (2,)


def test_as_siso_errors() -> None:
    mimo = control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="SISO"):
        as_siso(mimo)
    with pytest.raises(ValueError, match="StateSpace or control.TransferFunction"):
        as_siso("G")
    with pytest.raises(ValueError, match="continuous-time"):
        as_siso(control.tf([1.0], [1.0, -0.5], 0.01))
    with pytest.raises(ValueError, match="omega"):
        max_sensitivity(control.tf([1.0], [1.0, 1.0]), omega=[1.0, 2.0])
