"""A closed-chain mechanism: Pinocchio's model of the open tree plus loop-closure constraints.

Conventions (SI throughout):
- ``q`` [rad or m] and ``v`` [rad/s or m/s] are in Pinocchio's joint order
  (``Mechanism.joint_names``); every joint is revolute or prismatic (continuous joints are
  unbounded revolute), so ``nq == nv`` and ``q`` is a plain vector of joint coordinates.
- Relative joint angles: Pinocchio measures each joint relative to its parent link. The
  paper's five-bar uses absolute link angles; that map lives in :mod:`fivebar_pin.fivebar`.
- A loop constraint makes two points coincide, each fixed in a link. Its residual is
  ``eta = E^T (p_parent - p_child)`` [m], world frame, where the columns of ``E`` are the
  constrained directions: the two in-plane axes for a planar mechanism (all revolute axes
  parallel to one normal n, prismatic axes normal to n), the three world axes otherwise.
- Gravity [m/s^2] is a world-frame vector; the project's default is ``(0, -9.81, 0)``
  (mechanisms drawn in the vertical xy plane). Pinocchio's own default, -z, would make every
  gravity torque of a planar xy mechanism silently zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .urdfplus import UrdfPlus, read_urdfplus

DEFAULT_GRAVITY = (0.0, -9.81, 0.0)  # [m/s^2], world frame
_REVOLUTE_AXES = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
_PRISMATIC_AXES = {"JointModelPX": (1, 0, 0), "JointModelPY": (0, 1, 0), "JointModelPZ": (0, 0, 1)}


@dataclass(frozen=True)
class JointAxis:
    """Kind and unit axis of a 1-dof joint, in the joint's own frame."""

    revolute: bool
    axis: tuple[float, float, float]


def joint_axis(joint: pin.JointModel) -> JointAxis:
    """The kind and local axis of a Pinocchio 1-dof joint; ModelError for anything else."""
    name = joint.shortname()
    if name in _REVOLUTE_AXES:
        return JointAxis(True, _REVOLUTE_AXES[name])
    if name in _PRISMATIC_AXES:
        return JointAxis(False, _PRISMATIC_AXES[name])
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        axis = np.asarray(joint.extract().axis, float).ravel()
        return JointAxis(name.startswith("JointModelRevolute"), tuple(axis / np.linalg.norm(axis)))
    raise ModelError(f"joint type {name} is not supported (revolute or prismatic, 1 dof)")


@dataclass(frozen=True)
class LoopConstraint:
    """Two points, fixed in two joints' frames, that must coincide.

    ``placement1`` / ``placement2``: the point frames in the frames of ``joint1`` / ``joint2``
    (Pinocchio joint ids). ``directions``: (3, r) orthonormal world-frame directions that the
    residual keeps (r = 2 in-plane rows for a planar mechanism, 3 for a spatial one).
    """

    name: str
    joint1: int
    placement1: pin.SE3
    joint2: int
    placement2: pin.SE3
    directions: np.ndarray

    @property
    def dim(self) -> int:
        return self.directions.shape[1]


def _plane_normal(model: pin.Model, data: pin.Data) -> np.ndarray | None:
    """The common normal of a planar mechanism at the neutral configuration, else None."""
    q0 = pin.neutral(model)
    pin.forwardKinematics(model, data, q0)
    normal = None
    prismatic = []
    for jid in range(1, model.njoints):
        ax = joint_axis(model.joints[jid])
        world_axis = data.oMi[jid].rotation @ np.asarray(ax.axis)
        if not ax.revolute:
            prismatic.append(world_axis)
            continue
        if normal is None:
            normal = world_axis
        elif np.linalg.norm(np.cross(normal, world_axis)) > 1e-9:
            return None
    if normal is None or any(abs(normal @ a) > 1e-9 for a in prismatic):
        return None
    return normal / np.linalg.norm(normal)


def _in_plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two orthonormal world directions normal to ``normal``; x and y for a z normal."""
    seed = np.eye(3)[int(np.argmin(np.abs(normal)))]
    if abs(normal[2]) > 1 - 1e-12:
        e1 = np.array([1.0, 0.0, 0.0])
    else:
        e1 = seed - (seed @ normal) * normal
        e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.column_stack([e1, e2])


class Mechanism:
    """A closed chain: the Pinocchio open tree, its loops, its actuated joints and gravity.

    Numeric methods use a private ``pin.Data`` (not thread-safe). Build one with
    :meth:`from_urdf`. The model is owned by the mechanism: pass copies in, get copies out.
    """

    def __init__(self, model: pin.Model, loops: Sequence[LoopConstraint],
                 actuated_joints: Sequence[str], name: str = "mechanism",
                 source: UrdfPlus | None = None):
        self._model = model.copy() if hasattr(model, "copy") else pin.Model(model)
        self._data = self._model.createData()
        self._pin_constraints = None  # (models, datas, settings), built on first use
        self.name = name
        self.source = source
        self.loops = tuple(loops)
        self.joint_names = tuple(self._model.names[1:])
        for jid in range(1, self._model.njoints):
            joint_axis(self._model.joints[jid])  # raises for an unsupported joint
        if self._model.nq != self._model.nv:
            raise ModelError(f"{name}: nq={self._model.nq} != nv={self._model.nv}; only 1-dof "
                             "revolute/prismatic joints are supported")
        if not actuated_joints:
            raise ModelError(f"{name}: no actuated joint (no <transmission> in the file and none "
                             "given; name them with actuated=[...] or --actuated)")
        for j in actuated_joints:
            if j not in self.joint_names:
                raise ModelError(f"{name}: actuated joint \"{j}\" does not exist "
                                 f"(joints: {', '.join(self.joint_names)})")
        self.actuated_joints = tuple(actuated_joints)
        b = np.zeros((self.nv, len(self.actuated_joints)))
        for col, j in enumerate(self.actuated_joints):
            b[self._model.joints[self._model.getJointId(j)].idx_v, col] = 1.0
        self._actuation = b
        self._actuation.setflags(write=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, path: str | Path, actuated: Sequence[str] | None = None,
                  gravity: Sequence[float] = DEFAULT_GRAVITY,
                  q_check: np.ndarray | None = None, coincidence_tol: float = 1e-6,
                  ) -> "Mechanism":
        """Load a URDF+ file (``<loop_constraint>`` for loops, ``<transmission>`` for actuators).

        Args:
            path: the URDF+ file.
            actuated: actuated joint names; default: the joints named by ``<transmission>``.
            gravity: world-frame gravity [m/s^2].
            q_check: configuration [rad, m] at which the loop points must coincide
                (default: the reference configuration, all joint coordinates zero).
            coincidence_tol: largest allowed distance [m] between loop points at ``q_check``.

        Raises:
            ModelError: naming the file, the element and the value.
        """
        spec = read_urdfplus(path)
        try:
            model = pin.buildModelFromXML(spec.tree_xml)
        except (ValueError, RuntimeError) as exc:
            raise ModelError(f"{path}: Pinocchio cannot build the tree: {exc}") from None
        model.name = spec.robot_name
        model.gravity.linear[:] = np.asarray(gravity, float)
        data = model.createData()
        for jid in range(1, model.njoints):
            try:
                joint_axis(model.joints[jid])
            except ModelError as exc:
                raise ModelError(f"{path}: <joint name=\"{model.names[jid]}\">: {exc}") from None
        normal = _plane_normal(model, data)
        directions = np.eye(3) if normal is None else _in_plane_basis(normal)
        loops = []
        for lc in spec.loops:
            placements = []
            for link, origin in ((lc.parent_link, lc.parent_origin), (lc.child_link, lc.child_origin)):
                frame = model.frames[model.getFrameId(link)]
                placements.append((frame.parentJoint,
                                   frame.placement * pin.SE3(np.eye(3), np.asarray(origin))))
            (j1, p1), (j2, p2) = placements
            if j1 == j2:
                raise ModelError(f"{path}: <loop_constraint name=\"{lc.name}\"> joins two points "
                                 "of one rigid body")
            loops.append(LoopConstraint(lc.name, j1, p1, j2, p2, directions.copy()))
        actuated = list(actuated) if actuated else list(spec.transmission_joints)
        if not actuated:
            raise ModelError(f"{path}: no actuated joint: the file has no <transmission>; name "
                             "the actuated joints (actuated=[...], CLI --actuated NAME ...)")
        try:
            mech = cls(model, loops, actuated, name=spec.robot_name, source=spec)
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
        q = mech.neutral() if q_check is None else np.asarray(q_check, float)
        for lc in mech.loops:
            gap = mech.loop_gap(q, lc)
            if gap > coincidence_tol:
                raise ModelError(
                    f"{path}: <loop_constraint name=\"{lc.name}\">: its two points are "
                    f"{gap:.6g} m apart at q = {np.array2string(q, precision=4)} "
                    f"(tolerance {coincidence_tol:g} m)")
        return mech

    # ------------------------------------------------------------------ properties
    @property
    def model(self) -> pin.Model:
        """A copy of the Pinocchio model of the open tree."""
        return self._model.copy()

    @property
    def nq(self) -> int:
        return self._model.nq

    @property
    def nv(self) -> int:
        return self._model.nv

    @property
    def n_constraints(self) -> int:
        """Rows of the closure residual eta (2 per planar loop, 3 per spatial loop)."""
        return sum(lc.dim for lc in self.loops)

    @property
    def n_actuated(self) -> int:
        return len(self.actuated_joints)

    @property
    def actuation_matrix(self) -> np.ndarray:
        """B (nv, m): generalized force = B tau, tau in actuated-joint order [Nm or N]."""
        return self._actuation

    @property
    def gravity(self) -> np.ndarray:
        return np.array(self._model.gravity.linear)

    @property
    def is_planar(self) -> bool:
        return all(lc.dim == 2 for lc in self.loops)

    def neutral(self) -> np.ndarray:
        """The reference configuration of the file: all joint coordinates zero."""
        return pin.neutral(self._model)

    def actuated_indices(self) -> np.ndarray:
        """Indices into q / v of the actuated joints, in actuated order."""
        return np.array([self._model.joints[self._model.getJointId(j)].idx_v
                         for j in self.actuated_joints])

    # ------------------------------------------------------------------ numeric kinematics
    def _points(self, q: np.ndarray, lc: LoopConstraint) -> tuple[np.ndarray, np.ndarray]:
        pin.forwardKinematics(self._model, self._data, q)
        p1 = (self._data.oMi[lc.joint1] * lc.placement1).translation
        p2 = (self._data.oMi[lc.joint2] * lc.placement2).translation
        return p1, p2

    def loop_gap(self, q: np.ndarray, lc: LoopConstraint) -> float:
        """Distance [m] between the two points of one loop at q."""
        p1, p2 = self._points(np.asarray(q, float), lc)
        return float(np.linalg.norm(p1 - p2))

    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """eta(q) [m]: stacked E^T (p_parent - p_child), world frame (paper Eq. 5)."""
        q = np.asarray(q, float)
        return np.concatenate([lc.directions.T @ np.subtract(*self._points(q, lc))
                               for lc in self.loops]) if self.loops else np.zeros(0)

    def _point_jacobian(self, jid: int, placement: pin.SE3) -> np.ndarray:
        j6 = pin.getJointJacobian(self._model, self._data, jid, pin.LOCAL_WORLD_ALIGNED)
        offset = self._data.oMi[jid].rotation @ placement.translation
        return j6[:3] - pin.skew(offset) @ j6[3:]  # v_point = v_origin + w x r

    def closure_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) = d eta / dq, shape (n_constraints, nv) [m/rad or 1]."""
        q = np.asarray(q, float)
        pin.computeJointJacobians(self._model, self._data, q)
        rows = [lc.directions.T @ (self._point_jacobian(lc.joint1, lc.placement1)
                                   - self._point_jacobian(lc.joint2, lc.placement2))
                for lc in self.loops]
        return np.vstack(rows) if rows else np.zeros((0, self.nv))

    def closure_drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Jdot(q, v) v [m/s^2]: the closure's velocity-product acceleration."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        pin.forwardKinematics(self._model, self._data, q, v, np.zeros(self.nv))
        out = []
        for lc in self.loops:
            acc = []
            for jid, pl in ((lc.joint1, lc.placement1), (lc.joint2, lc.placement2)):
                vel = self._data.v[jid]
                a = self._data.a[jid]
                r = pl.translation
                w, lin = vel.angular, vel.linear + np.cross(vel.angular, r)
                # classical acceleration of the point, in the joint frame, then to world
                acc_local = (a.linear + np.cross(a.angular, r) + np.cross(w, lin))
                acc.append(self._data.oMi[jid].rotation @ acc_local)
            out.append(lc.directions.T @ (acc[0] - acc[1]))
        return np.concatenate(out) if out else np.zeros(0)

    def project_to_closure(self, q: np.ndarray, tol: float = 1e-13, max_iter: int = 50,
                           ) -> tuple[np.ndarray, bool]:
        """Minimum-norm Newton steps q <- q - J(q)^+ eta(q) towards eta = 0.

        Returns (q, converged): converged when max |eta| < ``tol`` [m] within ``max_iter``.
        """
        q = np.array(q, float)
        for _ in range(max_iter):
            eta = self.closure_residual(q)
            if np.max(np.abs(eta), initial=0.0) < tol:
                return q, True
            q = q - np.linalg.lstsq(self.closure_jacobian(q), eta, rcond=None)[0]
        return q, bool(np.max(np.abs(self.closure_residual(q)), initial=0.0) < tol)

    # ------------------------------------------------------------------ numeric dynamics
    def constraint_models(self) -> list:
        """The loops as Pinocchio ``RigidConstraintModel`` (CONTACT_3D, LOCAL)."""
        return [pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, self._model, lc.joint1,
                                         lc.placement1, lc.joint2, lc.placement2, pin.LOCAL)
                for lc in self.loops]

    def forward_dynamics_pinocchio(self, q: np.ndarray, v: np.ndarray,
                                   tau: np.ndarray | None = None,
                                   generalized_force: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations [rad/s^2] from Pinocchio's proximal constrained dynamics.

        Args:
            tau: actuator torques (actuated order), mapped by B; or
            generalized_force: (nv,) force on every joint (e.g. B tau minus damping).

        A planar loop's 3D contact is rank-deficient (its normal row is zero); the proximal
        regularisation mu = 1e-8 handles it (mu = 0 returns NaN). Constraint models and
        their data are built once and reused.
        """
        if self._pin_constraints is None:
            models = self.constraint_models()
            datas = [m.createData() for m in models]
            pin.initConstraintDynamics(self._model, self._data, models, datas)
            self._pin_constraints = (models, datas, pin.ProximalSettings(1e-12, 1e-8, 50))
        models, datas, settings = self._pin_constraints
        force = (np.asarray(generalized_force, float) if generalized_force is not None
                 else self._actuation @ np.asarray(tau, float))
        a = pin.constraintDynamics(self._model, self._data, np.asarray(q, float),
                                   np.asarray(v, float), force, models, datas, settings)
        return np.array(a)
