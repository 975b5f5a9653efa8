"""Sensitivity of the IEHEC's energy saving to the payload, the on/off valve size and the valve
dwell time of the alternation (sweeps on the local process pool)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iehec_ocp.apps.plotting import new_figure, save_figure
from iehec_ocp.apps.report import Artifact
from iehec_ocp.apps.sweep.engine import SweepSpec, run_sweep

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


def run(out: Path, quick: bool) -> list[Artifact]:
    """One sweep per axis (others at their defaults); a figure and a table each."""
    arts = []
    for axis, (coarse, fine, label) in AXES.items():
        spec = SweepSpec(name=axis, function="iehec_ocp.apps.sweep.cases:comparison_energy",
                         grid={axis: coarse if quick else fine})
        res = run_sweep(spec, progress=False)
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
