"""Figures of a PI tuning run: Bode of the grid plants, Nyquist of the worst loop, the step verification."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iehec_ocp.apps.frequency_figures import bode_figure, nyquist_figure
from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.tuning.run import TuningResult

__all__ = ["tuning_figures"]


def tuning_figures(result: TuningResult, out_dir: str | Path) -> dict[str, list[Path]]:
    """Bode of the grid plants, Nyquist of the worst loop, step verification (PNG and PDF each).

    Parameters
    ----------
    result : TuningResult
        A tuning run (:func:`~iehec_ocp.tuning.run.run_tuning`).
    out_dir : str or Path
        Folder of the figure files ``<name>_bode``, ``<name>_nyquist`` and,
        with a nonlinear verification, ``<name>_steps``.

    Returns
    -------
    dict
        Figure key (``"bode_plants"``, ``"nyquist_worst"``, ``"steps"``) -> the written files.
    """
    out_dir = Path(out_dir)
    name = result.spec.name
    files = {}
    fig = bode_figure({p.label: G for p, G in zip(result.points, result.plants, strict=True)},
                      title="Loop plants: shaft-speed reference -> piston velocity (pumping sense)")
    files["bode_plants"] = save_figure(fig, out_dir / f"{name}_bode")
    k = int(np.argmax([m.Ms for m in result.metrics]))
    L = result.plants[k] * result.design.gains.controller()
    fig = nyquist_figure(L, Ms_circle=result.spec.Ms_max, label=f"L(jw), {result.points[k].label}",
                         title=f"Nyquist of the worst loop (Ms = {result.metrics[k].Ms:.2f})",
                         xlim=(-3, 2), ylim=(-3, 2))
    files["nyquist_worst"] = save_figure(fig, out_dir / f"{name}_nyquist")
    if result.steps:
        fig, ax = new_figure(height=3.2)
        a = ax[0, 0]
        for s in result.steps[: min(6, len(result.steps))]:
            line, = a.plot(s["t"], s["v"], label=f"{s['point']} nonlinear")
            a.plot(s["t"], s["v_linear"], "--", color=line.get_color(), lw=0.9, label="linear")
        a.set(xlabel="time [s]", ylabel="velocity change [m/s]",
              title="Velocity steps: nonlinear model (solid) vs linear prediction (dashed)")
        a.legend(fontsize=7, ncols=2)
        files["steps"] = save_figure(fig, out_dir / f"{name}_steps")
    return files
