"""Assembly of a closed chain: solve the loop closures for the passive coordinates.

Given the actuated (independent) joint coordinates, Newton's method on eta(q) = 0 in the
passive coordinates, started from a configuration the caller names, converges to the
assembly branch continuous with it. Input singularities are where the passive block
J_p = d eta / d q_passive of the closure Jacobian is singular (:func:`is_singular`: the
reciprocal condition number of J_p made dimensionless by the mechanism's length scales); the
sign of
det(J_p) labels the branch ("input mode" / assembly mode), the generic form of the five-bar's
det(dg/dP) test.

Units: q [rad or m] in Pinocchio joint order, eta [m] (loops) and [rad] (couplings).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dynamics import SymbolicDynamics
from .errors import AssemblyError
from .fast_call import BufferedFunction
from .mechanism import other_indices

SINGULAR_RCOND = 1e-10  # singularity_measure (scaled 1 / cond(J_p)) below this: singular
SINGULAR_RDET = SINGULAR_RCOND  # the earlier name of the threshold
# Not used here any more (the measure no longer equilibrates A by its own entries, which hid
# near-singular J_p whose small row is the singularity); fivebar_pin.ocp.guess imports it.
_EQUILIBRATION_STEPS = 100


@dataclass(frozen=True)
class AssemblyReport:
    q: np.ndarray
    iterations: int
    residual_m: float
    det_passive: float  # det(J_p): its sign is the input mode, its zero an input singularity
    jacobian: np.ndarray  # closure Jacobian J(q) at the assembled q (for the lifts)


def singularity_measure(matrix: np.ndarray, row_scale=None, col_scale=None) -> float:
    """sigma_min / sigma_max of diag(row_scale) A diag(col_scale): a reciprocal condition
    number, in [0, 1].

    The scales make A dimensionless (:meth:`Mechanism.closure_scales`: a loop's translation
    rows [m] divided by the loop's length, prismatic columns [m] multiplied by the mechanism's
    length), so the measure does not change with the units. It does not change with the number
    of loops either: for a block-diagonal A it is bounded by the worst block's, not a product
    over blocks as |det A| / prod(column norms) was (a nested 20-loop parallelogram with
    cond(J_p) = 6.7 had a relative determinant of 9e-11). The scales come from the mechanism,
    not from A's entries: normalising A's rows by their own norms would hide a loop whose
    residual hardly moves with the passive joints, which is the input singularity itself.
    1.0 for an empty matrix, 0.0 for a non-finite one.
    """
    a = np.asarray(matrix, float)
    if a.size == 0:
        return 1.0
    if row_scale is not None:
        a = np.asarray(row_scale, float)[:, None] * a
    if col_scale is not None:
        a = a * np.asarray(col_scale, float)[None, :]
    if not np.all(np.isfinite(a)):
        return 0.0
    s = np.linalg.svd(a, compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def format_vector(values) -> str:
    """A configuration for a message: "[-0.8338, 1.3644]" (4 decimals, as rad or m).

    Used by every assembly failure message (:meth:`Assembler.newton` and the batched
    :class:`fivebar_pin.ocp.guess.BatchAssembler`, which must word them alike): the Case I
    scan formats one for each arc it rejects, where ``np.array2string`` cost about 0.1 ms
    a call."""
    return "[" + ", ".join(f"{float(v):.4f}" for v in np.ravel(values)) + "]"


def format_given(values) -> str:
    """A target as the user gave it, for a message: "[2, 2, 2]", "[0.2, -0.1, 0.3]"
    (``%g``, not rounded to 4 decimals as :func:`format_vector`)."""
    return "[" + ", ".join(f"{float(v):g}" for v in np.ravel(values)) + "]"


class _NewtonFailure(AssemblyError):
    """An :meth:`Assembler.newton` failure (its message unchanged) with ``short``: the
    reason in a few words, for :class:`ContinuationError`."""

    def __init__(self, message: str, short: str | None = None):
        super().__init__(message)
        self.short = short

    def __reduce__(self):
        return (type(self), (str(self), self.short))


def _short_reason(exc: Exception) -> str:
    return getattr(exc, "short", None) or str(exc)


class ContinuationError(AssemblyError):
    """The continuation of :meth:`Assembler.assemble` stopped before its target.

    Attributes: ``label`` (the target as named, e.g. ``"--to-actuated [2, 2, 2]"``),
    ``target``, ``start`` and ``reached`` (independent coordinates [rad or m]: asked, where
    the continuation started, the last it assembled), ``fraction`` (of the way, in [0, 1)),
    ``reason`` (why the next step failed) and ``detail`` (the message without the label).
    """

    def __init__(self, label: str, target, start, reached, fraction: float, reason: str):
        self.label, self.reason, self.fraction = label, reason, float(fraction)
        self.target, self.start, self.reached = (np.asarray(a, float).copy()
                                                 for a in (target, start, reached))
        self.detail = (f"not reachable on this branch (the continuation from "
                       f"{format_vector(self.start)} reached {format_vector(self.reached)}, "
                       f"{100 * self.fraction:.0f} % of the way, and stopped: {reason})")
        super().__init__(f"{label}: {self.detail}")

    def __reduce__(self):  # picklable (Dask workers): rebuilt from the constructor's arguments
        return (type(self), (self.label, self.target, self.start, self.reached, self.fraction,
                             self.reason))


def is_singular(matrix: np.ndarray, rtol: float = SINGULAR_RCOND, row_scale=None,
                col_scale=None) -> bool:
    """singularity_measure(A, row_scale, col_scale) < rtol (False for an empty A)."""
    return np.asarray(matrix).size > 0 and singularity_measure(matrix, row_scale,
                                                               col_scale) < rtol


class Assembler:
    """Newton assembly of the passive coordinates, with velocity and acceleration lifts.

    Args:
        dynamics: the mechanism's symbolic functions (closure, Jacobian, drift).
        independent: indices into q of the given coordinates (default: the actuated joints).
    """

    def __init__(self, dynamics: SymbolicDynamics, independent=None):
        mech = dynamics.mechanism
        self.dynamics = dynamics
        self.independent = (np.asarray(independent, int) if independent is not None
                            else mech.actuated_indices())
        self.passive = other_indices(mech.nv, self.independent)
        if len(self.passive) != mech.n_constraints:
            raise AssemblyError(
                f"{mech.name}: {len(self.passive)} passive coordinates but "
                f"{mech.n_constraints} closure rows; assembly by Newton needs as many "
                f"independent coordinates as degrees of freedom")
        self._eta_jac = BufferedFunction(dynamics.closure_with_jacobian_fun())
        self._drift = dynamics.closure_drift_fun()
        rows, cols = mech.closure_scales()
        self._scales = (rows, cols[self.passive])

    def _closure(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """eta(q) (nc,) [m, rad] and J(q) (nc, nv)."""
        both, = self._eta_jac(q)
        return both[:, 0], both[:, 1:]

    def is_input_singular(self, q: np.ndarray, rtol: float = SINGULAR_RCOND) -> bool:
        """Is J_p(q) singular (:func:`is_singular` with the mechanism's scales)?"""
        _, jac = self._closure(q)
        return is_singular(jac[:, self.passive], rtol, *self._scales)

    def input_mode_measure(self, q: np.ndarray) -> float:
        """det(J_p(q)): zero at input singularities, its sign is the assembly branch."""
        _, jac = self._closure(q)
        return float(np.linalg.det(jac[:, self.passive]))

    def assemble(self, q_independent: np.ndarray, q_start: np.ndarray, tol: float = 1e-12,
                 max_iter: int = 30, max_step: float = 0.5, continuation_steps: int = 64,
                 what: str | None = None) -> AssemblyReport:
        """Solve eta(q) = 0 for the passive coordinates, on the branch continuous with
        ``q_start``: Newton from ``q_start``, and if that fails, continuation along the straight
        line from the start's independent coordinates to the target in ``continuation_steps``
        steps, or more so that no step exceeds 0.05 (rad or m) (needs ``q_start`` assembled).

        ``what`` names the target in messages (the option it came from, e.g.
        ``"--to-actuated"``; default: the independent joints' names).

        Raises:
            AssemblyError: as :meth:`newton` when the continuation cannot start (``q_start``
                not assembled, or ``continuation_steps`` < 1); :class:`ContinuationError`
                when a continuation step fails: its message names the target as given, and
                how far the continuation got (the last independent coordinates it assembled).
        """
        try:
            return self.newton(q_independent, q_start, tol, max_iter, max_step)
        except AssemblyError:
            q0 = np.asarray(q_start, float)
            if continuation_steps < 1 or np.max(np.abs(self._closure(q0)[0]), initial=0) > 1e-9:
                raise
        target = np.asarray(q_independent, float)
        start = q0[self.independent]
        steps = max(continuation_steps, int(np.ceil(np.max(np.abs(target - start)) / 0.05)))
        q, reached, done = q0, start, 0.0
        for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
            step_target = start + s * (target - start)
            try:
                rep = self.newton(step_target, q, tol, max_iter, max_step)
            except AssemblyError as exc:
                raise ContinuationError(self._target_label(target, what), target, start,
                                        reached, done, _short_reason(exc)) from None
            q, reached, done = rep.q, step_target, float(s)
        return rep

    def _target_label(self, target: np.ndarray, what: str | None) -> str:
        given = format_given(target)
        if what:
            return f"{what} {given}"
        names = self.dynamics.mechanism.joint_names
        joints = ", ".join(names[int(i)] for i in self.independent)
        return f"independent coordinates ({joints}) = {given}"

    def newton(self, q_independent: np.ndarray, q_start: np.ndarray, tol: float = 1e-12,
               max_iter: int = 30, max_step: float = 0.5) -> AssemblyReport:
        """Newton's method on eta(q) = 0 in the passive coordinates, from ``q_start``.

        Raises:
            AssemblyError: singular passive Jacobian (input singularity), no convergence
                (the given coordinates are likely not reachable), or a Newton step larger
                than ``max_step`` (the iteration would leave the start's branch).
        """
        q = np.array(q_start, float)
        q[self.independent] = q_independent
        for it in range(max_iter + 1):
            eta, jac = self._closure(q)
            jp = jac[:, self.passive]
            det = float(np.linalg.det(jp)) if jp.size else 1.0
            if np.max(np.abs(eta), initial=0.0) < tol:
                return AssemblyReport(q, it, float(np.linalg.norm(eta)), det, jac)
            if is_singular(jp, SINGULAR_RCOND, *self._scales):
                raise _NewtonFailure(
                    f"singular passive Jacobian at q = {format_vector(q)} "
                    f"(input singularity); cannot assemble there",
                    "an input singularity (singular passive Jacobian)")
            step = np.linalg.solve(jp, eta)
            if np.max(np.abs(step)) > max_step:
                raise _NewtonFailure(
                    f"Newton step of {np.max(np.abs(step)):.3g} rad from q = "
                    f"{format_vector(q)}: the independent coordinates "
                    f"{format_vector(np.asarray(q_independent))} are not "
                    f"reachable on this branch (|eta| = {np.linalg.norm(eta):.3g} m)",
                    f"the next step, to {format_vector(np.asarray(q_independent))}, needs a "
                    f"Newton step of {np.max(np.abs(step)):.3g} rad, off the branch "
                    f"(|eta| = {np.linalg.norm(eta):.3g} m)")
            q[self.passive] -= step
        raise _NewtonFailure(
            f"no convergence in {max_iter} Newton steps (|eta| = {np.linalg.norm(eta):.3g} m) "
            f"for independent coordinates {format_vector(np.asarray(q_independent))}",
            f"no Newton convergence in {max_iter} steps at "
            f"{format_vector(np.asarray(q_independent))} (|eta| = {np.linalg.norm(eta):.3g} m)")

    def lift_velocity(self, q: np.ndarray, v_independent: np.ndarray,
                      jacobian: np.ndarray | None = None) -> np.ndarray:
        """Full v with J v = 0 given the independent velocities (``jacobian``: J(q) if known)."""
        jac = self._closure(q)[1] if jacobian is None else jacobian
        v = np.zeros(jac.shape[1])
        v[self.independent] = v_independent
        v[self.passive] = -np.linalg.solve(jac[:, self.passive],
                                           jac[:, self.independent] @ v_independent)
        return v

    def lift_acceleration(self, q: np.ndarray, v: np.ndarray, a_independent: np.ndarray,
                          jacobian: np.ndarray | None = None) -> np.ndarray:
        """Full a with J a + Jdot v = 0 given the independent accelerations."""
        jac = self._closure(q)[1] if jacobian is None else jacobian
        drift = np.array(self._drift(q, v)).ravel()
        a = np.zeros(jac.shape[1])
        a[self.independent] = a_independent
        a[self.passive] = -np.linalg.solve(jac[:, self.passive],
                                           jac[:, self.independent] @ a_independent + drift)
        return a


def project_configuration(dynamics: SymbolicDynamics, q_approx: np.ndarray,
                          max_distance: float = 0.05, tol: float = 1e-13,
                          max_iter: int = 50) -> tuple[np.ndarray, float]:
    """Nearest-ish point on eta(q) = 0 by minimum-norm Newton steps q <- q - J^+ eta.

    Returns (q, distance moved [rad or m]). Raises AssemblyError when it does not converge
    or when the configuration is farther than ``max_distance`` from the manifold (then it is
    not an approximation of an assembled configuration).
    """
    mechanism = dynamics.mechanism
    q0 = np.asarray(q_approx, float)
    if not np.all(np.isfinite(q0)):
        raise AssemblyError(f"configuration contains NaN or inf: {q0}")
    q, converged = mechanism.project_to_closure(q0, tol, max_iter)
    if not converged:
        eta = mechanism.closure_residual(q)
        raise AssemblyError(f"projection onto the closure manifold did not converge from "
                            f"q = {format_vector(q0)} (|eta| = {np.linalg.norm(eta):.3g} m)")
    dist = float(np.linalg.norm(q - q0))
    if dist > max_distance:
        raise AssemblyError(f"q = {format_vector(q0)} is {dist:.3g} from the closure "
                            f"manifold (more than {max_distance:g}): not an assembled configuration")
    return q, dist


@dataclass(frozen=True)
class EquilibriumReport:
    """A static equilibrium with springs (:func:`static_equilibrium`).

    ``q`` [rad, m]; ``tau`` actuator commands (joint torque = gear * tau) [N m or N];
    ``lam`` closure forces; ``residual`` max |equations| (closure [m, rad] and force
    balance [N m, N]); ``rank_deficiency``: directions the equations leave free (idle
    spins), kept at their start values.
    """

    q: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    iterations: int
    residual: float
    rank_deficiency: int


def static_equilibrium(dynamics: SymbolicDynamics, q_independent: np.ndarray,
                       q_start: np.ndarray, independent=None, tol: float = 1e-10,
                       max_iter: int = 100) -> EquilibriumReport:
    """Statics of a mechanism with springs: the actuated (``independent``) coordinates held,
    the other coordinates settle where the springs, gravity, the actuators and the closure
    forces balance.

    Unknowns: the other coordinates q_p, the commands tau and the closure forces lambda.
    Equations: eta(q) = 0 and G(q) + K (q - q_ref) - B tau - J(q)^T lambda = 0 (Eq. 7 at rest
    with the springs' force). Levenberg-Marquardt steps from ``q_start`` (Newton's where the
    Jacobian is regular; a direction that no equation sees, an idle spin, stays where it
    starts, and the minimum-norm closure forces are taken along redundant closure rows).

    Raises:
        AssemblyError: no convergence to ``tol`` in ``max_iter`` steps.
    """
    mech = dynamics.mechanism
    nv, nu, nc = mech.nv, mech.n_actuated, mech.n_constraints
    ind = np.asarray(mech.actuated_indices() if independent is None else independent, int)
    passive = other_indices(nv, ind)
    z = ca.SX.sym("z", len(passive) + nu + nc)
    q = ca.SX.zeros(nv)
    qi = ca.SX.sym("qi", len(ind))
    for k, i in enumerate(ind):
        q[int(i)] = qi[k]
    for k, i in enumerate(passive):
        q[int(i)] = z[k]
    tau = z[len(passive):len(passive) + nu]
    lam = z[len(passive) + nu:]
    eta = dynamics.closure_expr(q)
    jac = ca.jacobian(eta, q)
    zero = ca.SX.zeros(nv)
    gravity = dynamics.inverse_dynamics_fun()(q, zero, zero)
    spring = dynamics.passive_force_fun()(q, zero)
    balance = gravity - spring - ca.DM(mech.actuation_matrix) @ tau - jac.T @ lam
    res = ca.vertcat(eta, balance)
    fun = ca.Function("equilibrium", [z, qi], [res, ca.jacobian(res, z)])
    q0 = np.array(q_start, float)
    q0[ind] = q_independent
    zk = np.concatenate([q0[passive], np.zeros(nu + nc)])
    qi_val = np.asarray(q_independent, float)
    r, jz = (np.array(m) for m in fun(zk, qi_val))
    r = r.ravel()
    mu = 1e-6 * max(1.0, float(np.max(np.abs(jz), initial=1.0))) ** 2
    for it in range(max_iter + 1):
        norm = float(np.linalg.norm(r))
        if np.max(np.abs(r), initial=0.0) < tol:
            break
        if it == max_iter:
            raise AssemblyError(f"{mech.name}: no static equilibrium found in {max_iter} steps "
                                f"(max residual {np.max(np.abs(r)):.3g})")
        # Levenberg-Marquardt: a Newton step where the Jacobian is regular, a short gradient
        # step where it is not (a pendulum at its largest moment, an idle direction)
        newton = np.linalg.lstsq(jz, r, rcond=1e-12)[0]  # first try Newton's full step
        r_new, j_new = (np.array(m) for m in fun(zk - newton, qi_val))
        if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) < 0.5 * norm:
            zk, r, jz = zk - newton, r_new.ravel(), j_new
            continue
        jtj, jtr = jz.T @ jz, jz.T @ r
        for _ in range(60):
            step = np.linalg.solve(jtj + mu * np.eye(len(zk)), jtr)
            r_new, j_new = (np.array(m) for m in fun(zk - step, qi_val))
            r_new = r_new.ravel()
            if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) < norm:
                zk, r, jz = zk - step, r_new, j_new
                mu = max(mu / 10.0, 1e-300)
                break
            mu *= 10.0
        else:
            raise AssemblyError(f"{mech.name}: the static equilibrium search stalled (max "
                                f"residual {np.max(np.abs(r)):.3g})")
    rank = int(np.linalg.matrix_rank(jz, tol=1e-10 * max(np.max(np.abs(jz)), 1e-300)))
    deficiency = jz.shape[1] - rank
    qk = q0.copy()
    qk[passive] = zk[:len(passive)]
    return EquilibriumReport(qk, zk[len(passive):len(passive) + nu], zk[len(passive) + nu:],
                             it, float(np.max(np.abs(r), initial=0.0)), deficiency)
