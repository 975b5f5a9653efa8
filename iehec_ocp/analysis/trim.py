"""Operating points (trim) of an IEHEC circuit.

:func:`trim` finds the steady motion of the open-loop plant: one cylinder
selected (its on/off valves open), its piston moving at a constant speed
through a given position, the shaft-speed reference solved for (CasADi
Newton, then KINSOL, then a least-squares fallback; a second start in the
other quadrant of thesis Fig. 3.2 for lowering loads).  :func:`holding_point`
is the state with every valve closed and each piston holding its load.  A
:class:`TrimError` names the residual that did not vanish.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from iehec_ocp.io.interrupts import raise_if_interrupted, watch_interrupts
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import CylinderRole, IehecTopology, iehec_topology

__all__ = ["TrimError", "OperatingPoint", "trim", "holding_point", "TRIM_TOL"]

#: Largest accepted scaled residual ``|xdot_i| / nominal_i`` [1/s] of a trim point.
TRIM_TOL = 1e-6


class TrimError(ValueError):
    """No steady state: the message names the residual that did not vanish."""


# ---------------------------------------------------------------------------
# operating point
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingPoint:
    """A steady state of a :class:`~iehec_ocp.model.system.SystemModel`.

    Attributes
    ----------
    x, u, p : numpy.ndarray
        State, input and parameter vectors (SI).
    names : dict
        ``{"states": ..., "inputs": ..., "params": ...}`` name tuples.
    xdot : numpy.ndarray
        ``f(x, u, p)`` at the point (zero except the piston positions'
        ``dx/dt = v``).
    residual : float
        Largest scaled residual ``|xdot_i| / nominal_i`` [1/s] over the
        equations that must vanish.
    cylinder : str
        Active cylinder (empty when all valves are closed).
    info : dict
        Solver facts (method, iterations, worst residual name).
    """

    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    names: dict[str, tuple[str, ...]]
    xdot: np.ndarray = field(default_factory=lambda: np.zeros(0))
    residual: float = 0.0
    cylinder: str = ""
    info: dict = field(default_factory=dict)

    def state(self, name: str) -> float:
        """Value of one state by name.

        Parameters
        ----------
        name : str
            State name, e.g. ``"lift.x"``.

        Returns
        -------
        float
            The state's value at the operating point (SI units of that state).
        """
        return float(self.x[self.names["states"].index(name)])

    def input(self, name: str) -> float:
        """Value of one input by name.

        Parameters
        ----------
        name : str
            Input name, e.g. ``"iehec.omega_ref"``.

        Returns
        -------
        float
            The input's value at the operating point (SI units of that input).
        """
        return float(self.u[self.names["inputs"].index(name)])

    def table(self) -> str:
        """Plain-text table of states (with their derivatives) and non-zero inputs.

        Returns
        -------
        str
            One line per state (value and derivative) and per non-zero input, with a header line.
        """
        lines = [f"{'state':<18}{'value':>14}{'d/dt':>14}"]
        xdot = self.xdot if self.xdot.size == self.x.size else np.full(self.x.size, np.nan)
        for n, v, d in zip(self.names["states"], self.x, xdot, strict=True):
            if n.endswith(".p"):
                lines.append(f"{n:<18}{v / 1e5:>10.4f} bar{d / 1e5:>10.3g} b/s")
            else:
                lines.append(f"{n:<18}{v:>14.6g}{d:>14.3g}")
        lines.append(f"{'input':<18}{'value':>14}")
        for n, v in zip(self.names["inputs"], self.u, strict=True):
            if v != 0.0:
                lines.append(f"{n:<18}{v:>14.6g}")
        lines.append(f"max scaled residual {self.residual:.3g} 1/s")
        return "\n".join(lines)


def _valve_inputs(topo: IehecTopology, active: str | None, u_on: float) -> dict[str, float]:
    return {f"{v}.U_in": (u_on if c.name == active else 0.0)
            for c in topo.cylinders for v in c.valves}


def _param_vector(system: SystemModel, params: Mapping[str, float] | np.ndarray | None) -> np.ndarray:
    return (system.params_with(params) if params is None or isinstance(params, Mapping)
            else np.asarray(params, float).copy())


def _slot_values(system: SystemModel, p: np.ndarray, role: CylinderRole, position: float,
                 velocity: float) -> dict[str, float]:
    """Mechanical state values putting ``role``'s stroke at ``position`` moving at ``velocity``."""
    load = system.topology.load
    if load is None:
        return {role.position_state: position, role.velocity_state: velocity}
    return load.slot_state_values(system.param_names, p, role.slot, position, velocity)


def _gravity_force(system: SystemModel, p: np.ndarray, x: np.ndarray, u: np.ndarray, role: CylinderRole) -> float:
    """Gravity force of the load on ``role``'s rod at the state ``x`` [N] (+ pushes it out)."""
    load = system.topology.load
    name = load.slot(role.slot).gravity_force if load is not None else None
    if name is None or name not in system.output_index:
        return 0.0
    return float(system.evaluate_outputs(x, u, p)[name])


def _initial_guess(system: SystemModel, topo: IehecTopology, p: np.ndarray, x: np.ndarray, u: np.ndarray,
                   role: CylinderRole, position: float, speed: float, flip: bool = False) -> None:
    """Fill pressures and the shaft speed of ``x`` (in place) from the load.

    The low-pressure chamber sits near the charge pressure and the other holds
    the load (Eq. 2.16 at rest plus friction); ``flip`` takes the other quadrant
    of Fig. 3.2 (a lowering load that the charge pressure over the area
    difference holds, so the rod chamber drives it down).  The pump speed
    delivers the flow of the chamber not balanced through the charge line
    (Eq. 3.2).
    """
    hyd = system.topology.at(p).hydraulics
    p_charge = float(hyd.charge_pressure)
    if not math.isfinite(p_charge):  # no charge relief: the lines' initial pressure
        p_charge = float(system.x0[system.state(f"{topo.line2}.p")])
    a_a, a_b = role.area_piston, role.area_rod
    x_op = x.copy()
    for name, value in _slot_values(system, p, role, position, speed).items():
        x_op[system.state(name)] = value
    f_load = -_gravity_force(system, p, x_op, u, role)  # force the hydraulics must supply (+ pushes out)
    pv = dict(zip(system.param_names, p, strict=True))
    damp = sum(pv.get(f"{role.name}.{k}", 0.0) for k in ("damping", "viscous_friction"))
    coulomb = pv.get(f"{role.name}.coulomb_friction", 0.0)
    f_need = f_load + damp * speed + math.copysign(coulomb, speed) * (speed != 0)  # Eq. 2.16, steady
    if (f_need >= 0) != flip:
        pB = p_charge
        pA = (f_need + pB * a_b) / a_a
    else:
        pA = p_charge
        pB = (pA * a_a - f_need) / a_b
    x[system.state(f"{role.chamber_A}.p")] = pA
    x[system.state(f"{role.chamber_B}.p")] = pB
    line_a, line_b = (topo.line1, topo.line2) if role.sign > 0 else (topo.line2, topo.line1)
    x[system.state(f"{line_a}.p")] = pA
    x[system.state(f"{line_b}.p")] = pB
    for node in hyd.charge_nodes:
        if f"{node}.p" in system.state_index:
            x[system.state(f"{node}.p")] = p_charge
    for node in hyd.relief_lines:
        x[system.state(f"{node}.p")] = max(pA, pB)
    q_pump = role.sign * (role.area_line2 if flip else role.area_line1) * speed
    x[system.state(f"{topo.pump}.omega")] = q_pump / topo.flow_per_radian


def _start_state(system: SystemModel, x_guess) -> tuple[np.ndarray, set[str]]:
    """Start vector and the names of the states the caller gave."""
    if x_guess is None:
        return system.x0.copy(), set()
    if isinstance(x_guess, Mapping):
        return system.state_with(x_guess), set(x_guess)
    return np.asarray(x_guess, float).copy(), set(system.state_names)


def _check_reachable(topo: IehecTopology, cylinder: str, speed: float, omega_need: float) -> None:
    """The pump speed the flow needs must be within n_max (else no steady state exists)."""
    if abs(omega_need) >= topo.n_max:
        res = (math.copysign(topo.n_max, omega_need) - omega_need) / topo.tau
        raise TrimError(
            f"no steady state of {cylinder!r} at {speed} m/s: residual of {topo.pump}.omega "
            f"(d omega/dt) = {res:.4g} rad/s^2 does not vanish: the flow needs "
            f"omega = {omega_need:.4g} rad/s > n_max = {topo.n_max:.4g} rad/s")


def trim(
    system: SystemModel,
    *,
    cylinder: str,
    speed: float,
    position: float,
    direction: int | None = None,
    inputs: Mapping[str, float] | None = None,
    params: Mapping[str, float] | np.ndarray | None = None,
    x_guess: np.ndarray | Mapping[str, float] | None = None,
    tol: float = TRIM_TOL,
    hold: Mapping[str, float] | None = None,
) -> OperatingPoint:
    """Steady motion of the open-loop plant with one cylinder selected.

    The active cylinder's on/off valves are commanded fully open (``u_max``),
    all others closed; valve signals equal their commands.  The active piston
    is at ``position`` moving at ``speed`` (a parameter of the steady state:
    all derivatives vanish except ``dx/dt = v``); every other cylinder is at
    rest at its position in ``x_guess`` (default: the model's initial state)
    with its rod-chamber pressure held at the ``x_guess`` value and its
    piston-chamber pressure solved from its force balance (its closed
    chambers are otherwise undetermined).  Unknowns: every other pressure,
    the shaft speed and the shaft-speed reference ``<pump>.omega_ref``.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant (with the input ``<pump>.omega_ref``).
    cylinder : str
        Active cylinder name (e.g. ``"lift"``).
    speed : float
        Piston velocity [m/s] (+ = extension).
    position : float
        Piston position [m] (inside the stroke).
    direction : int, optional
        +1 / -1: a check that ``speed`` has this sign (a convenience for
        callers that give ``abs(speed)``: the speed is then signed).
    inputs : mapping, optional
        Other input values held (e.g. ``{"lift.F_ext": 1000.0}``).
    params : mapping or array_like, optional
        Parameter overrides by name, or a whole parameter vector.
    x_guess : array_like or mapping, optional
        Initial guess / fixed values of the states (full vector or overrides
        of the model's initial state).  Pressures and the shaft speed not
        given are guessed from the load (holding pressure, charge pressure)
        and the flow ``A v / (V_p eta_vol)``.
    tol : float, optional
        Largest accepted scaled residual ``|xdot_i| / nominal_i`` [1/s].
    hold : mapping, optional
        States held at given values (SI) whose equations are dropped: a
        *quasi-steady* point of the fast states with these slow ones frozen,
        e.g. ``{"charge.p": 20e5}`` (the accumulator's pressure changes over
        seconds; the boost pump cannot feed a fast lift's differential flow
        for long, so without it no steady state exists there).  Their drift
        stays in :attr:`OperatingPoint.xdot`.

    Returns
    -------
    OperatingPoint
        The steady state ``x``, inputs ``u``, parameters ``p`` and the scaled residual of the solve.

    Raises
    ------
    TrimError
        If no steady state exists (e.g. the flow needs a shaft speed above
        ``n_max``) or the residual does not vanish; the message names the
        state equation and its residual.
    ValueError
        On an unknown cylinder or invalid arguments.
    """
    p = _param_vector(system, params)
    topo = iehec_topology(system, p)
    role = _role(system, topo, cylinder)
    if not (math.isfinite(speed) and math.isfinite(position)):
        raise ValueError(f"speed and position must be finite, got {speed}, {position}")
    if direction is not None:
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        speed = direction * abs(speed)
    if not 0.0 <= position <= role.stroke:
        raise ValueError(f"position {position} m is outside the stroke [0, {role.stroke}] of {cylinder!r}")
    u = system.inputs_with({**(inputs or {}), **_valve_inputs(topo, cylinder, topo.u_max)})
    i_omega = system.state(f"{topo.pump}.omega")
    x, given = _start_state(system, x_guess)
    x_fill = x.copy()
    _initial_guess(system, topo, p, x_fill, u, role, position, speed)
    for i, n in enumerate(system.state_names):
        if n not in given:
            x[i] = x_fill[i]
    _check_reachable(topo, cylinder, speed, x_fill[i_omega])

    held = {system.state(n): float(v) for n, v in (hold or {}).items()}
    return _two_starts(system, topo, role, x, u, p, (position, speed), held, bool(given), tol)


def _two_starts(system: SystemModel, topo: IehecTopology, role: CylinderRole, x: np.ndarray, u: np.ndarray,
                p: np.ndarray, motion: tuple[float, float], held: dict[int, float], given: bool,
                tol: float) -> OperatingPoint:
    """Solve from ``x``, then (unless the start was given) from the other quadrant of Fig. 3.2."""
    position, speed = motion
    cylinder = role.name
    label = f"{cylinder!r} at {speed} m/s, x = {position} m"
    i_ref = system.input(f"{topo.pump}.omega_ref")
    i_omega = system.state(f"{topo.pump}.omega")
    x_start = x.copy()

    def attempt(x: np.ndarray) -> OperatingPoint:
        x[list(held)] = list(held.values())
        fixed, dropped = _steady_layout(system, topo, x, u, {cylinder: (position, speed)}, p, held)
        u[i_ref] = x[i_omega]
        return _solve_steady(system, x, u, p, fixed, dropped, i_ref, tol, cylinder, label)

    try:
        return attempt(x)
    except TrimError:
        if given:
            raise
    _initial_guess(system, topo, p, x_start, u, role, position, speed, flip=True)
    return attempt(x_start)


def _role(system: SystemModel, topo: IehecTopology, cylinder: str) -> CylinderRole:
    try:
        return topo.cylinder(cylinder)
    except KeyError:
        raise ValueError(f"{system.name}: no cylinder {cylinder!r}; cylinders are {list(topo.names)}") from None


def _steady_layout(system: SystemModel, topo: IehecTopology, x: np.ndarray, u: np.ndarray,
                   moving: Mapping[str, tuple[float, float]], p: np.ndarray,
                   held: Mapping[int, float] | None = None) -> tuple[dict[int, float], set[int]]:
    """Fixed states and identically satisfied equations of a steady state.

    Cylinders in ``moving`` get ``(position, speed)``; the others are at rest at
    their ``x`` position with the rod-chamber pressure fixed (their closed
    chambers' continuity equations vanish identically; the piston-chamber
    pressure is solved from the force balance).  Valve signals equal their
    commands; the piston kinematics ``dx/dt = v`` hold by construction; ``held`` states (index ->
    value) are fixed and their equations dropped.
    """
    fixed: dict[int, float] = dict(held or {})
    dropped: set[int] = set(fixed)
    for c in topo.cylinders:
        ix, iv = system.state(c.position_state), system.state(c.velocity_state)
        dropped.add(ix)
        if c.name in moving:
            vals = _slot_values(system, p, c, *moving[c.name])
            fixed[ix], fixed[iv] = vals[c.position_state], vals[c.velocity_state]
        else:
            fixed[ix], fixed[iv] = x[ix], 0.0
            ib = system.state(f"{c.chamber_B}.p")
            fixed[ib] = x[ib]
            dropped.update({system.state(f"{c.chamber_A}.p"), ib})
        for v in c.valves:
            iu = system.state(f"{v}.U")
            fixed[iu] = u[system.input(f"{v}.U_in")]
            dropped.add(iu)
    hyd = system.topology.at(p).hydraulics
    for node in hyd.relief_lines:
        # a relief line behind check valves holds whatever pressure it was charged to while
        # its relief is closed: the steady state is not unique.  Hold it 3 bar below the
        # relief setting, where both the relief and the check valves are shut (their smooth
        # openings are below exp(-15)), so no flow is lost into it.
        i = system.state(f"{node}.p")
        fixed[i] = float(hyd.relief_line_setting[node]) - 3e5
        dropped.add(i)
    for i, val in fixed.items():
        x[i] = val
    return fixed, dropped


def _solve_steady(system: SystemModel, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                  fixed: Mapping[int, float], dropped: set[int], i_ref: int | None, tol: float,
                  cylinder: str, what: str) -> OperatingPoint:
    """Newton (then KINSOL, then least squares) on the scaled residuals ``f_i / nominal_i``."""
    free = [i for i in range(system.nx) if i not in fixed]
    eqs = [i for i in range(system.nx) if i not in dropped]
    n_unknown = len(free) + (i_ref is not None)
    if n_unknown != len(eqs):
        raise TrimError(f"{system.name}: steady-state problem is not square ({n_unknown} unknowns, "
                        f"{len(eqs)} equations); circuit layout not supported")
    nom = np.asarray(system.state_nominal, float)
    ref_nom = 300.0
    z = ca.SX.sym("z", n_unknown)
    x_expr = ca.SX(x.reshape(-1, 1))
    for k, i in enumerate(free):
        x_expr[i] = z[k] * nom[i]
    u_expr = ca.SX(u.reshape(-1, 1))
    if i_ref is not None:
        u_expr[i_ref] = z[-1] * ref_nom
    xdot = ca.substitute(system.xdot, ca.vertcat(system.x, system.u, system.p),
                         ca.vertcat(x_expr, u_expr, ca.DM(p)))
    res = ca.vertcat(*[xdot[i] / nom[i] for i in eqs])
    rf = ca.Function("trim_res", [z], [res])
    z0 = x[free] / nom[free]
    if i_ref is not None:
        z0 = np.concatenate([z0, [u[i_ref] / ref_nom]])

    z_sol, method, ok = None, "", False
    quiet = {"error_on_fail": False, "show_eval_warnings": False}
    for solver, opts in (("newton", {"abstol": 1e-12, "max_iter": 200, **quiet}),
                         ("kinsol", {"abstol": 1e-12, "strategy": "linesearch", "verbose": False,
                                     "disable_internal_warnings": True, **quiet})):
        try:
            with watch_interrupts() as watch:
                G = ca.rootfinder("trim_rf", solver, rf, opts)
                cand = np.asarray(G(z0)).ravel()
        except RuntimeError:
            raise_if_interrupted(watch)  # a Ctrl-C, not a failed solver: stop
            continue
        r = np.asarray(rf(cand)).ravel()
        if np.all(np.isfinite(r)) and np.max(np.abs(r)) <= tol:
            z_sol, method, ok = cand, solver, True
            break
    if not ok:
        # least squares fallback (the closest point when no root exists)
        nlp = {"x": z, "f": 0.5 * ca.sumsqr(res)}
        S = ca.nlpsol("trim_ls", "ipopt", nlp,
                      {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-16,
                       "ipopt.max_iter": 500, "ipopt.sb": "yes", "show_eval_warnings": False})
        z_sol = np.asarray(S(x0=z0)["x"]).ravel()
        method = "ipopt least squares"
    r = np.asarray(rf(z_sol)).ravel()
    for k, i in enumerate(free):
        x[i] = z_sol[k] * nom[i]
    if i_ref is not None:
        u[i_ref] = z_sol[-1] * ref_nom
    xd = np.asarray(system.f(x, u, p)).ravel()
    scaled = np.abs(xd) / nom
    scaled[sorted(dropped)] = 0.0  # hold by construction (dx/dt = v, closed chambers, U = U_in)
    worst = int(np.argmax(np.where(np.isfinite(scaled), scaled, np.inf)))
    worst_val = float(scaled[worst])
    name = system.state_names[worst]
    if not np.isfinite(worst_val) or worst_val > tol:
        raise TrimError(
            f"no steady state of {what}: residual of {name} (d/dt) = {xd[worst]:.4g} "
            f"{system.units.get(name, '')}/s (scaled {worst_val:.3g} 1/s > tol {tol:g}) "
            f"does not vanish ({method})")
    return OperatingPoint(
        x=x, u=u, p=p,
        names={"states": system.state_names, "inputs": system.input_names,
               "params": system.param_names},
        xdot=xd, residual=worst_val, cylinder=cylinder,
        info={"method": method, "worst": name, "residual_norm": float(np.linalg.norm(r))},
    )


def holding_point(system: SystemModel, *, cylinder: str, position: float,
                  params: Mapping[str, float] | np.ndarray | None = None,
                  x_guess: np.ndarray | Mapping[str, float] | None = None,
                  inputs: Mapping[str, float] | None = None,
                  tol: float = TRIM_TOL) -> OperatingPoint:
    """Steady state with all valves closed and the shaft at rest (holding).

    ``cylinder`` is at rest at ``position``; every cylinder's rod-chamber
    pressure is held at its ``x_guess`` value (default: initial state) and its
    piston-chamber pressure balances its load; the line, relief and charge
    pressures are solved (``<pump>.omega_ref = 0``).  Used by the analytic
    hydraulic-frequency check.

    Parameters
    ----------
    system : SystemModel
        Open-loop IEHEC plant.
    cylinder : str
        Cylinder placed at ``position`` [m] (the others stay at their initial
        positions).
    position : float
        Piston position [m].
    params : mapping or numpy.ndarray, optional
        As in :func:`trim`: parameter overrides by name, or a whole parameter vector.
    x_guess : numpy.ndarray or mapping, optional
        As in :func:`trim`: initial guess / fixed values of the states.
    inputs : mapping, optional
        As in :func:`trim`: other input values held.
    tol : float, optional
        As in :func:`trim`: largest accepted scaled residual [1/s].

    Returns
    -------
    OperatingPoint
        The holding state ``x``, inputs ``u``, parameters ``p`` and the scaled residual of the solve.

    Raises
    ------
    TrimError
        If the residual does not vanish.
    """
    p = _param_vector(system, params)
    topo = iehec_topology(system, p)
    role = _role(system, topo, cylinder)
    u = system.inputs_with({**(inputs or {}), **_valve_inputs(topo, None, topo.u_max),
                            f"{topo.pump}.omega_ref": 0.0})
    x = system.state_with(x_guess) if isinstance(x_guess, Mapping) or x_guess is None \
        else np.asarray(x_guess, float).copy()
    for name, value in _slot_values(system, p, role, position, 0.0).items():
        x[system.state(name)] = value
    x[system.state(f"{topo.pump}.omega")] = 0.0
    fixed, dropped = _steady_layout(system, topo, x, u, {}, p)
    return _solve_steady(system, x, u, p, fixed, dropped, None, tol, "",
                         f"{cylinder!r} held at x = {position} m")
