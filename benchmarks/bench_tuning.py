"""Benchmark of the envelope tuning of the velocity PI (issue 14).

``python benchmarks/bench_tuning.py [--spec design/tune_velocity_pi.toml] [--no-tune] [--seed 7]``

0. the baseline: the grid tuning of the same spec without its ``[envelope]`` (MIGO on the
   ``[grid]`` points at one speed, as ``iehec-ocp tune`` did before issue 14), timed, and its gains
   certified over the envelope like the others;
1. tunes over the envelope of the spec (``iehec-ocp tune`` without the nonlinear verification and
   without writing files): tuning time and certificate of the single gain set and of the schedule;
2. certifies the *committed* gains file (the spec's ``output``, ``design/velocity_pi_tuned.toml``)
   and schedule file independently: a fresh worst-case search (another seed) over the whole
   envelope at nominal parameters and at every corner of the uncertainty box, started from a fresh
   boundary search for the folds of the steady state (the critical load band's edges; the folds do
   not depend on the gains, so the schedule's certificate reuses the gains'), and checks the
   issue's targets: ``Ms <= 1.4`` over the envelope at nominal parameters, ``<= 1.5`` at every
   corner; the worst points are re-checked with python-control's loop metrics.

Wall times are for whatever the machine gives (the reference numbers are on 2 shared cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings
from pathlib import Path

from iehec_ocp.analysis.frequency import loop_metrics
from iehec_ocp.control.gain_schedule import load_schedule
from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.tuning.envelope_run import binding_corners, envelope_problem
from iehec_ocp.tuning.envelope_spec import refine_options
from iehec_ocp.tuning.robust import certify, folds_of, gains_function, tune_envelope
from iehec_ocp.tuning.run import run_tuning
from iehec_ocp.tuning.schedule_design import tune_schedule
from iehec_ocp.tuning.spec import load_tuning_spec

ROOT = Path(__file__).resolve().parents[1]


def baseline(spec) -> float:
    """Step 0: the grid tuning (no envelope, no verification), timed; its certificate over the envelope."""
    t0 = time.perf_counter()
    res = run_tuning(dataclasses.replace(spec, envelope=None), verify=False, progress=False)
    t_grid = time.perf_counter() - t0
    g = res.design.gains
    print(f"== baseline: grid MIGO on {len(res.points)} points at {spec.speed} m/s: Kp = {g.kp:.4g}, Ki = {g.ki:.4g}, "
          f"worst Ms on its grid {max(m.Ms for m in res.metrics):.4f}; tuning time {t_grid:.1f} s")
    problem = envelope_problem(spec, load_model(spec.model).system)
    cert = certify(problem, g, refine_options(spec.refine, spec.envelope.grid))
    print("   the baseline gains over the envelope:")
    print(cert.table())
    return t_grid


def tune(spec, t_baseline: float, schedule: bool) -> None:
    """Step 1: the tuning itself, timed, against the baseline's time."""
    problem = envelope_problem(spec, load_model(spec.model).system)
    options = refine_options(spec.refine, spec.envelope.grid)
    t0 = time.perf_counter()
    design, cert = tune_envelope(problem, options, progress=True)
    t_gains = time.perf_counter() - t0
    print(cert.table())
    print(f"== tuning time, single gain set: {t_gains:.1f} s ({cert.n_trims} trims); baseline grid tuning "
          f"{t_baseline:.1f} s; ratio {t_gains / t_baseline:.1f}x")
    if not schedule:
        return
    if spec.schedule is not None:
        t0 = time.perf_counter()
        _, sc = tune_schedule(problem, design.gains, options, spec.schedule.grid, corners=binding_corners(cert),
                              folds=folds_of(cert), progress=True)
        print(sc.table())
        print(f"== tuning time, schedule: {time.perf_counter() - t0:.1f} s")


def check_committed(spec, seed: int) -> bool:
    """Step 2: an independent certificate of the committed files."""
    system = load_model(spec.model).system
    options = dataclasses.replace(refine_options(spec.refine, spec.envelope.grid), seed=seed, final_factor=3)
    ok = True
    files = [("gains", spec.output, load_gains)]
    if spec.schedule is not None and spec.schedule.output is not None and spec.schedule.output.exists():
        files.append(("schedule", spec.schedule.output, load_schedule))
    folds = None  # the boundary search does not depend on the gains: the first file's serves the second
    for label, path, load in files:
        problem = envelope_problem(spec, system)  # fresh: no points of the tuning run
        gains = load(path)
        t0 = time.perf_counter()
        cert = certify(problem, gains, options, seed=seed, folds=folds, refresh=folds is None)
        folds = folds_of(cert)
        print(f"\n== committed {label} ({path.relative_to(ROOT)}), fresh search (seed {seed}), "
              f"{time.perf_counter() - t0:.1f} s")
        print(cert.table())
        at = gains_function(gains)
        for s in [cert.nominal, *cert.corners]:
            if s.point is None:
                continue
            params = problem.uncertainty.overrides(s.corner) if s.corner else {}
            plant = problem.plant(s.point, params)
            kp, ki = at(s.point)
            m = loop_metrics(plant, dataclasses.replace(load_gains(spec.output), kp=kp, ki=ki))
            if abs(m.Ms - s.value) > 1e-3 or not m.stable:
                print(f"   python-control disagrees at {s.point.label}: Ms {m.Ms:.4f} vs {s.value:.4f}")
                ok = False
        nominal_ok = cert.nominal.value <= spec.Ms_max
        corners_ok = all(c.value <= c.bound for c in cert.corners)
        print(f"   target Ms <= {spec.Ms_max} over the envelope (nominal): {'met' if nominal_ok else 'MISSED'} "
              f"({cert.nominal.value:.4f})")
        if cert.corners:
            print(f"   target Ms <= {cert.Ms_max_uncertain} at every corner: {'met' if corners_ok else 'MISSED'} "
                  f"(worst {cert.worst_corner.value:.4f})")
        ok = ok and nominal_ok and corners_ok
    return ok


def main() -> int:
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default=str(ROOT / "design" / "tune_velocity_pi.toml"))
    ap.add_argument("--no-tune", action="store_true", help="only certify the committed files")
    ap.add_argument("--seed", type=int, default=7, help="seed of the independent search")
    ap.add_argument("--no-schedule", action="store_true", help="do not re-tune the schedule (about 6x the gains)")
    args = ap.parse_args()
    spec = load_tuning_spec(args.spec)
    if not args.no_tune:
        tune(spec, baseline(spec), schedule=not args.no_schedule)
    return 0 if check_committed(spec, args.seed) else 1


if __name__ == "__main__":
    raise SystemExit(main())
