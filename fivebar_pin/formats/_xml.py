"""XML reading with line numbers and namespace prefixes kept, for the model readers.

:mod:`xml.etree.ElementTree` drops line numbers and refuses an undeclared prefix such as
``drake:`` ("unbound prefix"). Here the file is parsed with :mod:`xml.parsers.expat` without
namespace processing, so every tag keeps its literal ``prefix:name`` form, and the line of
each start tag and the namespace URI of its prefix (``None`` when undeclared) are recorded.
The tree is made of ordinary ``ElementTree`` elements, so it can be serialised for
Pinocchio with :func:`xml.etree.ElementTree.tostring`.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

from ..errors import ModelError

# A bound on the size of any length [m], angle [rad], mass [kg] or inertia [kg m^2] read
# from a model file: anything larger is a unit slip and would overflow products downstream.
MAGNITUDE_BOUND = 1e9


def local_name(tag: str) -> str:
    """``name`` of ``prefix:name`` or ``{uri}name``."""
    if tag.startswith("{"):
        return tag.split("}", 1)[1]
    return tag.split(":", 1)[1] if ":" in tag else tag


def prefix_of(tag: str) -> str | None:
    return tag.split(":", 1)[0] if ":" in tag and not tag.startswith("{") else None


@dataclass
class XmlDocument:
    """A parsed file: its root, and per element its line and namespace URI."""

    path: str
    root: ET.Element
    _lines: dict[int, int] = field(default_factory=dict)
    _uris: dict[int, str | None] = field(default_factory=dict)
    _parents: dict[int, ET.Element] = field(default_factory=dict)

    def line(self, elem: ET.Element) -> int:
        return self._lines.get(id(elem), 0)

    def uri(self, elem: ET.Element) -> str | None:
        """Namespace URI of the element's prefix (None: no prefix, or an undeclared one)."""
        return self._uris.get(id(elem))

    def parent(self, elem: ET.Element) -> ET.Element | None:
        return self._parents.get(id(elem))

    def where(self, elem: ET.Element, name: str | None = None) -> str:
        """``<path>, line <n>: <tag name="...">``, the prefix of every error message."""
        name = elem.get("name") if name is None else name
        label = f"<{elem.tag} name=\"{name}\">" if name is not None else f"<{elem.tag}>"
        return f"{self.path}, line {self.line(elem)}: {label}"

    def detach(self, elem: ET.Element) -> None:
        """Remove an element from the tree (it must not be the root)."""
        parent = self.parent(elem)
        if parent is not None and elem in list(parent):
            parent.remove(elem)


def parse_xml(path: str | Path) -> XmlDocument:
    """Parse ``path`` keeping line numbers and literal prefixes.

    Raises:
        ModelError: the file is missing or unreadable, or not well-formed XML (the message
            gives expat's line and column).
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{path}: no such file") from None
    except OSError as exc:
        raise ModelError(f"{path}: cannot read the file ({exc.strerror})") from None
    parser = expat.ParserCreate()
    builder = ET.TreeBuilder()
    doc = XmlDocument(str(path), ET.Element("robot"))
    stack: list[tuple[ET.Element, dict[str, str]]] = []

    def start(tag, attrs):
        scope = dict(stack[-1][1]) if stack else {}
        scope.update({k.split(":", 1)[1]: v for k, v in attrs.items() if k.startswith("xmlns:")})
        elem = builder.start(tag, attrs)
        doc._lines[id(elem)] = parser.CurrentLineNumber
        prefix = prefix_of(tag)
        doc._uris[id(elem)] = scope.get(prefix) if prefix else None
        if stack:
            doc._parents[id(elem)] = stack[-1][0]
        stack.append((elem, scope))

    def end(tag):
        builder.end(tag)
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise ModelError(f"{path}: not valid XML ({expat.ErrorString(exc.code)}: line "
                         f"{exc.lineno}, column {exc.offset})") from None
    doc.root = builder.close()
    return doc


# ---------------------------------------------------------------------- attribute values
# The one number grammar of every model file: ASCII decimal with an optional exponent, as
# C's strtod (urdfdom, MuJoCo) reads it; not Python's extras (``1_0``, non-ASCII digits).
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NOT_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def parse_float(text: str | None, where: str, attr: str) -> float:
    """One finite number with |x| <= MAGNITUDE_BOUND (:data:`_NUMBER`'s grammar, surrounding
    whitespace allowed); ModelError naming ``where`` otherwise."""
    stripped = text.strip() if isinstance(text, str) else ""
    if _NOT_FINITE.fullmatch(stripped):
        raise ModelError(f"{where}: {attr}={text!r} is not a finite number of magnitude "
                         f"<= {MAGNITUDE_BOUND:g}")
    if not _NUMBER.fullmatch(stripped):
        raise ModelError(f"{where}: {attr}={text!r} is not a number")
    value = float(stripped)
    if not math.isfinite(value) or abs(value) > MAGNITUDE_BOUND:
        raise ModelError(f"{where}: {attr}={text!r} is not a finite number of magnitude "
                         f"<= {MAGNITUDE_BOUND:g}")
    return value


def parse_vector3(text: str | None, where: str, attr: str,
                  default: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  ) -> tuple[float, float, float]:
    """Three finite numbers (``default`` when the attribute is absent)."""
    if text is None:
        return default
    parts = text.split()
    if len(parts) != 3:
        raise ModelError(f"{where}: {attr}={text!r} is not three numbers")
    try:
        return tuple(parse_float(p, where, attr) for p in parts)  # type: ignore[return-value]
    except ModelError:
        raise ModelError(f"{where}: {attr}={text!r} is not three finite numbers of magnitude "
                         f"<= {MAGNITUDE_BOUND:g}") from None


def single_child(elem: ET.Element, tag: str, where: str) -> ET.Element | None:
    """The one ``<tag>`` child of ``elem`` (None if absent); two of them are ambiguous."""
    found = elem.findall(tag)
    if len(found) > 1:
        raise ModelError(f"{where}: {len(found)} <{tag}> elements; exactly one is allowed")
    return found[0] if found else None


def origin_of(elem: ET.Element | None, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(xyz [m], rpy [rad]) of an ``<origin>`` element; zeros when it is absent."""
    if elem is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (parse_vector3(elem.get("xyz"), where + " <origin>", "xyz"),
            parse_vector3(elem.get("rpy"), where + " <origin>", "rpy"))
