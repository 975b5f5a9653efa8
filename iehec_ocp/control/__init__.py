"""Controllers closed symbolically around a plant: the IEHEC velocity PI with
feed-forward (thesis section 5.4), valve-mode schedules, outer position loops
of both circuits, and the crane's Cartesian joystick layer (section 5.5)."""
