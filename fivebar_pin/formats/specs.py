"""What a model file says, as frozen records: the tree's joints, the loop joints, the
couplings, the actuators. Geometry as written (metres, radians, link frames); the
mechanism (:mod:`fivebar_pin.mechanism`) turns it into constraint rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

Vector3 = tuple[float, float, float]


class ModelWarning(UserWarning):
    """The file gives something valid that the model does not use (a URDF
    ``<safety_controller>`` or ``<calibration>``, a vendor's ``<dynamics>`` parameters): it is
    loaded without it, and this warning names the file, the line and the element
    (``ignore=("tag",)`` drops such an element knowingly, without the warning)."""


class LoopType(str, Enum):
    """What a loop joint lets its two frames do relative to each other.

    The successor's loop frame is the predecessor's loop frame moved by the loop joint's own
    motion, as a URDF child frame relative to its joint origin: POINT leaves the rotation
    free (a ball joint: the two origins coincide), REVOLUTE a rotation about ``axis``,
    PRISMATIC a translation along ``axis``, FIXED nothing (a weld).
    """

    POINT = "point"
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"
    FIXED = "fixed"


@dataclass(frozen=True)
class JointSpec:
    """One ``<joint>`` of the tree as written in the file (``independent``: None if absent)."""

    name: str
    type: str
    parent: str
    child: str
    independent: bool | None
    line: int = 0


@dataclass(frozen=True)
class LoopSpec:
    """One loop joint between a frame fixed in the predecessor link and one fixed in the
    successor link.

    ``*_xyz`` [m] and ``*_rpy`` [rad]: the loop frames in their link frames (URDF origin
    convention). ``axis``: unit vector in the predecessor's loop frame (unused for POINT and
    FIXED). ``element``: the tag it came from (``loop``, ``loop_constraint`` or
    ``drake:ball_constraint``), ``line``: its line in the file.
    """

    name: str
    type: LoopType
    predecessor_link: str
    predecessor_xyz: Vector3
    predecessor_rpy: Vector3
    successor_link: str
    successor_xyz: Vector3
    successor_rpy: Vector3
    axis: Vector3 = (1.0, 0.0, 0.0)
    element: str = "loop"
    line: int = 0

    # the older <loop_constraint> vocabulary (parent = predecessor, child = successor)
    @property
    def parent_link(self) -> str:
        return self.predecessor_link

    @property
    def parent_origin(self) -> Vector3:
        return self.predecessor_xyz

    @property
    def child_link(self) -> str:
        return self.successor_link

    @property
    def child_origin(self) -> Vector3:
        return self.successor_xyz


LoopConstraintSpec = LoopSpec  # the name of the record before the URDF+ <loop> syntax


@dataclass(frozen=True)
class CouplingSpec:
    """A URDF+ ``<coupling type="rolling">`` (a gear): with q_pred, q_succ the sums of the
    joint coordinates on the tree paths from the two links' nearest common ancestor down to
    the predecessor and the successor link, ``q_succ = ratio * q_pred`` (rotor = ratio x
    joint, the convention of the URDF+ reference parser). Neither link is an ancestor of the
    other (the reader refuses it: one side would have no joint, and the row would lock the
    other side at 0)."""

    name: str
    type: str
    predecessor_link: str
    successor_link: str
    ratio: float
    line: int = 0


@dataclass(frozen=True)
class InertiaIssue:
    """A link whose principal moments [kg m^2] violate the triangle inequality."""

    link: str
    moments: Vector3
    line: int

    def describe(self, path: str) -> str:
        m = ", ".join(f"{x:.6g}" for x in self.moments)
        return (f"{path}, line {self.line}: <link name=\"{self.link}\">: principal moments "
                f"({m}) kg m^2 violate the triangle inequality I1 + I2 >= I3: no rigid body "
                "has this inertia")


@dataclass(frozen=True)
class IgnoredElement:
    """An element the caller asked the reader to skip (``ignore=``), kept so it can be said."""

    tag: str
    name: str | None
    line: int


@dataclass(frozen=True)
class UrdfPlus:
    """The parsed file: the tree for Pinocchio and the URDF+ extras."""

    path: str
    robot_name: str
    tree_xml: str  # plain URDF for pin.buildModelFromXML (continuous -> unbounded revolute)
    links: tuple[str, ...]
    joints: tuple[JointSpec, ...]
    loops: tuple[LoopSpec, ...]
    transmission_joints: tuple[str, ...]  # joints driven by a <transmission>, file order
    couplings: tuple[CouplingSpec, ...] = ()
    inertia_issues: tuple[InertiaIssue, ...] = ()
    ignored: tuple[IgnoredElement, ...] = ()

    @property
    def independent_joints(self) -> tuple[str, ...]:
        """The joints flagged ``independent``, the default actuated set without transmissions.

        As in the URDF+ reference parser, a joint without the attribute counts as
        independent, but only in a file that flags at least one joint (a plain URDF says
        nothing); fixed joints never count.
        """
        if all(j.independent is None for j in self.joints):
            return ()
        return tuple(j.name for j in self.joints
                     if j.type != "fixed" and j.independent is not False)
