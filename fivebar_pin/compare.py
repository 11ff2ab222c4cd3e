"""One problem, every transcription: Bordalba et al.'s comparison and error measures.

Bordalba, Schoels, Ros, Porta, Diehl, "Direct collocation methods for trajectory optimization
in constrained robotic systems", IEEE T-RO 39(1), 2023 (code: errorAnalysis.m of
rbordalba/collocation_constrained_systems), judge a transcription by two errors of the
CONTINUOUS trajectory its solution defines:

    e_K(t) = |f_c(x(t))| = |[eta(q(t)); J(q(t)) v(t)]|        kinematic error [m, m/s]
    e_D(t) = |x_dot(t) - f(x(t), u(t))|                       dynamic error [rad/s, rad/s^2]
    E_K = (1/T) int_0^T e_K dt,  E_D = (1/T) int_0^T e_D dt   (trapezoid rule)

where x(t) is each method's OWN interpolant: in element k the polynomial of degree Nc through
the knot x_k and the collocation states X_kj (Bordalba's stateTrajectory.m, barycentric);
for local coordinates the polynomial of the chart coordinates y = U_k^T (x - x_k) mapped
back to the manifold (psi^-1: f_c(x) = 0, U_k^T (x - x_k) = y, by Newton), so its e_K is zero
(local2stateTrajectory.m). u(t) is the element's torque polynomial (Lagrange through the
collocation torques, as the NLP and the re-simulation use it; Bordalba's controls are first-
order holds). f is the constrained forward dynamics of Eq. (8), without any stabilisation.
The grid: a uniform ~1 ms grid, plus every knot, collocation time and each element's end
t_{k+1}^- (where a projection's jump shows), as in errorAnalysis.m.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from .dynamics import SymbolicDynamics
from .errors import FivebarPinError, ProblemError
from .ocp.collocation import CollocationScheme, collocation
from .ocp.transcription import BAUMGARTE_GAINS, Method, TranscriptionSettings
from .ocp.transcriptions import TRANSCRIPTIONS

GRID_DT = 1e-3  # [s] the uniform part of the error grid (Bordalba: hsim = 1e-3)
METHODS = tuple(m.value for m in TRANSCRIPTIONS)  # projection, plain, baumgarte, local
ROW_KEYS = ("method", "solved", "accepted", "iterations", "time_solve_s", "objective", "E_K",
            "E_D", "status", "reasons")


def _basis(nodes: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lagrange basis values and s-derivatives on ``nodes`` at points ``s``: (len(s), n) each."""
    n = len(nodes)
    vals = np.ones((len(s), n))
    ders = np.zeros((len(s), n))
    for j in range(n):
        others = np.delete(nodes, j)
        denom = np.prod(nodes[j] - others)
        factors = s[:, None] - others[None, :]
        vals[:, j] = np.prod(factors, axis=1) / denom
        for i in range(n - 1):  # product rule
            ders[:, j] += np.prod(np.delete(factors, i, axis=1), axis=1) / denom
    return vals, ders


class ErrorEvaluator:
    """Builds the numeric functions once per mechanism (f_c, its Jacobian, f(x, u))."""

    def __init__(self, dynamics: SymbolicDynamics):
        self.dynamics = dynamics
        x = ca.SX.sym("x", 2 * dynamics.nv)
        fc = dynamics.constraint_expr_fun()(x)
        self._fc = ca.Function("fc", [x], [fc])
        self._dfc = ca.Function("dfc", [x], [ca.jacobian(fc, x)])
        self._f = dynamics.forward_dynamics_fun()

    def _chart_states(self, xk, X, s_nodes, s, h):
        """Local coordinates: states and rates of the chart polynomial mapped to the manifold."""
        n2 = len(xk)
        DF = np.array(self._dfc(xk))
        nc2 = DF.shape[0]
        U = np.linalg.svd(DF)[2][nc2:].T if nc2 else np.eye(n2)  # tangent basis at x_k
        Y = np.vstack([np.zeros(U.shape[1]), (X - xk) @ U])
        vals, ders = _basis(s_nodes, s)
        xs_lin = vals @ np.vstack([xk, X])
        ys, yd = vals @ Y, ders @ Y / h
        xs, xd = np.empty_like(xs_lin), np.empty_like(xs_lin)
        for i, (x, y, ydot) in enumerate(zip(xs_lin, ys, yd, strict=True)):
            for _ in range(30):  # Newton on psi(x) = [f_c(x); U^T (x - x_k) - y] = 0
                r = np.r_[np.array(self._fc(x)).ravel(), U.T @ (x - xk) - y]
                A = np.vstack([np.array(self._dfc(x)), U.T])
                dx = np.linalg.solve(A, r)
                x = x - dx
                if np.max(np.abs(dx)) < 1e-14:
                    break
            A = np.vstack([np.array(self._dfc(x)), U.T])
            xs[i], xd[i] = x, np.linalg.solve(A, np.r_[np.zeros(nc2), ydot])
        return xs, xd

    def errors(self, result, scheme: CollocationScheme | str, method: Method | str,
               dt: float = GRID_DT) -> dict:
        """E_K, E_D (and the maxima) of a result (arrays as in :mod:`fivebar_pin.result`)."""
        method, scheme = Method(method), CollocationScheme(scheme)
        a = result.arrays
        t, tp = a["t"], a["t_points"]
        N, Nc = tp.shape
        col = collocation(scheme, Nc)
        nodes = np.r_[0.0, col.tau]
        x_knots = np.hstack([a["q"], a["v"]])
        T = t[-1] - t[0]
        grid = np.linspace(t[0], t[-1], max(int(round(T / dt)), 1) + 1)
        times, states, rates, torques = [], [], [], []
        for k in range(N):
            t0, t1 = t[k], t[k + 1]
            h = t1 - t0
            inside = grid[(grid > t0) & (grid < t1)]
            s = np.unique(np.r_[0.0, (inside - t0) / h, col.tau, 1.0])
            X = a["X_points"][k]
            if method is Method.LOCAL:
                xs, xd = self._chart_states(x_knots[k], X, nodes, s, h)
            else:
                vals, ders = _basis(nodes, s)
                values = np.vstack([x_knots[k], X])
                xs, xd = vals @ values, ders @ values / h
            u = _basis(col.tau, s)[0] @ a["tau_points"][k]
            times.append(t0 + h * s)
            states.append(xs)
            rates.append(xd)
            torques.append(u)
        times, states = np.concatenate(times), np.vstack(states)
        rates, torques = np.vstack(rates), np.vstack(torques)
        K = len(times)
        e_k = np.linalg.norm(np.array(self._fc.map(K)(states.T)).T, axis=1)
        f = np.array(self._f.map(K)(states.T, torques.T)[0]).T
        e_d = np.linalg.norm(rates - f, axis=1)
        return {"E_K": float(np.trapezoid(e_k, times) / T),
                "E_D": float(np.trapezoid(e_d, times) / T),
                "e_K_max": float(e_k.max()), "e_D_max": float(e_d.max()), "samples": K}


def compare(problem, methods=METHODS, settings: TranscriptionSettings | None = None,
            options=None, guess="auto", quiet: bool = True, time_limit_s: float | None = None,
            ) -> list[dict]:
    """Solve ``problem`` with each transcription of ``methods`` on the same mesh and guess
    rule; one row per method (keys :data:`ROW_KEYS` plus e_K_max, e_D_max, time_build_s).

    ``settings`` gives the mesh; each row's method is set here, and Baumgarte's gains
    (``settings.baumgarte_*``, which need ``method=Method.BAUMGARTE`` in ``settings``) are
    used, and recorded in its row, by the baumgarte row only.

    A method that cannot be built or solved still gets its row: ``solved`` False and the
    reason in ``reasons`` (never an exception for one method's failure); ``refused`` is True
    when the problem was refused as posed (a ProblemError, e.g. a time limit too short for
    its NLP) rather than failed.
    """
    from .planner import plan_switch

    settings = settings or TranscriptionSettings()
    evaluator = ErrorEvaluator(SymbolicDynamics(problem.mechanism))
    rows = []
    for name in methods:
        method = Method(name)
        own = {} if method is Method.BAUMGARTE else {  # each method with only what it uses
            "baumgarte_alpha": BAUMGARTE_GAINS[0], "baumgarte_beta": BAUMGARTE_GAINS[1]}
        s = replace(settings, method=method, **own,
                    project_points=settings.project_points and method is Method.PROJECTION)
        row = {"method": method.value, **s.gains(), "solved": False, "accepted": False,
               "iterations": None,
               "time_solve_s": None, "objective": None, "E_K": None, "E_D": None,
               "status": None, "reasons": []}
        t0 = time.perf_counter()
        try:
            result = plan_switch(problem, s, guess=guess, options=options, quiet=quiet,
                                 time_limit_s=time_limit_s)
        except FivebarPinError as exc:
            row.update(status="not solved", reasons=[f"{type(exc).__name__}: {exc}"],
                       refused=isinstance(exc, ProblemError))
            rows.append(row)
            continue
        sm = result.summary
        row.update(solved=bool(sm["solved"]), accepted=bool(sm["accepted"]),
                   iterations=sm["iterations"], time_solve_s=sm["time_solve_s"],
                   time_build_s=sm["time_build_s"], objective=sm["objective"]["value"],
                   status=sm["status"], reasons=list(sm["rejection_reasons"]),
                   strategy=sm["guess"].get("strategy"), r_p_m=sm["r_p_m"],
                   max_projection_jump=sm["max_projection_jump"])
        row.update(evaluator.errors(result, s.scheme, method))
        row["time_total_s"] = time.perf_counter() - t0
        if not quiet:
            print(f"{method.value}: {row['status']}, E_K {row['E_K']:.3g}, E_D {row['E_D']:.3g}",
                  file=sys.stderr)
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """The rows as a fixed-width table (one line each, reasons after)."""
    head = (f"{'method':11s} {'solved':6s} {'accepted':8s} {'iter':>5s} {'solve [s]':>9s} "
            f"{'objective':>11s} {'E_K':>9s} {'E_D':>9s}")
    lines = [head]

    def num(v, fmt):
        return format(v, fmt) if v is not None else "-"

    for r in rows:
        lines.append(f"{r['method']:11s} {str(r['solved']):6s} {str(r['accepted']):8s} "
                     f"{num(r['iterations'], '5d'):>5s} {num(r['time_solve_s'], '9.2f'):>9s} "
                     f"{num(r['objective'], '11.5g'):>11s} {num(r['E_K'], '9.2e'):>9s} "
                     f"{num(r['E_D'], '9.2e'):>9s}")
    for r in rows:
        if r["reasons"]:
            lines.append(f"{r['method']}: {'; '.join(r['reasons'])}")
    return "\n".join(lines)
