"""Tests of the parameter-sweep engine (iehec_ocp.apps.sweep.engine)."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import math
import os
import sys
import textwrap
import time

import numpy as np
import pytest

from iehec_ocp.apps.sweep.engine import (
    SweepResult,
    SweepSpec,
    SweepSpecError,
    example_case,
    expand_cases,
    make_executor,
    run_sweep,
)
from iehec_ocp.io.errors import InputFileError

FUNC = "iehec_ocp.apps.sweep.engine:example_case"


def _comparable(result: SweepResult) -> list[tuple]:
    """Rows without wall_time_s, with NaN made comparable."""
    out = []
    for row in result.rows:
        items = []
        for col in result.columns:
            if col == "wall_time_s":
                continue
            value = row[col]
            if isinstance(value, float) and math.isnan(value):
                value = "<nan>"
            items.append((col, value))
        out.append(tuple(items))
    return out


def _write(tmp_path, text: str, name: str = "sweep.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def mixed_spec() -> SweepSpec:
    """A grid with failing cases, plus explicit cases completing out of order."""
    return SweepSpec(
        name="mixed",
        function=FUNC,
        base={"length": 2.0},
        grid={"mass": [100.0, -1.0, 300.0], "gravity": [9.81, 1.62]},
        cases=[
            {"mass": 10.0, "delay_s": 0.6},  # slowest case submitted first among these
            {"mass": 20.0, "length": 0.5},
            {"mass": 30.0, "key": 1},  # "key" would be eaten by Client.submit if forwarded
        ],
    )


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        local_directory=str(tmp_path_factory.mktemp("dask")),
    )
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def pool_result(mixed_spec) -> SweepResult:
    return run_sweep(mixed_spec, progress=False, max_workers=2)


# --------------------------------------------------------------------------- cases


def test_expand_cases_full_factorial_then_explicit(mixed_spec):
    cases = expand_cases(mixed_spec)
    assert len(cases) == 3 * 2 + 3
    assert [(c["mass"], c["gravity"]) for c in cases[:6]] == [
        (100.0, 9.81), (100.0, 1.62), (-1.0, 9.81), (-1.0, 1.62), (300.0, 9.81), (300.0, 1.62),
    ]  # fmt: skip
    assert all(c["length"] == 2.0 for c in cases[:6])
    assert cases[6] == {"length": 2.0, "mass": 10.0, "delay_s": 0.6}
    assert cases[7] == {"length": 0.5, "mass": 20.0}  # a case overrides base
    assert expand_cases(mixed_spec) == cases  # deterministic


# --------------------------------------------------------------------------- running


def test_failed_case_is_a_row_and_others_complete(mixed_spec, pool_result):
    res = pool_result
    assert [r["case_id"] for r in res.rows] == list(range(9))
    assert res.columns == [
        "case_id", "length", "mass", "gravity", "delay_s", "key",
        "force", "moment", "energy", "status", "error", "wall_time_s",
    ]  # fmt: skip
    failed = {r["case_id"]: r for r in res.failed}
    assert sorted(failed) == [2, 3, 8]
    for i in (2, 3):
        assert failed[i]["status"] == "failed"
        assert failed[i]["error"] == "ValueError: mass must be >= 0 kg, got -1.0"
        assert all(math.isnan(failed[i][o]) for o in ("force", "moment", "energy"))
    assert failed[8]["error"].startswith("TypeError: ")
    assert "unexpected keyword argument 'key'" in failed[8]["error"]

    for case, row in zip(expand_cases(mixed_spec), res.rows, strict=True):
        assert {k: row[k] for k in case} == case
        if row["status"] == "ok":
            assert row["error"] == ""
            expected = example_case(**case)
            assert {k: row[k] for k in expected} == expected  # exact: same arithmetic
            assert row["wall_time_s"] >= 0.0
    assert res.rows[0]["force"] == 100.0 * 9.81
    assert res.rows[0]["moment"] == 100.0 * 9.81 * 2.0
    # Missing parameters are None, not NaN.
    assert res.rows[0]["delay_s"] is None and res.rows[6]["key"] is None
    # The slow case (submitted before the quick ones) is timed on the worker.
    assert res.rows[6]["wall_time_s"] >= 0.6


def test_rows_identical_on_process_pool_and_dask(mixed_spec, pool_result, dask_cluster):
    distributed = pytest.importorskip("distributed")
    with distributed.Client(dask_cluster) as client:
        via_client = run_sweep(mixed_spec, client, progress=False)  # Client passed as is
        assert len(client.scheduler_info()["workers"]) == 2
    with make_executor(dask_cluster.scheduler_address) as ex:  # "tcp://127.0.0.1:port"
        assert isinstance(ex, cf.Executor)
        via_address = run_sweep(mixed_spec, ex, progress=False)

    expected = _comparable(pool_result)
    assert _comparable(via_client) == expected
    assert _comparable(via_address) == expected
    assert via_client.columns == pool_result.columns
    assert via_client.rows[6]["wall_time_s"] >= 0.6


def test_dask_client_futures_need_get_executor(dask_cluster):
    """The facts run_sweep relies on: dask futures are not concurrent.futures futures."""
    distributed = pytest.importorskip("distributed")
    with distributed.Client(dask_cluster) as client:
        raw = client.submit(example_case, 1.0, pure=False)
        assert not isinstance(raw, cf.Future)
        with pytest.raises(AttributeError, match="_condition"):
            cf.wait([raw], timeout=10)
        ex = client.get_executor(pure=False)
        assert isinstance(ex, cf.Executor)
        fut = ex.submit(example_case, 1.0)
        assert isinstance(fut, cf.Future)
        assert [f.result() for f in cf.as_completed([fut], timeout=30)] == [example_case(1.0)]


def test_any_executor_and_progress_bar(capsys):
    spec = SweepSpec(name="threads", function=FUNC, grid={"mass": [1.0, 2.0, -3.0]})
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        res = run_sweep(spec, ex, progress=True)
    assert [r["status"] for r in res.rows] == ["ok", "ok", "failed"]
    assert [r["force"] for r in res.rows[:2]] == [9.81, 2.0 * 9.81]
    err = capsys.readouterr().err
    assert "threads" in err and "3/3" in err and "failed=1" in err


def test_run_sweep_rejects_bad_function_before_submitting():
    spec = SweepSpec(name="bad", function="iehec_ocp.apps.sweep.engine:no_such_case", grid={"mass": [1]})

    class Exploding(cf.Executor):
        def submit(self, *a, **k):  # pragma: no cover - must not be reached
            raise AssertionError("submitted")

    with pytest.raises(SweepSpecError, match="no attribute 'no_such_case'"):
        run_sweep(spec, Exploding(), progress=False)


def test_run_sweep_rejects_non_executor():
    spec = SweepSpec(name="x", function=FUNC, grid={"mass": [1]})
    with pytest.raises(TypeError, match="concurrent.futures.Executor"):
        run_sweep(spec, object(), progress=False)


# --------------------------------------------------------------------------- TOML


def test_from_toml_valid(tmp_path):
    path = _write(
        tmp_path,
        f"""
        [sweep]
        name = "payload"
        function = "{FUNC}"
        description = "payload study"
        [base]
        length = 4.0
        [grid]
        mass = [100, 300, 500]
        [[cases]]
        mass = 50
        gravity = 1.62
        """,
    )
    spec = SweepSpec.from_toml(path)
    assert spec.name == "payload" and spec.function == FUNC
    assert spec.base == {"length": 4.0}
    assert spec.grid == {"mass": (100, 300, 500)}
    assert spec.cases == ({"mass": 50, "gravity": 1.62},)
    assert [c["mass"] for c in expand_cases(spec)] == [100, 300, 500, 50]


@pytest.mark.parametrize(
    ("text", "key", "fragments"),
    [
        (
            '[sweep]\nname = "a"\nfunction = "F"\n[grdi]\nmass = [1]\n',
            "[grdi]",
            ["unknown table", "(did you mean 'grid'?)", "allowed: base, cases, grid, sweep"],
        ),
        (
            '[sweep]\nname = "a"\nfucntion = "F"\n[grid]\nmass = [1]\n',
            "[sweep] fucntion",
            ["unknown key", "did you mean 'function'?", "allowed: description, function, name"],
        ),
        (
            '[sweep]\nname = "a"\nfunction = "F"\n[grid]\nmass = []\n',
            "[grid] mass",
            ["= []", "empty grid", "a non-empty list of values"],
        ),
        (
            '[sweep]\nname = "a"\nfunction = "F"\n[grid]\nmass = 3\n',
            "[grid] mass",
            ["= 3", "not a list"],
        ),
        (
            '[sweep]\nname = "a"\nfunction = "F"\n',
            "[grid]",
            ["the sweep has no case", "[[cases]]"],
        ),
        (
            '[sweep]\nname = "a"\nfunction = "F"\n[grid]\nstatus = [1]\n',
            "[grid] status",
            ["reserved column name"],
        ),
        (
            '[sweep]\nname = "a"\nfunction = "F"\n[[cases]]\nmass = 1\n[[cases]]\nstatus = 2\n',
            "[[cases]] #2 status",
            ["reserved column name"],
        ),
        (
            '[sweep]\nname = "a"\n[grid]\nmass = [1]\n',
            "[sweep] function",
            ["missing key", "package.module:function"],
        ),
        ("[grid]\nmass = [1]\n", "[sweep]", ["missing table"]),
        ('[sweep]\nname = "a"\nfunction = \n', "", ["not valid TOML"]),
    ],
)
def test_from_toml_errors(tmp_path, text, key, fragments):
    path = _write(tmp_path, text.replace('"F"', f'"{FUNC}"'))
    with pytest.raises(SweepSpecError) as info:
        SweepSpec.from_toml(path)
    err = info.value
    assert isinstance(err, InputFileError) and isinstance(err, ValueError)
    assert err.key == key and err.path == str(path)
    message = str(err)
    assert message.startswith(f"{path}: {key}" if key else f"{path}: ")
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    ("function", "fragments"),
    [
        ("iehec_ocp.apps.sweep.engine.example_case", ["malformed path", "package.module:function"]),
        ("iehec_ocp/sweep:example_case", ["malformed path"]),
        ("iehec_ocp.no_such_module:f", ["cannot import module 'iehec_ocp.no_such_module'"]),
        ("iehec_ocp.apps.sweep.engine:exmple_case", ["no attribute 'exmple_case'", "'example_case'?"]),
        ("iehec_ocp.apps.sweep.engine:RESERVED_COLUMNS", ["is a tuple, not a callable"]),
    ],
)
def test_from_toml_bad_function_path(tmp_path, function, fragments):
    path = _write(tmp_path, f'[sweep]\nname = "a"\nfunction = "{function}"\n[grid]\nm = [1]\n')
    with pytest.raises(SweepSpecError) as info:
        SweepSpec.from_toml(path)
    message = str(info.value)
    assert message.startswith(f"{path}: [sweep] function = ")
    assert repr(function) in message
    for fragment in fragments:
        assert fragment in message, message


def test_spec_built_in_code_is_validated():
    with pytest.raises(SweepSpecError, match=r"<SweepSpec>: \[grid\] mass = \[\]: empty grid"):
        SweepSpec(name="a", function=FUNC, grid={"mass": []})
    with pytest.raises(SweepSpecError, match="bad parameter name"):
        SweepSpec(name="a", function=FUNC, cases=[{"not an identifier": 1}])


# --------------------------------------------------------------------------- output


def test_to_csv_whole_and_atomic(tmp_path, pool_result):
    out = tmp_path / "res.csv"
    out.write_text("old content\n")
    assert pool_result.to_csv(out) == out
    assert os.listdir(tmp_path) == ["res.csv"]  # no temp file left behind

    with open(out, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == pool_result.columns
    assert len(rows) == 1 + len(pool_result.rows)
    by_col = [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]
    assert [int(r["case_id"]) for r in by_col] == list(range(9))
    for parsed, row in zip(by_col, pool_result.rows, strict=True):
        for col in ("force", "moment", "energy", "wall_time_s"):
            value = float(parsed[col])
            assert (math.isnan(value) and math.isnan(row[col])) or value == row[col]
        assert parsed["status"] == row["status"] and parsed["error"] == row["error"]
    assert by_col[2]["error"] == "ValueError: mass must be >= 0 kg, got -1.0"
    assert by_col[2]["force"] == "nan"
    assert by_col[0]["delay_s"] == ""  # None -> empty field


def test_to_csv_failure_keeps_old_file_and_no_temp(tmp_path):
    class Unprintable:
        def __str__(self):
            raise RuntimeError("cannot format")

    good = SweepResult(rows=[{"a": 1}], columns=["a"])
    bad = SweepResult(rows=[{"a": 1}, {"a": Unprintable()}], columns=["a"])
    out = tmp_path / "res.csv"
    good.to_csv(out)
    before = out.read_bytes()
    with pytest.raises(RuntimeError, match="cannot format"):
        bad.to_csv(out)
    assert out.read_bytes() == before
    assert os.listdir(tmp_path) == ["res.csv"]


def test_to_parquet_without_pyarrow_or_pandas(tmp_path, monkeypatch):
    for mod in ("pyarrow", "pyarrow.parquet", "pandas"):
        monkeypatch.setitem(sys.modules, mod, None)  # makes `import mod` raise ImportError
    res = SweepResult(rows=[{"a": 1.0}], columns=["a"])
    with pytest.raises(ImportError, match="pip install pyarrow"):
        res.to_parquet(tmp_path / "res.parquet")
    assert os.listdir(tmp_path) == []


def test_to_parquet_round_trip(tmp_path, pool_result):
    pq = pytest.importorskip("pyarrow.parquet")
    out = pool_result.to_parquet(tmp_path / "res.parquet")
    table = pq.read_table(out)
    assert table.column_names == pool_result.columns
    assert table.column("case_id").to_pylist() == list(range(9))
    assert os.listdir(tmp_path) == ["res.parquet"]


def test_as_arrays(pool_result):
    arrays = pool_result.as_arrays()
    assert set(arrays) == set(pool_result.columns)
    assert arrays["case_id"].dtype == int
    assert arrays["force"].dtype == float and np.isnan(arrays["force"][[2, 3, 8]]).all()
    np.testing.assert_array_equal(arrays["mass"][:6], [100, 100, -1, -1, 300, 300])
    assert arrays["delay_s"].dtype == object  # has None
    assert list(arrays["status"][:3]) == ["ok", "ok", "failed"]


# --------------------------------------------------------------------------- executors


def test_make_executor_process_pool_is_spawn():
    ex = make_executor(None, max_workers=1)
    try:
        assert isinstance(ex, cf.ProcessPoolExecutor)
        assert ex._mp_context.get_start_method() == "spawn"
    finally:
        ex.shutdown()


def test_make_executor_errors(monkeypatch):
    with pytest.raises(ValueError, match="unknown scheduler 'dask'.*tcp://host:8786"):
        make_executor("dask", 1)
    with pytest.raises(ValueError, match="max_workers"):
        make_executor(None, 0)
    monkeypatch.setitem(sys.modules, "distributed", None)
    for scheduler in ("local", "tcp://127.0.0.1:1"):
        with pytest.raises(ImportError, match=r"pip install \"iehec-ocp\[dask\]\""):
            make_executor(scheduler, 1)


def test_make_executor_local_cluster():
    pytest.importorskip("distributed")
    spec = SweepSpec(name="local", function=FUNC, grid={"mass": [1.0, 2.0]})
    start = time.perf_counter()
    with make_executor("local", max_workers=1) as ex:
        res = run_sweep(spec, ex, progress=False)
        cluster = ex.cluster
    assert cluster.status.name == "closed"
    assert [r["force"] for r in res.rows] == [9.81, 2.0 * 9.81]
    assert time.perf_counter() - start < 30
