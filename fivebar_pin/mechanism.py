"""A closed-chain mechanism: Pinocchio's model of the open tree plus closure constraints.

Conventions (SI throughout):
- ``q`` [rad or m] and ``v`` [rad/s or m/s] are in Pinocchio's joint order
  (``Mechanism.joint_names``); every joint is revolute or prismatic (continuous joints are
  unbounded revolute), so ``nq == nv`` and ``q`` is a plain vector of joint coordinates.
- Relative joint angles: Pinocchio measures each joint relative to its parent link. The
  paper's five-bar uses absolute link angles; that map lives in :mod:`fivebar_pin.fivebar`.
- A loop joint (:class:`LoopConstraint`) holds two frames together, frame 1 fixed in the
  predecessor link, frame 2 in the successor (poses R1, p1 and R2, p2 in the world). Its
  residual rows are those the loop joint removes (:func:`loop_rows`): translation rows
  ``d . (p1 - p2)`` [m] along world directions d (or directions fixed in frame 1) and rotation
  rows built from ``(R1 u) . (R2 w)`` [1]. Spatial: a point (ball) loop removes 3 motions, a
  revolute or prismatic loop 5, a weld 6. In a planar mechanism (all revolute axes parallel to
  one normal n, prismatic axes normal to n) only the in-plane rows are kept: point and
  revolute 2, prismatic 2 (one translation normal to the axis, one rotation about n), weld 3.
- A coupling (:class:`CouplingConstraint`, a gear) is a linear row ``c . q`` [rad]:
  q_successor - ratio q_predecessor = 0, holding at q = 0.
- The closure residual eta stacks the loops (file order), then the couplings. Its rows must
  be independent as functions of q and leave at least one degree of freedom
  (:meth:`Mechanism._check_closure_structure`, at construction).
- Gravity [m/s^2] is a world-frame vector. Without an explicit one, the loaders take the
  file's (:func:`fivebar_pin.gravity.default_gravity`, issue 13 item 4): URDF z up (ROS REP
  103), so a spatial mechanism and one planar in a vertical plane get ``(0, 0, -9.81)``; a
  planar mechanism drawn in the xy plane (the paper's five-bar, y up) gets ``(0, -9.81, 0)``
  (-z would be normal to its plane and make every gravity torque silently zero); MJCF: the
  file's ``<option gravity>``. :attr:`Mechanism.gravity_reason` says which, or "as given".
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pinocchio as pin

from .checks import real_vector
from .errors import ModelError, ProblemError
from .gravity import GravityChoice, default_gravity, describe
from .formats.specs import LoopSpec, LoopType
from .urdfplus import UrdfPlus, read_urdfplus

if TYPE_CHECKING:  # the MJCF reader is imported where it is used (137 ms of every start)
    from .formats.mjcf import MjcfSpec

# [m/s^2], world frame: the gravity of a planar URDF drawn in the xy plane (the paper's
# five-bar). Not every URDF's default any more: see fivebar_pin.gravity.default_gravity.
DEFAULT_GRAVITY = (0.0, -9.81, 0.0)
DEFAULT_COINCIDENCE_TOL = 1e-6  # [m], the <loop_constraint> check at q = 0
_REVOLUTE_AXES = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
_PRISMATIC_AXES = {"JointModelPX": (1, 0, 0), "JointModelPY": (0, 1, 0), "JointModelPZ": (0, 0, 1)}
_PARALLEL_TOL = 1e-9
# Mechanism._check_closure_structure: the closure Jacobian's rank, the largest over the home
# configuration and STRUCTURE_SAMPLES random ones of the open tree (seed STRUCTURE_SEED), with
# singular values below STRUCTURE_RTOL times max(1, |J|) (J made dimensionless) counted as 0
STRUCTURE_SAMPLES = 3
STRUCTURE_SEED = 0
STRUCTURE_RTOL = 1e-8


class InertiaWarning(UserWarning):
    """A link's inertia is not that of a rigid body (triangle inequality violated)."""


class IgnoredElementWarning(UserWarning):
    """Elements of the model file were dropped knowingly (``ignore=``, CLI ``--ignore``):
    the warning lists each one (tag, name, line), so that the drop is never silent."""


def _warn_ignored(path, ignored) -> None:
    if ignored:
        def label(e) -> str:
            return f"<{e.tag}>" if e.name is None else f'<{e.tag} name="{e.name}">'

        listed = ", ".join(f"{label(e)} (line {e.line})" for e in ignored)
        warnings.warn(f"{path}: dropped as asked (ignore): {len(ignored)} element"
                      f"{'' if len(ignored) == 1 else 's'}: {listed}", IgnoredElementWarning,
                      stacklevel=3)


def joint_vector(values, size: int, what: str) -> np.ndarray:
    """``values`` as a new (size,) float array; ProblemError naming ``what`` unless it is a
    1-D sequence of ``size`` real numbers (:func:`~fivebar_pin.checks.real_vector`; a wrong
    length would reach Pinocchio's C++ checks or be broadcast by numpy)."""
    return real_vector(values, size, f"{what} must be {size} numbers (a 1-D array)")


class FrictionWarning(UserWarning):
    """The file gives Coulomb friction (URDF ``<dynamics friction>``, MJCF ``frictionloss``):
    it is not modelled (the dynamics stay smooth) and is ignored, with this warning."""


@dataclass(frozen=True, eq=False)
class PassiveForces:
    """Springs and viscous damping on the joints, from the model file.

    The generalized force on joint i is ``-stiffness_i (q_i - spring_reference_i) -
    damping_i v_i`` [N m or N]; the springs store ``1/2 sum stiffness_i (q_i -
    spring_reference_i)^2`` [J], the dampers dissipate ``sum damping_i v_i^2`` [W]. Arrays
    (nv,), Pinocchio joint order, read-only.
    """

    stiffness: np.ndarray  # [N m/rad or N/m]
    spring_reference: np.ndarray  # [rad or m]
    damping: np.ndarray  # [N m s/rad or N s/m]

    def __post_init__(self):
        for name in ("stiffness", "spring_reference", "damping"):
            arr = np.array(getattr(self, name), float).ravel()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def has_springs(self) -> bool:
        return bool(np.any(self.stiffness != 0.0))

    @property
    def has_damping(self) -> bool:
        return bool(np.any(self.damping != 0.0))

    @property
    def is_zero(self) -> bool:
        return not (self.has_springs or self.has_damping)

    def generalized_force(self, q, v) -> np.ndarray:
        """-K (q - q_ref) - D v [N m or N]."""
        return (-self.stiffness * (np.asarray(q, float) - self.spring_reference)
                - self.damping * np.asarray(v, float))


@dataclass(frozen=True)
class IdleJoint:
    """A joint that moves no loop frame (its closure-Jacobian column is zero at several
    configurations) on a body that carries nothing below it: a rod spinning about its own
    axis between two ball joints. ``inertia`` [kg m^2]: the subtree's moment about the axis
    (~0 for a thin rod: the spin is then nearly undetermined by the dynamics)."""

    name: str
    inertia: float


@dataclass(frozen=True)
class JointAxis:
    """Kind and unit axis of a 1-dof joint, in the joint's own frame."""

    revolute: bool
    axis: tuple[float, float, float]


def other_indices(n: int, indices) -> np.ndarray:
    """The sorted indices in range(n) that are not in ``indices`` (as
    ``np.setdiff1d(np.arange(n), indices)``, without ``np.unique``, whose first call imports
    ``numpy.ma``: 17 ms of a command's start-up with numpy 2.4)."""
    keep = np.ones(n, bool)
    keep[np.asarray(indices, int)] = False
    return np.flatnonzero(keep)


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


# ---------------------------------------------------------------------- closure rows
RotationRow = tuple[tuple[float, np.ndarray, np.ndarray], ...]  # terms (c, u in 1, w in 2)


@dataclass(frozen=True)
class LoopRows:
    """The residual rows of one loop joint (frame 1: predecessor, frame 2: successor).

    ``translation_world`` (3, k): world directions d, rows ``d . (p1 - p2)`` [m].
    ``translation_frame1`` (3, l): directions d fixed in frame 1, rows ``(R1 d) . (p1 - p2)``.
    ``rotation``: rows ``sum_terms c (R1 u) . (R2 w)`` [1], u in frame 1, w in frame 2.
    """

    translation_world: np.ndarray
    translation_frame1: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))
    rotation: tuple[RotationRow, ...] = ()

    @property
    def dim(self) -> int:
        return (self.translation_world.shape[1] + self.translation_frame1.shape[1]
                + len(self.rotation))


def _orthonormal_pair(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) orthonormal, normal to the unit c, with s x t = c."""
    seed = np.eye(3)[int(np.argmin(np.abs(c)))]
    s = seed - (seed @ c) * c
    s /= np.linalg.norm(s)
    return s, np.cross(c, s)


def _rotation_about(c: np.ndarray) -> RotationRow:
    """The row c . vee(skew(R1^T R2)): sin(angle) of a relative rotation about the unit c
    (frame 1), = c . dtheta for a small one. 1/2 [(R1 t).(R2 s) - (R1 s).(R2 t)], s x t = c."""
    s, t = _orthonormal_pair(np.asarray(c, float))
    return ((0.5, t, s), (-0.5, s, t))


def loop_rows(kind: LoopType, axis, normal: np.ndarray | None,
              rotation1: np.ndarray) -> LoopRows:
    """The rows a loop joint removes.

    Args:
        kind: the loop joint type.
        axis: unit axis in frame 1 (REVOLUTE, PRISMATIC).
        normal: the world plane normal of a planar mechanism, or None (spatial).
        rotation1: frame 1's world rotation at the reference (its normal n1 = R1^T n is
            constant in a planar mechanism).

    Spatial revolute: 3 translations and the two rows (R1 b_k) . (R2 a), b_1, b_2 normal to
    the axis a (the successor's axis stays the predecessor's); prismatic: the translations
    normal to the axis (in frame 1) and the 3 rotations; weld: 3 + 3.
    """
    a = np.asarray(axis, float)
    if normal is None:
        b1, b2 = _orthonormal_pair(a)
        full_rotation = tuple(_rotation_about(e) for e in np.eye(3))
        return {
            LoopType.POINT: LoopRows(np.eye(3)),
            LoopType.REVOLUTE: LoopRows(np.eye(3), rotation=(((1.0, b1, a),), ((1.0, b2, a),))),
            LoopType.PRISMATIC: LoopRows(np.zeros((3, 0)), np.column_stack([b1, b2]),
                                         full_rotation),
            LoopType.FIXED: LoopRows(np.eye(3), rotation=full_rotation),
        }[kind]
    plane = in_plane_basis(normal)
    n1 = rotation1.T @ normal
    return {
        LoopType.POINT: LoopRows(plane),
        LoopType.REVOLUTE: LoopRows(plane),
        LoopType.PRISMATIC: LoopRows(np.zeros((3, 0)), np.cross(n1, a)[:, None],
                                     (_rotation_about(n1),)),
        LoopType.FIXED: LoopRows(plane, rotation=(_rotation_about(n1),)),
    }[kind]


def loop_residual(rows: LoopRows, r1, p1, r2, p2, const=np.asarray) -> list:
    """The residual rows of one loop from the two frames' world poses.

    Written once for both back ends: numpy arrays (``const=np.asarray``) or CasADi
    expressions (``const=casadi.DM``); returns the rows as a list of scalars.
    """
    gap = p1 - p2
    out = [const(d).T @ gap for d in rows.translation_world.T]
    out += [(r1 @ const(d)).T @ gap for d in rows.translation_frame1.T]
    for terms in rows.rotation:
        out.append(sum(c * ((r1 @ const(u)).T @ (r2 @ const(w))) for c, u, w in terms))
    return out


@dataclass(frozen=True)
class LoopConstraint:
    """A point loop: two points, fixed in two joints' frames, that must coincide.

    ``placement1`` / ``placement2``: the loop frames in the frames of ``joint1`` / ``joint2``
    (Pinocchio joint ids; 1 is the predecessor). ``directions``: (3, r) orthonormal world
    directions that the residual keeps (r = 2 in-plane rows for a planar mechanism, 3 for a
    spatial one). The fields are the mechanism's identity (:mod:`fivebar_pin.fingerprint`);
    where the file declares the loop is in ``Mechanism.source``.
    """

    name: str
    joint1: int
    placement1: pin.SE3
    joint2: int
    placement2: pin.SE3
    directions: np.ndarray

    @property
    def loop_type(self) -> LoopType:
        return LoopType.POINT

    @property
    def residual_rows(self) -> LoopRows:
        return LoopRows(self.directions)

    @property
    def dim(self) -> int:
        return self.residual_rows.dim


@dataclass(frozen=True)
class JointLoopConstraint(LoopConstraint):
    """A revolute, prismatic or fixed loop joint (:class:`~fivebar_pin.formats.LoopType`)
    between frame 1 (``placement1`` in ``joint1``) and frame 2; ``rows`` are the motions it
    removes (:func:`loop_rows`)."""

    joint_type: LoopType = LoopType.FIXED
    rows: LoopRows = field(default_factory=lambda: LoopRows(np.eye(3)))

    @property
    def loop_type(self) -> LoopType:
        return self.joint_type

    @property
    def residual_rows(self) -> LoopRows:
        return self.rows


@dataclass(frozen=True)
class CouplingConstraint:
    """A gear: the row ``coefficients . q`` [rad] = q_succ - ratio q_pred (holds at q = 0).

    ``predecessor_joints`` / ``successor_joints``: the joints on the tree paths from the two
    links' nearest common ancestor down to each link (their coordinates are summed).
    """

    name: str
    ratio: float
    predecessor_joints: tuple[str, ...]
    successor_joints: tuple[str, ...]
    coefficients: np.ndarray

    @property
    def dim(self) -> int:
        return 1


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
        elif np.linalg.norm(np.cross(normal, world_axis)) > _PARALLEL_TOL:
            return None
    if normal is None or any(abs(normal @ a) > _PARALLEL_TOL for a in prismatic):
        return None
    return normal / np.linalg.norm(normal)


def _gravity_choice(default: GravityChoice, gravity, path) -> GravityChoice:
    """The gravity [m/s^2] a loader uses: ``gravity`` when given ("as given", with the file's
    default named beside it), else the file's ``default``."""
    if gravity is None:
        return default
    try:
        g = np.asarray(gravity, float)
    except (TypeError, ValueError):
        raise ModelError(f"{path}: gravity must be 3 finite numbers [m/s^2], got "
                         f"{gravity!r:.80}") from None
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ModelError(f"{path}: gravity must be 3 finite numbers [m/s^2], got {gravity!r}")
    vector = (float(g[0]), float(g[1]), float(g[2]))
    if np.array_equal(g, np.asarray(default.vector, float)):
        return GravityChoice(vector, f"as given, also the file's default: {default.reason}")
    return GravityChoice(vector, f"as given; the file's default would be "
                                 f"{describe(default.vector)}: {default.reason}")


def in_plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two orthonormal world directions normal to ``normal``; x and y for a z normal."""
    seed = np.eye(3)[int(np.argmin(np.abs(normal)))]
    if abs(normal[2]) > 1 - 1e-12:
        e1 = np.array([1.0, 0.0, 0.0])
    else:
        e1 = seed - (seed @ normal) * normal
        e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.column_stack([e1, e2])


_in_plane_basis = in_plane_basis  # the earlier private name


# ---------------------------------------------------------------------- file -> closures
def _spec_where(spec: UrdfPlus, name: str) -> str:
    """``<file>, line <n>: <tag name="...">`` of the closure named ``name`` in the file."""
    for c in spec.loops + spec.couplings:
        if c.name == name:
            tag = c.element if isinstance(c, LoopSpec) else "coupling"
            return f"{spec.path}, line {c.line}: <{tag} name=\"{name}\">"
    return f"{spec.path}: closure \"{name}\""


def _link_frame(model: pin.Model, link: str) -> pin.Frame:
    return model.frames[model.getFrameId(link, pin.FrameType.BODY)]


def _loop_from_spec(model: pin.Model, data: pin.Data, spec: UrdfPlus, lc: LoopSpec,
                    normal: np.ndarray | None) -> LoopConstraint:
    """A LoopConstraint from its file record; ModelError for a loop inside one rigid body or
    an axis that does not fit the plane of a planar mechanism."""
    ends = []
    for link, xyz, rpy in ((lc.predecessor_link, lc.predecessor_xyz, lc.predecessor_rpy),
                           (lc.successor_link, lc.successor_xyz, lc.successor_rpy)):
        frame = _link_frame(model, link)
        local = pin.SE3(pin.rpy.rpyToMatrix(np.asarray(rpy, float)), np.asarray(xyz, float))
        ends.append((frame.parentJoint, frame.placement * local))
    (j1, p1), (j2, p2) = ends
    where = _spec_where(spec, lc.name)
    if j1 == j2:
        raise ModelError(f"{where}: joins two frames of one rigid body")
    pin.forwardKinematics(model, data, pin.neutral(model))
    rotation1 = (data.oMi[j1] * p1).rotation
    axis_world = rotation1 @ np.asarray(lc.axis)
    if normal is not None and lc.type is LoopType.REVOLUTE and \
            np.linalg.norm(np.cross(axis_world, normal)) > _PARALLEL_TOL:
        raise ModelError(f"{where}: the revolute loop axis {np.round(axis_world, 6).tolist()} "
                         f"(world) is not normal to the plane of this planar mechanism "
                         f"(normal {np.round(normal, 6).tolist()})")
    if normal is not None and lc.type is LoopType.PRISMATIC and \
            abs(axis_world @ normal) > _PARALLEL_TOL:
        raise ModelError(f"{where}: the prismatic loop axis {np.round(axis_world, 6).tolist()} "
                         f"(world) is not in the plane of this planar mechanism")
    directions = np.eye(3) if normal is None else in_plane_basis(normal)
    if lc.type is LoopType.POINT:
        return LoopConstraint(lc.name, j1, p1, j2, p2, directions)
    return JointLoopConstraint(lc.name, j1, p1, j2, p2, directions, lc.type,
                               loop_rows(lc.type, lc.axis, normal, rotation1))


def _path_joints(model: pin.Model, joint: int, stop: set[int]) -> list[int]:
    path = []
    while joint not in stop and joint != 0:
        path.append(joint)
        joint = model.parents[joint]
    return path


def _coupling_from_spec(model: pin.Model, spec: UrdfPlus, cs) -> CouplingConstraint:
    """The coupling's row: the joints below the links' nearest common ancestor, as the
    URDF+ reference parser takes them (coefficient -ratio on the predecessor side, 1 on the
    successor side)."""
    jp = _link_frame(model, cs.predecessor_link).parentJoint
    js = _link_frame(model, cs.successor_link).parentJoint
    ancestors = set(model.supports[jp])
    nca = next(j for j in reversed(list(model.supports[js])) if j in ancestors)
    pred, succ = _path_joints(model, jp, {nca}), _path_joints(model, js, {nca})
    if not pred and not succ:
        raise ModelError(f"{_spec_where(spec, cs.name)}: \"{cs.predecessor_link}\" and "
                         f"\"{cs.successor_link}\" are one rigid body; nothing to couple")
    coefficients = np.zeros(model.nv)
    for j in pred:
        coefficients[model.joints[j].idx_v] -= cs.ratio
    for j in succ:
        coefficients[model.joints[j].idx_v] += 1.0
    coefficients.setflags(write=False)
    return CouplingConstraint(cs.name, cs.ratio, tuple(model.names[j] for j in reversed(pred)),
                              tuple(model.names[j] for j in reversed(succ)), coefficients)


class _Found(Exception):
    pass


def _root_tag(path) -> str | None:
    """The root element's tag of an XML file (None when unreadable: the reader will say why)."""
    from xml.parsers import expat

    parser = expat.ParserCreate()
    found: list[str] = []

    def start(tag, _attrs):
        found.append(tag)
        raise _Found

    parser.StartElementHandler = start
    try:
        with open(path, "rb") as fh:
            parser.ParseFile(fh)
    except _Found:
        pass
    except (OSError, expat.ExpatError, ValueError):
        return None
    return found[0] if found else None


def _with_stderr_captured(fn):
    """(fn's result or the exception it raised, what its C++ code printed on the process's
    stderr): urdfdom explains on fd 2 why it refuses a file; the ModelError should say it."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to capture
        try:
            return fn(), ""
        except Exception as exc:  # noqa: BLE001 (handed back to the caller)
            return exc, ""
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 (handed back to the caller)
            result = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        lines = sink.read().decode("utf-8", "replace").splitlines()
    return result, "; ".join(" ".join(line.split()) for line in lines
                             if line.strip() and not line.strip().startswith("at line "))


def _build_model(spec: UrdfPlus, path, gravity) -> pin.Model:
    model, printed = _with_stderr_captured(lambda: pin.buildModelFromXML(spec.tree_xml))
    if isinstance(model, (ValueError, RuntimeError)):
        raise ModelError(f"{path}: Pinocchio cannot build the tree: {model}"
                         + (f" (urdfdom: {printed})" if printed else ""))
    if isinstance(model, Exception):
        raise model
    if printed:  # accepted with a complaint: say it rather than drop it
        warnings.warn(f"{path}: urdfdom: {printed}", UserWarning, stacklevel=3)
    model.name = spec.robot_name
    if gravity is not None:
        model.gravity.linear[:] = np.asarray(gravity, float)
    for jid in range(1, model.njoints):
        try:
            joint_axis(model.joints[jid])
        except ModelError as exc:
            raise ModelError(f"{path}: <joint name=\"{model.names[jid]}\">: {exc}") from None
    return model


def _option_names(reader) -> list[str]:
    """The keyword options a loader (``Mechanism.from_urdf``, ``from_mjcf``) declares."""
    import inspect

    return [n for n, p in inspect.signature(reader).parameters.items()
            if n != "path" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _refuse_options(path, given: dict, valid: Sequence[str], kind: str,
                    other: Sequence[str] = ()) -> None:
    """ModelError for keyword options a loader does not take for a file of ``kind`` ("a
    URDF file", "an MJCF file"): an option of MJCF files only (``other``: ``keyframe`` given
    for a URDF file), or no option at all (a misspelt keyword such as ``fixd_base``, named
    with the nearest option), rather than dropping them."""
    bad = [k for k in given if k not in valid]
    if not bad:
        return
    import difflib

    parts = []
    for k in bad:
        if k in other:
            parts.append(f"{k}: an option of MJCF files only")
            continue
        close = difflib.get_close_matches(k, list(valid) + list(other), n=1, cutoff=0.6)
        parts.append(f"{k}={given[k]!r:.40} is not an option"
                     + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise ModelError(f"{path}: {'; '.join(parts)}; the options for {kind}: "
                     f"{', '.join(valid)}")


def _default_actuated(spec: UrdfPlus, actuated, path) -> list[str]:
    """Named joints, else <transmission> joints, else the joints flagged independent."""
    if actuated:
        return list(actuated)
    chosen = list(spec.transmission_joints) or list(spec.independent_joints)
    if not chosen:
        raise ModelError(f"{path}: no actuated joint: the file has no <transmission> and no "
                         "joint flagged independent=\"true\"; name the actuated joints "
                         "(actuated=[...], CLI --actuated NAME ...)")
    return chosen


def _warn_inertia(spec: UrdfPlus, planar: bool) -> None:
    """Triangle-inequality violations matter only out of a plane: warn for spatial ones."""
    if planar:
        return
    for issue in spec.inertia_issues:
        warnings.warn(issue.describe(spec.path) + " (loaded as written; strict_inertia=True "
                      "refuses it)", InertiaWarning, stacklevel=3)


class Mechanism:
    """A closed chain: the Pinocchio open tree, its loops and couplings, its actuated joints
    and gravity.

    Numeric methods use a private ``pin.Data`` (not thread-safe). Build one with
    :meth:`from_urdf`. The model is owned by the mechanism: pass copies in, get copies out.
    """

    def __init__(self, model: pin.Model, loops: Sequence[LoopConstraint],
                 actuated_joints: Sequence[str], name: str = "mechanism",
                 source: UrdfPlus | MjcfSpec | None = None,
                 couplings: Sequence[CouplingConstraint] = (),
                 gears: Sequence[float] | None = None,
                 passive: PassiveForces | None = None,
                 home: np.ndarray | None = None):
        self._model = model.copy() if hasattr(model, "copy") else pin.Model(model)
        self._home = None if home is None else np.array(home, float)
        if passive is not None and passive.is_zero:
            passive = None
        self.passive = passive  # None: no springs and no damping (the NLP is unchanged)
        self.locked: tuple[str, ...] = ()  # joints fixed at their reference value (lock=)
        self._idle: tuple[IdleJoint, ...] | None = None
        self._data = self._model.createData()
        self._pin_constraints = None  # (models, datas, settings), built on first use
        self._reference: tuple[np.ndarray, float] | None = None
        self.name = name
        self.source = source
        # why this gravity (fivebar_pin.gravity; set by the loaders, None: built directly)
        self.gravity_reason: str | None = None
        self.loops = tuple(loops)
        self.couplings = tuple(couplings)
        self.joint_names = tuple(self._model.names[1:])
        for jid in range(1, self._model.njoints):
            joint_axis(self._model.joints[jid])  # raises for an unsupported joint
        if self._model.nq != self._model.nv:
            raise ModelError(f"{name}: nq={self._model.nq} != nv={self._model.nv}; only 1-dof "
                             "revolute/prismatic joints are supported")
        self._plane_normal = _plane_normal(self._model, self._data)
        if not actuated_joints:
            raise ModelError(f"{name}: no actuated joint (no <transmission> in the file and none "
                             "given; name them with actuated=[...] or --actuated)")
        for k, j in enumerate(actuated_joints):
            if j not in self.joint_names:
                raise ModelError(f"{name}: actuated joint \"{j}\" does not exist "
                                 f"(joints: {', '.join(self.joint_names)})")
            if j in actuated_joints[:k]:
                raise ModelError(f"{name}: actuated joint \"{j}\" is named twice (one "
                                 "actuator per joint)")
        self.actuated_joints = tuple(actuated_joints)
        gears = np.ones(len(self.actuated_joints)) if gears is None else np.array(gears, float)
        if gears.shape != (len(self.actuated_joints),) or not np.all(np.isfinite(gears)):
            raise ModelError(f"{name}: {gears.size} gears for {len(self.actuated_joints)} "
                             "actuated joints")
        gears.setflags(write=False)
        self.gears = gears  # joint torque = gear * actuator command tau
        b = np.zeros((self.nv, len(self.actuated_joints)))
        for col, j in enumerate(self.actuated_joints):
            b[self._model.joints[self._model.getJointId(j)].idx_v, col] = gears[col]
        self._actuation = b
        self._actuation.setflags(write=False)
        self._check_closure_structure()

    # ------------------------------------------------------------------ closure structure
    def _closure_label(self, name: str, kind: str) -> str:
        """``<loop name="b"> (line 12)`` of a closure as its file declares it, else
        ``loop "b"``."""
        records = getattr(self.source, "loops", ()) + getattr(self.source, "couplings", ())
        for rec in records:
            if rec.name == name:
                tag = getattr(rec, "element", "coupling")
                line = getattr(rec, "line", 0)
                return f"<{tag} name=\"{name}\">" + (f" (line {line})" if line else "")
        return f"{kind} \"{name}\""

    def _closure_blocks(self) -> list[tuple[str, slice]]:
        """(label, rows of eta) per closure, in eta's order: the loops, then the couplings."""
        blocks, start = [], 0
        for kind, closures in (("loop", self.loops), ("coupling", self.couplings)):
            for c in closures:
                blocks.append((self._closure_label(c.name, kind), slice(start, start + c.dim)))
                start += c.dim
        return blocks

    def _structure_jacobians(self) -> list[np.ndarray]:
        """The dimensionless closure Jacobian (:meth:`closure_scales`) at the home configuration
        and at ``STRUCTURE_SAMPLES`` seeded random configurations of the open tree (angles
        uniform in +-pi, prismatic coordinates in +- the mean loop length): where the rows'
        structure shows, not a singular pose of the closed mechanism."""
        rows, cols = self.closure_scales()
        rng = np.random.default_rng(STRUCTURE_SEED)
        span = cols.copy()  # prismatic: the mean loop length [m]
        for jid in range(1, self._model.njoints):
            if joint_axis(self._model.joints[jid]).revolute:
                span[self._model.joints[jid].idx_v] = np.pi
        home = self.home_configuration()
        configurations = [home] + [home + span * rng.uniform(-1.0, 1.0, self.nv)
                                   for _ in range(STRUCTURE_SAMPLES)]
        return [rows[:, None] * self.closure_jacobian(q) * cols[None, :] for q in configurations]

    @staticmethod
    def _structural_rank(jacobians: list[np.ndarray], index: np.ndarray) -> int:
        """The largest numerical rank of the rows ``index`` over the sampled Jacobians
        (singular values above ``STRUCTURE_RTOL`` times max(1, the largest of the whole J))."""
        best = 0
        for jac in jacobians:
            if index.size == 0:
                continue
            scale = max(1.0, float(np.linalg.norm(jac, 2)))
            sv = np.linalg.svd(jac[index], compute_uv=False)
            best = max(best, int(np.sum(sv > STRUCTURE_RTOL * scale)))
        return best

    def _loop_path_joints(self, lc: LoopConstraint) -> list[str]:
        """The tree joints between a loop's two links (the joints its rows can depend on)."""
        s1, s2 = set(self._model.supports[lc.joint1]), set(self._model.supports[lc.joint2])
        return [self._model.names[j] for j in sorted((s1 ^ s2) - {0})]

    def _check_closure_structure(self) -> None:
        """Refuse closure rows that are dependent for every configuration of the open tree
        (a loop declared twice, a loop joint on a tree joint's own axis, rows the others
        imply), and closures that leave no degree of freedom.

        The rank is the largest over :meth:`_structure_jacobians` (the home configuration and
        seeded random ones of the open tree), relative tolerance ``STRUCTURE_RTOL``: rows
        dependent there are dependent as functions of q. A mechanism singular at its reference
        configuration, or at every assembled one (four_bar.urdf of URDF+, always collinear),
        keeps loading. Redundant actuation (more actuators than degrees of freedom) is not a
        closure question and is not checked here.
        """
        if not self.loops and not self.couplings:
            return
        jacobians = self._structure_jacobians()
        blocks = self._closure_blocks()
        closures = list(self.loops) + list(self.couplings)

        def rows(members) -> np.ndarray:
            return np.concatenate([np.arange(self.n_constraints)[blocks[i][1]] for i in members]
                                  or [np.zeros(0, int)])

        def dependent(members, k) -> bool:
            with_k = self._structural_rank(jacobians, rows(list(members) + [k]))
            return with_k < self._structural_rank(jacobians, rows(members)) + closures[k].dim

        kept: list[int] = []
        for k, (label, _rows) in enumerate(blocks):
            if not dependent(kept, k):
                kept.append(k)
                continue
            involved = list(kept)
            for i in list(involved):  # a minimal set of earlier closures that implies k's rows
                if dependent([j for j in involved if j != i], k):
                    involved.remove(i)
            dim = closures[k].dim
            alone = self._structural_rank(jacobians, rows([k]))
            rtol = np.format_float_scientific(STRUCTURE_RTOL, trim="-", exp_digits=1)
            tested = (f"(the closure Jacobian's rank at the file's configuration and "
                      f"{STRUCTURE_SAMPLES} random configurations of the open tree, relative "
                      f"tolerance {rtol})")
            if involved:
                others = ", ".join(blocks[i][0] for i in involved)
                total = dim + sum(closures[i].dim for i in involved)
                rank = self._structural_rank(jacobians, rows(involved + [k]))
                raise ModelError(
                    f"{self.name}: {label}: its {dim} closure row{'s are' if dim > 1 else ' is'} "
                    f"not independent of those of {others}: together they remove {rank} "
                    f"motions, not {total} {tested}; the closure is declared twice or implied "
                    f"by the others: remove it (dependent rows leave the constraint forces "
                    f"undetermined and the degrees of freedom miscounted)")
            path = self._loop_path_joints(closures[k]) if k < len(self.loops) else []
            joints = ", ".join(f"\"{j}\"" for j in path) or "none"
            if alone == 0:
                why = (f"its rows stay 0 under every motion of the tree joints between its "
                       f"links ({joints}): the loop joint repeats a tree joint (same point and "
                       f"axis) and removes no motion")
            else:
                why = (f"they remove only {alone} motion{'s' if alone > 1 else ''} of the tree "
                       f"joints between its links ({joints})")
            raise ModelError(f"{self.name}: {label}: its {dim} closure rows are not "
                             f"independent {tested}: {why}; remove the loop or correct its "
                             f"frames")
        dof = self.nv - self.n_constraints
        if dof <= 0:
            listed = ", ".join(f"{label}: {closures[i].dim}" for i, (label, _) in
                               enumerate(blocks))
            raise ModelError(
                f"{self.name}: {dof} degrees of freedom: {self.nv} joint coordinates and "
                f"{self.n_constraints} independent closure rows ({listed}); the closures "
                f"leave nothing free to move (a rigid structure, e.g. a weld loop on a "
                f"four-bar): a mechanism to plan needs at least one")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path: str | Path, actuated: Sequence[str] | None = None,
                  gravity: Sequence[float] | None = None, **kwargs) -> "Mechanism":
        """Load any supported model file, the reader picked by its root element (``<robot>``:
        URDF+, :meth:`from_urdf`; ``<mujoco>``: MJCF, :meth:`from_mjcf`), else by its suffix.

        ``gravity`` [m/s^2] None: the file's default (:func:`~fivebar_pin.gravity.
        default_gravity`: URDF -z, or -y when planar in the xy plane; MJCF the file's
        ``<option gravity>``). Other keyword arguments go to the reader's constructor.
        """
        if not isinstance(path, (str, Path)) or not str(path):
            raise ModelError(f"a model file's path (str or Path) is needed, got {path!r:.80}")
        if _root_tag(path) == "mujoco":
            return cls.from_mjcf(path, actuated=actuated, gravity=gravity, **kwargs)
        return cls.from_urdf(path, actuated=actuated, gravity=gravity, **kwargs)

    @classmethod
    def from_mjcf(cls, path: str | Path, actuated: Sequence[str] | None = None,
                  gravity: Sequence[float] | None = None, keyframe: str | int | None = None,
                  fixed_base: bool = False, lock: Sequence[str] = (),
                  ignore: Sequence[str] = (), strict_inertia: bool = False,
                  q_check: np.ndarray | None = None, coincidence_tol: float | None = None,
                  **unknown) -> "Mechanism":
        """Load an MJCF file (:mod:`fivebar_pin.formats.mjcf`): ``<connect>`` point loops,
        ``<weld>`` loops, ``<motor>`` actuators with gears, limits, springs, damping,
        armature, keyframes; ball joints as three revolute joints
        (:mod:`fivebar_pin.formats.spherical`).

        Args:
            actuated: actuated joints (default: the ``<motor>`` joints, with their gears; a
                named joint without a motor has gear 1).
            gravity: world gravity [m/s^2]; None: the file's (``MjcfSpec.gravity``: its
                ``<option gravity>``, zero when its ``<flag gravity="disable">``, else
                MuJoCo's default 0 0 -9.81). :attr:`gravity_reason` says which.
            keyframe: a ``<key>`` name or index: the configuration the reference configuration
                is assembled from, and the pose a welded free joint keeps; default qpos0.
            fixed_base: weld free joints to the world (else they are refused).
            lock: joints fixed at their reference value (e.g. idle spins,
                :attr:`idle_joints`).
            ignore: elements to drop knowingly (:func:`~fivebar_pin.formats.mjcf.read_mjcf`).
            strict_inertia: accepted as by :meth:`from_urdf`; an MJCF file's inertias are
                always checked as MuJoCo checks them (principal moments that violate the
                triangle inequality, or a body with joints and no mass or inertia, are
                refused, as MuJoCo refuses them), so it changes nothing.
            q_check, coincidence_tol: as by :meth:`from_urdf`: given either, every closure
                is checked at ``q_check`` (default q = 0) against ``coincidence_tol`` [m]
                (default 1e-6 m).

        Raises:
            ModelError: naming the file, the line, the element and the value; also for a
                keyword argument that is not one of these (named, e.g. a misspelt
                ``fixd_base``).
        """
        from .formats.mjcf import build_mjcf_model, read_mjcf

        _refuse_options(path, unknown, _option_names(cls.from_mjcf), "an MJCF file")
        del strict_inertia  # always strict (above)
        spec = read_mjcf(path, ignore=ignore)
        _warn_ignored(path, spec.ignored)
        built = build_mjcf_model(spec, fixed_base=fixed_base, keyframe=keyframe)
        model = built.model
        model.name = spec.model_name
        choice = _gravity_choice(default_gravity("mjcf", mjcf_gravity=spec.gravity,
                                                 mjcf_source=spec.gravity_source), gravity, path)
        model.gravity.linear[:] = np.asarray(choice.vector, float)
        for joint, value in built.friction:
            warnings.warn(f"{path}: joint \"{joint}\": frictionloss={value:g} (Coulomb friction) "
                          "is not modelled and is ignored", FrictionWarning, stacklevel=2)
        gear_of = dict(zip(built.actuated, built.gears, strict=True))
        chosen = list(actuated) if actuated else list(built.actuated)
        if not chosen:
            raise ModelError(f"{path}: no actuated joint: the file has no <motor>; name the "
                             "actuated joints (actuated=[...], CLI --actuated NAME ...)")
        passive = PassiveForces(built.stiffness, built.spring_reference, built.damping)
        spec = dataclasses.replace(spec, loops=built.loops)

        def make(model, passive, home):
            data = model.createData()
            normal = _plane_normal(model, data)
            loops = [_loop_from_spec(model, data, spec, lc, normal) for lc in spec.loops]
            try:
                return cls(model, loops, chosen, name=spec.model_name, source=spec,
                           gears=[gear_of.get(j, 1.0) for j in chosen], passive=passive,
                           home=home)
            except ModelError as exc:
                raise ModelError(f"{path}: {exc}") from None

        mech = make(model, passive, np.array(built.q_home))
        if q_check is not None or coincidence_tol is not None:
            mech._check_closed(spec, q_check, coincidence_tol)
        return mech._locked(lock, make, path)._with_gravity_reason(choice.reason)

    @classmethod
    def from_urdf(cls, path: str | Path, actuated: Sequence[str] | None = None,
                  gravity: Sequence[float] | None = None,
                  q_check: np.ndarray | None = None, coincidence_tol: float | None = None,
                  ignore: Sequence[str] = (), strict_inertia: bool = False,
                  fixed_base: bool = False, lock: Sequence[str] = (), **mjcf_options,
                  ) -> "Mechanism":
        """Load a URDF+ file: ``<loop>``, ``<loop_constraint>``, ``<coupling>`` and
        ``<drake:ball_constraint>`` for closures, ``<transmission>`` or ``independent`` flags
        for actuators (:mod:`fivebar_pin.formats`). An MJCF file (root ``<mujoco>``) is handed
        to :meth:`from_mjcf`.

        The loops need not be closed at q = 0: the reference configuration
        (:meth:`reference_configuration`) is the nearest assembled one, found by min-norm
        Newton from q = 0. One check of the earlier format is kept: a ``<loop_constraint>``
        promised its two points coincide at q = 0 (a gap there is almost always a typo), so
        its gap must be below ``coincidence_tol`` [m] (default 1e-6 m; ``math.inf`` accepts
        any gap). Given ``q_check`` or ``coincidence_tol``, every closure is checked at
        ``q_check`` (default q = 0): the point distance [m] of point loops, the residual norm
        [m, rad] of the others.

        ``<dynamics damping>`` (Pinocchio's ``model.damping``) is a viscous force on the
        joint (:class:`PassiveForces`); ``<dynamics friction>`` is ignored with a
        :class:`FrictionWarning`.

        Args:
            path: the URDF+ file.
            actuated: actuated joint names; default: the joints named by ``<transmission>``,
                else the joints flagged independent.
            gravity: world-frame gravity [m/s^2]; None: the file's default
                (:func:`~fivebar_pin.gravity.default_gravity`, decided on the tree as the file
                draws it, before ``lock``): planar in the xy plane (every revolute axis along
                z): (0, -9.81, 0); otherwise (spatial, or planar in a vertical plane) REP 103's
                z up: (0, 0, -9.81). :attr:`gravity_reason` says which, or "as given".
            q_check, coincidence_tol: the optional closure check above.
            ignore: tags the reader drops knowingly (:func:`~fivebar_pin.formats.read_urdfplus`).
            strict_inertia: refuse a link whose principal moments violate the triangle
                inequality; otherwise a spatial mechanism's violation is an InertiaWarning
                (a planar one's is harmless: only the moment about the normal acts).
            fixed_base: weld a ``floating`` joint at its origin (else it is refused).
            lock: joints fixed at their value in the reference configuration.

        Raises:
            ModelError: naming the file, the line, the element and the value, also when the
                loops cannot be closed from q = 0, when closure rows are dependent at every
                configuration of the open tree (a loop declared twice, a loop joint on a tree
                joint's axis) or leave 0 or fewer degrees of freedom, when a planar loop's
                dropped out-of-plane rows are not 0 (:meth:`_check_out_of_plane`), and for a
                keyword argument that is no option of a URDF file (``keyframe``, or a
                misspelt one).
        """
        if _root_tag(path) == "mujoco":  # from_mjcf refuses what it does not take
            return cls.from_mjcf(path, actuated=actuated, ignore=ignore, fixed_base=fixed_base,
                                 lock=lock, gravity=gravity, strict_inertia=strict_inertia,
                                 q_check=q_check, coincidence_tol=coincidence_tol,
                                 **mjcf_options)
        if mjcf_options:
            _refuse_options(path, mjcf_options, _option_names(cls.from_urdf), "a URDF file",
                            _option_names(cls.from_mjcf))
        spec = read_urdfplus(path, ignore=ignore, strict_inertia=strict_inertia,
                             fixed_base=fixed_base)
        _warn_ignored(path, spec.ignored)
        model = _build_model(spec, path, None)
        choice = _gravity_choice(default_gravity("urdf", _plane_normal(model, model.createData())),
                                 gravity, path)
        model.gravity.linear[:] = np.asarray(choice.vector, float)
        for jid in range(1, model.njoints):
            idx = model.joints[jid].idx_v
            if model.friction[idx] != 0.0:
                warnings.warn(f"{path}: <joint name=\"{model.names[jid]}\"> <dynamics friction="
                              f"{model.friction[idx]:g}>: Coulomb friction is not modelled and "
                              "is ignored", FrictionWarning, stacklevel=2)
        actuated = _default_actuated(spec, actuated, path)

        def make(model, passive, home):
            data = model.createData()
            normal = _plane_normal(model, data)
            loops = [_loop_from_spec(model, data, spec, lc, normal) for lc in spec.loops]
            couplings = [_coupling_from_spec(model, spec, cs) for cs in spec.couplings]
            try:
                return cls(model, loops, actuated, name=spec.robot_name, source=spec,
                           couplings=couplings, passive=passive, home=home)
            except ModelError as exc:
                raise ModelError(f"{path}: {exc}") from None

        damping = np.array(model.damping, float)
        passive = (PassiveForces(np.zeros(model.nv), np.zeros(model.nv), damping)
                   if np.any(damping != 0.0) else None)
        mech = make(model, passive, None)
        _warn_inertia(spec, mech.is_planar)
        mech._check_closed(spec, q_check, coincidence_tol)
        mech._check_out_of_plane(spec, coincidence_tol)
        return mech._locked(lock, make, path)._with_gravity_reason(choice.reason)

    def _with_gravity_reason(self, reason: str) -> "Mechanism":
        self.gravity_reason = reason
        return self

    def _locked(self, lock: Sequence[str], make, path) -> "Mechanism":
        """This mechanism, assembled (its reference configuration checked), with the joints
        in ``lock`` fixed at their reference values (a rebuilt mechanism)."""
        try:
            q_ref = self.reference_configuration()
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
        if not lock:
            return self
        unknown = [j for j in lock if j not in self.joint_names]
        if unknown:
            raise ModelError(f"{path}: cannot lock {', '.join(unknown)}: no such joint "
                             f"(joints: {', '.join(self.joint_names)})")
        locked_act = [j for j in lock if j in self.actuated_joints]
        if locked_act:
            raise ModelError(f"{path}: cannot lock the actuated joint(s) {', '.join(locked_act)}")
        from .formats.spherical import expand_model

        ids = [self._model.getJointId(j) for j in lock]
        pin.forwardKinematics(self._model, self._data, q_ref)
        weld = {jid: self._data.oMi[int(self._model.parents[jid])].actInv(self._data.oMi[jid])
                for jid in ids}  # the joint frame in its parent's, at the reference value
        reduced, _ = expand_model(self._model, weld)
        reduced.gravity = self._model.gravity
        keep = [i for i, n in enumerate(self.joint_names) if n not in set(lock)]
        passive = None if self.passive is None else PassiveForces(
            self.passive.stiffness[keep], self.passive.spring_reference[keep],
            self.passive.damping[keep])
        mech = make(reduced, passive, q_ref[keep])
        mech.locked = tuple(lock)
        try:
            mech.reference_configuration()
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}") from None
        return mech

    def _check_closed(self, spec: UrdfPlus, q_check, coincidence_tol) -> None:
        every = q_check is not None or coincidence_tol is not None
        tol = DEFAULT_COINCIDENCE_TOL if coincidence_tol is None else float(coincidence_tol)
        q = self.neutral() if q_check is None else joint_vector(q_check, self.nv, "q_check")
        if not np.all(np.isfinite(q)):
            raise ModelError(f"q_check must be finite, got {q}")
        if not tol >= 0:
            raise ModelError(f"coincidence_tol must be >= 0 [m] (math.inf accepts any gap), "
                             f"got {coincidence_tol!r}")
        at = f"at q = {np.array2string(q, precision=4)} (tolerance {tol:g} m)"
        old_syntax = {lc.name for lc in spec.loops if lc.element == "loop_constraint"}
        for lc in self.loops:
            if not (every or lc.name in old_syntax):
                continue
            rows = lc.residual_rows
            if not rows.rotation and rows.translation_frame1.shape[1] == 0:  # a point
                gap = self.loop_gap(q, lc)
                if gap > tol:
                    raise ModelError(f"{_spec_where(spec, lc.name)}: its two points are "
                                     f"{gap:.6g} m apart {at}")
            elif (gap := float(np.linalg.norm(self.loop_residual(q, lc)))) > tol:
                raise ModelError(f"{_spec_where(spec, lc.name)}: its closure residual is "
                                 f"{gap:.6g} (m, rad) {at}")
        for cs in self.couplings if every else ():
            if (gap := abs(float(cs.coefficients @ q))) > tol:
                raise ModelError(f"{_spec_where(spec, cs.name)}: its residual is {gap:.6g} rad "
                                 f"{at}")

    def _check_out_of_plane(self, spec: UrdfPlus, coincidence_tol) -> None:
        """Refuse a planar mechanism's loop whose dropped rows are not 0.

        A planar mechanism keeps only the in-plane rows of a loop (:func:`loop_rows`); the
        others, the gap between the two frames along the plane normal [m] and, for a revolute,
        prismatic or fixed loop, the tilt of the successor's frame out of the plane [1, the
        sine of the angle], are the same at every configuration, so a nonzero one is a wrong
        file (a <loop_constraint> gap is refused the same way by :meth:`_check_closed`).
        Checked at the reference configuration, tolerance ``coincidence_tol`` (default
        1e-6; ``math.inf`` accepts any).
        """
        normal = self._plane_normal
        if normal is None or not self.loops:
            return
        tol = DEFAULT_COINCIDENCE_TOL if coincidence_tol is None else float(coincidence_tol)
        try:
            q = self.reference_configuration()
        except ModelError:
            return  # not assembled: _locked says so, naming the file
        pin.forwardKinematics(self._model, self._data, q)
        axes = {lc.name: lc.axis for lc in spec.loops}
        at = (f"at the reference configuration q = {np.array2string(q, precision=4)}, "
              f"tolerance {tol:g}")
        plane = f"of this planar mechanism (normal {np.round(normal, 6).tolist()})"
        for lc in self.loops:
            r1, p1 = self._frame_pose(lc.joint1, lc.placement1)
            r2, p2 = self._frame_pose(lc.joint2, lc.placement2)
            gap = float(normal @ (p1 - p2))
            if abs(gap) > tol:
                raise ModelError(
                    f"{_spec_where(spec, lc.name)}: its two points are {abs(gap):.6g} m apart "
                    f"along the normal {plane}, {at} m: the planar closure keeps only the "
                    f"in-plane rows, so this gap would be ignored; correct the origins (the "
                    f"points must coincide)")
            if lc.loop_type is LoopType.POINT:
                continue
            spatial = loop_rows(lc.loop_type, axes.get(lc.name, (1.0, 0.0, 0.0)), None, r1)
            tilt = float(np.linalg.norm(loop_residual(
                LoopRows(np.zeros((3, 0)), rotation=spatial.rotation), r1, p1, r2, p2)))
            if tilt > tol:
                what = ("axis" if lc.loop_type is LoopType.REVOLUTE else "frame")
                raise ModelError(
                    f"{_spec_where(spec, lc.name)}: the successor's loop {what} is tilted out "
                    f"of the plane {plane} relative to the predecessor's (rotation residual "
                    f"{tilt:.6g}, the sine of the angle), {at}: the planar closure keeps only "
                    f"the rotation about the normal, so the tilt would be ignored; correct the "
                    f"rpy of the <origin>s")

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
        """Rows of the closure residual eta (loops, then one per coupling)."""
        return sum(c.dim for c in self.loops + self.couplings)

    @property
    def n_actuated(self) -> int:
        return len(self.actuated_joints)

    @property
    def is_redundant(self) -> bool:
        """More actuators than the closure leaves degrees of freedom (m + nc > nv): the
        torques of Eq. (7) are not unique (:mod:`fivebar_pin.ocp.redundancy`)."""
        return self.n_actuated + self.n_constraints > self.nv

    @property
    def actuation_matrix(self) -> np.ndarray:
        """B (nv, m): generalized force = B tau, tau in actuated-joint order [Nm or N]."""
        return self._actuation

    @property
    def gravity(self) -> np.ndarray:
        return np.array(self._model.gravity.linear)

    @property
    def plane_normal(self) -> np.ndarray | None:
        """World normal of a planar mechanism (all revolute axes along it), else None."""
        return None if self._plane_normal is None else self._plane_normal.copy()

    @property
    def is_planar(self) -> bool:
        return self._plane_normal is not None

    def home_configuration(self) -> np.ndarray:
        """The configuration the reference configuration is assembled from: an MJCF
        keyframe's (or qpos0), else q = 0."""
        return self.neutral() if self._home is None else self._home.copy()

    def neutral(self) -> np.ndarray:
        """All joint coordinates zero (the file's zero, not necessarily assembled)."""
        return pin.neutral(self._model)

    def reference_configuration(self) -> np.ndarray:
        """The assembled configuration nearest q = 0 [rad, m]: min-norm Newton
        (:meth:`project_to_closure`) from q = 0; q = 0 itself when the file is closed there.

        Raises:
            ModelError: Newton does not converge (the loops cannot be closed from q = 0).
        """
        if self._reference is None:
            q0 = self.home_configuration()
            tol = 1e-12 * self._length_scale()
            q, ok = self.project_to_closure(q0, tol=tol, max_iter=100)
            if not ok:
                eta = self.closure_residual(q)
                raise ModelError(
                    f"{self.name}: the closures cannot be assembled from q = 0: min-norm Newton "
                    f"did not converge in 100 steps (|eta| = {np.linalg.norm(eta):.3g} m or rad "
                    f"at the last iterate)")
            q = self._wrapped_if_closed(self.project_to_closure(q, tol=0.1 * tol, max_iter=2)[0],
                                        tol)
            self._reference = (q, float(np.linalg.norm(q - q0)))
        return self._reference[0].copy()

    def _wrapped_if_closed(self, q: np.ndarray, tol: float) -> np.ndarray:
        """q with continuous-joint angles wrapped to (-pi, pi] (the same pose), if that keeps
        eta below ``tol`` (a coupling's row is linear in the unwrapped angles)."""
        unbounded = np.zeros(self.nq, bool)
        for jid in range(1, self._model.njoints):
            idx = self._model.joints[jid].idx_q
            unbounded[idx] = (joint_axis(self._model.joints[jid]).revolute
                              and self._model.upperPositionLimit[idx] >= 1e9)
        wrapped = np.where(unbounded, np.angle(np.exp(1j * q)), q)
        eta = self.closure_residual(wrapped)
        return wrapped if np.max(np.abs(eta), initial=0.0) < tol else q

    @property
    def idle_joints(self) -> tuple[IdleJoint, ...]:
        """Joints that move no loop frame (:class:`IdleJoint`): their closure-Jacobian column is
        zero (below 1e-12 of the largest entry) at the reference configuration and at two
        seeded configurations near it, they lie on a loop's tree path and carry no joint
        below them. Lock them with ``lock=`` (CLI ``--lock``)."""
        if self._idle is None:
            self._idle = self._find_idle()
        return self._idle

    def _find_idle(self) -> tuple[IdleJoint, ...]:
        model = self._model
        if not self.loops:
            return ()
        on_loop = set()
        for lc in self.loops:
            s1, s2 = set(model.supports[lc.joint1]), set(model.supports[lc.joint2])
            on_loop |= (s1 ^ s2) - {0}
        parents = set(model.parents[1:])
        q_ref = self.reference_configuration()
        rng = np.random.default_rng(0)
        cols = []
        for q in (q_ref, q_ref + 0.3 * rng.standard_normal(self.nv),
                  q_ref + 0.3 * rng.standard_normal(self.nv)):
            jac = np.abs(self.closure_jacobian(q))
            cols.append(jac.max(axis=0) <= 1e-12 * max(jac.max(), 1e-300))
        zero = np.logical_and.reduce(cols)
        out = []
        for jid in range(1, model.njoints):
            idx = model.joints[jid].idx_v
            if jid in on_loop and jid not in parents and zero[idx]:
                ax = joint_axis(model.joints[jid])
                if not ax.revolute:
                    continue
                inertia = model.inertias[jid]
                a, c = np.asarray(ax.axis), np.asarray(inertia.lever)
                moment = a @ (inertia.inertia + inertia.mass * (c @ c * np.eye(3) - np.outer(c, c))) @ a
                out.append(IdleJoint(model.names[jid], float(moment)))
        return tuple(out)

    def fingerprint_extras(self) -> list:
        """What changes the dynamics beyond the tree, closures, actuated joints and gravity,
        only where present (so that a mechanism without them keeps its fingerprint): gears
        other than 1, springs, damping, armature, locked joints."""
        out: list = []
        if np.any(self.gears != 1.0):
            out.append(["gears", self.gears])
        if self.passive is not None:
            out.append(["passive", self.passive.stiffness, self.passive.spring_reference,
                        self.passive.damping])
        armature = np.array(self._model.armature, float)
        if np.any(armature != 0.0):
            out.append(["armature", armature])
        return out

    @property
    def reference_distance(self) -> float:
        """|q_ref - 0| [rad and m mixed]: how far the reference configuration is from q = 0."""
        self.reference_configuration()
        return self._reference[1]  # type: ignore[index]

    def _length_scale(self) -> float:
        """A length [m] of the mechanism (>= 1 m), for absolute tolerances."""
        lengths = [np.linalg.norm(p.translation) for p in self._model.jointPlacements]
        lengths += [np.linalg.norm(pl.translation) for lc in self.loops
                    for pl in (lc.placement1, lc.placement2)]
        return max([1.0] + lengths)

    def loop_length(self, lc: LoopConstraint) -> float:
        """A loop's length scale [m]: at q = 0, the largest distance from a loop frame to the
        origin of a joint on the tree path between the two frames (the lever arms of the
        loop's translation rows); 1 m if all are zero."""
        model = self._model
        pin.forwardKinematics(model, self._data, self.neutral())
        common = set(model.supports[lc.joint1]) & set(model.supports[lc.joint2])
        lengths = [0.0]
        for jid, pl in ((lc.joint1, lc.placement1), (lc.joint2, lc.placement2)):
            point = self._frame_pose(jid, pl)[1]
            lengths += [np.linalg.norm(point - self._data.oMi[j].translation)
                        for j in model.supports[jid] if j not in common]
        return max(lengths) or 1.0

    def closure_scales(self) -> tuple[np.ndarray, np.ndarray]:
        """(row_scale (n_constraints,), col_scale (nv,)) making J dimensionless and
        independent of the units: a loop's translation rows [m] times 1 / its
        :meth:`loop_length`, rotation and coupling rows [rad] times 1; revolute columns
        times 1, prismatic columns [m] times the mean loop length (1 m without loops)."""
        rows = []
        for lc in self.loops:
            r = lc.residual_rows
            n_trans = r.translation_world.shape[1] + r.translation_frame1.shape[1]
            rows += [1.0 / self.loop_length(lc)] * n_trans + [1.0] * len(r.rotation)
        rows += [1.0] * len(self.couplings)
        length = float(np.mean([self.loop_length(lc) for lc in self.loops])) if self.loops else 1.0
        cols = np.ones(self.nv)
        for jid in range(1, self._model.njoints):
            if not joint_axis(self._model.joints[jid]).revolute:
                cols[self._model.joints[jid].idx_v] = length
        return np.array(rows), cols

    def actuated_indices(self) -> np.ndarray:
        """Indices into q / v of the actuated joints, in actuated order."""
        return np.array([self._model.joints[self._model.getJointId(j)].idx_v
                         for j in self.actuated_joints])

    # ------------------------------------------------------------------ numeric kinematics
    def _frame_pose(self, jid: int, placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of a frame fixed in joint jid, world; after forwardKinematics."""
        pose = self._data.oMi[jid] * placement
        return pose.rotation, pose.translation

    def _points(self, q: np.ndarray, lc: LoopConstraint) -> tuple[np.ndarray, np.ndarray]:
        pin.forwardKinematics(self._model, self._data, q)
        return (self._frame_pose(lc.joint1, lc.placement1)[1],
                self._frame_pose(lc.joint2, lc.placement2)[1])

    def loop_gap(self, q: np.ndarray, lc: LoopConstraint) -> float:
        """Distance [m] between the origins of one loop's two frames at q."""
        p1, p2 = self._points(joint_vector(q, self.nv, "q"), lc)
        return float(np.linalg.norm(p1 - p2))

    def loop_residual(self, q: np.ndarray, lc: LoopConstraint) -> np.ndarray:
        """One loop's residual rows at q [m, rad]."""
        pin.forwardKinematics(self._model, self._data, joint_vector(q, self.nv, "q"))
        return self._loop_rows_now(lc)

    def _loop_rows_now(self, lc: LoopConstraint) -> np.ndarray:
        r1, p1 = self._frame_pose(lc.joint1, lc.placement1)
        r2, p2 = self._frame_pose(lc.joint2, lc.placement2)
        return np.array(loop_residual(lc.residual_rows, r1, p1, r2, p2), float)

    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """eta(q) [m, rad]: the loops' rows, then the couplings' (paper Eq. 5)."""
        q = joint_vector(q, self.nv, "q")
        pin.forwardKinematics(self._model, self._data, q)
        rows = [self._loop_rows_now(lc) for lc in self.loops]
        rows += [np.array([cs.coefficients @ q]) for cs in self.couplings]
        return np.concatenate(rows) if rows else np.zeros(0)

    def _frame_jacobians(self, jid: int, placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """(J_point, J_omega), world: v_origin = J_point v, omega = J_omega v."""
        j6 = pin.getJointJacobian(self._model, self._data, jid, pin.LOCAL_WORLD_ALIGNED)
        offset = self._data.oMi[jid].rotation @ placement.translation
        return j6[:3] - pin.skew(offset) @ j6[3:], j6[3:]  # v_point = v_origin + w x r

    def _point_jacobian(self, jid: int, placement: pin.SE3) -> np.ndarray:
        return self._frame_jacobians(jid, placement)[0]

    def _loop_jacobian(self, lc: LoopConstraint) -> np.ndarray:
        rows = lc.residual_rows
        r1, p1 = self._frame_pose(lc.joint1, lc.placement1)
        r2, _ = self._frame_pose(lc.joint2, lc.placement2)
        jp1, jw1 = self._frame_jacobians(lc.joint1, lc.placement1)
        jp2, jw2 = self._frame_jacobians(lc.joint2, lc.placement2)
        gap = p1 - self._frame_pose(lc.joint2, lc.placement2)[1]
        out = [rows.translation_world.T @ (jp1 - jp2)]
        for d in rows.translation_frame1.T:  # d/dt (R1 d).gap = w1.(D x gap) + D.(v1 - v2)
            dw = r1 @ d
            out.append((np.cross(dw, gap) @ jw1 + dw @ (jp1 - jp2))[None])
        for terms in rows.rotation:  # d/dt (R1 u).(R2 w) = (U x W).(w1 - w2)
            out.append(sum(c * np.cross(r1 @ u, r2 @ w) for c, u, w in terms)[None]
                       @ (jw1 - jw2))
        return np.vstack(out)

    def closure_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) = d eta / dq, shape (n_constraints, nv) [m/rad or 1]."""
        q = joint_vector(q, self.nv, "q")
        pin.computeJointJacobians(self._model, self._data, q)
        rows = [self._loop_jacobian(lc) for lc in self.loops]
        rows += [cs.coefficients[None].copy() for cs in self.couplings]
        return np.vstack(rows) if rows else np.zeros((0, self.nv))

    def _frame_motion(self, jid: int, placement: pin.SE3) -> dict[str, np.ndarray]:
        """World angular velocity w, origin velocity v, classical origin acceleration acc and
        angular acceleration alpha of a frame fixed in joint jid, at zero joint acceleration
        (after forwardKinematics(q, v, 0))."""
        rot = self._data.oMi[jid].rotation
        vel, a = self._data.v[jid], self._data.a[jid]
        r = placement.translation
        w = vel.angular
        lin = vel.linear + np.cross(w, r)
        acc = a.linear + np.cross(a.angular, r) + np.cross(w, lin)
        return {"w": rot @ w, "v": rot @ lin, "acc": rot @ acc, "alpha": rot @ a.angular}

    def _loop_drift(self, lc: LoopConstraint) -> np.ndarray:
        rows = lc.residual_rows
        r1, p1 = self._frame_pose(lc.joint1, lc.placement1)
        r2, p2 = self._frame_pose(lc.joint2, lc.placement2)
        m1 = self._frame_motion(lc.joint1, lc.placement1)
        m2 = self._frame_motion(lc.joint2, lc.placement2)
        gap, dv, da = p1 - p2, m1["v"] - m2["v"], m1["acc"] - m2["acc"]
        w1, w2 = m1["w"], m2["w"]
        out = list(rows.translation_world.T @ da)
        for d in rows.translation_frame1.T:
            dw = r1 @ d
            ddot = np.cross(w1, dw)
            dddot = np.cross(m1["alpha"], dw) + np.cross(w1, ddot)
            out.append(dddot @ gap + 2 * ddot @ dv + dw @ da)
        for terms in rows.rotation:
            total = 0.0
            for c, u, w in terms:
                uu, ww = r1 @ u, r2 @ w
                udot, wdot = np.cross(w1, uu), np.cross(w2, ww)
                uddot = np.cross(m1["alpha"], uu) + np.cross(w1, udot)
                wddot = np.cross(m2["alpha"], ww) + np.cross(w2, wdot)
                total += c * (uddot @ ww + 2 * udot @ wdot + uu @ wddot)
            out.append(total)
        return np.array(out, float)

    def closure_drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Jdot(q, v) v [m/s^2, rad/s^2]: the closure's velocity-product acceleration."""
        q, v = joint_vector(q, self.nv, "q"), joint_vector(v, self.nv, "v")
        pin.forwardKinematics(self._model, self._data, q, v, np.zeros(self.nv))
        out = [self._loop_drift(lc) for lc in self.loops]
        out += [np.zeros(1) for _ in self.couplings]  # linear rows
        return np.concatenate(out) if out else np.zeros(0)

    def project_to_closure(self, q: np.ndarray, tol: float = 1e-13, max_iter: int = 50,
                           ) -> tuple[np.ndarray, bool]:
        """Minimum-norm Newton steps q <- q - J(q)^+ eta(q) towards eta = 0.

        Returns (q, converged): converged when max |eta| < ``tol`` [m or rad] within
        ``max_iter``; not converged (and the last finite iterate) on NaN or inf.
        """
        q = joint_vector(q, self.nv, "q")
        for _ in range(max_iter):
            eta = self.closure_residual(q)
            if not np.all(np.isfinite(eta)):
                return q, False
            if np.max(np.abs(eta), initial=0.0) < tol:
                return q, True
            try:
                step = np.linalg.lstsq(self.closure_jacobian(q), eta, rcond=None)[0]
            except np.linalg.LinAlgError:
                return q, False
            if not np.all(np.isfinite(step)):
                return q, False
            q = q - step
        eta = self.closure_residual(q)
        return q, bool(np.all(np.isfinite(eta)) and np.max(np.abs(eta), initial=0.0) < tol)

    # ------------------------------------------------------------------ numeric dynamics
    def _pinocchio_unsupported(self) -> list[str]:
        out = [f"loop \"{lc.name}\" ({lc.loop_type.value}, {lc.dim} rows)"
               for lc in self.loops if lc.loop_type in (LoopType.REVOLUTE, LoopType.PRISMATIC)
               and not (lc.loop_type is LoopType.REVOLUTE and self.is_planar)]
        return out + [f"<coupling name=\"{cs.name}\">" for cs in self.couplings]

    def constraint_models(self) -> list:
        """The loops as Pinocchio ``RigidConstraintModel`` (LOCAL): point loops and planar
        revolute loops as CONTACT_3D, welds as CONTACT_6D.

        Raises:
            ModelError: a closure Pinocchio cannot express (a spatial revolute or any
                prismatic loop joint, a coupling): use the CasADi dynamics instead.
        """
        unsupported = self._pinocchio_unsupported()
        if unsupported:
            raise ModelError(
                f"{self.name}: Pinocchio's rigid constraints (a point, CONTACT_3D, or a whole "
                f"frame, CONTACT_6D) cannot express {', '.join(unsupported)}; use the CasADi "
                "dynamics (SymbolicDynamics.forward_dynamics_fun, simulate dynamics=\"casadi\")")
        kinds = {LoopType.POINT: pin.ContactType.CONTACT_3D,
                 LoopType.REVOLUTE: pin.ContactType.CONTACT_3D,
                 LoopType.FIXED: pin.ContactType.CONTACT_6D}
        return [pin.RigidConstraintModel(kinds[lc.loop_type], self._model, lc.joint1, lc.placement1,
                                         lc.joint2, lc.placement2, pin.LOCAL)
                for lc in self.loops]

    def forward_dynamics_pinocchio(self, q: np.ndarray, v: np.ndarray,
                                   tau: np.ndarray | None = None,
                                   generalized_force: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations [rad/s^2] from Pinocchio's proximal constrained dynamics.

        Args:
            tau: actuator torques (actuated order), mapped by B; or
            generalized_force: (nv,) force on every joint (e.g. B tau minus damping).

        A planar loop's 3D (or 6D) contact is rank-deficient (its out-of-plane rows are
        zero); the proximal regularisation mu = 1e-8 handles it (mu = 0 returns NaN).
        Constraint models and their data are built once and reused.

        Raises:
            ModelError: the mechanism has a closure Pinocchio cannot express
                (:meth:`constraint_models`).
        """
        if self._pin_constraints is None:
            models = self.constraint_models()
            datas = [m.createData() for m in models]
            pin.initConstraintDynamics(self._model, self._data, models, datas)
            self._pin_constraints = (models, datas, pin.ProximalSettings(1e-12, 1e-8, 50))
        models, datas, settings = self._pin_constraints
        if generalized_force is not None:
            force = joint_vector(generalized_force, self.nv, "generalized_force")
        elif tau is not None:
            force = self._actuation @ joint_vector(tau, self.n_actuated, "tau")
        else:
            raise ProblemError("forward_dynamics_pinocchio needs tau (actuated order) or "
                               "generalized_force (nv)")
        a = pin.constraintDynamics(self._model, self._data, joint_vector(q, self.nv, "q"),
                                   joint_vector(v, self.nv, "v"), force, models, datas,
                                   settings)
        return np.array(a)
