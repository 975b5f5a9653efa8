"""Schedules, results files, determinism and the ``simulate`` command."""

import subprocess
import sys

import numpy as np
import pytest

from iehec_ocp.control.modes import alternating_modes, mode_schedule
from iehec_ocp.io.schedule import Schedule, ScheduleError
from iehec_ocp.simulation.cycles import direction_signal, thesis_cycle
from iehec_ocp.simulation.simulator import Simulator

from .conftest import DEFAULT_MODEL, ROOT


def test_schedule_csv_round_trip_and_lookup(tmp_path):
    s = Schedule(np.array([0.0, 0.5, 1.0]), {"iehec.omega_ref": [10.0, -5.0, 0.0]})
    again = Schedule.from_csv(s.to_csv(tmp_path / "s.csv"))
    np.testing.assert_array_equal(again.times, s.times)
    np.testing.assert_array_equal(again.values["iehec.omega_ref"], s.values["iehec.omega_ref"])
    assert s.at(0.7)["iehec.omega_ref"] == -5.0
    assert s.at(5.0)["iehec.omega_ref"] == 0.0


@pytest.mark.parametrize("text, words", [
    ("x,a\n0,1\n", ["first column must be 't'"]),
    ("t,a\n0,1\n0,2\n", ["increase"]),
    ("t,a\n0,abc\n", ["row 2", "'a'", "abc"]),
    ("t,a\n0\n", ["row 2"]),
])
def test_schedule_file_errors(tmp_path, text, words):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ScheduleError) as info:
        Schedule.from_csv(p)
    for w in [str(p), *words]:
        assert w in str(info.value)


def test_unknown_input_is_named(plant):
    with pytest.raises(ScheduleError, match="did you mean 'iehec.omega_ref'"):
        Schedule.constant({"iehec.omega_rf": 1.0}).input_matrix(plant.input_names, plant.u0)


def test_thesis_cycle_valves_never_both_open(topology):
    cyc = thesis_cycle(topology)
    rows = cyc.schedule
    lift = sum(rows.values[f"{v}.U_in"] for v in topology.cylinder("lift").valves)
    tilt = sum(rows.values[f"{v}.U_in"] for v in topology.cylinder("tilt").valves)
    assert np.all((lift == 0) | (tilt == 0))
    assert np.all((lift > 0) | (tilt > 0))
    t = np.array([0.0, 4.99, 5.0, 9.99, 10.0])
    np.testing.assert_array_equal(direction_signal(t), [1, 1, -1, -1, 1])
    times, modes = alternating_modes(1.0, 0.1)
    assert list(modes[:4]) == [1, 2, 1, 2] and len(times) == 10
    with pytest.raises(ValueError):
        mode_schedule(topology, [0.0], [3])


def test_thesis_cycle_tracks_reference(thesis_run):
    """Each cylinder travels about half the commanded speed times 5 s (time sharing)."""
    r = thesis_run
    k5 = np.searchsorted(r.t, 5.0)
    assert r.state("lift.x")[k5] == pytest.approx(0.25, abs=0.04)
    assert r.state("tilt.x")[0] - r.state("tilt.x")[k5] == pytest.approx(0.25, abs=0.04)
    assert np.abs(r.output("iehec.omega_in")).max() <= 3000 * 2 * np.pi / 60 + 1e-6


def test_simulation_is_deterministic_and_files_are_whole(closed_loop, topology, tmp_path):
    cyc = thesis_cycle(topology, duration=0.5)
    sim = Simulator(closed_loop)
    a = sim.run(cyc.schedule, 0.5)
    b = Simulator(closed_loop).run(cyc.schedule, 0.5)
    np.testing.assert_array_equal(a.x, b.x)
    a.to_csv(tmp_path / "r.csv")
    a.to_npz(tmp_path / "r.npz")
    head = (tmp_path / "r.csv").read_text().splitlines()
    assert head[0].startswith("t,line1.p") and len(head) == len(a.t) + 1
    d = np.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(d["x"], a.x)
    assert not list(tmp_path.glob(".*tmp*"))


def test_cli_simulate_writes_everything(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL),
                           "--cycle", "thesis", "--duration", "0.6", "--out", str(out),
                           "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for f in ("results.csv", "results.npz", "energy.csv", "energy.txt",
              "figures/fig7_1_direction.png", "figures/fig7_6_power.pdf"):
        assert (out / f).stat().st_size > 0, f


def test_cli_replays_a_schedule_file(tmp_path, topology):
    sched = mode_schedule(topology, [0.0, 0.2], [1, 2]).merged(
        Schedule.constant({"iehec.omega_ref": 100.0}))
    path = sched.to_csv(tmp_path / "s.csv")
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", str(DEFAULT_MODEL),
                           "--schedule", str(path), "--duration", "0.4", "--out",
                           str(tmp_path / "o"), "--quiet", "--no-figures"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    head = (tmp_path / "o" / "results.csv").read_text().splitlines()[0].split(",")
    assert "input.iehec.omega_ref" in head


def test_cli_compare_and_conventional_simulate(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "compare", "--out", str(tmp_path / "c"),
                           "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for f in ("comparison_energy.csv", "comparison.txt", "figures/comparison_energy.png",
              "figures/conventional_power.pdf", "figures/iehec_positions.png"):
        assert (tmp_path / "c" / f).stat().st_size > 0, f
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", "models/conventional_mass.toml",
                           "--cycle", "comparison", "--duration", "1", "--out", str(tmp_path / "s"), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "s" / "energy.csv").stat().st_size > 0
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", "models/conventional_mass.toml",
                           "--out", str(tmp_path / "t"), "--quiet"], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert proc.returncode == 2 and "comparison" in proc.stderr and "Traceback" not in proc.stderr
