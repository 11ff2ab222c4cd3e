"""Closed-form kinematics of the planar five-bar of Ramesh, Wensing & Plecnik.

This module implements Sections II and III-A of the paper *Output Mode Switching for
Parallel Five-bar Manipulators Using a Projection-based Direct Collocation Method*
(the equation numbers below are the paper's). It depends on numpy only.

Conventions
-----------
* World frame: x to the right, y up, gravity along -y, origin at the actuated pivot A0.
  The mechanism moves in the x-y plane; every angle is a rotation about +z
  (counter-clockwise positive), in radians.
* Lengths are SI **metres**. Table I of the paper is labelled millimetres, but the paper's
  own torques, powers and energies only come out with the table read as **centimetres**
  (see ``shared/paper/NOTES.md``); :meth:`FiveBarGeometry.paper` therefore divides the
  table entries by 100.
* Paper coordinates ``q = [phi, psi, rho, theta]`` are the ABSOLUTE rotations, from the
  reference configuration of Table I, of link A0C (actuated at A0), link B0D (actuated at
  B0), the rigid triangle CFP and the bar DF. ``q = 0`` is the reference configuration
  itself (which is the paper's initial configuration q_I).
* Pinocchio coordinates: the URDF is an open tree cut at F with revolute joints
  ``"A0"`` (ground -> A0C, angle phi), ``"C"`` (A0C -> CFP, relative angle rho - phi),
  ``"B0"`` (ground -> B0D, angle psi) and ``"D"`` (B0D -> DF, relative angle theta - psi).
  :func:`paper_to_pinocchio_matrix` gives the constant linear map between the two.

Kinematic relations
-------------------
* Eq. (5), loop closure at F (2 rows, metres)::

      eta(q) = A0 + R(phi)(C0-A0) + R(rho)(F0-C0) - B0 - R(psi)(D0-B0) - R(theta)(F0-D0)

  (the paper prints "+ R(psi)..." in its second line; the closure of the loop at F
  requires the minus signs used here, and ``eta(0) = 0`` checks it).
* Eq. (6), end effector::

      P(q) = A0 + R(phi)(C0-A0) + R(rho)(P0-C0)

* Eq. (2), input-output constraint ``g(Theta, P) = 0`` with ``Theta = [phi, psi]``
  (rho and theta eliminated). This module uses the choice documented in :func:`g_residual`::

      g1 = |P - C(phi)|^2 - |P0 - C0|^2
      g2 = |F(P, phi) - D(psi)|^2 - |F0 - D0|^2,   F(P, phi) = C(phi) + K (P - C(phi))

  where ``K = (|F0-C0| / |P0-C0|) R(beta)`` is the constant similarity that maps the
  side C->P of the rigid triangle CFP onto its side C->F (``beta`` is the angle from
  ``P0-C0`` to ``F0-C0``). With this choice

      det(dg/dTheta) = 4 cross(C-A0, P-C) * cross(D-B0, F-D)
      det(dg/dP)     = 4 cross(F-C, F-D)

  so the output singularities are exactly the alignments of dyad A0-C-P or dyad B0-D-F,
  and the input singularities exactly the collinearity of C, F, D, as the paper states.

Modes
-----
* Input mode (:func:`input_mode`): sign of ``sin(angle from F-C to F-D)``, i.e. the sign
  of ``det(dg/dP)``. It is also the assembly branch of :func:`forward_kinematics`.
* Output mode (:func:`output_mode`): the pair of signs of ``sin(angle from C-A0 to P-C)``
  (dyad A0-C-P) and ``sin(angle from D-B0 to F-D)`` (dyad B0-D-F); their product is the
  sign of ``det(dg/dTheta)``.

The sines are computed from the link angles in ``q`` directly (angle differences, not
differences of joint positions), so they do not suffer from cancellation and remain
well defined slightly off the constraint manifold. A sign can only change where the
corresponding singularity measure vanishes, so two configurations with different signs
are in different modes. (The converse, that equal signs mean the same connected region,
is the usual labelling of five-bar modes and is not checked here.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import Iterable, Sequence

import numpy as np

from fivebar_pin.errors import AssemblyError, ModelError, ProblemError

__all__ = [
    "FiveBarGeometry",
    "PAPER_GEOMETRY",
    "PINOCCHIO_JOINT_NAMES",
    "Modes",
    "rotation",
    "wrap_to_reference",
    "paper_to_pinocchio_matrix",
    "pinocchio_to_paper_matrix",
    "q_paper_to_pinocchio",
    "q_pinocchio_to_paper",
    "closure_residual",
    "closure_jacobian",
    "closure_jacobian_dot_times_qd",
    "end_effector",
    "end_effector_jacobian",
    "joint_positions",
    "forward_kinematics",
    "forward_kinematics_all",
    "inverse_kinematics",
    "g_residual",
    "dg_dtheta",
    "dg_dP",
    "output_jacobian",
    "velocity_ellipse",
    "output_singularity_measure",
    "input_singularity_measure",
    "input_mode_measure",
    "output_mode_measures",
    "mode_measures_along",
    "input_mode",
    "output_mode",
    "modes",
    "project_to_manifold",
    "project_velocity",
]

_E = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +pi/2: d/da R(a) = E R(a)

#: Pinocchio joint names of the open tree (cut at F), see module docstring.
PINOCCHIO_JOINT_NAMES: tuple[str, ...] = ("A0", "C", "B0", "D")

# Relative tolerance (on squared lengths) under which a circle intersection with a
# slightly negative discriminant is treated as tangent (double root) instead of empty.
_TANGENCY_RTOL = 1e-12


# --------------------------------------------------------------------------- helpers
def rotation(angle: float) -> np.ndarray:
    """Planar rotation matrix R(angle) of Eqs. (5)-(6).

    Args:
        angle: Rotation about +z, rad.

    Returns:
        (2, 2) array.
    """
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    """z component of the 3D cross product of two planar vectors."""
    return float(a[0] * b[1] - a[1] * b[0])


def _angle(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def wrap_to_reference(angle, reference=0.0):
    """Representative of ``angle`` modulo 2 pi closest to ``reference``.

    Args:
        angle: Angle(s), rad (scalar or array).
        reference: Reference angle(s), rad, broadcast against ``angle``.

    Returns:
        ``reference + a`` with ``a`` in [-pi, pi) and ``a == angle - reference`` mod 2 pi.
    """
    angle = np.asarray(angle, dtype=float)
    reference = np.asarray(reference, dtype=float)
    out = reference + np.mod(angle - reference + np.pi, 2.0 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def _as_vector(x, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ProblemError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ProblemError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _as_q(q) -> np.ndarray:
    return _as_vector(q, 4, "q = [phi, psi, rho, theta] (rad)")


def _geom(geometry: "FiveBarGeometry | None") -> "FiveBarGeometry":
    return PAPER_GEOMETRY if geometry is None else geometry


def _circle_intersections(c1: np.ndarray, r1: float, c2: np.ndarray, r2: float):
    """Points X with |X-c1| = r1 and |X-c2| = r2.

    Returns:
        ``(d, solutions)`` where ``d = |c2 - c1|`` and ``solutions`` maps a sign s in
        {+1, -1} to ``X = c1 + a u + s h perp(u)`` (u = (c2-c1)/d, perp = rotation by
        +pi/2). With this labelling ``cross(X - c1, X - c2) = s h d``, so ``s`` is the sign
        of that cross product. ``solutions`` is empty when the circles do not meet; both
        signs map to the same point at tangency (h = 0).
    """
    delta = c2 - c1
    d = float(math.hypot(delta[0], delta[1]))
    if d == 0.0:
        return d, {}
    u = delta / d
    a = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d)
    h2 = r1 * r1 - a * a
    if h2 < 0.0:
        if h2 < -_TANGENCY_RTOL * max(r1, r2) ** 2:
            return d, {}
        h2 = 0.0
    h = math.sqrt(h2)
    perp = _E @ u
    base = c1 + a * u
    return d, {+1: base + h * perp, -1: base - h * perp}


# -------------------------------------------------------------------------- geometry
@dataclass(frozen=True, eq=False)
class FiveBarGeometry:
    """Joint positions of the five-bar in its reference configuration (Table I, Fig. 3).

    All points are world-frame coordinates in metres, arrays of shape (2,). They are
    stored read-only. ``A0`` and ``B0`` are the ground pivots (actuated), ``C`` joins
    A0C and the triangle CFP, ``D`` joins B0D and DF, ``F`` joins CFP and DF (where the
    loop is cut), ``P`` is the end effector on CFP.
    """

    A0: np.ndarray
    B0: np.ndarray
    C0: np.ndarray
    D0: np.ndarray
    F0: np.ndarray
    P0: np.ndarray

    _FIELDS = ("A0", "B0", "C0", "D0", "F0", "P0")

    def __post_init__(self):
        for name in self._FIELDS:
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ModelError(
                    f"FiveBarGeometry.{name} must be a finite 2-vector in metres, "
                    f"got {getattr(self, name)!r}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for label, length in (
            ("A0C", self.l_A0C),
            ("B0D", self.l_B0D),
            ("CF", self.l_CF),
            ("DF", self.l_DF),
            ("CP", self.l_CP),
        ):
            if not length > 1e-9:
                raise ModelError(f"FiveBarGeometry: link {label} has zero length ({length} m)")

    @classmethod
    def paper(cls) -> "FiveBarGeometry":
        """Table I of the paper read in centimetres, returned in metres.

        A0 = (0, 0), B0 = (0, -4.75), C0 = (-4.71, -1.56), D0 = (-1.23, -6.31),
        F0 = (-5.43, -6.45), P0 = (3.19, -11.75) cm.
        """
        cm = 0.01
        return cls(
            A0=np.array([0.0, 0.0]) * cm,
            B0=np.array([0.0, -4.75]) * cm,
            C0=np.array([-4.71, -1.56]) * cm,
            D0=np.array([-1.23, -6.31]) * cm,
            F0=np.array([-5.43, -6.45]) * cm,
            P0=np.array([3.19, -11.75]) * cm,
        )

    # -- value semantics (arrays are not hashable / comparable by ==)
    def _key(self) -> tuple:
        return tuple(float(x) for name in self._FIELDS for x in getattr(self, name))

    def __eq__(self, other) -> bool:
        if not isinstance(other, FiveBarGeometry):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        pts = ", ".join(f"{n}={getattr(self, n).tolist()}" for n in self._FIELDS)
        return f"FiveBarGeometry({pts})"

    # -- derived lengths (m)
    @property
    def l_A0C(self) -> float:
        """Length of the input link A0C, m."""
        return float(np.linalg.norm(self.C0 - self.A0))

    @property
    def l_B0D(self) -> float:
        """Length of the input link B0D, m."""
        return float(np.linalg.norm(self.D0 - self.B0))

    @property
    def l_CF(self) -> float:
        """Side CF of the rigid triangle CFP, m."""
        return float(np.linalg.norm(self.F0 - self.C0))

    @property
    def l_CP(self) -> float:
        """Side CP of the rigid triangle CFP, m."""
        return float(np.linalg.norm(self.P0 - self.C0))

    @property
    def l_FP(self) -> float:
        """Side FP of the rigid triangle CFP, m."""
        return float(np.linalg.norm(self.P0 - self.F0))

    @property
    def l_DF(self) -> float:
        """Length of the bar DF, m."""
        return float(np.linalg.norm(self.F0 - self.D0))

    @property
    def l_A0B0(self) -> float:
        """Distance between the ground pivots A0 and B0, m."""
        return float(np.linalg.norm(self.B0 - self.A0))

    @property
    def triangle_similarity(self) -> np.ndarray:
        """Constant 2x2 matrix K with ``F - C = K (P - C)`` for the rigid triangle CFP.

        ``K = (l_CF / l_CP) R(beta)``, beta the angle from ``P0 - C0`` to ``F0 - C0``.
        """
        u = self.P0 - self.C0
        v = self.F0 - self.C0
        # K u = v and K is a scaled rotation: K = [[a, -b], [b, a]], a + i b = v / u.
        den = float(u @ u)
        a = float(u @ v) / den
        b = _cross(u, v) / den
        return np.array([[a, -b], [b, a]])


#: The geometry of the paper (Table I in centimetres, stored in metres).
PAPER_GEOMETRY = FiveBarGeometry.paper()


# ------------------------------------------------------- paper <-> Pinocchio coordinates
_PAPER_ROWS = {
    # q_pin[joint] = row @ [phi, psi, rho, theta]
    "A0": (1.0, 0.0, 0.0, 0.0),  # phi
    "C": (-1.0, 0.0, 1.0, 0.0),  # rho - phi
    "B0": (0.0, 1.0, 0.0, 0.0),  # psi
    "D": (0.0, -1.0, 0.0, 1.0),  # theta - psi
}


def _check_joint_names(joint_names: Iterable[str]) -> list[str]:
    names = [str(n) for n in joint_names]
    if names and names[0] == "universe":  # pinocchio Model.names starts with "universe"
        names = names[1:]
    for required in PINOCCHIO_JOINT_NAMES:
        if required not in names:
            raise ModelError(
                f"joint {required!r} is missing from the Pinocchio joint names {names}; "
                f"the five-bar tree needs exactly the revolute joints {list(PINOCCHIO_JOINT_NAMES)}"
            )
    if len(names) != len(PINOCCHIO_JOINT_NAMES):
        extra = [n for n in names if n not in PINOCCHIO_JOINT_NAMES]
        raise ModelError(
            f"Pinocchio joint names {names} must be a permutation of "
            f"{list(PINOCCHIO_JOINT_NAMES)} (unexpected or duplicated: {extra or names})"
        )
    return names


def paper_to_pinocchio_matrix(joint_names: Sequence[str]) -> np.ndarray:
    """Constant matrix S with ``q_pin = S @ q_paper`` (and ``v_pin = S @ qd_paper``).

    Args:
        joint_names: Names of the four revolute joints in Pinocchio configuration order,
            a permutation of ``("A0", "C", "B0", "D")``. A leading ``"universe"`` (as in
            ``pinocchio.Model.names``) is ignored.

    Returns:
        (4, 4) integer-valued float array (unimodular, det = +-1).

    Raises:
        ModelError: A required joint is missing, or a name is unexpected or duplicated.
    """
    names = _check_joint_names(joint_names)
    return np.array([_PAPER_ROWS[n] for n in names], dtype=float)


def pinocchio_to_paper_matrix(joint_names: Sequence[str]) -> np.ndarray:
    """Inverse of :func:`paper_to_pinocchio_matrix`: ``q_paper = S_inv @ q_pin``.

    phi = q[A0], psi = q[B0], rho = q[A0] + q[C], theta = q[B0] + q[D].

    Raises:
        ModelError: As :func:`paper_to_pinocchio_matrix`.
    """
    names = _check_joint_names(joint_names)
    idx = {n: i for i, n in enumerate(names)}
    s_inv = np.zeros((4, 4))
    s_inv[0, idx["A0"]] = 1.0  # phi
    s_inv[1, idx["B0"]] = 1.0  # psi
    s_inv[2, idx["A0"]] = 1.0  # rho = phi + (rho - phi)
    s_inv[2, idx["C"]] = 1.0
    s_inv[3, idx["B0"]] = 1.0  # theta = psi + (theta - psi)
    s_inv[3, idx["D"]] = 1.0
    return s_inv


def q_paper_to_pinocchio(q_paper, joint_names: Sequence[str]) -> np.ndarray:
    """Map paper coordinates (absolute angles, rad) to Pinocchio joint coordinates.

    Args:
        q_paper: (4,) ``[phi, psi, rho, theta]`` or (4, N) columns of them. Also valid
            for velocities and accelerations (the map is constant and linear).
        joint_names: See :func:`paper_to_pinocchio_matrix`.

    Returns:
        Array of the same shape, ordered as ``joint_names``.
    """
    return paper_to_pinocchio_matrix(joint_names) @ np.asarray(q_paper, dtype=float)


def q_pinocchio_to_paper(q_pin, joint_names: Sequence[str]) -> np.ndarray:
    """Inverse of :func:`q_paper_to_pinocchio` (same shapes and units)."""
    return pinocchio_to_paper_matrix(joint_names) @ np.asarray(q_pin, dtype=float)


# ---------------------------------------------------------------- position kinematics
def joint_positions(q, geometry: FiveBarGeometry | None = None) -> dict[str, np.ndarray]:
    """World positions (m) of the joints for paper coordinates ``q``.

    C, F and P are computed along the chain A0 -> C -> (F, P) and D along B0 -> D, so
    ``F`` is the point of the rigid triangle CFP. If ``q`` does not satisfy Eq. (5), the
    bar DF does not end at this F; ``"F_DF"`` is the tip of DF, ``D + R(theta)(F0-D0)``.

    Args:
        q: ``[phi, psi, rho, theta]``, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        Dict with keys ``"A0", "B0", "C", "D", "F", "P", "F_DF"`` -> (2,) arrays, m.
    """
    g = _geom(geometry)
    phi, psi, rho, theta = _as_q(q)
    r_rho = rotation(rho)
    c = g.A0 + rotation(phi) @ (g.C0 - g.A0)
    d = g.B0 + rotation(psi) @ (g.D0 - g.B0)
    return {
        "A0": g.A0.copy(),
        "B0": g.B0.copy(),
        "C": c,
        "D": d,
        "F": c + r_rho @ (g.F0 - g.C0),
        "P": c + r_rho @ (g.P0 - g.C0),
        "F_DF": d + rotation(theta) @ (g.F0 - g.D0),
    }


def closure_residual(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Loop-closure residual eta(q) of Eq. (5).

    ``eta = A0 + R(phi)(C0-A0) + R(rho)(F0-C0) - B0 - R(psi)(D0-B0) - R(theta)(F0-D0)``:
    the gap, in the world frame, between F reached through A0-C-F and through B0-D-F.

    Args:
        q: ``[phi, psi, rho, theta]``, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2,) array, m.
    """
    g = _geom(geometry)
    phi, psi, rho, theta = _as_q(q)
    return (
        (g.A0 - g.B0)
        + rotation(phi) @ (g.C0 - g.A0)
        + rotation(rho) @ (g.F0 - g.C0)
        - rotation(psi) @ (g.D0 - g.B0)
        - rotation(theta) @ (g.F0 - g.D0)
    )


def closure_jacobian(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Constraint Jacobian J_eta_q = d eta / d q of Eq. (5) (used in Eqs. 7-10).

    Columns: ``E R(phi)(C0-A0)``, ``-E R(psi)(D0-B0)``, ``E R(rho)(F0-C0)``,
    ``-E R(theta)(F0-D0)`` with E the rotation by +pi/2.

    Args:
        q: ``[phi, psi, rho, theta]``, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2, 4) array, m/rad.
    """
    g = _geom(geometry)
    phi, psi, rho, theta = _as_q(q)
    return np.column_stack(
        [
            _E @ rotation(phi) @ (g.C0 - g.A0),
            -_E @ rotation(psi) @ (g.D0 - g.B0),
            _E @ rotation(rho) @ (g.F0 - g.C0),
            -_E @ rotation(theta) @ (g.F0 - g.D0),
        ]
    )


def closure_jacobian_dot_times_qd(q, qd, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Velocity-product term ``dJ_eta_q/dt @ qd`` of Eq. (8) (h2).

    Since ``d/da (E R(a) v) = -R(a) v``, the term is
    ``-phid^2 R(phi)(C0-A0) + psid^2 R(psi)(D0-B0) - rhod^2 R(rho)(F0-C0)
    + thetad^2 R(theta)(F0-D0)``.

    Args:
        q: ``[phi, psi, rho, theta]``, rad.
        qd: Paper-coordinate velocity, rad/s.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2,) array, m/s^2.
    """
    g = _geom(geometry)
    phi, psi, rho, theta = _as_q(q)
    w = _as_vector(qd, 4, "qd (rad/s)")
    return (
        -w[0] ** 2 * (rotation(phi) @ (g.C0 - g.A0))
        + w[1] ** 2 * (rotation(psi) @ (g.D0 - g.B0))
        - w[2] ** 2 * (rotation(rho) @ (g.F0 - g.C0))
        + w[3] ** 2 * (rotation(theta) @ (g.F0 - g.D0))
    )


def end_effector(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """End-effector position P(q) of Eq. (6): ``A0 + R(phi)(C0-A0) + R(rho)(P0-C0)``.

    Args:
        q: ``[phi, psi, rho, theta]``, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2,) world position, m.
    """
    g = _geom(geometry)
    phi, _, rho, _ = _as_q(q)
    return g.A0 + rotation(phi) @ (g.C0 - g.A0) + rotation(rho) @ (g.P0 - g.C0)


def end_effector_jacobian(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """dP/dq of Eq. (6), (2, 4) array in m/rad (columns psi and theta are zero)."""
    g = _geom(geometry)
    phi, _, rho, _ = _as_q(q)
    jac = np.zeros((2, 4))
    jac[:, 0] = _E @ rotation(phi) @ (g.C0 - g.A0)
    jac[:, 2] = _E @ rotation(rho) @ (g.P0 - g.C0)
    return jac


# ------------------------------------------------------------------ forward kinematics
def _q_from_points(c, d, f, p, geometry, q_ref=None, phi=None, psi=None) -> np.ndarray:
    """Paper coordinates from joint positions (angles wrapped to ``q_ref`` or 0)."""
    g = geometry
    ref = np.zeros(4) if q_ref is None else _as_q(q_ref)
    phi_v = _angle(c - g.A0) - _angle(g.C0 - g.A0) if phi is None else phi
    psi_v = _angle(d - g.B0) - _angle(g.D0 - g.B0) if psi is None else psi
    rho_v = _angle(p - c) - _angle(g.P0 - g.C0) if p is not None else _angle(f - c) - _angle(g.F0 - g.C0)
    theta_v = _angle(f - d) - _angle(g.F0 - g.D0)
    q = np.array([phi_v, psi_v, rho_v, theta_v])
    wrapped = wrap_to_reference(q, ref)
    if phi is not None:
        wrapped[0] = phi
    if psi is not None:
        wrapped[1] = psi
    return wrapped


def _fk_points(phi: float, psi: float, g: FiveBarGeometry):
    c = g.A0 + rotation(phi) @ (g.C0 - g.A0)
    d = g.B0 + rotation(psi) @ (g.D0 - g.B0)
    dist, sols = _circle_intersections(c, g.l_CF, d, g.l_DF)
    return c, d, dist, sols


def forward_kinematics(
    phi: float,
    psi: float,
    branch: int,
    geometry: FiveBarGeometry | None = None,
    q_ref=None,
) -> np.ndarray:
    """Assemble the loop for given actuator angles (Theta = [phi, psi]).

    F is an intersection of the circles of radius l_CF about C(phi) and l_DF about
    D(psi). The branch is labelled by the input mode: ``branch = sign(cross(F-C, F-D))``
    (= sign of det(dg/dP), see :func:`input_mode`), so within one input mode the forward
    kinematics is unique (paper, Sec. III-B, footnote 3).

    Args:
        phi: Rotation of A0C from the reference, rad (returned unchanged).
        psi: Rotation of B0D from the reference, rad (returned unchanged).
        branch: +1 or -1.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.
        q_ref: Optional (4,) reference; rho and theta are the representatives (mod 2 pi)
            closest to ``q_ref[2]``, ``q_ref[3]`` (default: closest to 0).

    Returns:
        (4,) ``q = [phi, psi, rho, theta]`` with eta(q) = 0, rad.

    Raises:
        AssemblyError: |C - D| is outside the reach [|l_CF - l_DF|, l_CF + l_DF].
        ProblemError: ``branch`` is not +1 or -1, or inputs are not finite.
    """
    if branch not in (1, -1):
        raise ProblemError(f"branch must be +1 or -1, got {branch!r}")
    g = _geom(geometry)
    phi, psi = (float(v) for v in _as_vector([phi, psi], 2, "Theta = [phi, psi] (rad)"))
    c, d, dist, sols = _fk_points(phi, psi, g)
    if not sols:
        raise AssemblyError(
            f"five-bar not assemblable at phi={phi:.6g} rad, psi={psi:.6g} rad: "
            f"|C-D| = {dist:.6g} m is outside the reach "
            f"[{abs(g.l_CF - g.l_DF):.6g}, {g.l_CF + g.l_DF:.6g}] m of links CF and DF"
        )
    return _q_from_points(c, d, sols[branch], None, g, q_ref=q_ref, phi=phi, psi=psi)


def forward_kinematics_all(
    phi: float, psi: float, geometry: FiveBarGeometry | None = None, q_ref=None
) -> list[np.ndarray]:
    """All assemblies for given actuator angles: ``[q(branch=+1), q(branch=-1)]``.

    Returns an empty list when not assemblable and a single solution at an input
    singularity (tangent circles). Arguments as :func:`forward_kinematics`.
    """
    g = _geom(geometry)
    phi, psi = (float(v) for v in _as_vector([phi, psi], 2, "Theta = [phi, psi] (rad)"))
    c, d, _, sols = _fk_points(phi, psi, g)
    if not sols:
        return []
    out = [_q_from_points(c, d, sols[+1], None, g, q_ref=q_ref, phi=phi, psi=psi)]
    if not np.array_equal(sols[+1], sols[-1]):
        out.append(_q_from_points(c, d, sols[-1], None, g, q_ref=q_ref, phi=phi, psi=psi))
    return out


# ------------------------------------------------------------------ inverse kinematics
def inverse_kinematics(P, geometry: FiveBarGeometry | None = None, q_ref=None) -> list[np.ndarray]:
    """All real configurations q with end effector P (up to four).

    Dyad A0-C-P: C on the circles (A0, l_A0C) and (P, l_CP) gives phi and rho (two
    solutions); each fixes F = C + R(rho)(F0-C0). Dyad B0-D-F: D on the circles
    (B0, l_B0D) and (F, l_DF) gives psi and theta (two solutions each).

    Args:
        P: (2,) end-effector position in the world frame, m.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.
        q_ref: Optional (4,) reference; every angle is the representative (mod 2 pi)
            closest to the corresponding entry (default: closest to 0).

    Returns:
        List of (4,) arrays ``[phi, psi, rho, theta]`` (rad), ordered by output mode
        (s_A, s_B) in the order (+,+), (+,-), (-,+), (-,-). Empty when P is unreachable.
        At an output singularity (tangent circles) the double root is listed once.
    """
    g = _geom(geometry)
    p = _as_vector(P, 2, "P (m)")
    _, c_sols = _circle_intersections(g.A0, g.l_A0C, p, g.l_CP)
    out: list[tuple[tuple[int, int], np.ndarray]] = []
    seen_c = []
    for sa in (+1, -1):
        if sa not in c_sols:
            break
        c = c_sols[sa]
        if any(np.array_equal(c, c2) for c2 in seen_c):
            continue
        seen_c.append(c)
        rho = _angle(p - c) - _angle(g.P0 - g.C0)
        f = c + rotation(rho) @ (g.F0 - g.C0)
        _, d_sols = _circle_intersections(g.B0, g.l_B0D, f, g.l_DF)
        seen_d = []
        for sb in (+1, -1):
            if sb not in d_sols:
                break
            d = d_sols[sb]
            if any(np.array_equal(d, d2) for d2 in seen_d):
                continue
            seen_d.append(d)
            q = _q_from_points(c, d, f, p, g, q_ref=q_ref)
            # cross(C-A0, P-C) = -sa h |P-A0| and cross(D-B0, F-D) = -sb h |F-B0|
            out.append(((-sa, -sb), q))
    order = {m: i for i, m in enumerate(product((1, -1), repeat=2))}
    out.sort(key=lambda item: order[item[0]])
    return [q for _, q in out]


# ---------------------------------------------------------------- Eq. (2) and Jacobian
def _c_of_phi(phi: float, g: FiveBarGeometry) -> np.ndarray:
    return g.A0 + rotation(phi) @ (g.C0 - g.A0)


def _d_of_psi(psi: float, g: FiveBarGeometry) -> np.ndarray:
    return g.B0 + rotation(psi) @ (g.D0 - g.B0)


def g_residual(theta, P, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Input-output constraint g(Theta, P) of Eq. (2) (rho and theta eliminated).

    ``g1 = |P - C(phi)|^2 - l_CP^2`` (P lies on the rigid triangle through C), and
    ``g2 = |F(P, phi) - D(psi)|^2 - l_DF^2`` with ``F(P, phi) = C + K (P - C)``, K the
    constant similarity of :attr:`FiveBarGeometry.triangle_similarity`. Where g1 = 0, F is
    exactly the vertex F of the triangle placed by C and P, so g = 0 iff the mechanism
    assembles with actuator angles Theta and end effector P.

    Args:
        theta: (2,) ``Theta = [phi, psi]``, rad.
        P: (2,) end effector, m.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2,) array, m^2.
    """
    g = _geom(geometry)
    phi, psi = _as_vector(theta, 2, "Theta = [phi, psi] (rad)")
    p = _as_vector(P, 2, "P (m)")
    c = _c_of_phi(phi, g)
    f = c + g.triangle_similarity @ (p - c)
    d = _d_of_psi(psi, g)
    return np.array([(p - c) @ (p - c) - g.l_CP**2, (f - d) @ (f - d) - g.l_DF**2])


def _g_parts(q, g: FiveBarGeometry):
    phi, psi, _, _ = _as_q(q)
    c = _c_of_phi(phi, g)
    d = _d_of_psi(psi, g)
    p = end_effector(q, g)
    k = g.triangle_similarity
    f = c + k @ (p - c)
    return phi, psi, c, d, f, p, k


def dg_dtheta(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """dg/dTheta of Eq. (2) at configuration q (P = P(q), Theta = [phi, psi]).

    ``[[-2 (P-C).dC, 0], [2 (F-D).(I-K) dC, -2 (F-D).dD]]`` with dC = E (C - A0),
    dD = E (D - B0). Its determinant is ``4 cross(C-A0, P-C) cross(D-B0, F-D)``.

    Returns:
        (2, 2) array, m^2/rad.
    """
    g = _geom(geometry)
    _, _, c, d, f, p, k = _g_parts(q, g)
    dc = _E @ (c - g.A0)
    dd = _E @ (d - g.B0)
    return np.array(
        [
            [-2.0 * (p - c) @ dc, 0.0],
            [2.0 * (f - d) @ ((np.eye(2) - k) @ dc), -2.0 * (f - d) @ dd],
        ]
    )


def dg_dP(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """dg/dP of Eq. (2) at configuration q: rows ``2 (P-C)^T`` and ``2 (F-D)^T K``.

    Its determinant is ``4 cross(F-C, F-D)``.

    Returns:
        (2, 2) array, m.
    """
    g = _geom(geometry)
    _, _, c, d, f, p, k = _g_parts(q, g)
    return np.vstack([2.0 * (p - c), 2.0 * (f - d) @ k])


def output_jacobian(q, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Jacobian J of Eq. (2): ``P_dot = J Theta_dot``, ``J = -(dg/dP)^-1 dg/dTheta``.

    Args:
        q: Assembled configuration ``[phi, psi, rho, theta]``, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (2, 2) array, m/rad (world frame).

    Raises:
        AssemblyError: q is at an input singularity (dg/dP singular to working precision).
    """
    g = _geom(geometry)
    a = dg_dP(q, g)
    b = dg_dtheta(q, g)
    scale = 4.0 * g.l_CF * g.l_DF
    if abs(np.linalg.det(a)) <= 1e-14 * scale:
        raise AssemblyError(
            f"output Jacobian undefined at q={np.asarray(q).tolist()}: input singularity "
            f"(C, F, D collinear, det(dg/dP) = {np.linalg.det(a):.3g} m^2)"
        )
    return -np.linalg.solve(a, b)


def velocity_ellipse(q, geometry: FiveBarGeometry | None = None):
    """Velocity (manipulability) ellipse of Sec. II: image of the unit circle ||Theta_dot|| = 1.

    Args:
        q: Assembled configuration, rad.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        ``(semi_axes, directions)``: semi_axes (2,) singular values of J, descending,
        m/s per rad/s; directions (2, 2) whose columns are the unit world-frame axis
        directions (major axis first).

    Raises:
        AssemblyError: At an input singularity (the major axis is infinite).
    """
    u, s, _ = np.linalg.svd(output_jacobian(q, geometry))
    return s, u


# -------------------------------------------------------------- singularities and modes
def output_singularity_measure(q, geometry: FiveBarGeometry | None = None) -> float:
    """det(dg/dTheta) (m^4/rad^2); zero iff dyad A0-C-P or dyad B0-D-F is aligned."""
    return float(np.linalg.det(dg_dtheta(q, geometry)))


def input_singularity_measure(q, geometry: FiveBarGeometry | None = None) -> float:
    """det(dg/dP) (m^2); zero iff C, F and D are collinear (input singularity)."""
    return float(np.linalg.det(dg_dP(q, geometry)))


def _mode_sines(phi, psi, rho, theta, g: FiveBarGeometry):
    """(m_A, m_B, m_in) of :func:`output_mode_measures` and :func:`input_mode_measure`, for
    scalar angles or arrays of them (rad)."""
    m_a = np.sin((rho + _angle(g.P0 - g.C0)) - (phi + _angle(g.C0 - g.A0)))
    m_b = np.sin((theta + _angle(g.F0 - g.D0)) - (psi + _angle(g.D0 - g.B0)))
    m_in = np.sin((theta + _angle(g.F0 - g.D0)) - (rho + _angle(g.F0 - g.C0)))
    return m_a, m_b, m_in


def mode_measures_along(q_paths, geometry: FiveBarGeometry | None = None):
    """(m_A, m_B, m_in), each (K,), at the K configurations ``q_paths`` (4, K) [rad]: the
    measures of :func:`output_mode_measures` and :func:`input_mode_measure` at once (the
    crossings of a whole trajectory, without a Python call per sample)."""
    q = np.asarray(q_paths, dtype=float)
    if q.ndim != 2 or q.shape[0] != 4:
        raise ProblemError(f"q_paths must have shape (4, K), got shape {q.shape}")
    return _mode_sines(*q, _geom(geometry))


def input_mode_measure(q, geometry: FiveBarGeometry | None = None) -> float:
    """``sin`` of the angle from F - C to F - D, from the link angles rho and theta.

    Equals ``cross(F-C, F-D) / (l_CF l_DF)`` on the manifold, i.e.
    ``det(dg/dP) / (4 l_CF l_DF)``. Dimensionless, in [-1, 1].
    """
    return float(_mode_sines(*_as_q(q), _geom(geometry))[2])


def output_mode_measures(q, geometry: FiveBarGeometry | None = None) -> tuple[float, float]:
    """Sines of the dyad angles: (A0-C-P, B0-D-F), from the link angles in q.

    ``m_A = sin(angle from C-A0 to P-C) = cross(C-A0, P-C) / (l_A0C l_CP)`` and
    ``m_B = sin(angle from D-B0 to F-D) = cross(D-B0, F-D) / (l_B0D l_DF)``;
    ``det(dg/dTheta) = 4 l_A0C l_CP l_B0D l_DF m_A m_B`` on the manifold.
    """
    m_a, m_b, _ = _mode_sines(*_as_q(q), _geom(geometry))
    return float(m_a), float(m_b)


def _sign(value: float, atol: float, what: str, q) -> int:
    if abs(value) <= atol:
        raise AssemblyError(
            f"{what} undefined at q={np.asarray(q, dtype=float).tolist()}: the configuration "
            f"is singular (measure {value:.3g}, tolerance {atol:.3g})"
        )
    return 1 if value > 0 else -1


def input_mode(q, geometry: FiveBarGeometry | None = None, atol: float = 0.0) -> int:
    """Input mode +1/-1: sign of :func:`input_mode_measure` (= sign of det(dg/dP)).

    It is also the ``branch`` of :func:`forward_kinematics` that reproduces q.

    Raises:
        AssemblyError: |measure| <= atol (at an input singularity the mode is undefined).
    """
    return _sign(input_mode_measure(q, geometry), atol, "input mode", q)


def output_mode(q, geometry: FiveBarGeometry | None = None, atol: float = 0.0) -> tuple[int, int]:
    """Output mode (s_A, s_B): signs of :func:`output_mode_measures`.

    s_A is the side of dyad A0-C-P, s_B that of dyad B0-D-F; s_A * s_B is the sign of
    det(dg/dTheta). Each flips only where its dyad aligns (an output singularity).

    Raises:
        AssemblyError: A measure has |value| <= atol (mode undefined at the singularity).
    """
    m_a, m_b = output_mode_measures(q, geometry)
    return (
        _sign(m_a, atol, "output mode of dyad A0-C-P", q),
        _sign(m_b, atol, "output mode of dyad B0-D-F", q),
    )


@dataclass(frozen=True)
class Modes:
    """Input and output mode of a configuration (see :func:`input_mode`, :func:`output_mode`)."""

    input_mode: int
    output_mode: tuple[int, int]


def modes(q, geometry: FiveBarGeometry | None = None, atol: float = 0.0) -> Modes:
    """:class:`Modes` of configuration q (raises AssemblyError at a singularity)."""
    return Modes(input_mode(q, geometry, atol), output_mode(q, geometry, atol))


# ------------------------------------------------------------------------- projection
def project_to_manifold(
    q_approx,
    tol: float = 1e-13,
    max_iter: int = 50,
    geometry: FiveBarGeometry | None = None,
    nearest: bool = True,
):
    """Project a configuration onto the constraint manifold eta(q) = 0 of Eq. (5).

    With ``nearest=True`` (default) the result is the nearest point in the Euclidean
    norm of q (rad), found by constrained Gauss-Newton steps: each iterate solves the
    linearised problem ``min ||q - q_approx||`` s.t. ``eta(q_k) + J (q - q_k) = 0``, i.e.
    ``q_{k+1} = q_approx - J^+ (eta(q_k) + J (q_approx - q_k))``, whose fixed points
    satisfy the first-order conditions ``q - q_approx in range(J^T)``. With
    ``nearest=False`` plain minimum-norm Newton steps ``q <- q - J^+ eta`` are used
    (closer to, but not exactly, the nearest point).

    Args:
        q_approx: (4,) ``[phi, psi, rho, theta]``, rad.
        tol: Convergence tolerance on ||eta|| (m); the step must also fall below 1e-12 rad.
        max_iter: Maximum number of iterations.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.
        nearest: See above.

    Returns:
        ``(q, distance)``: projected (4,) configuration and ``||q - q_approx||`` (rad).

    Raises:
        AssemblyError: No convergence within ``max_iter`` (e.g. q_approx far from the
            manifold or at a rank-deficient closure Jacobian).
    """
    g = _geom(geometry)
    q0 = _as_q(q_approx)
    q = q0.copy()
    eta = closure_residual(q, g)
    step = np.inf
    for _ in range(max_iter):
        jac = closure_jacobian(q, g)
        jj = jac @ jac.T
        if np.linalg.cond(jj) > 1e12:
            raise AssemblyError(
                f"project_to_manifold: closure Jacobian rank-deficient at q={q.tolist()}"
            )
        if nearest:
            q_new = q0 - jac.T @ np.linalg.solve(jj, eta + jac @ (q0 - q))
        else:
            q_new = q - jac.T @ np.linalg.solve(jj, eta)
        step = float(np.linalg.norm(q_new - q))
        q = q_new
        eta = closure_residual(q, g)
        if float(np.linalg.norm(eta)) <= tol and step <= 1e-12:
            return q, float(np.linalg.norm(q - q0))
    raise AssemblyError(
        f"project_to_manifold did not converge in {max_iter} iterations from "
        f"q={q0.tolist()}: ||eta|| = {np.linalg.norm(eta):.3g} m (tol {tol:.3g}), "
        f"last step {step:.3g} rad"
    )


def project_velocity(q, v, geometry: FiveBarGeometry | None = None) -> np.ndarray:
    """Orthogonal projection of a velocity onto the null space of J_eta_q (Eq. 10).

    ``v - J^+ J v``, so that ``J_eta_q(q) @ result = 0`` (second half of Eq. 10).

    Args:
        q: (4,) configuration, rad.
        v: (4,) paper-coordinate velocity, rad/s.
        geometry: Defaults to :data:`PAPER_GEOMETRY`.

    Returns:
        (4,) projected velocity, rad/s.
    """
    w = _as_vector(v, 4, "v (rad/s)")
    jac = closure_jacobian(q, geometry)
    return w - jac.T @ np.linalg.solve(jac @ jac.T, jac @ w)
