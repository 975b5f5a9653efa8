"""Report figures (matplotlib, headless): one style, units on every axis.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot
state), saved as PNG and PDF with :func:`save_figure`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from iehec_ocp.io.files import atomic_path
from iehec_ocp.simulation.simulator import SimulationResult

__all__ = ["STYLE", "new_figure", "save_figure", "thesis_figures", "position_figure", "velocity_figure",
           "power_figure"]

#: rcParams of every report figure.
STYLE = {
    "font.size": 10,
    "axes.labelsize": 10,
    "axes.titlesize": 10,
    "legend.fontsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "lines.linewidth": 1.2,
    "savefig.dpi": 150,
}


def new_figure(nrows: int = 1, ncols: int = 1, *, height: float = 3.0,
               width: float = 6.5, sharex: bool = True):
    """A figure and its axes in the report style.

    Parameters
    ----------
    nrows : int, optional
        Rows of axes.
    ncols : int, optional
        Columns of axes.
    height : float, optional
        Height per row [in].
    width : float, optional
        Figure width [in].
    sharex : bool, optional
        Share the x axis.

    Returns
    -------
    fig : matplotlib.figure.Figure
        The figure.
    axes : matplotlib.axes.Axes or numpy.ndarray
        Its axes.
    """
    import matplotlib as mpl

    with mpl.rc_context(STYLE):
        fig = Figure(figsize=(width, height * nrows), layout="constrained")
        axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def save_figure(fig: Figure, path_stem: str | os.PathLike) -> list[Path]:
    """Save ``fig`` as ``<stem>.png`` and ``<stem>.pdf`` (each written whole).

    Parameters
    ----------
    fig : Figure
        The figure.
    path_stem : str or path-like
        Path without suffix.

    Returns
    -------
    list of Path
        The two files.
    """
    import matplotlib as mpl

    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    with mpl.rc_context(STYLE):
        for ext in ("png", "pdf"):
            final = stem.with_suffix(f".{ext}")
            with atomic_path(final) as tmp:
                fig.savefig(tmp, format=ext)
            out.append(final)
    return out


def _cylinders(result: SimulationResult) -> list[str]:
    topo = result.system.topology
    return [c.name for c in topo.cylinders] if topo is not None else []


def _window(result: SimulationResult, t_max: float | None) -> np.ndarray:
    return np.ones_like(result.t, dtype=bool) if t_max is None else result.t <= t_max


def position_figure(result: SimulationResult, stem, title: str, *, t_max: float | None = None) -> list[Path]:
    """Piston positions [mm] of every cylinder (0 = retracted); PNG and PDF at ``stem``.

    Parameters
    ----------
    result : SimulationResult
        The simulation.
    stem : path-like
        Path without suffix.
    title : str
        Figure title.
    t_max : float, optional
        Last time plotted [s] (default: all).

    Returns
    -------
    list of Path
        The PNG and PDF files.
    """
    fig, ax = new_figure(height=2.8)
    m = _window(result, t_max)
    for c in _cylinders(result):
        ax[0, 0].plot(result.t[m], result[f"{c}.x"][m] * 1e3, label=c)
    ax[0, 0].set(xlabel="time [s]", ylabel="piston position [mm] (0 = retracted)", title=title)
    ax[0, 0].legend(loc="upper right")
    return save_figure(fig, stem)


def velocity_figure(result: SimulationResult, stem, title: str, *, t_max: float | None = None) -> list[Path]:
    """Piston velocities [m/s] of every cylinder (+ = extending); PNG and PDF at ``stem``.

    Parameters
    ----------
    result : SimulationResult
        The simulation.
    stem : path-like
        Path without suffix.
    title : str
        Figure title.
    t_max : float, optional
        Last time plotted [s] (default: all).

    Returns
    -------
    list of Path
        The PNG and PDF files.
    """
    fig, ax = new_figure(height=2.8)
    m = _window(result, t_max)
    for c in _cylinders(result):
        ax[0, 0].plot(result.t[m], result[f"{c}.v"][m], label=c)
    ax[0, 0].set(xlabel="time [s]", ylabel="piston velocity [m/s] (+ = out)", title=title)
    ax[0, 0].legend(loc="upper right")
    return save_figure(fig, stem)


def power_figure(result: SimulationResult, stem, title: str) -> list[Path]:
    """Electric and hydraulic power [kW] of the circuit's main machine(s) (not the boost pump).

    Parameters
    ----------
    result : SimulationResult
        The simulation.
    stem : path-like
        Path without suffix.
    title : str
        Figure title.

    Returns
    -------
    list of Path
        The PNG and PDF files.
    """
    s = result.system
    machines = [n.split(".", 1)[1] for n in s.output_names if n.startswith("hydraulic.")]
    machines = [m for m in machines if m != "boost"] or machines
    fig, ax = new_figure(height=2.8)
    a = ax[0, 0]
    for m in machines:
        a.plot(result.t, result.output(f"electric.{m}") / 1e3, label=f"electric, {m}")
        a.plot(result.t, result.output(f"hydraulic.{m}") / 1e3, lw=0.8, label=f"hydraulic, {m}")
    a.set(xlabel="time [s]", ylabel="power [kW] (< 0 = regenerating)", title=title)
    a.legend(loc="upper right")
    return save_figure(fig, stem)


def thesis_figures(result: SimulationResult, out_dir: str | os.PathLike,
                   prefix: str = "") -> dict[str, list[Path]]:
    """Analogues of thesis Fig. 7.1-7.6 for a thesis-cycle simulation.

    Fig. 7.1 direction signal; 7.2 valve signals over the first 2 s;
    7.3 shaft speed and its reference; 7.4 piston positions; 7.5 piston
    velocities over the first 6 s; 7.6 IEHEC power.

    Parameters
    ----------
    result : SimulationResult
        A thesis-cycle simulation.
    out_dir : str or path-like
        Folder to write into.
    prefix : str, optional
        File-name prefix.

    Returns
    -------
    dict
        Figure key -> the written files.
    """
    out_dir = Path(out_dir)
    t = result.t
    s = result.system
    files = {}
    rpm = 60 / (2 * np.pi)

    fig, ax = new_figure(height=2.4)
    a = ax[0, 0]
    refs = [n for n in s.input_names if n.endswith(".v_ref")]
    if refs:
        d = np.sign(result.input(refs[0]))
        a.step(t, d, where="post", color="k")
    else:
        a.plot(t, np.sign(result.output("iehec.omega_in")), "k")
    a.set(xlabel="time [s]", ylabel="direction [-]", ylim=(-1.3, 1.3),
          title="Fig. 7.1 analogue: IEHEC direction signal")
    files["fig7_1_direction"] = save_figure(fig, out_dir / f"{prefix}fig7_1_direction")

    fig, ax = new_figure(height=2.8)
    a = ax[0, 0]
    m = t <= 2.0
    from iehec_ocp.model.topology import iehec_topology

    for role, style in zip(iehec_topology(s).cylinders, ("-", "--"), strict=False):
        v = role.valves[0]
        a.plot(t[m], result.input(f"{v}.U_in")[m], style, lw=0.8, alpha=0.6,
               drawstyle="steps-pre", label=f"{role.name} command")
        a.plot(t[m], result.state(f"{v}.U")[m], style, label=f"{role.name} valve signal U")
    a.set(xlabel="time [s]", ylabel="valve signal [V]",
          title="Fig. 7.2 analogue: fast on/off valve signals, first 2 s")
    a.set_ylim(-0.5, 12.5)
    a.legend(loc="upper center", ncols=4, fontsize=8, framealpha=0.9)
    files["fig7_2_valves"] = save_figure(fig, out_dir / f"{prefix}fig7_2_valves")

    fig, ax = new_figure(height=2.8)
    a = ax[0, 0]
    a.plot(t, result.output("iehec.omega_in") * rpm, lw=0.8, label="reference (saturated)")
    a.plot(t, result.state("iehec.omega") * rpm, label="shaft speed")
    a.set(xlabel="time [s]", ylabel="shaft speed [rpm]",
          title="Fig. 7.3 analogue: IEHEC speed and its reference")
    a.legend(loc="upper right")
    files["fig7_3_speed"] = save_figure(fig, out_dir / f"{prefix}fig7_3_speed")

    files["fig7_4_positions"] = position_figure(result, out_dir / f"{prefix}fig7_4_positions",
                                                "Fig. 7.4 analogue: piston positions")
    files["fig7_5_velocities"] = velocity_figure(result, out_dir / f"{prefix}fig7_5_velocities",
                                                 "Fig. 7.5 analogue: piston velocities, first 6 s", t_max=6.0)
    files["fig7_6_power"] = power_figure(result, out_dir / f"{prefix}fig7_6_power",
                                         "Fig. 7.6 analogue: IEHEC power")
    return files
