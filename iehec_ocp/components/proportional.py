"""Components of the conventional valve-controlled circuit (thesis section 6.2,
Fig. 6.2): the 4/3 proportional directional valve and the constant-pressure
(pressure-compensated) supply pump."""

from __future__ import annotations

import math

import casadi as ca

from iehec_ocp.components.restrictors import flow_coefficient, orifice_flow, throttling_loss
from iehec_ocp.model.component import Component, Context, Equations, InputSpec, ParamSpec, StateSpec
from iehec_ocp.model.smooth import FULL_OPENING_EPS, smooth_clamp01, smooth_opening

__all__ = ["ProportionalValve43", "ConstantPressurePump", "edge_opening", "EDGES",
           "OPENING_EPS", "COMPENSATOR_EPS"]

#: Smoothing width of the positive part in :func:`edge_opening`, in units of
#: the metering span ``u_max - overlap`` (0.5 % of the span: the corner is
#: rounded over about 0.05 V of a 10 V valve).
OPENING_EPS = 0.005

#: Smoothing width of the pump compensator's clamp to [0, q_max], in units of
#: the regulation band (see :class:`ConstantPressurePump`).
COMPENSATOR_EPS = 0.02

#: Metering edges of the 4/3 valve: name -> (inlet port, outlet port, sign of
#: the spool signal that opens it).  P-A and B-T open for a positive signal,
#: P-B and A-T for a negative one (thesis Fig. 6.2).
EDGES: dict[str, tuple[str, str, int]] = {
    "PA": ("P", "A", +1),
    "BT": ("B", "T", +1),
    "PB": ("P", "B", -1),
    "AT": ("A", "T", -1),
}


def edge_opening(signed_u, overlap, u_max, eps=OPENING_EPS, eps_full=FULL_OPENING_EPS):
    """Opening of one metering edge, in volts of equivalent signal.

    ``u_max smooth_opening(z, eps, eps_full)`` with
    ``z = (s U - u_0) / (u_max - u_0)``, ``s = +-1`` the sign that opens the
    edge (passed in as ``signed_u = s U``) and ``u_0`` the spool overlap
    (:func:`~iehec_ocp.model.smooth.smooth_opening`): closed within the
    overlap, linear beyond it, equal to ``u_max`` at full signal (to
    ``eps u_max exp(-1/eps)``, i.e. exactly in double precision for the default
    ``eps``) and clamped there: a spool signal beyond ``u_max`` opens the edge
    no further (at most ``3e-4`` more).  Never negative, so the edge's loss
    ``Q dp`` is non-negative for any signal.  The opening multiplies the flow
    coefficient of Eq. 2.13 in the flow law Eq. 3.4.

    Parameters
    ----------
    signed_u : expression
        Spool signal times the sign that opens this edge [V].
    overlap : expression
        Spool overlap (dead band) [V], ``0 <= overlap < u_max``.
    u_max : expression
        Signal at full opening [V].
    eps : float
        Smoothing width of the opening corner, in units of the metering span.
    eps_full : float
        Smoothing width of the clamp at full opening (``eps_full <= eps`` keeps
        the opening increasing up to full signal).

    Returns
    -------
    expression
        Equivalent opening signal of the edge [V], in ``[0, u_max]``.
    """
    return u_max * smooth_opening((signed_u - overlap) / (u_max - overlap), eps, eps_full)


class ProportionalValve43(Component):
    """4/3 proportional directional valve, closed centre (thesis section 6.2).

    Spool signal ``U`` follows the command ``U_in`` (+-10 V) with the first-
    order lag of Eq. 3.3, ``dU/dt = (U_in - U) / tau``, whose time constant
    comes from the manufacturer's Bode plot, ``tau = 1 / (2 pi f_-45)``
    (Eq. 6.1).  Each of the four metering edges (:data:`EDGES`) passes

    ``Q = C_v y sqrt(dp) + g_leak dp``

    the regularised orifice law Eq. 3.4 (Eq. 2.10-2.12) through the opening
    ``y`` of :func:`edge_opening`, plus a laminar leakage.  ``C_v`` is
    Eq. 2.13 with the nominal flow at the nominal drop across the WHOLE valve,
    i.e. ``dp_N / 2`` per edge (``edges_in_series = 2``, spec section 1).  The
    leakage conductance is ``g_leak = Q_leak / (dp_N / 2)``.  Each edge
    dissipates ``Q dp`` (Eq. 2.14), reported under the loss class
    ``"throttling"`` and per edge as the outputs ``loss_PA`` ... ``loss_AT``.

    Ports: ``P`` supply, ``T`` tank, ``A`` and ``B`` the cylinder chambers.
    """

    kind = "prop_valve_4_3"
    port_names = ("P", "T", "A", "B")
    description = "4/3 proportional directional valve: first-order spool, four metering edges"
    params = (
        ParamSpec("q_nom_lpm", "nominal flow at full signal and dp_nom across the whole valve",
                  "positive", "m^3/s"),
        ParamSpec("dp_nom_bar", "nominal drop across the whole valve (two edges), Eq. 2.13",
                  "positive", "Pa"),
        ParamSpec("u_max", "signal at full opening [V]", "positive", "V"),
        ParamSpec("f45_hz", "Bode -45 deg frequency of the spool, Eq. 6.1 [Hz]", "positive", "Hz"),
        ParamSpec("overlap", "spool overlap (dead band) [V], below u_max", "nonnegative", "V",
                  optional=True, default=0.0),
        ParamSpec("leak_lpm", "laminar leakage of one edge at dp_nom / 2", "nonnegative", "m^3/s",
                  optional=True, default=0.0),
    )

    def states(self):
        """The spool signal ``U`` [V] (first-order lag, Eq. 3.3 / 6.1).

        Returns
        -------
        tuple of StateSpec
            One state, ``U``.
        """
        return (StateSpec("U", "V", 10.0, "spool signal after the first-order lag, Eq. 3.3 / 6.1"),)

    def quantities(self, p):
        """Full-opening signal and the nominal flow across the whole valve (Eq. 2.13).

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``u_max`` [V] and ``q_nom`` [m^3/s] as expressions of ``p``.
        """
        return {"u_max": p["u_max"], "q_nom": p["q_nom"]}

    def inputs(self):
        """The spool command ``U_in`` [V].

        Returns
        -------
        tuple of InputSpec
            One input, ``U_in``.
        """
        return (InputSpec("U_in", "V", "valve command (+ opens P-A and B-T, - opens P-B and A-T)"),)

    def input_ranges(self, p):
        """The command ``U_in`` in ``[-u_max, u_max]``.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``{"U_in": (-u_max, u_max)}`` [V].
        """
        return {"U_in": (-p["u_max"], p["u_max"])}

    def equations(self, ctx: Context) -> Equations:
        """Spool lag and the four metering-edge flows with their throttling losses (Eq. 3.3, 3.4, 2.14).

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, the spool state, the command and the port pressures.

        Returns
        -------
        Equations
            Flows between ``P``, ``T``, ``A``, ``B``, the spool derivative, per-edge loss outputs and the
            ``"throttling"`` loss.
        """
        p, u_spool = ctx.p, ctx.x["U"]
        tau = 1.0 / (2.0 * math.pi * p["f45_hz"])  # Eq. 6.1
        cv = flow_coefficient(p["q_nom"], p["dp_nom"], p["u_max"], edges_in_series=2)  # Eq. 2.13
        g_leak = p["leak"] / (p["dp_nom"] / 2.0)  # laminar leakage conductance per edge
        pr = ctx.pressure
        q: dict[str, object] = {}
        outputs: dict[str, object] = {"U": u_spool, "tau": tau}
        loss_total = 0
        for name, (inlet, outlet, sign) in EDGES.items():
            dp = pr[inlet] - pr[outlet]
            y = edge_opening(sign * u_spool, p["overlap"], p["u_max"])
            q[name] = orifice_flow(cv * y, dp, ctx.fluid["dp_lin"]) + g_leak * dp  # Eq. 3.4
            loss = throttling_loss(q[name], dp)  # Eq. 2.14
            loss_total = loss_total + loss
            outputs.update({f"Q_{name}": q[name], f"dp_{name}": dp, f"opening_{name}": y,
                            f"loss_{name}": loss})
        outputs["Q_A"] = q["PA"] - q["AT"]  # net flow into chamber A
        outputs["Q_B"] = q["PB"] - q["BT"]  # net flow into chamber B
        outputs["P_loss"] = loss_total
        return Equations(
            flows={"P": q["PA"] + q["PB"], "A": q["AT"] - q["PA"], "B": q["BT"] - q["PB"],
                   "T": -q["AT"] - q["BT"]},
            derivatives={"U": (ctx.u["U_in"] - u_spool) / tau},  # Eq. 3.3 with tau of Eq. 6.1
            outputs=outputs,
            losses={"throttling": loss_total},
        )


class ConstantPressurePump(Component):
    """Pressure-compensated (constant-pressure) supply pump from ``a`` to ``b``.

    Thesis section 6.2: "the selected constant pressure pump builds up
    100 bar".  Modelled as a flow source whose displacement the compensator
    sets proportionally to the pressure error (a static proportional
    compensator with a regulation band ``dp_band``):

    ``Q = q_max clamp01((p_set - dp) / dp_band)``,  ``dp = p_b - p_a``

    smoothed by :func:`~iehec_ocp.model.smooth.smooth_clamp01`: full flow at or
    below ``p_set - dp_band``, zero flow at ``p_set`` (the cut-off pressure,
    reached when dead-headed), so the delivered pressure stays within
    ``dp_band`` below the setting while the demand is below ``q_max``.  The
    compensator is taken as instantaneous (stateless); the stiffness it adds
    is ``q_max / dp_band`` against the supply-line capacitance.

    Power: hydraulic ``P_h = dp Q``; shaft ``P_sh = P_h / eta`` (volumetric-
    mechanical efficiency of the pump); electric ``P_el = P_sh / eta_drive``
    (spec section 3: the conventional circuit's energy is its pump's shaft
    power over 0.90).  No regeneration: ``P_el = max(P_h, 0) / (eta
    eta_drive)``.  ``P_el - P_h`` is reported as loss class
    ``"conversion"``.
    """

    kind = "constant_pressure_pump"
    port_names = ("a", "b")
    description = "pressure-compensated supply pump: delivers the demanded flow at p_set"
    params = (
        ParamSpec("p_set_bar", "compensator setting (cut-off pressure, zero flow)", "positive", "Pa"),
        ParamSpec("dp_band_bar", "regulation band: full flow at p_set - dp_band", "positive", "Pa"),
        ParamSpec("q_max_lpm", "maximum flow (full displacement at the drive speed)", "positive",
                  "m^3/s"),
        ParamSpec("eta", "pump efficiency, hydraulic / shaft power", "fraction", "-"),
        ParamSpec("eta_drive", "electric drive efficiency, shaft / electric power", "fraction", "-"),
    )

    def quantities(self, p):
        """Electric -> hydraulic efficiency ``eta eta_drive``; no regeneration (spec section 2).

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``eta_pump`` (electric to hydraulic, ``eta eta_drive``) [-], ``eta_regen`` = 0 (no regeneration) and
            ``p_set`` [Pa].
        """
        return {"eta_pump": p["eta"] * p["eta_drive"], "eta_regen": 0.0 * p["eta"], "p_set": p["p_set"]}

    def equations(self, ctx: Context) -> Equations:
        """Compensated flow from ``a`` to ``b``, hydraulic, shaft and electric power.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s], power outputs [W] and the ``"conversion"`` loss.
        """
        p = ctx.p
        dp = ctx.pressure["b"] - ctx.pressure["a"]
        stroke = smooth_clamp01((p["p_set"] - dp) / p["dp_band"], COMPENSATOR_EPS)
        q = p["q_max"] * stroke
        p_h = dp * q
        p_shaft = ca.fmax(p_h, 0) / p["eta"]
        p_el = p_shaft / p["eta_drive"]
        return Equations(
            flows={"a": q, "b": -q},
            outputs={"Q": q, "dp": dp, "opening": stroke, "P_hyd": p_h, "P_shaft": p_shaft,
                     "P_el": p_el},
            losses={"conversion": p_el - p_h},
            electric={"supply": p_el},
            hydraulic_sources={"supply": p_h},
        )
