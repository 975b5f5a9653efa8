"""iehec-ocp: symbolic models, simulation, tuning and optimal control of
electro-hydraulic pump-controlled machines (the IEHEC log crane).

The public API is one flat namespace, imported lazily (PEP 562) so that
``import iehec_ocp`` stays cheap for sweep workers::

    import iehec_ocp as io
    plant = io.load_model("models/iehec_mass.toml").system
    loop = io.close_velocity_loop(plant, io.load_gains("design/thesis_pi.toml"))
    cycle = io.thesis_cycle(io.iehec_topology(plant))
    result = io.Simulator(loop).run(cycle.schedule, cycle.duration)
    print(io.energy_account(result).table())
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    "load_model": "io.model_file",
    "ModelFile": "io.model_file",
    "ModelFileError": "io.model_file",
    "Circuit": "model.netlist",
    "SystemModel": "model.system",
    "Schedule": "io.schedule",
    "ScheduleError": "io.schedule",
    "Simulator": "simulation.simulator",
    "simulate": "simulation.simulator",
    "SimulationResult": "simulation.simulator",
    "SimulationError": "simulation.simulator",
    "recommended_tolerance": "simulation.simulator",
    "iehec_topology": "model.topology",
    "close_velocity_loop": "control.velocity_pi",
    "PIGains": "control.gains",
    "load_gains": "control.gains",
    "GainSchedule": "control.gain_schedule",
    "load_schedule": "control.gain_schedule",
    "mode_schedule": "control.modes",
    "alternating_modes": "control.modes",
    "close_iehec_position_loop": "control.position",
    "close_valve_position_loop": "control.position",
    "thesis_cycle": "simulation.cycles",
    "comparison_cycle_iehec": "simulation.cycles",
    "comparison_cycle_conventional": "simulation.cycles",
    "energy_account": "simulation.energy",
    "EnergyAccount": "simulation.energy",
    "thesis_figures": "apps.plotting",
    "run_comparison": "apps.comparison",
    "trim": "analysis.trim",
    "holding_point": "analysis.trim",
    "OperatingPoint": "analysis.trim",
    "TrimError": "analysis.trim",
    "linearize": "analysis.linearize",
    "reduce": "analysis.linearize",
    "hydraulic_natural_frequency": "analysis.linearize",
    "load_tuning_spec": "tuning.run",
    "run_tuning": "tuning.run",
    "run_spec": "tuning.envelope_run",
    "feed_limits": "tuning.envelope",
    "make_envelope": "tuning.envelope",
    "EnvelopeProblem": "tuning.robust",
    "tune_envelope": "tuning.robust",
    "certify": "tuning.robust",
    "tune_schedule": "tuning.schedule_design",
    "SweepSpec": "apps.sweep.engine",
    "run_sweep": "apps.sweep.engine",
    "make_executor": "apps.sweep.engine",
    "run_report": "apps.report",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """Import the public name's module on first access."""
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module 'iehec_ocp' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
