"""Shared fixtures: the default model, its closed loop and one thesis-cycle run."""

from __future__ import annotations

from pathlib import Path

import pytest

from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = ROOT / "models" / "iehec_mass.toml"
DEFAULT_GAINS = ROOT / "design" / "thesis_pi.toml"


@pytest.fixture(scope="session")
def model_file():
    return load_model(DEFAULT_MODEL)


@pytest.fixture(scope="session")
def plant(model_file):
    return model_file.system


@pytest.fixture(scope="session")
def topology(plant):
    return iehec_topology(plant)


@pytest.fixture(scope="session")
def closed_loop(plant):
    return close_velocity_loop(plant, load_gains(DEFAULT_GAINS))


@pytest.fixture(scope="session")
def thesis_run(closed_loop, topology):
    """The full 20 s thesis cycle at the default settings."""
    cyc = thesis_cycle(topology)
    return Simulator(closed_loop).run(cyc.schedule, cyc.duration)
