"""Projection (the paper's method, Eqs. 14-20; Bordalba's "projection" transcription).

Per element, after the collocation rows of Eqs. (15)-(16):
    Eq. (19):  x_{k+1} = x~_{k+1} + (d f_c/dx)(x_{k+1})^T mu_{k+1}
    Eq. (20):  f_c(x_{k+1}) = 0            (dropped for x_N, which is fixed on the manifold)
    jump:      |x_{k+1} - x~_{k+1}|_inf <= jump_bound
(Bordalba instead penalises the jump in the cost and bounds mu in [-1, 1]; the bound here
keeps the projection from acting as a brake or a jump to another branch, verify.py.)
With ``project_points`` the collocation states are projected too (Bordalba's variant).
"""

from __future__ import annotations

import casadi as ca

from .base import ElementContext, Method, Transcription


class Projection(Transcription):
    method = Method.PROJECTION
    summary = "paper Eqs. (18)-(20): knots projected onto the manifold"
    last_element_drops = ("manifold",)

    @property
    def jump_groups(self):
        return ("point_jump", "jump") if self.settings.project_points else ("jump",)

    def n_mu(self, n: int, nc: int) -> int:
        return 2 * nc

    def groups(self, ctx: ElementContext) -> dict:
        out = {"dyn": self.dynamics_rows(ctx),
               "col": ca.vertcat(*ctx.collocation_residuals())}
        if ctx.projected:
            out.update(self.point_projection_groups(ctx))
        x_end = ctx.x_end()
        fc = ctx.dynamics.constraint_expr_fun()(ctx.x_next)
        dfc = ca.jacobian(fc, ctx.x_next)
        out["proj"] = ctx.x_next - x_end - dfc.T @ ctx.mu  # Eq. (19)
        out["manifold"] = fc / ctx.settings.length_scale  # Eq. (20)
        out["jump"] = ctx.x_next - x_end
        return out
