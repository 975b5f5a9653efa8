"""Report figures of the crane-load circuit (thesis chapters 4, 5.5 and 7.2).

* :func:`draw_crane`: the crane (pillar, lift boom, tilt boom, extension,
  both cylinders pin to pin) at one pose, on a given axes; drawn in the
  simplified link description of thesis Fig. 4.4.
* :func:`crane_poses_figure`: the crane at several poses along a simulated
  cycle with the tip path.
* :func:`tip_path_figure`: the tip path against the planned straight line of
  a joystick cycle (thesis section 5.5, Fig. 5.5) and the path error.
* :func:`crane_cycle_figures`: analogues of thesis Fig. 7.7 (piston
  positions), 7.8 (piston velocities) and 7.9 (pump power) of the Simulink /
  Mevea co-simulation, from any crane simulation.
* :func:`crane_figures`: all of the above for one result.

Every figure is built with :func:`iehec_ocp.apps.plotting.new_figure` and saved
as PNG and PDF with :func:`iehec_ocp.apps.plotting.save_figure`.  Piston
positions and velocities are read by name from the result (on the crane
they are outputs of the joint states, not states).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import colormaps

from iehec_ocp.apps.plotting import new_figure, position_figure, power_figure, save_figure, velocity_figure
from iehec_ocp.control.joystick import crane_values
from iehec_ocp.loads.crane.kinematics import frame_origins
from iehec_ocp.loads.crane.parameters import links_from_params, mounts_from_params
from iehec_ocp.simulation.joystick_cycles import JoystickCycle
from iehec_ocp.simulation.simulator import SimulationResult

__all__ = [
    "crane_points",
    "draw_crane",
    "pose_times",
    "crane_poses_figure",
    "tip_path_figure",
    "crane_cycle_figures",
    "crane_figures",
]

_SLOTS = ("lift", "tilt")


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def crane_points(theta, values: dict[str, float]) -> dict[str, np.ndarray]:
    """Base-frame points of the crane at one pose [m] (origin on joint 1).

    Parameters
    ----------
    theta : (float, float)
        ``(theta1, theta2)`` [rad].
    values : dict
        Numeric crane parameters (SI, :func:`~iehec_ocp.control.joystick.crane_values`).

    Returns
    -------
    dict
        ``pillar_foot``, ``joint1``, ``joint2``, ``joint3``, ``tip`` and the
        cylinder pins ``lift_base``, ``lift_rod``, ``tilt_base``,
        ``tilt_rod``: arrays (2,).
    """
    t1, t2 = float(theta[0]), float(theta[1])
    links = links_from_params(values)
    lift, tilt = mounts_from_params(values)
    j1, j2, j3, tip = (np.asarray(p, float) for p in frame_origins((t1, t2), links))
    pivot = np.array([values["pivot1_x"], values["pivot1_y"]])
    return {
        "pillar_foot": -pivot,  # pillar-frame origin in the base frame
        "joint1": j1, "joint2": j2, "joint3": j3, "tip": tip,
        "lift_base": np.asarray(lift.base, float),  # pillar pin, base axes about joint 1
        "lift_rod": _rot(t1) @ np.asarray(lift.rod, float),
        "tilt_base": j2 + _rot(t1) @ np.asarray(tilt.base, float),
        "tilt_rod": j2 + _rot(t1 + t2) @ np.asarray(tilt.rod, float),
    }


def draw_crane(ax, theta, values: dict[str, float], *, color: str = "k", alpha: float = 1.0,
               label: str | None = None, cylinders: bool = True) -> None:
    """Draw the crane at ``theta`` on ``ax`` (booms as thick lines, cylinders thin).

    Parameters
    ----------
    ax : matplotlib axes
        Axes to draw on.
    theta : (float, float)
        ``(theta1, theta2)`` [rad].
    values : dict
        Numeric crane parameters (SI).
    color : str, optional
        Matplotlib colour of this pose.
    alpha : float, optional
        Opacity of this pose, in [0, 1].
    label : str, optional
        Legend label (on the booms).
    cylinders : bool
        Draw the lift and tilt cylinders (pin to pin) too.
    """
    pts = crane_points(theta, values)
    foot, j1 = pts["pillar_foot"], pts["joint1"]
    ax.plot([foot[0], foot[0], j1[0]], [foot[1], j1[1], j1[1]], color="0.45", lw=4,
            alpha=alpha, solid_capstyle="butt")
    boom = np.array([pts["joint1"], pts["joint2"], pts["joint3"], pts["tip"]])
    ax.plot(boom[:, 0], boom[:, 1], color=color, lw=2.5, alpha=alpha, label=label,
            solid_capstyle="round")
    # brackets carrying the cylinder pins
    for a, b in (("joint1", "lift_rod"), ("joint2", "tilt_rod"), ("joint2", "tilt_base")):
        ax.plot([pts[a][0], pts[b][0]], [pts[a][1], pts[b][1]], color=color, lw=1.2, alpha=alpha)
    ax.plot([pts["joint1"][0], pts["tilt_base"][0]], [pts["joint1"][1], pts["tilt_base"][1]],
            color=color, lw=0.6, alpha=alpha, ls=":")
    if cylinders:
        for s, c in zip(_SLOTS, ("tab:blue", "tab:orange"), strict=True):
            b, r = pts[f"{s}_base"], pts[f"{s}_rod"]
            ax.plot([b[0], r[0]], [b[1], r[1]], color=c, lw=3.0, alpha=0.8 * alpha)
    ax.plot(boom[:3, 0], boom[:3, 1], "o", color=color, ms=3, alpha=alpha)


def pose_times(result: SimulationResult, n_poses: int = 5) -> np.ndarray:
    """``n_poses`` sample times spread over the result (ends included) [s].

    Parameters
    ----------
    result : SimulationResult
        The simulation.
    n_poses : int, optional
        Number of times.

    Returns
    -------
    numpy.ndarray
        Times [s], shape (n_poses,).
    """
    if n_poses < 1:
        raise ValueError(f"n_poses = {n_poses!r}: must be >= 1")
    return np.linspace(result.t[0], result.t[-1], n_poses)


def _theta_at(result: SimulationResult, t: float) -> tuple[float, float]:
    k = int(np.argmin(np.abs(result.t - t)))
    return float(result["crane.theta1"][k]), float(result["crane.theta2"][k])


def crane_poses_figure(result: SimulationResult, out_stem: str | os.PathLike, *,
                       n_poses: int = 5, times=None, title: str | None = None) -> list[Path]:
    """The crane at several poses along a simulated cycle, with the tip path.

    Parameters
    ----------
    result : SimulationResult
        Simulation of a crane model.
    out_stem : path
        File stem (``.png`` and ``.pdf`` are written).
    n_poses : int
        Number of poses, evenly spread in time (ignored when ``times`` is given).
    times : array_like, optional
        Times of the poses [s].
    title : str, optional
        Figure title.

    Returns
    -------
    list of Path
        The PNG and PDF files written.
    """
    values = crane_values(result.system, {n: v for n, v in zip(result.system.param_names,
                                                                result.params, strict=True)
                                          if n.startswith("load.")})
    ts = pose_times(result, n_poses) if times is None else np.asarray(times, float)
    fig, ax = new_figure(height=5.0, width=6.5)
    a = ax[0, 0]
    cmap = colormaps["viridis"]
    for i, t in enumerate(ts):
        col = cmap(i / max(len(ts) - 1, 1) * 0.9)
        draw_crane(a, _theta_at(result, t), values, color=col, alpha=0.9, label=f"t = {t:.1f} s")
    a.plot(result["load.tip_x"], result["load.tip_y"], color="tab:red", lw=1.0, label="tip path")
    a.set_aspect("equal", adjustable="datalim")
    a.set(xlabel="x, base frame [m]", ylabel="y, base frame (up) [m]",
          title=title or "Crane poses along the cycle (cf. thesis Fig. 4.4)")
    a.text(0.01, 0.01, "cylinders: lift blue, tilt orange", transform=a.transAxes, fontsize=8,
           va="bottom")
    a.legend(loc="best", fontsize=8)
    return save_figure(fig, out_stem)


def tip_path_figure(result: SimulationResult, cycle: JoystickCycle,
                    out_stem: str | os.PathLike, *, title: str | None = None) -> list[Path]:
    """Tip path against the planned straight line, and the path error over time.

    Top: planned line (``cycle.start`` -> ``cycle.end``) and the simulated
    tip path in the base frame; bottom: distance from the planned segment
    (cross-track error) and from the time-parametrised plan [mm].

    Parameters
    ----------
    result : SimulationResult
        Simulation of the Cartesian loop under ``cycle.schedule``.
    cycle : JoystickCycle
        The joystick cycle simulated (its planned line).
    out_stem : path
        File stem (``.png`` and ``.pdf`` are written).
    title : str, optional
        Figure title.

    Returns
    -------
    list of Path
        The PNG and PDF files written.
    """
    tip = np.column_stack([result["load.tip_x"], result["load.tip_y"]])
    seg = cycle.end - cycle.start
    s = np.clip((tip - cycle.start) @ seg / (seg @ seg), 0.0, 1.0)
    cross = np.linalg.norm(tip - (cycle.start + s[:, None] * seg), axis=1)
    t = result.t - result.t[0]
    pos = np.linalg.norm(tip - cycle.reference(t), axis=1)
    fig, ax = new_figure(2, 1, height=3.0, sharex=False)
    a = ax[0, 0]
    a.plot([cycle.start[0], cycle.end[0]], [cycle.start[1], cycle.end[1]], "k--", lw=1.5,
           label="planned line")
    a.plot(tip[:, 0], tip[:, 1], color="tab:red", label="simulated tip")
    a.plot(*cycle.start, "ko", ms=4)
    a.set_aspect("equal", adjustable="datalim")
    a.set(xlabel="tip x [m]", ylabel="tip y [m]",
          title=title or "Joystick line (thesis section 5.5, Fig. 5.5): tip path")
    a.legend(loc="best", fontsize=8)
    b = ax[1, 0]
    b.plot(t, cross * 1e3, label="distance from the line (path error)")
    b.plot(t, pos * 1e3, lw=0.8, label="distance from the timed plan")
    b.set(xlabel="time [s]", ylabel="tip error [mm]", title="Path-tracking error")
    b.legend(loc="best", fontsize=8)
    return save_figure(fig, out_stem)


def crane_cycle_figures(result: SimulationResult, out_dir: str | os.PathLike, prefix: str = "",
                        label: str = "") -> dict[str, list[Path]]:
    """Analogues of thesis Fig. 7.7-7.9 (co-simulation with the crane) for a crane run.

    Fig. 7.7 piston positions [mm] (0 = retracted); Fig. 7.8 piston
    velocities [m/s]; Fig. 7.9 IEHEC electric and hydraulic power [kW].

    Parameters
    ----------
    result : SimulationResult
        Any simulation of a crane model (piston ``x``, ``v`` are read as
        outputs).
    out_dir : path
        Folder to write into.
    prefix : str
        File-name prefix (e.g. the cycle name).
    label : str
        Cycle name for the titles.

    Returns
    -------
    dict
        Figure key -> the written files.
    """
    out_dir = Path(out_dir)
    tag = f", {label}" if label else ""
    return {
        "fig7_7_positions": position_figure(result, out_dir / f"{prefix}fig7_7_positions",
                                            f"Fig. 7.7 analogue (crane{tag}): piston positions"),
        "fig7_8_velocities": velocity_figure(result, out_dir / f"{prefix}fig7_8_velocities",
                                             f"Fig. 7.8 analogue (crane{tag}): piston velocities"),
        "fig7_9_power": power_figure(result, out_dir / f"{prefix}fig7_9_power",
                                     f"Fig. 7.9 analogue (crane{tag}): IEHEC pump power"),
    }


def crane_figures(result: SimulationResult, out_dir: str | os.PathLike, *,
                  cycle: JoystickCycle | None = None, prefix: str = "", label: str = "",
                  n_poses: int = 5) -> dict[str, list[Path]]:
    """Fig. 7.7-7.9 analogues, the crane at poses and (joystick cycles) the tip path.

    Parameters
    ----------
    result : SimulationResult
        Simulation of a crane model.
    out_dir : path
        Folder to write into.
    cycle : JoystickCycle, optional
        The joystick cycle simulated (adds the tip-path figure).
    prefix, label : str
        File-name prefix and cycle name for the titles.
    n_poses : int
        Poses in the crane drawing.

    Returns
    -------
    dict
        Figure key -> the written files (PNG and PDF each).
    """
    out_dir = Path(out_dir)
    files = crane_cycle_figures(result, out_dir, prefix, label)
    tag = f" ({label})" if label else ""
    files["crane_poses"] = crane_poses_figure(
        result, out_dir / f"{prefix}crane_poses", n_poses=n_poses,
        title=f"Crane poses along the cycle{tag}, cf. thesis Fig. 4.4")
    if cycle is not None:
        files["tip_path"] = tip_path_figure(result, cycle, out_dir / f"{prefix}tip_path")
    return files
