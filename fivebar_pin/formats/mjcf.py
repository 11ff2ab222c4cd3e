"""Read an MJCF (MuJoCo XML) file: the tree through Pinocchio, the rest by our own XML pass.

Pinocchio (``pin.buildModelFromMJCF``) builds the kinematic tree and the inertias (body
poses in every MJCF form, ``<default>`` classes, ``compiler angle``, inertia from primitive
geoms). It reads only the first body under ``<worldbody>``: a file with several top-level
bodies is handed to it with those bodies wrapped in one jointless body (welded to the world),
and the wrapper is recorded in :attr:`MjcfSpec.wrapped`. What Pinocchio does not give is read
here, with line numbers (expat, :mod:`._xml`) and ``<default>`` classes resolved:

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
element, a body whose inertia would come from mesh geoms, stops the load with a ModelError
naming the file, line and element; ``ignore=("tag", "parent/tag", ...)`` drops elements
knowingly (listed in :attr:`MjcfSpec.ignored`). Meshes are never read: mesh and height-field
geoms, materials and ``<asset>`` are removed from the copy handed to Pinocchio.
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
from .mjcf_schema import check_schema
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
    pinocchio_xml: str  # the file as handed to Pinocchio (wrapped, meshes removed)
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
        """Not a URDF: the MJCF text as handed to Pinocchio (for a viewer that reads MJCF)."""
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

    def get(self, cls: str, tags: tuple[str, ...], key: str) -> str | None:
        """The value of ``key`` for the first of ``tags`` set in ``cls`` or its ancestors."""
        current: str | None = cls
        for _ in range(len(self.classes) + 1):  # a chain is at most every class long
            if current is None:
                break
            parent, attrs = self.classes.get(current, (None, {}))
            for tag in tags:
                if key in attrs.get(tag, {}):
                    return attrs[tag][key]
            current = parent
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
                return node.get("childclass")
            node = self.doc.parent(node)
        return "main"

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
            _check_inertia_source(reader, body, name)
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


def _check_inertia_source(reader: _Reader, body: ET.Element, name: str) -> None:
    doc = reader.doc
    has_inertial = body.find("inertial") is not None
    if has_inertial and reader.inertiafromgeom != "true":
        return
    if reader.inertiafromgeom == "false":
        return
    for geom in body.findall("geom"):
        kind = reader.attr(geom, "type") or ("mesh" if reader.attr(geom, "mesh") else "sphere")
        if kind in _MESH_GEOMS:
            raise ModelError(f"{doc.where(body, name)}: its inertia would come from the "
                             f"{kind} geom on line {doc.line(geom)}, and meshes are not read: "
                             "give the body an <inertial>")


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
        force_bound=reader.symmetric_bound(elem, "actuatorfrcrange", "actuatorfrclimited"))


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
    parts = text.split()
    if len(parts) != size:
        raise ModelError(f"{reader.doc.where(elem)}: {key}={text!r} is not {size} numbers")
    return tuple(parse_float(p, reader.doc.where(elem), key) for p in parts)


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
def _for_pinocchio(reader: _Reader) -> tuple[str, tuple[str, ...]]:
    """The XML Pinocchio reads: one top-level body, no meshes, no assets, no elements it
    would misread (we read equalities, actuators and keyframes ourselves)."""
    doc = reader.doc
    root = ET.fromstring(ET.tostring(doc.root))  # a copy; line numbers are not needed
    # resolved geom types, before classes are dropped: mesh geoms go
    geoms_to_drop = set()
    for i, geom in enumerate(doc.root.iter("geom")):
        parent = doc.parent(geom)
        if parent is None or parent.tag not in ("body", "worldbody"):
            continue
        kind = reader.attr(geom, "type") or ("mesh" if reader.attr(geom, "mesh") else "sphere")
        if kind in _MESH_GEOMS:
            geoms_to_drop.add(i)
    parents = {child: parent for parent in root.iter() for child in parent}
    body_geoms = [g for g in root.iter("geom") if parents.get(g) is not None
                  and parents[g].tag in ("body", "worldbody")]
    for i, geom in enumerate(body_geoms):
        if i in geoms_to_drop:
            parents[geom].remove(geom)
    for elem in list(root):
        if elem.tag in ("asset", "equality", "actuator", "sensor", "keyframe", "tendon",
                        "contact", "visual", "extension", "custom", "deformable"):
            root.remove(elem)
    for elem in root.iter():
        for key in ("material", "mesh", "hfield", "texture"):
            elem.attrib.pop(key, None)
        if elem.tag == "geom" and elem.get("type") in _MESH_GEOMS:
            elem.set("type", "sphere")  # a <default> mesh type on a geom that stays
    for compiler in root.findall("compiler"):
        for key in ("meshdir", "texturedir", "assetdir"):
            compiler.attrib.pop(key, None)
    wrapped: tuple[str, ...] = ()
    for world in root.findall("worldbody"):
        tops = world.findall("body")
        if len(tops) > 1:
            wrapped = tuple(b.get("name") for b in tops)
            wrapper = ET.Element("body", name=WRAPPER_BODY)
            for b in tops:
                world.remove(b)
                wrapper.append(b)
            world.append(wrapper)
    if len(root.findall("worldbody")) > 1:
        raise ModelError(f"{doc.path}: several <worldbody> elements: merge them")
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
    equalities = _equalities(reader, bodies)
    motors = _motors(reader, joints)
    nq = sum(j.nq for j in joints)
    keyframes = _keyframes(reader, nq)
    gravity, source = _gravity(doc)
    xml, wrapped = _for_pinocchio(reader)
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
                         pin.SE3(spherical.quaternion_rotation(*quat), np.array(pos, float)))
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
            from .spherical import quaternion_rotation

            rel = pin.SE3(quaternion_rotation(*e.relpose[3:]), np.asarray(e.relpose[:3], float))
        frame1 = rel * frame2
        out.append(LoopSpec(e.name, LoopType.FIXED, e.body1, tuple(frame1.translation),
                            tuple(pin.rpy.matrixToRpy(frame1.rotation)), e.body2,
                            tuple(frame2.translation), (0.0, 0.0, 0.0), element="weld",
                            line=e.line))
    return out
