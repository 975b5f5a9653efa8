"""Benchmark of energy-optimal switching on the log crane (issue 12), printed in one run.

``python benchmarks/bench_crane_ocp.py [--cycles crane_comparison crane_tip_path] [--mass-matrix implicit]``

``--mass-matrix`` overrides the problem files' ``[solver] mass_matrix`` (``explicit``: the crane's
closed-form ``solve(M, Q)``, the default; ``implicit``: ``M(q) qdd = Q`` as collocation defects).

For each crane cycle (``design/ocp_<cycle>.toml``, 250 kg log), on the full crane model at its
recommended tolerances (rtol 1e-6, atol 1e-7):

* the references on the same cycle, each timed: the thesis's 100 ms alternation with the
  crane-tuned velocity PI (``design/velocity_pi_crane_tuned.toml``, the baseline the ratio is
  taken against), the sequential few-switch schedule with the same PI, the Cartesian joystick
  controller's flow-proportional time sharing (section 5.5: on the tip-path cycle its own tip line;
  on a cycle of cylinder targets the same duties on the straight cylinder paths,
  :func:`~iehec_ocp.ocp.baselines.flow_sharing_baseline`), the conventional valve-controlled circuit
  with the crane load
  (``models/conventional_crane.toml``);
* the optimiser (:func:`~iehec_ocp.ocp.solve.solve_problem`), wall time from start to a
  verified schedule, its energy, the physical bound (potential energy of boom, jib, extension and
  log over the drive efficiencies), the targets on the full model and the energy balance;
* the issue's checks (comparison cycle: verified in < 120 s, targets met, >= 40 % less IEHEC
  electric energy than the thesis alternation, below the sequential and joystick references,
  never below the bound); when the optimiser fails, what failed (the solver's message).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.baselines import flow_sharing_baseline
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import reference_schedules
from iehec_ocp.ocp.problem import MASS_MATRIX_FORMS, load_problem
from iehec_ocp.ocp.solve import OcpError
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.joystick_cycles import joystick_simulation, path_tracking_error
from iehec_ocp.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]


def _kj(x: float) -> str:
    return "     n/a" if x is None or not math.isfinite(x) else f"{x / 1e3:8.3f}"


def _errs(errors: dict) -> str:
    return ", ".join(f"{k} {e * 1e3:+.1f}" for k, e in errors.items())


def joystick_reference(ocp: Ocp) -> dict:
    """The joystick line of section 5.5 under the Cartesian layer (flow-proportional time sharing) on
    the full crane model with the problem's payload: IEHEC energy, bound, path error, wall time."""
    t0 = time.perf_counter()
    system, cycle = joystick_simulation(ocp.plant, ocp.gains)
    params = system.params_with({k: float(ocp.params[ocp.plant.param_index[k]]) for k in ("load.payload_mass",)})
    res = Simulator(system, dt_out=2e-3).run(cycle.schedule, cycle.duration, params=params)
    acc = energy_account(res)
    err = path_tracking_error(res, cycle)
    far = float(np.hypot(*(cycle.end - cycle.start)))
    return {"energy": acc.electric.get("iehec", math.nan), "bound": acc.bound, "wall": time.perf_counter() - t0,
            "path_error": err, "duration": cycle.duration, "length": far}


def flow_sharing_reference(ocp: Ocp, s) -> dict:
    """The joystick layer's flow-proportional time sharing on a cycle of cylinder targets
    (:func:`~iehec_ocp.ocp.baselines.flow_sharing_baseline`): IEHEC energy, bound, targets, wall time."""
    t0 = time.perf_counter()
    ver, _ = flow_sharing_baseline(s.plant, s.problem, s.x0, s.params, gains=ocp.gains)
    return {"energy": ver.energy_iehec, "bound": ver.bound, "wall": time.perf_counter() - t0,
            "errors": ver.target_errors, "met": ver.targets_met}


def bench_cycle(name: str, mass_matrix: str | None = None) -> dict:
    """References and the optimiser on ``design/ocp_<name>.toml`` (or a problem file); the issue's checks printed.

    Parameters
    ----------
    name : str
        A cycle name (``design/ocp_<name>.toml``) or a problem file.
    mass_matrix : str, optional
        Overrides the problem's ``[solver] mass_matrix``.

    Returns
    -------
    dict
        Name, wall time, verified energy and the checks (or what failed).
    """
    prob = load_problem(name if name.endswith(".toml") else ROOT / "design" / f"ocp_{name}.toml")
    if mass_matrix is not None:
        prob = prob.with_(mass_matrix=mass_matrix)
    plant = load_model(prob.model).system
    conventional = load_model(prob.conventional_model).system if prob.conventional_model else None
    print(f"== {name}: {prob.horizon:g} s, {prob.n_slots} slots, payload {prob.payload} kg, gains "
          f"{Path(prob.gains).name if prob.gains else 'default'}, mass matrix {prob.mass_matrix}", flush=True)
    ocp = Ocp(plant, prob, conventional=conventional, gains=load_gains(prob.gains) if prob.gains else None)
    for t in ocp.problem.targets:
        print(f"   target {t.cylinder} = {t.position * 1e3:.1f} mm at {t.time:g} s "
              f"(tolerance {t.tolerance * 1e3:.2f} mm)")
    t0 = time.perf_counter()
    setup = ocp.setup(log=lambda m: None)
    refs = reference_schedules(setup)
    t_refs = time.perf_counter() - t0
    joy = joystick_reference(ocp) if prob.tip_targets else flow_sharing_reference(ocp, setup)
    t0 = time.perf_counter()
    sol, failure = None, ""
    try:
        sol = ocp.solve(log=lambda m: print("   ", m, flush=True))
    except OcpError as exc:
        failure = str(exc)
    wall = time.perf_counter() - t0
    thesis, seq, conv = refs.thesis, refs.sequential, refs.conventional
    print("   IEHEC electric energy [kJ] (full crane model, recommended tolerances)")
    rows = [("thesis alternation + crane PI", thesis.energy_iehec, thesis.bound, thesis.targets_met),
            ("sequential few-switch + crane PI", seq.energy_iehec, seq.bound, seq.targets_met)]
    if prob.tip_targets:
        rows.append(("joystick line, flow time sharing", joy["energy"], joy["bound"], None))
    else:
        rows.append(("joystick flow time sharing, cylinder paths", joy["energy"], joy["bound"], joy["met"]))
    if conv is not None:
        rows.append(("conventional valve circuit (all electric)", conv.energy, math.nan,
                     all(abs(e) <= t.tolerance for e, t in zip(conv.target_errors.values(), prob.targets,
                                                                strict=False))))
    if sol is not None:
        v = sol.verification
        rows.append(("optimal schedule, verified", v.energy_iehec, v.bound, v.targets_met))
    print(f"   {'':44s} {'energy':>8s} {'bound':>8s}  targets")
    for label, e, b, met in rows:
        print(f"   {label:44s} {_kj(e)} {_kj(b)}  {'-' if met is None else ('met' if met else 'MISSED')}")
    print("   reference errors (mm): thesis " + _errs(thesis.target_errors) + "; sequential "
          + _errs(seq.target_errors))
    if conv is not None:
        print("   conventional errors (mm): " + _errs(conv.target_errors))
    if prob.tip_targets:
        print(f"   joystick line: {joy['length']:.2f} m out and back in {joy['duration']:g} s, path error "
              f"{joy['path_error']}")
    else:
        print("   joystick flow sharing errors (mm): " + _errs(joy["errors"]))
    print(f"   wall [s]: references {t_refs:.1f}" + f", joystick {joy['wall']:.1f}"
          + f", optimiser {wall:.1f} (ratio optimiser / references {wall / max(t_refs, 1e-9):.1f})")
    if sol is None:
        print(f"   optimiser FAILED: {failure}")
        return {"name": name, "failed": failure, "thesis": thesis.energy_iehec, "sequential": seq.energy_iehec}
    v = sol.verification
    print(sol.table())
    saving = 1 - v.energy_iehec / thesis.energy_iehec
    checks = {"verified schedule < 120 s": wall < 120, "targets met on the full crane model": v.targets_met,
              "constraints met on the full crane model": v.feasible,
              "never below the physical bound": v.energy_iehec >= v.bound,
              "below the sequential reference": v.energy_iehec < seq.energy_iehec,
              "energy balance closes to 1e-4": v.balance < 1e-4}
    if "comparison" in name:
        checks[">= 40 % less than the thesis alternation"] = saving >= 0.40
    checks["below the joystick reference"] = v.energy_iehec < joy["energy"]
    for k, ok in checks.items():
        print(f"   [{'ok' if ok else 'MISSED'}] {k}")
    print(f"   saving against the thesis alternation {100 * saving:.1f} %, balance {v.balance:.1e}")
    return {"name": name, "wall": wall, "verified": v.energy_iehec, "checks": checks}


def main() -> None:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="+", default=["crane_comparison", "crane_tip_path"])
    ap.add_argument("--mass-matrix", choices=MASS_MATRIX_FORMS, default=None,
                    help="override the problem files' [solver] mass_matrix")
    args = ap.parse_args()
    for name in args.cycles:
        bench_cycle(name, args.mass_matrix)


if __name__ == "__main__":
    main()
