"""Pressure volumes: effective bulk modulus and pressure build-up.

A pressure node of the netlist is a control volume whose pressure obeys the
continuity equation Eq. 2.9 (Eq. 3.5-3.9 for the nodes of this circuit), with
the node volume possibly changing with a piston (Eq. 3.7):

    C(p, x) dp/dt = sum(Q_in) - sum(Q_out) - dV/dt,   C = V / beta(p) + C_extra

where ``C_extra`` is the capacitance of attached accumulators.
"""

from __future__ import annotations

from iehec_ocp.model.smooth import softplus

__all__ = ["effective_bulk_modulus", "bulk_modulus_with_cavitation", "pressure_rate"]


def effective_bulk_modulus(beta_oil, v_total, v_container=0.0, beta_container=float("inf"),
                           v_hose=0.0, beta_hose=float("inf")):
    """Effective bulk modulus of oil in a compliant container, Eq. 2.5.

    ``1 / beta_e = 1 / beta_0 + V_c / (V_t beta_c) + V_h / (V_t beta_h)``.

    Parameters
    ----------
    beta_oil : float
        Bulk modulus of the oil beta_0 [Pa].
    v_total : float
        Total volume V_t [m^3].
    v_container, beta_container : float
        Volume [m^3] and bulk modulus [Pa] of the rigid container (cylinder).
    v_hose, beta_hose : float
        Volume [m^3] and bulk modulus [Pa] of the hoses.

    Returns
    -------
    float or casadi expression
        Effective bulk modulus [Pa].
    """
    inv = 1.0 / beta_oil
    if v_container:
        inv = inv + v_container / (v_total * beta_container)
    if v_hose:
        inv = inv + v_hose / (v_total * beta_hose)
    return 1.0 / inv


def bulk_modulus_with_cavitation(p, beta_e, p_atm, p_cav):
    """Effective bulk modulus with a smooth cavitation floor (spec section 1).

    ``beta(p) = beta_e q^2 / (1 + q^2)``, ``q = softplus(p + p_atm) / p_cav``:
    equal to ``beta_e`` (to 1e-4 at 20 bar with p_cav = 0.3 bar) at working
    pressures and falling to zero as the absolute pressure approaches zero
    (vapour pressure), so that the continuity equation cannot drive a
    pressure far below absolute zero.  It never falls below ``1e-6 beta_e`` (finite capacitance in vapour).

    Parameters
    ----------
    p : casadi expression
        Gauge pressure [Pa].
    beta_e : float or expression
        Effective bulk modulus at working pressure [Pa].
    p_atm : float or expression
        Atmospheric pressure [Pa] (gauge -> absolute).
    p_cav : float or expression
        Absolute-pressure scale of the floor [Pa].

    Returns
    -------
    casadi expression
        Effective bulk modulus [Pa].
    """
    q = softplus(p + p_atm, 0.1 * p_cav) / p_cav
    return beta_e * (q**2 / (1.0 + q**2) + 1e-6)  # floor: finite capacitance in vapour


def pressure_rate(net_inflow, volume_rate, capacitance):
    """Pressure derivative of a node, Eq. 2.9 / 3.5-3.9 with moving walls.

    ``dp/dt = (sum Q_in - sum Q_out - dV/dt) / C``.

    Parameters
    ----------
    net_inflow : expression
        Net volume flow into the node [m^3/s].
    volume_rate : expression
        Rate of change of the node volume dV/dt [m^3/s] (pistons, Eq. 3.6).
    capacitance : expression
        Hydraulic capacitance ``V / beta + C_acc`` [m^3/Pa].

    Returns
    -------
    expression
        Pressure derivative ``dp/dt`` [Pa/s].
    """
    return (net_inflow - volume_rate) / capacitance


def compression_energy_rate(p, net_inflow, volume_rate):
    """Power stored by compression in a node: ``p (sum Q - dV/dt)`` [W].

    Parameters
    ----------
    p : expression
        Node gauge pressure [Pa].
    net_inflow : expression
        Net volume flow into the node [m^3/s].
    volume_rate : expression
        Rate of change of the node volume [m^3/s].

    Returns
    -------
    expression
        Power stored by compression [W].
    """
    return p * (net_inflow - volume_rate)

