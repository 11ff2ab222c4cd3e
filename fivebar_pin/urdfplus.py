"""Read a URDF+ file: the URDF open tree plus its closed-loop extras.

URDF+ (Chignoli, Slotine, Wensing, Kim, 2024) keeps plain URDF for the spanning tree and
adds ``<loop_constraint>`` elements::

    <loop_constraint name="loop_F">
      <parent link="link_CFP"/>  <parent_origin xyz="..."/>
      <child link="link_DF"/>    <child_origin xyz="..."/>
    </loop_constraint>

meaning that the point ``parent_origin`` (metres, in the parent link's frame) and the point
``child_origin`` (metres, in the child link's frame) coincide. Joints may carry
``independent="true|false"``. Actuated joints are named by standard URDF
``<transmission>`` elements.

Pinocchio and yourdfpy ignore the extras (and yourdfpy drops them on write), so they are
read here with :mod:`xml.etree`. This module also validates what Pinocchio would accept
silently: a closing ``<joint>`` whose child already has a parent builds a corrupted model
with no error, so it is refused here with a message naming the file and both joints.

Continuous joints are handed to Pinocchio as unbounded revolute joints, so that every
configuration coordinate is an angle (nq == nv), as the transcription needs.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ModelError

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_UNBOUNDED = "1e10"


@dataclass(frozen=True)
class JointSpec:
    """One ``<joint>`` of the tree as written in the file."""

    name: str
    type: str
    parent: str
    child: str
    independent: bool | None


@dataclass(frozen=True)
class LoopConstraintSpec:
    """One ``<loop_constraint>``: two points, each fixed in a link frame [m], that coincide."""

    name: str
    parent_link: str
    parent_origin: tuple[float, float, float]
    child_link: str
    child_origin: tuple[float, float, float]


@dataclass(frozen=True)
class UrdfPlus:
    """The parsed file: the tree for Pinocchio and the URDF+ extras."""

    path: str
    robot_name: str
    tree_xml: str  # plain URDF for pin.buildModelFromXML (continuous -> unbounded revolute)
    links: tuple[str, ...]
    joints: tuple[JointSpec, ...]
    loops: tuple[LoopConstraintSpec, ...]
    transmission_joints: tuple[str, ...]  # joints driven by a <transmission>, file order


def _xyz(element: ET.Element | None, where: str, attr: str = "xyz") -> tuple[float, float, float]:
    if element is None:
        return (0.0, 0.0, 0.0)
    text = element.get(attr, "0 0 0")
    try:
        values = tuple(float(s) for s in text.split())
    except ValueError:
        raise ModelError(f"{where}: {attr}={text!r} is not three numbers") from None
    if len(values) != 3 or not all(np.isfinite(values)):
        raise ModelError(f"{where}: {attr}={text!r} is not three finite numbers")
    return values  # type: ignore[return-value]


def _required_link(elem: ET.Element, tag: str, where: str, links: set[str]) -> str:
    sub = elem.find(tag)
    name = None if sub is None else sub.get("link")
    if not name:
        raise ModelError(f"{where}: missing <{tag} link=\"...\"/>")
    if name not in links:
        raise ModelError(f"{where}: <{tag} link=\"{name}\"/> names an unknown link "
                         f"(links: {', '.join(sorted(links))})")
    return name


def _parse_bool(text: str | None) -> bool | None:
    if text is None:
        return None
    return text.strip().lower() == "true"  # URDF+ files in the wild write "fasle"


def read_urdfplus(path: str | Path) -> UrdfPlus:
    """Parse and validate a URDF+ file.

    Args:
        path: the ``.urdf`` file.

    Returns:
        The tree as plain URDF text for Pinocchio, and the loop constraints, joints and
        transmissions as frozen records.

    Raises:
        ModelError: the file is missing or not XML, the root is not ``<robot>``, a joint
            type is unsupported, a joint closes a loop, a loop or transmission names an
            unknown link or joint. The message names the file, the element and the value.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise ModelError(f"{path}: no such file") from None
    except ET.ParseError as exc:
        raise ModelError(f"{path}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"{path}: root element is <{root.tag}>, expected <robot>")

    links = [link.get("name", "") for link in root.findall("link")]
    if not links or not all(links):
        raise ModelError(f"{path}: every <link> needs a name, and there must be at least one")
    link_set = set(links)

    joints: list[JointSpec] = []
    parent_of: dict[str, str] = {}  # child link -> joint that gives it its parent
    for elem in root.findall("joint"):
        name = elem.get("name", "")
        where = f"{path}: <joint name=\"{name}\">"
        kind = elem.get("type", "")
        if kind not in SUPPORTED_JOINT_TYPES:
            raise ModelError(f"{where}: type=\"{kind}\" is not supported "
                             f"(supported: {', '.join(SUPPORTED_JOINT_TYPES)})")
        parent = _required_link(elem, "parent", where, link_set)
        child = _required_link(elem, "child", where, link_set)
        if child in parent_of:
            raise ModelError(
                f"{where}: child link \"{child}\" already has a parent through joint "
                f"\"{parent_of[child]}\"; this joint closes a kinematic loop, which plain URDF "
                f"cannot express (Pinocchio would build a corrupted model). Cut the loop: "
                f"remove this joint and write a <loop_constraint> between \"{parent}\" and "
                f"\"{child}\" instead.")
        parent_of[child] = name
        joints.append(JointSpec(name, kind, parent, child, _parse_bool(elem.get("independent"))))
        if kind == "continuous":  # unbounded revolute: one angle per joint (nq == nv)
            elem.set("type", "revolute")
            limit = elem.find("limit")
            if limit is None:
                limit = ET.SubElement(elem, "limit", effort=_UNBOUNDED, velocity=_UNBOUNDED)
            limit.set("lower", "-" + _UNBOUNDED)
            limit.set("upper", _UNBOUNDED)
        if "independent" in elem.attrib:
            del elem.attrib["independent"]

    roots = [link for link in links if link not in parent_of]
    if len(roots) != 1:
        raise ModelError(f"{path}: the joints must form one tree; links without a parent: "
                         f"{', '.join(roots)}")

    loops = []
    for elem in root.findall("loop_constraint"):
        name = elem.get("name", "")
        where = f"{path}: <loop_constraint name=\"{name}\">"
        loops.append(LoopConstraintSpec(
            name=name,
            parent_link=_required_link(elem, "parent", where, link_set),
            parent_origin=_xyz(elem.find("parent_origin"), where + " <parent_origin>"),
            child_link=_required_link(elem, "child", where, link_set),
            child_origin=_xyz(elem.find("child_origin"), where + " <child_origin>"),
        ))
        root.remove(elem)

    joint_names = {j.name: j for j in joints}
    transmission_joints: list[str] = []
    for elem in root.findall("transmission"):
        for jelem in elem.findall("joint"):
            jname = jelem.get("name", "")
            where = f"{path}: <transmission name=\"{elem.get('name', '')}\">"
            if jname not in joint_names:
                raise ModelError(f"{where}: <joint name=\"{jname}\"> names an unknown joint")
            if joint_names[jname].type == "fixed":
                raise ModelError(f"{where}: joint \"{jname}\" is fixed and cannot be actuated")
            if jname not in transmission_joints:
                transmission_joints.append(jname)

    return UrdfPlus(
        path=str(path),
        robot_name=root.get("name", path.stem),
        tree_xml=ET.tostring(root, encoding="unicode"),
        links=tuple(links),
        joints=tuple(joints),
        loops=tuple(loops),
        transmission_joints=tuple(transmission_joints),
    )
