"""The bundled simulation scenarios, for the tolerance study and the simulation benchmark.

Each scenario is a name and a function ``run(rtol, atol) -> {label: SimulationResult}`` that
simulates it with those integrator tolerances (``None``: the model's defaults), through the same
public API the commands use:

* ``thesis``: the 20 s thesis cycle on the mass-load circuit with the velocity PI;
* ``comparison``: the comparison cycle of thesis 7.4 (10 s), IEHEC (``comparison.iehec``) and the
  conventional valve-controlled circuit (``comparison.conventional``);
* ``open_loop``: ``design/open_loop_8s.csv``, shaft speed +-1500 rpm open loop, 2 s each on
  lift, tilt, lift, tilt: the lift runs into its end stop and the charge line cavitates;
* ``crane_thesis``, ``crane_comparison``, ``crane_joystick``: the crane (``models/iehec_crane.toml``)
  on the thesis cycle, the comparison-style travel cycle and the joystick line, with the thesis
  gains (``design/thesis_pi.toml``, set for the 500 kg masses: on the crane they make the boom ring
  between the relief and cavitation); ``crane_*_tuned``: the same with the gains tuned on the
  crane (``design/velocity_pi_crane_tuned.toml``, as in the crane study);
* ``optimal_replay``: ``design/optimal_comparison_schedule.csv``, the energy-optimal schedule of
  ``design/ocp_comparison.toml`` (``iehec-ocp optimize``), replayed open loop for 10 s.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from iehec_ocp.apps.comparison import run_comparison
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.joystick_cycles import joystick_simulation, travel_cycle
from iehec_ocp.simulation.results import SimulationResult
from iehec_ocp.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
MASS = ROOT / "models" / "iehec_mass.toml"
CRANE = ROOT / "models" / "iehec_crane.toml"
CONVENTIONAL = ROOT / "models" / "conventional_mass.toml"
GAINS = ROOT / "design" / "thesis_pi.toml"
CRANE_GAINS = ROOT / "design" / "velocity_pi_crane_tuned.toml"
OPEN_LOOP = ROOT / "design" / "open_loop_8s.csv"
OPTIMAL = ROOT / "design" / "optimal_comparison_schedule.csv"

Runner = Callable[[float | None, float | None], dict[str, SimulationResult]]


def _thesis(model: Path, gains: Path = GAINS) -> Runner:
    plant = load_model(model).system
    loop = close_velocity_loop(plant, load_gains(gains))
    cyc = thesis_cycle(iehec_topology(plant))

    def run(rtol, atol):
        return {"": Simulator(loop, rtol=rtol, atol=atol).run(cyc.schedule, cyc.duration)}

    return run


def _schedule(path: Path, duration: float) -> Runner:
    plant = load_model(MASS).system
    sched = Schedule.from_csv(path)

    def run(rtol, atol):
        return {"": Simulator(plant, rtol=rtol, atol=atol).run(sched, duration)}

    return run


def _comparison() -> Runner:
    iehec, conv = load_model(MASS).system, load_model(CONVENTIONAL).system
    gains = load_gains(GAINS)

    def run(rtol, atol):
        res = run_comparison(iehec, conv, gains, rtol=rtol, atol=atol)
        return {".iehec": res.iehec, ".conventional": res.conventional}

    return run


def _crane_travel(gains: Path = GAINS) -> Runner:
    plant = load_model(CRANE).system
    loop = close_velocity_loop(plant, load_gains(gains))
    cyc = travel_cycle(iehec_topology(plant))

    def run(rtol, atol):
        return {"": Simulator(loop, rtol=rtol, atol=atol).run(cyc.schedule, cyc.duration)}

    return run


def _crane_joystick(gains: Path = GAINS) -> Runner:
    system, cyc = joystick_simulation(load_model(CRANE).system, load_gains(gains))

    def run(rtol, atol):
        return {"": Simulator(system, rtol=rtol, atol=atol).run(cyc.schedule, cyc.duration)}

    return run


def scenarios(names: list[str] | None = None) -> dict[str, Runner]:
    """The scenarios by name (all, or those in ``names``), built lazily in that order."""
    makers = {
        "thesis": lambda: _thesis(MASS),
        "comparison": _comparison,
        "open_loop": lambda: _schedule(OPEN_LOOP, 8.0),
        "crane_thesis": lambda: _thesis(CRANE),
        "crane_comparison": _crane_travel,
        "crane_joystick": _crane_joystick,
        "crane_thesis_tuned": lambda: _thesis(CRANE, CRANE_GAINS),
        "crane_comparison_tuned": lambda: _crane_travel(CRANE_GAINS),
        "crane_joystick_tuned": lambda: _crane_joystick(CRANE_GAINS),
        "optimal_replay": lambda: _schedule(OPTIMAL, 10.0),
    }
    unknown = sorted(set(names or []) - set(makers))
    if unknown:
        raise SystemExit(f"unknown scenario(s) {unknown}; scenarios are {list(makers)}")
    return {n: makers[n]() for n in (names or makers)}


def cylinder_positions(result: SimulationResult) -> dict[str, object]:
    """Piston position history of every cylinder of the result's model (state or output)."""
    topo = result.system.topology
    return {c.name: result[c.position] for c in topo.cylinders}
