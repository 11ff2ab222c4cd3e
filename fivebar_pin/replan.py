"""Replanning: re-solve a switch whose goal (or start) moved, warm-started from a solution.

For use in a loop (a goal that keeps moving, a target tracked at a few Hz)::

    planner = Replanner(first_result)           # a solved TrajectoryResult
    for goal in goals:
        problem = SwitchProblem(mech, x_start, goal, horizon=1.5)
        result = planner.replan(problem)        # warm start from the last solution
        assert result.accepted

or once: ``replan(previous_result, new_problem)``.

What a replan does (docs/performance.md has the numbers):

1. **Winding.** The new goal's revolute angles are shifted by whole turns (2 pi k, within
   the problem's joint limits) to lie nearest the previous goal's (``winding="previous"``,
   the default): a goal 2 mm away is then 2 mm away in joint space too, and not one turn
   away, which would be another local optimum (the issue's 0.509 J in 993 iterations).
   ``winding="as-given"`` keeps the problem's angles.
2. **Re-projection.** The previous trajectory is moved onto the new boundary states: the
   actuated coordinates (and velocities) get the blend (1 - t/T) d_start + (t/T) d_goal of
   the boundary changes, the passive ones are re-assembled by Newton from the old ones (the
   same branch), velocities and accelerations lifted onto the closure manifold; torques,
   loop forces and the projection multipliers are kept.
3. **Homotopy.** A goal farther than ``max_step`` [rad] (largest actuated change) from the
   previous one is reached in equal steps along the straight actuated-space path (the
   intermediate goals assembled on the previous goal's branch), each step warm-started
   from the one before.
4. **Warm start.** IPOPT starts from the primal point AND the previous constraint and
   bound multipliers (``warm_start_init_point``, small ``mu_init`` and bound pushes:
   :data:`WARM_START_OPTIONS`). The NLP (element functions, sparsity, IPOPT's functions) is
   built once and reused while the mechanism, horizon, mesh and bounds stay the same: only
   the bounds that fix x_0 and x_N change.
5. **Fallback.** A warm start that fails is followed by a cold :func:`plan_switch` of the
   same goal, in step 1's winding (so a goal far from the previous one is still planned in
   the previous goal's winding, which can be another, costlier local optimum than the goal
   as given; ``winding="as-given"`` plans the goal's own angles); the summary's
   ``replan`` entry says which one the result is and the winding shift.

``accepted`` is decided by :func:`fivebar_pin.result.acceptance`, as for every result.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .batch.winding import nearest_winding
from .checks import check_instance
from .dynamics import SymbolicDynamics
from .errors import ProblemError, SolveError
from .ocp.collocation import CollocationScheme
from .ocp.guess import Guess, batch_assembler, warm_start_guess
from .ocp.problem import SwitchProblem
from .ocp.solve import SolverOptions, solve_nlp
from .ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from .result import TrajectoryResult

#: IPOPT options of a warm start: start at the given point and multipliers, hardly pushed
#: off the bounds, with a barrier parameter near the converged one.
WARM_START_OPTIONS = {
    "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-8,
}
WINDINGS = ("previous", "as-given")


@dataclass(frozen=True)
class WarmStart:
    """One way to warm-start a replan (strategies as data: the Replanner tries them in order).

    Attributes:
        name: for the summary.
        duals: also start from the previous multipliers (``WARM_START_OPTIONS``); without,
            IPOPT starts from the primal point only and estimates its multipliers.
        homotopy_step: largest actuated-space change [rad or m] per solve (None: one solve).
        max_move: only tried when the boundary states moved at most this much [rad or m].
        max_iter: IPOPT iterations per solve before the next strategy is tried.
    """

    name: str
    duals: bool = True
    homotopy_step: float | None = None
    max_move: float = np.inf
    max_iter: int = 60


#: Measured on Example 1 (N = 40, docs/performance.md): a goal moved by 2 mm in x (actuated
#: change 0.035 rad) takes 4 iterations with multipliers, 7 without; a 3 mm move in y near
#: an output singularity (0.21 rad) takes 21 with multipliers, 14 without (cold: 12), and
#: homotopies in 0.02 rad steps 4-6 iterations per step (60 in all).
STRATEGIES = (
    WarmStart("primal-dual warm start", duals=True, max_move=0.05),
    WarmStart("primal warm start", duals=False),
    WarmStart("homotopy in 0.02 rad steps", duals=True, homotopy_step=0.02, max_iter=30),
)


def settings_of(result: TrajectoryResult) -> TranscriptionSettings:
    """The transcription settings a result was solved with (from its summary; Baumgarte's
    gains are recorded with a baumgarte result)."""
    s = result.summary.get("settings", {})
    return TranscriptionSettings(
        method=Method(s.get("method", "projection")), N=int(s.get("N", result.t.size - 1)),
        Nc=int(s.get("Nc", result.tau_points.shape[1])),
        scheme=CollocationScheme(s.get("scheme", "radau")),
        **{k: s[k] for k in ("jump_bound", "length_scale", "project_points", "baumgarte_alpha",
                             "baumgarte_beta") if k in s})


def _problem_key(problem: SwitchProblem) -> tuple:
    """What the NLP depends on besides the two boundary states (the objective's terms and
    weights too: the cached NLP of another objective would solve the old one)."""
    lim = problem.limits
    return (id(problem.mechanism), problem.objective.terms, problem.horizon,
            problem.joule_coefficient,
            problem.torque_bound, problem.velocity_bound,
            getattr(problem, "use_model_limits", True), getattr(problem, "horizon_bounds", None),
            tuple(np.r_[lim.q_lower, lim.q_upper, lim.v_max, lim.tau_max]))


@dataclass
class _Warm:
    """The state a warm start continues from."""

    problem: SwitchProblem
    w: np.ndarray
    lam_g: np.ndarray | None
    lam_x: np.ndarray | None


@dataclass
class Replanner:
    """Re-solves switches near a previous solution (see the module docstring).

    Args:
        previous: a solved result (accepted or not; its ``w`` and ``lam_g`` arrays are used).
        settings: the mesh (default: the previous result's).
        options: IPOPT settings (default: SolverOptions(progress=False)); the warm-start
            options are added to ``extra``.
        winding: "previous" (the new goal's angles nearest the previous goal's) or
            "as-given".
        strategies: the :class:`WarmStart` s tried in order (default :data:`STRATEGIES`).
        fallback: on a failed warm start, solve cold with :func:`plan_switch`.
    """

    previous: TrajectoryResult
    settings: TranscriptionSettings | None = None
    options: SolverOptions | None = None
    winding: str = "previous"
    strategies: tuple = STRATEGIES
    fallback: bool = True
    _nlp: CollocationNLP | None = field(default=None, init=False, repr=False)
    _nlp_key: tuple | None = field(default=None, init=False, repr=False)
    _warm: _Warm | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.previous, TrajectoryResult):
            raise ProblemError(f"Replanner needs a TrajectoryResult to start from, got "
                               f"{type(self.previous).__name__}")
        if not (isinstance(self.strategies, (tuple, list)) and self.strategies
                and all(isinstance(s, WarmStart) for s in self.strategies)):
            raise ProblemError(f"strategies must be a non-empty sequence of WarmStart, got "
                               f"{self.strategies!r:.80}")
        check_instance("settings", self.settings, TranscriptionSettings, optional=True)
        check_instance("options", self.options, SolverOptions, optional=True)
        if self.winding not in WINDINGS:
            raise ProblemError(f"winding must be one of {', '.join(WINDINGS)}, got "
                               f"{self.winding!r}")
        self.settings = self.settings or settings_of(self.previous)
        self.options = self.options or SolverOptions(progress=False)

    # ------------------------------------------------------------------ the NLP, reused
    def nlp_for(self, problem: SwitchProblem) -> tuple[CollocationNLP, float]:
        """The NLP of ``problem`` and its build time [s]: the cached one with the boundary
        bounds of ``problem`` when only x_start / x_goal differ, else a new one."""
        key = _problem_key(problem)
        t0 = time.perf_counter()
        if self._nlp is None or self._keyed(key, problem, self._nlp) != self._nlp_key:
            dyn = self._nlp.dynamics if (self._nlp is not None and self._nlp.problem.mechanism
                                         is problem.mechanism) else SymbolicDynamics(
                                             problem.mechanism)
            self._nlp = CollocationNLP(problem, self.settings, dyn)
            self._nlp_key = self._keyed(key, problem, self._nlp)
            return self._nlp, time.perf_counter() - t0
        nlp = copy.copy(self._nlp)  # shares the (pure) CasADi functions
        nlp.problem = problem
        lay = nlp.layout
        nlp.lbw, nlp.ubw = self._nlp.lbw.copy(), self._nlp.ubw.copy()
        nlp.lbw[lay.knot(0)] = nlp.ubw[lay.knot(0)] = problem.x_start
        if not nlp.tangent_goal:  # else x_N is free and held by its goal rows (rebuilt)
            nlp.lbw[lay.knot(lay.N)] = nlp.ubw[lay.knot(lay.N)] = problem.x_goal
        return nlp, time.perf_counter() - t0

    @staticmethod
    def _keyed(key: tuple, problem: SwitchProblem, nlp: CollocationNLP) -> tuple:
        """``key``, plus the goal when the NLP holds it in its rows (tangent-space goals of
        basic and Baumgarte: Z^T (x_N - x_goal) = 0 has x_goal inside the element, so only
        a new NLP reaches a new goal; the bounds alone would keep the old one)."""
        if nlp.tangent_goal:
            return key + (np.asarray(problem.x_goal, float).tobytes(),)
        return key

    # ------------------------------------------------------------------ one replan
    def replan(self, problem: SwitchProblem, quiet: bool = True) -> TrajectoryResult:
        """Solve ``problem`` warm-started from the last solution (the previous result first).

        The strategies (:data:`STRATEGIES`) are tried in order, the first that applies and
        succeeds wins; then, with ``fallback``, a cold :func:`plan_switch`. Returns the new
        result (also the next call's warm start); its summary has a ``replan`` entry: the
        winding shift, each attempt's strategy, iterations and time, the fallback.
        """
        from .planner import package_result, plan_switch

        if not isinstance(problem, SwitchProblem):
            raise ProblemError(f"replan needs a SwitchProblem, got {type(problem).__name__}")
        t_call = time.perf_counter()
        self.previous.check_mechanism(problem.mechanism)
        if self._warm is None:
            self._warm = self._from_result(self.previous, problem)
        n = problem.mechanism.nv
        winding_shift = np.zeros(n)
        if self.winding == "previous":
            q_goal = nearest_winding(problem, problem.x_goal[:n], self._warm.problem.x_goal[:n])
            winding_shift = q_goal - problem.x_goal[:n]
            if np.any(winding_shift):
                problem = replace(problem, x_goal=np.r_[q_goal, problem.x_goal[n:]])
        move = self._move(problem)
        attempts, done = [], None
        for strategy in self.strategies:
            if move > strategy.max_move:
                continue
            outcome, nlp, w0, log = self._attempt(strategy, problem)
            attempts.append({"strategy": strategy.name, "steps": log})
            if outcome is not None and outcome.success:
                done = (strategy, outcome, nlp, w0, log)
                break
        info = {"winding": self.winding, "winding_shift_rad": winding_shift.tolist(),
                "actuated_move": move, "attempts": attempts, "fallback": False}
        if done is not None:
            strategy, outcome, nlp, w0, log = done
            info["strategy"] = strategy.name
            outcome = replace(outcome, iterations=sum(e["iterations"] for e in log),
                              time_solve_s=sum(e["time_solve_s"] for e in log))
            result = package_result(nlp, outcome, Guess(w0, "warm"),
                                    sum(e["time_build_s"] for e in log), 0.0)
            result.summary["guess"]["strategy"] = f"replan: {strategy.name}"
        elif self.fallback:
            info["fallback"], info["strategy"] = True, "cold"
            result = plan_switch(problem, self.settings, options=self.options, quiet=quiet)
        else:
            raise SolveError(f"replan failed: {attempts}")
        info["time_call_s"] = time.perf_counter() - t_call
        result.summary["replan"] = info
        if result.summary["solved"]:
            self._warm = _Warm(problem, result.arrays["w"], result.arrays.get("lam_g"),
                               result.arrays.get("lam_x"))
        return result

    def _attempt(self, strategy: "WarmStart", problem: SwitchProblem):
        """One strategy: its homotopy steps, each warm-started from the one before."""
        steps = self._homotopy(problem, strategy.homotopy_step)
        opts = replace(self.options, max_iter=min(self.options.max_iter, strategy.max_iter),
                       extra={**(WARM_START_OPTIONS if strategy.duals else {}),
                              **self.options.extra})
        warm, log, outcome, nlp, w0 = self._warm, [], None, None, None
        for step in steps:
            nlp, build = self.nlp_for(step)
            w0 = self._reproject(nlp, warm, step)
            duals = {}
            if strategy.duals and warm.lam_g is not None and warm.lam_g.shape == (nlp.ng,):
                duals["lam_g0"] = warm.lam_g
                if warm.lam_x is not None and warm.lam_x.shape == (nlp.layout.nw,):
                    duals["lam_x0"] = warm.lam_x
            outcome = solve_nlp(nlp, w0, opts, **duals)
            log.append({"status": outcome.status, "iterations": outcome.iterations,
                        "time_solve_s": outcome.time_solve_s, "time_build_s": build})
            if not outcome.success:
                return outcome, nlp, w0, log
            warm = _Warm(step, outcome.w, outcome.lam_g, outcome.lam_x)
        return outcome, nlp, w0, log

    def _move(self, problem: SwitchProblem) -> float:
        """Largest change of an actuated boundary coordinate [rad or m] from the warm start."""
        old = self._warm.problem
        act = problem.mechanism.actuated_indices()
        n = problem.mechanism.nv
        return float(max(np.max(np.abs(problem.x_goal[:n][act] - old.x_goal[:n][act])),
                         np.max(np.abs(problem.x_start[:n][act] - old.x_start[:n][act]))))

    # ------------------------------------------------------------------ helpers
    def _from_result(self, result: TrajectoryResult, problem: SwitchProblem) -> _Warm:
        """The previous result as a warm start (resampled if its mesh differs)."""
        nlp, _ = self.nlp_for(problem)
        s = result.summary
        old = replace(problem, x_start=np.asarray(s["x_start"], float),
                      x_goal=np.asarray(s["x_goal"], float))
        w = result.arrays.get("w")
        if w is None or w.shape != (nlp.layout.nw,):
            nlp_old, _ = self.nlp_for(old)
            w = warm_start_guess(nlp_old, result).w
            return _Warm(old, w, None, None)
        return _Warm(old, np.array(w), result.arrays.get("lam_g"), result.arrays.get("lam_x"))

    def _homotopy(self, problem: SwitchProblem, step: float | None) -> list[SwitchProblem]:
        """Intermediate problems from the warm start's boundary states to ``problem``'s, in
        equal actuated-space steps of at most ``step`` (None: one step)."""
        old = self._warm.problem
        n = problem.mechanism.nv
        act = problem.mechanism.actuated_indices()
        k = 1 if step is None else int(np.ceil(self._move(problem) / step))
        if k <= 1:
            return [problem]
        batch = batch_assembler(self._nlp.dynamics)
        out = []
        ends = {}
        for name in ("x_start", "x_goal"):
            a, b = getattr(old, name), getattr(problem, name)
            s = np.linspace(0.0, 1.0, k + 1)[1:-1]
            theta = (1 - s)[:, None] * a[:n][act] + s[:, None] * b[:n][act]
            Q, _, _, why, _ = batch.follow(theta[None], a[None, :n])
            if why[0] is not None:  # the straight path leaves the workspace: one step
                return [problem]
            ends[name] = Q[0]
        for i in range(k - 1):
            out.append(replace(problem, x_start=np.r_[ends["x_start"][i], np.zeros(n)],
                               x_goal=np.r_[ends["x_goal"][i], np.zeros(n)]))
        return out + [problem]

    def _reproject(self, nlp: CollocationNLP, warm: _Warm, problem: SwitchProblem) -> np.ndarray:
        """The warm start's decision vector moved onto ``problem``'s boundary states."""
        lay = nlp.layout
        parts = lay.unpack(warm.w)
        n = lay.n
        batch = batch_assembler(nlp.dynamics)
        act = batch.independent
        T = problem.horizon
        d0 = problem.x_start - warm.problem.x_start
        d1 = problem.x_goal - warm.problem.x_goal
        if not (np.any(d0) or np.any(d1)):
            return np.array(warm.w)

        def moved(times, X):
            """States (K, 2n) at ``times`` shifted by the blend, back on the manifold."""
            s = (np.asarray(times) / T)[:, None]
            blend = (1 - s) * d0 + s * d1
            Q0, V0 = X[:, :n], X[:, n:]
            Q, _, J, why = batch.newton(Q0[:, act] + blend[:, act], Q0)
            if any(w is not None for w in why):
                return None
            v_act = V0[:, act] + blend[:, n + act]
            return Q, J, v_act

        knots = moved(nlp.times_knots, parts["x"])
        pts_X = parts["X"].reshape(-1, 2 * n)
        points = moved(nlp.times_points.ravel(), pts_X)
        if knots is None or points is None:  # off the workspace: plain boundary swap
            return np.array(warm.w)
        Qk, Jk, vk = knots
        Qp, Jp, vp = points
        a_act = parts["a"].reshape(-1, n)[:, act]
        Vk, _ = batch.lift(Qk, Jk, vk, np.zeros_like(vk))
        Vp, Ap = batch.lift(Qp, Jp, vp, a_act)
        x = np.hstack([Qk, Vk])
        x[0], x[-1] = problem.x_start, problem.x_goal
        X = np.hstack([Qp, Vp]).reshape(parts["X"].shape)
        w = lay.pack(x, X, Ap.reshape(parts["a"].shape), parts["tau"], parts["lam"],
                     parts["mu"], parts.get("Xp"), parts.get("nu"))
        return w


def replan(previous: TrajectoryResult, problem: SwitchProblem,
           settings: TranscriptionSettings | None = None, options: SolverOptions | None = None,
           winding: str = "previous", strategies: tuple = STRATEGIES, quiet: bool = True,
           ) -> TrajectoryResult:
    """Solve ``problem`` warm-started from ``previous`` (one call of :class:`Replanner`)."""
    return Replanner(previous, settings, options, winding, strategies).replan(problem, quiet)


__all__ = ["Replanner", "WarmStart", "replan", "settings_of", "STRATEGIES",
           "WARM_START_OPTIONS", "WINDINGS"]
