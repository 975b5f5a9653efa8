"""Sensitivity of the IEHEC's energy saving to the payload, the on/off valve size and the valve
dwell time of the alternation (sweeps on the local process pool).

Each case is computed once: the default point, shared by the three axes and by the comparison
study, is computed here in the report's process (from the report's memo of simulations when the
comparison study ran before), the other cases of all axes as one sweep."""

from __future__ import annotations

import inspect
import time
from pathlib import Path

import numpy as np

from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.apps.report import Artifact
from iehec_ocp.apps.sweep.cases import comparison_energy
from iehec_ocp.apps.sweep.engine import SweepSpec, run_sweep
from iehec_ocp.apps.sweep.results import SweepResult

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Sensitivity: energy saving vs payload mass, valve size and valve period"
ORDER = 50
MODELS = [str(ROOT / "models" / "iehec_mass.toml"), str(ROOT / "models" / "conventional_mass.toml")]

AXES = {
    "mass": ([100.0, 500.0, 900.0], [50.0, 200.0, 350.0, 500.0, 650.0, 800.0, 1000.0], "payload on each cylinder [kg]"),
    "onoff_q_nom_lpm": ([20.0, 30.0, 45.0], [15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0],
                        "on/off valve size, Q_N at 35 bar [L/min]"),
    "valve_period": ([0.05, 0.1, 0.2], [0.05, 0.075, 0.1, 0.15, 0.2, 0.25],
                     "valve dwell time, the alternation period [s]"),
}


FUNCTION = "iehec_ocp.apps.sweep.cases:comparison_energy"
#: The default point of every axis: the case function's defaults (the comparison study's run).
DEFAULTS = {k: v.default for k, v in inspect.signature(comparison_energy).parameters.items() if k in AXES}


def _axis_results(quick: bool) -> dict[str, SweepResult]:
    """Every axis's sweep, each case computed once: the default point (on every axis) is computed in
    this process, where the report's memo already holds the comparison study's runs of it, and the
    other cases of all three axes run as one sweep on the process pool."""
    grids = {axis: coarse if quick else fine for axis, (coarse, fine, _) in AXES.items()}
    others = [{axis: v} for axis, values in grids.items() for v in values if v != DEFAULTS[axis]]
    res = run_sweep(SweepSpec(name="sensitivity", function=FUNCTION, cases=others), progress=False)
    t0 = time.perf_counter()
    try:
        default = {**comparison_energy(), "status": "ok", "error": ""}
    except Exception as exc:  # noqa: BLE001 - a failed case is a row, as in run_sweep
        default = {**{k: float("nan") for k in res.output_names}, "status": "failed",
                   "error": f"{type(exc).__name__}: {exc}"}
    default["wall_time_s"] = time.perf_counter() - t0
    by_case = {next(iter(c.items())): row for c, row in zip(others, res.rows, strict=True)}
    reserved = ("status", "error", "wall_time_s")
    outputs = list(dict.fromkeys([*res.output_names, *(k for k in default if k not in reserved)]))
    out = {}
    for axis, values in grids.items():
        rows = []
        for k, v in enumerate(values):
            row = default if v == DEFAULTS[axis] else by_case[axis, v]
            rows.append({"case_id": k, axis: v, **{c: row.get(c, float("nan")) for c in (*outputs, *reserved)}})
        out[axis] = SweepResult(rows, ["case_id", axis, *outputs, *reserved], [axis], outputs, axis)
    return out


def run(out: Path, quick: bool) -> list[Artifact]:
    """One sweep per axis (others at their defaults); a figure and a table each."""
    arts = []
    for axis, res in _axis_results(quick).items():
        label = AXES[axis][2]
        table = res.to_csv(out / f"sweep_{axis}.csv")
        ok = [r for r in res.rows if r["status"] == "ok"]
        x = np.array([r[axis] for r in ok])
        fig, ax = new_figure(height=3.0)
        a = ax[0, 0]
        a.plot(x, [100 * r["saving"] for r in ok], "o-", label="saving of the IEHEC circuit")
        a.set(xlabel=label, ylabel="energy saving [%]",
              title=f"Energy saving vs {label.split(' [')[0]} (comparison cycle, thesis 7.4)")
        b = a.twinx()
        b.plot(x, [r["E_iehec_kJ"] for r in ok], "s--", color="C1", label="IEHEC energy")
        b.plot(x, [r["E_conventional_kJ"] for r in ok], "^--", color="C2", label="conventional energy")
        b.set_ylabel("electric energy [kJ]")
        a.legend(loc="upper left", fontsize=8)
        b.legend(loc="lower right", fontsize=8)
        files = save_figure(fig, out / f"sensitivity_{axis}")
        arts.append(Artifact("figure", files[0], f"Energy saving of the IEHEC circuit over the conventional one "
                             f"and both energies vs {label}."))
        arts.append(Artifact("table", table, f"Sweep over {label}: one row per case ({len(res.failed)} failed)."))
    return arts
