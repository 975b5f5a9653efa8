"""The LUT log crane: kinematics, cylinder geometry, Lagrangian dynamics and
the :class:`CraneLoad` adapter that plugs it into the circuit (thesis
chapter 4, spec section 4).

The package re-exports the public names of its submodules (each module's own
``__all__``), so that the lists are written once."""

from . import dynamics as _dynamics
from . import geometry as _geometry
from . import kinematics as _kinematics
from . import load as _load
from .dynamics import *  # noqa: F403
from .geometry import *  # noqa: F403
from .kinematics import *  # noqa: F403
from .load import *  # noqa: F403

__all__ = [*_kinematics.__all__, *_geometry.__all__, *_dynamics.__all__, *_load.__all__]
