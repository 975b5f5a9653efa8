"""A tuning run over the operating envelope (a spec with an ``[envelope]`` table, issue 14).

:func:`run_spec` runs any tuning spec: the grid tuning of :func:`~iehec_ocp.tuning.run.run_tuning`,
or, with an ``[envelope]`` table, :func:`run_envelope_tuning`:

1. the envelope from the spec, its speed ranges checked against the circuit's feed limits (an
   infeasible speed is a :class:`~iehec_ocp.tuning.spec.TuningSpecError` naming the limit);
2. one robust gain set by adaptive refinement with its certificate
   (:func:`~iehec_ocp.tuning.robust.tune_envelope`), nominal and at every uncertainty corner;
3. with a ``[schedule]`` table, a gain schedule on speed and load certified between its nodes
   (:func:`~iehec_ocp.tuning.schedule_design.tune_schedule`);
4. the nonlinear verification (:func:`~iehec_ocp.tuning.envelope_verify.verify_envelope`) of the
   tuned gains, the schedule, the hand gains and the gain files of ``[verify] compare``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from iehec_ocp.analysis.frequency import loop_metrics
from iehec_ocp.control.gains import PIGains, load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.system import SystemModel
from iehec_ocp.tuning.certificate import Certificate
from iehec_ocp.tuning.envelope import EnvelopeError, make_envelope
from iehec_ocp.tuning.envelope_spec import refine_options
from iehec_ocp.tuning.envelope_verify import verify_envelope
from iehec_ocp.tuning.pi_design import PIDesign
from iehec_ocp.tuning.robust import EnvelopeProblem, certify, folds_of, tune_envelope
from iehec_ocp.tuning.run import TuningResult, run_tuning
from iehec_ocp.tuning.schedule_design import tune_schedule
from iehec_ocp.tuning.spec import TuningSpec, TuningSpecError, check_spec_model
from iehec_ocp.tuning.uncertainty import make_uncertainty

__all__ = ["run_spec", "envelope_problem", "run_envelope_tuning", "binding_corners"]


def run_spec(spec: TuningSpec, *, verify: bool = True, progress: bool = True) -> TuningResult:
    """Run a tuning spec: over the envelope with an ``[envelope]`` table, else over its grid.

    Parameters
    ----------
    spec : TuningSpec
        The tuning spec.
    verify : bool
        Verify the gains on the nonlinear model.
    progress : bool
        Print progress lines.

    Returns
    -------
    TuningResult
        Gains, plants and metrics; with an envelope the certificates, schedule and verification.
    """
    if spec.envelope is not None:
        return run_envelope_tuning(spec, verify=verify, progress=progress)
    return run_tuning(spec, verify=verify, progress=progress)


def envelope_problem(spec: TuningSpec, system: SystemModel) -> EnvelopeProblem:
    """The envelope, uncertainty and bounds of a spec on its model.

    Parameters
    ----------
    spec : TuningSpec
        A spec with an ``[envelope]`` table.
    system : SystemModel
        Its model.

    Returns
    -------
    EnvelopeProblem
        The problem (no plants evaluated yet).

    Raises
    ------
    TuningSpecError
        When the envelope contains speeds the circuit cannot feed (naming each case and its limit),
        or an uncertainty group the model lacks.
    """
    e = spec.envelope
    try:
        env = make_envelope(system, cylinders=spec.cylinders, directions=spec.directions, speed_min=e.speed_min,
                            speed_max=e.speed_max, positions=e.positions, masses=e.masses,
                            held_positions=e.held_positions, feed_margin=e.feed_margin, speed_cap=e.speed_cap,
                            fold_margin=e.fold_margin)
    except EnvelopeError as exc:
        raise TuningSpecError(str(exc), path=spec.source, key="[envelope] speed_max", value=e.speed_max) from None
    unc = None
    if spec.uncertainty is not None:
        try:
            unc = make_uncertainty(system, spec.uncertainty.factors)
        except ValueError as exc:
            raise TuningSpecError(str(exc), path=spec.source, key="[uncertainty] factors") from None
    return EnvelopeProblem(system, env, unc, spec.Ms_max,
                           spec.uncertainty.Ms_max if spec.uncertainty is not None else spec.Ms_max)


def binding_corners(cert: Certificate) -> list[tuple[float, ...]]:
    """The uncertainty corners that bound a single gain set: in its design grid, or within 0.02 of the bound.

    Parameters
    ----------
    cert : Certificate
        The single gain set's certificate.

    Returns
    -------
    list of tuple
        The corners' factor tuples, sorted (the schedule's nodes start with their plants).
    """
    return sorted({p.corner for p in cert.design if p.corner} | {c.corner for c in cert.corners
                                                                 if c.value > c.bound - 0.02})


def _verification(spec: TuningSpec, result: TuningResult, problem: EnvelopeProblem, hand: PIGains,
                  progress: bool) -> None:
    """Nonlinear verification of the tuned gains, the schedule and the comparison gains (in place)."""
    cert = result.certificate
    sets = {"hand": hand, **{label: load_gains(path) for label, path in spec.compare},
            "envelope": result.design.gains}
    if result.gain_schedule is not None:
        sets["schedule"] = result.gain_schedule
    points = [c.point for c in cert.cases if c.point is not None]
    params = {}
    if cert.corners and cert.worst_corner.point is not None:
        points.append(cert.worst_corner.point)
        params[cert.worst_corner.point] = problem.uncertainty.overrides(cert.worst_corner.corner)
    ver = verify_envelope(problem.system, sets, points, params, step=spec.step, step_duration=spec.step_duration,
                          cycle_duration=spec.cycle_duration, envelope=problem.envelope, progress=progress)
    options = dataclasses.replace(refine_options(spec.refine, spec.envelope.grid), final_factor=1)
    for label, g in sets.items():  # the same worst-case search (and band edges) for the gains not tuned here
        if label not in ("envelope", "schedule"):
            ver.certificates[label] = certify(problem, g, options, folds=folds_of(cert), refresh=False)
    result.verification = ver
    result.steps = ver.steps["envelope"]
    c_t, c_h = ver.cycles["envelope"], ver.cycles["hand"]
    result.cycle = {"iae_tuned": c_t["thesis_iae"], "iae_hand": c_h["thesis_iae"],
                    "growth_tuned": c_t["thesis_growth"], "growth_hand": c_h["thesis_growth"]}


def run_envelope_tuning(spec: TuningSpec, *, verify: bool = True, progress: bool = True) -> TuningResult:
    """Tune over the envelope, certify, optionally schedule, and verify (module docstring).

    Parameters
    ----------
    spec : TuningSpec
        A spec with an ``[envelope]`` table.
    verify : bool
        Verify the gains on the nonlinear model.
    progress : bool
        Print progress lines.

    Returns
    -------
    TuningResult
        ``design`` the certified gains (feed-forward and tracking time of the hand gains);
        ``points`` / ``plants`` / ``metrics`` the final design grid with python-control's loop metrics;
        ``certificate``, ``gain_schedule``, ``schedule_certificate``, ``verification``.
    """
    if not Path(spec.model).is_file():
        raise TuningSpecError("no such file", path=spec.source, key="[tuning] model", value=str(spec.model),
                              allowed="a model file, relative to the spec file")
    system = load_model(spec.model).system
    check_spec_model(dataclasses.replace(spec, masses=spec.envelope.masses), system, "[envelope] masses")
    problem = envelope_problem(spec, system)
    if progress:
        print(problem.envelope.describe(), flush=True)
        if problem.uncertainty is not None:
            print(problem.uncertainty.describe(), flush=True)
    options = refine_options(spec.refine, spec.envelope.grid)
    design, cert = tune_envelope(problem, options, progress=progress)
    hand = load_gains(spec.hand_gains) if spec.hand_gains else PIGains(1000.0, 10000.0)
    gains = dataclasses.replace(design.gains, feedforward=hand.feedforward, tracking_time=hand.tracking_time,
                                source=f"tuned over the envelope: {design.method}")
    cert.gains = gains
    sched = sched_cert = None
    if spec.schedule is not None:
        if progress:
            print(f"  gain schedule: {spec.schedule.grid}", flush=True)
        sched, sched_cert = tune_schedule(problem, gains, options, spec.schedule.grid, corners=binding_corners(cert),
                                          folds=folds_of(cert), progress=progress)
    points = problem.usable(cert.design)
    plants = [problem.response(p).plant for p in points]
    metrics = [loop_metrics(G, gains) for G in plants]
    result = TuningResult(spec, PIDesign(gains, design.method, None, tuple(metrics), design.info), points,
                          plants, [], metrics, {}, certificate=cert, gain_schedule=sched,
                          schedule_certificate=sched_cert)
    if verify:
        t0 = time.perf_counter()
        _verification(spec, result, problem, hand, progress)
        if progress:
            print(f"  verification: {time.perf_counter() - t0:.1f} s", flush=True)
    return result
