"""Bode and Nyquist figures of SISO systems and loops (matplotlib, headless).

The figures are :class:`matplotlib.figure.Figure` objects that are not
registered with pyplot, so everything works headless (Agg) and nothing is
shown; the frequency grids come from :mod:`iehec_ocp.analysis.frequency`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import control
import numpy as np
from matplotlib.figure import Figure

from iehec_ocp.analysis.checks import as_siso
from iehec_ocp.analysis.frequency import frequency_grid

__all__ = ["bode_figure", "nyquist_figure"]


def bode_figure(
    systems: Mapping[str, control.LTI] | control.LTI,
    omega: np.ndarray | None = None,
    *,
    hz: bool = True,
    db: bool = True,
    title: str | None = None,
    figsize: tuple[float, float] = (7.0, 5.5),
) -> Figure:
    """Bode diagram of one or several labelled SISO systems (headless).

    Parameters
    ----------
    systems : dict of str to control.LTI, or control.LTI
        Systems to overlay, keyed by legend label.  A single system is
        labelled ``"sys"``.
    omega : array_like, optional
        Angular frequencies [rad/s]; default a common :func:`~iehec_ocp.analysis.frequency.frequency_grid`
        (100 points per decade) of all systems.  Always given in rad/s,
        independent of ``hz``.
    hz : bool, optional
        If True (default) the frequency axis is in Hz, else in rad/s.
    db : bool, optional
        Magnitude in dB (default) or as an absolute ratio [-] on a log axis.
    title : str, optional
        Figure title (default ``"Bode diagram"``).
    figsize : tuple of float, optional
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
        Figure with two axes (magnitude, phase [deg]); not registered with
        pyplot, save it with ``fig.savefig``.
    """
    if isinstance(systems, control.LTI):
        systems = {"sys": systems}
    if not isinstance(systems, Mapping) or not systems:
        raise ValueError("systems must be a non-empty dict {label: control.LTI} or one LTI")
    syss = {str(k): as_siso(v, f"systems[{k!r}]") for k, v in systems.items()}
    if omega is None:
        omega = frequency_grid(*syss.values(), points_per_decade=100, decades_beyond=1.0)
    omega = np.asarray(omega, dtype=float)
    if omega.ndim != 1 or omega.size < 3 or np.any(omega <= 0):
        # python-control treats a 2-element list as omega_limits; insist on a grid
        raise ValueError("omega must be a 1-D array of at least 3 positive frequencies [rad/s]")
    fig = Figure(figsize=figsize, layout="constrained")
    axs = fig.subplots(2, 1, sharex=True, squeeze=False)
    for label, sys in syss.items():
        control.bode_plot(
            sys, omega, ax=axs, Hz=hz, dB=db, deg=True, label=label, title=title or "Bode diagram"
        )
    unit = "Hz" if hz else "rad/s"
    axs[0, 0].set_ylabel("Magnitude [dB]" if db else "Magnitude [-]")
    axs[1, 0].set_ylabel("Phase [deg]")
    axs[1, 0].set_xlabel(f"Frequency [{unit}]")
    axs[0, 0].legend(loc="best", fontsize="small")
    fig.suptitle(title or "Bode diagram")
    return fig


def nyquist_figure(
    L: control.LTI,
    Ms_circle: float | Sequence[float] | None = 1.4,
    *,
    omega: np.ndarray | None = None,
    label: str = "L(jω)",
    title: str | None = None,
    xlim: tuple[float, float] | None = None,
    ylim: tuple[float, float] | None = None,
    figsize: tuple[float, float] = (6.0, 5.5),
) -> Figure:
    """Nyquist diagram of a loop transfer function with Ms circles (headless).

    Parameters
    ----------
    L : control.LTI
        SISO loop transfer function ``G C``.
    Ms_circle : float or sequence of float or None, optional
        Draw the circle(s) ``|1 + L| = 1/Ms`` (centre -1, radius ``1/Ms``):
        the loop satisfies ``max|S| <= Ms`` iff the curve stays outside.
        Default 1.4; ``None`` draws none.
    omega : array_like, optional
        Angular frequencies [rad/s]; default chosen by python-control.
    label : str, optional
        Legend label of the curve.
    title : str, optional
        Figure title (default ``"Nyquist diagram"``).
    xlim, ylim : tuple of float, optional
        Axis limits (real / imaginary part), e.g. to zoom on -1.
    figsize : tuple of float, optional
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
        Figure with one axes (real part [-], imaginary part [-]).
    """
    L = as_siso(L, "L")
    circles = None
    if Ms_circle is not None:
        circles = np.atleast_1d(np.asarray(Ms_circle, dtype=float)).tolist()
        if any((not np.isfinite(m)) or m <= 1.0 for m in circles):
            raise ValueError(f"Ms_circle values must be finite and > 1, got {Ms_circle}")
    if omega is not None:
        omega = np.asarray(omega, dtype=float)
        if omega.ndim != 1 or omega.size < 3 or np.any(omega <= 0):
            raise ValueError("omega must be a 1-D array of at least 3 positive frequencies")
    fig = Figure(figsize=figsize, layout="constrained")
    ax = fig.subplots()
    control.nyquist_plot(L, omega, ax=ax, ms_circles=circles, label=label, title=title)
    ax.set_xlabel("Re L(jω) [-]")
    ax.set_ylabel("Im L(jω) [-]")
    ax.set_title(title or "Nyquist diagram")
    if xlim is not None:
        ax.set_xlim(*xlim)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.legend(loc="best", fontsize="small")
    return fig
