"""Tolerance study: which default integrator tolerances keep every bundled scenario converged.

For each scenario of ``benchmarks/scenarios.py`` and each candidate ``(rtol, atol)`` (``atol`` on
the states scaled by their nominal magnitudes), against a reference at rtol = atol = 1e-8:

* the largest piston-position difference of any cylinder at any sample [mm];
* the electric-energy difference [% of the reference's electric energy], and the largest
  difference of any item of the energy account (every loss, stored energy, the drawn and
  regenerated split) [% of the electric energy];
* the in-process wall time of the run and its step count.

The criterion of the issue: within 0.1 mm and 0.1 % everywhere.

Run:  python benchmarks/tolerance_study.py [--scenario NAME ...] [--candidates default,1e-4:1e-4,1e-5:1e-5]
                                            [--csv out/tolerance_study.csv]
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
from scenarios import cylinder_positions, scenarios

from iehec_ocp.simulation.energy import energy_account

DEFAULT_CANDIDATES = "default,1e-4:1e-4,1e-4:1e-6,3e-5:1e-6,1e-5:1e-5,1e-5:1e-6,1e-6:1e-6,1e-6:1e-7"
REFERENCE = (1e-8, 1e-8)


def account_items(result) -> dict[str, float]:
    """Every energy of the account [J], flattened."""
    acc = energy_account(result)
    items = {f"electric.{k}": v for k, v in acc.electric.items()}
    items.update({f"loss.{k}": v for k, v in acc.losses.items()})
    items.update({f"stored.{k}": v for k, v in acc.stored.items()})
    items.update({"electric.drawn": acc.electric_drawn, "electric.regenerated": acc.electric_regenerated})
    return items


def compare(result, ref) -> dict[str, float]:
    """Position and energy differences of ``result`` against ``ref`` (same sample times)."""
    if len(result.t) != len(ref.t) or np.abs(result.t - ref.t).max() > 1e-9:
        raise RuntimeError("the runs have different sample times")
    pos, pos_ref = cylinder_positions(result), cylinder_positions(ref)
    dx = max(float(np.abs(pos[c] - pos_ref[c]).max()) for c in pos)
    items, items_ref = account_items(result), account_items(ref)
    e_ref = abs(items_ref["electric.total"])
    de = abs(items["electric.total"] - items_ref["electric.total"]) / e_ref
    worst = max(items_ref, key=lambda k: abs(items[k] - items_ref[k]))
    return {"dx_mm": dx * 1e3, "dE_el_pct": de * 100,
            "dE_item_pct": abs(items[worst] - items_ref[worst]) / e_ref * 100, "worst_item": worst}


def _tol(v: float | None) -> str:
    return f"{'default':>7}" if v is None else f"{v:7.0e}"


def timed(run, rtol, atol):
    """The results of one scenario run and its in-process wall time."""
    t0 = time.perf_counter()
    res = run(rtol, atol)
    return res, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help="scenario name (repeatable; default all)")
    ap.add_argument("--candidates", default=DEFAULT_CANDIDATES,
                    help="rtol:atol pairs, comma-separated; 'default': the model's default tolerances")
    ap.add_argument("--csv", help="also write the rows to this CSV file")
    args = ap.parse_args(argv)
    candidates = [(None, None) if c == "default" else tuple(float(v) for v in c.split(":"))
                  for c in args.candidates.split(",")]
    rows = []
    print(f"{'scenario':<28} {'rtol':>7} {'atol':>7} {'dx [mm]':>9} {'dE_el [%]':>10} {'dE_item [%]':>11} "
          f"{'worst item':<22} {'steps':>7} {'wall [s]':>8} ok")
    for name, run in scenarios(args.scenario).items():
        refs, wall_ref = timed(run, *REFERENCE)
        for label, ref in refs.items():
            print(f"{name + label:<28} {REFERENCE[0]:7.0e} {REFERENCE[1]:7.0e} {'reference':>9} {'':>10} {'':>11} "
                  f"{'':<22} {ref.stats['nsteps']:7d} {wall_ref:8.2f}")
        for rtol, atol in candidates:
            try:
                res, wall = timed(run, rtol, atol)
            except Exception as exc:  # a failed candidate is a result of the study, not its end
                print(f"{name:<28} {_tol(rtol)} {_tol(atol)} failed: {str(exc)[:80]}")
                rows.append({"scenario": name, "rtol": rtol, "atol": atol, "error": str(exc)[:200]})
                continue
            for label, r in res.items():
                d = compare(r, refs[label])
                ok = d["dx_mm"] <= 0.1 and d["dE_el_pct"] <= 0.1 and d["dE_item_pct"] <= 0.1
                rows.append({"scenario": name + label, "rtol": rtol, "atol": atol, **d,
                             "steps": r.stats["nsteps"], "wall_s": wall, "ok": ok})
                print(f"{name + label:<28} {_tol(rtol)} {_tol(atol)} {d['dx_mm']:9.4f} {d['dE_el_pct']:10.4f} "
                      f"{d['dE_item_pct']:11.4f} {d['worst_item']:<22} {r.stats['nsteps']:7d} {wall:8.2f} "
                      f"{'yes' if ok else 'NO'}")
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
        print(f"wrote {args.csv}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
