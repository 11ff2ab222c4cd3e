"""An independent, hand-derived Lagrangian model of the paper's five-bar (numpy only).

This is the reference that ``tests/test_dynamics.py`` holds the library against. Nothing here
reads the URDF, Pinocchio or CasADi: the geometry is typed in from Table I of the paper (read
in CENTIMETRES, see shared/paper/NOTES.md) and the mass model from NOTES.md.

Coordinates: the paper's ``q = [phi, psi, rho, theta]`` (Eq. 5), ABSOLUTE rotations of the
links A0C, B0D, CF(P) and DF from the reference configuration of Table I. Gravity
``(0, -9.81)`` m/s^2. All in SI.

Every body b is a point mass m_b at its centre of mass plus a planar inertia Izz_b about it.
Its centre of mass is a sum of rotated constant vectors,

    p_b(q) = base_b + sum_k R(q_k) r_bk        (k over the absolute angles in b's chain),

e.g. the plate CFP: p = A0 + R(phi) (C0 - A0) + R(rho) (c_CFP - C0). Hence, with
K = R(pi/2) = [[0, -1], [1, 0]] and dR(a)/da = R(a) K:

    Jv_b[:, k]      = R(q_k) K r_bk                     (column k depends only on q_k),
    d Jv_b[:, k]/dq_k = R(q_k) K K r_bk = -R(q_k) r_bk,
    Jvdot_b qd      = -sum_k R(q_k) r_bk qd_k^2         (centripetal accelerations),

and the body's angular velocity is qd of its own absolute angle (unit vector e_b). Then

    M        = sum_b m_b Jv_b^T Jv_b + Izz_b e_b e_b^T,
    C(q,qd)qd = sum_b m_b Jv_b^T Jvdot_b qd             (Kane / d'Alembert form),
    G        = -sum_b m_b Jv_b^T g,        V = -sum_b m_b g . p_b.

The Coriolis term is also computed a second way, from the Christoffel symbols of the
analytic dM/dq (``coriolis_christoffel``); the two must agree.

Closure (Eq. 5): eta = A0 + R(phi)(C0 - A0) + R(rho)(F0 - C0)
                      - [B0 + R(psi)(D0 - B0) + R(theta)(F0 - D0)],
with J = d eta/dq and Jdot qd written out the same way.
"""

from __future__ import annotations

import numpy as np

CM = 0.01  # [m] / [cm]
A0 = np.array([0.0, 0.0]) * CM
B0 = np.array([0.0, -4.75]) * CM
C0 = np.array([-4.71, -1.56]) * CM
D0 = np.array([-1.23, -6.31]) * CM
F0 = np.array([-5.43, -6.45]) * CM
P0 = np.array([3.19, -11.75]) * CM

GRAVITY = np.array([0.0, -9.81])  # [m/s^2]
BAR_RADIUS = 0.003  # [m]
DENSITY = 8000.0  # [kg/m^3]
PLATE_MASS = 0.2  # [kg]
PAYLOAD_MASS = 0.5  # [kg]
IZZ = 0.01  # [kg m^2], about each link's own centre of mass

PHI, PSI, RHO, THETA = 0, 1, 2, 3  # indices into the paper's q
NQ = 4
K = np.array([[0.0, -1.0], [1.0, 0.0]])  # R(pi/2): dR(a)/da = R(a) K


def rot(a: float) -> np.ndarray:
    """Planar rotation matrix R(a)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def bar_mass(p_from: np.ndarray, p_to: np.ndarray) -> float:
    """Solid cylinder of diameter 6 mm, density 8000 kg/m^3 [kg]."""
    return float(np.pi * BAR_RADIUS**2 * DENSITY * np.linalg.norm(p_to - p_from))


class Body:
    """A point mass + planar inertia whose com is base + sum_k R(q_k) r_k.

    Args:
        name: label.
        mass: [kg].
        izz: [kg m^2] about the com.
        base: fixed world point [m] (the ground pivot of the chain).
        chain: ((k, r_k), ...): angle index k and constant vector r_k [m] (reference frame).
        angle: index of the body's own absolute angle (its angular velocity is qd[angle]).
    """

    def __init__(self, name, mass, izz, base, chain, angle):
        self.name, self.mass, self.izz = name, float(mass), float(izz)
        self.base = np.asarray(base, float)
        self.chain = tuple((k, np.asarray(r, float)) for k, r in chain)
        self.angle = angle

    def position(self, q):
        return self.base + sum(rot(q[k]) @ r for k, r in self.chain)

    def jv(self, q):
        """(2, 4) translational Jacobian of the com."""
        out = np.zeros((2, NQ))
        for k, r in self.chain:
            out[:, k] += rot(q[k]) @ K @ r
        return out

    def djv_dq(self, q, j):
        """(2, 4) d Jv / d q_j: only column j is non-zero, -R(q_j) r_j."""
        out = np.zeros((2, NQ))
        for k, r in self.chain:
            if k == j:
                out[:, k] += -(rot(q[k]) @ r)
        return out

    def jvdot_qd(self, q, qd):
        """Jvdot(q, qd) qd = -sum_k R(q_k) r_k qd_k^2 [m/s^2]."""
        return -sum((rot(q[k]) @ r) * qd[k] ** 2 for k, r in self.chain)


def _bodies() -> tuple[Body, ...]:
    mid_ac, mid_bd, mid_df = (A0 + C0) / 2, (B0 + D0) / 2, (D0 + F0) / 2
    centroid = (C0 + F0 + P0) / 3
    return (
        Body("A0C", bar_mass(A0, C0), IZZ, A0, [(PHI, mid_ac - A0)], PHI),
        Body("CFP", PLATE_MASS, IZZ, A0, [(PHI, C0 - A0), (RHO, centroid - C0)], RHO),
        Body("payload", PAYLOAD_MASS, 0.0, A0, [(PHI, C0 - A0), (RHO, P0 - C0)], RHO),
        Body("B0D", bar_mass(B0, D0), IZZ, B0, [(PSI, mid_bd - B0)], PSI),
        Body("DF", bar_mass(D0, F0), IZZ, B0, [(PSI, D0 - B0), (THETA, mid_df - D0)], THETA),
    )


BODIES = _bodies()
ACTUATION = np.zeros((NQ, 2))  # Q_nc = B tau, tau = [tau_A0, tau_B0]
ACTUATION[PHI, 0] = ACTUATION[PSI, 1] = 1.0


def _e(k: int) -> np.ndarray:
    out = np.zeros(NQ)
    out[k] = 1.0
    return out


# ---------------------------------------------------------------------- dynamics, Eq. (7)
def mass_matrix(q) -> np.ndarray:
    """M(q) (4, 4) [kg m^2]."""
    m = np.zeros((NQ, NQ))
    for b in BODIES:
        jv = b.jv(q)
        e = _e(b.angle)
        m += b.mass * jv.T @ jv + b.izz * np.outer(e, e)
    return m


def coriolis(q, qd) -> np.ndarray:
    """C(q, qd) qd (4,) [Nm], as sum_b m_b Jv_b^T Jvdot_b qd."""
    return sum(b.mass * b.jv(q).T @ b.jvdot_qd(q, qd) for b in BODIES)


def mass_matrix_derivative(q, j) -> np.ndarray:
    """dM/dq_j (4, 4), analytic."""
    out = np.zeros((NQ, NQ))
    for b in BODIES:
        jv, djv = b.jv(q), b.djv_dq(q, j)
        out += b.mass * (djv.T @ jv + jv.T @ djv)
    return out


def coriolis_christoffel(q, qd) -> np.ndarray:
    """C(q, qd) qd from Christoffel symbols c_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)."""
    dm = np.stack([mass_matrix_derivative(q, k) for k in range(NQ)])  # dm[k, i, j]
    c = 0.5 * (np.einsum("kij->ijk", dm) + np.einsum("jik->ijk", dm) - dm)  # c[i, j, k]
    # dm[k,i,j] = dM_ij/dq_k; term2 dM_ik/dq_j = dm[j,i,k]; term3 dM_jk/dq_i = dm[i,j,k]
    return np.einsum("ijk,j,k->i", c, qd, qd)


def gravity(q) -> np.ndarray:
    """G(q) = dV/dq (4,) [Nm]."""
    return -sum(b.mass * b.jv(q).T @ GRAVITY for b in BODIES)


def potential_energy(q) -> float:
    """V(q) = -sum_b m_b g . p_b [J] (zero height at y = 0)."""
    return float(-sum(b.mass * GRAVITY @ b.position(q) for b in BODIES))


def kinetic_energy(q, qd) -> float:
    """T = 1/2 qd^T M qd [J]."""
    qd = np.asarray(qd, float)
    return float(0.5 * qd @ mass_matrix(q) @ qd)


def energy(q, qd) -> float:
    return kinetic_energy(q, qd) + potential_energy(q)


# ---------------------------------------------------------------------- closure, Eq. (5)
_LOOP = ((PHI, C0 - A0, 1.0), (RHO, F0 - C0, 1.0), (PSI, D0 - B0, -1.0), (THETA, F0 - D0, -1.0))


def closure(q) -> np.ndarray:
    """eta(q) (2,) [m]: point F through A0-C minus point F through B0-D."""
    return A0 - B0 + sum(s * rot(q[k]) @ r for k, r, s in _LOOP)


def closure_jacobian(q) -> np.ndarray:
    """J(q) = d eta / dq (2, 4) [m/rad]."""
    out = np.zeros((2, NQ))
    for k, r, s in _LOOP:
        out[:, k] = s * rot(q[k]) @ K @ r
    return out


def closure_drift(q, qd) -> np.ndarray:
    """Jdot(q, qd) qd (2,) [m/s^2]."""
    return -sum(s * (rot(q[k]) @ r) * qd[k] ** 2 for k, r, s in _LOOP)


# ---------------------------------------------------------------------- Eq. (8) and statics
def forward_dynamics(q, qd, tau) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (8): qdd and lambda from M qdd + C qd + G = B tau + J^T lambda, J qdd = -Jdot qd."""
    m, j = mass_matrix(q), closure_jacobian(q)
    h1 = ACTUATION @ np.asarray(tau, float) - coriolis(q, qd) - gravity(q)
    minv_h1 = np.linalg.solve(m, h1)
    a_m = j @ np.linalg.solve(m, j.T)
    h2 = closure_drift(q, qd) + j @ minv_h1
    lam = -np.linalg.solve(a_m, h2)
    qdd = minv_h1 + np.linalg.solve(m, j.T @ lam)
    return qdd, lam


def static_torques(q) -> tuple[np.ndarray, np.ndarray]:
    """Holding torques [Nm] and lambda [N] at rest: B tau + J^T lambda = G(q)."""
    basis = np.hstack([ACTUATION, closure_jacobian(q).T])  # 4 x 4
    sol = np.linalg.solve(basis, gravity(q))
    return sol[:2], sol[2:]


def project(q, tol: float = 1e-14, max_iter: int = 50) -> np.ndarray:
    """Nearest-ish point on eta = 0 by Gauss-Newton with the minimum-norm step J^+ eta.

    Raises RuntimeError if it does not converge (|eta| <= tol [m]).
    """
    q = np.array(q, float)
    for _ in range(max_iter):
        eta = closure(q)
        if np.linalg.norm(eta) <= tol:
            return q
        q = q - np.linalg.pinv(closure_jacobian(q)) @ eta
    raise RuntimeError(f"projection did not converge: |eta| = {np.linalg.norm(closure(q)):.3g} m")


def project_velocity(q, qd) -> np.ndarray:
    """qd projected onto the null space of J(q)."""
    j = closure_jacobian(q)
    return np.asarray(qd, float) - np.linalg.pinv(j) @ (j @ qd)
