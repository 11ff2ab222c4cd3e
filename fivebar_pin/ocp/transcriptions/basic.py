"""Basic collocation of the index-1 DAE (Bordalba's "basic"; this project's "plain").

Eqs. (15)-(16) at the collocation points (the closure differentiated twice, J a + Jdot v = 0)
and continuity Eq. (17): x_{k+1} = x~_{k+1}. Nothing holds the states on eta = 0, J v = 0
between the fixed ends: they drift by the collocation's truncation error (docs/results.md).
"""

from __future__ import annotations

import casadi as ca

from .base import ElementContext, Method, Transcription


class Basic(Transcription):
    method = Method.PLAIN
    summary = "index-1 DAE, Eq. (17) continuity (Bordalba's basic): drifts"
    tangent_goal = True  # Bordalba's nullspace goal (CollocationNLP)
    # without the KKT refinement IPOPT needs 5-10 times the iterations here (Example 1, N = 100:
    # basic 169 instead of 35, Baumgarte 293 instead of 30; docs/performance.md, stop 15)
    fast_step = False
    checks_jump = False  # x_{k+1} = x~_{k+1} is a constraint: there is no jump to check

    def groups(self, ctx: ElementContext) -> dict:
        return {"dyn": self.dynamics_rows(ctx),
                "col": ca.vertcat(*ctx.collocation_residuals()),
                "proj": ctx.x_next - ctx.x_end()}  # Eq. (17)
