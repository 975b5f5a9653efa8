"""Running an exported FMU in FMPy (an FMI tool that is not ours) on a toolkit schedule.

FMPy is an optional dependency (the ``test`` extra); it is imported when a
function here is called.  Also the open-loop check run of the FMU export:
shaft speed +-1500 rpm, 2 s on each of lift, tilt, lift, tilt.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["open_loop_schedule", "fmpy_input", "simulate_with_fmpy", "validate_with_fmpy"]


def _fmpy():
    try:
        import fmpy
        import fmpy.validation
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("FMPy is needed to run or validate an FMU here: pip install fmpy "
                          "(or pip install -e '.[test]')") from exc
    return fmpy


def open_loop_schedule(system: SystemModel, *, speed_rpm: float = 1500.0, phase: float = 2.0,
                       order: Sequence[str] | None = None) -> Schedule:
    """The open-loop check run: shaft speed +- ``speed_rpm``, ``phase`` seconds on each cylinder in turn.

    Each cylinder is lifted at ``+speed_rpm`` (positive pumping lifts both
    loads of the mass model) and lowered at ``-speed_rpm`` on its next turn,
    with only its own on/off valves open (``u_max``): lift, tilt, lift, tilt.

    Parameters
    ----------
    system : SystemModel
        An IEHEC circuit with the input ``<pump>.omega_ref``.
    speed_rpm : float
        Shaft speed reference magnitude [rpm].
    phase : float
        Duration of each phase [s].
    order : sequence of str, optional
        Cylinder of each phase (default: the first two cylinders, twice).

    Returns
    -------
    Schedule
        The schedule (shaft-speed reference and valve commands).
    """
    topo = iehec_topology(system)
    names = [c.name for c in topo.cylinders]
    order = list(order) if order is not None else [names[0], names[-1], names[0], names[-1]]
    omega = speed_rpm * 2.0 * math.pi / 60.0
    seen: dict[str, int] = {}
    speed, valves = [], {f"{v}.U_in": [] for c in topo.cylinders for v in c.valves}
    for cyl in order:
        speed.append(omega if seen.get(cyl, 0) % 2 == 0 else -omega)
        seen[cyl] = seen.get(cyl, 0) + 1
        active = set(topo.cylinder(cyl).valves)
        for v in valves:
            valves[v].append(topo.u_max if v[:-len(".U_in")] in active else 0.0)
    return Schedule(np.arange(len(order)) * phase, {f"{topo.pump}.omega_ref": speed, **valves})


def fmpy_input(schedule: Schedule, input_names: Sequence[str], nominal: Sequence[float],
               duration: float) -> np.ndarray:
    """The schedule as FMPy's input table: every switch a repeated time (a step, not a ramp).

    Parameters
    ----------
    schedule : Schedule
        Piecewise-constant inputs.
    input_names : sequence of str
        All inputs of the FMU (those not in the schedule hold ``nominal``).
    nominal : sequence of float
        Their nominal values.
    duration : float
        Simulated time after the schedule's first time [s].

    Returns
    -------
    numpy.ndarray
        A structured array with a ``time`` field and one field per input.
    """
    rows = schedule.input_matrix(list(input_names), np.asarray(nominal, float))
    t0 = float(schedule.times[0])
    edges = [*schedule.times.tolist(), t0 + duration]
    table = []
    for k in range(len(rows)):
        a, b = edges[k], min(edges[k + 1], t0 + duration)
        if a >= t0 + duration:
            break
        table += [(a, *rows[k]), (b, *rows[k])]
    dtype = [("time", float)] + [(n, float) for n in input_names]
    return np.array(table, dtype=dtype)


def validate_with_fmpy(path: str | Path) -> list[str]:
    """FMPy's validation problems of an FMU (empty: valid).

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` archive.

    Returns
    -------
    list of str
        The problems FMPy reports.
    """
    return list(_fmpy().validation.validate_fmu(str(path)))


def simulate_with_fmpy(path: str | Path, schedule: Schedule | None, duration: float, *,
                       start_values: Mapping[str, float] | None = None, rtol: float | None = None,
                       output: Sequence[str] | None = None, output_interval: float = 1e-3,
                       fmi_type: str = "ModelExchange"):
    """Simulate an FMU with FMPy (CVode for Model Exchange) on a schedule.

    Parameters
    ----------
    path : str or path-like
        The FMU.
    schedule : Schedule or None
        Inputs (None: the start values).
    duration : float
        Simulated time [s].
    start_values : mapping, optional
        Parameter (or state start) values by name.
    rtol : float, optional
        Relative tolerance (default: the FMU's default experiment).
    output : sequence of str, optional
        Variables to record (default: FMPy's choice, the outputs).
    output_interval : float
        Output spacing [s].
    fmi_type : str
        ``"ModelExchange"`` or ``"CoSimulation"`` (then ``output_interval`` is the communication step).

    Returns
    -------
    numpy.ndarray
        FMPy's structured result (field ``time`` and one per variable).
    """
    fmpy = _fmpy()
    md = fmpy.read_model_description(str(path))
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    table = None
    if schedule is not None:
        table = fmpy_input(schedule, [v.name for v in inputs], [float(v.start) for v in inputs], duration)
    t0 = float(schedule.times[0]) if schedule is not None else 0.0
    return fmpy.simulate_fmu(str(path), start_time=t0, stop_time=t0 + duration, input=table,
                             start_values=dict(start_values or {}), relative_tolerance=rtol, output=output,
                             output_interval=output_interval, fmi_type=fmi_type, validate=False)
