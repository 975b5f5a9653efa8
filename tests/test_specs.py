"""The input-file layer: one error type, one did-you-mean, the pydantic spec validation and the atomic writer."""

from __future__ import annotations

import os
import pickle
import stat

import numpy as np
import pytest

from iehec_ocp.apps.cli import main
from iehec_ocp.apps.sweep.spec import SweepSpecError
from iehec_ocp.control.gains import GainsFileError, load_gains
from iehec_ocp.io.errors import NO_VALUE, InputFileError, did_you_mean
from iehec_ocp.io.files import atomic_path, write_atomic
from iehec_ocp.io.model_file import ModelFileError
from iehec_ocp.io.schedule import ScheduleError
from iehec_ocp.io.specs import key_path
from iehec_ocp.ocp.problem import OcpProblem, ProblemError, Target, load_problem
from iehec_ocp.tuning.spec import TuningSpecError, load_tuning_spec

from .conftest import DEFAULT_MODEL

PROBLEM = f"""
[problem]
model = "{DEFAULT_MODEL}"
horizon = 0.6
slot = 0.1
[[targets]]
cylinder = "lift"
time = 0.6
position_mm = 30.0
[[targets]]
cylinder = "tilt"
time = 0.6
position_mm = 700.0
tolerance_mm = 3.0
"""


def _write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _problem_error(tmp_path, text) -> ProblemError:
    path = _write(tmp_path, text)
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert str(info.value).startswith(f"{path}: ")
    assert info.value.path == str(path)
    return info.value


# --------------------------------------------------------------------------- the error type


def test_every_input_file_error_is_one_type():
    for cls in (ModelFileError, ScheduleError, ProblemError, TuningSpecError, SweepSpecError, GainsFileError):
        assert issubclass(cls, InputFileError) and issubclass(cls, ValueError)


def test_message_format_leaves_out_unknown_parts():
    err = InputFileError("out of range", path="f.toml", key="[grid] speed", value=0.5, allowed="in (0, 0.15]")
    assert str(err) == "f.toml: [grid] speed = 0.5: out of range; allowed: in (0, 0.15]"
    assert str(InputFileError("missing key", path="f.toml", key="[tuning] model")) == \
        "f.toml: [tuning] model: missing key"
    assert str(InputFileError("infeasible")) == "infeasible"
    assert InputFileError("x").value is NO_VALUE
    moved = ProblemError("out of range", key="[problem] slot", value=-1.0).located("p.toml")
    assert type(moved) is ProblemError and str(moved) == "p.toml: [problem] slot = -1.0: out of range"


def test_errors_pickle_with_their_parts():
    for err in (ModelFileError("m.toml", "[fluid] rho", "must be > 0", value=-1.0),
                ProblemError("not a number", path="p.toml", key="[problem] slot", value="x", allowed="a number"),
                ProblemError("p.toml: infeasible")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
        assert (back.path, back.key, back.value, back.allowed) == (err.path, err.key, err.value, err.allowed)


def test_did_you_mean():
    assert did_you_mean("hesian", ["hessian", "degree"]) == " (did you mean 'hessian'?)"
    assert did_you_mean("zzz", ["hessian", "degree"]) == ""
    assert did_you_mean("chek_valve", ["check_valve", "po_check_valve", "cylinder"], n=2) == \
        " (did you mean 'check_valve' or 'po_check_valve'?)"


@pytest.mark.parametrize("loc, data, expected", [
    (("constraints", "v_max"), {"constraints": {"v_max": 1}}, "[constraints] v_max"),
    (("targets", 1, "tolerance_mm"), {"targets": [{}, {"tolerance_mm": -1}]}, "[[targets]] #2 tolerance_mm"),
    (("initial", "lift.x"), {"initial": {"lift.x": "a"}}, '[initial] "lift.x"'),
    (("solver", "starts", 0), {"solver": {"starts": ["x"]}}, "[solver] starts #1"),
    (("tunning",), {"tunning": {}}, "[tunning]"),
    (("problem",), {"problem": 3}, "problem"),
    (("load", "lift", "mass"), {"load": {"lift": {"mass": 1}}}, "[load.lift] mass"),
])
def test_key_path(loc, data, expected):
    assert key_path(loc, data) == expected


# --------------------------------------------------------------------------- the problem file


def test_unknown_key_names_suggestion_and_allowed_keys(tmp_path):
    err = _problem_error(tmp_path, PROBLEM + "[solver]\nhesian = 'exact'\n")
    assert (err.key, err.value) == ("[solver] hesian", "exact")
    assert err.reason == "unknown key (did you mean 'hessian'?)"
    assert "hessian" in err.allowed.split(", ") and "degree" in err.allowed.split(", ")


def test_unknown_key_wins_over_the_missing_key_it_causes(tmp_path):
    err = _problem_error(tmp_path, PROBLEM.replace("horizon = 0.6", "hoizon = 0.6"))
    assert err.key == "[problem] hoizon" and "did you mean 'horizon'?" in err.reason


def test_unknown_table_has_a_suggestion(tmp_path):
    err = _problem_error(tmp_path, PROBLEM + "[costraints]\nv_max = 0.1\n")
    assert str(err).endswith("[costraints]: unknown table (did you mean 'constraints'?); allowed: "
                             "constraints, initial, objective, params, problem, solver, targets")


def test_out_of_range_in_an_array_of_tables(tmp_path):
    err = _problem_error(tmp_path, PROBLEM.replace("tolerance_mm = 3.0", "tolerance_mm = -1.0"))
    assert str(err).endswith("[[targets]] #2 tolerance_mm = -1.0: out of range; allowed: > 0")


@pytest.mark.parametrize("change, key, value, words", [
    (("horizon = 0.6", "horizon = '0.6'"), "[problem] horizon", "0.6", ["not a number", "a number > 0"]),
    (("slot = 0.1", "slot = 0.1\nname = 3"), "[problem] name", 3, ["not a string"]),
    (("[[targets]]", "[solver]\nmax_iter = 2.5\n[[targets]]"), "[solver] max_iter", 2.5,
     ["not an integer", "an integer >= 1"]),
    (("[[targets]]", "[solver]\nvalve_dynamics = 1\n[[targets]]"), "[solver] valve_dynamics", 1,
     ["not true or false"]),
    (("[[targets]]", "[solver]\ndegree = 12\n[[targets]]"), "[solver] degree", 12, ["out of range", "in [1, 9]"]),
    (("[[targets]]", "[solver]\nstarts = ['thesis', 'sequental']\n[[targets]]"), "[solver] starts #2",
     "sequental", ["did you mean 'sequential'?", "'thesis', 'sequential'"]),
    (("[[targets]]", "[constraints]\nvalves = 'tow'\n[[targets]]"), "[constraints] valves", "tow",
     ["not one of the choices (did you mean 'two'?)", "allowed: 'two', 'one', 'choice'"]),
    (("[[targets]]", "[constraints]\nv_max = nan\n[[targets]]"), "[constraints] v_max", None,
     ["not a finite number"]),
    (("[[targets]]", "[initial]\n'lift.x' = 'a'\n[[targets]]"), '[initial] "lift.x"', "a", ["not a number"]),
    (("time = 0.6\nposition_mm = 30.0", "time = 0.55\nposition_mm = 30.0"), "[[targets]] #1 time", 0.55,
     ["not a multiple of slot = 0.1", "lift"]),
])
def test_problem_file_errors(tmp_path, change, key, value, words):
    err = _problem_error(tmp_path, PROBLEM.replace(*change, 1))
    assert err.key == key
    if value is not None:
        assert err.value == value
    for w in words:
        assert w in str(err), str(err)


def test_missing_key_and_table_and_model_file(tmp_path):
    err = _problem_error(tmp_path, PROBLEM.replace("slot = 0.1\n", ""))
    assert (err.key, err.value, err.reason) == ("[problem] slot", NO_VALUE, "missing key")
    err = _problem_error(tmp_path, "[[targets]]" + PROBLEM.split("[[targets]]", 1)[1])
    assert (err.key, err.reason) == ("[problem]", "missing table")
    err = _problem_error(tmp_path, PROBLEM.replace(str(DEFAULT_MODEL), "nope.toml"))
    assert err.key == "[problem] model" and f"no such file ({tmp_path / 'nope.toml'})" in err.reason


def test_problem_paths_are_relative_to_the_file(tmp_path, monkeypatch):
    sub = tmp_path / "design"
    sub.mkdir()
    (tmp_path / "m.toml").write_text(DEFAULT_MODEL.read_text())
    path = _write(sub, PROBLEM.replace(str(DEFAULT_MODEL), "../m.toml"))
    monkeypatch.chdir(sub.parent.parent)
    assert load_problem(path).model == (tmp_path / "m.toml").resolve()


def test_problem_built_in_python_has_no_model_and_is_validated():
    prob = OcpProblem(name="py", horizon=1.0, slot=0.1, targets=(Target("lift", 1.0, 0.1, 0.005),))
    assert prob.model is None and prob.conventional_model is None and prob.n_slots == 10
    assert prob.with_(horizon=2.0).n_slots == 20
    with pytest.raises(ProblemError, match=r"<problem>: \[problem\] horizon = 1.05: not a multiple of slot"):
        prob.with_(horizon=1.05)
    with pytest.raises(ProblemError, match=r"\[constraints\] valves = 'tow': .*did you mean 'two'"):
        prob.with_(valves="tow")


# --------------------------------------------------------------------------- tuning spec, gains file


TUNING = """
[tuning]
name = "t"
model = "../models/m.toml"
hand_gains = "hand.toml"
[grid]
positions = [0.5]
"""


def test_tuning_spec_paths_are_relative_to_the_spec(tmp_path, monkeypatch):
    (tmp_path / "design").mkdir()
    path = _write(tmp_path / "design", TUNING, "spec.toml")
    monkeypatch.chdir("/")
    spec = load_tuning_spec(path)
    assert spec.model == (tmp_path / "models" / "m.toml").resolve()
    assert spec.hand_gains == (tmp_path / "design" / "hand.toml").resolve()
    assert spec.output is None and spec.positions == (0.5,)


@pytest.mark.parametrize("change, expected", [
    (("name = \"t\"", "name = \"t\"\nMs_max = '1.4'"), "[tuning] Ms_max = '1.4': not a number; allowed: a number > 1"),
    (("positions = [0.5]", "positions = [0.5, 1.5]"),
     "[grid] positions #2 = 1.5: out of range; allowed: in [0, 1]"),
    (("positions = [0.5]", "positions = []"), "[grid] positions = []: empty; allowed: fractions of the stroke"),
    (("positions = [0.5]", "directions = [1, 2]"), "[grid] directions #2 = 2: not one of the choices; allowed: 1, -1"),
    (("[grid]", "[grid]\nmases = [1.0]"), "[grid] mases = [1.0]: unknown key (did you mean 'masses'?)"),
    (("[grid]", "[verify]\nstep = 0.5\n[grid]"), "[verify] step = 0.5: out of range; allowed: in (0, 0.1)"),
])
def test_tuning_spec_errors(tmp_path, change, expected):
    path = _write(tmp_path, TUNING.replace(*change), "spec.toml")
    with pytest.raises(TuningSpecError) as info:
        load_tuning_spec(path)
    assert str(info.value).startswith(f"{path}: {expected}"), str(info.value)


def test_gains_file_errors(tmp_path):
    path = _write(tmp_path, "[pi]\nkp = 1.0\nki = 2\nfeedfoward = 1.0\n", "g.toml")
    with pytest.raises(GainsFileError, match=r"g\.toml: \[pi\] feedfoward = 1.0: unknown key \(did you mean "
                                             r"'feedforward'\?\); allowed: feedforward, ki, kp, tracking_time"):
        load_gains(path)
    path = _write(tmp_path, "[pi]\nkp = -1.0\nki = 2\n", "g.toml")
    with pytest.raises(GainsFileError, match=r"\[pi\] kp = -1.0: out of range; allowed: >= 0"):
        load_gains(path)
    path = _write(tmp_path, "[other]\nx = 1\n[pi]\nkp = 1\nki = 2\n", "g.toml")
    g = load_gains(path)  # other tables of a design file are ignored
    assert (g.kp, g.ki, g.feedforward, g.tracking_time) == (1.0, 2.0, 1.0, 0.05)


# --------------------------------------------------------------------------- the command line


def test_cli_prints_one_line_without_traceback(tmp_path, capsys):
    path = _write(tmp_path, TUNING + "speed = 0.5\n", "spec.toml")
    assert main(["tune", str(path), "--no-verify", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == f"iehec-ocp tune: error: {path}: [grid] speed = 0.5: out of range; allowed: in (0, 0.15]\n"


# --------------------------------------------------------------------------- the atomic writer


def test_write_atomic_text_and_bytes(tmp_path):
    out = tmp_path / "sub" / "a.txt"
    assert write_atomic(out, "héllo\n") == out and out.read_text(encoding="utf-8") == "héllo\n"
    write_atomic(out, b"\x00\x01")
    assert out.read_bytes() == b"\x00\x01"
    assert os.listdir(out.parent) == ["a.txt"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask  # not mkstemp's 0o600


def test_atomic_path_keeps_old_file_on_failure_and_the_suffix(tmp_path):
    out = tmp_path / "r.npz"
    out.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer failed")
    assert out.read_bytes() == b"old" and os.listdir(tmp_path) == ["r.npz"]
    with atomic_path(out) as tmp:
        assert tmp.suffix == ".npz" and tmp.parent == tmp_path
        np.savez(tmp, a=np.arange(3))
    assert os.listdir(tmp_path) == ["r.npz"]
    np.testing.assert_array_equal(np.load(out)["a"], np.arange(3))
