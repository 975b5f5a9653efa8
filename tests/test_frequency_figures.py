"""Tests for iehec_ocp.apps.frequency_figures (headless Bode and Nyquist figures)."""

from __future__ import annotations

import control
import pytest
from matplotlib import _pylab_helpers
from matplotlib.figure import Figure

from iehec_ocp.apps.frequency_figures import bode_figure, nyquist_figure

from .test_frequency import hydraulic_tf


def _no_pyplot_figures() -> bool:
    return _pylab_helpers.Gcf.get_num_fig_managers() == 0


def test_bode_figure_headless(tmp_path) -> None:
    num, den = hydraulic_tf(2e-4, 10.0, 0.1)
    G = control.tf(num, den)
    L = G * control.tf([50.0, 8e4], [1.0, 0.0])
    fig = bode_figure({"plant G": G, "loop L": control.ss(L)}, title="test")
    assert isinstance(fig, Figure)
    ax_mag, ax_ph = fig.axes[:2]
    assert ax_ph.get_xlabel() == "Frequency [Hz]"
    assert ax_mag.get_ylabel() == "Magnitude [dB]"
    assert ax_ph.get_ylabel() == "Phase [deg]"
    labels = [t.get_text() for t in ax_mag.get_legend().get_texts()]
    assert labels == ["plant G", "loop L"]
    fig2 = bode_figure(G, hz=False, db=False)
    assert fig2.axes[1].get_xlabel() == "Frequency [rad/s]"
    assert fig2.axes[0].get_ylabel() == "Magnitude [-]"
    fig.savefig(tmp_path / "bode.png")
    assert (tmp_path / "bode.png").stat().st_size > 1000
    assert _no_pyplot_figures()
    with pytest.raises(ValueError, match="non-empty"):
        bode_figure({})


def test_nyquist_figure_headless(tmp_path) -> None:
    num, den = hydraulic_tf(2e-4, 10.0, 0.1)
    L = control.tf(num, den) * control.tf([50.0, 8e4], [1.0, 0.0])
    fig = nyquist_figure(L, Ms_circle=[1.4, 2.0], xlim=(-3, 1), ylim=(-2, 2))
    ax = fig.axes[0]
    assert "Re" in ax.get_xlabel() and "Im" in ax.get_ylabel()
    assert ax.get_xlim() == (-3, 1)
    fig.savefig(tmp_path / "nyq.png")
    assert _no_pyplot_figures()
    nyquist_figure(L, Ms_circle=None)
    with pytest.raises(ValueError, match="Ms_circle"):
        nyquist_figure(L, Ms_circle=0.9)
