"""Benchmark: whole-process and in-process simulation times, compile cache, scipy's BDF, accuracy.

Two runs of the default model (``models/iehec_mass.toml``):

* ``open_loop``: ``iehec-ocp simulate models/iehec_mass.toml --schedule design/open_loop_8s.csv
  --duration 8 --no-figures --quiet`` (shaft speed +-1500 rpm, 2 s each on lift, tilt, lift, tilt;
  end stop and cavitation);
* ``thesis``: ``iehec-ocp simulate models/iehec_mass.toml --cycle thesis --no-figures --quiet``
  (20 s, velocity PI, 200 valve switches).

Each is timed as

* ``default``: the command as a user types it (default tolerances, SX virtual machine);
* ``jit first``: ``--jit`` with an empty compile cache (the model is compiled in this process);
* ``jit cached``: ``--jit`` with the library in the cache (compiled by an earlier process);
* ``scipy BDF``: the named baseline, ``scipy.integrate.solve_ivp(method="BDF")`` on the same CasADi
  right-hand side and its sparse CasADi Jacobian, restarted at every input switch, same scaled states
  and tolerances; its "whole process" is a child process that imports, builds the model and
  integrates (writing no files).

Whole-process: median wall time of ``--repeat`` fresh processes (``python -m iehec_ocp.apps.cli``),
the variants interleaved.
In-process: median wall time of the integration alone (integrators built, compiled or loaded
beforehand; ``jit first`` in-process includes the compile).  Accuracy: the largest piston-position
difference and the electric-energy difference against rtol = atol = 1e-8 (scipy: positions only,
its energy is not integrated).  The load average is printed: on shared machines the figures move.

Run:  python benchmarks/bench_simulate.py [--repeat 7] [--only open_loop] [--no-scipy]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "iehec_mass.toml"
RUNS = {
    "open_loop": ["--schedule", str(ROOT / "design" / "open_loop_8s.csv"), "--duration", "8"],
    "thesis": ["--cycle", "thesis"],
}


def scipy_bdf(system, schedule, duration, rtol, atol, dt_out=1e-3):
    """The baseline: solve_ivp BDF on the CasADi f and its sparse Jacobian (scaled states)."""
    import scipy.sparse as sp
    from scipy.integrate import solve_ivp

    nom = system.state_nominal
    rows = schedule.input_matrix(system.input_names, system.u0)
    edges = np.append(schedule.times, np.inf)
    f, jac = system.f, system.jac_x
    p = system.p0
    x = system.x0 / nom
    t_out, x_out = [0.0], [system.x0]
    nfev = 0
    for k in range(len(rows)):
        ta, tb = edges[k], min(edges[k + 1], duration)
        if ta >= duration:
            break
        u = rows[k]

        def rhs(t, z, u=u):
            return np.asarray(f(z * nom, u, p)).ravel() / nom

        def jacobian(t, z, u=u):
            a = jac(z * nom, u, p)
            return sp.csc_matrix(a.sparse()).multiply(nom[None, :]).multiply(1 / nom[:, None])

        n = max(1, int(round((tb - ta) / dt_out)))
        sol = solve_ivp(rhs, (ta, tb), x, method="BDF", jac=jacobian, rtol=rtol, atol=atol,
                        t_eval=np.linspace(ta, tb, n + 1)[1:])
        if not sol.success:
            raise RuntimeError(sol.message)
        nfev += sol.nfev
        x = sol.y[:, -1]
        t_out.extend(sol.t)
        x_out.extend((sol.y * nom[:, None]).T)
    return np.array(t_out), np.array(x_out), nfev


def build(run: str):
    """(system, schedule, duration) of a run, as ``iehec-ocp simulate`` builds it."""
    from iehec_ocp.apps.cli import build_parser
    from iehec_ocp.apps.simulate_cli import build_run

    args = build_parser().parse_args(["simulate", str(MODEL), *RUNS[run]])
    _, system, schedule, duration, _ = build_run(args)
    return system, schedule, duration


def child_scipy(run: str) -> None:
    """The scipy baseline as a whole process (imports, model, integration)."""
    from iehec_ocp.simulation.simulator import default_tolerances

    system, schedule, duration = build(run)
    scipy_bdf(system, schedule, duration, *default_tolerances(system))


def whole_process(variants: dict[str, tuple[list[str], dict | None, bool, int]]) -> dict[str, float]:
    """Median wall time of fresh processes per variant, interleaved (round k runs every variant once).

    ``variants``: name -> (command, environment or None, fresh empty compile cache per run, runs).
    Interleaving spreads the load of a shared machine over all variants alike.
    """
    times = {k: [] for k in variants}
    for r in range(max(v[3] for v in variants.values())):
        for name, (cmd, env, fresh, runs) in variants.items():
            if r >= runs:
                continue
            e = dict(os.environ if env is None else env)
            with tempfile.TemporaryDirectory() as tmp:
                if fresh:
                    e["IEHEC_OCP_CACHE"] = str(Path(tmp) / "cache")
                out = ["--out", str(Path(tmp) / "out")] if "iehec_ocp.apps.cli" in cmd else []
                t0 = time.perf_counter()
                subprocess.run([*cmd, *out], check=True, env=e, stdout=subprocess.DEVNULL)
                times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def in_process(system, schedule, duration, jit: bool, repeat: int, cache: str | None = None):
    """(median run time, time of the first run including the build or compile, result) of our simulator."""
    from iehec_ocp.simulation.simulator import Simulator

    old = os.environ.get("IEHEC_OCP_CACHE")
    if cache is not None:
        os.environ["IEHEC_OCP_CACHE"] = cache
    try:
        t0 = time.perf_counter()
        sim = Simulator(system, jit=jit)
        r = sim.run(schedule, duration)
        first_time = time.perf_counter() - t0
        times = []
        for _ in range(max(1, repeat)):
            t0 = time.perf_counter()
            r = sim.run(schedule, duration)
            times.append(time.perf_counter() - t0)
    finally:
        if cache is not None and old is None:
            del os.environ["IEHEC_OCP_CACHE"]
        elif cache is not None:
            os.environ["IEHEC_OCP_CACHE"] = old
    return statistics.median(times), first_time, r


def accuracy(r, ref) -> tuple[float, float]:
    """(max position error [mm], electric-energy error [%]) of a result against the reference."""
    from iehec_ocp.simulation.energy import energy_account

    cyl = [c.position for c in ref.system.topology.cylinders]
    dx = max(float(np.abs(r[c] - ref[c]).max()) for c in cyl)
    e, e_ref = energy_account(r).electric["total"], energy_account(ref).electric["total"]
    return dx * 1e3, abs(e - e_ref) / abs(e_ref) * 100


def bench(run: str, repeat: int, with_scipy: bool) -> list[dict]:
    """Every row of one run."""
    from iehec_ocp.simulation.simulator import Simulator, default_tolerances

    system, schedule, duration = build(run)
    rtol, atol = default_tolerances(system)
    cli = [sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", str(MODEL), *RUNS[run], "--no-figures", "--quiet"]
    ref = Simulator(system, rtol=1e-8, atol=1e-8).run(schedule, duration)
    rows = {}
    with tempfile.TemporaryDirectory() as warm:
        env = dict(os.environ, IEHEC_OCP_CACHE=warm)
        subprocess.run([*cli, "--jit", "--out", str(Path(warm) / "out")], check=True, env=env,
                       stdout=subprocess.DEVNULL)  # fills the cache
        variants = {"default": (cli, None, False, repeat),
                    "jit first": ([*cli, "--jit"], None, True, max(1, repeat // 2)),
                    "jit cached": ([*cli, "--jit"], env, False, repeat)}
        if with_scipy:
            variants["scipy BDF"] = ([sys.executable, __file__, "--child-scipy", run], None, False, 1)
        whole = whole_process(variants)
        t_inp, _, r = in_process(system, schedule, duration, False, repeat)
        rows["default"] = {"inproc": t_inp, "acc": accuracy(r, ref), "steps": r.stats["nsteps"]}
        with tempfile.TemporaryDirectory() as cold:
            _, t_first, rj = in_process(system, schedule, duration, True, 1, cache=cold)
        rows["jit first"] = {"inproc": t_first, "acc": accuracy(rj, ref), "steps": rj.stats["nsteps"]}
        t_jc, _, rc = in_process(system, schedule, duration, True, repeat, cache=warm)
        rows["jit cached"] = {"inproc": t_jc, "acc": accuracy(rc, ref), "steps": rc.stats["nsteps"]}
    if with_scipy:
        t0 = time.perf_counter()
        tb, xb, nfev = scipy_bdf(system, schedule, duration, rtol, atol)
        t_sc = time.perf_counter() - t0
        cyl = [system.state(c.position) for c in system.topology.cylinders]
        dx = max(float(np.abs(np.interp(ref.t, tb, xb[:, i]) - ref.x[:, i]).max()) for i in cyl)
        rows["scipy BDF"] = {"inproc": t_sc, "acc": (dx * 1e3, float("nan")), "steps": nfev}
    return [{"run": k, "whole": whole[k], **v} for k, v in rows.items()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7, help="processes / in-process runs per median")
    ap.add_argument("--only", choices=list(RUNS), action="append", help="run only these (repeatable)")
    ap.add_argument("--no-scipy", action="store_true", help="skip the scipy baseline (slow on the thesis cycle)")
    ap.add_argument("--child-scipy", choices=list(RUNS), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_scipy:
        child_scipy(args.child_scipy)
        return
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    for run in args.only or list(RUNS):
        rows = bench(run, args.repeat, not args.no_scipy)
        base_w, base_i = rows[0]["whole"], rows[0]["inproc"]
        sc = next((r for r in rows if r["run"] == "scipy BDF"), None)
        print(f"\n{run}: {' '.join(RUNS[run])} (tolerances: the model's defaults)")
        print(f"  {'':<11} {'whole process':>14} {'/ default':>9} {'in-process':>11} {'/ default':>9} "
              f"{'scipy / this':>12} {'position err':>13} {'energy err':>11} {'steps/nfev':>10}")
        for r in rows:
            ratio = f"{sc['inproc'] / r['inproc']:11.1f}x" if sc else f"{'':>12}"
            print(f"  {r['run']:<11} {r['whole']:12.3f} s {r['whole'] / base_w:8.2f}x {r['inproc']:9.4f} s "
                  f"{r['inproc'] / base_i:8.2f}x {ratio} {r['acc'][0]:10.4f} mm {r['acc'][1]:9.4f} % {r['steps']:10d}")
    print("\nload average at the end " + " ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
