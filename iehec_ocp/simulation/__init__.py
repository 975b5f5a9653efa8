"""Simulation: the CVODES simulator and its results, the thesis work cycles and
the energy account."""
