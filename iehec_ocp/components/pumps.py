"""Pumps and motors: the IEHEC pump/motor with its shaft, and the boost pump."""

from __future__ import annotations

import math

import casadi as ca

from iehec_ocp.model.component import Component, Context, Equations, InputSpec, ParamSpec, StateSpec
from iehec_ocp.model.smooth import smooth_saturate

__all__ = ["IEHEC", "BoostPump", "electric_power"]


def electric_power(p_hyd, eta_pump, eta_regen):
    """Electric power of a reversible electric machine driving a pump/motor.

    Spec section 1 (thesis section 3.2, Åman et al. 2013): ``P_el = P_h /
    eta_pump`` when pumping (``P_h > 0``) and ``P_el = P_h eta_regen`` when
    regenerating (``P_h < 0``).  Exact (piecewise linear, kink at 0): it is an
    output, never part of the state equations.

    Parameters
    ----------
    p_hyd : expression
        Hydraulic power delivered into the circuit [W].
    eta_pump : expression
        Efficiency when pumping [-].
    eta_regen : expression
        Efficiency when regenerating [-].

    Returns
    -------
    expression
        Electric power drawn from the supply [W] (negative when regenerating).
    """
    return ca.fmax(p_hyd, 0) / eta_pump + ca.fmin(p_hyd, 0) * eta_regen


class IEHEC(Component):
    """Integrated electro-hydraulic energy converter: PM machine + pump/motor.

    Shaft speed: first-order response to the (saturated) reference, Eq. 3.1,
    ``d omega / dt = (omega_in - omega) / tau``, with ``|omega_in| <= n_max``
    (smooth saturation).  Flow Eq. 3.2, ``Q_p = omega V_p eta_vol`` from port
    ``a`` (port 2, suction in positive pumping) to port ``b`` (port 1);
    hydraulic power ``P_h = (p_b - p_a) Q_p``; electric power by
    :func:`electric_power`.
    """

    kind = "iehec"
    port_names = ("a", "b")
    description = "IEHEC pump/motor with first-order speed dynamics"
    params = (
        ParamSpec("displacement_cm3", "geometric displacement per revolution", "positive", "m^3"),
        ParamSpec("n_max_rpm", "maximum shaft speed", "positive", "rad/s"),
        ParamSpec("tau_ms", "speed time constant, Eq. 3.1", "positive", "s"),
        ParamSpec("eta_vol", "volumetric efficiency, Eq. 3.2", "fraction", "-"),
        ParamSpec("eta_pump", "electric -> hydraulic efficiency when pumping", "fraction", "-"),
        ParamSpec("eta_regen", "hydraulic -> electric efficiency when regenerating",
                  "fraction", "-"),
    )

    def states(self):
        """The shaft speed ``omega`` [rad/s] (first-order response, Eq. 3.1).

        Returns
        -------
        tuple of StateSpec
            One state, ``omega``.
        """
        return (StateSpec("omega", "rad/s", 300.0, "shaft angular speed"),)

    def quantities(self, p):
        """Radian volume ``V_p = D / 2 pi`` (Eq. 3.2), efficiencies, speed limit and time constant.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            Radian volume [m^3/rad], efficiencies [-], speed limit ``n_max`` [rad/s] and time constant [s].
        """
        return {"radian_volume": p["displacement"] / (2 * math.pi), "eta_vol": p["eta_vol"],
                "eta_pump": p["eta_pump"], "eta_regen": p["eta_regen"], "n_max": p["n_max"], "tau": p["tau"]}

    def inputs(self):
        """The shaft-speed reference ``omega_ref`` [rad/s].

        Returns
        -------
        tuple of InputSpec
            One input, ``omega_ref``.
        """
        return (InputSpec("omega_ref", "rad/s", "shaft speed reference (saturated at n_max)"),)

    def equations(self, ctx: Context) -> Equations:
        """Shaft-speed lag, pump flow ``a -> b`` and hydraulic and electric power (Eq. 3.1, 3.2).

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, the shaft speed, its reference and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s], the speed derivative, power outputs [W] and the conversion loss.
        """
        p, omega = ctx.p, ctx.x["omega"]
        v_p = p["displacement"] / (2 * math.pi)  # radian volume [m^3/rad]
        omega_in = smooth_saturate(ctx.u["omega_ref"], p["n_max"], 0.01 * p["n_max"])
        q = omega * v_p * p["eta_vol"]  # Eq. 3.2
        dp = ctx.pressure["b"] - ctx.pressure["a"]
        p_h = dp * q
        p_el = electric_power(p_h, p["eta_pump"], p["eta_regen"])
        torque = dp * v_p
        return Equations(
            flows={"a": q, "b": -q},
            derivatives={"omega": (omega_in - omega) / p["tau"]},  # Eq. 3.1
            outputs={"Q": q, "dp": dp, "omega": omega, "omega_in": omega_in,
                     "P_hyd": p_h, "P_el": p_el, "torque": torque},
            losses={"conversion": p_el - p_h},
            electric={"iehec": p_el},
            hydraulic_sources={"iehec": p_h},
        )


class BoostPump(Component):
    """Fixed-displacement boost (charge) pump: flow source from ``a`` to ``b``.

    Delivers the constant flow ``q`` (spec section 2: 10 L/min) from the tank
    into the charge line (the check valve 3 in its outlet only prevents
    reverse flow, which a flow source never has).  Hydraulic power
    ``(p_b - p_a) q``; electric power over ``eta`` (spec section 3).
    """

    kind = "boost_pump"
    port_names = ("a", "b")
    description = "constant-flow charge pump with electric drive efficiency"
    params = (
        ParamSpec("q_lpm", "delivered flow", "positive", "m^3/s"),
        ParamSpec("eta", "electric -> hydraulic efficiency", "fraction", "-"),
    )

    def quantities(self, p):
        """Delivered flow and efficiency.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            Delivered flow [m^3/s] and efficiency [-].
        """
        return {"q": p["q"], "eta": p["eta"]}

    def equations(self, ctx: Context) -> Equations:
        """Constant flow ``a -> b`` and its hydraulic and electric power.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s] and power outputs [W].
        """
        q = ctx.p["q"]
        dp = ctx.pressure["b"] - ctx.pressure["a"]
        p_h = dp * q
        p_el = p_h / ctx.p["eta"]
        return Equations(
            flows={"a": q, "b": -q},
            outputs={"Q": q, "P_hyd": p_h, "P_el": p_el},
            losses={"conversion": p_el - p_h},
            electric={"boost": p_el},
            hydraulic_sources={"boost": p_h},
        )
