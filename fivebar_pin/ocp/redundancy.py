"""Redundant actuation: more actuators than degrees of freedom (issue 13, item 2).

With m actuators, nc independent closure rows and nv joints, Eq. (7)
    B tau + J^T lambda = M a + C v + G                                   (nv rows)
has a unique (tau, lambda) when m + nc = nv (the paper's five-bar). With m + nc > nv (e.g.
all four five-bar joints driven, or two 7-joint arms holding one object: m = 14 for 8 DOF)
any tau in an (m + nc - nv)-dimensional family does; the loop forces lambda (internal
squeeze) absorb the rest. Statics and initial guesses then report the MINIMUM-NORM
torques,
    min 1/2 |tau|^2  subject to  B tau + J^T lambda = M a + C v + G,
whose KKT system
    [ I_m   0     B^T ] [tau   ]   [ 0   ]
    [ 0     0     J   ] [lambda] = [ 0   ]
    [ B     J^T   0   ] [mu    ]   [ rhs ]
is nonsingular when [B J^T] has full row rank and J full row rank. It gives tau = -B^T mu with
J mu = 0: the torques are the actuated components of a generalised force in the range of the
closure's null space, i.e. tau = (N^T B)^+ N^T rhs for a basis N of null(J). For m + nc = nv
it is the unique solution. The planner does not use it to decide anything: the NLP keeps
every torque free and its objective picks the distribution (for Joule heat, the torques that
minimise int |tau|^2 over the whole motion, not pointwise).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from ..dynamics import SymbolicDynamics, minimum_norm_solve


def is_redundant(mechanism) -> bool:
    """More actuators than the closure leaves degrees of freedom (m + nc > nv):
    :attr:`fivebar_pin.mechanism.Mechanism.is_redundant`."""
    return mechanism.is_redundant


def minimum_norm_inverse_dynamics_fun(dynamics: SymbolicDynamics) -> ca.Function:
    """(q, v, a) -> (tau, lambda): the minimum-norm torques of Eq. (7) (module docstring),
    by a dense LAPACK QR of the KKT system (size m + nc + nv). Any actuation: for a square
    [B J^T] this is the unique solution. Under redundant actuation it is what
    ``dynamics.constrained_inverse_dynamics_fun`` (and so ``static_torques``, the
    re-simulation's holding torque and the guesses' torques) computes, with the model's
    springs and dampers included there; this one is the bare RNEA's."""
    mech = dynamics.mechanism
    nv, m, nc = mech.nv, mech.n_actuated, mech.n_constraints
    q, v, a = (ca.SX.sym(s, nv) for s in "qva")
    jac = dynamics.closure_jacobian_fun()(q)
    rhs = dynamics.inverse_dynamics_fun()(q, v, a)
    parts = ca.Function("kkt_parts", [q, v, a], [jac, rhs])
    qm, vm, am = (ca.MX.sym(s, nv) for s in "qva")
    J, h = parts(qm, vm, am)
    sol = minimum_norm_solve(ca.MX(ca.DM(mech.actuation_matrix)), J.T, h)
    return ca.Function("minimum_norm_inverse_dynamics", [qm, vm, am],
                       [sol[:m], sol[m: m + nc]], ["q", "v", "a"], ["tau", "lam"])


def minimum_norm_statics(mechanism, q: np.ndarray) -> dict:
    """Holding torques at rest with the least |tau| (module docstring), numerically from
    Pinocchio: G(q) by ``computeGeneralizedGravity``, J(q) from the mechanism's closure
    Jacobian, and tau = (N^T B)^+ N^T G with N a basis of null(J) (SVD).

    Returns {"tau_Nm", "lambda", "minimum_norm": True, "redundancy": m + nc - nv, "method"}.
    """
    model, data = mechanism.model, mechanism.model.createData()
    q = np.asarray(q, float)
    g = np.array(pin.computeGeneralizedGravity(model, data, q))
    J = np.atleast_2d(mechanism.closure_jacobian(q))
    B = np.asarray(mechanism.actuation_matrix)
    if J.size:
        _, s, vt = np.linalg.svd(J)
        rank = int(np.sum(s > 1e-12 * max(s.max(), 1.0)))
        N = vt[rank:].T
    else:
        N = np.eye(mechanism.nv)
    tau = np.linalg.pinv(N.T @ B) @ (N.T @ g)
    lam = (np.linalg.lstsq(J.T, g - B @ tau, rcond=None)[0] if J.size else np.zeros(0))
    return {"tau_Nm": tau, "lambda": lam, "minimum_norm": True,
            "redundancy": int(mechanism.n_actuated + mechanism.n_constraints - mechanism.nv),
            "method": "minimum-norm torques: tau = (N^T B)^+ N^T G(q), N = null(J)"}
