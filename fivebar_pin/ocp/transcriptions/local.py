"""Local coordinates on tangent-space charts at the knots (Bordalba's "local coordinates").

Bordalba (CollocationLocal.m, variable charts) collocates, in element k, the coordinates
y = U_k^T (x - x_k) of a chart centred at the knot x_k whose basis U_k (2n x n_y,
n_y = 2 (n - nc)) spans the tangent space of the manifold f_c(x) = 0 at x_k; every state is
tied to its coordinates by the chart map psi: y = U_k^T (x - x_k), f_c(x) = 0. Substituting y,
the element's rows are
    Eq. (15) at X_kj (the dynamics, as in every method),
    U_k^T (X_kj - x_k - h sum_i beta_ji x_dot_ki) = 0,  f_c(X_kj) = 0     (Eq. 16 in y)
    U_k^T (x_{k+1} - x~_{k+1}) = 0,  f_c(x_{k+1}) = 0                      (continuity in y)
so every collocation state and knot lies on the manifold, and the collocation equations hold
along the tangent space only (their normal part is what plain collocation drifts by).

The basis: U_k = P(x_k) U0_k, with P(x) = I - DF^T (DF DF^T)^-1 DF the orthogonal projector
onto the tangent space at x (DF = d f_c/dx) and U0_k a constant basis of the tangent space at
the INITIAL GUESS's knot k (the NLP parameters, computed by :meth:`Local.parameters` from
the starting point; Bordalba orthonormalises the guess's null-space basis against DF(x_k) in
the same way). U_k need not be orthonormal: U_k = Q R with R invertible, so U_k^T r = 0 holds
exactly when the orthonormal chart's Q^T r = 0 does. Rows of f_c are divided by
``length_scale``; the row for x_N is dropped (x_N is fixed on the manifold). The jump
|x_{k+1} - x~_{k+1}| to the quadrature end state of Eq. (18) (the part of the collocation
equations the charts leave free, in the normal direction) is bounded by ``jump_bound`` as for
the projection: without it the normal parts can act as the same free brake (verify.py). With
Radau (stiffly accurate) the continuity rows make x_{k+1} = X_kNc, so the bound is on the
normal part of the last point's Eq. (16).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ElementContext, Method, Transcription


class Local(Transcription):
    method = Method.LOCAL
    summary = "tangent-space charts at the knots (Bordalba's local coordinates)"
    last_element_drops = ("manifold",)
    jump_groups = ("jump",)

    def n_param(self, n: int, nc: int) -> int:
        return 2 * n * self._ny(n, nc)

    @staticmethod
    def _ny(n: int, nc: int) -> int:
        return 2 * (n - nc)

    def parameters(self, nlp, w0: np.ndarray) -> np.ndarray:
        """U0_k for k = 0..N-1: an orthonormal basis of null(d f_c/dx) at the knots of
        ``w0`` (SVD; the 2 nc largest singular directions span the normal space), stacked
        column-major element by element."""
        lay = nlp.layout
        n, nc = lay.n, lay.nc
        ny = self._ny(n, nc)
        dfc = nlp.dynamics_constraint_jacobian_fun()
        x = lay.unpack(w0)["x"]
        out = []
        for k in range(lay.N):
            DF = np.array(dfc(x[k]))
            _, _, vt = np.linalg.svd(DF)
            out.append(vt[2 * nc:].T.ravel(order="F") if nc else np.eye(2 * n).ravel(order="F"))
            assert out[-1].size == 2 * n * ny
        return np.concatenate(out) if out else np.zeros(0)

    def groups(self, ctx: ElementContext) -> dict:
        n, nc = ctx.n, ctx.nc
        ny = self._ny(n, nc)
        ls = ctx.settings.length_scale
        fc_fun = ctx.dynamics.constraint_expr_fun()
        U0 = ca.reshape(ctx.param, 2 * n, ny)
        if nc:  # U_k^T = U0^T P(x_k), formed once per element (one symbolic solve)
            DF = ca.jacobian(fc_fun(ctx.xk), ctx.xk)
            Ut = U0.T - (U0.T @ DF.T) @ ca.solve(DF @ DF.T, DF)
        else:
            Ut = U0.T

        def tangential(r):
            return Ut @ r
        rows = []
        for (X, *_), r in zip(ctx.points, ctx.collocation_residuals(), strict=True):
            rows += [tangential(r), fc_fun(X) / ls]
        return {"dyn": self.dynamics_rows(ctx), "col": ca.vertcat(*rows),
                "proj": tangential(ctx.x_next - ctx.x_end()),
                "manifold": fc_fun(ctx.x_next) / ls,
                "jump": ctx.x_next - ctx.x_tilde()}  # the Eq. (18) sum, also for Radau
