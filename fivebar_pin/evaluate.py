"""How good is a trajectory? Joule heat, RMS torques, work W_IF, singularity crossings.

Paper Sec. III-C and IV. Units: torques [N m], energies [J], time [s].
- Joule energy, Eq. (14): (R/Kt^2) sum_k h sum_j w_j tau_kj^T tau_kj (the NLP objective,
  evaluated on the collocation torques).
- RMS torque per actuator: "RMS" is the conventional sqrt(mean_k tau_k^2) over the N+1 knot
  torques, which is what the paper's table reports; the paper's printed formula
  (1/N) sqrt(sum_k tau_k^2) is about sqrt(N) times smaller and is reported as
  ``rms_torque_paper_formula_Nm``.
- W_IF = E(x_N) - E(x_0), the net mechanical work, trajectory-independent.
- Crossings: times where a signed singularity measure changes sign along the trajectory
  (knots and collocation points, linear interpolation between samples).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .dynamics import SymbolicDynamics
from .verify import paper_aggregate, rms


def joule_energy(tau_points: np.ndarray, h: float, w: np.ndarray, coefficient: float = 1.0) -> float:
    """Eq. (14) [J] from collocation torques (N, Nc, m), element length h [s], weights w."""
    return float(coefficient * h * np.einsum("j,kjm->", np.asarray(w), np.square(tau_points)))


def work_between(dynamics: SymbolicDynamics, x_start: np.ndarray, x_goal: np.ndarray) -> float:
    """W_IF = E(x_goal) - E(x_start) [J]."""
    n = dynamics.nv
    e = dynamics.energy_fun()
    return float(e(x_goal[:n], x_goal[n:])) - float(e(x_start[:n], x_start[n:]))


def torque_metrics(tau_knots: np.ndarray, tau_points: np.ndarray | None = None) -> dict:
    """RMS torques over the N+1 knots [N m or N] (conventional and the paper's formula), and
    the largest |tau| per actuator over the knots and, given them, the collocation torques
    (N, Nc, m), the optimiser's own samples (a knot torque is an element's torque polynomial
    at its end, at t = 0 the first element's at its start; an interior peak shows only at
    the collocation points)."""
    n_el = tau_knots.shape[0] - 1
    samples = np.abs(tau_knots)
    if tau_points is not None:
        samples = np.vstack([samples, np.abs(np.asarray(tau_points).reshape(-1, samples.shape[1]))])
    return {
        "rms_torque_Nm": rms(tau_knots, axis=0).tolist(),
        "rms_torque_paper_formula_Nm": [paper_aggregate(tau_knots[:, i], n_el)
                                        for i in range(tau_knots.shape[1])],
        "max_abs_torque_Nm": np.max(samples, axis=0).tolist(),
    }


def sign_crossings(times: np.ndarray, values: np.ndarray) -> list[float]:
    """Times [s] at which ``values`` changes sign (linear interpolation)."""
    out = []
    for i in range(len(values) - 1):
        a, b = values[i], values[i + 1]
        if a == 0.0 and i > 0:
            continue
        if a * b < 0 or (b == 0.0 and a != 0.0):
            out.append(float(times[i] + (times[i + 1] - times[i]) * a / (a - b)))
    return out


def crossings(times: np.ndarray, values: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
    """For each named signed measure, sampled at ``times`` [s] (any order; name -> values
    (K,), e.g. :meth:`fivebar_pin.modes.base.ModeKinematics.crossing_values`), the times at
    which it changes sign."""
    order = np.argsort(times, kind="stable")
    t = np.asarray(times)[order]
    return {name: sign_crossings(t, np.asarray(v, float)[order]) for name, v in values.items()}
