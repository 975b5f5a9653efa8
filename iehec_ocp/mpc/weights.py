"""The weights of the receding-horizon controller's short-horizon objective (:mod:`~iehec_ocp.mpc.horizon`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["HorizonWeights"]


@dataclass(frozen=True)
class HorizonWeights:
    """Weights of the short-horizon objective.

    Attributes
    ----------
    tracking : float
        ``q`` [J / (m^2 s)]: a 1 cm error held for 1 s costs ``1e-4 q`` J.  Measured on the comparison
        cycle as velocity commands (benchmarks/bench_mpc.py): 2e6 ends 5.5 mm off the lift's last target
        at 1.124 x the offline optimum's energy, 3e6 within 4.0 mm at 1.141 x, 5e6 within 4.9 mm at
        1.150 x (the target errors move by about 1 mm with the weight, not monotonically).
    terminal : float
        ``q_N`` [J / m^2] on the position error at the end of the horizon.
    switch : float
        ``c_sw`` [J] per valve switch (about the measured cost of one on the full model: 100 ms against
        1 s alternation at 0.08 m/s, 9 J per switch).
    speed_regularisation : float
        [J / (m/s)^2] on the change of each mean speed between slots.
    shaft : float
        [J / (rad/s)^2] on each connected mode's shaft speed off the slot's common speed (weighted by
        the mode's share) and on that speed's change from the last slot (from the measured speed in the
        first): the shaft follows its reference with a 32 ms lag (Eq. 3.1), which the quasi-steady model
        does not see; a reversal at a switch lets the connected load run the wrong way for a moment.
    """

    tracking: float = 3e6
    terminal: float = 3e5
    switch: float = 10.0
    speed_regularisation: float = 10.0
    shaft: float = 1e-3
