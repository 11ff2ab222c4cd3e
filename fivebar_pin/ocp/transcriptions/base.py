"""What every transcription shares: the element's symbols and the rows built from them.

A transcription turns ONE mesh element into constraint groups (named blocks of rows). The
NLP assembly (:mod:`fivebar_pin.ocp.transcription`) derives each element's Jacobian and
Lagrangian Hessian once and maps them over the mesh, whatever the transcription. Element k
sees (:class:`ElementContext`):

    z_k = [x_k, S_k, mu_{k+1}, x_{k+1}] (+ T when the horizon is free)
    S_k = [X_kj, a_kj, tau_kj, lam_kj (, Xp_kj, nu_kj)]  for j = 1..Nc

and, for transcriptions that need them, per-element constants p_k (e.g. a chart basis),
passed as the NLP's parameter vector. Notation as in the paper (Ramesh, Wensing, Plecnik)
and in Bordalba, Schoels, Ros, Porta, Diehl, "Direct collocation methods for trajectory
optimization in constrained robotic systems", IEEE T-RO 39(1), 2023 ("Bordalba"):
f_c(x) = [eta(q); J(q) v] (paper Eq. 10, Bordalba's F(x) = [Phi; Phi_dot]).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar

import casadi as ca
import numpy as np


class Method(Enum):
    """Transcription of the closure constraints (one registry entry each)."""

    PROJECTION = "projection"  # paper Eqs. (18)-(20): knots projected onto the manifold
    PLAIN = "plain"  # Eq. (17): index-1 DAE collocation, drifts (Bordalba's "basic")
    BASIC = "plain"  # alias: Bordalba's name for the same transcription
    BAUMGARTE = "baumgarte"  # index-1 DAE with Baumgarte's stabilised acceleration rows
    LOCAL = "local"  # tangent-space charts at the knots (Bordalba's local coordinates)

    @classmethod
    def _missing_(cls, value):
        if value == "basic":
            return cls.PLAIN
        return None


@dataclass(eq=False)
class ElementContext:
    """The symbols of one element and what is derived from them (built once per NLP).

    Attributes:
        z: (nz [+1],) the element's decision variables (SX), T last when the horizon is free.
        xk, x_next: knot states x_k, x_{k+1} (2n,).
        points: per collocation point (X, a, tau, lam).
        projected: per point (Xp, nu) when collocation states are projected, else [].
        mu: projection multipliers mu_{k+1} (n_mu,).
        h: element length [s], a float or an SX expression (T / N).
        param: per-element constants p_k (SX, possibly empty).
        dyn_states: the states where the dynamics are evaluated (X or Xp).
        xdots: x_dot = [v; a] at those states, per point.
    """

    z: ca.SX
    xk: ca.SX
    x_next: ca.SX
    points: list
    projected: list
    mu: ca.SX
    h: object
    param: ca.SX
    n: int
    nc: int
    colloc: object
    dynamics: object
    settings: object
    dyn_states: list = field(default_factory=list)
    xdots: list = field(default_factory=list)

    def __post_init__(self):
        self.dyn_states = ([p[0] for p in self.projected] if self.projected
                           else [p[0] for p in self.points])
        self.xdots = [ca.vertcat(Xd[self.n:], a)
                      for Xd, (_, a, _, _) in zip(self.dyn_states, self.points, strict=True)]

    @property
    def stiffly_accurate(self) -> bool:
        """Radau IIA: tau_Nc = 1 and beta_Nc,i = w_i, so Eq. (16) at the last point is the
        quadrature end state of Eq. (18): X_kNc = x~_{k+1}."""
        col = self.colloc
        return bool(np.isclose(col.tau[-1], 1.0) and np.allclose(col.beta[-1], col.w))

    def x_tilde(self):
        """Eq. (18): x~_{k+1} = x_k + h sum_j w_j x_dot_kj."""
        col = self.colloc
        return self.xk + self.h * sum(col.w[j] * self.xdots[j] for j in range(len(self.points)))

    def x_end(self):
        """x~_{k+1} as the rows use it: X_kNc for Radau (one nonzero per row, a sparser
        Jacobian; docs/performance.md), else the Eq. (18) sum."""
        return self.points[-1][0] if self.stiffly_accurate else self.x_tilde()

    def collocation_residuals(self) -> list:
        """Eq. (16) per point: X_kj - x_k - h sum_i beta_ji x_dot_ki (2n,)."""
        col = self.colloc
        Nc = len(self.points)
        return [X - self.xk - self.h * sum(col.beta[j, i] * self.xdots[i] for i in range(Nc))
                for j, (X, *_) in enumerate(self.points)]


class Transcription(ABC):
    """One way to discretise the closure constraints (a registry entry).

    Subclasses say which extra variables they need (``n_mu``), build an element's constraint
    groups (``groups``), and name the groups whose rows are bounds |row| <= jump_bound
    (``jump_groups``) and those dropped for the last element because x_N is fixed on the
    manifold (``last_element_drops``).
    """

    method: ClassVar[Method]
    summary: ClassVar[str]  # one line for tables and --help
    jump_groups: ClassVar[tuple[str, ...]] = ()
    last_element_drops: ClassVar[tuple[str, ...]] = ()
    checks_jump: ClassVar[bool] = True  # verify |x_{k+1} - x~_{k+1}| (every method but basic)
    tangent_goal: ClassVar[bool] = False  # x_N fixed along the goal's tangent space only
    #: IPOPT's fast step (SolverOptions.fast_step) suits this method; False: its solves keep
    #: the KKT refinement whatever the options say (the summary's solver_options.fast_step)
    fast_step: ClassVar[bool] = True

    def __init__(self, settings):
        self.settings = settings

    def n_mu(self, n: int, nc: int) -> int:
        """Multipliers per element (projection: 2 nc)."""
        return 0

    def n_param(self, n: int, nc: int) -> int:
        """Per-element constants p_k (local coordinates: a chart basis)."""
        return 0

    def parameters(self, nlp, w0: np.ndarray) -> np.ndarray:
        """The NLP parameter vector for a solve from ``w0`` (empty unless n_param > 0)."""
        return np.zeros(0)

    @abstractmethod
    def groups(self, ctx: ElementContext) -> dict:
        """Constraint groups of one element, in row order: name -> SX column."""

    # ------------------------------------------------------------------ shared rows
    @staticmethod
    def dynamics_rows(ctx: ElementContext, acceleration_rows=None):
        """Eq. (15): M a + C v + G - B tau - J^T lam = 0 and the closure at acceleration level
        (J a + Jdot v = 0, or ``acceleration_rows(q, v, a)`` in its place), per point."""
        implicit = ctx.dynamics.implicit_dynamics_fun()
        n = ctx.n
        rows = []
        for (_, a, tau, lam), Xd in zip(ctx.points, ctx.dyn_states, strict=True):
            r_dyn, r_acc = implicit(Xd[:n], Xd[n:], a, tau, lam)
            if acceleration_rows is not None:
                r_acc = acceleration_rows(Xd[:n], Xd[n:], r_acc)
            rows += [r_dyn, r_acc]
        return ca.vertcat(*rows)

    @staticmethod
    def point_projection_groups(ctx: ElementContext) -> dict:
        """Projected collocation states (Bordalba's projection of every collocation point):
        Xp_kj = X_kj + (d f_c/dx)(Xp_kj)^T nu_kj, f_c(Xp_kj) = 0; for Radau the last point's
        projection is the knot x_{k+1} itself (Xp = x_{k+1}, nu = 0)."""
        fc_fun = ctx.dynamics.constraint_expr_fun()
        from ..collocation import CollocationScheme

        radau = ctx.settings.scheme is CollocationScheme.RADAU
        rows_pp, rows_ppm, rows_ppj = [], [], []
        Nc = len(ctx.points)
        for j, ((X, *_), (Xp, nu)) in enumerate(zip(ctx.points, ctx.projected, strict=True)):
            if radau and j == Nc - 1:
                rows_pp.append(Xp - ctx.x_next)
                rows_ppm.append(nu)
            else:
                fc_p = fc_fun(Xp)
                rows_pp.append(Xp - X - ca.jacobian(fc_p, Xp).T @ nu)
                rows_ppm.append(fc_p / ctx.settings.length_scale)
            rows_ppj.append(Xp - X)
        return {"point_proj": ca.vertcat(*rows_pp), "point_manifold": ca.vertcat(*rows_ppm),
                "point_jump": ca.vertcat(*rows_ppj)}
