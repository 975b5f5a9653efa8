"""Asymmetric (differential) hydraulic cylinder: chambers, force, friction,
end stops (Eq. 2.15-2.16, 3.6-3.7)."""

from __future__ import annotations

import math

import casadi as ca

from iehec_ocp.model.component import Component, Context, Equations, ParamSpec
from iehec_ocp.model.smooth import logistic, softplus

__all__ = ["Cylinder", "stribeck_friction", "end_stop_force", "cylinder_areas"]


def cylinder_areas(bore, rod):
    """Piston-side and rod-side (annulus) areas [m^2] from diameters [m].

    Parameters
    ----------
    bore : float or expression
        Piston diameter [m].
    rod : float or expression
        Rod diameter [m].

    Returns
    -------
    area_A : float or expression
        Piston-side area ``pi bore^2 / 4`` [m^2].
    area_B : float or expression
        Rod-side (annulus) area ``pi (bore^2 - rod^2) / 4`` [m^2].
    """
    a_a = math.pi / 4 * bore**2
    return a_a, a_a - math.pi / 4 * rod**2


def stribeck_friction(v, f_coulomb, f_static, b_viscous, v_stribeck, v_smooth):
    """Smooth Stribeck seal friction [N], opposing the velocity ``v``.

    ``F = (F_C + (F_S - F_C) exp(-(v / v_S)^2)) tanh(v / v_smooth) + b v``
    (Armstrong-Hélouvry's Stribeck curve, with the sign function replaced by
    ``tanh`` of width ``v_smooth`` so that the force is smooth in ``v``).

    Parameters
    ----------
    v : expression
        Piston velocity [m/s].
    f_coulomb : expression
        Coulomb friction force ``F_C`` [N].
    f_static : expression
        Static (breakaway) friction force ``F_S`` [N].
    b_viscous : expression
        Viscous friction coefficient ``b`` [N s/m].
    v_stribeck : expression
        Stribeck velocity ``v_S`` [m/s].
    v_smooth : expression
        Width of the ``tanh`` that replaces the sign of ``v`` [m/s].

    Returns
    -------
    expression
        Friction force [N], with the sign of ``v``.
    """
    return (f_coulomb + (f_static - f_coulomb) * ca.exp(-((v / v_stribeck) ** 2))) * ca.tanh(
        v / v_smooth
    ) + b_viscous * v


def end_stop_force(x, v, stroke, k, c, width):
    """Smooth end-stop force [N] on the piston (positive pushes it out).

    A spring ``k`` and a damper ``c`` act on the penetration beyond either end
    of the stroke ``[0, stroke]``; the penetration is a softplus of width
    ``width`` [m], the damper is faded in with the logistic of the same width.

    Parameters
    ----------
    x : expression
        Piston position [m].
    v : expression
        Piston velocity [m/s].
    stroke : expression
        Stroke length [m].
    k : expression
        End-stop spring stiffness [N/m].
    c : expression
        End-stop damping [N s/m].
    width : expression
        Smoothing width of the contact [m].

    Returns
    -------
    expression
        End-stop force on the piston [N] (positive extends).
    """
    pen_lo = softplus(-x, width)
    pen_hi = softplus(x - stroke, width)
    w_lo = logistic(-x, width)
    w_hi = logistic(x - stroke, width)
    return k * (pen_lo - pen_hi) - c * v * (w_lo + w_hi)


class Cylinder(Component):
    """Asymmetric cylinder between chamber nodes ``A`` (piston) and ``B`` (rod).

    The chamber nodes include the hose volume; the cylinder adds the chamber
    volumes Eq. 3.7, ``V_A = A_A x``, ``V_B = A_B (L - x)``, and their rates
    ``A_A v`` and ``-A_B v`` to the continuity equations Eq. 2.15/3.6.  Force
    on the piston rod, Eq. 2.16 (corrected, spec section 1):
    ``F = p_A A_A - p_B A_B - b v - F_friction - F_end``.
    """

    kind = "cylinder"
    port_names = ("A", "B")
    mechanical_slots = ("body",)
    description = "asymmetric cylinder with Stribeck friction and smooth end stops"
    params = (
        ParamSpec("bore_mm", "piston diameter", "positive", "m"),
        ParamSpec("rod_mm", "rod diameter", "positive", "m"),
        ParamSpec("stroke_mm", "stroke L", "positive", "m"),
        ParamSpec("damping", "viscous damping b [N s/m], Eq. 2.16", "nonnegative", "N s/m"),
        ParamSpec("coulomb_friction", "Coulomb seal friction [N]", "nonnegative", "N"),
        ParamSpec("static_friction", "static (breakaway) seal friction [N]", "nonnegative", "N"),
        ParamSpec("viscous_friction", "seal viscous friction [N s/m]", "nonnegative", "N s/m"),
        ParamSpec("stribeck_speed", "Stribeck velocity [m/s]", "positive", "m/s"),
        ParamSpec("friction_smoothing", "width of the tanh sign of friction [m/s]",
                  "positive", "m/s", optional=True, default=5e-4),
        ParamSpec("endstop_stiffness", "end-stop spring [N/m]", "positive", "N/m"),
        ParamSpec("endstop_damping", "end-stop damper [N s/m]", "nonnegative", "N s/m"),
        ParamSpec("endstop_width_mm", "smoothing of the end-stop contact", "positive", "m",
                  optional=True, default=1e-4),
    )

    def quantities(self, p):
        """Piston and annulus areas (Eq. 2.15), the stroke and the end-stop spring.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``area_A``, ``area_B`` [m^2], ``stroke`` [m] and ``endstop_stiffness`` [N/m] as expressions of ``p``.
        """
        a_a, a_b = cylinder_areas(p["bore"], p["rod"])
        return {"area_A": a_a, "area_B": a_b, "stroke": p["stroke"], "endstop_stiffness": p["endstop_stiffness"]}

    def equations(self, ctx: Context) -> Equations:
        """Chamber volumes and rates, piston force, friction and end-stop losses (Eq. 2.16, 3.6, 3.7).

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, chamber pressures and the body's position and velocity.

        Returns
        -------
        Equations
            Volumes and volume rates of nodes ``A`` / ``B``, the force on the body, outputs and loss classes.
        """
        p = ctx.p
        x, v = ctx.position["body"], ctx.velocity["body"]
        a_a, a_b = cylinder_areas(p["bore"], p["rod"])
        p_a, p_b = ctx.pressure["A"], ctx.pressure["B"]
        f_hyd = p_a * a_a - p_b * a_b  # Eq. 2.16
        f_fric = stribeck_friction(v, p["coulomb_friction"], p["static_friction"],
                                   p["viscous_friction"], p["stribeck_speed"],
                                   p["friction_smoothing"]) + p["damping"] * v
        f_end = end_stop_force(x, v, p["stroke"], p["endstop_stiffness"],
                               p["endstop_damping"], p["endstop_width"])
        force = f_hyd - f_fric + f_end
        return Equations(
            volumes={"A": a_a * x, "B": a_b * (p["stroke"] - x)},  # Eq. 3.7
            volume_rates={"A": a_a * v, "B": -a_b * v},  # Eq. 3.6
            outputs={"x": x, "v": v, "F": force, "F_hyd": f_hyd, "F_friction": f_fric,
                     "F_end": f_end, "P_mech": force * v},
            losses={"friction": f_fric * v, "end_stops": -f_end * v},
            forces={"body": force},
        )
