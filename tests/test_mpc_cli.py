"""``iehec-ocp mpc``: a short command file in closed loop, its files and summary; bad inputs refused
before any work (exit 2, one line naming the file, --out untouched)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from iehec_ocp.apps.cli import main
from iehec_ocp.io.bundled import DEFAULT_MODEL, bundled_file

MODEL = str(bundled_file(DEFAULT_MODEL))


def _commands(tmp_path, text: str):
    f = tmp_path / "cmd.csv"
    f.write_text(text)
    return str(f)


def test_mpc_command_writes_results_decisions_and_summary(tmp_path, capsys):
    cmd = _commands(tmp_path, "t,lift.v_ref,tilt.v_ref\n0,0.04,-0.03\n0.6,0,-0.03\n1.0,0,0\n")
    out = tmp_path / "run"
    assert main(["mpc", MODEL, "--commands", cmd, "--out", str(out), "--horizon", "1.0", "--budget", "10"]) == 0
    for name in ("results.csv", "results.npz", "energy.csv", "energy.txt", "decisions.csv", "summary.json",
                 "summary.txt", "figures/mpc_positions.png", "figures/mpc_solve_times.pdf"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    assert s["slots"] == 10 and s["fallbacks"] == 0 and s["aborted"] == ""
    st = s["solve_time_s"]
    assert 0 < st["median"] <= st["p95"] <= st["max"]
    assert set(s["tracking_m"]) == {"lift", "tilt"}
    assert all(v["rms"] < 6e-3 for v in s["tracking_m"].values())
    names = [b["name"] for b in s["baselines"]]
    assert names == ["thesis alternation + PI", "flow-proportional sharing + PI"]
    assert s["energy_J"] > 0 and all(b["energy_J"] > 0 for b in s["baselines"])
    rows = (out / "decisions.csv").read_text().splitlines()
    assert rows[0].startswith("t,mode,mode_name,fallback,reason,solve_time") and len(rows) == 11
    modes = {r.split(",")[2] for r in rows[1:]}
    assert modes <= {"none", "lift", "tilt"} and "lift" in modes and "tilt" in modes
    text = capsys.readouterr().out
    assert "solve time per step: median" in text and "thesis alternation + PI" in text
    res = np.load(out / "results.npz")
    assert res["t"][-1] == pytest.approx(1.0)


@pytest.mark.parametrize("text, args, words", [
    ("t,lift.v_ref\n0,0.05\n1,0.5\n2,0\n", [], ["cmd.csv", "speed limit", "lift.v_ref"]),
    ("t,lift.v_ref,boom.v_ref\n0,0.05,0\n1,0,0\n", [], ["cmd.csv", "unknown column", "boom.v_ref"]),
    ("t,lift.v_ref\n0,0.05\n1,0\n", ["--offline"], ["--offline", "--cycle comparison"]),
])
def test_bad_inputs_exit_2_and_leave_out_alone(tmp_path, capsys, text, args, words):
    cmd = _commands(tmp_path, text)
    out = tmp_path / "kept"
    out.mkdir()
    assert main(["mpc", MODEL, "--commands", cmd, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("iehec-ocp mpc: error:")
    for w in words:
        assert w in err[0], err[0]
    assert list(out.iterdir()) == []


CRANE = str(bundled_file("models/iehec_crane.toml"))


@pytest.mark.parametrize("model, text, args, words", [
    (MODEL, "t,tip.vx,tip.vz\n0,0.1,0\n1,0,0\n", [], ["cmd.csv", "'tip.vx'", "iehec_mass has none"]),
    (CRANE, "t,lift.v_ref,tip.vx\n0,0.01,0.1\n1,0,0\n", [], ["cmd.csv", "mixed", "lift.v_ref, tip.vx"]),
    # from the start pose (the lift on its retracted stop) a tip straight out needs the lift below its stop
    (CRANE, "t,tip.vx,tip.vz\n0,0.6,0\n20,0,0\n", [], ["cmd.csv", "cannot follow", "lift", "beyond its stroke"]),
    (CRANE, "t,tip.vx,tip.vz\n0,1.64,1.15\n0.5,0,0\n", [], ["cmd.csv", "beyond the speed limit", "tilt piston"]),
    (CRANE, None, ["--cycle", "comparison"], ["--cycle comparison", "--cycle tip"]),
    (MODEL, None, ["--cycle", "tip"], ["--cycle tip", "no tip"]),
])
def test_bad_crane_inputs_exit_2_and_leave_out_alone(tmp_path, capsys, model, text, args, words):
    out = tmp_path / "kept"
    out.mkdir()
    given = ["--commands", _commands(tmp_path, text)] if text else []
    assert main(["mpc", model, *given, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("iehec-ocp mpc: error:"), err
    for w in words:
        assert w in err[0], err[0]
    assert list(out.iterdir()) == []


def test_crane_tip_cycle_runs_with_the_crane_gains(tmp_path):
    out = tmp_path / "crane"
    assert main(["mpc", CRANE, "--cycle", "tip", "--duration", "1", "--budget", "10", "--no-figures", "--quiet",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["slots"] == 10 and s["fallbacks"] == 0 and s["tip_unmapped"] == 0
    assert s["tip_m"]["rms"] < 0.05 and all("tip_m" in b for b in s["baselines"])
    assert "tip distance from the commanded path" in (out / "summary.txt").read_text()


def test_ctrl_c_mid_run_is_exit_130_and_out_untouched(tmp_path):
    """A real SIGINT while the controller runs (in a solve or an integration): one line, --out as it was."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from iehec_ocp.io.output_folder import MARKER

    from .conftest import ROOT

    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text("written by iehec-ocp mpc\n")
    (out / "summary.txt").write_text("old\n")
    log = tmp_path / "stdout.txt"
    with open(log, "w") as stdout:
        proc = subprocess.Popen([sys.executable, "-m", "iehec_ocp.apps.cli", "mpc", MODEL, "--cycle", "operator",
                                 "--no-baselines", "--no-figures", "--out", str(out)], stdout=stdout,
                                stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                                env={**os.environ, "PYTHONPATH": str(ROOT)},
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.monotonic() + 120
        while "slot 1/" not in log.read_text():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("iehec-ocp mpc: interrupted"), err
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "summary.txt"])
    assert (out / "summary.txt").read_text() == "old\n"
