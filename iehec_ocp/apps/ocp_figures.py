"""Figures of an energy-optimal switching solution: modes and valve signals, shaft speed, positions,
pressures and power (PNG + PDF)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iehec_ocp.apps.ocp_crane_figures import crane_solution_figures, is_crane_solution
from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.solution import OcpSolution

__all__ = ["ocp_figures"]


def ocp_figures(solution: OcpSolution, out_dir: str | Path) -> list[Path]:
    """Write the figures of ``solution`` to ``out_dir`` (created).

    Parameters
    ----------
    solution : OcpSolution
        A pipeline result (:meth:`iehec_ocp.ocp.ocp.Ocp.solve`).
    out_dir : str or Path
        Output directory.

    Returns
    -------
    list of Path
        The PNG paths (a PDF of the same stem sits beside each).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = [_modes_valves_speed(solution, out), _positions_pressures_power(solution, out)]
    if is_crane_solution(solution):  # joint angles, the crane at its poses, where the energy goes
        figs += crane_solution_figures(solution, out)
    return figs


def _omega_schedule(sol: OcpSolution) -> np.ndarray:
    return sol.integer.omega_ref if sol.omega_ref is None else sol.omega_ref


def _modes_valves_speed(sol: OcpSolution, out: Path) -> Path:
    r, th = sol.verification.result, sol.thesis.result
    topo = iehec_topology(r.system, r.params)
    t_sl = np.concatenate([[0.0], np.cumsum(sol.integer.slot_lengths)])
    fig, axes = new_figure(3, 1, height=2.4, width=7.5)
    ax = axes[:, 0]
    ax[0].set_title(f"Energy-optimal switching ({sol.problem.name}): modes, valve signals, shaft speed")
    tr = np.concatenate([[0.0], np.cumsum(np.full(sol.problem.n_slots, sol.problem.slot))])
    # one band per mode: the relaxed weight (0 at the bottom of the band, 1 at its top), and the integer mode
    for m, mode in enumerate(sol.modes):
        w_m = np.append(sol.relaxed.weights[:, m], sol.relaxed.weights[-1, m])
        ax[0].fill_between(tr, m - 0.4, m - 0.4 + 0.8 * w_m, step="post", alpha=0.35,
                           label=f"relaxed weight of {mode.name} (band height = 1)")
    ax[0].step(t_sl, np.append(sol.slot_modes, sol.slot_modes[-1]), where="post", color="k", lw=1.5,
               label="integer mode")
    ax[0].set_yticks(range(len(sol.modes)), [m.name for m in sol.modes])
    ax[0].set_ylim(-0.5, len(sol.modes) + 0.4)  # room for the legend above the bands
    ax[0].legend(fontsize=7, ncol=2, loc="upper right")
    for c in topo.cylinders:
        ax[1].plot(r.t, r[f"{c.valves[0]}.U"], label=f"{c.valves[0]}.U")
    ax[0].set_ylabel("valve mode")
    ax[1].set_ylabel("valve signal [V]")
    ax[1].legend(fontsize=7)
    ax[2].plot(r.t, r[f"{topo.pump}.omega"], label="optimal (full model)")
    omega = _omega_schedule(sol)
    ax[2].step(t_sl, np.append(omega, omega[-1]), where="post", label="omega_ref (schedule)")
    ax[2].plot(th.t, th[f"{topo.pump}.omega"], alpha=0.5, label="thesis + PI")
    ax[2].set_ylabel("shaft speed [rad/s]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=7)
    return save_figure(fig, out / "modes_valves_speed")[0]


def _positions_pressures_power(sol: OcpSolution, out: Path) -> Path:
    r, th = sol.verification.result, sol.thesis.result
    s = r.system
    topo = iehec_topology(s, r.params)
    fig, axes = new_figure(3, 1, height=2.4, width=7.5)
    ax = axes[:, 0]
    ax[0].set_title(f"Energy-optimal switching ({sol.problem.name}): positions, pressures, power")
    for c in topo.cylinders:
        ax[0].plot(r.t, r[c.position], label=f"{c.name} optimal")
        ax[0].plot(th.t, th[c.position], "--", label=f"{c.name} thesis")
    for t in sol.problem.targets:
        ax[0].errorbar([t.time], [t.position], yerr=[t.tolerance], fmt="ko", ms=3)
    ax[0].set_ylabel("position [m]")
    ax[0].legend(fontsize=7)
    nodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
    for n in dict.fromkeys(nodes):
        if f"{n}.p" in s.state_index:
            ax[1].plot(r.t, r[f"{n}.p"] / 1e5, label=n, lw=0.8)
    ax[1].axhline(sol.relaxed_p_max / 1e5, color="r", ls=":")
    ax[1].set_ylabel("gauge pressure [bar]")
    ax[1].legend(fontsize=7, ncol=3)
    ax[2].plot(r.t, r[f"{topo.pump}.P_el"] / 1e3, label="P_el optimal")
    ax[2].plot(th.t, th[f"{topo.pump}.P_el"] / 1e3, alpha=0.5, label="P_el thesis")
    if sol.conventional is not None:
        rc = sol.conventional.result
        ax[2].plot(rc.t, rc["electric.total"] / 1e3, alpha=0.5, label="P_el conventional circuit")
    ax[2].set_ylabel("power [kW]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=7)
    return save_figure(fig, out / "positions_pressures_power")[0]
