"""Robustness of an optimal trajectory to torque disturbances: paper Section III-C, Eq. (21).

A feedforward PI(D) controller on the actuated joints tracks the optimum under a constant
disturbance tau_d, the closed chain is re-simulated with Eq. (8), and the settling time T_ss
and the Joule (thermal) loss E at T_ss are reported. Conventions: SI units, Pinocchio joint
order for q, v; actuated-joint order for torques and errors.

Integration: at each control step t_k (step h, default T/N) the torque of Eq. (21) is held
constant (zero-order hold) and x = [q; v] is advanced by classical RK4 on the constrained
dynamics of Eq. (8), with ``ceil(h / max_substep)`` substeps (default max_substep = 5 ms);
afterwards q is re-projected onto eta(q) = 0 (minimum-norm Newton steps) and v onto
null(J(q)), so that the drift of the index-3 DAE does not accumulate (sizes recorded).
On a frictionless model Eq. (21) has no damping term: it may never settle. ``kd > 0`` or
``joint_damping > 0`` (a generalized force -c v on every Pinocchio joint, i.e. on each
relative joint angle) give damped variants.
"""

from __future__ import annotations

import inspect
import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np

from .dynamics import SymbolicDynamics
from .checks import check_flag, check_instance, check_number, describe_value, real_vector
from .errors import ProblemError, ResultFileError
from .mechanism import Mechanism
from .evaluate import joule_energy
from .fingerprint import mechanism_fingerprint
from .ocp.collocation import CollocationScheme, collocation, lagrange_basis
from .result import TrajectoryResult

def sign_patterns(m: int) -> dict[str, tuple[int, ...]]:
    """All 2^m sign choices of the disturbance, keyed "++", "+-", ... ("+", "-" for m = 1)."""
    return {"".join("+" if s > 0 else "-" for s in signs): signs
            for signs in itertools.product((1, -1), repeat=m)}




@dataclass(frozen=True)
class PIGains:
    """Diagonal gains of Eq. (21) on the actuated joints.

    Attributes:
        kp: [Nm/rad] proportional gain K_P.
        ki: [Nm/rad] integral gain K_I on the per-step sum sum_j e_j, as Eq. (21) writes it
            (so the continuous-time integral gain is ki / h [Nm/(rad s)]).
        kd: [Nm s/rad] derivative gain on edot = theta_dot* - theta_dot (not in Eq. 21).
    """

    kp: float = 1.0
    ki: float = 0.1
    kd: float = 0.0

    def __post_init__(self):
        for name in ("kp", "ki", "kd"):  # numpy scalars are kept as plain float
            object.__setattr__(self, name, check_number(f"PI gain {name}", getattr(self, name),
                                                        "nonnegative",
                                                        what="a finite number >= 0"))


@dataclass(frozen=True, eq=False)
class TrackingRun:
    """One closed-loop simulation. Arrays at the control steps t_k, k = 0..K.

    Attributes:
        t: (K+1,) [s]. q, v: (K+1, nv) [rad, rad/s]. tau: (K+1, m) applied torques [Nm]
            (tau[k] acts on [t_k, t_k + h]; the last row is the torque the law would apply).
        thermal_energy: (K+1,) E_k = (R/Kt^2) sum_{j=0..k} h tau_j^T tau_j [J], as the paper
            defines it (E_k includes the step that starts at t_k).
        settled: both actuated angles ended within the stop band after staying in the
            settling band. settling_time_s: T_ss [s] (None if not settled).
        thermal_loss_J: E at T_ss, or at the end of the run if not settled [J].
        reason: "settled", or why not ("NaN state at t = ...", "diverged", "not settled by
            t_max"). After a NaN state the arrays end at the last finite sample.
        max_tracking_error_rad: max |e_k| over the run and both joints [rad].
        max_projection: largest re-projection correction, ||dq|| [rad] and ||dv|| [rad/s].
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    thermal_energy: np.ndarray
    settled: bool
    settling_time_s: float | None
    thermal_loss_J: float
    reason: str
    max_tracking_error_rad: float
    max_projection: tuple[float, float]
    gains: PIGains
    disturbance: np.ndarray
    joint_damping: float
    step: float  # control step h [s]


def pinocchio_expresses(mechanism: Mechanism) -> bool:
    """True when every closure is a Pinocchio rigid constraint (point or whole frame)."""
    from .errors import ModelError

    try:
        mechanism.constraint_models()
    except ModelError:
        return False
    return True


class _Accel:
    """Joint accelerations of Eq. (8) for a generalized force f [Nm], two independent paths:
    Pinocchio's proximal ``constraintDynamics`` (Mechanism.forward_dynamics_pinocchio) or
    the KKT solve of the CasADi model (SymbolicDynamics.forward_dynamics_generalized_fun)."""

    def __init__(self, mechanism: Mechanism, kind: str, symbolic: SymbolicDynamics | None):
        if kind == "auto":  # Pinocchio where its rigid constraints express every closure
            kind = "pinocchio" if pinocchio_expresses(mechanism) else "casadi"
        self.kind = kind
        self.mechanism = mechanism
        if kind == "casadi":
            self.fun = (symbolic or SymbolicDynamics(mechanism)).forward_dynamics_generalized_fun()
        elif kind != "pinocchio":
            raise ProblemError(f"dynamics must be 'auto', 'pinocchio' or 'casadi', got "
                               f"{describe_value(kind)}")

    def __call__(self, q, v, f):
        if self.kind == "pinocchio":
            return self.mechanism.forward_dynamics_pinocchio(q, v, generalized_force=f)
        return np.array(self.fun(np.r_[q, v], f)[0]).ravel()[len(q):]


def project_state(mechanism: Mechanism, q, v, iters: int = 4, tol: float = 1e-13):
    """(q, v) -> (q', v', |dq|, |dv|): q' on eta = 0 (min-norm Newton), v' in null(J(q'))."""
    q0 = np.array(q, float)
    q, _ = mechanism.project_to_closure(q0, tol, iters)
    jac = mechanism.closure_jacobian(q)
    dv = np.linalg.lstsq(jac, jac @ v, rcond=None)[0]
    return q, v - dv, float(np.linalg.norm(q - q0)), float(np.linalg.norm(dv))


def _rk4(accel, q, v, f, c, dt):
    """One classical RK4 step of q' = v, v' = a(q, v, f - c v)."""
    def rhs(qq, vv):
        return vv, accel(qq, vv, f - c * vv)
    k1 = rhs(q, v)
    k2 = rhs(q + dt / 2 * k1[0], v + dt / 2 * k1[1])
    k3 = rhs(q + dt / 2 * k2[0], v + dt / 2 * k2[1])
    k4 = rhs(q + dt * k3[0], v + dt * k3[1])
    return (q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def _reference(result: TrajectoryResult, t: float, knots: bool):
    """(x*, tau*) at t <= T: the knot arrays if ``knots`` (t is a knot time), else element k's
    collocation polynomials (state through [x_k, X_k1..X_kNc], torque through tau_k1..tau_kNc,
    extrapolated at the element's start for Radau), t in [t_k, t_k+1)."""
    tk = np.asarray(result.t)
    k = min(int(np.searchsorted(tk, t + 1e-9 * (tk[1] - tk[0]), side="right")) - 1, tk.size - 2)
    if knots:
        k = int(np.argmin(np.abs(tk - t)))
        return np.r_[result.q[k], result.v[k]], np.asarray(result.tau[k], float)
    h = tk[k + 1] - tk[k]
    c, s = (np.asarray(result.t_points[k]) - tk[k]) / h, (t - tk[k]) / h
    x = np.vstack([np.r_[result.q[k], result.v[k]], result.X_points[k]])
    return lagrange_basis(np.r_[0.0, c], s) @ x, lagrange_basis(c, s) @ result.tau_points[k]


def result_joule_coefficient(result: TrajectoryResult) -> float:
    """R/Kt^2 [W / (N m)^2] the result was planned with: ``summary["settings"]
    ["joule_coefficient"]``, where plan_switch writes it; 1 (the documented default) for a
    result that does not record it. ResultFileError for a recorded value that is not a
    positive number."""
    settings = result.summary.get("settings")
    value = settings.get("joule_coefficient") if isinstance(settings, dict) else None
    if value is None:
        return 1.0
    try:
        return check_number("joule_coefficient", value, "positive")
    except ProblemError:
        where = f"{result.path}: " if getattr(result, "path", None) else ""
        raise ResultFileError(f"{where}summary settings joule_coefficient must be a positive "
                              f"number, got {describe_value(value)}") from None


def _check_pair(mechanism, result) -> None:
    """ProblemError unless mechanism is a Mechanism and result a TrajectoryResult;
    ResultFileError unless the result was computed for this mechanism."""
    check_instance("mechanism", mechanism, Mechanism)
    check_instance("result", result, TrajectoryResult, what="a TrajectoryResult "
                   "(plan_switch(...) or TrajectoryResult.load(path))")
    result.check_mechanism(mechanism)


def _disturbance(disturbance, mechanism: Mechanism) -> np.ndarray:
    """The constant disturbance as a new (m,) float array; ProblemError for another shape,
    a non-numeric or complex value, NaN or inf (naming it)."""
    m = mechanism.n_actuated
    expected = (f"disturbance must be {m} finite torques [N m], one per actuated joint "
                f"({', '.join(mechanism.actuated_joints)})")
    array = real_vector(disturbance, m, expected)  # a copy: never the caller's array
    if not np.all(np.isfinite(array)):
        raise ProblemError(f"{expected}, got {array.tolist()} (NaN or inf)")
    return array


def simulate_tracking(mechanism: Mechanism, result: TrajectoryResult, disturbance,
                      gains: PIGains = PIGains(), step: float | None = None,
                      t_max: float | None = None, joint_damping: float = 0.0,
                      settle_band_deg: float = 1.5, stop_band_deg: float = 1.0,
                      dynamics: str = "auto", control: bool = True,
                      feedforward: bool = True, max_substep: float = 5e-3,
                      dwell_s: float | None = None, diverge_rad: float = 1.0,
                      joule_coefficient: float | None = None,
                      symbolic: SymbolicDynamics | None = None) -> TrackingRun:
    """Simulate the feedforward PI law of Eq. (21) from x*_0 under a constant disturbance.

    tau_k = tau*_k + tau_d + Kp e_k + Ki sum_{j=1..k} e_j (+ Kd edot_k), e_k = theta*_k -
    theta_k. At the knot step (step = T/N) tau*_k, theta*_k are the knot arrays, as in the
    paper; on any other step, the collocation polynomials of the element holding t_k. For
    t > T, theta* = theta*_N and tau* = the static holding torque at x_N (Eq. 8, x_dot = 0).
    The run stops when both angles are within stop_band of theta*_N after staying within
    settle_band for dwell_s (settled), at t_max, on a NaN, or once |e| > diverge_rad.

    Args:
        mechanism: the closed chain of ``result``.
        result: the optimum (t, q, v, tau, t_points, X_points, tau_points are read).
        disturbance: (m,) constant tau_d [Nm].
        gains: Eq. (21) gains. step: control step h [s] (default T/N).
        t_max: end of the run [s] (default 10 T). joint_damping: c [Nm s/rad].
        settle_band_deg, stop_band_deg: [deg] settling and stopping bands about theta*_N.
        dynamics: "pinocchio" (numeric constraintDynamics), "casadi" (SymbolicDynamics), or
            "auto" (default): Pinocchio unless it cannot express a closure (a spatial
            revolute or prismatic loop joint, a coupling), then CasADi.
        control, feedforward: False drops the feedback / the tau* terms (open-loop checks).
        max_substep: largest RK4 substep [s]. dwell_s: time [s] the angles must stay in the
            settling band before the run stops (default T). diverge_rad: |e| [rad] taken as
            divergence. joule_coefficient: R/Kt^2 [W / (N m)^2] (default: the result's own,
            summary["settings"]["joule_coefficient"], or 1 for a result that records none).
        symbolic: a SymbolicDynamics to reuse (holding torque, casadi path).

    Returns:
        TrackingRun; T_ss is the time after which both angles stay within +/- settle_band.

    Raises:
        ProblemError: an argument of the wrong type, shape or range (naming it): a
            disturbance that is not m finite numbers, step, t_max, bands, max_substep or
            diverge_rad <= 0, negative damping or dwell, a flag that is not a bool.
        ResultFileError: ``result`` was computed for another mechanism.
    """
    _check_pair(mechanism, result)
    tau_d = _disturbance(disturbance, mechanism)
    check_instance("gains", gains, PIGains)
    step = check_number("step", step, "positive", optional=True, what="a positive number "
                        "of seconds (the control step h)")
    t_max = check_number("t_max", t_max, "positive", optional=True,
                         what="a positive number of seconds")
    joint_damping = check_number("joint_damping", joint_damping, "nonnegative")
    settle_band = check_number("settle_band_deg", settle_band_deg, "positive",
                               what="a positive angle [deg]")
    stop_band = check_number("stop_band_deg", stop_band_deg, "positive",
                             what="a positive angle [deg]")
    control, feedforward = check_flag("control", control), check_flag("feedforward", feedforward)
    max_substep = check_number("max_substep", max_substep, "positive",
                               what="a positive number of seconds")
    dwell_s = check_number("dwell_s", dwell_s, "nonnegative", optional=True,
                           what="a number of seconds >= 0")
    diverge_rad = check_number("diverge_rad", diverge_rad, "positive",
                               what="a positive angle [rad]")
    if not (isinstance(dynamics, str) and dynamics in ("auto", "pinocchio", "casadi")):
        raise ProblemError(f"dynamics must be 'auto', 'pinocchio' or 'casadi', got "
                           f"{describe_value(dynamics)}")
    if symbolic is not None and not (isinstance(symbolic, SymbolicDynamics) and (
            symbolic.mechanism is mechanism or mechanism_fingerprint(symbolic.mechanism)
            == mechanism_fingerprint(mechanism))):
        raise ProblemError("symbolic must be None or a SymbolicDynamics of this mechanism, got "
                           + (f"one of {symbolic.mechanism.name!r}"
                              if isinstance(symbolic, SymbolicDynamics)
                              else describe_value(symbolic)))
    coef = (result_joule_coefficient(result) if joule_coefficient is None else
            check_number("joule_coefficient", joule_coefficient, "positive",
                         what="a positive number (R/Kt^2) or None (the result's own)"))
    sym = symbolic or SymbolicDynamics(mechanism)
    accel = _Accel(mechanism, dynamics, sym)
    act, B = mechanism.actuated_indices(), mechanism.actuation_matrix
    nv, T, h_knot = mechanism.nv, float(result.t[-1]), float(result.t[1] - result.t[0])
    h = h_knot if step is None else step
    t_max = 10 * T if t_max is None else t_max
    dwell = T if dwell_s is None else dwell_s
    n_sub = max(1, math.ceil(h / max_substep - 1e-9))
    dt, knots = h / n_sub, abs(h - h_knot) < 1e-9 * h
    x_end = np.r_[result.q[-1], result.v[-1]]
    tau_hold = sym.static_torques(np.asarray(result.q[-1]))[0]
    settle, stop = np.deg2rad(settle_band), np.deg2rad(stop_band)
    q, v = project_state(mechanism, result.q[0], result.v[0])[:2]
    ts, qs, vs, taus, proj, integral = [], [], [], [], [0.0, 0.0], np.zeros(len(act))
    reason, settled, k, max_err, inside_since = "not settled by t_max", False, 0, 0.0, None
    while True:
        t = k * h
        if t <= T + 1e-12:
            ref, tau_ff = _reference(result, t, knots)
        else:
            ref, tau_ff = np.r_[x_end[:nv], np.zeros(nv)], tau_hold
        e = ref[act] - q[act]
        if k >= 1:
            integral += e
        tau = tau_d + (tau_ff if feedforward else 0.0)
        if control:
            tau = tau + gains.kp * e + gains.ki * integral
            if gains.kd:
                tau = tau + gains.kd * (ref[nv:][act] - v[act])
        ts.append(t), qs.append(q.copy()), vs.append(v.copy()), taus.append(tau)
        if not np.all(np.isfinite(np.r_[q, v, tau])):
            reason = (f"NaN state at t = {t:.4g} s (Pinocchio's constrained dynamics gave NaN, "
                      "as at a singular configuration); "
                      "the run ends at the last finite state")
            if len(ts) > 1:  # keep the record (and the thermal loss) finite
                ts.pop(), qs.pop(), vs.pop(), taus.pop()
            break
        max_err = max(max_err, float(np.max(np.abs(e))))
        err_end = np.abs(x_end[:nv][act] - q[act])
        if np.max(np.abs(e)) > diverge_rad:
            reason = f"diverged: |e| = {np.max(np.abs(e)):.3g} rad > {diverge_rad} rad"
            break
        inside_since = (inside_since if inside_since is not None else t) \
            if np.all(err_end <= settle) else None
        if (t >= T - 1e-12 and inside_since is not None and t - inside_since >= dwell - 1e-12
                and np.all(err_end <= stop)):
            settled, reason = True, "settled"
            break
        if t >= t_max - 1e-12:
            break
        for _ in range(n_sub):  # RK4 on Eq. (8), torque held over the step (zero-order hold)
            q, v = _rk4(accel, q, v, B @ tau, joint_damping, dt)
        if np.all(np.isfinite(np.r_[q, v])):
            q, v, dq, dv = project_state(mechanism, q, v)
            proj = [max(proj[0], dq), max(proj[1], dv)]
        k += 1
    tau_arr = np.array(taus)
    energy = coef * h * np.cumsum(np.sum(tau_arr ** 2, axis=1))
    t_ss = round(inside_since, 12) if settled else None
    i_ss = int(round(t_ss / h)) if settled else len(ts) - 1
    return TrackingRun(np.array(ts), np.array(qs), np.array(vs), tau_arr, energy, settled, t_ss,
                       float(energy[i_ss]), reason, max_err, tuple(proj), gains, tau_d,
                       joint_damping, h)


def optimal_thermal_loss(result: TrajectoryResult, joule_coefficient: float | None = None):
    """(E*, source) [J]: summary["joule_energy_J"] if present, else the NLP objective Eq. (14)
    recomputed from tau_points with the quadrature weights of the collocation nodes.

    ``joule_coefficient``: R/Kt^2 [W / (N m)^2]; None: the result's own
    (:func:`result_joule_coefficient`). Another value rescales the summary's energy."""
    own = result_joule_coefficient(result)
    coef = own if joule_coefficient is None else check_number(
        "joule_coefficient", joule_coefficient, "positive",
        what="a positive number (R/Kt^2) or None (the result's own)")
    if "joule_energy_J" in result.summary:
        return float(result.summary["joule_energy_J"]) * (coef / own), "summary"
    t, tau = np.asarray(result.t), np.asarray(result.tau_points)
    h = float(t[1] - t[0])
    last = (result.t_points[0, -1] - t[0]) / h  # Radau's last node is the element's end
    scheme = CollocationScheme.RADAU if abs(last - 1.0) < 1e-9 else CollocationScheme.LEGENDRE
    w = collocation(scheme, tau.shape[1]).w
    return joule_energy(tau, h, w, coef), "collocation quadrature of tau_points"


def robustness_study(mechanism: Mechanism, result: TrajectoryResult, gains: PIGains = PIGains(),
                     joint_damping: float = 0.0, fraction: float = 0.03,
                     runs_out: dict | None = None, **kw) -> dict:
    """Eq. (21) under the 2^m constant disturbances tau_d = fraction [+/- tau_i_RMS] (the
    paper's four for two actuators).

    RMS is the conventional sqrt(mean_k tau_k^2) over the N+1 knot torques (NOTES.md).
    Returns a JSON-ready dict (settling_time_s None where not settled); ``kw`` goes to
    :func:`simulate_tracking`. If ``runs_out`` is a dict, the :class:`TrackingRun` of each
    sign pair is stored in it (for plots, Fig. 6).
    """
    _check_pair(mechanism, result)
    unknown = sorted(set(kw) - _TRACKING_KEYWORDS)
    if unknown:
        raise ProblemError(f"robustness_study: unknown keyword argument(s) {', '.join(unknown)} "
                           f"(simulate_tracking takes {', '.join(sorted(_TRACKING_KEYWORDS))})")
    for name, value in (("joint_damping", joint_damping), ("fraction", fraction)):
        check_number(name, value, "nonnegative", what="a finite number >= 0")
    rms = np.sqrt(np.mean(np.asarray(result.tau) ** 2, axis=0))
    if kw.get("symbolic") is None:
        kw["symbolic"] = SymbolicDynamics(mechanism)
    if kw.get("dynamics", "auto") == "auto":  # decided once for the 2^m runs
        kw["dynamics"] = "pinocchio" if pinocchio_expresses(mechanism) else "casadi"
    runs = {}
    for name, signs in sign_patterns(len(rms)).items():
        run = simulate_tracking(mechanism, result, fraction * np.array(signs) * rms, gains,
                                joint_damping=joint_damping, **kw)
        if runs_out is not None:
            runs_out[name] = run
        runs[name] = {"settling_time_s": run.settling_time_s, "thermal_loss_J": run.thermal_loss_J,
                      "settled": run.settled, "reason": run.reason,
                      "max_tracking_error_rad": run.max_tracking_error_rad}
    e_opt, source = optimal_thermal_loss(result, kw.get("joule_coefficient"))
    return {"result_accepted": result.accepted,
            "result_rejection_reasons": result.rejection_reasons,
            "runs": runs, "all_settled": all(r["settled"] for r in runs.values()),
            "worst_thermal_loss_J": max(r["thermal_loss_J"] for r in runs.values()),
            "optimal_thermal_loss_J": e_opt, "optimal_thermal_loss_source": source,
            "tau_rms_Nm": rms.tolist(), "gains": asdict(gains), "joint_damping": joint_damping,
            "disturbance_fraction": fraction,
            "dynamics": kw["dynamics"]}


#: the keyword arguments robustness_study passes on to simulate_tracking
_TRACKING_KEYWORDS = frozenset(inspect.signature(simulate_tracking).parameters) - {
    "mechanism", "result", "disturbance", "gains", "joint_damping"}
