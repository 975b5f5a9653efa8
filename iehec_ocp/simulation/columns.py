"""Which columns a results file holds: every signal, the main ones, or the ones a pattern names.

Column names: ``t``, the state names, ``input.<input>``, the output names that are not states, and
``E.<rate>`` for the cumulative integral of each quadrature output (energies [J], volumes [m^3]).
"""

from __future__ import annotations

import difflib
import fnmatch
from collections.abc import Sequence

from iehec_ocp.model.system import SystemModel

__all__ = ["MAIN_PATTERNS", "all_columns", "select_columns"]

#: The columns of the default results table: pressures, shaft speed, piston (and crane joint)
#: positions and velocities, the crane tip, every input, electric powers and the cumulative
#: electric energy, losses and stored energy.  About 40 columns on the default model, where all
#: signals are about 150 (valve signal states, every flow and pressure drop, forces ...).
MAIN_PATTERNS = ("t", "*.p", "*.omega", "*.x", "*.v", "crane.theta*", "crane.omega*", "load.tip_*",
                 "input.*", "*.P_el", "pi.omega_ref", "E.electric.*", "E.loss.*", "E.stored.*")


def all_columns(system: SystemModel) -> list[str]:
    """Every column name of a results table of ``system``, in table order.

    Parameters
    ----------
    system : SystemModel
        The simulated model.

    Returns
    -------
    list of str
        ``t``, the states, ``input.<name>`` per input, the outputs and ``integral.<name>`` per quadrature.
    """
    return (["t", *system.state_names] + [f"input.{n}" for n in system.input_names]
            + [n for n in system.output_names if n not in system.state_index]
            + [f"E.{n}" for n in system.quadrature_names])


def select_columns(system: SystemModel, spec: str | Sequence[str] = "all") -> list[str]:
    """Column names chosen by ``spec``, in table order, ``t`` first.

    Parameters
    ----------
    system : SystemModel
        The simulated model.
    spec : str or sequence of str
        ``"all"``, ``"main"`` (:data:`MAIN_PATTERNS`), or shell-style patterns of column names
        (``"lift.*"``, ``"E.*"``), as a sequence or one comma-separated string.

    Returns
    -------
    list of str
        The chosen column names, ``t`` first.

    Raises
    ------
    ValueError
        If a pattern matches no column (the message suggests close names).
    """
    names = all_columns(system)
    if isinstance(spec, str):
        if spec == "all":
            return names
        patterns = list(MAIN_PATTERNS) if spec == "main" else [s.strip() for s in spec.split(",") if s.strip()]
    else:
        patterns = list(spec)
    if spec != "main":
        unmatched = [p for p in patterns if not fnmatch.filter(names, p)]
        if unmatched:
            hints = {p: difflib.get_close_matches(p, names, n=3) for p in unmatched}
            msg = "; ".join(f"{p!r}" + (f" (did you mean {', '.join(h)}?)" if h else "") for p, h in hints.items())
            raise ValueError(f"no results column matches {msg}; columns are 't', states, 'input.<name>', "
                             "outputs and 'E.<integrated output>', e.g. 'lift.*' or 'E.*'")
    chosen = {n for p in patterns for n in fnmatch.filter(names, p)}
    return ["t"] + [n for n in names[1:] if n in chosen]
