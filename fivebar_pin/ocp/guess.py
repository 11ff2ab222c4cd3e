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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assembly import Assembler
from ..errors import AssemblyError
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
    assembler = Assembler(nlp.dynamics)
    act = assembler.independent
    n = nlp.layout.n
    if len(act) != 2:
        raise AssemblyError("Case I arcs need exactly two actuated joints")
    theta_i, theta_f = prob.x_start[:n][act], prob.x_goal[:n][act]
    coarse = np.linspace(0.0, prob.horizon, scan_samples)
    family = []
    for gamma in arc_angles:
        try:
            x, _, tau, _ = _arc_states(nlp, assembler, theta_i, theta_f, gamma, coarse,
                                       continuation_steps=0)
        except AssemblyError as exc:
            family.append(ArcCandidate(float(gamma), False, None, str(exc).split(";")[0]))
            continue
        if not np.allclose(x[-1, :n], prob.x_goal[:n], atol=1e-6):
            family.append(ArcCandidate(float(gamma), False, None, "ends on another branch"))
            continue
        obj = prob.joule_coefficient * np.trapezoid(np.sum(tau**2, axis=1), coarse)
        family.append(ArcCandidate(float(gamma), True, float(obj)))
    ok = [c for c in family if c.assembled]
    key = ((lambda c: c.objective_J) if prefer_objective is None
           else (lambda c: abs(c.objective_J - prefer_objective)))
    times = _all_times(nlp)
    for cand in sorted(ok, key=key):
        try:
            x, a, tau, lam = _arc_states(nlp, assembler, theta_i, theta_f, cand.gamma_rad, times)
        except AssemblyError:
            continue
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
    asm = Assembler(nlp.dynamics)
    n = nlp.layout.n
    return bool(np.sign(asm.input_mode_measure(nlp.problem.x_start[:n]))
                == np.sign(asm.input_mode_measure(nlp.problem.x_goal[:n])))


def automatic_guess(nlp: CollocationNLP) -> Guess:
    """Case I when start and goal share an input mode (and two actuators), else Case II."""
    if same_input_mode(nlp) and nlp.layout.m == 2:
        return case_one_guess(nlp)
    return case_two_guess(nlp)
