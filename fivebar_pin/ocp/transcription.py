"""How the problem is discretised: Gauss-Radau (or -Legendre) collocation of the constrained
dynamics, with the closure handled by one of the registered transcriptions
(:mod:`fivebar_pin.ocp.transcriptions`: projection, the paper's Eqs. 14-20, by default;
basic = plain; Baumgarte; local coordinates) and the objective by one of
:mod:`fivebar_pin.ocp.objectives` (Joule heat, Eq. 14, by default).

Mesh: N elements of length h = T / N, Nc collocation points per element at t_kj = t_k + h tau_j.
With a free horizon (minimum time) T is the last decision variable and h = T / N.

Decision variables, element by element (so that element k's variables z_k are contiguous):
    w = [x_0,  S_0, mu_1, x_1,  S_1, mu_2, x_2,  ...,  S_{N-1}, mu_N, x_N (, T)]
    S_k = [X_k1, a_k1, tau_k1, lam_k1,  ...,  X_kNc, a_kNc, tau_kNc, lam_kNc]
    z_k = [x_k, S_k, mu_{k+1}, x_{k+1} (, T)]
with X_kj = [q; v] the state at a collocation point, a_kj its acceleration, tau_kj the
actuator torques and lam_kj the loop forces. Constraints of element k (projection):
    Eq. (15), implicit:  M a + C v + G - B tau - J^T lam = 0,  J a + Jdot v = 0
        (the pair is Eq. (7) with the twice-differentiated closure; solving it for a is
        exactly Eq. (8), without forming M^-1 symbolically)
    Eq. (16):  X_kj = x_k + h sum_i beta_ji [v_ki; a_ki]
    Eq. (18):  x~_{k+1} = x_k + h sum_j w_j [v_kj; a_kj]
               (Radau: tau_Nc = 1 and beta_Nc,i = w_i, so Eq. (16) gives x~_{k+1} = X_kNc,
               which the rows below use in place of the sum)
    Eq. (19):  x_{k+1} = x~_{k+1} + (d f_c/dx)(x_{k+1})^T mu_{k+1}         (projection)
    Eq. (20):  f_c(x_{k+1}) = [eta; J v] = 0                                (projection)
    jump:      |x_{k+1} - x~_{k+1}|_inf <= jump_bound                      (projection)
    Eq. (17):  x_{k+1} = x~_{k+1}                                           (plain)
The other transcriptions' rows are in their files. Objective Eq. (14):
(R/Kt^2) sum_k h sum_j w_j tau_kj^T tau_kj. x_0 and x_N are fixed by variable bounds; Eq. (20)
is dropped for x_N, which is given on the manifold (keeping it would make the constraint
Jacobian rank-deficient). The model's joint limits bound q, v (interior knots and collocation
points) and tau (collocation points) (:mod:`.limits`).

Derivatives. Every element has the same equations, so the Jacobian of the constraints and
the Hessian of the Lagrangian of ONE element are derived once (CasADi SX), evaluated for all
elements by ``Function.map``, and scattered into the global sparse matrices by fixed index
maps (summing where consecutive elements share the knot x_{k+1}, or the free T). Objective
terms that couple two elements (smoothness across a knot) are one more mapped function over
the N - 1 knots. Per-element constants (the local coordinates' chart bases) are the NLP's
parameter vector p, set from the initial guess (:meth:`CollocationNLP.parameters`). IPOPT
is handed these as the ``jac_g``, ``grad_f`` and ``hess_lag`` functions of ``nlpsol``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import casadi as ca
import numpy as np

from ..dynamics import SymbolicDynamics
from ..checks import check_flag, check_number, describe_value
from ..errors import ProblemError
from ..gravity import describe as describe_gravity
from ..verify import ACCEPT_JUMP
from .budget import ResourceEstimate, check_budget, estimate
from . import element_cache
from .collocation import Collocation, CollocationScheme, collocation
from .limits import limits_report
from .problem import SwitchProblem
from .transcriptions import ElementContext, Method, Transcription, transcription_for

# Symbolic element functions are evaluated on this many threads (FIVEBAR_PIN_THREADS
# overrides); compiled ones on one: 100 compiled element Hessians take about 1.1-1.5 ms
# serially and no less on 2 threads (thread start and join cost what the split saves;
# docs/performance.md), while CasADi's SX virtual machine gains from 2 threads.
_THREADS_ENV = os.environ.get("FIVEBAR_PIN_THREADS")
_THREADS = int(_THREADS_ENV or max(1, min(os.cpu_count() or 1, 4)))


def _mapped_function(fun: ca.Function, count: int, threads: int) -> ca.Function:
    """``fun`` mapped over ``count`` columns, on ``threads`` threads (1: serial)."""
    return fun.map(count, "thread", threads) if threads > 1 else fun.map(count)


MAX_NC = 10  # collocation points per element: beyond this the nodes' weights lose accuracy

__all__ = ["CollocationNLP", "Layout", "Method", "TranscriptionSettings", "MAX_NC"]


#: Baumgarte's default gains (alpha [1/s], beta [1/s^2]), Bordalba et al.'s
BAUMGARTE_GAINS = (2.0, 0.5)


@dataclass(frozen=True)
class TranscriptionSettings:
    """Mesh and method.

    Attributes:
        method: the transcription (:mod:`.transcriptions`): projection (the paper), plain
            (= basic), baumgarte, local.
        N: number of elements.
        Nc: collocation points per element.
        scheme: Gauss-Radau IIA (the paper) or Gauss-Legendre.
        jump_bound: NLP bound on |x_{k+1} - x~_{k+1}|_inf [rad, rad/s], by default the
            acceptance tolerance of :mod:`fivebar_pin.verify`. Eq. (19) alone leaves the jump
            free: on a coarse mesh the optimiser lets x~ drift and uses the projection (whose
            velocity rows also move q along the manifold) to lower the cost, or to jump to
            another assembly branch. The bound keeps the knots within the collocation's
            truncation error of the quadrature end state.
        length_scale: [m] divides eta and J v rows, so that closure rows are O(1).
        project_points: also project every collocation state X_kj onto the manifold
            (Bordalba et al.'s variant the paper mentions): the dynamics are evaluated at the
            projected state Xp_kj = X_kj + (d f_c/dx)(Xp_kj)^T nu_kj with f_c(Xp_kj) = 0,
            and its velocity drives Eqs. (16), (18). For Radau the last point's projection
            is the knot x_{k+1} itself (Xp = x_{k+1}, nu = 0), which keeps the constraint
            Jacobian full rank. Projection method only.
        baumgarte_alpha, baumgarte_beta: Baumgarte's gains [1/s], [1/s^2] of
            J a + Jdot v + alpha J v + beta eta = 0 (Bordalba: 2 and 0.5); baumgarte only:
            other gains with another method are a ProblemError (they would be ignored).

    Every field is checked (type and range; numpy scalars are kept as plain numbers, bools
    are not numbers): ProblemError (also a ValueError) naming it.
    """

    method: Method = Method.PROJECTION
    N: int = 100
    Nc: int = 4
    scheme: CollocationScheme = CollocationScheme.RADAU
    jump_bound: float = ACCEPT_JUMP
    length_scale: float = 0.05
    project_points: bool = False
    baumgarte_alpha: float = BAUMGARTE_GAINS[0]
    baumgarte_beta: float = BAUMGARTE_GAINS[1]

    def __post_init__(self):
        for name in ("N", "Nc"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise ProblemError(f"{name} must be an integer, got {describe_value(value)}")
            object.__setattr__(self, name, int(value))  # numpy integers: plain int (JSON)
        if self.N < 1 or not 1 <= self.Nc <= MAX_NC:
            raise ProblemError(f"N must be >= 1 and Nc within 1..{MAX_NC}, got N={self.N}, "
                               f"Nc={self.Nc}")
        if not isinstance(self.method, Method) or not isinstance(self.scheme, CollocationScheme):
            raise ProblemError(f"method must be a Method and scheme a CollocationScheme, got "
                               f"{self.method!r}, {self.scheme!r}")
        for name in ("jump_bound", "length_scale"):  # numpy scalars are kept as plain float
            object.__setattr__(self, name, check_number(name, getattr(self, name), "positive"))
        object.__setattr__(self, "project_points", check_flag("project_points",
                                                              self.project_points))
        if self.project_points and self.method is not Method.PROJECTION:
            raise ProblemError("project_points needs the projection method")
        for name in ("baumgarte_alpha", "baumgarte_beta"):
            object.__setattr__(self, name, check_number(name, getattr(self, name),
                                                        "nonnegative"))
        gains = (self.baumgarte_alpha, self.baumgarte_beta)
        if self.method is not Method.BAUMGARTE and gains != BAUMGARTE_GAINS:
            raise ProblemError(
                f"baumgarte_alpha={gains[0]:g}, baumgarte_beta={gains[1]:g}: only the baumgarte "
                f"method uses Baumgarte's gains, not {self.method.value}; choose "
                f"method=Method.BAUMGARTE or leave the gains at their defaults "
                f"{BAUMGARTE_GAINS[0]:g}, {BAUMGARTE_GAINS[1]:g}")

    def gains(self) -> dict:
        """The Baumgarte gains this method uses, as recorded with its results
        ({"baumgarte_alpha": 1/s, "baumgarte_beta": 1/s^2}; {} for the other methods)."""
        if self.method is not Method.BAUMGARTE:
            return {}
        return {"baumgarte_alpha": self.baumgarte_alpha, "baumgarte_beta": self.baumgarte_beta}


@dataclass(frozen=True, eq=False)
class Layout:
    """Index bookkeeping of the decision vector (see the module docstring)."""

    n: int  # nv
    m: int  # actuators
    nc: int  # closure rows
    N: int
    Nc: int
    n_mu: int  # 2 nc for projection, 0 otherwise
    n_pp: int = 0  # per point: Xp (2n) and nu (2nc) when collocation states are projected
    n_time: int = 0  # 1 when the horizon T is a decision variable (last entry of w)
    horizon: float = float("nan")  # [s] the T that pack() writes when n_time = 1

    @property
    def nx(self) -> int:
        return 2 * self.n

    @property
    def stage(self) -> int:  # one collocation point: X, a, tau, lam [, Xp, nu]
        return 3 * self.n + self.m + self.nc + self.n_pp

    @property
    def stride(self) -> int:  # variables added per element
        return self.Nc * self.stage + self.n_mu + self.nx

    @property
    def nz(self) -> int:  # element variables z_k (without T)
        return self.nx + self.stride

    @property
    def nw(self) -> int:
        return self.nx + self.N * self.stride + self.n_time

    @property
    def time_index(self) -> int | None:
        """Index of T in w (None for a fixed horizon)."""
        return self.nw - 1 if self.n_time else None

    def knot(self, k: int) -> slice:
        start = k * self.stride
        return slice(start, start + self.nx)

    def point(self, k: int, j: int) -> int:
        """Start of collocation point j of element k in w."""
        return k * self.stride + self.nx + j * self.stage

    def mu(self, k: int) -> slice:
        """mu_{k+1}, the multiplier of element k's projection."""
        start = k * self.stride + self.nx + self.Nc * self.stage
        return slice(start, start + self.n_mu)

    def torques(self, k: int, j: int) -> np.ndarray:
        """Indices of tau_kj in w."""
        o = self.point(k, j) + 3 * self.n
        return np.arange(o, o + self.m)

    def unpack(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """Decision vector -> arrays: x (N+1, 2n), X (N, Nc, 2n), a, tau, lam, mu (and T)."""
        w = np.asarray(w, float).ravel()
        n, m, nc = self.n, self.m, self.nc
        x = np.array([w[self.knot(k)] for k in range(self.N + 1)])
        pts = np.array([[w[self.point(k, j): self.point(k, j) + self.stage]
                         for j in range(self.Nc)] for k in range(self.N)])
        mu = np.array([w[self.mu(k)] for k in range(self.N)])
        o = 3 * n + m + nc
        out = {"x": x, "X": pts[..., : 2 * n], "a": pts[..., 2 * n: 3 * n],
               "tau": pts[..., 3 * n: 3 * n + m], "lam": pts[..., 3 * n + m: o], "mu": mu}
        if self.n_pp:
            out["Xp"], out["nu"] = pts[..., o: o + 2 * n], pts[..., o + 2 * n:]
        if self.n_time:
            out["T"] = float(w[-1])
        return out

    def pack(self, x, X, a, tau, lam, mu=None, Xp=None, nu=None) -> np.ndarray:
        """Inverse of :meth:`unpack` (projected points default to Xp = X, nu = 0; a free T to
        ``horizon``)."""
        w = np.zeros(self.nw)
        for k in range(self.N + 1):
            w[self.knot(k)] = x[k]
        for k in range(self.N):
            for j in range(self.Nc):
                s = self.point(k, j)
                parts = [X[k, j], a[k, j], tau[k, j], lam[k, j]]
                if self.n_pp:
                    parts += [X[k, j] if Xp is None else Xp[k, j],
                              np.zeros(self.n_pp - 2 * self.n) if nu is None else nu[k, j]]
                w[s: s + self.stage] = np.concatenate(parts)
            if self.n_mu and mu is not None:
                w[self.mu(k)] = mu[k]
        if self.n_time:
            w[-1] = self.horizon
        return w


class CollocationNLP:
    """The NLP of a :class:`SwitchProblem` under :class:`TranscriptionSettings`.

    After construction: ``nlp`` (Function (x, p) -> (f, g)), ``jac_g``, ``grad_f``,
    ``hess_lag`` (the nlpsol custom derivative functions), bounds ``lbw, ubw, lbg, ubg``,
    ``layout``, ``transcription`` (the registry entry), ``times`` of knots and collocation
    points for the initial horizon (``mesh(w)`` for a solution's, when T is free), and
    ``resources``, the memory and time estimate of :mod:`.budget`. Before anything of size N
    is built, that estimate is checked (:func:`.budget.check_budget`: ProblemError if the NLP
    would not fit in memory, or ``time_limit_s`` [s] could not hold its first iterations;
    ``time_limit_given_s``, the caller's whole limit of which ``time_limit_s`` is what is left,
    is only named in that message).

    ``element_cache``: where the compiled element functions are cached (:mod:`.element_cache`):
    "auto" (default: ``$FIVEBAR_PIN_CACHE``, ``off`` to disable, else
    ``~/.cache/fivebar_pin/elements``), a directory, or None (symbolic elements, no compiler:
    then ``nlp`` is differentiable by CasADi's AD; with compiled elements it is not, and
    :func:`.solve.solve_nlp` does not need it to be). ``compiled`` is the cache entry in use
    (None: symbolic element functions).
    """

    def __init__(self, problem: SwitchProblem, settings: TranscriptionSettings,
                 dynamics: SymbolicDynamics | None = None, time_limit_s: float | None = None,
                 check_resources: bool = True,
                 element_cache: str | os.PathLike | None = "auto",
                 time_limit_given_s: float | None = None):
        self.problem = problem
        self.settings = settings
        self._cache_option = element_cache
        mech = problem.mechanism
        self.dynamics = dynamics or SymbolicDynamics(mech)
        self.colloc: Collocation = collocation(settings.scheme, settings.Nc)
        self.transcription: Transcription = transcription_for(settings)
        self.objective = problem.objective
        nc, nv = mech.n_constraints, mech.nv
        self.layout = Layout(nv, mech.n_actuated, nc, settings.N, settings.Nc,
                             self.transcription.n_mu(nv, nc),
                             2 * nv + 2 * nc if settings.project_points else 0,
                             1 if self.objective.free_time else 0, problem.horizon)
        self.n_param = self.transcription.n_param(nv, nc)
        # basic and Baumgarte drift off the manifold, so a goal fixed in all 2 nv coordinates
        # over-determines the NLP in the 2 nc normal directions (the drift there is not
        # controllable): IPOPT then regularises at every iteration (Example 1, N = 100: 50
        # iterations, lg(rg) up to 13, restorations). Bordalba (opt.nullspace_goal) fixes the
        # goal only along the tangent space at x_goal, Z^T (x_N - x_goal) = 0, Z = null(DF).
        self.tangent_goal = bool(self.transcription.tangent_goal and nc)
        if self.tangent_goal:
            DF = np.array(self.dynamics_constraint_jacobian_fun()(problem.x_goal))
            self._goal_basis = np.linalg.svd(DF)[2][np.linalg.matrix_rank(DF):].T
        self.h = problem.horizon / settings.N  # [s] (the initial one when T is free)
        self.times_knots = np.linspace(0.0, problem.horizon, settings.N + 1)
        self.times_points = self.times_knots[:-1, None] + self.h * self.colloc.tau[None, :]
        self._element_functions()
        self.resources: ResourceEstimate = estimate(
            settings.N, self._sp_jac.nnz() + self._sp_hess.nnz())
        if check_resources:
            check_budget(self.resources, time_limit_s, limit_given_s=time_limit_given_s)
        self._assemble()
        self._bounds()

    # ------------------------------------------------------------------ one element
    def _element_functions(self):
        """The element functions: loaded compiled from the cache (no symbolic derivation),
        else derived symbolically (and compiled into the cache when it is enabled)."""
        lay = self.layout
        terms = self.objective.instances()
        self.compiled: element_cache.CompiledElements | None = None
        directory = self._cache_directory()
        key = None
        if directory is not None:
            key = element_cache.key_of(self._element_key_material())
            entry = element_cache.load(directory, key)
            if entry is not None:
                self._use_compiled(entry)
        if self.compiled is None:
            self._symbolic_element_functions(terms)
            if directory is not None:
                entry = element_cache.store(directory, key, self._symbolic_functions(),
                                            self._element_record())
                if entry is not None and self._same_as_symbolic(entry):
                    self._use_compiled(entry)
        self._knot_functions(terms, h_of=lambda zk: zk[2 * lay.m] / lay.N if lay.n_time
                             else self.h)
        #: threads the mapped element functions run on
        self.threads = _THREADS if (_THREADS_ENV or self.compiled is None) else 1

    def _cache_directory(self) -> Path | None:
        option = self._cache_option
        if option is None:
            return None
        if isinstance(option, str) and option == "auto":
            return element_cache.cache_dir()
        return Path(option)

    def _element_key_material(self) -> dict:
        """Everything the element's expressions depend on (besides the code, which
        :func:`.element_cache.key_of` adds): mechanism, settings, h, objective, goal rows."""
        prob, dyn = self.problem, self.dynamics
        material = {
            "mechanism": dyn.fingerprint,
            "dynamics": f"{type(dyn).__module__}.{type(dyn).__qualname__}",
            "transcription": f"{type(self.transcription).__module__}."
                             f"{type(self.transcription).__qualname__}",
            "settings": {f.name: repr(getattr(self.settings, f.name))
                         for f in fields(self.settings)},
            "h_s": float(self.h).hex(), "n_time": self.layout.n_time,
            "n_param": int(self.n_param),
            "objective": [[name, float(w).hex()] for name, w in self.objective.terms],
            "joule_coefficient": float(prob.joule_coefficient).hex(),
            "tangent_goal": bool(self.tangent_goal),
        }
        if self.tangent_goal:  # the goal rows hold x_goal and the tangent basis as numbers
            material["goal"] = np.asarray(prob.x_goal, float).tobytes().hex()
            material["goal_basis"] = np.ascontiguousarray(self._goal_basis).tobytes().hex()
        return material

    def _symbolic_functions(self) -> list:
        return [self._f_g, self._f_cost, self._f_jac, self._f_grad, self._f_hess,
                self._f_x_tilde]

    def _element_record(self) -> dict:
        """What a cache hit needs instead of the symbolic build."""
        return {"groups": [[k, int(v)] for k, v in self._groups.items()],
                "ng_element": int(self.ng_element),
                "sparsity": {"jac": self._sp_jac.serialize(), "hess": self._sp_hess.serialize(),
                             "grad": self._sp_grad.serialize()}}

    def _use_compiled(self, entry: "element_cache.CompiledElements") -> None:
        meta, f = entry.meta, entry.functions
        self._f_g, self._f_cost = f["element_g"], f["element_cost"]
        self._f_jac, self._f_grad = f["element_jac"], f["element_grad"]
        self._f_hess, self._f_x_tilde = f["element_hess"], f["element_x_tilde"]
        self._groups = {k: int(v) for k, v in meta["groups"]}
        self.ng_element = int(meta["ng_element"])
        sp = {k: ca.Sparsity.deserialize(v) for k, v in meta["sparsity"].items()}
        self._sp_jac, self._sp_hess, self._sp_grad = sp["jac"], sp["hess"], sp["grad"]
        self.compiled = entry

    def _same_as_symbolic(self, entry: "element_cache.CompiledElements") -> bool:
        """A freshly compiled library against the symbolic functions at one random point
        (all six functions, relative 1e-12): a compiler that miscompiles is not used."""
        rng = np.random.default_rng(0)
        for sym in self._symbolic_functions():
            comp = entry.functions[sym.name()]
            args = [rng.uniform(-1.0, 1.0, sym.nnz_in(i)) for i in range(sym.n_in())]
            for a, b in zip(sym.call(args), comp.call(args), strict=True):
                a, b = np.array(a, float).ravel(), np.array(b, float).ravel()
                if not np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a).max(
                        initial=0.0))):
                    element_cache._warn(
                        f"compiled {sym.name()} ({entry.path}) differs from the symbolic "
                        f"function by {np.abs(a - b).max():.3g}: element functions stay "
                        "symbolic")
                    return False
        return True

    def _symbolic_element_functions(self, terms):
        lay, dyn, col = self.layout, self.dynamics, self.colloc
        n, m, nc, nx = lay.n, lay.m, lay.nc, lay.nx
        z = ca.SX.sym("z", lay.nz + lay.n_time)
        # h: a number, or T / N when the horizon is free (T is the element's last entry)
        h = z[lay.nz] / lay.N if lay.n_time else self.h
        pts, projected = [], []
        o_pp = 3 * n + m + nc
        for j in range(lay.Nc):
            o = nx + j * lay.stage
            pts.append((z[o: o + nx], z[o + nx: o + nx + n], z[o + nx + n: o + nx + n + m],
                        z[o + nx + n + m: o + o_pp]))
            if lay.n_pp:
                projected.append((z[o + o_pp: o + o_pp + nx], z[o + o_pp + nx: o + lay.stage]))
        mu = z[nx + lay.Nc * lay.stage: nx + lay.Nc * lay.stage + lay.n_mu]
        param = ca.SX.sym("p", self.n_param)
        ctx = ElementContext(z=z, xk=z[:nx], x_next=z[lay.nz - nx: lay.nz], points=pts,
                             projected=projected, mu=mu, h=h, param=param, n=n, nc=nc,
                             colloc=col, dynamics=dyn, settings=self.settings)
        groups = self.transcription.groups(ctx)
        if self.tangent_goal:  # Bordalba's "nullspace goal": only for the last element
            groups["goal"] = ca.DM(self._goal_basis.T) @ (ctx.x_next - ca.DM(self.problem.x_goal))
        self._groups = {k: v.numel() for k, v in groups.items()}
        g = ca.vertcat(*groups.values())
        taus = [p[2] for p in pts]
        c = self.problem.joule_coefficient
        cost = sum((t.element(taus, h, col, c) if w == 1.0 else w * t.element(taus, h, col, c))
                   for t, w in terms)  # Eq. (14) for the default objective
        sigma = ca.SX.sym("sigma")
        lam_g = ca.SX.sym("lam_g", g.numel())
        jac = ca.jacobian(g, z)
        grad = ca.gradient(cost, z)
        hess = ca.triu(ca.hessian(sigma * cost + ca.dot(lam_g, g), z)[0])
        self._sp_jac, self._sp_hess, self._sp_grad = jac.sparsity(), hess.sparsity(), grad.sparsity()
        # common subexpression elimination: the RNEA expressions of the Nc points share much
        # (element Jacobian 7900 -> 3800 SX instructions, Hessian 12522 -> 8840), and IPOPT
        # evaluates these functions every iteration (docs/performance.md). Above
        # CSE_MAX_INSTRUCTIONS a function is kept as derived: for the dual-Panda's element
        # (Hessian ~600k instructions) CSE took 24 s of a 30 s build and saved 3.5-7 %.
        zp = [z, param] if self.n_param else [z]
        self._f_g = _element_function("element_g", zp, g)
        self._f_cost = _element_function("element_cost", [z], cost)
        self._f_jac = _element_function("element_jac", zp, _nonzeros(jac))
        self._f_grad = _element_function("element_grad", [z], _nonzeros(grad))
        self._f_hess = _element_function("element_hess", zp + [sigma, lam_g], _nonzeros(hess))
        self._f_x_tilde = _element_function("element_x_tilde", [z], ctx.x_tilde())
        self.ng_element = g.numel()

    def _knot_functions(self, terms, h_of):
        """Objective terms across a knot: tau_{k-1,Nc} and tau_{k,1} (+ T), k = 1..N-1."""
        lay, m = self.layout, self.layout.m
        zk = ca.SX.sym("zk", 2 * m + lay.n_time)
        parts = [(t.across_knot(zk[:m], zk[m: 2 * m], h_of(zk), self.colloc), w)
                 for t, w in terms]
        parts = [(e, w) for e, w in parts if e is not None]
        self._f_knot = None
        if not parts or lay.N < 2:
            return
        cost = sum(e if w == 1.0 else w * e for e, w in parts)
        sigma = ca.SX.sym("sigma")
        grad = ca.gradient(cost, zk)
        hess = ca.triu(ca.hessian(sigma * cost, zk)[0])
        self._sp_knot_grad, self._sp_knot_hess = grad.sparsity(), hess.sparsity()
        self._f_knot = ca.Function("knot_cost", [zk], [cost])
        self._f_knot_grad = ca.Function("knot_grad", [zk], [_nonzeros(grad)])
        self._f_knot_hess = ca.Function("knot_hess", [zk, sigma], [_nonzeros(hess)])

    def group_rows(self, name: str) -> slice:
        """Rows of one constraint group within an element's g."""
        start = 0
        for key, size in self._groups.items():
            if key == name:
                return slice(start, start + size)
            start += size
        raise KeyError(name)

    # ------------------------------------------------------------------ index maps
    def _element_index(self) -> np.ndarray:
        """(nz [+1], N): the global index of every element variable (T last if free)."""
        lay = self.layout
        offsets = np.arange(lay.N) * lay.stride
        index = np.arange(lay.nz)[:, None] + offsets[None, :]
        if lay.n_time:
            index = np.vstack([index, np.full((1, lay.N), lay.time_index)])
        return index

    def _knot_index(self) -> np.ndarray:
        """(2m [+1], N-1): tau_{k-1,Nc}, tau_{k,1} (and T) for the knots k = 1..N-1."""
        lay = self.layout
        cols = [np.r_[lay.torques(k - 1, lay.Nc - 1), lay.torques(k, 0),
                      [lay.time_index] if lay.n_time else []] for k in range(1, lay.N)]
        return np.array(cols, int).T

    # ------------------------------------------------------------------ global scatter
    def _assemble(self):
        lay, N = self.layout, self.settings.N
        nge = self.ng_element
        keep = np.ones((N, nge), bool)
        for group in self.transcription.last_element_drops:
            if group in self._groups:
                keep[N - 1, self.group_rows(group)] = False  # x_N is fixed on the manifold
        if "goal" in self._groups:
            keep[: N - 1, self.group_rows("goal")] = False  # the goal rows of element N-1 only
        self._keep = keep
        flat_keep = keep.ravel()  # element-major, the order of vec(G) below
        row_of = -np.ones(N * nge, int)
        row_of[flat_keep] = np.arange(flat_keep.sum())
        self.ng = int(flat_keep.sum())
        index = self._element_index()
        nze = index.shape[0]

        w = ca.MX.sym("w", lay.nw)
        p = ca.MX.sym("p", N * self.n_param)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.ng)
        Z, P = self._element_arguments(w, p)

        def mapped(fun, *args, count=N):
            return _mapped_function(fun, count, self.threads)(*args)

        f, g = self._objective_and_constraints(self._f_g, self._f_cost, w, Z, P)

        def scatter(parts, nrow):
            """parts: (local sparsity, values (vec of K blocks), K, rows_fn, column index
            (nloc, K)); entries landing on one global position are summed."""
            rows, cols, src, vals, base = [], [], [], [], 0
            for sp_local, values, count, rows_fn, col_index in parts:
                r_loc, c_loc = sp_local.get_triplet()
                r_loc, c_loc = np.asarray(r_loc, int), np.asarray(c_loc, int)
                nnz = len(r_loc)
                for k in range(count):
                    rk = rows_fn(k, r_loc)
                    ok = rk >= 0
                    rows.append(rk[ok])
                    cols.append(col_index[c_loc[ok], k])
                    src.append(base + k * nnz + np.flatnonzero(ok))
                vals.append(values)
                base += count * nnz
            rows, cols, src = map(np.concatenate, (rows, cols, src))
            sp, mapping = ca.Sparsity.triplet(nrow, lay.nw, rows.tolist(), cols.tolist(), True)
            mapping = np.asarray(mapping, int).ravel()
            summer = ca.DM(ca.Sparsity.triplet(sp.nnz(), base, mapping.tolist(),
                                               src.tolist()), 1.0)
            return ca.MX(sp, ca.mtimes(summer, ca.vertcat(*vals))), sp

        jac_vals = ca.vec(mapped(self._f_jac, Z, *P))
        jac, self.jac_sparsity = scatter(
            [(self._sp_jac, jac_vals, N, lambda k, r: row_of[k * nge + r], index)], self.ng)
        grad_vals = ca.vec(mapped(self._f_grad, Z))
        grad_rows = self._sp_grad.get_triplet()[0]
        grad_sp = ca.Sparsity.triplet(1, nze, [0] * len(grad_rows), list(grad_rows))
        grad_parts = [(grad_sp, grad_vals, N, lambda k, r: np.zeros_like(r), index)]
        # multipliers back to elements: dropped rows get zero
        gather = ca.DM(ca.Sparsity.triplet(N * nge, self.ng, np.flatnonzero(flat_keep).tolist(),
                                           list(range(self.ng))), 1.0)
        lam_elements = ca.reshape(ca.mtimes(gather, lam_g), nge, N)
        hess_vals = ca.vec(mapped(self._f_hess, Z, *P, ca.repmat(lam_f, 1, N), lam_elements))
        hess_parts = [(self._sp_hess, hess_vals, N, lambda k, r: index[r, k], index)]
        if self._f_knot is not None:  # objective terms across the knots
            kidx, ZK = self._knot_arguments(w)
            K = N - 1
            krows = self._sp_knot_grad.get_triplet()[0]
            ksp = ca.Sparsity.triplet(1, kidx.shape[0], [0] * len(krows), list(krows))
            grad_parts.append((ksp, ca.vec(mapped(self._f_knot_grad, ZK, count=K)), K,
                               lambda k, r: np.zeros_like(r), kidx))
            hess_parts.append((self._sp_knot_hess,
                               ca.vec(mapped(self._f_knot_hess, ZK, ca.repmat(lam_f, 1, K),
                                             count=K)), K, lambda k, r: kidx[r, k], kidx))
        grad, _ = scatter(grad_parts, 1)
        hess, self.hess_sparsity = scatter(hess_parts, lay.nw)
        # IPOPT's f and g (compiled elements when available; CasADi cannot differentiate
        # them then: `nlp` below is the differentiable one)
        self.solver_nlp = ca.Function("nlp", [w, p], [f, g], ["x", "p"], ["f", "g"])
        self._nlp_symbolic = None if self.compiled is not None else self.solver_nlp
        self.jac_g = ca.Function("nlp_jac_g", [w, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
        self.grad_f = ca.Function("nlp_grad_f", [w, p], [f, grad], ["x", "p"],
                                  ["f", "grad_f_x"])
        self.hess_lag = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self._Z_fun = ca.Function("x_tilde_all", [w], [mapped(self._f_x_tilde, Z)])

    def _element_arguments(self, w, p):
        """MX element variables Z (nz [+1], N) and parameters [P] of w, p."""
        index = self._element_index()
        N = self.settings.N
        Z = ca.reshape(w[index.ravel(order="F").tolist()], index.shape[0], N)
        return Z, ([ca.reshape(p, self.n_param, N)] if self.n_param else [])

    def _knot_arguments(self, w):
        """The knot index (nk, N - 1) and the MX knot variables ZK it picks from w."""
        kidx = self._knot_index()
        return kidx, ca.reshape(w[kidx.ravel(order="F").tolist()], kidx.shape[0],
                                self.settings.N - 1)

    def _objective_and_constraints(self, f_g, f_cost, w, Z, P):
        """MX f and g of the whole NLP from the element functions ``f_g`` and ``f_cost``
        (the kept rows of every element; the knot terms added to f)."""
        N = self.settings.N
        threads = self.threads if f_g is self._f_g else _THREADS  # the lazy symbolic nlp
        G = ca.vec(_mapped_function(f_g, N, threads)(Z, *P))
        g = G[np.flatnonzero(self._keep.ravel()).tolist()]
        f = ca.sum2(_mapped_function(f_cost, N, threads)(Z))
        if self._f_knot is not None:
            f = f + ca.sum2(_mapped_function(self._f_knot, N - 1, threads)(
                self._knot_arguments(w)[1]))
        return f, g

    @property
    def nlp(self) -> ca.Function:
        """(x, p) -> (f, g), differentiable by CasADi's AD (symbolic element functions: with
        compiled ones they are derived here on first use, about 0.2 s). IPOPT is given
        ``solver_nlp`` (the same values, from the compiled functions when present)."""
        if self._nlp_symbolic is None:
            saved = {a: getattr(self, a) for a in _ELEMENT_ATTRS}
            try:
                self._symbolic_element_functions(self.objective.instances())
                f_g, f_cost = self._f_g, self._f_cost
            finally:
                for a, v in saved.items():
                    setattr(self, a, v)
            w = ca.MX.sym("w", self.layout.nw)
            p = ca.MX.sym("p", self.settings.N * self.n_param)
            f, g = self._objective_and_constraints(f_g, f_cost, w,
                                                   *self._element_arguments(w, p))
            self._nlp_symbolic = ca.Function("nlp", [w, p], [f, g], ["x", "p"], ["f", "g"])
        return self._nlp_symbolic

    # ------------------------------------------------------------------ bounds
    def _bounds(self):
        lay, prob, s = self.layout, self.problem, self.settings
        lbw, ubw = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        lbw[lay.knot(0)] = ubw[lay.knot(0)] = prob.x_start
        lbw[lay.knot(s.N)] = ubw[lay.knot(s.N)] = prob.x_goal
        if self.tangent_goal:  # x_N is held by the goal rows along the tangent space only
            lbw[lay.knot(s.N)], ubw[lay.knot(s.N)] = -np.inf, np.inf
        n = lay.n
        lim = prob.limits  # model limits (unless ignored) and the scalar bounds, +-inf if none
        x_lo, x_hi = np.r_[lim.q_lower, -lim.v_max], np.r_[lim.q_upper, lim.v_max]
        for k in range(s.N):
            if k > 0:  # interior knots; x_0 and x_N are fixed
                lbw[lay.knot(k)], ubw[lay.knot(k)] = x_lo, x_hi
            for j in range(s.Nc):
                o = lay.point(k, j)
                lbw[o: o + 2 * n], ubw[o: o + 2 * n] = x_lo, x_hi
                lbw[o + 3 * n: o + 3 * n + lay.m] = -lim.tau_max
                ubw[o + 3 * n: o + 3 * n + lay.m] = lim.tau_max
        if lay.n_time:
            lbw[-1], ubw[-1] = prob.horizon_range
        lbg, ubg = np.zeros((s.N, self.ng_element)), np.zeros((s.N, self.ng_element))
        for group in self.transcription.jump_groups:
            if group in self._groups:
                lbg[:, self.group_rows(group)] = -s.jump_bound
                ubg[:, self.group_rows(group)] = s.jump_bound
        self.lbw, self.ubw = lbw, ubw
        self.lbg, self.ubg = lbg.ravel()[self._keep.ravel()], ubg.ravel()[self._keep.ravel()]

    # ------------------------------------------------------------------ helpers
    def parameters(self, w0: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector p for a solve started from ``w0`` (empty unless the
        transcription has per-element constants: the local coordinates' chart bases)."""
        if not self.n_param:
            return np.zeros(0)
        return self.transcription.parameters(self, np.asarray(w0, float))

    def dynamics_constraint_jacobian_fun(self) -> ca.Function:
        """x -> d f_c / dx (2 nc, 2 n), numeric use (charts)."""
        if not hasattr(self, "_dfc"):
            x = ca.SX.sym("x", self.layout.nx)
            fc = self.dynamics.constraint_expr_fun()(x)
            self._dfc = ca.Function("dfc_dx", [x], [ca.jacobian(fc, x)])
        return self._dfc

    def mesh(self, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(h [s], knot times (N+1,), collocation times (N, Nc)) of a decision vector: the
        fixed mesh, or the one its free T scales to."""
        if not self.layout.n_time:
            return self.h, self.times_knots, self.times_points
        T = float(np.asarray(w).ravel()[-1])
        knots = np.linspace(0.0, T, self.settings.N + 1)
        h = T / self.settings.N
        return h, knots, knots[:-1, None] + h * self.colloc.tau[None, :]

    def objective_hessian_scale(self) -> float | None:
        """IPOPT's "hessian" objective scaling: 1 / (the objective's mean Hessian diagonal
        with respect to one torque sample), 1 / (2 (R/Kt^2) h mean_j w_j) for Joule heat;
        None (IPOPT's 1) when the objective does not involve the torques (minimum time)."""
        c = self.problem.joule_coefficient
        total = sum(w * t.torque_hessian(self.h, self.colloc, c)
                    for t, w in self.objective.instances())
        return 1.0 / total if total > 0 else None

    def objective_terms(self, w: np.ndarray) -> dict[str, float]:
        """The value of each objective term (unweighted) at a decision vector."""
        parts = self.layout.unpack(w)
        h, *_ = self.mesh(w)
        out = {}
        for term, _ in self.objective.instances():
            out[term.name] = term.value(parts["tau"], h, self.colloc,
                                        self.problem.joule_coefficient)
        return out

    def solution_report(self, w: np.ndarray) -> dict:
        """Summary entries of a solution that this module owns: ``objective`` (expression,
        weighted value, each term), ``horizon`` (T and whether it was free), ``limits`` (the
        largest use of each joint limit at the knots and collocation points, :mod:`.limits`),
        ``extra_rejections`` (limits the NLP had to keep and the solution breaks) and
        ``warnings`` (model limits broken while ignored), for :func:`result.acceptance`."""
        parts = self.layout.unpack(w)
        n = self.layout.n
        h, t_knots, t_points = self.mesh(w)
        times = np.concatenate([t_knots, t_points.ravel()])
        states = np.vstack([parts["x"], parts["X"].reshape(-1, 2 * n)])
        tau = parts["tau"].reshape(-1, self.layout.m)
        entry, rejections, warnings = limits_report(
            self.problem, times, states[:, :n], states[:, n:], tau, t_points.ravel())
        terms = self.objective_terms(w)
        weights = dict(self.objective.terms)
        lo, hi = self.problem.horizon_range
        horizon = {"T_s": float(t_knots[-1]), "free": bool(self.layout.n_time),
                   "bounds_s": [lo, hi] if self.layout.n_time else None}
        if self.layout.n_time and not lo * (1 + 1e-6) < t_knots[-1] < hi * (1 - 1e-6):
            warnings = warnings + [f"the free horizon T = {t_knots[-1]:.4g} s is at its bound "
                                   f"[{lo:g}, {hi:g}] s"]
        method = {"method": self.settings.method.value, "about": self.transcription.summary}
        if self.settings.method is Method.BAUMGARTE:
            method.update(alpha_per_s=self.settings.baumgarte_alpha,
                          beta_per_s2=self.settings.baumgarte_beta)
        mech = self.problem.mechanism
        gravity = {"vector_mps2": mech.gravity.tolist(), "text": describe_gravity(mech.gravity),
                   "reason": getattr(mech, "gravity_reason", None) or "as given to the loader"}
        return {"transcription": method, "gravity": gravity,
                "objective": {"expression": str(self.objective),
                              "value": float(sum(weights[k] * v for k, v in terms.items())),
                              "terms": terms},
                "horizon": horizon, "limits": entry, "extra_rejections": rejections,
                "warnings": warnings}

    def x_tilde(self, w: np.ndarray) -> np.ndarray:
        """(N, 2n): the unprojected quadrature end states x~_{k+1} of Eq. (18)."""
        return np.array(self._Z_fun(w)).T


#: what _symbolic_element_functions sets (restored after the lazy symbolic `nlp`)
_ELEMENT_ATTRS = ("_f_g", "_f_cost", "_f_jac", "_f_grad", "_f_hess", "_f_x_tilde", "_groups",
                  "ng_element", "_sp_jac", "_sp_hess", "_sp_grad")


def _cse_max_instructions() -> int:
    """FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS (default 100,000): the largest element function
    (SX instructions as derived) that common subexpression elimination is applied to."""
    raw = os.environ.get("FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS", "100000")
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS={raw!r} is not an integer") from None
    return value


def _element_function(name: str, inputs: list, output) -> ca.Function:
    """ca.Function(name, inputs, [output]), with CSE unless it has more than
    :func:`_cse_max_instructions` instructions (CSE's cost grows faster than the function)."""
    plain = ca.Function(name, inputs, [output])
    if plain.n_instructions() > _cse_max_instructions():
        return plain
    return ca.Function(name, inputs, [output], {"cse": True})


def _nonzeros(expr):
    return ca.vertcat(*expr.nonzeros()) if expr.nnz() else ca.SX.zeros(0)
