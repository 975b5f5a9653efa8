"""A cheap check on a run's samples: every piston stays inside its stroke, within the end stop's compliance.

The end stops of the cylinder model are stiff springs: a piston pressed beyond the force the
circuit can produce goes through them, and the run would report positions (and pressures) no
real cylinder reaches.  :class:`StrokeMonitor` looks at the samples of each integration segment
and returns a message naming the cylinder, the time, the position and the forces on it when a
piston leaves its stroke by more than the compliance of
:func:`~iehec_ocp.io.validation.cylinder_limits`; the simulator raises it as a
``SimulationError``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from iehec_ocp.io.validation import CylinderLimits, cylinder_limits
from iehec_ocp.model.system import SystemModel

__all__ = ["StrokeMonitor"]


class StrokeMonitor:
    """Checks sampled states against the strokes of a system's cylinders.

    Parameters
    ----------
    system : SystemModel
        The integrated system (plant or closed loop).
    """

    def __init__(self, system: SystemModel):
        self.system = system
        topo = system.topology
        self.cylinders = tuple(topo.cylinders) if topo is not None else ()
        names = [c.position for c in self.cylinders]
        self._state_index = [system.state_index.get(n) for n in names]
        self._positions = None
        if any(i is None for i in self._state_index):  # positions are outputs (the crane)
            self._positions = ca.Function("positions", [system.x, system.u, system.p],
                                          [ca.vertcat(*[system.signal(n) for n in names])])
        self.limits: tuple[CylinderLimits, ...] = ()

    def start(self, p: np.ndarray, x0: np.ndarray) -> None:
        """Take the limits at the run's parameters and initial state.

        Parameters
        ----------
        p : numpy.ndarray
            Parameter vector of the run.
        x0 : numpy.ndarray
            Initial state of the run.
        """
        self.limits = cylinder_limits(self.system, p, x0)

    def positions(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Piston positions (n, n_cylinders) at the rows of ``X`` under the inputs ``U`` (n, nu).

        Parameters
        ----------
        X : numpy.ndarray
            States, shape ``(n, nx)``.
        U : numpy.ndarray
            Inputs, shape ``(n, nu)``.
        p : numpy.ndarray
            Parameter vector.

        Returns
        -------
        numpy.ndarray
            Piston positions [m], shape ``(n, n_cylinders)``.
        """
        if self._positions is None:
            return X[:, self._state_index]
        return np.asarray(self._positions(X.T, U.T, np.asarray(p, float)[:, None]), float).T

    def violation(self, t: np.ndarray, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> str | None:
        """A message for the first sample where a piston is beyond its stroke and compliance, else None.

        Parameters
        ----------
        t : ndarray (n,)
            Sample times [s].
        X : ndarray (n, nx)
            States at those times.
        U : ndarray (n, nu) or (1, nu)
            Inputs in force (one row: the same for every sample).
        p : ndarray
            Parameter vector.

        Returns
        -------
        str or None
            The message (cylinder, time, position, stroke), or None when every piston stays in range.
        """
        if not self.limits or X.size == 0:
            return None
        U = np.broadcast_to(np.asarray(U, float), (X.shape[0], self.system.nu))
        pos = self.positions(X, U, p)
        lo = np.array([-lim.compliance for lim in self.limits])
        hi = np.array([lim.stroke + lim.compliance for lim in self.limits])
        out = (pos < lo) | (pos > hi) | ~np.isfinite(pos)
        if not out.any():
            return None
        k, j = (int(i) for i in np.argwhere(out)[0])
        return self._message(float(t[k]), X[k], U[k], p, j, float(pos[k, j]))

    def _message(self, t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray, j: int, pos: float) -> str:
        lim = self.limits[j]
        name = self.cylinders[j].name
        y = self.system.evaluate_outputs(x, u, p)
        beyond = -pos if pos < 0 else pos - lim.stroke
        end = "retracted" if pos < 0 else "extended"
        forces = [f"end stop {y[f'{name}.F_end']:.4g} N" if f"{name}.F_end" in y else "",
                  f"hydraulic {y[f'{name}.F_hyd']:.4g} N" if f"{name}.F_hyd" in y else "",
                  f"gravity {lim.gravity:.4g} N" if lim.gravity else ""]
        if lim.force_input and lim.force_input in self.system.input_index:
            forces.append(f"{lim.force_input} {u[self.system.input_index[lim.force_input]]:.4g} N")
        forces = ", ".join(f for f in forces if f)
        return (f"{name} left its stroke at t = {t:.6g} s: piston at {pos * 1e3:.4g} mm, {beyond * 1e3:.4g} mm "
                f"beyond the {end} end of its {lim.stroke * 1e3:g} mm stroke, more than the end stop's modelled "
                f"compliance of {lim.compliance * 1e3:.3g} mm (forces on the rod: {forces}); the model is not "
                "valid there: reduce the load or the external force")
