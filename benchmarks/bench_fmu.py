"""Benchmark of the FMU export (issue 17): build time, FMPy simulation time of the open-loop 8 s run
against ``iehec-ocp simulate`` in-process, and the Hopsan figure; with the agreement.

The run: shaft speed +-1500 rpm, 2 s each on lift, tilt, lift, tilt (each cylinder lifted, then
lowered; the lift reaches its end stop against the 250 bar relief in the third phase), on
``models/iehec_mass.toml``.  The reference for the agreement is ``iehec-ocp simulate MODEL --schedule F
--rtol R`` itself (its results.csv); the timing of ours is ``Simulator.run`` in this process.
Hopsan's 0.10 s (1e-4 s fixed step, same circuit) is a figure quoted in the issue, not run here.

Run:  python benchmarks/bench_fmu.py [--model models/iehec_mass.toml] [--repeat 3]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import numpy as np

from iehec_ocp.apps.cli import main as cli_main
from iehec_ocp.apps.fmu.export import export_fmu
from iehec_ocp.apps.fmu.fmpy_run import open_loop_schedule, simulate_with_fmpy, validate_with_fmpy
from iehec_ocp.io.model_file import load_model
from iehec_ocp.simulation.simulator import Simulator

HOPSAN_SECONDS = 0.10  # quoted in issue 17: Hopsan, 1e-4 s fixed step, the same circuit


def best_of(fn, repeat: int):
    """(best wall time [s], last result) of ``repeat`` calls."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def cli_reference(model: str, schedule_csv: Path, rtol: float, out: Path) -> dict[str, np.ndarray]:
    """Run ``iehec-ocp simulate --schedule`` and read its results.csv."""
    code = cli_main(["simulate", model, "--schedule", str(schedule_csv), "--duration", "8", "--rtol", str(rtol),
                     "--no-figures", "--quiet", "--out", str(out)])
    assert code == 0, code
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], float)
    return {name: data[:, j] for j, name in enumerate(rows[0])}


def agreement(fmu: dict, ref: dict) -> tuple[float, float]:
    """Largest position difference [mm] and final electric energy difference [%]."""
    pos = max(np.abs(np.interp(fmu["time"], ref["t"], ref[n]) - fmu[n]).max() for n in ("lift.x", "tilt.x"))
    e_ref = ref["E.electric.total"][-1]
    return 1e3 * pos, 100 * (fmu["E.electric.total"][-1] - e_ref) / abs(e_ref)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", default="models/iehec_mass.toml")
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs for the timings")
    args = ap.parse_args()
    plant = load_model(args.model).system
    schedule = open_loop_schedule(plant)
    out = ["lift.x", "tilt.x", "E.electric.total"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        builds = {}
        for kind in ("me", "both"):
            builds[kind] = export_fmu(args.model, tmp / f"bench_{kind}.fmu", kind=kind)
        fmu = builds["both"].path
        assert validate_with_fmpy(fmu) == [], "FMPy finds the FMU invalid"
        csv_path = schedule.to_csv(tmp / "open_loop.csv")
        refs = {r: cli_reference(args.model, csv_path, r, tmp / f"ref{r:g}") for r in (1e-4, 1e-6, 1e-9)}

        print(f"FMU build ({args.model}, gcc -O1):")
        for kind, b in builds.items():
            s = b.seconds
            print(f"  {kind:5s} {s['total']:6.2f} s  (CasADi code generation {s['codegen']:.2f} s, compile "
                  f"{s['compile']:.2f} s, pack {s['pack']:.2f} s)")
        print("\nopen-loop 8 s run (+-1500 rpm; lift, tilt, lift, tilt), best of "
              f"{args.repeat}; agreement with `iehec-ocp simulate` at rtol 1e-9:")
        print(f"  {'run':58s} {'wall [s]':>9s} {'pos [mm]':>9s} {'energy [%]':>10s}")
        rows = []
        for rtol in (1e-4, 1e-6):
            sim = Simulator(plant, rtol=rtol, atol=rtol)
            t, _ = best_of(lambda s=sim: s.run(schedule, 8.0), args.repeat)
            rows.append((f"iehec-ocp simulate in-process (CVODES, rtol {rtol:g})", t, refs[rtol]))
        for rtol in (1e-4, 1e-6):
            t, res = best_of(lambda r=rtol: simulate_with_fmpy(fmu, schedule, 8.0, rtol=r, output=out,
                                                               output_interval=0.01), args.repeat)
            rows.append((f"FMPy CVode, Model Exchange FMU (rtol {rtol:g})", t, res))
        for label, start, step in (("Rodas3 rtol 1e-6, 10 ms steps", {}, 0.01),
                                   ("Rodas3 rtol 1e-6, 1 ms steps", {}, 1e-3),
                                   ("Rodas3 fixed 1e-4 s, 1 ms steps", {"solver.fixed_step": 1e-4}, 1e-3)):
            t, res = best_of(lambda s=start, h=step: simulate_with_fmpy(
                fmu, schedule, 8.0, start_values=s, output=out, output_interval=h, fmi_type="CoSimulation"),
                args.repeat)
            rows.append((f"FMPy, Co-Simulation FMU ({label})", t, res))
        for label, t, res in rows:
            data = res if isinstance(res, dict) else {n: res[n] for n in res.dtype.names}
            if "time" not in data:
                data["time"] = data["t"]
            pos, energy = agreement(data, refs[1e-9])
            print(f"  {label:58s} {t:9.3f} {pos:9.3f} {energy:10.4f}")
        print(f"  {'Hopsan (issue 17 figure; 1e-4 s fixed step; not run here)':58s} {HOPSAN_SECONDS:9.3f}")
        pos, energy = agreement({"time": refs[1e-6]["t"], **refs[1e-6]}, refs[1e-9])
        me6 = simulate_with_fmpy(fmu, schedule, 8.0, rtol=1e-6, output=out, output_interval=0.01)
        pos6, e6 = agreement(me6, refs[1e-6])
        print(f"\nFMPy CVode (rtol 1e-6) against `iehec-ocp simulate --rtol 1e-6`: {pos6:.4f} mm in positions, "
              f"{e6:+.4f} % in energy (limits 0.1 mm, 0.5 %)")


if __name__ == "__main__":
    main()
