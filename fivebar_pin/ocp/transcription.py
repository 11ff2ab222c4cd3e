"""How the problem is discretised: Gauss-Radau (or -Legendre) collocation, with or without
projection of each element's end state onto the closure manifold (paper Eqs. 14-20).

Mesh: N elements of length h = T / N, Nc collocation points per element at t_kj = t_k + h tau_j.

Decision variables, element by element (so that element k's variables z_k are contiguous):
    w = [x_0,  S_0, mu_1, x_1,  S_1, mu_2, x_2,  ...,  S_{N-1}, mu_N, x_N]
    S_k = [X_k1, a_k1, tau_k1, lam_k1,  ...,  X_kNc, a_kNc, tau_kNc, lam_kNc]
    z_k = [x_k, S_k, mu_{k+1}, x_{k+1}]
with X_kj = [q; v] the state at a collocation point, a_kj its acceleration, tau_kj the
actuator torques and lam_kj the loop forces. Constraints of element k:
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
Objective Eq. (14): (R/Kt^2) sum_k h sum_j w_j tau_kj^T tau_kj.
x_0 and x_N are fixed by variable bounds; Eq. (20) is dropped for x_N, which is given on
the manifold (keeping it would make the constraint Jacobian rank-deficient).

Derivatives. Every element has the same equations, so the Jacobian of the constraints and
the Hessian of the Lagrangian of ONE element are derived once (CasADi SX), evaluated for all
elements by ``Function.map``, and scattered into the global sparse matrices by fixed index
maps (summing where consecutive elements share the knot x_{k+1}). IPOPT is handed these as
the ``jac_g``, ``grad_f`` and ``hess_lag`` functions of ``nlpsol``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import Enum

import casadi as ca
import numpy as np

from ..dynamics import SymbolicDynamics
from ..verify import ACCEPT_JUMP
from .budget import ResourceEstimate, check_budget, estimate
from .collocation import Collocation, CollocationScheme, collocation
from .limits import limits_report
from .problem import SwitchProblem

# element functions are evaluated on this many threads (FIVEBAR_PIN_THREADS overrides)
_THREADS = int(os.environ.get("FIVEBAR_PIN_THREADS", max(1, min(os.cpu_count() or 1, 4))))


MAX_NC = 10  # collocation points per element: beyond this the nodes' weights lose accuracy


class Method(Enum):
    """Transcription of the closure constraints."""

    PROJECTION = "projection"  # Eqs. (18)-(20): knot states projected onto the manifold
    PLAIN = "plain"  # Eq. (17): plain collocation, drifts off the manifold


@dataclass(frozen=True)
class TranscriptionSettings:
    """Mesh and method.

    Attributes:
        method: projection (the paper) or plain collocation.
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
    """

    method: Method = Method.PROJECTION
    N: int = 100
    Nc: int = 4
    scheme: CollocationScheme = CollocationScheme.RADAU
    jump_bound: float = ACCEPT_JUMP
    length_scale: float = 0.05
    project_points: bool = False

    def __post_init__(self):
        for name in ("N", "Nc"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        if self.N < 1 or not 1 <= self.Nc <= MAX_NC:
            raise ValueError(f"N must be >= 1 and Nc within 1..{MAX_NC}, got N={self.N}, "
                             f"Nc={self.Nc}")
        if not isinstance(self.method, Method) or not isinstance(self.scheme, CollocationScheme):
            raise ValueError(f"method must be a Method and scheme a CollocationScheme, got "
                             f"{self.method!r}, {self.scheme!r}")
        for name in ("jump_bound", "length_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.project_points and self.method is not Method.PROJECTION:
            raise ValueError("project_points needs the projection method")


@dataclass(frozen=True, eq=False)
class Layout:
    """Index bookkeeping of the decision vector (see the module docstring)."""

    n: int  # nv
    m: int  # actuators
    nc: int  # closure rows
    N: int
    Nc: int
    n_mu: int  # 2 nc for projection, 0 for plain
    n_pp: int = 0  # per point: Xp (2n) and nu (2nc) when collocation states are projected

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
    def nz(self) -> int:  # element variables z_k
        return self.nx + self.stride

    @property
    def nw(self) -> int:
        return self.nx + self.N * self.stride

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

    def unpack(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """Decision vector -> arrays: x (N+1, 2n), X (N, Nc, 2n), a, tau, lam, mu."""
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
        return out

    def pack(self, x, X, a, tau, lam, mu=None, Xp=None, nu=None) -> np.ndarray:
        """Inverse of :meth:`unpack` (projected points default to Xp = X, nu = 0)."""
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
        return w


class CollocationNLP:
    """The NLP of a :class:`SwitchProblem` under :class:`TranscriptionSettings`.

    After construction: ``nlp`` (Function (x, p) -> (f, g)), ``jac_g``, ``grad_f``,
    ``hess_lag`` (the nlpsol custom derivative functions), bounds ``lbw, ubw, lbg, ubg``,
    ``layout``, ``times`` of knots and collocation points, and ``resources``, the memory and
    time estimate of :mod:`.budget`. Before anything of size N is built, that estimate is
    checked (:func:`.budget.check_budget`: ProblemError if the NLP would not fit in memory,
    or ``time_limit_s`` [s] could not hold its first iterations).
    """

    def __init__(self, problem: SwitchProblem, settings: TranscriptionSettings,
                 dynamics: SymbolicDynamics | None = None, time_limit_s: float | None = None,
                 check_resources: bool = True):
        self.problem = problem
        self.settings = settings
        mech = problem.mechanism
        self.dynamics = dynamics or SymbolicDynamics(mech)
        self.colloc: Collocation = collocation(settings.scheme, settings.Nc)
        projection = settings.method is Method.PROJECTION
        nc = mech.n_constraints
        self.layout = Layout(mech.nv, mech.n_actuated, nc, settings.N, settings.Nc,
                             2 * nc if projection else 0,
                             2 * mech.nv + 2 * nc if settings.project_points else 0)
        self.h = problem.horizon / settings.N
        self.times_knots = np.linspace(0.0, problem.horizon, settings.N + 1)
        self.times_points = self.times_knots[:-1, None] + self.h * self.colloc.tau[None, :]
        self._element_functions()
        self.resources: ResourceEstimate = estimate(
            settings.N, self._sp_jac.nnz() + self._sp_hess.nnz())
        if check_resources:
            check_budget(self.resources, time_limit_s)
        self._assemble()
        self._bounds()

    # ------------------------------------------------------------------ one element
    def _element_functions(self):
        lay, dyn, col, h = self.layout, self.dynamics, self.colloc, self.h
        n, m, nc, nx = lay.n, lay.m, lay.nc, lay.nx
        s = self.settings
        z = ca.SX.sym("z", lay.nz)
        xk = z[:nx]
        implicit = dyn.implicit_dynamics_fun()
        pts, projected = [], []
        o_pp = 3 * n + m + nc
        for j in range(lay.Nc):
            o = nx + j * lay.stage
            pts.append((z[o: o + nx], z[o + nx: o + nx + n], z[o + nx + n: o + nx + n + m],
                        z[o + nx + n + m: o + o_pp]))
            if lay.n_pp:
                projected.append((z[o + o_pp: o + o_pp + nx], z[o + o_pp + nx: o + lay.stage]))
        mu = z[nx + lay.Nc * lay.stage: nx + lay.Nc * lay.stage + lay.n_mu]
        x_next = z[lay.nz - nx:]
        # the states where the dynamics hold: X itself, or its projection Xp
        dyn_states = [p[0] for p in projected] if lay.n_pp else [p[0] for p in pts]
        xdots = [ca.vertcat(Xd[n:], a) for Xd, (_, a, _, _) in zip(dyn_states, pts, strict=True)]
        rows_dyn, rows_col = [], []
        for j, ((X, a, tau, lam), Xd) in enumerate(zip(pts, dyn_states, strict=True)):
            r_dyn, r_acc = implicit(Xd[:n], Xd[n:], a, tau, lam)
            rows_dyn += [r_dyn, r_acc]  # Eq. (15)
            rows_col.append(X - xk - h * sum(col.beta[j, i] * xdots[i] for i in range(lay.Nc)))
        x_tilde = xk + h * sum(col.w[j] * xdots[j] for j in range(lay.Nc))  # Eq. (18)
        # Radau IIA is stiffly accurate (tau_Nc = 1, beta_Nc,i = w_i): Eq. (16) at the last
        # point already states X_kNc = x~_{k+1}. The rows below then use X_kNc, one nonzero
        # per row where the sum has Nc + 1 (x_k and the Nc point derivatives): the same NLP
        # with a sparser Jacobian, which cuts the fill of IPOPT's KKT factorisation
        # (docs/performance.md). Legendre keeps Eq. (18).
        stiffly_accurate = bool(np.isclose(col.tau[-1], 1.0) and np.allclose(col.beta[-1], col.w))
        x_end = pts[-1][0] if stiffly_accurate else x_tilde
        groups = {"dyn": ca.vertcat(*rows_dyn), "col": ca.vertcat(*rows_col)}
        if lay.n_pp:
            fc_fun = dyn.constraint_expr_fun()
            radau = s.scheme is CollocationScheme.RADAU
            rows_pp, rows_ppm, rows_ppj = [], [], []
            for j, ((X, *_), (Xp, nu)) in enumerate(zip(pts, projected, strict=True)):
                if radau and j == lay.Nc - 1:  # X_kNc = x~_{k+1}: its projection is x_{k+1}
                    rows_pp.append(Xp - x_next)
                    rows_ppm.append(nu)
                else:
                    fc_p = fc_fun(Xp)
                    rows_pp.append(Xp - X - ca.jacobian(fc_p, Xp).T @ nu)
                    rows_ppm.append(fc_p / s.length_scale)
                rows_ppj.append(Xp - X)
            groups["point_proj"] = ca.vertcat(*rows_pp)
            groups["point_manifold"] = ca.vertcat(*rows_ppm)
            groups["point_jump"] = ca.vertcat(*rows_ppj)
        if s.method is Method.PROJECTION:
            fc = dyn.constraint_expr_fun()(x_next)
            dfc = ca.jacobian(fc, x_next)
            groups["proj"] = x_next - x_end - dfc.T @ mu  # Eq. (19)
            groups["manifold"] = fc / s.length_scale  # Eq. (20)
            groups["jump"] = x_next - x_end
        else:
            groups["proj"] = x_next - x_end  # Eq. (17)
        self._groups = {k: v.numel() for k, v in groups.items()}
        g = ca.vertcat(*groups.values())
        cost = self.problem.joule_coefficient * h * sum(
            col.w[j] * ca.sumsqr(pts[j][2]) for j in range(lay.Nc))  # Eq. (14)
        sigma = ca.SX.sym("sigma")
        lam_g = ca.SX.sym("lam_g", g.numel())
        jac = ca.jacobian(g, z)
        grad = ca.gradient(cost, z)
        hess = ca.triu(ca.hessian(sigma * cost + ca.dot(lam_g, g), z)[0])
        self._sp_jac, self._sp_hess, self._sp_grad = jac.sparsity(), hess.sparsity(), grad.sparsity()

        def nz(expr):
            return ca.vertcat(*expr.nonzeros()) if expr.nnz() else ca.SX.zeros(0)

        # common subexpression elimination: the RNEA expressions of the Nc points share much
        # (element Jacobian 7900 -> 3800 SX instructions, Hessian 12522 -> 8840), and IPOPT
        # evaluates these functions every iteration (docs/performance.md)
        cse = {"cse": True}
        self._f_g = ca.Function("element_g", [z], [g], cse)
        self._f_cost = ca.Function("element_cost", [z], [cost], cse)
        self._f_jac = ca.Function("element_jac", [z], [nz(jac)], cse)
        self._f_grad = ca.Function("element_grad", [z], [nz(grad)], cse)
        self._f_hess = ca.Function("element_hess", [z, sigma, lam_g], [nz(hess)], cse)
        self._f_x_tilde = ca.Function("element_x_tilde", [z], [x_tilde], cse)
        self.ng_element = g.numel()

    def group_rows(self, name: str) -> slice:
        """Rows of one constraint group within an element's g."""
        start = 0
        for key, size in self._groups.items():
            if key == name:
                return slice(start, start + size)
            start += size
        raise KeyError(name)

    # ------------------------------------------------------------------ global scatter
    def _assemble(self):
        lay, N = self.layout, self.settings.N
        nge = self.ng_element
        keep = np.ones((N, nge), bool)
        if "manifold" in self._groups:
            keep[N - 1, self.group_rows("manifold")] = False  # x_N is fixed on the manifold
        self._keep = keep
        flat_keep = keep.ravel()  # element-major, the order of vec(G) below
        row_of = -np.ones(N * nge, int)
        row_of[flat_keep] = np.arange(flat_keep.sum())
        self.ng = int(flat_keep.sum())
        offsets = np.arange(N) * lay.stride
        index = (np.arange(lay.nz)[:, None] + offsets[None, :]).ravel(order="F")

        w = ca.MX.sym("w", lay.nw)
        p = ca.MX.sym("p", 0)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.ng)
        Z = ca.reshape(w[index.tolist()], lay.nz, N)

        def mapped(fun, *args):
            return fun.map(N, "thread", _THREADS)(*args)

        G = ca.vec(mapped(self._f_g, Z))
        g = G[np.flatnonzero(flat_keep).tolist()]
        f = ca.sum2(mapped(self._f_cost, Z))

        def scatter(sp_local, values, nrow, rows_fn, symmetric=False):
            r_loc, c_loc = sp_local.get_triplet()
            r_loc, c_loc = np.asarray(r_loc), np.asarray(c_loc)
            rows, cols, src = [], [], []
            nnz = len(r_loc)
            for k in range(N):
                rk = rows_fn(k, r_loc)
                ok = rk >= 0
                rows.append(rk[ok])
                cols.append(c_loc[ok] + offsets[k])
                src.append(k * nnz + np.flatnonzero(ok))
            rows, cols, src = map(np.concatenate, (rows, cols, src))
            sp, mapping = ca.Sparsity.triplet(nrow, lay.nw, rows.tolist(), cols.tolist(), True)
            mapping = np.asarray(mapping, int).ravel()
            summer = ca.DM(ca.Sparsity.triplet(sp.nnz(), N * nnz, mapping.tolist(),
                                               src.tolist()), 1.0)
            return ca.MX(sp, ca.mtimes(summer, values)), sp

        jac_vals = ca.vec(mapped(self._f_jac, Z))
        jac, self.jac_sparsity = scatter(self._sp_jac, jac_vals, self.ng,
                                         lambda k, r: row_of[k * nge + r])
        grad_vals = ca.vec(mapped(self._f_grad, Z))
        grad_rows = self._sp_grad.get_triplet()[0]
        grad_sp = ca.Sparsity.triplet(1, lay.nz, [0] * len(grad_rows), list(grad_rows))
        grad, _ = scatter(grad_sp, grad_vals, 1, lambda k, r: np.zeros_like(r))
        # multipliers back to elements: dropped rows get zero
        gather = ca.DM(ca.Sparsity.triplet(N * nge, self.ng, np.flatnonzero(flat_keep).tolist(),
                                           list(range(self.ng))), 1.0)
        lam_elements = ca.reshape(ca.mtimes(gather, lam_g), nge, N)
        hess_vals = ca.vec(self._f_hess.map(N, "thread", _THREADS)(Z, ca.repmat(lam_f, 1, N),
                                                        lam_elements))
        hess_local_rows = lambda k, r: r + offsets[k]  # noqa: E731
        hess, self.hess_sparsity = scatter(self._sp_hess, hess_vals, lay.nw, hess_local_rows)
        self.nlp = ca.Function("nlp", [w, p], [f, g], ["x", "p"], ["f", "g"])
        self.jac_g = ca.Function("nlp_jac_g", [w, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
        self.grad_f = ca.Function("nlp_grad_f", [w, p], [f, grad], ["x", "p"],
                                  ["f", "grad_f_x"])
        self.hess_lag = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self._Z_fun = ca.Function("x_tilde_all", [w], [mapped(self._f_x_tilde, Z)])

    # ------------------------------------------------------------------ bounds
    def _bounds(self):
        lay, prob, s = self.layout, self.problem, self.settings
        lbw, ubw = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        lbw[lay.knot(0)] = ubw[lay.knot(0)] = prob.x_start
        lbw[lay.knot(s.N)] = ubw[lay.knot(s.N)] = prob.x_goal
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
        lbg, ubg = np.zeros((s.N, self.ng_element)), np.zeros((s.N, self.ng_element))
        for group in ("jump", "point_jump"):
            if group in self._groups:
                lbg[:, self.group_rows(group)] = -s.jump_bound
                ubg[:, self.group_rows(group)] = s.jump_bound
        self.lbw, self.ubw = lbw, ubw
        self.lbg, self.ubg = lbg.ravel()[self._keep.ravel()], ubg.ravel()[self._keep.ravel()]

    # ------------------------------------------------------------------ helpers
    def solution_report(self, w: np.ndarray) -> dict:
        """Summary entries of a solution that this module owns: ``limits`` (the largest use
        of each joint limit at the knots and collocation points, :mod:`.limits`),
        ``extra_rejections`` (limits the NLP had to keep and the solution breaks) and
        ``warnings`` (model limits broken while ignored), for :func:`result.acceptance`."""
        parts = self.layout.unpack(w)
        n = self.layout.n
        times = np.concatenate([self.times_knots, self.times_points.ravel()])
        states = np.vstack([parts["x"], parts["X"].reshape(-1, 2 * n)])
        tau = parts["tau"].reshape(-1, self.layout.m)
        entry, rejections, warnings = limits_report(
            self.problem, times, states[:, :n], states[:, n:], tau, self.times_points.ravel())
        return {"limits": entry, "extra_rejections": rejections, "warnings": warnings}

    def x_tilde(self, w: np.ndarray) -> np.ndarray:
        """(N, 2n): the unprojected quadrature end states x~_{k+1} of Eq. (18)."""
        return np.array(self._Z_fun(w)).T
