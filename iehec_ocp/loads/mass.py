"""The mass-load variant of the thesis (section 7.1): a point mass on each cylinder."""

from __future__ import annotations

from iehec_ocp.model.component import InputSpec, ParamSpec, StateSpec
from iehec_ocp.model.load import GRAVITY, MechanicalLoad, MechanicsEquations

__all__ = ["MassLoad"]


class MassLoad(MechanicalLoad):
    """A point mass on each cylinder, gravity along the cylinder axis.

    Thesis section 7.1 (500 kg on each cylinder).  ``m dv/dt = F_cyl +
    s m g + F_ext`` with ``s = gravity_sign``: ``-1`` when the load pushes
    the rod in (lift), ``+1`` when it pulls it out (tilt, spec section 2).
    """

    kind = "mass"
    slot_params = (
        ParamSpec("mass", "moving mass [kg]", "positive", "kg"),
        ParamSpec("gravity_sign", "+1: gravity pulls the rod out, -1: pushes it in",
                  "sign", "-"),
        ParamSpec("x0_mm", "initial stroke position", "nonnegative", "m"),
    )

    def states(self):
        """Position ``<slot>.x`` [m] and velocity ``<slot>.v`` [m/s] of each moved mass.

        Returns
        -------
        tuple of StateSpec
            Two states per slot.
        """
        out = []
        for s in self.slots:
            out += [StateSpec(f"{s}.x", "m", 0.1, f"{s} piston position (0 = retracted)"),
                    StateSpec(f"{s}.v", "m/s", 0.1, f"{s} piston velocity")]
        return tuple(out)

    def inputs(self):
        """The external force ``<slot>.F_ext`` [N] along each rod (+ pushes it out).

        Returns
        -------
        tuple of InputSpec
            One input per slot.
        """
        return tuple(InputSpec(f"{s}.F_ext", "N", f"external force on the {s} rod (+ out)")
                     for s in self.slots)

    def kinematics(self, p, x):
        """Stroke position and velocity of each slot: its own states.

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key (unused).
        x : dict
            The load's state symbols by local name.

        Returns
        -------
        dict
            Slot -> (position [m], velocity [m/s]).
        """
        return {s: (x[f"{s}.x"], x[f"{s}.v"]) for s in self.slots}

    def dynamics(self, p, x, u, forces):
        """Newton's law for each mass: ``m dv/dt = F_cyl + F_gravity + F_ext``.

        Parameters
        ----------
        p : dict
            The load's parameter symbols by SI key (masses, gravity sign).
        x : dict
            The load's state symbols by local name.
        u : dict
            The load's input symbols (external forces [N]).
        forces : dict
            Slot -> cylinder force [N] (positive extends).

        Returns
        -------
        MechanicsEquations
            State derivatives, the gravity-force outputs and the kinetic, potential and external-power terms.
        """
        eq = MechanicsEquations()
        kinetic = 0.0
        potential = 0.0
        ext = 0.0
        for s in self.slots:
            m, sign = p[f"{s}.mass"], p[f"{s}.gravity_sign"]
            v = x[f"{s}.v"]
            f_grav = sign * m * GRAVITY
            eq.derivatives[f"{s}.x"] = v
            eq.derivatives[f"{s}.v"] = (forces[s] + f_grav + u[f"{s}.F_ext"]) / m  # Newton
            eq.outputs[f"{s}.F_gravity"] = f_grav
            kinetic = kinetic + 0.5 * m * v**2
            potential = potential - f_grav * x[f"{s}.x"]
            ext = ext + u[f"{s}.F_ext"] * v
        eq.kinetic, eq.potential, eq.external_power = kinetic, potential, ext
        return eq

    def payload_parameter(self, slot):
        """The slot's moving mass ``<slot>.mass``.

        Parameters
        ----------
        slot : str
            Cylinder name.

        Returns
        -------
        str
            ``"<slot>.mass"``.
        """
        return f"{slot}.mass"

    def gravity_output(self, slot):
        """``<slot>.F_gravity`` = ``gravity_sign m g``.

        Parameters
        ----------
        slot : str
            Cylinder name.

        Returns
        -------
        str
            ``"<slot>.F_gravity"``.
        """
        return f"{slot}.F_gravity"

    def force_input(self, slot):
        """``<slot>.F_ext``, the external force along the rod.

        Parameters
        ----------
        slot : str
            Cylinder name.

        Returns
        -------
        str
            ``"<slot>.F_ext"``.
        """
        return f"{slot}.F_ext"

    def slot_states(self, slot):
        """The slot's own position and velocity states.

        Parameters
        ----------
        slot : str
            Cylinder name.

        Returns
        -------
        tuple of str
            ``("<slot>.x", "<slot>.v")``.
        """
        return f"{slot}.x", f"{slot}.v"

    def slot_state_values(self, values, slot, position, velocity):
        """The stroke position and velocity as the slot's state values.

        Parameters
        ----------
        values : dict
            SI parameter values of the load (unused).
        slot : str
            Cylinder name.
        position : float
            Stroke position [m].
        velocity : float
            Stroke velocity [m/s].

        Returns
        -------
        dict
            State name -> value.
        """
        return {f"{slot}.x": float(position), f"{slot}.v": float(velocity)}

    def initial_state(self, values):
        """Each mass at its initial position ``<slot>.x0``, at rest.

        Parameters
        ----------
        values : dict
            SI parameter values of the load by key.

        Returns
        -------
        dict
            State name -> initial value.
        """
        out = {}
        for s in self.slots:
            out[f"{s}.x"] = values[f"{s}.x0"]
            out[f"{s}.v"] = 0.0
        return out
