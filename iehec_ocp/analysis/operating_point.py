"""Operating points of a system model: the steady state found by :mod:`iehec_ocp.analysis.trim`.

:class:`OperatingPoint` holds the state, input and parameter vectors with their names, the
derivatives and the residual of the solve; :class:`TrimError` is raised when no steady state is
found (its message names the residual that did not vanish).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TrimError", "OperatingPoint"]


class TrimError(ValueError):
    """No steady state: the message names the residual that did not vanish."""


# ---------------------------------------------------------------------------
# operating point
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingPoint:
    """A steady state of a :class:`~iehec_ocp.model.system.SystemModel`.

    Attributes
    ----------
    x, u, p : numpy.ndarray
        State, input and parameter vectors (SI).
    names : dict
        ``{"states": ..., "inputs": ..., "params": ...}`` name tuples.
    xdot : numpy.ndarray
        ``f(x, u, p)`` at the point (zero except the piston positions'
        ``dx/dt = v``).
    residual : float
        Largest scaled residual ``|xdot_i| / nominal_i`` [1/s] over the
        equations that must vanish.
    cylinder : str
        Active cylinder (empty when all valves are closed).
    info : dict
        Solver facts (method, iterations, worst residual name).
    """

    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    names: dict[str, tuple[str, ...]]
    xdot: np.ndarray = field(default_factory=lambda: np.zeros(0))
    residual: float = 0.0
    cylinder: str = ""
    info: dict = field(default_factory=dict)

    def state(self, name: str) -> float:
        """Value of one state by name.

        Parameters
        ----------
        name : str
            State name, e.g. ``"lift.x"``.

        Returns
        -------
        float
            The state's value at the operating point (SI units of that state).
        """
        return float(self.x[self.names["states"].index(name)])

    def input(self, name: str) -> float:
        """Value of one input by name.

        Parameters
        ----------
        name : str
            Input name, e.g. ``"iehec.omega_ref"``.

        Returns
        -------
        float
            The input's value at the operating point (SI units of that input).
        """
        return float(self.u[self.names["inputs"].index(name)])

    def table(self) -> str:
        """Plain-text table of states (with their derivatives) and non-zero inputs.

        Returns
        -------
        str
            One line per state (value and derivative) and per non-zero input, with a header line.
        """
        lines = [f"{'state':<18}{'value':>14}{'d/dt':>14}"]
        xdot = self.xdot if self.xdot.size == self.x.size else np.full(self.x.size, np.nan)
        for n, v, d in zip(self.names["states"], self.x, xdot, strict=True):
            if n.endswith(".p"):
                lines.append(f"{n:<18}{v / 1e5:>10.4f} bar{d / 1e5:>10.3g} b/s")
            else:
                lines.append(f"{n:<18}{v:>14.6g}{d:>14.3g}")
        lines.append(f"{'input':<18}{'value':>14}")
        for n, v in zip(self.names["inputs"], self.u, strict=True):
            if v != 0.0:
                lines.append(f"{n:<18}{v:>14.6g}")
        lines.append(f"max scaled residual {self.residual:.3g} 1/s")
        return "\n".join(lines)
