"""The winding of a goal: which representative (mod 2 pi) of each revolute angle to reach.

A revolute joint's angle q and q + 2 pi k are the same pose, but a trajectory to the one
turns the joint k more times than to the other: another local optimum with another cost
(Example 1's goal reached the other way round costs 0.0029 J instead of 0.160 J). Windings
are counted per link (:func:`link_angle_map`: the paper's absolute angles for the five-bar),
so "A0+2pi" turns link A0C once more and leaves the triangle CFP where it was (joint C
turns back by 2 pi). Only shifts that keep the problem's position limits and a zero closure
residual (a coupling row c . q is not periodic) are offered.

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


def link_angle_map(mechanism) -> np.ndarray:
    """(nv, nv) integer matrix A: (A q)_i is the "link angle" of revolute joint i's child
    link, the sum of the revolute angles from the root to joint i (the paper's absolute
    angles for the five-bar: phi = A0, rho = A0 + C). Prismatic rows are their own
    coordinate. A is unit lower triangular in tree order, so A^-1 is integer too."""
    model = mechanism.model
    mask = revolute_mask(mechanism)
    a = np.eye(mechanism.nv)
    for jid in range(1, model.njoints):
        i = model.joints[jid].idx_v
        if not mask[i]:
            continue
        parent = model.parents[jid]
        while parent > 0:
            j = model.joints[parent].idx_v
            if mask[j]:
                a[i, j] = 1.0
            parent = model.parents[parent]
    return a


def turn(mechanism, i: int, turns: int = 1) -> np.ndarray:
    """(nv,) joint change that turns the link moved by revolute joint ``i`` by ``turns``
    whole turns and leaves every other link where it is (its revolute child joints turn
    back): +2 pi turns at i, -2 pi turns at each revolute child. The same pose."""
    return TWO_PI * turns * np.linalg.solve(link_angle_map(mechanism), np.eye(mechanism.nv)[i])


def _admissible(problem, q: np.ndarray) -> bool:
    lim = problem.limits
    inside = np.all(q >= lim.q_lower - 1e-12) and np.all(q <= lim.q_upper + 1e-12)
    eta = problem.mechanism.closure_residual(q)
    return bool(inside and np.max(np.abs(eta), initial=0.0) < CLOSURE_TOL)


def nearest_winding(problem, q: np.ndarray, q_reference: np.ndarray) -> np.ndarray:
    """``q`` with each revolute link angle (:func:`link_angle_map`) shifted by whole turns to
    lie nearest (within pi) that of ``q_reference``, link by link from the root, where the
    shift keeps the limits and the closure; the pose is unchanged."""
    mech = problem.mechanism
    a = link_angle_map(mech)
    q = np.array(q, float)
    ref = a @ np.asarray(q_reference, float)
    for i in np.flatnonzero(revolute_mask(mech)):
        k = int(np.round((ref[i] - (a @ q)[i]) / TWO_PI))
        if k:
            trial = q + turn(mech, i, k)
            if _admissible(problem, trial):
                q = trial
    return q


def goal_windings(problem, joints=None) -> list[tuple[str, np.ndarray]]:
    """The goal's other windings: each revolute joint's link one turn more or less
    (:func:`turn`; the five-bar: each of the paper's absolute angles +-2 pi), where
    admissible; actuated joints first (default order). Returns (label, q_goal) pairs, label
    like ``"A0-2pi"``; the goal as given is not included."""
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
            trial = q + turn(mech, i, sign)
            if _admissible(problem, trial):
                out.append((f"{mech.joint_names[i]}{tag}", trial))
    return out


def choose_winding(problem, how: str, q_guess_end: np.ndarray | None = None) -> np.ndarray:
    """The goal configuration under ``how`` (WINDING_CHOICES): "as-given" the problem's;
    "nearest-start" every revolute goal angle nearest the start's; "nearest-guess" nearest
    ``q_guess_end`` (a guess trajectory's last configuration; needs it). Nearest in link
    angles (:func:`nearest_winding`)."""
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
