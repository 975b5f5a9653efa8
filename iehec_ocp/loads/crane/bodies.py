"""Inertial data of the log crane's moving bodies (spec section 4).

The bodies are the three booms of :mod:`iehec_ocp.loads.crane.dynamics`
(lift boom, tilt boom with the lumped tilt linkage, extension boom) and a
payload point mass at the tip.

Default bodies (spec section 4; (P) PATU multibody model, (A) assumed):
lift boom 143.7 kg (P), COM (1.40, 0) m (A), J = 108.5 kg m^2 (A: slender
beam of the 3.01 m boom length (P), m l^2 / 12); tilt boom 157.9 kg + tilt
linkage 19.4 kg lumped = 177.3 kg (P), COM (1.149, 0) m, J = 116.3 kg m^2
(A: 2.58 m slender beam with the linkage as a point mass at joint 2);
extension boom 58.6 kg (P), COM (0.20, 0) m in its frame, J = 1.58 kg m^2
(A: 0.569 m slender beam (P)).  The moving total is 379.6 kg; with the
pillar (93.3 kg, does not move) 472.9 kg of the thesis's 495 kg, the rest
being mainly the cylinders, which are not modelled as bodies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from iehec_ocp.loads.crane.symbolic import is_symbolic
from iehec_ocp.model.load import GRAVITY

__all__ = ["CraneBodies", "DEFAULT_BODIES"]


@dataclass(frozen=True)
class CraneBodies:
    """Inertial data of the moving bodies; fields may be floats or CasADi symbols.

    Parameters
    ----------
    m1, m2, m3 : float
        Masses of the lift boom, the tilt boom (with the lumped linkage) and
        the extension boom [kg].
    c1, c2, c3 : (float, float)
        Centres of mass in the frames ``{1}``, ``{2}``, ``{3}`` [m].
    J1, J2, J3 : float
        Moments of inertia about the centres of mass (z axis) [kg m^2].
    payload : float
        Point mass at the tip [kg].
    damping : (float, float)
        Viscous joint damping [N m s/rad] (optional, default 0).
    gravity : float
        Gravitational acceleration [m/s^2], acting along ``-y0``.
    """

    m1: Any = 143.7
    m2: Any = 177.3
    m3: Any = 58.6
    c1: tuple[Any, Any] = (1.40, 0.0)
    c2: tuple[Any, Any] = (1.149, 0.0)
    c3: tuple[Any, Any] = (0.20, 0.0)
    J1: Any = 108.5
    J2: Any = 116.3
    J3: Any = 1.58
    payload: Any = 0.0
    damping: tuple[Any, Any] = (0.0, 0.0)
    gravity: Any = GRAVITY

    def __post_init__(self):
        for key in ("m1", "m2", "m3", "J1", "J2", "J3", "gravity"):
            v = getattr(self, key)
            if not is_symbolic(v) and not float(v) > 0.0:
                raise ValueError(f"CraneBodies.{key} = {v!r}: must be > 0")
        for key in ("payload",):
            v = getattr(self, key)
            if not is_symbolic(v) and float(v) < 0.0:
                raise ValueError(f"CraneBodies.{key} = {v!r}: must be >= 0 kg")
        for d in self.damping:
            if not is_symbolic(d) and float(d) < 0.0:
                raise ValueError(f"CraneBodies.damping = {self.damping!r}: must be >= 0")


#: Default bodies of the spec (see the module docstring).
DEFAULT_BODIES = CraneBodies()
