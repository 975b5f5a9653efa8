"""What keeps ``iehec-ocp simulate`` fast, checked without timing anything: the modules it imports,
the results files (sizes, formats, sampling, columns), the compile cache (reuse across processes,
concurrent runs), the run memo, and the converged default tolerances."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from iehec_ocp.io.schedule import Schedule
from iehec_ocp.io.tables import csv_text, parquet_available
from iehec_ocp.simulation.columns import MAIN_PATTERNS, all_columns, select_columns
from iehec_ocp.simulation.compile_cache import compiler_command
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.memo import memoized_runs
from iehec_ocp.simulation.simulator import Simulator, default_tolerances

from .conftest import DEFAULT_MODEL, ROOT

OPEN_LOOP = ROOT / "design" / "open_loop_8s.csv"
#: Modules the open-loop ``simulate --no-figures`` must not import (plotting, parallel sweeps, the
#: optimiser, the analysis and tuning layers and their dependencies, progress bars when quiet, and
#: numpy.ma, 20 ms that np.unique costs on first use; pydantic, 0.17 s, is for the spec and gains files,
#: which an open-loop schedule run does not read).
FORBIDDEN = ("matplotlib", "dask", "distributed", "pyarrow", "pandas", "scipy", "control", "tqdm", "numpy.ma",
             "pydantic", "iehec_ocp.ocp", "iehec_ocp.tuning", "iehec_ocp.analysis", "iehec_ocp.apps.plotting",
             "iehec_ocp.apps.crane_figures", "iehec_ocp.apps.sweep")


def _cli(*args, env=None, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=600,
                          env=env, **kw)


def _imported(stderr: str) -> set[str]:
    return {m.group(1) for m in re.finditer(r"^import time:\s+\d+ \|\s+\d+ \|\s*([\w.]+)$", stderr, re.M)}


def _forbidden(mods: set[str]) -> list[str]:
    return sorted(m for m in mods if any(m == f or m.startswith(f + ".") for f in FORBIDDEN))


def test_simulate_without_figures_imports_no_plotting_dask_or_optimiser(tmp_path):
    proc = _cli("-X", "importtime", "-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule",
                str(OPEN_LOOP), "--duration", "0.5", "--no-figures", "--quiet", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr[-2000:]
    mods = _imported(proc.stderr)
    assert "casadi" in mods and "iehec_ocp.simulation.simulator" in mods  # the parse works
    assert not _forbidden(mods)


def test_package_and_help_import_nothing_heavy():
    for args in (["-c", "import iehec_ocp"], ["-m", "iehec_ocp.apps.cli", "simulate", "--help"]):
        proc = _cli("-X", "importtime", *args)
        assert proc.returncode == 0, proc.stderr[-2000:]
        mods = _imported(proc.stderr)
        assert not _forbidden(mods) and "casadi" not in mods and "numpy" not in mods, args


def test_results_files_default_sampling_columns_and_formats(tmp_path, plant):
    out = tmp_path / "a"
    proc = _cli("-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
                "--duration", "2", "--no-figures", "--quiet", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = (out / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert len(lines) == 1 + 201  # 10 ms from 0 to 2 s
    assert header[0] == "t" and {"lift.x", "tilt.x", "line1.p", "iehec.omega", "input.iehec.omega_ref",
                                 "iehec.P_el", "E.electric.total", "E.loss.throttling"} <= set(header)
    assert "sv_1A_1.U" not in header and "cv21.Q" not in header  # internal signals only with --columns all
    assert (out / "results.csv").stat().st_size < 150_000
    with zipfile.ZipFile(out / "results.npz") as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    d = np.load(out / "results.npz")
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], d["t"], atol=1e-12)
    np.testing.assert_allclose(table[:, 0], np.linspace(0, 2, 201), atol=1e-9)
    k = list(d["state_names"]).index("tilt.x")
    np.testing.assert_allclose(table[:, header.index("tilt.x")], d["x"][:, k], rtol=1e-9)
    assert not list(out.glob(".*tmp*"))

    out = tmp_path / "b"
    proc = _cli("-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
                "--duration", "0.5", "--no-figures", "--quiet", "--out", str(out), "--dt-out", "0.001",
                "--columns", "all", "--format", "npz,csv", "--compress")
    assert proc.returncode == 0, proc.stderr
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 501 and lines[0].split(",") == all_columns(plant)
    with zipfile.ZipFile(out / "results.npz") as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}

    out = tmp_path / "c"
    proc = _cli("-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
                "--duration", "0.2", "--no-figures", "--quiet", "--out", str(out), "--format", "csv",
                "--columns", "t,lift.*,E.electric.*")
    assert proc.returncode == 0, proc.stderr
    assert not (out / "results.npz").exists()
    assert (out / "results.csv").read_text().splitlines()[0] == \
        "t,lift.x,lift.v,lift.F,lift.F_hyd,lift.F_friction,lift.F_end,lift.P_mech,E.electric.iehec," \
        "E.electric.boost,E.electric.total"


@pytest.mark.parametrize("args, words", [
    (["--format", "xml"], ["--format", "csv, npz, parquet"]),
    (["--columns", "lift.xx"], ["'lift.xx'", "did you mean lift.x"]),
    (["--dt-out", "0"], ["--dt-out"]),
])
def test_bad_output_options_are_refused_clearly(tmp_path, args, words):
    proc = _cli("-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
                "--duration", "0.1", "--no-figures", "--quiet", "--out", str(tmp_path), *args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    for w in words:
        assert w in proc.stderr


def test_parquet_output_or_a_clear_message(tmp_path):
    proc = _cli("-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
                "--duration", "0.2", "--no-figures", "--quiet", "--out", str(tmp_path), "--format", "parquet")
    if not parquet_available():
        assert proc.returncode == 2 and "pip install pyarrow" in proc.stderr
        return
    import pyarrow.parquet as pq

    assert proc.returncode == 0, proc.stderr
    tab = pq.read_table(tmp_path / "results.parquet")
    assert tab.num_rows == 21 and "lift.x" in tab.column_names


def test_csv_text_is_savetxt_vectorised(tmp_path):
    rng = np.random.default_rng(1)
    table = rng.standard_normal((57, 9)) * 10.0 ** rng.integers(-12, 12, (57, 9))
    table[3, 4], table[5, 0] = 0.0, -1e-300
    names = [f"c{j}" for j in range(9)]
    np.savetxt(tmp_path / "ref.csv", table, delimiter=",", fmt="%.10g", header=",".join(names), comments="")
    assert csv_text(names, table) == (tmp_path / "ref.csv").read_text()
    with pytest.raises(ValueError):
        csv_text(["a,b"], np.zeros((1, 1)))


def test_sampling_and_lazy_outputs(closed_loop, topology):
    from iehec_ocp.simulation.cycles import thesis_cycle

    cyc = thesis_cycle(topology, duration=0.555)
    r = Simulator(closed_loop).run(cyc.schedule, 0.555)
    s = r.sampled(0.01)
    np.testing.assert_allclose(s.t, np.append(np.arange(56) * 0.01, 0.555), atol=1e-9)
    np.testing.assert_array_equal(s.q, r.q[np.searchsorted(r.t, s.t - 1e-9)])
    assert r.sampled(None) is r and r.sampled(1e-4) is r
    k = closed_loop.output("iehec.P_el")
    one = r.output("iehec.P_el")  # only this output evaluated (556 samples: 3 blocks, the last padded)
    assert r._y is None  # noqa: SLF001 - the lazy cache is what this test is about
    np.testing.assert_allclose(one, r.y[:, k], rtol=1e-13, atol=1e-9)
    assert set(select_columns(closed_loop, "main")) <= set(all_columns(closed_loop))
    assert MAIN_PATTERNS[0] == "t"


def test_memo_computes_a_repeated_run_once(plant):
    sched = Schedule.from_csv(OPEN_LOOP)
    with memoized_runs() as memo:
        a = Simulator(plant).run(sched, 0.3)
        b = Simulator(plant).run(sched, 0.3)  # another simulator, same run
        c = Simulator(plant).run(sched, 0.3, params={"load.lift.mass": 400.0})
        d = Simulator(plant, rtol=1e-6).run(sched, 0.3)
    assert (memo.hits, memo.misses) == (1, 3)
    assert b.stats.get("memo_hit") and not c.stats.get("memo_hit") and not d.stats.get("memo_hit")
    np.testing.assert_array_equal(a.x, b.x)
    assert b.x is not a.x
    e = Simulator(plant).run(sched, 0.3)  # outside the block: computed
    assert not e.stats.get("memo_hit")


def test_default_tolerances_are_converged_on_the_open_loop_run(plant):
    """The hard bundled case (end stop, cavitating charge line): within 0.1 mm and 0.1 % of rtol 1e-8."""
    assert default_tolerances(plant) == (3e-5, 1e-6)
    sched = Schedule.from_csv(OPEN_LOOP)
    r = Simulator(plant).run(sched, 8.0)
    ref = Simulator(plant, rtol=1e-8, atol=1e-8).run(sched, 8.0)
    for c in ("lift.x", "tilt.x"):
        assert np.abs(r[c] - ref[c]).max() < 1e-4, c
    e, e_ref = energy_account(r).electric["total"], energy_account(ref).electric["total"]
    assert abs(e - e_ref) < 1e-3 * abs(e_ref)


needs_compiler = pytest.mark.skipif(
    not any(shutil.which(c) for c in ("cc", "gcc", "clang")) and "CC" not in os.environ, reason="no C compiler")


@needs_compiler
def test_compile_cache_in_process(plant, tmp_path, monkeypatch):
    monkeypatch.setenv("IEHEC_OCP_CACHE", str(tmp_path))
    sched = Schedule.from_csv(OPEN_LOOP)
    a = Simulator(plant, jit=True)
    ra = a.run(sched, 0.3)
    b = Simulator(plant, jit=True)
    rb = b.run(sched, 0.3)
    assert a.library.compiled and not b.library.compiled and a.library.path == b.library.path
    assert a.library.path.parent == tmp_path / "jit"
    ref = Simulator(plant).run(sched, 0.3)
    np.testing.assert_allclose(ra.x, ref.x, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(ra.x, rb.x)
    c = Simulator(plant.extend("other", new_outputs={}), jit=True)  # the same equations: the same library
    c.run(sched, 0.1)
    assert not c.library.compiled
    assert compiler_command()


@needs_compiler
def test_compile_cache_across_concurrent_processes(tmp_path):
    env = dict(os.environ, IEHEC_OCP_CACHE=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL), "--schedule", str(OPEN_LOOP),
           "--duration", "0.2", "--no-figures", "--jit"]
    procs = [subprocess.Popen([*cmd, "--out", str(tmp_path / f"o{k}")], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for k in range(3)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-1500:] for o in outs]
    compiled = [o[0] for o in outs if "model compiled now" in o[0]]
    assert len(compiled) == 1, [o[0][-400:] for o in outs]
    assert sum("compiled model from" in o[0] for o in outs) == 2
    files = sorted(p.name for p in (tmp_path / "cache" / "jit").iterdir())
    assert len([f for f in files if f.endswith(".so")]) == 1 and not [f for f in files if f.startswith(".")]
    again = subprocess.run([*cmd, "--out", str(tmp_path / "o3")], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0 and "compiled model from" in again.stdout
    a, b = (np.load(tmp_path / f"o{k}" / "results.npz")["x"] for k in (0, 3))
    np.testing.assert_array_equal(a, b)


def test_sensitivity_study_computes_each_case_once(monkeypatch):
    """The default point is shared by the three axes (and the comparison study): evaluated once."""
    from iehec_ocp.apps.report import discover_studies
    from iehec_ocp.apps.sweep.results import SweepResult

    study = dict(discover_studies(ROOT / "studies"))["sensitivity"]
    calls = []

    def case(**kw):
        calls.append(tuple(sorted(kw.items())))
        return {"E_iehec_kJ": 1.0, "E_conventional_kJ": 2.0, "saving": 0.5}

    def sweep(spec, progress=False):
        rows = [{"case_id": k, **c, **case(**c), "status": "ok", "error": "", "wall_time_s": 0.0}
                for k, c in enumerate(spec.cases)]
        return SweepResult(rows, [], [], ["E_iehec_kJ", "E_conventional_kJ", "saving"], spec.name)

    monkeypatch.setattr(study, "run_sweep", sweep)
    monkeypatch.setattr(study, "comparison_energy", case)
    axes = study._axis_results(quick=True)  # noqa: SLF001 - the dedupe is the unit under test
    assert len(calls) == len(set(calls)) == 7 and () in calls  # 3 axes x 3 values, the default once
    assert [len(r.rows) for r in axes.values()] == [3, 3, 3]
    assert all(r.rows[1]["status"] == "ok" and r.rows[1]["saving"] == 0.5 for r in axes.values())
