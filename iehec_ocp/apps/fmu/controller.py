"""Plain C of the velocity PI with flow feed-forward for embedded targets (CasADi code generation).

The control law is the one :func:`~iehec_ocp.control.velocity_pi.close_velocity_loop`
closes around the model, taken from the same symbolic expressions: the loop is
closed around a stand-in of the plant whose states are the measured piston
velocities, so the law depends on nothing but what a controller measures
(velocities, its own valve commands) and the circuit's numbers at the model
file's parameters.  One sample advances the integrators by forward Euler.

Written: ``<name>_law.c/.h`` (CasADi), ``<name>.c/.h`` (a small API with a
state struct), ``example_main.c`` and a ``Makefile`` (``-Wall -Werror``).
"""

from __future__ import annotations

import string
import subprocess
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.apps.fmu.build import find_compiler
from iehec_ocp.apps.fmu.codegen import template_path
from iehec_ocp.apps.fmu.errors import FmuExportError
from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology

__all__ = ["VelocityPiLaw", "velocity_pi_law", "ControllerCode", "export_velocity_pi_c", "build_example"]


@dataclass(frozen=True)
class VelocityPiLaw:
    """The discrete velocity PI law ``(xi, v_ref, v, valve_cmd, Ts) -> (omega_ref, xi_next, omega_ff)``.

    Attributes
    ----------
    function : casadi.Function
        The law at fixed parameters.
    cylinders : tuple of str
        Order of ``xi``, ``v_ref`` and ``v``.
    valves : tuple of str
        Order of ``valve_cmd`` (on/off valve names).
    u_max : float
        Full valve command [V].
    """

    function: ca.Function
    cylinders: tuple[str, ...]
    valves: tuple[str, ...]
    u_max: float


def _measured_plant(plant: SystemModel) -> SystemModel:
    """A stand-in of the plant whose only states are the cylinders' velocity signals (what is measured)."""
    topo = iehec_topology(plant, symbolic=True)
    names = tuple(dict.fromkeys(c.velocity for c in topo.cylinders))
    v = ca.vertcat(*[ca.SX.sym(n) for n in names])
    n = len(names)
    return SystemModel(name=f"{plant.name}.measured", x=v, u=plant.u, p=plant.p, xdot=ca.SX.zeros(n),
                       y=ca.SX(0, 1), state_names=names, input_names=plant.input_names,
                       param_names=plant.param_names, output_names=(), x0=np.zeros(n), u0=plant.u0, p0=plant.p0,
                       state_nominal=np.ones(n), units=dict(plant.units), topology=plant.topology,
                       quantities=plant.quantities)


def velocity_pi_law(plant: SystemModel, gains: PIGains, *, name: str = "iehec_velocity_pi",
                    params: np.ndarray | None = None, source: str = "") -> VelocityPiLaw:
    """The velocity PI of ``plant`` as a CasADi function of what a controller measures.

    Parameters
    ----------
    plant : SystemModel
        An IEHEC circuit.
    gains : PIGains
        Controller gains.
    name : str
        C prefix; the function is ``<name>_law``.
    params : array_like, optional
        Parameter vector the circuit's numbers are evaluated at (default ``p0``).
    source : str
        Where the plant comes from, for messages.

    Returns
    -------
    VelocityPiLaw
        The law as a ``casadi.Function`` with the cylinder and valve order and the full valve command.

    Raises
    ------
    FmuExportError
        If the plant is not an IEHEC circuit.
    """
    try:
        topo = iehec_topology(plant, params=params)
    except ValueError as exc:
        raise FmuExportError(f"{source or plant.name}: the velocity PI needs an IEHEC circuit ({exc})") from None
    proxy = _measured_plant(plant)
    loop = close_velocity_loop(proxy, gains)
    cylinders = tuple(c.name for c in topo.cylinders)
    valves = tuple(v for c in topo.cylinders for v in c.valves)
    n = proxy.nx
    v, xi = loop.x[:n], loop.x[n:]
    v_ref = ca.vertcat(*[loop.input_expr(f"{c}.v_ref") for c in cylinders])
    cmd = ca.vertcat(*[loop.input_expr(f"{v_}.U_in") for v_ in valves])
    ts = ca.SX.sym("Ts")
    p = plant.p0 if params is None else np.asarray(params, float)
    used = ca.vertcat(xi, v_ref, v, cmd)
    others = [i for i in range(loop.u.numel()) if not any(ca.is_equal(loop.u[i], used[k]) for k in
                                                            range(used.numel()))]
    outs = [loop.output_expr("pi.omega_ref"), xi + ts * loop.xdot[n:], loop.output_expr("pi.omega_ff")]
    fixed = ca.vertcat(loop.p, *[loop.u[i] for i in others])
    values = ca.vertcat(ca.DM(p), *[ca.DM(loop.u0[i]) for i in others])
    outs = ca.substitute(outs, [fixed], [ca.SX(values)])
    fn = ca.Function(f"{name}_law", [xi, v_ref, v, cmd, ts], outs,
                     ["xi", "v_ref", "v", "valve_cmd", "Ts"], ["omega_ref", "xi_next", "omega_ff"])
    return VelocityPiLaw(fn, cylinders, valves, float(topo.u_max))


@dataclass(frozen=True)
class ControllerCode:
    """The files :func:`export_velocity_pi_c` wrote.

    Attributes
    ----------
    directory : pathlib.Path
        The folder written.
    name : str
        C prefix of every symbol.
    files : tuple of str
        Names of the files written.
    law : VelocityPiLaw
        The law the code implements.
    """

    directory: Path
    name: str
    files: tuple[str, ...]
    law: VelocityPiLaw


def _fill(template: str, **values) -> str:
    return string.Template(template_path(f"controller/{template}").read_text()).substitute(values)


def export_velocity_pi_c(plant: SystemModel, gains: PIGains, out_dir: str | Path, *,
                         name: str = "iehec_velocity_pi", source: str = "") -> ControllerCode:
    """Write the plain-C velocity PI of ``plant`` with its header, an example ``main`` and a Makefile.

    Parameters
    ----------
    plant : SystemModel
        An IEHEC circuit.
    gains : PIGains
        Controller gains.
    out_dir : str or path-like
        Folder to write (created).
    name : str
        C prefix of every symbol.
    source : str
        Where the plant came from (named in the header).

    Returns
    -------
    ControllerCode
        The folder, prefix, files and law.
    """
    if not name.isidentifier():
        raise FmuExportError(f"--name {name!r}: must be a C identifier")
    law = velocity_pi_law(plant, gains, name=name, source=source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{name}_law.c", {"with_header": True, "with_export": False})
    cg.add(law.function)
    cg.generate(str(out) + "/")
    fn, prefix = law.function, name.upper()
    topo = iehec_topology(plant)
    constants = (f"Kp = {gains.kp:g}, Ki = {gains.ki:g}, feed-forward weight {gains.feedforward:g}, tracking "
                 f"time {gains.tracking_time:g} s, V_p eta_vol = {topo.flow_per_radian:.6g} m^3/rad, n_max = "
                 f"{topo.n_max:.6g} rad/s, u_max = {topo.u_max:g} V")
    active = law.cylinders[0]
    values = dict(name=name, prefix=prefix, guard=f"{prefix}_H", source=source or plant.name,
                  gains=gains.source or "(given)", constants=constants, cylinders=", ".join(law.cylinders),
                  valves=", ".join(law.valves), n_cyl=len(law.cylinders), n_valves=len(law.valves),
                  sz_arg=max(fn.sz_arg(), 1), sz_res=max(fn.sz_res(), 1), sz_iw=max(fn.sz_iw(), 1),
                  sz_w=max(fn.sz_w(), 1), n_steps=10, active=active, v_ref=0.05, active_index=0,
                  v_ref_init=", ".join("0.05" if c == active else "0.0" for c in law.cylinders),
                  zeros_cyl=", ".join("0.0" for _ in law.cylinders),
                  valve_init=", ".join(f"{law.u_max:g}" if v in topo.cylinder(active).valves else "0.0"
                                       for v in law.valves))
    (out / f"{name}.h").write_text(_fill("controller.h.in", **values))
    (out / f"{name}.c").write_text(_fill("controller.c.in", **values))
    (out / "example_main.c").write_text(_fill("example_main.c.in", **values))
    (out / "Makefile").write_text(_fill("Makefile.in", **values))
    files = (f"{name}_law.c", f"{name}_law.h", f"{name}.c", f"{name}.h", "example_main.c", "Makefile")
    return ControllerCode(out, name, files, law)


def build_example(code: ControllerCode, *, flags: tuple[str, ...] = ("-O2", "-std=c99", "-Wall", "-Werror"),
                  compiler: list[str] | None = None) -> Path:
    """Compile the example ``main`` of :func:`export_velocity_pi_c` (``-Wall -Werror``); return the executable.

    Parameters
    ----------
    code : ControllerCode
        The exported controller.
    flags : tuple of str, optional
        Compiler flags.
    compiler : list of str, optional
        Compiler command (default :func:`~iehec_ocp.apps.fmu.build.find_compiler`).

    Returns
    -------
    Path
        The executable.
    """
    cc = compiler or find_compiler()
    exe = code.directory.resolve() / "example"
    cmd = [*cc, *flags, "-o", str(exe), "example_main.c", f"{code.name}.c", f"{code.name}_law.c", "-lm"]
    proc = subprocess.run(cmd, cwd=code.directory, capture_output=True, text=True)
    if proc.returncode:
        raise FmuExportError(f"the C compiler failed: {' '.join(cmd)}\n{proc.stderr.strip()[-2000:]}")
    return exe
