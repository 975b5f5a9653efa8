"""iehec-ocp: symbolic models, simulation, tuning and optimal control of
electro-hydraulic pump-controlled machines (the IEHEC log crane).

The public API is one flat namespace, imported lazily (PEP 562) so that
``import iehec_ocp`` stays cheap for sweep workers::

    import iehec_ocp as io
    plant = io.load_model("models/iehec_mass.toml").system      # a SystemModel with its topology
    loop = io.close_velocity_loop(plant, io.load_gains("design/thesis_pi.toml"))
    cycle = io.thesis_cycle(io.iehec_topology(plant))
    result = io.Simulator(loop).run(cycle.schedule, cycle.duration, params={"iehec.displacement": 32e-6})
    print(io.energy_account(result).table())
    op = io.trim(plant, cylinder="lift", speed=0.05, position=0.25)
    solution = io.Ocp(plant, io.load_problem("design/ocp_tiny.toml")).solve()
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    "Circuit": "model.netlist",
    "SystemModel": "model.system",
    "Topology": "model.topology",
    "iehec_topology": "model.topology",
    "proportional_roles": "model.topology",
    "load_model": "io.model_file",
    "ModelFile": "io.model_file",
    "ModelFileError": "io.model_file",
    "InputFileError": "io.errors",
    "Schedule": "io.schedule",
    "ScheduleError": "io.schedule",
    "PIGains": "control.gains",
    "load_gains": "control.gains",
    "GainSchedule": "control.gain_schedule",
    "load_schedule": "control.gain_schedule",
    "close_velocity_loop": "control.velocity_pi",
    "mode_schedule": "control.modes",
    "alternating_modes": "control.modes",
    "close_iehec_position_loop": "control.position",
    "close_valve_position_loop": "control.position",
    "cartesian_control": "control.joystick",
    "Simulator": "simulation.simulator",
    "simulate": "simulation.simulator",
    "SimulationResult": "simulation.results",
    "SimulationError": "simulation.simulator",
    "recommended_tolerance": "simulation.simulator",
    "default_tolerances": "simulation.simulator",
    "thesis_cycle": "simulation.cycles",
    "comparison_cycle_iehec": "simulation.cycles",
    "comparison_cycle_conventional": "simulation.cycles",
    "joystick_simulation": "simulation.joystick_cycles",
    "energy_account": "simulation.energy",
    "EnergyAccount": "simulation.energy",
    "trim": "analysis.trim",
    "holding_point": "analysis.trim",
    "OperatingPoint": "analysis.operating_point",
    "TrimError": "analysis.operating_point",
    "linearize": "analysis.linearize",
    "reduce": "analysis.linearize",
    "hydraulic_natural_frequency": "analysis.linearize",
    "held_states": "analysis.loop_states",
    "loop_metrics": "analysis.frequency",
    "load_tuning_spec": "tuning.spec",
    "TuningSpec": "tuning.spec",
    "run_tuning": "tuning.run",
    "run_spec": "tuning.envelope_run",
    "feed_limits": "tuning.feed_limits",
    "make_envelope": "tuning.envelope",
    "EnvelopeProblem": "tuning.envelope_problem",
    "tune_envelope": "tuning.robust",
    "certify": "tuning.robust",
    "tune_schedule": "tuning.schedule_design",
    "velocity_plant": "tuning.run",
    "tune_migo": "tuning.migo",
    "tune_phase_margin": "tuning.phase_margin",
    "tune_simc": "tuning.simc",
    "PIDesign": "tuning.pi_design",
    "Ocp": "ocp.ocp",
    "Collocation": "ocp.collocation",
    "MultipleShooting": "ocp.shooting",
    "OcpProblem": "ocp.problem",
    "Target": "ocp.problem",
    "load_problem": "ocp.problem",
    "solve_problem": "ocp.solve",
    "OcpSolution": "ocp.solution",
    "OcpError": "ocp.pipeline",
    "MpcController": "mpc.controller",
    "MpcSettings": "mpc.controller",
    "run_closed_loop": "mpc.loop",
    "load_commands": "mpc.commands",
    "comparison_commands": "mpc.commands",
    "operator_traces": "mpc.commands",
    "run_comparison": "apps.comparison",
    "thesis_figures": "apps.plotting",
    "ocp_figures": "apps.ocp_figures",
    "tuning_figures": "apps.tuning_figures",
    "export_fmu": "apps.fmu.export",
    "SweepSpec": "apps.sweep.spec",
    "run_sweep": "apps.sweep.engine",
    "make_executor": "apps.sweep.executors",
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
