"""Drake's URDF extensions that describe a closure: ``<drake:ball_constraint>``.

Drake's URDF syntax (``/robot/drake:ball_constraint``, MultibodyPlant::AddBallConstraint)::

    <drake:ball_constraint>
      <drake:ball_constraint_body_A name="A"/>
      <drake:ball_constraint_body_B name="B"/>
      <drake:ball_constraint_p_AP value="x y z"/>
      <drake:ball_constraint_p_BQ value="x y z"/>
    </drake:ball_constraint>

means that the point P fixed in body A at ``p_AP`` [m, A's frame] coincides with the point Q
fixed in body B at ``p_BQ`` [m, B's frame]: a point loop (:attr:`LoopType.POINT`), A the
predecessor. A tag belongs to Drake when its prefix is bound to ``http://drake.mit.edu``, or
when it is the literal prefix ``drake:`` left undeclared (as Drake's own files often do). Every
other Drake element is refused by the URDF+ reader: it may describe a joint, a bushing or a
constraint that would otherwise be silently dropped.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ..errors import ModelError
from ._xml import XmlDocument, local_name, parse_vector3, prefix_of
from .specs import LoopSpec, LoopType

DRAKE_NAMESPACE = "http://drake.mit.edu"
SUPPORTED = ("ball_constraint",)
_BALL_CHILDREN = ("ball_constraint_body_A", "ball_constraint_body_B",
                  "ball_constraint_p_AP", "ball_constraint_p_BQ")
# The attributes each element of a <drake:ball_constraint> may have (local names; any other
# attribute is refused by the URDF+ reader's allow-list). ``name`` on the constraint itself
# is this reader's: it names the loop (default ``ball_constraint_<index>``).
BALL_ATTRIBUTES = {"ball_constraint": ("name",),
                   "ball_constraint_body_A": ("name",), "ball_constraint_body_B": ("name",),
                   "ball_constraint_p_AP": ("value",), "ball_constraint_p_BQ": ("value",)}


def is_drake(doc: XmlDocument, elem: ET.Element) -> bool:
    """Is the element in Drake's namespace (declared, ``{uri}`` form, or undeclared ``drake:``)?"""
    tag = elem.tag
    if tag.startswith("{"):
        return tag[1:].split("}", 1)[0] == DRAKE_NAMESPACE
    uri = doc.uri(elem)
    return uri == DRAKE_NAMESPACE or (uri is None and prefix_of(tag) == "drake")


def _children(doc: XmlDocument, elem: ET.Element, where: str) -> dict[str, ET.Element]:
    found: dict[str, ET.Element] = {}
    for child in elem:
        key = local_name(child.tag)
        if not is_drake(doc, child) or key not in _BALL_CHILDREN:
            raise ModelError(f"{doc.where(child)}: not understood inside <{elem.tag}> "
                             f"(expected {', '.join('drake:' + c for c in _BALL_CHILDREN)})")
        if key in found:
            raise ModelError(f"{where}: two <{child.tag}> elements (line {doc.line(child)}); "
                             "exactly one is allowed")
        found[key] = child
    missing = [c for c in _BALL_CHILDREN if c not in found]
    if missing:
        raise ModelError(f"{where}: missing {', '.join('<drake:' + c + '>' for c in missing)}")
    return found


def _body(doc, child: ET.Element, links: set[str]) -> str:
    name = child.get("name")
    if not name:
        raise ModelError(f"{doc.where(child)}: needs name=\"<link>\"")
    if name not in links:
        raise ModelError(f"{doc.where(child)}: names an unknown link \"{name}\" "
                         f"(links: {', '.join(sorted(links))})")
    return name


def read_ball_constraint(doc: XmlDocument, elem: ET.Element, links: set[str],
                         index: int) -> LoopSpec:
    """The point loop of one ``<drake:ball_constraint>`` (named by its ``name`` attribute,
    else ``ball_constraint_<index>``).

    Raises:
        ModelError: naming the file, line, element and value: a missing, repeated or unknown
            child, an unknown body, a position that is not three finite numbers.
    """
    name = elem.get("name") or f"ball_constraint_{index}"
    where = doc.where(elem, name)
    kids = _children(doc, elem, where)
    p_ap = kids["ball_constraint_p_AP"]
    p_bq = kids["ball_constraint_p_BQ"]
    for child in (p_ap, p_bq):
        if child.get("value") is None:
            raise ModelError(f"{doc.where(child)}: needs value=\"x y z\" [m]")
    return LoopSpec(
        name=name, type=LoopType.POINT,
        predecessor_link=_body(doc, kids["ball_constraint_body_A"], links),
        predecessor_xyz=parse_vector3(p_ap.get("value"), doc.where(p_ap), "value"),
        predecessor_rpy=(0.0, 0.0, 0.0),
        successor_link=_body(doc, kids["ball_constraint_body_B"], links),
        successor_xyz=parse_vector3(p_bq.get("value"), doc.where(p_bq), "value"),
        successor_rpy=(0.0, 0.0, 0.0),
        element=elem.tag, line=doc.line(elem))


def refuse_unsupported(doc: XmlDocument, elem: ET.Element) -> None:
    """ModelError for a Drake element this reader does not understand."""
    raise ModelError(f"{doc.where(elem)}: Drake extension <{elem.tag}> is not supported "
                     f"(supported: {', '.join('drake:' + s for s in SUPPORTED)} under <robot>); "
                     "it may describe a joint, a constraint or a force element, so the file is "
                     "refused rather than loaded without it (pass ignore=(\"" + elem.tag +
                     "\",) to drop it knowingly)")
