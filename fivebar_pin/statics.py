"""Static holding torques, energies and modes (paper Eq. 8 with x_dot = 0, Eq. 11).

Two reports: a mechanism's examples (the paper's five-bar at q_I and the q_F of Examples 1
and 2, from its mode kinematics), and a generic one for any mechanism assembled from given
actuated coordinates, with the working modes of its legs and the assembly mode
(modes/generic.py). Units: torques [N m] (or [N]
for prismatic joints), energies [J], Joule power (R/Kt^2) tau^T tau [W] with R/Kt^2 = 1.
"""

from __future__ import annotations

import numpy as np

from .assembly import Assembler, format_given, is_singular
from .dynamics import SymbolicDynamics
from .errors import AssemblyError, ModelError, ProblemError
from .checks import real_vector
from .mechanism import Mechanism, joint_vector
from .modes import mode_kinematics

SINGULAR_RCOND = 1e-8  # assembly.singularity_measure (scaled 1 / cond) below this: singular
SINGULAR_DET_RTOL = SINGULAR_RCOND  # the earlier name


def has_examples(mechanism: Mechanism) -> bool:
    """True when the mechanism's mode kinematics carry examples (the paper's five-bar)."""
    return mode_kinematics(mechanism).examples_statics_report is not None


def examples_statics_report(mechanism: Mechanism) -> dict:
    """The statics of the mechanism's examples (the paper's five-bar: q_I and the q_F of
    Examples 1 and 2, torques, Joule power, energy, modes; W_IF); ProblemError if it has
    none."""
    report = mode_kinematics(mechanism).examples_statics_report
    if report is None:
        raise ProblemError(f"{mechanism.name} has no examples: give --actuated-q")
    return report()


def _mode_report(mechanism: Mechanism, q: np.ndarray, end_effector: str | None,
                 own) -> dict:
    """Working modes per leg and the scale-invariant measures of the mode kinematics of the
    output frame (:func:`.modes.mode_kinematics`), and the assembly mode as `switch` reads
    ``--assembly-mode``: ``own``'s, the mechanism's own mode kinematics, whatever the frame
    (for the paper's five-bar its closed form, the paper's input mode); empty when there are
    no legs."""
    mk = own if end_effector in (None, own.end_effector) else mode_kinematics(mechanism,
                                                                              end_effector)
    if not mk.legs:
        return {}
    return {"legs": [{"name": leg.name, "joints": [mechanism.joint_names[i] for i in leg.joints],
                      "end": leg.end} for leg in mk.legs],
            "output_frame": mk.end_effector,
            "task_coordinates": mk.task_coordinates(q).tolist(),
            "task_labels": list(mk.task_labels),
            "leg_measures": mk.leg_measures(q).tolist(), "working_modes": list(mk.working_modes(q)),
            "input_measure": own.input_measure(q), "assembly_mode": own.assembly_mode(q)}


def generic_statics_report(mechanism: Mechanism, q_actuated=None, q_start=None,
                           end_effector: str | None = None) -> dict:
    """Assemble from actuated coordinates (default: those of the reference configuration),
    then holding torques, closure residual and singularity tests.

    Input singularity: the passive block J_p of the closure Jacobian is singular. Output
    singularity (with ``end_effector``, a Pinocchio frame, and as many actuators as planar
    output coordinates): the actuator-to-output Jacobian J_out = J_P,a - J_P,p J_p^-1 J_a is
    singular. Mode labels: ``input_mode`` is the assembly mode of :func:`.modes.mode_kinematics`
    (the sign of J_p's measure; for the paper's five-bar its closed form, the paper's input
    mode, which is -sign det J_p with the loop cut at F), ``output_mode`` the sign of
    det J_out; a label changes only across the corresponding singularity.
    """
    if end_effector is not None:  # every path checks the frame before it reports
        _check_frame(mechanism, end_effector)
    if getattr(mechanism, "passive", None) is not None and mechanism.passive.has_springs:
        return _with_limits(mechanism, _without_output_test(
            spring_statics_report(mechanism, q_actuated, q_start), end_effector,
            "for a mechanism with springs"))
    from .ocp.redundancy import is_redundant

    if is_redundant(mechanism):
        return _with_limits(mechanism, _without_output_test(
            redundant_statics_report(mechanism, q_actuated, q_start), end_effector,
            f"under redundant actuation, {mechanism.n_actuated} actuators for "
            f"{mechanism.nv - mechanism.n_constraints} degrees of freedom"))
    dyn = SymbolicDynamics(mechanism)
    asm = Assembler(dyn)
    q0 = _start_configuration(mechanism, q_start, mechanism.neutral())
    q_actuated = _actuated_values(mechanism, q_actuated, q0[asm.independent])
    jac = mechanism.closure_jacobian(q0)
    jp = jac[:, asm.passive]
    row_scale, col_scale = mechanism.closure_scales()
    singular_here = is_singular(jp, SINGULAR_RCOND, row_scale, col_scale[asm.passive])
    try:
        rep = asm.assemble(q_actuated, q0, what="--actuated-q")
    except AssemblyError as exc:
        if singular_here and np.allclose(q_actuated, q0[asm.independent]) and \
                np.max(np.abs(mechanism.closure_residual(q0)), initial=0) < 1e-12:
            rep = None  # assembled already, but singular: report it as such
        else:  # a ContinuationError says how far it got (its label is this target)
            raise AssemblyError(f"{mechanism.name}: cannot assemble at actuated coordinates "
                                f"{format_given(q_actuated)} (--actuated-q): "
                                f"{getattr(exc, 'detail', exc)}") from None
    q = q0 if rep is None else rep.q
    jp = mechanism.closure_jacobian(q)[:, asm.passive]
    singular = is_singular(jp, SINGULAR_RCOND, row_scale, col_scale[asm.passive])
    own = mode_kinematics(mechanism)  # the assembly mode does not depend on the output frame
    report = {
        "mechanism": mechanism.name, "joint_names": list(mechanism.joint_names),
        "actuated_joints": list(mechanism.actuated_joints), "q": q.tolist(),
        "closure_residual": float(np.linalg.norm(mechanism.closure_residual(q))),
        "det_passive_jacobian": float(np.linalg.det(jp)) if jp.size else 1.0,
        "input_singular": bool(singular),
        # the assembly mode as switch's --assembly-mode reads it (for the paper's five-bar
        # the paper's input mode, which is -sign det J_p with the loop cut at F)
        "input_mode": None if singular else own.assembly_mode(q),
    }
    if singular:
        report["tau"] = None
        report["note"] = ("input singularity: the passive joints are not determined by the "
                          "actuated ones here, holding torques are not unique")
    else:
        tau, lam = dyn.static_torques(q)
        report["tau"] = tau.tolist()
        report["lambda"] = lam.tolist()
        report["joule_power_W"] = float(tau @ tau)
    if end_effector is not None:
        report.update(_output_singularity(mechanism, q, asm, end_effector))
    report.update(_mode_report(mechanism, q, end_effector, own))
    return _with_limits(mechanism, report)


def _with_limits(mechanism: Mechanism, report: dict) -> dict:
    """``report`` with ``limit_violations``: the model file's position limits that its
    configuration ``q`` breaks and the effort limits that its holding torques ``tau`` exceed
    (:mod:`.ocp.limits`, the tolerance :func:`~.ocp.limits.outside_limits` of a planned
    trajectory), one sentence each; empty when none is broken. A report, not a refusal: the
    torques a pose needs are what sizes a motor."""
    from .ocp.limits import JointLimits, outside_limits

    limits = JointLimits.from_mechanism(mechanism)
    q = np.asarray(report["q"], float)
    out = [f"{m} (the model file's <limit> or range)" for m in
           limits.state_violations(np.r_[q, np.zeros_like(q)], "the configuration")]
    if report.get("tau") is not None:
        tau = np.asarray(report["tau"], float)
        # under redundant actuation these are the minimum-norm torques, one of many that hold
        kind = "minimum-norm holding torque" if report.get("minimum_norm") else "holding torque"
        for i in np.flatnonzero(outside_limits(tau, -limits.tau_max, limits.tau_max)):
            out.append(f"the {kind} of {limits.actuated_joints[i]}, {tau[i]:.6g}, is "
                       f"{abs(tau[i]) / limits.tau_max[i]:.3g} times its effort limit "
                       f"{limits.tau_max[i]:.6g} (the model file's)"
                       + ("; other torques that hold the mechanism may stay within it"
                          if report.get("minimum_norm") else ""))
    report["limit_violations"] = out
    return report


def _start_configuration(mechanism: Mechanism, q_start, default: np.ndarray) -> np.ndarray:
    """``q_start`` (--branch) as a finite (nv,) array [rad or m], or ``default``;
    ProblemError naming it otherwise (a wrong length or NaN had reached numpy and LAPACK on
    the spring and redundant paths)."""
    if q_start is None:
        return default
    q0 = joint_vector(q_start, mechanism.nv, "q_start (--branch)")
    if not np.all(np.isfinite(q0)):
        raise ProblemError(f"q_start (--branch) must be finite, got {q0.tolist()}")
    return q0


def _actuated_values(mechanism: Mechanism, q_actuated, default: np.ndarray) -> np.ndarray:
    """``q_actuated`` (--actuated-q) as a finite array of ``default``'s length, or
    ``default``; ProblemError naming it and the actuated joints otherwise."""
    if q_actuated is None:
        return default
    n, joints = len(default), ", ".join(mechanism.actuated_joints)
    values = real_vector(q_actuated, n, f"q_actuated (--actuated-q) must be numbers, one per "
                         f"actuated joint ({joints})",
                         wrong_size=lambda k: f"--actuated-q needs {n} values (joints "
                                              f"{joints}), got {k}")
    if not np.all(np.isfinite(values)):
        raise ProblemError(f"q_actuated (--actuated-q) must be finite, got {values.tolist()}")
    return values


def redundant_statics_report(mechanism: Mechanism, q_actuated=None, q_start=None) -> dict:
    """Statics under redundant actuation (m actuators > nv - nc degrees of freedom, e.g. the
    dual-Panda: 14 for 8): the configuration ``q_start`` (default the reference one) put on
    the closure manifold by minimum-norm Newton, then the MINIMUM-NORM holding torques
    (:func:`.ocp.redundancy.minimum_norm_statics`): every tau + t with B t in the
    range of J^T holds the mechanism too, so the report names them as such (``tau_kind``).

    Raises:
        ProblemError: ``q_actuated`` given (m actuated coordinates over-determine the
            configuration: give the configuration itself).
        AssemblyError: ``q_start`` does not converge onto the closure manifold.
    """
    from .ocp.redundancy import minimum_norm_statics

    nv, m, nc = mechanism.nv, mechanism.n_actuated, mechanism.n_constraints
    dof = nv - nc
    if q_actuated is not None:
        raise ProblemError(f"{mechanism.name}: {m} actuated coordinates for {dof} degrees of "
                           f"freedom over-determine the configuration; give it with --branch Q "
                           f"({nv} values, Pinocchio order) instead of --actuated-q")
    q0 = _start_configuration(mechanism, q_start, mechanism.reference_configuration())
    q, converged = mechanism.project_to_closure(q0)
    if not converged:
        raise AssemblyError(f"{mechanism.name}: the configuration {np.round(q0, 6).tolist()} "
                            f"does not converge onto the closure (residual "
                            f"{np.max(np.abs(mechanism.closure_residual(q))):.2e})")
    st = minimum_norm_statics(mechanism, q)
    tau = np.asarray(st["tau_Nm"], float)
    return {
        "mechanism": mechanism.name, "joint_names": list(mechanism.joint_names),
        "actuated_joints": list(mechanism.actuated_joints), "q": q.tolist(),
        "moved_to_closure_rad": float(np.max(np.abs(q - q0), initial=0.0)),
        "closure_residual": float(np.linalg.norm(mechanism.closure_residual(q))),
        "det_passive_jacobian": float("nan"), "input_singular": False, "input_mode": None,
        "tau": tau.tolist(), "lambda": np.asarray(st["lambda"], float).tolist(),
        "joule_power_W": float(tau @ tau),
        "tau_kind": "minimum-norm", "minimum_norm": True,
        "redundancy": {"actuators": m, "dof": dof, "extra_torques": st["redundancy"],
                       "method": st["method"],
                       "note": (f"redundant actuation: {m} actuators for {dof} degrees of "
                                f"freedom; these are the minimum-norm holding torques (any "
                                f"torques differing by an internal squeeze, "
                                f"{st['redundancy']} dimensions, hold it as well)")},
    }


def spring_statics_report(mechanism: Mechanism, q_actuated=None, q_start=None) -> dict:
    """Statics of a mechanism with springs (``assembly.static_equilibrium``):
    the actuated coordinates held (default: the reference configuration's), every other
    coordinate settles where springs, gravity, motors and closure forces balance. ``tau`` are
    the actuator commands (joint torque = gear * tau, ``joint_torque``); closure forces along
    redundant closure rows are indeterminate (the minimum-norm ones are reported), idle joints
    stay where they start."""
    from .assembly import static_equilibrium

    dyn = SymbolicDynamics(mechanism)
    q0 = _start_configuration(mechanism, q_start, mechanism.reference_configuration())
    q_act = _actuated_values(mechanism, q_actuated, q0[mechanism.actuated_indices()])
    rep = static_equilibrium(dyn, q_act, q0)
    jac = mechanism.closure_jacobian(rep.q)
    rank = int(np.linalg.matrix_rank(jac, tol=1e-9 * max(np.abs(jac).max(), 1e-300))) \
        if jac.size else 0
    tau = rep.tau
    return {
        "mechanism": mechanism.name, "joint_names": list(mechanism.joint_names),
        "actuated_joints": list(mechanism.actuated_joints), "q": rep.q.tolist(),
        "closure_residual": float(np.linalg.norm(mechanism.closure_residual(rep.q))),
        "det_passive_jacobian": float("nan"), "input_singular": False, "input_mode": None,
        "tau": tau.tolist(), "joint_torque": (tau * mechanism.gears).tolist(),
        "gears": mechanism.gears.tolist(), "lambda": rep.lam.tolist(),
        "joule_power_W": float(tau @ tau),
        "spring_equilibrium": {
            "residual": rep.residual, "iterations": rep.iterations,
            "settled_from_reference": {n: float(d) for n, d in zip(
                mechanism.joint_names, rep.q - q0, strict=True) if abs(d) > 1e-12},
            "closure_rows": int(jac.shape[0]), "closure_rank": rank,
            "idle_joints": [j.name for j in mechanism.idle_joints]},
    }


def _check_frame(mechanism: Mechanism, frame) -> None:
    """ProblemError unless ``frame`` is a str, ModelError unless the model has that frame
    (the CLI: exit 2, one line naming it)."""
    if not isinstance(frame, str):
        raise ProblemError(f"end_effector (--end-effector) must be a frame name (str), got "
                           f"{frame!r:.60}")
    model = mechanism.model
    if not model.existFrame(frame):
        raise ModelError(f"{mechanism.name}: no frame named \"{frame}\" "
                         f"(frames: {', '.join(f.name for f in model.frames)})")


def _without_output_test(report: dict, end_effector: str | None, why: str) -> dict:
    """A report whose path does not test output singularities: with ``end_effector`` (a
    frame :func:`_check_frame` accepted), say so (``output_singular`` None, ``output_note``)."""
    if end_effector is not None:
        report.update({"end_effector": end_effector, "output_singular": None,
                       "output_note": f"not evaluated {why}"})
    return report


def _output_singularity(mechanism: Mechanism, q, asm: Assembler, frame: str) -> dict:
    import pinocchio as pin

    model = mechanism.model
    _check_frame(mechanism, frame)
    data = model.createData()
    fid = model.getFrameId(frame)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jp_out = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    jac = mechanism.closure_jacobian(q)
    rows = mechanism.loops[0].directions.T if mechanism.loops else np.eye(3)
    jp_out = rows @ jp_out  # planar: in-plane output coordinates
    a, p = asm.independent, asm.passive
    if jp_out.shape[0] != len(a):
        return {"end_effector": frame, "output_singular": None,
                "output_note": (f"not evaluated: {len(a)} actuators but {jp_out.shape[0]} "
                                f"output coordinates, the frame's position along the "
                                f"loop's {jp_out.shape[0]} directions; the test needs as many "
                                f"as actuators")}
    j_out = jp_out[:, a] - jp_out[:, p] @ np.linalg.solve(jac[:, p], jac[:, a])
    singular = is_singular(j_out, SINGULAR_RCOND, None, mechanism.closure_scales()[1][a])
    det = float(np.linalg.det(j_out))
    return {"end_effector": frame, "det_output_jacobian": det, "output_singular": singular,
            "output_mode": None if singular else int(np.sign(det))}


def format_statics(report: dict) -> str:
    """Human-readable table of either report."""
    if "q_I" not in report:
        lines = [f"{report['mechanism']}: q = {np.round(report['q'], 6).tolist()} "
                 f"({', '.join(report['joint_names'])})",
                 f"closure residual {report['closure_residual']:.2e} m, det J_p = "
                 f"{report['det_passive_jacobian']:.4g}"
                 + ("  INPUT SINGULARITY" if report["input_singular"] else "")]
        if "spring_equilibrium" in report:  # springs: the passive joints settled
            eq = report["spring_equilibrium"]
            lines[1] = (f"closure residual {report['closure_residual']:.2e} m ({eq['closure_rows']} "
                        f"rows, rank {eq['closure_rank']}); spring equilibrium residual "
                        f"{eq['residual']:.1e} after {eq['iterations']} Newton steps; idle "
                        f"joints: {', '.join(eq['idle_joints']) or 'none'}")
            lines.append(f"joint torques gear*tau {np.round(report['joint_torque'], 5).tolist()}")
        if report.get("tau") is not None:
            kind = "minimum-norm holding torques" if report.get("minimum_norm") else \
                "holding torques"
            lines.append(f"{kind} {np.round(report['tau'], 5).tolist()} "
                         f"({', '.join(report['actuated_joints'])})")
        if isinstance(report.get("redundancy"), dict):
            lines[1] = (f"closure residual {report['closure_residual']:.2e} m (moved "
                        f"{report['moved_to_closure_rad']:.1e} rad onto the closure)")
            lines.append(report["redundancy"]["note"])
        if "output_singular" in report:
            note = report.get("output_note") if report["output_singular"] is None else None
            lines.append(f"output singular: {report['output_singular']}"
                         + (f" ({note})" if note else ""))
        if "working_modes" in report:
            lines.append("working modes " + ", ".join(
                f"{leg['name']} {s:+d} ({m:+.3f})" for leg, s, m in
                zip(report["legs"], report["working_modes"], report["leg_measures"],
                    strict=True))
                + f"; assembly mode {report['assembly_mode']:+d} "
                  f"({report['input_measure']:+.3f}); {report['output_frame']} at "
                  f"{np.round(report['task_coordinates'], 5).tolist()}")
        lines += [f"LIMIT: {v}" for v in report.get("limit_violations", ())]
        return "\n".join(lines)
    lines = [f"{'configuration':14s} {'q_paper [rad]':34s} {'moved [rad]':>11s} "
             f"{'tau [Nm]':>18s} {'P_J [W]':>8s} {'E [J]':>8s}  modes (input, output)"]
    for key in ("q_I", "example1_q_F", "example2_q_F"):
        r = report[key]
        lines.append(f"{key:14s} {str(np.round(r['q_paper'], 4).tolist()):34s} "
                     f"{r['projection_distance_rad']:11.2e} "
                     f"{str(np.round(r['tau_Nm'], 4).tolist()):>18s} {r['joule_power_W']:8.4f} "
                     f"{r['energy_J']:8.4f}  {r['input_mode']:+d}, {tuple(r['output_mode'])}")
    w = report["W_IF_J"]
    d = report["holding_power_drop_percent"]
    lines.append(f"W_IF: example 1 {w['example1']:.4f} J (paper 0.062), example 2 "
                 f"{w['example2']:.4f} J (paper 1.24)")
    lines.append("holding Joule power drop, example 1: " + (
        "none (no holding power at q_I)" if d["example1"] is None else f"{d['example1']:.1f} %")
        + " (paper 80 %)")
    if not report.get("paper_dynamics_match", True):  # the paper's figures are another model's
        diffs = report.get("paper_dynamics_differences") or []
        lines.append("not the paper's dynamics, so its figures are not comparable: "
                     + "; ".join(diffs[:3]) + (f" (+{len(diffs) - 3} more)" if len(diffs) > 3
                                               else ""))
    return "\n".join(lines)
