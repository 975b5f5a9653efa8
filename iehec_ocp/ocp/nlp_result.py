"""The result of one solved NLP of the switching OCP, as every transcription returns it.

:class:`NlpResult` is what :meth:`~iehec_ocp.ocp.nlp.TranscribedNlp.solve` and
:meth:`~iehec_ocp.ocp.nlp.TranscribedNlp.unpack` return: the energy, the controls per slot, the
trajectory, the solver statistics, the constraint violations and the primal and dual vectors
(for warm starts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NlpResult"]


@dataclass
class NlpResult:
    """Solution of one NLP (scaled back to SI where it matters).

    Attributes
    ----------
    success : bool
        IPOPT reported success (or an acceptable level).
    status : str
        IPOPT return status.
    energy : float
        IEHEC electric energy of the transcribed trajectory [J] (the integral of the
        epigraph slack, or of the smoothed rule in shooting).
    energy_exact : float
        The same integral of ``max(P_h/eta_pump, P_h eta_regen)`` evaluated at the states
        (equals ``energy`` at an optimum) [J].
    regularisation : float
        Regularisation term [J].
    weights : ndarray (N, M)
        Mode weights per slot.
    omega_ref : ndarray (N,)
        Shaft-speed reference per slot [rad/s].
    slot_lengths : ndarray (N,)
        Slot durations [s].
    t, x : ndarray
        Trajectory times [s] and states (SI, optimiser-model order), the initial point
        first: the collocation points, or the shooting integrator's output grid.
    iterations : int
        IPOPT iterations.
    wall : float
        Solve wall time [s] (excluding construction).
    build_wall : float
        Construction wall time [s].
    violation : dict
        Largest violation per constraint group at the returned point.
    primal : numpy.ndarray or None
        The primal vector (for warm starts).
    dual_g : numpy.ndarray or None
        Constraint multipliers.
    dual_x : numpy.ndarray or None
        Bound multipliers.
    """

    success: bool
    status: str
    energy: float
    energy_exact: float
    regularisation: float
    weights: np.ndarray
    omega_ref: np.ndarray
    slot_lengths: np.ndarray
    t: np.ndarray
    x: np.ndarray
    iterations: int
    wall: float
    build_wall: float
    violation: dict
    primal: np.ndarray | None = None
    dual_g: np.ndarray | None = None
    dual_x: np.ndarray | None = None
