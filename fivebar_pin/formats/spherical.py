"""Joints of more than one degree of freedom as chains of 1-dof joints (nq == nv).

The transcription works on plain vectors of joint coordinates (``nq == nv``, every joint
revolute or prismatic). Pinocchio's multi-dof joints are therefore rewritten, in a copy of
the model, as chains of Pinocchio 1-dof joints joined by massless bodies
(``pin.Inertia.Zero()``):

- a **ball** (spherical) joint becomes three revolute joints about the z, y and x axes of
  the joint frame, in that order from the parent: intrinsic ZYX angles (a, b, c) with
  ``R = Rz(a) Ry(b) Rx(c)``, named ``<joint>_rz``, ``<joint>_ry``, ``<joint>_rx``. The body
  and everything below it hang on the ``_rx`` joint; the two intermediate bodies have zero
  mass. The angular velocity of the body, in its own frame, is ``omega = E(b, c) [a', b', c']``
  (:func:`zyx_rate_matrix`); E is singular at ``b = +-pi/2`` (gimbal lock). That pose is kept
  out of reach by position limits ``|b| <= pi/2 - GIMBAL_MARGIN`` on the middle angle, so a
  ball joint covers every relative orientation whose body x axis stays more than
  GIMBAL_MARGIN rad away from the parent's +-z axis. The first and last angles are unbounded
  (a file's cone limit ``range="0 max"`` bounds each angle by ``max`` instead: a box, not a
  cone).
- a **composite** joint (a body with several joints, e.g. two hinges: a universal joint)
  becomes its component joints in order, with the component names read from the file.
- a **free** joint (a floating base) is welded: its body is fixed to the parent at a given
  pose (:func:`expand_model` ``weld=``); the readers refuse it unless asked (``fixed_base``).

A quaternion (MuJoCo's ``w x y z`` order, keyframes and ``qpos``) maps to the three angles by
:func:`quaternion_to_zyx` (the branch with ``|b| <= pi/2``; unique away from gimbal lock) and
back by :func:`zyx_to_quaternion`.

Limits of the choice: the three angles are a chart, not the whole of SO(3) (a motion through
gimbal lock cannot be planned); a ball joint's damping d is applied to each angle rate
(exact only where E is orthogonal, i.e. at b = c = 0: MuJoCo damps omega); a ball joint's
stiffness is refused by the MJCF reader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import ModelError

GIMBAL_MARGIN = 0.05  # [rad]: |middle angle| <= pi/2 - GIMBAL_MARGIN
BALL_SUFFIXES = ("_rz", "_ry", "_rx")
UNBOUNDED = 1e10  # the limit of an unbounded revolute joint (as URDF continuous joints)
_ONE_DOF = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelPX", "JointModelPY",
            "JointModelPZ", "JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned")


# ---------------------------------------------------------------------- angles
def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def zyx_rotation(a: float, b: float, c: float) -> np.ndarray:
    """R = Rz(a) Ry(b) Rx(c) [angles in rad]."""
    return _rz(a) @ _ry(b) @ _rx(c)


def quaternion_rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    """The rotation matrix of a quaternion in MuJoCo's (w, x, y, z) order (normalised here).

    Raises:
        ModelError: a zero or non-finite quaternion.
    """
    qv = np.array([w, x, y, z], float)
    norm = float(np.linalg.norm(qv))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ModelError(f"quaternion {qv.tolist()} is not a rotation (norm {norm:g})")
    return pin.Quaternion(*(qv / norm)).toRotationMatrix()  # pin.Quaternion(w, x, y, z)


def rotation_to_zyx(rotation: np.ndarray) -> tuple[float, float, float]:
    """(a, b, c) with Rz(a) Ry(b) Rx(c) = R and |b| <= pi/2."""
    r = np.asarray(rotation, float)
    b = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    a = math.atan2(r[1, 0], r[0, 0])
    c = math.atan2(r[2, 1], r[2, 2])
    return a, b, c


def quaternion_to_zyx(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX angles (a, b, c) [rad] of a quaternion in (w, x, y, z) order (MuJoCo's qpos)."""
    return rotation_to_zyx(quaternion_rotation(w, x, y, z))


def zyx_to_quaternion(a: float, b: float, c: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of Rz(a) Ry(b) Rx(c), with w >= 0."""
    quat = pin.Quaternion(zyx_rotation(a, b, c))
    out = np.array([quat.w, quat.x, quat.y, quat.z])
    return tuple(float(v) for v in (out if out[0] >= 0 else -out))  # type: ignore[return-value]


def zyx_rate_matrix(b: float, c: float) -> np.ndarray:
    """E(b, c) (3, 3): the body's angular velocity in its own frame, omega = E [a', b', c'].

    det E = -cos(b): singular at gimbal lock (b = +-pi/2).
    """
    sb, cb, sc, cc = math.sin(b), math.cos(b), math.sin(c), math.cos(c)
    return np.array([[-sb, 0.0, 1.0], [sc * cb, cc, 0.0], [cc * cb, -sc, 0.0]])


# ---------------------------------------------------------------------- the model copy
@dataclass(frozen=True)
class ExpandedJoint:
    """Where one joint of the original model went: ``names`` the 1-dof joints it became
    (none for a welded joint), ``kind`` "one_dof", "ball", "composite" or "welded"."""

    original: str
    kind: str
    names: tuple[str, ...]


def _component_names(name: str, count: int, given: dict[str, tuple[str, ...]]) -> tuple[str, ...]:
    names = given.get(name)
    if names is not None and len(names) == count:
        return tuple(names)
    return tuple(f"{name}_{k}" for k in range(count))


def expand_model(model: pin.Model, weld: dict[int, pin.SE3] | None = None,
                 composite_names: dict[str, tuple[str, ...]] | None = None,
                 names: dict[int, str] | None = None,
                 ) -> tuple[pin.Model, tuple[ExpandedJoint, ...]]:
    """A copy of ``model`` whose joints are all 1-dof (module docstring).

    Args:
        model: a Pinocchio model with any joints.
        weld: joint id -> pose of the joint's frame in its parent joint's frame: that joint
            is removed and its body (and subtree) fixed at the pose (a free joint welded).
        composite_names: a composite joint's name -> the names of its components.
        names: joint id -> the name to give it (default: the model's).

    Returns:
        The new model (gravity and name kept; BODY and OP_FRAME frames carried over; limits
        of 1-dof joints kept, ball angles unbounded except the middle one) and, per original
        joint, where it went.

    Raises:
        ModelError: a joint kind that has no 1-dof form here (planar, translation, ...): a
            free joint not listed in ``weld``.
    """
    weld = weld or {}
    composite_names = composite_names or {}
    names = names or {}
    new = pin.Model()
    new.name = model.name
    new.gravity = pin.Motion(model.gravity)
    where: dict[int, tuple[int, pin.SE3]] = {0: (0, pin.SE3.Identity())}
    report = []
    limits: list[tuple[int, float, float, float, float, float, float]] = []
    joint_frame = {0: 0}  # joint id -> its JOINT frame (the parent frame of its bodies)

    def add(parent, joint_model, placement, name, lo, hi, vmax=UNBOUNDED, effort=UNBOUNDED,
            damping=0.0, armature=0.0):
        jid = new.addJoint(parent, joint_model, placement, name)
        joint_frame[jid] = new.addJointFrame(jid, joint_frame[parent])
        limits.append((jid, lo, hi, vmax, effort, damping, armature))
        return jid

    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        kind = joint.shortname()
        name = names.get(jid, model.names[jid])
        parent, offset = where[model.parents[jid]]
        placement = offset * model.jointPlacements[jid]
        iq, iv = joint.idx_q, joint.idx_v
        if jid in weld:
            where[jid] = (parent, offset * weld[jid])
            report.append(ExpandedJoint(name, "welded", ()))
        elif kind in _ONE_DOF:
            new_id = add(parent, joint, placement, name, model.lowerPositionLimit[iq],
                         model.upperPositionLimit[iq], model.velocityLimit[iv],
                         model.effortLimit[iv], model.damping[iv], model.armature[iv])
            where[jid] = (new_id, pin.SE3.Identity())
            report.append(ExpandedJoint(name, "one_dof", (name,)))
        elif kind == "JointModelSpherical":
            bound = math.pi / 2 - GIMBAL_MARGIN
            ids = []
            for k, (suffix, jm) in enumerate(zip(BALL_SUFFIXES, (pin.JointModelRZ(),
                                                                 pin.JointModelRY(),
                                                                 pin.JointModelRX()),
                                                 strict=True)):
                lo, hi = (-bound, bound) if k == 1 else (-UNBOUNDED, UNBOUNDED)
                ids.append(add(parent if k == 0 else ids[-1], jm,
                               placement if k == 0 else pin.SE3.Identity(), name + suffix, lo, hi))
                if k < 2:
                    new.appendBodyToJoint(ids[-1], pin.Inertia.Zero(), pin.SE3.Identity())
            where[jid] = (ids[-1], pin.SE3.Identity())
            report.append(ExpandedJoint(name, "ball", tuple(name + s for s in BALL_SUFFIXES)))
        elif kind == "JointModelComposite":
            comp = joint.extract()
            parts = list(comp.joints)
            comp_names = _component_names(name, len(parts), composite_names)
            current, pose = parent, placement
            for k, (part, part_pose) in enumerate(zip(parts, comp.jointPlacements, strict=True)):
                if part.shortname() not in _ONE_DOF:
                    raise ModelError(f"joint \"{comp_names[k]}\" ({part.shortname()}) inside a "
                                     "multi-joint body has no 1-dof form here")
                pose = pose * part_pose
                current = add(current, part, pose, comp_names[k],
                              model.lowerPositionLimit[iq + k], model.upperPositionLimit[iq + k],
                              model.velocityLimit[iv + k], model.effortLimit[iv + k],
                              model.damping[iv + k], model.armature[iv + k])
                if k < len(parts) - 1:
                    new.appendBodyToJoint(current, pin.Inertia.Zero(), pin.SE3.Identity())
                pose = pin.SE3.Identity()
            where[jid] = (current, pin.SE3.Identity())
            report.append(ExpandedJoint(name, "composite", comp_names))
        else:
            what = ("a free joint (floating base)" if kind == "JointModelFreeFlyer"
                    else f"a {kind} joint")
            raise ModelError(f"joint \"{name}\" is {what}, which has no 1-dof form here")
        target, off = where[jid]
        new.appendBodyToJoint(target, model.inertias[jid], off)

    for jid, lo, hi, vmax, effort, damping, armature in limits:
        idx = new.joints[jid].idx_q
        new.lowerPositionLimit[idx], new.upperPositionLimit[idx] = lo, hi
        new.velocityLimit[idx], new.effortLimit[idx] = vmax, effort
        new.lowerVelocityLimit[idx], new.lowerEffortLimit[idx] = -vmax, -effort
        new.damping[idx], new.armature[idx] = damping, armature
    for frame in model.frames:
        if frame.type not in (pin.FrameType.BODY, pin.FrameType.OP_FRAME):
            continue
        target, off = where[frame.parentJoint]
        if new.existFrame(frame.name, frame.type):
            continue
        new.addFrame(pin.Frame(frame.name, target, joint_frame[target], off * frame.placement,
                               frame.type))
    return new, tuple(report)
