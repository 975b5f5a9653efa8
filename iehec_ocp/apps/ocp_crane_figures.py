"""Crane figures of an energy-optimal switching solution (issue 12): the optimal schedule beside the
references on the full crane model.

* joint angles and the tip speed (optimal, thesis alternation, sequential);
* the crane drawn at poses along the optimal cycle with its tip path and the tip targets
  (:func:`~iehec_ocp.apps.crane_figures.crane_poses_figure`), and the thesis Fig. 7.7-7.9 analogues;
* where the electric energy goes (throttling, reliefs, check valves, friction, end stops,
  conversion, stored, regenerated) per schedule, with the physical bound.

The modes, shaft speed, positions, pressures and power are the general figures of
:func:`~iehec_ocp.apps.ocp_figures.ocp_figures`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iehec_ocp.apps.crane_figures import crane_cycle_figures, crane_poses_figure
from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.ocp.solution import OcpSolution
from iehec_ocp.simulation.energy import energy_account

__all__ = ["is_crane_solution", "crane_solution_figures"]


def is_crane_solution(solution: OcpSolution) -> bool:
    """Whether the solution's plant is a crane (its results carry the joint angles).

    Parameters
    ----------
    solution : OcpSolution
        A pipeline result.

    Returns
    -------
    bool
        True when ``crane.theta1`` is a state of the verified result.
    """
    return "crane.theta1" in solution.verification.result.system.state_index


def _runs(sol: OcpSolution) -> list[tuple[str, object]]:
    runs = [("optimal", sol.verification), ("thesis + PI", sol.thesis)]
    if sol.sequential is not None:
        runs.append(("sequential + PI", sol.sequential))
    return runs


def _joint_angles(sol: OcpSolution, out: Path) -> list[Path]:
    fig, ax = new_figure(3, 1, height=7.0)
    for name, v in _runs(sol):
        r = v.result
        ax[0, 0].plot(r.t, np.degrees(r["crane.theta1"]), label=name)
        ax[1, 0].plot(r.t, np.degrees(r["crane.theta2"]), label=name)
        vx, vz = np.gradient(r["load.tip_x"], r.t), np.gradient(r["load.tip_y"], r.t)
        ax[2, 0].plot(r.t, np.hypot(vx, vz), label=name)
    if sol.problem.tip_speed_max is not None:
        ax[2, 0].axhline(sol.problem.tip_speed_max, color="k", ls=":", label="tip-speed limit")
    ax[0, 0].set(ylabel="theta1 (lift) [deg]", title="Joint angles and tip speed on the full crane model")
    ax[1, 0].set(ylabel="theta2 (tilt) [deg]")
    ax[2, 0].set(ylabel="tip speed [m/s]", xlabel="t [s]")
    ax[0, 0].legend(fontsize=8)
    return save_figure(fig, out / "crane_joint_angles")


def _energy_breakdown(sol: OcpSolution, out: Path) -> list[Path]:
    runs = _runs(sol)
    accs = [(name, energy_account(v.result), v) for name, v in runs]
    keys = list(dict.fromkeys(k for _, a, _ in accs for k in a.losses))
    fig, ax = new_figure(height=4.0, sharex=False)
    a = ax[0, 0]
    x = np.arange(len(accs))
    bottom = np.zeros(len(accs))
    for k in keys + ["stored"]:
        vals = np.array([(sum(acc.stored.values()) if k == "stored" else acc.losses.get(k, 0.0)) / 1e3
                         for _, acc, _ in accs])
        a.bar(x, vals, 0.5, bottom=bottom, label=k)
        bottom += vals
    a.plot(x, [acc.electric.get("total", 0.0) / 1e3 for _, acc, _ in accs], "k_", ms=30, mew=2,
           label="electric, all sources")
    a.plot(x, [-acc.electric_regenerated / 1e3 for _, acc, _ in accs], "v", color="tab:green",
           label="regenerated (negative)")
    a.plot(x, [v.bound / 1e3 for _, _, v in accs], "r*", ms=10, label="physical bound")
    a.set_xticks(x, [n for n, _, _ in accs])
    a.set(ylabel="energy [kJ]", title="Where the electric energy goes (full crane model)")
    a.legend(fontsize=7, loc="best")
    return save_figure(fig, out / "crane_energy_breakdown")


def crane_solution_figures(solution: OcpSolution, out_dir: str | Path) -> list[Path]:
    """Write the crane figures of ``solution`` to ``out_dir`` (module docstring).

    Parameters
    ----------
    solution : OcpSolution
        A pipeline result on a crane plant (:func:`is_crane_solution`).
    out_dir : str or Path
        Output directory (created).

    Returns
    -------
    list of Path
        The PNG paths (a PDF of the same stem sits beside each).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [_joint_angles(solution, out), _energy_breakdown(solution, out)]
    files.append(crane_poses_figure(solution.verification.result, out / "crane_poses_optimal",
                                    times=sorted({0.0, *[t.time for t in solution.problem.targets]}),
                                    title="The crane at the target times, optimal schedule (full model)"))
    files += list(crane_cycle_figures(solution.verification.result, out, "optimal_", "optimal").values())
    return [p for group in files for p in group if Path(p).suffix == ".png"]
