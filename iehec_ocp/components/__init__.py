"""Component library, by physical kind (as Hopsan's default library).

``COMPONENT_TYPES`` maps the ``type`` key of a model file to the class.
"""

from iehec_ocp.components.accumulators import GasAccumulator, accumulator_oil_volume
from iehec_ocp.components.actuators import Cylinder, cylinder_areas, end_stop_force, stribeck_friction
from iehec_ocp.components.proportional import ConstantPressurePump, ProportionalValve43
from iehec_ocp.components.pumps import IEHEC, BoostPump, electric_power
from iehec_ocp.components.restrictors import Orifice, flow_coefficient, orifice_flow, throttling_loss
from iehec_ocp.components.valves import CheckValve, OnOffValve, PilotCheckValve, ReliefValve, check_opening
from iehec_ocp.model.component import Component

COMPONENT_TYPES: dict[str, type[Component]] = {
    cls.kind: cls
    for cls in (IEHEC, BoostPump, OnOffValve, CheckValve, PilotCheckValve, ReliefValve,
                GasAccumulator, Cylinder, Orifice, ProportionalValve43, ConstantPressurePump)
}


def register_component(cls: type[Component]) -> type[Component]:
    """Register a component class ``cls`` under its ``kind`` (usable as a decorator).

    Returns
    -------
    type
        The component class itself, so that the function works as a class decorator.
    """
    COMPONENT_TYPES[cls.kind] = cls
    return cls


__all__ = [
    "COMPONENT_TYPES", "register_component", "IEHEC", "BoostPump", "OnOffValve", "CheckValve",
    "PilotCheckValve", "ReliefValve", "GasAccumulator", "Cylinder", "Orifice",
    "accumulator_oil_volume", "cylinder_areas", "end_stop_force", "stribeck_friction",
    "electric_power", "flow_coefficient", "orifice_flow", "throttling_loss", "check_opening",
    "ProportionalValve43", "ConstantPressurePump",
]
