"""Figures of a receding-horizon closed-loop run (PNG + PDF): positions against their references beside
the baselines, modes and shaft speed with the fallback slots, electric energy, solve times per step."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.loop import ClosedLoopRun

__all__ = ["mpc_figures"]


def mpc_figures(run: ClosedLoopRun, out_dir: str | Path, baselines=(), *, budget: float | None = None) -> list[Path]:
    """Write the figures of ``run`` (and its baselines) to ``out_dir`` (created).

    Parameters
    ----------
    run : ClosedLoopRun
        The controller's closed loop.
    out_dir : str or Path
        Output directory.
    baselines : sequence of BaselineRun
        Runs on the same commands and plant, drawn beside it.
    budget : float, optional
        The step's time budget [s], drawn on the solve-time plot.

    Returns
    -------
    list of Path
        The PNG paths (a PDF of the same stem sits beside each).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_positions(run, baselines, out), _modes_speed_energy(run, baselines, out), _solve_times(run, budget, out)]


def _positions(run: ClosedLoopRun, baselines, out: Path) -> Path:
    n = len(run.cylinders)
    fig, axes = new_figure(n, 1, height=2.4, width=7.5)
    t = run.result.t
    for k, name in enumerate(run.cylinders):
        ax = axes[k, 0]
        ax.plot(t, run.reference[:, k], "k--", lw=1.0, label="reference (commands integrated)")
        ax.plot(t, run.positions[:, k], lw=1.5, label="receding-horizon MPC")
        for b in baselines:
            ax.plot(b.result.t, b.positions[:, k], lw=0.9, alpha=0.7, label=b.name)
        ax.set_ylabel(f"{name} position [m]")
        ax.legend(fontsize=7)
    axes[0, 0].set_title(f"Receding-horizon switching ({run.trace.name}): positions")
    axes[-1, 0].set_xlabel("time [s]")
    return save_figure(fig, out / "mpc_positions")[0]


def _modes_speed_energy(run: ClosedLoopRun, baselines, out: Path) -> Path:
    r = run.result
    topo = iehec_topology(r.system, r.params)
    fig, axes = new_figure(3, 1, height=2.3, width=7.5)
    ax = axes[:, 0]
    ts = np.append(run.slot_times, run.slot_times[-1] + (run.slot_times[1] - run.slot_times[0])
                   if run.slot_times.size > 1 else run.result.t[-1])
    ax[0].step(ts, np.append(run.modes, run.modes[-1]), where="post", color="k", lw=1.2, label="applied mode")
    fb = np.array([d.fallback for d in run.decisions], bool)
    if fb.any():
        ax[0].plot(run.slot_times[fb], run.modes[fb], "rx", label="fallback (alternation + PI)")
    ax[0].set_yticks(range(len(run.cylinders) + 1), ["none", *run.cylinders])
    ax[0].set_ylabel("valve mode")
    ax[0].legend(fontsize=7)
    ax[0].set_title(f"Receding-horizon switching ({run.trace.name}): modes, shaft speed, energy")
    ax[1].plot(r.t, r[f"{topo.pump}.omega"], label="shaft speed")
    ax[1].plot(r.t, r.u[:, r.system.input(f"{topo.pump}.omega_ref")], lw=0.8, alpha=0.7, label="omega_ref")
    ax[1].set_ylabel("shaft speed [rad/s]")
    ax[1].legend(fontsize=7)
    for res, name in [(r, "receding-horizon MPC"), *((b.result, b.name) for b in baselines)]:
        if "electric.iehec" in res.system.quadrature_names:
            ax[2].plot(res.t, res.integral("electric.iehec"), label=name)  # 0.90 / 0.86 rule, exact quadrature
    ax[2].set_ylabel("IEHEC electric energy [J]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=7)
    return save_figure(fig, out / "mpc_modes_speed_energy")[0]


def _solve_times(run: ClosedLoopRun, budget: float | None, out: Path) -> Path:
    fig, axes = new_figure(1, 1, height=2.6, width=7.5)
    ax = axes[0, 0]
    ax.plot(run.slot_times, 1e3 * run.solve_times, ".", ms=3, label="controller step (wall)")
    if run.shadow_times.size:
        ax.plot(run.slot_times[: run.shadow_times.size], 1e3 * run.shadow_times, ".", ms=3, alpha=0.6,
                label="same steps, IPOPT")
    if budget is not None:
        ax.axhline(1e3 * budget, color="r", lw=0.8, label="time budget")
    ax.set_ylabel("solve time [ms]")
    ax.set_xlabel("time [s]")
    ax.set_title("Per-step solve time")
    ax.legend(fontsize=7)
    return save_figure(fig, out / "mpc_solve_times")[0]
