"""The log crane's two cylinder mounts: pin positions and the default mounts.

The maps of a mount (lengths, levers, inverse, dead centres) are in
:mod:`iehec_ocp.loads.crane.geometry`.

Default mounts (spec section 4; (P) public PATU crane multibody model, (A)
chosen here):

* Lift cylinder (P): pillar pin (0.170, 0.386) m with the lift-boom pivot at
  (-0.090, 1.426) m in the pillar frame, boom pin (0.304, -0.100) m in the
  lift-boom frame; ``L_min = 0.820`` m (P, "cylinder length" of the PATU
  model), stroke 0.530 m (T).  Extending raises the lift boom (lever > 0):
  ``theta1`` from -25.3 deg (x = 0, boom lowest) to +88.6 deg (x = 0.53 m);
  lever arm 0.224 m .. 0.141 m, 32.4 deg / 33.7 deg from the dead centres.
* Tilt cylinder (A, direct-acting replacement of the real two-bracket
  linkage): base pin on the lift boom at the real linkage's base
  (1.258, 0.195) m (P, lift-boom frame, origin at joint 1; joint 2 at
  (2.875, 0)), rod pin on a lever ("horn") of the tilt boom at
  (-0.720, 0.580) m in the tilt-boom frame (origin at joint 2, x along the
  boom): 0.925 m from joint 2, behind it and above the boom axis.
  ``L_min = 1.050`` m (P, "cylinder length" of the PATU model), stroke
  0.780 m (T).  Extending folds the tilt boom down (lever < 0): ``theta2``
  from -5.0 deg (x = 0) to -55.0 deg (x = 0.78 m), lever arm -0.863 m ..
  -0.822 m, 37 deg and 93 deg from the dead centres.  The real linkage pin
  (-0.095, 0.243) m is only 0.26 m from the joint; a direct-acting cylinder
  with such a short lever can travel at most 2 x 0.26 = 0.52 m between its
  dead centres, less than the 0.78 m stroke, hence the longer lever.  The
  tilt range is kept within ``-90 deg - theta1_min < theta2 < 90 deg -
  theta1_max`` so that the outer booms stay on the working side of joint 2
  over the whole stroke box (gravity then pulls the tilt rod out, see
  :mod:`iehec_ocp.loads.crane.load`), and short of full stretch (``theta2 = 0``,
  a kinematic singularity).
"""

from __future__ import annotations

from iehec_ocp.loads.crane.geometry import mount_from_pins

__all__ = [
    "LIFT_MOUNT",
    "TILT_MOUNT",
    "PILLAR_LIFT_PIN",
    "LIFT_PIVOT",
    "LIFT_BOOM_LIFT_PIN",
    "LIFT_BOOM_TILT_PIN",
    "TILT_BOOM_TILT_PIN",
]

#: Lift-cylinder pin on the pillar, pillar frame [m] (P).
PILLAR_LIFT_PIN = (0.170, 0.386)
#: Lift-boom pivot (joint 1) on the pillar, pillar frame [m] (P).
LIFT_PIVOT = (-0.090, 1.426)
#: Lift-cylinder rod pin on the lift boom, lift-boom frame [m] (P).
LIFT_BOOM_LIFT_PIN = (0.304, -0.100)
#: Tilt-cylinder base pin on the lift boom, lift-boom frame (origin joint 1) [m] (P).
LIFT_BOOM_TILT_PIN = (1.258, 0.195)
#: Tilt-cylinder rod pin on the tilt boom, tilt-boom frame (origin joint 2) [m] (A).
TILT_BOOM_TILT_PIN = (-0.720, 0.580)


#: Lift cylinder, across joint 1 (pillar -> lift boom), see the module docstring.
LIFT_MOUNT = mount_from_pins(PILLAR_LIFT_PIN, LIFT_PIVOT, LIFT_BOOM_LIFT_PIN,
                             L_min=0.820, stroke=0.530, lever_sign=1, name="lift")
#: Tilt cylinder, across joint 2 (lift boom -> tilt boom), see the module docstring.
TILT_MOUNT = mount_from_pins(LIFT_BOOM_TILT_PIN, (2.875, 0.0), TILT_BOOM_TILT_PIN,
                             L_min=1.050, stroke=0.780, lever_sign=-1, name="tilt")
