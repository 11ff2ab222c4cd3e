"""Holding torques by virtual work, for the parallel manipulators' statics tests.

``closed_form(x) -> (theta, V)``: the actuated angles [rad] that put the platform at task
coordinates ``x`` and the potential energy V [J] there, from an independent closed-form
geometry. Then tau . d theta = dV for every admissible motion, so
tau = (d theta / d x)^-T dV/dx, with both derivatives by central differences (step ``eps``
in the units of x).
"""

from __future__ import annotations

import numpy as np


def virtual_work_torques(closed_form, x, eps: float = 1e-6) -> np.ndarray:
    """(m,) torques [N m] that hold the platform at ``x`` (m = len(x) actuators)."""
    x = np.asarray(x, float)
    n = x.size
    d_theta, d_v = np.zeros((n, n)), np.zeros(n)
    for k in range(n):
        e = np.zeros(n)
        e[k] = eps
        tp, vp = closed_form(x + e)
        tm, vm = closed_form(x - e)
        d_theta[:, k], d_v[k] = (tp - tm) / (2 * eps), (vp - vm) / (2 * eps)
    return np.linalg.solve(d_theta.T, d_v)
