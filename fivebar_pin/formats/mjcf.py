"""Read an MJCF (MuJoCo XML) file: the tree through Pinocchio, the rest by our own XML pass.

The file is checked (:mod:`.mjcf_schema`: MuJoCo's schema, numbers, physics that is not
modelled) and read here, with line numbers (expat, :mod:`._xml`), as MuJoCo's compiler
reads it: ``<default>`` classes (the main one, named or not, nested classes, ``class`` and
``childclass``) resolved for every attribute of every joint, geom and site, including
``pos``, the orientation (the nearest of the element and its classes that gives one) and a
partly given ``size``; orientations in every form (``quat`` normalised, ``axisangle`` with
its axis normalised, ``xyaxes``, ``zaxis``, ``euler`` in ``<compiler eulerseq>`` order, upper
case about fixed axes, all in ``<compiler angle>`` units), ``fromto``; and every body's
inertia (:func:`_body_inertia`): an ``<inertial>``, or, with ``<compiler inertiafromgeom>``
true or auto without one, the sum of the body's geoms in ``<compiler inertiagrouprange>``
(default 0 5; visual geoms count, as in MuJoCo) with mass or density (default 1000 kg/m^3),
solid or ``shellinertia``, by MuJoCo's formulas for spheres, capsules, cylinders, ellipsoids
and boxes. What MuJoCo refuses is refused with the file, line, element and value:
principal moments that violate the triangle inequality, a body with joints and no mass or
inertia (unless a jointless child carries them), a plane in a moving body, ``pos`` with
``fromto``, a size <= 0, an ``<inertial>`` without ``pos`` or ``mass``.

Pinocchio (``pin.buildModelFromMJCF``) is handed only the result, written out
(:func:`_for_pinocchio`): bodies with ``pos`` and ``quat`` and an explicit ``<inertial pos
mass fullinertia>``, joints with a unit ``axis`` and ``pos`` and their ``ref`` folded into
the placements (:func:`_fold_refs`), sites with ``pos`` and ``quat``; no geom, no
``<default>``, no ``class``, so that none of its own reading of these (which dropped default
masses and joint positions, misread ``class="main"`` and non-unit ``axisangle`` axes, left
visual geoms out, and folded ``ref`` wrongly in a body with several joints) is used. It
reads only the first body under ``<worldbody>``: a file with several top-level bodies is
handed to it with those bodies wrapped in one jointless, massless body (welded to the
world), recorded in :attr:`MjcfSpec.wrapped`. The rest is read here:

=====================================  =====================================================
MJCF                                   becomes
=====================================  =====================================================
``<equality><connect body1 body2       a point loop (3 rows): the anchor, fixed in body1, and
anchor>``                              the point of body2 that coincides with it at qpos0
``<equality><weld body1 body2          a weld loop (6 rows), at ``relpose`` or, when its
relpose anchor>``                      quaternion is zero (the default), at qpos0
``<actuator><motor joint gear           an actuated joint; the actuation matrix column is
ctrlrange forcerange>``                ``gear``: joint torque = gear * motor command tau;
                                       ``ctrlrange`` and ``forcerange`` bound tau, a joint's
                                       ``actuatorfrcrange`` bounds gear * tau (the least of
                                       them is the joint's effortLimit, on tau); each must
                                       be symmetric about 0 (the NLP bounds abs(tau))
joint ``range`` / ``limited``          position limits (``compiler angle`` respected)
joint ``damping``                      a viscous generalized force -damping * v
joint ``stiffness``, ``springref``      a spring -stiffness * (q - springref), its energy
joint ``armature``                     rotor inertia on the mass matrix diagonal (Pinocchio)
joint ``frictionloss``                 ignored with a FrictionWarning (not modelled)
``<keyframe><key name qpos>``          a configuration to assemble from (quaternions of ball
                                       joints as ZYX angles, :mod:`.spherical`)
``<option gravity>``, ``<flag          :attr:`MjcfSpec.gravity` (MuJoCo's default
gravity="disable">``                   ``0 0 -9.81`` when absent)
ball joint                             three revolute joints (:mod:`.spherical`)
free joint                             refused, or welded with ``fixed_base`` (keyframe pose)
=====================================  =====================================================

Hinge coordinates are MuJoCo's ``qpos`` (Pinocchio folds a joint's ``ref`` into its
placement, so the body is as drawn at q = ref).

Never silent: anything that may describe a closure or a coupling and is not understood
(``<equality><joint>``, ``<equality><tendon>``, ``<equality><distance>``, ``<equality>
<flex>``, any other equality, a ``<tendon>``, a ``<connect>``/``<weld>`` between sites, an
inactive equality), an actuator other than a joint ``<motor>``, ``<include>``, ``<frame>``,
``<replicate>``, ``<attach>``, ``<composite>``, ``<flexcomp>``, ``<plugin>``, an unknown
element (also inside ``<default>``), a body whose inertia would come from mesh geoms (or a
geom fitted to a mesh), stops the load with a ModelError naming the file, line and element;
``ignore=("tag", "parent/tag", ...)`` drops elements knowingly (listed in
:attr:`MjcfSpec.ignored`). Meshes are never read.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from ..errors import ModelError
from ._xml import XmlDocument, parse_float, parse_vector3, parse_xml
from .inertial import violates_triangle
from .mjcf_schema import check_schema
from .spherical import quaternion_rotation
from .specs import IgnoredElement, Vector3

MUJOCO_GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2], <option gravity> when absent
JOINT_TYPES = ("hinge", "slide", "ball", "free")
QPOS_SIZE = {"hinge": 1, "slide": 1, "ball": 4, "free": 7}
WRAPPER_BODY = "fivebar_pin_worldbody"
_TOP = ("compiler", "option", "size", "visual", "statistic", "default", "extension", "custom",
        "asset", "worldbody", "contact", "equality", "tendon", "actuator", "sensor",
        "keyframe", "deformable")
_IN_BODY = ("body", "joint", "freejoint", "geom", "site", "camera", "light", "inertial")
_REFUSED_IN_BODY = ("frame", "replicate", "attach", "composite", "flexcomp", "plugin",
                    "include")
_ANGLE_ATTRS = ("range", "ref", "springref")
_MESH_GEOMS = ("mesh", "hfield", "sdf")


@dataclass(frozen=True)
class MjcfJoint:
    """One joint as the file means it (after ``<default>`` classes), SI units and radians."""

    name: str
    type: str  # hinge | slide | ball | free
    body: str
    line: int
    range: tuple[float, float] | None  # limits [rad or m], None: not limited
    damping: float = 0.0  # [N m s/rad or N s/m]
    stiffness: float = 0.0  # [N m/rad or N/m]
    springref: float = 0.0  # [rad or m]
    ref: float = 0.0  # [rad or m]
    armature: float = 0.0  # [kg m^2 or kg]
    frictionloss: float = 0.0  # [N m or N], Coulomb friction: ignored with a warning
    force_bound: float | None = None  # actuatorfrcrange: |joint torque| <= this [N m or N]
    pos: Vector3 = (0.0, 0.0, 0.0)  # [m], in the body frame
    axis: Vector3 = (0.0, 0.0, 1.0)  # unit, in the body frame

    @property
    def nq(self) -> int:
        return QPOS_SIZE[self.type]


@dataclass(frozen=True)
class MjcfEquality:
    """A ``<connect>`` (kind "connect") or ``<weld>`` ("weld"); body2 "world" when absent.

    ``anchor`` [m]: connect: in body1's frame; weld: in body2's frame. ``relpose``: a weld's
    pose of body2 in body1 (x y z qw qx qy qz), None: the pose at qpos0.
    """

    name: str
    kind: str
    body1: str
    body2: str
    anchor: Vector3
    relpose: tuple[float, ...] | None
    line: int


@dataclass(frozen=True)
class MjcfMotor:
    """A ``<motor joint gear ctrlrange forcerange>``: joint torque = gear * tau;
    ``bound``: abs(tau) <= bound [N m or N] from ``ctrlrange`` and ``forcerange`` (None: not
    limited)."""

    name: str
    joint: str
    gear: float
    bound: float | None
    line: int


@dataclass(frozen=True)
class MjcfKeyframe:
    name: str
    qpos: tuple[float, ...] | None  # None: qpos0
    line: int


@dataclass(frozen=True)
class MjcfSpec:
    """The parsed file.

    ``gravity`` [m/s^2] is what the file says (``<option gravity>``, zero when the gravity
    flag is disabled) or MuJoCo's default; ``gravity_source`` says which ("option",
    "flag", "mujoco-default"). Whoever builds the mechanism decides whether to use it.
    """

    path: str
    model_name: str
    pinocchio_xml: str  # the tree as handed to Pinocchio (_for_pinocchio: explicit values)
    bodies: tuple[str, ...]  # file order
    joints: tuple[MjcfJoint, ...]  # file order = qpos order
    equalities: tuple[MjcfEquality, ...]
    motors: tuple[MjcfMotor, ...]
    keyframes: tuple[MjcfKeyframe, ...]
    gravity: Vector3
    gravity_source: str
    wrapped: tuple[str, ...] = ()  # top-level bodies wrapped for Pinocchio (empty: one)
    ignored: tuple[IgnoredElement, ...] = ()
    loops: tuple = ()  # LoopSpec records, filled by the mechanism from build_mjcf_model
    couplings: tuple = ()

    @property
    def robot_name(self) -> str:
        return self.model_name

    @property
    def tree_xml(self) -> str:
        """Not a URDF: the MJCF text as handed to Pinocchio (bodies, joints, sites and
        inertias; no geoms: a viewer should read :attr:`path`)."""
        return self.pinocchio_xml

    @property
    def nq_mujoco(self) -> int:
        return sum(j.nq for j in self.joints)

    def keyframe(self, key: str | int) -> MjcfKeyframe:
        """The keyframe named ``key`` (or at index ``key``); ModelError listing them."""
        if isinstance(key, int) or (isinstance(key, str) and key.isdigit()
                                    and not any(k.name == key for k in self.keyframes)):
            index = int(key)
            if 0 <= index < len(self.keyframes):
                return self.keyframes[index]
        else:
            for k in self.keyframes:
                if k.name == key:
                    return k
        names = ", ".join(f"\"{k.name}\"" for k in self.keyframes) or "none"
        raise ModelError(f"{self.path}: no keyframe {key!r} (keyframes: {names})")


# ---------------------------------------------------------------------- defaults
class _Defaults:
    """``<default>`` classes: class -> (parent class, tag -> attributes)."""

    def __init__(self, doc: XmlDocument):
        self.classes: dict[str, tuple[str | None, dict[str, dict[str, str]]]] = {}
        for top in doc.root.findall("default"):
            self._read(doc, top, None)

    def _read(self, doc, elem: ET.Element, parent: str | None) -> None:
        name = elem.get("class", "main" if parent is None else None)
        if name is None:
            raise ModelError(f"{doc.where(elem)}: a nested <default> needs a class")
        if name in self.classes and not (name == "main" and parent is None):
            raise ModelError(f"{doc.where(elem, name)}: a second default class \"{name}\"")
        attrs = self.classes.get(name, (parent, {}))[1]
        self.classes[name] = (parent, attrs)
        for child in elem:
            if child.tag == "default":
                self._read(doc, child, name)
            else:
                attrs.setdefault(child.tag, {}).update(child.attrib)

    def chain(self, cls: str) -> list[str]:
        """``cls`` and its ancestors, nearest first (the last is "main")."""
        out: list[str] = []
        current: str | None = cls
        while current is not None and current not in out:  # a chain is at most every class
            out.append(current)
            current = self.classes.get(current, (None, {}))[0]
        return out

    def sources(self, cls: str, tags: tuple[str, ...]) -> list[dict[str, str]]:
        """The ``<default>`` attributes of ``tags`` along the chain of ``cls``, nearest
        first."""
        out = []
        for name in self.chain(cls):
            attrs = self.classes.get(name, (None, {}))[1]
            out += [attrs[tag] for tag in tags if tag in attrs]
        return out

    def get(self, cls: str, tags: tuple[str, ...], key: str) -> str | None:
        """The value of ``key`` for the first of ``tags`` set in ``cls`` or its ancestors."""
        for attrs in self.sources(cls, tags):
            if key in attrs:
                return attrs[key]
        return None


class _Reader:
    def __init__(self, doc: XmlDocument):
        self.doc = doc
        self.defaults = _Defaults(doc)
        compiler = {}
        for elem in doc.root.findall("compiler"):
            compiler.update(elem.attrib)
        angle = compiler.get("angle", "degree")
        if angle not in ("degree", "radian"):
            raise ModelError(f"{doc.path}: <compiler angle=\"{angle}\">: expected degree or "
                             "radian")
        self.degree = angle == "degree"
        self.autolimits = compiler.get("autolimits", "true") == "true"
        self.inertiafromgeom = compiler.get("inertiafromgeom", "auto")
        if self.inertiafromgeom not in ("true", "false", "auto"):
            raise ModelError(f"{doc.path}: <compiler inertiafromgeom=\"{self.inertiafromgeom}\">"
                             ": expected true, false or auto")
        self.eulerseq = compiler.get("eulerseq", "xyz")
        self.group_range = _group_range(doc, compiler.get("inertiagrouprange", "0 5"))

    # attribute of an element, through its class
    def cls(self, elem: ET.Element) -> str:
        if elem.get("class"):
            name = elem.get("class")
            if name not in self.defaults.classes:
                raise ModelError(f"{self.doc.where(elem)}: class=\"{name}\" is not a "
                                 "<default> class")
            return name
        node = self.doc.parent(elem)
        while node is not None:
            if node.tag == "body" and node.get("childclass"):
                name = node.get("childclass")
                if name not in self.defaults.classes:
                    raise ModelError(f"{self.doc.where(node)}: childclass=\"{name}\" is not a "
                                     "<default> class")
                return name
            node = self.doc.parent(node)
        return "main"

    def sources(self, elem: ET.Element, tags: tuple[str, ...] | None = None
                ) -> list[dict[str, str]]:
        """The attributes that set ``elem``'s values, nearest first: its own, then its class's
        and the class's ancestors' (``<default>`` elements of ``tags``, default its tag)."""
        return [dict(elem.attrib)] + self.defaults.sources(self.cls(elem), tags or (elem.tag,))

    def attr(self, elem: ET.Element, key: str, tags: tuple[str, ...] | None = None):
        if key in elem.attrib:
            return elem.get(key)
        return self.defaults.get(self.cls(elem), tags or (elem.tag,), key)

    def number(self, elem, key, default: float, tags=None, nonnegative=False) -> float:
        text = self.attr(elem, key, tags)
        if text is None:
            return default
        value = parse_float(text, self.doc.where(elem), key)
        if nonnegative and value < 0:
            raise ModelError(f"{self.doc.where(elem)}: {key}={text!r} must be >= 0")
        return value

    def pair(self, elem, key, tags=None) -> tuple[float, float] | None:
        text = self.attr(elem, key, tags)
        if text is None:
            return None
        parts = text.split()
        if len(parts) != 2:
            raise ModelError(f"{self.doc.where(elem)}: {key}={text!r} is not two numbers")
        lo, hi = (parse_float(p, self.doc.where(elem), key) for p in parts)
        if lo > hi:
            raise ModelError(f"{self.doc.where(elem)}: {key}={text!r}: lower > upper")
        return lo, hi

    def symmetric_bound(self, elem, key: str, limited_key: str, tags=None) -> float | None:
        """b of a ``key="-b b"`` range that ``limited_key`` turns on (None: not limited).
        The NLP bounds abs(tau): a range not symmetric about 0, or of width 0, is refused."""
        rng = self.pair(elem, key, tags)
        if not self.limited(elem, limited_key, rng is not None, tags):
            return None
        if rng is None:
            raise ModelError(f"{self.doc.where(elem)}: {limited_key}=\"true\" without a {key}")
        lo, hi = rng
        if lo != -hi or hi <= 0:
            raise ModelError(f"{self.doc.where(elem)}: {key}={self.attr(elem, key, tags)!r}: "
                             "only a range symmetric about 0 and wider than 0 (\"-b b\") can "
                             "be honoured (the planner bounds abs(tau))")
        return hi

    def limited(self, elem, key: str, range_given: bool, tags=None) -> bool:
        text = self.attr(elem, key, tags) or "auto"
        if text not in ("true", "false", "auto"):
            raise ModelError(f"{self.doc.where(elem)}: {key}={text!r}: expected true, false "
                             "or auto")
        if text == "auto":
            return range_given and self.autolimits
        return text == "true"


# ---------------------------------------------------------------------- refusals
def _refuse(doc: XmlDocument, elem: ET.Element, why: str) -> None:
    parent = doc.parent(elem)
    key = elem.tag if parent is None or parent is doc.root else f"{parent.tag}/{elem.tag}"
    raise ModelError(f"{doc.where(elem)}: {why} (pass ignore=(\"{key}\",) to drop it "
                     "knowingly)")


def _check_tree(doc: XmlDocument) -> None:
    for elem in doc.root.iter():
        if elem.tag == "include":
            _refuse(doc, elem, "<include> is not supported: merge the included file first")
    for elem in doc.root:
        if elem.tag not in _TOP:
            _refuse(doc, elem, f"<{elem.tag}> is not an MJCF element understood here")
        if elem.tag == "tendon" and len(elem):
            _refuse(doc, elem, "tendons couple joints (a closure or coupling that is not "
                    "modelled); loading without them would drop it")
        if elem.tag == "deformable" and len(elem):
            _refuse(doc, elem, "deformable bodies (flex, skin) are not modelled")
    for body in doc.root.iter("worldbody"):
        for elem in body.iter():
            if elem is body:
                continue
            parent = doc.parent(elem)
            if parent is not None and parent.tag in ("body", "worldbody") and \
                    elem.tag not in _IN_BODY:
                why = ("is not supported" if elem.tag in _REFUSED_IN_BODY
                       else "is not understood inside a body")
                _refuse(doc, elem, f"<{elem.tag}> {why}: it may place bodies or joints "
                        "that would be missed")


def _drop_ignored(doc: XmlDocument, ignore: Iterable[str]) -> tuple[IgnoredElement, ...]:
    keys = set(ignore)
    if not keys:
        return ()
    dropped = []
    for elem in doc.root.iter():
        parent = doc.parent(elem)
        if elem is doc.root or parent is None:
            continue
        if elem.tag in keys or f"{parent.tag}/{elem.tag}" in keys:
            dropped.append(elem)
    matched = {e.tag for e in dropped} | {f"{doc.parent(e).tag}/{e.tag}" for e in dropped}
    unmatched = sorted(keys - matched)
    if unmatched:
        raise ModelError(f"{doc.path}: ignore={tuple(unmatched)!r}: no such element in the file "
                         "(nothing to drop; a misspelt tag would drop nothing)")
    out = []
    for elem in dropped:
        doc.detach(elem)
        out.append(IgnoredElement(elem.tag, elem.get("name"), doc.line(elem)))
    return tuple(out)


# ---------------------------------------------------------------------- pieces
def _body_name(doc: XmlDocument, body: ET.Element, index: int) -> str:
    return body.get("name") or f"body{index}"


def _bodies_and_joints(reader: _Reader) -> tuple[list[str], list[MjcfJoint]]:
    doc = reader.doc
    bodies: list[str] = []
    joints: list[MjcfJoint] = []
    seen: dict[str, int] = {}
    worldbodies = doc.root.findall("worldbody")
    for world in worldbodies:
        for body in world.iter("body"):
            name = _body_name(doc, body, len(bodies) + 1)
            if name in bodies or name == "world":
                raise ModelError(f"{doc.where(body, name)}: a second body named \"{name}\"")
            body.set("name", name)
            bodies.append(name)
            count = 0
            for elem in body:
                if elem.tag not in ("joint", "freejoint"):
                    continue
                count += 1
                joint = _read_joint(reader, elem, name, count)
                if joint.name in seen:
                    raise ModelError(f"{doc.where(elem, joint.name)}: a second joint named "
                                     f"\"{joint.name}\" (the first is on line {seen[joint.name]})")
                seen[joint.name] = joint.line
                elem.set("name", joint.name)  # Pinocchio and we agree on every name
                joints.append(joint)
            if any(j.type in ("free", "ball") for j in joints[len(joints) - count:]) \
                    and count > 1:
                raise ModelError(f"{doc.where(body, name)}: a ball or free joint together with "
                                 "other joints in one body is not supported")
    return bodies, joints


# ---------------------------------------------------------------------- frames, inertias
# MuJoCo's compiler (user_objects.cc) computed here, so that Pinocchio is handed every body's
# pose as a quaternion and its inertia as an explicit <inertial> (and no geom, no class).
MJ_MINVAL = 1e-15  # MuJoCo's mjMINVAL: least mass [kg] and principal moment [kg m^2] of a
#                    moving body
MJ_EPS = 1e-14  # MuJoCo's mjEPS: least geom mass [kg] counted, least geom volume [m^3]
DEFAULT_DENSITY = 1000.0  # [kg/m^3] a geom's density when none is given (MuJoCo's)
_ORIENTATIONS = ("quat", "axisangle", "xyaxes", "zaxis", "euler")
_SIZE_COUNT = {"sphere": 1, "capsule": 2, "cylinder": 2, "ellipsoid": 3, "box": 3, "plane": 3}
_FROMTO_TYPES = ("capsule", "cylinder", "ellipsoid", "box")
_GEOM_TYPES = ("plane", "hfield", "sphere", "capsule", "ellipsoid", "cylinder", "box", "mesh",
               "sdf")


@dataclass(frozen=True)
class BodyInertia:
    """A body's mass [kg], centre of mass [m] and inertia about it [kg m^2], in the body
    frame, as MuJoCo compiles them (``source``: "inertial", "geoms" or "none")."""

    mass: float
    com: Vector3
    inertia: tuple[tuple[float, float, float], ...]  # 3x3
    source: str

    @property
    def moments(self) -> np.ndarray:
        return np.linalg.eigvalsh(np.array(self.inertia, float))


def _group_range(doc: XmlDocument, text: str) -> tuple[int, int]:
    parts = text.split()
    if len(parts) != 2 or not all(p.lstrip("+-").isdigit() and p.isascii() for p in parts):
        compiler = [c for c in doc.root.findall("compiler") if c.get("inertiagrouprange")]
        where = doc.where(compiler[-1]) if compiler else doc.path
        raise ModelError(f"{where}: inertiagrouprange={text!r} is not two integers")
    return int(parts[0]), int(parts[1])


def _first(sources: list[dict[str, str]], key: str) -> str | None:
    for attrs in sources:
        if key in attrs:
            return attrs[key]
    return None


def _numbers(where: str, key: str, text: str, count: int) -> np.ndarray:
    parts = text.split()
    if len(parts) != count:
        raise ModelError(f"{where}: {key}={text!r} is not {count} numbers")
    return np.array([parse_float(p, where, key) for p in parts])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _z2quat(vec: np.ndarray) -> np.ndarray:
    """MuJoCo's mjuu_z2quat: the least rotation taking z to the unit vector ``vec``."""
    axis = np.cross([0.0, 0.0, 1.0], vec)
    s = float(np.linalg.norm(axis))
    axis = np.array([1.0, 0.0, 0.0]) if s < 1e-10 else axis / s
    angle = math.atan2(s, vec[2])
    return np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]


def _frame2quat(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """MuJoCo's mjuu_frame2quat: the quaternion of the frame with axes x, y, z."""
    m = (x, y, z)  # m[column][row]
    if m[0][0] + m[1][1] + m[2][2] > 0:
        w = 0.5 * math.sqrt(1 + m[0][0] + m[1][1] + m[2][2])
        q = [w, 0.25 * (m[1][2] - m[2][1]) / w, 0.25 * (m[2][0] - m[0][2]) / w,
             0.25 * (m[0][1] - m[1][0]) / w]
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        a = 0.5 * math.sqrt(1 + m[0][0] - m[1][1] - m[2][2])
        q = [0.25 * (m[1][2] - m[2][1]) / a, a, 0.25 * (m[1][0] + m[0][1]) / a,
             0.25 * (m[2][0] + m[0][2]) / a]
    elif m[1][1] > m[2][2]:
        a = 0.5 * math.sqrt(1 - m[0][0] + m[1][1] - m[2][2])
        q = [0.25 * (m[2][0] - m[0][2]) / a, 0.25 * (m[1][0] + m[0][1]) / a, a,
             0.25 * (m[2][1] + m[1][2]) / a]
    else:
        a = 0.5 * math.sqrt(1 - m[0][0] - m[1][1] + m[2][2])
        q = [0.25 * (m[0][1] - m[1][0]) / a, 0.25 * (m[2][0] + m[0][2]) / a,
             0.25 * (m[2][1] + m[1][2]) / a, a]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _orientation_quat(reader: _Reader, where: str, key: str, text: str) -> np.ndarray:
    """One orientation attribute as MuJoCo's ResolveOrientation reads it: axes normalised,
    angles in ``<compiler angle>`` units, Euler angles in ``<compiler eulerseq>`` order."""
    to_rad = math.pi / 180.0 if reader.degree else 1.0
    if key == "quat":
        q = _numbers(where, key, text, 4)
        if not np.linalg.norm(q) > 0:
            raise ModelError(f"{where}: quat={text!r} is not a direction")
        return q / np.linalg.norm(q)
    if key == "axisangle":
        v = _numbers(where, key, text, 4)
        norm = float(np.linalg.norm(v[:3]))
        if norm < MJ_EPS:
            raise ModelError(f"{where}: axisangle={text!r}: the axis is too small")
        half = v[3] * to_rad / 2
        return np.r_[math.cos(half), math.sin(half) * v[:3] / norm]
    if key == "xyaxes":
        v = _numbers(where, key, text, 6)
        x, y = v[:3], v[3:]
        if np.linalg.norm(x) < MJ_EPS:
            raise ModelError(f"{where}: xyaxes={text!r}: the x axis is too small")
        x = x / np.linalg.norm(x)
        y = y - x * float(x @ y)
        if np.linalg.norm(y) < MJ_EPS:
            raise ModelError(f"{where}: xyaxes={text!r}: the two axes are parallel")
        y = y / np.linalg.norm(y)
        z = np.cross(x, y)
        return _frame2quat(x, y, z / np.linalg.norm(z))
    if key == "zaxis":
        v = _numbers(where, key, text, 3)
        if np.linalg.norm(v) < MJ_EPS:
            raise ModelError(f"{where}: zaxis={text!r} is not a direction")
        return _z2quat(v / np.linalg.norm(v))
    angles = _numbers(where, key, text, 3) * to_rad  # euler
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for angle, axis in zip(angles, reader.eulerseq, strict=True):
        rot = np.zeros(4)
        rot[0], rot[1 + "xyz".index(axis.lower())] = math.cos(angle / 2), math.sin(angle / 2)
        q = _quat_mul(q, rot) if axis.islower() else _quat_mul(rot, q)  # moving / fixed axes
    return q / np.linalg.norm(q)


def _frame(reader: _Reader, elem: ET.Element, sources: list[dict[str, str]]
           ) -> tuple[np.ndarray, np.ndarray]:
    """(pos [m], quat) of ``elem`` in its parent's frame; the orientation is the nearest of
    ``sources`` (the element, then its classes) that gives one, as in MuJoCo."""
    where = reader.doc.where(elem)
    pos_text = _first(sources, "pos")
    pos = np.zeros(3) if pos_text is None else _numbers(where, "pos", pos_text, 3)
    for attrs in sources:
        given = [k for k in _ORIENTATIONS if k in attrs]
        if len(given) > 1:
            raise ModelError(f"{where}: {given[0]}= and {given[1]}= both give the orientation "
                             "(MuJoCo refuses more than one)")
        if given:
            return pos, _orientation_quat(reader, where, given[0], attrs[given[0]])
    return pos, np.array([1.0, 0.0, 0.0, 0.0])


def _geom_kind(reader: _Reader, geom: ET.Element) -> str:
    kind = reader.attr(geom, "type") or ("mesh" if reader.attr(geom, "mesh") else "sphere")
    if kind not in _GEOM_TYPES:
        raise ModelError(f"{reader.doc.where(geom)}: type={kind!r} is not a MuJoCo geom type "
                         f"({', '.join(_GEOM_TYPES)})")
    return kind


def _geom_frame(reader: _Reader, geom: ET.Element, kind: str, sources, tag="geom"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(size, pos, quat) of a geom or site as MuJoCo compiles them: ``size`` entries a class
    sets and the element does not are the class's; ``fromto`` sets the position, the
    orientation (z from the second point to the first) and the length."""
    where = reader.doc.where(geom)
    size = np.zeros(3)
    for attrs in reversed(sources):  # the farthest class first: later ones overwrite
        if "size" in attrs:
            values = [parse_float(p, where, "size") for p in attrs["size"].split()]
            size[:len(values[:3])] = values[:3]
    pos, quat = _frame(reader, geom, sources)
    fromto_text = _first(sources, "fromto")
    if fromto_text is None:
        return size, pos, quat
    if kind not in _FROMTO_TYPES:
        raise ModelError(f"{where}: fromto={fromto_text!r} with type=\"{kind}\": fromto needs a "
                         f"capsule, cylinder, box or ellipsoid (MuJoCo refuses it too)")
    if np.any(pos != 0):
        raise ModelError(f"{where}: pos={_first(sources, 'pos')!r} and fromto={fromto_text!r} "
                         f"are both given (MuJoCo refuses both pos and fromto in a {tag})")
    ends = _numbers(where, "fromto", fromto_text, 6)
    vec = ends[:3] - ends[3:]
    half = float(np.linalg.norm(vec)) / 2
    if half < MJ_EPS:
        raise ModelError(f"{where}: fromto={fromto_text!r}: the two points coincide")
    size[1] = half
    if kind in ("ellipsoid", "box"):
        size[2], size[1] = half, size[0]
    return size, (ends[:3] + ends[3:]) / 2, _z2quat(vec / (2 * half))


def _geom_volume(kind: str, size: np.ndarray, shell: bool) -> float:
    """MuJoCo's mjCGeom::GetVolume [m^3] (shell: the surface area [m^2])."""
    r, h = size[0], 2 * size[1]
    if kind == "sphere":
        return 4 * math.pi * r * r if shell else 4 * math.pi * r ** 3 / 3
    if kind == "capsule":
        return (4 * math.pi * r * r + 2 * math.pi * r * h) if shell else \
            math.pi * (r * r * h + 4 * r ** 3 / 3)
    if kind == "cylinder":
        return (2 * math.pi * r * r + 2 * math.pi * r * h) if shell else math.pi * r * r * h
    if kind == "ellipsoid":
        if shell:  # Thomsen's approximation, as MuJoCo
            p = 1.6075
            a, b, c = size
            return 4 * math.pi * (((a * b) ** p + (b * c) ** p + (c * a) ** p) / 3) ** (1 / p)
        return 4 * math.pi * float(np.prod(size)) / 3
    if kind == "box":
        a, b, c = size
        return 8 * (a * b + b * c + c * a) if shell else 8 * a * b * c
    return 0.0  # plane


def _geom_moments(kind: str, size: np.ndarray, mass: float, shell: bool) -> np.ndarray:
    """MuJoCo's mjCGeom::SetInertia: the principal moments [kg m^2] in the geom frame."""
    s0, s1, s2 = size * size
    if kind == "sphere":
        return np.full(3, (2 / 3 if shell else 2 / 5) * mass * s0)
    if kind == "capsule":
        r, hh = size[0], size[1]
        h = 2 * hh
        if shell:
            a_sphere, a_cyl = 4 * math.pi * r * r, 2 * math.pi * r * h
            m_sphere = mass * a_sphere / (a_sphere + a_cyl)
            m_cyl = mass - m_sphere
            ixx = m_cyl * (6 * r * r + h * h) / 12
            izz = m_cyl * r * r
            i_sphere = 2 * m_sphere * r * r / 3
            hs_com, hs_pos = r / 2, hh + r / 2
            ixx += i_sphere + m_sphere * (hs_pos * hs_pos - hs_com * hs_com)
            return np.array([ixx, ixx, izz + i_sphere])
        m_sphere = mass * 4 * r / (4 * r + 3 * h)
        m_cyl = mass - m_sphere
        ixx = m_cyl * (3 * r * r + h * h) / 12
        izz = m_cyl * r * r / 2
        i_sphere = 2 * m_sphere * r * r / 5
        ixx += i_sphere + m_sphere * h * (3 * r + 2 * h) / 8
        return np.array([ixx, ixx, izz + i_sphere])
    if kind == "cylinder":
        r, hh = size[0], size[1]
        h = 2 * hh
        if shell:
            a_disk, a_cyl = math.pi * r * r, 2 * math.pi * r * h
            m_disk = mass * a_disk / (2 * a_disk + a_cyl)
            m_cyl = mass - 2 * m_disk
            ixx = m_cyl * (6 * r * r + h * h) / 12 + 2 * (m_disk * r * r / 4 + m_disk * hh * hh)
            return np.array([ixx, ixx, m_cyl * r * r + 2 * m_disk * r * r / 2])
        ixx = mass * (3 * r * r + h * h) / 12
        return np.array([ixx, ixx, mass * r * r / 2])
    if kind == "ellipsoid":
        if shell:  # the difference of two solids, as MuJoCo
            eps = 1e-6
            a, b, c = size
            ae, be, ce = a + eps, b + eps, c + eps
            va, vb = 4 * math.pi * a * b * c / 3, 4 * math.pi * ae * be * ce / 3
            density = mass / (vb - va)
            ma, mb = va * density, vb * density
            return np.array([mb * (be * be + ce * ce) / 5 - ma * (s1 + s2) / 5,
                             mb * (ae * ae + ce * ce) / 5 - ma * (s0 + s2) / 5,
                             mb * (ae * ae + be * be) / 5 - ma * (s0 + s1) / 5])
        return mass * np.array([s1 + s2, s0 + s2, s0 + s1]) / 5
    if kind == "box":
        if shell:
            lx, ly, lz = 2 * size
            a0, a1, a2 = lx * ly, ly * lz, lz * lx
            total = 2 * (a0 + a1 + a2)
            m0, m1, m2 = mass * a0 / total, mass * a1 / total, mass * a2 / total
            ix = (m0 * ly * ly + m1 * (ly * ly + lz * lz) + m2 * lz * lz) / 12
            iy = (m0 * lx * lx + m1 * lz * lz + m2 * (lx * lx + lz * lz)) / 12
            iz = (m0 * (lx * lx + ly * ly) + m1 * ly * ly + m2 * lx * lx) / 12
            return 2 * np.array([m0 * s2 + m2 * s1 + ix, m0 * s2 + m1 * s0 + iy,
                                 m1 * s0 + m2 * s1 + iz])
        return mass * np.array([s1 + s2, s0 + s2, s0 + s1]) / 3
    return np.zeros(3)  # plane


def _geom_inertia(reader: _Reader, geom: ET.Element, counted: bool
                  ) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], pos [m], inertia about its centre [kg m^2] in the body frame) of a geom, as
    MuJoCo's compiler makes them; every geom is checked as MuJoCo checks it, ``counted`` ones
    (their mass enters the body's) must be computable here."""
    doc = reader.doc
    where = doc.where(geom)
    kind = _geom_kind(reader, geom)
    sources = reader.sources(geom)
    shell_text = _first(sources, "shellinertia") or "false"
    if shell_text not in ("true", "false"):
        raise ModelError(f"{where}: shellinertia={shell_text!r}: expected true or false")
    shell = shell_text == "true"
    mass_text = _first(sources, "mass")
    density_text = _first(sources, "density")
    mass = None if mass_text is None else parse_float(mass_text, where, "mass")
    density = DEFAULT_DENSITY if density_text is None else parse_float(density_text, where,
                                                                       "density")
    massless = mass == 0.0 or (mass is None and density == 0.0)
    if kind in _MESH_GEOMS or reader.attr(geom, "mesh"):
        if counted and not massless:
            body = doc.parent(geom)
            what = f"{kind} geom" + ("" if kind in _MESH_GEOMS else " fitted to a mesh")
            raise ModelError(f"{where}: the inertia of body \"{body.get('name')}\" would come "
                             f"from this {what}, and meshes are not read: give the body an "
                             "<inertial> (or the geom mass=\"0\", or a group outside <compiler "
                             "inertiagrouprange>)")
        return 0.0, np.zeros(3), np.zeros((3, 3))
    size, pos, quat = _geom_frame(reader, geom, kind, sources)
    count = _SIZE_COUNT[kind]
    text = _first(sources, "size")
    given = "no size" if text is None else f"size={text!r}"
    if kind == "plane" and not size[2] > 0:
        raise ModelError(f"{where}: {given}: a plane's third size must be > 0 (MuJoCo refuses "
                         "it)")
    if kind != "plane" and not np.all(size[:count] > 0):
        raise ModelError(f"{where}: {given}: a {kind} needs {count} size"
                         f"{'s' if count > 1 else ''} > 0 (MuJoCo refuses it)")
    if not counted or massless:
        return 0.0, pos, np.zeros((3, 3))
    volume = _geom_volume(kind, size, shell)
    if mass is not None:
        if volume <= MJ_EPS:  # MuJoCo keeps no mass for a geom this small
            return 0.0, pos, np.zeros((3, 3))
    else:
        mass = density * volume
    rot = quaternion_rotation(*quat)
    return mass, pos, rot @ np.diag(_geom_moments(kind, size, mass, shell)) @ rot.T


def _explicit_inertial(reader: _Reader, inertial: ET.Element
                       ) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, centre of mass, inertia in the body frame) of an ``<inertial>``."""
    where = reader.doc.where(inertial)
    for key in ("pos", "mass"):
        if inertial.get(key) is None:
            raise ModelError(f"{where}: needs {key}= (MuJoCo requires it)")
    if inertial.get("fullinertia") is not None:
        if inertial.get("diaginertia") is not None:
            raise ModelError(f"{where}: diaginertia= and fullinertia= are both given (MuJoCo "
                             "refuses it)")
        given = [k for k in _ORIENTATIONS if k in inertial.attrib]
        if given:
            raise ModelError(f"{where}: fullinertia= with {given[0]}=: MuJoCo refuses an "
                             "orientation with a full inertia")
        ixx, iyy, izz, ixy, ixz, iyz = _numbers(where, "fullinertia",
                                                inertial.get("fullinertia"), 6)
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        pos = _numbers(where, "pos", inertial.get("pos"), 3)
    else:
        pos, quat = _frame(reader, inertial, [dict(inertial.attrib)])
        text = inertial.get("diaginertia")
        diag = np.zeros(3) if text is None else _numbers(where, "diaginertia", text, 3)
        rot = quaternion_rotation(*quat)
        inertia = rot @ np.diag(diag) @ rot.T
    return parse_float(inertial.get("mass"), where, "mass"), pos, inertia


def _body_inertia(reader: _Reader, body: ET.Element) -> tuple[BodyInertia, ET.Element]:
    """The body's inertia as MuJoCo compiles it (``<compiler inertiafromgeom
    inertiagrouprange>``: geoms in the group range count, visual ones too; an explicit
    ``<inertial>`` wins unless inertiafromgeom="true"), and the element it comes from."""
    doc = reader.doc
    inertials = body.findall("inertial")
    if len(inertials) > 1:
        raise ModelError(f"{doc.where(inertials[1])}: a second <inertial> in body "
                         f"\"{body.get('name')}\" (MuJoCo refuses it)")
    explicit = inertials[0] if inertials else None
    from_geoms = reader.inertiafromgeom == "true" or (reader.inertiafromgeom == "auto"
                                                      and explicit is None)
    lo, hi = reader.group_range
    parts = []
    for geom in body.findall("geom"):
        group_text = reader.attr(geom, "group") or "0"
        group = int(parse_float(group_text, doc.where(geom), "group"))
        counted = (explicit is None or reader.inertiafromgeom == "true") and lo <= group <= hi
        mass, pos, inertia = _geom_inertia(reader, geom, counted and from_geoms)
        if mass > MJ_EPS:
            parts.append((mass, pos, inertia))
    if from_geoms and parts:
        total = sum(m for m, _, _ in parts)
        com = sum(m * p for m, p, _ in parts) / total
        inertia = np.zeros((3, 3))
        for m, p, i in parts:
            d = p - com
            inertia += i + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return BodyInertia(float(total), tuple(float(x) for x in com),
                           tuple(tuple(float(x) for x in row) for row in inertia),
                           "geoms"), body
    if explicit is not None:
        mass, com, inertia = _explicit_inertial(reader, explicit)
        return BodyInertia(mass, tuple(float(x) for x in com),
                           tuple(tuple(float(x) for x in row) for row in inertia),
                           "inertial"), explicit
    return BodyInertia(0.0, (0.0, 0.0, 0.0), ((0.0,) * 3,) * 3, "none"), body


def _moving(body: ET.Element) -> bool:
    return any(e.tag in ("joint", "freejoint") for e in body)


def _inertias(reader: _Reader) -> dict[str, BodyInertia]:
    """Every body's inertia (:func:`_body_inertia`) checked as MuJoCo checks it: the
    principal moments obey the triangle inequality, a body with joints has mass and inertia
    (itself or a jointless child), a plane geom sits only in a body welded to the world."""
    doc = reader.doc
    out: dict[str, BodyInertia] = {}
    origin: dict[str, ET.Element] = {}
    for world in doc.root.findall("worldbody"):
        for geom in world.findall("geom"):
            _geom_inertia(reader, geom, counted=False)  # checked as MuJoCo does
        for body in world.iter("body"):
            name = body.get("name")
            out[name], origin[name] = _body_inertia(reader, body)
            moments = out[name].moments
            if violates_triangle(moments):
                elem = origin[name]
                value = next((f" {k}={elem.get(k)!r}" for k in ("diaginertia", "fullinertia")
                              if elem.get(k) is not None), "")
                raise ModelError(
                    f"{doc.where(elem)}:{value} principal moments "
                    f"({', '.join(f'{m:.6g}' for m in moments)}) kg m^2 of body \"{name}\" "
                    "violate the triangle inequality I1 + I2 >= I3: no rigid body has this "
                    "inertia (MuJoCo refuses it: \"inertia must satisfy A + B >= C\")")
    for world in doc.root.findall("worldbody"):
        for body in world.iter("body"):
            moving = _moving(body) or any(_moving(a) for a in _ancestors(doc, body))
            for geom in body.findall("geom"):
                if moving and _geom_kind(reader, geom) == "plane":
                    raise ModelError(f"{doc.where(geom)}: type=\"plane\" in the moving body "
                                     f"\"{body.get('name')}\": MuJoCo allows a plane only in "
                                     "a body welded to the world")
            if _moving(body) and not _has_mass(body, out):
                b = out[body.get("name")]
                raise ModelError(
                    f"{doc.where(origin[body.get('name')])}: body \"{body.get('name')}\" has "
                    f"joints but mass {b.mass:.6g} kg and principal moments "
                    f"({', '.join(f'{m:.6g}' for m in b.moments)}) kg m^2: MuJoCo refuses it "
                    f"(mass and inertia of moving bodies must be at least {MJ_MINVAL:g}); give "
                    "it an <inertial> or geoms with mass, or weld a jointless body with mass "
                    "to it")
    return out


def _ancestors(doc: XmlDocument, body: ET.Element) -> list[ET.Element]:
    out = []
    node = doc.parent(body)
    while node is not None and node.tag == "body":
        out.append(node)
        node = doc.parent(node)
    return out


def _has_mass(body: ET.Element, inertias: dict[str, BodyInertia]) -> bool:
    """MuJoCo's CheckBodyMassInertia: the body's mass and principal moments are at least
    mjMINVAL, or those of a jointless child (recursively) are."""
    b = inertias[body.get("name")]
    if b.mass >= MJ_MINVAL and np.all(b.moments >= MJ_MINVAL):
        return True
    return any(_has_mass(child, inertias) for child in body.findall("body")
               if not _moving(child))


def _read_joint(reader: _Reader, elem: ET.Element, body: str, count: int) -> MjcfJoint:
    doc = reader.doc
    where = doc.where(elem)
    if elem.tag == "freejoint":
        name = elem.get("name") or f"{body}_free"
        return MjcfJoint(name, "free", body, doc.line(elem), None)
    kind = reader.attr(elem, "type") or "hinge"
    if kind not in JOINT_TYPES:
        raise ModelError(f"{where}: type=\"{kind}\" is not a MuJoCo joint type "
                         f"({', '.join(JOINT_TYPES)})")
    name = elem.get("name") or (f"{body}_joint" if count == 1 else f"{body}_joint{count}")
    springdamper = reader.attr(elem, "springdamper")
    if springdamper is not None and any(float(x) != 0 for x in springdamper.split()
                                        if _is_number(x)):
        raise ModelError(f"{where}: springdamper={springdamper!r} is not supported: give "
                         "stiffness and damping")
    scale = math.pi / 180.0 if (reader.degree and kind in ("hinge", "ball")) else 1.0
    rng = reader.pair(elem, "range")
    limited = reader.limited(elem, "limited", rng is not None)
    if limited and rng is None:
        raise ModelError(f"{where}: limited=\"true\" without a range")
    stiffness = reader.number(elem, "stiffness", 0.0, nonnegative=True)
    if kind == "ball" and stiffness != 0.0:
        raise ModelError(f"{where}: a ball joint's stiffness is not supported (its three "
                         "angles are a chart, see fivebar_pin.formats.spherical)")
    if kind == "ball" and limited and rng is not None and rng[0] != 0.0:
        raise ModelError(f"{where}: a ball joint's range must be \"0 max\"")
    return MjcfJoint(
        name=name, type=kind, body=body, line=doc.line(elem),
        range=(rng[0] * scale, rng[1] * scale) if limited and rng else None,
        damping=reader.number(elem, "damping", 0.0, nonnegative=True),
        stiffness=stiffness,
        springref=reader.number(elem, "springref", 0.0) * scale,
        ref=reader.number(elem, "ref", 0.0) * scale,
        armature=reader.number(elem, "armature", 0.0, nonnegative=True),
        frictionloss=reader.number(elem, "frictionloss", 0.0, nonnegative=True),
        force_bound=reader.symmetric_bound(elem, "actuatorfrcrange", "actuatorfrclimited"),
        pos=_vector(reader, elem, "pos", 3, (0.0, 0.0, 0.0)),
        axis=_unit(reader, elem, "axis", (0.0, 0.0, 1.0)))


def _unit(reader: _Reader, elem, key: str, default) -> Vector3:
    """A direction normalised as MuJoCo does (a zero one is refused by the schema check)."""
    v = np.array(_vector(reader, elem, key, 3, default), float)
    norm = float(np.linalg.norm(v))
    if norm < MJ_EPS:
        raise ModelError(f"{reader.doc.where(elem)}: {key}={reader.attr(elem, key)!r} is not a "
                         "direction")
    return tuple(float(x) for x in v / norm)  # type: ignore[return-value]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _vector(reader: _Reader, elem, key: str, size: int, default) -> tuple[float, ...]:
    text = reader.attr(elem, key)
    if text is None:
        return default
    return tuple(float(v) for v in _numbers(reader.doc.where(elem), key, text, size))


def _equalities(reader: _Reader, bodies: list[str]) -> list[MjcfEquality]:
    doc = reader.doc
    out: list[MjcfEquality] = []
    names: dict[str, int] = {}
    for block in doc.root.findall("equality"):
        for elem in block:
            where = doc.where(elem)
            if elem.tag not in ("connect", "weld"):
                _refuse(doc, elem, f"<equality><{elem.tag}> is not understood: it couples "
                        "joints, tendons or points in a way that is not modelled, and loading "
                        "without it would drop a closure")
            if (reader.attr(elem, "active") or "true") != "true":
                _refuse(doc, elem, "an inactive equality (active=\"false\") is not modelled")
            if elem.get("site1") or elem.get("site2"):
                _refuse(doc, elem, f"a <{elem.tag}> between sites is not supported (give "
                        "body1, body2 and anchor)")
            body1, body2 = elem.get("body1"), elem.get("body2") or "world"
            if not body1:
                raise ModelError(f"{where}: needs body1")
            for b in (body1, body2):
                if b != "world" and b not in bodies:
                    raise ModelError(f"{where}: names an unknown body \"{b}\"")
            if body1 == body2:
                raise ModelError(f"{where}: body1 and body2 are the same body \"{body1}\"")
            name = elem.get("name") or f"{elem.tag}{len(out) + 1}"
            if name in names:
                raise ModelError(f"{where}: a second equality named \"{name}\"")
            names[name] = doc.line(elem)
            if elem.tag == "connect":
                if reader.attr(elem, "anchor") is None:
                    raise ModelError(f"{where}: needs anchor=\"x y z\" (in body1's frame)")
                anchor = parse_vector3(reader.attr(elem, "anchor"), where, "anchor")
                out.append(MjcfEquality(name, "connect", body1, body2, anchor, None,
                                        doc.line(elem)))
            else:
                anchor = parse_vector3(reader.attr(elem, "anchor"), where, "anchor")
                rel = _vector(reader, elem, "relpose", 7, (0.0, 1.0, 0, 0, 0, 0, 0))
                relpose = None if all(v == 0.0 for v in rel[3:]) else rel
                out.append(MjcfEquality(name, "weld", body1, body2, anchor, relpose,
                                        doc.line(elem)))
    return out


_OTHER_ACTUATORS = ("general", "position", "velocity", "intvelocity", "damper", "cylinder",
                    "muscle", "adhesion", "plugin")


def _motors(reader: _Reader, joints: list[MjcfJoint]) -> list[MjcfMotor]:
    doc = reader.doc
    by_name = {j.name: j for j in joints}
    out: list[MjcfMotor] = []
    for block in doc.root.findall("actuator"):
        for elem in block:
            where = doc.where(elem)
            if elem.tag != "motor":
                kind = "a servo with its own gains" if elem.tag in _OTHER_ACTUATORS[:4] \
                    else "an actuator"
                _refuse(doc, elem, f"<{elem.tag}> ({kind}) is not modelled: only <motor> "
                        "(a torque source) is read")
            target = elem.get("joint") or elem.get("jointinparent")
            if not target:
                _refuse(doc, elem, "a <motor> without joint= (tendon, site or body "
                        "transmission) is not modelled")
            if target not in by_name:
                raise ModelError(f"{where}: joint=\"{target}\" names an unknown joint")
            if by_name[target].type not in ("hinge", "slide"):
                raise ModelError(f"{where}: a motor on the {by_name[target].type} joint "
                                 f"\"{target}\" is not supported (hinge or slide only)")
            text = reader.attr(elem, "gear", ("motor", "general")) or "1"
            parts = text.split()
            if any(parse_float(p, where, "gear") != 0.0 for p in parts[1:]):
                raise ModelError(f"{where}: gear={text!r}: only the first entry may be nonzero "
                                 "for a joint transmission")
            gear = parse_float(parts[0], where, "gear")
            if gear == 0.0:
                raise ModelError(f"{where}: gear=0 transmits nothing")
            bounds = [b for b in (
                reader.symmetric_bound(elem, "ctrlrange", "ctrllimited", ("motor", "general")),
                reader.symmetric_bound(elem, "forcerange", "forcelimited", ("motor", "general")))
                if b is not None]
            name = elem.get("name") or target
            if any(m.joint == target for m in out):
                raise ModelError(f"{where}: a second motor on joint \"{target}\"")
            out.append(MjcfMotor(name, target, gear, min(bounds) if bounds else None,
                                 doc.line(elem)))
    return out


def _keyframes(reader: _Reader, nq: int) -> list[MjcfKeyframe]:
    doc = reader.doc
    out = []
    for block in doc.root.findall("keyframe"):
        for elem in block:
            where = doc.where(elem)
            if elem.tag != "key":
                raise ModelError(f"{where}: not understood inside <keyframe>")
            name = elem.get("name") or str(len(out))
            qpos = None
            if elem.get("qpos") is not None:
                parts = elem.get("qpos").split()
                if len(parts) != nq:
                    raise ModelError(f"{where}: qpos has {len(parts)} numbers, the model's "
                                     f"qpos has {nq}")
                qpos = tuple(parse_float(p, where, "qpos") for p in parts)
            out.append(MjcfKeyframe(name, qpos, doc.line(elem)))
    return out


def _gravity(doc: XmlDocument) -> tuple[Vector3, str]:
    gravity, source = MUJOCO_GRAVITY, "mujoco-default"
    for option in doc.root.findall("option"):
        if option.get("gravity") is not None:
            gravity = parse_vector3(option.get("gravity"), doc.where(option), "gravity")
            source = "option"
        for flag in option.findall("flag"):
            if flag.get("gravity") == "disable":
                gravity, source = (0.0, 0.0, 0.0), "flag"
    return gravity, source


# ---------------------------------------------------------------------- Pinocchio's copy
def _num(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _joint_motion(j: MjcfJoint, value: float, pos=None, axis=None) -> np.ndarray:
    """The 4x4 motion of a hinge (rotation by ``value`` about the line through ``pos`` along
    ``axis``) or a slide (translation by ``value`` along ``axis``), in the body frame."""
    pos = np.asarray(j.pos if pos is None else pos, float)
    axis = np.asarray(j.axis if axis is None else axis, float)
    out = np.eye(4)
    if j.type == "slide":
        out[:3, 3] = value * axis
    elif j.type == "hinge":
        half = value / 2
        rot = quaternion_rotation(*np.r_[math.cos(half), math.sin(half) * axis])
        out[:3, :3], out[:3, 3] = rot, pos - rot @ pos
    return out


def _fold_refs(joints: list[MjcfJoint]
               ) -> tuple[np.ndarray | None, list[tuple[np.ndarray, np.ndarray]]]:
    """MuJoCo moves a body by its joints in file order, each by qpos - ref about its own line
    in the body frame as the previous joints left it: pose(q) = P J1(q1 - r1) J2(q2 - r2) ...
    The same pose with no ``ref``: P C K1(q1) K2(q2) ..., C = D1 D2 ..., Dk = Jk(-rk), Kk = Jk
    about the line C^-1 D1 ... D(k-1) carries joint k's to. Returns C and the (pos, axis) of
    every Kk (C None: no ref; Pinocchio's own folding of ``ref`` is right for one joint in a
    body only)."""
    if not any(j.ref != 0.0 and j.type in ("hinge", "slide") for j in joints):
        return None, [(np.asarray(j.pos, float), np.asarray(j.axis, float)) for j in joints]
    carried = []
    e = np.eye(4)
    for j in joints:
        carried.append((e[:3, :3] @ np.asarray(j.pos, float) + e[:3, 3],
                        e[:3, :3] @ np.asarray(j.axis, float)))
        e = e @ _joint_motion(j, -j.ref)
    inv = np.linalg.inv(e)
    return e, [(inv[:3, :3] @ p + inv[:3, 3], inv[:3, :3] @ a) for p, a in carried]


def _for_pinocchio(reader: _Reader, joints: list[MjcfJoint],
                   inertias: dict[str, BodyInertia]) -> tuple[str, tuple[str, ...]]:
    """The XML Pinocchio reads, written out from what MuJoCo's compiler would make of the file
    (module docstring): one top-level body; every body with its ``pos`` and ``quat`` and an
    explicit ``<inertial pos mass fullinertia>``; every joint with its name, type, ``pos``,
    unit ``axis``, ``armature`` and ``damping``, and each joint's ``ref`` folded into the
    body's placement and the joint lines (:func:`_fold_refs`); every site with its ``pos``
    and ``quat``. No geom, no ``<default>``, no ``class``, no ``ref``: nothing is left for
    Pinocchio to resolve."""
    doc = reader.doc
    if len(doc.root.findall("worldbody")) > 1:
        raise ModelError(f"{doc.path}: several <worldbody> elements: merge them")
    by_name = {j.name: j for j in joints}
    root = ET.Element("mujoco", model=doc.root.get("model", "mjcf"))
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false")
    world = ET.SubElement(root, "worldbody")

    def inertial(parent, b: BodyInertia) -> None:
        i = b.inertia
        ET.SubElement(parent, "inertial", pos=_num(b.com), mass=repr(float(b.mass)),
                      fullinertia=_num((i[0][0], i[1][1], i[2][2], i[0][1], i[0][2], i[1][2])))

    def write(body: ET.Element, parent: ET.Element) -> None:
        pos, quat = _frame(reader, body, [dict(body.attrib)])
        mine = [by_name[e.get("name")] for e in body if e.tag == "joint"]
        shift, lines = _fold_refs(mine)
        if shift is not None:
            placement = np.eye(4)
            placement[:3, :3], placement[:3, 3] = quaternion_rotation(*quat), pos
            placement = placement @ shift
            rot = placement[:3, :3]
            pos, quat = placement[:3, 3], _frame2quat(rot[:, 0], rot[:, 1], rot[:, 2])
        out = ET.SubElement(parent, "body", name=body.get("name"), pos=_num(pos),
                            quat=_num(quat))
        inertial(out, inertias[body.get("name")])
        for elem in body:
            if elem.tag == "freejoint":
                ET.SubElement(out, "freejoint", name=elem.get("name"))
            elif elem.tag == "joint":
                j = by_name[elem.get("name")]
                jpos, jaxis = lines[mine.index(j)]
                attrs = {"name": j.name, "type": j.type}
                if j.type != "free":  # (MuJoCo ignores a free joint's pos)
                    attrs["pos"] = _num(jpos)
                if j.type in ("hinge", "slide"):
                    attrs["axis"] = _num(jaxis)
                if j.type != "free":  # (as the reader's, for a model built from this text)
                    attrs.update(armature=repr(float(j.armature)),
                                 damping=repr(float(j.damping)))
                ET.SubElement(out, "joint", attrs)
            elif elem.tag == "site":
                sources = reader.sources(elem)
                kind = _first(sources, "type") or "sphere"
                _, spos, squat = _geom_frame(reader, elem, kind if kind in _FROMTO_TYPES
                                             else "sphere", sources, tag="site")
                attrs = {"pos": _num(spos), "quat": _num(squat)}
                if elem.get("name"):
                    attrs["name"] = elem.get("name")
                ET.SubElement(out, "site", attrs)
            elif elem.tag == "body":
                write(elem, out)

    tops = [b for w in doc.root.findall("worldbody") for b in w.findall("body")]
    wrapped: tuple[str, ...] = ()
    parent = world
    if len(tops) > 1:
        wrapped = tuple(b.get("name") for b in tops)
        parent = ET.SubElement(world, "body", name=WRAPPER_BODY, pos="0 0 0",
                               quat="1 0 0 0")
        inertial(parent, BodyInertia(0.0, (0.0, 0.0, 0.0), ((0.0,) * 3,) * 3, "none"))
    for body in tops:
        write(body, parent)
    return ET.tostring(root, encoding="unicode"), wrapped


def read_mjcf(path: str | Path, ignore: Iterable[str] = ()) -> MjcfSpec:
    """Parse and validate an MJCF file (module docstring).

    Args:
        path: the ``.xml`` file (root ``<mujoco>``).
        ignore: tags to drop knowingly, anywhere (``"tendon"``) or under one parent
            (``"equality/joint"``); listed in ``MjcfSpec.ignored``.

    Raises:
        ModelError: naming the file, line, element and value.
    """
    doc = parse_xml(path)
    if doc.root.tag != "mujoco":
        raise ModelError(f"{path}: root element is <{doc.root.tag}>, expected <mujoco>")
    ignored = _drop_ignored(doc, ignore)
    _check_tree(doc)
    check_schema(doc)
    reader = _Reader(doc)
    bodies, joints = _bodies_and_joints(reader)
    if not bodies:
        raise ModelError(f"{path}: no <body> under <worldbody>")
    inertias = _inertias(reader)
    equalities = _equalities(reader, bodies)
    motors = _motors(reader, joints)
    nq = sum(j.nq for j in joints)
    keyframes = _keyframes(reader, nq)
    gravity, source = _gravity(doc)
    xml, wrapped = _for_pinocchio(reader, joints, inertias)
    return MjcfSpec(path=str(path), model_name=doc.root.get("model", Path(path).stem),
                    pinocchio_xml=xml, bodies=tuple(bodies), joints=tuple(joints),
                    equalities=tuple(equalities), motors=tuple(motors),
                    keyframes=tuple(keyframes), gravity=gravity, gravity_source=source,
                    wrapped=wrapped, ignored=ignored)


# ---------------------------------------------------------------------- the model
@dataclass(frozen=True)
class MjcfModel:
    """What :func:`build_mjcf_model` makes of a spec: a Pinocchio model with 1-dof joints only,
    per joint (new model order) its spring, spring reference and damping, the configuration
    to assemble from, the loops as records, the actuated joints with their gears."""

    model: object  # pin.Model
    q_home: tuple[float, ...]  # qpos0 or the keyframe's, as the model's coordinates
    stiffness: tuple[float, ...]
    spring_reference: tuple[float, ...]
    damping: tuple[float, ...]
    loops: tuple  # LoopSpec
    actuated: tuple[str, ...]
    gears: tuple[float, ...]
    expanded: tuple  # spherical.ExpandedJoint per file joint
    friction: tuple[tuple[str, float], ...] = ()  # (joint, frictionloss) ignored


def _pinocchio_model(spec: MjcfSpec):
    import os
    import tempfile

    import pinocchio as pin

    fd, tmp = tempfile.mkstemp(suffix=".xml", prefix="fivebar_pin_mjcf_")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(spec.pinocchio_xml)
        try:
            return pin.buildModelFromMJCF(tmp)
        except (ValueError, RuntimeError) as exc:
            raise ModelError(f"{spec.path}: Pinocchio cannot build the tree: "
                             f"{' '.join(str(exc).split())}") from None
    finally:
        os.unlink(tmp)


def _key_qpos(spec: MjcfSpec, keyframe) -> tuple[tuple[float, ...], str]:
    """(qpos in MuJoCo's order, a label): the keyframe's, or qpos0."""
    if keyframe is not None:
        key = spec.keyframe(keyframe)
        if key.qpos is not None:
            return key.qpos, f"keyframe \"{key.name}\""
    qpos: list[float] = []
    for j in spec.joints:
        qpos += [j.ref] if j.nq == 1 else [1.0, 0, 0, 0] if j.nq == 4 else [math.nan] * 7
    return tuple(qpos), "qpos0"


def build_mjcf_model(spec: MjcfSpec, fixed_base: bool = False, keyframe=None) -> MjcfModel:
    """The mechanism's pieces from a parsed file (module docstring; :mod:`.spherical` for ball
    and free joints).

    Args:
        spec: from :func:`read_mjcf`.
        fixed_base: weld every free joint to the world at the pose of ``keyframe`` (or, without
            one, the body's pose in the file); otherwise a free joint is refused.
        keyframe: name or index of a ``<key>``: the configuration to assemble from.

    Raises:
        ModelError: naming the file, line and element.
    """
    import pinocchio as pin

    from . import spherical

    qpos, label = _key_qpos(spec, keyframe)
    model = _pinocchio_model(spec)
    groups: list[list[MjcfJoint]] = []
    for j in spec.joints:
        if groups and groups[-1][0].body == j.body:
            groups[-1].append(j)
        else:
            groups.append([j])
    if len(groups) != model.njoints - 1:
        raise ModelError(f"{spec.path}: Pinocchio read {model.njoints - 1} jointed bodies, the "
                         f"file has {len(groups)}: refusing a model that may miss bodies")
    offsets, start = [], 0
    for j in spec.joints:
        offsets.append(start)
        start += j.nq
    weld: dict[int, pin.SE3] = {}
    names: dict[int, str] = {}
    composite: dict[str, tuple[str, ...]] = {}
    for k, group in enumerate(groups):
        jid = k + 1
        names[jid] = group[0].name
        if len(group) > 1:
            composite[group[0].name] = tuple(j.name for j in group)
        joint = group[0]
        if joint.type == "free":
            if not fixed_base:
                raise ModelError(
                    f"{spec.path}, line {joint.line}: the free joint \"{joint.name}\" of body "
                    f"\"{joint.body}\" is a floating base, which is not supported: pass "
                    "fixed_base=True (command line --fixed-base) to weld it to the world at the "
                    "keyframe's pose")
            i = offsets[spec.joints.index(joint)]
            pos, quat = qpos[i:i + 3], qpos[i + 3:i + 7]
            weld[jid] = (model.jointPlacements[jid] if label == "qpos0" else
                         pin.SE3(quaternion_rotation(*quat), np.array(pos, float)))
    new, expanded = spherical.expand_model(model, weld, composite, names)
    nv = new.nv
    stiffness, springref, damping = np.zeros(nv), np.zeros(nv), np.zeros(nv)
    q_home = np.zeros(nv)
    friction = []
    motors = {m.joint: m for m in spec.motors}
    for j, exp in zip(spec.joints, _expanded_per_joint(spec, expanded), strict=True):
        i = offsets[spec.joints.index(j)]
        if j.frictionloss:
            friction.append((j.name, j.frictionloss))
        if j.type == "free":
            continue
        ids = [new.joints[new.getJointId(n)].idx_v for n in exp]
        if j.type == "ball":
            q_home[ids] = spherical.quaternion_to_zyx(*qpos[i:i + 4])
            if j.range is not None:
                bound = j.range[1]
                for k, idx in enumerate(ids):
                    hi = min(bound, new.upperPositionLimit[idx]) if k == 1 else bound
                    new.lowerPositionLimit[idx], new.upperPositionLimit[idx] = -hi, hi
        else:
            (idx,) = ids
            q_home[idx] = qpos[i]
            lo, hi = j.range if j.range is not None else (-spherical.UNBOUNDED,
                                                          spherical.UNBOUNDED)
            new.lowerPositionLimit[idx], new.upperPositionLimit[idx] = lo, hi
            stiffness[idx], springref[idx] = j.stiffness, j.springref
            motor = motors.get(j.name)
            gear = abs(motor.gear) if motor is not None else 1.0  # a named joint: gear 1
            bounds = [b for b in (None if motor is None else motor.bound,
                                  None if j.force_bound is None else j.force_bound / gear)
                      if b is not None]
            # on tau, the actuator command (Pinocchio would put actuatorfrcrange, a joint
            # torque, there); none: unbounded
            bound = min(bounds) if bounds else math.inf
            new.effortLimit[idx], new.lowerEffortLimit[idx] = bound, -bound
        for idx in ids:
            damping[idx] = j.damping
            new.armature[idx] = j.armature
            new.damping[idx] = j.damping
    loops = _loops(spec, new, q_qpos0=_qpos0_coordinates(spec, new, expanded))
    return MjcfModel(model=new, q_home=tuple(q_home), stiffness=tuple(stiffness),
                     spring_reference=tuple(springref), damping=tuple(damping),
                     loops=tuple(loops), actuated=tuple(m.joint for m in spec.motors),
                     gears=tuple(m.gear for m in spec.motors), expanded=expanded,
                     friction=tuple(friction))


def _expanded_per_joint(spec: MjcfSpec, expanded) -> list[tuple[str, ...]]:
    """The new joint names of every file joint (file order)."""
    out: list[tuple[str, ...]] = []
    it = iter(expanded)
    current = None
    remaining: list[str] = []
    for _ in spec.joints:
        if not remaining:
            current = next(it)
            remaining = list(current.names) if current.kind == "composite" else []
            if current.kind != "composite":
                out.append(tuple(current.names))
                continue
        out.append((remaining.pop(0),))
    return out


def _qpos0_coordinates(spec: MjcfSpec, model, expanded) -> np.ndarray:
    q = np.zeros(model.nv)
    for j, names in zip(spec.joints, _expanded_per_joint(spec, expanded), strict=True):
        if j.nq == 1:
            q[model.joints[model.getJointId(names[0])].idx_q] = j.ref
    return q


def _loops(spec: MjcfSpec, model, q_qpos0: np.ndarray) -> list:
    """LoopSpec records of the equalities, body2's frames computed at qpos0 (MuJoCo's rule)."""
    import pinocchio as pin

    from .specs import LoopSpec, LoopType

    if any(e.body1 == "world" or e.body2 == "world" for e in spec.equalities) and \
            not model.existFrame("world", pin.FrameType.BODY):
        model.addFrame(pin.Frame("world", 0, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_qpos0)

    def pose(body: str) -> pin.SE3:
        return data.oMf[model.getFrameId(body, pin.FrameType.BODY)]

    out = []
    for e in spec.equalities:
        m1, m2 = pose(e.body1), pose(e.body2)
        if e.kind == "connect":
            anchor = np.asarray(e.anchor, float)
            p2 = m2.actInv(m1.act(anchor))
            out.append(LoopSpec(e.name, LoopType.POINT, e.body1, tuple(anchor), (0.0, 0.0, 0.0),
                                e.body2, tuple(float(x) for x in p2), (0.0, 0.0, 0.0),
                                element="connect", line=e.line))
            continue
        frame2 = pin.SE3(np.eye(3), np.asarray(e.anchor, float))
        if e.relpose is None:
            rel = m1.actInv(m2)
        else:
            rel = pin.SE3(quaternion_rotation(*e.relpose[3:]), np.asarray(e.relpose[:3], float))
        frame1 = rel * frame2
        out.append(LoopSpec(e.name, LoopType.FIXED, e.body1, tuple(frame1.translation),
                            tuple(pin.rpy.matrixToRpy(frame1.rotation)), e.body2,
                            tuple(frame2.translation), (0.0, 0.0, 0.0), element="weld",
                            line=e.line))
    return out
