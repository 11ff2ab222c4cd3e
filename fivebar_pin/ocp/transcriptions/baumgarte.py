"""Baumgarte stabilisation of the index-1 DAE (Bordalba's "Baumgarte").

The acceleration-level closure J a + Jdot v = 0 of Eq. (15) is replaced, at every collocation
point, by
    J a + Jdot v + alpha J v + beta eta = 0,
so that the drift obeys eta'' + alpha eta' + beta eta = 0 and decays instead of growing.
Bordalba (CollocationProjection.m, after Blajer 2011) uses alpha = 2 [1/s] and
beta = 0.5 [1/s^2]; both are ``TranscriptionSettings.baumgarte_alpha`` / ``_beta``.
Continuity is Eq. (17), as in basic collocation. Note the gains act in the units of eta
(metres for a point loop), so they weigh position and velocity drift as written.
"""

from __future__ import annotations

import casadi as ca

from .base import ElementContext, Method, Transcription


class Baumgarte(Transcription):
    method = Method.BAUMGARTE
    summary = "index-1 DAE with Baumgarte's stabilised closure (alpha, beta)"
    tangent_goal = True  # Bordalba's nullspace goal (CollocationNLP)
    # without the KKT refinement IPOPT needs 5-10 times the iterations here (Example 1, N = 100:
    # basic 169 instead of 35, Baumgarte 293 instead of 30; docs/performance.md, stop 15)
    fast_step = False

    def groups(self, ctx: ElementContext) -> dict:
        fc_fun = ctx.dynamics.constraint_expr_fun()
        alpha, beta = self.settings.baumgarte_alpha, self.settings.baumgarte_beta
        nc = ctx.nc

        def stabilised(q, v, r_acc):
            fc = fc_fun(ca.vertcat(q, v))  # [eta; J v]
            return r_acc + alpha * fc[nc:] + beta * fc[:nc]

        return {"dyn": self.dynamics_rows(ctx, stabilised),
                "col": ca.vertcat(*ctx.collocation_residuals()),
                "proj": ctx.x_next - ctx.x_end()}  # Eq. (17)
