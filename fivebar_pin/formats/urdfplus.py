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
named tags knowingly (the dropped elements are listed in ``UrdfPlus.ignored``).

Also validated, because Pinocchio would accept it silently: a closing ``<joint>`` whose child
already has a parent (a corrupted model without error), links not connected to the root,
non-finite numbers, and the physical data of every ``<inertial>``
(:mod:`fivebar_pin.formats.inertial`). Continuous joints are handed to Pinocchio as unbounded
revolute joints, so that every configuration coordinate is an angle (nq == nv).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Iterable

import numpy as np

from ..errors import ModelError
from . import drake
from ._xml import (XmlDocument, local_name, origin_of, parse_float, parse_vector3, parse_xml,
                   single_child)
from .inertial import check_inertial
from .specs import (CouplingSpec, IgnoredElement, InertiaIssue, JointSpec, LoopSpec, LoopType,
                    UrdfPlus)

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
    for elem in dropped:
        doc.detach(elem)
    return tuple(IgnoredElement(e.tag, e.get("name"), doc.line(e)) for e in dropped)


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


def _check_joint_numbers(elem: ET.Element, kind: str, where: str) -> None:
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
    _check_joint_numbers(elem, kind, where)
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
    return CouplingSpec(name, kind, pred, succ,
                        parse_float(ratio.get("value"), where + " <ratio>", "value"),
                        doc.line(elem))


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


def _transmission_joints(doc: XmlDocument, joints: list[JointSpec]) -> list[str]:
    by_name = {j.name: j for j in joints}
    out: list[str] = []
    for elem in doc.root.findall("transmission"):
        where = doc.where(elem)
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
            or not XML, the root is not ``<robot>``, a joint type is unsupported, a joint
            closes a loop, a closure is not understood or names an unknown link, a number is
            not finite, an inertial is not physical (see the module docstring).
    """
    doc = parse_xml(path)
    if doc.root.tag != "robot":
        raise ModelError(f"{path}: root element is <{doc.root.tag}>, expected <robot>")
    ignored = _drop_ignored(doc, ignore)
    _refuse_not_understood(doc)
    links, issues = _links(doc)
    if strict_inertia and issues:
        raise ModelError(issues[0].describe(str(path)))
    joints = _joints(doc, links, fixed_base)
    loops, couplings = _closures(doc, links)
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
