"""The winding of a goal: which representative (mod 2 pi) of each revolute angle to reach.

A revolute joint's angle q and q + 2 pi k are the same pose, but a trajectory to the one
turns the joint k more times than to the other: another local optimum with another cost
(Example 1's goal reached the other way round costs 0.0029 J instead of 0.160 J). Only
joints whose shifted angle stays within the problem's position limits, and for which the
closure residual stays zero (a coupling row c . q is not periodic), can be shifted.

Conventions: angles [rad] in Pinocchio joint order; ``q`` (nv,) configurations.
"""

from __future__ import annotations

import numpy as np

from ..mechanism import joint_axis

TWO_PI = 2.0 * np.pi
CLOSURE_TOL = 1e-9  # [m]: a shifted goal must still close its loops this well
WINDING_CHOICES = ("as-given", "nearest-start", "nearest-guess")


def revolute_mask(mechanism) -> np.ndarray:
    """(nv,) True for revolute joints (whose angle is periodic)."""
    model = mechanism.model
    mask = np.zeros(mechanism.nv, bool)
    for jid in range(1, model.njoints):
        mask[model.joints[jid].idx_v] = joint_axis(model.joints[jid]).revolute
    return mask


def _admissible(problem, q: np.ndarray) -> bool:
    lim = problem.limits
    inside = np.all(q >= lim.q_lower - 1e-12) and np.all(q <= lim.q_upper + 1e-12)
    eta = problem.mechanism.closure_residual(q)
    return bool(inside and np.max(np.abs(eta), initial=0.0) < CLOSURE_TOL)


def nearest_winding(problem, q: np.ndarray, q_reference: np.ndarray) -> np.ndarray:
    """``q`` with each revolute angle shifted by whole turns to lie nearest ``q_reference``
    (within pi), joint by joint, where the shift keeps the limits and the closure; other
    joints unchanged."""
    q = np.array(q, float)
    mask = revolute_mask(problem.mechanism)
    for i in np.flatnonzero(mask):
        k = np.round((q_reference[i] - q[i]) / TWO_PI)
        if k:
            trial = q.copy()
            trial[i] += TWO_PI * k
            if _admissible(problem, trial):
                q = trial
    return q


def goal_windings(problem, joints=None) -> list[tuple[str, np.ndarray]]:
    """The goal's other windings: for each revolute joint (default: actuated joints first,
    then passive), its goal angle +-2 pi, where admissible. Returns (label, q_goal) pairs,
    label like ``"A0-2pi"``; the goal as given is not included."""
    mech = problem.mechanism
    n = mech.nv
    q = np.array(problem.x_goal[:n], float)
    mask = revolute_mask(mech)
    act = list(mech.actuated_indices())
    order = joints if joints is not None else act + [i for i in range(n) if i not in act]
    out = []
    for i in order:
        if not mask[i]:
            continue
        for sign, tag in ((-1, "-2pi"), (1, "+2pi")):
            trial = q.copy()
            trial[i] += sign * TWO_PI
            if _admissible(problem, trial):
                out.append((f"{mech.joint_names[i]}{tag}", trial))
    return out


def choose_winding(problem, how: str, q_guess_end: np.ndarray | None = None) -> np.ndarray:
    """The goal configuration under ``how`` (WINDING_CHOICES): "as-given" the problem's;
    "nearest-start" every revolute goal angle nearest the start's; "nearest-guess" nearest
    ``q_guess_end`` (a guess trajectory's last configuration; needs it)."""
    n = problem.mechanism.nv
    q = np.array(problem.x_goal[:n], float)
    if how == "as-given":
        return q
    if how == "nearest-start":
        return nearest_winding(problem, q, problem.x_start[:n])
    if how == "nearest-guess":
        if q_guess_end is None:
            raise ValueError("winding nearest-guess needs a guess trajectory (--guess FILE)")
        return nearest_winding(problem, q, np.asarray(q_guess_end, float))
    raise ValueError(f"winding must be one of {', '.join(WINDING_CHOICES)}, got {how!r}")
