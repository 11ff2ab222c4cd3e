"""What to solve: a transfer of a closed chain between two states on its closure manifold.

Paper Eqs. (12)-(13): minimise (R/Kt^2) * integral of tau^T tau dt over [0, T] subject to
the constrained dynamics x_dot = f(x, tau), from x(0) = x_start to x(T) = x_goal; other
objectives (smooth, minimum time, weighted sums) are in :mod:`fivebar_pin.ocp.objectives`.
States x = [q; v] in Pinocchio joint order [rad, rad/s]; torques tau in actuated-joint order.
The model's joint limits (:mod:`fivebar_pin.ocp.limits`) bound q, v and tau unless
``use_model_limits=False``. How the problem is discretised is chosen separately
(:mod:`fivebar_pin.ocp.transcription`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..checks import check_flag, check_instance, check_number, check_pair, real_vector
from ..errors import ProblemError
from ..mechanism import Mechanism, other_indices
from .limits import JointLimits
from .objectives import JOULE, Objective, parse_objective

MANIFOLD_TOL = 1e-9  # [m], [m/s]: boundary states must satisfy Eq. (10) this well


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float).ravel()
    out.setflags(write=False)
    return out


def _state_vector(name: str, value, size: int) -> np.ndarray:
    """A boundary state as a read-only float copy (:func:`~fivebar_pin.checks.real_vector`:
    ProblemError naming ``name`` and the value for anything but ``size`` real numbers)."""
    return _frozen(real_vector(
        value, size, f"{name} must be a vector of 2 nv = {size} real numbers [q; v]",
        wrong_size=lambda n: f"{name} has {n} entries, expected 2 nv = {size}"))


@dataclass(frozen=True, eq=False)
class SwitchProblem:
    """The optimal control problem of Eqs. (12)-(13).

    Attributes:
        mechanism: the closed chain.
        x_start, x_goal: (2 nv,) boundary states [q; v] on the closure manifold (Eq. 10).
        horizon: T [s].
        joule_coefficient: R / Kt^2 [W / (N m)^2] of Eq. (11).
        torque_bound: optional |tau_i| <= bound [N m] at every collocation point.
        velocity_bound: optional |v_i| <= bound [rad/s] at every collocation point.
        use_model_limits: the model's position, velocity and effort limits bound the NLP
            (default); False drops them (``--ignore-limits``). Either way torque_bound and
            velocity_bound apply, and the result reports the largest use of each limit.
        objective: what to minimise (:mod:`.objectives`): an Objective or its text,
            "joule" (default, Eq. 14), "smooth", "time", or a weighted sum "joule+0.1*time".
        horizon_bounds: (T_min, T_max) [s] when the objective leaves T free (minimum time);
            None: (0.1 T, 1.5 T), the bounds Bordalba et al. put on each free step h.

    Every argument is checked: a wrong type (a string, None, a bool for a number, a complex
    or 2-D state), shape or range is a ProblemError naming it and the value.
    """

    mechanism: Mechanism
    x_start: np.ndarray
    x_goal: np.ndarray
    horizon: float
    joule_coefficient: float = 1.0
    torque_bound: float | None = None
    velocity_bound: float | None = None
    use_model_limits: bool = True
    objective: Objective | str = JOULE
    horizon_bounds: tuple[float, float] | None = None
    labels: dict = field(default_factory=dict)  # free-form provenance (example, paper q)

    def __post_init__(self):
        check_instance("mechanism", self.mechanism, Mechanism,
                       what="a Mechanism (Mechanism.from_file(...))")
        n = self.mechanism.nv
        for name in ("x_start", "x_goal"):
            x = _state_vector(name, getattr(self, name), 2 * n)
            if not np.all(np.isfinite(x)):
                raise ProblemError(f"{name} contains NaN or inf: {x}")
            object.__setattr__(self, name, x)
            gap = self.closure_gap(x)
            if gap > MANIFOLD_TOL:
                raise ProblemError(
                    f"{name} is off the closure manifold by {gap:.3g} (|eta| [m] and |J v| "
                    f"[m/s], tolerance {MANIFOLD_TOL:g}); project it first")
        object.__setattr__(self, "horizon", check_number(
            "horizon", self.horizon, "positive", what="a positive number of seconds (T)"))
        object.__setattr__(self, "joule_coefficient", check_number(
            "joule_coefficient", self.joule_coefficient, "positive",
            what="a positive number (R/Kt^2)"))
        for name in ("torque_bound", "velocity_bound"):
            object.__setattr__(self, name, check_number(name, getattr(self, name), "positive",
                                                        optional=True))
        object.__setattr__(self, "use_model_limits",
                           check_flag("use_model_limits", self.use_model_limits))
        object.__setattr__(self, "objective", parse_objective(self.objective))
        if self.horizon_bounds is not None:
            if not self.objective.free_time:
                raise ProblemError("horizon_bounds (--T-bounds) bound a free horizon, and the "
                                   f"objective {str(self.objective)!r} keeps T fixed: give "
                                   "an objective with a time term (e.g. time, joule+0.1*time)")
            lo, hi = check_pair("horizon_bounds", self.horizon_bounds,
                                "a pair (T_min, T_max) of numbers [s] or None")
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= self.horizon <= hi):
                raise ProblemError(f"horizon_bounds (--T-bounds) must satisfy 0 < T_min <= T <= "
                                   f"T_max [s] with the horizon T (--T), got ({lo:g}, {hi:g}) "
                                   f"with T = {self.horizon:g}")
            object.__setattr__(self, "horizon_bounds", (lo, hi))
        try:
            limits = (JointLimits.from_mechanism(self.mechanism) if self.use_model_limits
                      else JointLimits.none(self.mechanism))
        except ValueError as exc:
            raise ProblemError(f"{self.mechanism.name}: {exc}") from None
        object.__setattr__(self, "_limits", limits.tightened(self.velocity_bound,
                                                              self.torque_bound))
        if self.use_model_limits:
            why = (self._limits.state_violations(self.x_start, "x_start")
                   + self._limits.state_violations(self.x_goal, "x_goal"))
            if why:
                raise ProblemError("; ".join(why) + " (the model's <limit>s; --ignore-limits "
                                   "drops them)")

    @property
    def limits(self) -> JointLimits:
        """The bounds of the NLP: the model's limits (unless use_model_limits is False)
        tightened by torque_bound and velocity_bound."""
        return self._limits

    @property
    def horizon_range(self) -> tuple[float, float]:
        """(T_min, T_max) [s] for a free horizon (horizon_bounds, else 0.1 T and 1.5 T)."""
        return self.horizon_bounds or (0.1 * self.horizon, 1.5 * self.horizon)

    def closure_gap(self, x: np.ndarray) -> float:
        """max(|eta(q)|, |J(q) v|) of a state."""
        n = self.mechanism.nv
        q, v = x[:n], x[n:]
        eta = self.mechanism.closure_residual(q)
        jv = self.mechanism.closure_jacobian(q) @ v
        return float(max(np.max(np.abs(eta), initial=0.0), np.max(np.abs(jv), initial=0.0)))


def with_velocity(mechanism: Mechanism, x: np.ndarray, velocity, what: str = "velocity"
                  ) -> tuple[np.ndarray, dict]:
    """A boundary state x = [q; v] with its velocity replaced, ON the manifold (J(q) v = 0).

    ``velocity``: nv joint rates (Pinocchio order) [rad/s, m/s], moved to the nearest rate
    with J v = 0 (the minimum-norm change v - J^+ J v); or, for a mechanism whose actuated
    joints are its degrees of freedom, the n_actuated actuated rates, the passive ones
    solved from J v = 0. Returns (state, label) where the label records what was given and
    what is used. ProblemError for a wrong count or actuated rates that fix no motion.
    """
    n, m = mechanism.nv, mechanism.n_actuated
    q = np.asarray(x, float)[:n]
    given = np.asarray(velocity, float).ravel()
    if not np.all(np.isfinite(given)):
        raise ProblemError(f"{what}: NaN or inf in {given}")
    J = mechanism.closure_jacobian(q)
    dof = n - np.linalg.matrix_rank(J) if J.size else n
    if given.size == n:
        v = given - (np.linalg.pinv(J) @ (J @ given) if J.size else 0.0)
        how = "joint rates projected onto J v = 0 (minimum-norm change)"
    elif given.size == m and m == dof:
        act = mechanism.actuated_indices()
        passive = other_indices(n, act)
        v = np.zeros(n)
        v[act] = given
        if passive.size:
            Jp = J[:, passive]
            v[passive] = np.linalg.lstsq(Jp, -J[:, act] @ given, rcond=None)[0]
            if np.linalg.matrix_rank(Jp) < passive.size:
                raise ProblemError(f"{what}: the actuated rates do not fix the passive ones here "
                                   "(an input singularity); give all nv joint rates")
        how = "actuated rates, passive ones from J v = 0"
    else:
        raise ProblemError(f"{what}: give {n} joint rates (Pinocchio order "
                           f"{', '.join(mechanism.joint_names)})"
                           + (f" or {m} actuated rates ({', '.join(mechanism.actuated_joints)})"
                              if m == dof else "") + f", got {given.size}")
    label = {"given": given.tolist(), "used": v.tolist(), "how": how,
             "change": float(np.max(np.abs(v - given))) if given.size == n else None}
    return np.r_[q, v], label
