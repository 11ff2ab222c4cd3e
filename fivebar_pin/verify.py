"""Is a computed trajectory kinematically and dynamically feasible? (paper Sec. III-B)

Metrics, at the N+1 knots x_k = [q_k; v_k] with torques tau_k:
- r_p_k = |eta(q_k)| [m], r_v_k = |J(q_k) v_k| [m/s] (Eq. 10);
- e_k = dE/dt(x_k) - P_k [W], P_k = tau_k . v_actuated,k, with dE/dt evaluated along the
  analytic dynamics a_k = f(x_k, tau_k) of Eq. (8). This is zero by construction
  (dE/dt - P reduces to lambda^T J v, which vanishes on the manifold);
and at the N Nc collocation points (X_points, a_points, tau_points, lam_points):
- the dynamics residual r_kj = M(q) a + C(q, v) v + G(q) - f_p(q, v) - B tau - J(q)^T lambda
  [N m for a revolute joint's row, N for a prismatic one's], Eq. (7): the first output of
  :meth:`~fivebar_pin.dynamics.SymbolicDynamics.implicit_dynamics_fun`, the very rows
  ("dyn") every transcription constrains (``Transcription.dynamics_rows``), mapped over all
  points in one call. B holds the gears (joint torque = gear * tau), f_p the model's springs
  and dampers, M the armature, as in the NLP. ``dynamics_residual_max`` is its largest
  absolute entry. It is the one check that the saved torques (and loop forces) produce the
  saved motion: the other checks see a torque error only through the work it does;
and per element:
- energy balance: E(x_{k+1}) - E(x_k) - integral of tau . theta_dot dt (Radau quadrature
  over the element's collocation points) [J], plus the work the model's dampers dissipated
  over the element, integral v^T D v dt (same quadrature; E includes the springs' energy,
  the actuator power uses the joint torques gear * tau);
- re-simulation: each element integrated from x_k under the element's torque polynomial
  (Lagrange through the collocation torques) with RK4 on f(x, tau), compared with x_{k+1}
  (a restart at every knot, not one run from x_0).

The dynamics residual is the same for every transcription, scheme and horizon: plain
(basic), Baumgarte, local coordinates and projection all constrain Eq. (7) by the same rows
at every collocation point (Baumgarte changes only the acceleration-level closure rows,
J a + Jdot v + alpha J v + beta eta, which are not part of it); Gauss-Legendre points are
collocation points like Radau's; a free final time enters h, which Eq. (7) does not contain;
with redundant actuation it holds for the torques the NLP chose. With projected collocation
states (``project_points``) the rows are evaluated at the projected states, which are what a
result saves as X_points (the unprojected ones are X_points_unprojected), so the residual
is taken there too.

The paper aggregates with (1/N) sqrt(sum_k r_k^2) ("paper" values); the conventional RMS
sqrt(mean r_k^2) is reported beside it.

GATED (a result is rejected, with a reason naming the check, when one fails):
- the paper's limits on its aggregates: r_p <= 1e-9 m, r_v <= 1e-9 m/s, e <= 1e-4 W;
- the projection jump max |x_{k+1} - x~_{k+1}| <= 1e-4 (rad, rad/s), which Eq. (19) itself
  does not bound (not for plain collocation, whose continuity rows make it zero). A
  converged projection only removes the collocation's local truncation error: measured on
  Example 1, 1.6e-10 at N = 100 and 1.6e-5 at N = 20 (it scales like h^7 for Nc = 4). A
  jump to another assembly branch is orders of magnitude larger than 1e-4;
- the element energy balances, summed in absolute value, below 1 % of the actuators' work
  throughput, integral |tau . theta_dot| dt (not in the paper). The velocity rows of
  Eq. (19) can remove (or add) mechanical energy at every knot; where a task needs braking
  (negative work, e.g. a link falling under gravity to a rest state) an optimiser can use
  the projection as a free brake at every knot, within the jump bound, and every paper
  criterion still passes. (A jump at its bound is also reported as a warning.);
- the dynamics residual, dynamics_residual_max <= ACCEPT_DYNAMICS = 1e-8 (N m or N). The
  rows enter the NLP unscaled (only the closure rows are divided by ``length_scale``), so a
  solve that IPOPT ends with Solve_Succeeded meets them to its absolute constr_viol_tol
  (``SolverOptions.constr_viol_tol``, 1e-11) in these very units; the verifier evaluates the
  same expression again, in another order of operations (rounding of about 1e-16 of the
  terms, which reach tens of N m for the dual-Panda; measured: 0 to 1.3e-12 on every
  converged result the test suite plans, 1e-12 for the dual-Panda). 1e-8 leaves a factor of
  1000 above the solver's tolerance and is far below any torque that matters: on Example 1
  (N = 100) a 0.05 N m error moves the re-simulated element end by 4.3e-4 rad, so 1e-8 N m
  moves it by 9e-11 rad, less than the collocation's own truncation error (1.5e-10 rad). It
  rejects a solve that stopped at IPOPT's "acceptable" level with the dynamics closed only
  to acceptable_constr_viol_tol (IPOPT's default 1e-2), and a file whose torques were
  changed after the solve (the energy balance misses a change that does no work);
- the knot torques: each is its element's torque polynomial (Lagrange through the
  collocation torques) at the element's end, at t = 0 the first element's at its start, as
  the planner derives them (:func:`fivebar_pin.ocp.collocation.knot_values`); they are what
  a result plays, samples and feeds forward, so a mismatch beyond round-off
  (ACCEPT_KNOT_TORQUE = 1e-9 of the largest torque, at least 1e-9 N m) rejects;
- the re-simulation: each element integrated from its knot under its torque polynomial
  must end within ACCEPT_RESIM_RTOL = 1 % of the largest element step of the trajectory
  (max |q_{k+1} - q_k| over knots and coordinates, ``resim_step_q``; the same for the
  velocities) of the next knot, plus ACCEPT_RESIM_ATOL = 1e-8 for a motion that barely
  moves. This is the check that the torques produce the planned motion BETWEEN the
  collocation points: Eq. (7) holds at the points by construction, and with as many
  actuators and closure rows as joints it holds for any acceleration, so the dynamics
  residual cannot see a mesh that does not resolve the motion. Measured (re-simulation error
  over the largest step, positions / velocities): Example 1 at N = 100 1e-9 / 2.4e-9, N = 20
  1.8e-5 / 1.3e-4, N = 10 1.1e-3 / 1.5e-3; a 3-RRR switch (``--to-actuated 0.05 0.05 0.05``)
  at N = 10 2.9 / 2.5 (the "trajectory" is an artefact of the mesh: 2.93 rad off after one
  element) and at N = 50 0.023 / 0.022; the dual-Panda benchmark at N = 10 0.041 / 0.11.
  The 1 % is the energy balance's tolerance below, applied to the motion. The error is the
  collocation's local truncation error (plus RK4's, 20 steps an element; an independent
  DOP853 integration of the 3-RRR case agreed to 2 %), so a rejected result is refined by a
  finer mesh;
- every metric finite: a NaN or inf anywhere (e.g. a re-simulation that blew up on an
  unstable model) rejects, naming the metric.

REPORTED ONLY (no limit): the conventional RMS and the maxima of r_p, r_v, e; the energy
balance's maximum and signed sum and the actuators' work.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from .disk_cache import cached_function
from .dynamics import SymbolicDynamics
from .ocp.collocation import knot_values, lagrange_basis  # pure polynomial algebra

ACCEPT_R_P = 1e-9  # [m]
ACCEPT_R_V = 1e-9  # [m/s]
ACCEPT_E = 1e-4  # [W]
ACCEPT_JUMP = 1e-4  # [rad, rad/s]
ACCEPT_ENERGY_RTOL = 0.01  # summed element energy-balance errors / integral |tau . theta_dot|
# [N m or N] largest |M a + C v + G - f_p - B tau - J^T lambda| at a collocation point: 1000 x
# IPOPT's constr_viol_tol (SolverOptions, 1e-11), which holds these unscaled rows (docstring)
ACCEPT_DYNAMICS = 1e-8
# knot torques against the collocation torques' polynomials, relative to max(1, max |tau|):
# the planner computes them by the same formula, so only an edit leaves more than round-off
ACCEPT_KNOT_TORQUE = 1e-9
# re-simulated element ends against the next knot, relative to the largest element step (of
# the positions, and of the velocities), plus an absolute floor for a motion that barely moves
ACCEPT_RESIM_RTOL = 0.01
ACCEPT_RESIM_ATOL = 1e-8  # [rad or m, rad/s or m/s]


def _energy_leak_cause(jump: float, metrics: dict) -> str:
    """What an energy balance that does not close points at: the jump between elements when
    there is one beyond round-off (1e-6, a hundredth of the jump bound), else the drift off
    the closure manifold (there the loop forces do work, lambda . J v), else the mesh."""
    if jump >= 1e-2 * ACCEPT_JUMP:
        return "the transcription's jump between elements, e.g. the projection of Eq. 19, acts " \
               "as a source or a brake"
    if not (metrics["r_p_m"] <= ACCEPT_R_P and metrics["r_v_mps"] <= ACCEPT_R_V):
        return ("the motion drifts off the closure manifold, where the loop forces do work "
                "(lambda . J v)")
    return "the mesh does not resolve the motion"


def _max_abs(values: np.ndarray) -> float:
    """Largest absolute entry; NaN if any entry is NaN (np.max propagates it), 0 if empty."""
    values = np.asarray(values, float)
    return float(np.max(np.abs(values))) if values.size else 0.0


def paper_aggregate(values: np.ndarray, n_elements: int) -> float:
    """(1/N) sqrt(sum_k x_k^2), the paper's aggregate of r_p, r_v, e and RMS torque."""
    return float(np.sqrt(np.sum(np.square(values))) / n_elements)


def rms(values: np.ndarray, axis=None):
    """Conventional root mean square sqrt(mean x^2)."""
    return np.sqrt(np.mean(np.square(values), axis=axis))


@dataclass(frozen=True)
class Verification:
    r_p_m: float  # paper aggregate
    r_v_mps: float
    e_W: float
    r_p_rms_m: float  # conventional RMS
    r_v_rms_mps: float
    e_rms_W: float
    r_p_max_m: float
    r_v_max_mps: float
    max_projection_jump: float
    energy_balance_max_J: float
    energy_balance_sum_J: float
    energy_balance_abs_sum_J: float  # sum_k |E(x_k+1) - E(x_k) - W_k|
    actuator_work_abs_J: float  # integral of |tau . theta_dot| dt, the energy flow scale
    resim_max_error_q: float  # [rad or m]
    resim_max_error_v: float  # [rad/s or m/s]
    resim_step_q: float  # [rad or m] largest |q_{k+1} - q_k| entry: the gate's scale
    resim_step_v: float  # [rad/s or m/s] largest |v_{k+1} - v_k| entry
    dynamics_residual_max: float  # [N m or N] max |Eq. (7) residual| over the collocation points
    knot_torque_mismatch_max: float  # [N m or N] max |tau_k - element polynomial at the knot|
    accepted: bool
    reasons: tuple[str, ...]

    def as_dict(self) -> dict:
        """The metrics, with ``accepted`` / ``reasons`` as ``checks_passed`` /
        ``check_reasons``: only :func:`fivebar_pin.result.acceptance` says ``accepted``."""
        d = asdict(self)
        d["checks_passed"] = d.pop("accepted")
        d["check_reasons"] = list(d.pop("reasons"))
        return d


class Verifier:
    """Builds the verification functions once for a mechanism and a collocation scheme.

    Args:
        dynamics: the symbolic dynamics.
        tau_nodes: (Nc,) collocation points in (0, 1] of the scheme, w: (Nc,) its weights.
        substeps: RK4 steps per element for the re-simulation.
    """

    def __init__(self, dynamics: SymbolicDynamics, tau_nodes: np.ndarray, w: np.ndarray,
                 substeps: int = 20):
        self.dynamics = dynamics
        self.tau_nodes, self.w = np.asarray(tau_nodes), np.asarray(w)
        mech = dynamics.mechanism
        self.n, self.m = mech.nv, mech.n_actuated
        self.act = mech.actuated_indices()
        mech_key = {"mechanism": dynamics.fingerprint}
        # both are derived once per mechanism (and nodes) and kept on disk with the
        # dynamics' functions: building them costs about 28 ms of every verification
        self._resim = cached_function(
            {"function": "Verifier.resimulate_element", **mech_key,
             "nodes": [float(s) for s in self.tau_nodes], "substeps": int(substeps)},
            lambda: self._resimulation(substeps))
        self._gears = None if np.all(mech.gears == 1.0) else np.asarray(mech.gears, float)
        damped = mech.passive is not None and mech.passive.has_damping
        self._dissipation = dynamics.dissipation_fun() if damped else None
        self._e = cached_function({"function": "Verifier.energy_residual", **mech_key},
                                  self._energy_residual)
        self._fc = dynamics.constraint_expr_fun()
        self._energy = dynamics.energy_fun()
        # the NLP's own dynamics rows (Transcription.dynamics_rows): Eq. (7) with gears,
        # springs, dampers and armature exactly as the transcription constrains them
        self._implicit = dynamics.implicit_dynamics_fun()

    def _resimulation(self, substeps: int) -> ca.Function:
        """x_{k+1} of one element: RK4 with ``substeps`` steps on f(x, tau) under the
        element's torque polynomial (Lagrange through the collocation torques)."""
        f = self.dynamics.forward_dynamics_fun()
        x0 = ca.MX.sym("x0", 2 * self.n)
        taus = ca.MX.sym("tau_points", self.m, len(self.tau_nodes))
        h = ca.MX.sym("h")
        x = x0
        for i in range(substeps):
            s0, s1 = i / substeps, (i + 1) / substeps
            sm = 0.5 * (s0 + s1)
            t0, tm, t1 = (taus @ ca.DM(lagrange_basis(self.tau_nodes, s)) for s in (s0, sm, s1))
            dt = h / substeps
            k1 = f(x, t0)[0]
            k2 = f(x + dt / 2 * k1, tm)[0]
            k3 = f(x + dt / 2 * k2, tm)[0]
            k4 = f(x + dt * k3, t1)[0]
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("resimulate_element", [x0, taus, h], [x])

    def _energy_residual(self) -> ca.Function:
        """e(q, v, tau) = dE/dt - P_actuators (+ the dampers' power) [W] along Eq. (8)."""
        dynamics = self.dynamics
        qs, vs, ts = ca.MX.sym("q", self.n), ca.MX.sym("v", self.n), ca.MX.sym("tau", self.m)
        xdot, _ = dynamics.forward_dynamics_fun()(ca.vertcat(qs, vs), ts)
        power_k = ca.dot(ts if self._gears is None else ts * ca.DM(self._gears),
                         vs[self.act.tolist()])
        e_k = dynamics.energy_rate_fun()(qs, vs, xdot[self.n:]) - power_k
        if self._dissipation is not None:  # dE/dt = P_actuators - v^T D v: not a residual
            e_k = e_k + self._dissipation(vs)
        return ca.Function("energy_residual", [qs, vs, ts], [e_k])

    def dynamics_residual(self, X_points, a_points, tau_points, lam_points) -> np.ndarray:
        """(N, Nc, nv) Eq. (7) residual M a + C v + G - f_p - B tau - J^T lambda [N m or N]
        at every collocation point: the NLP's dynamics rows, mapped over all points at once."""
        X = np.asarray(X_points, float)
        n_el, n_pts = X.shape[:2]
        count = n_el * n_pts
        flat = X.reshape(count, 2 * self.n)

        def columns(values, width):
            return np.asarray(values, float).reshape(count, width).T

        r_dyn, _ = self._implicit.map(count)(
            flat[:, : self.n].T, flat[:, self.n:].T, columns(a_points, self.n),
            columns(tau_points, self.m), columns(lam_points, self.dynamics.nc))
        return np.array(r_dyn).T.reshape(n_el, n_pts, self.n)

    def verify(self, t, q, v, tau, X_points, tau_points, x_tilde=None,
               check_jump: bool = True, *, a_points, lam_points) -> Verification:
        """Metrics of a trajectory (arrays as in :mod:`fivebar_pin.result`): knots t, q, v,
        tau; collocation states X_points (those where the dynamics rows were evaluated: the
        projected ones with ``project_points``), accelerations a_points, torques tau_points
        and loop forces lam_points; x_tilde the unprojected element ends (the jump)."""
        n_el = len(t) - 1
        h = np.diff(t)
        x = np.hstack([q, v])
        K = len(t)
        fc = np.array(self._fc.map(K)(x.T)).T
        nc = fc.shape[1] // 2
        r_p = np.linalg.norm(fc[:, :nc], axis=1)
        r_v = np.linalg.norm(fc[:, nc:], axis=1)
        e = np.array(self._e.map(K)(q.T, v.T, tau.T)).ravel()
        energy = np.array(self._energy.map(K)(q.T, v.T)).ravel()
        X = np.asarray(X_points)
        tau_joint = tau_points if self._gears is None else tau_points * self._gears
        power = np.einsum("kjm,kjm->kj", tau_joint, X[:, :, self.n + self.act])
        work = h * (power @ self.w)
        balance = np.diff(energy) - work
        if self._dissipation is not None:  # + the work the dampers took out of the element
            v_points = X[:, :, self.n:].reshape(-1, self.n)
            p_d = np.array(self._dissipation.map(len(v_points))(v_points.T)).reshape(X.shape[:2])
            balance = balance + h * (p_d @ self.w)
        taus = [np.asarray(tau_points[k]).T for k in range(n_el)]
        x_end = np.array(self._resim.map(n_el)(x[:-1].T, ca.horzcat(*taus), h)).T
        err = np.abs(x_end - x[1:])
        jump = float(np.max(np.abs(x[1:] - x_tilde))) if x_tilde is not None else 0.0
        metrics = dict(
            r_p_m=paper_aggregate(r_p, n_el), r_v_mps=paper_aggregate(r_v, n_el),
            e_W=paper_aggregate(e, n_el), r_p_rms_m=float(rms(r_p)),
            r_v_rms_mps=float(rms(r_v)), e_rms_W=float(rms(e)),
            r_p_max_m=float(r_p.max()), r_v_max_mps=float(r_v.max()),
            max_projection_jump=jump,
            energy_balance_max_J=float(np.max(np.abs(balance))),
            energy_balance_sum_J=float(np.sum(balance)),
            energy_balance_abs_sum_J=float(np.sum(np.abs(balance))),
            actuator_work_abs_J=float(np.sum(h * (np.abs(power) @ self.w))),
            resim_max_error_q=float(err[:, : self.n].max()),
            resim_max_error_v=float(err[:, self.n:].max()),
            resim_step_q=_max_abs(np.diff(q, axis=0)), resim_step_v=_max_abs(np.diff(v, axis=0)),
            knot_torque_mismatch_max=_max_abs(np.asarray(tau, float)
                                              - knot_values(self.tau_nodes, tau_points)),
            dynamics_residual_max=_max_abs(self.dynamics_residual(X, a_points, tau_points,
                                                                  lam_points)))
        # a NaN or inf anywhere rejects, naming the metric (and is not compared below: a
        # comparison with NaN would only repeat it)
        bad = {k for k, value in metrics.items() if not np.isfinite(value)}
        finite_input = all(np.all(np.isfinite(np.asarray(a, float))) for a in (q, v, tau_points))
        reasons = [f"{k} is {metrics[k]} (not finite" + (
            ": the re-simulation from the knots diverged)"  # not when the knots themselves are
            if k.startswith("resim_max_error_") and finite_input else ")")
            for k in metrics if k in bad]

        def over(key, limit):
            return key not in bad and not metrics[key] <= limit

        if over("r_p_m", ACCEPT_R_P):
            reasons.append(f"r_p = {metrics['r_p_m']:.3g} m > {ACCEPT_R_P:g}")
        if over("r_v_mps", ACCEPT_R_V):
            reasons.append(f"r_v = {metrics['r_v_mps']:.3g} m/s > {ACCEPT_R_V:g}")
        if over("e_W", ACCEPT_E):
            reasons.append(f"e = {metrics['e_W']:.3g} W > {ACCEPT_E:g}")
        if check_jump and over("max_projection_jump", ACCEPT_JUMP * (1 + 1e-6)):
            # IPOPT meets the bound to ~1e-11
            reasons.append(f"projection jump {jump:.3g} > {ACCEPT_JUMP:g}")
        if over("knot_torque_mismatch_max", ACCEPT_KNOT_TORQUE * max(1.0, _max_abs(tau_points))):
            reasons.append(
                f"knot torques differ from the collocation torques' polynomials by "
                f"{metrics['knot_torque_mismatch_max']:.3g} (N m or N): the knot torques "
                "(played, sampled, fed forward) are not the solution's")
        if over("dynamics_residual_max", ACCEPT_DYNAMICS):
            reasons.append(
                f"dynamics residual {metrics['dynamics_residual_max']:.3g} (N m or N) > "
                f"{ACCEPT_DYNAMICS:g}: the torques and loop forces do not produce the motion "
                "(Eq. 7, M a + C v + G - B tau - J^T lambda, at a collocation point)")
        drift = [(part, unit, metrics[f"resim_max_error_{part}"], metrics[f"resim_step_{part}"])
                 for part, unit in (("q", "rad or m"), ("v", "rad/s or m/s"))
                 if f"resim_step_{part}" not in bad and over(
                     f"resim_max_error_{part}",
                     ACCEPT_RESIM_RTOL * metrics[f"resim_step_{part}"] + ACCEPT_RESIM_ATOL)]
        if drift:
            reasons.append(
                "re-simulation: integrated from each knot under its element's torques, the "
                "mechanism ends "
                + " and ".join(f"{error:.3g} ({unit}) from the next knot's "
                               f"{'positions' if part == 'q' else 'velocities'}"
                               for part, unit, error, _ in drift)
                + f", more than {100 * ACCEPT_RESIM_RTOL:g} % of the largest element step ("
                + " and ".join(f"{step:.3g}" for *_, step in drift)
                + f"): the torques do not produce the planned motion, which the mesh ({n_el} "
                "elements) does not resolve"
                + (" (and the optimiser uses the jump to leave the dynamics)"
                   if jump >= 0.99 * ACCEPT_JUMP else "")
                + ": refine the mesh")
        leak, flow = metrics["energy_balance_abs_sum_J"], metrics["actuator_work_abs_J"]
        if "energy_balance_abs_sum_J" not in bad and "actuator_work_abs_J" not in bad and \
                not leak <= ACCEPT_ENERGY_RTOL * flow:
            reasons.append(
                f"energy balance: the elements gain or lose {leak:.3g} J that the actuators did "
                f"not supply, more than {100 * ACCEPT_ENERGY_RTOL:g} % of the actuators' work "
                f"{flow:.3g} J ({_energy_leak_cause(jump, metrics)})")
        return Verification(**metrics, accepted=not reasons, reasons=tuple(reasons))
