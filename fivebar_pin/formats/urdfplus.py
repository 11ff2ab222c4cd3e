"""Read a URDF+ file: the URDF open tree plus every closure it declares.

URDF+ (Chignoli, Slotine, Wensing, Kim, 2024) keeps plain URDF for the spanning tree and adds,
as published by its reference implementation (ROAM-Lab-ND/generalized_rbda, parser
mit-biomimetics/urdfdom)::

    <loop name="loop1" type="revolute|continuous|prismatic|fixed">
      <predecessor link="L1"><origin xyz="..." rpy="..."/></predecessor>
      <successor link="L2"><origin xyz="..." rpy="..."/></successor>
      <axis xyz="0 0 1"/>
    </loop>
    <coupling name="gear" type="rolling">
      <predecessor link="A"/><successor link="B"/><ratio value="6.0"/>
    </coupling>

a loop joint between a frame fixed in L1 and one fixed in L2 (``origin`` in the link frames,
metres and radians; ``axis`` in the predecessor's loop frame, default ``1 0 0`` as for a URDF
joint; ``continuous`` is read as ``revolute``), and a gear between the joints above A and B
(:class:`~fivebar_pin.formats.specs.CouplingSpec`). The earlier work-in-progress form
``<loop_constraint name><parent link/><parent_origin xyz/><child link/><child_origin xyz/>``
(the two points coincide) is read as a point loop. Drake's ``<drake:ball_constraint>`` is
read by :mod:`fivebar_pin.formats.drake`.

``independent="true|false"`` on a joint names the independent coordinates, the default
actuated set when the file has no ``<transmission>``. Values are case-insensitive; the
misspelling ``fasle`` of published URDF+ files is read as false (the reference parser reads
every value but true as false); any other value is refused.

Nothing that describes a closure is dropped: an element the reader does not understand that
may describe one (a ``<loop>`` of another type, a ``<mimic>``, a ``<coupling>`` of another
type, any other Drake element, a joint declared inside ``<gazebo>``, an unexpanded xacro
macro, any element named like a loop, constraint, coupling, closure or mimic) stops the load
with a ModelError naming the file, the line and the element; ``ignore=("tag", ...)`` drops
named tags knowingly (the dropped elements are listed in ``UrdfPlus.ignored``; a tag that
matches nothing is refused).

Nothing else is dropped silently either: every element and attribute is checked against an
allow-list (:data:`_ROBOT`): the URDF XML specification (wiki.ros.org/urdf/XML: ``<link>``
with ``<inertial>``, ``<visual>``, ``<collision>``, the geometries and ``<material>``;
``<joint>`` with its children; ``<transmission>`` in the ROS and the older form;
``<material>``; ``<gazebo>``, whose content is another simulator's and is not read), URDF+'s
elements and ``independent``, and ``<drake:ball_constraint>``; ``version`` and ``xmlns:*`` on
``<robot>``. A misspelt or unknown attribute (``lowr=``, ``independant=``), an unknown element
or text where none belongs is a ModelError naming the file, the line, the element and the
name. Valid elements that are not modelled but may matter (``<safety_controller>``,
``<calibration>``) and the Franka descriptions' ``<dynamics D K mu_coulomb mu_viscous>`` are
loaded with a :class:`~fivebar_pin.formats.specs.ModelWarning` (one per kind and file).

Also validated, because Pinocchio would accept it silently or refuse it without a name: a
closing ``<joint>`` whose child already has a parent (a corrupted model without error), links
not connected to the root, non-finite numbers, a negative ``<limit effort|velocity>`` or
``<dynamics damping|friction>``, a ``<coupling>`` ratio of 0 or a coupling whose one link is
an ancestor of the other (both lock a joint at 0), a ``<mechanicalReduction>``
other than 1 (a transmission is gear 1: the reduction is not modelled), and the physical data
of every ``<inertial>`` (:mod:`fivebar_pin.formats.inertial`). Continuous joints are handed to
Pinocchio as unbounded revolute joints, so that every configuration coordinate is an angle
(nq == nv).
"""

from __future__ import annotations

import difflib
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from ..errors import ModelError
from . import drake
from ._xml import (XmlDocument, local_name, origin_of, parse_float, parse_vector3, parse_xml,
                   single_child)
from .inertial import check_inertial
from .specs import (CouplingSpec, IgnoredElement, InertiaIssue, JointSpec, LoopSpec, LoopType,
                    ModelWarning, UrdfPlus)

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
LOOP_TYPES = {"revolute": LoopType.REVOLUTE, "continuous": LoopType.REVOLUTE,
              "prismatic": LoopType.PRISMATIC, "fixed": LoopType.FIXED}
COUPLING_TYPES = ("rolling",)
TRUE_VALUES = ("true",)
FALSE_VALUES = ("false", "fasle")  # "fasle": a misspelling in published URDF+ files
_UNBOUNDED = "1e10"
_CLOSURE_TAGS = ("loop", "loop_constraint", "coupling")  # understood, directly under <robot>
_CLOSURE_WORDS = ("loop", "constraint", "coupl", "closure", "mimic")
_XACRO_URIS = ("http://www.ros.org/wiki/xacro", "http://ros.org/wiki/xacro")
_SINGLE_JOINT_CHILDREN = ("parent", "child", "origin", "axis", "limit", "dynamics")
# bounds and coefficients that must be >= 0: (element, attribute, unit of a revolute joint,
# unit of a prismatic one)
_NONNEGATIVE = (("limit", "effort", "N m", "N"), ("limit", "velocity", "rad/s", "m/s"),
                ("dynamics", "damping", "N m s/rad", "N s/m"), ("dynamics", "friction", "N m", "N"))


# ---------------------------------------------------------------------- not understood
def _is_xacro(doc: XmlDocument, elem: ET.Element) -> bool:
    return doc.uri(elem) in _XACRO_URIS or elem.tag.startswith("xacro:")


def _refuse(doc: XmlDocument, elem: ET.Element, why: str) -> None:
    raise ModelError(f"{doc.where(elem)}: {why}")


def _check_element(doc: XmlDocument, elem: ET.Element, parent: ET.Element, top: bool) -> bool:
    """Refuse an element that may describe a closure and is not understood here.

    Returns True when the element's content is read (and checked) by a dedicated reader.
    """
    name = local_name(elem.tag)
    if drake.is_drake(doc, elem):
        if top and name in drake.SUPPORTED:
            return True
        drake.refuse_unsupported(doc, elem)
    if _is_xacro(doc, elem):
        _refuse(doc, elem, "an unexpanded xacro element: run xacro first (a macro may "
                "expand into joints or loops that would be missed)")
    if top and elem.tag in _CLOSURE_TAGS:
        return True
    if name == "mimic":
        owner = f" of <joint name=\"{parent.get('name')}\">" if parent.tag == "joint" else ""
        _refuse(doc, elem, f"mimic joints are not supported: the <mimic>{owner} couples two "
                "joints, and loading the file without it would drop that coupling")
    if elem.tag == "joint" and not top and parent.tag != "transmission" and (
            elem.get("type") is not None or elem.find("parent") is not None):
        _refuse(doc, elem, f"a joint declared inside <{parent.tag}> (a closing joint for "
                "another simulator) is not understood; write it as a URDF+ <loop>")
    if any(word in name.lower() for word in _CLOSURE_WORDS):
        where = "under <robot>" if top else f"inside <{parent.tag}>"
        _refuse(doc, elem, f"<{elem.tag}> {where} is not understood, and it may describe a "
                "closure or coupling (understood: <loop>, <loop_constraint>, <coupling "
                "type=\"rolling\">, <drake:ball_constraint>, directly under <robot>)")
    return False


def _refuse_not_understood(doc: XmlDocument) -> None:
    stack = [(child, doc.root, True) for child in doc.root]
    while stack:
        elem, parent, top = stack.pop()
        if not _check_element(doc, elem, parent, top):
            stack.extend((child, elem, False) for child in elem)


def _drop_ignored(doc: XmlDocument, ignore: Iterable[str]) -> tuple[IgnoredElement, ...]:
    tags = set(ignore)
    if not tags:
        return ()
    dropped = [e for e in doc.root.iter() if e is not doc.root and (
        e.tag in tags or (drake.is_drake(doc, e) and "drake:" + local_name(e.tag) in tags))]
    matched = {e.tag for e in dropped} | {_schema_key(doc, e) for e in dropped}
    unmatched = sorted(tags - matched)
    if unmatched:
        raise ModelError(f"{doc.path}: ignore={tuple(unmatched)!r}: no such element in the file "
                         "(nothing to drop; a misspelt tag would drop nothing)")
    for elem in dropped:
        doc.detach(elem)
    return tuple(IgnoredElement(e.tag, e.get("name"), doc.line(e)) for e in dropped)


# ---------------------------------------------------------------------- allow-list
@dataclass(frozen=True)
class _Node:
    """What one element may hold: its attributes, its child elements (by tag; Drake's as
    ``drake:name`` whatever the prefix), character data (``text``), or anything (``opaque``:
    another simulator's content, not read). ``reader_checks_children``: an unknown child is
    reported by the element's own reader (its message names the allowed children)."""

    attributes: tuple[str, ...] = ()
    children: Mapping[str, "_Node"] = field(default_factory=dict)
    text: bool = False
    opaque: bool = False
    reader_checks_children: bool = False


def _node(attributes: str = "", children: Mapping[str, _Node] | None = None,
          **flags) -> _Node:
    return _Node(tuple(attributes.split()), dict(children or {}), **flags)


# The URDF XML specification (wiki.ros.org/urdf/XML), URDF+'s extensions and the Drake
# elements drake.py reads. <mimic> is in the specification, but _check_element refuses it first
# (a coupling that would be dropped).
_TEXT = _node(text=True)
_ORIGIN = _node("xyz rpy")
_GEOMETRY = _node("", {"box": _node("size"), "cylinder": _node("radius length"),
                       "sphere": _node("radius"), "mesh": _node("filename scale"),
                       "capsule": _node("radius length")})
_MATERIAL = _node("name", {"color": _node("rgba"), "texture": _node("filename")})
_LINK = _node("name", {
    "inertial": _node("", {"origin": _ORIGIN, "mass": _node("value"),
                           "inertia": _node("ixx ixy ixz iyy iyz izz")}),
    "visual": _node("name", {"origin": _ORIGIN, "geometry": _GEOMETRY, "material": _MATERIAL}),
    "collision": _node("name", {"origin": _ORIGIN, "geometry": _GEOMETRY})})
# franka_description's (the Panda of example-robot-data, models/dual_panda.urdf): not URDF,
# loaded with a ModelWarning
_VENDOR_DYNAMICS = ("D", "K", "mu_coulomb", "mu_viscous")
_JOINT = _node("name type independent", {
    "origin": _ORIGIN, "parent": _node("link"), "child": _node("link"), "axis": _node("xyz"),
    "calibration": _node("rising falling"),
    "dynamics": _node("damping friction " + " ".join(_VENDOR_DYNAMICS)),
    "limit": _node("lower upper effort velocity"), "mimic": _node("joint multiplier offset"),
    "safety_controller": _node("soft_lower_limit soft_upper_limit k_position k_velocity")})
_TRANSMISSION = _node("name type", {  # ROS's <type> child, and the older type= attribute
    "type": _TEXT, "joint": _node("name", {"hardwareInterface": _TEXT}),
    "actuator": _node("name", {"hardwareInterface": _TEXT, "mechanicalReduction": _TEXT}),
    "mechanicalReduction": _TEXT})
_LOOP_FRAME = _node("link", {"origin": _ORIGIN}, reader_checks_children=True)
_BALL = _node(" ".join(drake.BALL_ATTRIBUTES["ball_constraint"]),
              {"drake:" + tag: _node(" ".join(attrs))
               for tag, attrs in drake.BALL_ATTRIBUTES.items() if tag != "ball_constraint"},
              reader_checks_children=True)
_ROBOT = _node("name version", {
    "link": _LINK, "joint": _JOINT, "transmission": _TRANSMISSION, "material": _MATERIAL,
    "gazebo": _node("reference", opaque=True),
    "loop": _node("name type", {"predecessor": _LOOP_FRAME, "successor": _LOOP_FRAME,
                                "axis": _node("xyz")}, reader_checks_children=True),
    "loop_constraint": _node("name", {"parent": _node("link"), "child": _node("link"),
                                      "parent_origin": _node("xyz"),
                                      "child_origin": _node("xyz")},
                             reader_checks_children=True),
    "coupling": _node("name type", {
        "predecessor": _node("link", reader_checks_children=True),
        "successor": _node("link", reader_checks_children=True), "ratio": _node("value")},
        reader_checks_children=True),
    "drake:ball_constraint": _BALL})
# valid, read by nobody, and it may matter to the user: loaded with a ModelWarning
_NOT_MODELLED = {
    "safety_controller": "a safety controller's soft limits and gains are not modelled and "
                         "are ignored (the planner's bounds are the <limit>s)",
    "calibration": "a calibration (the joint's reference switch positions) is not modelled "
                   "and is ignored (q = 0 is the <origin> pose)"}


def _schema_key(doc: XmlDocument, elem: ET.Element) -> str:
    return "drake:" + local_name(elem.tag) if drake.is_drake(doc, elem) else elem.tag


def _tag_label(elem: ET.Element) -> str:
    name = elem.get("name")
    return f"<{elem.tag} name=\"{name}\">" if name is not None else f"<{elem.tag}>"


def _chain(doc: XmlDocument, elem: ET.Element) -> str:
    """``<joint name="crank"> <limit>``: the element after its ancestors up to the nearest
    named one (or the one under <robot>)."""
    parts = [_tag_label(elem)]
    node = elem
    while node.get("name") is None:
        parent = doc.parent(node)
        if parent is None or parent is doc.root:
            break
        parts.append(_tag_label(parent))
        node = parent
    return " ".join(reversed(parts))


def _at(doc: XmlDocument, elem: ET.Element) -> str:
    """``<path>, line <n>: <joint name="crank"> <limit>``, the element's own line."""
    return f"{doc.path}, line {doc.line(elem)}: {_chain(doc, elem)}"


def _did_you_mean(word: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.75)
    return f"did you mean {close[0]!r}? " if close else ""


def _check_schema(doc: XmlDocument, elem: ET.Element, node: _Node) -> None:
    """Refuse an attribute, a child element or character data that ``node`` does not allow,
    in ``elem`` and below."""
    for attr, value in elem.attrib.items():
        if attr in node.attributes or attr == "xmlns" or attr.startswith("xmlns:"):
            continue
        allowed = ", ".join(node.attributes) or "none"
        raise ModelError(f"{_at(doc, elem)}: {attr}={value!r} is not understood "
                         f"({_did_you_mean(attr, node.attributes)}attributes of "
                         f"<{elem.tag}>: {allowed}); correct or remove it rather than load the "
                         "file without it")
    if node.opaque:
        return
    if not node.text:
        for text in [elem.text] + [child.tail for child in elem]:
            if text and text.strip():
                raise ModelError(f"{_at(doc, elem)}: text {text.strip()[:40]!r} is not "
                                 f"understood (<{elem.tag}> holds no text)")
    for child in elem:
        key = _schema_key(doc, child)
        sub = node.children.get(key)
        if sub is None:
            if node.reader_checks_children:
                continue  # the element's reader refuses it (_only_children, drake._children)
            allowed = ", ".join(f"<{k}>" for k in node.children) or "no elements"
            raise ModelError(
                f"{doc.path}, line {doc.line(child)}: {_tag_label(child)} inside "
                f"{_chain(doc, elem)} is not understood ({_did_you_mean(key, node.children)}"
                f"allowed there: {allowed}); pass ignore=(\"{child.tag}\",) (command line "
                f"--ignore {child.tag}) to drop it knowingly")
        _check_schema(doc, child, sub)


def _warn_not_modelled(doc: XmlDocument) -> None:
    """One ModelWarning per kind of valid element or attribute the model does not use."""
    found: dict[str, list[ET.Element]] = {}
    for joint in doc.root.findall("joint"):
        for tag in _NOT_MODELLED:
            found.setdefault(tag, []).extend(joint.findall(tag))
        found.setdefault("dynamics", []).extend(
            d for d in joint.findall("dynamics") if any(a in d.attrib for a in _VENDOR_DYNAMICS))
    for tag, elems in found.items():
        if not elems:
            continue
        if tag == "dynamics":
            names = [a for a in _VENDOR_DYNAMICS if any(a in d.attrib for d in elems)]
            why = (f"{', '.join(names)} (not URDF attributes: the Franka Panda descriptions' "
                   "joint elasticity and friction) are not modelled and are ignored")
            drop = "remove them to load the file without this warning"
        else:
            why = _NOT_MODELLED[tag]
            drop = f"ignore=(\"{tag}\",) (command line --ignore {tag}) drops it knowingly"
        more = ""
        if len(elems) > 1:
            lines = ", ".join(str(doc.line(e)) for e in elems[1:6])
            more = f" (also on line{'s' if len(elems) > 2 else ''} {lines}" + \
                (", ..." if len(elems) > 6 else "") + f"; {len(elems)} in all)"
        warnings.warn(f"{_at(doc, elems[0])}: {why}{more}; {drop}", ModelWarning, stacklevel=4)


# ---------------------------------------------------------------------- links and joints
def _links(doc: XmlDocument) -> tuple[list[str], list[InertiaIssue]]:
    names: list[str] = []
    issues = []
    for elem in doc.root.findall("link"):
        name = elem.get("name", "")
        if not name:
            raise ModelError(f"{doc.where(elem, '')}: every <link> needs a name")
        if name in names:
            raise ModelError(f"{doc.where(elem)}: a second link named \"{name}\"")
        names.append(name)
        issue = check_inertial(doc, elem)
        if issue is not None:
            issues.append(issue)
    if not names:
        raise ModelError(f"{doc.path}: no <link>")
    return names, issues


def _required_link(elem: ET.Element, tag: str, where: str, links: set[str]) -> str:
    sub = single_child(elem, tag, where)
    name = None if sub is None else sub.get("link")
    if not name:
        raise ModelError(f"{where}: missing <{tag} link=\"...\"/>")
    if name not in links:
        raise ModelError(f"{where}: <{tag} link=\"{name}\"/> names an unknown link "
                         f"(links: {', '.join(sorted(links))})")
    return name


def _parse_bool(text: str | None, where: str) -> bool | None:
    if text is None:
        return None
    value = text.strip().lower()
    if value in TRUE_VALUES:
        return True
    if value in FALSE_VALUES:
        return False
    raise ModelError(f"{where}: independent={text!r} is neither true nor false")


def _check_joint_numbers(doc: XmlDocument, elem: ET.Element, kind: str, where: str) -> None:
    origin_of(elem.find("origin"), where)
    axis = elem.find("axis")
    if axis is not None and kind != "fixed":
        xyz = parse_vector3(axis.get("xyz"), where + " <axis>", "xyz", (1.0, 0.0, 0.0))
        if np.linalg.norm(xyz) < 1e-9:
            raise ModelError(f"{where} <axis>: xyz={axis.get('xyz')!r} is not a direction")
    limit = elem.find("limit")
    if limit is not None:
        values = {k: parse_float(limit.get(k), where + " <limit>", k)
                  for k in ("lower", "upper", "effort", "velocity") if k in limit.attrib}
        if values.get("lower", 0.0) > values.get("upper", 0.0) and kind != "continuous":
            raise ModelError(f"{where} <limit>: lower={values['lower']:g} > upper="
                             f"{values['upper']:g}")
        if kind in ("revolute", "prismatic") and values.get("lower", 0.0) == values.get(
                "upper", 0.0):
            missing = [k for k in ("lower", "upper") if k not in values]
            warnings.warn(
                f"{where} <limit>: the range is [{values.get('lower', 0.0):g}, "
                f"{values.get('upper', 0.0):g}]"
                + (f" ({' and '.join(missing)} not given: URDF's default is 0)" if missing
                   else "")
                + ": the joint cannot move within its limits (a start or goal elsewhere is "
                  "refused, statics names the breach); give lower and upper, or "
                  "type=\"continuous\" for an unbounded joint", ModelWarning, stacklevel=4)
    for tag, attr, revolute_unit, prismatic_unit in _NONNEGATIVE:
        sub = elem.find(tag)
        text = None if sub is None else sub.get(attr)
        if text is not None and parse_float(text, f"{where} <{tag}>", attr) < 0.0:
            # a negative damping or friction adds energy; a negative effort or velocity bound
            # is an empty range (Pinocchio: "min_effort greater than max_effort", no name)
            unit = prismatic_unit if kind == "prismatic" else revolute_unit
            raise ModelError(f"{doc.path}, line {doc.line(sub)}: {_tag_label(elem)} <{tag}>: "
                             f"{attr}={text!r} must be >= 0 [{unit}]")


def _read_joint(doc: XmlDocument, elem: ET.Element, links: set[str],
                fixed_base: bool = False) -> JointSpec:
    name = elem.get("name", "")
    where = doc.where(elem, name)
    if not name:
        raise ModelError(f"{where}: every <joint> needs a name")
    kind = elem.get("type", "")
    if kind == "floating":
        if not fixed_base:
            raise ModelError(f"{where}: type=\"floating\": joint \"{name}\" is a floating base, "
                             "which is not supported: pass fixed_base=True (command line --fixed-base) "
                             "to weld it to its parent at its <origin>")
        elem.set("type", "fixed")  # welded at q = identity: the child at the joint's origin
        for tag in ("axis", "limit", "dynamics"):
            for sub in elem.findall(tag):
                elem.remove(sub)
        kind = "fixed"
    if kind not in SUPPORTED_JOINT_TYPES:
        raise ModelError(f"{where}: type=\"{kind}\" is not supported "
                         f"(supported: {', '.join(SUPPORTED_JOINT_TYPES)})")
    for tag in _SINGLE_JOINT_CHILDREN:
        single_child(elem, tag, where)
    parent = _required_link(elem, "parent", where, links)
    child = _required_link(elem, "child", where, links)
    if parent == child:
        raise ModelError(f"{where}: parent and child are the same link \"{child}\"")
    _check_joint_numbers(doc, elem, kind, where)
    independent = _parse_bool(elem.get("independent"), where)
    return JointSpec(name, kind, parent, child, independent, doc.line(elem))


def _joints(doc: XmlDocument, links: list[str], fixed_base: bool = False) -> list[JointSpec]:
    joints: list[JointSpec] = []
    parent_of: dict[str, str] = {}  # child link -> joint that gives it its parent
    for elem in doc.root.findall("joint"):
        spec = _read_joint(doc, elem, set(links), fixed_base)
        where = doc.where(elem)
        if any(j.name == spec.name for j in joints):
            raise ModelError(f"{where}: a second joint named \"{spec.name}\"")
        if spec.child in parent_of:
            raise ModelError(
                f"{where}: child link \"{spec.child}\" already has a parent through joint "
                f"\"{parent_of[spec.child]}\"; this joint closes a kinematic loop, which plain "
                f"URDF cannot express (Pinocchio would build a corrupted model). Cut the loop: "
                f"remove this joint and write a <loop> (or <loop_constraint>) between "
                f"\"{spec.parent}\" and \"{spec.child}\" instead.")
        parent_of[spec.child] = spec.name
        joints.append(spec)
    _check_one_tree(doc, links, joints)
    return joints


def _check_one_tree(doc: XmlDocument, links: list[str], joints: list[JointSpec]) -> None:
    roots = [link for link in links if link not in {j.child for j in joints}]
    if len(roots) != 1:
        raise ModelError(f"{doc.path}: the joints must form one tree; links without a parent: "
                         f"{', '.join(roots) or 'none'}")
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, todo = {roots[0]}, [roots[0]]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in reached:
                reached.add(child)
                todo.append(child)
    lost = [link for link in links if link not in reached]
    if lost:
        raise ModelError(f"{doc.path}: links not connected to the root \"{roots[0]}\" (the "
                         f"joints form a cycle): {', '.join(lost)}")


# ---------------------------------------------------------------------- closures
def _only_children(doc: XmlDocument, elem: ET.Element, allowed: tuple[str, ...], where: str):
    for child in elem:
        if child.tag not in allowed:
            raise ModelError(f"{where}: <{child.tag}> (line {doc.line(child)}) is not "
                             f"understood inside <{elem.tag}> (allowed: "
                             f"{', '.join('<' + a + '>' for a in allowed)})")
    for tag in allowed:
        single_child(elem, tag, where)


def _loop_frame(doc, elem: ET.Element, tag: str, where: str, links: set[str]):
    """(link, xyz, rpy) of a <predecessor>/<successor> with its optional <origin>."""
    link = _required_link(elem, tag, where, links)
    sub = elem.find(tag)
    _only_children(doc, sub, ("origin",), f"{where} <{tag}>")
    xyz, rpy = origin_of(sub.find("origin"), f"{where} <{tag}>")
    return link, xyz, rpy


def _unit_axis(elem: ET.Element | None, where: str) -> tuple[float, float, float]:
    xyz = np.array((1.0, 0.0, 0.0) if elem is None else
                   parse_vector3(elem.get("xyz"), where + " <axis>", "xyz", (1.0, 0.0, 0.0)))
    norm = np.linalg.norm(xyz)
    if norm < 1e-9:
        raise ModelError(f"{where} <axis>: xyz={elem.get('xyz')!r} is not a direction")
    return tuple(float(x) for x in xyz / norm)  # type: ignore[return-value]


def _named_and_typed(doc: XmlDocument, elem: ET.Element, types, kind_noun: str,
                     what: str) -> tuple[str, str, str]:
    """(name, where, type) of a closure element that needs a name and a known type."""
    name = elem.get("name")
    where = doc.where(elem)
    if not name:
        raise ModelError(f"{where}: a <{local_name(elem.tag)}> needs a name")
    kind = elem.get("type")
    if kind not in types:
        raise ModelError(f"{where}: type={kind!r} is not supported (supported {kind_noun} "
                         f"types: {', '.join(types)}); refusing rather than dropping the {what}")
    return name, where, kind


def _read_loop(doc: XmlDocument, elem: ET.Element, links: set[str]) -> LoopSpec:
    name, where, kind = _named_and_typed(doc, elem, LOOP_TYPES, "loop joint", "closure")
    _only_children(doc, elem, ("predecessor", "successor", "axis"), where)
    pred, pred_xyz, pred_rpy = _loop_frame(doc, elem, "predecessor", where, links)
    succ, succ_xyz, succ_rpy = _loop_frame(doc, elem, "successor", where, links)
    return LoopSpec(name, LOOP_TYPES[kind], pred, pred_xyz, pred_rpy, succ, succ_xyz, succ_rpy,
                    axis=_unit_axis(elem.find("axis"), where), element="loop",
                    line=doc.line(elem))


def _read_loop_constraint(doc: XmlDocument, elem: ET.Element, links: set[str]) -> LoopSpec:
    name = elem.get("name", "")
    where = doc.where(elem, name)
    _only_children(doc, elem, ("parent", "parent_origin", "child", "child_origin"), where)
    origins = {}
    for tag in ("parent_origin", "child_origin"):
        sub = elem.find(tag)
        origins[tag] = ((0.0, 0.0, 0.0) if sub is None else
                        parse_vector3(sub.get("xyz"), f"{where} <{tag}>", "xyz"))
    zero = (0.0, 0.0, 0.0)
    return LoopSpec(name, LoopType.POINT, _required_link(elem, "parent", where, links),
                    origins["parent_origin"], zero, _required_link(elem, "child", where, links),
                    origins["child_origin"], zero, element="loop_constraint",
                    line=doc.line(elem))


def _read_coupling(doc: XmlDocument, elem: ET.Element, links: set[str]) -> CouplingSpec:
    name, where, kind = _named_and_typed(doc, elem, COUPLING_TYPES, "coupling", "coupling")
    _only_children(doc, elem, ("predecessor", "successor", "ratio"), where)
    pred = _required_link(elem, "predecessor", where, links)
    succ = _required_link(elem, "successor", where, links)
    for tag in ("predecessor", "successor"):
        _only_children(doc, elem.find(tag), (), f"{where} <{tag}>")
    ratio = elem.find("ratio")
    if ratio is None or ratio.get("value") is None:
        raise ModelError(f"{where}: missing <ratio value=\"...\"/>")
    if pred == succ:
        raise ModelError(f"{where}: predecessor and successor are the same link \"{pred}\"")
    value = parse_float(ratio.get("value"), where + " <ratio>", "value")
    if value == 0.0:
        raise ModelError(f"{doc.path}, line {doc.line(ratio)}: <coupling name=\"{name}\"> "
                         f"<ratio>: value={ratio.get('value')!r}: a ratio of 0 transmits "
                         f"nothing (it would lock the joints above \"{succ}\")")
    return CouplingSpec(name, kind, pred, succ, value, doc.line(elem))


def _closures(doc: XmlDocument, links: list[str]) -> tuple[list[LoopSpec], list[CouplingSpec]]:
    """Loops (file order) and couplings; names unique among them."""
    link_set = set(links)
    loops, couplings, seen = [], [], {}
    balls = 0
    for elem in list(doc.root):
        spec: LoopSpec | CouplingSpec
        if elem.tag == "loop":
            spec = _read_loop(doc, elem, link_set)
        elif elem.tag == "loop_constraint":
            spec = _read_loop_constraint(doc, elem, link_set)
        elif elem.tag == "coupling":
            spec = _read_coupling(doc, elem, link_set)
        elif drake.is_drake(doc, elem) and local_name(elem.tag) == "ball_constraint":
            balls += 1
            spec = drake.read_ball_constraint(doc, elem, link_set, balls)
        else:
            continue
        if spec.name in seen:
            raise ModelError(f"{doc.where(elem)}: a second closure named \"{spec.name}\" (the "
                             f"first is on line {seen[spec.name]})")
        seen[spec.name] = spec.line
        (couplings if isinstance(spec, CouplingSpec) else loops).append(spec)
        doc.detach(elem)
    for lc in loops:
        if lc.predecessor_link == lc.successor_link:
            raise ModelError(f"{doc.path}, line {lc.line}: <{lc.element} name=\"{lc.name}\">: "
                             f"joins two frames of one link \"{lc.successor_link}\"")
    return loops, couplings


def _check_coupling_branches(doc: XmlDocument, couplings: list[CouplingSpec],
                             joints: list[JointSpec]) -> None:
    """Refuse a coupling whose one link is an ancestor of the other.

    A coupling gears the joints on the tree paths from the two links' nearest common ancestor
    down to each link (``q_succ = ratio * q_pred``, :class:`CouplingSpec`). With one link above
    the other, the upper one is that ancestor: its side has no joint, and the row would hold
    the other side's joints at 0, as the refused ratio 0 does. The reference parser
    (urdfdom's ``initTree``, mit-biomimetics) has no branch on that side either (it reads past
    the end of the upper link's chain).
    """
    parent_joint = {j.child: j for j in joints}

    def chain(link: str) -> list[JointSpec]:  # the joints from the root down to link
        out = []
        while link in parent_joint:
            out.append(parent_joint[link])
            link = parent_joint[link].parent
        return out[::-1]

    for cs in couplings:
        for upper, lower, role_up, role_low in (
                (cs.predecessor_link, cs.successor_link, "predecessor", "successor"),
                (cs.successor_link, cs.predecessor_link, "successor", "predecessor")):
            down = chain(lower)
            above = [k for k, j in enumerate(down) if j.parent == upper]
            if not above:
                continue
            path = down[above[0]:]
            moving = [j.name for j in path if j.type != "fixed"]
            if not moving:
                continue  # one rigid body: refused by the mechanism ("nothing to couple")
            others = [j.child for j in joints if j.parent == upper and j.child != path[0].child]
            listed = ", ".join('"' + o + '"' for o in others)
            hint = (f"; below \"{upper}\", {listed} {'is' if len(others) == 1 else 'are'} on "
                    "another branch" if others else "")
            locked = ", ".join(f"\"{n}\"" for n in moving)
            raise ModelError(
                f"{doc.path}, line {cs.line}: <coupling name=\"{cs.name}\">: the {role_up} "
                f"\"{upper}\" is an ancestor of the {role_low} \"{lower}\" (tree path "
                f"{' -> '.join([upper] + [j.name for j in path] + [lower])}): a coupling gears "
                f"the joints from the two links' nearest common ancestor down to each link "
                f"(q_succ = ratio * q_pred), so here the {role_up}'s side has no joint and the "
                f"coupling would lock joint{'s' if len(moving) > 1 else ''} {locked} at 0, as "
                f"a ratio of 0 would; a gear couples two links on different branches below a "
                f"common link, such as a rotor and the link it drives{hint}")


def _check_reduction(doc: XmlDocument, transmission: ET.Element, red: ET.Element) -> None:
    """A <mechanicalReduction> must be 1: the actuator torque is the joint torque."""
    owner = doc.parent(red)
    label = _tag_label(transmission) + (
        f" {_tag_label(owner)}" if owner is not None and owner is not transmission else "")
    where = f"{doc.path}, line {doc.line(red)}: {label} <mechanicalReduction>"
    text = (red.text or "").strip()
    try:
        value = float(text)
    except ValueError:
        raise ModelError(f"{where}: {text!r} is not a number (the reduction, 1)") from None
    if value != 1.0:
        raise ModelError(
            f"{where}: {text!r}: a reduction other than 1 is not supported for URDF "
            "transmissions (joint torque = reduction x actuator torque is not modelled: every "
            "transmission has gear 1, and <limit effort> bounds the joint torque); write 1 and "
            "give the joint's torque limit in <limit effort>")


def _transmission_joints(doc: XmlDocument, joints: list[JointSpec]) -> list[str]:
    by_name = {j.name: j for j in joints}
    out: list[str] = []
    for elem in doc.root.findall("transmission"):
        where = doc.where(elem)
        for red in elem.iter("mechanicalReduction"):
            _check_reduction(doc, elem, red)
        for jelem in elem.findall("joint"):
            jname = jelem.get("name", "")
            if jname not in by_name:
                raise ModelError(f"{where}: <joint name=\"{jname}\"> names an unknown joint")
            if by_name[jname].type == "fixed":
                raise ModelError(f"{where}: joint \"{jname}\" is fixed and cannot be actuated")
            if jname not in out:
                out.append(jname)
    return out


def _tree_for_pinocchio(root: ET.Element) -> str:
    """Plain URDF text: continuous -> unbounded revolute, no URDF+ attributes."""
    for elem in root.findall("joint"):
        if elem.get("type") == "continuous":  # unbounded revolute: one angle (nq == nv)
            elem.set("type", "revolute")
            limit = elem.find("limit")
            if limit is None:
                limit = ET.SubElement(elem, "limit", effort=_UNBOUNDED, velocity=_UNBOUNDED)
            limit.set("lower", "-" + _UNBOUNDED)
            limit.set("upper", _UNBOUNDED)
        elem.attrib.pop("independent", None)
    return ET.tostring(root, encoding="unicode")


def read_urdfplus(path: str | Path, ignore: Iterable[str] = (),
                  strict_inertia: bool = False, fixed_base: bool = False) -> UrdfPlus:
    """Parse and validate a URDF+ file.

    Args:
        path: the ``.urdf`` file.
        ignore: tags to drop knowingly before reading (e.g. ``("drake:proximity_properties",)``;
            ``drake:name`` matches Drake's element whatever its prefix), anywhere in the file;
            they are listed in ``UrdfPlus.ignored``.
        strict_inertia: refuse a link whose principal moments violate the triangle
            inequality (otherwise it is listed in ``UrdfPlus.inertia_issues``).
        fixed_base: read a ``floating`` joint as fixed (welded at its origin); without it a
            floating joint is refused, naming the joint and this option.

    Returns:
        The tree as plain URDF text for Pinocchio, and the loops, couplings, joints and
        transmissions as frozen records.

    Raises:
        ModelError: naming the file, the line, the element and the value: the file is missing
            or not XML, the root is not ``<robot>``, an element or attribute is not in the
            allow-list, a joint type is unsupported, a joint closes a loop, a closure is not
            understood or names an unknown link, a number is not finite, a bound or
            coefficient that must be >= 0 is negative, a coupling ratio is 0 or one of a
            coupling's links is an ancestor of the other, a transmission
            reduction is not 1, an inertial is not physical (see the module docstring).

    Warns:
        ModelWarning: valid URDF that is not modelled (``<safety_controller>``,
            ``<calibration>``, vendor ``<dynamics>`` attributes), one per kind.
    """
    doc = parse_xml(path)
    if doc.root.tag != "robot":
        raise ModelError(f"{path}: root element is <{doc.root.tag}>, expected <robot>")
    ignored = _drop_ignored(doc, ignore)
    _refuse_not_understood(doc)
    _check_schema(doc, doc.root, _ROBOT)
    _warn_not_modelled(doc)
    links, issues = _links(doc)
    if strict_inertia and issues:
        raise ModelError(issues[0].describe(str(path)))
    joints = _joints(doc, links, fixed_base)
    loops, couplings = _closures(doc, links)
    _check_coupling_branches(doc, couplings, joints)
    return UrdfPlus(
        path=str(path),
        robot_name=doc.root.get("name", Path(path).stem),
        tree_xml=_tree_for_pinocchio(doc.root),
        links=tuple(links),
        joints=tuple(joints),
        loops=tuple(loops),
        transmission_joints=tuple(_transmission_joints(doc, joints)),
        couplings=tuple(couplings),
        inertia_issues=tuple(issues),
        ignored=ignored,
    )
