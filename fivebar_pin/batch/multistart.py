"""Multi-start: a portfolio of initial guesses solved in parallel, the least accepted wins.

``switch --starts K`` solves the first K starts of :func:`portfolio` on Dask
(:mod:`.engine`) and keeps the least Joule energy among the accepted results; the summary
lists every start's outcome (``multistart``). A start is data (:class:`Start`): a guess
family, a coarse mesh, IPOPT's objective scaling, and optionally another winding of the
goal (each revolute goal angle +-2 pi within its limits: the same pose reached with one
joint turning once more or less, :mod:`.winding`). Portfolios (the first K are used):

- start and goal in the same input mode (Case I): the least-objective arc ("auto"), the
  goal's actuated windings, the best arc of each sign, Case II coarse to fine (N/10),
  unscaled, task-space paths, perturbed Case II, the passive windings;
- otherwise (Case II): "auto" (Case II, coarse N/10), Case II with the objective unscaled,
  on N/20 and N/5 coarse meshes, the actuated windings, task-space paths, perturbed, the
  passive windings.

Measured (docs/results.md): Example 2's Case II guess, coarse N = 10, unscaled objective,
reaches the paper's 0.1126 J where the default (scaled) ends at 0.1322 J; Example 1's goal
with A0 one turn further (A0+2pi) costs 0.0029 J against 0.1601 J.

Each start is a pure task (:func:`solve_start`) keyed by the SHA-256 of its inputs (model
file and fingerprint, boundary states, the objective with its exact weights, mesh, guess,
every SolverOptions field); its record holds the result file's bytes, so a store
(``--store DIR``) lets a repeated run reuse every finished start. A failed start's record
is reused too (and counted in the ``multistart`` entry's ``failed_reused``) unless
``retry_failed``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from pathlib import Path

import numpy as np

from .engine import INTERNAL_ERROR, Engine, run_tasks, stderr_progress
from .store import TaskStore, finite_or_none, task_key
from .winding import choose_winding, goal_windings

DEFAULT_TIME_LIMIT_S = 60.0  # per start


@dataclass(frozen=True)
class ModelSpec:
    """How a worker rebuilds the mechanism: URDF+ path, actuated joints, gravity, and the
    fingerprint it must reproduce."""

    urdf: str
    actuated: tuple[str, ...]
    gravity: tuple[float, float, float]
    fingerprint: str
    gravity_reason: str | None = None  # the client's (the worker passes gravity explicitly)

    @classmethod
    def of(cls, mechanism) -> "ModelSpec":
        from ..fingerprint import mechanism_fingerprint

        if mechanism.source is None or not mechanism.source.path:
            raise ValueError(f"{mechanism.name}: not loaded from a file; a worker cannot "
                             "rebuild it")
        return cls(str(Path(mechanism.source.path).resolve()), tuple(mechanism.actuated_joints),
                   tuple(float(g) for g in mechanism.gravity), mechanism_fingerprint(mechanism),
                   getattr(mechanism, "gravity_reason", None))

    def load(self):
        from ..errors import ModelError
        from ..fingerprint import mechanism_fingerprint
        from ..mechanism import Mechanism

        mech = Mechanism.from_urdf(self.urdf, actuated=list(self.actuated),
                                   gravity=np.asarray(self.gravity))
        if mechanism_fingerprint(mech) != self.fingerprint:
            raise ModelError(f"{self.urdf}: the file on this worker is another mechanism than "
                             "the client's (fingerprints differ)")
        if self.gravity_reason is not None:
            mech.gravity_reason = self.gravity_reason
        return mech


@dataclass(frozen=True)
class ProblemSpec:
    """A :class:`~fivebar_pin.ocp.problem.SwitchProblem` as plain data."""

    x_start: tuple[float, ...]
    x_goal: tuple[float, ...]
    horizon: float
    joule_coefficient: float = 1.0
    torque_bound: float | None = None
    velocity_bound: float | None = None
    use_model_limits: bool = True
    labels_json: str = "{}"
    extra_json: str = "{}"  # newer SwitchProblem fields (objective text, horizon_bounds)

    @classmethod
    def of(cls, problem) -> "ProblemSpec":
        from ..result import json_default

        extra = {}
        if hasattr(problem, "objective"):
            extra["objective"] = str(problem.objective)
        if getattr(problem, "horizon_bounds", None) is not None:
            extra["horizon_bounds"] = list(problem.horizon_bounds)
        return cls(tuple(map(float, problem.x_start)), tuple(map(float, problem.x_goal)),
                   float(problem.horizon), float(problem.joule_coefficient),
                   problem.torque_bound, problem.velocity_bound,
                   bool(getattr(problem, "use_model_limits", True)),
                   json.dumps(problem.labels, sort_keys=True, default=json_default),
                   json.dumps(extra, sort_keys=True))

    def build(self, mechanism, x_goal=None):
        from ..ocp.problem import SwitchProblem

        kw = dict(json.loads(self.extra_json))
        if "horizon_bounds" in kw:
            kw["horizon_bounds"] = tuple(kw["horizon_bounds"])
        if not self.use_model_limits:
            kw["use_model_limits"] = False
        return SwitchProblem(mechanism, np.array(self.x_start),
                             np.array(self.x_goal if x_goal is None else x_goal), self.horizon,
                             self.joule_coefficient, self.torque_bound, self.velocity_bound,
                             labels=json.loads(self.labels_json), **kw)


@dataclass(frozen=True)
class Start:
    """One start of a portfolio.

    Attributes:
        label: unique within a portfolio, e.g. "case2-N10-unscaled" or "auto@A0+2pi".
        guess: "auto", "linear" (Case II), "arc+" / "arc-" (the best Case I arc of that
            sign), "taskspace", "perturbed" (Case II with a seeded smooth bump).
        coarse: coarse mesh N solved first (None: the planner's default for "auto", none
            otherwise).
        objective_scaling: IPOPT's objective scaling ("hessian" or None: unscaled).
        winding: label of the goal's winding ("" the goal as given, "A0+2pi", ...).
        goal_shift: (nv,) whole turns added to the goal [rad] (zeros: as given).
        seed: of the perturbation.
    """

    label: str
    guess: str = "auto"
    coarse: int | None = None
    objective_scaling: str | None = "hessian"
    winding: str = ""
    goal_shift: tuple[float, ...] = ()
    seed: int = 0


@dataclass(frozen=True)
class StartTask:
    """Everything :func:`solve_start` needs (its key is the hash of all of it).

    ``options``: the caller's :class:`~fivebar_pin.ocp.solve.SolverOptions` as plain data
    (:func:`options_dict`: every field but ``progress`` and ``objective_scaling``, which
    each start sets itself), so every option reaches the start's solve and the store key.
    """

    model: ModelSpec
    problem: ProblemSpec
    settings: dict
    start: Start
    options: dict = field(default_factory=lambda: options_dict(None))
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    version: int = field(default=2)  # bump when solve_start's meaning changes

    def key(self) -> str:
        return task_key(self)


_PER_START = ("progress", "objective_scaling")  # SolverOptions fields a start sets itself


def options_dict(options) -> dict:
    """SolverOptions (None: the default) -> plain data of every field but ``progress`` and
    ``objective_scaling`` (:class:`StartTask`)."""
    from ..ocp.solve import SolverOptions

    options = SolverOptions() if options is None else options
    return {f.name: getattr(options, f.name) for f in fields(options)
            if f.name not in _PER_START} | {"extra": dict(options.extra)}


def start_options(task: "StartTask"):
    """The SolverOptions a start solves with: the task's options, no progress output, the
    start's objective scaling."""
    from ..ocp.solve import SolverOptions

    return SolverOptions(**task.options, progress=False,
                         objective_scaling=task.start.objective_scaling)


def _settings_dict(settings) -> dict:
    """TranscriptionSettings -> plain data (enums by value), every field."""
    return {f.name: (v.value if isinstance(v, Enum) else v)
            for f in fields(settings) for v in [getattr(settings, f.name)]}


def _settings(d: dict):
    """Inverse of :func:`_settings_dict` (enum fields from their defaults' types)."""
    from ..ocp.transcription import TranscriptionSettings

    defaults = TranscriptionSettings()
    kw = {}
    for name, value in d.items():
        default = getattr(defaults, name)
        kw[name] = type(default)(value) if isinstance(default, Enum) else value
    return TranscriptionSettings(**kw)


# ---------------------------------------------------------------------- the portfolio
def portfolio(problem, k: int, N: int = 100, same_input_mode: bool | None = None,
              ) -> list[Start]:
    """The first ``k`` starts for ``problem`` on a fine mesh of ``N`` elements (see the
    module docstring for the order; coarse meshes are N/10, N/20 and N/5, at least 3)."""
    from ..assembly import Assembler
    from ..dynamics import SymbolicDynamics

    n = problem.mechanism.nv
    if same_input_mode is None:
        asm = Assembler(SymbolicDynamics(problem.mechanism))
        same_input_mode = bool(np.sign(asm.input_mode_measure(problem.x_start[:n]))
                               == np.sign(asm.input_mode_measure(problem.x_goal[:n])))
    act = set(problem.mechanism.actuated_indices().tolist())
    names = problem.mechanism.joint_names
    windings = goal_windings(problem)
    actuated_w = [w for w in windings if names.index(w[0][:-4]) in act]
    passive_w = [w for w in windings if names.index(w[0][:-4]) not in act]

    def wound(label, q):
        return Start(f"auto@{label}", "auto", winding=label,
                     goal_shift=tuple(map(float, q - problem.x_goal[:n])))

    c = max(N // 10, 5)
    two = [Start(f"case2-N{c}-unscaled", "linear", c, None),
           Start(f"case2-N{max(c // 2, 3)}", "linear", max(c // 2, 3)),
           Start(f"case2-N{2 * c}", "linear", 2 * c)]
    if same_input_mode:
        starts = [Start("auto"), *[wound(*w) for w in actuated_w],
                  Start("arc+", "arc+"), Start("arc-", "arc-"),
                  Start(f"case2-N{c}", "linear", c), two[0], Start("taskspace", "taskspace"),
                  Start("perturbed-1", "perturbed", c, seed=1),
                  *[wound(*w) for w in passive_w], *two[1:]]
    else:
        starts = [Start("auto"), *two, *[wound(*w) for w in actuated_w],
                  Start("taskspace", "taskspace"), Start("perturbed-1", "perturbed", c, seed=1),
                  Start(f"case2-N{max(c // 2, 3)}-unscaled", "linear", max(c // 2, 3), None),
                  *[wound(*w) for w in passive_w]]
    return starts[:k]


# ---------------------------------------------------------------------- one start (worker)
def _signed_arcs(sign: int):
    from ..ocp.guess import DEFAULT_ARC_ANGLES, case_one_guess

    angles = DEFAULT_ARC_ANGLES[np.sign(DEFAULT_ARC_ANGLES) == sign]
    return lambda nlp: case_one_guess(nlp, arc_angles=angles)


def _perturbed(seed: int):
    """Case II with a smooth bump sin(pi t/T) d, d ~ N(0, 0.3 rad) per joint (seeded)."""
    from ..ocp.guess import Guess, case_two_guess

    def make(nlp):
        base = case_two_guess(nlp)
        lay = nlp.layout
        parts = lay.unpack(base.w)
        d = np.random.default_rng(seed).normal(0.0, 0.3, lay.n)
        bump = lambda t: np.sin(np.pi * np.asarray(t) / nlp.problem.horizon)[..., None] * d
        x, X = parts["x"].copy(), parts["X"].copy()
        x[1:-1, :lay.n] += bump(nlp.times_knots[1:-1])
        X[..., :lay.n] += bump(nlp.times_points)
        w = lay.pack(x, X, parts["a"], parts["tau"], parts["lam"], parts["mu"])
        return Guess(w, "II-perturbed", 0.0)
    return make


def solve_start(task: StartTask) -> dict:
    """Solve one start (pure: everything comes from ``task``; nothing global is kept).

    Returns a record: label, status, accepted, joule_energy_J, iterations, time_s, winding,
    reason (why it failed or was rejected) and ``result_npz`` (the result file's bytes,
    b"" if there is none).
    """
    from ..errors import AssemblyError, FivebarPinError
    from ..planner import plan_switch

    t0 = time.perf_counter()
    start = task.start
    record = {"label": start.label, "guess": start.guess, "winding": start.winding,
              "coarse": start.coarse, "objective_scaling": start.objective_scaling}
    try:
        mech = task.model.load()
        n = mech.nv
        x_goal = None
        if start.goal_shift:
            x_goal = np.array(task.problem.x_goal)
            x_goal[:n] += np.asarray(start.goal_shift)
        problem = task.problem.build(mech, x_goal)
        settings = _settings(task.settings)
        options = start_options(task)
        kw = dict(options=options, quiet=True, time_limit_s=task.time_limit_s)
        if start.guess in ("arc+", "arc-"):
            result = plan_switch(problem, settings, _signed_arcs(1 if start.guess == "arc+"
                                                                 else -1),
                                 coarse_to_fine=None, **kw)
        elif start.guess == "perturbed":
            coarse = plan_switch(problem, replace(settings, N=start.coarse),
                                 _perturbed(start.seed), coarse_to_fine=None, continuation=False,
                                 **kw)
            result = plan_switch(problem, settings, coarse, coarse_to_fine=None, **kw)
        else:
            # a "coarse" mesh no coarser than the fine one (case2-N10 on N = 10, portfolios of
            # small N): solved directly, as plan_switch takes only a coarse N within 1..N-1
            coarse = ("auto" if not start.coarse else
                      start.coarse if start.coarse < settings.N else None)
            try:
                result = plan_switch(problem, settings, start.guess, coarse_to_fine=coarse,
                                     **kw)
            except AssemblyError as exc:  # "auto": no Case I arc assembles -> Case II
                if start.guess != "auto":
                    raise
                record["guess"] = f"linear (auto: {str(exc)[:60]}...)"
                result = plan_switch(problem, settings, "linear", coarse_to_fine="auto", **kw)
    except FivebarPinError as exc:
        return {**record, "status": "failed", "accepted": False, "joule_energy_J": None,
                "iterations": 0, "time_s": time.perf_counter() - t0,
                "reason": f"{type(exc).__name__}: {exc}"[:2000], "result_npz": b""}
    s = result.summary
    s["start"] = {k: v for k, v in record.items()}
    return {**record, "status": s["status"], "accepted": bool(result.accepted),
            "solved": bool(s["solved"]), "rejections": len(result.rejection_reasons),
            "joule_energy_J": finite_or_none(s["joule_energy_J"]),
            "iterations": int(s["iterations"]), "time_s": time.perf_counter() - t0,
            "reason": "; ".join(result.rejection_reasons), "result_npz": result.to_bytes()}


def _least_rejected(record: dict) -> tuple:
    """Sort key of a rejected start's record, the best first: converged (IPOPT's own
    success) before stopped, then fewer rejection reasons, then less Joule energy. (The
    least Joule energy alone favoured the most infeasible iterate: a solve stopped at its
    guess, e.g. Case II's zero-torque line.) Records stored before these fields existed
    count as stopped, with one reason."""
    j = record.get("joule_energy_J")
    return (not record.get("solved", False), record.get("rejections", 1), j is None,
            j if j is not None else 0.0)


# ---------------------------------------------------------------------- the client side
def result_from_bytes(blob: bytes):
    """A :class:`~fivebar_pin.result.TrajectoryResult` from a result file's bytes (checked
    as :meth:`TrajectoryResult.load` checks a file)."""
    from ..result import TrajectoryResult

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "start.npz"
        path.write_bytes(blob)
        result = TrajectoryResult.load(path)
    result.path = None
    return result


def _describe(record: dict) -> str:
    j = record.get("joule_energy_J")
    what = f"{j:.4f} J" if j is not None else record.get("reason", "")[:80]
    return (f"{record.get('label', '?')}: {record.get('status', '?')}, "
            f"{'accepted' if record.get('accepted') else 'not accepted'}, {what}")


def multistart(problem, settings, k: int, engine: Engine | None = None,
               store_dir: str | Path | None = None, max_iter: int | None = None,
               time_limit_s: float = DEFAULT_TIME_LIMIT_S, quiet: bool = False,
               fast_step: bool | None = None, options=None, retry_failed: bool = False):
    """Solve the first ``k`` starts of :func:`portfolio` in parallel; the least accepted
    Joule energy wins (if none is accepted: the least infeasible of those with a result,
    :func:`_least_rejected`, and the summary's ``multistart.none_accepted`` says so; if no
    start has a result, ProblemError), returned as a TrajectoryResult whose summary's
    ``multistart`` entry lists
    every start (label, status, accepted, Joule energy, iterations, time, reason) and the
    store's counts (reused, computed, failed, failed_reused, failed_computed, retried).

    ``options``: the SolverOptions of every start (None: the default), all of its fields
    but ``objective_scaling`` (each start's own) and ``progress`` (off); ``max_iter`` and
    ``fast_step``, if given, replace the options' own. ``retry_failed``: compute again the
    starts whose stored record is failed (by default they are reused).

    Raises Interrupted / KeyboardInterrupt after cancelling the pending starts.
    """
    from ..checks import check_instance, check_integer
    from ..errors import ProblemError
    from ..ocp.solve import SolverOptions

    check_integer("starts (--starts)", k, 1)
    check_instance("options", options, SolverOptions, optional=True)
    options = options or SolverOptions()
    if max_iter is not None:
        options = replace(options, max_iter=max_iter)
    if fast_step is not None:
        options = replace(options, fast_step=fast_step)
    k = int(k)
    starts = portfolio(problem, k, settings.N)
    engine = engine or Engine()
    try:
        model = ModelSpec.of(problem.mechanism)
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    spec = ProblemSpec.of(problem)
    tasks = {}
    for st in starts:
        task = StartTask(model, spec, _settings_dict(settings), st, options_dict(options),
                         time_limit_s)
        tasks[task.key()] = task
    store = TaskStore(store_dir, "starts") if store_dir is not None else None
    progress = None if quiet else stderr_progress("start", _describe)

    def announce(reused: int, todo: int) -> None:
        if quiet:
            return
        where = engine.address or f"{engine.workers or os.cpu_count()} local worker(s)"
        stored = f" ({reused} from the store {store_dir})" if reused else ""
        print(f"multi-start: {len(tasks)} starts{stored}"
              + (f", {todo} to solve on {where}" if todo else ", nothing to solve"),
              file=sys.stderr, flush=True)

    records, stats = run_tasks(solve_start, tasks, store, engine, progress, prefix="start",
                               retry_failed=bool(retry_failed), announce=announce)
    if not quiet:
        for rec in records.values():
            if str(rec.get("reason", "")).startswith(INTERNAL_ERROR):
                print(f"multi-start: start {rec.get('label')}: {rec['reason'][:300]}",
                      file=sys.stderr, flush=True)
    if stats["failed_reused"] and not quiet:
        print(f"multi-start: {stats['failed_reused']} failed start record(s) reused from the "
              "store, not computed again (retry_failed / --retry-failed computes them again)",
              file=sys.stderr, flush=True)
    ordered = [dict(records[key], label=records[key].get("label") or task.start.label)
               for key, task in tasks.items()]
    accepted = [r for r in ordered if r.get("accepted") and r.get("joule_energy_J") is not None]
    solved = [r for r in ordered if r.get("result_npz")]
    if accepted:
        best = min(accepted, key=lambda r: r["joule_energy_J"])
    elif solved:
        best = min(solved, key=_least_rejected)
    else:
        raise ProblemError("multi-start: no start produced a result: " + "; ".join(
            f"{r.get('label')}: {r.get('reason')}" for r in ordered))
    result = result_from_bytes(best["result_npz"])
    result.summary["multistart"] = {
        "starts": [{k2: v for k2, v in r.items() if k2 not in ("result_npz", "traceback")}
                   for r in ordered],
        "best": best["label"], "winding": best.get("winding") or "as given",
        "none_accepted": not accepted,
        "K": k, "engine": {"address": engine.address, "workers": engine.workers},
        **stats}
    if not accepted and not quiet:
        print(f"multi-start: none of the {len(ordered)} starts was accepted; kept "
              f"{best['label']}, the least infeasible ("
              + ("IPOPT converged" if best.get("solved") else f"IPOPT: {best.get('status')}")
              + f", {best.get('rejections', '?')} rejection reason(s))", file=sys.stderr,
              flush=True)
    return result


def plan_with_starts(problem, settings, guess="auto", options=None, quiet: bool = False,
                     time_limit_s: float | None = None, starts: int = 1,
                     winding: str = "as-given", engine: Engine | None = None,
                     store_dir: str | Path | None = None, retry_failed: bool = False):
    """What ``fivebar-pin switch`` runs: the goal's winding (``winding``, one of
    :data:`~.winding.WINDING_CHOICES`), then one :func:`plan_switch` (``starts == 1``) or a
    :func:`multistart` of ``starts`` starts (an int >= 1), each solved with ``options``
    (every field; the objective scaling is the portfolio's). The summary's ``winding`` entry
    says which representation was used and how far the goal's angles moved [rad].
    ``time_limit_s``: the one planning's limit, or each start's (None:
    :data:`DEFAULT_TIME_LIMIT_S`). ``retry_failed``: with a store, compute again the starts
    whose stored record is failed (:func:`multistart`)."""
    from ..checks import check_flag, check_instance, check_integer
    from ..errors import ProblemError
    from ..ocp.solve import SolverOptions
    from ..ocp.transcription import TranscriptionSettings
    from ..planner import plan_switch
    from ..result import TrajectoryResult

    starts = check_integer("starts (--starts)", starts, 1)
    check_flag("retry_failed", retry_failed)
    if starts > 1:
        settings = check_instance("settings", settings, TranscriptionSettings,
                                  optional=True) or TranscriptionSettings()
        check_instance("options", options, SolverOptions, optional=True)
        check_instance("engine", engine, Engine, optional=True,
                       what="a fivebar_pin.batch.engine.Engine (or None for local workers)")
    n = problem.mechanism.nv
    given = np.array(problem.x_goal[:n], float)
    end = None
    if isinstance(guess, TrajectoryResult):
        end = guess.arrays["q"][-1]
    try:
        q_goal = choose_winding(problem, winding, end)
    except ValueError as exc:
        raise ProblemError(f"--winding: {exc}") from None
    shift = q_goal - problem.x_goal[:n]
    if np.any(shift):
        problem = replace(problem, x_goal=np.r_[q_goal, problem.x_goal[n:]])
    if starts > 1:
        if not isinstance(guess, str) or guess != "auto":
            raise ProblemError("--starts builds its own portfolio of guesses; drop --guess")
        if options is not None and options.objective_scaling != "hessian":
            raise ProblemError("--starts chooses the objective scaling per start (the "
                               "portfolio has scaled and unscaled starts); drop "
                               "--objective-scaling")
        result = multistart(problem, settings, starts, engine, store_dir,
                            time_limit_s=time_limit_s or DEFAULT_TIME_LIMIT_S, quiet=quiet,
                            options=options, retry_failed=retry_failed)
    else:
        result = plan_switch(problem, settings, guess=guess, options=options, quiet=quiet,
                             time_limit_s=time_limit_s)
    # the goal planned, against the goal given: the --winding choice's turns plus, in a
    # multi-start, those of the kept start's own winding (e.g. "A0+2pi")
    planned = np.asarray(result.summary["x_goal"][:n], float)
    result.summary["winding"] = {"choice": winding, "goal_shift_rad": (planned - given).tolist(),
                                 "choice_shift_rad": shift.tolist(),
                                 "start_winding": result.summary.get("multistart", {}).get(
                                     "winding", "as given")}
    return result
