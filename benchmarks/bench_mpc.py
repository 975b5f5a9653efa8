"""Benchmark of the receding-horizon controller (``iehec_ocp.mpc``), printed in one run (not a timed test).

``python benchmarks/bench_mpc.py [--traces 5] [--duration 30] [--skip-offline] [--skip-mismatch]``

Against the issue's targets, each measured in this run on this machine:

* **Per-step solve time** (fatrop on the reduced-model horizon problem, 100 ms slots, 1.5 s horizon):
  p95 <= 50 ms and max <= 100 ms over the comparison cycle's and the operator traces' steps, and the
  ratio to IPOPT on the same steps (the same NLP, the same warm starts: IPOPT is asked every step
  beside fatrop, its answer not applied);
* **comparison cycle as velocity commands**: the controller's IEHEC electric energy <= 1.15 x the
  offline optimum (``design/ocp_comparison.toml``, the whole cycle known, verified on the full model)
  and the targets reached within 5 mm;
* **operator traces** (:func:`~iehec_ocp.mpc.commands.operator_traces`, seed 0): >= 30 % less energy
  than the thesis alternation with the velocity PI, at a position-tracking RMS error no worse;
* **payload mismatch**: the controller's model at 500 kg, the plant at 250 kg and 750 kg on the
  comparison commands: tracking RMS within 1.5 x the matched case, energy within 10 % of it... of the
  matched case *on the same plant* (the energy of moving 250 kg is not that of moving 500 kg: the
  reference is the controller built for the plant's own payload).

The baselines run on the same commands and the same full model (plant start at rest).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from iehec_ocp.io.bundled import DEFAULT_MODEL, bundled_file
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.mpc.baselines import flow_sharing_on_commands, offline_optimum, thesis_on_commands
from iehec_ocp.mpc.commands import comparison_commands, operator_traces
from iehec_ocp.mpc.controller import MpcController, MpcSettings
from iehec_ocp.mpc.horizon import HorizonWeights
from iehec_ocp.mpc.loop import run_closed_loop
from iehec_ocp.mpc.reduced import build_reduced_model
from iehec_ocp.mpc.summary import time_stats

PAYLOADS = ("load.lift.mass", "load.tilt.mass")


def _ms(st: dict) -> str:
    return f"median {1e3 * st['median']:.1f} ms, p95 {1e3 * st['p95']:.1f} ms, max {1e3 * st['max']:.1f} ms"


def _check(label: str, ok: bool) -> bool:
    print(f"   [{'PASS' if ok else 'FAIL'}] {label}")
    return ok


def _controllers(plant, params, settings, shadow: bool):
    model = build_reduced_model(plant, params, v_max=settings.v_max, p_min=settings.p_min,
                                relief_margin=settings.relief_margin)
    ctl = MpcController(plant, settings, params=params, model=model)
    if settings.realtime_cap:
        print(f"   iteration cap {ctl.max_iter} per solve ({1e3 * ctl.t_iter:.2f} ms per iteration at start-up)")
    ip = MpcController(plant, settings.with_(solver="ipopt", budget=1e9), params=params, model=model) if shadow \
        else None
    return ctl, ip


def _target_errors(run, problem) -> dict[str, float]:
    out = {}
    for tgt in problem.targets:
        k = run.cylinders.index(tgt.cylinder)
        x = float(np.interp(tgt.time, run.result.t, run.positions[:, k]))
        out[f"{tgt.cylinder}@{tgt.time:g}s"] = x - tgt.position
    return out


def comparison(plant, settings, skip_offline: bool, fatrop_t: list, ipopt_t: list, cpu_t: list,
               ipopt_c: list) -> tuple[dict, bool]:
    """The comparison cycle: controller (IPOPT beside it), baselines, offline optimum."""
    print("\n== comparison cycle as velocity commands (10 s) ==")
    trace, problem = comparison_commands(plant)
    params = plant.params_with(problem.params)
    ctl, ip = _controllers(plant, params, settings, shadow=True)
    t0 = time.perf_counter()
    run = run_closed_loop(plant, ctl, trace, params=params, shadow=ip)
    print(f"   closed loop {time.perf_counter() - t0:.1f} s wall, {len(run.decisions)} steps, fallbacks "
          f"{run.fallbacks}, switches {run.switches}")
    fatrop_t.append(run.solve_times)
    ipopt_t.append(run.shadow_times)
    cpu_t.append(run.cpu_times)
    ipopt_c.append(run.shadow_cpu)
    x0 = run.result.x[0]
    th = thesis_on_commands(plant, trace, x0, params)
    fs = flow_sharing_on_commands(plant, trace, x0, params)
    err = _target_errors(run, problem)
    print(f"   energy: MPC {run.energy:.0f} J, thesis + PI {th.energy:.0f} J, flow sharing + PI {fs.energy:.0f} J")
    print(f"   tracking RMS [mm]: MPC {np.round(1e3 * run.tracking()['rms'], 2)}, thesis "
          f"{np.round(1e3 * th.tracking()['rms'], 2)}, flow sharing {np.round(1e3 * fs.tracking()['rms'], 2)}")
    print("   target errors [mm]: " + ", ".join(f"{k} {1e3 * v:+.1f}" for k, v in err.items()))
    ok = _check("targets reached within 5 mm", max(abs(v) for v in err.values()) <= 5e-3)
    tight = settings.with_(weights=HorizonWeights(tracking=5e6, terminal=5e5))
    run_t = run_closed_loop(plant, _controllers(plant, params, tight, shadow=False)[0], trace, params=params)
    err_t = _target_errors(run_t, problem)
    print(f"   tracking weight 5e6 (terminal 5e5) instead of {settings.weights.tracking:g}: MPC {run_t.energy:.0f} J, "
          f"RMS [mm] {np.round(1e3 * run_t.tracking()['rms'], 2)}, target errors [mm]: "
          + ", ".join(f"{k} {1e3 * v:+.1f}" for k, v in err_t.items()))
    _check("  (tighter tracking) targets reached within 5 mm", max(abs(v) for v in err_t.values()) <= 5e-3)
    res = {"run": run, "energy": run.energy, "rms": run.tracking()["rms"]}
    if not skip_offline:
        t0 = time.perf_counter()
        sol = offline_optimum(plant, problem)
        e_off = sol.verification.energy_iehec
        print(f"   offline optimum (cycle known, verified on the full model): {e_off:.0f} J in "
              f"{time.perf_counter() - t0:.0f} s; MPC / offline = {run.energy / e_off:.3f}")
        ok &= _check("MPC energy <= 1.15 x the offline optimum", run.energy <= 1.15 * e_off)
        print(f"   (tighter tracking: MPC / offline = {run_t.energy / e_off:.3f})")
    return res, ok


def operator(plant, settings, n: int, duration: float, fatrop_t: list, ipopt_t: list, cpu_t: list,
             ipopt_c: list) -> bool:
    """The seeded operator traces against the thesis alternation with the PI."""
    print(f"\n== {n} operator traces (seed 0, {duration:g} s each) ==")
    ctl, ip = _controllers(plant, plant.p0, settings, shadow=True)
    ok = True
    ratios = []
    for tr in operator_traces(plant, seed=0, n=n, duration=duration):
        t0 = time.perf_counter()
        run = run_closed_loop(plant, ctl, tr, shadow=ip)
        wall = time.perf_counter() - t0
        fatrop_t.append(run.solve_times)
        ipopt_t.append(run.shadow_times)
        cpu_t.append(run.cpu_times)
        ipopt_c.append(run.shadow_cpu)
        th = thesis_on_commands(plant, tr, run.result.x[0], plant.p0)
        rms_m, rms_t = run.tracking()["rms"], th.tracking()["rms"]
        ratios.append(run.energy / th.energy)
        print(f"   {tr.name}: MPC {run.energy:.0f} J vs thesis + PI {th.energy:.0f} J ({100 * (1 - ratios[-1]):.0f} % "
              f"less); RMS [mm] MPC {np.round(1e3 * rms_m, 2)} vs {np.round(1e3 * rms_t, 2)}; fallbacks "
              f"{run.fallbacks}; {wall:.0f} s wall{'; ABORTED ' + run.aborted if run.aborted else ''}")
        if np.any(rms_t > 0.05):
            print(f"   note: the thesis alternation + PI did not follow {tr.name} (RMS > 50 mm: the commands need more "
                  f"than half the time for one cylinder), so it spent less energy on a smaller motion")
        pc = th.result.x[:, plant.state(f"{plant.topology.hydraulics.charge_nodes[0]}.p")]
        if pc.min() < 0.0:  # below atmospheric (gauge): the charge line emptied, the suction line cavitates
            print(f"   note: in the thesis alternation + PI the charge line emptied at t = "
                  f"{th.result.t[np.argmax(pc < 0.0)]:.1f} s (down to {pc.min() / 1e5:.1f} bar gauge): beyond the "
                  f"model's valid range from there, its energy is no comparison")
        _vapour_note(plant, th)
        ok &= _check(f"{tr.name}: >= 30 % less energy", ratios[-1] <= 0.70)
        ok &= _check(f"{tr.name}: tracking RMS no worse (every cylinder)", bool(np.all(rms_m <= rms_t)))
    print(f"   energy MPC / thesis: mean {np.mean(ratios):.3f}, worst {np.max(ratios):.3f}")
    return ok


def _vapour_note(plant, run) -> None:
    """A note when a line or chamber of a baseline run reached the model's vapour floor.

    Below about 0.1 bar absolute the model's bulk modulus collapses (``model.fluid``'s cavitation floor):
    a chamber held there takes oil without its pressure rising, so a run that stays there is beyond the
    model's valid range.
    """
    topo = iehec_topology(plant)
    nodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
    p_min = {n: float(run.result.x[:, plant.state(f"{n}.p")].min()) for n in nodes}
    low = {n: p for n, p in p_min.items() if p < -0.9e5}  # gauge; the tank is at 1.013 bar absolute
    if low:
        print("   note: in the thesis alternation + PI " + ", ".join(f"{n} reached {p / 1e5:.2f} bar gauge"
                                                            for n, p in low.items()) + " (the vapour floor)")


def mismatch(plant, settings, matched: dict) -> bool:
    """Controller model at 500 kg, plant at 250 and 750 kg, on the comparison commands."""
    print("\n== payload mismatch: controller model 500 kg, plant 250 / 750 kg (comparison commands) ==")
    trace, problem = comparison_commands(plant)
    ctl_params = plant.params_with(problem.params)
    ok = True
    for mass in (250.0, 750.0):
        pp = plant.params_with({**problem.params, **{n: mass for n in PAYLOADS}})
        wrong, _ = _controllers(plant, ctl_params, settings, shadow=False)
        own, _ = _controllers(plant, pp, settings, shadow=False)
        r_wrong = run_closed_loop(plant, wrong, trace, params=pp)
        r_own = run_closed_loop(plant, own, trace, params=pp)
        rw, ro = r_wrong.tracking()["rms"], r_own.tracking()["rms"]
        e_rel = r_wrong.energy / r_own.energy - 1
        print(f"   plant {mass:.0f} kg: model 500 kg {r_wrong.energy:.0f} J, RMS {np.round(1e3 * rw, 2)} mm, "
              f"fallbacks {r_wrong.fallbacks}; model {mass:.0f} kg (matched) {r_own.energy:.0f} J, RMS "
              f"{np.round(1e3 * ro, 2)} mm")
        ok &= _check(f"{mass:.0f} kg: RMS within 1.5 x the matched case",
                     bool(np.all(rw <= 1.5 * np.maximum(ro, 1e-4))))
        ok &= _check(f"{mass:.0f} kg: energy within 10 % of the matched case ({100 * e_rel:+.1f} %)",
                     abs(e_rel) <= 0.10)
    return ok


def main() -> None:
    """Run every part and print the checks."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--traces", type=int, default=5)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--skip-offline", action="store_true")
    ap.add_argument("--skip-mismatch", action="store_true")
    ap.add_argument("--realtime-cap", action="store_true",
                    help="cap each solve's iterations at 45 %% of the budget at the measured per-iteration time")
    a = ap.parse_args()
    plant = load_model(bundled_file(DEFAULT_MODEL)).system
    settings = MpcSettings(jit=True, realtime_cap=a.realtime_cap)  # the horizon NLP compiled to C (gcc -O1)
    print(f"plant {plant.name}: {plant.nx} states, cylinders {iehec_topology(plant).names}; slot "
          f"{settings.slot * 1e3:.0f} ms, horizon {settings.horizon:g} s, fatrop (IPOPT beside it), both compiled")
    print(f"load average at the start (1, 5, 15 min): {np.round(os.getloadavg(), 2)} on {os.cpu_count()} cores")
    fatrop_t, ipopt_t, cpu_t, ipopt_c = [], [], [], []
    t_all = time.perf_counter()
    matched, ok = comparison(plant, settings, a.skip_offline, fatrop_t, ipopt_t, cpu_t, ipopt_c)
    ok &= operator(plant, settings, a.traces, a.duration, fatrop_t, ipopt_t, cpu_t, ipopt_c)
    if not a.skip_mismatch:
        ok &= mismatch(plant, settings, matched)
    f, i = np.concatenate(fatrop_t), np.concatenate(ipopt_t)
    sf, si = time_stats(f), time_stats(i)
    print(f"\n== per-step solve time over {sf['steps']} steps (wall, whole step: solve, rounding, bookkeeping) ==")
    print(f"   fatrop: {_ms(sf)}")
    print(f"   IPOPT (same steps): {_ms(si)}")
    print(f"   ratio IPOPT / fatrop: median {si['median'] / sf['median']:.2f}, p95 {si['p95'] / sf['p95']:.2f}, "
          f"max {si['max'] / sf['max']:.2f}")
    cf, ci = time_stats(np.concatenate(cpu_t)), time_stats(np.concatenate(ipopt_c))
    print(f"   process CPU time of the same steps (what a core of its own would take): fatrop {_ms(cf)}; "
          f"IPOPT {_ms(ci)}")
    print(f"   load average at the end: {np.round(os.getloadavg(), 2)} (other processes share the cores: wall > CPU)")
    ok &= _check("p95 <= 50 ms (wall)", sf["p95"] <= 0.050)
    ok &= _check("max <= 100 ms (wall)", sf["max"] <= 0.100)
    _check("p95 <= 50 ms (CPU)", cf["p95"] <= 0.050)
    _check("max <= 100 ms (CPU)", cf["max"] <= 0.100)
    print(f"\nall checks {'passed' if ok else 'NOT all passed'}; {time.perf_counter() - t_all:.0f} s wall on this "
          f"machine")


if __name__ == "__main__":
    main()
