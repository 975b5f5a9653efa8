"""Gas-charged hydraulic accumulator (polytropic gas)."""

from __future__ import annotations

import casadi as ca

from iehec_ocp.model.component import Component, Context, Equations, ParamSpec
from iehec_ocp.model.smooth import softplus

__all__ = ["GasAccumulator", "accumulator_oil_volume"]


def accumulator_oil_volume(p, v_gas0, p_pre, n, p_atm):
    """Oil volume in a gas accumulator at gauge pressure ``p``.

    Polytropic gas, ``p_abs V_g^n = const``: with precharge ``p_pre``
    (gauge) at gas volume ``V_g0``, the oil volume is
    ``V_g0 (1 - (p_pre,abs / p_abs)^(1/n))`` above the precharge and zero
    below it (smoothly: the effective pressure is a softplus of the
    excess over precharge, width 0.05 bar).

    Parameters
    ----------
    p : expression
        Gauge pressure at the accumulator port [Pa].
    v_gas0 : expression
        Gas volume at precharge [m^3].
    p_pre : expression
        Precharge pressure, gauge [Pa].
    n : expression
        Polytropic exponent [-].
    p_atm : expression
        Atmospheric pressure [Pa].

    Returns
    -------
    expression
        Oil volume stored in the accumulator [m^3].
    """
    p_pre_abs = p_pre + p_atm
    p_eff = p_pre_abs + softplus(p - p_pre, 5e3)
    return v_gas0 * (1 - (p_pre_abs / p_eff) ** (1.0 / n))


class GasAccumulator(Component):
    """Accumulator on one node: adds its capacitance dV_oil/dp to the node.

    The oil flow into the accumulator is ``dV_oil/dp dp/dt``; the node's
    continuity equation (Eq. 3.9) therefore sees the capacitance
    ``V / beta + dV_oil/dp``.  The energy stored in the gas is reported as
    ``integral p dV_oil`` by the energy account.
    """

    kind = "accumulator"
    port_names = ("a",)
    description = "polytropic gas accumulator"
    params = (
        ParamSpec("gas_volume_L", "gas volume at precharge", "positive", "m^3"),
        ParamSpec("precharge_bar", "precharge pressure (gauge)", "positive", "Pa"),
        ParamSpec("polytropic_n", "polytropic exponent [-]", "positive", "-"),
    )

    def equations(self, ctx: Context) -> Equations:
        """Capacitance ``dV_oil/dp`` and stored oil volume added to the port node.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the pressure of node ``a``.

        Returns
        -------
        Equations
            Capacitance and stored volume at ``a``, and the output ``V_oil`` [m^3].
        """
        p = ctx.pressure["a"]
        v_oil = accumulator_oil_volume(p, ctx.p["gas_volume"], ctx.p["precharge"],
                                       ctx.p["polytropic_n"], ctx.fluid["p_atm"])
        cap = ca.jacobian(v_oil, p)
        return Equations(
            capacitances={"a": cap},
            stored_volumes={"a": v_oil},
            outputs={"V_oil": v_oil},
        )
