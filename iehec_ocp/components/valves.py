"""Valves: fast on/off poppet valve, check valves, pilot-operated check valve,
relief valve (static characteristic, or poppet dynamics Eq. 3.10-3.17)."""

from __future__ import annotations

import math

import casadi as ca

from iehec_ocp.components.restrictors import orifice_flow, throttling_loss
from iehec_ocp.model.component import Component, Context, Equations, InputSpec, ParamSpec, StateSpec
from iehec_ocp.model.smooth import signed_sqrt, smooth_clamp01, smooth_opening, smooth_ramp, smooth_union

__all__ = ["OnOffValve", "CheckValve", "PilotCheckValve", "ReliefValve", "check_opening"]


def check_opening(dp, crack, dp_full, eps=0.02):
    """Opening in [0, 1] of a spring-loaded check element.

    Closed below the cracking pressure, opening linearly with the pressure
    above it and fully open at ``dp_full`` (the nominal point, to 0.05 %),
    smoothed by :func:`smooth_clamp01` (width ``eps`` of the opening span; the
    span is stretched by ``4 eps`` so that the rounded corner lies beyond the
    nominal point).

    Parameters
    ----------
    dp : expression
        Opening pressure difference [Pa].
    crack : expression
        Cracking pressure [Pa].
    dp_full : expression
        Pressure difference at which the valve is fully open [Pa] (> crack).
    eps : float, optional
        Smoothing width of the corners, as a fraction of the opening span.

    Returns
    -------
    expression
        Opening in ``[0, 1]``.
    """
    return smooth_clamp01((1 + 4 * eps) * (dp - crack) / (dp_full - crack), eps)


class OnOffValve(Component):
    """Fast on/off 2/2 poppet valve (Rexroth, thesis section 3.3).

    Spool signal ``U`` follows the command with first-order dynamics Eq. 3.3,
    ``dU/dt = (U_in - U) / tau``; flow Eq. 3.4, ``Q = C_v y sqrt(dp)`` in both
    directions, ``C_v = Q_N / (U_max sqrt(dp_N))`` for one poppet (Eq. 2.13
    with the nominal drop across the single poppet, spec section 1).

    The opening ``y`` is the signal clamped to ``[0, U_max]``
    (:func:`~iehec_ocp.model.smooth.smooth_opening`: exactly ``max(U, 0)`` at
    the closed end, so a closed valve does not leak, smooth beyond full
    opening; on ``[0, U_max]`` the law is Eq. 3.4 unchanged): a poppet cannot
    open less than closed nor more than fully, so the throttling loss ``Q dp``
    is non-negative for any signal (a negative command would otherwise make a
    negative conductance that creates energy).  Commands outside
    ``[0, U_max]`` are refused by the input validation (:meth:`input_ranges`).
    """

    kind = "onoff_valve"
    port_names = ("a", "b")
    description = "fast on/off 2/2 poppet valve, first-order signal, orifice flow"
    params = (
        ParamSpec("q_nom_lpm", "nominal flow of one poppet at dp_nom", "positive", "m^3/s"),
        ParamSpec("dp_nom_bar", "nominal pressure drop across the poppet", "positive", "Pa"),
        ParamSpec("tau_ms", "signal time constant, Eq. 3.3", "positive", "s"),
        ParamSpec("u_max", "signal at full opening [V]", "positive", "V"),
    )

    def states(self):
        """The valve signal ``U`` [V] (first-order lag, Eq. 3.3).

        Returns
        -------
        tuple of StateSpec
            One state, ``U``.
        """
        return (StateSpec("U", "V", 10.0, "valve signal after first-order lag, Eq. 3.3"),)

    def quantities(self, p):
        """Full-opening signal, nominal flow of one poppet and ``C_v`` (Eq. 2.13).

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``u_max`` [V], ``q_nom`` [m^3/s] and ``flow_coefficient`` ``C_v`` [m^3/s/(V Pa^0.5)].
        """
        return {"u_max": p["u_max"], "q_nom": p["q_nom"],
                "flow_coefficient": p["q_nom"] / (p["u_max"] * ca.sqrt(p["dp_nom"]))}

    def inputs(self):
        """The valve command ``U_in`` [V].

        Returns
        -------
        tuple of InputSpec
            One input, ``U_in``.
        """
        return (InputSpec("U_in", "V", "valve command signal (0 = closed, u_max = open)", 0.0),)

    def input_ranges(self, p):
        """The command ``U_in`` in ``[0, u_max]``.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            ``{"U_in": (0, u_max)}`` [V].
        """
        return {"U_in": (0.0, p["u_max"])}

    def equations(self, ctx: Context) -> Equations:
        """Signal lag and poppet flow ``a -> b`` with its throttling loss (Eq. 3.3, 3.4).

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, the signal state, the command and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s], the signal derivative, outputs and the ``"throttling"`` loss.
        """
        p, x = ctx.p, ctx.x
        cv = p["q_nom"] / (p["u_max"] * ca.sqrt(p["dp_nom"]))  # Eq. 2.13 (one poppet)
        dp = ctx.pressure["a"] - ctx.pressure["b"]
        opening = p["u_max"] * smooth_opening(x["U"] / p["u_max"])  # U clamped to [0, u_max]
        q = orifice_flow(cv * opening, dp, ctx.fluid["dp_lin"])  # Eq. 3.4
        return Equations(
            flows={"a": q, "b": -q},
            derivatives={"U": (ctx.u["U_in"] - x["U"]) / p["tau"]},  # Eq. 3.3
            outputs={"Q": q, "dp": dp, "U": x["U"]},
            losses={"throttling": throttling_loss(q, dp)},  # Eq. 2.14
        )


class CheckValve(Component):
    """Spring-loaded check valve, free flow from ``a`` to ``b``.

    Opening from :func:`check_opening` (cracking pressure to the nominal
    point), flow by the regularised orifice law Eq. 2.10 with the coefficient
    that gives ``Q_N`` at ``dp_N`` fully open.  Smooth: no switch on a state.
    """

    kind = "check_valve"
    port_names = ("a", "b")
    description = "check valve a -> b, cracking pressure, orifice flow when open"
    params = (
        ParamSpec("crack_bar", "cracking pressure", "positive", "Pa"),
        ParamSpec("q_nom_lpm", "flow when fully open at dp_nom", "positive", "m^3/s"),
        ParamSpec("dp_nom_bar", "pressure drop at q_nom (fully open)", "positive", "Pa"),
    )

    def equations(self, ctx: Context) -> Equations:
        """Check-valve flow ``a -> b`` through its pressure-dependent opening, and its loss.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s] and the throttling loss [W].
        """
        p = ctx.p
        dp = ctx.pressure["a"] - ctx.pressure["b"]
        k = p["q_nom"] / ca.sqrt(p["dp_nom"])
        s = check_opening(dp, p["crack"], p["dp_nom"])
        q = orifice_flow(k * s, dp, ctx.fluid["dp_lin"])
        return Equations(
            flows={"a": q, "b": -q},
            outputs={"Q": q, "dp": dp, "opening": s},
            losses={"check_valves": throttling_loss(q, dp)},
        )


class PilotCheckValve(Component):
    """Pilot-operated check valve (spec section 1, thesis Fig. 3.1 cvA / cvB).

    Port ``a`` is the charge line, ``b`` the main line, ``pilot`` the other
    main line.  Free flow ``a -> b`` when ``p_b`` falls below ``p_a`` by the
    cracking pressure; reverse flow ``b -> a`` when the pilot opens it:
    ``ratio (p_pilot - p_a) > (p_b - p_a) + crack`` (the pilot acts against
    the charge line, not absolute zero).  Flow Eq. 2.10 through the combined
    opening ``1 - (1 - s_free)(1 - s_pilot)``.
    """

    kind = "po_check_valve"
    port_names = ("a", "b", "pilot")
    description = "pilot-operated check valve: free flow a->b, reverse when piloted"
    params = (
        ParamSpec("crack_bar", "cracking pressure", "positive", "Pa"),
        ParamSpec("q_nom_lpm", "flow when fully open at dp_nom", "positive", "m^3/s"),
        ParamSpec("dp_nom_bar", "pressure drop at q_nom (fully open)", "positive", "Pa"),
        ParamSpec("pilot_ratio", "pilot area ratio [-]", "positive", "-"),
    )

    def equations(self, ctx: Context) -> Equations:
        """Free and piloted flow between charge line ``a`` and main line ``b``, and its loss.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters and the pressures at ``a``, ``b`` and ``pilot``.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s] and the throttling loss [W].
        """
        p = ctx.p
        pa, pb, pp = ctx.pressure["a"], ctx.pressure["b"], ctx.pressure["pilot"]
        dp = pa - pb
        k = p["q_nom"] / ca.sqrt(p["dp_nom"])
        s_free = check_opening(dp, p["crack"], p["dp_nom"])
        pilot_margin = p["pilot_ratio"] * (pp - pa) - (pb - pa)
        s_pilot = check_opening(pilot_margin, p["crack"], p["dp_nom"])
        s = smooth_union(s_free, s_pilot)
        q = orifice_flow(k * s, dp, ctx.fluid["dp_lin"])
        return Equations(
            flows={"a": q, "b": -q},
            outputs={"Q": q, "dp": dp, "opening": s},
            losses={"check_valves": throttling_loss(q, dp)},
        )


class ReliefValve(Component):
    """Pressure relief valve from ``a`` to ``b`` (thesis section 3.4.1).

    Static characteristic (default): closed below the cracking pressure,
    then a linear pressure-flow characteristic through ``q_nom`` at
    ``dp_over`` above cracking, ``Q = q_nom (softplus(dp - p_crack) -
    softplus(-p_crack)) / dp_over`` (the second term, ``exp(-50 p_crack /
    dp_over)`` small, makes the flow vanish at ``dp = 0`` and take the sign of
    ``dp``, so the loss ``Q dp`` is non-negative by construction).

    With ``dynamic = true`` the poppet of Fig. 3.5 is simulated: poppet
    position ``x`` and velocity ``v`` obey the force balance Eq. 3.11 with
    spring Eq. 3.12 (pre-compression set so that the valve cracks at
    ``crack``), pressure force Eq. 3.13 (seat area), flow-reaction force
    Eq. 3.15 and viscous damping in place of the damping-orifice law
    Eq. 3.14/3.16 (whose square root of a force is not differentiable at rest);
    the seat is a smooth stiff contact.  Flow through the opening is
    Eq. 3.10, ``Q = C_d pi D x sin(alpha) sqrt(2 dp / rho)``.
    """

    kind = "relief_valve"
    port_names = ("a", "b")
    option_names = {"dynamic": (False, True)}
    description = "relief valve a -> b: static characteristic or poppet dynamics"
    static_params = (
        ParamSpec("crack_bar", "cracking pressure", "positive", "Pa"),
        ParamSpec("q_nom_lpm", "flow at dp_over above cracking", "positive", "m^3/s"),
        ParamSpec("dp_over_bar", "over-pressure at which q_nom flows", "positive", "Pa"),
    )
    dynamic_params = (
        ParamSpec("poppet_diameter_mm", "seat diameter D, Eq. 3.10", "positive", "m"),
        ParamSpec("poppet_mass", "poppet mass [kg], Eq. 3.11", "positive", "kg"),
        ParamSpec("spring_rate", "spring constant k_j [N/m], Eq. 3.12", "positive", "N/m"),
        ParamSpec("damping", "viscous damping of the poppet [N s/m]", "positive", "N s/m"),
        ParamSpec("seat_angle_deg", "half-angle of the poppet seat alpha", "positive", "rad"),
        ParamSpec("discharge_coefficient", "C_d [-], Eq. 3.10", "positive", "-"),
        ParamSpec("stroke_mm", "maximum poppet lift", "positive", "m"),
    )

    def quantities(self, p):
        """Cracking pressure.

        Parameters
        ----------
        p : dict
            The component's parameter symbols by SI key.

        Returns
        -------
        dict
            The cracking pressure [Pa].
        """
        return {"crack": p["crack"]}

    @property
    def dynamic(self) -> bool:
        """Whether the poppet dynamics are simulated (option ``dynamic = true``)."""
        return bool(self.options.get("dynamic", False))

    def parameter_specs(self):
        """Parameters of this instance: the static ones, plus the poppet's when ``dynamic``.

        Returns
        -------
        tuple of ParamSpec
            The declared parameters.
        """
        return self.static_params + (self.dynamic_params if self.dynamic else ())

    def states(self):
        """Poppet lift ``x`` [m] and velocity ``v`` [m/s] when ``dynamic``, else none.

        Returns
        -------
        tuple of StateSpec
            The declared states.
        """
        if not self.dynamic:
            return ()
        return (StateSpec("x", "m", 1e-3, "poppet lift"),
                StateSpec("v", "m/s", 1e-1, "poppet velocity"))

    def equations(self, ctx: Context) -> Equations:
        """Relief flow ``a -> b`` (static characteristic or poppet, Eq. 3.10-3.15) and its loss.

        Parameters
        ----------
        ctx : Context
            Symbols of this instance: parameters, the poppet states (dynamic) and the port pressures.

        Returns
        -------
        Equations
            The flow ``a -> b`` [m^3/s], the poppet derivatives (dynamic) and the throttling loss [W].
        """
        p = ctx.p
        dp = ctx.pressure["a"] - ctx.pressure["b"]
        if not self.dynamic:
            width = 0.02 * p["dp_over"]
            q = p["q_nom"] * (smooth_ramp(dp - p["crack"], width) - smooth_ramp(-p["crack"], width)) / p["dp_over"]
            return Equations(
                flows={"a": q, "b": -q},
                outputs={"Q": q, "dp": dp},
                losses={"relief": throttling_loss(q, dp)},
            )
        x, v = ctx.x["x"], ctx.x["v"]
        d, alpha = p["poppet_diameter"], p["seat_angle"]
        area = math.pi / 4 * d**2
        x0 = p["crack"] * area / p["spring_rate"]  # pre-compression: cracks at p_crack
        lift = smooth_ramp(x, 1e-3 * p["stroke"])
        k_flow = p["discharge_coefficient"] * math.pi * d * ca.sin(alpha) * ca.sqrt(2 / ctx.fluid["rho"])
        q = k_flow * lift * signed_sqrt(dp, ctx.fluid["dp_lin"])  # Eq. 3.10
        f_pressure = dp * area  # Eq. 3.13 (seat area)
        f_spring = p["spring_rate"] * (x + x0)  # Eq. 3.12
        f_flow = 2 * p["discharge_coefficient"] * dp * math.pi * d * lift * ca.sin(alpha) * ca.cos(alpha)  # Eq. 3.15
        k_seat = 1e3 * p["spring_rate"]
        f_seat = k_seat * (smooth_ramp(-x, 1e-3 * p["stroke"]) - smooth_ramp(x - p["stroke"], 1e-3 * p["stroke"]))
        a = (f_pressure - f_spring - f_flow - p["damping"] * v + f_seat) / p["poppet_mass"]  # Eq. 3.11
        return Equations(
            flows={"a": q, "b": -q},
            derivatives={"x": v, "v": a},
            outputs={"Q": q, "dp": dp, "lift": lift},
            losses={"relief": throttling_loss(q, dp)},
        )

    def initial_state(self, values):
        """Poppet closed and at rest (dynamic), else no state.

        Parameters
        ----------
        values : dict
            SI parameter values by key (unused: the initial poppet state is fixed).

        Returns
        -------
        dict
            State name -> initial value.
        """
        return {"x": 0.0, "v": 0.0} if self.dynamic else {}
