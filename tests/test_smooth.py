"""Regularised helpers: the orifice root is exact above dp_lin, C1, monotone."""

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.model.smooth import logistic, signed_sqrt, smooth_clamp01, smooth_saturate, softplus

DP_LIN = 0.5e5


def _fn(expr_of):
    z = ca.SX.sym("z")
    e = expr_of(z)
    return ca.Function("f", [z], [e]), ca.Function("df", [z], [ca.jacobian(e, z)])


def test_signed_sqrt_exact_above_transition_and_odd():
    f, _ = _fn(lambda z: signed_sqrt(z, DP_LIN))
    for dp in (DP_LIN, 3e5, 35e5, 250e5):
        assert float(f(dp)) == pytest.approx(np.sqrt(dp), rel=1e-12)
        assert float(f(-dp)) == pytest.approx(-np.sqrt(dp), rel=1e-12)


def test_signed_sqrt_is_c1_and_monotone_through_zero():
    f, df = _fn(lambda z: signed_sqrt(z, DP_LIN))
    # slope continuous at the transition
    eps = 1e-3
    assert float(df(DP_LIN * (1 - eps))) == pytest.approx(float(df(DP_LIN * (1 + eps))), rel=1e-2)
    assert float(df(DP_LIN)) == pytest.approx(0.5 / np.sqrt(DP_LIN), rel=1e-2)
    grid = np.linspace(-3 * DP_LIN, 3 * DP_LIN, 2001)
    slopes = np.array([float(df(g)) for g in grid])
    assert np.all(np.isfinite(slopes)) and np.all(slopes > 0)
    assert float(df(0.0)) == pytest.approx(1.25 / np.sqrt(DP_LIN))


def test_softplus_logistic_and_saturation():
    f, df = _fn(lambda z: softplus(z, 0.1))
    assert float(f(5.0)) == pytest.approx(5.0, abs=1e-12)
    assert float(f(-5.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(df(0.0)) == pytest.approx(0.5)
    assert float(f(1e6)) == pytest.approx(1e6)  # no overflow
    g, dg = _fn(lambda z: logistic(z, 1e-4))
    assert np.isfinite(float(dg(0.5))) and float(g(0.5)) == pytest.approx(1.0)
    h, _ = _fn(lambda z: smooth_saturate(z, 10.0, 0.1))
    assert float(h(3.0)) == pytest.approx(3.0, abs=1e-9)
    assert float(h(100.0)) == pytest.approx(10.0, abs=1e-9)
    assert float(h(-100.0)) == pytest.approx(-10.0, abs=1e-9)
    c, _ = _fn(lambda z: smooth_clamp01(z, 0.02))
    assert float(c(-1.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(c(2.0)) == pytest.approx(1.0, abs=1e-12)
    assert float(c(0.5)) == pytest.approx(0.5, abs=1e-6)
