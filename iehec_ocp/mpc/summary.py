"""Figures of merit of a closed-loop run and its baselines: energy, tracking, solve times, fallbacks.

:func:`run_summary` and :func:`baseline_summary` give JSON-ready dictionaries (SI units, energies in
J, times in s, errors in m); :func:`decisions_csv` the per-slot table (mode, fallback and why, solve
time, iterations, shaft-speed reference); :func:`summary_table` the text table the CLI prints.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from iehec_ocp.mpc.baselines import BaselineRun
from iehec_ocp.mpc.commands import CommandTrace
from iehec_ocp.mpc.loop import ClosedLoopRun
from iehec_ocp.mpc.tip_commands import tip_tracking

__all__ = ["time_stats", "run_summary", "baseline_summary", "decisions_csv", "summary_table"]


def time_stats(times: np.ndarray) -> dict[str, float]:
    """Median, 95th percentile and largest of per-step times [s] (NaN without steps).

    Parameters
    ----------
    times : ndarray
        Per-step times [s].

    Returns
    -------
    dict
        ``median``, ``p95``, ``max`` [s] and ``steps``.
    """
    t = np.asarray(times, float)
    if t.size == 0:
        return {"median": math.nan, "p95": math.nan, "max": math.nan, "steps": 0}
    return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "max": float(t.max()),
            "steps": int(t.size)}


def _tracking(err: dict[str, np.ndarray], names) -> dict[str, dict[str, float]]:
    return {n: {"rms": float(err["rms"][k]), "max": float(err["max"][k])} for k, n in enumerate(names)}


def run_summary(run: ClosedLoopRun, *, min_dwell: float | None = None) -> dict:
    """Energy, tracking, switches, fallbacks and solve-time statistics of a closed-loop run.

    Parameters
    ----------
    run : ClosedLoopRun
        The run.
    min_dwell : float, optional
        Dwell time [s] to count violations of (the controller's).

    Returns
    -------
    dict
        JSON-ready (floats, ints, strings, nested dictionaries).
    """
    slot = float(run.slot_times[1] - run.slot_times[0]) if run.slot_times.size > 1 else math.nan
    out = {
        "energy_J": float(run.energy),
        "duration_s": float(run.result.t[-1]),
        "slots": len(run.decisions),
        "switches": run.switches,
        "fallbacks": run.fallbacks,
        "fallback_reasons": sorted({d.reason.split(" (")[0] for d in run.decisions if d.fallback}),
        "tracking_m": _tracking(run.tracking(), run.cylinders),
        "final_error_m": {n: float(run.positions[-1, k] - run.reference[-1, k]) for k, n in enumerate(run.cylinders)},
        "solve_time_s": time_stats(run.solve_times),
        "solve_cpu_s": time_stats(run.cpu_times),
        "iterations": time_stats(np.array([d.iterations for d in run.decisions], float)),
        "aborted": run.aborted,
    }
    if run.trace.tip is not None:
        out["tip_m"] = tip_tracking(run.result, run.trace.tip)
        out["tip_unmapped"] = run.tip_unmapped
    if run.shadow_times.size:
        out["shadow_solve_time_s"] = time_stats(run.shadow_times)
    if min_dwell is not None and math.isfinite(slot):
        out["dwell_violations"] = run.dwell_violations(min_dwell, slot)
    return out


def baseline_summary(run: BaselineRun, trace: CommandTrace | None = None) -> dict:
    """Energy, tracking and switches of a baseline run.

    Parameters
    ----------
    run : BaselineRun
        The baseline.
    trace : CommandTrace, optional
        Its commands: with tip commands also the tip's distance from their path (``tip_m``).

    Returns
    -------
    dict
        JSON-ready.
    """
    cyls = run.cylinders or tuple(f"cylinder {k}" for k in range(run.positions.shape[1]))
    out = {"name": run.name, "energy_J": float(run.energy), "switches": int(run.switches),
           "tracking_m": _tracking(run.tracking(), cyls),
           "final_error_m": {n: float(run.positions[-1, k] - run.reference[-1, k]) for k, n in enumerate(cyls)}}
    if trace is not None and trace.tip is not None:
        out["tip_m"] = tip_tracking(run.result, trace.tip)
    return out


def decisions_csv(run: ClosedLoopRun) -> str:
    """The per-slot table of a run.

    Columns ``t, mode, mode_name, fallback, reason, solve_time, cpu_time, iterations, proposal, speed,
    omega_ref, predicted_energy`` (SI).

    Parameters
    ----------
    run : ClosedLoopRun
        The run.

    Returns
    -------
    str
        CSV text with a header row.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t", "mode", "mode_name", "fallback", "reason", "solve_time", "cpu_time", "iterations", "proposal",
                "speed", "omega_ref", "predicted_energy"])
    names = ("none", *run.cylinders)
    for t, m, d in zip(run.slot_times, run.modes, run.decisions, strict=True):
        w.writerow([f"{t:.6g}", int(m), names[int(m)] if 0 <= m < len(names) else "?", int(d.fallback), d.reason,
                    f"{d.solve_time:.6g}", f"{d.cpu_time:.6g}", d.iterations, d.proposal, f"{d.speed:.6g}",
                    f"{d.omega_ref:.6g}", f"{d.predicted_energy:.6g}"])
    return buf.getvalue()


def summary_table(summary: dict) -> str:
    """The text table of a summary with its ``baselines`` (and ``offline``) entries.

    Parameters
    ----------
    summary : dict
        :func:`run_summary` with optional ``baselines`` (a list of :func:`baseline_summary`) and
        ``offline`` (``energy_J``).

    Returns
    -------
    str
        One row per run: energy, ratio to the controller's, RMS and largest tracking error per cylinder.
    """
    rows = [("receding-horizon MPC", summary)] + [(b["name"], b) for b in summary.get("baselines", [])]
    cyls = list(summary["tracking_m"])
    head = f"{'run':<34} {'energy [J]':>11} {'x MPC':>6}" + "".join(f" {c + ' rms/max [mm]':>22}" for c in cyls)
    lines = [head, "-" * len(head)]
    e0 = summary["energy_J"]
    for name, s in rows:
        trk = "".join(f" {1e3 * s['tracking_m'][c]['rms']:>10.2f}/{1e3 * s['tracking_m'][c]['max']:<11.2f}"
                      for c in cyls)
        lines.append(f"{name:<34} {s['energy_J']:>11.1f} {s['energy_J'] / e0:>6.2f}" + trk)
    tips = [(name, s["tip_m"]) for name, s in rows if "tip_m" in s]
    for name, tm in tips:
        lines.append(f"  tip distance from the commanded path, {name}: rms {1e3 * tm['rms']:.1f} mm, max "
                     f"{1e3 * tm['max']:.1f} mm, final {1e3 * tm['final']:.1f} mm")
    if "offline" in summary:
        off = summary["offline"]["energy_J"]
        lines.append(f"{'offline optimum (cycle known)':<34} {off:>11.1f} {off / e0:>6.2f}")
    st = summary["solve_time_s"]
    lines.append(f"solve time per step: median {1e3 * st['median']:.1f} ms, p95 {1e3 * st['p95']:.1f} ms, max "
                 f"{1e3 * st['max']:.1f} ms over {st['steps']} steps; fallbacks {summary['fallbacks']}; "
                 f"switches {summary['switches']}")
    if "shadow_solve_time_s" in summary:
        sh = summary["shadow_solve_time_s"]
        lines.append(f"beside it ({summary.get('shadow', 'ipopt')}): median {1e3 * sh['median']:.1f} ms, p95 "
                     f"{1e3 * sh['p95']:.1f} ms, max {1e3 * sh['max']:.1f} ms")
    return "\n".join(lines)
