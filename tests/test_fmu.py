"""FMU export (issue 17): every bundled model exports and FMPy (a tool that is not ours) validates it;
the open-loop check run through FMPy's CVode agrees with our simulator; parameter changes through FMPy
equal the same change in a model file; the closed loop as an FMU; the plain-C velocity PI; clear errors.

Each FMU is built once per session at -O0 (fast to compile); the simulations are the full 8 s run at
rtol 1e-6 (about 0.1-0.3 s each).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from iehec_ocp.apps.cli import main  # noqa: E402
from iehec_ocp.apps.fmu.build import find_compiler  # noqa: E402
from iehec_ocp.apps.fmu.controller import build_example, export_velocity_pi_c  # noqa: E402
from iehec_ocp.apps.fmu.errors import FmuExportError  # noqa: E402
from iehec_ocp.apps.fmu.export import export_fmu, export_system_fmu  # noqa: E402
from iehec_ocp.apps.fmu.fmpy_run import open_loop_schedule, simulate_with_fmpy, validate_with_fmpy  # noqa: E402
from iehec_ocp.control.gains import load_gains  # noqa: E402
from iehec_ocp.control.velocity_pi import close_velocity_loop  # noqa: E402
from iehec_ocp.io.model_file import load_model  # noqa: E402
from iehec_ocp.io.schedule import Schedule  # noqa: E402
from iehec_ocp.simulation.simulator import Simulator  # noqa: E402

from .conftest import DEFAULT_GAINS, DEFAULT_MODEL, ROOT  # noqa: E402

RTOL = 1e-6
MODELS = ("iehec_mass", "conventional_mass", "iehec_crane")


@pytest.fixture(scope="session")
def fmu_dir():
    d = Path(tempfile.mkdtemp(prefix="iehec_fmu_test_"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="session")
def exports(fmu_dir):
    """One FMU per bundled model (the mass model with both interfaces)."""
    return {m: export_fmu(ROOT / "models" / f"{m}.toml", fmu_dir / f"{m}.fmu",
                          kind="both" if m == "iehec_mass" else "me", optimization="-O0") for m in MODELS}


@pytest.fixture(scope="session")
def mass_fmu(exports):
    return exports["iehec_mass"].path


@pytest.fixture(scope="session")
def open_loop_reference(plant):
    """Our simulator on the open-loop check run (what ``iehec-ocp simulate --schedule F --rtol 1e-6`` does)."""
    schedule = open_loop_schedule(plant)
    return schedule, Simulator(plant, rtol=RTOL, atol=RTOL).run(schedule, 8.0)


def _description(path) -> ET.Element:
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _variables(path) -> dict[str, ET.Element]:
    return {v.get("name"): v for v in _description(path).iter("ScalarVariable")}


@pytest.mark.parametrize("name", MODELS)
def test_every_bundled_model_exports_and_fmpy_validates_it(exports, name):
    res = exports[name]
    assert res.binary and res.path.exists()
    assert validate_with_fmpy(res.path) == []
    with zipfile.ZipFile(res.path) as z:
        names = z.namelist()
    assert any(n.startswith("binaries/") and n.endswith(res.model.identifier + ".so") for n in names)
    assert "sources/fmi2_wrapper.c" in names and "sources/model_config.h" in names
    system = load_model(ROOT / "models" / f"{name}.toml").system
    variables = _variables(res.path)
    for n in (*system.state_names, *system.input_names, *system.param_names, *system.output_names):
        assert n in variables, n
    assert all(f"der({n})" in variables for n in system.state_names)


def test_model_description_carries_the_model_file(mass_fmu, plant):
    v = _variables(mass_fmu)
    bore = v["lift.bore"]
    assert bore.get("causality") == "parameter" and bore.get("variability") == "tunable"
    assert "bore_mm = 100.0" in bore.get("description") and "# (P)" in bore.get("description")
    real = bore.find("Real")
    assert real.get("unit") == "m" and real.get("displayUnit") == "mm" and float(real.get("start")) == 0.1
    assert "(T)" in v["sv_1A_1.q_nom"].get("description")
    assert v["fluid.beta_e"].find("Real").get("unit") == "Pa"
    for n, x0 in zip(plant.state_names, plant.x0, strict=True):
        assert float(v[n].find("Real").get("start")) == pytest.approx(x0, abs=0, rel=1e-15)
        assert v[n].get("initial") == "exact"
    assert v["lift.x"].get("causality") == "output"  # a state and an output
    assert v["E.electric.total"].find("Real").get("unit") == "J"
    units = {u.get("name"): u for u in _description(mass_fmu).iter("Unit")}
    assert units["Pa"].find("BaseUnit").attrib == {"kg": "1", "m": "-1", "s": "-2"}


def test_model_structure_is_the_jacobian_sparsity(mass_fmu, plant):
    root = _description(mass_fmu)
    names = [v.get("name") for v in root.iter("ScalarVariable")]
    deps = {names[int(u.get("index")) - 1]: {names[int(i) - 1] for i in u.get("dependencies").split()}
            for u in root.find("ModelStructure").find("Derivatives")}
    assert deps["der(lift.x)"] == {"lift.v"}
    rows, cols = ca.jacobian_sparsity(plant.xdot, ca.vertcat(plant.x, plant.u)).get_triplet()
    z = [*plant.state_names, *plant.input_names]
    for i, n in enumerate(plant.state_names):
        assert deps[f"der({n})"] == {z[c] for r, c in zip(rows, cols, strict=True) if r == i}, n


def _instance(path, tmp):
    md = fmpy.read_model_description(str(path))
    unzip = fmpy.extract(str(path), str(tmp))
    fmu = fmpy.fmi2.FMU2Model(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.modelExchange.modelIdentifier,
                              instanceName="test")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    return md, fmu


def test_parameters_and_directional_derivatives_are_the_casadi_model(mass_fmu, plant, tmp_path):
    md, fmu = _instance(mass_fmu, tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    changes = {"load.lift.mass": 800.0, "fluid.beta_e": 1.0e9, "iehec.eta_vol": 0.9}
    fmu.setReal([vr[k] for k in changes], list(changes.values()))
    u = plant.inputs_with({"iehec.omega_ref": 150.0, "sv_1A_1.U_in": 10.0})
    fmu.setReal([vr["iehec.omega_ref"], vr["sv_1A_1.U_in"]], [150.0, 10.0])
    x = plant.x0 + np.linspace(0, 1, plant.nx) * plant.state_nominal * 1e-2
    fmu.setReal([vr[n] for n in plant.state_names], list(x))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    p = plant.params_with(changes)
    want = np.asarray(plant.f(x, u, p)).ravel()
    got = np.array(fmu.getReal([vr[f"der({n})"] for n in plant.state_names]))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    jac = np.asarray(ca.Function("j", [plant.x, plant.u, plant.p], [ca.jacobian(plant.xdot, plant.x)])(x, u, p))
    k = plant.state("lift.v")
    dd = fmu.getDirectionalDerivative([vr[f"der({n})"] for n in plant.state_names], [vr["lift.v"]], [1.0])
    np.testing.assert_allclose(dd, jac[:, k], rtol=1e-12, atol=1e-9)
    fmu.terminate()
    fmu.freeInstance()


def test_open_loop_run_through_fmpy_cvode_agrees_with_our_simulator(mass_fmu, open_loop_reference):
    schedule, ours = open_loop_reference
    out = ["lift.x", "tilt.x", "E.electric.total"]
    res = simulate_with_fmpy(mass_fmu, schedule, 8.0, rtol=RTOL, output=out, output_interval=0.01)
    for n in ("lift.x", "tilt.x"):
        assert np.abs(np.interp(res["time"], ours.t, ours.state(n)) - res[n]).max() < 1e-4, n
    e = ours.integral("electric.total")[-1]
    assert res["E.electric.total"][-1] == pytest.approx(e, rel=5e-3)
    assert ours.state("lift.x").max() > 0.15 and ours.state("tilt.x").min() < 0.45  # the run moves both


def test_co_simulation_with_the_embedded_solver_agrees(mass_fmu, open_loop_reference):
    schedule, ours = open_loop_reference
    out = ["lift.x", "tilt.x", "E.electric.total"]
    res = simulate_with_fmpy(mass_fmu, schedule, 8.0, output=out, output_interval=0.01, fmi_type="CoSimulation")
    for n in ("lift.x", "tilt.x"):
        assert np.abs(np.interp(res["time"], ours.t, ours.state(n)) - res[n]).max() < 1e-4, n
    assert res["E.electric.total"][-1] == pytest.approx(ours.integral("electric.total")[-1], rel=5e-3)


def test_a_load_mass_set_through_fmpy_equals_the_model_file_change(mass_fmu, plant, model_file, tmp_path):
    schedule = open_loop_schedule(plant)
    heavy = tmp_path / "heavy.toml"
    model_file.data["load"]["lift"]["mass"] = 900.0
    try:
        model_file.save(heavy)
    finally:
        model_file.data["load"]["lift"]["mass"] = 500.0
    ours = Simulator(load_model(heavy).system, rtol=RTOL, atol=RTOL).run(schedule, 2.0)
    light = Simulator(plant, rtol=RTOL, atol=RTOL).run(schedule, 2.0)
    res = simulate_with_fmpy(mass_fmu, schedule, 2.0, rtol=RTOL, start_values={"load.lift.mass": 900.0},
                             output=["lift.x", "E.electric.total"], output_interval=0.01)
    diff = np.abs(np.interp(res["time"], ours.t, ours.state("lift.x")) - res["lift.x"]).max()
    effect = abs(ours.integral("electric.total")[-1] - light.integral("electric.total")[-1])
    assert diff < 1e-5
    assert res["E.electric.total"][-1] == pytest.approx(ours.integral("electric.total")[-1], rel=1e-4)
    assert effect > 100 * abs(res["E.electric.total"][-1] - ours.integral("electric.total")[-1])


def test_closed_velocity_loop_fmu_is_driven_by_valves_and_velocity_references(fmu_dir, closed_loop, topology):
    res = export_fmu(DEFAULT_MODEL, fmu_dir / "mass_pi.fmu", loop="velocity-pi", gains=DEFAULT_GAINS,
                     optimization="-O0")
    assert validate_with_fmpy(res.path) == []
    v = _variables(res.path)
    assert "iehec.omega_ref" not in v and v["lift.v_ref"].get("causality") == "input"
    assert float(v["pi.kp"].find("Real").get("start")) == load_gains(DEFAULT_GAINS).kp
    lift = {f"{x}.U_in": topology.u_max for x in topology.cylinder("lift").valves}
    schedule = Schedule.constant({"lift.v_ref": 0.05, **lift})
    ours = Simulator(closed_loop, rtol=RTOL, atol=RTOL).run(schedule, 1.0)
    got = simulate_with_fmpy(res.path, schedule, 1.0, rtol=RTOL, output=["lift.x", "lift.v"], output_interval=0.01)
    assert got["lift.v"][-1] == pytest.approx(0.05, abs=2e-3)
    assert np.abs(np.interp(got["time"], ours.t, ours.state("lift.x")) - got["lift.x"]).max() < 1e-4


def test_position_loop_and_source_code_fmu(fmu_dir, tmp_path):
    res = export_fmu(DEFAULT_MODEL, fmu_dir / "mass_position.fmu", loop="position", gains=DEFAULT_GAINS,
                     kind="cs", source_only=True)
    assert not res.binary and validate_with_fmpy(res.path) == []
    assert _variables(res.path)["lift.v_avg"].get("causality") == "input"
    if shutil.which("cmake") is None:
        pytest.skip("cmake (FMPy's source build) not on PATH")
    from fmpy.build import build_platform_binary

    unzip = Path(fmpy.extract(str(res.path), str(tmp_path / "x")))
    build_platform_binary(unzip.resolve())
    assert list((unzip / "binaries").rglob("mass_position.so"))


def test_wrapper_matches_the_standard_fmi2_prototypes(mass_fmu, tmp_path):
    headers = Path(fmpy.__file__).parent / "c-code"
    if not (headers / "fmi2Functions.h").exists():
        pytest.skip("FMPy ships no FMI 2 headers")
    src = Path(fmpy.extract(str(mass_fmu), str(tmp_path / "src"))) / "sources"
    proc = subprocess.run([*find_compiler(), "-fsyntax-only", "-Wall", "-Werror", "-DIEHEC_STANDARD_FMI2_HEADERS",
                           "-I.", f"-I{headers}", "fmi2_wrapper.c"], cwd=src, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_velocity_pi_as_plain_c_equals_the_closed_loop(plant, tmp_path):
    gains = load_gains(DEFAULT_GAINS)
    code = export_velocity_pi_c(plant, gains, tmp_path / "c", source=str(DEFAULT_MODEL))
    exe = build_example(code)  # -Wall -Werror
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    first = [float(t) for t in lines[0].split()]
    cmd = [10.0 if v in {"sv_1A_1", "sv_1A_2", "sv_1B_1", "sv_1B_2"} else 0.0 for v in code.law.valves]
    omega, _, ff = code.law.function([0, 0], [0.05, 0], [0, 0], cmd, 1e-3)
    assert first[1] == float(omega) and first[2] == float(ff)
    cl = close_velocity_loop(plant, gains)
    x = cl.state_with({"lift.v": 0.02, "pi.lift.integral": 1e-3})
    u = cl.inputs_with({"lift.v_ref": 0.05, **dict(zip([f"{v}.U_in" for v in code.law.valves], cmd, strict=True))})
    want = cl.evaluate_outputs(x, u)["pi.omega_ref"]
    assert float(code.law.function([1e-3, 0], [0.05, 0], [0.02, 0], cmd, 1e-3)[0]) == pytest.approx(want, rel=1e-14)


def test_unsupported_model_feature_is_a_clear_error(plant, tmp_path, capsys):
    t = ca.SX.sym("t")
    timed = plant.extend("timed", new_outputs={"drive.clock": (t * plant.x[0], "Pa s")})
    with pytest.raises(FmuExportError, match=r"neither states, inputs nor parameters: \['t'\].*time-invariant"):
        export_system_fmu(timed, tmp_path / "timed.fmu", source_only=True)
    code = main(["export-fmu", str(ROOT / "models" / "conventional_mass.toml"), "--loop", "velocity-pi",
                 "--out", str(tmp_path / "c.fmu")])
    err = capsys.readouterr().err
    assert code == 2 and "conventional_mass.toml" in err and "needs an IEHEC circuit" in err
    assert "--loop none or --loop position" in err and "Traceback" not in err


def test_no_c_compiler_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    code = main(["export-fmu", str(DEFAULT_MODEL), "--out", str(tmp_path / "m.fmu")])
    err = capsys.readouterr().err
    assert code == 2 and "no C compiler found on PATH" in err
    assert "cc, gcc, clang" in err and "--source-only" in err and not (tmp_path / "m.fmu").exists()
    monkeypatch.setenv("CC", "my-cross-gcc")
    assert main(["export-fmu", str(DEFAULT_MODEL), "--out", str(tmp_path / "m.fmu")]) == 2
    assert "$CC = 'my-cross-gcc'" in capsys.readouterr().err
