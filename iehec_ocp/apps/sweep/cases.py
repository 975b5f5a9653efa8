"""Case functions for parameter sweeps (``iehec-ocp sweep``): top-level and picklable.

Each takes keyword parameters and returns a dict of named floats, so that
:func:`iehec_ocp.apps.sweep.engine.run_sweep` can run it on a process pool or a Dask
cluster and gather one row per case.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["comparison_energy"]

def _resolve(path: str) -> str:
    """A path as given if it exists, else the bundled file of that name (``models/iehec_mass.toml``)."""
    from iehec_ocp.io.bundled import bundled_file

    p = Path(path)
    return str(p if p.is_absolute() or p.exists() else bundled_file(path))


def comparison_energy(mass: float = 500.0, onoff_q_nom_lpm: float = 30.0, valve_period: float = 0.1,
                      iehec_model: str = "models/iehec_mass.toml",
                      conventional_model: str = "models/conventional_mass.toml",
                      gains: str = "design/thesis_pi.toml") -> dict[str, float]:
    """Energy of both circuits on the comparison cycle for one parameter set.

    Parameters
    ----------
    mass : float
        Load on each cylinder [kg] (both circuits), > 0.
    onoff_q_nom_lpm : float
        Nominal flow of each fast on/off valve of the IEHEC circuit at its
        nominal drop [L/min], > 0 (the valve size).
    valve_period : float
        Alternation period of the on/off valves [s], > 0.
    iehec_model : str, optional
        IEHEC model file (as given if it exists, else the bundled file of that name).
    conventional_model : str, optional
        Conventional model file (as given if it exists, else the bundled one).
    gains : str, optional
        PI gains file of the IEHEC circuit (as given if it exists, else the bundled one).

    Returns
    -------
    dict
        ``E_iehec_kJ``, ``E_conventional_kJ``, ``saving`` (1 - ratio),
        ``throttling_iehec_kJ``, ``bound_kJ`` and the worst target error [mm].
    """
    from iehec_ocp.apps.comparison import run_comparison
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.io.model_file import load_model

    for name, value in (("mass", mass), ("onoff_q_nom_lpm", onoff_q_nom_lpm), ("valve_period", valve_period)):
        if not value > 0:
            raise ValueError(f"{name} = {value!r} must be > 0")
    plant = load_model(_resolve(iehec_model)).system
    p_i = {f"load.{c}.mass": mass for c in ("lift", "tilt")}
    p_i.update({n: onoff_q_nom_lpm * 1e-3 / 60 for n in plant.param_names
                if n.startswith("sv_") and n.endswith(".q_nom")})
    res = run_comparison(plant, load_model(_resolve(conventional_model)).system, load_gains(_resolve(gains)),
                         valve_period=valve_period, params_iehec=p_i,
                         params_conventional={f"load.{c}.mass": mass for c in ("lift", "tilt")})
    e_i = res.accounts["iehec", "cycle"].electric["total"]
    e_c = res.accounts["conventional", "cycle"].electric["total"]
    return {"E_iehec_kJ": e_i / 1e3, "E_conventional_kJ": e_c / 1e3, "saving": 1 - e_i / e_c,
            "throttling_iehec_kJ": res.accounts["iehec", "cycle"].losses["throttling"] / 1e3,
            "bound_kJ": res.accounts["iehec", "cycle"].bound / 1e3,
            "worst_target_error_mm": 1e3 * max(abs(v) for v in res.target_errors().values())}
