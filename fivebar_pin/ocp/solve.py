"""Solve the collocation NLP with IPOPT through CasADi: progress, status, timing.

IPOPT gets the exact Hessian of the Lagrangian and the constraint Jacobian assembled from
per-element SX derivatives (:mod:`.transcription`), and MUMPS as linear solver (HSL solvers
do not load here). Progress (iteration, objective, constraint violation) is printed to
stderr while IPOPT runs. A failed solve is reported as failed, with IPOPT's status, and its
last iterate is still returned for inspection.

Interrupts: while IPOPT runs, SIGINT (Ctrl-C) and SIGTERM only set a flag (when called from
the main thread); the iteration callback then stops IPOPT at the end of the iteration and
:func:`solve_nlp` raises :class:`~fivebar_pin.errors.Interrupted` (a KeyboardInterrupt), so a
caller never mistakes an interrupt for a failed solve and retries it. In a Dask worker thread
(the multi-start and the atlas, :mod:`fivebar_pin.batch`), where no signal reaches the solve,
the callback instead stops IPOPT once the task is cancelled or the worker closes, and
:func:`solve_nlp` raises :class:`~fivebar_pin.errors.Cancelled`: an interrupted run ends
within an iteration instead of waiting for the worker's nanny to kill it.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..checks import check_flag, check_integer, check_number, describe_value, is_real_number
from ..errors import Cancelled, Interrupted, ProblemError
from .transcription import CollocationNLP

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT statuses that an inaccurate step computation can cause: a solve with
#: ``SolverOptions.fast_step`` that ends in one of these is repeated with refinement on.
NUMERICAL_FAILURES = ("Restoration_Failed", "Error_In_Step_Computation",
                      "Search_Direction_Becomes_Too_Small")


@dataclass(frozen=True)
class SolverOptions:
    """IPOPT settings.

    Attributes:
        tol: IPOPT's overall (scaled) tolerance.
        constr_viol_tol: absolute constraint violation allowed at convergence, in the NLP's
            own row units (closure rows are divided by ``length_scale``).
        max_iter: iteration limit.
        hessian: "exact" or "limited-memory" (quasi-Newton).
        linear_solver: "mumps" or "spral".
        objective_scaling: IPOPT's ``obj_scaling_factor``. "hessian" (default): the factor
            that makes the objective's Hessian with respect to the torques the identity on
            average, 1 / (2 (R/Kt^2) h mean_j w_j) (about 133 for Example 1 on N = 100). The
            Joule cost of one torque sample is tiny (its Hessian is 2 (R/Kt^2) h w_j ~ 1e-2),
            so unscaled, the dynamics' curvature dominates the Lagrangian Hessian and IPOPT
            has to regularise it in most iterations (docs/performance.md). A float sets the
            factor; None leaves IPOPT's default (1).
        progress: print one line per iteration to stderr.
        max_wall_time: IPOPT's wall-clock limit [s] for one solve (None: no limit); a solve
            that reaches it ends with status Maximum_WallTime_Exceeded (not solved).
        fast_step: IPOPT's ``fast_step_computation``: each KKT system is solved once by
            MUMPS, without computing its residual and refining the solution (about 10 %
            of an Example 1 solve; docs/performance.md). A solve that ends in one of
            :data:`NUMERICAL_FAILURES` is run again from the same start with refinement
            on (``SolveOutcome.fast_step_retry`` says so), so that a numerical failure of
            the shortcut is never what the solve reports. False: refinement from the start.
        extra: further IPOPT options, name -> str, int or float (copied; numpy scalars as
            plain numbers), passed through unchanged (``fast_step_computation`` there
            overrides ``fast_step``, without the retry). An option IPOPT does not have, or a
            value of the wrong type, is a ProblemError naming it when the solver is created.

    Every field is checked (type and range): ProblemError (also a ValueError) naming it.
    """

    tol: float = 1e-8
    constr_viol_tol: float = 1e-11
    max_iter: int = 3000
    hessian: str = "exact"
    linear_solver: str = "mumps"
    objective_scaling: str | float | None = "hessian"
    progress: bool = True
    max_wall_time: float | None = None
    fast_step: bool = True
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("tol", "constr_viol_tol"):  # numpy scalars are kept as plain float
            object.__setattr__(self, name, check_number(name, getattr(self, name), "positive"))
        object.__setattr__(self, "max_iter", check_integer("max_iter", self.max_iter, 0))
        object.__setattr__(self, "max_wall_time", check_number(
            "max_wall_time", self.max_wall_time, "positive", optional=True,
            what="a positive number of seconds"))
        for name in ("fast_step", "progress"):
            object.__setattr__(self, name, check_flag(name, getattr(self, name)))
        if not isinstance(self.hessian, str) or self.hessian not in ("exact", "limited-memory"):
            raise ProblemError(f"hessian must be 'exact' or 'limited-memory', got "
                               f"{describe_value(self.hessian)}")
        if not isinstance(self.linear_solver, str) or self.linear_solver not in ("mumps",
                                                                                  "spral"):
            raise ProblemError(f"linear_solver must be 'mumps' or 'spral' (HSL solvers do not "
                               f"load here), got {describe_value(self.linear_solver)}")
        scaling = self.objective_scaling
        if scaling is not None and not (isinstance(scaling, str) and scaling == "hessian"):
            scaling = check_number("objective_scaling", scaling, "positive",
                                   what="'hessian', a positive number or None")
        object.__setattr__(self, "objective_scaling", scaling)
        object.__setattr__(self, "extra", _checked_extra(self.extra))


def _checked_extra(extra) -> dict:
    """SolverOptions.extra as a new dict of IPOPT option name -> str, int or float (numpy
    scalars as plain numbers); ProblemError for anything else, naming the entry."""
    if not isinstance(extra, Mapping):
        raise ProblemError(f"extra must be a mapping of IPOPT option names to values (a dict "
                           f"such as {{'mu_init': 1e-4}}), got {describe_value(extra)}")
    checked = {}
    for key, value in extra.items():
        if not isinstance(key, str) or not key:
            raise ProblemError(f"extra: IPOPT option names must be non-empty strings, got "
                               f"{describe_value(key)}")
        if isinstance(value, str):
            checked[key] = value
        elif isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
            checked[key] = int(value)
        elif is_real_number(value):
            checked[key] = float(value)
        else:
            hint = " (IPOPT's switches take 'yes' or 'no')" if isinstance(
                value, (bool, np.bool_)) else ""
            raise ProblemError(f"extra[{key!r}] must be a string, an integer or a number{hint}, "
                               f"got {describe_value(value)}")
    return checked


@dataclass(frozen=True, eq=False)
class SolveOutcome:
    w: np.ndarray
    success: bool
    status: str
    iterations: int
    objective: float
    time_solve_s: float
    lam_g: np.ndarray
    lam_x: np.ndarray | None = None  # IPOPT's bound multipliers (for a warm start)
    # the fast-step solve ended in this status and was repeated with refinement on (its
    # time and iterations are included); None: no retry
    fast_step_retry: str | None = None


class _Progress(ca.Callback):
    """IPOPT iteration callback: prints iteration, objective and constraint violation (when
    ``stream`` is given) and stops IPOPT (returns 1) once a stop signal was received."""

    def __init__(self, nlp: CollocationNLP, stream=sys.stderr, label: str = ""):
        ca.Callback.__init__(self)
        self._nw, self._ng = nlp.layout.nw, nlp.ng
        self._lbg, self._ubg = nlp.lbg, nlp.ubg
        self._stream, self._label = stream, label
        self.iteration = 0
        self.stop_signal: int | None = None  # set by the signal handler of solve_nlp
        self.task_cancelled = None  # in a Dask task: a probe, True once it is cancelled
        self.cancelled = False
        self.construct("progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name in ("f",):
            return ca.Sparsity.scalar()
        if self._stream is None:  # only the stop check: no copies of x, g and multipliers
            return ca.Sparsity(0, 0)  # (they cost 7.5 ms an iteration on Example 1)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nw)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.stop_signal is not None:
            return [1]  # IPOPT ends with User_Requested_Stop
        if self.task_cancelled is not None and self.task_cancelled():
            self.cancelled = True
            return [1]
        if self._stream is not None:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = np.max(np.maximum(self._lbg - g, g - self._ubg), initial=0.0)
            f = float(arg[ca.nlpsol_out().index("f")])
            try:
                print(f"{self._label}iter {self.iteration:4d}  objective {f:.6e} J  "
                      f"constraint violation {viol:.2e}", file=self._stream, flush=True)
            except (BrokenPipeError, ValueError):  # stderr closed: keep solving, silently
                self._stream = None
        self.iteration += 1
        return [0]


@contextlib.contextmanager
def _stop_on_signals(callback: _Progress):
    """While IPOPT runs, SIGINT / SIGTERM set ``callback.stop_signal`` instead of unwinding
    through C++ (main thread only: elsewhere, signals cannot be caught)."""
    if threading.current_thread() is not threading.main_thread():
        callback.task_cancelled = dask_task_cancelled()
        yield
        return
    def handler(signum, frame):
        callback.stop_signal = signum

    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def dask_task_cancelled():
    """In a Dask worker's task thread: a probe that is True once the task is cancelled (its
    state no longer executing, e.g. ``Client.cancel``) or the worker closes (a LocalCluster
    shut down after Ctrl-C). None elsewhere. A worker retiring gracefully is not a stop (its
    tasks are moved, not lost)."""
    if "distributed" not in sys.modules:  # not imported: cannot be in a worker
        return None
    from distributed import get_worker
    from distributed.core import Status
    from distributed.worker import thread_state

    try:
        worker = get_worker()
    except ValueError:
        return None
    key = getattr(thread_state, "key", None)
    stopping = {Status.closing, Status.closed, Status.failed}

    def cancelled() -> bool:
        if worker.status in stopping:
            return True
        task = worker.state.tasks.get(key) if key is not None else None
        return task is not None and task.state not in ("executing", "long-running")

    return cancelled


def objective_scale(nlp: CollocationNLP, how: str | float | None) -> float | None:
    """IPOPT's objective scaling factor for ``SolverOptions.objective_scaling``."""
    if how is None or not isinstance(how, str):
        return None if how is None else float(how)
    return nlp.objective_hessian_scale()  # Joule: 1 / (2 (R/Kt^2) h mean_j w_j)


@functools.cache
def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed memory instead of returning it to the system.

    MUMPS allocates its factor and work arrays (several MB here) for every factorisation
    and frees them afterwards. By default glibc serves such blocks with mmap and unmaps
    them on free, so each factorisation page-faults its arrays in again: about 15 % of an
    Example 1 solve was system time (docs/performance.md). Raising the mmap and trim
    thresholds lets the blocks be reused. Process-wide, done once (cached); a no-op (False)
    off glibc or when FIVEBAR_PIN_MALLOPT=0.
    """
    if os.environ.get("FIVEBAR_PIN_MALLOPT", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # not glibc (musl, ...): keep the defaults
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's <malloc.h>
    return bool(mallopt(m_trim_threshold, 1 << 31) and mallopt(m_mmap_threshold, 1 << 30))


def uses_fast_step(nlp: CollocationNLP, options: SolverOptions) -> bool:
    """Whether :func:`solve_nlp` starts with IPOPT's fast step: ``options.fast_step``, unless
    the transcription keeps the refinement (``Transcription.fast_step``) or ``extra`` sets
    ``fast_step_computation`` itself."""
    return bool(options.fast_step and nlp.transcription.fast_step
                and "fast_step_computation" not in options.extra)


def solve_nlp(nlp: CollocationNLP, w0: np.ndarray, options: SolverOptions = SolverOptions(),
              label: str = "", lam_g0: np.ndarray | None = None,
              lam_x0: np.ndarray | None = None) -> SolveOutcome:
    """Run IPOPT from ``w0``; never raises for a failed solve (see ``success``/``status``).

    ``lam_g0`` (ng,) and ``lam_x0`` (nw,): initial constraint and bound multipliers (a warm
    start, used by IPOPT with ``warm_start_init_point yes`` in ``options.extra``).
    With ``options.fast_step`` (the default; only for a transcription whose ``fast_step`` is
    True: basic and Baumgarte keep the refinement), a solve that ends in one of
    :data:`NUMERICAL_FAILURES` is run once more from ``w0`` with IPOPT's residual check and
    iterative refinement on (within what is left of ``max_wall_time``); the outcome is the
    second run's, with both runs' time and iterations, and ``fast_step_retry`` naming the
    first run's status.
    """
    fast = uses_fast_step(nlp, options)
    first = _solve_once(nlp, w0, options, fast, label, lam_g0, lam_x0)
    if not fast or first.status not in NUMERICAL_FAILURES:
        return first
    wall = options.max_wall_time
    if wall is not None:
        if wall - first.time_solve_s <= 0:
            return first
        options = replace(options, max_wall_time=wall - first.time_solve_s)
    if options.progress:
        print(f"{label}IPOPT without KKT refinement (fast step) ended in {first.status} "
              f"after {first.iterations} iterations; solving again from the same start with "
              "refinement on", file=sys.stderr, flush=True)
    second = _solve_once(nlp, w0, options, False, label, lam_g0, lam_x0)
    return replace(second, iterations=first.iterations + second.iterations,
                   time_solve_s=first.time_solve_s + second.time_solve_s,
                   fast_step_retry=first.status)


_CASADI_TYPES = {"is_double()": "a number", "is_int()": "an integer",
                 "is_string()": "a string", "is_bool()": "True or False"}


def refused_extra(extra: dict, message: str) -> ProblemError | None:
    """The ProblemError (one line, naming the option and its value) for a solver that CasADi
    refused to create with ``message``, when options of ``extra`` are the cause; None when
    they are not (an internal error, re-raised as it is).

    CasADi names an unknown IPOPT option ("No such IPOPT option: NAME") but not the option
    of a value of the wrong type ("type mismatch") or of a setting IPOPT refuses ("Invalid
    options were detected by Ipopt"): those are found by creating a solver for a one-variable
    NLP with each option of ``extra`` alone (only when there are several)."""
    import re

    found = re.search(r"No such IPOPT option: (\S+)", message)
    if found and found.group(1) in extra:
        name = found.group(1)
        return ProblemError(f"SolverOptions extra: IPOPT has no option {name!r} (given "
                            f"{name}={extra[name]!r})")
    if not extra:
        return None
    suspects = list(extra.items())
    if len(suspects) > 1:
        suspects = [(k, v, why) for k, v in suspects
                    if (why := _probe_option(k, v)) is not None]
    else:
        suspects = [(*suspects[0], message)]
    if not suspects:
        return None
    parts = []
    for name, value, why in suspects:
        expected = next((text for key, text in _CASADI_TYPES.items() if key in why), None)
        if "No such IPOPT option" in why:
            reason = "IPOPT has no such option"
        elif expected is not None:
            reason = f"IPOPT wants {expected} for it"
        elif "Invalid options" in why:
            reason = "IPOPT refuses this value (not one of the option's valid settings)"
        else:
            reason = why.strip().splitlines()[-1]
        parts.append(f"{name}={value!r}: {reason}")
    return ProblemError("SolverOptions extra: " + "; ".join(parts))


def _probe_option(name: str, value) -> str | None:
    """CasADi's error text for an IPOPT solver of a one-variable NLP with option ``name``
    set to ``value`` (None: accepted)."""
    x = ca.SX.sym("x")
    try:
        ca.nlpsol("probe", "ipopt", {"x": x, "f": x * x},
                  {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                   f"ipopt.{name}": value})
    except RuntimeError as exc:
        return str(exc)
    return None


def _solve_once(nlp: CollocationNLP, w0: np.ndarray, options: SolverOptions, fast: bool,
                label: str, lam_g0: np.ndarray | None,
                lam_x0: np.ndarray | None) -> SolveOutcome:
    """One IPOPT run (``fast``: ``fast_step_computation yes``)."""
    opts = {
        "jac_g": nlp.jac_g, "grad_f": nlp.grad_f, "print_time": False,
        "ipopt.print_level": 0, "ipopt.sb": "yes",
        "ipopt.tol": options.tol, "ipopt.constr_viol_tol": options.constr_viol_tol,
        "ipopt.max_iter": options.max_iter, "ipopt.linear_solver": options.linear_solver,
        "ipopt.hessian_approximation": options.hessian,
        # Bound multipliers start at mu / slack, not 1: with IPOPT's default a far bound (a
        # joint limit of 1000 rad, 10 N m) starts with a complementarity of 1 * slack that
        # takes iterations to remove (Example 1, N = 20: 21 iterations instead of 14 without
        # bounds; mu-based: 17; N = 100: 10, as without bounds 11). docs/performance.md
        "ipopt.bound_mult_init_method": "mu-based",
        # CasADi's nlp_grad (the adjoint of the whole NLP, for lam_p and a recomputed f, g)
        # is never used here (p holds constants), and it needs an `nlp` that CasADi can
        # differentiate: compiled element functions (.element_cache) have no derivatives
        "no_nlp_grad": True, "calc_lam_p": False,
        "ipopt.fast_step_computation": "yes" if fast else "no",
    }
    scale = objective_scale(nlp, options.objective_scaling)
    if scale is not None:
        opts["ipopt.obj_scaling_factor"] = scale
    if options.hessian == "exact":
        opts["hess_lag"] = nlp.hess_lag
    if options.max_wall_time is not None:
        opts["ipopt.max_wall_time"] = float(options.max_wall_time)
    callback = _Progress(nlp, stream=sys.stderr if options.progress else None, label=label)
    opts["iteration_callback"] = callback
    opts.update({f"ipopt.{k}": v for k, v in options.extra.items()})
    keep_freed_memory()
    try:
        solver = ca.nlpsol("ipopt", "ipopt", nlp.solver_nlp, opts)
    except RuntimeError as exc:  # an unknown IPOPT option in extra, or a value of a wrong type
        refused = refused_extra(options.extra, str(exc))
        if refused is None:
            raise
        raise refused from None
    w0 = np.clip(np.asarray(w0, float), nlp.lbw, nlp.ubw)
    start = time.perf_counter()
    with _stop_on_signals(callback):
        duals = {k: np.asarray(v, float) for k, v in (("lam_g0", lam_g0), ("lam_x0", lam_x0))
                 if v is not None}
        sol = solver(x0=w0, p=nlp.parameters(w0), lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg,
                     ubg=nlp.ubg, **duals)
    elapsed = time.perf_counter() - start
    if callback.stop_signal is not None:
        raise Interrupted(callback.stop_signal)
    if callback.cancelled:
        raise Cancelled(f"IPOPT stopped after {callback.iteration} iterations: its Dask task "
                        "was cancelled or its worker is closing")
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    return SolveOutcome(
        w=np.array(sol["x"]).ravel(), success=status in SUCCESS_STATUSES, status=status,
        iterations=int(stats.get("iter_count", 0)), objective=float(sol["f"]),
        time_solve_s=elapsed, lam_g=np.array(sol["lam_g"]).ravel(),
        lam_x=np.array(sol["lam_x"]).ravel())
