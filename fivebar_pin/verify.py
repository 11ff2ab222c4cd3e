"""Is a computed trajectory kinematically and dynamically feasible? (paper Sec. III-B)

Metrics, at the N+1 knots x_k = [q_k; v_k] with torques tau_k:
- r_p_k = |eta(q_k)| [m], r_v_k = |J(q_k) v_k| [m/s] (Eq. 10);
- e_k = dE/dt(x_k) - P_k [W], P_k = tau_k . v_actuated,k, with dE/dt evaluated along the
  analytic dynamics a_k = f(x_k, tau_k) of Eq. (8). This is zero by construction
  (dE/dt - P reduces to lambda^T J v, which vanishes on the manifold), so two checks that
  CAN fail are added:
- energy balance per element: E(x_{k+1}) - E(x_k) - integral of tau . theta_dot dt
  (Radau quadrature over the element's collocation points) [J], plus the work the model's
  dampers dissipated over the element, integral v^T D v dt (same quadrature; E includes the
  springs' energy, the actuator power uses the joint torques gear * tau);
- re-simulation: each element integrated from x_k under the element's torque polynomial
  (Lagrange through the collocation torques) with RK4 on f(x, tau), compared with x_{k+1}.

The paper aggregates with (1/N) sqrt(sum_k r_k^2) ("paper" values); the conventional RMS
sqrt(mean r_k^2) is reported beside it. Acceptance uses the paper's definition and limits:
r_p <= 1e-9 m, r_v <= 1e-9 m/s, e <= 1e-4 W, and the projection jump
max |x_{k+1} - x~_{k+1}| <= 1e-4 (rad, rad/s), which Eq. (19) itself does not bound. A
converged projection only removes the collocation's local truncation error: measured on
Example 1, 1.6e-10 at N = 100 and 1.6e-5 at N = 20 (it scales like h^7 for Nc = 4). A jump
to another assembly branch is orders of magnitude larger than 1e-4.

One more acceptance test, not in the paper: the element energy balances, summed in absolute
value, must stay below 1 % of the actuators' work throughput, integral |tau . theta_dot| dt.
The velocity rows of Eq. (19) can remove (or add) mechanical energy at every knot; where a
task needs braking (negative work, e.g. a link falling under gravity to a rest state) an
optimiser can use the projection as a free brake at every knot, within the jump bound, and
every paper criterion still passes. (A jump at its bound is also reported as a warning.)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from .disk_cache import cached_function
from .dynamics import SymbolicDynamics
from .ocp.collocation import lagrange_basis  # pure polynomial algebra, no package imports

ACCEPT_R_P = 1e-9  # [m]
ACCEPT_R_V = 1e-9  # [m/s]
ACCEPT_E = 1e-4  # [W]
ACCEPT_JUMP = 1e-4  # [rad, rad/s]
ACCEPT_ENERGY_RTOL = 0.01  # summed element energy-balance errors / integral |tau . theta_dot|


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
    resim_max_error_q: float  # [rad]
    resim_max_error_v: float  # [rad/s]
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

    def verify(self, t, q, v, tau, X_points, tau_points, x_tilde=None,
               check_jump: bool = True) -> Verification:
        """Metrics of a trajectory (arrays as in :mod:`fivebar_pin.result`)."""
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
            resim_max_error_v=float(err[:, self.n:].max()))
        reasons = []
        if not metrics["r_p_m"] <= ACCEPT_R_P:
            reasons.append(f"r_p = {metrics['r_p_m']:.3g} m > {ACCEPT_R_P:g}")
        if not metrics["r_v_mps"] <= ACCEPT_R_V:
            reasons.append(f"r_v = {metrics['r_v_mps']:.3g} m/s > {ACCEPT_R_V:g}")
        if not metrics["e_W"] <= ACCEPT_E:
            reasons.append(f"e = {metrics['e_W']:.3g} W > {ACCEPT_E:g}")
        if check_jump and not jump <= ACCEPT_JUMP * (1 + 1e-6):  # IPOPT meets the bound to ~1e-11
            reasons.append(f"projection jump {jump:.3g} > {ACCEPT_JUMP:g}")
        leak, flow = metrics["energy_balance_abs_sum_J"], metrics["actuator_work_abs_J"]
        if not leak <= ACCEPT_ENERGY_RTOL * flow:
            reasons.append(
                f"energy balance: the elements gain or lose {leak:.3g} J that the actuators did "
                f"not supply, more than {100 * ACCEPT_ENERGY_RTOL:g} % of the actuators' work "
                f"{flow:.3g} J (the projection of Eq. 19 acts as a source or a brake)")
        return Verification(**metrics, accepted=not reasons, reasons=tuple(reasons))
