"""Bad inputs as a new user makes them (issue 15), through the command line.

Every case is refused before any work: exit status 2, exactly one error line on stderr, no
traceback, no output folder, and the message names the file, the key or column, the value and
what is allowed.  The CLI runs in this process (fast); a few subprocess runs at the end prove
that the real console script prints no traceback either.
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass, field

import pytest

from iehec_ocp.apps.cli import main

from .conftest import DEFAULT_MODEL, ROOT

MODEL = DEFAULT_MODEL.read_text()
CONVENTIONAL = (ROOT / "models" / "conventional_mass.toml").read_text()
GAINS = (ROOT / "design" / "thesis_pi.toml").read_text()
#: The header of the schedules of the issue: the pump speed and the lift cylinder's four valves.
S = "t,iehec.omega_ref,sv_1A_1.U_in,sv_1A_2.U_in,sv_1B_1.U_in,sv_1B_2.U_in"
EX = "iehec_ocp.apps.sweep.engine:example_case"
TUNE = f"""[tuning]
name = "t"
model = "{ROOT}/models/iehec_mass.toml"
[grid]
cylinders = ["lift"]
directions = [1]
positions = [0.5]
masses = [500.0]
[verify]
step_duration = 0.4
"""


@dataclass
class Case:
    """A command line, the files it reads (written to tmp_path) and what the error line must say.

    ``{tmp}`` in ``argv`` and ``fragments`` is the test's folder, ``{root}`` the repository.
    """

    argv: list[str]
    fragments: list[str]
    files: dict[str, str | bytes] = field(default_factory=dict)
    code: int = 2


def _without(text: str, table: str) -> str:
    """``text`` without the table ``[table]`` and its sub-tables ``[table.x]``."""
    out = re.sub(rf"^\[{table}(\.[^\]]+)?\][^\n]*\n(?:(?!\[).*\n)*", "", text, flags=re.M)
    assert f"[{table}" not in out
    return out


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old  # the case still mutates what it means to
    return text.replace(old, new, 1)


def simulate(*more: str) -> list[str]:
    return ["simulate", "{tmp}/m.toml", *more, "--quiet", "--no-figures", "--out", "{tmp}/out"]


def model_case(old: str, new: str, fragments: list[str], base: str = MODEL) -> Case:
    return Case(simulate(), ["{tmp}/m.toml", *fragments], {"m.toml": _edit(base, old, new)})


def schedule_case(text: str | bytes, fragments: list[str], model: str = MODEL) -> Case:
    return Case(simulate("--schedule", "{tmp}/s.csv", "--gains", "{root}/design/thesis_pi.toml"),
                ["{tmp}/s.csv", *fragments], {"m.toml": model, "s.csv": text})


def gains_case(text: str | bytes, fragments: list[str]) -> Case:
    return Case(simulate("--schedule", "{tmp}/s.csv", "--gains", "{tmp}/g.toml"), ["{tmp}/g.toml", *fragments],
                {"m.toml": MODEL, "s.csv": "t,lift.v_ref\n0,0.05\n", "g.toml": text})


def tune_case(old: str, new: str, fragments: list[str]) -> Case:
    return Case(["tune", "{tmp}/spec.toml", "--no-verify", "--out", "{tmp}/out"], ["{tmp}/spec.toml", *fragments],
                {"spec.toml": _edit(TUNE, old, new)})


def sweep_case(text: str, fragments: list[str]) -> Case:
    return Case(["sweep", "{tmp}/sw.toml", "--out", "{tmp}/out"], ["{tmp}/sw.toml", *fragments],
                {"sw.toml": text})


def option_case(argv: list[str], fragments: list[str]) -> Case:
    return Case(argv, fragments, {"m.toml": MODEL})


CASES: dict[str, Case] = {
    # ------------------------------------------------------------------ model files
    "model: TOML syntax": model_case("[model]", "[model", ["not valid TOML"]),
    "model: empty file": Case(simulate(), ["{tmp}/m.toml", "[model]", "missing table"], {"m.toml": ""}),
    "model: binary file": Case(simulate(), ["{tmp}/m.toml", "not a text file", "UTF-8"],
                               {"m.toml": b"\xf9\x00\x01[model]"}),
    "model: duplicate key": model_case("rho = 870.0", "rho = 870.0\nrho = 880.0",
                                       ["not valid TOML", "the line reads 'rho = 880.0"]),
    "model: nan value": model_case("beta_e_bar = 12000.0", "beta_e_bar = nan",
                                   ["[fluid] beta_e_bar = nan", "must be finite"]),
    "model: inf value": model_case("rho = 870.0", "rho = inf", ["[fluid] rho = inf", "must be finite"]),
    "model: unknown table": model_case("[fluid]", "[fluids]", ["[fluids]", "did you mean 'fluid'", "allowed:"]),
    "model: unknown key": model_case("bore_mm = 100.0", "bore_m = 100.0",
                                     ["[components.lift] bore_m = 100.0", "unknown key", "'bore_mm'"]),
    "model: text for a number": model_case("rho = 870.0", 'rho = "870"', ["[fluid] rho = '870'", "must be a number"]),
    "model: pressure as a list": model_case("pressure_bar = 20.0", "pressure_bar = [20.0]",
                                            ["[initial] pressure_bar = [20.0]", "must be a number",
                                             "allowed: a number of bar (gauge) >= -1"]),
    "model: pressure as text": model_case("pressure_bar = 20.0", 'pressure_bar = "twenty"',
                                          ["[initial] pressure_bar = 'twenty'", "must be a number"]),
    "model: pressure below vacuum": model_case("pressure_bar = 20.0", "pressure_bar = -500",
                                               ["[initial] pressure_bar = -500", "below vacuum", ">= -1"]),
    "model: pressure nan": model_case("pressure_bar = 20.0", "pressure_bar = nan",
                                      ["[initial] pressure_bar = nan", "must be finite"]),
    "model: pressures not a table": model_case("pressure_bar = 20.0", "pressure_bar = 20.0\npressures_bar = 5",
                                               ["[initial] pressures_bar = 5", "must be a table"]),
    "model: pressures of an unknown node": model_case(
        "pressure_bar = 20.0", "pressure_bar = 20.0\npressures_bar = { line3 = 20.0 }",
        ["[initial.pressures_bar] line3 = 20.0", "not a node", "did you mean 'line2' or 'line1'?", "allowed:"]),
    "model: pressures value as text": model_case(
        "pressure_bar = 20.0", 'pressure_bar = 20.0\npressures_bar = { line1 = "x" }',
        ["[initial.pressures_bar] line1 = 'x'", "must be a number"]),
    "model: load = 5": Case(simulate(), ["{tmp}/m.toml", "load = 5", "must be a table"],
                            {"m.toml": "load = 5\n" + _without(MODEL, "load")}),
    "model: nodes = 5": Case(simulate(), ["{tmp}/m.toml", "nodes = 5", "must be a table", "[nodes.<name>]"],
                             {"m.toml": "nodes = 5\n" + _without(MODEL, "nodes")}),
    "model: components = 5": Case(simulate(), ["{tmp}/m.toml", "components = 5", "must be a table"],
                                  {"m.toml": "components = 5\n" + _without(MODEL, "components")}),
    "model: fluid = 5": Case(simulate(), ["{tmp}/m.toml", "fluid = 5", "must be a table"],
                             {"m.toml": "fluid = 5\n" + _without(MODEL, "fluid")}),
    "model: name not a string": model_case('name = "iehec_mass"', "name = 5",
                                           ["[model] name = 5", "must be a string"]),
    "model: x0 beyond the stroke": model_case("x0_mm = 0.0", "x0_mm = 900.0",
                                              ["[load.lift] x0_mm = 900.0", "outside the stroke of cylinder lift",
                                               "allowed: in [0, 530]"]),
    "model: x0 negative": model_case("x0_mm = 0.0", "x0_mm = -5.0", ["[load.lift] x0_mm = -5.0", ">= 0"]),
    "model: mass 1e9 kg": model_case("mass = 500.0               # [kg] (T)\ngravity_sign = -1.0",
                                     "mass = 1e9\ngravity_sign = -1.0",
                                     ["[load.lift] mass = 1000000000.0", "beyond the model's valid range",
                                      "relief setting (250 bar)", "allowed: <= 6.005e+04 kg"]),
    "model: mass zero": model_case("mass = 500.0               # [kg] (T)\ngravity_sign = -1.0",
                                   "mass = 0.0\ngravity_sign = -1.0", ["[load.lift] mass = 0.0", "must be > 0"]),
    "model: gravity sign": model_case("gravity_sign = -1.0", "gravity_sign = 0.5",
                                      ["[load.lift] gravity_sign = 0.5", "+1 or -1"]),
    "model: load type misspelt": model_case('type = "mass"', 'type = "mas"',
                                            ["[load] type = 'mas'", "did you mean 'mass'", "allowed: crane, mass"]),
    "model: load type a list": model_case('type = "mass"', 'type = ["mass"]',
                                          ["[load] type = ['mass']", "unknown load type", "allowed: crane, mass"]),
    "model: component type misspelt": model_case('type = "check_valve"', 'type = "chek_valve"',
                                                 ["[components.cv21] type = 'chek_valve'", "'check_valve'"]),
    "model: unknown node": model_case('b = "hp_relief"', 'b = "hp_relef"',
                                      ["[components.cv21] b = 'hp_relef'", "did you mean 'hp_relief'"]),
    "model: unknown slot": model_case('body = "lift"', 'body = "boom"',
                                      ["[components.lift] body = 'boom'", "slot of [load]", "allowed: lift, tilt"]),
    "model: rod >= bore": model_case("rod_mm = 56.0", "rod_mm = 120.0", ["[components.lift]", "rod_mm = 120",
                                                                         "bore_mm = 100"]),
    "model: relief order": model_case("crack_bar = 20.0", "crack_bar = 300.0",
                                      ["[components.relief20]", "crack_bar = 300", "relief250"]),
    "model: efficiency above 1": model_case("eta_pump = 0.90", "eta_pump = 1.2",
                                            ["[components.iehec] eta_pump = 1.2", "(0, 1]"]),
    "model: missing file": Case(["simulate", "{tmp}/nope.toml", "--quiet", "--out", "{tmp}/out"],
                                ["{tmp}/nope.toml", "cannot read the file", "No such file"]),
    "model: a folder": Case(["simulate", "{tmp}", "--quiet", "--out", "{tmp}/out"], ["{tmp}", "cannot read the file"]),
    "model: 4/3 overlap above u_max": model_case("overlap = 0.5              # (A) spool overlap",
                                                 "overlap = 12.0 #", ["[components.pv_lift] overlap = 12.0",
                                                                      "overlap < u_max = 10 V"], CONVENTIONAL),
    "model: pump band above setting": model_case("dp_band_bar = 2.0", "dp_band_bar = 150.0",
                                                 ["[components.pump] dp_band_bar = 150.0",
                                                  "dp_band_bar < p_set_bar = 100"], CONVENTIONAL),
    # ------------------------------------------------------------------ schedule files
    "schedule: -10 V valve command": schedule_case(f"{S}\n0,100,-10,-10,-10,-10\n0.5,0,0,0,0,0\n",
                                                   ["row 2, column 'sv_1A_1.U_in' = -10.0", "out of its range",
                                                    "allowed: [0, 10] V"]),
    "schedule: 50 V valve command": schedule_case(f"{S}\n0,100,10,50,10,10\n",
                                                  ["row 2, column 'sv_1A_2.U_in' = 50.0", "allowed: [0, 10] V"]),
    "schedule: NaN time": schedule_case(f"{S}\n0,100,10,10,10,10\nnan,0,0,0,0,0\n0.8,0,0,0,0,0\n",
                                        ["row 3, column 't' = nan", "not a finite time"]),
    "schedule: NaN value": schedule_case(f"{S}\n0,nan,10,10,10,10\n",
                                         ["row 2, column 'iehec.omega_ref' = nan", "not a finite number"]),
    "schedule: inf value": schedule_case(f"{S}\n0,100,10,10,inf,10\n",
                                         ["row 2, column 'sv_1B_1.U_in' = inf", "not a finite number"]),
    "schedule: time decreasing": schedule_case(f"{S}\n0,100,10,10,10,10\n1,0,0,0,0,0\n0.5,0,0,0,0,0\n",
                                               ["row 4, column 't' = 0.5", "increase strictly", "allowed: a time > 1"]),
    "schedule: time repeated": schedule_case(f"{S}\n0,100,10,10,10,10\n0,0,0,0,0,0\n",
                                             ["row 3, column 't' = 0.0", "increase strictly"]),
    "schedule: comment lines counted": schedule_case(f"# a comment\n{S}\n0,100,10,10,10,10\n# x\n0,0,0,0,0,0\n",
                                                     ["row 5, column 't' = 0.0", "increase strictly"]),
    "schedule: first column not t": schedule_case("time,iehec.omega_ref\n0,1\n",
                                                  ["row 1, column 1 = 'time'", "first column must be 't'"]),
    "schedule: duplicate column": schedule_case("t,iehec.omega_ref,iehec.omega_ref\n0,1,2\n",
                                                ["row 1, column 'iehec.omega_ref'", "duplicate column name"]),
    "schedule: empty column name": schedule_case("t,,iehec.omega_ref\n0,1,2\n",
                                                 ["row 1, column 2", "a column without a name"]),
    "schedule: v_ref misspelt": schedule_case("t,lift.vref\n0,0.05\n",
                                              ["column 'lift.vref'", "unknown input", "did you mean 'lift.v_ref'",
                                               "or lift.v_ref, tilt.v_ref"]),
    "schedule: input misspelt": schedule_case("t,iehec.omega_rf\n0,1\n",
                                              ["column 'iehec.omega_rf'", "did you mean 'iehec.omega_ref'"]),
    "schedule: speed and v_ref together": schedule_case("t,iehec.omega_ref,lift.v_ref\n0,1,0.05\n",
                                                        ["column 'iehec.omega_ref'", "the velocity PI sets",
                                                         "not both"]),
    "schedule: too few values": schedule_case(f"{S}\n0,100,10\n", ["row 2", "3 values where the header has 6"]),
    "schedule: not a number": schedule_case(f"{S}\n0,fast,10,10,10,10\n",
                                            ["row 2, column 'iehec.omega_ref' = 'fast'", "not a number"]),
    "schedule: empty file": schedule_case("", ["empty schedule file"]),
    "schedule: only comments": schedule_case("# nothing\n\n", ["empty schedule file"]),
    "schedule: header only": schedule_case(f"{S}\n", ["no rows after the header"]),
    "schedule: binary file": schedule_case(b"\xff\xfe\x00t", ["not a text file", "UTF-8"]),
    "schedule: missing file": Case(simulate("--schedule", "{tmp}/nope.csv"),
                                   ["{tmp}/nope.csv", "cannot read the file"], {"m.toml": MODEL}),
    "schedule: F_ext 1e9 N": schedule_case("t,lift.F_ext\n0,0\n0.5,1e9\n",
                                           ["row 3, column 'lift.F_ext' = 1000000000.0",
                                            "beyond the model's valid range", "end stop", "compliance",
                                            "allowed: [-5.841e+05, 5.324e+05] N"]),
    "schedule: F_ext -inf": schedule_case("t,tilt.F_ext\n0,-inf\n", ["row 2, column 'tilt.F_ext'", "not a finite"]),
    "schedule: 4/3 valve +15 V": schedule_case("t,pv_lift.U_in\n0,15\n", ["row 2, column 'pv_lift.U_in' = 15.0",
                                                                         "allowed: [-10, 10] V"], CONVENTIONAL),
    "schedule: 4/3 valve -15 V": schedule_case("t,pv_tilt.U_in\n0,0\n1,-15\n",
                                               ["row 3, column 'pv_tilt.U_in' = -15.0", "[-10, 10] V"],
                                               CONVENTIONAL),
    # ------------------------------------------------------------------ gains files
    "gains: empty file": gains_case("", ["[pi]", "missing table"]),
    "gains: missing file": Case(simulate("--schedule", "{tmp}/s.csv", "--gains", "{tmp}/nope.toml"),
                                ["{tmp}/nope.toml", "cannot read the file"],
                                {"m.toml": MODEL, "s.csv": "t,lift.v_ref\n0,0.05\n"}),
    "gains: negative kp": gains_case(_edit(GAINS, "kp = 1000.0", "kp = -1.0"),
                                     ["[pi] kp = -1.0", "out of range", "allowed: >= 0"]),
    "gains: text for ki": gains_case(_edit(GAINS, "ki = 10000.0", 'ki = "fast"'),
                                     ["[pi] ki = 'fast'", "not a number"]),
    "gains: kp missing": gains_case(_edit(GAINS, "kp = 1000.0", ""), ["[pi] kp", "missing key"]),
    "gains: misspelt key": gains_case(_edit(GAINS, "feedforward = 1.0", "feedfoward = 1.0"),
                                      ["[pi] feedfoward = 1.0", "did you mean 'feedforward'", "allowed:"]),
    "gains: tracking time zero": gains_case(_edit(GAINS, "tracking_time = 0.05", "tracking_time = 0.0"),
                                            ["[pi] tracking_time = 0.0", "allowed: > 0"]),
    "gains: nan": gains_case(_edit(GAINS, "kp = 1000.0", "kp = nan"), ["[pi] kp = nan"]),
    "gains: binary": gains_case(b"\x80\x81", ["not a text file"]),
    # ------------------------------------------------------------------ tuning specs
    "tune: positions a scalar": tune_case("positions = [0.5]", "positions = 0.5",
                                          ["[grid] positions = 0.5", "not a list", "each a number in [0, 1]"]),
    "tune: positions beyond 1": tune_case("positions = [0.5]", "positions = [1.5]",
                                          ["[grid] positions #1 = 1.5", "out of range", "[0, 1]"]),
    "tune: negative step duration": tune_case("step_duration = 0.4", "step_duration = -1.0",
                                              ["[verify] step_duration = -1.0", "out of range", "> 0"]),
    "tune: zero step duration": tune_case("step_duration = 0.4", "step_duration = 0.0",
                                          ["[verify] step_duration = 0.0", "> 0"]),
    "tune: unknown cylinder": tune_case('cylinders = ["lift"]', 'cylinders = ["boom"]',
                                        ["[grid] cylinders #1 = 'boom'", "not a cylinder of", "allowed: lift, tilt"]),
    "tune: mass beyond the valid range": tune_case("masses = [500.0]", "masses = [1e9]",
                                                   ["[grid] masses #1 = 1000000000.0", "beyond the model's valid range",
                                                    "allowed: <= "]),
    "tune: negative mass": tune_case("masses = [500.0]", "masses = [-5.0]", ["[grid] masses #1 = -5.0", "> 0"]),
    "tune: direction 2": tune_case("directions = [1]", "directions = [2]",
                                   ["[grid] directions #1 = 2", "not one of the choices", "allowed: 1, -1"]),
    "tune: method misspelt": tune_case('name = "t"', 'name = "t"\nmethod = "migoo"',
                                       ["[tuning] method = 'migoo'", "did you mean 'migo'"]),
    "tune: Ms_max below 1": tune_case('name = "t"', 'name = "t"\nMs_max = 0.9', ["[tuning] Ms_max = 0.9", "> 1"]),
    "tune: unknown table": tune_case("[verify]", "[verfy]", ["[verfy]", "unknown table", "did you mean 'verify'"]),
    "tune: speed too high": tune_case("[verify]", "speed = 0.5\n[verify]", ["[grid] speed = 0.5", "(0, 0.15]"]),
    "tune: missing model": Case(["tune", "{tmp}/spec.toml", "--no-verify", "--out", "{tmp}/out"],
                                ["[tuning] model = '{root}/models/nope.toml'", "no such file",
                                 "allowed: a model file, relative to the spec file"],
                                {"spec.toml": _edit(TUNE, "iehec_mass.toml", "nope.toml")}),
    # ------------------------------------------------------------------ sweep specs
    "sweep: grid name misspelt": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nmas = [1.0, 2.0]\n',
                                            ["[grid] mas = [1.0, 2.0]", "not an argument of the case function",
                                             "did you mean 'mass'", "example_case(mass, length"]),
    "sweep: base name misspelt": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[base]\nlenght = 1.0\n'
                                            "[grid]\nmass = [1.0]\n",
                                            ["[base] lenght = 1.0", "did you mean 'length'"]),
    "sweep: case name misspelt": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[[cases]]\nmass = 1.0\n'
                                            "[[cases]]\nmass = 2.0\ngravty = 1.0\n",
                                            ["[[cases]] #2 gravty = 1.0", "did you mean 'gravity'"]),
    "sweep: text for a number": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nmass = [1.0, "x"]\n',
                                           ["[grid] mass #2 = 'x'", "wrong type for argument 'mass'",
                                            "allowed: a number"]),
    "sweep: bool for a number": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[base]\nmass = true\n'
                                           "[grid]\nlength = [1.0]\n", ["[base] mass = True", "wrong type"]),
    "sweep: required argument missing": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\n'
                                                   "length = [1.0]\n",
                                                   ["[base] mass", "missing argument", "no default"]),
    "sweep: function misspelt": sweep_case('[sweep]\nname = "a"\nfunction = '
                                           '"iehec_ocp.apps.sweep.engine:exmple_case"\n[grid]\nmass = [1.0]\n',
                                           ["[sweep] function", "did you mean 'example_case'"]),
    "sweep: grid not a list": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nmass = 3\n',
                                         ["[grid] mass = 3", "not a list"]),
    "sweep: no case": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n', ["the sweep has no case"]),
    "sweep: reserved name": sweep_case(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nstatus = [1]\n',
                                       ["[grid] status", "reserved column name"]),
    # ------------------------------------------------------------------ command-line options
    "option: negative duration": option_case(simulate("--duration", "-1"),
                                             ["argument --duration: -1 is out of range", "seconds > 0"]),
    "option: nan duration": option_case(simulate("--duration", "nan"), ["argument --duration: nan"]),
    "option: duration not a number": option_case(simulate("--duration", "abc"),
                                                 ["argument --duration: 'abc' is not a number"]),
    "option: zero tolerance": option_case(simulate("--rtol", "0"), ["argument --rtol: 0 is out of range",
                                                                       "(0, 0.1)"]),
    "option: zero output step": option_case(simulate("--dt-out", "0"), ["argument --dt-out: 0"]),
    "option: unknown cycle": option_case(simulate("--cycle", "thesys"), ["argument --cycle", "'thesys'",
                                                                            "thesis"]),
    "option: joystick on a mass load": option_case(simulate("--cycle", "joystick", "--gains",
                                                            "{root}/design/thesis_pi.toml"),
                                                   ["{tmp}/m.toml", "joystick cycle needs a crane load"]),
    "option: zero workers": Case(["sweep", "{root}/studies/sweep_payload.toml", "--workers", "0"],
                                 ["argument --workers: 0 is out of range", "integer >= 1"]),
    "option: linearize unknown cylinder": option_case(["linearize", "{tmp}/m.toml", "--cylinder", "lfit", "--out",
                                                       "{tmp}/out"], ["--cylinder 'lfit'", "did you mean 'lift'",
                                                                      "allowed: lift, tilt"]),
    "option: linearize beyond the stroke": option_case(["linearize", "{tmp}/m.toml", "--position", "0.6", "--out",
                                                        "{tmp}/out"], ["--position 0.6", "allowed: [0, 0.53] m"]),
    "option: linearize reduce 0": option_case(["linearize", "{tmp}/m.toml", "--reduce", "0"],
                                              ["argument --reduce: 0 is out of range"]),
    "option: unknown command": Case(["simulat", "x"], ["invalid choice: 'simulat'"]),
}


def test_at_least_80_cases_of_every_kind():
    kinds = {name.split(":")[0] for name in CASES}
    assert len(CASES) >= 80 and kinds == {"model", "schedule", "gains", "tune", "sweep", "option"}


def _run(case: Case, tmp_path, capsys) -> tuple[int, str]:
    for name, content in case.files.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    argv = [a.format(tmp=tmp_path, root=ROOT) for a in case.argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_refused_with_one_clear_line(name, tmp_path, capsys):
    case = CASES[name]
    code, err = _run(case, tmp_path, capsys)
    assert code == case.code, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error: " in line]
    assert len(lines) == 1, err
    for fragment in case.fragments:
        fragment = fragment.format(tmp=tmp_path, root=ROOT)
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"
    assert not (tmp_path / "out").exists()  # refused before any output


def test_byte_order_mark_is_ignored(tmp_path, capsys):
    case = schedule_case("\ufefft,lift.v_ref\n0,0.0\n", [])
    case.argv = [*case.argv, "--duration", "0.01"]
    code, err = _run(case, tmp_path, capsys)
    assert code == 0, err
    assert (tmp_path / "out" / "results.csv").exists()


def test_range_warning_is_one_line_and_the_run_goes_on(tmp_path, capsys):
    """A force the circuit cannot hold at its relief setting, but the end stop can: a warning, not an error."""
    case = schedule_case("t,lift.F_ext\n0,-3e5\n", [])
    case.argv = [*case.argv, "--duration", "0.02"]
    code, err = _run(case, tmp_path, capsys)
    assert code == 0, err
    (line,) = err.splitlines()
    assert line.startswith("iehec-ocp simulate: warning: ") and str(tmp_path / "s.csv") in line
    assert "row 2, column 'lift.F_ext' = -300000.0" in line and "sinks onto its end stop" in line


def test_piston_leaving_its_stroke_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    """Inputs the validation lets through (here: switched off) and a piston pressed through its end stop:
    the run stops with the cylinder, the time and the forces, exit status 1 (the inputs were accepted)."""
    import iehec_ocp.io.validation as validation

    monkeypatch.setattr(validation, "validate_run", lambda *a, **k: None)
    case = schedule_case("t,tilt.F_ext\n0,0\n0.05,1e6\n", [])
    case.argv = [*case.argv, "--duration", "0.2"]
    code, err = _run(case, tmp_path, capsys)
    assert code == 1, err
    (line,) = err.splitlines()
    assert line.startswith("iehec-ocp simulate: error: tilt left its stroke at t = 0.05")
    for fragment in ("beyond the extended end of its 780 mm stroke", "compliance of 5.22 mm", "end stop",
                     "tilt.F_ext 1e+06 N"):
        assert fragment in line, line
    assert not (tmp_path / "out" / "results.csv").exists()


def test_sweep_with_failed_cases_exits_1_with_the_count(tmp_path, capsys):
    spec = tmp_path / "sw.toml"
    spec.write_text(f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nmass = [1.0, -1.0]\n')
    code = main(["sweep", str(spec), "--workers", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 1
    assert "iehec-ocp sweep: error: 1 of 2 cases failed" in err and "Traceback" not in err


@pytest.mark.parametrize("args, files, fragments", [
    (["simulate", "{tmp}/m.toml", "--schedule", "{tmp}/s.csv", "--out", "{tmp}/out"],
     {"m.toml": MODEL, "s.csv": f"{S}\n0,100,-10,-10,-10,-10\n0.5,0,0,0,0,0\n"}, ["out of its range"]),
    (["simulate", "{tmp}/m.toml", "--out", "{tmp}/out"], {"m.toml": b"\xf9\x00"}, ["not a text file"]),
    (["sweep", "{tmp}/sw.toml"], {"sw.toml": f'[sweep]\nname = "a"\nfunction = "{EX}"\n[grid]\nmas = [1]\n'},
     ["did you mean 'mass'"]),
])
def test_console_script_prints_no_traceback(tmp_path, args, files, fragments):
    for name, content in files.items():
        (tmp_path / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    argv = [a.format(tmp=tmp_path) for a in args]
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", *argv], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.splitlines()) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in proc.stderr
