"""Choices of the ``export-fmu`` options, kept free of imports so that building the CLI parser stays cheap."""

from __future__ import annotations

__all__ = ["KIND_CHOICES", "ENERGY_CHOICES", "LOOP_CHOICES"]

#: ``--kind``: Model Exchange, Co-Simulation, or both interfaces in one binary.
KIND_CHOICES = ("me", "cs", "both")
#: ``--energies``: which outputs are integrated as extra states ``E.<name>``.
ENERGY_CHOICES = ("electric", "all", "none")
#: ``--loop``: the plant, with the velocity PI closed, or with the position loop on top.
LOOP_CHOICES = ("none", "velocity-pi", "position")
