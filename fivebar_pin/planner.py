"""Plan a switch end to end: transcribe, guess, solve, verify, evaluate, package a result.

This is the library's one-call entry point (the CLI's ``switch`` is a thin wrapper):

    result = plan_switch(problem, TranscriptionSettings(N=100, Nc=4))
    result.save("out/example1")

Convergence strategy (documented in docs/results.md): IPOPT with the exact Hessian from the
requested guess. If that fails, a coarse-to-fine continuation: the same problem on a mesh
of N/5 elements (cheaper, wider basin), its solution resampled as the guess on the full
mesh, where IPOPT's barrier parameter starts at ``FINE_MU_INIT`` (the resampled solution is
near the optimum: from IPOPT's default mu = 0.1 the first iterations push it back into the
interior). A solve that still fails is returned with ``status`` and ``accepted = False`` and its
last iterate, never silently as a success; ``errors.SolveError`` is raised
only by callers that ask for it (``raise_on_failure``). ``accepted`` is decided in one place,
``result.acceptance`` (solver success AND every check), never here.

An interrupt (Ctrl-C, SIGTERM) is never a failure to retry: it raises
``errors.Interrupted`` out of :func:`plan_switch` at once. A time limit
(``time_limit_s``) bounds the whole call: each IPOPT run gets what is left of it, and no
retry starts once it is spent.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, replace
from typing import Callable

import numpy as np

from .dynamics import SymbolicDynamics
from .checks import check_flag, check_instance, check_integer, check_number, describe_value
from .errors import FivebarPinError, ProblemError, SolveError
from .fingerprint import mechanism_fingerprint
from .evaluate import crossings, joule_energy, torque_metrics, work_between
from .ocp.collocation import knot_values
from .modes import mode_kinematics
from .ocp.guess import Guess, automatic_guess, case_two_guess, warm_start_guess
from .ocp.guess_taskspace import taskspace_guess
from .ocp.problem import SwitchProblem
from .ocp.solve import SolveOutcome, SolverOptions, objective_scale, solve_nlp, uses_fast_step
from .ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from .result import TrajectoryResult
from .verify import Verifier
from .errors import AssemblyError


GUESS_NAMES = ("auto", "linear", "taskspace")
WARM_MU_INIT = 1e-6  # IPOPT's initial barrier parameter for an exact warm start
# IPOPT's initial barrier parameter for the fine stage of coarse-to-fine (the coarse solution
# resampled: near, not at, the fine optimum). Fine-stage iterations measured for mu_init 0.1
# (IPOPT's default) / 1e-4 / 1e-6, the same optimum each time: five-bar Example 2 (N = 100)
# 121 / 41 / 57; 3-RRR at N = 50 mounted horizontally, two elbows 91 / 27 / 27, one elbow
# 39 / 25 / 24; the 3-RRR with in-plane gravity (one elbow, an optimum on the projection-jump
# bound) 120 / 153 / 286.
FINE_MU_INIT = 1e-4


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def knot_torques(nlp: CollocationNLP, tau_points: np.ndarray) -> np.ndarray:
    """(N+1, m) torques at the knots: each element's torque polynomial (Lagrange through its
    collocation torques) evaluated at the element's end, and the first one's at t = 0."""
    return knot_values(nlp.colloc.tau, tau_points)


def package_result(nlp: CollocationNLP, outcome: SolveOutcome, guess: Guess,
                   time_build_s: float, time_guess_s: float, verifier: Verifier | None = None,
                   ) -> TrajectoryResult:
    """Arrays, verification and evaluation of a solve, as a :class:`TrajectoryResult`."""
    prob, s, lay = nlp.problem, nlp.settings, nlp.layout
    mech = prob.mechanism
    parts = lay.unpack(outcome.w)
    h_sol, t_knots, t_points = nlp.mesh(outcome.w)  # T / N when the horizon is free
    n = lay.n
    tau_knots = knot_torques(nlp, parts["tau"])
    guess_parts = lay.unpack(guess.w)
    x_tilde = nlp.x_tilde(outcome.w)
    arrays = {
        "t": t_knots, "q": parts["x"][:, :n], "v": parts["x"][:, n:], "tau": tau_knots,
        "t_points": t_points, "X_points": parts["X"], "a_points": parts["a"],
        "tau_points": parts["tau"], "lam_points": parts["lam"], "mu": parts["mu"],
        "x_tilde": x_tilde, "w": outcome.w, "lam_g": outcome.lam_g,
        **({} if outcome.lam_x is None else {"lam_x": outcome.lam_x}),  # replan's warm start
        "guess_q": guess_parts["x"][:, :n], "guess_tau": knot_torques(nlp, guess_parts["tau"]),
    }
    if "Xp" in parts:  # projected collocation states: the dynamics hold there
        arrays.update(X_points=parts["Xp"], X_points_unprojected=parts["X"], nu=parts["nu"])
    modes = mode_kinematics(mech)
    arrays.update(modes.result_arrays(arrays["q"]))
    verifier = verifier or Verifier(nlp.dynamics, nlp.colloc.tau, nlp.colloc.w)
    w_if = work_between(nlp.dynamics, prob.x_start, prob.x_goal)
    joule = joule_energy(parts["tau"], h_sol, nlp.colloc.w, prob.joule_coefficient)
    check = verifier.verify(arrays["t"], arrays["q"], arrays["v"], tau_knots, arrays["X_points"],
                            parts["tau"], x_tilde, check_jump=nlp.transcription.checks_jump,
                            a_points=parts["a"], lam_points=parts["lam"])
    guess_joule = joule_energy(guess_parts["tau"], nlp.h, nlp.colloc.w, prob.joule_coefficient)
    times = np.concatenate([t_knots, t_points.ravel()])
    qs = np.vstack([parts["x"][:, :n], parts["X"][:, :, :n].reshape(-1, n)])
    if mech.n_actuated == mech.nv - mech.n_constraints:  # J_p square: modes are defined
        measures = modes.crossing_values(qs)
    else:
        measures = {}
    solved = outcome.success
    warnings = []
    # every transcription that bounds a jump between elements (projection, local coordinates)
    if nlp.transcription.jump_groups and check.max_projection_jump > 0.99 * s.jump_bound:
        jump_name = "projection jump" if s.method is Method.PROJECTION else "jump"
        jump = check.max_projection_jump
        if jump <= s.jump_bound * (1 + 1e-6):  # at the bound: the mesh is the likely cause
            warnings.append(
                f"the {jump_name} reaches its bound {s.jump_bound:g}: the optimiser uses the "
                f"{jump_name} to leave the dynamics; refine the mesh (N = {s.N}) and compare "
                f"(re-simulation error {check.resim_max_error_q:.3g} rad)")
        else:  # beyond it: IPOPT stopped before it met its constraints
            warnings.append(
                f"the {jump_name} exceeds its bound {s.jump_bound:g} (largest {jump:.3g}): "
                f"the solve stopped ({outcome.status}) before it met its constraints")
    if outcome.fast_step_retry is not None:
        warnings.append(f"IPOPT without KKT refinement (fast step) ended in "
                        f"{outcome.fast_step_retry}; solved again with refinement on "
                        f"({outcome.iterations} iterations in all)")
    own = nlp.solution_report(outcome.w)  # limits (and their rejections), objective terms
    warnings += own.pop("warnings")
    summary = {
        "mechanism": mech.name,
        "mechanism_sha256": mechanism_fingerprint(mech),
        "urdf": mech.source.path if mech.source else None,
        "joint_names": list(mech.joint_names),
        "actuated_joints": list(mech.actuated_joints),
        "status": outcome.status,
        "fast_step_retry": outcome.fast_step_retry,
        "solved": solved,
        "warnings": warnings,
        "iterations": outcome.iterations,
        "time_build_s": time_build_s,
        "time_guess_s": time_guess_s,
        "time_solve_s": outcome.time_solve_s,
        "time_per_iteration_s": outcome.time_solve_s / max(outcome.iterations, 1),
        "joule_energy_J": joule,
        "guess_joule_energy_J": guess_joule,
        "W_IF_J": w_if,
        "joule_over_W_IF": joule / w_if if w_if else None,
        "guess_joule_over_W_IF": guess_joule / w_if if w_if else None,
        **torque_metrics(tau_knots, parts["tau"]),
        "guess_rms_torque_Nm": torque_metrics(arrays["guess_tau"])["rms_torque_Nm"],
        **check.as_dict(),
        "crossings_s": crossings(times, measures),
        "guess": {"case": guess.case, "arc_gamma_deg": (None if guess.arc_gamma_rad is None
                                                         else float(np.rad2deg(guess.arc_gamma_rad))),
                  "arc_family": [_family_entry(c) for c in guess.family]},
        "settings": {"method": s.method.value, "N": s.N, "Nc": s.Nc, "scheme": s.scheme.value,
                     "jump_bound": s.jump_bound, "length_scale": s.length_scale,
                     "project_points": s.project_points, **s.gains(),
                     "T_s": prob.horizon, "joule_coefficient": prob.joule_coefficient,
                     "torque_bound": prob.torque_bound, "velocity_bound": prob.velocity_bound},
        "x_start": prob.x_start.tolist(), "x_goal": prob.x_goal.tolist(),
        "labels": dict(prob.labels),
        **own,
    }
    return TrajectoryResult(arrays, summary)


def _family_entry(candidate) -> dict:
    """One member of a guess family (a Case I arc or a task-space path) for the summary."""
    entry = {"assembled": candidate.assembled, "objective_J": candidate.objective_J,
             "reason": candidate.reason}
    if hasattr(candidate, "gamma_rad"):
        return {"gamma_deg": float(np.rad2deg(candidate.gamma_rad)), **entry}
    return {"path": candidate.label, **entry}


def _default_guess(nlp: CollocationNLP, quiet: bool) -> Guess:
    """The "auto" guess: the mode kinematics say which family fits (task-space paths for a
    mechanism with legs, else the paper's Case I / II); a task-space family that cannot
    serve (e.g. an assembly-mode change) falls back to Case I / II."""
    modes = mode_kinematics(nlp.problem.mechanism)
    if modes.default_guess == "taskspace":
        try:
            return taskspace_guess(nlp, modes)
        except AssemblyError as exc:
            _log(f"task-space guess: {exc}; Case I / II instead", quiet)
    return automatic_guess(nlp)


def _same_path(guess: Guess) -> Callable:
    """nlp -> the task-space family member that ``guess`` was (rebuilt on nlp's grid)."""
    chosen = min((c for c in guess.family if c.assembled), key=lambda c: c.objective_J)
    return lambda nlp: taskspace_guess(nlp, only=chosen.label)


def _check_guess(g, nlp: CollocationNLP, given) -> None:
    """ProblemError unless ``g`` (the Guess given, or what a guess callable returned) is a
    Guess of real numbers on ``nlp``'s grid (its decision vector has nw entries)."""
    prefix = "guess: "
    if callable(given) and not isinstance(given, (str, Guess, TrajectoryResult)):
        prefix = (f"guess: the callable {getattr(given, '__name__', type(given).__name__)!r} "
                  "returned ")
    if not isinstance(g, Guess):
        raise ProblemError(f"{prefix}{describe_value(g)}, not a Guess")
    w = np.asarray(g.w)
    if w.shape != (nlp.layout.nw,) or w.dtype.kind not in "iuf":
        raise ProblemError(f"{prefix}a Guess whose w is {describe_value(w)}, but this NLP "
                           f"(N = {nlp.settings.N}, Nc = {nlp.settings.Nc}) has "
                           f"{nlp.layout.nw} real decision variables (build the guess for this "
                           "grid, or pass a TrajectoryResult to resample it)")


class _Deadline:
    """What is left of a time limit [s] (None: no limit), as IPOPT's max_wall_time."""

    def __init__(self, limit_s: float | None):
        self.limit_s = limit_s
        self._end = None if limit_s is None else time.perf_counter() + limit_s

    def remaining(self) -> float | None:
        return None if self._end is None else self._end - time.perf_counter()

    def spent(self) -> bool:
        left = self.remaining()
        return left is not None and left <= 0.0

    def options(self, opts: SolverOptions) -> SolverOptions:
        left = self.remaining()
        return opts if left is None else replace(opts, max_wall_time=max(left, 1e-3))


def _coarse_then_fine(problem: SwitchProblem, nlp: CollocationNLP, n_coarse: int, guess,
                      options: SolverOptions, opts: SolverOptions, quiet: bool,
                      deadline: _Deadline):
    """Solve on ``n_coarse`` elements, then on ``nlp``'s mesh warm-started from that solution.

    Returns the fine outcome (iterations and solve time summed over both stages) and the
    coarse summary, or (None, summary-or-None) when the coarse stage fails.
    """
    settings = replace(nlp.settings, N=n_coarse)
    _log(f"coarse mesh first: N = {n_coarse}, then N = {nlp.settings.N}", quiet)
    # The coarse stage keeps IPOPT's KKT refinement (SolverOptions.fast_step off): its
    # systems are a tenth of the fine ones, so the shortcut would save next to nothing,
    # while its iterates decide which local optimum the fine stage refines (Example 2 from
    # Case II: 0.1126 J with refinement, 0.1322 J without; docs/performance.md).
    try:
        coarse = plan_switch(problem, settings, guess, replace(options, fast_step=False),
                             continuation=False,
                             coarse_to_fine=None, quiet=quiet, time_limit_s=deadline.remaining())
    except FivebarPinError as exc:  # e.g. no Case I arc assembles on the coarse grid
        _log(f"coarse mesh abandoned: {exc}", quiet)
        return None, None
    if not coarse.summary["solved"] or deadline.spent():
        return None, coarse.summary
    if "mu_init" not in opts.extra:  # near the fine optimum: a small barrier (FINE_MU_INIT)
        opts = replace(opts, extra={**opts.extra, "mu_init": FINE_MU_INIT})
    fine = solve_nlp(nlp, warm_start_guess(nlp, coarse).w, deadline.options(opts))
    fine = replace(fine, time_solve_s=fine.time_solve_s + coarse.summary["time_solve_s"],
                   iterations=fine.iterations + coarse.summary["iterations"])
    _log(f"IPOPT (fine, from the coarse solution): {fine.status}, {fine.iterations} iterations "
         "in all", quiet)
    return fine, coarse.summary


def plan_switch(problem: SwitchProblem, settings: TranscriptionSettings | None = None,
                guess: Guess | TrajectoryResult | str | Callable = "auto",
                options: SolverOptions | None = None, continuation: bool = True,
                quiet: bool = False, raise_on_failure: bool = False,
                coarse_to_fine: str | int | None = "auto",
                time_limit_s: float | None = None) -> TrajectoryResult:
    """Transcribe, guess, solve, verify and evaluate a switch.

    Args:
        problem: what to solve.
        settings: mesh and method (default: TranscriptionSettings(), the paper's N = 100,
            Nc = 4, Radau, projection).
        guess: "auto" (the mode kinematics choose: task-space paths through the legs'
            singular configurations for a mechanism with legs, see
            :mod:`.ocp.guess_taskspace`; otherwise, and for the paper's five-bar, Case I arcs
            if start and goal share an input mode, else Case II), "taskspace", "linear"
            (Case II), a :class:`Guess` on this grid, a callable nlp -> Guess, or a saved
            result (warm start).
        options: IPOPT settings (default: SolverOptions()).
        continuation: on failure, retry from a solution on a 5x coarser mesh.
        quiet: no progress on stderr.
        raise_on_failure: raise SolveError (with ``.result``) instead of returning a failed
            result.
        coarse_to_fine: "auto": a Case II guess (which is not a trajectory: zero velocity and
            torque) on N >= 40 elements is first solved on N/10 elements, and that solution
            warm-starts the full mesh; a task-space guess on N >= 30 elements likewise on
            N/5 (at least 8; on the 3-RRR the coarse mesh finds the lower of two local minima
            the direct solve can end in); an int within 1..N-1: that coarse N, for any guess;
            None: never.
            The fine stage starts IPOPT's barrier at ``FINE_MU_INIT`` unless
            ``options.extra`` sets ``mu_init``.
        time_limit_s: wall-clock limit [s] of the whole call (None: none); checked against
            the NLP's size estimate before it is built (ProblemError if even its first
            iterations would not fit), then given to IPOPT as max_wall_time.

    Raises:
        ProblemError: an argument of the wrong type or range (naming it), an unknown guess
            name, a guess not on this grid, a bad time limit, an NLP that will not fit.
        Interrupted: SIGINT / SIGTERM during the solve (nothing is retried).
    """
    check_instance("problem", problem, SwitchProblem)
    check_instance("settings", settings, TranscriptionSettings, optional=True)
    check_instance("options", options, SolverOptions, optional=True)
    settings = settings or TranscriptionSettings()
    options = options or SolverOptions()
    for name, flag in (("continuation", continuation), ("quiet", quiet),
                       ("raise_on_failure", raise_on_failure)):
        check_flag(name, flag)
    if not (coarse_to_fine is None or (isinstance(coarse_to_fine, str)
                                       and coarse_to_fine == "auto")):
        coarse_to_fine = check_integer(
            "coarse_to_fine", coarse_to_fine, 1, settings.N - 1,
            what=f"'auto', None or a coarse number of elements within 1..N-1 = "
                 f"1..{settings.N - 1} (N = {settings.N})")
    time_limit_s = check_number("time_limit_s", time_limit_s, "positive", optional=True,
                                what="a positive number of seconds")
    if isinstance(guess, str) and guess not in GUESS_NAMES:
        raise ProblemError(f"guess {guess!r} is not one of {', '.join(GUESS_NAMES)} (or a "
                           "Guess, a callable nlp -> Guess, or a TrajectoryResult)")
    if not (isinstance(guess, (str, Guess, TrajectoryResult)) or callable(guess)):
        raise ProblemError(f"guess must be a name, a Guess, a callable or a TrajectoryResult, "
                           f"got {type(guess).__name__}")
    if isinstance(guess, TrajectoryResult):
        guess.check_mechanism(problem.mechanism)
    deadline = _Deadline(time_limit_s)
    dyn = SymbolicDynamics(problem.mechanism)
    t0 = time.perf_counter()
    nlp = CollocationNLP(problem, settings, dyn, time_limit_s=deadline.remaining(),
                         time_limit_given_s=time_limit_s)
    time_build = time.perf_counter() - t0
    _log(f"NLP: {nlp.layout.nw} variables, {nlp.ng} constraints, built in {time_build:.3f} s",
         quiet)
    t0 = time.perf_counter()
    if isinstance(guess, TrajectoryResult):
        g = warm_start_guess(nlp, guess)
    elif isinstance(guess, Guess):
        g = guess
    elif callable(guess):
        g = guess(nlp)
    elif guess == "linear":
        g = case_two_guess(nlp)
    elif guess == "taskspace":
        g = taskspace_guess(nlp)
    else:
        g = _default_guess(nlp, quiet)
    _check_guess(g, nlp, guess)
    time_guess = time.perf_counter() - t0
    _log(("guess: task-space path" if g.case == "task" else f"guess: Case {g.case}")
         + (f", arc of {np.rad2deg(g.arc_gamma_rad):.0f} deg"
                                   if g.arc_gamma_rad is not None else "")
         + (f", objective {g.objective_J:.4f} J" if g.objective_J else "")
         + f" ({time_guess:.2f} s)", quiet)
    opts = replace(options, progress=options.progress and not quiet)
    if g.case == "warm" and g.objective_J is not None and "mu_init" not in opts.extra:
        # a result's own decision vector on this grid: start IPOPT's barrier near its end
        # (joint-limit bounds would otherwise cost ~10 iterations to shrink mu from 0.1)
        opts = replace(opts, extra={**opts.extra, "mu_init": WARM_MU_INIT})
    if coarse_to_fine == "auto":
        n_coarse = max(settings.N // 10, 5) if g.case == "II" and settings.N >= 40 else None
        if g.case == "task" and settings.N >= 30:  # the coarse mesh picks the better basin
            n_coarse = max(settings.N // 5, 8)
    else:
        n_coarse = coarse_to_fine
    outcome, coarse_summary, strategy = None, None, "direct"
    if n_coarse:
        coarse_guess = "linear" if g.case == "II" else (
            "auto" if isinstance(guess, (Guess, TrajectoryResult)) or callable(guess) else guess)
        if g.case == "task":
            coarse_guess = _same_path(g)
        outcome, coarse_summary = _coarse_then_fine(problem, nlp, int(n_coarse), coarse_guess,
                                                    options, opts, quiet, deadline)
        strategy = f"coarse-to-fine (N = {n_coarse}, then {settings.N})"
    if (outcome is None or not outcome.success) and (outcome is None or not deadline.spent()):
        strategy = "direct"
        outcome = solve_nlp(nlp, g.w, deadline.options(opts))
        _log(f"IPOPT: {outcome.status} after {outcome.iterations} iterations, "
             f"{outcome.time_solve_s:.2f} s", quiet)
    if not outcome.success and continuation and settings.N >= 10 and not deadline.spent():
        retry, coarse_summary = _coarse_then_fine(
            problem, nlp, max(settings.N // 5, 2),
            "auto" if isinstance(guess, Guess) or callable(guess) else guess, options, opts,
            quiet, deadline)
        if retry is not None and retry.success:
            strategy = (f"direct failed ({outcome.status}, {outcome.iterations} iterations); "
                        f"coarse-to-fine (N = {max(settings.N // 5, 2)})")
            outcome = replace(retry, time_solve_s=retry.time_solve_s + outcome.time_solve_s,
                              iterations=retry.iterations + outcome.iterations)
    result = package_result(nlp, outcome, g, time_build, time_guess)
    result.summary["solver_options"] = {k: v for k, v in asdict(options).items()
                                        if k not in ("extra", "max_wall_time")}
    result.summary["solver_options"]["obj_scaling_factor"] = objective_scale(
        nlp, options.objective_scaling)
    # the step IPOPT took: the fast one only where the transcription allows it (solve_nlp)
    result.summary["solver_options"]["fast_step"] = uses_fast_step(nlp, options)
    result.summary["guess"]["strategy"] = strategy
    result.summary["time_limit_s"] = time_limit_s
    if deadline.spent() and not outcome.success:
        result.summary["warnings"].append(
            f"the time limit of {time_limit_s:g} s was reached; no further strategy was tried")
    if coarse_summary is not None and strategy != "direct":
        result.summary["guess"]["coarse"] = {
            k: coarse_summary[k] for k in ("status", "iterations", "time_solve_s",
                                           "joule_energy_J")}
        result.summary["guess"]["coarse"]["N"] = coarse_summary["settings"]["N"]
    if raise_on_failure and not result.summary["solved"]:
        raise SolveError(f"IPOPT failed: {outcome.status}", result=result)
    return result
