"""The LUT log crane: kinematics (forward, Jacobians and singularities,
inverse), cylinder geometry, Lagrangian dynamics, the ``[load]`` parameters
(:mod:`~iehec_ocp.loads.crane.parameters`) and the
:class:`~iehec_ocp.loads.crane.load.CraneLoad` adapter that plugs it into the
circuit (thesis chapter 4, spec section 4); :mod:`~iehec_ocp.loads.crane.symbolic`
holds the numeric/symbolic helpers they share.

The package offers the public names of its submodules (each module's own
``__all__``, written once), imported on first access (PEP 562)."""

from __future__ import annotations

import importlib

_SUBMODULES = ("symbolic", "kinematics", "jacobians", "inverse", "geometry", "mounts", "bodies", "dynamics",
               "parameters", "load")


def _owner(name: str) -> str | None:
    for sub in _SUBMODULES:
        module = importlib.import_module(f"{__name__}.{sub}")
        if name in module.__all__:
            return sub
    return None


def __getattr__(name: str):
    """A public name of one of the submodules, imported on first access."""
    sub = _owner(name)
    if sub is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{sub}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(n for sub in _SUBMODULES for n in importlib.import_module(f"{__name__}.{sub}").__all__)
