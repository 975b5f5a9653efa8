"""Orifices and the valve flow law (Eq. 2.10-2.14, 3.4)."""

from __future__ import annotations

import casadi as ca

from iehec_ocp.model.component import Component, Context, Equations, ParamSpec
from iehec_ocp.model.smooth import signed_sqrt

__all__ = ["flow_coefficient", "orifice_flow", "throttling_loss", "Orifice"]


def flow_coefficient(q_nom, dp_nom, u_max=1.0, edges_in_series=1):
    """Semi-empirical flow coefficient C_v of a valve, Eq. 2.13.

    ``C_v = Q_N / (U_max sqrt(dp_N / n))``: the nominal flow ``Q_N`` at full
    signal ``U_max`` and the nominal drop ``dp_N`` across the whole valve of
    ``n`` metering edges in series (``n = 2`` for a 4/3 proportional valve,
    giving the ``dp_N / 2`` of Eq. 2.13; ``n = 1`` for one poppet of a fast
    on/off valve, spec section 1).

    Parameters
    ----------
    q_nom : float
        Nominal flow [m^3/s].
    dp_nom : float
        Nominal pressure drop across the whole valve [Pa].
    u_max : float
        Signal at full opening [V] (1 for a fixed orifice).
    edges_in_series : int
        Number of metering edges the nominal drop is shared by.

    Returns
    -------
    float
        C_v [m^3/s / (V Pa^0.5)].
    """
    return q_nom / (u_max * ca.sqrt(dp_nom / edges_in_series))


def orifice_flow(k, dp, dp_lin):
    """Turbulent orifice flow ``Q = K sign(dp) sqrt(|dp|)``, Eq. 2.10-2.12.

    Regularised below ``dp_lin`` (laminar region, :func:`signed_sqrt`), so
    the flow is C1 and monotone in ``dp``.

    Parameters
    ----------
    k : expression
        Flow coefficient times opening (``C_d A_0 sqrt(2/rho)`` or
        ``C_v U_v``) [m^3/s/Pa^0.5].
    dp : expression
        Pressure drop from inlet to outlet [Pa].
    dp_lin : expression
        Laminar transition drop [Pa].

    Returns
    -------
    expression
        Flow from inlet to outlet [m^3/s].
    """
    return k * signed_sqrt(dp, dp_lin)


def throttling_loss(q, dp):
    """Power dissipated in a restriction, Eq. 2.14: ``P_loss = Q dp`` [W].

    Parameters
    ----------
    q : expression
        Flow through the restriction [m^3/s].
    dp : expression
        Pressure drop across it, in the direction of ``q`` [Pa].

    Returns
    -------
    expression
        Dissipated power [W].
    """
    return q * dp


class Orifice(Component):
    """Fixed orifice between ports ``a`` and ``b`` (Eq. 2.10, nominal-point form)."""

    kind = "orifice"
    port_names = ("a", "b")
    description = "fixed turbulent orifice rated by a nominal flow at a nominal drop"
    params = (
        ParamSpec("q_nom_lpm", "nominal flow at dp_nom", "positive", "m^3/s"),
        ParamSpec("dp_nom_bar", "nominal pressure drop", "positive", "Pa"),
    )

    def equations(self, ctx: Context) -> Equations:
        """Orifice flow ``a -> b`` (Eq. 2.10) and its throttling loss (Eq. 2.14).

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s] and the ``"throttling"`` loss [W].
        """
        k = ctx.p["q_nom"] / ca.sqrt(ctx.p["dp_nom"])
        dp = ctx.pressure["a"] - ctx.pressure["b"]
        q = orifice_flow(k, dp, ctx.fluid["dp_lin"])
        return Equations(
            flows={"a": q, "b": -q},
            outputs={"Q": q, "dp": dp},
            losses={"throttling": throttling_loss(q, dp)},
        )

