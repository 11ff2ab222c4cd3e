"""Initial guesses (paper Sec. III-B): Case I circular arcs, Case II linear, warm start.

Case I (start and goal in the same input mode): a family of circular arcs in actuator space
from theta_I to theta_F, each described by its signed central angle gamma (the arc turns
through gamma about its centre; |gamma| -> 0 is the straight chord, |gamma| -> 2 pi a nearly
full circle, the sign picks the side). Each arc is traversed with a trapezoidal speed
profile s(t) (accelerate over about T/3, rounded to whole elements, cruise, decelerate).
The passive joints follow by Newton assembly continued along the arc from the start
configuration, so the arc stays on the start's assembly branch; torques come from the
constrained inverse dynamics. Arcs that do not assemble everywhere, or cross an input
singularity, are rejected. Among the rest the least Eq. (14) objective wins.
Case II: linear interpolation of q, zero velocity, acceleration and torque.

Speed: the scan assembles every arc of the family at once (:class:`BatchAssembler`: one
CasADi call per Newton iteration for all arcs, stacked LAPACK solves and SVDs), with the same
per-arc decisions as :meth:`fivebar_pin.assembly.Assembler.newton` (tolerance, step limit,
singularity test, messages); the winner's full transcription grid is assembled in one batch
from the scan's samples and checked against a second batch from the next sample (the same
branch), falling back to the sequential continuation of :func:`actuator_path_states` when
the two disagree. Example 1: 0.9-1.4 s -> about 0.05 s, the same family and the same arc
(tests/test_guess.py); the mapped CasADi calls go through preallocated buffers
(:class:`fivebar_pin.fast_call.BufferedFunction`), since converting their arguments and
results cost more than evaluating them.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..assembly import SINGULAR_RCOND, Assembler, format_vector
from ..errors import AssemblyError
from ..fast_call import BufferedFunction
from ..mechanism import other_indices
from ..result import TrajectoryResult
from .transcription import CollocationNLP

DEFAULT_ARC_ANGLES = np.deg2rad(np.concatenate([np.arange(-350, 0, 10), np.arange(10, 351, 10)]))


@dataclass(frozen=True)
class ArcCandidate:
    gamma_rad: float
    assembled: bool
    objective_J: float | None  # Eq. (14) on the transcription grid, None if not assembled
    reason: str = ""


@dataclass(frozen=True, eq=False)
class Guess:
    """An initial guess on the transcription grid, with its provenance."""

    w: np.ndarray
    case: str  # "I", "II" or "warm"
    objective_J: float | None = None
    arc_gamma_rad: float | None = None
    family: tuple[ArcCandidate, ...] = ()


def trapezoid_profile(t: np.ndarray, T: float, accel_fraction: float = 1 / 3):
    """s, s_dot, s_ddot of a trapezoidal speed profile from s(0) = 0 to s(T) = 1.

    At the two corners s_ddot takes its value from the left (the segment that ends there),
    as a Radau point at an element's end belongs to that element.
    """
    ta = accel_fraction * T
    vmax = 1.0 / (T - ta)
    acc = vmax / ta
    t = np.asarray(t, float)
    accel, cruise = t <= ta * (1 + 1e-12), t <= (T - ta) * (1 + 1e-12)
    s = np.where(accel, 0.5 * acc * t**2,
                 np.where(cruise, vmax * (t - ta / 2), 1 - 0.5 * acc * (T - t) ** 2))
    sd = np.where(accel, acc * t, np.where(cruise, vmax, acc * (T - t)))
    sdd = np.where(accel, acc, np.where(cruise, 0.0, -acc))
    return s, sd, sdd


def arc_path(theta_i: np.ndarray, theta_f: np.ndarray, gamma: float, s: np.ndarray):
    """Points, first and second s-derivatives of the 2D circular arc of central angle gamma."""
    chord = theta_f - theta_i
    d = np.linalg.norm(chord)
    u = chord / d
    normal = np.array([-u[1], u[0]])
    radius = d / (2 * np.sin(abs(gamma) / 2))
    centre = (theta_i + theta_f) / 2 + np.sign(gamma) * normal * (d / 2) / np.tan(abs(gamma) / 2)
    a0 = np.arctan2(*(theta_i - centre)[::-1])
    a1 = np.arctan2(*(theta_f - centre)[::-1])
    sweeps = (a1 - a0) + 2 * np.pi * np.arange(-2, 3)
    sweep = sweeps[np.argmin(np.abs(np.abs(sweeps) - abs(gamma)))]  # |sweep| == |gamma|
    ang = a0 + sweep * s
    pts = centre[None] + radius * np.column_stack([np.cos(ang), np.sin(ang)])
    d1 = radius * sweep * np.column_stack([-np.sin(ang), np.cos(ang)])
    d2 = -radius * sweep**2 * np.column_stack([np.cos(ang), np.sin(ang)])
    return pts, d1, d2


def _all_times(nlp: CollocationNLP) -> np.ndarray:
    return np.concatenate([nlp.times_knots, nlp.times_points.ravel()])


def _pack(nlp: CollocationNLP, x, a, tau, lam) -> np.ndarray:
    """Values at [knots; points] -> the decision vector."""
    lay = nlp.layout
    nk = lay.N + 1
    shape = (lay.N, lay.Nc)
    return lay.pack(x[:nk], x[nk:].reshape(*shape, -1), a[nk:].reshape(*shape, -1),
                    tau[nk:].reshape(*shape, -1), lam[nk:].reshape(*shape, -1))


def _objective(nlp: CollocationNLP, tau_points: np.ndarray) -> float:
    tau = tau_points.reshape(nlp.layout.N, nlp.layout.Nc, -1)
    return float(nlp.problem.joule_coefficient * nlp.h
                 * np.einsum("j,kjm->", nlp.colloc.w, tau**2))


def actuator_path_states(nlp: CollocationNLP, times, theta, theta_d, theta_dd,
                          assembler: Assembler, continuation_steps: int = 16):
    """Assemble q, v, a and the torques along an actuator-space trajectory.

    ``times`` (K,) [s] with actuated angles ``theta`` (K, m) and their derivatives; the
    passive joints follow by Newton continuation from the start configuration in time order.
    Returns (x, a, tau, lam) arrays of K rows; AssemblyError when the path leaves the
    workspace or crosses an input singularity. Between samples too far apart for one
    Newton solve, ``continuation_steps`` intermediate points are assembled (0: plain Newton).
    """
    order = np.argsort(times, kind="stable")
    n = nlp.layout.n
    x = np.zeros((len(times), 2 * n))
    a = np.zeros((len(times), n))
    q = np.array(nlp.problem.x_start[:n])
    sign0 = np.sign(assembler.input_mode_measure(q))
    for idx in order:
        rep = assembler.assemble(theta[idx], q, continuation_steps=continuation_steps)
        if np.sign(rep.det_passive) != sign0:
            raise AssemblyError(f"crosses an input singularity at t = {times[idx]:.3f} s")
        q = rep.q
        v = assembler.lift_velocity(q, theta_d[idx], rep.jacobian)
        x[idx] = np.concatenate([q, v])
        a[idx] = assembler.lift_acceleration(q, v, theta_dd[idx], rep.jacobian)
    inv = nlp.dynamics.constrained_inverse_dynamics_fun().map(len(times))
    tau, lam = (np.array(r).T for r in inv(x[:, :n].T, x[:, n:].T, a.T))
    return x, a, tau, lam


def _accel_fraction(nlp: CollocationNLP) -> float:
    """1/3 rounded to whole elements: the profile's acceleration jumps fall on knots, so
    within every element the guess is smooth and nearly satisfies Eq. (16)."""
    N = nlp.settings.N
    return max(round(N / 3), 1) / N if N >= 3 else 1 / 3


def _arc_states(nlp, assembler, theta_i, theta_f, gamma, times, continuation_steps=16):
    s, sd, sdd = trapezoid_profile(times, nlp.problem.horizon, _accel_fraction(nlp))
    pts, d1, d2 = arc_path(theta_i, theta_f, gamma, s)
    return actuator_path_states(nlp, times, pts, d1 * sd[:, None],
                                d2 * sd[:, None] ** 2 + d1 * sdd[:, None], assembler,
                                continuation_steps)


def singularity_measures(matrices: np.ndarray, row_scale=None, col_scale=None) -> np.ndarray:
    """:func:`fivebar_pin.assembly.singularity_measure` of a stack of matrices (B, r, c):
    sigma_min / sigma_max of diag(row_scale) A diag(col_scale), one stacked SVD; 0 for a
    matrix with a non-finite entry."""
    a = np.array(matrices, float)
    if row_scale is not None:
        a = a * np.asarray(row_scale, float)[None, :, None]
    if col_scale is not None:
        a = a * np.asarray(col_scale, float)[None, None, :]
    out = np.zeros(len(a))
    finite = np.all(np.isfinite(a), axis=(1, 2))
    if np.any(finite):
        sv = np.linalg.svd(a[finite], compute_uv=False)
        top = sv[:, 0]
        out[finite] = np.where(top > 0, sv[:, -1] / np.where(top > 0, top, 1.0), 0.0)
    return out


class BatchAssembler:
    """Newton assembly of many configurations at once, with vectorised lifts.

    Each row is solved exactly as :meth:`fivebar_pin.assembly.Assembler.newton` solves it
    (from its own start, tolerance on max |eta|, the scaled reciprocal-condition
    singularity test with the mechanism's closure scales, the Newton step limit), so a
    batch reaches the same configurations and the same failures (with the same messages)
    as a loop over rows; only the CasADi and LAPACK calls are shared: eta and J for every
    live row in one mapped call per iteration.

    Args:
        dynamics: the mechanism's symbolic functions.
        independent: indices of the given coordinates in q (default: the actuated joints).
    """

    def __init__(self, dynamics, independent=None):
        mech = dynamics.mechanism
        self.dynamics = dynamics
        self.nv, self.nc = mech.nv, mech.n_constraints
        self.independent = (np.asarray(independent, int) if independent is not None
                            else mech.actuated_indices())
        self.passive = other_indices(mech.nv, self.independent)
        self._eta_jac = dynamics.closure_with_jacobian_fun()
        self._maps: dict = {}
        self._actuation: np.ndarray | None = None  # B (nv, m), found on first use
        rows, cols = mech.closure_scales()  # the singularity test's, as Assembler's
        self._scales = (rows, cols[self.passive])
        # for _singular's determinant test (square J_p): diag(rows) J_p diag(cols) entrywise,
        # and |det| of the scaled matrix = |det J_p| prod(rows) prod(cols)
        self._scale_matrix = rows[:, None] * cols[self.passive][None, :]
        self._det_scale = abs(np.prod(rows) * np.prod(cols[self.passive]))

    def _singular(self, jp: np.ndarray, det: np.ndarray) -> np.ndarray:
        """Assembler's test (scaled sigma_min / sigma_max < SINGULAR_RCOND) for a stack of
        square J_p. A row passes at once when |det A_s| / |A_s|_F^n >= SINGULAR_RCOND, a lower
        bound of sigma_min / sigma_max (sigma_max <= |A_s|_F, sigma_min >= |det| /
        sigma_max^(n-1)); only the others get the SVD."""
        rows, cols = self._scales
        n = jp.shape[1]
        if n != jp.shape[2]:
            return singularity_measures(jp, rows, cols) < SINGULAR_RCOND
        scaled_det = np.abs(det) * self._det_scale
        scaled = jp * self._scale_matrix
        frob = np.sqrt(np.einsum("bij,bij->b", scaled, scaled))
        with np.errstate(over="ignore", invalid="ignore"):
            clear = np.isfinite(det) & (scaled_det >= SINGULAR_RCOND * frob**n) & (frob > 0)
        out = np.zeros(len(jp), bool)
        if not np.all(clear):
            out[~clear] = singularity_measures(jp[~clear], rows, cols) < SINGULAR_RCOND
        return out

    def _mapped(self, fun, size: int) -> BufferedFunction:
        """``fun`` mapped over ``size`` columns, evaluated on preallocated buffers."""
        key = (fun.name(), size)
        if key not in self._maps:
            self._maps[key] = BufferedFunction(fun.map(size))
        return self._maps[key]

    def eta_jacobian(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """eta (B, nc) [m] and J (B, nc, nv) at configurations Q (B, nv)."""
        B = len(Q)
        size = -(-B // 8) * 8  # maps of 8, 16, 24, ... rows: few to build, little padding
        Qp = np.asarray(Q, float)
        if size > B:
            Qp = np.vstack([Qp, np.repeat(Qp[:1], size - B, axis=0)])
        both, = self._mapped(self._eta_jac, size)(Qp.T)  # (nc, size (1 + nv))
        both = both.reshape(self.nc, size, 1 + self.nv).transpose(1, 0, 2)[:B]
        return both[:, :, 0], both[:, :, 1:]

    def input_mode_measure(self, Q: np.ndarray) -> np.ndarray:
        """det J_p (B,) at configurations Q (B, nv)."""
        _, jac = self.eta_jacobian(np.atleast_2d(Q))
        return np.linalg.det(jac[:, :, self.passive])

    def newton(self, q_independent: np.ndarray, Q_start: np.ndarray, tol: float = 1e-12,
               max_iter: int = 30, max_step: float = 0.5):
        """Rows of ``q_independent`` (B, m) from rows of ``Q_start`` (B, nv).

        Returns (Q (B, nv), det J_p (B,), J (B, nc, nv), reasons): ``reasons[b]`` is None
        where row b converged, else the message Assembler.newton would raise.
        """
        Q, det, jac, reasons, _ = self.follow(np.asarray(q_independent, float)[:, None],
                                              Q_start, tol=tol, max_iter=max_iter,
                                              max_step=max_step)
        return Q[:, 0], det[:, 0], jac[:, 0], reasons

    def follow(self, q_independent: np.ndarray, Q_start: np.ndarray, sign=None,
               tol: float = 1e-12, max_iter: int = 30, max_step: float = 0.5):
        """Assemble B paths of K samples each, every sample from the one before it.

        ``q_independent`` (B, K, m); path b starts Newton at sample 0 from ``Q_start[b]``
        and each later sample from the previous sample's solution (plain Newton, as
        :func:`actuator_path_states` with ``continuation_steps=0``). The paths advance
        independently: one mapped CasADi call per Newton iteration evaluates every path's
        current iterate, whatever its sample. ``sign``: the input mode (sign of det J_p)
        every sample must keep, or None.

        Returns (Q (B, K, nv), det J_p (B, K), J (B, K, nc, nv), reasons, failed_at):
        ``reasons[b]`` is None for a path assembled everywhere, else the message
        Assembler.newton would raise (or the input singularity it crosses), and
        ``failed_at[b]`` the sample where it stopped (-1 if none).
        """
        th = np.asarray(q_independent, float)
        B, K = th.shape[:2]
        ind, pas = self.independent, self.passive
        Q = np.zeros((B, K, self.nv))
        det = np.full((B, K), np.nan)
        jac_out = np.zeros((B, K, self.nc, self.nv))
        reasons: list[str | None] = [None] * B
        failed_at = np.full(B, -1)
        cur = np.array(Q_start, float)  # each path's current Newton iterate
        cur[:, ind] = th[:, 0]
        sample = np.zeros(B, int)
        it = np.zeros(B, int)
        eta_last = np.zeros((B, self.nc))
        live = np.arange(B)

        def fail(rows, messages):
            for b, msg in zip(rows, messages, strict=True):
                reasons[b] = msg
                failed_at[b] = sample[b]

        while live.size:
            eta_l, jac_l = self.eta_jacobian(cur[live])
            eta_last[live] = eta_l
            jp = jac_l[:, :, pas]
            d = np.linalg.det(jp) if jp.size else np.ones(len(live))
            conv = np.max(np.abs(eta_l), axis=1, initial=0.0) < tol
            rows = live[conv]
            ks = sample[rows]
            Q[rows, ks], det[rows, ks], jac_out[rows, ks] = cur[rows], d[conv], jac_l[conv]
            if sign is not None:
                flip = np.sign(d[conv]) != sign
                fail(rows[flip], [f"crosses an input singularity at sample {k}" for k in ks[flip]])
            sing = np.zeros_like(conv)
            if jp.size:
                sing[~conv] = self._singular(jp[~conv], d[~conv])
            fail(live[sing], [f"singular passive Jacobian at q = "
                              f"{format_vector(cur[b])} (input singularity); "
                              "cannot assemble there" for b in live[sing]])
            go = ~conv & ~sing
            rows_go = live[go]
            if rows_go.size:
                step = np.linalg.solve(jp[go], eta_l[go][..., None])[..., 0]
                big = np.max(np.abs(step), axis=1) > max_step
                fail(rows_go[big], [
                    f"Newton step of {np.max(np.abs(st)):.3g} rad from q = "
                    f"{format_vector(cur[b])}: the independent coordinates "
                    f"{format_vector(th[b, sample[b]])} are not reachable on "
                    f"this branch (|eta| = {np.linalg.norm(eta_last[b]):.3g} m)"
                    for b, st in zip(rows_go[big], step[big], strict=True)])
                moved = rows_go[~big]
                cur[moved[:, None], pas] -= step[~big]
                it[moved] += 1
                slow = moved[it[moved] > max_iter]
                fail(slow, [f"no convergence in {max_iter} Newton steps (|eta| = "
                            f"{np.linalg.norm(eta_last[b]):.3g} m) for independent coordinates "
                            f"{format_vector(th[b, sample[b]])}" for b in slow])
            # converged paths move on to their next sample, from the solution just found
            adv = rows[failed_at[rows] < 0]
            sample[adv] += 1
            it[adv] = 0
            more = adv[sample[adv] < K]
            cur[more[:, None], ind] = th[more, sample[more]]
            done = (failed_at >= 0) | (sample >= K)
            live = live[~done[live]]
        return Q, det, jac_out, reasons, failed_at

    def _implicit(self, Q, V, A, tau=None):
        """Eq. (7)'s residual (B, nv) and the acceleration-level closure (B, nc), mapped."""
        B = len(Q)
        dyn = self.dynamics
        tau = np.zeros((B, dyn.mechanism.n_actuated)) if tau is None else tau
        r_dyn, r_acc = self._mapped(dyn.implicit_dynamics_fun(), B)(
            Q.T, V.T, A.T, tau.T, np.zeros((self.nc, B)))
        return r_dyn.reshape(self.nv, B).T, r_acc.reshape(self.nc, B).T

    def lift(self, Q, jac, v_independent, a_independent):
        """Full velocities and accelerations (B, nv) with J v = 0 and J a + Jdot v = 0.

        Jdot v is the acceleration-level closure residual at a = 0 (the implicit dynamics
        function the transcription has built already, so nothing new is compiled here).
        """
        ind, pas = self.independent, self.passive
        B = len(Q)
        jp, ja = jac[:, :, pas], jac[:, :, ind]
        V = np.zeros((B, self.nv))
        V[:, ind] = v_independent
        V[:, pas] = -np.linalg.solve(jp, np.einsum("bij,bj->bi", ja, v_independent)[..., None])[..., 0]
        _, drift = self._implicit(Q, V, np.zeros_like(V))
        A = np.zeros((B, self.nv))
        A[:, ind] = a_independent
        A[:, pas] = -np.linalg.solve(
            jp, (np.einsum("bij,bj->bi", ja, a_independent) + drift)[..., None])[..., 0]
        return V, A

    def torques(self, Q, V, A, jac=None):
        """Constrained inverse dynamics (tau (B, m), lam (B, nc)) at (Q, V, A): the
        solution of B tau + J^T lam = M a + C v + G, as
        :meth:`~fivebar_pin.dynamics.SymbolicDynamics.constrained_inverse_dynamics_fun`
        (square: exact; otherwise least squares), with stacked LAPACK solves."""
        m = self.dynamics.mechanism.n_actuated
        if jac is None:
            _, jac = self.eta_jacobian(Q)
        rnea, _ = self._implicit(Q, V, A)
        if self._actuation is None:  # B: the residual's response to unit torques
            q0 = np.zeros((m, self.nv))
            r0, _ = self._implicit(q0, q0, q0)
            r1, _ = self._implicit(q0, q0, q0, np.eye(m))
            self._actuation = (r0 - r1).T  # (nv, m)
        basis = np.concatenate([np.broadcast_to(self._actuation, (len(Q), self.nv, m)),
                                jac.transpose(0, 2, 1)], axis=2)
        if m + self.nc == self.nv:
            sol = np.linalg.solve(basis, rnea[..., None])[..., 0]
        else:
            bt = basis.transpose(0, 2, 1)
            sol = np.linalg.solve(bt @ basis, (bt @ rnea[..., None]))[..., 0]
        return sol[:, :m], sol[:, m:]


_BATCH_ASSEMBLERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def batch_assembler(dynamics) -> BatchAssembler:
    """The :class:`BatchAssembler` of ``dynamics`` (built once per dynamics object: its
    CasADi functions are pure, so sharing them between guesses changes no result)."""
    if dynamics not in _BATCH_ASSEMBLERS:
        _BATCH_ASSEMBLERS[dynamics] = BatchAssembler(dynamics)
    return _BATCH_ASSEMBLERS[dynamics]


def _arc_family(nlp, theta_i, theta_f, gammas, times):
    """theta, theta_d, theta_dd (B, K, 2) of the arcs ``gammas`` with the trapezoid profile."""
    s, sd, sdd = trapezoid_profile(times, nlp.problem.horizon, _accel_fraction(nlp))
    out = [[], [], []]
    for gamma in gammas:
        pts, d1, d2 = arc_path(theta_i, theta_f, gamma, s)
        out[0].append(pts)
        out[1].append(d1 * sd[:, None])
        out[2].append(d2 * sd[:, None] ** 2 + d1 * sdd[:, None])
    return tuple(np.array(o) for o in out)


def scan_arcs(nlp: CollocationNLP, batch: BatchAssembler, gammas, times):
    """Assemble every arc of central angles ``gammas`` at ``times`` (sorted) at once.

    Per arc the same decisions as assembling it alone with :func:`actuator_path_states`
    (plain Newton from the previous sample): the first sample that does not assemble, or
    that leaves the start's input mode, rejects the arc, as does an end on another branch.
    Objectives [J] by the trapezoid rule over ``times``.

    Returns (family, configurations): one :class:`ArcCandidate` per arc, and for each
    assembled arc's gamma [rad] its configurations (K, nv) at ``times``.
    """
    prob = nlp.problem
    n = nlp.layout.n
    act = batch.independent
    theta, theta_d, theta_dd = _arc_family(nlp, prob.x_start[:n][act], prob.x_goal[:n][act],
                                           gammas, times)
    B, K = theta.shape[:2]
    q0 = np.array(prob.x_start[:n])
    sign0 = np.sign(batch.input_mode_measure(q0)[0])
    Q, _, jac, why, failed_at = batch.follow(theta, np.tile(q0, (B, 1)), sign=sign0)
    reason: list[str | None] = []
    for b in range(B):
        if why[b] is not None and why[b].startswith("crosses an input singularity"):
            reason.append(f"crosses an input singularity at t = {times[failed_at[b]]:.3f} s")
        else:
            reason.append(None if why[b] is None else why[b].split(";")[0])
    family = []
    ok = [b for b in range(B) if why[b] is None
          and np.allclose(Q[b, -1], prob.x_goal[:n], atol=1e-6)]
    for b in range(B):
        if why[b] is None and b not in ok:
            reason[b] = "ends on another branch"
    objective = {}
    if ok:
        ok_a = np.array(ok, int)
        flat = (lambda a: a[ok_a].reshape(len(ok_a) * K, *a.shape[2:]))
        Qf, Jf = flat(Q), flat(jac)
        V, A = batch.lift(Qf, Jf, flat(theta_d), flat(theta_dd))
        tau, _ = batch.torques(Qf, V, A, Jf)
        tau = tau.reshape(len(ok_a), K, -1)
        for b, tb in zip(ok, tau, strict=True):
            objective[b] = float(prob.joule_coefficient
                                 * np.trapezoid(np.sum(tb**2, axis=1), times))
    for b, gamma in enumerate(gammas):
        if b in objective:
            family.append(ArcCandidate(float(gamma), True, objective[b]))
        else:
            family.append(ArcCandidate(float(gamma), False, None, reason[b]))
    return family, {float(gammas[b]): Q[b] for b in ok}


def _arc_on_grid(nlp, batch: BatchAssembler, gamma: float, coarse_times, q_coarse, times):
    """(x, a, tau, lam) of one arc at ``times`` (any order), assembled in one batch.

    Every sample starts Newton from the arc's scan configuration ``q_coarse`` (K, nv) at
    the coarse sample before it, and again from the one after it; the two must agree
    (1e-9) and stay on the start's input mode, which puts every sample on the branch the
    scan followed. Returns None when they do not (the caller then continues sample by
    sample).
    """
    prob = nlp.problem
    n = nlp.layout.n
    act = batch.independent
    theta, theta_d, theta_dd = (a[0] for a in _arc_family(
        nlp, prob.x_start[:n][act], prob.x_goal[:n][act], [gamma], times))
    last = len(coarse_times) - 1
    left = np.clip(np.searchsorted(coarse_times, times, side="right") - 1, 0, last)
    right = np.minimum(left + 1, last)
    sign0 = np.sign(batch.input_mode_measure(np.array(prob.x_start[:n]))[0])
    results = []
    for start in (left, right):
        Q, det, J, why = batch.newton(theta, q_coarse[start])
        if any(w is not None for w in why) or np.any(np.sign(det) != sign0):
            return None
        results.append((Q, J))
    (Q, J), (Q2, _) = results
    if np.max(np.abs(Q - Q2)) > 1e-9:
        return None
    V, A = batch.lift(Q, J, theta_d, theta_dd)
    tau, lam = batch.torques(Q, V, A, J)
    return np.hstack([Q, V]), A, tau, lam


def case_one_guess(nlp: CollocationNLP, arc_angles=DEFAULT_ARC_ANGLES, scan_samples: int = 61,
                   prefer_objective: float | None = None) -> Guess:
    """Scan the arc family; the arc of least Eq. (14) objective becomes the guess.

    The scan assembles each arc at ``scan_samples`` uniform times (objective by the
    trapezoid rule); the winner is then assembled on the full transcription grid (if that
    fails, the next best is tried). ``prefer_objective`` [J]: pick instead the assembled
    arc whose objective is nearest this value (to compare like with like with a paper).
    Raises AssemblyError if no arc assembles.
    """
    prob = nlp.problem
    batch = batch_assembler(nlp.dynamics)
    act = batch.independent
    n = nlp.layout.n
    if len(act) != 2:
        raise AssemblyError("Case I arcs need exactly two actuated joints")
    theta_i, theta_f = prob.x_start[:n][act], prob.x_goal[:n][act]
    coarse = np.linspace(0.0, prob.horizon, scan_samples)
    family, configurations = scan_arcs(nlp, batch, arc_angles, coarse)
    ok = [c for c in family if c.assembled]
    key = ((lambda c: c.objective_J) if prefer_objective is None
           else (lambda c: abs(c.objective_J - prefer_objective)))
    times = _all_times(nlp)
    assembler = None
    for cand in sorted(ok, key=key):
        states = _arc_on_grid(nlp, batch, cand.gamma_rad, coarse,
                              configurations[cand.gamma_rad], times)
        if states is None:  # sample by sample, with continuation (the reference method)
            assembler = assembler or Assembler(nlp.dynamics)
            try:
                states = _arc_states(nlp, assembler, theta_i, theta_f, cand.gamma_rad, times)
            except AssemblyError:
                continue
        x, a, tau, lam = states
        nk = nlp.layout.N + 1
        return Guess(_pack(nlp, x, a, tau, lam), "I", _objective(nlp, tau[nk:]),
                     cand.gamma_rad, tuple(family))
    raise AssemblyError(f"none of the {len(family)} Case I arcs assembles from start to goal "
                        f"(central angles {np.rad2deg(arc_angles[0]):.0f} to "
                        f"{np.rad2deg(arc_angles[-1]):.0f} deg)")


def case_two_guess(nlp: CollocationNLP) -> Guess:
    """Linear interpolation of q from start to goal, zero velocity, acceleration, torque."""
    prob = nlp.problem
    n = nlp.layout.n
    s = _all_times(nlp)[:, None] / prob.horizon
    q = (1 - s) * prob.x_start[:n] + s * prob.x_goal[:n]
    zeros = np.zeros_like(q)
    x = np.hstack([q, zeros])
    w = _pack(nlp, x, zeros, np.zeros((len(s), nlp.layout.m)), np.zeros((len(s), nlp.layout.nc)))
    return Guess(w, "II", 0.0)


def warm_start_guess(nlp: CollocationNLP, result: TrajectoryResult) -> Guess:
    """A saved result, sampled on this transcription's grid (exact if the grid is the same)."""
    w = result.arrays.get("w")
    if w is not None and w.shape == (nlp.layout.nw,):
        return Guess(np.array(w), "warm", result.summary.get("joule_energy_J"))
    sampled = result.sample(_all_times(nlp))
    w = _pack(nlp, sampled["x"], sampled["a"], sampled["tau"], sampled["lam"])
    return Guess(w, "warm", None)


def same_input_mode(nlp: CollocationNLP) -> bool:
    """True when start and goal lie on the same assembly branch (sign of det J_p)."""
    n = nlp.layout.n
    det = batch_assembler(nlp.dynamics).input_mode_measure(
        np.vstack([nlp.problem.x_start[:n], nlp.problem.x_goal[:n]]))
    return bool(np.sign(det[0]) == np.sign(det[1]))


def automatic_guess(nlp: CollocationNLP) -> Guess:
    """Case I when start and goal share an input mode (two actuators, J_p square), else
    Case II (also for redundant actuation: no input mode there)."""
    lay = nlp.layout
    if lay.m == 2 and lay.m + lay.nc == lay.n and same_input_mode(nlp):
        return case_one_guess(nlp)
    return case_two_guess(nlp)
