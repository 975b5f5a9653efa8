"""Study: the IEHEC circuit driving the log crane (thesis 5.5, 7.2).

Runs on ``models/iehec_crane.toml`` (the circuit of ``iehec_mass.toml`` with
the crane of thesis chapter 4 as its load):

* the thesis cycle (section 7.1: +-0.1 m/s, direction reversed every 5 s,
  valves alternating every 100 ms; the co-simulation of section 7.2);
* the comparison-style cycle (section 7.4: each cylinder 0.2 m in 5 s and
  back, valves alternating; velocity references only, as in the
  co-simulation);
* the joystick line (section 5.5, Fig. 5.5): the tip 1 m along a straight
  line and back through the Cartesian layer, in several variants (valve
  split, valve period, position feedback, PI gains) for the table;
* in the full run also the thesis and comparison cycles with softer PI
  gains (:data:`CRANE_GAINS`, tuned on the crane by
  ``iehec-ocp tune design/tune_velocity_pi_crane.toml``: MIGO gives a pure
  integral controller) next to those of
  ``--gains`` (default ``design/thesis_pi.toml``);

and writes into ``--out DIR``: ``crane_cycles.csv`` (one row per run: wall
time, steps, energy account, balance residual, travel, path-tracking error),
``energy_<run>.csv`` and the figures (``figures/``: thesis Fig. 7.7-7.9
analogues, crane poses and, for the joystick runs, the tip path).

Run:  python studies/crane_cycles.py --out out/crane [--quick] [--rtol 1e-6 --atol 1e-7]

``--quick`` shortens every cycle (thesis 4 s, comparison 2 x 2 s, a 0.5 m
line) and runs only the default joystick variant.  The default tolerances are
the crane's (rtol 1e-6, atol 1e-7 on the scaled states): with the crane-tuned
gains they are within 0.02 mm of rtol 1e-8.  With the thesis gains the boom
rings between the relief and cavitation and the runs do not converge at any
tolerance (1e-9 and 1e-10 differ by 16 mm on the comparison cycle): those rows
are one of many equally valid trajectories, not a converged result.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from iehec_ocp.apps.crane_figures import crane_figures
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.joystick import cartesian_control, crane_values
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.joystick_cycles import joystick_line_cycle, path_tracking_error, travel_cycle
from iehec_ocp.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]

#: Softer velocity-PI gains for the crane (a third of design/thesis_pi.toml): the thesis gains
#: were set for 500 kg masses; on the crane's booms they make the tilt loop ring in every
#: valve window (see the table).  Not a tuned design, a demonstration of the sensitivity.
CRANE_GAINS = load_gains(ROOT / "design" / "velocity_pi_crane_tuned.toml")  # iehec-ocp tune on the crane

#: Joystick variants: (name, split, valve period [s], position gain [1/s], gains key).
VARIANTS = [
    ("joystick", "flow", 0.5, 1.0, "file"),  # the defaults of joystick_simulation
    ("joystick_crane_tuned", "flow", 0.5, 1.0, "crane"),
    ("joystick_thesis_alternation", "alternate", 0.1, 0.0, "file"),
    ("joystick_flow_T100ms", "flow", 0.1, 0.0, "file"),
    ("joystick_flow_T500ms", "flow", 0.5, 0.0, "file"),
    ("joystick_flow_T100ms_K1", "flow", 0.1, 1.0, "file"),
    ("joystick_crane_tuned_T100ms", "flow", 0.1, 1.0, "crane"),
]


def _row(name: str, result, wall: float, description: str) -> dict:
    acc = energy_account(result)
    el = acc.electric.get("total", 0.0)
    row = {
        "run": name, "description": description,
        "duration_s": float(result.t[-1] - result.t[0]), "wall_s": wall,
        "steps": result.stats.get("nsteps", 0),
        "E_electric_kJ": el / 1e3, "E_iehec_drawn_kJ": acc.electric_drawn / 1e3,
        "E_iehec_regenerated_kJ": acc.electric_regenerated / 1e3,
        "loss_throttling_kJ": acc.losses.get("throttling", 0.0) / 1e3,
        "loss_relief_kJ": acc.losses.get("relief", 0.0) / 1e3,
        "loss_conversion_kJ": acc.losses.get("conversion", 0.0) / 1e3,
        "dE_potential_kJ": acc.stored["potential"] / 1e3,
        "bound_kJ": acc.bound / 1e3,
        "residual_J": acc.residual, "relative_residual": acc.relative_residual,
        "residual_over_electric": abs(acc.residual) / max(abs(el), 1e-12),
        "P_el_max_kW": float(np.max(result["iehec.P_el"])) / 1e3,
    }
    for s in ("lift", "tilt"):
        x = result[f"{s}.x"]
        row[f"{s}_travel_mm"] = float(x.max() - x.min()) * 1e3
        row[f"{s}_end_mm"] = float(x[-1]) * 1e3
    return row, acc


def main(argv: list[str] | None = None) -> int:
    """Run the study (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/crane_cycles", help="output folder")
    ap.add_argument("--model", default=str(ROOT / "models" / "iehec_crane.toml"))
    ap.add_argument("--gains", default=str(ROOT / "design" / "thesis_pi.toml"))
    ap.add_argument("--rtol", type=float, default=None,
                    help="integrator relative tolerance (default: the crane's converged one, 1e-6)")
    ap.add_argument("--atol", type=float, default=None,
                    help="absolute tolerance of the scaled states (default: the crane's, 1e-7; RTOL with --rtol)")
    ap.add_argument("--quick", action="store_true", help="short cycles, one joystick variant")
    args = ap.parse_args(argv)
    out = Path(args.out)
    fig_dir = out / "figures"
    out.mkdir(parents=True, exist_ok=True)

    plant = load_model(args.model).system
    topo = iehec_topology(plant)
    gains = {"file": load_gains(args.gains), "crane": CRANE_GAINS}
    loops = {k: close_velocity_loop(plant, g) for k, g in gains.items()}
    crane = crane_values(plant)
    sims = {k: Simulator(lp, rtol=args.rtol, atol=args.atol) for k, lp in loops.items()}
    rows = []

    thesis = thesis_cycle(topo, duration=4.0 if args.quick else 20.0)
    comparison = travel_cycle(topo, travel=0.08 if args.quick else 0.2, stroke_time=2.0 if args.quick else 5.0)
    runs = [("thesis", thesis, "file"), ("comparison", comparison, "file")]
    if not args.quick:
        runs += [("thesis_crane_tuned", thesis, "crane"), ("comparison_crane_tuned", comparison, "crane")]
    for name, cyc, gkey in runs:
        t0 = time.perf_counter()
        r = sims[gkey].run(cyc.schedule, cyc.duration)
        wall = time.perf_counter() - t0
        row, acc = _row(name, r, wall, f"{cyc.description}; PI kp {gains[gkey].kp:g}, ki {gains[gkey].ki:g}")
        acc.to_csv(out / f"energy_{name}.csv")
        if gkey == "file":
            crane_figures(r, fig_dir, prefix=f"{name}_", label=f"{name} cycle")
        rows.append(row)
        print(f"{name:<28} {cyc.duration:5.1f} s in {wall:5.2f} s wall, E_el {row['E_electric_kJ']:7.2f} kJ,"
              f" residual {row['residual_over_electric']:.1e} of E_el")

    variants = VARIANTS[:1] if args.quick else VARIANTS
    length = 0.5 if args.quick else 1.0
    cart = {}
    for name, split, period, k_pos, gkey in variants:
        if (k_pos, gkey) not in cart:
            cart[k_pos, gkey] = Simulator(cartesian_control(loops[gkey], position_gain=k_pos),
                                          rtol=args.rtol, atol=args.atol)
        cyc = joystick_line_cycle(topo, crane, length=length, split=split, valve_period=period)
        t0 = time.perf_counter()
        r = cart[k_pos, gkey].run(cyc.schedule, cyc.duration)
        wall = time.perf_counter() - t0
        row, acc = _row(name, r, wall, cyc.description + f", position gain {k_pos:g} 1/s; PI kp "
                        f"{gains[gkey].kp:g}, ki {gains[gkey].ki:g}")
        err = path_tracking_error(r, cyc)
        row.update({"max_cross_track_mm": err.max_cross_track * 1e3,
                    "rms_cross_track_mm": err.rms_cross_track * 1e3,
                    "max_position_error_mm": err.max_position_error * 1e3,
                    "final_error_mm": err.final_error * 1e3, "reach": err.reach})
        acc.to_csv(out / f"energy_{name}.csv")
        if name in ("joystick", "joystick_crane_tuned"):
            crane_figures(r, fig_dir, cycle=cyc, prefix=f"{name}_", label=name.replace("_", " "))
        rows.append(row)
        print(f"{name:<28} {cyc.duration:5.1f} s in {wall:5.2f} s wall, path error max "
              f"{row['max_cross_track_mm']:6.1f} mm, RMS {row['rms_cross_track_mm']:5.1f} mm, reach "
              f"{err.reach:.2f}, residual {row['residual_over_electric']:.1e} of E_el")

    keys = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "crane_cycles.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    print(f"wrote {out / 'crane_cycles.csv'}, energy_*.csv and {len(list(fig_dir.glob('*.png')))} "
          f"figures (PNG + PDF) in {fig_dir}")
    return 0


TITLE = "The crane: thesis and comparison cycles, joystick line (thesis 5.5, 7.2)"
ORDER = 40
MODELS = [str(ROOT / "models" / "iehec_crane.toml")]
_CAPTIONS = {
    "fig7_7_positions": "piston positions (thesis Fig. 7.7)",
    "fig7_8_velocities": "piston velocities (thesis Fig. 7.8)",
    "fig7_9_power": "IEHEC power (thesis Fig. 7.9)",
    "crane_poses": "the crane at poses along the cycle (cf. thesis Fig. 4.4)",
    "tip_path": "tip path against the commanded straight line (section 5.5)",
}


def run(out: Path, quick: bool):
    """Report entry point: run :func:`main` and list its figures and tables."""
    from iehec_ocp.apps.report import Artifact

    main(["--out", str(out)] + (["--quick"] if quick else []))
    arts = []
    for png in sorted((out / "figures").glob("*.png")):
        key = next((k for k in _CAPTIONS if png.stem.endswith(k)), None)
        run_name = png.stem[: -len(key)].rstrip("_") if key else png.stem
        what = _CAPTIONS.get(key, png.stem)
        arts.append(Artifact("figure", png, f"Crane, {run_name.replace('_', ' ')}: {what}."))
    for csv_path in sorted(out.glob("*.csv")):
        arts.append(Artifact("table", csv_path, f"Crane study table {csv_path.stem.replace('_', ' ')} "
                             "(energies in the file's units, J or kJ)."))
    return arts


if __name__ == "__main__":
    raise SystemExit(main())
